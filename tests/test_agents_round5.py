"""Round 5: what the files beside an agent and inside its statistics decide, against what
``rl_zoo3.enjoy`` / SB3's ``VecNormalize.load`` + ``predict`` would run.

Each test failed before its fix:

* rl-zoo's ``config.yml`` only says *whether* ``vecnormalize.pkl`` is loaded (``if
  hyperparams["normalize"]:``); the pickle's own ``norm_obs`` then decides whether observations are
  normalized. The loader read the config's ``norm_obs: False`` as "raw observations" and skipped the
  statistics even when the pickle normalizes (rl-zoo deploys normalized observations), and it took
  ``normalize: {}`` (falsy: rl-zoo loads nothing) as "normalize";
* statistics SB3 never writes: a non-boolean ``norm_obs`` (SB3's ``if self.norm_obs`` raises on an
  array, the loader normalized), float32/float16 ``obs_rms`` arrays (SB3's ``RunningMeanStd`` is
  float64; the loader computed in float64 and its observations were off SB3's by up to 1e-3);
* PPO/A2C ``use_sde`` both in ``policy_kwargs`` and as the algorithm's attribute: SB3's ``load``
  fails (``got multiple values for keyword argument 'use_sde'``); the loader built a policy.
"""

from __future__ import annotations

import io
import pickle
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

sys.path.insert(0, str(Path(__file__).parent))
from agent_files import with_data  # noqa: E402
from test_loading_differential import BoxEnv, build  # noqa: E402

from sdab_verify.errors import AgentFileError  # noqa: E402
from sdab_verify.loading import load_agent, load_vecnormalize  # noqa: E402

ZOO_CONFIG = """!!python/object/apply:collections.OrderedDict
- - - normalize
    - {normalize}
  - - policy
    - MlpPolicy
"""


def _statistics(path: Path, norm_obs: bool = True, late: dict | None = None, **fields) -> Path:
    """Genuine SB3 statistics with moved means/variances (``fields`` set on the VecNormalize or, as
    ``rms_<name>``, on its ``obs_rms``; ``late`` overrides constructor arguments afterwards)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([BoxEnv]), norm_obs=bool(norm_obs), clip_obs=3.0)
    if norm_obs:  # SB3 keeps no observation statistics otherwise
        venv.obs_rms.mean = np.array([0.3, -0.2, 1.0])
        venv.obs_rms.var = np.array([2.0, 0.5, 3.0])
    for name, value in {**fields, **(late or {})}.items():
        setattr(venv.obs_rms, name[4:], value) if name.startswith("rms_") else setattr(venv, name, value)
    venv.save(path)
    return path


def _sb3_normalized(path: Path, obs: np.ndarray) -> np.ndarray:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize.load(str(path), DummyVecEnv([BoxEnv]))
    venv.training = False
    return venv.normalize_obs(obs)


def _hf_folder(tmp_path: Path, normalize: str | None, norm_obs: bool = True, stats: bool = True) -> Path:
    """A HuggingFace-layout folder: the zip, its statistics, its config.yml."""
    folder = tmp_path / "hf"
    folder.mkdir()
    agent = build(folder / "ppo-Box.zip", "PPO", BoxEnv(), n_steps=8, batch_size=8, policy_kwargs={"net_arch": [8]})
    if stats:
        _statistics(folder / "vec_normalize.pkl", norm_obs=norm_obs)
    if normalize is not None:
        (folder / "config.yml").write_text(ZOO_CONFIG.format(normalize=normalize))
    return agent


# --------------------------------------------------------------------------------------------
# rl-zoo: config.yml says whether the statistics are loaded, the pickle whether they normalize
# --------------------------------------------------------------------------------------------
REWARD_ONLY = "'{''norm_obs'': False, ''norm_reward'': True}'"


def test_a_config_saying_norm_obs_false_over_normalizing_statistics_is_refused(tmp_path):
    """rl_zoo3.enjoy loads the pickle whenever ``normalize`` is truthy and the pickle normalizes:
    the loader audited raw observations where rl-zoo deploys normalized ones."""
    agent = _hf_folder(tmp_path, REWARD_ONLY, norm_obs=True)
    with pytest.raises(AgentFileError, match="norm_obs"):
        load_agent(agent)


def test_a_reward_only_config_with_reward_only_statistics_loads_raw(tmp_path):
    agent = load_agent(_hf_folder(tmp_path, REWARD_ONLY, norm_obs=False))
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    assert agent.normalization is None or not agent.normalization.norm_obs
    np.testing.assert_array_equal(
        agent.predict(obs)[0], sb3.PPO.load(agent.source, device="cpu").predict(obs, deterministic=True)[0]
    )


def test_a_config_saying_normalize_over_non_normalizing_statistics_is_refused(tmp_path):
    with pytest.raises(AgentFileError, match="norm_obs"):
        load_agent(_hf_folder(tmp_path, "true", norm_obs=False))


def test_an_empty_normalize_mapping_loads_no_statistics_as_rl_zoo(tmp_path):
    """``normalize: {}`` is falsy: rl-zoo loads no statistics (the loader applied them)."""
    agent = load_agent(_hf_folder(tmp_path, "{}"))
    assert agent.normalization is None
    assert any("not applied" in note for note in agent.warnings)


def test_normalize_true_applies_the_statistics_exactly(tmp_path):
    agent = load_agent(_hf_folder(tmp_path, "true"))
    obs = np.random.default_rng(1).normal(size=(16, 3)).astype(np.float32) * 3
    np.testing.assert_array_equal(
        agent.normalization.normalize_obs(obs), _sb3_normalized(agent.source.parent / "vec_normalize.pkl", obs)
    )


# --------------------------------------------------------------------------------------------
# Statistics SB3 never writes
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "fields",
    [
        {"norm_obs": np.array([True, False])},
        {"norm_obs": "yes"},
        {"norm_obs": None},
        {"norm_obs": 1},
    ],
    ids=["array", "string", "none", "int"],
)
def test_a_norm_obs_that_is_not_a_boolean_is_refused(fields, tmp_path):
    path = _statistics(tmp_path / "vn.pkl", late=fields)  # set after VecNormalize made its statistics
    with pytest.raises(AgentFileError, match="norm_obs"):
        load_vecnormalize(path, obs_shape=(3,))


@pytest.mark.parametrize("dtype", [np.float32, np.float16, np.int64])
@pytest.mark.parametrize("field", ["rms_mean", "rms_var"])
def test_statistics_not_in_float64_are_refused(field, dtype, tmp_path):
    """SB3's RunningMeanStd is float64; in float32 SB3 normalizes in float32 and the loader's
    float64 observations were off by up to 1e-3 (float16)."""
    value = np.array([0.3, -0.2, 1.0] if field == "rms_mean" else [2.0, 0.5, 3.0], dtype)
    path = _statistics(tmp_path / "vn.pkl", **{field: value})
    with pytest.raises(AgentFileError, match="float64"):
        load_vecnormalize(path, obs_shape=(3,))


def test_numpy_boolean_and_float_fields_still_normalize_like_sb3(tmp_path):
    path = _statistics(
        tmp_path / "vn.pkl", late={"norm_obs": np.bool_(True)}, epsilon=np.float32(1e-3), clip_obs=np.float32(0.7)
    )
    obs = np.random.default_rng(2).normal(size=(32, 3)).astype(np.float32) * 3
    ours = load_vecnormalize(path, obs_shape=(3,)).normalize_obs(obs)
    np.testing.assert_array_equal(ours, _sb3_normalized(path, obs))


# --------------------------------------------------------------------------------------------
# A file SB3's load cannot build
# --------------------------------------------------------------------------------------------
def test_use_sde_both_in_policy_kwargs_and_as_attribute_is_refused_as_sb3_fails(tmp_path):
    src = build(
        tmp_path / "ppo.zip", "PPO", BoxEnv(), n_steps=8, batch_size=8, use_sde=True, policy_kwargs={"net_arch": [8]}
    )

    def both(data: dict) -> dict:
        data["policy_kwargs"] = {"net_arch": [8], "use_sde": True}
        return data

    dst = with_data(src, tmp_path / "both.zip", both)
    with warnings.catch_warnings(), pytest.raises(TypeError, match="multiple values"):
        warnings.simplefilter("ignore")
        sb3.PPO.load(dst, device="cpu")
    with pytest.raises(AgentFileError, match="use_sde"):
        load_agent(dst)
    assert load_agent(src).kind == "ppo"  # the genuine gSDE file


def test_pickled_statistics_fixture_is_genuine(tmp_path):
    """The helper writes what SB3 writes (guards the tests above against a broken fixture)."""
    path = _statistics(tmp_path / "vn.pkl")
    state = pickle.loads(path.read_bytes()).__dict__
    assert state["obs_rms"].mean.dtype == np.float64 and state["norm_obs"] is True


class Float64Observations(BoxEnv):
    """Returns float64 observations for its float32 space (gymnasium's checker only warns)."""

    def reset(self, seed=None, options=None):
        gym.Env.reset(self, seed=seed)
        return self.np_random.normal(size=3) * 1.2345678901234, {}

    def step(self, action):
        return self.np_random.normal(size=3) * 1.2345678901234, 0.0, False, False, {}


def test_float64_observations_are_normalized_from_the_spaces_dtype_as_a_vecenv_does(tmp_path):
    """DummyVecEnv stores observations in its space's dtype (float32) before VecNormalize sees
    them; the loader normalized the float64 values: 613 of 2000 actions were off SB3's in the
    last bits (4.8e-07)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    agent_path = build(tmp_path / "sac.zip", "SAC", BoxEnv(), policy_kwargs={"net_arch": [16]})
    stats = _statistics(tmp_path / "vec_normalize.pkl")
    agent = load_agent(agent_path, Float64Observations())
    assert agent.normalization is not None
    obs64 = np.random.default_rng(0).normal(size=(2000, 3)) * 1.2345678901234
    buffer = np.zeros((len(obs64), 3), np.float32)  # DummyVecEnv's buf_obs
    buffer[:] = obs64
    venv = VecNormalize.load(str(stats), DummyVecEnv([Float64Observations]))
    venv.training = False
    expected = sb3.SAC.load(agent_path, device="cpu").predict(venv.normalize_obs(buffer), deterministic=True)[0]
    np.testing.assert_array_equal(agent.predict(obs64)[0], expected)


@pytest.mark.parametrize("name", ["SACPolicy", "TD3Policy"])
def test_sb3_classes_named_through_sdab_verify_algos_are_refused(name, tmp_path):
    """``sdab_verify.algos`` imports SB3's SACPolicy/TD3Policy: a file naming
    ``sdab_verify.algos.SACPolicy`` loaded as an sdab policy (algo ``sdab:SACPolicy``, kind
    ``sdab``), which the audit and verify treat as acting in normalized actions."""
    import base64

    from agent_files import class_ref

    src = build(tmp_path / "sac.zip", "SAC", BoxEnv(), policy_kwargs={"net_arch": [8]})

    def renamed(data: dict) -> dict:
        blob = base64.b64encode(class_ref("sdab_verify.algos", name)).decode()
        data["policy_class"] = {**data["policy_class"], ":serialized:": blob, "__module__": "sdab_verify.algos"}
        return data

    with pytest.raises(AgentFileError, match="not an sdab-verify policy"):
        load_agent(with_data(src, tmp_path / "alias.zip", renamed), BoxEnv())


# --------------------------------------------------------------------------------------------
# rl-zoo hyperparameter files (sdab train --hyperparams): bad values are one SdabError line
# --------------------------------------------------------------------------------------------
HYPERPARAMS = {
    "n_envs a string": "  n_envs: abc\n",
    "n_envs a list": "  n_envs: [1]\n",
    "n_envs infinite": "  n_envs: .inf\n",
    "n_envs NaN": "  n_envs: .nan\n",
    "n_timesteps past float": "  n_timesteps: " + "9" * 400 + "\n",
    "n_timesteps a long hex": "  n_timesteps: 0x" + "f" * 2000 + "\n",
    "n_timesteps true": "  n_timesteps: true\n",
    "noise_std a string": "  noise_type: normal\n  noise_std: abc\n",
    "noise_std a list": "  noise_type: normal\n  noise_std: [0.1]\n",
    "noise_std negative": "  noise_type: normal\n  noise_std: -0.1\n",
    "noise_type a long hex": "  noise_type: 0x" + "f" * 5000 + "\n",
    "policy_kwargs with **": "  policy_kwargs: \"dict(**{'net_arch': [8]})\"\n",
}


@pytest.mark.parametrize("name", sorted(HYPERPARAMS))
def test_bad_values_in_an_rl_zoo_hyperparameter_file_are_one_line(name, tmp_path):
    from sdab_verify.errors import SdabError
    from sdab_verify.zoo import load_zoo_hyperparams

    path = tmp_path / "sac.yml"
    path.write_text("Pendulum-v1:\n" + HYPERPARAMS[name])
    with pytest.raises(SdabError) as caught:
        load_zoo_hyperparams(path, "Pendulum-v1")
    assert "\n" not in str(caught.value) and len(str(caught.value)) < 400


@pytest.mark.parametrize(
    "normalize", ['"dict(norm_obs=False, norm_reward=True)"', "\"{'norm_obs': False, 'norm_reward': True}\""]
)
def test_rl_zoo_writes_normalize_both_as_a_dict_literal_and_as_dict_call(normalize, tmp_path):
    """rl-zoo's own hyperparams/*.yml write ``normalize: "dict(norm_obs=..., ...)"`` too; it was
    refused as 'not a literal'."""
    from sdab_verify.zoo import load_zoo_hyperparams

    path = tmp_path / "sac.yml"
    path.write_text(f"Pendulum-v1:\n  normalize: {normalize}\n  n_timesteps: 1000\n")
    params, options = load_zoo_hyperparams(path, "Pendulum-v1")
    assert options == {"norm_reward": True} and params["n_timesteps"] == 1000


def test_yaml_1_1_strings_like_1e6_are_still_step_counts(tmp_path):
    """YAML 1.1 reads ``1e6`` (no dot) as a string; rl-zoo users write it, and it was accepted."""
    from sdab_verify.zoo import load_zoo_hyperparams

    path = tmp_path / "sac.yml"
    path.write_text("Pendulum-v1:\n  n_timesteps: 1e6\n  noise_type: normal\n  noise_std: '0.2'\n")
    params, _ = load_zoo_hyperparams(path, "Pendulum-v1")
    assert params["n_timesteps"] == 1_000_000 and params["exploration_std"] == 0.2


# --------------------------------------------------------------------------------------------
# Two layouts at once: which statistics run depends on the tool
# --------------------------------------------------------------------------------------------
def _both_layouts(tmp_path: Path, same: bool, name: str = "vecnormalize.pkl") -> Path:
    """rl-zoo's ``<stem>/vecnormalize.pkl`` and HuggingFace's flat ``vec_normalize.pkl`` for one zip
    (``rl_zoo3.load_from_hub`` writes the first, a snapshot download holds the second, never both)."""
    folder = tmp_path / "run"
    (folder / "agent").mkdir(parents=True)
    agent = build(folder / "agent.zip", "SAC", BoxEnv(), policy_kwargs={"net_arch": [8]})
    _statistics(folder / "agent" / "vecnormalize.pkl")
    if same:
        (folder / "vec_normalize.pkl").write_bytes((folder / "agent" / "vecnormalize.pkl").read_bytes())
    else:
        _statistics(folder / "vec_normalize.pkl", rms_mean=np.array([5.0, 5.0, 5.0]))
    return agent


def test_different_statistics_in_both_layouts_are_refused_as_ambiguous(tmp_path):
    """rl_zoo3.enjoy applies ``<stem>/vecnormalize.pkl``, a HuggingFace user ``vec_normalize.pkl``:
    the loader silently took the first, so an audit could pass the statistics one tool runs while
    the other deploys different ones."""
    with pytest.raises(AgentFileError, match="ambiguous"):
        load_agent(_both_layouts(tmp_path, same=False))


def test_identical_statistics_in_both_layouts_load(tmp_path):
    agent = load_agent(_both_layouts(tmp_path, same=True))
    assert agent.normalization is not None


def test_different_configs_in_both_layouts_are_refused_as_ambiguous(tmp_path):
    folder = tmp_path / "run"
    (folder / "agent").mkdir(parents=True)
    agent = build(folder / "agent.zip", "SAC", BoxEnv(), policy_kwargs={"net_arch": [8]})
    (folder / "agent" / "config.yml").write_text(ZOO_CONFIG.format(normalize="false"))
    (folder / "config.yml").write_text(ZOO_CONFIG.format(normalize="true"))
    _statistics(folder / "vec_normalize.pkl")
    with pytest.raises(AgentFileError, match="ambiguous"):
        load_agent(agent)


# --------------------------------------------------------------------------------------------
# Genuine files of stable-baselines3 0.11, 1.0 and 1.5 (tests/data_round5/sb3-0.11-1.0-1.5/README.md)
# --------------------------------------------------------------------------------------------
OLD = Path(__file__).parent / "data_round5" / "sb3-0.11-1.0-1.5"
OLD_SHARED = ("1.0-a2c-sde", "1.0-ppo-sde-squash")
OLD_FILES = sorted(p.stem for p in OLD.glob("*.zip") if p.stem not in OLD_SHARED)


def _old_env(name: str):
    return gym.make("LunarLander-v3", continuous=True) if "lunar" in name else gym.make("Pendulum-v1")


@pytest.mark.parametrize("name", OLD_FILES)
@pytest.mark.parametrize("with_env", [False, True], ids=["file", "env"])
def test_sb3_1_0_and_1_5_files_act_as_that_release_did(name, with_env):
    obs, expected = np.load(OLD / f"{name}.obs.npy"), np.load(OLD / f"{name}.act.npy")
    agent = load_agent(OLD / f"{name}.zip", _old_env(name) if with_env else None)
    got = agent.predict(obs)[0]
    assert got.dtype == expected.dtype and got.shape == expected.shape
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("name", OLD_SHARED)
def test_sb3_before_1_8_shared_on_policy_layers_are_refused_saying_so(name):
    """SB3 < 1.8 read an on-policy ``net_arch=[8]`` as a layer shared by actor and critic
    (``mlp_extractor.shared_net``); the refusal said 'the metadata implies 90 parameters but
    policy.pth stores 58', as if the file were corrupt."""
    with pytest.raises(AgentFileError, match="SB3 < 1.8.*shared"):
        load_agent(OLD / f"{name}.zip")


@pytest.mark.parametrize("name", sorted(p.stem for p in OLD.glob("*.pkl")))
def test_statistics_of_sb3_0_11_and_1_0_normalize_as_those_releases_did(name):
    obs, expected = np.load(OLD / f"{name}.obs.npy"), np.load(OLD / f"{name}.norm.npy")
    got = load_vecnormalize(OLD / f"{name}.pkl", obs_shape=(3,)).normalize_obs(obs)
    assert got.dtype == expected.dtype
    np.testing.assert_array_equal(got, expected)


SETTINGS = [
    "true",
    "false",
    "{}",
    "0",
    "1",
    "''",
    "'false'",
    REWARD_ONLY,
    "'{''norm_obs'': True}'",
    "'dict(norm_obs=False, norm_reward=True)'",
    "'dict(norm_obs=True)'",
    "{norm_obs: false}",
    "{norm_obs: true, norm_reward: false}",
    "[]",
    "null",
]


@pytest.fixture(scope="module")
def zoo_agent(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("zoo-settings")
    return build(folder / "agent.zip", "SAC", BoxEnv(), policy_kwargs={"net_arch": [8]})


@pytest.mark.parametrize("norm_obs", [True, False])
@pytest.mark.parametrize("setting", SETTINGS)
def test_every_normalize_setting_runs_as_rl_zoo_or_is_refused(setting, norm_obs, zoo_agent, tmp_path):
    """rl_zoo3.enjoy: ``if hyperparams["normalize"]: VecNormalize.load(...)``, whose own norm_obs
    then decides. The loader must normalize exactly when rl-zoo does, or refuse."""
    import yaml

    folder = tmp_path / "run"
    (folder / "agent").mkdir(parents=True)
    agent_path = folder / "agent.zip"
    agent_path.write_bytes(zoo_agent.read_bytes())
    _statistics(folder / "agent" / "vecnormalize.pkl", norm_obs=norm_obs)
    (folder / "agent" / "config.yml").write_text(ZOO_CONFIG.format(normalize=setting))
    rl_zoo_loads = bool(yaml.safe_load(f"x: {setting}")["x"])
    rl_zoo_normalizes = rl_zoo_loads and norm_obs
    try:
        agent = load_agent(agent_path)
    except AgentFileError as err:
        assert "\n" not in str(err)
        return
    normalizes = agent.normalization is not None and agent.normalization.norm_obs
    assert normalizes == rl_zoo_normalizes, (setting, norm_obs)


@pytest.mark.parametrize("missing", ["norm_obs", "clip_obs", "epsilon"])
def test_statistics_missing_a_field_sb3_normalizes_with_are_refused(missing, tmp_path):
    """Every SB3 release's VecNormalize pickles norm_obs, clip_obs and epsilon; without one SB3's
    ``normalize_obs`` fails (AttributeError) and the loader made up a default (10.0, 1e-8, True).
    Found by a differential fuzz of flipped bytes against SB3's own load."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([BoxEnv]))
    delattr(venv, missing)
    venv.save(tmp_path / "vn.pkl")
    with pytest.raises(AttributeError):
        loaded = VecNormalize.load(str(tmp_path / "vn.pkl"), DummyVecEnv([BoxEnv]))
        loaded.normalize_obs(np.zeros((1, 3), np.float32))
    with pytest.raises(AgentFileError, match=missing):
        load_vecnormalize(tmp_path / "vn.pkl", obs_shape=(3,))


def test_an_array_state_of_an_unknown_version_is_refused(tmp_path):
    """numpy refuses ``ndarray`` pickle states other than versions 0 and 1; the restricted
    unpickler ignored the version."""
    path = _statistics(tmp_path / "vn.pkl")
    state = b"R\x94(K\x01"  # REDUCE, MEMOIZE, MARK, BININT1 1: an array state's version
    assert state in path.read_bytes()
    path.write_bytes(path.read_bytes().replace(state, b"R\x94(K\xb2"))
    with pytest.raises(AgentFileError, match="version"):
        load_vecnormalize(path, obs_shape=(3,))


# --------------------------------------------------------------------------------------------
# policy.pth: what torch materializes must be what the archive stores
# --------------------------------------------------------------------------------------------
def _altered_external_attributes(policy_pth: bytes) -> bytes:
    """policy.pth with one storage record's central-directory external attributes marking it an
    MS-DOS directory (0x10; Python's zipfile ignores them, torch's miniz reader reads no data)."""
    import zipfile as zf

    names = [i.filename for i in zf.ZipFile(io.BytesIO(policy_pth)).infolist() if "/data/" in i.filename]
    name = names[1].encode()
    blob = bytearray(policy_pth)
    position = next(
        i for i in range(len(blob)) if blob[i : i + 4] == b"PK\x01\x02" and blob[i + 46 : i + 46 + len(name)] == name
    )
    blob[position + 38] |= 0x10  # external file attributes, low byte: FILE_ATTRIBUTE_DIRECTORY
    return bytes(blob)


def test_a_storage_record_torch_reads_as_uninitialized_memory_is_refused(tmp_path):
    """Found by a differential fuzz of flipped bytes against SB3's own load: one byte in the
    external attributes of a storage record's central-directory entry (the directory bit), which
    Python's zipfile ignores, made torch return *uninitialized memory* for that weight (other values on every load,
    for the audit and for SB3 alike), with nothing raised; the loader loaded it."""
    from agent_files import write_zip, zip_members

    src = build(tmp_path / "ppo.zip", "PPO", BoxEnv(), n_steps=8, batch_size=8, policy_kwargs={"net_arch": [8]})
    members = zip_members(src)
    members["policy.pth"] = _altered_external_attributes(members["policy.pth"])
    altered = write_zip(tmp_path / "altered.zip", members)
    with pytest.raises(AgentFileError, match="not what the archive stores"):
        load_agent(altered)
    assert load_agent(src).kind == "ppo"


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["SAC", "PPO"])
def test_flipped_files_both_loaders_read_act_the_same(algo, tmp_path):
    """The differential fuzz that found the uninitialized-memory weights: one byte of ``data``
    (a base64 character) or of ``policy.pth`` changed at random, each file loaded by the loader and
    by SB3's own ``load`` + ``predict``; where both load, the actions must be equal bit for bit.
    (SB3's load unpickles these files: they are made here from a benign one, one byte apart.)"""
    import random

    from agent_files import write_zip, zip_members

    extra = {"n_steps": 8, "batch_size": 8} if algo == "PPO" else {}
    src = build(tmp_path / "a.zip", algo, BoxEnv(), policy_kwargs={"net_arch": [8]}, **extra)
    members, rng = zip_members(src), random.Random(0)
    obs = np.random.default_rng(0).normal(size=(32, 3)).astype(np.float32) * 3
    alphabet = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/"
    both = 0
    for _ in range(400):
        name = rng.choice(["data", "data", "policy.pth"])
        blob = bytearray(members[name])
        blob[rng.randrange(len(blob))] = rng.choice(alphabet) if name == "data" else rng.randrange(256)
        path = write_zip(tmp_path / "m.zip", {**members, name: bytes(blob)})
        actions = _actions_of_both_loaders(path, getattr(sb3, algo), obs)
        if actions is None:
            continue
        ours, expected = actions
        both += 1
        assert ours.dtype == expected.dtype
        np.testing.assert_array_equal(ours, expected)
    assert both > 100


def _actions_of_both_loaders(path, algo_class, obs) -> tuple | None:
    """(ours, SB3's) deterministic actions on ``obs`` for the file, or None where either refuses it."""
    try:
        ours = load_agent(path).predict(obs)[0]
    except AgentFileError:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            expected = algo_class.load(path, device="cpu").predict(obs, deterministic=True)[0]
    except Exception:  # noqa: BLE001 - SB3 cannot load it: nothing to compare
        return None
    return ours, expected


def test_a_big_endian_policy_pth_loads_with_its_weights(tmp_path):
    """torch.save on a big-endian machine writes ``byteorder: big`` and big-endian records; torch
    swaps them on load, and the storage check compares the swapped-back bytes (no false refusal)."""
    import zipfile as zf

    from agent_files import write_zip, zip_members

    src = build(tmp_path / "sac.zip", "SAC", BoxEnv(), policy_kwargs={"net_arch": [8]})
    members = zip_members(src)
    inner = zf.ZipFile(io.BytesIO(members["policy.pth"]))
    out = io.BytesIO()
    with zf.ZipFile(out, "w") as archive:
        for info in inner.infolist():
            data = inner.read(info)
            if info.filename.endswith("/byteorder"):
                data = b"big"
            elif "/data/" in info.filename:  # every tensor here is float32
                data = np.frombuffer(data, "<f4").astype(">f4").tobytes()
            archive.writestr(info, data)
    members["policy.pth"] = out.getvalue()
    swapped = write_zip(tmp_path / "big.zip", members)
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    np.testing.assert_array_equal(load_agent(swapped).predict(obs)[0], load_agent(src).predict(obs)[0])


@pytest.mark.slow
def test_every_zip_header_byte_of_policy_pth_both_loaders_read_acts_the_same(tmp_path):
    """Each byte of every local and central-directory header of ``policy.pth`` set to 0x00, 0x10
    and 0xff in turn (~4800 files); where the loader and SB3's own ``load`` + ``predict`` both read
    the file, the actions are equal. Before the storage check, 4 of them (the directory bit in a
    record's external attributes) gave uninitialized weights."""
    from agent_files import write_zip, zip_members

    src = build(tmp_path / "a.zip", "SAC", BoxEnv(), policy_kwargs={"net_arch": [8]})
    members = zip_members(src)
    pth = members["policy.pth"]
    obs = np.random.default_rng(0).normal(size=(16, 3)).astype(np.float32) * 3
    heads = [
        (i, 46 if pth[i + 2 : i + 4] == b"\x01\x02" else 30)
        for i in range(len(pth) - 4)
        if pth[i : i + 2] == b"PK" and pth[i + 2 : i + 4] in (b"\x01\x02", b"\x03\x04")
    ]
    both = 0
    for start, size in heads:
        for offset in range(4, size):
            for value in (0x00, 0x10, 0xFF):
                blob = bytearray(pth)
                blob[start + offset] = value
                path = write_zip(tmp_path / "m.zip", {**members, "policy.pth": bytes(blob)})
                actions = _actions_of_both_loaders(path, sb3.SAC, obs)
                if actions is None:
                    continue
                ours, expected = actions
                both += 1
                np.testing.assert_array_equal(ours, expected, err_msg=f"header at {start}, byte {offset} = {value}")
    assert both > 1000
