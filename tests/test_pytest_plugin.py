"""The pytest11 plugin `sdab`: the sdab_certify fixture, the sdab marker, the session certificate."""
import json
import xml.etree.ElementTree as ET

pytest_plugins = ["pytester"]

PASSING = """
    import gymnasium as gym
    import numpy as np
    import pytest

    def cautious(obs):
        return np.zeros((obs.shape[0], 1), np.float32)

    @pytest.mark.sdab(spec="pendulum-stabilize", rescale="lin", steps=400, horizon=40, max_envs=2)
    def test_user_policy_in_user_env(sdab_certify):
        result = sdab_certify(policy=cautious, env_factory=lambda: gym.make("Pendulum-v1"))
        assert result["passed"] and result["steps"] > 0

    @pytest.mark.sdab("lunar-stabilize", steps=300, horizon=30, max_envs=2)
    def test_generated_policies_in_the_specs_env(sdab_certify):
        sdab_certify(rescale="hyp", anchor_fallback="clip")
"""

BROKEN = """
    import numpy as np
    import pytest
    from sdab_verify import wrappers

    @pytest.mark.sdab(spec="pendulum-stabilize", steps=400, horizon=40, max_envs=2)
    def test_broken_enforcement_is_caught(sdab_certify, monkeypatch):
        # planted bug: the wrapper executes the top of the static action space, ignoring a_U(s)
        monkeypatch.setattr(wrappers.BoundedActionWrapper, "executed_action",
                            lambda self, a, low, high: np.full(low.shape, 2.0, self._env_dtype))
        sdab_certify(policy=lambda obs: np.ones((obs.shape[0], 1), np.float32))
"""


def test_plugin_certifies_and_writes_the_certificate(pytester):
    pytester.makepyfile(test_user=PASSING)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--junitxml=junit.xml")
    result.assert_outcomes(passed=2)
    result.stdout.fnmatch_lines(["*sdab: 2 certification call(s), 0 failed; certificate *certificate.json*"])
    data = json.loads((pytester.path / ".sdab" / "certificate.json").read_text())
    assert data["passed"] and len(data["checks"]) == 2
    assert all(c["steps"] > 0 and c["p_upper_95"] is not None for c in data["checks"])
    props = {p.get("name"): p.get("value") for p in ET.parse(pytester.path / "junit.xml").getroot().iter("property")}
    assert int(props["sdab_steps"]) > 0 and float(props["sdab_p_upper_95"]) < 1


def test_plugin_fails_the_test_with_the_shrunk_counterexample(pytester):
    pytester.makepyfile(test_broken=BROKEN)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--sdab-certificate", "out/cert")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*sdab: pytest/test_broken.py::test_broken_enforcement_is_caught: violation*",
                                 "*shrunk case:*counterexamples*", "*trace:*.rrd*"])
    data = json.loads((pytester.path / "out" / "cert.json").read_text())
    assert not data["passed"] and data["checks"][0]["counterexample"]["size"]["envs"] == 1


def test_marker_arguments_are_checked(pytester):
    pytester.makepyfile(test_bad="""
        import pytest

        @pytest.mark.sdab(spec="pendulum-stabilize", stpes=10)
        def test_typo(sdab_certify):
            sdab_certify()
    """)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.stdout.fnmatch_lines(["*unknown argument(s) stpes*"])
    assert result.ret != 0
