"""certify's verify stage: formal verification of configured agents; only "proved" passes."""

from __future__ import annotations

import pytest
from agent_files import planted_sac, upper_one_spec
from certify_configs import write_verify_config as _config

from sdab_verify.certify import certify
from sdab_verify.certify.config import load_config
from sdab_verify.certify.verifies import verify_settings
from sdab_verify.errors import SdabError
from sdab_verify.vocab import PROVED, loads_strict


def _entries(cert_path) -> list[dict]:
    data = loads_strict((cert_path.parent / (cert_path.name + ".json")).read_text())
    return [c for c in data["checks"] if c["kind"] == "verify"]


def test_a_planted_violation_fails_the_certificate_and_a_safe_network_passes(tmp_path):
    spec = f"{upper_one_spec(tmp_path)}:SPEC"
    spike, zero = planted_sac(tmp_path, spike=True), planted_sac(tmp_path, spike=False)
    agents = f"""
        [[verify.agents]]
        agent = "{spike}"
        spec = "{spec}"
        required = true
        [[verify.agents]]
        agent = "{zero}"
        spec = "{spec}"
        required = true
    """
    cert = certify(_config(tmp_path, agents), quiet=True)
    assert cert.exit_code == 1
    by_agent = {e["agent"]: e for e in _entries(tmp_path / "certificate")}
    assert by_agent[str(zero)]["passed"] and by_agent[str(zero)]["verdict"] == PROVED
    assert not by_agent[str(spike)]["passed"] and by_agent[str(spike)]["verdict"] != PROVED


def test_without_a_flag_a_network_verification_is_informational(tmp_path):
    spec = f"{upper_one_spec(tmp_path)}:SPEC"
    agents = f"""
        [[verify.agents]]
        agent = "{planted_sac(tmp_path, spike=True)}"
        spec = "{spec}"
        [[verify.agents]]
        agent = "{planted_sac(tmp_path, spike=False)}"
        spec = "{spec}"
        required = true
    """
    cert = certify(_config(tmp_path, agents), quiet=True)
    informational, required = sorted(_entries(tmp_path / "certificate"), key=lambda e: e["required"])
    assert (
        not informational["required"]
        and not informational["passed"]
        and informational["name"].startswith("verify/upper-one/")
    )
    assert required["passed"] and cert.exit_code == 0


@pytest.mark.parametrize("bad", ["budget_s = 0", "budget_s = -1.0", "per_spec = 0", "color = 1"])
def test_bad_verify_settings_are_exit_2(tmp_path, bad):
    cfg = load_config(_config(tmp_path, "", settings=bad))
    with pytest.raises(SdabError):
        verify_settings(cfg)
