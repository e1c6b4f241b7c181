"""The goal solver: an obligation's violation as goals, decided by exact decomposition, regions + LP, or z3."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.check.as_run import FloatDecided
from sdab_verify.check.context import _Context, budget_clock
from sdab_verify.check.falsify import _confirm
from sdab_verify.check.forms import _UNDEF, _Atom, _sp, _undefined_value
from sdab_verify.check.lp import _decide_affine, _single_variable
from sdab_verify.check.obligations import _Obligation
from sdab_verify.check.regions import (
    _Budget,
    _leaf_atoms,
    _Region,
    _RegionSplitter,
    _subs,
)
from sdab_verify.check.z3enc import _z3_decide

if TYPE_CHECKING:
    from sdab_verify.spec import Spec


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
                rest = sp.Add(*(args[:i] + args[i + 1 :]))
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
    elif isinstance(e, FloatDecided):  # a free truth value: z3 decides it (every region would split on it)
        ok = False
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


@dataclass(frozen=True)
class _Goal:
    """Find a state with all guards true, every ``D op 0`` (op in <, <=, ==) and the context
    expressions defined -- or, when ``undefined`` is set, a state where it is undefined."""

    guards: tuple = ()
    rels: tuple = ()
    context: tuple = ()
    undefined: Any = None


def _obligation_goals(ob: _Obligation, spec: Spec) -> list[_Goal]:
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
    return [
        _Goal(rels=((a - l, "<"),), context=ctx_),
        _Goal(rels=((h - a, "<"),), context=ctx_),
        _Goal(rels=((l - a, "=="), (a - h, "<")), context=ctx_),
        _Goal(rels=((h - a, "=="), (l - a, "<")), context=ctx_),
    ]


#: functions that map an infinite argument to a finite value (exp(-inf) = 0, atan(inf) = pi/2, ...)
_ABSORBING = ("Min", "Max", "exp", "atan", "tanh", "sign")
#: functions defined for every real argument (besides the structural Add, Mul, Abs, Min, Max)
_TOTAL = ("exp", "sin", "cos", "tanh", "atan", "floor", "ceiling", "sign", "Abs", "Min", "Max", "FloatJump")


def _partial(e: Any) -> bool:
    """Can ``e`` be undefined at some real state (syntactically: a division, a root, a log, ...)?"""
    import sympy as sp

    for node in sp.preorder_traversal(e):
        if _undefined_value(node):
            return True
        if node.is_Pow and not (node.exp.is_Integer and node.exp > 0) and not node.base.is_positive:
            return True  # 1/u, sqrt(u), u**(1/3), (-2)**u
        if isinstance(node, sp.Piecewise):
            if node.args[-1].cond is not sp.S.true:
                return True  # its parts are traversed next
        elif isinstance(node, sp.Function) and type(node).__name__ not in _TOTAL and not node.is_number:
            return True
    return False


def _finite_where_undefined(e: Any, absorbed: bool = False) -> str | None:
    """Why the evaluator may compute a finite ``e`` at a state where ``e`` is undefined in exact
    arithmetic, or None: a condition on a value that can be undefined (NaN and ±inf compare, the
    evaluator picks a case), or an infinity (a division by zero, log 0) under a function that
    makes it finite again."""
    import sympy as sp

    if e.is_Atom:
        return None
    if isinstance(e, sp.Piecewise):
        for v, c in e.args:
            for rel in c.atoms(sp.core.relational.Relational):
                if _partial(rel.lhs) or _partial(rel.rhs):
                    return (
                        f"the condition {rel} compares a value that can be undefined, where the evaluator still "
                        "picks a case (NaN < 2 is False): proved only once well-defined is proved"
                    )
            found = _finite_where_undefined(v, absorbed)
            if found is not None:
                return found
        return None
    if e.is_Pow and e.exp == 0 and _partial(e.base):  # an unevaluated u**0: nan**0 = inf**0 = 1 in numpy
        return f"{e} is 1 in the evaluator where its base is undefined (nan**0 = 1): proved only once well-defined is proved"
    infinite = (e.is_Pow and not e.exp.is_positive and not (e.base.is_number and e.base != 0)) or (
        isinstance(e, sp.log) and not e.args[0].is_number
    )
    if infinite and absorbed:
        return (
            f"{e} is infinite where it is undefined and the evaluator makes it finite again (min(1/2, 1/0) = 1/2): "
            "proved only once well-defined is proved"
        )
    absorbs = absorbed or type(e).__name__ in _ABSORBING or (e.is_Pow and not e.exp.is_positive)
    for a in e.args:
        found = _finite_where_undefined(a, absorbs)
        if found is not None:
            return found
    return None


def _nan_by_rounding(e: Any) -> str | None:
    """Why a condition of ``e`` may compare a NaN at a state where its sides are defined exactly, or
    None: a root, log or non-integer power of a base the evaluator can round below 0 (``sqrt(x**2 -
    2*x*y + y**2)`` is NaN for x ≈ y in floats). NaN >= 0 is False: the evaluator takes another case,
    though ``well-defined`` is proved -- exactly, the base is a square."""
    import sympy as sp

    for pw in e.atoms(sp.Piecewise):
        for _, c in pw.args:
            for rel in c.atoms(sp.core.relational.Relational):
                for node in sp.preorder_traversal(rel):
                    rooted = (node.is_Pow and not node.exp.is_Integer) or isinstance(node, sp.log)
                    base = node.args[0] if rooted else None
                    if rooted and not (_sign_exact(base) or _float_nonnegative(base)):
                        return (
                            f"the condition {rel} takes a root or log of {base}, which floats can round below 0 "
                            "where it is >= 0 exactly (NaN compares False: the evaluator takes another case)"
                        )
    return None


def _sign_exact(u: Any) -> bool:
    """Does the float value of ``u`` have the sign of its exact value (or 0 by underflow) wherever
    both are defined? Observations and doubles are exact, one rounded +/- of two of them keeps the
    sign, and so do products, quotients, powers, roots, Abs, exp, Min and Max of such terms."""
    import sympy as sp

    def exact_float(a: Any) -> bool:
        if a.is_Mul and len(a.args) == 2 and a.args[0] == -1:
            a = a.args[1]
        return a.is_Symbol or (a.is_Rational and sp.Rational(float(a)) == a)

    if u.is_Symbol or u.is_Number or isinstance(u, (sp.Abs, sp.exp)):
        return True
    if u.is_Add:
        return len(u.args) == 2 and all(exact_float(a) for a in u.args)
    if u.is_Pow:
        return u.exp.is_Rational and ((u.exp.is_Integer and u.exp.is_even) or _sign_exact(u.base))
    if u.is_Mul or isinstance(u, (sp.Min, sp.Max)):
        return all(_sign_exact(a) for a in u.args)
    return False


def _underflow_in_condition(e: Any) -> str | None:
    """Why a condition of ``e`` may compare with 0 a product that underflows to 0 in floats, or None.

    ``x*y*z <= 0`` is false exactly for x, y, z > 0 and true in floats where x*y underflows
    (x = y = 1e-200, z = 1): the state space of that band is wide, not one ulp around the threshold.
    One rounded product of two observations is compared as it runs (:mod:`~sdab_verify.check.as_run`,
    ``x*y <= 2**-1075``); any other product, quotient or power of observations compared with 0 is
    not modelled."""
    import sympy as sp

    from sdab_verify.check.as_run import rounded_once

    for pw in e.atoms(sp.Piecewise):
        for _, c in pw.args:
            for rel in c.atoms(sp.core.relational.Relational):
                for side, other in ((rel.lhs, rel.rhs), (rel.rhs, rel.lhs)):
                    if other == 0 and not rounded_once(side) and _reaches_a_product(side):
                        return (
                            f"the condition {rel} compares with 0 a product that can underflow to 0 in floats "
                            "where it is not 0 exactly (the prover does not model underflow)"
                        )
    return None


def _reaches_a_product(side: Any) -> bool:
    """Is the value of ``side`` that of a nonlinear monomial at some state -- the monomial itself, or
    one passed on unchanged by Min, Max, Abs, a negation or a Piecewise value (``Max(x*y, z)``)?"""
    import sympy as sp

    if _nonlinear_monomial(side):
        return True
    if isinstance(side, (sp.Min, sp.Max, sp.Abs)):
        return any(_reaches_a_product(a) for a in side.args)
    if isinstance(side, sp.Piecewise):
        return any(_reaches_a_product(v) for v, _ in side.args)
    if side.is_Mul and len(side.args) == 2 and side.args[0] == -1:
        return _reaches_a_product(side.args[1])
    return False


def _nonlinear_monomial(p: Any) -> bool:
    """A product, quotient or integer power (|k| >= 2) of non-constant factors (``x*y``, ``x/y``, ``x**3``)."""
    import sympy as sp

    if isinstance(p, sp.Abs):
        p = p.args[0]
    factors = [a for a in (p.args if p.is_Mul else (p,)) if not a.is_number]
    powers = [a for a in factors if a.is_Pow and a.exp.is_Integer and abs(int(a.exp)) >= 2]
    return len(factors) >= 2 or bool(powers)


def _float_nonnegative(u: Any) -> bool:
    """Is the float value of ``u`` >= 0 (or NaN) at every state, by its structure? Squares, Abs, exp,
    roots and nonnegative constants are, and so are their sums and products (``x**2 + y**2 + 1``)."""
    if u.is_Rational:
        return u >= 0
    if u.is_Pow:
        if not u.exp.is_Rational:  # a symbolic exponent: (-2)**y is -8 at y = 3
            return False
        return (u.exp.is_Integer and u.exp.is_even) or not u.exp.is_Integer or _float_nonnegative(u.base)
    if isinstance(u, (_sp().Abs, _sp().exp)):
        return True
    if u.is_Add or u.is_Mul:
        return all(_float_nonnegative(a) for a in u.args)
    return False


def _power_domain_goals(guards: tuple, base: Any, exp: Any) -> list[_Goal]:
    """Goals for the states where ``base**exp`` is undefined in real semantics (NaN or inf in numpy).

    A negative integer exponent divides by ``base``; any other constant exponent (odd denominators
    too: sympy's ``(-8)**(1/3)`` is complex, numpy's is NaN) needs ``base >= 0``, and ``base > 0``
    when negative. A symbolic exponent is over-approximated: ``base < 0``, or ``base = 0`` with
    ``exp <= 0`` (a witness that the float evaluator does not reproduce is reported as unknown)."""
    if exp.is_Integer:
        return [_Goal(guards, ((base, "=="),))]
    if exp.is_number:
        return [_Goal(guards, ((base, "<" if exp.is_positive else "<="),))]
    return [_Goal(guards, ((base, "<"),)), _Goal(guards, ((base, "=="), (exp, "<=")))]


class _GoalSolver:
    """Decides goals exactly: monotone / case decomposition first (Min, Max, Piecewise on top of a
    violation split into smaller goals, exactly), then a region split + exact LP for piecewise-
    affine goals, z3 for the rest. Every witness is confirmed on the full obligation."""

    def __init__(self, ctx: _Context, spec: Spec, ob: _Obligation, z3_timeout_ms: int, budget: int) -> None:
        self.ctx, self.spec, self.ob = ctx, spec, ob
        self.z3_timeout_ms, self.budget = z3_timeout_ms, budget
        #: every method that decided a part of this obligation, in order (cached proofs included)
        self._method_log: list[str] = []
        self.unknown: list[str] = []
        self.regions = 0
        self._memo: dict[_Goal, tuple[str, Any]] = {}
        self._pwa: dict[Any, bool] = {}
        #: set once well-defined is proved for this dim: definedness side conditions are vacuous
        self.assume_defined = False
        self.time_budget = 20.0
        self.deadline = budget_clock() + self.time_budget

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
        hidden = self._nan_in_condition()  # well-defined too: the case taken instead may be undefined
        if hidden is None and not self.assume_defined and self.ob.kind != "well-defined":
            hidden = self._undefined_but_finite()
        if hidden is not None:
            return "unknown", hidden
        if budget_clock() > self.deadline:
            return "unknown", f"time budget of {self.time_budget:g} s per obligation exhausted"
        key = (goal, self.assume_defined)
        if key in self.ctx.proved_goals:  # unsat does not depend on the obligation
            self._method_log.extend(self.ctx.proved_goals[key])  # label: the methods that proved it
            return "proved", None
        if goal not in self._memo:
            start = len(self._method_log)
            self._memo[goal] = self._solve(goal)
            if self._memo[goal][0] == "proved":
                self.ctx.proved_goals[key] = tuple(self._method_log[start:])
        return self._memo[goal]

    def _undefined_but_finite(self) -> str | None:
        """Why "holds wherever the bounds are defined" would skip states at which the bounds that
        run are defined (None when it does not): the goals leave out the states where a bound is
        undefined in exact arithmetic, which is sound only where the evaluator then computes a
        non-finite bound (the guard refuses it). Until well-defined[d] is proved (no such state),
        a condition with a side that can be undefined (NaN < 2 is False: the evaluator takes the
        next case) and a division by zero under Min / Max / atan / ... (min(1/2, 1/0) = 1/2) leave
        the bound finite there."""
        if not hasattr(self, "_hidden"):
            d, spec = self.ob.dim, self.spec
            exprs = [spec.lower[d], spec.upper[d]]
            if self.ob.anchored and spec.anchor_exprs is not None:
                exprs.append(spec.anchor_exprs[d])
            self._hidden = next(filter(None, (_finite_where_undefined(e) for e in exprs)), None)
        return self._hidden

    def _nan_in_condition(self) -> str | None:
        """Why a condition of this dim's bounds may compare a NaN of rounding (:func:`_nan_by_rounding`)
        or a product that underflows (:func:`_underflow_in_condition`) -- also once well-defined is
        proved, which is exact -- or None."""
        if not hasattr(self, "_rounded"):
            d, spec = self.ob.dim, self.spec
            exprs = [spec.lower[d], spec.upper[d]]
            if self.ob.anchored and spec.anchor_exprs is not None:
                exprs.append(spec.anchor_exprs[d])
            reasons = (_nan_by_rounding(e) or _underflow_in_condition(e) for e in exprs)
            self._rounded = next(filter(None, reasons), None)
        return self._rounded

    def _float_decided(self) -> Any:
        """A condition of this dim's bounds whose truth value the prover leaves free
        (:class:`~sdab_verify.check.as_run.FloatDecided`), or None."""
        d, spec = self.ob.dim, self.spec
        exprs = [spec.lower[d], spec.upper[d]] + ([spec.anchor_exprs[d]] if spec.anchor_exprs is not None else [])
        return next((c for e in exprs for c in sorted(e.atoms(FloatDecided), key=str)), None)

    @property
    def methods(self) -> set[str]:
        """The methods that decided this obligation's goals."""
        return set(self._method_log)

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
                subs += [
                    _Goal(guards + tuple(sp.Not(p) for p in previous), undefined=side)
                    for rel in c.atoms(sp.core.relational.Relational)
                    for side in (rel.lhs, rel.rhs)
                    if not side.is_Atom
                ]
                subs.append(_Goal(guards + tuple(sp.Not(p) for p in previous) + (c,), undefined=v))
                previous.append(c)
                if c is sp.S.true:
                    break
            else:
                subs.append(_Goal(guards + tuple(sp.Not(p) for p in previous), undefined=_UNDEF))
            return self.any_of(subs)
        subs = [_Goal(guards, undefined=a) for a in e.args if not a.is_Atom or _undefined_value(a)]
        if e.is_Pow and not (e.exp.is_Integer and e.exp.is_nonnegative):
            subs += _power_domain_goals(guards, e.base, e.exp)
        elif isinstance(e, sp.log):
            subs.append(_Goal(guards, ((e.args[0], "<="),)))
        elif isinstance(e, sp.Function) and type(e).__name__ not in _TOTAL:
            return "unknown", f"definedness of {type(e).__name__} is not modelled"
        return self.any_of(subs)

    # -- violations -----------------------------------------------------------------------------
    def _violation(self, goal: _Goal) -> tuple[str, Any]:
        import sympy as sp

        exprs = self._exprs(goal)
        if all(e is None or _is_pwa(e, self.ctx, self._pwa) for e in exprs):
            result = self._by_regions(goal, exprs)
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
        for k, ((_D, op), P) in enumerate(zip(rels, [_push(D, sp.Max) for D, _ in rels])):
            if isinstance(P, sp.Max) and op != "==":
                others = rels[:k] + rels[k + 1 :]
                return self.solve(_Goal(goal.guards, tuple(others + [(a, op) for a in P.args]), goal.context))
        # 2. OR over the cases of a Piecewise on top of a violation (substituted everywhere)
        for D, _ in rels:
            node = _top_piecewise(D)
            if node is not None:
                return self.any_of(self._piecewise_cases(goal, node))
        # 3. Min(d_i) = 0 iff some d_i = 0 and every d_j >= 0 (Max: every d_j <= 0)
        for k, ((_D, op), P) in enumerate(zip(rels, [_push(_push(D, sp.Min), sp.Max) for D, _ in rels])):
            if isinstance(P, (sp.Min, sp.Max)) and op == "==":
                others = rels[:k] + rels[k + 1 :]
                sign = -1 if isinstance(P, sp.Min) else 1
                return self.any_of(
                    [
                        _Goal(
                            goal.guards,
                            tuple(others + [(a, "==")] + [(sign * b, "<=") for b in P.args if b is not a]),
                            goal.context,
                        )
                        for a in P.args
                    ]
                )
        # 4. OR: Min(d_i) < 0 iff some d_i < 0 (the other d_j must be defined)
        for k, ((_D, op), P) in enumerate(zip(rels, [_push(D, sp.Min) for D, _ in rels])):
            if isinstance(P, sp.Min) and op != "==":
                others = rels[:k] + rels[k + 1 :]
                return self.any_of(
                    [
                        _Goal(
                            goal.guards,
                            tuple(others + [(a, op)]),
                            goal.context + tuple(b for b in P.args if b is not a),
                        )
                        for a in P.args
                    ]
                )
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
        splitter = _RegionSplitter(self.ctx, self.budget, self.deadline)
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
            if budget_clock() > self.deadline:  # an LP per region: thousands of regions take long
                return "unknown", f"time budget of {self.time_budget:g} s per obligation exhausted"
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
            self._method_log.append(info + (" (relations over-approximated by the box)" if self.spec.relations else ""))
            return "proved", None
        if status == "point":
            cex = _confirm(self.spec, self.ob, [info], self.ctx, keep=_atom_vars(atoms, self.ctx))
            if cex is not None:
                cex["found_by"] = (
                    "region witness ("
                    + ("LP" if not all(_single_variable(a) for a in atoms) else "exact interval")
                    + ")"
                )
                return "cex", cex
        # an uncertain certificate, or a witness that is not a real state: z3 decides exactly
        return self._by_z3(goal, _sp().S.true, atoms)

    def _by_z3(self, goal: _Goal, G: Any, atoms: tuple, extra: Sequence[Any] = ()) -> tuple[str, Any]:
        import sympy as sp

        booleans = [G] if G is not sp.S.true else []
        booleans += [sp.Eq(e, 1) for e in extra]
        rels = [] if atoms else list(goal.rels)
        defined = [] if self.assume_defined else [D for D, _ in goal.rels] + [e for e in goal.context if e is not None]
        remaining_ms = int(1000 * (self.deadline - budget_clock()))
        if remaining_ms <= 0:
            return "unknown", f"time budget of {self.time_budget:g} s per obligation exhausted"
        status, info = _z3_decide(
            self.ctx,
            atoms,
            booleans=booleans,
            rels=rels,
            relations=True,
            defined_exprs=defined,
            timeout_ms=min(self.z3_timeout_ms, remaining_ms),
        )
        if status == "empty":
            self._method_log.append(info + (" (with the relations)" if self.spec.relations else ""))
            return "proved", None
        if status == "point":
            floats = np.array([float(v) for v in info])
            cex = _confirm(self.spec, self.ob, [floats], self.ctx, keep=_atom_vars(atoms, self.ctx))
            if cex is not None:
                cex["found_by"] = "z3 model"
                return "cex", cex
            point = {n: str(v) for n, v in zip(self.spec.obs_names, info)}
            free = self._float_decided()
            if free is not None:  # the witness may rest on a truth value the evaluator never takes
                return "unknown", (
                    f"not proved for either float decision of the condition {free.args[0]} (the evaluator rounds its "
                    f"sides; the prover does not model that rounding), and the state {point} does not show a violation"
                )
            return "unknown", f"exact violation at {point} is not reproduced by the floating-point evaluator"
        return "unknown", str(info)


def _atom_vars(atoms: Sequence[_Atom], ctx: _Context) -> set[int]:
    out: set[int] = set()
    for a in atoms:
        for s in a.expr.free_symbols:
            if s in ctx.symbols:
                out.add(ctx.symbols.index(s))
    return out
