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
"""
from __future__ import annotations

from typing import Any, Literal

import numpy as np

from sdab_verify.errors import SdabError

Method = Literal["lin", "pwl", "hyp", "clip"]
METHODS: tuple[str, ...] = ("lin", "pwl", "hyp", "clip")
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
    for x >= x_0 (paper §3.2).
    """
    return y0 + (y_end - y0) / (x_end - x0) * (x - x0)


def hyp_terms(xl: Any, x0: Any, xu: Any, yl: Any, y0: Any, yu: Any) -> tuple[Any, Any, Any]:
    """p, q, r of σ_hyp (paper §3.2), each divided by (y_U - y_L).

    The common factor cancels in p t / (q t + r); dividing it out keeps every term of the order of
    the interval width, so nothing overflows for bounds up to ~1e150 (the printed p is cubic).
    """
    s = 1 / (yu - yl)
    p = (yl - y0) * ((yu - y0) * s) * (xu - xl)
    q = (yl - y0) * s * (xu - x0) - (yu - y0) * s * (xl - x0)
    r = (xl - x0) * (xu - x0)
    return p, q, r


def hyp_formula(x: Any, xl: Any, x0: Any, xu: Any, yl: Any, y0: Any, yu: Any) -> Any:
    """σ_hyp(x) = y_0 + p (x - x_0) / (q (x - x_0) + r) (paper §3.2)."""
    p, q, r = hyp_terms(xl, x0, xu, yl, y0, yu)
    t = x - x0
    return y0 + p * t / (q * t + r)


# --------------------------------------------------------------------------------------------
# Array backends: the few non-arithmetic operations, for numpy and torch.
# --------------------------------------------------------------------------------------------
def _is_torch(*values: Any) -> bool:
    return any(type(v).__module__.startswith("torch") for v in values)


class _Numpy:
    where = staticmethod(np.where)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)
    log = staticmethod(np.log)
    abs = staticmethod(np.abs)

    @staticmethod
    def asarray(v: Any, like: Any = None) -> np.ndarray:
        arr = np.asarray(v)
        if arr.dtype.kind not in "f":
            arr = arr.astype(np.float64)
        return arr

    @staticmethod
    def any(mask: Any) -> bool:
        return bool(np.any(mask))

    @staticmethod
    def first_index(mask: Any) -> tuple[int, ...]:
        return tuple(int(i) for i in np.argwhere(mask)[0])

    @staticmethod
    def dtype_info(dtype: Any) -> tuple[Any, Any]:
        return np.dtype(dtype), np.nextafter

    @staticmethod
    def cast(v: Any, dtype: Any) -> Any:
        return np.asarray(v).astype(dtype, copy=False)


class _Torch:
    def __init__(self) -> None:
        import torch

        self.torch = torch
        self.where = torch.where
        self.minimum = torch.minimum
        self.maximum = torch.maximum
        self.log = torch.log
        self.abs = torch.abs

    def asarray(self, v: Any, like: Any = None) -> Any:
        torch = self.torch
        if isinstance(v, torch.Tensor):
            return v if v.is_floating_point() else v.to(torch.get_default_dtype())
        dtype = like.dtype if isinstance(like, torch.Tensor) else torch.get_default_dtype()
        device = like.device if isinstance(like, torch.Tensor) else None
        return torch.as_tensor(np.asarray(v, dtype=np.float64), dtype=dtype, device=device)

    def any(self, mask: Any) -> bool:
        return bool(mask.any())

    def first_index(self, mask: Any) -> tuple[int, ...]:
        return tuple(int(i) for i in self.torch.nonzero(mask)[0])

    def dtype_info(self, dtype: Any) -> tuple[Any, Any]:
        return dtype, self.torch.nextafter

    def cast(self, v: Any, dtype: Any) -> Any:
        return v.to(dtype)


_NUMPY = _Numpy()
_TORCH: _Torch | None = None


def _backend(*values: Any) -> Any:
    global _TORCH
    if _is_torch(*values):
        if _TORCH is None:
            _TORCH = _Torch()
        return _TORCH
    return _NUMPY


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------
def _row_error(what: str, mask: Any, be: Any) -> RescaleError:
    count = int(mask.sum())
    return RescaleError(f"{what} in {count} element(s); first at index {be.first_index(mask)}")


def _check_interval(lo: Any, hi: Any, be: Any, name: str) -> None:
    bad = ~((lo <= hi) & (hi - lo < float("inf")) & (lo > -float("inf")))
    if be.any(bad):
        raise _row_error(f"{name}: interval not finite with low <= high", bad, be)


def _check_anchor(lo: Any, a0: Any, hi: Any, method: str, be: Any) -> None:
    if method == "hyp":
        bad = ~(((lo < a0) & (a0 < hi)) | (lo == hi))
        what = "anchor not strictly inside (low, high) as σ_hyp requires"
    else:
        bad = ~((lo <= a0) & (a0 <= hi))
        what = "anchor outside [low, high]"
    if be.any(bad):
        raise _row_error(
            f"{what}; check the spec with `sdab check`, or opt into anchor_fallback='clip'", bad, be
        )


def _fallback_anchor(lo: Any, a0: Any, hi: Any, method: str, be: Any) -> tuple[Any, Any]:
    """The opt-in fallback: clamp a0 into [low, high]; σ_hyp rows whose clamped anchor is not
    strictly inside (or lies on an end) use σ_lin instead. Returns (anchor, use_lin mask)."""
    a = be.minimum(be.maximum(a0, lo), hi)
    use_lin = ((a <= lo) | (a >= hi)) & (lo < hi) if method == "hyp" else (a != a)
    # keep the σ_hyp arithmetic well-defined on the rows that go to σ_lin
    return be.where(use_lin, (lo + hi) / 2, a), use_lin


def _prepare_x(x: Any, xl: Any, x0: Any, xu: Any, invalid: str, be: Any) -> Any:
    if invalid == "raise":
        ok = (x >= xl) & (x <= xu)  # NaN fails both comparisons
        if not bool(ok.all()):
            raise _row_error(
                f"normalized action outside [{_fmt(xl)}, {_fmt(xu)}] or not finite "
                "(pass invalid='clip' for the documented safe mapping)",
                ~ok,
                be,
            )
        return x
    if invalid == "clip":
        x = be.where(x != x, x0 + 0 * x, x)  # NaN -> anchor
        return be.minimum(be.maximum(x, xl + 0 * x), xu + 0 * x)
    raise RescaleError(f"invalid must be 'raise' or 'clip', not {invalid!r}")


def _fmt(v: Any) -> str:
    try:
        return f"{float(v):g}"
    except (TypeError, ValueError):
        return "array"


def _inward_bounds(lo: Any, hi: Any, dtype: Any, be: Any) -> tuple[Any, Any]:
    """[lo, hi] shrunk to the nearest values representable in ``dtype`` (so a cast cannot leave it)."""
    target, nextafter = be.dtype_info(dtype)
    lo_c, hi_c = be.cast(lo, target), be.cast(hi, target)
    lo_c = be.where(be.cast(lo_c, lo.dtype) < lo, nextafter(lo_c, be.cast(hi, target) + 0 * lo_c), lo_c)
    hi_c = be.where(be.cast(hi_c, hi.dtype) > hi, nextafter(hi_c, be.cast(lo, target) + 0 * hi_c), hi_c)
    empty = (be.cast(lo_c, lo.dtype) > hi) | (be.cast(hi_c, hi.dtype) < lo) | (lo_c > hi_c)
    if be.any(empty):
        raise _row_error(f"interval contains no {target} value (it is narrower than one ulp)", empty, be)
    return lo_c, hi_c


# --------------------------------------------------------------------------------------------
# The one core: σ(v; ρ) for ρ = (in_lo, in_0, in_hi, out_lo, out_0, out_hi).
# rescale and inverse both call it; inverse only swaps the in- and out- parameters (Lemma 2).
# --------------------------------------------------------------------------------------------
def _sigma(method: str, v: Any, il: Any, i0: Any, iu: Any, ol: Any, o0: Any, ou: Any, be: Any) -> Any:
    if method == "lin":
        return lin_formula(v, il, iu, ol, ou)
    if method == "pwl":
        upper = v >= i0
        return pwl_branch(v, i0, o0, be.where(upper, iu, il), be.where(upper, ou, ol))
    if method == "hyp":
        return hyp_formula(v, il, i0, iu, ol, o0, ou)
    raise RescaleError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")


def _sigma_slope(method: str, v: Any, il: Any, i0: Any, iu: Any, ol: Any, o0: Any, ou: Any, be: Any) -> Any:
    if method == "lin":
        return (ou - ol) / (iu - il) + 0 * v
    if method == "pwl":
        upper = v >= i0
        return (be.where(upper, ou, ol) - o0) / (be.where(upper, iu, il) - i0)
    p, q, r = hyp_terms(il, i0, iu, ol, o0, ou)
    den = q * (v - i0) + r
    return p * r / (den * den)


def _broadcast(be: Any, x: Any, *vals: Any) -> list[Any]:
    arrays = [be.asarray(v, like=x) for v in vals]
    if be is _NUMPY:
        return list(np.broadcast_arrays(*arrays))
    return list(be.torch.broadcast_tensors(*arrays))


def _anchor_or_default(anchor: Any, lo: Any, hi: Any, method: str) -> Any:
    if anchor is None:
        if method in ANCHORED:
            raise RescaleError(f"method {method!r} needs an anchor a0 (the spec's anchor per action dim)")
        return (lo + hi) / 2
    return anchor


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
    be = _backend(v, low, high, anchor)
    v = be.asarray(v)
    if not (x_low < x_anchor < x_high):
        raise RescaleError(f"need x_low < x_anchor < x_high, got {x_low}, {x_anchor}, {x_high}")
    if method not in METHODS:
        raise RescaleError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method == "clip":
        return _clip_map(forward, v, low, high, action_low, action_high, x_low, x_high, invalid, dtype, be)
    lo, hi = _broadcast(be, v, low, high)
    _check_interval(lo, hi, be, "bounds")
    a0 = be.asarray(_anchor_or_default(anchor, lo, hi, method), like=v) + 0 * lo
    use_lin = None
    if method in ANCHORED:
        if anchor_fallback is None:
            _check_anchor(lo, a0, hi, method, be)
        elif anchor_fallback == "clip":
            a0, use_lin = _fallback_anchor(lo, a0, hi, method, be)
        else:
            raise RescaleError(f"anchor_fallback must be None or 'clip', not {anchor_fallback!r}")
    degenerate = lo == hi
    if forward:
        v = _prepare_x(v, x_low, x_anchor, x_high, invalid, be)
        lo_s, a0_s, hi_s = _standin(degenerate, lo, a0, hi, be)
        y = _sigma(method, v, x_low, x_anchor, x_high, lo_s, a0_s, hi_s, be)
        if use_lin is not None and be.any(use_lin):
            y = be.where(use_lin, lin_formula(v, x_low, x_high, lo_s, hi_s), y)
        return _clamp(be.where(degenerate, lo, y), lo, hi, dtype, be)
    # inverse: the same σ with in/out parameters swapped (Lemma 2); degenerate -> x_anchor
    v = _prepare_x(v, lo, a0, hi, invalid, be)
    lo_s, a0_s, hi_s = _standin(degenerate, lo, a0, hi, be)
    v_s = be.where(degenerate, 0 * v, v) if be.any(degenerate) else v
    x = _sigma(method, v_s, lo_s, a0_s, hi_s, x_low, x_anchor, x_high, be)
    if use_lin is not None and be.any(use_lin):
        x = be.where(use_lin, lin_formula(v_s, lo_s, hi_s, x_low, x_high), x)
    x_mid = x_anchor if method in ANCHORED else (x_low + x_high) / 2
    x = be.where(degenerate, x_mid + 0 * x, x)
    return _clamp(x, x_low + 0 * x, x_high + 0 * x, dtype, be)


def _standin(degenerate: Any, lo: Any, a0: Any, hi: Any, be: Any) -> tuple[Any, Any, Any]:
    """Degenerate rows (low == high) get the stand-in interval (-1, 0, 1): it keeps the unselected
    arithmetic finite (no 0/0, so no NaN gradients through ``where``); their output is set apart."""
    if not be.any(degenerate):
        return lo, a0, hi
    return (be.where(degenerate, 0 * lo - 1, lo), be.where(degenerate, 0 * a0, a0),
            be.where(degenerate, 0 * hi + 1, hi))


def _clamp(y: Any, lo: Any, hi: Any, dtype: Any, be: Any) -> Any:
    if dtype is None:
        return be.minimum(be.maximum(y, lo), hi)
    lo_c, hi_c = _inward_bounds(lo, hi, dtype, be)
    return be.minimum(be.maximum(be.cast(y, lo_c.dtype), lo_c), hi_c)


def _clip_map(forward, v, low, high, action_low, action_high, x_low, x_high, invalid, dtype, be):
    """The clipping baseline: linear onto the static action range, then clip to [low, high].

    Not a bijection: every x whose static image falls outside [low, high] maps to an end, so the
    inverse returns the static pre-image (one of many in the clipped regions).
    """
    if action_low is None or action_high is None:
        raise RescaleError("method 'clip' needs action_low and action_high (the static action space)")
    lo, hi, alo, ahi = _broadcast(be, v, low, high, action_low, action_high)
    _check_interval(lo, hi, be, "bounds")
    _check_interval(alo, ahi, be, "action space")
    if forward:
        v = _prepare_x(v, x_low, (x_low + x_high) / 2, x_high, invalid, be)
        return _clamp(lin_formula(v, x_low, x_high, alo, ahi), lo, hi, dtype, be)
    v = _prepare_x(v, lo, (lo + hi) / 2, hi, invalid, be)
    x = lin_formula(v, alo, ahi, x_low, x_high)
    return _clamp(x, x_low + 0 * x, x_high + 0 * x, dtype, be)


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
    """
    return _map(True, x, low, high, method, anchor, x_anchor, x_low, x_high, invalid,
                anchor_fallback, dtype, action_low, action_high)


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
    return _map(False, y, low, high, method, anchor, x_anchor, x_low, x_high, invalid,
                anchor_fallback, dtype, action_low, action_high)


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
    be = _backend(x, low, high, anchor)
    x = be.asarray(x)
    if method == "clip":
        lo, hi, alo, ahi = _broadcast(be, x, low, high, action_low, action_high)
        y = lin_formula(x, x_low, x_high, alo, ahi)
        inside = (y >= lo) & (y <= hi)
        return be.where(inside, (ahi - alo) / (x_high - x_low), 0 * y)
    lo, hi = _broadcast(be, x, low, high)
    _check_interval(lo, hi, be, "bounds")
    a0 = be.asarray(_anchor_or_default(anchor, lo, hi, method), like=x) + 0 * lo
    if method in ANCHORED:
        _check_anchor(lo, a0, hi, method, be)
    degenerate = lo == hi
    lo_s, a0_s, hi_s = _standin(degenerate, lo, a0, hi, be)
    slope = _sigma_slope(method, x, x_low, x_anchor, x_high, lo_s, a0_s, hi_s, be)
    return be.where(degenerate, 0 * slope, slope)


def log_abs_derivative(x: Any, low: Any, high: Any, method: Method = "lin", anchor: Any = None,
                       x_anchor: float = 0.0, **kwargs: Any) -> Any:
    """log|dσ/dx| (the change-of-variables term of paper §3.3); -inf where σ is flat."""
    d = derivative(x, low, high, method, anchor, x_anchor, **kwargs)
    be = _backend(d)
    with np.errstate(divide="ignore"):
        return be.log(be.abs(d))


def anchor_feasible(low: Any, high: Any, anchor: Any, method: Method) -> Any:
    """Boolean mask: where ``anchor`` is admissible for ``method`` (hyp: strictly inside or degenerate)."""
    be = _backend(low, high, anchor)
    lo, hi, a0 = _broadcast(be, be.asarray(low), low, high, anchor)
    if method == "hyp":
        return ((lo < a0) & (a0 < hi)) | (lo == hi)
    if method == "pwl":
        return (lo <= a0) & (a0 <= hi)
    return (lo <= hi) | (lo != lo)
