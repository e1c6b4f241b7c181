"""Round 6 of ``sdab verify`` / ``sdab prove``: verdicts that rest on the wrong evidence.

Each test was written against the code before its fix and failed there (the docstring says how)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sdab_verify import rescale as R
from sdab_verify import spec as specs
from sdab_verify.proofs import numeric
from sdab_verify.verify import verify_agent


# --------------------------------------------------------------------------------------------
# sdab prove: a rounding bug on one entry path, one σ, one dtype must fail C2
# --------------------------------------------------------------------------------------------
def _clamp_skipped_on_the_step_path(monkeypatch, method: str, dtype) -> None:
    """The batch-1 entry every environment step takes (``_float_element``) clamps onto [low, high]
    but not onto ``dtype``'s grid (float32) or not at all (float64) -- for ``method`` only."""
    exact = R._float_element

    def planted(forward, m, v, lo, hi, a0, alo, ahi, x_anchor, x_low, x_high, invalid, fallback, cast):
        wide = cast is None or np.dtype(cast) == np.float64  # float64 output: no cast to make
        if m != method or not forward or wide != (dtype == np.float64):
            return exact(forward, m, v, lo, hi, a0, alo, ahi, x_anchor, x_low, x_high, invalid, fallback, cast)
        y = exact(forward, m, v, lo, hi, a0, alo, ahi, x_anchor, x_low, x_high, invalid, fallback, None)
        if y is None or dtype == np.float32:
            return y
        params = (x_low, x_anchor, x_high, lo, a0 if m != "lin" else (lo + hi) / 2, hi)
        return R._sigma(m, v, *params, R._FLOAT)  # float64: the clamp left out

    monkeypatch.setattr(R, "_float_element", planted)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("method", ["lin", "pwl", "hyp"])
def test_a_rounding_bug_on_the_batch_1_path_fails_the_proof_of_that_sigma_and_dtype(monkeypatch, method, dtype):
    """Was PASS: C2 sampled the float32 cast on one 18-element block of dyadic bounds (float32 values:
    nothing to round) and every path in float64 only, so ``sdab prove`` (and ``sdab verify --enforce``,
    which cites it) passed while the path an environment step takes returned float32(1/3) =
    0.33333334 > a_U = 1/3. The other two σ still pass (the bug is caught where it is)."""
    assert numeric.check(method).verdict == "proved"
    _clamp_skipped_on_the_step_path(monkeypatch, method, dtype)
    planted = numeric.check(method)
    assert planted.verdict == "failed" and "outside" in planted.detail, planted.detail
    assert f"dtype={np.dtype(dtype).name}" in planted.detail
    for other in {"lin", "pwl", "hyp"} - {method}:
        assert numeric.check(other).verdict == "proved"


@pytest.mark.parametrize("path", ["block", "torch"])
def test_a_float32_rounding_bug_in_the_block_or_torch_path_fails_c2(monkeypatch, path):
    """The numpy block's and torch's clamp without the inward rounding (cast after clamping onto the
    float64 ends): both PASSed C2 before (its float32 check saw float32-representable bounds only)."""
    if path == "block":

        def planted(y, lo, hi, dtype, be):
            y = be.clamp(y, lo, hi)
            return y if dtype is None else be.cast(y, dtype)

        monkeypatch.setattr(R, "_clamp", planted)
    else:
        exact = R._map_torch

        def planted(forward, method, values, opts):
            *rest, dtype = opts
            y = exact(forward, method, values, (*rest, None))
            return y if dtype is None else y.to(dtype)

        monkeypatch.setattr(R, "_map_torch", planted)
    outcome = numeric.check("lin")
    assert outcome.verdict == "failed" and "float32" in outcome.detail, outcome.detail


def test_the_rounding_cases_hold_bounds_the_formulas_alone_leave():
    """The cases can fail: σ_lin, σ_pwl and σ_hyp unclamped land outside [low, high] on them (float64
    at x = 1; float32 by the cast), so only the clamp keeps the checked outputs inside."""
    lo, a0, hi = numeric.ROUNDING_CASES[-1]
    assert R.lin_formula(1.0, -1.0, 1.0, lo, hi) > hi
    assert R.pwl_branch(1.0, 0.0, a0, 1.0, hi) > hi
    assert R.hyp_formula(1.0, -1.0, 0.0, 1.0, lo, a0, hi) > hi
    assert float(np.float32(1 / 3)) > 1 / 3


def _bsac(tmp_path: Path) -> Path:
    import gymnasium as gym

    from sdab_verify.algos import BSAC

    env = gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -1.0, 1.0)
    model = BSAC("MlpPolicy", env, policy_kwargs={"net_arch": [3]}, buffer_size=10, device="cpu", seed=0)
    path = tmp_path / "bsac_bare.zip"
    model.save(path)
    return path


def test_verify_by_construction_is_not_proved_when_the_float32_step_path_leaves_the_bounds(tmp_path, monkeypatch):
    """Was "proved": ``sdab verify --enforce lin`` cites ``sdab prove``'s lin group for "σ maps every
    finite ã into [a_L, a_U]"; with the batch-1 float32 clamp planted out (Pendulum's action box is
    float32) the group still passed, so the verdict was proved while the deployed wrapper executed
    actions one float32 ulp outside. Now the group fails and the verdict is unknown."""
    spec = specs.load("pendulum-stabilize")
    agent = _bsac(tmp_path)
    _clamp_skipped_on_the_step_path(monkeypatch, "lin", np.float32)
    planted = verify_agent(agent, spec, budget_s=2, enforce="lin", marabou=False)
    assert planted.verdict == "unknown" and not planted.by_construction["rescaler_proof"]["ok"]
    assert "C2" in " ".join(planted.by_construction["rescaler_proof"]["failed"])


def test_by_construction_checks_the_spec_in_the_action_dtype_of_its_environment(tmp_path):
    """Was "proved": the by-construction spec check ran without the environment (``env=False``), so
    non-empty was decided in float32; the spec's env acts in a float16 Box, which holds no value in
    [0.1, 0.1 + 1e-5] -- ``sdab check`` (and certify's check stage) refute non-empty there, and the
    wrapper cannot execute any action. The spec's env is compared where it is registered, as they do."""
    import gymnasium as gym
    import sympy as sp

    from sdab_verify.algos import BSAC
    from sdab_verify.spec import Spec

    class Half(gym.Env):
        observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float16)

        def reset(self, *, seed=None, options=None):
            return np.zeros(1, np.float32), {}

        def step(self, action):
            return np.zeros(1, np.float32), 0.0, False, False, {}

    class Single(Half):
        action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    gym.register("Round6Half-v0", entry_point=Half)
    try:
        x = sp.Symbol("x", real=True)
        spec = Spec(
            name="half",
            env_id="Round6Half-v0",
            obs=[x],
            obs_low=[0.0],
            obs_high=[1.0],
            act_low=[-1.0],
            act_high=[1.0],
            lower=[sp.Float(0.1)],
            upper=[sp.Float(0.1) + sp.Float(1e-5)],
        )
        model = BSAC("MlpPolicy", Single(), policy_kwargs={"net_arch": [3]}, buffer_size=10, device="cpu", seed=0)
        model.save(tmp_path / "half.zip")
        result = verify_agent(tmp_path / "half.zip", spec, budget_s=5, enforce="lin", marabou=False)
    finally:
        gym.envs.registry.pop("Round6Half-v0", None)
    assert result.verdict == "counterexample", result.by_construction["spec_check"]
    check = result.by_construction["spec_check"]
    assert check["environment"]["action_dtype"] == "float16"
    assert {o["name"]: o["verdict"] for o in check["obligations"]}["non-empty[0]"] == "counterexample"


def test_the_clip_baselines_clamp_is_sampled_where_it_is_verified_by_construction(tmp_path, monkeypatch):
    """Was "proved": ``--enforce clip`` cited the rescaler's final clamp ("property-tested") and ran
    nothing for it -- with the batch-1 float32 clamp planted out of clip's path, the deployment
    executed float32(1/3) > a_U and the verdict stayed proved. The clamp's rounding sample now runs."""
    spec = specs.load("pendulum-stabilize")
    agent = _bsac(tmp_path)
    sound = verify_agent(agent, spec, budget_s=2, enforce="clip", marabou=False)
    assert sound.verdict == "proved" and sound.by_construction["rescaler_proof"]["ok"]
    _clamp_skipped_on_the_step_path(monkeypatch, "clip", np.float32)
    planted = verify_agent(agent, spec, budget_s=2, enforce="clip", marabou=False)
    assert planted.verdict == "unknown" and not planted.by_construction["rescaler_proof"]["ok"]
    assert "outside" in " ".join(planted.by_construction["rescaler_proof"]["failed"])


@pytest.mark.parametrize("where", ["", "folder", "file/x.md"])
def test_an_unusable_prove_report_is_bad_input_before_the_proofs_run(tmp_path, monkeypatch, where):
    """Was ~10 s of proofs, then "cannot write the report .: Device or resource busy" for ``--report ''``
    (the proofs' result lost): the location is checked first, one line, exit 2."""
    import sdab_verify.prove as P
    from sdab_verify.cli import main

    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("a file, not a folder")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(P, "prove", lambda **kw: pytest.fail("the proofs ran before the report location was checked"))
    assert main(["prove", "--report", where]) == 2


def test_an_empty_verify_out_is_bad_input_not_the_current_directory(tmp_path, monkeypatch):
    """Was exit 1 with verify.json, verify.md, regions.png and verify.rrd written into the current
    directory: ``--out ''`` is no location (as ``sdab certify`` says of its own)."""
    from agent_files import planted_sac

    from sdab_verify.cli import main

    agent = str(planted_sac(tmp_path, spike=False))  # an SB3 SAC: verified in network mode
    monkeypatch.chdir(tmp_path)
    assert main(["verify", agent, "--spec", "pendulum-stabilize", "--budget", "2", "--out", ""]) == 2
    assert not (tmp_path / "verify.json").exists()
    assert main(["verify", agent, "--spec", "pendulum-stabilize", "--budget", "2", "--out", "v"]) == 1
    assert (tmp_path / "v" / "verify.json").exists()  # the same run with a location: its verdict (S.1)
