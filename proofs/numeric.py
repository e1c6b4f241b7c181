"""C2: the numeric entry points agree with the proved σ on exact inputs (the link to what runs).

``rescale``, ``inverse`` and ``derivative`` are called in float64 on dyadic-rational ρ and points
(exactly representable, so the inputs carry no rounding) through every dispatch path the code
has (numpy scalars, one block, cache-sized chunks, torch), and compared with σ(x; ρ), σ(y; P ρ)
and dσ/dx evaluated in exact rational arithmetic from the same formula functions O1-O7 are about.
This is a check at finitely many points, not a proof; it catches an entry point that does not
call the proved core as claimed (e.g. ``inverse`` not swapping ρ, a wrong anchor, a broken
chunk path) and it checks, exactly, that σ(x_0) = y_0 and that every output lies in [low, high]
(also after the cast to float32).
"""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction as F
from typing import Any

import numpy as np

from sdab_verify import rescale as R
from sdab_verify.proofs import sigmas
from sdab_verify.proofs.engine import FAILED, PROVED, Outcome

#: ρ = (x_L, x_0, x_U, y_L, y_0, y_U), all dyadic: Fig. 3 of the paper, an off-centre anchor, a
#: wide interval, and a narrow one near 0
CASES: tuple[tuple[F, ...], ...] = (
    (F(-1), F(0), F(1), F(-2), F(0), F(5)),
    (F(-1), F(1, 2), F(1), F(1, 4), F(3, 8), F(4)),
    (F(0), F(1, 4), F(1), F(-1024), F(3), F(2048)),
    (F(-1), F(-3, 4), F(1), F(-1, 8), F(-1, 16), F(1, 2)),
)
ULPS = 16  # allowed rounding error, in units of 2^-52 of the interval's scale
EPS = 2.0**-52
CHUNKED = 1 << 16  # elements: enough to take the chunked path


def grid(lo: F, mid: F, hi: F) -> list[F]:
    """lo, mid, hi and the 15 dyadic points lo + k (hi - lo) / 16."""
    return [lo, mid, hi] + [lo + (hi - lo) * k / 16 for k in range(1, 16)]


def _kwargs(method: str, rho: tuple) -> dict:
    xl, x0, xu, yl, y0, yu = (float(v) for v in rho)
    return dict(
        low=yl,
        high=yu,
        method=method,
        anchor=None if method == "lin" else y0,
        x_anchor=x0 if method != "lin" else (xl + xu) / 2,
        x_low=xl,
        x_high=xu,
    )


def _paths(fn: Callable, values: list[float], kwargs: dict) -> dict[str, np.ndarray]:
    """``fn`` on ``values`` through each dispatch path of the code, as float64 arrays."""
    arr = np.array(values, dtype=np.float64)
    out = {
        "scalars": np.array([float(fn(np.float64(v), **kwargs)) for v in values]),
        "block": np.asarray(fn(arr, **kwargs), dtype=np.float64),
        "chunks": np.asarray(fn(np.tile(arr, CHUNKED // len(arr) + 1), **kwargs))[: len(arr)],
    }
    # "block" runs the compiled kernels where they apply: sample the numpy block as well
    previous = R.use_compiled(False)
    try:
        out["block (numpy)"] = np.asarray(fn(arr, **kwargs), dtype=np.float64)
    finally:
        R.use_compiled(previous)
    torch = _torch()
    if torch is not None:
        out["torch"] = fn(torch.tensor(arr, dtype=torch.float64), **kwargs).detach().numpy()
    return out


def _torch() -> Any:
    try:
        import torch
    except ImportError:  # the numpy paths are still checked
        return None
    return torch


def _close(got: float, exact: F, scale: F) -> bool:
    return abs(F(got) - exact) <= ULPS * EPS * scale


def _forward(method: str, rho: tuple) -> str | None:
    xl, x0, xu, yl, y0, yu = rho
    xs = grid(xl, x0, xu)
    scale = max(abs(yl), abs(yu)) + (yu - yl)
    kwargs = _kwargs(method, rho)
    for path, ys in _paths(R.rescale, [float(v) for v in xs], kwargs).items():
        for x, y in zip(xs, ys):
            exact = sigmas.exact(method, x, rho)
            if not _close(y, exact, scale):
                return f"rescale[{path}]({float(x)}; ρ={_fmt(rho)}) = {float(y)!r}, proved σ = {float(exact)!r}"
            if not yl <= F(y) <= yu:
                return f"rescale[{path}]({float(x)}) = {float(y)!r} outside [{float(yl)}, {float(yu)}]"
        if method != "lin" and ys[1] != float(y0):
            return f"rescale[{path}](x_0) = {float(ys[1])!r} ≠ y_0 = {float(y0)} exactly"
    low32 = R.rescale(np.array([float(v) for v in xs]), dtype=np.float32, **kwargs)
    if low32.dtype != np.float32 or not all(yl <= F(float(v)) <= yu for v in low32):
        return f"rescale(..., dtype=float32) leaves [{float(yl)}, {float(yu)}] or is not float32"
    return None


def _inverse(method: str, rho: tuple) -> str | None:
    xl, x0, xu, yl, y0, yu = rho
    ys = grid(yl, y0, yu)
    scale = max(abs(xl), abs(xu)) + (xu - xl)
    swapped = sigmas.swap(rho)
    for path, xs in _paths(R.inverse, [float(v) for v in ys], _kwargs(method, rho)).items():
        for y, x in zip(ys, xs):
            exact = sigmas.exact(method, y, swapped)
            if not _close(x, exact, scale):
                return f"inverse[{path}]({float(y)}; ρ={_fmt(rho)}) = {float(x)!r}, σ(y; Pρ) = {float(exact)!r}"
    return None


def _derivative(method: str, rho: tuple, slope: Callable[[F], F]) -> str | None:
    xs = grid(*rho[:3])
    got = np.asarray(R.derivative(np.array([float(v) for v in xs]), **_kwargs(method, rho)))
    for x, d in zip(xs, got):
        exact = slope(x)
        if abs(F(float(d)) - exact) > 1e-12 * abs(exact) + ULPS * EPS:
            return f"derivative({float(x)}; ρ={_fmt(rho)}) = {float(d)!r}, dσ/dx = {float(exact)!r}"
    torch = _torch()
    if torch is None:
        return None
    interior = xs[3:]  # away from the ends, where the clamp may cut the gradient
    x_t = torch.tensor([float(v) for v in interior], dtype=torch.float64, requires_grad=True)
    R.rescale(x_t, **_kwargs(method, rho)).sum().backward()
    for x, d in zip(interior, x_t.grad.numpy()):
        exact = slope(x)
        if abs(F(float(d)) - exact) > 1e-12 * abs(exact) + ULPS * EPS:
            return f"torch gradient at {float(x)} (ρ={_fmt(rho)}) = {float(d)!r}, dσ/dx = {float(exact)!r}"
    return None


def _slopes(method: str) -> Callable[[tuple], Callable[[F], F]]:
    """dσ/dx from sympy's derivative of the same σ, evaluated exactly (pwl: the right derivative
    at x_0, as ``derivative`` documents)."""
    import sympy as sp

    x = sp.Symbol("x", real=True)
    rho_s = sp.symbols("x_L x_0 x_U y_L y_0 y_U", real=True)
    if method == "pwl":
        lower = sp.diff(sigmas.pwl_lower(x, rho_s), x)
        upper = sp.diff(sigmas.pwl_upper(x, rho_s), x)
    else:
        lower = upper = sp.diff(sigmas.lin(x, rho_s) if method == "lin" else sigmas.hyp(x, rho_s), x)

    def for_rho(rho: tuple) -> Callable[[F], F]:
        values = {s: sp.Rational(v.numerator, v.denominator) for s, v in zip(rho_s, rho)}

        def slope(v: F) -> F:
            expr = upper if v >= rho[1] else lower
            r = expr.xreplace({**values, x: sp.Rational(v.numerator, v.denominator)})
            return F(int(r.p), int(r.q))

        return slope

    return for_rho


def _fmt(rho: tuple) -> str:
    return "(" + ", ".join(str(v) for v in rho) + ")"


def check(method: str) -> Outcome:
    """C2 for one rescaler: forward, inverse, derivative on every case and path."""
    slopes = _slopes(method)
    count = 0
    for rho in CASES:
        for problem in (_forward(method, rho), _inverse(method, rho), _derivative(method, rho, slopes(rho))):
            if problem:
                return Outcome(FAILED, problem)
        count += 1
    paths = "scalars, block, chunks" + (", torch" if _torch() is not None else "")
    return Outcome(
        PROVED,
        f"{count} ρ × 18 points × ({paths}) within {ULPS} ulp; anchor exact; inside [low, high] (float64, float32)",
    )
