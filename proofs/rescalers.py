"""Obligations O1-O7, C1 and C2 for σ_lin, σ_pwl, σ_hyp (issue 3 §1), sympy and z3 deciders.

Assumptions: x_L < x_0 < x_U and y_L < y_0 < y_U (σ_lin: x_L < x_U, y_L < y_U). The sympy decider
works per *piece* (σ_pwl's two lines; one piece for σ_lin and σ_hyp) over the gap substitution of
:class:`proofs.sym.Rho`; the z3 decider states each obligation directly, σ_pwl as ``If``.
The code's numeric entry points are checked against the same σ by :mod:`proofs.numeric` (C2).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import sympy as sp
import z3

from sdab_verify import rescale as R
from sdab_verify.proofs import numeric, paper, sigmas, sym, zsolve
from sdab_verify.proofs.engine import UNKNOWN, Obligation, Outcome, all_of

RESCALERS = ("lin", "pwl", "hyp")
ANCHORED = ("pwl", "hyp")

P = sym.Rho()
Z = zsolve.ZRho()


# --------------------------------------------------------------------------------------------
# σ for each decider
# --------------------------------------------------------------------------------------------
def pieces(method: str, rho: tuple) -> list[tuple[Callable, Any, Any, tuple[bool, bool]]]:
    """(σ piece, lo, hi, closed ends) covering [x_L, x_U] of ``rho`` (pwl: x < x_0 | x >= x_0)."""
    xl, x0, xu = rho[:3]
    if method == "lin":
        return [(sigmas.lin, xl, xu, (True, True))]
    if method == "pwl":
        return [(sigmas.pwl_lower, xl, x0, (True, False)), (sigmas.pwl_upper, x0, xu, (True, True))]
    return [(sigmas.hyp, xl, xu, (True, True))]


def zsigma(method: str, x: Any, rho: tuple) -> Any:
    """σ_method(x; ρ) as a z3 term (σ_pwl with z3.If on the paper's branch condition)."""
    if method == "lin":
        return sigmas.lin(x, rho)
    if method == "pwl":
        return sigmas.pwl(x, rho, z3.If)
    return sigmas.hyp(x, rho)


def _assume(method: str) -> list:
    return Z.assumptions(method in ANCHORED)


def _x_in(var: Any, rho: tuple) -> list:
    return [rho[0] <= var, var <= rho[2]]


# --------------------------------------------------------------------------------------------
# O1 endpoints, O2 anchor
# --------------------------------------------------------------------------------------------
def o1(method: str) -> Obligation:
    rho = P.rho

    def by_sympy() -> Outcome:
        parts = pieces(method, rho)
        lower, upper = parts[0][0], parts[-1][0]
        return all_of(
            [
                sym.identity(lower(P.xL, rho), P.yL, P.anywhere(), "σ(x_L) = y_L"),
                sym.identity(upper(P.xU, rho), P.yU, P.anywhere(), "σ(x_U) = y_U"),
            ],
            "σ(x_L) - y_L and σ(x_U) - y_U have zero numerators",
        )

    def by_z3() -> Outcome:
        claim = z3.And(zsigma(method, Z.xL, Z.rho) == Z.yL, zsigma(method, Z.xU, Z.rho) == Z.yU)
        return zsolve.prove(_assume(method), claim)

    return Obligation("O1", method, "endpoints: σ(x_L; ρ) = y_L and σ(x_U; ρ) = y_U", {"sympy": by_sympy, "z3": by_z3})


def o2(method: str) -> Obligation:
    rho = P.rho

    def by_sympy() -> Outcome:
        at_anchor = pieces(method, rho)[-1][0]  # x_0 belongs to the upper piece (x >= x_0)
        return sym.identity(at_anchor(P.x0, rho), P.y0, P.anywhere(), "σ(x_0) = y_0")

    def by_z3() -> Outcome:
        return zsolve.prove(_assume(method), zsigma(method, Z.x0, Z.rho) == Z.y0)

    return Obligation("O2", method, "anchor: σ(x_0; ρ) = y_0", {"sympy": by_sympy, "z3": by_z3})


# --------------------------------------------------------------------------------------------
# O3 strictly increasing
# --------------------------------------------------------------------------------------------
def o3(method: str) -> Obligation:
    rho = P.rho

    def by_sympy() -> Outcome:
        claims = []
        for fn, lo, hi, _ in pieces(method, rho):
            slope = sp.diff(fn(P.x, rho), P.x)
            claims.append(sym.sign(slope, ">0", P.on(P.x, lo, hi), f"dσ/dx > 0 on [{lo}, {hi}]"))
        if method == "pwl":
            claims.append(
                sym.identity(
                    sigmas.pwl_lower(P.x0, rho), sigmas.pwl_upper(P.x0, rho), P.anywhere(), "continuity at x_0"
                )
            )
        if method == "hyp":
            claims.append(
                sym.sign(sigmas.hyp_den(P.x, rho), "!=0", P.on(P.x, P.xL, P.xU), "q (x - x_0) + r ≠ 0 on [x_L, x_U]")
            )
        return all_of(
            claims,
            "derivative is a ratio of sign-definite polynomials in positive gaps"
            + (" (each piece, continuous at x_0)" if method == "pwl" else ""),
        )

    def by_z3() -> Outcome:
        hyps = _assume(method) + _x_in(Z.x, Z.rho) + _x_in(Z.x2, Z.rho) + [Z.x < Z.x2]
        claim = zsigma(method, Z.x, Z.rho) < zsigma(method, Z.x2, Z.rho)
        if method == "hyp":
            claim = z3.And(claim, sigmas.hyp_den(Z.x, Z.rho) != 0)
        return zsolve.prove(hyps, claim)

    extra = {
        "lin": "",
        "pwl": " (each piece, and continuity at x_0)",
        "hyp": "; the denominator q (x - x_0) + r has no root in [x_L, x_U]",
    }[method]
    return Obligation(
        "O3",
        method,
        "strictly increasing on [x_L, x_U]: sympy dσ/dx > 0" + extra + "; z3 x < x' ⇒ σ(x) < σ(x')",
        {"sympy": by_sympy, "z3": by_z3},
    )


# --------------------------------------------------------------------------------------------
# Composition σ(σ(v; ρ_in); P ρ_in) = v, used by O7 (ρ_in = ρ) and O4 (ρ_in = P ρ)
# --------------------------------------------------------------------------------------------
def _compose_sympy(method: str, rho_in: tuple, var: Any) -> Outcome:
    rho_out = sigmas.swap(rho_in)
    claims = []
    inner_parts, outer_parts = pieces(method, rho_in), pieces(method, rho_out)
    for k, (inner, lo, hi, closed) in enumerate(inner_parts):
        domain = P.on(var, lo, hi, closed)
        image = inner(var, rho_in)
        outer = outer_parts[k][0]
        if method == "pwl":  # the image lies on the same side of the anchor: outer takes piece k
            gap = rho_out[1] - image if k == 0 else image - rho_out[1]
            claims.append(sym.sign(gap, ">0" if k == 0 else ">=0", domain, "branch of the outer σ_pwl"))
        claims.append(sym.identity(outer(image, rho_out), var, domain, f"composition on [{lo}, {hi}]"))
    return all_of(claims, "numerator of σ(σ(v)) - v expands to 0; all denominators sign-definite")


def _compose_z3(method: str, rho_in: tuple, var: Any) -> Outcome:
    hyps = _assume(method) + _x_in(var, rho_in)
    return zsolve.prove(hyps, zsigma(method, zsigma(method, var, rho_in), sigmas.swap(rho_in)) == var)


def o7(method: str) -> Obligation:
    return Obligation(
        "O7",
        method,
        "Lemma 2: σ(σ(x; ρ); P ρ) = x on [x_L, x_U] (rescale.inverse is the core σ with ρ swapped)",
        {"sympy": lambda: _compose_sympy(method, P.rho, P.x), "z3": lambda: _compose_z3(method, Z.rho, Z.x)},
    )


# --------------------------------------------------------------------------------------------
# O4 bijection onto [y_L, y_U]
# --------------------------------------------------------------------------------------------
def o4(method: str) -> Obligation:
    rho = P.rho

    def by_sympy() -> Outcome:
        claims = []
        for fn, lo, hi, closed in pieces(method, rho):
            domain = P.on(P.x, lo, hi, closed)
            claims.append(sym.sign(fn(P.x, rho) - P.yL, ">=0", domain, "σ(x) >= y_L"))
            claims.append(sym.sign(P.yU - fn(P.x, rho), ">=0", domain, "σ(x) <= y_U"))
        claims.append(_compose_sympy(method, P.swapped, P.y))
        return all_of(claims, "into [y_L, y_U] (sign certificates); onto: σ(σ(y; Pρ); ρ) = y; one-to-one by O3")

    def by_z3() -> Outcome:
        s1, s2 = zsigma(method, Z.x, Z.rho), zsigma(method, Z.x2, Z.rho)
        into = zsolve.prove(_assume(method) + _x_in(Z.x, Z.rho), z3.And(Z.yL <= s1, s1 <= Z.yU))
        one_to_one = zsolve.prove(_assume(method) + _x_in(Z.x, Z.rho) + _x_in(Z.x2, Z.rho) + [Z.x != Z.x2], s1 != s2)
        pre = zsigma(method, Z.y, Z.swapped)
        onto = zsolve.prove(
            _assume(method) + [Z.yL <= Z.y, Z.y <= Z.yU],
            z3.And(Z.xL <= pre, pre <= Z.xU, zsigma(method, pre, Z.rho) == Z.y),
        )
        return all_of([into, one_to_one, onto], "into, one-to-one, and onto with pre-image σ(y; Pρ)")

    return Obligation(
        "O4",
        method,
        "bijection [x_L, x_U] → [y_L, y_U]: into, one-to-one, onto (pre-image σ(y; P ρ) ∈ [x_L, x_U])",
        {"sympy": by_sympy, "z3": by_z3},
        depends=("O3",),
    )


# --------------------------------------------------------------------------------------------
# O5 Lemma 1
# --------------------------------------------------------------------------------------------
_THETA = sp.symbols("tau_y sigma_y tau_x sigma_x", real=True)
_ZTHETA = z3.Reals("tau_y sigma_y tau_x sigma_x")


def _involution(method: str) -> tuple[Callable, str]:
    return (paper.reciprocal_f, "f(x) = 1/x") if method == "hyp" else (paper.identity_f, "f(x) = x")


def o5(method: str) -> Obligation:
    f, f_name = _involution(method)
    reciprocal = f is paper.reciprocal_f

    def hypotheses(theta: tuple, x: Any, y: Any) -> tuple[list, list, list]:
        tau_y, sigma_y, tau_x, sigma_x = theta
        base = [sigma_x, sigma_y]
        fwd = base + ([sigma_x * x + tau_x] if reciprocal else [])
        back = base + ([y - tau_y] if reciprocal else [])
        return base, fwd, back

    def by_sympy() -> Outcome:
        theta, (x, y, z) = _THETA, (P.x, P.y, sp.Symbol("z", real=True))
        inv = paper.lemma1_inverse_params(theta)
        _, fwd, back = hypotheses(theta, x, y)
        return all_of(
            [
                sym.identity(f(f(z)), z, sym.Domain(nonzero=(z,) if reciprocal else ()), "f(f(z)) = z"),
                sym.identity(paper.m(paper.m(x, theta, f), inv, f), x, sym.Domain(nonzero=tuple(fwd)), "m⁻¹(m(x))"),
                sym.identity(paper.m(paper.m(y, inv, f), theta, f), y, sym.Domain(nonzero=tuple(back)), "m(m⁻¹(y))"),
            ],
            "f∘f = id; m(·; θ') is a two-sided inverse of m(·; θ)",
        )

    def by_z3() -> Outcome:
        theta, (x, y, zz) = _ZTHETA, (Z.x, Z.y, z3.Real("z"))
        inv = paper.lemma1_inverse_params(theta)
        _, fwd, back = hypotheses(theta, x, y)
        return all_of(
            [
                zsolve.prove([zz != 0] if reciprocal else [], f(f(zz)) == zz),
                zsolve.prove([h != 0 for h in fwd], paper.m(paper.m(x, theta, f), inv, f) == x),
                zsolve.prove([h != 0 for h in back], paper.m(paper.m(y, inv, f), theta, f) == y),
            ]
        )

    return Obligation(
        "O5",
        method,
        f"Lemma 1 for {f_name}: f∘f = id, and m⁻¹(y; θ) = m(y; -τ_x/σ_x, 1/σ_x, "
        "-τ_y/σ_y, 1/σ_y) both ways (σ_x, σ_y ≠ 0" + (", arguments of f ≠ 0)" if reciprocal else ")"),
        {"sympy": by_sympy, "z3": by_z3},
    )


# --------------------------------------------------------------------------------------------
# O6 translated/scaled involution with the (corrected) Appendix A parameters, conditions (3)
# --------------------------------------------------------------------------------------------
_DECOMPOSED = {
    "lin": [("lin", sigmas.lin, 0, 2)],
    "pwl": [("pwl,L", sigmas.pwl_lower, 0, 1), ("pwl,U", sigmas.pwl_upper, 1, 2)],
    "hyp": [("hyp", sigmas.hyp, 0, 2)],
}


def decomposition_claims_sympy(
    method: str, table: dict, only: str | None = None, with_identity: bool = True
) -> list[Outcome]:
    """σ = τ_y + σ_y f(σ_x x + τ_x) on each piece, conditions (3), σ_x σ_y ≠ 0 (and f's argument
    ≠ 0 on the piece for 1/x), with the parameters of ``table`` (corrected or printed); ``only``
    restricts to one decomposition (e.g. "pwl,L"); ``with_identity=False`` leaves out σ = m(x; θ).

    σ_hyp's parameters divide by D = (y_U-y_0)(x_L-x_0) - (y_L-y_0)(x_U-x_0), which vanishes for
    admissible ρ (the anchor splits both intervals in the same ratio); there q = 0, σ_hyp is
    affine and no 1/x form exists. The claims are made under D ≠ 0; :func:`hyp_degenerate_sympy`
    covers D = 0."""
    rho, swapped = P.rho, P.swapped
    claims = []
    for name, piece, lo_i, hi_i in _DECOMPOSED[method]:
        if only not in (None, name):
            continue
        params, f = table[name]
        nonzero = (P.g(paper.hyp_D(rho)),) if method == "hyp" else ()
        theta, theta_p = params(rho), params(swapped)
        inv = paper.lemma1_inverse_params(theta)
        on_piece = P.on(P.x, rho[lo_i], rho[hi_i])
        domain = sym.Domain(on_piece.cases, nonzero, on_piece.description)
        anywhere = sym.Domain(P.anywhere().cases, nonzero, "ρ")
        if with_identity:
            claims.append(sym.identity(piece(P.x, rho), paper.m(P.x, theta, f), domain, f"{name}: σ = m(x; θ(ρ))"))
        for k, label in enumerate(paper.PARAM_NAMES):
            claims.append(sym.identity(theta_p[k], inv[k], anywhere, f"{name}: (3) for {label}"))
        claims.append(sym.sign(theta[1], "!=0", anywhere, f"{name}: σ_y ≠ 0"))
        claims.append(sym.sign(theta[3], "!=0", anywhere, f"{name}: σ_x ≠ 0"))
        if f is paper.reciprocal_f:
            claims.append(sym.sign(theta[3] * P.x + theta[2], "!=0", domain, f"{name}: σ_x x + τ_x ≠ 0"))
    return claims


def hyp_degenerate_sympy() -> Outcome:
    """D = 0 (⟺ e_2 = e_1 d_2 / d_1 in gap terms): σ_hyp = σ_lin, so O6 for σ_lin applies."""
    on_d0 = {P.e2: P.e1 * P.d2 / P.d1}
    lhs = P.g(sigmas.hyp(P.x, P.rho)).xreplace(on_d0)
    rhs = P.g(sigmas.lin(P.x, P.rho)).xreplace(on_d0)
    return sym.identity(lhs, rhs, sym.Domain(description="D = 0"), "D = 0: σ_hyp = σ_lin")


def decomposition_claims_z3(
    method: str, table: dict, only: str | None = None, with_identity: bool = True
) -> list[Outcome]:
    rho, swapped = Z.rho, Z.swapped
    claims = []
    for name, piece, lo_i, hi_i in _DECOMPOSED[method]:
        if only not in (None, name):
            continue
        params, f = table[name]
        assume = _assume(method) + ([paper.hyp_D(rho) != 0] if method == "hyp" else [])
        theta, theta_p = params(rho), params(swapped)
        inv = paper.lemma1_inverse_params(theta)
        on_piece = assume + [rho[lo_i] <= Z.x, Z.x <= rho[hi_i]]
        if with_identity:
            claims.append(zsolve.prove(on_piece, piece(Z.x, rho) == paper.m(Z.x, theta, f)))
        conditions = z3.And(*[theta_p[k] == inv[k] for k in range(4)], theta[1] != 0, theta[3] != 0)
        claims.append(zsolve.prove(assume, conditions))
        if f is paper.reciprocal_f:
            claims.append(zsolve.prove(on_piece, theta[3] * Z.x + theta[2] != 0))
    return claims


def hyp_degenerate_z3() -> Outcome:
    hyps = _assume("hyp") + _x_in(Z.x, Z.rho) + [paper.hyp_D(Z.rho) == 0]
    return zsolve.prove(hyps, sigmas.hyp(Z.x, Z.rho) == sigmas.lin(Z.x, Z.rho))


def o6(method: str) -> Obligation:
    names = ", ".join(n for n, *_ in _DECOMPOSED[method])
    f_name = _involution(method)[1]
    degenerate = method == "hyp"

    def by_sympy() -> Outcome:
        claims = decomposition_claims_sympy(method, paper.DECOMPOSITIONS)
        return all_of(
            claims + ([hyp_degenerate_sympy()] if degenerate else []),
            "identity and (3) by expansion; σ_x, σ_y sign-definite" + ("; D = 0: σ_hyp = σ_lin" if degenerate else ""),
        )

    def by_z3() -> Outcome:
        claims = decomposition_claims_z3(method, paper.DECOMPOSITIONS)
        return all_of(
            claims + ([hyp_degenerate_z3()] if degenerate else []), f"{len(claims) + degenerate} queries unsat"
        )

    statement = (
        f"σ = τ_y + σ_y f(σ_x x + τ_x), {f_name}, with the Appendix A parameters of {names} "
        "(corrected forms, see the audit); they satisfy conditions (3) and σ_x, σ_y ≠ 0"
    )
    if degenerate:
        statement += "; valid for D ≠ 0 only: for D = 0 σ_hyp = σ_lin (q = 0), whose f(x) = x form is O6 of lin"
    return Obligation("O6", method, statement, {"sympy": by_sympy, "z3": by_z3})


# --------------------------------------------------------------------------------------------
# C1: the core rescale._sigma (what rescale() and inverse() evaluate) is the proved σ
# --------------------------------------------------------------------------------------------
class Unresolved(Exception):
    """A branch condition of the code could not be decided symbolically."""


class _Backend:
    """The few backend operations ``rescale._sigma`` uses, for symbolic values (also inside
    1-element object arrays, the layout numpy callers pass)."""

    def __init__(self, ite: Callable[[Any, Any, Any], Any]) -> None:
        self._ite = ite
        self.gradient_forms: list = []

    def where(self, cond: Any, a: Any, b: Any) -> Any:
        if any(isinstance(v, np.ndarray) for v in (cond, a, b)):
            return np.frompyfunc(self._ite, 3, 1)(cond, a, b)
        return self._ite(cond, a, b)

    def with_gradient_of(self, value: Any, smooth: Callable[[], Any]) -> Any:
        self.gradient_forms.append(_scalar(smooth()))
        return value

    @staticmethod
    def quietly(f: Callable, *args: Any) -> Any:
        return f(*args)  # exact arithmetic: no floating-point warnings to silence

    def __getattr__(self, name: str) -> Any:
        raise AttributeError(
            f"rescale._sigma uses backend.{name}, which the proofs do not model (update proofs/rescalers.py)"
        )


def _sympy_ite(cond: Any, a: Any, b: Any) -> Any:
    if cond is True or cond is sp.true or cond is np.True_:
        return a
    if cond is False or cond is sp.false or cond is np.False_:
        return b
    raise Unresolved(f"branch condition {cond} not decided")


def _z3_ite(cond: Any, a: Any, b: Any) -> Any:
    if isinstance(cond, (bool, np.bool_)):
        return a if cond else b
    raw = zsolve.Traced.raw
    hyps = cond.hyps if isinstance(cond, zsolve.TracedBool) else []
    return zsolve.Traced(z3.If(raw(cond), raw(a), raw(b)), hyps)


def _array(v: Any) -> np.ndarray:
    out = np.empty(1, dtype=object)
    out[0] = v
    return out


def _scalar(v: Any) -> Any:
    return v[0] if isinstance(v, np.ndarray) else v


#: which arguments of the core are arrays: forward calls pass the x-parameters as scalars and the
#: bounds as arrays; inverse calls the other way round (the bounds are then the in-parameters)
LAYOUTS = ("scalars", "forward", "inverse")


def core(method: str, x: Any, rho: tuple, backend: _Backend, layout: str = "scalars") -> Any:
    """``rescale._sigma(method, x, *rho, backend)`` (forward with ρ, inverse with P ρ)."""
    ins, outs = rho[:3], rho[3:]
    if layout == "forward":
        x, outs = _array(x), tuple(_array(v) for v in outs)
    elif layout == "inverse":
        x, ins = _array(x), tuple(_array(v) for v in ins)
    return _scalar(R._sigma(method, x, *ins, *outs, backend))


def _c1_sympy(method: str) -> Outcome:
    """The core on gap-substituted ρ: lin and hyp at a generic x, pwl at points below, at and
    above the anchor. Those points differ from x_0 by a manifestly signed term, so sympy decides
    the code's comparisons (and a structural ``==`` is a real one there)."""
    g = tuple(P.g(v) for v in P.rho)
    claims = []
    for layout in LAYOUTS:
        be = _Backend(_sympy_ite)
        try:
            if method == "pwl":
                claims += _c1_sympy_pwl(g, be, layout)
                continue
            value = core(method, P.x, g, be, layout)
        except (Unresolved, TypeError) as err:
            return Outcome(UNKNOWN, f"{layout}: {err}")
        if method == "lin":
            claims.append(sym.identity(value, sigmas.lin(P.x, g), sym.Domain(), f"{layout}: _sigma = σ_lin"))
            continue
        off_anchor = P.union(P.on(P.x, P.xL, P.x0, (True, False)), P.on(P.x, P.x0, P.xU, (False, True)))
        claims.append(sym.identity(value, sigmas.hyp(P.x, g), off_anchor, f"{layout}: value, x ≠ x_0"))
        claims += [
            sym.identity(form, sigmas.hyp(P.x, g), P.on(P.x, P.xL, P.xU), f"{layout}: gradient form")
            for form in be.gradient_forms
        ]
    return all_of(
        claims,
        {
            "lin": "_sigma = lin_formula",
            "pwl": "the code's branches agree with σ_pwl below, at and above x_0",
            "hyp": "value form = rational form for x ≠ x_0; gradient form = rational form",
        }[method]
        + " (scalar, forward and inverse layouts)",
    )


def _c1_sympy_pwl(g: tuple, be: _Backend, layout: str) -> list[Outcome]:
    x0 = g[1]
    frac_l, frac_u = P.mu / (P.lam + P.mu), P.lam / (P.lam + P.mu)
    points = [
        (x0 - P.d1 * frac_l, sigmas.pwl_lower),
        (g[0], sigmas.pwl_lower),
        (x0, sigmas.pwl_upper),
        (x0 + P.d2 * frac_u, sigmas.pwl_upper),
        (g[2], sigmas.pwl_upper),
    ]
    return [
        sym.identity(
            core("pwl", point, g, be, layout), expected(point, g), sym.Domain(), f"{layout}: _sigma at x = {point}"
        )
        for point, expected in points
    ]


def _c1_z3(method: str) -> Outcome:
    """The core executed on z3 values; ``if``s in the code are decided from the assumptions and,
    for σ_pwl, from the region of x (below, at, above x_0)."""
    base = _assume(method) + _x_in(Z.x, Z.rho)
    regions = [[Z.x < Z.x0], [Z.x == Z.x0], [Z.x > Z.x0]] if method == "pwl" else [[]]
    claims = []
    for layout in LAYOUTS:
        for region in regions:
            hyps = base + region
            be = _Backend(_z3_ite)
            traced = [zsolve.Traced(v, hyps) for v in (Z.x, *Z.rho)]
            try:
                value = zsolve.Traced.raw(core(method, traced[0], tuple(traced[1:]), be, layout))
            except zsolve.Unresolved as err:
                return Outcome(UNKNOWN, f"{layout}: {err}")
            forms = [zsolve.Traced.raw(f) for f in be.gradient_forms]
            if method != "hyp":
                claims.append(zsolve.prove(hyps, value == zsigma(method, Z.x, Z.rho)))
                continue
            rational = sigmas.hyp(Z.x, Z.rho)
            claims.append(zsolve.prove(hyps + [Z.x != Z.x0], value == rational))
            claims += [zsolve.prove(hyps, form == rational) for form in forms]
    return all_of(claims, f"{len(claims)} queries unsat")


def c1(method: str) -> Obligation:
    extra = {
        "lin": "",
        "pwl": " (its branch tests included, x below, at and above x_0)",
        "hyp": ": the evaluated form (hyp_formula) equals y_0 + p t/(q t + r) for t = x - x_0 ≠ 0, "
        "and the gradient form (hyp_formula_rational) equals it on [x_L, x_U]; the value "
        "at t = 0 comes from IEEE ±inf arithmetic, checked exactly in C2",
    }[method]
    return Obligation(
        "C1",
        method,
        "code: rescale._sigma, the one core of rescale() (ρ) and inverse() (P ρ), run on "
        "symbols in scalar and array layouts, is the σ of O1-O7" + extra,
        {"sympy": lambda: _c1_sympy(method), "z3": lambda: _c1_z3(method)},
    )


def c2(method: str) -> Obligation:
    return Obligation(
        "C2",
        method,
        "code: rescale(), inverse(), derivative() (numpy scalar, block, chunked and torch "
        "paths) on exact dyadic ρ and points agree with σ(x; ρ), σ(y; P ρ), dσ/dx of "
        "O1-O7 within 16 ulp, σ(x_0) = y_0 exactly, outputs inside [low, high] "
        "(float64 and float32); on bounds that are no float32 values, every entry an env step takes "
        "(one element, blocks, chunks, torch, anchor fallback) returns the output dtype inside "
        "[low, high] after the cast -- sampled, not a proof",
        {"numeric": lambda: numeric.check(method)},
    )


def obligations(methods: tuple[str, ...] = RESCALERS) -> list[Obligation]:
    """O1..O7, C1, C2 for each rescaler in ``methods`` (O2 only for the anchored ones)."""
    out: list[Obligation] = []
    for method in methods:
        out.append(o1(method))
        if method in ANCHORED:
            out.append(o2(method))
        out += [o3(method), o4(method), o5(method), o6(method), o7(method), c1(method), c2(method)]
    return out
