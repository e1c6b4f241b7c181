"""The stage API: what every stage of a campaign sees (:class:`Context`) and implements (:class:`Stage`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from sdab_verify.certify.config import Budget, Config
from sdab_verify.certify.progress import Progress

__all__ = ["Context", "Stage", "Submit"]


@dataclass
class Context:
    """What every stage sees: the config, the budget, the output folder, the progress reporter."""

    cfg: Config
    budget: Budget
    out: Path
    progress: Progress
    skipped: list[dict] = field(default_factory=list)
    cpu_seconds: dict[str, float] = field(default_factory=dict)
    #: one row per finished task: stage, label, worker pid, start/end (s since the campaign start), CPU s
    schedule: list[dict] = field(default_factory=list)


Submit = list[tuple[Callable[[dict], dict], dict]]


class Stage:
    """One stage: tasks to submit, results to take in, entries to report (in a deterministic order)."""

    name = "stage"
    unit = "tasks"
    #: with workers, stages submit their first tasks in this order (long, fixed tasks first)
    submit_order = 5

    def start(self, ctx: Context) -> Submit:
        """Initial tasks (``(fn, task)``; ``fn`` a module-level function run by the backend)."""
        return []

    def run_here(self, ctx: Context) -> None:
        """Work done in the campaign process while the submitted tasks run."""

    def total(self, ctx: Context) -> float:
        """Expected units of work (for the ETA)."""
        return 0.0

    def on_result(self, ctx: Context, task: dict, result: dict) -> tuple[float, Submit]:
        """Take in a task's result; return (units done, follow-up tasks)."""
        return 1.0, []

    def entries(self, ctx: Context) -> list[dict]:
        """The check entries, once every task is back."""
        return []

    def summary(self, entries: list[dict]) -> str:
        ok = sum(e["passed"] for e in entries if e["required"])
        info = sum(not e["required"] for e in entries)
        return f"{len(entries)} checks, {ok} of {len(entries) - info} required passed, {info} informational"
