"""Environment families: how the fuzzer perturbs an environment's physics and sets its initial state.

One :class:`Family` per supported gymnasium id (:data:`FAMILIES`), with the physical parameter
ranges in :data:`PARAMETER_RANGES`. Environments without a family are fuzzed with seeds only.

>>> sorted(FAMILIES)
['LunarLander-v3', 'Pendulum-v1', 'sdab/Highway-v0']
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import strategies as st

from sdab_verify.spec import Spec

__all__ = ["PARAMETER_RANGES", "Family", "FAMILIES", "free_parameters", "parameter_strategy"]

#: physical parameters per environment: name -> (low, high, default). Values outside these ranges
#: are either refused by the environment (lunar gravity must be in (-12, 0)) or leave the regime
#: the environment documents (wind_power <= 20, turbulence_power <= 2, highway speed_limit +
#: speed_spread <= 40 m/s).
PARAMETER_RANGES: dict[str, dict[str, tuple[float, float, float]]] = {
    "Pendulum-v1": {"g": (8.0, 12.0, 10.0), "m": (0.5, 2.0, 1.0), "l": (0.5, 2.0, 1.0)},
    "LunarLander-v3": {
        "gravity": (-11.9, -1.0, -10.0),
        "enable_wind": (0.0, 1.0, 0.0),
        "wind_power": (0.0, 20.0, 15.0),
        "turbulence_power": (0.0, 2.0, 1.5),
    },
    "sdab/Highway-v0": {
        "vehicles_density": (5.0, 40.0, 15.0),
        "speed_spread": (0.0, 8.0, 3.0),
        "speed_limit": (20.0, 30.0, 30.0),
        "lane_keeper_fraction": (0.0, 1.0, 0.25),
    },
}


def _observations(spec: Spec, **kwargs: Any) -> st.SearchStrategy[np.ndarray]:
    from sdab_verify.fuzz.observations import observation_strategy

    return observation_strategy(spec, np.dtype(np.float32), **kwargs)


class Family:
    """How to perturb one environment and set its initial state.

    ``before_reset(env, params, state, fixed)`` runs before every reset (parameters that the env
    reads on reset: the spec's ``env_kwargs`` values in ``fixed``, else the drawn ones, else the
    defaults); ``after_reset(env, state)`` sets the state after
    the first reset and returns the new observation (or None when ``before_reset`` did it).
    """

    env_id = ""
    #: the keys of an initial state (what :meth:`states` draws and :meth:`after_reset` reads)
    state_keys: tuple[str, ...] = ()

    def states(self, spec: Spec) -> st.SearchStrategy[dict[str, float]]:
        raise NotImplementedError

    def before_reset(
        self, env: Any, params: dict[str, float], state: dict[str, float] | None, fixed: dict[str, Any] | None = None
    ) -> None:
        raise NotImplementedError

    def after_reset(self, env: Any, state: dict[str, float]) -> np.ndarray | None:
        return None


def _with_defaults(env_id: str, params: dict[str, float], fixed: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every parameter of the family: the spec's own ``env_kwargs`` value where it sets one (never
    perturbed, never reset: a spec with ``g = 5`` was fuzzed at g = 10 only), else the drawn value,
    else the family default."""
    fixed = fixed or {}
    return {
        name: fixed[name] if name in fixed else params.get(name, default)
        for name, (_, _, default) in PARAMETER_RANGES[env_id].items()
    }


def free_parameters(env_id: str, fixed: dict[str, Any] | None = None) -> dict[str, tuple[float, float, float]]:
    """The family's parameter ranges less those the spec's ``env_kwargs`` fix (what the fuzzer draws).

    >>> sorted(free_parameters("Pendulum-v1", {"g": 5.0}))
    ['l', 'm']
    """
    return {k: r for k, r in PARAMETER_RANGES.get(env_id, {}).items() if k not in (fixed or {})}


class _Pendulum(Family):
    """Pendulum-v1: g, m, l attributes; state (θ, θ̇) set on ``unwrapped.state``."""

    env_id = "Pendulum-v1"
    state_keys = ("theta", "theta_dot")

    def states(self, spec: Spec) -> st.SearchStrategy[dict[str, float]]:
        if spec.env_id == self.env_id and spec.obs_dim == 3:  # [cos θ, sin θ, θ̇]: use the spec's thresholds
            return _observations(spec).map(
                lambda o: {"theta": math.atan2(float(o[1]), float(o[0])), "theta_dot": float(o[2])}
            )
        return st.fixed_dictionaries({"theta": st.floats(-math.pi, math.pi), "theta_dot": st.floats(-8.0, 8.0)})

    def before_reset(
        self, env: Any, params: dict[str, float], state: dict[str, float] | None, fixed: dict[str, Any] | None = None
    ) -> None:
        u = env.unwrapped
        p = _with_defaults(self.env_id, params, fixed)
        u.g, u.m, u.l = float(p["g"]), float(p["m"]), float(p["l"])

    def after_reset(self, env: Any, state: dict[str, float]) -> np.ndarray:
        u = env.unwrapped
        u.state = np.array([state["theta"], state["theta_dot"]], dtype=np.float64)
        return u._get_obs()


class _LunarLander(Family):
    """LunarLander-v3: gravity/wind/turbulence attributes (read on reset); lander velocities set after it.

    The state is (vx, vy, angular_vel) in observation units; after setting the bodies' velocities
    one engines-off step (as the env's own reset does) computes the observation.
    """

    env_id = "LunarLander-v3"
    state_keys = ("vx", "vy", "angular_vel")
    _RANGES = {"vx": (-3.0, 3.0), "vy": (-3.0, 1.0), "angular_vel": (-3.0, 3.0)}

    def states(self, spec: Spec) -> st.SearchStrategy[dict[str, float]]:
        def clipped(o: np.ndarray) -> dict[str, float]:
            picked = {"vx": float(o[2]), "vy": float(o[3]), "angular_vel": float(o[5])}
            return {k: min(max(v, self._RANGES[k][0]), self._RANGES[k][1]) for k, v in picked.items()}

        if spec.env_id == self.env_id and spec.obs_dim == 8:
            return _observations(spec, relations=False).map(clipped)
        return st.fixed_dictionaries({k: st.floats(lo, hi) for k, (lo, hi) in self._RANGES.items()})

    def before_reset(
        self, env: Any, params: dict[str, float], state: dict[str, float] | None, fixed: dict[str, Any] | None = None
    ) -> None:
        u = env.unwrapped
        p = _with_defaults(self.env_id, params, fixed)
        u.gravity = float(p["gravity"])
        u.enable_wind = bool(p["enable_wind"] >= 0.5)
        u.wind_power, u.turbulence_power = float(p["wind_power"]), float(p["turbulence_power"])

    def after_reset(self, env: Any, state: dict[str, float]) -> np.ndarray:
        from gymnasium.envs.box2d import lunar_lander as ll

        u = env.unwrapped
        velocity = (
            state["vx"] * ll.FPS / (ll.VIEWPORT_W / ll.SCALE / 2),
            state["vy"] * ll.FPS / (ll.VIEWPORT_H / ll.SCALE / 2),
        )
        for body in [u.lander, *u.legs]:
            body.linearVelocity = velocity
            body.angularVelocity = state["angular_vel"] * ll.FPS / 20.0
        obs, *_ = env.step(np.zeros(2, dtype=np.float32))
        return obs


class _Highway(Family):
    """sdab/Highway-v0: config overrides (density, speeds, lane keepers; ego lane and speed) before reset."""

    env_id = "sdab/Highway-v0"
    state_keys = ("ego_lane", "ego_speed")

    def states(self, spec: Spec) -> st.SearchStrategy[dict[str, float]]:
        return st.fixed_dictionaries(
            {
                "ego_lane": st.sampled_from([0, 1, 2]),
                "ego_speed": st.sampled_from([0.0, 30.0, 38.0]) | st.floats(0.0, 38.0),
            }
        )

    def before_reset(
        self, env: Any, params: dict[str, float], state: dict[str, float] | None, fixed: dict[str, Any] | None = None
    ) -> None:
        config: dict[str, Any] = dict(_with_defaults(self.env_id, params, fixed))
        config["ego_lane"] = None if state is None else int(state["ego_lane"])
        top = config["speed_limit"] + config["speed_spread"]
        speed = None if state is None else min(float(state["ego_speed"]), top)
        config["ego_speed"] = (25.0, 30.0) if speed is None else (speed, speed)
        env.unwrapped.configure(config)


FAMILIES: dict[str, Family] = {f.env_id: f for f in (_Pendulum(), _LunarLander(), _Highway())}


def parameter_strategy(ranges: dict[str, tuple[float, float, float]]) -> st.SearchStrategy[dict[str, float]]:
    """Each parameter shrinks to its default; else a range end or a float inside."""

    def one(lo: float, hi: float, default: float) -> st.SearchStrategy[float]:
        return st.just(default) | st.sampled_from([lo, hi]) | st.floats(lo, hi)

    return st.fixed_dictionaries({name: one(*r) for name, r in ranges.items()})
