"""Round 5 of the enforcement hunt: hard bounds in the dtype and shape the environment receives.

Classes found (each test fails on the code before its fix):

* an integer (or bool) Box action space: the rescaler's "round inward to the dtype" is a float
  rule; for int64 it executed 0 in [-1.5, -0.5] and uint8 0 in [0.5, 2.5] -> refused up front;
* an observation whose shape is not flat (``(obs_dim, 1)``, ``(1, obs_dim)``; the monitor accepted
  any shape of the right size) was a TypeError traceback -> read flat, in the env's order;
* an observation or action wrapper *under* the enforcement or the monitor (gymnasium's
  ``NormalizeObservation``, ``TransformAction``): the spec was evaluated on observations it was not
  written for, or the monitor checked an action the env never received -> refused;
* actions the enforcement cannot read as one real number per dim (wrong size, complex, strings):
  a ValueError traceback, or silently the real part / the parsed string -> one-line ``RescaleError``;
  the monitor checked only the first ``act_dim`` entries of a longer action -> a recorded
  violation, not executed;
* the monitor stepped before ``reset`` was a TypeError -> ``gymnasium.error.ResetNeeded``;
* the truncated normal's ``mean`` (executed by ``sdab train --eval-action mean``) was rounded to the
  nearest float and could leave the support in float32 -> clamped like the samples;
* a spec box whose width overflows float64 (±1.7e308): every step refused -> mapped by halving.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import sympy as sp
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdab_verify.distributions import TruncatedNormal
from sdab_verify.envs.bounded import bounded_wrapper
from sdab_verify.errors import SdabError
from sdab_verify.rescale import RescaleError, inward_to_dtype, rescale
from sdab_verify.spec import Spec, load
from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor, EnvLayoutError

x = sp.Symbol("x", real=True)


class Recorder(gym.Env):
    """Records the actions it receives; its observation (any shape, any dtype) is set by reset."""

    def __init__(self, act_dtype=np.float32, act_low=-5.0, act_high=5.0, act_dim=1, obs_shape=(1,)):
        self.action_space = gym.spaces.Box(act_low, act_high, shape=(act_dim,), dtype=act_dtype)
        self.observation_space = gym.spaces.Box(-10.0, 10.0, shape=obs_shape, dtype=np.float32)
        self.executed: list[np.ndarray] = []
        self._obs = np.zeros(obs_shape, np.float32)

    def reset(self, *, seed=None, options=None):
        if options and "obs" in options:
            self._obs = np.asarray(options["obs"], np.float32).reshape(self.observation_space.shape)
        return self._obs.copy(), {}

    def step(self, action):
        self.executed.append(np.array(action, copy=True))
        return self._obs.copy(), 0.0, False, False, {}


def toy(lower, upper, act=(-5.0, 5.0), obs=(x,), anchor=None) -> Spec:
    n = len(obs)
    return Spec(
        name="toy",
        env_id="Toy-v0",
        obs=list(obs),
        obs_low=[-10.0] * n,
        obs_high=[10.0] * n,
        act_low=[act[0]] * len(lower),
        act_high=[act[1]] * len(lower),
        lower=lower,
        upper=upper,
        anchor=anchor,
    )


# ---- integer action spaces --------------------------------------------------------------------
@pytest.mark.parametrize(
    "dtype, low, high, lower, upper",
    [
        (np.int64, -5, 5, -1.5, -0.5),  # executed 0 (truncation toward zero, then a float nextafter)
        (np.uint8, 0, 5, 0.5, 2.5),  # executed 0
        (np.int32, -5, 5, 0.25, 0.75),
        (np.bool_, 0, 1, 0.0, 1.0),
    ],
)
def test_an_integer_action_space_is_refused_before_anything_executes(dtype, low, high, lower, upper):
    env = Recorder(act_dtype=dtype, act_low=low, act_high=high)
    spec = toy([sp.Float(lower)], [sp.Float(upper)], act=(float(low), float(high)))
    with pytest.raises(EnvLayoutError, match="floating-point"):
        BoundedActionWrapper(BoundsMonitor(env, spec), spec, "lin")
    assert env.executed == []


@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64])
def test_every_float_action_dtype_keeps_the_bound_at_the_extremes(dtype):
    spec = toy([x / 7 - 0.3], [x / 7 + 0.1000001], act=(-5.0, 5.0), anchor=[x / 7])
    for method in ("lin", "pwl", "hyp", "clip"):
        env = Recorder(act_dtype=dtype)
        wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, method)
        for obs in (0.0, 1.0, -3.3, 9.99):
            wrapped.reset(options={"obs": [obs]})
            for a in (-1.0, -0.0, np.nextafter(np.float32(-1), 0), 0.3, np.nextafter(np.float32(1), 0), 1.0):
                wrapped.step(np.array([a], np.float32))
                got = env.executed[-1]
                assert got.dtype == np.dtype(dtype) and got.shape == (1,)
                low, high = spec.bounds(np.array([obs], np.float32).astype(np.float64))
                assert low[0] <= float(got[0]) <= high[0], (method, dtype, obs, a, got, low, high)
        assert wrapped.env.stats.violations == 0


# ---- observation shapes -----------------------------------------------------------------------
@pytest.mark.parametrize("obs_shape", [(1, 1), (2, 1), (1, 2)])
def test_an_observation_of_another_shape_is_read_flat(obs_shape):
    y = sp.Symbol("y", real=True)
    n = int(np.prod(obs_shape))
    spec = toy([x / 20], [x / 10 + 0.5], obs=(x, y)[:n])
    env = Recorder(obs_shape=obs_shape)
    wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, "lin")
    state = np.array([4.0, -1.0][:n], np.float32)
    wrapped.reset(options={"obs": state})
    _, _, _, _, info = wrapped.step(np.array([1.0], np.float32))
    assert env.executed[-1].shape == (1,)
    assert float(env.executed[-1][0]) == pytest.approx(0.9)  # a_U at x = 4
    assert info["sdab"]["a_high"].shape == (1,)
    assert wrapped.env.stats.steps == 1 and wrapped.env.stats.violations == 0


def test_an_observation_of_another_size_is_refused_by_the_enforcement_alone():
    spec = toy([x / 20], [x / 10 + 0.5])
    with pytest.raises(ValueError, match="observation"):
        BoundedActionWrapper(Recorder(obs_shape=(3,)), spec, "lin")


# ---- wrappers under the enforcement / the monitor ---------------------------------------------
def _pendulum_layers():
    space = gym.make("Pendulum-v1").action_space
    yield "NormalizeObservation", lambda env: gym.wrappers.NormalizeObservation(env)
    yield "TransformObservation", lambda env: gym.wrappers.TransformObservation(env, lambda o: o * 0.5, None)
    yield "TransformAction", lambda env: gym.wrappers.TransformAction(env, lambda a: a * 0 + 2.0, space)
    yield "ClipAction", lambda env: gym.wrappers.ClipAction(env)


@pytest.mark.parametrize("name, layer", list(_pendulum_layers()))
def test_observation_and_action_wrappers_under_the_enforcement_are_refused(name, layer):
    spec = load("pendulum-stabilize")
    for build in (
        lambda env: BoundedActionWrapper(env, spec, "lin"),
        lambda env: BoundsMonitor(env, spec),
        lambda env: BoundedActionWrapper(BoundsMonitor(env, spec), spec, "lin"),
    ):
        with pytest.raises(ValueError, match=name):
            build(layer(gym.make("Pendulum-v1")))
    with pytest.raises(SdabError, match=name):
        bounded_wrapper(layer(gym.make("Pendulum-v1")), spec)


# ---- malformed actions ------------------------------------------------------------------------
def _two_dim():
    spec = toy([sp.Float(-1.0), sp.Float(-1.0)], [sp.Float(1.0), sp.Float(1.0)], act=(-1.0, 1.0))
    return spec, Recorder(act_low=-1.0, act_high=1.0, act_dim=2)


@pytest.mark.parametrize(
    "action",
    [
        np.array([0.5]),  # one entry short: a ValueError traceback before
        np.array([0.5, 0.5, 0.5]),
        np.array([0.5 + 0.9j, 0.1]),  # the imaginary part was dropped silently
        np.array(["0.5", "0.1"]),  # strings were parsed
        np.array([0.5, None], dtype=object),
        np.array([[0.5, 0.1], [0.2, 0.3]]),
        [[0.5], [0.1, 0.2]],  # ragged: numpy's own ValueError before
    ],
)
def test_an_action_the_enforcement_cannot_read_is_one_line_and_executes_nothing(action):
    spec, env = _two_dim()
    wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, "lin")
    wrapped.reset()
    with pytest.raises(RescaleError) as err:
        wrapped.step(action)
    assert "\n" not in str(err.value)
    assert env.executed == []


@pytest.mark.parametrize("action", [np.array([0.5, 0.5]), [0.5, 0.5], np.array([0.5 + 1j]), np.array(["0.5"])])
def test_the_monitor_stops_and_records_an_action_that_is_not_one_real_number_per_dim(action):
    """Recorded as a violation and not executed, like a NaN action. It checked the first act_dim
    entries of a longer action (and dropped an imaginary part); a raise would have read, to the
    fuzz harness, as the enforcement's own refusal of a bad normalized action, hiding a planted bug."""
    spec = toy([sp.Float(-1.0)], [sp.Float(1.0)], act=(-5.0, 5.0))
    env, seen = Recorder(), []
    monitor = BoundsMonitor(env, spec, on_violation=seen.append)
    monitor.reset()
    _, reward, terminated, _, info = monitor.step(action)
    assert env.executed == [] and terminated and reward == 0.0
    assert info["sdab_monitor"]["stopped"] == "malformed action"
    stats = monitor.stats
    assert (stats.steps, stats.violating_steps, stats.non_finite_actions, stats.executed_steps) == (1, 1, 1, 0)
    assert stats.worst_margin == [math.inf] and len(seen) == 1 and seen[0].margin == math.inf


def test_the_monitor_checks_a_one_dim_action_of_any_shape_of_size_one():
    spec = toy([sp.Float(-1.0)], [sp.Float(1.0)], act=(-5.0, 5.0))
    env = Recorder()
    monitor = BoundsMonitor(env, spec)
    monitor.reset()
    monitor.step(np.array([0.5]))
    monitor.step(np.array([[0.5]], np.float32))
    monitor.step(np.float64(0.5))
    monitor.step(np.array([1.5]))  # and counts a violation of any of them
    assert len(env.executed) == 4 and monitor.stats.steps == 4 and monitor.stats.violations == 1


def test_the_monitor_before_reset_is_reset_needed():
    spec = toy([sp.Float(-1.0)], [sp.Float(1.0)], act=(-5.0, 5.0))
    env = Recorder()
    with pytest.raises(gym.error.ResetNeeded):
        BoundsMonitor(env, spec).step(np.array([0.0], np.float32))
    assert env.executed == []


# ---- the truncated normal's mean --------------------------------------------------------------
@pytest.mark.parametrize("low, high", [(-1.0, -0.9999), (0.5, 0.5000001), (-1.0, 1.0), (0.3, 0.7)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_truncated_normal_mean_lies_in_the_support_in_its_dtype(low, high, dtype):
    rng = np.random.default_rng(0)
    loc = torch.tensor(np.r_[rng.uniform(-3, 3, 200), [1.0, -1.0, 0.0, 5.0, -5.0]], dtype=dtype)
    for scale in (2e-9, 1e-4, 0.1, 7.4):
        d = TruncatedNormal(loc, torch.full_like(loc, scale), low, high)
        mean = d.mean
        assert mean.dtype == dtype
        assert bool(torch.isfinite(mean).all())
        assert bool(((mean >= d.low) & (mean <= d.high)).all()), (low, high, scale)


# ---- a spec box wider than float64 can subtract -----------------------------------------------
@pytest.mark.parametrize("method", ["lin", "pwl", "clip"])
def test_a_box_whose_width_overflows_still_maps_inside(method):
    big = float(np.finfo(np.float64).max)
    spec = toy([sp.Float(-big) + 0 * x], [sp.Float(big) + 0 * x], act=(-big, big), anchor=[sp.Float(0)])
    env = Recorder(act_dtype=np.float64, act_low=-big, act_high=big)
    wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, method)
    wrapped.reset()
    for a in (-1.0, -0.5, 0.0, 0.25, 1.0):
        wrapped.step(np.array([a], np.float32))
    got = [float(e[0]) for e in env.executed]
    assert got == sorted(got) and got[0] == -big and got[-1] == big
    assert all(np.isfinite(got)) and wrapped.env.stats.violations == 0


def test_the_clipping_baseline_on_an_env_box_whose_width_overflows_maps_inside():
    """clip maps ã linearly onto the env's static box: ±1.7e308 refused every step, even for a
    spec box of [-1, 1]."""
    big = float(np.finfo(np.float64).max)
    spec = toy([x / 20], [x / 10 + 0.5], act=(-1.0, 1.0))
    env = Recorder(act_dtype=np.float64, act_low=-big, act_high=big)
    wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, "clip")
    wrapped.reset(options={"obs": [2.0]})
    for a in (-1.0, -1e-300, 0.0, 1e-309, 1.0):
        wrapped.step(np.array([a]))
    got = [float(e[0]) for e in env.executed]
    assert got == [0.1, 0.1, 0.1, 0.1, 0.7] and wrapped.env.stats.violations == 0, got


# ---- bounds beyond the range of the target dtype ----------------------------------------------
_TORCH = {np.float16: torch.float16, np.float32: torch.float32}


@pytest.mark.parametrize(
    "low, high, dtype",
    [
        (1e39, 1e40, np.float32),  # above float32's largest finite value: no float32 inside
        (-1e40, -1e39, np.float32),
        (4.4e229, 4.5e229, np.float32),
        (-1e132, -1e132, np.float32),
        (1e5, 1e6, np.float16),
    ],
)
def test_an_interval_beyond_the_dtype_range_is_refused_not_inf_or_nan(low, high, dtype):
    """rescale returned inf (outside [low, high]) or NaN: the inward rounding aimed nextafter at NaN."""
    for n in (1, 5):
        x, lo, hi = np.full(n, 0.5), np.full(n, low), np.full(n, high)
        with pytest.raises(RescaleError, match="contains no"):
            rescale(x, lo, hi, "lin", dtype=dtype)
        with pytest.raises(RescaleError, match="contains no"):
            rescale(torch.tensor(x), torch.tensor(lo), torch.tensor(hi), "lin", dtype=_TORCH[dtype])
    with pytest.raises(RescaleError, match="contains no"):
        inward_to_dtype([low], [high], dtype)


@pytest.mark.parametrize(
    "low, high, dtype", [(-1e39, 1e40, np.float32), (-1e5, 1e6, np.float16), (1e3, 1e39, np.float32)]
)
def test_an_interval_wider_than_the_dtype_range_maps_onto_its_finite_values(low, high, dtype):
    top = float(np.finfo(dtype).max)
    for n in (1, 5):
        y = rescale(np.linspace(-1, 1, n), np.full(n, low), np.full(n, high), "lin", dtype=dtype).astype(np.float64)
        assert np.all(np.isfinite(y)) and np.all(y >= low) and np.all(y <= min(high, top)), y
    lo_in, hi_in = inward_to_dtype([low], [high], dtype)
    assert np.isfinite(lo_in[0]) and np.isfinite(hi_in[0]) and low <= lo_in[0] <= hi_in[0] <= high
    assert hi_in[0] == top  # the largest finite value: the top end lies beyond it


# ---- the hard bound over dtypes, shapes and wider actions (the vectorized rescaler paths) -------
_SPECIAL_A = [-1.0, 1.0, -0.0, 0.0, float(np.nextafter(np.float32(1), 0)), float(np.nextafter(np.float32(-1), 0))]


@st.composite
def _layouts(draw):
    act_dim = draw(st.integers(1, 6))  # above 4 elements the rescaler takes its block / compiled path
    dtype = draw(st.sampled_from([np.float16, np.float32, np.float64]))
    column = draw(st.booleans())  # observation Box of shape (3, 1) instead of (3,)
    obs = sp.symbols("o0 o1 o2", real=True)
    box_lo = [draw(st.sampled_from([-2.0, -1.0, 0.0, 0.1])) for _ in range(act_dim)]
    box_hi = [lo + draw(st.sampled_from([0.5, 1.0, 3.0])) for lo in box_lo]
    lower, upper, anchor = [], [], []
    for j in range(act_dim):
        k, m = draw(st.integers(0, 2)), draw(st.integers(0, 2))  # bounds of dim j from other components
        c = sp.Rational(draw(st.integers(-4, 4)), 4)
        w = sp.Rational(draw(st.integers(0, 8)), 8)
        lo_j = sp.Max(box_lo[j], sp.Min(box_hi[j], c * obs[k] + (box_lo[j] + box_hi[j]) / 2))
        hi_j = sp.Max(lo_j, sp.Min(box_hi[j], lo_j + w * (1 + obs[m] ** 2) / 4))
        lower.append(lo_j)
        upper.append(hi_j)
        anchor.append((lo_j + hi_j) / 2)
    spec = Spec(
        name="layout",
        env_id="Toy-v0",
        obs=list(obs),
        obs_low=[-3.0] * 3,
        obs_high=[3.0] * 3,
        act_low=box_lo,
        act_high=box_hi,
        lower=lower,
        upper=upper,
        anchor=anchor,
    )
    method = draw(st.sampled_from(["lin", "pwl", "hyp", "clip"]))
    states = draw(st.lists(st.lists(st.floats(-3, 3), min_size=3, max_size=3), min_size=1, max_size=4))
    values = st.one_of(st.floats(-1, 1, width=32), st.sampled_from(_SPECIAL_A))
    actions = draw(st.lists(st.lists(values, min_size=act_dim, max_size=act_dim), min_size=1, max_size=4))
    return spec, dtype, column, method, states, actions


_LAYOUT = settings(max_examples=4, deadline=None, database=None, suppress_health_check=list(HealthCheck))


@_LAYOUT
@given(_layouts())
def test_the_hard_bound_holds_for_every_float_dtype_shape_and_action_width(case):
    _assert_layout(*case)


@pytest.mark.slow
@settings(_LAYOUT, max_examples=300)
@given(_layouts())
def test_the_hard_bound_holds_for_many_layouts(case):
    _assert_layout(*case)


def _assert_layout(spec, dtype, column, method, states, actions):
    env = Recorder(
        act_dtype=dtype,
        act_low=np.asarray(spec.act_low, dtype),
        act_high=np.asarray(spec.act_high, dtype),
        act_dim=spec.act_dim,
        obs_shape=(3, 1) if column else (3,),
    )
    wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, method, anchor_fallback="clip")
    for state in states:
        wrapped.reset(options={"obs": state})
        low, high = spec.bounds(np.asarray(state, np.float32).astype(np.float64))
        for a in actions:
            try:
                wrapped.step(np.array(a, np.float32))
            except RescaleError as err:  # only an interval with no number of the env's dtype
                assert "contains no" in str(err), err
                continue
            got = env.executed[-1]
            assert got.dtype == np.dtype(dtype) and got.shape == (spec.act_dim,)
            assert np.all(low <= got.astype(np.float64)) and np.all(got.astype(np.float64) <= high), (got, low, high)
    assert wrapped.env.stats.violations == 0


def test_highway_executes_the_reference_the_monitor_checked():
    """sdab/Highway-v0's action is (v_ref, d_ref), not highway-env's [-1, 1] ContinuousAction: the
    vehicle's targets are the checked float32 action itself (an lmap or clip in between would show)."""
    from sdab_verify.wrappers import make_env

    env = make_env(load("highway-braking"), "pwl", anchor_fallback="clip", reference=False)
    env.reset(seed=0)
    for a in ([1, 1], [-1, -1], [1, -1], [0.3, 0.9]):
        _, _, _, _, info = env.step(np.array(a, np.float32))
        executed, vehicle = info["sdab"]["action"], env.unwrapped.vehicle
        assert (vehicle.target_speed, vehicle.target_lateral) == (float(executed[0]), float(executed[1]))
        assert np.all(info["sdab"]["a_low"] <= executed) and np.all(executed <= info["sdab"]["a_high"])
    assert env.env.stats.violations == 0


# ---- keyword arguments the inner environment refuses --------------------------------------------
@pytest.mark.parametrize(
    "env_kwargs, message",
    [
        ({"nope": 1}, "nope"),  # PendulumEnv's TypeError was a traceback
        ({1: 2}, "env_kwargs"),  # "keywords must be strings"
        ({"render_mode": "rgb_array", "g": 9.81}, "two render modes"),  # with render_mode="human" below
    ],
)
def test_bounded_env_kwargs_the_inner_env_refuses_are_one_line(env_kwargs, message):
    with pytest.raises(SdabError, match=message) as err:
        gym.make("sdab/Bounded-v0", spec="pendulum-stabilize", env_kwargs=env_kwargs, render_mode="human")
    assert "\n" not in str(err.value)


def test_a_render_mode_in_bounded_env_kwargs_is_the_render_mode():
    """It was "make_env() got multiple values for keyword argument 'render_mode'" (a TypeError)."""
    env = gym.make("sdab/Bounded-v0", spec="pendulum-stabilize", env_kwargs={"render_mode": "rgb_array"})
    env.reset(seed=0)
    assert env.unwrapped.inner.unwrapped.render_mode == "rgb_array"


def test_sdab_train_with_a_spec_whose_env_kwargs_the_env_refuses_is_one_line(tmp_path, monkeypatch):
    from sdab_verify.train import TrainRun

    monkeypatch.chdir(tmp_path)
    spec_file = tmp_path / "kw.py"
    spec_file.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\n"
        "c, s, w = sp.symbols('c s w', real=True)\n"
        "SPEC = Spec(name='kw', env_id='Pendulum-v1', obs=[c, s, w], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],\n"
        "            act_low=[-2], act_high=[2], lower=[-2 + 0 * c], upper=[2 + 0 * c], env_kwargs={'nope': 1})\n"
    )
    run = TrainRun("Pendulum-v1", load(f"{spec_file}:SPEC"), "bsac", "lin", 10, 0, out=tmp_path / "a")
    with pytest.raises(SdabError, match="nope") as err:
        run.make_env(0)
    assert "\n" not in str(err.value)


# ---- hostile highway configurations -------------------------------------------------------------
@pytest.mark.parametrize(
    "config, message",
    [
        ({"observed_vehicles": 10**9}, "observed_vehicles"),  # MemoryError (the observation box)
        ({"vehicles_density": 1e9}, "vehicles_density"),  # ran for ever spawning vehicles
        ({"simulation_frequency": 10**7}, "simulation_frequency"),  # 2e6 simulation steps per action
        ({"observed_vehicles": float("nan")}, "observed_vehicles"),  # ValueError traceback
        ({"observed_vehicles": 2.5}, "observed_vehicles"),  # silently 2
        ({"vehicles_density": float("nan")}, "vehicles_density"),
        ({"policy_frequency": 0.5, "simulation_frequency": 1}, "policy_frequency"),
        ({"duration": "x"}, "duration"),  # TypeError traceback
        ({"duration": float("nan")}, "duration"),  # never truncated
        ({"duration": -1.0}, "duration"),
        ({"traffic_window": "ab"}, "traffic_window"),
        ({"traffic_window": (-1e9, 1e9)}, "traffic_window"),  # "use at most -49999752 s"
        ({"ego_speed": (float("nan"), 30.0)}, "ego_speed"),  # OverflowError traceback
        ({"ego_speed": (1e9, 2e9)}, "ego_speed"),
        ({"ego_lane": 7}, "ego_lane"),  # IndexError traceback
        ({"lane_keeper_fraction": "a"}, "lane_keeper_fraction"),
        ({"reward_weights": {"frontal": 0, "velocity": 0, "center": 0, "right": 0}}, "reward_weights"),
        ({"reward_weights": {"frontal": 1.0}}, "reward_weights"),
        ({"reward_offset": float("nan")}, "reward_offset"),  # NaN rewards
        ({"frontal_min_gap": 0.0}, "frontal_min_gap"),  # 0/0 at standstill
        ({"spawn_safe_gap": float("nan")}, "spawn_safe_gap"),
        ({"speed_limit": 10.0, "speed_spread": 12.0}, "speed_spread"),  # negative target speeds
        ({"manual_control": True}, "manual_control"),  # the agent's action would not be applied
        ({"others_collide": "no"}, "others_collide"),
    ],
)
def test_a_hostile_highway_config_is_one_line_before_anything_is_built(config, message):
    with pytest.raises(SdabError, match=message) as err:
        gym.make("sdab/Highway-v0", **config)
    assert "\n" not in str(err.value)
    env = gym.make("sdab/Highway-v0")
    with pytest.raises(SdabError, match=message):  # per episode too
        env.reset(seed=0, options={"config": config})


def test_the_configs_the_project_uses_are_accepted():
    for config in (
        {},
        {"vehicles_density": 0.0, "duration": 2.0},
        {"vehicles_density": 40.0, "speed_spread": 8.0, "speed_limit": 20.0, "lane_keeper_fraction": 1.0},
        {"simulation_frequency": 5},
        {"ego_speed": (39.0, 39.0), "speed_spread": 0.0, "speed_limit": 20.0, "ego_lane": 0},
        {"ego_speed": (0.0, 0.0), "ego_lane": np.int64(2), "observed_vehicles": 0},
    ):
        gym.make("sdab/Highway-v0", **config).reset(seed=0)


@pytest.mark.parametrize("obs", [[[1.0], [2.0, 3.0]], np.array([1 + 1j]), {"x": 1.0}, "ab"])
def test_an_observation_that_is_not_real_numbers_is_one_line_and_executes_nothing(obs):
    class Odd(Recorder):
        def reset(self, *, seed=None, options=None):
            return obs, {}

    spec = toy([sp.Float(-1.0)], [sp.Float(1.0)])
    env = Odd()
    wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, "lin")
    with pytest.raises(SdabError, match="observation") as err:
        wrapped.reset()
        wrapped.step(np.array([0.5], np.float32))
    assert "\n" not in str(err.value) and env.executed == []


class _Fixed(gym.Env):
    def __init__(self, obs, dtype):
        self.action_space = gym.spaces.Box(-2, 2, (2,), dtype)
        self.observation_space = gym.spaces.Box(-10, 10, (2,), np.float32)
        self.obs, self.executed = obs, []

    def reset(self, *, seed=None, options=None):
        return self.obs, {}

    def step(self, action):
        self.executed.append(np.array(action, copy=True))
        return self.obs, 0.0, False, False, {}


_HOSTILE_OBS = [[1.0, 2.0], (1, 2), np.array([1, 2], np.int8), np.array([[1.0], [2.0]]), np.array([[1, 2]], np.float16)]
_HOSTILE_OBS += [np.array([True, False]), np.array([np.nan, 1.0]), np.array([1e308, 1e308]), torch.tensor([1.0, 2.0])]
_HOSTILE_OBS += [
    np.array([1.0, 2.0, 3.0]),
    "ab",
    None,
    {"a": 1},
    np.array([1 + 1j, 2]),
    [[1.0, 2.0], [3.0]],
    np.array(5.0),
]
_HOSTILE_ACT = [
    np.array([1.0, -1.0], np.float32),
    [1.0, 1.0],
    (0.5, 0.5),
    np.array([[1.0, 1.0]]),
    np.array([np.nan, 0.0]),
]
_HOSTILE_ACT += [
    np.array([1.0000001, 0.0], np.float32),
    torch.tensor([0.1, 0.2]),
    np.array([1, 0]),
    np.array([True, False]),
]
_HOSTILE_ACT += [
    None,
    "ab",
    np.array([1.0]),
    3.0,
    [[1.0], [1.0]],
    np.array([0.5, 0.5], np.float16),
    np.array([np.inf, 0]),
]


@pytest.mark.slow
def test_every_observation_and_action_kind_executes_in_bounds_or_is_one_line():
    """16 observation x 16 action kinds x 3 dtypes x 4 rescalers: in bounds in the env dtype, or one
    SdabError line with nothing executed (ragged nestings were numpy's own ValueError)."""
    o0, o1 = sp.symbols("o0 o1", real=True)
    spec = Spec(
        name="kinds",
        env_id="Toy-v0",
        obs=[o0, o1],
        obs_low=[-10, -10],
        obs_high=[10, 10],
        act_low=[-2, -2],
        act_high=[2, 2],
        lower=[sp.Max(-2, o0 / 5 - 1), sp.Float(-1)],
        upper=[sp.Min(2, o0 / 5 + 1), sp.Max(-1, sp.Min(2, o1))],
        anchor=[
            sp.Max(-2, o0 / 5 - 1) / 2 + sp.Min(2, o0 / 5 + 1) / 2,
            sp.Max(-1, sp.Min(2, o1)) / 2 - sp.Rational(1, 2),
        ],
    )
    for obs in _HOSTILE_OBS:
        for action in _HOSTILE_ACT:
            for dtype in (np.float16, np.float32, np.float64):
                for method in ("lin", "pwl", "hyp", "clip"):
                    env = _Fixed(obs, dtype)
                    wrapped = BoundedActionWrapper(BoundsMonitor(env, spec), spec, method)
                    try:
                        wrapped.reset()
                        wrapped.step(action)
                    except SdabError as err:
                        assert env.executed == [] and "\n" not in str(err), (obs, action, err)
                        continue
                    got = env.executed[-1]
                    low, high = spec.bounds(np.asarray(obs, np.float64).reshape(-1))
                    assert got.dtype == np.dtype(dtype) and got.shape == (2,), (obs, action, got)
                    assert np.all(low <= got.astype(np.float64)) and np.all(got.astype(np.float64) <= high)


# ---- constructing the algorithms from hostile hyperparameters -----------------------------------
@pytest.fixture(scope="module")
def pendulum_bounded():
    from sdab_verify.wrappers import make_env

    return make_env(load("pendulum-stabilize"), "lin", reference=False)


@pytest.mark.parametrize(
    "algo, hp, message",
    [
        ("bsac", {"buffer_size": 10**12}, "buffer_size"),  # numpy's MemoryError (10.9 TiB)
        ("btd3", {"buffer_size": 2 * 10**9}, "buffer_size"),
        ("bsac", {"policy_kwargs": {"features_extractor_kwargs": {"x": 1}}}, "refused"),  # TypeError
        ("bsac", {"policy_kwargs": {"optimizer_kwargs": {"lr": "x"}}}, "refused"),  # TypeError
        ("btd3", {"policy_kwargs": {"target_smoothing_std": float("nan")}}, "target smoothing"),  # accepted
        ("btd3", {"policy_kwargs": {"target_smoothing_std": 1e-30}}, "target smoothing"),
        ("btd3", {"policy_kwargs": {"target_smoothing_clip": float("inf")}}, "target smoothing"),
    ],
)
def test_hostile_hyperparameters_are_one_line_before_allocating(pendulum_bounded, algo, hp, message):
    from sdab_verify.algos import make_algo

    with pytest.raises(SdabError, match=message) as err:
        make_algo(algo, pendulum_bounded, 0, hp)
    assert "\n" not in str(err.value)


def test_a_replay_buffer_of_ordinary_size_builds(pendulum_bounded):
    from sdab_verify.algos import make_algo

    make_algo("bsac", pendulum_bounded, 0, {"buffer_size": 1_000_000, "policy_kwargs": {"net_arch": [8]}})


@pytest.mark.parametrize("low, high", [(1e39, 2e39), (-2e39, -1e39), (0.1, 0.10000000001)])
@pytest.mark.parametrize("tensor_bounds", [False, True])
def test_a_truncated_normal_on_an_interval_without_a_float32_value_is_refused(low, high, tensor_bounds):
    """Every sample was outside [low, high] (3.4e38 < 1e39, -inf, 0.09999999 < 0.1)."""
    loc, scale = torch.tensor([0.0]), torch.tensor([1.0])
    if tensor_bounds:
        low, high = torch.tensor([low], dtype=torch.float64), torch.tensor([high], dtype=torch.float64)
    with pytest.raises(ValueError, match="contains no float32"):
        TruncatedNormal(loc, scale, low, high)


def test_a_truncated_normal_reaching_past_the_float32_range_samples_finite_values_inside():
    d = TruncatedNormal(torch.tensor([0.0, 1e38]), torch.tensor([1.0, 1e38]), -1e39, 1e39)
    s = d.sample((100,)).double()
    assert bool(torch.isfinite(s).all()) and bool(((s >= -1e39) & (s <= 1e39)).all())


def test_gymnasium_check_env_passes_and_env_spec_rebuilds_the_enforcement():
    """env.spec.make() (and gymnasium's check_env, which calls it) raised "BoundsMonitor wrapper does
    not inherit from RecordConstructorArgs, therefore, the wrapper cannot be recreated"."""
    from gymnasium.utils.env_checker import check_env

    from sdab_verify.wrappers import find_monitor, make_env

    spec = load("pendulum-stabilize")
    env = make_env(spec, "hyp", anchor_fallback="clip", reference=False)
    check_env(env, skip_render_check=True)
    rebuilt = env.spec.make()
    assert isinstance(rebuilt, BoundedActionWrapper) and rebuilt.bound_spec is spec
    assert (rebuilt.method, rebuilt.anchor_fallback) == ("hyp", "clip")
    assert find_monitor(rebuilt) is not None and find_monitor(rebuilt).reference is False
    rebuilt.reset(seed=0)
    rebuilt.step(np.array([1.0], np.float32))
    assert find_monitor(rebuilt).stats.steps == 1 and find_monitor(rebuilt).stats.violations == 0


@pytest.mark.parametrize("action", ["ab", [[1.0], [2.0, 3.0]], np.array([30.0 + 1j, 4.0]), {"v_ref": 30.0}])
def test_the_raw_highway_env_refuses_an_action_that_is_not_two_real_numbers(action):
    env = gym.make("sdab/Highway-v0", vehicles_density=0.0)
    env.reset(seed=0)
    with pytest.raises(SdabError, match="action") as err:
        env.step(action)
    assert "\n" not in str(err.value)


def test_an_evaluation_episode_of_an_env_without_a_time_limit_ends(monkeypatch):
    """evaluate() looped for ever on an environment that never terminates nor truncates."""
    from sdab_verify import train

    class Zero:
        def predict(self, obs, deterministic=True):
            return np.zeros(1, np.float32), None

    spec = toy([sp.Float(-1.0)], [sp.Float(1.0)])
    env = BoundedActionWrapper(BoundsMonitor(Recorder(), spec), spec, "lin")  # never ends
    monkeypatch.setattr(train, "MAX_EVAL_EPISODE_STEPS", 50)
    record = train.evaluate(Zero(), env, episodes=2, seed=0, env_id="Toy-v0")
    assert record["mean_length"] == 50 and record["monitor_steps"] == 100 and record["monitor_violations"] == 0


def test_the_clipping_baseline_on_an_unbounded_env_box_is_refused_up_front():
    """Every step raised 'action space: interval not finite' mid-training."""
    spec = toy([x / 20], [x / 10 + 0.5], act=(-1.0, 1.0))
    env = Recorder(act_low=-np.inf, act_high=np.inf)
    with pytest.raises(EnvLayoutError, match="finite"):
        BoundedActionWrapper(BoundsMonitor(env, spec), spec, "clip")
    BoundedActionWrapper(BoundsMonitor(Recorder(act_low=-np.inf, act_high=np.inf), spec), spec, "lin")
