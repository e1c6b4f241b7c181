"""Regression tests of H-X's fixes for review 6 (tests/test_review6.py's strict xfails), and the
holes found next to them: each starts from what the fuzzer / the tool writes, so it cannot pass
vacuously, and each fails on the code before its fix."""

from __future__ import annotations

import copy
import json

import pytest

from sdab_verify.errors import SdabError


# -- sdab certify --replay: every field of a case's policy the replay reads --------------------------
def _genuine_case(kind: str) -> dict:
    from hypothesis import find, settings

    from sdab_verify import strategies as sst

    quiet = settings(database=None, derandomize=True)
    family = {"mlp": "mlp", "truncated-normal": "truncated_normal"}.get(kind, "adversarial")
    strategy = sst.rollouts("pendulum-stabilize", horizon=3, max_envs=1, kinds=[family])
    case = find(strategy, lambda c: c.policy.kind == kind and c.horizon >= 1, settings=quiet).to_json()
    if kind == "random-extremes":  # the fuzzer's valid_only=True variant: it replays without a failure
        case["policy"]["valid_only"] = True
    return case


def _replay(tmp_path, case: dict):
    from sdab_verify.certify.cli import replay_case

    path = tmp_path / "case.json"
    path.write_text(json.dumps({"case": case}))
    return replay_case(path)


_MISSING = object()

TAMPERED = [
    ("mlp", "seed", _MISSING),
    ("mlp", "seed", -1),
    ("mlp", "act_dim", _MISSING),
    ("mlp", "dtype", "float16"),
    ("mlp", "activation", _MISSING),
    ("mlp", "head", None),
    ("mlp", "obs_high", ["nan", 1.0, 1.0]),  # the json_safe spelling of NaN: a float again when read
    ("mlp", "obs_low", [True, False, True]),
    ("mlp", "scale", "nan"),
    ("random-extremes", "valid_only", _MISSING),
    ("random-extremes", "valid_only", "no"),
    ("random-extremes", "seed", _MISSING),
    ("random-extremes", "act_dim", _MISSING),
    ("random-extremes", "dtype", _MISSING),
    ("truncated-normal", "seed", _MISSING),
    ("truncated-normal", "dtype", _MISSING),
    ("cycle", "dtype", "int8"),
]


@pytest.mark.parametrize(
    ("kind", "field", "value"), TAMPERED, ids=[f"{k}-{f}-{'missing' if v is _MISSING else v}" for k, f, v in TAMPERED]
)
def test_a_tampered_policy_field_is_bad_input_naming_it(tmp_path, kind, field, value):
    case = _genuine_case(kind)
    assert field in case["policy"]  # the fuzzer writes the field
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it: replays, no failure
    tampered = copy.deepcopy(case)
    if value is _MISSING:
        del tampered["policy"][field]
    else:
        tampered["policy"][field] = value
    with pytest.raises(SdabError, match=f"policy.{field}") as info:
        _replay(tmp_path, tampered)
    assert info.value.exit_code == 2


@pytest.mark.parametrize("path", [3, None, ""])
def test_an_agent_case_whose_path_is_not_a_path_is_bad_input(tmp_path, path):
    """os.stat(3) stats file descriptor 3: an agent case's path must be a file's path."""
    case = _genuine_case("constant")
    case["policy"] = {"kind": "agent", "path": path}
    with pytest.raises(SdabError, match="policy.path") as info:
        _replay(tmp_path, case)
    assert info.value.exit_code == 2


# -- hashes.code: every module the certifying code runs ----------------------------------------------
#: modules of sdab_verify the certifying code imports that decide no verdict (one-line errors, atomic
#: writes, a silenced stdout, the package's version string -- recorded in hashes.versions)
_DECIDES_NOTHING = {"errors", "atomic", "quiet", "__version__", ""}


def _imported_sdab_modules(hashed: dict[str, str]) -> set[str]:
    """The top-level sdab_verify modules / subpackages imported anywhere in the hashed files."""
    import ast
    from pathlib import Path

    import sdab_verify
    import sdab_verify.proofs as proofs

    package, provers = Path(sdab_verify.__file__).parent, Path(proofs.__path__[0])
    found: set[str] = set()
    for name in hashed:
        where = Path(name).relative_to("sdab_verify")
        path = package / where if (package / where).is_file() else provers / where.relative_to("proofs")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sdab_verify"):
                parts = node.module.split(".")
                found |= {parts[1]} if len(parts) > 1 else {a.name for a in node.names}
            elif isinstance(node, ast.Import):
                found |= {a.name.split(".")[1] for a in node.names if a.name.startswith("sdab_verify.")}
    return found


def test_every_module_the_certifying_code_imports_is_hashed():
    """Was: sdab_verify.algos (the policy classes an sdab agent is rebuilt with), hyperparams (their
    std clamp), traces / trace_reader (the audit's margins), cli / inputs (the parsers of every
    stage's input) were in no hash -- a worker running another algos.py was the same worker."""
    from sdab_verify.certify.certificate import code_hashes

    hashed = code_hashes()
    covered = {_top(name) for name in hashed}
    missing = _imported_sdab_modules(hashed) - covered - _DECIDES_NOTHING
    assert not missing, f"imported by the certifying code, in no hash: {sorted(missing)}"
    assert {"algos", "distributions", "rescale", "_rescale_kernels", "wrappers", "spec", "spec_compile"} <= covered
    assert "loading" in covered and "sdab_verify/loading/policy.py" in hashed


def _top(name: str) -> str:
    """``sdab_verify/loading/policy.py`` -> ``loading``; ``sdab_verify/algos.py`` -> ``algos``."""
    top = name.split("/")[1]
    return top[:-3] if top.endswith(".py") else top


# -- a by-construction verify entry that is not proved says why ---------------------------------------
_STABILIZE_LIN = "reports/agents/pendulum/pendulum-stabilize/bsac_lin_seed0.zip"


def _verify_entry() -> dict:
    from pathlib import Path

    from sdab_verify.certify.verifies import run_verify_task

    agent = Path(__file__).resolve().parents[1] / _STABILIZE_LIN
    task = {"agent": str(agent), "spec": "pendulum-stabilize", "required": True, "enforce": "lin", "budget_s": 30.0}
    return run_verify_task({**task, "source": "test"})


def test_an_entry_unknown_by_its_spec_check_names_the_open_obligation(monkeypatch):
    """Was: the certificate said 'unknown (proved 100.000%, ...)' -- the spec check's unknown
    obligation that made the verdict was in no entry."""
    from types import SimpleNamespace

    import sdab_verify.check as check_module
    from sdab_verify.certify.kinds import kind_of

    real = check_module.check

    def one_open(*args, **kwargs):
        checked = real(*args, **kwargs)
        first = checked.obligations[0]
        opened = SimpleNamespace(name=first.name, verdict="unknown", method=first.method)
        return SimpleNamespace(obligations=[opened, *checked.obligations[1:]], environment=checked.environment)

    monkeypatch.setattr(check_module, "check", one_open)
    e = _verify_entry()
    assert e["verdict"] == "unknown" and not e["passed"] and e["shares"]["proved"] == 1.0
    assert "spec check" in e["reason"] and "unknown" in e["reason"]
    text = kind_of(e).describe(e)
    assert "spec check" in text and "proved 100.000%" in text  # the why, and what the search found


def test_a_proved_entry_has_no_reason():
    e = _verify_entry()
    assert e["verdict"] == "proved" and e["passed"] and "reason" not in e


# -- an agent's bytes are the same in every stage that used it ----------------------------------------
@pytest.mark.parametrize("spelled", ["relative"])  # absolute: tests/test_review6.py's case, the other way round
def test_an_agent_verified_as_other_bytes_then_restored_fails_the_campaign(tmp_path, monkeypatch, spelled):
    """The review's case, the other way round and restored: the file is re-saved while the verify
    stage reads it and put back after, so the file at the end is the audit's -- the certificate
    named the audit's bytes and passed a proof about others. ``relative``: the verify entry names
    the file by a relative path, the audit by an absolute one -- still one file."""
    import shutil
    from pathlib import Path

    from certify_configs import write_audit_and_verify_config

    import sdab_verify.certify.verifies as verifies
    from sdab_verify.certify import certify
    from sdab_verify.certify.config import load_config

    root = Path(__file__).resolve().parents[1] / "reports/agents/pendulum/pendulum-avoid"
    folder = tmp_path / "agents" / "pendulum" / "pendulum-avoid"
    folder.mkdir(parents=True)
    for suffix in (".zip", ".json"):
        shutil.copy(root / f"bsac_lin_seed0{suffix}", folder / f"bsac_lin_seed0{suffix}")
    agent, other = folder / "bsac_lin_seed0.zip", (root / "bsac_lin_seed1.zip").read_bytes()
    glob = f"{tmp_path / 'agents'}/pendulum/pendulum-avoid/bsac_lin_seed*.zip"
    monkeypatch.chdir(tmp_path)
    verify_glob = "agents/pendulum/pendulum-avoid/bsac_lin_seed*.zip" if spelled == "relative" else glob
    config = write_audit_and_verify_config(tmp_path, glob, verify_glob)
    real = verifies.run_verify_task

    def swapped_while_verified(task):
        original = agent.read_bytes()
        agent.write_bytes(other)
        try:
            return real(task)
        finally:
            agent.write_bytes(original)  # the file at the end is the one the audit ran

    monkeypatch.setattr(verifies, "run_verify_task", swapped_while_verified)
    with pytest.raises(SdabError, match="changed during the campaign") as info:
        certify(load_config(str(config)), quiet=True)
    assert info.value.exit_code == 1 and "bsac_lin_seed0.zip" in str(info.value)
    monkeypatch.setattr(verifies, "run_verify_task", real)  # the twin: the same campaign, untouched, passes
    assert certify(load_config(str(config)), quiet=True).passed


def test_hashes_agents_names_the_bytes_checked_not_a_file_saved_since(tmp_path, monkeypatch):
    """Was: the certificate hashed the fuzz stage's agents again when it was written, after the
    check that they were unchanged -- a checkpoint saved in between was named as what was fuzzed."""
    import hashlib

    import gymnasium as gym
    from certify_configs import write_config

    import sdab_verify.certify.campaign as campaign
    from sdab_verify.algos import BSAC
    from sdab_verify.certify import certify
    from sdab_verify.certify.config import load_config

    def bsac(path, seed):
        env = gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)
        BSAC("MlpPolicy", env, policy_kwargs={"net_arch": [3]}, buffer_size=10, device="cpu", seed=seed).save(path)
        return path

    agent, other = bsac(tmp_path / "bsac_lin_seed0.zip", 0), bsac(tmp_path / "other.zip", 1)
    fuzzed = hashlib.sha256(agent.read_bytes()).hexdigest()
    fuzz = (
        '[[fuzz]]\nspec = "pendulum-stabilize"\nrescale = ["lin"]\nhorizon = 5\nmax_envs = 1\n'
        f'policies = ["agent"]\nagents = ["{agent}"]\nstates = false\n'
    )
    real = campaign.build_certificate

    def saved_just_before_written(*args, **kwargs):
        agent.write_bytes(other.read_bytes())
        return real(*args, **kwargs)

    monkeypatch.setattr(campaign, "build_certificate", saved_just_before_written)
    cert = certify(load_config(write_config(tmp_path, fuzz, steps=20)), quiet=True, write=False)
    assert hashlib.sha256(agent.read_bytes()).hexdigest() != fuzzed  # the planted save happened
    assert cert.data["hashes"]["agents"][str(agent)] == fuzzed


@pytest.mark.parametrize(
    ("field", "value"), [("state_dtype", "float16"), ("state_dtype", "float64"), ("action_dtypes", "float16")]
)
def test_a_state_case_in_a_dtype_the_fuzzer_does_not_write_is_bad_input(tmp_path, field, value):
    """Was replayed: a float16 state or action rounds the fuzzer's values (1 + ulp, refused, is 1.0
    in float16), a float64 state of a float32 environment is not the state the fuzzer drew."""
    from hypothesis import find, settings

    from sdab_verify import strategies as sst

    quiet = settings(database=None, derandomize=True)
    case = find(sst.state_cases("pendulum-stabilize", max_states=2), lambda c: True, settings=quiet).to_json()
    assert case["state_dtype"] == "float32" and set(case["action_dtypes"]) <= {"float32", "float64"}
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it: replays
    case[field] = value if field == "state_dtype" else [value] * len(case["actions"])
    with pytest.raises(SdabError, match=field) as info:
        _replay(tmp_path, case)
    assert info.value.exit_code == 2


# -- the case's own counts and seeds (lead, after H-X's report) --------------------------------------
@pytest.mark.parametrize(
    "where, value",
    [("horizon", 1.5), ("horizon", "3"), ("horizon", True), ("reference_every", -1), ("env seed", 1.5),
     ("env seed", "0")],
)  # fmt: skip
def test_a_case_count_or_seed_that_is_no_integer_is_bad_input(tmp_path, where, value):
    """``int()`` read a tampered env seed 1.5 as 1 (another case replayed, "no longer fails") and a
    horizon "3" as 3."""
    case = _genuine_case("mlp")
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it
    tampered = copy.deepcopy(case)
    if where == "env seed":
        tampered["envs"][0]["seed"] = value
    else:
        tampered[where] = value
    with pytest.raises(SdabError, match="not a non-negative integer") as info:
        _replay(tmp_path, tampered)
    assert info.value.exit_code == 2


# -- an agent's normalization statistics are part of its identity (lead, after H-X's report) ----------
def test_the_statistics_read_are_named_by_the_digest_of_their_bytes(tmp_path):
    import hashlib

    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from sdab_verify.loading.vecnormalize import load_vecnormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    venv.save(tmp_path / "vecnormalize.pkl")
    stats = load_vecnormalize(tmp_path / "vecnormalize.pkl", obs_shape=(3,))
    assert stats.sha256 == hashlib.sha256((tmp_path / "vecnormalize.pkl").read_bytes()).hexdigest()


def _entries(first: str | None, second: str | None) -> list[dict]:
    agent = "agents/pendulum/pendulum-stabilize/sac_seed0.zip"
    return [
        {"name": "audit/a", "kind": "audit", "agent": agent, "agent_sha256": "a" * 64, "normalization_sha256": first},
        {
            "name": "verify/a",
            "kind": "verify",
            "agent": agent,
            "agent_sha256": "a" * 64,
            "normalization_sha256": second,
        },
    ]


@pytest.mark.parametrize("second", ["c" * 64, None])
def test_statistics_re_saved_between_the_audit_and_the_verification_fail_the_campaign(second):
    """The zip's bytes were the same in both stages, the vecnormalize.pkl beside it not: the audit ran
    one agent and the verification another (an agent's statistics change its actions)."""
    from sdab_verify.certify.campaign import _require_unchanged

    _require_unchanged({}, _entries("b" * 64, "b" * 64))  # the twin: the same statistics pass
    _require_unchanged({}, _entries(None, None))  # and so does an agent without statistics
    with pytest.raises(SdabError, match="normalization statistics of .* changed") as info:
        _require_unchanged({}, _entries("b" * 64, second))
    assert info.value.exit_code == 1


def test_an_entry_that_never_loaded_the_agent_is_not_compared_for_statistics():
    """An audit that failed before loading names no bytes (agent_sha256 None): its missing statistics
    digest says nothing about what the verification read."""
    from sdab_verify.certify.campaign import _require_unchanged

    entries = _entries(None, "b" * 64)
    entries[0]["agent_sha256"] = None
    _require_unchanged({}, entries)
