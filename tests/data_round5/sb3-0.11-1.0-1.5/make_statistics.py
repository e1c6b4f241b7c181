"""Writes this folder's ``<release>-vn*.pkl`` statistics; run under the old release like
``make_files.py`` (``PYTHONPATH=OLD python make_statistics.py OUT_FOLDER``)."""

import sys
import warnings

import gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

warnings.simplefilter("ignore")


def make(out: str, name: str, **kwargs) -> None:
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), **kwargs)
    if getattr(venv, "norm_obs", True) and hasattr(venv, "obs_rms"):
        venv.obs_rms.mean = np.array([0.3, -0.2, 1.0])
        venv.obs_rms.var = np.array([2.0, 0.5, 3.0])
        venv.obs_rms.count = 17.0
    venv.save(f"{out}/{name}.pkl")
    obs = np.random.default_rng(0).normal(size=(64, 3)).astype(np.float32) * 4
    loaded = VecNormalize.load(f"{out}/{name}.pkl", DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    loaded.training = False
    np.save(f"{out}/{name}.obs.npy", obs)
    np.save(f"{out}/{name}.norm.npy", loaded.normalize_obs(obs))


if __name__ == "__main__":
    make(sys.argv[1], "vn", clip_obs=3.0, epsilon=1e-5)
    make(sys.argv[1], "vn-noobs", norm_obs=False)
