"""The verify stage: formal verification of trained policies (:mod:`sdab_verify.verify`) over the
whole domain of their spec, in the mode the config chooses (never the agent file).

Config (``[verify]``)::

    [verify]
    budget_s = 30          # wall-clock budget per agent
    per_spec = 1           # verify only the first agents (by path) of each spec; leave out for all

    [[verify.agents]]
    glob = "{agents}/*/*/*_lin_seed*.zip"
    enforce = "lin"        # by construction: rescaler proofs + spec check run and cited, the actor's finiteness verified
    # anchor_fallback = "clip"   # with enforce = "pwl"/"hyp": the wrapper's anchor fallback the agents run with
    # required = true      # default: required with `enforce`, informational without (a baseline's network)
    # missing_ok = true    # a required entry matching no agent is a skip note, not a failing check
                           # (default false; the packaged default sets it: its patterns describe sdab's layout)

An entry passes only on ``proved`` (every cell of the domain proved); a counterexample, unknown
cells at the end of the budget, or an agent the verifier cannot represent do not pass.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

from sdab_verify.certify.audits import AGENTS_MARK, configured_agents
from sdab_verify.certify.certificate import entry
from sdab_verify.certify.config import Config
from sdab_verify.certify.kinds import CheckKind, register
from sdab_verify.certify.stage import Context, Stage, Submit
from sdab_verify.errors import SdabError
from sdab_verify.vocab import PROVED, UNKNOWN

__all__ = ["VerifyStage", "check_verify_entries", "construction_gap", "run_verify_task", "verify_settings"]

#: counterexamples copied into a certificate entry (the verifier's own JSON keeps them all)
KEEP = 3


def verify_settings(cfg: Config) -> dict:
    """The validated ``[verify]`` section: ``budget_s``, ``per_spec``, ``agents`` (may be empty).

    :raises SdabError: unknown keys or bad values (exit code 2).
    """
    raw = dict(cfg.raw.get("verify") or {})
    unknown = sorted(set(raw) - {"budget_s", "per_spec", "agents"})
    if unknown:
        raise SdabError(f"{cfg.source}: verify: unknown key(s) {', '.join(unknown)}")
    budget = raw.get("budget_s", 30)
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not math.isfinite(budget) or budget <= 0:
        raise SdabError(f"{cfg.source}: verify.budget_s must be a positive number, got {budget!r}")
    per_spec = raw.get("per_spec")
    if per_spec is not None and (isinstance(per_spec, bool) or not isinstance(per_spec, int) or per_spec < 1):
        raise SdabError(f"{cfg.source}: verify.per_spec must be an int >= 1, got {per_spec!r}")
    groups = list(raw.get("agents") or [])
    required, missing_ok = [], []
    for i, g in enumerate(groups):
        if not isinstance(g, dict):
            raise SdabError(f"{cfg.source}: verify.agents[{i}] must be a table")
        flag = g.get("required", g.get("enforce") is not None)
        if not isinstance(flag, bool):
            raise SdabError(f"{cfg.source}: verify.agents[{i}].required must be true or false")
        if not isinstance(g.get("missing_ok", False), bool):
            raise SdabError(f"{cfg.source}: verify.agents[{i}].missing_ok must be true or false")
        required.append(flag)
        missing_ok.append(g.get("missing_ok", False))
    return {
        "budget_s": float(budget),
        "per_spec": per_spec,
        "agents": groups,
        "required": required,
        "missing_ok": missing_ok,
    }


def check_verify_entries(cfg: Config) -> None:
    """Resolve the ``[verify]`` section once, when the campaign starts: a malformed entry is bad
    input before any stage has run (the stage resolves it again when it is its turn).

    :raises SdabError: a malformed section or entry, or an explicit agent file that does not exist.
    """
    settings = verify_settings(cfg)
    if settings["agents"]:
        _agents(cfg, settings)


def _agents(cfg: Config, settings: dict, unmatched: list[dict] | None = None) -> list[dict]:
    """The agents to verify, resolved like the audit's (same globs, ``{agents}``, spec per folder).

    :param unmatched: receives ``{"index", "pattern", "enforce", "missing_ok"}`` of every required entry
        that matches no agent where the user pointed (``--agents DIR`` given, or a pattern without
        ``{agents}``)."""
    seen: dict[str, dict] = {}
    owner: dict[str, int] = {}  # agent -> the entry that took it
    for i, (group, required) in enumerate(zip(settings["agents"], settings["required"])):
        group = {k: v for k, v in group.items() if k not in ("required", "missing_ok")}
        shim = dataclasses.replace(cfg, audit={"agents": [group]})
        per_spec: dict[str, int] = {}
        found = configured_agents(shim, label=f"verify.agents[{i}]")
        pattern = str(group.get("agent") or group.get("glob"))
        if (
            not found
            and required
            and unmatched is not None
            and (cfg.agents_dir is not None or AGENTS_MARK not in pattern)
        ):
            unmatched.append(
                {
                    "index": i,
                    "pattern": pattern,
                    "enforce": group.get("enforce"),
                    "missing_ok": settings["missing_ok"][i],
                }
            )
        for a in found:  # sorted by path; the first entry matching an agent wins
            j = owner.setdefault(a["agent"], i)
            first = settings["agents"][j]
            # the anchor fallback is part of the mode: a pwl entry without it also proves the anchor feasible
            mode = (group.get("enforce"), group.get("anchor_fallback"), required)
            first_mode = (first.get("enforce"), first.get("anchor_fallback"), settings["required"][j])
            if j != i and required and first_mode != mode:
                raise SdabError(  # the first wins: this required entry's evidence would silently not be produced
                    f"{cfg.source}: verify.agents[{j}] and verify.agents[{i}] both match {a['agent']} with different "
                    "modes (enforce / anchor_fallback / required): narrow the patterns"
                )
            per_spec[a["spec"]] = per_spec.get(a["spec"], 0) + 1
            if a["agent"] not in seen and (not settings["per_spec"] or per_spec[a["spec"]] <= settings["per_spec"]):
                seen[a["agent"]] = {**a, "required": required}
    return [seen[p] for p in sorted(seen)]


def run_verify_task(task: dict) -> dict:
    """One agent's formal verification (in a worker, or in-process) -> its certificate entry."""
    from sdab_verify.spec import load
    from sdab_verify.verify import verify_agent

    t0 = time.perf_counter()
    spec = load(task["spec"])
    name = f"verify/{spec.name}/{Path(task['agent']).stem}"
    common = {
        "required": task["required"],
        "agent": task["agent"],
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "built_hash": spec.built_hash,
        "built": {spec.name: spec.built_hash},
        "enforce": task["enforce"],
        "anchor_fallback": task.get("anchor_fallback"),
        "mode_source": f"certify config: {task['source']}",
        "budget_s": task["budget_s"],
    }
    try:
        result = verify_agent(
            task["agent"],
            spec,
            budget_s=task["budget_s"],
            enforce=task["enforce"],
            anchor_fallback=task.get("anchor_fallback"),
        )
    except SdabError as err:  # an agent the verifier cannot represent: not verified, never passed
        return entry(
            name, "verify", False, verdict=UNKNOWN, reason=str(err), seconds=time.perf_counter() - t0, **common
        )
    gap = construction_gap(result.by_construction) if result.verdict != PROVED else None
    return entry(
        name,
        "verify",
        result.verdict == PROVED,
        verdict=result.verdict,
        **({"reason": gap} if gap else {}),  # why a by-construction verdict is not proved: its shares do not say
        mode=result.mode,
        shares=result.shares,
        decided_share=result.decided_share,
        n_counterexamples=result.n_counterexamples,
        worst_counterexamples=result.counterexamples[:KEEP],
        agent_sha256=result.agent.get("sha256"),  # the bytes verified (an audit entry names the bytes it ran)
        normalization_sha256=result.agent.get("normalization_sha256"),
        seconds=time.perf_counter() - t0,
        **common,
    )


def construction_gap(by_construction: dict | None) -> str | None:
    """Why a by-construction verdict is not proved whatever the search found: the rescaler proof that
    does not go through, or the spec check's needed obligations that are not proved (None: neither).

    >>> construction_gap({"rescaler_proof": {"ok": False, "failed": ["L1 (symbolic)"]},
    ...                   "rescaler": "lin", "spec_check": {"proved": True, "obligations": []}})
    "the rescaler's own proofs do not go through on this code (L1 (symbolic)): no guarantee to cite"

    :param by_construction: :attr:`sdab_verify.verify.VerifyResult.by_construction`.
    """
    if not by_construction:
        return None
    gaps = []
    proof = by_construction.get("rescaler_proof") or {}
    if proof and not proof.get("ok"):
        failed = ", ".join(map(str, proof.get("failed") or ())) or "no detail"
        gaps.append(f"the rescaler's own proofs do not go through on this code ({failed}): no guarantee to cite")
    check = by_construction.get("spec_check") or {}
    if not check.get("proved", False):
        open_ = [
            f"{o['name']} {o['verdict']}"
            for o in check.get("obligations") or ()
            if o.get("verdict") != PROVED and o.get("needed", True)
        ]
        gaps.append(
            f"the spec check for sigma_{by_construction.get('rescaler')} does not pass "
            f"({', '.join(open_) or 'no obligation needed'}): the rescaler's guarantee does not cover this spec"
        )
    return "; ".join(gaps) or None


class VerifyStage(Stage):
    name = "verify"
    unit = "agents"
    submit_order = 2

    def __init__(self) -> None:
        self._results: dict[int, dict] = {}
        self._tasks: list[dict] | None = None
        self._unmatched: list[dict] = []

    def tasks(self, ctx: Context) -> list[dict]:
        if self._tasks is None:
            settings = verify_settings(ctx.cfg)
            agents = _agents(ctx.cfg, settings, self._unmatched) if settings["agents"] else []
            self._tasks = [{**a, "budget_s": settings["budget_s"], "index": i} for i, a in enumerate(agents)]
            for u in [u for u in self._unmatched if u["missing_ok"]]:  # said, not failed: the entry allows it
                ctx.skipped.append(
                    {"stage": "verify", "reason": f"verify.agents[{u['index']}] matches no agent: {u['pattern'][:300]}"}
                )
            self._unmatched = [u for u in self._unmatched if not u["missing_ok"]]
            if settings["agents"] and not self._tasks and not self._unmatched:  # else: a failing entry says it
                ctx.skipped.append(
                    {"stage": "verify", "reason": "no configured agent found (sdab certify --agents DIR)"}
                )
        return self._tasks

    def total(self, ctx: Context) -> float:
        return float(len(self.tasks(ctx)))

    def start(self, ctx: Context) -> Submit:
        return [(run_verify_task, t) for t in self.tasks(ctx)]

    def on_result(self, ctx: Context, task: dict, result: dict) -> tuple[float, Submit]:
        self._results[task["index"]] = result
        ctx.progress.advance(self.name, 0, count=len(self._results), count_total=len(self.tasks(ctx)))
        return 1.0, []

    def entries(self, ctx: Context) -> list[dict]:
        self.tasks(ctx)
        return [self._results[i] for i in sorted(self._results)] + [_no_agent_entry(u) for u in self._unmatched]

    def summary(self, entries: list[dict]) -> str:
        if not entries:
            return "none configured" if self._tasks is None or not self._unmatched else "no agent"
        missing = [e for e in entries if e.get("no_evidence")]
        if missing:
            return f"FAILED: {missing[0]['reason']}"
        req = [e for e in entries if e["required"]]
        return (
            f"{sum(e['passed'] for e in req)} of {len(req)} required agents proved over the whole domain; "
            f"{len(entries) - len(req)} informational"
        )


def _no_agent_entry(unmatched: dict) -> dict:
    """A required ``[[verify.agents]]`` entry that found no agent: the formal evidence asked for is
    missing -- a required failure, never a silent drop (another entry's agents passing or not)."""
    i, mode = unmatched["index"], f"enforce {unmatched['enforce']}" if unmatched["enforce"] else "network"
    return entry(
        f"verify/agents[{i}]",
        "verify",
        False,
        required=True,
        verdict=UNKNOWN,
        no_evidence=True,
        reason=f"no evidence: verify.agents[{i}] ({mode}, required) matches no agent: {unmatched['pattern'][:300]}",
    )


def _describe(e: dict) -> str:
    shares = e.get("shares") or {}
    text = ", ".join(f"{k} {100 * v:.3f}%" for k, v in shares.items())
    searched = f" (search: {text} of the domain)" if shares else ""
    if e.get("reason"):
        return f"{e.get('verdict', UNKNOWN)}: {e['reason']}{searched}"
    return f"{e.get('verdict', UNKNOWN)} ({text} of the domain)"


register(CheckKind("verify", "verify", False, _describe))
