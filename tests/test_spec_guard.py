"""The runtime guard of ``Spec.bounds``: whatever the float evaluator computes, an interval handed
to a rescaler is finite, non-empty and inside the action space -- or ``SpecError`` is raised."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from sdab_verify.errors import SpecError
from sdab_verify.spec import Spec, load

c, s, x = sp.symbols("c s x", real=True)
ROUND_OUT = Spec(
    name="round-out",
    env_id="Toy-v0",
    obs=[c, s],
    obs_low=[-1, -1],
    obs_high=[1, 1],
    act_low=[-2],
    act_high=[2],
    lower=[-2 * (c**2 + s**2)],
    upper=[2 * (c**2 + s**2)],
    relations=[c**2 + s**2 - 1],
)
WILD = Spec(
    name="wild",
    env_id="Toy-v0",
    obs=[c, s],
    obs_low=[-1, -1],
    obs_high=[1, 1],
    act_low=[-1],
    act_high=[1],
    lower=[sp.Piecewise((c * s + c * c, c > s), (-3, True))],
    upper=[c * (s + c) + s / 10**13],
)


def _hard(spec: Spec, obs: np.ndarray) -> None:
    try:
        low, high = spec.bounds(obs)
    except SpecError:
        return
    assert np.all(np.isfinite(low)) and np.all(np.isfinite(high))
    assert np.all(spec.act_low <= low) and np.all(low <= high) and np.all(high <= spec.act_high)


@settings(max_examples=300, deadline=None, database=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1, 1), st.booleans())
def test_bounds_are_hard_for_every_float_observation(theta, v, on_circle):
    obs = np.array([np.cos(theta), np.sin(theta)]) if on_circle else np.array([v, np.cos(v)])
    for spec in (ROUND_OUT, WILD, load("pendulum-stabilize")):
        o = obs if spec.obs_dim == 2 else np.array([obs[0], obs[1], v * 8])
        _hard(spec, o)
        _hard(spec, o[None])


def test_a_disabled_guard_is_caught(monkeypatch):
    """The property above fails on a planted bug: a guard that repairs nothing."""
    monkeypatch.setattr(Spec, "_guard", lambda self, arr, low, high: (low, high))
    monkeypatch.setattr(Spec, "_bounds_single", lambda self, values: None)
    theta = np.random.default_rng(0).uniform(-np.pi, np.pi, 2000)
    obs = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    with pytest.raises(AssertionError):
        _hard(ROUND_OUT, obs)
