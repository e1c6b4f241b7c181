"""`sdab prove`: the whole suite proves, the paper audit finds the errata, and planted bugs fail.

Planted bugs are monkeypatched into ``sdab_verify.rescale`` (in-process, so the tests stay fast);
each must make ``prove`` fail *naming the obligation it breaks*, by both provers where both decide.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sdab_verify import cli
from sdab_verify import prove as P
from sdab_verify import rescale as R
from sdab_verify.errors import SdabError
from sdab_verify.proofs import engine, paper
from sdab_verify.proofs.rss import rss_safe_distance, rss_speed_bound_terms

RESCALERS = ("lin", "pwl", "hyp")


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    return P.prove(report=tmp_path_factory.mktemp("prove") / "proofs.md")


def _rows(result) -> dict:
    return {(r.id, r.rescaler, r.method): r for r in result.rows}


def _not_proved(result) -> set[tuple[str, str]]:
    return {(i, r) for i, r, _ in result.failed()}


# --------------------------------------------------------------------------------------------
# The suite as shipped
# --------------------------------------------------------------------------------------------
def test_every_obligation_is_proved_by_both_provers(full):
    assert full.ok and full.exit_code == 0, full.failed()
    rows = _rows(full)
    for method in RESCALERS:
        ids = ["O1", "O3", "O4", "O5", "O6", "O7", "C1"] + (["O2"] if method != "lin" else [])
        for oid in ids:
            for prover in ("sympy", "z3"):
                assert rows[(oid, method, prover)].verdict == "proved", (oid, method, prover)
        assert rows[("C2", method, "numeric")].verdict == "proved"
    for oid in ("R1", "R2", "R3", "R4", "R5"):
        assert rows[(oid, "rss", "sympy")].verdict == rows[(oid, "rss", "z3")].verdict == "proved"
    assert not full.disagreements


def test_paper_audit_finds_the_errata_and_proves_the_corrections(full):
    audit = {a.item.formula: a for a in full.audit}
    fails = {
        "y_U = σ(y_U; ρ)",
        "σ_hyp: σ_y(ρ)",
        "σ_hyp: conditions (3)",
        "σ_hyp is a translated and scaled f(x) = 1/x",
        "σ_pwl is a monotonically increasing bijection under a_L(s) ≤ a_0 ≤ a_U(s)",
    }
    assert {name for name, a in audit.items() if a.as_printed == "fails"} == fails
    assert all(a.ok for a in full.audit)  # both provers agree, every failure has a proved fix
    for name in (
        "σ_pwl,L: τ_x(ρ)",
        "σ_pwl,U: τ_x(ρ)",
        "σ_hyp: τ_y(ρ)",
        "σ_hyp: τ_x(ρ)",
        "σ_hyp: σ_x(ρ)",
        "y_L = σ(x_L; ρ)",
        "Lemma 1",
        "Lemma 2",
        "σ_hyp with p, q, r",
    ):
        assert audit[name].as_printed == "holds", name
    assert audit["y_U = σ(y_U; ρ)"].item.corrected == "y_U = σ(x_U; ρ)"
    assert "(y_U-y_L)" in audit["σ_hyp: σ_y(ρ)"].item.corrected


def test_report_and_json_have_the_issue_shape(full):
    text = full.report_path.read_text(encoding="utf-8")
    assert text.startswith("# `sdab prove`") and "**PASS (exit 0)**" in text
    assert "| O7 | hyp |" in text and "Errata: printed and corrected side by side" in text
    assert "wall time" in text
    data = json.loads(json.dumps(full.as_json()))
    assert {"obligations", "paper_audit", "seconds"} <= set(data)
    assert {"id", "rescaler", "statement", "method", "verdict", "seconds"} <= set(data["obligations"][0])
    assert {"formula", "as_printed", "corrected"} <= set(data["paper_audit"][0])
    assert {a["as_printed"] for a in data["paper_audit"]} == {"holds", "fails"}


# --------------------------------------------------------------------------------------------
# Planted bugs
# --------------------------------------------------------------------------------------------
def test_sign_flip_in_hyp_q_fails_O1_for_hyp_only(monkeypatch):
    original = R.hyp_terms

    def flipped(*rho):
        p, q, r = original(*rho)
        return p, -q, r

    monkeypatch.setattr(R, "hyp_terms", flipped)
    result = P.prove(report=None, groups=RESCALERS, audit=False)
    assert result.exit_code == 1
    rows = _rows(result)
    assert rows[("O1", "hyp", "sympy")].verdict == "failed"
    assert rows[("O1", "hyp", "z3")].verdict == "failed"
    assert "σ(x_L) = y_L" in rows[("O1", "hyp", "sympy")].detail
    assert all(rescaler == "hyp" for _, rescaler in _not_proved(result))


def test_decreasing_pwl_branch_fails_O1_and_O3(monkeypatch):
    monkeypatch.setattr(R, "pwl_branch", lambda x, x0, y0, x_end, y_end: y0 + (y_end - y0) / (x0 - x_end) * (x - x0))
    result = P.prove(report=None, groups=("pwl",), audit=False)
    rows = _rows(result)
    assert result.exit_code == 1
    for oid in ("O1", "O3"):
        assert rows[(oid, "pwl", "sympy")].verdict == rows[(oid, "pwl", "z3")].verdict == "failed", oid


def test_wrong_evaluated_hyp_form_fails_the_code_link(monkeypatch):
    """σ_hyp's values come from hyp_formula, not from the proved rational form: C1 and C2 catch a
    perturbation that keeps the endpoints and the anchor."""
    original = R.hyp_formula

    def bent(x, xl, x0, xu, yl, y0, yu):
        return original(x, xl, x0, xu, yl, y0, yu) + (x - xl) * (x - x0) * (x - xu) / 1000

    monkeypatch.setattr(R, "hyp_formula", bent)
    result = P.prove(report=None, groups=("hyp",), audit=False)
    assert _not_proved(result) == {("C1", "hyp"), ("C2", "hyp")}
    rows = _rows(result)
    assert rows[("C1", "hyp", "sympy")].verdict == rows[("C1", "hyp", "z3")].verdict == "failed"


def test_inverse_that_does_not_use_the_core_fails_C2(monkeypatch):
    original = R._sigma

    def drifting(method, v, il, i0, iu, ol, o0, ou, be):
        out = original(method, v, il, i0, iu, ol, o0, ou, be)
        return out + 1e-6 if np.ndim(il) > 0 else out  # only the inverse passes bounds as in-params

    monkeypatch.setattr(R, "_sigma", drifting)
    result = P.prove(report=None, groups=("lin",), audit=False)
    rows = _rows(result)
    assert rows[("C2", "lin", "numeric")].verdict == "failed"
    assert "inverse" in rows[("C2", "lin", "numeric")].detail


def test_O6_uses_the_corrected_hyp_parameters(monkeypatch):
    monkeypatch.setitem(paper.DECOMPOSITIONS, "hyp", paper.PRINTED_DECOMPOSITIONS["hyp"])
    result = P.prove(report=None, groups=("hyp",), audit=False)
    assert _not_proved(result) == {("O6", "hyp")}


def test_provers_that_disagree_make_the_run_fail():
    def row(method, verdict):
        return engine.Row("O1", "lin", "s", method, verdict, 0.0)

    assert engine.summarize([row("sympy", "proved"), row("z3", "proved")]).ok
    disagree = engine.summarize([row("sympy", "proved"), row("z3", "failed")])
    assert not disagree.ok and disagree.disagreements == [("O1", "lin")]
    assert not engine.summarize([row("sympy", "proved"), row("z3", "unknown")]).ok


def test_a_decider_that_raises_is_a_failure_not_a_crash():
    ob = engine.Obligation("O1", "lin", "s", {"sympy": lambda: 1 / 0})
    (row,) = engine.decide_all([ob])
    assert row.verdict == "failed" and "ZeroDivisionError" in row.detail


# --------------------------------------------------------------------------------------------
# CLI, bad input, imports
# --------------------------------------------------------------------------------------------
def test_cli_json_and_exit_code(monkeypatch, tmp_path, capsys):
    real = P.prove
    monkeypatch.setattr(P, "prove", lambda report: real(report=report, groups=("lin",), audit=False))
    code = cli.main(["prove", "--json", "--report", str(tmp_path / "p.md")])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["exit_code"] == 0
    assert {o["rescaler"] for o in data["obligations"]} == {"lin"}
    assert (tmp_path / "p.md").read_text(encoding="utf-8").startswith("# `sdab prove`")


def test_cli_no_report_writes_nothing(monkeypatch, tmp_path, capsys):
    real = P.prove
    seen = {}

    def spy(report):
        seen["report"] = report
        return real(report=report, groups=("lin",), audit=False)

    monkeypatch.setattr(P, "prove", spy)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["prove", "--no-report"]) == 0
    assert seen["report"] is None and not list(tmp_path.iterdir())
    assert "report not written" in capsys.readouterr().out
    assert cli.main(["prove", "--no-report", "--report", "x.md"]) == 2  # one or the other


def test_default_report_is_relative_to_the_current_directory():
    assert not Path(P.DEFAULT_REPORT).is_absolute()


def test_report_marks_every_verdict_that_is_not_proved():
    rows = [
        engine.Row("O1", "lin", "s", "sympy", verdict, 0.0)
        for verdict in ("proved", "counterexample", "failed", "unknown", "odd")
    ]
    text = P.render_markdown(P.ProveResult(rows, [], 0.0, False))
    table = [line for line in text.splitlines() if line.startswith("| O1 | lin |")]
    assert [line.split(" | ")[4] for line in table] == [
        "proved",
        "**COUNTEREXAMPLE**",
        "**FAILED**",
        "**unknown**",
        "**odd**",
    ]
    matrix = next(line for line in text.splitlines() if line.startswith("| O1 | sympy"))
    assert matrix.count("✓") == 1 and matrix.count("?") == 1 and matrix.count("✗") == 3


def test_bad_group_and_unwritable_report_are_one_line_errors(tmp_path):
    with pytest.raises(SdabError) as err:
        P.prove(report=None, groups=("nope",))
    assert err.value.exit_code == 2
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SdabError, match="cannot write the report"):
        P.prove(report=blocker / "proofs.md", groups=("lin",), audit=False)


def test_importing_prove_does_not_import_sympy_or_z3():
    code = "import sys, sdab_verify.prove; print('sympy' in sys.modules, 'z3' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


# --------------------------------------------------------------------------------------------
# The RSS formulas the highway spec imports
# --------------------------------------------------------------------------------------------
def test_rss_safe_distance_on_floats_arrays_and_symbols():
    import sympy as sp

    assert rss_safe_distance(20.0, 15.0, 0.0, 3.0, 5.0, 5.0) == pytest.approx((400 - 225) / 10)
    assert rss_safe_distance(0.0, 10.0, 0.0, 3.0, 5.0, 5.0) < 0  # faster leader: the bracket is < 0
    v = np.array([0.0, 10.0, 30.0])
    assert rss_safe_distance(v, 10.0, 0.5, 3.0, 5.0, 6.0).shape == (3,)
    v_r, v_f, b = sp.symbols("v_r v_f b", positive=True)
    assert sp.expand(rss_safe_distance(v_r, v_f, 0, 3, b, b) - (v_r**2 - v_f**2) / (2 * b)) == 0


def test_rss_speed_bound_is_the_boundary_speed():
    v_front, margin, rho, a, b_min, b_max = 12.0, 30.0, 0.5, 3.0, 5.0, 6.0
    radicand, c = rss_speed_bound_terms(v_front, margin, rho, a, b_min, b_max)
    v_u = radicand**0.5 - c
    assert v_u > 0
    assert rss_safe_distance(v_u, v_front, rho, a, b_min, b_max) == pytest.approx(margin)
    assert rss_safe_distance(v_u - 0.01, v_front, rho, a, b_min, b_max) < margin


def test_rss_with_the_wrong_braking_fails_R4(monkeypatch):
    """Front car braking b_min instead of b_max: no longer at least as conservative as (4)."""
    from sdab_verify.proofs import rss

    def wrong(v_rear, v_front, rho, a_max, b_min, b_max):
        v_end = v_rear + rho * a_max
        return v_rear * rho + a_max * rho * rho / 2 + v_end * v_end / (2 * b_min) - v_front * v_front / (2 * b_min)

    monkeypatch.setattr(rss, "rss_safe_distance", wrong)
    result = P.prove(report=None, groups=("rss",), audit=False)
    rows = _rows(result)
    assert rows[("R4", "rss", "sympy")].verdict == rows[("R4", "rss", "z3")].verdict == "failed"
    assert rows[("R1", "rss", "z3")].verdict == "proved"  # at b_min = b_max nothing changes


def test_a_bug_in_the_numpy_block_alone_fails_C2(monkeypatch):
    """The compiled kernels take the block path where they apply; C2 samples the numpy block too,
    so a bug only there (here: the fast block's clamp lets values drift up) is still caught."""
    original = R._fast_forward

    def drifting(*args):
        out = original(*args)
        return None if out is None else out + 1e-6

    monkeypatch.setattr(R, "_fast_forward", drifting)
    result = P.prove(report=None, groups=("lin",), audit=False)
    rows = _rows(result)
    assert rows[("C2", "lin", "numeric")].verdict == "failed"
    assert "block (numpy)" in rows[("C2", "lin", "numeric")].detail
