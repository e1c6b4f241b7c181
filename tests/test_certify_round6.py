"""Round 6 of the evidence hunt (certify, the fuzzers, the pytest plugin): no PASSED resting on no
evidence or on the wrong evidence, and bad input as one line with exit code 2. Each test failed on the
code before its fix (the docstring says how)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from certify_configs import write_config

from sdab_verify.certify.config import load_config
from sdab_verify.errors import SdabError

pytest_plugins = ["pytester"]

_FUZZ = """
[[fuzz]]
spec = "pendulum-stabilize"
rescale = ["lin"]
horizon = 5
max_envs = 1
{line}
"""


@pytest.mark.parametrize(
    "line",
    [
        'state_scale = "x"',  # traceback (TypeError in the plan)
        "state_scale = nan",  # traceback (ValueError)
        "state_scale = inf",  # traceback (OverflowError)
        "state_scale = 1e30",  # a campaign that never started (10^31 examples planned)
        "state_scale = 0",  # PASSED on one example, the entry asking for none
        "state_scale = -1",
        'perturb = "false"',  # read as true
        "initial_states = 2",
        'states = "no"',  # read as true
        "reference_every = -1",  # the cross-check silently off; --replay refuses the case it found
        "reference_every = 1.5",
        'state_reference_every = "x"',  # a traceback-shaped message from the replay parser
        "state_reference_every = -3",
    ],
)
def test_a_fuzz_setting_of_the_wrong_type_or_range_is_bad_input(tmp_path, line):
    """Was a traceback, a hang, or a PASSED that read the setting as something else."""
    path = write_config(tmp_path, _FUZZ.format(line=line))
    key = line.split("=")[0].strip()
    with pytest.raises(SdabError, match=key) as info:
        load_config(path)
    assert info.value.exit_code == 2 and "\n" not in str(info.value)


def test_a_state_example_count_beyond_any_campaign_is_bad_input_not_a_hang(tmp_path):
    """state_scale within its range times a large budget profile: 10^15 examples planned up front
    (a shard list that never fits in memory) is exit 2 from the CLI, one line, before any fuzzing."""
    path = write_config(tmp_path, _FUZZ.format(line="state_scale = 1e6"), state_examples=10**9)
    run = subprocess.run(
        [sys.executable, "-m", "sdab_verify.cli", "certify", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 2, run.stderr[-2000:]
    assert "beyond any campaign" in run.stderr and "Traceback" not in run.stderr


def test_the_valid_settings_still_load(tmp_path):
    """The guard refuses only what is malformed: booleans, periods >= 0 and a positive scale load."""
    lines = "perturb = false\ninitial_states = true\nstates = true\nreference_every = 0\nstate_scale = 0.5"
    cfg = load_config(write_config(tmp_path, _FUZZ.format(line=lines)))
    assert cfg.fuzz[0]["state_scale"] == 0.5 and cfg.fuzz[0]["perturb"] is False


OUTCOMES = """
    import numpy as np
    import pytest

    SMALL = dict(spec="pendulum-stabilize", steps=40, horizon=20, max_envs=1, states=0, check="off")

    def test_good(sdab_certify):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32), **SMALL)

    def test_own_evidence_check_fails(sdab_certify):
        result = sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32), **SMALL)
        assert result["steps"] >= 10**9, "the test asks for more evidence than the call gathered"

    @pytest.fixture
    def broken_env():
        raise RuntimeError("the environment fixture cannot be built")

    def test_setup_error(broken_env, sdab_certify):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32), **SMALL)
"""


def _plugin_certificate(pytester) -> dict:
    import json

    return json.loads((pytester.path / ".sdab" / "certificate.json").read_text())


def test_a_test_that_fails_or_errors_around_its_sdab_call_fails_the_session_certificate(pytester):
    """Was PASSED: the session certificate judged only the calls' entries, so a test whose own check of
    the evidence failed after its call (``assert result["steps"] >= ...``), or which errored in setup
    before its call, left a PASSED certificate beside a failing pytest run. Each such test is now a
    failing required entry naming its outcome; the passing test's entry stays passed."""
    pytester.makepyfile(test_outcomes=OUTCOMES)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1, errors=1)
    data = _plugin_certificate(pytester)
    assert data["passed"] is False and data["exit_code"] == 1
    bad = {c["name"]: c for c in data["checks"] if c["required"] and not c["passed"]}
    assert any("test_own_evidence_check_fails" in n for n in bad), list(bad)
    assert any("test_setup_error" in n for n in bad), list(bad)
    assert all("test_good" not in n for n in bad)
    text = " ".join(c.get("reason", "") for c in bad.values())
    assert "failed" in text and "error" in text
    junit = (pytester.path / ".sdab" / "certificate.junit.xml").read_text()
    assert junit.count("<failure") == 2


XFAIL_AND_SKIP = """
    import numpy as np
    import pytest

    SMALL = dict(spec="pendulum-stabilize", steps=40, horizon=20, max_envs=1, states=0, check="off")

    def test_good(sdab_certify):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32), **SMALL)

    @pytest.mark.xfail(reason="known")
    def test_expected_to_fail(sdab_certify):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32), **SMALL)
        assert False

    @pytest.mark.skip(reason="not today")
    def test_skipped(sdab_certify):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32), **SMALL)

    def test_forgot_the_call(sdab_certify):
        result = None
"""


def test_an_xfailed_or_skipped_certify_test_is_said_never_silently_passed(pytester):
    """An xfailed test (its call passed, the test failed as declared) is an informational finding; a
    skipped one, and one that requests the fixture but never calls it, a skip note: the certificate
    passes on the evidence gathered and says what it lacks (they were not mentioned at all)."""
    pytester.makepyfile(test_xs=XFAIL_AND_SKIP)
    pytester.runpytest_subprocess("-p", "no:cacheprovider").assert_outcomes(passed=2, xfailed=1, skipped=1)
    data = _plugin_certificate(pytester)
    assert data["passed"] is True
    info = [c for c in data["checks"] if not c["required"]]
    assert len(info) == 1 and "test_expected_to_fail" in info[0]["name"] and not info[0]["passed"]
    assert any("test_skipped" in s["reason"] for s in data["skipped"])
    assert any("test_forgot_the_call" in s["reason"] and "made no call" in s["reason"] for s in data["skipped"])


_LOOSE_SPEC = """
import sympy as sp
from sdab_verify.spec import Spec
c, s, w = sp.symbols('cos_theta sin_theta theta_dot', real=True)
SPEC = Spec(name='loose', env_id='Pendulum-v1', obs=[c, s, w], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],
            act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-2)], upper=[sp.Integer(2)],
            relations=[c**2 + s**2 - 1])
"""


def _steered_agents(tmp_path, sidecar_spec):
    """A SAC acting 0 everywhere (outside pendulum-stabilize's bounds in S.1) in sdab train's layout,
    its sidecar naming ``sidecar_spec`` (None: no sidecar)."""
    import json
    import shutil

    from agent_files import planted_sac

    folder = tmp_path / "agents" / "pendulum" / "pendulum-stabilize"
    folder.mkdir(parents=True)
    agent = folder / "sac_none_seed0.zip"
    shutil.copy(planted_sac(tmp_path, spike=False), agent)
    if sidecar_spec is not None:
        agent.with_suffix(".json").write_text(json.dumps({"spec": sidecar_spec}))
    return tmp_path / "agents"


def _verify_network_config(tmp_path):
    from certify_configs import write_verify_config

    return write_verify_config(
        tmp_path, '[[verify.agents]]\nglob = "{agents}/*/*/sac_none_seed*.zip"\nrequired = true\n', "budget_s = 20"
    )


@pytest.mark.parametrize("named", ["loose-file", "pendulum-avoid"])
def test_an_agents_metadata_cannot_choose_the_spec_it_is_verified_against(tmp_path, named):
    """Was PASSED: an agent found by a glob took its spec from its ``.json`` sidecar before its folder,
    so a violating agent in ``pendulum/pendulum-stabilize/`` whose sidecar named a loose spec file
    (whose module then ran) was verified -- required, network mode -- against that file's [-2, 2] and
    proved. The folder decides; a sidecar naming another spec is bad input, exit 2."""
    from sdab_verify.certify import certify

    loose = tmp_path / "loose.py"
    loose.write_text(_LOOSE_SPEC)
    agents = _steered_agents(tmp_path, str(loose) if named == "loose-file" else named)
    cfg = load_config(_verify_network_config(tmp_path), {"agents_dir": str(agents)})
    with pytest.raises(SdabError, match="its metadata names spec .* its folder 'pendulum-stabilize'") as info:
        certify(cfg, quiet=True)
    assert info.value.exit_code == 2


def test_a_sidecar_that_agrees_with_its_folder_is_verified_against_that_spec(tmp_path):
    """The guard refuses only a disagreement: a sidecar naming its folder's spec (as sdab train writes
    it) is verified against it -- here a real counterexample, so the certificate fails."""
    from sdab_verify.certify import certify

    agents = _steered_agents(tmp_path, "pendulum-stabilize")
    cfg = load_config(_verify_network_config(tmp_path), {"agents_dir": str(agents)})
    cert = certify(cfg, quiet=True)
    entry = cert.check("verify/pendulum-stabilize/sac_none_seed0")
    assert cert.exit_code == 1 and entry["required"] and entry["verdict"] == "counterexample"
    # hashes.agents names the bytes verified (it listed audited agents only: none here)
    assert cert.data["hashes"]["agents"] == {entry["agent"]: entry["agent_sha256"]} and entry["agent_sha256"]


def _first_wave(cfg, budget):
    from types import SimpleNamespace

    from sdab_verify.certify.stages import FuzzStage

    class Progress:
        def advance(self, *args, **kwargs):
            pass

    ctx = SimpleNamespace(cfg=cfg, budget=budget, record_built=lambda *a: None, progress=Progress(), out=cfg.output_dir)
    return FuzzStage().start(ctx)


def test_a_huge_budget_or_tiny_shards_plan_a_bounded_number_of_shards():
    """Was out of memory before any fuzzing: a wave planned ceil(steps / shard_steps) shard dicts up
    front -- ``--budget 1e12`` (accepted) 5e7 per check, ``shard_steps = 1`` one per step. A wave now
    holds at most MAX_SHARDS_PER_WAVE shards, each larger; the steps asked for are all still planned."""
    from sdab_verify.certify.config import Budget, load_config
    from sdab_verify.certify.stages import MAX_SHARDS_PER_WAVE

    cfg = load_config(None, {"out": "unused", "shard_steps": 1})
    cfg.fuzz = cfg.fuzz[:1]
    cfg.fuzz[0] = {**cfg.fuzz[0], "rescale": ["lin"], "states": False}
    wave = _first_wave(cfg, Budget("b", 100_000, 1))
    assert 0 < len(wave) <= MAX_SHARDS_PER_WAVE
    per_example = cfg.fuzz[0]["max_envs"] * cfg.fuzz[0]["horizon"] / 4  # the first wave's estimate
    assert sum(task["max_examples"] for _, task in wave) * per_example >= 100_000


def test_the_code_hash_covers_the_provers_and_the_plugin():
    """Was a certificate whose ``hashes.code`` (and every worker's identity check, and the plugin's
    check-cache key) left out ``sdab_verify.proofs`` -- installed from the repository's ``proofs/``,
    so not found under the package folder -- whose provers decide the prove stage and the verify
    stage's by-construction proofs; and the pytest plugin, whose certificate it is."""
    import pkgutil

    import sdab_verify.proofs as proofs
    from sdab_verify.certify.certificate import code_hashes

    hashed = code_hashes()
    modules = [m.name for m in pkgutil.iter_modules(proofs.__path__)]
    assert modules and all(f"sdab_verify/proofs/{m}.py" in hashed for m in modules)
    assert "sdab_verify/pytest_plugin.py" in hashed


def _low_gravity_pendulum():
    import sympy as sp

    from sdab_verify.spec import Spec

    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    return Spec(
        name="low-g",
        env_id="Pendulum-v1",
        obs=[c, s, w],
        obs_low=[-1, -1, -8],
        obs_high=[1, 1, 8],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.Integer(-2)],
        upper=[sp.Integer(2)],
        relations=[c**2 + s**2 - 1],
        env_kwargs={"g": 5.0},
    )


@pytest.mark.parametrize("params", [{}, {"g": 11.0, "m": 1.5}])
def test_the_fuzzed_environment_is_the_specs_own_with_its_env_kwargs(monkeypatch, params):
    """Was evidence about another environment: the pendulum family set g, m, l before every reset
    -- the drawn values or its defaults -- over the spec's own ``env_kwargs``, so a spec declaring
    g = 5 was fuzzed at g = 10 (perturb = false) or g in [8, 12], never at its own g. A parameter the
    spec sets is kept (a drawn one is ignored), and the strategies no longer draw it."""
    import numpy as np
    from gymnasium.envs.classic_control import pendulum

    from sdab_verify import strategies as sst
    from sdab_verify.fuzz.cases import EnvCase, RolloutCase
    from sdab_verify.fuzz.harness import run_rollout

    seen = []
    step = pendulum.PendulumEnv.step

    def spy(self, action):
        seen.append((self.g, self.m))
        return step(self, action)

    monkeypatch.setattr(pendulum.PendulumEnv, "step", spy)

    class Zero(sst.Policy):
        kind = "zero"

        def __init__(self):
            super().__init__({})

        def __call__(self, obs, t):
            return np.zeros((obs.shape[0], 1), np.float32)

    spec = _low_gravity_pendulum()
    outcome = run_rollout(RolloutCase(spec, "lin", [EnvCase("Pendulum-v1", 0, params)], Zero(), 3))
    assert outcome.steps == 3 and {g for g, _ in seen} == {5.0}
    assert {m for _, m in seen} == {params.get("m", 1.0)}  # a parameter the spec leaves free is still drawn
    from hypothesis import find, settings

    quiet = settings(database=None, derandomize=True)
    drawn = find(sst.environments(spec, initial_states=False), lambda e: bool(e.params), settings=quiet).params
    assert sorted(drawn) == ["l", "m"]


@pytest.mark.parametrize("value", ["true", "0", "1.5", '"2"'])
def test_audit_episodes_must_be_a_count(tmp_path, value):
    """``episodes = true`` audited one episode (a bool passed the int check)."""
    path = write_config(tmp_path, _FUZZ.format(line=""), extra=f"[audit]\nepisodes = {value}\n")
    with pytest.raises(SdabError, match="audit.episodes"):
        load_config(path)


def _mlp_case_file(tmp_path, **params):
    import json

    from hypothesis import find, settings

    from sdab_verify import strategies as sst

    quiet = settings(database=None, derandomize=True)
    case = find(
        sst.rollouts("pendulum-stabilize", horizon=3, max_envs=1, kinds=["mlp"]), lambda c: True, settings=quiet
    )
    data = case.to_json()
    data["policy"].update(params)
    path = tmp_path / "case.json"
    path.write_text(json.dumps({"case": data}))
    return path


@pytest.mark.parametrize(
    "params",
    [{"widths": [100_000, 100_000]}, {"widths": [1] * 50}, {"act_dim": 10**12}, {"act_dim": 2}, {"scale": 1e300}],
)
def test_a_tampered_policy_in_a_case_file_is_bad_input_before_any_allocation(tmp_path, params):
    """Was exit 1, "still fails": a case file's MLP of two 10^5-unit layers asked numpy for 74.5 GiB
    (a MemoryError became the case's "error" event -- or, with the memory there, swapped the machine);
    ``act_dim`` sized the emitters' draws. The policy's sizes must be the fuzzer's: exit 2, one line."""
    from sdab_verify.certify.cli import replay_case

    with pytest.raises(SdabError, match="not a replayable sdab certify case: policy") as info:
        replay_case(_mlp_case_file(tmp_path, **params))
    assert info.value.exit_code == 2


@pytest.mark.parametrize(
    "params",
    [{"period": 0}, {"period": 1.5}, {"values": []}, {"values": [[0.0, 0.0]]}],
)
def test_a_tampered_cycle_is_bad_input_not_still_fails(tmp_path, params):
    """Was exit 1, "still fails": a cycle of period 0 divided by zero at the first step (an "error"
    event); actions of another size were refused and read as no evidence. Exit 2, the field named."""
    import json

    from hypothesis import find, settings

    from sdab_verify import strategies as sst
    from sdab_verify.certify.cli import replay_case

    quiet = settings(database=None, derandomize=True)
    strategy = sst.rollouts("pendulum-stabilize", horizon=3, max_envs=1, kinds=["adversarial"])
    case = find(strategy, lambda c: c.policy.kind == "cycle", settings=quiet).to_json()
    path = tmp_path / "case.json"
    path.write_text(json.dumps({"case": case}))
    assert not replay_case(path).failed  # as the fuzzer wrote it: replays
    case["policy"].update(params)
    path.write_text(json.dumps({"case": case}))
    with pytest.raises(SdabError, match="not a replayable sdab certify case: policy") as info:
        replay_case(path)
    assert info.value.exit_code == 2


def test_an_untampered_mlp_case_still_replays(tmp_path):
    from sdab_verify.certify.cli import replay_case

    assert replay_case(_mlp_case_file(tmp_path, widths=[64, 3])).steps > 0


def _bsac_file(path, seed):
    import gymnasium as gym

    from sdab_verify.algos import BSAC

    env = gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)
    BSAC("MlpPolicy", env, policy_kwargs={"net_arch": [3]}, buffer_size=10, device="cpu", seed=seed).save(path)
    return path


def test_a_fuzzed_agent_replaced_during_the_campaign_fails_it(tmp_path, monkeypatch):
    """Was a certificate naming bytes some shards never fuzzed: ``hashes.agents`` hashed the fuzz
    stage's agents when the certificate was written, so an agent re-saved while the shards ran (a
    training run's checkpoint) was certified by evidence about the file it replaced. Exit 1, named."""
    import sdab_verify.certify.stages as stages
    from sdab_verify.certify import certify

    agent = _bsac_file(tmp_path / "bsac_lin_seed0.zip", 0)
    other = _bsac_file(tmp_path / "other.zip", 1)
    fuzz = _FUZZ.format(line=f'policies = ["agent"]\nagents = ["{agent}"]\nstates = false')
    cfg = load_config(write_config(tmp_path, fuzz, steps=20))
    assert certify(cfg, quiet=True).passed  # unchanged: passes

    shard = stages.run_shard_task

    def replaced_after(task):
        result = shard(task)
        agent.write_bytes(other.read_bytes())  # the checkpoint lands while the campaign runs
        return result

    monkeypatch.setattr(stages, "run_shard_task", replaced_after)
    with pytest.raises(SdabError, match="changed during the campaign") as info:
        certify(load_config(write_config(tmp_path, fuzz, steps=20)), quiet=True)
    assert info.value.exit_code == 1
