"""Review round 5 (H-M): classes of ``proved`` verdicts that were wrong about what runs.

Each test first asserts that the compiled evaluator (what runs) violates the obligation at a known
float state of the declared domain, so it cannot pass vacuously, then requires the prover
(``falsify=False``: the falsifier is a cross-check, not the proof) not to call it ``proved``.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from toy_specs import runs_violated, toy_spec

from sdab_verify import check as chk
from sdab_verify.spec import Spec
from sdab_verify.vocab import PROVED

x, y, z = sp.symbols("x y z", real=True)
R = sp.Rational

_spec = functools.partial(toy_spec, name="round5")


def _verdict(spec: Spec, name: str, rescale: str | None = "lin", **kwargs) -> chk.ObligationResult:
    kwargs.setdefault("falsify", False)
    return chk.check(spec, rescale, env=False, **kwargs).verdict(name)


# -- conditions whose float decision is not the exact one ---------------------------------------------
# A side with more than one rounding (x + y + z), a rounded side compared with another variable
# (x*y > z), a rounded value under Min/Max/Piecewise: the evaluator decides fl(side) op fl(other),
# which differs from the exact comparison near the threshold. Where the two cases differ by more
# than rounding, the case the evaluator takes violates an obligation the prover proved exactly.
#: (lower, upper, box, obligation, a float state where what runs violates it)
FLOAT_DECIDED = {
    "two-roundings-written-twice": (
        sp.Piecewise((1, x + y + z > R(1, 2)), (0, True)),
        sp.Piecewise((1, x > R(1, 2) - y - z), (0, True)),
        ((0, 0, 0), (1, 1, 1)),
        "non-empty[0]",
        [0.3393971047175502, 0.09891951494972764, 0.0616833803327222],
    ),
    "product-against-a-variable": (  # x*y > z iff x > z/y exactly (y > 0), not in floats
        sp.Piecewise((1, x * y > z), (0, True)),
        sp.Piecewise((1, x > z / y), (0, True)),
        ((0, R(1, 2), 0), (1, 1, 1)),
        "non-empty[0]",
        [0.562265662780428, 0.8382195774322998, 0.4713020862605023],
    ),
    "rounded-sum-under-max": (  # Max(fl(x + y), z) > 1/2 against x > fl(1/2 - y)
        sp.Piecewise((1, sp.Or(x > R(1, 2) - y, z > R(1, 2))), (0, True)),
        sp.Piecewise((1, sp.Max(x + y, z) > R(1, 2)), (0, True)),
        ((0, 0, 0), (1, 1, 1)),
        "non-empty[0]",
        [0.1308060671246582, 0.36919393287534186, 0.25],
    ),
    "square-that-overflows": (  # (x - y)**2 expanded is >= 0 exactly; inf - inf is NaN at 1e200
        sp.Piecewise((0, x**2 - 2 * x * y + y**2 >= 0), (1, True)),
        sp.Integer(0),
        ((0, 0), (1e200, 1e200)),
        "non-empty[0]",
        [1e200, 1e200],
    ),
}


@pytest.mark.parametrize("case", sorted(FLOAT_DECIDED))
def test_a_condition_the_evaluator_decides_in_floats_is_not_proved_exactly(case):
    lower, upper, (low, high), name, state = FLOAT_DECIDED[case]
    spec = _spec([lower], [upper], low=low, high=high, obs=(x, y, z)[: len(low)])
    assert runs_violated(spec, name, state)
    assert _verdict(spec, name).verdict != PROVED


def test_the_float_decided_guard_is_what_refuses_those_proofs(monkeypatch):
    """Planted bug: every comparison read as exact (the view before this round) -- each shape above
    is then proved, so the test above can fail."""
    from sdab_verify.check import as_run

    monkeypatch.setattr(as_run, "exact_as_run", lambda side: True)
    for lower, upper, (low, high), name, _ in FLOAT_DECIDED.values():
        spec = _spec([lower], [upper], low=low, high=high, obs=(x, y, z)[: len(low)])
        assert _verdict(spec, name).verdict == PROVED, (lower, upper)


def test_a_condition_decided_in_floats_is_still_proved_when_either_decision_is_safe():
    """A free truth value costs no proof whose cases all satisfy the obligation (highway's d_L <= c
    <= d_U, whatever its braking conditions decide), and it is the same wherever the comparison
    occurs: a_L and a_U branching on the one condition x + y + z > 1/2 stay ordered."""
    shared = x + y + z > R(1, 2)
    lower = sp.Piecewise((sp.Rational(1, 2), shared), (-1, True))
    upper = sp.Piecewise((1, shared), (sp.Rational(-1, 2), True))
    spec = _spec([lower], [upper], low=(0, 0, 0), high=(1, 1, 1), obs=(x, y, z))
    assert _verdict(spec, "non-empty[0]").verdict == PROVED
    either = _spec(
        [sp.Piecewise((0, shared), (-1, True))], [sp.Integer(1)], low=(0, 0, 0), high=(1, 1, 1), obs=(x, y, z)
    )
    assert all(o.verdict == PROVED for o in chk.check(either, "lin", env=False, falsify=False).obligations)


@pytest.mark.parametrize(
    "condition",
    [sp.sqrt(x) < R(3, 2), sp.sqrt(x) >= sp.Rational(float(np.nextafter(np.sqrt(2.0), 3))), sp.Eq(sp.sqrt(x), 1)],
    ids=["below", "at-least", "equal"],
)
def test_a_root_of_an_observation_is_compared_as_the_evaluator_compares(condition):
    """sqrt is correctly rounded (IEEE 754), so sqrt(x) op c is one rounded operation: the view's
    condition agrees with the float condition at random states and at the doubles around c**2
    (ground truth: the compiled evaluator)."""
    from sdab_verify.check.as_run import FloatDecided, conditions_as_run
    from sdab_verify.check.fuzz_run import run_value

    spec = _spec([sp.Piecewise((1, condition), (0, True))], [sp.Integer(1)], low=(0,), high=(4,), obs=(x,))
    assert not conditions_as_run(spec.lower[0], free=True).has(FloatDecided)  # modelled, not free
    rng = np.random.default_rng(0)
    states = list(rng.uniform(0, 4, 200))
    for c in (1.5, float(np.nextafter(np.sqrt(2.0), 3)), 1.0):
        for k in range(-6, 7):
            states.append(c * c + k * np.spacing(c * c))
    for state in states:
        ran = spec.evaluate_unguarded(np.array([[state]]))[0][0, 0]
        assert float(run_value(spec.lower[0], {x: sp.Rational(float(state))})) == ran, state


# -- the float32 part of non-empty, by a witness the solver proves inside --------------------------------
#: exactly 1 at every state (the action limit, a float32 witness); in floats x*(y + z) rounds, and at
#: the float32 state below the evaluator runs a_L = a_U = 1 - 2**-53, an interval with no float32
ROUNDED_WITNESS = x * (y + z) - x * y - x * z + 1
ROUNDED_WITNESS_STATE = [0.06243224814534187, 0.6823506951332092, -0.02695913426578045]


def test_a_witness_inside_exactly_is_not_inside_bounds_that_round():
    spec = _spec([ROUNDED_WITNESS], [ROUNDED_WITNESS], low=(-1, -1, -1), high=(1, 1, 1), obs=(x, y, z))
    assert np.float32(ROUNDED_WITNESS_STATE).astype(np.float64).tolist() == ROUNDED_WITNESS_STATE  # the env emits it
    lo, hi = spec.evaluate_unguarded(np.array([ROUNDED_WITNESS_STATE]))
    assert lo[0, 0] == hi[0, 0] == 1 - 2.0**-53
    assert runs_violated(spec, "non-empty[0]", ROUNDED_WITNESS_STATE)
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


@pytest.mark.parametrize(
    "bounds",
    [
        (sp.Min(x, R(1, 10)), sp.Max(y, R(1, 4))),  # computed exactly
        (x * y, x + 1),  # one rounding each: fl is monotone and fl(w) = w (witness: act_high = 1)
        (-(x**2) * R(1, 3), x**2 * R(1, 3)),  # witness 0: floats keep the sign
    ],
    ids=["exact", "rounded-once", "sign"],
)
def test_the_witness_proof_still_proves_bounds_that_round_in_order(bounds):
    """Bounds that round onto the witness's side of it keep the solver's witness proof (the
    intervals touch the witness: no width argument could prove them)."""
    spec = _spec([bounds[0]], [bounds[1]], low=(0, 0), high=(1, 1), obs=(x, y))
    assert _verdict(spec, "non-empty[0]").verdict == PROVED


def test_the_exactness_guard_is_what_refuses_the_rounded_witness(monkeypatch):
    """Planted bug: every bound read as rounding onto the witness's side (the check before this
    round) -- the rounded witness is proved again."""
    from sdab_verify.check import dtype_gap

    monkeypatch.setattr(dtype_gap, "rounds_in_order", lambda expr, w, below: True)
    spec = _spec([ROUNDED_WITNESS], [ROUNDED_WITNESS], low=(-1, -1, -1), high=(1, 1, 1), obs=(x, y, z))
    assert _verdict(spec, "non-empty[0]").verdict == PROVED


# a Piecewise bound pays the margin case by case: a case that rounds in order around the witness
# needs none (pendulum-stabilize's a_U = 2 beside -19/10 and -(19/3)*sin_theta needed z3-nra when
# every case paid it, and make demo's 10 s budget ran out under load), a case that rounds still does
_CASE_LOWER = sp.Piecewise((-R(1, 3) * x, x < R(1, 4)), (1, True))
_CASE_UPPER = sp.Piecewise((R(1, 3) * x + R(1, 2), x < R(1, 4)), (1, True))


def test_a_piecewise_bound_pays_the_rounding_margin_only_in_its_cases_that_round():
    spec = _spec([_CASE_LOWER], [_CASE_UPPER], low=(0, 0), high=(1, 1), obs=(x, y))
    assert _verdict(spec, "non-empty[0]").verdict == PROVED


def test_the_whole_piecewise_margin_leaves_it_unproved(monkeypatch):
    """Planted: every case pays the margin (the code before) -- the exact case a_L = a_U = 1 has no
    room for it, and the proof is lost."""
    from sdab_verify.check import dtype_gap

    monkeypatch.setattr(dtype_gap, "_case_margin", lambda bound, w, below, margin: margin)
    spec = _spec([_CASE_LOWER], [_CASE_UPPER], low=(0, 0), high=(1, 1), obs=(x, y))
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


def test_a_case_that_rounds_keeps_its_margin_inside_a_piecewise():
    rounded = sp.Piecewise((ROUNDED_WITNESS, x < R(1, 2)), (1, True))
    spec = _spec([rounded], [rounded], low=(-1, -1, -1), high=(1, 1, 1), obs=(x, y, z))
    assert runs_violated(spec, "non-empty[0]", ROUNDED_WITNESS_STATE)
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


# -- anchor-feasible compares float values, without a tolerance ---------------------------------------
#: 0 exactly at every state, 2**-54 in floats at the state below: above the anchor 0
ROUNDED_ZERO = x * (y + z) - x * y - x * z
ROUNDED_ZERO_STATE = [0.2739233746429086, -0.4604265724722594, -0.9180529521276106]


def _anchored(lower, upper, anchor, low=(-1, -1, -1), high=(1, 1, 1)) -> Spec:
    return _spec([lower], [upper], low=low, high=high, obs=(x, y, z)[: len(low)], anchor=[anchor])


def test_an_anchor_on_a_bound_that_rounds_is_not_proved_feasible():
    spec = _anchored(ROUNDED_ZERO, sp.Integer(1), sp.Integer(0))
    assert spec.evaluate_unguarded(np.array([ROUNDED_ZERO_STATE]))[0][0, 0] == 2.0**-54
    assert runs_violated(spec, "anchor-feasible-pwl[0]", ROUNDED_ZERO_STATE)
    assert _verdict(spec, "anchor-feasible[0]", "pwl").verdict != PROVED


def test_the_anchor_rounding_guard_is_what_refuses_it(monkeypatch):
    """Planted bug: the float order taken for granted once the exact order is proved."""
    from sdab_verify.check import core

    monkeypatch.setattr(core, "ordered_as_run", lambda *args, **kwargs: None)
    spec = _anchored(ROUNDED_ZERO, sp.Integer(1), sp.Integer(0))
    assert _verdict(spec, "anchor-feasible[0]", "pwl").verdict == PROVED


@pytest.mark.parametrize(
    "rescale, lower, upper, anchor",
    [
        ("pwl", x * (x + y) - x**2 - x * y - R(1, 2), sp.Integer(1), sp.Integer(0)),  # margin 1/2 >> error bound
        ("hyp", x * y - R(1, 2), x * y + R(1, 2), x * y),  # strictly inside by 1/2
        ("pwl", sp.Min(x, y), sp.Max(x, y), x),  # by structure: Min(x, y) <= x <= Max(x, y)
        ("pwl", -sp.sqrt(x**2 + y**2), sp.sqrt(x**2 + y**2), sp.Integer(0)),  # floats keep sqrt >= 0
        # by structure through a Piecewise: highway-braking-rss's v_0 = Min(30, ... Max(0, sqrt(u) - 4) ...)
        ("pwl", 0, 1, sp.Min(1, sp.Piecewise((sp.Max(0, x * y * y - R(1, 3)), x > R(1, 2)), (1, True)))),
    ],
    ids=["margin", "strict-margin", "structure", "sign", "structure-piecewise"],
)
def test_anchors_whose_order_survives_rounding_stay_proved(rescale, lower, upper, anchor):
    spec = _anchored(lower, upper, anchor, low=(0, 0), high=(1, 1))
    assert _verdict(spec, "anchor-feasible[0]", rescale).verdict == PROVED


# -- the float64 error bound the margins rest on ----------------------------------------------------------
ERROR_BOUND_EXPRS = [
    ROUNDED_WITNESS,
    (x + y) ** 3 - x**3 - 3 * x**2 * y - 3 * x * y**2 - y**3,
    (x + y + z) ** 5 - x**5,  # numpy's pow
    R(1, 3) * x + R(1, 7) * y * z - R(2, 11),  # constants that are no doubles
    sp.Max(x * y, z * z - R(1, 10)) - sp.Min(x, y * y * y),
    sp.Piecewise((x * y * z, x > 0), (x + y + z + R(1, 10), True)),
]


def _bound_holds(rng: np.random.Generator) -> bool:
    """|what runs - exact| <= error_bound at random states of [-3, 3]**3 (a tenth near underflow)."""
    from fractions import Fraction

    from sdab_verify.check.float_order import error_bound
    from sdab_verify.spec_compile import compile_exprs

    states = rng.uniform(-3, 3, (40, 3))
    states[:4] *= 1e-120
    for expr in ERROR_BOUND_EXPRS:
        bound = error_bound(expr, [x, y, z], [Fraction(-3)] * 3, [Fraction(3)] * 3)
        ran = np.broadcast_to(compile_exprs([expr], [x, y, z], "numpy")(*states.T)[0], (len(states),))
        for state, value in zip(states, ran):
            exact = sp.Rational(expr.xreplace({s: sp.Rational(float(v)) for s, v in zip((x, y, z), state)}))
            if abs(Fraction(float(value)) - Fraction(int(exact.p), int(exact.q))) > bound:
                return False
    return True


def test_the_error_bound_holds_for_what_runs():
    assert _bound_holds(np.random.default_rng(0))


def test_the_error_bound_without_the_rounding_term_fails(monkeypatch):
    """Planted bug: no relative rounding per operation -- the property above then fails."""
    from fractions import Fraction

    from sdab_verify.check import float_order

    monkeypatch.setattr(float_order, "_U", Fraction(0))
    assert not _bound_holds(np.random.default_rng(0))


@pytest.mark.parametrize("case", sorted(FLOAT_DECIDED))
def test_the_fuzzers_ground_truth_decides_those_comparisons_in_floats(case):
    """The soundness fuzzer's "what runs" (fuzz_run.run_value) decides a comparison the prover
    leaves free as the evaluator does, at float states: it sees each violation above (it compared
    exactly before, and saw none)."""
    from sdab_verify.check import fuzz

    lower, upper, (low, high), name, state = FLOAT_DECIDED[case]
    spec = _spec([lower], [upper], low=low, high=high, obs=(x, y, z)[: len(low)])
    point = {s: sp.Rational(v) for s, v in zip(spec.symbols, state)}
    assert fuzz.exact_violation(spec, name.split("[")[0], 0, point)


# -- a constant that is no finite double, inside arithmetic -----------------------------------------------
def _overflowing_constant() -> Spec:
    return _spec([sp.Integer(-1)], [sp.Min(1, sp.exp(800) * x)], low=(0,), high=(1,), obs=(x,))


def test_a_constant_that_runs_as_inf_is_reported_not_proved():
    """exp(800) is no double (Spec leaves it as written): x*exp(800) is 0 exactly at x = 0 and NaN
    (0 * inf) as it runs; well-defined[0] was proved by decomposition (exp is total). Like 10**400,
    such a constant makes every proof unknown."""
    spec = _overflowing_constant()
    assert runs_violated(spec, "well-defined[0]", [0.0])
    result = chk.check(spec, "lin", env=False, falsify=False)
    assert PROVED not in [o.verdict for o in result.obligations]
    assert "exp(800) is no finite double" in result.verdict("well-defined[0]").reason


def test_the_constant_report_is_what_refuses_it(monkeypatch):
    from sdab_verify.check import core

    monkeypatch.setattr(core, "_unrepresentable", lambda spec: None)
    assert _verdict(_overflowing_constant(), "well-defined[0]").verdict == PROVED


def test_a_condition_on_the_relations_expression_is_decided_in_floats():
    """The open limit of round 4: x**2 + y**2 >= 1 holds on the circle exactly (the relation), but
    float32 states on the circle have x**2 + y**2 < 1 half of the time, where 5 runs. The
    comparison is free now (two roundings): not proved."""
    lower = sp.Piecewise((-1, x**2 + y**2 >= 1), (5, True))
    spec = _spec(
        [lower], [sp.Integer(1)], low=(-1, -1), high=(1, 1), obs=(x, y), act=(-2, 6), relations=[x**2 + y**2 - 1]
    )
    state = [-0.6535532474517822, -0.756880521774292]  # float32 cos, sin of one angle: x² + y² < 1
    assert runs_violated(spec, "non-empty[0]", state)
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


# -- the anchor and the bounds run in different evaluators ------------------------------------------------
#: the anchor on a_L, both exp(x)/16 - 1: the wrapper computes a_L with the scalar evaluator (libm
#: exp) and the anchor with numpy's, which rounds differently at this state
EXP_ANCHORED = sp.exp(x) / 16 - 1
EXP_STATE = 2.3149915467864375


def _exp_anchored() -> Spec:
    upper = sp.Max(1, EXP_ANCHORED)  # 1 (E < 0), and a_0 <= a_U by structure: the solver needs no exp
    return _spec([EXP_ANCHORED], [upper], low=(0,), high=(R(27, 10),), obs=(x,), anchor=[EXP_ANCHORED])


def test_an_anchor_that_is_a_bound_computed_by_another_evaluator_is_not_proved_feasible():
    from sdab_verify.rescale import anchor_feasible

    spec = _exp_anchored()
    obs = np.array([EXP_STATE])
    low, high = spec.bounds(obs)  # what the wrapper does each step
    anchor = spec.anchor(obs)
    if not low[0] > anchor[0]:
        pytest.skip("numpy's exp rounds as libm's on this machine (no vectorized exp)")
    assert not anchor_feasible(low, high, anchor, "pwl")[0]
    assert _verdict(spec, "anchor-feasible[0]", "pwl").verdict != PROVED


def test_the_evaluator_guard_is_what_refuses_it(monkeypatch):
    from sdab_verify.check import core

    monkeypatch.setattr(core, "_evaluator_dependent", lambda expr: [])
    assert _verdict(_exp_anchored(), "anchor-feasible[0]", "pwl").verdict == PROVED


# -- the relations hold only to the observation dtype's rounding ------------------------------------------
def _circle_spec() -> Spec:
    """x > 3/5 iff y < 4/5 on the circle's first quadrant: exactly, a_L <= a_U."""
    lower = sp.Piecewise((1, x > R(3, 5)), (0, True))
    upper = sp.Piecewise((1, y < R(4, 5)), (0, True))
    return _spec([lower], [upper], low=(0, 0), high=(1, 1), obs=(x, y), relations=[x**2 + y**2 - 1])


def test_a_proof_that_needs_the_relation_exactly_is_not_proved():
    """(cos θ, sin θ) = (0.6 + δ, 0.8 - 0.75δ) for δ in [9e-9, 2.7e-8] rounds to the float32 state
    below, both coordinates rounded up: x > 3/5 and not y < 4/5, [1, 0] runs. The prover used
    x² + y² = 1 exactly; it uses |x² + y² - 1| <= (the float32 residual bound) now."""
    state = [0.6000000238418579, 0.800000011920929]  # float32 above 0.6 and float32(0.8), above 0.8
    theta = np.arccos(0.6 + 2e-8)
    assert [float(np.float32(np.cos(theta))), float(np.float32(np.sin(theta)))] == state  # an angle the env emits so
    spec = _circle_spec()
    assert runs_violated(spec, "non-empty[0]", state)
    assert _verdict(spec, "non-empty[0]").verdict != PROVED


def test_the_relation_slack_is_what_refuses_it(monkeypatch):
    """Planted bug: the relation used exactly (slack 0), as before this round."""
    from fractions import Fraction

    from sdab_verify.check import z3enc

    monkeypatch.setattr(z3enc, "relation_slacks", lambda ctx: [Fraction(0)] * len(ctx.spec.relations))
    assert _verdict(_circle_spec(), "non-empty[0]").verdict == PROVED
