"""pendulum-avoid: the paper's "Avoiding One Side" bounds (Appendix B.1, A.1/A.2), corrected.

Pendulum-v1 observation [cos θ, sin θ, θ̇], θ = 0 upright, torque a ∈ [-2, 2]; "right" is
sin θ < 0 (the same convention as pendulum-stabilize: a positive torque moves the pendulum
towards sin θ > 0 near the top, a negative torque does so near the bottom).

Corrections w.r.t. the printed formula (verbatim: bounds/paper_as_printed/pendulum_avoid.py):

1. A.2 denominators. The printed a_L A.2 term has the garbled denominator "if RightTop(s)" and the
   a_U A.2 term divides by θ̇_M. We use θ_T for both: max{sin θ, -θ_T} ∈ [-θ_T, θ_T) inside the
   Right predicates, so dividing by θ_T maps it onto [-1, 1) and the term onto the full torque
   range (2-ε)·[-1, 1) -- the same normalization as S.2 of pendulum-stabilize. Dividing an angle
   term by the angular-velocity limit θ̇_M is dimensionally inconsistent and would shrink the
   avoidance push to |a| < 0.1.
2. "max{ / min{ over the active cases" with no 'else' case: when no case is active the paper
   leaves the bound undefined. We take the environment's static bound as the always-active
   neutral case (a_L = max{-2, active cases}, a_U = min{2, active cases}), which is the
   reading under which "max of the active cases" is a total function.

Anchor a_0 = 0 is NOT feasible everywhere (e.g. RightTop with sin θ > 0 forces a_L > 0).
Declared domain: Pendulum-v1's observation_space box, plus cos²θ + sin²θ = 1.
"""
import sympy as sp

from sdab_verify.spec import Spec

cos_theta, sin_theta, theta_dot = sp.symbols("cos_theta sin_theta theta_dot", real=True)
eps, theta_T, theta_dot_T, theta_dot_M = sp.symbols("epsilon theta_T theta_dot_T theta_dot_M")

RightTop = sp.And(sin_theta < theta_T, cos_theta > 0)
RightBottom = sp.And(sin_theta < theta_T, cos_theta <= 0)
Right = sp.Or(RightTop, RightBottom)
FastNeg = theta_dot < -theta_dot_T
FastPos = theta_dot > theta_dot_T

slowdown_L = (2 - eps) * (2 * sp.Min(-theta_dot, theta_dot_M) / theta_dot_M - 1)    # A.1
avoid_L = (2 - eps) * sp.Max(sin_theta, -theta_T) / theta_T                          # A.2
slowdown_U = (-2 + eps) * (2 * sp.Min(theta_dot, theta_dot_M) / theta_dot_M - 1)    # A.1
avoid_U = (-2 + eps) * sp.Max(sin_theta, -theta_T) / theta_T                         # A.2

# max/min over the active cases; the static action bound is the always-active neutral case
a_L = sp.Max(-2,
             sp.Piecewise((slowdown_L, sp.And(RightTop, FastNeg)), (-2, True)),
             sp.Piecewise((avoid_L, RightTop), (-2, True)))
a_U = sp.Min(2,
             sp.Piecewise((slowdown_U, sp.And(RightBottom, FastPos)), (2, True)),
             sp.Piecewise((avoid_U, RightBottom), (2, True)))

SPEC = Spec(
    name="pendulum-avoid",
    env_id="Pendulum-v1",
    description="Appendix B.1 'Avoiding One Side': slow the pendulum down when it approaches the "
                "right side fast (A.1) and push it away from the right side (A.2).",
    obs=[cos_theta, sin_theta, theta_dot],
    obs_low=[-1.0, -1.0, -8.0],
    obs_high=[1.0, 1.0, 8.0],
    act_low=[-2.0],
    act_high=[2.0],
    parameters={eps: 0.1, theta_T: 0.3, theta_dot_T: 0, theta_dot_M: 6},
    predicates={"RightTop": RightTop, "RightBottom": RightBottom, "Right": Right,
                "FastNeg": FastNeg, "FastPos": FastPos},
    lower=[a_L],
    upper=[a_U],
    anchor=[0],
    relations=[cos_theta**2 + sin_theta**2 - 1],
)
