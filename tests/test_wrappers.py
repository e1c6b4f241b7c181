"""The enforcement wrapper keeps every executed action inside its bounds (in the env's dtype); the
independent monitor catches it when enforcement is broken."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sdab_verify.rescale import RescaleError
from sdab_verify.spec import load
from sdab_verify.wrappers import BoundedActionWrapper, find_monitor, make_env, make_vec_env

SPECS = ["pendulum-stabilize", "pendulum-avoid", "lunar-stabilize"]
EXTREMES = [-1.0, 1.0, np.nextafter(1.0, 0), -np.nextafter(1.0, 0), 0.0, -0.0]


def _rollout(env, steps, rng):
    env.reset(seed=int(rng.integers(1 << 30)))
    dim = env.action_space.shape[0]
    for t in range(steps):
        if t % 3 == 0:
            action = rng.choice(EXTREMES, size=dim).astype(np.float32)
        else:
            action = env.action_space.sample()
        _, _, term, trunc, info = env.step(action)
        a, lo, hi = info["sdab"]["action"], info["sdab"]["a_low"], info["sdab"]["a_high"]
        assert a.dtype == env.unwrapped.action_space.dtype
        assert np.all(a.astype(np.float64) >= lo) and np.all(a.astype(np.float64) <= hi)
        if term or trunc:
            env.reset()


@pytest.mark.parametrize("name", SPECS)
@pytest.mark.parametrize("method", ["lin", "pwl", "hyp", "clip"])
def test_executed_actions_inside_bounds_and_monitor_agrees(name, method):
    spec = load(name)
    env = make_env(spec, method, anchor_fallback="clip" if method in ("pwl", "hyp") else None)
    assert env.action_space == gym.spaces.Box(-1, 1, (spec.act_dim,), np.float32)
    _rollout(env, 300, np.random.default_rng(0))
    stats = find_monitor(env).stats
    assert stats.steps == 300 and stats.violations == 0
    assert max(stats.worst_margin) <= 0


def test_nan_action_is_refused_before_anything_executes():
    env = make_env(load("pendulum-stabilize"), "lin")
    env.reset(seed=0)
    with pytest.raises(RescaleError, match="not finite"):
        env.step(np.array([np.nan], dtype=np.float32))
    assert find_monitor(env).stats.steps == 0


def test_infeasible_anchor_raises_without_opt_in():
    """pendulum-stabilize's S.1 case excludes a0 = 0: without the fallback, pwl refuses."""
    env = make_env(load("pendulum-stabilize"), "pwl")
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.05, -5.0])  # upright, spinning fast: S.1
    env.step(np.zeros(1, np.float32))  # this step's bounds come from the reset observation
    with pytest.raises(RescaleError, match="anchor outside"):
        for _ in range(3):
            env.unwrapped.state = np.array([0.05, -5.0])
            env.step(np.zeros(1, np.float32))


def test_monitor_catches_bypassed_enforcement(monkeypatch):
    """Planted bug: the wrapper executes the normalized action un-rescaled."""
    monkeypatch.setattr(BoundedActionWrapper, "executed_action",
                        lambda self, a, lo, hi: (2.0 * a).astype(np.float32))
    env = make_env(load("pendulum-avoid"), "lin")
    env.reset(seed=1)
    for _ in range(200):
        env.step(np.ones(1, np.float32))
    stats = find_monitor(env).stats
    assert stats.violations > 0 and stats.first_violations[0].margin > 0


def test_monitor_catches_one_ulp_outside(monkeypatch):
    def one_ulp_below(self, a, lo, hi):
        return np.nextafter(lo.astype(np.float32), np.float32(-np.inf))

    monkeypatch.setattr(BoundedActionWrapper, "executed_action", one_ulp_below)
    env = make_env(load("pendulum-stabilize"), "lin")
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    stats = find_monitor(env).stats
    assert stats.violations == 1 and 0 < stats.first_violations[0].margin < 1e-6


def test_reference_cross_check_catches_a_wrong_evaluator(monkeypatch):
    spec = load("pendulum-avoid")
    env = make_env(spec, "lin", reference=True)
    real = spec.bounds
    monkeypatch.setattr(spec, "bounds", lambda obs: tuple(b + 0.01 for b in real(obs)))
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(1, np.float32))
    assert find_monitor(env).stats.reference_disagreements == 5
    assert 0.01 / 2 - 1e-12 <= find_monitor(env).stats.reference_max_deviation <= 0.01 + 1e-12  # scale: |a| <= 2


def test_reference_cross_check_is_quiet_on_the_shipped_spec():
    env = make_env(load("pendulum-stabilize"), "hyp", reference=True, anchor_fallback="clip")
    _rollout(env, 50, np.random.default_rng(3))
    assert find_monitor(env).stats.reference_disagreements == 0
    assert find_monitor(env).stats.reference_max_deviation < 1e-15  # pendulum bounds: a few exact operations


def test_unconstrained_monitor_mode_counts_violations():
    env = make_env(load("pendulum-avoid"), None)
    assert env.action_space.shape == (1,) and env.action_space.high[0] == 2.0
    env.reset(seed=0)
    for _ in range(400):
        env.step(env.action_space.sample())
    assert find_monitor(env).stats.violations > 0


def test_vector_env():
    envs = make_vec_env(load("lunar-stabilize"), 3, "hyp", anchor_fallback="clip")
    envs.reset(seed=0)
    for _ in range(50):
        envs.step(envs.action_space.sample())
    stats = envs.call("monitor_stats")
    assert [s.steps for s in stats] == [50, 50, 50] and sum(s.violations for s in stats) == 0


def _sympy_substitution(spec, obs):
    """The slow, plainly independent reference: sympy substitution and 30-digit evaluation."""
    import sympy as sp

    subs = {s: sp.Float(float(v), 30) for s, v in zip(spec.symbols, obs)}
    out = []
    for e in list(spec.lower) + list(spec.upper):
        try:
            v = complex(sp.N(e.subs(subs), 30))
            out.append(v.real if v.imag == 0 else np.nan)
        except (TypeError, ValueError):
            out.append(np.nan)
    return np.array(out)


@pytest.mark.parametrize("name", SPECS)
def test_symbolic_evaluator_matches_sympy_substitution(name):
    """The monitor's reference (sympy's mpmath printer) against substitution, at threshold-weighted states."""
    from hypothesis import HealthCheck, given, settings

    from sdab_verify.strategies import observations
    from sdab_verify.wrappers import symbolic_evaluator

    spec = load(name)
    evaluate = symbolic_evaluator(spec)

    @settings(max_examples=60, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(observations(spec))
    def agree(obs):
        low, high = evaluate(obs)
        np.testing.assert_allclose(np.concatenate([low, high]), _sympy_substitution(spec, obs), rtol=1e-25, atol=0)

    agree()


def test_symbolic_evaluator_agrees_with_the_compiled_highway_spec():
    """45 dims: substitution takes minutes per state there; the compiled evaluator is the comparison,
    within the monitor's tolerance (float64 loses digits next to the speed bound's sqrt zero)."""
    from hypothesis import HealthCheck, example, given, settings

    from sdab_verify.strategies import observations
    from sdab_verify.wrappers import REFERENCE_RTOL, symbolic_evaluator

    spec = load("highway-braking")
    evaluate = symbolic_evaluator(spec)

    @settings(max_examples=40, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @example(np.array([-4.0, -8.0, -12.0, 13.416407864998739, -40.0, 0.0, -150.0, -12.0, -80.0, -80.0, 0.0, 0.0,
                       -12.0, 0.0, -80.0, 0.0, -150.0, -12.0, -80.0, -80.0, 0.0, -150.0, -12.0, -80.0, -80.0,
                       0.0, -150.0, -12.0, -80.0, -80.0, 0.0, -150.0, -12.0, -80.0, -80.0, 1.0, 0.0, 12.0, 0.0,
                       -80.0, 0.0, -150.0, -12.0, -80.0, -80.0]))  # found by hypothesis: 3.6e-8 apart
    @given(observations(spec))
    def agree(obs):
        ref = np.concatenate(evaluate(obs))
        low, high = spec.evaluate_unguarded(obs[None])
        scale = max(1.0, float(np.max(np.abs(ref))))
        np.testing.assert_allclose(np.concatenate([low[0], high[0]]), ref, rtol=0, atol=REFERENCE_RTOL * scale)

    agree()


@pytest.mark.parametrize("low, a, high, expected", [
    (-1.0, 0.5, 1.0, -0.5), (-1.0, 1.5, 1.0, 0.5), (0.0, -0.25, 1.0, 0.25),
    (-1.0, np.nan, 1.0, np.inf), (np.nan, 0.0, 1.0, np.inf), (-1.0, 0.0, np.nan, np.inf),
    (-np.inf, 0.0, np.inf, np.inf), (-1.0, np.inf, 1.0, np.inf), (-np.inf, 0.0, 1.0, -1.0),
])
def test_monitor_margin_counts_nan_and_infinite_margins_as_violations(low, a, high, expected):
    from sdab_verify.wrappers import _margin

    assert _margin(low, a, high) == expected
