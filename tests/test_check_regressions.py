"""Issue 12: one regression test per class of false proof / traceback found in ``sdab check``.

Each of these failed on the checker before the fix (a false "proved", exit 0, or a traceback).
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from sdab_verify import check as chk
from sdab_verify.cli import main
from sdab_verify.errors import SdabError, SpecError
from sdab_verify.spec import load


def _spec_file(tmp_path, *parts: str, name: str = "adversarial.py") -> str:
    path = tmp_path / name
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\n" + "".join(textwrap.dedent(p) for p in parts)
    )
    return str(path)


BOX_1D = """
x = sp.Symbol("x", real=True)
COMMON = dict(env_id="Toy-v0", obs=[x], obs_low=[-1], obs_high=[1], act_low=[-3], act_high=[3])
"""


def _verdicts(result) -> dict[str, str]:
    return {o.name: o.verdict for o in result.obligations}


# -- 1. a nested Piecewise with no true case must not hide a region ------------------------------
@pytest.mark.parametrize("falsify", [False, True])
def test_nested_piecewise_without_a_true_case_does_not_hide_an_empty_interval(tmp_path, falsify):
    path = _spec_file(
        tmp_path,
        BOX_1D,
        """
    inner = sp.Piecewise((0, x < 0.5))          # no case for x >= 0.5, but only used where |x| < 0.3
    lower = sp.Piecewise((inner, sp.Abs(x) < 0.3), (2, sp.And(x > 0.9, x < 0.9 + 1e-9)), (0, True))
    SPEC = Spec(name="nested-nan", lower=[lower], upper=[sp.Integer(1)], **COMMON)
    """,
    )
    spec = load(path)
    result = chk.check(spec, "lin", falsify=falsify, env=False)
    assert result.verdict("well-defined[0]").verdict == "proved"
    ob = result.verdict("non-empty[0]")
    assert ob.verdict != "proved", ob
    if ob.verdict == "counterexample":
        x = ob.counterexample["obs_vector"][0]
        assert 0.9 < x < 0.9 + 1e-9


# -- 2. non-integer powers: odd denominators, negative exponents, symbolic exponents -------------
@pytest.mark.parametrize("falsify", [False, True])
@pytest.mark.parametrize(
    "upper",
    [
        "sp.Min(3, sp.Max(-3, x**sp.Rational(1, 3)))",
        "sp.Min(3, sp.Max(-3, x**sp.Rational(-1, 3)))",
        "sp.Min(3, sp.Max(-3, x**sp.Rational(2, 3)))",
        "(x + 1)**sp.Rational(-1, 5) / (1 + (x + 1)**sp.Rational(-1, 5))",  # undefined only at x = -1
    ],
)
def test_rational_power_of_a_possibly_negative_or_zero_base_is_not_well_defined(tmp_path, falsify, upper):
    path = _spec_file(
        tmp_path,
        BOX_1D,
        f"""
    SPEC = Spec(name="odd-root", lower=[-sp.Integer(3)], upper=[{upper}], **COMMON)
    """,
    )
    spec = load(path)
    result = chk.check(spec, "lin", falsify=falsify, env=False)
    ob = result.verdict("well-defined[0]")
    assert ob.verdict == "counterexample", ob
    lo, hi = spec.evaluate_unguarded(np.array([ob.counterexample["obs_vector"]]))
    assert not (np.isfinite(lo[0, 0]) and np.isfinite(hi[0, 0]))


def test_power_undefined_only_where_the_float_evaluator_hides_it_is_not_proved(tmp_path):
    # exact: (x+1)**(-1/5) is undefined at x = -1; numpy: inf, clamped to 3 by Min -- a finite float
    path = _spec_file(
        tmp_path,
        BOX_1D,
        """
    SPEC = Spec(name="hidden", lower=[-sp.Integer(3)], upper=[sp.Min(3, (x + 1)**sp.Rational(-1, 5))], **COMMON)
    """,
    )
    ob = chk.check(load(path), "lin", env=False).verdict("well-defined[0]")
    assert ob.verdict == "unknown" and "not reproduced" in ob.reason, ob


def test_rational_power_of_a_positive_base_is_proved(tmp_path):
    path = _spec_file(
        tmp_path,
        BOX_1D,
        """
    SPEC = Spec(name="pos-root", lower=[-(x + 2)**sp.Rational(1, 3)], upper=[(x + 2)**sp.Rational(-1, 3)],
                **COMMON)
    """,
    )
    result = chk.check(load(path), "lin", env=False)
    assert result.verdict("well-defined[0]").verdict == "proved", result.obligations
    assert result.verdict("non-empty[0]").verdict in ("proved", "unknown")


@pytest.mark.parametrize("low, expect", [(-1, ("counterexample", "unknown")), (0.5, ("proved", "unknown"))])
def test_symbolic_exponent_gives_a_verdict_not_a_traceback(tmp_path, capsys, low, expect):
    path = _spec_file(
        tmp_path,
        f"""
    x, y = sp.symbols("x y", real=True)
    SPEC = Spec(name="sym-exp", env_id="Toy-v0", obs=[x, y], obs_low=[{low}, 0], obs_high=[1, 1],
                act_low=[-3], act_high=[3], lower=[-sp.Integer(3)], upper=[sp.Min(3, x**y)])
    """,
    )
    code = main(["check", path, "--rescale", "lin", "--no-env"])
    out = capsys.readouterr()
    assert code in (0, 1) and "Traceback" not in out.err + out.out
    for falsify in (False, True):
        result = chk.check(path, "lin", env=False, falsify=falsify)
        assert result.verdict("well-defined[0]").verdict in expect


# -- 3. an empty domain is a spec error, not a vacuous proof ---------------------------------------
def test_relation_that_never_holds_in_the_box_is_an_empty_domain_error(tmp_path, capsys):
    path = _spec_file(
        tmp_path,
        BOX_1D.replace("COMMON = dict(", "COMMON = dict(relations=[x - 5], "),
        """
    SPEC = Spec(name="empty-domain", lower=[sp.Integer(2)], upper=[sp.Integer(1)], **COMMON)
    """,
    )
    with pytest.raises(SdabError, match="domain is empty"):
        chk.check(path, "lin", env=False)
    assert main(["check", path, "--no-env"]) == 2
    err = capsys.readouterr().err
    assert "domain is empty" in err and err.count("\n") == 1


def test_relations_with_no_common_state_are_an_empty_domain_error(tmp_path):
    path = _spec_file(
        tmp_path,
        """
    c, s = sp.symbols("c s", real=True)
    SPEC = Spec(name="empty-circle", env_id="Toy-v0", obs=[c, s], obs_low=[0.9, 0.9], obs_high=[1, 1],
                act_low=[-1], act_high=[1], relations=[c**2 + s**2 - 1], lower=[1], upper=[-1])
    """,
    )
    with pytest.raises(SdabError, match="domain is empty"):
        chk.check(path, "lin", env=False)


# -- 4. reals vs floats: the runtime guard enforces what the check proves ---------------------------
CIRCLE = """
c, s = sp.symbols("c s", real=True)
COMMON = dict(env_id="Toy-v0", obs=[c, s], obs_low=[-1, -1], obs_high=[1, 1], act_low=[-2], act_high=[2],
              relations=[c**2 + s**2 - 1])
"""


def _circle(n: int = 20000) -> np.ndarray:
    theta = np.random.default_rng(0).uniform(-math.pi, math.pi, n)
    return np.stack([np.cos(theta), np.sin(theta)], axis=1)


def test_bound_proved_at_the_action_limit_never_rounds_outside_the_action_space(tmp_path):
    path = _spec_file(
        tmp_path,
        CIRCLE,
        """
    SPEC = Spec(name="round-out", lower=[-2 * (c**2 + s**2)], upper=[2 * (c**2 + s**2)], **COMMON)
    """,
    )
    spec = load(path)
    result = chk.check(spec, "lin", falsify=False, env=False)
    # not proved (round 5): without an env the observations are float32, and at float32 states on
    # the circle 2(c² + s²) exceeds 2 by up to ~5e-7, beyond the guard's tolerance -- the relation
    # holds only to the observation dtype's rounding; the float64 states below stay within it
    assert result.verdict("inside-action-space[0]").verdict != "proved"
    pts = _circle()
    raw_lo, raw_hi = spec.evaluate_unguarded(pts)
    assert (raw_hi > 2).any() and (raw_lo < -2).any()  # the float effect the guard must absorb
    lo, hi = spec.bounds(pts)
    assert np.all(lo >= -2) and np.all(hi <= 2) and np.all(lo <= hi)
    for p in pts[(raw_hi[:, 0] > 2) | (raw_lo[:, 0] < -2)][:50]:
        lo1, hi1 = spec.bounds(p)
        assert -2 <= lo1[0] <= hi1[0] <= 2
    import torch

    for dtype in (torch.float64, torch.float32):
        lo_t, hi_t = spec.bounds_torch(torch.tensor(pts, dtype=dtype))
        assert lo_t.dtype == dtype and bool((lo_t >= -2).all()) and bool((hi_t <= 2).all())


def test_touching_bounds_computed_by_different_float_expressions_never_invert(tmp_path):
    path = _spec_file(
        tmp_path,
        """
    x, y, z = sp.symbols("x y z", real=True)
    SPEC = Spec(name="touch", env_id="Toy-v0", obs=[x, y, z], obs_low=[-1, -1, -1], obs_high=[1, 1, 1],
                act_low=[-3], act_high=[3], lower=[x * y + x * z], upper=[x * (y + z)])
    """,
    )
    spec = load(path)
    pts = np.random.default_rng(1).uniform(-1, 1, (20000, 3))
    raw_lo, raw_hi = spec.evaluate_unguarded(pts)
    assert (raw_lo > raw_hi).any()  # exactly equal, inverted by rounding for a share of states
    lo, hi = spec.bounds(pts)
    assert np.all(lo <= hi)
    np.testing.assert_allclose(lo, raw_lo, rtol=0, atol=1e-12)
    bad = pts[raw_lo[:, 0] > raw_hi[:, 0]][0]
    lo1, hi1 = spec.bounds(bad)
    assert lo1[0] <= hi1[0]


def test_guard_still_refuses_a_real_inversion_and_a_bound_far_outside_the_action_space(tmp_path):
    path = _spec_file(
        tmp_path,
        BOX_1D,
        """
    SPEC = Spec(name="real-bugs", lower=[sp.Piecewise((1, x > 0.5), (-1, True))],
                upper=[sp.Piecewise((0, x > 0.5), (5, x < -0.5), (1, True))], **COMMON)
    """,
    )
    spec = load(path)
    with pytest.raises(SpecError, match="empty action interval"):
        spec.bounds(np.array([0.75]))
    with pytest.raises(SpecError, match="outside the action space"):
        spec.bounds(np.array([-0.75]))
    with pytest.raises(SpecError, match="outside the action space"):
        spec.bounds(np.array([[-0.75], [0.0]]))


def test_conditions_equal_in_exact_arithmetic_but_not_in_floats_are_reported_and_refused(tmp_path):
    # x + y > 3/10 and x > 3/10 - y are the same set of reals; in floats they disagree next to the
    # threshold, so the compiled bounds select different branches there: [1, 0], inverted by 1
    path = _spec_file(
        tmp_path,
        """
    x, y = sp.symbols("x y", real=True)
    SPEC = Spec(name="branches", env_id="Toy-v0", obs=[x, y], obs_low=[-1, -1], obs_high=[1, 1], act_low=[-3],
                act_high=[3], lower=[sp.Piecewise((1, x + y > sp.Rational(3, 10)), (-1, True))],
                upper=[sp.Piecewise((2, x > sp.Rational(3, 10) - y), (0, True))])
    """,
    )
    spec = load(path)
    ob = chk.check(spec, "lin", env=False).verdict("non-empty[0]")
    assert ob.verdict == "counterexample" and "floating-point effect" in ob.counterexample["exact"]
    with pytest.raises(SpecError, match="empty action interval"):
        spec.bounds(np.array(ob.counterexample["obs_vector"]))
    # the prover alone never proves it: x + y > 3/10 is compared as floats compare it, and x > 3/10 - y
    # (a rounded side against a variable: no exact model) is a free truth value (round 5), so it is
    # not proved -- its witness need not be a float state where the evaluator decides that way
    assert chk.check(spec, "lin", env=False, falsify=False).verdict("non-empty[0]").verdict != "proved"


# -- 5. the spec is compared with its environment -----------------------------------------------
PENDULUM = """
c, s, w = sp.symbols("c s w", real=True)
COMMON = dict(obs=[c, s, w], obs_low=[-1, -1, -8], obs_high=[1, 1, 8], lower=[-1], upper=[1])
"""


@pytest.mark.parametrize(
    "fields, message",
    [
        ('env_id="NoSuchEnv-v0", act_low=[-2], act_high=[2]', "not registered"),
        ('env_id="Pendulum-v1", act_low=[-3], act_high=[3]', "action box"),
        ('env_id="Pendulum-v1", act_low=[-2, -2], act_high=[2, 2]', "action dim"),
    ],
)
def test_spec_that_does_not_match_its_environment_is_bad_input(tmp_path, capsys, fields, message):
    body = PENDULUM
    if "-2, -2" in fields:
        body = body.replace("lower=[-1], upper=[1]", "lower=[-1, -1], upper=[1, 1]")
    path = _spec_file(
        tmp_path,
        body,
        f"""
    SPEC = Spec(name="env-mismatch", {fields}, **COMMON)
    """,
    )
    assert main(["check", path, "--rescale", "lin"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "--no-env" in err
    assert main(["check", path, "--rescale", "lin", "--no-env"]) == 0
    capsys.readouterr()


def test_observation_dim_mismatch_is_bad_input(tmp_path):
    path = _spec_file(
        tmp_path,
        """
    x, y = sp.symbols("x y", real=True)
    SPEC = Spec(name="obs-mismatch", env_id="Pendulum-v1", obs=[x, y], obs_low=[-1, -1], obs_high=[1, 1],
                act_low=[-2], act_high=[2], lower=[-1], upper=[1])
    """,
    )
    with pytest.raises(SdabError, match="observation dim"):
        chk.check(path, "lin", env=True)


def test_matching_environment_is_reported_with_the_observation_box_relation(capsys):
    result = chk.check("pendulum-stabilize", "lin", env=True)
    env = result.environment
    assert env["compared"] and env["env_id"] == "Pendulum-v1"
    assert env["action_box"] == "equal" and env["observation_box"] == "equal"
    out = result.to_json()
    assert out["environment"]["compared"] is True
    assert main(["check", "pendulum-stabilize", "--rescale", "lin"]) == 0
    assert "environment Pendulum-v1" in capsys.readouterr().out


def test_declared_box_smaller_than_the_env_observation_space_is_reported(tmp_path):
    path = _spec_file(
        tmp_path,
        PENDULUM.replace("obs_high=[1, 1, 8]", "obs_high=[1, 1, 4]"),
        """
    SPEC = Spec(name="env-narrow", env_id="Pendulum-v1", act_low=[-2], act_high=[2], **COMMON)
    """,
    )
    result = chk.check(path, "lin", env=True)
    assert result.exit_code == 0
    assert "not covered" in result.environment["observation_box"]


# -- 6. method labels name the method that decided ------------------------------------------------
def test_a_cached_solver_proof_keeps_its_method_label(tmp_path):
    path = _spec_file(
        tmp_path,
        """
    x, y = sp.symbols("x y", real=True)
    SPEC = Spec(name="cached-z3", env_id="Toy-v0", obs=[x, y], obs_low=[0, 0], obs_high=[1, 1],
                act_low=[-3], act_high=[3], anchor=[0],
                lower=[-sp.sqrt(x * y + 1)], upper=[sp.sqrt(x * y + 1)])
    """,
    )
    results = {r.rescale: r for r in chk.check_all([path], env=False)}
    for rescale in ("lin", "pwl"):
        ob = results[rescale].verdict("well-defined[0]")
        assert ob.verdict == "proved" and "z3" in ob.method, (rescale, ob)
        assert "decomposition" not in ob.method


def test_env_that_cannot_be_made_is_bad_input(tmp_path, capsys):
    path = _spec_file(
        tmp_path,
        PENDULUM,
        """
    SPEC = Spec(name="env-kwargs", env_id="Pendulum-v1", env_kwargs={"no_such_option": 1}, act_low=[-2],
                act_high=[2], **COMMON)
    """,
    )
    assert main(["check", path, "--rescale", "lin"]) == 2
    err = capsys.readouterr().err
    assert "gymnasium.make" in err and err.count("\n") == 1


# -- no traceback: an internal failure is "unknown" with a one-line reason (exit 1) -----------------
def test_internal_failure_is_unknown_with_a_one_line_reason(tmp_path, monkeypatch, capsys):
    from sdab_verify.check import goals

    def boom(self, goals_):
        raise RuntimeError("planted internal failure\nsecond line")

    monkeypatch.setattr(goals._GoalSolver, "any_of", boom)
    path = _spec_file(
        tmp_path,
        BOX_1D,
        """
    SPEC = Spec(name="boom", lower=[-x], upper=[x + 2], **COMMON)
    """,
    )
    result = chk.check(path, "lin", falsify=False, env=False)
    assert all(o.verdict == "unknown" for o in result.obligations)
    assert result.obligations[0].reason == "internal error: RuntimeError: planted internal failure"
    assert main(["check", path, "--rescale", "lin", "--no-env"]) == 1
    assert "Traceback" not in capsys.readouterr().err


# -- a falsifier crash is visible, never silent (verdicts stay the prover's) ----------------------
def test_a_crashing_falsifier_is_reported_on_every_affected_obligation(tmp_path, monkeypatch, capsys):
    """``_guarded_falsify`` swallowed any falsifier exception (``return {}``): the float cross-check
    -- the only check of float effects -- silently ran on no state and nothing said so."""
    import json

    from sdab_verify.check import core

    def crash(*args, **kwargs):
        raise RuntimeError("planted falsifier failure\nsecond line")

    monkeypatch.setattr(core, "_falsify", crash)
    path = _spec_file(
        tmp_path,
        BOX_1D,
        """
    SPEC = Spec(name="crash", lower=[-x - 1], upper=[x + 2], **COMMON)
    """,
    )
    result = chk.check(path, "lin", env=False)
    assert [o.verdict for o in result.obligations] == ["proved"] * 3  # the prover's verdicts
    for o in result.obligations:
        assert o.falsifier == "failed: RuntimeError: planted falsifier failure", o
        assert o.to_json()["falsifier"] == o.falsifier
    assert main(["check", path, "--rescale", "lin", "--no-env"]) == 0
    out = capsys.readouterr().out
    assert out.count("falsifier failed: RuntimeError: planted falsifier failure") == 3, out
    assert main(["check", path, "--rescale", "lin", "--no-env", "--json"]) == 0
    obligations = json.loads(capsys.readouterr().out)["obligations"]
    assert all(o["falsifier"].startswith("failed: RuntimeError") for o in obligations)
    report = chk.render_report(chk.check_all(["pendulum-stabilize"], rescalers=["lin"], env=False))
    assert "falsifier failed: RuntimeError: planted falsifier failure (no float cross-check ran)" in report


def test_a_falsifier_that_runs_leaves_no_failure_note(tmp_path):
    path = _spec_file(
        tmp_path,
        BOX_1D,
        """
    SPEC = Spec(name="no-crash", lower=[-x - 1], upper=[x + 2], **COMMON)
    """,
    )
    result = chk.check(path, "lin", env=False)
    assert all(o.falsifier is None and "falsifier" not in o.to_json() for o in result.obligations)


def test_a_bound_that_relies_on_a_relation_is_refuted_at_the_float32_observations_the_env_emits(tmp_path):
    """The env emits (cos θ, sin θ) rounded to float32, where cos² + sin² = 1 is off by ~1e-7, far
    more than the guard's rounding tolerance: 2(c² + s²) - 1e-10 <= 2 was proved, no float64 state
    near the circle refuted it (off by ~1e-16 there), yet bounds() raised SpecError on real Pendulum
    observations."""
    path = _spec_file(
        tmp_path,
        CIRCLE,
        """
    margin = sp.Rational(1, 10**10)  # covers float64 rounding next to the circle, not float32's
    SPEC = Spec(name="relies-on-relation", lower=[margin - 2 * (c**2 + s**2)], upper=[2 * (c**2 + s**2) - margin],
                **COMMON)
    """,
    )
    spec = load(path)
    # the prover alone no longer proves it (round 5): it uses the relation only up to the float32
    # rounding of the observations, |c² + s² - 1| <= ~2.4e-7, where 2(c² + s²) - 1e-10 exceeds 2
    assert chk.check(spec, "lin", falsify=False, env=False).verdict("inside-action-space[0]").verdict != "proved"
    ob = chk.check(spec, "lin", env=False).verdict("inside-action-space[0]")
    assert ob.verdict == "counterexample", ob
    state = np.array(ob.counterexample["obs_vector"])
    assert np.array_equal(state.astype(np.float32).astype(np.float64), state)  # an observation the env emits
    with pytest.raises(SpecError, match="outside the action space"):
        spec.bounds(state)
    theta = np.random.default_rng(0).uniform(-math.pi, math.pi, 1000)  # what Pendulum-v1 emits
    emitted = np.stack([np.cos(theta), np.sin(theta)], axis=1).astype(np.float32).astype(np.float64)
    raw_lo, raw_hi = spec.evaluate_unguarded(emitted)
    assert (raw_hi[:, 0] - 2 > 1e-12 * 2).any()  # the runtime truth, independent of the checker
    on_circle = _circle(1000)  # float64 states next to the circle: no violation at all
    assert (spec.evaluate_unguarded(on_circle)[1][:, 0] <= 2).all()
