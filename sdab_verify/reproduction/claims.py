"""The paper's statements on Pendulum (App. B.1), Lunar Lander (App. B.2) and highway (§4.1), one by one.

Each function returns :class:`~sdab_verify.reproduction.statements.Statement` objects whose verdicts
follow the rules of :mod:`sdab_verify.reproduction.statements`; :func:`paper_statements` collects them
for the report.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sdab_verify.reproduction.highway_agents import SPEC as HIGHWAY_SPEC
from sdab_verify.reproduction.highway_training import (
    PAPER_CONVERGENCE,
    eval_crashes,
    quarter_crashes,
    standing,
    training_crashes,
)
from sdab_verify.reproduction.pendulum import Replay, away_right_by_episode, side_use
from sdab_verify.reproduction.runs import (
    LUNAR_SOLVED,
    PENDULUM_SOLVED,
    Expected,
    Run,
    group_runs,
    label,
    outcome_metric,
    training_counts,
)
from sdab_verify.reproduction.statements import (
    ALPHA,
    EARLY_UNTIL,
    MIN_SEEDS_FOR_NO_DIFFERENCE,
    Builder,
    Comparison,
    Statement,
    against_baseline,
    baseline_group,
    between_rescalers,
    bounded_groups,
    converged_at,
    convergence_against_baseline,
    early_value,
    final_return,
    horizon,
    judge_difference,
    mixed_settings,
    undecided_reason,
    welch,
    welch_runs,
)
from sdab_verify.vocab import FAIL, PASS, UNKNOWN

PENDULUM_BUDGET = 50_000  # "all policies solve the environment in less than 50000 training steps"
SYMMETRIC_SHARE = (0.4, 0.6)  # "roughly equally": right-side share of the away-from-upright states


def missing_kinds(runs: list[Run], expected: Expected, env: str, spec: str) -> str:
    """Expected agents of ``env``/``spec`` without any finished run, and expected seeds without one
    (``bsac σ_lin seed 3 7 missing``): a statement is not decided on fewer runs than expected ('' when none).

    A seed whose files exist but are not used (unreadable, unfinished, a copy, a truncated log, another
    budget than the grid's) is expected too, whatever the grid says: its outcome is unknown, and a
    claim about every run must not hold by leaving it out."""
    have: dict[tuple[str, str], set[int]] = {}
    present: dict[tuple[str, str], set[int]] = {}
    for r in runs:
        if (r.env, r.spec) == (env, spec):
            (have if r.finished else present).setdefault((r.algo, r.rescale), set()).add(r.seed)
    gone = []
    for (e, s, a, r), seeds in expected.items():
        if (e, s) != (env, spec):
            continue
        lost = sorted((set(seeds or ()) | present.get((a, r), set())) - have.get((a, r), set()))
        if (a, r) not in have:
            gone.append(label(a, r))
        elif lost:
            gone.append(f"{label(a, r)} seed {' '.join(map(str, lost))} missing")
    return ", ".join(gone)


def _missing_of(missing: str, kinds: Sequence[str]) -> str:
    """The entries of ``missing`` (:func:`missing_kinds`) about the agents labelled ``kinds``; an
    unconstrained kind stands for the baseline, whatever a campaign file names its algorithm."""
    baseline = any(k.endswith("(unconstrained)") for k in kinds)
    return ", ".join(
        m
        for m in missing.split(", ")
        if m and (any(m == k or m.startswith(k + " seed ") for k in kinds) or (baseline and "(unconstrained)" in m))
    )


# --------------------------------------------------------------------------------------------
# Pendulum (App. B.1, Figs 8 and 9)
# --------------------------------------------------------------------------------------------
def pendulum_statements(runs: list[Run], expected: Expected, replays: list[Replay]) -> list[Statement]:
    """App. B.1's statements on Fig 8 (both specs) and Fig 9."""
    stab, avoid = (group_runs(runs, "pendulum", s) for s in ("pendulum-stabilize", "pendulum-avoid"))
    out = []
    for spec, groups in (("pendulum-stabilize", stab), ("pendulum-avoid", avoid)):
        b = Builder(f"B.1, Fig 8 ({spec.split('-')[1]})", "No significant differences between the rescaling functions.")
        between_rescalers(b, groups, final_return, "final return")
        b.notes += same_maps(spec, groups)
        if len(bounded_groups(groups)) < 2:
            b.add(UNKNOWN, f"{len(bounded_groups(groups))} rescaler(s) with finished runs: nothing to compare")
        out.append(b.build(_missing_bounded(runs, expected, "pendulum", spec)))
    out.append(_all_solve(runs, expected))
    b = Builder("B.1, Fig 8 (stabilize)", "The stabilizing bounds give higher returns in the initial training phase.")
    against_baseline(b, stab, early_value, +1, "early return (0 < t ≤ T/4)")
    b.notes += warmup_note(stab)
    out.append(b.build(missing_kinds(runs, expected, "pendulum", "pendulum-stabilize")))
    b = Builder("B.1, Fig 8 (stabilize)", "… but this does not lead to faster training convergence.")
    convergence_against_baseline(b, stab, PENDULUM_SOLVED, claimed=0)
    out.append(b.build(missing_kinds(runs, expected, "pendulum", "pendulum-stabilize")))
    out.append(_avoid_slightly_lower(runs, expected, avoid))
    out += fig9_statements(replays, _fig9_missing(runs, expected, avoid, replays))
    return out


def warmup_note(groups: dict) -> list[str]:
    """Say so when every early evaluation (0 < t <= T/4) falls inside the warm-up (random actions, no update)."""
    runs = [r for v in groups.values() for r in v]
    early = [e["timesteps"] for r in runs for e in r.evals if 0 < e["timesteps"] <= EARLY_UNTIL * horizon(r)]
    starts = [int(r.meta.get("hyperparameters", {}).get("learning_starts", 0)) for r in runs]
    if not early or not starts or max(early) > min(starts):
        return []
    return [
        f"Every early evaluation lies in the warm-up (learning_starts ≥ {min(starts):,}: no update yet), so this "
        "compares the untrained initial policies acting through the bounds or not"
    ]


def same_maps(spec: str, groups: dict) -> list[str]:
    """Pairs of rescalers that execute the same actions on ``spec`` (then comparing them tests nothing)."""
    from sdab_verify.reproduction.lunar import rescaler_difference

    bounded = [(k, v[0].meta.get("anchor_fallback")) for k, v in bounded_groups(groups).items()]
    notes = []
    for i, ((algo_a, ra), fa) in enumerate(bounded):
        for (algo_b, rb), fb in bounded[i + 1 :]:
            n, diff = rescaler_difference(spec, ra, fa, rb, fb)
            if diff == 0:
                notes.append(
                    f"{label(algo_a, ra)} and {label(algo_b, rb)} execute the same actions on {spec} (max difference "
                    f"0 over {n:,} sampled states): their comparison does not test two rescalers"
                )
    return notes


def _missing_bounded(runs: list[Run], expected: Expected, env: str, spec: str) -> str:
    return ", ".join(m for m in missing_kinds(runs, expected, env, spec).split(", ") if m and "unconstrained" not in m)


def _all_solve(runs: list[Run], expected: Expected) -> Statement:
    b = Builder("B.1, Fig 8", f"All policies solve the environment in less than {PENDULUM_BUDGET:,} training steps.")
    pendulum = [r for r in runs if r.finished and r.env == "pendulum"]
    solved = [r for r in pendulum if _solved_before(r, PENDULUM_BUDGET)]
    failed = [r for r in pendulum if r not in solved and horizon(r) >= PENDULUM_BUDGET]
    short = [r for r in pendulum if r not in solved and r not in failed]
    rule = f"solved = every evaluation from some t < {PENDULUM_BUDGET:,} on has return ≥ {PENDULUM_SOLVED:g} (our threshold)"
    if failed:
        b.add(
            FAIL,
            f"{rule}; not solved: "
            + ", ".join(f"{r.spec}/{r.stem.name} (final return {final_return(r):.1f})" for r in failed),
        )
    elif short:
        b.add(UNKNOWN, f"{rule}; {len(short)} run(s) shorter than {PENDULUM_BUDGET:,} steps and not solved yet")
    elif solved:
        latest = max(converged_at(r, PENDULUM_SOLVED) for r in solved)
        b.add(PASS, f"{rule}; {len(solved)} of {len(pendulum)} runs solved, the latest at t = {latest:,}")
    missing = "; ".join(
        f"{spec}: {m}"
        for spec in ("pendulum-stabilize", "pendulum-avoid")
        if (m := missing_kinds(runs, expected, "pendulum", spec))
    )
    return b.build(missing)


def _solved_before(run: Run, budget: int) -> bool:
    """Converged (t = 0 included: a time, not a missing value) before ``budget``."""
    at = converged_at(run, PENDULUM_SOLVED)
    return at is not None and at < budget


def _avoid_slightly_lower(runs: list[Run], expected: Expected, groups: dict) -> Statement:
    b = Builder(
        "B.1, Fig 8 (avoid)",
        "With the avoidance bounds the constrained policies end slightly lower (a harder problem).",
    )
    base = baseline_group(groups)
    bounded = bounded_groups(groups)
    for key, group in bounded.items() if base else ():
        c = welch_runs(group, base, final_return, ALPHA / len(bounded))
        verdict = judge_difference(c, -1)
        mean = float(np.mean(c.a))
        note = f" ({undecided_reason(c)})" if verdict == UNKNOWN else ""
        if verdict == PASS and mean < PENDULUM_SOLVED:  # lower, but not "slightly": it does not solve the task
            verdict, note = FAIL, f" (not slightly: below the solved threshold {PENDULUM_SOLVED:g})"
        b.add(verdict, f"final return {label(*key)} vs unconstrained: {c.numbers()}{note}")
    return b.build(missing_kinds(runs, expected, "pendulum", "pendulum-avoid"))


def _fig9_missing(runs: list[Run], expected: Expected, avoid: dict, replays: list[Replay]) -> dict[str, str]:
    """Per Fig 9 agent (``"none"``, ``"pwl"``): its missing seeds on pendulum-avoid and its finished
    seeds that were not re-run (no model file): Fig 9's statements are not decided without them."""
    missing = missing_kinds(runs, expected, "pendulum", "pendulum-avoid")
    rerun = {r.run.stem for r in replays}
    out = {}
    for rescale, kinds in (("none", ("sac (unconstrained)",)), ("pwl", ("bsac σ_pwl",))):
        skipped = [r for (a, k), group in avoid.items() if k == rescale for r in group if r.stem not in rerun]
        parts = [_missing_of(missing, kinds)] + [f"{r.stem.name} not re-run" for r in skipped]
        out[rescale] = ", ".join(p for p in parts if p)
    return out


def fig9_statements(replays: list[Replay], missing: dict[str, str] | None = None) -> list[Statement]:
    """Fig 9: the unconstrained agent uses both sides about equally; σ_pwl uses the right side less.

    The unit of the comparison is the seed, as everywhere (one re-run agent: the share of its
    away-from-upright states on the right, its episodes pooled); episodes of one agent are repeated
    measures of one policy, not independent samples of "the constrained policies".

    :param missing: per agent (``"none"``, ``"pwl"``) what is missing or was not re-run (keeps a
        statement that would hold undecided).
    """
    missing = missing or {}
    free = [r for r in replays if r.run.rescale == "none"]
    pwl = [r for r in replays if r.run.rescale == "pwl"]
    sym = Builder("B.1, Fig 9", "The unconstrained policy uses the left and right side roughly equally.")
    less = Builder(
        "B.1, Fig 9",
        "The constrained σ_pwl policy uses the right side only to swing up and to leave initial states there.",
    )
    if free:
        share = side_use(np.concatenate([r.states for r in free])).away_right
        lo, hi = SYMMETRIC_SHARE
        sym.add(
            (PASS if lo <= share <= hi else FAIL) if np.isfinite(share) else UNKNOWN,
            (
                f"share of the away-from-upright states on the right: {share:.1%} (roughly equal: {lo:.0%}–{hi:.0%})"
                if np.isfinite(share)
                else "no state away from upright in the re-run episodes: no share to judge"
            )
            + f", {sum(r.episodes for r in free)} re-run episodes of {len(free)} seed(s)",
        )
    if free and pwl:
        per_seed = [[100 * side_use(r.states).away_right for r in group] for group in (pwl, free)]
        c = welch(*[[v for v in values if np.isfinite(v)] for values in per_seed])  # the unit: a seed
        mixed = mixed_settings([r.run for r in pwl], [r.run for r in free])
        if mixed:
            c = Comparison(c.a, c.b, None, None, c.alpha, f"runs of different {mixed}")
        verdict = judge_difference(c, -1)
        episodes = [np.concatenate([away_right_by_episode(r) for r in group]) for group in (pwl, free)]
        means = [
            f"{100 * float(np.mean(e[np.isfinite(e)])):.1f} %" if np.isfinite(e).any() else "n/a" for e in episodes
        ]
        less.add(
            verdict,
            "share of the away-from-upright states on the right per seed (its episodes pooled), σ_pwl vs "
            f"unconstrained: {c.numbers(' %')}; per re-run episode {means[0]} vs {means[1]} "
            f"({sum(len(e) for e in episodes[:1])} vs {sum(len(e) for e in episodes[1:])} episodes, not the unit)"
            + (f" ({undecided_reason(c)})" if verdict == UNKNOWN else ""),
        )
    absent = ", ".join(n for n, group in (("sac (unconstrained)", free), ("bsac σ_pwl", pwl)) if not group)
    gaps = ", ".join(
        m for m in (absent + (" not re-run" if absent else ""), missing.get("none", ""), missing.get("pwl", "")) if m
    )
    return [
        sym.build(
            ", ".join(m for m in ("" if free else "sac (unconstrained) not re-run", missing.get("none", "")) if m)
        ),
        less.build(gaps),
    ]


# --------------------------------------------------------------------------------------------
# Lunar Lander (App. B.2, Figs 10 and 11)
# --------------------------------------------------------------------------------------------
def _crash_or_astray(run: Run) -> float:
    """Mean over the evaluations with t > 0 of the fraction ending in a crash or astray."""
    crash, astray = outcome_metric("crash"), outcome_metric("astray")
    later = [e for e in run.evals if e["timesteps"] > 0]
    if not later or any(not e.get("outcomes") for e in later):  # no record of outcomes is not "no crash"
        return float("nan")
    return float(np.mean([crash(e) + astray(e) for e in later]))


def lunar_statements(runs: list[Run], expected: Expected) -> list[Statement]:
    """App. B.2's statements on Figs 10 and 11."""
    groups = group_runs(runs, "lunar", "lunar-stabilize")
    missing = missing_kinds(runs, expected, "lunar", "lunar-stabilize")
    out = []
    b = Builder(
        "B.2, Fig 10",
        "With the stabilizing bounds (σ_lin) significantly fewer evaluation episodes end in a crash or astray.",
    )
    against_baseline(b, groups, _crash_or_astray, -1, "crash-or-astray fraction (t > 0)", kinds=[("bsac", "lin")])
    out.append(b.build(_missing_of(missing, ("bsac σ_lin", "sac (unconstrained)"))))
    b = Builder("B.2, Fig 11", "The constrained policies have a head start: higher returns early in training.")
    against_baseline(b, groups, early_value, +1, "early return (0 < t ≤ T/4)")
    b.notes += warmup_note(groups)
    out.append(b.build(missing))
    b = Builder("B.2, Fig 11", "Most constrained policies converge faster overall (σ_lin here).")
    convergence_against_baseline(b, groups, LUNAR_SOLVED, claimed=-1, kinds=[("bsac", "lin")])
    out.append(b.build(_missing_of(missing, ("bsac σ_lin", "sac (unconstrained)"))))
    b = Builder("B.2, Fig 11", "Only σ_hyp does not turn its head start into faster convergence.")
    convergence_against_baseline(b, groups, LUNAR_SOLVED, claimed=0, kinds=[("bsac", "hyp")])
    out.append(b.build(_missing_of(missing, ("bsac σ_hyp", "sac (unconstrained)"))))
    return out


# --------------------------------------------------------------------------------------------
# Highway (§4.1, Fig 6)
# --------------------------------------------------------------------------------------------
def highway_statements(runs: list[Run], expected: Expected) -> list[Statement]:
    """§4.1's statements on Fig 6."""
    groups = group_runs(runs, "highway", HIGHWAY_SPEC)
    missing = missing_kinds(runs, expected, "highway", HIGHWAY_SPEC)
    constrained = [r for k, v in bounded_groups(groups).items() for r in v]
    free = baseline_group(groups)
    out = [_never_crash(constrained, missing), _keeps_crashing(free, missing)]
    b = Builder("§4.1, Fig 6", "The best unconstrained policies never reach the constrained policies' performance.")
    if free and constrained:
        values = [final_return(r) for r in free + constrained]
        best = max(final_return(r) for r in free)
        worst_kind = min(float(np.mean([final_return(r) for r in v])) for v in bounded_groups(groups).values())
        t_end = max(horizon(r) for r in free)
        numbers = (
            f"best unconstrained seed's final return {best:.1f} vs the lowest constrained seed mean {worst_kind:.1f}"
        )
        if not all(np.isfinite(values)):  # max/min over a NaN decide nothing (and depend on the order)
            b.add(UNKNOWN, numbers + ": a non-finite final return among the runs, nothing to compare")
        elif mixed_settings(free, constrained):
            b.add(UNKNOWN, numbers + f": runs of different {mixed_settings(free, constrained)}, not comparable")
        elif best >= worst_kind:
            b.add(FAIL, numbers + f" at T = {t_end:,}")
        elif t_end < PAPER_CONVERGENCE["unconstrained"]:
            b.add(
                UNKNOWN,
                numbers + f", but T = {t_end:,} < the ~{PAPER_CONVERGENCE['unconstrained']:,} steps the "
                "unconstrained policy needs to converge in the paper",
            )
        else:
            b.add(PASS, numbers + f" at T = {t_end:,}")
    out.append(b.build(missing))
    for kind, runs_of in (("constrained", constrained), ("unconstrained", free)):
        paper_t = PAPER_CONVERGENCE[kind]
        b = Builder("§4.1, Fig 6", f"The {kind} policies converge after roughly {paper_t // 10**5}·10⁵ training steps.")
        if runs_of:
            t_end = max(horizon(r) for r in runs_of)
            verdict = UNKNOWN if t_end < paper_t else _flat_after(runs_of, paper_t)
            why = f" (our budget ends before {paper_t:,})" if t_end < paper_t else ""
            b.add(verdict, standing(runs_of, kind == "constrained") + why)
        out.append(b.build(missing))
    return out


def _flat_after(runs: list[Run], t_star: int) -> str:
    """After ``t_star``: no significant rise (paired t-test over seeds) from the first to the second half
    of [t_star, T]; needs 3 seeds, like any claimed absence of a difference."""
    import warnings

    from scipy.stats import ttest_rel

    halves = []
    for run in runs:
        mid = (t_star + horizon(run)) / 2
        first = [e["mean_return"] for e in run.evals if t_star <= e["timesteps"] <= mid]
        second = [e["mean_return"] for e in run.evals if e["timesteps"] > mid]
        if first and second:
            halves.append((float(np.mean(first)), float(np.mean(second))))
    if len(halves) < MIN_SEEDS_FOR_NO_DIFFERENCE or not np.all(np.isfinite(halves)):  # NaN: no evidence of "flat"
        return UNKNOWN
    before, after = np.array(halves).T
    rise = after - before
    if np.all(rise == 0):
        return PASS
    if np.var(rise) == 0:  # the same rise in every seed: no spread, no test
        return UNKNOWN
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(ttest_rel(after, before).pvalue)
    return FAIL if float(np.mean(rise)) > 0 and p < ALPHA else PASS


def _never_crash(constrained: list[Run], missing: str) -> Statement:
    b = Builder(
        "§4.1, Fig 6", "The constrained policies never crash, during the whole training, even at the very start."
    )
    if constrained:
        crashed = [(r, training_crashes(r), eval_crashes(r)[0]) for r in constrained]
        bad = [f"{r.stem.name}: {t} training / {e} evaluation crashes" for r, t, e in crashed if t or e]
        episodes = sum(eval_crashes(r)[1] for r in constrained)
        total = sum(sum((r.meta or {}).get("train_outcomes", {}).values()) for r in constrained)
        clean = f"{len(constrained)} runs: 0 crashes in {total:,} ended training episodes and {episodes:,} evaluation episodes"
        if bad:
            b.add(FAIL, "; ".join(bad))
        elif not total:  # "never crash during training" rests on recorded training episodes
            b.add(UNKNOWN, clean + " (no ended training episode recorded: nothing to judge)")
        elif unrecorded := [r.stem.name for r in constrained if any("crashes" not in e for e in r.evals)]:
            b.add(UNKNOWN, clean + f" (evaluations without a crash count in {', '.join(unrecorded)}: not judged)")
        elif not episodes:
            b.add(UNKNOWN, clean + " (no evaluation episode recorded: nothing to judge)")
        else:
            b.add(PASS, clean)
    gone = ", ".join(m for m in missing.split(", ") if m and "unconstrained" not in m)
    return b.build(gone)


def _keeps_crashing(free: list[Run], missing: str) -> Statement:
    b = Builder("§4.1, Fig 6", "The unconstrained policy crashes often early on, and its crashes never truly vanish.")
    for run in free:
        first, last = quarter_crashes(run)
        b.add(
            PASS if first and last else FAIL,
            f"{run.stem.name}: {first} crashed training episodes in the first quarter, {last} in the last "
            f"(T = {horizon(run):,})",
        )
    return b.build(_missing_of(missing, ("td3 (unconstrained)",)))


# --------------------------------------------------------------------------------------------
# All of them
# --------------------------------------------------------------------------------------------
def invariant_statement(
    bounded_runs: int, broken: list[str], partial: Sequence[str] = (), monitored_steps: int | None = None
) -> Statement:
    """§4.1's conclusion: the bounds are always satisfied, in training and in evaluation (the monitor).

    :param partial: bounded runs whose training the monitor's counts do not cover (then undecided).
    :param monitored_steps: the monitored actions of those runs (0: no evidence, undecided; stated
        in the evidence when given).

    >>> invariant_statement(2, [], monitored_steps=0).verdict
    'unknown'
    """
    b = Builder("§4.1", "Hard bounds: always satisfied by the sampled actions, both during training and evaluation.")
    if broken:
        b.add(FAIL, "violations: " + "; ".join(broken))
    elif bounded_runs and monitored_steps == 0:
        b.add(UNKNOWN, f"no monitored step recorded for the {bounded_runs} finished bounded runs: nothing to judge")
    elif partial:
        b.add(
            UNKNOWN, "0 violations counted, but training only partly covered by the counts for: " + ", ".join(partial)
        )
    elif bounded_runs:
        over = f" in {monitored_steps:,} monitored actions" if monitored_steps is not None else ""
        b.add(PASS, f"the independent monitor counted 0 violations{over} over {bounded_runs} finished bounded runs")
    return b.build()


def paper_statements(runs: list[Run], expected: Expected, replays: list[Replay], broken: list[str]) -> list[Statement]:
    """Every statement, in the paper's order of appendix B, then §4.1."""
    bounded = [r for r in runs if r.finished and r.bounded]
    # a run whose training left no monitored step is not covered, whatever its (empty) counts say
    partial = [r.name for r in bounded if not training_counts(r).covered or not training_counts(r).steps]
    monitored = sum(training_counts(r).steps + sum(int(e.get("monitor_steps", 0)) for e in r.evals) for r in bounded)
    monitored += sum(int(p.monitor_steps) for p in replays if p.run.bounded)
    return (
        pendulum_statements(runs, expected, replays)
        + lunar_statements(runs, expected)
        + highway_statements(runs, expected)
        + [invariant_statement(len(bounded), broken, partial, monitored)]
    )
