"""Review: the pytest plugin's check cache must name the environment the verdicts were computed
against. ``check`` compares the spec with its registered env and, since b12eba6, decides
``non-empty`` in the env's action dtype; a disk entry computed against a float64 env was reused for
the same spec once the env acts in float32 (where [1/3, 1/3] holds no action): a wrong 'proved'."""

from __future__ import annotations

import textwrap

import gymnasium as gym
import numpy as np
import pytest

ENV_ID = "SdabReviewDtype-v0"

SPEC = """
    import sympy as sp
    from sdab_verify.spec import Spec

    x = sp.Symbol("x", real=True)
    SPEC = Spec(name="review-third", env_id="SdabReviewDtype-v0", obs=[x], obs_low=[0.0], obs_high=[1.0],
                act_low=[-1.0], act_high=[1.0], lower=[sp.Rational(1, 3)], upper=[sp.Rational(1, 3)])
"""


class _Env(gym.Env):
    def __init__(self, action_dtype: str = "float32") -> None:
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.dtype(action_dtype))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, {}


def _register(action_dtype: str) -> None:
    gym.registry.pop(ENV_ID, None)
    gym.register(ENV_ID, entry_point=lambda **kw: _Env(action_dtype, **kw))


@pytest.fixture
def fresh_session(monkeypatch):
    """A new process: no in-process verdicts, no env comparison remembered."""
    from sdab_verify import pytest_plugin
    from sdab_verify.check import environment

    def reset():
        monkeypatch.setattr(pytest_plugin, "_CHECKED", {})
        monkeypatch.setattr(environment, "_CACHE", {})

    yield reset
    gym.registry.pop(ENV_ID, None)


def test_a_cached_verdict_is_not_reused_for_an_env_of_another_action_dtype(tmp_path, fresh_session):
    from sdab_verify import pytest_plugin
    from sdab_verify.spec import load

    path = tmp_path / "third.py"
    path.write_text(textwrap.dedent(SPEC))
    spec = load(str(path))
    _register("float64")
    fresh_session()
    verdicts, cached = pytest_plugin._checked(spec, "lin", tmp_path / "out")
    assert not cached and verdicts["non-empty[0]"]["verdict"] == "proved"  # float64 holds 1/3's double
    _register("float32")  # the same spec, the env now acts in float32: no action lies in [1/3, 1/3]
    fresh_session()
    verdicts, cached = pytest_plugin._checked(spec, "lin", tmp_path / "out")
    assert not cached and verdicts["non-empty[0]"]["verdict"] == "counterexample"
