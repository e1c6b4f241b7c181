"""The spec as the prover reads it: every constant of a ``Piecewise`` condition is the double that runs.

The compiled evaluator prints each constant as its float64 (:mod:`sdab_verify.spec_compile`), so a
condition ``x > 1/10`` compares against 0.1 = 1/10 + 5.6e-18, and ``x > 2**53 + 3`` against
2**53 + 4. A proof about the exact constant says nothing about the float states in between, where
the evaluator takes the other case -- a jump, not a rounding-sized deviation the guard repairs.
Parameters and irrational constants are already doubles when the :class:`~sdab_verify.spec.Spec` is
built; a rational written in a condition is not (moving it there would change the spec as built,
and with it :attr:`~sdab_verify.spec.Spec.built_hash` of shipped specs). So the checker proves
obligations on this view: the spec's own fields and evaluators, with the conditions' constants
replaced by the exact values of their doubles, and a product of two observations compared with 0
compared as it runs: ``x*y > 0`` is false in floats where x*y underflows to 0 (x = y = 1e-200), so
the view says ``x*y > 2**-1075``. Values of the bounds keep their exact constants
(their rounding is the rounding caveat the runtime guard repairs); exponents stay as written (z3
encodes only integer and ±1/2 powers); a constant beyond float64 is left for
:func:`sdab_verify.check.core._unrepresentable` to report.

>>> import sympy as sp
>>> x = sp.Symbol("x", real=True)
>>> conditions_as_run(sp.Piecewise((0, x > sp.Rational(1, 10)), (sp.Rational(1, 3), True)))
Piecewise((0, x > 3602879701896397/36028797018963968), (1/3, True))
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

__all__ = ["UNDERFLOW", "ProverSpec", "conditions_as_run", "double_of", "one_rounding_product"]


def double_of(number: Any) -> Any:
    """The exact rational value of the double the evaluator runs for ``number`` (``number`` itself
    when it already is one, or when it is beyond float64: reported elsewhere).

    >>> import sympy as sp
    >>> double_of(sp.Integer(2**53 + 3)), double_of(sp.Rational(1, 4))
    (9007199254740996, 1/4)
    """
    import math

    import sympy as sp

    try:
        value = float(number)
    except (OverflowError, TypeError, ValueError):
        return number
    if not math.isfinite(value) or (value == 0.0 and number != 0):
        return number
    double = sp.Rational(value)
    return number if double == number else double


def conditions_as_run(expr: Any, in_condition: bool = False) -> Any:
    """``expr`` with every rational constant inside a ``Piecewise`` condition replaced by
    :func:`double_of` it (not in exponents); ``expr`` itself (the same object) when nothing changes.

    :param expr: a built bound (a sympy expression of the observation symbols).
    :param in_condition: whether ``expr`` lies inside a condition (constants are replaced).
    """
    import sympy as sp

    if expr.is_Atom:
        return double_of(expr) if in_condition and expr.is_Rational else expr
    if isinstance(expr, sp.Piecewise):
        pairs = [(conditions_as_run(v, in_condition), conditions_as_run(c, True)) for v, c in expr.args]
        if all(v is a and c is b for (v, c), (a, b) in zip(pairs, expr.args)):
            return expr
        return sp.Piecewise(*pairs, evaluate=False)
    if expr.is_Pow:
        base = conditions_as_run(expr.base, in_condition)
        return expr if base is expr.base else sp.Pow(base, expr.exp)
    args = [conditions_as_run(a, in_condition) for a in expr.args]
    if all(a is b for a, b in zip(args, expr.args)):
        rebuilt = expr
    elif isinstance(expr, (sp.Min, sp.Max)):
        rebuilt = expr.func(*args, evaluate=False)  # sympy's Min/Max simplification is slow
    else:
        rebuilt = expr.func(*args)
    return _underflow_as_run(rebuilt) if in_condition and rebuilt.is_Relational else rebuilt


#: half the smallest subnormal double: a product of two doubles rounds to 0 iff |p| <= this (ties to even)
UNDERFLOW = 2**-1075


def one_rounding_product(p: Any) -> bool:
    """Is ``p`` printed as one rounded product or quotient of two observations (``x*y``, ``x**2``,
    ``x/y``, ``-x*y``, or ``Abs`` of one)? Its float value is 0 exactly where ``|p| <= 2**-1075``, and
    has p's sign elsewhere (``x/y`` at y = 0 is undefined exactly: the definedness goals see it)."""
    import sympy as sp

    if isinstance(p, sp.Abs):
        p = p.args[0]
    if p.is_Mul and p.args[0] == -1:
        p = sp.Mul(*p.args[1:])
    if p.is_Pow:
        return p.base.is_Symbol and p.exp == 2
    if not (p.is_Mul and len(p.args) == 2):
        return False
    numerator, other = sorted(p.args, key=lambda a: not a.is_Symbol)
    return numerator.is_Symbol and (other.is_Symbol or (other.is_Pow and other.base.is_Symbol and other.exp == -1))


def _underflow_as_run(rel: Any) -> Any:
    """``p op 0`` for a :func:`one_rounding_product` p, as the evaluator decides it: ``x*y > 0`` is
    ``x*y > 2**-1075`` (x = y = 1e-200 is 0 in floats), ``x*y == 0`` is ``|x*y| <= 2**-1075``."""
    import sympy as sp

    flips = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}
    lhs, rhs, op = rel.lhs, rel.rhs, rel.rel_op
    if lhs == 0:
        lhs, rhs, op = rhs, lhs, flips[op]
    if rhs != 0 or not one_rounding_product(lhs):
        return rel
    tiny = sp.Rational(1, 2**1075)
    return {
        ">": lambda p: p > tiny,
        ">=": lambda p: p >= -tiny,
        "<": lambda p: p < -tiny,
        "<=": lambda p: p <= tiny,
        "==": lambda p: sp.And(p >= -tiny, p <= tiny),
        "!=": lambda p: sp.Or(p < -tiny, p > tiny),
    }[op](lhs)


class ProverSpec:
    """A built :class:`~sdab_verify.spec.Spec` whose ``lower`` / ``upper`` / ``anchor_exprs`` have
    their conditions' constants as run (:func:`conditions_as_run`); every other attribute -- the
    box, the relations, the compiled evaluators that confirm witnesses -- is the spec's own.

    :param spec: the built spec (:attr:`built` keeps it).
    """

    def __init__(self, spec: Spec) -> None:
        self.built = spec
        self.lower = [conditions_as_run(e) for e in spec.lower]
        self.upper = [conditions_as_run(e) for e in spec.upper]
        self.anchor_exprs = None if spec.anchor_exprs is None else [conditions_as_run(e) for e in spec.anchor_exprs]

    def __getattr__(self, name: str) -> Any:
        if name == "built":  # not set yet (copy / pickle): no recursion
            raise AttributeError(name)
        return getattr(self.built, name)
