"""Compiled kernels for :mod:`sdab_verify.rescale`'s fast forward block (private; numba).

:func:`build` compiles the formula functions it is *given* -- rescale passes its own
``lin_formula``, ``pwl_branch`` and ``hyp_formula``, the functions ``sdab prove`` is about, never a
copy -- into one loop per σ that does in a single pass what the numpy fast block does in ~10: the
same per-element checks (a width > 0 and finite, the anchor feasible, x in [x_L, x_U], NaN failing
every comparison), the same core as ``rescale._sigma`` on scalars, and the same clamp (into [low,
high], or into [low, high] shrunk inward to float32's grid after the cast). A kernel never raises
and never maps an element it does not cover: it returns False and the caller runs the general
code, which raises or maps exactly as without the kernel.

Why the results are bitwise those of the numpy block: numba compiles without ``fastmath`` (so no
FMA contraction, no reassociation, IEEE ±0/±inf/NaN and subnormals; tests/test_rescale_kernels.py
checks the machine code for fused multiply-adds), with ``error_model="numpy"`` (σ_hyp divides by
t = ±0 at the anchor and needs IEEE ±inf, not ZeroDivisionError), and every operation is applied
in the same order to operands of the same dtype (the x-end constants are passed in the block's
dtype, as the numpy code makes them). The clamps pick the same zero on ties as numpy's
``maximum``/``minimum`` (the bound) and ``clip`` (the bound, or x when both bounds are scalars).

Nothing is cached on disk: each process compiles a signature on its first use (docs/performance.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba import types
from numba.extending import overload

#: numba options: IEEE semantics (no fastmath), IEEE division by zero, no on-disk cache
OPTIONS: dict[str, Any] = {"error_model": "numpy", "fastmath": False, "cache": False, "nogil": True}
_FINITE = float(np.finfo(np.float64).max)
_INF32 = np.float32(np.inf)


def _like(x, v):
    """v in x's dtype: the x-ends arrive as Python floats (numba types a numpy scalar argument
    several times slower) and are rounded here as ``dtype.type(v)`` rounds them."""
    raise NotImplementedError  # only the compiled overload below exists


@overload(_like, inline="always")
def _like_overload(x, v):  # no annotations: numba compares this signature with the implementation's
    if x.dtype == types.float32:
        return lambda x, v: np.float32(v)
    return lambda x, v: np.float64(v)


def build(
    lin_formula: Callable, pwl_branch: Callable, hyp_formula: Callable, hyp_max_width: float
) -> dict[tuple[str, bool], Callable]:
    """The kernels, keyed by (method, cast to float32), compiled lazily per argument types.

    Each kernel is ``kernel(x, lo, hi, a0, xl, x0, xu, out) -> bool``: 1-D C-contiguous arrays in
    the block's dtype (float64 or float32; ``out`` float32 when casting), lo/hi/a0 of x's length or
    of length 1 (one value for every element); the x-ends xl, x0, xu as Python floats, rounded to
    x's dtype inside. True when every element was covered and written to ``out``; one signature
    per (method, cast, dtype) compiles.

    :param lin_formula: σ_lin, rescale's ``lin_formula``.
    :param pwl_branch: one piece of σ_pwl, rescale's ``pwl_branch``.
    :param hyp_formula: σ_hyp in its evaluated form, rescale's ``hyp_formula``.
    :param hyp_max_width: the widest interval σ_hyp accepts.
    """
    jit = numba.njit(**OPTIONS)
    lin, pwl, hyp = jit(lin_formula), jit(pwl_branch), jit(hyp_formula)

    # rescale._sigma on scalars, forward (ρ = x-ends, bounds), in its operation order
    @jit
    def sigma_lin(v, xl, x0, xu, lo, a0, hi):
        return lin(v, xl, xu, lo, hi)

    @jit
    def sigma_pwl(v, xl, x0, xu, lo, a0, hi):
        upper = v >= x0 if xu > x0 else v > x0  # rescale._upper_branch for scalar x-ends
        return pwl(v, x0, a0, xu if upper else xl, hi if upper else lo)

    @jit
    def sigma_hyp(v, xl, x0, xu, lo, a0, hi):
        return hyp(v, xl, x0, xu, lo, a0, hi)

    # rescale._fast_forward's checks, per element (it reduces them with min/max over the block)
    @jit
    def covered_lin(lo, a0, hi):
        w = hi - lo
        return (w > 0) & (w <= _FINITE)

    @jit
    def covered_pwl(lo, a0, hi):
        w = hi - lo
        return (w > 0) & (w <= _FINITE) & (a0 - lo >= 0) & (hi - a0 >= 0)

    @jit
    def covered_hyp(lo, a0, hi):  # w > 0 follows from lo < a0 < hi
        return (hi - lo <= hyp_max_width) & (a0 - lo > 0) & (hi - a0 > 0)

    def kernel(sigma: Callable, covered: Callable, lower_clamp: bool) -> Callable:
        @jit
        def run(x, lo, hi, a0, xl, x0, xu, out):
            xl, x0, xu = _like(x, xl), _like(x, x0), _like(x, xu)
            s_lo, s_hi, s_a0 = int(lo.size > 1), int(hi.size > 1), int(a0.size > 1)  # 0: one shared value
            good = True
            for i in range(x.size):
                v, low, high, anchor = x[i], lo[i * s_lo], hi[i * s_hi], a0[i * s_a0]
                good &= covered(low, anchor, high) & (v >= xl) & (v <= xu)
                y = sigma(v, xl, x0, xu, low, anchor, high)
                good &= y == y  # NaN: the general code decides
                # np.maximum(y, lo) then np.minimum(y, hi): the bound on ties (σ_lin: low + a
                # non-negative product cannot round below low, so ``<`` keeps that y bit for bit)
                if lower_clamp:
                    y = y if y > low else low
                else:
                    y = low if y < low else y
                out[i] = y if y < high else high
            return good

        return run

    def cast_kernel(sigma: Callable, covered: Callable) -> Callable:
        @jit
        def run(x, lo, hi, a0, xl, x0, xu, out):
            xl, x0, xu = _like(x, xl), _like(x, x0), _like(x, xu)
            s_lo, s_hi, s_a0 = int(lo.size > 1), int(hi.size > 1), int(a0.size > 1)
            keep_ties = lo.size == 1 and hi.size == 1  # numpy's clip: both ends stride 0
            good = True
            for i in range(x.size):
                v, low, high, anchor = x[i], lo[i * s_lo], hi[i * s_hi], a0[i * s_a0]
                good &= covered(low, anchor, high) & (v >= xl) & (v <= xu)
                y = sigma(v, xl, x0, xu, low, anchor, high)
                good &= y == y
                # rescale._inward_bounds: [low, high] shrunk to float32's grid; empty -> general code
                lo_c, hi_c = np.float32(low), np.float32(high)
                if np.float64(lo_c) < low:
                    lo_c = np.float32(np.nextafter(lo_c, _INF32))
                if np.float64(hi_c) > high:
                    hi_c = np.float32(np.nextafter(hi_c, -_INF32))
                good &= lo_c <= hi_c
                # np.clip(float32(y), lo_c, hi_c): x on ties when both ends are scalars, else the end
                y_c = np.float32(y)
                if keep_ties:
                    out[i] = lo_c if y_c < lo_c else (hi_c if y_c > hi_c else y_c)
                else:
                    y_c = y_c if y_c > lo_c else lo_c
                    out[i] = y_c if y_c < hi_c else hi_c
            return good

        return run

    sigmas = {"lin": (sigma_lin, covered_lin), "pwl": (sigma_pwl, covered_pwl), "hyp": (sigma_hyp, covered_hyp)}
    kernels = {}
    for method, (sigma, covered) in sigmas.items():
        kernels[(method, False)] = kernel(sigma, covered, method != "lin")
        kernels[(method, True)] = cast_kernel(sigma, covered)
    return kernels
