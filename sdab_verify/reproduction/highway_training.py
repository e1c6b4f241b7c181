"""Paper Fig 6 in ``sdab report``: the highway agents' training curves next to the paper's §4.1, and
whether the final policies sit on an interval edge.

The curves and crash counts come from the eval logs and metadata. The edge share re-runs each final
agent for a few episodes of the randomized traffic of ``sdab highway-report`` (its first episodes:
:func:`~sdab_verify.reproduction.highway_agents.traffic_config`), through the pieces that command uses
(:func:`~sdab_verify.reproduction.highway_agents.run_episode`,
:func:`~sdab_verify.reproduction.highway_agents.behaviour`), so both reports count an "edge" the same way:
inside [a_L, a_U] but within 1 % of its width of an end, in some action dimension.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdab_verify.reproduction.highway_agents import DURATION_S, EVAL_SEED, SPEC, Agent
from sdab_verify.reproduction.highway_report import episodes_of, logged_train_crashes, train_crashes
from sdab_verify.reproduction.runs import (
    FIGURE_FILES,
    Run,
    Section,
    format_number,
    group_runs,
    image_markdown,
    label,
    missing_list,
    new_figure,
    plot_returns,
    save_figure,
    skipped_section,
    smoothing_note,
)
from sdab_verify.reproduction.statements import final_return, horizon

#: paper §4.1: steps after which the curves converge
PAPER_CONVERGENCE = {"constrained": 200_000, "unconstrained": 800_000}
PAPER_HIGHWAY = (
    "**Paper (§4.1, Fig 6):** both constrained policies (σ_lin, σ_pwl) never crash, during the whole training, "
    "even at the very start; the unconstrained policy crashes often early on and its crashes never truly vanish; "
    "the best unconstrained policies never reach the constrained ones' performance; the constrained policies "
    "converge after roughly 2·10⁵ training steps, the unconstrained one after roughly 8·10⁵ "
    "(10 seeds, E = 5 evaluation episodes of up to 5000 steps)."
)


# --------------------------------------------------------------------------------------------
# Numbers from the logs
# --------------------------------------------------------------------------------------------
def crashes_until(run: Run, t: float) -> int:
    """Crashed training episodes up to training step ``t``, over every process of the run
    (:func:`~sdab_verify.reproduction.highway_report.logged_train_crashes`)."""
    return logged_train_crashes(run.evals, run.meta or {}, t)


def training_crashes(run: Run) -> int:
    """All crashed training episodes: the metadata's count, or the eval log's if that is larger."""
    return max(train_crashes(Agent(run.stem, run.meta or {}))[0], crashes_until(run, math.inf))


def quarter_crashes(run: Run) -> tuple[int, int]:
    """Crashed training episodes in the first and in the last quarter of training."""
    t_end = horizon(run)
    return crashes_until(run, t_end / 4), crashes_until(run, t_end) - crashes_until(run, 0.75 * t_end)


def eval_crashes(run: Run) -> tuple[int, int]:
    """(crashed, all) evaluation episodes over every evaluation of the eval log, t = 0 included."""
    return sum(int(e.get("crashes", 0)) for e in run.evals), sum(episodes_of(e) for e in run.evals)


def late_change(runs: list[Run]) -> float:
    """Seed-mean return over the last quarter of training minus over the third quarter.

    Near 0: the curve has flattened at the end of our budget; > 0: still rising.
    """

    def window(run: Run, lo: float, hi: float) -> float:
        t_end = horizon(run)
        values = [e["mean_return"] for e in run.evals if lo * t_end < e["timesteps"] <= hi * t_end]
        return float(np.mean(values)) if values else math.nan

    return float(np.mean([window(r, 0.75, 1.0) - window(r, 0.5, 0.75) for r in runs]))


def standing(runs: list[Run], constrained: bool) -> str:
    """Where the curve stands against the paper's convergence point."""
    paper_t = PAPER_CONVERGENCE["constrained" if constrained else "unconstrained"]
    t_end, change = max(horizon(r) for r in runs), late_change(runs)
    return (
        f"T = {t_end:,} steps = {t_end / paper_t:.0%} of the paper's ~{paper_t:,} to convergence; last quarter "
        f"vs third quarter of training: {f'{change:+.1f}' if math.isfinite(change) else 'n/a'} return"
    )


# --------------------------------------------------------------------------------------------
# Edge share of the final policies (re-run)
# --------------------------------------------------------------------------------------------
@dataclass
class EdgeUse:
    """Decisions of a final agent's re-run episodes that sat on an interval edge."""

    run: Run
    episodes: int
    decisions: int
    on_edge: int
    crashes: int
    violations: int

    @property
    def share(self) -> float:
        return self.on_edge / self.decisions if self.decisions else math.nan


def edge_use(run: Run, episodes: int) -> EdgeUse:
    """Re-run ``run``'s final agent for ``episodes`` randomized episodes (``sdab highway-report``'s first ones).

    :param run: a finished highway run whose ``.zip`` exists (our own file: loaded with its algorithm).
    :param episodes: episodes of :data:`~sdab_verify.reproduction.highway_agents.DURATION_S` seconds.
    """
    import torch

    from sdab_verify.reproduction.highway_agents import (
        behaviour,
        load_model,
        make_eval_env,
        run_episode,
        traffic_config,
    )
    from sdab_verify.spec import load

    torch.set_num_threads(1)
    agent = Agent(run.stem, run.meta or {})
    env = make_eval_env(load(run.spec), agent.method, agent.meta.get("anchor_fallback"))
    model = load_model(agent)
    decisions = on_edge = crashes = violations = 0
    try:
        for k in range(episodes):
            ep = run_episode(model, env, EVAL_SEED + k, traffic_config(EVAL_SEED, k, DURATION_S))
            decisions, on_edge = decisions + ep.steps, on_edge + int(behaviour(ep)["decisions_on_edge"])
            crashes, violations = crashes + int(ep.crashed), violations + ep.violations
    finally:
        env.close()
    return EdgeUse(run, episodes, decisions, on_edge, crashes, violations)


# --------------------------------------------------------------------------------------------
# The section
# --------------------------------------------------------------------------------------------
def fig6_highway(runs: list[Run], figures_dir: Path, report_dir: Path, episodes: int) -> tuple[Section, list[EdgeUse]]:
    """Paper Fig 6: highway return and episode length over training; crash counts; edge share."""
    title = "## Fig 6 — Highway: evaluation return and episode length"
    groups = group_runs(runs, "highway", SPEC)
    if not groups:
        reason = f"no finished highway run on {SPEC} (" + missing_list(runs, "highway") + ")"
        return skipped_section("fig6", title, figures_dir, reason), []
    fig = new_figure(10.0, 4.0)
    ret_ax, len_ax = fig.subplots(1, 2)
    plot_returns(ret_ax, groups, f"{SPEC}: return")
    plot_returns(len_ax, groups, f"{SPEC}: episode length", lambda e: float(e["mean_length"]), "average episode length")
    path = save_figure(fig, figures_dir / FIGURE_FILES["fig6"])
    edges, problems = _edge_uses(groups, episodes)
    text = [
        image_markdown(title, path, report_dir),
        smoothing_note(),
        PAPER_HIGHWAY + "\n",
        "**Ours** (training crashes: the eval log's running count of crashed training episodes; evaluation: every "
        "periodic evaluation, t = 0 included):\n",
        _curves_table(groups),
        "\n" + _edge_table(edges, episodes, problems),
    ]
    return Section("fig6", "\n".join(text), path), edges


def _edge_uses(groups: dict[tuple[str, str], list[Run]], episodes: int) -> tuple[list[EdgeUse], list[str]]:
    edges, problems = [], []
    for runs in groups.values():
        for run in runs:
            if not run.stem.with_suffix(".zip").exists():
                problems.append(f"{run.stem.name}: no .zip")
                continue
            try:
                edges.append(edge_use(run, episodes))
            except Exception as err:  # noqa: BLE001 -- a corrupt zip fails in many ways inside SB3/torch; report it
                problems.append(f"{run.stem.name}: could not be re-run ({type(err).__name__})")
    return edges, problems


def _curves_table(groups: dict[tuple[str, str], list[Run]]) -> str:
    lines = [
        "| agent | seeds | steps | final return (t ≥ 0.8·T) | final episode length | training crashes: first "
        "quarter / last quarter / all | evaluation episodes crashed | where the curve stands |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (algo, rescale), runs in groups.items():
        quarters = [quarter_crashes(r) for r in runs]
        evals = [eval_crashes(r) for r in runs]
        final_len = np.mean([r.evals[-1]["mean_length"] for r in runs])
        lines.append(
            f"| {label(algo, rescale)} | {len(runs)} ({', '.join(str(r.seed) for r in runs)}) | "
            f"{'/'.join(sorted({f'{horizon(r):,}' for r in runs}))} | "
            f"{format_number(float(np.mean([final_return(r) for r in runs])))} | {format_number(float(final_len), 0)} | "
            f"{sum(q[0] for q in quarters)} / {sum(q[1] for q in quarters)} / {sum(training_crashes(r) for r in runs)} | "
            f"{sum(e[0] for e in evals)} of {sum(e[1] for e in evals)} | {standing(runs, rescale != 'none')} |"
        )
    return "\n".join(lines) + "\n"


def _edge_table(edges: list[EdgeUse], episodes: int, problems: list[str]) -> str:
    head = (
        f"**Do the final policies sit on an interval edge?** Each final agent re-run for {episodes} episode(s) of "
        f"randomized traffic ({DURATION_S:g} s, env seeds {EVAL_SEED}…, the first episodes of `sdab highway-report`); "
        "a decision is on an edge when its action is inside [a_L, a_U] within 1 % of the interval's width of an "
        "end, in some dimension (the count `sdab highway-report` uses). A saturated policy (ã ≈ ±1) sits there "
        "nearly always.\n\n"
    )
    lines = [
        "| agent | episodes | decisions | on an edge | crashes | monitor violations |",
        "|---|---|---|---|---|---|",
    ]
    for e in edges:
        lines.append(
            f"| {e.run.stem.name} | {e.episodes} | {e.decisions} | {e.on_edge} ({format_number(100 * e.share, 1)} %) | "
            f"{e.crashes} | {e.violations} |"
        )
    kinds: dict[str, list[EdgeUse]] = {}
    for e in edges:
        kinds.setdefault(label(e.run.algo, e.run.rescale), []).append(e)
    pooled = [
        f"{name} {format_number(100 * sum(e.on_edge for e in group) / max(1, sum(e.decisions for e in group)), 1)} % "
        f"({len(group)} run{'s' if len(group) > 1 else ''})"
        for name, group in kinds.items()
    ]
    summary = ("\nOn an edge, per agent (all its re-run decisions): " + "; ".join(pooled) + ".\n") if pooled else ""
    tail = ("\nNot re-run: " + "; ".join(problems) + ".\n") if problems else ""
    return head + "\n".join(lines) + "\n" + summary + tail
