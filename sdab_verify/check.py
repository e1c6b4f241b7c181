"""``sdab check``: prove or refute a bound spec's obligations for *every* state of its domain.

Obligations, per action dim d (``rescale`` selects which apply):

* ``well-defined[d]`` -- a_L, a_U (and a_0 for pwl/hyp) are finite real numbers: some Piecewise
  case matches, no sqrt of a negative, no division by zero, no log of a non-positive number;
* ``non-empty[d]`` -- a_L(s) <= a_U(s);
* ``inside-action-space[d]`` -- act_low <= a_L(s) and a_U(s) <= act_high;
* ``anchor-feasible[d]`` -- pwl: a_L <= a_0 <= a_U; hyp: a_L < a_0 < a_U or a_L = a_0 = a_U
  (σ_hyp needs the anchor strictly inside; a degenerate interval at the anchor is allowed, as in
  :func:`sdab_verify.rescale.anchor_feasible`).

The non-well-defined obligations are checked where the bounds are defined (a state where a bound is
undefined is a counterexample of ``well-defined``).

Method (sound first):

1. **Falsification** first: random states, points on and one ulp beside every threshold
   (predicates, Min/Max switch points, sqrt/denominator zeros) and their pairwise corners, and a
   hypothesis search, all projected onto the spec's relations (cos²+sin² = 1) and evaluated with
   the *compiled* evaluator -- a violation found here is a real violation of the executed bounds.
   Obligations it refutes are not re-proved; the others go to the prover, which cross-checks
   (its own counterexamples must re-evaluate as real violations too).
2. **Exact decomposition** of each violation goal: Max(d_i) < 0 iff every d_i < 0, Min(d_i) < 0 iff
   some d_i < 0, a Piecewise splits into its cases (substituted everywhere), and a conjunction is
   refuted as soon as a part of it is -- the piecewise-affine part first.
3. **Region split** of piecewise-affine goals: every affine relational form is split three ways
   (< 0, = 0, > 0), which decides all relationals of that form at once and keeps strict
   predicates strict; Min / Max / Abs of affine terms split on their comparisons. Partial regions
   are pruned only with an exact proof.
4. **Affine regions**: single-variable systems are decided by exact rational interval reasoning;
   others by an LP (cvxpy/HiGHS) maximizing the slack t of "region ∧ violation" with t on every
   strict row (empty iff t* <= 0), confirmed **exactly**: the dual vector is rationalized and
   checked in ``fractions.Fraction`` (y >= 0, Mᵀy = e_t, hᵀy <= 0; or a Farkas ray Mᵀy = 0,
   hᵀy < 0 when the LP is infeasible), so no proof rests on a solver tolerance. If the certificate
   cannot be made exact, z3 (exact linear real arithmetic) decides the region instead.
5. **Nonlinear goals** (sqrt, products, division, Min/Max/Piecewise over nonlinear terms): z3's
   nonlinear real arithmetic on the polynomial form (sqrt u -> r with r >= 0, r² = u).
6. **Relations** (e.g. cos²θ + sin²θ = 1) are over-approximated by the box in the LP and interval
   steps (sound: the box contains every real state). A witness found only in the box is projected
   onto the relations and re-evaluated; if it is not a real violation, z3 re-decides the region
   *with* the relations (exact); only if z3 cannot, the verdict is ``unknown`` with the reason.

Proofs are about the exact real semantics (parameters are exact rationals, see
:mod:`sdab_verify.spec`); rounding in the compiled float evaluator is covered by the falsifier's
threshold ± 1 ulp points and, at run time, by the spec's runtime guard.

Every ``counterexample`` is a concrete state re-evaluated with the compiled evaluator; a violation
that only exists in exact arithmetic at a point no float reproduces is reported as ``unknown``.
Exit codes: 0 all proved, 1 a counterexample or unknown, 2 bad input.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Iterator, Sequence

import numpy as np

from sdab_verify.errors import SdabError

RESCALERS = ("lin", "pwl", "hyp", "clip")
VERDICTS = ("proved", "counterexample", "unknown")


# =============================================================================================
# Results
# =============================================================================================
@dataclass
class ObligationResult:
    """One obligation's verdict.

    :param name: e.g. ``non-empty[0]``.
    :param verdict: ``proved`` | ``counterexample`` | ``unknown``.
    :param method: how the verdict was reached (e.g. ``lp+exact-dual``).
    :param counterexample: the violating state and the evaluated bounds, or None.
    :param reason: why the verdict is ``unknown`` (or a note on a proof/counterexample).
    """

    name: str
    verdict: str
    method: str
    counterexample: dict | None = None
    reason: str | None = None
    regions: int = 0
    seconds: float = 0.0

    def to_json(self) -> dict:
        out = {"name": self.name, "verdict": self.verdict, "counterexample": self.counterexample,
               "method": self.method}
        if self.reason:
            out["reason"] = self.reason
        out["regions"] = self.regions
        return out


@dataclass
class CheckResult:
    """All obligations of one spec for one rescaler (or all of them)."""

    spec: str
    rescale: str
    obligations: list[ObligationResult]
    seconds: float
    content_hash: str = ""

    @property
    def exit_code(self) -> int:
        return 0 if all(o.verdict == "proved" for o in self.obligations) else 1

    @property
    def proved(self) -> bool:
        return self.exit_code == 0

    def verdict(self, name: str) -> ObligationResult:
        for o in self.obligations:
            if o.name == name:
                return o
        raise KeyError(name)

    def to_json(self) -> dict:
        """The JSON of ``sdab check --json`` (non-finite numbers as the strings "nan", "inf")."""
        return _json_safe({"spec": self.spec, "rescale": self.rescale,
                           "obligations": [o.to_json() for o in self.obligations],
                           "seconds": round(self.seconds, 4)})


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


# =============================================================================================
# Obligations
# =============================================================================================
@dataclass(frozen=True)
class _Obligation:
    kind: str          # well-defined | non-empty | inside-action-space | anchor-pwl | anchor-hyp
    dim: int
    name: str
    anchored: bool     # does this obligation involve a_0 (pwl / hyp in scope)


def _obligations(spec: Any, rescale: str | None) -> list[_Obligation]:
    methods = RESCALERS if rescale is None else (rescale,)
    anchored = any(m in ("pwl", "hyp") for m in methods)
    out: list[_Obligation] = []
    for d in range(spec.act_dim):
        out.append(_Obligation("well-defined", d, f"well-defined[{d}]", anchored))
        out.append(_Obligation("non-empty", d, f"non-empty[{d}]", False))
        out.append(_Obligation("inside-action-space", d, f"inside-action-space[{d}]", False))
        for m in ("pwl", "hyp"):
            if m in methods:
                label = "anchor-feasible" if rescale is not None else f"anchor-feasible-{m}"
                out.append(_Obligation(f"anchor-{m}", d, f"{label}[{d}]", True))
    return out


def _violated(ob: _Obligation, spec: Any, lo: np.ndarray, hi: np.ndarray,
              a0: np.ndarray | None) -> np.ndarray:
    """Float violation mask of one obligation for evaluated bounds (rows = states)."""
    d = ob.dim
    l, h = lo[:, d], hi[:, d]
    a = a0[:, d] if a0 is not None else None
    finite = np.isfinite(l) & np.isfinite(h)
    if ob.kind == "well-defined":
        bad = ~finite
        if ob.anchored and a is not None:
            bad |= ~np.isfinite(a)
        return bad
    if ob.kind == "non-empty":
        return finite & (l > h)
    if ob.kind == "inside-action-space":
        return finite & ((l < spec.act_low[d]) | (h > spec.act_high[d]))
    if a is None:
        return np.zeros(len(l), dtype=bool)
    finite &= np.isfinite(a)
    if ob.kind == "anchor-pwl":
        return finite & ~((l <= a) & (a <= h))
    return finite & ~(((l < a) & (a < h)) | ((l == a) & (a == h)))


def _violation_text(ob: _Obligation, spec: Any, l: float, h: float, a: float | None) -> str:
    d = ob.dim
    if ob.kind == "well-defined":
        return f"a_L[{d}]={l!r}, a_U[{d}]={h!r}" + (f", a0[{d}]={a!r}" if a is not None else "") + " is not finite"
    if ob.kind == "non-empty":
        return f"a_L[{d}]={l!r} > a_U[{d}]={h!r}"
    if ob.kind == "inside-action-space":
        if l < spec.act_low[d]:
            return f"a_L[{d}]={l!r} < act_low[{d}]={spec.act_low[d]!r}"
        return f"a_U[{d}]={h!r} > act_high[{d}]={spec.act_high[d]!r}"
    if l == a == h:
        return f"degenerate interval a_L[{d}]=a_U[{d}]={l!r}"
    relation = "strictly inside" if ob.kind == "anchor-hyp" else "inside"
    return f"anchor a0[{d}]={a!r} not {relation} [a_L, a_U] = [{l!r}, {h!r}]"


# =============================================================================================
# Exact affine forms and atoms
# =============================================================================================
def _frac(r: Any) -> Fraction:
    import sympy as sp

    r = sp.Rational(r)
    return Fraction(int(r.p), int(r.q))


@dataclass(frozen=True)
class _Atom:
    """``expr < 0`` (strict) or ``expr <= 0``; ``affine`` = (coeffs, const) when expr is affine."""

    expr: Any
    strict: bool
    affine: tuple[tuple[Fraction, ...], Fraction] | None

    def __str__(self) -> str:
        return f"{self.expr} {'<' if self.strict else '<='} 0"


class _Context:
    """Per-spec symbolic context: symbols, the box, caches."""

    def __init__(self, spec: Any) -> None:
        self.spec = spec
        self.symbols = tuple(spec.symbols)
        self.n = len(self.symbols)
        self.box_low = [Fraction(float(v)) for v in spec.obs_low]
        self.box_high = [Fraction(float(v)) for v in spec.obs_high]
        self._affine_cache: dict[Any, Any] = {}
        self._feasible_cache: dict[frozenset, bool | None] = {}
        self.lp = _LPSolver(self.n)
        self.stats = {"lp": 0, "z3": 0, "interval": 0}
        self.proved_goals: set = set()

    def affine(self, expr: Any) -> tuple[tuple[Fraction, ...], Fraction] | None:
        if expr not in self._affine_cache:
            self._affine_cache[expr] = _linear_form(expr, self.symbols)
        return self._affine_cache[expr]

    def atom(self, expr: Any, strict: bool) -> _Atom:
        import sympy as sp

        expr = sp.expand(expr) if expr.is_polynomial(*self.symbols) else expr
        return _Atom(expr, strict, self.affine(expr))

    # -- relations -> atoms (DNF) -----------------------------------------------------------
    def relational(self, rel: Any, negate: bool) -> list[list[_Atom]]:
        """DNF (list of conjunctions) of a relational atom or its negation."""
        d = rel.lhs - rel.rhs
        kind = type(rel).__name__
        if negate:
            kind = {"StrictLessThan": "GreaterThan", "LessThan": "StrictGreaterThan",
                    "StrictGreaterThan": "LessThan", "GreaterThan": "StrictLessThan",
                    "Equality": "Unequality", "Unequality": "Equality"}[kind]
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


def _linear_form(expr: Any, symbols: Sequence[Any]) -> tuple[tuple[Fraction, ...], Fraction] | None:
    """(coefficients, constant) of an affine expression, read off syntactically (no expansion);
    None for anything else (a product of two variables, a power, a function, Min, ...)."""
    index = {s: i for i, s in enumerate(symbols)}
    n = len(symbols)

    def walk(e: Any) -> tuple[list[Fraction], Fraction] | None:
        if e.is_Rational:
            return [Fraction(0)] * n, _frac(e)
        if e in index:
            coeffs = [Fraction(0)] * n
            coeffs[index[e]] = Fraction(1)
            return coeffs, Fraction(0)
        if e.is_Add:
            total, const = [Fraction(0)] * n, Fraction(0)
            for a in e.args:
                part = walk(a)
                if part is None:
                    return None
                total = [x + y for x, y in zip(total, part[0])]
                const += part[1]
            return total, const
        if e.is_Mul:
            scale, inner = Fraction(1), None
            for a in e.args:
                if a.is_Rational:
                    scale *= _frac(a)
                elif inner is None:
                    inner = a
                else:
                    return None
            if inner is None:
                return [Fraction(0)] * n, scale
            part = walk(inner)
            if part is None:
                return None
            return [scale * c for c in part[0]], scale * part[1]
        return None

    out = walk(expr)
    return None if out is None else (tuple(out[0]), out[1])


def _heads() -> tuple:
    import sympy as sp

    return (sp.Piecewise, sp.Min, sp.Max, sp.Abs)


# =============================================================================================
# Exact interval reasoning for single-variable atoms (a proof by itself, no solver)
# =============================================================================================
def _intervals(atoms: Sequence[_Atom], ctx: _Context) -> list[tuple[Fraction, bool, Fraction, bool]] | None:
    """Per-variable (low, low_strict, high, high_strict) implied by the single-variable affine
    atoms and the box; None when they are contradictory (an exact proof of emptiness)."""
    lo = [(b, False) for b in ctx.box_low]
    hi = [(b, False) for b in ctx.box_high]
    for atom in atoms:
        if atom.affine is None:
            continue
        coeffs, const = atom.affine
        nz = [i for i, c in enumerate(coeffs) if c != 0]
        if not nz:
            if const > 0 or (atom.strict and const == 0):
                return None
            continue
        if len(nz) > 1:
            continue
        i = nz[0]
        bound = -const / coeffs[i]
        if coeffs[i] > 0:   # x < bound (or <=)
            if bound < hi[i][0] or (bound == hi[i][0] and atom.strict):
                hi[i] = (bound, atom.strict)
        elif bound > lo[i][0] or (bound == lo[i][0] and atom.strict):
            lo[i] = (bound, atom.strict)
    out = []
    for (l, ls), (h, hs) in zip(lo, hi):
        if l > h or (l == h and (ls or hs)):
            return None
        out.append((l, ls, h, hs))
    return out


def _single_variable(atom: _Atom) -> bool:
    return atom.affine is not None and sum(1 for c in atom.affine[0] if c != 0) <= 1


def _decide_affine(atoms: Sequence[_Atom], ctx: _Context, witness: bool = True) -> tuple[str, Any]:
    """Is the conjunction of affine atoms (within the box) empty?  Exact.

    ("empty", method) | ("point", float x) | ("uncertain", reason). Single-variable systems are
    decided by exact rational interval reasoning; others by the LP with an exact certificate.
    """
    boxes = _intervals(atoms, ctx)
    if boxes is None:
        ctx.stats["interval"] += 1
        return "empty", "exact interval reasoning"
    if all(_single_variable(a) for a in atoms):
        point = [float(l) if l == h else float((l + h) / 2) for l, _, h, _ in boxes]
        return "point", np.array(point)
    return ctx.lp.solve(atoms, ctx)


# =============================================================================================
# LP with exactly checked certificates
# =============================================================================================
class _LPSolver:
    """max t s.t. a·x + [strict]·t <= -c (every atom), box, -1 <= t <= 1 -- via cvxpy/HiGHS.

    A fresh cvxpy problem per LP: these LPs are tiny and few, and cvxpy's parametrized (DPP)
    compilation costs far more than it saves here.
    """

    def __init__(self, n: int) -> None:
        self.n = n

    def system(self, atoms: Sequence[_Atom], ctx: _Context) -> tuple[list[list[Fraction]], list[Fraction]]:
        """Exact rows M z <= h (z = (x, t)), each atom row scaled to max |coefficient| = 1."""
        M: list[list[Fraction]] = []
        h: list[Fraction] = []
        for atom in atoms:
            coeffs, const = atom.affine  # type: ignore[misc]
            scale = max((abs(c) for c in coeffs), default=Fraction(0)) or Fraction(1)
            M.append([c / scale for c in coeffs] + [Fraction(1 if atom.strict else 0)])
            h.append(-const / scale)
        for i in range(self.n):
            unit = [Fraction(0)] * (self.n + 1)
            unit[i] = Fraction(1)
            M.append(unit)
            h.append(ctx.box_high[i])
            M.append([-u for u in unit])
            h.append(-ctx.box_low[i])
        t_row = [Fraction(0)] * self.n
        M.append(t_row + [Fraction(1)])
        h.append(Fraction(1))
        M.append(t_row + [Fraction(-1)])
        h.append(Fraction(1))
        return M, h

    def solve(self, atoms: Sequence[_Atom], ctx: _Context) -> tuple[str, Any]:
        """("empty", certificate kind) | ("point", x) | ("uncertain", reason)."""
        import cvxpy as cp

        M, h = self.system(atoms, ctx)
        A = np.array([[float(v) for v in row] for row in M])
        b = np.array([float(v) for v in h])
        z = cp.Variable(self.n + 1)
        con = A @ z <= b
        prob = cp.Problem(cp.Maximize(z[self.n]), [con])
        status = _quiet_solve(prob)
        ctx.stats["lp"] += 1
        if status == "optimal":
            t_star = float(z.value[self.n])
            if t_star > 1e-9:
                return "point", np.array(z.value[: self.n], dtype=np.float64)
            y = np.asarray(con.dual_value, dtype=np.float64)
            if _check_bound_certificate(M, h, y, self.n):
                return "empty", "lp+exact-dual"
            return "uncertain", f"dual certificate did not verify exactly (t*={t_star:.3g})"
        if status == "infeasible":
            y = cp.Variable(len(M), nonneg=True)
            farkas = cp.Problem(cp.Minimize(0), [A.T @ y == 0, b @ y == -1])
            if _quiet_solve(farkas) == "optimal" and _check_farkas_certificate(M, h, np.asarray(y.value), self.n):
                return "empty", "lp+exact-farkas"
            return "uncertain", "Farkas certificate did not verify exactly"
        return "uncertain", f"LP status {status}"


_BANNER_SILENCED = False


def _quiet_solve(prob: Any) -> str:
    """Solve with HiGHS; its one-time banner goes to fd 1, which must stay clean for --json."""
    global _BANNER_SILENCED
    import cvxpy as cp

    try:
        if _BANNER_SILENCED:
            prob.solve(solver=cp.HIGHS)
        else:
            with _silenced_stdout():
                prob.solve(solver=cp.HIGHS)
            _BANNER_SILENCED = True
    except cp.error.SolverError:
        return "error"
    return prob.status


@contextlib.contextmanager
def _silenced_stdout() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _check_bound_certificate(M: list[list[Fraction]], h: list[Fraction], y: np.ndarray, n: int) -> bool:
    """Exact check of y >= 0, Mᵀy = e_t, hᵀy <= 0 (so t <= 0 on the whole system)."""
    target = [Fraction(0)] * n + [Fraction(1)]
    for candidate in _rational_candidates(M, y, target):
        if _verify(M, h, candidate, target, strict_objective=False):
            return True
    return False


def _check_farkas_certificate(M: list[list[Fraction]], h: list[Fraction], y: np.ndarray, n: int) -> bool:
    """Exact check of y >= 0, Mᵀy = 0, hᵀy < 0 (the system has no solution at all)."""
    target = [Fraction(0)] * (n + 1)
    for candidate in _rational_candidates(M, y, target, extra=(h, Fraction(-1))):
        if _verify(M, h, candidate, target, strict_objective=True):
            return True
    return False


def _verify(M, h, y, target, strict_objective: bool) -> bool:
    if any(v < 0 for v in y):
        return False
    cols = len(target)
    for j in range(cols):
        if sum((M[i][j] * y[i] for i in range(len(M)) if y[i]), Fraction(0)) != target[j]:
            return False
    value = sum((h[i] * y[i] for i in range(len(M)) if y[i]), Fraction(0))
    return value < 0 if strict_objective else value <= 0


def _rational_candidates(M, y: np.ndarray, target, extra=None) -> Iterator[list[Fraction]]:
    """Exact rational vectors near the float dual y: (1) the exact solution on y's support,
    (2) y rounded, with the residual absorbed by the box and t rows (which sit last in M)."""
    m = len(M)
    y = np.where(np.isfinite(y), np.maximum(y, 0.0), 0.0)
    scale = float(np.max(y)) if y.size and np.max(y) > 0 else 1.0
    support = [i for i in range(m) if y[i] > 1e-9 * scale]
    exact = _solve_on_support(M, support, target, extra)
    if exact is not None:
        yield exact
    yield _repaired(M, y, target)


def _solve_on_support(M, support: list[int], target, extra) -> list[Fraction] | None:
    """Solve Σ_{i∈S} y_i M_i = target (+ the extra equation) exactly by Gaussian elimination."""
    if not support:
        return None
    eqs = [[M[i][j] for i in support] + [target[j]] for j in range(len(target))]
    if extra is not None:
        h, rhs = extra
        eqs.append([h[i] for i in support] + [rhs])
    k = len(support)
    pivots: list[int] = []
    row = 0
    for col in range(k):
        pivot = next((r for r in range(row, len(eqs)) if eqs[r][col] != 0), None)
        if pivot is None:
            continue
        eqs[row], eqs[pivot] = eqs[pivot], eqs[row]
        p = eqs[row][col]
        eqs[row] = [v / p for v in eqs[row]]
        for r in range(len(eqs)):
            if r != row and eqs[r][col] != 0:
                f = eqs[r][col]
                eqs[r] = [a - f * b for a, b in zip(eqs[r], eqs[row])]
        pivots.append(col)
        row += 1
        if row == len(eqs):
            break
    if any(all(v == 0 for v in r[:k]) and r[k] != 0 for r in eqs):
        return None  # inconsistent
    sol = [Fraction(0)] * k  # free variables at 0 (a basic solution)
    for r, col in enumerate(pivots):
        sol[col] = eqs[r][k]
    full = [Fraction(0)] * len(M)
    for idx, i in enumerate(support):
        full[i] = sol[idx]
    return full


def _repaired(M, y: np.ndarray, target) -> list[Fraction]:
    """Round y to rationals and fix Mᵀy = target exactly with the box / t rows (last 2n+2 rows)."""
    m, cols = len(M), len(target)
    n = cols - 1
    yq = [Fraction(float(v)) for v in y]
    residual = [target[j] - sum((M[i][j] * yq[i] for i in range(m) if yq[i]), Fraction(0)) for j in range(cols)]
    box0 = m - (2 * n + 2)
    for j in range(n):
        r = residual[j]
        if r > 0:
            yq[box0 + 2 * j] += r          # row  x_j <= high_j
        elif r < 0:
            yq[box0 + 2 * j + 1] += -r     # row -x_j <= -low_j
    r = residual[n]
    if r > 0:
        yq[m - 2] += r                     # row  t <= 1
    elif r < 0:
        yq[m - 1] += -r                    # row -t <= 1
    return yq


# =============================================================================================
# z3: exact linear / nonlinear real arithmetic
# =============================================================================================
class _Z3Encoder:
    """sympy -> z3 with sqrt/division as auxiliary variables and definedness tracked per term."""

    def __init__(self, ctx: _Context) -> None:
        import z3

        self.z3 = z3
        self.ctx = ctx
        self.vars = [z3.Real(f"x{i}") for i in range(ctx.n)]
        self.side: list[Any] = []
        self.nonlinear = False
        self._count = 0
        self._cache: dict[Any, tuple[Any, Any]] = {}

    def fresh(self) -> Any:
        self._count += 1
        return self.z3.Real(f"aux{self._count}")

    def num(self, r: Any) -> Any:
        f = r if isinstance(r, Fraction) else _frac(r)
        return self.z3.RealVal(f"{f.numerator}/{f.denominator}")

    def term(self, e: Any) -> tuple[Any, Any]:
        """(z3 term, z3 bool 'defined')."""
        if e in self._cache:
            return self._cache[e]
        out = self._term(e)
        self._cache[e] = out
        return out

    def _term(self, e: Any) -> tuple[Any, Any]:
        import sympy as sp

        z3 = self.z3
        T = z3.BoolVal(True)
        if e in self.ctx.symbols:
            return self.vars[self.ctx.symbols.index(e)], T
        if e.is_Rational:
            return self.num(e), T
        if e is _UNDEF:
            return self.num(0), z3.BoolVal(False)
        if e.is_Add:
            parts = [self.term(a) for a in e.args]
            return z3.Sum([p[0] for p in parts]), z3.And([p[1] for p in parts])
        if e.is_Mul:
            parts = [self.term(a) for a in e.args]
            if sum(1 for a in e.args if not a.is_Rational) > 1:
                self.nonlinear = True
            prod = parts[0][0]
            for p in parts[1:]:
                prod = prod * p[0]
            return prod, z3.And([p[1] for p in parts])
        if e.is_Pow:
            base, bdef = self.term(e.base)
            exp = e.exp
            if exp.is_Integer and exp > 0:
                self.nonlinear = self.nonlinear or int(exp) > 1
                out = base
                for _ in range(int(exp) - 1):
                    out = out * base
                return out, bdef
            if exp.is_Integer and exp < 0:
                power, pdef = self.term(e.base ** (-exp))
                q = self.fresh()
                self.nonlinear = True
                self.side.append(z3.Implies(power != 0, q * power == 1))
                return q, z3.And(pdef, power != 0)
            if exp == sp.S.Half or exp == -sp.S.Half:
                r = self.fresh()
                self.nonlinear = True
                self.side.append(z3.Implies(base >= 0, z3.And(r >= 0, r * r == base)))
                if exp == sp.S.Half:
                    return r, z3.And(bdef, base >= 0)
                q = self.fresh()
                self.side.append(z3.Implies(base > 0, q * r == 1))
                return q, z3.And(bdef, base > 0)
            raise _Unsupported(f"power {e}")
        if isinstance(e, sp.Abs):
            a, adef = self.term(e.args[0])
            return z3.If(a >= 0, a, -a), adef
        if isinstance(e, (sp.Min, sp.Max)):
            parts = [self.term(a) for a in e.args]
            acc = parts[0][0]
            for p in parts[1:]:
                acc = z3.If(p[0] < acc, p[0], acc) if isinstance(e, sp.Min) else z3.If(p[0] > acc, p[0], acc)
            return acc, z3.And([p[1] for p in parts])
        if isinstance(e, sp.Piecewise):
            value, defined = self.num(0), z3.BoolVal(False)
            for v, c in reversed(e.args):
                vt, vdef = self.term(v)
                ct, cdef = self.boolean(c)
                value = z3.If(ct, vt, value)
                defined = z3.And(cdef, z3.If(ct, vdef, defined))
            return value, defined
        if e in (sp.oo, -sp.oo):
            return self.num(0), z3.BoolVal(False)
        raise _Unsupported(f"{type(e).__name__} ({e})")

    def boolean(self, c: Any) -> tuple[Any, Any]:
        import sympy as sp

        z3 = self.z3
        if c is sp.S.true:
            return z3.BoolVal(True), z3.BoolVal(True)
        if c is sp.S.false:
            return z3.BoolVal(False), z3.BoolVal(True)
        if isinstance(c, (sp.And, sp.Or)):
            parts = [self.boolean(a) for a in c.args]
            op = z3.And if isinstance(c, sp.And) else z3.Or
            return op([p[0] for p in parts]), z3.And([p[1] for p in parts])
        if isinstance(c, sp.Not):
            inner, idef = self.boolean(c.args[0])
            return z3.Not(inner), idef
        if c.is_Relational:
            (l, ldef), (r, rdef) = self.term(c.lhs), self.term(c.rhs)
            ops = {"StrictLessThan": l < r, "LessThan": l <= r, "StrictGreaterThan": l > r,
                   "GreaterThan": l >= r, "Equality": l == r, "Unequality": l != r}
            return ops[type(c).__name__], z3.And(ldef, rdef)
        raise _Unsupported(f"condition {c}")

    def atom(self, a: _Atom) -> tuple[Any, Any]:
        t, d = self.term(a.expr)
        return (t < 0 if a.strict else t <= 0), d


class _Unsupported(Exception):
    pass


def _z3_decide(ctx: _Context, atoms: Sequence[_Atom], *, booleans: Sequence[Any] = (),
               rels: Sequence[tuple[Any, str]] = (), relations: bool,
               defined_exprs: Sequence[Any] = (), timeout_ms: int = 10000) -> tuple[str, Any]:
    """("empty", method) | ("point", [Fraction]) | ("unknown", reason), deciding
    box ∧ atoms ∧ booleans ∧ (D op 0 for rels) ∧ [relations] ∧ every defined_expr defined."""
    try:
        import z3
    except ImportError:  # pragma: no cover - a declared dependency
        return "unknown", "z3-solver is not installed"
    ctx.stats["z3"] += 1
    enc = _Z3Encoder(ctx)
    try:
        constraints = []
        for i, v in enumerate(enc.vars):
            constraints += [v >= enc.num(ctx.box_low[i]), v <= enc.num(ctx.box_high[i])]
        for a in atoms:
            constraints += list(enc.atom(a))
        for b in booleans:
            constraints += list(enc.boolean(b))
        for D, op in rels:
            t, d = enc.term(D)
            constraints += [{"<": t < 0, "<=": t <= 0, "==": t == 0}[op], d]
        for e in defined_exprs:
            constraints.append(enc.term(e)[1])
        if relations:
            for rel in ctx.spec.relations:
                t, d = enc.term(rel)
                constraints += [t == 0, d]
    except _Unsupported as err:
        return "unknown", f"z3 encoding does not support {err}"
    nonlinear = enc.nonlinear or bool(relations and ctx.spec.relations)
    solver = z3.SolverFor("QF_NRA") if nonlinear else z3.SolverFor("QF_LRA")
    solver.set("timeout", timeout_ms)
    solver.add(*constraints, *enc.side)
    answer = solver.check()
    kind = "z3-nra" if nonlinear else "z3-lra"
    if answer == z3.unsat:
        return "empty", kind
    if answer == z3.sat:
        model = solver.model()
        return "point", [_z3_fraction(model.eval(v, model_completion=True)) for v in enc.vars]
    return "unknown", f"{kind}: {solver.reason_unknown() or 'unknown'}"


def _z3_fraction(value: Any) -> Fraction:
    if hasattr(value, "as_fraction"):
        return Fraction(value.as_fraction())
    approx = value.approx(30)
    return Fraction(approx.as_fraction())


# =============================================================================================
# Region split
# =============================================================================================
import sympy as _sp_probe  # noqa: E402  (sympy is needed for the sentinel only)

_UNDEF = _sp_probe.Symbol("__sdab_undefined__", real=True)
del _sp_probe


@dataclass
class _Region:
    atoms: tuple[_Atom, ...]
    leaves: tuple[Any, ...]      # (a_L, a_U, a_0 or None) with splittable constructs removed


def _split_cases(node: Any) -> list[tuple[Any, Any]] | None:
    """(condition, replacement) cases of a splittable node, or None if it is not splittable."""
    import sympy as sp

    if isinstance(node, sp.Piecewise):
        cases, previous = [], []
        for value, cond in node.args:
            cases.append((sp.And(*[sp.Not(p) for p in previous], cond), value))
            previous.append(cond)
            if cond is sp.S.true:
                break
        else:
            cases.append((sp.And(*[sp.Not(p) for p in previous]), _UNDEF))
        return cases
    if isinstance(node, (sp.Min, sp.Max)):
        args = node.args
        cmp = (lambda a, b: a <= b) if isinstance(node, sp.Min) else (lambda a, b: a >= b)
        return [(sp.And(*[cmp(a, b) for b in args if b is not a]), a) for a in args]
    if isinstance(node, sp.Abs):
        u = node.args[0]
        return [(u >= 0, u), (u < 0, -u)]
    return None


def _form(rel: Any, ctx: _Context) -> tuple[tuple, Fraction] | None:
    """Canonical affine form of a relational: (key, c0) with lhs - rhs = c0 * g_key, g_key's
    leading coefficient +1; None when lhs - rhs is not affine."""
    aff = ctx.affine(rel.lhs - rel.rhs)
    if aff is None:
        return None
    coeffs, const = aff
    c0 = next((c for c in coeffs if c != 0), None)
    if c0 is None:
        return None
    return tuple(c / c0 for c in coeffs) + (const / c0,), c0


def _form_expr(key: tuple, ctx: _Context) -> Any:
    import sympy as sp

    terms = [sp.Rational(c.numerator, c.denominator) * s for c, s in zip(key[:-1], ctx.symbols) if c != 0]
    const = key[-1]
    return sp.Add(*terms) + sp.Rational(const.numerator, const.denominator)


def _truth(rel: Any, sign_d: int) -> bool:
    kind = type(rel).__name__
    return {"StrictLessThan": sign_d < 0, "LessThan": sign_d <= 0, "StrictGreaterThan": sign_d > 0,
            "GreaterThan": sign_d >= 0, "Equality": sign_d == 0, "Unequality": sign_d != 0}[kind]


def _next_split(exprs: Sequence[Any], ctx: _Context) -> tuple[str, Any] | None:
    """The next case split: ("form", key) for an affine relational inside a Piecewise condition,
    or ("node", n) for a Min / Max / Abs with affine arguments."""
    import sympy as sp

    for e in exprs:
        if e is None:
            continue
        for node in sp.preorder_traversal(e):
            if isinstance(node, sp.Piecewise):
                for _, cond in node.args:
                    for rel in sp.preorder_traversal(cond):
                        if isinstance(rel, sp.core.relational.Relational):
                            form = _form(rel, ctx)
                            if form is not None:
                                return "form", form[0]
            elif isinstance(node, (sp.Min, sp.Max, sp.Abs)) and all(ctx.affine(a) is not None for a in node.args):
                return "node", node
    return None


class _RegionSplitter:
    """Splits a tuple of expressions into regions on which they are Piecewise/Min/Max-free.

    An affine relational g·x + c (any operator) is split three ways, g < 0, g = 0, g > 0, which
    decides *every* relational with the same form at once (so the regions are disjoint); Min /
    Max / Abs with affine arguments are split on the comparisons of their arguments. Partial
    regions are pruned only when proved empty exactly.
    """

    def __init__(self, ctx: _Context, budget: int = 20000) -> None:
        self.ctx = ctx
        self.budget = budget
        self.count = 0

    def feasible(self, atoms: tuple[_Atom, ...]) -> bool:
        """False only when the affine part is *proved* empty (exactly); else True (keep)."""
        key = frozenset(atoms)
        cache = self.ctx._feasible_cache
        if key not in cache:
            status, _ = _decide_affine([a for a in atoms if a.affine is not None], self.ctx, witness=False)
            cache[key] = status != "empty"
        return cache[key]

    def sat(self, cond: Any, atoms: tuple[_Atom, ...], negate: bool = False) -> Iterator[tuple[_Atom, ...]]:
        """Extensions of ``atoms`` (pruned) under which ``cond`` (or its negation) holds."""
        import sympy as sp

        if cond is sp.S.true or cond is sp.S.false:
            if (cond is sp.S.true) != negate:
                yield atoms
            return
        if isinstance(cond, sp.Not):
            yield from self.sat(cond.args[0], atoms, not negate)
            return
        if isinstance(cond, (sp.And, sp.Or)):
            if isinstance(cond, sp.And) != negate:
                yield from self._chain(list(cond.args), atoms, negate)
            else:
                for arg in cond.args:
                    yield from self.sat(arg, atoms, negate)
            return
        for conj in self.ctx.relational(cond, negate):
            extended = atoms + tuple(a for a in conj if a not in atoms)
            if self.feasible(extended):
                yield extended

    def _chain(self, conds: list, atoms: tuple[_Atom, ...], negate: bool) -> Iterator[tuple[_Atom, ...]]:
        if not conds:
            yield atoms
            return
        for extended in self.sat(conds[0], atoms, negate):
            yield from self._chain(conds[1:], extended, negate)

    def regions(self, exprs: tuple[Any, ...], atoms: tuple[_Atom, ...] = ()) -> Iterator[_Region]:
        import sympy as sp

        self.count += 1
        if self.count > self.budget:
            raise _Budget()
        exprs = tuple(None if e is None else (_UNDEF if e.has(_UNDEF, sp.nan, sp.zoo) else e) for e in exprs)
        split = _next_split(exprs, self.ctx)
        if split is None:
            yield _Region(atoms, exprs)
            return
        kind, payload = split
        if kind == "form":
            g = _form_expr(payload, self.ctx)
            rels = {rel: _form(rel, self.ctx) for e in exprs if e is not None
                    for rel in e.atoms(sp.core.relational.Relational)}
            same = {rel: f[1] for rel, f in rels.items() if f is not None and f[0] == payload}
            for sign, conj in ((-1, [(g, "<0")]), (0, [(g, "==0")]), (1, [(g, ">0")])):
                extended = atoms + tuple(a for a in _leaf_atoms(self.ctx, conj)[0] if a not in atoms)
                if not self.feasible(extended):
                    continue
                mapping = {rel: sp.true if _truth(rel, sign * (1 if c0 > 0 else -1)) else sp.false
                           for rel, c0 in same.items()}
                yield from self.regions(tuple(None if e is None else _subs(e, mapping) for e in exprs), extended)
            return
        for cond, replacement in _split_cases(payload):
            for extended in self.sat(cond, atoms):
                replaced = tuple(None if e is None else _subs(e, {payload: replacement}) for e in exprs)
                yield from self.regions(replaced, extended)


class _Budget(Exception):
    pass


# =============================================================================================
# Proving one obligation on the regions
# =============================================================================================
def _leaf_atoms(ctx: _Context, spec_expr_op: list[tuple[Any, str]]) -> list[list[_Atom]]:
    """(expr, op) with op in <0, <=0, ==0, >0, >=0 -> DNF of atoms (a single conjunction)."""
    conj: list[_Atom] = []
    for e, op in spec_expr_op:
        if op == "<0":
            conj.append(ctx.atom(e, True))
        elif op == "<=0":
            conj.append(ctx.atom(e, False))
        elif op == ">0":
            conj.append(ctx.atom(-e, True))
        elif op == ">=0":
            conj.append(ctx.atom(-e, False))
        elif op == "==0":
            conj += [ctx.atom(e, False), ctx.atom(-e, False)]
    return [conj]


def _subs(expr: Any, mapping: dict) -> Any:
    """xreplace that rebuilds Min/Max unevaluated (sympy's Min/Max simplification is quadratic
    and very slow on large arguments); everything else (Piecewise, And, ...) evaluates."""
    import sympy as sp

    if expr in mapping:
        return mapping[expr]
    if expr.is_Atom or not expr.args:
        return expr
    args = [_subs(a, mapping) for a in expr.args]
    if all(a is b for a, b in zip(args, expr.args)):
        return expr
    if isinstance(expr, (sp.Min, sp.Max)):
        return expr.func(*args, evaluate=False)
    return expr.func(*args)


def _push(D: Any, kind: Any) -> Any:
    """Rewrite D exactly so that a ``kind`` (sp.Min or sp.Max) sits on top, if one is reachable
    through + and constant factors: X + r -> X's args + r, c·X -> c·X's args (c < 0 swaps
    Min and Max). Returns D unchanged otherwise."""
    import sympy as sp

    if isinstance(D, kind):
        return D
    if D.is_Add:
        args = list(D.args)
        for i, a in enumerate(args):
            a2 = _push(a, kind)
            if isinstance(a2, kind):
                rest = sp.Add(*(args[:i] + args[i + 1:]))
                return kind(*[v + rest for v in a2.args], evaluate=False)
        return D
    if D.is_Mul and len(D.args) == 2 and D.args[0].is_Rational and D.args[0] != 0:
        c, X = D.args
        inner = kind if c > 0 else (sp.Max if kind is sp.Min else sp.Min)
        X2 = _push(X, inner)
        if isinstance(X2, inner):
            return kind(*[c * v for v in X2.args], evaluate=False)
    return D


def _top_piecewise(D: Any) -> Any:
    """A Piecewise reachable from D through + and constant factors only (or None)."""
    import sympy as sp

    if isinstance(D, sp.Piecewise):
        return D
    if D.is_Add:
        for a in D.args:
            found = _top_piecewise(a)
            if found is not None:
                return found
    if D.is_Mul and len(D.args) == 2 and D.args[0].is_Rational:
        return _top_piecewise(D.args[1])
    return None


def _is_pwa(e: Any, ctx: _Context, cache: dict) -> bool:
    """Piecewise affine: built from + , constant ·, Min, Max, Abs, Piecewise with PWA conditions."""
    import sympy as sp

    if e in cache:
        return cache[e]
    if e.is_Atom:
        ok = e.is_Symbol or e.is_Rational or e is sp.nan or e in (sp.S.true, sp.S.false)
    elif e.is_Add or isinstance(e, (sp.Min, sp.Max, sp.Abs, sp.And, sp.Or, sp.Not)):
        ok = all(_is_pwa(a, ctx, cache) for a in e.args)
    elif e.is_Mul:
        ok = sum(1 for a in e.args if not a.is_Rational) <= 1 and all(_is_pwa(a, ctx, cache) for a in e.args)
    elif isinstance(e, sp.Piecewise):
        ok = all(_is_pwa(v, ctx, cache) and _is_pwa(c, ctx, cache) for v, c in e.args)
    elif e.is_Relational:
        ok = _is_pwa(e.lhs, ctx, cache) and _is_pwa(e.rhs, ctx, cache)
    else:
        ok = False
    cache[e] = ok
    return ok


def _undefined_value(e: Any) -> bool:
    import sympy as sp

    return e is _UNDEF or e is sp.nan or e is sp.zoo or e in (sp.oo, -sp.oo)


@dataclass(frozen=True)
class _Goal:
    """Find a state with all guards true, every ``D op 0`` (op in <, <=, ==) and the context
    expressions defined -- or, when ``undefined`` is set, a state where it is undefined."""

    guards: tuple = ()
    rels: tuple = ()
    context: tuple = ()
    undefined: Any = None


def _obligation_goals(ob: _Obligation, spec: Any) -> list[_Goal]:
    """The obligation's violation as a disjunction of goals."""
    import sympy as sp

    d = ob.dim
    l, h = spec.lower[d], spec.upper[d]
    a = spec.anchor_exprs[d] if spec.anchor_exprs is not None else None
    if ob.kind == "well-defined":
        exprs = [l, h] + ([a] if (ob.anchored and a is not None) else [])
        return [_Goal(undefined=e) for e in exprs]
    if ob.kind == "non-empty":
        return [_Goal(rels=((h - l, "<"),))]
    if ob.kind == "inside-action-space":
        lo, hi = sp.Rational(float(spec.act_low[d])), sp.Rational(float(spec.act_high[d]))
        return [_Goal(rels=((l - lo, "<"),)), _Goal(rels=((hi - h, "<"),))]
    ctx_ = (l, h, a)
    if ob.kind == "anchor-pwl":
        return [_Goal(rels=((a - l, "<"),), context=ctx_), _Goal(rels=((h - a, "<"),), context=ctx_)]
    return [_Goal(rels=((a - l, "<"),), context=ctx_), _Goal(rels=((h - a, "<"),), context=ctx_),
            _Goal(rels=((l - a, "=="), (a - h, "<")), context=ctx_),
            _Goal(rels=((h - a, "=="), (l - a, "<")), context=ctx_)]


class _GoalSolver:
    """Decides goals exactly: monotone / case decomposition first (Min, Max, Piecewise on top of a
    violation split into smaller goals, exactly), then a region split + exact LP for piecewise-
    affine goals, z3 for the rest. Every witness is confirmed on the full obligation."""

    def __init__(self, ctx: _Context, spec: Any, ob: _Obligation, z3_timeout_ms: int, budget: int) -> None:
        self.ctx, self.spec, self.ob = ctx, spec, ob
        self.z3_timeout_ms, self.budget = z3_timeout_ms, budget
        self.methods: set[str] = set()
        self.unknown: list[str] = []
        self.regions = 0
        self._memo: dict[_Goal, tuple[str, Any]] = {}
        self._pwa: dict[Any, bool] = {}
        #: set once well-defined is proved for this dim: definedness side conditions are vacuous
        self.assume_defined = False
        self.time_budget = 20.0
        self.deadline = time.perf_counter() + self.time_budget

    # -- combinators --------------------------------------------------------------------------
    def any_of(self, goals: Sequence[_Goal]) -> tuple[str, Any]:
        """OR: the first confirmed counterexample; proved iff every goal is proved."""
        unknown = None
        for g in goals:
            status, info = self.solve(g)
            if status == "cex":
                return status, info
            if status == "unknown":
                unknown = unknown or info
        return ("unknown", unknown) if unknown else ("proved", None)

    def solve(self, goal: _Goal) -> tuple[str, Any]:
        if time.perf_counter() > self.deadline:
            return "unknown", f"time budget of {self.time_budget:g} s per obligation exhausted"
        key = (goal, self.assume_defined)
        if key in self.ctx.proved_goals:  # unsat does not depend on the obligation
            return "proved", None
        if goal not in self._memo:
            self._memo[goal] = self._solve(goal)
            if self._memo[goal][0] == "proved":
                self.ctx.proved_goals.add(key)
        return self._memo[goal]

    def _solve(self, goal: _Goal) -> tuple[str, Any]:
        import sympy as sp

        guards = tuple(g for g in goal.guards if g is not sp.S.true)
        if any(g is sp.S.false for g in guards):
            return "proved", None
        rels = []
        for D, op in goal.rels:
            if D.is_Rational:  # decided without a solver
                if not {"<": D < 0, "<=": D <= 0, "==": D == 0}[op]:
                    return "proved", None
                continue
            rels.append((D, op))
        context = () if self.assume_defined else goal.context
        goal = _Goal(guards, tuple(rels), context, goal.undefined)
        if goal.undefined is None and not rels:
            return self.direct(goal)
        if goal.undefined is not None:
            return self._undefined(goal)
        return self._violation(goal)

    # -- definedness --------------------------------------------------------------------------
    def _undefined(self, goal: _Goal) -> tuple[str, Any]:
        import sympy as sp

        e, guards = goal.undefined, goal.guards
        if _undefined_value(e):
            return self.direct(_Goal(guards, (), ()))
        if e.is_Atom:
            return "proved", None
        subs: list[_Goal] = []
        if isinstance(e, sp.Piecewise):
            previous: list = []
            for v, c in e.args:
                subs += [_Goal(guards + tuple(sp.Not(p) for p in previous), undefined=side)
                         for rel in c.atoms(sp.core.relational.Relational) for side in (rel.lhs, rel.rhs)
                         if not side.is_Atom]
                subs.append(_Goal(guards + tuple(sp.Not(p) for p in previous) + (c,), undefined=v))
                previous.append(c)
                if c is sp.S.true:
                    break
            else:
                subs.append(_Goal(guards + tuple(sp.Not(p) for p in previous), undefined=_UNDEF))
            return self.any_of(subs)
        subs = [_Goal(guards, undefined=a) for a in e.args if not a.is_Atom or _undefined_value(a)]
        if e.is_Pow and not (e.exp.is_Integer and e.exp > 0):
            if e.exp.is_Integer:
                subs.append(_Goal(guards, ((e.base, "=="),)))
            elif not e.exp.is_Rational or e.exp.q % 2 == 0:
                subs.append(_Goal(guards, ((e.base, "<" if e.exp > 0 else "<="),)))
        elif isinstance(e, sp.log):
            subs.append(_Goal(guards, ((e.args[0], "<="),)))
        elif isinstance(e, sp.Function) and type(e).__name__ not in ("Abs", "Min", "Max", "sign", "floor", "ceiling", "exp", "sin", "cos", "tanh", "atan"):
            return "unknown", f"definedness of {type(e).__name__} is not modelled"
        return self.any_of(subs)

    # -- violations -----------------------------------------------------------------------------
    def _violation(self, goal: _Goal) -> tuple[str, Any]:
        import sympy as sp

        exprs = self._exprs(goal)
        if all(e is None or _is_pwa(e, self.ctx, self._pwa) for e in exprs):
            result = self._by_regions(goal, exprs)  # small piecewise-affine goals: split at once
            if result is not None:
                return result
        rels = list(goal.rels)
        if len(rels) > 1:  # refute by the piecewise-affine part alone first (cheap, exact)
            pwa = tuple(r for r in rels if _is_pwa(r[0], self.ctx, self._pwa))
            if pwa and len(pwa) < len(rels):
                pwa_guards = tuple(g for g in goal.guards if _is_pwa(g, self.ctx, self._pwa))
                if self.solve(_Goal(pwa_guards, pwa, ()))[0] == "proved":
                    return "proved", None
        # 1. AND: Max(d_i) < 0 iff every d_i < 0 -- more conjuncts, no branching
        for k, ((D, op), P) in enumerate(zip(rels, [_push(D, sp.Max) for D, _ in rels])):
            if isinstance(P, sp.Max) and op != "==":
                others = rels[:k] + rels[k + 1:]
                return self.solve(_Goal(goal.guards, tuple(others + [(a, op) for a in P.args]), goal.context))
        # 2. OR over the cases of a Piecewise on top of a violation (substituted everywhere)
        for D, _ in rels:
            node = _top_piecewise(D)
            if node is not None:
                return self.any_of(self._piecewise_cases(goal, node))
        # 3. Min(d_i) = 0 iff some d_i = 0 and every d_j >= 0 (Max: every d_j <= 0)
        for k, ((D, op), P) in enumerate(zip(rels, [_push(_push(D, sp.Min), sp.Max) for D, _ in rels])):
            if isinstance(P, (sp.Min, sp.Max)) and op == "==":
                others = rels[:k] + rels[k + 1:]
                sign = -1 if isinstance(P, sp.Min) else 1
                return self.any_of([_Goal(goal.guards, tuple(others + [(a, "==")] +
                                                             [(sign * b, "<=") for b in P.args if b is not a]),
                                          goal.context) for a in P.args])
        # 4. OR: Min(d_i) < 0 iff some d_i < 0 (the other d_j must be defined)
        for k, ((D, op), P) in enumerate(zip(rels, [_push(D, sp.Min) for D, _ in rels])):
            if isinstance(P, sp.Min) and op != "==":
                others = rels[:k] + rels[k + 1:]
                return self.any_of([_Goal(goal.guards, tuple(others + [(a, op)]),
                                          goal.context + tuple(b for b in P.args if b is not a))
                                    for a in P.args])
        return self._conjunction(goal)

    def _piecewise_cases(self, goal: _Goal, node: Any) -> list[_Goal]:
        import sympy as sp

        subs, previous = [], []
        for v, c in node.args:
            guard = goal.guards + tuple(sp.Not(p) for p in previous) + (c,)
            mapping = {node: v}
            mapping.update({a: sp.true for a in (c.args if isinstance(c, sp.And) else (c,)) if a.is_Relational})
            for p in previous:
                mapping.update({a: sp.false for a in (p.args if isinstance(p, sp.Or) else (p,)) if a.is_Relational})
            previous.append(c)
            if not _undefined_value(v):
                rels = tuple((_subs(D, mapping), op) for D, op in goal.rels)
                context = tuple(e if e is None else _subs(e, mapping) for e in goal.context)
                subs.append(_Goal(guard, rels, context))
            if c is sp.S.true:
                break
        return subs

    def _conjunction(self, goal: _Goal) -> tuple[str, Any]:
        """A conjunction is refuted as soon as a part of it is (sound, exact): first each
        piecewise-affine conjunct, then all of them jointly (cheap, LP), then each other one,
        and only then the whole goal."""
        if len(goal.rels) > 1:
            pwa = [r for r in goal.rels if _is_pwa(r[0], self.ctx, self._pwa)]
            rest = sorted((r for r in goal.rels if r not in pwa), key=lambda r: _sp().count_ops(r[0]))
            pwa_guards = tuple(g for g in goal.guards if _is_pwa(g, self.ctx, self._pwa))
            parts = [(goal.guards, (r,)) for r in pwa]
            if 1 < len(pwa) < len(goal.rels):
                parts.append((pwa_guards, tuple(pwa)))  # fewer constraints: a sound relaxation
            parts += [(goal.guards, (r,)) for r in rest]
            for guards, rels in parts:
                status, _ = self.solve(_Goal(guards, rels, goal.context))
                if status == "proved":
                    return "proved", None
        return self.direct(goal)

    # -- the exact deciders -----------------------------------------------------------------------
    def _exprs(self, goal: _Goal) -> tuple:
        """(guard indicator, the rels' D, the context): what a region split has to split."""
        import sympy as sp

        G = sp.And(*goal.guards) if goal.guards else sp.S.true
        exprs = [sp.Piecewise((1, G), (0, True)) if G is not sp.S.true else sp.Integer(1)]
        return tuple(exprs + [D for D, _ in goal.rels] + list(goal.context))

    def direct(self, goal: _Goal) -> tuple[str, Any]:
        import sympy as sp

        exprs = self._exprs(goal)
        if all(e is None or _is_pwa(e, self.ctx, self._pwa) for e in exprs):
            result = self._by_regions(goal, exprs)
            if result is not None:
                return result
        G = sp.And(*goal.guards) if goal.guards else sp.S.true
        return self._by_z3(goal, G, atoms=())

    def _by_regions(self, goal: _Goal, exprs: tuple) -> tuple[str, Any] | None:
        splitter = _RegionSplitter(self.ctx, self.budget)
        regions: list[_Region] = []
        try:
            for region in splitter.regions(exprs):
                regions.append(region)
        except _Budget:
            return None  # too many regions: z3 decides the whole goal instead
        self.regions += len(regions)
        nrel = len(goal.rels)
        unknown = None
        for region in regions:
            g, *rest = region.leaves
            Ds, context = rest[:nrel], rest[nrel:]
            if g == 0 or any(e is not None and _undefined_value(e) for e in list(Ds) + list(context)):
                continue
            atoms = region.atoms
            for D, (_, op) in zip(Ds, goal.rels):
                atoms = atoms + tuple(_leaf_atoms(self.ctx, [(D, {"<": "<0", "<=": "<=0", "==": "==0"}[op])])[0])
            if g != 1 or any(a.affine is None for a in atoms):
                status, info = self._by_z3(goal, _sp().S.true, atoms, extra=[] if g == 1 else [g])
            else:
                status, info = self._affine(goal, atoms)
            if status == "cex":
                return status, info
            if status == "unknown":
                unknown = unknown or info
        return ("unknown", unknown) if unknown else ("proved", None)

    def _affine(self, goal: _Goal, atoms: tuple[_Atom, ...]) -> tuple[str, Any]:
        status, info = _decide_affine(atoms, self.ctx)
        if status == "empty":
            self.methods.add(info + (" (relations over-approximated by the box)" if self.spec.relations else ""))
            return "proved", None
        if status == "point":
            cex = _confirm(self.spec, self.ob, [info], self.ctx, keep=_atom_vars(atoms, self.ctx))
            if cex is not None:
                cex["found_by"] = "region witness (" + ("LP" if not all(_single_variable(a) for a in atoms) else "exact interval") + ")"
                return "cex", cex
        # an uncertain certificate, or a witness that is not a real state: z3 decides exactly
        return self._by_z3(goal, _sp().S.true, atoms)

    def _by_z3(self, goal: _Goal, G: Any, atoms: tuple, extra: Sequence[Any] = ()) -> tuple[str, Any]:
        import sympy as sp

        booleans = [G] if G is not sp.S.true else []
        booleans += [sp.Eq(e, 1) for e in extra]
        rels = [] if atoms else list(goal.rels)
        defined = [] if self.assume_defined else [D for D, _ in goal.rels] + [e for e in goal.context if e is not None]
        remaining_ms = int(1000 * (self.deadline - time.perf_counter()))
        if remaining_ms <= 0:
            return "unknown", f"time budget of {self.time_budget:g} s per obligation exhausted"
        status, info = _z3_decide(self.ctx, atoms, booleans=booleans, rels=rels, relations=True,
                                  defined_exprs=defined, timeout_ms=min(self.z3_timeout_ms, remaining_ms))
        if status == "empty":
            self.methods.add(info + (" (with the relations)" if self.spec.relations else ""))
            return "proved", None
        if status == "point":
            floats = np.array([float(v) for v in info])
            cex = _confirm(self.spec, self.ob, [floats], self.ctx, keep=_atom_vars(atoms, self.ctx))
            if cex is not None:
                cex["found_by"] = "z3 model"
                return "cex", cex
            point = {n: str(v) for n, v in zip(self.spec.obs_names, info)}
            return "unknown", f"exact violation at {point} is not reproduced by the floating-point evaluator"
        return "unknown", str(info)


def _sp() -> Any:
    import sympy as sp

    return sp


def _atom_vars(atoms: Sequence[_Atom], ctx: _Context) -> set[int]:
    out: set[int] = set()
    for a in atoms:
        for s in a.expr.free_symbols:
            if s in ctx.symbols:
                out.add(ctx.symbols.index(s))
    return out


# =============================================================================================
# Confirmation on real states: project onto the relations, evaluate the compiled evaluator
# =============================================================================================
class _Relations:
    """The spec's relations compiled for projection of points onto them."""

    def __init__(self, spec: Any) -> None:
        from sdab_verify.spec import _compile

        self.exprs = list(spec.relations)
        self.symbols = spec.symbols
        self.fns = [_compile([e], self.symbols, "numpy") for e in self.exprs]
        self.vars = [sorted(self.symbols.index(s) for s in e.free_symbols) for e in self.exprs]

    def value(self, k: int, X: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.fns[k](*X.T)[0], (len(X),)).astype(float)

    def residual(self, X: np.ndarray) -> np.ndarray:
        if not self.exprs:
            return np.zeros(len(X))
        with np.errstate(all="ignore"):
            return np.max(np.abs(np.stack([self.value(k, X) for k in range(len(self.exprs))])), axis=0)

    def project(self, X: np.ndarray, keep: set[int]) -> list[np.ndarray]:
        """Projections of the rows of X onto all relations: each relation moves one coordinate
        (not a kept one, and not one another relation moves); a few choices of coordinates."""
        if not self.exprs:
            return [X]
        out = []
        for choice in range(2):
            moved: list[int] = []
            for k in range(len(self.exprs)):
                free = [v for v in self.vars[k] if v not in keep and v not in moved] or \
                       [v for v in self.vars[k] if v not in moved] or self.vars[k]
                moved.append(free[-1] if choice == 0 else free[0])
            P = X.copy()
            for _ in range(2):  # Gauss-Seidel sweeps for coupled relations
                for k, v in enumerate(moved):
                    P = _newton(lambda Z, k=k: self.value(k, Z), P, v, tol=1e-12)
            out.append(P)
        return out


def _real_states(spec: Any, X: np.ndarray, keep: set[int], relations: _Relations | None = None) -> np.ndarray:
    """Rows of X (and projections of them) that are real states: in the box, relations hold."""
    relations = relations or _Relations(spec)
    candidates = [X] if not spec.relations else relations.project(X, keep)
    out = []
    for C in candidates:
        ok = np.all(np.isfinite(C), axis=1) & np.all(C >= spec.obs_low, axis=1) & np.all(C <= spec.obs_high, axis=1)
        if spec.relations:
            ok &= relations.residual(C) <= 1e-12
        out.append(C[ok])
    return np.concatenate(out) if out else np.zeros((0, spec.obs_dim))


def _confirm(spec: Any, ob: _Obligation, points: Sequence[np.ndarray], ctx: _Context | None,
             keep: set[int] = frozenset()) -> dict | None:
    """Re-evaluate candidate points (plus small snaps/projections) with the compiled evaluator."""
    X = np.atleast_2d(np.asarray(points, dtype=np.float64))
    variants = [X, _snapped(X)]
    for V in variants:
        R = _real_states(spec, np.clip(V, spec.obs_low, spec.obs_high), set(keep))
        cex = _first_violation(spec, ob, R)
        if cex is not None:
            return cex
    return None


def _snapped(X: np.ndarray) -> np.ndarray:
    """Snap coordinates to nearby short rationals (LP vertices sit on thresholds like 0.3, 0)."""
    out = X.copy()
    for idx, v in np.ndenumerate(X):
        if np.isfinite(v):
            out[idx] = float(Fraction(float(v)).limit_denominator(10**6))
    return out


def _first_violation(spec: Any, ob: _Obligation, R: np.ndarray) -> dict | None:
    if len(R) == 0:
        return None
    lo, hi = spec.evaluate_unguarded(R)
    a0 = spec.anchor_unguarded(R)
    mask = _violated(ob, spec, lo, hi, a0)
    if not mask.any():
        return None
    i = int(np.argmax(mask))
    return _counterexample(spec, ob, R[i], lo[i], hi[i], None if a0 is None else a0[i])


def _counterexample(spec: Any, ob: _Obligation, x: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    a0: np.ndarray | None) -> dict:
    d = ob.dim
    a = None if a0 is None else float(a0[d])
    return {
        "obs": {n: float(v) for n, v in zip(spec.obs_names, x)},
        "obs_vector": [float(v) for v in x],
        "a_low": [float(v) for v in lo],
        "a_high": [float(v) for v in hi],
        "anchor": None if a0 is None else [float(v) for v in a0],
        "violation": _violation_text(ob, spec, float(lo[d]), float(hi[d]), a if ob.anchored else None),
        "confirmed_by": "compiled evaluator",
        "exact": _exact_recheck(spec, ob, x),
    }


def _exact_recheck(spec: Any, ob: _Obligation, x: np.ndarray) -> str:
    """Re-evaluate the violation in exact rational arithmetic at the float state."""
    import sympy as sp

    subs = {s: sp.Rational(float(v)) for s, v in zip(spec.symbols, x)}
    d = ob.dim
    try:
        l = spec.lower[d].xreplace(subs)
        h = spec.upper[d].xreplace(subs)
        a = spec.anchor_exprs[d].xreplace(subs) if spec.anchor_exprs is not None else None
        vals = [v for v in (l, h, a) if v is not None]
        if ob.kind == "well-defined":
            ok = all(v.is_real and v.is_finite for v in vals)
            return "also violated in exact arithmetic" if not ok else "holds in exact arithmetic: a floating-point effect"
        if not all(v.is_Rational for v in vals):
            return "not decidable exactly at this point"
        L, H = _frac(l), _frac(h)
        A = _frac(a) if a is not None else None
        if ob.kind == "non-empty":
            bad = L > H
        elif ob.kind == "inside-action-space":
            bad = L < Fraction(float(spec.act_low[d])) or H > Fraction(float(spec.act_high[d]))
        elif ob.kind == "anchor-pwl":
            bad = not (L <= A <= H)
        else:
            bad = not ((L < A < H) or (L == A == H))
        return "also violated in exact arithmetic" if bad else "holds in exact arithmetic: a floating-point effect"
    except (TypeError, ValueError, AttributeError):
        return "not decidable exactly at this point"


# =============================================================================================
# Falsification (runs first, on the compiled evaluator)
# =============================================================================================
def _thresholds(spec: Any) -> list[Any]:
    """Expressions g whose zero set is a switching point: predicates, Min/Max ties, sqrt/denominator zeros."""
    from sdab_verify.spec import switching_expressions

    return switching_expressions(spec, domain_zeros=True)


def _threshold_points(spec: Any, rng: np.random.Generator, per_threshold: int = 16,
                      max_nonaffine: int = 40, max_corners: int = 6000) -> tuple[list, list, dict]:
    """Points on and one ulp beside every threshold (moving one coordinate), plus corners of
    pairs of single-variable thresholds. Returns (blocks, kept coordinates, threshold values)."""
    import sympy as sp

    blocks, keeps = [], []
    values: dict[int, set[float]] = {}
    nonaffine = 0
    for g in _thresholds(spec):
        form = _linear_form(g, spec.symbols)
        affine = form is not None
        if not affine:
            nonaffine += 1
            if nonaffine > max_nonaffine:
                continue
        syms = sorted(g.free_symbols, key=lambda s_: s_.name)
        for s in syms if len(syms) <= 3 else list(rng.choice(syms, 3, replace=False)):
            v = spec.symbols.index(s)
            base = _uniform(spec, rng, per_threshold)
            root = _affine_root(form, v, base) if affine else _solve_along(spec, g, s, v, base)
            if root is None or not np.isfinite(root).any():
                continue
            ok = np.isfinite(root)
            for shifted in (root, np.nextafter(root, -np.inf), np.nextafter(root, np.inf)):
                block = base[ok].copy()
                block[:, v] = shifted[ok]
                blocks.append(block)
                keeps.append({v})
            if len(syms) == 1:
                r = float(root[ok][0])
                values.setdefault(v, set()).update({r, float(np.nextafter(r, -np.inf)), float(np.nextafter(r, np.inf))})
    pairs = list(itertools.combinations(sorted(values), 2))
    rng.shuffle(pairs)
    budget = max_corners
    for v, w in pairs:
        combos = list(itertools.product(sorted(values[v]), sorted(values[w])))
        if budget < len(combos):
            break
        budget -= len(combos)
        block = _uniform(spec, rng, len(combos))
        block[:, v] = [c[0] for c in combos]
        block[:, w] = [c[1] for c in combos]
        blocks.append(block)
        keeps.append({v, w})
    return blocks, keeps, {v: sorted(vals) for v, vals in values.items()}


def _affine_root(form: tuple, v: int, base: np.ndarray) -> np.ndarray | None:
    """Root of the affine threshold along coordinate v for each base row."""
    coeffs = np.array([float(c) for c in form[0]])
    const = float(form[1])
    if coeffs[v] == 0:
        return None
    others = base @ coeffs - base[:, v] * coeffs[v]
    return -(const + others) / coeffs[v]


def _solve_along(spec: Any, g: Any, s: Any, v: int, base: np.ndarray) -> np.ndarray | None:
    """Roots of a nonlinear threshold g along coordinate v for each base row (secant Newton)."""
    from sdab_verify.spec import _compile

    try:
        fn = _compile([g], spec.symbols, "numpy")
    except (ValueError, TypeError):
        return None
    return _newton(lambda X: np.broadcast_to(fn(*X.T)[0], (len(X),)).astype(float), base.copy(), v)[:, v]


def _newton(f: Any, X: np.ndarray, v: int, iterations: int = 30, tol: float = 1e-9) -> np.ndarray:
    """Move coordinate v of each row of X to a zero of f (numerical derivative); NaN where not."""
    with np.errstate(all="ignore"):
        for _ in range(iterations):
            G = f(X)
            h = 1e-7 * np.maximum(1.0, np.abs(X[:, v]))
            Xh = X.copy()
            Xh[:, v] += h
            D = (f(Xh) - G) / h
            step = np.where((D != 0) & np.isfinite(G), G / np.where(D != 0, D, 1.0), 0.0)
            X[:, v] = X[:, v] - step
            if np.all(np.abs(step) <= 1e-15 * np.maximum(1.0, np.abs(X[:, v]))):
                break
        G = f(X)
    X[~(np.abs(G) < tol), v] = np.nan
    return X


def _uniform(spec: Any, rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(spec.obs_low, spec.obs_high, size=(n, spec.obs_dim))


def _falsify(spec: Any, obligations: Sequence[_Obligation], *, seed: int = 0, n_random: int = 20000,
             hypothesis_examples: int = 150) -> dict[str, dict]:
    """First counterexample per obligation from random, threshold and hypothesis states."""
    rng = np.random.default_rng(seed)
    relations = _Relations(spec)
    # base points per threshold: fewer in high dimensions, where there are many thresholds
    blocks, keeps, values = _threshold_points(spec, rng, per_threshold=max(6, min(16, 400 // spec.obs_dim)))
    found: dict[str, dict] = {}

    def scan(X: np.ndarray, keep: set[int], label: str) -> None:
        R = _real_states(spec, np.clip(X, spec.obs_low, spec.obs_high), keep, relations)
        if len(R) == 0:
            return
        lo, hi = spec.evaluate_unguarded(R)
        a0 = spec.anchor_unguarded(R)
        for ob in obligations:
            if _key(ob) in found:
                continue
            mask = _violated(ob, spec, lo, hi, a0)
            if mask.any():
                i = int(np.argmax(mask))
                cex = _counterexample(spec, ob, R[i], lo[i], hi[i], None if a0 is None else a0[i])
                cex["found_by"] = label
                found[_key(ob)] = cex

    groups: dict[frozenset, list[np.ndarray]] = {}
    related = {v for vs in relations.vars for v in vs}
    for block, keep in zip(blocks, keeps):  # one projection + evaluation per kept-coordinate set
        groups.setdefault(frozenset(keep & related), []).append(block)
    for keep, group in groups.items():
        scan(np.concatenate(group), set(keep), "threshold points")
    scan(_uniform(spec, rng, n_random), set(), "random states")
    examples = min(hypothesis_examples, max(30, 3000 // spec.obs_dim))  # hypothesis is slow per dim
    if examples and len(found) < len(obligations):
        _hypothesis_search(spec, obligations, values, examples, seed, scan)
    return found


def _hypothesis_search(spec, obligations, values, examples: int, seed: int, scan) -> None:
    """A hypothesis search over the box, biased to threshold values; violations go to ``scan``."""
    try:
        from hypothesis import HealthCheck, Phase, find, settings
        from hypothesis import strategies as st
        from hypothesis.errors import NoSuchExample
    except ImportError:  # pragma: no cover - a declared dependency
        return
    coords = []
    for i in range(spec.obs_dim):
        floats = st.floats(float(spec.obs_low[i]), float(spec.obs_high[i]), allow_nan=False)
        coords.append(st.one_of(floats, st.sampled_from(values[i])) if values.get(i) else floats)
    batch: list[list[float]] = []

    def collect(point: tuple) -> bool:
        batch.append(list(point))
        return False

    config = settings(max_examples=examples, database=None, deadline=None, phases=[Phase.generate],
                      suppress_health_check=list(HealthCheck), derandomize=True)
    with contextlib.suppress(NoSuchExample):
        find(st.tuples(*coords), collect, settings=config)
    if batch:
        scan(np.array(batch, dtype=np.float64), set(), "hypothesis search")


# =============================================================================================
# The public entry point
# =============================================================================================
def check(spec: Any, rescale: str | None = None, *, seed: int = 0, falsify: bool = True,
          z3_timeout_ms: int = 5000, region_budget: int = 2000, time_budget: float = 10.0,
          _shared: dict | None = None) -> CheckResult:
    """Prove or refute a spec's obligations for every state of its declared domain.

    :param spec: a loaded spec, a shipped name, or a path ``file.py[:NAME]``.
    :param rescale: ``lin`` | ``pwl`` | ``hyp`` | ``clip``, or None for the obligations of all four
        (anchor obligations then named ``anchor-feasible-pwl[d]`` / ``anchor-feasible-hyp[d]``).
    :param seed: seed of the falsifier (random and hypothesis states).
    :param falsify: run the falsifier first (counterexamples fast, and a cross-check of proofs).
    :param z3_timeout_ms: per-query z3 time limit; a timeout gives ``unknown``.
    :param region_budget: split nodes per piecewise-affine goal before z3 takes over the goal.
    :param time_budget: seconds per obligation; when spent, the verdict is ``unknown``.
    :param _shared: a dict reused across calls for the *same* spec (``check_all``): falsification
        and verdicts of obligations that several rescalers share are computed once.
    :returns: a :class:`CheckResult` (``exit_code`` 0 when every obligation is proved).
    :raises SdabError: unknown rescaler; :class:`SpecError` for a malformed spec.
    """
    from sdab_verify.spec import load

    if rescale is not None and rescale not in RESCALERS:
        raise SdabError(f"unknown rescaler {rescale!r}; choose one of {', '.join(RESCALERS)}")
    start = time.perf_counter()
    spec = load(spec)
    obligations = _obligations(spec, rescale)
    shared = _shared if _shared is not None else {}
    falsified: dict = shared.setdefault("falsified", {})
    if falsify:
        # with a shared cache, falsify every rescaler's obligations in one pass (one set of states)
        pool = obligations if _shared is None else list(
            {_key(ob): ob for r in RESCALERS for ob in _obligations(spec, r)}.values())
        todo = [ob for ob in pool if _key(ob) not in falsified]
        found = _falsify(spec, todo, seed=seed) if todo else {}
        falsified.update({_key(ob): found.get(_key(ob)) for ob in todo})
    ctx = shared.setdefault("ctx", _Context(spec))
    done: dict = shared.setdefault("results", {})
    results = []
    defined_dims: set[int] = set()
    for ob in obligations:  # well-defined[d] comes first: once proved, the rest may assume it
        t0 = time.perf_counter()
        if _key(ob) not in done:
            found = {_key(ob): falsified[_key(ob)]} if falsify and falsified.get(_key(ob)) else {}
            done[_key(ob)] = _check_one(spec, ob, ctx, found, z3_timeout_ms, region_budget,
                                        assume_defined=ob.dim in defined_dims, time_budget=time_budget)
        result = dataclasses.replace(done[_key(ob)], name=ob.name, seconds=time.perf_counter() - t0)
        if ob.kind == "well-defined" and result.verdict == "proved":
            defined_dims.add(ob.dim)
        elif ob.kind != "well-defined" and ob.dim not in defined_dims and result.verdict == "proved":
            result.reason = f"holds wherever the bounds are defined; see well-defined[{ob.dim}]"
        results.append(result)
    return CheckResult(spec.name, rescale or "all", results, time.perf_counter() - start, spec.content_hash)


def _key(ob: _Obligation) -> tuple:
    """Obligations are the same across rescalers when kind, dim and the anchor's role agree."""
    return ob.kind, ob.dim, ob.anchored if ob.kind == "well-defined" else None


def _check_one(spec: Any, ob: _Obligation, ctx: _Context, falsified: dict,
               z3_timeout_ms: int, budget: int, assume_defined: bool = False,
               time_budget: float = 10.0) -> ObligationResult:
    if ob.kind.startswith("anchor") and spec.anchor_exprs is None:
        return ObligationResult(ob.name, "unknown", "none",
                                reason="the spec declares no anchor; σ_pwl/σ_hyp need one per action dim")
    if _key(ob) in falsified:
        cex = falsified[_key(ob)]
        return ObligationResult(ob.name, "counterexample", f"falsification ({cex['found_by']})", cex)
    solver = _GoalSolver(ctx, spec, ob, z3_timeout_ms, budget)
    solver.assume_defined = assume_defined and ob.kind != "well-defined"
    solver.time_budget = time_budget
    solver.deadline = time.perf_counter() + time_budget
    status, info = solver.any_of(_obligation_goals(ob, spec))
    if status == "cex":
        return ObligationResult(ob.name, "counterexample", info["found_by"], info, regions=solver.regions)
    if status == "unknown":
        return ObligationResult(ob.name, "unknown", ", ".join(sorted(solver.methods)) or "none",
                                reason=str(info), regions=solver.regions)
    method = ", ".join(sorted(solver.methods)) or "exact decomposition (no case can violate; no solver needed)"
    return ObligationResult(ob.name, "proved", method, regions=solver.regions)


# =============================================================================================
# All shipped specs: report and benchmark
# =============================================================================================
def shipped_specs() -> list[str]:
    """Every shipped spec, corrected and as printed."""
    from sdab_verify.spec import names

    return names(include_as_printed=True)


def check_all(specs: Sequence[str] | None = None, rescalers: Sequence[str] = RESCALERS,
              seed: int = 0) -> list[CheckResult]:
    """Check every spec x rescaler; obligations that rescalers share are decided once per spec."""
    results = []
    for name in (specs or shipped_specs()):
        shared: dict = {}
        results += [check(name, r, seed=seed, _shared=shared) for r in rescalers]
    return results


def render_report(results: Sequence[CheckResult]) -> str:
    """Markdown: a verdict matrix spec x rescaler, then each spec's obligations and every
    counterexample / unknown with the violating state (deterministic: no timings)."""
    from sdab_verify.spec import load

    lines = ["# Verdicts of the shipped bound specs", "",
             "Generated by `sdab check --all --report reports/specs.md` -- do not edit by hand.", "",
             "Obligations per action dim d: `well-defined[d]`, `non-empty[d]` (a_L <= a_U), "
             "`inside-action-space[d]`, and for pwl / hyp `anchor-feasible[d]` (pwl: a_L <= a0 <= a_U; "
             "hyp: a_L < a0 < a_U, or a degenerate interval at a0). Proofs are exact over the reals "
             "on the declared observation box (relations such as cos²+sin² = 1 are over-approximated "
             "by the box in the LP, and used exactly by z3); every counterexample is a concrete state "
             "re-evaluated with the compiled evaluator. See `sdab check --help` and the README.", "",
             "Cells: ✅ every obligation proved · ❌ counterexample(s) · ❓ unknown.", ""]
    specs = list(dict.fromkeys(r.spec for r in results))
    rescalers = list(dict.fromkeys(r.rescale for r in results))
    by_key = {(r.spec, r.rescale): r for r in results}
    lines.append("| spec | " + " | ".join(rescalers) + " |")
    lines.append("|---|" + "---|" * len(rescalers))
    for s in specs:
        cells = [_cell(by_key[(s, rs)]) if (s, rs) in by_key else "" for rs in rescalers]
        lines.append(f"| `{s}` | " + " | ".join(cells) + " |")
    lines += ["", "Methods: *decomposition* = exact Min/Max/Piecewise case reasoning that needs no "
              "solver; *intervals* = exact rational interval reasoning on single-variable regions; "
              "*LP+dual* / *LP+Farkas* = cvxpy/HiGHS LP whose certificate is re-checked in exact "
              "rational arithmetic; *z3-lra* / *z3-nra* = z3 exact linear / nonlinear real arithmetic "
              "(with the spec's relations); *falsification* = a state found by the falsifier.", ""]
    for s in specs:
        spec = load(s)
        lines += [f"## `{s}`", "", spec.description, "",
                  f"Source `{_relative(spec.source)}`, sha256 `{spec.content_hash[:16]}…`.", "",
                  "| obligation | " + " | ".join(rescalers) + " |",
                  "|---|" + "---|" * len(rescalers)]
        names_ = list(dict.fromkeys(o.name for rs in rescalers if (s, rs) in by_key
                                    for o in by_key[(s, rs)].obligations))
        for n in names_:
            row = []
            for rs in rescalers:
                o = next((o for o in by_key[(s, rs)].obligations if o.name == n), None) if (s, rs) in by_key else None
                row.append(f"{o.verdict} ({_short(o.method)})" if o else "—")
            lines.append(f"| {n} | " + " | ".join(row) + " |")
        lines.append("")
        seen = set()
        for rs in rescalers:
            for o in (by_key[(s, rs)].obligations if (s, rs) in by_key else []):
                key = (o.name, o.verdict, json.dumps(o.counterexample, sort_keys=True), o.reason)
                if key in seen or (o.verdict == "proved" and not o.reason):
                    continue
                seen.add(key)
                if o.counterexample:
                    c = o.counterexample
                    obs = ", ".join(f"{k}={v:.6g}" for k, v in c["obs"].items())
                    lines.append(f"- **{o.name}** ({rs}): {c['violation']} at {obs} "
                                 f"(found by {c.get('found_by', o.method)}; re-evaluated by the "
                                 f"{c['confirmed_by']}; {c['exact']}).")
                else:
                    lines.append(f"- **{o.name}** ({rs}): {o.verdict} -- {o.reason}")
        lines.append("")
    return "\n".join(lines) + "\n"


def _short(method: str) -> str:
    text = method.replace("exact decomposition (no case can violate; no solver needed)", "decomposition")
    text = text.replace("exact interval reasoning", "intervals").replace("lp+exact-dual", "LP+dual")
    text = text.replace("lp+exact-farkas", "LP+Farkas").replace(" (relations over-approximated by the box)", "")
    text = text.replace(" (with the relations)", "").replace("falsification (", "falsification: ")
    return text.replace("threshold points)", "threshold points").replace("random states)", "random states") \
        .replace("hypothesis search)", "hypothesis search")


def _cell(r: CheckResult) -> str:
    counts = {v: sum(1 for o in r.obligations if o.verdict == v) for v in VERDICTS}
    if counts["counterexample"]:
        bad = [o.name for o in r.obligations if o.verdict == "counterexample"]
        return "❌ " + ", ".join(bad)
    if counts["unknown"]:
        return "❓ " + ", ".join(o.name for o in r.obligations if o.verdict == "unknown")
    return f"✅ {counts['proved']} proved"


def _relative(path: str) -> str:
    try:
        return os.path.relpath(path, os.getcwd())
    except ValueError:
        return path


def write_report(path: str, results: Sequence[CheckResult]) -> None:
    from sdab_verify.atomic import write_text_atomic

    write_text_atomic(path, render_report(results))


def bench_check() -> dict:
    """Time per shipped spec (corrected and as printed) for all obligations x all rescalers,
    measured side by side in one run, as ``sdab check --all`` runs them."""
    rows = []
    total_start = time.perf_counter()
    for name in shipped_specs():
        t0 = time.perf_counter()
        results = check_all([name])
        seconds = time.perf_counter() - t0
        rows.append({"spec": name, "seconds": round(seconds, 4),
                     "obligations": sum(len(r.obligations) for r in results),
                     "proved": sum(o.verdict == "proved" for r in results for o in r.obligations)})
    total = time.perf_counter() - total_start
    for row in rows:
        row["share_of_total"] = round(row["seconds"] / total, 4) if total else None
    return {"name": "check", "rows": rows, "total_seconds": round(total, 4), "limit_seconds": 20.0,
            "within_limit": total <= 20.0}


# =============================================================================================
# CLI
# =============================================================================================
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sdab check``."""
    parser.add_argument("spec", nargs="?", help="shipped spec name or path/to/spec.py[:NAME]")
    parser.add_argument("--rescale", choices=RESCALERS, default=None,
                        help="obligations for one rescaler (default: all four)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--all", action="store_true",
                        help="check every shipped spec (corrected and as printed) x every rescaler")
    parser.add_argument("--report", metavar="PATH", help="with --all: write the markdown report (atomically)")
    parser.add_argument("--seed", type=int, default=0, help="falsifier seed")


def run_cli(args: argparse.Namespace) -> int:
    """Run ``sdab check``; returns the exit code (0 all proved, 1 counterexample/unknown)."""
    if args.all:
        if args.spec:
            raise SdabError("give either SPEC or --all, not both")
        rescalers = (args.rescale,) if args.rescale else RESCALERS
        results = check_all(rescalers=rescalers, seed=args.seed)
        if args.report:
            write_report(args.report, results)
        if args.json:
            print(json.dumps([r.to_json() for r in results], indent=2, allow_nan=False))
        else:
            for r in results:
                _print_human(r)
            if args.report:
                print(f"report written to {args.report}")
        return max(r.exit_code for r in results)
    if not args.spec:
        raise SdabError("missing SPEC (a shipped name, path/to/spec.py[:NAME]) or --all")
    if args.report:
        raise SdabError("--report needs --all")
    result = check(args.spec, args.rescale, seed=args.seed)
    if args.json:
        print(json.dumps(result.to_json(), indent=2, allow_nan=False))
    else:
        _print_human(result)
    return result.exit_code


def _print_human(result: CheckResult) -> None:
    marks = {"proved": "proved        ", "counterexample": "COUNTEREXAMPLE", "unknown": "unknown       "}
    print(f"{result.spec} (rescale {result.rescale}): {result.seconds:.2f} s")
    for o in result.obligations:
        line = f"  {marks[o.verdict]}  {o.name:<28} {o.method}"
        if o.counterexample:
            c = o.counterexample
            obs = ", ".join(f"{k}={v:.6g}" for k, v in c["obs"].items())
            line += f"\n      at {obs}: {c['violation']} ({c['exact']})"
        elif o.reason:
            line += f"\n      reason: {o.reason}"
        print(line)
