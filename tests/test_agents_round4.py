"""Round 4: agent files as other tools write them, against SB3's own ``load`` + ``predict``.

Each file is either loaded bit for bit equal to SB3's deterministic actions (with the environment
and from the file alone) or refused in one line, exit code 2 through the CLI:

* settings people train with that earlier rounds did not build: TD3's ``policy_delay``, gSDE with
  ``sde_sample_freq`` (SAC and PPO), ``share_features_extractor`` both ways for SAC/TD3/PPO;
* *trained* files (``learn`` ran: the pickled spaces hold a seeded ``numpy`` Generator, the zip
  holds optimizer states), and spaces re-pickled with every pickle protocol (0-5: SB3 1.x under
  Python 3.7 wrote protocol 4);
* ``save(exclude=[...])`` of gSDE attributes (``use_sde``, ``sde_sample_freq``) and of
  ``policy_kwargs`` (SB3 itself cannot load that one: refused);
* huggingface_sb3's ``package_to_hub`` folder, built with huggingface_sb3's own functions:
  ``<name>.zip``, the unzipped ``<name>/``, ``config.json``, ``results.json``, ``replay.mp4``,
  ``README.md`` and ``vec_normalize.pkl``;
* Dict observations (``MultiInputPolicy``, ``CombinedExtractor``) and ``CnnPolicy``: refused in one
  line, never a traceback.

And the holes this round found in the loader, each a test that failed before its fix:

* rounded readable action bounds whose pickle sdab cannot read were replaced by the environment's
  when within 1e-6 (now: only when the environment's bounds print as the file's);
* integers Python cannot print (past 4300 digits) in rl-zoo's YAML files (``0x...``) and in pickled
  blobs (a Box shape, a Discrete ``n``, a ``policy_kwargs`` key) ended in a traceback;
* this round's hostile files are loaded or refused within the memory budget, in one child.
"""

from __future__ import annotations

import base64
import json
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")
cloudpickle = pytest.importorskip("cloudpickle")

sys.path.insert(0, str(Path(__file__).parent))
from agent_files import run_capped_child, write_zip, zip_members  # noqa: E402
from test_loading_differential import BoxEnv, assert_deploys_like_sb3, assert_same, box, build, observations  # noqa: E402

from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.errors import AgentFileError  # noqa: E402
from sdab_verify.loading import load_agent  # noqa: E402

ENV = BoxEnv(  # bounds numpy prints rounded: only the exact pickled ones give SB3's actions
    observation_space=box([-1.0123456789] * 3, [2.0123456789] * 3),
    action_space=box([-0.3, -7.123456789], [1.7, -1.0]),
)
ON_POLICY = {"n_steps": 8, "batch_size": 8}
SETTINGS = {
    "td3-policy-delay": ("TD3", {"policy_delay": 3}),
    "sac-sde-sample-freq": ("SAC", {"use_sde": True, "sde_sample_freq": 4}),
    "ppo-sde-sample-freq": ("PPO", {"use_sde": True, "sde_sample_freq": 4, **ON_POLICY}),
    "sac-shared-extractor": ("SAC", {"policy_kwargs": {"share_features_extractor": True}}),
    "td3-shared-extractor": ("TD3", {"policy_kwargs": {"share_features_extractor": True}}),
    "ppo-separate-extractors": ("PPO", {"policy_kwargs": {"share_features_extractor": False}, **ON_POLICY}),
    "a2c-separate-extractors": ("A2C", {"policy_kwargs": {"share_features_extractor": False}, "n_steps": 8}),
}


def _kwargs(settings: dict) -> dict:
    kwargs = {**settings, "policy_kwargs": {"net_arch": [8], **settings.get("policy_kwargs", {})}}
    return kwargs


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_training_settings_deploy_like_sb3(name, tmp_path):
    algo, settings = SETTINGS[name]
    path = build(tmp_path / f"{name}.zip", algo, ENV, **_kwargs(settings))
    assert_deploys_like_sb3(path, algo, ENV)


TQC_SETTINGS = {
    "sde-sample-freq": {"use_sde": True, "sde_sample_freq": 4},
    "shared-extractor": {"policy_kwargs": {"net_arch": [8], "share_features_extractor": True}},
    "quantiles-dropped": {
        "top_quantiles_to_drop_per_net": 5,
        "policy_kwargs": {"net_arch": [8], "n_quantiles": 10, "n_critics": 3},
    },
}


@pytest.mark.parametrize(
    "name",
    [  # ~3 s each (a short learn): one in the default suite
        "sde-sample-freq",
        pytest.param("shared-extractor", marks=pytest.mark.slow),
        pytest.param("quantiles-dropped", marks=pytest.mark.slow),
    ],
)
def test_trained_tqc_files_deploy_like_sb3_contrib(name, tmp_path):
    """sb3-contrib's TQC after ``learn`` (gSDE, a shared extractor, dropped quantiles): its actor's
    actions, bit for bit, with and without the environment; sb3-contrib is the reference only."""
    contrib = pytest.importorskip("sb3_contrib")
    kwargs = {"policy_kwargs": {"net_arch": [8]}, **TQC_SETTINGS[name]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = contrib.TQC("MlpPolicy", ENV, buffer_size=64, learning_starts=8, seed=0, device="cpu", **kwargs)
        model.learn(24)
        model.save(tmp_path / "tqc.zip")
        obs = observations(ENV.observation_space)
        expected = contrib.TQC.load(tmp_path / "tqc.zip", device="cpu").predict(obs, deterministic=True)[0]
    for env in (ENV, None):
        assert_same(load_agent(tmp_path / "tqc.zip", env).predict(obs, deterministic=True)[0], expected)


def _trained(path: Path, algo: str, **kwargs) -> Path:
    """A file after ``learn``: its spaces were sampled (a seeded Generator is pickled with them),
    the optimizers stepped (their states are in the zip), the weights moved by training."""
    if algo in ("SAC", "TD3"):
        kwargs.update(buffer_size=64, learning_starts=8)
    else:
        kwargs.update(ON_POLICY)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = getattr(sb3, algo)("MlpPolicy", ENV, seed=0, device="cpu", policy_kwargs={"net_arch": [8]}, **kwargs)
        model.learn(24)
    ENV.action_space.sample()  # the Box's own Generator is seeded and pickled too
    model.save(path)
    return path


@pytest.mark.parametrize("algo", ["SAC", "TD3", "PPO"])
def test_trained_files_deploy_like_sb3(algo, tmp_path):
    path = _trained(tmp_path / f"{algo}.zip", algo)
    assert "policy.optimizer.pth" in zip_members(path) or "actor.optimizer.pth" in zip_members(path)
    assert_deploys_like_sb3(path, algo, ENV)


@pytest.mark.parametrize("protocol", range(6))
def test_spaces_pickled_with_any_protocol_deploy_like_sb3(protocol, tmp_path):
    """SB3's ``data`` holds cloudpickles of the spaces in the writer's default protocol (4 under
    Python 3.7, 5 later); the exact bounds are read from any protocol."""
    source = build(tmp_path / "source.zip", "SAC", ENV, policy_kwargs={"net_arch": [8]})
    members = zip_members(source)
    data = json.loads(members["data"])
    for key, space in (("observation_space", ENV.observation_space), ("action_space", ENV.action_space)):
        data[key][":serialized:"] = base64.b64encode(cloudpickle.dumps(space, protocol=protocol)).decode()
    members["data"] = json.dumps(data).encode()
    assert_deploys_like_sb3(write_zip(tmp_path / f"protocol{protocol}.zip", members), "SAC", ENV)


@pytest.mark.parametrize("exclude", [["use_sde"], ["sde_sample_freq"], ["use_sde", "sde_sample_freq", "lr_schedule"]])
def test_gsde_files_saved_without_their_flags_deploy_like_sb3(exclude, tmp_path):
    """``policy_kwargs`` still says ``use_sde``: SB3 builds the gSDE actor from it, and so does the loader."""
    path = build(
        tmp_path / "sde.zip",
        "SAC",
        ENV,
        save={"exclude": exclude},
        use_sde=True,
        sde_sample_freq=4,
        policy_kwargs={"net_arch": [8], "log_std_init": -1.0},
    )
    assert_deploys_like_sb3(path, "SAC", ENV)


def test_a_gsde_file_saved_without_policy_kwargs_is_refused_as_sb3_fails(tmp_path):
    """SB3's load rebuilds the default (non-gSDE, [256, 256]) policy and fails on the state dict."""
    path = build(
        tmp_path / "sde.zip",
        "SAC",
        ENV,
        save={"exclude": ["policy_kwargs"]},
        use_sde=True,
        policy_kwargs={"net_arch": [8]},
    )
    with warnings.catch_warnings(), pytest.raises(RuntimeError):
        warnings.simplefilter("ignore")
        sb3.SAC.load(path, device="cpu")
    for env in (ENV, None):
        with pytest.raises(AgentFileError, match="does not describe its weights"):
            load_agent(path, env)


def test_package_to_hub_folder_deploys_like_sb3(tmp_path):
    """huggingface_sb3's ``package_to_hub`` writes, before uploading: the zip, its unzipped copy
    (``_generate_config``), ``config.json``, ``results.json`` (``_evaluate_agent``), ``replay.mp4``,
    ``README.md`` and the VecNormalize statistics. Loaded from that folder, the agent acts as SB3's
    ``load`` + ``VecNormalize.load`` deploy it."""
    push = pytest.importorskip("huggingface_sb3.push_to_hub")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    folder = tmp_path / "hub"
    folder.mkdir()
    env = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), norm_reward=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = sb3.SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=64, learning_starts=8, seed=0)
        model.learn(32)
    model.save(folder / "sac-Pendulum-v1")
    env.save(str(folder / "vec_normalize.pkl"))
    env.training = False
    push._generate_config("sac-Pendulum-v1", folder)
    push._evaluate_agent(model, env, 1, True, folder)
    (folder / "replay.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    (folder / "README.md").write_text("---\nlibrary_name: stable-baselines3\n---\n")
    assert {"config.json", "results.json", "sac-Pendulum-v1"} <= {p.name for p in folder.iterdir()}

    obs = observations(gym.make("Pendulum-v1").observation_space)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stats = VecNormalize.load(str(folder / "vec_normalize.pkl"), DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
        expected = sb3.SAC.load(folder / "sac-Pendulum-v1.zip", device="cpu").predict(
            stats.normalize_obs(obs), deterministic=True
        )[0]
    for run_env in (gym.make("Pendulum-v1"), None):
        agent = load_agent(folder / "sac-Pendulum-v1.zip", run_env)
        assert agent.normalization is not None
        assert_same(agent.predict(obs, deterministic=True)[0], expected)


def _dict_env() -> BoxEnv:
    return BoxEnv(observation_space=gym.spaces.Dict({"a": box(-1, 1, shape=(2,)), "b": box(-1, 1, shape=(3,))}))


@pytest.mark.parametrize("algo", ["SAC", "TD3", "PPO", "A2C"])
def test_dict_observation_agents_are_refused_in_one_line(algo, tmp_path, capsys):
    """``MultiInputPolicy`` (``CombinedExtractor`` over a Dict space): not supported, said in one
    line naming the class, exit 2 -- never a traceback, never loaded as something else."""
    kwargs = {"buffer_size": 10} if algo in ("SAC", "TD3") else {"n_steps": 8}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = getattr(sb3, algo)(
            "MultiInputPolicy", _dict_env(), device="cpu", policy_kwargs={"net_arch": [8]}, **kwargs
        )
    path = tmp_path / f"{algo}.zip"
    model.save(path)
    for env in (_dict_env(), None):
        with pytest.raises(AgentFileError, match="MultiInput"):
            load_agent(path, env)
    code = sdab_main(["audit", str(path), "--spec", "pendulum-stabilize", "--no-report", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("sdab: error: ") and len(err.strip().splitlines()) == 1, err


def test_an_mlp_file_claiming_a_combined_extractor_is_refused(tmp_path):
    """A (crafted) MlpPolicy file whose policy_kwargs name ``CombinedExtractor``: refused, not
    built with the flatten extractor its weights might fit."""
    from agent_files import with_data

    source = build(tmp_path / "source.zip", "SAC", ENV, policy_kwargs={"net_arch": [8]})

    def edit(data: dict) -> dict:
        data["policy_kwargs"] = {
            "net_arch": [8],
            "features_extractor_class": "<class 'stable_baselines3.common.torch_layers.CombinedExtractor'>",
        }
        return data

    path = with_data(source, tmp_path / "combined.zip", edit)
    for env in (ENV, None):
        with pytest.raises(AgentFileError):
            load_agent(path, env)


def test_a_cnn_policy_is_refused_in_one_line(tmp_path):
    image = BoxEnv(observation_space=gym.spaces.Box(0, 255, (36, 36, 3), np.uint8))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = sb3.PPO(
            "CnnPolicy",
            image,
            device="cpu",
            n_steps=8,
            policy_kwargs={"features_extractor_kwargs": {"features_dim": 8}},
        )
    model.save(tmp_path / "cnn.zip")
    with pytest.raises(AgentFileError, match="CnnPolicy"):
        load_agent(tmp_path / "cnn.zip", image)


def _unreadable_action_pickle(tmp_path: Path, low_text: str) -> Path:
    """A Pendulum SAC whose pickled action Box is replaced by a pickle the restricted unpickler does
    not read (another class), with readable bounds ``low_text`` / its negation as ``high``."""
    import collections

    from agent_files import with_data

    model = sb3.SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0)
    model.save(tmp_path / "source.zip")

    def edit(data: dict) -> dict:
        space = data["action_space"]
        space[":serialized:"] = base64.b64encode(cloudpickle.dumps(collections.OrderedDict())).decode()
        space["low"], space["high"] = f"[{low_text}]", f"[{low_text.lstrip('-')}]"
        space["low_repr"], space["high_repr"] = low_text, low_text.lstrip("-")
        return data

    return with_data(tmp_path / "source.zip", tmp_path / "crafted.zip", edit)


def test_rounded_action_bounds_without_a_readable_pickle_are_refused_with_the_environment(tmp_path):
    """Readable bounds ``-2.00000001`` (8 decimals: numpy may have rounded them) are within the
    tolerance of Pendulum's -2, but the bounds SB3 would rescale with are unknown: the pickle is not
    a Box sdab reads (SB3's own load would build whatever it holds). The environment's bounds were
    taken silently (and ``sdab audit`` in monitor mode fell back to them): refused instead."""
    path = _unreadable_action_pickle(tmp_path, "-2.00000001")
    with pytest.raises(AgentFileError, match="rounded"):
        load_agent(path, gym.make("Pendulum-v1"))
    with pytest.raises(AgentFileError):
        load_agent(path)
    code = sdab_main(["audit", str(path), "--spec", "pendulum-stabilize", "--no-report", "--no-progress"])
    assert code == 2


def test_exact_readable_action_bounds_without_a_readable_pickle_still_load(tmp_path):
    """``[-2.]`` cannot be rounded: the environment's equal bounds are the trained ones."""
    path = _unreadable_action_pickle(tmp_path, "-2.")
    agent = load_agent(path, gym.make("Pendulum-v1"))
    assert agent.action_space.low.tolist() == [-2.0]


HUGE_HEX = "0x" + "f" * 20_000  # YAML 1.1 reads it as an 80 000-bit int (no digit limit in base 16)


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("env_kwargs.yml", f"g: {HUGE_HEX}\n"),
        ("args.yml", f"env: {HUGE_HEX}\n"),
        ("config.yml", f"frame_stack: {HUGE_HEX}\n"),
        ("config.yml", f"normalize: {HUGE_HEX}\n"),
        ("config.yml", "n_envs: 0b" + "1" * 60_000 + "\n"),
    ],
    ids=["env_kwargs", "args", "frame_stack", "normalize", "binary"],
)
def test_huge_yaml_integers_in_companions_are_refused_in_one_line(name, text, tmp_path, capsys):
    """Python refuses to print an int of more than 4300 decimal digits (ValueError), and quoting the
    file's values in a note or a refusal did exactly that: a traceback out of ``sdab audit``."""
    model = sb3.SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0)
    model.save(tmp_path / "sac.zip")
    (tmp_path / name).write_text(text)
    with pytest.raises(AgentFileError, match="integer"):
        load_agent(tmp_path / "sac.zip")
    code = sdab_main(
        ["audit", str(tmp_path / "sac.zip"), "--spec", "pendulum-stabilize", "--no-report", "--no-progress"]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("sdab: error: ") and len(err.strip().splitlines()) == 1, err


BIG = 2**20_000  # 6021 decimal digits: Python refuses to print it (ValueError past 4300)


def _with_pickled(tmp_path: Path, key: str, value: object, base: str = "SAC") -> Path:
    """A genuine file whose ``data[key]`` blob is replaced by ``cloudpickle(value)``."""
    from agent_files import with_data

    if base == "SAC":
        model = sb3.SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0)
    else:
        env = BoxEnv(observation_space=gym.spaces.Discrete(4))
        model = sb3.PPO("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0, **ON_POLICY)
    model.save(tmp_path / "source.zip")

    def edit(data: dict) -> dict:
        data[key][":serialized:"] = base64.b64encode(cloudpickle.dumps(value)).decode()
        return data

    return with_data(tmp_path / "source.zip", tmp_path / "crafted.zip", edit)


def _huge_box() -> object:
    space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    space.__dict__["_shape"] = (BIG,)
    return space


def _huge_discrete() -> object:
    space = gym.spaces.Discrete(4)
    space.__dict__["n"] = BIG
    return space


@pytest.mark.parametrize(
    ("key", "value", "base"),
    [
        ("action_space", _huge_box(), "SAC"),
        ("observation_space", _huge_discrete(), "PPO"),
        ("policy_kwargs", {"net_arch": [8], BIG: 1}, "SAC"),
    ],
    ids=["box-shape", "discrete-n", "policy-kwargs-key"],
)
def test_huge_integers_in_pickled_blobs_are_refused_in_one_line(key, value, base, tmp_path):
    """A pickled Box shape, Discrete ``n`` or ``policy_kwargs`` key of 20 000 bits: quoting it in
    the refusal (``str(value)[:40]``) raised Python's 4300-digit ValueError, a traceback. The static
    scan that counts a pickle's opcodes now refuses integers past 1024 bits before unpickling."""
    path = _with_pickled(tmp_path, key, value, base)
    for env in (None, gym.make("Pendulum-v1") if base == "SAC" else BoxEnv(observation_space=gym.spaces.Discrete(4))):
        with pytest.raises(AgentFileError, match="bit integer") as err:
            load_agent(path, env)
        assert "\n" not in str(err.value)


# --------------------------------------------------------------------------------------------
# Resource use of this round's hostile files, measured in one child process
# --------------------------------------------------------------------------------------------
RSS_BUDGET_MB = 500
CHILD = """
import json, sys, time
import gymnasium as gym
import stable_baselines3, torch  # imported first: the baseline holds them, each file's time is its own
from sdab_verify.errors import AgentFileError
from sdab_verify.loading import load_agent

def peak():
    with open("/proc/self/status") as status:
        return int(next(l for l in status if l.startswith("VmHWM:")).split()[1]) / 1024
out = {"baseline": peak(), "files": {}}
for label, path in json.loads(sys.stdin.read()).items():
    start = time.perf_counter()
    for env in (None, gym.make("Pendulum-v1")):
        try:
            load_agent(path, env)
        except AgentFileError as err:
            assert "\\n" not in str(err) and err.exit_code == 2, (label, str(err))
    out["files"][label] = [peak(), time.perf_counter() - start]
print(json.dumps(out))
"""


def _hostile_companions(sac: Path, root: Path) -> dict[str, Path]:
    """Folders holding a genuine Pendulum SAC beside one hostile companion each (each at its cap)."""
    secret = root / "secret.yml"
    secret.write_text(SECRET_YAML)
    cases = {
        "env_kwargs-huge-hex": ("env_kwargs.yml", f"g: 0x{'f' * 60_000}\n"),
        "env_kwargs-deep-nesting": ("env_kwargs.yml", "g: " + "[" * 30_000 + "]" * 30_000 + "\n"),
        "env_kwargs-wide-mapping": (
            "env_kwargs.yml",
            "".join(f"k{i}: {i}\n" for i in range(5_000)),
        ),  # under the 64 KiB cap
        "env_kwargs-python-tags": ("env_kwargs.yml", "g: !!python/object/apply:os.system ['touch pwned']\n" * 900),
        "args-alias-bomb": (
            "args.yml",
            "a: &a [" + ",".join(["x"] * 2000) + "]\n" + "".join(f"b{i}: *a\n" for i in range(3000)),
        ),
        "config-binary-int": ("config.yml", "n_envs: 0b" + "1" * 60_000 + "\n"),
        "config-link-outside": ("config.yml", secret),
    }
    out = {}
    for label, (name, content) in cases.items():
        folder = root / label
        folder.mkdir()
        shutil.copy(sac, folder / "sac.zip")
        if isinstance(content, Path):
            (folder / name).symlink_to(content)
        else:
            (folder / name).write_text(content)
        out[label] = folder / "sac.zip"
    return out


SECRET_YAML = "github.com:\n  oauth_token: gho_SECRET\n"


def test_this_rounds_hostile_files_load_or_are_refused_within_the_memory_budget(tmp_path):
    """Every file of this round, loaded with and without an environment in one child: each is
    loaded or refused in one line (exit code 2), and the child's peak RSS stays under the budget."""

    if not sys.platform.startswith("linux"):
        pytest.skip("VmHWM is Linux's")
    model = sb3.SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0)
    model.save(tmp_path / "sac.zip")
    files = _hostile_companions(tmp_path / "sac.zip", tmp_path)
    for label, key, value in (
        ("box-shape", "action_space", _huge_box()),
        ("policy-kwargs-key", "policy_kwargs", {BIG: 1}),
    ):
        (tmp_path / label).mkdir()
        files[f"pickled-{label}"] = _with_pickled(tmp_path / label, key, value)
    (tmp_path / "unreadable").mkdir()
    files["unreadable-action-pickle"] = _unreadable_action_pickle(tmp_path / "unreadable", "-2.00000001")
    result = run_capped_child(CHILD, {k: str(v) for k, v in files.items()})
    worst = max(result["files"].items(), key=lambda kv: kv[1][0])
    slowest = max(result["files"].items(), key=lambda kv: kv[1][1])
    print(
        f"baseline {result['baseline']:.0f} MiB, peak {worst[1][0]:.0f} MiB ({worst[0]}), "
        f"slowest {slowest[1][1]:.2f} s ({slowest[0]}, two loads)"
    )
    print({k: (round(v[0]), round(v[1], 2)) for k, v in result["files"].items()})
    assert worst[1][0] < RSS_BUDGET_MB, result
    assert not list(tmp_path.rglob("pwned"))


# --------------------------------------------------------------------------------------------
# Property: any YAML in any companion is read, applied or refused in one line
# --------------------------------------------------------------------------------------------

SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(["0x" + "f" * 5000, "0b" + "1" * 20000, "1:2:3:4:5", "!!python/name:os.system", ".nan", "~"]),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
KEYS = st.sampled_from(
    ["env", "env_kwargs", "normalize", "frame_stack", "env_wrapper", "vec_env_wrapper", "g", "n_envs"]
)
TEXTS = st.one_of(
    st.dictionaries(KEYS, VALUES, max_size=4).map(lambda d: __import__("yaml").safe_dump(d)),
    st.dictionaries(KEYS, SCALARS.filter(lambda v: isinstance(v, str)), max_size=3).map(
        lambda d: "".join(f"{k}: {v}\n" for k, v in d.items())  # unquoted: YAML reads ints, tags, timestamps
    ),
    st.text(max_size=200),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(["config.yml", "args.yml", "env_kwargs.yml"]), text=TEXTS)
def test_any_yaml_companion_is_read_or_refused_in_one_line(name, text, tmp_path_factory):
    """Whatever a companion holds, the loader's companion step either returns (its notes one
    printable line each) or raises one AgentFileError line: never another exception."""
    from sdab_verify.loading.zoo import companion_files

    folder = tmp_path_factory.mktemp("yaml")
    (folder / "sac.zip").write_bytes(b"")
    (folder / name).write_bytes(text.encode("utf-8", "surrogatepass"))  # a lone surrogate: not UTF-8
    notes: list[str] = []
    trained: dict = {}
    try:
        companion_files(folder / "sac.zip", None, notes, trained)
    except AgentFileError as err:
        assert "\n" not in str(err) and str(err).isprintable(), str(err)
        return
    from sdab_verify.loading import printable

    for note in notes:
        assert "\n" not in printable(note)
    if trained:
        assert isinstance(trained["env_kwargs"], str) and len(trained["env_kwargs"]) <= 200
