"""The region splitter: piecewise-affine expressions split into regions on which they are Piecewise/Min/Max/Abs-free."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from sdab_verify.check.as_run import FloatJump
from sdab_verify.check.context import _Context, budget_clock
from sdab_verify.check.forms import _UNDEF, _Atom, _undefined_value
from sdab_verify.check.lp import _decide_affine


@dataclass
class _Region:
    atoms: tuple[_Atom, ...]
    leaves: tuple[Any, ...]  # (a_L, a_U, a_0 or None) with splittable constructs removed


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
    return {
        "StrictLessThan": sign_d < 0,
        "LessThan": sign_d <= 0,
        "StrictGreaterThan": sign_d > 0,
        "GreaterThan": sign_d >= 0,
        "Equality": sign_d == 0,
        "Unequality": sign_d != 0,
    }[kind]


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

    def __init__(self, ctx: _Context, budget: int = 20000, deadline: float = math.inf) -> None:
        self.ctx = ctx
        self.budget = budget
        self.count = 0
        #: budget_clock() after which the split gives up (:class:`_Budget`): the node budget
        #: alone let one obligation run 31 s of LPs against a 10 s time budget (a Min of 40 forms)
        self.deadline = deadline

    def feasible(self, atoms: tuple[_Atom, ...]) -> bool:
        """False only when the affine part is *proved* empty (exactly); else True (keep)."""
        key = frozenset(atoms)
        cache = self.ctx._feasible_cache
        if key not in cache:
            if budget_clock() > self.deadline:
                raise _Budget()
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
        if self.count > self.budget or budget_clock() > self.deadline:
            raise _Budget()
        exprs = tuple(None if e is None else _propagate_undefined(e) for e in exprs)
        split = _next_split(exprs, self.ctx)
        if split is None:
            yield _Region(atoms, exprs)
            return
        kind, payload = split
        if kind == "form":
            g = _form_expr(payload, self.ctx)
            rels = {
                rel: _form(rel, self.ctx)
                for e in exprs
                if e is not None
                for rel in e.atoms(sp.core.relational.Relational)
            }
            same = {rel: f[1] for rel, f in rels.items() if f is not None and f[0] == payload}
            for sign, conj in ((-1, [(g, "<0")]), (0, [(g, "==0")]), (1, [(g, ">0")])):
                extended = atoms + tuple(a for a in _leaf_atoms(self.ctx, conj)[0] if a not in atoms)
                if not self.feasible(extended):
                    continue
                mapping = {
                    rel: sp.true if _truth(rel, sign * (1 if c0 > 0 else -1)) else sp.false for rel, c0 in same.items()
                }
                yield from self.regions(tuple(None if e is None else _subs(e, mapping) for e in exprs), extended)
            return
        for cond, replacement in _split_cases(payload):
            for extended in self.sat(cond, atoms):
                replaced = tuple(None if e is None else _subs(e, {payload: replacement}) for e in exprs)
                yield from self.regions(replaced, extended)


def _propagate_undefined(e: Any) -> Any:
    """``e`` with undefinedness (``_UNDEF``, sympy's ``nan`` for a Piecewise left with no true case)
    propagated through the operations that are strict in it (arithmetic, Min/Max, functions), but
    not out of a Piecewise branch: whether that branch is taken depends on the region. So a ``nan``
    in a branch that is never selected does not make the expression undefined."""
    import sympy as sp

    if _undefined_value(e):
        return _UNDEF
    if e.is_Atom or not e.args or not e.has(_UNDEF, sp.nan, sp.zoo):
        return e
    if isinstance(e, sp.Piecewise):
        pieces = [(_propagate_undefined(v), c) for v, c in e.args]
        if all(v is _UNDEF for v, _ in pieces):
            return _UNDEF
        return sp.Piecewise(*pieces, evaluate=False)
    if isinstance(e, sp.logic.boolalg.Boolean):
        return e  # conditions: undefined sides are handled by the definedness goals
    args = [_propagate_undefined(a) for a in e.args]
    if any(a is _UNDEF for a in args):
        return _UNDEF
    return e.func(*args, evaluate=False) if isinstance(e, (sp.Min, sp.Max)) else e.func(*args)


class _Budget(Exception):
    pass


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


#: (expression, mapping) -> :func:`_subs`'s result, across goals: the float32 part of non-empty asks
#: a dozen goals about the same bounds, each split on the same forms (pendulum's 2.7 s were mostly
#: sympy rebuilding the same And / Piecewise conditions); cleared when it grows past _SUBS_CACHE_SIZE
_SUBS_CACHE: dict = {}
_SUBS_CACHE_SIZE = 1 << 16


def _subs(expr: Any, mapping: dict) -> Any:
    """xreplace that rebuilds Min/Max unevaluated (sympy's Min/Max simplification is quadratic
    and very slow on large arguments); everything else (Piecewise, And, ...) evaluates. A pure
    function of (expr, mapping), so its results are cached (:data:`_SUBS_CACHE`)."""
    if not mapping or expr.is_Atom:
        return mapping.get(expr, expr) if mapping else expr
    key = (expr, frozenset(mapping.items()))
    found = _SUBS_CACHE.get(key)
    if found is None:
        if len(_SUBS_CACHE) >= _SUBS_CACHE_SIZE:
            _SUBS_CACHE.clear()
        found = _SUBS_CACHE[key] = _replace(expr, mapping, {})
    return found


def _replace(expr: Any, mapping: dict, memo: dict) -> Any:
    """:func:`_subs` itself, with ``memo`` for the subexpressions shared within one expression."""
    import sympy as sp

    if expr in mapping:
        return mapping[expr]
    if expr.is_Atom or not expr.args or isinstance(expr, FloatJump):  # opaque: its float value is the node's
        return expr
    if expr in memo:
        return memo[expr]
    args = [_replace(a, mapping, memo) for a in expr.args]
    if all(a is b for a, b in zip(args, expr.args)):
        out = expr
    elif isinstance(expr, (sp.Min, sp.Max)):
        out = expr.func(*args, evaluate=False)
    else:
        out = expr.func(*args)
    memo[expr] = out
    return out
