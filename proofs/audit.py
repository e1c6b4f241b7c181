"""The paper audit (issue 3 §2): each printed formula of §3.2 and Appendix A, decided as printed.

Every item names the printed formula, the criterion for "holds", a sympy and a z3 decider for the
printed form and, where it fails, the corrected form with its own deciders (which must prove it).
"holds" = both deciders prove it; "fails" = both refute it with a witness; anything else
(unknown, or the provers disagree) makes ``sdab prove`` fail.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import sympy as sp
import z3

from sdab_verify.proofs import paper, rescalers, sigmas, sym, zsolve
from sdab_verify.proofs.engine import FAILED, PROVED, Outcome, all_of
from sdab_verify.proofs.rescalers import P, Z

Deciders = dict[str, Callable[[], Outcome]]


@dataclass
class AuditItem:
    """One printed formula and how it is decided."""

    formula: str
    where: str
    printed: str
    criterion: str
    printed_deciders: Deciders
    corrected: str | None = None
    corrected_deciders: Deciders | None = None


@dataclass
class AuditResult:
    item: AuditItem
    printed: dict[str, Outcome]
    corrected: dict[str, Outcome] | None
    seconds: float

    @property
    def as_printed(self) -> str:
        verdicts = {o.verdict for o in self.printed.values()}
        if verdicts == {PROVED}:
            return "holds"
        if verdicts == {FAILED}:
            return "fails"
        return "undecided"

    @property
    def ok(self) -> bool:
        """Decided by both provers alike; a failing formula has a corrected form both prove."""
        if self.as_printed == "undecided":
            return False
        if self.as_printed == "fails":
            return bool(self.corrected) and all(o.verdict == PROVED for o in self.corrected.values())
        return True

    def as_json(self) -> dict:
        witness = next((o.detail for o in self.printed.values() if o.verdict != PROVED), "")
        return {
            "formula": self.item.formula,
            "where": self.item.where,
            "printed": self.item.printed,
            "as_printed": self.as_printed,
            "corrected": self.item.corrected,
            "criterion": self.item.criterion,
            "printed_verdicts": {m: o.verdict for m, o in self.printed.items()},
            "corrected_verdicts": ({m: o.verdict for m, o in self.corrected.items()} if self.corrected else None),
            "witness": witness,
            "ok": self.ok,
            "seconds": round(self.seconds, 4),
        }


# --------------------------------------------------------------------------------------------
# §3.2: the printed rescalers equal the code's (so O1-O7 are about the paper's functions too)
# --------------------------------------------------------------------------------------------
def _equal_to_code(printed: Callable, code: Callable, lo: int, hi: int, method: str) -> Deciders:
    def by_sympy() -> Outcome:
        return sym.identity(printed(P.x, P.rho), code(P.x, P.rho), P.on(P.x, P.rho[lo], P.rho[hi]))

    def by_z3() -> Outcome:
        hyps = Z.assumptions(method != "lin") + [Z.rho[lo] <= Z.x, Z.x <= Z.rho[hi]]
        return zsolve.prove(hyps, printed(Z.x, Z.rho) == code(Z.x, Z.rho))

    return {"sympy": by_sympy, "z3": by_z3}


def _both(*deciders: Deciders) -> Deciders:
    return {m: (lambda m=m: all_of([d[m]() for d in deciders])) for m in ("sympy", "z3")}


def section_3_2() -> list[AuditItem]:
    code = "equals the code's σ (rescale's formula functions), about which O1-O7 are proved"
    return [
        AuditItem(
            "σ_lin",
            "§3.2",
            "a_L + (a_U - a_L)/(ã_U - ã_L) (ã - ã_L)",
            code,
            _equal_to_code(paper.printed_sigma_lin, sigmas.lin, 0, 2, "lin"),
        ),
        AuditItem(
            "σ_pwl",
            "§3.2",
            "a_0 + (a_L - a_0)/(ã_L - ã_0)(ã - ã_0) for ã < ã_0; a_0 + (a_U - a_0)/(ã_U - ã_0)(ã - ã_0) for ã ≥ ã_0",
            code + " (each branch)",
            _both(
                _equal_to_code(paper.printed_sigma_pwl_lower, sigmas.pwl_lower, 0, 1, "pwl"),
                _equal_to_code(paper.printed_sigma_pwl_upper, sigmas.pwl_upper, 1, 2, "pwl"),
            ),
        ),
        AuditItem(
            "σ_hyp with p, q, r",
            "§3.2",
            "a_0 + p(ã - ã_0)/(q(ã - ã_0) + r); p = (a_L - a_0)(a_U - a_0)(ã_U - ã_L), "
            "q = (a_L - a_0)(ã_U - ã_0) - (a_U - a_0)(ã_L - ã_0), "
            "r = (ã_L - ã_0)(ã_U - ã_0)(a_U - a_L)",
            code,
            _equal_to_code(paper.printed_sigma_hyp, sigmas.hyp, 0, 2, "hyp"),
        ),
        _anchor_remark(),
    ]


def _anchor_remark() -> AuditItem:
    """§3.2 allows a_L ≤ a_0 ≤ a_U for σ_pwl; at a_0 = a_L its lower piece is constant."""

    def by_sympy() -> Outcome:
        slope = sp.diff(paper.printed_sigma_pwl_lower(P.x, P.rho), P.x).xreplace({P.y0: P.yL})
        on_anchor_at_end = sym.Domain(P.anywhere().cases, description="every ρ with a_0 = a_L")
        return sym.sign(slope, ">0", on_anchor_at_end, "slope of the lower piece")

    def by_z3() -> Outcome:
        hyps = [
            Z.xL < Z.x0,
            Z.x0 < Z.xU,
            Z.yL <= Z.y0,
            Z.y0 <= Z.yU,
            Z.yL < Z.yU,
            Z.xL <= Z.x,
            Z.x <= Z.xU,
            Z.xL <= Z.x2,
            Z.x2 <= Z.xU,
            Z.x != Z.x2,
        ]
        s = rescalers.zsigma
        return zsolve.prove(hyps, s("pwl", Z.x, Z.rho) != s("pwl", Z.x2, Z.rho))

    corrected = _both(rescalers.o3("pwl").deciders, rescalers.o4("pwl").deciders)
    return AuditItem(
        "σ_pwl is a monotonically increasing bijection under a_L(s) ≤ a_0 ≤ a_U(s)",
        "§3.2 (remark)",
        "a_L(s) ≤ a_0 ≤ a_U(s) should be satisfied (non-strict)",
        "σ_pwl one-to-one for every ρ with y_L ≤ y_0 ≤ y_U",
        {"sympy": by_sympy, "z3": by_z3},
        "a_L(s) < a_0 < a_U(s) (strict): with a_0 = a_L or a_U one σ_pwl piece is constant, a monotone "
        "surjection but not a bijection (σ_hyp is then constant, y_0 everywhere); strict: O3, O4 for pwl",
        corrected,
    )


# --------------------------------------------------------------------------------------------
# Appendix A: endpoint statements, Lemma 1, Lemma 2
# --------------------------------------------------------------------------------------------
_PRINTED_PIECES = {  # (first piece, last piece) of each printed rescaler
    "lin": (paper.printed_sigma_lin, paper.printed_sigma_lin),
    "pwl": (paper.printed_sigma_pwl_lower, paper.printed_sigma_pwl_upper),
    "hyp": (paper.printed_sigma_hyp, paper.printed_sigma_hyp),
}


def _endpoint(which: str, arg: str, methods: tuple[str, ...]) -> Deciders:
    """σ(arg; ρ) = y_which for each method (x_L uses the first piece, others the last)."""
    index = {"L": 0, "0": 1, "U": 2}

    def point(rho: tuple) -> object:
        return {"x_L": rho[0], "x_0": rho[1], "x_U": rho[2], "y_U": rho[5]}[arg]

    def target(rho: tuple) -> object:
        return rho[3 + index[which]]

    def piece(method: str) -> Callable:
        return _PRINTED_PIECES[method][0 if arg == "x_L" else 1]

    def by_sympy() -> Outcome:
        return all_of([sym.identity(piece(m)(point(P.rho), P.rho), target(P.rho), P.anywhere(), m) for m in methods])

    def by_z3() -> Outcome:
        return all_of(
            [zsolve.prove(Z.assumptions(m != "lin"), piece(m)(point(Z.rho), Z.rho) == target(Z.rho)) for m in methods]
        )

    return {"sympy": by_sympy, "z3": by_z3}


def _lemma1(line: bool) -> Deciders:
    """Lemma 1 (line=False) or the first line of its proof (line=True), for f(x) = x and 1/x."""

    def claims(theta: tuple, y: object, prove_eq: Callable, reciprocal: bool) -> list[Outcome]:
        f = paper.reciprocal_f if reciprocal else paper.identity_f
        inverse = paper.lemma1_proof_line(y, theta, f) if line else paper.m(y, paper.lemma1_inverse_params(theta), f)
        return [prove_eq(paper.m(inverse, theta, f), y, theta, y, reciprocal)]

    def sympy_eq(lhs, rhs, theta, y, reciprocal) -> Outcome:
        nonzero = (theta[1], theta[3]) + ((y - theta[0],) if reciprocal else ())
        return sym.identity(lhs, rhs, sym.Domain(nonzero=nonzero))

    def z3_eq(lhs, rhs, theta, y, reciprocal) -> Outcome:
        hyps = [theta[1] != 0, theta[3] != 0] + ([y - theta[0] != 0] if reciprocal else [])
        return zsolve.prove(hyps, lhs == rhs)

    theta_s = sp.symbols("tau_y sigma_y tau_x sigma_x", real=True)
    theta_z = z3.Reals("tau_y sigma_y tau_x sigma_x")
    return {
        "sympy": lambda: all_of([c for r in (False, True) for c in claims(theta_s, P.y, sympy_eq, r)]),
        "z3": lambda: all_of([c for r in (False, True) for c in claims(theta_z, Z.y, z3_eq, r)]),
    }


def appendix_statements() -> list[AuditItem]:
    both_sides = (
        "O5 proves m(m⁻¹(y)) = y and m⁻¹(m(x)) = x; here: m(printed m⁻¹(y)) = y for "
        "f(x) = x and f(x) = 1/x (σ_x, σ_y ≠ 0, f's argument ≠ 0)"
    )
    return [
        AuditItem(
            "y_L = σ(x_L; ρ)",
            "App. A",
            "y_L = σ(x_L; ρ)",
            "identity for the printed σ_lin, σ_pwl, σ_hyp",
            _endpoint("L", "x_L", ("lin", "pwl", "hyp")),
        ),
        AuditItem(
            "y_U = σ(y_U; ρ)",
            "App. A",
            "y_U = σ(y_U; ρ)",
            "identity for the printed σ_lin (one counterexample refutes the general statement)",
            _endpoint("U", "y_U", ("lin",)),
            "y_U = σ(x_U; ρ)",
            _endpoint("U", "x_U", ("lin", "pwl", "hyp")),
        ),
        AuditItem(
            "y_0 = σ(x_0; ρ)",
            "App. A",
            "y_0 = σ(x_0; ρ) (anchored rescalers)",
            "identity for the printed σ_pwl, σ_hyp",
            _endpoint("0", "x_0", ("pwl", "hyp")),
        ),
        AuditItem(
            "Lemma 1",
            "App. A",
            "m⁻¹(y; τ_y, σ_y, τ_x, σ_x) = m(y; -τ_x/σ_x, 1/σ_x, -τ_y/σ_y, 1/σ_y)",
            both_sides,
            _lemma1(line=False),
        ),
        AuditItem(
            "Lemma 1, proof (first line)",
            "App. A",
            "m⁻¹(y) = (1/σ_x) f⁻¹((y - τ_y)/σ_y) - τ_x/σ_x",
            "m(that; θ) = y, f⁻¹ = f",
            _lemma1(line=True),
        ),
        AuditItem(
            "Lemma 2",
            "App. A",
            "σ⁻¹(y; ρ) = σ(y; P_x↔y ρ) for σ_lin, σ_pwl, σ_hyp",
            "the printed σ equal the code's (§3.2 rows) and O7 + O4 prove it for those",
            {
                m: (
                    lambda m=m: all_of(
                        [(rescalers.o7(r).deciders[m])() for r in rescalers.RESCALERS]
                        + [(rescalers.o4(r).deciders[m])() for r in rescalers.RESCALERS]
                    )
                )
                for m in ("sympy", "z3")
            },
        ),
    ]


# --------------------------------------------------------------------------------------------
# Appendix A: the decompositions, parameter by parameter, and conditions (3)
# --------------------------------------------------------------------------------------------
def _mixed_params(name: str, k: int) -> Callable:
    """Parameters with entry k as printed and the other three corrected."""
    printed = paper.PRINTED_DECOMPOSITIONS[name][0]
    corrected = paper.DECOMPOSITIONS[name][0]

    def params(rho: tuple) -> tuple:
        good = list(corrected(rho))
        good[k] = printed(rho)[k]
        return tuple(good)

    return params


def _decomposition_identity(name: str, params: Callable) -> Deciders:
    """σ = τ_y + σ_y f(σ_x x + τ_x) on the piece (σ_hyp: where D ≠ 0)."""
    method = name.split(",")[0]
    ((piece_name, piece, lo, hi),) = [d for d in rescalers._DECOMPOSED[method] if d[0] == name]
    f = paper.DECOMPOSITIONS[name][1]

    def by_sympy() -> Outcome:
        on_piece = P.on(P.x, P.rho[lo], P.rho[hi])
        nonzero = (P.g(paper.hyp_D(P.rho)),) if method == "hyp" else ()
        domain = sym.Domain(on_piece.cases, nonzero, on_piece.description)
        return sym.identity(piece(P.x, P.rho), paper.m(P.x, params(P.rho), f), domain)

    def by_z3() -> Outcome:
        hyps = Z.assumptions(method != "lin") + [Z.rho[lo] <= Z.x, Z.x <= Z.rho[hi]]
        hyps += [paper.hyp_D(Z.rho) != 0] if method == "hyp" else []
        return zsolve.prove(hyps, piece(Z.x, Z.rho) == paper.m(Z.x, params(Z.rho), f))

    return {"sympy": by_sympy, "z3": by_z3}


def _conditions(name: str, table: dict) -> Deciders:
    """Conditions (3) and σ_x, σ_y ≠ 0 with the parameters of ``table`` (σ = m(x; θ) is decided
    parameter by parameter in the rows above)."""
    method = name.split(",")[0]
    return {
        "sympy": lambda: all_of(rescalers.decomposition_claims_sympy(method, table, name, False)),
        "z3": lambda: all_of(rescalers.decomposition_claims_z3(method, table, name, False)),
    }


_LABEL = {"lin": "σ_lin", "pwl,L": "σ_pwl,L", "pwl,U": "σ_pwl,U", "hyp": "σ_hyp"}


def decompositions() -> list[AuditItem]:
    items = []
    for name in paper.DECOMPOSITIONS:
        extra = f" ({paper.HYP_D_TEXT})" if name == "hyp" else ""
        for k, pname in enumerate(paper.PARAM_NAMES):
            corrected_text = paper.CORRECTED_TEXT.get((name, k))
            items.append(
                AuditItem(
                    f"{_LABEL[name]}: {pname}(ρ)",
                    "App. A",
                    paper.PRINTED_TEXT[name][k] + extra,
                    "σ = τ_y + σ_y f(σ_x x + τ_x) with this entry as printed, the other three corrected"
                    + (", where D ≠ 0" if name == "hyp" else ""),
                    _decomposition_identity(name, _mixed_params(name, k)),
                    corrected_text,
                    _decomposition_identity(name, paper.DECOMPOSITIONS[name][0]) if corrected_text else None,
                )
            )
        printed_ok = all((name, k) not in paper.CORRECTED_TEXT for k in range(4))
        items.append(
            AuditItem(
                f"{_LABEL[name]}: conditions (3)",
                "App. A",
                "τ_y(Pρ) = -τ_x/σ_x, σ_y(Pρ) = 1/σ_x, τ_x(Pρ) = -τ_y/σ_y, σ_x(Pρ) = 1/σ_y (printed parameters)",
                "(3) and σ_x, σ_y ≠ 0 for the printed parameters" + (", where D ≠ 0" if name == "hyp" else ""),
                _conditions(name, paper.PRINTED_DECOMPOSITIONS),
                None
                if printed_ok
                else "(3) holds with the corrected σ_y (where D ≠ 0); the printed σ_y breaks "
                "σ_y(Pρ) = 1/σ_x(ρ) and σ_x(Pρ) = 1/σ_y(ρ)",
                None if printed_ok else _conditions(name, paper.DECOMPOSITIONS),
            )
        )
    items.append(_hyp_existence())
    return items


def _hyp_existence() -> AuditItem:
    """App. A: σ_hyp is a scaled 1/x -- its parameters divide by D, which can vanish."""

    def by_sympy() -> Outcome:
        return sym.sign(paper.hyp_D(P.rho), "!=0", P.anywhere(), "D ≠ 0")

    def by_z3() -> Outcome:
        return zsolve.prove(Z.assumptions(True), paper.hyp_D(Z.rho) != 0)

    return AuditItem(
        "σ_hyp is a translated and scaled f(x) = 1/x",
        "App. A",
        "σ_hyp can be rewritten as a transformed version of the involution f(x) = 1/x (every ρ)",
        f"the parameters are defined: {paper.HYP_D_TEXT} ≠ 0 for every admissible ρ",
        {"sympy": by_sympy, "z3": by_z3},
        "only where D ≠ 0 (⟺ q ≠ 0); where D = 0 (the anchor splits both intervals in the same "
        "ratio, e.g. symmetric bounds with a centred anchor) σ_hyp = σ_lin, a scaled f(x) = x",
        {"sympy": rescalers.hyp_degenerate_sympy, "z3": rescalers.hyp_degenerate_z3},
    )


def items() -> list[AuditItem]:
    """Every audited formula, in the paper's order."""
    return section_3_2() + appendix_statements() + decompositions()
