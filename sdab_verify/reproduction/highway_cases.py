"""Highway reproduction: evaluating an agent on randomized traffic, crash cases and their replay."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.atomic import write_text_atomic
from sdab_verify.errors import SdabError
from sdab_verify.reproduction.highway_agents import (
    CASE_FORMAT,
    CRASH_DIR,
    DURATION_S,
    EVAL_SEED,
    FULL_CASES,
    STATE_KEYS,
    Agent,
    Episode,
    behaviour,
    closeness,
    load_model,
    make_eval_env,
    run_episode,
    sha256_of,
    traffic_config,
)
from sdab_verify.reproduction.highway_diagnose import diagnose

if TYPE_CHECKING:
    from sdab_verify.spec import Spec


# --------------------------------------------------------------------------------------------
# Evaluating an agent
# --------------------------------------------------------------------------------------------
def evaluate_agent(
    agent: Agent,
    spec_name: str,
    episodes: int,
    *,
    seed: int = EVAL_SEED,
    duration: float = DURATION_S,
    crash_dir: str | Path = CRASH_DIR,
    model: Any = None,
    trace: bool = True,
    full_cases: int | None = FULL_CASES,
) -> dict[str, Any]:
    """Run ``agent`` for ``episodes`` randomized episodes under ``spec_name``; write its crash cases.

    :param agent: the agent (its metadata names the rescaler and anchor fallback).
    :param spec_name: the spec it acts through (constrained) or is monitored against.
    :param episodes: number of episodes.
    :param seed: episode k uses seed ``seed + k`` and :func:`traffic_config` ``(seed, k)``.
    :param duration: episode time limit [s].
    :param crash_dir: where crash cases (JSON) and the crash trace (.rrd) go.
    :param model: the loaded model (default: :func:`load_model`).
    :param trace: write the crash episodes' Rerun trace.
    :param full_cases: an unconstrained agent's first ``full_cases`` crashes keep every state and go
        into the trace; its later ones keep the replay key, the actions and the diagnosis (the
        repository would otherwise hold megabytes of near-identical crashes). A constrained
        agent's crashes are always kept in full. None: all in full.
    :return: counts and per-episode results (JSON-simple), including the crash case paths.
    """
    from sdab_verify.spec import load

    spec = load(spec_name)
    model = model if model is not None else load_model(agent)
    env = make_eval_env(spec, agent.method, agent.meta.get("anchor_fallback"))
    crash_dir = Path(crash_dir)
    _remove_old_cases(crash_dir, agent, spec.name)
    writer, cases, rows = None, [], []
    start = time.perf_counter()
    try:
        for k in range(episodes):
            ep = run_episode(model, env, seed + k, traffic_config(seed, k, duration))
            rows.append(
                {
                    "episode": k,
                    "seed": ep.seed,
                    "steps": ep.steps,
                    "return": ep.episode_return,
                    "crashed": ep.crashed,
                    "violating_steps": len(ep.violating_steps),
                    "violations": ep.violations,
                    **closeness(ep),
                    **behaviour(ep),
                    **{f"config_{key}": v for key, v in ep.config.items()},
                }
            )
            if ep.crashed:
                full = agent.constrained or full_cases is None or len(cases) < full_cases
                if writer is None and trace and full:
                    writer = _trace_writer(crash_dir / f"{_case_stem(agent, spec.name)}.crashes.rrd", agent, spec)
                cases.append(str(_write_case(ep, k, agent, spec, crash_dir, writer if full else None, full)))
        if writer is not None:
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        env.close()
    seconds = time.perf_counter() - start
    return _summary(agent, spec, rows, cases, seconds, env)


def _summary(agent: Agent, spec: Spec, rows: list[dict], cases: list[str], seconds: float, env: Any) -> dict:
    from sdab_verify.wrappers import find_monitor

    stats = find_monitor(env).stats
    steps = sum(r["steps"] for r in rows)
    return {
        "agent": agent.name,
        "stem": str(agent.stem),
        "algo": agent.meta.get("algo"),
        "rescale": agent.meta.get("rescale"),
        "anchor_fallback": agent.meta.get("anchor_fallback"),
        "constrained": agent.constrained,
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "trained_spec": agent.meta.get("spec"),
        "spec_mismatch": agent.meta.get("spec_hash") != spec.content_hash,
        "episodes": len(rows),
        "steps": steps,
        "crashes": sum(r["crashed"] for r in rows),
        "violating_steps": stats.violating_steps,
        "violations": stats.violations,
        "outside_action_space": stats.outside_action_space,
        "worst_margin": [None if not np.isfinite(m) else float(m) for m in stats.worst_margin],
        "mean_return": float(np.mean([r["return"] for r in rows])) if rows else None,
        "mean_length": float(np.mean([r["steps"] for r in rows])) if rows else None,
        **{
            key: sum(r[key] for r in rows)
            for key in ("states_speed_over_v_U", "sum_speed_over_v_U", "bound_drops", "states_over_after_drop")
        },
        **{key: max((r[key] for r in rows), default=None) for key in ("max_speed_over_v_U", "max_speed_over_v_U_lag")},
        **_closest_of(rows),
        "mean_speed": float(np.mean([r["mean_speed"] for r in rows])) if rows else None,
        **{
            key: sum(r[key] for r in rows)
            for key in ("lane_changes", "states_speed_capped", "decisions_at_v_U", "decisions_on_edge")
        },
        "seconds": seconds,
        "steps_per_s": steps / seconds if seconds > 0 else None,
        "cases": cases,
        "episodes_detail": rows,
    }


def _closest_of(rows: list[dict]) -> dict[str, Any]:
    """The smallest overlapping gap of a run, with its episode and circumstances."""
    seen = [r for r in rows if r["min_gap_overlapping"] is not None]
    if not seen:
        return {"min_gap_overlapping": None}
    r = min(seen, key=lambda r: r["min_gap_overlapping"])
    return {
        "min_gap_overlapping": r["min_gap_overlapping"],
        "min_gap_episode": r["episode"],
        "min_gap_position": r["min_gap_position"],
        "min_gap_lateral_closing": r["min_gap_lateral_closing"],
    }


def _case_stem(agent: Agent, spec_name: str) -> str:
    return f"{agent.stem.name}__{spec_name}"


def _remove_old_cases(crash_dir: Path, agent: Agent, spec_name: str) -> None:
    """A re-run replaces this agent/spec's cases: never a stale case next to new results."""
    stem = _case_stem(agent, spec_name)
    for old in list(crash_dir.glob(f"{stem}__ep*.json")) + list(crash_dir.glob(f"{stem}.crashes.rrd")):
        old.unlink()


def _trace_writer(path: Path, agent: Agent, spec: Spec) -> Any:
    from sdab_verify.traces import TraceWriter

    metadata = {
        "agent": str(agent.zip),
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "rescale": agent.meta.get("rescale"),
        "what": "highway evaluation crash episodes",
    }
    return TraceWriter(path, spec.obs_names, spec.act_dim, action_names=("v_ref", "d_ref"), metadata=metadata)


def _write_case(ep: Episode, k: int, agent: Agent, spec: Spec, crash_dir: Path, writer: Any, full: bool) -> Path:
    """The case file (compact JSON); ``full`` keeps every state, else the replay key and actions."""
    path = crash_dir / f"{_case_stem(agent, spec.name)}__ep{k:03d}.json"
    case = {
        "format": CASE_FORMAT,
        "agent": {
            "name": agent.name,
            "path": str(agent.zip),
            "sha256": sha256_of(agent.zip),
            "algo": agent.meta.get("algo"),
            "rescale": agent.meta.get("rescale"),
            "anchor_fallback": agent.meta.get("anchor_fallback"),
        },
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "episode": k,
        "seed": ep.seed,
        "config": ep.config,
        "steps": ep.steps,
        "crashed": ep.crashed,
        "collision": ep.collision,
        "offroad": ep.offroad,
        "return": ep.episode_return,
        "violating_steps": ep.violating_steps,
        "violations": ep.violations,
        "obs": ep.obs,
        "action": ep.action,
        "action_norm": ep.action_norm or None,
        "low": ep.low,
        "high": ep.high,
        "reward": ep.reward,
        "ego_columns": ["s", "d", "v_s", "v_d", "heading", "speed", "v_ref", "d_ref"],
        "ego": ep.ego,
        "traffic_tail": ep.traffic,
        "full": True,
        "replay": f"sdab_verify.highway_eval.replay_case('{path}')",
    }
    case["diagnosis"] = diagnose(case)
    if not full:
        case = {key: value for key, value in case.items() if key not in STATE_KEYS} | {"full": False}
    if writer is not None:
        case["trace"] = {"path": str(writer.path), "episode": k}
        _log_trace_episode(writer, ep, k)
    crash_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(case, separators=(",", ":"), allow_nan=False) + "\n")
    return path


def _log_trace_episode(writer: Any, ep: Episode, k: int) -> None:
    """The episode in the trace; violation events exactly where the monitor flagged one."""
    flagged = set(ep.violating_steps)
    for t in range(ep.steps):
        norm = ep.action_norm[t] if ep.action_norm else None
        writer.log_step(k, t, ep.obs[t], ep.action[t], ep.low[t], ep.high[t], action_norm=norm, check=False)
        if t in flagged:
            writer.log_violation(k, t, ep.obs[t], ep.action[t], ep.low[t], ep.high[t])
    writer.log_episode_end(
        k,
        episode_return=ep.episode_return,
        length=ep.steps,
        crashed=True,
        note="collision" if ep.collision else "off the road",
    )


# --------------------------------------------------------------------------------------------
# Replay
# --------------------------------------------------------------------------------------------
@dataclass
class Replay:
    """How a re-run compares with a recorded case."""

    mode: str
    steps: int
    crashed: bool
    max_obs_diff: float  # max |difference| of the observations (of the actions for a case without them)
    first_divergence: int | None  # first step that differs (None: none)
    reproduced: bool


def load_case(case: str | Path | dict) -> dict[str, Any]:
    """A crash case from its JSON file (or the dict itself).

    :raises SdabError: missing file, not JSON, or not a crash case.
    """
    if isinstance(case, dict):
        data = case
    else:
        from sdab_verify.inputs import read_small_text

        text = read_small_text(case, "a crash case", 256 * 1024 * 1024)  # a FIFO or device: refused, not read
        try:
            data = json.loads(text)
        except (ValueError, RecursionError) as err:
            raise SdabError(f"cannot read crash case {case}: {str(err)[:200]}") from None
    if not isinstance(data, dict) or data.get("format") != CASE_FORMAT:
        raise SdabError(f"{case if not isinstance(case, dict) else 'case'}: not a {CASE_FORMAT} crash case")
    return data


def replay_case(case: str | Path | dict, mode: str = "agent", model: Any = None) -> Replay:
    """Re-run a crash case and compare every observation with the recorded ones, exactly.

    :param case: the case's JSON path (or its dict).
    :param mode: ``"agent"`` -- reload the agent (its file must still hash to the recorded sha256)
        and let it act; ``"actions"`` -- open loop, the recorded executed actions on the raw env
        (checks the environment alone is deterministic).
    :param model: ``"agent"`` mode: use this model instead of loading the file.
    :raises SdabError: the agent file changed or is missing, or an unknown mode.
    """
    from sdab_verify.spec import load

    data = load_case(case)
    spec = load(data["spec"])
    if mode == "agent":
        agent = _case_agent(data)
        env = make_eval_env(spec, agent.method, agent.meta.get("anchor_fallback"))
        policy = model if model is not None else load_model(agent)
    elif mode == "actions":
        env = make_eval_env(spec, None, None)
        policy = _RecordedActions(data["action"])
    else:
        raise SdabError(f"unknown replay mode {mode!r}; use 'agent' or 'actions'")
    try:
        ep = run_episode(policy, env, int(data["seed"]), data["config"])
    finally:
        env.close()
    return _compare(mode, data, ep)


def _case_agent(data: dict) -> Agent:
    info = data["agent"]
    path = Path(info["path"])
    if not path.exists():
        raise SdabError(f"the case's agent {path} is missing")
    if sha256_of(path) != info["sha256"]:
        raise SdabError(f"{path} changed since the case was recorded (sha256 differs); replay with mode='actions'")
    return Agent(
        path.with_suffix(""),
        {"algo": info["algo"], "rescale": info["rescale"], "anchor_fallback": info["anchor_fallback"]},
    )


class _RecordedActions:
    """A 'policy' replaying recorded actions (then holding the last one, should the run go on)."""

    def __init__(self, actions: list[list[float]]) -> None:
        self.actions, self.t = [np.asarray(a, dtype=np.float32) for a in actions], 0

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        action = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return action, None


def _compare(mode: str, data: dict, ep: Episode) -> Replay:
    """Observations (full cases) or executed actions (others) compared exactly, and the crash step."""
    recorded = np.asarray(data["obs"] if data.get("obs") else data["action"])
    rerun = np.asarray(ep.obs if data.get("obs") else ep.action)
    n = min(len(recorded), len(rerun))
    differs = np.flatnonzero(np.any(recorded[:n] != rerun[:n], axis=1))
    max_diff = float(np.max(np.abs(recorded[:n] - rerun[:n]))) if n else 0.0
    first = int(differs[0]) if len(differs) else (None if len(recorded) == len(rerun) else n)
    reproduced = first is None and ep.crashed == bool(data["crashed"]) and ep.steps == int(data["steps"])
    return Replay(mode, ep.steps, ep.crashed, max_diff, first, reproduced)
