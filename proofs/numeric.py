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


#: (y_L, y_0, y_U) whose ends are no float32 (nor, for 1/3 and 0.1, dyadic) values: the clamp onto
#: [low, high] rounded inward to the output dtype is what keeps the rounded action inside, on every
#: path an environment step takes (the dyadic CASES above are float32 values: no rounding to catch)
ROUNDING_CASES: tuple[tuple[float, float, float], ...] = (
    (-1 / 3, 0.1, 1 / 3),
    (0.1, 0.2, 0.30000000000000004),
    (1.0 + 2.0**-30, 1.0 + 2.0**-24, 1.0 + 2.0**-22),  # a few float32 values wide
    (-2e30 / 3, 1e29 / 3, 1e30 / 3),
    (-(2.0**-140) / 3, 0.0, 2.0**-139 / 3),  # subnormal float32 ends
    # σ_lin, σ_pwl and σ_hyp at x = 1 all round above y_U in float64: only the clamp keeps them inside
    (-1.5053302322873756, -0.6606915770436046, 1.8525965936463855),
)
#: normalized inputs: both ends, one ulp inside them, the anchor and points between
ROUNDING_XS: tuple[float, ...] = (-1.0, np.nextafter(-1.0, 0.0), -0.5, -1e-9, 0.0, 0.25, np.nextafter(1.0, 0.0), 1.0)


def _rounding_paths(method: str, lo: float, a0: float, hi: float, dtype: Any) -> dict[str, np.ndarray]:
    """``rescale`` of :data:`ROUNDING_XS` into [lo, hi] with output ``dtype``, through each entry an
    environment step or a vector env takes: one Python float, one element (the wrapper's batch-1
    call, float64 and float32 ã), up to 4 elements, a block (compiled and numpy), chunks, torch,
    and the anchor fallback (feasible and infeasible anchors: the fuzz stage's pwl/hyp setting)."""
    xs = np.array(ROUNDING_XS, dtype=np.float64)
    n = len(xs)
    anchor = a0 if method in R.ANCHORED else None
    # clip: the static action range around [lo, hi], so that both ends are clipped onto
    static = {"action_low": lo - (hi - lo), "action_high": hi + (hi - lo)} if method == "clip" else {}

    def call(x: Any, low: Any, high: Any, **kw: Any) -> np.ndarray:
        kw = {"anchor": anchor, "dtype": dtype, **static, **kw}
        return np.asarray(R.rescale(x, low, high, method, **kw))

    def row(v: float) -> np.ndarray:
        return np.full(1, v)

    out = {
        "python float": np.array([call(float(x), lo, hi) for x in xs]).reshape(-1),
        "one element": np.concatenate([call(xs[i : i + 1], row(lo), row(hi)) for i in range(n)]),
        "one element, float32 ã": np.concatenate(
            [call(xs[i : i + 1].astype(np.float32), row(lo), row(hi)) for i in range(n)]
        ),
        "4 elements": np.concatenate([call(xs[i : i + 4], np.full(4, lo), np.full(4, hi)) for i in range(0, n, 4)]),
        "block": call(xs, np.full(n, lo), np.full(n, hi)),
        "chunks": call(np.tile(xs, CHUNKED // n + 1), lo, hi)[:n],
    }
    previous = R.use_compiled(False)
    try:
        out["block (numpy)"] = call(xs, np.full(n, lo), np.full(n, hi))
    finally:
        R.use_compiled(previous)
    if method in R.ANCHORED:
        for label, moved in (("feasible", a0), ("infeasible", hi + (hi - lo))):
            fb = {"anchor": moved, "anchor_fallback": "clip"}
            out[f"fallback, {label} anchor, one element"] = np.concatenate(
                [call(xs[i : i + 1], row(lo), row(hi), **fb) for i in range(n)]
            )
            out[f"fallback, {label} anchor, block"] = call(xs, np.full(n, lo), np.full(n, hi), **fb)
    torch = _torch()
    if torch is not None:
        t = {np.float32: torch.float32, np.float64: torch.float64}[dtype]
        got = R.rescale(
            torch.tensor(xs),
            torch.full((n,), lo, dtype=torch.float64),
            torch.full((n,), hi, dtype=torch.float64),
            method,
            anchor=None if anchor is None else torch.full((n,), anchor, dtype=torch.float64),
            dtype=t,
            **static,
        )
        out["torch"] = got.detach().numpy()
    return out


def _rounded_inside(method: str) -> str | None:
    """Every output of every path lies in [low, high] exactly after the cast to float32 / float64,
    and has that dtype -- on bounds that are not values of the dtype."""
    for lo, a0, hi in ROUNDING_CASES:
        for dtype in (np.float32, np.float64):
            for path, ys in _rounding_paths(method, lo, a0, hi, dtype).items():
                if ys.dtype != dtype:
                    return f"rescale[{path}](dtype={dtype.__name__}) returned {ys.dtype}"
                outside = [float(y) for y in ys.reshape(-1) if not lo <= float(y) <= hi]
                if outside:
                    return (
                        f"rescale[{path}](dtype={dtype.__name__}) = {outside[0]!r} outside "
                        f"[{lo!r}, {hi!r}]: the clamp onto the interval rounded inward to the dtype must keep it inside"
                    )
    return None


def rounded_inside(method: str) -> Outcome:
    """The rounding part of C2 alone, for any rescaler (``"clip"`` too, which has no proof group: its
    bound rests on this very clamp): every entry path's output inside [low, high] after the cast.

    >>> rounded_inside("clip").verdict
    'proved'
    """
    problem = _rounded_inside(method)
    if problem:
        return Outcome(FAILED, problem)
    return Outcome(
        PROVED,
        f"{len(ROUNDING_CASES)} non-float32 bound pairs x {len(ROUNDING_XS)} points inside [low, high] after the "
        "cast to float32 and float64 on every entry path (sampled, not a proof)",
    )


def check(method: str) -> Outcome:
    """C2 for one rescaler: forward, inverse, derivative on every case and path; the rounded
    outputs inside [low, high] on bounds that are not values of the output dtype."""
    slopes = _slopes(method)
    count = 0
    for rho in CASES:
        for problem in (_forward(method, rho), _inverse(method, rho), _derivative(method, rho, slopes(rho))):
            if problem:
                return Outcome(FAILED, problem)
        count += 1
    problem = _rounded_inside(method)
    if problem:
        return Outcome(FAILED, problem)
    paths = "scalars, block, chunks" + (", torch" if _torch() is not None else "")
    return Outcome(
        PROVED,
        f"{count} ρ × 18 points × ({paths}) within {ULPS} ulp; anchor exact; inside [low, high] (float64, float32); "
        f"{len(ROUNDING_CASES)} non-float32 bound pairs × {len(ROUNDING_XS)} points inside [low, high] after the "
        "cast to float32 and float64 on every entry path (one element, blocks, chunks, torch, anchor fallback)",
    )
