"""lunar-stabilize-as-printed: Appendix B.2 stabilizing bounds, transcribed as printed.

a_L,1 = ε if v > v_T else -1;            a_U,1 = 1
a_L,2 = 0.5+ε if TiltLeft ∧ ¬SpinRight else -1
a_U,2 = -0.5-ε if TiltRight ∧ ¬SpinLeft else -1        <- printed "else -1"
TiltLeft = θ > θ_T; SpinLeft = θ̇ > θ̇_T; TiltRight = θ < -θ_T; SpinLeft = θ̇ < -θ̇_T (sic: twice)
ε = 0.01, v_T = 0.2, θ_T = 0.2, θ̇_T = 0.12.

Transcription choices: SpinRight is used but never defined; the second "SpinLeft" (printed in
the TiltRight column) is taken as SpinRight, the first as SpinLeft. The observation mapping
(v = -obs[3], θ = obs[4], θ̇ = obs[5]) is the measured one of bounds/lunar_stabilize.py, which
is the corrected version (else 1).
"""
import sympy as sp

from sdab_verify.spec import Spec

x, y, vx, vy, angle, angular_vel, leg1, leg2 = sp.symbols(
    "x y vx vy angle angular_vel leg1 leg2", real=True)
eps, v_T, theta_T, theta_dot_T = sp.symbols("epsilon v_T theta_T theta_dot_T")
v, theta, theta_dot = -vy, angle, angular_vel

TiltLeft = theta > theta_T
SpinLeft = theta_dot > theta_dot_T
TiltRight = theta < -theta_T
SpinLeft_second = theta_dot < -theta_dot_T    # printed "SpinLeft" again; used as SpinRight

TWO_PI_F32 = 6.2831854820251465

SPEC = Spec(
    name="lunar-stabilize-as-printed",
    env_id="LunarLander-v3",
    env_kwargs={"continuous": True},
    description="Appendix B.2 stabilizing bounds exactly as printed (a_U,2 'else -1').",
    obs=[x, y, vx, vy, angle, angular_vel, leg1, leg2],
    obs_low=[-2.5, -2.5, -10.0, -10.0, -TWO_PI_F32, -10.0, 0.0, 0.0],
    obs_high=[2.5, 2.5, 10.0, 10.0, TWO_PI_F32, 10.0, 1.0, 1.0],
    act_low=[-1.0, -1.0],
    act_high=[1.0, 1.0],
    parameters={eps: 0.01, v_T: 0.2, theta_T: 0.2, theta_dot_T: 0.12},
    predicates={"TiltLeft": TiltLeft, "SpinLeft": SpinLeft, "TiltRight": TiltRight,
                "SpinLeft(second)": SpinLeft_second},
    lower=[sp.Piecewise((eps, v > v_T), (-1, True)),
           sp.Piecewise((sp.Rational(1, 2) + eps, sp.And(TiltLeft, sp.Not(SpinLeft_second))), (-1, True))],
    upper=[sp.Integer(1),
           sp.Piecewise((-sp.Rational(1, 2) - eps, sp.And(TiltRight, sp.Not(SpinLeft))), (-1, True))],
    anchor=[0, 0],
)
