"""``sdab audit --formal``: rollouts that miss a planted violation pass on their own; the formal
verifier after them finds it and the audit fails; a safe network passes both."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from agent_files import planted_sac as _sac
from agent_files import upper_one_spec as _spec

from sdab_verify.audit import audit
from sdab_verify.cli import main
from sdab_verify.vocab import FAIL, PASS, PROVED, loads_strict


def test_rollouts_miss_the_spike_but_the_formal_audit_fails(tmp_path):
    spec = f"{_spec(tmp_path)}:SPEC"
    agent = _sac(tmp_path, spike=True)
    plain = audit(agent, spec, episodes=2, max_steps=50, report_dir=None)
    assert plain["verdict"] == PASS and plain["steps"] > 0  # sampling alone says "pass"
    formal = audit(agent, spec, episodes=2, max_steps=50, report_dir=tmp_path / "r", formal_budget_s=60)
    assert formal["verdict"] == FAIL and formal["formal"]["verdict"] != PROVED
    assert any("formal verification" in f for f in formal["failures"])
    report = loads_strict((Path(formal["report"]) / "report.json").read_text())
    assert report["formal"]["verdict"] == formal["formal"]["verdict"]


def test_formal_audit_of_a_safe_network_passes_and_cli_exit_codes(tmp_path, capsys):
    spec = f"{_spec(tmp_path)}:SPEC"
    agent = _sac(tmp_path, spike=False)
    rc = main(
        [
            "audit",
            str(agent),
            "--spec",
            spec,
            "--episodes",
            "1",
            "--max-steps",
            "20",
            "--formal",
            "--formal-budget",
            "30",
            "--report-dir",
            str(tmp_path / "r"),
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["formal"]["verdict"] == PROVED and out["verdict"] == PASS
    assert main(["audit", str(agent), "--spec", spec, "--formal", "--formal-budget", "0", "--no-report"]) == 2


def test_formal_audit_of_a_bounded_agent_without_enforce_keeps_the_rollout_evidence(tmp_path):
    repo = Path(__file__).resolve().parents[1]
    agent = repo / "reports/agents/pendulum/pendulum-stabilize/bsac_lin_seed0.zip"
    if not agent.exists():
        pytest.skip("shipped agent missing")
    result = audit(agent, "pendulum-stabilize", episodes=1, max_steps=20, report_dir=None, formal_budget_s=10)
    assert result["verdict"] == FAIL and result["steps"] == 20 and "formal" in result


def _vecnormalize_beside(agent: Path, shift: float) -> Path:
    """rl-zoo's layout: ``<dir>/<stem>/vecnormalize.pkl``, observation statistics that shift cos_theta."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    norm = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), norm_obs=True)
    norm.obs_rms.mean = np.array([shift, 0.0, 0.0])
    norm.obs_rms.var = np.ones(3)
    path = agent.parent / agent.stem / "vecnormalize.pkl"
    path.parent.mkdir(parents=True, exist_ok=True)
    norm.save(str(path))
    return path


@pytest.mark.parametrize("shift, deployed_safe", [(-3.0, True), (0.5, False)])
def test_formal_audit_of_a_normalized_agent_verifies_the_policy_as_deployed(tmp_path, shift, deployed_safe):
    """Behind rl-zoo's statistics the deployed policy is pi((obs - mean) / sqrt(var + eps)), another
    function than the raw network. With mean -3 the network's input is cos_theta + 3 in [2, 4],
    which never reaches the spike at 0.123 (safe as deployed, though the raw network is not); with
    mean 0.5 it is cos_theta - 0.5, which does (cos_theta = 0.623). The verdict must follow the
    deployed policy either way (it once followed the raw network, or refused to decide)."""
    spec = f"{_spec(tmp_path)}:SPEC"
    import hashlib

    agent = _sac(tmp_path, spike=True)
    statistics = _vecnormalize_beside(agent, shift=shift)
    result = audit(agent, spec, episodes=1, max_steps=10, report_dir=None, formal_budget_s=60)
    # the statistics that ran are named by their bytes (certify compares them across stages)
    digest = hashlib.sha256(statistics.read_bytes()).hexdigest()
    assert result["normalization_sha256"] == digest
    if shift < 0:  # and so does a verification of it (once: the digest does not depend on the verdict)
        from sdab_verify.spec import load
        from sdab_verify.verify import verify_agent

        verified = verify_agent(agent, load(spec), budget_s=2, marabou=False)
        assert verified.agent["normalization_sha256"] == digest
    if deployed_safe:
        assert result["formal"]["verdict"] == PROVED and result["verdict"] == PASS, result["formal"]
    else:
        assert result["formal"]["verdict"] != PROVED and result["verdict"] == FAIL, result["formal"]


def test_an_internal_failure_of_the_verifier_is_unknown_and_keeps_the_rollouts(tmp_path, monkeypatch):
    """A bug inside the verifier (any exception) must not lose the rollout evidence with a traceback."""
    import sdab_verify.verify as verify

    def broken(*_args, **_kwargs):
        raise RuntimeError("planted internal failure\nsecond line")

    monkeypatch.setattr(verify, "verify_agent", broken)
    spec = f"{_spec(tmp_path)}:SPEC"
    result = audit(_sac(tmp_path, spike=False), spec, episodes=1, max_steps=10, report_dir=None, formal_budget_s=5)
    assert result["steps"] > 0 and result["verdict"] == FAIL
    assert result["formal"]["verdict"] != PROVED and "planted internal failure" in result["formal"]["reason"]
    assert "\n" not in result["formal"]["reason"]


def test_formal_audit_verifies_the_anchor_fallback_the_rollouts_ran():
    """Was: the audit's formal stage called the verifier without the audit's --anchor-fallback, so a
    pwl agent deployed with the clip fallback (rollouts: pass) was formally "unknown" (fallback
    contradicting its metadata) and the audit failed a safe deployment."""
    repo = Path(__file__).resolve().parents[1]
    agent = repo / "reports/agents/pendulum/pendulum-avoid/bsac_pwl_seed0.zip"
    if not agent.exists():
        pytest.skip("shipped agent missing")
    result = audit(
        agent,
        "pendulum-avoid",
        episodes=1,
        max_steps=10,
        report_dir=None,
        enforce="pwl",
        anchor_fallback="clip",
        formal_budget_s=60,
    )
    assert result["formal"]["verdict"] == PROVED and result["verdict"] == PASS
