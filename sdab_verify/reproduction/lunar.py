"""Paper Figs 10 and 11: Lunar Lander crash/astray fractions and returns."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.reproduction.runs import (
    BOUNDED_ALGOS,
    FIGURE_FILES,
    LUNAR_SOLVED,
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
    outcome_metric,
    plot_returns,
    returns_table,
    save_figure,
    seed_curve,
    skipped_section,
    smoothing_note,
)


# --------------------------------------------------------------------------------------------
# Fig 10 and Fig 11: Lunar Lander
# --------------------------------------------------------------------------------------------
def fig10_lunar_outcomes(runs: list[Run], figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 10: fraction of evaluation episodes ending in a crash or astray, sac (left) vs bsac σ_lin."""
    title = "## Fig 10 — Lunar Lander: crash and astray fractions over training"
    groups = group_runs(runs, "lunar", "lunar-stabilize")
    panels = {key: groups.get(key, []) for key in (("sac", "none"), ("bsac", "lin"))}
    if not any(panels.values()):
        return skipped_section(
            "fig10",
            title,
            figures_dir,
            "no finished run of sac (unconstrained) or bsac σ_lin on "
            "lunar-stabilize (" + missing_list(runs, "lunar") + ")",
        )
    fig = new_figure(10.0, 3.8)
    for ax, (key, group) in zip(fig.subplots(1, 2, sharey=True), panels.items()):
        _plot_outcomes(ax, group, label(*key))
    path = save_figure(fig, figures_dir / FIGURE_FILES["fig10"])
    text = [
        image_markdown(title, path, report_dir),
        "Stacked bars: raw fractions (mean over seeds) of each evaluation's episodes ending in a crash or astray "
        "(`sdab_verify.train.episode_outcome`: astray = |x| ≥ 1, crash = terminal reward ≤ -100), not smoothed: "
        "with E episodes per evaluation each fraction is a multiple of 1/E.",
        "\n**Paper (App. B.2):** early in training most unconstrained evaluation episodes end without a correct "
        "landing; with the stabilizing bounds (σ_lin) significantly fewer end in a crash or astray.\n",
        "**Ours:**\n",
        _outcomes_table(panels),
    ]
    text.append("\n" + budget_paragraph(runs, "lunar"))
    return Section("fig10", "\n".join(text), path)


def _plot_outcomes(ax: Any, group: list[Run], title: str) -> None:
    seeds = f" ({len(group)} seed{'s' if len(group) > 1 else ''})" if group else ""
    ax.set(xlabel="training steps", ylabel="fraction of evaluation episodes", title=title + seeds, ylim=(0, 1))
    ax.grid(alpha=0.3)
    if not group:
        ax.text(0.5, 0.5, "no finished runs", ha="center", va="center", transform=ax.transAxes)
        return
    crash, astray = seed_curve(group, outcome_metric("crash")), seed_curve(group, outcome_metric("astray"))
    # stacked bars, one per evaluation: the fractions are discrete measurements, not a continuum
    width = 0.6 * (np.diff(crash.timesteps).min() if len(crash.timesteps) > 1 else 1.0)
    ax.bar(crash.timesteps, crash.mean, width, color="tab:red", alpha=0.8, label="crash")
    ax.bar(astray.timesteps, astray.mean, width, bottom=crash.mean, color="tab:orange", alpha=0.8, label="astray")
    ax.legend(fontsize=8, loc="upper right")


def _outcomes_table(panels: dict[tuple[str, str], list[Run]]) -> str:
    lines = [
        "| agent | seeds | evaluations | mean crash fraction (t > 0) | mean astray fraction (t > 0) "
        "| last evaluation: crash / astray / landed / timeout | training episodes: crash / astray / landed / timeout |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, group in panels.items():
        if not group:
            lines.append(f"| {label(*key)} | 0 | – | – | – | – | – |")
            continue
        crash, astray = seed_curve(group, outcome_metric("crash")), seed_curve(group, outcome_metric("astray"))
        later = crash.timesteps > 0
        last = [
            np.mean([outcome_metric(o)(r.evals[-1]) for r in group]) for o in ("crash", "astray", "landed", "timeout")
        ]
        train = [
            sum(r.meta.get("train_outcomes", {}).get(o, 0) for r in group)
            for o in ("crash", "astray", "landed", "timeout")
        ]
        lines.append(
            f"| {label(*key)} | {len(group)} | {len(crash.timesteps)} | {format_number(crash.mean[later].mean(), 2)} | "
            f"{format_number(astray.mean[later].mean(), 2)} | {' / '.join(f'{v:.2f}' for v in last)} | "
            f"{' / '.join(str(v) for v in train)} |"
        )
    return "\n".join(lines) + "\n"


def fig11_lunar_returns(runs: list[Run], figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 11: lunar evaluation return over training per rescaler and unconstrained."""
    title = "## Fig 11 — Lunar Lander: evaluation return"
    groups = group_runs(runs, "lunar", "lunar-stabilize")
    if not groups:
        return skipped_section(
            "fig11", title, figures_dir, "no finished lunar run (" + missing_list(runs, "lunar") + ")"
        )
    fig = new_figure(6.0, 4.0)
    plot_returns(fig.subplots(), groups, "lunar-stabilize")
    path = save_figure(fig, figures_dir / FIGURE_FILES["fig11"])
    text = [
        image_markdown(title, path, report_dir),
        smoothing_note(),
        "**Paper (App. B.2):** the constrained policies have a head start (fewer crashes, higher early returns) "
        "and, unlike Pendulum, most converge faster overall; only σ_hyp does not turn its head start into "
        "faster convergence.\n",
        "**Ours:**\n",
        returns_table(groups, LUNAR_SOLVED),
        "\n" + head_start_sentence(groups, LUNAR_SOLVED),
        identical_runs_note(
            "lunar-stabilize",
            groups,
            why="On lunar-stabilize every bound interval is [-1, 1] (anchor a_0 = 0 at its "
            "midpoint, where σ_hyp reduces to σ_lin) or excludes a_0 (then the fallback "
            "uses σ_lin). To make σ_hyp a distinct experiment the spec needs an anchor "
            "strictly inside the tightened intervals.",
        ),
    ]
    return Section("fig11", "\n".join(text), path)


def identical_runs_note(spec_name: str, groups: dict[tuple[str, str], list[Run]], why: str = "") -> str:
    """Bounded agents with identical evaluation returns: say so, and check whether their rescalers differ at all.

    :param spec_name: the spec both trained on (its bounds and anchor are sampled).
    :param groups: the finished runs by (algo, rescale); the first seed of each is compared.
    :param why: a sentence appended when the two maps coincide on the spec.
    """
    bounded = [(k, v[0]) for k, v in groups.items() if k[0] in BOUNDED_ALGOS]
    notes = []
    for i, (key_a, run_a) in enumerate(bounded):
        for key_b, run_b in bounded[i + 1 :]:
            if [e["mean_return"] for e in run_a.evals] != [e["mean_return"] for e in run_b.evals]:
                continue
            n, diff = rescaler_difference(
                spec_name, key_a[1], run_a.meta.get("anchor_fallback"), key_b[1], run_b.meta.get("anchor_fallback")
            )
            notes.append(
                f"**{label(*key_a)} and {label(*key_b)} have identical evaluation returns** (seed "
                f"{run_a.seed} and {run_b.seed}). On {n:,} states sampled uniformly from the spec's declared "
                f"observation box and random ã ∈ [-1, 1], the two rescalers (with the anchor fallbacks in the "
                f"metadata) execute actions that differ by at most {diff:g} in float32"
                + (f": the same map on this spec, so these are one experiment, not two. {why}" if diff == 0 else ".")
            )
    return ("\n" + "\n\n".join(notes) + "\n") if notes else ""


def rescaler_difference(
    spec_name: str,
    method_a: str,
    fallback_a: str | None,
    method_b: str,
    fallback_b: str | None,
    n: int = 10_000,
    seed: int = 0,
) -> tuple[int, float]:
    """Max |σ_a(ã; s) − σ_b(ã; s)| in float32 over ``n`` random states of the spec's box and random ã.

    :param spec_name: the spec whose bounds and anchor are used.
    :param method_a: first rescaler (``lin``/``pwl``/``hyp``), with its ``fallback_a``.
    :param method_b: second rescaler, with its ``fallback_b``.
    """
    from sdab_verify.rescale import rescale
    from sdab_verify.spec import load

    spec = load(spec_name)
    rng = np.random.default_rng(seed)
    obs = rng.uniform(spec.obs_low, spec.obs_high, size=(n, spec.obs_dim))
    low, high = spec.bounds(obs)
    anchor = spec.anchor(obs)
    x = rng.uniform(-1.0, 1.0, size=low.shape)

    def act(method: str, fallback: str | None) -> np.ndarray:
        return rescale(
            x, low, high, method, anchor=None if method == "lin" else anchor, anchor_fallback=fallback, dtype=np.float32
        ).astype(np.float64)

    return n, float(np.max(np.abs(act(method_a, fallback_a) - act(method_b, fallback_b))))
