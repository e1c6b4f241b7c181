"""``non-empty[d]`` in the env's action dtype: [a_L, a_U] must hold a number the env can receive.

a_L <= a_U (proved elsewhere, in exact arithmetic) is not enough when the env acts in float32: the
rescaler returns a float32 inside the interval and refuses an interval that holds none
(a_L = a_U = 1/3; a band 1e-17 wide around 1/3 at x = float32(0.37)). The falsifier finds such
states only by chance, so a proof needs a sufficient condition, decided here in this order:

1. a_L or a_U is itself *float-closed* -- built from constants of the action dtype and bare
   observations (a float32 observation is a float32 number) by Min, Max, Piecewise and negation,
   all exact in floating point: then that bound is a dtype value inside [a_L, a_U].
2. a float-closed *witness* W (a sub-expression of the bounds or the anchor, 0, an action limit)
   lies in [a_L, a_U] by the structure alone, exactly in floating point too: a_L = Min(W, ...) and
   a_U = Max(W, ...), through nested Min/Max/Piecewise (highway: d_L <= clamp(d_off_0) <= d_U).
3. the solver proves a witness inside [a_L, a_U] at every state (exact arithmetic, as every proof),
   and both bounds round onto the witness's side of it (:func:`_rounds_in_order`: computed exactly,
   or with one correctly rounded operation, ...) -- else a bound equal to the witness exactly can
   round off it.
4. the solver proves that wherever every witness is outside, the interval is at least two spacings
   of the dtype wide (at the action box's magnitude), so it holds a dtype value ("outside" only
   for the witnesses of 3's rounding condition; the others may be outside anywhere).

A state the solver finds in 3 or 4 that the compiled evaluator confirms (no dtype value in the
interval at a state the env emits) is a counterexample. Anything else is unknown: the solver's
state may be a real state between the observations the env emits, where the answer differs.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from sdab_verify.check.context import budget_clock
from sdab_verify.check.float_order import at_least, at_most, error_bound, rounds_in_order
from sdab_verify.check.goals import _Goal, _GoalSolver
from sdab_verify.check.obligations import _Obligation
from sdab_verify.spec import Spec
from sdab_verify.vocab import COUNTEREXAMPLE, UNKNOWN

#: witnesses the solver is asked about one at a time (step 3); each is one query
MAX_SOLVER_WITNESSES = 6
#: witnesses combined in step 4 (2**n goals)
MAX_COMBINED_WITNESSES = 3


def dtype_gap(spec: Spec, ob: _Obligation, solver: _GoalSolver, dtypes: tuple[str, str]) -> tuple[str, Any] | None:
    """None when [a_L, a_U] provably holds a number of the action dtype at every state, else
    (``counterexample``, the confirmed state) or (``unknown``, the reason). Called once a_L <= a_U
    is proved; ``dtypes`` = (action, observation)."""
    action, observation = np.dtype(dtypes[0]), np.dtype(dtypes[1])
    if action == np.float64:
        return None  # the evaluator's own float64 values lie in [a_L, a_U]: nothing is lost to a cast
    if not np.issubdtype(action, np.floating):
        return UNKNOWN, f"the env's action dtype {action.name} is not a floating-point type: not decided"
    d = ob.dim
    low, high = spec.lower[d], spec.upper[d]
    closed = _FloatClosed(spec, action, observation)
    if closed(low) or closed(high):
        return None
    witnesses = _witnesses(spec, d, closed)
    if any(at_most(low, w) and at_least(high, w) for w in witnesses):
        return None
    solver.deadline = budget_clock() + solver.time_budget  # a budget of its own
    # a witness proved inside in exact arithmetic is inside what runs only where the bounds round
    # onto its side of it: a_L = a_U = x*(y + z) - x*y - x*z + 1 is 1 (the action limit) exactly and
    # 1 - 2**-53 in floats at some float32 states, an interval with no float32 in it
    # (without that order, by a margin: fl(a_L) <= w where a_L <= w - its error bound)
    margins = _margins(spec, solver, low, high)
    kept = [(w, _inside(low, high, w, margins)) for w in witnesses]
    kept = [(w, inside) for w, inside in kept if inside is not None]
    for _, inside in kept[:MAX_SOLVER_WITNESSES]:
        status, info = solver.any_of([_Goal(rels=(rel,)) for rel in inside])
        if status == "proved":
            return None
        if status == "cex":  # the solver's witness confirmed the violation itself (no dtype value there)
            return COUNTEREXAMPLE, info
    status, info = solver.any_of(_narrow_goals(spec, d, action, kept[:MAX_COMBINED_WITNESSES], margins))
    if status == "proved":
        return None
    if status == "cex":  # confirmed by the compiled evaluator at a state the env can emit
        return COUNTEREXAMPLE, info
    return UNKNOWN, (
        f"a_L <= a_U is proved, but not that [a_L, a_U] holds a {action.name} value (the env's action dtype) "
        f"where it is narrower than two {action.name} spacings ({str(info).splitlines()[0][:160]})"
    )


class _FloatClosed:
    """Is an expression's float value a number of the action dtype at every state the env emits?"""

    def __init__(self, spec: Spec, action: np.dtype, observation: np.dtype) -> None:
        self.action = action
        # a bare observation is an action-dtype number only if every observation value is one
        self.observations = set(spec.symbols) if np.can_cast(observation, action, casting="safe") else set()

    def __call__(self, expr: Any) -> bool:
        import sympy as sp

        if expr.is_Number:
            return self.is_value(expr)
        if expr.is_Symbol:
            return expr in self.observations
        if isinstance(expr, (sp.Min, sp.Max)):
            return all(self(a) for a in expr.args)
        if isinstance(expr, sp.Piecewise):  # the value is one of the branches', whatever the conditions
            return all(self(value) for value, _ in expr.args)
        if isinstance(expr, sp.Mul) and len(expr.args) == 2 and expr.args[0] == -1:
            return self(expr.args[1])  # negation is exact
        return False

    def is_value(self, number: Any) -> bool:
        import sympy as sp

        if not (number.is_finite and number.is_real):
            return False
        with np.errstate(all="ignore"):
            as_dtype = self.action.type(float(number))
        return bool(np.isfinite(as_dtype)) and sp.Rational(float(as_dtype)) == number


def _witnesses(spec: Spec, d: int, closed: _FloatClosed) -> list[Any]:
    """Float-closed candidates for a value inside [a_L, a_U]: the anchor first (it is meant to be
    inside), then the float-closed values the bounds take, then 0 and the limits."""
    import sympy as sp

    found: list[Any] = []
    anchor = spec.anchor_exprs[d] if spec.anchor_exprs is not None else None
    for expr in ([anchor] if anchor is not None else []) + [spec.lower[d], spec.upper[d]]:
        found += [v for v in dict.fromkeys(_closed_values(expr, closed)) if v not in found]
    numbers = [sp.Integer(0), sp.Rational(float(spec.act_low[d])), sp.Rational(float(spec.act_high[d]))]
    found += [n for n in dict.fromkeys(numbers) if closed.is_value(n) and n not in found]
    return found


def _closed_values(expr: Any, closed: _FloatClosed) -> list[Any]:
    """The largest float-closed expressions whose value ``expr`` takes (through Min / Max arguments
    and Piecewise values; not conditions, not inside arithmetic)."""
    import sympy as sp

    if closed(expr):
        return [expr]
    if isinstance(expr, (sp.Min, sp.Max)):
        return [v for a in expr.args for v in _closed_values(a, closed)]
    if isinstance(expr, sp.Piecewise):
        return [v for value, _ in expr.args for v in _closed_values(value, closed)]
    return []


def _margins(spec: Spec, solver: _GoalSolver, low: Any, high: Any) -> tuple[Any, Any] | None:
    """Rigorous bounds on the float64 rounding of a_L and a_U over the box (sympy rationals), or None."""
    import sympy as sp

    ctx = solver.ctx
    bounds = [error_bound(e, ctx.symbols, ctx.box_low, ctx.box_high) for e in (low, high)]
    return None if None in bounds else tuple(sp.Rational(b.numerator, b.denominator) for b in bounds)


def _inside(low: Any, high: Any, w: Any, margins: tuple[Any, Any] | None) -> tuple | None:
    """The two violations of "w inside [fl(a_L), fl(a_U)]" as (D, op) relations whose refutation
    proves it -- exact where the bounds round in order around w, else with the margins -- or None."""
    below = (w - low, "<") if rounds_in_order(low, w, below=True) else None
    above = (high - w, "<") if rounds_in_order(high, w, below=False) else None
    if margins is not None:
        below = below or (w - _case_margin(low, w, True, margins[0]) - low, "<")
        above = above or (high - w - _case_margin(high, w, False, margins[1]), "<")
    return None if below is None or above is None else (below, above)


def _case_margin(bound: Any, w: Any, below: bool, margin: Any) -> Any:
    """The margin a bound needs around ``w``, case by case: 0 for a case that rounds in order around
    w (a_U = 2 beside cases -19/10 and -(19/3)*s: the whole Piecewise does not, so every case paid the
    margin, and the witness 2 at a_U = 2 needed a nonlinear solver), else ``margin``, which bounds
    the error of the whole bound and so of each case. Its conditions are the bound's own: the prover
    view decides both alike at a state (FloatDecided)."""
    import sympy as sp

    if rounds_in_order(bound, w, below):
        return sp.Integer(0)
    if isinstance(bound, sp.Piecewise):
        return sp.Piecewise(*[(_case_margin(v, w, below, margin), c) for v, c in bound.args])
    return margin


def _narrow_goals(
    spec: Spec, d: int, action: np.dtype, kept: list[tuple[Any, tuple]], margins: tuple[Any, Any] | None
) -> list[_Goal]:
    """Goals "narrower than two spacings, and every witness outside": one per side of each witness.

    With error bounds for both bounds, "narrow" is narrower than one spacing plus both bounds
    (then the float interval is at least one spacing wide, and holds a dtype value); without them,
    two spacings (the general rounding caveat: a bound would have to round off by ~10**9 ulps)."""
    import sympy as sp

    low, high = spec.lower[d], spec.upper[d]
    magnitude = max(abs(float(spec.act_low[d])), abs(float(spec.act_high[d])))
    spacing = sp.Rational(float(np.spacing(action.type(magnitude))))
    width = 2 * spacing if margins is None else spacing + margins[0] + margins[1]
    narrow = (high - low - width, "<")
    return [
        _Goal(rels=(narrow, *(inside[0] if below else inside[1] for (_, inside), below in zip(kept, sides))))
        for sides in itertools.product((True, False), repeat=len(kept))
    ]
