"""The spec as the prover reads it: a ``Piecewise`` condition compares what the evaluator compares.

The compiled evaluator prints each constant as its float64 (:mod:`sdab_verify.spec_compile`), so a
condition ``x > 1/10`` compares against 0.1 = 1/10 + 5.6e-18, and ``x > 2**53 + 3`` against
2**53 + 4. A proof about the exact constant says nothing about the float states in between, where
the evaluator takes the other case -- a jump, not a rounding-sized deviation the guard repairs.
Parameters and irrational constants are already doubles when the :class:`~sdab_verify.spec.Spec` is
built; a rational written in a condition is not (moving it there would change the spec as built,
and with it :attr:`~sdab_verify.spec.Spec.built_hash` of shipped specs). So the checker proves
obligations on this view: the spec's own fields and evaluators, with a condition's constant
replaced by the exact value of its double where the side's float value is then known exactly (the
side is the constant, or one rounded operation on it: ``y + 1/10``; inside longer arithmetic such
as ``-y**2/10 + 2*y`` the constant stays exact -- its double there is neither what runs nor exact,
and once proved a false obligation), and a side computed with one rounding (``x + y``,
``3*x``, ``x*y``) compared with a constant as it runs: ``fl(x + y) > 1`` is false at x = 1 - 2**-53,
y = 2**-53 + 2**-70, so the view says ``x + y > 1 + 2**-53``, and ``x*y > 0`` is false where x*y
underflows to 0 (x = y = 1e-200), so the view says ``x*y > 2**-1075``. Values of the bounds keep their exact constants
(their rounding is the rounding caveat the runtime guard repairs); exponents stay as written (z3
encodes only integer and ±1/2 powers); a constant beyond float64 is left for
:func:`sdab_verify.check.core._unrepresentable` to report.

>>> import sympy as sp
>>> x = sp.Symbol("x", real=True)
>>> conditions_as_run(sp.Piecewise((0, x > sp.Rational(1, 10)), (sp.Rational(1, 3), True)))
Piecewise((0, x > 3602879701896397/36028797018963968), (1/3, True))
"""

from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING, Any

from sympy import Function
from sympy.logic.boolalg import BooleanFunction

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

__all__ = [
    "FloatDecided",
    "FloatJump",
    "ProverSpec",
    "conditions_as_run",
    "double_of",
    "exact_as_run",
    "jumps_as_run",
    "rounded_once",
]


def double_of(number: Any) -> Any:
    """The exact rational value of the double the evaluator runs for ``number`` (``number`` itself
    when it already is one, or when it is beyond float64: reported elsewhere).

    >>> import sympy as sp
    >>> double_of(sp.Integer(2**53 + 3)), double_of(sp.Rational(1, 4))
    (9007199254740996, 1/4)
    """
    import sympy as sp

    try:
        value = float(number)
    except (OverflowError, TypeError, ValueError):
        return number
    if not math.isfinite(value) or (value == 0.0 and number != 0):
        return number
    double = sp.Rational(value)
    return number if double == number else double


def conditions_as_run(expr: Any, in_condition: bool = False, free: bool = False) -> Any:
    """``expr`` with each comparison inside a ``Piecewise`` condition read as the evaluator runs it
    (:func:`_side_as_run`, :func:`_comparison_as_run`); ``expr`` itself (the same object) when
    nothing changes.

    A constant is replaced by its double only where the evaluator's float value of the side is then
    known exactly: a side that *is* the constant, or one rounded operation on it (``y + 1/10``,
    ``y/3``). Inside longer arithmetic (``-y**2/10 + 2*y``) the float value is neither the exact one
    nor the exact value with the constant's double (0.1*100 rounds to 10 exactly, -0.1d*100 + 20 is
    below 10): such a side keeps its exact constants, the general rounding caveat.

    :param expr: a built bound (a sympy expression of the observation symbols).
    :param in_condition: whether ``expr`` is a condition (or a junction of conditions).
    :param free: wrap every comparison whose float decision is neither modelled here nor exact
        (:func:`exact_as_run` sides) in :class:`FloatDecided` -- the prover's view; the soundness
        fuzzer's ground truth reads the comparison itself.
    """
    import sympy as sp

    if expr.is_Atom:
        return expr
    if isinstance(expr, sp.Piecewise):
        pairs = [(conditions_as_run(v, free=free), conditions_as_run(c, True, free)) for v, c in expr.args]
        if all(v is a and c is b for (v, c), (a, b) in zip(pairs, expr.args)):
            return expr
        return sp.Piecewise(*pairs, evaluate=False)
    if in_condition and expr.is_Relational:
        lhs, rhs = _side_as_run(expr.lhs, free), _side_as_run(expr.rhs, free)
        rebuilt = expr if lhs is expr.lhs and rhs is expr.rhs else expr.func(lhs, rhs)
        if not rebuilt.is_Relational:
            return rebuilt
        modelled = _comparison_as_run(rebuilt)
        if free and modelled is rebuilt and not (exact_as_run(rebuilt.lhs) and exact_as_run(rebuilt.rhs)):
            return FloatDecided(rebuilt)
        return modelled
    junction = in_condition and isinstance(expr, sp.logic.boolalg.Boolean)  # And / Or / Not of conditions
    if expr.is_Pow:
        base = conditions_as_run(expr.base, free=free)
        return expr if base is expr.base else sp.Pow(base, expr.exp)
    args = [conditions_as_run(a, junction, free) for a in expr.args]
    if all(a is b for a, b in zip(args, expr.args)):
        return expr
    if isinstance(expr, (sp.Min, sp.Max)):
        return expr.func(*args, evaluate=False)  # sympy's Min/Max simplification is slow
    return expr.func(*args)


def _side_as_run(side: Any, free: bool = False) -> Any:
    """One side of a comparison as the evaluator computes it, where that is exact: a constant is its
    double; one rounded operation of an observation and a constant (or ``Abs`` of one) uses the
    constant's double (the printer emits every constant as its float); anything else keeps its
    exact constants."""
    if side.is_Rational:
        return double_of(side)
    side = conditions_as_run(side, free=free)  # a Piecewise inside the side has conditions of its own
    doubles = _one_rounding_with_doubles(side)
    return side if doubles is None else doubles


def _one_rounding_with_doubles(side: Any) -> Any:
    """``side`` with its constants as doubles if it then is :func:`rounded_once`, else None."""
    import sympy as sp

    if isinstance(side, sp.Abs):  # abs is exact: |fl(s)| = fl(|s|)
        inner = _one_rounding_with_doubles(side.args[0])
        return None if inner is None else sp.Abs(inner, evaluate=False)
    if not ((side.is_Add or side.is_Mul) and len(side.args) == 2 and any(a.is_Rational for a in side.args)):
        return None
    doubles = side.func(*[double_of(a) if a.is_Rational else a for a in side.args], evaluate=False)
    return doubles if rounded_once(doubles) else None


def rounded_once(side: Any) -> bool:
    """Is ``side`` printed as *one* rounded operation on exact doubles -- ``a + b``, ``a - b``,
    ``a*b``, ``a/b``, ``a**2``, ``1/a``, ``sqrt(a)`` of observations and double constants, a negation of one, or
    ``Abs`` of one? Its float value is then the correctly rounded exact value (IEEE 754)."""
    import sympy as sp

    def exact(a: Any) -> bool:  # an observation or a double, possibly negated (negation is exact)
        if a.is_Mul and len(a.args) == 2 and a.args[0] == -1:
            a = a.args[1]
        return a.is_Symbol or (a.is_Rational and double_of(a) == a and math.isfinite(float(a)))

    if isinstance(side, sp.Abs):
        side = side.args[0]
    if side.is_Mul and side.args[0] == -1 and len(side.args) > 2:
        side = sp.Mul(*side.args[1:], evaluate=False)
    if side.is_Add:
        return len(side.args) == 2 and all(exact(a) for a in side.args)
    if side.is_Pow:
        return side.base.is_Symbol and side.exp in (2, -1, sp.S.Half)  # IEEE sqrt is correctly rounded too
    if side.is_Mul and len(side.args) == 2:
        a, b = side.args
        divides = b.is_Pow and b.exp == -1 and exact(b.base)
        return exact(a) and (exact(b) or divides) and not (a == -1 or b == -1)
    return False


def _even(value: float) -> bool:
    """Is the last bit of the double's significand 0 (where a tie rounds to)?"""
    return struct.unpack("<q", struct.pack("<d", abs(value)))[0] & 1 == 0


def _comparison_as_run(rel: Any) -> Any:
    """``s op c`` for a side ``s`` :func:`rounded_once` and a double ``c``, as the evaluator decides it
    on ``fl(s)`` (round to nearest, ties to even), written as an exact condition on ``s``:
    ``fl(s) > c`` iff s is above the midpoint m of c and the next double up (at m when that double
    is even); so ``x*y > 0`` is ``x*y > 2**-1075`` (x = y = 1e-200 is 0 in floats) and ``x + y > 1``
    is ``x + y > 1 + 2**-53``. ``rel`` itself for any other comparison."""
    import sympy as sp

    flips = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}
    side, c, op = rel.lhs, rel.rhs, rel.rel_op
    if side.is_number:
        side, c, op = c, side, flips[op]
    if not (c.is_Rational and rounded_once(side)) or double_of(c) != c:
        return rel
    value = float(c)
    up, down = math.nextafter(value, math.inf), math.nextafter(value, -math.inf)
    if not (math.isfinite(value) and math.isfinite(up) and math.isfinite(down)):
        return rel
    above = (sp.Rational(value) + sp.Rational(up)) / 2  # fl(s) > c iff s rounds to up or beyond
    below = (sp.Rational(down) + sp.Rational(value)) / 2  # fl(s) >= c iff s rounds to c or beyond
    greater = side >= above if _even(up) else side > above
    at_least = side >= below if _even(value) else side > below
    conditions = {
        ">": lambda: greater,
        ">=": lambda: at_least,
        "<": lambda: sp.Not(at_least),
        "<=": lambda: sp.Not(greater),
        "==": lambda: sp.And(at_least, sp.Not(greater)),
        "!=": lambda: sp.Or(sp.Not(at_least), greater),
    }
    return conditions[op]()


def exact_as_run(side: Any) -> bool:
    """Is the evaluator's float value of ``side`` its exact value wherever it is defined -- no
    rounding, no overflow, no underflow? Observations and doubles are, and so are negations,
    ``Abs``, ``Min`` and ``Max`` of such, and a ``Piecewise`` whose values are such (its conditions
    are read on their own). A comparison of two such sides is decided in floats as it is exactly.

    >>> import sympy as sp
    >>> x, y = sp.symbols("x y", real=True)
    >>> exact_as_run(sp.Max(x, -y)), exact_as_run(x + y), exact_as_run(sp.Rational(1, 10))
    (True, False, False)
    """
    import sympy as sp

    if side.is_Symbol:
        return True
    if side.is_Rational:
        return double_of(side) == side and math.isfinite(float(side))
    if side.is_Mul and len(side.args) == 2 and side.args[0] == -1:
        return exact_as_run(side.args[1])
    if isinstance(side, (sp.Abs, sp.Min, sp.Max)):
        return all(exact_as_run(a) for a in side.args)
    if isinstance(side, sp.Piecewise):
        return all(exact_as_run(v) for v, _ in side.args)
    return False


class FloatDecided(BooleanFunction):
    """A comparison the evaluator decides in floats where the prover has no exact model of that
    decision (``x + y + z > 1/2``: two roundings; ``x*y > z``; ``Max(x + y, z) > 1/2``;
    ``x**2 - 2*x*y + y**2 >= 0``, NaN at x = y = 1e200). Its truth value is *free*: a proof must
    hold whichever way the evaluator decides it -- the same way wherever the same comparison occurs
    at one state (the compiled code computes it the same way each time). It never evaluates to True
    or False, also when its comparison does (sympy deciding it exactly says nothing about floats).
    The argument keeps the comparison, so its sides' definedness is still proved (``well-defined``)
    and the syntactic checks still read them.

    >>> import sympy as sp
    >>> x, y, z = sp.symbols("x y z", real=True)
    >>> conditions_as_run(sp.Piecewise((0, x + y + z > 1), (1, True)), free=True)
    Piecewise((0, FloatDecided(x + y + z > 1)), (1, True))
    """

    nargs = 1

    @classmethod
    def eval(cls, arg: Any) -> None:
        return None


#: the functions whose value jumps (by 1, or from 0 to ±1) where the argument crosses an integer / 0
JUMPS = ("floor", "ceiling", "sign")


class FloatJump(Function):
    """``floor(u)``, ``ceiling(u)`` or ``sign(u)`` of an argument the evaluator rounds: an opaque
    value of the state that sympy never evaluates (its argument is the original node).

    The evaluator computes floor(fl(u)), which differs from floor(u) by 1 where u rounds across an
    integer (and sign(fl(u)) from sign(u) where u rounds to or off 0, or underflows). sympy decides
    such a node exactly as soon as a case split makes its argument a number: with P =
    Piecewise((x + 1/10, y > 0), ...), ``floor(10*P - 10*x)`` is floor(1) = 1 in the case y > 0,
    while 10*fl(x + 0.1) - 10*x is 0.99... at most states (floor 0) -- a spec was proved non-empty
    and is 0.9 below its a_L there. Wrapped, the node stays a function of the state: two
    occurrences of one node cancel (the evaluator computes both alike), and nothing decides it
    exactly (z3 does not encode it: such a goal is unknown). Its definedness is its argument's.

    >>> import sympy as sp
    >>> x = sp.Symbol("x", real=True)
    >>> jumps_as_run(sp.floor(x / 10) + sp.floor(x)).atoms(FloatJump)  # floor(x) runs exactly
    {FloatJump(floor(x/10))}
    """

    nargs = 1
    is_extended_real = True

    @classmethod
    def eval(cls, arg: Any) -> None:
        return None


def jumps_as_run(expr: Any) -> Any:
    """``expr`` with every jump function (:data:`JUMPS`) of an argument that is not computed exactly
    (:func:`exact_as_run`) wrapped in :class:`FloatJump`; ``expr`` itself when there is none."""
    import sympy as sp

    nodes = [n for n in sp.preorder_traversal(expr) if type(n).__name__ in JUMPS and not exact_as_run(n.args[0])]
    return expr.xreplace({n: FloatJump(n) for n in nodes}) if nodes else expr


class ProverSpec:
    """A built :class:`~sdab_verify.spec.Spec` whose ``lower`` / ``upper`` / ``anchor_exprs`` have
    their conditions' constants as run (:func:`conditions_as_run`); every other attribute -- the
    box, the relations, the compiled evaluators that confirm witnesses -- is the spec's own.

    :param spec: the built spec (:attr:`built` keeps it).
    """

    def __init__(self, spec: Spec) -> None:
        self.built = spec
        self.lower = [_as_run(e) for e in spec.lower]
        self.upper = [_as_run(e) for e in spec.upper]
        anchors = spec.anchor_exprs
        self.anchor_exprs = None if anchors is None else [_as_run(e) for e in anchors]

    def __getattr__(self, name: str) -> Any:
        if name == "built":  # not set yet (copy / pickle): no recursion
            raise AttributeError(name)
        return getattr(self.built, name)


def _as_run(expr: Any) -> Any:
    """One bound as the prover reads it: conditions as run (:func:`conditions_as_run`), jumps of
    rounded arguments opaque (:func:`jumps_as_run`)."""
    return jumps_as_run(conditions_as_run(expr, free=True))
