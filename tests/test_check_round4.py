"""Review round 4: spec shapes whose ``proved`` verdict (prover alone, ``falsify=False``) was wrong
about what runs, and the cleanups of ``dtype_gap`` / ``_no_dtype_value``.

Each test first asserts that the compiled evaluator (what runs) violates the obligation at a known
float state of the declared domain, so it cannot pass vacuously, then requires the checker not to
call that obligation ``proved``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from toy_specs import runs_violated, toy_spec

from sdab_verify import check as chk
from sdab_verify.spec import Spec
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED

x, y = sp.symbols("x y", real=True)


_spec = functools.partial(toy_spec, name="round4")
_runs_violated = runs_violated


def _verdict(spec: Spec, name: str, rescale: str | None = "lin", **kwargs) -> chk.ObligationResult:
    kwargs.setdefault("falsify", False)
    return chk.check(spec, rescale, env=False, **kwargs).verdict(name)


# -- constants in conditions are the doubles that run -------------------------------------------------
# The evaluator prints every constant as its double: a condition ``x > T`` compares against float(T).
# The prover used the exact T, so for a T that is no double the two select different cases on the
# float states between T and float(T).
def test_an_integer_threshold_above_2_to_the_53_is_the_double_that_runs():
    """2**53 + 3 runs as 2**53 + 4: at x = 2**53 + 4, x > T holds exactly but not in floats, and the
    next case (exactly never taken: it needs x >= T + 1 > T) runs 5 > a_U."""
    threshold = 2**53 + 3
    lower = sp.Piecewise((-1, x > threshold), (5, x >= threshold + 1), (-1, True))
    spec = _spec([lower], [sp.Integer(1)], low=(0,), high=(2.0**54,))
    assert _runs_violated(spec, "non-empty[0]", [2.0**53 + 4])
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict == COUNTEREXAMPLE and verdict.counterexample["obs_vector"] == [2.0**53 + 4], verdict


def test_an_equality_with_one_third_on_the_boundary_is_the_double_that_runs():
    """x == 1/3 never holds on [0, float(1/3)] exactly (1/3 is above the box); in floats it holds at
    the box's corner x = 0.3333333333333333, where the case 5 runs."""
    lower = sp.Piecewise((5, sp.Eq(x, sp.Rational(1, 3))), (-1, True))
    spec = _spec([lower], [sp.Integer(1)], low=(0,), high=(1 / 3,))
    assert _runs_violated(spec, "non-empty[0]", [1 / 3])
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict == COUNTEREXAMPLE, verdict  # now the exact witness is the float state


def test_the_built_hash_does_not_change_for_the_prover_view():
    """The prover's doubles live in the checker only: the spec as built (and its hash) is unchanged."""
    lower = sp.Piecewise((0, x > sp.Rational(1, 10)), (-1, True))
    spec = _spec([lower], [sp.Integer(1)])
    before = spec.built_hash
    assert _verdict(spec, "non-empty[0]").verdict == PROVED
    assert spec.built_hash == before and spec.lower[0].has(sp.Rational(1, 10))


# -- a condition side whose float value can be NaN where it is defined exactly -------------------------
def test_a_root_of_a_rounded_square_in_a_condition_is_not_proved():
    """(x - y)² written expanded is >= 0 exactly but rounds below 0 for x ≈ y: sqrt is NaN there,
    NaN >= 0 is False and the evaluator takes the case 5 > a_U. well-defined was proved (exactly
    true), which made the prover skip the states where the condition side is undefined; now it is
    unknown too (the case taken instead could be undefined, as in the next test)."""
    u = x**2 - 2 * x * y + y**2
    lower = sp.Piecewise((0, sp.sqrt(u) >= 0), (5, True))
    spec = _spec([lower], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y))
    state = [0.2739233746429086, 0.2739233746429089]
    assert _runs_violated(spec, "non-empty[0]", state)
    result = chk.check(spec, "lin", env=False, falsify=False)
    assert result.verdict("well-defined[0]").verdict != PROVED
    verdict = result.verdict("non-empty[0]")
    assert verdict.verdict != PROVED and "round below 0" in verdict.reason, verdict


@pytest.mark.parametrize(
    "base",
    [x, x - sp.Rational(1, 4), 2 * x, x * y],
    ids=["bare", "shifted", "scaled", "product"],
)
def test_a_root_of_a_sign_exact_base_in_a_condition_stays_proved(base):
    """One rounding of floats keeps the sign (x - 1/4, 2x, x*y): no NaN where the base is >= 0."""
    lower = sp.Piecewise((0, sp.sqrt(base) < 2), (-1, True))
    spec = _spec([lower], [sp.Integer(1)], low=(0, 0), high=(1, 1), obs=(x, y))
    if base == x - sp.Rational(1, 4):
        spec = _spec([lower], [sp.Integer(1)], low=(0.25, 0), high=(1, 1), obs=(x, y))
    result = chk.check(spec, "lin", env=False, falsify=False)
    assert [o.verdict for o in result.obligations] == [PROVED] * 3, result.obligations


# -- dtype_gap step 3 and the dtype mask -----------------------------------------------------------------
def test_a_counterexample_the_witness_query_confirms_is_reported(monkeypatch):
    """Step 3 asks the solver whether a witness (0 here) lies in [a_L, a_U] = [1/3, 1/3]; its state
    is a confirmed no-float32 state. It was passed over and the verdict left to step 4 -- which,
    when it cannot decide (planted: a goal z3 does not encode), said unknown."""
    from sdab_verify.check import dtype_gap
    from sdab_verify.check.goals import _Goal

    monkeypatch.setattr(dtype_gap, "_narrow_goals", lambda *a: [_Goal(rels=((sp.tan(x) - 5, "<"),))])
    third = sp.Rational(1, 3)
    spec = _spec([third], [third])
    assert _runs_violated(spec, "non-empty[0]", [0.5])  # no float32 is 1/3
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict == COUNTEREXAMPLE, verdict
    assert "float32" in verdict.counterexample["violation"]


def _holds_a_float32(low: float, high: float) -> bool:
    """Oracle: a float32 in [low, high], by looking at the float32 neighbours of low."""
    f = np.float32(low)
    near = [f, np.nextafter(f, np.float32(np.inf)), np.nextafter(f, np.float32(-np.inf))]
    return any(low <= float(v) <= high for v in near)


@pytest.mark.parametrize(
    "low, high, empty",
    [(1 / 3, 1 / 3, True), (0.25, 0.25, False), (1 / 3, 1 / 3 + 1e-9, True), (1 / 3, 1 / 3 + 1e-7, False),
     (-2.5, 3.0, False), (0.5, 0.4, False), (float("nan"), 1.0, False), (2.0, float("inf"), False)],
)  # fmt: skip
def test_the_dtype_mask_is_the_rescalers_inward_rounding(low, high, empty):
    """_no_dtype_value now calls rescale.inward_to_dtype (was a copy of its rounding)."""
    from sdab_verify.check.obligations import _no_dtype_value

    spec = _spec([sp.Integer(-1)], [sp.Integer(1)], act=(-5, 5))
    mask = _no_dtype_value(spec, 0, np.array([low, 0.0]), np.array([high, 0.0]), "float32")
    assert mask.tolist() == [empty, False]


def test_the_dtype_mask_agrees_with_an_oracle_on_narrow_intervals():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from sdab_verify.check.obligations import _no_dtype_value

    spec = _spec([sp.Integer(-1)], [sp.Integer(1)], act=(-5, 5))

    @settings(max_examples=300, deadline=None)
    @given(st.floats(-5, 5), st.integers(0, 2**31))
    def run(low, ulps):
        high = low
        for _ in range(ulps % 64):
            high = float(np.nextafter(high, np.inf))
        high = min(high + (ulps >> 6) * 1e-12, 5.0)
        mask = _no_dtype_value(spec, 0, np.array([low]), np.array([high]), "float32")
        assert bool(mask[0]) == (not _holds_a_float32(low, high))

    run()


def test_a_root_of_a_sum_of_squares_in_a_condition_stays_proved():
    """x**2 + y**2 + 1/4 is >= 0 in floats as well (every term is): no NaN, the proof stands."""
    lower = sp.Piecewise((0, sp.sqrt(x**2 + y**2 + sp.Rational(1, 4)) < 2), (-1, True))
    spec = _spec([lower], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y))
    result = chk.check(spec, "lin", env=False, falsify=False)
    assert [o.verdict for o in result.obligations] == [PROVED] * 3, result.obligations


def _tenth_threshold_spec() -> Spec:
    tenth = sp.Rational(1, 10)  # runs as 0.1 = 1/10 + 5.6e-18
    lower = sp.Piecewise((0, x > tenth), (10**20 * (x**2 - tenth**2), True))
    return _spec([lower], [sp.Rational(1, 2)], low=(0,), high=(2,), act=(-(10**21), 1))


def test_the_fuzzer_finds_the_false_proof_of_exact_condition_constants(monkeypatch):
    """The fuzzer's ground truth (fuzz_run.run_value) compares against the doubles too: with the
    prover's view planted out (exact constants, the old prover) it reports the false proof at the
    float state 0.1; with the view, none."""
    from sdab_verify.check import core, fuzz

    spec = _tenth_threshold_spec()
    assert fuzz.false_proofs(spec, "lin") == []
    monkeypatch.setattr(core, "ProverSpec", lambda built: built)
    found = fuzz.false_proofs(spec, "lin")
    assert (
        len(found) == 1
        and "non-empty[0] proved but violated at {'x': '3602879701896397/36028797018963968'}" in found[0]
    )


# -- a product compared with 0 underflows ---------------------------------------------------------------
z = sp.Symbol("z", real=True)


@pytest.mark.parametrize(
    "condition, state",
    [
        (sp.And(x * y <= 0, x > 0, y > 0), [1e-200, 1e-200]),
        (sp.And(sp.Eq(x**2, 0), x > 0), [1e-200, 0.5]),
        (sp.And(sp.Not(-x * y < 0), x > 0, y > 0), [1e-200, 1e-200]),
        (sp.And(sp.Abs(x * y) <= 0, x > 0, y > 0), [1e-200, 1e-200]),
    ],
    ids=["product", "square", "negated", "abs"],
)
def test_a_product_of_two_observations_underflows_to_zero_as_it_runs(condition, state):
    """x*y is one rounded product: it is 0 in floats exactly where |x*y| <= 2**-1075 (ties to even),
    so x*y <= 0 holds at x = y = 1e-200 (false exactly); the prover now compares x*y against that
    threshold, as the evaluator does: never proved (z3's witness, e.g. x = 2**-1075, y = 1, need not
    be a float state, so it may stay unknown)."""
    spec = _spec([sp.Piecewise((5, condition), (0, True))], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y))
    assert _runs_violated(spec, "non-empty[0]", state)
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict != PROVED, verdict
    assert verdict.verdict == COUNTEREXAMPLE or "not reproduced" in verdict.reason, verdict


def test_a_product_of_three_observations_compared_with_zero_is_unknown():
    """x*y*z rounds twice (x*y can underflow where x*y*z is normal): not modelled, so unknown."""
    condition = sp.And(x * y * z <= 0, x > 0, y > 0, z > 0)
    spec = _spec(
        [sp.Piecewise((5, condition), (0, True))], [sp.Integer(1)], low=(-1,) * 3, high=(1,) * 3, obs=(x, y, z)
    )
    assert _runs_violated(spec, "non-empty[0]", [1e-200, 1e-200, 1.0])
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict != PROVED and "underflow" in verdict.reason, verdict


def test_a_sign_test_of_a_product_stays_proved():
    """x*y > 0 selecting between two inside intervals: proved as before (the threshold moved by 2**-1075)."""
    half = sp.Rational(1, 2)
    spec = _spec([sp.Piecewise((0, x * y > 0), (-half, True))], [sp.Piecewise((half, x * y < 0), (1, True))],
                 low=(-1, -1), high=(1, 1), obs=(x, y))  # fmt: skip
    result = chk.check(spec, "lin", env=False, falsify=False)
    assert [o.verdict for o in result.obligations] == [PROVED] * 3, result.obligations


def test_a_quotient_of_two_observations_underflows_to_zero_as_it_runs():
    condition = sp.And(x / y <= 0, x > 0, y > 0)  # x/y is 0 in floats at x = 1e-200, y = 1e200
    spec = _spec([sp.Piecewise((5, condition), (0, True))], [sp.Integer(1)], low=(-1, -1), high=(1, 1e300), obs=(x, y))
    assert _runs_violated(spec, "non-empty[0]", [1e-200, 1e200])
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


def test_a_cube_compared_with_zero_is_unknown():
    spec = _spec([sp.Piecewise((5, sp.And(x**3 <= 0, x > 0)), (0, True))], [sp.Integer(1)])
    assert _runs_violated(spec, "non-empty[0]", [1e-200])
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict != PROVED and "underflow" in verdict.reason, verdict


def test_a_product_passed_on_by_max_and_compared_with_zero_is_unknown():
    """Max(x*y, -1) <= 0 is x*y <= 0 where x*y > -1: it underflows too (not modelled inside Max)."""
    condition = sp.And(sp.Max(x * y, -1) <= 0, x > 0, y > 0)
    spec = _spec([sp.Piecewise((5, condition), (0, True))], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y))
    assert _runs_violated(spec, "non-empty[0]", [1e-200, 1e-200])
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict != PROVED and "underflow" in verdict.reason, verdict


def test_a_prover_view_that_cannot_be_built_proves_nothing(monkeypatch):
    """An internal failure while building the view is unknown for every obligation, never a
    traceback -- and never a proof on the exact constants instead; the falsifier still reports."""
    from sdab_verify.check import core

    def broken(spec):
        raise RecursionError("planted")

    monkeypatch.setattr(core, "ProverSpec", broken)
    spec = _spec([sp.Integer(-1)], [sp.Piecewise((2, x > sp.Rational(1, 2)), (1, True))])
    result = chk.check(spec, "lin", env=False)
    assert [o.verdict for o in result.obligations] == ["unknown", "unknown", COUNTEREXAMPLE]
    assert result.obligations[0].reason == "internal error: expression too deeply nested"


def test_well_defined_with_a_rounded_root_in_a_condition_is_not_proved():
    """Piecewise((0, sqrt((x-y)² expanded) >= 0)) has no other case: exactly always defined, in
    floats NaN where the base rounds below 0 (no case matches) -- the guard refuses every such call."""
    u = x**2 - 2 * x * y + y**2
    spec = _spec([sp.Piecewise((0, sp.sqrt(u) >= 0))], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y))
    assert _runs_violated(spec, "well-defined[0]", [0.2739233746429086, 0.2739233746429089])
    verdict = _verdict(spec, "well-defined[0]")
    assert verdict.verdict != PROVED and "round below 0" in verdict.reason, verdict


@pytest.mark.parametrize(
    "side, threshold, state",
    [
        (x, sp.Rational(2, 7), [0.2857142857142857, -1.0]),
        (x + y, sp.Rational(1, 3), [-8.673617379884041e-19, 0.3333333333333333]),
        (x - y, sp.Rational(1, 3), [-8.673617379884041e-19, -0.3333333333333333]),
        (x * y**2, sp.Rational(1, 3), [0.3333333333333333, -1.0]),
        (x * y, sp.Rational(1, 3), [-1.0, -0.3333333333333333]),
    ],
    ids=["x", "sum", "difference", "cubic", "product"],
)
def test_a_case_after_an_exact_threshold_runs_where_the_double_differs(side, threshold, state):
    """Found by a small generator of ``Piecewise((-1, g < c), (5, g <= float(c)), (-1, True))``: the
    second case is exactly never taken (float(c) < c for these c), and runs at the states whose g
    is float(c). The prover alone had proved each non-empty."""
    double = sp.Rational(float(threshold))
    lower = sp.Piecewise((-1, side < threshold), (5, side <= double), (-1, True))
    spec = _spec([lower], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y), act=(-2, 6))
    assert _runs_violated(spec, "non-empty[0]", state)
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


# -- a side rounded once, compared with a constant ------------------------------------------------------
def test_a_sum_that_rounds_onto_its_threshold_is_compared_as_it_runs():
    """x + y > 1 is true exactly at x = 1 - 2**-53, y = 2**-53 + 2**-70 (sum 1 + 2**-70) and false in
    floats (the sum rounds to 1.0), where the second case -- exactly never taken, it implies the
    first -- runs 5. The prover's view compares x + y with 1 + 2**-53, the midpoint floats round at."""
    lower = sp.Piecewise(
        (-1, x + y > 1), (5, sp.And(x >= 1 - sp.Rational(1, 2**53), y > sp.Rational(1, 2**53))), (-1, True)
    )
    spec = _spec([lower], [sp.Integer(1)], low=(0, 0), high=(1, 1), obs=(x, y), act=(-2, 6))
    state = [1 - 2.0**-53, 2.0**-53 + 2.0**-70]
    assert _runs_violated(spec, "non-empty[0]", state)
    verdict = _verdict(spec, "non-empty[0]")
    assert verdict.verdict != PROVED, verdict


def test_a_product_that_rounds_onto_its_threshold_is_compared_as_it_runs():
    """x*y > 1 at x = 1 + 2**-52, y = 1 - 2**-53: x*y = 1 + 2**-53 - 2**-105 exactly (> 1), 1.0 in
    floats; the second case, exactly never taken (it implies x*y > 1), runs 5 there. (A constant
    multiple is no example: sympy writes 3*x > 1 as x > 1/3 when the spec is built.)"""
    second = sp.And(x >= 1 + sp.Rational(1, 2**52), y >= 1 - sp.Rational(1, 2**53))
    lower = sp.Piecewise((-1, x * y > 1), (5, second), (-1, True))
    spec = _spec([lower], [sp.Integer(1)], low=(0, 0), high=(2, 2), obs=(x, y), act=(-2, 6))
    assert _runs_violated(spec, "non-empty[0]", [1 + 2.0**-52, 1 - 2.0**-53])
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


@pytest.mark.parametrize(
    "condition",
    [x + y > 1, x - y <= sp.Rational(1, 3), 3 * x >= 1, x * y < sp.Rational(1, 7), x / y > 2, sp.Ne(x + y, 1)],
    ids=["sum", "difference", "multiple", "product", "quotient", "unequal"],
)
def test_a_side_rounded_once_is_compared_as_the_evaluator_compares(condition):
    """The view's condition agrees with the float condition at random float states and at the
    doubles around the threshold (ground truth: the compiled evaluator)."""
    from sdab_verify.check.as_run import conditions_as_run
    from sdab_verify.check.fuzz_run import run_value

    spec = _spec([sp.Piecewise((1, condition), (0, True))], [sp.Integer(1)], low=(-2, 0.5), high=(2, 2), obs=(x, y))
    rng = np.random.default_rng(0)
    states = list(rng.uniform([-2, 0.5], [2, 2], (300, 2)))
    for base in ([1.0, 1.0], [2 / 3, 1 / 3], [1 / 3, 1.0], [1.0, 0.5], [0.5, 1.0], [1 / 7, 1.0]):
        for i in range(-3, 4):
            for j in range(-3, 4):
                states.append([base[0] + i * 2.0**-53, base[1] + j * 2.0**-53])
    view = conditions_as_run(spec.lower[0])
    assert view != spec.lower[0]  # the comparison was rewritten
    for state in states:
        ran = spec.evaluate_unguarded(np.array([state]))[0][0, 0]
        point = {x: sp.Rational(float(state[0])), y: sp.Rational(float(state[1]))}
        assert float(run_value(spec.lower[0], point)) == ran, (state, view)  # run_value reads the view


def test_an_absolute_difference_with_a_rational_compared_with_zero_is_compared_as_it_runs():
    """On the box [0.1, 1] (its low end the double 0.1 = 1/10 + 5.6e-18), |x - 1/10| > 0 holds
    exactly at every state, so exactly a_L = -1 <= a_U; but at the float64 state 0.1 the evaluator
    computes |0.1 - 0.1| = 0 and takes the other case (a_L = 5 > a_U = 1). The prover's view reads
    the side as |x - 0.1|, one rounding under an exact abs, and finds that state itself."""
    import numpy as np
    import sympy as sp

    from sdab_verify import check as chk
    from sdab_verify.spec import Spec

    x = sp.Symbol("x", real=True)
    lower = sp.Piecewise((-1, sp.Abs(x - sp.Rational(1, 10)) > 0), (5, True))
    spec = Spec(name="abs-threshold", env_id="Toy-v0", obs=[x], obs_low=[0.1], obs_high=[1], act_low=[-10],
                act_high=[10], lower=[lower], upper=[sp.Integer(1)])  # fmt: skip
    lo, hi = spec.evaluate_unguarded(np.array([[0.1]]))
    assert lo[0, 0] > hi[0, 0]  # what runs
    assert chk.check(spec, "lin", env=False, falsify=False).verdict("non-empty[0]").verdict != "proved"
