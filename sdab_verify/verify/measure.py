"""The measure behind "share of the domain volume".

Without relations the domain is the observation box and a cell's share is its volume fraction.
With a relation the domain is a thin set (the circle cos²θ + sin²θ = 1 is a curve in the
(cos θ, sin θ) plane), and box volume would weigh a coarse cell that the curve merely crosses like
a cell full of states. So, when two observations are an angle's cosine and sine
(:func:`angle_pair`), a cell's share is the fraction of the *angle* range its (cos, sin)
rectangle holds (arc length / 2π, exact) times its volume fraction in the other dims: the share of
the domain in the coordinates the environment's state lives in (θ, θ̇ for pendulum). Other
relations fall back to box volume (said in the result).

>>> round(arc_fraction(0.0, 1.0, 0.0, 1.0), 6)  # the first quadrant
0.25
>>> round(arc_fraction(-1.0, 1.0, -1.0, 1.0), 6)
1.0
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from sdab_verify.spec import Spec

TWO_PI = 2 * math.pi


def angle_pair(spec: Spec) -> tuple[int, int] | None:
    """(cos index, sin index) when a relation is c² + s² - 1 for two observations, else None.

    The cosine is the one whose name starts with ``cos`` (else the first of the two).
    """
    import sympy as sp

    for rel in spec.relations:
        for (i, c), (j, s) in itertools.combinations(enumerate(spec.symbols), 2):
            if sp.expand(rel - (c**2 + s**2 - 1)) == 0:
                return (j, i) if str(s).startswith("cos") and not str(c).startswith("cos") else (i, j)
    return None


def _wrap(a: float, b: float) -> list[tuple[float, float]]:
    """Pieces of the angle interval [a, b] (b - a <= 2π) inside [-π, π)."""
    if b - a >= TWO_PI:
        return [(-math.pi, math.pi)]
    shift = math.floor((a + math.pi) / TWO_PI) * TWO_PI
    a, b = a - shift, b - shift
    if b <= math.pi:
        return [(a, b)]
    return [(a, math.pi), (-math.pi, b - TWO_PI)]


def _cos_set(c0: float, c1: float) -> list[tuple[float, float]]:
    """Angles θ in [-π, π) with cos θ in [c0, c1]: |θ| in [arccos c1, arccos c0]."""
    c0, c1 = max(c0, -1.0), min(c1, 1.0)
    if c0 > c1:
        return []
    outer, inner = math.acos(c0), math.acos(c1)
    return [(-outer, -inner), (inner, outer)]


def arc_fraction(c0: float, c1: float, s0: float, s1: float) -> float:
    """Fraction of the unit circle with cos θ in [c0, c1] and sin θ in [s0, s1] (exact up to float64)."""
    A = _cos_set(c0, c1)
    # sin θ = cos(θ - π/2): θ - π/2 in the cos-set of [s0, s1]
    B = [p for a, b in _cos_set(s0, s1) for p in _wrap(a + math.pi / 2, b + math.pi / 2)]
    total = 0.0
    for a0, a1 in A:
        for b0, b1 in B:
            total += max(0.0, min(a1, b1) - max(a0, b0))
    # A's two pieces touch at θ = 0 or ±π for full ranges; overlaps counted once since pieces are disjoint
    return min(1.0, total / TWO_PI)


class Measure:
    """Share of the domain held by a box (see the module docstring).

    :param spec: the spec (domain box, relations).
    """

    def __init__(self, spec: Spec) -> None:
        self.lo = np.asarray(spec.obs_low, dtype=np.float64)
        self.hi = np.asarray(spec.obs_high, dtype=np.float64)
        self.width = np.where(self.hi > self.lo, self.hi - self.lo, 1.0)
        self.pair = angle_pair(spec)
        self.kind = "angle" if self.pair else "box volume"
        if self.pair is not None:  # the angle's share of a box only counts the parts of the circle inside the domain
            ci, si = self.pair
            self._angle_total = arc_fraction(self.lo[ci], self.hi[ci], self.lo[si], self.hi[si])

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> float:
        width = np.where(self.hi > self.lo, hi - lo, 1.0)
        frac = width / self.width
        if self.pair is None:
            return float(np.prod(frac))
        ci, si = self.pair
        rest = [k for k in range(lo.size) if k not in self.pair]
        angle = arc_fraction(lo[ci], hi[ci], lo[si], hi[si]) / max(self._angle_total, 1e-300)
        return float(angle * np.prod(frac[rest])) if rest else float(angle)
