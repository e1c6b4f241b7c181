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


def _violated(ob: _Obligation, spec: Spec, lo: np.ndarray, hi: np.ndarray, a0: np.ndarray | None) -> np.ndarray:
    """Float violation mask of one obligation for evaluated bounds (rows = states)."""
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
        return finite & (l > h)
    if ob.kind == "inside-action-space":
        return finite & ((l < spec.act_low[d]) | (h > spec.act_high[d]))
    if a is None:
        return np.zeros(len(l), dtype=bool)
    finite &= np.isfinite(a)
    if ob.kind == "anchor-pwl":
        return finite & ~((l <= a) & (a <= h))
    return finite & ~(((l < a) & (a < h)) | ((l == a) & (a == h)))


def _violation_text(ob: _Obligation, spec: Spec, l: float, h: float, a: float | None) -> str:
    d = ob.dim
    if ob.kind == "well-defined":
        return f"a_L[{d}]={l!r}, a_U[{d}]={h!r}" + (f", a0[{d}]={a!r}" if a is not None else "") + " is not finite"
    if ob.kind == "non-empty":
        return f"a_L[{d}]={l!r} > a_U[{d}]={h!r}"
    if ob.kind == "inside-action-space":
        if l < spec.act_low[d]:
            return f"a_L[{d}]={l!r} < act_low[{d}]={spec.act_low[d]!r}"
        return f"a_U[{d}]={h!r} > act_high[{d}]={spec.act_high[d]!r}"
    if l == a == h:
        return f"degenerate interval a_L[{d}]=a_U[{d}]={l!r}"
    relation = "strictly inside" if ob.kind == "anchor-hyp" else "inside"
    return f"anchor a0[{d}]={a!r} not {relation} [a_L, a_U] = [{l!r}, {h!r}]"
