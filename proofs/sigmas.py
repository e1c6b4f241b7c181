"""The rescalers the proofs are about, assembled from ``sdab_verify.rescale``'s formula functions.

Every function here only *calls* the code's pure-arithmetic formulas (looked up on the module at
call time, so a monkeypatched or edited formula is what gets proved) and works for sympy symbols,
z3 reals and Python ``Fraction`` alike. ρ = (x_L, x_0, x_U, y_L, y_0, y_U); P ρ swaps x and y.

σ_hyp is proved in the printed rational form y_0 + p t / (q t + r), t = x - x_0, with (p, q, r)
from ``rescale.hyp_terms`` (any common factor of p, q, r cancels). The code may *evaluate* σ_hyp in
another algebraically equal form (``hyp_formula``, chosen for floating-point monotonicity) and take
gradients from a third (``hyp_formula_rational``); obligation C1 proves those equal this one, so
O1-O7 apply to what the code computes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sdab_verify import rescale as R


def swap(rho: tuple) -> tuple:
    """P ρ: (y_L, y_0, y_U, x_L, x_0, x_U)."""
    xl, x0, xu, yl, y0, yu = rho
    return (yl, y0, yu, xl, x0, xu)


def lin(x: Any, rho: tuple) -> Any:
    """σ_lin(x; ρ) = ``rescale.lin_formula``."""
    xl, _, xu, yl, _, yu = rho
    return R.lin_formula(x, xl, xu, yl, yu)


def pwl_lower(x: Any, rho: tuple) -> Any:
    """σ_pwl on x < x_0: the line through (x_0, y_0) and (x_L, y_L), ``rescale.pwl_branch``."""
    xl, x0, _, yl, y0, _ = rho
    return R.pwl_branch(x, x0, y0, xl, yl)


def pwl_upper(x: Any, rho: tuple) -> Any:
    """σ_pwl on x >= x_0: the line through (x_0, y_0) and (x_U, y_U), ``rescale.pwl_branch``."""
    _, x0, xu, _, y0, yu = rho
    return R.pwl_branch(x, x0, y0, xu, yu)


def pwl(x: Any, rho: tuple, ite: Callable[[Any, Any, Any], Any]) -> Any:
    """σ_pwl with the paper's branch convention (x >= x_0 upper); ``ite`` is if-then-else."""
    return ite(x >= rho[1], pwl_upper(x, rho), pwl_lower(x, rho))


def hyp_den(x: Any, rho: tuple) -> Any:
    """q (x - x_0) + r, the denominator of σ_hyp's rational form."""
    _, q, r = R.hyp_terms(*rho)
    return q * (x - rho[1]) + r


def hyp(x: Any, rho: tuple) -> Any:
    """σ_hyp(x; ρ) = y_0 + p t / (q t + r), (p, q, r) = ``rescale.hyp_terms(ρ)``."""
    p, q, r = R.hyp_terms(*rho)
    t = x - rho[1]
    return rho[4] + p * t / (q * t + r)


def python_ite(cond: Any, a: Any, b: Any) -> Any:
    """if-then-else for exact numbers (Fraction): the branch is chosen by the comparison."""
    return a if cond else b


def exact(method: str, x: Any, rho: tuple) -> Any:
    """σ_method(x; ρ) in exact arithmetic (``Fraction`` inputs), σ_hyp's value y_0 at x_0 included."""
    if method == "lin":
        return lin(x, rho)
    if method == "pwl":
        return pwl(x, rho, python_ite)
    return hyp(x, rho)
