"""Round 5 of the evidence hunt (certify, its verify stage, the pytest plugin): no PASSED resting on no
evidence or on the wrong evidence. Each test failed on the code before its fix (the docstring says how)."""

from __future__ import annotations

import json

import pytest
from agent_files import planted_sac, upper_one_spec
from certify_configs import write_verify_config

from sdab_verify.certify import certify
from sdab_verify.certify.config import load_config
from sdab_verify.errors import SdabError
from sdab_verify.vocab import loads_strict

pytest_plugins = ["pytester"]


def _config(tmp_path, body: str) -> str:
    return write_verify_config(tmp_path, body, settings="budget_s = 20")


def _certificate(tmp_path) -> dict:
    return loads_strict((tmp_path / "certificate.json").read_text())


def test_the_rescaler_proofs_alone_do_not_pass_a_certificate(tmp_path):
    """Was PASSED: a config naming only agents to verify (or audit) under ``{agents}``, run without
    ``--agents``, skipped those stages and passed on the ``prove`` check alone -- the rescaler proofs,
    which say nothing about a spec or a policy (the hole an empty config was already refused for).
    The rule lives in the certificate builder that every campaign uses; its files all say why."""
    from sdab_verify.certify import build_certificate, write_certificate
    from sdab_verify.certify.certificate import entry
    from sdab_verify.certify.render import closing_summary

    prove = entry("prove", "prove", True, required=True, obligations=17)
    skipped = [{"stage": "verify", "reason": "no configured agent found (sdab certify --agents DIR)"}]
    data = build_certificate(
        [prove], source="c.toml", sha256="0" * 64, seed=0, output_dir="o", budget={}, skipped=skipped
    )
    assert data["passed"] is False and data["exit_code"] == 1
    assert "rescaler proofs alone" in closing_summary(data)
    data["budget"] = {"name": "default", "steps": 100}
    paths = write_certificate(data, tmp_path / "certificate")
    assert "rescaler proofs alone" in paths["junit"].read_text() and "FAILED" in paths["md"].read_text()
    check = entry("check/s/lin", "check", True, required=True)  # a spec's check beside them: a pass
    assert build_certificate([prove, check], source="c", sha256="0", seed=0, output_dir="o", budget={})["passed"]


def _an_agent_and_an_unmatched_lin_entry(tmp_path, extra: str = "") -> tuple:
    """A safe agent verified by a required entry, and a required lin entry that matches nothing in
    the (empty) --agents folder; ``extra``: more keys of that entry."""
    spec = f"{upper_one_spec(tmp_path)}:SPEC"
    zero = planted_sac(tmp_path, spike=False)
    (tmp_path / "agents").mkdir()
    body = f"""
        [[verify.agents]]
        agent = "{zero}"
        spec = "{spec}"
        required = true
        [[verify.agents]]
        glob = "{{agents}}/*/*/*_lin_seed*.zip"
        enforce = "lin"
        {extra}
    """
    return zero, body


def test_a_required_verify_entry_that_finds_no_agent_fails(tmp_path):
    """Was PASSED: with ``--agents DIR`` given, a required ``[[verify.agents]]`` entry matching no agent
    in it was dropped without a word (another entry found its agent, so not even a 'skipped' note):
    the certificate passed without the formal evidence the config required."""
    zero, body = _an_agent_and_an_unmatched_lin_entry(tmp_path)
    cfg = load_config(_config(tmp_path, body), {"agents_dir": str(tmp_path / "agents")})
    cert = certify(cfg, quiet=True)
    checks = {c["name"]: c for c in _certificate(tmp_path)["checks"]}
    assert checks[f"verify/upper-one/{zero.stem}"]["passed"]
    missing = [c for c in checks.values() if c["kind"] == "verify" and not c["passed"]]
    assert len(missing) == 1 and missing[0]["required"] and "no evidence" in missing[0]["reason"]
    assert "_lin_seed" in missing[0]["reason"] and cert.exit_code == 1


def test_missing_ok_turns_an_unmatched_required_verify_entry_into_a_skip_note_only(tmp_path):
    """The packaged default's lin entry describes sdab train's layout (``missing_ok = true``): a folder
    without such agents is noted, not failed. The same entry without the key still fails, and a
    non-boolean value is bad input."""
    zero, body = _an_agent_and_an_unmatched_lin_entry(tmp_path, "missing_ok = true")
    cfg = load_config(_config(tmp_path, body), {"agents_dir": str(tmp_path / "agents")})
    cert = certify(cfg, quiet=True)
    data = _certificate(tmp_path)
    assert [c["name"] for c in data["checks"] if c["kind"] == "verify"] == [f"verify/upper-one/{zero.stem}"]
    assert any("verify.agents[1] matches no agent" in s["reason"] for s in data["skipped"])
    assert cert.exit_code == 0
    bad = load_config(_config(tmp_path, body.replace("missing_ok = true", 'missing_ok = "yes"')), {})
    with pytest.raises(SdabError, match=r"verify\.agents\[1\]\.missing_ok must be true or false"):
        certify(bad, quiet=True)


CRASHING_CALL = """
    import numpy as np
    import pytest

    @pytest.mark.sdab(spec="pendulum-stabilize", steps=40, horizon=20, max_envs=1, states=0, check="off")
    def test_good(sdab_certify):
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32))

    @pytest.mark.sdab(spec="pendulum-stabilize", steps=40, horizon=20, max_envs=1, states=0, check="off")
    def test_crashing_call(sdab_certify, monkeypatch):
        def internal_error(**kwargs):
            raise RuntimeError("an internal error of the rollout stage")

        monkeypatch.setattr("sdab_verify.certify.certify_policy", internal_error)
        sdab_certify(policy=lambda obs: np.zeros((obs.shape[0], 1), np.float32))
"""


def test_a_call_that_raises_is_in_the_session_certificate_as_a_failure(pytester):
    """Was PASSED: a ``sdab_certify`` call that raised anything but SdabError (an internal error, a
    failure to write its counterexample, a misspelt keyword's TypeError) left no entry, and the
    session certificate passed on the other calls' evidence although one of its calls certified nothing."""
    pytester.makepyfile(test_calls=CRASHING_CALL)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    data = json.loads((pytester.path / ".sdab" / "certificate.json").read_text())
    bad = [c for c in data["checks"] if not c["passed"]]
    assert data["passed"] is False and len(bad) == 1 and bad[0]["required"]
    assert "test_crashing_call" in bad[0]["name"] and "RuntimeError: an internal error" in bad[0]["error"]


def test_a_call_with_an_unknown_keyword_or_a_bad_value_is_bad_input_not_a_quiet_run(tmp_path):
    """Was a pass or a traceback: ``anchor_fallback="bogus"`` (recorded in the certificate, never
    applied), ``reference_every=-1`` and ``seed="x"`` ran and PASSED; an unknown keyword was a TypeError."""
    import pytest

    from sdab_verify.errors import SdabError
    from sdab_verify.pytest_plugin import _run_stages

    base = {"spec": "pendulum-stabilize", "steps": 20, "horizon": 5, "max_envs": 1, "check": "off", "states": 0}
    for bad in ({"anchor_fallback": "bogus"}, {"reference_every": -1}, {"seed": "x"}, {"seed": 1.5}, {"horizn": 5}):
        with pytest.raises(SdabError):
            _run_stages({**base, **bad}, "n", tmp_path, {}, "here")


def test_a_fuzz_entry_records_the_policy_sources_that_ran(tmp_path):
    """Was silent: ``policies = ["agent"]`` whose agents matched nothing in ``--agents DIR`` fuzzed the
    adversarial source instead (the wrapper's property holds for any policy) and the entry did not say
    which sources ran: it read as the trained agents' evidence."""
    (tmp_path / "agents").mkdir()
    body = """
        [[fuzz]]
        spec = "pendulum-stabilize"
        rescale = ["lin"]
        policies = ["agent"]
        agents = ["{agents}/pendulum/pendulum-stabilize/bsac_*.zip"]
        horizon = 20
        max_envs = 1
    """
    cfg = load_config(_config(tmp_path, body), {"agents_dir": str(tmp_path / "agents")})
    certify(cfg, budget=200, quiet=True)
    data = _certificate(tmp_path)
    rollouts = next(c for c in data["checks"] if c["kind"] == "fuzz-rollouts")
    assert rollouts["policies"] == ["adversarial"]
    assert any("agent source is not used" in s["reason"] for s in data["skipped"])


def test_an_agent_matched_by_entries_of_different_modes_is_bad_input(tmp_path):
    """Was a silent drop: the first entry matching an agent wins, so an informational (network-mode)
    ``[[verify.agents]]`` or monitor-mode ``[[audit.agents]]`` entry listed before a required or
    enforced one took its agents, and the required evidence was never produced -- not even noted."""
    import pytest

    from sdab_verify.certify.campaign import planned_tasks
    from sdab_verify.errors import SdabError

    zero = planted_sac(tmp_path, spike=False)
    spec = f"{upper_one_spec(tmp_path)}:SPEC"
    verify_body = f"""
        [[verify.agents]]
        glob = "{tmp_path}/*.zip"
        spec = "{spec}"
        [[verify.agents]]
        agent = "{zero}"
        spec = "{spec}"
        required = true
    """
    with pytest.raises(SdabError, match=r"verify.agents\[0\].*verify.agents\[1\]"):
        planned_tasks(load_config(_config(tmp_path, verify_body)))
    audit_body = f"""
        [[audit.agents]]
        glob = "{tmp_path}/*.zip"
        spec = "{spec}"
        [[audit.agents]]
        agent = "{zero}"
        spec = "{spec}"
        enforce = "lin"
    """
    with pytest.raises(SdabError, match=r"audit.agents\[0\].*audit.agents\[1\]"):
        planned_tasks(load_config(_config(tmp_path, audit_body)))
    same = verify_body.replace("required = true", "required = false")  # the same mode twice: the first wins
    assert len(planned_tasks(load_config(_config(tmp_path, same)))["tasks"]["verify"]) == 1
    # the required/enforced entry first and a catch-all of another mode after it: the first wins, nothing lost
    first = verify_body.split("[[verify.agents]]")
    reordered = "[[verify.agents]]" + first[2] + "[[verify.agents]]" + first[1]
    tasks = planned_tasks(load_config(_config(tmp_path, reordered)))["tasks"]["verify"]
    assert len(tasks) == 1 and tasks[0]["required"]
