"""Safe loading of agent files: real SB3 zips load and act like SB3's own ``load``; crafted,
corrupt, oversized and old-gym-layout zips are loaded or refused without running their pickles."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import pickle
import pickletools
import struct
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

from agent_files import (  # noqa: E402
    OLD_NAMES,
    ImportRecorder,
    Payload,
    flip_member_byte,
    old_gym_zip,
    payload_bytes,
    rewrite_pickle_strings,
    with_data,
    write_zip,
    zip_members,
)
from gymnasium import spaces  # noqa: E402

from sdab_verify.errors import AgentFileError  # noqa: E402
from sdab_verify.loading import (  # noqa: E402
    ZipLimits,
    load_agent,
    load_vecnormalize,
    pickled_global,
    restricted_loads,
)

PENDULUM_OBS = spaces.Box(np.array([-1, -1, -8], np.float32), np.array([1, 1, 8], np.float32), dtype=np.float32)
PENDULUM_ACT = spaces.Box(-2.0, 2.0, (1,), np.float32)


@pytest.fixture
def gym_blocker():
    recorder = ImportRecorder()
    sys.meta_path.insert(0, recorder)
    try:
        yield recorder
    finally:
        sys.meta_path.remove(recorder)


# --------------------------------------------------------------------------------------------
# real agents (tiny networks, never trained: loading is what is tested)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env():
    environment = gym.make("Pendulum-v1")
    yield environment
    environment.close()


@pytest.fixture(scope="module")
def agents(tmp_path_factory, env):
    from stable_baselines3 import PPO, SAC, TD3

    folder = tmp_path_factory.mktemp("agents")
    paths = {}
    for name, cls, extra in (
        ("sac", SAC, {"buffer_size": 10}),
        ("td3", TD3, {"buffer_size": 10}),
        ("ppo", PPO, {"n_steps": 16, "batch_size": 16}),
        ("sac_relu", SAC, {"buffer_size": 10}),
    ):
        kwargs = {"net_arch": [8]}
        if name == "sac_relu":
            kwargs["activation_fn"] = torch.nn.ReLU  # makes SB3 cloudpickle the whole policy_kwargs
        model = cls("MlpPolicy", env, policy_kwargs=kwargs, seed=0, device="cpu", **extra)
        paths[name] = folder / f"{name}.zip"
        model.save(paths[name])
    return paths


def sb3_actions(path: Path, obs: np.ndarray) -> np.ndarray:
    """SB3's own load on a file this test created (trusted) -- the reference behaviour."""
    from stable_baselines3 import PPO, SAC, TD3

    cls = {"sac": SAC, "td3": TD3, "ppo": PPO, "sac_relu": SAC}[path.stem.split("-")[0]]
    return cls.load(path, device="cpu").predict(obs, deterministic=True)[0]


OBS = np.random.default_rng(0).uniform(-1, 1, (16, 3)).astype(np.float32) * np.array([1, 1, 8], np.float32)


# --------------------------------------------------------------------------------------------
# loads, and acts exactly like SB3's own load
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["sac", "td3", "ppo", "sac_relu"])
def test_rebuilt_policy_matches_sb3_load(agents, env, name):
    agent = load_agent(agents[name], env)
    actions, state = agent.predict(OBS, deterministic=True)
    assert state is None
    assert actions.dtype == np.float32 and actions.shape == (16, 1)
    np.testing.assert_array_equal(actions, sb3_actions(agents[name], OBS))
    single, _ = agent.predict(OBS[0])
    np.testing.assert_allclose(single, actions[0], rtol=1e-5)  # batched matmul rounds differently
    assert agent.sb3_version == sb3.__version__
    assert ":serialized:" not in json.dumps(agent.data)
    assert agent.sha256 == hashlib.sha256(agents[name].read_bytes()).hexdigest()


def test_algorithm_names_come_from_the_allowlist(agents, env):
    assert load_agent(agents["sac"], env).algo == "SAC"
    assert load_agent(agents["td3"], env).policy_class == "stable_baselines3.td3.policies.TD3Policy"
    assert load_agent(agents["ppo"], env).algo == "PPO/A2C"


def test_spaces_rebuilt_from_readable_fields_without_env(agents):
    agent = load_agent(agents["sac"])
    assert agent.observation_space == PENDULUM_OBS and agent.action_space == PENDULUM_ACT
    np.testing.assert_array_equal(agent.predict(OBS)[0], sb3_actions(agents["sac"], OBS))


def test_mismatched_environment_is_refused(agents):
    eight = spaces.Box(-np.inf, np.inf, (8,), np.float32)
    with pytest.raises(AgentFileError, match=r"observation_space: agent expects shape \(3,\)"):
        load_agent(agents["sac"], observation_space=eight, action_space=PENDULUM_ACT)
    with pytest.raises(AgentFileError, match="action_space.low differs"):
        load_agent(agents["sac"], observation_space=PENDULUM_OBS, action_space=spaces.Box(-1.0, 1.0, (1,), np.float32))


def test_observation_bound_differences_are_warnings(agents):
    wider = spaces.Box(-10.0, 10.0, (3,), np.float32)
    agent = load_agent(agents["sac"], observation_space=wider, action_space=PENDULUM_ACT)
    assert any("observation_space.low differs" in w for w in agent.warnings)


# --------------------------------------------------------------------------------------------
# zips in the layout of older SB3/gym releases (pickled spaces reference `gym`, not installed)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["sac", "td3", "ppo"])
def test_old_gym_layout_loads_without_importing_gym(agents, env, tmp_path, gym_blocker, name):
    path = old_gym_zip(agents[name], tmp_path / f"{name}-oldgym.zip", old_net_arch=name == "ppo")
    blob = base64.b64decode(json.loads(zip_members(path)["data"])["observation_space"][":serialized:"])
    assert "gym.spaces.box" in [arg for _op, arg, _pos in pickletools.genops(blob) if isinstance(arg, str)]
    # control: unpickling this blob, as SB3's load does, needs the old gym package
    import cloudpickle

    with pytest.raises(ImportError):
        cloudpickle.loads(blob)
    assert gym_blocker.attempts, "the control must reach the import of gym"
    gym_blocker.attempts.clear()

    agent = load_agent(path, env)
    assert gym_blocker.attempts == [] and "gym" not in sys.modules
    assert agent.sb3_version == "1.6.2"
    np.testing.assert_array_equal(agent.predict(OBS)[0], sb3_actions(agents[name], OBS))
    assert load_agent(path).action_space == PENDULUM_ACT  # rebuilt from readable fields alone


# --------------------------------------------------------------------------------------------
# crafted pickle payloads: loaded or refused, never run
# --------------------------------------------------------------------------------------------
def test_payload_is_live(tmp_path):
    """Control for the tests below: this payload does run when unpickled normally."""
    marker = tmp_path / "control"
    pickle.loads(payload_bytes(marker))
    assert marker.read_text() == "payload ran"


def test_payload_as_policy_class_is_refused(agents, env, tmp_path):
    marker = tmp_path / "marker"

    def edit(data):
        data["policy_class"][":serialized:"] = base64.b64encode(payload_bytes(marker)).decode()
        return data

    path = with_data(agents["sac"], tmp_path / "evil.zip", edit)
    with pytest.raises(AgentFileError, match="not a plain class reference"):
        load_agent(path, env)
    assert not marker.exists()


def test_payloads_in_other_entries_are_never_decoded(agents, env, tmp_path):
    marker = tmp_path / "marker"
    blob = base64.b64encode(payload_bytes(marker)).decode()

    def edit(data):
        data["observation_space"][":serialized:"] = blob
        data["action_space"][":serialized:"] = blob
        data["lr_schedule"] = {":type:": "<class 'function'>", ":serialized:": blob}
        return data

    agent = load_agent(with_data(agents["sac"], tmp_path / "evil.zip", edit), env)
    np.testing.assert_array_equal(agent.predict(OBS)[0], sb3_actions(agents["sac"], OBS))
    assert not marker.exists()

    def kwargs_edit(data):  # SB3's load builds the policy from this blob: refused, never run
        data["policy_kwargs"] = {":type:": "<class 'dict'>", ":serialized:": blob, "net_arch": [8]}
        return data

    with pytest.raises(AgentFileError, match="pickled value cannot be read as plain data"):
        load_agent(with_data(agents["sac"], tmp_path / "evil-kwargs.zip", kwargs_edit), env)
    assert not marker.exists()


def test_bare_reference_outside_allowlist_is_refused(agents, env, tmp_path):
    import os

    assert pickled_global(pickle.dumps(os.system)) == ("posix" if os.name == "posix" else "nt", "system")

    def edit(data):
        data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(os.system)).decode()
        data["policy_class"]["__module__"] = os.system.__module__
        return data

    with pytest.raises(AgentFileError, match="is not supported"):
        load_agent(with_data(agents["sac"], tmp_path / "evil.zip", edit), env)


def test_inconsistent_policy_class_fields_are_refused(agents, env, tmp_path):
    def edit(data):
        data["policy_class"]["__module__"] = "stable_baselines3.td3.policies"
        return data

    with pytest.raises(AgentFileError, match="inconsistent"):
        load_agent(with_data(agents["sac"], tmp_path / "x.zip", edit), env)


def test_unsupported_policy_kwargs_object_is_refused(agents, env, tmp_path):
    def edit(data):
        data["policy_kwargs"]["features_extractor_class"] = "<class 'evil.Extractor'>"
        return data

    with pytest.raises(AgentFileError, match="features_extractor_class"):
        load_agent(with_data(agents["sac_relu"], tmp_path / "x.zip", edit), env)


@pytest.mark.parametrize("how", ["raw pickle", "torch.save"])
def test_payload_as_policy_pth_is_refused(agents, env, tmp_path, how):
    marker = tmp_path / "marker"
    members = zip_members(agents["sac"])
    if how == "raw pickle":
        members["policy.pth"] = payload_bytes(marker)
    else:
        buffer = io.BytesIO()
        torch.save({"actor.mu.weight": Payload(marker)}, buffer)
        members["policy.pth"] = buffer.getvalue()
        control = tmp_path / "control"
        live = io.BytesIO()
        torch.save({"w": Payload(control)}, live)
        torch.load(io.BytesIO(live.getvalue()), weights_only=False)  # control: the payload is live
        assert control.exists()
    with pytest.raises(AgentFileError, match="weights-only"):
        load_agent(write_zip(tmp_path / "evil.zip", members), env)
    assert not marker.exists()


def test_non_finite_weights_are_refused(agents, env, tmp_path):
    members = zip_members(agents["sac"])
    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    next(iter(state.values())).view(-1)[0] = float("nan")
    buffer = io.BytesIO()
    torch.save(state, buffer)
    members["policy.pth"] = buffer.getvalue()
    with pytest.raises(AgentFileError, match="NaN or inf"):
        load_agent(write_zip(tmp_path / "nan.zip", members), env)


def test_weights_for_another_architecture_are_refused(agents, env, tmp_path):
    members = zip_members(agents["sac"])
    members["policy.pth"] = zip_members(agents["td3"])["policy.pth"]
    with pytest.raises(AgentFileError, match="does not match SACPolicy"):
        load_agent(write_zip(tmp_path / "mixed.zip", members), env)


# --------------------------------------------------------------------------------------------
# corrupt, truncated, missing, oversized: one line, exit code 2
# --------------------------------------------------------------------------------------------
def assert_one_line(err: AgentFileError) -> None:
    assert err.exit_code == 2
    assert "\n" not in str(err) and 0 < len(str(err)) < 600


def corrupt_variants(src: Path, folder: Path) -> dict[str, Path]:
    whole = src.read_bytes()
    members = zip_members(src)
    out = {
        "missing": folder / "does-not-exist.zip",
        "empty": folder / "empty.zip",
        "not a zip": folder / "random.zip",
        "truncated": folder / "truncated.zip",
        "bad crc": folder / "crc.zip",
        "no data": write_zip(folder / "nodata.zip", {k: v for k, v in members.items() if k != "data"}),
        "no policy": write_zip(folder / "nopolicy.zip", {k: v for k, v in members.items() if k != "policy.pth"}),
        "data not json": write_zip(folder / "badjson.zip", {**members, "data": b"{not json"}),
        "data not object": write_zip(folder / "list.zip", {**members, "data": b"[1, 2]"}),
        "policy garbage": write_zip(folder / "garbage.zip", {**members, "policy.pth": b"\x00" * 100}),
    }
    out["empty"].write_bytes(b"")
    out["not a zip"].write_bytes(np.random.default_rng(1).bytes(4096))
    out["truncated"].write_bytes(whole[: len(whole) * 6 // 10])
    out["bad crc"].write_bytes(flip_member_byte(whole, src, "data"))
    return out


def test_corrupt_files_give_one_line_errors(agents, env, tmp_path):
    for label, path in corrupt_variants(agents["sac"], tmp_path).items():
        with pytest.raises(AgentFileError) as info:
            load_agent(path, env)
        assert_one_line(info.value)
        assert str(path) in str(info.value) or label in ("data not json", "data not object", "policy garbage"), label


def test_duplicate_member_is_refused(agents, env, tmp_path):
    members = zip_members(agents["sac"])
    path = tmp_path / "dup.zip"
    with zipfile.ZipFile(path, "w") as archive, pytest.warns(UserWarning, match="Duplicate"):
        for name, blob in members.items():
            archive.writestr(name, blob)
        archive.writestr("policy.pth", members["policy.pth"])
    with pytest.raises(AgentFileError, match="twice"):
        load_agent(path, env)


def test_zip_bomb_is_refused_before_decompressing(agents, env, tmp_path):
    members = zip_members(agents["sac"])
    members["data"] = b" " * (64 * 1024 * 1024)  # 64 MiB that deflates to ~64 KiB
    path = write_zip(tmp_path / "bomb.zip", members, compression=zipfile.ZIP_DEFLATED)
    assert path.stat().st_size < 1024 * 1024
    with pytest.raises(AgentFileError, match="over the 4194304-byte limit") as info:
        load_agent(path, env)
    assert_one_line(info.value)


def test_lying_size_header_is_caught(agents, env, tmp_path):
    members = zip_members(agents["sac"])
    members["data"] = members["data"] + b" " * 100_000
    path = write_zip(tmp_path / "liar.zip", members, compression=zipfile.ZIP_DEFLATED)
    blob = bytearray(path.read_bytes())
    real = struct.pack("<I", len(members["data"]))
    small = struct.pack("<I", 1000)
    assert blob.count(real) >= 2  # local header and central directory record
    path.write_bytes(bytes(blob).replace(real, small))
    with pytest.raises(AgentFileError) as info:
        load_agent(path, env, limits=ZipLimits(max_data_bytes=2000))
    assert_one_line(info.value)


def test_size_limits_are_configurable(agents, env):
    with pytest.raises(AgentFileError, match="policy.pth.*over the 1000-byte limit"):
        load_agent(agents["sac"], env, limits=ZipLimits(max_weights_bytes=1000))
    with pytest.raises(AgentFileError, match="exceeds the 100-byte limit"):
        load_agent(agents["sac"], env, limits=ZipLimits(max_file_bytes=100))


# --------------------------------------------------------------------------------------------
# vecnormalize.pkl through the restricted unpickler
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vecnormalize(tmp_path_factory):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    venv.seed(0)
    venv.reset()
    for _ in range(20):
        venv.step(np.array([venv.action_space.sample()]))
    path = tmp_path_factory.mktemp("vn") / "vecnormalize.pkl"
    venv.save(path)
    return path, venv


def test_vecnormalize_stats_match_sb3(vecnormalize):
    path, venv = vecnormalize
    stats = load_vecnormalize(path, obs_shape=(3,))
    np.testing.assert_array_equal(stats.obs_mean, venv.obs_rms.mean)
    np.testing.assert_array_equal(stats.obs_var, venv.obs_rms.var)
    assert stats.ret_var == float(venv.ret_rms.var) and stats.clip_obs == venv.clip_obs
    assert type(stats.obs_mean) is np.ndarray
    np.testing.assert_array_equal(stats.normalize_obs(OBS), venv.normalize_obs(OBS))


def test_agent_predicts_on_normalized_observations(agents, env, vecnormalize):
    path, venv = vecnormalize
    agent = load_agent(agents["sac"], env, vecnormalize=path)
    expected = sb3_actions(agents["sac"], venv.normalize_obs(OBS))
    np.testing.assert_array_equal(agent.predict(OBS)[0], expected)


def test_vecnormalize_in_old_numpy_and_gym_names(vecnormalize, tmp_path, gym_blocker):
    path, venv = vecnormalize
    old = tmp_path / "old.pkl"
    old.write_bytes(rewrite_pickle_strings(path.read_bytes(), OLD_NAMES))
    assert b"numpy.core.multiarray" in old.read_bytes() and b"gym.spaces.box" in old.read_bytes()
    stats = load_vecnormalize(old, obs_shape=(3,))
    np.testing.assert_array_equal(stats.obs_mean, venv.obs_rms.mean)
    assert gym_blocker.attempts == []


def test_vecnormalize_shape_mismatch_is_refused(vecnormalize):
    with pytest.raises(AgentFileError, match="shape"):
        load_vecnormalize(vecnormalize[0], obs_shape=(8,))


def _evil_vecnormalize(venv, marker: Path, where: str) -> bytes:
    """The real VecNormalize pickled with a payload in place of its observation mean."""
    original = venv.obs_rms.mean
    venv.obs_rms.mean = Payload(marker) if where == "mean" else np.array([Payload(marker), 1.0, 2.0], dtype=object)
    try:
        return pickle.dumps(venv)
    finally:
        venv.obs_rms.mean = original


@pytest.mark.parametrize("where", ["root", "mean", "object array", "os.system"])
def test_vecnormalize_payloads_are_refused(vecnormalize, tmp_path, where):
    import os

    marker = tmp_path / "marker"
    path = tmp_path / "evil.pkl"
    if where == "root":
        path.write_bytes(payload_bytes(marker))
    elif where == "os.system":
        path.write_bytes(pickle.dumps(os.system))
    else:
        path.write_bytes(_evil_vecnormalize(vecnormalize[1], marker, where))
    with pytest.raises(AgentFileError, match="refused|not allowed") as info:
        load_vecnormalize(path)
    assert_one_line(info.value)
    assert not marker.exists()


def test_vecnormalize_corrupt_or_missing(vecnormalize, tmp_path):
    truncated = tmp_path / "t.pkl"
    truncated.write_bytes(vecnormalize[0].read_bytes()[:300])
    for path in (truncated, tmp_path / "missing.pkl"):
        with pytest.raises(AgentFileError) as info:
            load_vecnormalize(path)
        assert_one_line(info.value)
    with pytest.raises(AgentFileError, match="not a pickled VecNormalize"):
        restricted = tmp_path / "array.pkl"
        restricted.write_bytes(pickle.dumps(np.arange(3.0)))
        load_vecnormalize(restricted)


def test_restricted_unpickler_rebuilds_plain_arrays_only(tmp_path):
    array = np.arange(6, dtype=np.float32).reshape(2, 3)
    for protocol in (3, 4, 5):
        loaded = restricted_loads(pickle.dumps(array, protocol=protocol))
        rebuilt = loaded.to_array() if hasattr(loaded, "to_array") else loaded
        assert type(rebuilt) is np.ndarray and rebuilt.dtype == np.float32
        np.testing.assert_array_equal(rebuilt, array)
    record = restricted_loads(pickle.dumps(np.array(["a", 1], dtype=object)))
    with pytest.raises(pickle.UnpicklingError, match="not allowed"):
        record.to_array()
    with pytest.raises(AgentFileError, match="not allowed"):  # protocol 2 encodes bytes via _codecs
        restricted_loads(pickle.dumps(Payload(tmp_path / "marker"), protocol=2))
    assert not (tmp_path / "marker").exists()


class _HugeShapeArray:
    """Pickles as numpy's own array reconstruction with a shape of two huge integers and no data."""

    def __init__(self, side: int) -> None:
        self.side = side

    def __reduce__(self):
        from numpy.core import multiarray  # numpy 2 pickles it under numpy._core

        return (
            multiarray._reconstruct,
            (np.ndarray, (0,), b"b"),
            (1, (self.side, self.side), np.dtype("f8"), False, b""),
        )


def test_array_shapes_are_bounded_before_their_size_is_computed():
    """The size of a pickled shape was computed with exact integers first: two 12-million-bit
    dimensions (3 MB of pickle) took ~9 s of big-integer multiplication before the refusal."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        blob = pickle.dumps(_HugeShapeArray(2**64))
    with pytest.raises(pickle.UnpicklingError, match="dimension"):
        restricted_loads(blob).to_array()


def test_dqn_on_a_discrete_env(tmp_path):
    from stable_baselines3 import DQN

    cartpole = gym.make("CartPole-v1")
    path = tmp_path / "dqn.zip"
    model = DQN("MlpPolicy", cartpole, policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0, device="cpu")
    model.save(path)
    obs = np.random.default_rng(2).normal(size=(32, 4)).astype(np.float32)
    agent = load_agent(path, cartpole)
    assert agent.algo == "DQN"
    expected = DQN.load(path, device="cpu").predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(agent.predict(obs)[0], expected)
    assert load_agent(path).action_space == spaces.Discrete(2)
    with pytest.raises(AgentFileError, match="3 discrete actions|2 discrete actions"):
        load_agent(path, observation_space=cartpole.observation_space, action_space=spaces.Discrete(3))
