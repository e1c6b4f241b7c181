"""Monotone bijections σ from the normalized interval [x_L, x_U] onto [low, high] (paper §3.2, App. A).

One source of truth for every rescaler. The *formulas* (``lin_formula``, ``pwl_branch``,
``hyp_formula``) use only ``+ - * /`` so the very same functions evaluate floats, numpy arrays,
torch tensors and sympy symbols; ``sdab prove`` proves its obligations about what these return for
symbolic inputs, so an edit here that breaks a property fails the proofs.

The numeric entry points (:func:`rescale`, :func:`inverse`, :func:`derivative`,
:func:`log_abs_derivative`) add what exact arithmetic does not need but floating point does:

* **the hard guarantee** -- every finite x in [x_L, x_U] maps into [low, high] *exactly*, also after
  the cast to ``dtype`` (the dtype the environment receives). The formulas are proved to map into
  the interval in exact arithmetic; rounding can still land an ulp outside (σ_hyp at x = ±1 does on
  ~1% of bound pairs), so the result is clamped to the interval shrunk inward to ``dtype``'s grid.
  The clamp never changes a value that the exact formula puts inside the interval by more than the
  rounding error, and it is monotone, so monotonicity survives.
* **invalid input** -- NaN, ±inf or x outside [x_L, x_U] raises :class:`RescaleError` by default;
  ``invalid="clip"`` is the documented safe mapping (out-of-range and ±inf -> nearest endpoint,
  NaN -> the normalized anchor x_0, whose image lies in the interval).
* **the inverse by involution swap** (Lemma 2): ``inverse`` is the same code as ``rescale`` with the
  x- and y- parameters exchanged, never a separate formula.

Degenerate intervals low == high: ``rescale`` returns low and the derivative is 0; ``inverse``
returns x_0 (lin: the midpoint), the one pre-image that is symmetric in the interval.

Parameters and broadcasting: ``x`` has any shape (batch..., act_dim); ``low``, ``high`` and
``anchor`` broadcast against it. ``x_low``/``x_high``/``x_anchor`` are scalars.

Speed (docs/performance.md, ``sdab bench rescale``): one env step (up to 4 elements) runs on Python
floats, a vectorized env's block as one reduction per check around the same core, large arrays in
cache-sized chunks, CPU tensors without gradient through the numpy code; every fast path hands
anything it does not cover to the general block code, and is tested equal to it. Blocks of more
than 4 elements run first through compiled kernels (numba, :mod:`sdab_verify._rescale_kernels`,
built on first use) that compile *these* formula functions and apply ``_sigma``'s scalar branch
rule, checks and clamp per element: what ``sdab prove`` says of ``_sigma`` holds for them because
tests/test_rescale_kernels.py checks them bit for bit against the numpy block (``_sigma`` plus the
clamp) on adversarial input, and C2 samples the block and chunk entry points, which they serve;
without numba, or where it fails, the numpy code runs (:func:`use_compiled`). The module is
longer than ~600 lines on purpose: the formulas, the core, its backends and every path that calls
it are one unit that ``sdab prove`` (C1, C2) and tests/test_rescale.py check together.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from sdab_verify.errors import SdabError
from sdab_verify.vocab import RESCALERS

Method = Literal["lin", "pwl", "hyp", "clip"]
METHODS: tuple[str, ...] = RESCALERS
ANCHORED: tuple[str, ...] = ("pwl", "hyp")


class RescaleError(SdabError, ValueError):
    """Invalid input to a rescaler (bad interval, infeasible anchor, NaN or out-of-range x)."""


# --------------------------------------------------------------------------------------------
# The formulas: + - * / only. Proved in proofs/ about exactly these functions.
# --------------------------------------------------------------------------------------------
def lin_formula(x: Any, xl: Any, xu: Any, yl: Any, yu: Any) -> Any:
    """σ_lin: the affine map with σ(x_L) = y_L, σ(x_U) = y_U (paper §3.2)."""
    return yl + (yu - yl) * ((x - xl) / (xu - xl))


def pwl_branch(x: Any, x0: Any, y0: Any, x_end: Any, y_end: Any) -> Any:
    """One piece of σ_pwl: the line through the anchor (x_0, y_0) and an end (x_end, y_end).

    σ_pwl is ``pwl_branch(x, x0, y0, xl, yl)`` for x < x_0 and ``pwl_branch(x, x0, y0, xu, yu)``
    for x >= x_0 (paper §3.2). Evaluated as y_0 + (y_end - y_0) · ((x - x_0) / (x_end - x_0)): the
    ratio lies in [0, 1], so nothing overflows -- the slope-first form (y_end - y_0) / (x_end - x_0)
    overflows to inf for the inverse of a sub-1e-308 piece, and inf · 0 at x = x_0 is NaN.
    """
    return y0 + (y_end - y0) * ((x - x0) / (x_end - x0))


def hyp_terms(xl: Any, x0: Any, xu: Any, yl: Any, y0: Any, yu: Any) -> tuple[Any, Any, Any]:
    """p, q, r of σ_hyp exactly as printed in paper §3.2: σ_hyp(x) = y_0 + p t / (q t + r), t = x - x_0."""
    p = (yl - y0) * (yu - y0) * (xu - xl)
    q = (yl - y0) * (xu - x0) - (yu - y0) * (xl - x0)
    r = (xl - x0) * (xu - x0) * (yu - yl)
    return p, q, r


def hyp_formula(x: Any, xl: Any, x0: Any, xu: Any, yl: Any, y0: Any, yu: Any) -> Any:
    """σ_hyp, in the form that is evaluated: with gaps a = x_0 - x_L, c = x_U - x_0, α = y_0 - y_L,
    β = y_U - y_0 (all > 0) and t = x - x_0,

        σ_hyp(x) = y_0 + α β (a + c) / (a β (c/t - 1) + c α (1 + a/t)).

    It equals the printed y_0 + p t / (q t + r) for t != 0 (``sdab prove`` checks the identity):
    q t + r = -(a β (c - t) + c α (t + a)), a sum of two same-signed terms on [x_L, x_U], so nothing
    cancels, and dividing through by t makes every rounding step monotone in t (the printed form's
    rounded values decrease between 1934 of 1e6 adjacent-float pairs). At t = ±0 IEEE arithmetic gives
    c/t = ±inf and the quotient ±0, i.e. y_0, the correct limit. The normalized variant α/(α+β)
    underflows for extreme anchors (α/β < 1e-308) and then yields 0/0; products α β do not underflow
    to 0 for any positive float64 gaps of order one, and overflow only for widths > 1e150 (refused).
    """
    a, c = x0 - xl, xu - x0
    alpha, beta = y0 - yl, yu - y0
    t = x - x0
    return y0 + alpha * beta * (a + c) / (a * beta * (c / t - 1) + c * alpha * (1 + a / t))


def hyp_formula_rational(x: Any, xl: Any, x0: Any, xu: Any, yl: Any, y0: Any, yu: Any) -> Any:
    """σ_hyp = y_0 + α β (a + c) t / (a β (c - t) + c α (t + a)): smooth at t = 0 (used for gradients)."""
    a, c = x0 - xl, xu - x0
    alpha, beta = y0 - yl, yu - y0
    t = x - x0
    return y0 + alpha * beta * (a + c) * t / (a * beta * (c - t) + c * alpha * (t + a))


def hyp_slope(x: Any, xl: Any, x0: Any, xu: Any, yl: Any, y0: Any, yu: Any) -> Any:
    """dσ_hyp/dx = α β (a + c) · a c (α + β) / (a β (c - t) + c α (t + a))² (> 0 on [x_L, x_U])."""
    a, c = x0 - xl, xu - x0
    alpha, beta = y0 - yl, yu - y0
    t = x - x0
    den = a * beta * (c - t) + c * alpha * (t + a)
    return alpha * beta * (a + c) * (a * c * (alpha + beta)) / (den * den)


HYP_MAX_WIDTH = 1e150  # α β stays finite in float64 below this


# --------------------------------------------------------------------------------------------
# Array backends: the few non-arithmetic operations, for numpy arrays, numpy scalars and torch.
# --------------------------------------------------------------------------------------------
_INF = float("inf")


_NOT_TORCH = frozenset({np.ndarray, float, int, type(None), np.float64, np.float32})


def _is_torch(*values: Any) -> bool:
    for v in values:
        if type(v) not in _NOT_TORCH and type(v).__module__.startswith("torch"):
            return True
    return False


class _Numpy:
    """numpy arrays; reductions (min/max) instead of boolean masks wherever a check allows."""

    where = staticmethod(np.where)
    log = staticmethod(np.log)
    abs = staticmethod(np.abs)
    nextafter = staticmethod(np.nextafter)

    @staticmethod
    def clamp(y: Any, lo: Any, hi: Any) -> Any:
        return np.clip(y, lo, hi, out=y if isinstance(y, np.ndarray) and y.flags.writeable else None)

    @staticmethod
    def any(mask: Any) -> bool:
        return bool(np.any(mask))

    @staticmethod
    def min(a: Any) -> Any:
        return a.min()

    @staticmethod
    def max(a: Any) -> Any:
        return a.max()

    @staticmethod
    def first_index(mask: Any) -> tuple[int, ...]:
        return tuple(int(i) for i in np.argwhere(mask)[0])

    @staticmethod
    def cast(v: Any, dtype: Any) -> Any:
        return np.asarray(v).astype(dtype, copy=False)

    @staticmethod
    def dtype_of(v: Any) -> Any:
        return np.asarray(v).dtype

    @staticmethod
    def with_gradient_of(value: Any, smooth: Any) -> Any:
        return value

    @staticmethod
    def quietly(f: Callable, *args: Any) -> Any:
        """f(*args) where a division by zero or an overflow is an IEEE inf/NaN, not a warning."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return f(*args)

    @staticmethod
    def scalar_like(v: Any, c: float) -> Any:
        """c in v's dtype: numpy's where() of two Python floats would promote float32 to float64."""
        return v.dtype.type(c)

    @staticmethod
    def full_like(v: Any, c: Any) -> Any:
        """c in v's shape and dtype (``c + 0 * v`` would be NaN where v is ±inf)."""
        return np.full_like(v, c) if isinstance(v, np.ndarray) else v.dtype.type(c)


class _Scalar(_Numpy):
    """numpy float scalars, one element at a time: the batch-1 fast path (same code, no arrays)."""

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        return a if cond else b

    @staticmethod
    def clamp(y: Any, lo: Any, hi: Any) -> Any:
        return lo if y < lo else (hi if y > hi else y)

    @staticmethod
    def any(mask: Any) -> bool:
        return bool(mask)

    @staticmethod
    def min(a: Any) -> Any:
        return a

    max = min

    @staticmethod
    def first_index(mask: Any) -> tuple[int, ...]:
        return ()

    @staticmethod
    def cast(v: Any, dtype: Any) -> Any:
        return np.dtype(dtype).type(v)


class _Float:
    """Python floats, one element: the batch-1 fast path (:func:`_float_element`)."""

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b

    @staticmethod
    def quietly(f: Callable, *args: Any) -> float:
        try:
            return f(*args)
        except ZeroDivisionError:  # numpy's ±inf would do; NaN makes the caller defer
            return math.nan

    @staticmethod
    def with_gradient_of(value: float, smooth: Any) -> float:
        return value


class _Torch:
    def __init__(self) -> None:
        import torch

        self.torch = torch
        self.where = torch.where
        self.log = torch.log
        self.abs = torch.abs
        self.nextafter = torch.nextafter

    def clamp(self, y: Any, lo: Any, hi: Any) -> Any:
        # torch.clamp passes the gradient through at y == lo (maximum/minimum would halve it)
        return self.torch.clamp(y, min=lo, max=hi)

    def any(self, mask: Any) -> bool:
        return bool(mask.any())

    def min(self, a: Any) -> Any:
        return a.min()

    def max(self, a: Any) -> Any:
        return a.max()

    def first_index(self, mask: Any) -> tuple[int, ...]:
        return tuple(int(i) for i in self.torch.nonzero(mask)[0])

    def cast(self, v: Any, dtype: Any) -> Any:
        return v.to(dtype)

    @staticmethod
    def quietly(f: Callable, *args: Any) -> Any:
        return f(*args)  # torch never warns on inf/NaN

    def full_like(self, v: Any, c: Any) -> Any:
        return self.torch.full_like(v, c)

    @staticmethod
    def scalar_like(v: Any, c: float) -> Any:
        return c  # torch treats Python scalars as weakly typed

    def dtype_of(self, v: Any) -> Any:
        return v.dtype

    def as_tensor(self, v: Any, like: Any) -> Any:
        torch = self.torch
        if isinstance(v, torch.Tensor):
            return v if v.is_floating_point() else v.to(torch.get_default_dtype())
        dtype = like.dtype if isinstance(like, torch.Tensor) and like.is_floating_point() else torch.float64
        return torch.as_tensor(np.asarray(v, dtype=np.float64), dtype=dtype, device=getattr(like, "device", None))

    def with_gradient_of(self, value: Any, smooth: Any) -> Any:
        """``value`` exactly, with the gradient of ``smooth()`` (equal in exact arithmetic).

        The monotone σ_hyp form has a 0 * inf gradient at t = 0; the rational form's is p / r there.
        ``s - s.detach()`` is exactly 0 for finite s, so the forward value is untouched.
        """
        if not self.torch.is_grad_enabled() or not value.requires_grad:
            return value
        s = smooth()
        return value.detach() + (s - s.detach())


_NUMPY, _SCALAR, _FLOAT = _Numpy(), _Scalar(), _Float()
_TORCH: _Torch | None = None


def _torch_backend() -> _Torch:
    global _TORCH
    if _TORCH is None:
        _TORCH = _Torch()
    return _TORCH


# --------------------------------------------------------------------------------------------
# Validation (raises RescaleError naming how many elements and the first offending index)
# --------------------------------------------------------------------------------------------
def _row_error(what: str, mask: Any, be: Any) -> RescaleError:
    count = int(mask.sum())
    return RescaleError(f"{what} in {count} element(s); first at index {be.first_index(mask)}")


def _interval_width_min(lo: Any, hi: Any, be: Any, name: str) -> Any:
    """Check low <= high with a finite width everywhere; return the smallest width.

    min/max propagate NaN, so two reductions over hi - lo catch NaN, inf and inverted rows."""
    w = hi - lo
    w_min, w_max = be.min(w), be.max(w)
    if not (w_min >= 0 and w_max < _INF):
        bad = ~((lo <= hi) & (hi - lo < _INF))
        raise _row_error(f"{name}: interval not finite with low <= high", bad, be)
    return w_min


def _check_anchor(lo: Any, a0: Any, hi: Any, method: str, be: Any, has_degenerate: bool) -> None:
    if method == "hyp":
        ok = be.min(a0 - lo) > 0 and be.min(hi - a0) > 0
        if ok or has_degenerate:
            bad = ~(((lo < a0) & (a0 < hi)) | ((lo == hi) & (a0 == lo)))
            ok = not be.any(bad)
        what = "anchor not strictly inside (low, high) as σ_hyp requires"
    else:
        ok = be.min(a0 - lo) >= 0 and be.min(hi - a0) >= 0
        what = "anchor outside [low, high]"
    if not ok:
        bad = ~((lo < a0) & (a0 < hi)) if method == "hyp" else ~((lo <= a0) & (a0 <= hi))
        bad = bad & ~((lo == hi) & (a0 == lo))
        raise _row_error(f"{what}; check the spec with `sdab check`, or opt into anchor_fallback='clip'", bad, be)


def _fallback_anchor(lo: Any, a0: Any, hi: Any, method: str, be: Any) -> tuple[Any, Any]:
    """The opt-in fallback: clamp a0 into [low, high]; σ_hyp rows whose clamped anchor is not
    strictly inside use σ_lin instead. Returns (anchor, use_lin mask or None)."""
    if be.any(a0 != a0):  # NaN cannot be clamped anywhere: a spec bug, not an infeasible anchor
        raise _row_error("anchor is NaN (anchor_fallback='clip' moves anchors, it cannot invent one)", a0 != a0, be)
    a = be.clamp(a0 + 0 * lo, lo, hi)
    if method != "hyp":
        return a, None
    use_lin = ((a <= lo) | (a >= hi)) & (lo < hi)
    # keep the σ_hyp arithmetic well-defined on the rows that go to σ_lin
    return be.where(use_lin, (lo + hi) / 2, a), use_lin


def _prepare_x(x: Any, xl: Any, x0: Any, xu: Any, invalid: str, be: Any) -> Any:
    if invalid == "raise":
        if np.ndim(xl) == 0 and be.min(x) >= xl and be.max(x) <= xu:  # NaN fails both
            return x
        ok = (x >= xl) & (x <= xu)
        if not be.any(~ok):
            return x
        raise _row_error(
            f"value outside [{_fmt(xl)}, {_fmt(xu)}] or not finite "
            "(pass invalid='clip' for the documented safe mapping)",
            ~ok,
            be,
        )
    if invalid == "clip":
        x = be.where(x != x, x0, x)  # NaN -> anchor
        return be.clamp(x, xl, xu)
    raise RescaleError(f"invalid must be 'raise' or 'clip', not {invalid!r}")


# the common output dtypes, passed on as given (compared by identity: a dtype may be unhashable)
_FLOAT_DTYPES = (np.float32, np.dtype(np.float32), np.float64, np.dtype(np.float64), np.float16, np.dtype(np.float16))


def _output_dtype(dtype: Any, x: Any) -> Any:
    """``dtype`` as the backend of ``x`` names it, or one line: a float dtype is required (an integer
    one would round the mapped action outside [low, high]); numpy and torch names are both accepted."""
    torch_input, given = type(x).__module__.startswith("torch"), dtype
    try:
        if type(dtype).__module__.startswith("torch"):  # a torch.dtype
            floating = dtype.is_floating_point
            dtype = dtype if torch_input else np.dtype(str(dtype).replace("torch.", ""))
        else:
            dtype = np.dtype(dtype)
            floating = dtype.kind == "f" and dtype.itemsize <= 8
            if torch_input and floating:
                import torch

                dtype = torch.from_numpy(np.empty(0, dtype)).dtype
    except (TypeError, ValueError, AttributeError):
        floating = False
    if not floating:
        raise RescaleError(f"dtype={_dtype_name_or_repr(given)}: a float dtype is needed (float16, float32 or float64)")
    return dtype


def _dtype_name_or_repr(dtype: Any) -> str:
    try:
        return _dtype_name(dtype)
    except Exception:  # an object whose str() raises: one line still
        return type(dtype).__name__


def _dtype_name(dtype: Any) -> str:
    try:
        return np.dtype(dtype).name
    except TypeError:
        return str(dtype).replace("torch.", "")


def _fmt(v: Any) -> str:
    try:
        return f"{float(v):g}"
    except (TypeError, ValueError):
        return "low, high"


def _inward_bounds(lo: Any, hi: Any, dtype: Any, be: Any) -> tuple[Any, Any]:
    """[lo, hi] shrunk to the nearest values representable in ``dtype`` (so a cast cannot leave it).

    An end beyond ``dtype``'s range rounds to ±inf: stepped inward it is the largest finite value,
    or, where the whole interval lies beyond the range, the ends cross and the interval is refused.
    The directions are ``full_like`` ±inf: ``x + 0 * v - inf`` was NaN where v = ±inf, and
    nextafter towards NaN is NaN, which slipped past the emptiness test (rescale returned inf/NaN
    for [1e39, 1e40] in float32)."""
    lo_c, hi_c = be.cast(lo, dtype), be.cast(hi, dtype)
    src = be.dtype_of(lo)
    lo_c = be.where(be.cast(lo_c, src) < lo, be.nextafter(lo_c, be.full_like(lo_c, _INF)), lo_c)
    hi_c = be.where(be.cast(hi_c, src) > hi, be.nextafter(hi_c, be.full_like(hi_c, -_INF)), hi_c)
    empty = lo_c > hi_c
    if be.any(empty):
        raise _row_error(f"interval contains no {_dtype_name(dtype)} value (narrower than one ulp)", empty, be)
    return lo_c, hi_c


def inward_to_dtype(low: Any, high: Any, dtype: Any) -> tuple[np.ndarray, np.ndarray]:
    """[low, high] shrunk to the nearest values of ``dtype`` inside it: every action of that dtype
    the rescaler can return lies between the two (float64 arrays of those values).

    :raises RescaleError: where the interval holds no value of ``dtype``.

    >>> inward_to_dtype([-2.0000005], [1 / 3], "float32")
    (array([-2.00000048]), array([0.33333331]))
    """
    lo, hi = np.asarray(low, np.float64), np.asarray(high, np.float64)
    lo_c, hi_c = _inward_bounds(lo, hi, np.dtype(dtype), _NUMPY)
    return lo_c.astype(np.float64), hi_c.astype(np.float64)


# --------------------------------------------------------------------------------------------
# The one core: σ(v; ρ) for ρ = (in_lo, in_0, in_hi, out_lo, out_0, out_hi).
# rescale and inverse both call it; inverse only swaps the in- and out- parameters (Lemma 2).
# --------------------------------------------------------------------------------------------
def _sigma(method: str, v: Any, il: Any, i0: Any, iu: Any, ol: Any, o0: Any, ou: Any, be: Any) -> Any:
    if method == "lin":
        return lin_formula(v, il, iu, ol, ou)
    if method == "pwl":
        upper = _upper_branch(v, i0, iu, be)
        return pwl_branch(v, i0, o0, be.where(upper, iu, il), be.where(upper, ou, ol))
    if method == "hyp":
        value = be.quietly(hyp_formula, v, il, i0, iu, ol, o0, ou)
        return be.with_gradient_of(value, lambda: hyp_formula_rational(v, il, i0, iu, ol, o0, ou))
    raise RescaleError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")


def _upper_branch(v: Any, i0: Any, iu: Any, be: Any) -> Any:
    """x >= x_0 takes the upper piece -- unless that piece has zero length (the inverse of σ_pwl
    whose anchor sits on the upper end), where its slope would be inf and inf * 0 = NaN."""
    if isinstance(i0, float) and isinstance(iu, float) or np.ndim(i0) == 0 and np.ndim(iu) == 0:  # scalars
        return v >= i0 if iu > i0 else v > i0
    return (v > i0) | ((v == i0) & (iu > i0))


def _sigma_slope(method: str, v: Any, il: Any, i0: Any, iu: Any, ol: Any, o0: Any, ou: Any, be: Any) -> Any:
    if method == "lin":
        return (ou - ol) / (iu - il) + 0 * v
    if method == "pwl":
        upper = _upper_branch(v, i0, iu, be)
        return (be.where(upper, ou, ol) - o0) / (be.where(upper, iu, il) - i0)
    return hyp_slope(v, il, i0, iu, ol, o0, ou)


def _standin(degenerate: Any, lo: Any, a0: Any, hi: Any, be: Any) -> tuple[Any, Any, Any]:
    """Degenerate rows (low == high) get the stand-in interval (-1, 0, 1): it keeps the unselected
    arithmetic finite (no 0/0, so no NaN gradients through ``where``); their output is set apart."""
    return (
        be.where(degenerate, 0 * lo - 1, lo),
        be.where(degenerate, 0 * a0, a0),
        be.where(degenerate, 0 * hi + 1, hi),
    )


def _clamp(y: Any, lo: Any, hi: Any, dtype: Any, be: Any) -> Any:
    if dtype is None:
        return be.clamp(y, lo, hi)
    lo_c, hi_c = _inward_bounds(lo, hi, dtype, be)
    return be.clamp(be.cast(y, dtype), lo_c, hi_c)


def _map_block(
    be: Any,
    forward: bool,
    method: str,
    v: Any,
    lo: Any,
    hi: Any,
    a0: Any,
    alo: Any,
    ahi: Any,
    x_anchor: float,
    x_low: float,
    x_high: float,
    invalid: str,
    anchor_fallback: str | None,
    dtype: Any,
) -> Any:
    """σ or σ⁻¹ on one block of already-broadcast values with backend ``be``."""
    x_low, x_anchor, x_high = (be.scalar_like(v, c) for c in (x_low, x_anchor, x_high))
    if method == "clip":
        return _clip_block(be, forward, v, lo, hi, alo, ahi, x_low, x_high, invalid, dtype)
    w_min = _interval_width_min(lo, hi, be, "bounds")
    has_degenerate = not (w_min > 0)
    if method == "hyp" and be.max(hi - lo) > HYP_MAX_WIDTH:
        raise RescaleError(f"σ_hyp supports interval widths up to {HYP_MAX_WIDTH:g}; use lin or pwl")
    if a0 is None and method in ANCHORED:
        raise RescaleError(f"method {method!r} needs an anchor a0 (the spec's anchor per action dim)")
    if method not in ANCHORED:
        a0 = (lo + hi) / 2  # σ_lin has no anchor; this is only the pre-image of NaN under invalid='clip'
    use_lin = None
    if method in ANCHORED:
        if anchor_fallback is None:
            _check_anchor(lo, a0, hi, method, be, has_degenerate)
        elif anchor_fallback == "clip":
            a0, use_lin = _fallback_anchor(lo, a0, hi, method, be)
        else:
            raise RescaleError(f"anchor_fallback must be None or 'clip', not {anchor_fallback!r}")
    degenerate = lo == hi if has_degenerate else None
    lo_s, a0_s, hi_s = _standin(degenerate, lo, a0, hi, be) if has_degenerate else (lo, a0, hi)
    if forward:
        v = _prepare_x(v, x_low, x_anchor, x_high, invalid, be)
        y = _sigma(method, v, x_low, x_anchor, x_high, lo_s, a0_s, hi_s, be)
        if use_lin is not None and be.any(use_lin):
            y = be.where(use_lin, lin_formula(v, x_low, x_high, lo_s, hi_s), y)
        if has_degenerate:
            y = be.where(degenerate, lo, y)
        return _clamp(y, lo, hi, dtype, be)
    # inverse: the same σ with in/out parameters swapped (Lemma 2); degenerate -> x_anchor
    v = _prepare_x(v, lo, a0, hi, invalid, be)
    v_s = be.where(degenerate, 0 * v, v) if has_degenerate else v
    x = _sigma(method, v_s, lo_s, a0_s, hi_s, x_low, x_anchor, x_high, be)
    if use_lin is not None and be.any(use_lin):
        x = be.where(use_lin, lin_formula(v_s, lo_s, hi_s, x_low, x_high), x)
    if has_degenerate:
        x_mid = x_anchor if method in ANCHORED else (x_low + x_high) / 2
        x = be.where(degenerate, be.full_like(x, x_mid), x)
    return _clamp(x, be.full_like(x, x_low), be.full_like(x, x_high), dtype, be)


def _clip_block(be, forward, v, lo, hi, alo, ahi, x_low, x_high, invalid, dtype):
    """The clipping baseline: linear onto the static action range, then clip to [low, high].

    Not a bijection: every x whose static image falls outside [low, high] maps to an end, so the
    inverse returns the static pre-image (one of many in the clipped regions).
    """
    if alo is None or ahi is None:
        raise RescaleError("method 'clip' needs action_low and action_high (the static action space)")
    _interval_width_min(lo, hi, be, "bounds")
    _interval_width_min(alo, ahi, be, "action space")
    if forward:
        v = _prepare_x(v, x_low, (x_low + x_high) / 2, x_high, invalid, be)
        return _clamp(lin_formula(v, x_low, x_high, alo, ahi), lo, hi, dtype, be)
    v = _prepare_x(v, lo, (lo + hi) / 2, hi, invalid, be)
    x = lin_formula(v, alo, ahi, x_low, x_high)
    return _clamp(x, be.full_like(x, x_low), be.full_like(x, x_high), dtype, be)


# --------------------------------------------------------------------------------------------
# Dispatch: torch tensors as one block; numpy by size (scalar loop, one block, or cache-sized chunks)
# --------------------------------------------------------------------------------------------
_SMALL = 4  # up to this many elements: numpy scalars, no array overhead
_CHUNK = 1 << 14  # elements per chunk for large arrays: the temporaries stay in cache
_FLOAT_KINDS = "f"


def _map(
    forward: bool,
    v: Any,
    low: Any,
    high: Any,
    method: str,
    anchor: Any,
    x_anchor: float,
    x_low: float,
    x_high: float,
    invalid: str,
    anchor_fallback: str | None,
    dtype: Any,
    action_low: Any,
    action_high: Any,
) -> Any:
    if not (x_low < x_anchor < x_high):
        raise RescaleError(f"need x_low < x_anchor < x_high, got {x_low}, {x_anchor}, {x_high}")
    if method not in METHODS:
        raise RescaleError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    values = [v, low, high, anchor, action_low, action_high]
    if not forward and type(v) in _SMALL_TYPES:  # rescale() tried this entry itself
        y = _map_small(forward, method, values, x_anchor, x_low, x_high, invalid, anchor_fallback, dtype)
        if y is not None:
            return y
    if _is_torch(*values):
        return _map_torch(forward, method, values, (x_anchor, x_low, x_high, invalid, anchor_fallback, dtype))
    arrays = [None if a is None else _as_float_array(a) for a in values]
    rt = _result_dtype(arrays)
    if method == "hyp" and rt.itemsize < 8:  # α β would overflow float32: compute in float64
        dtype, rt = (dtype if dtype is not None else rt), np.dtype(np.float64)
    opts = (x_anchor, x_low, x_high, invalid, anchor_fallback, dtype)
    shape = _common_shape(arrays)
    size = math.prod(shape)
    try:
        if size <= _SMALL:
            return _map_scalars(forward, method, arrays, shape, rt, opts)
        arrays = [a if a is None or a.dtype == rt else a.astype(rt) for a in arrays]
        fast = forward and invalid == "raise" and anchor_fallback is None and method != "clip"
        if fast and _COMPILED_ON:
            y = _compiled_forward(method, *arrays[:4], shape, rt, x_anchor, x_low, x_high, dtype)
            if y is not None:
                return y
        if size >= 4 * _CHUNK and len(shape) >= 1:
            return _map_chunks(forward, method, arrays, shape, rt, opts, fast)
        if fast:
            out = np.empty(shape, dtype=rt if dtype is None else dtype)
            if method == "hyp":  # σ_hyp divides by t = 0 at the anchor: IEEE ±inf, by design
                with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                    y = _fast_forward(method, *arrays[:4], rt, x_anchor, x_low, x_high, dtype, out)
            else:
                y = _fast_forward(method, *arrays[:4], rt, x_anchor, x_low, x_high, dtype, out)
            if y is not None:
                return y
    except RescaleError:
        pass  # re-run as one block below, so the message names the element in the full array
    be, blocks = _broadcast_all([None if a is None else a.astype(rt, copy=False) for a in arrays])
    return np.asarray(_map_block(be, forward, method, *blocks, *opts))


_SMALL_TYPES = frozenset({np.ndarray, float, int, np.float64})
_F64, _F32 = np.dtype(np.float64), np.dtype(np.float32)  # numpy's canonical instances


def _map_small(
    forward: bool,
    method: str,
    values: list,
    x_anchor: float,
    x_low: float,
    x_high: float,
    invalid: str,
    anchor_fallback: str | None,
    dtype: Any,
) -> np.ndarray | None:
    """The batch-1 entry: up to ``_SMALL`` elements of numpy float arrays of one shape (or Python
    floats), computed in float64 by :func:`_float_element`. None where that does not apply or an
    element is declined: the general code then decides. Skips the general dispatch, which costs
    several times the arithmetic at this size."""
    shape, wide, cols = None, False, []
    for a in values:
        if a is None:
            cols.append(None)
        elif type(a) is np.ndarray:
            d = a.dtype
            if d is _F64:
                wide = True
            elif d is not _F32:
                return None
            if shape is None:
                shape = a.shape
                if a.size > _SMALL:
                    return None
            elif a.shape != shape:
                return None
            cols.append(a.item() if a.size == 1 else a.reshape(-1).tolist())  # all one shape: one size
        elif type(a) in _SMALL_TYPES:
            wide = True  # a Python float is float64, as np.asarray makes it
            cols.append(float(a))
        else:
            return None
    if not wide:
        return None  # all float32: computed in float32 by the general code
    plan = _SCALAR_PLANS.get((_F64, dtype)) or _scalar_plan(_F64, dtype)
    if plan[1] is False:
        return None
    opts = (x_anchor, x_low, x_high, invalid, anchor_fallback, plan[1])
    if shape is None or shape == (1,):  # one element: cols holds it
        y = _float_element(forward, method, *cols, *opts)
        return None if y is None else np.array([y] if shape else y, dtype=plan[0])
    if math.prod(shape) == 1:
        y = _float_element(forward, method, *cols, *opts)
        return None if y is None else np.array(y, dtype=plan[0]).reshape(shape)
    ys = []
    for i in range(math.prod(shape)):
        y = _float_element(forward, method, *[c[i] if type(c) is list else c for c in cols], *opts)
        if y is None:
            return None
        ys.append(y)
    return np.array(ys, dtype=plan[0]).reshape(shape)


_FAST_METHODS = frozenset({"lin", "pwl", "hyp"})


def _block_entry(
    method: str, x: np.ndarray, lo: Any, hi: Any, a0: Any, x_anchor: float, x_low: float, x_high: float, dtype: Any
) -> np.ndarray | None:
    """The vectorized-env entry: float64 arrays of one shape (the anchor may be a Python float),
    up to the chunk size, straight to :func:`_fast_forward`; None sends the call the general way."""
    rt = x.dtype
    if not (
        rt is _F64
        and type(lo) is np.ndarray
        and type(hi) is np.ndarray
        and lo.dtype is rt
        and hi.dtype is rt
        and lo.shape == x.shape == hi.shape
        and _SMALL < x.size < 4 * _CHUNK
    ):
        return None
    if type(a0) is float:
        a0 = np.asarray(a0)  # what the general code makes of it
    elif a0 is not None and not (type(a0) is np.ndarray and a0.dtype is rt and a0.shape == x.shape):
        return None
    if _COMPILED_ON:
        y = _compiled_forward(method, x, lo, hi, a0, x.shape, rt, x_anchor, x_low, x_high, dtype)
        if y is not None:
            return y
    out = np.empty(x.shape, dtype=rt if dtype is None else dtype)
    if method != "hyp":
        return _fast_forward(method, x, lo, hi, a0, rt, x_anchor, x_low, x_high, dtype, out)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # σ_hyp: IEEE ±inf at t = 0
        return _fast_forward(method, x, lo, hi, a0, rt, x_anchor, x_low, x_high, dtype, out)


def _map_torch(forward: bool, method: str, values: list, opts: tuple) -> Any:
    """Tensors: CPU tensors that need no gradient go through the numpy code (zero-copy views, the
    same conversions as the torch block, so the same values); anything else is one torch block."""
    be = _torch_backend()
    torch = be.torch
    first = be.as_tensor(values[0], None)
    if first.device.type == "cpu" and opts[-1] is None:
        tensors = [first] + [None if a is None else be.as_tensor(a, first) for a in values[1:]]
        present = [t for t in tensors if t is not None]
        needs_grad = torch.is_grad_enabled() and any(t.requires_grad for t in present)
        # one dtype: torch promotes per operation, numpy once for the whole expression
        if not needs_grad and all(t.device.type == "cpu" and t.dtype == first.dtype for t in present):
            arrays = [None if t is None else t.detach().resolve_neg().resolve_conj().numpy() for t in tensors]
            y = _map(
                forward,
                arrays[0],
                *arrays[1:3],
                method,
                arrays[3],
                opts[0],
                opts[1],
                opts[2],
                opts[3],
                opts[4],
                None,
                *arrays[4:],
            )
            return torch.from_numpy(np.asarray(y))
    be, blocks = _broadcast_all(values)
    x_anchor, x_low, x_high, invalid, anchor_fallback, dtype = opts
    if method == "hyp" and blocks[0].dtype.itemsize < 8:  # α β would overflow float32
        dtype = dtype if dtype is not None else blocks[0].dtype
        blocks = [None if b is None else b.double() for b in blocks]
    return _map_block(be, forward, method, *blocks, x_anchor, x_low, x_high, invalid, anchor_fallback, dtype)


# --------------------------------------------------------------------------------------------
# The fast block: the common case (forward, every row valid) in a few passes
# --------------------------------------------------------------------------------------------
class _NumpyQuiet(_Numpy):
    """numpy inside one ``np.errstate`` that the caller holds (entering one costs about as much as
    a ufunc call on a thousand elements)."""

    @staticmethod
    def quietly(f: Callable, *args: Any) -> Any:
        return f(*args)

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        """np.where; between two scalars of one dtype as a table look-up, which picks the same bits
        (np.where branches per element: ~8x slower on conditions of random sign, σ_pwl's case)."""
        if type(a) is type(b) and isinstance(a, np.floating) and type(cond) is np.ndarray and cond.dtype == bool:
            return np.array([b, a]).take(cond.view(np.uint8))
        return np.where(cond, a, b)


_QUIET = _NumpyQuiet()
_MIN, _MAX = np.minimum.reduce, np.maximum.reduce


def _fast_forward(
    method: str,
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    a0: np.ndarray | None,
    rt: np.dtype,
    x_anchor: float,
    x_low: float,
    x_high: float,
    dtype: Any,
    out: np.ndarray,
) -> np.ndarray | None:
    """σ(x) into ``out`` when every row is valid and non-degenerate; None (``out`` untouched)
    where :func:`_map_block` must decide -- it raises, or maps degenerate rows.

    The same core (``_sigma``) on the same values as :func:`_map_block`, so the same result; only
    the checks are cheaper: each is one reduction (min/max, which propagate NaN) instead of masks,
    and the clamp is one pass or two. Call inside ``np.errstate`` (σ_hyp divides by t = 0).
    """
    w = hi - lo
    # the limit compared as a Python float: numpy would round 1e150 to float32's inf first; for σ_hyp
    # w > 0 follows from low < anchor < high (a float difference has the exact sign)
    if not (
        (method == "hyp" or _MIN(w, axis=None) > 0)
        and float(_MAX(w, axis=None)) <= (HYP_MAX_WIDTH if method == "hyp" else _FINITE)
    ):
        return None
    if method != "lin":
        if a0 is None:
            return None
        below, above = _MIN(a0 - lo, axis=None), _MIN(hi - a0, axis=None)
        if not (below > 0 and above > 0 if method == "hyp" else below >= 0 and above >= 0):
            return None
    xl, x0, xu = rt.type(x_low), rt.type(x_anchor), rt.type(x_high)
    if not (_MIN(x, axis=None) >= xl and _MAX(x, axis=None) <= xu):  # NaN fails both
        return None
    y = _sigma(method, x, xl, x0, xu, lo, a0, hi, _QUIET)
    if dtype is not None and np.dtype(dtype) != rt:
        out[...] = _clamp(y, lo, hi, dtype, _NUMPY)
        return out
    if method != "lin":  # σ_lin needs no lower clamp: lo + (width · ratio >= 0) rounds to >= lo
        np.maximum(y, lo, out=y)
    return np.minimum(y, hi, out=out)


_FINITE = float(np.finfo(np.float64).max)


# --------------------------------------------------------------------------------------------
# The compiled block (numba, sdab_verify/_rescale_kernels.py): the fast block in one pass
# --------------------------------------------------------------------------------------------
#: False: numpy only (``use_compiled(False)``, or SDAB_RESCALE_NUMBA=0 in the environment)
_COMPILED_ON = os.environ.get("SDAB_RESCALE_NUMBA", "1") != "0"
#: the kernels by the formula functions they compile (an edited or patched formula gets its own
#: build, so what runs is always the current formula); {} where numba is missing or failed
_KERNELS: dict[tuple, dict] = {}
_COMPILED_WHY = ""  # why the compiled kernels last failed, if they did


def use_compiled(enabled: bool | None = None) -> bool:
    """Whether :func:`rescale` runs blocks of more than 4 elements through compiled (numba) kernels.

    The kernels compile the same formula functions, check and clamp per element as the numpy
    block does, and give the same bits (tests/test_rescale_kernels.py); anything they do not
    cover runs the numpy code. Without numba, or if it fails, everything runs the numpy code.

    :param enabled: False to use the numpy code only, True to use the kernels again; None asks.
    :return: whether the kernels are enabled (before this call changed it).

    >>> previous = use_compiled(False)
    >>> use_compiled(), use_compiled(previous) is False
    (False, True)
    """
    global _COMPILED_ON
    before = _COMPILED_ON
    if enabled is not None:
        _COMPILED_ON = bool(enabled)
    return before


def _kernels(formulas: tuple) -> dict:
    """The kernels compiling ``formulas``, by (method, cast); numba is imported here, on the first
    block above batch 4, not with the package."""
    global _COMPILED_WHY
    kernels = _KERNELS.get(formulas)
    if kernels is None:
        try:
            from sdab_verify import _rescale_kernels

            kernels = _rescale_kernels.build(*formulas, HYP_MAX_WIDTH)
        except Exception as err:  # noqa: BLE001 -- no numba, or a broken one: the numpy code
            kernels, _COMPILED_WHY = {}, f"numba unavailable: {type(err).__name__}: {err}"
        _KERNELS[formulas] = kernels
    return kernels


def _compiled_forward(
    method: str,
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    a0: np.ndarray | None,
    shape: tuple,
    rt: np.dtype,
    x_anchor: float,
    x_low: float,
    x_high: float,
    dtype: Any,
) -> np.ndarray | None:
    """:func:`_fast_forward` as one compiled pass: σ(x) when the kernel covers every element;
    None -- the numpy code then decides -- for an element it does not cover (the checks of
    ``_fast_forward``, and a NaN result) and for layouts and dtypes it does not take.

    Taken: float64 or float32 blocks (σ_hyp: float64), output in the block's dtype or float32,
    x C-contiguous in the full shape, low/high/anchor each C-contiguous in the full shape or of
    size 1 (anything else may meet numpy's clip in another loop order, which can pick the other
    zero on ties)."""
    global _COMPILED_WHY
    cast = dtype is not None and np.dtype(dtype) != rt
    if not (
        (rt is _F64 or rt is _F32 and method != "hyp")
        and (not cast or rt is _F64 and np.dtype(dtype) == _F32)
        and x.shape == shape
        and x.flags.c_contiguous
    ):
        return None
    formulas = (lin_formula, pwl_branch, hyp_formula)
    kernel = (_KERNELS.get(formulas) or _kernels(formulas)).get((method, cast))
    if kernel is None:
        return None
    flat = len(shape) == 1
    bounds = [lo, hi, a0 if a0 is not None else lo]
    for i, b in enumerate(bounds):
        if b.size == 1 and b.dtype == rt:
            bounds[i] = b.reshape(1)  # one value for every element (a view)
        elif b.shape != shape or not b.flags.c_contiguous or b.dtype != rt:
            return None
        elif not flat:
            bounds[i] = b.reshape(-1)
    out = np.empty(shape, dtype=_F32 if cast else rt)
    try:
        covered = kernel(
            x if flat else x.reshape(-1),
            *bounds,
            float(x_low),
            float(x_anchor),
            float(x_high),
            out if flat else out.reshape(-1),
        )
    except Exception as err:  # noqa: BLE001 -- numba failed to compile or run: the numpy code from now on
        _KERNELS[formulas], _COMPILED_WHY = {}, f"numba kernel failed: {type(err).__name__}: {err}"
        return None
    return out if covered else None


def _broadcast_all(values: list) -> tuple[Any, list]:
    """Broadcast the present values (None stays None); the first one is copied (numpy) so the
    block may clamp it in place."""
    if _is_torch(*values):
        be = _torch_backend()
        first = be.as_tensor(values[0], None)
        tensors = [first] + [None if a is None else be.as_tensor(a, first) for a in values[1:]]
        shaped = iter(be.torch.broadcast_tensors(*(t for t in tensors if t is not None)))
        return be, [None if t is None else next(shaped) for t in tensors]
    arrays = [None if a is None else _as_float_array(a) for a in values]
    shape = np.broadcast_shapes(*(a.shape for a in arrays if a is not None))
    blocks = [None if a is None else np.broadcast_to(a, shape) for a in arrays]
    blocks[0] = np.array(blocks[0])
    return _NUMPY, blocks


def _common_shape(arrays: list) -> tuple[int, ...]:
    """np.broadcast_shapes, with a shortcut for the common case (every array size 1 or one shape)."""
    shape = ()
    for a in arrays:
        if a is not None and a.shape != shape:
            if a.size == 1 and len(a.shape) <= len(shape):
                continue
            if math.prod(shape) == 1 and len(shape) <= len(a.shape):
                shape = a.shape
                continue
            return np.broadcast_shapes(*(b.shape for b in arrays if b is not None))
    return shape


_RESULT_TYPES: dict[tuple, np.dtype] = {}


def _result_dtype(arrays: list) -> np.dtype:
    """np.result_type of the arrays' dtypes (cached: it is a large share of a batch-1 call)."""
    key = tuple(None if a is None else a.dtype for a in arrays)
    rt = _RESULT_TYPES.get(key)
    if rt is None:
        rt = _RESULT_TYPES[key] = np.result_type(*(d for d in key if d is not None))
    return rt


def _as_float_array(a: Any) -> np.ndarray:
    if type(a) is np.ndarray and a.dtype.kind in _FLOAT_KINDS:
        return a
    arr = np.asarray(a)
    return arr if arr.dtype.kind in _FLOAT_KINDS else arr.astype(np.float64)


def _map_scalars(forward: bool, method: str, arrays: list, shape: tuple, rt: np.dtype, opts: tuple) -> np.ndarray:
    """Up to ``_SMALL`` elements one at a time, computed in ``rt``: float64 ones on Python floats
    (:func:`_float_element`), anything it declines on numpy scalars through the general block code."""
    out_dtype, cast = _scalar_plan(rt, opts[-1])
    n = math.prod(shape)
    if cast is not False:
        if n == 1:
            y = _float_element(forward, method, *[None if a is None else a.item() for a in arrays], *opts[:-1], cast)
            if y is not None:
                return np.array(y, dtype=out_dtype).reshape(shape)
        cols = [None if a is None else _python_floats(a, shape, n) for a in arrays]
        ys = [
            _float_element(forward, method, *(None if c is None else c[i] for c in cols), *opts[:-1], cast)
            for i in range(n)
        ]
        if None not in ys:
            return np.array(ys, dtype=out_dtype).reshape(shape)
    else:
        ys = [None] * n
    out = np.empty(shape, dtype=out_dtype)
    out_flat = out.reshape(-1)
    for i, y in enumerate(ys):
        out_flat[i] = y if y is not None else _general_element(forward, method, arrays, shape, i, rt, opts)
    return out


_SCALAR_PLANS: dict[tuple, tuple] = {}


def _scalar_plan(rt: np.dtype, dtype: Any) -> tuple[np.dtype, Any]:
    """(output dtype, what _float_element rounds to: None = float64, a dtype, or False = no fast path)."""
    key = (rt, dtype)
    plan = _SCALAR_PLANS.get(key)
    if plan is None:
        out = np.dtype(dtype) if dtype is not None else rt
        fast = rt == np.float64 and out.kind == "f"
        plan = _SCALAR_PLANS[key] = (out, (None if out == np.float64 else out) if fast else False)
    return plan


def _python_floats(a: np.ndarray, shape: tuple, n: int) -> list[float]:
    if a.size == 1:
        return [a.item()] * n
    return (a if a.shape == shape else np.broadcast_to(a, shape)).reshape(-1).tolist()


def _general_element(forward: bool, method: str, arrays: list, shape: tuple, i: int, rt: np.dtype, opts: tuple) -> Any:
    index = np.unravel_index(i, shape) if shape else ()
    vals = [None if a is None else rt.type(np.broadcast_to(a, shape)[index]) for a in arrays]
    return _map_block(_SCALAR, forward, method, *vals, *opts)


def _float_element(
    forward: bool,
    method: str,
    v: float,
    lo: float,
    hi: float,
    a0: float | None,
    alo: float | None,
    ahi: float | None,
    x_anchor: float,
    x_low: float,
    x_high: float,
    invalid: str,
    anchor_fallback: str | None,
    cast: np.dtype | None,
) -> float | None:
    """The batch-1 fast path: σ or σ⁻¹ of one float64 element with Python floats, the result
    rounded to ``cast`` (a numpy float dtype; None: stay float64).

    The same core (``_sigma``), the same IEEE operations in the same order, so the result equals the
    block code's (tests/test_rescale.py checks it on adversarial input). It handles only the common case and
    returns None -- the general code then decides, raises or maps -- for everything else: degenerate
    or invalid intervals, infeasible or non-finite anchors, x exactly at σ_hyp's anchor, a formula
    that divides by zero or yields NaN, an interval with no value of ``cast``.
    """
    if not (lo < hi and hi - lo < _INF):
        return None
    use_lin = False
    if method == "clip":
        if alo is None or ahi is None or not (alo <= ahi and ahi - alo < _INF):
            return None
        in_lo, in_0, in_hi = (x_low, (x_low + x_high) / 2, x_high) if forward else (lo, (lo + hi) / 2, hi)
    else:
        if method in ANCHORED:
            if a0 is None or a0 != a0:
                return None
            # _feasible(lo, hi, a0, method), written out for lo < hi (this is every step of an env)
            if anchor_fallback == "clip":
                a0 = lo if a0 < lo else (hi if a0 > hi else a0)
                if method == "hyp" and not lo < a0 < hi:  # hyp with the anchor moved onto an end
                    use_lin, a0 = True, (lo + hi) / 2
            elif anchor_fallback is not None or not (lo < a0 < hi if method == "hyp" else lo <= a0 <= hi):
                return None
            if method == "hyp" and hi - lo > HYP_MAX_WIDTH:
                return None
        else:
            a0 = (lo + hi) / 2
        in_lo, in_0, in_hi = (x_low, x_anchor, x_high) if forward else (lo, a0, hi)
    if not (in_lo <= v <= in_hi):  # NaN fails too
        if invalid != "clip":
            return None
        v = in_0 if v != v else (in_lo if v < in_lo else in_hi)
    if method == "clip":
        y = lin_formula(v, x_low, x_high, alo, ahi) if forward else lin_formula(v, alo, ahi, x_low, x_high)
    else:
        params = (x_low, x_anchor, x_high, lo, a0, hi) if forward else (lo, a0, hi, x_low, x_anchor, x_high)
        y = _sigma("lin" if use_lin else method, v, *params, _FLOAT)
    if y != y:
        return None
    return _float_clamp(y, lo, hi, cast) if forward else _float_clamp(y, x_low, x_high, cast)


def _float_clamp(y: float, lo: float, hi: float, cast: np.dtype | None) -> float | None:
    """``_clamp`` for one float: into [lo, hi] shrunk inward to the grid of ``cast``; the caller
    rounds the result to ``cast``. Clamping y before rounding it gives the same value as after:
    the shrunk ends are values of ``cast``, and rounding is monotone and keeps them fixed."""
    if cast is not None:
        ends = _INWARD.get((lo, hi, cast), _MISSING)
        if ends is _MISSING:
            ends = _inward_ends(lo, hi, cast)
        if ends is None:
            return None
        lo, hi = ends
    return lo if y < lo else (hi if y > hi else y)


_MISSING = object()
#: (lo, hi, dtype) -> [lo, hi] shrunk to dtype's grid: bounds that take few values (piecewise
#: constant specs) are rounded once; bounded, so state-dependent bounds only cost the lookup
_INWARD: dict[tuple, tuple[float, float] | None] = {}
_INWARD_MAX = 4096


def _inward_ends(lo: float, hi: float, cast: np.dtype) -> tuple[float, float] | None:
    lo_c, hi_c = np.array((lo, hi), dtype=cast).tolist()  # one rounding each, in one call
    # compared as Python floats (numpy's NEP 50 would round the float64 side to ``cast`` first)
    if lo_c < lo:
        lo_c = float(np.nextafter(cast.type(lo_c), cast.type(_INF)))
    if hi_c > hi:
        hi_c = float(np.nextafter(cast.type(hi_c), cast.type(-_INF)))
    ends = (lo_c, hi_c) if lo_c <= hi_c else None
    if len(_INWARD) >= _INWARD_MAX:
        _INWARD.clear()
    _INWARD[(lo, hi, cast)] = ends
    return ends


def _map_chunks(
    forward: bool, method: str, arrays: list, shape: tuple, rt: np.dtype, opts: tuple, fast: bool
) -> np.ndarray:
    """Cache-sized chunks along the first axis, each by the fast block where it applies."""
    blocks = [None if a is None else np.broadcast_to(a, shape) for a in arrays]
    row = int(np.prod(shape[1:])) if len(shape) > 1 else 1
    step = max(1, _CHUNK // row)
    dtype = opts[-1]
    out = np.empty(shape, dtype=rt if dtype is None else dtype)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for start in range(0, shape[0], step):
            part = [None if b is None else b[start : start + step] for b in blocks]
            if fast and _fast_forward(method, *part[:4], rt, *opts[:3], dtype, out[start : start + step]) is not None:
                continue
            out[start : start + step] = _map_block(_NUMPY, forward, method, np.array(part[0]), *part[1:], *opts)
    return out


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------
def rescale(
    x: Any,
    low: Any,
    high: Any,
    method: Method = "lin",
    anchor: Any = None,
    x_anchor: float = 0.0,
    *,
    x_low: float = -1.0,
    x_high: float = 1.0,
    invalid: Literal["raise", "clip"] = "raise",
    anchor_fallback: Literal["clip"] | None = None,
    dtype: Any = None,
    action_low: Any = None,
    action_high: Any = None,
) -> Any:
    """Map normalized actions ``x`` in [x_low, x_high] into [low, high] with σ_``method``.

    :param x: normalized actions, numpy array or torch tensor (differentiable), any shape.
    :param low: lower bounds a_L(s), broadcast against ``x``.
    :param high: upper bounds a_U(s), broadcast against ``x``; low <= high is required.
    :param method: ``"lin"``, ``"pwl"``, ``"hyp"`` (bijections) or ``"clip"`` (baseline, not invertible).
    :param anchor: a0 for pwl/hyp: must lie in [low, high] (strictly inside for hyp) on every row.
    :param x_anchor: the normalized anchor x_0 mapped onto a0.
    :param x_low: normalized lower end x_L.
    :param x_high: normalized upper end x_U.
    :param invalid: ``"raise"`` on NaN/inf/out-of-range x, or ``"clip"`` (safe mapping, module doc).
    :param anchor_fallback: ``None`` raises on an infeasible anchor; ``"clip"`` opts into moving it
        (clamped into [low, high]; σ_hyp rows with the anchor on an end use σ_lin).
    :param dtype: output dtype (e.g. ``np.float32`` for a gymnasium Box); the result lies in
        [low, high] exactly *after* this cast. ``None`` keeps the computation dtype.
    :param action_low: static action-space lower end (``"clip"`` only).
    :param action_high: static action-space upper end (``"clip"`` only).
    :return: rescaled actions, same backend as ``x``, inside [low, high].

    >>> import numpy as np
    >>> rescale(np.array([-1.0, 0.0, 1.0]), -2.0, 5.0, "pwl", anchor=0.0)
    array([-2.,  0.,  5.])
    >>> y = rescale(np.array([0.25, 1.0]), np.array([0.0, 0.1]), np.array([1.0, 0.3]), dtype=np.float32)
    >>> y.dtype, bool(np.all((y >= np.array([0.0, 0.1])) & (y <= np.array([1.0, 0.3]))))
    (dtype('float32'), True)
    """
    if dtype is not None and (type(x) not in _SMALL_TYPES or not any(dtype is d for d in _FLOAT_DTYPES)):
        dtype = _output_dtype(dtype, x)
    if type(x) in _SMALL_TYPES and x_low < x_anchor < x_high and method in METHODS:
        y = _map_small(
            True,
            method,
            [x, low, high, anchor, action_low, action_high],
            x_anchor,
            x_low,
            x_high,
            invalid,
            anchor_fallback,
            dtype,
        )  # the batch-1 entry
        if y is None and (
            type(x) is np.ndarray
            and invalid == "raise"
            and anchor_fallback is None
            and action_low is None
            and method in _FAST_METHODS
        ):  # one block, one dtype and shape
            y = _block_entry(method, x, low, high, anchor, x_anchor, x_low, x_high, dtype)
        if y is not None:
            return y
    return _map(
        True,
        x,
        low,
        high,
        method,
        anchor,
        x_anchor,
        x_low,
        x_high,
        invalid,
        anchor_fallback,
        dtype,
        action_low,
        action_high,
    )


def inverse(
    y: Any,
    low: Any,
    high: Any,
    method: Method = "lin",
    anchor: Any = None,
    x_anchor: float = 0.0,
    *,
    x_low: float = -1.0,
    x_high: float = 1.0,
    invalid: Literal["raise", "clip"] = "raise",
    anchor_fallback: Literal["clip"] | None = None,
    dtype: Any = None,
    action_low: Any = None,
    action_high: Any = None,
) -> Any:
    """σ⁻¹: actions ``y`` in [low, high] back to normalized actions in [x_low, x_high].

    Computed as σ with the x- and y- parameters swapped (paper Lemma 2), by the same code as
    :func:`rescale`. Degenerate rows (low == high) return x_anchor (lin: the midpoint).
    Parameters as :func:`rescale`.
    """
    if dtype is not None:
        dtype = _output_dtype(dtype, y)
    return _map(
        False,
        y,
        low,
        high,
        method,
        anchor,
        x_anchor,
        x_low,
        x_high,
        invalid,
        anchor_fallback,
        dtype,
        action_low,
        action_high,
    )


def derivative(
    x: Any,
    low: Any,
    high: Any,
    method: Method = "lin",
    anchor: Any = None,
    x_anchor: float = 0.0,
    *,
    x_low: float = -1.0,
    x_high: float = 1.0,
    action_low: Any = None,
    action_high: Any = None,
) -> Any:
    """dσ/dx at ``x`` (pwl: the right derivative at x_0; clip: 0 where clipped; degenerate: 0)."""
    be, (x, lo, hi, a0, alo, ahi) = _broadcast_all([x, low, high, anchor, action_low, action_high])
    if method == "clip":
        y = lin_formula(x, x_low, x_high, alo, ahi)
        inside = (y >= lo) & (y <= hi)
        return be.where(inside, (ahi - alo) / (x_high - x_low), 0 * y)
    has_degenerate = not (_interval_width_min(lo, hi, be, "bounds") > 0)
    if a0 is None:
        if method in ANCHORED:
            raise RescaleError(f"method {method!r} needs an anchor a0 (the spec's anchor per action dim)")
        a0 = (lo + hi) / 2
    if method in ANCHORED:
        _check_anchor(lo, a0, hi, method, be, has_degenerate)
    degenerate = lo == hi
    lo_s, a0_s, hi_s = _standin(degenerate, lo, a0, hi, be)
    slope = _sigma_slope(method, x, x_low, x_anchor, x_high, lo_s, a0_s, hi_s, be)
    return be.where(degenerate, 0 * slope, slope)


def log_abs_derivative(
    x: Any, low: Any, high: Any, method: Method = "lin", anchor: Any = None, x_anchor: float = 0.0, **kwargs: Any
) -> Any:
    """log|dσ/dx| (the change-of-variables term of paper §3.3); -inf where σ is flat."""
    d = derivative(x, low, high, method, anchor, x_anchor, **kwargs)
    be = _torch_backend() if _is_torch(d) else _NUMPY
    with np.errstate(divide="ignore"):
        return be.log(be.abs(d))


def anchor_feasible(low: Any, high: Any, anchor: Any, method: Method) -> Any:
    """Boolean mask: where ``anchor`` is admissible for ``method`` (hyp: strictly inside or degenerate)."""
    if (
        type(low) is np.ndarray
        and type(high) is np.ndarray
        and type(anchor) is np.ndarray
        and low.ndim == 1
        and low.size <= _SMALL
        and low.shape == high.shape == anchor.shape
        and low.dtype.kind == high.dtype.kind == anchor.dtype.kind == "f"
    ):  # the wrapper's call, each step
        return np.array(
            [_feasible(lo, hi, a0, method) for lo, hi, a0 in zip(low.tolist(), high.tolist(), anchor.tolist())],
            dtype=bool,
        )
    values = [low, high, anchor]
    if not _is_torch(*values):
        arrays = [_as_float_array(a) for a in values]
        shape = _common_shape(arrays)
        n = math.prod(shape)
        if n <= _SMALL:  # Python floats: the wrapper asks this every step
            cols = [_python_floats(a, shape, n) for a in arrays]
            return np.array([_feasible(lo, hi, a0, method) for lo, hi, a0 in zip(*cols)], bool).reshape(shape)
    _, (lo, hi, a0) = _broadcast_all(values)
    return _feasible(lo, hi, a0, method)


def _feasible(lo: Any, hi: Any, a0: Any, method: str) -> Any:
    """The admissibility predicate, on floats or arrays alike (``& |`` work on both)."""
    if method == "hyp":
        return ((lo < a0) & (a0 < hi)) | ((lo == hi) & (a0 == lo))
    if method == "pwl":
        return (lo <= a0) & (a0 <= hi)
    return lo <= hi
