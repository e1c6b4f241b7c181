"""Running a campaign: plan from what exists on disk, train on Ray (or in-process), audit, report.

Everything the driver knows comes from files under the campaign folder, so a campaign killed at any
point and started again picks up where it was: a run with its ``STEM.json`` is finished (skipped),
a run with a checkpoint resumes from it, an agent whose audit record names its model's hash is not
audited again. Ray schedules the tasks (one CPU each by default); this module only submits them
and waits -- there is no scheduler here.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from sdab_verify.atomic import write_json_atomic, write_text_atomic
from sdab_verify.campaign.config import Campaign, RunPlan
from sdab_verify.campaign.tasks import audit_path, audit_task, model_sha256, train_task
from sdab_verify.errors import SdabError
from sdab_verify.train import TrainOptions, run_dir_for
from sdab_verify.vocab import FAIL, PASS, UNKNOWN

FINISHED, RESUMABLE, NEW, FAILED = "finished", "resumable", "new", "failed"
BUSY = "busy"  # being trained by another process (its run lock is held): left alone


@dataclasses.dataclass
class RunState:
    """What the files say about one run: state, steps done, the last error."""

    run: RunPlan
    state: str
    steps: int = 0
    error: str | None = None
    audit: dict[str, Any] | None = None
    #: violations the training monitor counted (the metadata's): a bounded run's break the invariant
    train_violations: int = 0


def run_state(run: RunPlan, out: Path, audit: dict[str, Any] | None = None) -> RunState:
    """``finished`` (metadata matches the plan), ``resumable`` (a checkpoint), or ``new``.

    :param audit: the campaign's ``[audit]`` settings: an audit record of other episodes or seed is
        not this campaign's audit (the agent is audited again). None: any record of the model.
    :raises SdabError: a finished run whose metadata contradicts the plan (another spec, seed,
        rescaler, another step count ...): its evidence is never overwritten.
    """
    meta_path = out / f"{run.key}.json"
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError) as err:
            raise SdabError(f"{meta_path}: unreadable metadata ({err}); move it away to retrain") from None
        if not isinstance(meta, dict) or not isinstance(meta.get("steps"), int):
            raise SdabError(f"{meta_path}: not a finished run's metadata (no step count); move it away to retrain")
        mismatch = _mismatch(run, meta)
        if mismatch:
            raise SdabError(f"{meta_path} differs from the campaign ({mismatch}); move it away or use another --out")
        if not (out / f"{run.key}.zip").is_file():  # the evidence the metadata describes must be there
            raise SdabError(
                f"{meta_path}: a finished run without its model {run.key}.zip; move the metadata away to retrain"
            )
        return RunState(
            run, FINISHED, meta["steps"], audit=_audit_record(run, out, audit), train_violations=_violations(meta)
        )
    progress = _progress(run, out)
    run_dir = run_dir_for(out / run.key, out / "runs")
    if _locked(run_dir / "lock"):
        return RunState(run, BUSY, progress, error="being trained by another process")
    if _diverged(run_dir):  # resuming the same seed and settings from the last good checkpoint diverges again
        return RunState(run, FAILED, progress, error=f"training diverged (NaN weights); delete {run_dir} to retrain")
    return RunState(run, RESUMABLE if progress else NEW, progress)


def _violations(meta: dict[str, Any]) -> int:
    """The training monitor's violation count of a finished run's metadata (0 when not recorded: the
    report judges that evidence; a count that is not a count: 1, never 0)."""
    monitor = meta.get("train_monitor", {})
    value = monitor.get("violations", 0) if isinstance(monitor, dict) else None
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else 1


def _diverged(run_dir: Path) -> bool:
    try:
        return json.loads((run_dir / "progress.json").read_text()).get("state") == "diverged"
    except (OSError, ValueError, AttributeError):
        return False


def _locked(path: Path) -> bool:
    """Whether another process holds this run's lock (see :meth:`sdab_verify.train.TrainRun.run`)."""
    if not path.exists():
        return False
    with open(path) as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
    return False


def _mismatch(run: RunPlan, meta: dict[str, Any]) -> str:
    expected = {
        "env_id": run.env_id,
        "spec_hash": run.spec_hash,
        "algo": run.algo,
        "rescale": run.rescale,
        "seed": run.seed,
        "anchor_fallback": run.anchor_fallback,
        "profile": _profile_label(run),
    }
    for key, value in expected.items():
        if meta.get(key) != value:
            return f"{key}: recorded {meta.get(key)!r}, campaign {value!r}"
    known = {f.name for f in dataclasses.fields(TrainOptions)}
    recorded = TrainOptions(**{k: v for k, v in (meta.get("options") or {}).items() if k in known}).nondefault()
    if recorded != run.options.nondefault():
        return f"options: recorded {recorded}, campaign {run.options.nondefault()}"
    if int(meta.get("steps", 0)) != run.steps:  # more steps is another experiment too (the report compares budgets)
        return f"steps: recorded {meta.get('steps')}, campaign {run.steps}"
    return ""


def _profile_label(run: RunPlan) -> str:
    from sdab_verify.algos import resolve_hyperparams

    if run.hyperparams:
        return f"file:{Path(run.hyperparams).name}"
    return resolve_hyperparams(run.env_id, run.algo, run.profile)[1]


def _progress(run: RunPlan, out: Path) -> int:
    run_dir = run_dir_for(out / run.key, out / "runs")
    for name in ("progress.json", "checkpoint.json"):
        try:
            return int(json.loads((run_dir / name).read_text())["timesteps"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return 0


def _audit_record(run: RunPlan, out: Path, settings: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """The audit record, if it is this campaign's audit of this very model file (else the agent is
    audited again): the model's hash, the run's key, the mode the run gets (a bounded agent enforced
    with its rescaler, its violations counting; a baseline in monitor mode) and, with ``settings``,
    the campaign's audit episodes and seed. A monitor-mode record of a bounded agent (whose
    violations do not count) or a 1-episode audit under a 10-episode campaign passed before."""
    try:
        record = json.loads(audit_path(run, out).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("model_sha256") != model_sha256(out / f"{run.key}.zip"):
        return None
    wanted = {
        "key": run.key,
        "mode": "enforced" if run.enforced else "monitor",
        "enforce": run.enforced,
        "counts": run.enforced is not None,
    }
    if settings is not None:
        wanted.update(episodes=settings.get("episodes"), seed=settings.get("seed"))
    if any(record.get(k) != v for k, v in wanted.items()) or record.get("verdict") not in AUDIT_VERDICTS:
        return None
    return record


#: what an audit record's verdict may be (``sdab audit``'s verdicts)
AUDIT_VERDICTS = (PASS, FAIL, UNKNOWN)


# --------------------------------------------------------------------------------------------
# Backends: Ray or in-process; both run ``fn(*args)`` per item and report each result
# --------------------------------------------------------------------------------------------
Task = tuple[Callable[..., dict], tuple]


def connect_ray(address: str | None = None, num_cpus: int | None = None, host: str | None = None) -> None:
    """Join the Ray cluster at ``address`` (``"auto"``: the one running here), or start a local instance.

    :param address: ``None`` starts a local instance; ``"auto"`` or ``"host:port"`` joins a cluster.
    :param num_cpus: CPUs of a local instance (default: this machine's).
    :param host: ``"127.0.0.1"`` binds a local instance to the loopback interface (set before Ray
        is imported; tests and single machines).
    """
    if host in ("127.0.0.1", "localhost"):
        if "ray" in sys.modules and os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER") != "0":
            raise SdabError("--host 127.0.0.1 must be chosen before Ray is imported in this process")
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # Ray's switch for loopback-only nodes
    elif host is not None:
        raise SdabError(f"--host: only 127.0.0.1 is supported for a local instance, got {host!r}")
    import ray

    if ray.is_initialized():
        return
    try:
        if address:
            ray.init(address=address, configure_logging=False, log_to_driver=True)
        else:
            ray.init(num_cpus=num_cpus or os.cpu_count(), include_dashboard=False, configure_logging=False)
    except (ConnectionError, ValueError, RuntimeError) as err:
        raise SdabError(
            f"cannot start or join Ray ({address or 'local instance'}): {str(err).splitlines()[0]}"
        ) from None


def run_ray(
    tasks: list[Task], on_done: Callable[[dict], None], tick: Callable[[], None], every: float, cpus_per_task: float = 1
) -> None:
    """Submit every task to Ray and report results as they come (Ray queues what does not fit)."""
    import ray

    remote = {}
    pending = []
    for fn, args in tasks:
        if fn not in remote:
            remote[fn] = ray.remote(num_cpus=cpus_per_task, max_retries=0)(fn)
        pending.append(remote[fn].remote(*args))
    while pending:
        ready, pending = ray.wait(pending, num_returns=1, timeout=every)
        for ref in ready:
            try:
                on_done(ray.get(ref))
            except ray.exceptions.RayError as err:  # a worker died (killed, out of memory)
                on_done({"key": None, "error": f"Ray: {str(err).splitlines()[0]}"})
        tick()


def run_inprocess(
    tasks: list[Task], on_done: Callable[[dict], None], tick: Callable[[], None], every: float, cpus_per_task: float = 1
) -> None:
    """The tasks one after the other in this process; progress from a timer thread."""
    stop = threading.Event()

    def ticker() -> None:
        while not stop.wait(every):
            tick()

    thread = threading.Thread(target=ticker, daemon=True)
    thread.start()
    try:
        for fn, args in tasks:
            on_done(fn(*args))
            tick()
    finally:
        stop.set()
        thread.join()


BACKENDS = {"ray": run_ray, "inprocess": run_inprocess}


# --------------------------------------------------------------------------------------------
# The campaign
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass
class CampaignResult:
    """Outcome: per-run states, reports written, what failed; ``exit_code`` 0 when all is well."""

    out: Path
    states: dict[str, RunState]
    reports: list[str]
    problems: list[str]

    @property
    def exit_code(self) -> int:
        return 1 if self.problems else 0


class Progress:
    """Progress lines (runs done / running / queued, steps per running run) and the state file."""

    def __init__(self, campaign: Campaign, out: Path, states: dict[str, RunState], echo: Callable[[str], None]):
        self.campaign, self.out, self.states, self.echo = campaign, out, states, echo
        self.started = time.time()
        self.lock = threading.Lock()
        self.stage = "training"

    def running_steps(self) -> dict[str, int]:
        """Runs of this campaign whose progress file moved since it started, and their steps."""
        running = {}
        for key, state in self.states.items():
            if state.state in (FINISHED, FAILED):
                continue
            path = run_dir_for(self.out / key, self.out / "runs") / "progress.json"
            try:
                progress = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if progress.get("state") == "running" and progress.get("updated", 0) >= self.started:
                running[key] = int(progress.get("timesteps", 0))
                state.steps = running[key]
        return running

    def line(self) -> str:
        with self.lock:
            running = self.running_steps()
            done = sum(s.state == FINISHED for s in self.states.values())
            failed = sum(s.state == FAILED for s in self.states.values())
            queued = len(self.states) - done - failed - len(running)
            steps = ", ".join(
                f"{k.rsplit('/', 2)[-2]}/{k.rsplit('/', 1)[-1]} {n}/{self.states[k].run.steps}"
                for k, n in sorted(running.items())
            )
            self.save()
        return (
            f"[{self.campaign.name} {self.stage} {time.time() - self.started:.0f}s] {done} done, "
            f"{len(running)} running, {queued} queued, {failed} failed" + (f" | {steps}" if steps else "")
        )

    def tick(self) -> None:
        self.echo(self.line())

    def event(self, text: str) -> None:
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
        with self.lock:
            log = self.out / "campaign.log"
            previous = log.read_text() if log.exists() else ""
            write_text_atomic(log, previous + f"{stamp} {text}\n")
        self.echo(text)

    def save(self) -> None:
        write_json_atomic(
            self.out / "campaign.json",
            {
                "format": "sdab-campaign/1",
                "name": self.campaign.name,
                "config": self.campaign.source,
                "stage": self.stage,
                "updated": time.time(),
                "runs": {
                    k: {
                        "state": s.state,
                        "steps": s.steps,
                        "total": s.run.steps,
                        "error": s.error,
                        "audit": (s.audit or {}).get("verdict"),
                    }
                    for k, s in self.states.items()
                },
            },
        )


def _lock_folder(out: Path) -> Any:
    out.mkdir(parents=True, exist_ok=True)
    handle = open(out / "campaign.lock", "w")  # noqa: SIM115 -- held while the campaign runs
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise SdabError(f"another campaign is running in {out}") from None
    return handle


def run_campaign(
    campaign: Campaign,
    out: str | Path,
    backend: str = "ray",
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    host: str | None = None,
    cpus_per_run: float = 1,
    nice: int | None = None,
    progress_every: float = 30.0,
    train_only: bool = False,
    echo: Callable[[str], None] = print,
) -> CampaignResult:
    """Train every run of ``campaign`` not finished yet, audit the finished agents, write the reports.

    :param campaign: from :func:`sdab_verify.campaign.config.load_campaign`.
    :param out: the campaign folder (layout in ``docs/campaign.md``).
    :param backend: ``"ray"`` or ``"inprocess"`` (one run after the other, no Ray).
    :param address: Ray cluster to join (``"auto"``, ``"host:port"``); None starts a local instance.
    :param num_cpus: CPUs of a local Ray instance (default: the machine's).
    :param host: ``"127.0.0.1"``: bind the local Ray instance to loopback.
    :param cpus_per_run: Ray CPUs reserved per training run / audit.
    :param nice: run training and audits at this niceness.
    :param progress_every: seconds between progress lines.
    :param train_only: stop after training (no audits, no reports).
    :param echo: where progress lines go.
    """
    if backend not in BACKENDS:
        raise SdabError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    out = Path(out).resolve()
    lock = _lock_folder(out)
    try:
        states = {run.key: run_state(run, out, campaign.audit) for run in campaign.runs}
        progress = Progress(campaign, out, states, echo)
        todo = [s.run for s in states.values() if s.state in (NEW, RESUMABLE)]
        count = {k: sum(s.state == k for s in states.values()) for k in (FINISHED, RESUMABLE, NEW, BUSY)}
        progress.event(
            f"campaign {campaign.name}: {len(states)} runs, {count[FINISHED]} finished, "
            f"{count[RESUMABLE]} to resume, {count[NEW]} new, {count[BUSY]} busy elsewhere -> {out}"
        )
        if todo or (not train_only and _audits_due(states, campaign)):
            if backend == "ray":
                connect_ray(address, num_cpus, host)
        execute = BACKENDS[backend]
        if todo:
            execute(
                [(train_task, (run, str(out), nice)) for run in todo],
                _on_trained(states, progress, out),
                progress.tick,
                progress_every,
                cpus_per_run,
            )
        reports: list[str] = []
        report_problems: list[str] = []
        if not train_only:
            progress.stage = "audits"
            due = [s.run for s in states.values() if s.state == FINISHED and s.audit is None]
            if campaign.audit["enabled"] and due:
                args = (campaign.audit["episodes"], campaign.audit["seed"], nice)
                execute(
                    [(audit_task, (run, str(out), *args)) for run in due],
                    _on_audited(states, progress),
                    progress.tick,
                    progress_every,
                    cpus_per_run,
                )
            progress.stage = "reports"
            if campaign.report["enabled"]:
                reports, report_problems = _reports(campaign, out, progress)
        progress.stage = "done"
        problems = _problems(states, campaign, train_only) + (report_problems if not train_only else [])
        write_text_atomic(out / "summary.md", summary_markdown(campaign, states, reports, problems))
        progress.tick()
        return CampaignResult(out, states, reports, problems)
    finally:
        lock.close()
        if backend == "ray" and "ray" in sys.modules:
            import ray

            if ray.is_initialized():
                ray.shutdown()


def _audits_due(states: dict[str, RunState], campaign: Campaign) -> bool:
    return campaign.audit["enabled"] and any(s.state == FINISHED and s.audit is None for s in states.values())


def _on_trained(states: dict[str, RunState], progress: Progress, out: Path) -> Callable[[dict], None]:
    def done(result: dict) -> None:
        state = states.get(result.get("key"))
        if state is None:  # a worker died before it could say which run it had
            progress.event(f"failed: {result['error']}")
            return
        if "error" in result:
            state.state, state.error = FAILED, result["error"]
            progress.event(f"failed {state.run.key}: {result['error']}")
        else:
            state.state, state.steps, state.error = FINISHED, result["steps"], None
            state.train_violations = int(result.get("train_violations", 0))
            progress.event(
                f"finished {state.run.key}: {result['steps']} steps, mean return "
                f"{result['mean_return']:.1f}, training monitor violations {result['train_violations']}"
            )

    return done


def _on_audited(states: dict[str, RunState], progress: Progress) -> Callable[[dict], None]:
    def done(result: dict) -> None:
        state = states.get(result.get("key"))
        if state is None or "error" in result:
            if state is not None:
                state.audit = {"verdict": "error", "error": result["error"]}
            progress.event(f"audit failed {result.get('key')}: {result['error']}")
            return
        state.audit = result
        progress.event(
            f"audited {state.run.key} ({result['mode']}): {result['verdict']}, "
            f"{result['violations']} violations in {result['steps']} steps"
        )

    return done


def _report_roots(campaign: Campaign) -> list[str]:
    return sorted({r.key.split("agents/", 1)[0] for r in campaign.runs})


def _reports(campaign: Campaign, out: Path, progress: Progress) -> tuple[list[str], list[str]]:
    from sdab_verify.report import generate_report

    written, problems = [], []
    for root in _report_roots(campaign):
        target = out / root / "reports" / "reproduction.md"
        try:
            result = generate_report(
                target, out / root / "agents", episodes=campaign.report["episodes"], grid=campaign.source or None
            )
        except SdabError as err:
            problems.append(f"report {target}: {err}")
            continue
        written.append(str(target))
        problems += [f"report {target}: invariant broken: {b}" for b in result.invariant_broken]
        progress.event(f"report {target}: {result.runs} runs")
    return written, problems


def _problems(states: dict[str, RunState], campaign: Campaign, train_only: bool) -> list[str]:
    problems = [f"{k}: training failed: {s.error}" for k, s in states.items() if s.state == FAILED]
    problems += [
        f"{k}: not finished ({s.error or s.state})" for k, s in states.items() if s.state not in (FINISHED, FAILED)
    ]
    problems += [  # the hard bounds broken in training: a problem whatever the audit and report settings say
        f"{k}: bounded run's training monitor counted {s.train_violations} violations"
        for k, s in states.items()
        if s.state == FINISHED and s.run.enforced and s.train_violations
    ]
    if train_only or not campaign.audit["enabled"]:
        return problems
    for key, state in states.items():
        audit = state.audit or {}
        if state.state == FINISHED and audit.get("verdict") == "error":
            problems.append(f"{key}: audit failed: {audit.get('error')}")
        elif state.state == FINISHED and audit.get("counts") and audit.get("verdict") != "pass":
            problems.append(
                f"{key}: bounded agent's audit: {audit.get('verdict')} ({audit.get('violations')} violations)"
            )
    return problems


def summary_markdown(
    campaign: Campaign, states: dict[str, RunState], reports: Iterable[str], problems: list[str]
) -> str:
    """``summary.md``: one row per run (state, steps, audit mode and verdict), the reports, the problems."""
    lines = [
        f"# Campaign {campaign.name}",
        "",
        f"Config: `{campaign.source}`. Regenerated by `sdab campaign` on every run; do not edit.",
        "",
        "| run | profile | options | state | steps | audit mode | audit verdict | violations |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, state in states.items():
        audit = state.audit or {}
        options = ", ".join(f"{k}={v}" for k, v in state.run.options.nondefault().items()) or "defaults"
        counts = "" if audit.get("counts", True) else " (informational)"
        lines.append(
            f"| `{key}` | {state.run.profile} | {options} | {state.state} | {state.steps:,}/{state.run.steps:,} | "
            f"{audit.get('mode', '-')} | {audit.get('verdict', '-')}{counts} | {audit.get('violations', '-')} |"
        )
    lines += ["", "Reports: " + (", ".join(f"`{r}`" for r in reports) or "none"), ""]
    lines += ["## Problems", ""] + ([f"- {p}" for p in problems] or ["none"]) + [""]
    return "\n".join(lines)
