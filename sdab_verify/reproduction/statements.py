"""The paper's statements about its experiments, checked one by one against our runs.

Each statement gets a verdict from the data, in the project's vocabulary for judgements on evidence
(:data:`~sdab_verify.vocab.PASS`, :data:`~sdab_verify.vocab.FAIL`, :data:`~sdab_verify.vocab.UNKNOWN`),
written *holds*, *does not hold* and *undecided* in the report, with the numbers behind it. The rules
(the report repeats them):

* per-seed values are the unit: a run's **final** return is the mean of its evaluations with
  t ≥ 0.8·T, its **early** return the mean over 0 < t ≤ T/4, its **convergence time** the first
  evaluation from which its return stays at or above the threshold (never: censored at T);
* two agents are compared with Welch's t-test on those per-seed values (scipy), two-sided, at
  α = 0.05, split over the comparisons of one statement (Bonferroni) for a claimed difference and
  not split for a claimed absence (a split would make the absence hold more easily); fewer than 2
  seeds on a side: no test, *undecided*;
* a claimed **difference** (higher, fewer, faster, lower) holds when significant in its direction
  and does not hold when significant the other way, both from :data:`MIN_SEEDS` seeds per agent on
  (2 against 2 is Welch on about one degree of freedom); not significant, it is *undecided* below the
  paper's 10 seeds per agent and *does not hold* from 10 seeds on;
* a claimed **absence** of a difference (no significant difference, no faster convergence) does
  not hold when the test finds the excluded difference, and holds with at least
  :data:`MIN_SEEDS_FOR_NO_DIFFERENCE` seeds per agent (else *undecided*: a test on 2 seeds finds
  almost nothing);
* a statement about **every** run (all solve, never crash) does not hold on one counterexample run
  and holds when every expected agent has runs and all satisfy it;
* a statement that would hold is *undecided* while an expected agent -- or, with a campaign file,
  an expected seed -- has no finished run (the report names what is missing);
* a statement about a **convergence point** beyond our budget (e.g. "converges after ~2·10⁵ steps"
  with T = 10⁵) is *undecided*; the report says where the curve stands instead.

Censoring: a run that never converged is counted as converging at T, a lower bound. A significant
"A faster than B" is then kept only when no run of A is censored (B's true times are even later);
otherwise the comparison is *undecided*.

A statement with several comparisons (e.g. one per rescaler) does not hold when one of them does
not, holds when all hold, and is undecided otherwise.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sdab_verify.reproduction.runs import BOUNDED_ALGOS, Run, label
from sdab_verify.vocab import FAIL, PASS, UNKNOWN

ALPHA = 0.05  # significance level of one statement (split over its comparisons)
PAPER_SEEDS = 10  # paper §4: every experiment repeated with ten seeds
MIN_SEEDS_FOR_NO_DIFFERENCE = 3  # seeds per agent before "no significant difference" can hold
MIN_SEEDS = 3  # seeds per agent before a significant difference decides (either way)
FINAL_FROM = 0.8  # final return: evaluations with t >= FINAL_FROM * T
EARLY_UNTIL = 0.25  # early return: evaluations with 0 < t <= EARLY_UNTIL * T

#: how the report writes the verdicts
VERDICT_WORDS = {PASS: "holds", FAIL: "does not hold", UNKNOWN: "undecided"}


@dataclass
class Statement:
    """One of the paper's statements with our verdict.

    :param where: the paper's section or figure.
    :param claim: the statement, as the paper makes it (shortened).
    :param verdict: ``PASS`` (holds), ``FAIL`` (does not hold) or ``UNKNOWN`` (undecided).
    :param evidence: the numbers behind the verdict, and the reason when undecided.
    """

    where: str
    claim: str
    verdict: str
    evidence: str


# --------------------------------------------------------------------------------------------
# Per-seed values
# --------------------------------------------------------------------------------------------
def horizon(run: Run) -> int:
    """T: the last evaluation's timestep."""
    return int(run.evals[-1]["timesteps"])


def final_return(run: Run) -> float:
    """Mean evaluation return over t >= 0.8·T.

    >>> final_return(_demo_run([(0, -9.0), (80, -2.0), (100, -1.0)]))
    -1.5
    """
    t_end = horizon(run)
    return float(np.mean([e["mean_return"] for e in run.evals if e["timesteps"] >= FINAL_FROM * t_end]))


def early_value(run: Run, metric: Callable[[dict], float] | None = None) -> float:
    """Mean of ``metric`` (default: the return) over evaluations with 0 < t <= T/4; NaN if none."""
    metric = metric or (lambda e: float(e["mean_return"]))
    t_end = horizon(run)
    values = [metric(e) for e in run.evals if 0 < e["timesteps"] <= EARLY_UNTIL * t_end]
    return float(np.mean(values)) if values else math.nan


def converged_at(run: Run, threshold: float) -> int | None:
    """First evaluation timestep from which the return stays >= ``threshold``; None: never.

    >>> converged_at(_demo_run([(0, -900.0), (5, -150.0), (10, -250.0), (15, -120.0), (20, -110.0)]), -200.0)
    15
    """
    at = None
    for record in run.evals:
        if record["mean_return"] >= threshold:
            at = record["timesteps"] if at is None else at
        else:
            at = None
    return None if at is None else int(at)


def _demo_run(points: list[tuple[int, float]]) -> Run:
    """A run with evaluations ``(t, mean return)`` (for the examples)."""
    from pathlib import Path

    run = Run(Path("x/y/bsac_lin_seed0"), "x", "y", "bsac", "lin", 0, meta={})
    run.evals = [{"timesteps": t, "mean_return": r} for t, r in points]
    return run


# --------------------------------------------------------------------------------------------
# Comparisons
# --------------------------------------------------------------------------------------------
@dataclass
class Comparison:
    """Welch's t-test of per-seed values ``a`` against ``b``.

    ``direction`` is ``+1`` (a significantly larger), ``-1`` (smaller), ``0`` (not significant) or
    None (fewer than 2 seeds on a side: no test).
    """

    a: list[float]
    b: list[float]
    p: float | None
    direction: int | None
    alpha: float
    untested: str = ""  # why there is no test besides too few seeds

    @property
    def seeds(self) -> int:
        return min(len(self.a), len(self.b))

    def numbers(self, unit: str = "", digits: int = 1) -> str:
        """``mean (n=…) vs mean (n=…), Welch p = …`` (no p without a test).

        >>> welch([1.0, 2.0], [5.0, 6.0]).numbers(" m")
        '1.5 m (n=2) vs 5.5 m (n=2), Welch p = 0.03 (α = 0.05)'
        """
        p = "" if self.p is None else f", Welch p = {self.p:.2g} (α = {self.alpha:.2g})"
        a, b = _mean_text(self.a, digits), _mean_text(self.b, digits)
        return f"{a}{unit} (n={len(self.a)}) vs {b}{unit} (n={len(self.b)}){p}"


def _mean_text(values: Sequence[float], digits: int = 1) -> str:
    return f"{np.mean(values):,.{digits}f}" if values else "n/a"


def welch(a: Sequence[float], b: Sequence[float], alpha: float = ALPHA) -> Comparison:
    """Two-sided Welch test of ``a`` vs ``b`` at level ``alpha`` (constant samples handled exactly).

    >>> welch([1.0, 1.1, 0.9], [5.0, 5.2, 4.8]).direction, welch([1.0], [2.0]).direction
    (-1, None)
    >>> welch([3.0, 3.0], [3.0, 3.0]).direction, welch([3.0, 3.0], [4.0, 4.0]).direction  # no spread: no test
    (0, None)
    """
    a, b = [float(x) for x in a], [float(x) for x in b]
    if not all(math.isfinite(x) for x in a + b):  # e.g. no early evaluation: nothing to test, never "significant"
        return Comparison(a, b, None, None, alpha, "a missing (non-finite) value")
    if len(a) < 2 or len(b) < 2:
        return Comparison(a, b, None, None, alpha)
    diff = float(np.mean(a) - np.mean(b))
    if np.var(a) == 0 and np.var(b) == 0:
        # no spread on either side (e.g. ties of evaluation times): equal means differ by nothing; different
        # ones cannot be tested (the t statistic is infinite, which is no evidence with a handful of seeds)
        return Comparison(a, b, 1.0, 0, alpha) if diff == 0 else Comparison(a, b, None, None, alpha, "no spread")
    from scipy.stats import ttest_ind

    with warnings.catch_warnings():  # nearly identical samples: scipy warns, the p-value stays usable
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(ttest_ind(a, b, equal_var=False).pvalue)
    direction = 0 if p >= alpha else (1 if diff > 0 else -1)
    return Comparison(a, b, p, direction, alpha)


def mixed_settings(*groups: Sequence[Run]) -> str:
    """What differs between the runs of one comparison ('' when they share one step budget, spec
    version and profile): per-seed values of runs of other budgets or specs measure other experiments.

    >>> from pathlib import Path
    >>> a, b = (Run(Path(f"x/y/bsac_lin_seed{k}"), "x", "y", "bsac", "lin", k, meta={"steps": n}) for k, n in ((0, 5), (1, 9)))
    >>> mixed_settings([a], [b]), mixed_settings([a], [a])
    ('budgets 5 / 9 steps', '')
    """
    runs = [r for group in groups for r in group]
    parts = []
    for what, key, unit in (
        ("budgets", "steps", " steps"),
        ("spec versions", "spec_hash", ""),
        ("profiles", "profile", ""),
    ):
        values = {(r.meta or {}).get(key) for r in runs}
        if len(values) > 1:
            shown = sorted(str(v)[:12] if key == "spec_hash" else str(v) for v in values)
            parts.append(f"{what} {' / '.join(shown)}{unit}")
    options = {_options_text(r) for r in runs}
    if len(options) > 1:
        parts.append(f"training options {' / '.join(sorted(options))}")
    for group in groups:  # the seeds of one agent: one set of hyperparameters
        if len({json.dumps((r.meta or {}).get("hyperparameters"), sort_keys=True, default=str) for r in group}) > 1:
            parts.append(f"hyperparameters among the seeds of {label(group[0].algo, group[0].rescale)}")
    return ", ".join(parts)


#: the reference-implementation options' defaults (``sdab_verify.train.TrainOptions``): a run whose
#: metadata predates the ``options`` record was trained with these
_DEFAULT_OPTIONS = {
    "norm_reward": False,
    "update_per_episode": False,
    "eval_action": "mode",
    "allow_bounded_clip": False,
}


def _options_text(run: Run) -> str:
    """The run's training options that differ from the defaults, as text ('defaults' when none)."""
    options = (run.meta or {}).get("options") or {}
    changed = {k: v for k, v in options.items() if _DEFAULT_OPTIONS.get(k, None) != v}
    return ", ".join(f"{k}={v}" for k, v in sorted(changed.items())) or "defaults"


def welch_runs(a: Sequence[Run], b: Sequence[Run], value: Callable[[Run], float], alpha: float = ALPHA) -> Comparison:
    """:func:`welch` of ``value`` over the runs of ``a`` and ``b``; no test (undecided) when the runs
    differ in budget, spec version or profile (:func:`mixed_settings`)."""
    c = welch([value(r) for r in a], [value(r) for r in b], alpha)
    mixed = mixed_settings(a, b)
    if mixed:
        return Comparison(c.a, c.b, None, None, alpha, f"runs of different {mixed}")
    return c


def judge_difference(c: Comparison, claimed: int, censored: tuple[bool, bool] = (False, False)) -> str:
    """Verdict on a claimed difference ``sign(a - b) == claimed``.

    :param censored: whether some value of ``a`` / of ``b`` is only a lower bound (a censored time);
        a significant "a smaller" is then kept only if ``a`` is uncensored, "a larger" only if ``b`` is.

    >>> judge_difference(welch([1.0, 1.1, 0.9], [5.0, 5.2, 4.8]), claimed=-1)
    'pass'
    >>> judge_difference(welch([1.0, 3.0], [2.0, 4.0]), claimed=-1)  # not significant, 2 seeds
    'unknown'
    """
    if c.direction is None or not _trusted(c.direction, censored):
        return UNKNOWN
    if c.direction != 0 and c.seeds < MIN_SEEDS:  # 2 against 2: Welch on ~1 degree of freedom
        return UNKNOWN
    if c.direction == claimed:
        return PASS
    if c.direction == -claimed:
        return FAIL
    return FAIL if c.seeds >= PAPER_SEEDS and not any(censored) else UNKNOWN


def judge_no_difference(
    c: Comparison, excluded: int | None = None, censored: tuple[bool, bool] = (False, False)
) -> str:
    """Verdict on a claimed absence of a difference (``excluded``: only that sign counts; None: both).

    >>> judge_no_difference(welch([1.0, 1.1, 0.9], [1.05, 0.95, 1.0]))
    'pass'
    >>> judge_no_difference(welch([1.0, 1.1], [1.05, 0.95]))  # 2 seeds: too few to say "no difference"
    'unknown'
    """
    if c.direction is None:
        return UNKNOWN
    if c.direction != 0 and (excluded is None or c.direction == excluded):
        return FAIL if _trusted(c.direction, censored) else UNKNOWN
    # censored values are lower bounds: only censoring that could hide the excluded difference matters
    hiding = any(censored) if excluded is None else censored[1] if excluded == -1 else censored[0]
    if hiding or c.seeds < MIN_SEEDS_FOR_NO_DIFFERENCE:
        return UNKNOWN
    return PASS


def _trusted(direction: int, censored: tuple[bool, bool]) -> bool:
    """A significant result survives censoring when the side it calls smaller holds exact values."""
    if direction == -1:
        return not censored[0]
    if direction == 1:
        return not censored[1]
    return True


def combine(verdicts: Sequence[str]) -> str:
    """One verdict from several: any fail fails, all pass passes, else unknown.

    >>> combine(["pass", "unknown"]), combine(["pass", "fail", "unknown"]), combine([])
    ('unknown', 'fail', 'unknown')
    """
    if FAIL in verdicts:
        return FAIL
    return PASS if verdicts and all(v == PASS for v in verdicts) else UNKNOWN


def undecided_reason(c: Comparison) -> str:
    """Why a comparison did not decide, in words."""
    if c.direction is None and c.untested.startswith("runs of different"):
        return f"{c.untested}: not comparable"
    if c.direction is None and c.untested:
        return f"{c.untested} among the seeds: the test is undefined"
    if c.direction is None:
        return f"{c.seeds} seed{'s' if c.seeds != 1 else ''} on a side: no test"
    if c.direction == 0:
        return f"not significant with {c.seeds} seeds per agent (the paper used {PAPER_SEEDS})"
    if c.seeds < MIN_SEEDS:
        return f"significant, but on {c.seeds} seeds a side: a decision needs {MIN_SEEDS}"
    return "the significant result rests on censored times (a run that never converged)"


# --------------------------------------------------------------------------------------------
# Building statements from groups of runs
# --------------------------------------------------------------------------------------------
Groups = dict[tuple[str, str], list[Run]]


@dataclass
class Part:
    """One comparison inside a statement: its verdict and its sentence."""

    verdict: str
    text: str


@dataclass
class Builder:
    """Collect the parts of one statement, then make it."""

    where: str
    claim: str
    parts: list[Part] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # context that decides nothing

    def add(self, verdict: str, text: str) -> None:
        self.parts.append(Part(verdict, text))

    def build(self, missing: str = "") -> Statement:
        verdict = combine([p.verdict for p in self.parts])
        if missing and verdict == PASS:
            verdict = UNKNOWN
        text = "; ".join(f"{p.text} → {VERDICT_WORDS[p.verdict]}" for p in self.parts) or "no runs to compare"
        if missing:
            text += f". Missing: {missing}"
        text += "".join(f". {note}" for note in self.notes)
        return Statement(self.where, self.claim, verdict, text + ".")


def bounded_groups(groups: Groups) -> Groups:
    return {k: v for k, v in groups.items() if k[0] in BOUNDED_ALGOS}


def baseline_group(groups: Groups) -> list[Run]:
    return next((v for k, v in groups.items() if k[1] == "none"), [])


def _comparison_text(name: str, c: Comparison, verdict: str, unit: str = "") -> str:
    text = f"{name}: {c.numbers(unit)}"
    return text + (f" ({undecided_reason(c)})" if verdict == UNKNOWN else "")


def against_baseline(
    builder: Builder,
    groups: Groups,
    value: Callable[[Run], float],
    claimed: int,
    what: str,
    kinds: Sequence[tuple[str, str]] | None = None,
) -> None:
    """Add one part per bounded agent: its per-seed ``value`` against the unconstrained agent's.

    :param claimed: ``+1`` the bounded agent's value is claimed larger, ``-1`` smaller, ``0`` claimed
        not larger (a claimed absence of an increase).
    """
    base, chosen = _against_baseline(groups, kinds)
    if not base or not chosen:
        return
    alpha = _alpha(claimed, len(chosen))
    for key, runs in chosen.items():
        c = welch_runs(runs, base, value, alpha)
        verdict = judge_difference(c, claimed) if claimed else judge_no_difference(c, excluded=+1)
        builder.add(verdict, _comparison_text(f"{what} {label(*key)} vs unconstrained", c, verdict))


def _alpha(claimed: int, comparisons: int) -> float:
    """The level of one comparison: α split over a statement's comparisons (Bonferroni) for a claimed
    difference, where it guards against a false "holds"; the full α for a claimed absence, where a
    split makes each test find less and so the absence hold more easily (p = 0.03 "held" "no
    significant difference" at α/3)."""
    return ALPHA / comparisons if claimed else ALPHA


def _against_baseline(groups: Groups, kinds: Sequence[tuple[str, str]] | None) -> tuple[list[Run], Groups]:
    """The unconstrained agent's runs and the bounded agents (those of ``kinds``) compared with it."""
    chosen = {k: v for k, v in bounded_groups(groups).items() if kinds is None or k in kinds}
    return baseline_group(groups), chosen


def convergence_against_baseline(
    builder: Builder,
    groups: Groups,
    threshold: float,
    claimed: int,
    kinds: Sequence[tuple[str, str]] | None = None,
) -> None:
    """One part per bounded agent: its convergence times against the unconstrained agent's.

    :param claimed: ``-1`` claimed faster (smaller times), ``0`` claimed not faster.
    """
    base, chosen = _against_baseline(groups, kinds)
    if not base or not chosen:
        return
    alpha = _alpha(claimed, len(chosen))
    for key, runs in chosen.items():
        times = [_time(r, threshold) for r in runs]
        base_times = [_time(r, threshold) for r in base]
        censored = (any(c for _, c in times), any(c for _, c in base_times))
        c = welch([t for t, _ in times], [t for t, _ in base_times], alpha)
        if mixed_settings(runs, base):
            c = Comparison(c.a, c.b, None, None, alpha, f"runs of different {mixed_settings(runs, base)}")
        if all(c for _, c in times + base_times):
            verdict, note = UNKNOWN, f"no run reached {threshold:g} by its last evaluation"
        elif all(_at_floor(r, t) for r, (t, _) in zip([*runs, *base], times + base_times)):
            # left-censored on both sides: each time only says "by the first evaluation after the
            # warm-up"; p = 1 on such ties is no evidence of equal (or of unequal) convergence
            verdict = UNKNOWN
            note = (
                "every run reached it at its first evaluation after the warm-up: the evaluation grid cannot "
                "tell which converges faster"
            )
        else:
            verdict = judge_difference(c, claimed, censored) if claimed else judge_no_difference(c, -1, censored)
            note = undecided_reason(c) if verdict == UNKNOWN else ""
            if verdict == UNKNOWN and any(censored) and c.direction is not None and c.seeds >= 2:
                note = "a run that never reached the threshold (censored at T) leaves the comparison open"
        never = sum(cen for _, cen in times + base_times)
        builder.add(
            verdict,
            f"time to return ≥ {threshold:g}, {label(*key)} vs unconstrained: {c.numbers(' steps', 0)}"
            + (f", {never} run(s) never reached it (counted at T)" if never else "")
            + (f" ({note})" if note else ""),
        )


def _at_floor(run: Run, time: float) -> bool:
    """Whether ``time`` is the run's earliest observable convergence: its first evaluation after the
    warm-up (``learning_starts``, 0 when not recorded), or earlier."""
    starts = (run.meta or {}).get("hyperparameters", {}).get("learning_starts", 0)
    warmup = starts if isinstance(starts, (int, float)) and not isinstance(starts, bool) else 0
    after = [e["timesteps"] for e in run.evals if e["timesteps"] > warmup]
    return bool(after) and time <= min(after)


def _time(run: Run, threshold: float) -> tuple[float, bool]:
    at = converged_at(run, threshold)
    return (float(horizon(run)), True) if at is None else (float(at), False)


def between_rescalers(builder: Builder, groups: Groups, value: Callable[[Run], float], what: str) -> None:
    """Claimed: no significant difference between any two bounded agents' per-seed ``value``."""
    bounded = list(bounded_groups(groups).items())
    pairs = [(a, b) for i, a in enumerate(bounded) for b in bounded[i + 1 :]]
    for (key_a, runs_a), (key_b, runs_b) in pairs:
        c = welch_runs(runs_a, runs_b, value, _alpha(0, len(pairs)))
        verdict = judge_no_difference(c)
        builder.add(verdict, _comparison_text(f"{what} {label(*key_a)} vs {label(*key_b)}", c, verdict))


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------
RULES = (
    "Verdicts (`sdab_verify.vocab`: pass / fail / unknown) are computed from the runs: the unit is the seed "
    f"(final return = mean of the evaluations with t ≥ {FINAL_FROM:g}·T, early = 0 < t ≤ T/4, time to a "
    "threshold = first evaluation from which the return stays above it); two agents are compared with "
    f"Welch's t-test, α = {ALPHA:g} (split over the comparisons of a statement for a claimed difference, whole "
    "for a claimed absence). A claimed difference holds "
    f"when significant in its direction with ≥ {MIN_SEEDS} seeds per agent and is undecided when not "
    "significant with fewer than the paper's "
    f"{PAPER_SEEDS} seeds; a claimed absence of a difference needs ≥ {MIN_SEEDS_FOR_NO_DIFFERENCE} seeds per "
    "agent to hold; a claim about every run fails on one counterexample; a convergence point beyond our "
    "budget is undecided; a claim that would hold is undecided while an expected agent or seed has no "
    "finished run. No significance is claimed beyond these tests."
)


def statements_table(statements: list[Statement]) -> str:
    """The markdown table: where, the paper's statement, our verdict, the numbers."""
    lines = [
        "| # | paper | statement | verdict | evidence (ours) |",
        "|---|---|---|---|---|",
    ]
    for k, s in enumerate(statements, 1):
        word = VERDICT_WORDS[s.verdict]
        shown = f"**{word}**" if s.verdict != UNKNOWN else word
        lines.append(f"| {k} | {s.where} | {s.claim} | {shown} ({s.verdict}) | {_cell(s.evidence)} |")
    return "\n".join(lines) + "\n"


def _cell(text: str) -> str:
    return text.replace("|", "/").replace("\n", " ")


def tally(statements: list[Statement]) -> str:
    """``2 hold, 1 does not hold, 5 undecided``."""
    counts = {v: sum(s.verdict == v for s in statements) for v in (PASS, FAIL, UNKNOWN)}
    return f"{counts[PASS]} hold, {counts[FAIL]} do not hold, {counts[UNKNOWN]} undecided"
