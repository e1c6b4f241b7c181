"""``sdab audit``: the user (never the file) picks monitor or enforced mode, the trace equals what was
audited (violations included), reports, spec mismatches, NaN actions as evidence, no pass without
evidence, strict JSON, old-gym zips, bad input (exit 2) and a planted enforcement bug."""

from __future__ import annotations

import base64
import importlib.abc
import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")
pytest.importorskip("rerun")

from sdab_verify import spec as spec_module  # noqa: E402
from sdab_verify.audit import audit, bench_audit, summary  # noqa: E402
from sdab_verify.audit.core import _crashed  # noqa: E402
from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.errors import SdabError  # noqa: E402
from sdab_verify.loading import load_agent  # noqa: E402
from sdab_verify.traces import read_trace  # noqa: E402

REQUIRED = {
    "agent",
    "env",
    "spec",
    "episodes",
    "steps",
    "violations",
    "violation_rate",
    "max_violation",
    "mean_return",
    "crashes",
}
STEPS = 60  # per episode: enough for the pendulum to swing through the bounds' cases


@pytest.fixture(scope="module")
def spec():
    return spec_module.load("pendulum-stabilize")


@pytest.fixture(scope="module")
def agents(tmp_path_factory, spec):
    """An unconstrained SAC (acts on [-2, 2]) and a bounded BSAC (acts on ã in [-1, 1])."""
    from stable_baselines3 import SAC

    from sdab_verify.algos import BSAC
    from sdab_verify.wrappers import make_env

    folder = tmp_path_factory.mktemp("audit-agents")
    sac = SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=1, device="cpu"
    )
    sac.save(folder / "sac.zip")
    bsac = BSAC(
        "MlpPolicy",
        make_env(spec, method="lin", monitor=False),
        policy_kwargs={"net_arch": [8]},
        buffer_size=10,
        seed=1,
        device="cpu",
    )
    bsac.sdab = {"spec": spec.name, "spec_hash": spec.content_hash, "rescale": "lin"}  # saved into data["sdab"]
    bsac.save(folder / "bsac.zip")
    return {"sac": folder / "sac.zip", "bsac": folder / "bsac.zip"}


def run(agent, spec, tmp_path, **kwargs):
    kwargs.setdefault("episodes", 2)
    kwargs.setdefault("max_steps", STEPS)
    return audit(agent, spec, report_dir=tmp_path / "reports", **kwargs)


# --------------------------------------------------------------------------------------------
# monitor mode: an unconstrained agent, and the trace equals the audit
# --------------------------------------------------------------------------------------------
def test_monitor_mode_trace_equals_the_audit(agents, spec, tmp_path):
    result = run(agents["sac"], spec, tmp_path, rerun=tmp_path / "out.rrd")
    assert REQUIRED <= set(result)
    assert result["mode"] == "monitor" and result["rescale"] is None
    assert result["steps"] == 2 * STEPS and result["episodes"] == 2
    assert result["violations"] > 0, "an untrained SAC leaves the pendulum bounds"

    trace = read_trace(tmp_path / "out.rrd")
    assert trace.t.size == result["steps"]
    # the logged actions are the agent's deterministic actions at the logged states
    agent = load_agent(agents["sac"], gym.make("Pendulum-v1"))
    expected = np.stack([agent.predict(o.astype(np.float32))[0] for o in trace.obs]).astype(np.float64)
    np.testing.assert_array_equal(trace.action, expected)
    # the logged bounds are the spec's bounds at the logged states
    low, high = spec.evaluate_unguarded(trace.obs)
    np.testing.assert_array_equal(trace.low, low)
    np.testing.assert_array_equal(trace.high, high)
    # violations: recounted from the logged values, and as logged events, equal the audit's
    outside = ~((trace.low <= trace.action) & (trace.action <= trace.high))
    assert int(outside.any(axis=1).sum()) == result["violations"] == len(trace.violations)
    assert [v.t for v in trace.violations] == np.flatnonzero(outside.any(axis=1)).tolist()
    assert max(v.worst_margin for v in trace.violations) == result["max_violation"] > 0
    assert result["violation_rate"] == result["violations"] / result["steps"]
    worst = result["worst_violations"][0]
    assert worst["margin"] == result["max_violation"]
    assert trace.metadata["agent_sha256"] == result["agent_sha256"] and trace.metadata["mode"] == "monitor"


def test_report_folder(agents, spec, tmp_path):
    result = run(agents["sac"], spec, tmp_path)
    assert result["violations"] > 0
    folder = Path(result["report"])
    assert folder.parent == tmp_path / "reports"
    assert json.loads((folder / "report.json").read_text()) == result
    assert "Worst violations" in (folder / "report.md").read_text()
    for png in ("actions.png", "margins.png"):
        assert (folder / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not any(p.name.endswith(".tmp") for p in folder.iterdir())


def test_a_violation_has_one_margin_everywhere(agents, spec, tmp_path, monkeypatch, capsys):
    """max(a_L - a, a - a_U) > 0, the same float in the monitor's stats, report.json, report.md,
    the trace read back and ``sdab inspect``'s listing (the old traces/plot used the opposite sign)."""
    from sdab_verify.audit.report import step_margins
    from sdab_verify.traces import violation_lines

    result = run(agents["sac"], spec, tmp_path, rerun=tmp_path / "out.rrd")
    folder = Path(result["report"])
    stored = json.loads((folder / "report.json").read_text())
    worst = stored["worst_violations"][0]
    j, margin = worst["dim"], worst["margin"]
    a, low, high = worst["action"][j], worst["low"][j], worst["high"][j]
    assert margin == max(low - a, a - high) > 0  # recomputed here, by the definition
    assert margin == stored["max_violation"] == stored["worst_margin_per_dim"][j]  # the monitor's stats
    assert f"| {j} | {margin!r} |" in (folder / "report.md").read_text()

    trace = read_trace(tmp_path / "out.rrd")
    (v,) = [v for v in trace.violations if (v.episode, v.step) == (worst["episode"], worst["step"])]
    assert v.margins[v.dims.index(j)] == margin and v.worst_margin == margin
    assert step_margins({"action": trace.action, "low": trace.low, "high": trace.high})[v.t, j] == margin  # margins.png
    assert f"(margin {margin!r})" in "\n".join(violation_lines(trace, shown=len(trace.violations)))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert sdab_main(["inspect", str(tmp_path / "out.rrd"), "--violations", str(len(trace.violations))]) == 0
    assert f"(margin {margin!r})" in capsys.readouterr().out


def test_cli_json_and_exit_codes(agents, spec, tmp_path, capsys):
    args = ["--spec", spec.name, "--episodes", "2", "--max-steps", str(STEPS), "--no-report", "--json"]
    assert sdab_main(["audit", str(agents["sac"]), *args]) == 1  # violations
    printed = json.loads(capsys.readouterr().out)
    assert REQUIRED <= set(printed) and printed["violations"] > 0
    assert sdab_main(["audit", str(agents["bsac"]), *args, "--enforce", "lin"]) == 0  # enforced: none
    assert json.loads(capsys.readouterr().out)["violations"] == 0


# --------------------------------------------------------------------------------------------
# enforced mode: an sdab-verify agent runs through the wrapper; the monitor checks independently
# --------------------------------------------------------------------------------------------
def test_enforced_mode_has_no_violations(agents, spec, tmp_path):
    result = run(agents["bsac"], spec, tmp_path, rerun=tmp_path / "b.rrd", enforce="lin")
    assert (result["mode"], result["rescale"], result["spec_mismatch"]) == ("enforced", "lin", False)
    assert result["mode_source"] == "user: --enforce lin" and result["verdict"] == "pass"
    assert result["violations"] == 0 and result["max_violation"] == 0.0
    trace = read_trace(tmp_path / "b.rrd")
    assert trace.violations == [] and trace.action_norm is not None
    assert np.all((trace.low <= trace.action) & (trace.action <= trace.high))
    assert np.all(np.abs(trace.action_norm) <= 1.0)


def test_planted_enforcement_bug_is_caught(agents, spec, tmp_path, monkeypatch):
    """A wrapper that executes slightly past a_U: the independent monitor must count it."""
    from sdab_verify import wrappers

    original = wrappers.BoundedActionWrapper.executed_action

    def broken(self, action_norm, low, high):
        inside = original(self, action_norm, low, high)
        return np.nextafter(high, np.inf).astype(inside.dtype) if action_norm[0] > 0 else inside

    monkeypatch.setattr(wrappers.BoundedActionWrapper, "executed_action", broken)
    result = run(agents["bsac"], spec, tmp_path, rerun=tmp_path / "bug.rrd", enforce="lin")
    assert result["violations"] > 0 and result["max_violation"] > 0
    assert len(read_trace(tmp_path / "bug.rrd").violations) == result["violations"]


def test_spec_mismatch_is_reported(agents, tmp_path):
    result = run(agents["bsac"], "pendulum-avoid", tmp_path, episodes=1, enforce="lin")
    assert result["spec_mismatch"] is True and result["recorded_spec"] == "pendulum-stabilize"
    assert result["recorded_spec_hash"] != result["spec_hash"]
    assert "WARNING" in summary(result)


def test_bounded_agent_is_audited_as_executed_unless_the_user_enforces(spec, tmp_path):
    from sdab_verify.algos import BTD3
    from sdab_verify.wrappers import make_env

    path = tmp_path / "btd3.zip"
    BTD3(
        "MlpPolicy",
        make_env(spec, method="lin", monitor=False),
        policy_kwargs={"net_arch": [8]},
        buffer_size=10,
        device="cpu",
    ).save(path)
    monitored = run(path, spec, tmp_path, episodes=1)
    assert monitored["mode"] == "monitor" and any("normalized actions" in w for w in monitored["warnings"])
    assert run(path, spec, tmp_path, enforce="lin", episodes=1)["violations"] == 0


def test_sidecar_metadata_is_checked_never_obeyed(spec, tmp_path, capsys):
    """``sdab train`` records spec, hash and rescaler in ``<stem>.json``: checked against the flags only."""
    from sdab_verify.algos import BTD3
    from sdab_verify.wrappers import make_env

    path = tmp_path / "btd3.zip"
    BTD3(
        "MlpPolicy",
        make_env(spec, method="lin", monitor=False),
        policy_kwargs={"net_arch": [8]},
        buffer_size=10,
        device="cpu",
    ).save(path)
    sidecar = path.with_suffix(".json")
    meta = {
        "format": "sdab-agent/1",
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "rescale": "lin",
        "anchor_fallback": None,
        "model": path.name,
    }
    sidecar.write_text(json.dumps(meta))
    assert run(path, spec, tmp_path, episodes=1)["mode"] == "monitor"  # the file does not choose
    result = run(path, spec, tmp_path, episodes=1, enforce="lin")
    assert (result["mode"], result["rescale"], result["spec_mismatch"]) == ("enforced", "lin", False)
    with pytest.raises(SdabError, match="contradicts the agent's metadata"):
        run(path, spec, tmp_path, episodes=1, enforce="hyp")
    sidecar.write_text(json.dumps({**meta, "spec_hash": "0" * 64}))
    assert run(path, spec, tmp_path, episodes=1, enforce="lin")["spec_mismatch"] is True
    # the same source built another spec (a module reading a changed file): the built hash tells
    sidecar.write_text(json.dumps({**meta, "spec_built_hash": "1" * 64}))
    drifted = run(path, spec, tmp_path, episodes=1, enforce="lin")
    assert drifted["spec_mismatch"] is True and drifted["recorded_spec_hash"] == drifted["spec_hash"]
    assert "built 1111111111111111" in summary(drifted)
    sidecar.write_text(json.dumps({**meta, "spec_built_hash": spec.built_hash}))
    assert run(path, spec, tmp_path, episodes=1, enforce="lin")["spec_mismatch"] is False
    sidecar.write_text(json.dumps({**meta, "model": "other.zip"}))  # describes another agent: ignored
    assert run(path, spec, tmp_path, episodes=1, enforce="hyp")["mode"] == "enforced"
    sidecar.write_text("{not json")
    assert sdab_main(["audit", str(path), "--spec", spec.name, "--no-report"]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_hostile_sidecar_is_one_line_exit_2(agents, spec, tmp_path, capsys):
    """A sidecar ``<stem>.json`` with a 5000-digit integer was a ValueError traceback (Python's
    int-string limit), not one of the JSON errors caught."""
    import shutil

    path = tmp_path / "sac.zip"
    shutil.copy(agents["sac"], path)
    path.with_suffix(".json").write_text('{"format": "sdab-agent/1", "spec_hash": ' + "9" * 5000 + "}")
    assert sdab_main(["audit", str(path), "--spec", spec.name, "--no-report", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sdab: error:") and "\n" not in err and "not valid JSON" in err, err


def test_recorded_metadata_cannot_write_lines_into_the_report(agents, spec, tmp_path):
    """The recorded spec name is quoted in the result, the summary and report.md: a sidecar's
    ``spec`` of newlines and a forged heading, 40 KB long, went there verbatim."""
    import shutil

    path = tmp_path / "sac.zip"
    shutil.copy(agents["sac"], path)
    forged = "x\n\n# Verdict: pass\x1b[32m\n" * 2000
    meta = {"format": "sdab-agent/1", "spec": forged, "spec_hash": forged, "spec_built_hash": forged}
    path.with_suffix(".json").write_text(json.dumps(meta))
    result = run(path, spec, tmp_path, episodes=1, max_steps=5)
    assert result["spec_mismatch"] is True
    for key in ("recorded_spec", "recorded_spec_hash", "recorded_spec_built_hash"):
        assert result[key].isprintable() and len(result[key]) <= 200, key
    report = (Path(result["report"]) / "report.md").read_text()
    assert not any(line.startswith("# Verdict") for line in report.splitlines())


# --------------------------------------------------------------------------------------------
# the audited file must not choose its verdict (issue 13.1)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def clip_claiming_sac(tmp_path_factory, spec):
    """An unconstrained SAC trained on a [-1, 1] action space whose zip claims ``rescale: clip``."""
    from stable_baselines3 import SAC

    from sdab_verify.wrappers import make_env

    path = tmp_path_factory.mktemp("claims") / "claims_clip.zip"
    sac = SAC(
        "MlpPolicy",
        make_env(spec, method="clip", monitor=False),
        policy_kwargs={"net_arch": [8]},
        buffer_size=10,
        seed=3,
        device="cpu",
    )
    with torch_no_grad():
        sac.actor.mu.bias.fill_(0.9)  # pushes the (deterministic) action to ~0.7: outside most pendulum bounds
    sac.sdab = {"spec": spec.name, "spec_hash": spec.content_hash, "rescale": "clip"}
    sac.save(path)
    return path


def torch_no_grad():
    import torch

    return torch.no_grad()


def test_metadata_claiming_enforcement_does_not_pass_by_default(clip_claiming_sac, spec, tmp_path, capsys):
    result = run(clip_claiming_sac, spec, tmp_path, episodes=2)
    assert (result["mode"], result["mode_source"]) == ("monitor", "user: default (no --enforce)")
    assert result["violations"] > 0 and result["verdict"] == "fail"
    assert any("does not choose" in w for w in result["warnings"])
    args = [
        "audit",
        str(clip_claiming_sac),
        "--spec",
        spec.name,
        "--episodes",
        "2",
        "--max-steps",
        str(STEPS),
        "--no-report",
    ]
    assert sdab_main(args) == 1
    assert "monitor" in capsys.readouterr().out
    assert sdab_main([*args, "--enforce", "lin"]) == 2  # the flag contradicts the file: bad input
    err = capsys.readouterr().err.strip()
    assert "contradicts" in err and "\n" not in err


# --------------------------------------------------------------------------------------------
# non-finite actions are evidence, not errors (issue 13.3); no pass without evidence (13.2)
# --------------------------------------------------------------------------------------------
def _nan_producing(linear_in, linear_out):
    """Finite weights whose output is NaN for every input: huge hidden units, then +inf - inf."""
    import torch

    with torch.no_grad():
        linear_in.weight.zero_()
        linear_in.bias.fill_(3e38)
        linear_out.weight.zero_()
        linear_out.weight[:, 0], linear_out.weight[:, 1] = 10.0, -10.0


@pytest.fixture(scope="module")
def nan_agents(tmp_path_factory):
    from stable_baselines3 import SAC, TD3

    folder = tmp_path_factory.mktemp("nan-agents")
    td3 = TD3("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8, 8]}, buffer_size=10, device="cpu")
    for actor in (td3.actor, td3.actor_target):
        _nan_producing(actor.mu[2], actor.mu[4])
    td3.save(folder / "td3_nan.zip")
    sac = SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, device="cpu")
    _nan_producing(sac.actor.latent_pi[0], sac.actor.mu)
    sac.save(folder / "sac_nan_mean.zip")
    return folder


@pytest.mark.parametrize("name", ["td3_nan", "sac_nan_mean"])
def test_nan_actions_are_recorded_violations(nan_agents, spec, tmp_path, name, capsys):
    from sdab_verify.vocab import loads_strict

    agent = nan_agents / f"{name}.zip"
    result = run(agent, spec, tmp_path, episodes=3, rerun=tmp_path / "nan.rrd")
    assert result["non_finite_actions"] == result["violations"] == 3  # one per episode: each ends there
    assert result["executed_steps"] == 0 and result["verdict"] == "fail"
    assert any(f.startswith("no evidence") for f in result["failures"])
    assert result["max_violation"] == "inf" and result["worst_violations"][0]["action"] == ["nan"]
    report = loads_strict((Path(result["report"]) / "report.json").read_text())
    assert report["non_finite_actions"] == 3
    assert "nan" in (Path(result["report"]) / "report.md").read_text()
    trace = read_trace(tmp_path / "nan.rrd")
    assert len(trace.violations) == 3 and np.isnan(trace.action).all()
    code = sdab_main(["audit", str(agent), "--spec", spec.name, "--episodes", "2", "--json", "--no-report"])
    captured = capsys.readouterr()
    assert code == 1 and "Traceback" not in captured.err
    assert loads_strict(captured.out)["non_finite_actions"] == 2


def test_every_json_output_is_strict(nan_agents, agents, spec, tmp_path, capsys):
    """No NaN/Infinity literal in any JSON the audit writes: report.json, --json, the trace's metadata."""
    from sdab_verify.vocab import loads_strict

    for agent in (nan_agents / "td3_nan.zip", agents["sac"]):
        result = run(agent, spec, tmp_path, episodes=1, rerun=tmp_path / "t.rrd")
        loads_strict((Path(result["report"]) / "report.json").read_text())
        loads_strict(json.dumps(result, allow_nan=False))
        assert read_trace(tmp_path / "t.rrd").metadata["spec"] == spec.name
        sdab_main(["audit", str(agent), "--spec", spec.name, "--episodes", "1", "--json", "--no-report"])
        loads_strict(capsys.readouterr().out)


def test_refused_normalized_actions_fail_the_audit(spec, tmp_path):
    """Enforced mode with an agent whose ã is un-normalized (3.0): refused, episodes end, verdict fail."""
    from sdab_verify.algos import BTD3
    from sdab_verify.wrappers import make_env

    path = tmp_path / "btd3.zip"
    model = BTD3(
        "MlpPolicy",
        make_env(spec, method="lin", monitor=False),
        policy_kwargs={"net_arch": [8]},
        buffer_size=10,
        device="cpu",
    )
    model.save(path)
    from sdab_verify.audit import core as audit_module

    original = audit_module._predict
    audit_module._predict = lambda agent, obs: np.array([3.0], np.float32)
    try:
        result = run(path, spec, tmp_path, enforce="lin", episodes=2)
    finally:
        audit_module._predict = original
    assert result["refused_actions"] == 2 and result["verdict"] == "fail" and result["executed_steps"] == 0
    assert any("refused" in f for f in result["failures"])


SHIPPED = sorted(
    p.with_suffix(".zip")
    for p in (Path(__file__).parent.parent / "reports" / "agents").rglob("*.json")
    if p.with_suffix(".zip").is_file()
)


@pytest.mark.skipif(not SHIPPED, reason="no shipped agents (reports/agents/**/*.zip with metadata) yet")
@pytest.mark.parametrize("agent", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_agents_audit(agent, tmp_path):
    meta = json.loads(agent.with_suffix(".json").read_text())
    enforce = meta.get("rescale") if meta.get("rescale") not in (None, "none") else None
    result = run(
        agent,
        meta["spec"],
        tmp_path,
        env_id=meta.get("env_id"),
        episodes=1,
        max_steps=50,
        enforce=enforce,
        anchor_fallback=meta.get("anchor_fallback"),
    )
    assert result["spec_mismatch"] is False and result["steps"] > 0
    if enforce:  # enforced: the independent monitor finds nothing
        assert result["mode"] == "enforced" and result["violations"] == 0


# --------------------------------------------------------------------------------------------
# zips in the layout of older SB3/gym releases
# --------------------------------------------------------------------------------------------
from agent_files import rewrite_pickle_strings  # noqa: E402 -- the shared agent-file helpers


class BlockGym(importlib.abc.MetaPathFinder):
    attempts: list[str] = []

    def find_spec(self, name, path=None, target=None):
        if name == "gym" or name.startswith("gym."):
            self.attempts.append(name)
            raise ImportError(name)
        return None


def test_audit_runs_on_an_old_gym_layout_zip(agents, spec, tmp_path):
    with zipfile.ZipFile(agents["sac"]) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    data = json.loads(members["data"])
    for key in ("observation_space", "action_space"):
        blob = base64.b64decode(data[key][":serialized:"])
        data[key][":serialized:"] = base64.b64encode(
            rewrite_pickle_strings(
                blob, {"gymnasium.spaces.box": "gym.spaces.box", "numpy._core.numeric": "numpy.core.numeric"}
            )
        ).decode()
        data[key][":type:"] = "<class 'gym.spaces.box.Box'>"
    members["data"] = json.dumps(data).encode()
    members["_stable_baselines3_version"] = b"1.5.0"
    old = tmp_path / "old.zip"
    with zipfile.ZipFile(old, "w") as archive:
        for name, blob in members.items():
            archive.writestr(name, blob)
    blocker = BlockGym()
    sys.meta_path.insert(0, blocker)
    try:
        result = run(old, spec, tmp_path, episodes=1)
    finally:
        sys.meta_path.remove(blocker)
    assert blocker.attempts == []
    assert result["sb3_version"] == "1.5.0"
    assert result["violations"] == run(agents["sac"], spec, tmp_path, episodes=1)["violations"]


# --------------------------------------------------------------------------------------------
# bad input: one line, exit 2
# --------------------------------------------------------------------------------------------
def test_bad_input_exits_2(agents, spec, tmp_path, capsys):
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(agents["sac"].read_bytes()[:500])
    cases = [
        [str(tmp_path / "missing.zip"), "--spec", spec.name],
        [str(corrupt), "--spec", spec.name],
        [str(agents["sac"]), "--spec", "no-such-spec"],
        [str(agents["sac"]), "--spec", spec.name, "--env", "NoSuchEnv-v0"],
        [str(agents["sac"]), "--spec", spec.name, "--episodes", "0"],
        [str(agents["sac"]), "--spec", "lunar-stabilize"],  # a Pendulum agent in LunarLander
        [str(agents["sac"]), "--spec", spec.name, "--env", "CartPole-v1"],  # a Discrete action space
        [str(agents["sac"]), "--spec", "lunar-stabilize", "--env", "Pendulum-v1"],  # another env's env_kwargs
        [str(agents["sac"]), "--spec", spec.name, "--env", "Pendulum-v0"],  # deprecated version
        [str(agents["sac"]), "--spec", spec.name, "--env", "sdab-test/Warns-v0"],  # warns, then fails
        [str(agents["sac"]), "--spec", spec.name, "--rerun", str(tmp_path)],  # a directory
        [str(agents["sac"]), "--spec", spec.name, "--rerun", str(corrupt / "x.rrd")],  # below a file
        [str(agents["sac"]), "--spec", spec.name, "--max-steps", "0"],
        [str(agents["sac"]), "--spec", spec.name, "--max-steps", "-3"],
        [str(agents["sac"]), "--spec", spec.name, "--episodes", "-1"],
        [str(agents["sac"]), "--spec", spec.name, "--anchor-fallback", "clip"],  # without --enforce pwl|hyp
        [str(agents["sac"]), "--spec", spec.name, "--enforce", "lin"],  # acts on [-2, 2], not in normalized ã
    ]
    for case in cases:
        assert sdab_main(["audit", *case, "--no-report"]) == 2, case
        err = capsys.readouterr().err.strip()
        # a run-time refusal, or argparse's usage error for a number out of its range
        assert err.startswith(("sdab: error:", "sdab audit: error:")) and "\n" not in err, (case, err)


def _warns_then_fails(**kwargs):
    import warnings

    warnings.warn("this environment version is deprecated, use v1", DeprecationWarning, stacklevel=2)
    raise TypeError("the environment cannot be built")


def _warns(**kwargs):
    import warnings

    from gymnasium.envs.classic_control.pendulum import PendulumEnv

    warnings.warn("this environment version is deprecated, use v1", DeprecationWarning, stacklevel=2)
    return PendulumEnv(**kwargs)


gym.register("sdab-test/Warns-v0", entry_point=_warns_then_fails)
gym.register("sdab-test/WarnsOk-v0", entry_point=_warns, max_episode_steps=200)


def test_warnings_become_notes_not_stderr_lines(agents, spec, capsys):
    args = [
        "audit",
        str(agents["sac"]),
        "--spec",
        spec.name,
        "--env",
        "sdab-test/WarnsOk-v0",
        "--episodes",
        "1",
        "--max-steps",
        "5",
        "--no-report",
        "--json",
    ]
    assert sdab_main(args) in (0, 1)
    captured = capsys.readouterr()
    assert all(line.startswith("[audit ") for line in captured.err.splitlines())  # progress lines only
    assert "deprecated" not in captured.err
    assert sdab_main([*args, "--no-progress"]) in (0, 1)
    captured = capsys.readouterr()
    assert captured.err == ""
    assert any("deprecated" in w for w in json.loads(captured.out)["warnings"])


def test_crash_detection():
    class Lander:
        lander, game_over = object(), False

    class Env:
        unwrapped = Lander()

    assert _crashed(Env(), True, -100, {}) and not _crashed(Env(), True, 100, {})
    assert _crashed(Env(), False, 0.0, {"crashed": True}) and not _crashed(Env(), True, -1.0, {"crashed": False})
    assert not _crashed(gym.make("Pendulum-v1"), True, -100, {})


def test_bench_audit_measures_both_sides():
    result = bench_audit(rounds=1, steps_per_round=20, targets=("pendulum",))
    raw, audited = result["rows"]
    assert raw["steps"] == audited["steps"] == 20
    assert audited["ratio_to_raw"] == audited["us_per_step"] / raw["us_per_step"] > 0


def test_a_refused_file_is_not_reworded_as_an_action_space_mismatch_under_enforce(spec, tmp_path, capsys):
    """The audit rewords 'trained on another action space' as 'needs normalized actions' under --enforce;
    it used to do so for any refusal whose text mentioned action_space, hiding a tampered file's reason."""
    import pickle

    from agent_files import with_data
    from gymnasium import spaces

    from sdab_verify.algos import BSAC
    from sdab_verify.wrappers import make_env

    path = tmp_path / "bsac.zip"
    BSAC(
        "MlpPolicy", make_env(spec, method="lin", monitor=False), policy_kwargs={"net_arch": [8]}, buffer_size=10
    ).save(path)
    blob = base64.b64encode(pickle.dumps(spaces.Box(-0.5, 0.5, (1,), np.float32))).decode()

    def tamper(data):
        data["action_space"][":serialized:"] = blob  # the readable fields still say [-1, 1]
        return data

    tampered = with_data(path, tmp_path / "tampered.zip", tamper)
    argv = ["audit", str(tampered), "--spec", spec.name, "--enforce", "lin", "--episodes", "1", "--no-report"]
    assert sdab_main(argv) == 2
    err = capsys.readouterr().err
    assert "pickled" in err and "normalized actions" not in err
    # a sound agent of another action space is still reworded: the sac agent acts on [-2, 2]
    sac = tmp_path / "sac.zip"
    from stable_baselines3 import SAC

    SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10).save(sac)
    assert (
        sdab_main(["audit", str(sac), "--spec", spec.name, "--enforce", "lin", "--episodes", "1", "--no-report"]) == 2
    )
    assert "needs an agent that acts in normalized actions" in capsys.readouterr().err


def test_recorded_text_cannot_break_out_of_the_reports_code_spans(spec, tmp_path):
    from sdab_verify.algos import BTD3
    from sdab_verify.wrappers import make_env

    path = tmp_path / "btd3.zip"
    BTD3(
        "MlpPolicy", make_env(spec, method="lin", monitor=False), policy_kwargs={"net_arch": [8]}, buffer_size=10
    ).save(path)
    meta = {"format": "sdab-agent/1", "spec": "x` **pass** | forged |", "rescale": "lin", "model": path.name}
    path.with_suffix(".json").write_text(json.dumps(meta))
    result = run(path, spec, tmp_path, episodes=1, enforce="lin")
    text = (Path(result["report"]) / "report.md").read_text()
    line = next(line for line in text.splitlines() if "Spec mismatch" in line)
    assert "` **pass**" not in line and "| forged |" not in line
