"""``sdab bench audit``: an audit's rollout against a raw rollout of the same agent, side by side.

Two agents: an untrained SB3 SAC with the paper's [400, 300] networks on Pendulum (monitor mode),
and a highway BTD3 (the shipped ``reports/agents/highway/highway-braking/btd3_lin_seed0.zip`` when
present, else an untrained one) through the enforcement wrapper (enforced mode). Same loaded agent,
same seeds, torch on one thread; raw and audited episodes alternate ``rounds`` times so machine
load hits both sides, and each side's best round counts.

* **raw** -- ``predict`` + ``env.step`` on the env the agent is deployed in (Pendulum; the highway
  env under the enforcement wrapper, no monitor).
* **audit rollout** -- :func:`sdab_verify.audit.rollout` on the audit's env (the monitor with its
  sampled symbolic reference, the wrapper for the enforced agent) writing a Rerun trace; the
  monitored env is made and the trace opened/closed inside the timed region of each round.

The report folder (matplotlib plots: ~2-4 s, a fixed cost per audit) is not part of the ratio;
:func:`bench_audit` times one ``audit()`` call with its report separately (``full_audit_s``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

SHIPPED_HIGHWAY = Path("reports/agents/highway/highway-braking/btd3_lin_seed0.zip")


def bench_audit(
    rounds: int = 3, steps_per_round: int = 200, seed: int = 0, targets: tuple[str, ...] = ("pendulum", "highway")
) -> dict[str, Any]:
    """Best-of-``rounds`` seconds per step, raw vs audit rollout, per agent; ratio = audit / raw.

    :param rounds: alternating (raw, audit) episode pairs per agent.
    :param steps_per_round: steps per episode (the env's time limit is set to it).
    :param seed: episode seeds are ``seed + round``.
    :param targets: which agents (``"pendulum"``, ``"highway"``).
    """
    import rerun  # noqa: F401 -- a process start-up cost, paid before timing like torch's and SB3's
    import torch

    torch.set_num_threads(1)
    rows, notes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for target in targets:
            agent_path, spec, enforce, note = _agent(target, Path(tmp), seed)
            notes.append(note)
            rows += _measure(target, agent_path, spec, enforce, rounds, steps_per_round, seed, Path(tmp))
    text = (
        "; ".join(notes) + f". Best of {rounds} alternating episodes of {steps_per_round} steps per side, "
        f"torch 1 thread; the audit side includes making the monitored env and opening/closing the .rrd "
        f"trace each round; imports and one warm-up of each side are untimed; the report folder is timed "
        f"separately (one full audit() call). Target (issue 16): audit <= 1.5x raw on highway."
    )
    return {"rows": rows, "notes": text}


def _agent(target: str, tmp: Path, seed: int) -> tuple[Path, Any, str | None, str]:
    import gymnasium as gym

    from sdab_verify.spec import load

    if target == "pendulum":
        from stable_baselines3 import SAC

        path = tmp / "sac.zip"
        SAC(
            "MlpPolicy",
            gym.make("Pendulum-v1"),
            policy_kwargs={"net_arch": [400, 300]},
            buffer_size=1,
            seed=seed,
            device="cpu",
        ).save(path)
        return path, load("pendulum-stabilize"), None, "pendulum: untrained SAC [400, 300], monitor mode"
    if target != "highway":
        raise ValueError(f"unknown bench_audit target {target!r}")
    spec = load("highway-braking")
    if SHIPPED_HIGHWAY.is_file():
        return SHIPPED_HIGHWAY, spec, "lin", f"highway: {SHIPPED_HIGHWAY} (BTD3, --enforce lin)"
    from sdab_verify.algos import BTD3
    from sdab_verify.wrappers import make_env

    path = tmp / "btd3.zip"
    BTD3("MlpPolicy", make_env(spec, "lin", monitor=False), buffer_size=1, seed=seed, device="cpu").save(path)
    return path, spec, "lin", "highway: untrained BTD3 (shipped agent not found), --enforce lin"


def _measure(
    target: str, agent_path: Path, spec: Spec, enforce: str | None, rounds: int, steps: int, seed: int, tmp: Path
) -> list[dict[str, Any]]:
    from sdab_verify.audit.core import _Recorder, audit, rollout
    from sdab_verify.loading import load_agent
    from sdab_verify.traces import TraceWriter
    from sdab_verify.wrappers import make_env

    raw_env = make_env(spec, enforce, monitor=False, max_episode_steps=steps)
    agent = load_agent(agent_path, raw_env)
    _raw_rollout(agent, raw_env, seed)  # untimed warm-ups: torch's first calls, rerun's lazy imports
    TraceWriter(tmp / "warmup.rrd", spec.obs_names, spec.act_dim).close()
    best = {"raw": (float("inf"), 0), "audit": (float("inf"), 0)}
    for r in range(rounds):
        start = time.perf_counter()
        n = _raw_rollout(agent, raw_env, seed + r)
        best["raw"] = min(best["raw"], ((time.perf_counter() - start) / n, n))

        start = time.perf_counter()
        recorder = _Recorder()
        env = make_env(spec, enforce, monitor=True, on_violation=recorder.on_violation, max_episode_steps=steps)
        with TraceWriter(tmp / f"audit{r}.rrd", spec.obs_names, spec.act_dim) as writer:
            recorder.writer = writer
            n = len(rollout(agent, env, spec, episodes=1, seed=seed + r, recorder=recorder).episode)
        env.close()
        best["audit"] = min(best["audit"], ((time.perf_counter() - start) / n, n))
    raw_env.close()
    start = time.perf_counter()
    audit(
        agent_path,
        spec,
        enforce=enforce,
        episodes=1,
        max_steps=steps,
        seed=seed,
        rerun=tmp / "full.rrd",
        report_dir=tmp / "reports",
    )
    full = time.perf_counter() - start
    raw_us, audit_us = (1e6 * best[k][0] for k in ("raw", "audit"))
    return [
        {
            "agent": target,
            "mode": "raw rollout (predict + env.step)",
            "steps": best["raw"][1],
            "us_per_step": raw_us,
            "ratio_to_raw": 1.0,
            "full_audit_s": "-",
        },
        {
            "agent": target,
            "mode": "audit rollout (monitor + reference + Rerun trace)",
            "steps": best["audit"][1],
            "us_per_step": audit_us,
            "ratio_to_raw": audit_us / raw_us,
            "full_audit_s": full,
        },
    ]


def _raw_rollout(agent: Any, env: Any, seed: int) -> int:
    obs, _ = env.reset(seed=seed)
    steps, done = 0, False
    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        obs, _reward, terminated, truncated, _info = env.step(action)
        done = terminated or truncated
        steps += 1
    return steps
