"""The whole command line under hostile arguments: one stderr line, exit 2, no traceback, no hang.

Every case runs ``sdab_verify.cli.main(argv)`` in-process under a wall-clock alarm (a FIFO read
blocks forever, ``/dev/zero`` never ends), with the working directory a temporary folder (a
default output path must not land in the repository). Holes this table found (each failed
before its fix):

* a certify config or a ``--replay`` case read from a FIFO hung; from ``/dev/zero`` or
  ``/dev/urandom`` it was read without end (``st_size`` of a device is 0, so the size cap never
  applied): MemoryError traceback or a hang;
* ``--replay ''`` ran the whole default campaign (an empty string is falsy);
* ``--agents ''`` certified as if no agents folder was given (the audits silently skipped), and
  ``--out ''`` wrote into the current directory;
* ``--workers 99999999999999999999``: an OverflowError traceback from the process pool;
* a ``[[fuzz]] weight = inf``: a ValueError traceback (inf / inf is NaN steps);
* an empty certify config certified the rescaler proofs alone: PASSED, exit 0, no spec checked;
* ``sdab report --agents FIFO`` (or a device, a file) wrote a report of zero runs, exit 0; ``sdab
  highway-report --agents FIFO --skip-eval`` rewrote the stored summary and its figures, exit 0;
  ``--duration nan``, ``--run-check nan`` / ``-1`` / ``1e999`` (an OverflowError traceback),
  ``--bench-steps -1`` and ``--seeds -1`` were taken;
* ``sdab report --grid FIFO`` hung in the campaign loader;
* a config nested too deeply (``a = [[[...]]]``): a RecursionError traceback;
* ``--replay`` of a malformed case: tracebacks (unknown rescaler, negative seed, a state with other
  keys), a horizon of 1e12 that ran for ever, and exit 0 / 1 read as "no longer fails" / "still
  fails" for a case of another env, a bogus ``anchor_fallback``, a parameter outside the fuzzer's
  ranges, states of the wrong length or a complex dtype;
* ``--backend ray --address 127.0.0.1:1`` waited minutes in ``ray.init``.

Holes in files other helpers own are strict xfails naming the file (they flip to failures when fixed;
the lead has fixed the campaign loader's, the hyperparameter reader's and the shared reader's).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import signal
import stat
import traceback
from pathlib import Path

import pytest

from sdab_verify.cli import COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
AGENT = str(ROOT / "reports/agents/pendulum/pendulum-stabilize/bsac_lin_seed0.zip")
LIMIT_S = 20  # per run; a hang is a failure, not a stuck suite


class _Hang(BaseException):
    """Raised by the alarm: BaseException, so no `except Exception` in the code under test eats it."""


def run_main(argv: list[str], limit: float = LIMIT_S) -> tuple[int | None, str, str, str | None]:
    """``main(argv)`` under an alarm: (exit code, stdout, stderr, what escaped -- 'hang' or a traceback)."""
    out, err = io.StringIO(), io.StringIO()
    escaped = None
    code = None

    def alarm(signum, frame):
        raise _Hang()

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except _Hang:
        escaped = "hang"
    except BaseException as exc:  # noqa: BLE001 - whatever escapes main is the bug under test
        escaped = "".join(traceback.format_exception(exc))[-2000:]
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    return code, out.getvalue(), err.getvalue(), escaped


def assert_one_line_exit_2(argv: list[str], *needles: str, limit: float = LIMIT_S) -> str:
    code, _, err, escaped = run_main(argv, limit)
    assert escaped is None, f"sdab {argv}: {escaped}"
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1, f"sdab {argv}: exit {code}, stderr {lines[:4]}"
    assert "Traceback" not in err and lines[0].startswith("sdab"), lines
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def hostile(tmp_path, monkeypatch):
    """Hostile input paths, and the working directory moved to an empty folder."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    paths = {"dir": tmp_path / "adir", "missing": tmp_path / "missing.toml", "fifo": tmp_path / "fifo"}
    paths["dir"].mkdir()
    os.mkfifo(paths["fifo"])
    (tmp_path / "binary").write_bytes(b"\xff\xfe\x00garbage\x80")
    paths["binary"] = tmp_path / "binary"
    paths["zero"], paths["urandom"] = Path("/dev/zero"), Path("/dev/urandom")
    return {k: str(v) for k, v in paths.items()} | {"tmp": str(tmp_path), "work": str(work)}


INPUTS = ["dir", "missing", "fifo", "zero", "urandom", "binary"]


# -- sdab certify: the config and the replay case are bounded reads of regular files ----------------
@pytest.mark.parametrize("kind", INPUTS)
def test_a_certify_config_that_is_not_a_small_regular_file_is_one_line(hostile, kind):
    assert_one_line_exit_2(["certify", hostile[kind], "--out", hostile["tmp"] + "/out"], hostile[kind])
    assert not Path(hostile["tmp"], "out").exists()


@pytest.mark.parametrize("kind", INPUTS)
def test_a_replay_case_that_is_not_a_small_regular_file_is_one_line(hostile, kind):
    assert_one_line_exit_2(["certify", "--replay", hostile[kind]], hostile[kind])


@pytest.mark.parametrize(
    "option", ["--replay", "--agents", "--out", "--output-dir", "--certificate", "--address", "config"]
)
def test_an_empty_string_is_bad_input_not_a_default(hostile, option):
    """``--replay ''`` ran the default campaign; ``--agents ''`` skipped the audits; ``--out ''`` wrote here."""
    argv = ["certify", ""] if option == "config" else ["certify", option, ""]
    assert_one_line_exit_2([*argv, "--budget", "demo"] if option != "--out" else argv, "empty")
    assert list(Path(hostile["work"]).iterdir()) == []


@pytest.mark.parametrize("workers", ["99999999999999999999", str(2**31), "100000"])
def test_a_worker_count_beyond_any_machine_is_one_line(hostile, workers):
    assert_one_line_exit_2(["certify", "--workers", workers, "--out", hostile["tmp"] + "/out"], "workers")


@pytest.mark.parametrize(
    "numbers",
    [
        *("weight = inf", "weight = nan", "weight = 1e308", "max_envs = 100000000", "horizon = -1"),
        *("max_envs = true", "horizon = 10000000000"),
    ],
)
def test_hostile_numbers_in_a_fuzz_entry_are_one_line(hostile, numbers):
    config = Path(hostile["tmp"], "c.toml")
    config.write_text(f'workers = 1\n[prove]\nenabled = false\n[[fuzz]]\nspec = "pendulum-stabilize"\n{numbers}\n')
    if numbers == "weight = 1e308":  # finite: fine alone; two of them must not overflow the budget's split
        config.write_text(config.read_text() + '[[fuzz]]\nspec = "pendulum-avoid"\nweight = 1e308\n')
        from sdab_verify.certify.campaign import planned_tasks
        from sdab_verify.certify.config import load_config

        tasks = planned_tasks(load_config(config), 10_000)
        steps = [v["steps"] for k, v in tasks["fuzz"].items() if k.startswith("fuzz-rollouts")]
        assert steps == [5000, 5000], steps  # was 1 step each (1e308 / inf = 0): the budget lost
        return
    assert_one_line_exit_2(["certify", str(config), "--out", hostile["tmp"] + "/out"], "fuzz[0]")


@pytest.mark.parametrize("key", ["steps = 1000000000000000000", "state_examples = 100000000000000"])
def test_a_budget_profile_beyond_any_campaign_is_one_line(hostile, key):
    """--budget 1e13 was refused, the same steps in a profile ran (practically) forever."""
    config = Path(hostile["tmp"], "c.toml")
    config.write_text(f'[budget.default]\nsteps = 10\n{key}\n[[fuzz]]\nspec = "pendulum-stabilize"\n')
    if key.startswith("steps"):
        config.write_text(f'[budget.default]\n{key}\n[[fuzz]]\nspec = "pendulum-stabilize"\n')
    assert_one_line_exit_2(["certify", str(config), "--out", hostile["tmp"] + "/out"], "at most")


def test_an_empty_config_certifies_nothing_and_is_refused(hostile):
    """Was PASSED (exit 0) on the rescaler proofs alone: no spec checked, fuzzed or audited."""
    empty = Path(hostile["tmp"], "empty.toml")
    empty.write_text("")
    assert_one_line_exit_2(["certify", str(empty), "--out", hostile["tmp"] + "/out"], "nothing to certify")
    assert not Path(hostile["tmp"], "out").exists()


def test_replay_of_a_case_file_too_large_is_refused_before_it_is_read(hostile):
    big = Path(hostile["tmp"], "big.json")
    with open(big, "wb") as handle:
        handle.truncate(300 * 1024 * 1024)  # sparse
    assert_one_line_exit_2(["certify", "--replay", str(big)], "larger than")


# -- sdab report / highway-report: a missing agents folder is bad input, before anything is written --
@pytest.mark.parametrize("kind", ["fifo", "zero", "binary"])
def test_report_with_an_agents_folder_that_is_not_one_is_exit_2(hostile, kind):
    """An absent folder is a report of no runs (every agent listed missing); a file, FIFO or device is bad input."""
    out = Path(hostile["tmp"], "rep", "r.md")
    assert_one_line_exit_2(["report", "--agents", hostile[kind], "--out", str(out)], "--agents")
    assert not out.exists()


@pytest.mark.parametrize("kind", ["fifo", "binary"])
def test_highway_report_with_an_agents_folder_that_is_not_one_is_exit_2(hostile, kind):
    tmp = hostile["tmp"]
    argv = ["highway-report", "--agents", hostile[kind], "--out", f"{tmp}/hw.md", "--crash-dir", f"{tmp}/c"]
    assert_one_line_exit_2([*argv, "--figures", f"{tmp}/f", "--skip-eval", "--bench-steps", "0"], "--agents")
    assert not Path(tmp, "c").exists() and not Path(tmp, "hw.md").exists()


def test_report_grid_read_from_a_fifo_is_one_line(hostile):
    out = Path(hostile["tmp"], "r.md")
    assert_one_line_exit_2(["report", "--agents", hostile["dir"], "--grid", hostile["fifo"], "--out", str(out)])


# -- other commands' file inputs (the spec, the agent, the trace, hyperparameters, campaigns) ---------
def _file_inputs(h: dict, kind: str) -> dict[str, list[str]]:
    p, tmp = h[kind], h["tmp"]
    return {
        "check SPEC": ["check", p, "--no-env"],
        "check SPEC:NAME": ["check", f"{p}:SPEC", "--no-env"],
        "audit AGENT": ["audit", p, "--spec", "pendulum-stabilize", "--no-report", "--no-progress"],
        "audit --spec": ["audit", AGENT, "--spec", p, "--no-report", "--no-progress"],
        "verify AGENT": ["verify", p, "--spec", "pendulum-stabilize", "--out", f"{tmp}/v", "--no-progress"],
        "verify --spec": ["verify", AGENT, "--spec", p, "--enforce", "lin", "--out", f"{tmp}/v", "--no-progress"],
        "inspect": ["inspect", p, "--no-viewer"],
        "train --spec": [
            "train",
            *("--env", "Pendulum-v1", "--spec", p, "--algo", "bsac", "--rescale", "lin", "--steps", "10"),
            *("--out", f"{tmp}/a", "--runs-dir", f"{tmp}/r", "--no-progress"),
        ],
    }


@pytest.mark.parametrize("kind", INPUTS)
@pytest.mark.parametrize(
    "case",
    ["check SPEC", "check SPEC:NAME", "audit AGENT", "audit --spec", "verify --spec", "inspect", "train --spec"],
)
def test_every_file_input_of_every_command_is_one_line(hostile, kind, case):
    assert_one_line_exit_2(_file_inputs(hostile, kind)[case])


@pytest.mark.parametrize("kind", ["binary", "dir", "missing"])
def test_verify_of_a_non_agent_is_exactly_one_line(hostile, kind):
    assert_one_line_exit_2(_file_inputs(hostile, kind)["verify AGENT"])


@pytest.mark.parametrize(
    "argv_of",
    [
        pytest.param(
            lambda h: ["campaign", h["fifo"], "--plan"],
            id="campaign-fifo",
        ),
        pytest.param(
            lambda h: [
                "train",
                *("--env", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "bsac", "--rescale", "lin"),
                *("--steps", "10", "--hyperparams", h["fifo"], "--out", f"{h['tmp']}/a", "--runs-dir", f"{h['tmp']}/r"),
            ],
            id="train-hyperparams-fifo",
        ),
        pytest.param(lambda h: ["campaign", h["zero"], "--plan"], id="campaign-dev-zero"),
        pytest.param(lambda h: ["campaign", h["binary"], "--plan"], id="campaign-binary"),
    ],
)
def test_campaign_and_hyperparameter_files_are_bounded_reads(hostile, argv_of):
    assert_one_line_exit_2(argv_of(hostile), limit=3)  # a bounded read is instant; the holes hang


def test_train_with_an_empty_hyperparameter_path_is_bad_input(hostile):
    tmp = hostile["tmp"]
    argv = ["train", "--env", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "bsac", "--rescale", "lin"]
    assert_one_line_exit_2([*argv, "--steps", "10", "--hyperparams", "", "--out", f"{tmp}/a", "--runs-dir", f"{tmp}/r"])


# -- env ids of the wrong shape -----------------------------------------------------------------------
@pytest.mark.parametrize("env", ["CartPole-v1", "CarRacing-v3", "NoSuchEnv-v0", "../../etc/passwd"])
def test_an_env_of_the_wrong_shape_is_one_line(hostile, env):
    """A discrete action space, image observations, an unknown or empty id: refused before any work."""
    if env == "CarRacing-v3":
        pytest.importorskip("Box2D")
    tmp = hostile["tmp"]
    audit = ["audit", AGENT, "--spec", "pendulum-stabilize", "--env", env, "--no-report", "--no-progress"]
    assert_one_line_exit_2(audit)
    train = ["train", "--env", env, "--spec", "pendulum-stabilize", "--algo", "bsac", "--rescale", "lin"]
    assert_one_line_exit_2([*train, "--steps", "10", "--out", f"{tmp}/a", "--runs-dir", f"{tmp}/r", "--no-progress"])


# -- numbers: NaN, inf, -1, huge, '' for every numeric option ------------------------------------------
FAST_NUMBERS = {
    "certify": [("--budget", v) for v in ("nan", "inf", "1e999", "-0", "0.5", "")] + [("--workers", "")],
    "audit": [("--episodes", v) for v in ("nan", "-1", "0", "")] + [("--max-steps", "-1")],
    "verify": [("--budget", v) for v in ("nan", "inf", "-1")] + [("--relation-tol", "nan"), ("--leaf-timeout", "-1")],
    "train": [("--steps", v) for v in ("nan", "inf", "-1", "0", "1e999", "2.5")],
    "report": [("--episodes", "0"), ("--highway-episodes", "-1"), ("--episodes", "nan"), ("--episodes", "10000000")],
    "highway-report": [("--episodes", "0"), ("--duration", "nan"), ("--duration", "inf"), ("--rss-episodes", "-1")]
    + [("--episodes", "99999999999999999999"), ("--rss-episodes", "99999999999999999999")]
    + [("--run-check", v) for v in ("nan", "-1", "1e999", "99999999999999999999")]
    + [("--bench-steps", "-1"), ("--seeds", "-1"), ("--seeds", "99999999999999999999")],
    "check": [("--seed", "nan"), ("--seed", "-1")],
    "inspect": [("--violations", "-1"), ("--violations", "nan")],
}


def _base(name: str, tmp: str) -> list[str]:
    return {
        "certify": ["certify", "--out", f"{tmp}/out", "--workers", "1", "--budget", "demo"],
        "audit": [
            *("audit", AGENT, "--spec", "pendulum-stabilize", "--no-report", "--no-progress"),
            *("--episodes", "1", "--max-steps", "2"),
        ],
        "verify": [
            *("verify", AGENT, "--spec", "pendulum-stabilize", "--enforce", "lin", "--out", f"{tmp}/v"),
            *("--no-progress", "--budget", "5"),
        ],
        "train": [
            *("train", "--env", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "bsac", "--rescale", "lin"),
            *("--out", f"{tmp}/a", "--runs-dir", f"{tmp}/r", "--no-progress", "--steps", "10"),
        ],
        "report": ["report", "--agents", f"{tmp}/adir", "--out", f"{tmp}/rep.md"],
        "highway-report": [
            *("highway-report", "--out", f"{tmp}/hw.md", "--crash-dir", f"{tmp}/c", "--skip-eval"),
            *("--figures", f"{tmp}/f", "--bench-steps", "0", "--agents", f"{tmp}/adir"),
        ],
        "check": ["check", "--all", "--rescale", "lin", "--report", f"{tmp}/specs.md"],
        "inspect": ["inspect", f"{tmp}/none.rrd", "--no-viewer"],
    }[name]


@pytest.mark.parametrize(
    "name, option, value", [(n, o, v) for n, pairs in sorted(FAST_NUMBERS.items()) for o, v in pairs]
)
def test_a_hostile_number_is_one_line_before_any_work(hostile, name, option, value):
    base = _base(name, hostile["tmp"])
    assert_one_line_exit_2([*base, f"{option}={value}"])
    assert list(Path(hostile["work"]).iterdir()) == []


@pytest.mark.parametrize("argv", [["certify", "--budget"], ["certify", "a", "b"], ["--", "certify"], ["-x"], [""]])
def test_odd_argv_shapes_are_one_line(hostile, argv):
    assert_one_line_exit_2(argv)


# -- the exhaustive variant: every numeric option of every command ---------------------------------------
#: options whose hostile-looking value is a documented valid one
VALID_ANYWAY = {("certify", "--workers", "-0"), ("check", "--fuzz", "-0"), ("highway-report", "--rss-episodes", "-0")}
HUGE = "99999999999999999999"
#: holes in other helpers' files, found by this test (strict: they flip to failures when fixed)
KNOWN_HOLES = {
    ("train", "--eval-every", HUGE): "sdab_verify/train.py: taken",
    ("train", "--eval-episodes", HUGE): "sdab_verify/train.py: taken, evaluates for ever",
    ("train", "--checkpoint-every", HUGE): "sdab_verify/train.py: taken",
}


def _numeric_options() -> list[tuple[str, str]]:
    found = []
    for name in sorted(COMMANDS):
        parser = build_parser(name)
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
        for action in sub._actions:
            typed = action.type in (int, float) or getattr(action.type, "__name__", "") in (
                "seed",
                "steps",
                "bounded_int",
                "bounded_float",
            )
            if action.option_strings and action.nargs != 0 and not action.choices and typed:
                found.append((name, action.option_strings[-1]))
    return found


def _numeric_cases() -> list:
    values = ["nan", "inf", "-inf", "-1", "1e999", HUGE, "", "x"]
    return [
        pytest.param(
            name,
            option,
            value,
            marks=[pytest.mark.xfail(strict=True, reason=KNOWN_HOLES[(name, option, value)])]
            if (name, option, value) in KNOWN_HOLES
            else [],
        )
        for name, option in _numeric_options()
        for value in values
    ]


@pytest.mark.slow
@pytest.mark.parametrize("name, option, value", _numeric_cases())
def test_every_numeric_option_refuses_every_hostile_number(hostile, name, option, value):
    if name not in FAST_NUMBERS or (name, option, value) in VALID_ANYWAY:
        pytest.skip("no cheap base command line for this subcommand")
    code, _, err, escaped = run_main([*_base(name, hostile["tmp"]), f"{option}={value}"], limit=60)
    assert escaped is None, escaped
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, (code, lines[:4])


def test_the_hostile_inputs_are_what_they_claim(hostile):
    """The table is only as good as its inputs: a FIFO, character devices, a folder."""
    assert stat.S_ISFIFO(os.stat(hostile["fifo"]).st_mode)
    assert stat.S_ISCHR(os.stat(hostile["zero"]).st_mode) and os.stat(hostile["zero"]).st_size == 0
    assert Path(hostile["dir"]).is_dir() and not Path(hostile["missing"]).exists()


# -- sdab certify --replay of a malformed or tampered case file --------------------------------------
REPLAY_BASE = {
    "kind": "rollout",
    "spec": "pendulum-stabilize",
    "rescale": "lin",
    "anchor_fallback": None,
    "reference_every": 0,
    "horizon": 2,
    "envs": [{"env_id": "Pendulum-v1", "seed": 7, "params": {"m": 1.0, "l": 1.0, "g": 10.0}, "state": None}],
    "policy": {"kind": "random-extremes", "seed": 1, "act_dim": 1, "dtype": "float32", "valid_only": False},
}
STATES_BASE = {"kind": "states", "spec": "pendulum-stabilize", "rescale": "lin", "states": [[1.0, 0.0, 0.5]]}


def _env(**change):
    return {"envs": [{**REPLAY_BASE["envs"][0], **change}]}


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"rescale": "bogus"}, "rescale"),  # was a ValueError traceback
        (_env(seed=-5), "seed"),  # was a gymnasium.error.Error traceback
        (_env(state={"theta": 0.1}), "state"),  # was a KeyError traceback ('theta_dot')
        ({"horizon": 10**12}, "horizon"),  # ran (practically) forever
        (_env(env_id="CartPole-v1"), "CartPole-v1"),  # exit 0: the case's env was ignored, the spec's ran
        ({"anchor_fallback": "bogus"}, "anchor_fallback"),  # exit 0
        (_env(params={"g": "nan"}), "params"),  # exit 0: a parameter the fuzzer never draws
        (_env(params={"g": 1e9}), "params"),
        ({"reference_every": -3}, "reference_every"),
        ({**STATES_BASE, "states": [[0.1, 0.2]], "actions": [[0.0]]}, "state"),  # exit 1: "still fails"
        ({**STATES_BASE, "actions": [[0.0]], "state_dtype": "complex128"}, "dtype"),  # exit 0, a ComplexWarning
        ({**STATES_BASE, "actions": [[0.0, 1.0]]}, "action"),
    ],
)
def test_a_malformed_replay_case_is_bad_input_in_one_line(hostile, change, needle):
    import json

    case = Path(hostile["tmp"], "case.json")
    case.write_text(json.dumps({**REPLAY_BASE, **change} if change.get("kind") != "states" else change))
    line = assert_one_line_exit_2(["certify", "--replay", str(case)], needle, limit=10)
    assert "case.json" in line


def test_a_well_formed_replay_case_still_replays(hostile):
    import json

    case = Path(hostile["tmp"], "case.json")
    case.write_text(json.dumps(REPLAY_BASE))
    code, out, err, escaped = run_main(["certify", "--replay", str(case)])
    assert escaped is None and code == 0 and "steps, no violation" in out, (code, out, err)
    case.write_text(json.dumps({**STATES_BASE, "actions": [[0.25]]}))
    code, out, err, escaped = run_main(["certify", "--replay", str(case)])
    assert escaped is None and code == 0 and "1 steps, no violation" in out, (code, out, err)


@pytest.mark.parametrize("nesting", ["[" * 5_000 + "]" * 5_000, "{b = " * 5_000 + "1" + "}" * 5_000])
def test_a_config_nested_too_deeply_is_one_line(hostile, nesting):
    """Was a RecursionError traceback (tomllib recurses per level; 5,000 levels are 10 kB)."""
    deep = Path(hostile["tmp"], "deep.toml")
    deep.write_text(f"a = {nesting}\n")
    assert_one_line_exit_2(["certify", str(deep), "--out", hostile["tmp"] + "/out"], "nested too deeply")
    out = hostile["tmp"] + "/r.md"
    assert_one_line_exit_2(["report", "--agents", hostile["dir"], "--grid", str(deep), "--out", out], "nested")


def test_a_campaign_file_nested_too_deeply_is_one_line(hostile):
    deep = Path(hostile["tmp"], "deep.toml")
    deep.write_text("a = " + "[" * 5_000 + "]" * 5_000 + "\n")
    assert_one_line_exit_2(["campaign", str(deep), "--plan"])


@pytest.mark.parametrize(
    "address, needle", [("127.0.0.1:1", "no Ray cluster answers"), ("nowhere", "HOST:PORT"), ("h:99999", "HOST:PORT")]
)
def test_a_ray_address_with_nothing_behind_it_is_one_line_before_the_work(hostile, address, needle):
    """ray.init retried 127.0.0.1:1 for more than three minutes (and a SIGTERM left the marker)."""
    argv = ["certify", "--backend", "ray", "--address", address, "--out", hostile["tmp"] + "/out"]
    assert_one_line_exit_2(argv, needle, limit=15)
    assert not Path(hostile["tmp"], "out").exists()


@pytest.mark.parametrize("kind", ["fifo", "dir", "garbage", "list", "bad rows"])
def test_highway_report_reading_back_a_hostile_stored_summary_is_one_line(hostile, kind):
    """--skip-eval reads crash-dir/summary.json back: a FIFO there hung; a list or malformed rows were tracebacks."""
    import json

    from sdab_verify.reproduction.highway_eval import SUMMARY_FORMAT

    crash = Path(hostile["tmp"], "c")
    crash.mkdir()
    summary = crash / "summary.json"
    if kind == "fifo":
        os.mkfifo(summary)
    elif kind == "dir":
        summary.mkdir()
    else:
        text = {"garbage": "{not json", "list": "[1, 2]"}.get(kind)
        bad = {"format": SUMMARY_FORMAT, "evaluations": [{"episodes_detail": {"columns": 5, "rows": 1}}]}
        summary.write_text(text if text is not None else json.dumps(bad))
    tmp = hostile["tmp"]
    argv = ["highway-report", "--agents", hostile["dir"], "--out", f"{tmp}/hw.md", "--crash-dir", str(crash)]
    assert_one_line_exit_2([*argv, "--figures", f"{tmp}/f", "--skip-eval", "--bench-steps", "0"], "summary", limit=10)
    assert not Path(tmp, "hw.md").exists()


def test_report_over_an_agents_folder_with_a_fifo_named_like_a_run_does_not_hang(hostile):
    """A FIFO bsac_lin_seed0.json (or .eval.jsonl) hung `sdab report`; now the run is listed unreadable."""
    folder = Path(hostile["tmp"], "agents", "pendulum", "pendulum-stabilize")
    folder.mkdir(parents=True)
    os.mkfifo(folder / "bsac_lin_seed0.json")
    os.mkfifo(folder / "bsac_lin_seed1.eval.jsonl")
    out = Path(hostile["tmp"], "rep", "r.md")
    argv = ["report", "--agents", str(folder.parent.parent), "--out", str(out), "--episodes", "1"]
    code, _, err, escaped = run_main([*argv, "--highway-episodes", "1"], limit=60)
    assert escaped is None and code == 0, (code, err, escaped)
    assert "not a regular file (a FIFO)" in out.read_text()


def test_highway_report_over_a_fifo_named_like_an_agent_is_one_line(hostile):
    """A FIFO btd3_lin_seed0.json in the highway agents folder hung `sdab highway-report`."""
    os.mkfifo(Path(hostile["dir"], "btd3_lin_seed0.json"))
    tmp = hostile["tmp"]
    argv = ["highway-report", "--agents", hostile["dir"], "--out", f"{tmp}/hw.md", "--crash-dir", f"{tmp}/c"]
    assert_one_line_exit_2([*argv, "--figures", f"{tmp}/f", "--skip-eval", "--bench-steps", "0"], "FIFO", limit=10)


@pytest.mark.parametrize("part", ["counterexamples", "traces", "hypothesis-db", "audits"])
def test_a_campaign_subfolder_that_is_a_file_is_one_line_before_the_work(hostile, part):
    """hypothesis-db as a file silently disabled the example database (saved failures never replayed);
    counterexamples/ or traces/ as a file lost a failure's case after the whole run."""
    out = Path(hostile["tmp"], "out")
    out.mkdir()
    (out / part).write_text("a file")
    assert_one_line_exit_2(["certify", "--budget", "demo", "--out", str(out)], part)
    assert not (out / "certificate.json").exists()
