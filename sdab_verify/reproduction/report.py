"""``sdab report``: regenerate ``reports/reproduction.md`` and its figures from the agents' logs.

One command, no hand-edited numbers: every figure and every number in the report is computed here
from what exists under ``reports/agents/<env>/<spec>/<algo>_<rescale>_seed<S>.{json,eval.jsonl,zip}``
(the layout :mod:`sdab_verify.train` writes). A run counts as *finished* when its metadata ``.json``
exists; a run with only an eval log is *unfinished* (in progress, or failed before its metadata) and
is listed, not plotted. An expected agent that is absent is reported as missing, and a figure with
no data is skipped with the reason (its old PNG is removed: the report never links a stale image).

The report opens with the runs (seeds per agent against ``--grid``, a campaign file, or the paper's
agents with any seed), the paper's statements checked one by one (:mod:`.claims`, rules in
:mod:`.statements`), the budget and, per curve, the settings where we differ from the paper's reference
implementation (:mod:`.settings`). Figures (paper numbering): 3 the rescalers, 5 normalized vs rescaled
densities (change of variables, integrals checked numerically), 8 Pendulum returns, 9 polar state
histogram of the avoid agents (re-run deterministically from their zips), 10 lunar crash/astray
fractions, 11 lunar returns, 6 highway return and episode length with the final policies' share of
decisions on an interval edge (:mod:`.highway_training`). The report ends with the independent
monitor's violation counts per agent: the invariant "bounded agents never violate" is stated from
those counts, and ``run_cli`` exits 1 when it fails.

Returns are smoothed as the paper does (§4: exponential average smoothing, α = 0.1, over the
per-episode returns of all seeds). The eval logs keep the mean of each evaluation's E episodes, so
each evaluation enters the average as its S·E episodes would (S seeds) with their mean as value.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdab_verify.atomic import require_writable, write_text_atomic
from sdab_verify.errors import SdabError
from sdab_verify.reproduction.claims import paper_statements
from sdab_verify.reproduction.highway_training import fig6_highway
from sdab_verify.reproduction.lunar import fig10_lunar_outcomes, fig11_lunar_returns
from sdab_verify.reproduction.pendulum import Replay, fig8_pendulum, fig9_polar
from sdab_verify.reproduction.rescaler_figures import fig3_rescalers, fig5_densities
from sdab_verify.reproduction.runs import (
    DEFAULT_AGENTS,
    DEFAULT_OUT,
    PAPER_BUDGET,
    Expected,
    Run,
    Section,
    default_expected,
    discover_runs,
    expected_from_campaign,
    missing_agents,
    training_counts,
    unfinished_note,
)
from sdab_verify.reproduction.screening import screen_against_grid
from sdab_verify.reproduction.settings import buffer_note, reference_section, runs_table
from sdab_verify.reproduction.statements import RULES, Statement, statements_table, tally

#: the most episodes re-run per agent (the paper's E is 10): more is a typo, not a report that ends
MAX_EPISODES = 1_000_000


def budget_section(runs: list[Run]) -> str:
    """Per-agent budget table read from the metadata, with the paper's Tables 1-2 for comparison."""
    lines = [
        "## Budget: ours vs the paper\n",
        "Read from each finished agent's metadata (`hyperparameters`, `steps`) and eval log (E = episodes per "
        "evaluation). Paper rows: Tables 1–2 and §4 (10 seeds, E = 10).\n",
        "| agent | profile | steps | E | evaluation every | network | warm-up | buffer | batch | learning rate | γ |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env, paper in PAPER_BUDGET.items():
        lines.append(
            f"| **paper, {env}** (×10 seeds) | Tables 1–2 | {paper['steps']:,} | {paper['eval_episodes']} | – | "
            f"{paper['net_arch']} | {paper['warmup']:,} | {paper['buffer']:,} | {paper['batch']} | "
            f"{paper['lr']:g} | {paper['gamma']} |"
        )
    for run in runs:
        if not run.finished:
            continue
        hp = run.meta.get("hyperparameters", {})
        every = np.diff([e["timesteps"] for e in run.evals])
        lines.append(
            f"| {run.name} | {run.meta.get('profile')} | {run.meta.get('steps'):,} | {run.eval_episodes} | "
            f"{int(every.min()) if every.size else '–'} | {hp.get('policy_kwargs', {}).get('net_arch', 'SB3 default')} | "
            f"{hp.get('learning_starts', '?')} | {hp.get('buffer_size', '?')} | {hp.get('batch_size', '?')} | "
            f"{hp.get('learning_rate', '?')} | {hp.get('gamma', '?')} |"
        )
    note = buffer_note(runs, {env: paper["buffer"] for env, paper in PAPER_BUDGET.items()})
    highway = (
        "The paper gives no hyperparameter table for highway (§4.1: 10 seeds, E = 5, curves to ~10⁶ steps; "
        "converged after ~2·10⁵ constrained, ~8·10⁵ unconstrained)."
        if any(r.finished and r.env == "highway" for r in runs)
        else ""
    )
    return "\n".join(lines) + "\n" + "".join(f"\n{x}\n" for x in (note, highway) if x)


def monitor_table(runs: list[Run], replays: list[Replay]) -> tuple[str, list[str], list[str]]:
    """Markdown table of the monitor's counts per agent, the bounded agents that violated, and the agents
    whose training was only partly monitored (a resumed run's metadata counts only the last process)."""
    replayed = {r.run.stem: r for r in replays}
    lines = [
        "| agent | algo | rescaler | anchor fallback | steps | training: monitored steps / violations "
        "| worst training margin | evaluation: monitored steps / violations | Fig 9 replay: steps / violations |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    broken, partial = [], []
    for run in runs:
        if not run.finished:
            # a bounded run that is not used (unfinished, a copy, a cut log ...) still breaks the
            # invariant when its log counted a violation: evidence of one is never dropped
            logged = _logged_violations(run) if run.bounded else 0
            if logged:
                broken.append(f"{run.name} ({run.problem or 'unfinished'}): {logged} violations in its eval log")
            continue
        train = run.meta.get("train_monitor", {})
        counts = training_counts(run)
        if not counts.covered:
            partial.append(f"{run.name} ({counts.steps} of {run.meta.get('steps')} training steps)")
        eval_steps = sum(int(e.get("monitor_steps", 0)) for e in run.evals)
        eval_viol = sum(int(e.get("monitor_violations", 0)) for e in run.evals)
        replay = replayed.get(run.stem)
        # the training count is at least what the eval log's records counted (metadata saying 0
        # beside a log that counted violations is no evidence of 0)
        training = max(counts.violations, _logged_violations(run) - eval_viol)
        total = training + eval_viol + (replay.monitor_violations if replay else 0)
        if run.bounded and total:
            broken.append(f"{run.name}: {total} violations")
        worst = max(train.get("worst_margin") or [math.nan])
        how = "" if counts.covered else " (partial)"
        how += f" ({counts.processes} processes)" if counts.processes > 1 else ""
        lines.append(
            f"| {run.name} | {run.algo} | {run.rescale} | {run.meta.get('anchor_fallback') or '–'} | "
            f"{run.meta.get('steps')} | {counts.steps}{how} / {counts.violations} | "
            f"{'n/a' if not math.isfinite(worst) else f'{worst:.3g}'} | {eval_steps} / {eval_viol} | "
            f"{f'{replay.monitor_steps} / {replay.monitor_violations}' if replay else '–'} |"
        )
    return "\n".join(lines) + "\n", broken, partial


def _logged_violations(run: Run) -> int:
    """Violations an eval log records: every evaluation's, plus the training monitor's count at the
    last evaluation of each process (a lower bound of the run's training violations)."""
    evaluation = sum(int(e.get("monitor_violations", 0)) for e in run.evals)
    by_process: dict[int, int] = {}
    for e in run.evals:
        start = int(e["timesteps"]) - int(e.get("train_monitor_steps", 0))
        by_process[start] = max(by_process.get(start, 0), int(e.get("train_monitor_violations", 0)))
    return evaluation + sum(by_process.values())


def _monitor_section(runs: list[Run], replays: list[Replay]) -> tuple[str, list[str]]:
    table, broken, partial = monitor_table(runs, replays)
    bounded = [r for r in runs if r.finished and r.bounded]
    if broken:
        verdict = "**INVARIANT BROKEN** — bounded agents with violations: " + "; ".join(broken) + "."
    elif not bounded:
        verdict = "No finished bounded agent yet: the invariant has nothing to be checked on."
    else:
        steps = sum(training_counts(r).steps + sum(e.get("monitor_steps", 0) for e in r.evals) for r in bounded) + sum(
            r.monitor_steps for r in replays if r.run.bounded
        )
        verdict = (
            f"**Invariant holds:** the {len(bounded)} finished bounded agents executed {steps:,} monitored "
            "actions (training, warm-up included, evaluation, and the Fig 9 replays) with **0** violations."
            if steps > 0
            else f"**No evidence:** the {len(bounded)} finished bounded agents recorded no monitored action "
            "(no training counts, no evaluation): the invariant is not checked here."
        )
    if partial:
        verdict += (
            " Training was only partly monitored for: " + "; ".join(partial) + " — resumed runs whose "
            "earlier processes left no counts in the eval log; those steps are not covered here."
        )
    if any(training_counts(r).processes > 1 for r in runs if r.finished):
        verdict += (
            " A resumed run's training counts add its earlier processes' counts at their last evaluation "
            "(eval log) to the last process's (metadata)."
        )
    text = (
        "## The invariant: the independent monitor's counts\n\n"
        "`BoundsMonitor` sits directly around the raw environment and re-checks every executed action against "
        "the spec in exact float comparisons; it shares no code with the rescaler. Training counts come from "
        "the metadata, evaluation counts are summed over the eval log (each evaluation uses a fresh monitor). "
        "For the unconstrained baselines (`none`) the counts say how often their actions would leave the "
        "bounds — expected, not a bug. Violations are counted per action dimension (a 2-D action outside on both dims counts 2, so counts can exceed steps). Worst margin = max over steps of max(a_L − a, a − a_U) (≤ 0: inside the bounds, 0: on a bound — allowed).\n\n"
        + table
        + "\n"
        + verdict
        + "\n"
    )
    return text, broken


def _missing_section(runs: list[Run], sections: list[Section], expected: Expected) -> str:
    unexpected = [
        f"{r.name}: {r.problem or unfinished_note(r)}"
        for r in runs
        if not r.finished and (r.env, r.spec, r.algo, r.rescale) not in expected
    ]
    lines = [f"- {item}" for item in missing_agents(runs, expected) + unexpected]
    lines += [f"- figure {s.key} skipped: {s.skipped}" for s in sections if s.skipped]
    if not lines:
        lines = ["Nothing: every expected run is finished and every figure is drawn."]
    return "## Missing, incomplete and skipped\n\n" + "\n".join(lines) + "\n"


def statements_section(statements: list[Statement]) -> str:
    """The paper's statements checked one by one (the table and its rules)."""
    return (
        "## The paper's statements, checked one by one\n\n"
        f"{tally(statements)}. " + RULES + "\n\n" + statements_table(statements)
    )


def _spec_hash_notes(runs: list[Run]) -> str:
    """Agents trained against another version of their spec than the one shipped now."""
    from sdab_verify.spec import load

    notes, current = [], {}
    for run in runs:
        if not run.finished:
            continue
        try:
            current.setdefault(run.spec, load(run.spec).content_hash)
        except SdabError as err:
            notes.append(f"- {run.name}: spec {run.spec!r} cannot be loaded now ({err})")
            continue
        if run.meta.get("spec_hash") != current[run.spec]:
            notes.append(
                f"- {run.name}: trained against spec hash {str(run.meta.get('spec_hash'))[:12]}…, "
                f"the shipped spec is now {current[run.spec][:12]}…"
            )
    if not notes:
        return "Every finished agent was trained against the spec file shipped now (content hashes match).\n"
    return "Spec changed since training:\n\n" + "\n".join(notes) + "\n"


# --------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------
@dataclass
class ReportResult:
    """What ``generate_report`` wrote and found."""

    out: Path
    figures: list[Path]
    skipped: dict[str, str]
    missing: list[str]
    invariant_broken: list[str]
    runs: int
    statements: list[Statement]


def generate_report(
    out: str | Path = DEFAULT_OUT,
    agents_dir: str | Path = DEFAULT_AGENTS,
    figures_dir: str | Path | None = None,
    episodes: int = 10,
    grid: str | Path | None = None,
    highway_episodes: int = 3,
    require_runs: bool = False,
) -> ReportResult:
    """Regenerate the reproduction report and its figures from the logs and agents that exist.

    :param out: the markdown file (written atomically).
    :param agents_dir: where ``sdab train`` left the agents (``<env>/<spec>/<stem>.*``).
    :param figures_dir: PNG folder (default ``<out's folder>/figures``).
    :param episodes: evaluation episodes per agent re-run for Fig 9 (the paper's E = 10).
    :param grid: a campaign file (``sdab campaign``'s TOML) naming the expected runs and seeds; default:
        the paper's agents, any seed.
    :param highway_episodes: randomized episodes per highway agent re-run for the interval-edge share.
    :param require_runs: refuse (:class:`SdabError`, nothing written) an agents folder with no run in
        it, or, with ``grid``, with none of the grid's runs (what ``sdab report`` does: a wrong
        ``--agents`` or ``--grid`` must not read as a report of missing runs).
    """
    if not (1 <= episodes <= MAX_EPISODES and 1 <= highway_episodes <= MAX_EPISODES):
        raise SdabError(f"--episodes and --highway-episodes must be in [1, {MAX_EPISODES}]")
    expected = expected_from_campaign(grid) if grid is not None else default_expected()
    out = Path(out)
    figures_dir = Path(figures_dir) if figures_dir is not None else out.parent / "figures"
    report_dir = out.parent
    require_writable(report_dir, "--out")  # before minutes of replays
    require_writable(figures_dir, "the figures folder")
    runs = discover_runs(Path(agents_dir))
    accepted = screen_against_grid(runs, grid) if grid is not None else None
    if require_runs:
        _require_runs(runs, Path(agents_dir), grid, accepted)
    fig9, replays = fig9_polar(runs, figures_dir, report_dir, episodes)
    fig6, _ = fig6_highway(runs, figures_dir, report_dir, highway_episodes)
    sections = [
        fig3_rescalers(figures_dir, report_dir),
        fig5_densities(figures_dir, report_dir),
        fig8_pendulum(runs, figures_dir, report_dir),
        fig9,
        fig10_lunar_outcomes(runs, figures_dir, report_dir),
        fig11_lunar_returns(runs, figures_dir, report_dir),
        fig6,
    ]
    monitor, broken = _monitor_section(runs, replays)
    statements = paper_statements(runs, expected, replays, broken)
    front = [
        runs_table(runs, expected, None if grid is None else Path(grid).as_posix()),
        statements_section(statements),
        budget_section(runs),
        reference_section(runs),
    ]
    write_text_atomic(
        out,
        _assemble(
            runs,
            front,
            sections,
            [monitor, _spec_hash_notes(runs), _missing_section(runs, sections, expected)],
            agents_dir,
        ),
    )
    return ReportResult(
        out,
        [s.figure for s in sections if s.figure],
        {s.key: s.skipped for s in sections if s.skipped},
        missing_agents(runs, expected),
        broken,
        len(runs),
        statements,
    )


def _require_runs(runs: list[Run], agents_dir: Path, grid: str | Path | None, accepted: int | None) -> None:
    """Bad input (exit 2) for ``sdab report``: no run under the folder, or none of the grid's."""
    if not runs:
        raise SdabError(
            f"--agents {agents_dir}: no runs there (no <env>/<spec>/<algo>_<rescale>_seed<S>.json or .eval.jsonl); "
            "is it the agents folder sdab train or sdab campaign wrote?"
        )
    if grid is not None and not accepted:
        other = sorted({r.problem.split("(", 1)[-1].rstrip(")") for r in runs if r.problem and "grid's" in r.problem})
        raise SdabError(
            f"--grid {Path(grid).as_posix()}: none of its runs is under --agents {agents_dir} ({len(runs)} other "
            f"run(s){': ' + other[0] if other else ', none the grid names'}); the wrong folder or the wrong grid?"
        )


def _assemble(
    runs: list[Run], front: list[str], sections: list[Section], back: list[str], agents_dir: str | Path
) -> str:
    finished = sum(r.finished for r in runs)
    header = (
        "# Reproduction report: state-dependent action bounds (paper §3.2–3.3, §4.1, Appendix B)\n\n"
        "Generated by `sdab report` from the agents and logs under "
        f"`{Path(agents_dir).as_posix()}/` ({finished} finished run{'s' if finished != 1 else ''}, "
        f"{len(runs) - finished} unfinished or unreadable). Do not edit by hand: rerun `sdab report` — every "
        "number and figure below is computed from those files. Environments are the gymnasium successors of "
        "the paper's (Pendulum-v1, LunarLander-v3 continuous) and our highway-env `sdab/Highway-v0`; the "
        "algorithms are our `bsac` (SAC with tanh mean and truncated-normal actions) and `btd3` against SB3's "
        "`sac` and `td3`.\n"
    )
    return "\n".join([header, *front, *(s.markdown for s in sections), *back])


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = (
        "exit status: 0 report written; 1 report written but a bounded agent's monitor counted a violation; 2 bad input"
    )
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="markdown report (default %(default)s)")
    parser.add_argument("--agents", default=str(DEFAULT_AGENTS), help="agents folder (default %(default)s)")
    parser.add_argument("--figures", default=None, help="PNG folder (default: figures/ beside --out)")
    parser.add_argument(
        "--grid",
        default=None,
        metavar="CAMPAIGN.toml",
        help="campaign file naming the expected runs and seeds (default: the paper's agents, any seed)",
    )
    parser.add_argument(
        "--highway-episodes",
        type=int,
        default=3,
        help="randomized episodes per highway agent re-run for the interval-edge share (default %(default)s)",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=10,
        help="episodes per agent re-run for Fig 9 (default %(default)s, the paper's E)",
    )


def require_agents_folder(path: str | Path, option: str = "--agents") -> Path:
    """``path`` as the agents folder: a folder, or absent (for :func:`generate_report`, a report of no
    runs; ``sdab report`` refuses a folder with no run after this check); anything else that exists
    there (a file, a FIFO, a device) is bad input, and so is ''.

    :raises SdabError: an empty path, or a path that exists and is not a folder (exit code 2).
    """
    if not str(path).strip():
        raise SdabError(f"{option}: an empty path is not an agents folder")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise SdabError(f"{option} {path}: not a folder (the agents folder holds <env>/<spec>/<stem>.json files)")
    return path


def run_cli(args: argparse.Namespace) -> int:
    """Write the report; exit 1 when a bounded agent's monitor counted a violation, else 0."""
    from sdab_verify.certify.config import MAX_CONFIG_BYTES
    from sdab_verify.inputs import read_small_text

    require_agents_folder(args.agents)
    if args.grid is not None:  # a FIFO would block the campaign loader forever: a bounded read first
        text = read_small_text(args.grid, "the campaign file (--grid)", MAX_CONFIG_BYTES)
        try:
            tomllib.loads(text)
        except RecursionError:  # a = [[[[...]]]]: a traceback in the campaign loader
            raise SdabError(f"{args.grid}: invalid TOML: nested too deeply") from None
        except tomllib.TOMLDecodeError:
            pass  # the campaign loader says what is wrong
    result = generate_report(
        args.out, args.agents, args.figures, args.episodes, args.grid, args.highway_episodes, require_runs=True
    )
    print(
        f"wrote {result.out} from {result.runs} run(s): {len(result.figures)} figure(s) drawn"
        + (f", skipped {', '.join(sorted(result.skipped))}" if result.skipped else "")
    )
    for item in result.missing:
        print(f"  missing: {item}")
    if result.invariant_broken:
        print("sdab: invariant broken: " + "; ".join(result.invariant_broken), flush=True)
        return 1
    return 0
