"""The default campaign's plan (checks, tasks, seeds and step budgets) is pinned: faster scheduling
must not change the evidence. The plan is computed without running anything."""

import hashlib
import json

import pytest

from sdab_verify.certify.campaign import planned_tasks
from sdab_verify.certify.config import load_config

#: an agents tree like the committed reports/agents (names only: planning never opens a file)
AGENTS = {
    "pendulum/pendulum-stabilize": ["bsac_lin_seed0", "bsac_pwl_seed0", "bsac_hyp_seed0", "sac_none_seed0"],
    "pendulum/pendulum-avoid": ["bsac_lin_seed0", "bsac_hyp_seed1", "sac_none_seed0"],
    "lunar/lunar-stabilize": ["bsac_lin_seed0", "bsac_hyp_seed0", "sac_none_seed1"],
    "highway/highway-braking": ["btd3_lin_seed0", "btd3_pwl_seed2", "td3_none_seed0"],
}

#: sha256 of the canonical JSON of the plans below, computed before the scheduling work of issue 16
PINNED = {
    "default": "95377cae1de99e71ac7a886ac69a52e041cfa72a1c5d6aa729e5543813b96487",
    "demo": "547dc3863a947637dbed428a0739b06a8b140c59bb46f362aac950c4e1c5a981",
}


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict:
    """The plans of budgets default, demo and 200000, planned in a folder holding :data:`AGENTS`."""
    root = tmp_path_factory.mktemp("plan")
    for folder, stems in AGENTS.items():
        (root / "agents" / folder).mkdir(parents=True)
        for stem in stems:
            (root / "agents" / folder / f"{stem}.zip").write_bytes(b"")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)
        cfg = load_config(None, {"agents_dir": "agents", "out": "out"})
        return {b: planned_tasks(cfg, b) for b in ("default", "demo", 200_000)}


@pytest.mark.parametrize("budget", ["default", "demo"])
def test_plan_is_pinned(plans, budget):
    plan = plans[budget]
    digest = hashlib.sha256(json.dumps(plan, sort_keys=True).encode()).hexdigest()
    assert digest == PINNED[budget], json.dumps(plan, sort_keys=True, indent=1)[:4000]


def test_default_plan_budgets(plans):
    """The readable part of the pin: what the default budget asks of each check."""
    plan = plans["default"]
    fuzz = plan["fuzz"]
    assert len(fuzz) == 24 and sum(f["steps"] for f in fuzz.values()) == 300_002  # rounded per check
    assert fuzz["fuzz-rollouts/pendulum-stabilize/lin"] == {"steps": 29_412, "examples": 0}
    assert fuzz["fuzz-rollouts/highway-braking/pwl"] == {"steps": 2_941, "examples": 0}
    assert fuzz["fuzz-states/highway-braking/lin"] == {"steps": 0, "examples": 75}
    assert fuzz["fuzz-states/lunar-stabilize/hyp"] == {"steps": 0, "examples": 150}
    tasks = plan["tasks"]
    assert len(tasks["check"]) == 15 and len(tasks["fuzz"]) == 34 and len(tasks["verify"]) == 5
    assert len(tasks["audit"]) == 13 and {t["episodes"] for t in tasks["audit"]} == {5}
    assert all(t["max_steps"] is None for t in tasks["audit"])


def test_plan_sees_a_changed_budget(plans):
    """The pin can fail: another budget is another plan."""
    assert plans["default"]["fuzz"] != plans[200_000]["fuzz"]


def test_certificate_records_the_schedule_and_the_load(tmp_path):
    """timing.schedule: every task once, where it ran, its CPU seconds (they add up to timing.cpu_seconds)."""
    from sdab_verify.certify.campaign import certify

    config = tmp_path / "certify.toml"
    config.write_text(
        f'seed = 0\nout = "{tmp_path / "out"}"\nworkers = 1\n[budget.default]\nsteps = 100\nstate_examples = 2\n'
        '[prove]\nenabled = false\n[[fuzz]]\nspec = "pendulum-stabilize"\nrescale = ["lin"]\nhorizon = 10\nmax_envs = 1\npolicies = ["adversarial"]\n'
    )
    cert = certify(config, quiet=True)
    timing = cert.data["timing"]
    rows = timing["schedule"]
    assert {r["task"].split("#")[0] for r in rows} == {
        "fuzz-rollouts/pendulum-stabilize/lin",
        "fuzz-states/pendulum-stabilize/lin",
    }
    # schedule times count from timing.started_at; timing.seconds from after the incomplete marker is written
    assert all(r["worker"] == "campaign" and 0 <= r["start"] <= r["end"] <= timing["seconds"] + 1.0 for r in rows)
    assert sum(r["cpu"] for r in rows) == pytest.approx(timing["cpu_seconds"]["fuzz"], abs=0.1)
    assert set(timing["load_average"]) == {"start", "end", "cpus"}
    assert sum(c["steps"] for c in cert.data["checks"] if c["kind"] == "fuzz-rollouts") >= 100
