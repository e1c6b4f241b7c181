"""Review 4 (helper H-K): adversarial cases against this round's trust fixes.

Each test first shows that what runs (and, where it says so, exact arithmetic) is violated at a
known state, so it cannot pass vacuously, then requires the verdict not to be ``proved``.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from sdab_verify import check as chk
from sdab_verify.check.obligations import _obligations, _violated
from sdab_verify.spec import Spec
from sdab_verify.vocab import PROVED

x, y = sp.symbols("x y", real=True)


def _spec(lower, upper, low, high, obs=(x, y)) -> Spec:
    return Spec(
        name="review4",
        env_id="Toy-v0",
        obs=list(obs),
        obs_low=list(low),
        obs_high=list(high),
        act_low=[-1] * len(lower),
        act_high=[1] * len(lower),
        lower=lower,
        upper=upper,
    )


def _runs_violated(spec: Spec, name: str, state) -> bool:
    """Does the compiled evaluator (what runs) violate obligation ``name`` at ``state``?"""
    X = np.atleast_2d(np.asarray(state, dtype=np.float64))
    lo, hi = spec.evaluate_unguarded(X)
    ob = next(o for o in _obligations(spec, None) if o.name == name)
    return bool(_violated(ob, spec, lo, hi, spec.anchor_unguarded(X), X)[0])


# -- check: the prover's doubles view (sdab_verify/check/as_run.py) ---------------------------------
@pytest.mark.xfail(
    strict=True,
    reason="review: sdab_verify/check/as_run.py conditions_as_run: a constant multiplying an observation "
    "term in a condition (-y**2/10) is replaced by its double inside exact arithmetic: the view is "
    "neither the exact spec nor what runs, and the prover alone proves a spec violated in both",
)
def test_a_condition_constant_inside_arithmetic_is_not_proved_on_its_double():
    """x > -y**2/10 + 2y touches x = 10 only at y = 10 (exactly, and in floats: 100/10 = 10 exactly
    and 0.1*100 rounds to 10): a_L = 5 > a_U there. The view reads -0.1000000000000000055*y**2,
    whose maximum is below 10 in exact arithmetic, so z3 finds nothing and 'proves' non-empty; with
    the exact constant 1/10 the prover had found the state (10, 10)."""
    lower = sp.Piecewise((-1, x > -(y**2) / 10 + 2 * y), (5, True))
    spec = _spec([lower], [sp.Integer(1)], low=(10, 7), high=(11, 12.3))
    assert _runs_violated(spec, "non-empty[0]", [10.0, 10.0])  # what runs
    assert lower.subs({x: 10, y: 10}) == 5  # exact arithmetic
    verdict = chk.check(spec, "lin", env=False, falsify=False).verdict("non-empty[0]")
    assert verdict.verdict != PROVED, verdict
