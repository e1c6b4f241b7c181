"""The paper's formulas (§3.2 and Appendix A of ``shared/paper.md``), transcribed exactly as printed.

Notation as Appendix A: ã → x, a → y, so ρ = (x_L, x_0, x_U, y_L, y_0, y_U). Every function is
pure arithmetic (sympy symbols and z3 reals both evaluate it). Where a printed formula fails, the
corrected one sits next to it under a ``corrected_`` name, and :data:`DECOMPOSITIONS` (used by
obligation O6) takes the corrected forms; :data:`PRINTED_DECOMPOSITIONS` keeps the printed ones for
the audit. Nothing is fixed silently: the audit (:mod:`proofs.audit`) decides each printed form.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

# --------------------------------------------------------------------------------------------
# §3.2, the three rescalers as printed
# --------------------------------------------------------------------------------------------


def printed_sigma_lin(x: Any, rho: tuple) -> Any:
    """§3.2: σ_lin(ã) = a_L + (a_U - a_L) / (ã_U - ã_L) · (ã - ã_L)."""
    xl, _, xu, yl, _, yu = rho
    return yl + (yu - yl) / (xu - xl) * (x - xl)


def printed_sigma_pwl_lower(x: Any, rho: tuple) -> Any:
    """§3.2: σ_pwl(ã) = a_0 + (a_L - a_0) / (ã_L - ã_0) · (ã - ã_0) for ã < ã_0."""
    xl, x0, _, yl, y0, _ = rho
    return y0 + (yl - y0) / (xl - x0) * (x - x0)


def printed_sigma_pwl_upper(x: Any, rho: tuple) -> Any:
    """§3.2: σ_pwl(ã) = a_0 + (a_U - a_0) / (ã_U - ã_0) · (ã - ã_0) for ã >= ã_0."""
    _, x0, xu, _, y0, yu = rho
    return y0 + (yu - y0) / (xu - x0) * (x - x0)


def printed_hyp_pqr(rho: tuple) -> tuple[Any, Any, Any]:
    """§3.2: p, q, r of σ_hyp."""
    xl, x0, xu, yl, y0, yu = rho
    p = (yl - y0) * (yu - y0) * (xu - xl)
    q = (yl - y0) * (xu - x0) - (yu - y0) * (xl - x0)
    r = (xl - x0) * (xu - x0) * (yu - yl)
    return p, q, r


def printed_sigma_hyp(x: Any, rho: tuple) -> Any:
    """§3.2: σ_hyp(ã) = a_0 + p (ã - ã_0) / (q (ã - ã_0) + r)."""
    p, q, r = printed_hyp_pqr(rho)
    return rho[4] + p * (x - rho[1]) / (q * (x - rho[1]) + r)


# --------------------------------------------------------------------------------------------
# Appendix A: Lemma 1 and the decompositions σ = τ_y + σ_y f(σ_x x + τ_x)
# --------------------------------------------------------------------------------------------
def identity_f(z: Any) -> Any:
    """The involution f(x) = x."""
    return z


def reciprocal_f(z: Any) -> Any:
    """The involution f(x) = 1 / x."""
    return 1 / z


def m(x: Any, theta: tuple, f: Callable[[Any], Any]) -> Any:
    """Lemma 1: m(x; τ_y, σ_y, τ_x, σ_x) = τ_y + σ_y f(σ_x x + τ_x)."""
    tau_y, sigma_y, tau_x, sigma_x = theta
    return tau_y + sigma_y * f(sigma_x * x + tau_x)


def lemma1_inverse_params(theta: tuple) -> tuple:
    """Lemma 1 as printed: m⁻¹(y; θ) = m(y; -τ_x/σ_x, 1/σ_x, -τ_y/σ_y, 1/σ_y)."""
    tau_y, sigma_y, tau_x, sigma_x = theta
    return (-tau_x / sigma_x, 1 / sigma_x, -tau_y / sigma_y, 1 / sigma_y)


def lemma1_proof_line(y: Any, theta: tuple, f: Callable[[Any], Any]) -> Any:
    """Lemma 1's proof, first line: m⁻¹(y) = (1/σ_x) f⁻¹((y - τ_y)/σ_y) - τ_x/σ_x (f⁻¹ = f)."""
    tau_y, sigma_y, tau_x, sigma_x = theta
    return 1 / sigma_x * f((y - tau_y) / sigma_y) - tau_x / sigma_x


def lin_params(rho: tuple) -> tuple:
    """App. A σ_lin: τ_y = y_L, σ_y = y_U - y_L, τ_x = -x_L / (x_U - x_L), σ_x = 1 / (x_U - x_L)."""
    xl, _, xu, yl, _, yu = rho
    return (yl, yu - yl, -xl / (xu - xl), 1 / (xu - xl))


def pwl_lower_params(rho: tuple) -> tuple:
    """App. A σ_pwl,L: τ_y = y_0, σ_y = y_L - y_0, τ_x = -x_0 / (x_L - x_0), σ_x = 1 / (x_L - x_0)."""
    xl, x0, _, yl, y0, _ = rho
    return (y0, yl - y0, -x0 / (xl - x0), 1 / (xl - x0))


def pwl_upper_params(rho: tuple) -> tuple:
    """App. A σ_pwl,U: τ_y = y_0, σ_y = y_U - y_0, τ_x = -x_0 / (x_U - x_0), σ_x = 1 / (x_U - x_0)."""
    _, x0, xu, _, y0, yu = rho
    return (y0, yu - y0, -x0 / (xu - x0), 1 / (xu - x0))


def hyp_D(rho: tuple) -> Any:
    """The common denominator of τ_y, σ_y: (y_U - y_0)(x_L - x_0) - (y_L - y_0)(x_U - x_0)."""
    xl, x0, xu, yl, y0, yu = rho
    return (yu - y0) * (xl - x0) - (yl - y0) * (xu - x0)


def hyp_tau_y(rho: tuple) -> Any:
    """App. A σ_hyp τ_y, as printed."""
    xl, x0, xu, yl, y0, yu = rho
    return ((yu - y0) * (xl - x0) * yl - (yl - y0) * (xu - x0) * yu) / hyp_D(rho)


def printed_hyp_sigma_y(rho: tuple) -> Any:
    """App. A σ_hyp σ_y, as printed: (y_U - y_0)(y_L - y_0)(y_U - y_0) / D."""
    xl, x0, xu, yl, y0, yu = rho
    return (yu - y0) * (yl - y0) * (yu - y0) / hyp_D(rho)


def corrected_hyp_sigma_y(rho: tuple) -> Any:
    """σ_hyp σ_y corrected: the third factor is (y_U - y_L), not (y_U - y_0)."""
    xl, x0, xu, yl, y0, yu = rho
    return (yu - y0) * (yl - y0) * (yu - yl) / hyp_D(rho)


def hyp_tau_x(rho: tuple) -> Any:
    """App. A σ_hyp τ_x, as printed."""
    xl, x0, xu, yl, y0, yu = rho
    return ((yu - y0) * (xl - x0) * xu - (yl - y0) * (xu - x0) * xl) / ((xu - x0) * (xl - x0) * (xu - xl))


def hyp_sigma_x(rho: tuple) -> Any:
    """App. A σ_hyp σ_x, as printed."""
    xl, x0, xu, yl, y0, yu = rho
    return -hyp_D(rho) / ((xu - x0) * (xl - x0) * (xu - xl))


def printed_hyp_params(rho: tuple) -> tuple:
    return (hyp_tau_y(rho), printed_hyp_sigma_y(rho), hyp_tau_x(rho), hyp_sigma_x(rho))


def corrected_hyp_params(rho: tuple) -> tuple:
    return (hyp_tau_y(rho), corrected_hyp_sigma_y(rho), hyp_tau_x(rho), hyp_sigma_x(rho))


#: decomposition name -> (parameter function, involution); the *corrected* forms, used by O6
DECOMPOSITIONS: dict[str, tuple[Callable, Callable]] = {
    "lin": (lin_params, identity_f),
    "pwl,L": (pwl_lower_params, identity_f),
    "pwl,U": (pwl_upper_params, identity_f),
    "hyp": (corrected_hyp_params, reciprocal_f),
}

#: the same, exactly as printed (the audit decides each)
PRINTED_DECOMPOSITIONS: dict[str, tuple[Callable, Callable]] = {
    "lin": (lin_params, identity_f),
    "pwl,L": (pwl_lower_params, identity_f),
    "pwl,U": (pwl_upper_params, identity_f),
    "hyp": (printed_hyp_params, reciprocal_f),
}

PARAM_NAMES = ("τ_y", "σ_y", "τ_x", "σ_x")

#: the printed text of each decomposition parameter (for the audit table)
PRINTED_TEXT: dict[str, tuple[str, str, str, str]] = {
    "lin": ("y_L", "y_U - y_L", "-x_L / (x_U - x_L)", "1 / (x_U - x_L)"),
    "pwl,L": ("y_0", "y_L - y_0", "-x_0 / (x_L - x_0)", "1 / (x_L - x_0)"),
    "pwl,U": ("y_0", "y_U - y_0", "-x_0 / (x_U - x_0)", "1 / (x_U - x_0)"),
    "hyp": (
        "((y_U-y_0)(x_L-x_0) y_L - (y_L-y_0)(x_U-x_0) y_U) / D",
        "(y_U-y_0)(y_L-y_0)(y_U-y_0) / D",
        "((y_U-y_0)(x_L-x_0) x_U - (y_L-y_0)(x_U-x_0) x_L) / ((x_U-x_0)(x_L-x_0)(x_U-x_L))",
        "-D / ((x_U-x_0)(x_L-x_0)(x_U-x_L))",
    ),
}

#: corrected text where the printed parameter fails
CORRECTED_TEXT: dict[tuple[str, int], str] = {
    ("hyp", 1): "(y_U-y_0)(y_L-y_0)(y_U-y_L) / D",
}

HYP_D_TEXT = "D = (y_U-y_0)(x_L-x_0) - (y_L-y_0)(x_U-x_0)"
