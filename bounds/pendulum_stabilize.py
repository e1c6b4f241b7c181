"""pendulum-stabilize: the paper's "Aiding Stabilization" bounds (Appendix B.1, S.1/S.2).

Pendulum-v1 observation [cos θ, sin θ, θ̇] with θ = 0 upright; torque a ∈ [-2, 2].
Sign convention (gymnasium's dynamics: θ̈ ∝ 3g/(2l)·sin θ + 3/(ml²)·a): gravity pushes θ further
in the direction of sin θ, so a deviation with sin θ > 0 (the paper's "left") is corrected by a
negative torque and sin θ < 0 ("right") by a positive one -- exactly what S.2 encodes.

Correction w.r.t. the printed formula: none needed; this spec is the printed one verbatim (see
bounds/paper_as_printed/pendulum_stabilize.py). The predicates' overlap at sin θ = 0 (both
UpwardLeft and UpwardRight hold) makes S.2 give the degenerate interval [0, 0] there.

Anchor a_0 = 0 (the paper's choice for σ_pwl / σ_hyp). It is NOT feasible everywhere: in the
slow-down case S.1 the interval is [2-ε, 2] or [-2, -2+ε], which excludes 0; `sdab check
pendulum-stabilize --rescale pwl` reports the counterexample.

Declared domain: Pendulum-v1's observation_space box [-1, 1] x [-1, 1] x [-8, 8], plus the known
relation cos²θ + sin²θ = 1.
"""
import sympy as sp

from sdab_verify.spec import Spec

cos_theta, sin_theta, theta_dot = sp.symbols("cos_theta sin_theta theta_dot", real=True)
eps, theta_T, theta_dot_T = sp.symbols("epsilon theta_T theta_dot_T", positive=True)

UpwardLeft = sp.And(cos_theta > 0, sin_theta >= 0, sin_theta < theta_T)
UpwardRight = sp.And(cos_theta > 0, sin_theta > -theta_T, sin_theta <= 0)
Upward = sp.Or(UpwardLeft, UpwardRight)
FastNeg = theta_dot < -theta_dot_T
FastPos = theta_dot > theta_dot_T
Slow = sp.And(sp.Not(FastNeg), sp.Not(FastPos))

a_L = sp.Piecewise(
    (2 - eps, sp.And(Upward, FastNeg)),                                   # S.1
    (-(2 - eps) * sin_theta / theta_T, sp.And(UpwardRight, Slow)),        # S.2
    (-2, True),
)
a_U = sp.Piecewise(
    (-2 + eps, sp.And(Upward, FastPos)),                                  # S.1
    ((-2 + eps) * sin_theta / theta_T, sp.And(UpwardLeft, Slow)),         # S.2
    (2, True),
)

SPEC = Spec(
    name="pendulum-stabilize",
    env_id="Pendulum-v1",
    description="Appendix B.1 'Aiding Stabilization': slow the pendulum down near the top (S.1) "
                "and push it back towards upright (S.2).",
    obs=[cos_theta, sin_theta, theta_dot],
    obs_low=[-1.0, -1.0, -8.0],
    obs_high=[1.0, 1.0, 8.0],
    act_low=[-2.0],
    act_high=[2.0],
    parameters={eps: 0.1, theta_T: 0.3, theta_dot_T: 0.3},
    predicates={"UpwardLeft": UpwardLeft, "UpwardRight": UpwardRight, "Upward": Upward,
                "FastNeg": FastNeg, "FastPos": FastPos, "Slow": Slow},
    lower=[a_L],
    upper=[a_U],
    anchor=[0],
    relations=[cos_theta**2 + sin_theta**2 - 1],
)
