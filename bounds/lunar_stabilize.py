"""lunar-stabilize: the paper's stabilizing bounds for the lunar lander (Appendix B.2), corrected.

Environment: gymnasium ``LunarLander-v3`` with ``continuous=True``; observation
[x, y, vx, vy, angle, angular_vel, leg1, leg2], action [main, lateral] ∈ [-1, 1]².

Mapping of the paper's symbols to observation indices, measured in LunarLander-v3 (gymnasium
1.x; 10 steps from 5 reset seeds, main engine off, see tests/test_spec_lunar_signs.py):

* v (downward velocity) = -obs[3]: obs[3] is vy, positive upwards (main engine on for 10 steps:
  Δvy = +0.22; off: Δvy = -0.27, i.e. falling makes vy more negative).
* θ = obs[4] (angle), θ̇ = obs[5] (angular_vel), same sign: lateral = +1 for 10 steps changes the
  angle by -0.11 and angular_vel by -0.41; lateral = -1 by +0.11 / +0.38. So a_2 > 0.5 (the
  paper's P_left) turns a positive angle back towards 0, as the paper's TiltLeft rule (θ > θ_T
  -> a_2 ≥ 0.5+ε) requires. All thresholds are in observation units (the paper's code works on
  observations).

Corrections w.r.t. the printed formula (verbatim: bounds/paper_as_printed/lunar_stabilize.py):

1. a_U,2 "else -1" -> "else 1": with -1 the interval is [0.5+ε, -1] (empty) whenever TiltLeft
   holds and [-1, -1] (side engine forced to full right-thrust) almost everywhere else; the
   unconstrained upper bound is the action-space bound 1, as for a_U,1.
2. SpinLeft is printed twice; the second definition (θ̇ < -θ̇_T, printed in the column of
   TiltRight) is SpinRight, which the a_L,2 rule uses but the paper never defines. With it, a
   tilt to the left is only forced back when the lander is not already spinning back fast.

Anchor a_0 = 0 is NOT feasible everywhere: v > v_T forces a_1 ≥ ε > 0 and TiltLeft forces
a_2 ≥ 0.5+ε.
Declared domain: LunarLander-v3's observation_space box (the float64 values of its float32
bounds, e.g. angle ∈ ±6.2831855); legs are 0/1 contact flags in [0, 1].
"""
import gymnasium  # noqa: F401  (documents the dependency; the numbers below are its obs space)
import sympy as sp

from sdab_verify.spec import Spec

x, y, vx, vy, angle, angular_vel, leg1, leg2 = sp.symbols(
    "x y vx vy angle angular_vel leg1 leg2", real=True)
eps, v_T, theta_T, theta_dot_T = sp.symbols("epsilon v_T theta_T theta_dot_T")

v = -vy                 # downward velocity
theta = angle
theta_dot = angular_vel

TiltLeft = theta > theta_T
TiltRight = theta < -theta_T
SpinLeft = theta_dot > theta_dot_T
SpinRight = theta_dot < -theta_dot_T          # printed as a second "SpinLeft"
MainOn = v > v_T

a_L1 = sp.Piecewise((eps, MainOn), (-1, True))
a_U1 = sp.Integer(1)
a_L2 = sp.Piecewise((sp.Rational(1, 2) + eps, sp.And(TiltLeft, sp.Not(SpinRight))), (-1, True))
a_U2 = sp.Piecewise((-sp.Rational(1, 2) - eps, sp.And(TiltRight, sp.Not(SpinLeft))), (1, True))

TWO_PI_F32 = 6.2831854820251465   # float(np.float32(2*pi)): LunarLander-v3's declared angle bound

SPEC = Spec(
    name="lunar-stabilize",
    env_id="LunarLander-v3",
    env_kwargs={"continuous": True},
    description="Appendix B.2 stabilizing bounds: main engine on when falling fast, side "
                "engines on when tilted and not already turning back.",
    obs=[x, y, vx, vy, angle, angular_vel, leg1, leg2],
    obs_low=[-2.5, -2.5, -10.0, -10.0, -TWO_PI_F32, -10.0, 0.0, 0.0],
    obs_high=[2.5, 2.5, 10.0, 10.0, TWO_PI_F32, 10.0, 1.0, 1.0],
    act_low=[-1.0, -1.0],
    act_high=[1.0, 1.0],
    parameters={eps: 0.01, v_T: 0.2, theta_T: 0.2, theta_dot_T: 0.12},
    predicates={"MainOn": MainOn, "TiltLeft": TiltLeft, "TiltRight": TiltRight,
                "SpinLeft": SpinLeft, "SpinRight": SpinRight},
    lower=[a_L1, a_L2],
    upper=[a_U1, a_U2],
    anchor=[0, 0],
)
