"""`sdab train` end to end on a short budget: the invariant (monitor sees no violation, warm-up
included), metadata, evaluation log, resume from a checkpoint, clean errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sdab_verify.cli import main
from sdab_verify.errors import SdabError
from sdab_verify.spec import load as load_spec
from sdab_verify.train import TrainOptions, TrainRun, parse_steps

TINY = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}

MOUNTAIN_CAR_SPEC = """
import sympy as sp
from sdab_verify.spec import Spec

position, velocity = sp.symbols("position velocity", real=True)
SPEC = Spec(name="mountain-car-push", env_id="MountainCarContinuous-v0",
            obs=[position, velocity], obs_low=[-1.2, -0.07], obs_high=[0.6, 0.07],
            act_low=[-1.0], act_high=[1.0],
            lower=[sp.Piecewise((0.0, velocity > 0), (-1.0, True))],
            upper=[sp.Piecewise((1.0, velocity > 0), (0.0, True))], anchor=[0])
"""


@pytest.fixture
def mountain_car_spec(tmp_path):
    path = tmp_path / "mountain_car.py"
    path.write_text(MOUNTAIN_CAR_SPEC)
    return f"{path}:SPEC"


def test_short_bounded_training_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # runs/ checkpoints land here
    out = tmp_path / "agents" / "bsac_hyp_seed3"
    code = main(
        [
            "train",
            "Pendulum-v1",
            "--spec",
            "pendulum-stabilize",
            "--algo",
            "bsac",
            "--rescale",
            "hyp",
            "--anchor-fallback",
            "clip",
            "--steps",
            "300",
            "--seed",
            "3",
            "--eval-every",
            "150",
            "--eval-episodes",
            "1",
            "--out",
            str(out),
            "--no-progress",
            "--set",
            "learning_starts=100",
            "--set",
            "batch_size=32",
        ]
    )
    assert code == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["steps"] == 300 and meta["seed"] == 3 and meta["algo"] == "bsac" and meta["rescale"] == "hyp"
    assert len(meta["spec_hash"]) == 64 and meta["versions"]["stable-baselines3"]
    assert meta["spec_built_hash"] == load_spec("pendulum-stabilize").built_hash
    assert meta["options"] == {
        "norm_reward": False,
        "update_per_episode": False,
        "eval_action": "mode",
        "allow_bounded_clip": False,
    }
    # issue 13.6: the training monitor's independent cross-check counts are recorded (None = not reported)
    assert meta["train_monitor"]["reference_checks"] > 0 and meta["train_monitor"]["reference_disagreements"] == 0
    assert meta["train_monitor"] == {**meta["train_monitor"], "steps": 300, "violations": 0}
    evals = [json.loads(line) for line in out.with_suffix(".eval.jsonl").read_text().splitlines()]
    assert [e["timesteps"] for e in evals] == [0, 150, 300]
    assert all(e["monitor_violations"] == 0 and e["monitor_steps"] > 0 for e in evals)
    assert out.with_suffix(".zip").stat().st_size > 0


def test_training_resumes_from_checkpoint(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    kwargs = dict(
        out=tmp_path / "td3_none_seed0", checkpoint_every=100, overrides={"learning_starts": 50, "batch_size": 16}
    )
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


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--algo", "bsac", "--rescale", "none"], "needs a bijective rescaler"),
        (["--algo", "sac", "--rescale", "lin"], "unconstrained baseline"),
        (["--algo", "bsac", "--spec", "no-such-spec"], "no-such-spec"),
        (["--algo", "bsac", "--set", "learning_rate=oops"], "must be JSON"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    base = ["train", "Pendulum-v1", "--spec", "pendulum-stabilize", "--steps", "10"]
    assert main(base + argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_short_highway_training_run(tmp_path, monkeypatch):
    """issue 5: a short-budget btd3 run on sdab/Highway-v0 with the braking-criterion bounds."""
    monkeypatch.chdir(tmp_path)
    meta = TrainRun(
        "sdab/Highway-v0",
        "highway-braking",
        "btd3",
        "lin",
        60,
        0,
        out=tmp_path / "btd3_lin_seed0",
        eval_every=30,
        eval_episodes=1,
        overrides={"learning_starts": 20, "batch_size": 16},
    ).run()
    assert meta["steps"] == 60 and meta["train_monitor"]["violations"] == 0
    assert meta["final_eval"]["monitor_violations"] == 0 and meta["train_outcomes"].get("crash", 0) == 0


def test_env_option_and_steps_in_exponent_form(tmp_path, monkeypatch, capsys):
    """issue 17.1: ``--env`` like audit/rl-zoo3 (the positional form still works) and ``--steps 2e2``."""
    monkeypatch.chdir(tmp_path)
    code = main(
        [
            "train",
            "--env",
            "Pendulum-v1",
            "--spec",
            "pendulum-stabilize",
            "--algo",
            "sac",
            "--steps",
            "2e2",
            "--out",
            "a/sac_none_seed0",
            "--no-progress",
            "--set",
            "learning_starts=50",
            "--set",
            "batch_size=16",
        ]
    )
    assert code == 0 and json.loads((tmp_path / "a/sac_none_seed0.json").read_text())["steps"] == 200
    assert not (tmp_path / "reports").exists()  # --out honoured, nothing else written


@pytest.mark.parametrize(
    "argv, message",
    [
        (["Pendulum-v1", "--env", "LunarLander-v3"], "two environments"),
        ([], "no environment"),
        (["--env", "Pendulum-v1", "--steps", "150.5"], "positive whole number"),
        (["--env", "Pendulum-v1", "--steps", "-5"], "positive whole number"),
        (["--env", "Pendulum-v1", "--steps", "many"], "must be a number"),
        (["--env", "Pendulum-v1", "--steps", "10", "--eval-episodes", "0"], "--eval-episodes"),
        (["--env", "Pendulum-v1", "--steps", "10", "--eval-action", "mean", "--algo", "sac"], "bsac only"),
        (["--env", "Pendulum-v1", "--steps", "10", "--rescale", "clip"], "--allow-bounded-clip"),
    ],
)
def test_bad_env_or_steps_give_one_line_and_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a wrongly accepted run must not write into the working tree
    base = ["train", "--spec", "pendulum-stabilize"] + ([] if "--algo" in argv else ["--algo", "bsac"])
    assert main(base + argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_parse_steps():
    assert parse_steps("5e4") == 50_000 and parse_steps(7) == 7 and parse_steps("1_000") == 1000
    for bad in ("0", "1e400", "nan", "inf", "2.5"):
        with pytest.raises(SdabError):
            parse_steps(bad)


def test_any_box_env_trains_with_the_generic_profile(tmp_path, monkeypatch, mountain_car_spec, capsys):
    """issue 17.1: an environment without a tuned profile trains, with a note and ``profile: generic``."""
    monkeypatch.chdir(tmp_path)
    code = main(
        [
            "train",
            "--env",
            "MountainCarContinuous-v0",
            "--spec",
            mountain_car_spec,
            "--algo",
            "bsac",
            "--profile",
            "paper",
            "--steps",
            "150",
            "--no-progress",
            "--set",
            "batch_size=16",
            "--set",
            'policy_kwargs={"net_arch": [16]}',
        ]
    )
    assert code == 0
    assert "generic profile" in capsys.readouterr().out
    (meta_path,) = (tmp_path / "reports/agents/mountaincarcontinuous-v0/mountain-car-push").glob("bsac_lin_seed0.json")
    meta = json.loads(meta_path.read_text())
    assert meta["profile"] == "generic" and "not tuned" in meta["profile_note"]
    assert meta["hyperparameters"]["learning_rate"] == 3e-4 and meta["train_monitor"]["violations"] == 0


def test_unregistered_env_is_one_line(tmp_path, monkeypatch, capsys):
    spec = tmp_path / "nosuch.py"
    spec.write_text(MOUNTAIN_CAR_SPEC.replace("MountainCarContinuous-v0", "NoSuchEnv-v0"))
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--env", "NoSuchEnv-v0", "--spec", f"{spec}:SPEC", "--algo", "bsac", "--steps", "10"]) == 2
    err = capsys.readouterr().err
    assert "cannot train on NoSuchEnv-v0" in err and err.count("\n") == 1


def test_env_without_a_box_action_space_is_refused(tmp_path, monkeypatch):
    spec = tmp_path / "cartpole.py"
    spec.write_text(
        MOUNTAIN_CAR_SPEC.replace("MountainCarContinuous-v0", "CartPole-v1").replace(
            "mountain-car-push", "cartpole-bad"
        )
    )
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SdabError, match="cannot train on CartPole-v1: .*Box"):
        TrainRun("CartPole-v1", f"{spec}:SPEC", "bsac", "lin", 10, 0).run()


ZOO_FILE = """
Pendulum-v1:
  n_timesteps: !!float 2e2
  policy: 'MlpPolicy'
  learning_rate: lin_1e-3
  learning_starts: 50
  batch_size: 16
  train_freq: [1, "episode"]
  gradient_steps: -1
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.ReLU)"
  normalize: "{'norm_obs': False, 'norm_reward': True}"
"""


def test_rl_zoo_hyperparameter_file(tmp_path, monkeypatch):
    """issue 17.1: ``--hyperparams FILE.yml`` in rl-zoo3's format (budget, schedules, policy_kwargs string)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sac.yml").write_text(ZOO_FILE)
    code = main(
        [
            "train",
            "--env",
            "Pendulum-v1",
            "--spec",
            "pendulum-stabilize",
            "--algo",
            "bsac",
            "--hyperparams",
            "sac.yml",
            "--out",
            "z/bsac_lin_seed0",
            "--no-progress",
        ]
    )
    assert code == 0
    meta = json.loads((tmp_path / "z/bsac_lin_seed0.json").read_text())
    assert meta["steps"] == 200 and meta["profile"] == "file:sac.yml"
    hp = meta["hyperparameters"]
    assert hp["policy_kwargs"] == {"net_arch": [16, 16]} and hp["learning_rate"] == "lin_1e-3"
    assert hp["train_freq"] == [1, "episode"] and meta["options"]["norm_reward"] is True


@pytest.mark.parametrize(
    "entry, message",
    [
        ("  policy_kwargs: \"dict(net_arch=__import__('os').system('touch pwned'))\"", "not a literal"),
        ('  policy_kwargs: "dict(activation_fn=nn.Tanh)"', "only ReLU"),
        ("  policy_kwargs: \"open('x')\"", r"dict\(\.\.\.\) of literals"),
        ("  normalize: true", "observation normalization"),
        ("  env_wrapper: gymnasium.wrappers.TimeAwareObservation", "not supported"),
        ("  noise_type: ornstein-uhlenbeck", "only 'normal'"),
        ("  policy: CnnPolicy", "MlpPolicy"),
        ("  n_timesteps: -3", "positive whole number"),
    ],
)
def test_rl_zoo_file_refusals(tmp_path, monkeypatch, entry, message):
    """Hostile or unsupported entries: one clear error, nothing evaluated."""
    from sdab_verify.zoo import load_zoo_hyperparams

    monkeypatch.chdir(tmp_path)
    (tmp_path / "h.yml").write_text("Pendulum-v1:\n" + entry + "\n")
    with pytest.raises(SdabError, match=message):
        load_zoo_hyperparams(tmp_path / "h.yml", "Pendulum-v1")
    assert not (tmp_path / "pwned").exists()
    with pytest.raises(SdabError, match="no hyperparameters for LunarLander-v3"):
        load_zoo_hyperparams(tmp_path / "h.yml", "LunarLander-v3")


def test_reference_implementation_options(tmp_path, monkeypatch):
    """issue 18.3: reward normalization, per-episode SAC updates, mean evaluation, bsac + clip -- recorded."""
    monkeypatch.chdir(tmp_path)
    options = TrainOptions(norm_reward=True, update_per_episode=True, eval_action="mean", allow_bounded_clip=True)
    kwargs = dict(
        out=tmp_path / "bsac_clip_seed0",
        checkpoint_every=200,
        eval_every=200,
        eval_episodes=1,
        overrides=TINY,
        options=options,
    )
    meta = TrainRun("Pendulum-v1", "pendulum-stabilize", "bsac", "clip", 200, 0, **kwargs).run()
    assert meta["options"] == {
        "norm_reward": True,
        "update_per_episode": True,
        "eval_action": "mean",
        "allow_bounded_clip": True,
    }
    assert meta["hyperparameters"]["train_freq"] == [1, "episode"] and meta["hyperparameters"]["gradient_steps"] == -1
    assert meta["final_eval"]["eval_action"] == "mean" and meta["train_monitor"]["violations"] == 0
    (run_dir,) = (tmp_path / "runs").glob("bsac_clip_seed0-*")
    assert (run_dir / "vecnormalize.pkl").exists()
    # resuming with other options is another run: refused
    with pytest.raises(SdabError, match="belongs to another run"):
        TrainRun(
            "Pendulum-v1",
            "pendulum-stabilize",
            "bsac",
            "clip",
            300,
            0,
            **dict(kwargs, options=TrainOptions(allow_bounded_clip=True)),
        ).run()
    # per-episode updates collect whole episodes (200 steps on Pendulum): the budget rounds up to one
    assert TrainRun("Pendulum-v1", "pendulum-stabilize", "bsac", "clip", 300, 0, **kwargs).run()["steps"] == 400


def test_checkpoint_of_the_older_layout_resumes(tmp_path, monkeypatch):
    """The background queue's checkpoints (relative stem, no absolute path recorded) keep resuming."""
    monkeypatch.chdir(tmp_path)
    stem = "agents/pendulum/pendulum-avoid/sac_none_seed0"
    TrainRun(
        "Pendulum-v1", "pendulum-avoid", "sac", "none", 100, 0, out=stem, checkpoint_every=100, overrides=TINY
    ).run()
    (ckpt,) = (tmp_path / "runs").glob("sac_none_seed0-*/checkpoint.json")
    saved = json.loads(ckpt.read_text())
    del saved["stem_abs"]
    ckpt.write_text(json.dumps(saved))
    (tmp_path / f"{stem}.json").unlink()
    # the same run seen from elsewhere (an absolute --out and an absolute --runs-dir, as sdab campaign does)
    monkeypatch.chdir("/")
    meta = TrainRun(
        "Pendulum-v1",
        "pendulum-avoid",
        "sac",
        "none",
        200,
        0,
        out=tmp_path / stem,
        runs_dir=tmp_path / "runs",
        overrides=TINY,
    ).run()
    assert meta["steps"] == 200


def test_one_run_one_process(tmp_path, monkeypatch):
    """Two processes on the same run would corrupt its checkpoints: the second is refused."""
    monkeypatch.chdir(tmp_path)
    first = TrainRun("Pendulum-v1", "pendulum-avoid", "sac", "none", 100, 0, out=tmp_path / "s", overrides=TINY)
    held = first._lock()
    try:
        with pytest.raises(SdabError, match="being trained by another process"):
            TrainRun("Pendulum-v1", "pendulum-avoid", "sac", "none", 100, 0, out=tmp_path / "s", overrides=TINY).run()
    finally:
        held.close()
    assert first.run()["steps"] == 100
    progress = json.loads(next((tmp_path / "runs").glob("s-*/progress.json")).read_text())
    assert progress["state"] == "finished" and progress["timesteps"] == 100 == progress["total"]


# --------------------------------------------------------------------------------------------
# issue 17.1: bounded training from plain SB3 and rl-zoo3
# --------------------------------------------------------------------------------------------
def test_registered_bounded_env_trains_with_plain_sb3(tmp_path, monkeypatch):
    """``gym.make("sdab/Bounded-v0", env_id=..., spec=..., rescale=...)``: a plain SB3 script, monitored."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import SAC

    import sdab_verify.envs  # noqa: F401 -- registers sdab/Bounded-v0

    monkeypatch.chdir(tmp_path)
    env = gym.make("sdab/Bounded-v0", env_id="Pendulum-v1", spec="pendulum-stabilize", rescale="lin")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    assert env.unwrapped.inner.unwrapped.spec.id == "Pendulum-v1"  # the inner env keeps its identity
    SAC("MlpPolicy", env, learning_starts=50, batch_size=16, policy_kwargs={"net_arch": [16]}, seed=0).learn(150)
    stats = env.unwrapped.monitor_stats()
    assert stats.steps == 150 and stats.violations == 0
    # the same stack without enforcement: an unconstrained agent, counted
    raw = gym.make("sdab/Bounded-v0", spec="pendulum-stabilize", rescale="none")
    raw.reset(seed=0)
    for _ in range(50):
        raw.step(np.array([2.0], np.float32))
    assert raw.unwrapped.monitor_stats().violations > 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"env_id": "LunarLander-v3", "spec": "pendulum-stabilize"}, "is for Pendulum-v1, not LunarLander-v3"),
        ({"spec": "pendulum-stabilize", "rescale": "sigmoid"}, "unknown rescale"),
        ({"spec": "no-such-spec"}, "no-such-spec"),
    ],
)
def test_bounded_env_refuses_what_does_not_fit(kwargs, message):
    import gymnasium as gym

    import sdab_verify.envs  # noqa: F401

    with pytest.raises(SdabError, match=message):
        gym.make("sdab/Bounded-v0", **kwargs)


def test_rl_zoo_env_wrapper_refuses_another_env():
    import gymnasium as gym

    from sdab_verify.envs.bounded import bounded_wrapper

    with pytest.raises(SdabError, match="is for Pendulum-v1, not MountainCarContinuous-v0"):
        bounded_wrapper(gym.make("MountainCarContinuous-v0"), "pendulum-stabilize")


ZOO_WRAPPER_FILE = """
Pendulum-v1:
  n_timesteps: 300
  policy: 'MlpPolicy'
  learning_starts: 100
  batch_size: 32
  policy_kwargs: "dict(net_arch=[16])"
  env_wrapper:
    - sdab_verify.envs.bounded.bounded_wrapper:
        spec: pendulum-stabilize
        rescale: hyp
        anchor_fallback: clip
"""


@pytest.mark.slow
def test_rl_zoo_trains_a_bounded_agent(tmp_path):
    """rl-zoo3's own ``train`` (bsac registered) with sdab's env_wrapper; the agent audits clean, enforced."""
    import subprocess
    import sys

    pytest.importorskip("rl_zoo3")
    from sdab_verify.audit import audit

    (tmp_path / "bsac.yml").write_text(ZOO_WRAPPER_FILE)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sdab_verify.zoo",
            "train",
            "--algo",
            "bsac",
            "--env",
            "Pendulum-v1",
            "-conf",
            "bsac.yml",
            "-f",
            "logs",
            "--seed",
            "0",
            "--eval-freq",
            "-1",
            "--device",
            "cpu",
            "--vec-env",
            "dummy",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (model,) = (tmp_path / "logs" / "bsac").glob("Pendulum-v1_*/Pendulum-v1.zip")
    result = audit(model, "pendulum-stabilize", enforce="hyp", anchor_fallback="clip", episodes=1, report_dir=None)
    assert result["verdict"] == "pass" and result["steps"] == 200 and result["violations"] == 0


def test_training_metadata_counts_a_compiler_bug_the_monitor_cannot_see(tmp_path, monkeypatch):
    """issue 13.6: wrapper and monitor share the compiled evaluator; a planted bug there gives 0
    violations, and the training metadata's reference disagreements show it."""
    import numpy as np

    from sdab_verify.spec import load

    monkeypatch.chdir(tmp_path)
    spec = load("pendulum-stabilize")
    original = spec.bounds

    def compiled(obs):  # the upper bound a quarter of the interval too low, everywhere
        low, high = original(obs)
        return low, high - 0.25 * (high - low)

    monkeypatch.setattr(spec, "bounds", compiled)
    meta = TrainRun(
        "Pendulum-v1", spec, "bsac", "lin", 300, 0, out=tmp_path / "b", overrides=TINY, eval_episodes=1
    ).run()
    monitor = meta["train_monitor"]
    assert monitor["violations"] == 0  # invisible to the bounds check
    assert monitor["reference_checks"] > 0 and monitor["reference_disagreements"] > 0
    assert np.isfinite(monitor["reference_max_deviation"]) and monitor["reference_max_deviation"] > 0


def test_a_checkpoint_killed_mid_save_leaves_the_previous_one(tmp_path, monkeypatch):
    """SB3's model.save writes in place: a session killed mid-checkpoint left a truncated
    checkpoint.zip that the next session could not resume from. Each file is now replaced atomically."""
    monkeypatch.chdir(tmp_path)
    kwargs = dict(out=tmp_path / "td3_none_seed0", checkpoint_every=100, overrides={"learning_starts": 50})
    TrainRun("Pendulum-v1", "pendulum-avoid", "td3", "none", 100, 0, **kwargs).run()
    (folder,) = (tmp_path / "runs").glob("td3_none_seed0-*")
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.suffix in (".zip", ".pkl")}
    assert set(before) == {"checkpoint.zip", "replay_buffer.pkl"}

    from stable_baselines3 import TD3

    def killed_mid_save(self, path, *args, **kwargs):
        Path(path).write_bytes(b"PK\x03\x04 truncated")  # what a kill in the middle of the zip leaves
        raise KeyboardInterrupt

    monkeypatch.setattr(TD3, "save", killed_mid_save)
    with pytest.raises(KeyboardInterrupt):
        TrainRun("Pendulum-v1", "pendulum-avoid", "td3", "none", 200, 0, **kwargs).run()
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.suffix in (".zip", ".pkl")} == before
    assert not [p for p in folder.iterdir() if ".tmp" in p.name]


def test_an_output_stem_that_is_a_directory_is_refused(tmp_path, capsys):
    """SB3 saved to '<dir>_2' with a warning while the metadata named '<dir>': the agent was lost."""
    (tmp_path / "agent.zip").mkdir()
    argv = ["train", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "sac", "--rescale", "none"]
    assert main([*argv, "--steps", "10", "--out", str(tmp_path / "agent"), "--no-progress"]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert not (tmp_path / "agent.json").exists()
