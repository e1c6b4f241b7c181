"""The compiled (numba) block of rescale: the same bits as the numpy block on adversarial input,
the hard bounds, the formula link, what falls back, and that numba stays out of small calls."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from test_rescale import FAST, intervals

from sdab_verify import rescale as R
from sdab_verify.rescale import RescaleError, rescale, use_compiled

numba = pytest.importorskip("numba")

BIJECTIONS = ("lin", "pwl", "hyp")
ENDS = [(-1.0, 0.0, 1.0), (0.0, 0.25, 1.0), (-1.0, 0.5, 1.0), (-2.0, -1.75, 4.0)]  # (x_L, x_0, x_U), dyadic
FORMULAS = (R.lin_formula, R.pwl_branch, R.hyp_formula)


def _kernel_map() -> dict:
    return R._kernels((R.lin_formula, R.pwl_branch, R.hyp_formula))


class _Spy:
    """Records what the compiled block and the numpy fast block returned (None: declined)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.compiled: list = []
        self.fast: list = []
        compiled, fast = R._compiled_forward, R._fast_forward

        def spy_compiled(*args):
            self.compiled.append(compiled(*args))
            return self.compiled[-1]

        def spy_fast(*args):
            self.fast.append(fast(*args))
            return self.fast[-1]

        monkeypatch.setattr(R, "_compiled_forward", spy_compiled)
        monkeypatch.setattr(R, "_fast_forward", spy_fast)


def _outcome(f):
    try:
        return f()
    except RescaleError as err:
        return str(err)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit for float64/float32; value and sign for others (long double has padding bytes)."""
    if a.dtype in (np.float64, np.float32):
        kind = np.uint64 if a.dtype == np.float64 else np.uint32
        return np.array_equal(a.view(kind), b.view(kind))
    return np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


def compare_paths(spy: _Spy, method: str, x, lo, hi, a0, takes: bool = True, **kwargs) -> bool:
    """rescale with the compiled block against rescale with numpy only: the same bits (the sign of
    zero included) and dtype, or the same refusal; the compiled block covers exactly what the numpy
    fast block covers (``takes``: the kernel takes this dtype and layout); covered outputs lie
    inside [low, high] in the output dtype. Returns whether the compiled block covered the call."""
    spy.compiled.clear(), spy.fast.clear()
    anchor = None if method == "lin" else a0
    compiled = _outcome(lambda: rescale(x, lo, hi, method, anchor=anchor, **kwargs))
    covered = bool(spy.compiled) and spy.compiled[-1] is not None
    assert not spy.fast or not covered, "the numpy block ran after the compiled one covered the call"
    previous = use_compiled(False)
    try:
        spy.fast.clear()
        numpy_only = _outcome(lambda: rescale(x, lo, hi, method, anchor=anchor, **kwargs))
    finally:
        use_compiled(previous)
    if isinstance(compiled, str) or isinstance(numpy_only, str):
        assert compiled == numpy_only, (compiled, numpy_only)
        assert not covered, "the compiled block covered a call the numpy code refuses"
        return False
    assert compiled.dtype == numpy_only.dtype and compiled.shape == numpy_only.shape
    assert _same_bits(compiled, numpy_only), (compiled, numpy_only)
    fast_covered = bool(spy.fast) and spy.fast[-1] is not None
    if takes and spy.compiled:  # the compiled block decides as the numpy fast block does
        assert covered == fast_covered or not np.isfinite(numpy_only).all(), (covered, fast_covered)
    if covered:
        y = compiled.astype(np.float64)
        lo64, hi64 = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        assert np.isfinite(y).all() and (y >= lo64).all() and (y <= hi64).all(), (y, lo64, hi64)
    return covered


@st.composite
def blocks(draw, method: str):
    """An adversarial block above the batch-1 size: per-element or shared (scalar) bounds from
    test_rescale's intervals (subnormal, huge, one-ulp and degenerate widths), x on the ends, at
    x_0 (±0), one ulp inside them, subnormal, sometimes invalid; float64/float32; 1-D or 2-D."""
    dtype = draw(st.sampled_from([np.float64, np.float32]))
    n = draw(st.integers(R._SMALL + 1, 12))
    xl, x0, xu = draw(st.sampled_from(ENDS))
    shared = draw(st.booleans())
    rows = draw(
        st.lists(intervals(dtype, strict=method == "hyp"), min_size=1 if shared else n, max_size=1 if shared else n)
    )
    lo, a0, hi = (np.array(col, dtype=dtype) for col in zip(*rows))
    if shared and draw(st.booleans()):
        lo, a0, hi = (v.reshape(()) for v in (lo, a0, hi))  # 0-d, as Python floats become
    t = dtype
    special = [xl, xu, x0, -0.0 if x0 == 0 else x0, np.nextafter(t(x0), t(xu)), np.nextafter(t(x0), t(xl))]
    special += [np.nextafter(t(xl), t(xu)), np.nextafter(t(xu), t(xl)), 5e-324, -1.4e-45]
    pool = st.sampled_from([float(t(v)) for v in special]) | st.floats(xl, xu, width=64 if t is np.float64 else 32)
    if draw(st.integers(0, 9)) == 0:  # now and then an element the kernel must not cover
        pool = pool | st.sampled_from([np.nan, np.inf, xu + 0.5, xl - 1e-300])
    x = np.array(draw(st.lists(pool, min_size=n, max_size=n)), dtype=dtype)
    if n % 2 == 0 and draw(st.booleans()):
        x = x.reshape(2, n // 2)
        lo, a0, hi = (v if v.size == 1 else v.reshape(x.shape) for v in (lo, a0, hi))
    cast = draw(st.sampled_from([None, np.float32]))
    return x, lo, hi, a0, dict(x_anchor=x0, x_low=xl, x_high=xu, dtype=cast)


@pytest.mark.parametrize("method", BIJECTIONS)
@settings(FAST, max_examples=100)
@given(data=st.data())
def test_compiled_block_equals_numpy_block_bitwise(method, data):
    x, lo, hi, a0, kwargs = data.draw(blocks(method))
    with pytest.MonkeyPatch.context() as monkeypatch:
        compare_paths(_Spy(monkeypatch), method, x, lo, hi, a0, **kwargs)


@pytest.mark.parametrize("method", BIJECTIONS)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("cast", [None, np.float32])
def test_compiled_block_covers_the_common_case(method, dtype, cast, monkeypatch):
    """A vectorized env's block (per-element bounds, x at the ends and the anchor) is covered, so
    the comparison above is not vacuous; also the large-array entry."""
    spy = _Spy(monkeypatch)
    rng = np.random.default_rng(0)
    for n in (1000, 4 * R._CHUNK + 1):
        lo = rng.uniform(-3, -0.5, n).astype(dtype)
        hi = rng.uniform(0.5, 3, n).astype(dtype)
        a0 = ((lo + hi) / 2).astype(dtype)
        x = rng.uniform(-1, 1, n).astype(dtype)
        x[:3] = -1.0, 0.0, 1.0
        assert compare_paths(spy, method, x, lo, hi, a0, dtype=cast), n


def test_sigma_at_the_anchor_is_the_anchor_value(monkeypatch):
    """σ_hyp divides by t = ±0 at x_0: IEEE ±inf gives y_0 exactly, not ZeroDivisionError or NaN."""
    spy = _Spy(monkeypatch)
    lo, hi = np.linspace(-2, -1, 8), np.linspace(1, 3, 8)
    a0 = np.linspace(-0.5, 0.75, 8)
    for x0 in (0.0, -0.0):
        y = rescale(np.full(8, x0), lo, hi, "hyp", anchor=a0)
        assert spy.compiled[-1] is not None and np.array_equal(y, a0)


def test_a_kernel_an_ulp_outside_is_caught(monkeypatch):
    """Planted bug: a kernel that writes one value an ulp above high fails compare_paths."""
    spy = _Spy(monkeypatch)
    kernels = dict(_kernel_map())
    real = kernels[("lin", False)]

    def an_ulp_out(x, lo, hi, a0, xl, x0, xu, out):
        covered = real(x, lo, hi, a0, xl, x0, xu, out)
        out[-1] = np.nextafter(hi[-1], np.inf)
        return covered

    kernels[("lin", False)] = an_ulp_out
    monkeypatch.setitem(R._KERNELS, FORMULAS, kernels)
    x, lo, hi = np.ones(6), np.zeros(6), np.arange(1.0, 7.0)
    with pytest.raises(AssertionError):
        compare_paths(spy, "lin", x, lo, hi, None)
    monkeypatch.setitem(kernels, ("lin", False), real)
    assert compare_paths(spy, "lin", x, lo, hi, None)


def test_a_kernel_covering_a_degenerate_row_is_caught(monkeypatch):
    """Planted bug: a kernel that claims a block with a degenerate row (low == high) fails."""
    spy = _Spy(monkeypatch)
    kernels = dict(_kernel_map())
    real = kernels[("pwl", False)]
    kernels[("pwl", False)] = lambda *args: real(*args) or True
    monkeypatch.setitem(R._KERNELS, FORMULAS, kernels)
    lo, hi = np.array([0.0, 1.0, 1.0, 2.0, 3.0]), np.array([1.0, 1.0, 2.0, 3.0, 4.0])
    with pytest.raises(AssertionError):
        compare_paths(spy, "pwl", np.zeros(5), lo, hi, lo)


def test_an_edited_formula_reaches_the_compiled_block(monkeypatch):
    """One source of truth: the kernels compile rescale's formula functions as they are now, so
    an edit (here: σ_lin with the ratio squared) changes the compiled results as it changes the
    numpy ones."""
    spy = _Spy(monkeypatch)
    monkeypatch.setattr(R, "_KERNELS", dict(R._KERNELS))

    def squared(x, xl, xu, yl, yu):
        return yl + (yu - yl) * (((x - xl) / (xu - xl)) * ((x - xl) / (xu - xl)))

    x, lo, hi = np.linspace(-1, 1, 9), np.full(9, -2.0), np.full(9, 6.0)
    before = rescale(x, lo, hi)
    monkeypatch.setattr(R, "lin_formula", squared)
    assert compare_paths(spy, "lin", x, lo, hi, None)
    after = rescale(x, lo, hi)
    assert not np.array_equal(after, before) and after[4] == 0.0  # -2 + 8 * 0.25


@pytest.mark.parametrize(
    "bad, message",
    [
        ("x_nan", r"value outside \[-1, 1\] or not finite .* in 1 element\(s\); first at index \(2, 1\)"),
        ("x_above", r"value outside .* first at index \(2, 1\)"),
        ("low_nan", r"bounds: interval not finite .* first at index \(2, 1\)"),
        ("inverted", r"bounds: interval not finite .* first at index \(2, 1\)"),
        ("anchor", r"anchor outside \[low, high\].* first at index \(2, 1\)"),
    ],
)
def test_what_the_kernel_refuses_raises_naming_the_element_in_the_full_array(bad, message, monkeypatch):
    spy = _Spy(monkeypatch)
    x, lo, hi, a0 = np.zeros((3, 5)), np.full((3, 5), -1.0), np.full((3, 5), 2.0), np.full((3, 5), 0.5)
    i = (2, 1)
    if bad == "x_nan":
        x[i] = np.nan
    elif bad == "x_above":
        x[i] = np.nextafter(1.0, 2.0)
    elif bad == "low_nan":
        lo[i] = np.nan
    elif bad == "inverted":
        lo[i] = 3.0
    else:
        a0[i] = 2.5
    with pytest.raises(RescaleError, match=message):
        rescale(x, lo, hi, "pwl", anchor=a0)
    assert spy.compiled and all(r is None for r in spy.compiled)  # reached, declined


@pytest.mark.parametrize(
    "case",
    ["clip_invalid", "anchor_fallback", "degenerate", "float16", "longdouble", "broadcast_row", "strided", "clip"],
)
def test_what_the_kernel_does_not_take_runs_the_numpy_code(case, monkeypatch):
    """Invalid x under invalid='clip', the anchor fallback, degenerate rows, exotic dtypes and
    layouts: the numpy code maps them, exactly as with the kernels off."""
    spy = _Spy(monkeypatch)
    rng = np.random.default_rng(1)
    x, lo, hi = rng.uniform(-1, 1, (6, 4)), rng.uniform(-3, -1, (6, 4)), rng.uniform(1, 3, (6, 4))
    a0, kwargs, method = np.zeros((6, 4)), {}, "hyp"
    if case == "clip_invalid":
        x[1, 1], kwargs = np.nan, dict(invalid="clip")
    elif case == "anchor_fallback":
        a0[2, 2], kwargs = 5.0, dict(anchor_fallback="clip")
    elif case == "degenerate":
        lo[3, 0] = hi[3, 0] = a0[3, 0] = 0.5
    elif case == "float16":
        x, lo, hi, a0, method = (
            x.astype(np.float16),
            lo.astype(np.float16),
            hi.astype(np.float16),
            a0.astype(np.float16),
            "pwl",
        )
    elif case == "longdouble":
        x = x.astype(np.longdouble)
    elif case == "broadcast_row":
        lo, hi = lo[0], hi[0]
    elif case == "strided":
        x = np.asfortranarray(x)
    else:
        method, kwargs = "clip", dict(action_low=-3.0, action_high=3.0)
    assert not compare_paths(spy, method, x, lo, hi, a0, takes=False, **kwargs)
    assert all(r is None for r in spy.compiled)


def test_numba_missing_means_numpy(monkeypatch):
    """Simulated ImportError: no crash, the numpy code's bits, and the reason recorded."""
    monkeypatch.setitem(sys.modules, "numba", None)
    monkeypatch.delitem(sys.modules, "sdab_verify._rescale_kernels", raising=False)
    monkeypatch.setattr(R, "_KERNELS", {})
    monkeypatch.setattr(R, "_COMPILED_WHY", "")
    x, lo, hi = np.linspace(-1, 1, 50), np.full(50, -2.0), np.full(50, 5.0)
    y = rescale(x, lo, hi, "hyp", anchor=np.zeros(50))
    assert R._KERNELS[FORMULAS] == {} and "import of numba halted" in R._COMPILED_WHY
    previous = use_compiled(False)
    try:
        assert np.array_equal(y, rescale(x, lo, hi, "hyp", anchor=np.zeros(50)))
    finally:
        use_compiled(previous)


def test_a_kernel_that_fails_to_compile_means_numpy(monkeypatch):
    def broken(*args):
        raise numba.core.errors.TypingError("planted compile failure")

    monkeypatch.setattr(R, "_KERNELS", {FORMULAS: {(m, c): broken for m in BIJECTIONS for c in (False, True)}})
    monkeypatch.setattr(R, "_COMPILED_WHY", "")
    x, lo, hi = np.linspace(-1, 1, 50), np.full(50, -2.0), np.full(50, 5.0)
    y = rescale(x, lo, hi, "pwl", anchor=np.zeros(50), dtype=np.float32)
    assert y.dtype == np.float32 and ((y >= -2) & (y <= 5)).all()
    assert R._KERNELS[FORMULAS] == {} and "planted compile failure" in R._COMPILED_WHY


def test_torch_without_gradient_takes_the_kernel_with_gradient_the_torch_block(monkeypatch):
    spy = _Spy(monkeypatch)
    n = 1000
    lo, hi, a0 = (
        torch.full((n,), -2.0, dtype=torch.float64),
        torch.linspace(1, 3, n, dtype=torch.float64),
        torch.zeros(n, dtype=torch.float64),
    )
    x = torch.linspace(-1, 1, n, dtype=torch.float64)
    plain = rescale(x, lo, hi, "hyp", anchor=a0)
    assert len(spy.compiled) == 1 and spy.compiled[0] is not None
    tracked = rescale(x.clone().requires_grad_(True), lo, hi, "hyp", anchor=a0)
    assert len(spy.compiled) == 1 and tracked.requires_grad
    assert np.array_equal(plain.numpy(), tracked.detach().numpy())


_FUSED_ASM = re.compile(r"\bv?f(n)?m(add|sub)\d", re.I)
_FAST_IR = re.compile(r"\bf(add|sub|mul|div)\s+(fast|contract|reassoc|nnan|ninf|nsz|arcp|afn)\b")


def _fused(dispatcher) -> list[str]:
    """Fused multiply-adds in the machine code, or fast-math flags in the LLVM IR, of every
    signature ``dispatcher`` has compiled."""
    found = []
    for sig, asm in dispatcher.inspect_asm().items():
        found += [f"{sig}: {m.group(0)}" for m in _FUSED_ASM.finditer(asm)]
    for sig, ir in dispatcher.inspect_llvm().items():
        found += [f"{sig}: {m.group(0)}" for m in _FAST_IR.finditer(ir)]
    return found


def test_kernels_are_compiled_without_fused_or_fast_math():
    """No FMA contraction, no fast-math flags: each rounding step is the numpy code's."""
    rng = np.random.default_rng(2)
    lo, hi, x = rng.uniform(-3, -1, 8), rng.uniform(1, 3, 8), rng.uniform(-1, 1, 8)
    for method in BIJECTIONS:
        rescale(x, lo, hi, method, anchor=np.zeros(8))
        rescale(x, lo, hi, method, anchor=np.zeros(8), dtype=np.float32)
    for key, kernel in _kernel_map().items():
        assert kernel.signatures, key
        assert _fused(kernel) == [], key


def test_the_fused_math_check_catches_fastmath():
    """Planted bug for the check above: a fastmath function is flagged."""
    planted = numba.njit(fastmath=True)(lambda a, b, c: a * b + c)
    planted(1.0, 2.0, 3.0)
    assert _fused(planted)


def test_small_calls_do_not_import_numba():
    """``import sdab_verify`` and batch-1 steps never import numba; the first block does."""
    code = (
        "import sys, numpy as np, sdab_verify\n"
        "from sdab_verify.rescale import rescale\n"
        "rescale(np.zeros(1), -1.0, 1.0, 'hyp', anchor=0.0)\n"
        "rescale(np.zeros(4), np.full(4, -1.0), np.full(4, 1.0), 'pwl', anchor=np.zeros(4))\n"
        "assert 'numba' not in sys.modules, 'numba imported by a small call'\n"
        "from sdab_verify import rescale as R\n"
        "R._kernels((R.lin_formula, R.pwl_branch, R.hyp_formula))\n"
        "assert 'numba' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
