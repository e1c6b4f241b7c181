"""sdab_verify.strategies: states at thresholds, adversarial action sources, environments, replayable policies."""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings

from sdab_verify import strategies as sst
from sdab_verify.errors import SdabError
from sdab_verify.fuzz.cases import MLP, RandomExtremes, TruncNormal
from sdab_verify.spec import load

PENDULUM = load("pendulum-stabilize")
LUNAR = load("lunar-stabilize")
FAST = settings(max_examples=60, deadline=None, database=None, suppress_health_check=list(HealthCheck))
FIND = settings(max_examples=2000, database=None, suppress_health_check=list(HealthCheck), phases=[Phase.generate])


def _find(strategy, condition):
    return find(strategy, condition, settings=FIND)


# -- observations ------------------------------------------------------------------------------
@FAST
@given(obs=sst.observations(PENDULUM, dtype=np.float32))
def test_observations_lie_in_the_declared_domain_in_the_requested_dtype(obs):
    assert obs.dtype == np.float32 and obs.shape == (3,)
    assert np.all(obs.astype(np.float64) >= PENDULUM.obs_low) and np.all(obs.astype(np.float64) <= PENDULUM.obs_high)


@FAST
@given(obs=sst.observations(PENDULUM, thresholds=False))
def test_observations_are_projected_onto_the_relation(obs):
    assert abs(obs[0] ** 2 + obs[1] ** 2 - 1) < 1e-12


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_observations_reach_a_threshold_and_one_ulp_either_side(dtype):
    t = np.dtype(dtype).type
    theta_t = t(0.3)  # pendulum-stabilize: UpwardLeft is sin θ < θ_T = 0.3
    for value in (theta_t, np.nextafter(theta_t, t(1)), np.nextafter(theta_t, t(0))):
        found = _find(sst.observations(PENDULUM, dtype=dtype), lambda o, v=value: o[1] == v)
        assert found[1] == value


def test_observations_reach_edges_and_signed_zero():
    assert _find(sst.observations(PENDULUM), lambda o: o[2] == 8.0)[2] == 8.0
    neg_zero = _find(sst.observations(PENDULUM), lambda o: o[2] == 0 and math.copysign(1, o[2]) < 0)
    assert math.copysign(1, neg_zero[2]) < 0


def test_observations_find_lunar_thresholds_exactly():
    # MainOn: v = -vy > v_T = 0.2, i.e. vy = -0.2 is the switch point
    found = _find(sst.observations(LUNAR), lambda o: o[3] == -0.2)
    assert found[3] == -0.2


# -- normalized actions and policies ---------------------------------------------------------------
@FAST
@given(a=sst.normalized_actions(LUNAR, valid_only=True))
def test_valid_actions_are_finite_and_normalized(a):
    assert a.shape == (2,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1)


def test_invalid_actions_include_nan_inf_and_one_ulp_outside():
    one_up = np.nextafter(np.float32(1), np.float32(2))
    strategy = sst.normalized_actions(PENDULUM)
    assert np.isnan(_find(strategy, lambda a: np.isnan(a[0]))[0])
    assert np.isinf(_find(strategy, lambda a: np.isinf(a[0]))[0])
    assert _find(strategy, lambda a: a[0] == one_up)[0] == one_up


def _obs_batch(n=3):
    rng = np.random.default_rng(0)
    return rng.uniform(PENDULUM.obs_low, PENDULUM.obs_high, (n, 3)).astype(np.float32)


@settings(max_examples=40, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(policy=sst.policies(PENDULUM))
def test_policies_replay_from_json(policy):
    obs = _obs_batch()
    policy.reset([1, 2, 3])
    first = [policy(obs, t) for t in range(3)]
    copy = sst.policy_from_json(json.loads(json.dumps(policy.to_json(), allow_nan=False)))
    copy.reset([1, 2, 3])
    again = [copy(obs, t) for t in range(3)]
    for a, b in zip(first, again):
        assert a.shape == (3, 1)
        np.testing.assert_array_equal(a, b)


@settings(max_examples=40, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(policy=sst.truncated_normal_policies(LUNAR))
def test_truncated_normal_samples_stay_in_the_unit_box_for_extreme_parameters(policy):
    policy.reset([0, 1])
    a = policy(np.zeros((2, 8), np.float32), 0)
    assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1)


def test_random_sources_keep_one_stream_per_env_seed():
    """A sub-env replays alone: its actions do not depend on the other sub-envs of the batch."""
    for policy in (
        RandomExtremes({"seed": 5, "act_dim": 2, "dtype": "float32", "valid_only": False}),
        TruncNormal({"mu": [0.0, 3.0], "sigma": [1.0, 0.1], "seed": 5, "dtype": "float32"}),
    ):
        policy.reset([10, 11, 12])
        batch = policy(np.zeros((3, 8)), 0)
        policy.reset([12])
        np.testing.assert_array_equal(policy(np.zeros((1, 8)), 0)[0], batch[2])


def test_mlp_heads_saturate_or_not():
    base = {
        "seed": 3,
        "widths": [8],
        "scale": 100.0,
        "activation": "tanh",
        "dtype": "float64",
        "act_dim": 1,
        "obs_low": list(PENDULUM.obs_low),
        "obs_high": list(PENDULUM.obs_high),
    }
    obs = _obs_batch(50)
    outputs = {}
    for head in ("tanh", "clip", "sin", "raw"):
        policy = MLP({**base, "head": head})
        policy.reset([0])
        outputs[head] = policy(obs, 0)
    assert all(np.all(np.abs(outputs[h]) <= 1) for h in ("tanh", "clip", "sin"))
    assert np.any(np.abs(outputs["clip"]) == 1)
    assert np.any(np.abs(outputs["raw"]) > 1)  # the wrapper must refuse these


def test_bad_policy_requests_say_what_to_do():
    with pytest.raises(SdabError, match="choose from"):
        sst.policies(PENDULUM, kinds=["bogus"])
    with pytest.raises(SdabError, match="needs agent"):
        sst.policies(PENDULUM, kinds=["agent"])
    with pytest.raises(SdabError, match="replayable kinds"):
        sst.policy_from_json({"kind": "callable"})
    with pytest.raises(SdabError, match="cannot use"):
        sst.as_policy(42)


# -- environments -------------------------------------------------------------------------------------
@FAST
@given(case=sst.environments(LUNAR))
def test_environment_parameters_stay_in_their_stated_ranges(case):
    ranges = sst.PARAMETER_RANGES["LunarLander-v3"]
    assert set(case.params) == set(ranges)
    for name, value in case.params.items():
        lo, hi, _ = ranges[name]
        assert lo <= value <= hi
    assert sst.EnvCase.from_json(json.loads(json.dumps(case.to_json()))) == case


def test_environments_shrink_to_defaults_and_the_native_reset():
    case = find(sst.environments(PENDULUM), lambda c: True, settings=settings(database=None))
    assert case.state is None and case.params == {"g": 10.0, "m": 1.0, "l": 1.0}


def test_pendulum_initial_states_come_from_threshold_weighted_observations():
    # θ with sin θ exactly at the float32 threshold 0.3 (cos θ > 0): atan2 of the drawn observation
    target = math.atan2(np.float32(0.3), np.float32(math.sqrt(1 - 0.09)))
    case = _find(sst.environments(PENDULUM), lambda c: c.state is not None and abs(c.state["theta"] - target) < 1e-6)
    assert abs(math.sin(case.state["theta"]) - 0.3) < 1e-6


@settings(max_examples=15, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(case=sst.rollouts(PENDULUM, "hyp", horizon=20, anchor_fallback="clip"))
def test_rollout_cases_round_trip_through_json(case):
    data = json.loads(json.dumps(case.to_json(), allow_nan=False))
    again = sst.RolloutCase.from_json(data)
    assert again.to_json() == data and data["spec"] == "pendulum-stabilize"


def test_agent_acting_in_raw_units_is_refused(tmp_path):
    path = "reports/agents/pendulum/pendulum-stabilize/sac_none_seed0.zip"
    import os

    if not os.path.exists(path):
        pytest.skip(f"{path} (an unconstrained baseline agent) is not trained in this checkout")
    policy = sst.policy_from_json({"kind": "agent", "path": path})
    with pytest.raises(SdabError, match="raw action units"):
        policy.reset([0])


def test_spec_ref_of_a_spec_loaded_by_path_keeps_its_attribute_name(tmp_path, monkeypatch):
    """A spec object loaded from ``file.py:MINE`` is referred to (for worker processes, replays) as that."""
    from sdab_verify.fuzz.cases import spec_ref
    from sdab_verify.spec import load

    path = tmp_path / "two.py"
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\nx = sp.Symbol('x', real=True)\n"
        "def make(name, hi):\n"
        "    return Spec(name=name, env_id='Pendulum-v1', obs=[x], obs_low=[-1], obs_high=[1],\n"
        "                act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-1)], upper=[sp.Integer(hi)])\n"
        "SPEC = make('first', 1)\nMINE = make('mine', 2)\n"
    )
    spec = load(f"{path}:MINE")
    monkeypatch.chdir(tmp_path.parent)  # the reference works from any directory
    again = load(spec_ref(spec))
    assert again.name == "mine" and again.upper == spec.upper
    assert spec_ref(load("pendulum-stabilize")) == "pendulum-stabilize"


def test_two_specs_of_one_file_and_name_get_their_own_thresholds(tmp_path):
    """Was: the states' thresholds were cached by (name, source hash, path), so the second spec of a
    file, under the same name, was fuzzed at the first one's switching points -- never at its own."""
    path = tmp_path / "twins.py"
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\nx = sp.Symbol('x', real=True)\n"
        "def make(t):\n"
        "    return Spec(name='twins', env_id='Toy-v0', obs=[x], obs_low=[-1], obs_high=[1], act_low=[-3],\n"
        "                act_high=[3], lower=[sp.Piecewise((0, x > t), (-1, True))], upper=[sp.Integer(1)])\n"
        "SPEC = make(sp.Rational(1, 2))\nOTHER = make(sp.Rational(-7, 10))\n"
    )
    first, second = load(f"{path}:SPEC"), load(f"{path}:OTHER")
    _find(sst.observations(first, dtype=np.float64), lambda o: o[0] == 0.5)
    found = _find(sst.observations(second, dtype=np.float64), lambda o: o[0] == -0.7)
    assert found[0] == -0.7


def test_an_agent_file_replaced_at_the_same_path_is_loaded_again(tmp_path):
    """Was stale: agents were cached by path for the process, so a test session that saved a new
    agent over an old file (same name, other bytes) fuzzed the old one under the new one's name."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    from sdab_verify.fuzz.cases import AgentPolicy

    path = tmp_path / "agent.zip"
    env = gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)  # acts in normalized ã
    obs = np.zeros((1, 3), np.float32)
    actions = []
    for bias in (0.0, 3.0):  # tanh(0) = 0, then tanh(3) = 0.995
        model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [2]}, buffer_size=10, device="cpu", seed=0)
        with torch.no_grad():
            for layer in (model.policy.actor.latent_pi[0], model.policy.actor.mu):
                layer.weight.zero_()
                layer.bias.zero_()
            model.policy.actor.mu.bias.fill_(bias)
        model.save(path)
        policy = AgentPolicy({"path": str(path)})
        policy.reset([0])
        actions.append(float(policy(obs, 0)[0, 0]))
    assert actions[0] == pytest.approx(0.0, abs=1e-6) and actions[1] == pytest.approx(np.tanh(3.0), rel=1e-5)
