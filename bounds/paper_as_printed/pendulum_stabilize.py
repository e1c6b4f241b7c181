"""pendulum-stabilize-as-printed: Appendix B.1 "Aiding Stabilization", transcribed verbatim.

a_L(s) = 2-ε                      if Upward(s) ∧ FastNeg(s)      (S.1)
         -(2-ε)·sin(θ)/θ_T        if UpwardRight(s) ∧ Slow(s)    (S.2)
         -2                       else
a_U(s) = -2+ε                     if Upward(s) ∧ FastPos(s)      (S.1)
         (-2+ε)·sin(θ)/θ_T        if UpwardLeft(s) ∧ Slow(s)     (S.2)
         2                        else
UpwardLeft = cos θ > 0 ∧ 0 ≤ sin θ < θ_T;  UpwardRight = cos θ > 0 ∧ -θ_T < sin θ ≤ 0;
Upward = UpwardLeft ∨ UpwardRight; FastNeg = θ̇ < -θ̇_T; FastPos = θ̇ > θ̇_T;
Slow = ¬FastNeg ∧ ¬FastPos; ε = 0.1, θ_T = 0.3, θ̇_T = 0.3.

The printed formula is consistent; the corrected spec (bounds/pendulum_stabilize.py) is identical.
The paper's anchor choice a_0 = 0 (Fig. 3/5) is declared here as well.
"""
import sympy as sp

from sdab_verify.spec import Spec

cos_theta, sin_theta, theta_dot = sp.symbols("cos_theta sin_theta theta_dot", real=True)
eps, theta_T, theta_dot_T = sp.symbols("epsilon theta_T theta_dot_T")

UpwardLeft = sp.And(cos_theta > 0, 0 <= sin_theta, sin_theta < theta_T)
UpwardRight = sp.And(cos_theta > 0, -theta_T < sin_theta, sin_theta <= 0)
Upward = sp.Or(UpwardLeft, UpwardRight)
FastNeg = theta_dot < -theta_dot_T
FastPos = theta_dot > theta_dot_T
Slow = sp.And(sp.Not(FastNeg), sp.Not(FastPos))

SPEC = Spec(
    name="pendulum-stabilize-as-printed",
    env_id="Pendulum-v1",
    description="Appendix B.1 'Aiding Stabilization' exactly as printed.",
    obs=[cos_theta, sin_theta, theta_dot],
    obs_low=[-1.0, -1.0, -8.0],
    obs_high=[1.0, 1.0, 8.0],
    act_low=[-2.0],
    act_high=[2.0],
    parameters={eps: 0.1, theta_T: 0.3, theta_dot_T: 0.3},
    predicates={"UpwardLeft": UpwardLeft, "UpwardRight": UpwardRight, "Upward": Upward,
                "FastNeg": FastNeg, "FastPos": FastPos, "Slow": Slow},
    lower=[sp.Piecewise((2 - eps, sp.And(Upward, FastNeg)),
                        (-(2 - eps) * sin_theta / theta_T, sp.And(UpwardRight, Slow)),
                        (-2, True))],
    upper=[sp.Piecewise((-2 + eps, sp.And(Upward, FastPos)),
                        ((-2 + eps) * sin_theta / theta_T, sp.And(UpwardLeft, Slow)),
                        (2, True))],
    anchor=[0],
    relations=[cos_theta**2 + sin_theta**2 - 1],
)
