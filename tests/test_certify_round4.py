"""Round 4 of the evidence hunt (certify, fuzz harness, pytest plugin) and the hard-bound guarantee
as one property over generated specs.

The hard bound: whatever the spec (:func:`sdab_verify.check.fuzz.spec_strategy`: Piecewise with
gaps, roots, divisions, points, narrow bands), the rescaler, the raw normalized action (NaN, ±inf,
huge, -0.0, ±1 ± ulp) and the observation (NaN, ±inf, thresholds and one ulp beside them,
:func:`sdab_verify.strategies.observations`), a step through :class:`BoundedActionWrapper` into a
recording env of float32 or float64 actions either executes exactly one action -- in the env's
dtype, inside [a_L(s), a_U(s)] as the monitor evaluates them, inside the env's action space -- or
executes nothing and raises one :class:`~sdab_verify.errors.SdabError` line. ``tests/test_rescale.py``
proves the rescalers on raw intervals and ``tests/test_wrappers.py`` the shipped specs; this
closes the gap between them: generated specs through the wrapper itself.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdab_verify import strategies as sst
from sdab_verify.check.fuzz import spec_strategy
from sdab_verify.errors import SdabError
from sdab_verify.wrappers import BoundedActionWrapper

pytest_plugins = ["pytester"]


class RecordingEnv(gym.Env):
    """Executes nothing but records every action it is given; its observation is set by reset."""

    def __init__(self, spec, act_dtype, obs_dtype=np.float64) -> None:
        self.action_space = gym.spaces.Box(
            np.asarray(spec.act_low, np.float64).astype(act_dtype),
            np.asarray(spec.act_high, np.float64).astype(act_dtype),
            dtype=act_dtype,
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (spec.obs_dim,), obs_dtype)
        self.executed: list[np.ndarray] = []
        self._obs = np.zeros(spec.obs_dim, obs_dtype)

    def reset(self, *, seed=None, options=None):
        self._obs = np.asarray(options["obs"], dtype=self.observation_space.dtype)
        return self._obs.copy(), {}

    def step(self, action):
        self.executed.append(np.array(action, copy=True))
        return self._obs.copy(), 0.0, False, False, {}


RAW_SPECIALS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 1.0, -1.0, 5e-324]
RAW_SPECIALS += [float(np.nextafter(1.0, 2.0)), float(np.nextafter(-1.0, -2.0)), float(np.nextafter(1.0, 0.0))]
OBS_SPECIALS = [math.nan, math.inf, -math.inf, 1e308, -0.0, 0.0, 5e-324]


def _raw_actions():
    valid = st.floats(-1.0, 1.0)  # weighted: most actions must execute for the property to say much
    return st.one_of(valid, valid, valid, st.sampled_from(RAW_SPECIALS), st.floats()).map(lambda v: np.array([v]))


@st.composite
def _steps(draw):
    spec, rescale = draw(spec_strategy())
    rescale = draw(st.sampled_from([rescale, "lin", "pwl", "hyp", "clip"]))
    fallback = draw(st.sampled_from([None, "clip"])) if rescale in ("pwl", "hyp") else None
    act_dtype = draw(st.sampled_from([np.float32, np.float64]))
    obs_dtype = draw(st.sampled_from([np.float32, np.float64]))
    inside = sst.observations(spec, dtype=obs_dtype)
    hostile = st.lists(st.one_of(st.sampled_from(OBS_SPECIALS), st.floats()), min_size=2, max_size=2).map(np.array)
    pairs = draw(st.lists(st.tuples(st.one_of(inside, inside, hostile), _raw_actions()), min_size=4, max_size=30))
    action_dtype = draw(st.sampled_from([np.float32, np.float64]))  # what the policy emits
    return spec, rescale, fallback, act_dtype, obs_dtype, pairs, action_dtype


def _assert_hard_bound(spec, rescale, fallback, act_dtype, obs_dtype, pairs, action_dtype) -> dict:
    raw = RecordingEnv(spec, act_dtype, obs_dtype)
    try:
        env = BoundedActionWrapper(raw, spec, rescale, anchor_fallback=fallback)
    except ValueError as err:  # a spec box wider than the float32 action space it rounds to: refused up front
        assert "outside the env's action space" in str(err), err
        return {"refused_env": 1}
    seen = {"executed": 0, "refused": 0}
    space_low, space_high = raw.action_space.low.astype(np.float64), raw.action_space.high.astype(np.float64)
    for obs, action in pairs:
        obs_seen, _ = env.reset(options={"obs": obs})
        before = len(raw.executed)
        try:
            env.step(action.astype(action_dtype))
        except SdabError as err:
            assert len(raw.executed) == before, "an action was executed and then an error raised"
            assert "\n" not in str(err) and str(err), repr(err)
            seen["refused"] += 1
            continue
        assert len(raw.executed) == before + 1
        a = raw.executed[-1]
        assert a.dtype == np.dtype(act_dtype) and a.shape == (spec.act_dim,), (a.dtype, a.shape)
        low, high = spec.bounds(np.asarray(obs_seen, np.float64))  # what the monitor checks against
        a64 = a.astype(np.float64)
        assert np.all(np.isfinite(a64)), a
        assert np.all(low <= a64) and np.all(a64 <= high), (obs_seen, action, a, low, high, rescale)
        assert np.all(space_low <= a64) and np.all(a64 <= space_high), (a, space_low, space_high)
        valid = bool(np.all(np.isfinite(action)) and np.all(np.abs(action.astype(action_dtype)) <= 1))
        assert valid or rescale == "clip", f"an invalid normalized action {action} was executed as {a}"
        seen["executed"] += 1
    return seen


_PROPERTY = settings(max_examples=80, deadline=None, database=None, suppress_health_check=list(HealthCheck))


@_PROPERTY
@given(_steps())
def test_every_executed_action_is_inside_its_bounds_in_the_env_dtype_or_nothing_executes(case):
    _assert_hard_bound(*case)


@pytest.mark.slow
@settings(_PROPERTY, max_examples=3000)
@given(_steps())
def test_many_generated_specs_keep_the_hard_bound(case):
    _assert_hard_bound(*case)


def test_the_hard_bound_property_fails_on_a_planted_off_by_one_ulp(monkeypatch):
    """The property must be able to fail: the executed action one ulp above a_U is caught."""
    import sympy as sp

    from sdab_verify.spec import Spec

    x, y = sp.symbols("x y", real=True)
    spec = Spec(
        name="ulp",
        env_id="Fuzz-v0",
        obs=[x, y],
        obs_low=[-1, -1],
        obs_high=[1, 1],
        act_low=[-3],
        act_high=[3],
        lower=[-1 + x / 4],
        upper=[1 + y / 4],
    )
    original = BoundedActionWrapper.executed_action

    def one_ulp_above(self, a, low, high):
        out = original(self, a, low, high)
        return np.nextafter(high.astype(out.dtype), out.dtype.type(np.inf))

    monkeypatch.setattr(BoundedActionWrapper, "executed_action", one_ulp_above)
    pairs = [(np.array([0.5, 0.25]), np.array([0.3]))]
    with pytest.raises(AssertionError):
        _assert_hard_bound(spec, "lin", None, np.float32, np.float64, pairs, np.float32)
    monkeypatch.setattr(BoundedActionWrapper, "executed_action", original)
    assert _assert_hard_bound(spec, "lin", None, np.float32, np.float64, pairs, np.float32)["executed"] == 1


# =============================================================================================
# Evidence hunt: the pytest plugin's check cache is a file read back
# =============================================================================================
THIRD_SPEC = """
import sympy as sp
from sdab_verify.spec import Spec

x = sp.Symbol("x", real=True)
SPEC = Spec(name="round4-cache", env_id="Pendulum-v1", obs=[x, sp.Symbol("y", real=True), sp.Symbol("z", real=True)],
            obs_low=[-1.0, -1.0, -8.0], obs_high=[1.0, 1.0, 8.0], act_low=[-2.0], act_high=[2.0],
            lower=[-1 + x / 2], upper=[1 + x / 2])
"""


def _tampered(verdicts: dict, how: str) -> object:
    first = next(iter(verdicts))
    if how == "unknown word":  # a verdict outside the vocabulary was read as "not refuted": a pass
        return {**verdicts, first: {**verdicts[first], "verdict": "maybe"}}
    if how == "dropped obligation":  # an obligation missing from the cache was never judged
        return {first: verdicts[first]}
    if how == "not a table":
        return [verdicts[first]]
    if how == "bare string":
        return {k: "proved" for k in verdicts}
    raise AssertionError(how)


@pytest.mark.parametrize("how", ["unknown word", "dropped obligation", "not a table", "bare string", "fifo"])
def test_a_tampered_check_cache_entry_is_checked_again_never_trusted(tmp_path, monkeypatch, how):
    """Each was either a PASS on partial evidence ("maybe" is not "counterexample"; an obligation
    missing from the file was never judged) or an AttributeError/TypeError traceback in the test."""
    from sdab_verify import pytest_plugin
    from sdab_verify.spec import load
    from sdab_verify.vocab import dumps, loads_strict

    path = tmp_path / "cache_spec.py"
    path.write_text(THIRD_SPEC)
    spec = load(str(path))
    out = tmp_path / "out"
    monkeypatch.setattr(pytest_plugin, "_CHECKED", {})
    first = pytest_plugin._check_stage(spec, "pwl", None, "refuted", "t", out)
    [cache] = (out / "check-cache").iterdir()
    stored = loads_strict(cache.read_text())
    honest = stored["verdicts"]
    assert first["verdicts"] == {k: v["verdict"] for k, v in honest.items()} and not first["cached"]
    if how == "fifo":  # a read of it would block for ever
        cache.unlink()
        os.mkfifo(cache)
    else:
        cache.write_text(dumps({**stored, "verdicts": _tampered(honest, how)}))
    monkeypatch.setattr(pytest_plugin, "_CHECKED", {})  # a new session reads the file
    again = pytest_plugin._check_stage(spec, "pwl", None, "refuted", "t", out)
    assert not again["cached"], "a tampered cache entry was reused"
    assert again["verdicts"] == first["verdicts"] and again["passed"] == first["passed"]
    assert loads_strict(cache.read_text())["verdicts"] == honest  # and it is rewritten


def test_a_verdict_outside_the_vocabulary_is_never_a_pass(tmp_path, monkeypatch):
    """Defense in depth: whatever the verdicts say, only "proved" passes an obligation."""
    from sdab_verify import pytest_plugin
    from sdab_verify.spec import load

    path = tmp_path / "cache_spec.py"
    path.write_text(THIRD_SPEC)
    spec = load(str(path))
    names = ["well-defined[0]", "non-empty[0]", "inside-action-space[0]"]
    planted = {n: {"verdict": "proved", "counterexample": None, "reason": ""} for n in names}
    planted["non-empty[0]"]["verdict"] = "probably"
    monkeypatch.setattr(pytest_plugin, "_checked", lambda spec, rescale, out: (planted, True))
    made = pytest_plugin._check_stage(spec, "lin", None, "refuted", "t", tmp_path)
    assert not made["passed"]


# =============================================================================================
# Evidence hunt: an agents folder with agents that cannot be audited among good ones
# =============================================================================================
GOOD_AGENT = Path(__file__).resolve().parents[1] / "reports/agents/pendulum/pendulum-stabilize/bsac_lin_seed0.zip"


def _agents_with(tmp_path, bad: str) -> Path:
    folder = tmp_path / "agents" / "pendulum" / "pendulum-stabilize"
    folder.mkdir(parents=True)
    shutil.copy(GOOD_AGENT, folder / "bsac_lin_seed0.zip")
    if bad == "dangling symlink":
        (folder / "bsac_lin_seed1.zip").symlink_to(folder / "gone.zip")
    elif bad == "folder":
        (folder / "bsac_lin_seed1.zip").mkdir()
    elif bad == "fifo":
        os.mkfifo(folder / "bsac_lin_seed1.zip")
    return tmp_path / "agents"


@pytest.mark.parametrize("bad", ["dangling symlink", "folder", "fifo"])
def test_an_agent_the_audit_glob_matches_but_cannot_read_is_never_skipped_silently(tmp_path, bad):
    """Was PASSED on the one good agent: the matched bsac_lin_seed1.zip (a dangling link, a folder,
    a FIFO) was dropped without a word, although a corrupt zip in its place is exit 2."""
    from sdab_verify.certify import certify, load_config

    agents = _agents_with(tmp_path, bad)
    config = tmp_path / "c.toml"
    config.write_text(
        f'out = "{tmp_path / "out"}"\nworkers = 1\n[prove]\nenabled = false\n'
        "[budget.default]\nsteps = 10\nstate_examples = 1\naudit_episodes = 1\naudit_max_steps = 3\n"
        '[[audit.agents]]\nglob = "{agents}/*/*/*.zip"\nenforce = "lin"\n'
    )
    with pytest.raises(SdabError, match="bsac_lin_seed1.zip") as err:
        certify(load_config(config, {"agents_dir": str(agents)}), quiet=True)
    assert err.value.exit_code == 2 and "\n" not in str(err.value)


@pytest.mark.parametrize("key, value", [("max_envs", 10**6), ("horizon", 10**10), ("steps", 10**13)])
def test_the_plugin_refuses_sizes_beyond_any_run_before_building_anything(key, value):
    """max_envs = 10**6 built a million env stacks up front (memory), as the certify config did."""
    from sdab_verify import pytest_plugin

    with pytest.raises(SdabError, match=f"{key} must be at most"):
        pytest_plugin._validate({key: value}, "refuted", 0, 1)
    pytest_plugin._validate({key: 5}, "refuted", 0, 1)


# =============================================================================================
# Evidence hunt: a spec whose environment has the wrong shape
# =============================================================================================
CARTPOLE_SPEC = """
import sympy as sp
from sdab_verify.spec import Spec

a, b, c, d = sp.symbols("a b c d", real=True)
SPEC = Spec(name="round4-cartpole", env_id="CartPole-v1", obs=[a, b, c, d], obs_low=[-4.8, -10, -0.42, -10],
            obs_high=[4.8, 10, 0.42, 10], act_low=[-1.0], act_high=[1.0], lower=[-1 + 0 * a], upper=[1 + 0 * a])
"""


def test_a_fuzzed_spec_whose_env_has_a_discrete_action_space_is_bad_input(tmp_path):
    """Was fuzz-states PASSED on an int64 "action space" (Discrete(2)'s dtype) beside fuzz-rollouts
    failing with "no evidence: 0 executed steps", exit 1: a wrong env is bad input, named in one line."""
    from sdab_verify.certify import certify, load_config

    spec = tmp_path / "cartpole_spec.py"
    spec.write_text(CARTPOLE_SPEC)
    config = tmp_path / "c.toml"
    config.write_text(
        f'workers = 1\nout = "{tmp_path / "out"}"\n[prove]\nenabled = false\n'
        "[budget.default]\nsteps = 50\nstate_examples = 3\n"
        f'[[fuzz]]\nspec = "{spec}:SPEC"\nrescale = ["lin"]\nhorizon = 3\nmax_envs = 1\n'
    )
    with pytest.raises(SdabError, match="Discrete") as err:
        certify(load_config(config), quiet=True)
    assert err.value.exit_code == 2 and "\n" not in str(err.value) and "CartPole-v1" in str(err.value)


def test_a_check_with_zero_steps_names_why_its_first_example_failed():
    """'no evidence: 0 executed steps' hid the cause (the env could not be stepped at all)."""
    from sdab_verify.certify.certificate import sampled_entry
    from sdab_verify.certify.kinds import describe_failure

    total = {"steps": 0, "examples": 3, "violations": 0, "outside_action_space": 0, "reference_disagreements": 0}
    e = sampled_entry("fuzz-rollouts/x/lin", "fuzz-rollouts", total, None, False, seconds=0.0)
    e["counterexample"] = {"summary": "error at env 0: ValueError: the env has Discrete(2)"}
    assert describe_failure(e).startswith("no evidence") and "Discrete(2)" in describe_failure(e)


def test_a_fuzzed_agent_of_another_spec_is_bad_input(tmp_path):
    """A lunar agent in a pendulum [[fuzz]] entry was exit 1, "no evidence: 0 executed steps" (SB3's
    ValueError on the observation shape taken for a crash of the policy)."""
    from sdab_verify.certify import certify, load_config

    lunar = Path(__file__).resolve().parents[1] / "reports/agents/lunar/lunar-stabilize/bsac_lin_seed0.zip"
    config = tmp_path / "c.toml"
    config.write_text(
        f'workers = 1\nout = "{tmp_path / "out"}"\n[prove]\nenabled = false\n'
        "[budget.default]\nsteps = 20\nstate_examples = 1\n"
        '[[fuzz]]\nspec = "pendulum-stabilize"\nrescale = ["lin"]\nhorizon = 3\nmax_envs = 1\nstates = false\n'
        f'policies = ["agent"]\nagents = ["{lunar}"]\n'
    )
    with pytest.raises(SdabError, match="another spec") as err:
        certify(load_config(config), quiet=True)
    assert err.value.exit_code == 2 and "bsac_lin_seed0.zip" in str(err.value)


@pytest.mark.parametrize("option", ["--sdab-output", "--sdab-certificate"])
def test_an_unusable_plugin_output_location_is_a_usage_error_before_any_test(pytester, option):
    """Was a traceback inside the first sdab_certify call (the marker could not be written)."""
    blocked = pytester.path / "a-file"
    blocked.write_text("not a folder")
    pytester.makepyfile(test_x="def test_x():\n    pass\n")
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", option, str(blocked / "sub" / "x"))
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    assert "a-file" in "\n".join(result.stderr.lines) and "Traceback" not in result.stderr.str()


# =============================================================================================
# Evidence hunt: what "steps" counts when episodes end at once, and a policy that raises somewhere
# =============================================================================================
class _EndsAtOnce(gym.Env):
    """Pendulum's spaces; every step ends the episode. Counts the actions it really executed."""

    executed = 0

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(np.array([-1, -1, -8], np.float32), np.array([1, 1, 8], np.float32))
        self.action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.array([1.0, 0.0, 0.0], np.float32), {}

    def step(self, action):
        type(self).executed += 1
        return np.array([1.0, 0.0, 0.0], np.float32), 0.0, True, False, {}


def test_steps_count_only_what_the_environment_executed_when_every_episode_ends_at_once(tmp_path):
    """The vector env resets an ended sub-env on the next step, ignoring its action: those must not count."""
    from sdab_verify.certify import certify_policy

    _EndsAtOnce.executed = 0
    made = certify_policy(
        "pendulum-stabilize", env_factory=_EndsAtOnce, steps=60, kinds=("adversarial",), output_dir=tmp_path
    )
    assert made["passed"] and made["steps"] == _EndsAtOnce.executed > 0, (made["steps"], _EndsAtOnce.executed)


def test_a_policy_that_raises_on_some_states_fails_the_check_never_counts_them_as_checked(tmp_path):
    from sdab_verify.certify import certify_policy

    def policy(obs):
        if np.any(obs[:, 2] > 1.0):  # some states: theta_dot > 1
            raise RuntimeError("my policy cannot act here")
        return np.zeros((obs.shape[0], 1), np.float32)

    made = certify_policy("pendulum-stabilize", policy, steps=400, output_dir=tmp_path)
    assert not made["passed"] and made["counterexample"] is not None
    assert "RuntimeError: my policy cannot act here" in made["counterexample"]["summary"]


def test_an_audit_entry_carries_the_training_env_claim_the_audit_compared():
    """The audit reports when rl-zoo's files say the agent trained on another env (never applied);
    the certificate's entry dropped it, so the claim was invisible in CI."""
    from sdab_verify.certify.audits import _audit_entry

    result = {"steps": 10, "violations": 0, "verdict": "pass", "spec": "pendulum-stabilize", "episodes": 1,
              "training_env_mismatch": "trained on Pendulum-v1 with {'g': 3.0}, audited without"}  # fmt: skip
    task = {"agent": "a/b/sac.zip", "enforce": None, "source": "test", "anchor_fallback": None}
    assert _audit_entry(task, {"result": result})["training_env_mismatch"] == result["training_env_mismatch"]
