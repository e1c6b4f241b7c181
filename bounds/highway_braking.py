"""highway-braking: safe (v_ref, d_ref) bounds from the braking criterion (4) (paper §4.1, App. C.5).

Environment ``sdab/Highway-v0`` (sdab_verify/envs/highway.py); observation layout in
sdab_verify/envs/highway_layout.py, repeated here so that this file alone defines the spec (its
content hash covers everything below except the criterion functions the RSS variant passes in);
``tests/test_highway_spec.py`` checks the two layouts, and the physical constants, are the same.

Criterion (4) for a leader L and a follower F, gap Δx bumper to bumper:
    min(Δx, Δx + v_L²/2b − v_F²/2b) > Δx_SAFE.
Vehicles: slot k of the observation (present_k, dx_k, dy_k, dvx_k, dvy_k); its longitudinal speed
is v_k = max(0, v_long + dvx_k) (a reversing car is treated as standing: conservative for both
roles), the ego's is v_long ≥ 0. "Ahead" means dx_k ≥ 0 (highway-env's front-vehicle rule);
"overlapping" means |dy_k| < w = VEHICLE_WIDTH + LATERAL_MARGIN (the margin covers the yaw of the
ego and of a lane-changing car). Lateral motion: the paper's criterion looks at positions only;
here a closing lateral motion (relative lateral speed towards the other car, dvy_k) is
extrapolated over t_lat, so a car cutting in -- or the ego drifting towards it -- counts as
overlapping (for v_U) and blocks (for d_ref) before the bodies are within w. t_lat covers the
0.2 s decision period plus the lateral controller's response (the ego's lateral speed is capped at
3 m/s by the env; an IDM lane change starts at up to ~7 m/s).

v_ref ∈ [0, v_U] with v_U = min(v_max, min_k v_U,k) over present vehicles ahead that overlap
(now or within t_lat), and
    v_U,k = sqrt(max(0, v_k² + 2b(dx_k − L − Δx_SAFE))).
Domain: for Δx ≥ Δx_SAFE the radicand is ≥ v_k² ≥ 0 and v_U,k is the paper's bound (the largest
ego speed satisfying (4)). For Δx < Δx_SAFE no speed satisfies (4); there the clamped radicand
gives v_U,k < v_k (drive slower than the leader, so the gap opens), falling to 0 once
Δx ≤ Δx_SAFE − v_k²/2b (too close: stop). The bound is continuous in Δx, always ≥ 0, so with
the lower bound 0 (the action space's) the interval is never empty.

d_ref ∈ [d_L, d_U]: the paper's D_SAFE asks for the nearest, largest interval of lateral positions
d for which (4) holds with every visible vehicle overlapping d (ego as follower of a vehicle ahead,
as leader of one behind). Constructed symbolically as the connected safe set around the ego's
current position c = clamp(d_ego, d_left, d_right) -- the nearest interval, at distance zero:
  * vehicle k *blocks* if it is present and fails (4) with the ego at the current speed; it
    blocks the positions within w of it, widened on the ego's side by t_lat times the closing
    lateral speed;
  * d_U = max(c, min(d_max, min over right-hand blockers of d_ego + dy_k − w − t_lat·max(0, −dvy_k))),
    d_L = min(c, max(d_min, max over left-hand blockers of d_ego + dy_k + w + t_lat·max(0, dvy_k))),
  * d_min, d_max keep the car body ROAD_MARGIN inside the road boundaries.
Conservative choices (stated, not hidden): (a) a blocker that already overlaps the ego (its band,
widened, reaches the ego) puts its band edge beyond c, so on that side the interval ends at c: the
ego may hold its lateral position or move away from it, never further towards its center (that
is where it would have to pass through the blocker; a blocker exactly centered on the ego,
dy_k = 0, restricts neither side -- v_U handles it if it is ahead); (b) blocked bands are open at
±w, so d_U can sit exactly w from a blocker's center (a LATERAL_MARGIN gap between the bodies);
(c) when the ego is outside [d_min, d_max] (still on the road) the interval reaches from its
position towards the band, never pulling it sideways into a blocked band. d_L ≤ c ≤ d_U holds by
construction: the interval is never empty, for any presence pattern (0..N vehicles).

Assumptions (the crash campaign tests them): every vehicle brakes with at most b and the ego can
brake with b (the env clips IDM and the ego at BRAKE_DECEL); the ego reacts instantly (the real
delay is the 0.2 s decision period plus the speed controller's lag -- the RSS variant
``highway-braking-rss`` budgets for it); vehicles outside the N observed slots are ignored.

Anchor (σ_pwl): v_0 = min(speed limit, v_U) ∈ [0, v_U]; d_0 = c ∈ [d_L, d_U] (keep the current
lateral position). Not for σ_hyp, which needs the anchor strictly inside: v_0 = v_U whenever
v_U < 30 and c = d_L on a blocked side, so ``sdab check --rescale hyp`` reports anchor
counterexamples (the paper trains σ_lin / σ_pwl here).

Checking every vehicle count: ``build(n_vehicles=n)`` is the spec for n observed slots; absent
slots (present_k = 0) contribute nothing, so the N-slot spec covers 0..N visible vehicles.
"""
from __future__ import annotations

from typing import Callable

import sympy as sp

from sdab_verify.spec import Spec

# ---- layout and physical constants (= sdab_verify/envs/highway_layout.py, checked by tests) ----
ENV_ID = "sdab/Highway-v0"
N_VEHICLES = 8
LANES, LANE_WIDTH = 3, 4.0
D_LEFT, D_RIGHT = -2.0, 10.0  # road boundaries (lane 0 centered at d = 0)
PERCEPTION_RANGE = 150.0
MAX_SPEED = 40.0
SPEED_LIMIT = 30.0
VEHICLE_FEATURES = ("present", "dx", "dy", "dvx", "dvy")

PARAMETERS = {
    "b": 6.0,  # max deceleration of every vehicle [m/s^2]
    "L_veh": 5.0,  # vehicle length: center-to-center distance minus L_veh = bumper gap [m]
    "W_veh": 2.0,  # vehicle width [m]
    "dx_safe": 10.0,  # Δx_SAFE [m]
    "lat_margin": 1.0,  # lateral margin added to W_veh for "overlap" [m]
    "road_margin": 0.5,  # body kept this far inside the road boundaries [m]
    "t_lat": 0.6,  # lateral horizon: closing lateral motion extrapolated this far [s]
    "v_max": MAX_SPEED,  # top of the v_ref action range [m/s]
    "v_limit": SPEED_LIMIT,  # anchor speed [m/s]
}

Criterion = Callable[..., sp.Basic]


def _min(*args: sp.Expr) -> sp.Expr:
    return sp.Min(*args, evaluate=False) if len(args) > 1 else args[0]


def _max(*args: sp.Expr) -> sp.Expr:
    return sp.Max(*args, evaluate=False) if len(args) > 1 else args[0]


def observation_layout(n_vehicles: int) -> tuple[list[str], list[float], list[float]]:
    """Names and declared box of the flat observation with ``n_vehicles`` slots."""
    names = [f"d_off_{i}" for i in range(LANES)] + ["v_long", "v_lat"]
    low = [D_LEFT - 2.0 - i * LANE_WIDTH for i in range(LANES)] + [0.0, -MAX_SPEED]
    high = [D_RIGHT + 2.0 - i * LANE_WIDTH for i in range(LANES)] + [MAX_SPEED, MAX_SPEED]
    width = D_RIGHT - D_LEFT
    for k in range(n_vehicles):
        names += [f"{f}_{k}" for f in VEHICLE_FEATURES]
        low += [0.0, -PERCEPTION_RANGE, -width, -2 * MAX_SPEED, -2 * MAX_SPEED]
        high += [1.0, PERCEPTION_RANGE, width, 2 * MAX_SPEED, 2 * MAX_SPEED]
    return names, low, high


def braking_criterion(gap: sp.Expr, v_lead: sp.Expr, v_follow: sp.Expr, p: dict) -> sp.Basic:
    """Criterion (4): min(Δx, Δx + v_L²/2b − v_F²/2b) > Δx_SAFE, as a sympy boolean."""
    return sp.And(gap > p["dx_safe"], gap + (v_lead**2 - v_follow**2) / (2 * p["b"]) > p["dx_safe"])


def braking_speed_bound(gap: sp.Expr, v_lead: sp.Expr, p: dict) -> sp.Expr:
    """Largest follower speed allowed by (4), radicand clamped at 0 (see the module docstring)."""
    return sp.sqrt(sp.Max(0, v_lead**2 + 2 * p["b"] * (gap - p["dx_safe"])))


def build(name: str = "highway-braking", n_vehicles: int = N_VEHICLES, criterion: Criterion = braking_criterion,
          speed_bound: Callable[..., sp.Expr] = braking_speed_bound, parameters: dict | None = None,
          description: str = "") -> Spec:
    """The highway spec for ``n_vehicles`` observed slots with a given longitudinal criterion.

    :param name: spec name.
    :param n_vehicles: observation slots (the env's ``observed_vehicles``).
    :param criterion: ``criterion(gap, v_lead, v_follow, p)`` -> sympy boolean "safe".
    :param speed_bound: ``speed_bound(gap, v_lead, p)`` -> largest safe follower speed (>= 0).
    :param parameters: parameter values (default :data:`PARAMETERS`); symbols named by the keys.
    :param description: one paragraph for reports.
    """
    values = dict(PARAMETERS if parameters is None else parameters)
    # Exact values substituted here (not by Spec): with the Min/Max below left unevaluated, sympy
    # never runs its pairwise Min/Max simplification over these large Piecewise arguments (tens of
    # seconds for 8 vehicles); the compiled evaluators and the checker see the same expressions.
    p = {key: sp.Rational(value) for key, value in values.items()}
    names, low, high = observation_layout(n_vehicles)
    x = {n: sp.Symbol(n, real=True) for n in names}
    d_ego, v_ego = x["d_off_0"], x["v_long"]
    w = p["W_veh"] + p["lat_margin"]
    d_min = sp.Rational(D_LEFT) + p["W_veh"] / 2 + p["road_margin"]
    d_max = sp.Rational(D_RIGHT) - p["W_veh"] / 2 - p["road_margin"]
    c = _min(_max(d_ego, sp.Rational(D_LEFT)), sp.Rational(D_RIGHT))  # the ego's position, in the action space

    speed_caps, right_edges, left_edges, predicates = [p["v_max"]], [d_max], [d_min], {}
    for k in range(n_vehicles):
        present, dx, dy, dvx, dvy = (x[f"{f}_{k}"] for f in VEHICLE_FEATURES)
        is_present, ahead = present > sp.Rational(1, 2), dx >= 0
        # lateral closing motion (either car moving towards the other), extrapolated t_lat ahead
        reach_from_right = p["t_lat"] * _max(0, -dvy)  # k on the right moving left, relatively
        reach_from_left = p["t_lat"] * _max(0, dvy)
        overlaps_soon = sp.And(dy < w + reach_from_right, dy > -w - reach_from_left)
        v_other = sp.Max(0, v_ego + dvx)
        safe = sp.Or(sp.And(ahead, criterion(dx - p["L_veh"], v_other, v_ego, p)),
                     sp.And(sp.Not(ahead), criterion(-dx - p["L_veh"], v_ego, v_other, p)))
        blocks = sp.And(is_present, sp.Not(safe))
        limits_speed = sp.And(is_present, ahead, overlaps_soon)
        speed_caps.append(sp.Piecewise((speed_bound(dx - p["L_veh"], v_other, p), limits_speed), (p["v_max"], True)))
        right_edges.append(sp.Piecewise((d_ego + dy - w - reach_from_right, sp.And(blocks, dy > 0)), (d_max, True)))
        left_edges.append(sp.Piecewise((d_ego + dy + w + reach_from_left, sp.And(blocks, dy < 0)), (d_min, True)))
        predicates[f"blocks_{k}"] = blocks
        predicates[f"limits_speed_{k}"] = limits_speed

    v_upper = _min(*speed_caps)
    d_upper = _max(c, _min(*right_edges))
    d_lower = _min(c, _max(*left_edges))
    return Spec(
        name=name,
        env_id=ENV_ID,
        env_kwargs={} if n_vehicles == N_VEHICLES else {"observed_vehicles": n_vehicles},
        description=description or __doc__.split("\n")[0],
        obs=names,
        obs_low=low,
        obs_high=high,
        act_low=[0.0, D_LEFT],
        act_high=[MAX_SPEED, D_RIGHT],
        parameters=values,
        predicates=predicates,
        lower=[sp.Integer(0), d_lower],
        upper=[v_upper, d_upper],
        anchor=[_min(p["v_limit"], v_upper), c],
        relations=[x[f"d_off_{i}"] - d_ego + i * sp.Rational(LANE_WIDTH) for i in range(1, LANES)],
    )


SPEC = build()
