"""The public entry points :func:`check` and :func:`check_all`."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from sdab_verify.check.as_run import ProverSpec
from sdab_verify.check.context import _Context, budget_clock
from sdab_verify.check.dtype_gap import dtype_gap
from sdab_verify.check.environment import compare_environment
from sdab_verify.check.falsify import _falsify
from sdab_verify.check.float_order import ordered_as_run
from sdab_verify.check.goals import _GoalSolver, _obligation_goals
from sdab_verify.check.obligations import DEFAULT_ACTION_DTYPE, _key, _Obligation, _obligations
from sdab_verify.check.results import CheckResult, ObligationResult
from sdab_verify.check.z3enc import _z3_decide
from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED, RESCALERS, UNKNOWN


def check(
    spec: Spec | str,
    rescale: str | None = None,
    *,
    seed: int = 0,
    falsify: bool = True,
    z3_timeout_ms: int = 5000,
    region_budget: int = 2000,
    time_budget: float = 10.0,
    env: bool | None = None,
    _shared: dict | None = None,
) -> CheckResult:
    """Prove or refute a spec's obligations for every state of its declared domain.

    :param spec: a loaded spec, a shipped name, or a path ``file.py[:NAME]``.
    :param rescale: ``lin`` | ``pwl`` | ``hyp`` | ``clip``, or None for the obligations of all four
        (anchor obligations then named ``anchor-feasible-pwl[d]`` / ``anchor-feasible-hyp[d]``).
    :param seed: seed of the falsifier (random and hypothesis states).
    :param falsify: run the falsifier first (counterexamples fast, and a cross-check of proofs).
    :param z3_timeout_ms: per-query z3 time limit; a timeout gives ``unknown``.
    :param region_budget: split nodes per piecewise-affine goal before z3 takes over the goal.
    :param time_budget: CPU seconds of this process per obligation (not wall-clock: a verdict must not
        depend on the machine's load); when spent, the verdict is ``unknown``.
    :param env: compare the spec with ``gymnasium.make(env_id, **env_kwargs)``: True (``sdab
        check``'s default) requires the env; None compares only when the id is registered; False skips.
    :param _shared: a dict reused across calls for the *same* spec (``check_all``): falsification
        and verdicts of obligations that several rescalers share are computed once.
    :returns: a :class:`CheckResult` (``exit_code`` 0 when every obligation is proved).
    :raises SdabError: unknown rescaler, an empty domain, a spec that does not match its env
        (exit 2); :class:`SpecError` for a malformed spec.

    >>> result = check("pendulum-stabilize", "lin", env=False)
    >>> result.exit_code, [o.verdict for o in result.obligations]
    (0, ['proved', 'proved', 'proved'])
    """
    from sdab_verify.spec import load

    if rescale is not None and rescale not in RESCALERS:
        raise SdabError(f"unknown rescaler {rescale!r}; choose one of {', '.join(RESCALERS)}")
    start = time.perf_counter()
    spec = load(spec)
    if type(spec) is not Spec:  # a subclass can override bounds() or the guard: the proof would not cover what runs
        raise SdabError(
            f"spec '{spec.name}': is a subclass of Spec ({type(spec).__name__}); only Spec itself is checked, "
            "because a subclass can replace the evaluator or the guard that runs"
        )
    spec.ensure_as_built()  # the proofs read the fields, the evaluators run what was built
    obligations = _obligations(spec, rescale)
    shared = _shared if _shared is not None else {}
    if "environment" not in shared:
        shared["environment"] = compare_environment(spec, env)
    ctx = shared.setdefault("ctx", _Context(spec))
    env_info = shared["environment"]
    ctx.dtypes = (
        env_info.get("action_dtype", DEFAULT_ACTION_DTYPE),
        env_info.get("observation_dtype", DEFAULT_ACTION_DTYPE),
    )
    if "domain" not in shared:
        shared["domain"] = _domain(spec, ctx) or _unrepresentable(spec)  # raises SdabError when provably empty
    falsified: dict = shared.setdefault("falsified", {})
    if falsify:
        # with a shared cache, falsify every rescaler's obligations in one pass (one set of states)
        pool = (
            obligations
            if _shared is None
            else list({_key(ob): ob for r in RESCALERS for ob in _obligations(spec, r)}.values())
        )
        todo = [ob for ob in pool if _key(ob) not in falsified]
        found, failure = _guarded_falsify(spec, todo, seed, ctx.dtypes) if todo else ({}, None)
        falsified.update({_key(ob): found.get(_key(ob)) for ob in todo})
        if failure is not None:
            shared.setdefault("falsifier_failed", {}).update({_key(ob): failure for ob in todo})
    done: dict = shared.setdefault("results", {})
    # the prover reads the conditions with the constants the evaluator compares against (as_run.py)
    if "prover" not in shared:
        shared["prover"] = _prover_view(spec)
    prover = shared["prover"]
    results = []
    defined_dims: set[int] = set()
    for ob in obligations:  # well-defined[d] comes first: once proved, the rest may assume it
        t0 = time.perf_counter()
        if _key(ob) not in done:
            found = {_key(ob): falsified[_key(ob)]} if falsify and falsified.get(_key(ob)) else {}
            if isinstance(prover, str):  # no view to prove on: the falsifier's counterexample, or unknown
                done[_key(ob)] = _unproved(ob, found, prover)
            else:
                done[_key(ob)] = _guarded_check_one(
                    prover,
                    ob,
                    ctx,
                    found,
                    z3_timeout_ms,
                    region_budget,
                    assume_defined=ob.dim in defined_dims,
                    time_budget=time_budget,
                )
        result = dataclasses.replace(done[_key(ob)], name=ob.name, seconds=time.perf_counter() - t0)
        if falsify and _key(ob) in shared.get("falsifier_failed", {}):
            result = dataclasses.replace(result, falsifier=shared["falsifier_failed"][_key(ob)])
        if result.verdict == PROVED and shared["domain"] is not None:
            result = dataclasses.replace(result, verdict=UNKNOWN, reason=shared["domain"])
        if ob.kind == "well-defined" and result.verdict == PROVED:
            defined_dims.add(ob.dim)
        elif ob.kind != "well-defined" and ob.dim not in defined_dims and result.verdict == PROVED:
            result.reason = f"holds wherever the bounds are defined; see well-defined[{ob.dim}]"
        results.append(result)
    return CheckResult(
        spec.name, rescale or "all", results, time.perf_counter() - start, spec.content_hash, shared["environment"]
    )


def _evaluator_dependent(expr: Any) -> list:
    """The subexpressions whose float value may differ between the evaluators (exp, log, the
    trigonometric functions, ``pow`` for an exponent other than +-1/2 or an integer up to 3 in
    magnitude, which the printer spells as products); +, -, *, /, sqrt, Min, Max, Abs, floor,
    ceiling and sign are IEEE-exact or correctly rounded in all of them."""
    import sympy as sp

    out = []
    for node in sp.preorder_traversal(expr):
        if isinstance(node, sp.Function) and type(node).__name__ in ("exp", "log", "sin", "cos", "tan", "tanh", "atan"):
            out.append(node)
        elif node.is_Pow and not (
            (node.exp.is_Integer and abs(int(node.exp)) <= 3) or node.exp in (sp.S.Half, -sp.S.Half)
        ):
            out.append(node)
    return out


def _domain(spec: Spec, ctx: _Context) -> str | None:
    """None when the domain (box ∧ relations) provably contains a state; else the reason why the
    proofs cannot be trusted (undecided). A provably empty domain is a spec error: every obligation
    would hold vacuously."""
    if not spec.relations:
        return None  # the box is non-empty (validated by Spec)
    try:
        status, info = _z3_decide(ctx, [], relations=True, timeout_ms=10000)
    except Exception as err:  # noqa: BLE001  (internal failure: never a traceback, never "proved")
        status, info = "unknown", f"{type(err).__name__}: {err}"
    if status == "empty":
        raise SdabError(
            f"spec '{spec.name}': the domain is empty: no state in the observation box satisfies the relations "
            f"({', '.join(f'{r} = 0' for r in spec.relations)}); every obligation would hold vacuously"
        )
    if status == "point":
        return None
    return f"non-emptiness of the domain (box and relations) is undecided ({info}); a proof could be vacuous"


def _unrepresentable(spec: Spec) -> str | None:
    """Why no proof covers what runs, when a constant of the bounds is beyond float64: the evaluator
    runs inf for 10**400 and 0.0 for 10**-400, the prover the exact numbers (None when none is)."""
    import sympy as sp

    exprs = list(spec.lower) + list(spec.upper) + list(spec.anchor_exprs or [])
    for r in sorted({n for e in exprs for n in e.atoms(sp.Number)}, key=str):
        try:
            value = float(r)
        except (OverflowError, TypeError, ValueError):
            value = float("inf")
        if not np.isfinite(value) or (value == 0.0 and r != 0):
            return (
                f"the constant {str(r)[:40]} is beyond float64 (the compiled evaluator runs {value!r}); the proofs "
                "are about the exact number, which never runs"
            )
    # Spec replaces every constant that is a finite double (sqrt(2), exp(3)) by that double; what
    # is left is none: exp(800) runs as inf, and x*exp(800) is NaN at x = 0, where exactly it is 0
    for e in exprs:
        for node in sp.preorder_traversal(e):
            if isinstance(node, sp.Expr) and node.is_number and not node.is_Rational:
                return (
                    f"the constant {str(node)[:40]} is no finite double (the compiled evaluator runs inf or NaN "
                    "for it); the proofs are about the exact number, which never runs"
                )
    return None


def _guarded_falsify(
    spec: Spec, todo: list[_Obligation], seed: int, dtypes: tuple[str, str]
) -> tuple[dict, str | None]:
    """The falsifier's counterexamples, and None -- or ``"failed: <one line>"`` when it crashed.

    A crash loses only the falsifier's counterexamples (the prover still decides every verdict),
    but it is never silent: the float cross-check did not run, so each affected obligation says so
    (``ObligationResult.falsifier``, ``"falsifier"`` in the JSON, a line in the human output)."""
    try:
        return _falsify(spec, todo, seed=seed, dtypes=dtypes), None
    except Exception as err:  # noqa: BLE001  (user specs can make numpy/sympy raise; proofs do not depend on it)
        return {}, f"failed: {_one_line(err)}"


def _one_line(err: BaseException) -> str:
    text = str(err).splitlines()[0][:200] if str(err) else ""
    return f"{type(err).__name__}: {text}"


def _prover_view(spec: Spec) -> ProverSpec | str:
    """The spec as the prover reads it, or why it could not be built (then nothing is proved)."""
    try:
        return ProverSpec(spec)
    except RecursionError:
        return "internal error: expression too deeply nested"
    except Exception as err:  # noqa: BLE001  (never a traceback, never "proved")
        return f"internal error: {_one_line(err)}"


def _unproved(ob: _Obligation, falsified: dict, reason: str) -> ObligationResult:
    """The verdict without a prover: the falsifier's counterexample, else unknown with ``reason``."""
    if _key(ob) in falsified:
        cex = falsified[_key(ob)]
        return ObligationResult(ob.name, COUNTEREXAMPLE, f"falsification ({cex['found_by']})", cex)
    return ObligationResult(ob.name, UNKNOWN, "none", reason=reason)


def _guarded_check_one(spec: Spec, ob: _Obligation, ctx: _Context, *args: Any, **kwargs: Any) -> ObligationResult:
    """:func:`_check_one`, with an internal failure turned into ``unknown`` with a one-line reason."""
    try:
        return _check_one(spec, ob, ctx, *args, **kwargs)
    except RecursionError:
        return ObligationResult(ob.name, UNKNOWN, "none", reason="internal error: expression too deeply nested")
    except Exception as err:  # noqa: BLE001  (never a traceback, never "proved")
        return ObligationResult(ob.name, UNKNOWN, "none", reason=f"internal error: {_one_line(err)}")


def _check_one(
    spec: Spec,
    ob: _Obligation,
    ctx: _Context,
    falsified: dict,
    z3_timeout_ms: int,
    budget: int,
    assume_defined: bool = False,
    time_budget: float = 10.0,
) -> ObligationResult:
    if ob.kind.startswith("anchor") and spec.anchor_exprs is None:
        return ObligationResult(
            ob.name, UNKNOWN, "none", reason="the spec declares no anchor; σ_pwl/σ_hyp need one per action dim"
        )
    if _key(ob) in falsified:
        cex = falsified[_key(ob)]
        return ObligationResult(ob.name, COUNTEREXAMPLE, f"falsification ({cex['found_by']})", cex)
    solver = _GoalSolver(ctx, spec, ob, z3_timeout_ms, budget)
    solver.assume_defined = assume_defined and ob.kind != "well-defined"
    solver.time_budget = time_budget
    solver.deadline = budget_clock() + time_budget
    status, info = solver.any_of(_obligation_goals(ob, spec))
    if status == "cex":
        return ObligationResult(ob.name, COUNTEREXAMPLE, info["found_by"], info, regions=solver.regions)
    if status == "unknown":
        return ObligationResult(
            ob.name, UNKNOWN, ", ".join(sorted(solver.methods)) or "none", reason=str(info), regions=solver.regions
        )
    if ob.kind == "non-empty":
        gap = dtype_gap(spec, ob, solver, ctx.dtypes)
        if gap is not None and gap[0] == COUNTEREXAMPLE:
            return ObligationResult(ob.name, gap[0], gap[1]["found_by"], gap[1], regions=solver.regions)
        if gap is not None:
            methods = ", ".join(sorted(solver.methods))
            return ObligationResult(ob.name, UNKNOWN, methods, reason=gap[1], regions=solver.regions)
    if ob.kind in ("anchor-pwl", "anchor-hyp"):
        reason = _anchor_as_run(spec, ob, solver)
        if reason is not None:
            return ObligationResult(ob.name, UNKNOWN, ", ".join(sorted(solver.methods)), reason=reason)
    method = ", ".join(sorted(solver.methods)) or "exact decomposition (no case can violate; no solver needed)"
    return ObligationResult(ob.name, PROVED, method, regions=solver.regions)


def _anchor_as_run(spec: Spec, ob: _Obligation, solver: _GoalSolver) -> str | None:
    """None when the anchor's order, proved exactly, holds between the float values the rescaler
    compares (without a tolerance); else why not: a_L = x*(y + z) - x*y - x*z is 0 exactly and
    2**-54 at some float states, above the anchor 0 (:func:`~sdab_verify.check.float_order.ordered_as_run`)."""
    d, strict = ob.dim, ob.kind == "anchor-hyp"
    low, high, anchor = spec.lower[d], spec.upper[d], spec.anchor_exprs[d]
    varying = next((n for e in (low, high, anchor) for n in _evaluator_dependent(e)), None)
    if varying is not None:  # the wrapper computes the bounds one observation at a time, the anchor in numpy
        return (
            f"{varying} may differ by an ulp between the scalar evaluator of the bounds and the numpy one of the "
            "anchor (libm and numpy's vectorized functions round differently), which the rescaler compares exactly"
        )
    solver.deadline = budget_clock() + solver.time_budget  # a budget of its own
    context = (low, high, anchor)
    return ordered_as_run(low, anchor, solver, strict, context) or ordered_as_run(anchor, high, solver, strict, context)


def shipped_specs() -> list[str]:
    """Every shipped spec, corrected and as printed."""
    from sdab_verify.spec import names

    return names(include_as_printed=True)


def check_all(
    specs: Sequence[str | Spec] | None = None,
    rescalers: Sequence[str] = RESCALERS,
    seed: int = 0,
    env: bool | None = None,
) -> list[CheckResult]:
    """Check every spec x rescaler; obligations that rescalers share are decided once per spec.

    :param specs: names, paths or loaded specs (default: every shipped spec).
    :param rescalers: the rescalers whose obligations are checked.
    :param seed: falsifier seed.
    :param env: as for :func:`check`.
    """
    results = []
    for name in specs or shipped_specs():
        shared: dict = {}
        results += [check(name, r, seed=seed, env=env, _shared=shared) for r in rescalers]
    return results
