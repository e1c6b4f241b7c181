"""Rerun traces: what is logged is what Rerun's own reader gives back (violations included), the
blueprint ships, writes are atomic, and ``sdab inspect`` behaves with and without a display."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("rerun")

from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.traces import (  # noqa: E402
    TraceError,
    TraceWriter,
    inspect_trace,
    margins,
    read_blueprint_views,
    read_trace,
    violated_dims,
)

OBS_NAMES = ("cos θ", "sin θ", "θ̇ (rad/s)")


def rollout(seed: int = 0, episodes: int = 3, length: int = 40):
    """Random steps with actions that sometimes leave their state-dependent bounds (and one NaN)."""
    rng = np.random.default_rng(seed)
    steps = []
    for episode in range(episodes):
        for step in range(length):
            obs = rng.normal(size=3)
            low = np.array([-1.0 + 0.1 * obs[0], -0.5])
            high = np.array([1.0 + 0.1 * obs[1], 0.5 + abs(obs[2])])
            action = rng.uniform(-1.3, 1.3, size=2).astype(np.float32)
            if episode == 1 and step == 7:
                action[1] = np.nan
            if episode == 2 and step == 3:
                action[0] = np.float32(low[0])  # exactly on the bound: inside
            norm = (action / 1.3).astype(np.float32) if episode != 1 else None
            frame = rng.integers(0, 255, (12, 16, 3), dtype=np.uint8) if step % 20 == 0 else None
            steps.append((episode, step, obs, action, low, high, norm, frame))
    return steps


def write(path: Path, steps, **kwargs) -> TraceWriter:
    with TraceWriter(path, OBS_NAMES, 2, metadata={"agent": "test.zip", "spec": "s"}, frames=True, **kwargs) as w:
        last, step_count = None, 0
        for episode, step, obs, action, low, high, norm, frame in steps:
            if last is not None and episode != last:
                w.log_episode_end(last, episode_return=float(last), length=step_count, crashed=last == 1)
            w.log_step(episode, step, obs, action, low, high, action_norm=norm, frame=frame)
            last, step_count = episode, step + 1
        w.log_episode_end(last, episode_return=-1.5, length=step_count)
    return w


def test_margins_and_violations():
    """The monitor's convention: max(a_L - a, a - a_U), > 0 outside by that much, 0 on a bound."""
    m = margins(np.float32([1.0, -2.5, np.nan, 0.0, 0.25]), [-1.0, -2.0, -1.0, 0.0, -1.0], [1.0, 2.0, 1.0, 0.0, 1.0])
    np.testing.assert_array_equal(m, [0.0, 0.5, np.inf, 0.0, -0.75])
    assert violated_dims(m).tolist() == [1, 2]
    assert violated_dims(np.array([np.nan, -1.0])).tolist() == [0]


_floats = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from([0.0, -0.0, 1.0, -1.0])


@settings(max_examples=300, deadline=None)
@given(_floats, _floats, _floats)
def test_vectorized_margins_equal_the_monitors_definition(low, a, high):
    """traces.margins (numpy) is vocab.margin, the monitor's, element by element (NaN/inf included)."""
    from sdab_verify.vocab import margin
    from sdab_verify.wrappers import _margin  # what the monitor checks each step with

    expected = margin(low, a, high)
    assert _margin(low, a, high) == expected or expected != expected
    got = float(margins([a], [low], [high])[0])
    assert got == expected or (got != got and expected != expected)
    assert (violated_dims(np.array([got])).size == 1) == (expected > 0)


def test_round_trip_equals_what_was_logged(tmp_path):
    steps = rollout()
    path = tmp_path / "trace.rrd"
    writer = write(path, steps)
    trace = read_trace(path)

    n = len(steps)
    np.testing.assert_array_equal(trace.t, np.arange(n))
    np.testing.assert_array_equal(trace.episode, [s[0] for s in steps])
    np.testing.assert_array_equal(trace.episode_step, [s[1] for s in steps])
    np.testing.assert_array_equal(trace.obs, np.stack([s[2] for s in steps]))
    np.testing.assert_array_equal(trace.action, np.stack([s[3] for s in steps]).astype(np.float64))
    np.testing.assert_array_equal(trace.low, np.stack([s[4] for s in steps]))
    np.testing.assert_array_equal(trace.high, np.stack([s[5] for s in steps]))
    expected_norm = np.stack([s[6] if s[6] is not None else np.full(2, np.nan) for s in steps]).astype(np.float64)
    np.testing.assert_array_equal(trace.action_norm, expected_norm)
    np.testing.assert_array_equal(trace.frame_steps, [t for t, s in enumerate(steps) if s[7] is not None])
    assert trace.obs_names == OBS_NAMES and trace.action_names == ("a0", "a1")
    assert trace.metadata == {"agent": "test.zip", "spec": "s"}

    # violations: recomputed here from the logged data, independently of the writer
    expected = [
        t
        for t, (_e, _s, _o, a, lo, hi, _n, _f) in enumerate(steps)
        if not np.all((lo <= a.astype(np.float64)) & (a.astype(np.float64) <= hi))
    ]
    assert len(expected) > 10
    assert [v.t for v in trace.violations] == expected == [v.t for v in writer.violations]
    for got, logged in zip(trace.violations, writer.violations):
        assert (got.episode, got.step, got.dims) == (logged.episode, logged.step, logged.dims)
        for field in ("values", "lows", "highs", "margins", "obs"):
            np.testing.assert_array_equal(getattr(got, field), getattr(logged, field))
        a = np.asarray(steps[got.t][3], dtype=np.float64)
        np.testing.assert_array_equal(got.values, a[list(got.dims)])
        assert got.worst_margin > 0
        lo, hi = np.asarray(steps[got.t][4])[list(got.dims)], np.asarray(steps[got.t][5])[list(got.dims)]
        finite = np.isfinite(got.values)
        np.testing.assert_array_equal(
            np.asarray(got.margins)[finite], np.maximum(lo - got.values, got.values - hi)[finite]
        )
    nan_step = next(v for v in trace.violations if v.episode == 1 and v.step == 7)
    assert 1 in nan_step.dims and nan_step.worst_margin == np.inf
    assert all(not (v.episode == 2 and v.step == 3 and 0 in v.dims) for v in trace.violations)


def test_episode_boundaries(tmp_path):
    path = tmp_path / "trace.rrd"
    write(path, rollout(episodes=3, length=10))
    events = read_trace(path).episodes
    assert [(e["event"], e["episode_index"], e["t"]) for e in events] == [
        ("start", 0, 0),
        ("end", 0, 9),
        ("start", 1, 10),
        ("end", 1, 19),
        ("start", 2, 20),
        ("end", 2, 29),
    ]
    ends = [e for e in events if e["event"] == "end"]
    assert [e["crashed"] for e in ends] == [False, True, False]
    assert ends[-1]["episode_return"] == -1.5 and ends[-1]["length"] == 10


def test_blueprint_ships_action_plots_violations_and_frames(tmp_path):
    path = tmp_path / "trace.rrd"
    write(path, rollout(episodes=1, length=5))
    views = read_blueprint_views(path)
    assert ("TimeSeries", "a0: a vs [a_L, a_U]", "/action/0") in views
    assert ("TimeSeries", "a1: a vs [a_L, a_U]", "/action/1") in views
    assert ("TextLog", "violations", "/violations") in views
    assert ("2D", "frames", "/frames") in views


def test_flushing_in_batches_keeps_every_step(tmp_path):
    steps = rollout(episodes=2, length=30)
    path = tmp_path / "trace.rrd"
    write(path, steps, flush_every=7)
    trace = read_trace(path)
    np.testing.assert_array_equal(trace.obs, np.stack([s[2] for s in steps]))


def test_close_is_atomic(tmp_path):
    path = tmp_path / "trace.rrd"
    path.write_bytes(b"previous")
    with pytest.raises(RuntimeError):
        with TraceWriter(path, OBS_NAMES, 2) as writer:
            writer.log_step(0, 0, np.zeros(3), np.zeros(2), -np.ones(2), np.ones(2))
            assert path.read_bytes() == b"previous"  # nothing replaced while writing
            raise RuntimeError("crash mid-rollout")
    assert path.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.rrd"]  # no temporary left behind
    with TraceWriter(path, OBS_NAMES, 2) as writer:
        writer.log_step(0, 0, np.zeros(3), np.zeros(2), -np.ones(2), np.ones(2))
    assert read_trace(path).t.tolist() == [0]
    assert stat.S_IMODE(path.stat().st_mode) & 0o044  # readable like any other output file


def test_bad_input_to_the_writer(tmp_path):
    writer = TraceWriter(tmp_path / "t.rrd", OBS_NAMES, 2)
    with pytest.raises(ValueError, match="obs has 2 entries"):
        writer.log_step(0, 0, np.zeros(2), np.zeros(2), -np.ones(2), np.ones(2))
    writer.log_step(0, 0, np.zeros(3), np.full(2, 3.0), -np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="already logged"):
        writer.log_violation(0, 0, np.zeros(3), np.full(2, 3.0), -np.ones(2), np.ones(2))
    writer.abort()
    assert not (tmp_path / "t.rrd").exists()


def test_read_rejects_missing_corrupt_and_foreign_files(tmp_path):
    good = tmp_path / "good.rrd"
    write(good, rollout(episodes=1, length=5))
    truncated = tmp_path / "truncated.rrd"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 3])
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(np.random.default_rng(0).bytes(2000))
    for path in (tmp_path / "missing.rrd", garbage, truncated):
        with pytest.raises(TraceError) as info:
            read_trace(path)
        assert info.value.exit_code == 2 and "\n" not in str(info.value)


# --------------------------------------------------------------------------------------------
# sdab inspect
# --------------------------------------------------------------------------------------------
@pytest.fixture
def trace_file(tmp_path):
    path = tmp_path / "trace.rrd"
    write(path, rollout(episodes=2, length=10))
    return path


def test_inspect_without_display_says_how_to_open(trace_file, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert sdab_main(["inspect", str(trace_file)]) == 0
    out = capsys.readouterr().out
    assert f"rerun {trace_file}" in out and "20 steps, 2 episodes" in out


def fake_viewer(tmp_path: Path, code: int) -> Path:
    script = tmp_path / "fake-rerun"
    script.write_text(f'#!/bin/sh\necho "$@" > {tmp_path / "viewer-args"}\nexit {code}\n')
    script.chmod(0o755)
    return script


@pytest.mark.skipif(os.name != "posix", reason="uses a shell script as the viewer")
def test_inspect_with_display_opens_the_viewer(trace_file, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr("sdab_verify.traces.find_viewer", lambda: str(fake_viewer(tmp_path, 0)))
    assert inspect_trace(trace_file) == 0
    assert (tmp_path / "viewer-args").read_text().strip() == str(trace_file)
    monkeypatch.setattr("sdab_verify.traces.find_viewer", lambda: str(fake_viewer(tmp_path, 3)))
    assert inspect_trace(trace_file) == 1
    assert "exited with code 3" in capsys.readouterr().out


def test_inspect_bad_files_exit_2(tmp_path, capsys):
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"not an rrd at all")
    for path in (tmp_path / "missing.rrd", garbage):
        assert sdab_main(["inspect", str(path), "--no-viewer"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("sdab: error:") and "\n" not in err
    for path in (tmp_path, "/dev/null"):  # they exist: "not found" would send the user looking for a typo
        assert sdab_main(["inspect", str(path), "--no-viewer"]) == 2
        assert "not a trace file" in capsys.readouterr().err


def test_disabled_rerun_is_an_error_not_an_empty_trace(tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(TraceError, match="disabled"):
        TraceWriter(tmp_path / "t.rrd", OBS_NAMES, 2)
    assert list(tmp_path.iterdir()) == []


def _no_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")


def test_inspect_lists_the_first_violations_exactly(tmp_path, monkeypatch, capsys):
    """Without a display: step, state, action and bounds of the first violations, printed exactly (repr)."""
    _no_display(monkeypatch)
    path = tmp_path / "exact.rrd"
    above = np.nextafter(0.5, 1.0)  # 0.5 + 1 ulp: prints as 0.5 with %g
    with TraceWriter(path, OBS_NAMES, 1, metadata={"spec": "s"}) as w:
        w.log_step(0, 0, [0.1, 0.2, 0.3], [0.25], [-0.5], [0.5])
        w.log_step(0, 1, [0.1, 0.2, 1 / 3], [above], [-0.5], [0.5])
        w.log_step(0, 2, [0.0, 0.0, 0.0], [np.nan], [-0.5], [0.5])
    assert sdab_main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 violating steps" in out and str(path.resolve()) in out
    assert repr(float(above)) in out and repr(1 / 3) in out and "nan" in out
    assert "episode 0 step 1" in out and "[-0.5, 0.5]" in out


def test_inspect_never_crashes_on_a_zero_step_trace(tmp_path, monkeypatch, capsys):
    _no_display(monkeypatch)
    path = tmp_path / "empty.rrd"
    TraceWriter(path, OBS_NAMES, 2, metadata={"producer": "sdab certify"}).close()
    trace = read_trace(path)
    assert trace.t.size == 0 and trace.obs.shape == (0, 3) and trace.action.shape == (0, 2)
    assert sdab_main(["inspect", str(path), "--no-viewer"]) == 0
    assert "0 steps" in capsys.readouterr().out


def test_the_viewer_next_to_the_interpreter_is_found(tmp_path, monkeypatch):
    """A venv that is not activated: its bin/ is not on PATH, but sys.executable is in it."""
    from sdab_verify import traces

    bin_dir = tmp_path / "venv" / "bin"
    bin_dir.mkdir(parents=True)
    viewer = fake_viewer(bin_dir, 0).rename(bin_dir / "rerun")
    monkeypatch.setattr("sys.executable", str(bin_dir / "python"))
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.setattr(traces, "_bundled_viewer", lambda: None)
    assert traces.find_viewer() == str(viewer)


def test_trace_metadata_is_strict_json(tmp_path):
    from sdab_verify.vocab import loads_strict

    path = tmp_path / "m.rrd"
    TraceWriter(path, OBS_NAMES, 2, metadata={"worst": float("inf"), "nan": float("nan")}).close()
    import rerun as rr

    store = rr.chunk.RrdReader(path).stream().collect()
    table = store.reader(index=None).to_arrow_table()
    text = table.column("/meta:metadata_json")[0].as_py()[0]
    assert loads_strict(text) == {"worst": "inf", "nan": "nan"}


def test_schema_1_traces_read_back_in_the_one_margin_convention(tmp_path, monkeypatch):
    """Traces written before the sign flip (schema 1: min(a - a_L, a_U - a), NaN for NaN a) read back
    with margins > 0 outside, equal to those of a trace written now."""
    import dataclasses

    from sdab_verify import traces

    steps = rollout(episodes=2, length=12)
    new = read_trace(write(tmp_path / "new.rrd", steps).path)

    def old_event(self, v):  # what the schema-1 writer stored
        a, lo, hi = (np.asarray(x, dtype=np.float64) for x in (v.values, v.lows, v.highs))
        self._pending_violations.append(dataclasses.replace(v, margins=tuple(np.minimum(a - lo, hi - a).tolist())))

    monkeypatch.setattr(traces, "SCHEMA_VERSION", 1)
    monkeypatch.setattr(TraceWriter, "_log_violation_event", old_event)
    write(tmp_path / "old.rrd", steps)
    monkeypatch.undo()
    old = read_trace(tmp_path / "old.rrd")
    assert len(old.violations) == len(new.violations) > 0
    assert [v.margins for v in old.violations] == [v.margins for v in new.violations]
    assert all(v.worst_margin > 0 for v in old.violations)


def test_a_trace_from_a_newer_schema_is_refused(tmp_path, monkeypatch):
    from sdab_verify import traces

    monkeypatch.setattr(traces, "SCHEMA_VERSION", traces.SCHEMA_VERSION + 1)
    TraceWriter(tmp_path / "future.rrd", OBS_NAMES, 2).close()
    monkeypatch.undo()
    with pytest.raises(TraceError, match="newer"):
        read_trace(tmp_path / "future.rrd")
