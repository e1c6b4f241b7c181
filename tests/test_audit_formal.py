"""``sdab audit --formal``: rollouts that miss a planted violation pass on their own; the formal
verifier after them finds it and the audit fails; a safe network passes both."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sdab_verify.audit import audit
from sdab_verify.cli import main
from sdab_verify.vocab import FAIL, PASS, PROVED, loads_strict

X0, HALF_WIDTH = 0.123456, 1e-4  # the spike: cos(theta) within 1e-4 of X0, rarely visited by rollouts


def _spec(tmp_path: Path) -> Path:
    """A spec file: the pendulum action must stay <= 1 (the spike reaches 1.99)."""
    path = tmp_path / "upper_one.py"
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\n"
        "c, s, w = sp.symbols('cos_theta sin_theta theta_dot', real=True)\n"
        "SPEC = Spec(name='upper-one', env_id='Pendulum-v1', obs=[c, s, w], obs_low=[-1, -1, -8],\n"
        "            obs_high=[1, 1, 8], act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-2)],\n"
        "            upper=[sp.Integer(1)], relations=[c**2 + s**2 - 1])\n"
    )
    return path


def _sac(tmp_path: Path, spike: bool) -> Path:
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [3, 3]}, buffer_size=10,
                device="cpu", seed=0)
    l1, l2, mu = model.policy.actor.latent_pi[0], model.policy.actor.latent_pi[2], model.policy.actor.mu
    with torch.no_grad():
        for layer in (l1, l2, mu):
            layer.weight.zero_()
            layer.bias.zero_()
        if spike:  # pre-activation -3 + (6/d) * hat(cos_theta - X0): action 2*tanh(3) = 1.99 at the peak
            d = HALF_WIDTH
            l1.weight[:, 0] = 1.0
            l1.bias.copy_(torch.tensor([-X0 + d, -X0, -X0 - d]))
            l2.weight.copy_(torch.eye(3))
            mu.weight.copy_(torch.tensor([[1.0, -2.0, 1.0]]) * (6 / d))
            mu.bias.fill_(-3.0)
    path = tmp_path / ("spike.zip" if spike else "zero.zip")
    model.save(path)
    return path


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
    rc = main(["audit", str(agent), "--spec", spec, "--episodes", "1", "--max-steps", "20", "--formal",
               "--formal-budget", "30", "--report-dir", str(tmp_path / "r"), "--json"])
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
