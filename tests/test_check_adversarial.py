"""Adversarial specs for ``sdab check``: shapes the soundness fuzzer does not generate.

Each test is a spec shape found by hand to make the checker claim too much (a "proved" that the
falsifier should have refuted) or to hang; each failed on the checker before its fix.
"""

from __future__ import annotations

import textwrap
import threading

import numpy as np
import pytest

from sdab_verify import check as chk
from sdab_verify.spec import load


def _spec_file(tmp_path, body: str, name: str = "adversarial.py") -> str:
    path = tmp_path / name
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\nx = sp.Symbol('x', real=True)\n" + textwrap.dedent(body)
    )
    return str(path)


def _within(seconds: float, fn):
    """Run ``fn`` in a daemon thread; fail (instead of hanging the suite) when it does not return."""
    out: dict = {}

    def target() -> None:
        out["value"] = fn()

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"did not return within {seconds} s"
    return out["value"]


# -- a domain wider than the float range: the falsifier must still run --------------------------
def test_huge_domain_still_runs_the_falsifier_and_reports_the_overflow(tmp_path):
    """obs in [-1e308, 1e308]: high - low overflows, and rng.uniform raised inside the falsifier,
    which was swallowed -- so no float cross-check ran and x²/(x²+1) = inf/inf = NaN was 'proved'
    well-defined although the bound that runs is NaN for |x| > 1e154."""
    path = _spec_file(
        tmp_path,
        """
        SPEC = Spec(name="huge", env_id="Toy-v0", obs=[x], obs_low=[-1e308], obs_high=[1e308],
                    act_low=[-3], act_high=[3], lower=[sp.Integer(-1)], upper=[sp.Min(1, x * x / (x * x + 1))])
        """,
    )
    spec = load(path)
    result = chk.check(spec, "lin", env=False)
    ob = result.verdict("well-defined[0]")
    assert ob.verdict == "counterexample", ob
    state = np.array(ob.counterexample["obs_vector"])
    assert not np.isfinite(spec.evaluate_unguarded(state)[1]).all()


def test_falsifier_states_stay_inside_a_huge_box():
    from sdab_verify.check.falsify import _uniform

    class _Box:
        obs_low = np.array([-1.7e308, 1e308, -5.0])
        obs_high = np.array([1.7e308, 1.7e308, -5.0])
        obs_dim = 3

    X = _uniform(_Box, np.random.default_rng(0), 1000)
    assert np.isfinite(X).all()
    assert (X >= _Box.obs_low).all() and (X <= _Box.obs_high).all()
    assert (X[:, 0] < 0).any() and (X[:, 0] > 0).any()


# -- a huge integer power must give a verdict, not hang the checker ------------------------------
def test_huge_integer_power_is_unknown_not_a_hang(tmp_path):
    """(x/2 + 1/2)**(10**7): the z3 encoder multiplied the base 10**7 times (minutes, GBs)."""
    path = _spec_file(
        tmp_path,
        """
        SPEC = Spec(name="bigpow", env_id="Toy-v0", obs=[x], obs_low=[-1], obs_high=[1],
                    act_low=[-3], act_high=[3], lower=[sp.Integer(-1)], upper=[(x / 2 + sp.Rational(1, 2)) ** (10**7)])
        """,
    )
    spec = load(path)
    result = _within(120, lambda: chk.check(spec, "lin", env=False, time_budget=5.0))
    for ob in result.obligations:
        assert ob.verdict in ("proved", "unknown", "counterexample")
    assert result.verdict("inside-action-space[0]").verdict != "counterexample"
