"""Review round 2: the checker's exact recheck label stays bounded on a hostile bound."""

from __future__ import annotations

import subprocess
import sys

TOWER = """
import time, sympy as sp
from fractions import Fraction
from sdab_verify.check.falsify import _exact_recheck
from sdab_verify.check.obligations import _obligations
from sdab_verify.spec import Spec
x = sp.Symbol("x", real=True)
tower = x
for _ in range(4):
    tower = (tower + 1) ** 60  # overflows to inf in floats; 700 million bits exactly at x = 0.1
spec = Spec(name="tower", env_id="Toy-v0", obs=[x], obs_low=[0], obs_high=[1], act_low=[-1], act_high=[1],
            lower=[sp.Integer(-1)], upper=[sp.Min(1, tower)])
ob = next(o for o in _obligations(spec, None) if o.name == "well-defined[0]")
start = time.perf_counter()
print(_exact_recheck(spec, ob, [0.1]))
print(f"{time.perf_counter() - start:.2f}")
"""


def test_the_exact_recheck_of_a_power_tower_gives_up_instead_of_computing_it():
    """Was minutes (and ~100 MB per number) of rational powers for a label, outside every time
    budget; now 'not decidable' at once."""
    done = subprocess.run([sys.executable, "-c", TOWER], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    label, seconds = done.stdout.split("\n")[:2]
    assert label == "not decidable exactly at this point" and float(seconds) < 2


def _threshold_spec():
    import sympy as sp

    from sdab_verify.spec import Spec

    x = sp.Symbol("x", real=True)
    c = sp.Rational(1, 10)  # runs as 0.1 = 1/10 + 5.6e-18: at the double 0.1, x > c holds exactly, not in floats
    lower = sp.Piecewise((0, x > c), (10**20 * (x**2 - c**2), True))  # 173 there in floats, <= 0 exactly
    return Spec(name="threshold", env_id="Toy-v0", obs=[x], obs_low=[0], obs_high=[2], act_low=[-(10**21)],
                act_high=[1], lower=[lower], upper=[sp.Rational(1, 2)])  # fmt: skip


def test_a_rational_threshold_the_double_rounds_is_caught_by_the_falsifier():
    import numpy as np

    from sdab_verify import check as chk

    spec = _threshold_spec()
    lo, hi = spec.evaluate_unguarded(np.array([[0.1]]))
    assert lo[0, 0] > hi[0, 0]  # what runs at the float64 state 0.1
    assert chk.check(spec, "lin", env=False).verdict("non-empty[0]").verdict == "counterexample"


def test_a_rational_threshold_the_double_rounds_is_not_proved_by_the_prover_alone():
    """Was a strict xfail: the prover kept 1/10 exact in the condition while the evaluator compares
    against 0.1; the prover now reads each condition constant as its double (check/as_run.py) and
    finds the float state 0.1 itself."""
    from sdab_verify import check as chk

    assert chk.check(_threshold_spec(), "lin", env=False, falsify=False).verdict("non-empty[0]").verdict != "proved"


def test_an_undefined_base_to_the_power_zero_runs_as_one():
    """nan**0 = 1 in numpy (and (1/0)**0 = 1): Pow(sqrt(x), 0, evaluate=False) is 1 at x < 0 in what
    runs, so the bound is defined there at run time; the prover skipped those states ("holds wherever
    the bounds are defined") and proved non-empty, violated at x = -0.37123."""
    import numpy as np
    import sympy as sp

    from sdab_verify import check as chk
    from sdab_verify.spec import Spec

    x = sp.Symbol("x", real=True)
    spike = 1 - 10**14 * (x + sp.Rational(37123, 100000)) ** 2
    lower = sp.Mul(spike, sp.Pow(sp.sqrt(x), 0, evaluate=False), evaluate=False)
    spec = Spec(name="zero-power", env_id="Toy-v0", obs=[x], obs_low=[-1], obs_high=[1], act_low=[-(10**15)],
                act_high=[1], lower=[lower], upper=[sp.Rational(1, 2)])  # fmt: skip
    lo, hi = spec.evaluate_unguarded(np.array([[-0.37123]]))
    assert lo[0, 0] > hi[0, 0]  # what runs: a finite, inverted interval
    verdict = chk.check(spec, "lin", env=False, falsify=False).verdict("non-empty[0]")
    assert verdict.verdict != "proved", verdict


def test_one_to_an_undefined_power_runs_as_one():
    """1**nan = 1 in numpy: (x² + 1)**sqrt(y) is 1 at x = 0, y < 0 in what runs (a float32 state the
    env emits), undefined exactly. Unknown today because no prover encodes a symbolic exponent; this
    guards that a future encoding does not skip those states as undefined ("wherever defined")."""
    import numpy as np
    import sympy as sp

    from sdab_verify import check as chk
    from sdab_verify.spec import Spec

    x, y = sp.symbols("x y", real=True)
    spike = 1 - 10**14 * (y + sp.Rational(37123, 100000)) ** 2
    lower = sp.Mul(spike, (x**2 + 1) ** sp.sqrt(y), evaluate=False)
    spec = Spec(name="one-power", env_id="Toy-v0", obs=[x, y], obs_low=[-1, -1], obs_high=[1, 1],
                act_low=[-(10**15)], act_high=[1], lower=[lower], upper=[sp.Rational(1, 2)])  # fmt: skip
    lo, hi = spec.evaluate_unguarded(np.array([[0.0, -0.37123]]))
    assert lo[0, 0] > hi[0, 0]  # what runs: a finite, inverted interval
    verdict = chk.check(spec, "lin", env=False, falsify=False).verdict("non-empty[0]")
    assert verdict.verdict != "proved", verdict
