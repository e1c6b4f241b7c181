"""Round 6: what SB3's own ``load`` applies from an agent zip besides ``policy.pth`` and the
readable fields, against what the loader (and so ``sdab audit``) runs.

Each test failed before its fix:

* ``pytorch_variables.pth`` (``tensors.pth`` before SB3 0.9): SB3's ``load`` writes each entry into
  the model by name *after* the weights (``recursive_setattr(model, name + ".data", value)``); SB3
  saves only the entropy coefficient there (``log_ent_coef`` / ``ent_coef_tensor``), but a file
  naming ``policy.actor.mu.bias`` deploys other actions than its ``policy.pth``, which alone was
  audited. Now any other entry is refused; so is any other ``.pth`` member SB3's load would apply
  (``actor.pth``: SB3 loads it into ``model.actor`` and then refuses the file).
* the action Box: SB3 rescales actions with the *pickled* Box. A pickle the restricted unpickler
  cannot read (a Box subclass pickled by value, bounds [-4, 4]) with the readable bounds deleted
  or forged to the environment's ([-2, 2]) was loaded with the environment's bounds (and ``sdab
  audit`` fell back to them in monitor mode): the audited actions were half the deployed ones.
  Now the action bounds must be the exact pickled ones, or the file is refused. The same for a
  uint8 image observation Box (SB3 divides by 255 only for pickled bounds 0..255).
* pickle protocols 0-2 (``copy_reg``, ``__builtin__``, bytes as ``_codecs.encode(text, "latin1")``):
  the restricted unpickler refused them, so exact pickled bounds were lost.
* ``policy_kwargs`` SB3's real unpickling fails on (a missing ``optimizer_class``, a
  ``torch.device`` torch refuses, an activation named through the wrong module, state given to a
  class): SB3 warns, drops them and builds the *default* policy (a ReLU PPO deployed as Tanh,
  actions 4.0 apart); the loader built the file's. Now refused.
* ``obs_rms`` pickled as another allowlisted class (a Box carrying ``mean``/``var``): SB3's
  ``normalize_obs`` asserts a RunningMeanStd and fails; the loader normalized with it.
"""

from __future__ import annotations

import base64
import io
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")
cloudpickle = pytest.importorskip("cloudpickle")

sys.path.insert(0, str(Path(__file__).parent))
from agent_files import torch_bytes, with_data, write_zip, zip_members  # noqa: E402

from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.errors import AgentFileError  # noqa: E402
from sdab_verify.loading import load_agent  # noqa: E402

PENDULUM_OBS = np.array([[0.3, -0.9, 2.0], [1.0, 0.0, 0.0], [-1.0, 0.0, -8.0]], np.float32)
EXTRA = {"SAC": {"buffer_size": 10}, "TD3": {"buffer_size": 10}, "PPO": {"n_steps": 8, "batch_size": 8}}
#: a weight of each algorithm's deterministic action path (its last bias)
ACTION_BIAS = {"SAC": "policy.actor.mu.bias", "TD3": "policy.actor.mu.2.bias", "PPO": "policy.action_net.bias"}


def _genuine(folder: Path, algo: str, env: gym.Env | None = None, **kwargs) -> Path:
    path = folder / f"{algo.lower()}.zip"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = getattr(sb3, algo)(
            "MlpPolicy",
            env or gym.make("Pendulum-v1"),
            policy_kwargs={"net_arch": [8]},
            seed=0,
            device="cpu",
            **EXTRA[algo],
            **kwargs,
        )
    model.save(path)
    return path


def _sb3_actions(path: Path, algo: str) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return getattr(sb3, algo).load(path, device="cpu").predict(PENDULUM_OBS, deterministic=True)[0]


def _with_member(src: Path, dst: Path, name: str, blob: bytes) -> Path:
    return write_zip(dst, {**zip_members(src), name: blob})


# --------------------------------------------------------------------------------------------
# pytorch_variables.pth and other .pth members SB3's load applies
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("member", ["pytorch_variables.pth", "tensors.pth"])
@pytest.mark.parametrize("algo", ["SAC", "TD3", "PPO"])
def test_variables_that_overwrite_a_weight_are_refused(algo, member, tmp_path):
    """The crafted entry moves SB3's deployed actions to the bound (-2) while policy.pth's stay."""
    genuine = _genuine(tmp_path, algo)
    crafted = _with_member(
        genuine, tmp_path / "crafted.zip", member, torch_bytes({ACTION_BIAS[algo]: torch.tensor([-50.0])})
    )
    deployed = _sb3_actions(crafted, algo)
    assert not np.array_equal(deployed, _sb3_actions(genuine, algo))  # the entry is live in SB3
    with pytest.raises(AgentFileError, match=r"pytorch_variables|tensors\.pth") as refused:
        load_agent(crafted)
    assert "\n" not in str(refused.value) and ACTION_BIAS[algo] in str(refused.value)


@pytest.mark.parametrize(("algo", "kwargs"), [("SAC", {}), ("SAC", {"ent_coef": 0.1}), ("TD3", {}), ("PPO", {})])
def test_genuine_variables_still_load_and_act_like_sb3(algo, kwargs, tmp_path):
    """SB3 saves ``log_ent_coef`` (learned entropy), ``ent_coef_tensor`` (fixed) or nothing."""
    path = _genuine(tmp_path, algo, **kwargs)
    np.testing.assert_array_equal(
        load_agent(path).predict(PENDULUM_OBS, deterministic=True)[0], _sb3_actions(path, algo)
    )


def test_variables_that_are_not_a_weights_only_dict_are_refused(tmp_path):
    genuine = _genuine(tmp_path, "SAC")
    for blob in (b"not a torch file", torch_bytes([torch.zeros(1)])):
        crafted = _with_member(genuine, tmp_path / "crafted.zip", "pytorch_variables.pth", blob)
        with pytest.raises(AgentFileError, match="pytorch_variables"):
            load_agent(crafted)


def test_an_extra_weights_member_sb3_would_apply_is_refused(tmp_path):
    """SB3 loads ``actor.pth`` into ``model.actor`` (then fails: names do not match); never audited as policy.pth."""
    genuine = _genuine(tmp_path, "SAC")
    state = {
        k[len("actor.") :]: v
        for k, v in torch.load(io.BytesIO(zip_members(genuine)["policy.pth"])).items()
        if k.startswith("actor.")
    }
    crafted = _with_member(genuine, tmp_path / "crafted.zip", "actor.pth", torch_bytes(state))
    with pytest.raises((ValueError, KeyError)):  # names do not match (then SB3's DQN < 2.4 patch: KeyError)
        _sb3_actions(crafted, "SAC")
    with pytest.raises(AgentFileError, match="actor.pth"):
        load_agent(crafted)


def test_files_of_older_releases_still_hold_only_known_members():
    """The committed files of SB3 0.11-2.1 (their optimizer and variables members) still load."""
    folder = Path(__file__).parent
    paths = sorted(folder.glob("data*/*/*.zip"))
    assert len(paths) >= 10
    for path in paths:
        try:
            load_agent(path)
        except AgentFileError as err:  # refused for their own documented reasons, never for a member
            assert "SB3's load applies" not in str(err), (path, err)


# --------------------------------------------------------------------------------------------
# The action Box SB3 rescales with is the pickled one
# --------------------------------------------------------------------------------------------
class WideBox(gym.spaces.Box):
    """A Box subclass a test module defines: cloudpickle pickles it by value, SB3's load rebuilds it."""


class NormalizedPendulum(gym.Wrapper):
    """Pendulum acting in [-1, 1]: the enforcement wrapper's action space (``--enforce``)."""

    def __init__(self) -> None:
        super().__init__(gym.make("Pendulum-v1"))
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)


def _wide_action_file(tmp_path: Path, readable: str, bound: float = 2.0) -> Path:
    """A Pendulum SAC (actions in [-bound, bound]) whose pickled action space is ``WideBox(-4, 4)``;
    its readable bounds deleted or forged to the trained ones."""
    env = NormalizedPendulum() if bound == 1.0 else gym.make("Pendulum-v1")
    genuine = _genuine(tmp_path, "SAC", env)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        blob = cloudpickle.dumps(WideBox(-4.0, 4.0, (1,), np.float32))
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])

    def edit(data: dict) -> dict:
        space = data["action_space"]
        space[":serialized:"] = base64.b64encode(blob).decode()
        for key in ("low", "high", "low_repr", "high_repr"):
            space.pop(key, None)
        if readable == "forged":
            space["low"], space["high"] = f"[-{bound:g}.]", f"[{bound:g}.]"
            space["low_repr"], space["high_repr"] = f"-{bound:g}.0", f"{bound:g}.0"
        return data

    return with_data(genuine, tmp_path / f"wide-{readable}.zip", edit)


@pytest.mark.parametrize("readable", ["deleted", "forged"])
def test_an_action_box_sdab_cannot_read_is_refused_not_replaced_by_the_environments(readable, tmp_path):
    path = _wide_action_file(tmp_path, readable)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert sb3.SAC.load(path, device="cpu").action_space.high.tolist() == [4.0]  # what SB3 deploys with
    for kwargs in ({}, {"env": gym.make("Pendulum-v1"), "exact_action_bounds": True}):
        with pytest.raises(AgentFileError, match="action_space: SB3 rescales actions with the file's pickled Box"):
            load_agent(path, **kwargs)


@pytest.mark.parametrize(
    ("readable", "bound", "mode"), [("deleted", 2.0, []), ("forged", 2.0, []), ("forged", 1.0, ["--enforce", "lin"])]
)
def test_the_audit_refuses_an_action_box_it_cannot_read(readable, bound, mode, tmp_path, monkeypatch, capsys):
    """Monitor mode fell back to the environment's Box when the file's could not be rebuilt (and
    used the forged readable one); enforced mode took the wrapper's [-1, 1] for SB3's [-4, 4]."""
    path = _wide_action_file(tmp_path, readable, bound)
    monkeypatch.chdir(tmp_path)
    argv = ["audit", str(path), "--spec", "pendulum-stabilize", "--episodes", "1", "--max-steps", "3"]
    code = sdab_main([*argv, *mode, "--no-report", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("sdab: error:") and "\n" not in err and "pickled Box" in err, err


def test_the_audit_of_the_genuine_files_runs(tmp_path, monkeypatch):
    """Guard: the same files with their genuine pickles audit in both modes."""
    from sdab_verify.audit import audit

    for bound, enforce in ((2.0, None), (1.0, "lin")):
        folder = tmp_path / str(bound)
        folder.mkdir()
        env = NormalizedPendulum() if bound == 1.0 else gym.make("Pendulum-v1")
        result = audit(
            _genuine(folder, "SAC", env),
            "pendulum-stabilize",
            episodes=1,
            max_steps=3,
            enforce=enforce,
            report_dir=None,
        )
        assert result["executed_steps"] == 3


def test_the_fixture_pickles_a_box_sb3_reads_but_sdab_does_not(tmp_path):
    """Guard of the two tests above: the genuine file loads; the wide one differs only in its pickle."""
    genuine = tmp_path / "genuine"
    genuine.mkdir()
    agent = load_agent(_genuine(genuine, "SAC"), gym.make("Pendulum-v1"))
    assert agent.action_space.high.tolist() == [2.0]
    from sdab_verify.loading.vecnormalize import restricted_space

    members = zip_members(_wide_action_file(tmp_path, "forged"))
    import json

    blob = base64.b64decode(json.loads(members["data"])["action_space"][":serialized:"])
    assert restricted_space(blob, "action_space") is None


@pytest.mark.parametrize("protocol", [0, 1, 2])
def test_action_boxes_pickled_with_old_protocols_give_the_exact_bounds(protocol, tmp_path):
    """Protocols 0-2 name ``copy_reg``/``__builtin__`` and pickle bytes as ``_codecs.encode(text,
    "latin1")``: the restricted unpickler refused them, so the rounded readable bounds were all
    there was (refused without the environment). Now the exact pickled bounds act like SB3."""
    env = gym.make("Pendulum-v1")
    rounded = gym.spaces.Box(np.float32(-0.0123456789), np.float32(0.0123456789), (1,), np.float32)
    path = _genuine(tmp_path, "SAC", gym.wrappers.RescaleAction(env, rounded.low, rounded.high))
    blob = cloudpickle.dumps(rounded, protocol=protocol)

    def edit(data: dict) -> dict:
        data["action_space"][":serialized:"] = base64.b64encode(blob).decode()
        return data

    crafted = with_data(path, tmp_path / "old-protocol.zip", edit)
    agent = load_agent(crafted)
    assert agent.action_space.high.tolist() == rounded.high.tolist()
    np.testing.assert_array_equal(agent.predict(PENDULUM_OBS, deterministic=True)[0], _sb3_actions(crafted, "SAC"))


def test_codecs_in_a_pickle_run_only_latin1(tmp_path):
    """The one codec admitted is protocol 2's bytes encoding; zlib (a decompression on our side) is refused."""
    import pickle

    from sdab_verify.loading import restricted_loads

    class Zlib:
        def __reduce__(self):
            import codecs

            return (codecs.encode, (b"x" * 100, "zlib"))

    with pytest.raises(AgentFileError, match="refused"):
        restricted_loads(pickle.dumps(Zlib(), protocol=2), "zlib")


def test_observation_statistics_that_are_not_a_running_mean_std_are_refused(tmp_path):
    """``obs_rms`` pickled as another allowlisted class (a Box carrying ``mean``/``var``): SB3's
    ``normalize_obs`` asserts a RunningMeanStd and fails; the loader normalized with its fields."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from sdab_verify.loading import load_vecnormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    impostor = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    impostor.mean, impostor.var, impostor.count = np.array([0.5, 0.0, 1.0]), np.ones(3), 10.0
    venv.obs_rms = impostor
    path = tmp_path / "vecnormalize.pkl"
    venv.save(path)
    loaded = VecNormalize.load(str(path), DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    with pytest.raises(AssertionError):
        loaded.normalize_obs(PENDULUM_OBS)
    with pytest.raises(AgentFileError, match="not SB3's RunningMeanStd"):
        load_vecnormalize(path)


def test_a_duplicated_or_oversized_variables_member_is_refused(tmp_path):
    """SB3 applies every copy of a duplicated member in turn (the last wins); one that expands past
    1 MiB (a genuine one is ~1 KB) is refused before it is decompressed further."""
    genuine = _genuine(tmp_path, "SAC")
    members = zip_members(genuine)
    duplicated = tmp_path / "duplicated.zip"
    with zipfile.ZipFile(duplicated, "w") as archive, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate name
        for name, blob in members.items():
            archive.writestr(name, blob)
        archive.writestr("pytorch_variables.pth", torch_bytes({"log_ent_coef": torch.zeros(1)}))
    with pytest.raises(AgentFileError, match="twice"):
        load_agent(duplicated)
    bomb = write_zip(
        tmp_path / "bomb.zip",
        {**members, "pytorch_variables.pth": b"\0" * (2 * 1024 * 1024)},
        compression=zipfile.ZIP_DEFLATED,
    )
    with pytest.raises(AgentFileError, match="pytorch_variables.pth"):
        load_agent(bomb)


@pytest.mark.parametrize(
    "settings",
    [
        {"norm_obs": False, "norm_reward": True},
        {"clip_obs": 1e-30},
        {"epsilon": 0.0},
        {"clip_obs": 1e6, "epsilon": 1e-300},
    ],
    ids=["reward-only", "clip-obs-tiny", "epsilon-0", "epsilon-tiny"],
)
def test_edge_statistics_normalize_as_vec_normalize_does(settings, tmp_path):
    """Statistics at the edges SB3 still runs (division by the bare root of the variance, a clip to
    ~0) give VecNormalize's observations bit for bit (the guard of the refusals of var + eps <= 0)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from sdab_verify.loading import load_vecnormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), **settings)
    if venv.norm_obs:  # SB3 keeps no observation statistics otherwise
        venv.obs_rms.mean, venv.obs_rms.var = np.array([0.1, 0.2, 0.3]), np.array([1e-3, 2.0, 3.0])
    path = tmp_path / "vecnormalize.pkl"
    venv.save(path)
    reference = VecNormalize.load(str(path), DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    obs = np.random.default_rng(0).uniform(-10, 10, (64, 3)).astype(np.float32)
    got, expected = load_vecnormalize(path).normalize_obs(obs), reference.normalize_obs(obs)
    assert got.dtype == expected.dtype
    np.testing.assert_array_equal(got, expected)


def test_an_image_observation_box_sdab_cannot_read_is_refused(tmp_path):
    """SB3 divides uint8 3-D observations by 255 when the *pickled* Box has bounds 0..255. A pickle
    sdab does not read (bounds 0..254: no scaling in SB3) with readable fields forged to 0..255 was
    loaded on the environment's image space: the loader scaled, SB3 did not."""
    from test_loading_differential import BoxEnv

    image = gym.spaces.Box(0, 255, (3, 4, 4), np.uint8)
    env = BoxEnv(observation_space=image, action_space=gym.spaces.Box(-1.0, 1.0, (1,), np.float32))
    genuine = _genuine(tmp_path, "SAC", env)
    load_agent(genuine, env)  # the guard: the genuine file (its pickle read) loads
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        blob = cloudpickle.dumps(WideBox(0, 254, (3, 4, 4), np.uint8))
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])

    def edit(data: dict) -> dict:
        data["observation_space"][":serialized:"] = base64.b64encode(blob).decode()
        return data

    crafted = with_data(genuine, tmp_path / "crafted.zip", edit)
    with pytest.raises(AgentFileError, match="1/255"):
        load_agent(crafted, env)


# --------------------------------------------------------------------------------------------
# policy_kwargs SB3's load cannot deserialize: it warns, drops them and builds the default policy
# --------------------------------------------------------------------------------------------
def _relu_ppo(tmp_path: Path, **extra) -> Path:
    """A PPO with ReLU (PPO's default is Tanh) and SB3's default [64, 64] layers: the same weights
    fit the default policy, so SB3's load succeeds whichever policy_kwargs it builds."""
    path = tmp_path / "relu.zip"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = sb3.PPO(
            "MlpPolicy",
            gym.make("Pendulum-v1"),
            n_steps=8,
            batch_size=8,
            seed=0,
            device="cpu",
            policy_kwargs={"activation_fn": torch.nn.ReLU, **extra},
        )
    with torch.no_grad():
        for parameter in model.policy.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.5)
    model.save(path)
    return path


def _rewritten_kwargs(src: Path, dst: Path, strings: dict[str, str], readable: dict[str, str]) -> Path:
    from agent_files import rewrite_pickle_strings

    def edit(data: dict) -> dict:
        kwargs = data["policy_kwargs"]
        blob = rewrite_pickle_strings(base64.b64decode(kwargs[":serialized:"]), strings)
        kwargs[":serialized:"] = base64.b64encode(blob).decode()
        kwargs.update(readable)
        return data

    return with_data(src, dst, edit)


def _sb3_builds_the_default_policy(path: Path) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = sb3.PPO.load(path, device="cpu")
    assert any("Could not deserialize object policy_kwargs" in str(w.message) for w in caught)
    assert isinstance(model.policy.mlp_extractor.policy_net[1], torch.nn.Tanh)  # the default, not the file's ReLU


def test_a_missing_optimizer_class_drops_policy_kwargs_in_sb3_and_is_refused(tmp_path):
    """``optimizer_class`` naming ``torch.optim.adam.AdamX`` (AttributeError in SB3's unpickling):
    SB3 deploys Tanh, the loader (which drops optimizer_class unread) built ReLU: actions 4.0 apart."""
    genuine = _relu_ppo(tmp_path, optimizer_class=torch.optim.Adam)
    crafted = _rewritten_kwargs(
        genuine,
        tmp_path / "crafted.zip",
        {"Adam": "AdamX"},
        {"optimizer_class": "<class 'torch.optim.adam.AdamX'>"},
    )
    _sb3_builds_the_default_policy(crafted)
    with pytest.raises(AgentFileError, match="AdamX"):
        load_agent(crafted)


def test_a_device_torch_refuses_drops_policy_kwargs_in_sb3_and_is_refused(tmp_path):
    """SB3 0.x kept ``device`` in policy_kwargs; ``torch.device("bogus")`` raises RuntimeError in
    SB3's unpickling (policy_kwargs dropped), the loader dropped the device unread."""
    from agent_files import rewrite_pickle_strings

    genuine = _relu_ppo(tmp_path)

    def edit(data: dict) -> dict:
        import cloudpickle as cp

        kwargs = data["policy_kwargs"]
        value = cp.loads(base64.b64decode(kwargs[":serialized:"]))
        blob = rewrite_pickle_strings(cp.dumps({**value, "device": torch.device("cpu")}), {"cpu": "bogus"})
        kwargs[":serialized:"] = base64.b64encode(blob).decode()
        kwargs["device"] = "bogus"
        return data

    crafted = with_data(genuine, tmp_path / "crafted.zip", edit)
    _sb3_builds_the_default_policy(crafted)
    with pytest.raises(AgentFileError, match="device"):
        load_agent(crafted)


def test_an_activation_named_through_another_module_is_refused(tmp_path):
    """``torch.nn.modules.conv.ReLU`` does not exist (AttributeError in SB3: policy_kwargs dropped,
    Tanh deployed); the loader resolved the activation by its last name, ReLU."""
    genuine = _relu_ppo(tmp_path)
    crafted = _rewritten_kwargs(
        genuine,
        tmp_path / "crafted.zip",
        {"torch.nn.modules.activation": "torch.nn.modules.conv"},
        {"activation_fn": "<class 'torch.nn.modules.conv.ReLU'>"},
    )
    _sb3_builds_the_default_policy(crafted)
    with pytest.raises(AgentFileError, match="conv"):
        load_agent(crafted)


def test_a_class_given_state_drops_policy_kwargs_in_sb3_and_is_refused(tmp_path):
    """A BUILD opcode after the activation class: SB3's unpickler cannot set state on a class
    (TypeError: policy_kwargs dropped), the loader's inert class name took it."""
    import pickle

    genuine = _relu_ppo(tmp_path)

    def edit(data: dict) -> dict:
        kwargs = data["policy_kwargs"]
        blob = b"\x80\x04}\x8c\ractivation_fn\x8c\x1btorch.nn.modules.activation\x8c\x04ReLU\x93}\x8c\x01xK\x01sbs."
        with pytest.raises(TypeError):  # what SB3's cloudpickle.loads raises (then drops policy_kwargs)
            pickle.loads(blob)
        kwargs[":serialized:"] = base64.b64encode(blob).decode()
        return data

    crafted = with_data(genuine, tmp_path / "crafted.zip", edit)
    _sb3_builds_the_default_policy(crafted)
    with pytest.raises(AgentFileError, match="policy_kwargs"):
        load_agent(crafted)


@pytest.mark.parametrize("optimizer", ["Adam", "RMSprop", "RMSpropTFLike"])
def test_genuine_optimizer_classes_still_load_and_act_like_sb3(optimizer, tmp_path):
    """The guard: rl-zoo's A2C/PPO write ``RMSpropTFLike`` (SB3's own module), others torch's."""
    from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike

    cls = RMSpropTFLike if optimizer == "RMSpropTFLike" else getattr(torch.optim, optimizer)
    path = _relu_ppo(tmp_path, optimizer_class=cls, optimizer_kwargs={"eps": 1e-5})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = sb3.PPO.load(path, device="cpu").predict(PENDULUM_OBS, deterministic=True)[0]
    np.testing.assert_array_equal(load_agent(path).predict(PENDULUM_OBS, deterministic=True)[0], expected)


@pytest.mark.parametrize("key", ["activation_fn", "optimizer_class"])
def test_a_class_from_a_module_sdab_does_not_import_is_refused_unimported(key, tmp_path):
    """A custom class by reference (``my_lab.layers.Swish``): SB3's load would import ``my_lab``
    (running its code) or fail; the loader refuses without importing it, also where it would have
    dropped the value unread (``optimizer_class``)."""
    from agent_files import ImportRecorder

    genuine = _relu_ppo(tmp_path, optimizer_class=torch.optim.Adam)
    old = {"activation_fn": ("torch.nn.modules.activation", "ReLU"), "optimizer_class": ("torch.optim.adam", "Adam")}
    module, name = old[key]
    crafted = _rewritten_kwargs(
        genuine,
        tmp_path / "crafted.zip",
        {module: "my_lab.layers", name: "Swish"},
        {key: "<class 'my_lab.layers.Swish'>"},
    )
    recorder = ImportRecorder(("my_lab",))
    sys.meta_path.insert(0, recorder)
    try:
        with pytest.raises(AgentFileError, match="my_lab.layers.Swish"):
            load_agent(crafted)
    finally:
        sys.meta_path.remove(recorder)
    assert recorder.attempts == []


def test_member_paths_and_links_are_never_followed_or_written(tmp_path, monkeypatch):
    """Members named ``../policy.pth``, ``/tmp/policy.pth`` or ``policy.pth`` stored as a symlink
    entry (Unix mode bits in the external attributes, the link target as content): nothing is
    extracted or followed; the zip is refused in one line (no such member / not weights)."""
    import os
    import stat

    genuine = _genuine(tmp_path, "SAC")
    members = zip_members(genuine)
    weights = members.pop("policy.pth")
    monkeypatch.chdir(tmp_path)
    for name in ("../policy.pth", "/tmp/sdab-round6/policy.pth", "sub/../policy.pth"):
        path = write_zip(tmp_path / "paths.zip", {**members, name: weights})
        with pytest.raises(AgentFileError) as refused:
            load_agent(path)
        assert "\n" not in str(refused.value)
    link = tmp_path / "link.zip"
    with zipfile.ZipFile(link, "w") as archive:
        for name, blob in members.items():
            archive.writestr(name, blob)
        info = zipfile.ZipInfo("policy.pth")
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        archive.writestr(info, str(genuine))  # a link to a genuine file's path
    with pytest.raises(AgentFileError, match="policy.pth"):
        load_agent(link)
    assert not os.path.exists("/tmp/sdab-round6") and not (tmp_path.parent / "policy.pth").exists()
