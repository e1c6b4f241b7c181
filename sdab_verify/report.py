"""``sdab report``: regenerate ``reports/reproduction.md`` and its figures from the agents' logs.

One command, no hand-edited numbers: every figure and every number in the report is computed here
from what exists under ``reports/agents/<env>/<spec>/<algo>_<rescale>_seed<S>.{json,eval.jsonl,zip}``
(the layout :mod:`sdab_verify.train` writes). A run counts as *finished* when its metadata ``.json``
exists; a run with only an eval log is *unfinished* (in progress, or failed before its metadata) and
is listed, not plotted. An expected agent that is absent is reported as missing, and a figure with
no data is skipped with the reason (its old PNG is removed: the report never links a stale image).

Figures (paper numbering): 3 the rescalers, 5 normalized vs rescaled densities (change of
variables, integrals checked numerically), 8 Pendulum returns, 9 polar state histogram of the
avoid agents (re-run deterministically from their zips), 10 lunar crash/astray fractions, 11 lunar
returns. The report ends with the independent monitor's violation counts per agent: the invariant
"bounded agents never violate" is stated from those counts, and ``run_cli`` exits 1 when it fails.

Returns are smoothed as the paper does (§4: exponential average smoothing, α = 0.1, over the
per-episode returns of all seeds). The eval logs keep the mean of each evaluation's E episodes, so
each evaluation enters the average as its S·E episodes would (S seeds) with their mean as value.
"""
from __future__ import annotations

import argparse
import io
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from sdab_verify.atomic import write_bytes_atomic, write_text_atomic
from sdab_verify.errors import SdabError

DEFAULT_OUT = Path("reports/reproduction.md")
DEFAULT_AGENTS = Path("reports/agents")
SMOOTHING_ALPHA = 0.1  # paper §4
DENSITY_TOL = 1e-6  # |∫ π(a) da - 1| allowed for the Fig 5 densities (quad's own error is ~1e-13)
REPLAY_SEED = 20_000  # Fig 9 episode seeds: REPLAY_SEED + k, apart from training (seed) and eval (seed+10000)
BOUNDED_ALGOS = ("bsac", "btd3")

#: the agents issue 4 §5 asks for: (env dir, spec) -> [(algo, rescale)]
EXPECTED: dict[tuple[str, str], list[tuple[str, str]]] = {
    ("pendulum", "pendulum-stabilize"): [("bsac", "lin"), ("bsac", "pwl"), ("bsac", "hyp"), ("sac", "none")],
    ("pendulum", "pendulum-avoid"): [("bsac", "lin"), ("bsac", "pwl"), ("bsac", "hyp"), ("sac", "none")],
    ("lunar", "lunar-stabilize"): [("bsac", "lin"), ("bsac", "hyp"), ("sac", "none")],
}

#: paper Tables 1-2 and §4 (what our budgets are compared with)
PAPER_BUDGET: dict[str, dict[str, Any]] = {
    "pendulum": {"steps": 50_000, "seeds": 10, "eval_episodes": 10, "net_arch": [400, 300],
                 "warmup": 10_000, "buffer": 200_000, "batch": 256, "lr": 1e-3, "gamma": 0.98},
    "lunar": {"steps": 500_000, "seeds": 10, "eval_episodes": 10, "net_arch": [400, 300],
              "warmup": 10_000, "buffer": 1_000_000, "batch": 256, "lr": 7e-4, "gamma": 0.99},
}

FIGURE_FILES = {
    "fig3": "fig3_rescalers.png", "fig5": "fig5_densities.png", "fig8": "fig8_pendulum_returns.png",
    "fig9": "fig9_pendulum_avoid_polar.png", "fig10": "fig10_lunar_outcomes.png",
    "fig11": "fig11_lunar_returns.png",
}

_STEM = re.compile(r"^(?P<algo>[a-z0-9]+)_(?P<rescale>[a-z]+)_seed(?P<seed>\d+)$")
_COLORS = {"lin": "tab:blue", "pwl": "tab:orange", "hyp": "tab:green", "clip": "tab:purple", "none": "tab:red"}


# --------------------------------------------------------------------------------------------
# Runs: what the trainings left on disk
# --------------------------------------------------------------------------------------------
@dataclass
class Run:
    """One training run found under the agents folder.

    :param stem: path without suffix (``.../bsac_lin_seed0``).
    :param meta: the metadata ``.json`` (None while the run is unfinished).
    :param evals: the eval log records, sorted by ``timesteps``.
    :param problem: why the run's files could not be read (then it is not used).
    """

    stem: Path
    env: str
    spec: str
    algo: str
    rescale: str
    seed: int
    meta: dict | None = None
    evals: list[dict] = field(default_factory=list)
    problem: str | None = None

    @property
    def finished(self) -> bool:
        return self.meta is not None and self.problem is None and bool(self.evals)

    @property
    def bounded(self) -> bool:
        return self.algo in BOUNDED_ALGOS

    @property
    def name(self) -> str:
        return f"{self.env}/{self.spec}/{self.stem.name}"

    @property
    def eval_episodes(self) -> int:
        """E, recovered from the first evaluation: monitor steps / mean episode length."""
        first = self.evals[0]
        return max(1, round(first["monitor_steps"] / first["mean_length"])) if first.get("mean_length") else 1


def label(algo: str, rescale: str) -> str:
    """Legend text: ``bsac σ_lin`` or ``sac (unconstrained)``."""
    if rescale == "none":
        return f"{algo} (unconstrained)"
    return f"{algo} σ_{rescale}"


def discover_runs(agents_dir: Path) -> list[Run]:
    """Every ``<env>/<spec>/<algo>_<rescale>_seed<S>`` with a metadata file or an eval log."""
    stems: set[Path] = set()
    for pattern in ("*/*/*.json", "*/*/*.eval.jsonl"):
        for path in Path(agents_dir).glob(pattern):
            stem = path.parent / path.name.split(".")[0]
            if _STEM.match(stem.name):
                stems.add(stem)
    return [load_run(stem) for stem in sorted(stems)]


def load_run(stem: Path) -> Run:
    """Read one run's metadata and eval log; unreadable files set ``problem`` (never raise)."""
    parts = _STEM.match(stem.name)
    run = Run(stem, stem.parent.parent.name, stem.parent.name, parts["algo"], parts["rescale"], int(parts["seed"]))
    try:
        meta_path = stem.with_suffix(".json")
        if meta_path.exists():
            run.meta = json.loads(meta_path.read_text())
            if not isinstance(run.meta, dict) or run.meta.get("format") != "sdab-agent/1":
                raise ValueError("metadata is not in format sdab-agent/1")
        log = stem.with_suffix(".eval.jsonl")
        if log.exists():
            records = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
            run.evals = sorted(records, key=lambda r: r["timesteps"])
        elif run.meta is not None:
            raise ValueError("metadata without its eval log")
    except (OSError, ValueError, KeyError, TypeError) as err:
        run.problem = f"unreadable ({type(err).__name__}: {err})"
    return run


def group_runs(runs: Iterable[Run], env: str, spec: str) -> dict[tuple[str, str], list[Run]]:
    """Finished runs of one env/spec by (algo, rescale): expected order first, others after."""
    groups: dict[tuple[str, str], list[Run]] = {}
    for key in EXPECTED.get((env, spec), []):
        groups[key] = []
    for run in runs:
        if run.finished and run.env == env and run.spec == spec:
            groups.setdefault((run.algo, run.rescale), []).append(run)
    return {k: sorted(v, key=lambda r: r.seed) for k, v in groups.items() if v}


# --------------------------------------------------------------------------------------------
# Curves: seed means and the paper's smoothing
# --------------------------------------------------------------------------------------------
def ema_smooth(values: Iterable[float], counts: Iterable[int], alpha: float = SMOOTHING_ALPHA) -> np.ndarray:
    """Debiased exponential moving average (pandas ``ewm(alpha, adjust=True)``) over datapoints.

    Value ``values[i]`` stands for ``counts[i]`` datapoints (an evaluation's episodes), fed in one
    block: the closed form of feeding the same value ``n`` times.

    :param values: one value per evaluation, in time order.
    :param counts: datapoints each value represents (>= 1).
    :param alpha: weight of a new datapoint.
    """
    num = den = 0.0
    out = []
    for value, n in zip(values, counts):
        decay = (1.0 - alpha) ** n
        block = (1.0 - decay) / alpha  # sum of the weights of n fresh datapoints
        num, den = decay * num + block * value, decay * den + block
        out.append(num / den)
    return np.asarray(out)


@dataclass
class Curve:
    """A metric over training, averaged over seeds at the timesteps all seeds logged."""

    timesteps: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    datapoints: np.ndarray  # S·E episodes behind each point
    seeds: int


def seed_curve(runs: list[Run], metric: Callable[[dict], float]) -> Curve:
    """``metric(eval record)`` averaged over the runs' seeds at their common timesteps."""
    common = sorted(set.intersection(*[{e["timesteps"] for e in r.evals} for r in runs]))
    table = np.array([[metric(_at(r, t)) for t in common] for r in runs], dtype=float)
    episodes = sum(r.eval_episodes for r in runs)
    return Curve(np.asarray(common, float), table.mean(0), table.min(0), table.max(0),
                 np.full(len(common), episodes), len(runs))


def _at(run: Run, timesteps: int) -> dict:
    return next(e for e in run.evals if e["timesteps"] == timesteps)


def _outcome(name: str) -> Callable[[dict], float]:
    return lambda record: float(record.get("outcomes", {}).get(name, 0.0))


def _mean_return(record: dict) -> float:
    return float(record["mean_return"])


# --------------------------------------------------------------------------------------------
# Figure plumbing
# --------------------------------------------------------------------------------------------
@dataclass
class Section:
    """One part of the report: its markdown and, when drawn, its figure."""

    key: str
    markdown: str
    figure: Path | None = None
    skipped: str | None = None


def _new_figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure  # no pyplot: no global backend state (Agg canvas)

    return Figure(figsize=(width, height), layout="constrained")


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return write_bytes_atomic(path, buf.getvalue())


def _skip(key: str, title: str, figures_dir: Path, reason: str) -> Section:
    stale = figures_dir / FIGURE_FILES[key]
    if stale.exists():
        stale.unlink()  # never leave an image the current logs do not support
    return Section(key, f"{title}\n\n**Figure skipped:** {reason}\n", skipped=reason)


def _image(section_title: str, path: Path, report_dir: Path) -> str:
    rel = os.path.relpath(path, report_dir)
    return f"{section_title}\n\n![{path.stem}]({Path(rel).as_posix()})\n"


def _fmt(value: float, digits: int = 1) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


# --------------------------------------------------------------------------------------------
# Fig 3 and Fig 5: the rescalers and the change of variables (no agents needed)
# --------------------------------------------------------------------------------------------
FIG3_BOUNDS = (-2.0, 0.0, 5.0)  # a_L, a_0, a_U of paper Fig 3 / Fig 5 (ã_L, ã_0, ã_U = -1, 0, 1)
FIG5_POLICY = (0.2, 0.4)  # μ, σ of the normalized truncated normal on [-1, 1] (our choice; the paper gives none)


def _anchor_for(method: str) -> float | None:
    return None if method == "lin" else FIG3_BOUNDS[1]


def fig3_rescalers(figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 3: σ_lin, σ_pwl, σ_hyp on [-1, 1] for a_L = -2, a_0 = 0, a_U = 5."""
    from sdab_verify.rescale import rescale

    low, anchor, high = FIG3_BOUNDS
    x = np.linspace(-1.0, 1.0, 801)
    fig = _new_figure(5.5, 4.0)
    ax = fig.subplots()
    for method in ("lin", "pwl", "hyp"):
        ax.plot(x, rescale(x, low, high, method, anchor=_anchor_for(method)), color=_COLORS[method],
                label=f"σ_{method}")
    ax.plot([0], [anchor], "k.", label="anchor (ã_0, a_0) = (0, 0)")
    ax.axhline(low, color="grey", lw=0.6, ls=":")
    ax.axhline(high, color="grey", lw=0.6, ls=":")
    ax.set(xlabel="normalized action ã", ylabel="rescaled action a = σ(ã; s)", xlim=(-1, 1),
           title="Rescaling functions, a_L = -2, a_0 = 0, a_U = 5")
    ax.grid(alpha=0.3)
    ax.legend()
    path = _save(fig, figures_dir / FIGURE_FILES["fig3"])
    text = (_image("## Fig 3 — the rescaling functions", path, report_dir) +
            "\nDrawn with `sdab_verify.rescale.rescale` (the one implementation the agents use), "
            "ã ∈ [-1, 1], a_L = -2, a_0 = 0, a_U = 5 as in the paper. **Paper:** σ_lin has no fixed "
            "anchor; σ_pwl maps ã_0 = 0 onto a_0 = 0 with a kink there; σ_hyp does so smoothly. **Ours** "
            "(values of the plotted functions):\n\n" + _fig3_table(x) + "\n")
    return Section("fig3", text, path)


def _fig3_table(x: np.ndarray) -> str:
    from sdab_verify.rescale import rescale

    low, _, high = FIG3_BOUNDS
    lines = ["| rescaler | σ(-1) | σ(0) | σ(1) | strictly increasing on the plotted grid |", "|---|---|---|---|---|"]
    for method in ("lin", "pwl", "hyp"):
        y = rescale(x, low, high, method, anchor=_anchor_for(method))
        ends = rescale(np.array([-1.0, 0.0, 1.0]), low, high, method, anchor=_anchor_for(method))
        lines.append(f"| σ_{method} | {ends[0]:g} | {ends[1]:g} | {ends[2]:g} | {'yes' if np.all(np.diff(y) > 0) else 'NO'} |")
    return "\n".join(lines) + "\n"


def normalized_policy() -> Any:
    """The Fig 5 normalized policy π̃: a truncated normal on [-1, 1] (ours, scipy as fallback)."""
    mu, sigma = FIG5_POLICY
    try:
        import torch

        from sdab_verify.distributions import TruncatedNormal

        dist = TruncatedNormal(torch.tensor(mu, dtype=torch.float64), torch.tensor(sigma, dtype=torch.float64),
                               -1.0, 1.0)
        return lambda x: dist.log_prob(torch.as_tensor(np.asarray(x, float), dtype=torch.float64)).numpy()
    except ImportError:  # the package's own distribution is the source of truth when present
        from scipy.stats import truncnorm

        frozen = truncnorm((-1 - mu) / sigma, (1 - mu) / sigma, loc=mu, scale=sigma)
        return lambda x: frozen.logpdf(np.asarray(x, float))


def rescaled_density(a: Any, method: str, log_pdf: Callable[[Any], np.ndarray] | None = None) -> np.ndarray:
    """π(a) = π̃(σ⁻¹(a)) |∂_a σ⁻¹(a)| = π̃(x) / |σ'(x)| at x = σ⁻¹(a) (paper §3.3).

    :param a: rescaled actions in [a_L, a_U] of Fig 5.
    :param method: ``lin``, ``pwl`` or ``hyp``.
    :param log_pdf: log π̃ (default :func:`normalized_policy`).
    """
    from sdab_verify import rescale as rescaling  # module attribute lookup: a planted bug in a test shows up

    low, _, high = FIG3_BOUNDS
    log_pdf = log_pdf or normalized_policy()
    a = np.atleast_1d(np.asarray(a, dtype=float))
    x = rescaling.inverse(a, low, high, method, anchor=_anchor_for(method))
    return np.exp(log_pdf(x) - rescaling.log_abs_derivative(x, low, high, method, anchor=_anchor_for(method)))


def density_integrals() -> dict[str, tuple[float, float]]:
    """∫ π(a) da over [a_L, a_U] per rescaler (and ∫ π̃ over [-1, 1]): (value, quad's error estimate)."""
    from scipy import integrate

    low, anchor, high = FIG3_BOUNDS
    log_pdf = normalized_policy()
    out = {"normalized": integrate.quad(lambda x: float(np.exp(log_pdf(np.atleast_1d(x)))[0]), -1, 1,
                                        epsabs=1e-12, epsrel=1e-12, limit=200)}
    for method in ("lin", "pwl", "hyp"):
        density = lambda a, m=method: float(rescaled_density(a, m, log_pdf)[0])  # noqa: E731
        out[method] = integrate.quad(density, low, high, points=[anchor], epsabs=1e-12, epsrel=1e-12, limit=200)
    return out


def fig5_densities(figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 5: the normalized policy (left) and its rescaled densities (right)."""
    low, anchor, high = FIG3_BOUNDS
    mu, sigma = FIG5_POLICY
    log_pdf = normalized_policy()
    fig = _new_figure(9.0, 3.6)
    left, right = fig.subplots(1, 2)
    x = np.linspace(-1, 1, 801)
    left.plot(x, np.exp(log_pdf(x)), color="black")
    left.set(xlabel="normalized action ã", ylabel="π̃(ã | s)", xlim=(-1, 1),
             title=f"normalized: truncated N(μ={mu}, σ={sigma}) on [-1, 1]")
    a = np.linspace(low, high, 2001)
    for method in ("lin", "pwl", "hyp"):
        right.plot(a, rescaled_density(a, method, log_pdf), color=_COLORS[method], label=f"σ_{method}")
    right.axvline(anchor, color="grey", lw=0.6, ls=":")
    right.set(xlabel="action a", ylabel="π(a | s)", xlim=(low, high), title="rescaled, a_L = -2, a_0 = 0, a_U = 5")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    right.legend()
    path = _save(fig, figures_dir / FIGURE_FILES["fig5"])
    return Section("fig5", _image("## Fig 5 — normalized vs rescaled densities", path, report_dir) +
                   _fig5_text(density_integrals()), path)


def _fig5_text(integrals: dict[str, tuple[float, float]]) -> str:
    rows = "\n".join(f"| {name} | {value:.12f} | {abs(value - 1):.1e} | {err:.1e} |"
                     for name, (value, err) in integrals.items())
    ok = all(abs(v - 1) <= DENSITY_TOL for v, _ in integrals.values())
    mu, sigma = FIG5_POLICY
    return (f"\nπ̃ is `sdab_verify.distributions.TruncatedNormal(μ={mu}, σ={sigma})` on [-1, 1] (μ, σ are our "
            "choice; the paper does not state its values). The rescaled densities are computed by change of "
            "variables, π(a) = π̃(σ⁻¹(a)) / |σ'(σ⁻¹(a))|, with `rescale.inverse` and `rescale.log_abs_derivative`. "
            "**Paper:** σ_lin rescales the density uniformly, σ_pwl squeezes the left half onto [-2, 0] and "
            "stretches the right half onto [0, 5] (a jump at a_0), σ_hyp deforms it smoothly. **Ours:** the "
            "same; numerical check (scipy `quad`, breakpoint at a_0) that each density integrates to 1:\n\n"
            "| density | ∫ | abs(∫ − 1) | quad error estimate |\n|---|---|---|---|\n" + rows +
            f"\n\nAll within the stated tolerance {DENSITY_TOL:g}: **{'yes' if ok else 'NO'}**.\n")


# --------------------------------------------------------------------------------------------
# Returns over training (Fig 8, Fig 11)
# --------------------------------------------------------------------------------------------
def _plot_returns(ax: Any, groups: dict[tuple[str, str], list[Run]], title: str) -> None:
    drawn: list[tuple[np.ndarray, np.ndarray]] = []
    for (algo, rescale), runs in groups.items():
        curve = seed_curve(runs, _mean_return)
        color = _COLORS.get(rescale)
        smooth = ema_smooth(curve.mean, curve.datapoints)
        # td3-family agents dashed; a curve identical to one already drawn dotted, so both stay visible
        same = any(np.array_equal(t, curve.timesteps) and np.array_equal(y, smooth) for t, y in drawn)
        style = ":" if same else "-" if algo in ("bsac", "sac") else "--"
        drawn.append((curve.timesteps, smooth))
        ax.plot(curve.timesteps, smooth, style, color=color, lw=2.5 if same else 1.5,
                label=f"{label(algo, rescale)} ({curve.seeds} seed{'s' if curve.seeds > 1 else ''})")
        ax.plot(curve.timesteps, curve.mean, "o", color=color, alpha=0.4, ms=4)
        if curve.seeds > 1:
            ax.fill_between(curve.timesteps, curve.low, curve.high, color=color, alpha=0.12, lw=0)
    if not groups:
        ax.text(0.5, 0.5, "no finished runs", ha="center", va="center", transform=ax.transAxes)
    ax.set(xlabel="training steps", ylabel="average evaluation return", title=title)
    ax.grid(alpha=0.3)
    if groups:
        ax.legend(fontsize=8)


@dataclass
class ReturnStats:
    """Numbers stated beside a returns figure (raw seed means, not smoothed)."""

    first: float
    early: float
    final: float
    final_std: float
    solved_at: float | None


def return_stats(runs: list[Run], threshold: float) -> ReturnStats:
    """Start, early phase (0 < t <= T/4), last evaluation, first t from which the return stays >= threshold."""
    curve = seed_curve(runs, _mean_return)
    horizon = curve.timesteps.max()
    early = curve.mean[(curve.timesteps > 0) & (curve.timesteps <= horizon / 4)]
    # first evaluation from which every later one stays at or above the threshold
    stays = np.flip(np.cumprod(np.flip(curve.mean >= threshold)).astype(bool))
    reached = curve.timesteps[stays]
    final_std = float(np.mean([r.evals[-1]["std_return"] for r in runs]))
    return ReturnStats(float(curve.mean[0]), float(early.mean()) if early.size else math.nan,
                       float(curve.mean[-1]), final_std, float(reached[0]) if reached.size else None)


def _returns_table(groups: dict[tuple[str, str], list[Run]], threshold: float) -> str:
    lines = [f"| agent | seeds | steps | return at t=0 | early (0 < t ≤ T/4) | last evaluation (± episode std) "
             f"| return ≥ {threshold:g} from t on |", "|---|---|---|---|---|---|---|"]
    for (algo, rescale), runs in groups.items():
        s = return_stats(runs, threshold)
        steps = "/".join(sorted({str(r.meta["steps"]) for r in runs}))
        lines.append(f"| {label(algo, rescale)} | {len(runs)} | {steps} | {_fmt(s.first)} | {_fmt(s.early)} | "
                     f"{_fmt(s.final)} ± {_fmt(s.final_std)} | {'never' if s.solved_at is None else int(s.solved_at)} |")
    return "\n".join(lines) + "\n"


def _head_start_sentence(groups: dict[tuple[str, str], list[Run]], threshold: float) -> str:
    """Compare the bounded agents' early and final returns with the unconstrained one's, from the numbers."""
    baseline = next((runs for (algo, rescale), runs in groups.items() if rescale == "none"), None)
    bounded = {k: v for k, v in groups.items() if k[0] in BOUNDED_ALGOS}
    if baseline is None or not bounded:
        return "Comparison with the unconstrained agent not possible: one side has no finished run.\n"
    base = return_stats(baseline, threshold)
    stats = {label(*k): return_stats(v, threshold) for k, v in bounded.items()}
    higher = [n for n, s in stats.items() if s.final > base.final]
    final = (f"Last evaluation: {len(higher)} of {len(stats)} bounded agents are above the unconstrained "
             f"agent's {_fmt(base.final)}{': ' + ', '.join(higher) if higher else ''}.\n")
    if not math.isfinite(base.early):
        return "Early phase: no evaluation with 0 < t ≤ T/4. " + final
    ahead = [n for n, s in stats.items() if s.early > base.early]
    return (f"Early phase (0 < t ≤ T/4): {len(ahead)} of {len(stats)} bounded agents have a higher mean return "
            f"than the unconstrained one ({_fmt(base.early)}){': ' + ', '.join(ahead) if ahead else ''}. " + final)


# --------------------------------------------------------------------------------------------
# Fig 8: Pendulum returns
# --------------------------------------------------------------------------------------------
PENDULUM_SOLVED = -200.0  # our threshold for "solved" (a common Pendulum convention; the paper states none)
LUNAR_SOLVED = 200.0  # the environment's own "solved" score


def fig8_pendulum(runs: list[Run], figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 8: evaluation return over training, stabilize (left) and avoid (right)."""
    title = "## Fig 8 — Pendulum: evaluation return, stabilize and avoid"
    panels = {spec: group_runs(runs, "pendulum", spec) for spec in ("pendulum-stabilize", "pendulum-avoid")}
    if not any(panels.values()):
        return _skip("fig8", title, figures_dir, "no finished pendulum run (" + _missing_list(runs, "pendulum") + ")")
    fig = _new_figure(10.0, 4.0)
    for ax, (spec, groups) in zip(fig.subplots(1, 2, sharey=True), panels.items()):
        _plot_returns(ax, groups, spec)
    path = _save(fig, figures_dir / FIGURE_FILES["fig8"])
    text = [_image(title, path, report_dir), _smoothing_note(),
            "**Paper (App. B.1):** no significant differences between the rescalers; all policies solve the "
            "environment in < 50 000 steps; the stabilizing bounds give higher returns early on but no faster "
            "convergence; with the avoidance bounds the constrained policies end slightly lower (a harder problem)."]
    for spec, groups in panels.items():
        text.append(f"\n**Ours, {spec}:**\n")
        if not groups:
            text.append("no finished runs.\n")
            continue
        text.append(_returns_table(groups, PENDULUM_SOLVED))
        text.append("\n" + _head_start_sentence(groups, PENDULUM_SOLVED))
    text.append("\n" + _baseline_identity_note(panels))
    text.append("\n" + _budget_paragraph(runs, "pendulum"))
    return Section("fig8", "\n".join(text), path)


def _baseline_identity_note(panels: dict[str, dict[tuple[str, str], list[Run]]]) -> str:
    """The unconstrained agent never sees the spec: same seed, same training, whatever the spec."""
    curves = {spec: [[e["mean_return"] for e in r.evals] for r in groups.get(("sac", "none"), [])]
              for spec, groups in panels.items()}
    if any(not c for c in curves.values()):
        return ""
    same = len({json.dumps(c) for c in curves.values()}) == 1
    return ("The unconstrained `sac` runs of the two specs are the same training (the spec only decides what the "
            "monitor checks): their evaluation returns are "
            + ("identical, as they must be with the same seed; only the monitor's counts differ.\n" if same else
               "**not** identical — different seeds or budgets (see the budget table).\n"))


def _smoothing_note() -> str:
    return ("Lines: exponential average, α = 0.1 as in the paper, over the per-episode datapoints (each "
            "evaluation counts as its S·E episodes at their mean — the logs keep only the mean); dots: the raw "
            "evaluation means (over seeds); band: min–max over seeds where there are several.\n")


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
    return Replay(run, np.column_stack([np.arctan2(obs_arr[:, 1], obs_arr[:, 0]), obs_arr[:, 2]]),
                  np.asarray(episode_of), episodes,
                  float(np.mean(returns)), stats.steps, stats.violations, moved)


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
        return _skip("fig9", title, figures_dir, "; ".join(reasons)), []
    path = _save(_polar_figure(replays), figures_dir / FIGURE_FILES["fig9"])
    replays = [r for panel in replays for r in panel]
    text = [_image(title, path, report_dir),
            f"States of {episodes} deterministic evaluation episodes (env seeds {REPLAY_SEED}…{REPLAY_SEED + episodes - 1}, "
            "the same initial states for both agents) of each final agent, re-run from its `.zip` through the same "
            "enforcement wrapper as in training. θ = 0 is upright, θ > 0 to the left (counter-clockwise, as "
            "Pendulum-v1 renders it); the radius is θ̇ from -8 (centre) to 8 (rim).",
            "\n**Paper (App. B.1):** the unconstrained policy uses left and right about equally (nearly symmetric "
            "histogram); the constrained σ_pwl policy uses the right side only to swing up (high velocities, lower "
            "right) and to leave initial states there (low velocities, upper right).\n",
            "**Ours:**\n", _replay_table(replays), "\n" + _side_sentence(replays),
            "\nWhere the metadata says `anchor_fallback: clip` (σ_pwl/σ_hyp on a spec whose anchor a_0 = 0 is not "
            "inside [a_L(s), a_U(s)] in every state) the wrapper moves the anchor into the interval on those steps; "
            "the last column counts them. " + _fallback_example() + "\n"]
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
    fig = _new_figure(5.0 * len(panels) + 1.0, 5.8)
    for k, (panel, hist) in enumerate(zip(panels, hists)):
        replay = panel[0]
        ax = fig.add_subplot(1, len(panels), k + 1, projection="polar")
        ax.set_theta_zero_location("N")  # θ = 0 upright, θ > 0 counter-clockwise (to the left)
        mesh = ax.pcolormesh(theta_edges, rate_edges, np.ma.masked_equal(hist.T, 0), cmap="viridis", norm=norm,
                             shading="flat")
        ax.set_ylim(-8, 8)
        ax.set_yticks([-8, -4, 0, 4, 8])
        ax.set_rlabel_position(-22.5)
        ticks = np.arange(0, 360, 45)
        ax.set_xticks(np.radians(ticks), [f"{t if t <= 180 else t - 360}°" for t in ticks])
        ax.tick_params(labelsize=8)
        seeds = f"{len(panel)} seed{'s' if len(panel) > 1 else ''}, {sum(len(r.states) for r in panel)} states"
        ax.set_title(f"{label(replay.run.algo, replay.run.rescale)} ({seeds})\nθ angular, θ̇ radial (centre -8, rim 8)",
                     fontsize=10, pad=22)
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
    return SideUse(float((sin < 0).mean()), float(upright.mean()),
                   float(np.degrees(theta[upright].mean())) if upright.any() else math.nan,
                   float((sin[away] < 0).mean()) if away.any() else math.nan)


def _replay_table(replays: list[Replay]) -> str:
    lines = ["| agent | states | right half (sin θ < 0) | near upright (cos θ > 0, abs(sin θ) < 0.3) | mean θ near upright "
             "| away from upright: share on the right | mean return | monitor violations | anchor moved into [a_L, a_U] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in replays:
        use = side_use(r.states)
        lines.append(f"| {r.run.stem.name} | {len(r.states)} | {use.right:.1%} | {use.upright:.1%} | "
                     f"{_fmt(use.balance_deg)}° | {use.away_right:.1%} | {r.mean_return:.1f} | "
                     f"{r.monitor_violations} of {r.monitor_steps} steps | {r.anchor_moved} of {r.monitor_steps} steps |")
    return "\n".join(lines) + "\n"


def _fallback_example() -> str:
    """What σ_pwl does on a step whose anchor is moved: computed, on one interval that excludes a_0 = 0."""
    from sdab_verify.rescale import rescale

    x = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    y = rescale(x, 0.5, 1.0, "pwl", anchor=0.0, anchor_fallback="clip")
    flat = int(np.sum(y == y[0]))
    return (f"On such a step σ_pwl is not a bijection: e.g. on [0.5, 1] it maps ã = {', '.join(f'{v:g}' for v in x)} "
            f"to a = {', '.join(f'{v:g}' for v in y)} ({flat} of {len(x)} normalized actions onto the moved anchor), "
            "so the paper's MDP-preservation argument (§3.3, σ bijective) does not hold on those steps.")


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
    verdict = ("not decidable" if not math.isfinite(stderr) else "no clear difference" if abs(shift) <= 2 * stderr
               else "less use of the right side" if shift < 0 else "more use of the right side")
    return (f"Away from upright, the constrained agent's share of right-side states is {bounded.away_right:.1%} "
            f"against {free.away_right:.1%} unconstrained; per episode the difference of the means is "
            f"{shift * 100:+.1f} points with a standard error of {stderr * 100:.1f} points over "
            f"{len(spreads[1])} and {len(spreads[0])} episodes: **{verdict}** (rule: beyond 2 standard errors). "
            f"Near upright, the constrained agent balances at θ ≈ {_fmt(bounded.balance_deg)}° (unconstrained: "
            f"{_fmt(free.balance_deg)}°). Why the balance point moves: Pendulum-v1 has θ̈ = 15 sin θ + 3a, so "
            "holding the pendulum at θ takes a = −5 sin θ, while the avoid bounds demand a ≥ a_L(s) = 1.9 sin θ / θ_T "
            "> 0 for 0 < sin θ < θ_T near the top: no balance point exists there, and the admissible ones lie at "
            "sin θ ≤ 0 (the spec's \"right\") or at 0.3 ≤ sin θ ≤ 0.4 (held with a ≤ −1.5). The right-half column "
            "therefore mostly measures where the "
            "pendulum balances, not which side it swings on.\n")


# --------------------------------------------------------------------------------------------
# Fig 10 and Fig 11: Lunar Lander
# --------------------------------------------------------------------------------------------
def fig10_lunar_outcomes(runs: list[Run], figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 10: fraction of evaluation episodes ending in a crash or astray, sac (left) vs bsac σ_lin."""
    title = "## Fig 10 — Lunar Lander: crash and astray fractions over training"
    groups = group_runs(runs, "lunar", "lunar-stabilize")
    panels = {key: groups.get(key, []) for key in (("sac", "none"), ("bsac", "lin"))}
    if not any(panels.values()):
        return _skip("fig10", title, figures_dir, "no finished run of sac (unconstrained) or bsac σ_lin on "
                     "lunar-stabilize (" + _missing_list(runs, "lunar") + ")")
    fig = _new_figure(10.0, 3.8)
    for ax, (key, group) in zip(fig.subplots(1, 2, sharey=True), panels.items()):
        _plot_outcomes(ax, group, label(*key))
    path = _save(fig, figures_dir / FIGURE_FILES["fig10"])
    text = [_image(title, path, report_dir),
            "Stacked bars: raw fractions (mean over seeds) of each evaluation's episodes ending in a crash or astray "
            "(`sdab_verify.train.episode_outcome`: astray = |x| ≥ 1, crash = terminal reward ≤ -100), not smoothed: "
            "with E episodes per evaluation each fraction is a multiple of 1/E.",
            "\n**Paper (App. B.2):** early in training most unconstrained evaluation episodes end without a correct "
            "landing; with the stabilizing bounds (σ_lin) significantly fewer end in a crash or astray.\n",
            "**Ours:**\n", _outcomes_table(panels)]
    text.append("\n" + _budget_paragraph(runs, "lunar"))
    return Section("fig10", "\n".join(text), path)


def _plot_outcomes(ax: Any, group: list[Run], title: str) -> None:
    seeds = f" ({len(group)} seed{'s' if len(group) > 1 else ''})" if group else ""
    ax.set(xlabel="training steps", ylabel="fraction of evaluation episodes", title=title + seeds, ylim=(0, 1))
    ax.grid(alpha=0.3)
    if not group:
        ax.text(0.5, 0.5, "no finished runs", ha="center", va="center", transform=ax.transAxes)
        return
    crash, astray = seed_curve(group, _outcome("crash")), seed_curve(group, _outcome("astray"))
    # stacked bars, one per evaluation: the fractions are discrete measurements, not a continuum
    width = 0.6 * (np.diff(crash.timesteps).min() if len(crash.timesteps) > 1 else 1.0)
    ax.bar(crash.timesteps, crash.mean, width, color="tab:red", alpha=0.8, label="crash")
    ax.bar(astray.timesteps, astray.mean, width, bottom=crash.mean, color="tab:orange", alpha=0.8, label="astray")
    ax.legend(fontsize=8, loc="upper right")


def _outcomes_table(panels: dict[tuple[str, str], list[Run]]) -> str:
    lines = ["| agent | seeds | evaluations | mean crash fraction (t > 0) | mean astray fraction (t > 0) "
             "| last evaluation: crash / astray / landed / timeout | training episodes: crash / astray / landed / timeout |",
             "|---|---|---|---|---|---|---|"]
    for key, group in panels.items():
        if not group:
            lines.append(f"| {label(*key)} | 0 | – | – | – | – | – |")
            continue
        crash, astray = seed_curve(group, _outcome("crash")), seed_curve(group, _outcome("astray"))
        later = crash.timesteps > 0
        last = [np.mean([_outcome(o)(r.evals[-1]) for r in group]) for o in ("crash", "astray", "landed", "timeout")]
        train = [sum(r.meta.get("train_outcomes", {}).get(o, 0) for r in group) for o in ("crash", "astray", "landed", "timeout")]
        lines.append(f"| {label(*key)} | {len(group)} | {len(crash.timesteps)} | {_fmt(crash.mean[later].mean(), 2)} | "
                     f"{_fmt(astray.mean[later].mean(), 2)} | {' / '.join(f'{v:.2f}' for v in last)} | "
                     f"{' / '.join(str(v) for v in train)} |")
    return "\n".join(lines) + "\n"


def fig11_lunar_returns(runs: list[Run], figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 11: lunar evaluation return over training per rescaler and unconstrained."""
    title = "## Fig 11 — Lunar Lander: evaluation return"
    groups = group_runs(runs, "lunar", "lunar-stabilize")
    if not groups:
        return _skip("fig11", title, figures_dir, "no finished lunar run (" + _missing_list(runs, "lunar") + ")")
    fig = _new_figure(6.0, 4.0)
    _plot_returns(fig.subplots(), groups, "lunar-stabilize")
    path = _save(fig, figures_dir / FIGURE_FILES["fig11"])
    text = [_image(title, path, report_dir), _smoothing_note(),
            "**Paper (App. B.2):** the constrained policies have a head start (fewer crashes, higher early returns) "
            "and, unlike Pendulum, most converge faster overall; only σ_hyp does not turn its head start into "
            "faster convergence.\n", "**Ours:**\n", _returns_table(groups, LUNAR_SOLVED),
            "\n" + _head_start_sentence(groups, LUNAR_SOLVED),
            _identical_runs_note("lunar-stabilize", groups,
                                 why="On lunar-stabilize every bound interval is [-1, 1] (anchor a_0 = 0 at its "
                                     "midpoint, where σ_hyp reduces to σ_lin) or excludes a_0 (then the fallback "
                                     "uses σ_lin). To make σ_hyp a distinct experiment the spec needs an anchor "
                                     "strictly inside the tightened intervals.")]
    return Section("fig11", "\n".join(text), path)


def _identical_runs_note(spec_name: str, groups: dict[tuple[str, str], list[Run]], why: str = "") -> str:
    """Bounded agents with identical evaluation returns: say so, and check whether their rescalers differ at all."""
    bounded = [(k, v[0]) for k, v in groups.items() if k[0] in BOUNDED_ALGOS]
    notes = []
    for i, (key_a, run_a) in enumerate(bounded):
        for key_b, run_b in bounded[i + 1:]:
            if [e["mean_return"] for e in run_a.evals] != [e["mean_return"] for e in run_b.evals]:
                continue
            n, diff = rescaler_difference(spec_name, key_a[1], run_a.meta.get("anchor_fallback"),
                                          key_b[1], run_b.meta.get("anchor_fallback"))
            notes.append(f"**{label(*key_a)} and {label(*key_b)} have identical evaluation returns** (seed "
                         f"{run_a.seed} and {run_b.seed}). On {n:,} states sampled uniformly from the spec's declared "
                         f"observation box and random ã ∈ [-1, 1], the two rescalers (with the anchor fallbacks in the "
                         f"metadata) execute actions that differ by at most {diff:g} in float32"
                         + (f": the same map on this spec, so these are one experiment, not two. {why}" if diff == 0
                            else "."))
    return ("\n" + "\n\n".join(notes) + "\n") if notes else ""


def rescaler_difference(spec_name: str, method_a: str, fallback_a: str | None, method_b: str,
                        fallback_b: str | None, n: int = 10_000, seed: int = 0) -> tuple[int, float]:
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
        return rescale(x, low, high, method, anchor=None if method == "lin" else anchor, anchor_fallback=fallback,
                       dtype=np.float32).astype(np.float64)

    return n, float(np.max(np.abs(act(method_a, fallback_a) - act(method_b, fallback_b))))


# --------------------------------------------------------------------------------------------
# Budget, monitor table, missing agents
# --------------------------------------------------------------------------------------------
def _budget_paragraph(runs: list[Run], env: str) -> str:
    finished = [r for r in runs if r.finished and r.env == env]
    paper = PAPER_BUDGET[env]
    if not finished:
        return f"Budget: no finished {env} runs.\n"
    hp = [r.meta.get("hyperparameters", {}) for r in finished]
    steps = sorted({r.meta["steps"] for r in finished})
    seeds = {}
    for r in finished:
        seeds.setdefault((r.spec, r.algo, r.rescale), set()).add(r.seed)
    nets = sorted({str(h.get("policy_kwargs", {}).get("net_arch", "SB3 default")) for h in hp})
    warmup = sorted({h.get("learning_starts") for h in hp}, key=str)
    intervals = sorted({int(np.diff([e["timesteps"] for e in r.evals]).min()) for r in finished if len(r.evals) > 1})
    return (f"**Budget ({env}), ours vs paper:** steps {_join(steps)} vs {paper['steps']:,}; seeds per agent "
            f"{_join(sorted({len(s) for s in seeds.values()}))} vs {paper['seeds']}; evaluation episodes E "
            f"{_join(sorted({r.eval_episodes for r in finished}))} vs {paper['eval_episodes']}, every "
            f"{_join(intervals)} steps; networks {', '.join(nets)} vs {paper['net_arch']}; warm-up "
            f"{_join(warmup)} vs {paper['warmup']:,} steps; profile {_join(sorted({r.meta.get('profile') for r in finished}, key=str))} "
            "(from the agents' metadata). A smaller budget than the paper's: our curves are not expected to reach "
            "its converged values, and with "
            f"{'one seed' if max(len(s) for s in seeds.values()) == 1 else 'a few seeds'} per agent (paper: 10) "
            "differences between curves are observations, not significance-tested.\n")


def budget_section(runs: list[Run]) -> str:
    """Per-agent budget table read from the metadata, with the paper's Tables 1-2 for comparison."""
    lines = ["## Budget: ours vs the paper\n",
             "Read from each finished agent's metadata (`hyperparameters`, `steps`) and eval log (E = episodes per "
             "evaluation). Paper rows: Tables 1–2 and §4 (10 seeds, E = 10).\n",
             "| agent | profile | steps | E | evaluation every | network | warm-up | buffer | batch | learning rate | γ |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for env, paper in PAPER_BUDGET.items():
        lines.append(f"| **paper, {env}** (×10 seeds) | Tables 1–2 | {paper['steps']:,} | {paper['eval_episodes']} | – | "
                     f"{paper['net_arch']} | {paper['warmup']:,} | {paper['buffer']:,} | {paper['batch']} | "
                     f"{paper['lr']:g} | {paper['gamma']} |")
    for run in runs:
        if not run.finished:
            continue
        hp = run.meta.get("hyperparameters", {})
        every = np.diff([e["timesteps"] for e in run.evals])
        lines.append(f"| {run.name} | {run.meta.get('profile')} | {run.meta.get('steps'):,} | {run.eval_episodes} | "
                     f"{int(every.min()) if every.size else '–'} | {hp.get('policy_kwargs', {}).get('net_arch', 'SB3 default')} | "
                     f"{hp.get('learning_starts', '?')} | {hp.get('buffer_size', '?')} | {hp.get('batch_size', '?')} | "
                     f"{hp.get('learning_rate', '?')} | {hp.get('gamma', '?')} |")
    return "\n".join(lines) + "\n"


def _join(values: Iterable[Any]) -> str:
    return ", ".join(f"{v:,}" if isinstance(v, int) else str(v) for v in values) or "n/a"


def monitor_table(runs: list[Run], replays: list[Replay]) -> tuple[str, list[str], list[str]]:
    """Markdown table of the monitor's counts per agent, the bounded agents that violated, and the agents
    whose training was only partly monitored (a resumed run's metadata counts only the last process)."""
    replayed = {r.run.stem: r for r in replays}
    lines = ["| agent | algo | rescaler | anchor fallback | steps | training: monitored steps / violations "
             "| worst training margin | evaluation: monitored steps / violations | Fig 9 replay: steps / violations |",
             "|---|---|---|---|---|---|---|---|---|"]
    broken, partial = [], []
    for run in runs:
        if not run.finished:
            continue
        train = run.meta.get("train_monitor", {})
        covered = int(train.get("steps", 0)) >= int(run.meta.get("steps", 0))
        if not covered:
            partial.append(f"{run.name} ({train.get('steps', 0)} of {run.meta.get('steps')} training steps)")
        eval_steps = sum(int(e.get("monitor_steps", 0)) for e in run.evals)
        eval_viol = sum(int(e.get("monitor_violations", 0)) for e in run.evals)
        replay = replayed.get(run.stem)
        total = int(train.get("violations", 0)) + eval_viol + (replay.monitor_violations if replay else 0)
        if run.bounded and total:
            broken.append(f"{run.name}: {total} violations")
        worst = max(train.get("worst_margin") or [math.nan])
        lines.append(f"| {run.name} | {run.algo} | {run.rescale} | {run.meta.get('anchor_fallback') or '–'} | "
                     f"{run.meta.get('steps')} | {train.get('steps', 0)}{'' if covered else ' (partial)'} / "
                     f"{train.get('violations', 0)} | "
                     f"{'n/a' if not math.isfinite(worst) else f'{worst:.3g}'} | {eval_steps} / {eval_viol} | "
                     f"{f'{replay.monitor_steps} / {replay.monitor_violations}' if replay else '–'} |")
    return "\n".join(lines) + "\n", broken, partial


def _monitor_section(runs: list[Run], replays: list[Replay]) -> tuple[str, list[str]]:
    table, broken, partial = monitor_table(runs, replays)
    bounded = [r for r in runs if r.finished and r.bounded]
    if not bounded:
        verdict = "No finished bounded agent yet: the invariant has nothing to be checked on."
    elif broken:
        verdict = "**INVARIANT BROKEN** — bounded agents with violations: " + "; ".join(broken) + "."
    else:
        steps = sum(r.meta.get("train_monitor", {}).get("steps", 0) + sum(e.get("monitor_steps", 0) for e in r.evals)
                    for r in bounded) + sum(r.monitor_steps for r in replays if r.run.bounded)
        verdict = (f"**Invariant holds:** the {len(bounded)} finished bounded agents executed {steps:,} monitored "
                   "actions (training, warm-up included, evaluation, and the Fig 9 replays) with **0** violations.")
    if partial:
        verdict += (" Training was only partly monitored for: " + "; ".join(partial) + " — resumed runs, whose "
                    "metadata holds the counts of the last process only; the earlier steps are not covered here.")
    text = ("## The invariant: the independent monitor's counts\n\n"
            "`BoundsMonitor` sits directly around the raw environment and re-checks every executed action against "
            "the spec in exact float comparisons; it shares no code with the rescaler. Training counts come from "
            "the metadata, evaluation counts are summed over the eval log (each evaluation uses a fresh monitor). "
            "For the unconstrained baselines (`none`) the counts say how often their actions would leave the "
            "bounds — expected, not a bug. Violations are counted per action dimension (a 2-D action outside on both dims counts 2, so counts can exceed steps). Worst margin = max over steps of max(a_L − a, a − a_U) (≤ 0: inside the bounds, 0: on a bound — allowed).\n\n"
            + table + "\n" + verdict + "\n")
    return text, broken


def _missing_list(runs: list[Run], env: str) -> str:
    missing = [m for m in missing_agents(runs) if m.startswith(env + "/")]
    return "; ".join(missing) if missing else "none missing"


def missing_agents(runs: list[Run]) -> list[str]:
    """Expected agents (issue 4 §5) with no finished run, with what exists instead."""
    out = []
    for (env, spec), keys in EXPECTED.items():
        for algo, rescale in keys:
            mine = [r for r in runs if (r.env, r.spec, r.algo, r.rescale) == (env, spec, algo, rescale)]
            if any(r.finished for r in mine):
                continue
            where = f"{env}/{spec}/{algo}_{rescale}_seed*"
            if not mine:
                out.append(f"{where}: missing")
            for r in mine:
                state = r.problem or _unfinished(r)
                out.append(f"{env}/{spec}/{r.stem.name}: {state}")
    return out


def _unfinished(run: Run) -> str:
    logged = f"{len(run.evals)} evaluations, last at t={run.evals[-1]['timesteps']}" if run.evals else "no evaluation"
    return f"unfinished: no metadata .json, in progress or failed ({logged}); not used"


def _missing_section(runs: list[Run], sections: list[Section]) -> str:
    expected = {(env, spec, algo, rescale) for (env, spec), keys in EXPECTED.items() for algo, rescale in keys}
    unexpected = [f"{r.name}: {r.problem or _unfinished(r)}" for r in runs
                  if not r.finished and (r.env, r.spec, r.algo, r.rescale) not in expected]
    lines = [f"- {item}" for item in missing_agents(runs) + unexpected]
    lines += [f"- figure {s.key} skipped: {s.skipped}" for s in sections if s.skipped]
    if not lines:
        lines = ["Nothing: every agent of issue 4 §5 has a finished run and every figure is drawn."]
    return "## Missing, incomplete and skipped\n\n" + "\n".join(lines) + "\n"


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
            notes.append(f"- {run.name}: trained against spec hash {str(run.meta.get('spec_hash'))[:12]}…, "
                         f"the shipped spec is now {current[run.spec][:12]}…")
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


def generate_report(out: str | Path = DEFAULT_OUT, agents_dir: str | Path = DEFAULT_AGENTS,
                    figures_dir: str | Path | None = None, episodes: int = 10) -> ReportResult:
    """Regenerate the reproduction report and its figures from the logs and agents that exist.

    :param out: the markdown file (written atomically).
    :param agents_dir: where ``sdab train`` left the agents (``<env>/<spec>/<stem>.*``).
    :param figures_dir: PNG folder (default ``<out's folder>/figures``).
    :param episodes: evaluation episodes per agent re-run for Fig 9 (the paper's E = 10).
    """
    if episodes < 1:
        raise SdabError("--episodes must be at least 1")
    out = Path(out)
    figures_dir = Path(figures_dir) if figures_dir is not None else out.parent / "figures"
    report_dir = out.parent
    runs = discover_runs(Path(agents_dir))
    fig9, replays = fig9_polar(runs, figures_dir, report_dir, episodes)
    sections = [fig3_rescalers(figures_dir, report_dir), fig5_densities(figures_dir, report_dir),
                fig8_pendulum(runs, figures_dir, report_dir), fig9,
                fig10_lunar_outcomes(runs, figures_dir, report_dir), fig11_lunar_returns(runs, figures_dir, report_dir)]
    monitor, broken = _monitor_section(runs, replays)
    write_text_atomic(out, _assemble(runs, sections, monitor, agents_dir))
    return ReportResult(out, [s.figure for s in sections if s.figure], {s.key: s.skipped for s in sections if s.skipped},
                        missing_agents(runs), broken, len(runs))


def _assemble(runs: list[Run], sections: list[Section], monitor: str, agents_dir: str | Path) -> str:
    finished = sum(r.finished for r in runs)
    header = ("# Reproduction report: state-dependent action bounds (paper §3.2–3.3, Appendix B)\n\n"
              "Generated by `sdab report` from the agents and logs under "
              f"`{Path(agents_dir).as_posix()}/` ({finished} finished run{'s' if finished != 1 else ''}, "
              f"{len(runs) - finished} unfinished or unreadable). Do not edit by hand: rerun `sdab report` — every "
              "number and figure below is computed from those files. Environments are the gymnasium successors of "
              "the paper's (Pendulum-v1, LunarLander-v3 continuous) and the algorithm is our `bsac` (SAC with tanh "
              "mean and truncated-normal actions) against SB3's `sac`.\n")
    parts = [header, budget_section(runs)] + [s.markdown for s in sections] + [monitor, _spec_hash_notes(runs), _missing_section(runs, sections)]
    return "\n".join(parts)


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = ("exit status: 0 report written; 1 report written but a bounded agent's monitor counted a "
                     "violation; 2 bad input")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="markdown report (default %(default)s)")
    parser.add_argument("--agents", default=str(DEFAULT_AGENTS), help="agents folder (default %(default)s)")
    parser.add_argument("--figures", default=None, help="PNG folder (default: figures/ beside --out)")
    parser.add_argument("--episodes", type=int, default=10,
                        help="episodes per agent re-run for Fig 9 (default %(default)s, the paper's E)")


def run_cli(args: argparse.Namespace) -> int:
    """Write the report; exit 1 when a bounded agent's monitor counted a violation, else 0."""
    result = generate_report(args.out, args.agents, args.figures, args.episodes)
    print(f"wrote {result.out} from {result.runs} run(s): {len(result.figures)} figure(s) drawn"
          + (f", skipped {', '.join(sorted(result.skipped))}" if result.skipped else ""))
    for item in result.missing:
        print(f"  missing: {item}")
    if result.invariant_broken:
        print("sdab: invariant broken: " + "; ".join(result.invariant_broken), flush=True)
        return 1
    return 0
