"""Tests of the bounded algorithms (sdab_verify.algos): every action bsac/btd3 output -- predicted,
explored, executed and stored -- lies in [-1, 1]; SB3's scaling is the exact identity; save/load and
the JSON rebuild give identical deterministic actions; TD3 exploration and target smoothing are
truncated, not clipped. Short trainings on Pendulum-v1 behind gymnasium's RescaleAction (a stand-in
for the enforcement wrapper, exposing Box(-1, 1))."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer

from sdab_verify import algos
from sdab_verify.algos import BSAC, BTD3, make_algo, policy_metadata, rebuild_policy
from sdab_verify.distributions import TruncatedNormal
from sdab_verify.errors import SdabError

STEPS = 300
SMALL = {"learning_starts": 64, "batch_size": 32, "buffer_size": 1_000, "policy_kwargs": {"net_arch": [32, 32]}}


class ActionRecorder(gym.Wrapper):
    """Records every action handed to ``step`` (what SB3 executes), before any rescaling."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.actions: list[np.ndarray] = []

    def step(self, action):  # noqa: ANN001, ANN201
        self.actions.append(np.array(action, copy=True))
        return self.env.step(action)


def _normalized_pendulum() -> ActionRecorder:
    one = np.ones(1, dtype=np.float32)
    return ActionRecorder(gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -one, one))


def _hyper(name: str) -> dict:
    # A wide exploration std puts plenty of mass against the bounds.
    return {**SMALL, "exploration_std": 0.5} if "td3" in name else dict(SMALL)


@pytest.fixture(scope="module")
def trained() -> dict[str, tuple]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny nets: multi-threaded small ops only spin on a shared machine
    try:
        out = {}
        for name in ("bsac", "btd3"):
            env = _normalized_pendulum()
            model = make_algo(name, env, seed=0, hyperparams=_hyper(name))
            model.learn(STEPS)
            out[name] = (model, env)
    finally:
        torch.set_num_threads(threads)
    return out


def _observations(n: int = 200) -> np.ndarray:
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
    obs[:, 2] *= 8.0
    obs[:20] *= 1e4  # far outside the observation space: saturates tanh at exactly ±1 in float32
    return obs


# ---------------------------------------------------------------------------------------------
# The invariant: every action in [-1, 1], executed == stored
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["bsac", "btd3"])
def test_executed_and_stored_actions_are_inside_and_identical(trained, name: str) -> None:
    model, env = trained[name]
    executed = np.stack(env.actions)[:, 0] if np.ndim(env.actions[0]) > 1 else np.stack(env.actions)
    buffer: ReplayBuffer = model.replay_buffer
    stored = buffer.actions[: buffer.pos, 0]
    assert len(executed) == STEPS == buffer.pos
    assert executed.dtype == np.float32 and stored.dtype == np.float32
    assert np.all(executed >= -1) and np.all(executed <= 1)
    assert np.all(stored >= -1) and np.all(stored <= 1)
    # Bit-identical: SB3's scale/unscale did not touch the policy's actions.
    np.testing.assert_array_equal(stored, executed)
    # Not vacuous: the policy phase (after the warm-up) explored, and reached close to the bounds.
    policy_phase = executed[SMALL["learning_starts"] :]
    assert np.unique(policy_phase).size > 100 and np.abs(policy_phase).max() > 0.9


@pytest.mark.parametrize("name", ["bsac", "btd3"])
def test_predictions_are_inside_for_any_observation(trained, name: str) -> None:
    model, _ = trained[name]
    obs = _observations()
    for deterministic in (True, False):
        actions, _ = model.predict(obs, deterministic=deterministic)
        assert actions.dtype == np.float32 and actions.shape == (len(obs), 1)
        assert np.all(actions >= -1) and np.all(actions <= 1)
    assert np.any(np.abs(model.predict(obs[:20], deterministic=True)[0]) == 1.0)  # the saturated edge case


def test_bsac_deterministic_action_is_the_mode(trained) -> None:
    model, _ = trained["bsac"]
    obs = torch.as_tensor(_observations())
    with torch.no_grad():
        mode = model.actor.distribution(obs).mode.numpy()
    np.testing.assert_array_equal(model.predict(obs.numpy(), deterministic=True)[0], mode)


def test_bsac_losses_use_truncated_normal_log_prob_with_implicit_gradients(trained) -> None:
    model, _ = trained["bsac"]
    obs = torch.as_tensor(_observations(64))
    torch.manual_seed(0)
    actions, log_prob = model.actor.action_log_prob(obs)
    assert actions.dtype == torch.float32 and bool(((actions >= -1) & (actions <= 1)).all())
    with torch.no_grad():
        expected = model.actor.distribution(obs).log_prob(actions.detach()).sum(-1)
    torch.testing.assert_close(log_prob.detach(), expected)
    model.actor.zero_grad()
    (actions.sum() + log_prob.sum()).backward()  # through rsample (implicit) and log_prob
    for param in (model.actor.mu.weight, model.actor.log_std.weight):
        assert param.grad is not None and bool(torch.isfinite(param.grad).all()) and float(param.grad.abs().sum()) > 0


def test_scaling_is_the_exact_identity_where_sb3s_is_not() -> None:
    """On Box(-1, 1) SB3's low + (a + 1)(high - low)/2 rounds 1e-9 to 0 in float32; ours returns a."""
    env = _normalized_pendulum()
    tiny = np.array([[1e-9], [-1.0], [1.0], [np.nextafter(np.float32(1), np.float32(0))]], dtype=np.float32)
    sb3 = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, learning_starts=0)
    assert sb3.policy.unscale_action(tiny)[0, 0] == 0.0  # the rounding this guards against
    for name in ("bsac", "btd3"):
        model = make_algo(name, env, 0, {**SMALL, "policy_kwargs": {"net_arch": [8]}})
        np.testing.assert_array_equal(model.policy.unscale_action(tiny), tiny)
        np.testing.assert_array_equal(model.policy.scale_action(tiny), tiny)


# ---------------------------------------------------------------------------------------------
# Save / load / rebuild
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,cls", [("bsac", BSAC), ("btd3", BTD3)])
def test_save_load_round_trip_gives_identical_deterministic_actions(trained, tmp_path, name: str, cls) -> None:
    model, _ = trained[name]
    path = tmp_path / f"{name}.zip"
    model.save(path)
    loaded = cls.load(path, device="cpu")
    assert type(loaded.policy) is type(model.policy)
    obs = _observations()
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    if name == "btd3":
        assert isinstance(loaded.actor_target, algos.SmoothedTargetActor)
        assert (loaded.actor_target.smoothing_std, loaded.actor_target.smoothing_clip) == (0.2, 0.5)
        assert loaded.exploration_std == model.exploration_std == 0.5


@pytest.mark.parametrize("name", ["bsac", "btd3", "sac", "td3"])
def test_rebuild_from_json_metadata_and_weights_only(trained, tmp_path, name: str) -> None:
    if name in trained:
        model = trained[name][0]
    else:
        model = make_algo(name, _normalized_pendulum(), 0, _hyper(name))
    meta = json.loads(json.dumps(policy_metadata(model)))  # must survive JSON
    assert meta["algo"] == name and meta["policy_kwargs"]["net_arch"] == [32, 32]
    torch.save(model.policy.state_dict(), tmp_path / "w.pt")
    policy = rebuild_policy(meta)
    policy.load_state_dict(torch.load(tmp_path / "w.pt", weights_only=True))
    obs = _observations()
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_rebuild_refuses_unknown_policy_classes() -> None:
    with pytest.raises(SdabError, match="policy metadata"):
        rebuild_policy({"policy_class": "os.system", "observation_space": {}, "action_space": {}})
    with pytest.raises(SdabError):
        rebuild_policy({"policy_class": "sdab_verify.algos.BSACPolicy"})


# ---------------------------------------------------------------------------------------------
# btd3: truncated exploration and target smoothing
# ---------------------------------------------------------------------------------------------
def test_btd3_exploration_is_truncated_not_clipped(trained) -> None:
    model, _ = trained["btd3"]
    torch.manual_seed(0)
    at_bound = np.ones((4000, 1), dtype=np.float32)
    explored = model.explore(at_bound)
    assert explored.dtype == np.float32 and np.all(explored >= -1) and np.all(explored <= 1)
    # Gaussian + clip would put half of the mass exactly on 1.0; a half-normal puts none there.
    assert np.mean(explored == 1.0) < 0.01
    half_normal_mean = 1.0 - 0.5 * np.sqrt(2 / np.pi)  # σ = 0.5, truncation [-1, 1] is ~ the half line
    assert abs(explored.mean() - half_normal_mean) < 0.02


def test_btd3_target_smoothing_stays_inside_and_replaces_sb3_noise(trained, monkeypatch) -> None:
    model, _ = trained["btd3"]
    assert model.target_policy_noise == 0.0 and model.target_noise_clip == 0.0  # SB3 adds exact zeros
    obs = torch.as_tensor(_observations())
    with torch.no_grad():
        target_mean = algos.TD3Actor.forward(model.actor_target, obs)
        smoothed = model.actor_target(obs)
    assert bool(((smoothed >= -1) & (smoothed <= 1)).all())
    assert float((smoothed - target_mean).abs().max()) <= 0.5 + 1e-6  # within the clip
    assert float((smoothed - target_mean).abs().mean()) > 0.05  # and actually smoothed
    saturated = target_mean[:20].abs() == 1.0  # the 1e4-scaled observations
    assert bool(saturated.all())
    with torch.no_grad():
        at_bound = torch.cat([model.actor_target(obs[:20]) for _ in range(50)])
    assert float((at_bound.abs() == 1.0).float().mean()) < 0.01  # clamping would pile half on ±1

    seen = []
    critic_forward = type(model.critic_target).forward

    def spy(self, obs_, actions):  # noqa: ANN001, ANN202
        if self is model.critic_target:
            seen.append(actions.detach().clone())
        return critic_forward(self, obs_, actions)

    monkeypatch.setattr(type(model.critic_target), "forward", spy)
    model.train(gradient_steps=3, batch_size=64)
    next_actions = torch.cat(seen)
    assert len(seen) == 3 and bool(((next_actions >= -1) & (next_actions <= 1)).all())
    assert float((next_actions.abs() == 1.0).float().mean()) < 0.05  # no pile-up from clamping


def test_btd3_exploration_std_decays_linearly() -> None:
    model = make_algo("btd3", _normalized_pendulum(), 0, {**SMALL, "exploration_std": 0.4})
    model.exploration_std_final = 0.1
    model._current_progress_remaining = 1.0
    assert model.current_exploration_std() == pytest.approx(0.4)
    model._current_progress_remaining = 0.5
    assert model.current_exploration_std() == pytest.approx(0.25)
    model._current_progress_remaining = 0.0
    assert model.current_exploration_std() == pytest.approx(0.1)


# ---------------------------------------------------------------------------------------------
# Construction, defaults, refusals, bench
# ---------------------------------------------------------------------------------------------
def test_bounded_algorithms_refuse_an_unnormalized_action_space_and_noise() -> None:
    raw = gym.make("Pendulum-v1")  # Box(-2, 2)
    for name in ("bsac", "btd3"):
        with pytest.raises(SdabError, match=r"Box\(-1, 1\)"):
            make_algo(name, raw, 0, SMALL)
    with pytest.raises(SdabError, match="action_noise"):
        BSAC("MlpPolicy", _normalized_pendulum(), action_noise=object())
    with pytest.raises(SdabError, match="gSDE"):
        BSAC("MlpPolicy", _normalized_pendulum(), use_sde=True)
    with pytest.raises(SdabError, match="action_noise"):
        BTD3("MlpPolicy", _normalized_pendulum(), action_noise=object())


@pytest.mark.parametrize("profile", ["paper", "cpu"])
@pytest.mark.parametrize("name", sorted(algos.ALGOS))
def test_default_hyperparameters_build_every_algorithm(name: str, profile: str) -> None:
    hp = algos.hyperparams_for("Pendulum-v1", name, profile)
    json.dumps(hp)
    hp["policy_kwargs"] = {"net_arch": [8]}  # keep the test light; the rest is the profile's
    hp["buffer_size"] = 1_000
    model = make_algo(name, _normalized_pendulum(), 0, hp)
    assert isinstance(model, algos.ALGOS[name])
    assert model.gamma == 0.98 and model.learning_rate == 1e-3


def test_paper_tables_are_what_the_defaults_say() -> None:
    pend, lunar = algos.DEFAULT_HYPERPARAMS["Pendulum-v1"]["bsac"], algos.DEFAULT_HYPERPARAMS["LunarLander-v3"]["bsac"]
    assert (pend["gamma"], pend["buffer_size"], pend["learning_rate"]) == (0.98, 200_000, 1e-3)
    assert pend["learning_starts"] == 10_000 and pend["n_timesteps"] == 50_000
    assert (lunar["gamma"], lunar["buffer_size"], lunar["learning_rate"]) == (0.99, 1_000_000, 7.3e-4)
    for hp in (pend, lunar):
        assert (hp["batch_size"], hp["tau"], hp["ent_coef"]) == (256, 5e-3, "auto")
        assert hp["policy_kwargs"] == {"net_arch": [400, 300]}
    cpu = algos.CPU_HYPERPARAMS["Pendulum-v1"]["bsac"]
    assert cpu["policy_kwargs"] == {"net_arch": [64, 64]} and cpu["learning_starts"] < pend["learning_starts"]
    copy = algos.hyperparams_for("Pendulum-v1", "bsac")
    copy["policy_kwargs"]["net_arch"].append(1)
    assert pend["policy_kwargs"]["net_arch"] == [400, 300]  # a copy, not the table


def test_make_algo_refuses_bad_input_with_one_line_errors() -> None:
    env = _normalized_pendulum()
    with pytest.raises(SdabError, match="unknown algorithm"):
        make_algo("ppo", env, 0, {})
    with pytest.raises(SdabError, match="unknown hyperparameters.*not_a_param"):
        make_algo("bsac", env, 0, {**SMALL, "not_a_param": 1})
    with pytest.raises(SdabError, match="JSON-simple"):
        make_algo("bsac", env, 0, {**SMALL, "policy_kwargs": {"activation_fn": torch.nn.Tanh}})
    with pytest.raises(SdabError, match="exploration_std"):
        make_algo("sac", env, 0, {**SMALL, "exploration_std": 0.1})
    with pytest.raises(SdabError, match="profile"):
        algos.hyperparams_for("Pendulum-v1", "bsac", "gpu")


def test_make_algo_translates_json_values() -> None:
    env = _normalized_pendulum()
    model = make_algo("sac", env, 0, {**SMALL, "learning_rate": "lin_7.3e-4", "train_freq": [1, "episode"]})
    assert model.lr_schedule(1.0) == pytest.approx(7.3e-4) and model.lr_schedule(0.5) == pytest.approx(3.65e-4)
    assert model.train_freq.frequency == 1 and model.train_freq.unit.value == "episode"
    td3 = make_algo("td3", env, 0, {**SMALL, "exploration_std": 0.2})
    assert float(td3.action_noise._sigma[0]) == 0.2  # SB3's Gaussian noise (+ clipping): the baseline


def test_bench_algos_measures_both_pairs_side_by_side() -> None:
    result = algos.bench_algos(steps=8, net_arch=[8], chunks=2)
    rows = {row["algo"]: row for row in result["rows"]}
    assert set(rows) == {"sac", "bsac", "td3", "btd3"}
    for row in rows.values():
        assert row["steps"] == 8 and row["seconds"] > 0 and row["steps_per_s"] == pytest.approx(8 / row["seconds"])
    ratios = {r["name"]: r["value"] for r in result["ratios"]}
    assert ratios["bsac/sac"] == pytest.approx(rows["sac"]["seconds"] / rows["bsac"]["seconds"])
    assert ratios["btd3/td3"] == pytest.approx(rows["td3"]["seconds"] / rows["btd3"]["seconds"])
    assert result["settings"]["torch_threads"] == 1


def test_truncated_normal_is_the_distribution_the_module_uses() -> None:
    assert algos.TruncatedNormal is TruncatedNormal


def test_generic_profile_stands_in_where_no_tuned_one_exists():
    """issue 17.1: any env trains; the generic profile is named as such, tuned profiles are unchanged."""
    from sdab_verify.algos import DEFAULT_HYPERPARAMS, resolve_hyperparams

    params, profile, note = resolve_hyperparams("MountainCarContinuous-v0", "btd3", "cpu")
    assert profile == "generic" and "not tuned" in note and params["exploration_std"] == 0.1
    params, profile, note = resolve_hyperparams("Pendulum-v1", "bsac", "paper")
    assert (profile, note) == ("paper", None) and params == DEFAULT_HYPERPARAMS["Pendulum-v1"]["bsac"]
    with pytest.raises(SdabError, match="unknown hyperparameter profile"):
        resolve_hyperparams("Pendulum-v1", "bsac", "papr")


def test_bsac_and_btd3_registered_with_rl_zoo():
    rl_zoo3 = pytest.importorskip("rl_zoo3")
    from sdab_verify.zoo import register_with_rl_zoo

    register_with_rl_zoo()
    assert rl_zoo3.ALGOS["bsac"] is BSAC and rl_zoo3.ALGOS["btd3"] is BTD3
