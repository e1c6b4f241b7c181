"""`sdab train` end to end on a short budget: the invariant (monitor sees no violation, warm-up
included), metadata, evaluation log, resume from a checkpoint, clean errors."""
from __future__ import annotations

import json

import pytest

from sdab_verify.cli import main
from sdab_verify.errors import SdabError
from sdab_verify.train import TrainRun


def test_short_bounded_training_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # runs/ checkpoints land here
    out = tmp_path / "agents" / "bsac_hyp_seed3"
    code = main(["train", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "bsac", "--rescale", "hyp",
                 "--anchor-fallback", "clip", "--steps", "300", "--seed", "3", "--eval-every", "150",
                 "--eval-episodes", "1", "--out", str(out), "--no-progress", "--set", "learning_starts=100",
                 "--set", "batch_size=32"])
    assert code == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["steps"] == 300 and meta["seed"] == 3 and meta["algo"] == "bsac" and meta["rescale"] == "hyp"
    assert len(meta["spec_hash"]) == 64 and meta["versions"]["stable_baselines3"]
    assert meta["train_monitor"] == {**meta["train_monitor"], "steps": 300, "violations": 0}
    evals = [json.loads(line) for line in out.with_suffix(".eval.jsonl").read_text().splitlines()]
    assert [e["timesteps"] for e in evals] == [0, 150, 300]
    assert all(e["monitor_violations"] == 0 and e["monitor_steps"] > 0 for e in evals)
    assert out.with_suffix(".zip").stat().st_size > 0


def test_training_resumes_from_checkpoint(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    kwargs = dict(out=tmp_path / "td3_none_seed0", checkpoint_every=100,
                  overrides={"learning_starts": 50, "batch_size": 16})
    TrainRun("Pendulum-v1", "pendulum-avoid", "td3", "none", 200, 0, **kwargs).run()
    (ckpt,) = (tmp_path / "runs").glob("td3_none_seed0-*/checkpoint.json")
    assert json.loads(ckpt.read_text())["timesteps"] == 200
    meta = TrainRun("Pendulum-v1", "pendulum-avoid", "td3", "none", 300, 0, **kwargs).run()
    assert meta["steps"] == 300  # continued from 200, not from scratch
    # the same file name under another folder (another spec) never picks up this checkpoint
    other = dict(kwargs, out=tmp_path / "other" / "td3_none_seed0")
    assert TrainRun("Pendulum-v1", "pendulum-stabilize", "td3", "none", 100, 0, **other).run()["steps"] == 100
    # a checkpoint of another run under the same path is refused, not silently resumed
    with pytest.raises(SdabError, match="belongs to another run"):
        TrainRun("Pendulum-v1", "pendulum-stabilize", "td3", "none", 400, 0, **kwargs).run()


@pytest.mark.parametrize("argv, message", [
    (["--algo", "bsac", "--rescale", "none"], "needs a bijective rescaler"),
    (["--algo", "sac", "--rescale", "lin"], "unconstrained baseline"),
    (["--algo", "bsac", "--spec", "no-such-spec"], "no-such-spec"),
    (["--algo", "bsac", "--set", "learning_rate=oops"], "must be JSON"),
])
def test_bad_arguments_give_one_line_and_exit_2(argv, message, capsys):
    base = ["train", "Pendulum-v1", "--spec", "pendulum-stabilize", "--steps", "10"]
    assert main(base + argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_short_highway_training_run(tmp_path, monkeypatch):
    """issue 5: a short-budget btd3 run on sdab/Highway-v0 with the braking-criterion bounds."""
    monkeypatch.chdir(tmp_path)
    meta = TrainRun("sdab/Highway-v0", "highway-braking", "btd3", "lin", 60, 0, out=tmp_path / "btd3_lin_seed0",
                    eval_every=30, eval_episodes=1, overrides={"learning_starts": 20, "batch_size": 16}).run()
    assert meta["steps"] == 60 and meta["train_monitor"]["violations"] == 0
    assert meta["final_eval"]["monitor_violations"] == 0 and meta["train_outcomes"].get("crash", 0) == 0
