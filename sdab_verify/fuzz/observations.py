"""States for the fuzz layer: a spec's domain weighted toward its switching thresholds.

:func:`observation_strategy` is the engine behind :func:`sdab_verify.strategies.observations`:
coordinates drawn from the domain and its special floats, up to two moved onto (or one ulp
beside) a switching threshold solved along one coordinate, then projected onto the spec's
relations. Thresholds come from :func:`sdab_verify.spec.switching_expressions`, which is sorted,
so the same seed draws the same states in any process (no hash-order dependence).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from sdab_verify.spec import Spec

__all__ = ["observation_strategy", "float_width"]


def observation_strategy(
    spec: Spec, dtype: np.dtype, thresholds: bool = True, relations: bool = True
) -> st.SearchStrategy[np.ndarray]:
    """States of ``spec`` in ``dtype`` (see :func:`sdab_verify.strategies.observations`).

    :param spec: the loaded spec.
    :param dtype: the float type whose grid "one ulp" refers to.
    :param thresholds: move coordinates onto thresholds.
    :param relations: project onto the spec's relations where possible.
    """
    return _observation(_obs_core(spec, np.dtype(dtype)), thresholds, relations)


def float_width(dtype: np.dtype) -> int:
    """hypothesis' ``width`` for ``dtype`` (32 for float32, else 64)."""
    return 32 if dtype == np.float32 else 64


@dataclass
class _Threshold:
    """g(obs) = 0 is a switching point; ``coords`` are the obs indices g depends on."""

    g: Callable[..., float]
    coords: tuple[int, ...]
    text: str


@dataclass
class _Relation:
    """Solutions x_i = f(obs) of one relation, per coordinate i it can be solved for."""

    solutions: dict[int, list[Callable[..., float]]]


@dataclass
class _ObsCore:
    low: np.ndarray
    high: np.ndarray
    dtype: np.dtype
    specials: list[list[float]]
    thresholds: list[_Threshold]
    relations: list[_Relation]


_OBS_CORES: dict[tuple, _ObsCore] = {}
_MAX_THRESHOLDS = 300


def _obs_core(spec: Spec, dtype: np.dtype) -> _ObsCore:
    key = (spec.built_hash, dtype.name)  # the spec as built: one file may build several specs of one name
    if key not in _OBS_CORES:
        low, high = _inward(spec.obs_low, spec.obs_high, dtype)
        specials = [_coordinate_specials(lo, hi, dtype) for lo, hi in zip(low, high)]
        _OBS_CORES[key] = _ObsCore(low, high, dtype, specials, _thresholds(spec), _relations(spec))
    return _OBS_CORES[key]


def _inward(low: np.ndarray, high: np.ndarray, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """The domain rounded inward to ``dtype`` (every drawn value is in the declared float64 box)."""
    lo, hi = low.astype(dtype), high.astype(dtype)
    lo = np.where(lo.astype(np.float64) < low, np.nextafter(lo, dtype.type(np.inf)), lo)
    hi = np.where(hi.astype(np.float64) > high, np.nextafter(hi, dtype.type(-np.inf)), hi)
    return lo.astype(np.float64), hi.astype(np.float64)


def _coordinate_specials(lo: float, hi: float, dtype: np.dtype) -> list[float]:
    """Edges, the floats next to them, ±0.0 and tiny/subnormal values -- those inside [lo, hi]."""
    t = dtype.type
    info = np.finfo(dtype)
    candidates = [
        lo,
        hi,
        float(np.nextafter(t(lo), t(np.inf))),
        float(np.nextafter(t(hi), t(-np.inf))),
        0.0,
        -0.0,
        float(info.smallest_subnormal),
        -float(info.smallest_subnormal),
        float(info.tiny),
        -float(info.tiny),
    ]
    out: list[float] = []
    for v in candidates:
        if lo <= v <= hi and not any(v == w and math.copysign(1, v) == math.copysign(1, w) for w in out):
            out.append(v)
    return out


def _thresholds(spec: Spec) -> list[_Threshold]:
    """Zero sets of predicates, Piecewise conditions, Min/Max ties and Abs arguments."""
    import sympy as sp

    from sdab_verify.spec import switching_expressions

    found = switching_expressions(spec, domain_zeros=False)  # sorted: draws replay in any process
    out, seen = [], set()
    index = {s: i for i, s in enumerate(spec.symbols)}
    for g in found:
        if not g.free_symbols or g in seen or len(out) >= _MAX_THRESHOLDS:
            continue
        seen.add(g)
        coords = tuple(sorted(index[s] for s in g.free_symbols if s in index))
        out.append(_Threshold(sp.lambdify(list(spec.symbols), g, modules="math"), coords, str(g)))
    return out


def _relations(spec: Spec) -> list[_Relation]:
    import sympy as sp

    out = []
    for r in spec.relations:
        solutions: dict[int, list[Callable[..., float]]] = {}
        for i, s in enumerate(spec.symbols):
            if s in r.free_symbols and sp.degree(r, s) <= 2:
                roots = sorted(sp.solve(r, s), key=str)
                if roots:
                    solutions[i] = [sp.lambdify(list(spec.symbols), root, modules="math") for root in roots]
        if solutions:
            out.append(_Relation(solutions))
    return out


def _observation(core: _ObsCore, thresholds: bool, relations: bool) -> st.SearchStrategy[np.ndarray]:
    width = float_width(core.dtype)
    coords = [
        st.sampled_from(sp) | st.floats(lo, hi, width=width) if lo < hi else st.just(lo)
        for sp, lo, hi in zip(core.specials, core.low, core.high)
    ]
    moves = st.lists(
        st.tuples(st.integers(0, max(len(core.thresholds) - 1, 0)), st.integers(0, 10**6), st.sampled_from([0, -1, 1])),
        max_size=2 if thresholds and core.thresholds else 0,
    )

    def build(values: list[float], chosen: list[tuple[int, int, int]]) -> np.ndarray:
        x = np.array(values, dtype=np.float64)
        fixed: set[int] = set()
        for which, pick, offset in chosen:
            _move_onto(core, core.thresholds[which], x, pick, offset, fixed)
        if relations:
            _project(core, x, fixed)
        return x.astype(core.dtype)

    return st.builds(build, st.tuples(*coords).map(list), moves)


def _move_onto(core: _ObsCore, thr: _Threshold, x: np.ndarray, pick: int, offset: int, fixed: set[int]) -> None:
    """Set one coordinate of x to a root of thr.g (adjacent floats bracketing the sign change) ± ulp."""
    free = [c for c in thr.coords if c not in fixed and core.low[c] < core.high[c]]
    if not free:
        return
    c = free[pick % len(free)]
    root = _bracket_root(thr.g, x, c, core.low[c], core.high[c], core.dtype)
    if root is None:
        return
    t = core.dtype.type
    value = t(root)
    if offset:
        value = np.nextafter(value, t(math.inf) if offset > 0 else t(-math.inf))
    if core.low[c] <= float(value) <= core.high[c]:
        x[c] = float(value)
        fixed.add(c)


def _bracket_root(
    g: Callable[..., float], x: np.ndarray, c: int, lo: float, hi: float, dtype: np.dtype
) -> float | None:
    """The float (of ``dtype``) where g changes sign along coordinate c: bisection to adjacent floats."""

    def sign(v: float) -> float:
        y = x.copy()
        y[c] = v
        try:
            r = float(g(*y))
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):
            return math.nan
        return 0.0 if r == 0 else math.copysign(1.0, r)

    a, b = lo, hi
    sa, sb = sign(a), sign(b)
    if sa == 0:
        return a
    if sb == 0:
        return b
    if not (sa * sb < 0):
        return None
    t = dtype.type
    for _ in range(200):
        if float(np.nextafter(t(a), t(b))) >= b:
            break
        m = float(t((a + b) / 2))
        if m <= a or m >= b:
            m = float(np.nextafter(t(a), t(b)))
        sm = sign(m)
        if sm == 0:
            return m
        if math.isnan(sm):
            return None
        a, b = (m, b) if sm == sa else (a, m)
    return a if sign(a) == 0 else b


def _project(core: _ObsCore, x: np.ndarray, fixed: set[int]) -> None:
    """Satisfy each relation by solving for a coordinate that no threshold move fixed."""
    for rel in core.relations:
        for c, roots in rel.solutions.items():
            if c in fixed:
                continue
            best = None
            for f in roots:
                try:
                    v = complex(f(*x))
                except (ValueError, ZeroDivisionError, OverflowError, TypeError):
                    continue
                if v.imag == 0 and core.low[c] <= v.real <= core.high[c]:
                    if best is None or abs(v.real - x[c]) < abs(best - x[c]):
                        best = v.real
            if best is not None:
                x[c] = best
                fixed.add(c)
                break
