"""Per-spec symbolic context: symbols, the box, caches of affine forms, feasibility and proved goals."""

from __future__ import annotations

import time
from fractions import Fraction
from typing import TYPE_CHECKING, Any

from sdab_verify.check.forms import _Atom, _linear_form
from sdab_verify.check.lp import _LPSolver

if TYPE_CHECKING:
    from sdab_verify.spec import Spec


def budget_clock() -> float:
    """The clock of the per-obligation time budget: CPU seconds of this process. A verdict must not
    depend on the machine's load -- with wall-clock seconds, the shipped pendulum-stabilize non-empty[0]
    turned unknown on a loaded machine (2.2 CPU s in 12.4 s wall), failing a ``make demo`` run."""
    return time.process_time()


class _Context:
    """Per-spec symbolic context: symbols, the box, caches."""

    def __init__(self, spec: Spec) -> None:
        self.spec = spec
        self.symbols = tuple(spec.symbols)
        self.n = len(self.symbols)
        self.box_low = [Fraction(float(v)) for v in spec.obs_low]
        self.box_high = [Fraction(float(v)) for v in spec.obs_high]
        self._affine_cache: dict[Any, Any] = {}
        self._feasible_cache: dict[frozenset, bool | None] = {}
        self.lp = _LPSolver(self.n)
        self.stats = {"lp": 0, "z3": 0, "interval": 0}
        #: (goal, assume_defined) -> the methods that proved it (unsat does not depend on the obligation)
        self.proved_goals: dict = {}
        #: the env's (action, observation) dtypes (set by check from the environment comparison;
        #: float32 when not compared, gymnasium's Box default)
        self.dtypes = ("float32", "float32")

    def affine(self, expr: Any) -> tuple[tuple[Fraction, ...], Fraction] | None:
        if expr not in self._affine_cache:
            self._affine_cache[expr] = _linear_form(expr, self.symbols)
        return self._affine_cache[expr]

    def atom(self, expr: Any, strict: bool) -> _Atom:
        import sympy as sp

        if expr.is_polynomial(*self.symbols) and not _huge_power(expr):  # expanding u**(10**7) would hang
            expr = sp.expand(expr)
        return _Atom(expr, strict, self.affine(expr))

    # -- relations -> atoms (DNF) -----------------------------------------------------------
    def relational(self, rel: Any, negate: bool) -> list[list[_Atom]]:
        """DNF (list of conjunctions) of a relational atom or its negation."""
        d = rel.lhs - rel.rhs
        kind = type(rel).__name__
        if negate:
            kind = {
                "StrictLessThan": "GreaterThan",
                "LessThan": "StrictGreaterThan",
                "StrictGreaterThan": "LessThan",
                "GreaterThan": "StrictLessThan",
                "Equality": "Unequality",
                "Unequality": "Equality",
            }[kind]
        if kind == "StrictLessThan":
            return [[self.atom(d, True)]]
        if kind == "LessThan":
            return [[self.atom(d, False)]]
        if kind == "StrictGreaterThan":
            return [[self.atom(-d, True)]]
        if kind == "GreaterThan":
            return [[self.atom(-d, False)]]
        if kind == "Equality":
            return [[self.atom(d, False), self.atom(-d, False)]]
        return [[self.atom(d, True)], [self.atom(-d, True)]]


def _huge_power(expr: Any) -> bool:
    """Does ``expr`` hold an integer power above 64 (too large to expand or to encode)?"""
    import sympy as sp

    return any(p.exp.is_Integer and abs(int(p.exp)) > 64 for p in expr.atoms(sp.Pow))
