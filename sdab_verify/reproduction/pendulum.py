"""Paper Figs 8 and 9: Pendulum returns and the polar state histogram of the avoid agents (re-run from their zips)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.reproduction.lunar import identical_runs_note
from sdab_verify.reproduction.runs import (
    FIGURE_FILES,
    PENDULUM_SOLVED,
    REPLAY_SEED,
    Run,
    Section,
    budget_paragraph,
    format_number,
    group_runs,
    head_start_sentence,
    image_markdown,
    label,
    missing_list,
    new_figure,
    plot_returns,
    returns_table,
    save_figure,
    skipped_section,
    smoothing_note,
)

# --------------------------------------------------------------------------------------------
# Fig 8: Pendulum returns
# --------------------------------------------------------------------------------------------


def fig8_pendulum(runs: list[Run], figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 8: evaluation return over training, stabilize (left) and avoid (right)."""
    title = "## Fig 8 — Pendulum: evaluation return, stabilize and avoid"
    panels = {spec: group_runs(runs, "pendulum", spec) for spec in ("pendulum-stabilize", "pendulum-avoid")}
    if not any(panels.values()):
        return skipped_section(
            "fig8", title, figures_dir, "no finished pendulum run (" + missing_list(runs, "pendulum") + ")"
        )
    fig = new_figure(10.0, 4.0)
    for ax, (spec, groups) in zip(fig.subplots(1, 2, sharey=True), panels.items()):
        plot_returns(ax, groups, spec)
    path = save_figure(fig, figures_dir / FIGURE_FILES["fig8"])
    text = [
        image_markdown(title, path, report_dir),
        smoothing_note(),
        "**Paper (App. B.1):** no significant differences between the rescalers; all policies solve the "
        "environment in < 50 000 steps; the stabilizing bounds give higher returns early on but no faster "
        "convergence; with the avoidance bounds the constrained policies end slightly lower (a harder problem).",
    ]
    for spec, groups in panels.items():
        text.append(f"\n**Ours, {spec}:**\n")
        if not groups:
            text.append("no finished runs.\n")
            continue
        text.append(returns_table(groups, PENDULUM_SOLVED))
        text.append("\n" + head_start_sentence(groups, PENDULUM_SOLVED))
        text.append(identical_runs_note(spec, groups))
    text.append("\n" + _baseline_identity_note(panels))
    text.append("\n" + budget_paragraph(runs, "pendulum"))
    return Section("fig8", "\n".join(text), path)


def _baseline_identity_note(panels: dict[str, dict[tuple[str, str], list[Run]]]) -> str:
    """The unconstrained agent never sees the spec: same seed, same training, whatever the spec."""
    curves = {
        spec: [[e["mean_return"] for e in r.evals] for r in groups.get(("sac", "none"), [])]
        for spec, groups in panels.items()
    }
    if any(not c for c in curves.values()):
        return ""
    same = len({json.dumps(c) for c in curves.values()}) == 1
    return (
        "The unconstrained `sac` runs of the two specs are the same training (the spec only decides what the "
        "monitor checks): their evaluation returns are "
        + (
            "identical, as they must be with the same seed; only the monitor's counts differ.\n"
            if same
            else "**not** identical — different seeds or budgets (see the budget table).\n"
        )
    )


# --------------------------------------------------------------------------------------------
# Fig 9: polar state histogram of the avoid agents
# --------------------------------------------------------------------------------------------
@dataclass
class Replay:
    """States visited by deterministic evaluation episodes of one finished agent, and the monitor's view."""

    run: Run
    states: np.ndarray  # (N, 2): θ, θ̇
    episode_of: np.ndarray  # (N,): the episode index of each state
    episodes: int
    mean_return: float
    monitor_steps: int
    monitor_violations: int
    anchor_moved: int


def replay_agent(run: Run, episodes: int) -> Replay:
    """Re-run ``run``'s final agent deterministically through the same enforcement as in training.

    :param run: a finished run whose ``.zip`` exists (our own file: loaded with the algorithm's ``.load``).
    :param episodes: evaluation episodes (env seeds ``REPLAY_SEED + k``).
    """
    import torch

    from sdab_verify.algos import ALGOS
    from sdab_verify.spec import load
    from sdab_verify.wrappers import BoundedActionWrapper, find_monitor, make_env

    torch.set_num_threads(1)
    spec = load(run.spec)
    method = None if run.rescale == "none" else run.rescale
    env = make_env(spec, method, monitor=True, anchor_fallback=run.meta.get("anchor_fallback"))
    model = ALGOS[run.algo].load(run.stem.with_suffix(".zip"), device="cpu")
    states, returns, episode_of = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=REPLAY_SEED + k)
        done, total = False, 0.0
        while not done:
            states.append(obs)
            episode_of.append(k)
            obs, reward, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            total, done = total + float(reward), terminated or truncated
        returns.append(total)
    obs_arr = np.asarray(states, dtype=float)
    stats = find_monitor(env).stats
    moved = env.anchor_moved if isinstance(env, BoundedActionWrapper) else 0
    env.close()
    return Replay(
        run,
        np.column_stack([np.arctan2(obs_arr[:, 1], obs_arr[:, 0]), obs_arr[:, 2]]),
        np.asarray(episode_of),
        episodes,
        float(np.mean(returns)),
        stats.steps,
        stats.violations,
        moved,
    )


def fig9_polar(runs: list[Run], figures_dir: Path, report_dir: Path, episodes: int) -> tuple[Section, list[Replay]]:
    """Paper Fig 9: polar histogram (θ angular, θ̇ radial) of pendulum-avoid states, sac vs bsac σ_pwl."""
    title = "## Fig 9 — Pendulum avoid: polar histogram of visited states"
    wanted = [("sac", "none"), ("bsac", "pwl")]
    groups = group_runs(runs, "pendulum", "pendulum-avoid")
    replays, reasons = [], []
    for key in wanted:
        finished = groups.get(key, [])
        with_zip = [r for r in finished if r.stem.with_suffix(".zip").exists()]
        if not with_zip:
            reasons.append(f"{label(*key)}: " + ("finished but its .zip is missing" if finished else "no finished run"))
            continue
        try:
            replays.append([replay_agent(run, episodes) for run in with_zip])  # all seeds, pooled per panel
        except Exception as err:  # noqa: BLE001 -- a corrupt zip fails in many ways inside SB3/torch; report it
            reasons.append(f"{label(*key)}: its .zip could not be re-run ({type(err).__name__}: {_first_line(err)})")
    if not replays:
        return skipped_section("fig9", title, figures_dir, "; ".join(reasons)), []
    path = save_figure(_polar_figure(replays), figures_dir / FIGURE_FILES["fig9"])
    replays = [r for panel in replays for r in panel]
    text = [
        image_markdown(title, path, report_dir),
        f"States of {episodes} deterministic evaluation episodes (env seeds {REPLAY_SEED}…{REPLAY_SEED + episodes - 1}, "
        "the same initial states for both agents) of each final agent, re-run from its `.zip` through the same "
        "enforcement wrapper as in training. θ = 0 is upright, θ > 0 to the left (counter-clockwise, as "
        "Pendulum-v1 renders it); the radius is θ̇ from -8 (centre) to 8 (rim).",
        "\n**Paper (App. B.1):** the unconstrained policy uses left and right about equally (nearly symmetric "
        "histogram); the constrained σ_pwl policy uses the right side only to swing up (high velocities, lower "
        "right) and to leave initial states there (low velocities, upper right).\n",
        "**Ours:**\n",
        _replay_table(replays),
        "\n" + _side_sentence(replays),
        "\nWhere the metadata says `anchor_fallback: clip` (σ_pwl/σ_hyp on a spec whose anchor a_0 = 0 is not "
        "inside [a_L(s), a_U(s)] in every state) the wrapper moves the anchor into the interval on those steps; "
        "the last column counts them. " + _fallback_example() + "\n",
    ]
    if reasons:
        text.append("\nMissing panel(s): " + "; ".join(reasons) + ".\n")
    return Section("fig9", "\n".join(text), path), replays


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0][:200] if text else "no message"


def _polar_figure(panels: list[list[Replay]]) -> Any:
    """One polar panel per agent kind, the states of all its seeds pooled; one shared colour scale."""
    from matplotlib.colors import LogNorm

    theta_edges = np.linspace(-np.pi, np.pi, 37)
    rate_edges = np.linspace(-8.0, 8.0, 17)
    pooled = [np.concatenate([r.states for r in panel]) for panel in panels]
    hists = [np.histogram2d(s[:, 0], s[:, 1], [theta_edges, rate_edges])[0] / len(s) for s in pooled]
    # log colour scale: the upright equilibrium holds most states; the swing-up paths are the story
    norm = LogNorm(vmin=min(h[h > 0].min() for h in hists), vmax=max(h.max() for h in hists))
    fig = new_figure(5.0 * len(panels) + 1.0, 5.8)
    for k, (panel, hist) in enumerate(zip(panels, hists)):
        replay = panel[0]
        ax = fig.add_subplot(1, len(panels), k + 1, projection="polar")
        ax.set_theta_zero_location("N")  # θ = 0 upright, θ > 0 counter-clockwise (to the left)
        mesh = ax.pcolormesh(
            theta_edges, rate_edges, np.ma.masked_equal(hist.T, 0), cmap="viridis", norm=norm, shading="flat"
        )
        ax.set_ylim(-8, 8)
        ax.set_yticks([-8, -4, 0, 4, 8])
        ax.set_rlabel_position(-22.5)
        ticks = np.arange(0, 360, 45)
        ax.set_xticks(np.radians(ticks), [f"{t if t <= 180 else t - 360}°" for t in ticks])
        ax.tick_params(labelsize=8)
        seeds = f"{len(panel)} seed{'s' if len(panel) > 1 else ''}, {sum(len(r.states) for r in panel)} states"
        ax.set_title(
            f"{label(replay.run.algo, replay.run.rescale)} ({seeds})\nθ angular, θ̇ radial (centre -8, rim 8)",
            fontsize=10,
            pad=22,
        )
    fig.colorbar(mesh, ax=fig.axes, shrink=0.7, label="fraction of visited states (log scale)")
    return fig


AVOID_THETA_T = 0.3  # θ_T of the avoid spec (paper B.1): |sin θ| < θ_T, cos θ > 0 is "near upright"


@dataclass
class SideUse:
    """Where an agent's visited states lie, split so that balancing and swinging are told apart."""

    right: float  # all states with sin θ < 0 (the spec's "right")
    upright: float  # near upright: cos θ > 0 and |sin θ| < θ_T (balancing)
    balance_deg: float  # mean θ of the near-upright states, degrees (> 0: left)
    away_right: float  # of the states away from upright, the share with sin θ < 0 (swing-up side)


def side_use(states: np.ndarray) -> SideUse:
    """:param states: (N, 2) θ, θ̇ of visited states."""
    theta = states[:, 0]
    sin, cos = np.sin(theta), np.cos(theta)
    upright = (cos > 0) & (np.abs(sin) < AVOID_THETA_T)
    away = ~upright
    return SideUse(
        float((sin < 0).mean()),
        float(upright.mean()),
        float(np.degrees(theta[upright].mean())) if upright.any() else math.nan,
        float((sin[away] < 0).mean()) if away.any() else math.nan,
    )


def _replay_table(replays: list[Replay]) -> str:
    lines = [
        "| agent | states | right half (sin θ < 0) | near upright (cos θ > 0, abs(sin θ) < 0.3) | mean θ near upright "
        "| away from upright: share on the right | mean return | monitor violations | anchor moved into [a_L, a_U] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in replays:
        use = side_use(r.states)
        lines.append(
            f"| {r.run.stem.name} | {len(r.states)} | {use.right:.1%} | {use.upright:.1%} | "
            f"{format_number(use.balance_deg)}° | {use.away_right:.1%} | {r.mean_return:.1f} | "
            f"{r.monitor_violations} of {r.monitor_steps} steps | {r.anchor_moved} of {r.monitor_steps} steps |"
        )
    return "\n".join(lines) + "\n"


def _fallback_example() -> str:
    """What σ_pwl does on a step whose anchor is moved: computed, on one interval that excludes a_0 = 0."""
    from sdab_verify.rescale import rescale

    x = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    y = rescale(x, 0.5, 1.0, "pwl", anchor=0.0, anchor_fallback="clip")
    flat = int(np.sum(y == y[0]))
    return (
        f"On such a step σ_pwl is not a bijection: e.g. on [0.5, 1] it maps ã = {', '.join(f'{v:g}' for v in x)} "
        f"to a = {', '.join(f'{v:g}' for v in y)} ({flat} of {len(x)} normalized actions onto the moved anchor), "
        "so the paper's MDP-preservation argument (§3.3, σ bijective) does not hold on those steps."
    )


def away_right_by_episode(replay: Replay) -> np.ndarray:
    """Per episode: the share of its away-from-upright states that lie on the right (NaN if none)."""
    shares = []
    for k in range(replay.episodes):
        mine = replay.states[replay.episode_of == k]
        shares.append(side_use(mine).away_right if len(mine) else math.nan)
    return np.asarray(shares)


def _side_sentence(replays: list[Replay]) -> str:
    """The Fig 9 comparison in words, from the numbers (first replay of each kind)."""
    by_kind = {}
    for r in replays:
        by_kind.setdefault(r.run.rescale == "none", r)
    if len(by_kind) < 2:
        return ""
    free, bounded = side_use(by_kind[True].states), side_use(by_kind[False].states)
    spreads = [away_right_by_episode(by_kind[k]) for k in (True, False)]
    spreads = [x[np.isfinite(x)] for x in spreads]
    # standard error of the difference of the per-episode means; "clear" = beyond 2 standard errors
    stderr = math.sqrt(sum(x.var(ddof=1) / len(x) for x in spreads)) if min(map(len, spreads)) > 1 else math.nan
    shift = float(spreads[1].mean() - spreads[0].mean()) if min(map(len, spreads)) else math.nan
    verdict = (
        "not decidable"
        if not math.isfinite(stderr)
        else "no clear difference"
        if abs(shift) <= 2 * stderr
        else "less use of the right side"
        if shift < 0
        else "more use of the right side"
    )
    return (
        f"Away from upright, the constrained agent's share of right-side states is {bounded.away_right:.1%} "
        f"against {free.away_right:.1%} unconstrained; per episode the difference of the means is "
        f"{shift * 100:+.1f} points with a standard error of {stderr * 100:.1f} points over "
        f"{len(spreads[1])} and {len(spreads[0])} episodes: **{verdict}** (rule: beyond 2 standard errors). "
        f"Near upright, the constrained agent balances at θ ≈ {format_number(bounded.balance_deg)}° (unconstrained: "
        f"{format_number(free.balance_deg)}°). Why the balance point moves: Pendulum-v1 has θ̈ = 15 sin θ + 3a, so "
        "holding the pendulum at θ takes a = −5 sin θ, while the avoid bounds demand a ≥ a_L(s) = 1.9 sin θ / θ_T "
        "> 0 for 0 < sin θ < θ_T near the top: no balance point exists there, and the admissible ones lie at "
        'sin θ ≤ 0 (the spec\'s "right") or at 0.3 ≤ sin θ ≤ 0.4 (held with a ≤ −1.5). The right-half column '
        "therefore mostly measures where the "
        "pendulum balances, not which side it swings on.\n"
    )
