"""Which runs count as evidence: the checks between reading a run's files and using its numbers.

A run is *used* by the report's statements only when its files describe the run their name says
(:func:`identity_problem`), its eval log is complete (every evaluation up to the last) and is the one
its metadata summarizes (:func:`complete_log_problem`), it is not a copy of another seed's model
(:func:`mark_duplicate_seeds`) and, with a campaign file, it is the grid's run
(:func:`screen_against_grid`: its budget, profile and spec version). A run that fails gets
``problem`` set ("not used: ..."): it is listed, never counted, and its seed counts as missing, so a
statement cannot hold by leaving it out.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sdab_verify.reproduction.runs import Run


def require_distinct_times(evals: list[dict]) -> None:
    """One evaluation per timestep: the trainer never logs a timestep twice, and a repeated record
    would weigh twice in every mean over the log (a final return of 50 copies of one evaluation)."""
    for before, after in zip(evals, evals[1:]):
        if before["timesteps"] == after["timesteps"]:
            raise ValueError(f"eval log has two evaluations at t={after['timesteps']}")


def identity_problem(run: Run) -> str | None:
    """The metadata must describe the run its file name says (a sac run filed as ``bsac_lin_seed4``,
    or seed 0's files copied to ``seed1``, counted as another agent or another seed)."""
    from sdab_verify.train import env_short

    if run.stem.name != f"{run.algo}_{run.rescale}_seed{run.seed}":  # seed07 beside seed7: one seed twice
        return f"not used: the file name writes seed {run.seed} as {run.stem.name.rsplit('seed', 1)[-1]!r}"
    meta = run.meta
    for key, named in (("algo", run.algo), ("rescale", run.rescale), ("seed", run.seed), ("spec", run.spec)):
        if key in meta and meta[key] != named:
            return f"not used: the metadata names {key} {meta[key]!r}, the file name {named!r}"
    env_id = meta.get("env_id")
    if isinstance(env_id, str) and env_short(env_id) != run.env:
        return f"not used: the metadata names env {env_id!r}, which does not live in folder {run.env!r}"
    return None


#: the fields of the metadata's ``final_eval`` that must equal the eval log's last record
_FINAL_FIELDS = ("timesteps", "mean_return", "std_return", "mean_length", "monitor_steps", "monitor_violations")


def complete_log_problem(run: Run) -> str | None:
    """A finished run's eval log ends with its final evaluation: ``sdab train`` evaluates at the last
    step and records that evaluation in the metadata. A log cut short (or another run's log) would
    move T and the final return to wherever it stops."""
    if not run.evals:
        return None
    last, steps = run.evals[-1], run.meta.get("steps")
    if steps is not None and last["timesteps"] != steps:
        return (
            f"not used: the eval log ends at t={last['timesteps']:,}, the metadata's run at {steps:,} steps "
            "(a truncated log, or another run's)"
        )
    gap = _schedule_gap([e["timesteps"] for e in run.evals], last["timesteps"])
    if gap is not None:
        return f"not used: the eval log has no evaluation at t={gap:,} (records removed from the middle of the log)"
    final = run.meta.get("final_eval")
    if isinstance(final, dict):
        differ = [k for k in _FINAL_FIELDS if k in final and k in last and final[k] != last[k]]
        if differ:
            return (
                f"not used: the eval log's last record differs from the metadata's final evaluation in "
                f"{', '.join(differ)} (an edited or foreign log)"
            )
    return None


def _schedule_gap(times: list[int], end: int) -> int | None:
    """The first multiple of the evaluation period missing from ``times`` (None: complete).

    ``sdab train`` evaluates at t = 0, at every multiple of ``eval_every`` and at T; the period is the
    first positive timestep (unless that is T). A resumed run re-evaluates what its checkpoint lost,
    so a gap is a log with records taken out (a collapse cut from between two good evaluations)."""
    positive = [t for t in times if t > 0]
    if not positive or positive[0] == end:
        return None
    period, present = positive[0], set(times)
    return next((t for t in range(period, end, period) if t not in present), None)


def mark_duplicate_seeds(runs: list[Run]) -> None:
    """Mark the later of two seeds of one agent that are copies of one run: the same model file,
    byte for byte (seed 0's files copied to ``seed1``, its metadata's seed edited). A copy is one piece of evidence, not two (a third "seed" let a no-difference claim
    hold on two runs). Runs without a model file cannot be told from a copy by their logs alone
    (synthetic logs; a documented limit) and are kept."""
    seen: dict[tuple, Run] = {}
    for run in runs:
        if not run.finished:
            continue
        digest = _model_digest(run)
        if digest is None:
            continue
        first = seen.setdefault((run.env, run.spec, run.algo, run.rescale, digest), run)
        if first is not run:
            run.problem = f"not used: the same model file as seed {first.seed}: a copy, not an independent seed"


#: the largest model file hashed for the copy check (the paper's [400, 300] agents are ~2 MB)
MAX_MODEL_BYTES = 256 * 1024 * 1024


def _model_digest(run: Run) -> str | None:
    """SHA-256 of the run's ``.zip`` (a regular file up to :data:`MAX_MODEL_BYTES`), else None."""
    import hashlib
    import stat

    path = run.stem.with_suffix(".zip")
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode) or info.st_size > MAX_MODEL_BYTES:
            return None
        with path.open("rb") as handle:
            return hashlib.file_digest(handle, "sha256").hexdigest()
    except OSError:
        return None


def screen_against_grid(runs: list[Run], path: str | Path) -> int:
    """Keep only the grid's runs as the grid's: a finished run the campaign file names (env, spec,
    algo, rescale, seed) but trained with another step budget, profile or spec version is another
    experiment -- it gets a ``problem`` (not used; its seed counts as missing). Returns how many
    discovered runs the grid names and accepts (finished or not): 0 means the folder is not this
    grid's.

    :param runs: from :func:`discover_runs` (changed in place).
    :param path: the campaign file.
    :raises SdabError: unreadable or invalid campaign file.
    """
    from sdab_verify.campaign.config import load_campaign

    plans: dict[tuple, list[Any]] = {}
    for plan in load_campaign(path).runs:
        env, spec = plan.key.split("/")[-3:-1]
        plans.setdefault((env, spec, plan.algo, plan.rescale, plan.seed), []).append(plan)
    accepted = 0
    for run in runs:
        named = plans.get((run.env, run.spec, run.algo, run.rescale, run.seed))
        if not named:
            continue
        differ = _grid_difference(run, named) if run.finished else None
        if differ:
            run.problem = f"not used: not this grid's run ({differ})"
        elif run.problem is None:
            accepted += 1
    return accepted


def _grid_difference(run: Run, plans: list[Any]) -> str | None:
    """None when some plan (a base run or a variant of it) has the run's budget, profile and spec
    version, else the differences from the first plan."""

    def differences(plan: Any) -> list[str]:
        meta, out = run.meta, []
        if meta.get("steps") != plan.steps:
            out.append(f"trained {meta.get('steps')} steps, the grid's budget is {plan.steps}")
        if "profile" in meta and meta["profile"] != plan.profile:
            out.append(f"profile {meta['profile']!r}, the grid's {plan.profile!r}")
        if meta.get("spec_hash") != plan.spec_hash:
            out.append(f"spec hash {str(meta.get('spec_hash'))[:12]}, the grid's {plan.spec_hash[:12]}")
        return out

    found = [differences(plan) for plan in plans]
    return None if any(not d for d in found) else "; ".join(found[0])
