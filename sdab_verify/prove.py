"""``sdab prove``: machine-check the rescalers' proof obligations and audit the paper's formulas.

Runs obligations O1-O7 and the code links C1/C2 for σ_lin, σ_pwl, σ_hyp, the RSS group R1-R4
(package :mod:`sdab_verify.proofs`), and the audit of the formulas printed in the paper's §3.2 and
Appendix A; writes a Markdown report atomically. Exit 0 iff every required obligation is proved,
sympy and z3 agree wherever both decide, and every audited formula is decided with a proved
correction where it fails; 1 otherwise.

sympy and z3 are imported inside :func:`prove`, so importing this module (``sdab --help``) is cheap.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sdab_verify.atomic import write_text_atomic
from sdab_verify.errors import SdabError
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED, SIGMAS, UNKNOWN

#: where ``sdab prove`` writes its report unless told otherwise (relative to the current directory)
DEFAULT_REPORT = "reports/proofs.md"
RESCALER_GROUPS = SIGMAS
GROUPS = RESCALER_GROUPS + ("rss",)


@dataclass
class ProveResult:
    """Everything ``sdab prove`` found.

    :param rows: one per (obligation, rescaler, method), see :class:`sdab_verify.proofs.engine.Row`.
    :param audit: one :class:`sdab_verify.proofs.audit.AuditResult` per audited formula.
    :param seconds: wall time of the whole run.
    :param ok: the exit criterion (see module doc).
    """

    rows: list
    audit: list
    seconds: float
    ok: bool
    disagreements: list[tuple[str, str]] = field(default_factory=list)
    report_path: Path | None = None

    @property
    def exit_code(self) -> int:
        return 0 if self.ok else 1

    def failed(self) -> list[tuple[str, str, str]]:
        """(id, rescaler, method) of every required row that is not proved."""
        return [(r.id, r.rescaler, r.method) for r in self.rows if r.required and r.verdict != PROVED]

    def as_json(self) -> dict[str, Any]:
        return {
            "obligations": [r.as_json() for r in self.rows],
            "paper_audit": [a.as_json() for a in self.audit],
            "seconds": round(self.seconds, 3),
            "ok": self.ok,
            "exit_code": self.exit_code,
            "disagreements": [{"id": i, "rescaler": r} for i, r in self.disagreements],
        }


def prove(
    report: str | os.PathLike | None = DEFAULT_REPORT, groups: tuple[str, ...] = GROUPS, audit: bool = True
) -> ProveResult:
    """Decide every obligation of ``groups`` (and the paper audit); write the report.

    :param report: Markdown report path (written atomically), or None for no report.
    :param groups: any of ``"lin"``, ``"pwl"``, ``"hyp"``, ``"rss"``.
    :param audit: also run the paper audit.
    :return: the rows, the audit results and the verdict.
    """
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise SdabError(f"unknown proof group(s) {', '.join(unknown)}; choose from {', '.join(GROUPS)}")
    start = time.perf_counter()
    from sdab_verify.proofs import engine, rescalers, rss

    obligations = rescalers.obligations(tuple(g for g in groups if g in RESCALER_GROUPS))
    obligations += rss.obligations() if "rss" in groups else []
    rows = engine.decide_all(obligations)
    audit_results = _run_audit() if audit else []
    summary = engine.summarize(rows)
    ok = summary.ok and all(a.ok for a in audit_results)
    result = ProveResult(rows, audit_results, time.perf_counter() - start, ok, summary.disagreements)
    if report is not None:
        result.report_path = _write(Path(report), render_markdown(result))
    return result


def _run_audit() -> list:
    from sdab_verify.proofs import audit

    results = []
    for item in audit.items():
        start = time.perf_counter()
        printed = {m: _decide(fn) for m, fn in item.printed_deciders.items()}
        corrected = {m: _decide(fn) for m, fn in item.corrected_deciders.items()} if item.corrected_deciders else None
        results.append(audit.AuditResult(item, printed, corrected, time.perf_counter() - start))
    return results


def _decide(fn: Any) -> Any:
    from sdab_verify.proofs.engine import UNKNOWN, Outcome

    try:
        return fn()
    except Exception as err:  # an audit decider that cannot run decides nothing
        return Outcome(UNKNOWN, f"error: {type(err).__name__}: {err}")


def _require_report_location(report: str) -> None:
    """The report path is usable before ~10 s of proofs run (they were lost on an unwritable or
    empty ``--report``, which read "cannot write the report .: Device or resource busy").

    :raises SdabError: an empty path, a folder, FIFO or device, or a location that cannot be written (exit 2).
    """
    from sdab_verify.atomic import require_file_location

    if not str(report).strip():
        raise SdabError("--report: an empty path is not a location (--no-report writes none)")
    require_file_location(report, "--report")


def _write(path: Path, text: str) -> Path:
    try:
        return write_text_atomic(path, text)
    except OSError as err:
        raise SdabError(f"cannot write the report {path}: {err.strerror or err}") from err


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------
# "failed" is the proof engine's word for a refuted obligation (with a witness), as COUNTEREXAMPLE is
# the shared vocabulary's; any verdict other than PROVED is marked loudly, so a new word cannot pass silently.
_MARK = {PROVED: "proved", COUNTEREXAMPLE: "**COUNTEREXAMPLE**", "failed": "**FAILED**", UNKNOWN: "**unknown**"}


def _mark(verdict: str) -> str:
    return _MARK.get(verdict, f"**{verdict}**")


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _matrix(rows: list) -> list[str]:
    """Obligation × rescaler, each cell the verdicts of the methods that decided it."""
    groups = [g for g in GROUPS if any(r.rescaler == g for r in rows)]
    ids = sorted(dict.fromkeys(r.id for r in rows), key=lambda i: ("OCR".index(i[0]), int(i[1:])))
    cell: dict[tuple[str, str], list[str]] = {}
    for r in rows:
        mark = "✓" if r.verdict == PROVED else ("?" if r.verdict == UNKNOWN else "✗")
        cell.setdefault((r.id, r.rescaler), []).append(f"{r.method} {mark}")
    out = ["| obligation | " + " | ".join(groups) + " |", "|---" * (len(groups) + 1) + "|"]
    for i in ids:
        out.append(f"| {i} | " + " | ".join(", ".join(cell.get((i, g), ["—"])) for g in groups) + " |")
    return out


def render_markdown(result: ProveResult) -> str:
    """The report: verdict, method, obligation matrix and table, paper audit, errata, limits."""
    n_required = sum(r.required for r in result.rows)
    proved = sum(r.required and r.verdict == PROVED for r in result.rows)
    both = {(r.id, r.rescaler) for r in result.rows if r.method == "z3"}
    verdict = "PASS (exit 0)" if result.ok else "FAIL (exit 1)"
    lines = [
        "# `sdab prove`: machine-checked rescaler proofs and paper audit",
        "",
        f"**{verdict}** -- {proved}/{n_required} required (obligation, method) rows proved; "
        f"sympy and z3 both decided {len(both)} obligations and disagree on {len(result.disagreements)}; "
        f"{sum(a.ok for a in result.audit)}/{len(result.audit)} audited formulas decided alike by both "
        f"provers, every failing one with a proved correction.",
        "",
        f"Measured: the whole suite took **{result.seconds:.1f} s** wall time in this run "
        f"(`sdab prove`, {os.cpu_count()} CPU cores visible, single-threaded). Regenerate with "
        "`sdab prove` (`--json` for the machine-readable form).",
        "",
        "## What is proved, and how",
        "",
        "σ_lin, σ_pwl, σ_hyp over symbolic ρ = (x_L, x_0, x_U, y_L, y_0, y_U) with x_L < x_0 < x_U and "
        "y_L < y_0 < y_U (σ_lin: x_L < x_U, y_L < y_U). The expressions are built by *calling* "
        "`sdab_verify.rescale`'s formula functions (`lin_formula`, `pwl_branch`, `hyp_terms`) and its "
        "core `_sigma` -- on sympy symbols for the sympy decider and on z3 reals for the z3 decider, "
        "independently -- so an edit to the code that breaks a property fails the obligation.",
        "",
        "* **sympy**: an identity holds iff the numerator of lhs - rhs expands to the zero polynomial, "
        "with every denominator certified non-zero; a sign claim holds iff, after substituting positive "
        "gaps (x_0 = x_L + d_1, x_U = x_0 + d_2, y_0 = y_L + e_1, y_U = y_0 + e_2; interval points "
        "x = lo + (hi - lo) λ/(λ + μ) and the ends), the expression factors into polynomials whose "
        "coefficients each have one sign (factorization re-checked by expansion). No `simplify`.",
        "* **z3** (nonlinear real arithmetic): hypotheses ∧ (¬claim ∨ some divisor = 0) is unsat, so "
        "the claim holds and is well-defined regardless of how z3 interprets x/0.",
        "* **numeric** (C2 only): the float entry points on exact dyadic inputs against the proved σ "
        "in exact rational arithmetic -- a sampled link to what runs, not a proof. Every dispatch path "
        "is sampled: scalars, the block (numba kernels that compile the same formula functions), the "
        "numpy block, cache-sized chunks and torch.",
        "* A failed verdict carries a witness (exact rational point or z3 model).",
        "",
        "## Obligations × rescaler",
        "",
        *_matrix(result.rows),
        "",
        "| id | rescaler | statement | method | verdict | seconds | detail |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        lines.append(
            f"| {r.id} | {r.rescaler} | {_cell(r.statement)} | {r.method} | {_mark(r.verdict)} "
            f"| {r.seconds:.3f} | {_cell(r.detail)} |"
        )
    lines += _audit_section(result.audit) + _limits()
    return "\n".join(lines) + "\n"


def _audit_section(audit: list) -> list[str]:
    if not audit:
        return []
    lines = [
        "",
        "## Paper audit (§3.2 and Appendix A, as printed in `shared/paper.md`)",
        "",
        'Notation of Appendix A: ã → x, a → y. "holds" = both provers prove it; "fails" = both '
        "refute it with a witness.",
        "",
        "| formula | where | as printed | verdict | corrected | criterion | sympy / z3 | witness |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a in audit:
        j = a.as_json()
        verdicts = " / ".join(j["printed_verdicts"].values())
        if j["corrected_verdicts"]:
            verdicts += "; corrected: " + " / ".join(j["corrected_verdicts"].values())
        verdict = a.as_printed if a.ok else f"**{a.as_printed}** (not ok)"
        lines.append(
            f"| {_cell(j['formula'])} | {j['where']} | {_cell(j['printed'])} | {verdict} | "
            f"{_cell(j['corrected'] or '')} | {_cell(j['criterion'])} | {verdicts} | "
            f"{_cell(j['witness'] if a.as_printed != 'holds' else '')} |"
        )
    errata = [a for a in audit if a.as_printed == "fails"]
    lines += ["", "### Errata: printed and corrected side by side", ""]
    if not errata:
        lines.append("None found.")
    for a in errata:
        lines += [
            f"* **{a.item.formula}** ({a.item.where})",
            f"  * printed: {a.item.printed}",
            f"  * corrected: {a.item.corrected}",
            f"  * refuted by: {a.as_json()['witness']}",
        ]
    lines += [
        "",
        "O6 uses the corrected forms (σ_hyp's σ_y; σ_hyp's 1/x form only where D ≠ 0, with the "
        "D = 0 case reduced to σ_lin).",
    ]
    return lines


def _limits() -> list[str]:
    return [
        "",
        "## Not covered",
        "",
        "* Floating point: O1-O7 and C1 are exact-arithmetic statements. That the rounded "
        "evaluation is monotone, and that the clamp keeps every output inside [low, high] for all "
        "inputs and dtypes, is the implementation's argument (rescale.py) and its tests; `sdab prove` "
        "only samples it (C2).",
        "* σ_hyp at x = x_0: the evaluated form divides by t = 0 and relies on IEEE ±inf; C1 proves "
        "the identity for t ≠ 0, C2 checks the exact value y_0 at x_0 on the sample cases.",
        "* Degenerate intervals (low = high) and the `anchor_fallback` / `invalid='clip'` paths are "
        "outside the assumptions and not covered.",
        '* The derivation "continuous + strictly increasing + endpoints ⇒ bijection" (O4) and the '
        "lattice/sign steps named in R2, R3 are stated, not machine-checked; z3 decides O4, R2, R3 "
        "directly without them.",
    ]


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``sdab prove [--json] [--report PATH | --no-report]``.

    :param parser: the ``prove`` subparser.
    """
    parser.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--report",
        default=DEFAULT_REPORT,
        metavar="PATH",
        help="Markdown report to write, atomically (default: %(default)s, relative to the current directory)",
    )
    where.add_argument("--no-report", action="store_true", help="write no report file")


def run_cli(args: argparse.Namespace) -> int:
    """Run :func:`prove`; print JSON or a short table; return the exit code.

    :param args: the parsed ``sdab prove`` options.
    """
    if not args.no_report:
        _require_report_location(args.report)
    result = prove(report=None if args.no_report else args.report)
    if args.json:
        print(json.dumps(result.as_json(), indent=2, ensure_ascii=False))
        return result.exit_code
    for r in result.rows:
        print(
            f"{r.id:3} {r.rescaler:4} {r.method:7} {r.verdict:8} {r.seconds:7.3f}s"
            + ("" if r.verdict == PROVED else f"  {r.detail}")
        )
    for a in result.audit:
        print(f"audit  {a.as_printed:9} {a.item.formula}" + ("" if a.ok else "  (NOT OK)"))
    print(
        f"{'PASS' if result.ok else 'FAIL'}: {len(result.failed())} required rows not proved, "
        f"{len(result.disagreements)} disagreements, {sum(not a.ok for a in result.audit)} audit items "
        f"not ok; {result.seconds:.1f} s; report {result.report_path or 'not written'}"
    )
    return result.exit_code
