"""Synthetic agent folders for the report tests: eval logs and metadata in the layout ``sdab train``
writes (documented in :mod:`sdab_verify.train`), no trained model. Everything goes under a given folder."""

from __future__ import annotations

import json
from pathlib import Path

ENV_IDS = {"pendulum": "Pendulum-v1", "lunar": "LunarLander-v3", "highway": "sdab/Highway-v0"}


def eval_record(
    t: int,
    mean_return: float,
    episodes: int = 5,
    length: float = 200.0,
    outcomes: dict | None = None,
    violations: int = 0,
    crashes: int = 0,
    train_crashes: int = 0,
) -> dict:
    return {
        "mean_return": mean_return,
        "std_return": 10.0,
        "mean_length": length,
        "outcomes": outcomes or {"done": 1.0},
        "crashes": crashes,
        "monitor_steps": int(episodes * length),
        "monitor_violations": violations,
        "timesteps": t,
        "wall_s": 1.0,
        "train_monitor_steps": t,
        "train_monitor_violations": 0,
        "train_crashes": train_crashes,
    }


def write_run(
    agents: Path,
    env: str,
    spec: str,
    stem: str,
    returns: list[float],
    *,
    every: int = 1000,
    finished: bool = True,
    train_violations: int = 0,
    outcomes: list[dict] | None = None,
    length: float = 200.0,
    net: list[int] = (64, 64),
    monitored: int | None = None,
    crashes: list[int] | None = None,
    train_crashes: list[int] | None = None,
    options: dict | None = None,
    hyperparameters: dict | None = None,
    monitor_log: list[int | None] | None = None,
) -> Path:
    """One run ``agents/env/spec/stem.{eval.jsonl,json}`` with evaluations every ``every`` steps.

    :param crashes: crashed evaluation episodes per evaluation; :param train_crashes: the running count
        of crashed training episodes at each evaluation (the eval log's ``train_crashes``).
    :param options: the metadata's ``options`` (None: not recorded, as before the trainer had them).
    :param monitor_log: each record's ``train_monitor_steps`` (default: its timestep, one process; None
        in the list: the key is absent, as in older logs); a resumed run's counter restarts per process.
    """
    algo, rescale, seed = stem.split("_")
    folder = agents / env / spec
    folder.mkdir(parents=True, exist_ok=True)
    n = len(returns)
    records = [
        eval_record(
            k * every,
            r,
            length=length,
            outcomes=(outcomes or [None] * n)[k],
            crashes=(crashes or [0] * n)[k],
            train_crashes=(train_crashes or [0] * n)[k],
        )
        for k, r in enumerate(returns)
    ]
    for record, logged in zip(records, monitor_log or [r["timesteps"] for r in records]):
        record["train_monitor_steps"] = logged
        if logged is None:
            del record["train_monitor_steps"], record["train_monitor_violations"]
    (folder / f"{stem}.eval.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    if finished:
        steps = (n - 1) * every
        hp = {"policy_kwargs": {"net_arch": list(net)}, "learning_starts": 500, **(hyperparameters or {})}
        meta = {
            "format": "sdab-agent/1",
            "env_id": ENV_IDS[env],
            "spec": spec,
            "spec_hash": "0" * 64,
            "algo": algo,
            "rescale": rescale,
            "anchor_fallback": "clip" if rescale in ("pwl", "hyp") else None,
            "seed": int(seed[4:]),
            "steps": steps,
            "profile": "cpu",
            "hyperparameters": hp,
            "train_monitor": {
                "steps": steps if monitored is None else monitored,
                "violations": train_violations,
                "episodes": 3,
                "worst_margin": [-0.01],
            },
            "train_outcomes": {"crash": 4, "landed": 1} if env == "lunar" else {"done": 3},
            "final_eval": records[-1],
            "eval_log": f"{stem}.eval.jsonl",
            "model": f"{stem}.zip",
        }
        if env == "highway":
            meta["train_outcomes"] = {"crash": (train_crashes or [0])[-1], "done": 10}
        if options is not None:
            meta["options"] = options
        (folder / f"{stem}.json").write_text(json.dumps(meta))
    return folder / stem
