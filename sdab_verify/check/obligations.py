"""The obligations per action dim and their float violation masks."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sdab_verify.vocab import RESCALERS

if TYPE_CHECKING:
    from sdab_verify.spec import Spec


@dataclass(frozen=True)
class _Obligation:
    kind: str  # well-defined | non-empty | inside-action-space | anchor-pwl | anchor-hyp
    dim: int
    name: str
    anchored: bool  # does this obligation involve a_0 (pwl / hyp in scope)


def _obligations(spec: Spec, rescale: str | None) -> list[_Obligation]:
    methods = RESCALERS if rescale is None else (rescale,)
    anchored = any(m in ("pwl", "hyp") for m in methods)
    out: list[_Obligation] = []
    for d in range(spec.act_dim):
        out.append(_Obligation("well-defined", d, f"well-defined[{d}]", anchored))
        out.append(_Obligation("non-empty", d, f"non-empty[{d}]", False))
        out.append(_Obligation("inside-action-space", d, f"inside-action-space[{d}]", False))
        for m in ("pwl", "hyp"):
            if m in methods:
                label = "anchor-feasible" if rescale is not None else f"anchor-feasible-{m}"
                out.append(_Obligation(f"anchor-{m}", d, f"{label}[{d}]", True))
    return out


def _key(ob: _Obligation) -> tuple:
    """Obligations are the same across rescalers when kind, dim and the anchor's role agree."""
    return ob.kind, ob.dim, ob.anchored if ob.kind == "well-defined" else None


#: the action (and observation) dtype assumed when the env was not compared (gymnasium's Box default)
DEFAULT_ACTION_DTYPE = "float32"


def _violated(
    ob: _Obligation,
    spec: Spec,
    lo: np.ndarray,
    hi: np.ndarray,
    a0: np.ndarray | None,
    states: np.ndarray | None = None,
    dtypes: tuple[str, str] = (DEFAULT_ACTION_DTYPE, DEFAULT_ACTION_DTYPE),
) -> np.ndarray:
    """Float violation mask of one obligation for evaluated bounds (rows = states).

    With ``states`` given, ``non-empty`` is also violated where [a_L, a_U] holds no number of the
    env's action dtype at a state the env can produce (its coordinates are numbers of the env's
    observation dtype): the rescaler must return an action of that dtype inside the interval, and
    raises instead (a_L = a_U = 1/3 is non-empty exactly and in float64, but no float32 is 1/3).
    ``dtypes`` = (action dtype, observation dtype)."""
    d = ob.dim
    l, h = lo[:, d], hi[:, d]
    a = a0[:, d] if a0 is not None else None
    finite = np.isfinite(l) & np.isfinite(h)
    if ob.kind == "well-defined":
        bad = ~finite
        if ob.anchored and a is not None:
            bad |= ~np.isfinite(a)
        return bad
    if ob.kind == "non-empty":
        bad = finite & (l > h)
        if states is not None:
            bad |= finite & _no_dtype_value(spec, d, l, h, dtypes[0]) & _of_dtype(states, dtypes[1])
        return bad
    if ob.kind == "inside-action-space":
        return finite & ((l < spec.act_low[d]) | (h > spec.act_high[d]))
    if a is None:
        return np.zeros(len(l), dtype=bool)
    finite &= np.isfinite(a)
    if ob.kind == "anchor-pwl":
        return finite & ~((l <= a) & (a <= h))
    return finite & ~(((l < a) & (a < h)) | ((l == a) & (a == h)))


def _repaired(
    ob: _Obligation,
    spec: Spec,
    lo: np.ndarray,
    hi: np.ndarray,
    states: np.ndarray,
    dtypes: tuple[str, str] = (DEFAULT_ACTION_DTYPE, DEFAULT_ACTION_DTYPE),
) -> np.ndarray:
    """Rows whose float violation of ``inside-action-space`` / ``non-empty`` the runtime guard
    (:meth:`sdab_verify.spec.Spec.bounds`) repairs into an interval the rescaler takes: no bound
    beyond the action space by more than :data:`~sdab_verify.spec.ROUNDING_TOLERANCE` (it is moved
    onto the limit), an inversion within it (the interval between the two ends), and that interval
    holds a number of the env's action dtype. What runs there is a valid action, so such a row is a
    counterexample only where the obligation fails in exact arithmetic too: a_L = (x + y)*z against
    a_U = x*z + y*z was a "counterexample" of non-empty at a state where the env acting in float64
    runs fine (the two differ by an ulp)."""
    from sdab_verify.spec import ROUNDING_TOLERANCE

    d = ob.dim
    l, h = lo[:, d], hi[:, d]
    low, high = spec.act_low[d], spec.act_high[d]

    def tolerance(v: np.ndarray) -> np.ndarray:
        return ROUNDING_TOLERANCE * np.maximum(1.0, np.abs(v))

    with np.errstate(all="ignore"):
        ok = np.isfinite(l) & np.isfinite(h)
        ok &= ~((l < low) & (low - l > tolerance(low))) & ~((h > high) & (h - high > tolerance(high)))
        if ob.kind == "inside-action-space":
            return ok
        if ob.kind != "non-empty":
            return np.zeros(len(l), dtype=bool)
        lc, hc = np.maximum(l, low), np.minimum(h, high)
        ok &= (lc > hc) & (lc - hc <= tolerance(np.maximum(np.abs(lc), np.abs(hc))))  # an inversion, repaired
        swapped_low, swapped_high = np.clip(hc, low, high), np.clip(lc, low, high)
        empty = _no_dtype_value(spec, d, swapped_low, swapped_high, dtypes[0]) & _of_dtype(states, dtypes[1])
        return ok & ~empty


def _of_dtype(states: np.ndarray, dtype: str) -> np.ndarray:
    """Rows whose every coordinate is a number of ``dtype`` (an observation the env can emit)."""
    with np.errstate(all="ignore"):
        return np.all(states.astype(dtype).astype(np.float64) == states, axis=1)


def _no_dtype_value(spec: Spec, d: int, l: np.ndarray, h: np.ndarray, dtype: str) -> np.ndarray:
    """Rows where the interval the rescaler gets (a_L <= a_U, clipped to the action space as the
    guard does) contains no number of ``dtype`` -- what ``rescale(..., dtype=)`` refuses.

    The rounding is the rescaler's own (:func:`sdab_verify.rescale.inward_to_dtype`): the smallest
    ``dtype`` value >= a_L (its inward end of [a_L, inf], which always holds one) is above a_U."""
    from sdab_verify.rescale import inward_to_dtype

    out = np.zeros(len(l), dtype=bool)
    if np.dtype(dtype) == np.float64:
        return out
    with np.errstate(all="ignore"):
        rows = np.flatnonzero(np.isfinite(l) & np.isfinite(h) & (l <= h))
        lg = np.clip(l[rows], spec.act_low[d], spec.act_high[d])
        hg = np.clip(h[rows], spec.act_low[d], spec.act_high[d])
        smallest_above, _ = inward_to_dtype(lg, np.full_like(lg, np.inf), dtype)
        out[rows] = smallest_above > hg
    return out


def _violation_text(
    ob: _Obligation, spec: Spec, l: float, h: float, a: float | None, dtype: str = DEFAULT_ACTION_DTYPE
) -> str:
    d = ob.dim
    if ob.kind == "well-defined":
        return f"a_L[{d}]={l!r}, a_U[{d}]={h!r}" + (f", a0[{d}]={a!r}" if a is not None else "") + " is not finite"
    if ob.kind == "non-empty":
        if l <= h:
            return (
                f"[a_L[{d}], a_U[{d}]] = [{l!r}, {h!r}] contains no {np.dtype(dtype).name} value (the env's action "
                "dtype): the rescaler cannot return an action inside it"
            )
        return f"a_L[{d}]={l!r} > a_U[{d}]={h!r}"
    if ob.kind == "inside-action-space":
        if l < spec.act_low[d]:
            return f"a_L[{d}]={l!r} < act_low[{d}]={float(spec.act_low[d])!r}"
        return f"a_U[{d}]={h!r} > act_high[{d}]={float(spec.act_high[d])!r}"
    if l == a == h:
        return f"degenerate interval a_L[{d}]=a_U[{d}]={l!r}"
    relation = "strictly inside" if ob.kind == "anchor-hyp" else "inside"
    return f"anchor a0[{d}]={a!r} not {relation} [a_L, a_U] = [{l!r}, {h!r}]"
