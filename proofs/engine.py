"""The proof engine: obligations, two independent deciders (sympy, z3) and how verdicts combine.

An :class:`Obligation` is one mathematical statement about one rescaler, with one *decider* per
method. Each decider builds its own expressions by calling the code under test (sympy symbols for
the sympy decider, z3 reals for the z3 decider), so the two methods share no intermediate result:

* **sympy** -- every claim is reduced to facts about polynomials that are checked by expansion, never
  by ``simplify``: an identity holds iff the numerator of ``lhs - rhs`` expands to the zero
  polynomial (plus every denominator is certified non-zero on the domain); a sign claim holds iff,
  after substituting positive gap variables (x_0 = x_L + d1, ...), the expression is a product of
  polynomial factors whose coefficients all have one sign (:mod:`proofs.sym`).
* **z3** -- the claim's negation, conjoined with the domain and "some divisor is 0", is handed to
  z3's nonlinear real arithmetic; ``unsat`` proves the claim *and* that it is well-defined
  (:mod:`proofs.zsolve`).

A failed verdict always comes with a witness (an exact rational point or a z3 model); a claim
neither prover can settle is ``unknown``. A decider that raises (e.g. a planted bug makes the code
divide by zero) is a ``failed`` verdict whose detail names the error: the obligation could not be
established about the code as it is.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

PROVED, FAILED, UNKNOWN = "proved", "failed", "unknown"


class RhoOrder:
    """ρ = (x_L, x_0, x_U, y_L, y_0, y_U) and its swap P ρ (Lemma 2), over any prover's variables
    (the subclass sets ``xL, x0, xU, yL, y0, yU``)."""

    @property
    def rho(self) -> tuple:
        return (self.xL, self.x0, self.xU, self.yL, self.y0, self.yU)

    @property
    def swapped(self) -> tuple:
        """P ρ: the x- and y- entries exchanged."""
        return (self.yL, self.y0, self.yU, self.xL, self.x0, self.xU)


@dataclass(frozen=True)
class Outcome:
    """One decider's verdict on one obligation.

    :param verdict: ``"proved"``, ``"failed"`` or ``"unknown"``.
    :param detail: the witness of a failure, the reason for unknown, or a one-line proof summary.
    """

    verdict: str
    detail: str = ""


def all_of(outcomes: Iterable[Outcome], proof: str = "") -> Outcome:
    """Conjunction: proved iff every part is; failed if any part is (first failure's detail)."""
    outcomes = list(outcomes)
    for verdict in (FAILED, UNKNOWN):
        for out in outcomes:
            if out.verdict == verdict:
                return out
    return Outcome(PROVED, proof)


@dataclass
class Obligation:
    """A statement and its deciders.

    :param id: ``"O1"`` ... ``"O7"`` (issue 3), ``"C1"``/``"C2"`` (link to the code), ``"R1"``... (RSS).
    :param rescaler: ``"lin"``, ``"pwl"``, ``"hyp"`` or ``"rss"``.
    :param statement: the statement in words and formulas, as the report prints it.
    :param deciders: method name -> zero-argument function returning an :class:`Outcome`.
    :param depends: ids of obligations (same rescaler, same method) the statement is derived from.
    """

    id: str
    rescaler: str
    statement: str
    deciders: dict[str, Callable[[], Outcome]]
    depends: tuple[str, ...] = ()
    required: bool = True


@dataclass
class Row:
    """One (obligation, method) result: a row of the report table and of the JSON."""

    id: str
    rescaler: str
    statement: str
    method: str
    verdict: str
    seconds: float
    detail: str = ""
    required: bool = True

    def as_json(self) -> dict:
        return {
            "id": self.id,
            "rescaler": self.rescaler,
            "statement": self.statement,
            "method": self.method,
            "verdict": self.verdict,
            "seconds": round(self.seconds, 4),
            "detail": self.detail,
            "required": self.required,
        }


def _run_one(fn: Callable[[], Outcome]) -> tuple[Outcome, float]:
    start = time.perf_counter()
    try:
        out = fn()
    except Exception as err:  # the code under test may raise; that is a failed obligation
        out = Outcome(FAILED, f"error: {type(err).__name__}: {err}")
    return out, time.perf_counter() - start


def decide_all(obligations: list[Obligation]) -> list[Row]:
    """Run every decider of every obligation; apply ``depends`` (own claims ∧ dependencies)."""
    rows: list[Row] = []
    verdicts: dict[tuple[str, str, str], Outcome] = {}
    for ob in obligations:
        for method, fn in ob.deciders.items():
            out, seconds = _run_one(fn)
            deps = [verdicts.get((d, ob.rescaler, method), Outcome(UNKNOWN, f"{d} not decided")) for d in ob.depends]
            if deps:
                named = [Outcome(o.verdict, f"via {d}: {o.detail}") for d, o in zip(ob.depends, deps)]
                out = all_of([out, *named], out.detail)
            verdicts[(ob.id, ob.rescaler, method)] = out
            rows.append(Row(ob.id, ob.rescaler, ob.statement, method, out.verdict, seconds, out.detail, ob.required))
    return rows


@dataclass
class Summary:
    """What ``sdab prove`` concludes from the rows.

    :param ok: every required row proved and, where both provers ran, they agree.
    """

    ok: bool
    not_proved: list[Row] = field(default_factory=list)
    disagreements: list[tuple[str, str]] = field(default_factory=list)


def summarize(rows: list[Row]) -> Summary:
    """Exit status logic: all required rows proved, and sympy and z3 give the same verdict."""
    not_proved = [r for r in rows if r.required and r.verdict != PROVED]
    by_key: dict[tuple[str, str], dict[str, str]] = {}
    for r in rows:
        by_key.setdefault((r.id, r.rescaler), {})[r.method] = r.verdict
    disagreements = [
        key
        for key, methods in by_key.items()
        if "sympy" in methods and "z3" in methods and methods["sympy"] != methods["z3"]
    ]
    return Summary(not not_proved and not disagreements, not_proved, disagreements)
