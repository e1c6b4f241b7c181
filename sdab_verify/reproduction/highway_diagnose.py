"""Highway reproduction: which assumption of the safety argument a crash broke (heuristic rules over recorded facts)."""

from __future__ import annotations

from typing import Any

import numpy as np

from sdab_verify.reproduction.highway_agents import DECISION_S, LOOKBACK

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
    facts: dict[str, Any] = {
        "crash_kind": "collision" if case["collision"] else "offroad",
        "ego_speed": float(ego[-1, 5]),
        "ego_d": float(ego[-1, 1]),
        "ego_over_v_U": over,
        "ego_outside_lateral_bounds": lateral_out,
        "other": None,
    }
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
    decel = max(((v0 - v1) / DECISION_S for (t0, v0), (t1, v1) in zip(speeds, speeds[1:]) if t1 == t0 + 1), default=0.0)
    facts.update(
        {
            "other": other,
            "other_dx": float(dx),
            "other_dy": float(dy),
            "other_position": "ahead" if dx > 0 else "behind",
            "other_speed": float(last[2]),
            "other_v_d": float(last[3]),
            "other_observed_last_1s": all(seen) if seen else False,
            "other_max_decel": float(decel),
            "lateral_dy_1s_before": float(early_dy),
            "lateral_approach": bool(early_dy >= hl.VEHICLE_WIDTH + hl.LATERAL_MARGIN),
        }
    )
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


CRASH_GEOMETRY = (
    "ran into a car ahead",
    "hit by a car behind",
    "side: into a car ahead",
    "side: a car behind",
    "off the road",
    "other",
)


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


def case_digest(case: dict[str, Any], path: str | None) -> dict[str, Any]:
    """What the report needs of one crash, small enough to keep for every crash in ``summary.json``.

    :param case: a crash case (see :func:`sdab_verify.reproduction.highway_cases.load_case`).
    :param path: where its file is, or None once the file is dropped (a light case: regenerable by
        re-running the evaluation, whose episodes are deterministic in their seed and configuration).
    """
    return {
        "case": path,
        "episode": case["episode"],
        "seed": case["seed"],
        "full": bool(case.get("full")),
        "collision": bool(case["collision"]),
        "offroad": bool(case["offroad"]),
        "assumption": case["diagnosis"]["assumption"],
        "geometry": crash_geometry(case),
    }
