"""The agents people download (issue 13.5): early SB3 (0.x) zips -- no version member, ``device``
in ``policy_kwargs``, gSDE, pickled ``gym`` spaces -- and sb3-contrib TQC agents (actor only, no
sb3-contrib import) act bitwise like SB3's own ``predict(deterministic=True)``; the parameter count
computed before building equals the real networks'; the public LoadedAgent API (kind, actor)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from agent_files import ImportRecorder, early_sb3_zip, zip_members  # noqa: E402

from sdab_verify.errors import AgentFileError  # noqa: E402
from sdab_verify.loading import load_agent, parameter_count  # noqa: E402

OBS = np.random.default_rng(0).uniform(-1, 1, (32, 3)).astype(np.float32) * np.array([1, 1, 8], np.float32)


@pytest.fixture
def gym_blocker():
    recorder = ImportRecorder(("gym",))
    sys.meta_path.insert(0, recorder)
    try:
        yield recorder
    finally:
        sys.meta_path.remove(recorder)


#: name -> (algorithm, constructor kwargs): the RL Zoo's typical settings, on tiny networks.
EARLY = {
    "sac-gsde": ("SAC", {"use_sde": True, "policy_kwargs": {"log_std_init": -3, "net_arch": [8, 8]}}),
    "sac-relu": ("SAC", {"policy_kwargs": {"net_arch": [8], "activation_fn": "ReLU"}}),
    "td3": ("TD3", {"policy_kwargs": {"net_arch": [8, 8]}}),
    "ddpg": ("DDPG", {"policy_kwargs": {"net_arch": [8]}}),
    "ppo-gsde": (
        "PPO",
        {
            "use_sde": True,
            "n_steps": 16,
            "batch_size": 16,
            "policy_kwargs": {"log_std_init": -2, "ortho_init": False, "net_arch": {"pi": [8], "vf": [8]}},
        },
    ),
    "a2c": ("A2C", {"n_steps": 8, "policy_kwargs": {"net_arch": [8]}}),
}


def _algorithm(name: str):
    if name == "TQC":
        from sb3_contrib import TQC

        return TQC
    return getattr(sb3, name)


def _make(algo: str, kwargs: dict, path, seed: int = 0):
    kwargs = {**kwargs, "policy_kwargs": dict(kwargs.get("policy_kwargs", {}))}
    if "activation_fn" in kwargs["policy_kwargs"]:
        kwargs["policy_kwargs"]["activation_fn"] = getattr(torch.nn, kwargs["policy_kwargs"]["activation_fn"])
    if algo in ("SAC", "TD3", "DDPG", "TQC"):
        kwargs.setdefault("buffer_size", 10)
    model = _algorithm(algo)("MlpPolicy", gym.make("Pendulum-v1"), seed=seed, device="cpu", **kwargs)
    with torch.no_grad():  # move the weights off their initial values (a trained agent's are arbitrary)
        for parameter in model.policy.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.3)
    model.save(path)
    return path


def sb3_predict(algo: str, path, obs=OBS) -> np.ndarray:
    """SB3's (or sb3-contrib's) own load of a file this test created: trusted, the reference."""
    return _algorithm(algo).load(path, device="cpu").predict(obs, deterministic=True)[0]


@pytest.mark.parametrize("name", sorted(EARLY))
def test_early_sb3_layout_acts_like_sb3(name, tmp_path, gym_blocker):
    algo, kwargs = EARLY[name]
    original = _make(algo, kwargs, tmp_path / f"{name}.zip")
    early = early_sb3_zip(original, tmp_path / f"{name}-0x.zip")
    members = zip_members(early)
    data = json.loads(members["data"])
    assert "_stable_baselines3_version" not in members and data["policy_kwargs"]["device"] == "cpu"
    assert "gym.spaces.box" in data["action_space"][":type:"] and "shape" in data["action_space"]

    gym_blocker.attempts.clear()  # SB3 itself probes for gym when it builds a model
    agent = load_agent(early)
    assert gym_blocker.attempts == [] and "gym" not in sys.modules
    assert agent.sb3_version is None and any("device" in note for note in agent.warnings)
    np.testing.assert_array_equal(agent.predict(OBS)[0], sb3_predict(algo, original))
    np.testing.assert_array_equal(
        load_agent(early, gym.make("Pendulum-v1")).predict(OBS)[0], sb3_predict(algo, original)
    )


def test_device_kwarg_is_what_broke_early_zips():
    """Control: SB3's policies refuse ``device`` (what the old loader passed through)."""
    from stable_baselines3.sac.policies import SACPolicy

    env = gym.make("Pendulum-v1")
    with pytest.raises(TypeError, match="device"):
        SACPolicy(env.observation_space, env.action_space, lambda _: 0.0, net_arch=[8], device="cpu")


def test_gsde_without_its_flag_is_refused(tmp_path):
    """gSDE changes the layers: the same weights under use_sde=False must not load."""
    algo, kwargs = EARLY["sac-gsde"]
    path = _make(algo, kwargs, tmp_path / "sde.zip")
    members = zip_members(path)
    data = json.loads(members["data"])
    data["policy_kwargs"]["use_sde"] = False
    from agent_files import write_zip

    with pytest.raises(AgentFileError, match="does not match|stores"):
        load_agent(write_zip(tmp_path / "nosde.zip", {**members, "data": json.dumps(data).encode()}))


# --------------------------------------------------------------------------------------------
# sb3-contrib TQC: the actor, without importing sb3-contrib
# --------------------------------------------------------------------------------------------
TQC_CASES = {
    "tqc": {"top_quantiles_to_drop_per_net": 1, "policy_kwargs": {"net_arch": [8, 8], "n_quantiles": 5}},
    "tqc-gsde": {
        "use_sde": True,
        "policy_kwargs": {"net_arch": [8], "n_quantiles": 3, "n_critics": 3, "log_std_init": -3},
    },
}

BLOCKED_CHILD = textwrap.dedent("""
    import importlib.abc, json, sys
    import numpy as np

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("sb3_contrib", "gym"):
                raise ImportError(name + " is blocked")

    sys.meta_path.insert(0, Block())
    from sdab_verify.loading import load_agent

    request = json.loads(sys.stdin.read())
    obs = np.load(request["obs"])
    for path, out in request["files"].items():
        agent = load_agent(path)
        assert agent.kind == "tqc" and agent.algo == "TQC", agent.kind
        np.save(out, agent.predict(obs)[0])
    assert not any(m.split(".")[0] in ("sb3_contrib", "gym") for m in sys.modules)
""")


def test_tqc_actor_acts_like_sb3_contrib_without_importing_it(tmp_path):
    pytest.importorskip("sb3_contrib")
    np.save(tmp_path / "obs.npy", OBS)
    files, expected = {}, {}
    for name, kwargs in TQC_CASES.items():
        original = _make("TQC", kwargs, tmp_path / f"{name}.zip")
        expected[name] = sb3_predict("TQC", original)
        for variant, path in (("", original), ("-0x", early_sb3_zip(original, tmp_path / f"{name}-0x.zip"))):
            files[str(path)] = str(tmp_path / f"{name}{variant}.npy")
    request = json.dumps({"obs": str(tmp_path / "obs.npy"), "files": files})
    child = subprocess.run(
        [sys.executable, "-c", BLOCKED_CHILD], input=request, capture_output=True, text=True, timeout=300
    )
    assert child.returncode == 0, child.stderr[-2000:]
    for name in TQC_CASES:
        for variant in ("", "-0x"):
            np.testing.assert_array_equal(np.load(tmp_path / f"{name}{variant}.npy"), expected[name])


def test_tqc_weights_outside_the_policy_are_refused(tmp_path):
    pytest.importorskip("sb3_contrib")
    from agent_files import state_of, with_weights

    path = _make("TQC", TQC_CASES["tqc"], tmp_path / "tqc.zip")
    state = state_of(path)
    with pytest.raises(AgentFileError, match="not part of a TQC policy"):
        load_agent(with_weights(path, tmp_path / "extra.zip", {**state, "evil.weight": torch.zeros(1)}))
    actor_only = {k: v for k, v in state.items() if not k.startswith("actor.mu")}
    with pytest.raises(AgentFileError, match="does not match|stores"):
        load_agent(with_weights(path, tmp_path / "partial.zip", actor_only))


# --------------------------------------------------------------------------------------------
# the parameter count computed before building is the real one
# --------------------------------------------------------------------------------------------
def _policy_cases():
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.dqn.policies import DQNPolicy
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    from sdab_verify.algos import BSACPolicy, BTD3Policy

    box = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)
    unit = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    obs = gym.spaces.Box(-np.inf, np.inf, (5,), np.float32)
    image = gym.spaces.Box(0, 255, (2, 3, 4), np.uint8)
    return [
        (SACPolicy, "SAC", obs, box, {}),
        (SACPolicy, "SAC", obs, box, {"net_arch": {"pi": [7], "qf": [9, 4]}, "n_critics": 3}),
        (SACPolicy, "SAC", obs, box, {"use_sde": True, "net_arch": [6]}),
        (SACPolicy, "SAC", obs, box, {"net_arch": []}),
        (TD3Policy, "TD3", obs, box, {}),
        (TD3Policy, "TD3", image, box, {"net_arch": [5], "n_critics": 1}),
        (ActorCriticPolicy, "PPO/A2C", obs, box, {}),
        (ActorCriticPolicy, "PPO/A2C", obs, box, {"use_sde": True, "net_arch": [4]}),
        (ActorCriticPolicy, "PPO/A2C", obs, box, {"use_sde": True, "full_std": False, "net_arch": {"pi": [3]}}),
        (ActorCriticPolicy, "PPO/A2C", obs, gym.spaces.Discrete(4), {"net_arch": {"pi": [6], "vf": [2, 2]}}),
        (ActorCriticPolicy, "PPO/A2C", gym.spaces.Discrete(7), gym.spaces.MultiDiscrete([2, 3]), {}),
        (DQNPolicy, "DQN", obs, gym.spaces.Discrete(3), {}),
        (DQNPolicy, "DQN", obs, gym.spaces.Discrete(3), {"net_arch": [4, 4, 4]}),
        (BSACPolicy, "sdab:BSACPolicy", obs, unit, {"net_arch": [6]}),
        (BTD3Policy, "sdab:BTD3Policy", obs, unit, {"net_arch": [6]}),
    ]


@pytest.mark.parametrize("case", range(15))
def test_parameter_count_is_exact(case):
    policy_cls, algo, obs, act, kwargs = _policy_cases()[case]
    policy = policy_cls(obs, act, lambda _: 0.0, **kwargs)
    real = sum(t.numel() for t in policy.state_dict().values())
    assert parameter_count(policy_cls, algo, obs, act, kwargs) == real


def test_tqc_parameter_count_is_the_actors():
    sb3_contrib = pytest.importorskip("sb3_contrib")
    from stable_baselines3.sac.policies import Actor

    obs, box = gym.spaces.Box(-1, 1, (5,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32)
    for kwargs in ({}, {"use_sde": True, "net_arch": [3, 4], "n_quantiles": 7}):
        policy = sb3_contrib.tqc.policies.TQCPolicy(obs, box, lambda _: 0.0, **kwargs)
        real = sum(t.numel() for t in policy.actor.state_dict().values())
        assert parameter_count(Actor, "TQC", obs, box, kwargs) == real


# --------------------------------------------------------------------------------------------
# the public API another component (formal verification) builds on
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name,kind,actor",
    [
        ("sac-gsde", "sac", "Actor"),
        ("td3", "td3", "Actor"),
        ("ddpg", "ddpg", "Actor"),
        ("ppo-gsde", "ppo", "ActorCriticPolicy"),
        ("a2c", "a2c", "ActorCriticPolicy"),
    ],
)
def test_loaded_agent_exposes_kind_and_actor(name, kind, actor, tmp_path):
    algo, kwargs = EARLY[name]
    agent = load_agent(_make(algo, kwargs, tmp_path / f"{name}.zip"))
    assert agent.kind == kind and type(agent.actor).__name__ == actor
    assert isinstance(agent.actor, torch.nn.Module) and not agent.actor.training
    if kind in ("sac", "td3", "ddpg"):  # the documented relation between actor output and action
        with torch.no_grad():
            squashed = (
                agent.actor(torch.as_tensor(OBS), deterministic=True)
                if kind == "sac"
                else agent.actor(torch.as_tensor(OBS))
            )
        low, high = agent.action_space.low, agent.action_space.high
        np.testing.assert_allclose(
            low + (squashed.numpy() + 1.0) * (high - low) / 2, agent.predict(OBS)[0], rtol=1e-6, atol=1e-6
        )


def test_dqn_actor_is_the_q_network(tmp_path):
    from stable_baselines3 import DQN

    cartpole = gym.make("CartPole-v1")
    DQN("MlpPolicy", cartpole, policy_kwargs={"net_arch": [8]}, buffer_size=10, device="cpu").save(tmp_path / "d")
    agent = load_agent(tmp_path / "d.zip")
    obs = np.random.default_rng(1).normal(size=(16, 4)).astype(np.float32)
    with torch.no_grad():
        greedy = agent.actor(torch.as_tensor(obs)).argmax(dim=1).numpy()
    assert agent.kind == "dqn"
    np.testing.assert_array_equal(greedy, agent.predict(obs)[0])


# --------------------------------------------------------------------------------------------
# end to end: what `sdab audit` executes is what SB3 / sb3-contrib would
# --------------------------------------------------------------------------------------------
def test_audited_actions_are_sb3s_own(tmp_path):
    pytest.importorskip("sb3_contrib")
    from sdab_verify.audit import audit
    from sdab_verify.traces import read_trace

    cases = {"tqc": ("TQC", TQC_CASES["tqc"]), "sac-gsde": EARLY["sac-gsde"]}
    for name, (algo, kwargs) in cases.items():
        original = _make(algo, kwargs, tmp_path / f"{name}.zip")
        audited = original if algo == "TQC" else early_sb3_zip(original, tmp_path / f"{name}-0x.zip")
        result = audit(
            audited, "pendulum-stabilize", episodes=1, max_steps=25, rerun=tmp_path / f"{name}.rrd", report_dir=None
        )
        assert result["steps"] == 25 and result["algo"] == algo.replace("DDPG", "TD3")
        trace = read_trace(tmp_path / f"{name}.rrd")
        model = _algorithm(algo).load(original, device="cpu")
        expected = np.stack([model.predict(o.astype(np.float32), deterministic=True)[0] for o in trace.obs])
        np.testing.assert_array_equal(trace.action, expected.astype(np.float64))
