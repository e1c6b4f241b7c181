"""highway-braking-rss: highway-braking with the RSS safe distance (response time ρ) instead of (4).

Responsibility-Sensitive Safety (Shalev-Shwartz et al., 2017), safe longitudinal distance of a rear
vehicle (speed v_r) behind a front vehicle (speed v_f):
    d_min = [ v_r ρ + ½ a_max ρ² + (v_r + ρ a_max)² / (2 b_min) − v_f² / (2 b_max) ]₊
(the rear car may accelerate with up to a_max during its response time ρ and then brakes with at
least b_min; the front car brakes with at most b_max). The criterion replacing (4) is
    Δx − Δx_SAFE > d_min,
which for ρ = 0 and b_min = b_max = b is exactly (4): [v_r²/2b − v_f²/2b]₊ < Δx − Δx_SAFE ⇔
Δx > Δx_SAFE and Δx + v_f²/2b − v_r²/2b > Δx_SAFE (the sympy proof is in proofs/; the test
suite also checks that this spec with those values gives highway-braking's bounds).

Speed bound (ego as rear vehicle): the largest v_r with d_min ≤ D, D = Δx − Δx_SAFE + v_f²/2b_max,
solves the quadratic in u = v_r + ρ a_max:
    v_U = sqrt(b_min² ρ² + b_min a_max ρ² + 2 b_min D) − ρ (b_min + a_max),
clamped: radicand at 0 and v_U at 0 (where even standing still is not enough the ego must stop).
For ρ = 0 and b_min = b_max = b this is sqrt(v_f² + 2b(Δx − Δx_SAFE)) clamped, highway-braking's.

The formulas are ``sdab_verify.proofs.rss.rss_safe_distance`` (the bracket, before [·]₊) and
``rss_speed_bound_terms`` ((R, c) of v_U = sqrt(R) − c), imported so that the proofs R1-R5 of
``sdab prove`` and this spec evaluate one formula.

Everything else (vehicle selection, overlap, lateral construction, anchors, domain) is
highway-braking's ``build`` -- see bounds/highway_braking.py.

Parameters: ρ = 0.5 s covers the 0.2 s decision period plus the speed controller's lag
(time constant 0.6 s, saturating at b once v − v_ref ≥ 3.6 m/s); a_max = 3 m/s² is the largest
acceleration of any vehicle in sdab/Highway-v0 (IDM COMFORT_ACC_MAX, the ego's clip); b_max = 6 m/s²
the largest braking (IDM ACC_MAX, the ego's clip); b_min = 5 m/s² leaves 1 m/s² of the ego's (and
IDM's) 6 m/s² for controller imperfection.
"""
from __future__ import annotations

import sympy as sp

from sdab_verify.bounds.highway_braking import PARAMETERS, build
from sdab_verify.proofs.rss import rss_safe_distance, rss_speed_bound_terms

RSS_PARAMETERS = {
    "rho": 0.5,  # response time [s]
    "a_accel": 3.0,  # max acceleration during the response [m/s^2]
    "b_min": 5.0,  # min braking of the rear vehicle [m/s^2]
    "b_max": 6.0,  # max braking of the front vehicle [m/s^2]
}


def rss_criterion(gap: sp.Expr, v_lead: sp.Expr, v_follow: sp.Expr, p: dict) -> sp.Basic:
    """Δx − Δx_SAFE > [d_min(v_follow, v_lead)]₊ (the RSS bracket is proofs/rss.py's, the one formula)."""
    d_min = rss_safe_distance(v_follow, v_lead, p["rho"], p["a_accel"], p["b_min"], p["b_max"])
    return gap - p["dx_safe"] > sp.Max(0, d_min)


def rss_speed_bound(gap: sp.Expr, v_lead: sp.Expr, p: dict) -> sp.Expr:
    """Largest rear speed with d_min ≤ Δx − Δx_SAFE, v_U = sqrt(R) − c, radicand and v_U clamped at 0.

    (R, c) are proofs/rss.py's ``rss_speed_bound_terms`` (obligation R5 proves them exact).
    """
    radicand, offset = rss_speed_bound_terms(v_lead, gap - p["dx_safe"], p["rho"], p["a_accel"],
                                             p["b_min"], p["b_max"])
    return sp.Max(0, sp.sqrt(sp.Max(0, radicand)) - offset)


PARAMETERS_RSS = {**{k: v for k, v in PARAMETERS.items() if k != "b"}, **RSS_PARAMETERS}

SPEC = build(
    name="highway-braking-rss",
    criterion=rss_criterion,
    speed_bound=rss_speed_bound,
    parameters=PARAMETERS_RSS,
    description="highway-braking with the RSS safe distance (response time, max acceleration during "
                "the response, min/max braking) in place of the braking criterion (4).",
)
