"""The project's shared vocabulary: one definition of each, imported everywhere.

* rescaler names -- :data:`RESCALERS` (the σ's of the paper plus the clip baseline) and
  :data:`SIGMAS` (the three bijections);
* verdicts -- :data:`PROVED`, :data:`COUNTEREXAMPLE`, :data:`UNKNOWN` for anything that
  decides an obligation (prove, check, verify); :data:`PASS` / :data:`FAIL` for anything
  that judges evidence (audit, certify, the pytest plugin);
* strict JSON -- :func:`json_safe` / :func:`from_json_safe` and :func:`dumps`: non-finite
  floats are the strings ``"nan"``, ``"inf"``, ``"-inf"``; no ``NaN`` literal is ever written;
* :func:`versions` -- the package versions recorded in certificates, metadata and reports;
* :func:`margin` -- the one sign convention for margins (see :data:`MARGIN`).

MARGIN: the margin of an executed action ``a`` to its bounds ``[a_L, a_U]`` (per action dim) is
``max(a_L - a, a - a_U)``: ``> 0`` is by how much ``a`` is outside its bounds (a violation), ``<= 0``
inside (``0``: on a bound, allowed). A NaN or infinite action, a NaN bound, and bounds that are
``(-inf, inf)`` give ``+inf`` (a violation: such a step is never evidence of being inside). The
monitor, the traces, the audit's report (``report.json``, ``report.md``, ``margins.png``),
``worst_margin`` metadata and certificates all use it.

>>> dumps({"x": float("nan"), "y": [1.0, float("-inf")]})
'{"x": "nan", "y": [1.0, "-inf"]}'
>>> from_json_safe(json_safe(float("inf")))
inf
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any, Final, Literal

#: σ_lin, σ_pwl, σ_hyp of the paper, in the paper's order.
SIGMAS: Final[tuple[str, ...]] = ("lin", "pwl", "hyp")
#: every rescaler the toolkit runs: the three σ's and the clip baseline (not a bijection).
RESCALERS: Final[tuple[str, ...]] = (*SIGMAS, "clip")
Rescaler = Literal["lin", "pwl", "hyp", "clip"]

#: verdicts of a decision procedure (an obligation, a cell, a rescaler proof).
PROVED: Final = "proved"
COUNTEREXAMPLE: Final = "counterexample"
UNKNOWN: Final = "unknown"
VERDICTS: Final[tuple[str, ...]] = (PROVED, COUNTEREXAMPLE, UNKNOWN)
Verdict = Literal["proved", "counterexample", "unknown"]

#: verdicts of a judgement on evidence (an audit, a certify check, a plugin test).
PASS: Final = "pass"
FAIL: Final = "fail"

_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float as ``"nan"``/``"inf"``/``"-inf"`` and numpy scalars,
    arrays and tuples turned into plain JSON types, recursively."""
    if isinstance(value, float) or type(value).__module__ == "numpy":
        if hasattr(value, "tolist"):
            value = value.tolist()
        if isinstance(value, list):
            return [json_safe(v) for v in value]
        if isinstance(value, float) and not math.isfinite(value):
            return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return value
    if isinstance(value, dict):
        return {str(k) if not isinstance(k, str) else k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def from_json_safe(value: Any) -> Any:
    """Inverse of :func:`json_safe` on non-finite numbers (the strings become floats again)."""
    if isinstance(value, str) and value in _NON_FINITE:
        return _NON_FINITE[value]
    if isinstance(value, dict):
        return {k: from_json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_json_safe(v) for v in value]
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """Strict JSON text of ``value`` (through :func:`json_safe`; ``allow_nan=False`` always)."""
    kwargs["allow_nan"] = False
    return json.dumps(json_safe(value), **kwargs)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-strict JSON constant {name!r}")


def loads_strict(text: str | bytes) -> Any:
    """Parse JSON, refusing ``NaN``/``Infinity`` literals (what every file we write must pass)."""
    return json.loads(text, parse_constant=_reject_constant)


#: the margin sign convention, in words (the module docstring has the full definition)
MARGIN: Final = "max(a_L - a, a - a_U): > 0 outside the bounds by that much, <= 0 inside (0: on a bound)"


def margin(low: float, a: float, high: float) -> float:
    """The margin ``max(low - a, a - high)`` of one action component (see :data:`MARGIN`).

    Python floats: exact for every float32 and float64 input. NaN anywhere, an infinite action
    and the bounds ``(-inf, inf)`` give ``inf`` (a violation).

    >>> margin(-1.0, 0.5, 1.0), margin(-1.0, 1.5, 1.0), margin(0.0, 0.0, 1.0)
    (-0.5, 0.5, 0.0)
    >>> margin(-1.0, float("nan"), 1.0)
    inf
    """
    below, above = low - a, a - high
    if below != below or above != above:  # NaN: Python's max() would drop it depending on order
        return math.inf
    worst = below if below >= above else above
    return worst if -math.inf < worst < math.inf else math.inf  # -inf: the bounds are (-inf, inf)


#: distributions recorded wherever versions are recorded (missing ones are ``None``).
RECORDED_DISTRIBUTIONS: Final[tuple[str, ...]] = (
    "sdab-verify",
    "numpy",
    "scipy",
    "torch",
    "gymnasium",
    "stable-baselines3",
    "highway-env",
    "hypothesis",
    "sympy",
    "z3-solver",
    "cvxpy",
    "rerun-sdk",
    "maraboupy",
    "ray",
)


def versions() -> dict[str, str | None]:
    """Python and package versions, from installed metadata (imports nothing heavy)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": sys.version.split()[0]}
    for dist in RECORDED_DISTRIBUTIONS:
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = None
    return out
