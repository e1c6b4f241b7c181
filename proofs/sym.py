"""The sympy decider: identities by polynomial expansion, signs by positive-coefficient certificates.

Nothing here calls ``simplify``. The three primitive facts a proof rests on:

1. **identity** ``lhs = rhs``: ``together(lhs - rhs)`` is one fraction N / D; N expands to the zero
   polynomial. (A rational identity then holds wherever both sides are defined.)
2. **definedness**: every denominator occurring in an expression is certified non-zero on the
   domain, by (3) or because all its factors are hypotheses ("σ_x ≠ 0").
3. **sign certificate**: after the domain's substitution into *positive* variables (gaps such as
   x_0 = x_L + d_1, interval points x = x_L + (x_U - x_L) λ / (λ + μ)), the expression is
   c · Π f_i^k_i / Π g_j^l_j where every polynomial factor has coefficients of a single sign.
   A non-zero polynomial with only positive coefficients is positive at positive arguments.
   The factorization itself is re-checked by expansion.

A claim that fails is refuted by a witness: an exact rational point in the domain where it is
false (and every denominator is non-zero).

Caveat on (2): sympy evaluates some quotients when an expression is *built* (``a / a`` becomes 1),
so a divisor can vanish from the expression before it is inspected. The z3 decider sees every
division the code performs (z3 terms are not rewritten on construction) and proves each divisor
non-zero, which is why definedness is stated as a z3 result too.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from sdab_verify.proofs.engine import FAILED, PROVED, UNKNOWN, Outcome, RhoOrder, all_of

_REAL_VALUES = (sp.Integer(0), sp.Integer(-1), sp.Rational(3, 2), sp.Integer(2))
_POSITIVE_VALUES = (sp.Integer(1), sp.Integer(2), sp.Rational(1, 3), sp.Integer(5))
_WITNESS_TRIES = 48


class Rho(RhoOrder):
    """Symbols for ρ = (x_L, x_0, x_U, y_L, y_0, y_U), the gap substitution and interval points.

    Under x_L < x_0 < x_U and y_L < y_0 < y_U every ρ is x_0 = x_L + d_1, x_U = x_0 + d_2,
    y_0 = y_L + e_1, y_U = y_0 + e_2 with d_i, e_i > 0, and conversely; the same substitution
    covers σ_lin's x_L < x_U, y_L < y_U (x_0, y_0 unused there).
    """

    def __init__(self) -> None:
        self.xL, self.x0, self.xU, self.yL, self.y0, self.yU = sp.symbols("x_L x_0 x_U y_L y_0 y_U", real=True)
        self.x, self.x2, self.y = sp.symbols("x x' y", real=True)
        self.d1, self.d2, self.e1, self.e2 = sp.symbols("d_1 d_2 e_1 e_2", positive=True)
        self.lam, self.mu = sp.symbols("lambda mu", positive=True)
        self.gaps = {
            self.x0: self.xL + self.d1,
            self.xU: self.xL + self.d1 + self.d2,
            self.y0: self.yL + self.e1,
            self.yU: self.yL + self.e1 + self.e2,
        }

    def g(self, expr: Any) -> Any:
        """``expr`` with the gap substitution applied."""
        return sp.sympify(expr).xreplace(self.gaps)

    def interior(self, lo: Any, hi: Any) -> Any:
        """A generic point strictly between lo and hi (gap terms): lo + (hi - lo) λ / (λ + μ)."""
        lo, hi = self.g(lo), self.g(hi)
        return lo + (hi - lo) * self.lam / (self.lam + self.mu)

    def on(self, var: Any, lo: Any, hi: Any, closed: tuple[bool, bool] = (True, True)) -> Domain:
        """The domain ``var`` ∈ [lo, hi] (ends included per ``closed``) with ρ gap-substituted."""
        points = [self.interior(lo, hi)]
        points += [self.g(lo)] if closed[0] else []
        points += [self.g(hi)] if closed[1] else []
        cases = [{**self.gaps, var: p} for p in points]
        ends = ("[" if closed[0] else "(") + f"{lo}, {hi}" + ("]" if closed[1] else ")")
        return Domain(cases, description=f"{var} in {ends}")

    def anywhere(self) -> Domain:
        """Only the assumptions on ρ (no variable x)."""
        return Domain([dict(self.gaps)], description="ρ")

    def union(self, *domains: Domain) -> Domain:
        return Domain([c for d in domains for c in d.cases], description=" ∪ ".join(d.description for d in domains))


@dataclass
class Domain:
    """Where a claim must hold: a list of substitutions into positive variables (all must pass),
    and, for generic statements, polynomials assumed non-zero (hypotheses)."""

    cases: list[dict] = field(default_factory=lambda: [{}])
    nonzero: tuple = ()
    description: str = ""


# --------------------------------------------------------------------------------------------
# Polynomial facts
# --------------------------------------------------------------------------------------------
def numerator(expr: Any) -> Any:
    """The expanded numerator N of ``together(expr) = N / D``."""
    num, _ = sp.fraction(sp.together(expr))
    return sp.expand(num)


def denominators(expr: Any) -> list:
    """Every base b of a b^(-k) occurring in ``expr`` (each division's divisor)."""
    found = []
    for sub in sp.preorder_traversal(sp.sympify(expr)):
        if isinstance(sub, sp.Pow) and sub.exp.is_negative and sub.base not in found:
            found.append(sub.base)
    return found


def _factor_sign(factor: Any) -> int | None:
    """+1 / -1 if the polynomial has only positive / only negative coefficients in positive
    variables; None otherwise."""
    free = sorted(factor.free_symbols, key=str)
    if not all(s.is_positive for s in free):
        return None
    coeffs = sp.Poly(factor, *free).coeffs() if free else [factor]
    if all(c > 0 for c in coeffs):
        return 1
    if all(c < 0 for c in coeffs):
        return -1
    return None


def _poly_sign(poly: Any, hypotheses: tuple = ()) -> int | None:
    """Sign of a polynomial from its checked factorization: +1 / -1 if every factor is
    sign-definite, 2 if some factors are only known non-zero (``hypotheses``), else None."""
    coeff, factors = sp.factor_list(poly)
    rebuilt = coeff * sp.Mul(*[f**k for f, k in factors])
    if sp.expand(rebuilt - poly) != 0:  # never trust the factorization unchecked
        return None
    sign, definite = (1 if coeff > 0 else -1), True
    for f, k in factors:
        s = _factor_sign(f)
        if s is None:
            if not _is_hypothesis(f, hypotheses):
                return None
            definite = False
            continue
        sign *= s**k
    return sign if definite else 2


def _is_hypothesis(factor: Any, hypotheses: tuple) -> bool:
    for h in hypotheses:
        ratio = sp.cancel(factor / h)
        if ratio.is_number and ratio != 0:
            return True
    return False


def sign_certificate(expr: Any, hypotheses: tuple = ()) -> int | None:
    """+1, -1 (sign-definite), 0 (identically zero), 2 (non-zero by hypotheses) or None."""
    num, den = sp.fraction(sp.together(expr))
    num = sp.expand(num)
    if num == 0:
        return 0
    s_num, s_den = _poly_sign(num, hypotheses), _poly_sign(sp.expand(den), hypotheses)
    if s_num is None or s_den is None:
        return None
    if 2 in (s_num, s_den):
        return 2
    return s_num * s_den


# --------------------------------------------------------------------------------------------
# Witnesses
# --------------------------------------------------------------------------------------------
def _assignments(symbols: Iterable) -> Iterable[dict]:
    symbols = sorted(set(symbols), key=str)
    pools = [_POSITIVE_VALUES if s.is_positive else _REAL_VALUES for s in symbols]
    everything = list(itertools.product(*pools)) if len(symbols) <= 4 else None
    rng = random.Random(0)
    for i in range(_WITNESS_TRIES):
        if everything is not None:
            if i >= len(everything):
                return
            values = everything[i]
        else:
            values = [rng.choice(pool) for pool in pools]
        yield dict(zip(symbols, values))


_GAP_NAMES = {"d_1", "d_2", "e_1", "e_2", "lambda", "mu"}


def find_witness(expr: Any, domain: Domain, bad: Any) -> str | None:
    """An exact rational point in ``domain`` where ``bad(value)`` and every denominator ≠ 0,
    reported in the original variables (ρ, x), not in the gap variables."""
    dens = denominators(expr)
    for case in domain.cases:
        e = sp.sympify(expr).xreplace(case)
        if not e.free_symbols and e.is_number and e.is_finite and bad(e):
            return f"every point of {domain.description or 'the domain'} (identically {e})"
        case_dens = [sp.sympify(d).xreplace(case) for d in dens]
        for values in _assignments(e.free_symbols | set().union(*(d.free_symbols for d in case_dens))):
            if any(sp.sympify(h).xreplace(values) == 0 for h in domain.nonzero):
                continue
            if any(d.xreplace(values) == 0 for d in case_dens):
                continue
            value = e.xreplace(values)
            if value.is_number and value.is_finite and bad(value):
                return f"{_original_point(case, values)} (value {value})"
    return None


def _original_point(case: dict, values: dict) -> str:
    point = {k: v for k, v in values.items() if str(k) not in _GAP_NAMES}
    unset: set = set()
    for k, v in case.items():
        point[k] = sp.sympify(v).xreplace(values)
        unset |= point[k].free_symbols
    zeros = {s: 0 for s in unset}  # symbols the value does not depend on: any value will do
    point.update(zeros)
    return ", ".join(
        f"{k}={sp.sympify(v).xreplace(zeros)}" for k, v in sorted(point.items(), key=lambda kv: str(kv[0]))
    )


# --------------------------------------------------------------------------------------------
# Claims
# --------------------------------------------------------------------------------------------
def defined(expr: Any, domain: Domain) -> Outcome:
    """Every denominator in ``expr`` is certified non-zero in every case of ``domain``."""
    for den in denominators(expr):
        for case in domain.cases:
            s = sign_certificate(sp.sympify(den).xreplace(case), domain.nonzero)
            if s == 0:
                return Outcome(FAILED, f"denominator {den} is identically 0 on {domain.description}")
            if s is None:
                return Outcome(UNKNOWN, f"cannot certify denominator {den} ≠ 0 on {domain.description}")
    return Outcome(PROVED)


def identity(lhs: Any, rhs: Any, domain: Domain, name: str = "") -> Outcome:
    """``lhs = rhs`` as rational functions, both sides defined on ``domain``."""
    diff = sp.sympify(lhs) - sp.sympify(rhs)
    num = numerator(diff)
    label = f"{name}: " if name else ""
    if num == 0:
        ok = all_of([defined(lhs, domain), defined(rhs, domain)])
        if ok.verdict != PROVED:
            return Outcome(ok.verdict, label + ok.detail)
        return Outcome(PROVED, f"{label}numerator of lhs - rhs expands to 0")
    witness = find_witness(diff, domain, lambda v: v != 0)
    if witness:
        return Outcome(FAILED, f"{label}lhs - rhs ≠ 0 at {witness}")
    return Outcome(UNKNOWN, f"{label}numerator of lhs - rhs is a non-zero polynomial; no witness found")


_RELATIONS = {
    ">0": (lambda s: s == 1, lambda v: not v > 0),
    ">=0": (lambda s: s in (0, 1), lambda v: not v >= 0),
    "<0": (lambda s: s == -1, lambda v: not v < 0),
    "!=0": (lambda s: s in (1, -1, 2), lambda v: v == 0),
}


def sign(expr: Any, relation: str, domain: Domain, name: str = "") -> Outcome:
    """``expr`` ``relation`` 0 (one of ">0", ">=0", "<0", "!=0") everywhere on ``domain``."""
    accept, violated = _RELATIONS[relation]
    label = f"{name}: " if name else ""
    ok = defined(expr, domain)
    if ok.verdict != PROVED:
        return Outcome(ok.verdict, label + ok.detail)
    for case in domain.cases:
        e = sp.sympify(expr).xreplace(case)
        s = sign_certificate(e, domain.nonzero)
        if s is not None and accept(s):
            continue
        witness = find_witness(expr, Domain([case], domain.nonzero, domain.description), violated)
        if witness:
            return Outcome(FAILED, f"{label}{relation} violated at {witness}")
        return Outcome(UNKNOWN, f"{label}no sign certificate for {relation} on {domain.description}")
    return Outcome(PROVED, f"{label}sign certificate on {domain.description}")
