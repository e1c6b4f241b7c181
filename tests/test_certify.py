"""sdab certify: the property, shrunk counterexamples, negative controls, determinism, atomicity, JUnit."""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from certify_configs import write_config

from sdab_verify import certify as C
from sdab_verify import wrappers
from sdab_verify.certify import campaign
from sdab_verify.cli import main
from sdab_verify.errors import SdabError
from sdab_verify.fuzz.cases import Constant, EnvCase, RolloutCase
from sdab_verify.traces import read_trace

ROOT = Path(__file__).resolve().parents[1]


_config = write_config


PENDULUM_LIN = """
    [[fuzz]]
    spec = "pendulum-stabilize"
    rescale = ["lin"]
    horizon = 40
    max_envs = 2
"""


# -- the statistics ------------------------------------------------------------------------------
def test_clopper_pearson_upper_bound():
    assert C.clopper_pearson_upper(0, 1000) == pytest.approx(1 - 0.05 ** (1 / 1000), rel=1e-9)
    assert C.clopper_pearson_upper(0, 0) is None
    assert 0.0 < C.clopper_pearson_upper(3, 100) < 1.0


# -- the runners ---------------------------------------------------------------------------------
def test_run_rollout_counts_executed_steps_and_refusals():
    ok = RolloutCase(
        "pendulum-stabilize",
        "lin",
        [EnvCase("Pendulum-v1", 1), EnvCase("Pendulum-v1", 2)],
        Constant({"value": [1.0], "dtype": "float32"}),
        30,
    )
    outcome = C.run_rollout(ok, record=True)
    assert not outcome.failed and outcome.steps == 60 and outcome.refusals == 0
    assert outcome.worst_margin <= 0 and len(outcome.records) == 2 and len(outcome.records[0]) == 30
    nan = RolloutCase(
        "pendulum-stabilize",
        "lin",
        [EnvCase("Pendulum-v1", 1)],
        Constant({"value": [float("nan")], "dtype": "float32"}),
        10,
    )
    outcome = C.run_rollout(nan)
    assert not outcome.failed and outcome.steps == 0 and outcome.refusals == 10  # refused, nothing executed


def test_initial_state_is_set_directly():
    case = RolloutCase(
        "pendulum-stabilize",
        "lin",
        [EnvCase("Pendulum-v1", 0, {"g": 9.0}, {"theta": 0.25, "theta_dot": -1.5})],
        Constant({"value": [0.0], "dtype": "float32"}),
        1,
    )
    first = C.run_rollout(case, record=True).records[0][0]["obs"]
    np.testing.assert_allclose(first, [np.cos(0.25), np.sin(0.25), -1.5], rtol=1e-6)


def test_states_case_round_trips_and_flags_a_valid_action_refused_for_an_infeasible_anchor():
    # pendulum-stabilize S.1 (upright, fast negative spin): [a_L, a_U] = [1.9, 2] excludes the anchor 0
    state = np.array([1.0, 0.0, -1.0], np.float32)
    case = C.StateCase("pendulum-stabilize", "pwl", [state], [np.array([0.5], np.float32)])
    outcome = C.run_states(case)
    assert outcome.failed and outcome.events[0]["kind"] == "refused-valid-action"
    again = C.StateCase.from_json(json.loads(json.dumps(case.to_json())))
    assert C.run_states(again).events[0]["kind"] == "refused-valid-action"
    clipped = C.StateCase("pendulum-stabilize", "pwl", [state], [np.array([0.5], np.float32)], anchor_fallback="clip")
    assert not C.run_states(clipped).failed


# -- a passing campaign, determinism, JUnit ------------------------------------------------------------
def _content(cert_path: Path) -> dict:
    data = json.loads(cert_path.read_text())
    data.pop("timing")
    data["hashes"].pop("code")  # the working tree's code may change between the two runs (parallel edits)
    return data


CHECK_STAGE = """
    [[check]]
    spec = "pendulum-stabilize"
    rescale = ["lin"]
    informational = ["pwl"]
"""


def test_passing_campaign_writes_all_three_files_and_is_deterministic_across_processes(tmp_path):
    path = _config(tmp_path, PENDULUM_LIN, extra=CHECK_STAGE, top="shard_steps = 500\n")  # several shards
    first = C.certify(path, quiet=True)
    assert first.exit_code == 0 and first.passed
    rollouts = first.check("fuzz-rollouts/pendulum-stabilize/lin")
    assert rollouts["steps"] >= 0.9 * 1500 and rollouts["violations"] == 0  # the budget is executed steps
    assert rollouts["shards"] >= 3
    assert rollouts["p_upper_95"] == pytest.approx(C.clopper_pearson_upper(0, rollouts["steps"]))
    states = first.check("fuzz-states/pendulum-stabilize/lin")
    assert states["reference_checks"] == states["steps"] > 0  # every state cross-checked symbolically
    pwl = first.check("check/pendulum-stabilize/pwl")  # the anchor a_0 = 0 is infeasible in S.1: informational
    assert not pwl["passed"] and not pwl["required"] and pwl["verdicts"]["anchor-feasible[0]"] == "counterexample"
    content = _content(tmp_path / "certificate.json")
    assert content["hashes"]["specs"]["pendulum-stabilize"] and content["versions"]["hypothesis"]

    suite = ET.parse(tmp_path / "certificate.junit.xml").getroot().find("testsuite")
    names = [c.get("name") for c in suite.iter("testcase")]
    assert "fuzz-rollouts/pendulum-stabilize/lin" in names and suite.get("failures") == "0"
    assert suite.find("testcase/skipped") is not None  # the audit stage: no agents configured
    assert "PASSED" in (tmp_path / "certificate.md").read_text()

    # same config and seed, another process: other imports, hash seed and number of workers
    env = {**os.environ, "PYTHONHASHSEED": "7"}
    done = subprocess.run(
        [sys.executable, "-m", "sdab_verify.cli", "certify", str(path), "--workers", "2"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert str(tmp_path / "certificate.json") in done.stdout  # says where its output went
    assert _content(tmp_path / "certificate.json") == content


# -- negative controls ----------------------------------------------------------------------------------
def _assert_shrunk_counterexample(cert, name, **size_max):
    assert cert.exit_code == 1 and not cert.passed
    entry = cert.check(name)
    assert not entry["passed"] and entry["p_upper_95"] is None
    ce = entry["counterexample"]
    for key, limit in size_max.items():
        assert ce["size"][key] <= limit, (key, ce["size"])
    assert ce["reproduced"] and Path(ce["case"]).is_file() and Path(ce["trace"]).is_file()
    assert C.replay_case(ce["case"]).failed
    return entry, json.loads(Path(ce["case"]).read_text())


def test_negative_control_rescaling_bypassed(tmp_path, monkeypatch):
    def bypass(self, action_norm, low, high):  # maps onto the static action space, ignoring a_L(s), a_U(s)
        lo, hi = self._static
        return (lo + (hi - lo) * (np.clip(action_norm, -1, 1) + 1) / 2).astype(self._env_dtype)

    monkeypatch.setattr(wrappers.BoundedActionWrapper, "executed_action", bypass)
    cert = C.certify(_config(tmp_path, PENDULUM_LIN), quiet=True)
    entry, case = _assert_shrunk_counterexample(cert, "fuzz-rollouts/pendulum-stabilize/lin", envs=1)
    assert case["events"][0]["kind"] == "violation" and len(case["states"]) == case["case"]["horizon"]
    trace = read_trace(entry["counterexample"]["trace"])
    assert len(trace.violations) == 1 and trace.violations[0].margins[0] > 0  # max(a_L - a, a - a_U): > 0 outside
    np.testing.assert_array_equal(trace.obs[-1], np.float64(np.float32(case["failing_state"])))
    _assert_shrunk_counterexample(cert, "fuzz-states/pendulum-stabilize/lin", states=1)


def test_negative_control_rescaler_one_ulp_outside(tmp_path, monkeypatch):
    real = wrappers.rescale

    def planted(x, low, high, method="lin", **kwargs):  # the top end lands one float32 ulp above a_U
        y = real(x, low, high, method, **kwargs)
        return np.where(np.asarray(x) >= 1, np.nextafter(y, np.array(np.inf, y.dtype)), y).astype(y.dtype)

    monkeypatch.setattr(wrappers, "rescale", planted)
    cert = C.certify(_config(tmp_path, PENDULUM_LIN), quiet=True)
    entry, case = _assert_shrunk_counterexample(cert, "fuzz-rollouts/pendulum-stabilize/lin", envs=1, horizon=1)
    event = case["events"][0]
    assert event["kind"] == "violation" and 0 < event["margin"] < 1e-6  # one float32 ulp
    assert case["case"]["policy"]["kind"] == "constant"
    _assert_shrunk_counterexample(cert, "fuzz-states/pendulum-stabilize/lin", states=1)


BUGGY_SPEC = '''
import copy
import numpy as np
from sdab_verify.spec import load

_BASE = load("pendulum-stabilize")
SPEC = copy.copy(_BASE)

def _buggy_bounds(obs):
    """Planted evaluator bug: a_U is 0.5 too high in the S.2 region (cos > 0, 0 <= sin < 0.3, slow)."""
    low, high = _BASE.bounds(obs)
    o = np.asarray(obs, dtype=np.float64)
    region = (o[..., 0] > 0) & (o[..., 1] >= 0) & (o[..., 1] < 0.3) & (np.abs(o[..., 2]) <= 0.3)
    region = region[..., None] if np.ndim(high) == 2 else region
    return low, np.where(region, np.minimum(high + 0.5, 2.0), high)

SPEC.bounds = _buggy_bounds
'''


def test_negative_control_runtime_evaluator_disagrees_with_the_symbolic_form(tmp_path):
    spec_file = tmp_path / "buggy_spec.py"
    spec_file.write_text(BUGGY_SPEC)
    fuzz = f"""
        [[fuzz]]
        spec = "{spec_file}"
        rescale = ["lin"]
        horizon = 30
        max_envs = 1
    """
    cert = C.certify(_config(tmp_path, fuzz, steps=300, state_examples=60), quiet=True)
    entry, case = _assert_shrunk_counterexample(cert, "fuzz-states/pendulum-stabilize/lin", states=1)
    event = case["events"][0]
    assert event["kind"] == "reference-disagreement"
    assert event["high"][0] == pytest.approx(min(event["symbolic_high"][0] + 0.5, 2.0))
    # the compiled-vs-symbolic check is the only one that can see it: the rollouts (no cross-check) pass
    assert cert.check("fuzz-rollouts/pendulum-stabilize/lin")["passed"]


def test_example_database_replays_the_failure_first(tmp_path, monkeypatch):
    monkeypatch.setattr(
        wrappers.BoundedActionWrapper,
        "executed_action",
        lambda self, a, low, high: np.full(low.shape, 2.0, self._env_dtype),
    )
    path = _config(tmp_path, PENDULUM_LIN, state_examples=5)
    first = C.certify(path, quiet=True).check("fuzz-rollouts/pendulum-stabilize/lin")
    assert any((tmp_path / "out" / "hypothesis-db").rglob("*"))
    second = C.certify(path, quiet=True).check("fuzz-rollouts/pendulum-stabilize/lin")
    assert not second["passed"] and second["examples"] < first["examples"]
    assert second["counterexample"]["summary"] == first["counterexample"]["summary"]


def test_replay_cli_exit_codes(tmp_path, monkeypatch, capsys):
    case = {
        "case": RolloutCase(
            "pendulum-stabilize", "lin", [EnvCase("Pendulum-v1", 3)], Constant({"value": [1.0], "dtype": "float32"}), 2
        ).to_json()
    }
    path = tmp_path / "case.json"
    path.write_text(json.dumps(case))
    assert main(["certify", "--replay", str(path)]) == 0
    monkeypatch.setattr(
        wrappers.BoundedActionWrapper,
        "executed_action",
        lambda self, a, low, high: np.full(low.shape, 3.0, self._env_dtype),
    )
    assert main(["certify", "--replay", str(path)]) == 1
    assert "violation" in capsys.readouterr().out


# -- atomicity -------------------------------------------------------------------------------------------
def test_an_interrupted_run_leaves_a_certificate_that_reads_as_failing(tmp_path, monkeypatch):
    path = _config(tmp_path, PENDULUM_LIN, steps=200, state_examples=2)
    assert C.certify(path, quiet=True).passed  # an old, passing certificate ...

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign.FuzzStage, "start", interrupted)
    with pytest.raises(KeyboardInterrupt):
        C.certify(path, quiet=True)
    data = json.loads((tmp_path / "certificate.json").read_text())  # ... is replaced by the marker first
    assert data["passed"] is False and data["complete"] is False and data["incomplete"] is True
    suite = ET.parse(tmp_path / "certificate.junit.xml").getroot().find("testsuite")
    assert suite.get("failures") == "1"


def test_a_killed_run_leaves_a_certificate_that_reads_as_failing(tmp_path):
    path = _config(tmp_path, PENDULUM_LIN, steps=10**7, state_examples=10**5)
    cert = tmp_path / "certificate.json"
    cert.write_text(json.dumps({"passed": True}))  # a stale passing certificate
    proc = subprocess.Popen(
        [sys.executable, "-m", "sdab_verify.cli", "certify", str(path)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and b"worker(s)" not in (proc.stderr.readline() or b"worker(s)"):
            pass
        time.sleep(1.0)  # mid-campaign
        assert proc.poll() is None, "the campaign ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    data = json.loads(cert.read_text())
    assert data["passed"] is False and data.get("incomplete") is True
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# -- configuration errors ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, message",
    [
        ("bogus = 1\n", "unknown key"),
        ("seed = [\n", "invalid TOML"),
        ('[[fuzz]]\nspec = "pendulum-stabilize"\nrescale = ["nope"]\n', "unknown rescaler"),
        ('[[fuzz]]\nspec = "pendulum-stabilize"\nagents = ["missing.zip"]\npolicies = ["agent"]\n', "not found"),
        ('[[fuzz]]\nspec = "pendulum-stabilize"\nhorizon = 0\n', "horizon must be"),
    ],
)
def test_bad_config_is_one_line_and_exit_code_2(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SdabError, match=message) as err:
        C.load_config(path)
    assert err.value.exit_code == 2
    assert main(["certify", str(path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_budget_argument():
    cfg = C.load_config()
    assert C.resolve_budget(cfg, "demo").name == "demo"
    assert C.resolve_budget(cfg, "1e6").steps == 10**6
    with pytest.raises(SdabError, match="expected a number of steps"):
        C.resolve_budget(cfg, "lots")


def test_default_config_lists_only_existing_agents():
    cfg = C.load_config(None, {"agents_dir": str(ROOT / "reports" / "agents")})
    assert cfg.checks and cfg.fuzz
    assert all(Path(a).is_file() for t in cfg.fuzz for a in t["agents"])
    audits = campaign.configured_agents(cfg)
    assert all(Path(a["agent"]).is_file() for a in audits)
    assert {a["enforce"] for a in audits} == {"lin", "pwl", "hyp", None}


def test_bench_certify_measures_both_sides_in_one_run():
    result = C.bench_certify(steps=200, n_envs=2)
    for row in result["rows"]:
        assert row["checked_steps"] > 0 and row["raw_steps"] > 0
        assert row["ratio"] == pytest.approx(row["checked_steps_per_s"] / row["raw_steps_per_s"])


@pytest.mark.slow
def test_demo_budget_passes_on_the_shipped_defaults(tmp_path):
    """What `make demo` runs, with its output redirected (minutes; run with -m slow)."""
    cfg = C.load_config(None, {"out": str(tmp_path / "out"), "agents_dir": str(ROOT / "reports" / "agents")})
    cert = C.certify(cfg, budget="demo", quiet=True)
    assert cert.passed, cert.data["summary"]
    assert {c["kind"] for c in cert.data["checks"]} == {"prove", "check", "fuzz-rollouts", "fuzz-states", "audit"}


# -- no pass without evidence (issue 13.2) ------------------------------------------------------------------
def test_a_sampled_check_with_no_executed_step_fails_as_no_evidence():
    from sdab_verify.certify.certificate import entry, sampled_entry
    from sdab_verify.certify.render import check_line

    empty = {
        k: 0
        for k in (
            "examples",
            "steps",
            "refusals",
            "violations",
            "outside_action_space",
            "reference_checks",
            "reference_disagreements",
        )
    }
    e = sampled_entry("fuzz-states/x/lin", "fuzz-states", empty, None, True, seconds=0.0)
    assert not e["passed"] and e["no_evidence"] and e["p_upper_95"] is None
    assert "no evidence" in check_line(e) and "FAILED" in check_line(e)
    audit = entry("audit/x/a", "audit", True, required=True, steps=0, violations=0)
    assert not audit["passed"]
    assert entry("check/x/lin", "check", True, required=True)["passed"]  # a proof needs no steps


def test_a_policy_whose_every_action_is_refused_has_no_evidence(tmp_path):
    def nan_policy(obs):
        return np.full((obs.shape[0], 1), np.nan, np.float32)

    result = C.certify_policy(
        "pendulum-stabilize", nan_policy, steps=200, horizon=20, max_envs=1, output_dir=tmp_path / "out"
    )
    assert result["steps"] == 0 and result["refusals"] > 0
    assert not result["passed"] and result["reason"].startswith("no evidence")


@pytest.mark.parametrize("budget", ["0", "-5", "nan", "0.5"])
def test_a_budget_of_nothing_is_exit_2_one_line(budget, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the error certificate goes to ./.sdab/certify
    with pytest.raises(SdabError, match="budget"):
        C.resolve_budget(C.load_config(), budget)
    assert main(["certify", "--budget", budget]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize(
    "text",
    [
        "[budget.default]\nsteps = 0\n",
        "[budget.x]\nsteps = 5\nstate_examples = 0\n",
        "[budget.x]\nsteps = 5\naudit_episodes = -1\n",
        "workers = -1\n",
        'backend = "slurm"\n',
        "[audit]\nepisodes = 0\n",
    ],
)
def test_config_amounts_must_be_positive(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(SdabError) as err:
        C.load_config(path)
    assert err.value.exit_code == 2


# -- output locations: a pip-installed user, no repository paths (issue 14.3) ---------------------------------
def test_packaged_config_refers_to_no_repository_path(tmp_path, monkeypatch):
    from importlib.resources import files

    assert "reports/" not in (files("sdab_verify") / "certify_default.toml").read_text()
    monkeypatch.chdir(tmp_path)  # anywhere but a checkout
    cfg = C.load_config()
    assert cfg.output_dir == Path(".sdab/certify") and cfg.certificate == Path(".sdab/certify/certificate")
    assert cfg.agents_dir is None and not any(t["agents"] for t in cfg.fuzz)
    assert all("agent" not in t["policies"] and t["notes"] for t in cfg.fuzz if t["spec"].startswith("pendulum"))
    assert campaign.configured_agents(cfg) == []
    out = C.load_config(None, {"out": "x"})
    assert out.output_dir == Path("x") and out.certificate == Path("x/certificate")
    with pytest.raises(SdabError, match="agents directory not found"):
        C.load_config(None, {"agents_dir": str(tmp_path / "missing")})


def test_out_puts_every_file_there_and_nothing_in_the_working_directory(tmp_path, monkeypatch, capsys):
    text = textwrap.dedent("""
        workers = 1
        [budget.default]
        steps = 100
        state_examples = 2
        [prove]
        enabled = false
    """) + textwrap.dedent(PENDULUM_LIN)
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "c.toml").write_text(text)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["certify", str(tmp_path / "cfg" / "c.toml"), "--out", str(tmp_path / "result")]) == 0
    assert list(work.iterdir()) == []
    assert {p.name for p in (tmp_path / "result").iterdir()} >= {
        "certificate.json",
        "certificate.md",
        "certificate.junit.xml",
    }
    captured = capsys.readouterr()
    assert str(tmp_path / "result" / "certificate.json") in captured.out


# -- progress and the closing summary (issues 16, 17.2) -----------------------------------------------------
def test_progress_is_one_line_per_stage_in_logs_and_the_end_states_what_was_shown(tmp_path, capsys):
    path = _config(tmp_path, PENDULUM_LIN, steps=200, state_examples=2, extra=CHECK_STAGE)
    assert main(["certify", str(path)]) == 0
    captured = capsys.readouterr()
    stage_lines = [line for line in captured.err.splitlines() if line.startswith("[certify")]
    for stage in ("prove", "check", "fuzz", "audit"):
        assert sum(f"] {stage}: " in line for line in stage_lines) == 1, (stage, stage_lines)
    assert "\r" not in captured.err  # no live line outside a terminal
    out = captured.out
    assert "informational (recorded, not required):" in out
    info = next(line for line in out.splitlines() if "check/pendulum-stabilize/pwl" in line)
    assert "FAILED" not in info and "counterexample: anchor-feasible[0]" in info
    assert "check: 1 of 1 required (spec, rescaler) pairs proved" in out
    assert (
        "fuzz: 2 checks" in out
        and "no action outside its bounds" in out
        and out.rstrip().splitlines()[-1].startswith("PASSED")
    )


def test_live_progress_line_has_an_eta_on_a_terminal():
    import io

    from sdab_verify.certify.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    stream = Terminal()
    progress = Progress(stream=stream)
    progress.start("fuzz", 100, "shards")
    progress.stages["fuzz"].started -= 10  # 10 s in, 25 % done
    progress.advance("fuzz", 25, count=1, count_total=4)
    assert "fuzz 25% (1/4 shards)" in progress.status() and "ETA 30s" in progress.status()
    progress.finish("fuzz", "done")
    assert "\r" in stream.getvalue() and "fuzz: done" in stream.getvalue()


def test_informational_audits_read_as_findings_not_failures():
    from sdab_verify.certify.certificate import entry
    from sdab_verify.certify.render import check_line, junit

    baseline = entry(
        "audit/pendulum-stabilize/sac_none_seed0",
        "audit",
        False,
        required=False,
        steps=1000,
        examples=5,
        violations=588,
        max_violation=2.8,
        mode="monitor",
    )
    line = check_line(baseline)
    assert "FAILED" not in line and "informational" in line and "588 violating steps of 1000" in line
    assert "max violation 0" not in line and 'failures="0"' in junit([baseline])


# -- interrupted runs leave nothing running (issue 13.7) ------------------------------------------------------
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_workers_and_leaves_an_incomplete_certificate(tmp_path, signum):
    psutil = pytest.importorskip("psutil")
    path = _config(tmp_path, PENDULUM_LIN, steps=10**7, state_examples=10**5)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sdab_verify.cli", "certify", str(path), "--workers", "2"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        parent = psutil.Process(proc.pid)
        deadline, workers = time.monotonic() + 120, []
        while time.monotonic() < deadline and len(workers) < 2:
            workers = [c for c in parent.children(recursive=True) if "spawn_main" in " ".join(c.cmdline())]
            time.sleep(0.5)
        assert len(workers) >= 2, "the campaign never started its workers"
        children = parent.children(recursive=True)
        time.sleep(2.0)  # the workers are fuzzing
        assert proc.poll() is None
        proc.send_signal(signum)
        assert proc.wait(60) == 128 + signum
        gone, alive = psutil.wait_procs(children, timeout=10)
        assert not alive, f"left running: {alive}"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    data = json.loads((tmp_path / "certificate.json").read_text())
    assert data["passed"] is False and data["incomplete"] is True and signal.Signals(signum).name in data["reason"]
    assert "INCOMPLETE" in (tmp_path / "certificate.md").read_text()
    assert b"Traceback" not in proc.stderr.read()


# -- the Ray backend (issue 18) -----------------------------------------------------------------------------
@pytest.mark.slow
def test_ray_backend_gives_the_same_certificate_as_the_process_backend(tmp_path):
    """A sharded campaign on a local Ray instance (127.0.0.1, 2 CPUs) vs spawned processes, same seeds."""
    pytest.importorskip("ray")
    fuzz = (
        PENDULUM_LIN
        + """
    [[fuzz]]
    spec = "lunar-stabilize"
    rescale = ["hyp"]
    anchor_fallback = "clip"
    horizon = 30
    max_envs = 2
    """
    )
    path = _config(tmp_path, fuzz, steps=3000, state_examples=30, extra=CHECK_STAGE, top="shard_steps = 500\n")
    contents = {}
    for backend in ("process", "ray"):
        out = tmp_path / backend
        cfg = C.load_config(path, {"backend": backend, "workers": 2, "out": str(out)})
        cert = C.certify(cfg, quiet=True)
        assert cert.passed and cert.data["timing"]["backend"] == backend
        assert all(c["shards"] > 1 for c in cert.data["checks"] if c["kind"] == "fuzz-rollouts")
        contents[backend] = _content(out / "certificate.json")
        contents[backend]["config"].pop("output_dir")
    assert contents["ray"] == contents["process"]


# -- audits: the config chooses the mode, never the agent file (issue 13.1) -------------------------------------
def test_audit_mode_is_chosen_by_the_config(tmp_path):
    agents = ROOT / "reports" / "agents"
    if not (agents / "pendulum" / "pendulum-stabilize" / "bsac_lin_seed0.zip").is_file():
        pytest.skip("the shipped pendulum agents are not in this checkout")
    extra = """
        [budget.default]
        steps = 1
        audit_episodes = 1
        audit_max_steps = 5
        [[audit.agents]]
        agent = "{agents}/pendulum/pendulum-stabilize/bsac_lin_seed0.zip"
        enforce = "lin"
        [[audit.agents]]
        glob = "{agents}/pendulum/pendulum-stabilize/*_seed0.zip"
    """
    path = tmp_path / "c.toml"
    path.write_text(f'out = "{tmp_path / "out"}"\nworkers = 1\n[prove]\nenabled = false\n' + textwrap.dedent(extra))
    cfg = C.load_config(path, {"agents_dir": str(agents)})
    found = {Path(a["agent"]).stem: a for a in campaign.configured_agents(cfg)}
    assert found["bsac_lin_seed0"]["enforce"] == "lin"  # the first entry wins
    assert found["sac_none_seed0"]["enforce"] is None and found["bsac_hyp_seed0"]["enforce"] is None
    cfg.audit["agents"] = cfg.audit["agents"][:1]
    cert = C.certify(cfg, quiet=True)
    audit = cert.check("audit/pendulum-stabilize/bsac_lin_seed0")
    assert audit["required"] and audit["mode"] == "enforced" and audit["passed"] and audit["steps"] == 5
    assert "enforce lin" in audit["mode_source"]
    for bad in ('enforce = "nope"', 'anchor_fallback = "clip"'):
        path.write_text(f'[[audit.agents]]\nglob = "*.zip"\n{bad}\n')
        with pytest.raises(SdabError, match="audit.agents"):
            campaign.configured_agents(C.load_config(path))


@pytest.mark.parametrize("argv", [["--address", "auto"], ["--workers", "-1"], ["--agents", "/nonexistent/agents"]])
def test_bad_cli_options_are_exit_2_one_line(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an error certificate goes to ./.sdab/certify
    assert main(["certify", *argv]) == 2
    assert capsys.readouterr().err.count("\n") == 1


# -- passes that rest on no evidence (adversarial inputs) ---------------------------------------------------------
_DRIFTING_SPEC = """
import os, pathlib
import sympy as sp
from sdab_verify.spec import Spec
c, s, w = sp.symbols("c s w", real=True)
_count = pathlib.Path({counter!r})
n = int(_count.read_text()) if _count.exists() else 0
_tmp = _count.with_name(f"{{_count.name}}.{{os.getpid()}}")  # atomic: two workers load at once
_tmp.write_text(str(n + 1))
os.replace(_tmp, _count)
# the same within one load (a load runs the module twice), another bound on the next load
SPEC = Spec(name="drifting-pendulum", env_id="Pendulum-v1", obs=[c, s, w], obs_low=[-1, -1, -8],
            obs_high=[1, 1, 8], act_low=[-2], act_high=[2], lower=[sp.Integer(-2)],
            upper=[sp.Rational(2) - sp.Rational(n // 2, 10)])
"""


def _drifting_spec(tmp_path: Path) -> str:
    path = tmp_path / "drifting.py"
    path.write_text(_DRIFTING_SPEC.format(counter=str(tmp_path / "loads.txt")))
    return str(path)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_spec_built_differently_in_two_places_fails_the_certificate(tmp_path, capsys, workers):
    """Was a pass: each load of the module was consistent, but the campaign checked, fuzzed and
    replayed a different spec in each place (a module reading a counter file; random or the time alike)."""
    spec = _drifting_spec(tmp_path)
    fuzz = f'\n[[fuzz]]\nspec = "{spec}"\nrescale = ["lin"]\nhorizon = 10\nmax_envs = 1\nstates = false\n'
    extra = f'\n[[check]]\nspec = "{spec}"\nrescale = ["lin"]\n'
    path = _config(tmp_path, fuzz, steps=50, extra=extra)
    # with 2 workers, two concurrent loads may also interleave inside one load: refused by load itself
    refused = "drifting-pendulum.*(built differently in two places|builds a different spec each time)"
    with pytest.raises(SdabError, match=refused) as err:
        C.certify(C.load_config(path, {"workers": workers}), quiet=True)
    assert "\n" not in str(err.value)
    data = json.loads((tmp_path / "certificate.json").read_text())
    assert data["passed"] is False and "drifting-pendulum" in data["error"]
    capsys.readouterr()
    assert main(["certify", str(path), "--workers", str(workers)]) == 2
    last = capsys.readouterr().err.splitlines()[-1]
    assert last.startswith("sdab: ") and re.search(refused, last)


def test_a_pure_spec_file_records_one_built_hash(tmp_path):
    spec = tmp_path / "pure.py"
    spec.write_text(_DRIFTING_SPEC.format(counter=str(tmp_path / "loads.txt")).replace("n // 2", "0"))
    fuzz = f'\n[[fuzz]]\nspec = "{spec}"\nrescale = ["lin"]\nhorizon = 10\nmax_envs = 1\nstates = false\n'
    cert = C.certify(
        _config(tmp_path, fuzz, steps=50, extra=f'\n[[check]]\nspec = "{spec}"\nrescale = ["lin"]\n'), quiet=True
    )
    assert cert.passed
    from sdab_verify.spec import load

    assert cert.data["hashes"]["built"] == {"drifting-pendulum": load(str(spec)).built_hash}
    assert cert.check("check/drifting-pendulum/lin")["built_hash"] == load(str(spec)).built_hash


_KILLS_WORKERS_SPEC = """
import os, signal
import sympy as sp
from sdab_verify.spec import Spec
if os.environ.get("SDAB_TEST_CAMPAIGN_PID") not in (None, str(os.getpid())):
    os.kill(os.getpid(), signal.SIGKILL)  # a worker dies (as under the OOM killer) while loading the spec
c, s, w = sp.symbols("c s w", real=True)
SPEC = Spec(name="deadly-pendulum", env_id="Pendulum-v1", obs=[c, s, w], obs_low=[-1, -1, -8],
            obs_high=[1, 1, 8], act_low=[-2], act_high=[2], lower=[sp.Integer(-2)], upper=[sp.Integer(2)])
"""


def test_a_worker_killed_mid_campaign_is_a_one_line_failure_not_a_traceback(tmp_path, monkeypatch, capsys):
    """Was a traceback (BrokenProcessPool) and a certificate saying 'interrupted' at best."""
    spec = tmp_path / "deadly.py"
    spec.write_text(_KILLS_WORKERS_SPEC)
    monkeypatch.setenv("SDAB_TEST_CAMPAIGN_PID", str(os.getpid()))
    fuzz = f'\n[[fuzz]]\nspec = "{spec}"\nrescale = ["lin"]\nhorizon = 10\nmax_envs = 1\nstates = false\n'
    path = _config(tmp_path, fuzz, steps=50)
    assert main(["certify", str(path), "--workers", "2"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("sdab: ") and "fuzz-rollouts/deadly-pendulum/lin#0: BrokenProcessPool" in err[-1]
    data = json.loads((tmp_path / "certificate.json").read_text())
    assert data["passed"] is False and data["exit_code"] == 1 and "BrokenProcessPool" in data["error"]


def test_a_task_that_raises_is_a_failure_naming_the_task(tmp_path, monkeypatch, capsys):
    import sdab_verify.check as check_module

    def broken(*args, **kwargs):
        raise RuntimeError("the checker crashed\nsecond line")

    monkeypatch.setattr(check_module, "check", broken)
    path = _config(tmp_path, PENDULUM_LIN, steps=50, extra=CHECK_STAGE)
    with pytest.raises(SdabError, match=r"^check/pendulum-stabilize/lin: RuntimeError: the checker crashed$") as err:
        C.certify(path, quiet=True)
    assert err.value.exit_code == 1
    data = json.loads((tmp_path / "certificate.json").read_text())
    assert data["passed"] is False and "the checker crashed" in data["error"]


def test_two_fuzz_entries_for_one_spec_and_rescaler_are_refused_not_merged_away(tmp_path):
    """Was a pass: both entries made the check fuzz-rollouts/pendulum-stabilize/pwl and the second
    replaced the first, so the first entry's settings (here: no anchor fallback, whose refusals of a
    valid action fail) were never fuzzed."""
    fuzz = """
        [[fuzz]]
        spec = "pendulum-stabilize"
        rescale = ["pwl"]
        horizon = 10
        max_envs = 1
        [[fuzz]]
        spec = "pendulum-stabilize"
        rescale = ["pwl", "lin"]
        anchor_fallback = "clip"
        horizon = 10
        max_envs = 1
    """
    with pytest.raises(SdabError, match=r"fuzz\[1\].*fuzz-rollouts/pendulum-stabilize/pwl.*fuzz\[0\]") as err:
        C.certify(_config(tmp_path, fuzz, steps=50, state_examples=3), quiet=True)
    assert err.value.exit_code == 2
    assert json.loads((tmp_path / "certificate.json").read_text())["passed"] is False


def test_a_sampled_entry_with_a_counted_violation_never_passes():
    from sdab_verify.certify.certificate import COUNTS, sampled_entry

    for key in ("violations", "outside_action_space", "reference_disagreements"):
        total = {k: 0 for k in COUNTS} | {"steps": 100, "examples": 5, key: 1}
        e = sampled_entry("fuzz-rollouts/x/lin", "fuzz-rollouts", total, -0.1, True, seconds=0.0)
        assert not e["passed"] and e["p_upper_95"] is None, key


@pytest.mark.parametrize(
    "text, message",
    [
        ("[prove]\ngroups = []\n", "prove.groups"),  # was a pass: 'prove: 0 obligations, all proved'
        ('[prove]\ngroups = ["lin", "nope"]\n', "prove.groups"),
        ('[prove]\nenabled = "no"\n', "prove.enabled"),
        ("[prove]\ncolor = 1\n", "prove: unknown key"),
        ("[audit]\ncolor = 1\n", "audit: unknown key"),
    ],
)
def test_a_prove_stage_that_would_decide_nothing_is_refused(tmp_path, text, message):
    _assert_config_refused(tmp_path, text, message)


def _assert_config_refused(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(SdabError, match=message) as err:
        C.load_config(path)
    assert err.value.exit_code == 2


@pytest.mark.parametrize(
    "text, message",
    [  # each was silently nothing: no check, no fuzz, or a typo'd key ignored
        ('[[check]]\nspec = "pendulum-stabilize"\nrescale = []\n', "check\\[0\\]: checks nothing"),
        ('[[check]]\nspec = "pendulum-stabilize"\nrescales = ["pwl"]\n', "check\\[0\\]: unknown key"),
        ('[[fuzz]]\nspec = "pendulum-stabilize"\nrescale = []\n', "fuzz\\[0\\]: rescale"),
        ('[[fuzz]]\nspec = "pendulum-stabilize"\npolicies = []\n', "fuzz\\[0\\]: policies"),
    ],
)
def test_config_entries_that_run_nothing_are_refused(tmp_path, text, message):
    _assert_config_refused(tmp_path, text, message)


class _ResetRaises:
    """An environment whose reset raises (a broken user env)."""

    def __new__(cls):
        import gymnasium as gym

        class Broken(gym.Wrapper):
            def reset(self, **kwargs):
                raise RuntimeError("reset broke")

        return Broken(gym.make("Pendulum-v1"))


def _raising_policy(obs):
    raise ValueError("policy broke")


@pytest.mark.parametrize(
    "policy, env_factory, detail",
    [
        (lambda obs: np.zeros((obs.shape[0], 1), np.float32), _ResetRaises, "reset broke"),
        (_raising_policy, None, "policy broke"),
    ],
)
def test_an_env_or_policy_that_raises_is_a_failing_check_with_its_case(tmp_path, policy, env_factory, detail):
    """Was a traceback: the search recorded the error as a failure, then cutting the case down and
    replaying it for the case file ran it again outside any guard."""
    kwargs = {"env_factory": env_factory} if env_factory else {}
    e = C.certify_policy(
        "pendulum-stabilize", policy, steps=100, horizon=10, max_envs=3, output_dir=tmp_path / "out", **kwargs
    )
    assert not e["passed"] and detail in e["counterexample"]["summary"]
    assert e["counterexample"]["events"][0]["kind"] == "error"
    assert Path(e["counterexample"]["case"]).is_file()


def test_states_outside_the_declared_domain_are_counted(tmp_path):
    """A user environment whose states leave the spec's domain (here θ̇ = 50 > 8: the check's proofs
    cover [-8, 8] only) is executed and monitored, and the entry says how often."""
    import gymnasium as gym

    class Outside(gym.Wrapper):
        def _out(self, obs):
            obs = obs.copy()
            obs[2] = 50.0
            return obs

        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            return self._out(obs), info

        def step(self, action):
            obs, *rest = self.env.step(action)
            return (self._out(obs), *rest)

    e = C.certify_policy(
        "pendulum-stabilize",
        lambda obs: np.zeros((obs.shape[0], 1), np.float32),
        env_factory=lambda: Outside(gym.make("Pendulum-v1")),
        steps=100,
        horizon=10,
        max_envs=1,
        output_dir=tmp_path / "out",
    )
    assert e["steps"] > 0 and e["outside_domain"] == e["steps"]
    inside = C.certify_policy("pendulum-stabilize", steps=100, horizon=10, max_envs=1, output_dir=tmp_path / "out")
    assert inside["steps"] > 0 and inside["outside_domain"] == 0


def test_an_audit_entry_that_matches_no_agent_is_noted(tmp_path):
    """Was silent: an enforced audit group whose glob matched nothing (renamed agents) simply
    disappeared from a certificate whose other audits ran."""
    from sdab_verify.certify.progress import Progress
    from sdab_verify.certify.stage import Context

    agents = tmp_path / "agents" / "pendulum" / "pendulum-stabilize"
    agents.mkdir(parents=True)
    (agents / "bsac_lin_seed0.zip").write_bytes(b"")  # listed only: nothing is loaded here
    path = tmp_path / "c.toml"
    path.write_text(
        '[[audit.agents]]\nglob = "{agents}/*/*/*_lin_seed*.zip"\nenforce = "lin"\n'
        '[[audit.agents]]\nglob = "{agents}/*/*/*_hyp_seed*.zip"\nenforce = "hyp"\n'
    )
    cfg = C.load_config(path, {"agents_dir": str(tmp_path / "agents"), "out": str(tmp_path / "out")})
    ctx = Context(cfg, C.resolve_budget(cfg, None), cfg.output_dir, Progress(True))
    assert len(campaign.AuditStage().tasks(ctx)) == 1
    (note,) = [s["reason"] for s in ctx.skipped if s["stage"] == "audit"]
    assert "audit.agents[1]" in note and "enforce hyp" in note and "_hyp_seed" in note


def test_bad_input_never_leaves_an_old_passing_certificate(tmp_path):
    """Was: a bad --budget, or a config that did not parse, exited 2 before the marker was written,
    so the previous run's passing certificate stayed in place for CI to read."""
    path = _config(tmp_path, PENDULUM_LIN, steps=100, state_examples=2)
    assert C.certify(path, quiet=True).passed
    cert = tmp_path / "certificate.json"
    assert main(["certify", str(path), "--budget", "lots"]) == 2
    data = json.loads(cert.read_text())
    assert data["passed"] is False and "--budget" in data["error"]

    out = tmp_path / "ci"
    good = C.load_config(path, {"out": str(out)})
    assert C.certify(good, quiet=True).passed
    broken = tmp_path / "broken.toml"
    broken.write_text("seed = [\n")
    assert main(["certify", str(broken), "--out", str(out)]) == 2
    data = json.loads((out / "certificate.json").read_text())
    assert data["passed"] is False and "invalid TOML" in data["error"]


def test_a_trace_that_cannot_be_written_does_not_lose_the_failure(tmp_path, monkeypatch):
    """Was a traceback: a planted bug executing an action of the wrong shape was caught, but writing
    its Rerun trace raised, and the failing check was lost. The trace writer now copes with that
    shape, so its failure is planted too (any exception from the writer)."""
    from sdab_verify.certify import certificate

    def broken_writer(*args, **kwargs):
        raise ValueError("planted: the trace cannot be written")

    monkeypatch.setattr(certificate, "_write_trace", broken_writer)
    monkeypatch.setattr(
        wrappers.BoundedActionWrapper, "executed_action", lambda self, a, low, high: np.zeros(2, self._env_dtype)
    )
    e = C.certify_policy(
        "pendulum-stabilize",
        lambda obs: np.zeros((obs.shape[0], 1), np.float32),
        steps=100,
        horizon=10,
        max_envs=1,
        output_dir=tmp_path / "out",
    )
    ce = e["counterexample"]
    assert not e["passed"] and Path(ce["case"]).is_file()
    assert ce["trace"] is None and "ValueError" in ce["trace_error"]


def test_a_worker_running_other_code_fails_the_campaign(tmp_path, monkeypatch):
    """Was unchecked: on a Ray cluster (--address) a worker may import another installed sdab-verify
    (or other dependency versions) than the campaign process whose code the certificate hashes."""
    calls = []

    def identity():
        calls.append(1)
        return "campaign-code" if len(calls) == 1 else "other-code"  # the campaign's first, then a worker's

    monkeypatch.setattr(campaign, "worker_identity", identity)
    with pytest.raises(SdabError, match=r"fuzz-rollouts/pendulum-stabilize/lin#0: ran other code") as err:
        C.certify(_config(tmp_path, PENDULUM_LIN, steps=50, state_examples=2), quiet=True)
    assert err.value.exit_code == 1
    assert json.loads((tmp_path / "certificate.json").read_text())["passed"] is False


def test_a_check_that_decided_no_obligation_is_not_proved(tmp_path, monkeypatch):
    """all([]) is True: a check result with no obligation read as 'proved' (defence in depth: no
    shipped rescaler has none, a checker regression could)."""
    import dataclasses

    import sdab_verify.check as check_module

    real = check_module.check
    monkeypatch.setattr(check_module, "check", lambda *a, **k: dataclasses.replace(real(*a, **k), obligations=[]))
    cert = C.certify(_config(tmp_path, "", extra=CHECK_STAGE), quiet=True)
    entry = cert.check("check/pendulum-stabilize/lin")
    assert not entry["passed"] and not cert.passed


def test_a_prove_stage_that_decided_nothing_is_not_proved(tmp_path, monkeypatch):
    import sdab_verify.prove as prove_module

    monkeypatch.setattr(prove_module, "prove", lambda **kw: prove_module.ProveResult([], [], 0.0, True))
    path = _config(tmp_path, PENDULUM_LIN, steps=50, state_examples=2)
    cfg = C.load_config(path)
    cfg.prove["enabled"] = True
    cert = C.certify(cfg, quiet=True)
    assert not cert.check("prove")["passed"] and not cert.passed


def test_the_junit_file_fails_whenever_the_certificate_does(tmp_path):
    """Was green: a certificate with no required check (passed: false), or an incomplete one whose
    listed checks passed, wrote a JUnit file with 0 failures -- what a CI test report shows."""
    from sdab_verify.certify.certificate import entry

    info = entry("check/x/pwl", "check", False, required=False, spec="x", rescale="pwl")
    ok = entry("check/x/lin", "check", True, required=True, spec="x", rescale="lin")
    for checks, complete in (([info], True), ([ok], False)):
        data = C.build_certificate(
            [dict(c) for c in checks],
            source="t",
            sha256="0" * 64,
            seed=0,
            output_dir=str(tmp_path),
            budget={"name": "t", "steps": 1},
        )
        if not complete:
            data.update(passed=False, complete=False, reason="interrupted")
        paths = C.write_certificate(data, tmp_path / "cert")
        assert not data["passed"]
        suite = ET.parse(paths["junit"]).getroot().find("testsuite")
        assert int(suite.get("failures")) >= 1
