"""``sdab bench certify``: checked env steps/s of the campaign's harness vs raw env steps/s, same run."""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from sdab_verify.fuzz.cases import MLP, EnvCase, RolloutCase
from sdab_verify.fuzz.harness import run_rollout
from sdab_verify.spec import Spec

__all__ = ["bench_certify"]


def bench_certify(steps: int = 4000, n_envs: int = 4, seed: int = 0, rounds: int = 5) -> dict:
    """Checked env steps/s (the campaign's vector env: enforced, monitored) vs raw env steps/s, same run.

    Both sides step a ``SyncVectorEnv`` of ``n_envs`` sub-envs with the same random-MLP policy;
    the raw side gets the policy's output mapped linearly onto the static action space. The two
    sides take turns for ``rounds`` rounds; each keeps its best round (a burst of load on a
    shared machine then costs one round, not the ratio).
    """
    import os

    from sdab_verify.spec import load

    load_average = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows = []
    for name in ("pendulum-stabilize", "lunar-stabilize"):
        spec = load(name)
        policy = MLP(
            {
                "seed": seed,
                "widths": [16],
                "scale": 1.0,
                "activation": "tanh",
                "head": "tanh",
                "dtype": "float32",
                "act_dim": spec.act_dim,
                "obs_low": list(spec.obs_low),
                "obs_high": list(spec.obs_high),
            }
        )
        horizon = max(1, steps // n_envs)
        case = RolloutCase(name, "lin", [EnvCase(spec.env_id, seed + i) for i in range(n_envs)], policy, horizon)
        run_rollout(RolloutCase(name, "lin", case.envs, policy, 5))  # build the cached stacks first
        checked_rate = raw_rate = 0.0
        for _ in range(rounds):
            t0 = time.perf_counter()
            outcome = run_rollout(case)
            checked_rate = max(checked_rate, outcome.steps / (time.perf_counter() - t0))
            raw_steps, raw = _raw_rollout(spec, policy, n_envs, horizon, seed)
            raw_rate = max(raw_rate, raw_steps / raw)
        rows.append(
            {
                "env": spec.env_id,
                "spec": name,
                "n_envs": n_envs,
                "checked_steps_per_s": checked_rate,
                "raw_steps_per_s": raw_rate,
                "ratio": checked_rate / raw_rate,
                "target_ratio": 0.3,
                "checked_steps": outcome.steps,
                "raw_steps": raw_steps,
            }
        )
    notes = (
        "checked = the certify campaign's SyncVectorEnv of raw env -> BoundsMonitor -> BoundedActionWrapper "
        "(lin) -> refusal guard, policy included; raw = SyncVectorEnv of the bare env with the same policy; "
        f"one process, the two sides taking turns for {rounds} rounds, best round each (steps per round "
        "in the last columns). Target (issue 6): ratio >= 0.3. "
        f"1-minute load average when the benchmark started: {load_average:.1f} (absolute rates scale with it; "
        "the ratios much less)."
    )
    return {"rows": rows, "notes": notes}


def _raw_rollout(spec: Spec, policy: Any, n_envs: int, horizon: int, seed: int) -> tuple[int, float]:
    import sdab_verify.envs  # noqa: F401

    vec = gym.vector.SyncVectorEnv([lambda: gym.make(spec.env_id, **spec.env_kwargs) for _ in range(n_envs)])
    low, high = spec.act_low, spec.act_high
    obs, _ = vec.reset(seed=[seed + i for i in range(n_envs)])
    policy.reset([seed + i for i in range(n_envs)])
    t0 = time.perf_counter()
    for t in range(horizon):
        a = policy(obs, t)
        obs, *_ = vec.step((low + (high - low) * (a + 1) / 2).astype(np.float32))
    seconds = time.perf_counter() - t0
    vec.close()
    return n_envs * horizon, seconds
