"""``sdab check``: prove or refute a bound spec's obligations for *every* state of its domain.

Obligations, per action dim d (``rescale`` selects which apply):

* ``well-defined[d]`` -- a_L, a_U (and a_0 for pwl/hyp) are finite real numbers: some Piecewise
  case matches (decided on the branch actually taken), no division by zero, no non-integer power of
  a negative number (odd roots too) or negative power of 0, no log of a non-positive number;
* ``non-empty[d]`` -- a_L(s) <= a_U(s);
* ``inside-action-space[d]`` -- act_low <= a_L(s) and a_U(s) <= act_high;
* ``anchor-feasible[d]`` -- pwl: a_L <= a_0 <= a_U; hyp: a_L < a_0 < a_U or a_L = a_0 = a_U
  (σ_hyp needs the anchor strictly inside; a degenerate interval at the anchor is allowed, as in
  :func:`sdab_verify.rescale.anchor_feasible`).

The non-well-defined obligations are checked where the bounds are defined (a state where a bound is
undefined is a counterexample of ``well-defined``).

Before any obligation: the spec is compared with its environment (when installed; a mismatch is
exit 2) and the domain -- box and relations -- must provably contain a state (an empty domain is a
spec error, exit 2: it would prove everything vacuously).

Method (sound first):

1. **Falsification** first: random states, points on and one ulp beside every threshold
   (predicates, Min/Max switch points, sqrt/denominator zeros) and their pairwise corners, and a
   hypothesis search, all projected onto the spec's relations (cos²+sin² = 1) and evaluated with
   the *compiled* evaluator -- a violation found here is a real violation of the executed bounds.
   Obligations it refutes are not re-proved; the others go to the prover, which cross-checks
   (its own counterexamples must re-evaluate as real violations too).
2. **Exact decomposition** of each violation goal: Max(d_i) < 0 iff every d_i < 0, Min(d_i) < 0 iff
   some d_i < 0, a Piecewise splits into its cases (substituted everywhere), and a conjunction is
   refuted as soon as a part of it is -- the piecewise-affine part first.
3. **Region split** of piecewise-affine goals: every affine relational form is split three ways
   (< 0, = 0, > 0), which decides all relationals of that form at once and keeps strict
   predicates strict; Min / Max / Abs of affine terms split on their comparisons. Partial regions
   are pruned only with an exact proof.
4. **Affine regions**: single-variable systems are decided by exact rational interval reasoning;
   others by an LP (cvxpy/HiGHS) maximizing the slack t of "region ∧ violation" with t on every
   strict row (empty iff t* <= 0), confirmed **exactly**: the dual vector is rationalized and
   checked in ``fractions.Fraction`` (y >= 0, Mᵀy = e_t, hᵀy <= 0; or a Farkas ray Mᵀy = 0,
   hᵀy < 0 when the LP is infeasible), so no proof rests on a solver tolerance. If the certificate
   cannot be made exact, z3 (exact linear real arithmetic) decides the region instead.
5. **Nonlinear goals** (sqrt, products, division, Min/Max/Piecewise over nonlinear terms): z3's
   nonlinear real arithmetic on the polynomial form (sqrt u -> r with r >= 0, r² = u).
6. **Relations** (e.g. cos²θ + sin²θ = 1) are over-approximated by the box in the LP and interval
   steps (sound: the box contains every real state). A witness found only in the box is projected
   onto the relations and re-evaluated; if it is not a real violation, z3 re-decides the region
   *with* the relations (exact); only if z3 cannot, the verdict is ``unknown`` with the reason.

Proofs are about the exact real semantics (parameters are exact rationals, see
:mod:`sdab_verify.spec`; a constant inside a ``Piecewise`` condition is the double the evaluator
compares against, :mod:`~sdab_verify.check.as_run`); rounding in the compiled float evaluator is probed by the falsifier's
threshold ± 1 ulp points and, at run time, the spec's runtime guard enforces every proved bound
obligation on the float values (docs/check.md, "What proved guarantees at run time").

Every ``counterexample`` is a concrete state re-evaluated with the compiled evaluator; a violation
that only exists in exact arithmetic at a point no float reproduces is reported as ``unknown``.
Exit codes: 0 all proved, 1 a counterexample or unknown (an internal failure is ``unknown`` with a
one-line reason), 2 bad input.

Layout of this package (one stage per module, in the order a check runs):

* :mod:`~sdab_verify.check.environment` -- the spec compared with ``gymnasium.make(env_id)``;
* :mod:`~sdab_verify.check.obligations` -- the obligations and their float violation masks;
* :mod:`~sdab_verify.check.falsify` -- the falsifier and the confirmation of witnesses;
* :mod:`~sdab_verify.check.as_run` -- the spec as the prover reads it (conditions compare against
  the doubles the evaluator runs; a comparison it cannot model exactly is a free truth value);
* :mod:`~sdab_verify.check.float_order` -- when an order proved exactly holds between the float
  values (the float32 part of ``non-empty``, ``anchor-feasible``): structure, rounding order, or
  a margin above a rigorous float64 error bound;
* :mod:`~sdab_verify.check.forms`, :mod:`~sdab_verify.check.context` -- exact affine forms, atoms, caches;
* :mod:`~sdab_verify.check.goals` -- the goal solver (exact decomposition);
* :mod:`~sdab_verify.check.regions` -- the region splitter;
* :mod:`~sdab_verify.check.lp` -- exact intervals and the LP with exactly checked certificates;
* :mod:`~sdab_verify.check.z3enc` -- the z3 encoder;
* :mod:`~sdab_verify.check.core` -- :func:`check` / :func:`check_all` (the domain must contain a state);
* :mod:`~sdab_verify.check.fuzz` -- the soundness fuzzer (generated specs, exact re-evaluation);
* :mod:`~sdab_verify.check.results`, :mod:`~sdab_verify.check.report`, :mod:`~sdab_verify.check.bench`,
  :mod:`~sdab_verify.check.cli` -- results, the Markdown report, the benchmark and ``sdab check``.
"""

from __future__ import annotations

from sdab_verify.check.bench import bench_check
from sdab_verify.check.cli import add_arguments, run_cli
from sdab_verify.check.core import check, check_all, shipped_specs
from sdab_verify.check.report import render_report, write_report
from sdab_verify.check.results import CheckResult, ObligationResult
from sdab_verify.vocab import RESCALERS, VERDICTS

__all__ = [
    "CheckResult",
    "ObligationResult",
    "RESCALERS",
    "VERDICTS",
    "add_arguments",
    "bench_check",
    "check",
    "check_all",
    "render_report",
    "run_cli",
    "shipped_specs",
    "write_report",
]
