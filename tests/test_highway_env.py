"""sdab/Highway-v0: registration, spaces, tracking, termination, determinism, config, fast paths."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle

import sdab_verify.envs  # noqa: F401  (registers sdab/Highway-v0)
from sdab_verify.envs import highway_layout as hl
from sdab_verify.envs.highway import (
    CachedRoad,
    SdabHighwayEnv,
    TrafficVehicle,
    bench_highway_env,
    road_coordinates,
    select_neighbours,
)
from sdab_verify.errors import SdabError

ENV_ID = "sdab/Highway-v0"


def make(**config) -> SdabHighwayEnv:
    return gym.make(ENV_ID, **config)


def step_for(env, action, seconds: float):
    """Repeat ``action`` for ``seconds``; returns the list of (obs, reward, terminated, truncated, info)."""
    steps = int(round(seconds * env.unwrapped.config["policy_frequency"]))
    out = []
    for _ in range(steps):
        out.append(env.step(np.asarray(action, dtype=np.float32)))
        if out[-1][2] or out[-1][3]:
            break
    return out


def test_registered_and_makeable():
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, SdabHighwayEnv)
    obs, info = env.reset(seed=0)
    assert obs.shape == (hl.obs_dim(),) and "crashed" in info


def test_module_prefix_form_works_in_a_fresh_process():
    code = (
        "import gymnasium as gym; e = gym.make('sdab_verify.envs:sdab/Highway-v0'); "
        "o, _ = e.reset(seed=1); print(o.shape)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"({hl.obs_dim()},)"


def test_spaces_are_physical_float32_boxes():
    env = make()
    act, obs = env.action_space, env.observation_space
    assert act.dtype == np.float32 and obs.dtype == np.float32
    np.testing.assert_array_equal(act.low, np.float32([0.0, hl.D_LEFT]))
    np.testing.assert_array_equal(act.high, np.float32([hl.MAX_SPEED, hl.D_RIGHT]))
    low, high = hl.obs_bounds()
    np.testing.assert_array_equal(obs.low, low.astype(np.float32))
    np.testing.assert_array_equal(obs.high, high.astype(np.float32))
    assert len(hl.obs_names()) == hl.obs_dim()


def test_observations_stay_in_declared_space_and_match_the_road():
    env = make(vehicles_density=25.0)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=3)
    for t in range(120):
        assert env.observation_space.contains(obs), t
        ego, others = env.unwrapped.road_state()
        np.testing.assert_allclose(obs[: hl.LANES], ego[1] - hl.LANE_WIDTH * np.arange(hl.LANES), atol=1e-4)
        slots = obs[hl.EGO_FEATURES :].reshape(-1, len(hl.VEHICLE_FEATURES))
        present = slots[:, 0] == 1.0
        assert np.all(slots[~present] == 0.0)
        assert np.all(np.diff(present.astype(int)) <= 0), "filled slots come first"
        assert np.all(np.diff(np.abs(slots[present, 1])) >= 0), "sorted by |dx|"
        rel = others - ego
        for row in slots[present]:  # each observed vehicle is a real vehicle
            assert np.min(np.abs(rel - row[1:]).max(axis=1)) < 1e-3
        obs, _, terminated, truncated, _ = env.step(np.float32([28.0, 4.0 * (t // 40 % 3)]))
        if terminated or truncated:
            obs, _ = env.reset()


def test_speed_and_lateral_references_are_tracked():
    """Tolerance: within 3 s, |v - v_ref| < 0.5 m/s and |d - d_ref| < 0.05 m (no traffic)."""
    env = make(vehicles_density=0.0, ego_lane=0, ego_speed=(25.0, 25.0))
    env.reset(seed=0)
    info = step_for(env, [30.0, 4.0], 3.0)[-1][4]
    assert abs(info["speed"] - 30.0) < 0.5 and abs(info["d"] - 4.0) < 0.05
    info = step_for(env, [20.0, 6.5], 3.0)[-1][4]  # a d_ref between lane centers
    assert abs(info["speed"] - 20.0) < 0.5 and abs(info["d"] - 6.5) < 0.05


def test_braking_is_limited_to_b():
    env = make(vehicles_density=0.0, ego_speed=(30.0, 30.0), ego_lane=1)
    env.reset(seed=0)
    speeds = [r[4]["speed"] for r in step_for(env, [0.0, 4.0], 2.0)]
    dt = 1 / env.unwrapped.config["policy_frequency"]
    decel = -np.diff([30.0] + speeds) / dt
    assert decel.max() <= hl.BRAKE_DECEL + 1e-9 and decel.max() > 0.9 * hl.BRAKE_DECEL


def test_collision_ends_the_episode_with_the_crash_penalty():
    env = make(vehicles_density=0.0, ego_lane=1, ego_speed=(30.0, 30.0))
    env.reset(seed=0)
    road, ego = env.unwrapped.road, env.unwrapped.vehicle
    lane = road.network.get_lane(("0", "1", 1))
    s_ego = road_coordinates(road, ego.position)[0]
    road.vehicles.append(Vehicle(road, lane.position(s_ego + 40.0, 0.0), 0.0, 0.0))  # standing car
    results = step_for(env, [30.0, 4.0], 5.0)
    _, reward, terminated, truncated, info = results[-1]
    assert terminated and not truncated and info["crashed"] and info["collision"]
    assert reward == env.unwrapped.config["collision_reward"]
    assert len(results) < 5 * env.unwrapped.config["policy_frequency"]


def test_leaving_the_road_ends_the_episode():
    env = make(vehicles_density=0.0, ego_lane=2)
    env.reset(seed=0)
    _, _, terminated, _, info = step_for(env, [25.0, hl.D_RIGHT], 5.0)[-1]
    assert terminated and info["crashed"] and info["offroad"] and not info["collision"]
    assert info["d"] + hl.VEHICLE_WIDTH / 2 > hl.D_RIGHT


def test_time_limit_truncates():
    env = make(vehicles_density=0.0, duration=2.0)
    env.reset(seed=0)
    results = step_for(env, [25.0, 4.0], 10.0)
    assert len(results) == 2 * env.unwrapped.config["policy_frequency"]
    assert results[-1][3] and not results[-1][2]


def test_deterministic_given_a_seed():
    def rollout(seed):
        env = make()
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        for t in range(60):
            obs, reward, terminated, truncated, _ = env.step(np.float32([30.0 - t % 7, 4.0 + (t // 20)]))
            trace.append(np.append(obs, reward))
            if terminated or truncated:
                break
        return np.concatenate(trace)

    np.testing.assert_array_equal(rollout(7), rollout(7))
    assert not np.array_equal(rollout(7), rollout(8))


def test_config_through_kwargs_and_reset_options():
    env = make(vehicles_density=0.0)
    obs, _ = env.reset(seed=0)
    assert obs[hl.EGO_FEATURES :: len(hl.VEHICLE_FEATURES)].sum() == 0  # nobody present
    obs, _ = env.reset(seed=0, options={"config": {"vehicles_density": 30.0, "speed_spread": 5.0}})
    assert obs[hl.EGO_FEATURES :: len(hl.VEHICLE_FEATURES)].sum() >= 4
    speeds = [v.target_speed for v in env.unwrapped.road.vehicles[1:]]
    assert min(speeds) >= 25.0 and max(speeds) <= 35.0 and np.ptp(speeds) > 2.0
    assert sum(type(v).__name__ == "LaneKeepingVehicle" for v in env.unwrapped.road.vehicles) >= 1


def test_bad_config_and_bad_actions_are_one_line_errors():
    with pytest.raises(SdabError, match="unknown config key"):
        make(vehicle_density=3)
    with pytest.raises(SdabError, match="multiple"):
        make(simulation_frequency=7)
    env = make()
    env.reset(seed=0)
    with pytest.raises(SdabError, match="finite"):
        env.step(np.float32([np.nan, 4.0]))
    with pytest.raises(SdabError, match="shape"):
        env.step(np.float32([1.0, 2.0, 3.0]))


def test_out_of_box_actions_are_clipped():
    env = make(vehicles_density=0.0, ego_lane=0, ego_speed=(30.0, 30.0))
    env.reset(seed=0)
    step_for(env, [100.0, 0.0], 6.0)
    assert env.unwrapped.vehicle.target_speed == hl.MAX_SPEED


def test_traffic_stays_around_the_ego():
    env = make(vehicles_density=20.0, ego_speed=(39.0, 39.0), speed_spread=0.0, speed_limit=20.0, ego_lane=0)
    env.reset(seed=0)
    count = len(env.unwrapped.road.vehicles)
    step_for(env, [39.0, 0.0], 20.0)  # 19 m/s faster than traffic: everyone is overtaken
    road, ego = env.unwrapped.road, env.unwrapped.vehicle
    low, high = env.unwrapped.config["traffic_window"]
    dxs = [road_coordinates(road, v.position)[0] - road_coordinates(road, ego.position)[0] for v in road.vehicles[1:]]
    assert min(dxs) >= low - 20 and max(dxs) <= high + 20
    assert len(road.vehicles) >= 0.5 * count  # replaced ahead, not just dropped


def test_cached_neighbours_equal_highway_env():
    """Vehicles anywhere across the road (between lanes, off the bands) and in every lane query."""
    env = make(vehicles_density=0.0)
    env.reset(seed=5)
    road = env.unwrapped.road
    assert isinstance(road, CachedRoad)
    rng = np.random.default_rng(0)
    lane0 = road.network.get_lane(("0", "1", 0))
    for _ in range(40):
        s, d = rng.uniform(300, 600), rng.uniform(hl.D_LEFT - 1.5, hl.D_RIGHT + 1.5)
        road.vehicles.append(Vehicle(road, lane0.position(s, d), 0.0, 25.0))
    road._cache = road._project()
    try:
        for vehicle in road.vehicles:
            for lane_index in road.network.lanes_dict():
                fast = road.neighbour_vehicles(vehicle, lane_index)
                slow = Road.neighbour_vehicles(road, vehicle, lane_index)
                assert fast[0] is slow[0] and fast[1] is slow[1]
    finally:
        road._cache = None


def test_each_lane_keeps_its_nearest_leader_and_follower_visible():
    # 12 vehicles crowd lane 0 next to the ego; lane 2's leader (100 m) and follower (-120 m) must
    # stay visible.
    dx = np.concatenate([np.linspace(-30, 30, 12), [100.0, 140.0, -120.0]])
    d = np.concatenate([np.zeros(12), [8.0, 8.0, 8.0]])
    chosen = select_neighbours(dx, d, 8)
    assert 12 in chosen and 14 in chosen and 13 not in chosen and len(chosen) == 8
    # A car 2.9 m off lane 1's center (d = 6.9, changing to lane 2) is lane 1's nearest leader too,
    # ahead of the centered one at 140 m (highway-env's band: half a lane + 1 m).
    chosen = select_neighbours(np.array([0.0, 130.0, 20.0, 140.0]), np.array([0.0, 6.9, 8.0, 4.0]), 3)
    assert chosen == [0, 2, 1]
    assert select_neighbours(np.array([200.0]), np.array([0.0]), 8) == []  # out of range


def test_traffic_brakes_at_most_b():
    assert TrafficVehicle.ACC_MAX == hl.BRAKE_DECEL and TrafficVehicle.COMFORT_ACC_MAX == hl.MAX_ACCEL


def test_bench_reports_raw_rates():
    result = bench_highway_env(steps=20)
    assert len(result["rows"]) == 4 and all(row["steps_per_s"] > 0 for row in result["rows"])
    assert set(result["ratios"]) == {row["name"] for row in result["rows"][1:]}
