"""Rendering a certificate: one line per check, the JUnit XML, the Markdown page, the closing summary.

Informational checks (recorded, not required) are shown as such, each with its failure kind --
never as "FAILED". A required check that failed is the only thing marked as a failure.

>>> check_line({"name": "check/x/pwl", "kind": "check", "passed": False, "required": False, "steps": 0,
...             "counterexamples": [{"obligation": "anchor-feasible[0]", "verdict": "counterexample"}]})
'check/x/pwl: informational, counterexample: anchor-feasible[0]'
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sdab_verify.certify.kinds import describe_failure, kind_of
from sdab_verify.vocab import json_safe

__all__ = ["check_line", "junit", "render_markdown", "closing_summary", "replay_command", "not_passed_reason"]

#: why a complete certificate with only passing required checks does not pass
PROOFS_ALONE = "only the rescaler proofs were required: the rescaler proofs alone certify no spec or policy"


def not_passed_reason(data: dict) -> str | None:
    """Why a complete certificate that failed no required check does not pass (None: it passed, or
    a required check failed, which says why itself).

    >>> not_passed_reason({"passed": False, "checks": [{"kind": "prove", "required": True, "passed": True}]})
    'only the rescaler proofs were required: the rescaler proofs alone certify no spec or policy'
    """
    required = [c for c in data["checks"] if c["required"]]
    if data["passed"] or any(not c["passed"] for c in required):
        return None
    return PROOFS_ALONE if required else "no required check: nothing was certified"


def replay_command(case_path: str | Path) -> str:
    """The command that re-runs a saved fuzz counterexample, quoted for the shell.

    Run it in the directory ``sdab certify`` ran in: the case keeps the spec reference exactly as
    the config gave it (a shipped name or ``path/to/spec.py:NAME``).

    >>> replay_command("out dir/counterexamples/fuzz__x.json")
    "sdab certify --replay 'out dir/counterexamples/fuzz__x.json'"
    """
    return f"sdab certify --replay {shlex.quote(str(case_path))}"


def check_line(c: dict) -> str:
    """One line: the verdict (passed / FAILED / informational + failure kind) and the evidence."""
    if c["passed"]:
        parts = [f"{c['name']}: passed"]
    elif c["required"]:
        parts = [f"{c['name']}: FAILED, {describe_failure(c)}"]
    else:
        parts = [f"{c['name']}: informational, {describe_failure(c)}"]
    if c["steps"]:
        parts.append(f"{c['steps']} steps in {c['examples']} examples")
    if c["passed"] and c.get("p_upper_95") is not None:
        parts.append(f"p_upper_95 {c['p_upper_95']:.3g}")
    return ", ".join(parts)


def junit(checks: list[dict], *, skipped: Sequence[dict] = (), incomplete: str | None = None) -> str:
    """JUnit XML: one testcase per check; required failures are ``<failure>``, informational findings
    (a check that did not pass, not required) and skipped stages ``<skipped>`` -- never a passing
    testcase for a check that did not pass -- and passed checks pass."""
    import xml.etree.ElementTree as ET

    failures = sum(1 for c in checks if c["required"] and not c["passed"]) + (1 if incomplete else 0)
    findings = sum(1 for c in checks if not c["required"] and not c["passed"])
    tests = len(checks) + len(skipped) + (1 if incomplete else 0)
    suite = ET.Element(
        "testsuite",
        name="sdab-certify",
        tests=str(tests),
        failures=str(failures),
        errors="0",
        skipped=str(len(skipped) + findings),
    )
    if incomplete:
        case = ET.SubElement(suite, "testcase", classname="sdab.certify", name="certificate")
        ET.SubElement(case, "failure", message=incomplete)
    for c in checks:
        case = ET.SubElement(suite, "testcase", classname=f"sdab.certify.{c['kind']}", name=c["name"])
        if not c["passed"] and c["required"]:
            failure = ET.SubElement(case, "failure", message=describe_failure(c))
            evidence = c.get("counterexample") or c.get("counterexamples") or c.get("failed") or c.get("reason")
            failure.text = json.dumps(json_safe(evidence), indent=2, sort_keys=True)
        elif not c["passed"]:  # recorded, not required: not a pass either
            ET.SubElement(case, "skipped", message=f"informational (not required): {describe_failure(c)}")
        ET.SubElement(case, "system-out").text = check_line(c)
    for s in skipped:
        case = ET.SubElement(suite, "testcase", classname=f"sdab.certify.{s['stage']}", name=s["stage"])
        ET.SubElement(case, "skipped", message=s["reason"])
    root = ET.Element("testsuites", name="sdab certify", tests=suite.get("tests"), failures=suite.get("failures"))
    root.append(suite)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def render_markdown(data: dict) -> str:
    """The human-readable certificate."""
    verdict = "PASSED" if data["passed"] else "FAILED"
    budget = data["budget"]
    lines = [
        f"# sdab certify: {verdict}",
        "",
        f"Config `{data['config']['source']}` (sha256 `{data['config']['sha256'][:16]}…`), seed "
        f"{data['config']['seed']}, budget `{budget['name']}` ({budget['steps']} rollout steps, "
        f"{budget.get('state_examples', 0)} state examples per check). Generated {data['timing']['finished_at']} "
        f"in {data['timing']['seconds']:.1f} s{_cpu(data['timing'])}. Campaign output: "
        f"`{data['config']['output_dir']}`.",
        "",
        closing_summary(data, markdown=True),
        "",
        "p_upper_95: one-sided 95 % Clopper-Pearson upper bound on the per-step violation probability when "
        "no violation was seen (steps read as independent trials). Max violation: largest amount an executed "
        "action left its bounds (0 = none). Informational checks are recorded, not required: their findings "
        "are listed with their kind below.",
        "",
        "| check | kind | required | verdict | examples | steps | refusals | max violation | p_upper_95 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in data["checks"]:
        mark = "✅ pass" if c["passed"] else ("❌ FAIL" if c["required"] else "ℹ️ informational")
        lines.append(
            f"| `{c['name']}` | {c['kind']} | {'yes' if c['required'] else 'info'} | {mark} | "
            f"{c['examples'] or ''} | {c['steps'] or ''} | {c.get('refusals', '') or ''} | "
            f"{_fmt(c.get('max_violation')) if kind_of(c).sampled else ''} | {_fmt(c.get('p_upper_95'))} |"
        )
    for s in data["skipped"]:
        lines.append(f"| `{s['stage']}` | {s['stage']} | — | skipped: {s['reason']} | | | | | |")
    failing = [c for c in data["checks"] if not c["passed"]]
    if failing:
        lines += ["", "## Failures and informational findings", ""]
        lines += [_finding(c) for c in failing]
    lines += ["", "## Content hashes", "", "| item | sha256 |", "|---|---|"]
    hashes = data["hashes"]
    lines.append(f"| config | `{hashes['config']}` |")
    for group in ("specs", "agents", "code"):
        for k, v in hashes[group].items():
            lines.append(f"| {group[:-1]} `{k}` | `{v}` |")
    lines += ["", "## Versions", "", ", ".join(f"{k} {v}" for k, v in data["versions"].items()), ""]
    return "\n".join(lines)


def _finding(c: dict) -> str:
    tag = "" if c["required"] else " (informational)"
    if c.get("counterexample"):
        ce = c["counterexample"]
        return (
            f"- **{c['name']}**{tag}: {ce['summary']}. Shrunk case `{ce['case']}` "
            f"({', '.join(f'{k}={v}' for k, v in ce['size'].items())}; replay: "
            f"`{replay_command(ce['case'])}`), "
            + (
                f"trace `{ce['trace']}` (`sdab inspect`)."
                if ce.get("trace")
                else f"no trace ({ce.get('trace_error')})."
            )
        )
    if c.get("counterexamples"):
        from sdab_verify.check.cli import replay_hint

        out = []
        ref = c.get("spec_ref") or c.get("spec")  # the reference the config gave (a name or a path)
        for o in c["counterexamples"]:
            ex = o["counterexample"] or {}
            obs = ", ".join(f"{k}={float(v)!r}" for k, v in (ex.get("obs") or {}).items())
            hint = (
                f" (replay: `{replay_hint(ref, ex.get('obs_vector') or list(ex['obs'].values()))}`)"
                if obs and ref
                else ""
            )
            out.append(
                f"- **{c['name']}**{tag}: `{o['obligation']}` {o['verdict']}"
                + (f" at {obs}: {ex.get('violation', '')}{hint}" if obs else f" -- {o.get('reason') or ''}")
            )
        return "\n".join(out)
    return f"- **{c['name']}**{tag}: {describe_failure(c)}"


def closing_summary(data: dict, markdown: bool = False) -> str:
    """What the campaign proved and measured, stage by stage (the CLI's last lines, the page's top)."""
    checks = data["checks"]
    by_kind: dict[str, list[dict]] = {}
    for c in checks:
        by_kind.setdefault(c["kind"], []).append(c)
    lines = []
    for c in by_kind.get("prove", []):
        lines.append(
            f"prove: {c.get('obligations', 0)} proof obligations of the rescalers "
            f"{'all proved' if c['passed'] else 'NOT all proved'}"
        )
    req = [c for c in by_kind.get("check", []) if c["required"]]
    if req:
        pairs = ", ".join(f"{c['spec']}/{c['rescale']}" for c in req)
        ok = sum(c["passed"] for c in req)
        lines.append(
            f"check: {ok} of {len(req)} required (spec, rescaler) pairs proved for every state of the declared "
            f"domain ({pairs})"
        )
    fuzz = [c for k in ("fuzz-rollouts", "fuzz-states") for c in by_kind.get(k, [])]
    if fuzz:
        steps = sum(c["steps"] for c in fuzz)
        bad = [c["name"] for c in fuzz if not c["passed"]]
        worst = max((c["p_upper_95"] for c in fuzz if c.get("p_upper_95") is not None), default=None)
        tail = f"; every check's p_upper_95 <= {worst:.2g}" if worst is not None and not bad else ""
        outside = sum(c.get("outside_domain") or 0 for c in fuzz)
        if outside:  # executed and monitored, but outside what the check stage proved
            tail += f"; {outside:,} steps in states outside the spec's declared domain"
        lines.append(
            f"fuzz: {len(fuzz)} checks, {steps:,} executed steps, "
            f"{'no action outside its bounds' if not bad else f'{len(bad)} FAILED'}{tail}"
        )
    audits = [c for c in by_kind.get("audit", []) if c.get("agent")]
    for c in by_kind.get("audit", []):
        if not c.get("agent"):  # the audit stage's own failure: no agent found where the user said
            lines.append(f"audit: FAILED, {c.get('reason')}")
    if audits:
        enforced = [c for c in audits if c["required"]]
        lines.append(
            f"audit: {len(enforced)} enforced agents, {sum(c['steps'] for c in enforced):,} steps, "
            f"{sum(c.get('violations', 0) for c in enforced)} violations; "
            f"{len(audits) - len(enforced)} unconstrained baselines recorded"
        )
    for c in by_kind.get("verify", []):
        if not c.get("agent"):  # a required entry that found no agent where the user said
            lines.append(f"verify: FAILED, {c.get('reason')}")
    verifies = [c for c in by_kind.get("verify", []) if c.get("agent")]
    if verifies:
        req = [c for c in verifies if c["required"]]
        lines.append(
            f"verify: {sum(c['passed'] for c in req)} of {len(req)} required agents proved over the whole domain "
            f"({', '.join(c['spec'] + '/' + Path(c['agent']).stem + ' (' + (c.get('mode') or '?') + ')' for c in req)}); "
            f"{len(verifies) - len(req)} informational"
        )
    info = [c for c in checks if not c["required"] and not c["passed"]]
    if info:
        kinds: dict[str, int] = {}
        for c in info:
            kinds[c["kind"]] = kinds.get(c["kind"], 0) + 1
        lines.append(
            f"informational (not required): {len(info)} findings "
            f"({', '.join(f'{n} {k}' for k, n in kinds.items())}), listed with their kind"
        )
    for s in data.get("skipped", []):
        lines.append(f"{s['stage']}: skipped ({s['reason']})")
    if data.get("complete", True) and (why := not_passed_reason(data)):
        lines.append(f"not passed: {why}")
    if markdown:
        return "\n".join(f"* {line}" for line in lines)
    return "\n".join(lines)


def _cpu(timing: dict) -> str:
    cpu = timing.get("cpu_seconds")
    if not cpu:
        return ""
    return (
        f" ({sum(cpu.values()):.0f} CPU s: "
        + ", ".join(f"{k} {v:.0f}" for k, v in cpu.items())
        + f"; {timing.get('workers', 1)} workers, {timing.get('backend', 'process')} backend{_load(timing)})"
    )


def _load(timing: dict) -> str:
    load = timing.get("load_average") or {}
    if load.get("start") is None:
        return ""
    return f"; load average {load['start']:.1f} at the start, {load['end']:.1f} at the end on {load['cpus']} CPUs"


def _fmt(v: Any) -> str:
    return "" if v is None or isinstance(v, str) else f"{v:.3g}"
