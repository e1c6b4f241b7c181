"""Review round 6 (H-S): ``sdab check`` verdicts that were wrong about what runs, and hostile specs.

Each soundness test first asserts that the compiled evaluator (what runs) violates the obligation
at a known float state of the declared domain, so it cannot pass vacuously, then requires the
prover (``falsify=False``: the falsifier is a cross-check, not the proof) not to call it
``proved``; a planted twin shows the new guard is what refuses it.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from toy_specs import runs_violated, toy_spec

from sdab_verify import check as chk
from sdab_verify.check import as_run
from sdab_verify.spec import Spec
from sdab_verify.vocab import PROVED

x, y, z = sp.symbols("x y z", real=True)
R = sp.Rational

_spec = functools.partial(toy_spec, name="round6")


def _verdict(spec: Spec, name: str, rescale: str | None = "lin", **kwargs) -> chk.ObligationResult:
    kwargs.setdefault("falsify", False)
    return chk.check(spec, rescale, env=False, **kwargs).verdict(name)


# -- jump functions of a rounded argument ----------------------------------------------------------
# floor / ceiling / sign jump where their argument crosses an integer (0): the evaluator computes
# floor(fl(u)), and fl(u) rounds across. sympy decided such a node exactly once a case split made its
# argument a number: in the case y > 0, floor(10*P - 10*x) is floor(1) = 1, while 10*fl(x + 0.1) - 10*x
# is 0.99... (floor 0) at most states.
_P_TENTH = sp.Piecewise((x + R(1, 10), y > 0), (x + R(1, 5), True))
_P_SIGN = sp.Piecewise((x + R(1, 10), y > 0), (x - 1, True))
#: (lower, upper, action box, obligation, a float state where what runs violates it)
JUMPS = {
    "floor-of-a-rounded-difference": (
        sp.Integer(0),
        sp.floor(10 * _P_TENTH - 10 * x) + _P_TENTH - x - 1,  # 1/10 exactly; -0.9 as it runs
        (-5, 5),
        "non-empty[0]",
        [0.6606520087751269, 0.9398508264322651],
    ),
    "sign-of-a-rounded-zero": (
        sp.Integer(-2),
        sp.sign(3 * _P_SIGN - 3 * x - R(3, 10)) / 2 + _P_SIGN - x - R(1, 10),  # sign(0) exactly; ±1 as it runs
        (-2, R(1, 4)),
        "inside-action-space[0]",
        [1.0118216247002567, 0.9009273926518706],
    ),
}


def _jump_spec(case: str) -> tuple[Spec, str, list]:
    lower, upper, act, name, state = JUMPS[case]
    return _spec([lower], [upper], obs=(x, y), low=(0.5, -1), high=(1.5, 1), act=act), name, state


@pytest.mark.parametrize("case", sorted(JUMPS))
def test_a_jump_function_of_a_rounded_argument_is_not_decided_exactly(case):
    spec, name, state = _jump_spec(case)
    assert runs_violated(spec, name, state)
    assert _verdict(spec, name).verdict != PROVED


@pytest.mark.parametrize("case", sorted(JUMPS))
def test_the_opaque_jump_is_what_refuses_those_proofs(case, monkeypatch):
    monkeypatch.setattr(as_run, "jumps_as_run", lambda expr: expr)
    spec, name, _ = _jump_spec(case)
    assert _verdict(spec, name).verdict == PROVED  # the prover before this round


def test_a_jump_of_an_exact_argument_and_one_node_twice_stay_decided():
    # floor(x) runs exactly; one rounded node in both bounds runs the same value in both
    exact = _spec(
        [sp.floor(x) - 1],
        [sp.Piecewise((sp.floor(x), y > 0), (sp.floor(x) + 1, True))],
        obs=(x, y),
        low=(-1, -1),
        high=(1, 1),
    )
    assert _verdict(exact, "non-empty[0]").verdict == PROVED
    twice = _spec([sp.floor(x / 3) - 1], [sp.floor(x / 3)], act=(-2, 2))
    assert _verdict(twice, "non-empty[0]").verdict == PROVED  # the same node, the same float value in both


# -- the time budget holds inside the region split -----------------------------------------------------
# The split had a node budget only: one obligation of Max(0, Min(x + k*y + k²*z, k < 40)) ran 31 s
# of LPs against its 10 s time budget (and was then proved; any verdict past the budget must be unknown).
_MANY_FORMS = sp.Max(0, sp.Min(*[x + k * y + k * k * z for k in range(40)], evaluate=False), evaluate=False)


def _split(deadline: float) -> list:
    from sdab_verify.check.context import _Context
    from sdab_verify.check.regions import _RegionSplitter

    few = sp.Max(0, sp.Min(*[x + k * y + k * k * z for k in range(5)], evaluate=False), evaluate=False)
    spec = _spec([sp.Integer(-1)], [few], obs=(x, y, z), low=(-1, -1, -1), high=(1, 1, 1))
    return list(_RegionSplitter(_Context(spec), 2000, deadline).regions((spec.upper[0],)))


def test_the_region_split_stops_at_the_obligations_deadline():
    from sdab_verify.check.regions import _Budget

    with pytest.raises(_Budget):
        _split(deadline=0.0)  # long past


def test_without_a_deadline_the_split_runs_on():
    import math

    assert _split(deadline=math.inf)  # the same split, given time, yields its regions


def test_an_obligation_past_its_time_budget_is_unknown():
    spec = _spec([sp.Integer(-1)], [_MANY_FORMS], obs=(x, y, z), low=(-1, -1, -1), high=(1, 1, 1))
    result = _verdict(spec, "non-empty[0]", time_budget=0.5)  # the split alone takes seconds of LPs
    assert result.verdict == "unknown" and "time budget" in result.reason


# -- the falsifier's memory in many dimensions -------------------------------------------------------
# Its boundary points were one block per coordinate, each as wide as the observation: quadratic in
# the dimension (2,000 observations: 4.3 GB and 87 s, mostly hypothesis drawing 2,000-tuples).
def test_the_falsifier_keeps_its_states_bounded_in_many_dimensions(monkeypatch):
    from sdab_verify.check.falsify import MAX_ELEMENTS

    n = 3000
    xs = sp.symbols(f"x0:{n}", real=True)
    spec = Spec(
        name="round6-wide",
        env_id="Toy-v0",
        obs=list(xs),
        obs_low=[-1] * n,
        obs_high=[1] * n,
        act_low=[-1],
        act_high=[1],
        lower=[sp.Max(-1, xs[-1])],
        upper=[sp.Piecewise((-1, xs[-1] > R(1, 2)), (1, True))],  # empty above x_2999 = 1/2
    )
    largest = []
    evaluate = Spec.evaluate_unguarded

    def measured(self, obs):
        largest.append(np.asarray(obs).size)
        return evaluate(self, obs)

    monkeypatch.setattr(Spec, "evaluate_unguarded", measured)
    result = chk.check(spec, "lin", env=False, falsify=True)
    assert max(largest) <= 2 * MAX_ELEMENTS  # a block and its copy rounded to the observation dtype
    assert result.verdict("non-empty[0]").verdict == "counterexample"  # the falsifier still finds it


# -- hostile constants: one line, exit 2 -------------------------------------------------------------------
# A rational of more than 4,300 digits made Spec.built_hash (srepr -> str of the int) raise a ValueError
# traceback out of `sdab check` (Python's integer string limit); a double needs at most 1,075 bits.
@pytest.mark.parametrize(
    "fields",
    [
        "upper=[sp.Min(1, 1 + x * sp.Rational(1, 10**5000))]",
        "upper=[sp.Piecewise((1, x > 10**5000), (0, True))]",
        "upper=[sp.Min(1, x**(10**5000))]",
        "upper=[sp.Min(1, x * sp.Symbol('p')**30)], parameters={'p': 2**1000}",  # grows on substitution
        "parameters={'p': 10**5000}",
        "relations=[x - sp.Rational(1, 10**5000)]",
        "anchor=[sp.Rational(1, 10**5000)]",
    ],
)
def test_a_constant_of_thousands_of_digits_is_a_one_line_spec_error(fields, tmp_path, capsys):
    from sdab_verify.cli import main

    fields = ("" if fields.startswith("upper") else "upper=[sp.Integer(1)], ") + fields
    path = tmp_path / "huge.py"
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\nx = sp.Symbol('x', real=True)\n"
        "SPEC = Spec(name='huge', env_id='Toy-v0', obs=[x], obs_low=[-1], obs_high=[1], act_low=[-1], "
        f"act_high=[1], lower=[sp.Integer(-1)], {fields})\n"
    )
    assert main(["check", str(path), "--no-env"]) == 2
    err = capsys.readouterr().err.strip()
    assert "bits" in err and len(err.splitlines()) == 1


# numpy turned strings and booleans in a box into numbers ("-1_0" is -10, the Arabic-Indic "١" is 1,
# True is 1), where a parameter or a bound given as a string is refused
@pytest.mark.parametrize(
    "box", [{"low": ("-1_0",)}, {"low": ("-\u0661",)}, {"high": (True,)}, {"act": (False, 1)}, {"low": "1"}]
)
def test_a_string_or_boolean_in_a_box_is_a_spec_error(box):
    from sdab_verify.errors import SpecError

    with pytest.raises(SpecError, match="expected a list of numbers, got the (str|bool)"):
        _spec([sp.Integer(-1)], [sp.Integer(1)], **box)


# Eq(x > 0, y > 0) (a comparison of truth values, Xor's negation) was accepted and crashed the
# falsifier on every obligation (x > 0 - y > 0 is a TypeError); Xor itself is refused
@pytest.mark.parametrize("condition", [sp.Eq(x > 0, y > 0), sp.Ne(x > 0, y <= 0)])
def test_a_comparison_of_truth_values_is_a_spec_error(condition):
    from sdab_verify.errors import SpecError

    with pytest.raises(SpecError, match="compares truth values"):
        _spec([sp.Piecewise((-1, condition), (0, True))], [sp.Integer(1)], obs=(x, y), low=(-1, -1), high=(1, 1))


# -- counterexamples that what runs does not fail on -------------------------------------------------
# The falsifier reported every float violation, also one the runtime guard repairs: a_L = (x + y)*z
# against a_U = x*z + y*z (equal exactly) are an ulp apart, inverted at some states, and the guard
# hands the interval between the two ends to the rescaler -- with float64 actions a valid action, so
# the "counterexample" was none. A repaired violation is a counterexample only where the obligation
# fails exactly too (or where the repaired interval holds no number of the action dtype).
def _with_dtypes(monkeypatch, action: str, observation: str) -> None:
    import sdab_verify.check.core as core

    monkeypatch.setattr(
        core,
        "compare_environment",
        lambda spec, env: {
            "compared": True,
            "env_id": spec.env_id,
            "action_box": "equal",
            "action_dtype": action,
            "observation_dtype": observation,
            "observation_box": "equal",
            "note": "",
        },
    )


_BOX3 = {"obs": (x, y, z), "low": (-1, -1, -1), "high": (1, 1, 1), "act": (-3, 3)}
_INVERTED_BY_AN_ULP = [0.7148085531751387, -0.9328288493890713, 0.45931089285988813]


def test_a_violation_the_guard_repairs_is_no_counterexample(monkeypatch):
    from sdab_verify.rescale import rescale

    spec = _spec([(x + y) * z], [x * z + y * z], **_BOX3)
    assert runs_violated(spec, "non-empty[0]", _INVERTED_BY_AN_ULP, dtype_part=False)  # a_L > a_U by an ulp
    low, high = spec.bounds(np.array(_INVERTED_BY_AN_ULP))  # what runs: repaired, and a float64 action fits
    assert np.isfinite(rescale(np.zeros(1), low, high, "lin", dtype=np.float64)).all()
    _with_dtypes(monkeypatch, "float64", "float64")
    assert chk.check(spec, "lin", env=True).verdict("non-empty[0]").verdict == PROVED


def test_the_exact_recheck_of_repaired_violations_is_what_drops_them(monkeypatch):
    import sdab_verify.check.falsify as falsify

    _with_dtypes(monkeypatch, "float64", "float64")
    monkeypatch.setattr(falsify, "_repaired", lambda ob, spec, lo, hi, states, dtypes: np.zeros(len(lo), dtype=bool))
    spec = _spec([(x + y) * z], [x * z + y * z], **_BOX3)
    assert chk.check(spec, "lin", env=True).verdict("non-empty[0]").verdict == "counterexample"  # before


def test_a_repaired_interval_with_no_float32_and_an_exact_violation_stay_counterexamples(monkeypatch):
    # float32 actions: the repaired interval [a_U, a_L] of two doubles an ulp apart holds no float32
    spec = _spec([(x + y) * z], [x * z + y * z], **_BOX3)
    assert _verdict(spec, "non-empty[0]", falsify=True).verdict == "counterexample"
    # a_U = 3 + x/10**15 exceeds act_high = 3 within the guard's tolerance, and exactly
    spec = _spec([sp.Integer(-3)], [3 + x / 10**15], low=(0,), high=(1,), act=(-3, 3))
    _with_dtypes(monkeypatch, "float64", "float64")
    assert _verdict(spec, "inside-action-space[0]", falsify=True).verdict == "counterexample"


# -- an environment whose own code fails -------------------------------------------------------------
# gymnasium.make was guarded, env.close() was not: a spec module that registers an env whose close()
# raises made `sdab check` end in a traceback. The spaces were read before: the env is compared.
def test_an_env_that_fails_to_close_is_still_compared():
    import gymnasium as gym

    class _FailsToClose(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
        action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float16)

        def reset(self, *, seed=None, options=None):
            return self.observation_space.sample(), {}

        def close(self):
            raise RuntimeError("the simulator crashed on close")

    gym.register("Round6FailsToClose-v0", entry_point=_FailsToClose)
    try:
        spec = Spec(
            name="round6-close", env_id="Round6FailsToClose-v0", obs=[x], obs_low=[-1], obs_high=[1],
            act_low=[-1], act_high=[1], lower=[sp.Integer(-1)], upper=[sp.Integer(1)],
        )  # fmt: skip
        for env in (True, None):
            result = chk.check(spec, "lin", env=env)
            assert result.environment["compared"] and result.environment["action_dtype"] == "float16"
    finally:
        gym.registry.pop("Round6FailsToClose-v0", None)
