"""The stages of a campaign (:data:`STAGES`): prove, check, fuzz, audit, verify (:mod:`~sdab_verify.certify.verifies`).

A stage hands the backend tasks (``(fn, task)``, ``fn`` a module-level function), takes their
results in (possibly submitting follow-up tasks: the fuzz waves), and returns check entries in
a deterministic order. :mod:`sdab_verify.certify.campaign` runs them. A new stage (e.g. a formal
``verify`` stage) is a :class:`Stage` subclass appended to :data:`STAGES` plus its kind in
:mod:`sdab_verify.certify.kinds`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sdab_verify.certify.audits import AuditStage, configured_agents, run_audit_task
from sdab_verify.certify.certificate import (
    COUNTS,
    entry,
    sampled_entry,
    save_counterexample,
)
from sdab_verify.certify.config import Config
from sdab_verify.certify.stage import Context, Stage, Submit
from sdab_verify.certify.verifies import VerifyStage, run_verify_task
from sdab_verify.errors import SdabError
from sdab_verify.fuzz.harness import RolloutOutcome, failure_record, replay_case_data, run_rollout, run_states
from sdab_verify.spec import Spec

__all__ = [
    "Context",
    "Stage",
    "STAGES",
    "ProveStage",
    "CheckStage",
    "FuzzStage",
    "AuditStage",
    "VerifyStage",
    "run_verify_task",
    "shard_seed",
    "configured_agents",
    "run_check_task",
    "run_shard_task",
    "run_audit_task",
]


# =============================================================================================
# prove
# =============================================================================================
class ProveStage(Stage):
    name = "prove"

    def __init__(self) -> None:
        self._entries: list[dict] = []

    def total(self, ctx: Context) -> float:
        return 1.0 if ctx.cfg.prove.get("enabled", True) else 0.0

    def run_here(self, ctx: Context) -> None:
        if not ctx.cfg.prove.get("enabled", True):
            return
        from sdab_verify.prove import prove

        t0 = time.perf_counter()
        report = ctx.out / "proofs.md"
        result = prove(report=report, groups=tuple(ctx.cfg.prove["groups"]))
        self._entries = [
            entry(
                "prove",
                "prove",
                result.ok and bool(result.rows),  # no obligation decided is nothing proved
                required=True,
                obligations=len(result.rows),
                failed=[f"{i} ({r}, {m})" for i, r, m in result.failed()],
                disagreements=[f"{i} ({r})" for i, r in result.disagreements],
                audit_not_ok=sum(not a.ok for a in result.audit),
                report=str(report),
                seconds=time.perf_counter() - t0,
            )
        ]
        ctx.progress.advance(self.name)

    def entries(self, ctx: Context) -> list[dict]:
        return self._entries

    def summary(self, entries: list[dict]) -> str:
        if not entries:
            return "disabled"
        e = entries[0]
        return f"{e['obligations']} obligations, {'all proved' if e['passed'] else 'NOT all proved'}"


# =============================================================================================
# check
# =============================================================================================
def run_check_task(task: dict) -> dict:
    """One (spec, rescaler) check (in a worker, or in-process)."""
    from sdab_verify.check import check
    from sdab_verify.spec import load

    t0 = time.perf_counter()
    spec = load(task["spec"])  # once: the spec checked is the one whose built_hash is recorded
    result = check(spec, task["rescale"], seed=task["seed"])
    bad = [o for o in result.obligations if o.verdict != "proved"]
    return entry(
        f"check/{result.spec}/{task['rescale']}",
        "check",
        result.proved and bool(result.obligations),  # all([]) is True: nothing decided is not proved
        required=task["required"],
        spec=result.spec,
        rescale=task["rescale"],
        spec_hash=result.content_hash,
        built_hash=spec.built_hash,
        built={spec.name: spec.built_hash},
        verdicts={o.name: o.verdict for o in result.obligations},
        counterexamples=[
            {"obligation": o.name, "verdict": o.verdict, "counterexample": o.counterexample, "reason": o.reason}
            for o in bad
        ],
        seconds=time.perf_counter() - t0,
    )


class CheckStage(Stage):
    name = "check"
    unit = "pairs"
    submit_order = 0

    def __init__(self) -> None:
        self._results: dict[int, dict] = {}

    def _tasks(self, ctx: Context) -> list[dict]:
        pairs = [
            (c["spec"], r, req)
            for c in ctx.cfg.checks
            for r, req in [(r, True) for r in c["rescale"]] + [(r, False) for r in c["informational"]]
        ]
        return [
            {"spec": s, "rescale": r, "required": req, "seed": ctx.cfg.seed, "index": i}
            for i, (s, r, req) in enumerate(pairs)
        ]

    def total(self, ctx: Context) -> float:
        return float(len(self._tasks(ctx)))

    def start(self, ctx: Context) -> Submit:
        return [(run_check_task, t) for t in self._tasks(ctx)]

    def on_result(self, ctx: Context, task: dict, result: dict) -> tuple[float, Submit]:
        self._results[task["index"]] = result
        ctx.progress.advance(self.name, 0, count=len(self._results), count_total=int(self.total(ctx)))
        return 1.0, []

    def entries(self, ctx: Context) -> list[dict]:
        return [self._results[i] for i in sorted(self._results)]

    def summary(self, entries: list[dict]) -> str:
        req = [e for e in entries if e["required"]]
        info = [e for e in entries if not e["required"]]
        if not entries:
            return "none configured"
        return (
            f"{sum(e['passed'] for e in req)} of {len(req)} required pairs proved; "
            f"{sum(not e['passed'] for e in info)} of {len(info)} informational pairs have counterexamples"
        )


# =============================================================================================
# fuzz
# =============================================================================================
@dataclass
class _Plan:
    """One fuzz check: what to draw, how much, and where its shards stand."""

    name: str
    kind: str  # fuzz-rollouts | fuzz-states
    target: dict[str, Any]
    rescale: str
    steps: int  # rollouts: executed steps wanted
    examples: int  # states: examples wanted
    shards: list[dict] = field(default_factory=list)
    waves: int = 0


def shard_seed(seed: int, name: str, index: int) -> int:
    """The seed of shard ``index`` of check ``name`` (independent of scheduling and backend)."""
    import hashlib

    return int.from_bytes(hashlib.sha256(f"{seed}:{name}:{index}".encode()).digest()[:4], "big")


def run_shard_task(task: dict) -> dict:
    """One hypothesis run of one fuzz check (in a worker, or in-process)."""
    from sdab_verify import strategies as sst
    from sdab_verify.fuzz.harness import env_dtypes
    from sdab_verify.fuzz.search import search
    from sdab_verify.spec import load

    t, t0 = task["target"], time.perf_counter()
    spec = load(t["spec"])  # once: every example of the shard runs this very spec (its built_hash is recorded)
    try:
        obs_dtype, _ = env_dtypes(spec)  # the spec's env must fit it: a wrong env is bad input (exit 2)
    except SdabError as err:
        return _fatal_shard(err, spec, t0)
    if task["kind"] == "fuzz-states":
        strategy = sst.state_cases(
            spec,
            task["rescale"],
            anchor_fallback=t["anchor_fallback"],
            reference_every=t["state_reference_every"],
            obs_dtype=obs_dtype,
        )
        run: Callable[[Any], RolloutOutcome] = run_states
    else:
        strategy = sst.rollouts(
            spec,
            task["rescale"],
            horizon=t["horizon"],
            max_envs=t["max_envs"],
            kinds=t["policies"],
            agents=t["agents"],
            anchor_fallback=t["anchor_fallback"],
            reference_every=t["reference_every"],
            perturb=t["perturb"],
            initial_states=t["initial_states"],
        )
        run = run_rollout
    try:
        result = search(
            strategy,
            run,
            seed=task["seed"],
            max_examples=task["max_examples"],
            database=task["database"],
            key=task["plan"],
            reuse=task["reuse"],
        )
    except SdabError as err:
        return _fatal_shard(err, spec, t0)
    totals = result.totals
    failure = None
    if result.failed:
        case, failure = failure_record(result.case, result.outcome, result.note, run)
    return {
        "fatal": None,
        "failure": failure,
        "examples": result.examples,
        "steps": totals.steps,
        "refusals": totals.refusals,
        "outside_domain": totals.outside_domain,
        "violations": totals.violations,
        "outside_action_space": totals.outside_action_space,
        "reference_checks": totals.reference_checks,
        "reference_disagreements": totals.reference_disagreements,
        "reference_max_deviation": totals.reference_max_deviation,
        "worst_margin": totals.worst_margin if math.isfinite(totals.worst_margin) else None,
        "seconds": time.perf_counter() - t0,
        "built": {spec.name: spec.built_hash},
    }


def _fatal_shard(err: SdabError, spec: Spec, t0: float) -> dict:
    """A shard stopped by bad input: the campaign raises it (exit code kept), its evidence is none."""
    return {
        "fatal": str(err),
        "exit_code": err.exit_code,
        "failure": None,
        "examples": 0,
        "steps": 0,
        "seconds": time.perf_counter() - t0,
        "built": {spec.name: spec.built_hash},
    }


#: the most examples one fuzz-states check may ask for (the budget's own cap on state_examples)
MAX_STATE_EXAMPLES = 10**9
#: the most shards one wave of a fuzz-rollouts check submits (its shards grow beyond shard_steps instead)
MAX_SHARDS_PER_WAVE = 4096


class FuzzStage(Stage):
    name = "fuzz"
    unit = "shards"

    def __init__(self) -> None:
        self.plans: dict[str, _Plan] = {}
        self._specs: dict[str, Spec] = {}  # each target's spec, loaded once in the campaign process
        self._submitted = 0
        self._returned = 0

    def _spec(self, ctx: Context, ref: str) -> Spec:
        from sdab_verify.spec import load

        if ref not in self._specs:
            self._specs[ref] = load(ref)
            ctx.record_built({self._specs[ref].name: self._specs[ref].built_hash}, "campaign")
        return self._specs[ref]

    def _plans(self, ctx: Context) -> list[_Plan]:
        if not self.plans:
            units = [(i, t, r) for i, t in enumerate(ctx.cfg.fuzz) for r in t["rescale"]]
            # shares of the largest weight (each <= 1): a sum of huge weights would overflow to inf
            top = max((t["weight"] for _, t, _ in units), default=1.0)
            weight = sum(t["weight"] / top for _, t, _ in units) or 1.0
            origin: dict[str, int] = {}
            for i, t, r in units:
                spec = self._spec(ctx, t["spec"]).name
                name = f"fuzz-rollouts/{spec}/{r}"
                if origin.setdefault(name, i) != i:  # one check per name: a second would replace the first
                    raise SdabError(
                        f"{ctx.cfg.source}: fuzz[{i}]: {name} is already fuzzed by fuzz[{origin[name]}]; "
                        "one [[fuzz]] entry per (spec, rescaler): merge them (policies is a list) or drop one"
                    )
                p = _Plan(
                    name,
                    "fuzz-rollouts",
                    t,
                    r,
                    steps=max(1, round(ctx.budget.steps * (t["weight"] / top) / weight)),
                    examples=0,
                )
                self.plans[p.name] = p
                if t["states"]:
                    examples = max(1, round(ctx.budget.state_examples * t["state_scale"]))
                    if examples > MAX_STATE_EXAMPLES:  # its shard list alone would not fit in memory
                        raise SdabError(
                            f"{ctx.cfg.source}: fuzz[{i}]: {examples:.3g} state examples (budget state_examples x "
                            f"state_scale) is beyond any campaign (at most {MAX_STATE_EXAMPLES:.0e})"
                        )
                    q = _Plan(f"fuzz-states/{spec}/{r}", "fuzz-states", t, r, steps=0, examples=examples)
                    self.plans[q.name] = q
        return list(self.plans.values())

    def total(self, ctx: Context) -> float:
        # rollout steps, plus state examples counted as 10 steps each (a rough cost model for the ETA)
        return float(sum(p.steps + 10 * p.examples for p in self._plans(ctx)))

    def start(self, ctx: Context) -> Submit:
        return [(run_shard_task, s) for p in self._plans(ctx) for s in self._next_wave(p, ctx.cfg)]

    def _next_wave(self, plan: _Plan, config: Config) -> list[dict]:
        """Shards for the plan's next wave (sized from what earlier waves measured); [] when done."""
        done = [s for s in plan.shards if "result" in s]
        if len(done) < len(plan.shards):
            return []
        if any(s["result"]["failure"] or s["result"]["fatal"] for s in done) or plan.waves >= 4:
            return []
        if plan.kind == "fuzz-states":
            if plan.waves:
                return []
            count = min(math.ceil(plan.examples / 200), MAX_SHARDS_PER_WAVE)
            sizes = [plan.examples // count + (1 if i < plan.examples % count else 0) for i in range(count)]
        else:
            executed = sum(s["result"]["steps"] for s in done)
            remaining = plan.steps - executed
            if remaining <= 0.1 * plan.steps:
                return []
            examples = sum(s["result"]["examples"] for s in done)
            per_example = executed / examples if examples else plan.target["max_envs"] * plan.target["horizon"] / 4
            # at most MAX_SHARDS_PER_WAVE shards (larger ones beyond): --budget 1e12 planned 5e7 shard
            # dicts per check up front, shard_steps = 1 one per step -- out of memory before any fuzzing
            shard_steps = min(max(config.shard_steps, math.ceil(remaining / MAX_SHARDS_PER_WAVE)), remaining)
            count = math.ceil(remaining / shard_steps)
            sizes = [max(1, math.ceil(shard_steps / max(per_example, 1.0)))] * count
        start = len(plan.shards)
        wave = [
            {
                "plan": plan.name,
                "kind": plan.kind,
                "target": plan.target,
                "rescale": plan.rescale,
                "index": start + i,
                "seed": shard_seed(config.seed, plan.name, start + i),
                "max_examples": n,
                "database": str(config.output_dir / "hypothesis-db"),
                "reuse": start + i == 0,
            }
            for i, n in enumerate(sizes)
        ]
        plan.waves += 1
        plan.shards += wave
        self._submitted += len(wave)
        return wave

    def on_result(self, ctx: Context, task: dict, result: dict) -> tuple[float, Submit]:
        plan = self.plans[task["plan"]]
        plan.shards[task["index"]]["result"] = result
        self._returned += 1
        more = [(run_shard_task, s) for s in self._next_wave(plan, ctx.cfg)]
        ctx.progress.advance(self.name, 0, count=self._returned, count_total=self._submitted)
        units = result["steps"] if plan.kind == "fuzz-rollouts" else 10 * task["max_examples"]
        finished = not more and all("result" in s for s in plan.shards)
        if finished and plan.kind == "fuzz-rollouts":  # the plan is done: count what it did not need
            units += max(0, plan.steps - sum(s["result"]["steps"] for s in plan.shards))
        return float(units), more

    def entries(self, ctx: Context) -> list[dict]:
        out = [self._entry(p, ctx) for p in self._plans(ctx)]
        ctx.skipped += [{"stage": "fuzz", "reason": f"{t['spec']}: {n}"} for t in ctx.cfg.fuzz for n in t["notes"]]
        return out

    def _entry(self, plan: _Plan, ctx: Context) -> dict:
        """Merge shards in order, up to and including the first failing one (deterministic)."""
        used = []
        for shard in plan.shards:
            used.append(shard["result"])
            if shard["result"]["failure"] or shard["result"]["fatal"]:
                break
        fatal = next((r for r in used if r["fatal"]), None)
        if fatal:
            raise SdabError(f"{plan.name}: {fatal['fatal']}", exit_code=fatal["exit_code"])
        total = {k: sum(r.get(k, 0) for r in used) for k in COUNTS}
        margins = [r["worst_margin"] for r in used if r.get("worst_margin") is not None]
        failure = next((r["failure"] for r in used if r["failure"]), None)
        t = plan.target
        spec = self._spec(ctx, t["spec"])
        result = sampled_entry(
            plan.name,
            plan.kind,
            total,
            max(margins) if margins else None,
            failure is None,
            spec=spec.name,
            spec_hash=spec.content_hash,
            built_hash=spec.built_hash,
            rescale=plan.rescale,
            anchor_fallback=t["anchor_fallback"],
            # the sources that ran (an agent source that matched nothing is dropped, with a note)
            policies=list(t["policies"]) if plan.kind == "fuzz-rollouts" else None,
            shards=len(used),
            reference_max_deviation=max((r.get("reference_max_deviation", 0.0) for r in used), default=0.0),
            seconds=sum(r["seconds"] for r in used),
        )
        if failure is not None:
            result["counterexample"] = save_counterexample(
                plan.name,
                failure,
                ctx.out,
                lambda: replay_case_data(failure["case"], record=True),
                t["spec"],
                plan.rescale,
                seed=ctx.cfg.seed,
                config=ctx.cfg.source,
                config_sha256=ctx.cfg.sha256,
                target=t,
            )
        return result

    def summary(self, entries: list[dict]) -> str:
        bad = [e["name"] for e in entries if not e["passed"]]
        return (
            f"{len(entries)} checks, {sum(e['steps'] for e in entries):,} executed steps, "
            f"{self._returned} shards, " + (f"{len(bad)} FAILED ({', '.join(bad[:3])})" if bad else "all passed")
        )


#: the stages, in certificate order; add a stage here (and its kind in sdab_verify.certify.kinds)
STAGES: list[type[Stage]] = [ProveStage, CheckStage, FuzzStage, AuditStage, VerifyStage]
