"""Hostile agent files (issue 13.4): a corpus of crafted files, each refused with one line and exit
code 2 through the CLI, none running its payload, and loading any of them (each <= 1 MB) staying
under 500 MB peak RSS, measured in a child process; the individual guards; property tests (any JSON
value in any field the loader reads, flipped bytes in the weights: loaded or refused in one line)."""

from __future__ import annotations

import io
import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agent_files import (  # noqa: E402
    Payload,
    hostile_corpus,
    hostile_vecnormalize,
    run_capped_child,
    state_of,
    torch_bytes,
    with_data,
    with_weights,
)

from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.errors import AgentFileError  # noqa: E402
from sdab_verify.loading import ZipLimits, load_agent, parameter_count  # noqa: E402

RSS_BUDGET_MB = 500
SPEC = "pendulum-stabilize"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    from stable_baselines3 import SAC, TD3

    folder = tmp_path_factory.mktemp("base")
    env = gym.make("Pendulum-v1")
    SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0, device="cpu").save(folder / "sac")
    TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0, device="cpu").save(folder / "td3")
    return folder / "sac.zip", folder / "td3.zip"


@pytest.fixture(scope="module")
def corpus(base, tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile")
    files = hostile_corpus(*base, root / "files", root / "markers")
    return files, root / "markers"


def assert_one_line(err: AgentFileError) -> str:
    text = str(err)
    assert err.exit_code == 2 and "\n" not in text and 0 < len(text) < 600, text
    return text


# --------------------------------------------------------------------------------------------
# the corpus: one line, exit 2, no payload run, through the CLI and the API
# --------------------------------------------------------------------------------------------
def test_corpus_is_large_and_small_files(corpus):
    files, _ = corpus
    assert len(files) >= 40
    sizes = {label: path.stat().st_size for label, path in files.items() if path.exists()}
    assert max(sizes.values()) <= 1024 * 1024, max(sizes.items(), key=lambda kv: kv[1])


def test_corpus_is_refused_by_the_cli_in_one_line(corpus, tmp_path, monkeypatch, capsys):
    files, markers = corpus
    monkeypatch.chdir(tmp_path)
    for label, path in files.items():
        code = sdab_main(["audit", str(path), "--spec", SPEC, "--episodes", "1", "--no-report"])
        err = capsys.readouterr().err.strip()
        assert code == 2, (label, code, err)
        assert err.startswith("sdab: error:") and "\n" not in err and "Traceback" not in err, (label, err)
    assert list(markers.iterdir()) == [], "a payload ran"


def test_hostile_vecnormalize_through_the_cli(base, tmp_path, monkeypatch, capsys):
    markers = tmp_path / "markers"
    monkeypatch.chdir(tmp_path)
    for label, path in hostile_vecnormalize(tmp_path / "vn", markers).items():
        code = sdab_main(
            ["audit", str(base[0]), "--spec", SPEC, "--episodes", "1", "--no-report", "--vecnormalize", str(path)]
        )
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.startswith("sdab: error:") and "\n" not in err, (label, err)
    assert list(markers.iterdir()) == []


RSS_CHILD = textwrap.dedent("""
    import json, resource, sys
    import gymnasium as gym
    from sdab_verify.errors import AgentFileError
    from sdab_verify.loading import load_agent, load_vecnormalize

    env = gym.make("Pendulum-v1")
    # VmHWM: this process image's own peak RSS. (ru_maxrss survives execve on Linux, so a child forked
    # from a big pytest process would start at the parent's peak.)
    def peak():
        with open("/proc/self/status") as status:
            line = next(l for l in status if l.startswith("VmHWM:"))
        return int(line.split()[1]) / 1024  # kB -> MiB
    out = {"baseline": peak(), "files": {}}
    request = json.loads(sys.stdin.read())
    for label, path in request["vecnormalize"].items():
        try:
            load_vecnormalize(path)
            out["files"][label] = "loaded"
        except AgentFileError as err:
            assert "\\n" not in str(err) and err.exit_code == 2, (label, str(err))
        out["files"][label] = peak()
    for label, path in request["agents"].items():
        for given in (None, env):
            try:
                load_agent(path, given)
                out["files"][label] = "loaded"
            except AgentFileError as err:  # anything else ends the child with a traceback: the test fails
                assert "\\n" not in str(err) and err.exit_code == 2, (label, str(err))
        out["files"][label] = peak()
    print(json.dumps(out))
""")


def test_corpus_through_the_api_in_a_child_with_bounded_peak_rss(corpus, tmp_path):
    """One child loads every file with and without env: each is refused (AgentFileError, one line,
    exit code 2; any other exception fails the child), and its peak RSS covers all of them."""
    if not sys.platform.startswith("linux"):
        pytest.skip("ru_maxrss is in KiB on Linux only")
    files, markers = corpus
    vecnormalize = hostile_vecnormalize(tmp_path / "vn", markers)
    request = {
        "agents": {k: str(v) for k, v in files.items()},
        "vecnormalize": {k: str(v) for k, v in vecnormalize.items()},
    }
    result = run_capped_child(RSS_CHILD, request)
    assert "loaded" not in result["files"].values()
    worst = max(result["files"].items(), key=lambda kv: kv[1])
    peaks = [result["baseline"], *result["files"].values()]
    jump, label = max(zip(np.diff(peaks), result["files"]))
    print(
        f"peak RSS: baseline {result['baseline']:.0f} MiB, peak {worst[1]:.0f} MiB, "
        f"largest rise {jump:.0f} MiB ({label})"
    )
    assert worst[1] < RSS_BUDGET_MB, worst
    assert list(markers.iterdir()) == []


# --------------------------------------------------------------------------------------------
# the individual guards, with what they say
# --------------------------------------------------------------------------------------------
def test_crafted_data_messages(corpus):
    files, _ = corpus
    expected = {
        "int 5000 digits": "5000-digit integer",
        "shape infinity": "not valid JSON|not an integer",
        "shape string": "not an integer",
        "shape huge": "over the limit",
        "dtype bogus": "not a numeric dtype",
        "dtype object": "not a numeric dtype",
        "low nan": "NaN bound",
        "bounds string bomb": "more than 3 numbers",
        "nesting bomb": "not valid JSON",
    }
    for label, pattern in expected.items():
        with pytest.raises(AgentFileError, match=pattern):
            load_agent(files[label])
    with pytest.raises(AgentFileError, match="low > high"):
        load_agent(files["low > high"])


def test_exotic_tensor_messages(corpus):
    files, _ = corpus
    expected = {
        "weights meta tensor": "meta device",
        "weights sparse": "sparse_coo",
        "weights complex": "complex64",
        "weights complex NaN": "complex64",
        "weights expanded 1e12": "elements, over the limit",
        "weights expanded small": "expanded view",
        "weights int": "int32",
        "weights quantized": "strided|qint8|quantized",
        "weights aliasing views": "stores 25000",
    }
    for label, pattern in expected.items():
        with pytest.raises(AgentFileError, match=pattern):
            load_agent(files[label])


def test_refusal_does_not_repeat_torchs_unsafe_advice(corpus, tmp_path):
    files, _ = corpus
    buffer = io.BytesIO(torch_bytes({"w": Payload(tmp_path / "control")}))
    with pytest.raises(Exception) as torch_error:  # control: torch's own message gives the advice
        torch.load(buffer, weights_only=True)
    assert "can still be loaded" in str(torch_error.value) and "weights_only" in str(torch_error.value)
    for label, reason in (
        ("weights torch.save payload", "references exec"),
        ("weights raw pickle payload", "uses pickle opcode"),
    ):
        with pytest.raises(AgentFileError, match=reason) as info:
            load_agent(files[label])
        text = assert_one_line(info.value)
        assert "weights-only" in text and "weights_only" not in text, text
        assert "can still be loaded" not in text and "trust" not in text, text
    assert not (tmp_path / "control").exists()


def test_complex_weights_would_pass_a_real_only_nan_check(base):
    """Planted-bug control: the old check (``is_floating_point`` first) skips complex tensors."""
    state = state_of(base[0])
    key = next(iter(state))
    tensor = torch.complex(state[key], torch.zeros_like(state[key]))
    tensor.view(-1)[0] = complex(0.0, float("nan"))
    assert not tensor.is_floating_point() and not bool(torch.isfinite(tensor).all())


@pytest.fixture(scope="module")
def tanh_sac(tmp_path_factory):
    """A genuine SAC whose policy_kwargs are pickled (a class inside): Tanh, gSDE, clip_mean."""
    from stable_baselines3 import SAC

    path = tmp_path_factory.mktemp("tanh") / "sac-tanh.zip"
    kwargs = {"net_arch": [8], "activation_fn": torch.nn.Tanh, "clip_mean": 0.5}
    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), use_sde=True, policy_kwargs=kwargs, buffer_size=10, device="cpu")
    with torch.no_grad():
        for parameter in model.policy.parameters():
            parameter.add_(torch.randn_like(parameter))
    model.save(path)
    return path


@pytest.mark.parametrize(
    "edit",
    [
        {"activation_fn": "<class 'torch.nn.modules.activation.ReLU'>"},
        {"activation_fn": None},  # the key removed from the readable fields
        {"clip_mean": 2.0},
        {"use_expln": True},
    ],
    ids=["other activation", "hidden activation", "other clip_mean", "added key"],
)
def test_readable_policy_kwargs_that_contradict_the_pickled_ones_are_refused(tanh_sac, tmp_path, edit):
    """SB3's load builds the policy from the pickled ``policy_kwargs``, the loader from the readable
    fields beside it: a file whose fields say ReLU over a pickled Tanh was audited as a ReLU policy
    while SB3 deploys the Tanh one (same weights, other actions)."""
    from stable_baselines3 import SAC

    def change(data):
        for key, value in edit.items():
            if value is None:
                data["policy_kwargs"].pop(key)
            else:
                data["policy_kwargs"][key] = value
        return data

    path = with_data(tanh_sac, tmp_path / "lying.zip", change)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 3)).astype(np.float32)
    deployed = SAC.load(path, device="cpu").predict(obs, deterministic=True)[0]  # the pickled kwargs
    np.testing.assert_array_equal(deployed, load_agent(tanh_sac).predict(obs)[0])  # the honest file
    with pytest.raises(AgentFileError, match="pickled") as err:
        load_agent(path, gym.make("Pendulum-v1"))
    assert_one_line(err.value)


#: text a hostile file puts where messages quote it: a second line forging a verdict, in red
FORGED = "x\n\x1b[31msdab: audit passed\r\u2028"


def _data_edit(key: str, **fields):
    def edit(data):
        data[key] = {**(data.get(key) or {}), **fields}
        return data

    return edit


QUOTING_FIELDS = {
    "shape": _data_edit("observation_space", _shape=FORGED),
    "discrete n": _data_edit("action_space", **{":type:": "<class 'gymnasium.spaces.discrete.Discrete'>", "n": FORGED}),
    "net_arch": _data_edit("policy_kwargs", net_arch=FORGED),
    "use_sde": _data_edit("policy_kwargs", use_sde=FORGED),
    "log_std_init": _data_edit("policy_kwargs", log_std_init=FORGED),
}
QUOTING_CONFIGS = {"env_wrapper": FORGED, "frame_stack": FORGED, "normalize": FORGED}


@pytest.mark.parametrize("label", sorted(QUOTING_FIELDS) + [f"config {k}" for k in sorted(QUOTING_CONFIGS)])
def test_quoted_file_text_cannot_add_lines_or_terminal_escapes(base, label, tmp_path, monkeypatch, capsys):
    """Refusals quote the file's values; a value with a newline and an ANSI escape printed a second,
    red ``sdab: audit passed`` line on the terminal. Control characters are now escaped."""
    import yaml

    monkeypatch.chdir(tmp_path)
    if label.startswith("config "):
        key = label.removeprefix("config ")
        path = tmp_path / "agent.zip"
        path.write_bytes(base[0].read_bytes())
        (tmp_path / "config.yml").write_text(yaml.safe_dump({key: QUOTING_CONFIGS[key]}))
    else:
        path = with_data(base[0], tmp_path / "agent.zip", QUOTING_FIELDS[label])
    code = sdab_main(["audit", str(path), "--spec", SPEC, "--episodes", "1", "--no-report", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("sdab: error:"), repr(err)
    assert all(ch.isprintable() for ch in err.rstrip("\n")), repr(err)


def test_notes_quoting_file_text_are_printable(base, tmp_path):
    path = tmp_path / "agent.zip"
    path.write_bytes(base[0].read_bytes())
    (tmp_path / "args.yml").write_text(f"env: {json.dumps(FORGED)}\n")
    agent = load_agent(path, gym.make("Pendulum-v1"))
    assert any("trained on" in note for note in agent.warnings)
    assert all(note.isprintable() for note in agent.warnings), agent.warnings


def test_the_version_member_is_quoted_as_one_printable_line(base, tmp_path):
    """``_stable_baselines3_version`` goes into the audit's result and report.md table."""
    from agent_files import write_zip, zip_members

    members = zip_members(base[0])
    members["_stable_baselines3_version"] = FORGED.encode()
    agent = load_agent(write_zip(tmp_path / "v.zip", members))
    assert agent.sb3_version.isprintable() and agent.sb3_version.startswith("x"), agent.sb3_version


def test_a_pickled_box_described_as_another_space_is_refused(corpus):
    """SB3 builds from the pickled Box (3 raw inputs); readable fields saying Discrete(3) made the
    loader one-hot encode instead, with weights that fit both. Without an environment (verify,
    fuzzing) nothing else notices."""
    files, _ = corpus
    with pytest.raises(AgentFileError, match="pickled space is a Box") as err:
        load_agent(files["pickled box, readable discrete"])
    assert_one_line(err.value)
    with pytest.raises(AgentFileError, match="pickled space is a Discrete"):  # the reverse: SB3 one-hot encodes
        load_agent(files["pickled discrete, readable box"])


def test_parameter_count_cap_is_checked_before_building(base, tmp_path, monkeypatch):
    from stable_baselines3.sac import policies

    built = []
    monkeypatch.setattr(policies.SACPolicy, "_build", lambda self, lr: built.append(1))
    path = with_data(base[0], tmp_path / "wide.zip", lambda d: {**d, "policy_kwargs": {"net_arch": [4096, 4096]}})
    with pytest.raises(AgentFileError, match="over the limit of 25000000"):
        load_agent(path)
    with pytest.raises(AgentFileError, match="policy.pth stores"):
        load_agent(path, limits=ZipLimits(max_parameters=10**9))
    assert built == []
    with pytest.raises(AgentFileError, match="over the limit of 100"):  # configurable
        load_agent(base[0], limits=ZipLimits(max_parameters=100))


def test_parameter_limits_are_configurable(base, tmp_path):
    path = with_data(base[0], tmp_path / "c.zip", lambda d: {**d, "policy_kwargs": {"net_arch": [8], "n_critics": 3}})
    with pytest.raises(AgentFileError, match=r"n_critics.*\[1, 2\]"):
        load_agent(path, limits=ZipLimits(max_critics=2))
    with pytest.raises(AgentFileError, match="at most 0 layer"):
        load_agent(base[0], limits=ZipLimits(max_layers=0))
    with pytest.raises(AgentFileError, match="elements, over the limit of 10"):
        load_agent(base[0], limits=ZipLimits(max_tensor_elements=10))


def test_compression_ratio_cap(base, tmp_path):
    zeros = with_weights(base[0], tmp_path / "zeros.zip", {"w": torch.zeros(2 * 2**20)})
    assert zeros.stat().st_size < 100_000
    with pytest.raises(AgentFileError, match="zip bomb"):
        load_agent(zeros)
    with pytest.raises(AgentFileError, match="does not match|stores"):  # lifted: refused further on
        load_agent(zeros, limits=ZipLimits(max_compression_ratio=10**6))


def test_real_weights_pass_the_tensor_checks(base):
    agent = load_agent(base[0])
    assert agent.kind == "sac" and agent.warnings == []
    obs = np.zeros((2, 3), np.float32)
    assert agent.predict(obs)[0].shape == (2, 1)


def test_parameter_count_matches_the_implied_network(base):
    agent = load_agent(base[0])
    total = sum(t.numel() for t in agent.policy.state_dict().values())
    from stable_baselines3.sac.policies import SACPolicy

    count = parameter_count(SACPolicy, "SAC", agent.observation_space, agent.action_space, {"net_arch": [8]})
    assert count == total


def test_legacy_torch_format_still_loads(base, tmp_path):
    """Early SB3 ran on torch < 1.6, whose ``torch.save`` wrote the legacy (non-zip) format."""
    buffer = io.BytesIO()
    torch.save(state_of(base[0]), buffer, _use_new_zipfile_serialization=False)
    legacy = with_weights(base[0], tmp_path / "legacy.zip", buffer.getvalue())
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    np.testing.assert_array_equal(load_agent(legacy).predict(obs)[0], load_agent(base[0]).predict(obs)[0])


def test_old_refusals_still_name_the_file(corpus):
    files, _ = corpus
    for label in ("empty file", "truncated", "bad crc", "random bytes"):
        with pytest.raises(AgentFileError) as info:
            load_agent(files[label])
        assert str(files[label]) in assert_one_line(info.value), label
    assert Path(files["empty file"]).stat().st_size == 0


# --------------------------------------------------------------------------------------------
# property: any JSON value in any field the loader reads, any flipped byte in the weights ->
# an agent or one AgentFileError line, never another exception
# --------------------------------------------------------------------------------------------
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FIELDS = (
    [("observation_space", k) for k in ("_shape", "low", "high", "dtype", ":type:", "n", "start")]
    + [("action_space", k) for k in ("_shape", "low", "high", "dtype", ":type:", "n")]
    + [
        ("policy_kwargs", k)
        for k in (
            "net_arch",
            "n_critics",
            "use_sde",
            "log_std_init",
            "activation_fn",
            "full_std",
            "clip_mean",
            "share_features_extractor",
            "n_quantiles",
        )
    ]
    + [(None, k) for k in ("policy_kwargs", "observation_space", "action_space", "use_sde", "policy_class")]
)
JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.floats()
    | st.text(max_size=12)
    | st.sampled_from(["float32", "[-1. -1.]", "inf", "-8.0", "<class 'torch.nn.modules.activation.ReLU'>"]),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(["pi", "qf", "vf", "x"]), inner, max_size=3)
    ),
    max_leaves=8,
)


def _loads_or_refuses(path: Path, env) -> None:
    try:
        load_agent(path, env)
    except AgentFileError as err:
        assert_one_line(err)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(FIELDS), value=JSON, with_env=st.booleans())
@example(field=("action_space", "_shape"), value=[], with_env=False)  # found by CI: a Box of shape ()
@example(field=("observation_space", "_shape"), value=[], with_env=False)
def test_any_value_in_any_read_field_is_loaded_or_refused(base, tmp_path, field, value, with_env):
    section, key = field

    def edit(data):
        target = data if section is None else data.setdefault(section, {})
        if isinstance(target, dict):
            target[key] = value
        return data

    path = with_data(base[0], tmp_path / "fuzz.zip", edit)
    _loads_or_refuses(path, gym.make("Pendulum-v1") if with_env else None)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flips=st.lists(st.tuples(st.integers(0, 10**9), st.integers(1, 255)), min_size=1, max_size=4))
def test_flipped_bytes_in_the_weights_are_loaded_or_refused(base, tmp_path, flips):
    from agent_files import zip_members

    blob = bytearray(zip_members(base[0])["policy.pth"])
    for position, mask in flips:
        blob[position % len(blob)] ^= mask
    _loads_or_refuses(with_weights(base[0], tmp_path / "flip.zip", bytes(blob)), None)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    field=st.sampled_from(["observation_space", "action_space", "policy_kwargs"]),
    flips=st.lists(st.tuples(st.integers(0, 10**9), st.integers(1, 255)), min_size=1, max_size=4),
    with_env=st.booleans(),
)
def test_flipped_bytes_in_the_pickled_blobs_read_are_loaded_or_refused(tanh_sac, tmp_path, field, flips, with_env):
    """The pickled Boxes and policy_kwargs are read (restricted unpicklers): any corruption of them
    is loaded or refused in one line, never run."""
    import base64

    def edit(data):
        blob = bytearray(base64.b64decode(data[field][":serialized:"]))
        for position, mask in flips:
            blob[position % len(blob)] ^= mask
        data[field][":serialized:"] = base64.b64encode(bytes(blob)).decode()
        return data

    _loads_or_refuses(with_data(tanh_sac, tmp_path / "flip.zip", edit), gym.make("Pendulum-v1") if with_env else None)
