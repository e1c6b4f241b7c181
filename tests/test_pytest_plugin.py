"""The pytest11 plugin `sdab`: the sdab_certify fixture (check, states, rollouts), the sdab marker, the
session certificate -- and no pass without evidence."""

import json
import textwrap
import xml.etree.ElementTree as ET

pytest_plugins = ["pytester"]

PASSING = """
    import gymnasium as gym
    import numpy as np
    import pytest

    def cautious(obs):
        return np.zeros((obs.shape[0], 1), np.float32)

    @pytest.mark.sdab(spec="pendulum-stabilize", rescale="lin", steps=400, horizon=40, max_envs=2, states=30)
    def test_user_policy_in_user_env(sdab_certify):
        result = sdab_certify(policy=cautious, env_factory=lambda: gym.make("Pendulum-v1"))
        assert result["passed"] and result["steps"] > 0
        assert set(result["stages"]) == {"check", "fuzz-states", "fuzz-rollouts"}

    @pytest.mark.sdab("lunar-stabilize", steps=300, horizon=30, max_envs=2, states=20)
    def test_generated_policies_in_the_specs_env(sdab_certify):
        sdab_certify(rescale="hyp", anchor_fallback="clip")
"""

# a spec whose interval is empty in a corner the rollouts rarely reach (theta_dot > 7.99)
EMPTY_CORNER_SPEC = """
    import sympy as sp
    from sdab_verify.spec import Spec

    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    SPEC = Spec(name="empty-corner", env_id="Pendulum-v1", obs=[c, s, w], obs_low=[-1.0, -1.0, -8.0],
                obs_high=[1.0, 1.0, 8.0], act_low=[-2.0], act_high=[2.0],
                lower=[sp.Piecewise((sp.Rational(3, 2), w > sp.Rational(799, 100)), (-2, True))],
                upper=[sp.Piecewise((1, w > sp.Rational(799, 100)), (2, True))], anchor=[0],
                relations=[c**2 + s**2 - 1])
"""

FAILING = """
    import pathlib
    import gymnasium as gym
    import numpy as np
    import pytest
    from sdab_verify import wrappers

    SPEC_FILE = str(pathlib.Path(__file__).with_name("empty_corner.py"))

    @pytest.mark.sdab(spec="pendulum-stabilize", steps=400, horizon=40, max_envs=2, states=0, check="off")
    def test_broken_enforcement_is_caught(sdab_certify, monkeypatch):
        # planted bug: the wrapper executes the top of the static action space, ignoring a_U(s)
        monkeypatch.setattr(wrappers.BoundedActionWrapper, "executed_action",
                            lambda self, a, low, high: np.full(low.shape, 2.0, self._env_dtype))
        sdab_certify(policy=lambda obs: np.ones((obs.shape[0], 1), np.float32))

    def test_empty_interval_region_is_refuted(sdab_certify):
        # the user's own env: no perturbed initial states, so 200 steps of rollouts never reach the corner
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32), spec=SPEC_FILE, steps=200,
                     horizon=20, max_envs=1, states=0, env_factory=lambda: gym.make("Pendulum-v1"))

    def test_unnormalized_actions_fail_fast(sdab_certify):
        sdab_certify(policy=lambda obs: np.full((obs.shape[0], 1), 3.0, np.float32), spec="pendulum-stabilize",
                     steps=100000, states=0, check="off", max_refusals=20)

    def test_no_budget_is_no_pass(sdab_certify):
        sdab_certify(spec="pendulum-stabilize", steps=0)
"""


def _strict_json_files(root):
    from sdab_verify.vocab import loads_strict

    files = sorted(root.rglob("*.json"))
    for path in files:
        loads_strict(path.read_text())
    return files


def test_plugin_certifies_and_writes_the_certificate(pytester):
    pytester.makepyfile(test_user=PASSING)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--junitxml=junit.xml")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(["*sdab: 2 certification call(s), 0 failed; certificate *certificate.json*"])
    data = json.loads((pytester.path / ".sdab" / "certificate.json").read_text())
    assert data["passed"] and len(data["checks"]) == 6  # check, states, rollouts per call
    assert {c["kind"] for c in data["checks"]} == {"check", "fuzz-states", "fuzz-rollouts"}
    sampled = [c for c in data["checks"] if c["kind"] != "check"]
    assert all(c["steps"] > 0 and c["p_upper_95"] is not None for c in sampled)
    # the real duration and a hash of the plugin's configuration
    per_check = sum(data["timing"]["per_check"].values())
    assert data["timing"]["seconds"] >= per_check > 0
    assert len(data["config"]["sha256"]) == 64 and data["plugin_config"]["calls"]
    props = {p.get("name"): p.get("value") for p in ET.parse(pytester.path / "junit.xml").getroot().iter("property")}
    assert int(props["sdab_steps"]) > 0 and float(props["sdab_p_upper_95"]) < 1
    assert _strict_json_files(pytester.path / ".sdab")


def test_check_stage_is_cached_by_spec_content(tmp_path, monkeypatch):
    """In-process and on disk (a later session); a changed spec is checked again."""
    from sdab_verify import pytest_plugin
    from sdab_verify.spec import load

    calls = []
    import sdab_verify.check as check_module

    real = check_module.check
    monkeypatch.setattr(check_module, "check", lambda *a, **k: calls.append(a) or real(*a, **k))
    monkeypatch.setattr(pytest_plugin, "_CHECKED", {})
    spec = load("pendulum-stabilize")
    first, cached = pytest_plugin._checked(spec, "lin", tmp_path)
    assert not cached and len(calls) == 1 and first["non-empty[0]"]["verdict"] == "proved"
    assert pytest_plugin._checked(spec, "lin", tmp_path) == (first, True)
    monkeypatch.setattr(pytest_plugin, "_CHECKED", {})  # a new session: from the disk cache
    assert pytest_plugin._checked(spec, "lin", tmp_path) == (first, True) and len(calls) == 1
    pytest_plugin._checked(load("pendulum-avoid"), "lin", tmp_path)
    assert len(calls) == 2


def test_plugin_fails_without_real_evidence(pytester):
    pytester.makepyfile(test_failing=FAILING, empty_corner=EMPTY_CORNER_SPEC)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--sdab-certificate", "out/cert")
    result.assert_outcomes(failed=4)
    result.stdout.fnmatch_lines(
        [
            "*sdab: test_failing.py::test_broken_enforcement_is_caught: fuzz-rollouts: violation*",
            "*shrunk case:*counterexamples*",
            "*trace:*.rrd*",
        ]
    )
    result.stdout.fnmatch_lines(["*test_empty_interval_region_is_refuted: check: counterexample: non-empty?0?*"])
    result.stdout.no_fnmatch_line("*test_empty_interval_region_is_refuted: fuzz-rollouts*")  # only the check sees it
    result.stdout.fnmatch_lines(["*last 20 actions were all refused*3.0*normalized actions*"])
    result.stdout.fnmatch_lines(["*test_no_budget_is_no_pass: steps must be an integer >= 1, got 0*"])
    data = json.loads((pytester.path / "out" / "cert.json").read_text())
    assert not data["passed"]
    broken = next(c for c in data["checks"] if "broken" in c["name"])
    assert broken["counterexample"]["size"]["envs"] == 1
    outputs = [p for p in (pytester.path / ".sdab").rglob("*") if p.is_file()]
    assert outputs and not [p for p in outputs if ":" in p.name]  # CI artifact uploads refuse ':'
    _strict_json_files(pytester.path / ".sdab")
    _strict_json_files(pytester.path / "out")


def test_marker_arguments_are_checked(pytester):
    pytester.makepyfile(
        test_bad="""
        import pytest

        @pytest.mark.sdab(spec="pendulum-stabilize", stpes=10)
        def test_typo(sdab_certify):
            sdab_certify()
    """
    )
    # in-process (no env, no check, no fuzzing runs): a child interpreter would only add its start-up
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "--sdab-steps", "0")
    result.stderr.fnmatch_lines(["*--sdab-steps must be >= 1*"])
    result = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    result.stdout.fnmatch_lines(["*unknown argument(s) stpes*"])
    assert result.ret != 0


# -- passes that rest on no evidence (adversarial inputs) ---------------------------------------------------------
def test_a_check_cache_entry_that_does_not_name_the_code_is_not_trusted(tmp_path, monkeypatch):
    """Was a pass: the disk cache was keyed by the package *version*, so verdicts stored by older code
    (the same version string; here planted as all 'proved') were reused for a spec they refute."""
    from sdab_verify import pytest_plugin
    from sdab_verify.spec import load
    from sdab_verify.vocab import versions

    spec_file = tmp_path / "empty_corner.py"
    spec_file.write_text(textwrap.dedent(EMPTY_CORNER_SPEC))
    spec = load(str(spec_file))
    monkeypatch.setattr(pytest_plugin, "_CHECKED", {})
    verdicts, cached = pytest_plugin._checked(spec, "lin", tmp_path)
    assert not cached and verdicts["non-empty[0]"]["verdict"] == "counterexample"
    (entry_file,) = (tmp_path / "check-cache").iterdir()
    stored = json.loads(entry_file.read_text())
    planted = {k: {**v, "verdict": "proved"} for k, v in stored["verdicts"].items()}
    # what the old code wrote: (spec content, rescaler, package version), nothing about the code
    old_key = [stored["key"][0], "lin", versions().get("sdab-verify")]
    for key in (old_key, [*stored["key"][:-1], "0" * 64]):  # ... and an entry written by other code
        entry_file.write_text(json.dumps({"key": key, "verdicts": planted}))
        monkeypatch.setattr(pytest_plugin, "_CHECKED", {})
        again, cached = pytest_plugin._checked(spec, "lin", tmp_path)
        assert not cached and again["non-empty[0]"]["verdict"] == "counterexample"


SMALL = """
    import os, signal
    import numpy as np
    import pytest

    @pytest.mark.sdab(spec="pendulum-stabilize", steps=60, horizon=20, max_envs=1, states=5, check="off")
    def test_small(sdab_certify):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32))
        if os.environ.get("KILL_AFTER_CALL"):
            os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_session_does_not_leave_the_last_passing_certificate(pytester, monkeypatch):
    """Was a pass: the certificate was written only at the session's end, so a session killed after
    its calls (CI timeout, OOM) left the previous session's passing certificate in place."""
    pytester.makepyfile(test_small=SMALL)
    pytester.runpytest_subprocess("-p", "no:cacheprovider").assert_outcomes(passed=1)
    cert = pytester.path / ".sdab" / "certificate.json"
    assert json.loads(cert.read_text())["passed"] is True
    monkeypatch.setenv("KILL_AFTER_CALL", "1")
    pytester.runpytest_subprocess("-p", "no:cacheprovider")
    data = json.loads(cert.read_text())
    assert data["passed"] is False and data["complete"] is False and "NOT a passing certificate" in data["reason"]


DRIFTING = """
    import pathlib
    import sympy as sp
    from sdab_verify.spec import Spec
    c, s, w = sp.symbols("c s w", real=True)
    _count = pathlib.Path(__file__).with_name("loads.txt")
    n = int(_count.read_text()) if _count.exists() else 0
    _count.write_text(str(n + 1))
    # the same within one load (a load runs the module twice), another bound on the next load
    SPEC = Spec(name="drifting-pendulum", env_id="Pendulum-v1", obs=[c, s, w], obs_low=[-1, -1, -8],
                obs_high=[1, 1, 8], act_low=[-2], act_high=[2], lower=[sp.Integer(-2)],
                upper=[sp.Rational(2) - sp.Rational(n // 2, 10)])
"""

TWO_CALLS = """
    import pathlib
    import numpy as np
    import pytest

    SPEC_FILE = str(pathlib.Path(__file__).with_name("drifting.py"))

    @pytest.mark.sdab(spec=SPEC_FILE, steps=40, horizon=20, max_envs=1, states=3)
    @pytest.mark.parametrize("i", [0, 1])
    def test_call(sdab_certify, i):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32))
"""


def test_a_spec_built_differently_by_two_calls_fails(pytester):
    """Was a pass: each call loaded the module again (and its rollouts once more per example), so the
    session certified several different specs under one name."""
    pytester.makepyfile(test_two=TWO_CALLS, drifting=DRIFTING)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*spec 'drifting-pendulum' was built differently*test_two.py::test_call?0?*"])
    data = json.loads((pytester.path / ".sdab" / "certificate.json").read_text())
    assert data["passed"] is False


def test_an_unknown_obligation_is_never_a_passed_check(tmp_path, monkeypatch):
    """Was a pass: with check='refuted' (the default) an obligation the checker could not decide
    made a check entry 'passed'. Now it is an informational finding (the call goes on, as
    documented: 'refuted' fails only on a counterexample); check='proved' fails the call."""
    import dataclasses

    import sdab_verify.check as check_module
    from sdab_verify import pytest_plugin
    from sdab_verify.spec import load

    real = check_module.check

    def undecided(*args, **kwargs):
        result = real(*args, **kwargs)
        first = dataclasses.replace(result.obligations[0], verdict="unknown", reason="timeout")
        return dataclasses.replace(result, obligations=[first, *result.obligations[1:]])

    monkeypatch.setattr(check_module, "check", undecided)
    monkeypatch.setattr(pytest_plugin, "_CHECKED", {})
    spec = load("pendulum-stabilize")
    refuted = pytest_plugin._check_stage(spec, "lin", None, "refuted", "pytest/t", tmp_path)
    assert refuted["unknown"] and not refuted["passed"] and not refuted["required"]
    proved = pytest_plugin._check_stage(spec, "lin", None, "proved", "pytest/t", tmp_path)
    assert not proved["passed"] and proved["required"]


def test_an_interrupted_session_writes_no_passing_certificate(pytester):
    """Was a pass: ^C (or a CI cancel sending SIGINT) after some calls still wrote a complete,
    passing certificate of whatever had run."""
    pytester.makepyfile(
        test_small=SMALL.replace(
            'if os.environ.get("KILL_AFTER_CALL"):\n            os.kill(os.getpid(), signal.SIGKILL)',
            "raise KeyboardInterrupt",
        )
    )
    pytester.runpytest_subprocess("-p", "no:cacheprovider")
    data = json.loads((pytester.path / ".sdab" / "certificate.json").read_text())
    assert data["passed"] is False and data["complete"] is False and data["checks"]
    assert "interrupted" in data["reason"]
