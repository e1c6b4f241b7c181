"""The falsifier and the confirmation of witnesses on real states with the compiled evaluator."""

from __future__ import annotations

import contextlib
import itertools
import math
from collections.abc import Callable, Sequence
from fractions import Fraction
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.check.context import _Context
from sdab_verify.check.forms import _frac, _linear_form
from sdab_verify.check.obligations import (
    DEFAULT_ACTION_DTYPE,
    _key,
    _Obligation,
    _repaired,
    _violated,
    _violation_text,
)

if TYPE_CHECKING:
    from sdab_verify.spec import Spec


class _Relations:
    """The spec's relations compiled for projection of points onto them."""

    def __init__(self, spec: Spec) -> None:
        from sdab_verify.spec_compile import compile_exprs as _compile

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
                free = (
                    [v for v in self.vars[k] if v not in keep and v not in moved]
                    or [v for v in self.vars[k] if v not in moved]
                    or self.vars[k]
                )
                moved.append(free[-1] if choice == 0 else free[0])
            P = X.copy()
            for _ in range(2):  # Gauss-Seidel sweeps for coupled relations
                for k, v in enumerate(moved):
                    P = _newton(lambda Z, k=k: self.value(k, Z), P, v, tol=1e-12)
            out.append(P)
        return out


def _real_states(spec: Spec, X: np.ndarray, keep: set[int], relations: _Relations | None = None) -> np.ndarray:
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


def _confirm(
    spec: Spec, ob: _Obligation, points: Sequence[np.ndarray], ctx: _Context | None, keep: set[int] = frozenset()
) -> dict | None:
    """Re-evaluate candidate points (plus small snaps/projections) with the compiled evaluator."""
    X = np.atleast_2d(np.asarray(points, dtype=np.float64))
    variants = [X, _snapped(X)]
    dtypes = getattr(ctx, "dtypes", (DEFAULT_ACTION_DTYPE, DEFAULT_ACTION_DTYPE))
    for V in variants:
        R = _real_states(spec, np.clip(V, spec.obs_low, spec.obs_high), set(keep))
        cex = _first_violation(spec, ob, R, dtypes)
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


def _first_violation(spec: Spec, ob: _Obligation, R: np.ndarray, dtypes: tuple[str, str]) -> dict | None:
    if len(R) == 0:
        return None
    lo, hi = spec.evaluate_unguarded(R)
    a0 = spec.anchor_unguarded(R)
    i = _first_counterexample_row(spec, ob, R, lo, hi, a0, dtypes)
    if i is None:
        return None
    return _counterexample(spec, ob, R[i], lo[i], hi[i], None if a0 is None else a0[i], dtypes[0])


#: violations the runtime guard repairs that are re-checked in exact arithmetic, per block of states
MAX_EXACT_RECHECKS = 16


def _first_counterexample_row(
    spec: Spec,
    ob: _Obligation,
    R: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    a0: np.ndarray | None,
    dtypes: tuple[str, str],
) -> int | None:
    """The first row of R that is a counterexample of ``ob``: a float violation that what runs does
    not survive, or one the runtime guard repairs (:func:`~sdab_verify.check.obligations._repaired`:
    rounding-sized, the repaired interval takes an action) where the obligation fails exactly too."""
    mask = _violated(ob, spec, lo, hi, a0, R, dtypes)
    if not mask.any():
        return None
    repaired = mask & _repaired(ob, spec, lo, hi, R, dtypes)
    rechecks = 0
    for i in np.flatnonzero(mask):
        if not repaired[i]:
            return int(i)
        if rechecks < MAX_EXACT_RECHECKS:
            rechecks += 1
            if _exact_recheck(spec, ob, R[i]) == EXACTLY_VIOLATED:
                return int(i)
    return None


def _counterexample(
    spec: Spec,
    ob: _Obligation,
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    a0: np.ndarray | None,
    dtype: str = DEFAULT_ACTION_DTYPE,
) -> dict:
    d = ob.dim
    a = None if a0 is None else float(a0[d])
    return {
        "obs": {n: float(v) for n, v in zip(spec.obs_names, x)},
        "obs_vector": [float(v) for v in x],
        "a_low": [float(v) for v in lo],
        "a_high": [float(v) for v in hi],
        "anchor": None if a0 is None else [float(v) for v in a0],
        "violation": _violation_text(ob, spec, float(lo[d]), float(hi[d]), a if ob.anchored else None, dtype),
        "confirmed_by": "compiled evaluator",
        "exact": _exact_recheck(spec, ob, x),
    }


#: the label of a counterexample that is a violation in exact arithmetic too
EXACTLY_VIOLATED = "also violated in exact arithmetic"


def _exact_recheck(spec: Spec, ob: _Obligation, x: np.ndarray) -> str:
    """Re-evaluate the violation in exact rational arithmetic at the float state (a label).

    Rational arithmetic only (:func:`_rational`): sympy's own evaluation at a point could take
    unbounded time (``log(Max(x, x**2))`` at a negative x ran into complex ``as_real_imag`` for
    minutes, outside every time budget), so anything not rational there is "not decidable"."""
    spec = getattr(spec, "built", spec)  # the label is about the spec as written, not the prover's view
    point = {s: Fraction(float(v)) for s, v in zip(spec.symbols, x)}
    d = ob.dim
    try:
        exprs = [spec.lower[d], spec.upper[d]] + ([spec.anchor_exprs[d]] if spec.anchor_exprs is not None else [])
        vals = [_rational(e, point) for e in exprs]
    except _NotRational:
        return "not decidable exactly at this point"
    if ob.kind == "well-defined":
        ok = all(v is not None for v in vals)
        return EXACTLY_VIOLATED if not ok else "holds in exact arithmetic: a floating-point effect"
    if any(v is None for v in vals):
        return "not decidable exactly at this point"
    L, H = vals[0], vals[1]
    A = vals[2] if len(vals) > 2 else None
    if ob.kind == "non-empty":
        bad = L > H
    elif ob.kind == "inside-action-space":
        bad = L < Fraction(float(spec.act_low[d])) or H > Fraction(float(spec.act_high[d]))
    elif ob.kind == "anchor-pwl":
        bad = not (L <= A <= H)
    else:
        bad = not ((L < A < H) or (L == A == H))
    return EXACTLY_VIOLATED if bad else "holds in exact arithmetic: a floating-point effect"


#: the exact recheck gives up ("not decidable") on a power whose result would exceed this many bits
MAX_EXACT_BITS = 1 << 20


class _NotRational(Exception):
    """The exact value is not a rational number (or not cheaply known)."""


def _rational(e: Any, point: dict) -> Fraction | None:
    """The exact value of ``e`` at a rational point as a Fraction; None where it is undefined (a
    division by zero, a root or log of a negative, no Piecewise case); :class:`_NotRational` when
    it is irrational or not modelled (sqrt 2, exp, pi, a condition with an undefined side)."""
    import sympy as sp

    if e in point:
        return point[e]
    if e.is_Rational:
        return _frac(e)
    if isinstance(e, sp.Piecewise):
        for v, c in e.args:
            if _rational_truth(c, point):
                return _rational(v, point)
        return None
    if e.is_Pow:
        return _rational_power(_rational(e.base, point), e.exp)
    args = [_rational(a, point) for a in e.args]
    if any(a is None for a in args):
        return None
    if e.is_Add:
        return sum(args, Fraction(0))
    if e.is_Mul:
        return math.prod(args, start=Fraction(1))
    simple = {
        "Abs": lambda: abs(args[0]),
        "Min": lambda: min(args),
        "Max": lambda: max(args),
        "sign": lambda: Fraction((args[0] > 0) - (args[0] < 0)),
        "floor": lambda: Fraction(math.floor(args[0])),
        "ceiling": lambda: Fraction(math.ceil(args[0])),
    }
    if type(e).__name__ in simple:
        return simple[type(e).__name__]()
    raise _NotRational(type(e).__name__)


def _rational_power(base: Fraction | None, exp: Any) -> Fraction | None:
    from sympy import integer_nthroot

    if base is None:
        return None
    if not exp.is_Rational or abs(exp.p) > 64 or exp.q > 64:
        raise _NotRational("power")
    if base < 0 and exp.q != 1 or base == 0 and exp < 0:
        return None  # NaN / inf in the evaluator, undefined for the checker
    if exp.q != 1:
        roots = [integer_nthroot(part, int(exp.q)) for part in (base.numerator, base.denominator)]
        if not all(exact for _, exact in roots):
            raise _NotRational("an irrational root")
        base = Fraction(roots[0][0], roots[1][0])
    bits = max(base.numerator.bit_length(), base.denominator.bit_length()) * abs(int(exp.p))
    if bits > MAX_EXACT_BITS:  # a power tower ((x + 1)**60 + 1)**60 ...: minutes of big-int powers for a label
        raise _NotRational("too large")
    return base ** int(exp.p)


def _rational_truth(c: Any, point: dict) -> bool:
    import sympy as sp

    if c in (sp.S.true, sp.S.false):
        return bool(c)
    if isinstance(c, (sp.And, sp.Or, sp.Not)):
        parts = [_rational_truth(a, point) for a in c.args]
        return not parts[0] if isinstance(c, sp.Not) else (all(parts) if isinstance(c, sp.And) else any(parts))
    lhs, rhs = _rational(c.lhs, point), _rational(c.rhs, point)
    if lhs is None or rhs is None:
        raise _NotRational("a condition with an undefined side")
    ops = {
        "StrictLessThan": lhs < rhs,
        "LessThan": lhs <= rhs,
        "StrictGreaterThan": lhs > rhs,
        "GreaterThan": lhs >= rhs,
        "Equality": lhs == rhs,
        "Unequality": lhs != rhs,
    }
    return ops[type(c).__name__]


def _thresholds(spec: Spec) -> list[Any]:
    """Expressions g whose zero set is a switching point: predicates, Min/Max ties, sqrt/denominator zeros."""
    from sdab_verify.spec import switching_expressions

    return switching_expressions(spec, domain_zeros=True)


#: at most this many coordinates (float64) in the falsifier's states of one kind (random, boundary,
#: threshold points): 64 MiB. The blocks grew with the square of the observation dim -- a spec with
#: 2,000 observations took 4.3 GB and 87 s, one with 10,000 would not have fit in memory.
MAX_ELEMENTS = 2**23


def _rows(spec: Spec, wanted: int) -> int:
    """``wanted`` rows, or fewer (at least 16) so that they hold at most :data:`MAX_ELEMENTS` coordinates."""
    return max(16, min(wanted, MAX_ELEMENTS // spec.obs_dim))


def _used_coordinates(spec: Spec) -> list[int]:
    """The coordinates the bounds, the anchor or the relations read (the others change nothing)."""
    exprs = list(spec.lower) + list(spec.upper) + list(spec.anchor_exprs or []) + list(spec.relations)
    used = set().union(*(e.free_symbols for e in exprs))
    return [i for i, s in enumerate(spec.symbols) if s in used]


def _threshold_points(
    spec: Spec, rng: np.random.Generator, per_threshold: int = 16, max_nonaffine: int = 40, max_corners: int = 6000
) -> tuple[list, list, dict]:
    """Points on and one ulp beside every threshold (moving one coordinate), plus corners of
    pairs of single-variable thresholds. Returns (blocks, kept coordinates, threshold values)."""

    blocks, keeps = [], []
    values: dict[int, set[float]] = {}
    nonaffine = rows = 0
    for g in _thresholds(spec):
        if rows * spec.obs_dim > MAX_ELEMENTS:  # the budget is spent (thousands of thresholds or dims)
            break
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
            rows += 3 * int(ok.sum())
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
    budget = _rows(spec, max_corners)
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


#: magnitudes where float evaluation breaks first: float64 / float32 subnormals and normals, squares
#: that underflow (1e-160), and 1e-300 (a reciprocal that overflows)
_TINY = (5e-324, 1e-300, 2.2250738585072014e-308, 1e-160, 1.401298464324817e-45, 1.1754943508222875e-38, 1e-20)


def _boundary_points(spec: Spec, rng: np.random.Generator, max_corners: int = 1024) -> tuple[np.ndarray, dict]:
    """The box's corners (a random subset in high dimensions) and, per coordinate, its ends, their
    inner neighbours, 0 and tiny magnitudes (where products underflow, reciprocals overflow and
    an interval holds no float32), the other coordinates uniform. Bounds that overflow only at a
    corner (exp of the largest state) or break only next to 0 are found here, not by uniform states.
    Returns (states, per-coordinate special values)."""
    low, high, n = spec.obs_low, spec.obs_high, spec.obs_dim
    if n <= 10:
        corners = np.array(list(itertools.product(*zip(low, high))), dtype=np.float64)
    else:
        corners = np.where(rng.random((_rows(spec, max_corners), n)) < 0.5, low, high)
    specials: dict[int, list[float]] = {}
    for i in range(n):
        candidates = [low[i], high[i], np.nextafter(low[i], np.inf), np.nextafter(high[i], -np.inf), 0.0]
        candidates += [s * t for t in _TINY for s in (1.0, -1.0)]
        specials[i] = sorted({float(v) for v in candidates if low[i] <= v <= high[i]})
    blocks = [corners]
    per_value = max(1, min(4, 20000 // (n * 20)))  # ~ as many rows as the random block in high dimensions
    coordinates = list(range(n))
    if per_value * sum(map(len, specials.values())) > _rows(spec, MAX_ELEMENTS):  # thousands of dims
        used = _used_coordinates(spec)  # the special values of the coordinates the bounds read, as many as fit
        fit = max(1, _rows(spec, MAX_ELEMENTS) // (per_value * (2 * len(_TINY) + 5)))
        coordinates = sorted(rng.permutation(used)[:fit].tolist())
    for i in coordinates:
        block = _uniform(spec, rng, per_value * len(specials[i]))
        block[:, i] = np.repeat(specials[i], per_value)
        blocks.append(block)
    return np.concatenate(blocks), specials


def _affine_root(form: tuple, v: int, base: np.ndarray) -> np.ndarray | None:
    """Root of the affine threshold along coordinate v for each base row (NaN where not a float)."""
    coeffs = np.array([_to_float(c) for c in form[0]])
    const = _to_float(form[1])
    if coeffs[v] == 0:
        return None
    with np.errstate(all="ignore"):
        others = base @ coeffs - base[:, v] * coeffs[v]
        return -(const + others) / coeffs[v]


def _to_float(value: Fraction) -> float:
    """float(value), ±inf beyond the float range (float(Fraction(10**400)) raises OverflowError, which
    crashed the whole falsifier on a spec with a constant like 10**400)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _solve_along(spec: Spec, g: Any, s: Any, v: int, base: np.ndarray) -> np.ndarray | None:
    """Roots of a nonlinear threshold g along coordinate v for each base row (secant Newton)."""
    from sdab_verify.spec_compile import compile_exprs as _compile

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


def _uniform(spec: Spec, rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform states of the box. Written as low·(1-u) + high·u, which cannot overflow: a box wider
    than the float range (high - low = inf, e.g. [-1e308, 1e308]) made ``rng.uniform`` raise, and the
    falsifier -- the cross-check of the float evaluator -- silently ran no state at all."""
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(spec.obs_high - spec.obs_low).all():  # the usual box: rng.uniform's own states
            return rng.uniform(spec.obs_low, spec.obs_high, size=(n, spec.obs_dim))
        u = rng.uniform(0.0, 1.0, size=(n, spec.obs_dim))
        X = spec.obs_low * (1.0 - u) + spec.obs_high * u
    return np.clip(np.nan_to_num(X, nan=0.0), spec.obs_low, spec.obs_high)


def _falsify(
    spec: Spec,
    obligations: Sequence[_Obligation],
    *,
    seed: int = 0,
    n_random: int = 20000,
    hypothesis_examples: int = 150,
    dtypes: tuple[str, str] = (DEFAULT_ACTION_DTYPE, DEFAULT_ACTION_DTYPE),
) -> dict[str, dict]:
    """First counterexample per obligation from random, threshold, boundary and hypothesis states.

    :param dtypes: the env's (action, observation) dtypes: at a state of the observation dtype, an
        interval with no number of the action dtype is a violation of non-empty (the rescaler raises);
        boundary, hypothesis and 2,000 random states are also scanned rounded to the observation dtype
        (what the env emits)."""
    rng = np.random.default_rng(seed)
    relations = _Relations(spec)
    # base points per threshold: fewer in high dimensions, where there are many thresholds
    blocks, keeps, values = _threshold_points(spec, rng, per_threshold=max(6, min(16, 400 // spec.obs_dim)))
    found: dict[str, dict] = {}

    def scan(X: np.ndarray, keep: set[int], label: str, rounded: int = 0) -> None:
        """Evaluate states X, and the first ``rounded`` real states rounded to the observation dtype:
        what the env emits -- a real state cast to float32, where a relation such as cos² + sin² = 1
        no longer holds exactly (off by ~1e-7), so a bound that relies on it can leave the action space."""
        R = _real_states(spec, np.clip(X, spec.obs_low, spec.obs_high), keep, relations)
        if rounded and len(R) and np.dtype(dtypes[1]) != np.float64:
            with np.errstate(all="ignore"):
                emitted = np.clip(R[:rounded].astype(dtypes[1]).astype(np.float64), spec.obs_low, spec.obs_high)
            R = np.concatenate([R, emitted[np.all(np.isfinite(emitted), axis=1)]])
        if len(R) == 0:
            return
        lo, hi = spec.evaluate_unguarded(R)
        a0 = spec.anchor_unguarded(R)
        for ob in obligations:
            if _key(ob) in found:
                continue
            i = _first_counterexample_row(spec, ob, R, lo, hi, a0, dtypes)
            if i is not None:
                cex = _counterexample(spec, ob, R[i], lo[i], hi[i], None if a0 is None else a0[i], dtypes[0])
                cex["found_by"] = label
                found[_key(ob)] = cex

    groups: dict[frozenset, list[np.ndarray]] = {}
    related = {v for vs in relations.vars for v in vs}
    for block, keep in zip(blocks, keeps):  # one projection + evaluation per kept-coordinate set
        groups.setdefault(frozenset(keep & related), []).append(block)
    for keep, group in groups.items():
        scan(np.concatenate(group), set(keep), "threshold points")
    boundary, specials = _boundary_points(spec, rng)
    scan(boundary, set(), "boundary points", rounded=len(boundary))
    for i, vals in specials.items():
        values[i] = sorted(set(values.get(i, [])) | set(vals))
    scan(_uniform(spec, rng, _rows(spec, n_random)), set(), "random states", rounded=2000)  # a rounded share suffices
    examples = min(hypothesis_examples, max(30, 3000 // spec.obs_dim))  # hypothesis is slow per dim
    if examples and len(found) < len(obligations):
        _hypothesis_search(spec, obligations, values, examples, seed, scan)
    return found


#: the most coordinates a hypothesis example draws
MAX_DRAWN = 100


def _hypothesis_search(
    spec: Spec,
    obligations: Sequence[_Obligation],
    values: dict[int, set[float]],
    examples: int,
    seed: int,
    scan: Callable[..., None],
) -> None:
    """A hypothesis search over the box, biased to threshold values; violations go to ``scan``."""
    try:
        from hypothesis import HealthCheck, Phase, find, settings
        from hypothesis import strategies as st
        from hypothesis.errors import NoSuchExample
    except ImportError:  # pragma: no cover - a declared dependency
        return
    # in many dimensions, only the coordinates the bounds read (hypothesis drew 60,000 floats per
    # example of a 2,000-dim spec, ~100 s); the others stay at the box's centre
    drawn = list(range(spec.obs_dim)) if spec.obs_dim <= MAX_DRAWN else _used_coordinates(spec)[:MAX_DRAWN]
    centre = np.clip((spec.obs_low / 2 + spec.obs_high / 2), spec.obs_low, spec.obs_high)
    coords = []
    for i in drawn:
        floats = st.floats(float(spec.obs_low[i]), float(spec.obs_high[i]), allow_nan=False)
        coords.append(st.one_of(floats, st.sampled_from(values[i])) if values.get(i) else floats)
    batch: list[list[float]] = []

    def collect(point: tuple) -> bool:
        state = centre.copy()
        state[drawn] = point
        batch.append(state.tolist())
        return False

    config = settings(
        max_examples=examples,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
        derandomize=True,
    )
    with contextlib.suppress(NoSuchExample):
        find(st.tuples(*coords), collect, settings=config)
    if batch:
        scan(np.array(batch, dtype=np.float64), set(), "hypothesis search", rounded=len(batch))
