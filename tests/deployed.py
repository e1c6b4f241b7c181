"""What a library deploys, for the audit tests to compare with (tests/test_audit_round5.py, round 6)."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np


def library_rollout(cls: type, path: Path, stats: Path | None, episodes: int, steps: int) -> np.ndarray:
    """What the library deploys: ``cls.load`` + ``predict(deterministic=True)``, observations through
    a VecEnv's float32 buffer and ``VecNormalize.normalize_obs``; episode i reset with seed i."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = cls.load(path, device="cpu")
    venv = None
    if stats is not None:
        venv = VecNormalize.load(str(stats), DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
        venv.training = False
    env, actions = gym.make("Pendulum-v1"), []
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        for _ in range(steps):
            batch = np.asarray(obs, np.float32)[None]
            action = model.predict(venv.normalize_obs(batch) if venv else batch, deterministic=True)[0][0]
            actions.append(np.asarray(action, np.float64))
            obs = env.step(action)[0]
    return np.array(actions)


def save_perturbed(model, folder: Path, normalized: bool) -> Path | None:
    """Save ``model`` as ``folder/agent.zip`` with weights moved off their initial values (seeded by
    the caller's torch state), and HuggingFace-layout statistics beside it when ``normalized``;
    returns the statistics' path (None without)."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    with torch.no_grad():
        for parameter in model.policy.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.5)
    folder.mkdir(parents=True, exist_ok=True)
    model.save(folder / "agent.zip")
    if not normalized:
        return None
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), clip_obs=2.0)
    venv.obs_rms.mean, venv.obs_rms.var = np.array([0.3, -0.2, 1.0]), np.array([0.5, 2.0, 3.0])
    stats = folder / "vec_normalize.pkl"
    venv.save(stats)
    return stats
