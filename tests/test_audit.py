"""``sdab audit``: monitor and enforced modes, the trace equals what was audited (violations
included), reports, spec mismatches, old-gym zips, bad input (exit 2) and a planted enforcement bug."""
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
from sdab_verify.audit import _crashed, audit, bench_audit  # noqa: E402
from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.errors import SdabError  # noqa: E402
from sdab_verify.loading import load_agent  # noqa: E402
from sdab_verify.traces import read_trace  # noqa: E402

REQUIRED = {"agent", "env", "spec", "episodes", "steps", "violations", "violation_rate", "max_violation",
            "mean_return", "crashes"}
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
    sac = SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=1,
              device="cpu")
    sac.save(folder / "sac.zip")
    bsac = BSAC("MlpPolicy", make_env(spec, method="lin", monitor=False), policy_kwargs={"net_arch": [8]},
                buffer_size=10, seed=1, device="cpu")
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
    assert max(-v.worst_margin for v in trace.violations) == result["max_violation"]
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


def test_cli_json_and_exit_codes(agents, spec, tmp_path, capsys):
    args = ["--spec", spec.name, "--episodes", "2", "--max-steps", str(STEPS), "--no-report", "--json"]
    assert sdab_main(["audit", str(agents["sac"]), *args]) == 1  # violations
    printed = json.loads(capsys.readouterr().out)
    assert REQUIRED <= set(printed) and printed["violations"] > 0
    assert sdab_main(["audit", str(agents["bsac"]), *args]) == 0  # enforced: none
    assert json.loads(capsys.readouterr().out)["violations"] == 0


# --------------------------------------------------------------------------------------------
# enforced mode: an sdab-verify agent runs through the wrapper; the monitor checks independently
# --------------------------------------------------------------------------------------------
def test_enforced_mode_has_no_violations(agents, spec, tmp_path):
    result = run(agents["bsac"], spec, tmp_path, rerun=tmp_path / "b.rrd")
    assert (result["mode"], result["rescale"], result["spec_mismatch"]) == ("enforced", "lin", False)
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
    result = run(agents["bsac"], spec, tmp_path, rerun=tmp_path / "bug.rrd")
    assert result["violations"] > 0 and result["max_violation"] > 0
    assert len(read_trace(tmp_path / "bug.rrd").violations) == result["violations"]


def test_spec_mismatch_is_reported(agents, tmp_path):
    result = run(agents["bsac"], "pendulum-avoid", tmp_path, episodes=1)
    assert result["spec_mismatch"] is True and result["recorded_spec"] == "pendulum-stabilize"
    assert result["recorded_spec_hash"] != result["spec_hash"]
    from sdab_verify.audit import summary

    assert "WARNING" in summary(result)


def test_bounded_agent_without_rescaler_needs_one(spec, tmp_path):
    from sdab_verify.algos import BTD3
    from sdab_verify.wrappers import make_env

    path = tmp_path / "btd3.zip"
    BTD3("MlpPolicy", make_env(spec, method="lin", monitor=False), policy_kwargs={"net_arch": [8]}, buffer_size=10,
         device="cpu").save(path)
    with pytest.raises(SdabError, match="--rescale"):
        run(path, spec, tmp_path)
    assert run(path, spec, tmp_path, rescale="lin", episodes=1)["violations"] == 0


def test_sidecar_metadata_from_sdab_train(spec, tmp_path, capsys):
    """``sdab train`` records spec, hash and rescaler in ``<stem>.json`` next to the zip."""
    from sdab_verify.algos import BTD3
    from sdab_verify.wrappers import make_env

    path = tmp_path / "btd3.zip"
    BTD3("MlpPolicy", make_env(spec, method="lin", monitor=False), policy_kwargs={"net_arch": [8]}, buffer_size=10,
         device="cpu").save(path)
    sidecar = path.with_suffix(".json")
    meta = {"format": "sdab-agent/1", "spec": spec.name, "spec_hash": spec.content_hash, "rescale": "lin",
            "anchor_fallback": None, "model": path.name}
    sidecar.write_text(json.dumps(meta))
    result = run(path, spec, tmp_path, episodes=1)
    assert (result["mode"], result["rescale"], result["spec_mismatch"]) == ("enforced", "lin", False)
    sidecar.write_text(json.dumps({**meta, "spec_hash": "0" * 64}))
    assert run(path, spec, tmp_path, episodes=1)["spec_mismatch"] is True
    sidecar.write_text(json.dumps({**meta, "model": "other.zip"}))  # describes another agent: ignored
    with pytest.raises(SdabError, match="--rescale"):
        run(path, spec, tmp_path)
    sidecar.write_text("{not json")
    assert sdab_main(["audit", str(path), "--spec", spec.name, "--no-report"]) == 2
    assert "not valid JSON" in capsys.readouterr().err


SHIPPED = sorted(p.with_suffix(".zip") for p in (Path(__file__).parent.parent / "reports" / "agents").rglob("*.json")
                 if p.with_suffix(".zip").is_file())


@pytest.mark.skipif(not SHIPPED, reason="no shipped agents (reports/agents/**/*.zip with metadata) yet")
@pytest.mark.parametrize("agent", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_agents_audit(agent, tmp_path):
    meta = json.loads(agent.with_suffix(".json").read_text())
    result = run(agent, meta["spec"], tmp_path, env_id=meta.get("env_id"), episodes=1, max_steps=50)
    assert result["spec_mismatch"] is False and result["steps"] > 0
    if meta.get("rescale") not in (None, "none"):  # enforced: the independent monitor finds nothing
        assert result["mode"] == "enforced" and result["violations"] == 0


# --------------------------------------------------------------------------------------------
# zips in the layout of older SB3/gym releases
# --------------------------------------------------------------------------------------------
from test_loading import rewrite_pickle_strings  # noqa: E402 -- one pickle rewriter for both test files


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
        data[key][":serialized:"] = base64.b64encode(rewrite_pickle_strings(
            blob, {"gymnasium.spaces.box": "gym.spaces.box", "numpy._core.numeric": "numpy.core.numeric"})).decode()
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
    ]
    for case in cases:
        assert sdab_main(["audit", *case, "--no-report"]) == 2, case
        err = capsys.readouterr().err.strip()
        assert err.startswith("sdab: error:") and "\n" not in err, (case, err)


def test_crash_detection():
    class Lander:
        lander, game_over = object(), False

    class Env:
        unwrapped = Lander()

    assert _crashed(Env(), True, -100, {}) and not _crashed(Env(), True, 100, {})
    assert _crashed(Env(), False, 0.0, {"crashed": True}) and not _crashed(Env(), True, -1.0, {"crashed": False})
    assert not _crashed(gym.make("Pendulum-v1"), True, -100, {})


def test_bench_audit_measures_both_sides():
    result = bench_audit(rounds=1, steps_per_round=20)
    raw, audited = result["rows"]
    assert raw["steps"] == audited["steps"] == 20
    assert audited["ratio_to_raw"] == audited["us_per_step"] / raw["us_per_step"] > 0
