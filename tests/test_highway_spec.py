"""highway-braking(-rss): layout agreement with the env, hand-computed cases, the safety meaning of
the bounds checked against an independent numeric criterion (with planted bugs caught), real env
observations, every vehicle count, and the RSS variant's reduction to (4)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sdab_verify.envs  # noqa: F401
from sdab_verify import spec as spec_mod
from sdab_verify.bounds import highway_braking as hb
from sdab_verify.bounds import highway_braking_rss as rss
from sdab_verify.envs import highway_layout as hl
from sdab_verify.errors import SpecError

P = hb.PARAMETERS
W = P["W_veh"] + P["lat_margin"]
D_MIN = hl.D_LEFT + P["W_veh"] / 2 + P["road_margin"]
D_MAX = hl.D_RIGHT - P["W_veh"] / 2 - P["road_margin"]


@pytest.fixture(scope="module")
def spec():
    return spec_mod.load("highway-braking")


@pytest.fixture(scope="module")
def spec_rss():
    return spec_mod.load("highway-braking-rss")


def make_obs(d: float, v: float, vehicles=(), n: int = hl.N_VEHICLES) -> np.ndarray:
    """Observation with the ego at lateral d, speed v; vehicles = [(dx, dy, dvx), ...]."""
    obs = np.zeros(hl.obs_dim(n))
    obs[: hl.LANES] = d - hl.LANE_WIDTH * np.arange(hl.LANES)
    obs[hl.LANES] = v
    for k, (dx, dy, dvx) in enumerate(vehicles):
        obs[hl.vehicle_index(k, "present")] = 1.0
        obs[hl.vehicle_index(k, "dx")] = dx
        obs[hl.vehicle_index(k, "dy")] = dy
        obs[hl.vehicle_index(k, "dvx")] = dvx
    return obs


# ---- an independent numeric statement of what the bounds must guarantee -------------------------
def criterion4(gap: float, v_lead: float, v_follow: float, b: float = P["b"], safe: float = P["dx_safe"]) -> bool:
    return min(gap, gap + v_lead**2 / (2 * b) - v_follow**2 / (2 * b)) > safe


def vehicles_of(obs: np.ndarray, n: int = hl.N_VEHICLES):
    """(dx, dy, speed, reach): reach = how far towards the ego the car closes in t_lat."""
    v_ego = obs[hl.LANES]
    for k in range(n):
        if obs[hl.vehicle_index(k, "present")] > 0.5:
            dx, dy, dvx, dvy = (obs[hl.vehicle_index(k, f)] for f in ("dx", "dy", "dvx", "dvy"))
            closing = max(0.0, -dvy) if dy >= 0 else max(0.0, dvy)
            yield dx, dy, max(0.0, v_ego + dvx), P["t_lat"] * closing


def violations(low: np.ndarray, high: np.ndarray, obs: np.ndarray, crit=criterion4, rng=None) -> list[str]:
    """What the spec promises, checked numerically: every speed in [0, v_U) keeps (4) with each
    vehicle ahead overlapping now or within t_lat whose gap allows it; v_U is the largest such
    speed (up to v_max); every lateral position in [d_L, d_U] keeps (4) with each vehicle
    overlapping that position that does not overlap the ego now; an unsafe vehicle overlapping
    the ego now is never approached laterally. (The t_lat widening of blocked bands only shrinks
    the interval; it is tested by hand-computed cases.)"""
    rng = rng or np.random.default_rng(0)
    d_ego, v_ego = obs[0], obs[hl.LANES]
    out = []
    cars = list(vehicles_of(obs))
    ahead = [(dx, v) for dx, dy, v, reach in cars if dx >= 0 and abs(dy) < W + reach]
    for v in [0.0, high[0] * (1 - 1e-9), *rng.uniform(0, high[0], 5)]:
        for dx, v_lead in ahead:
            gap = dx - P["L_veh"]
            if gap > P["dx_safe"] and not crit(gap, v_lead, v):
                out.append(f"speed {v} unsafe behind car at dx={dx}")
    if high[0] < P["v_max"] - 1e-6:  # maximality: a bit faster breaks (4) with some car
        faster = high[0] * (1 + 1e-6) + 1e-6
        if all(crit(dx - P["L_veh"], v_lead, faster) for dx, v_lead in ahead):
            out.append(f"v_U={high[0]} is not the largest safe speed")
    c = min(max(d_ego, hl.D_LEFT), hl.D_RIGHT)
    for dx, dy, v_other, _reach in cars:
        if crit(dx - P["L_veh"], v_other, v_ego) if dx >= 0 else crit(-dx - P["L_veh"], v_ego, v_other):
            continue
        if abs(dy) < W:  # unsafe and overlapping now: hold position or move away, never towards it
            if (dy > 0 and high[1] > c) or (dy < 0 and low[1] < c):
                out.append(f"interval [{low[1]}, {high[1]}] moves towards an overlapping unsafe car dy={dy}")
            continue
        for d in [low[1], high[1], *rng.uniform(low[1], high[1], 8)]:
            if abs(d - (d_ego + dy)) < W - 1e-9:  # band edges: rounding only
                out.append(f"lateral position {d} overlaps an unsafe car at dx={dx}, dy={dy}")
    return out


def random_traffic_obs(rng: np.random.Generator, n: int = hl.N_VEHICLES) -> np.ndarray:
    d = rng.uniform(-1.0, 9.0)
    cars, lateral = [], []
    for _ in range(rng.integers(0, n + 1)):
        changing = rng.uniform() < 0.3
        lane_d = rng.choice([0.0, 4.0, 8.0]) + rng.uniform(-2.5, 2.5) * changing
        cars.append((rng.uniform(-hl.PERCEPTION_RANGE, hl.PERCEPTION_RANGE), lane_d - d, rng.uniform(-15, 15)))
        lateral.append(rng.uniform(-7, 7) * changing)
    obs = make_obs(d, rng.uniform(0, hl.MAX_SPEED), cars, n)
    for k, dvy in enumerate(lateral):
        obs[hl.vehicle_index(k, "dvy")] = dvy
    return obs


# ---- layout and constants --------------------------------------------------------------------------
def test_spec_layout_matches_the_environment(spec, spec_rss):
    env = gym.make(spec.env_id, **spec.env_kwargs)
    for s in (spec, spec_rss):
        assert s.obs_names == hl.obs_names()
        np.testing.assert_array_equal(s.obs_low, hl.obs_bounds()[0])
        np.testing.assert_array_equal(s.obs_high, hl.obs_bounds()[1])
        np.testing.assert_array_equal(s.act_low, env.action_space.low.astype(np.float64))
        np.testing.assert_array_equal(s.act_high, env.action_space.high.astype(np.float64))
    assert (P["b"], P["L_veh"], P["W_veh"], P["dx_safe"], P["lat_margin"], P["v_max"], P["v_limit"]) == (
        hl.BRAKE_DECEL,
        hl.VEHICLE_LENGTH,
        hl.VEHICLE_WIDTH,
        hl.SAFE_GAP,
        hl.LATERAL_MARGIN,
        hl.MAX_SPEED,
        hl.SPEED_LIMIT,
    )
    assert (hb.LANES, hb.LANE_WIDTH, hb.D_LEFT, hb.D_RIGHT, hb.PERCEPTION_RANGE) == (
        hl.LANES,
        hl.LANE_WIDTH,
        hl.D_LEFT,
        hl.D_RIGHT,
        hl.PERCEPTION_RANGE,
    )
    assert P["t_lat"] == hl.LATERAL_HORIZON
    assert rss.RSS_PARAMETERS["a_accel"] == hl.MAX_ACCEL and rss.RSS_PARAMETERS["b_max"] == hl.BRAKE_DECEL
    assert {"highway-braking", "highway-braking-rss"} <= set(spec_mod.names())


# ---- hand-computed cases -------------------------------------------------------------------------
def test_empty_road_allows_the_whole_road(spec):
    low, high = spec.bounds(make_obs(4.0, 25.0))
    np.testing.assert_allclose(low, [0.0, D_MIN])
    np.testing.assert_allclose(high, [hl.MAX_SPEED, D_MAX])


@pytest.mark.parametrize(
    "dx, dvx, expected",
    [
        (50.0, 0.0, np.sqrt(25.0**2 + 2 * 6 * (50 - 5 - 10))),  # the paper's v_U
        (12.0, 0.0, np.sqrt(25.0**2 - 2 * 6 * 3)),  # gap 7 < Δx_SAFE: slower than the leader
        (5.0, -20.0, 0.0),  # gap 0 behind a 5 m/s car: radicand < 0 -> stop
        (200.0 / 2, 30.0, hl.MAX_SPEED),  # fast leader far ahead: capped at v_max
    ],
)
def test_speed_bound_from_the_braking_criterion(spec, dx, dvx, expected):
    low, high = spec.bounds(make_obs(4.0, 25.0, [(dx, 0.5, dvx)]))
    assert low[0] == 0.0 and high[0] == pytest.approx(expected, rel=1e-12)


def test_speed_bound_ignores_cars_behind_beside_and_absent(spec):
    obs = make_obs(4.0, 25.0, [(-8.0, 0.0, 10.0), (10.0, 4.0, -25.0), (12.0, -3.5, -25.0)])
    obs[hl.vehicle_index(3, "dx")], obs[hl.vehicle_index(3, "dy")] = 6.0, 0.0  # garbage in an absent slot
    assert spec.bounds(obs)[1][0] == hl.MAX_SPEED


def test_lateral_bounds_block_unsafe_neighbours_only(spec):
    # right: a car beside (dx=3) blocks; left: a car far ahead and faster does not
    low, high = spec.bounds(make_obs(4.0, 25.0, [(3.0, 4.0, 0.0), (80.0, -4.0, 5.0)]))
    assert high[1] == pytest.approx(4.0 + 4.0 - W) and low[1] == D_MIN
    # left: a fast car 20 m behind blocks (ego would be its leader: 15 + (25²-35²)/12 < 10)
    low, high = spec.bounds(make_obs(4.0, 25.0, [(-20.0, -4.0, 10.0)]))
    assert low[1] == pytest.approx(4.0 - 4.0 + W) and high[1] == D_MAX
    # the nearest blocker wins; a blocker beyond it does not matter
    low, high = spec.bounds(make_obs(0.0, 25.0, [(0.0, 4.0, 0.0), (0.0, 8.0, 0.0)]))
    assert high[1] == pytest.approx(4.0 - W)


def test_an_overlapping_unsafe_car_is_never_approached(spec):
    # ego drifted to d=3 while slow; a fast car 20 m behind in lane 0 (dy=-3: overlapping now)
    low, high = spec.bounds(make_obs(3.0, 2.0, [(-20.0, -3.0, 20.0)]))
    assert low[1] == 3.0 and high[1] == D_MAX  # hold or move away (right), not into lane 0
    # the same car centered behind the ego (dy=0) restricts neither side
    low, high = spec.bounds(make_obs(3.0, 2.0, [(-20.0, 0.0, 20.0)]))
    assert low[1] == D_MIN and high[1] == D_MAX


def test_lateral_closing_motion_widens_the_blocked_band(spec):
    obs = make_obs(4.0, 25.0, [(3.0, 4.0, 0.0), (-20.0, -4.0, 10.0)])
    obs[hl.vehicle_index(0, "dvy")] = -1.0  # the right-hand car moves towards the ego
    obs[hl.vehicle_index(1, "dvy")] = -3.0  # the left-hand car moves away: no widening
    low, high = spec.bounds(obs)
    assert high[1] == pytest.approx(4.0 + 4.0 - W - P["t_lat"] * 1.0) and low[1] == pytest.approx(4.0 - 4.0 + W)
    obs[hl.vehicle_index(0, "dvy")] = -10.0  # the band reaches the ego: hold position or move away
    assert spec.bounds(obs)[1][1] == pytest.approx(4.0)


def test_a_car_cutting_in_limits_the_speed_before_it_overlaps(spec):
    obs = make_obs(4.0, 30.0, [(20.0, 4.0, -10.0)])  # 20 m ahead in the right lane, 10 m/s slower
    assert spec.bounds(obs)[1][0] == hl.MAX_SPEED
    obs[hl.vehicle_index(0, "dvy")] = -3.0  # moving left at 3 m/s: within t_lat it overlaps
    assert spec.bounds(obs)[1][0] == pytest.approx(np.sqrt(20.0**2 + 2 * 6 * (20 - 5 - 10)))


def test_interval_is_never_empty_even_off_the_band_or_squeezed(spec):
    # ego partly outside the allowed band, blocker right next to it; cars overlapping everywhere
    for d in (hl.D_EGO_LOW, -1.5, 9.3, hl.D_EGO_HIGH):
        obs = make_obs(d, 30.0, [(0.0, 3.0, 0.0), (0.0, -3.0, 0.0), (1.0, 0.0, -30.0), (-1.0, 0.0, 10.0)])
        low, high = spec.bounds(obs)
        assert low[1] <= min(max(d, hl.D_LEFT), hl.D_RIGHT) <= high[1] and 0.0 <= high[0]


# ---- meaning, checked independently, and planted bugs ------------------------------------------
def test_bounds_keep_criterion_4_on_random_traffic(spec):
    rng = np.random.default_rng(1)
    obs = np.array([random_traffic_obs(rng) for _ in range(400)])
    low, high = spec.bounds(obs)
    for i in range(len(obs)):
        assert not violations(low[i], high[i], obs[i], rng=rng), violations(low[i], high[i], obs[i])


@pytest.mark.parametrize("bug", ["none", "swapped_roles", "no_margin", "sqrt_sign"])
def test_the_meaning_check_catches_planted_bugs(bug):
    """The numeric meaning check is not vacuous: each planted bug in the construction is caught
    (and the unmodified construction, same data, is not flagged)."""
    params = dict(P)
    criterion, speed_bound = hb.braking_criterion, hb.braking_speed_bound
    if bug == "swapped_roles":  # leader/follower speeds swapped in the lateral criterion

        def criterion(gap, v_lead, v_follow, p):
            return hb.braking_criterion(gap, v_follow, v_lead, p)
    elif bug == "no_margin":  # the spec believes vehicles are narrower than they are
        params["lat_margin"] = -1.0
    elif bug == "sqrt_sign":  # a sign error in the speed bound
        import sympy as sp

        def speed_bound(gap, v_lead, p):
            return sp.sqrt(sp.Max(0, v_lead**2 + 2 * p["b"] * (gap + p["dx_safe"])))

    buggy = hb.build(name=f"buggy-{bug}", n_vehicles=3, criterion=criterion, speed_bound=speed_bound, parameters=params)
    rng = np.random.default_rng(2)
    obs = np.array([random_traffic_obs(rng, 3) for _ in range(300)])
    found = 0
    for row in obs:
        try:
            low, high = buggy.bounds(row)
        except SpecError:
            found += 1
            continue
        extended = np.concatenate([row, np.zeros(hl.obs_dim() - len(row))])
        found += bool(violations(low, high, extended, rng=rng))
    assert (found == 0) if bug == "none" else (found > 0)


def test_bounds_on_real_environment_observations(spec, spec_rss):
    """A policy acting uniformly inside the bounds, in dense traffic: every interval is non-empty,
    inside the action space, with the anchor inside; torch agrees with numpy."""
    import torch

    env = gym.make("sdab/Highway-v0", vehicles_density=30.0, speed_spread=5.0)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=11)
    seen = []
    for _ in range(150):
        seen.append(obs)
        low, high = spec.bounds(obs)
        action = rng.uniform(low, high).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    X = np.array(seen, dtype=np.float64)
    for s in (spec, spec_rss):
        low, high = s.bounds(X)
        anchor = s.anchor(X)
        assert np.all(low <= high) and np.all(low >= s.act_low) and np.all(high <= s.act_high)
        assert np.all((low <= anchor) & (anchor <= high))
        assert np.any(high[:, 0] < hl.MAX_SPEED)  # traffic did constrain the bounds
        assert np.any(high[:, 1] < D_MAX) or np.any(low[:, 1] > D_MIN)
        t_low, t_high = s.bounds_torch(torch.tensor(X))
        np.testing.assert_allclose(t_low.numpy(), low, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(t_high.numpy(), high, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [0, 1, 3])
def test_every_vehicle_count(spec, n):
    """The spec for n slots is the 8-slot spec with the other slots empty."""
    small = hb.build(name=f"highway-braking-n{n}", n_vehicles=n)
    assert small.env_kwargs == {"observed_vehicles": n} and small.obs_dim == hl.obs_dim(n)
    rng = np.random.default_rng(n)
    obs = np.array([random_traffic_obs(rng, n) for _ in range(100)])
    padded = np.hstack([obs, np.zeros((len(obs), hl.obs_dim() - obs.shape[1]))])
    for a, b in zip(small.bounds(obs), spec.bounds(padded)):
        np.testing.assert_array_equal(a, b)


# ---- the RSS variant -------------------------------------------------------------------------------
def rss_numeric(v_rear, v_front, rho, a, b_min, b_max):
    return max(0.0, v_rear * rho + a * rho**2 / 2 + (v_rear + rho * a) ** 2 / (2 * b_min) - v_front**2 / (2 * b_max))


def test_rss_with_zero_reaction_and_equal_braking_is_highway_braking():
    params = {**rss.PARAMETERS_RSS, "rho": 0.0, "b_min": P["b"], "b_max": P["b"]}
    reduced = hb.build(
        name="rss-reduced",
        n_vehicles=3,
        criterion=rss.rss_criterion,
        speed_bound=rss.rss_speed_bound,
        parameters=params,
    )
    braking = hb.build(name="braking-3", n_vehicles=3)
    rng = np.random.default_rng(3)
    obs = np.array([random_traffic_obs(rng, 3) for _ in range(300)])
    for a, b in zip(reduced.bounds(obs), braking.bounds(obs)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_rss_speed_bound_is_the_largest_rss_safe_speed(spec_rss):
    p = rss.PARAMETERS_RSS
    args = (p["rho"], p["a_accel"], p["b_min"], p["b_max"])
    rng = np.random.default_rng(4)
    for _ in range(200):
        dx, v_lead = rng.uniform(0, 150), rng.uniform(0, 40)
        v_u = spec_rss.bounds(make_obs(4.0, 20.0, [(dx, 0.0, v_lead - 20.0)]))[1][0]
        gap = dx - P["L_veh"] - P["dx_safe"]
        if gap <= 0:  # no speed is RSS-safe: drive slower than the leader (the gap opens)
            assert v_u <= v_lead
        elif 0 < v_u < P["v_max"]:
            assert rss_numeric(v_u * (1 - 1e-9), v_lead, *args) < gap
            assert rss_numeric(v_u * (1 + 1e-6) + 1e-6, v_lead, *args) > gap
        elif v_u == 0.0:
            assert rss_numeric(0.0, v_lead, *args) >= gap - 1e-9


def test_rss_is_more_cautious_than_4(spec, spec_rss):
    rng = np.random.default_rng(5)
    obs = np.array([random_traffic_obs(rng) for _ in range(300)])
    (l4, h4), (lr, hr) = spec.bounds(obs), spec_rss.bounds(obs)
    assert np.all(hr[:, 0] <= h4[:, 0] + 1e-9) and np.all(hr[:, 1] <= h4[:, 1] + 1e-9)
    assert np.all(lr[:, 1] >= l4[:, 1] - 1e-9) and np.any(hr[:, 0] < h4[:, 0] - 1.0)
