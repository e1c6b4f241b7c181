"""Agent files as people make and download them: genuine files written by SB3 / sb3-contrib /
rl-zoo3's layouts (non-default ``policy_kwargs``, gSDE, float64 or CUDA-saved weights, extra zip
members, normalization statistics and ``config.yml`` beside the zip). Each one either acts
bitwise like the library's own ``predict(deterministic=True)`` or is refused in one line -- never a
traceback, never a silently different policy.

Length (~800 lines): one catalogue of genuine formats (policies, weights, spaces, rl-zoo and
HuggingFace layouts, older releases) sharing its file builders and the library comparison."""

from __future__ import annotations

import collections
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.errors import AgentFileError  # noqa: E402
from sdab_verify.loading import load_agent  # noqa: E402

nn = torch.nn


def _algorithm(name: str):
    if hasattr(sb3, name):
        return getattr(sb3, name)
    contrib = pytest.importorskip("sb3_contrib")
    return getattr(contrib, name)


def make_file(path, algo: str, env_id: str = "Pendulum-v1", policy: str = "MlpPolicy", **kwargs):
    """A genuine file: the library builds the model, weights moved off their initial values."""
    if algo in ("SAC", "TD3", "DDPG", "TQC", "DQN", "QRDQN", "CrossQ"):
        kwargs.setdefault("buffer_size", 10)
    model = _algorithm(algo)(policy, gym.make(env_id), seed=0, device="cpu", **kwargs)
    with torch.no_grad():
        for parameter in model.policy.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.3)
    model.save(path)
    return path


def observations(env_id: str, n: int = 256) -> np.ndarray:
    space = gym.make(env_id).observation_space
    low = np.where(np.isfinite(space.low), space.low, -5.0)
    high = np.where(np.isfinite(space.high), space.high, 5.0)
    return np.random.default_rng(1).uniform(low, high, (n, *space.shape)).astype(np.float32)


def assert_acts_like_the_library(path, algo: str, env_id: str, **load_kwargs) -> None:
    obs = observations(env_id)
    expected = _algorithm(algo).load(path, device="cpu").predict(obs, deterministic=True)[0]
    got = load_agent(path, gym.make(env_id), **load_kwargs).predict(obs, deterministic=True)[0]
    assert got.dtype == expected.dtype
    np.testing.assert_array_equal(got, expected)


# --------------------------------------------------------------------------------------------
# policy_kwargs people use: activations, net_arch shapes, gSDE, squashing, critics, optimizers
# --------------------------------------------------------------------------------------------
LUNAR = "LunarLanderContinuous-v3"
CASES = {
    "sac-tanh-pi-qf": (
        "SAC",
        "Pendulum-v1",
        {"policy_kwargs": {"net_arch": {"pi": [16, 8], "qf": [4]}, "activation_fn": nn.Tanh}},
    ),
    "sac-elu-gsde-expln": (
        "SAC",
        "Pendulum-v1",
        {
            "use_sde": True,
            "policy_kwargs": {
                "net_arch": [8],
                "activation_fn": nn.ELU,
                "log_std_init": -1,
                "use_expln": True,
                "clip_mean": 1.0,
            },
        },
    ),
    "sac-gsde-lunar": ("SAC", LUNAR, {"use_sde": True, "policy_kwargs": {"net_arch": [8]}}),
    "sac-empty-net": ("SAC", "Pendulum-v1", {"policy_kwargs": {"net_arch": []}}),
    "sac-critics-optimizer": (
        "SAC",
        "Pendulum-v1",
        {
            "policy_kwargs": {
                "net_arch": [8],
                "n_critics": 3,
                "share_features_extractor": True,
                "optimizer_kwargs": {"eps": 1e-5},
            }
        },
    ),
    "sac-leakyrelu": (
        "SAC",
        "Pendulum-v1",
        {"policy_kwargs": {"net_arch": [8], "activation_fn": nn.LeakyReLU, "normalize_images": False}},
    ),
    "td3-relu-lunar": (
        "TD3",
        LUNAR,
        {
            "policy_kwargs": {
                "net_arch": {"pi": [8], "qf": [8]},
                "activation_fn": nn.ReLU,
                "n_critics": 1,
                "share_features_extractor": True,
            }
        },
    ),
    "td3-empty-net": ("TD3", "Pendulum-v1", {"policy_kwargs": {"net_arch": []}}),
    "ddpg-flatten-extractor": (
        "DDPG",
        "Pendulum-v1",
        {"policy_kwargs": {"net_arch": [8], "features_extractor_class": "FlattenExtractor"}},
    ),
    "ppo-gsde-lunar": (
        "PPO",
        LUNAR,
        {
            "use_sde": True,
            "policy_kwargs": {
                "net_arch": {"pi": [8], "vf": [4]},
                "log_std_init": -2,
                "ortho_init": False,
                "full_std": False,
            },
        },
    ),
    "ppo-gsde-squash": (
        "PPO",
        "Pendulum-v1",
        {"use_sde": True, "policy_kwargs": {"net_arch": [8], "squash_output": True}},
    ),
    "ppo-separate-extractors": (
        "PPO",
        "Pendulum-v1",
        {
            "policy_kwargs": {
                "net_arch": {"pi": [8], "vf": [8]},
                "share_features_extractor": False,
                "activation_fn": nn.ReLU,
            }
        },
    ),
    "ppo-empty-net": ("PPO", "Pendulum-v1", {"policy_kwargs": {"net_arch": []}}),
    "ppo-pi-only": ("PPO", "Pendulum-v1", {"policy_kwargs": {"net_arch": {"pi": [8]}}}),
    "a2c-silu-rmsprop": ("A2C", "Pendulum-v1", {"policy_kwargs": {"net_arch": [8], "activation_fn": nn.SiLU}}),
    "a2c-gsde": ("A2C", "Pendulum-v1", {"use_sde": True, "policy_kwargs": {"net_arch": [8]}}),
    # rl-zoo's A2C hyperparameters: a non-torch optimizer class in the pickled policy_kwargs
    "a2c-rmsproptflike-tanh": (
        "A2C",
        "Pendulum-v1",
        {
            "policy_kwargs": {
                "net_arch": [8],
                "activation_fn": nn.Tanh,
                "optimizer_class": "RMSpropTFLike",
                "optimizer_kwargs": {"eps": 1e-5},
                "ortho_init": False,
                "log_std_init": -2.0,
            }
        },
    ),
    "sac-ordereddict-kwargs": (
        "SAC",
        "Pendulum-v1",
        {"policy_kwargs": collections.OrderedDict(net_arch=[8], activation_fn=nn.Tanh)},
    ),
    "sac-adamw-betas": (
        "SAC",
        "Pendulum-v1",
        {
            "policy_kwargs": {
                "net_arch": [8],
                "optimizer_class": torch.optim.AdamW,
                "optimizer_kwargs": {"betas": (0.9, 0.99)},
            }
        },
    ),
    "trpo": ("TRPO", "Pendulum-v1", {"policy_kwargs": {"net_arch": [8]}}),
    "trpo-gsde": ("TRPO", "Pendulum-v1", {"use_sde": True, "policy_kwargs": {"net_arch": [8]}}),
    "tqc-gsde-relu": (
        "TQC",
        "Pendulum-v1",
        {"use_sde": True, "policy_kwargs": {"net_arch": [8], "n_quantiles": 5, "activation_fn": nn.ReLU}},
    ),
    # sb3-contrib ARS (rebuilt without sb3-contrib: sdab_verify.loading.ars)
    "ars-linear": ("ARS", "Pendulum-v1", {"policy": "LinearPolicy"}),
    "ars-linear-bias-squash": (
        "ARS",
        LUNAR,
        {"policy": "LinearPolicy", "policy_kwargs": {"with_bias": True, "squash_output": True}},
    ),
    "ars-mlp-default": ("ARS", "Pendulum-v1", {}),
    "ars-mlp-tanh-clipped": (
        "ARS",
        LUNAR,
        {"policy_kwargs": {"net_arch": [8, 4], "activation_fn": nn.Tanh, "squash_output": False}},
    ),
    "ars-mlp-no-bias": ("ARS", "Pendulum-v1", {"policy_kwargs": {"net_arch": [8], "with_bias": False}}),
    "ars-discrete": ("ARS", "CartPole-v1", {"policy_kwargs": {"net_arch": [8]}}),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_genuine_files_act_like_the_library(name, tmp_path):
    algo, env_id, kwargs = CASES[name]
    if kwargs.get("policy_kwargs", {}).get("optimizer_class") == "RMSpropTFLike":
        from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike

        kwargs = {**kwargs, "policy_kwargs": {**kwargs["policy_kwargs"], "optimizer_class": RMSpropTFLike}}
    if kwargs.get("policy_kwargs", {}).get("features_extractor_class") == "FlattenExtractor":
        from stable_baselines3.common.torch_layers import FlattenExtractor

        kwargs = {**kwargs, "policy_kwargs": {**kwargs["policy_kwargs"], "features_extractor_class": FlattenExtractor}}
    path = make_file(tmp_path / f"{name}.zip", algo, env_id, **kwargs)
    assert_acts_like_the_library(path, algo, env_id)


class _OddBoundsEnv(gym.Env):
    """Bounds whose ``str()`` (SB3's readable field) is rounded (0.0123456789 prints as 0.01234568),
    and an observation too long for numpy to print in full (the field then holds '...')."""

    def __init__(self, obs_dim: int = 3) -> None:
        high = np.linspace(0.1, 1.0, obs_dim, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-1.0, high, (obs_dim,), np.float32)
        low, high = np.array([-0.0123456789, -2.0], np.float32), np.array([0.0123456789, 3.3333333], np.float32)
        self.action_space = gym.spaces.Box(low, high, (2,), np.float32)

    def reset(self, seed=None, options=None):
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, False, {}


@pytest.mark.parametrize("obs_dim", [3, 1200])
def test_without_an_environment_the_spaces_are_exactly_the_trained_ones(obs_dim, tmp_path):
    """Without an environment (``load_agent(path)``, and the audit's monitor mode for the action
    space) the spaces must be the ones the agent was trained on to the bit: rebuilt from the rounded
    readable field, the rescaled actions differed from SB3's in the last digits."""
    env = _OddBoundsEnv(obs_dim)
    model = sb3.TD3("MlpPolicy", env, policy_kwargs={"net_arch": [4]}, buffer_size=10, seed=0, device="cpu")
    model.save(tmp_path / "odd.zip")
    agent = load_agent(tmp_path / "odd.zip")
    for side in ("low", "high"):
        np.testing.assert_array_equal(getattr(agent.action_space, side), getattr(env.action_space, side))
        np.testing.assert_array_equal(getattr(agent.observation_space, side), getattr(env.observation_space, side))
    obs = np.random.default_rng(0).uniform(-1, 0.1, (64, obs_dim)).astype(np.float32)
    expected = sb3.TD3.load(tmp_path / "odd.zip", device="cpu").predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(agent.predict(obs)[0], expected)


def test_with_an_environment_the_trained_action_bounds_rescale_as_in_sb3(tmp_path):
    """SB3's ``load(path, env)`` accepts an environment whose bounds are close to the trained ones
    and keeps rescaling with the *saved* Box; the loader rescaled with the environment's (one ulp
    off here), so the actions differed from SB3's in the last bits."""
    env = _OddBoundsEnv()
    sb3.TD3("MlpPolicy", env, policy_kwargs={"net_arch": [4]}, buffer_size=10, seed=0, device="cpu").save(
        tmp_path / "odd.zip"
    )
    close = _OddBoundsEnv()
    high = np.nextafter(env.action_space.high, np.float32(np.inf))
    close.action_space = gym.spaces.Box(env.action_space.low, high, (2,), np.float32)
    obs = np.random.default_rng(0).uniform(-1, 0.1, (64, 3)).astype(np.float32)
    expected = sb3.TD3.load(tmp_path / "odd.zip", env=close, device="cpu").predict(obs, deterministic=True)[0]
    agent = load_agent(tmp_path / "odd.zip", close)
    np.testing.assert_array_equal(agent.predict(obs)[0], expected)
    assert any("action_space" in note and "trained" in note for note in agent.warnings), agent.warnings


class _SpacesEnv(gym.Env):
    def __init__(self, observation_space, action_space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


_BOX3, _BOX2 = gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32)
MULTI_SPACES = {
    "ppo-multidiscrete-actions": ("PPO", _BOX3, gym.spaces.MultiDiscrete([3, 4])),
    "ppo-multibinary-actions": ("PPO", _BOX3, gym.spaces.MultiBinary(3)),
    "sac-multidiscrete-observations": ("SAC", gym.spaces.MultiDiscrete([3, 4]), _BOX2),
    "sac-multibinary-observations": ("SAC", gym.spaces.MultiBinary(5), _BOX2),
}


@pytest.mark.parametrize("name", sorted(MULTI_SPACES))
def test_multi_spaces_with_their_environment_act_like_the_library(name, tmp_path):
    """MultiDiscrete's readable ``start`` is an array; it was parsed as Discrete's integer and the
    file refused with a misleading 'start = [0 0] is not an integer'."""
    algo, obs_space, act_space = MULTI_SPACES[name]
    env = _SpacesEnv(obs_space, act_space)
    extra = {"n_steps": 32, "batch_size": 32} if algo == "PPO" else {"buffer_size": 10}
    _algorithm(algo)("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0, device="cpu", **extra).save(
        tmp_path / "m.zip"
    )
    obs = np.stack([obs_space.sample() for _ in range(64)])
    expected = _algorithm(algo).load(tmp_path / "m.zip", device="cpu").predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(load_agent(tmp_path / "m.zip", env).predict(obs)[0], expected)


class _CustomExtractor(sb3.common.torch_layers.BaseFeaturesExtractor):
    def __init__(self, space) -> None:
        super().__init__(space, 4)
        self.linear = nn.Linear(3, 4)

    def forward(self, obs):
        return self.linear(obs)


def test_unsupported_policies_are_named_in_the_refusal(tmp_path):
    """The refusal names what is unsupported, not a symptom: a MultiInputPolicy was refused for
    its Dict space ('pass the environment', which could not help), a custom extractor as an
    unreadable pickle."""
    dict_env = _SpacesEnv(gym.spaces.Dict({"a": _BOX3}), _BOX2)
    sb3.SAC("MultiInputPolicy", dict_env, buffer_size=10, device="cpu").save(tmp_path / "multi.zip")
    with pytest.raises(AgentFileError, match="MultiInputPolicy is not supported"):
        load_agent(tmp_path / "multi.zip")
    kwargs = {"features_extractor_class": _CustomExtractor}
    sb3.SAC("MlpPolicy", "Pendulum-v1", buffer_size=10, device="cpu", policy_kwargs=kwargs).save(tmp_path / "x.zip")
    with pytest.raises(AgentFileError, match="features_extractor_class.*_CustomExtractor"):
        load_agent(tmp_path / "x.zip")


@pytest.mark.parametrize("side", ["actions", "observations"])
def test_a_multidiscrete_space_with_other_nvec_is_refused(side, tmp_path):
    """[3, 4] and [4, 3] have the same one-hot width, so the weights fit either: SB3's load refuses
    the environment, the loader ran the policy with the wrong meaning of every output/input."""
    trained, other = gym.spaces.MultiDiscrete([3, 4]), gym.spaces.MultiDiscrete([4, 3])
    if side == "actions":
        env, run = _SpacesEnv(_BOX3, trained), _SpacesEnv(_BOX3, other)
        model = sb3.PPO("MlpPolicy", env, n_steps=32, batch_size=32, policy_kwargs={"net_arch": [8]}, device="cpu")
    else:
        env, run = _SpacesEnv(trained, _BOX2), _SpacesEnv(other, _BOX2)
        model = sb3.SAC("MlpPolicy", env, buffer_size=10, policy_kwargs={"net_arch": [8]}, device="cpu")
    model.save(tmp_path / "m.zip")
    with pytest.raises(AgentFileError, match="nvec"):
        load_agent(tmp_path / "m.zip", run)
    load_agent(tmp_path / "m.zip", env)  # its own spaces load


def test_an_image_space_seen_as_floats_is_refused(tmp_path):
    """SB3 divides uint8 image observations by 255 (``normalize_images``); the same Box as float32
    is fed raw. Only a note said so, and the policy saw inputs 255x too large."""
    image = gym.spaces.Box(0, 255, (3, 8, 8), np.uint8)  # channels first: SB3 does not transpose it
    sb3.PPO(
        "MlpPolicy", _SpacesEnv(image, _BOX2), n_steps=16, batch_size=16, policy_kwargs={"net_arch": [8]}, device="cpu"
    ).save(tmp_path / "img.zip")
    floats = gym.spaces.Box(0.0, 255.0, (3, 8, 8), np.float32)
    with pytest.raises(AgentFileError, match="uint8"):
        load_agent(tmp_path / "img.zip", _SpacesEnv(floats, _BOX2))
    load_agent(tmp_path / "img.zip", _SpacesEnv(image, _BOX2))
    last = gym.spaces.Box(0, 255, (8, 8, 3), np.uint8)  # SB3 trains it through VecTransposeImage
    sb3.PPO(
        "MlpPolicy", _SpacesEnv(last, _BOX2), n_steps=16, batch_size=16, policy_kwargs={"net_arch": [8]}, device="cpu"
    ).save(tmp_path / "last.zip")
    with pytest.raises(AgentFileError, match="transposed channel-last"):
        load_agent(tmp_path / "last.zip", _SpacesEnv(last, _BOX2))


def test_a_policy_save_file_is_refused_saying_what_it_is(tmp_path):
    model = sb3.SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10, device="cpu")
    model.policy.save(tmp_path / "policy.zip")
    with pytest.raises(AgentFileError, match=r"policy\.save\(\)") as err:
        load_agent(tmp_path / "policy.zip")
    assert "\n" not in str(err.value)


def test_an_unzipped_model_folder_is_refused_saying_so(tmp_path):
    """HuggingFace sb3/* repositories hold ``<name>.zip`` and the same model unzipped in ``<name>/``."""
    path = make_file(tmp_path / "ppo-Pendulum-v1.zip", "TD3", policy_kwargs={"net_arch": [8]})
    with zipfile.ZipFile(path) as archive:
        archive.extractall(tmp_path / "ppo-Pendulum-v1")
    with pytest.raises(AgentFileError, match="is a folder"):
        load_agent(tmp_path / "ppo-Pendulum-v1")
    assert load_agent(path).kind == "td3"  # the folder beside the zip changes nothing


def test_an_action_dtype_other_than_the_trained_one_is_noted(tmp_path):
    """SB3's load refuses such an environment; the actions then come out in the env's dtype."""
    model = sb3.SAC("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [8]}, buffer_size=10, device="cpu")
    model.save(tmp_path / "sac.zip")
    env = gym.make("Pendulum-v1")
    wide = gym.spaces.Box(-2.0, 2.0, (1,), np.float64)
    agent = load_agent(tmp_path / "sac.zip", observation_space=env.observation_space, action_space=wide)
    assert any("dtype float32" in w and "float64" in w for w in agent.warnings), agent.warnings


def test_ars_parameter_count_is_exact_and_linear_takes_no_net_arch(tmp_path):
    from sdab_verify.loading import parameter_count
    from sdab_verify.loading.ars import ars_kwargs, ars_policy_class

    env = gym.make(LUNAR)
    for name, kwargs in [("ARSPolicy", {"net_arch": [8, 4], "with_bias": False}), ("ARSLinearPolicy", {})]:
        full = ars_kwargs(name, kwargs)
        built = ars_policy_class()(env.observation_space, env.action_space, **full)
        algo = "ARS" if name == "ARSPolicy" else "ARSLinear"
        count = parameter_count(type(built), algo, env.observation_space, env.action_space, full)
        assert count == sum(p.numel() for p in built.parameters())
    with pytest.raises(AgentFileError, match="net_arch"):
        ars_kwargs("ARSLinearPolicy", {"net_arch": [8]})


def test_trpo_is_labelled_trpo_not_a2c(tmp_path):
    """TRPO saves SB3's ActorCriticPolicy: same network as PPO/A2C, but its own algorithm."""
    agent = load_agent(make_file(tmp_path / "trpo.zip", "TRPO", policy_kwargs={"net_arch": [8]}))
    assert agent.kind == "trpo"
    assert load_agent(make_file(tmp_path / "a2c.zip", "A2C", policy_kwargs={"net_arch": [8]})).kind == "a2c"


# --------------------------------------------------------------------------------------------
# how the weights were saved: float64, on CUDA, with extra members
# --------------------------------------------------------------------------------------------
def test_float64_weights_load_as_sb3_loads_them(tmp_path):
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        path = make_file(tmp_path / "f64.zip", "SAC", policy_kwargs={"net_arch": [8]})
    finally:
        torch.set_default_dtype(previous)
    with zipfile.ZipFile(path) as archive:
        assert b"Double" in archive.read("policy.pth") or b"float64" in archive.read("policy.pth")
    assert_acts_like_the_library(path, "SAC", "Pendulum-v1")


@pytest.mark.parametrize("dtype", ["float16", "bfloat16"])
def test_half_precision_weights_load_as_sb3_loads_them(dtype, tmp_path):
    """Weights stored in half precision (a model shrunk for upload) are cast to float32 exactly."""
    import io

    path = make_file(tmp_path / "full.zip", "SAC", policy_kwargs={"net_arch": [8]})
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    buffer = io.BytesIO()
    torch.save({k: v.to(getattr(torch, dtype)) for k, v in state.items()}, buffer)
    members["policy.pth"] = buffer.getvalue()
    with zipfile.ZipFile(tmp_path / "half.zip", "w") as archive:
        for name, blob in members.items():
            archive.writestr(name, blob)
    assert_acts_like_the_library(tmp_path / "half.zip", "SAC", "Pendulum-v1")


def test_cuda_saved_weights_map_to_cpu(tmp_path, monkeypatch):
    """A file saved on a GPU tags its storages 'cuda:0' (torch.save's location tag)."""
    import torch.serialization

    monkeypatch.setattr(torch.serialization, "location_tag", lambda _storage: "cuda:0")
    path = make_file(tmp_path / "cuda.zip", "TD3", policy_kwargs={"net_arch": [8]})
    monkeypatch.undo()
    with zipfile.ZipFile(path) as archive:
        assert b"cuda:0" in archive.read("policy.pth")
    assert_acts_like_the_library(path, "TD3", "Pendulum-v1")


def test_extra_zip_members_are_ignored(tmp_path):
    path = make_file(tmp_path / "sac.zip", "SAC", policy_kwargs={"net_arch": [8]})
    extra = tmp_path / "extra.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(extra, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr("README.md", "# my agent\n")
        dst.writestr("logs/progress.csv", "a,b\n1,2\n")
    assert_acts_like_the_library(extra, "SAC", "Pendulum-v1")


def test_a_zip_recompressed_with_deflate_loads(tmp_path):
    path = make_file(tmp_path / "sac.zip", "SAC", policy_kwargs={"net_arch": [8]})
    deflated = tmp_path / "deflated.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(deflated, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, src.read(info))
    assert_acts_like_the_library(deflated, "SAC", "Pendulum-v1")


# --------------------------------------------------------------------------------------------
# sb3-contrib algorithms without a supported rebuild: refused in one line, exit 2
# --------------------------------------------------------------------------------------------
REFUSED = {
    "recurrent-ppo": ("RecurrentPPO", "Pendulum-v1", "MlpLstmPolicy", {"n_steps": 8, "batch_size": 8}),
    "crossq": ("CrossQ", "Pendulum-v1", "MlpPolicy", {"policy_kwargs": {"net_arch": [8]}}),
    "qrdqn": ("QRDQN", "CartPole-v1", "MlpPolicy", {"policy_kwargs": {"net_arch": [8]}}),
}


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_unsupported_contrib_policies_are_refused_in_one_line(name, tmp_path, monkeypatch, capsys):
    algo, env_id, policy, kwargs = REFUSED[name]
    path = make_file(tmp_path / f"{name}.zip", algo, env_id, policy=policy, **kwargs)
    with pytest.raises(AgentFileError, match="is not supported"):
        load_agent(path)
    monkeypatch.chdir(tmp_path)
    code = sdab_main(["audit", str(path), "--spec", "pendulum-stabilize", "--episodes", "1", "--no-report"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("sdab: error:") and "\n" not in err, err  # (QRDQN: CartPole's shape first)


# --------------------------------------------------------------------------------------------
# rl-zoo3 layouts: statistics and config.yml beside the zip
# --------------------------------------------------------------------------------------------
ZOO_CONFIG = """!!python/object/apply:collections.OrderedDict
- - - n_timesteps
    - 100000.0
  - - normalize
    - {normalize}
  - - policy
    - MlpPolicy
{extra}"""


def _normalized_agent(folder, algo: str = "PPO", **kwargs):
    """A model and VecNormalize statistics with moved means/variances, as rl-zoo3 saves them."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    folder.mkdir(parents=True, exist_ok=True)
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), clip_obs=2.0, epsilon=1e-4, norm_reward=False)
    venv.reset()
    for _ in range(40):
        venv.step(np.random.default_rng(0).uniform(-2, 2, (1, 1)).astype(np.float32))
    venv.obs_rms.mean = venv.obs_rms.mean + np.array([0.3, -0.2, 1.0])
    model = make_file(folder / "model.zip", algo, policy_kwargs={"net_arch": [8]}, **kwargs)
    return model, venv


def _expected(model_path, venv, obs):
    venv.training = False
    return sb3.PPO.load(model_path, device="cpu").predict(venv.normalize_obs(obs), deterministic=True)[0]


def test_huggingface_layout_applies_vec_normalize_beside_the_zip(tmp_path):
    """``sb3/<algo>-<env>`` repositories hold ``vec_normalize.pkl`` next to ``<algo>-<env>.zip``;
    it used to be ignored: the policy then saw raw observations (a silently different policy)."""
    model, venv = _normalized_agent(tmp_path / "hf")
    zip_path = model.rename(tmp_path / "hf" / "ppo-Pendulum-v1.zip")
    venv.save(tmp_path / "hf" / "vec_normalize.pkl")
    (tmp_path / "hf" / "config.yml").write_text(ZOO_CONFIG.format(normalize="true", extra=""))
    obs = observations("Pendulum-v1") * 3
    agent = load_agent(zip_path, gym.make("Pendulum-v1"))
    assert agent.normalization is not None and any("vec_normalize.pkl" in w for w in agent.warnings)
    np.testing.assert_array_equal(agent.predict(obs)[0], _expected(zip_path, venv, obs))


def test_zoo_train_layout_applies_vecnormalize(tmp_path):
    model, venv = _normalized_agent(tmp_path / "ppo" / "Pendulum-v1_1")
    zip_path = model.rename(tmp_path / "ppo" / "Pendulum-v1_1" / "Pendulum-v1.zip")
    (tmp_path / "ppo" / "Pendulum-v1_1" / "Pendulum-v1").mkdir()
    venv.save(tmp_path / "ppo" / "Pendulum-v1_1" / "Pendulum-v1" / "vecnormalize.pkl")
    obs = observations("Pendulum-v1") * 3
    np.testing.assert_array_equal(load_agent(zip_path).predict(obs)[0], _expected(zip_path, venv, obs))


@pytest.mark.parametrize("name", ["best_model", "rl_model_2000_steps"])
def test_zoo_best_model_and_checkpoints_use_the_env_folder(name, tmp_path):
    """``rl_zoo3.enjoy --load-best`` / ``--load-checkpoint`` run ``<algo>/<env>_<n>/best_model.zip`` /
    ``rl_model_<N>_steps.zip`` with the statistics and config of ``<algo>/<env>_<n>/<env>/``; they
    were looked for in ``best_model/`` and not found: the policy silently saw raw observations."""
    run = tmp_path / "ppo" / "Pendulum-v1_1"
    model, venv = _normalized_agent(run)
    zip_path = model.rename(run / f"{name}.zip")
    (run / "Pendulum-v1").mkdir()
    venv.save(run / "Pendulum-v1" / "vecnormalize.pkl")
    (run / "Pendulum-v1" / "config.yml").write_text(ZOO_CONFIG.format(normalize="true", extra=""))
    obs = observations("Pendulum-v1") * 3
    agent = load_agent(zip_path)
    assert agent.normalization is not None
    np.testing.assert_array_equal(agent.predict(obs)[0], _expected(zip_path, venv, obs))
    (run / "Pendulum-v1" / "config.yml").write_text(
        ZOO_CONFIG.format(normalize="true", extra="  - - frame_stack\n    - 4\n")
    )
    with pytest.raises(AgentFileError, match="frame_stack"):
        load_agent(zip_path)


def test_audit_and_verify_apply_the_statistics_only_where_the_loader_does(tmp_path, capsys):
    """audit and verify looked up ``<stem>/vecnormalize.pkl`` themselves and passed it to the loader as
    the user's choice, so a config.yml saying ``normalize: false`` (rl_zoo3.enjoy: raw observations)
    was overridden: the audited policy saw normalized observations, the deployed one raw ones."""
    run = tmp_path / "ppo" / "Pendulum-v1_1"
    model, venv = _normalized_agent(run)
    zip_path = model.rename(run / "Pendulum-v1.zip")
    (run / "Pendulum-v1").mkdir()
    venv.save(run / "Pendulum-v1" / "vecnormalize.pkl")
    (run / "Pendulum-v1" / "config.yml").write_text(ZOO_CONFIG.format(normalize="false", extra=""))
    assert load_agent(zip_path).normalization is None
    argv = ["audit", str(zip_path), "--spec", "pendulum-stabilize", "--episodes", "1", "--max-steps", "3"]
    assert sdab_main([*argv, "--no-report", "--json", "--no-progress"]) in (0, 1)
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert any("not applied" in w for w in warnings) and not any("loaded from" in w for w in warnings)


def test_statistics_beside_a_discrete_observation_agent_are_refused(tmp_path):
    """VecNormalize normalizes Box observations only; Pendulum's 3-number statistics beside a
    FrozenLake agent broadcast its one observation into a batch of three actions."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    make_file(tmp_path / "dqn.zip", "DQN", "FrozenLake-v1", policy_kwargs={"net_arch": [8]})
    VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")])).save(tmp_path / "vec_normalize.pkl")
    with pytest.raises(AgentFileError, match="Box observations"):
        load_agent(tmp_path / "dqn.zip")


def test_audit_of_a_huggingface_download_sees_normalized_observations(tmp_path, monkeypatch, capsys):
    model, venv = _normalized_agent(tmp_path / "hf")
    venv.save(tmp_path / "hf" / "vec_normalize.pkl")
    monkeypatch.chdir(tmp_path)
    code = sdab_main(
        [
            "audit",
            str(model),
            "--spec",
            "pendulum-stabilize",
            "--episodes",
            "1",
            "--max-steps",
            "5",
            "--no-report",
            "--json",
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    assert code in (0, 1) and "vec_normalize.pkl" in out


def test_declared_normalization_without_statistics_is_refused(tmp_path):
    model = make_file(tmp_path / "ppo-Pendulum-v1.zip", "PPO", policy_kwargs={"net_arch": [8]})
    (tmp_path / "config.yml").write_text(ZOO_CONFIG.format(normalize="'{''norm_obs'': True}'", extra=""))
    with pytest.raises(AgentFileError, match="normalized observations.*--vecnormalize"):
        load_agent(model)
    assert load_agent(model, companions=False).normalization is None


def test_reward_only_normalization_does_not_apply_observation_statistics(tmp_path):
    """Round 5: rl_zoo3.enjoy loads the statistics (normalize is truthy) and applies *their*
    norm_obs, here True: a reward-only config over normalizing statistics is a contradiction,
    refused (it was loaded with raw observations, which rl-zoo does not deploy). The consistent
    reward-only pair: tests/test_agents_round5.py."""
    model, venv = _normalized_agent(tmp_path / "hf")
    venv.save(tmp_path / "hf" / "vec_normalize.pkl")
    (tmp_path / "hf" / "config.yml").write_text(
        ZOO_CONFIG.format(normalize="'{''norm_obs'': False, ''norm_reward'': True}'", extra="")
    )
    with pytest.raises(AgentFileError, match="contradict"):
        load_agent(model)


def test_a_config_without_normalize_means_raw_observations_as_in_rl_zoo(tmp_path):
    """rl_zoo3.enjoy applies statistics only where config.yml says normalize."""
    model, venv = _normalized_agent(tmp_path / "hf")
    venv.save(tmp_path / "hf" / "vec_normalize.pkl")
    (tmp_path / "hf" / "config.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - policy\n    - MlpPolicy\n"
    )
    assert load_agent(model).normalization is None


def test_training_env_and_env_kwargs_are_noted(tmp_path):
    model = make_file(tmp_path / "a2c-Pendulum-v1.zip", "A2C", policy_kwargs={"net_arch": [8]})
    (tmp_path / "env_kwargs.yml").write_text("g: 9.81\n")
    (tmp_path / "args.yml").write_text(
        "!!python/object/apply:collections.OrderedDict\n- - - env\n    - Pendulum-v1\n  - - env_kwargs\n    - null\n"
    )
    notes = load_agent(model).warnings
    assert any("Pendulum-v1 with env_kwargs {'g': 9.81}" in note for note in notes), notes


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ("  - - frame_stack\n    - 4\n", "frame_stack"),
        ("  - - env_wrapper\n    - - sb3_contrib.common.wrappers.TimeFeatureWrapper\n", "TimeFeatureWrapper"),
        ("  - - env_wrapper\n    - - gymnasium.wrappers.TransformObservation: {}\n", "TransformObservation"),
        ("  - - vec_env_wrapper\n    - stable_baselines3.common.vec_env.VecFrameStack\n", "VecFrameStack"),
    ],
)
def test_declared_observation_wrappers_are_refused(tmp_path, extra, match):
    model = make_file(tmp_path / "a2c-Pendulum-v1.zip", "A2C", policy_kwargs={"net_arch": [8]})
    (tmp_path / "config.yml").write_text(ZOO_CONFIG.format(normalize="false", extra=extra))
    with pytest.raises(AgentFileError, match=match):
        load_agent(model)


def test_declared_frame_stack_is_exit_2_in_one_line_through_the_cli(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "a2c" / "Pendulum-v1_1"
    (folder / "Pendulum-v1").mkdir(parents=True)
    model = make_file(folder / "Pendulum-v1.zip", "A2C", policy_kwargs={"net_arch": [8]})
    (folder / "Pendulum-v1" / "config.yml").write_text(
        ZOO_CONFIG.format(normalize="false", extra="  - - frame_stack\n    - 2\n")
    )
    monkeypatch.chdir(tmp_path)
    code = sdab_main(["audit", str(model), "--spec", "pendulum-stabilize", "--episodes", "1", "--no-report"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("sdab: error:") and "\n" not in err and "frame_stack" in err


def test_genuine_a2c_config_with_python_tags_loads(tmp_path):
    """rl-zoo's A2C writes its RMSprop class into config.yml (A2C mutates the policy_kwargs dict
    rl-zoo dumps): ``!!python/name:`` tags. They were refused: every zoo A2C agent was unloadable."""
    model = make_file(tmp_path / "a2c-Pendulum-v1.zip", "A2C", policy_kwargs={"net_arch": [8]})
    extra = (
        "  - - policy_kwargs\n    - net_arch:\n      - 8\n"
        "      optimizer_class: !!python/name:torch.optim.rmsprop.RMSprop ''\n"
        "      optimizer_kwargs:\n        alpha: 0.99\n        eps: 1.0e-05\n        weight_decay: 0\n"
    )
    (tmp_path / "config.yml").write_text(ZOO_CONFIG.format(normalize="false", extra=extra))
    assert_acts_like_the_library(model, "A2C", "Pendulum-v1")


def test_time_limit_wrapper_is_a_note(tmp_path):
    model = make_file(tmp_path / "a2c-Pendulum-v1.zip", "A2C", policy_kwargs={"net_arch": [8]})
    extra = "  - - env_wrapper\n    - - gymnasium.wrappers.TimeLimit:\n          max_episode_steps: 100\n"
    (tmp_path / "config.yml").write_text(ZOO_CONFIG.format(normalize="false", extra=extra))
    assert any("TimeLimit" in note for note in load_agent(model).warnings)


def test_hostile_config_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    model = make_file(tmp_path / "a2c-Pendulum-v1.zip", "A2C", policy_kwargs={"net_arch": [8]})
    (tmp_path / "config.yml").write_text(f"!!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(AgentFileError, match="not an rl-zoo config.yml"):
        load_agent(model)
    assert not marker.exists()
    (tmp_path / "config.yml").write_text(f"frame_stack: !!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(AgentFileError, match="frame_stack: <python/object/apply"):
        load_agent(model)
    assert not marker.exists()
    (tmp_path / "config.yml").write_text("a: [" * 100_000)
    with pytest.raises(AgentFileError, match="config.yml"):
        load_agent(model)
    (tmp_path / "config.yml").write_bytes(b"x" * (64 * 1024 + 1))
    with pytest.raises(AgentFileError, match="limit"):
        load_agent(model)


@pytest.mark.parametrize("key", ["frame_stack", "env_wrapper", "normalize"])
def test_yaml_alias_bombs_in_config_are_refused_at_once(tmp_path, key):
    """Nine levels of ten aliases: a 1 KB file standing for 10^9 items (printing it never ends)."""
    model = make_file(tmp_path / "a2c-Pendulum-v1.zip", "A2C", policy_kwargs={"net_arch": [8]})
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    (tmp_path / "config.yml").write_text("\n".join([*lines, f"{key}: *a8", "recursive: &r [*r, *r, *r]"]))
    with pytest.raises(AgentFileError, match="alias"):
        load_agent(model)


# --------------------------------------------------------------------------------------------
# files written by older releases themselves (tests/data/README.md says how)
# --------------------------------------------------------------------------------------------
OLD = Path(__file__).parent / "data"
OLD_FILES = sorted(str(p.relative_to(OLD)) for p in OLD.glob("sb3-*/*.zip"))


def test_old_release_files_are_present():
    assert len(OLD_FILES) >= 5


@pytest.mark.parametrize("name", OLD_FILES)
def test_files_of_older_releases_act_as_those_releases_did(name):
    path = OLD / name
    obs, expected = np.load(path.with_suffix(".obs.npy")), np.load(path.with_suffix(".act.npy"))
    agent = load_agent(path)
    assert agent.sb3_version == name.split("-")[1]
    got = agent.predict(obs)[0]
    assert got.dtype == expected.dtype
    np.testing.assert_array_equal(got, expected)
    if "lunar" not in name:  # with today's environment: its spaces checked against the old file's
        np.testing.assert_array_equal(load_agent(path, gym.make("Pendulum-v1")).predict(obs)[0], expected)


@pytest.mark.parametrize("release", sorted(p.name for p in OLD.glob("sb3-*")))
def test_vecnormalize_of_older_releases_normalizes_as_they_did(release):
    from sdab_verify.loading import load_vecnormalize

    folder = OLD / release
    stats = load_vecnormalize(folder / "vn.pkl", obs_shape=(3,))
    np.testing.assert_array_equal(stats.normalize_obs(np.load(folder / "vn.obs.npy")), np.load(folder / "vn.norm.npy"))


def test_largest_config_parses_in_bounded_time_and_memory(tmp_path):
    """The worst YAML under the cap (empty flow lists: ~400 bytes of objects per input byte)."""

    import subprocess
    import sys

    from sdab_verify.loading.zoo import MAX_CONFIG_BYTES

    (tmp_path / "config.yml").write_text("a: [" + "[]," * ((MAX_CONFIG_BYTES - 10) // 3) + "]\n")
    child = (
        "import sys; from pathlib import Path; from sdab_verify.loading.zoo import companion_files; "
        "companion_files(Path(sys.argv[1]) / 'x.zip', None, []); "
        "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])"
    )
    out = subprocess.run([sys.executable, "-c", child, str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) < 200 * 1024  # KiB; the interpreter alone is ~40 MiB


def test_a_payload_pickle_beside_the_agent_is_refused_and_never_run(tmp_path):
    """Statistics found by the layout go through the restricted unpickler like given ones."""
    from agent_files import payload_bytes

    marker = tmp_path / "ran"
    model = make_file(tmp_path / "ppo-Pendulum-v1.zip", "PPO", policy_kwargs={"net_arch": [8]})
    (tmp_path / "vec_normalize.pkl").write_bytes(payload_bytes(marker))
    with pytest.raises(AgentFileError, match="refused"):
        load_agent(model)
    assert not marker.exists()
