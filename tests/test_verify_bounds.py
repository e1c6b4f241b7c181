"""Differential tests of the verifier's sound bounds against exact evaluation (hypothesis).

* the action bounds of random ReLU/Tanh networks over random boxes contain the float32 torch
  execution (SB3's computation) at every sampled input, CROWN is never looser than IBP;
* the mpmath.iv enclosures of a_L, a_U contain the spec's own float64 evaluation at sampled
  states of random boxes (shipped specs), and relations exclude only boxes without domain states;
* the angle measure agrees with Monte Carlo; the Marabou threshold is on the safe side.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdab_verify import spec as specs
from sdab_verify.verify.marabou import pre_threshold
from sdab_verify.verify.measure import arc_fraction
from sdab_verify.verify.network import ActorNet
from sdab_verify.verify.propagate import action_bounds, pre_activation_bounds
from sdab_verify.verify.spec_bounds import SpecEnclosure

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _random_net(seed: int, act: str, depth: int, width: int, scale: float, box: tuple = (-2.0, 2.0)) -> ActorNet:
    rng = np.random.default_rng(seed)
    dims = [3] + [width] * depth + [1]
    Ws = [rng.normal(0, scale, (o, i)).astype(np.float32).astype(np.float64) for i, o in zip(dims, dims[1:])]
    bs = [rng.normal(0, 0.5, o).astype(np.float32).astype(np.float64) for o in dims[1:]]
    acts = [act] * depth + ["identity"]
    low, high = (float(np.float32(v)) for v in box)
    return ActorNet(Ws, bs, acts, "tanh", np.array([low]), np.array([high]), False)


def _torch_actions(net: ActorNet, x: np.ndarray) -> np.ndarray:
    """What SB3 computes: float32 obs, float32 Linear/activations, tanh, numpy float32 unscale."""
    import torch

    h = torch.from_numpy(x.astype(np.float32))
    with torch.no_grad():
        for W, b, act in zip(net.weights, net.biases, net.activations):
            h = torch.nn.functional.linear(
                h, torch.from_numpy(W.astype(np.float32)), torch.from_numpy(b.astype(np.float32))
            )
            h = torch.relu(h) if act == "relu" else (torch.tanh(h) if act == "tanh" else h)
        t = torch.tanh(h).numpy()
    low, high = net.action_low.astype(np.float32), net.action_high.astype(np.float32)
    return (low + (0.5 * (t + 1.0) * (high - low))).astype(np.float64)


@SETTINGS
@given(
    seed=st.integers(0, 10_000),
    act=st.sampled_from(["relu", "tanh"]),
    depth=st.integers(1, 3),
    width=st.sampled_from([2, 8, 32]),
    scale=st.sampled_from([0.3, 1.0, 3.0]),
    log_width=st.floats(-9, 0.5),
    box=st.sampled_from([(-2.0, 2.0), (-1.0, 1.0), (-0.3, 3.7), (0.1, 0.7)]),
)
def test_action_bounds_contain_float32_execution(seed, act, depth, width, scale, log_width, box):
    net = _random_net(seed, act, depth, width, scale * (30 if seed % 3 == 0 else 1), box)  # 1/3 saturated
    rng = np.random.default_rng(seed + 1)
    centre = rng.uniform(-1, 1, 3)
    half = 10.0**log_width * rng.uniform(0.1, 1, 3)
    lo, hi = centre - half, centre + half
    a_lo, a_hi = action_bounds(net, lo[None], hi[None])
    x = np.concatenate([rng.uniform(lo, hi, (400, 3)), lo[None], hi[None]])
    a = _torch_actions(net, x)
    assert np.all(a >= a_lo[0]) and np.all(a <= a_hi[0]), (a.min(), a.max(), a_lo, a_hi)
    i_lo, i_hi = action_bounds(net, lo[None], hi[None], crown=False)
    assert a_lo[0, 0] >= i_lo[0, 0] - 1e-12 and a_hi[0, 0] <= i_hi[0, 0] + 1e-12


def test_point_box_off_the_float32_grid_is_widened():
    """lo = hi = x (not a float32): the bound must hold at float32(x), what the policy sees.

    m = x - float32(0.1) is -1.5e-9 at x = 0.1 + 1e-12 but exactly 0 at float32(x) = float32(0.1)."""
    b = float(np.float32(0.1))
    net = ActorNet(
        [np.array([[1.0, 0.0, 0.0]])], [np.array([-b])], ["identity"], "tanh", np.array([-2.0]), np.array([2.0]), False
    )
    x = np.array([[0.1 + 1e-12, 0.0, 0.0]])
    a_lo, a_hi = action_bounds(net, x, x)
    a = _torch_actions(net, x)
    assert a[0, 0] == 0.0 and net.pre_activation(x)[0, 0] < -1e-9
    assert a_lo[0, 0] <= a[0, 0] <= a_hi[0, 0]


@pytest.mark.parametrize("box", [(-2.0, 2.0), (-0.3, 3.7), (0.1, 0.7)])
def test_saturated_actor_is_inside_its_action_box_exactly(box):
    """tanh(±100) = ±1 in float32: the executed action is the box end, and the bound is that end, not beyond."""
    net = ActorNet(
        [np.array([[100.0, 0.0, 0.0]])],
        [np.array([0.0])],
        ["identity"],
        "tanh",
        np.array([float(np.float32(box[0]))]),
        np.array([float(np.float32(box[1]))]),
        False,
    )
    for x in (1.0, -1.0):
        pt = np.array([[x, 0.0, 0.0]])
        a = _torch_actions(net, pt)[0, 0]
        a_lo, a_hi = action_bounds(net, pt, pt)
        assert a_lo[0, 0] <= a <= a_hi[0, 0]
        assert (a_hi[0, 0] == a) if x > 0 else (a_lo[0, 0] == a)


def test_pre_activation_error_bound_is_part_of_the_interval():
    net = _random_net(5, "tanh", 2, 32, 1.0)
    lo, hi = np.full((1, 3), -0.5), np.full((1, 3), 0.5)
    m_lo, m_hi, err = pre_activation_bounds(net, lo, hi, with_error=True)
    assert np.all(err > 0) and np.all(m_hi - m_lo > 2 * err)


@pytest.mark.parametrize("name", ["pendulum-stabilize", "pendulum-avoid", "lunar-stabilize"])
@SETTINGS
@given(data=st.data())
def test_spec_enclosures_contain_the_float64_evaluator(name, data):
    spec = specs.load(name)
    enc = SpecEnclosure(spec)
    seed = data.draw(st.integers(0, 10_000))
    rng = np.random.default_rng(seed)
    lo_d, hi_d = np.asarray(spec.obs_low), np.asarray(spec.obs_high)
    frac = data.draw(st.sampled_from([1e-6, 1e-3, 0.05, 0.3, 1.0]))
    width = (hi_d - lo_d) * frac * rng.uniform(0.1, 1, spec.obs_dim)
    lo = rng.uniform(lo_d, hi_d - width)
    hi = lo + width
    pts = np.concatenate([rng.uniform(lo, hi, (300, spec.obs_dim)), lo[None], hi[None]])
    low, high = spec.evaluate_unguarded(pts)
    for j, e in enumerate(enc.bounds(lo, hi)):
        if e is None:
            continue
        (L0, L1), (U0, U1) = e
        ok = np.isfinite(low[:, j]) & np.isfinite(high[:, j])
        assert np.all(low[ok, j] >= L0) and np.all(low[ok, j] <= L1)
        assert np.all(high[ok, j] >= U0) and np.all(high[ok, j] <= U1)


@SETTINGS
@given(theta=st.floats(-np.pi, np.pi), dtheta=st.floats(-8, 8), half=st.floats(1e-7, 0.5))
def test_relation_never_excludes_a_box_around_a_real_state(theta, dtheta, half):
    spec = specs.load("pendulum-stabilize")
    enc = SpecEnclosure(spec)
    s = np.array([np.cos(theta), np.sin(theta), dtheta]).astype(np.float32).astype(np.float64)
    assert not enc.relations_exclude(s - half, s + half, 1e-6)


@pytest.mark.parametrize("fn", ["atan", "tanh", "exp", "Abs", "floor", "sign"])
def test_elementary_function_enclosures(fn):
    import sympy as sp

    from sdab_verify.spec import Spec

    x, y = sp.symbols("x y", real=True)
    f = getattr(sp, fn)
    spec = Spec(
        name="fn",
        env_id="Pendulum-v1",
        obs=[x, y],
        obs_low=[-3, -1],
        obs_high=[3, 1],
        act_low=[-30.0],
        act_high=[30.0],
        lower=[f(x) - 5],
        upper=[f(x) * y + 25],
    )
    enc = SpecEnclosure(spec)
    rng = np.random.default_rng(0)
    for _ in range(30):
        lo = rng.uniform([-3, -1], [2.9, 0.9])
        hi = lo + rng.uniform(0, [3 - lo[0], 1 - lo[1]])
        (L0, L1), (U0, U1) = enc.bounds(lo, hi)[0]
        pts = np.concatenate([rng.uniform(lo, hi, (200, 2)), lo[None], hi[None]])
        low, high = spec.evaluate_unguarded(pts)
        assert np.all((low[:, 0] >= L0) & (low[:, 0] <= L1) & (high[:, 0] >= U0) & (high[:, 0] <= U1))


def test_relation_excludes_a_box_off_the_circle():
    enc = SpecEnclosure(specs.load("pendulum-stabilize"))
    assert enc.relations_exclude([0.0, 0.0, -8.0], [0.5, 0.5, 8.0], 1e-6)


@SETTINGS
@given(seed=st.integers(0, 10_000))
def test_arc_fraction_matches_monte_carlo(seed):
    rng = np.random.default_rng(seed)
    c0, c1 = np.sort(rng.uniform(-1.2, 1.2, 2))
    s0, s1 = np.sort(rng.uniform(-1.2, 1.2, 2))
    theta = np.linspace(-np.pi, np.pi, 400_001)[:-1]
    inside = (np.cos(theta) >= c0) & (np.cos(theta) <= c1) & (np.sin(theta) >= s0) & (np.sin(theta) <= s1)
    assert abs(arc_fraction(c0, c1, s0, s1) - inside.mean()) < 1e-4


@SETTINGS
@given(action=st.floats(-1.999, 1.999), side=st.sampled_from(["lower", "upper"]))
def test_marabou_threshold_is_on_the_safe_side(action, side):
    net = _random_net(0, "relu", 1, 2, 1.0)
    m = pre_threshold(net, 0, action, side)
    real = -2.0 + (np.tanh(m) + 1) * 2.0
    assert (real >= action - 1e-12) if side == "lower" else (real <= action + 1e-12)


class _TorchAgent:
    """A stand-in for LoadedAgent: predict runs the ActorNet exactly as SB3 would (float32 torch)."""

    def __init__(self, net: ActorNet) -> None:
        self.net = net
        self.normalization = None

    def predict(self, obs, deterministic=True):
        return _torch_actions(self.net, np.asarray(obs, dtype=np.float64)), None


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    act=st.sampled_from(["relu", "tanh"]),
    t=st.floats(-0.9, 0.9),
    u=st.floats(-1.5, 1.9),
    k=st.floats(-1, 1),
)
def test_end_to_end_proved_cells_survive_dense_sampling(seed, act, t, u, k):
    """Random networks x random piecewise specs: no sampled violation ever lies in a proved cell."""
    import sympy as sp

    from sdab_verify.spec import Spec
    from sdab_verify.verify.search import CODES, Options, Search

    x, y, z = sp.symbols("x y z", real=True)
    spec = Spec(
        name="random",
        env_id="Pendulum-v1",
        obs=[x, y, z],
        obs_low=[-1, -1, -1],
        obs_high=[1, 1, 1],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.nsimplify(k) * y - 1],
        upper=[sp.Piecewise((sp.nsimplify(u), x < sp.nsimplify(t)), (2, True))],
    )
    net = _random_net(seed, act, 2, 8, 1.0)
    agent = _TorchAgent(net)
    search = Search(agent, net, spec, Options(budget_s=1.5, seed=seed), marabou=None)
    search.run()
    rng = np.random.default_rng(seed)
    states = rng.uniform(-1, 1, (20000, 3)).astype(np.float32).astype(np.float64)
    states[:2000, 0] = np.float32(t)  # on the switching plane
    actions = agent.predict(states)[0]
    low, high = spec.evaluate_unguarded(states)
    violating = np.any((actions < low) | (actions > high), axis=1)
    proved = search.tree.locate(states) == CODES["proved"]
    assert not np.any(violating & proved)
