"""The stage API: what every stage of a campaign sees (:class:`Context`) and implements (:class:`Stage`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from sdab_verify.certify.config import Budget, Config
from sdab_verify.certify.progress import Progress
from sdab_verify.errors import SdabError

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
    #: spec name -> (``Spec.built_hash``, the first place that built it): one spec everywhere
    built: dict[str, tuple[str, str]] = field(default_factory=dict)

    def record_built(self, built: dict[str, str] | None, place: str) -> None:
        """Note the specs a task (or the campaign process) built; the same name built differently
        in two places (a spec module reading random, the time or a file) is refused: what was
        checked would not be what ran.

        :param built: ``{spec name: Spec.built_hash}``.
        :param place: where (a task's label, or ``campaign``).
        :raises SdabError: one line naming the spec and both places (exit code 2).
        """
        for name, digest in sorted((built or {}).items()):
            first = self.built.setdefault(name, (digest, place))
            if first[0] != digest:
                raise SdabError(
                    f"spec '{name}' was built differently in two places ({first[1]}: {first[0][:12]}..., "
                    f"{place}: {digest[:12]}...): its module must be pure (no random, time or changing "
                    f"files), else what is checked is not what runs",
                    exit_code=2,
                )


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
