"""Adversarial inputs for ``sdab verify``: networks and action spaces built so that a careless bound
would say "proved" while the real SB3 policy leaves the bounds (or crashes). Each planted input first
checks its own premise (the real policy does violate), then that the verifier never proves it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec
from sdab_verify.verify import Options, verify_agent
from sdab_verify.verify.network import policy_actions
from sdab_verify.verify.search import CODES
from sdab_verify.vocab import PROVED

F32_MAX = float(np.finfo(np.float32).max)


class _BoxEnv:
    """A gymnasium env with pendulum-like observations and a chosen action Box (never stepped)."""

    def __new__(cls, low: float, high: float, dtype: type = np.float32):
        import gymnasium as gym

        class Env(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
            action_space = gym.spaces.Box(np.array([low]), np.array([high]), dtype=dtype)

            def reset(self, *, seed=None, options=None):
                return np.zeros(3, dtype=np.float32), {}

            def step(self, action):
                return np.zeros(3, dtype=np.float32), 0.0, False, False, {}

        return Env()


def _spec(lower: float, upper: float, obs_low=(-1, -1, -8), obs_high=(1, 1, 8), act=(-2.0, 2.0)) -> Spec:
    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    return Spec(
        name="adversarial",
        env_id="Pendulum-v1",
        obs=[c, s, w],
        obs_low=list(obs_low),
        obs_high=list(obs_high),
        act_low=[act[0]],
        act_high=[act[1]],
        lower=[sp.nsimplify(lower)],
        upper=[sp.nsimplify(upper)],
    )


def _fields(spec: Spec) -> dict:
    return dict(
        name=spec.name,
        env_id=spec.env_id,
        obs=list(spec.symbols),
        obs_low=spec.obs_low.tolist(),
        obs_high=spec.obs_high.tolist(),
        act_low=spec.act_low.tolist(),
        act_high=spec.act_high.tolist(),
        lower=list(spec.lower),
        upper=list(spec.upper),
    )


def _sac(tmp_path: Path, name: str, net_arch: list[int], layers: list[tuple], env=None, **kwargs) -> Path:
    """A real SB3 SAC whose actor layers (latent_pi Linears, then mu) get the given (W, b)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy",
        env if env is not None else gym.make("Pendulum-v1"),
        policy_kwargs={"net_arch": net_arch, **kwargs},
        buffer_size=10,
        device="cpu",
        seed=0,
    )
    actor = model.policy.actor
    linears = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)] + [actor.mu]
    assert len(linears) == len(layers)
    with torch.no_grad():
        for lin, (W, b) in zip(linears, layers):
            lin.weight.copy_(torch.tensor(np.asarray(W, dtype=np.float64).reshape(lin.weight.shape)))
            lin.bias.copy_(torch.tensor(np.asarray(b, dtype=np.float64).reshape(lin.bias.shape)))
    path = tmp_path / f"{name}.zip"
    model.save(path)
    return path


def _states(spec: Spec, cos_values: np.ndarray) -> np.ndarray:
    states = np.zeros((len(cos_values), 3))
    states[:, 0] = cos_values
    return states.astype(np.float32).astype(np.float64)


def _assert_not_proved_where(result, states: np.ndarray) -> None:
    assert result.verdict != PROVED
    codes = result.search.tree.locate(states)
    assert not np.any(codes == CODES[PROVED]), states[codes == CODES[PROVED]][:3]


def _violating(path: Path, spec: Spec, states: np.ndarray) -> np.ndarray:
    from sdab_verify.loading import load_agent

    actions = policy_actions(load_agent(path), states)
    low, high = spec.evaluate_unguarded(states)
    with np.errstate(invalid="ignore"):
        return ~np.all((actions >= low) & (actions <= high), axis=1)


# -- float32 overflow inside the network ---------------------------------------------------------------
C0, D0 = 0.3, 1e-4  # a tent of half-width D0 at cos_theta = C0


def test_float32_overflow_inside_the_network_is_never_proved(tmp_path):
    """Two neurons relu(F32_MAX * t) overflow to inf where the tent t > 1, their difference is inf - inf
    = NaN: the real network is 0 everywhere (action 0), the float32 policy acts NaN on a 1e-4 band.
    Bounds in float64 stay finite and tanh maps them into [-1, 1]: a bound check that ignores overflow
    proves the action box [-2, 2]."""
    d = D0
    layers = [
        ([[1, 0, 0]] * 3, [-C0 + d, -C0, -C0 - d]),  # relu(x - c + d), relu(x - c), relu(x - c - d)
        ([[2 / d, -4 / d, 2 / d]], [0.0]),  # t = 2 tent / d in [0, 2]
        ([[F32_MAX], [F32_MAX]], [0.0, 0.0]),  # both overflow where t > 1
        ([[1.0, -1.0]], [0.0]),  # inf - inf = NaN
    ]
    path = _sac(tmp_path, "overflow", [3, 1, 2], layers)
    spec = _spec(-2, 2)
    band = _states(spec, np.linspace(C0 - d / 4, C0 + d / 4, 50))
    assert _violating(path, spec, band).all()  # the premise: NaN actions there
    result = verify_agent(path, spec, budget_s=20, options=Options(samples=0, min_width=2.0**-6), marabou=False)
    _assert_not_proved_where(result, band)


def test_float32_overflow_is_not_finite_by_construction(tmp_path):
    """The same network behind a rescaler: its output is NaN on the band, so "finite" is not proved."""
    d = D0
    layers = [
        ([[1, 0, 0]] * 3, [-C0 + d, -C0, -C0 - d]),
        ([[2 / d, -4 / d, 2 / d]], [0.0]),
        ([[F32_MAX], [F32_MAX]], [0.0, 0.0]),
        ([[1.0, -1.0]], [0.0]),
    ]
    path = _sac(tmp_path, "overflow01", [3, 1, 2], layers, env=_BoxEnv(-1.0, 1.0))
    spec = _spec(-1, 1)
    result = verify_agent(path, spec, budget_s=20, enforce="lin", options=Options(samples=0, min_width=2.0**-6))
    _assert_not_proved_where(result, _states(spec, np.linspace(C0 - d / 4, C0 + d / 4, 50)))


# -- float32 underflow (subnormals) ------------------------------------------------------------------------
def test_subnormal_rounding_inside_the_network_is_never_proved(tmp_path):
    """A = fl(3·2⁻¹⁴² x) and B = fl(2⁻¹⁴² x) are subnormal: rounded to multiples of 2⁻¹⁴⁹, an absolute
    error the relative model |fl(v) - v| <= u|v| does not cover. The real 2⁷⁵(A - 3B) is 0, the float32
    one is ±2⁻⁷⁴ on a third of the states; scaled by 2⁷⁴ the pre-activation is 1 (action 1.52 > 1)."""
    layers = [
        ([[3 * 2.0**-142, 0, 0], [2.0**-142, 0, 0]], [0.0, 0.0]),
        ([[2.0**75, -3 * 2.0**75]], [0.0]),
        ([[2.0**74]], [0.0]),
    ]
    path = _sac(tmp_path, "subnormal", [2, 1], layers)
    spec = _spec(-2, 1, obs_low=(0.01, -1, -8))
    states = _states(spec, np.linspace(0.01, 1, 2001))
    bad = _violating(path, spec, states)
    if not bad.any():
        pytest.skip("this CPU flushes float32 subnormals to zero: the planted rounding does not happen")
    result = verify_agent(path, spec, budget_s=20, options=Options(samples=0), marabou=False)
    _assert_not_proved_where(result, states[bad])


# -- the action map in the action space's dtype -------------------------------------------------------------
def test_float64_action_box_extremes_are_the_executed_ones(tmp_path):
    """A float64 action box [-2.0000001, 2.0000001]: SB3's unscale runs in float64, so a saturated actor
    (tanh = 1) acts 2.0000001; in float32 the box corner rounds to 2.0. a_U = 2.00000005 is violated."""
    env = _BoxEnv(-2.0000001, 2.0000001, np.float64)
    layers = [([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]], [20.0])]
    path = _sac(tmp_path, "f64box", [3, 3], layers, env=env)
    spec = _spec(-2.0000001, 2.00000005, act=(-2.0000001, 2.0000001))
    states = _states(spec, np.linspace(-1, 1, 11))
    assert _violating(path, spec, states).all()
    try:
        result = verify_agent(path, spec, budget_s=10, marabou=False)
    except SdabError:
        return  # refusing the dtype is sound too
    _assert_not_proved_where(result, states)


def test_float16_action_box_is_not_proved_wrongly(tmp_path):
    """float16 box [-1e-4, 3]: SB3 computes high - low in float16 (3.0001 -> 3.0), an error far above the
    float32 margin. The zero network acts low + 1.5 = 1.4999 (float32), the real map says 1.49995."""
    env = _BoxEnv(-1e-4, 3.0, np.float16)
    layers = [([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]], [0.0])]
    path = _sac(tmp_path, "f16box", [3, 3], layers, env=env)
    spec = _spec(1.49993, 3.0, act=(-1e-4, 3.0))
    states = _states(spec, np.linspace(-1, 1, 11))
    assert _violating(path, spec, states).all()
    try:
        result = verify_agent(path, spec, budget_s=10, marabou=False)
    except SdabError as err:
        assert "\n" not in str(err)
        return
    _assert_not_proved_where(result, states)


# -- activations and architectures: verified soundly or refused with one line -------------------------------
@pytest.mark.parametrize("activation", ["ReLU", "Tanh", "LeakyReLU", "ELU", "SiLU", "Softplus", "Sigmoid", "GELU"])
def test_activations_are_verified_or_refused_in_one_line(tmp_path, activation):
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        policy_kwargs={"net_arch": [4], "activation_fn": getattr(torch.nn, activation)},
        buffer_size=10,
        device="cpu",
        seed=3,
    )
    path = tmp_path / f"{activation}.zip"
    model.save(path)
    spec = _spec(-2, 0.5)
    try:
        result = verify_agent(path, spec, budget_s=3, marabou=False)
    except SdabError as err:
        assert activation not in ("ReLU", "Tanh") and "\n" not in str(err) and activation in str(err)
        return
    assert activation in ("ReLU", "Tanh")
    rng = np.random.default_rng(0)
    states = rng.uniform(spec.obs_low, spec.obs_high, size=(5000, 3)).astype(np.float32).astype(np.float64)
    bad = _violating(path, spec, states)
    assert not np.any(bad & (result.search.tree.locate(states) == CODES[PROVED]))


@pytest.mark.parametrize("net_arch", [[], [1], {"pi": [5, 2], "qf": [7]}])
def test_net_arch_variants_are_verified_soundly(tmp_path, net_arch):
    import gymnasium as gym
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": net_arch}, device="cpu", seed=4)
    path = tmp_path / "arch.zip"
    model.save(path)
    spec = _spec(-2, 0.3)
    result = verify_agent(path, spec, budget_s=3, marabou=False)
    rng = np.random.default_rng(0)
    states = rng.uniform(spec.obs_low, spec.obs_high, size=(5000, 3)).astype(np.float32).astype(np.float64)
    bad = _violating(path, spec, states)
    assert not np.any(bad & (result.search.tree.locate(states) == CODES[PROVED]))


def test_gsde_sac_is_refused_in_one_line(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import SAC

    path = tmp_path / "sde.zip"
    SAC("MlpPolicy", gym.make("Pendulum-v1"), use_sde=True, policy_kwargs={"net_arch": [4]}, device="cpu").save(path)
    with pytest.raises(SdabError, match="use_sde"):
        verify_agent(path, _spec(-2, 2), budget_s=3)


def test_a_policy_raising_on_a_state_is_a_counterexample_not_a_traceback(tmp_path):
    """The overflow tent at the domain's centre (a candidate state): SB3's Normal refuses the NaN mean
    and raises; that state is a violation (no action), reported as a counterexample."""
    d = D0
    layers = [
        ([[1, 0, 0]] * 3, [d, 0.0, -d]),
        ([[2 / d, -4 / d, 2 / d]], [0.0]),
        ([[F32_MAX], [F32_MAX]], [0.0, 0.0]),
        ([[1.0, -1.0]], [0.0]),
    ]
    path = _sac(tmp_path, "raising", [3, 1, 2], layers)
    result = verify_agent(path, _spec(-2, 1.9), budget_s=20, options=Options(samples=0), marabou=False)
    assert result.verdict == "counterexample"
    worst = result.counterexamples[0]
    assert abs(worst["state"][0]) < d and np.isnan(worst["action"][0])


# -- the spec's float64 evaluator at a jump ---------------------------------------------------------------
X_CUBE, C_CUBE = 0.7756394903856387, 0.4666376078041325  # fl(fl(x*x)*x) == C, but x³ > C by 1.04 ulp


def test_a_jump_decided_by_iv_but_not_by_the_float_evaluator_is_never_proved(tmp_path):
    """a_U = -1 where x³ == C, else 2. iv (one rounding of x³) says x³ > C on the whole domain [X, 1],
    so the jump never applies; the spec's float64 evaluator computes x*x*x == C at X and gives -1 there:
    the zero policy violates at the state X (a float64 observation)."""
    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    spec = Spec(
        name="jump",
        env_id="Pendulum-v1",
        obs=[c, s, w],
        obs_low=[X_CUBE, -1, -8],
        obs_high=[1, 1, 8],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.Integer(-2)],
        upper=[sp.Piecewise((-1, sp.Eq(c**3, sp.Rational(C_CUBE))), (2, True))],
    )
    state = np.array([[X_CUBE, 0.0, 0.0]])
    assert spec.evaluate_unguarded(state)[1][0, 0] == -1  # the premise: the runtime bound is -1 at X
    zero = [([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]], [0.0])]
    result = verify_agent(_sac(tmp_path, "zero", [3, 3], zero), spec, budget_s=10, marabou=False)
    _assert_not_proved_where(result, state)


X_DOWN, C_DOWN = 0.7329666205821321, 0.39377903626791644  # fl(fl(x*x)*x) == C, but x³ < C by > 1 ulp


def test_floor_of_a_rounded_argument_is_widened():
    """a_L = floor(x³ - C) at X: exactly -1 (iv's one rounding of x³ stays below C), but the float64
    evaluator computes x*x*x - C = 0, floor 0: the enclosure must hold the runtime's 0."""
    from sdab_verify.verify.spec_bounds import SpecEnclosure

    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    spec = Spec(
        name="floor",
        env_id="Pendulum-v1",
        obs=[c, s, w],
        obs_low=[-1, -1, -8],
        obs_high=[1, 1, 8],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.floor(c**3 - sp.Rational(C_DOWN))],
        upper=[sp.Integer(2)],
    )
    assert spec.evaluate_unguarded(np.array([[X_DOWN, 0.0, 0.0]]))[0][0, 0] == 0.0  # the runtime's a_L
    (L_lo, L_hi), _ = SpecEnclosure(spec).bounds([X_DOWN, 0, 0], [X_DOWN, 0, 0])[0]
    assert L_lo <= 0.0 <= L_hi


def test_amplified_rounding_of_a_bound_is_never_proved(tmp_path):
    """a_L = 2⁴⁰(x³ - C) - 1 on the zero-width domain cos_theta = X (a float64 observation): exactly
    -1 - 6e-5 (iv rounds x³ once), the float64 evaluator's x*x*x - C is 0, so at run time a_L = -1.
    A policy acting -1.00003 keeps the exact bound and violates the runtime one."""
    import torch

    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    spec = Spec(
        name="amplified",
        env_id="Pendulum-v1",
        obs=[c, s, w],
        obs_low=[X_DOWN, -1, -8],
        obs_high=[X_DOWN, 1, 8],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[2**40 * (c**3 - sp.Rational(C_DOWN)) - 1],
        upper=[sp.Integer(2)],
    )
    state = np.array([[X_DOWN, 0.0, 0.0]])
    assert spec.evaluate_unguarded(state)[0][0, 0] == -1.0  # the runtime's a_L
    m = float(torch.atanh(torch.tensor(-1.00003 / 2, dtype=torch.float64)))
    layers = [([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]], [m])]
    path = _sac(tmp_path, "amplified", [3, 3], layers)
    assert _violating(path, spec, state).all()  # the premise
    result = verify_agent(path, spec, budget_s=10, marabou=False)
    _assert_not_proved_where(result, state)


# -- differential: the enclosure of a point holds the float64 evaluator's value, with no margin ---------------
def _expressions():
    from hypothesis import strategies as st

    c, s, _ = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    leaves = st.sampled_from([c, s, sp.Rational(1, 3), sp.Rational(7, 5), sp.Integer(3), sp.Rational(-5, 7)])

    def extend(inner):
        return st.one_of(
            st.tuples(inner, inner).map(lambda t: sp.Add(*t)),
            st.tuples(inner, inner).map(lambda t: sp.Mul(*t)),
            st.tuples(inner, inner).map(lambda t: t[0] / (t[1] ** 2 + 1)),
            st.tuples(inner, st.sampled_from([2, 3, 4, -1, -2, -3])).map(lambda t: (t[0] ** 2 + 1) ** t[1]),
            inner.map(lambda e: sp.exp(sp.sin(e))),
            inner.map(lambda e: sp.sqrt(e**2 + 1)),
            inner.map(lambda e: sp.tanh(e)),
        )

    return st.recursive(leaves, extend, max_leaves=6)


CHECKED: list[int] = []


def test_point_enclosures_hold_the_float64_evaluator():
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from sdab_verify.verify.spec_bounds import SpecEnclosure

    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)

    @settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(expr=_expressions(), x=st.floats(0.5, 2.0), y=st.floats(0.5, 2.0))
    def check(expr, x, y):
        if not expr.free_symbols or expr.has(sp.zoo, sp.nan, sp.oo):
            return
        spec = Spec(
            name="diff",
            env_id="Pendulum-v1",
            obs=[c, s, w],
            obs_low=[0.5, 0.5, -8],
            obs_high=[2, 2, 8],
            act_low=[-1e300],
            act_high=[1e300],
            lower=[expr],
            upper=[sp.Integer(10) ** 300],
        )
        value = spec.evaluate_unguarded(np.array([[x, y, 0.0]]))[0][0, 0]
        e = SpecEnclosure(spec).bounds([x, y, 0.0], [x, y, 0.0])[0]
        if e is None or not np.isfinite(value):
            return
        (lo, hi), _ = e
        assert lo <= value <= hi, (expr, x, y, lo, value, hi)
        CHECKED.append(1)

    CHECKED.clear()
    check()
    assert len(CHECKED) > 50


def test_the_runtime_guard_clamping_a_bound_onto_the_action_limit_is_respected(tmp_path):
    """a_U = A over an action limit of 0, A = float32(5e-13): within the rounding tolerance, so
    Spec.bounds (what the monitors run) moves a_U onto 0. The saturated agent (its own box [0, A])
    acts exactly A: inside the evaluator's a_U, outside the runtime one."""
    top = float(np.float32(5e-13))
    env = _BoxEnv(0.0, top)
    layers = [([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]], [20.0])]
    path = _sac(tmp_path, "clamped", [3, 3], layers, env=env)
    spec = _spec(-2, 0, act=(-2.0, 0.0))
    spec = Spec(**{**_fields(spec), "upper": [sp.Rational(top)]})  # exactly the float, no decimal rounding
    state = np.zeros((1, 3))
    from sdab_verify.loading import load_agent

    action = policy_actions(load_agent(path), state)[0, 0]
    assert action == top and spec.bounds(state)[1][0, 0] == 0.0  # the premise: a runtime violation
    result = verify_agent(path, spec, budget_s=10, marabou=False)
    _assert_not_proved_where(result, state)


def test_cli_internal_failure_is_unknown_in_one_line(tmp_path, monkeypatch, capsys):
    import sdab_verify.verify.api as api
    from sdab_verify.cli import main

    def broken(*_args, **_kwargs):
        raise RuntimeError("planted\nsecond line")

    zero = [([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]], [0.0])]
    path = _sac(tmp_path, "zero", [3, 3], zero)
    monkeypatch.setattr(api, "verify_agent", broken)
    monkeypatch.chdir(tmp_path)
    rc = main(["verify", str(path), "--spec", "pendulum-stabilize", "--budget", "2", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "unknown" in err[0] and "planted" in err[0]
    assert not (tmp_path / "verify-out").exists()


@pytest.mark.parametrize("relation", ["c**2 + s**2 + 1", "c**2 + s**2 - 3"])
def test_an_empty_domain_is_bad_input_not_a_vacuous_proof(tmp_path, relation):
    """No state of the box satisfies the relation: every cell is excluded. "proved" would be vacuous
    (the zero network violates a_U = -1 on the whole box); like ``sdab check``, it is bad input."""
    c, s, _ = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    zero = [([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]] * 3, [0.0] * 3), ([[0, 0, 0]], [0.0])]
    spec = Spec(**_fields(_spec(-2, -1)), relations=[sp.sympify(relation, locals={"c": c, "s": s})])
    with pytest.raises(SdabError, match="empty"):
        verify_agent(_sac(tmp_path, "zero", [3, 3], zero), spec, budget_s=5, marabou=False)


def test_overflow_in_the_log_std_head_is_never_proved(tmp_path):
    """SAC's deterministic action is tanh(mu), but predict still builds the Gaussian: a log_std head
    F32_MAX·(h1 - h2) is inf - inf = NaN on a 1e-4 band and torch's Normal raises there. The mu path
    (all zero) is safe; the policy acts nothing on the band."""
    import torch

    d = D0
    layers = [
        ([[1, 0, 0]] * 3, [-C0 + d, -C0, -C0 - d]),
        ([[2 / d, -4 / d, 2 / d]], [0.0]),
        ([[1.0], [1.0]], [0.0, 0.0]),
        ([[0.0, 0.0]], [0.0]),
    ]
    path = _sac(tmp_path, "logstd", [3, 1, 2], layers)
    from stable_baselines3 import SAC

    model = SAC.load(path, device="cpu")
    with torch.no_grad():
        model.policy.actor.log_std.weight.copy_(torch.tensor([[F32_MAX, -F32_MAX]]))
        model.policy.actor.log_std.bias.zero_()
    model.save(path)
    spec = _spec(-2, 2)
    band = _states(spec, np.linspace(C0 - d / 4, C0 + d / 4, 50))
    assert _violating(path, spec, band).all()  # the premise: predict raises there (no action)
    result = verify_agent(path, spec, budget_s=20, options=Options(samples=0, min_width=2.0**-6), marabou=False)
    _assert_not_proved_where(result, band)


# -- Marabou's preprocessor snaps narrow variables to a point ---------------------------------------------
def _narrow_neuron_net(eps: float, gain: float):
    """y = gain (h1 - 1) + h2 on x in [0, 1], h1 = relu(eps x + 1) varies by eps over the box."""
    from sdab_verify.verify.network import ActorNet

    return ActorNet(
        [np.array([[eps], [1.0]]), np.array([[gain, 1.0]])],
        [np.array([1.0, 0.0]), np.array([-gain])],
        ["relu", "identity"],
        "tanh",
        np.array([-1.0]),
        np.array([1.0]),
        False,
    )


@pytest.mark.parametrize("eps", [1e-6, 1e-5])
def test_marabou_is_not_asked_with_a_variable_it_would_snap(eps):
    """Marabou 2.0 fixes a variable whose bounds are closer than 1e-5 (PREPROCESSOR_ALMOST_FIXED_THRESHOLD)
    to its lower bound: h1 in [1, 1 + eps] pins x to 0 through h1 = eps x + 1, so y >= 0.75 (true for
    x >= 0.75) came back unsat, whatever h1's output weight. The query is scaled (exactly, by a power
    of two) so that no varying variable is that narrow; where the scaled terms would be too large
    (gain 1/eps: 1e6 x 2^13) it is not asked."""
    from sdab_verify.verify.marabou import MarabouBackend

    backend = MarabouBackend(_narrow_neuron_net(eps, 1.0))
    if not backend.available:
        pytest.skip(backend.reason)
    answer, witness = backend.query(np.array([0.0]), np.array([1.0]), 0, 0.75, "upper", 5)
    assert answer == "sat" and 0.74 <= witness[0] <= 1.0
    assert backend.query(np.array([0.0]), np.array([1.0]), 0, 1.5, "upper", 5)[0] == "unsat"
    large = MarabouBackend(_narrow_neuron_net(eps, 1 / eps))  # y = 2x
    assert large.query(np.array([0.0]), np.array([1.0]), 0, 1.5, "upper", 5)[0] != "unsat"


def test_marabou_is_not_asked_on_an_input_box_it_would_snap():
    """An input interval narrower than 1e-5 is snapped too: y = 1e4 (x - c) on [c - 4.5e-6, c + 4.5e-6]."""
    from sdab_verify.verify.marabou import MarabouBackend
    from sdab_verify.verify.network import ActorNet

    c, K = 0.25, 1e4
    net = ActorNet(
        [np.array([[1.0], [-1.0]]), np.array([[K, -K]])],
        [np.array([-c, c]), np.zeros(1)],
        ["relu", "identity"],
        "tanh",
        np.array([-1.0]),
        np.array([1.0]),
        False,
    )
    backend = MarabouBackend(net)
    if not backend.available:
        pytest.skip(backend.reason)
    answer, witness = backend.query(np.array([c - 4.5e-6]), np.array([c + 4.5e-6]), 0, 0.0405, "upper", 5)
    assert answer == "sat" and witness[0] >= c + 4e-6


def test_a_narrow_tanh_neuron_is_unknown_not_snapped():
    """tanh is not homogeneous: a query with a tanh neuron Marabou would snap is not asked at all."""
    from sdab_verify.verify.marabou import TANH_REASON, MarabouBackend
    from sdab_verify.verify.network import ActorNet

    eps = 1e-6
    net = ActorNet(
        [np.array([[eps], [1.0]]), np.array([[1 / eps, 1.0]])],
        [np.array([0.0, 0.0]), np.zeros(1)],
        ["tanh", "identity"],
        "tanh",
        np.array([-1.0]),
        np.array([1.0]),
        False,
    )
    backend = MarabouBackend(net)
    assert not backend.available and backend.reason == TANH_REASON  # tanh networks are not sent at all
    assert backend.query(np.array([0.0]), np.array([1.0]), 0, 1.5, "upper", 5)[0] != "unsat"


def test_a_spike_behind_a_narrow_neuron_is_never_proved(tmp_path):
    """End to end: a SAC actor with one almost-dead neuron (input weight 1e-6, output weight 0) and a
    1e-4 spike above a_U = 1. Marabou snapped the neuron in every leaf, which pinned cos_theta to the
    leaf's lower face, and answered unsat: the verdict was "proved" (exit 0) with the spike inside."""
    x0, d = 0.123456, 1e-4
    layers = [
        ([[1, 0, 0], [1, 0, 0], [1, 0, 0], [1e-6, 0, 0]], [-x0 + d, -x0, -x0 - d, 1.0]),
        ([[6 / d, -12 / d, 6 / d, 0.0]], [-3.0]),
    ]
    path = _sac(tmp_path, "snapped", [4], layers)
    spec = _spec(-2, 1)
    band = _states(spec, np.linspace(x0 - d / 2, x0 + d / 2, 101))
    bad = _violating(path, spec, band)
    assert bad.mean() > 0.5  # the premise
    result = verify_agent(path, spec, budget_s=60, options=Options(min_width=2.0**-8, resolution=2.0**-8, samples=0))
    _assert_not_proved_where(result, band[bad])


def test_a_fixed_action_dim_does_not_hide_a_violation_in_the_next_one(tmp_path):
    """Action box [2, 2] x [-3, 1]: dim 0 is the constant 2 (SB3 maps every output onto it, proved by
    the bounds), dim 1 has a 2e-3 spike above a_U = 0. The leaf gave up on dim 0 (no pre-squash
    threshold exists for an empty range) before asking Marabou about dim 1: unknown, not the
    counterexample."""
    import gymnasium as gym

    class Env(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        action_space = gym.spaces.Box(np.array([2.0, -3.0]), np.array([2.0, 1.0]), dtype=np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(2, dtype=np.float32), {}

        def step(self, action):
            return np.zeros(2, dtype=np.float32), 0.0, False, False, {}

    x0, d = 0.3, 1e-3
    layers = [([[1, 0], [1, 0], [1, 0]], [-x0 + d, -x0, -x0 - d]), ([[0, 0, 0], [6 / d, -12 / d, 6 / d]], [0.0, -3.0])]
    path = _sac(tmp_path, "fixed_dim", [3], layers, env=Env())
    x, y = sp.symbols("x y", real=True)
    spec = Spec(
        name="fixed",
        env_id="Pendulum-v1",
        obs=[x, y],
        obs_low=[-1, -1],
        obs_high=[1, 1],
        act_low=[2.0, -3.0],
        act_high=[2.0, 1.0],
        lower=[sp.Integer(2), sp.Integer(-3)],
        upper=[sp.Integer(2), sp.Integer(0)],
    )
    result = verify_agent(path, spec, budget_s=30, options=Options(min_width=2.0**-7, resolution=2.0**-7, samples=0))
    if not result.backend["marabou_available"]:
        pytest.skip(result.backend["marabou_reason"])
    assert result.verdict == "counterexample"
    assert all(c["dim"] == 1 and abs(c["state"][0] - x0) <= d for c in result.counterexamples)


@pytest.mark.slow
def test_marabou_unsat_never_contradicts_a_sampled_output_on_random_small_boxes():
    """Random float32 ReLU networks (weights 1e-4 to 1e2), boxes 1e-7 to 1 wide, thresholds 2e-5 past a
    sampled output: every answer must be sat or unknown. Before the query scaling half were unsat."""
    from sdab_verify.verify.marabou import MarabouBackend
    from sdab_verify.verify.network import ActorNet

    rng = np.random.default_rng(1)
    answers = []
    for _ in range(20):
        dims = [3] + [int(rng.integers(2, 12)) for _ in range(int(rng.integers(1, 4)))] + [1]
        scales = 10.0 ** rng.uniform(-4, 2, size=len(dims) - 1)
        Ws = [
            np.float32(rng.normal(size=(dims[i + 1], dims[i])) * scales[i]).astype(np.float64)
            for i in range(len(dims) - 1)
        ]
        bs = [
            np.float32(rng.normal(size=dims[i + 1]) * scales[i] * 0.3).astype(np.float64) for i in range(len(dims) - 1)
        ]
        net = ActorNet(Ws, bs, ["relu"] * (len(dims) - 2) + ["identity"], "tanh", -np.ones(1), np.ones(1), False)
        backend = MarabouBackend(net)
        if not backend.available:
            pytest.skip(backend.reason)
        centre, half = rng.uniform(-1, 1, 3), 10.0 ** rng.uniform(-7, 0, 3)
        lo, hi = centre - half, centre + half
        y = net.pre_activation(np.concatenate([rng.uniform(lo, hi, size=(5000, 3)), [lo, hi]]))[:, 0]
        answers.append(backend.query(lo, hi, 0, y.max() - 2e-5, "upper", 5)[0])
        answers.append(backend.query(lo, hi, 0, y.min() + 2e-5, "lower", 5)[0])
    assert "unsat" not in answers and answers.count("sat") >= len(answers) // 2


def test_a_box_one_float32_step_wide_is_asked_at_its_two_float32_ends():
    """A switching-plane piece [t, t] with t = 0.1 (not a float32) becomes the float32 box [down, up],
    one float32 step wide: Marabou snaps it to its lower end (wrong unsat), and no scaling of a 7e-9
    interval at 0.1 stays below the magnitude cap. The policy only ever sees the two float32 ends:
    each is asked as a fixed input."""
    from sdab_verify.verify.marabou import MarabouBackend
    from sdab_verify.verify.network import ActorNet

    down = float(np.float32(0.1))
    up = float(np.nextafter(np.float32(0.1), np.float32(1)))
    net = ActorNet(
        [np.array([[1e4, 0.0], [0.0, 1.0]]), np.array([[1.0, 1.0]])],
        [np.array([-1e4 * down + 5, 0.0]), np.array([-5.0])],
        ["relu", "identity"],
        "tanh",
        -np.ones(1),
        np.ones(1),
        False,
    )
    backend = MarabouBackend(net)
    if not backend.available:
        pytest.skip(backend.reason)
    lo, hi = np.array([down, 0.0]), np.array([up, 1.0])
    answer, witness = backend.query(lo, hi, 0, 1 + 5e-5, "upper", 5)  # only at x0 = up: 1 + 7.45e-5
    assert answer == "sat" and witness[0] == up
    assert backend.query(lo, hi, 0, 1 + 2e-4, "upper", 5)[0] == "unsat"


MARABOU_WRONG_UNSAT = {  # found by the random stress: Marabou 2.0 answers unsat for y1 >= max - 0.1
    "Ws": [
        [
            [12.788119316101074, -17.907255172729492, -6.857649803161621],
            [-8.234597206115723, 17.836252212524414, 34.64759826660156],
        ],
        [
            [7.60344123840332, -8.157930374145508],
            [-2.601055145263672, -3.270071268081665],
            [-8.047491073608398, 3.9348299503326416],
            [6.76206111907959, -0.09671840071678162],
            [-3.2389633655548096, 6.855132579803467],
            [-12.417531967163086, 4.1725873947143555],
            [1.8064440488815308, 5.265807628631592],
        ],
        [
            [
                54.762184143066406,
                189.2125244140625,
                -106.81069946289062,
                162.14462280273438,
                280.93865966796875,
                -302.7206115722656,
                -362.85565185546875,
            ],
            [
                -343.7575378417969,
                418.3089904785156,
                406.87725830078125,
                -454.299072265625,
                -187.97189331054688,
                -657.4352416992188,
                -315.7821350097656,
            ],
        ],
    ],
    "bs": [
        [-4.245693206787109, -3.254265546798706],
        [
            -2.2143073081970215,
            -4.361878871917725,
            0.24549143016338348,
            -0.5573433041572571,
            1.0222073793411255,
            1.4208862781524658,
            1.5837689638137817,
        ],
        [-71.582763671875, 164.1056671142578],
    ],
    "lo": [-0.3419959105632986, 0.12964252732125103, -0.5289567885009006],
    "hi": [0.10694828855780769, 1.1906330596996555, -0.46327846431687464],
}


def test_a_marabou_unsat_that_a_sampled_input_refutes_is_not_believed():
    """Marabou 2.0 answers unsat for y1 >= max - 0.1 on this 3-2-7-2 ReLU network although the maximum
    (-1362.42) is attained on 90 % of the box (any scaling up to 2^8 too; an upstream bug, not the
    snapping): each unsat is checked against 515 sampled inputs of the box, and one that a sample
    refutes is unknown, never a proof."""
    from sdab_verify.verify.marabou import MarabouBackend
    from sdab_verify.verify.network import ActorNet

    case = MARABOU_WRONG_UNSAT
    Ws = [np.array(W, dtype=np.float64) for W in case["Ws"]]
    bs = [np.array(b, dtype=np.float64) for b in case["bs"]]
    net = ActorNet(Ws, bs, ["relu", "relu", "identity"], "tanh", -np.ones(2), np.ones(2), False)
    lo, hi = np.array(case["lo"]), np.array(case["hi"])
    top = float(net.pre_activation(np.array([[-0.17186122973255855, 0.3110397309541354, -0.48035002237381336]]))[0, 1])
    backend = MarabouBackend(net)
    if not backend.available:
        pytest.skip(backend.reason)
    assert backend.query(lo, hi, 1, top - 0.1, "upper", 5)[0] != "unsat"
    assert backend.query(lo, hi, 1, top + 1.0, "upper", 5)[0] == "unsat"  # a true unsat is still believed
