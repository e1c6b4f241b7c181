"""When an order proved in exact arithmetic holds between the float values the evaluator computes.

A proof that a_L <= w (a witness of the env's dtype, or the anchor) says nothing about fl(a_L) <= w
where the two are equal, or within rounding of each other: a_L = x*(y + z) - x*y - x*z is 0 exactly
and 2**-54 in floats at some states, so the anchor 0 falls outside [fl(a_L), 1] and σ_pwl refuses
it. The obligations that compare computed values without a tolerance -- the float32 part of
``non-empty`` (:mod:`~sdab_verify.check.dtype_gap`) and ``anchor-feasible`` -- use the sufficient
conditions here:

* :func:`at_most` / :func:`at_least`: the order holds by structure alone, in floats too (a_L =
  Min(W, ...) <= W; Min and Max are exact, and the same expression runs the same value);
* :func:`rounds_in_order`: fl(p) stays on w's side of w, for w a double at every state (a value
  computed exactly, one correctly rounded operation on doubles -- rounding is monotone and keeps
  every double -- or, for w = 0, a value whose sign floats keep);
* :func:`error_bound`: a rigorous bound on |fl(p) - p| over the box (sums, products, integer
  powers, Min, Max, Abs, Piecewise; IEEE 754 round to nearest, underflow included), so that an
  exact margin q - p >= bound(p) + bound(q) implies fl(p) <= fl(q).
"""

from __future__ import annotations

from fractions import Fraction
from typing import Any

from sdab_verify.check.as_run import double_of, exact_as_run, rounded_once

__all__ = ["at_least", "at_most", "error_bound", "magnitude_bound", "ordered_as_run", "rounds_in_order"]

#: the unit roundoff of float64 (round to nearest) and the absolute error of a result in the subnormal range
_U = Fraction(1, 2**53)
_ETA = Fraction(1, 2**1075)
_MAX = Fraction(2**1024 - 2**971)  # the largest double


def at_most(expr: Any, w: Any) -> bool:
    """float(expr) <= float(w) at every state, by structure alone (Min and Max are exact).

    >>> import sympy as sp
    >>> x = sp.Symbol("x", real=True)
    >>> at_most(sp.Min(x**2, 1), sp.Integer(1)), at_most(x**2, sp.Integer(1))
    (True, False)
    """
    return _ordered(expr, w, below=True)


def at_least(expr: Any, w: Any) -> bool:
    """float(expr) >= float(w) at every state, by structure alone."""
    return _ordered(expr, w, below=False)


def _ordered(expr: Any, w: Any, below: bool) -> bool:
    import sympy as sp

    # "toward" is the Min/Max that moves a value to w's side: Min for expr <= w, Max for expr >= w
    toward, away = (sp.Min, sp.Max) if below else (sp.Max, sp.Min)
    if expr == w:
        return True
    if isinstance(w, away) and any(_ordered(expr, a, below) for a in w.args):
        return True
    if isinstance(w, toward) and all(_ordered(expr, a, below) for a in w.args):
        return True
    if isinstance(w, sp.Piecewise) and all(_ordered(expr, v, below) for v, _ in w.args):
        return True
    if isinstance(expr, toward):
        return any(_ordered(a, w, below) for a in expr.args)
    if isinstance(expr, away):
        return all(_ordered(a, w, below) for a in expr.args)
    if isinstance(expr, sp.Piecewise):
        return all(_ordered(value, w, below) for value, _ in expr.args)
    # a number on one side of a representable w rounds to that side or onto w (rounding is monotone)
    return bool(expr.is_Number and w.is_Number and (expr <= w if below else expr >= w))


def rounds_in_order(expr: Any, w: Any, below: bool) -> bool:
    """With ``below``: fl(expr) <= w wherever expr <= w; else fl(expr) >= w wherever expr >= w --
    for ``w`` an expression whose float value is its exact value, a double at every state
    (:func:`~sdab_verify.check.as_run.exact_as_run`).

    True for a value computed exactly, one correctly rounded operation on doubles (``x*y``,
    ``x + 1``), a value on w's side by structure (:func:`at_most`), for w = 0 a value whose sign floats keep (``-k*sin_theta``) or that floats keep
    nonnegative (``sqrt(u)`` for ``expr >= 0``), and Min / Max / Piecewise values / negation / Abs
    of such.

    >>> import sympy as sp
    >>> x, y = sp.symbols("x y", real=True)
    >>> rounds_in_order(sp.Max(x*y, 1), sp.Integer(1), True), rounds_in_order(x*(x + y) - x*y, sp.Integer(1), True)
    (True, False)
    """
    import sympy as sp

    from sdab_verify.check.goals import _float_nonnegative, _sign_exact

    if exact_as_run(expr) or (rounded_once(expr) and all(double_of(r) == r for r in expr.atoms(sp.Rational))):
        return True
    if at_most(expr, w) if below else at_least(expr, w):  # holds in floats whatever expr is exactly
        return True  # (Max(0, sqrt(u) - 4) >= 0)
    if w == 0 and (_sign_exact(expr) or (not below and _float_nonnegative(expr))):
        return True
    if isinstance(expr, (sp.Min, sp.Max)):  # exact and monotone in each argument
        return all(rounds_in_order(a, w, below) for a in expr.args)
    if isinstance(expr, sp.Piecewise):  # the case taken is the view's business (FloatDecided)
        return all(rounds_in_order(v, w, below) for v, _ in expr.args)
    if expr.is_Mul and len(expr.args) == 2 and expr.args[0] == -1:  # negation is exact
        return rounds_in_order(expr.args[1], -w, not below)
    if isinstance(expr, sp.Abs):  # |e| <= w iff -w <= e <= w; |e| >= w iff e >= w or e <= -w
        inner = expr.args[0]
        return rounds_in_order(inner, w, below) and rounds_in_order(inner, -w, not below)
    return False


def error_bound(expr: Any, symbols: Any, low: list[Fraction], high: list[Fraction]) -> Fraction | None:
    """An upper bound on |fl(expr) - expr| at every state of the box [low, high] over ``symbols``,
    for the evaluator's spelling of ``expr`` (sums left to right, products, integer powers as
    repeated products or ``pow``, Min, Max, Abs, Piecewise values), or None: a division, a root, a
    function, a magnitude that could overflow.

    >>> import sympy as sp
    >>> from fractions import Fraction
    >>> x = sp.Symbol("x", real=True)
    >>> error_bound(x + 1, [x], [Fraction(0)], [Fraction(1)]) == Fraction(2, 2**53)
    True
    """
    magnitudes = {s: max(abs(lo), abs(hi)) for s, lo, hi in zip(symbols, low, high)}
    out = _bound(expr, magnitudes)
    return None if out is None else out[1]


def magnitude_bound(expr: Any, symbols: Any, low: list[Fraction], high: list[Fraction]) -> Fraction | None:
    """An upper bound on |expr| over the box [low, high] (the same structural bound as
    :func:`error_bound`), or None.

    >>> import sympy as sp
    >>> from fractions import Fraction
    >>> x = sp.Symbol("x", real=True)
    >>> magnitude_bound(2 * x - 1, [x], [Fraction(0)], [Fraction(1)])
    Fraction(3, 1)
    """
    magnitudes = {s: max(abs(lo), abs(hi)) for s, lo, hi in zip(symbols, low, high)}
    out = _bound(expr, magnitudes)
    return None if out is None else out[0]


def _bound(e: Any, magnitudes: dict) -> tuple[Fraction, Fraction] | None:
    """(upper bound on |e|, upper bound on |fl(e) - e|), or None."""
    import sympy as sp

    from sdab_verify.check.forms import _frac

    if e.is_Symbol:
        return (magnitudes[e], Fraction(0)) if e in magnitudes else None
    if e.is_Rational:
        r = _frac(e)
        return abs(r), abs(r - _frac(double_of(e)))
    if isinstance(e, sp.Piecewise):  # the value of the case taken (the view decides which)
        values = [_bound(v, magnitudes) for v, _ in e.args]
        if any(v is None for v in values):
            return None
        return max(v[0] for v in values), max(v[1] for v in values)
    if e.is_Atom:
        return None
    parts = [_bound(a, magnitudes) for a in e.args]
    if any(p is None for p in parts):
        return None
    if e.is_Add:
        mag, err = parts[0]
        for m, r in parts[1:]:  # ((a + b) + c) ...: each addition rounds once (exact when subnormal)
            mag, err = mag + m, err + r + _U * (mag + m + err + r)
        return _finite(mag, err)
    if e.is_Mul and not any(a.is_Pow and a.exp.is_Integer and a.exp < 0 for a in e.args):
        mag, err = parts[0]
        for m, r in parts[1:]:
            mag, err = _product(mag, err, m, r)
        return _finite(mag, err)
    if e.is_Pow and e.exp.is_Integer and 2 <= e.exp <= 64:
        m, r = parts[0]
        k = int(e.exp)
        if k <= 3:  # printed as b*b(*b): k - 1 rounded products
            mag, err = m, r
            for _ in range(k - 1):
                mag, err = _product(mag, err, m, r)
            return _finite(mag, err)
        top = (m + r) ** k  # numpy power: within 1 ulp (2u) of the power of the computed base
        return _finite(m**k, top - m**k + 2 * _U * top + _ETA)
    if isinstance(e, sp.Abs):
        return parts[0]
    if isinstance(e, (sp.Min, sp.Max)):  # |min(fl a, fl b) - min(a, b)| <= max(err a, err b)
        return max(p[0] for p in parts), max(p[1] for p in parts)
    return None


def _product(ma: Fraction, ea: Fraction, mb: Fraction, eb: Fraction) -> tuple[Fraction, Fraction]:
    """|a·b| and the error of fl(ã·b̃) for |a| <= ma, |ã - a| <= ea (b likewise): the operands'
    errors, the relative rounding u of the product, and the absolute error of an underflow."""
    return ma * mb, ma * eb + mb * ea + ea * eb + _U * (ma + ea) * (mb + eb) + _ETA


def _finite(mag: Fraction, err: Fraction) -> tuple[Fraction, Fraction] | None:
    """The pair, or None where a value could overflow (the bound assumes finite doubles)."""
    return None if mag + err >= _MAX else (mag, err)


def ordered_as_run(p: Any, q: Any, solver: Any, strict: bool = False, context: tuple = ()) -> str | None:
    """None when p <= q (``strict``: p < q), proved in exact arithmetic, also holds between the
    float values that run; else why not. By structure (:func:`at_most`, not strict), by rounding
    order against an exactly computed side (not strict), or by an exact margin q - p larger than
    both error bounds (:func:`error_bound`) that ``solver`` (a ``_GoalSolver``) proves.

    :param p: the expression that must be below.
    :param q: the expression that must be above.
    :param solver: the obligation's goal solver (its spec view, box and time budget).
    :param strict: whether p < q is needed in floats (σ_hyp's anchor strictly inside).
    :param context: expressions that must be defined at the states considered (the obligation's
        bounds and anchor: its exact proof covers the states where they are).
    """
    from sdab_verify.check.goals import _Goal

    if not strict and (
        at_most(p, q)
        or (exact_as_run(q) and rounds_in_order(p, q, below=True))
        or (exact_as_run(p) and rounds_in_order(q, p, below=False))
    ):
        return None
    if strict and exact_as_run(p) and exact_as_run(q):
        return None  # both run as their exact values
    ctx = solver.ctx
    bounds = [error_bound(e, ctx.symbols, ctx.box_low, ctx.box_high) for e in (p, q)]
    if None in bounds:
        return f"{p} <= {q} is proved exactly, but floats may round them out of order (no error bound for them)"
    margin = _sp_rational(bounds[0] + bounds[1])
    status, _ = solver.any_of([_Goal(rels=((q - p - margin, "<=" if strict else "<"),), context=context)])
    if status == "proved":
        return None
    return (
        f"{p} <= {q} is proved exactly, but not by more than their float rounding ({float(margin):.3g}); "
        "the evaluator may compute them out of order"
    )


def _sp_rational(f: Fraction) -> Any:
    import sympy as sp

    return sp.Rational(f.numerator, f.denominator)
