"""Review: a SIGTERM that reaches an audit's rollout inside ``sdab certify`` (in-process backend,
``stop_on_signals`` turns it into :class:`Interrupted`) stays that signal once the audit has kept its
evidence: certify's marker names the signal and its exit code is 128 + 15, as docs/certify.md says
(the rollout turned it into an AuditInterrupted -- a plain Ctrl-C: exit 130, 'interrupted')."""

from __future__ import annotations

import signal

import gymnasium as gym
import numpy as np
import pytest

from sdab_verify.audit import audit
from sdab_verify.audit.core import AuditInterrupted
from sdab_verify.certify.backends import Interrupted


class _Signalled(gym.Wrapper):
    """Pendulum whose 5th step raises ``error`` (what a signal handler raises mid-step)."""

    error: BaseException = KeyboardInterrupt()

    def reset(self, **kwargs):
        self.t = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        self.t += 1
        if self.t == 5:
            raise type(self).error
        return self.env.step(action)


def _env_id() -> str:
    env_id = "SdabReviewSignalled-v0"
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=lambda **kw: _Signalled(gym.make("Pendulum-v1", **kw)), max_episode_steps=200)
    return env_id


@pytest.fixture(scope="module")
def agent(tmp_path_factory):
    from stable_baselines3 import SAC

    path = tmp_path_factory.mktemp("signal-agent") / "sac.zip"
    SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=1).save(path)
    return path


def _raised(call) -> BaseException | None:
    """What ``call`` raised (a KeyboardInterrupt escaping a test would end the pytest session)."""
    try:
        call()
    except BaseException as err:  # noqa: BLE001
        return err
    return None


def _run(agent, tmp_path, error, monkeypatch):
    monkeypatch.setattr(_Signalled, "error", error)
    return audit(agent, "pendulum-stabilize", env_id=_env_id(), episodes=2, max_steps=20, report_dir=tmp_path / "r")


def test_a_sigterm_in_the_rollout_stays_a_sigterm(agent, tmp_path, monkeypatch):
    caught = _raised(lambda: _run(agent, tmp_path, Interrupted(signal.SIGTERM), monkeypatch))
    assert isinstance(caught, Interrupted) and caught.signum == signal.SIGTERM, repr(caught)
    assert (tmp_path / "r").is_dir()  # the evidence is still written first


def test_a_ctrl_c_in_the_rollout_is_still_an_audit_interrupt(agent, tmp_path, monkeypatch):
    caught = _raised(lambda: _run(agent, tmp_path, KeyboardInterrupt(), monkeypatch))
    assert isinstance(caught, AuditInterrupted), repr(caught)
    assert caught.result["verdict"] == "fail" and np.isfinite(caught.result["steps"])


def test_an_audit_interrupt_survives_pickling():
    """A worker hands exceptions back pickled; AuditInterrupted(result) was rebuilt from its message."""
    import pickle

    again = pickle.loads(pickle.dumps(AuditInterrupted({"interrupted": "interrupted by the user", "verdict": "fail"})))
    assert isinstance(again, AuditInterrupted) and again.result["verdict"] == "fail"
