"""The campaign: the stages of :data:`~sdab_verify.certify.stages.STAGES` on one backend, then the certificate.

Stages, in certificate order (:data:`STAGES`; a new stage, e.g. formal ``verify``, is one more
:class:`Stage` subclass in that list plus its kind in :mod:`sdab_verify.certify.kinds`):

1. **prove** -- :func:`sdab_verify.prove.prove`, here in the campaign process.
2. **check** -- :func:`sdab_verify.check.check` per configured (spec, rescaler) pair; required
   pairs must be proved for all states, *informational* ones are recorded.
3. **fuzz** -- per (spec, rescaler) a ``fuzz-rollouts`` and a ``fuzz-states`` check: hypothesis
   searches (:func:`sdab_verify.fuzz.search`) in shards of ``shard_steps`` steps, each shard a
   task with its own seed, merged in order up to the first failure (deterministic).
4. **audit** -- :func:`sdab_verify.audit.audit` per configured agent.

All tasks of all stages share one backend (:mod:`sdab_verify.certify.backends`): check and
audit tasks are submitted first, prove runs here meanwhile, fuzz waves follow as each check's
shards return. Nothing here depends on hash order (the switching points the falsifier and the
strategies probe are sorted), so no process-wide ``PYTHONHASHSEED`` is set.
"""

from __future__ import annotations

import functools
import hashlib
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sdab_verify.certify.backends import Interrupted, make_backend, stop_on_signals
from sdab_verify.certify.certificate import (
    Certificate,
    build_certificate,
    certificate_paths,
    write_all,
    write_error,
    write_incomplete,
)
from sdab_verify.certify.config import Config, load_config, require_something_to_certify, resolve_budget
from sdab_verify.certify.progress import Progress
from sdab_verify.certify.stages import (  # re-exported: the stage API lives in stages.py
    STAGES,
    AuditStage,
    CheckStage,
    Context,
    FuzzStage,
    ProveStage,
    Stage,
    Submit,
    configured_agents,
    run_audit_task,
    run_check_task,
    run_shard_task,
    shard_seed,
)
from sdab_verify.certify.verifies import check_verify_entries
from sdab_verify.errors import SdabError

__all__ = [
    "certify",
    "planned_tasks",
    "timed_call",
    "worker_identity",
    "Stage",
    "STAGES",
    "Context",
    "ProveStage",
    "CheckStage",
    "FuzzStage",
    "AuditStage",
    "shard_seed",
    "configured_agents",
    "run_check_task",
    "run_shard_task",
    "run_audit_task",
]


@functools.lru_cache(maxsize=1)
def worker_identity() -> str:
    """sha256 of this process's certifying code (:func:`~sdab_verify.certify.certificate.code_digest`)
    and dependency versions: every task must run what the certificate hashes (a Ray cluster's worker
    may have another sdab-verify installed)."""
    from sdab_verify.certify.certificate import code_digest
    from sdab_verify.vocab import dumps, versions

    return hashlib.sha256(f"{code_digest()}|{dumps(versions(), sort_keys=True)}".encode()).hexdigest()


def timed_call(call: dict) -> dict:
    """``call["fn"](call["task"])``, the CPU seconds it took, and where and when it ran (its process id,
    wall-clock start and end: the campaign's schedule, for finding idle workers), and what code ran it."""
    identity = worker_identity()  # before the task: as close as can be to when this worker imported the code
    start, t0 = time.time(), time.process_time()
    value = call["fn"](call["task"])
    return {
        "value": value,
        "cpu": time.process_time() - t0,
        "pid": os.getpid(),
        "start": start,
        "end": time.time(),
        "identity": identity,
    }


def task_label(stage: str, task: dict) -> str:
    """A short name for one task in the schedule (``fuzz-rollouts/highway-braking/lin#0``, an agent's stem, ...)."""
    if "plan" in task:
        return f"{task['plan']}#{task['index']}"
    if "agent" in task:
        return f"{stage}/{Path(task['agent']).parent.name}/{Path(task['agent']).stem}"
    if "spec" in task and "rescale" in task:
        return f"{stage}/{task['spec']}/{task['rescale']}"
    return stage


# =============================================================================================
# The campaign
# =============================================================================================
def certify(
    config: Config | str | os.PathLike | None = None,
    *,
    budget: str | int | None = None,
    quiet: bool = False,
    write: bool = True,
) -> Certificate:
    """Run every stage and write the certificate (``.json``, ``.md``, ``.junit.xml``).

    :param config: a :class:`~sdab_verify.certify.config.Config`, a TOML path, or None for the
        packaged default.
    :param budget: ``"demo"``, a profile name, or a number of executed rollout steps.
    :param quiet: no progress on stderr.
    :param write: write the certificate files (the incomplete marker first).
    :returns: the :class:`~sdab_verify.certify.certificate.Certificate` (``exit_code`` 0 only if
        every required check passed).
    :raises SdabError: bad config, spec or agent file (exit code 2); the certificate then says
        ``passed: false`` with the error.
    :raises Interrupted: SIGTERM or SIGINT; every worker is stopped and the certificate says
        INCOMPLETE with the signal.
    """
    cfg = config if isinstance(config, Config) else load_config(config)
    paths = certificate_paths(cfg.certificate)
    head: dict[str, Any] = {"config": {"source": cfg.source, "sha256": cfg.sha256, "seed": cfg.seed}}
    started, load_at_start = time.time(), _load_average()
    try:
        require_something_to_certify(cfg)
        chosen = resolve_budget(cfg, budget)
        # the agent entries are resolved now: a malformed one is bad input before minutes of stages
        configured_agents(cfg)
        check_verify_entries(cfg)
    except SdabError as err:  # an earlier run's certificate must not stay readable (nothing new is created)
        if write and paths["json"].exists():
            write_error(paths, {**head, "budget": {"name": str(budget)}}, started, err, err.exit_code)
        raise
    head["budget"] = {"name": chosen.name, "steps": chosen.steps}
    if write:
        write_incomplete(paths, head, started)
    fuzzed = _agent_digests([a for t in cfg.fuzz for a in t["agents"]])  # the bytes the fuzz shards will load
    t0 = time.perf_counter()
    ctx = Context(cfg, chosen, cfg.output_dir, Progress(quiet))
    workers = cfg.workers or os.cpu_count() or 1
    try:
        with stop_on_signals(), make_backend(cfg.backend, workers, cfg.address) as backend:
            ctx.progress.note(
                f"{cfg.source}, budget {chosen.name} ({chosen.steps:,} rollout steps), "
                f"{backend.workers} worker(s) on the {backend.name} backend; output in {cfg.output_dir}/"
            )
            checks = _run_stages(ctx, backend)
        _require_unchanged(fuzzed, checks)
    except SdabError as err:
        ctx.progress.close()
        if write:
            write_error(paths, head, started, err, err.exit_code)
        raise
    except KeyboardInterrupt as err:
        ctx.progress.close()
        if write:
            what = f"interrupted by {err.args[0]}" if isinstance(err, Interrupted) else "interrupted"
            write_incomplete(
                paths,
                head,
                started,
                f"sdab certify started at {time.strftime('%H:%M:%S')} was {what} before it finished",
            )
        raise
    ctx.progress.close()
    data = build_certificate(
        checks,
        source=cfg.source,
        sha256=cfg.sha256,
        seed=cfg.seed,
        output_dir=str(cfg.output_dir),
        budget={
            "name": chosen.name,
            "steps": chosen.steps,
            "state_examples": chosen.state_examples,
            "audit_episodes": chosen.audit_episodes or cfg.audit["episodes"],
            "audit_max_steps": chosen.audit_max_steps,
            "audit_per_spec": chosen.audit_per_spec,
        },
        spec_refs=[t["spec"] for t in cfg.fuzz] + [c["spec"] for c in cfg.checks],
        agents=fuzzed,  # the digests _require_unchanged held to the files after the stages ran
        skipped=ctx.skipped,
        built={name: digest for name, (digest, _) in ctx.built.items()},
        started=started,
        seconds=time.perf_counter() - t0,
        workers=cfg.workers,
    )
    data["timing"]["backend"] = cfg.backend  # where it ran is not content: the same seeds give the same checks
    # CPU seconds of each stage's tasks (wherever they ran): what the run costs independent of the machine's load
    data["timing"]["cpu_seconds"] = {k: round(v, 1) for k, v in ctx.cpu_seconds.items()}
    data["timing"]["schedule"] = _schedule(ctx.schedule, started)
    # what else ran on the machine: a loaded machine stretches the wall time, not the CPU seconds
    data["timing"]["load_average"] = {"start": load_at_start, "end": _load_average(), "cpus": os.cpu_count()}
    cert = Certificate(data, paths)
    if write:
        write_all(cert)
    return cert


def planned_tasks(cfg: Config, budget: str | int | None = None) -> dict:
    """What a campaign will run, without running it: every stage's initial tasks and the fuzz budgets.

    The evidence of a campaign is fixed by this plan (the fuzz checks' later waves follow from their
    own shards' seeded results), so a change to scheduling can be tested not to change it.

    :param cfg: the config.
    :param budget: as for :func:`certify`.
    :returns: ``{"tasks": {stage: [task, ...]}, "fuzz": {check: {"steps", "examples"}}}``, every
        task in submission-independent order (its label's), the campaign's own paths left out.

    >>> plan = planned_tasks(load_config(None), "demo")
    >>> plan["fuzz"]["fuzz-rollouts/pendulum-stabilize/lin"]["steps"] > 0
    True
    """
    ctx = Context(cfg, resolve_budget(cfg, budget), cfg.output_dir, Progress(True))
    stages = [cls() for cls in STAGES]
    volatile = {"database", "report_dir", "trace"}
    tasks = {
        s.name: sorted(
            (
                {"label": task_label(s.name, t), **{k: v for k, v in t.items() if k not in volatile}}
                for _, t in s.start(ctx)
            ),
            key=lambda t: t["label"],
        )
        for s in stages
    }
    fuzz = next(s for s in stages if isinstance(s, FuzzStage))
    return {
        "tasks": tasks,
        "fuzz": {p.name: {"steps": p.steps, "examples": p.examples} for p in fuzz.plans.values()},
        "prove": dict(cfg.prove),
    }


def _agent_digests(paths: list[str]) -> dict[str, str]:
    """sha256 of each agent file (``hashes.agents`` hashes them again when the certificate is written)."""
    return {p: hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in sorted(set(paths))}


def _require_unchanged(before: dict[str, str], checks: list[dict] = ()) -> None:
    """Every stage that used an agent used the same bytes, the ones ``hashes.agents`` names: a file
    replaced while the campaign ran (a training run saving its checkpoint) made the certificate name
    bytes some shards never fuzzed, or pass an agent audited as one file and verified as another --
    its evidence is of two agents.

    :param before: the fuzz stage's agents, hashed before the stages ran (and hashed again now:
        ``hashes.agents`` hashes them when the certificate is written).
    :param checks: the entries; each audit / verify entry names the bytes it ran (``agent_sha256``).
    :raises SdabError: an agent file changed or vanished during the campaign (exit code 1).
    """
    _require_same_statistics(checks)
    used = {os.path.realpath(p): (digest, "the fuzz stage loaded it") for p, digest in before.items()}
    for c in checks:  # in certificate order: the first stage to name an agent's bytes is the one compared
        path, digest = c.get("agent"), c.get("agent_sha256")
        if not (isinstance(path, str) and isinstance(digest, str)):
            continue  # one file however it is spelled (a fuzz source relative, an audit glob absolute)
        first, how = used.setdefault(os.path.realpath(path), (digest, f"{c.get('name')} ran it"))
        if digest != first:
            raise SdabError(
                f"the agent {path} changed during the campaign ({how} as {first[:12]}..., {c.get('name')} "
                f"as {digest[:12]}...): its evidence is of more than one file; run again",
                exit_code=1,
            )
    for path, digest in before.items():
        try:
            now = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        except OSError:
            now = None
        if now != digest:
            raise SdabError(
                f"the agent {path} changed during the campaign (fuzzed as {digest[:12]}..., now "
                f"{'gone' if now is None else now[:12] + '...'}): its evidence is of more than one file; run again",
                exit_code=1,
            )


def _require_same_statistics(checks: list[dict]) -> None:
    """An agent's normalization statistics (rl-zoo's ``vecnormalize.pkl`` beside the zip) change its
    actions as much as its weights: every audit / verify entry of one agent read the same bytes."""
    used: dict[str, tuple[str | None, str]] = {}
    for c in checks:
        path = c.get("agent")
        if not (isinstance(path, str) and isinstance(c.get("agent_sha256"), str)) or "normalization_sha256" not in c:
            continue  # an entry that never loaded the agent read no statistics either
        digest = c["normalization_sha256"]
        first, how = used.setdefault(os.path.realpath(path), (digest, f"{c.get('name')} read"))
        if digest != first:
            said = [("no statistics" if d is None else d[:12] + "...") for d in (first, digest)]
            raise SdabError(
                f"the normalization statistics of {path} changed during the campaign ({how} {said[0]}, "
                f"{c.get('name')} {said[1]}): its evidence is of more than one agent; run again",
                exit_code=1,
            )


def _load_average() -> float | None:
    """The 1-minute load average (None where the platform has none)."""
    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None


def _schedule(rows: list[dict], started: float) -> list[dict]:
    """The tasks in start order, times relative to the campaign start; workers numbered 0, 1, ...
    in order of their first task, ``"campaign"`` for the campaign process itself (prove; in-process runs)."""
    workers: dict[int, int | str] = {os.getpid(): "campaign"}
    out = []
    for r in sorted(rows, key=lambda r: r["start"]):
        out.append(
            {
                "task": r["task"],
                "worker": workers.setdefault(r["pid"], len(workers) - 1),
                "start": round(r["start"] - started, 2),
                "end": round(r["end"] - started, 2),
                "cpu": round(r["cpu"], 2),
            }
        )
    return out


def _task_result(handle: Any, label: str) -> dict:
    """A task's result; a task that raised, or whose worker died (``BrokenProcessPool`` under the
    OOM killer, a Ray task error), fails the campaign with one line naming the task (exit code 1):
    its evidence is missing, never dropped."""
    try:
        return handle.result()
    except SdabError as err:
        raise SdabError(f"{label}: {err}", exit_code=err.exit_code) from None
    except Exception as err:  # noqa: BLE001 - whatever a worker or the backend raised
        text = str(err).strip().splitlines()
        raise SdabError(f"{label}: {type(err).__name__}: {text[0] if text else ''}".rstrip(": "), exit_code=1) from None


def _run_here(stage: Stage, ctx: Context) -> None:
    start, t0 = time.time(), time.process_time()
    stage.run_here(ctx)
    cpu = time.process_time() - t0
    ctx.cpu_seconds[stage.name] = ctx.cpu_seconds.get(stage.name, 0.0) + cpu
    if cpu > 0.01:
        ctx.schedule.append({"task": stage.name, "pid": os.getpid(), "start": start, "end": time.time(), "cpu": cpu})


def _run_stages(ctx: Context, backend: Any) -> list[dict]:
    """Run the stages: in-process one after the other; on workers, every stage's tasks submitted
    up front (check and audit first, the in-process work meanwhile) and results taken as they come."""
    stages = [cls() for cls in STAGES]
    from sdab_verify.certify.certificate import code_digest

    for cached in (code_digest, worker_identity):  # this campaign's code as on disk now (a long-lived process)
        getattr(cached, "cache_clear", lambda: None)()
    identity = worker_identity()
    pending: list[tuple[Stage, dict, Any]] = []
    open_tasks = {s.name: 0 for s in stages}
    entries: dict[str, list[dict]] = {}

    def submit(stage: Stage, work: Submit) -> None:
        for fn, task in work:
            open_tasks[stage.name] += 1
            pending.append((stage, task, backend.submit(timed_call, {"fn": fn, "task": task})))

    def finish_if_done(stage: Stage) -> None:
        if open_tasks[stage.name] == 0 and stage.name not in entries:
            entries[stage.name] = stage.entries(ctx)
            ctx.progress.finish(stage.name, stage.summary(entries[stage.name]))

    def drain(until: Callable[[], bool]) -> None:
        while pending and not until():
            done = [p for p in pending if p[2].done()]
            if not done:
                backend.wait([p[2] for p in pending])
                continue
            for item in done:
                pending.remove(item)
                stage, task, handle = item
                label = task_label(stage.name, task)
                done_call = _task_result(handle, label)
                if done_call.get("identity") != identity:
                    raise SdabError(
                        f"{label}: ran other code than the campaign (sdab-verify or its dependencies differ: "
                        f"{str(done_call.get('identity'))[:12]}... vs {identity[:12]}...); install the same on every worker",
                        exit_code=1,
                    )
                ctx.cpu_seconds[stage.name] = ctx.cpu_seconds.get(stage.name, 0.0) + done_call["cpu"]
                ctx.schedule.append({"task": label, **{k: done_call[k] for k in ("pid", "start", "end", "cpu")}})
                ctx.record_built(done_call["value"].pop("built", None), label)
                units, more = stage.on_result(ctx, task, done_call["value"])
                open_tasks[stage.name] -= 1
                ctx.progress.advance(stage.name, units)
                submit(stage, more)
                finish_if_done(stage)

    if getattr(backend, "workers", 1) <= 1:
        for stage in stages:
            ctx.progress.start(stage.name, stage.total(ctx), stage.unit)
            _run_here(stage, ctx)
            submit(stage, stage.start(ctx))
            drain(lambda stage=stage: open_tasks[stage.name] == 0)
            finish_if_done(stage)
    else:
        for stage in stages:
            ctx.progress.start(stage.name, stage.total(ctx), stage.unit)
        for stage in sorted(stages, key=lambda s: s.submit_order):
            submit(stage, stage.start(ctx))
        for stage in stages:
            _run_here(stage, ctx)
            finish_if_done(stage)
        drain(lambda: False)
    for stage in stages:
        finish_if_done(stage)
    return [e for s in stages for e in entries[s.name]]
