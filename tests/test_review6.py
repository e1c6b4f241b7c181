"""Review round 6 (H-W): fresh-eyes review of the round's commits (b0dff4b..).

Each test is either a regression test of a fix made here (H-T's files: loading/, audit/, zoo,
traces) or an ``xfail(strict=True)`` naming a bug in a file another helper owns (the recipe is in
the review report); each asserts first that its input is what the fuzzer / SB3 / the tool writes,
so it cannot pass vacuously.
"""

from __future__ import annotations

import copy
import json

import pytest

from sdab_verify.errors import SdabError


# -- sdab certify --replay: a malformed case file read as "still fails" (exit 1) ------------------------
# b8a2967 / d4f2ac0 (fuzz/replay_checks.py) promise that a case file is input: "never 'still fails' /
# 'no longer fails' read from a malformed case". A field the checks do not look at still reaches the
# replay, whose error event then reads as "still fails".
# Fixed in 4cc2744 (every policy field the replay reads is checked): regression tests now.
def _genuine_case(kind: str) -> dict:
    from hypothesis import find, settings

    from sdab_verify import strategies as sst

    quiet = settings(database=None, derandomize=True)
    kinds = ["mlp"] if kind == "mlp" else ["adversarial"]
    strategy = sst.rollouts("pendulum-stabilize", horizon=3, max_envs=1, kinds=kinds)
    return find(strategy, lambda c: c.policy.kind == kind and c.horizon >= 1, settings=quiet).to_json()


def _replay(tmp_path, case: dict):
    from sdab_verify.certify.cli import replay_case

    path = tmp_path / "case.json"
    path.write_text(json.dumps({"case": case}))
    return replay_case(path)


@pytest.mark.parametrize("entries", [["a", "b", "c"], [None, None, None], [[1.0], [2.0], [3.0]]])
def test_review6_mlp_case_with_non_numeric_domain_is_bad_input(tmp_path, entries):
    case = _genuine_case("mlp")
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it: replays, no failure
    case["policy"]["obs_low"] = entries
    with pytest.raises(SdabError, match="policy.obs_low") as info:
        _replay(tmp_path, case)
    assert info.value.exit_code == 2


@pytest.mark.parametrize("field", ["activation", "head"])
def test_review6_mlp_case_with_an_unknown_activation_is_bad_input(tmp_path, field):
    case = _genuine_case("mlp")
    assert case["policy"][field] in ("tanh", "relu", "clip", "sin", "raw")
    case["policy"][field] = "foo"
    with pytest.raises(SdabError, match=f"policy.{field}") as info:
        _replay(tmp_path, case)
    assert info.value.exit_code == 2


@pytest.mark.parametrize("kind", ["constant", "cycle"])
def test_review6_emitter_case_without_its_dtype_is_bad_input(tmp_path, kind):
    case = _genuine_case(kind)
    assert "dtype" in case["policy"]
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it: replays, no failure
    tampered = copy.deepcopy(case)
    del tampered["policy"]["dtype"]
    with pytest.raises(SdabError, match="dtype") as info:
        _replay(tmp_path, tampered)
    assert info.value.exit_code == 2


# -- sdab certify: an agent re-saved between its audit and its verification ---------------------------
# 09189cf fails a campaign whose fuzz-source agent changed while it ran (its evidence is of two files);
# an agent that is audited and verified is the same hole one stage later: the audit ran file A, the
# verify stage then proved file B at the same path, hashes.agents names A (the audit's sha256 wins,
# the verify entry's is setdefault) and the certificate PASSED on evidence about two files.
_AGENTS = "reports/agents/pendulum/pendulum-avoid"


def _audit_and_verify_config(tmp_path, agents) -> str:
    """In-process: one lin agent audited (enforced, one short episode) and verified by construction."""
    from certify_configs import write_audit_and_verify_config

    return write_audit_and_verify_config(tmp_path, f"{agents}/pendulum/pendulum-avoid/bsac_lin_seed*.zip")


def _agent_folder(tmp_path):
    import shutil
    from pathlib import Path

    folder = tmp_path / "agents" / "pendulum" / "pendulum-avoid"
    folder.mkdir(parents=True)
    root = Path(__file__).resolve().parents[1]
    for suffix in (".zip", ".json"):
        shutil.copy(root / _AGENTS / f"bsac_lin_seed0{suffix}", folder / f"bsac_lin_seed0{suffix}")
    return tmp_path / "agents", folder / "bsac_lin_seed0.zip", (root / _AGENTS / "bsac_lin_seed1.zip").read_bytes()


# Fixed in b01e080 (every stage that used an agent used the same bytes): a regression test now.
def test_review6_agent_replaced_between_audit_and_verify_fails_the_campaign(tmp_path, monkeypatch):
    import hashlib

    import sdab_verify.certify.audits as audits
    from sdab_verify.certify import certify
    from sdab_verify.certify.config import load_config

    agents, agent, other = _agent_folder(tmp_path)
    config = _audit_and_verify_config(tmp_path, agents)
    first = certify(load_config(config), quiet=True)
    kinds = {c["kind"] for c in first.data["checks"]}
    assert first.passed and {"audit", "verify"} <= kinds  # unchanged: both stages ran, it passes

    real = audits.run_audit_task

    def resaved_after(task):
        result = real(task)
        agent.write_bytes(other)  # a training run saves its checkpoint after the audit read the file
        return result

    monkeypatch.setattr(audits, "run_audit_task", resaved_after)
    before = hashlib.sha256(agent.read_bytes()).hexdigest()
    try:
        second = certify(load_config(config), quiet=True)
    except SdabError as err:
        assert err.exit_code == 1  # the campaign fails (its evidence is of two files): the fix
        return
    shas = {c["kind"]: c.get("agent_sha256") for c in second.data["checks"] if c.get("agent")}
    assert shas["audit"] == before != shas["verify"]  # the planted re-save happened between the stages
    assert not second.passed


# -- hashes.code: the policy code the audit runs is not hashed ----------------------------------------
# cb6333d made hashes.code (the worker identity, the pytest plugin's check-cache key) cover proofs/ and
# the plugin. An sdab agent (policy_class sdab_verify.algos.BSACPolicy / BTD3Policy) is rebuilt by the
# loader from sdab_verify.algos -- TruncatedNormalActor.forward is what the audit and the fuzz stage's
# agent source execute -- and that file is in no hash: a worker running another algos.py is the same worker.
# Fixed in 8515606 (hashes.code covers algos): a regression test now.
def test_review6_the_code_that_acts_for_an_sdab_agent_is_hashed():
    from pathlib import Path

    from sdab_verify.certify.certificate import code_hashes
    from sdab_verify.loading import load_agent

    agent = load_agent(Path(__file__).resolve().parents[1] / _AGENTS / "bsac_lin_seed0.zip", companions=False)
    acting = type(agent.actor).__module__
    assert acting == "sdab_verify.algos"  # the actor the audit runs is that module's class
    assert f"{acting.replace('.', '/')}.py" in code_hashes()


# -- an output path that is a device or a FIFO is replaced by a regular file ----------------------------
# efe873d checks sdab prove's --report before the proofs (empty, a folder, unwritable), but every
# report is written by sdab_verify.atomic: a temporary file os.replace'd over the target. Run as root,
# `sdab prove --report /dev/null` (the usual "discard it") replaced the machine's /dev/null with a
# regular file (measured in this review, then restored with mknod). A FIFO shows it without harm.
# Fixed in a9b0baa (atomic refuses a location that is not a regular file): a regression test now.
def test_review6_a_report_path_that_is_not_a_regular_file_is_not_replaced(tmp_path):
    import os
    import stat

    from sdab_verify.atomic import write_text_atomic

    fifo = tmp_path / "report.md"
    os.mkfifo(fifo)
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # a fix that writes through must not block here
    try:
        write_text_atomic(fifo, "# report\n")
    except (SdabError, OSError) as err:
        assert "\n" not in str(err)  # refused in one line: fine
    finally:
        os.close(reader)
    assert stat.S_ISFIFO(fifo.stat().st_mode), "the FIFO was replaced by a regular file"


# -- a shipped spec's verdict depends on the machine's load ---------------------------------------------
# The per-obligation time budget (10 s; eb931eb makes it hold inside the region split too) is wall-clock
# (time.perf_counter), so on a loaded machine the shipped pendulum-stabilize's non-empty[0] (about 1
# CPU-second) reaches it and turns unknown: a `make demo` run of this review (load average 4-7 on 2
# cores) FAILED on verify/pendulum-stabilize/bsac_lin_seed0 -- "unknown", 100% of the domain proved,
# 2.2 CPU-s in 12.4 s wall -- and passed on the next two runs. Here the load is simulated: a wall clock
# running 50x faster than the CPU time the check gets (b0dff4b's code turned unknown from 12x, HEAD's at 50x).
# Fixed in 6016227 (check.context.budget_clock: CPU seconds): a regression test now.
def test_review6_a_shipped_verdict_does_not_depend_on_the_machines_load(monkeypatch):
    import time

    from sdab_verify.check import check
    from sdab_verify.spec import load
    from sdab_verify.vocab import PROVED

    spec = load("pendulum-stabilize")
    assert check(spec, rescale="lin", env=None).verdict("non-empty[0]").verdict == PROVED  # an idle machine
    real, origin = time.perf_counter, time.perf_counter()
    monkeypatch.setattr(time, "perf_counter", lambda: origin + 50 * (real() - origin))
    assert check(spec, rescale="lin", env=None).verdict("non-empty[0]").verdict == PROVED


# -- a step that raises leaves the wrappers at the state before it ------------------------------------
# a6850e7: a reset that raises leaves the enforcement and the monitor without a state (the next step
# is ResetNeeded) -- the env had moved, the bounds were the last episode's. A *step* that raises after
# moving the env is the same hole: both wrappers keep the observation from before that step, a caller
# that catches the error and steps on gets actions rescaled into (and checked against) the old state's
# bounds. Here: state 4.0 ([a_L, a_U] = [0.4, 0.9]); the failing step moves it to 9.0 ([0.9, 1.4]);
# the next step executes 0.4 (ã = -1 into the old interval) and the monitor counts nothing.
# Fixed in 15a5749 (a step that raises leaves no state: ResetNeeded): a regression test now.
class _MovesThenRaises:
    """A 1-D env at 4.0 whose first step moves it to 9.0 and raises (a physics error mid-step)."""

    def __new__(cls):
        import gymnasium as gym
        import numpy as np

        class Env(gym.Env):
            def __init__(self):
                self.action_space = gym.spaces.Box(-5, 5, (1,), np.float32)
                self.observation_space = gym.spaces.Box(-10, 10, (1,), np.float64)
                self.state, self.steps, self.executed = 4.0, 0, []

            def reset(self, *, seed=None, options=None):
                self.state = 4.0
                return np.array([self.state]), {}

            def step(self, action):
                self.steps += 1
                if self.steps == 1:
                    self.state = 9.0
                    raise RuntimeError("simulation diverged")
                self.executed.append(float(action[0]))
                return np.array([self.state]), 0.0, False, False, {}

        return Env()


@pytest.mark.parametrize("method", ["lin", None])
def test_review6_a_step_after_a_step_that_raised_is_reset_needed(method):
    import gymnasium as gym
    import numpy as np
    import sympy as sp

    from sdab_verify.spec import Spec
    from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor

    x = sp.Symbol("x", real=True)
    spec = Spec(
        name="t", env_id="T", obs=[x], obs_low=[-10], obs_high=[10], act_low=[-5], act_high=[5],
        lower=[x / 10], upper=[x / 10 + sp.Rational(1, 2)],
    )  # fmt: skip
    inner = _MovesThenRaises()
    monitor = BoundsMonitor(inner, spec)
    env = monitor if method is None else BoundedActionWrapper(monitor, spec, method)
    action = np.array([0.4 if method is None else -1.0], np.float32)  # 0.4 executed either way
    env.reset()
    with pytest.raises(RuntimeError, match="diverged"):
        env.step(action)
    try:
        env.step(action)
    except gym.error.ResetNeeded:
        return  # the fix: no state to bound after a failed step
    assert inner.state == 9.0 and inner.executed == [pytest.approx(0.4)]  # 0.4 ran where a_L = 0.9
    assert monitor.stats.violations > 0, "an action below a_L(9.0) = 0.9 ran and nothing was counted"


# -- an env whose close() raises is "not compared": a float16 env proved in float32 --------------------
# 10ed6f3 guards reading the env's spaces *and* env.close() in one try: a close() that raises (after the
# spaces were read) makes the env "missing". check(env=None) -- what sdab verify --enforce's spec check,
# certify's check stage and the pytest plugin call -- then goes on without the env, in the default
# float32, and proves non-empty for a float16 env that holds no action in [0.1, 0.1 + 1e-5] (885b177's
# case). Before 10ed6f3 that close() was a traceback; with a close() that works it is a counterexample.
# Fixed in 6016227 (the spaces it showed are compared): a regression test now.
def _half_env_spec(name: str, close_raises: bool):
    import gymnasium as gym
    import numpy as np
    import sympy as sp

    from sdab_verify.spec import Spec

    class Half(gym.Env):
        observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float16)

        def reset(self, *, seed=None, options=None):
            return np.zeros(1, np.float32), {}

        def step(self, action):
            return np.zeros(1, np.float32), 0.0, False, False, {}

        def close(self):
            if close_raises:
                raise RuntimeError("renderer already closed")

    gym.register(name, entry_point=Half)
    x = sp.Symbol("x", real=True)
    return Spec(
        name="half", env_id=name, obs=[x], obs_low=[0.0], obs_high=[1.0], act_low=[-1.0], act_high=[1.0],
        lower=[sp.Float(0.1)], upper=[sp.Float(0.1) + sp.Float(1e-5)],
    )  # fmt: skip


def test_review6_an_env_whose_close_raises_is_still_compared(monkeypatch):
    import gymnasium as gym

    from sdab_verify.check import check
    from sdab_verify.vocab import PROVED

    try:
        working = _half_env_spec("Review6Half-v0", close_raises=False)
        assert check(working, rescale="lin", env=None).verdict("non-empty[0]").verdict == "counterexample"
        spec = _half_env_spec("Review6HalfBadClose-v0", close_raises=True)
        try:
            verdict = check(spec, rescale="lin", env=None).verdict("non-empty[0]").verdict
        except SdabError as err:  # refusing the env in one line is sound too
            assert err.exit_code == 2
            return
    finally:
        for name in ("Review6Half-v0", "Review6HalfBadClose-v0"):
            gym.envs.registry.pop(name, None)
    assert verdict != PROVED


# -- a by-construction verify entry that is unknown says "proved 100%" and not why ------------------------
# The `make demo` failure above read "verify/pendulum-stabilize/bsac_lin_seed0: FAILED, unknown (proved
# 100.000%, counterexample 0.000%, unknown 0.000% of the domain)": the entry keeps the search's shares,
# not the failed rescaler proof (or the spec check's unknown obligation) that made the verdict.
# Fixed in a64d71e (the entry keeps why): a regression test now.
def test_review6_an_unknown_by_construction_entry_says_why(monkeypatch):
    from pathlib import Path
    from types import SimpleNamespace

    import sdab_verify.prove as prove
    from sdab_verify.certify.verifies import run_verify_task

    failing = SimpleNamespace(ok=False, failed=lambda: [("L1", "sigma_lin in [a_L, a_U]", "planted")])
    monkeypatch.setattr(prove, "prove", lambda **_kw: failing)  # the rescaler proof does not go through
    agent = Path(__file__).resolve().parents[1] / "reports/agents/pendulum/pendulum-stabilize/bsac_lin_seed0.zip"
    task = {"agent": str(agent), "spec": "pendulum-stabilize", "required": True, "enforce": "lin", "budget_s": 30.0}
    e = run_verify_task({**task, "source": "test"})
    assert e["verdict"] == "unknown" and e["shares"]["proved"] == 1.0  # the search itself proved it all
    assert "L1" in (e.get("reason") or ""), e.get("reason")


# -- a replayed case with a JSON integer beyond the float range --------------------------------------------
# 4cc2744 checks policy.obs_low / obs_high with math.isfinite (and b8a2967 policy.mu so): a JSON integer
# such as 10**400 is a "number" to _numbers (int or float) and math.isfinite(10**400) raises OverflowError
# -- `sdab certify --replay` ends in a traceback; in a constant's value or a cycle's values it passes the
# checks and the first step's cast raises, an "error" event read as "still fails" (exit 1).
# Fixed in f1710a8 (a number is a float or an int within the float range): a regression test now.
@pytest.mark.parametrize(
    "kind, field",
    [("mlp", "obs_low"), ("truncated-normal", "mu"), ("constant", "value"), ("cycle", "values")],
)
def test_review6_a_case_number_beyond_the_float_range_is_bad_input(tmp_path, kind, field):
    family = {"mlp": "mlp", "truncated-normal": "truncated_normal"}.get(kind, "adversarial")
    from hypothesis import find, settings

    from sdab_verify import strategies as sst

    quiet = settings(database=None, derandomize=True)
    strategy = sst.rollouts("pendulum-stabilize", horizon=3, max_envs=1, kinds=[family])
    case = find(strategy, lambda c: c.policy.kind == kind and c.horizon >= 1, settings=quiet).to_json()
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it: replays, no failure
    entries = case["policy"][field]
    huge = 10**400
    case["policy"][field] = [[huge] * len(v) for v in entries] if field == "values" else [huge] * len(entries)
    with pytest.raises(SdabError, match=f"policy.{field}") as info:
        _replay(tmp_path, case)
    assert info.value.exit_code == 2


# Fixed in f1710a8: a regression test now.
def test_review6_an_env_state_beyond_the_float_range_is_bad_input(tmp_path):
    case = _genuine_case("mlp")
    case["envs"][0]["state"] = {"theta": 0.5, "theta_dot": 0.0}
    assert not _replay(tmp_path, case).failed  # a state the fuzzer could write replays
    case["envs"][0]["state"] = {"theta": 10**400, "theta_dot": 0.0}
    with pytest.raises(SdabError, match="state") as info:
        _replay(tmp_path, case)
    assert info.value.exit_code == 2


# -- sdab report: an eval log number beyond the float range ---------------------------------------------
# reproduction/runs._check_types admits an int for the number fields (mean_return, std_return,
# mean_length): a JSON integer such as 10**400 passes as "readable", and `sdab report` later ends in an
# OverflowError traceback (float(record["mean_return"]) in the seed curve). Pre-existing (b0dff4b has it).
def test_review6_an_eval_log_number_beyond_the_float_range_makes_the_run_unreadable(tmp_path):
    import shutil
    from pathlib import Path

    from sdab_verify.reproduction.runs import load_run

    source = Path(__file__).resolve().parents[1] / "reports/agents/pendulum/pendulum-avoid"
    folder = tmp_path / "pendulum" / "pendulum-avoid"
    folder.mkdir(parents=True)
    for suffix in (".json", ".eval.jsonl"):
        shutil.copy(source / f"bsac_lin_seed0{suffix}", folder / f"bsac_lin_seed0{suffix}")
    assert load_run(folder / "bsac_lin_seed0").problem is None  # the committed run is used
    log = folder / "bsac_lin_seed0.eval.jsonl"
    lines = log.read_text().splitlines()
    record = json.loads(lines[1])
    record["mean_return"] = 10**400
    lines[1] = json.dumps(record)
    log.write_text("\n".join(lines) + "\n")
    run = load_run(folder / "bsac_lin_seed0")
    assert run.problem is not None and "unreadable" in run.problem
