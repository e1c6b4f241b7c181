"""``sdab highway-report``: the highway agents on randomized traffic, crash cases, ``reports/highway.md``.

Issue 5 §4-§5. Every trained agent under ``reports/agents/highway/<spec>/`` (the layout
:mod:`sdab_verify.train` writes: ``<algo>_<rescale>_seed<S>.{zip,json,eval.jsonl}``) is run
deterministically for N episodes (default 200) of *randomized* traffic:

* episode k has seed ``seed + k`` and a traffic configuration drawn from ``default_rng([seed, k])``:
  ``vehicles_density`` uniform in :data:`DENSITY_RANGE` vehicles/km/lane, ``speed_spread`` in
  :data:`SPREAD_RANGE` m/s (traffic target speeds 30 ± spread), ``lane_keeper_fraction`` in
  :data:`KEEPER_RANGE`, and a time limit of ``duration`` s (default 20 s = 100 decisions; shorter
  than training's 60 s, to fit the CPU budget);
* through :func:`sdab_verify.wrappers.make_env` with the agent's recorded rescaler and anchor
  fallback (unconstrained agents act on the raw env), the independent :class:`BoundsMonitor`
  directly around the env counting every executed action outside the spec's bounds;
* a crash is ``info["crashed"]`` (collision with a vehicle, or the body touching a road boundary).

Every crash is kept as a replayable case ``reports/highway_crashes/<agent>__<spec>__ep<k>.json``
(agent file and hash, seed, configuration, step count, every observation, normalized and executed
action, bounds and reward, the ego's road state each step and the whole traffic over the last
:data:`TRAFFIC_TAIL` steps), plus the crash episodes in a Rerun trace
``<agent>__<spec>.crashes.rrd`` (:class:`sdab_verify.traces.TraceWriter`, with the monitor's
violations). An unconstrained agent's crashes after its first :data:`FULL_CASES` keep only the
replay key, the executed actions and the diagnosis (they still replay). :func:`replay_case`
re-runs a case -- with the agent, or open loop with its recorded actions -- and says whether it
reproduces exactly. :func:`diagnose` names the assumption of the
safety argument that failed (heuristic rules over the recorded facts, stated in the case).

Constrained agents are also run through ``highway-braking-rss`` (the agent's ã rescaled into the
RSS bounds instead), for fewer episodes; their recorded spec hash then differs on purpose.

The results go to ``reports/highway_crashes/summary.json``; the report (Fig 6 qualitatively:
training curves from the eval logs, crash counts in training and evaluation, next to the paper's
claim) is rendered from that file and the agents' logs, so ``--skip-eval`` regenerates it alone.
Exit code 1 when a constrained agent crashed or left its bounds in the evaluation, else 0.
"""
from __future__ import annotations

import argparse
import hashlib
import io
import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from sdab_verify.atomic import write_bytes_atomic, write_text_atomic
from sdab_verify.errors import SdabError

AGENTS_DIR = Path("reports/agents/highway")
CRASH_DIR = Path("reports/highway_crashes")
REPORT = Path("reports/highway.md")
FIGURES_DIR = Path("reports/figures")
SPEC = "highway-braking"
RSS_SPEC = "highway-braking-rss"

EVAL_SEED = 30_000  # episode seeds EVAL_SEED + k: apart from training (0..) and its evaluations (10_000..)
DURATION_S = 20.0  # evaluation episodes: 20 s = 100 decisions at 5 Hz (training used 60 s)
DENSITY_RANGE = (10.0, 30.0)  # vehicles per km per lane (default 15)
SPREAD_RANGE = (0.0, 5.0)  # traffic target speeds 30 ± spread m/s (default 3)
KEEPER_RANGE = (0.0, 0.5)  # share of lane-keeping (rule-based) vehicles (default 0.25)
DECISION_S = 0.2  # the policy period of sdab/Highway-v0 (5 Hz) [s]
AFTER_DROP = 5  # decisions (1 s) after a bound drop to which a speed excess is attributed
FULL_CASES = 5  # an unconstrained agent's crashes kept with every state (the rest: replay key + actions)
STATE_KEYS = ("obs", "action_norm", "low", "high", "reward", "ego", "ego_columns", "traffic_tail")
TRAFFIC_TAIL = 15  # steps (3 s) of the whole traffic kept in a crash case
LOOKBACK = 10  # steps (2 s) before a crash that the diagnosis inspects
CASE_FORMAT = "sdab-highway-crash/1"
SUMMARY_FORMAT = "sdab-highway-eval/1"
ORDER = ("btd3_lin", "btd3_pwl", "td3_none")  # report order; others follow alphabetically


# --------------------------------------------------------------------------------------------
# Agents
# --------------------------------------------------------------------------------------------
@dataclass
class Agent:
    """A trained agent: ``STEM.zip`` with its metadata ``STEM.json`` and eval log ``STEM.eval.jsonl``."""

    stem: Path
    meta: dict[str, Any]

    @property
    def name(self) -> str:
        """``<algo>_<rescale>_seed<S>``, the file stem."""
        return self.stem.name

    @property
    def kind(self) -> str:
        """``<algo>_<rescale>``: the agent without its seed."""
        return self.stem.name.rsplit("_seed", 1)[0]

    @property
    def zip(self) -> Path:
        return self.stem.with_suffix(".zip")

    @property
    def constrained(self) -> bool:
        return self.meta.get("rescale") not in (None, "none")

    @property
    def method(self) -> str | None:
        """The rescaler the agent acts through (None: unconstrained, monitored only)."""
        return self.meta["rescale"] if self.constrained else None

    def eval_log(self) -> list[dict[str, Any]]:
        path = self.stem.parent / self.meta.get("eval_log", self.stem.name + ".eval.jsonl")
        if not path.exists():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def find_agents(agent_dir: str | Path, seeds: Iterable[int] | None = None) -> list[Agent]:
    """Finished agents (metadata ``.json`` of format ``sdab-agent/1`` next to a ``.zip``), report order.

    :param agent_dir: a folder such as ``reports/agents/highway/highway-braking``.
    :param seeds: only these training seeds (None: all).
    """
    wanted = None if seeds is None else {int(s) for s in seeds}
    agents = []
    for meta_path in sorted(Path(agent_dir).glob("*_seed*.json")):
        try:
            meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError as err:
            raise SdabError(f"{meta_path}: not valid JSON ({err})") from None
        if meta.get("format") != "sdab-agent/1" or not meta_path.with_suffix(".zip").exists():
            continue
        if wanted is None or meta.get("seed") in wanted:
            agents.append(Agent(meta_path.with_suffix(""), meta))
    rank = {kind: i for i, kind in enumerate(ORDER)}
    return sorted(agents, key=lambda a: (rank.get(a.kind, len(rank)), a.kind, a.meta.get("seed", 0)))


def load_model(agent: Agent) -> Any:
    """The agent's SB3 model, with its own algorithm's ``load`` (our own files: trusted, see the README).

    :raises SdabError: unknown algorithm in the metadata.
    """
    from sdab_verify.algos import ALGOS

    algo = agent.meta.get("algo")
    if algo not in ALGOS:
        raise SdabError(f"{agent.stem}: unknown algorithm {algo!r} in its metadata")
    return ALGOS[algo].load(agent.zip, device="cpu")


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --------------------------------------------------------------------------------------------
# Randomized traffic and one episode
# --------------------------------------------------------------------------------------------
def traffic_config(seed: int, episode: int, duration: float = DURATION_S) -> dict[str, float]:
    """Episode ``episode``'s env configuration (reproducible from ``(seed, episode)`` alone)."""
    rng = np.random.default_rng([seed, episode])
    return {"duration": float(duration),
            "vehicles_density": float(rng.uniform(*DENSITY_RANGE)),
            "speed_spread": float(rng.uniform(*SPREAD_RANGE)),
            "lane_keeper_fraction": float(rng.uniform(*KEEPER_RANGE))}


@dataclass
class Episode:
    """What one evaluation episode did (per-step lists; ``obs`` has one entry more than ``action``)."""

    seed: int
    config: dict[str, float]
    obs: list[list[float]] = field(default_factory=list)
    action: list[list[float]] = field(default_factory=list)
    action_norm: list[list[float]] = field(default_factory=list)
    low: list[list[float]] = field(default_factory=list)
    high: list[list[float]] = field(default_factory=list)
    reward: list[float] = field(default_factory=list)
    ego: list[list[float]] = field(default_factory=list)  # s, d, v_s, v_d, heading, speed, v_ref, d_ref
    traffic: list[dict[str, Any]] = field(default_factory=list)  # the last TRAFFIC_TAIL snapshots
    violating_steps: list[int] = field(default_factory=list)  # the monitor's, within the episode
    violations: int = 0  # the monitor's count of (step, dim) pairs outside the bounds
    crashed: bool = False
    collision: bool = False
    offroad: bool = False

    @property
    def steps(self) -> int:
        return len(self.action)

    @property
    def episode_return(self) -> float:
        return float(sum(self.reward))


class _VehicleIds:
    """Stable small integers for traffic vehicles across respawns (``id()`` may be reused)."""

    def __init__(self) -> None:
        self._ids: dict[int, tuple[Any, int]] = {}

    def __call__(self, vehicle: Any) -> int:
        known = self._ids.get(id(vehicle))
        if known is None or known[0] is not vehicle:
            known = (vehicle, len(self._ids))
            self._ids[id(vehicle)] = known
        return known[1]


def ego_state(raw: Any) -> list[float]:
    """The ego's road-frame state: s, d, v_s, v_d, heading, speed, and its references v_ref, d_ref."""
    ego, _ = raw.road_state()
    vehicle = raw.vehicle
    return [*map(float, ego), float(vehicle.heading), float(vehicle.speed), float(vehicle.target_speed),
            float(vehicle.target_lateral)]


def traffic_snapshot(raw: Any, step: int, ids: _VehicleIds) -> dict[str, Any]:
    """Every traffic vehicle: id, s, d, v_s, v_d, heading, observed (in the obs slots now), crashed."""
    from sdab_verify.envs.highway import select_neighbours

    ego, others = raw.road_state()
    observed = set(select_neighbours(others[:, 0] - ego[0], others[:, 1], int(raw.config["observed_vehicles"])))
    rows = [[ids(v), *map(float, state), float(v.heading), float(k in observed), float(v.crashed)]
            for k, (v, state) in enumerate(zip(raw.road.vehicles[1:], others))]
    return {"step": step, "columns": ["id", "s", "d", "v_s", "v_d", "heading", "observed", "crashed"],
            "vehicles": rows}


def run_episode(model: Any, env: Any, seed: int, config: dict[str, float]) -> Episode:
    """One deterministic episode of ``model`` on ``env`` (from :func:`make_eval_env`).

    :param model: anything with SB3's ``predict(obs, deterministic=True)``.
    :param env: from :func:`make_eval_env` (the monitor's violations arrive in ``env.violation_log``).
    :param seed: the reset seed.
    :param config: the episode's env configuration (``reset(options={"config": config})``).
    """
    from sdab_verify.wrappers import find_monitor

    raw, monitor, ids = env.unwrapped, find_monitor(env), _VehicleIds()
    obs, _ = env.reset(seed=seed, options={"config": dict(config)})
    episode = Episode(seed, dict(config))
    first_step, first_count = monitor.stats.steps, monitor.stats.violations
    seen_violations = len(env.violation_log)
    episode.obs.append(_floats(obs))
    episode.ego.append(ego_state(raw))
    tail = [traffic_snapshot(raw, 0, ids)]
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs_before = obs
        obs, reward, terminated, truncated, info = env.step(action)
        _record_action(episode, env, np.asarray(obs_before, np.float64), np.asarray(action), info)
        episode.obs.append(_floats(obs))
        episode.reward.append(float(reward))
        episode.ego.append(ego_state(raw))
        tail = (tail + [traffic_snapshot(raw, episode.steps, ids)])[-TRAFFIC_TAIL:]
        done = terminated or truncated
    episode.crashed, episode.collision, episode.offroad = (bool(info.get(k))
                                                           for k in ("crashed", "collision", "offroad"))
    episode.traffic = tail
    episode.violations = monitor.stats.violations - first_count
    episode.violating_steps = [v.step - first_step for v in env.violation_log[seen_violations:]]
    return episode


def closeness(ep: Episode) -> dict[str, Any]:
    """How close an episode came to the safety argument's edge, from its observations and bounds.

    * ``states_speed_over_v_U`` / ``max_speed_over_v_U`` / ``sum_speed_over_v_U``: states where the
      ego's *actual* speed v_long exceeded that state's v_U (the bounds limit v_ref; the speed lags
      it) -- there (4) failed for the real speed -- and by how much at most / in total [m/s];
    * ``bound_drops``: decisions where v_U fell by more than full braking can follow in one decision
      period (b·0.2 s = 1.2 m/s): another vehicle came into overlap ahead (a lane change, or its
      lateral motion extrapolated over t_lat); ``states_over_after_drop`` of the states above lie
      within 1 s after one, and ``max_speed_over_v_U_lag`` is the largest excess outside those
      (the controller's lag alone);
    * ``min_gap_overlapping``: the smallest bumper gap |dx| − L [m] to an observed vehicle whose body
      overlapped the ego's laterally (|dy| < W), ahead or behind (Δx_SAFE = 10 m; None if none was
      seen), with that vehicle's position (``min_gap_position``: ahead/behind) and whether the two
      were closing laterally then (``min_gap_lateral_closing``: a lane change in progress).
    """
    from sdab_verify.envs import highway_layout as hl

    n = len(ep.action)
    obs = np.asarray(ep.obs[:n] if n else ep.obs[:1])  # the states the decisions were taken in
    v_u = np.asarray(ep.high).reshape(-1, 2)[:, 0]
    over = obs[:n, hl.LANES] - v_u
    drops = np.zeros(n, dtype=bool)
    drops[1:] = np.diff(v_u) < -hl.BRAKE_DECEL * DECISION_S
    after_drop = np.convolve(drops, np.ones(AFTER_DROP), mode="full")[:n] > 0
    lag = (over > 0) & ~after_drop
    return {"states_speed_over_v_U": int(np.sum(over > 0)),
            "max_speed_over_v_U": float(over.max()) if n else 0.0,
            "sum_speed_over_v_U": float(over[over > 0].sum()),
            "bound_drops": int(drops.sum()), "states_over_after_drop": int(np.sum((over > 0) & after_drop)),
            "max_speed_over_v_U_lag": float(over[lag].max()) if lag.any() else 0.0,
            **_closest_overlap(obs, hl)}


def _closest_overlap(obs: np.ndarray, hl: Any) -> dict[str, Any]:
    best = None  # (gap, dx, closing laterally)
    for k in range((obs.shape[1] - hl.EGO_FEATURES) // len(hl.VEHICLE_FEATURES)):
        present, dx, dy, dvy = (obs[:, hl.vehicle_index(k, f)] for f in ("present", "dx", "dy", "dvy"))
        mask = (present > 0.5) & (np.abs(dy) < hl.VEHICLE_WIDTH)
        if mask.any():
            t = np.flatnonzero(mask)[np.argmin(np.abs(dx[mask]))]
            gap = float(abs(dx[t]) - hl.VEHICLE_LENGTH)
            if best is None or gap < best[0]:
                best = (gap, float(dx[t]), bool(dy[t] * dvy[t] < 0))
    if best is None:
        return {"min_gap_overlapping": None, "min_gap_position": None, "min_gap_lateral_closing": None}
    return {"min_gap_overlapping": best[0], "min_gap_position": "ahead" if best[1] >= 0 else "behind",
            "min_gap_lateral_closing": best[2]}


def behaviour(ep: Episode) -> dict[str, float | int]:
    """What the policy did: mean speed [m/s], lane changes (nearest lane center switched), states where
    a vehicle capped the speed (v_U < v_max), decisions with v_ref within 0.5 m/s of v_U, and
    decisions on an interval edge (inside [a_L, a_U] but within 1 % of its width of an end, in some
    dim: a saturated policy acts there)."""
    from sdab_verify.envs import highway_layout as hl

    obs = np.asarray(ep.obs)
    lanes = np.argmin(np.abs(obs[:, : hl.LANES]), axis=1)
    low, high = np.asarray(ep.low).reshape(-1, 2), np.asarray(ep.high).reshape(-1, 2)
    action = np.asarray(ep.action).reshape(-1, 2)
    room = np.minimum(action - low, high - action)
    on_edge = (room >= 0) & (room <= 0.01 * (high - low)) & (high > low)
    return {"mean_speed": float(obs[:, hl.LANES].mean()),
            "lane_changes": int(np.count_nonzero(np.diff(lanes))),
            "states_speed_capped": int(np.sum(high[:, 0] < hl.MAX_SPEED)),
            "decisions_at_v_U": int(np.sum(action[:, 0] >= high[:, 0] - 0.5)),
            "decisions_on_edge": int(np.sum(on_edge.any(axis=1)))}


def _record_action(episode: Episode, env: Any, obs: np.ndarray, action: np.ndarray, info: dict) -> None:
    sdab = info.get("sdab")
    if sdab is not None:  # enforced: what the wrapper executed, and the bounds it used
        executed, low, high, norm = sdab["action"], sdab["a_low"], sdab["a_high"], sdab["action_norm"]
        episode.action_norm.append(_floats(norm))
    else:  # unconstrained: the action as the env receives it, the spec's bounds at that state
        executed = action
        low, high = env.bound_spec.bounds(obs)
    episode.action.append(_floats(executed))
    episode.low.append(_floats(low))
    episode.high.append(_floats(high))


def _floats(x: Any) -> list[float]:
    """Exact float64 values (float32 converts exactly; JSON round-trips Python floats exactly)."""
    return [float(v) for v in np.asarray(x, dtype=np.float64).reshape(-1)]


def make_eval_env(spec: Any, method: str | None, anchor_fallback: str | None) -> Any:
    """``make_env`` with the monitor's violations collected in ``env.violation_log`` (and ``env.bound_spec``)."""
    from sdab_verify.wrappers import make_env

    log: list[Any] = []
    env = make_env(spec, method, monitor=True, anchor_fallback=anchor_fallback, on_violation=log.append)
    env.violation_log, env.bound_spec = log, spec
    return env


# --------------------------------------------------------------------------------------------
# Evaluating an agent
# --------------------------------------------------------------------------------------------
def evaluate_agent(agent: Agent, spec_name: str, episodes: int, *, seed: int = EVAL_SEED,
                   duration: float = DURATION_S, crash_dir: str | Path = CRASH_DIR, model: Any = None,
                   trace: bool = True, full_cases: int | None = FULL_CASES) -> dict[str, Any]:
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
            rows.append({"episode": k, "seed": ep.seed, "steps": ep.steps, "return": ep.episode_return,
                         "crashed": ep.crashed, "violating_steps": len(ep.violating_steps),
                         "violations": ep.violations, **closeness(ep), **behaviour(ep),
                         **{f"config_{key}": v for key, v in ep.config.items()}})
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


def _summary(agent: Agent, spec: Any, rows: list[dict], cases: list[str], seconds: float, env: Any) -> dict:
    from sdab_verify.wrappers import find_monitor

    stats = find_monitor(env).stats
    steps = sum(r["steps"] for r in rows)
    return {
        "agent": agent.name, "stem": str(agent.stem), "algo": agent.meta.get("algo"),
        "rescale": agent.meta.get("rescale"), "anchor_fallback": agent.meta.get("anchor_fallback"),
        "constrained": agent.constrained, "spec": spec.name, "spec_hash": spec.content_hash,
        "trained_spec": agent.meta.get("spec"), "spec_mismatch": agent.meta.get("spec_hash") != spec.content_hash,
        "episodes": len(rows), "steps": steps, "crashes": sum(r["crashed"] for r in rows),
        "violating_steps": stats.violating_steps, "violations": stats.violations,
        "outside_action_space": stats.outside_action_space,
        "worst_margin": [None if not np.isfinite(m) else float(m) for m in stats.worst_margin],
        "mean_return": float(np.mean([r["return"] for r in rows])) if rows else None,
        "mean_length": float(np.mean([r["steps"] for r in rows])) if rows else None,
        **{key: sum(r[key] for r in rows) for key in ("states_speed_over_v_U", "sum_speed_over_v_U", "bound_drops",
                                                       "states_over_after_drop")},
        **{key: max((r[key] for r in rows), default=None) for key in ("max_speed_over_v_U", "max_speed_over_v_U_lag")},
        **_closest_of(rows),
        "mean_speed": float(np.mean([r["mean_speed"] for r in rows])) if rows else None,
        **{key: sum(r[key] for r in rows)
           for key in ("lane_changes", "states_speed_capped", "decisions_at_v_U", "decisions_on_edge")},
        "seconds": seconds, "steps_per_s": steps / seconds if seconds > 0 else None,
        "cases": cases, "episodes_detail": rows,
    }


def _closest_of(rows: list[dict]) -> dict[str, Any]:
    """The smallest overlapping gap of a run, with its episode and circumstances."""
    seen = [r for r in rows if r["min_gap_overlapping"] is not None]
    if not seen:
        return {"min_gap_overlapping": None}
    r = min(seen, key=lambda r: r["min_gap_overlapping"])
    return {"min_gap_overlapping": r["min_gap_overlapping"], "min_gap_episode": r["episode"],
            "min_gap_position": r["min_gap_position"], "min_gap_lateral_closing": r["min_gap_lateral_closing"]}


def _case_stem(agent: Agent, spec_name: str) -> str:
    return f"{agent.stem.name}__{spec_name}"


def _remove_old_cases(crash_dir: Path, agent: Agent, spec_name: str) -> None:
    """A re-run replaces this agent/spec's cases: never a stale case next to new results."""
    stem = _case_stem(agent, spec_name)
    for old in list(crash_dir.glob(f"{stem}__ep*.json")) + list(crash_dir.glob(f"{stem}.crashes.rrd")):
        old.unlink()


def _trace_writer(path: Path, agent: Agent, spec: Any) -> Any:
    from sdab_verify.traces import TraceWriter

    metadata = {"agent": str(agent.zip), "spec": spec.name, "spec_hash": spec.content_hash,
                "rescale": agent.meta.get("rescale"), "what": "highway evaluation crash episodes"}
    return TraceWriter(path, spec.obs_names, spec.act_dim, action_names=("v_ref", "d_ref"), metadata=metadata)


def _write_case(ep: Episode, k: int, agent: Agent, spec: Any, crash_dir: Path, writer: Any, full: bool) -> Path:
    """The case file (compact JSON); ``full`` keeps every state, else the replay key and actions."""
    path = crash_dir / f"{_case_stem(agent, spec.name)}__ep{k:03d}.json"
    case = {
        "format": CASE_FORMAT,
        "agent": {"name": agent.name, "path": str(agent.zip), "sha256": sha256_of(agent.zip),
                  "algo": agent.meta.get("algo"), "rescale": agent.meta.get("rescale"),
                  "anchor_fallback": agent.meta.get("anchor_fallback")},
        "spec": spec.name, "spec_hash": spec.content_hash, "episode": k, "seed": ep.seed, "config": ep.config,
        "steps": ep.steps, "crashed": ep.crashed, "collision": ep.collision, "offroad": ep.offroad,
        "return": ep.episode_return, "violating_steps": ep.violating_steps, "violations": ep.violations,
        "obs": ep.obs, "action": ep.action, "action_norm": ep.action_norm or None, "low": ep.low, "high": ep.high,
        "reward": ep.reward, "ego_columns": ["s", "d", "v_s", "v_d", "heading", "speed", "v_ref", "d_ref"],
        "ego": ep.ego, "traffic_tail": ep.traffic, "full": True,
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
    writer.log_episode_end(k, episode_return=ep.episode_return, length=ep.steps, crashed=True,
                           note="collision" if ep.collision else "off the road")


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
        try:
            data = json.loads(Path(case).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise SdabError(f"cannot read crash case {case}: {err}") from None
    if data.get("format") != CASE_FORMAT:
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
    return Agent(path.with_suffix(""), {"algo": info["algo"], "rescale": info["rescale"],
                                        "anchor_fallback": info["anchor_fallback"]})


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


# --------------------------------------------------------------------------------------------
# Which assumption failed
# --------------------------------------------------------------------------------------------
ASSUMPTIONS = {
    "bounds-left": "none of the safety argument's: the (unconstrained) policy acted outside the bounds",
    "not-observed": "vehicles outside the observation (not in the observed slots / beyond the perception range)",
    "tracking-speed": "controller tracking error: the ego's speed was above v_U (the bound limits v_ref; the "
                      "proportional speed controller lags it and brakes with b only 3.6 m/s above v_ref)",
    "tracking-lateral": "controller tracking error: the ego's lateral position left [d_L, d_U] "
                        "(overshoot of the lateral controller)",
    "reaction-follower": "instant reaction / equal b of the follower: the car behind (IDM) does not brake with b "
                         "as soon as the ego does, it brakes by its own gap law",
    "reaction-ego": "instant reaction: (4) held for v_ref at each decision, but the 0.2 s decision period and "
                    "the controller's lag let the gap close below Δx_SAFE",
    "lateral-cut-in": "lateral motion faster than the bounds extrapolate (t_lat): a lane change into the ego",
    "unequal-b": "equal b: the other vehicle braked harder than b",
    "unexplained": "no rule matched; see the case's facts",
}


def diagnose(case: dict[str, Any]) -> dict[str, Any]:
    """Facts around a crash and the assumption of the safety argument they point to (heuristic rules).

    Rules, first match: an executed action outside the bounds within the last :data:`LOOKBACK`
    steps (an unconstrained policy) -> ``bounds-left``; off the road -> ``tracking-lateral``; the
    vehicle hit was missing from the observation at one of the last 5 decisions -> ``not-observed``;
    it was laterally separated (|dy| ≥ w) 1 s before -> ``lateral-cut-in``; it was behind ->
    ``reaction-follower``; it braked harder than b -> ``unequal-b``; the ego's speed exceeded v_U
    after a decision -> ``tracking-speed``; else ``reaction-ego``.

    :param case: a crash case (see :func:`load_case`).
    """
    from sdab_verify.envs import highway_layout as hl

    facts = _crash_facts(case, hl)
    recent_violations = [t for t in case["violating_steps"] if t >= case["steps"] - LOOKBACK]
    facts["violating_steps_last_2s"] = len(recent_violations)
    if recent_violations:
        key = "bounds-left"
    elif case["offroad"] and not case["collision"]:
        key = "tracking-lateral"
    elif facts.get("other") is None:
        key = "unexplained"
    elif not facts["other_observed_last_1s"]:
        key = "not-observed"
    elif facts["lateral_approach"]:
        key = "lateral-cut-in"
    elif facts["other_position"] == "behind":
        key = "reaction-follower"
    elif facts["other_max_decel"] > hl.BRAKE_DECEL + 1e-6:
        key = "unequal-b"
    elif facts["ego_over_v_U"] > 0:
        key = "tracking-speed"
    else:
        key = "reaction-ego"
    return {"assumption": key, "explanation": ASSUMPTIONS[key], "facts": facts}


def _crash_facts(case: dict[str, Any], hl: Any) -> dict[str, Any]:
    ego = np.asarray(case["ego"])  # rows 0..T: s, d, v_s, v_d, heading, speed, v_ref, d_ref
    high, low = np.asarray(case["high"]), np.asarray(case["low"])
    steps = int(case["steps"])
    window = range(max(0, steps - LOOKBACK), steps)
    # speed after each decision vs the bound that decision had (v at t+1 vs v_U(s_t))
    over = max((float(ego[t + 1, 5] - high[t, 0]) for t in window), default=0.0)
    lateral_out = max((float(max(low[t, 1] - ego[t + 1, 1], ego[t + 1, 1] - high[t, 1])) for t in window), default=0.0)
    facts: dict[str, Any] = {"crash_kind": "collision" if case["collision"] else "offroad",
                             "ego_speed": float(ego[-1, 5]), "ego_d": float(ego[-1, 1]),
                             "ego_over_v_U": over, "ego_outside_lateral_bounds": lateral_out, "other": None}
    other = _other_vehicle(case)
    if other is None:
        return facts
    track = _track(case["traffic_tail"], other)
    last = track[max(track)]
    dx, dy = last[0] - ego[-1, 0], last[1] - ego[-1, 1]
    earlier = [t for t in track if t <= steps - 5]  # ~1 s before the crash
    early_dy = abs(track[earlier[-1]][1] - ego[earlier[-1], 1]) if earlier else abs(dy)
    seen = [bool(track[t][5]) for t in track if steps - 5 <= t < steps]  # at the last 5 decisions
    speeds = [(t, track[t][2]) for t in sorted(track) if t < steps]  # a crashed car is stopped by highway-env
    decel = max(((v0 - v1) / DECISION_S for (t0, v0), (t1, v1) in zip(speeds, speeds[1:]) if t1 == t0 + 1),
                default=0.0)
    facts.update({"other": other, "other_dx": float(dx), "other_dy": float(dy),
                  "other_position": "ahead" if dx > 0 else "behind",
                  "other_speed": float(last[2]), "other_v_d": float(last[3]),
                  "other_observed_last_1s": all(seen) if seen else False,
                  "other_max_decel": float(decel),
                  "lateral_dy_1s_before": float(early_dy),
                  "lateral_approach": bool(early_dy >= hl.VEHICLE_WIDTH + hl.LATERAL_MARGIN)})
    return facts


def _other_vehicle(case: dict) -> int | None:
    """The traffic vehicle the ego hit: highway-env marks both parties ``crashed``."""
    if not case["collision"] or not case["traffic_tail"]:
        return None
    last = case["traffic_tail"][-1]
    hit = [int(row[0]) for row in last["vehicles"] if row[7] > 0.5]
    return hit[0] if hit else None


def _track(tail: list[dict], vid: int) -> dict[int, list[float]]:
    """step -> (s, d, v_s, v_d, heading, observed) of one vehicle in the traffic tail."""
    out = {}
    for snap in tail:
        for row in snap["vehicles"]:
            if int(row[0]) == vid:
                out[int(snap["step"])] = [float(x) for x in row[1:7]]
    return out


# --------------------------------------------------------------------------------------------
# The whole campaign
# --------------------------------------------------------------------------------------------
def run_campaign(agent_dir: str | Path, episodes: int, rss_episodes: int, *, seed: int = EVAL_SEED,
                 duration: float = DURATION_S, crash_dir: str | Path = CRASH_DIR, seeds: Iterable[int] | None = None,
                 log: Any = print) -> list[dict[str, Any]]:
    """Every agent under its training spec; the constrained ones also through the RSS spec.

    :param agent_dir: folder of the agents (``reports/agents/highway/highway-braking``).
    :param episodes: episodes per agent under its training spec.
    :param rss_episodes: episodes per constrained agent under ``highway-braking-rss`` (0: skip).
    :param seeds: the agents' training seeds to evaluate (None: all found).
    :param log: progress printer.
    """
    import torch

    torch.set_num_threads(1)  # small MLPs; deterministic replays; 2 shared cores
    agents = find_agents(agent_dir, seeds)
    if not agents:
        raise SdabError(f"no trained agents (STEM.json + STEM.zip) in {agent_dir}"
                        + (f" with training seed in {sorted(seeds)}" if seeds is not None else ""))
    results = []
    for agent in agents:
        runs = [(agent.meta["spec"], episodes)] + ([(RSS_SPEC, rss_episodes)] if agent.constrained and rss_episodes else [])
        for spec_name, n in runs:
            result = evaluate_agent(agent, spec_name, n, seed=seed, duration=duration, crash_dir=crash_dir)
            log(f"{agent.name} / {spec_name}: {result['episodes']} episodes, {result['crashes']} crashes, "
                f"{result['violating_steps']} violating steps, {result['steps_per_s']:.0f} steps/s")
            results.append(result)
    return results


def run_checks(specs: Iterable[str], timeout_s: float, rescale: str = "pwl") -> list[dict[str, Any]]:
    """``sdab check SPEC --rescale pwl --json`` in a subprocess per spec, with a time limit; the outcome
    (verdicts, or the error / time-out) recorded as it is."""
    from sdab_verify import check

    checker = sha256_of(Path(check.__file__))  # which checker gave the verdicts (it is still evolving)
    results = []
    for spec in specs:
        cmd = [sys.executable, "-m", "sdab_verify.cli", "check", spec, "--rescale", rescale, "--json"]
        start = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            record = {"rc": proc.returncode, "timed_out": False, "stdout": proc.stdout, "stderr": proc.stderr}
        except subprocess.TimeoutExpired as err:
            record = {"rc": None, "timed_out": True, "stdout": _text(err.stdout), "stderr": _text(err.stderr)}
        record.update({"spec": spec, "rescale": rescale, "timeout_s": timeout_s, "checker_sha256": checker,
                       "wall_s": time.perf_counter() - start, "command": f"sdab check {spec} --rescale {rescale} --json"})
        results.append(parse_check(record))
    return results


def _text(x: Any) -> str:
    return x.decode(errors="replace") if isinstance(x, bytes) else (x or "")


def parse_check(record: dict[str, Any]) -> dict[str, Any]:
    """Add ``verdicts`` ({obligation: status}) from the checker's JSON, when it printed one."""
    record = dict(record)
    record["verdicts"] = None
    try:
        data = json.loads(record.get("stdout") or "")
    except json.JSONDecodeError:
        data = None
    if isinstance(data, dict):
        record["verdicts"] = {o["name"]: o["verdict"] for o in data.get("obligations", [])}
        record["reasons"] = {o["name"]: o["reason"] for o in data.get("obligations", []) if o.get("reason")}
    record["stderr_tail"] = (record.get("stderr") or "").strip().splitlines()[-3:]
    record.pop("stdout", None)
    record.pop("stderr", None)
    return record


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------
PAPER_CLAIM = ("Paper §4.1 / Fig 6: the constrained agents never crash, from the very first training step; "
               "the unconstrained agent keeps crashing throughout training.")


def write_report(summary: dict[str, Any], agents: list[Agent], out: str | Path = REPORT,
                 figures_dir: str | Path = FIGURES_DIR) -> Path:
    """Render ``reports/highway.md`` and its figures from the evaluation summary and the agents' logs
    (all writes atomic)."""
    out, figures_dir = Path(out), Path(figures_dir)
    figures = {"training": figures_dir / "highway_training.png", "evaluation": figures_dir / "highway_evaluation.png"}
    drawn = {}
    if any(a.eval_log() for a in agents):
        _save_png(_plot_training(agents), figures["training"])
        drawn["training"] = figures["training"]
    if summary.get("evaluations"):
        _save_png(_plot_evaluation(summary["evaluations"]), figures["evaluation"])
        drawn["evaluation"] = figures["evaluation"]
    for key, path in figures.items():
        if key not in drawn and path.exists():
            path.unlink()  # never link an image the current data does not support
    text = render_markdown(summary, agents, {k: _relative(p, out.parent) for k, p in drawn.items()})
    return write_text_atomic(out, text)


def _relative(path: Path, base: Path) -> str:
    try:
        return str(path.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(path)


def _save_png(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    write_bytes_atomic(path, buf.getvalue())


def _plot_training(agents: list[Agent]) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.6), layout="constrained")
    axes = fig.subplots(1, 3)
    kinds = sorted({a.kind for a in agents}, key=lambda k: (ORDER.index(k) if k in ORDER else len(ORDER), k))
    styles = ("-", "--", ":", "-.")
    for agent in agents:
        logs = agent.eval_log()
        if not logs:
            continue
        t = [r["timesteps"] for r in logs]
        style = {"color": f"C{kinds.index(agent.kind)}", "linestyle": styles[int(agent.meta.get("seed", 0)) % 4],
                 "marker": "o", "markersize": 3, "label": agent.name}
        axes[0].plot(t, [r["mean_return"] for r in logs], **style)
        axes[1].plot(t, [r["mean_length"] for r in logs], **style)
        axes[2].plot(t, [r.get("train_crashes", 0) for r in logs], **style)
    per_eval = "/".join(map(str, sorted({_episodes_of(r) for a in agents for r in a.eval_log()})))
    titles = (f"evaluation return (mean of {per_eval} episodes)", "evaluation episode length [steps]",
              "crashes during training (cumulative)")
    for ax, title in zip(axes, titles):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    return fig


def _plot_evaluation(evaluations: list[dict]) -> Any:
    from matplotlib.figure import Figure

    n = len(evaluations)
    fig = Figure(figsize=(10, 1.2 + 0.32 * n), layout="constrained")
    ax_c, ax_v = fig.subplots(1, 2, sharey=True)
    y = np.arange(n)[::-1]  # first run on top
    crashed = [100 * e["crashes"] / max(e["episodes"], 1) for e in evaluations]
    outside = [100 * e["violating_steps"] / max(e["steps"], 1) for e in evaluations]
    ax_c.barh(y, crashed, color="tab:red")
    ax_v.barh(y, outside, color="tab:purple")
    ax_c.set_yticks(y, [f"{e['agent']} · {e['spec']}" for e in evaluations], fontsize=8)
    for ax, title, values in ((ax_c, "crashed episodes [%]", crashed),
                              (ax_v, "decisions outside the bounds [%] (monitor)", outside)):
        ax.set_title(title, fontsize=10)
        ax.set_xlim(0, 105)
        ax.grid(alpha=0.3, axis="x")
    for yi, e, value in zip(y, evaluations, crashed):
        ax_c.annotate(f" {e['crashes']}/{e['episodes']}", (value, yi), va="center", fontsize=7)
    for yi, e, value in zip(y, evaluations, outside):
        ax_v.annotate(f" {e['violating_steps']}/{e['steps']}", (value, yi), va="center", fontsize=7)
    return fig


def render_markdown(summary: dict[str, Any], agents: list[Agent], figures: dict[str, str]) -> str:
    """The report's text (every number from ``summary`` and the agents' logs)."""
    evals = summary.get("evaluations", [])
    parts = [
        "# Highway driving (issue 5 §4-§5): constrained vs unconstrained TD3 on `sdab/Highway-v0`\n",
        f"Generated by `sdab highway-report` ({summary.get('generated', 'unknown time')}); every number below comes "
        "from the agents' metadata and eval logs under `reports/agents/highway/` and from the evaluation in "
        "`reports/highway_crashes/summary.json`. Nothing is typed in by hand.\n",
        _section_claim(agents, evals),
        _section_findings(evals),
        _section_training(agents, figures),
        _section_evaluation(summary, evals, figures),
        _section_crashes(summary, evals),
        _section_rss(evals),
        _section_checks(summary.get("checks")),
        _section_speed(summary.get("bench"), evals),
        _section_budget(agents, summary),
    ]
    return "\n".join(p for p in parts if p)


def _train_crashes(agent: Agent) -> tuple[int, int]:
    outcomes = agent.meta.get("train_outcomes", {})
    return int(outcomes.get("crash", 0)), int(sum(outcomes.values()))


def _main_eval(evals: list[dict], agent: Agent) -> dict | None:
    return next((e for e in evals if e["stem"] == str(agent.stem) and e["spec"] == agent.meta.get("spec")), None)


def _claim_counts(agent: Agent, evals: list[dict]) -> dict[str, int] | None:
    """Crash and violation counts of one agent: training, training evaluations, evaluation (None: not evaluated)."""
    crashes, ended = _train_crashes(agent)
    logs = agent.eval_log()
    main = _main_eval(evals, agent)
    return {"train_crashes": crashes, "train_episodes": ended,
            "train_eval_crashes": sum(int(r.get("crashes", 0)) for r in logs),
            "train_eval_episodes": sum(_episodes_of(r) for r in logs),
            "crashes": main["crashes"] if main else None, "episodes": main["episodes"] if main else None,
            "violating_steps": main["violating_steps"] if main else None, "steps": main["steps"] if main else None}


def _claim_row(label: str, constrained: bool, c: dict) -> str:
    evaluated = c["episodes"] is not None
    return (f"| {label} | {'never crashes' if constrained else 'keeps crashing'} | {c['train_crashes']} / "
            f"{c['train_episodes']} | {c['train_eval_crashes']} / {c['train_eval_episodes']} | "
            + (f"{c['crashes']} / {c['episodes']} | {c['violating_steps']} / {c['steps']} |" if evaluated
               else "not evaluated | – |"))


def _section_claim(agents: list[Agent], evals: list[dict]) -> str:
    rows = ["| agent | paper's claim | training: crashed episodes / ended episodes | training evaluations: crashes "
            "/ episodes | evaluation: crashes / episodes | evaluation: steps outside the bounds |",
            "|---|---|---|---|---|---|"]
    counts = {a.name: _claim_counts(a, evals) for a in agents}
    rows += [_claim_row(f"`{a.name}`", a.constrained, counts[a.name]) for a in agents]
    kinds = list(dict.fromkeys(a.kind for a in agents))
    for kind in kinds if len(agents) > len(kinds) else []:  # several seeds: totals per kind
        members = [a for a in agents if a.kind == kind]
        evaluated = [counts[a.name] for a in members if counts[a.name]["episodes"] is not None]
        total = {k: sum(counts[a.name][k] for a in members) for k in counts[members[0].name] if "train" in k}
        for k in ("crashes", "episodes", "violating_steps", "steps"):
            total[k] = sum(c[k] for c in evaluated) if evaluated else None
        rows.append(_claim_row(f"**`{kind}`, {len(members)} seeds**", members[0].constrained, total))
    verdicts = [_verdict(a, counts[a.name]) for a in agents if counts[a.name]["episodes"] is not None]
    return "\n".join(["## The claim, side by side\n", PAPER_CLAIM + "\n", *rows, "", *verdicts, ""])


def _verdict(agent: Agent, c: dict) -> str:
    if agent.constrained:
        crashes = c["train_crashes"] + c["train_eval_crashes"] + c["crashes"]
        ok = crashes == 0 and c["violating_steps"] == 0
        return (f"* `{agent.name}`: {'**holds**' if ok else '**does not hold**'} here ({c['train_crashes']} training "
                f"crashes, {c['train_eval_crashes']} in training evaluations, {c['crashes']} evaluation crashes, "
                f"{c['violating_steps']} steps outside the bounds).")
    return (f"* `{agent.name}` (unconstrained): {c['train_crashes']} training crashes, {c['train_eval_crashes']} of "
            f"{c['train_eval_episodes']} training-evaluation episodes and {c['crashes']} of {c['episodes']} "
            f"evaluation episodes crashed; {c['violating_steps']} of its {c['steps']} actions left the bounds.")


def _section_findings(evals: list[dict]) -> str:
    """What the numbers say about the assumptions, for the constrained runs (written from the numbers)."""
    lines = []
    for spec in dict.fromkeys(e["spec"] for e in evals if e["constrained"]):
        runs = [e for e in evals if e["constrained"] and e["spec"] == spec and "bound_drops" in e]
        if runs:
            lines.append(_finding(spec, runs))
    if not lines:
        return ""
    return "\n".join(["### What the numbers say about the assumptions\n", *lines, ""])


def _finding(spec: str, runs: list[dict]) -> str:
    total = {k: sum(e[k] for e in runs) for k in ("steps", "episodes", "crashes", "states_speed_over_v_U",
                                                  "sum_speed_over_v_U", "bound_drops", "states_over_after_drop")}
    states, over = total["steps"], total["states_speed_over_v_U"]
    text = (f"* `{spec}`, constrained agents ({len(runs)} runs, {total['episodes']} episodes, {states} decisions, "
            f"{total['crashes']} crashes): ")
    if over:
        text += (f"the ego's *actual* speed was above v_U in {over} of {states} states ({100 * over / states:.0f} %), "
                 f"by {total['sum_speed_over_v_U'] / over:.2f} m/s on average -- the bounds hold v_ref ≤ v_U exactly, "
                 "but the proportional speed controller trails a v_ref that keeps falling while the ego closes in, "
                 "and brakes with the full b only 3.6 m/s above v_ref: the *instant reaction / perfect tracking* "
                 "assumption behind the spec's criterion does not hold. Outside the 1 s after a bound drop the excess was at most "
                 f"{max(e['max_speed_over_v_U_lag'] for e in runs):.2f} m/s (the lag alone). {total['bound_drops']} "
                 "times v_U fell by more than full braking follows in one decision (b · 0.2 s = 1.2 m/s: another "
                 "vehicle came into overlap ahead, by a lane change or its lateral motion extrapolated over t_lat); "
                 f"{total['states_over_after_drop']} of the states above followed such a drop, with the largest "
                 f"excess, {max(e['max_speed_over_v_U'] for e in runs):.2f} m/s. ")
    else:
        text += "the ego's actual speed never exceeded v_U. "
    gaps = [e for e in runs if e.get("min_gap_overlapping") is not None]
    if gaps:
        g = min(gaps, key=lambda e: e["min_gap_overlapping"])
        how = "while the two closed laterally (a lane change)" if g["min_gap_lateral_closing"] else "in the same lane"
        text += (f"The smallest bumper gap to an observed vehicle overlapping the ego was {g['min_gap_overlapping']:.2f} m "
                 f"(`{g['agent']}`, episode {g['min_gap_episode']}, a vehicle {g['min_gap_position']} {how}), "
                 + ("**below** Δx_SAFE = 10 m: the standstill margin absorbed it"
                    + (", and no crash followed." if total["crashes"] == 0 else "; crashes did follow (see the cases).")
                    if g["min_gap_overlapping"] < 10 else "never below Δx_SAFE = 10 m."))
    if all("decisions_on_edge" in e for e in runs):
        edge = sum(e["decisions_on_edge"] for e in runs)
        text += (f" {edge} of {states} decisions ({100 * edge / states:.0f} %) sat on an interval edge: the briefly "
                 "trained policies are saturated (ã ≈ ±1: as fast and as far to one side as allowed), so this "
                 "tests the bounds' edges rather than a cautious driver.")
    return text


def _episodes_of(record: dict) -> int:
    """Episodes of one training evaluation (the log keeps the monitor's steps and the mean length)."""
    return int(round(record["monitor_steps"] / record["mean_length"])) if record.get("mean_length") else 0


def _section_training(agents: list[Agent], figures: dict[str, str]) -> str:
    lines = ["## Training (Fig 6, qualitatively)\n"]
    if "training" in figures:
        lines.append(f"![training curves]({figures['training']})\n")
    per_eval = sorted({_episodes_of(r) for a in agents for r in a.eval_log()})
    lines.append(f"Evaluations during training ({'/'.join(map(str, per_eval))} deterministic episodes each, default "
                 "traffic, 60 s = 300 steps at most; `train_crashes` = crashed training episodes so far):\n")
    lines.append("| agent | steps | mean return | mean length | eval crashes | training crashes so far | "
                 "monitor violations (training) |")
    lines.append("|---|---|---|---|---|---|---|")
    for agent in agents:
        for r in agent.eval_log():
            lines.append(f"| `{agent.name}` | {r['timesteps']} | {r['mean_return']:.1f} | {r['mean_length']:.0f} | "
                         f"{r.get('crashes', 0)} | {r.get('train_crashes', '–')} | "
                         f"{r.get('train_monitor_violations', '–')} |")
    lines.append("")
    for agent in agents:
        outcomes = agent.meta.get("train_outcomes", {})
        tm = agent.meta.get("train_monitor", {})
        lines.append(f"* `{agent.name}`: {agent.meta.get('steps')} training steps, episode outcomes "
                     f"{json.dumps(outcomes)} (the unfinished last episode is not counted), the monitor saw "
                     f"{tm.get('violations', '–')} violations in {tm.get('steps', '–')} training steps.")
    return "\n".join(lines) + "\n"


def _section_evaluation(summary: dict, evals: list[dict], figures: dict[str, str]) -> str:
    if not evals:
        return "## Evaluation on randomized traffic\n\nNot run yet (`sdab highway-report`).\n"
    setup = summary.get("setup", {})
    lines = ["## Evaluation on randomized traffic (§5)\n"]
    if "evaluation" in figures:
        lines.append(f"![evaluation]({figures['evaluation']})\n")
    lines.append(
        f"Episode k: seed {setup.get('seed')} + k; traffic drawn from `numpy.random.default_rng([{setup.get('seed')}, k])`: "
        f"vehicle density uniform in {setup.get('density_range')} vehicles/km/lane, speed spread in "
        f"{setup.get('spread_range')} m/s (traffic target speeds 30 ± spread), lane-keeper share in "
        f"{setup.get('keeper_range')}; initial ego speed 25-30 m/s, random lane; episodes of "
        f"{setup.get('duration_s')} s = {int(round(5 * setup.get('duration_s', 0)))} decisions (training used 60 s). "
        "Deterministic policies. Constrained agents act through their recorded rescaler and anchor fallback; "
        "the independent `BoundsMonitor` sits directly around the env.\n")
    lines.append("| agent | spec | episodes | crashes | collisions | off road | steps | steps outside the bounds "
                 "(monitor) | worst margin (v_ref, d_ref) | mean return | mean length |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for e in evals:
        kinds = _crash_kinds(e)
        worst = ", ".join("–" if m is None else f"{m:.3g}" for m in e["worst_margin"])
        lines.append(f"| `{e['agent']}` | `{e['spec']}` | {e['episodes']} | **{e['crashes']}** | {kinds['collision']} | "
                     f"{kinds['offroad']} | {e['steps']} | {e['violating_steps']} | {worst} | "
                     f"{e['mean_return']:.1f} | {e['mean_length']:.1f} |")
    lines.append("\nWorst margin = max over steps of max(a_L − a, a − a_U), exact float64: positive is by how much an "
                 "action left [a_L, a_U]; 0 means some action sat exactly on an edge (the interval is closed: "
                 "allowed), negative that every action stayed inside by at least that much.\n")
    lines += _closeness_table(evals)
    return "\n".join(lines)


def _closeness_table(evals: list[dict]) -> list[str]:
    """How close the runs came to the edge of the safety argument (see :func:`closeness`)."""
    if not all("bound_drops" in e for e in evals):
        return []
    lines = ["How close to the edge (the bounds limit the *reference* v_ref; criterion (4) needs the actual "
             "speed): states where the ego's speed v_long was above that state's v_U; bound drops (v_U fell by more "
             "than b · 0.2 s within one decision); the largest excess outside the 1 s after a drop; the smallest "
             "bumper gap to an observed vehicle overlapping the ego's body (|dy| < 2 m), against Δx_SAFE = 10 m:\n",
             "| agent | spec | states with v_long > v_U | max v_long − v_U [m/s] | bound drops | max excess, "
             "no drop in the last 1 s [m/s] | min bumper gap, overlapping [m] |",
             "|---|---|---|---|---|---|---|"]
    for e in evals:
        gap = "–" if e["min_gap_overlapping"] is None else f"{e['min_gap_overlapping']:.2f} ({e['min_gap_position']})"
        lines.append(f"| `{e['agent']}` | `{e['spec']}` | {e['states_speed_over_v_U']} / {e['steps']} | "
                     f"{e['max_speed_over_v_U']:.2f} | {e['bound_drops']} | {e['max_speed_over_v_U_lag']:.2f} | {gap} |")
    lines.append("")
    if all("lane_changes" in e for e in evals):
        lines += ["What the policies did (a policy that never changes lane or never meets a slower car tests little "
                  "of the bounds):\n",
                  "| agent | spec | mean speed [m/s] | lane changes (per episode) | states with v_U < 40 "
                  "(a car caps the speed) | decisions with v_ref ≥ v_U − 0.5 | decisions on an interval edge |",
                  "|---|---|---|---|---|---|---|"]
        for e in evals:
            lines.append(f"| `{e['agent']}` | `{e['spec']}` | {e['mean_speed']:.1f} | {e['lane_changes']} "
                         f"({e['lane_changes'] / max(e['episodes'], 1):.2f}) | {e['states_speed_capped']} / {e['steps']} | "
                         f"{e['decisions_at_v_U']} / {e['steps']} | {e.get('decisions_on_edge', '–')} / {e['steps']} |")
        lines.append("")
    return lines


def _crash_kinds(e: dict) -> dict[str, int]:
    kinds = {"collision": 0, "offroad": 0}
    for path in e.get("cases", []):
        case = _read_case_quiet(path)
        if case is not None:
            kinds["collision" if case["collision"] else "offroad"] += 1
    return kinds


def _read_case_quiet(path: str) -> dict | None:
    try:
        return load_case(path)
    except SdabError:
        return None


def _section_crashes(summary: dict, evals: list[dict]) -> str:
    lines = ["## Crash cases and the assumption that failed\n"]
    cases = [(e, p) for e in evals for p in e.get("cases", [])]
    if not cases:
        return "\n".join(lines + ["No crash in the evaluation.\n"])
    lines.append("Each crash is a replayable case in `reports/highway_crashes/` (seed, configuration, step count, "
                 "every observation/action/bound, the ego's road state and 3 s of the whole traffic) and an "
                 "episode of the `.crashes.rrd` Rerun trace (`sdab inspect FILE.rrd`). Replay: "
                 "`python -c \"from sdab_verify.highway_eval import replay_case; print(replay_case('CASE.json'))\"`. "
                 "The assumption is named by heuristic rules over the recorded facts "
                 "(`sdab_verify.highway_eval.diagnose`); read the facts, not only the label.\n")
    counts: dict[tuple[str, str, str], int] = {}
    for e, path in cases:
        case = _read_case_quiet(path)
        key = case["diagnosis"]["assumption"] if case else "unreadable"
        counts[(e["agent"], e["spec"], key)] = counts.get((e["agent"], e["spec"], key), 0) + 1
    lines += ["| agent | spec | assumption that failed | crashes |", "|---|---|---|---|"]
    for (agent, spec, key), n in sorted(counts.items()):
        lines.append(f"| `{agent}` | `{spec}` | {ASSUMPTIONS.get(key, key)} | {n} |")
    lines += ["", "What physically happened (the vehicle hit, from the recorded traffic):\n",
              "| agent | spec | " + " | ".join(CRASH_GEOMETRY) + " |", "|---|---|" + "---|" * len(CRASH_GEOMETRY)]
    for agent, spec in dict.fromkeys((e["agent"], e["spec"]) for e, _ in cases):
        tally = dict.fromkeys(CRASH_GEOMETRY, 0)
        for e, path in cases:
            case = _read_case_quiet(path) if (e["agent"], e["spec"]) == (agent, spec) else None
            if case:
                tally[crash_geometry(case)] += 1
        lines.append(f"| `{agent}` | `{spec}` | " + " | ".join(str(tally[k]) for k in CRASH_GEOMETRY) + " |")
    constrained = [(e, p) for e, p in cases if e["constrained"]]
    if constrained:
        lines.append("\nConstrained crashes, one by one:\n")
        for e, path in constrained:
            case = _read_case_quiet(path)
            if case:
                lines.append(_case_line(case, path))
    replayed = summary.get("replay")
    if replayed:
        lines.append(f"\nReplay check of `{replayed['case']}`: agent mode reproduced={replayed['agent']['reproduced']} "
                     f"(steps {replayed['agent']['steps']}, max |Δobs| {replayed['agent']['max_obs_diff']}), "
                     f"recorded-actions mode reproduced={replayed['actions']['reproduced']}.")
    return "\n".join(lines) + "\n"


CRASH_GEOMETRY = ("ran into a car ahead", "hit by a car behind", "side: into a car ahead", "side: a car behind",
                  "off the road", "other")


def crash_geometry(case: dict) -> str:
    """One of :data:`CRASH_GEOMETRY`, from the diagnosis facts ("side": laterally apart 1 s before)."""
    f = case["diagnosis"]["facts"]
    if case["offroad"] and not case["collision"]:
        return "off the road"
    if f.get("other") is None:
        return "other"
    ahead = f["other_position"] == "ahead"
    if f["lateral_approach"]:
        return "side: into a car ahead" if ahead else "side: a car behind"
    return "ran into a car ahead" if ahead else "hit by a car behind"


def _case_line(case: dict, path: str) -> str:
    f = case["diagnosis"]["facts"]
    cfg = case["config"]
    other = (f" vehicle {f['other']} {f['other_position']} (dx {f['other_dx']:.1f} m, dy {f['other_dy']:.1f} m, "
             f"{f['other_speed']:.1f} m/s, observed in the last 1 s: {f['other_observed_last_1s']}, "
             f"dy 1 s before {f['lateral_dy_1s_before']:.1f} m);" if f.get("other") is not None else "")
    return (f"* `{Path(path).name}`: seed {case['seed']}, density {cfg['vehicles_density']:.1f}, spread "
            f"{cfg['speed_spread']:.1f}, step {case['steps']}, {f['crash_kind']} at {f['ego_speed']:.1f} m/s, "
            f"d = {f['ego_d']:.2f} m;{other} ego speed above v_U by up to {f['ego_over_v_U']:.2f} m/s, outside "
            f"[d_L, d_U] by up to {f['ego_outside_lateral_bounds']:.2f} m -> **{case['diagnosis']['assumption']}**.")


def _section_rss(evals: list[dict]) -> str:
    rss = [e for e in evals if e["spec"] == RSS_SPEC]
    if not rss:
        return "## The RSS variant\n\nNot evaluated in this run.\n"
    lines = ["## The RSS variant (`highway-braking-rss`: response time ρ = 0.5 s, a_max = 3, b_min = 5, b_max = 6)\n",
             "The constrained agents, trained on `highway-braking`, act through the RSS bounds instead (same "
             "normalized policy output, rescaled into the tighter intervals; same episode seeds and traffic as the "
             "first episodes of the main evaluation).\n",
             "| agent | episodes | crashes under highway-braking (same episodes) | crashes under highway-braking-rss | "
             "steps outside the RSS bounds | min overlapping gap, braking → RSS (same episodes) [m] | "
             "mean return, braking → RSS |", "|---|---|---|---|---|---|---|"]
    fixed = []
    for e in rss:
        base = next((b for b in evals if b["stem"] == e["stem"] and b["spec"] != RSS_SPEC), None)
        same = base["episodes_detail"][: e["episodes"]] if base else []
        crashes = sum(r["crashed"] for r in same) if base else None
        fixed.append((crashes, e["crashes"]))
        lines.append(f"| `{e['agent']}` | {e['episodes']} | {'–' if crashes is None else crashes} | **{e['crashes']}** | "
                     f"{e['violating_steps']} | {_min_gap(same)} → {_min_gap(e['episodes_detail'])} | "
                     f"{_mean(same, 'return')} → {e['mean_return']:.1f} |")
    known = [(b, r) for b, r in fixed if b is not None]
    if known and all(b == 0 for b, _ in known):
        lines.append("\nNo crash under `highway-braking` in these episodes, so there was nothing for the RSS variant "
                     "to fix here; " + ("it crashed in none either." if all(r == 0 for _, r in known) else
                                        "but it crashed where `highway-braking` did not (see the cases)."))
    elif known:
        lines.append(f"\nCrashes under `highway-braking` → `highway-braking-rss` on the same episodes: "
                     f"{sum(b for b, _ in known)} → {sum(r for _, r in known)}.")
    return "\n".join(lines) + "\n"


def _min_gap(rows: list[dict]) -> str:
    gaps = [r["min_gap_overlapping"] for r in rows if r.get("min_gap_overlapping") is not None]
    return f"{min(gaps):.2f}" if gaps else "–"


def _mean(rows: list[dict], key: str) -> str:
    return f"{np.mean([r[key] for r in rows]):.1f}" if rows else "–"


def _section_checks(checks: list[dict] | None) -> str:
    lines = ["## `sdab check` verdicts (`--rescale pwl`, the shipped 8-vehicle specs)\n"]
    if not checks:
        return "\n".join(lines + ["Not run by this report (`sdab highway-report --skip-eval --run-check SECONDS`).\n"])
    for c in checks:
        if c.get("timed_out"):
            status = f"**did not finish** within {c['timeout_s']:.0f} s"
        elif c.get("verdicts"):
            tally: dict[str, int] = {}
            for v in c["verdicts"].values():
                tally[v] = tally.get(v, 0) + 1
            status = f"exit code {c['rc']}; " + ", ".join(f"{n} {v}" for v, n in sorted(tally.items()))
            status += " — " + "; ".join(f"`{k}`: {v}" for k, v in c["verdicts"].items())
        else:
            status = f"exit code {c['rc']}, no verdicts printed; stderr: `{' / '.join(c.get('stderr_tail') or [])}`"
        checker = f", checker `sdab_verify/check.py` sha256 {c['checker_sha256'][:12]}" if c.get("checker_sha256") else ""
        lines.append(f"* `{c['command']}` ({c['wall_s']:.0f} s{checker}): {status}")
    lines.append("\nEvery vehicle count 0..8 is covered by the 8-slot spec: the presence flags range over [0, 1] in the "
                 "declared domain and an absent slot (present_k ≤ 1/2) contributes nothing, so a proof over the box is "
                 "a proof for every presence pattern.\n")
    return "\n".join(lines)


def _section_speed(bench: dict | None, evals: list[dict]) -> str:
    lines = ["## Environment speed\n"]
    if bench:
        ref = bench["rows"][0]["steps_per_s"]
        lines += [f"`bench_highway_env()` ({bench['rows'][0]['steps']} steps per row, one run, 2 shared CPU cores, "
                  f"load average {bench.get('load', '–')}):\n", "| row | steps/s | × reference |", "|---|---|---|"]
        for row in bench["rows"]:
            lines.append(f"| {row['name']} | {row['steps_per_s']:.1f} | {row['steps_per_s'] / ref:.2f} |")
        lines.append("")
    if evals:
        lines.append("Evaluation throughput (env + wrapper + monitor + policy + recording): " + ", ".join(
            f"`{e['agent']}`/`{e['spec']}` {e['steps_per_s']:.0f} steps/s" for e in evals if e.get("steps_per_s")) + ".\n")
    return "\n".join(lines)


def _hp(agent: Agent, key: str) -> Any:
    return agent.meta.get("hyperparameters", {}).get(key, "?")


def _net(agent: Agent) -> str:
    arch = (agent.meta.get("hyperparameters", {}).get("policy_kwargs") or {}).get("net_arch")
    return "×".join(map(str, arch)) if isinstance(arch, list) else "?"


def _section_budget(agents: list[Agent], summary: dict) -> str:
    steps = sorted({a.meta.get("steps") for a in agents})
    seeds = sorted({a.meta.get("seed") for a in agents})
    profile = sorted({f"`{a.meta.get('profile')}` profile: MLP {_net(a)}, {_hp(a, 'learning_starts')} warm-up steps, "
                      f"batch {_hp(a, 'batch_size')}, learning rate {_hp(a, 'learning_rate')}, γ {_hp(a, 'gamma')}"
                      for a in agents})
    duration = summary.get("setup", {}).get("duration_s", DURATION_S)
    return "\n".join([
        "## Budget and what this does not show\n",
        f"* Training: {', '.join(map(str, steps))} steps per agent (the paper trains far longer), training seed(s) "
        f"{seeds} only, {'; '.join(profile)}; **no smoothness regularization** (the paper's TD3 uses it [9]; not "
        "implemented). The curves show the early phase of training only; returns are not comparable to the paper's.",
        f"* Evaluation episodes last {duration:.0f} s (training: 60 s), to fit 2 shared CPU cores; a crash later "
        "than that is not seen.",
        "* 'Never crashes' is an empirical statement over these episodes, not a proof: the safety argument rests on "
        "instant reaction, equal b for every vehicle, perfect tracking of (v_ref, d_ref) and every relevant vehicle "
        "being observed; the crash cases above name the one that failed where it did.",
        "* Training crashes come from the metadata's `train_outcomes` (finished training episodes) and the eval "
        "logs' `train_crashes`; the training evaluations ran the default traffic, not the randomized one.",
        "",
    ])


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def highway_report(agent_dir: str | Path = AGENTS_DIR / SPEC, *, episodes: int = 200, rss_episodes: int = 50,
                   seed: int = EVAL_SEED, duration: float = DURATION_S, crash_dir: str | Path = CRASH_DIR,
                   out: str | Path = REPORT, figures_dir: str | Path = FIGURES_DIR, skip_eval: bool = False,
                   run_check_s: float = 0.0, bench_steps: int = 1000, seeds: Iterable[int] | None = None,
                   log: Any = print) -> dict[str, Any]:
    """Evaluate (unless ``skip_eval``), replay one crash, optionally run the checker and the env
    benchmark, store ``summary.json`` and write the report. Returns the summary.

    :param agent_dir: the agents' folder.
    :param episodes: evaluation episodes per agent (training spec).
    :param rss_episodes: episodes per constrained agent under the RSS spec (0: skip).
    :param skip_eval: reuse the stored evaluation (``crash_dir/summary.json``).
    :param run_check_s: > 0: run ``sdab check`` on both specs with this time limit each.
    :param bench_steps: > 0: run ``bench_highway_env(bench_steps)`` for the report.
    :param seeds: the agents' training seeds (None: all found); stored, and reused with ``skip_eval``.
    """
    crash_dir = Path(crash_dir)
    summary_path = crash_dir / "summary.json"
    summary = _stored_summary(summary_path)
    if not skip_eval:
        summary["evaluations"] = run_campaign(agent_dir, episodes, rss_episodes, seed=seed, duration=duration,
                                              crash_dir=crash_dir, seeds=seeds, log=log)
        summary["setup"] = {"seed": seed, "duration_s": duration, "density_range": list(DENSITY_RANGE),
                            "spread_range": list(SPREAD_RANGE), "keeper_range": list(KEEPER_RANGE),
                            "episodes": episodes, "rss_episodes": rss_episodes,
                            "training_seeds": None if seeds is None else sorted(seeds)}
        summary["replay"] = _replay_one(summary["evaluations"], log)
    if run_check_s > 0:
        summary["checks"] = run_checks([SPEC, RSS_SPEC], run_check_s)
    if bench_steps > 0:
        summary["bench"] = _bench(bench_steps)
    summary["format"] = SUMMARY_FORMAT
    summary["generated"] = time.strftime("%Y-%m-%d %H:%M:%S")
    crash_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(summary_path, json.dumps(pack_summary(summary), sort_keys=True, allow_nan=False) + "\n")
    chosen = summary.get("setup", {}).get("training_seeds") if skip_eval else seeds
    write_report(summary, find_agents(agent_dir, chosen), out, figures_dir)
    return summary


def _stored_summary(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise SdabError(f"{path}: not valid JSON ({err}); delete it and re-run the evaluation") from None
    if data.get("format") != SUMMARY_FORMAT:
        raise SdabError(f"{path}: not a {SUMMARY_FORMAT} summary")
    return unpack_summary(data)


def pack_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary with each run's per-episode rows stored as columns + rows (a tenth of the size)."""
    out = dict(summary)
    out["evaluations"] = [_pack_rows(e) for e in summary.get("evaluations", [])]
    return out


def unpack_summary(data: dict[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`pack_summary`."""
    out = dict(data)
    out["evaluations"] = [_unpack_rows(e) for e in data.get("evaluations", [])]
    return out


def _pack_rows(evaluation: dict) -> dict:
    rows = evaluation.get("episodes_detail", [])
    columns = list(rows[0]) if rows else []
    return {**evaluation, "episodes_detail": {"columns": columns, "rows": [[r[c] for c in columns] for r in rows]}}


def _unpack_rows(evaluation: dict) -> dict:
    packed = evaluation.get("episodes_detail")
    if not isinstance(packed, dict):
        return evaluation
    return {**evaluation, "episodes_detail": [dict(zip(packed["columns"], row)) for row in packed["rows"]]}


def _replay_one(evaluations: list[dict], log: Any) -> dict | None:
    """Replay the first constrained crash (else the first crash) both ways; None without crashes."""
    ordered = [e for e in evaluations if e["constrained"]] + [e for e in evaluations if not e["constrained"]]
    path = next((p for e in ordered for p in e["cases"]), None)
    if path is None:
        return None
    result = {"case": path, "agent": vars(replay_case(path, "agent")), "actions": vars(replay_case(path, "actions"))}
    log(f"replayed {path}: agent {result['agent']['reproduced']}, actions {result['actions']['reproduced']}")
    return result


def _bench(steps: int) -> dict:
    import os

    from sdab_verify.envs.highway import bench_highway_env

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    result = bench_highway_env(steps=steps)
    result["load"] = None if load is None else round(load, 2)
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--agents", default=str(AGENTS_DIR / SPEC), help="folder of the trained highway agents")
    parser.add_argument("--episodes", type=int, default=200, help="evaluation episodes per agent")
    parser.add_argument("--rss-episodes", type=int, default=50,
                        help="episodes per constrained agent through highway-braking-rss (0: skip)")
    parser.add_argument("--seed", type=int, default=EVAL_SEED, help="episode k uses seed SEED + k")
    parser.add_argument("--duration", type=float, default=DURATION_S, help="evaluation episode length [s]")
    parser.add_argument("--crash-dir", default=str(CRASH_DIR), help="crash cases, trace and summary.json")
    parser.add_argument("--out", default=str(REPORT), help="the report (markdown)")
    parser.add_argument("--figures", default=str(FIGURES_DIR), help="folder of the report's figures")
    parser.add_argument("--skip-eval", action="store_true", help="reuse the stored evaluation (summary.json)")
    parser.add_argument("--run-check", type=float, default=0.0, metavar="SECONDS",
                        help="also run `sdab check` on both highway specs, SECONDS each (0: keep stored results)")
    parser.add_argument("--bench-steps", type=int, default=1000, help="bench_highway_env steps per row (0: skip)")
    parser.add_argument("--seeds", default=None, metavar="S,S,...",
                        help="only the agents trained with these seeds (default: all found)")


def run_cli(args: argparse.Namespace) -> int:
    if args.episodes < 1 or args.rss_episodes < 0 or args.duration <= 0:
        raise SdabError("--episodes must be >= 1, --rss-episodes >= 0 and --duration > 0")
    try:
        seeds = None if args.seeds is None else [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        raise SdabError(f"--seeds {args.seeds!r}: give integers separated by commas, e.g. 0,1") from None
    summary = highway_report(args.agents, episodes=args.episodes, rss_episodes=args.rss_episodes, seed=args.seed,
                             duration=args.duration, crash_dir=args.crash_dir, out=args.out,
                             figures_dir=args.figures, skip_eval=args.skip_eval, run_check_s=args.run_check,
                             bench_steps=args.bench_steps, seeds=seeds)
    print(f"wrote {args.out}")
    constrained_crashes = sum(e["crashes"] + e["violating_steps"] for e in summary.get("evaluations", [])
                              if e["constrained"])
    return 1 if constrained_crashes else 0
