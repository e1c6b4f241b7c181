"""``sdab campaign``: the file format, the paper grid, resumability, failures, and Ray vs in-process."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from sdab_verify.campaign import load_campaign, run_campaign
from sdab_verify.campaign.run import run_state
from sdab_verify.cli import main
from sdab_verify.errors import SdabError
from sdab_verify.train import TrainRun

ROOT = Path(__file__).resolve().parents[1]

TINY = """
[campaign]
name = "tiny"

[defaults]
profile = "cpu"
eval_episodes = 1
set = {learning_starts = 50, batch_size = 16, policy_kwargs = {net_arch = [16]}}

[audit]
episodes = 1

[report]
enabled = false

[[grid]]
env = "Pendulum-v1"
specs = ["pendulum-stabilize"]
algos = ["bsac", "sac"]
rescales = ["lin", "none"]
seeds = [0]
steps = STEPS
"""


def tiny_config(tmp_path: Path, steps: int = 200, extra: str = "") -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.replace("STEPS", str(steps)) + extra)
    return path


def test_paper_campaign_is_the_background_queue(tmp_path):
    """campaigns/paper.toml describes exactly the runs of /root/sdab-campaign/queue.sh, in its layout."""
    campaign = load_campaign(ROOT / "campaigns" / "paper.toml")
    expected = []
    for seed in (0, 1, 2):
        for spec in ("pendulum-stabilize", "pendulum-avoid"):
            expected += [
                (f"agents/pendulum/{spec}/{a}_seed{seed}", 50_000)
                for a in ("bsac_lin", "bsac_pwl", "bsac_hyp", "sac_none")
            ]
    for seed in (0, 1):
        expected += [
            (f"agents/highway/highway-braking/{a}_seed{seed}", 100_000) for a in ("btd3_lin", "btd3_pwl", "td3_none")
        ]
        expected += [
            (f"agents/lunar/lunar-stabilize/{a}_seed{seed}", 100_000) for a in ("bsac_lin", "bsac_hyp", "sac_none")
        ]
    assert sorted((r.key, r.steps) for r in campaign.runs) == sorted(expected)
    for run in campaign.runs:
        assert run.profile == "paper" and run.eval_every == 5000 and run.checkpoint_every == 5000
        assert run.eval_episodes == 5 and run.options.nondefault() == {}
        highway = run.key.startswith("agents/highway/")  # its pwl anchor is proved feasible: no fallback
        assert run.anchor_fallback == ("clip" if run.rescale in ("pwl", "hyp") and not highway else None)
    # and the grid says what the committed runs recorded (the report compares runs of one setup)
    committed = ROOT / "reports" / "paper-budget"
    checked = 0
    for run in campaign.runs:
        meta = committed / f"{run.key}.json"
        if meta.is_file():
            assert json.loads(meta.read_text())["anchor_fallback"] == run.anchor_fallback, run.key
            checked += 1
    assert checked == len(list(committed.glob("agents/*/*/*.json"))) > 0  # every committed run is the grid's


def test_reference_options_campaign():
    """campaigns/reference-options.toml: the paper's reference-implementation settings, in their own folder."""
    runs = load_campaign(ROOT / "campaigns" / "reference-options.toml").runs
    assert len(runs) == 24 and {r.rescale for r in runs} == {"lin", "pwl", "hyp", "clip"}
    assert all(r.key.startswith("variants/reference/agents/pendulum/") for r in runs)
    assert {tuple(sorted(r.options.nondefault().items())) for r in runs} == {
        (("allow_bounded_clip", True), ("eval_action", "mean"), ("norm_reward", True), ("update_per_episode", True))
    }


def test_queue_metadata_counts_as_finished(tmp_path):
    """A finished run of the queue (``sdab train ... --profile paper --out <stem>``) is skipped, not redone."""
    campaign = load_campaign(tiny_config(tmp_path))
    run = campaign.runs[0]
    meta = {
        "env_id": run.env_id,
        "spec_hash": run.spec_hash,
        "algo": run.algo,
        "rescale": run.rescale,
        "seed": run.seed,
        "anchor_fallback": None,
        "profile": "cpu",
        "steps": 200,
    }  # no "options": older metadata
    (tmp_path / run.key).parent.mkdir(parents=True)
    (tmp_path / f"{run.key}.json").write_text(json.dumps(meta))
    (tmp_path / f"{run.key}.zip").write_bytes(b"model")
    assert run_state(run, tmp_path).state == "finished"
    for key, value in (("seed", 7), ("steps", 100), ("rescale", "hyp"), ("options", {"norm_reward": True})):
        (tmp_path / f"{run.key}.json").write_text(json.dumps({**meta, key: value}))
        with pytest.raises(SdabError, match=f"differs from the campaign \\({key}"):
            run_state(run, tmp_path)


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['none']\n"
            "steps = 10\n",
            "no algorithm takes",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseed = [1]\n",
            "unknown key.*seed",
        ),
        ("[campain]\nname = 'x'\n", "unknown section"),
        ("[campaign]\nname = 'x'\n", "no \\[\\[grid\\]\\]"),
        (
            "[[grid]]\nenv = 'LunarLander-v3'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\n",
            "is for Pendulum-v1",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\n[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\n"
            "rescales = ['lin']\nsteps = 20\n",
            "two runs write",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = 20000\n",
            "more than",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 0\n",
            "'steps' must be a positive",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = 1000000000000\n",
            "more than 10000 runs",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = [-1]\n",
            "'seeds' must be",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = [4294967296]\n",
            "'seeds' must be",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = [true]\n",
            "'seeds' must be",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = 0\n",
            "'seeds' must be",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = '3'\n",
            "'seeds' must be",
        ),
        (  # the product is bounded before any spec is loaded or any run built
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\nseeds = 10000\nprofiles = [" + ", ".join(["'paper'"] * 1000) + "]\n",  # 1e7 runs
            "more than 10000 runs",
        ),
        (
            "[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\nalgos = ['bsac']\nrescales = ['lin']\n"
            "steps = 10\noptions = {norm_rewards = true}\n",
            "unknown key.*norm_rewards",
        ),
        ("[[grid]\n", "not valid TOML"),
    ],
)
def test_bad_campaign_files_exit_2_with_one_line(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--plan"]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and err.count("\n") == 1, err


def test_variants_and_profiles_get_their_own_folders(tmp_path):
    path = tiny_config(
        tmp_path,
        extra="\n[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-stabilize']\n"
        "algos = ['bsac']\nrescales = ['lin']\nsteps = 10\nvariant = 'normrew'\n"
        "options = {norm_reward = true}\nprofiles = ['cpu', 'paper']\n",
    )
    keys = [r.key for r in load_campaign(path).runs]
    assert "variants/normrew-cpu/agents/pendulum/pendulum-stabilize/bsac_lin_seed0" in keys
    assert "variants/normrew-paper/agents/pendulum/pendulum-stabilize/bsac_lin_seed0" in keys


def test_quick_campaign_in_process(tmp_path, capsys):
    """Two runs trained, audited (bounded one enforced, baseline monitored), summarized; a rerun does nothing."""
    out = tmp_path / "out"
    config = tiny_config(tmp_path)
    config.write_text(config.read_text().replace("[report]\nenabled = false", "[report]\nepisodes = 1"))
    assert main(["campaign", str(config), "--out", str(out), "--backend", "inprocess"]) == 0
    text = capsys.readouterr().out
    assert "2 runs, 0 finished, 0 to resume, 2 new" in text and "2 done, 0 running, 0 queued, 0 failed" in text
    bsac = out / "agents/pendulum/pendulum-stabilize/bsac_lin_seed0"
    meta = json.loads(bsac.with_suffix(".json").read_text())
    assert meta["steps"] == 200 and meta["train_monitor"]["violations"] == 0 and meta["profile"] == "cpu"
    audit = json.loads((out / "audits/pendulum/pendulum-stabilize/bsac_lin_seed0.audit.json").read_text())
    assert audit["mode"] == "enforced" and audit["enforce"] == "lin" and audit["verdict"] == "pass"
    assert audit["steps"] == 200 and audit["violations"] == 0 and audit["mode_source"].startswith("campaign file")
    baseline = json.loads((out / "audits/pendulum/pendulum-stabilize/sac_none_seed0.audit.json").read_text())
    assert baseline["mode"] == "monitor" and baseline["counts"] is False
    state = json.loads((out / "campaign.json").read_text())
    assert {k: v["state"] for k, v in state["runs"].items()} == {
        "agents/pendulum/pendulum-stabilize/bsac_lin_seed0": "finished",
        "agents/pendulum/pendulum-stabilize/sac_none_seed0": "finished",
    }
    assert (
        "| `agents/pendulum/pendulum-stabilize/bsac_lin_seed0` | cpu | defaults | finished | 200/200 | enforced | pass"
        in (out / "summary.md").read_text()
    )
    assert "monitor | fail (informational) |" in (out / "summary.md").read_text()  # a baseline's violations don't count
    assert "2 finished runs" in (out / "reports/reproduction.md").read_text()
    mtime = bsac.with_suffix(".zip").stat().st_mtime_ns
    assert main(["campaign", str(config), "--out", str(out), "--backend", "inprocess"]) == 0
    assert "2 finished, 0 to resume, 0 new" in capsys.readouterr().out
    assert bsac.with_suffix(".zip").stat().st_mtime_ns == mtime  # neither retrained nor re-audited


def test_interrupted_run_resumes_from_its_checkpoint(tmp_path, capsys):
    """A run killed after a checkpoint (metadata never written) continues from it, not from scratch."""
    out = (tmp_path / "out").resolve()
    campaign = load_campaign(tiny_config(tmp_path, steps=300))
    run = campaign.runs[1]  # sac_none_seed0
    kwargs = run.train_kwargs(out)
    kwargs.update(steps=200, checkpoint_every=100)
    TrainRun(
        kwargs.pop("env_id"),
        kwargs.pop("spec"),
        kwargs.pop("algo"),
        kwargs.pop("rescale"),
        kwargs.pop("steps"),
        kwargs.pop("seed"),
        **kwargs,
    ).run()
    (out / f"{run.key}.json").unlink()  # as if killed between the last checkpoint and the end
    assert run_state(run, out).state == "resumable" and run_state(run, out).steps == 200
    result = run_campaign(campaign, out, "inprocess", progress_every=60, echo=lambda line: None)
    assert result.exit_code == 0
    assert "resuming sac_none_seed0 from 200 steps" in capsys.readouterr().out
    assert json.loads((out / f"{run.key}.json").read_text())["steps"] == 300


def test_a_failed_run_is_recorded_and_the_others_go_on(tmp_path):
    extra = (
        "\n[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['pendulum-avoid']\nalgos = ['sac']\nrescales = ['none']\n"
        "steps = 100\nset = {no_such_hyperparameter = 1}\n"
    )
    campaign = load_campaign(tiny_config(tmp_path, steps=100, extra=extra))
    lines: list[str] = []
    result = run_campaign(campaign, tmp_path / "out", "inprocess", train_only=True, echo=lines.append)
    assert result.exit_code == 1
    assert [p for p in result.problems if "pendulum-avoid" in p] == [
        "agents/pendulum/pendulum-avoid/sac_none_seed0: training failed: unknown hyperparameters for sac: "
        "no_such_hyperparameter"
    ]
    assert sum(s.state == "finished" for s in result.states.values()) == 2
    assert "Traceback" not in "\n".join(lines)


def test_a_run_trained_elsewhere_is_left_alone(tmp_path):
    """A run whose lock another process holds (the background queue) is not started a second time."""
    out = (tmp_path / "out").resolve()
    campaign = load_campaign(tiny_config(tmp_path, steps=100))
    run = campaign.runs[0]
    k = run.train_kwargs(out)
    holder = TrainRun(
        k.pop("env_id"), k.pop("spec"), k.pop("algo"), k.pop("rescale"), k.pop("steps"), k.pop("seed"), **k
    )
    held = holder._lock()
    try:
        assert run_state(run, out).state == "busy"
        result = run_campaign(campaign, out, "inprocess", train_only=True, echo=lambda line: None)
    finally:
        held.close()
    assert result.exit_code == 1 and result.states[run.key].state == "busy"
    assert not (out / f"{run.key}.zip").exists() and (out / f"{campaign.runs[1].key}.zip").exists()


def _policy_tensors(path: Path) -> dict:
    import io

    import torch

    with zipfile.ZipFile(path) as archive:
        return torch.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)


def _campaign_cli(*args: str, env: dict | None = None, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "sdab_verify.cli", "campaign", *args],
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env={**os.environ, **(env or {})},
        start_new_session=True,
        **kwargs,
    )


@pytest.mark.slow
def test_ray_campaign_gives_the_in_process_agents(tmp_path):
    """A 2-run campaign on a local Ray instance (127.0.0.1, 2 CPUs) trains the same agents, bit for bit."""
    config = tiny_config(tmp_path)
    proc = _campaign_cli(
        str(config), "--out", str(tmp_path / "ray"), "--num-cpus", "2", "--host", "127.0.0.1", "--progress-every", "5"
    )
    output, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, output
    assert "2 done, 0 running, 0 queued, 0 failed" in output
    assert main(["campaign", str(config), "--out", str(tmp_path / "local"), "--backend", "inprocess"]) == 0
    for stem in ("bsac_lin_seed0", "sac_none_seed0"):
        rel = f"agents/pendulum/pendulum-stabilize/{stem}.zip"
        ray_weights, local_weights = _policy_tensors(tmp_path / "ray" / rel), _policy_tensors(tmp_path / "local" / rel)
        assert ray_weights.keys() == local_weights.keys()
        assert all((ray_weights[k] == local_weights[k]).all() for k in ray_weights)


@pytest.mark.slow
def test_campaign_survives_being_killed(tmp_path):
    """SIGKILL of the whole campaign (driver, Ray, workers) mid-run; the restart resumes and finishes."""
    config = tiny_config(tmp_path, steps=2000, extra="")
    text = config.read_text().replace('profile = "cpu"', 'profile = "cpu"\ncheckpoint_every = 200')
    config.write_text(text)
    out = tmp_path / "out"
    proc = _campaign_cli(
        str(config),
        "--out",
        str(out),
        "--num-cpus",
        "2",
        "--host",
        "127.0.0.1",
        "--train-only",
        "--progress-every",
        "2",
    )
    deadline = time.time() + 300
    while time.time() < deadline and not list((out / "runs").glob("*/checkpoint.json")):
        time.sleep(1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert list((out / "runs").glob("*/checkpoint.json")), "no checkpoint before the deadline"
    time.sleep(2)
    proc = _campaign_cli(
        str(config),
        "--out",
        str(out),
        "--num-cpus",
        "2",
        "--host",
        "127.0.0.1",
        "--train-only",
        "--progress-every",
        "5",
    )
    output, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, output
    assert "to resume" in output and re.search(r"resuming \w+ from \d+ steps", output), output
    for path in (out / "agents/pendulum/pendulum-stabilize").glob("*.json"):
        assert json.loads(path.read_text())["steps"] == 2000


def test_finished_metadata_without_its_model_or_step_count_is_refused(tmp_path):
    """Was 'finished' (skipped for good, audited later with a traceback or not at all)."""
    run = load_campaign(tiny_config(tmp_path)).runs[0]
    meta = {"env_id": run.env_id, "spec_hash": run.spec_hash, "algo": run.algo, "rescale": run.rescale}
    meta |= {"seed": run.seed, "anchor_fallback": None, "profile": "cpu", "steps": 200}
    (tmp_path / run.key).parent.mkdir(parents=True)
    (tmp_path / f"{run.key}.json").write_text(json.dumps(meta))
    with pytest.raises(SdabError, match="without its model"):
        run_state(run, tmp_path)
    (tmp_path / f"{run.key}.zip").write_bytes(b"model")
    for broken in ({**meta, "steps": "200"}, [meta]):
        (tmp_path / f"{run.key}.json").write_text(json.dumps(broken))
        with pytest.raises(SdabError, match="no step count"):
            run_state(run, tmp_path)


def test_a_run_whose_training_diverged_is_failed_not_resumed(tmp_path):
    """sdab train writes progress.json state 'diverged' and exits 1 (NaN weights); resuming the same
    seed and settings from the last good checkpoint diverges again, session after session."""
    from sdab_verify.campaign.run import run_dir_for

    run = load_campaign(tiny_config(tmp_path)).runs[0]
    run_dir = run_dir_for(tmp_path / run.key, tmp_path / "runs")
    run_dir.mkdir(parents=True)
    (run_dir / "progress.json").write_text(json.dumps({"state": "running", "timesteps": 100}))
    assert run_state(run, tmp_path).state == "resumable"
    (run_dir / "progress.json").write_text(json.dumps({"state": "diverged", "timesteps": 100}))
    state = run_state(run, tmp_path)
    assert state.state == "failed" and "diverged" in state.error and str(run_dir) in state.error
