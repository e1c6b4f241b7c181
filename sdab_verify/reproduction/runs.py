"""Paper reproduction, the data: training runs on disk, the paper's return smoothing, figure plumbing.

What :mod:`sdab_verify.train` left under ``<agents>/<env>/<spec>/<algo>_<rescale>_seed<S>.*`` becomes
:class:`Run` objects; curves are seed means smoothed as the paper does (§4, α = 0.1).
"""

from __future__ import annotations

import io
import math
import os
import re
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.atomic import write_bytes_atomic
from sdab_verify.errors import SdabError
from sdab_verify.reproduction.screening import (
    complete_log_problem,
    identity_problem,
    mark_duplicate_seeds,
    require_distinct_times,
)
from sdab_verify.vocab import loads_strict

DEFAULT_OUT = Path("reports/reproduction.md")
DEFAULT_AGENTS = Path("reports/agents")
SMOOTHING_ALPHA = 0.1  # paper §4
DENSITY_TOL = 1e-6  # |∫ π(a) da - 1| allowed for the Fig 5 densities (quad's own error is ~1e-13)
REPLAY_SEED = 20_000  # Fig 9 episode seeds: REPLAY_SEED + k, apart from training (seed) and eval (seed+10000)
BOUNDED_ALGOS = ("bsac", "btd3")

#: the agents of the paper's experiments (issue 4 §5, issue 5 for highway): (env dir, spec) -> [(algo, rescale)]
EXPECTED: dict[tuple[str, str], list[tuple[str, str]]] = {
    ("pendulum", "pendulum-stabilize"): [("bsac", "lin"), ("bsac", "pwl"), ("bsac", "hyp"), ("sac", "none")],
    ("pendulum", "pendulum-avoid"): [("bsac", "lin"), ("bsac", "pwl"), ("bsac", "hyp"), ("sac", "none")],
    ("lunar", "lunar-stabilize"): [("bsac", "lin"), ("bsac", "hyp"), ("sac", "none")],
    ("highway", "highway-braking"): [("btd3", "lin"), ("btd3", "pwl"), ("td3", "none")],
}

#: one expected agent: (env dir, spec, algo, rescale)
AgentKey = tuple[str, str, str, str]
#: expected agents -> their expected seeds (None: any seed, at least one)
Expected = dict[AgentKey, "tuple[int, ...] | None"]

#: paper Tables 1-2 and §4 (what our budgets are compared with)
PAPER_BUDGET: dict[str, dict[str, Any]] = {
    "pendulum": {
        "steps": 50_000,
        "seeds": 10,
        "eval_episodes": 10,
        "net_arch": [400, 300],
        "warmup": 10_000,
        "buffer": 200_000,
        "batch": 256,
        "lr": 1e-3,
        "gamma": 0.98,
    },
    "lunar": {
        "steps": 500_000,
        "seeds": 10,
        "eval_episodes": 10,
        "net_arch": [400, 300],
        "warmup": 10_000,
        "buffer": 1_000_000,
        "batch": 256,
        "lr": 7e-4,
        "gamma": 0.99,
    },
}

FIGURE_FILES = {
    "fig3": "fig3_rescalers.png",
    "fig5": "fig5_densities.png",
    "fig8": "fig8_pendulum_returns.png",
    "fig9": "fig9_pendulum_avoid_polar.png",
    "fig10": "fig10_lunar_outcomes.png",
    "fig11": "fig11_lunar_returns.png",
    "fig6": "fig6_highway_training.png",
}

_STEM = re.compile(r"^(?P<algo>[a-z0-9]+)_(?P<rescale>[a-z]+)_seed(?P<seed>\d+)$")
COLORS = {"lin": "tab:blue", "pwl": "tab:orange", "hyp": "tab:green", "clip": "tab:purple", "none": "tab:red"}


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


@dataclass
class TrainingCounts:
    """The monitor's training counts of one run over all its processes (a resumed run has several)."""

    steps: int  # monitored executed steps, summed over the processes
    violations: int
    processes: int
    covered: bool  # every training timestep of the final agent's lineage lies in some process's counts


def training_counts(run: Run) -> TrainingCounts:
    """Training counts of ``run``: the last process from the metadata, earlier ones from the eval log.

    The monitor's counters restart with each process, so ``timesteps - train_monitor_steps`` of an eval
    record is the timestep its process started at: records group by process, and each earlier process
    counts up to its last evaluation. (Steps a killed process executed after its last evaluation were
    redone by the next one from a checkpoint; their first execution is in no record.)
    """
    train = run.meta.get("train_monitor", {})
    last_steps, total = int(train.get("steps", 0)), int(run.meta.get("steps", 0))
    last_start = total - last_steps
    processes: dict[int, tuple[int, int]] = {}  # start timestep -> (steps, violations) at its last evaluation
    for e in run.evals:
        if "train_monitor_steps" not in e:  # an older log: this evaluation says nothing about training
            continue
        steps, start = int(e["train_monitor_steps"]), int(e["timesteps"]) - int(e["train_monitor_steps"])
        if start < last_start and steps >= processes.get(start, (-1, 0))[0]:
            processes[start] = (steps, int(e.get("train_monitor_violations", 0)))
    reach, covered = 0, True
    for start, (steps, _) in sorted(processes.items()):
        covered, reach = covered and start <= reach, max(reach, start + steps)
    covered = covered and last_start <= reach
    return TrainingCounts(
        sum(s for s, _ in processes.values()) + last_steps,
        sum(v for _, v in processes.values()) + int(train.get("violations", 0)),
        len(processes) + 1,
        covered,
    )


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
    runs = [load_run(stem) for stem in sorted(stems)]
    mark_duplicate_seeds(runs)
    return runs


def load_run(stem: Path) -> Run:
    """Read one run's metadata and eval log; unreadable files set ``problem`` (never raise)."""
    parts = _STEM.match(stem.name)
    run = Run(stem, stem.parent.parent.name, stem.parent.name, parts["algo"], parts["rescale"], int(parts["seed"]))
    from sdab_verify.inputs import read_small_text

    try:
        meta_path = stem.with_suffix(".json")
        if meta_path.exists():  # bounded reads of regular files: a FIFO named like a run hung the report
            run.meta = loads_strict(read_small_text(meta_path, "an agent's metadata", MAX_RUN_FILE_BYTES))
            if not isinstance(run.meta, dict) or run.meta.get("format") != "sdab-agent/1":
                raise ValueError("metadata is not in format sdab-agent/1")
            _check_types(run.meta, _META_TYPES, "metadata")
        log = stem.with_suffix(".eval.jsonl")
        if log.exists():
            text = read_small_text(log, "an agent's eval log", MAX_RUN_FILE_BYTES)
            records = [loads_strict(line) for line in text.splitlines() if line.strip()]
            for number, record in enumerate(records, 1):
                if not isinstance(record, dict):
                    raise ValueError(f"eval log line {number} is not a JSON object")
                _check_types(record, _EVAL_TYPES, f"eval log line {number}")
            run.evals = sorted(records, key=lambda r: r["timesteps"])
            require_distinct_times(run.evals)
        elif run.meta is not None:
            raise ValueError("metadata without its eval log")
    except (OSError, ValueError, KeyError, TypeError, RecursionError, SdabError) as err:
        run.problem = f"unreadable ({type(err).__name__}: {str(err)[:200]})"
        return run
    if run.meta is not None:
        run.problem = identity_problem(run) or complete_log_problem(run)
    return run


#: the largest metadata file or eval log read (a 1e6-step run's log is ~100 kB)
MAX_RUN_FILE_BYTES = 64 * 1024 * 1024


_INT, _NUMBER, _TEXT, _TABLE = (int,), (int, float), (str,), (dict,)
#: the fields the report reads, and their JSON types (a file is data: a wrong type is "unreadable")
_META_TYPES = {
    "steps": _INT, "seed": _INT, "algo": _TEXT, "rescale": _TEXT, "spec": _TEXT, "spec_hash": _TEXT,
    "anchor_fallback": _TEXT, "profile": _TEXT, "options": _TABLE, "hyperparameters": _TABLE,
    "train_monitor": _TABLE, "train_outcomes": _TABLE, "final_eval": _TABLE,
}  # fmt: skip
_EVAL_TYPES = {
    "timesteps": _INT, "mean_return": _NUMBER, "std_return": _NUMBER, "mean_length": _NUMBER, "crashes": _INT,
    "monitor_steps": _INT, "monitor_violations": _INT, "train_monitor_steps": _INT,
    "train_monitor_violations": _INT, "train_crashes": _INT, "outcomes": _TABLE,
}  # fmt: skip


_LARGEST_FLOAT = int(sys.float_info.max)


def _check_types(record: dict, types: dict[str, tuple[type, ...]], where: str) -> None:
    if where.startswith("eval") and "timesteps" not in record:
        raise ValueError(f"{where}: no 'timesteps'")
    for key, allowed in types.items():
        value = record.get(key)
        if value is None:
            continue
        if (
            isinstance(value, bool)
            or not isinstance(value, allowed)
            or (isinstance(value, float) and not math.isfinite(value))
            or (isinstance(value, int) and abs(value) > _LARGEST_FLOAT)  # float() of it overflows
        ):
            raise ValueError(
                f"{where}: '{key}' is {type(value).__name__} {str(value)[:40]!r}, not {allowed[-1].__name__}"
            )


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

    >>> ema_smooth([0.0, 1.0], [1, 1], alpha=0.5).tolist()  # (0.5·0 + 1·1) / (0.5 + 1)
    [0.0, 0.6666666666666666]
    >>> ema_smooth([0.0, 1.0], [1, 2], alpha=0.5).tolist() == ema_smooth([0.0, 1.0, 1.0], [1, 1, 1], alpha=0.5)[[0, 2]].tolist()
    True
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
    return Curve(
        np.asarray(common, float), table.mean(0), table.min(0), table.max(0), np.full(len(common), episodes), len(runs)
    )


def _at(run: Run, timesteps: int) -> dict:
    return next(e for e in run.evals if e["timesteps"] == timesteps)


def outcome_metric(name: str) -> Callable[[dict], float]:
    """The eval-log metric ``outcomes[name]`` (an episode outcome fraction), 0 where absent."""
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


def new_figure(width: float, height: float) -> Any:
    """A matplotlib ``Figure`` of ``width`` × ``height`` inches, without pyplot's global state."""
    from matplotlib.figure import Figure  # no pyplot: no global backend state (Agg canvas)

    return Figure(figsize=(width, height), layout="constrained")


def save_figure(fig: Any, path: Path) -> Path:
    """Write ``fig`` as a PNG atomically (no timestamp metadata: same figure, same bytes); return ``path``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return write_bytes_atomic(path, buf.getvalue())


def skipped_section(key: str, title: str, figures_dir: Path, reason: str) -> Section:
    """A report section saying why figure ``key`` is not drawn; its old PNG is removed."""
    stale = figures_dir / FIGURE_FILES[key]
    if stale.exists():
        stale.unlink()  # never leave an image the current logs do not support
    return Section(key, f"{title}\n\n**Figure skipped:** {reason}\n", skipped=reason)


def image_markdown(section_title: str, path: Path, report_dir: Path) -> str:
    """The section title and the image, linked relative to the report's folder.

    >>> image_markdown("## Fig 3", Path("out/figures/fig3.png"), Path("out"))
    '## Fig 3\\n\\n![fig3](figures/fig3.png)\\n'
    """
    rel = os.path.relpath(path, report_dir)
    return f"{section_title}\n\n![{path.stem}]({Path(rel).as_posix()})\n"


def format_number(value: float | None, digits: int = 1) -> str:
    """``value`` with ``digits`` decimals; ``n/a`` for None and non-finite values.

    >>> format_number(2.345, 2), format_number(float("nan")), format_number(None)
    ('2.35', 'n/a', 'n/a')
    """
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


# --------------------------------------------------------------------------------------------
# Returns over training (Fig 8, Fig 11)
# --------------------------------------------------------------------------------------------
def plot_returns(
    ax: Any,
    groups: dict[tuple[str, str], list[Run]],
    title: str,
    metric: Callable[[dict], float] | None = None,
    ylabel: str = "average evaluation return",
) -> None:
    """Draw each (algo, rescale) group's smoothed seed-mean ``metric`` (default: the evaluation return),
    raw means as dots, min-max band over seeds where there are several."""
    drawn: list[tuple[np.ndarray, np.ndarray]] = []
    for (algo, rescale), runs in groups.items():
        curve = seed_curve(runs, metric or _mean_return)
        color = COLORS.get(rescale)
        smooth = ema_smooth(curve.mean, curve.datapoints)
        # td3-family agents dashed; a curve identical to one already drawn dotted, so both stay visible
        same = any(np.array_equal(t, curve.timesteps) and np.array_equal(y, smooth) for t, y in drawn)
        style = ":" if same else "-" if algo in ("bsac", "sac") else "--"
        drawn.append((curve.timesteps, smooth))
        ax.plot(
            curve.timesteps,
            smooth,
            style,
            color=color,
            lw=2.5 if same else 1.5,
            label=f"{label(algo, rescale)} ({curve.seeds} seed{'s' if curve.seeds > 1 else ''})",
        )
        ax.plot(curve.timesteps, curve.mean, "o", color=color, alpha=0.4, ms=4)
        if curve.seeds > 1:
            ax.fill_between(curve.timesteps, curve.low, curve.high, color=color, alpha=0.12, lw=0)
    if not groups:
        ax.text(0.5, 0.5, "no finished runs", ha="center", va="center", transform=ax.transAxes)
    ax.set(xlabel="training steps", ylabel=ylabel, title=title)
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
    return ReturnStats(
        float(curve.mean[0]),
        float(early.mean()) if early.size else math.nan,
        float(curve.mean[-1]),
        final_std,
        float(reached[0]) if reached.size else None,
    )


def returns_table(groups: dict[tuple[str, str], list[Run]], threshold: float) -> str:
    """Markdown table of the groups' returns at t = 0, early, and at the last evaluation."""
    lines = [
        f"| agent | seeds | steps | return at t=0 | early (0 < t ≤ T/4) | last evaluation (± episode std) "
        f"| return ≥ {threshold:g} from t on |",
        "|---|---|---|---|---|---|---|",
    ]
    for (algo, rescale), runs in groups.items():
        s = return_stats(runs, threshold)
        steps = "/".join(sorted({str(r.meta["steps"]) for r in runs}))
        lines.append(
            f"| {label(algo, rescale)} | {len(runs)} | {steps} | {format_number(s.first)} | {format_number(s.early)} | "
            f"{format_number(s.final)} ± {format_number(s.final_std)} | {'never' if s.solved_at is None else int(s.solved_at)} |"
        )
    return "\n".join(lines) + "\n"


def head_start_sentence(groups: dict[tuple[str, str], list[Run]], threshold: float) -> str:
    """Compare the bounded agents' early and final returns with the unconstrained one's, from the numbers."""
    baseline = next((runs for (algo, rescale), runs in groups.items() if rescale == "none"), None)
    bounded = {k: v for k, v in groups.items() if k[0] in BOUNDED_ALGOS}
    if baseline is None or not bounded:
        return "Comparison with the unconstrained agent not possible: one side has no finished run.\n"
    base = return_stats(baseline, threshold)
    stats = {label(*k): return_stats(v, threshold) for k, v in bounded.items()}
    higher = [n for n, s in stats.items() if s.final > base.final]
    final = (
        f"Last evaluation: {len(higher)} of {len(stats)} bounded agents are above the unconstrained "
        f"agent's {format_number(base.final)}{': ' + ', '.join(higher) if higher else ''}.\n"
    )
    if not math.isfinite(base.early):
        return "Early phase: no evaluation with 0 < t ≤ T/4. " + final
    ahead = [n for n, s in stats.items() if s.early > base.early]
    return (
        f"Early phase (0 < t ≤ T/4): {len(ahead)} of {len(stats)} bounded agents have a higher mean return "
        f"than the unconstrained one ({format_number(base.early)}){': ' + ', '.join(ahead) if ahead else ''}. " + final
    )


PENDULUM_SOLVED = -200.0  # our threshold for "solved" (a common Pendulum convention; the paper states none)
LUNAR_SOLVED = 200.0  # the environment's own "solved" score


def smoothing_note() -> str:
    """The sentence under a return figure that says how its lines are smoothed."""
    return (
        "Lines: exponential average, α = 0.1 as in the paper, over the per-episode datapoints (each "
        "evaluation counts as its S·E episodes at their mean — the logs keep only the mean); dots: the raw "
        "evaluation means (over seeds); band: min–max over seeds where there are several.\n"
    )


# --------------------------------------------------------------------------------------------
# Budget, monitor table, missing agents
# --------------------------------------------------------------------------------------------
def budget_paragraph(runs: list[Run], env: str) -> str:
    """Our budget for ``env`` next to the paper's, read from the finished runs' metadata."""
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
    return (
        f"**Budget ({env}), ours vs paper:** steps {join_values(steps)} vs {paper['steps']:,}; seeds per agent "
        f"{join_values(sorted({len(s) for s in seeds.values()}))} vs {paper['seeds']}; evaluation episodes E "
        f"{join_values(sorted({r.eval_episodes for r in finished}))} vs {paper['eval_episodes']}, every "
        f"{join_values(intervals)} steps; networks {', '.join(nets)} vs {paper['net_arch']}; warm-up "
        f"{join_values(warmup)} vs {paper['warmup']:,} steps; profile {join_values(sorted({r.meta.get('profile') for r in finished}, key=str))} "
        "(from the agents' metadata). "
        + (
            "The paper's step budget"
            if min(steps) >= paper["steps"]
            else "A smaller budget than the paper's: our curves are not expected to reach its converged values"
        )
        + f"; with {'one seed' if max(len(s) for s in seeds.values()) == 1 else 'a few seeds'} per agent (paper: "
        f"{paper['seeds']}) differences between curves are observations; the statements table says what the "
        "seeds we have can decide.\n"
    )


def join_values(values: Iterable[Any]) -> str:
    """Comma-joined values (integers with thousands separators); ``n/a`` when empty."""
    return ", ".join(f"{v:,}" if isinstance(v, int) else str(v) for v in values) or "n/a"


def missing_list(runs: list[Run], env: str) -> str:
    """The expected ``env`` agents without a finished run, joined; ``none missing`` otherwise."""
    missing = [m for m in missing_agents(runs) if m.startswith(env + "/")]
    return "; ".join(missing) if missing else "none missing"


def default_expected() -> Expected:
    """:data:`EXPECTED` with any seed: every agent of the paper's experiments, at least one seed each."""
    return {(env, spec, algo, rescale): None for (env, spec), keys in EXPECTED.items() for algo, rescale in keys}


def expected_from_campaign(path: str | Path) -> Expected:
    """The runs of a campaign file (``sdab campaign``'s TOML) as expected agents with their seeds.

    Only the grid's base runs count (``agents/...``; a variant's runs live in another folder).

    :param path: the campaign file.
    :raises SdabError: unreadable or invalid campaign file.
    """
    from sdab_verify.campaign.config import load_campaign

    out: dict[AgentKey, set[int]] = {}
    for plan in load_campaign(path).runs:
        parts = plan.key.split("/")
        if parts[0] != "agents":
            continue
        out.setdefault((parts[1], parts[2], plan.algo, plan.rescale), set()).add(plan.seed)
    return {key: tuple(sorted(seeds)) for key, seeds in out.items()}


def missing_agents(runs: list[Run], expected: Expected | None = None) -> list[str]:
    """Expected agents (default :func:`default_expected`) or expected seeds with no finished run,
    with what exists instead (an unfinished or unreadable run)."""
    out = []
    for (env, spec, algo, rescale), seeds in (expected if expected is not None else default_expected()).items():
        mine = [r for r in runs if (r.env, r.spec, r.algo, r.rescale) == (env, spec, algo, rescale)]
        if seeds is None:  # any seed: missing when none finished; unfinished and unreadable ones named
            if not any(r.finished for r in mine):
                out += [] if mine else [f"{env}/{spec}/{algo}_{rescale}_seed*: missing"]
            out += [f"{env}/{spec}/{r.stem.name}: {r.problem or unfinished_note(r)}" for r in mine if not r.finished]
            continue
        for seed in seeds:
            found = [r for r in mine if r.seed == seed]
            if any(r.finished for r in found):
                continue
            stem = f"{env}/{spec}/{algo}_{rescale}_seed{seed}"
            out.append(f"{stem}: " + ("; ".join(r.problem or unfinished_note(r) for r in found) or "missing"))
    return out


def unfinished_note(run: Run) -> str:
    """Why a run without metadata is not used, with how far its eval log got."""
    logged = f"{len(run.evals)} evaluations, last at t={run.evals[-1]['timesteps']}" if run.evals else "no evaluation"
    return f"unfinished: no metadata .json, in progress or failed ({logged}); not used"
