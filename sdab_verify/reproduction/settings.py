"""The report's account of what was run: seeds per agent against the grid, the settings where we differ
from the paper's reference implementation (issue 18 §3), and the replay-buffer cap.

Everything is read from the agents' metadata (``options``, ``hyperparameters``) and eval logs; a run
whose metadata predates the ``options`` record was trained by a trainer that had none of them (no
reward normalization, evaluation with ``predict(deterministic=True)``, bsac/btd3 + clip refused), which
the table says.
"""

from __future__ import annotations

from collections.abc import Callable

from sdab_verify.reproduction.runs import Expected, Run, label, unfinished_note


def _kind(run: Run) -> tuple[str, str, str, str]:
    return (run.env, run.spec, run.algo, run.rescale)


def runs_table(runs: list[Run], expected: Expected, grid: str | None) -> str:
    """Per agent: finished seeds, expected seeds (the grid's, when given), unfinished and missing ones."""
    keys = list(expected) + sorted({_kind(r) for r in runs} - set(expected))
    source = f"the grid `{grid}`" if grid else "the paper's agents (any seed)"
    lines = [
        "## Runs: seeds per agent\n",
        f"Expected: {source}. A run is finished when its metadata exists; unfinished runs (in progress, or "
        "failed) are listed and not used. Curves with ≥ 2 seeds are drawn with a min–max band over seeds.\n",
        "| env / spec | agent | finished seeds | expected seeds | unfinished or unreadable | missing seeds |",
        "|---|---|---|---|---|---|",
    ]
    for key in keys:
        env, spec, algo, rescale = key
        mine = [r for r in runs if _kind(r) == key]
        done = sorted(r.seed for r in mine if r.finished)
        seeds = expected.get(key)
        pending = [f"seed {r.seed}: {r.problem or unfinished_note(r).split(';')[0]}" for r in mine if not r.finished]
        if seeds is None:
            wanted, gone = (
                ("any (≥ 1)" if key in expected else "not expected"),
                ("all" if not done and key in expected else "–"),
            )
        else:
            wanted = ", ".join(map(str, seeds))
            gone = ", ".join(str(s) for s in seeds if s not in done) or "–"
        lines.append(
            f"| {env} / {spec} | {label(algo, rescale)} | {', '.join(map(str, done)) or '–'} "
            f"({len(done)}) | {wanted} | {'; '.join(pending) or '–'} | {gone} |"
        )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Reference-implementation differences (issue 18 §3)
# --------------------------------------------------------------------------------------------
def _norm_reward(run: Run) -> str:
    options = run.meta.get("options")
    if options is None:
        return "off (not recorded: trainer before the option)"
    return "on (VecNormalize)" if options.get("norm_reward") else "off"


def _updates(run: Run) -> str:
    hp = run.meta.get("hyperparameters", {})
    freq, steps = hp.get("train_freq", 1), hp.get("gradient_steps", 1)
    if isinstance(freq, list) and freq[1:] == ["episode"]:
        return f"per episode (train_freq=({freq[0]}, episode), gradient_steps={steps})"
    return f"per step (train_freq={freq}, gradient_steps={steps})"


def _eval_action(run: Run) -> str:
    recorded = {e.get("eval_action") for e in run.evals} - {None}
    option = (run.meta.get("options") or {}).get("eval_action")
    values = recorded | ({option} if option else set())
    if not values:
        return "mode (not recorded: trainer before the option, predict(deterministic=True))"
    return "/".join(sorted(values))


def _clip_baseline(run: Run) -> str:
    if run.rescale != "clip":
        return "–"
    return f"{run.algo} + clip" + (" (the reference's)" if run.bounded else " (ours)")


SETTINGS: dict[str, Callable[[Run], str]] = {
    "reward normalization": _norm_reward,
    "updates": _updates,
    "evaluation action": _eval_action,
    "clip baseline": _clip_baseline,
}


def reference_section(runs: list[Run]) -> str:
    """Per curve (agent over its seeds): the setting of each reference-implementation difference."""
    finished = [r for r in runs if r.finished]
    kinds = list(dict.fromkeys(_kind(r) for r in finished))
    lines = [
        "## Where we differ from the paper's reference implementation, per curve\n",
        "The reference code trains with `VecNormalize(norm_reward=True)`, updates SAC once per episode "
        '(`train_freq=(1, "episode")`, `gradient_steps=-1`), evaluates bsac with the truncated normal\'s mean '
        "(the paper says the mode) and builds its clip baseline as bsac + clip; ours defaults to no reward "
        "normalization, per-step updates, the mode (what the agent deploys) and sac + clip, each available as a "
        "`sdab train` option. Read from each run's metadata (`options`, `hyperparameters`) and eval log; "
        "several values in a cell: the seeds differ.\n",
        "| env / spec | agent | seeds | " + " | ".join(SETTINGS) + " |",
        "|---|---|---|" + "---|" * len(SETTINGS),
    ]
    for key in kinds:
        mine = [r for r in finished if _kind(r) == key]
        cells = [" / ".join(dict.fromkeys(read(r) for r in mine)) for read in SETTINGS.values()]
        lines.append(f"| {key[0]} / {key[1]} | {label(key[2], key[3])} | {len(mine)} | " + " | ".join(cells) + " |")
    if not kinds:
        lines.append("| – | no finished run | – |" + " – |" * len(SETTINGS))
    clip = any(r.rescale == "clip" for r in finished)
    lines.append(
        "" if clip else "\nNo clip baseline among these runs (neither bsac + clip nor sac + clip was trained)."
    )
    return "\n".join(lines) + "\n"


def buffer_note(runs: list[Run], paper_buffers: dict[str, int]) -> str:
    """The replay buffer is capped at the step count (``sdab train``): say when that equals the paper's."""
    notes = []
    for env, paper in paper_buffers.items():
        mine = [r for r in runs if r.finished and r.env == env and "buffer_size" in r.meta.get("hyperparameters", {})]
        sizes = {int(r.meta.get("hyperparameters", {}).get("buffer_size", 0)) for r in mine}
        steps = {int(r.meta.get("steps", 0)) for r in mine}
        if not mine:
            continue
        if all(b >= s for b in sizes for s in steps) and paper >= max(steps):
            notes.append(
                f"{env}: buffer {'/'.join(f'{b:,}' for b in sorted(sizes))} ≥ the {'/'.join(f'{s:,}' for s in sorted(steps))} "
                f"training steps, so it holds every transition and nothing is ever evicted: the same as the "
                f"paper's {paper:,} for runs of this length"
            )
        else:
            notes.append(
                f"{env}: buffer {'/'.join(f'{b:,}' for b in sorted(sizes))} for {'/'.join(f'{s:,}' for s in sorted(steps))} "
                f"training steps against the paper's {paper:,}: the two differ in which transitions are evicted"
            )
    if not notes:
        return ""
    return (
        "Replay buffer: `sdab train` caps it at the step count (a buffer larger than the run is never filled). "
        + "; ".join(notes)
        + ".\n"
    )
