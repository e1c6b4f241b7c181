"""Writes this folder's files; run it under the old release, not in the test suite:

    pip install --no-deps --target OLD stable-baselines3==1.0 sb3-contrib==1.0 gym==0.26.2 gym-notices
    PYTHONPATH=OLD python make_files.py OUT_FOLDER

(torch, numpy and cloudpickle are the current ones; the files are renamed ``<release>-NAME``).
"""

import sys
import warnings

import gym
import numpy as np
import sb3_contrib
import stable_baselines3 as sb3
import torch as th

warnings.simplefilter("ignore")
OUT = sys.argv[1]
RNG = np.random.default_rng(0)
th.manual_seed(0)


def make(name: str, algo: str, env_id: str = "Pendulum-v1", **kwargs) -> None:
    env = gym.make(env_id)
    cls = getattr(sb3, algo, None) or getattr(sb3_contrib, algo)
    extra = {"buffer_size": 10} if algo in ("SAC", "TD3", "DDPG", "TQC") else {}
    extra.update({"PPO": {"n_steps": 8, "batch_size": 8}, "A2C": {"n_steps": 8}}.get(algo, {}))
    model = cls("MlpPolicy", env, device="cpu", **extra, **kwargs)
    with th.no_grad():
        for parameter in model.policy.parameters():
            parameter.add_(th.randn_like(parameter) * 0.3)
    model.save(f"{OUT}/{name}.zip")
    space = env.observation_space
    inside = RNG.uniform(space.low, space.high, (150, space.shape[0]))
    obs = np.concatenate([inside, RNG.normal(size=(50, space.shape[0])) * 20]).astype(np.float32)
    actions = cls.load(f"{OUT}/{name}.zip", device="cpu").predict(obs, deterministic=True)[0]
    np.save(f"{OUT}/{name}.obs.npy", obs)
    np.save(f"{OUT}/{name}.act.npy", actions)


if __name__ == "__main__":
    print(sb3.__version__, gym.__version__, sb3_contrib.__version__)
    make("a2c-rmsprop", "A2C", policy_kwargs={"net_arch": [{"pi": [8], "vf": [8]}], "activation_fn": th.nn.Tanh})
    make("a2c-sde", "A2C", use_sde=True, policy_kwargs={"net_arch": [8], "log_std_init": -1.0, "full_std": False})
    make("ddpg", "DDPG", policy_kwargs={"net_arch": [8, 8], "activation_fn": th.nn.ELU})
    make("sac", "SAC", policy_kwargs={"net_arch": {"pi": [8], "qf": [4]}, "activation_fn": th.nn.LeakyReLU})
    make(
        "ppo-old-netarch",
        "PPO",
        policy_kwargs={"net_arch": [{"pi": [8, 8], "vf": [4]}], "ortho_init": False, "squash_output": False},
    )
    make(
        "ppo-sde-squash", "PPO", use_sde=True, policy_kwargs={"net_arch": [8], "squash_output": True, "use_expln": True}
    )
    make("td3-float64", "TD3", policy_kwargs={"net_arch": [8]})
    make("tqc", "TQC", policy_kwargs={"net_arch": [8], "n_critics": 2, "n_quantiles": 5})
    make("tqc-sde", "TQC", use_sde=True, policy_kwargs={"net_arch": [8], "log_std_init": -2.0})
    make("sac-lunar", "SAC", env_id="LunarLanderContinuous-v2", policy_kwargs={"net_arch": [8]})
