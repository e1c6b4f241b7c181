"""The soundness fuzzer: generated specs, every "proved" obligation hunted by exact evaluation.

:func:`spec_strategy` (hypothesis) generates bound specs from the constructs users write -- nested
``Piecewise`` with gaps (no true case) and overlaps, ``Min`` / ``Max`` / ``Abs``, divisions, integer
and rational powers (odd denominators too), the relation cos² + sin² = 1, tiny regions next to
thresholds, huge and tiny magnitudes. :func:`false_proofs` runs the checker on a spec and, for every
obligation it proves, searches for a violating state by **exact** rational evaluation (sympy) at
random states, at the thresholds' exact roots and at their float neighbours (on the relation: exact
rational points of the circle). :func:`planted_strategy` plants a violation in a region down to
1e-9 wide; such a spec must never be proved. :func:`run_fuzzer` runs N of each and counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from sdab_verify.check.core import check
from sdab_verify.check.obligations import _obligations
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


def exact_violation(spec: Spec, kind: str, dim: int, point: dict) -> bool:
    """Is obligation ``kind`` of ``dim`` violated at ``point`` in exact real arithmetic?"""
    import sympy as sp

    lo, hi = exact_value(spec.lower[dim], point), exact_value(spec.upper[dim], point)
    a = exact_value(spec.anchor_exprs[dim], point) if spec.anchor_exprs is not None else None
    if kind == "well-defined":
        return lo is None or hi is None or (spec.anchor_exprs is not None and a is None)
    if lo is None or hi is None:
        return False  # the others hold "wherever the bounds are defined"
    if kind == "non-empty":
        return bool(sp.Gt(lo, hi))
    if kind == "inside-action-space":
        return bool(sp.Lt(lo, sp.Rational(float(spec.act_low[dim])))) or bool(
            sp.Gt(hi, sp.Rational(float(spec.act_high[dim])))
        )
    if a is None:
        return False
    if kind == "anchor-pwl":
        return not (bool(sp.Le(lo, a)) and bool(sp.Le(a, hi)))
    return not ((bool(sp.Lt(lo, a)) and bool(sp.Lt(a, hi))) or (lo == a == hi))


def probe_points(spec: Spec, rng: np.random.Generator, n_random: int = 12) -> list[dict]:
    """Exact rational states: random ones, threshold roots and their float neighbours, corners."""
    import sympy as sp

    rows: list[list[Fraction]] = []
    low, high = spec.obs_low, spec.obs_high
    for _ in range(n_random):
        rows.append([Fraction(float(v)) for v in rng.uniform(low, high)])
    rows += [[Fraction(float(v)) for v in corner] for corner in (low, high)]
    for g in switching_expressions(spec)[:12]:
        syms = sorted(g.free_symbols, key=lambda s: s.name)
        if not syms:
            continue
        s = syms[0]
        i = spec.symbols.index(s)
        base = [Fraction(float(v)) for v in rng.uniform(low, high)]
        rest = {t: sp.Rational(base[j].numerator, base[j].denominator) for j, t in enumerate(spec.symbols) if j != i}
        try:
            roots = sp.solve(g.xreplace(rest), s) if g.is_polynomial(s) else []
        except (NotImplementedError, TypeError, ValueError):
            roots = []
        for r in roots[:2]:
            if not (r.is_real and r.is_finite):
                continue
            f = float(r)
            for v in (f, float(np.nextafter(f, -np.inf)), float(np.nextafter(f, np.inf))):
                if low[i] <= v <= high[i]:
                    row = list(base)
                    row[i] = Fraction(v)
                    rows.append(row)
            if r.is_Rational and low[i] <= r <= high[i]:
                row = list(base)
                row[i] = Fraction(int(r.p), int(r.q))
                rows.append(row)
    if spec.relations:
        rows = [_on_circle(spec, row) for row in rows]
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
    found = []
    for ob, res in zip(_obligations(spec, rescale), result.obligations):
        if res.verdict != PROVED:
            continue
        counts.proved += 1
        for p in points:
            if exact_violation(spec, ob.kind, ob.dim, p):
                found.append(
                    f"{res.name} proved but violated at {dict((k.name, str(v)) for k, v in p.items())}: {spec!r}"
                )
                break
    counts.false_proofs += found
    return found


# -- generated specs ---------------------------------------------------------------------------------
def spec_strategy() -> Any:
    """hypothesis strategy of (Spec, rescaler) pairs built from the constructs users write."""
    import sympy as sp
    from hypothesis import strategies as st

    x, y = sp.symbols("x y", real=True)
    c, s = sp.symbols("c s", real=True)

    @st.composite
    def build(draw: Any) -> tuple[Spec, str]:
        circle = draw(st.booleans()) and draw(st.booleans())
        syms = (c, s) if circle else (x, y)
        scale = 1 if circle else draw(st.sampled_from([1, 1, 1, sp.Rational(1, 10**6), 10**6]))
        number = st.fractions(-3, 3, max_denominator=8).map(lambda f: sp.Rational(f.numerator, f.denominator))
        threshold = st.one_of(number, number.map(lambda v: v + sp.Rational(1, 10**9)))

        def leaf() -> Any:
            return st.one_of(number, st.sampled_from(syms).map(lambda v: v / scale))

        def compound() -> Any:
            """Condition sides beyond a leaf: sums of two dims, Abs / Min / Max, a product (nonlinear)."""
            var = st.sampled_from(syms).map(lambda v: v / scale)
            return st.one_of(
                st.builds(lambda a, b: a + b, var, leaf()),
                st.builds(lambda a, b: a - 2 * b, var, var),
                st.builds(lambda a, b: sp.Abs(a + b), var, leaf()),
                st.builds(safe(sp.Min), var, leaf()),
                st.builds(safe(sp.Max), var, leaf()),
                st.builds(lambda a, b: a * b, var, var),
            )

        def cond(e: Any) -> Any:
            rel = st.sampled_from([sp.Lt, sp.Le, sp.Gt, sp.Ge, sp.Lt, sp.Le, sp.Gt, sp.Ge, sp.Eq, sp.Ne])
            atom = st.builds(lambda r, a, t: r(a, t), rel, st.one_of(e, e, compound()), threshold).filter(
                lambda c: c not in (sp.S.true, sp.S.false)
            )
            return st.one_of(
                atom,
                st.builds(lambda p, q: sp.And(p, q), atom, atom),
                st.builds(lambda p, q: sp.Or(p, q), atom, atom),
                st.builds(sp.Not, atom),
            )

        def safe(fn: Any) -> Any:
            """fn(a, ...) or a when sympy refuses (a constant power that is complex, an incomparable Min)."""

            def apply(a: Any, *rest: Any) -> Any:
                try:
                    out = fn(a, *rest)
                except (TypeError, ValueError):
                    return a
                return out if out.is_real is not False and not out.has(sp.I, sp.nan, sp.zoo) else a

            return apply

        def power(a: Any, k: Any) -> Any:
            return a**k if a.free_symbols else a

        def piecewise(pieces: list, default: Any) -> Any:
            """Piecewise with gaps (no default: no case may match) and overlaps (earlier cases win)."""
            try:
                return sp.Piecewise(*pieces, *([(default, True)] if default is not None else []))
            except (TypeError, ValueError):
                return pieces[0][0]

        def extend(inner: Any) -> Any:
            pieces = st.lists(st.tuples(inner, cond(leaf())), min_size=1, max_size=3)
            return st.one_of(
                st.builds(safe(lambda a, b: a + b), inner, inner),
                st.builds(safe(lambda a, k: k * a), inner, number),
                st.builds(safe(sp.Min), inner, inner),
                st.builds(safe(sp.Max), inner, inner),
                st.builds(safe(sp.Abs), inner),
                st.builds(safe(lambda a, b: a / (1 + b * b)), inner, inner),
                st.builds(safe(lambda a, b: a / b), inner, inner),
                st.builds(safe(power), inner, st.sampled_from([2, 3, -1])),
                st.builds(
                    safe(power),
                    inner,
                    st.sampled_from([sp.Rational(1, 2), sp.Rational(1, 3), sp.Rational(-1, 3), sp.Rational(2, 3)]),
                ),
                st.builds(piecewise, pieces, st.one_of(st.none(), inner)),
            )

        expr = st.recursive(leaf(), extend, max_leaves=6)
        lower, upper = draw(expr), draw(expr)
        rescale = draw(st.sampled_from(["lin", "clip", "pwl", "hyp"]))
        anchor = [draw(expr)] if rescale in ("pwl", "hyp") else None
        bound = draw(st.sampled_from([1, 3, 100]))
        box = [-1, 1] if circle else sorted(draw(st.lists(number, min_size=2, max_size=2, unique=True)))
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
