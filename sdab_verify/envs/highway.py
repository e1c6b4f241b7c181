"""``sdab/Highway-v0``: three-lane highway with continuous (v_ref, d_ref) actions (paper §4.1, App. C).

Built on highway-env 1.12.1 -- no new traffic simulator:

* road: ``RoadNetwork.straight_road_network`` (3 straight lanes, 10 km);
* traffic: highway-env's ``IDMVehicle`` (IDM longitudinal + MOBIL lane changes) mixed with a simpler
  rule-based policy, IDM that never changes lane (§C.3); target speeds uniform in 30 ± spread m/s
  (§C.1: limit 30 m/s, some vehicles deviating);
* ego: :class:`ReferenceVehicle`, a ``ControlledVehicle`` (kinematic bicycle model, highway-env's
  cascaded lateral/heading controller and proportional speed controller) whose lateral target is a
  continuous position ``d_ref`` on the road instead of a lane center;
* action: :class:`ReferenceAction`, an ``ActionType`` with a float32 Box over (v_ref, d_ref) in
  physical units (m/s, road lateral coordinate in m);
* observation: :class:`NeighbourObservation` (§C.2), layout in :mod:`sdab_verify.envs.highway_layout`.

Frequencies (chosen for 2 CPU cores; see ``bench_highway_env``): simulation 10 Hz, policy 5 Hz.
10 Hz keeps highway-env's heading loop (time constant 0.2 s) well damped under Euler integration
(5 Hz, as highway-fast-v0 uses, puts it at the deadbeat limit); a 0.2 s decision period keeps the
delay between a bound changing and the controllers reacting short. Traffic is kept to a window
around the ego (vehicles leaving it are respawned at its far edge, outside the perception range),
so the cost per step stays constant however long an episode runs.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from gymnasium import spaces
from highway_env import utils
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import ActionType
from highway_env.envs.common.observation import ObservationType
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle

from sdab_verify.envs import highway_layout as hl
from sdab_verify.envs.highway_config import validate_config
from sdab_verify.errors import SdabError

# The safety argument uses these numbers; fail loudly if a highway-env upgrade changes them.
assert Vehicle.LENGTH == hl.VEHICLE_LENGTH and Vehicle.WIDTH == hl.VEHICLE_WIDTH
assert Vehicle.MAX_SPEED == hl.MAX_SPEED


class TrafficVehicle(IDMVehicle):
    """highway-env's IDM/MOBIL vehicle with its acceleration limits tied to the shared layout.

    IDM never accelerates above ``COMFORT_ACC_MAX`` and its command is clipped to ±``ACC_MAX``, so
    every traffic vehicle brakes at most ``BRAKE_DECEL`` -- the b of the braking criterion (4).
    """

    ACC_MAX = hl.BRAKE_DECEL
    COMFORT_ACC_MAX = hl.MAX_ACCEL


class LaneKeepingVehicle(TrafficVehicle):
    """The simpler rule-based policy of the mix (§C.3): IDM car following, never changes lane."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["enable_lane_change"] = False
        super().__init__(*args, **kwargs)


class ReferenceVehicle(ControlledVehicle):
    """A ``ControlledVehicle`` tracking a continuous speed ``v_ref`` and lateral position ``d_ref``.

    Longitudinal: highway-env's proportional speed controller, clipped to [-BRAKE_DECEL, MAX_ACCEL]
    (the ego brakes as hard as traffic, the criterion's "same b"). Lateral: highway-env's cascade
    (lateral position -> lateral speed -> heading -> heading rate -> steering) with the lateral error
    measured to ``d_ref`` on the road rather than to a lane center, the lateral speed command limited
    to ``MAX_LATERAL_SPEED`` (so the ego can arrest a lateral move within the bounds' lateral
    horizon), and the heading offset limited to ``MAX_HEADING_OFFSET`` (highway-env allows π/4):
    a yawed car is wider across the road
    (L/2·sinψ + W/2·cosψ), and the bounds' lateral margin (``LATERAL_MARGIN``) must cover the ego's
    yaw plus that of a lane-changing IDM car (≈0.5 m at 30 m/s).
    """

    MAX_HEADING_OFFSET = 0.15  # [rad]: +0.36 m half-width at most
    MAX_LATERAL_SPEED = hl.EGO_MAX_LATERAL_SPEED  # [m/s]: a lane change takes ~2 s; see highway_layout

    def __init__(self, road: Road, position: Any, heading: float = 0.0, speed: float = 0.0, **kwargs: Any):
        super().__init__(road, position, heading, speed, **kwargs)
        self.target_lateral = road_coordinates(road, self.position)[1]

    def act(self, action: dict | str | None = None) -> None:
        """Update the references from ``{"v_ref", "d_ref"}`` (if given), then run the controllers."""
        if isinstance(action, dict):
            self.target_speed = float(action["v_ref"])
            self.target_lateral = float(action["d_ref"])
        acceleration = np.clip(self.speed_control(self.target_speed), -hl.BRAKE_DECEL, hl.MAX_ACCEL)
        Vehicle.act(self, {"steering": self.lateral_control(self.target_lateral), "acceleration": float(acceleration)})

    def lateral_control(self, d_ref: float) -> float:
        """Steering angle [rad] driving the lateral road coordinate to ``d_ref`` (same gains as highway-env)."""
        lane = reference_lane(self.road)
        s, d = lane.local_coordinates(self.position)
        future_heading = lane.heading_at(s + self.speed * self.TAU_PURSUIT)
        lateral_speed_command = np.clip(-self.KP_LATERAL * (d - d_ref), -self.MAX_LATERAL_SPEED, self.MAX_LATERAL_SPEED)
        heading_command = np.arcsin(np.clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
        heading_ref = future_heading + np.clip(heading_command, -self.MAX_HEADING_OFFSET, self.MAX_HEADING_OFFSET)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(np.clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
        steering = np.arctan(2 * np.tan(slip_angle))
        return float(np.clip(steering, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))


class CachedRoad(Road):
    """highway-env's ``Road`` with a vectorized ``neighbour_vehicles`` during the decision phase.

    IDM/MOBIL ask for the front/rear neighbours of every vehicle on several lanes each simulation
    step; highway-env answers each query with a Python loop over all vehicles (O(n) lane projections
    per query, ~60% of the step time). Positions cannot change while the vehicles decide
    (``act``), so :meth:`act` projects every vehicle once and answers the queries with numpy --
    the same rule (highway-env's ``on_lane`` with a 1 m margin, nearest ahead with s_v >= s, nearest
    behind with s_v < s). Outside ``act``, for obstacles, or with connected-lane search enabled it
    defers to highway-env. ``tests/test_highway_env.py`` checks the answers are identical.
    """

    _cache: dict | None = None

    def act(self) -> None:
        self._cache = self._project() if not (self.objects or self.neighbour_vehicles_connected_lanes) else None
        try:
            super().act()
        finally:
            self._cache = None

    def _project(self) -> dict:
        lanes = self.network.lanes_list()
        positions = np.array([v.position for v in self.vehicles])
        coords = {}
        for lane in lanes:
            delta = positions - lane.start
            coords[id(lane)] = (delta @ lane.direction, delta @ lane.direction_lateral)
        return {"coords": coords, "index": {id(v): i for i, v in enumerate(self.vehicles)}}

    def neighbour_vehicles(self, vehicle: Vehicle, lane_index: tuple | None = None):
        cache = self._cache
        lane_index = lane_index or vehicle.lane_index
        if cache is None or not lane_index or id(vehicle) not in cache["index"]:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane = self.network.get_lane(lane_index)
        if id(lane) not in cache["coords"]:
            return super().neighbour_vehicles(vehicle, lane_index)
        s_all, lat_all = cache["coords"][id(lane)]
        me = cache["index"][id(vehicle)]
        s = s_all[me]
        on_lane = (
            (np.abs(lat_all) <= lane.width / 2 + 1)
            & (s_all >= -lane.VEHICLE_LENGTH)
            & (s_all < lane.length + lane.VEHICLE_LENGTH)
        )
        on_lane[me] = False
        front = np.flatnonzero(on_lane & (s_all >= s))
        rear = np.flatnonzero(on_lane & (s_all < s))
        v_front = self.vehicles[front[np.argmin(s_all[front])]] if len(front) else None
        v_rear = self.vehicles[rear[np.argmax(s_all[rear])]] if len(rear) else None
        return v_front, v_rear


def reference_lane(road: Road):
    """Lane 0 of the road: its local frame is the road frame (s along the road, d = 0 on lane 0's center)."""
    return road.network.get_lane(("0", "1", 0))


def road_coordinates(road: Road, position: np.ndarray) -> tuple[float, float]:
    """(s, d) road coordinates of a world position."""
    return reference_lane(road).local_coordinates(position)


class ReferenceAction(ActionType):
    """Continuous high-level action (v_ref [m/s], d_ref [m]) as a float32 Box in physical units.

    Actions outside the Box are clipped to it (as highway-env's ``ContinuousAction`` does); NaN or
    infinite actions raise :class:`~sdab_verify.errors.SdabError`.
    """

    def space(self) -> spaces.Box:
        return spaces.Box(hl.ACT_LOW.astype(np.float32), hl.ACT_HIGH.astype(np.float32), dtype=np.float32)

    @property
    def vehicle_class(self) -> type:
        return ReferenceVehicle

    def act(self, action: np.ndarray) -> None:
        try:
            raw = np.asarray(action)
        except (TypeError, ValueError):  # a ragged nesting
            raw = np.empty(0, dtype=object)
        if raw.dtype.kind not in "biuf":  # complex (numpy drops the imaginary part), strings, objects
            raise SdabError(f"sdab/Highway-v0 action must be 2 real numbers (v_ref, d_ref), got {action!r:.80}")
        value = raw.astype(np.float64).reshape(-1)
        if value.shape != (2,):
            raise SdabError(f"sdab/Highway-v0 action must have shape (2,) = (v_ref, d_ref), got {np.shape(action)}")
        if not np.all(np.isfinite(value)):
            raise SdabError(f"sdab/Highway-v0 action must be finite, got {value.tolist()}")
        v_ref, d_ref = np.clip(value, hl.ACT_LOW, hl.ACT_HIGH)
        self.controlled_vehicle.act({"v_ref": v_ref, "d_ref": d_ref})
        self.last_action = value


class NeighbourObservation(ObservationType):
    """§C.2 observation: ego lane offsets and velocity, N nearest vehicles with presence flags.

    Visible = within ``PERCEPTION_RANGE`` longitudinally. Selection (so the vehicles that matter for
    the braking criterion are never crowded out): for every lane, the nearest vehicle ahead and the
    nearest behind among those in the lane's band (center within half a lane + 1 m, highway-env's
    ``neighbour_vehicles`` rule, so a vehicle between lanes counts for both); remaining slots take the
    nearest other visible vehicles. Slots are then sorted by |dx|. Layout: :mod:`highway_layout`.
    """

    def __init__(self, env: AbstractEnv, n_vehicles: int = hl.N_VEHICLES, **kwargs: Any) -> None:
        super().__init__(env)
        self.n_vehicles = n_vehicles
        self.low, self.high = hl.obs_bounds(n_vehicles)

    def space(self) -> spaces.Box:
        return spaces.Box(self.low.astype(np.float32), self.high.astype(np.float32), dtype=np.float32)

    def observe(self) -> np.ndarray:
        ego, others = self.env.road_state()
        obs = np.zeros(hl.obs_dim(self.n_vehicles), dtype=np.float64)
        obs[: hl.LANES] = ego[1] - hl.LANE_WIDTH * np.arange(hl.LANES)
        obs[hl.LANES : hl.EGO_FEATURES] = ego[2:4]
        rel = others - ego  # columns: dx, dy, dvx, dvy
        chosen = select_neighbours(rel[:, 0], others[:, 1], self.n_vehicles)
        for slot, k in enumerate(chosen):
            start = hl.EGO_FEATURES + len(hl.VEHICLE_FEATURES) * slot
            obs[start] = 1.0
            obs[start + 1 : start + 5] = rel[k]
        return np.clip(obs, self.low, self.high).astype(np.float32)


def select_neighbours(dx: np.ndarray, d_other: np.ndarray, n_slots: int) -> list[int]:
    """Indices of the observed vehicles (see :class:`NeighbourObservation`), nearest |dx| first.

    :param dx: (n,) longitudinal distances of all other vehicles to the ego [m].
    :param d_other: (n,) their lateral road coordinates (absolute, lane i centered at i*LANE_WIDTH) [m].
    :param n_slots: the number of observation slots.
    """
    if len(dx) == 0 or n_slots == 0:
        return []
    visible = np.flatnonzero(np.abs(dx) <= hl.PERCEPTION_RANGE)
    by_distance = visible[np.argsort(np.abs(dx[visible]), kind="stable")]
    priority: list[int] = []
    lane_band = hl.LANE_WIDTH / 2 + 1.0
    for center in hl.LANE_WIDTH * np.arange(hl.LANES):
        in_lane = [k for k in by_distance if abs(d_other[k] - center) <= lane_band]
        for ahead in (True, False):
            first = next((k for k in in_lane if (dx[k] >= 0) == ahead), None)
            if first is not None and first not in priority:
                priority.append(first)
    chosen = priority[:n_slots]
    chosen += [k for k in by_distance if k not in chosen][: n_slots - len(chosen)]
    return sorted(chosen, key=lambda k: abs(dx[k]))


class SdabHighwayEnv(AbstractEnv):
    """Three-lane highway driven by (v_ref, d_ref) (paper §4.1, App. C), on highway-env.

    Configure through ``gym.make("sdab/Highway-v0", config={...})``, keyword overrides
    (``gym.make("sdab/Highway-v0", vehicles_density=25)``) or per episode with
    ``env.reset(seed=..., options={"config": {...}})``. Keys: :meth:`default_config`.

    Reward (§C.4): ``reward_offset + (w_F r_F + w_V r_V + w_C r_C + w_R r_R) / (w_F + w_V + w_C + w_R)``
    with penalties r_* in [-1, 0] (frontal: gap below ``frontal_min_gap + frontal_headway * v``;
    velocity: |v - speed_limit| beyond 1 m/s, saturating 10 m/s further; center: offset from the
    nearest lane center per half lane width; right: a free lane exists to the right). A crash
    (collision with a vehicle or with the road boundary) ends the episode with ``collision_reward``.
    The default offset 1 keeps the per-step reward in [0, 1] so surviving always beats crashing
    (with pure penalties an agent would learn that crashing early ends the penalties); set
    ``reward_offset=0`` for the paper's pure-penalty form.
    ``info``: ``crashed`` (collision or off-road), ``collision``, ``offroad``, ``rewards`` (components),
    ``speed``, ``d`` (ego lateral road coordinate), ``action``.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update(
            {
                "observation": {"type": "sdab"},  # informational; spaces are built in define_spaces
                "action": {"type": "sdab-reference"},
                "simulation_frequency": 10,  # [Hz]
                "policy_frequency": 5,  # [Hz]
                "duration": 60.0,  # time limit [s]
                "observed_vehicles": hl.N_VEHICLES,
                "vehicles_density": 15.0,  # traffic vehicles per km per lane in the traffic window
                "traffic_window": (-200.0, 300.0),  # [m] around the ego; beyond PERCEPTION_RANGE both ways
                "speed_limit": hl.SPEED_LIMIT,
                "speed_spread": 3.0,  # traffic target speeds uniform in speed_limit ± spread [m/s]
                "lane_keeper_fraction": 0.25,  # share of rule-based lane keepers in the traffic mix
                "ego_speed": (25.0, 30.0),  # initial ego speed range [m/s]
                "ego_lane": None,  # initial ego lane (None: random)
                "spawn_safe_gap": 2 * hl.SAFE_GAP,  # spawned vehicles satisfy (4) w.r.t. the ego with this Δx_SAFE
                "others_collide": False,  # collisions among traffic (highway-fast-v0 also skips them)
                "frontal_min_gap": 10.0,
                "frontal_headway": 1.0,  # r_F threshold [m], [s]
                "right_free_range": (-20.0, 50.0),  # lane to the right is free if no vehicle has dx in it [m]
                "reward_weights": {"frontal": 1.0, "velocity": 1.0, "center": 0.5, "right": 0.5},
                "reward_offset": 1.0,
                "collision_reward": -1.0,
            }
        )
        return config

    def __init__(self, config: dict | None = None, render_mode: str | None = None, **overrides: Any) -> None:
        merged = dict(config or {})
        merged.update(overrides)
        self._check_keys(merged)
        self._last_rewards: dict[str, float] = {}
        super().__init__(merged, render_mode=render_mode)

    def configure(self, config: dict) -> None:
        """Merge ``config`` and validate the result (:mod:`sdab_verify.envs.highway_config`); a
        refused configuration leaves the previous one in place."""
        self._check_keys(config or {})
        previous = copy.deepcopy(self.config) if hasattr(self, "config") else None  # nested dicts merge in place
        super().configure(config)
        try:
            validate_config(self.config)
        except SdabError:
            if previous is not None:
                self.config = previous
            raise

    def _check_keys(self, config: dict) -> None:
        unknown = sorted(set(config) - set(self.default_config()))
        if unknown:
            raise SdabError(f"sdab/Highway-v0: unknown config key(s) {unknown}; known: {sorted(self.default_config())}")

    def define_spaces(self) -> None:
        self.observation_type = NeighbourObservation(self, n_vehicles=int(self.config["observed_vehicles"]))
        self.action_type = ReferenceAction(self)
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # ---- scene ---------------------------------------------------------------------------------
    def _reset(self) -> None:
        # Lanes carry no speed limit so IDM does not clip target speeds to it (vehicles may deviate).
        network = RoadNetwork.straight_road_network(hl.LANES, length=hl.ROAD_LENGTH, speed_limit=None)
        self.road = CachedRoad(
            network=network, np_random=self.np_random, record_history=self.config["show_trajectories"]
        )
        self._create_ego()
        low, high = self.config["traffic_window"]
        for _ in range(self._traffic_count()):
            self._spawn(low, high)

    def _create_ego(self) -> None:
        lane_id = self.config["ego_lane"]
        lane_id = int(self.np_random.integers(hl.LANES)) if lane_id is None else int(lane_id)
        s0 = -self.config["traffic_window"][0] + 100.0
        speed = float(self.np_random.uniform(*self.config["ego_speed"]))
        lane = self.road.network.get_lane(("0", "1", lane_id))
        ego = ReferenceVehicle(self.road, lane.position(s0, 0.0), lane.heading_at(s0), speed)
        ego.target_speed = speed
        self.controlled_vehicles = [ego]
        self.road.vehicles.append(ego)

    def _traffic_count(self) -> int:
        low, high = self.config["traffic_window"]
        return int(round(self.config["vehicles_density"] * (high - low) / 1000.0 * hl.LANES))

    def _spawn(self, dx_low: float, dx_high: float, attempts: int = 20) -> bool:
        """Add one traffic vehicle at dx in [dx_low, dx_high] from the ego, if a safe spot is found."""
        ego_s = road_coordinates(self.road, self.vehicle.position)[0]
        limit, spread = self.config["speed_limit"], self.config["speed_spread"]
        # the road coordinates of the vehicles already placed, once per spawn rather than once per
        # attempt and vehicle (the same values: resets were ~25 % of a highway fuzz shard's CPU)
        placed = [(vehicle, *road_coordinates(self.road, vehicle.position)) for vehicle in self.road.vehicles]
        for _ in range(attempts):
            lane_id = int(self.np_random.integers(hl.LANES))
            s = ego_s + float(self.np_random.uniform(dx_low, dx_high))
            speed = float(self.np_random.uniform(limit - spread, limit + spread))
            if self._spawn_is_safe(lane_id * hl.LANE_WIDTH, s, speed, placed):
                keeper = self.np_random.uniform() < self.config["lane_keeper_fraction"]
                cls = LaneKeepingVehicle if keeper else TrafficVehicle
                lane = self.road.network.get_lane(("0", "1", lane_id))
                vehicle = cls(self.road, lane.position(s, 0.0), lane.heading_at(s), speed, target_speed=speed)
                vehicle.randomize_behavior()
                vehicle.check_collisions = bool(self.config["others_collide"])
                self.road.vehicles.append(vehicle)
                return True
        return False

    def _spawn_is_safe(self, d: float, s: float, speed: float, placed: list | None = None) -> bool:
        """A spawn keeps a comfortable gap to traffic and satisfies criterion (4) w.r.t. the ego.

        :param placed: ``(vehicle, s_v, d_v)`` of every vehicle on the road (default: computed here).
        """
        overlap = hl.VEHICLE_WIDTH + hl.LATERAL_MARGIN
        if placed is None:
            placed = [(v, *road_coordinates(self.road, v.position)) for v in self.road.vehicles]
        for vehicle, s_v, d_v in placed:
            if abs(d_v - d) >= overlap:
                continue
            gap = abs(s_v - s) - hl.VEHICLE_LENGTH
            if gap < 10.0 + 1.0 * max(speed, vehicle.speed):
                return False
            if vehicle is self.vehicle:
                follower_speed, leader_speed = (vehicle.speed, speed) if s > s_v else (speed, vehicle.speed)
                if not braking_criterion(
                    gap, leader_speed, follower_speed, hl.BRAKE_DECEL, self.config["spawn_safe_gap"]
                ):
                    return False
        return True

    def _recycle_traffic(self) -> None:
        """Respawn vehicles that left the traffic window at its opposite edge (outside perception)."""
        low, high = self.config["traffic_window"]
        edge = min(50.0, (high - low) / 4)
        ego_s = road_coordinates(self.road, self.vehicle.position)[0]
        for vehicle in list(self.road.vehicles[1:]):
            dx = road_coordinates(self.road, vehicle.position)[0] - ego_s
            if low <= dx <= high:
                continue
            self.road.vehicles.remove(vehicle)
            if dx < low:
                self._spawn(high - edge, high)
            else:
                self._spawn(low, low + edge)

    def road_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Road-frame states (s, d, v_s, v_d): the ego's, shape (4,), and the others', shape (n, 4)."""
        lane = reference_lane(self.road)
        frame = np.stack([lane.direction, lane.direction_lateral])  # rows: s axis, d axis

        def state(vehicles: list) -> np.ndarray:
            if not vehicles:
                return np.zeros((0, 4))
            positions = np.array([v.position for v in vehicles]) - lane.start
            velocities = np.array([v.velocity for v in vehicles])
            return np.hstack([positions @ frame.T, velocities @ frame.T])

        return state([self.vehicle])[0], state(self.road.vehicles[1:])

    # ---- step ----------------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._last_rewards = {}
        result = super().step(action)
        self._recycle_traffic()
        return result

    def _offroad(self) -> bool:
        d = road_coordinates(self.road, self.vehicle.position)[1]
        return bool(d - hl.VEHICLE_WIDTH / 2 < hl.D_LEFT or d + hl.VEHICLE_WIDTH / 2 > hl.D_RIGHT)

    def _crashed(self) -> bool:
        return bool(self.vehicle.crashed) or self._offroad()

    def _rewards(self, action: Any) -> dict[str, float]:
        if self._last_rewards:
            return self._last_rewards
        ego, others = self.road_state()
        rel = others - ego
        speed = ego[2]
        ahead = rel[(rel[:, 0] > 0) & (np.abs(rel[:, 1]) < hl.VEHICLE_WIDTH + hl.LATERAL_MARGIN)]
        gap = ahead[:, 0].min() - hl.VEHICLE_LENGTH if len(ahead) else np.inf
        threshold = self.config["frontal_min_gap"] + self.config["frontal_headway"] * max(speed, 0.0)
        lane = int(np.clip(np.round(ego[1] / hl.LANE_WIDTH), 0, hl.LANES - 1))
        offset = ego[1] - lane * hl.LANE_WIDTH
        self._last_rewards = {
            "frontal": -float(np.clip(1.0 - gap / threshold, 0.0, 1.0)),
            "velocity": -float(np.clip((abs(speed - self.config["speed_limit"]) - 1.0) / 10.0, 0.0, 1.0)),
            "center": -float(min(1.0, abs(offset) / (hl.LANE_WIDTH / 2))),
            "right": -float(self._right_lane_free(rel, lane)),
        }
        return self._last_rewards

    def _right_lane_free(self, rel: np.ndarray, lane: int) -> bool:
        if lane >= hl.LANES - 1:
            return False
        ego_d = road_coordinates(self.road, self.vehicle.position)[1]
        d_right_lane = (lane + 1) * hl.LANE_WIDTH - ego_d  # relative lateral position of its center
        low, high = self.config["right_free_range"]
        in_lane = np.abs(rel[:, 1] - d_right_lane) < hl.LANE_WIDTH / 2 + hl.VEHICLE_WIDTH / 2
        return not np.any(in_lane & (rel[:, 0] >= low) & (rel[:, 0] <= high))

    def _reward(self, action: Any) -> float:
        if self._crashed():
            return float(self.config["collision_reward"])
        weights = self.config["reward_weights"]
        rewards = self._rewards(action)
        weighted = sum(weights[name] * rewards[name] for name in weights) / sum(weights.values())
        return float(self.config["reward_offset"] + weighted)

    def _is_terminated(self) -> bool:
        return self._crashed()

    def _is_truncated(self) -> bool:
        return self.time >= self.config["duration"] - 1e-9

    def _info(self, obs: np.ndarray, action: Any = None) -> dict:
        offroad = self._offroad()
        return {
            "crashed": bool(self.vehicle.crashed) or offroad,
            "collision": bool(self.vehicle.crashed),
            "offroad": offroad,
            "speed": float(self.vehicle.speed),
            "d": float(road_coordinates(self.road, self.vehicle.position)[1]),
            "rewards": dict(self._rewards(action)),
            "action": action,
        }


def braking_criterion(gap: float, v_leader: float, v_follower: float, b: float, safe_gap: float) -> bool:
    """Criterion (4): min(Δx, Δx + v_L²/2b - v_F²/2b) > Δx_SAFE (numeric, for spawning)."""
    return gap > safe_gap and gap + (max(v_leader, 0.0) ** 2 - max(v_follower, 0.0) ** 2) / (2 * b) > safe_gap


# ---- benchmark ----------------------------------------------------------------------------------
def _cruise_action(env: Any) -> np.ndarray:
    """Keep the current lane's center at the speed limit (a policy that rarely crashes)."""
    d = road_coordinates(env.unwrapped.road, env.unwrapped.vehicle.position)[1]
    lane = np.clip(np.round(d / hl.LANE_WIDTH), 0, hl.LANES - 1)
    return np.array([hl.SPEED_LIMIT, lane * hl.LANE_WIDTH], dtype=np.float32)


def _time_env(env: Any, steps: int, policy: str, seed: int) -> dict:
    import time

    env.reset(seed=seed)
    env.action_space.seed(seed)
    episodes = 0
    start = time.perf_counter()
    for _ in range(steps):
        action = env.action_space.sample() if policy == "random" else _cruise_action(env)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            episodes += 1
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return {"steps": steps, "seconds": seconds, "steps_per_s": steps / seconds, "episodes_ended": episodes}


def bench_highway_env(steps: int = 1000, seed: int = 0) -> dict:
    """Env steps/s of ``sdab/Highway-v0`` next to highway-env's ``highway-fast-v0``, in one run.

    Rows: highway-fast-v0 with ``ContinuousAction`` and random actions (the reference figure);
    sdab/Highway-v0 with random actions (many short episodes: resets included) and with a
    lane-keeping cruise policy, at the default 10 Hz simulation / 5 Hz policy and at 5 Hz / 5 Hz.

    :param steps: environment steps per row.
    :param seed: reset / action-sampling seed.
    :return: ``{"rows": [...], "ratios": {...}}`` with raw timings; nothing is hard-coded.
    """
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers highway-fast-v0)

    import sdab_verify.envs  # noqa: F401  (registers sdab/Highway-v0)

    cases = [
        (
            "highway-fast-v0 ContinuousAction, random",
            "random",
            lambda: gym.make("highway-fast-v0", config={"action": {"type": "ContinuousAction"}}),
        ),
        ("sdab/Highway-v0 10/5 Hz, random", "random", lambda: gym.make("sdab/Highway-v0")),
        ("sdab/Highway-v0 10/5 Hz, cruise", "cruise", lambda: gym.make("sdab/Highway-v0")),
        ("sdab/Highway-v0 5/5 Hz, cruise", "cruise", lambda: gym.make("sdab/Highway-v0", simulation_frequency=5)),
    ]
    rows = []
    for name, policy, make in cases:
        rows.append({"name": name, "policy": policy, **_time_env(make(), steps, policy, seed)})
    reference = rows[0]["steps_per_s"]
    return {
        "rows": rows,
        "ratios": {row["name"]: row["steps_per_s"] / reference for row in rows[1:]},
        "reference": rows[0]["name"],
    }
