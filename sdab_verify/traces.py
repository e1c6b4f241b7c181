"""Rerun traces of bounded (or monitored) rollouts: write, read back, inspect (``sdab inspect``).

One format for every producer (``sdab audit``, the certification fuzzer's counterexamples):

* timelines ``step`` (global, over all episodes), ``episode`` and ``episode_step``;
* ``/obs/<name>`` -- one scalar series per observation component;
* ``/action/<j>/a``, ``/action/<j>/low``, ``/action/<j>/high`` -- executed action and its bounds
  a_L, a_U per action dimension; ``/action/<j>/violation`` -- a red point where a leaves them;
* ``/action_norm/<j>`` -- the normalized action ã (when the producer knows it);
* ``/violations`` -- one ERROR text-log event per violating step, carrying the state, the violating
  dims, values, bounds and margins (``max(a_L - a, a - a_U)``, > 0 = outside by that much: the
  monitor's convention, :data:`sdab_verify.vocab.MARGIN`);
* ``/episodes`` -- episode starts and ends (return, length, crash);
* ``/frames`` -- environment frames (JPEG) when given;
* ``/meta`` (static) -- names, dims and the producer's metadata (JSON).

A blueprint ships with the file, so the viewer opens on the action-vs-bounds plots per dim, the
violation list and the frames. Step data is buffered and sent column-wise (``send_columns``) --
cheap enough to log every step of an audit. :meth:`TraceWriter.close` is atomic: the data goes
to a temporary file that replaces ``path`` only when complete.

Schema versions (``/meta:schema_version``): 1 stored margins with the opposite sign
(``min(a - a_L, a_U - a)``, NaN for a NaN action); :func:`read_trace` converts them, so every
:class:`Violation` read back uses the one convention.

Module length (~640 lines): the writer, its blueprint and ``sdab inspect`` share the format's
names; the reader is :mod:`sdab_verify.trace_reader`.

This module owns the format and writes it (and runs ``sdab inspect``); reading back is
:mod:`sdab_verify.trace_reader`, whose names are re-exported here. It stays ~630 lines because the
writer's buffering, blueprint and atomic close are one :class:`TraceWriter`.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.errors import SdabError
from sdab_verify.vocab import dumps

if TYPE_CHECKING:
    from sdab_verify.trace_reader import Trace

#: the reader lives in :mod:`sdab_verify.trace_reader` (it imports this module's schema); its
#: public names stay importable from here, resolved on first use
_READER_NAMES = ("Trace", "read_trace", "read_blueprint_views")


def __getattr__(name: str) -> Any:
    if name in _READER_NAMES:
        from sdab_verify import trace_reader

        return getattr(trace_reader, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: 2: margins max(a_L - a, a - a_U) (> 0 outside); 1: min(a - a_L, a_U - a) (< 0 outside)
SCHEMA_VERSION = 2
TIMELINES = ("step", "episode", "episode_step")


class TraceError(SdabError):
    """A trace file is missing, corrupt or not an sdab-verify trace (exit code 2)."""


@dataclasses.dataclass(frozen=True)
class Violation:
    """One step at which the executed action left its bounds (in at least one dim).

    :param t: the global step index (the ``step`` timeline).
    :param dims: the violating action dims.
    :param margins: margins ``max(a_L - a, a - a_U)`` of those dims (> 0: by how much a is outside;
        ``inf`` for a NaN or infinite a), as in :func:`sdab_verify.vocab.margin`.
    :param obs: the state the action was taken in.
    """

    t: int
    episode: int
    step: int
    dims: tuple[int, ...]
    values: tuple[float, ...]
    lows: tuple[float, ...]
    highs: tuple[float, ...]
    margins: tuple[float, ...]
    obs: tuple[float, ...]

    @property
    def worst_margin(self) -> float:
        """The largest margin: by how much the action is outside its bounds (> 0; NaN a: inf)."""
        return float(np.max(np.where(np.isnan(self.margins), np.inf, self.margins)))


def margins(action: Any, low: Any, high: Any) -> np.ndarray:
    """:func:`sdab_verify.vocab.margin` per element, vectorized, in float64 (exact for float32 a).

    ``max(low - a, a - high)``: > 0 = outside by that much, <= 0 inside (0: on a bound); ``inf``
    where anything is NaN, the action is infinite, or the bounds are ``(-inf, inf)``.

    >>> margins([1.0, -2.5, float("nan")], [-1.0, -2.0, -1.0], [1.0, 2.0, 1.0]).tolist()
    [0.0, 0.5, inf]
    """
    a = np.asarray(action, dtype=np.float64)
    with np.errstate(invalid="ignore"):  # inf - inf is NaN: counted as a violation below
        below, above = np.asarray(low, dtype=np.float64) - a, a - np.asarray(high, dtype=np.float64)
        worst = np.maximum(below, above)  # NaN propagates
    return np.where(np.isfinite(worst), worst, np.inf)


def violated_dims(m: np.ndarray) -> np.ndarray:
    """Indices of dims whose margin is > 0 or NaN (a NaN margin is never inside its bounds)."""
    return np.flatnonzero(~(m <= 0.0))


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------
class TraceWriter:
    """Write an .rrd trace of rollouts (atomically, on :meth:`close`).

    :param path: the ``.rrd`` file to (re)place.
    :param obs_names: one name per observation component.
    :param act_dim: number of action dimensions.
    :param application_id: Rerun application id (the viewer groups recordings by it).
    :param action_names: one name per action dim (default ``a0, a1, ...``).
    :param metadata: JSON-serializable producer info (agent, env, spec, hashes, ...), stored static.
    :param frames: whether env frames will be logged (adds the frames view to the blueprint).
    :param jpeg_quality: frames are JPEG-compressed at this quality; None keeps raw pixels.
    :param flush_every: buffered steps sent to the stream in one batch.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        obs_names: list[str] | tuple[str, ...],
        act_dim: int,
        *,
        application_id: str = "sdab_verify",
        action_names: list[str] | tuple[str, ...] | None = None,
        metadata: dict[str, Any] | None = None,
        frames: bool = False,
        jpeg_quality: int | None = 80,
        flush_every: int = 4096,
    ) -> None:
        import rerun as rr

        self._rr = rr
        self.path = Path(path)
        self.obs_names = tuple(str(n) for n in obs_names)
        self.act_dim = int(act_dim)
        self.action_names = tuple(action_names) if action_names is not None else tuple(f"a{j}" for j in range(act_dim))
        if len(self.action_names) != self.act_dim:
            raise ValueError(f"{len(self.action_names)} action names for act_dim={act_dim}")
        self.obs_paths = _entity_names(self.obs_names)
        self.jpeg_quality = jpeg_quality
        self.flush_every = int(flush_every)
        self.violations: list[Violation] = []
        self.steps_logged = 0
        self._buffer: list[tuple] = []
        self._violation_ts: set[int] = set()
        self._pending_violations: list[Violation] = []
        self._episode: int | None = None
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=".tmp")
        os.close(fd)
        self._tmp = Path(tmp)
        self._rec = None
        try:
            self._rec = rr.RecordingStream(application_id, recording_id=str(uuid.uuid4()))
            if not rr.is_enabled(self._rec):
                raise TraceError(
                    "Rerun logging is disabled (environment variable RERUN=off?); unset it to write traces"
                )
            self._rec.save(self._tmp, default_blueprint=self.blueprint(frames))
            self._log_static(metadata or {})
        except BaseException:
            self.abort()
            raise

    # -- public API --------------------------------------------------------------------------
    def log_step(
        self,
        episode: int,
        step: int,
        obs: Any,
        action: Any,
        low: Any,
        high: Any,
        action_norm: Any = None,
        frame: Any = None,
        check: bool = True,
    ) -> Violation | None:
        """Log one executed step; returns (and logs) its violation, if any.

        :param episode: episode index; a new value marks an episode start.
        :param step: step index within the episode.
        :param obs: the observation the action was taken in, shape (obs_dim,).
        :param action: the executed action a (as the environment received it), shape (act_dim,).
        :param low: a_L for this state, shape (act_dim,).
        :param high: a_U for this state, shape (act_dim,).
        :param action_norm: the policy's normalized action ã, if known.
        :param frame: an RGB(A) uint8 image of the environment, if frames are logged.
        :param check: log a violation event when a leaves [a_L, a_U] (set False to call
            :meth:`log_violation` yourself, e.g. from an independent monitor).
        """
        self._require_open()
        t = self.steps_logged
        obs_v, act_v = self._vector(obs, len(self.obs_names), "obs"), self._vector(action, self.act_dim, "action")
        low_v, high_v = self._vector(low, self.act_dim, "low"), self._vector(high, self.act_dim, "high")
        norm_v = None if action_norm is None else self._vector(action_norm, self.act_dim, "action_norm")
        if episode != self._episode:
            self._mark_episode_start(int(episode), t, int(step))
        self._buffer.append((t, int(episode), int(step), obs_v, act_v, low_v, high_v, norm_v))
        self.steps_logged += 1
        if frame is not None:
            self._log_frame(t, int(episode), int(step), frame)
        violation = self._check(t, int(episode), int(step), obs_v, act_v, low_v, high_v) if check else None
        if len(self._buffer) >= self.flush_every:
            self._flush_steps()
        return violation

    def log_violation(
        self, episode: int, step: int, obs: Any, action: Any, low: Any, high: Any, *, t: int | None = None
    ) -> Violation | None:
        """Log a violation event for the dims where ``action`` leaves ``[low, high]`` (margins > 0).

        :param t: the global step (default: the last step logged with :meth:`log_step`).
        :returns: the violation, or None when every dim is inside its bounds.
        """
        self._require_open()
        t = self.steps_logged - 1 if t is None else int(t)
        if t < 0:
            raise ValueError("log_violation needs a logged step (call log_step first or pass t)")
        act_v, low_v, high_v = (np.asarray(x, dtype=np.float64).reshape(-1) for x in (action, low, high))
        obs_v = np.asarray(obs, dtype=np.float64).reshape(-1)
        return self._check(t, int(episode), int(step), obs_v, act_v, low_v, high_v)

    def _check(
        self,
        t: int,
        episode: int,
        step: int,
        obs_v: np.ndarray,
        act_v: np.ndarray,
        low_v: np.ndarray,
        high_v: np.ndarray,
    ) -> Violation | None:
        m = margins(act_v, low_v, high_v)
        if (m <= 0.0).all():
            return None
        dims = violated_dims(m)
        if t in self._violation_ts:
            raise ValueError(f"a violation is already logged at step {t}")
        self._violation_ts.add(t)
        violation = Violation(
            t=t,
            episode=episode,
            step=step,
            dims=tuple(int(d) for d in dims),
            values=tuple(act_v[dims].tolist()),
            lows=tuple(low_v[dims].tolist()),
            highs=tuple(high_v[dims].tolist()),
            margins=tuple(m[dims].tolist()),
            obs=tuple(obs_v.tolist()),
        )
        self.violations.append(violation)
        self._log_violation_event(violation)
        return violation

    def log_episode_end(
        self,
        episode: int,
        *,
        episode_return: float | None = None,
        length: int | None = None,
        crashed: bool = False,
        note: str = "",
    ) -> None:
        """Mark the end of ``episode`` (at the last logged step) with its return, length and crash flag."""
        self._require_open()
        rr = self._rr
        t = max(self.steps_logged - 1, 0)
        self._set_time(t, int(episode), int(length - 1) if length else 0)
        text = f"episode {episode} ended: return={_fmt(episode_return)} length={length} crashed={crashed}"
        self._rec.log(
            "episodes/end",
            rr.TextLog(
                text + (f" ({note})" if note else ""), level=rr.TextLogLevel.WARN if crashed else rr.TextLogLevel.INFO
            ),
            rr.AnyValues(
                event="end",
                episode_index=int(episode),
                episode_return=float(np.nan if episode_return is None else episode_return),
                length=int(-1 if length is None else length),
                crashed=bool(crashed),
            ),
            strict=True,
        )

    def close(self) -> Path:
        """Flush everything and atomically move the finished file to ``path``."""
        if self._closed:
            return self.path
        try:
            self._flush_steps()
            self._flush_violations()
            self._rec.flush()
            self._rec.disconnect()
            os.chmod(self._tmp, 0o666 & ~_umask())  # mkstemp creates 0600; a trace is a normal file
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Drop the trace: nothing is written to ``path``."""
        self._closed = True
        try:
            if self._rec is not None:
                self._rec.disconnect()
        except Exception:  # noqa: BLE001 - best effort while failing already
            pass
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # -- blueprint ---------------------------------------------------------------------------
    def blueprint(self, frames: bool = False) -> Any:
        """Action-vs-bounds plot per dim | violations list, frames, observations, ã, episodes."""
        import rerun.blueprint as rrb

        plots = [
            rrb.TimeSeriesView(origin=f"/action/{j}", name=f"{name}: a vs [a_L, a_U]")
            for j, name in enumerate(self.action_names)
        ]
        side: list[Any] = [rrb.TextLogView(origin="/violations", name="violations")]
        if frames:
            side.append(rrb.Spatial2DView(origin="/frames", name="frames"))
        side.append(
            rrb.Tabs(
                rrb.TimeSeriesView(origin="/obs", name="observations"),
                rrb.TimeSeriesView(origin="/action_norm", name="normalized action ã"),
                rrb.TextLogView(origin="/episodes", name="episodes"),
            )
        )
        return rrb.Blueprint(
            rrb.Horizontal(rrb.Vertical(*plots), rrb.Vertical(*side), column_shares=[3, 2]), collapse_panels=False
        )

    # -- internals ---------------------------------------------------------------------------
    def _require_open(self) -> None:
        if self._closed:
            raise ValueError("trace writer is closed")

    @staticmethod
    def _vector(x: Any, size: int, what: str) -> np.ndarray:
        v = np.asarray(x, dtype=np.float64).reshape(-1)
        if v.size != size:
            raise ValueError(f"{what} has {v.size} entries, expected {size}")
        return v

    def _set_time(self, t: int, episode: int, step: int) -> None:
        self._rec.set_time("step", sequence=t)
        self._rec.set_time("episode", sequence=episode)
        self._rec.set_time("episode_step", sequence=step)

    def _log_static(self, metadata: dict[str, Any]) -> None:
        rr = self._rr
        self._rec.log(
            "meta",
            rr.AnyValues(
                schema_version=SCHEMA_VERSION,
                obs_names=list(self.obs_names),
                obs_paths=list(self.obs_paths),
                action_names=list(self.action_names),
                act_dim=self.act_dim,
                metadata_json=dumps(metadata, sort_keys=True, default=str),  # strict: no NaN/Infinity literals
            ),
            static=True,
            strict=True,
        )
        for j, name in enumerate(self.action_names):
            base = f"action/{j}"
            self._rec.log(
                f"{base}/a",
                rr.SeriesLines(colors=[[31, 119, 180]], names=[f"{name} (executed)"], widths=[2.0]),
                static=True,
            )
            self._rec.log(f"{base}/low", rr.SeriesLines(colors=[[214, 39, 40]], names=["a_L"]), static=True)
            self._rec.log(f"{base}/high", rr.SeriesLines(colors=[[214, 39, 40]], names=["a_U"]), static=True)
            self._rec.log(
                f"{base}/violation",
                rr.SeriesPoints(colors=[[255, 0, 0]], names=["violation"], markers=["cross"], marker_sizes=[6.0]),
                static=True,
            )
            self._rec.log(f"action_norm/{j}", rr.SeriesLines(names=[f"ã {name}"]), static=True)

    def _mark_episode_start(self, episode: int, t: int, step: int) -> None:
        rr = self._rr
        self._episode = episode
        self._set_time(t, episode, step)
        self._rec.log(
            "episodes/start",
            rr.TextLog(f"episode {episode} starts", level=rr.TextLogLevel.INFO),
            rr.AnyValues(event="start", episode_index=episode),
            strict=True,
        )

    def _log_frame(self, t: int, episode: int, step: int, frame: Any) -> None:
        rr = self._rr
        image = np.asarray(frame)
        if image.dtype != np.uint8 or image.ndim not in (2, 3):
            raise ValueError("frames must be uint8 images (H, W) or (H, W, 3|4)")
        if image.ndim == 3 and image.shape[2] == 4:
            image = image[:, :, :3]
        archetype = rr.Image(image)
        if self.jpeg_quality is not None:
            archetype = archetype.compress(jpeg_quality=self.jpeg_quality)
        self._set_time(t, episode, step)
        self._rec.log("frames", archetype, strict=True)

    def _log_violation_event(self, v: Violation) -> None:
        """Buffered like the steps: one ``rr.log`` per event costs ~0.5 ms, a column batch far less."""
        self._pending_violations.append(v)
        if len(self._pending_violations) >= self.flush_every:
            self._flush_violations()

    def _violation_text(self, v: Violation) -> str:
        parts = [
            f"{self.action_names[d]}={_fmt(x)} outside [{_fmt(lo)}, {_fmt(hi)}] (margin {_fmt(m)})"
            for d, x, lo, hi, m in zip(v.dims, v.values, v.lows, v.highs, v.margins)
        ]
        state = ", ".join(f"{n}={_fmt(x)}" for n, x in zip(self.obs_names, v.obs))
        return f"episode {v.episode} step {v.step}: " + "; ".join(parts) + f" | state: {state}"

    def _flush_violations(self) -> None:
        """One ERROR text-log event per violating step on /violations, plus red markers per dim."""
        pending, self._pending_violations = self._pending_violations, []
        if not pending:
            return
        rr = self._rr
        indexes = self._time_columns([v.t for v in pending], [v.episode for v in pending], [v.step for v in pending])
        columns = list(
            rr.TextLog.columns(text=[self._violation_text(v) for v in pending], level=["ERROR"] * len(pending))
        )
        columns += list(
            rr.AnyValues.columns(
                episode_index=np.array([v.episode for v in pending]), episode_step=np.array([v.step for v in pending])
            )
        )
        for name in ("dims", "values", "lows", "highs", "margins", "obs"):
            rows = [getattr(v, name) for v in pending]
            flat = np.concatenate([np.asarray(r, dtype=np.int64 if name == "dims" else np.float64) for r in rows])
            columns.append(rr.AnyBatchValue.column(name, flat).partition([len(r) for r in rows]))
        self._rec.send_columns("violations", indexes=indexes, columns=columns, strict=True)
        for d in range(self.act_dim):
            marks = [(v, v.values[v.dims.index(d)]) for v in pending if d in v.dims]
            marks = [(v, x) for v, x in marks if np.isfinite(x)]
            if marks:
                self._send_series(
                    f"action/{d}/violation",
                    self._time_columns(
                        [v.t for v, _ in marks], [v.episode for v, _ in marks], [v.step for v, _ in marks]
                    ),
                    np.array([x for _, x in marks]),
                )

    def _time_columns(self, t: Any, episode: Any, step: Any) -> list:
        rr = self._rr
        return [
            rr.TimeColumn(name, sequence=np.asarray(values, dtype=np.int64))
            for name, values in zip(TIMELINES, (t, episode, step))
        ]

    def _flush_steps(self) -> None:
        if not self._buffer:
            return
        t, episode, step, obs, act, low, high, norm = zip(*self._buffer)
        self._buffer = []
        indexes = self._time_columns(t, episode, step)
        obs_m, act_m, low_m, high_m = (np.stack(x) for x in (obs, act, low, high))
        for i, path in enumerate(self.obs_paths):
            self._send_series(f"obs/{path}", indexes, obs_m[:, i])
        for j in range(self.act_dim):
            for leaf, matrix in (("a", act_m), ("low", low_m), ("high", high_m)):
                self._send_series(f"action/{j}/{leaf}", indexes, matrix[:, j])
        known = [k for k, v in enumerate(norm) if v is not None]
        if known:  # ã only where the producer knew it
            norm_m = np.stack([norm[k] for k in known])
            sub = self._time_columns(*(np.array(col)[known] for col in (t, episode, step)))
            for j in range(self.act_dim):
                self._send_series(f"action_norm/{j}", sub, norm_m[:, j])

    def _send_series(self, entity: str, indexes: list, values: np.ndarray) -> None:
        self._rec.send_columns(entity, indexes=indexes, columns=self._rr.Scalars.columns(scalars=values), strict=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _entity_names(names: tuple[str, ...]) -> tuple[str, ...]:
    """Entity-path-safe, unique leaf names for observation components."""
    out: list[str] = []
    for i, name in enumerate(names):
        safe = re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or f"o{i}"
        out.append(safe if safe not in out else f"{safe}_{i}")
    return tuple(out)


def _fmt(x: Any) -> str:
    """Exact: Python's repr round-trips every float (0.5 + 1 ulp is not printed as 0.5)."""
    return "None" if x is None else repr(float(x))


# --------------------------------------------------------------------------------------------
# sdab inspect
# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``sdab inspect TRACE.rrd [--no-viewer] [--violations N]``."""
    parser.add_argument("trace", help="an .rrd trace written by `sdab audit --rerun` or `sdab certify`")
    parser.add_argument("--no-viewer", action="store_true", help="only print a summary and how to open it")
    parser.add_argument(
        "--violations",
        type=int,
        default=SHOWN_VIOLATIONS,
        metavar="N",
        help=f"violations listed when no viewer opens (default {SHOWN_VIOLATIONS})",
    )


SHOWN_VIOLATIONS = 10


def run_cli(args: argparse.Namespace) -> int:
    if args.violations < 0:
        raise SdabError(f"--violations must be >= 0, got {args.violations}")
    return inspect_trace(args.trace, open_viewer=not args.no_viewer, shown=args.violations)


def inspect_trace(path: str | os.PathLike, open_viewer: bool = True, shown: int = SHOWN_VIOLATIONS) -> int:
    """Summarize a trace and open it in the Rerun viewer when a display and the viewer exist.

    Without a viewer (no display, no binary, ``open_viewer=False``) it lists the first ``shown``
    violations -- step, state, action and bounds, every number exact (``repr``) -- and how to open
    the file.

    :returns: 0 (viewer closed normally, or no display: the summary printed), 1 viewer failed.
    :raises TraceError: missing or corrupt trace (exit code 2).
    """
    from sdab_verify.loading.archive import printable
    from sdab_verify.trace_reader import read_trace

    trace = read_trace(path)
    episodes = len(set(trace.episode.tolist()))
    where = printable(str(Path(path).resolve()))  # a shared trace's name is untrusted text
    named = printable(str(path))
    print(
        f"{where}: {trace.t.size} steps, {episodes} episodes, {len(trace.violations)} violating steps, "
        f"{trace.frame_steps.size} frames"
    )
    viewer = find_viewer()
    if open_viewer and viewer is not None and has_display():
        code = subprocess.call([viewer, str(Path(path).resolve())])  # absolute: a name like "-x" is no option
        if code != 0:
            print(f"the Rerun viewer exited with code {code}; open the trace yourself with: rerun {named}")
            return 1
        return 0
    for line in violation_lines(trace, shown):
        print(line)
    reason = "no viewer binary found" if viewer is None else ("no display" if open_viewer else "--no-viewer")
    command = viewer or "rerun"
    print(f"({reason}) open it with:  {command} {named}    or in a browser:  {command} --web-viewer {named}")
    return 0


def violation_lines(trace: Trace, shown: int = SHOWN_VIOLATIONS) -> list[str]:
    """One line per violation (the first ``shown``): where, the action and bounds per dim, the state."""
    from sdab_verify.loading.archive import printable

    lines = []
    action_names = [printable(name)[:80] for name in trace.action_names]  # the trace's own text: escaped
    obs_names = [printable(name)[:80] for name in trace.obs_names]
    for v in trace.violations[:shown]:
        dims = "; ".join(
            f"{action_names[d]}={_fmt(x)} outside [{_fmt(lo)}, {_fmt(hi)}] (margin {_fmt(m)})"
            for d, x, lo, hi, m in zip(v.dims, v.values, v.lows, v.highs, v.margins)
        )
        state = ", ".join(f"{n}={_fmt(x)}" for n, x in zip(obs_names, v.obs))
        lines.append(f"  t={v.t} episode {v.episode} step {v.step}: {dims} | state: {state}")
    if len(trace.violations) > shown:
        lines.append(f"  ... {len(trace.violations) - shown} more (--violations N lists more)")
    return lines


def find_viewer() -> str | None:
    """The Rerun viewer: next to this interpreter (a venv's ``bin/``, activated or not), the binary
    shipped with rerun-sdk (``rerun_cli``), else ``rerun`` on PATH."""
    name = "rerun.exe" if sys.platform.startswith("win") else "rerun"
    beside = Path(sys.executable).parent / name
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return _bundled_viewer() or shutil.which("rerun")


def _bundled_viewer() -> str | None:
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        bundled = Path(spec.origin).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if bundled.is_file() and os.access(bundled, os.X_OK):
            return str(bundled)
    return None


def has_display() -> bool:
    """A GUI can open: macOS/Windows, or X11/Wayland on Linux."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
