"""Round 4 (H-L): enforcement during training under adversarial conditions.

A diverged (NaN) agent, a resume that is not the same run, a corrupt checkpoint, metadata that must
state what was trained (monitor counts and hyperparameters across a resume), hostile keyword
arguments of ``sdab/Bounded-v0`` and the bounds in vectorized environments.
"""

from __future__ import annotations

import functools
import json

import gymnasium
import numpy as np
import pytest
import torch

import sdab_verify.envs  # noqa: F401 -- registers sdab/Bounded-v0
from sdab_verify.cli import main
from sdab_verify.distributions import TruncatedNormal
from sdab_verify.errors import SdabError
from sdab_verify.train import TrainRun

SPEC_FILE = """
import sympy as sp
from sdab_verify.spec import Spec

c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
SPEC = Spec(name="my-pendulum", env_id="Pendulum-v1", obs=[c, s, w], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],
            act_low=[-2.0], act_high=[2.0], lower=[-1.0], upper=[{upper}], anchor=[0.0])
"""
TINY = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}


def _run(tmp_path, steps, algo="td3", rescale="none", **kwargs):
    kwargs.setdefault("overrides", TINY)
    kwargs.setdefault("checkpoint_every", 100)
    return TrainRun("Pendulum-v1", "pendulum-avoid", algo, rescale, steps, 0, out=tmp_path / "agent", **kwargs)


def _checkpoint_dir(tmp_path):
    (folder,) = (tmp_path / "runs").glob("agent-*")
    return folder


def _interrupted(tmp_path, monkeypatch, steps=100, **kwargs):
    """A run checkpointed at ``steps`` whose final files are gone (as if killed after the checkpoint)."""
    monkeypatch.chdir(tmp_path)
    _run(tmp_path, steps, **kwargs).run()
    for suffix in (".json", ".zip"):
        (tmp_path / f"agent{suffix}").unlink()
    return _checkpoint_dir(tmp_path)


# --------------------------------------------------------------------------------------------
# 1. a diverged agent: one line, exit 1, the last good checkpoint kept, no agent saved
# --------------------------------------------------------------------------------------------
def _poison_after(run, step):
    """Make the model's weights NaN once it has trained ``step`` steps (a diverged SAC/TD3 update)."""
    original = run._resume_or_new

    def poisoned(env):
        model = original(env)
        train = model.train

        def train_then_diverge(*args, **kwargs):
            train(*args, **kwargs)
            if model.num_timesteps >= step:
                with torch.no_grad():
                    for p in model.policy.parameters():
                        p.fill_(float("nan"))

        model.train = train_then_diverge
        return model

    run._resume_or_new = poisoned
    return run


@pytest.mark.parametrize("algo, rescale", [("bsac", "lin"), ("btd3", "lin"), ("td3", "none")])
def test_a_diverged_agent_is_one_line_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch, algo, rescale):
    """Before: bsac/btd3 died with torch's multi-line ValueError (a traceback from ``sdab train``);
    td3 went on acting NaN (the monitor stopped each action) and saved a NaN agent with metadata."""
    monkeypatch.chdir(tmp_path)
    run = _poison_after(_run(tmp_path, 300, algo, rescale), 150)
    with pytest.raises(SdabError, match="diverged") as err:
        run.run()
    assert err.value.exit_code == 1 and "\n" not in str(err.value)
    assert not (tmp_path / "agent.zip").exists() and not (tmp_path / "agent.json").exists()
    folder = _checkpoint_dir(tmp_path)
    assert json.loads((folder / "checkpoint.json").read_text())["timesteps"] == 100  # the good one, kept
    assert json.loads((folder / "progress.json").read_text())["state"] == "diverged"


def test_a_diverged_bsac_without_torch_validation_is_still_caught(tmp_path, monkeypatch):
    """Under ``python -O`` torch does not validate distribution parameters: a NaN actor's samples
    became 0.0 (a plausible action) and training went on silently; the weights check catches it."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(torch.distributions.Distribution, "_validate_args", False)
    run = _poison_after(_run(tmp_path, 300, "bsac", "lin"), 150)
    with pytest.raises(SdabError, match="diverged by step 200"):
        run.run()
    assert not (tmp_path / "agent.zip").exists()


def test_a_learning_rate_that_diverges_is_exit_1_from_the_cli(tmp_path, monkeypatch, capsys):
    """A real divergence, no planted NaN: --set learning_rate=1e30 makes bsac's weights NaN after
    the first update. Before: torch's multi-line ValueError, a traceback from `sdab train`."""
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--env", "Pendulum-v1", "--spec", "pendulum-avoid", "--algo", "bsac", "--steps", "300"]
    argv += ["--set", "learning_rate=1e30", "--set", "learning_starts=50", "--set", "batch_size=16"]
    argv += ["--set", 'policy_kwargs={"net_arch": [16]}', "--no-progress", "--out", str(tmp_path / "agent")]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "training diverged" in err
    assert not (tmp_path / "agent.zip").exists() and not (tmp_path / "agent.json").exists()


# --------------------------------------------------------------------------------------------
# 2. resume: only the same run
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "change",
    [
        {"overrides": {**TINY, "learning_rate": 0.5}},  # --set learning_rate=0.5
        {"profile": "paper"},
        {"anchor_fallback": "clip"},
    ],
)
def test_resume_with_other_hyperparameters_is_refused(tmp_path, monkeypatch, change):
    """Before: a checkpoint resumed under other --set values, another --profile or another anchor
    fallback, and the metadata stated the new settings for a model trained mostly with the old."""
    _interrupted(tmp_path, monkeypatch)
    with pytest.raises(SdabError, match="belongs to another run"):
        _run(tmp_path, 200, **change).run()


@pytest.mark.parametrize("change", [{"algo": "sac"}, {"rescale": "clip"}, {"seed": 1}])
def test_resume_as_another_algorithm_rescaler_or_seed_is_refused(tmp_path, monkeypatch, change):
    """The same --out with another algorithm, rescaler or seed is another run (guards the identity)."""
    _interrupted(tmp_path, monkeypatch)
    algo, rescale, seed = change.get("algo", "td3"), change.get("rescale", "none"), change.get("seed", 0)
    run = TrainRun("Pendulum-v1", "pendulum-avoid", algo, rescale, 200, seed, out=tmp_path / "agent", overrides=TINY)
    with pytest.raises(SdabError, match="belongs to another run"):
        run.run()


def test_resume_after_the_spec_file_was_edited_is_refused(tmp_path, monkeypatch):
    spec_file = tmp_path / "my_spec.py"
    spec_file.write_text(SPEC_FILE.format(upper=1.0))
    monkeypatch.chdir(tmp_path)
    kwargs = dict(out=tmp_path / "agent", overrides=TINY, checkpoint_every=100)
    TrainRun("Pendulum-v1", f"{spec_file}:SPEC", "bsac", "lin", 100, 0, **kwargs).run()
    (tmp_path / "agent.json").unlink()
    spec_file.write_text(SPEC_FILE.format(upper=1.5))  # edited between sessions: other bounds
    with pytest.raises(SdabError, match="belongs to another run.*spec"):
        TrainRun("Pendulum-v1", f"{spec_file}:SPEC", "bsac", "lin", 200, 0, **kwargs).run()


def test_resume_under_another_gymnasium_version_is_refused(tmp_path, monkeypatch):
    folder = _interrupted(tmp_path, monkeypatch)
    saved = json.loads((folder / "checkpoint.json").read_text())
    saved["env_versions"]["gymnasium"] = "0.29.1"
    (folder / "checkpoint.json").write_text(json.dumps(saved))
    with pytest.raises(SdabError, match="belongs to another run"):
        _run(tmp_path, 200).run()


def test_resume_with_the_same_settings_and_a_larger_budget_still_resumes(tmp_path, monkeypatch):
    _interrupted(tmp_path, monkeypatch)
    assert _run(tmp_path, 200).run()["steps"] == 200


@pytest.mark.parametrize(
    "damage",
    [
        lambda d: (d / "checkpoint.json").write_text('{"timesteps": 1'),  # truncated JSON
        lambda d: (d / "checkpoint.json").write_text("[1, 2]"),  # not an object
        lambda d: (d / "checkpoint.json").unlink(),  # the zip without its record
        lambda d: (d / "checkpoint.zip").write_bytes(b"PK\x03\x04 truncated"),
        lambda d: (d / "replay_buffer.pkl").write_bytes(b"\x80\x04 truncated"),
    ],
)
def test_a_corrupt_checkpoint_is_one_line_exit_2(tmp_path, monkeypatch, capsys, damage):
    """Before: json.JSONDecodeError, FileNotFoundError, zipfile.BadZipFile or pickle's error as tracebacks."""
    folder = _interrupted(tmp_path, monkeypatch)
    damage(folder)
    argv = ["train", "--env", "Pendulum-v1", "--spec", "pendulum-avoid", "--algo", "td3", "--steps", "200"]
    argv += ["--out", str(tmp_path / "agent"), "--no-progress", "--set", "learning_starts=50", "--set", "batch_size=16"]
    argv += ["--set", 'policy_kwargs={"net_arch": [16]}', "--checkpoint-every", "100"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "checkpoint" in err and folder.name in err


# --------------------------------------------------------------------------------------------
# 3. metadata states what was trained
# --------------------------------------------------------------------------------------------
def test_monitor_counts_cover_every_session_of_a_resumed_run(tmp_path, monkeypatch):
    """Before: after a resume from 100 steps to 300, train_monitor counted only the last 200 steps
    (the new session's fresh monitor) while ``steps`` said 300: violations of the first session vanished."""
    _interrupted(tmp_path, monkeypatch)
    meta = _run(tmp_path, 300).run()
    assert meta["steps"] == 300
    assert meta["train_monitor"]["steps"] == 300
    # the unconstrained baseline left the bounds in both sessions; each counted violation is kept
    assert meta["train_monitor"]["violations"] > 0
    assert meta["train_monitor"]["episodes"] >= 1


def test_hyperparameters_of_a_resumed_run_are_the_ones_the_model_used(tmp_path, monkeypatch):
    """Before: resuming a 100-step run to 300 steps reported buffer_size 300 (the new budget's clamp)
    while the model loaded from the checkpoint kept its buffer of 100."""
    _interrupted(tmp_path, monkeypatch)
    meta = _run(tmp_path, 300).run()
    from stable_baselines3 import TD3

    model = TD3.load(tmp_path / "agent.zip")
    assert meta["hyperparameters"]["buffer_size"] == model.buffer_size == 100
    assert meta["hyperparameters"]["learning_starts"] == model.learning_starts
    assert meta["resumed_at"] == [100]


def test_the_eval_log_of_a_resumed_run_has_no_records_of_lost_steps(tmp_path, monkeypatch):
    """Before: a session killed after its checkpoint at 150 had logged evaluations at 200 of a model
    that no longer exists; the resumed session logged 200 again, so the curve had two points at 200."""
    _interrupted(tmp_path, monkeypatch, steps=200, checkpoint_every=150, eval_every=50, eval_episodes=1)
    _run(tmp_path, 300, checkpoint_every=150, eval_every=50, eval_episodes=1).run()
    steps = [json.loads(line)["timesteps"] for line in (tmp_path / "agent.eval.jsonl").read_text().splitlines()]
    assert steps == [0, 50, 100, 150, 200, 250, 300]


def test_an_unconstrained_baseline_claims_no_enforcement(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    meta = _run(tmp_path, 100, checkpoint_every=0).run()
    assert meta["rescale"] == "none" and meta["enforced"] is False
    assert meta["train_monitor"]["violations"] > 0  # it left the bounds, and the metadata says so
    bounded = TrainRun("Pendulum-v1", "pendulum-avoid", "bsac", "lin", 100, 0, out=tmp_path / "b", overrides=TINY).run()
    assert bounded["enforced"] is True and bounded["train_monitor"]["violations"] == 0


# --------------------------------------------------------------------------------------------
# 4. sdab/Bounded-v0 and the rl-zoo wrapper with hostile keyword arguments; vector envs
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"spec": "pendulum-stabilize", "anchor_fallback": "bogus"}, "anchor_fallback"),
        ({"spec": "pendulum-stabilize", "anchor_fallback": True}, "anchor_fallback"),
        ({"spec": "pendulum-stabilize", "monitor": "no"}, "monitor"),
        ({"spec": "pendulum-stabilize", "env_kwargs": [1]}, "env_kwargs"),
        ({}, "spec"),
    ],
)
def test_bounded_env_hostile_kwargs_are_one_line(kwargs, message):
    """Before: an unknown anchor fallback was accepted (and failed mid-training, at the first
    infeasible anchor); ``monitor="no"`` meant yes; a non-mapping env_kwargs or no spec was a TypeError."""
    with pytest.raises(SdabError, match=message) as err:
        gymnasium.make("sdab/Bounded-v0", **kwargs)
    assert "\n" not in str(err.value)


def test_rl_zoo_wrapper_refuses_an_unknown_anchor_fallback():
    from sdab_verify.envs.bounded import bounded_wrapper

    with pytest.raises(SdabError, match="anchor_fallback"):
        bounded_wrapper(gymnasium.make("Pendulum-v1"), "pendulum-stabilize", "hyp", anchor_fallback="yes")


def test_train_run_refuses_an_unknown_anchor_fallback(tmp_path):
    with pytest.raises(SdabError, match="anchor_fallback"):
        TrainRun("Pendulum-v1", "pendulum-avoid", "bsac", "hyp", 100, 0, out=tmp_path / "a", anchor_fallback="x")


@pytest.mark.parametrize("vec", ["dummy", pytest.param("subproc", marks=pytest.mark.slow)])
def test_bounds_hold_in_sb3_vector_envs(vec):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    # the module:id form registers the env in a spawned worker too
    make = functools.partial(
        gymnasium.make, "sdab_verify.envs:sdab/Bounded-v0", spec="pendulum-avoid", rescale="hyp", anchor_fallback="clip"
    )
    cls = DummyVecEnv if vec == "dummy" else SubprocVecEnv
    venv = cls([make, make], **({} if vec == "dummy" else {"start_method": "spawn"}))
    try:
        venv.seed(0)
        venv.reset()
        extremes = np.array([[1.0], [-1.0]], dtype=np.float32)
        for k in range(120):
            actions = extremes if k % 3 else np.random.default_rng(k).uniform(-1, 1, (2, 1)).astype(np.float32)
            venv.step(actions)
        stats = venv.env_method("monitor_stats")
        assert all(s.steps >= 120 and s.violations == 0 for s in stats)
    finally:
        venv.close()


@pytest.mark.parametrize(
    "key, value",
    [
        ("exploration_std", 1e-50),  # 0 in float32: torch's multi-line ValueError after the warm-up
        ("exploration_std", 1e30),  # every exploration sample was the actor's own action
        ("exploration_std_final", 1e-50),
        ("target_policy_noise", 1e-50),
        ("target_policy_noise", 1e30),
    ],
)
def test_truncated_normal_std_hyperparameters_outside_the_tested_range_are_one_line(tmp_path, monkeypatch, key, value):
    """The truncated normal is accurate for σ in [1e-6, 1e3]; a --set value outside failed mid-training."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SdabError, match=key):
        _run(tmp_path, 100, "btd3", "lin", overrides={**TINY, key: value}).run()


def test_truncated_normal_std_hyperparameters_inside_the_range_train(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    hp = {**TINY, "exploration_std": 1e-6, "exploration_std_final": 1e3, "target_policy_noise": 0.0}
    meta = _run(tmp_path, 100, "btd3", "lin", overrides=hp, checkpoint_every=0).run()
    assert meta["train_monitor"]["violations"] == 0


# --------------------------------------------------------------------------------------------
# truncated normal at its extremes (what bsac's actor can produce: mean = tanh in float32)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_truncated_normal_at_the_actor_extremes(dtype):
    """mean exactly ±1 (tanh saturates in float32), log_std at its clamp ends (-20, 2): samples in
    [-1, 1] in the dtype, log_prob and entropy finite, implicit gradients finite."""
    means = torch.tensor([-1.0, 1.0, -1.0, 1.0, np.nextafter(1, 0), 0.0], dtype=dtype)
    log_std = torch.tensor([-20.0, -20.0, 2.0, 2.0, -20.0, -20.0], dtype=dtype)
    loc = means.repeat(2000, 1).requires_grad_()
    scale = log_std.exp().repeat(2000, 1).requires_grad_()
    x, log_prob = TruncatedNormal(loc, scale).rsample_and_log_prob()
    assert x.dtype == dtype and bool(((x >= -1) & (x <= 1)).all())
    assert bool(torch.isfinite(log_prob).all())
    assert bool(torch.isfinite(TruncatedNormal(loc, scale).entropy()).all())
    (log_prob.sum() + x.sum()).backward()
    assert bool(torch.isfinite(loc.grad).all() and torch.isfinite(scale.grad).all())


@pytest.mark.parametrize("loc, scale", [(0.3, 1e30), (-1.0, 1e12), (-1.5, 1e20), (3.0, 1e25)])
def test_truncated_normal_with_a_huge_scale_is_uniform_not_a_point(loc, scale):
    """Before: with σ = 1e30 every sample was the mean itself (Φ(α) + uZ rounded to Φ(α) in float64):
    a distribution that is uniform on [-1, 1] to 1e-30 sampled one point."""
    torch.manual_seed(0)
    x = TruncatedNormal(torch.full((20000,), loc), torch.full((20000,), scale)).sample()
    assert bool(((x >= -1) & (x <= 1)).all())
    assert abs(float(x.mean())) < 0.03 and abs(float(x.std()) - 2 / 12**0.5) < 0.02


def test_truncated_normal_refuses_an_infinite_scale():
    """Before: σ = inf passed validation; every sample was 0.0 and log_prob NaN."""
    with pytest.raises(ValueError, match="scale"):
        TruncatedNormal(torch.tensor([0.0]), torch.tensor([float("inf")]), validate_args=True)


@pytest.mark.parametrize("wrap", [gymnasium.wrappers.ClipAction, lambda e: gymnasium.wrappers.RescaleAction(e, -2, 2)])
def test_rl_zoo_wrapper_refuses_an_action_wrapper_between_the_monitor_and_the_env(wrap):
    """Before: the monitor went around ClipAction(env), so it checked the actions before the clip,
    not the ones executed (the monitor counts executed actions)."""
    from sdab_verify.envs.bounded import bounded_wrapper

    with pytest.raises(SdabError, match="ClipAction|RescaleAction"):
        bounded_wrapper(wrap(gymnasium.make("Pendulum-v1")), "pendulum-stabilize", rescale="none")


def test_rl_zoo_wrapper_accepts_sb3_monitor_around_the_env():
    from stable_baselines3.common.monitor import Monitor

    from sdab_verify.envs.bounded import bounded_wrapper

    env = bounded_wrapper(Monitor(gymnasium.make("Pendulum-v1")), "pendulum-stabilize", rescale="lin")
    env.reset(seed=0)
    env.step(np.array([1.0], dtype=np.float32))


@pytest.mark.parametrize("steps", [1.5, float("nan"), "100", True, 2.0**60])
def test_train_run_refuses_a_step_budget_that_is_not_a_whole_number(tmp_path, steps):
    """Before: TrainRun(steps=1.5) trained 1 step (int() truncated); NaN was a ValueError traceback."""
    with pytest.raises(SdabError, match="steps"):
        TrainRun("Pendulum-v1", "pendulum-avoid", "td3", "none", steps, 0, out=tmp_path / "a")


def test_an_rl_zoo_file_whose_n_timesteps_is_not_a_number_is_one_line(tmp_path):
    path = tmp_path / "td3.yml"
    path.write_text("Pendulum-v1:\n  n_timesteps: lots\n  policy: 'MlpPolicy'\n")
    with pytest.raises(SdabError, match="n_timesteps|steps"):
        TrainRun("Pendulum-v1", "pendulum-avoid", "td3", "none", None, 0, out=tmp_path / "a", hyperparams_file=path)


@pytest.mark.parametrize(
    "hp, key",
    [
        ({"policy_kwargs": {"n_critics": 100_000}}, "n_critics"),  # 23 GB, then the OOM killer
        ({"policy_kwargs": {"n_critics": 0}}, "n_critics"),
        ({"policy_kwargs": {"net_arch": [4000, 4000], "n_critics": 10}}, "n_critics"),
        ({"batch_size": 10**10}, "batch_size"),  # SB3 draws 1e10 indices (80 GB) at the first update
        ({"device": "bogus"}, "device"),  # torch's RuntimeError, a traceback
        ({"tensorboard_log": 3}, "tensorboard_log"),
    ],
)
def test_hyperparameters_that_allocate_without_bound_are_refused_before_building(hp, key):
    """Checked with check_hyperparams itself: the old code would have allocated (this machine's OOM
    killer ended the probe with n_critics=100000)."""
    from sdab_verify.hyperparams import check_hyperparams

    with pytest.raises(SdabError, match=key):
        check_hyperparams("bsac", hp)


def test_hyperparameters_of_ordinary_size_pass():
    from sdab_verify.hyperparams import check_hyperparams

    check_hyperparams(
        "bsac", {"batch_size": 256, "device": "cpu", "policy_kwargs": {"net_arch": [400, 300], "n_critics": 10}}
    )
    check_hyperparams("btd3", {"device": "cuda:0", "policy_kwargs": {"n_critics": 2}})
    check_hyperparams("sac", {"device": "auto"})
