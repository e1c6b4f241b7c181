"""Progress of a campaign's stages on stderr: a live line with an ETA on a terminal, one line per stage in logs.

On a terminal (``stream.isatty()``) one status line is redrawn at most every half second, e.g.
``certify 41s | prove done | check 9/16 | fuzz 31% (12/40 shards) | audit 2/27 | ETA 1m05s``.
Elsewhere (CI logs) each stage writes exactly one line when it finishes, with what it found and
how long it took. ``quiet`` writes nothing.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

__all__ = ["Progress"]


class _Stage:
    def __init__(self, name: str, total: float, unit: str) -> None:
        self.name, self.total, self.unit = name, max(float(total), 0.0), unit
        self.done_units, self.count, self.count_total = 0.0, 0, 0
        self.started, self.finished = time.perf_counter(), None  # type: ignore[var-annotated]

    def fraction(self) -> float:
        if self.finished is not None:
            return 1.0
        return min(1.0, self.done_units / self.total) if self.total else 0.0

    def eta(self) -> float | None:
        f = self.fraction()
        if self.finished is not None or f <= 0.02:
            return None
        return (time.perf_counter() - self.started) * (1 - f) / f


class Progress:
    """Stage progress reporter.

    :param quiet: write nothing.
    :param stream: where to write (default stderr).
    :param label: the command named at the start of every line (``sdab audit`` uses it too).
    """

    def __init__(self, quiet: bool = False, stream: TextIO | None = None, label: str = "certify") -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.live = not quiet and _isatty(self.stream)
        self.t0 = time.perf_counter()
        self.stages: dict[str, _Stage] = {}
        self._drawn = 0.0

    def start(self, name: str, total: float = 0.0, unit: str = "") -> None:
        """A stage begins; ``total`` units of work are expected (for the ETA)."""
        self.stages[name] = _Stage(name, total, unit)
        self._draw()

    def advance(self, name: str, units: float = 1.0, count: int | None = None, count_total: int | None = None) -> None:
        """``units`` more of the stage's work are done (and ``count`` of ``count_total`` tasks)."""
        stage = self.stages.get(name)
        if stage is None:
            return
        stage.done_units += units
        if count is not None:
            stage.count = count
        if count_total is not None:
            stage.count_total = count_total
        self._draw()

    def finish(self, name: str, summary: str) -> None:
        """The stage is done: one line with its summary and duration."""
        stage = self.stages.get(name)
        seconds = time.perf_counter() - stage.started if stage else 0.0
        if stage:
            stage.finished = time.perf_counter()
        if self.quiet:
            return
        self._clear()
        self.stream.write(f"[{self.label} {time.perf_counter() - self.t0:6.1f}s] {name}: {summary} ({seconds:.1f} s)\n")
        self.stream.flush()
        self._draw(force=True)

    def note(self, text: str) -> None:
        """A line that is not a stage (the campaign's start, a warning)."""
        if self.quiet:
            return
        self._clear()
        self.stream.write(f"[{self.label} {time.perf_counter() - self.t0:6.1f}s] {text}\n")
        self.stream.flush()

    def close(self) -> None:
        """Remove the live line."""
        self._clear()

    # -- the live line ------------------------------------------------------------------------------
    def status(self) -> str:
        """The live line's text."""
        parts = [f"{self.label} {time.perf_counter() - self.t0:.0f}s"]
        etas = []
        for s in self.stages.values():
            if s.finished is not None:
                parts.append(f"{s.name} done")
                continue
            text = f"{s.name} {100 * s.fraction():.0f}%"
            if s.count_total:
                text += f" ({s.count}/{s.count_total} {s.unit})"
            parts.append(text)
            if (eta := s.eta()) is not None:
                etas.append(eta)
        if etas:
            parts.append(f"ETA {_duration(max(etas))}")
        return " | ".join(parts)

    def _draw(self, force: bool = False) -> None:
        if not self.live:
            return
        now = time.perf_counter()
        if not force and now - self._drawn < 0.5:
            return
        self._drawn = now
        width = 160
        self.stream.write("\r\x1b[K" + self.status()[:width])
        self.stream.flush()

    def _clear(self) -> None:
        if self.live:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"
