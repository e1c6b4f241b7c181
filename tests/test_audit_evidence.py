"""The audit keeps its evidence when the run does not end normally: an environment that emits a
state where the bounds are undefined (NaN observation), and a Ctrl-C in the middle of the rollout.

Both were evidence lost: the NaN observation was ``sdab: error`` (exit 2, no trace, no report, the
violations seen before it gone) and an interrupt dropped the trace and wrote no report.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sdab_verify.audit import audit
from sdab_verify.audit.core import AuditInterrupted
from sdab_verify.cli import main as sdab_main
from sdab_verify.traces import read_trace
from sdab_verify.vocab import FAIL

STEPS = 40


class _At(gym.Wrapper):
    """Pendulum that, at step ``at`` of each episode, returns a NaN observation or raises Ctrl-C."""

    def __init__(self, env: gym.Env, at: int, what: str) -> None:
        super().__init__(env)
        self.at, self.what, self.t, self.episodes = at, what, 0, 0

    def reset(self, **kwargs):
        self.t = 0
        self.episodes += 1
        return self.env.reset(**kwargs)

    def step(self, action):
        self.t += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.t == self.at and self.what == "nan":
            obs = np.full_like(obs, np.nan)
        if self.t == self.at and self.what == "interrupt" and self.episodes == 2:
            raise KeyboardInterrupt
        return obs, reward, terminated, truncated, info


def _register(name: str, at: int, what: str) -> str:
    env_id = f"SdabTest{name}-v0"
    if env_id not in gym.registry:
        gym.register(
            env_id, entry_point=lambda **kw: _At(gym.make("Pendulum-v1", **kw), at, what), max_episode_steps=200
        )
    return env_id


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    from stable_baselines3 import SAC

    from sdab_verify.algos import BSAC
    from sdab_verify.spec import load
    from sdab_verify.wrappers import make_env

    folder = tmp_path_factory.mktemp("evidence-agents")
    SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=1).save(
        folder / "sac.zip"
    )
    env = make_env(load("pendulum-stabilize"), method="lin", monitor=False)
    BSAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=1).save(folder / "bsac.zip")
    return {"sac": folder / "sac.zip", "bsac": folder / "bsac.zip"}


@pytest.mark.parametrize("enforce", [None, "lin"])
def test_a_nan_observation_ends_the_episode_and_fails_the_audit_with_its_evidence(agents, tmp_path, enforce):
    env_id = _register("NaN10", at=10, what="nan")
    agent = agents["bsac" if enforce else "sac"]
    trace = tmp_path / "t.rrd"
    result = audit(
        agent,
        "pendulum-stabilize",
        env_id=env_id,
        episodes=2,
        max_steps=STEPS,
        enforce=enforce,
        rerun=trace,
        report_dir=tmp_path / "reports",
    )
    assert result["verdict"] == FAIL
    assert result["unchecked_states"] == 2 and result["lengths"] == [10, 10]  # nothing executed at the NaN state
    assert (
        result["first_unchecked"][0]["step"] == 10 and "non-finite observation" in result["first_unchecked"][0]["error"]
    )
    assert any("bounds could not be evaluated" in f for f in result["failures"])
    assert result["steps"] == 20 and trace.is_file()  # the 20 checked steps are kept, in the trace too
    assert len(read_trace(trace).violations) == result["violations"]
    assert (tmp_path / "reports").is_dir()


def test_a_nan_observation_is_exit_1_not_a_usage_error(agents, tmp_path, capsys):
    env_id = _register("NaN5", at=5, what="nan")
    code = sdab_main(
        ["audit", str(agents["sac"]), "--spec", "pendulum-stabilize", "--env", env_id, "--episodes", "1"]
        + ["--no-report", "--no-progress"]
    )
    assert code == 1
    assert "bounds could not be evaluated" in capsys.readouterr().out


def test_an_interrupt_keeps_the_trace_and_writes_an_incomplete_report(agents, tmp_path):
    env_id = _register("Interrupt7", at=7, what="interrupt")
    trace = tmp_path / "t.rrd"
    with pytest.raises(AuditInterrupted) as stop:
        audit(
            agents["sac"],
            "pendulum-stabilize",
            env_id=env_id,
            episodes=5,
            max_steps=STEPS,
            rerun=trace,
            report_dir=tmp_path / "reports",
        )
    result = stop.value.result
    assert result["verdict"] == FAIL and "episode 1" in result["interrupted"]
    assert any(f.startswith("incomplete: interrupted") for f in result["failures"])
    # the partial episode is logged; the monitor checked the 7th action before the env raised
    assert result["steps"] == STEPS + 7 and result["lengths"] == [STEPS, 6]
    assert trace.is_file() and len(read_trace(trace).violations) == result["violations"]
    assert result["report"] and (tmp_path / "reports").is_dir()


def test_an_interrupted_pass_is_never_a_pass(agents, tmp_path, capsys):
    """The bounded agent passes when it runs to the end; interrupted, it is incomplete (exit 130)."""
    env_id = _register("Interrupt3", at=3, what="interrupt")
    argv = ["audit", str(agents["bsac"]), "--spec", "pendulum-stabilize", "--enforce", "lin", "--episodes", "3"]
    argv += ["--max-steps", str(STEPS), "--no-progress", "--report-dir", str(tmp_path / "r")]
    assert sdab_main(argv) == 0
    assert sdab_main([*argv, "--env", env_id]) == 130
    out, err = capsys.readouterr()
    assert "verdict: fail" in out and "incomplete: interrupted by the user in episode 1" in out
    assert "evidence so far is kept" in err
