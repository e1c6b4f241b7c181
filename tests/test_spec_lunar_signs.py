"""The sign conventions the shipped specs rely on, measured in the real gymnasium environments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sdab_verify.spec import load


def _lunar_change(lateral: float, main: float = -1.0, steps: int = 10, seeds=range(5)) -> np.ndarray:
    """Mean change of (vy, angle, angular_vel) over ``steps`` steps with a constant action."""
    env = gym.make("LunarLander-v3", continuous=True)
    deltas = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        start = obs.copy()
        for _ in range(steps):
            obs, *_ = env.step(np.array([main, lateral], dtype=np.float32))
        deltas.append(obs[[3, 4, 5]] - start[[3, 4, 5]])
    env.close()
    return np.mean(deltas, axis=0)


def test_lunar_side_engine_above_half_turns_a_positive_angle_back():
    """TiltLeft (angle > θ_T) forces a_2 >= 0.5 + ε: that action must decrease angle and angular_vel."""
    push = _lunar_change(1.0) - _lunar_change(0.0)
    pull = _lunar_change(-1.0) - _lunar_change(0.0)
    assert push[1] < -0.05 and push[2] < -0.2  # lateral +1: angle and angular velocity fall
    assert pull[1] > 0.05 and pull[2] > 0.2  # lateral -1: they rise
    spec = load("lunar-stabilize")
    obs = np.zeros(8)
    obs[4] = 0.5  # tilted to positive angle, not turning back
    assert spec.bounds(obs)[0][1] > 0.5  # ... so a_2 is forced above 0.5


def test_lunar_main_engine_reduces_downward_velocity():
    """v = -vy: firing the main engine makes vy grow (less downward), so v > v_T forces it on."""
    on, off = _lunar_change(0.0, main=1.0), _lunar_change(0.0, main=-1.0)
    assert on[0] > 0.1 and off[0] < -0.1
    spec = load("lunar-stabilize")
    obs = np.zeros(8)
    obs[3] = -0.5  # vy = -0.5: falling
    assert spec.bounds(obs)[0][0] > 0  # main engine forced on (a_1 >= ε > 0)


def test_lunar_declared_domain_is_the_observation_space():
    env = gym.make("LunarLander-v3", continuous=True)
    spec = load("lunar-stabilize")
    np.testing.assert_array_equal(spec.obs_low, env.observation_space.low.astype(np.float64))
    np.testing.assert_array_equal(spec.obs_high, env.observation_space.high.astype(np.float64))
    np.testing.assert_array_equal(spec.act_low, env.action_space.low.astype(np.float64))
    env.close()


@pytest.mark.parametrize("sin_theta", [0.1, -0.1])
def test_pendulum_gravity_pushes_along_sin_theta_and_the_bound_opposes_it(sin_theta):
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    theta = float(np.arcsin(sin_theta))
    env.unwrapped.state = np.array([theta, 0.0])
    obs, *_ = env.step(np.array([0.0], dtype=np.float32))
    assert np.sign(obs[2]) == np.sign(sin_theta)  # falls further in the direction of sin θ
    spec = load("pendulum-stabilize")
    np.testing.assert_array_equal(spec.obs_low, env.observation_space.low.astype(np.float64))
    lo, hi = spec.bounds(np.array([np.cos(theta), sin_theta, 0.0]))
    if sin_theta > 0:
        assert hi[0] < 0  # UpwardLeft ∧ Slow: negative torque only
    else:
        assert lo[0] > 0  # UpwardRight ∧ Slow: positive torque only
    env.close()
