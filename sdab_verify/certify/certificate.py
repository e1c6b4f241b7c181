"""The certificate: check entries, the evidence summary, hashes and versions; written atomically.

Per check: its verdict, examples, executed steps, worst margin to the bounds and -- when no
violation was seen -- the one-sided 95 % Clopper-Pearson upper bound on the per-step violation
probability (reading the checked steps as independent trials, which rollouts are not exactly: the
bound summarizes the evidence, it is not a guarantee). A sampled check with 0 executed steps fails
("no evidence"). Everything but ``timing`` is a function of the inputs.

Atomic: a ``passed: false, complete: false`` marker replaces any old certificate before a
campaign starts (and again, with the reason, when it is interrupted), and the final files replace
it atomically, the JSON last -- an interrupted or killed run never leaves a passing certificate.

>>> round(clopper_pearson_upper(0, 1000), 6)
0.002991
"""

from __future__ import annotations

import functools
import hashlib
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdab_verify.certify.kinds import NO_EVIDENCE, kind_of
from sdab_verify.certify.render import not_passed_reason, replay_command
from sdab_verify.fuzz.cases import vec
from sdab_verify.fuzz.harness import RolloutOutcome, events_json, guarded
from sdab_verify.spec import Spec
from sdab_verify.vocab import json_safe, versions

__all__ = [
    "SCHEMA_VERSION",
    "Certificate",
    "clopper_pearson_upper",
    "entry",
    "sampled_entry",
    "build_certificate",
    "write_certificate",
    "write_incomplete",
    "write_error",
    "write_all",
    "certificate_paths",
    "save_counterexample",
    "code_hashes",
    "code_digest",
]

SCHEMA_VERSION = 1


@dataclass
class Certificate:
    """The campaign's result: ``data`` is the certificate JSON; ``paths`` its three files."""

    data: dict[str, Any]
    paths: dict[str, Path]

    @property
    def passed(self) -> bool:
        return bool(self.data["passed"])

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1

    def check(self, name: str) -> dict[str, Any]:
        """The entry of the check called ``name``.

        :raises KeyError: no such check.
        """
        for c in self.data["checks"]:
            if c["name"] == name:
                return c
        raise KeyError(name)


def clopper_pearson_upper(violations: int, trials: int, confidence: float = 0.95) -> float | None:
    """One-sided Clopper-Pearson upper bound on a Bernoulli probability (None without trials).

    :param violations: observed failures.
    :param trials: observed trials.
    :param confidence: the one-sided confidence level.
    """
    from scipy.stats import beta

    if trials <= 0:
        return None
    if violations >= trials:
        return 1.0
    return float(beta.ppf(confidence, violations + 1, trials - violations))


def entry(name: str, kind: str, passed: bool, *, required: bool, seconds: float = 0.0, **data: Any) -> dict:
    """A check entry; a sampled kind with 0 executed steps fails ("no evidence").

    :param name: the check's name (``<kind>/<spec>/<rescaler>`` by convention).
    :param kind: a kind of :data:`sdab_verify.certify.kinds.KINDS`.
    :param passed: the verdict on the evidence.
    :param required: whether the certificate's verdict depends on it.
    :param seconds: its duration (moves into ``timing``).
    """
    base = {
        "name": name,
        "kind": kind,
        "passed": bool(passed),
        "required": required,
        "steps": 0,
        "examples": 0,
        "max_violation": None,
        "p_upper_95": None,
    }
    base.update(data)
    if kind_of(base).sampled and not base["steps"]:
        why = base.get("reason")  # a stage may say where the evidence went missing: "no evidence: ... (why)"
        reason = why if isinstance(why, str) and why.startswith(NO_EVIDENCE) else NO_EVIDENCE
        base.update(passed=False, no_evidence=True, reason=reason, p_upper_95=None)
    base["_seconds"] = seconds
    return base


COUNTS = (
    "examples",
    "steps",
    "refusals",
    "outside_domain",
    "violations",
    "outside_action_space",
    "reference_checks",
    "reference_disagreements",
)


def sampled_entry(
    name: str, kind: str, total: dict, worst: float | None, passed: bool, *, seconds: float, **data: Any
) -> dict:
    """A check entry for sampled evidence: counts, worst margin, and the CP bound when nothing failed.

    A counted violation, action outside the action space or symbolic disagreement fails it whatever
    ``passed`` says (the counts are the monitors' own; a lost counterexample is no pass).
    """
    counted = [k for k in ("violations", "outside_action_space", "reference_disagreements") if total.get(k)]
    clean = passed and not counted
    if passed and counted:
        data.setdefault("reason", f"{', '.join(counted)} counted by the monitors")
    return entry(
        name,
        kind,
        clean,
        required=True,
        **total,
        violation_rate=total["violations"] / total["steps"] if total["steps"] else 0.0,
        worst_margin=worst,
        max_violation=max(worst, 0.0) if worst is not None else None,
        p_upper_95=clopper_pearson_upper(0, total["steps"]) if clean else None,
        counterexample=None,
        seconds=seconds,
        **data,
    )


def build_certificate(
    checks: list[dict],
    *,
    source: str,
    sha256: str,
    seed: int,
    output_dir: str,
    budget: dict,
    spec_refs: Sequence[str] = (),
    agents: Sequence[str] | dict[str, str] = (),
    skipped: Sequence[dict] = (),
    built: dict[str, str] | None = None,
    started: float | None = None,
    seconds: float = 0.0,
    workers: int = 1,
    extra: dict | None = None,
) -> dict:
    """The certificate dict from check entries (shared by ``sdab certify`` and the pytest plugin).

    Everything but ``timing`` is a function of the inputs (deterministic content). Passing needs
    at least one required check about a spec or a policy (``prove`` alone is not one: the
    rescaler proofs say nothing about either) and every required check passed.

    :param checks: the entries (their ``_seconds`` move into ``timing.per_check``).
    :param source: the config's source; ``sha256`` its hash; ``seed`` its seed.
    :param output_dir: where the campaign files went.
    :param budget: the budget's description.
    :param spec_refs: specs whose source hashes to record; ``agents`` agent files to hash, or
        ``{path: sha256}`` of the bytes the checks ran (hashed, and checked unchanged, by the caller).
    :param skipped: stages skipped, with reasons.
    :param built: ``{spec name: Spec.built_hash}`` of the specs the checks ran on (``hashes.built``).
    :param extra: more top-level fields (e.g. the backend).
    """
    required = [c for c in checks if c["required"]]
    # the rescaler proofs alone (every other stage skipped: no --agents) certify no spec or policy
    passed = any(c["kind"] != "prove" for c in required) and all(c["passed"] for c in required)
    started = time.time() if started is None else started
    timing = {
        "started_at": _iso(started),
        "finished_at": _iso(time.time()),
        "seconds": round(seconds, 3),
        "per_check": {c["name"]: round(c.pop("_seconds", 0.0), 3) for c in checks},
        "workers": workers,
    }
    return {
        "schema": SCHEMA_VERSION,
        "passed": passed,
        "complete": True,
        "exit_code": 0 if passed else 1,
        "config": {"source": source, "sha256": sha256, "seed": seed, "output_dir": output_dir},
        "budget": budget,
        "summary": {
            "checks": len(checks),
            "required": len(required),
            "failed": [c["name"] for c in required if not c["passed"]],
            "informational_failed": [c["name"] for c in checks if not c["required"] and not c["passed"]],
            "fuzz_steps": sum(c["steps"] for c in checks if c["kind"].startswith("fuzz")),
            "audit_steps": sum(c["steps"] for c in checks if c["kind"] == "audit"),
        },
        "checks": checks,
        "skipped": list(skipped),
        "hashes": {**_hashes(sha256, spec_refs, agents, checks), "built": dict(sorted((built or {}).items()))},
        "versions": versions(),
        "timing": timing,
        **(extra or {}),
    }


def certificate_paths(prefix: str | os.PathLike) -> dict[str, Path]:
    """``{"json", "md", "junit"}`` paths for a certificate prefix (a known suffix is dropped)."""
    base = str(prefix)
    for suffix in (".json", ".md", ".junit.xml"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
    return {"json": Path(base + ".json"), "md": Path(base + ".md"), "junit": Path(base + ".junit.xml")}


def write_certificate(data: dict, prefix: str | os.PathLike) -> dict[str, Path]:
    """Write ``<prefix>.md``, ``.junit.xml`` and, last, ``.json`` (each atomically)."""
    cert = Certificate(data, certificate_paths(prefix))
    write_all(cert)
    return cert.paths


def write_all(cert: Certificate) -> None:
    """The final files; the JSON last (it replaces the incomplete marker)."""
    from sdab_verify.atomic import write_json_atomic, write_text_atomic
    from sdab_verify.certify.render import junit, render_markdown

    write_text_atomic(cert.paths["md"], render_markdown(cert.data))
    junit_text = junit(cert.data["checks"], skipped=cert.data["skipped"], incomplete=_not_passed_otherwise(cert.data))
    write_text_atomic(cert.paths["junit"], junit_text)
    write_json_atomic(cert.paths["json"], json_safe(cert.data))


def _not_passed_otherwise(data: dict) -> str | None:
    """Why a certificate that failed no required check does not pass (the JUnit file must fail whenever
    the certificate does: a CI test report reads it): incomplete, or nothing required."""
    if data["passed"]:
        return None
    if not data.get("complete", True):
        return str(data.get("reason") or "incomplete: NOT a passing certificate")
    return not_passed_reason(data)


def write_incomplete(paths: dict[str, Path], head: dict, started: float, reason: str | None = None) -> None:
    """The ``passed: false, complete: false`` marker (before a campaign, and when it is interrupted).

    :param head: ``config`` and ``budget`` fields to record.
    :param reason: why it is incomplete (default: started and not finished).
    """
    from sdab_verify.atomic import write_json_atomic, write_text_atomic
    from sdab_verify.certify.render import junit

    reason = reason or (
        f"sdab certify started at {_iso(started)} and has not finished; if no run is in progress it was interrupted"
    )
    reason += " -- this is NOT a passing certificate"
    marker = {
        "schema": SCHEMA_VERSION,
        "passed": False,
        "complete": False,
        "incomplete": True,
        "exit_code": 1,
        "reason": reason,
        **head,
        "checks": [],
        "hashes": {},
        "timing": {"started_at": _iso(started)},
    }
    write_json_atomic(paths["json"], json_safe(marker))  # first: the JSON is what CI reads
    write_text_atomic(paths["md"], f"# sdab certify: INCOMPLETE -- not a certificate\n\n{reason}.\n")
    write_text_atomic(paths["junit"], junit([], incomplete=reason))


def write_error(paths: dict[str, Path], head: dict, started: float, error: Exception, exit_code: int) -> None:
    """The files of a campaign that stopped on bad input: ``passed: false`` with the error."""
    from sdab_verify.atomic import write_json_atomic, write_text_atomic
    from sdab_verify.certify.render import junit

    data = {
        "schema": SCHEMA_VERSION,
        "passed": False,
        "complete": False,
        "exit_code": exit_code,
        "error": str(error),
        **head,
        "checks": [],
        "hashes": {},
        "timing": {"started_at": _iso(started), "finished_at": _iso(time.time())},
    }
    write_text_atomic(paths["md"], f"# sdab certify: ERROR -- not a certificate\n\n{error}\n")
    write_text_atomic(paths["junit"], junit([], incomplete=f"error: {error}"))
    write_json_atomic(paths["json"], json_safe(data))


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


#: the code a certificate vouches for: modules and subpackages of sdab_verify (hashed file by file)
CERTIFYING_CODE = (
    "rescale",
    "_rescale_kernels",
    "spec",
    "spec_compile",
    "envs",
    "vocab",
    "wrappers",
    "check",
    "prove",
    "strategies",
    "fuzz",
    "certify",
    "distributions",
    "audit",
    "loading",
    "verify",
    "proofs",  # installed as sdab_verify.proofs from the repository's proofs/ (the prove stage's provers)
    "pytest_plugin",
    "algos",  # the policy classes the loader rebuilds sdab agents with: what the audit and the fuzz run
    "hyperparams",  # algos' std clamp
    "traces",  # the audit's margins are read from its trace
    "trace_reader",
    "cli",  # the seed / number parsers every stage's input passes through
    "inputs",  # how a config / case file is read
)


def code_hashes() -> dict[str, str]:
    """sha256 of every file of the certifying code (:data:`CERTIFYING_CODE`), by package path.

    >>> "sdab_verify/spec.py" in code_hashes()
    True
    """
    package = Path(__file__).resolve().parents[1]
    code = {}
    for name in CERTIFYING_CODE:
        folder = _subpackage_folder(package, name)
        files = (
            [package / f"{name}.py"]
            if (package / f"{name}.py").is_file()
            else sorted(folder.rglob("*.py"))
            if folder is not None
            else []
        )
        for f in files:  # a subpackage mapped from elsewhere (proofs/ in a checkout) keeps its package path
            where = f.relative_to(package) if f.is_relative_to(package) else Path(name) / f.relative_to(folder)
            code[f"sdab_verify/{where.as_posix()}"] = hashlib.sha256(f.read_bytes()).hexdigest()
    return dict(sorted(code.items()))


def _subpackage_folder(package: Path, name: str) -> Path | None:
    """Where the subpackage ``sdab_verify.<name>`` lives: inside the package, or -- ``sdab_verify.proofs``
    in a development checkout -- wherever the package mapping puts it (it was never hashed there)."""
    import importlib.util

    if (package / name).is_dir():
        return package / name
    try:
        found = importlib.util.find_spec(f"sdab_verify.{name}")
    except (ImportError, ValueError):
        return None
    locations = list(getattr(found, "submodule_search_locations", None) or []) if found else []
    return Path(locations[0]).resolve() if locations else None


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """One sha256 over :func:`code_hashes`: names the certifying code (e.g. in cache keys: results
    computed by other code, of the same version string, are not reused)."""
    return hashlib.sha256(repr(sorted(code_hashes().items())).encode()).hexdigest()


def _hashes(
    config_sha: str, spec_refs: Sequence[Any], agents: Sequence[str] | dict[str, str], checks: list[dict]
) -> dict:
    """sha256 of the config, every referenced spec's source, the certifying code, and every agent."""
    from sdab_verify.spec import load

    specs = {}
    for ref in spec_refs:
        s = load(ref)
        specs[s.name] = s.content_hash
    for c in checks:
        if c.get("spec") and c.get("spec_hash"):
            specs.setdefault(c["spec"], c["spec_hash"])
    code = code_hashes()
    hashed = {c["agent"]: c.get("agent_sha256") for c in checks if c["kind"] == "audit" and c.get("agent")}
    for c in checks:  # the bytes each verify entry's proof is about (a certificate of verify entries alone listed none)
        if c["kind"] == "verify" and c.get("agent") and c.get("agent_sha256"):
            hashed.setdefault(c["agent"], c["agent_sha256"])
    for a in agents:  # given digests: the bytes the campaign checked, not a file re-saved since
        hashed[a] = agents[a] if isinstance(agents, dict) else hashlib.sha256(Path(a).read_bytes()).hexdigest()
    return {
        "config": config_sha,
        "specs": dict(sorted(specs.items())),
        "code": dict(sorted(code.items())),
        "agents": dict(sorted(hashed.items())),
    }


# -- counterexamples ----------------------------------------------------------------------------------
def save_counterexample(
    name: str,
    failure: dict,
    out: Path,
    replay: Callable[[], RolloutOutcome],
    spec_ref: str | Spec,
    rescale: str,
    **context: Any,
) -> dict:
    """Write the shrunk case (``counterexamples/<name>.json``) and its Rerun trace (``traces/<name>.rrd``).

    :param failure: ``{"case": case JSON, "summary": str, "events": [...], "note": str}``.
    :param replay: re-runs the case with ``record=True`` (for the states visited and the trace).
    :param context: recorded in the case file (seed, config, target ...).
    """
    from sdab_verify.atomic import write_json_atomic

    stem = name.replace("/", "__").replace(":", "_")
    case_path, trace_path = out / "counterexamples" / f"{stem}.json", out / "traces" / f"{stem}.rrd"
    outcome = guarded(lambda _: replay(), None)
    events = events_json(outcome.events) if outcome.failed else failure["events"]
    env_index = events[0].get("env", 0) if events else 0
    records = outcome.records[env_index] if outcome.records and env_index < len(outcome.records) else []
    replayable = failure["case"].get("policy", {}).get("kind") != "callable" and not context.get("env_factory")
    document = {
        "schema": SCHEMA_VERSION,
        "check": name,
        **json_safe(context),
        "case": failure["case"],
        "summary": failure["summary"],
        "note": failure.get("note", ""),
        "events": failure["events"],
        "failing_env": env_index,
        "states": json_safe([vec(r["obs"]) for r in records]),
        "failing_state": events[0].get("obs") if events else None,
        "reproduced": outcome.failed,
        "replay": replay_command(case_path)
        if replayable
        else "not replayable from the file alone (the policy or environment is your own code)",
    }
    write_json_atomic(case_path, json_safe(document))
    trace_error = None
    try:
        _write_trace(trace_path, name, spec_ref, rescale, failure["summary"], events, records)
    except Exception as err:  # noqa: BLE001 - a broken step (e.g. an action of the wrong shape) must not lose the failure
        trace_error = f"{type(err).__name__}: {str(err)[:200]}"
    return {
        "case": str(case_path),
        "trace": None if trace_error else str(trace_path),
        "trace_error": trace_error,
        "summary": failure["summary"],
        "events": failure["events"][:3],
        "shrunk": True,
        "reproduced": outcome.failed,
        "size": _case_size(failure["case"]),
    }


def _case_size(case: dict) -> dict:
    if case.get("kind") == "states":
        return {"states": len(case["states"])}
    return {"envs": len(case["envs"]), "horizon": case["horizon"], "policy": case["policy"]["kind"]}


def _write_trace(
    path: Path, name: str, spec_ref: str | Spec, rescale: str, summary: str, events: list[dict], records: list[dict]
) -> Path:
    """The failing sub-env's steps, with the monitor's violations (and symbolic bounds where they disagree)."""
    from sdab_verify.spec import load
    from sdab_verify.traces import TraceWriter

    spec = load(spec_ref)
    meta = {
        "producer": "sdab certify",
        "check": name,
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "rescale": rescale,
        "summary": summary,
        "events": events,
    }
    with TraceWriter(path, spec.obs_names, spec.act_dim, application_id="sdab_certify", metadata=meta) as writer:
        by_t, logged = {}, set()
        for r in records:
            writer.log_step(
                r["episode"],
                r["step"],
                r["obs"],
                r["action"],
                r["low"],
                r["high"],
                action_norm=r["action_norm"],
                check=False,
            )
            by_t[r["t"]] = writer.steps_logged - 1
        failing_env = events[0].get("env", 0) if events else 0
        for e in events:
            if e.get("env", 0) != failing_env or e.get("t") not in by_t or e.get("action") is None or e["t"] in logged:
                continue
            low, high = (
                (e.get("symbolic_low"), e.get("symbolic_high"))
                if e["kind"] == "reference-disagreement"
                else (e.get("low"), e.get("high"))
            )
            if low is not None and high is not None:
                logged.add(e["t"])
                writer.log_violation(e["episode"], e["step"], e["obs"], e["action"], low, high, t=by_t[e["t"]])
        for ep in sorted({r["episode"] for r in records}):
            writer.log_episode_end(ep, length=sum(1 for r in records if r["episode"] == ep))
    return path
