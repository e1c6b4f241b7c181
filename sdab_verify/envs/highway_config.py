"""Validation of ``sdab/Highway-v0``'s configuration: one-line errors before anything is built.

Every key the environment reads is checked for its type, finiteness and a range that bounds
the work and memory it causes. Before these checks, ``observed_vehicles=10**9`` allocated the
observation box until a MemoryError, ``vehicles_density=1e9`` spawned vehicles for ever,
``simulation_frequency=10**7`` ran two million simulation steps per action, NaN durations never
truncated, and strings or NaN elsewhere were tracebacks deep in highway-env. A configuration
that passes gives finite observations and rewards. ``manual_control`` is refused: highway-env
then ignores the agent's action, so the executed reference would not be the one the monitor
checked. Pure Python, no highway-env import.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any

from sdab_verify.envs import highway_layout as hl
from sdab_verify.errors import SdabError

MAX_SIMULATION_FREQUENCY = 1000  # [Hz]: at most 1000 simulation steps per action
MAX_OBSERVED_VEHICLES = 100  # an observation of 505 entries
MAX_DENSITY = 150.0  # [vehicles / km / lane]: a car every 6.7 m, bumper to bumper at 5 m length
REWARD_KEYS = ("frontal", "velocity", "center", "right")


def _refuse(key: str, value: Any, what: str) -> SdabError:
    return SdabError(f"sdab/Highway-v0: {key} must be {what}, got {value!r}")


def number(
    config: dict,
    key: str,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    integer: bool = False,
    label: str | None = None,
) -> float:
    """``config[key]`` as a finite real (an integral one with ``integer``) in [low, high].

    :param label: the name in the error message (default ``key``)."""
    value = config[key]
    kind = Integral if integer else Real
    ok = isinstance(value, kind) and not isinstance(value, bool)
    if integer and not ok and isinstance(value, Real) and not isinstance(value, bool):
        ok = math.isfinite(value) and float(value).is_integer()  # 10.0 is 10
    if not ok or not (low <= float(value) <= high):  # NaN fails the comparison
        what = "a whole number" if integer else "a finite number"
        raise _refuse(label or key, value, f"{what} in [{low:g}, {high:g}]")
    return float(value)


def pair(config: dict, key: str, low: float = -math.inf, high: float = math.inf) -> tuple[float, float]:
    """``config[key]`` as two finite reals ``a <= b`` in [low, high]."""
    value = config[key]
    try:
        a, b = value
    except (TypeError, ValueError):
        raise _refuse(key, value, "a pair (low, high) of numbers") from None
    first, second = (number({key: v}, key, low, high, label=f"{key} (each end)") for v in (a, b))
    if first > second:
        raise _refuse(key, value, "a pair with low <= high")
    return first, second


def validate_config(config: dict) -> None:
    """Raise :class:`SdabError` on a configuration the environment cannot honour (module docstring).

    >>> from sdab_verify.envs.highway import SdabHighwayEnv
    >>> validate_config({**SdabHighwayEnv.default_config(), "observed_vehicles": 10**9})
    Traceback (most recent call last):
    ...
    sdab_verify.errors.SdabError: sdab/Highway-v0: observed_vehicles must be a whole number in [0, 100], got 1000000000
    """
    _validate_timing(config)
    _validate_traffic(config)
    _validate_ego(config)
    _validate_reward(config)
    if config.get("manual_control", False) is not False:
        raise _refuse("manual_control", config["manual_control"], "False (highway-env would ignore the agent's action)")
    if not isinstance(config["others_collide"], bool):
        raise _refuse("others_collide", config["others_collide"], "true or false")


def _validate_timing(config: dict) -> None:
    sim = number(config, "simulation_frequency", 1, MAX_SIMULATION_FREQUENCY, integer=True)
    policy = number(config, "policy_frequency", 1, MAX_SIMULATION_FREQUENCY, integer=True)
    if sim % policy:
        raise SdabError(
            f"sdab/Highway-v0: simulation_frequency ({sim:g}) must be a positive multiple of policy_frequency ({policy:g})"
        )
    number(config, "duration", 0.0, hl.ROAD_LENGTH / hl.MAX_SPEED)
    if not config["duration"] > 0:
        raise _refuse("duration", config["duration"], "positive")


def _validate_traffic(config: dict) -> None:
    low, high = pair(config, "traffic_window", -hl.ROAD_LENGTH, hl.ROAD_LENGTH)
    if not (low < -hl.PERCEPTION_RANGE and high > hl.PERCEPTION_RANGE):
        raise SdabError(
            f"sdab/Highway-v0: traffic_window {config['traffic_window']} must extend beyond the "
            f"perception range ±{hl.PERCEPTION_RANGE} m (vehicles are respawned at its edges)"
        )
    reach = -low + 100.0 + hl.MAX_SPEED * config["duration"] + high
    if reach > hl.ROAD_LENGTH:
        longest = (hl.ROAD_LENGTH - 100 - high + low) / hl.MAX_SPEED
        fix = f"use at most {longest:.0f} s" if longest > 0 else "the traffic window alone is longer than the road"
        raise SdabError(
            f"sdab/Highway-v0: duration {config['duration']} s could drive past the {hl.ROAD_LENGTH:.0f} m road; {fix}"
        )
    number(config, "vehicles_density", 0.0, MAX_DENSITY)
    number(config, "observed_vehicles", 0, MAX_OBSERVED_VEHICLES, integer=True)
    limit = number(config, "speed_limit", 0.0, hl.MAX_SPEED)
    spread = number(config, "speed_spread", 0.0, hl.MAX_SPEED)
    if not 0 < limit + spread <= hl.MAX_SPEED:
        raise SdabError(f"sdab/Highway-v0: speed_limit + speed_spread must be in (0, {hl.MAX_SPEED}] m/s")
    if limit - spread < 0:
        raise _refuse("speed_spread", spread, f"at most speed_limit ({limit:g}): target speeds are >= 0")
    number(config, "lane_keeper_fraction", 0.0, 1.0)
    number(config, "spawn_safe_gap", 0.0, hl.ROAD_LENGTH)


def _validate_ego(config: dict) -> None:
    pair(config, "ego_speed", 0.0, hl.MAX_SPEED)
    if config["ego_lane"] is not None:
        number(config, "ego_lane", 0, hl.LANES - 1, integer=True)


def _validate_reward(config: dict) -> None:
    number(config, "frontal_min_gap", 0.0, hl.ROAD_LENGTH)
    if not config["frontal_min_gap"] > 0:  # the frontal threshold divides by it at standstill
        raise _refuse("frontal_min_gap", config["frontal_min_gap"], "positive")
    number(config, "frontal_headway", 0.0, 1e3)
    pair(config, "right_free_range", -hl.ROAD_LENGTH, hl.ROAD_LENGTH)
    weights = config["reward_weights"]
    if not isinstance(weights, dict) or set(weights) != set(REWARD_KEYS):
        raise _refuse("reward_weights", weights, f"a mapping of {', '.join(REWARD_KEYS)} to weights")
    total = sum(number(weights, key, 0.0, 1e6, label=f"reward_weights[{key!r}]") for key in REWARD_KEYS)
    if not total > 0:
        raise _refuse("reward_weights", weights, "weights with a positive sum")
    number(config, "reward_offset", -1e6, 1e6)
    number(config, "collision_reward", -1e6, 1e6)
