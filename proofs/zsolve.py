"""The z3 decider: nonlinear real arithmetic, independent of sympy.

Expressions are built by calling the code under test with z3 reals (z3's ``ArithRef`` has + - * /
and comparisons, so the rescaler formulas evaluate on it unchanged). A claim is proved when

    hypotheses ∧ (¬ claim ∨ some divisor in claim = 0)

is ``unsat``: the claim holds *and* is well-defined everywhere the hypotheses hold. z3 treats x / 0
as an unspecified value, so without the divisor disjunct a claim could only fail at a pole; with
it, ``unsat`` does not depend on how division by zero is interpreted.
"""

from __future__ import annotations

import operator
from collections.abc import Iterable
from typing import Any

import numpy as np
import z3

from sdab_verify.proofs.engine import FAILED, PROVED, UNKNOWN, Outcome, RhoOrder

TIMEOUT_MS = 20_000


class ZRho(RhoOrder):
    """z3 reals for ρ, the variables x, x', y, and the assumptions on ρ."""

    def __init__(self) -> None:
        self.xL, self.x0, self.xU, self.yL, self.y0, self.yU = z3.Reals("x_L x_0 x_U y_L y_0 y_U")
        self.x, self.x2, self.y = z3.Reals("x x' y")

    def assumptions(self, anchored: bool) -> list:
        """x_L < x_0 < x_U, y_L < y_0 < y_U (σ_lin: x_L < x_U, y_L < y_U)."""
        if anchored:
            return [self.xL < self.x0, self.x0 < self.xU, self.yL < self.y0, self.y0 < self.yU]
        return [self.xL < self.xU, self.yL < self.yU]

    def within(self, var: Any, lo: Any, hi: Any) -> list:
        return [lo <= var, var <= hi]


def divisors(expr: Any) -> list:
    """Every divisor of a real division occurring in ``expr`` (deduplicated)."""
    found: list = []
    seen: set = set()
    todo = [expr]
    while todo:
        e = todo.pop()
        if not z3.is_app(e):
            continue
        if e.get_id() in seen:
            continue
        seen.add(e.get_id())
        if z3.is_div(e):
            found.append(e.arg(1))
        todo.extend(e.children())
    return found


def prove(hypotheses: Iterable, claim: Any, timeout_ms: int = TIMEOUT_MS) -> Outcome:
    """Decide ``hypotheses ⇒ claim`` (claim well-defined) over the reals."""
    hypotheses = list(hypotheses)
    divs = divisors(claim)
    solver = z3.Solver()
    solver.set("timeout", timeout_ms)
    solver.add(*hypotheses)
    solver.add(z3.Or(z3.Not(claim), *[d == 0 for d in divs]))
    result = solver.check()
    if result == z3.unsat:
        return Outcome(PROVED, f"negation unsat ({len(divs)} divisors ≠ 0)")
    if result == z3.sat:
        return Outcome(FAILED, _describe_model(solver.model(), divs))
    return Outcome(UNKNOWN, f"z3: {solver.reason_unknown()}")


def _describe_model(model: Any, divs: list) -> str:
    zero = [str(d) for d in divs if z3.is_true(model.eval(d == 0, model_completion=True))]
    values = ", ".join(f"{d.name()}={_short(model[d])}" for d in sorted(model.decls(), key=str) if d.arity() == 0)
    if zero:
        return f"undefined: divisor {zero[0]} = 0 at z3 model {values}"
    return f"counterexample (z3 model) {values}"


def _short(value: Any) -> str:
    if z3.is_rational_value(value):
        return str(value.as_fraction())
    if z3.is_algebraic_value(value):
        return value.as_decimal(6)
    return str(value)


# --------------------------------------------------------------------------------------------
# Symbolic execution of the code's numeric core with z3 values
# --------------------------------------------------------------------------------------------
class Unresolved(Exception):
    """The code branches (Python ``if``) on a condition the assumptions do not decide."""


def _op(op: Any, result: str, reflected: bool = False) -> Any:
    """A dunder method of :class:`Traced`: apply ``op`` to the z3 terms (arrays defer to numpy,
    which then applies the operation element by element)."""

    def method(self: Traced, other: Any) -> Any:
        if isinstance(other, np.ndarray):
            return NotImplemented
        a, b = (Traced.raw(other), self.e) if reflected else (self.e, Traced.raw(other))
        return (Traced if result == "value" else TracedBool)(op(a, b), self.hyps)

    return method


class Traced:
    """A z3 real that the code under test can compute with, ``if`` on, and pass to numpy.

    Arithmetic and comparisons build z3 terms; ``bool()`` of a comparison (a Python-level branch in
    the code, e.g. ``if x_U > x_0``) is decided by z3 from ``hyps``: the branch taken is the one
    every admissible ρ takes, or :class:`Unresolved` is raised.
    """

    __slots__ = ("e", "hyps")

    def __init__(self, e: Any, hyps: list) -> None:
        self.e, self.hyps = e, hyps

    @staticmethod
    def raw(v: Any) -> Any:
        """The z3 term inside a traced value (other values unchanged)."""
        return v.e if isinstance(v, (Traced, TracedBool)) else v

    __add__, __radd__ = _op(operator.add, "value"), _op(operator.add, "value", True)
    __sub__, __rsub__ = _op(operator.sub, "value"), _op(operator.sub, "value", True)
    __mul__, __rmul__ = _op(operator.mul, "value"), _op(operator.mul, "value", True)
    __truediv__, __rtruediv__ = _op(operator.truediv, "value"), _op(operator.truediv, "value", True)
    __lt__, __le__ = _op(operator.lt, "bool"), _op(operator.le, "bool")
    __gt__, __ge__ = _op(operator.gt, "bool"), _op(operator.ge, "bool")
    __eq__, __ne__ = _op(operator.eq, "bool"), _op(operator.ne, "bool")  # type: ignore[assignment]
    __hash__ = object.__hash__

    def __neg__(self) -> Traced:
        return Traced(-self.e, self.hyps)

    def __pos__(self) -> Traced:
        return self


class TracedBool:
    """A z3 Boolean from a comparison of :class:`Traced` values (see there for ``bool()``)."""

    __slots__ = ("e", "hyps")

    def __init__(self, e: Any, hyps: list) -> None:
        self.e, self.hyps = e, hyps

    def _join(self, join: Any, other: Any, reflected: bool = False) -> TracedBool:
        a, b = (Traced.raw(other), self.e) if reflected else (self.e, Traced.raw(other))
        return TracedBool(join(a, b), self.hyps)

    def __and__(self, other: Any) -> TracedBool:
        return self._join(z3.And, other)

    def __rand__(self, other: Any) -> TracedBool:
        return self._join(z3.And, other, True)

    def __or__(self, other: Any) -> TracedBool:
        return self._join(z3.Or, other)

    def __ror__(self, other: Any) -> TracedBool:
        return self._join(z3.Or, other, True)

    def __invert__(self) -> TracedBool:
        return TracedBool(z3.Not(self.e), self.hyps)

    def __bool__(self) -> bool:
        if prove(self.hyps, self.e, 5_000).verdict == PROVED:
            return True
        if prove(self.hyps, z3.Not(self.e), 5_000).verdict == PROVED:
            return False
        raise Unresolved(f"the code branches on {self.e}, which the assumptions do not decide")
