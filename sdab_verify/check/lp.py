"""Exact emptiness of affine regions: rational interval reasoning, and an LP (cvxpy/HiGHS) whose dual or Farkas certificate is re-checked in ``fractions.Fraction``."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from fractions import Fraction
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.check.forms import _Atom
from sdab_verify.quiet import silenced_stdout

if TYPE_CHECKING:
    from sdab_verify.check.context import _Context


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
        if coeffs[i] > 0:  # x < bound (or <=)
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
            with silenced_stdout():
                prob.solve(solver=cp.HIGHS)
            _BANNER_SILENCED = True
    except cp.error.SolverError:
        return "error"
    return prob.status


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
            yq[box0 + 2 * j] += r  # row  x_j <= high_j
        elif r < 0:
            yq[box0 + 2 * j + 1] += -r  # row -x_j <= -low_j
    r = residual[n]
    if r > 0:
        yq[m - 2] += r  # row  t <= 1
    elif r < 0:
        yq[m - 1] += -r  # row -t <= 1
    return yq
