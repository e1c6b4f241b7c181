"""The stages of a campaign (:data:`STAGES`): prove, check, fuzz, audit.

A stage hands the backend tasks (``(fn, task)``, ``fn`` a module-level function), takes their
results in (possibly submitting follow-up tasks: the fuzz waves), and returns check entries in
a deterministic order. :mod:`sdab_verify.certify.campaign` runs them. A new stage (e.g. a formal
``verify`` stage) is a :class:`Stage` subclass appended to :data:`STAGES` plus its kind in
:mod:`sdab_verify.certify.kinds`.
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sdab_verify.certify.certificate import (
    COUNTS,
    clopper_pearson_upper,
    entry,
    sampled_entry,
    save_counterexample,
)
from sdab_verify.certify.config import Budget, Config, expand_agents
from sdab_verify.certify.progress import Progress
from sdab_verify.errors import SdabError
from sdab_verify.fuzz.harness import RolloutOutcome, events_json, isolate, replay_case_data, run_rollout, run_states

__all__ = ["Context", "Stage", "STAGES", "ProveStage", "CheckStage", "FuzzStage", "AuditStage", "shard_seed",
           "configured_agents", "run_check_task", "run_shard_task", "run_audit_task"]


@dataclass
class Context:
    """What every stage sees: the config, the budget, the output folder, the progress reporter."""

    cfg: Config
    budget: Budget
    out: Path
    progress: Progress
    skipped: list[dict] = field(default_factory=list)
    cpu_seconds: dict[str, float] = field(default_factory=dict)


Submit = list[tuple[Callable[[dict], dict], dict]]


class Stage:
    """One stage: tasks to submit, results to take in, entries to report (in a deterministic order)."""

    name = "stage"
    unit = "tasks"
    #: with workers, stages submit their first tasks in this order (long, fixed tasks first)
    submit_order = 5

    def start(self, ctx: Context) -> Submit:
        """Initial tasks (``(fn, task)``; ``fn`` a module-level function run by the backend)."""
        return []

    def run_here(self, ctx: Context) -> None:
        """Work done in the campaign process while the submitted tasks run."""

    def total(self, ctx: Context) -> float:
        """Expected units of work (for the ETA)."""
        return 0.0

    def on_result(self, ctx: Context, task: dict, result: dict) -> tuple[float, Submit]:
        """Take in a task's result; return (units done, follow-up tasks)."""
        return 1.0, []

    def entries(self, ctx: Context) -> list[dict]:
        """The check entries, once every task is back."""
        return []

    def summary(self, entries: list[dict]) -> str:
        ok = sum(e["passed"] for e in entries if e["required"])
        info = sum(not e["required"] for e in entries)
        return f"{len(entries)} checks, {ok} of {len(entries) - info} required passed, {info} informational"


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
        self._entries = [entry("prove", "prove", result.ok, required=True, obligations=len(result.rows),
                               failed=[f"{i} ({r}, {m})" for i, r, m in result.failed()],
                               disagreements=[f"{i} ({r})" for i, r in result.disagreements],
                               audit_not_ok=sum(not a.ok for a in result.audit), report=str(report),
                               seconds=time.perf_counter() - t0)]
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

    t0 = time.perf_counter()
    result = check(task["spec"], task["rescale"], seed=task["seed"])
    bad = [o for o in result.obligations if o.verdict != "proved"]
    return entry(f"check/{result.spec}/{task['rescale']}", "check", result.proved, required=task["required"],
                 spec=result.spec, rescale=task["rescale"], spec_hash=result.content_hash,
                 verdicts={o.name: o.verdict for o in result.obligations},
                 counterexamples=[{"obligation": o.name, "verdict": o.verdict, "counterexample": o.counterexample,
                                   "reason": o.reason} for o in bad], seconds=time.perf_counter() - t0)


class CheckStage(Stage):
    name = "check"
    unit = "pairs"
    submit_order = 0

    def __init__(self) -> None:
        self._results: dict[int, dict] = {}

    def _tasks(self, ctx: Context) -> list[dict]:
        pairs = [(c["spec"], r, req) for c in ctx.cfg.checks
                 for r, req in [(r, True) for r in c["rescale"]] + [(r, False) for r in c["informational"]]]
        return [{"spec": s, "rescale": r, "required": req, "seed": ctx.cfg.seed, "index": i}
                for i, (s, r, req) in enumerate(pairs)]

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
        return (f"{sum(e['passed'] for e in req)} of {len(req)} required pairs proved; "
                f"{sum(not e['passed'] for e in info)} of {len(info)} informational pairs have counterexamples")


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


def _spec_name(ref: str) -> str:
    from sdab_verify.spec import load

    return load(ref).name


def run_shard_task(task: dict) -> dict:
    """One hypothesis run of one fuzz check (in a worker, or in-process)."""
    from sdab_verify import strategies as sst
    from sdab_verify.fuzz.harness import env_dtypes
    from sdab_verify.fuzz.search import search
    from sdab_verify.spec import load

    t, t0 = task["target"], time.perf_counter()
    if task["kind"] == "fuzz-states":
        obs_dtype, _ = env_dtypes(load(t["spec"]))
        strategy = sst.state_cases(t["spec"], task["rescale"], anchor_fallback=t["anchor_fallback"],
                                   reference_every=t["state_reference_every"], obs_dtype=obs_dtype)
        run: Callable[[Any], RolloutOutcome] = run_states
    else:
        strategy = sst.rollouts(t["spec"], task["rescale"], horizon=t["horizon"], max_envs=t["max_envs"],
                                kinds=t["policies"], agents=t["agents"], anchor_fallback=t["anchor_fallback"],
                                reference_every=t["reference_every"], perturb=t["perturb"],
                                initial_states=t["initial_states"])
        run = run_rollout
    try:
        result = search(strategy, run, seed=task["seed"], max_examples=task["max_examples"],
                        database=task["database"], key=task["plan"], reuse=task["reuse"])
    except SdabError as err:
        return {"fatal": str(err), "exit_code": err.exit_code, "failure": None, "examples": 0, "steps": 0,
                "seconds": time.perf_counter() - t0}
    totals = result.totals
    failure = None
    if result.failed:
        case, outcome = isolate(result.case, result.outcome, run)
        failure = {"case": case.to_json(), "summary": outcome.summary(), "note": result.note,
                   "events": events_json(outcome.events)}
    return {"fatal": None, "failure": failure, "examples": result.examples, "steps": totals.steps,
            "refusals": totals.refusals, "violations": totals.violations,
            "outside_action_space": totals.outside_action_space, "reference_checks": totals.reference_checks,
            "reference_disagreements": totals.reference_disagreements,
            "reference_max_deviation": totals.reference_max_deviation,
            "worst_margin": totals.worst_margin if math.isfinite(totals.worst_margin) else None,
            "seconds": time.perf_counter() - t0}


class FuzzStage(Stage):
    name = "fuzz"
    unit = "shards"

    def __init__(self) -> None:
        self.plans: dict[str, _Plan] = {}
        self._submitted = 0
        self._returned = 0

    def _plans(self, ctx: Context) -> list[_Plan]:
        if not self.plans:
            units = [(t, r) for t in ctx.cfg.fuzz for r in t["rescale"]]
            weight = sum(t["weight"] for t, _ in units) or 1.0
            for t, r in units:
                spec = _spec_name(t["spec"])
                p = _Plan(f"fuzz-rollouts/{spec}/{r}", "fuzz-rollouts", t, r,
                          steps=max(1, round(ctx.budget.steps * t["weight"] / weight)), examples=0)
                self.plans[p.name] = p
                if t["states"]:
                    q = _Plan(f"fuzz-states/{spec}/{r}", "fuzz-states", t, r, steps=0,
                              examples=max(1, round(ctx.budget.state_examples * t["state_scale"])))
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
            count = math.ceil(plan.examples / 200)
            sizes = [plan.examples // count + (1 if i < plan.examples % count else 0) for i in range(count)]
        else:
            executed = sum(s["result"]["steps"] for s in done)
            remaining = plan.steps - executed
            if remaining <= 0.1 * plan.steps:
                return []
            examples = sum(s["result"]["examples"] for s in done)
            per_example = executed / examples if examples else plan.target["max_envs"] * plan.target["horizon"] / 4
            shard_steps = min(config.shard_steps, remaining)
            count = math.ceil(remaining / shard_steps)
            sizes = [max(1, math.ceil(shard_steps / max(per_example, 1.0)))] * count
        start = len(plan.shards)
        wave = [{"plan": plan.name, "kind": plan.kind, "target": plan.target, "rescale": plan.rescale,
                 "index": start + i, "seed": shard_seed(config.seed, plan.name, start + i), "max_examples": n,
                 "database": str(config.output_dir / "hypothesis-db"), "reuse": start + i == 0}
                for i, n in enumerate(sizes)]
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
        result = sampled_entry(plan.name, plan.kind, total, max(margins) if margins else None, failure is None,
                               spec=_spec_name(t["spec"]), spec_hash=_spec_hash(t["spec"]), rescale=plan.rescale,
                               anchor_fallback=t["anchor_fallback"], shards=len(used),
                               reference_max_deviation=max((r.get("reference_max_deviation", 0.0) for r in used),
                                                           default=0.0),
                               seconds=sum(r["seconds"] for r in used))
        if failure is not None:
            result["counterexample"] = save_counterexample(
                plan.name, failure, ctx.out, lambda: replay_case_data(failure["case"], record=True), t["spec"],
                plan.rescale, seed=ctx.cfg.seed, config=ctx.cfg.source, config_sha256=ctx.cfg.sha256, target=t)
        return result

    def summary(self, entries: list[dict]) -> str:
        bad = [e["name"] for e in entries if not e["passed"]]
        return (f"{len(entries)} checks, {sum(e['steps'] for e in entries):,} executed steps, "
                f"{self._returned} shards, " + (f"{len(bad)} FAILED ({', '.join(bad[:3])})" if bad else "all passed"))


def _spec_hash(ref: str) -> str:
    from sdab_verify.spec import load

    return load(ref).content_hash


# =============================================================================================
# audit
# =============================================================================================
def run_audit_task(task: dict) -> dict:
    """One agent's audit (in a worker, or in-process), in the mode the config chose."""
    from sdab_verify.audit import audit

    t0 = time.perf_counter()
    try:
        result = audit(task["agent"], task["spec"], episodes=task["episodes"], seed=task["seed"],
                       max_steps=task["max_steps"], rerun=task["trace"], report_dir=task["report_dir"],
                       enforce=task["enforce"], anchor_fallback=task["anchor_fallback"])
    except SdabError as err:
        return {"fatal": str(err), "exit_code": err.exit_code}
    return {"fatal": None, "result": result, "seconds": time.perf_counter() - t0}


class AuditStage(Stage):
    name = "audit"
    unit = "agents"
    submit_order = 1

    def __init__(self) -> None:
        self._results: dict[int, tuple[dict, dict]] = {}
        self._tasks: list[dict] | None = None
        self._cfg: Config | None = None

    def tasks(self, ctx: Context) -> list[dict]:
        self._cfg = ctx.cfg
        if self._tasks is None:
            agents = configured_agents(ctx.cfg)
            if ctx.budget.audit_per_spec:
                per_spec: dict[str, int] = {}
                kept = []
                for a in agents:
                    per_spec[a["spec"]] = per_spec.get(a["spec"], 0) + 1
                    if per_spec[a["spec"]] <= ctx.budget.audit_per_spec:
                        kept.append(a)
                agents = kept
            episodes = ctx.budget.audit_episodes or int(ctx.cfg.audit["episodes"])
            self._tasks = [
                {**a, "episodes": episodes, "seed": int(ctx.cfg.audit["seed"]), "max_steps": ctx.budget.audit_max_steps,
                 "index": i, "report_dir": str(ctx.out / "audits"),
                 "trace": str(ctx.out / "traces" / f"audit__{Path(a['agent']).parent.name}__{Path(a['agent']).stem}.rrd")}
                for i, a in enumerate(agents)]
            if not self._tasks:
                ctx.skipped.append({"stage": "audit", "reason": self._why_none(ctx.cfg)})
        return self._tasks

    @staticmethod
    def _why_none(cfg: Config) -> str:
        groups = _audit_groups(cfg)
        if not groups:
            return "no agents configured"
        if cfg.agents_dir is None and all("{agents}" in g.get("glob", g.get("agent", "")) for g in groups):
            return "no agents directory given (sdab certify --agents DIR)"
        return "no configured agent found (train one with `sdab train`)"

    def total(self, ctx: Context) -> float:
        return float(len(self.tasks(ctx)))

    def start(self, ctx: Context) -> Submit:
        return [(run_audit_task, t) for t in self.tasks(ctx)]

    def on_result(self, ctx: Context, task: dict, result: dict) -> tuple[float, Submit]:
        if result.get("fatal"):
            raise SdabError(f"audit of {task['agent']}: {result['fatal']}", exit_code=result["exit_code"])
        self._results[task["index"]] = (task, result)
        ctx.progress.advance(self.name, 0, count=len(self._results), count_total=len(self.tasks(ctx)))
        return 1.0, []

    def entries(self, ctx: Context) -> list[dict]:
        return [_audit_entry(*self._results[i]) for i in sorted(self._results)]

    def summary(self, entries: list[dict]) -> str:
        enforced = [e for e in entries if e["required"]]
        if not entries:
            return f"skipped ({self._why_none(self._cfg)})" if self._cfg else "skipped"
        return (f"{len(enforced)} enforced agents, {sum(e['violations'] for e in enforced)} violations in "
                f"{sum(e['steps'] for e in enforced):,} steps; {len(entries) - len(enforced)} in monitor mode "
                f"(informational)")


def _audit_entry(task: dict, done: dict) -> dict:
    """Enforced audits (the config chose ``enforce``) are required; monitor-mode ones are informational."""
    result = done["result"]
    steps, violations = int(result["steps"]), int(result["violations"])
    passed = result.get("verdict", "pass" if violations == 0 else "fail") == "pass" and violations == 0
    stem = Path(task["agent"]).stem
    return entry(f"audit/{result['spec']}/{stem}", "audit", passed, required=task["enforce"] is not None,
                 agent=task["agent"], agent_sha256=result.get("agent_sha256"), spec=result["spec"],
                 spec_hash=result.get("spec_hash"), spec_mismatch=result.get("spec_mismatch"), mode=result.get("mode"),
                 mode_source=f"certify config: {task['source']}", rescale=result.get("rescale"),
                 anchor_fallback=task["anchor_fallback"], steps=steps, examples=int(result["episodes"]),
                 violations=violations, failures=result.get("failures"), violation_rate=result.get("violation_rate"),
                 max_violation=result.get("max_violation"), mean_return=result.get("mean_return"),
                 crashes=result.get("crashes"), p_upper_95=clopper_pearson_upper(0, steps) if passed else None,
                 trace=result.get("trace"), report=result.get("report"), seconds=done.get("seconds", 0.0))


def _audit_groups(config: Config) -> list[dict]:
    """``[[audit.agents]]`` entries, plus the legacy ``[audit] glob`` (monitor mode)."""
    groups = list(config.audit.get("agents") or [])
    if config.audit.get("glob"):
        groups.append({"glob": config.audit["glob"]})
    return groups


def configured_agents(config: Config) -> list[dict]:
    """The audits to run: ``{agent, spec, enforce, anchor_fallback, source}``, sorted by path.

    Each ``[[audit.agents]]`` entry names ``agent = "path.zip"`` or ``glob = "..."`` (``{agents}``
    = ``--agents DIR``), optionally ``spec`` (default: a glob match ``.../<spec>/<name>.zip`` takes
    its folder's name, unless its ``.json`` metadata names one) and the mode *the config* chooses:
    ``enforce = "lin"|"pwl"|"hyp"`` (with ``anchor_fallback = "clip"``) audits the enforced
    deployment (required: no violation); without it, monitor mode (informational). An agent
    matched by several entries is audited once, by the first.

    :param config: the config.
    :raises SdabError: a malformed entry, or an explicit agent file that does not exist.
    """
    from sdab_verify.vocab import SIGMAS

    found: dict[str, dict] = {}
    for i, g in enumerate(_audit_groups(config)):
        where = f"{config.source}: audit.agents[{i}]"
        if not isinstance(g, dict) or ("agent" in g) == ("glob" in g):
            raise SdabError(f"{where}: needs agent = \"path.zip\" or glob = \"pattern\"")
        unknown = sorted(set(g) - {"agent", "glob", "spec", "enforce", "anchor_fallback"})
        if unknown:
            raise SdabError(f"{where}: unknown key(s) {', '.join(unknown)}")
        enforce, fallback = g.get("enforce"), g.get("anchor_fallback")
        if enforce is not None and enforce not in SIGMAS:
            raise SdabError(f"{where}: enforce must be one of {', '.join(SIGMAS)} (or absent: monitor mode)")
        if fallback not in (None, "clip") or (fallback is not None and enforce not in ("pwl", "hyp")):
            raise SdabError(f"{where}: anchor_fallback = \"clip\" applies to enforce = \"pwl\" or \"hyp\" only")
        pattern = str(g.get("agent") or g.get("glob"))
        paths, _ = expand_agents([pattern], config.agents_dir)
        if "agent" in g and AGENTS_MARK not in pattern and not (paths and Path(paths[0]).is_file()):
            raise SdabError(f"{where}: audit agent not found: {g['agent']}")
        source = f"audit.agents[{i}]: " + (f"enforce {enforce}" + (f" + anchor_fallback {fallback}" if fallback else "")
                                           if enforce else "monitor mode")
        for path in paths:
            if path in found or not Path(path).is_file():
                continue
            found[path] = {"agent": path, "spec": str(g.get("spec") or _spec_of(Path(path))), "enforce": enforce,
                           "anchor_fallback": fallback, "source": source}
    return [found[p] for p in sorted(found)]


AGENTS_MARK = "{agents}"


def _spec_of(path: Path) -> str:
    """The spec of an agent found by a glob: its ``.json`` metadata's, else its folder's name."""
    meta = path.with_suffix(".json")
    if meta.is_file():
        try:
            return str(json.loads(meta.read_text()).get("spec") or path.parent.name)
        except (OSError, ValueError, AttributeError):
            pass
    return path.parent.name


#: the stages, in certificate order; add a stage here (and its kind in sdab_verify.certify.kinds)
STAGES: list[type[Stage]] = [ProveStage, CheckStage, FuzzStage, AuditStage]
