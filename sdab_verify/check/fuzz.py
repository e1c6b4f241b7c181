"""The soundness fuzzer: generated specs, every "proved" obligation hunted by exact evaluation.

:func:`spec_strategy` (hypothesis) generates bound specs from the constructs users write -- nested
``Piecewise`` with gaps (no true case) and overlaps, ``Min`` / ``Max`` / ``Abs``, divisions, integer
and rational powers (odd denominators too), the relation cos² + sin² = 1, tiny regions next to
thresholds, huge and tiny magnitudes. :func:`false_proofs` runs the checker on a spec and, for every
obligation it proves, searches for a violating state by **exact** rational evaluation (sympy) at
random states, at the thresholds' exact roots and at their float neighbours (on the relation: exact
rational points of the circle). The ground truth is what runs (:mod:`sdab_verify.check.fuzz_run`):
NaN and ±inf as the compiled evaluator computes them, and the float32 part of ``non-empty``.
:func:`planted_strategy` plants a violation in a region down to
1e-9 wide; such a spec must never be proved. :func:`run_fuzzer` runs N of each and counts.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from sdab_verify.check.core import check
from sdab_verify.check.fuzz_run import is_special, run_value
from sdab_verify.check.obligations import DEFAULT_ACTION_DTYPE, _obligations
from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec, switching_expressions
from sdab_verify.vocab import PROVED

#: checker limits for fuzzing: generated specs are small, and "unknown" is an allowed answer
FUZZ_LIMITS = {"z3_timeout_ms": 1000, "region_budget": 400, "time_budget": 2.0}


@dataclass
class FuzzCounts:
    """What a fuzzing run tried and found (recorded in reports/specs.md)."""

    specs: int = 0
    obligations: int = 0
    proved: int = 0
    points: int = 0
    planted: int = 0
    planted_proved: int = 0
    spec_errors: int = 0
    false_proofs: list[str] = field(default_factory=list)


# -- exact evaluation ----------------------------------------------------------------------------
def exact_value(expr: Any, point: dict) -> Any:
    """The exact value of ``expr`` at a rational point; None where it is not a finite real number.

    Evaluated bottom-up with the checker's semantics: a subexpression that is not a finite real
    (sqrt of a negative, a division by zero) makes everything above it undefined -- sympy alone
    would call |sqrt(-0.64)| = |0.8 i| = 0.8 real -- except in a Piecewise branch that is not taken;
    a condition with an undefined side is undefined."""
    try:
        return _exact(expr, point)
    except (TypeError, ValueError, ZeroDivisionError, AttributeError):
        return None


def _exact(e: Any, point: dict) -> Any:
    import sympy as sp

    if e.is_Atom:
        value = e.xreplace(point)
    elif isinstance(e, sp.Piecewise):
        for v, c in e.args:
            truth = _exact_condition(c, point)
            if truth is None:
                return None
            if truth:
                return _exact(v, point)
        return None  # no case matches
    else:
        args = [_exact(a, point) for a in e.args]
        if any(a is None for a in args):
            return None
        value = e.func(*args)
    return value if _finite_real(value) else None


def _exact_condition(c: Any, point: dict) -> bool | None:
    import sympy as sp

    if c in (sp.S.true, sp.S.false):
        return bool(c)
    if isinstance(c, (sp.And, sp.Or, sp.Not)):
        parts = [_exact_condition(a, point) for a in c.args]
        if any(p is None for p in parts):
            return None
        return not parts[0] if isinstance(c, sp.Not) else (all(parts) if isinstance(c, sp.And) else any(parts))
    lhs, rhs = _exact(c.lhs, point), _exact(c.rhs, point)
    if lhs is None or rhs is None:
        return None
    return bool(c.func(lhs, rhs))


def _finite_real(value: Any) -> bool:
    import sympy as sp

    if value.has(sp.nan, sp.zoo, sp.oo, -sp.oo, sp.I) or not value.is_number:
        return False
    return value.is_extended_real is True and value.is_finite is True


@dataclass
class _Values:
    """The bounds at one state: exact (None = undefined, the checker's semantics) and as they run."""

    exact: tuple
    run: tuple


def _values(spec: Spec, dim: int, point: dict) -> _Values:
    exprs = [spec.lower[dim], spec.upper[dim]] + ([spec.anchor_exprs[dim]] if spec.anchor_exprs is not None else [])
    return _Values(tuple(exact_value(e, point) for e in exprs), tuple(run_value(e, point) for e in exprs))


def exact_violation(spec: Spec, kind: str, dim: int, point: dict, values: _Values | None = None) -> bool:
    """Is obligation ``kind`` of ``dim`` violated at ``point`` by what runs, in exact arithmetic?

    ``well-defined``: a bound undefined in exact arithmetic or non-finite as it runs (the guard
    refuses it). The others on the bounds *as they run* (:func:`run_value`), where they are finite
    (elsewhere the guard refuses the state): ``non-empty`` also needs a float32 number (the env's
    action dtype without an env) in [a_L, a_U] at a state whose coordinates are float32 numbers."""
    import sympy as sp

    values = values if values is not None else _values(spec, dim, point)
    if kind == "well-defined":
        return any(v is None for v in values.exact) or any(is_special(v) for v in values.run)
    lo, hi = values.run[0], values.run[1]
    a = values.run[2] if len(values.run) > 2 else None
    if is_special(lo) or is_special(hi):
        return False  # refused by the guard: nothing runs
    if kind == "non-empty":
        return bool(sp.Gt(lo, hi)) or (_is_dtype_state(point) and not _holds_dtype_value(lo, hi))
    if kind == "inside-action-space":
        return bool(sp.Lt(lo, sp.Rational(float(spec.act_low[dim])))) or bool(
            sp.Gt(hi, sp.Rational(float(spec.act_high[dim])))
        )
    if a is None or is_special(a):
        return False
    if kind == "anchor-pwl":
        return not (bool(sp.Le(lo, a)) and bool(sp.Le(a, hi)))
    return not ((bool(sp.Lt(lo, a)) and bool(sp.Lt(a, hi))) or (lo == a == hi))


#: the env's dtypes without an env (the fuzzer checks with env=False)
_DTYPE = np.dtype(DEFAULT_ACTION_DTYPE)


def _is_dtype_state(point: dict) -> bool:
    """Are all coordinates numbers of the observation dtype (a state the env can emit)?"""
    import sympy as sp

    return all(v.is_Rational and sp.Rational(float(_DTYPE.type(float(v)))) == v for v in point.values())


def _holds_dtype_value(lo: Any, hi: Any) -> bool:
    """Is there a number of the action dtype in [lo, hi] (exact comparisons)?"""
    import sympy as sp

    with np.errstate(over="ignore"):  # beyond float32: inf, no value
        f = _DTYPE.type(float(lo))  # within a spacing of lo; step to the smallest one >= lo
    below = np.nextafter(f, _DTYPE.type(-np.inf))
    if np.isfinite(below) and sp.Rational(float(below)) >= lo:
        f = below
    if not np.isfinite(f) or sp.Rational(float(f)) < lo:
        f = np.nextafter(f, _DTYPE.type(np.inf))
    return bool(np.isfinite(f)) and bool(sp.Rational(float(f)) <= hi)


def _critical_expressions(spec: Spec) -> list:
    """Expressions whose zeros are worth probing: thresholds, denominators and root bases (where a
    value is undefined or infinite), and differences of the bounds' pieces (narrow bands, points)."""
    import sympy as sp

    found = list(switching_expressions(spec)[:12])
    for e in list(spec.lower) + list(spec.upper):
        for node in sp.preorder_traversal(e):
            if node.is_Pow and not (node.exp.is_Integer and node.exp > 0) and node.base.free_symbols:
                found.append(node.base)
    for d in range(len(spec.lower)):
        for u in _pieces(spec.upper[d])[:4]:
            for lo in _pieces(spec.lower[d])[:4]:
                found.append(u - lo)
    unique = list(dict.fromkeys(g for g in found if g.free_symbols))
    return unique[:20]


def _pieces(e: Any) -> list:
    """The values a bound takes: through Piecewise values and Min / Max arguments."""
    import sympy as sp

    if isinstance(e, sp.Piecewise):
        return [p for v, _ in e.args for p in _pieces(v)]
    if isinstance(e, (sp.Min, sp.Max)):
        return [p for a in e.args for p in _pieces(a)]
    return [e]


def _neighbours(r: Any) -> list[Fraction]:
    """r exactly (when rational), its float64 and float32 roundings and their neighbours."""
    f = float(r)
    out = [Fraction(int(r.p), int(r.q))] if r.is_Rational else []
    for t in (np.float64, np.float32):
        with np.errstate(over="ignore"):  # a root beyond float32 (a box to 1e200) has no float32 rounding
            v = t(f)
        candidates = (v, np.nextafter(v, t(-np.inf)), np.nextafter(v, t(np.inf)))
        out += [Fraction(float(w)) for w in candidates if math.isfinite(float(w))]
    return out


def _real_roots(h: Any, s: Any) -> list:
    """Real roots of a polynomial of degree <= 4 in ``s``: exact for rational quadratics, else the
    doubles numpy finds (sympy's solve over algebraic coefficients ran for minutes)."""
    import sympy as sp

    try:
        p = sp.Poly(h, s, domain="EX")  # EX: no algebraic number field is constructed
    except (sp.PolynomialError, sp.polys.polyerrors.CoercionFailed, ArithmeticError, TypeError, ValueError):
        return []  # not a polynomial in s, or NaN where another coordinate was substituted
    if not 1 <= p.degree() <= 4:
        return []
    coeffs = [sp.sympify(c) for c in p.all_coeffs()]
    if p.degree() <= 2 and all(c.is_Rational for c in coeffs):
        return [r for r in sp.roots(sp.Poly(coeffs, s, domain="QQ")) if r.is_real]
    try:
        found = np.roots([float(c) for c in coeffs])
    except (TypeError, ValueError, OverflowError, np.linalg.LinAlgError):
        return []
    real = [z.real for z in found if abs(z.imag) <= 1e-9 * max(1.0, abs(z))]
    return [sp.Rational(float(r)) for r in real if math.isfinite(r)]


def probe_points(spec: Spec, rng: np.random.Generator, n_random: int = 12) -> list[dict]:
    """Exact rational states: random ones (float64 and float32), the zeros of thresholds,
    denominators and bound differences with their float64 / float32 neighbours, corners."""
    import sympy as sp

    low, high = spec.obs_low, spec.obs_high

    def state(float32: bool) -> list[Fraction]:
        values = rng.uniform(low, high)
        with np.errstate(over="ignore"):  # beyond float32 (a box to 1e200): the float64 value
            narrowed = [float(np.float32(v)) if float32 else float(v) for v in values]
        return [Fraction(n if math.isfinite(n) else float(v)) for n, v in zip(narrowed, values)]

    rows: list[list[Fraction]] = [state(k % 2 == 1) for k in range(n_random)]
    rows += [[Fraction(float(v)) for v in corner] for corner in (low, high)]
    for g in _critical_expressions(spec):
        s = sorted(g.free_symbols, key=lambda t: t.name)[0]
        i = spec.symbols.index(s)
        base = state(True)
        rest = {t: sp.Rational(base[j].numerator, base[j].denominator) for j, t in enumerate(spec.symbols) if j != i}
        try:
            h = g.xreplace(rest)
        except (ArithmeticError, TypeError, ValueError):  # sympy's Min refusing a NaN argument
            continue
        for r in _real_roots(h, s)[:2]:
            for v in _neighbours(r):
                if low[i] <= v <= high[i]:
                    rows.append(base[:i] + [v] + base[i + 1 :])
    if spec.relations:
        rows = [_on_circle(spec, row) for row in rows]
        rows += [
            [Fraction(c), Fraction(s)] + row[2:] for c, s in ((1, 0), (0, 1), (-1, 0), (0, -1)) for row in rows[:1]
        ]
    box = [(Fraction(float(lo)), Fraction(float(hi))) for lo, hi in zip(low, high)]
    rows = [row for row in rows if all(lo <= v <= hi for v, (lo, hi) in zip(row, box))]  # the domain only
    return [{s: sp.Rational(v.numerator, v.denominator) for s, v in zip(spec.symbols, row)} for row in rows]


def _on_circle(spec: Spec, row: list[Fraction]) -> list[Fraction]:
    """Move (c, s) -- the first two coordinates -- to an exact rational point of c² + s² = 1."""
    c, s = float(row[0]), float(row[1])
    t = Fraction(math.tan(math.atan2(s, c + 1.0) if c > -1 else 0.0)).limit_denominator(10**9)
    out = list(row)
    out[0], out[1] = (1 - t * t) / (1 + t * t), 2 * t / (1 + t * t)
    return out


def false_proofs(
    spec: Spec, rescale: str, *, seed: int = 0, falsify: bool = False, counts: FuzzCounts | None = None
) -> list[str]:
    """Run the checker; every proved obligation with an exact violation at a probe point, as text."""
    counts = counts if counts is not None else FuzzCounts()
    try:
        result = check(spec, rescale, seed=seed, falsify=falsify, env=False, **FUZZ_LIMITS)
    except SdabError:
        counts.spec_errors += 1
        return []
    counts.specs += 1
    counts.obligations += len(result.obligations)
    points = probe_points(spec, np.random.default_rng(seed))
    counts.points += len(points)
    found, cache = [], {}
    for ob, res in zip(_obligations(spec, rescale), result.obligations):
        if res.verdict != PROVED:
            continue
        counts.proved += 1
        for k, p in enumerate(points):
            if (ob.dim, k) not in cache:
                cache[ob.dim, k] = _values(spec, ob.dim, p)
            if exact_violation(spec, ob.kind, ob.dim, p, cache[ob.dim, k]):
                at = {t.name: str(v) for t, v in p.items()}
                found.append(f"{res.name} proved but violated at {at}: {spec!r}")
                break
    counts.false_proofs += found
    return found


# -- generated specs ---------------------------------------------------------------------------------
def spec_strategy() -> Any:
    """hypothesis strategy of (Spec, rescaler) pairs built from the constructs users write."""
    import sympy as sp
    from hypothesis import strategies as st

    @st.composite
    def build(draw: Any) -> tuple[Spec, str]:
        circle = draw(st.booleans()) and draw(st.booleans())
        scale = 1 if circle else draw(st.sampled_from([1, 1, 1, sp.Rational(1, 10**6), 10**6]))
        parts = _spec_parts(circle, scale)  # built once per (circle, scale): hypothesis validates each anew
        syms, number, threshold, expr = parts.syms, parts.number, parts.threshold, parts.expr

        def undefined_pair() -> tuple:
            """Bounds that run differently from exact arithmetic where a part is undefined: a case
            chosen by a condition on NaN / ±inf, an infinity absorbed at the other bound's threshold."""
            if draw(st.booleans()):
                rel = draw(st.sampled_from([sp.Lt, sp.Le, sp.Gt, sp.Ge, sp.Eq, sp.Ne]))
                value = st.one_of(number, expr)  # constants: the case the evaluator picks runs alone
                beyond = st.sampled_from([sp.Integer(10**3), sp.Integer(-(10**3))])  # else: where undefined only
                side = rel(draw(parts.partial), draw(st.one_of(threshold, beyond)))
                chosen = _piecewise([(draw(value), side)], draw(value))
                other = draw(value)
                return (chosen, other) if draw(st.booleans()) else (other, chosen)
            small = st.sampled_from([sp.Rational(1, 8), sp.Rational(1, 10), sp.Rational(-1, 8)])
            v, t, a = draw(st.sampled_from(syms)) / scale, draw(number), draw(st.one_of(small, number, expr))
            inf = 1 / (v - t)  # +inf at v = t (a +0 denominator): min(a, inf) jumps there
            low = draw(st.sampled_from([sp.Min(a, inf), sp.Min(a, sp.Max(-a, inf)), sp.Max(a, -inf), a / (2 + inf**2)]))
            u1, u2 = draw(st.one_of(st.just((a, -a)), st.tuples(expr, expr)))
            high = _piecewise([(u1, v > t)], u2)
            if draw(st.booleans()):
                return low, high
            try:
                return -high, -low
            except (TypeError, ValueError, NotImplementedError):  # sympy rewriting a Piecewise with a gap
                return low, high

        family = draw(st.sampled_from(["free", "free", "narrow", "undefined"]))
        if family == "undefined":
            lower, upper = undefined_pair()
        else:
            lower, upper = draw(st.tuples(expr, expr) if family == "free" else parts.narrow)
        rescale = draw(st.sampled_from(["lin", "clip", "pwl", "hyp"]))
        anchor = [draw(expr)] if rescale in ("pwl", "hyp") else None
        bound = draw(st.sampled_from([1, 3, 100]))
        box = [-1, 1] if circle else sorted(draw(st.lists(number, min_size=2, max_size=2, unique=True)))
        c, s = syms
        try:
            spec = Spec(
                name="fuzz",
                env_id="Fuzz-v0",
                obs=list(syms),
                obs_low=[box[0] * scale] * 2,
                obs_high=[box[1] * scale] * 2,
                act_low=[-bound],
                act_high=[bound],
                lower=[lower],
                upper=[upper],
                anchor=anchor,
                relations=[c**2 + s**2 - 1] if circle else None,
            )
        except SdabError:
            from hypothesis import reject

            reject()
        return spec, rescale

    return build()


def _safe(fn: Any) -> Any:
    """fn(a, ...) or a when sympy refuses (a constant power that is complex, an incomparable Min)."""
    import sympy as sp

    def apply(a: Any, *rest: Any) -> Any:
        try:
            out = fn(a, *rest)
        except (TypeError, ValueError):
            return a
        return out if out.is_real is not False and not out.has(sp.I, sp.nan, sp.zoo) else a

    return apply


def _power(a: Any, k: Any) -> Any:
    return a**k if a.free_symbols else a


def _piecewise(pieces: list, default: Any) -> Any:
    """Piecewise with gaps (no default: no case may match) and overlaps (earlier cases win)."""
    import sympy as sp

    try:
        return sp.Piecewise(*pieces, *([(default, True)] if default is not None else []))
    except (TypeError, ValueError, NotImplementedError):
        return pieces[0][0]


@dataclass(frozen=True)
class _SpecParts:
    syms: tuple
    number: Any
    threshold: Any
    partial: Any
    expr: Any
    narrow: Any


@functools.cache
def _spec_parts(circle: bool, scale: Any) -> _SpecParts:
    """The strategies of :func:`spec_strategy` for one observation set and scale (4 of them)."""
    import sympy as sp
    from hypothesis import strategies as st

    syms = sp.symbols("c s", real=True) if circle else sp.symbols("x y", real=True)
    number = st.fractions(-3, 3, max_denominator=8).map(lambda f: sp.Rational(f.numerator, f.denominator))
    threshold = st.one_of(number, number.map(lambda v: v + sp.Rational(1, 10**9)))
    var = st.sampled_from(syms).map(lambda v: v / scale)
    leaf = st.one_of(number, var)
    # values that can be undefined (NaN or ±inf in the evaluator): roots, divisions, a Piecewise
    # without a True case -- compared in conditions, absorbed by Min / Max
    partial = st.one_of(
        st.builds(sp.sqrt, var),
        st.builds(lambda v, t: (v - t) ** sp.Rational(1, 3), var, number),
        st.builds(lambda v, t: 1 / (v - t), var, number),
        st.builds(lambda v, t: sp.Piecewise((v, v > t)), var, number),
    )
    # condition sides beyond a leaf: sums of two dims, Abs / Min / Max, a product (nonlinear)
    compound = st.one_of(
        st.builds(lambda a, b: a + b, var, leaf),
        st.builds(lambda a, b: a - 2 * b, var, var),
        st.builds(lambda a, b: sp.Abs(a + b), var, leaf),
        st.builds(_safe(sp.Min), var, leaf),
        st.builds(_safe(sp.Max), var, leaf),
        st.builds(lambda a, b: a * b, var, var),
        partial,
    )
    rel = st.sampled_from([sp.Lt, sp.Le, sp.Gt, sp.Ge, sp.Lt, sp.Le, sp.Gt, sp.Ge, sp.Eq, sp.Ne])
    atom = st.builds(lambda r, a, t: r(a, t), rel, st.one_of(leaf, leaf, compound), threshold).filter(
        lambda c: c not in (sp.S.true, sp.S.false)
    )
    cond = st.one_of(
        atom,
        st.builds(lambda p, q: sp.And(p, q), atom, atom),
        st.builds(lambda p, q: sp.Or(p, q), atom, atom),
        st.builds(sp.Not, atom),
    )

    def extend(inner: Any) -> Any:
        pieces = st.lists(st.tuples(inner, cond), min_size=1, max_size=3)
        return st.one_of(
            st.builds(_safe(lambda a, b: a + b), inner, inner),
            st.builds(_safe(lambda a, k: k * a), inner, number),
            st.builds(_safe(sp.Min), inner, inner),
            st.builds(_safe(sp.Max), inner, inner),
            st.builds(_safe(sp.Abs), inner),
            st.builds(_safe(lambda a, b: a / (1 + b * b)), inner, inner),
            st.builds(_safe(lambda a, b: a / b), inner, inner),
            st.builds(_safe(_power), inner, st.sampled_from([2, 3, -1])),
            st.builds(
                _safe(_power),
                inner,
                st.sampled_from([sp.Rational(1, 2), sp.Rational(1, 3), sp.Rational(-1, 3), sp.Rational(2, 3)]),
            ),
            st.builds(_piecewise, pieces, st.one_of(st.none(), inner)),
            st.builds(_safe(sp.Min), inner, partial),  # absorbed infinities: min(1/2, 1/0) = 1/2
            st.builds(_safe(sp.Max), inner, partial),
            st.builds(_safe(lambda a, p: a / (2 + p**2)), inner, partial),  # 1/(2 + 1/0**2) = 0
        )

    expr = st.recursive(leaf, extend, max_leaves=6)
    # intervals that are points or narrow bands somewhere: a_L = a_U, Min / Max / Piecewise meeting
    # at a constant on or off the float32 grid, a_U = a_L + k (x - t)², a_U = a_L + 1e-9
    c = st.one_of(
        st.sampled_from(
            [sp.Rational(1, 3), sp.Rational(-1, 5), sp.Rational(1, 10), sp.Rational(float(np.float32(1 / 3)))]
        ),
        number,
    )
    k = st.sampled_from([1, sp.Rational(1, 10**6), 10**6])
    narrow = st.one_of(
        expr.map(lambda a: (a, a)),
        st.builds(lambda w, a, b: (sp.Min(w, a), sp.Max(w, b)), c, expr, expr),
        st.builds(lambda w, a, b: (sp.Min(w, a), sp.Min(w, b)), c, expr, expr),
        st.builds(lambda w, p, a, b: (_piecewise([(w, p)], a), _piecewise([(w, p)], b)), c, cond, expr, expr),
        st.builds(lambda a, v, t, m: (a, a + m * (v - t) ** 2), st.one_of(c, expr), var, number, k),
        st.builds(lambda a: (a, a + sp.Rational(1, 10**9)), st.one_of(c, expr)),
    )
    return _SpecParts(syms, number, threshold, partial, expr, narrow)


def planted_strategy() -> Any:
    """hypothesis strategy of specs with a non-empty violation region of width 1e-9 .. 1e-1."""
    import sympy as sp
    from hypothesis import strategies as st

    x, y = sp.symbols("x y", real=True)

    @st.composite
    def build(draw: Any) -> Spec:
        width = sp.Rational(1, 10 ** draw(st.integers(1, 9)))
        nested = draw(st.booleans())
        # nested: the region lies where an inner Piecewise that is never selected has no true case
        start = sp.Rational(draw(st.integers(55, 85) if nested else st.integers(-90, 80)), 100)
        var = draw(st.sampled_from([x, x + y, x - y / 2]))
        region = sp.And(var > start, var < start + width)
        if nested:
            inner = sp.Piecewise((0, x < sp.Rational(1, 2)))
            body = sp.Piecewise(
                (inner, sp.Abs(x) < sp.Rational(3, 10)), (2, sp.And(region, x > sp.Rational(1, 2))), (0, True)
            )
        else:
            body = sp.Piecewise((2, region), (0, True))
        return Spec(
            name="planted",
            env_id="Fuzz-v0",
            obs=[x, y],
            obs_low=[-1, -1],
            obs_high=[1, 1],
            act_low=[-3],
            act_high=[3],
            lower=[body],
            upper=[sp.Integer(1)],
        )

    return build()


def planted_is_proved(spec: Spec, falsify: bool) -> bool:
    """True (a false proof) when the checker proves the planted spec's non-empty[0]."""
    result = check(spec, "lin", falsify=falsify, env=False, **FUZZ_LIMITS)
    return result.verdict("non-empty[0]").verdict == PROVED


def run_fuzzer(n_specs: int, seed: int = 0) -> FuzzCounts:
    """Generate ``n_specs`` specs and ``n_specs // 4`` planted ones (hypothesis, derandomized)."""
    from hypothesis import HealthCheck, Phase, given, settings

    counts = FuzzCounts()
    config = settings(
        max_examples=n_specs,
        database=None,
        deadline=None,
        derandomize=True,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )

    @config
    @given(spec_strategy())
    def generated(pair: tuple[Spec, str]) -> None:
        false_proofs(pair[0], pair[1], seed=seed, counts=counts)  # the prover alone: it makes every "proved"

    @settings(config, max_examples=max(1, n_specs // 4))
    @given(planted_strategy())
    def planted(spec: Spec) -> None:
        counts.planted += 1
        if planted_is_proved(spec, falsify=False):
            counts.planted_proved += 1
            counts.false_proofs.append(f"planted violation proved: {spec!r}")

    generated()
    planted()
    return counts
