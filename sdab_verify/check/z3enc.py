"""sympy -> z3 (exact linear / nonlinear real arithmetic) with definedness tracked per term."""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction
from typing import Any

from sdab_verify.check.as_run import FloatDecided
from sdab_verify.check.context import _Context
from sdab_verify.check.forms import _UNDEF, _Atom, _frac

#: the largest |integer exponent| encoded (as a product): u**(10**7) took minutes and GBs to build
_MAX_POWER = 64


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
        if e is _UNDEF or e is sp.nan or e is sp.zoo:  # no Piecewise case matches: undefined here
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
            if exp.is_Integer and abs(int(exp)) > _MAX_POWER:  # hostile input: bound the encoding's size
                raise _Unsupported(f"power {e.base}**{exp} (integer exponents up to {_MAX_POWER})")
            if exp == 0:  # an unevaluated x**0: 1, as the evaluator runs it
                return self.num(1), bdef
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
        if isinstance(c, FloatDecided):  # a free truth value, one per comparison; its sides must be defined
            if c not in self._cache:
                self._count += 1
                rel = c.args[0]
                sides = [self.term(s)[1] for s in (rel.lhs, rel.rhs)] if rel.is_Relational else []
                self._cache[c] = (z3.Bool(f"float_decided{self._count}"), z3.And(sides) if sides else z3.BoolVal(True))
            return self._cache[c]
        if c.is_Relational:
            (l, ldef), (r, rdef) = self.term(c.lhs), self.term(c.rhs)
            ops = {
                "StrictLessThan": l < r,
                "LessThan": l <= r,
                "StrictGreaterThan": l > r,
                "GreaterThan": l >= r,
                "Equality": l == r,
                "Unequality": l != r,
            }
            return ops[type(c).__name__], z3.And(ldef, rdef)
        raise _Unsupported(f"condition {c}")

    def atom(self, a: _Atom) -> tuple[Any, Any]:
        t, d = self.term(a.expr)
        return (t < 0 if a.strict else t <= 0), d


class _Unsupported(Exception):
    pass


def _z3_decide(
    ctx: _Context,
    atoms: Sequence[_Atom],
    *,
    booleans: Sequence[Any] = (),
    rels: Sequence[tuple[Any, str]] = (),
    relations: bool,
    defined_exprs: Sequence[Any] = (),
    timeout_ms: int = 10000,
) -> tuple[str, Any]:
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
            for rel, slack in zip(ctx.spec.relations, relation_slacks(ctx)):
                if slack is None:
                    continue  # no bound on its float residual: the box alone (sound, weaker)
                t, d = enc.term(rel)
                constraints += [t <= enc.num(slack), t >= -enc.num(slack), d]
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


#: the residual of a relation at the env's own (float64) state before the cast to the observation
#: dtype: an assumption about the env (libm's cos² + sin² - 1 is ~1e-16), far above float64 rounding
ENV_RESIDUAL = Fraction(1, 2**30)


def relation_slacks(ctx: _Context) -> list[Fraction | None]:
    """Per relation r, a bound on |r| at every state the env emits, or None (no bound: not used).

    The env emits its state rounded to the observation dtype, which satisfies a relation only
    approximately: (cos θ, sin θ) in float32 has cos² + sin² - 1 up to ~2.4e-7, so a proof that
    needs the relation exactly (x > 3/5 iff y < 4/5 on the circle) fails at float32 states (both
    rounded up). By the mean value theorem, |r(x̃)| <= |r(x)| + Σ_i max|∂r/∂x_i| · |x̃_i - x_i| on the
    box widened by the rounding, with |x̃_i - x_i| <= u·|x_i| + the smallest subnormal of the dtype
    and |r(x)| <= :data:`ENV_RESIDUAL` at the env's own state."""
    import numpy as np
    import sympy as sp

    from sdab_verify.check.float_order import magnitude_bound

    if getattr(ctx, "_relation_slacks", None) is not None and ctx._relation_slacks[0] == ctx.dtypes[1]:
        return ctx._relation_slacks[1]
    dtype = np.dtype(ctx.dtypes[1])
    if np.issubdtype(dtype, np.floating):
        info = np.finfo(dtype)
        u, tiny = Fraction(float(info.eps)) / 2, Fraction(float(info.smallest_subnormal))
    else:  # an integer observation is exact (the env's own residual remains)
        u, tiny = Fraction(0), Fraction(0)
    steps = [u * max(abs(lo), abs(hi)) + tiny for lo, hi in zip(ctx.box_low, ctx.box_high)]
    low = [lo - h for lo, h in zip(ctx.box_low, steps)]
    high = [hi + h for hi, h in zip(ctx.box_high, steps)]
    out: list[Fraction | None] = []
    for rel in ctx.spec.relations:
        slack: Fraction | None = ENV_RESIDUAL
        for i, s in enumerate(ctx.symbols):
            if slack is None or not rel.has(s):
                continue
            gradient = magnitude_bound(sp.diff(rel, s), ctx.symbols, low, high)
            slack = None if gradient is None else slack + gradient * steps[i]
        out.append(slack)
    ctx._relation_slacks = (ctx.dtypes[1], out)
    return out
