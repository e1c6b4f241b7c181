"""Round 5 of ``sdab verify``: is what is verified what runs, and does every "proved" rest on evidence?

Each test was written against the code before its fix and failed there (the docstring says how)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sdab_verify import spec as specs
from sdab_verify.errors import SdabError
from sdab_verify.verify import verify_agent


def _bsac(tmp_path: Path, name: str, recorded_rescale: str | None, fallback: str | None = None) -> Path:
    """A tiny real bsac agent (Pendulum in Box(-1, 1)) and, when given, the ``sdab train`` sidecar
    recording the rescaler it was trained (and is deployed) behind."""
    import gymnasium as gym

    from sdab_verify.algos import BSAC

    env = gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)
    model = BSAC("MlpPolicy", env, policy_kwargs={"net_arch": [3]}, buffer_size=10, device="cpu", seed=0)
    path = tmp_path / f"{name}.zip"
    model.save(path)
    if recorded_rescale is not None:
        sidecar = {"format": "sdab-agent/1", "model": path.name, "rescale": recorded_rescale, "algo": "bsac"}
        sidecar["anchor_fallback"] = fallback
        path.with_suffix(".json").write_text(json.dumps(sidecar))
    return path


def test_enforce_contradicting_the_agents_recorded_rescaler_is_refused(tmp_path):
    """Was "proved": ``--enforce lin`` on an agent whose metadata records that it runs behind pwl cited
    lin's proofs and lin's spec check (pendulum-stabilize: all proved) for a deployment behind pwl,
    whose anchor is infeasible in S.1 -- the proof was of another deployment. ``sdab audit`` refuses
    the same contradiction; the flag still decides (the metadata can refuse, never grant a proof;
    a file recording nothing: the flag alone, see the planted-rescaler test)."""
    spec = specs.load("pendulum-stabilize")
    with pytest.raises(SdabError, match="contradicts the agent's metadata"):
        verify_agent(_bsac(tmp_path, "bsac_pwl", "pwl"), spec, budget_s=2, enforce="lin", marabou=False)
    recorded_lin = _bsac(tmp_path, "bsac_lin", "lin")
    with pytest.raises(SdabError, match="contradicts the agent's metadata"):
        verify_agent(recorded_lin, spec, budget_s=2, enforce="hyp", marabou=False)
    assert verify_agent(recorded_lin, spec, budget_s=2, enforce="lin", marabou=False).verdict == "proved"


def test_by_construction_cites_only_proofs_that_exist(tmp_path):
    """Was a citation of nothing: ``--enforce clip`` cited "sdab prove (the rescaler proofs,
    sigma_clip)", but ``sdab prove`` has no clip group (lin, pwl, hyp, rss): the clip baseline's bound
    rests on the rescaler's final clamp, which the record now says."""
    from sdab_verify.prove import GROUPS

    spec = specs.load("pendulum-stabilize")
    result = verify_agent(_bsac(tmp_path, "bsac_bare", None), spec, budget_s=2, enforce="clip", marabou=False)
    cited = result.by_construction["proofs"]
    assert not any("sigma_clip" in c for c in cited)
    assert {c.split("sigma_")[1][:3] for c in cited if c.startswith("sdab prove")} <= set(GROUPS)
    assert any("clamp" in c for c in cited) and result.by_construction["rescaler"] == "clip"


def test_a_planted_bug_in_the_rescaler_is_never_proved_by_construction(tmp_path, monkeypatch):
    """Was "proved": the by-construction verdict cited ``sdab prove`` for sigma_lin without running it,
    so σ_lin returning 2⁻²⁰ too much (proved by nothing, refuted by ``sdab prove``) still verified as
    proved. The rescaler's proof group is run now (a fraction of a second once sympy and z3 are loaded)."""
    import sdab_verify.rescale as rescale

    spec = specs.load("pendulum-stabilize")
    agent = _bsac(tmp_path, "bsac_bare", None)
    sound = verify_agent(agent, spec, budget_s=2, enforce="lin", marabou=False)
    assert sound.verdict == "proved" and sound.by_construction["rescaler_proof"]["ok"]
    exact = rescale.lin_formula
    monkeypatch.setattr(rescale, "lin_formula", lambda x, xl, xu, yl, yu: exact(x, xl, xu, yl, yu) * (1 + 2**-20))
    planted = verify_agent(agent, spec, budget_s=2, enforce="lin", marabou=False)
    assert planted.verdict == "unknown" and not planted.by_construction["rescaler_proof"]["ok"]
    assert "C2" in " ".join(planted.by_construction["rescaler_proof"]["failed"])


def test_the_anchor_fallback_the_agent_runs_with_is_verified(tmp_path):
    """Was a wrong counterexample (and ``sdab audit --formal`` failed a safe deployment): an agent run
    behind pwl with ``anchor_fallback="clip"`` -- the wrapper moves an infeasible anchor into
    [a_L, a_U] -- could only be verified without the fallback, where pendulum-stabilize's infeasible
    anchor (S.1) refutes it. With the fallback, the anchor obligations are the fallback's business
    (as in the pytest plugin); a fallback the metadata contradicts is refused."""
    spec = specs.load("pendulum-stabilize")
    agent = _bsac(tmp_path, "bsac_pwl_clip", "pwl", fallback="clip")
    with pytest.raises(SdabError, match="contradicts the agent's metadata"):
        verify_agent(agent, spec, budget_s=2, enforce="pwl", marabou=False)  # the fallback left out
    result = verify_agent(agent, spec, budget_s=2, enforce="pwl", anchor_fallback="clip", marabou=False)
    assert result.verdict == "proved" and result.by_construction["anchor_fallback"] == "clip"
    anchors = [o for o in result.by_construction["spec_check"]["obligations"] if o["name"].startswith("anchor")]
    assert anchors and all(o["verdict"] == "counterexample" and not o["needed"] for o in anchors)
    with pytest.raises(SdabError, match="anchor_fallback"):
        verify_agent(agent, spec, budget_s=2, enforce="lin", anchor_fallback="clip", marabou=False)


def test_the_summary_says_what_the_rescaler_proof_found(tmp_path, monkeypatch):
    """The summary printed by ``sdab verify`` names the rescaler proof run here and, when it fails, why
    the verdict is not proved (it listed only the spec check)."""
    import sdab_verify.rescale as rescale
    from sdab_verify.verify.output import summary_markdown

    exact = rescale.lin_formula
    monkeypatch.setattr(rescale, "lin_formula", lambda x, xl, xu, yl, yu: exact(x, xl, xu, yl, yu) * (1 + 2**-20))
    result = verify_agent(_bsac(tmp_path, "b", None), specs.load("pendulum-stabilize"), budget_s=2, enforce="lin")
    text = summary_markdown(result)
    assert "Rescaler proof run here" in text and "rescaler's own proofs do not go through" in text


def test_a_network_recorded_behind_a_rescaler_is_not_verified_in_its_normalized_actions(tmp_path):
    """Was a verdict about the wrong quantity: an SB3 SAC acting in Box(-1, 1) whose metadata records
    that it runs behind lin was verified without ``--enforce``: its normalized ã compared with the
    physical bounds (pendulum: [-2, 2]) -- "proved" or "counterexample" about no executed action. As
    for sdab's own policies, the flag must say how it runs (here: ``--enforce lin``)."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    env = gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)
    path = tmp_path / "sac_lin.zip"
    SAC("MlpPolicy", env, policy_kwargs={"net_arch": [3]}, buffer_size=10, device="cpu", seed=0).save(path)
    path.with_suffix(".json").write_text(json.dumps({"format": "sdab-agent/1", "model": path.name, "rescale": "lin"}))
    spec = specs.load("pendulum-stabilize")
    with pytest.raises(SdabError, match="--enforce lin"):
        verify_agent(path, spec, budget_s=2, marabou=False)
    assert verify_agent(path, spec, budget_s=2, enforce="lin", marabou=False).mode == "by-construction"
