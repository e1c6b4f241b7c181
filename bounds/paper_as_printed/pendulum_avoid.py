"""pendulum-avoid-as-printed: Appendix B.1 "Avoiding One Side", transcribed as printed.

a_L(s) = max{ (2-ε)(2·min{-θ̇, θ̇_M}/θ̇_M - 1)   if RightTop(s) ∧ FastNeg(s)    (A.1)
              (2-ε)·max{sin θ, -θ_T} / [garbled: "if RightTop(s)"]   if RightTop(s)   (A.2)
a_U(s) = min{ (-2+ε)(2·min{θ̇, θ̇_M}/θ̇_M - 1)  if RightBottom(s) ∧ FastPos(s) (A.1)
              (-2+ε)·max{sin θ, -θ_T} / θ̇_M   if RightBottom(s)                 (A.2)
RightTop = sin θ < θ_T ∧ cos θ > 0; RightBottom = sin θ < θ_T ∧ cos θ ≤ 0;
Right = RightTop ∨ RightBottom (defined, never used); FastNeg/FastPos as in B.1 with θ̇_T = 0;
ε = 0.1, θ_T = 0.3, θ̇_T = 0, θ̇_M = 6. "max{/min{ denote taking the max/min of the active cases."

Transcription choices (only where the print cannot be executed literally):
* the a_L A.2 denominator is unreadable ("if RightTop(s)" is printed in its place); we use the
  one legible denominator of the twin a_U A.2 term, θ̇_M;
* max{/min{ over the active cases, and no 'else': a bound is undefined (NaN, a well-definedness
  counterexample) where none of its cases is active -- a_L outside RightTop, a_U outside
  RightBottom, so no state has both bounds defined.
Corrected version: bounds/pendulum_avoid.py.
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

A1_L = (2 - eps) * (2 * sp.Min(-theta_dot, theta_dot_M) / theta_dot_M - 1)
A2_L = (2 - eps) * sp.Max(sin_theta, -theta_T) / theta_dot_M
A1_U = (-2 + eps) * (2 * sp.Min(theta_dot, theta_dot_M) / theta_dot_M - 1)
A2_U = (-2 + eps) * sp.Max(sin_theta, -theta_T) / theta_dot_M

SPEC = Spec(
    name="pendulum-avoid-as-printed",
    env_id="Pendulum-v1",
    description="Appendix B.1 'Avoiding One Side' as printed (max/min over active cases, no else).",
    obs=[cos_theta, sin_theta, theta_dot],
    obs_low=[-1.0, -1.0, -8.0],
    obs_high=[1.0, 1.0, 8.0],
    act_low=[-2.0],
    act_high=[2.0],
    parameters={eps: 0.1, theta_T: 0.3, theta_dot_T: 0, theta_dot_M: 6},
    predicates={"RightTop": RightTop, "RightBottom": RightBottom, "Right": Right,
                "FastNeg": FastNeg, "FastPos": FastPos},
    # max{ over active cases: both active on RightTop ∧ FastNeg, only A.2 on the rest of RightTop
    lower=[sp.Piecewise((sp.Max(A1_L, A2_L), sp.And(RightTop, FastNeg)), (A2_L, RightTop))],
    upper=[sp.Piecewise((sp.Min(A1_U, A2_U), sp.And(RightBottom, FastPos)), (A2_U, RightBottom))],
    anchor=[0],
    relations=[cos_theta**2 + sin_theta**2 - 1],
)
