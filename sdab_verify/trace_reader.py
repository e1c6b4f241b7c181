"""Reading sdab-verify Rerun traces back: :func:`read_trace` -> :class:`Trace` (per-step arrays).

The format, its schema versions and the writer are :mod:`sdab_verify.traces`, which re-exports
these names at their old paths (``from sdab_verify.traces import read_trace`` keeps working).
Everything is read through Rerun's own chunk/dataframe API; a schema-1 trace's margins are
converted to the one convention (``max(a_L - a, a - a_U)``, > 0 outside).
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.traces import SCHEMA_VERSION, TraceError, Violation, margins

__all__ = ["Trace", "read_trace", "read_blueprint_views"]


@dataclasses.dataclass
class Trace:
    """A trace read back from an .rrd: per-step arrays indexed by the global step ``t``.

    ``action_norm`` is NaN where ã was not logged (None when never logged).
    """

    t: np.ndarray
    episode: np.ndarray
    episode_step: np.ndarray
    obs: np.ndarray
    action: np.ndarray
    low: np.ndarray
    high: np.ndarray
    action_norm: np.ndarray | None
    violations: list[Violation]
    episodes: list[dict[str, Any]]
    frame_steps: np.ndarray
    obs_names: tuple[str, ...]
    action_names: tuple[str, ...]
    metadata: dict[str, Any]

    @property
    def margins(self) -> np.ndarray:
        """Margins per step and dim, ``max(a_L - a, a - a_U)`` (> 0 = outside the bounds)."""
        return margins(self.action, self.low, self.high)


#: most observation or action dimensions a trace may declare (the highway spec has 25 observations);
#: a crafted ``act_dim`` of 10**9 made the reader build a billion columns.
MAX_TRACE_DIMS = 4096


def read_trace(path: str | os.PathLike) -> Trace:
    """Read an sdab-verify .rrd back through Rerun's own chunk/dataframe API.

    A trace is untrusted input (someone's shared counterexample): its ``/meta`` and violation
    events are validated, and anything malformed is one :class:`TraceError` line.

    :raises TraceError: missing, corrupt, or not written by :class:`TraceWriter`.
    """
    store = _open_store(path)
    try:
        return _read_store(store, path)
    except TraceError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, OverflowError, RecursionError) as err:
        first = (str(err).strip() or type(err).__name__).splitlines()[0][:200]
        raise TraceError(f"{_shown(path)}: not a well-formed sdab-verify trace ({first})") from None


def _shown(path: Any) -> str:
    from sdab_verify.loading.archive import printable

    return printable(str(path))


def _names(static: dict[str, Any], key: str, path: Any) -> tuple[str, ...]:
    names = static.get(f"/meta:{key}")
    if not (isinstance(names, list) and len(names) <= MAX_TRACE_DIMS and all(isinstance(n, str) for n in names)):
        raise TraceError(f"{_shown(path)}: /meta {key} is not a list of at most {MAX_TRACE_DIMS} names")
    return tuple(names)


def _meta(static: dict[str, Any], path: Any) -> tuple[tuple, tuple, tuple, int, dict, int]:
    """``/meta`` checked: names, dims that agree with them, a JSON object of metadata, the schema."""
    obs_names, obs_paths = _names(static, "obs_names", path), _names(static, "obs_paths", path)
    action_names = _names(static, "action_names", path)
    act_dim = (static.get("/meta:act_dim") or [None])[0]
    version = (static.get("/meta:schema_version") or [1])[0]
    if not all(type(v) is int for v in (act_dim, version)) or act_dim != len(action_names):
        raise TraceError(f"{_shown(path)}: /meta act_dim {str(act_dim)[:20]} does not count its action names")
    if len(obs_paths) != len(obs_names):
        raise TraceError(f"{_shown(path)}: /meta has {len(obs_names)} observation names, {len(obs_paths)} paths")
    metadata = json.loads((static.get("/meta:metadata_json") or [None])[0])
    if not isinstance(metadata, dict):
        raise TraceError(f"{_shown(path)}: /meta metadata is not a JSON object")
    if version > SCHEMA_VERSION:
        raise TraceError(
            f"{_shown(path)}: trace schema {version} is newer than this sdab-verify's ({SCHEMA_VERSION}); upgrade"
        )
    return obs_names, obs_paths, action_names, act_dim, metadata, version


def _read_store(store: Any, path: Any) -> Trace:
    static = _first_row(store.reader(index=None).to_arrow_table())
    if "/meta:obs_names" not in static:
        raise TraceError(f"{_shown(path)}: not an sdab-verify trace (no /meta)")
    obs_names, obs_paths, action_names, act_dim, metadata, version = _meta(static, path)
    table = _step_table(store)
    if table is None:  # nothing was logged on the step timeline (a zero-step trace)
        return _empty_trace(len(obs_names), act_dim, obs_names, action_names, metadata)
    columns = set(table.column_names)
    # A step row is one where the executed action was logged (its value may itself be NaN).
    step_rows = _present(table, "/action/0/a") if act_dim else np.ones(table.num_rows, bool)
    n = int(step_rows.sum())

    def series(entity: str) -> np.ndarray:
        name = f"{entity}:Scalars:scalars"
        return _scalar(table, name)[step_rows] if name in columns else np.full(n, np.nan)

    def matrix(entities: list[str]) -> np.ndarray:
        return np.stack([series(e) for e in entities], axis=1) if entities else np.zeros((n, 0))

    norm = matrix([f"/action_norm/{j}" for j in range(act_dim)])
    return Trace(
        t=_index(table, "step")[step_rows],
        episode=_index(table, "episode")[step_rows],
        episode_step=_index(table, "episode_step")[step_rows],
        obs=matrix([f"/obs/{p}" for p in obs_paths]),
        action=matrix([f"/action/{j}/a" for j in range(act_dim)]),
        low=matrix([f"/action/{j}/low" for j in range(act_dim)]),
        high=matrix([f"/action/{j}/high" for j in range(act_dim)]),
        action_norm=None if norm.size == 0 or np.isnan(norm).all() else norm,
        violations=_checked_violations(_read_violations(table, version), act_dim, len(obs_names), path),
        episodes=sorted(
            _read_events(table, "/episodes/start") + _read_events(table, "/episodes/end"),
            key=lambda e: (e["t"], e["event"] != "start"),
        ),
        frame_steps=_index(table, "step")[_present(table, "/frames")],
        obs_names=obs_names,
        action_names=action_names,
        metadata=metadata,
    )


def _step_table(store: Any) -> Any:
    """The dataframe on the ``step`` timeline, or None when the trace never logged on it."""
    try:
        return store.reader(index="step").to_arrow_table()
    except ValueError as err:
        if "does not exist" in str(err):
            return None
        raise


def _empty_trace(obs_dim: int, act_dim: int, obs_names: tuple, action_names: tuple, metadata: dict) -> Trace:
    none = np.zeros(0, dtype=np.int64)
    return Trace(
        t=none,
        episode=none,
        episode_step=none,
        obs=np.zeros((0, obs_dim)),
        action=np.zeros((0, act_dim)),
        low=np.zeros((0, act_dim)),
        high=np.zeros((0, act_dim)),
        action_norm=None,
        violations=[],
        episodes=[],
        frame_steps=none,
        obs_names=obs_names,
        action_names=action_names,
        metadata=metadata,
    )


def read_blueprint_views(path: str | os.PathLike) -> list[tuple[str, str, str]]:
    """``(view class, name, origin)`` of each view in the trace's shipped blueprint."""
    import rerun as rr

    _open_store(path)  # validates the file
    reader = rr.chunk.RrdReader(Path(path))
    views = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" not in batch.schema.names:
                continue
            cells = [
                batch.column(f"ViewBlueprint:{k}").to_pylist()[0]
                for k in ("class_identifier", "display_name", "space_origin")
            ]
            views.append(tuple(c[0] if c else "" for c in cells))
    return views


def _open_store(path: str | os.PathLike) -> Any:
    import rerun as rr

    path = Path(path)
    if not path.is_file():  # a directory or a device is no trace either (and /dev/zero never ends)
        raise TraceError(
            f"trace file not found: {_shown(path)}" if not path.exists() else f"{_shown(path)}: not a trace file"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # rerun warns about footer-less files; we refuse them below
            reader = rr.chunk.RrdReader(path)
            if not reader.recordings():
                raise TraceError(f"{_shown(path)}: holds no recording")
            reader.store()  # needs the footer TraceWriter always writes: catches a cut at a message boundary
            return reader.stream().collect()
    except TraceError:
        raise
    except Exception as err:  # noqa: BLE001 - the bindings raise assorted errors on bad files
        first = (str(err).strip() or type(err).__name__).splitlines()[0][:200]
        raise TraceError(f"{_shown(path)}: not a readable Rerun .rrd file ({first})") from None


def _first_row(table: Any) -> dict[str, Any]:
    return {name: table.column(name)[0].as_py() for name in table.column_names} if table.num_rows else {}


def _index(table: Any, name: str) -> np.ndarray:
    col = table.column(name)
    return np.array([-1 if v is None else v for v in col.to_pylist()], dtype=np.int64)


def _scalar(table: Any, name: str) -> np.ndarray:
    """First element of a list<double> column per row; NaN where the row has no value."""
    return np.array(
        [np.nan if v is None or len(v) == 0 else v[0] for v in table.column(name).to_pylist()], dtype=np.float64
    )


def _present(table: Any, entity: str) -> np.ndarray:
    """Rows where ``entity`` has a (non-static) value."""
    names = [
        n
        for n in table.column_names
        if n.startswith(entity + ":") and ":SeriesLines:" not in n and ":SeriesPoints:" not in n
    ]
    if not names:
        return np.zeros(table.num_rows, bool)
    return np.array([v is not None for v in table.column(names[0]).to_pylist()], dtype=bool)


def _read_violations(table: Any, version: int = SCHEMA_VERSION) -> list[Violation]:
    """The /violations events; schema-1 margins (``min(a - a_L, a_U - a)``, NaN for NaN a) converted."""
    if "/violations:margins" not in table.column_names:
        return []
    cols = {
        k: table.column(f"/violations:{k}").to_pylist()
        for k in ("episode_index", "episode_step", "dims", "values", "lows", "highs", "margins", "obs")
    }
    steps = table.column("step").to_pylist()
    out = []
    for row, t in enumerate(steps):
        if cols["margins"][row] is None:
            continue
        out.append(
            Violation(
                t=int(t),
                episode=int(cols["episode_index"][row][0]),
                step=int(cols["episode_step"][row][0]),
                dims=tuple(int(d) for d in cols["dims"][row]),
                values=tuple(cols["values"][row]),
                lows=tuple(cols["lows"][row]),
                highs=tuple(cols["highs"][row]),
                margins=tuple(_stored_margin(m, version) for m in cols["margins"][row]),
                obs=tuple(cols["obs"][row]),
            )
        )
    return out


def _checked_violations(violations: list[Violation], act_dim: int, obs_dim: int, path: Any) -> list[Violation]:
    """Violation events that fit the trace: dims of its actions, one value/bound/margin each."""
    for v in violations:
        n = len(v.dims)
        if not (
            all(0 <= d < act_dim for d in v.dims)
            and len(v.values) == len(v.lows) == len(v.highs) == len(v.margins) == n
            and len(v.obs) == obs_dim
        ):
            raise TraceError(
                f"{_shown(path)}: the violation at step {v.t} does not fit the trace's {act_dim} action "
                f"and {obs_dim} observation dimensions"
            )
    return violations


def _stored_margin(m: float | None, version: int) -> float:
    """A margin as read back, in the one convention (NaN/None never is inside: inf)."""
    if m is None or m != m:
        return np.inf
    return -float(m) if version < 2 else float(m)


def _read_events(table: Any, entity: str) -> list[dict[str, Any]]:
    """The AnyValues fields of ``entity`` per row where it was logged, with the global step ``t``."""
    names = [n for n in table.column_names if n.startswith(entity + ":") and ":TextLog:" not in n]
    if f"{entity}:event" not in names:
        return []
    cols = {n.split(":", 1)[1]: table.column(n).to_pylist() for n in names}
    steps = table.column("step").to_pylist()
    out = []
    for row, t in enumerate(steps):
        if cols["event"][row] is None:
            continue
        entry: dict[str, Any] = {"t": int(t)}
        entry.update({k: v[row][0] for k, v in cols.items() if v[row]})
        out.append(entry)
    return out
