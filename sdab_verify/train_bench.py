"""``sdab bench train``: env steps/s raw vs wrapped (enforcement, the monitor with and without its
symbolic cross-check) and training steps/s of bsac vs sac and btd3 vs td3, measured side by side."""

from __future__ import annotations

import time
from typing import Any


def _env_steps_per_s(makers: dict[str, Any], steps: int, rounds: int = 5, seed: int = 0) -> dict[str, float]:
    """Steps/s of each env, measured interleaved: ``rounds`` rounds of ``steps`` steps per env, the
    envs taking turns, best round kept (so a burst of load on a shared machine hits one round of
    one env, not a whole column)."""
    envs, actions, best = {}, {}, {}
    for name, make in makers.items():
        env = envs[name] = make()
        env.reset(seed=seed)
        env.action_space.seed(seed)
        actions[name] = [env.action_space.sample() for _ in range(256)]
    for _ in range(rounds):
        for name, env in envs.items():
            acts = actions[name]
            start = time.perf_counter()
            for t in range(steps):
                _, _, term, trunc, _ = env.step(acts[t % 256])
                if term or trunc:
                    env.reset()
            best[name] = max(best.get(name, 0.0), steps / (time.perf_counter() - start))
    for env in envs.values():
        env.close()
    return best


def bench_train(env_steps: int = 4000, train_steps: int = 1000) -> dict:
    """`sdab bench train`: env steps/s raw vs wrapped (enforcement, enforcement + monitor) and the
    training steps/s of bsac vs sac and btd3 vs td3 (:func:`sdab_verify.algos.bench_algos`), same run."""
    import gymnasium as gym

    from sdab_verify.algos import bench_algos
    from sdab_verify.spec import load
    from sdab_verify.wrappers import make_env

    rows = []
    for env_id, spec_name in (("Pendulum-v1", "pendulum-stabilize"), ("LunarLander-v3", "lunar-stabilize")):
        spec = load(spec_name)
        makers = {"raw": lambda e=env_id, s=spec: gym.make(e, **s.env_kwargs)}
        for label, method, monitor_kwargs in _BENCH_VARIANTS:
            fallback = "clip" if method in ("pwl", "hyp") else None
            makers[label] = lambda s=spec, m=method, kw=monitor_kwargs, fb=fallback: make_env(
                s, m, anchor_fallback=fb, **kw
            )
        rates = _env_steps_per_s(makers, env_steps)
        raw = rates["raw"]
        for label, _, _ in _BENCH_VARIANTS:
            wrapped = rates[label]
            rows.append(
                {
                    "what": f"{env_id} {label}",
                    "raw_steps_per_s": raw,
                    "steps_per_s": wrapped,
                    "ratio": wrapped / raw,
                    "overhead_us_per_step": 1e6 * (1 / wrapped - 1 / raw),
                }
            )
    algos = bench_algos(steps=train_steps)
    rows += _reference_cost_rows(rows, algos)
    for r in algos["ratios"]:
        rows.append(
            {
                "what": f"training {r['name']}",
                "raw_steps_per_s": "",
                "steps_per_s": "",
                "ratio": r["value"],
                "overhead_us_per_step": "",
            }
        )
    for r in algos["rows"]:
        rows.append(
            {
                "what": f"training {r['algo']} steps/s",
                "raw_steps_per_s": "",
                "steps_per_s": r["steps_per_s"],
                "ratio": "",
                "overhead_us_per_step": "",
            }
        )
    notes = (
        "Env rows: random actions, raw = gymnasium.make alone; the wrapper evaluates the spec and "
        "rescales every step (pwl/hyp with anchor_fallback=clip); 'monitor' = the training monitor as "
        "make_env builds it by default (with its default symbolic reference sampling, issue 13.6), "
        "'no reference' = the monitor without the symbolic cross-check, 'reference every step' = the "
        "cross-check on all steps ('reference cost' rows: their difference as a fraction of one sac training "
        "step at the training rows' rate); raw and wrapped envs take turns, "
        f"5 rounds of {env_steps} steps each, best round per env. Training rows: "
        f"{algos.get('settings', {})}. Targets (issue 4): bsac/sac >= 0.9; wrapper overhead <= 20 us/step "
        "on Pendulum."
    )
    return {"rows": rows, "notes": notes}


def _reference_cost_rows(rows: list[dict], algos: dict) -> list[dict]:
    """The symbolic cross-check's cost (issue 13.6) as a fraction of one sac training step, per env."""
    sac = next(r["steps_per_s"] for r in algos["rows"] if r["algo"] == "sac")
    per_env: dict[str, dict[str, float]] = {}
    for row in rows:
        env_id, _, label = row["what"].partition(" ")
        per_env.setdefault(env_id, {})[label] = row["steps_per_s"]
    out = []
    for env_id, rates in per_env.items():
        off = rates.get("wrapped lin + monitor, no reference")
        for label in ("wrapped lin + monitor", "wrapped lin + monitor, reference every step"):
            if off and rates.get(label):
                cost = 1 / rates[label] - 1 / off  # seconds per env step
                out.append(
                    {
                        "what": f"{env_id} reference cost ({label.split(', ')[-1] if ', ' in label else 'sampled'})"
                        " per sac training step",
                        "raw_steps_per_s": "",
                        "steps_per_s": "",
                        "ratio": cost * sac,
                        "overhead_us_per_step": 1e6 * cost,
                    }
                )
    return out


#: (label, rescaler, make_env monitor arguments) of the env rows of ``sdab bench train``
_BENCH_VARIANTS = (
    ("wrapped lin", "lin", {"monitor": False}),
    ("wrapped pwl", "pwl", {"monitor": False}),
    ("wrapped hyp", "hyp", {"monitor": False}),
    ("wrapped lin + monitor, no reference", "lin", {"monitor": True, "reference": False}),
    ("wrapped lin + monitor", "lin", {"monitor": True}),
    ("wrapped lin + monitor, reference every step", "lin", {"monitor": True, "reference": True, "reference_every": 1}),
)
