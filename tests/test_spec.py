"""The spec contract: loading, the three compiled evaluators, and the runtime guard."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
import torch

from sdab_verify import spec as spec_mod
from sdab_verify.errors import SpecError

SHIPPED = ["pendulum-stabilize", "pendulum-avoid", "lunar-stabilize"]


def _domain_points(s, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(s.obs_low, s.obs_high, size=(n, s.obs_dim))
    if s.obs_names[:2] == ("cos_theta", "sin_theta"):
        theta = rng.uniform(-math.pi, math.pi, n)
        pts[:, 0], pts[:, 1] = np.cos(theta), np.sin(theta)
    return pts


def _threshold_points(s):
    """Points exactly on and one ulp beside each single-variable predicate threshold."""
    pts = [_domain_points(s, 64, seed=1)]
    for pred in s.predicates.values():
        for atom in pred.atoms(sp.Rel):
            diff = atom.lhs - atom.rhs
            syms = list(diff.free_symbols)
            if len(syms) != 1:
                continue
            i = s.symbols.index(syms[0])
            root = float(sp.solve(diff, syms[0])[0])
            for value in (root, np.nextafter(root, -np.inf), np.nextafter(root, np.inf)):
                block = _domain_points(s, 16, seed=i)
                block[:, i] = value
                pts.append(block)
    return np.clip(np.concatenate(pts), s.obs_low, s.obs_high)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_spec_loads_and_evaluates_with_the_contract_shapes(name):
    s = spec_mod.load(name)
    assert s.name == name and name in spec_mod.names()
    assert s.obs_low.dtype == np.float64 and s.obs_low.shape == (s.obs_dim,) == s.obs_high.shape
    assert s.act_low.shape == (s.act_dim,) == s.act_high.shape
    assert len(s.lower) == len(s.upper) == s.act_dim and len(s.symbols) == s.obs_dim
    pts = _domain_points(s)
    low, high = s.bounds(pts)
    assert low.shape == high.shape == (len(pts), s.act_dim) and low.dtype == np.float64
    assert np.all(low <= high)
    assert np.all(low >= s.act_low) and np.all(high <= s.act_high)
    lo1, hi1 = s.bounds(pts[0])
    assert lo1.shape == (s.act_dim,) and np.array_equal(lo1, low[0]) and np.array_equal(hi1, high[0])
    np.testing.assert_array_equal(s.anchor(pts), np.zeros((len(pts), s.act_dim)))
    assert len(s.content_hash) == 64 and s.source.endswith(".py")


@pytest.mark.parametrize("name", SHIPPED)
def test_scalar_numpy_and_torch_evaluators_agree_on_and_beside_thresholds(name):
    s = spec_mod.load(name)
    pts = _threshold_points(s)
    low, high = s.bounds(pts)
    for k in range(0, len(pts), 7):  # the batch-1 fast path is the scalar (math) compilation
        lo1, hi1 = s.bounds(pts[k])
        assert np.array_equal(lo1, low[k]) and np.array_equal(hi1, high[k]), pts[k]
    tlo, thi = s.bounds_torch(torch.tensor(pts, dtype=torch.float64))
    assert tlo.dtype == torch.float64
    np.testing.assert_array_equal(tlo.numpy(), low)
    np.testing.assert_array_equal(thi.numpy(), high)
    pts32 = pts.astype(np.float32)
    flo, fhi = s.bounds_torch(torch.tensor(pts32))
    assert flo.dtype == torch.float32
    # float32 output is rounded inward: never outside the float64 interval of the same obs
    low32, high32 = s.bounds(pts32.astype(np.float64))
    assert np.all(flo.double().numpy() >= low32) and np.all(fhi.double().numpy() <= high32)
    assert np.all(flo.double().numpy() - low32 <= 1e-6) and np.all(high32 - fhi.double().numpy() <= 1e-6)


def test_symbolic_side_uses_exact_parameter_values():
    s = spec_mod.load("pendulum-stabilize")
    assert s.parameters == {"epsilon": 0.1, "theta_T": 0.3, "theta_dot_T": 0.3}
    rationals = {r for e in s.lower for r in e.atoms(sp.Rational)}
    assert sp.Rational(0.3) in rationals or -sp.Rational(0.3) in rationals  # exact binary 0.3
    assert s.relations == [s.symbols[0] ** 2 + s.symbols[1] ** 2 - 1]
    assert set(s.predicates) >= {"UpwardLeft", "UpwardRight", "FastNeg", "FastPos", "Slow"}


def test_pendulum_stabilize_values_match_the_paper():
    s = spec_mod.load("pendulum-stabilize")
    sin = 0.15
    lo, hi = s.bounds(np.array([math.sqrt(1 - sin**2), sin, 0.0]))  # UpwardLeft ∧ Slow
    assert lo[0] == -2.0 and hi[0] == pytest.approx(-1.9 * sin / 0.3)
    lo, hi = s.bounds(np.array([0.99, -0.1, -1.0]))  # Upward ∧ FastNeg: slow down, [2-ε, 2]
    assert lo[0] == pytest.approx(1.9) and hi[0] == 2.0


def test_lunar_mapping_downward_velocity_and_tilt():
    s = spec_mod.load("lunar-stabilize")
    obs = np.zeros(8)
    obs[3] = -0.5  # vy = -0.5: falling at v = 0.5 > v_T -> main engine on
    lo, hi = s.bounds(obs)
    assert lo[0] == pytest.approx(0.01) and hi[0] == 1.0
    obs[4] = 0.3  # tilted left, not spinning back -> a_2 >= 0.5 + ε
    lo, hi = s.bounds(obs)
    assert lo[1] == pytest.approx(0.51) and hi[1] == 1.0
    obs[5] = -0.5  # already spinning back (SpinRight): no forcing
    assert s.bounds(obs)[0][1] == -1.0


def test_load_by_path_with_attribute(tmp_path):
    path = tmp_path / "my_spec.py"
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\nx = sp.Symbol('x')\n"
        "MINE = Spec(name='toy', env_id='Toy-v0', obs=[x], obs_low=[-1], obs_high=[1],\n"
        "            act_low=[-1], act_high=[1], lower=[sp.Min(x, 0)], upper=[1])\n"
    )
    s = spec_mod.load(f"{path}:MINE")
    assert s.name == "toy" and s.source == str(path)
    lo, hi = s.bounds(np.array([[0.5], [-0.25]]))
    np.testing.assert_array_equal(lo[:, 0], [0.0, -0.25])
    np.testing.assert_array_equal(hi[:, 0], [1.0, 1.0])
    assert s.anchor(np.zeros(1)) is None


def test_runtime_guard_rejects_nan_observations_and_wrong_shapes():
    s = spec_mod.load("pendulum-stabilize")
    for bad in (np.array([np.nan, 0.0, 0.0]), np.array([[1.0, 0.0, np.inf]])):
        with pytest.raises(SpecError, match="non-finite observation"):
            s.bounds(bad)
    with pytest.raises(SpecError, match="non-finite"):
        s.bounds_torch(torch.tensor([[float("nan"), 0.0, 0.0]]))
    with pytest.raises(SpecError, match="shape"):
        s.bounds(np.zeros((2, 4)))


def test_runtime_guard_never_returns_an_inverted_or_undefined_interval():
    printed = spec_mod.load("lunar-stabilize-as-printed")
    obs = np.zeros(8)
    obs[4] = 0.3  # TiltLeft: printed a_U,2 'else -1' gives [0.51, -1]
    for evaluate in (
        lambda o: printed.bounds(o),
        lambda o: printed.bounds(o[None]),
        lambda o: printed.bounds_torch(torch.tensor(o)),
    ):
        with pytest.raises(SpecError, match="empty action interval in dim 1"):
            evaluate(obs)
    avoid = spec_mod.load("pendulum-avoid-as-printed")
    with pytest.raises(SpecError, match="not a finite number"):
        avoid.bounds(np.array([-1.0, 0.0, 0.0]))  # no case active: undefined
    low, high = printed.evaluate_unguarded(obs)  # the verifier's view: the violation itself
    assert low[0, 1] > high[0, 1]


def test_unknown_name_is_a_one_line_spec_error():
    with pytest.raises(SpecError, match="unknown spec 'nope'"):
        spec_mod.load("nope")
    with pytest.raises(SpecError, match="not found"):
        spec_mod.load("/nonexistent/spec.py:SPEC")


def test_as_printed_specs_are_listed_and_loadable():
    all_names = spec_mod.names(include_as_printed=True)
    for name in SHIPPED:
        assert f"{name}-as-printed" in all_names
        assert spec_mod.load(f"{name}-as-printed").name == f"{name}-as-printed"


def test_loading_a_spec_file_runs_it_twice_without_repeating_its_warnings(tmp_path):
    """load() runs a spec file twice (a spec must build the same way each run); the second run must
    not repeat the first one's side effects' warnings, e.g. gymnasium's 'Overriding environment'."""
    import uuid
    import warnings

    env_id = f"SdabTwiceLoaded{uuid.uuid4().hex}-v0"  # never registered before this load
    path = tmp_path / "registers.py"
    path.write_text(
        "import gymnasium as gym, sympy as sp\nfrom sdab_verify.spec import Spec\n"
        f"gym.register({env_id!r}, entry_point='gymnasium.envs.classic_control:PendulumEnv')\n"
        "x = sp.Symbol('x', real=True)\n"
        f"SPEC = Spec(name='twice', env_id={env_id!r}, obs=[x], obs_low=[-1], obs_high=[1], act_low=[-2],\n"
        "            act_high=[2], lower=[sp.Integer(-1)], upper=[sp.Integer(1)])\n"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert spec_mod.load(str(path)).env_id == env_id
    assert not [w for w in caught if "Overriding environment" in str(w.message)]


def test_a_deep_copy_of_a_built_spec_is_the_spec_and_stays_as_built():
    """Was: copy.deepcopy rebuilt every field, and the copy failed ensure_as_built ("changed after
    construction": its fingerprint names the built objects); gymnasium deep-copies env.spec's kwargs."""
    import copy

    spec = spec_mod.load("pendulum-stabilize")
    clone = copy.deepcopy({"spec": spec})["spec"]
    assert clone is spec
    clone.ensure_as_built()
