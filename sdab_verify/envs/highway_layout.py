"""Geometry, physical limits and the observation layout of ``sdab/Highway-v0``.

One source of truth shared by the environment (:mod:`sdab_verify.envs.highway`) and the bound
specs (``bounds/highway_braking.py``, ``bounds/highway_braking_rss.py``): the spec evaluates bounds
from the observation alone, so both must agree on what each observation entry means and on the
physical constants the safety argument relies on. Pure Python + numpy, no highway-env import, so a
spec loads quickly.

Coordinates are the road frame of highway-env's straight road: ``s`` longitudinal (driving
direction), ``d`` lateral, with d = 0 on the center of lane 0 (the leftmost lane) and d growing to
the right (lane i is centered at d = i * LANE_WIDTH).

Observation (flat float32 vector, ``OBS_DIM`` = 5 + 5 * N_VEHICLES, default N_VEHICLES = 8):

====================  ==================================================================  ====
index                 entry                                                                unit
====================  ==================================================================  ====
0 .. LANES-1          ``d_off_i``  = d_ego - i * LANE_WIDTH, ego offset to lane i's center  m
LANES                 ``v_long``   ego velocity along the road                              m/s
LANES + 1             ``v_lat``    ego velocity across the road (positive = rightwards)     m/s
5 + 5k + 0            ``present_k`` 1.0 if slot k holds a vehicle, else 0.0 (rest zeros)    --
5 + 5k + 1            ``dx_k``     s_k - s_ego, center-to-center longitudinal distance      m
5 + 5k + 2            ``dy_k``     d_k - d_ego, center-to-center lateral distance           m
5 + 5k + 3            ``dvx_k``    longitudinal velocity of k minus the ego's               m/s
5 + 5k + 4            ``dvy_k``    lateral velocity of k minus the ego's                    m/s
====================  ==================================================================  ====

Slots are sorted by ``|dx|`` (nearest first); filled slots come first. Which vehicles are visible
is decided by the environment (see :mod:`sdab_verify.envs.highway`), always within
``PERCEPTION_RANGE`` longitudinally.
"""

from __future__ import annotations

import numpy as np

# ---- road -------------------------------------------------------------------------------------
LANES = 3
LANE_WIDTH = 4.0  # highway-env StraightLane.DEFAULT_WIDTH [m]
D_LEFT = -LANE_WIDTH / 2  # left road boundary (lateral coordinate) [m]
D_RIGHT = (LANES - 0.5) * LANE_WIDTH  # right road boundary [m]
SPEED_LIMIT = 30.0  # [m/s], paper §C.1
ROAD_LENGTH = 10_000.0  # highway-env straight_road_network default [m]

# ---- vehicles ---------------------------------------------------------------------------------
VEHICLE_LENGTH = 5.0  # highway-env Vehicle.LENGTH [m]
VEHICLE_WIDTH = 2.0  # highway-env Vehicle.WIDTH [m]
BRAKE_DECEL = 6.0  # b: max deceleration of every vehicle (IDM ACC_MAX clip, ego clip) [m/s^2]
MAX_ACCEL = 3.0  # max acceleration of every vehicle (IDM COMFORT_ACC_MAX, ego clip) [m/s^2]
MAX_SPEED = 40.0  # highway-env Vehicle.MAX_SPEED; also the top of the v_ref action range [m/s]
SAFE_GAP = 10.0  # Δx_SAFE of criterion (4): bumper-to-bumper gap kept even after an emergency stop [m]
LATERAL_MARGIN = 1.0  # two vehicles "overlap laterally" when |dy| < VEHICLE_WIDTH + this [m]
LATERAL_HORIZON = 0.6  # bounds extrapolate lateral closing motion this far [s]
EGO_MAX_LATERAL_SPEED = 3.0  # the ego's lateral speed command limit [m/s]

# ---- action: (v_ref, d_ref) in physical units -------------------------------------------------
ACT_NAMES = ("v_ref", "d_ref")
ACT_LOW = np.array([0.0, D_LEFT])
ACT_HIGH = np.array([MAX_SPEED, D_RIGHT])

# ---- observation ------------------------------------------------------------------------------
N_VEHICLES = 8  # observed slots (nearest vehicles)
PERCEPTION_RANGE = 150.0  # |dx| limit of what is observed [m]
EGO_FEATURES = LANES + 2
VEHICLE_FEATURES = ("present", "dx", "dy", "dvx", "dvy")
# Declared ranges; the environment clips into them (relevant only for terminal off-road states).
D_EGO_LOW, D_EGO_HIGH = D_LEFT - 2.0, D_RIGHT + 2.0
V_REL_MAX = 2 * MAX_SPEED
V_LAT_MAX = MAX_SPEED


def obs_dim(n_vehicles: int = N_VEHICLES) -> int:
    """Length of the flat observation for ``n_vehicles`` observed slots."""
    return EGO_FEATURES + len(VEHICLE_FEATURES) * n_vehicles


def vehicle_index(slot: int, feature: str) -> int:
    """Position of ``feature`` (one of :data:`VEHICLE_FEATURES`) of slot ``slot`` in the observation."""
    return EGO_FEATURES + len(VEHICLE_FEATURES) * slot + VEHICLE_FEATURES.index(feature)


def obs_names(n_vehicles: int = N_VEHICLES) -> tuple[str, ...]:
    """Names of the observation entries, in order (``d_off_0``.., ``v_long``, ``v_lat``, ``present_0``..)."""
    ego = tuple(f"d_off_{i}" for i in range(LANES)) + ("v_long", "v_lat")
    others = tuple(f"{f}_{k}" for k in range(n_vehicles) for f in VEHICLE_FEATURES)
    return ego + others


def obs_bounds(n_vehicles: int = N_VEHICLES) -> tuple[np.ndarray, np.ndarray]:
    """Declared (low, high) of every observation entry, float64, shape ``(obs_dim,)``."""
    low = [D_EGO_LOW - i * LANE_WIDTH for i in range(LANES)] + [0.0, -V_LAT_MAX]
    high = [D_EGO_HIGH - i * LANE_WIDTH for i in range(LANES)] + [MAX_SPEED, V_LAT_MAX]
    road_width = D_RIGHT - D_LEFT
    slot_low = [0.0, -PERCEPTION_RANGE, -road_width, -V_REL_MAX, -V_REL_MAX]
    slot_high = [1.0, PERCEPTION_RANGE, road_width, V_REL_MAX, V_REL_MAX]
    low += slot_low * n_vehicles
    high += slot_high * n_vehicles
    return np.array(low, dtype=np.float64), np.array(high, dtype=np.float64)
