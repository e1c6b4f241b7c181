"""Review 4 (helper H-K): adversarial cases against this round's trust fixes.

Each test first shows that what runs (and, where it says so, exact arithmetic) is violated at a
known state, so it cannot pass vacuously, then requires the verdict not to be ``proved``.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp
from toy_specs import runs_violated, toy_spec

from sdab_verify import check as chk
from sdab_verify.vocab import PROVED

x, y = sp.symbols("x y", real=True)


_spec = functools.partial(toy_spec, obs=(x, y), name="review4")
_runs_violated = runs_violated


# -- check: the prover's doubles view (sdab_verify/check/as_run.py) ---------------------------------
def test_a_condition_constant_inside_arithmetic_is_not_proved_on_its_double():
    """x > -y**2/10 + 2y touches x = 10 only at y = 10 (exactly, and in floats: 100/10 = 10 exactly
    and 0.1*100 rounds to 10): a_L = 5 > a_U there. The view reads -0.1000000000000000055*y**2,
    whose maximum is below 10 in exact arithmetic, so z3 finds nothing and 'proves' non-empty; with
    the exact constant 1/10 the prover had found the state (10, 10)."""
    lower = sp.Piecewise((-1, x > -(y**2) / 10 + 2 * y), (5, True))
    spec = _spec([lower], [sp.Integer(1)], low=(10, 7), high=(11, 12.3))
    assert _runs_violated(spec, "non-empty[0]", [10.0, 10.0])  # what runs
    assert lower.subs({x: 10, y: 10}) == 5  # exact arithmetic
    verdict = chk.check(spec, "lin", env=False, falsify=False).verdict("non-empty[0]")
    assert verdict.verdict != PROVED, verdict


# -- audit --formal: the statistics the rollouts ran with (sdab_verify/audit/formal.py) --------------
def test_statistics_replaced_between_the_rollouts_and_the_proof_are_not_proved(tmp_path, monkeypatch):
    """rl-zoo's training re-saves vecnormalize.pkl (SaveVecNormalizeCallback) as it re-saves the zip.
    The spiked network behind mean 0.5 reaches its spike (violating as deployed; the short rollouts
    miss it); behind mean -3 it never does. The rollouts ran with 0.5; the statistics change before
    the formal stage reads them again: the proof about the -3 policy must not pass the 0.5 agent."""
    from agent_files import planted_sac, upper_one_spec
    from test_audit_formal import _vecnormalize_beside

    import sdab_verify.verify as verify
    from sdab_verify.audit import audit

    spec = f"{upper_one_spec(tmp_path)}:SPEC"
    agent = planted_sac(tmp_path, spike=True)
    _vecnormalize_beside(agent, shift=0.5)
    real = verify.verify_agent
    seen = {}

    def swapped(path, *args, **kwargs):
        _vecnormalize_beside(agent, shift=-3.0)  # the statistics change after the rollouts
        seen["result"] = result = real(path, *args, **kwargs)
        return result

    monkeypatch.setattr(verify, "verify_agent", swapped)
    result = audit(agent, spec, episodes=1, max_steps=20, report_dir=None, formal_budget_s=60)
    assert seen["result"].agent["normalization"]["mean"][0] == -3.0  # the premise: it verified other stats
    assert result["formal"]["verdict"] != PROVED and result["verdict"] == "fail", result["formal"]


# -- certify --address (sdab_verify/certify/backends.py) ----------------------------------------------
def test_rays_local_address_is_not_refused():
    """ray.init documents 'auto', 'local', 'ray://HOST:PORT' and 'HOST:PORT'; only the last two name a
    port to probe (a refused valid address is over-refusal: exit 2 for a working command)."""
    import inspect

    import ray

    from sdab_verify.certify.backends import require_reachable

    assert '"local"' in inspect.getsource(ray.init)  # the premise: Ray accepts it
    require_reachable("local")


# -- certify's verify stage (sdab_verify/certify/verifies.py) -----------------------------------------
def test_a_verify_entry_names_the_bytes_it_verified(tmp_path):
    """An audit entry records the sha256 of the file its rollouts ran; the verify entry of the same
    agent recorded none, so a certificate could pair a proof of one file with the audit of another
    (a training lane re-saving the zip in between) with nothing to tell them apart."""
    import hashlib

    from agent_files import planted_sac, upper_one_spec

    from sdab_verify.certify.verifies import run_verify_task

    agent = planted_sac(tmp_path, spike=False)
    task = {"agent": str(agent), "spec": f"{upper_one_spec(tmp_path)}:SPEC", "budget_s": 10.0, "enforce": None,
            "required": True, "source": "review"}  # fmt: skip
    entry = run_verify_task(task)
    assert entry["verdict"] == PROVED  # the premise: a verification ran on the file
    assert entry["agent_sha256"] == hashlib.sha256(agent.read_bytes()).hexdigest()


def test_the_fuzzers_ground_truth_is_not_the_provers_view():
    """At (10, 10) the evaluator (and exact arithmetic) takes the case 5 of Piecewise((-1, x >
    -y**2/10 + 2y), (5, True)); the ground truth run through conditions_as_run takes -1, agreeing
    with the false proof above instead of with what runs."""
    from sdab_verify.check.fuzz_run import run_value

    lower = sp.Piecewise((-1, x > -(y**2) / 10 + 2 * y), (5, True))
    spec = _spec([lower], [sp.Integer(1)], low=(10, 7), high=(11, 12.3))
    ran, _ = spec.evaluate_unguarded(np.array([[10.0, 10.0]]))
    assert ran[0, 0] == 5.0  # what runs
    assert run_value(lower, {x: sp.Integer(10), y: sp.Integer(10)}) == 5
