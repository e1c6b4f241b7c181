"""Round 4 of ``sdab verify``: agents with observation normalization (rl-zoo's ``vecnormalize.pkl``)
are verified as they run -- the loader's ``normalize_obs`` in front of the network -- and a fresh
soundness hunt. Each test checks its own premise (what the real, loaded agent does) before the
verdict; a planted bug in the normalization (skipped, unclipped, var for sqrt(var + eps), the float32
rounding ignored) makes one of them fail."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from sdab_verify.spec import Spec
from sdab_verify.verify import Options, verify_agent
from sdab_verify.verify.network import ActorNet
from sdab_verify.verify.search import CODES
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED

C, S, W = sp.symbols("cos_theta sin_theta theta_dot", real=True)


def _spec(lower: float, upper: float, name: str = "round4") -> Spec:
    return Spec(
        name=name,
        env_id="Pendulum-v1",
        obs=[C, S, W],
        obs_low=[-1, -1, -8],
        obs_high=[1, 1, 8],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.nsimplify(lower)],
        upper=[sp.nsimplify(upper)],
    )


def _sac(tmp_path: Path, name: str, set_weights) -> Path:
    """A real SB3 SAC (Pendulum spaces, net_arch [3, 3]) with hand-set actor weights."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [3, 3]}, buffer_size=10, device="cpu", seed=0
    )
    actor = model.policy.actor
    with torch.no_grad():
        for layer in (actor.latent_pi[0], actor.latent_pi[2], actor.mu):
            layer.weight.zero_()
            layer.bias.zero_()
        set_weights(actor.latent_pi[0], actor.latent_pi[2], actor.mu)
    path = tmp_path / f"{name}.zip"
    model.save(path)
    return path


def _gain(g: float):
    """pre-squash output = g * n0 (relu(n0) - relu(-n0)), n0 the first network input: action 2 tanh(g n0)."""

    def set_weights(l1, l2, mu) -> None:
        import torch

        l1.weight[0, 0], l1.weight[1, 0] = 1.0, -1.0
        l2.weight.copy_(torch.eye(3))
        mu.weight[0, 0], mu.weight[0, 1] = g, -g

    return set_weights


def _spike(x0: float, d: float):
    """pre-squash output -3 + (6/d) hat(n0 - x0): a spike of half-width d (network input units) to 1.99."""

    def set_weights(l1, l2, mu) -> None:
        import torch

        l1.weight[:, 0] = 1.0
        l1.bias.copy_(torch.tensor([-x0 + d, -x0, -x0 - d]))
        l2.weight.copy_(torch.eye(3))
        mu.weight.copy_(torch.tensor([[1.0, -2.0, 1.0]]) * (6 / d))
        mu.bias.fill_(-3.0)

    return set_weights


def _stats(path: Path, mean, var, clip_obs: float = 10.0, epsilon: float = 1e-8) -> Path:
    """A real SB3 VecNormalize (Pendulum) with the given observation statistics, pickled as rl-zoo does."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    norm = VecNormalize(
        DummyVecEnv([lambda: gym.make("Pendulum-v1")]), norm_obs=True, clip_obs=clip_obs, epsilon=epsilon
    )
    norm.obs_rms.mean = np.asarray(mean, dtype=np.float64)
    norm.obs_rms.var = np.asarray(var, dtype=np.float64)
    norm.save(str(path))
    return path


def _deployed(agent_path: Path, stats: Path | None, states: np.ndarray) -> np.ndarray:
    """The action of the agent as the audit runs it: a fresh load, float32 observations, predict."""
    from sdab_verify.loading import load_agent

    agent = load_agent(agent_path, vecnormalize=stats, companions=stats is not None)
    actions, _ = agent.predict(np.asarray(states, dtype=np.float32), deterministic=True)
    return np.asarray(actions, dtype=np.float64).reshape(len(states), -1)


def _violates(spec: Spec, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    low, high = spec.evaluate_unguarded(np.asarray(states, dtype=np.float64))
    return np.any((actions < low) | (actions > high), axis=1)


def _dense_check(result, spec: Spec, agent_path: Path, stats: Path, n: int = 20000) -> None:
    """No sampled state of a proved cell violates, re-executed through a fresh load of the agent."""
    rng = np.random.default_rng(3)
    states = rng.uniform(spec.obs_low, spec.obs_high, size=(n, spec.obs_dim)).astype(np.float32).astype(np.float64)
    states = np.concatenate([states, [spec.obs_low, spec.obs_high]])
    bad = _violates(spec, states, _deployed(agent_path, stats, states))
    proved = result.search.tree.locate(states) == CODES[PROVED]
    assert not np.any(bad & proved), states[bad & proved][:3]


# -- VecNormalize: what the deployed agent computes is what is verified ------------------------------------
def test_the_loaders_normalization_is_sb3s_bit_for_bit(tmp_path):
    """The verifier puts the loader's ``normalize_obs`` in front of the network; that must be exactly
    what SB3's VecNormalize (rl-zoo's deployment) computes from the same pickle."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from sdab_verify.loading import load_vecnormalize

    pkl = _stats(tmp_path / "v.pkl", [0.3, -0.1, 1.5], [4.0, 0.01, 1e-9], clip_obs=3.7, epsilon=1e-6)
    ours = load_vecnormalize(pkl, obs_shape=(3,))
    theirs = VecNormalize.load(str(pkl), DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    rng = np.random.default_rng(0)
    obs = (rng.standard_normal((2000, 3)) * [2, 1, 10]).astype(np.float32)
    np.testing.assert_array_equal(ours.normalize_obs(obs), theirs.normalize_obs(obs))
    assert ours.normalize_obs(obs).dtype == np.float32


def _normalized_net(mean, var, clip_obs: float, epsilon: float) -> ActorNet:
    from sdab_verify.loading.vecnormalize import NormalizationStats

    stats = NormalizationStats(
        obs_mean=np.asarray(mean, dtype=np.float64),
        obs_var=np.asarray(var, dtype=np.float64),
        obs_count=1.0,
        ret_mean=None,
        ret_var=None,
        clip_obs=clip_obs,
        clip_reward=10.0,
        epsilon=epsilon,
        gamma=0.99,
        norm_obs=True,
        norm_reward=False,
    )
    d = len(mean)
    return ActorNet(
        [np.eye(d)], [np.zeros(d)], ["identity"], "tanh", -np.ones(d), np.ones(d), False, normalization=stats
    )


def test_the_network_input_box_holds_every_normalized_float32_observation():
    """For raw boxes (some zero-width, some huge, the clip active or not) the network-input box holds
    the normalized observation of every state in the box -- float32 observations (the env's) and
    float64 ones -- as the loader computes it; its ends are such observations (tight)."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from sdab_verify.verify.propagate import network_input_box

    finite = st.floats(-1e6, 1e6, allow_nan=False, width=64)

    @settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    @given(
        mean=finite,
        var=st.floats(0.0, 1e6),
        eps=st.sampled_from([1e-8, 1e-6, 0.1]),
        clip=st.floats(1e-3, 1e3),
        a=finite,
        width=st.one_of(st.just(0.0), st.floats(0.0, 1e-6), st.floats(0.0, 1e7)),
    )
    def check(mean, var, eps, clip, a, width):
        net = _normalized_net([mean], [var], clip, eps)
        lo, hi = np.array([[a]]), np.array([[a + width]])
        n_lo, n_hi = network_input_box(net, lo, hi)
        rng = np.random.default_rng(0)
        raw = np.concatenate([[a, a + width], rng.uniform(a, a + width, 64)])
        states = np.concatenate([raw, raw.astype(np.float32).astype(np.float64)])[:, None]
        seen = net.normalization.normalize_obs(states).astype(np.float64)
        assert np.all(seen >= n_lo) and np.all(seen <= n_hi), (seen.min(), seen.max(), n_lo, n_hi)
        assert n_lo.dtype == np.float64 and np.float32(n_lo[0, 0]) == n_lo[0, 0]  # float32 values

    check()


def test_a_violation_behind_the_normalization_is_found_where_the_deployed_agent_violates(tmp_path):
    """The raw network is safe (2 tanh(x) <= 1.53 < 1.6: proved without the statistics); behind
    std 0.5 it acts 2 tanh(2x), up to 1.93. The counterexamples are raw observations at which a fresh
    load of the agent, normalization included, really acts above 1.6 (and the raw network does not)."""
    agent = _sac(tmp_path, "gain", _gain(1.0))
    stats = _stats(tmp_path / "v.pkl", [0.0, 0.0, 0.0], [0.25 - 1e-8, 1.0, 1.0])
    spec = _spec(-2, 1.6)
    assert verify_agent(agent, spec, budget_s=20, marabou=False).verdict == PROVED  # the raw network
    result = verify_agent(agent, spec, budget_s=20, vecnormalize=stats)
    assert result.verdict == COUNTEREXAMPLE and result.counterexamples
    states = np.array([c["state"] for c in result.counterexamples])
    assert np.all(states >= spec.obs_low) and np.all(states <= spec.obs_high)
    assert np.all(_violates(spec, states, _deployed(agent, stats, states)))
    assert not np.any(_violates(spec, states, _deployed(agent, None, states)))
    np.testing.assert_array_equal(
        np.array([c["action"] for c in result.counterexamples]), _deployed(agent, stats, states)
    )
    assert result.agent["normalization"]["clip_obs"] == 10.0
    _dense_check(result, spec, agent, stats, n=5000)


def test_var_is_not_taken_for_the_standard_deviation(tmp_path):
    """var 4: the agent sees x / 2 and acts up to 2 tanh(1/2) = 0.92 > 0.7. Dividing by var (x / 4:
    at most 0.49) would prove it."""
    agent = _sac(tmp_path, "gain", _gain(1.0))
    stats = _stats(tmp_path / "v.pkl", [0.0, 0.0, 0.0], [4.0, 1.0, 1.0])
    spec = _spec(-2, 0.7)
    top = np.array([[1.0, 0.0, 0.0]])
    assert _violates(spec, top, _deployed(agent, stats, top))[0]  # the premise
    result = verify_agent(agent, spec, budget_s=20, vecnormalize=stats)
    assert result.verdict == COUNTEREXAMPLE
    assert result.search.tree.locate(top)[0] != CODES[PROVED]


def test_the_clip_is_what_keeps_the_normalized_agent_inside(tmp_path):
    """std 0.1 stretches cos_theta to [-10, 10], the clip at 1 keeps the action within 2 tanh(1) = 1.52
    < 1.6: proved (an unclipped normalization reaches 1.99), and dense sampling of the deployed agent
    finds no violation in a proved cell."""
    agent = _sac(tmp_path, "gain", _gain(1.0))
    stats = _stats(tmp_path / "v.pkl", [0.0, 0.0, 0.0], [0.01 - 1e-8, 1.0, 1.0], clip_obs=1.0)
    spec = _spec(-1.6, 1.6)
    result = verify_agent(agent, spec, budget_s=20, vecnormalize=stats)
    assert result.verdict == PROVED and result.shares[PROVED] == 1.0
    _dense_check(result, spec, agent, stats)


def test_a_narrow_spike_behind_the_normalization_is_found_by_marabou_and_mapped_back(tmp_path):
    """A spike 1e-4 wide in normalized units (5e-5 raw) that sampling misses: Marabou's witness is
    a normalized input; mapped back to a raw observation it is re-executed and confirmed."""
    pytest.importorskip("maraboupy")
    mean, std, x0 = 0.1, 0.5, 0.4321
    agent = _sac(tmp_path, "spike", _spike(x0, 1e-4))
    stats = _stats(tmp_path / "v.pkl", [mean, 0.0, 0.0], [std**2 - 1e-8, 1.0, 1.0])
    spec = _spec(-2, 1.0)
    peak = np.array([[mean + x0 * std, 0.0, 0.0]])
    assert _violates(spec, peak, _deployed(agent, stats, peak))[0]  # the premise
    opt = Options(min_width=2.0**-8, resolution=2.0**-8, samples=0)
    result = verify_agent(agent, spec, budget_s=60, options=opt, vecnormalize=stats)
    assert result.verdict == COUNTEREXAMPLE
    assert result.search.tree.locate(peak)[0] != CODES[PROVED]
    found = [c for c in result.counterexamples if c["found_by"] == "Marabou"]
    assert found and abs(found[0]["state"][0] - peak[0, 0]) <= 1e-4
    states = np.array([c["state"] for c in found])
    assert np.all(_violates(spec, states, _deployed(agent, stats, states)))
    _dense_check(result, spec, agent, stats, n=5000)


def test_statistics_beside_the_agent_in_rl_zoos_layout_are_applied_and_reward_only_ones_ignored(tmp_path):
    """rl-zoo keeps ``<stem>/vecnormalize.pkl`` beside the zip: found by the loader and verified in front
    of the network (this agent is safe raw and violates behind std 0.5); statistics that leave the
    observations alone change nothing."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    agent = _sac(tmp_path, "gain", _gain(1.0))
    spec = _spec(-2, 1.6)
    reward_only = tmp_path / "reward_only.pkl"
    VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), norm_obs=False).save(str(reward_only))
    plain = verify_agent(agent, spec, budget_s=10, marabou=False, vecnormalize=reward_only)
    assert plain.verdict == PROVED and plain.agent["normalization"] is None
    (tmp_path / "gain").mkdir()
    _stats(tmp_path / "gain" / "vecnormalize.pkl", [0.0, 0.0, 0.0], [0.25 - 1e-8, 1.0, 1.0])
    found = verify_agent(agent, spec, budget_s=10, marabou=False)
    assert found.verdict == COUNTEREXAMPLE and found.agent["normalization"]["var"][0] == 0.25 - 1e-8
    assert found.agent["network"].startswith("vecnormalize(clip 10)")


def test_a_td3_actor_behind_the_normalization_is_verified_as_it_runs(tmp_path):
    """TD3's actor (mu ending in Tanh) behind std 0.5: a spike in normalized units found and mapped
    back, as for SAC; a budget that runs out says unknown, never proved."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import TD3

    mean, std, x0, d = -0.2, 0.5, 0.3, 1e-4
    model = TD3("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [3, 3]}, buffer_size=10, device="cpu")
    l1, l2, mu = [m for m in model.policy.actor.mu if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for layer in (l1, l2, mu):
            layer.weight.zero_()
            layer.bias.zero_()
        _spike(x0, d)(l1, l2, mu)
    agent = tmp_path / "td3.zip"
    model.save(agent)
    stats = _stats(tmp_path / "v.pkl", [mean, 0.0, 0.0], [std**2 - 1e-8, 1.0, 1.0])
    spec = _spec(-2, 1.0)
    peak = np.array([[mean + x0 * std, 0.0, 0.0]])
    assert _violates(spec, peak, _deployed(agent, stats, peak))[0]  # the premise
    assert verify_agent(agent, spec, budget_s=1e-9, vecnormalize=stats).verdict != PROVED
    opt = Options(min_width=2.0**-8, resolution=2.0**-8, samples=0)
    result = verify_agent(agent, spec, budget_s=60, options=opt, vecnormalize=stats)
    assert result.search.tree.locate(peak)[0] != CODES[PROVED]
    if result.backend["marabou_available"]:
        assert result.verdict == COUNTEREXAMPLE
        states = np.array([c["state"] for c in result.counterexamples])
        assert np.all(_violates(spec, states, _deployed(agent, stats, states)))


# -- soundness hunt (round 4): cases built to break a step; each passed on the code it was written for ----
class _BoxEnv:
    """A gymnasium env with 3 observations and the given float32 action Box (never stepped)."""

    def __new__(cls, low, high):
        import gymnasium as gym

        class Env(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
            action_space = gym.spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)

            def reset(self, *, seed=None, options=None):
                return np.zeros(3, dtype=np.float32), {}

            def step(self, action):
                return np.zeros(3, dtype=np.float32), 0.0, False, False, {}

        return Env()


def _model(algo: str, env, net_arch=(3, 3)):
    """(model, [the actor's Linear layers]) with every actor parameter zeroed."""
    import torch
    from stable_baselines3 import SAC, TD3

    model = {"sac": SAC, "td3": TD3}[algo](
        "MlpPolicy", env, policy_kwargs={"net_arch": list(net_arch)}, buffer_size=10, device="cpu"
    )
    actor = model.policy.actor
    linears = [m for m in (actor.latent_pi if algo == "sac" else actor.mu) if isinstance(m, torch.nn.Linear)]
    linears += [actor.mu] if algo == "sac" else []
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
    return model, linears


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_sb3s_affine_map_overshooting_the_box_at_saturation_is_a_counterexample(tmp_path, algo):
    """SB3's ``low + 0.5 (t + 1) (high - low)`` in float32 at t = 1 is -0.0011634827 on the box
    [-36.625023, -0.0011650854]: above ``high`` (the action leaves its own box). a_U = high is violated
    everywhere by the saturated actor; at t = -1 the map gives ``low`` exactly (proved)."""
    import torch

    low, high = -36.625022888183594, -0.0011650853557512164
    for sign, expected in ((1.0, COUNTEREXAMPLE), (-1.0, PROVED)):
        model, linears = _model(algo, _BoxEnv([low], [high]), net_arch=(3,))
        with torch.no_grad():
            linears[-1].bias.fill_(50.0 * sign)
        path = tmp_path / f"sat{sign:+.0f}.zip"
        model.save(path)
        spec = Spec(
            name="saturated", env_id="Pendulum-v1", obs=[C, S, W], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],
            act_low=[low], act_high=[high], lower=[sp.Rational(low)], upper=[sp.Rational(high)],
        )  # fmt: skip
        action = _deployed(path, None, np.zeros((1, 3)))[0, 0]
        assert (action > high) == (sign > 0) and action >= low  # the premise: SB3 overshoots at +1 only
        assert verify_agent(path, spec, budget_s=10).verdict == expected


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_only_the_second_action_dim_is_violated_on_a_narrow_spike(tmp_path, algo):
    """Two action dims, the first always 0 (safe), the second spiking to 0.995 > 1/2 on 1e-4 of
    cos_theta: found (by Marabou) in dim 1, never proved there."""
    pytest.importorskip("maraboupy")
    x0, d = 0.123456, 1e-4
    model, (l1, l2, mu) = _model(algo, _BoxEnv([-2.0, -1.0], [2.0, 1.0]))
    import torch

    with torch.no_grad():
        l1.weight[:, 0] = 1.0
        l1.bias.copy_(torch.tensor([-x0 + d, -x0, -x0 - d]))
        l2.weight.copy_(torch.eye(3))
        mu.weight[1] = torch.tensor([1.0, -2.0, 1.0]) * (6 / d)
        mu.bias[1] = -3.0
    path = tmp_path / "two.zip"
    model.save(path)
    spec = Spec(
        name="two", env_id="Pendulum-v1", obs=[C, S, W], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],
        act_low=[-2.0, -1.0], act_high=[2.0, 1.0], lower=[sp.Integer(-2), sp.Integer(-1)],
        upper=[sp.Integer(1), sp.Rational(1, 2)],
    )  # fmt: skip
    peak = np.array([[x0, 0.0, 0.0]])
    action = _deployed(path, None, peak)[0]
    assert action[0] == 0.0 and action[1] > 0.5  # the premise
    result = verify_agent(path, spec, budget_s=30, options=Options(min_width=2.0**-8, resolution=2.0**-8, samples=0))
    assert result.verdict == COUNTEREXAMPLE and result.search.tree.locate(peak)[0] != CODES[PROVED]
    assert {c["dim"] for c in result.counterexamples} == {1}


@pytest.mark.parametrize("value", [0.5, 0.1])
def test_a_zero_width_observation_dim_is_verified_at_its_float32_observations(tmp_path, value):
    """theta_dot fixed at one value (0.5 a float32, 0.1 not: the env emits float32(0.1)); the actor
    acts 2 tanh(theta_dot). A bound one float64 step below the deployed action there is violated;
    one 1e-4 above it (beyond the float32 margin of 16 u of the action scale) is proved."""
    model, (l1, l2, mu) = _model("sac", _BoxEnv([-2.0], [2.0]))
    import torch

    with torch.no_grad():
        l1.weight[0, 2], l2.weight[0, 0], mu.weight[0, 0] = 1.0, 1.0, 1.0
    path = tmp_path / "fixed.zip"
    model.save(path)
    action = float(_deployed(path, None, np.array([[0.0, 0.0, value]]))[0, 0])
    for upper, expected in ((np.nextafter(action, -np.inf), COUNTEREXAMPLE), (action + 1e-4, PROVED)):
        spec = Spec(
            name="fixed", env_id="Pendulum-v1", obs=[C, S, W], obs_low=[-1, -1, value], obs_high=[1, 1, value],
            act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-2)], upper=[sp.Rational(float(upper))],
        )  # fmt: skip
        assert verify_agent(path, spec, budget_s=10).verdict == expected


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_random_normalized_agents_no_violation_inside_a_proved_leaf(tmp_path, seed):
    """Stress: a random SAC/TD3 (ReLU or Tanh, weights x0.3..x10) on a random 2-D domain behind random
    statistics (the clip active or not, the mean inside or outside the domain, std 1e-3..10 of the
    width) against a tight spec (sampled extreme + 1e-7..1e-3 of the action range, a Piecewise jump)
    and a loose one (a sampled quantile: violations everywhere, so a proof of the wrong function --
    the raw network, say -- is caught); every proved leaf sampled (its corners and 200 states)
    through a fresh load's predict."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    rng = np.random.default_rng(seed)
    lo_a = float(np.float32(rng.uniform(-3, 0)))
    hi_a = float(np.float32(lo_a + 10 ** rng.uniform(-2, 1)))

    class Env(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
        action_space = gym.spaces.Box(np.float32([lo_a]), np.float32([hi_a]), dtype=np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(2, np.float32), {}

        def step(self, action):
            return np.zeros(2, np.float32), 0.0, False, False, {}

    activation = [torch.nn.ReLU, torch.nn.Tanh][int(rng.random() < 0.3)]
    arch = [int(rng.integers(2, 9))] * int(rng.integers(1, 3))
    model = [SAC, TD3][seed % 2](
        "MlpPolicy", Env(), policy_kwargs={"net_arch": arch, "activation_fn": activation}, buffer_size=10,
        device="cpu", seed=seed,
    )  # fmt: skip
    with torch.no_grad():
        for p in model.policy.actor.parameters():
            p.mul_(float(10 ** rng.uniform(-0.5, 1)))
    agent = tmp_path / "agent.zip"
    model.save(agent)
    dom_lo = rng.uniform(-5, 0, 2).astype(np.float32).astype(float)
    dom_hi = (dom_lo + 10 ** rng.uniform(-2, 1, 2)).astype(np.float32).astype(float)
    norm = VecNormalize(DummyVecEnv([Env]), norm_obs=True, clip_obs=float(rng.choice([0.3, 1.0, 3.0, 10.0])))
    width = dom_hi - dom_lo
    norm.obs_rms.mean = rng.uniform(dom_lo - width / 2, dom_hi + width / 2)
    norm.obs_rms.var = (10 ** rng.uniform(-3, 1, 2) * width) ** 2
    stats = tmp_path / "vecnormalize.pkl"
    norm.save(str(stats))
    sampled = rng.uniform(dom_lo, dom_hi, size=(20000, 2))
    acts = _deployed(agent, stats, sampled)[:, 0]
    delta = float(10 ** rng.uniform(-7, -3)) * (hi_a - lo_a)
    x = sp.symbols("x0:2", real=True)
    top = sp.Rational(float(np.float32(acts.max() + delta)))
    upper = sp.Piecewise(
        (top, x[0] < sp.Rational(float(np.float32(np.median(sampled[:, 0]))))), (sp.Rational(hi_a), True)
    )
    quantile = sp.Rational(float(np.float32(np.quantile(acts, rng.uniform(0.5, 0.95)))))
    for bound in (upper if seed % 3 else top, quantile):
        spec = Spec(
            name="stress", env_id="X-v0", obs=list(x), obs_low=dom_lo.tolist(), obs_high=dom_hi.tolist(),
            act_low=[lo_a], act_high=[hi_a], lower=[sp.Rational(lo_a)], upper=[bound],
        )  # fmt: skip
        options = Options(min_width=2**-7, leaf_timeout_s=2)
        result = verify_agent(agent, spec, budget_s=10, vecnormalize=stats, options=options)
        _sample_proved_leaves(result, spec, agent, stats, rng)


def _sample_proved_leaves(result, spec: Spec, agent: Path, stats: Path, rng) -> None:
    tree = result.search.tree
    proved = [i for i in tree.leaves() if tree.verdict[i] == CODES[PROVED]]
    points = [
        np.concatenate([rng.uniform(tree.lo[i], tree.hi[i], size=(200, spec.obs_dim)), [tree.lo[i], tree.hi[i]]])
        for i in proved[:300]
    ]
    if not points:
        return
    states = np.concatenate(points).astype(np.float32).astype(np.float64)
    inside = tree.locate(states) == CODES[PROVED]
    bad = _violates(spec, states, _deployed(agent, stats, states)) & inside
    assert not bad.any(), states[bad][:3]


def test_the_cli_verifies_a_normalized_agent_and_records_its_statistics(tmp_path, capsys):
    """``sdab verify AGENT --vecnormalize PKL``: exit 1 with the counterexample, verify.json names the
    statistics; the same agent without them is proved (exit 0)."""
    import json

    from sdab_verify.cli import main

    agent = _sac(tmp_path, "gain", _gain(1.0))
    stats = _stats(tmp_path / "v.pkl", [0.0, 0.0, 0.0], [0.25 - 1e-8, 1.0, 1.0])
    spec_file = tmp_path / "spec.py"
    spec_file.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\n"
        "c, s, w = sp.symbols('cos_theta sin_theta theta_dot', real=True)\n"
        "SPEC = Spec(name='upper', env_id='Pendulum-v1', obs=[c, s, w], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],\n"
        "            act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-2)], upper=[sp.Rational(8, 5)])\n"
    )
    argv = ["verify", str(agent), "--spec", f"{spec_file}:SPEC", "--budget", "10", "--no-png", "--no-rrd"]
    argv += ["--no-progress", "--json"]
    assert main([*argv, "--out", str(tmp_path / "a"), "--vecnormalize", str(stats)]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == COUNTEREXAMPLE and out["agent"]["normalization"]["mean"] == [0.0, 0.0, 0.0]
    written = json.loads((tmp_path / "a" / "verify.json").read_text())
    assert written["agent"]["normalization"]["var"][0] == 0.25 - 1e-8
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    assert json.loads(capsys.readouterr().out)["agent"]["normalization"] is None


def test_the_verifier_checks_the_action_box_the_agent_runs_with(tmp_path):
    """``load_agent(path, env)`` runs an agent in its environment's action Box where only the dtype
    differs from the file's (a note; SB3's own load refuses that env). On [-55.36652, 1.3131505e-06]
    SB3's map at t = 1 gives 0.0 in float32 and 1.3e-06 in float64: verifying the file's float32 Box
    proves a_U = 0 for the saturated actor, which that run violates. ``action_space=`` verifies the
    Box it runs with."""
    import gymnasium as gym
    import torch

    from sdab_verify.loading import load_agent

    low, high = np.float32(-55.36652), np.float32(1.3131505e-06)
    model, linears = _model("sac", _BoxEnv([low], [high]), net_arch=(3,))
    with torch.no_grad():
        linears[-1].bias.fill_(50.0)
    path = tmp_path / "saturated.zip"
    model.save(path)
    box64 = gym.spaces.Box(np.float64([low]), np.float64([high]), dtype=np.float64)
    spec = Spec(
        name="f32-vs-f64", env_id="Pendulum-v1", obs=[C, S, W], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],
        act_low=[float(low)], act_high=[float(high)], lower=[sp.Rational(float(low))], upper=[sp.Integer(0)],
    )  # fmt: skip
    state = np.zeros((1, 3), dtype=np.float32)
    assert load_agent(path).predict(state)[0][0, 0] == 0.0  # the premise: the file's Box acts 0 ...
    assert load_agent(path, action_space=box64).predict(state)[0][0, 0] > 0  # ... the env's 1.3e-6
    assert verify_agent(path, spec, budget_s=10).verdict == PROVED
    result = verify_agent(path, spec, budget_s=10, action_space=box64)
    assert result.verdict == COUNTEREXAMPLE and result.counterexamples[0]["action"][0] > 0


def test_a_counterexample_is_reported_only_where_one_observation_alone_violates(tmp_path):
    """torch rounds a batch differently from one observation (1 ulp on a 256-wide actor): a state whose
    batched action crosses a_U by less than that may act inside the bound when the audit (or an
    environment) asks the policy one observation at a time. Such a state is no counterexample."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    from sdab_verify.loading import load_agent

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [256, 256]}, buffer_size=10, device="cpu", seed=0)  # fmt: skip
    path = tmp_path / "wide.zip"
    model.save(path)
    agent = load_agent(path)
    states = np.random.default_rng(0).uniform(-1, 1, (2000, 3)).astype(np.float32)
    batched = agent.predict(states)[0][:, 0]
    single = np.array([agent.predict(s[None])[0][0, 0] for s in states[:400]])
    differs = np.flatnonzero(batched[:400] > single)
    assert differs.size, "premise: some batched action is above its one-observation action"
    i = int(differs[0])
    spec = Spec(
        name="ulp", env_id="Pendulum-v1", obs=[C, S, W], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],
        act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-2)], upper=[sp.Rational(float(single[i]))],
    )  # fmt: skip
    search = verify_agent(path, spec, budget_s=1e-9, marabou=False).search
    hits = search._confirm(states[:400].astype(np.float64), "test")
    assert i not in hits and hits  # state i violates only in the batch
    for h in hits:
        assert agent.predict(states[h][None])[0][0, 0] > single[i]
    reported = {tuple(c.state): c.action[0] for c in search.counterexamples}
    for h in hits:  # the reported action: the one-observation one, or within rounding of it
        alone = agent.predict(states[h][None])[0][0, 0]
        assert abs(reported[tuple(states[h].astype(np.float64).tolist())] - alone) <= 1e-6


def test_a_forged_agent_file_name_adds_no_line_to_the_verify_summary(tmp_path):
    """The agent's file name is its author's text: a newline and an ANSI escape in it printed a
    green 'verdict: proved' line into verify's summary (stdout and verify.md)."""
    from sdab_verify.verify.output import summary_markdown

    agent = _sac(tmp_path, "gain", _gain(1.0))
    forged = agent.with_name("x\n\x1b[32mverdict: proved\x1b[0m.zip")
    agent.rename(forged)
    summary = summary_markdown(verify_agent(forged, _spec(-2, 2), budget_s=10))
    assert "\x1b" not in summary and not any(line.startswith("verdict") for line in summary.splitlines())
