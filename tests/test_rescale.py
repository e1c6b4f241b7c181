"""Property tests of the rescalers: the hard guarantee in floating point, monotonicity, the
involution-swap inverse, derivatives, invalid input. Adversarial floats throughout."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sdab_verify import rescale as R
from sdab_verify.rescale import RescaleError, derivative, inverse, rescale

BIJECTIONS = ("lin", "pwl", "hyp")
GUARANTEE_EXAMPLES = 10_000  # per rescaler (issue: >= 10,000 in the default suite)
FAST = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)

SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1e-30, 1.0, -1.0, 2.0, 1e30, -1e30]
DTYPES = (np.float64, np.float32)


def _finite(dtype: type) -> st.SearchStrategy[float]:
    top = float(dtype(1e30))
    return st.one_of(
        st.sampled_from(SPECIAL),
        st.floats(-top, top, allow_nan=False, width=64 if dtype is np.float64 else 32),
        st.floats(-1e-300, 1e-300, allow_nan=False),
    )  # a value to round to ``dtype`` (float32: the tiny ones become 0 or subnormals)


# Strategies are built once, not per example: hypothesis validates every new strategy object, and
# rebuilding these inside each draw cost more than the code under test (same draws either way).
_FINITE = {dtype: _finite(dtype) for dtype in DTYPES}
_WIDTH_KIND = st.sampled_from(["free", "ulps", "degenerate"])
_ULPS = st.integers(1, 4)
_FRACTION = st.sampled_from([0.0, 1.0, 0.5, 1e-12, 1 - 1e-12]) | st.floats(0, 1)


@st.composite
def _intervals(draw, dtype, strict):
    a = dtype(draw(_FINITE[dtype]))
    kind = draw(_WIDTH_KIND)
    if kind == "free":
        b = dtype(draw(_FINITE[dtype]))
    elif kind == "ulps":
        b = a
        for _ in range(draw(_ULPS)):
            b = np.nextafter(b, dtype(np.inf))
    else:
        b = a
    lo, hi = (a, b) if a <= b else (b, a)
    assume(np.isfinite(hi - lo))
    frac = draw(_FRACTION)
    a0 = dtype(np.clip(lo + (hi - lo) * frac, lo, hi))
    if strict and lo < hi:
        if not lo < a0 < hi:
            a0 = np.nextafter(lo, hi)
        assume(lo < a0 < hi)
    if strict and lo == hi:
        a0 = lo
    return lo, a0, hi


_INTERVALS = {(dtype, strict): _intervals(dtype, strict) for dtype in DTYPES for strict in (False, True)}


def intervals(dtype=np.float64, strict=False) -> st.SearchStrategy[tuple]:
    """(low, anchor, high) in ``dtype``: huge, tiny, subnormal, one-ulp-wide and degenerate widths."""
    return _INTERVALS[dtype, bool(strict)]


def _near_one(dtype) -> list[float]:
    one, z = dtype(1), dtype(0)
    return [one, -one, np.nextafter(one, z), -np.nextafter(one, z), z, -z, dtype(1e-30), np.nextafter(z, one)]


_NEAR_ONE = {dtype: np.array(_near_one(dtype), dtype) for dtype in DTYPES}


@functools.cache
def normalized(dtype=np.float64, n=8) -> st.SearchStrategy[np.ndarray]:
    """1 to ``n`` normalized actions in ``dtype``: ±1, one ulp inside, ±0, tiny, and any in [-1, 1]."""
    pool = st.sampled_from(_near_one(dtype)) | st.floats(-1, 1, width=64 if dtype is np.float64 else 32)
    return st.lists(pool, min_size=1, max_size=n).map(lambda v: np.array(v, dtype=dtype))


def _assert_inside(y, lo, hi):
    assert np.all(np.isfinite(y)), y
    assert np.all(y >= lo) and np.all(y <= hi), (y, lo, hi)


_DTYPE = st.sampled_from(DTYPES)


@st.composite
def _guarantee_case(draw, strict):
    dtype = draw(_DTYPE)
    lo, a0, hi = draw(intervals(dtype, strict))
    return dtype, lo, a0, hi, np.concatenate([_NEAR_ONE[dtype], draw(normalized(dtype, 4))])


_GUARANTEE_CASES = {strict: _guarantee_case(strict) for strict in (False, True)}


@pytest.mark.parametrize("method", BIJECTIONS + ("clip",))
@settings(FAST, max_examples=GUARANTEE_EXAMPLES)
@given(data=st.data())
def test_every_finite_x_lands_inside_exactly(method, data):
    """One adversarial interval per example, a batch of adversarial x inside it (cheap examples)."""
    dtype, lo, a0, hi, x = data.draw(_GUARANTEE_CASES[method == "hyp"])
    kwargs = dict(anchor=a0) if method in ("pwl", "hyp") else {}
    if method == "clip":
        kwargs = dict(action_low=min(lo, dtype(-2)), action_high=max(hi, dtype(2)))
    y = rescale(x, lo, hi, method, **kwargs)
    assert y.dtype == dtype
    _assert_inside(y, lo, hi)
    # the batch-1 path (Python floats) as well as the block path, each element on its own
    singles = [rescale(x[i : i + 1], lo, hi, method, **kwargs) for i in range(x.size)]
    assert all(s.dtype == dtype for s in singles)
    _assert_inside(np.concatenate(singles), lo, hi)
    # after the cast to what a gymnasium Box(float32) receives
    try:
        y32 = rescale(x, lo, hi, method, dtype=np.float32, **kwargs)
    except RescaleError as err:  # only when [low, high] holds no float32 at all
        assert "no float32 value" in str(err)
        assert np.float32(lo) < lo or np.float32(hi) > hi or np.float32(lo) > hi
        with pytest.raises(RescaleError, match="no float32 value"):
            rescale(x[:1], lo, hi, method, dtype=np.float32, **kwargs)
        return
    assert y32.dtype == np.float32
    _assert_inside(y32.astype(np.float64), np.float64(lo), np.float64(hi))
    singles32 = [rescale(x[i : i + 1], lo, hi, method, dtype=np.float32, **kwargs) for i in range(x.size)]
    assert all(s.dtype == np.float32 for s in singles32)
    _assert_inside(np.concatenate(singles32).astype(np.float64), np.float64(lo), np.float64(hi))


@st.composite
def _monotone_case(draw, strict):
    dtype = draw(_DTYPE)
    lo, a0, hi = draw(intervals(dtype, strict))
    return dtype, lo, a0, hi, np.concatenate([draw(normalized(dtype, 32)), _NEAR_ONE[dtype]])


_MONOTONE_CASES = {strict: _monotone_case(strict) for strict in (False, True)}


@pytest.mark.parametrize("method", BIJECTIONS)
@settings(FAST, max_examples=1000)
@given(data=st.data())
def test_monotone_non_decreasing(method, data):
    dtype, lo, a0, hi, x = data.draw(_MONOTONE_CASES[method == "hyp"])
    x = np.sort(x)
    x = np.concatenate([x, np.nextafter(x, dtype(1))]).clip(-1, 1)
    x.sort()
    y = rescale(x, lo, hi, method, anchor=a0)
    assert np.all(np.diff(y) >= 0), (lo, a0, hi, x[np.argmin(np.diff(y))])


_WC_LOW, _WC_WIDTH, _WC_FRACTION = st.floats(-1e6, 1e6), st.floats(1e-3, 1e6), st.floats(0.05, 0.95)


def _well_conditioned(draw):
    lo = draw(_WC_LOW)
    width = draw(_WC_WIDTH) * max(1.0, abs(lo)) * 1e-3 + 1e-3
    frac = draw(_WC_FRACTION)
    return lo, lo + width * frac, lo + width


ROUNDTRIP_TOL = 1e-7  # |σ⁻¹(σ(x)) - x| in float64 when width >= 1e-3·max(1,|low|) and the anchor is 5-95% in


@pytest.mark.parametrize("method", BIJECTIONS)
@settings(FAST, max_examples=1000)
@given(data=st.data())
def test_inverse_undoes_rescale(method, data):
    lo, a0, hi = _well_conditioned(data.draw)
    x = data.draw(normalized(np.float64, 16))
    back = inverse(rescale(x, lo, hi, method, anchor=a0), lo, hi, method, anchor=a0)
    np.testing.assert_allclose(back, x, rtol=0, atol=ROUNDTRIP_TOL)
    y = rescale(x, lo, hi, method, anchor=a0)
    assert np.all((back >= -1) & (back <= 1))
    np.testing.assert_allclose(rescale(back, lo, hi, method, anchor=a0), y, rtol=1e-9, atol=1e-9 * (hi - lo))


@pytest.mark.parametrize("method", BIJECTIONS)
@settings(FAST, max_examples=500)
@given(data=st.data())
def test_derivative_matches_finite_differences(method, data):
    lo, a0, hi = _well_conditioned(data.draw)
    x = np.array(data.draw(st.lists(st.floats(-0.99, 0.99), min_size=1, max_size=8)))
    x = x[np.abs(x) > 1e-3] if method == "pwl" else x  # σ_pwl has a kink at x_0
    assume(x.size)
    h = 1e-6
    fd = (rescale(x + h, lo, hi, method, anchor=a0) - rescale(x - h, lo, hi, method, anchor=a0)) / (2 * h)
    rounding = 8 * np.finfo(float).eps * max(abs(lo), abs(hi)) / h  # cancellation in the difference
    np.testing.assert_allclose(
        derivative(x, lo, hi, method, anchor=a0), fd, rtol=1e-4, atol=1e-6 * (hi - lo) + rounding
    )
    # torch autograd agrees with the analytic derivative
    xt = torch.tensor(x, requires_grad=True)
    f64 = dict(dtype=torch.float64)
    rescale(
        xt, torch.tensor(lo, **f64), torch.tensor(hi, **f64), method, anchor=torch.tensor(a0, **f64)
    ).sum().backward()
    np.testing.assert_allclose(xt.grad.numpy(), derivative(x, lo, hi, method, anchor=a0), rtol=1e-9)


@pytest.mark.parametrize("method", BIJECTIONS)
def test_torch_equals_numpy_bitwise(method):
    rng = np.random.default_rng(0)
    lo = rng.normal(size=1000) * 10
    hi = lo + rng.exponential(size=1000)
    a0 = lo + (hi - lo) * rng.uniform(0.01, 0.99, 1000)
    x = rng.uniform(-1, 1, 1000)
    y_np = rescale(x, lo, hi, method, anchor=a0)
    y_t = rescale(torch.tensor(x), torch.tensor(lo), torch.tensor(hi), method, anchor=torch.tensor(a0))
    np.testing.assert_array_equal(y_t.numpy(), y_np)
    np.testing.assert_array_equal(
        inverse(torch.tensor(y_np), torch.tensor(lo), torch.tensor(hi), method, anchor=torch.tensor(a0)).numpy(),
        inverse(y_np, lo, hi, method, anchor=a0),
    )


@pytest.mark.parametrize("method", BIJECTIONS)
def test_scalar_block_and_chunked_paths_agree(method):
    rng = np.random.default_rng(1)
    n = 4 * R._CHUNK + 17
    lo = rng.normal(size=(n, 2))
    hi = lo + rng.exponential(size=(n, 2))
    a0 = (lo + hi) / 2
    x = rng.uniform(-1, 1, (n, 2))
    chunked = rescale(x, lo, hi, method, anchor=a0)
    block = np.concatenate(
        [
            rescale(x[i : i + 1000], lo[i : i + 1000], hi[i : i + 1000], method, anchor=a0[i : i + 1000])
            for i in range(0, n, 1000)
        ]
    )
    np.testing.assert_array_equal(chunked, block)
    for i in range(0, n, n // 7):
        np.testing.assert_array_equal(rescale(x[i], lo[i], hi[i], method, anchor=a0[i]), block[i])


def _outcome(f):
    try:
        return f()
    except RescaleError:
        return "raises"


_MOVE_ANCHOR = st.booleans()
_MOVED_ANCHOR = st.sampled_from(["a0", "below", "above", "nan"])
# "lo", "hi", "a0": the interval's ends and anchor, filled in once they are drawn
_SMALL_X = st.lists(
    st.sampled_from(_near_one(np.float64) + [np.nan, np.inf, 1.5, "lo", "hi", "a0"]) | st.floats(-1, 1),
    min_size=1,
    max_size=4,
)
_INVALID = st.sampled_from(["raise", "clip"])
_FALLBACK = st.sampled_from([None, "clip"])
_OUT_DTYPE = st.sampled_from([None, np.float32, np.float64])
_DIRECTION = st.sampled_from([rescale, inverse])


@st.composite
def _batch_one_case(draw, strict):
    """(lo, a0, hi, v, invalid, anchor_fallback, dtype, rescale or inverse), drawn in that order."""
    lo, a0, hi = draw(intervals(np.float64, strict))
    if draw(_MOVE_ANCHOR):
        a0 = {"a0": a0, "below": lo - 1.0, "above": hi + 1.0, "nan": np.nan}[draw(_MOVED_ANCHOR)]
    named = {"lo": lo, "hi": hi, "a0": a0}
    v = np.array([named[e] if isinstance(e, str) else e for e in draw(_SMALL_X)])
    return lo, a0, hi, v, draw(_INVALID), draw(_FALLBACK), draw(_OUT_DTYPE), draw(_DIRECTION)


_BATCH_ONE_CASES = {strict: _batch_one_case(strict) for strict in (False, True)}


@pytest.mark.parametrize("method", BIJECTIONS + ("clip",))
@settings(FAST, max_examples=2000)
@given(data=st.data())
def test_batch_one_fast_path_equals_block_path(method, data):
    """Up to 4 elements run on Python floats (rescale._float_element); beyond, numpy blocks.
    Both must give the same values -- or both raise -- for adversarial input, both directions."""
    lo, a0, hi, v, invalid, anchor_fallback, dtype, f = data.draw(_BATCH_ONE_CASES[method == "hyp"])
    kwargs = dict(anchor=a0, invalid=invalid, anchor_fallback=anchor_fallback, dtype=dtype)
    if method == "clip":
        kwargs.update(action_low=min(lo, -2.0), action_high=max(hi, 2.0))
    small = _outcome(lambda: f(v, lo, hi, method, **kwargs))
    block = _outcome(lambda: f(np.tile(v, 5), lo, hi, method, **kwargs))
    if isinstance(block, str) or isinstance(small, str):
        assert isinstance(small, str) and isinstance(block, str), (small, block)
        return
    assert small.dtype == block.dtype
    np.testing.assert_array_equal(small, block[: v.size])
    out_lo, out_hi = (lo, hi) if f is rescale else (-1.0, 1.0)  # the inverse lands in [x_L, x_U]
    _assert_inside(small.astype(np.float64), out_lo, out_hi)


@pytest.mark.parametrize("method", BIJECTIONS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1.0000000000000002, -1.5])
def test_invalid_x_raises_by_default_and_clip_is_safe(method, bad):
    x = np.array([0.0, bad, 0.5])
    with pytest.raises(RescaleError, match=r"1 element\(s\); first at index \(1,\)"):
        rescale(x, -2.0, 5.0, method, anchor=0.0)
    y = rescale(x, -2.0, 5.0, method, anchor=0.0, invalid="clip")
    _assert_inside(y, -2.0, 5.0)
    if np.isnan(bad):
        assert y[1] == rescale(np.array([0.0]), -2.0, 5.0, method, anchor=0.0)[0]  # NaN -> x_0
    xt = torch.tensor(x)
    with pytest.raises(RescaleError):
        rescale(xt, torch.tensor(-2.0), torch.tensor(5.0), method, anchor=0.0)
    _assert_inside(rescale(xt, -2.0, 5.0, method, anchor=0.0, invalid="clip").numpy(), -2.0, 5.0)


@pytest.mark.parametrize("method", BIJECTIONS)
def test_degenerate_interval(method):
    lo = np.array([3.0, -1e30, 0.0])
    x = np.array([-1.0, 0.3, 1.0])
    y = rescale(x, lo, lo, method, anchor=lo)
    np.testing.assert_array_equal(y, lo)
    np.testing.assert_array_equal(derivative(x, lo, lo, method, anchor=lo), 0.0)
    np.testing.assert_array_equal(inverse(lo, lo, lo, method, anchor=lo), 0.0)  # documented: x_0
    xt = torch.tensor(x, requires_grad=True)
    rescale(xt, torch.tensor(lo), torch.tensor(lo), method, anchor=torch.tensor(lo)).sum().backward()
    assert torch.all(torch.isfinite(xt.grad))


def test_inverted_or_nonfinite_bounds_raise_naming_the_row():
    with pytest.raises(RescaleError, match=r"low <= high in 1 element\(s\); first at index \(2,\)"):
        rescale(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 1.0, 0.0]))
    with pytest.raises(RescaleError, match="not finite"):
        rescale(np.zeros(2), np.array([0.0, np.nan]), 1.0)


@pytest.mark.parametrize("method", ["pwl", "hyp"])
def test_infeasible_anchor_raises_unless_fallback_opted_in(method):
    lo, hi = np.array([-1.0, 0.5, -1.0]), np.array([1.0, 2.0, 1.0])
    a0 = np.zeros(3)
    with pytest.raises(RescaleError, match=r"anchor.*1 element\(s\); first at index \(1,\)"):
        rescale(np.zeros(3), lo, hi, method, anchor=a0)
    y = rescale(np.array([-1.0, -1.0, 1.0]), lo, hi, method, anchor=a0, anchor_fallback="clip")
    _assert_inside(y, lo, hi)
    assert y[1] == 0.5  # anchor moved onto the lower end; x_L still maps to a_L


def test_hyp_anchor_must_be_strictly_inside():
    with pytest.raises(RescaleError, match="strictly inside"):
        rescale(np.array([0.5]), -1.0, 1.0, "hyp", anchor=1.0)
    assert rescale(np.array([0.5]), -1.0, 1.0, "pwl", anchor=1.0) == 1.0


def test_clip_baseline_is_not_invertible_in_clipped_region():
    y = rescale(np.array([-1.0, -0.9, 0.0, 1.0]), 0.0, 1.0, "clip", action_low=-2.0, action_high=2.0)
    np.testing.assert_array_equal(y, [0.0, 0.0, 0.0, 1.0])  # three x map to 0: no inverse there
    with pytest.raises(RescaleError, match="action_low"):
        rescale(np.zeros(1), 0.0, 1.0, "clip")


def test_inverse_is_the_swapped_core(monkeypatch):
    """Lemma 2 in the code: inverse calls the same core with in/out parameters exchanged."""
    calls = []
    real = R._sigma

    def spy(method, v, il, i0, iu, ol, o0, ou, be):
        calls.append((np.ndim(il), np.ndim(ol)))
        return real(method, v, il, i0, iu, ol, o0, ou, be)

    monkeypatch.setattr(R, "_sigma", spy)
    monkeypatch.setattr(R, "_COMPILED_ON", False)  # the compiled forward: tests/test_rescale_kernels.py
    lo, hi = np.linspace(-2, -1, 10), np.linspace(1, 3, 10)
    inverse(rescale(np.zeros(10), lo, hi, "hyp", anchor=0.0), lo, hi, "hyp", anchor=0.0)
    assert calls == [(0, 1), (1, 0)]  # forward: scalar x-params in; inverse: the bounds go in


def test_paper_figure_3_values():
    """Fig 3's setting: x in [-1, 1], anchor 0 -> 0, bounds [-2, 5]."""
    x = np.array([-1.0, 0.0, 1.0])
    for method in BIJECTIONS:
        np.testing.assert_allclose(
            rescale(x, -2.0, 5.0, method, anchor=0.0), [-2.0, 0.0 if method != "lin" else 1.5, 5.0]
        )


# --------------------------------------------------------------------------------------------
# The fast paths (issue 16): the same values as the general block code, the same refusals
# --------------------------------------------------------------------------------------------
def _general_block(x, lo, hi, method, a0, dtype=None):
    """The general block code, bypassing every fast path (σ_hyp in float64, as rescale does)."""
    if method == "hyp" and x.dtype == np.float32:
        x, lo, hi, a0 = (v.astype(np.float64) for v in (x, lo, hi, a0))
        dtype = np.float32 if dtype is None else dtype
    be, blocks = R._broadcast_all([x, lo, hi, a0, None, None])
    return np.asarray(R._map_block(be, True, method, *blocks, 0.0, -1.0, 1.0, "raise", None, dtype))


def _same(a, b):
    """Equal values and dtype (a zero's sign may differ: -0.0 == 0.0 is inside the same bounds)."""
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a, b)


_ROWS = {
    (dtype, strict): st.lists(intervals(dtype, strict), min_size=R._SMALL + 1, max_size=12)
    for dtype in DTYPES
    for strict in (False, True)
}
_CAST = st.sampled_from([None, np.float32])


@st.composite
def _fast_block_case(draw, strict):
    """(x, low, anchor, high, cast): 5 to 12 rows, each its own adversarial interval."""
    dtype = draw(_DTYPE)
    lo, a0, hi = (np.array(col, dtype=dtype) for col in zip(*draw(_ROWS[dtype, strict])))
    return np.resize(draw(normalized(dtype, 12)), lo.shape), lo, a0, hi, draw(_CAST)


_FAST_BLOCK_CASES = {strict: _fast_block_case(strict) for strict in (False, True)}


def _numpy_only(f):
    """``_outcome(f)`` with the compiled kernels off: the numpy fast block, where they would run."""
    previous = R.use_compiled(False)
    try:
        return _outcome(f)
    finally:
        R.use_compiled(previous)


@pytest.mark.parametrize("method", BIJECTIONS)
@settings(FAST, max_examples=1000)
@given(data=st.data())
def test_fast_block_equals_general_block(method, data):
    """Per-element adversarial bounds and anchors, a batch above the batch-1 size: the fast block
    (one reduction per check, one clamp; compiled, and the numpy one) against the general code,
    or all refuse."""
    x, lo, a0, hi, cast = data.draw(_FAST_BLOCK_CASES[method == "hyp"])
    fast, numpy_fast, general = (
        _outcome(lambda: rescale(x, lo, hi, method, anchor=a0, dtype=cast)),
        _numpy_only(lambda: rescale(x, lo, hi, method, anchor=a0, dtype=cast)),
        _outcome(lambda: _general_block(x, lo, hi, method, a0, cast)),
    )
    if any(isinstance(out, str) for out in (fast, numpy_fast, general)):
        assert all(isinstance(out, str) for out in (fast, numpy_fast, general)), (fast, numpy_fast, general)
        return
    _same(fast, general)
    _same(numpy_fast, general)
    _assert_inside(fast.astype(np.float64), lo.astype(np.float64), hi.astype(np.float64))


@pytest.mark.parametrize("method", BIJECTIONS)
@pytest.mark.parametrize("size", [3, 1000, 4 * R._CHUNK + 3])
@pytest.mark.parametrize("bad", ["x_nan", "x_above", "low_nan", "inverted", "width_inf", "anchor"])
def test_every_path_refuses_what_the_general_code_refuses(method, size, bad):
    """The batch-1 entry, the fast block and the fast chunks must fall back, not map, on bad rows."""
    x, lo, hi = np.zeros(size), np.full(size, -1.0), np.full(size, 2.0)
    a0 = np.full(size, 0.5)
    i = size // 2
    if bad == "x_nan":
        x[i] = np.nan
    elif bad == "x_above":
        x[i] = 1.0000000000000002
    elif bad == "low_nan":
        lo[i] = np.nan
    elif bad == "inverted":
        lo[i], hi[i] = 3.0, 2.0
    elif bad == "width_inf":
        lo[i], hi[i] = -1e308, 1e308
    elif bad == "anchor":
        if method == "lin":
            return
        a0[i] = 2.0 if method == "hyp" else 2.5  # hyp: on the end; pwl: outside
    with pytest.raises(RescaleError, match=rf"first at index \({i},\)"):
        rescale(x, lo, hi, method, anchor=a0)
    xt = [torch.tensor(v) for v in (x, lo, hi, a0)]
    with pytest.raises(RescaleError):
        rescale(xt[0], xt[1], xt[2], method, anchor=xt[3])


@pytest.mark.parametrize("method", BIJECTIONS)
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_torch_without_gradient_equals_torch_block(method, dtype):
    """CPU tensors needing no gradient run through the numpy code: same values and dtype as the
    torch block (a tensor that requires grad), for float32 (hyp: computed in float64) too."""
    rng = np.random.default_rng(3)
    n = 2000
    lo = torch.tensor(rng.normal(size=n) * 10, dtype=dtype)
    hi = lo + torch.tensor(rng.exponential(size=n), dtype=dtype) + 1e-3
    a0 = lo + (hi - lo) * torch.tensor(rng.uniform(0.01, 0.99, n), dtype=dtype)
    x = torch.tensor(rng.uniform(-1, 1, n), dtype=dtype)
    plain = rescale(x, lo, hi, method, anchor=a0)
    tracked = rescale(x.clone().requires_grad_(True), lo, hi, method, anchor=a0)
    assert isinstance(plain, torch.Tensor) and plain.dtype == tracked.dtype == dtype
    np.testing.assert_array_equal(plain.numpy(), tracked.detach().numpy())
    with torch.no_grad():
        np.testing.assert_array_equal(
            rescale(x.clone().requires_grad_(True), lo, hi, method, anchor=a0).numpy(), plain.numpy()
        )
    y = plain.clamp(lo, hi)
    back = inverse(y, lo, hi, method, anchor=a0)
    back_tracked = inverse(y.clone().requires_grad_(True), lo, hi, method, anchor=a0)
    assert back.dtype == back_tracked.dtype == dtype
    np.testing.assert_array_equal(back.numpy(), back_tracked.detach().numpy())


@settings(FAST, max_examples=300)
@given(data=st.data())
def test_anchor_feasible_small_path_equals_general(data):
    lo, a0, hi = data.draw(intervals(np.float64))
    a0 = data.draw(st.sampled_from([a0, lo, hi, lo - 1, hi + 1, np.nan]))
    low, high, anchor = np.array([lo, lo]), np.array([hi, hi]), np.array([a0, (lo + hi) / 2])
    for method in BIJECTIONS:
        small = R.anchor_feasible(low, high, anchor, method)
        _, (lo_b, hi_b, a0_b) = R._broadcast_all([low, high, anchor])
        np.testing.assert_array_equal(small, R._feasible(lo_b, hi_b, a0_b, method))
        assert small.dtype == bool
