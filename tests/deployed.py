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
