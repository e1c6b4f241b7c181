"""What runs, in exact arithmetic: the soundness fuzzer's ground truth for one bound at one state.

:func:`run_value` is the value the compiled numpy evaluator (:mod:`sdab_verify.spec_compile`)
computes, with every finite value exact (and each constant of a condition the double it is compared
against: ``x > 1/10`` runs as ``x > 0.1``; a comparison the prover leaves free, such as
``x + y + z > 1/2``, decided in floats at a float state): NaN and ±inf propagate as IEEE 754 and C ``pow`` make
them, a comparison with NaN is False (``!=`` True), ``Min`` / ``Max`` absorb an infinity, signed
zeros decide the sign of a division by zero. Only the constructs the printer spells specially are
modelled one by one (Add, Mul with its denominators, Pow, Min, Max, Abs, Piecewise, conditions);
another function takes sympy's value of its (extended) arguments.
"""

from __future__ import annotations

from typing import Any

__all__ = ["is_special", "run_value"]


def run_value(expr: Any, point: dict) -> Any:
    """The value the compiled (numpy) evaluator computes for ``expr`` at ``point``, in exact
    arithmetic: finite values exactly, and NaN / ±inf as IEEE 754 propagates them -- a comparison
    with NaN is False (``!=`` True), ``min(1/2, 1/0) = 1/2``, ``1/(2 + 1/0**2) = 0``, a Piecewise
    takes the first case whose condition is True. Returns a finite real sympy number, ``oo``,
    ``-oo`` or ``nan``.

    >>> import sympy as sp
    >>> x = sp.Symbol("x", real=True)
    >>> run_value(sp.Min(sp.Rational(1, 2), 1 / x), {x: 0}), run_value(1 / (2 + x**-2), {x: 0})
    (1/2, 0)
    >>> run_value(sp.Piecewise((0, sp.sqrt(x) < 2), (5, True)), {x: -1})
    5
    """
    import sympy as sp

    from sdab_verify.check.as_run import conditions_as_run

    try:  # a condition compares against the doubles of its constants (x > 1/10 runs as x > 0.1)
        return _run(conditions_as_run(expr, free=True), point)[0]
    except (TypeError, ValueError, ZeroDivisionError, AttributeError):
        return sp.nan


def is_special(v: Any) -> bool:
    """Is ``v`` (a :func:`run_value`) NaN or infinite?"""
    import sympy as sp

    return v is sp.nan or v in (sp.oo, -sp.oo)


def _num(v: Any) -> tuple:
    """A sympy number as a run value (non-real or complex infinity: NaN)."""
    import sympy as sp

    if v is sp.nan or v is sp.zoo or not v.is_number:
        return sp.nan, False
    if v in (sp.oo, -sp.oo):
        return v, False
    if v.is_extended_real is not True or v.has(sp.I):
        return sp.nan, False
    return v, False


def _sign_of(v: tuple) -> int:
    """-1 or +1 (zeros by their IEEE sign); NaN never reaches here."""
    value, neg = v
    if value == 0:
        return -1 if neg else 1
    return -1 if value < 0 else 1


def _mul(vals: list) -> tuple:
    import sympy as sp

    if any(v[0] is sp.nan for v in vals):
        return sp.nan, False
    inf = any(v[0] in (sp.oo, -sp.oo) for v in vals)
    zero = any(v[0] == 0 for v in vals)
    if inf and zero:
        return sp.nan, False
    sign = 1
    for v in vals:
        sign *= _sign_of(v)
    if inf:
        return (sp.oo if sign > 0 else -sp.oo), False
    product = sp.Mul(*[v[0] for v in vals]) if vals else sp.Integer(1)
    return product, bool(product == 0 and sign < 0)


def _div(n: tuple, d: tuple) -> tuple:
    import sympy as sp

    if n[0] is sp.nan or d[0] is sp.nan:
        return sp.nan, False
    n_inf, d_inf = n[0] in (sp.oo, -sp.oo), d[0] in (sp.oo, -sp.oo)
    sign = _sign_of(n) * _sign_of(d)
    if (n_inf and d_inf) or (n[0] == 0 and d[0] == 0):
        return sp.nan, False
    if n_inf or d[0] == 0:
        return (sp.oo if sign > 0 else -sp.oo), False
    if d_inf:
        return sp.Integer(0), sign < 0
    q = n[0] / d[0]
    return q, bool(q == 0 and sign < 0)


def _add(vals: list) -> tuple:
    import sympy as sp

    if any(v[0] is sp.nan for v in vals) or (any(v[0] == sp.oo for v in vals) and any(v[0] == -sp.oo for v in vals)):
        return sp.nan, False
    for v in vals:
        if v[0] in (sp.oo, -sp.oo):
            return v[0], False
    total = sp.Add(*[v[0] for v in vals])
    return total, bool(total == 0 and all(v[0] == 0 and v[1] for v in vals))


def _pow(base: tuple, exp: Any, point: dict) -> tuple:
    """The printer's spelling: sqrt, 1/sqrt, repeated products, 1/(...), else C ``pow``."""
    import sympy as sp

    one = (sp.Integer(1), False)
    if exp == 0:
        return one
    if exp.is_Integer:
        power = _mul([base] * abs(int(exp)))
        return power if exp > 0 else _div(one, power)
    if abs(exp) == sp.S.Half:
        b, neg = base
        if b is sp.nan or b == -sp.oo or (b != 0 and b < 0):
            root = (sp.nan, False)
        else:
            root = (b if b in (sp.oo, 0) else sp.sqrt(b)), neg
        return root if exp > 0 else _div(one, root)
    return _c_pow(base, _run(exp, point)[0])


def _c_pow(base: tuple, e: Any) -> tuple:
    """C99 ``pow`` (numpy's ``power``) on exact values: pow(1, NaN) = 1, pow(NaN, 0) = 1, a negative
    base to a non-integer power is NaN, zeros and infinities by the standard's table."""
    import sympy as sp

    b, neg = base
    if b == 1 or e == 0:
        return sp.Integer(1), False
    if b is sp.nan or e is sp.nan:
        return sp.nan, False
    odd = e.is_finite is True and e.is_integer is True and e % 2 == 1
    if b == 0:
        if e > 0:
            return sp.Integer(0), bool(odd and neg)
        return (-sp.oo if odd and neg else sp.oo), False
    if b in (sp.oo, -sp.oo):
        if e < 0:
            return sp.Integer(0), bool(odd and b < 0)
        return (-sp.oo if odd and b < 0 else sp.oo), False
    if e in (sp.oo, -sp.oo):
        if abs(b) == 1:
            return sp.Integer(1), False
        return (sp.oo, False) if (abs(b) > 1) == (e > 0) else (sp.Integer(0), False)
    if b < 0 and e.is_integer is not True:
        return sp.nan, False
    return _num(b**e)


def _extremum(vals: list, smaller: bool) -> tuple:
    """np.minimum / np.maximum folded left to right: NaN propagates, a tie returns the second."""
    import sympy as sp

    acc = vals[0]
    for v in vals[1:]:
        if acc[0] is sp.nan or v[0] is sp.nan:
            return sp.nan, False
        keep_first = bool(sp.Lt(acc[0], v[0])) if smaller else bool(sp.Gt(acc[0], v[0]))
        acc = acc if keep_first else v
    return acc


def _run(e: Any, point: dict) -> tuple:
    import sympy as sp

    if e in point:
        return point[e], False
    if e is sp.nan or e is sp.zoo:
        return sp.nan, False
    if e.is_Number or e.is_NumberSymbol or e in (sp.oo, -sp.oo):
        return _num(e)
    if isinstance(e, sp.Piecewise):
        for v, c in e.args:
            if _run_condition(c, point):
                return _run(v, point)
        return sp.nan, False  # no case matches
    if e.is_Add:
        return _add([_run(a, point) for a in e.args])
    if e.is_Mul:
        numer = [a for a in e.args if not (a.is_Pow and a.exp.is_Integer and a.exp < 0)]
        denom = [a.base ** (-a.exp) for a in e.args if a.is_Pow and a.exp.is_Integer and a.exp < 0]
        n = _mul([_run(a, point) for a in numer])
        return _div(n, _mul([_run(a, point) for a in denom])) if denom else n
    if e.is_Pow:
        return _pow(_run(e.base, point), e.exp, point)
    if isinstance(e, (sp.Min, sp.Max)):
        return _extremum([_run(a, point) for a in e.args], isinstance(e, sp.Min))
    if isinstance(e, sp.Abs):
        v = _run(e.args[0], point)
        return (sp.nan, False) if v[0] is sp.nan else (abs(v[0]), False)
    args = [_run(a, point)[0] for a in e.args]  # an elementary function: sympy's value, extended
    if any(a is sp.nan for a in args):
        return sp.nan, False
    if isinstance(e, sp.log) and args[0] == 0:
        return -sp.oo, False
    return _num(e.func(*args))


def _run_condition(c: Any, point: dict) -> bool:
    import sympy as sp

    from sdab_verify.check.as_run import FloatDecided

    if c in (sp.S.true, sp.S.false):
        return bool(c)
    if isinstance(c, FloatDecided):
        return _float_decision(c.args[0], point)
    if isinstance(c, sp.Not):
        return not _run_condition(c.args[0], point)
    if isinstance(c, sp.And):
        return all(_run_condition(a, point) for a in c.args)
    if isinstance(c, sp.Or):
        return any(_run_condition(a, point) for a in c.args)
    return _exact_condition(c, point)  # IEEE: NaN compares False, != True


#: compiled sides of the comparisons decided in floats (sympy relational -> numpy function)
_SIDES: dict = {}


def _float_decision(rel: Any, point: dict) -> bool:
    """A comparison the prover leaves free (:class:`~sdab_verify.check.as_run.FloatDecided`), as the
    evaluator decides it: both sides computed by the compiled numpy evaluator at a float state
    (every coordinate a double, as every state the evaluator sees), compared in floats (NaN
    compares False, ``!=`` True); exactly at any other point (nothing runs there)."""
    import math

    import numpy as np
    import sympy as sp

    from sdab_verify.spec_compile import compile_exprs

    if not rel.is_Relational:
        return bool(rel)
    symbols = sorted(point, key=lambda s: s.name)
    values = [sp.sympify(point[s]) for s in symbols]
    if not all(v.is_Rational and math.isfinite(float(v)) and sp.Rational(float(v)) == v for v in values):
        return _exact_condition(rel, point)
    key = (rel, tuple(symbols))
    if key not in _SIDES:
        _SIDES[key] = compile_exprs([rel.lhs, rel.rhs], symbols, "numpy")
    with np.errstate(all="ignore"):
        lhs, rhs = (float(v) for v in _SIDES[key](*[np.float64(float(v)) for v in values]))
    ops = {"<": lhs < rhs, "<=": lhs <= rhs, ">": lhs > rhs, ">=": lhs >= rhs, "==": lhs == rhs, "!=": lhs != rhs}
    return bool(ops[rel.rel_op])


def _exact_condition(rel: Any, point: dict) -> bool:
    import sympy as sp

    lhs, rhs = _run(rel.lhs, point)[0], _run(rel.rhs, point)[0]
    if lhs is sp.nan or rhs is sp.nan:
        return isinstance(rel, sp.Ne)
    return bool(rel.func(lhs, rhs))
