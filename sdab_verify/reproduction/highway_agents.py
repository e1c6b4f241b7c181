"""Highway reproduction, the pieces: trained agents on disk, randomized traffic, one recorded episode."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.errors import SdabError

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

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
        text = _read(path, "an agent's eval log")
        try:
            return [json.loads(line) for line in text.splitlines() if line.strip()]
        except (ValueError, RecursionError) as err:
            raise SdabError(f"{path}: not JSON lines ({str(err)[:200]})") from None


def _read(path: Path, what: str) -> str:
    """A bounded read of a regular file (a FIFO named like an agent's file hung the report)."""
    from sdab_verify.inputs import read_small_text

    return read_small_text(path, what, 64 * 1024 * 1024)


def find_agents(agent_dir: str | Path, seeds: Iterable[int] | None = None) -> list[Agent]:
    """Finished agents (metadata ``.json`` of format ``sdab-agent/1`` next to a ``.zip``), report order.

    :param agent_dir: a folder such as ``reports/agents/highway/highway-braking``.
    :param seeds: only these training seeds (None: all).
    """
    wanted = None if seeds is None else {int(s) for s in seeds}
    agents = []
    for meta_path in sorted(Path(agent_dir).glob("*_seed*.json")):
        try:
            meta = json.loads(_read(meta_path, "an agent's metadata"))
        except (ValueError, RecursionError) as err:
            raise SdabError(f"{meta_path}: not valid JSON ({str(err)[:200]})") from None
        if not isinstance(meta, dict) or meta.get("format") != "sdab-agent/1":
            continue
        if not meta_path.with_suffix(".zip").exists():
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
    return {
        "duration": float(duration),
        "vehicles_density": float(rng.uniform(*DENSITY_RANGE)),
        "speed_spread": float(rng.uniform(*SPREAD_RANGE)),
        "lane_keeper_fraction": float(rng.uniform(*KEEPER_RANGE)),
    }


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
    return [
        *map(float, ego),
        float(vehicle.heading),
        float(vehicle.speed),
        float(vehicle.target_speed),
        float(vehicle.target_lateral),
    ]


def traffic_snapshot(raw: Any, step: int, ids: _VehicleIds) -> dict[str, Any]:
    """Every traffic vehicle: id, s, d, v_s, v_d, heading, observed (in the obs slots now), crashed."""
    from sdab_verify.envs.highway import select_neighbours

    ego, others = raw.road_state()
    observed = set(select_neighbours(others[:, 0] - ego[0], others[:, 1], int(raw.config["observed_vehicles"])))
    rows = [
        [ids(v), *map(float, state), float(v.heading), float(k in observed), float(v.crashed)]
        for k, (v, state) in enumerate(zip(raw.road.vehicles[1:], others))
    ]
    return {"step": step, "columns": ["id", "s", "d", "v_s", "v_d", "heading", "observed", "crashed"], "vehicles": rows}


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
    episode.crashed, episode.collision, episode.offroad = (
        bool(info.get(k)) for k in ("crashed", "collision", "offroad")
    )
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
    return {
        "states_speed_over_v_U": int(np.sum(over > 0)),
        "max_speed_over_v_U": float(over.max()) if n else 0.0,
        "sum_speed_over_v_U": float(over[over > 0].sum()),
        "bound_drops": int(drops.sum()),
        "states_over_after_drop": int(np.sum((over > 0) & after_drop)),
        "max_speed_over_v_U_lag": float(over[lag].max()) if lag.any() else 0.0,
        **_closest_overlap(obs, hl),
    }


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
    return {
        "min_gap_overlapping": best[0],
        "min_gap_position": "ahead" if best[1] >= 0 else "behind",
        "min_gap_lateral_closing": best[2],
    }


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
    return {
        "mean_speed": float(obs[:, hl.LANES].mean()),
        "lane_changes": int(np.count_nonzero(np.diff(lanes))),
        "states_speed_capped": int(np.sum(high[:, 0] < hl.MAX_SPEED)),
        "decisions_at_v_U": int(np.sum(action[:, 0] >= high[:, 0] - 0.5)),
        "decisions_on_edge": int(np.sum(on_edge.any(axis=1))),
    }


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


def make_eval_env(spec: Spec, method: str | None, anchor_fallback: str | None) -> Any:
    """``make_env`` with the monitor's violations collected in ``env.violation_log`` (and ``env.bound_spec``)."""
    from sdab_verify.wrappers import make_env

    log: list[Any] = []
    env = make_env(spec, method, monitor=True, anchor_fallback=anchor_fallback, on_violation=log.append)
    env.violation_log, env.bound_spec = log, spec
    return env
