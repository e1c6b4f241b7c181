"""The z3 decider: nonlinear real arithmetic, independent of sympy.

Expressions are built by calling the code under test with z3 reals (z3's ``ArithRef`` has + - * /
and comparisons, so the rescaler formulas evaluate on it unchanged). A claim is proved when

    hypotheses ∧ (¬ claim ∨ some divisor in claim = 0)

is ``unsat``: the claim holds *and* is well-defined everywhere the hypotheses hold. z3 treats x / 0
as an unspecified value, so without the divisor disjunct a claim could only fail at a pole; with
it, ``unsat`` does not depend on how division by zero is interpreted.
"""
from __future__ import annotations

from typing import Any, Iterable

import numpy as np
import z3

from sdab_verify.proofs.engine import FAILED, PROVED, UNKNOWN, Outcome

TIMEOUT_MS = 20_000


class ZRho:
    """z3 reals for ρ, the variables x, x', y, and the assumptions on ρ."""

    def __init__(self) -> None:
        self.xL, self.x0, self.xU, self.yL, self.y0, self.yU = z3.Reals("x_L x_0 x_U y_L y_0 y_U")
        self.x, self.x2, self.y = z3.Reals("x x' y")

    @property
    def rho(self) -> tuple:
        return (self.xL, self.x0, self.xU, self.yL, self.y0, self.yU)

    @property
    def swapped(self) -> tuple:
        return (self.yL, self.y0, self.yU, self.xL, self.x0, self.xU)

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
    values = ", ".join(f"{d.name()}={_short(model[d])}" for d in sorted(model.decls(), key=str)
                       if d.arity() == 0)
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


class Traced:
    """A z3 real that the code under test can compute with, ``if`` on, and pass to numpy.

    Arithmetic and comparisons build z3 terms; ``bool()`` of a comparison (a Python-level branch in
    the code, e.g. ``if x_U > x_0``) is decided by z3 from ``hypotheses``: the branch taken is the
    one every admissible ρ takes, or :class:`Unresolved` is raised.
    """

    __slots__ = ("e", "hyps")

    def __init__(self, e: Any, hyps: list) -> None:
        self.e, self.hyps = e, hyps

    def _wrap(self, e: Any) -> "Traced":
        return Traced(e, self.hyps)

    @staticmethod
    def raw(v: Any) -> Any:
        return v.e if isinstance(v, (Traced, TracedBool)) else v

    def __add__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.e + self.raw(o))
    def __radd__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.raw(o) + self.e)
    def __sub__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.e - self.raw(o))
    def __rsub__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.raw(o) - self.e)
    def __mul__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.e * self.raw(o))
    def __rmul__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.raw(o) * self.e)
    def __truediv__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.e / self.raw(o))
    def __rtruediv__(self, o): return NotImplemented if isinstance(o, np.ndarray) else self._wrap(self.raw(o) / self.e)
    def __neg__(self): return self._wrap(-self.e)
    def __pos__(self): return self
    def __lt__(self, o): return NotImplemented if isinstance(o, np.ndarray) else TracedBool(self.e < self.raw(o), self.hyps)
    def __le__(self, o): return NotImplemented if isinstance(o, np.ndarray) else TracedBool(self.e <= self.raw(o), self.hyps)
    def __gt__(self, o): return NotImplemented if isinstance(o, np.ndarray) else TracedBool(self.e > self.raw(o), self.hyps)
    def __ge__(self, o): return NotImplemented if isinstance(o, np.ndarray) else TracedBool(self.e >= self.raw(o), self.hyps)
    def __eq__(self, o): return NotImplemented if isinstance(o, np.ndarray) else TracedBool(self.e == self.raw(o), self.hyps)  # type: ignore[override]
    def __ne__(self, o): return NotImplemented if isinstance(o, np.ndarray) else TracedBool(self.e != self.raw(o), self.hyps)  # type: ignore[override]
    __hash__ = object.__hash__


class TracedBool:
    """A z3 Boolean from a comparison of :class:`Traced` values (see there for ``bool()``)."""

    __slots__ = ("e", "hyps")

    def __init__(self, e: Any, hyps: list) -> None:
        self.e, self.hyps = e, hyps

    def __and__(self, o): return TracedBool(z3.And(self.e, Traced.raw(o)), self.hyps)
    def __rand__(self, o): return TracedBool(z3.And(Traced.raw(o), self.e), self.hyps)
    def __or__(self, o): return TracedBool(z3.Or(self.e, Traced.raw(o)), self.hyps)
    def __ror__(self, o): return TracedBool(z3.Or(Traced.raw(o), self.e), self.hyps)
    def __invert__(self): return TracedBool(z3.Not(self.e), self.hyps)

    def __bool__(self) -> bool:
        if prove(self.hyps, self.e, 5_000).verdict == PROVED:
            return True
        if prove(self.hyps, z3.Not(self.e), 5_000).verdict == PROVED:
            return False
        raise Unresolved(f"the code branches on {self.e}, which the assumptions do not decide")
