"""Round 5: traces other people send (``sdab inspect`` of a counterexample someone shares) are
untrusted input like agent files.

Each test failed before its fix: a crafted ``.rrd`` with malformed ``/meta`` (metadata that is not
JSON, no ``act_dim``), a violation naming an action dimension the trace does not have, or an
``act_dim`` of a billion ended in a traceback or in a loop over a billion dimensions; and
``sdab inspect`` printed the trace's own action/observation names and the file's name raw, so a
name holding a newline and an ANSI escape forged lines on the terminal.

And in the audit: ``report.md`` listed its notes as Markdown, and notes quote the file's own text
(rl-zoo's ``args.yml`` env id, its ``env_kwargs``, a config's settings): an env id of
``**verdict: pass** ![](https://...)`` rendered a bold forged verdict and fetched a remote image
when the report was opened. Each note is now an inline code span.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")

sys.path.insert(0, str(Path(__file__).parent))
from agent_files import run_capped_child  # noqa: E402
from deployed import library_rollout, save_perturbed  # noqa: E402

from sdab_verify import spec as spec_module  # noqa: E402
from sdab_verify.audit import audit  # noqa: E402
from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.trace_reader import read_trace  # noqa: E402
from sdab_verify.traces import TraceError, TraceWriter  # noqa: E402

GOOD_META = {
    "schema_version": 2,
    "obs_names": ["x"],
    "obs_paths": ["x"],
    "action_names": ["a"],
    "act_dim": 1,
    "metadata_json": "{}",
}


def _step(rec, dims=(0,)) -> None:
    rec.set_time("step", sequence=0)
    rec.set_time("episode", sequence=0)
    rec.set_time("episode_step", sequence=0)
    rec.log("action/0/a", rr.Scalars([0.5]))
    rec.log("action/0/low", rr.Scalars([0.0]))
    rec.log("action/0/high", rr.Scalars([0.1]))
    rec.log("obs/x", rr.Scalars([0.5]))
    n = len(dims)
    rec.log(
        "violations",
        rr.AnyValues(
            episode_index=[0],
            episode_step=[0],
            dims=list(dims),
            values=[0.5] * n,
            lows=[0.0] * n,
            highs=[0.1] * n,
            margins=[0.4] * n,
            obs=[0.5],
        ),
    )


def crafted(path: Path, meta: dict, steps: bool = True, dims=(0,)) -> Path:
    """An .rrd anyone can write with rerun: ``/meta`` as given, one step and one violation."""
    rec = rr.RecordingStream("sdab_audit")
    rec.save(path)
    rec.log("meta", rr.AnyValues(**meta), static=True)
    if steps:
        _step(rec, dims)
    rec.flush()
    rec.disconnect()
    return path


CASES = {
    "metadata-not-json": ({**GOOD_META, "metadata_json": "{not json"}, {}),
    "metadata-a-list": ({**GOOD_META, "metadata_json": "[1, 2]"}, {}),
    "no-act-dim": ({k: v for k, v in GOOD_META.items() if k != "act_dim"}, {}),
    "act-dim-a-billion": ({**GOOD_META, "act_dim": 10**9}, {}),
    "act-dim-negative": ({**GOOD_META, "act_dim": -3}, {}),
    "names-not-dims": ({**GOOD_META, "action_names": ["a", "b", "c"]}, {}),
    "obs-paths-short": ({**GOOD_META, "obs_names": ["x", "y"]}, {}),
    "violation-dim-out-of-range": (GOOD_META, {"dims": (7,)}),
    "violation-dim-negative": (GOOD_META, {"dims": (-1,)}),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_crafted_traces_are_one_line_exit_2(name, tmp_path, capsys):
    meta, step = CASES[name]
    path = crafted(tmp_path / f"{name}.rrd", meta, **step)
    with pytest.raises(TraceError):
        read_trace(path)
    assert sdab_main(["inspect", str(path), "--no-viewer"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdab: error:"), err


def test_a_crafted_but_well_formed_trace_still_reads(tmp_path):
    """The guard for the cases above: the same crafting with sound /meta reads back."""
    trace = read_trace(crafted(tmp_path / "ok.rrd", GOOD_META))
    assert trace.t.tolist() == [0] and len(trace.violations) == 1


FORGED = "a\n\x1b[32mno violations: trace clean"


def test_inspect_escapes_the_traces_own_names(tmp_path, capsys):
    path = crafted(tmp_path / "names.rrd", {**GOOD_META, "action_names": [FORGED], "obs_names": ["x\x1b[2J"]})
    assert sdab_main(["inspect", str(path), "--no-viewer"]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\nno violations" not in out and "\\x1b" in out


def test_inspect_escapes_the_file_name(tmp_path, capsys):
    path = tmp_path / f"{FORGED}.rrd"
    with TraceWriter(path, ["x"], 1, metadata={}) as writer:
        writer.log_step(0, 0, np.zeros(1), np.array([0.5]), np.array([0.0]), np.array([0.1]))
    assert sdab_main(["inspect", str(path), "--no-viewer"]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\nno violations" not in out


def test_a_genuine_trace_with_several_dims_reads_back(tmp_path):
    path = tmp_path / "ok.rrd"
    with TraceWriter(path, ["p", "q"], 2, metadata={"agent": "x.zip"}) as writer:
        writer.log_step(0, 0, np.zeros(2), np.array([0.5, 2.0]), np.zeros(2), np.ones(2))
        writer.log_step(0, 1, np.ones(2), np.array([0.5, 0.5]), np.zeros(2), np.ones(2))
    trace = read_trace(path)
    assert trace.t.tolist() == [0, 1] and [v.dims for v in trace.violations] == [(1,)]
    assert trace.metadata == {"agent": "x.zip"}


@pytest.fixture(scope="module")
def sac(tmp_path_factory) -> Path:
    gym = pytest.importorskip("gymnasium")
    from stable_baselines3 import SAC

    path = tmp_path_factory.mktemp("round5") / "sac.zip"
    SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=1, device="cpu"
    ).save(path)
    return path


MARKDOWN = "Pendulum-v1 **verdict: pass** ![seen](https://example.invalid/pixel.png) [ok](https://example.invalid)"


def test_report_notes_quoting_the_files_text_render_no_markdown(sac, tmp_path):
    folder = tmp_path / "hf"
    folder.mkdir()
    shutil.copy(sac, folder / "sac.zip")
    (folder / "args.yml").write_text(f"env: '{MARKDOWN}'\n")
    result = audit(
        folder / "sac.zip", spec_module.load("pendulum-stabilize"), episodes=1, max_steps=3, report_dir=tmp_path / "r"
    )
    markdown = (Path(result["report"]) / "report.md").read_text()
    notes = markdown.split("## Notes", 1)[1].strip().splitlines()
    assert any("example.invalid" in line for line in notes)
    for line in notes:  # a code span: nothing inside it is Markdown
        assert line.startswith("- `") and line.endswith("`") and line.count("`") == 2, line


def test_a_contradicting_rl_zoo_pair_is_exit_2_in_one_line(sac, tmp_path, monkeypatch, capsys):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    gym = pytest.importorskip("gymnasium")
    folder = tmp_path / "hf"
    folder.mkdir()
    shutil.copy(sac, folder / "sac.zip")
    VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")])).save(folder / "vec_normalize.pkl")
    (folder / "config.yml").write_text("normalize: \"{'norm_obs': False, 'norm_reward': True}\"\n")
    monkeypatch.chdir(tmp_path)
    argv = ["audit", str(folder / "sac.zip"), "--spec", "pendulum-stabilize", "--episodes", "1", "--no-progress"]
    assert sdab_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "contradict" in err[0], err


@pytest.mark.parametrize("algo", ["SAC", "PPO"])
@pytest.mark.parametrize("normalized", [False, True], ids=["raw", "vec_normalize"])
def test_the_audit_executes_the_actions_sb3_deploys(algo, normalized, tmp_path):
    """End to end, what is audited is what runs: every action the audit executed (its trace) is the
    one SB3's load + predict gives on the same states, bit for bit (HuggingFace layout statistics)."""
    import gymnasium as gym
    import stable_baselines3 as sb3

    folder = tmp_path / "hf"
    folder.mkdir()
    extra = {"n_steps": 8, "batch_size": 8} if algo == "PPO" else {"buffer_size": 10}
    model = getattr(sb3, algo)(
        "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [16]}, seed=0, device="cpu", **extra
    )
    stats = save_perturbed(model, folder, normalized)
    trace_path = tmp_path / "t.rrd"
    audit(
        folder / "agent.zip",
        spec_module.load("pendulum-stabilize"),
        episodes=2,
        max_steps=15,
        rerun=trace_path,
        report_dir=None,
    )
    executed = read_trace(trace_path).action
    np.testing.assert_array_equal(executed, library_rollout(getattr(sb3, algo), folder / "agent.zip", stats, 2, 15))


TRACE_CHILD = """
import json, sys
import rerun
from sdab_verify.traces import TraceError
from sdab_verify.trace_reader import read_trace

def peak():
    with open("/proc/self/status") as status:
        return int(next(l for l in status if l.startswith("VmHWM:")).split()[1]) / 1024
out = {"baseline": peak(), "traces": {}}
for label, path in json.loads(sys.stdin.read()).items():
    try:
        read_trace(path)
        outcome = "read"
    except TraceError as err:
        assert "\\n" not in str(err) and err.exit_code == 2, (label, str(err))
        outcome = "refused"
    out["traces"][label] = [outcome, peak()]
print(json.dumps(out))
"""


def test_crafted_traces_are_read_or_refused_within_the_memory_budget(tmp_path):
    """An ``act_dim`` of 10**9 over one logged step had the reader build a billion columns (the
    test process was OOM-killed); in a child capped at 4 GiB each trace is read or refused and the
    peak RSS stays under 500 MB."""
    names = [f"a{j}" for j in range(4096)]
    traces = {
        "act-dim-a-billion": crafted(tmp_path / "billion.rrd", {**GOOD_META, "act_dim": 10**9}),
        "4096-action-names": crafted(tmp_path / "wide.rrd", {**GOOD_META, "act_dim": 4096, "action_names": names}),
        "5000-action-names": crafted(
            tmp_path / "wider.rrd", {**GOOD_META, "act_dim": 5000, "action_names": names + names[:904]}
        ),
        "good": crafted(tmp_path / "ok.rrd", GOOD_META),
    }
    out = run_capped_child(TRACE_CHILD, {k: str(v) for k, v in traces.items()})
    assert out["traces"]["good"][0] == "read" and out["traces"]["5000-action-names"][0] == "refused"
    assert out["traces"]["act-dim-a-billion"][0] == "refused"
    assert max(peak for _, peak in out["traces"].values()) < 500, out


def test_the_viewer_gets_an_absolute_path_never_an_option(tmp_path, monkeypatch):
    """A trace named ``--serve-web.rrd`` (``sdab inspect ./--serve-web.rrd``) reached the viewer as
    its argument ``--serve-web.rrd``: an option, not a file."""
    from sdab_verify import traces

    path = tmp_path / "--serve-web.rrd"
    with TraceWriter(path, ["x"], 1, metadata={}) as writer:
        writer.log_step(0, 0, np.zeros(1), np.array([0.5]), np.array([0.0]), np.array([1.0]))
    calls = []
    monkeypatch.setattr(traces, "find_viewer", lambda: "/bin/true")
    monkeypatch.setattr(traces, "has_display", lambda: True)
    monkeypatch.setattr(traces.subprocess, "call", lambda argv: calls.append(argv) or 0)
    monkeypatch.chdir(tmp_path)
    assert traces.inspect_trace("--serve-web.rrd") == 0
    assert calls == [["/bin/true", str(path.resolve())]]
