"""Spec shapes that made ``sdab check`` prove an obligation the executed bounds violate.

Each test builds a spec whose compiled evaluator (what runs) violates an obligation at a known state
of the declared domain -- asserted first, so the test cannot pass vacuously -- and requires the
checker not to call that obligation ``proved``. Each failed on the checker before its fix.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from toy_specs import runs_violated, toy_spec

from sdab_verify import check as chk
from sdab_verify.check.obligations import _obligations
from sdab_verify.spec import Spec
from sdab_verify.vocab import PROVED

x, y = sp.symbols("x y", real=True)
HALF = sp.Rational(1, 2)
#: a spike of width ~2e-6 around x = -1/2 that uniform sampling of [-1, 1] misses
SPIKE = 1 - 10**12 * (x + HALF) ** 2


_spec = functools.partial(toy_spec, name="shape")
_violated_at = functools.partial(runs_violated, dtype_part=False)


def _verdict(spec: Spec, name: str, rescale: str | None = "lin", **kwargs) -> chk.ObligationResult:
    return chk.check(spec, rescale, env=False, **kwargs).verdict(name)


# -- a condition that compares an undefined value ---------------------------------------------------
# sqrt(-0.5) is NaN in the evaluator and NaN < 2 is False: the evaluator takes the *next* case at
# x < 0. The checker called the bound undefined there (a condition with an undefined side) and
# proved the other obligations "wherever the bounds are defined" -- but at run time they are defined.
@pytest.mark.parametrize("falsify", [False, True])
def test_a_condition_on_a_sqrt_of_a_negative_takes_the_next_case_at_run_time(falsify):
    spec = _spec([sp.Piecewise((0, sp.sqrt(x) < 2), (SPIKE, True))], [HALF])
    assert _violated_at(spec, "non-empty[0]", [-0.5])  # 1 > 1/2 in what runs
    assert _verdict(spec, "non-empty[0]", falsify=falsify).verdict != PROVED


@pytest.mark.parametrize("falsify", [False, True])
def test_a_condition_on_an_undefined_value_inside_a_product_is_not_assumed_defined(falsify):
    """The same inside a product, which z3 decides directly: its Piecewise required every
    condition it reaches to be defined, so no state x < 0 was ever considered."""
    lower = SPIKE * sp.Piecewise((2, sp.sqrt(x) > HALF), (1, True))
    spec = _spec([lower], [sp.Integer(0)], act=(-(10**13), 10))
    assert _violated_at(spec, "non-empty[0]", [-0.5])
    assert _verdict(spec, "non-empty[0]", falsify=falsify).verdict != PROVED


# -- an undefined value the evaluator turns into a finite bound ---------------------------------------
# 1/0 is inf in the evaluator, and min(1/2, inf) = 1/2, atan(inf) = pi/2, exp(-inf) = 0, sign(inf) = 1:
# a finite bound where the exact one is undefined. "Proved wherever the bounds are defined" then
# skipped a state at which the bounds that run are defined (and violate the obligation).
@pytest.mark.parametrize(
    "upper",
    [sp.Min(HALF, 1 / x**2), sp.atan(1 / x) / 4, sp.exp(-1 / x**2) / 2, sp.sign(1 / x) / 2, 1 / (2 + 1 / x**2)],
    ids=["min", "atan", "exp", "sign", "reciprocal"],
)
def test_a_division_by_zero_absorbed_into_a_finite_bound_is_not_skipped(upper):
    spec = _spec([sp.Piecewise((1, sp.Eq(x, 0)), (0, True))], [upper], act=(-2, 2))
    assert _violated_at(spec, "non-empty[0]", [0.0])
    assert _verdict(spec, "non-empty[0]", falsify=False).verdict != PROVED


# -- the three evaluators agree: what the single-observation fast path and torch run -----------------
@pytest.mark.parametrize(
    "lower", [sp.sign(sp.Piecewise((1, x > 0)) + y) / 2, sp.sign(sp.Max(y, sp.Piecewise((x, x > 0)))) / 2]
)
def test_sign_of_an_undefined_value_is_refused_by_every_evaluator(lower):
    """copysign(1, nan) = 1 and torch.sign(nan) = 0: the scalar fast path of ``bounds`` and
    ``bounds_torch`` returned a finite bound where the vectorized one is NaN (the checker's
    well-defined counterexample), so one observation at a time ran an undefined bound."""
    import torch

    from sdab_verify.errors import SpecError

    spec = _spec([lower], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y))
    state = np.array([-0.5, 0.5])
    assert not np.isfinite(spec.evaluate_unguarded(state[None])[0]).all()
    for run in (
        lambda: spec.bounds(state),
        lambda: spec.bounds(state[None]),
        lambda: spec.bounds_torch(torch.tensor(state)),
    ):
        with pytest.raises(SpecError, match="not a finite number"):
            run()
    assert _verdict(spec, "well-defined[0]").verdict == "counterexample"


def test_floor_computes_in_floats_in_the_scalar_evaluator_too():
    """math.floor returns an int, so floor(x)·floor(y) was an exact integer product in the scalar
    path and a rounded float in numpy: one observation and a batch got different bounds."""
    upper = sp.floor(x) ** 2 + sp.ceiling(y) ** 2
    spec = _spec([sp.Integer(0)], [upper], low=(0, 0), high=(10**17, 10**17), obs=(x, y), act=(-1, 1e40))
    state = np.array([1e16 + 4, 3e16 + 28])  # exact 1.0000000000000018e33, in floats ...17e33
    single = spec._scalar_fn(*state.tolist())[1]
    batch = spec.evaluate_unguarded(state[None])[1][0, 0]
    assert isinstance(single, float) and single == batch


# -- the checker returns: no unbounded sympy evaluation at a point ------------------------------------
def _within(seconds: float, fn):
    import threading

    out: dict = {}
    thread = threading.Thread(target=lambda: out.setdefault("value", fn()), daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"did not return within {seconds} s"
    return out["value"]


@pytest.mark.parametrize("falsify", [False, True])
def test_the_exact_recheck_of_a_counterexample_does_not_hang_in_sympy(falsify):
    """The label "also violated in exact arithmetic" came from sympy evaluating the bounds at the
    state: at x < 0, log(Max(x, x²)) and 1/log(x) sent it into complex ``as_real_imag`` for minutes,
    outside every time budget. Now rational arithmetic only; anything else is "not decidable"."""
    lower = sp.log(sp.Max(x, x**2))
    upper = sp.Piecewise((-1, sp.Eq(x, 1 / sp.log(x))), (y, sp.Abs(x) >= 3 * sp.sign(x ** sp.Rational(1, 3))))
    spec = _spec([lower], [upper], low=(-1, -1), high=(0, 1), obs=(x, y), act=(-3, 3))
    result = _within(60, lambda: chk.check(spec, "lin", env=False, falsify=falsify, time_budget=2.0))
    assert result.verdict("well-defined[0]").verdict == "counterexample"


def test_the_exact_recheck_labels_rational_states():
    from sdab_verify.check.falsify import _exact_recheck

    spec = _spec([sp.Piecewise((x**2, x > 0), (sp.sqrt(x + 1) - 1, True))], [x / 4], act=(-2, 2))
    non_empty = next(o for o in _obligations(spec, "lin") if o.kind == "non-empty")
    defined = next(o for o in _obligations(spec, "lin") if o.kind == "well-defined")
    assert _exact_recheck(spec, non_empty, np.array([0.5])) == "also violated in exact arithmetic"  # 1/4 > 1/8
    assert _exact_recheck(spec, non_empty, np.array([0.125])).startswith("holds in exact")  # 1/64 <= 1/32
    assert _exact_recheck(spec, non_empty, np.array([-0.75])).startswith("holds in exact")  # sqrt(1/4) - 1 <= -3/16
    assert _exact_recheck(spec, non_empty, np.array([-0.5])) == "not decidable exactly at this point"  # sqrt(1/2)
    assert _exact_recheck(spec, defined, np.array([0.5])).startswith("holds in exact")


def test_an_unevaluated_zeroth_power_is_one_in_the_evaluator_and_the_prover():
    """Pow(x, 0, evaluate=False) printed as an empty product "()" (the spec failed to build with a
    TypeError about tuples), and the prover called it undefined at x = 0."""
    spec = _spec([sp.Integer(-1)], [sp.Pow(x, 0, evaluate=False)], act=(-3, 3))
    assert spec.bounds(np.array([0.0]))[1][0] == 1.0
    assert spec.evaluate_unguarded(np.array([[0.0], [-0.5]]))[1].tolist() == [[1.0], [1.0]]
    result = chk.check(spec, "lin", env=False, falsify=False)
    assert [o.verdict for o in result.obligations] == [PROVED] * 3


# -- the environment comparison: the declared box is compared exactly -------------------------------
def test_a_declared_observation_box_within_an_ulp_of_the_envs_is_not_called_equal():
    """obs_high 7.9999999 rounds to Pendulum's float32 8.0, and the box was reported "equal"; but
    the env emits θ̇ = 8.0, outside the declared box, where no proof holds."""
    from sdab_verify.check.environment import compare_environment

    cos_t, sin_t, thdot = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    spec = Spec(
        name="near-pendulum",
        env_id="Pendulum-v1",
        obs=[cos_t, sin_t, thdot],
        obs_low=[-1, -1, -8],
        obs_high=[1, 1, 7.9999999],
        act_low=[-2],
        act_high=[2],
        lower=[sp.Integer(-2)],
        upper=[sp.Piecewise((-3, thdot > 7.9999999), (2, True))],
    )
    relation = compare_environment(spec, True)["observation_box"]
    assert relation.startswith("declared box is narrower") and "theta_dot" in relation
    assert spec.evaluate_unguarded(np.array([[1.0, 0.0, 8.0]]))[1][0, 0] == -3  # the state it leaves out


def test_an_observation_named_like_the_checkers_undefined_marker_is_an_observation():
    """The checker marked "no Piecewise case matches" with Symbol('__sdab_undefined__'): an
    observation of that name was undefined at every state, so every other obligation held vacuously."""
    u = sp.Symbol("__sdab_undefined__", real=True)
    spec = _spec([u], [sp.Integer(-1)], low=(0,), high=(1,), obs=(u,), act=(-3, 3))
    assert _violated_at(spec, "non-empty[0]", [0.5])
    assert _verdict(spec, "non-empty[0]", falsify=False).verdict == "counterexample"


# -- a condition sympy decides exactly, which floats decide the other way ----------------------------
def test_a_condition_written_unevaluated_runs_as_sympy_decides_it():
    """exp(u) > 0 holds exactly, and the checker's case split lets sympy decide it (the negated guard
    exp(u) <= 0 evaluates to False). Written with evaluate=False it stayed in the evaluator, which
    computes exp(u) = 0.0 where u < -745 and ran the other case: proved, yet violated in a band of
    width 1.5e-5 (u = 1e12·(x - 3/10)² - 800) the falsifier finds in some runs only. Now the spec
    evaluates its conditions when it is built, so the evaluator runs the decided condition too."""
    u = 10**12 * (x - sp.Rational(3, 10)) ** 2 - 800
    lower = sp.Piecewise((0, sp.StrictGreaterThan(sp.exp(u), 0, evaluate=False)), (1, True), evaluate=False)
    spec = _spec([lower], [HALF])
    assert spec.lower == [0]
    assert not _violated_at(spec, "non-empty[0]", [0.3])
    assert _verdict(spec, "non-empty[0]", falsify=False).verdict == PROVED


# -- an irrational constant is the double that runs --------------------------------------------------
def test_an_irrational_threshold_means_the_double_the_evaluator_compares_against():
    """sqrt(2) runs as 1.4142135623730951, which is above sqrt(2): at that float state x > sqrt(2)
    holds exactly but not in the evaluator, which takes the other case, where 1e20·(x² - 2) = 44409.
    The prover reasoned about the exact sqrt(2) and proved non-empty; a constant now means the double
    the evaluator computes for it (as a float parameter does)."""
    lower = sp.Piecewise((0, x > sp.sqrt(2)), (10**20 * (x**2 - 2), True))
    spec = _spec([lower], [HALF], low=(0,), high=(2,), act=(-(10**21), 1))
    assert _violated_at(spec, "non-empty[0]", [float(np.sqrt(2.0))])
    assert _verdict(spec, "non-empty[0]", falsify=False).verdict != PROVED


def test_which_condition_sides_count_as_possibly_undefined():
    from sdab_verify.check.goals import _partial

    assert not _partial(sp.Piecewise((x, x > 0), (-x, True)) + sp.Abs(y) * x**2 + sp.sin(x) + 2**x)
    for side in (1 / x, sp.sqrt(x), x ** sp.Rational(1, 3), (-2) ** x, sp.log(x), sp.tan(x), sp.Piecewise((x, x > 0))):
        assert _partial(side + 1), side
