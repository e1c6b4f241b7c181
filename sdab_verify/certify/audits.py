"""The audit stage: trained agents audited in the mode the config chooses (never the agent file)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from sdab_verify.certify.certificate import clopper_pearson_upper, entry
from sdab_verify.certify.config import Config, expand_agents
from sdab_verify.certify.kinds import NO_EVIDENCE
from sdab_verify.certify.stage import Context, Stage, Submit
from sdab_verify.errors import SdabError

__all__ = ["AuditStage", "configured_agents", "run_audit_task"]


# =============================================================================================
# audit
# =============================================================================================
def run_audit_task(task: dict) -> dict:
    """One agent's audit (in a worker, or in-process), in the mode the config chose."""
    from sdab_verify.audit import audit

    t0 = time.perf_counter()
    try:
        result = audit(
            task["agent"],
            task["spec"],
            episodes=task["episodes"],
            seed=task["seed"],
            max_steps=task["max_steps"],
            rerun=task["trace"],
            report_dir=task["report_dir"],
            enforce=task["enforce"],
            anchor_fallback=task["anchor_fallback"],
        )
    except SdabError as err:
        return {"fatal": str(err), "exit_code": err.exit_code}
    built = {result["spec"]: result["spec_built_hash"]} if result.get("spec_built_hash") else {}
    return {"fatal": None, "result": result, "seconds": time.perf_counter() - t0, "built": built}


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
                {
                    **a,
                    "episodes": episodes,
                    "seed": int(ctx.cfg.audit["seed"]),
                    "max_steps": ctx.budget.audit_max_steps,
                    "index": i,
                    "report_dir": str(ctx.out / "audits"),
                    "trace": str(
                        ctx.out / "traces" / f"audit__{Path(a['agent']).parent.name}__{Path(a['agent']).stem}.rrd"
                    ),
                }
                for i, a in enumerate(agents)
            ]
            if not self._tasks and not self._no_agent_found(ctx.cfg):
                ctx.skipped.append({"stage": "audit", "reason": self._why_none(ctx.cfg)})
            else:  # some ran: say which entries found nothing (e.g. renamed agents), never drop them silently
                ctx.skipped += [{"stage": "audit", "reason": note} for note in _unmatched_groups(ctx.cfg)]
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
        if not self.tasks(ctx) and self._no_agent_found(ctx.cfg):
            return [self._no_agent_entry(ctx.cfg)]
        return [_audit_entry(*self._results[i]) for i in sorted(self._results)]

    @staticmethod
    def _no_agent_found(cfg: Config) -> bool:
        """The user named an agents folder (``--agents DIR``) and audits are configured, but not one
        agent was found: the audit evidence asked for is missing -- a required failure, not a skip."""
        return cfg.agents_dir is not None and bool(_audit_groups(cfg))

    @staticmethod
    def _no_agent_entry(cfg: Config) -> dict:
        patterns = ", ".join(str(g.get("agent") or g.get("glob")) for g in _audit_groups(cfg))
        return entry(
            "audit/agents",
            "audit",
            False,
            required=True,
            agents_dir=str(cfg.agents_dir),
            reason=f"{NO_EVIDENCE} (no agent in {cfg.agents_dir} matches the audit entries: {patterns[:300]})",
        )

    def summary(self, entries: list[dict]) -> str:
        enforced = [e for e in entries if e["required"]]
        if not entries:
            return f"skipped ({self._why_none(self._cfg)})" if self._cfg else "skipped"
        if any(e.get("no_evidence") for e in entries):
            return f"FAILED: {entries[0]['reason']}"
        return (
            f"{len(enforced)} enforced agents, {sum(e['violations'] for e in enforced)} violations in "
            f"{sum(e['steps'] for e in enforced):,} steps; {len(entries) - len(enforced)} in monitor mode "
            f"(informational)"
        )


def _audit_entry(task: dict, done: dict) -> dict:
    """Enforced audits (the config chose ``enforce``) are required; monitor-mode ones are informational."""
    result = done["result"]
    steps, violations = int(result["steps"]), int(result["violations"])
    passed = result.get("verdict", "pass" if violations == 0 else "fail") == "pass" and violations == 0
    stem = Path(task["agent"]).stem
    return entry(
        f"audit/{result['spec']}/{stem}",
        "audit",
        passed,
        required=task["enforce"] is not None,
        agent=task["agent"],
        agent_sha256=result.get("agent_sha256"),
        normalization_sha256=result.get("normalization_sha256"),
        spec=result["spec"],
        spec_hash=result.get("spec_hash"),
        built_hash=result.get("spec_built_hash"),
        spec_mismatch=result.get("spec_mismatch"),
        training_env_mismatch=result.get("training_env_mismatch"),  # the file's claim, compared, never applied
        mode=result.get("mode"),
        mode_source=f"certify config: {task['source']}",
        rescale=result.get("rescale"),
        anchor_fallback=task["anchor_fallback"],
        steps=steps,
        examples=int(result["episodes"]),
        violations=violations,
        failures=result.get("failures"),
        violation_rate=result.get("violation_rate"),
        max_violation=result.get("max_violation"),
        mean_return=result.get("mean_return"),
        crashes=result.get("crashes"),
        p_upper_95=clopper_pearson_upper(0, steps) if passed else None,
        trace=result.get("trace"),
        report=result.get("report"),
        seconds=done.get("seconds", 0.0),
    )


def _audit_groups(config: Config) -> list[dict]:
    """``[[audit.agents]]`` entries, plus the legacy ``[audit] glob`` (monitor mode)."""
    groups = list(config.audit.get("agents") or [])
    if config.audit.get("glob"):
        groups.append({"glob": config.audit["glob"]})
    return groups


def _unmatched_groups(config: Config) -> list[str]:
    """One note per audit entry whose agent or glob matches no file."""
    notes = []
    for i, g in enumerate(_audit_groups(config)):
        pattern = str(g.get("agent") or g.get("glob"))
        paths, _ = expand_agents([pattern], config.agents_dir)
        if not [p for p in paths if Path(p).is_file()]:
            mode = f"enforce {g['enforce']}" if g.get("enforce") else "monitor mode"
            notes.append(f"audit.agents[{i}] ({mode}): no agent matches {pattern}: not audited")
    return notes


def configured_agents(config: Config, label: str | None = None) -> list[dict]:
    """The audits to run: ``{agent, spec, enforce, anchor_fallback, source}``, sorted by path.

    Each ``[[audit.agents]]`` entry names ``agent = "path.zip"`` or ``glob = "..."`` (``{agents}``
    = ``--agents DIR``), optionally ``spec`` (default: a glob match ``.../<spec>/<name>.zip`` takes
    its folder's name, unless its ``.json`` metadata names one) and the mode *the config* chooses:
    ``enforce = "lin"|"pwl"|"hyp"`` (with ``anchor_fallback = "clip"``) audits the enforced
    deployment (required: no violation); without it, monitor mode (informational). An agent
    matched by several entries is audited once, by the first; an enforced entry whose agent an
    earlier entry of another mode takes is bad input (its required evidence would silently be missing).

    :param config: the config.
    :param label: the name of the (one) entry in error messages, for another section resolved here
        (``verify.agents[3]``); default ``audit.agents[i]``.
    :raises SdabError: a malformed entry, or an explicit agent file that does not exist.
    """
    from sdab_verify.vocab import SIGMAS

    found: dict[str, dict] = {}
    for i, g in enumerate(_audit_groups(config)):
        name = label or f"audit.agents[{i}]"
        where = f"{config.source}: {name}"
        if not isinstance(g, dict) or ("agent" in g) == ("glob" in g):
            raise SdabError(f'{where}: needs agent = "path.zip" or glob = "pattern"')
        unknown = sorted(set(g) - {"agent", "glob", "spec", "enforce", "anchor_fallback"})
        if unknown:
            raise SdabError(f"{where}: unknown key(s) {', '.join(unknown)}")
        enforce, fallback = g.get("enforce"), g.get("anchor_fallback")
        if enforce is not None and enforce not in SIGMAS:
            raise SdabError(f"{where}: enforce must be one of {', '.join(SIGMAS)} (or absent: monitor mode)")
        if fallback not in (None, "clip") or (fallback is not None and enforce not in ("pwl", "hyp")):
            raise SdabError(f'{where}: anchor_fallback = "clip" applies to enforce = "pwl" or "hyp" only')
        pattern = str(g.get("agent") or g.get("glob"))
        paths, _ = expand_agents([pattern], config.agents_dir)
        if "agent" in g and AGENTS_MARK not in pattern and not (paths and Path(paths[0]).is_file()):
            raise SdabError(f"{where}: agent not found: {g['agent']}")
        source = f"audit.agents[{i}]: " + (  # the plan's text (tests/test_certify_plan.py pins it)
            f"enforce {enforce}" + (f" + anchor_fallback {fallback}" if fallback else "") if enforce else "monitor mode"
        )
        for path in paths:
            if path in found:
                earlier = found[path]
                # the first entry wins: an enforced (required) entry's agent taken by another mode would
                # silently lose its evidence (an enforced entry first, a monitor catch-all after: fine)
                if enforce is not None and (earlier["enforce"], earlier["anchor_fallback"]) != (enforce, fallback):
                    raise SdabError(
                        f"{earlier['source'].split(':')[0]} and {name} both match {path} with different "
                        f"modes ({earlier['source'].split(': ', 1)[1]} / {source.split(': ', 1)[1]}): narrow the patterns"
                    )
                continue
            if not Path(path).is_file():
                if not os.path.lexists(path):  # an entry naming no file: listed under skipped (_unmatched_groups)
                    continue
                raise SdabError(  # a dangling link, a folder or a FIFO named *.zip: never dropped silently
                    f"{where}: {path} matches {pattern} but is not a readable agent file "
                    "(a dangling link, a folder or a special file): remove it or narrow the pattern"
                )
            found[path] = {
                "agent": path,
                "spec": str(g.get("spec") or _spec_of(Path(path), where)),
                "enforce": enforce,
                "anchor_fallback": fallback,
                "source": source,
            }
    return [found[p] for p in sorted(found)]


AGENTS_MARK = "{agents}"


def _spec_of(path: Path, where: str) -> str:
    """The spec of an agent found by a glob (an entry without ``spec``): its folder's name, as ``sdab
    train`` lays agents out (``<env>/<spec>/<stem>.zip``). The agent's ``.json`` metadata can refuse
    it, never choose: a sidecar naming another spec -- any shipped name, or a spec file whose module
    then ran -- had the agent checked against the spec of its choice (a network-mode entry PASSED on a
    loose spec file beside a violating agent).

    :raises SdabError: the metadata names another spec than the folder (set ``spec`` in the entry).
    """
    folder = path.parent.name
    meta = path.with_suffix(".json")
    if not meta.is_file():
        return folder
    try:
        recorded = json.loads(meta.read_text()).get("spec")
    except (OSError, ValueError, AttributeError, RecursionError):
        return folder  # unreadable metadata chooses nothing (the audit's own metadata check reports it)
    if recorded is not None and recorded != folder:
        shown = str(recorded).encode("ascii", "backslashreplace").decode()[:80]
        raise SdabError(
            f"{where}: {path}: its metadata names spec {shown!r}, its folder {folder!r}: the config chooses the "
            f"spec, never the agent file -- move the agent to a folder named after its spec, or set spec = ... "
            "in the entry"
        )
    return folder


#: the stages, in certificate order; add a stage here (and its kind in sdab_verify.certify.kinds)
