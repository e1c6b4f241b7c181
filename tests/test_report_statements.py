"""The paper's statements checked one by one (sdab_verify.reproduction.claims / statements), the runs
table against a campaign grid, the reference-implementation settings per curve, the buffer note and the
highway section -- on synthetic agent folders (tests/report_runs.py), each verdict rule with a planted
case that must come out "does not hold" and one with too few seeds that must stay "undecided"."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from report_runs import write_run

from sdab_verify.reproduction import claims, statements
from sdab_verify.reproduction.pendulum import Replay
from sdab_verify.reproduction.report import generate_report
from sdab_verify.reproduction.runs import default_expected, discover_runs, expected_from_campaign, missing_agents
from sdab_verify.reproduction.settings import buffer_note, reference_section, runs_table
from sdab_verify.vocab import FAIL, PASS, UNKNOWN

STAB, AVOID = "pendulum-stabilize", "pendulum-avoid"


def curve(start: float, end: float, jitter: float, n: int = 11, solved_from: int = 3) -> list[float]:
    """A pendulum-like curve: ``start`` until ``solved_from``, then ``end`` (+ a per-seed offset)."""
    return [start + jitter if k < solved_from else end + jitter for k in range(n)]


def pendulum_folder(root: Path, seeds: int, hyp_end: float = -100.0, stab_only: bool = False) -> Path:
    """bsac lin/pwl/hyp + sac on both specs, ``seeds`` seeds, 50k steps (11 evaluations, every 5000)."""
    for spec in (STAB,) if stab_only else (STAB, AVOID):
        for seed in range(seeds):
            j = 3.0 * seed  # a small spread between seeds
            write_run(root, "pendulum", spec, f"sac_none_seed{seed}", curve(-1100, -100, j), every=5000)
            write_run(root, "pendulum", spec, f"bsac_lin_seed{seed}", curve(-900, -101, j), every=5000)
            write_run(root, "pendulum", spec, f"bsac_pwl_seed{seed}", curve(-900, -102, j), every=5000)
            write_run(root, "pendulum", spec, f"bsac_hyp_seed{seed}", curve(-900, hyp_end, j), every=5000)
    return root


def by_claim(found: list[statements.Statement], where: str, start: str) -> statements.Statement:
    return next(s for s in found if s.where == where and s.claim.startswith(start))


def pendulum_statements(root: Path) -> list[statements.Statement]:
    return claims.pendulum_statements(discover_runs(root), default_expected(), [])


# --------------------------------------------------------------------------------------------
# The rules
# --------------------------------------------------------------------------------------------
def test_welch_and_the_verdict_rules():
    far = statements.welch([1.0, 1.1, 0.9], [5.0, 5.2, 4.8])
    assert far.direction == -1 and far.p < 0.05
    assert statements.judge_difference(far, -1) == PASS and statements.judge_difference(far, +1) == FAIL
    assert statements.judge_no_difference(far) == FAIL
    one = statements.welch([1.0], [5.0, 5.1])
    assert one.direction is None and statements.judge_difference(one, -1) == UNKNOWN
    assert statements.judge_no_difference(one) == UNKNOWN
    # not significant: undecided below the paper's 10 seeds, "does not hold" from 10 on
    rng = np.random.default_rng(0)
    same3, same10 = (statements.welch(rng.normal(0, 1, n), rng.normal(0, 1, n)) for n in (3, 10))
    assert same3.direction == 0 and statements.judge_difference(same3, +1) == UNKNOWN
    assert same10.direction == 0 and statements.judge_difference(same10, +1) == FAIL
    # "no difference" needs 3 seeds; with 2 it stays undecided even when nothing differs
    assert statements.judge_no_difference(same3) == PASS
    assert statements.judge_no_difference(statements.welch([1.0, 1.2], [1.1, 1.0])) == UNKNOWN
    # ties without spread are not evidence of a difference
    flat = statements.welch([5000.0, 5000.0, 5000.0], [10000.0, 10000.0, 10000.0])
    assert flat.direction is None and "test is undefined" in statements.undecided_reason(flat)
    assert statements.combine([PASS, PASS]) == PASS and statements.combine([PASS, UNKNOWN]) == UNKNOWN
    # a missing value (no early evaluation: NaN) is never a significant difference
    gap = statements.welch([float("nan"), 1.0, 1.1], [5.0, 5.1, 5.2])
    assert gap.direction is None and statements.judge_difference(gap, -1) == UNKNOWN


def test_censored_times_only_decide_in_the_direction_they_support():
    faster = statements.welch([1.0, 1.1, 0.9], [5.0, 5.0, 5.0])  # b censored at T = 5: a is faster anyway
    assert statements.judge_difference(faster, -1, censored=(False, True)) == PASS
    assert statements.judge_difference(faster, -1, censored=(True, False)) == UNKNOWN
    slower = statements.welch([5.0, 5.0, 5.0], [1.0, 1.1, 0.9])  # a censored: "a not faster" is safe
    assert statements.judge_no_difference(slower, excluded=-1, censored=(True, False)) == PASS
    assert statements.judge_no_difference(slower, excluded=-1, censored=(False, True)) == UNKNOWN


def test_per_seed_values(tmp_path: Path):
    write_run(
        tmp_path,
        "pendulum",
        STAB,
        "bsac_lin_seed0",
        [-900, -800, -150, -250, -120, -110, -100, -90, -80, -70, -60],
        every=5000,
    )
    (run,) = discover_runs(tmp_path)
    assert statements.final_return(run) == pytest.approx(-70.0)  # t >= 40,000: -80, -70, -60
    assert statements.early_value(run) == pytest.approx(-475.0)  # 0 < t <= 12,500: -800 (5,000), -150 (10,000)
    assert statements.converged_at(run, -200.0) == 20_000  # -250 at 15,000 breaks the first streak


# --------------------------------------------------------------------------------------------
# Pendulum statements on synthetic folders
# --------------------------------------------------------------------------------------------
def test_pendulum_statements_hold_on_a_clean_three_seed_grid(tmp_path: Path):
    found = pendulum_statements(pendulum_folder(tmp_path, seeds=3))
    for spec in ("stabilize", "avoid"):
        assert by_claim(found, f"B.1, Fig 8 ({spec})", "No significant differences").verdict == PASS
    assert by_claim(found, "B.1, Fig 8", "All policies solve").verdict == PASS
    early = by_claim(found, "B.1, Fig 8 (stabilize)", "The stabilizing bounds give higher")
    assert early.verdict == PASS and "-897.0 (n=3) vs -1,097.0 (n=3)" in early.evidence
    assert "lies in the warm-up" not in early.evidence  # learning_starts 500 < t = 5,000
    # every seed of every agent converges at the same evaluation: equal times, no faster convergence
    slower = by_claim(found, "B.1, Fig 8 (stabilize)", "… but this does not")
    assert slower.verdict == PASS and "15,000 steps (n=3) vs 15,000 steps (n=3)" in slower.evidence


def test_planted_rescaler_difference_does_not_hold(tmp_path: Path):
    found = pendulum_statements(pendulum_folder(tmp_path, seeds=3, hyp_end=-400.0))
    stab = by_claim(found, "B.1, Fig 8 (stabilize)", "No significant differences")
    assert stab.verdict == FAIL and "bsac σ_lin vs bsac σ_hyp" in stab.evidence
    # σ_hyp ends at -400: not solved, and on avoid far below the unconstrained agent -> not "slightly"
    assert by_claim(found, "B.1, Fig 8", "All policies solve").verdict == FAIL
    lower = by_claim(found, "B.1, Fig 8 (avoid)", "With the avoidance bounds")
    assert lower.verdict == FAIL and "not slightly" in lower.evidence


def test_one_seed_is_undecided_with_the_numbers(tmp_path: Path):
    found = pendulum_statements(pendulum_folder(tmp_path, seeds=1, hyp_end=-400.0))
    stab = by_claim(found, "B.1, Fig 8 (stabilize)", "No significant differences")
    assert stab.verdict == UNKNOWN and "1 seed on a side: no test" in stab.evidence
    assert "-101.0 (n=1) vs -400.0 (n=1)" in stab.evidence  # the numbers are given, no significance faked
    early = by_claim(found, "B.1, Fig 8 (stabilize)", "The stabilizing bounds give higher")
    assert early.verdict == UNKNOWN


def test_missing_agents_keep_a_passing_statement_undecided(tmp_path: Path):
    found = pendulum_statements(pendulum_folder(tmp_path, seeds=3, stab_only=True))
    solve = by_claim(found, "B.1, Fig 8", "All policies solve")
    assert solve.verdict == UNKNOWN and "Missing: pendulum-avoid: bsac σ_lin" in solve.evidence
    assert by_claim(found, "B.1, Fig 8 (avoid)", "No significant").verdict == UNKNOWN


def test_a_short_unsolved_run_is_undecided_not_a_counterexample(tmp_path: Path):
    pendulum_folder(tmp_path, seeds=3)
    write_run(tmp_path, "pendulum", AVOID, "bsac_lin_seed0", [-900.0] * 5, every=5000)  # T = 20,000 < 50,000
    solve = by_claim(pendulum_statements(tmp_path), "B.1, Fig 8", "All policies solve")
    assert solve.verdict == UNKNOWN and "shorter than 50,000" in solve.evidence
    write_run(tmp_path, "pendulum", AVOID, "bsac_lin_seed0", [-900.0] * 11, every=5000)  # T = 50,000: fails
    assert by_claim(pendulum_statements(tmp_path), "B.1, Fig 8", "All policies solve").verdict == FAIL


def _replay(run, right_shares: list[float]) -> Replay:
    """Episodes whose away-from-upright states lie on the right in the given shares (θ = ∓2.5 rad)."""
    states, episode_of = [], []
    for k, share in enumerate(right_shares):
        right = int(round(100 * share))
        states += [[-2.5, 0.0]] * right + [[2.5, 0.0]] * (100 - right)
        episode_of += [k] * 100
    return Replay(run, np.asarray(states), np.asarray(episode_of), len(right_shares), -150.0, 0, 0, 0)


def test_fig9_statements_planted(tmp_path: Path):
    pendulum_folder(tmp_path, seeds=1)
    runs = {r.stem.name: r for r in discover_runs(tmp_path) if r.spec == AVOID}
    free = _replay(runs["sac_none_seed0"], [0.45, 0.5, 0.55] * 4)
    avoiding = _replay(runs["bsac_pwl_seed0"], [0.1, 0.15, 0.2] * 4)
    symmetric, less = claims.fig9_statements([free, avoiding])
    assert symmetric.verdict == PASS and less.verdict == UNKNOWN  # one seed a side: no test (test_report_round6)
    # planted: the constrained agent swings on the right as much as the free one (12 episodes each)
    _, same = claims.fig9_statements([free, _replay(runs["bsac_pwl_seed0"], [0.5, 0.45, 0.55] * 4)])
    assert same.verdict == UNKNOWN  # the decided cases: test_report_round6::test_fig9_on_three_seeds_each_decides
    lopsided, _ = claims.fig9_statements([_replay(runs["sac_none_seed0"], [0.9] * 3), avoiding])
    assert lopsided.verdict == FAIL
    _, few = claims.fig9_statements([free, _replay(runs["bsac_pwl_seed0"], [0.1])])  # one episode
    assert few.verdict == UNKNOWN


# --------------------------------------------------------------------------------------------
# Lunar and highway statements
# --------------------------------------------------------------------------------------------
def test_lunar_statements(tmp_path: Path):
    for seed in range(3):
        j = 5.0 * seed
        bad = [{"crash": 0.8 - 0.1 * seed, "astray": 0.2}] * 5
        good = [{"crash": 0.1 * seed, "landed": 1 - 0.1 * seed}] * 5
        write_run(
            tmp_path,
            "lunar",
            "lunar-stabilize",
            f"sac_none_seed{seed}",
            [v + j for v in (-300, -200, -100, 0, 50)],
            every=5000,
            outcomes=bad,
        )
        for rescale in ("lin", "hyp"):
            write_run(
                tmp_path,
                "lunar",
                "lunar-stabilize",
                f"bsac_{rescale}_seed{seed}",
                [v + j for v in (-100, 0, 50, 100, 150)],
                every=5000,
                outcomes=good,
            )
    found = claims.lunar_statements(discover_runs(tmp_path), default_expected())
    assert by_claim(found, "B.2, Fig 10", "With the stabilizing").verdict == PASS
    assert by_claim(found, "B.2, Fig 11", "The constrained policies have").verdict == PASS
    faster = by_claim(found, "B.2, Fig 11", "Most constrained")
    assert faster.verdict == UNKNOWN and "no run reached 200" in faster.evidence


def highway_folder(
    root: Path, seeds: int = 2, every: int = 10_000, n: int = 11, constrained_crash: bool = False, rising: bool = False
) -> Path:
    for seed in range(seeds):
        j = 2.0 * seed
        flat = [150.0 + j + ((10.0 + j) * k if rising else 0.0) for k in range(n)]
        for rescale in ("lin", "pwl"):
            crashes = [0] * n
            if constrained_crash and rescale == "pwl" and seed == 0:
                crashes = [0] * (n - 1) + [1]
            write_run(
                root,
                "highway",
                "highway-braking",
                f"btd3_{rescale}_seed{seed}",
                flat,
                every=every,
                length=300.0,
                train_crashes=crashes,
            )
        write_run(
            root,
            "highway",
            "highway-braking",
            f"td3_none_seed{seed}",
            [20.0 + 5 * k + j for k in range(n)],
            every=every,
            length=100.0,
            crashes=[3] * n,
            train_crashes=[10 * k for k in range(n)],
        )
    return root


def test_highway_statements_clean_and_planted(tmp_path: Path):
    found = claims.highway_statements(discover_runs(highway_folder(tmp_path / "clean")), default_expected())
    assert by_claim(found, "§4.1, Fig 6", "The constrained policies never crash").verdict == PASS
    assert by_claim(found, "§4.1, Fig 6", "The unconstrained policy crashes").verdict == PASS
    best = by_claim(found, "§4.1, Fig 6", "The best unconstrained")
    assert best.verdict == UNKNOWN and "T = 100,000 < the ~800,000" in best.evidence
    conv = by_claim(found, "§4.1, Fig 6", "The constrained policies converge")
    assert conv.verdict == UNKNOWN and "50% of the paper's ~200,000" in conv.evidence
    planted = claims.highway_statements(
        discover_runs(highway_folder(tmp_path / "crash", constrained_crash=True)), default_expected()
    )
    crash = by_claim(planted, "§4.1, Fig 6", "The constrained policies never crash")
    assert crash.verdict == FAIL and "btd3_pwl_seed0: 1 training" in crash.evidence


def test_highway_convergence_point_inside_the_budget(tmp_path: Path):
    flat = claims.highway_statements(
        discover_runs(highway_folder(tmp_path / "flat", seeds=3, every=50_000, n=9)), default_expected()
    )
    assert by_claim(flat, "§4.1, Fig 6", "The constrained policies converge").verdict == PASS  # T = 400k
    rising = claims.highway_statements(
        discover_runs(highway_folder(tmp_path / "rising", seeds=3, every=50_000, n=9, rising=True)), default_expected()
    )
    assert by_claim(rising, "§4.1, Fig 6", "The constrained policies converge").verdict == FAIL


def test_unconstrained_crashes_that_vanish_do_not_hold(tmp_path: Path):
    highway_folder(tmp_path)
    write_run(
        tmp_path,
        "highway",
        "highway-braking",
        "td3_none_seed1",
        [20.0] * 11,
        every=10_000,
        train_crashes=[0, 5, 9, 12, 12, 12, 12, 12, 12, 12, 12],
    )  # none after 40k steps
    found = claims.highway_statements(discover_runs(tmp_path), default_expected())
    keeps = by_claim(found, "§4.1, Fig 6", "The unconstrained policy crashes")
    assert (
        keeps.verdict == FAIL
        and "td3_none_seed1: 9 crashed training episodes in the first quarter, 0 in the last" in keeps.evidence
    )


def test_invariant_statement():
    assert claims.invariant_statement(3, []).verdict == PASS
    assert claims.invariant_statement(3, ["x: 2 violations"]).verdict == FAIL
    assert claims.invariant_statement(0, []).verdict == UNKNOWN
    partly = claims.invariant_statement(3, [], ["pendulum/pendulum-avoid/bsac_pwl_seed0"])
    assert partly.verdict == UNKNOWN and "partly covered" in partly.evidence


# --------------------------------------------------------------------------------------------
# Runs against a grid, settings, buffer
# --------------------------------------------------------------------------------------------
GRID = """
[campaign]
name = "tiny"

[[grid]]
env = "Pendulum-v1"
specs = ["pendulum-stabilize"]
algos = ["bsac", "sac"]
rescales = ["lin", "none"]
seeds = [0, 1, 2]
steps = 50000
"""


def test_runs_table_against_a_grid(tmp_path: Path):
    grid = tmp_path / "tiny.toml"
    grid.write_text(GRID)
    expected = expected_from_campaign(grid)
    assert expected == {
        ("pendulum", STAB, "bsac", "lin"): (0, 1, 2),
        ("pendulum", STAB, "sac", "none"): (0, 1, 2),
    }
    root = tmp_path / "agents"
    write_run(root, "pendulum", STAB, "bsac_lin_seed0", [-900, -100])
    write_run(root, "pendulum", STAB, "bsac_lin_seed1", [-900, -100])
    write_run(root, "pendulum", STAB, "bsac_lin_seed2", [-900], finished=False)
    write_run(root, "pendulum", STAB, "sac_none_seed0", [-900, -100])
    runs = discover_runs(root)
    table = runs_table(runs, expected, "tiny.toml")
    assert "| pendulum / pendulum-stabilize | bsac σ_lin | 0, 1 (2) | 0, 1, 2 | seed 2: unfinished" in table
    assert table.rstrip().endswith("| 1, 2 |")  # sac: seeds 1 and 2 missing
    missing = missing_agents(runs, expected)
    assert "pendulum/pendulum-stabilize/sac_none_seed1: missing" in missing
    assert any(m.startswith("pendulum/pendulum-stabilize/bsac_lin_seed2: unfinished") for m in missing)


def test_reference_settings_per_curve_and_buffer_note(tmp_path: Path):
    root = tmp_path / "agents"
    reference = {"norm_reward": True, "update_per_episode": True, "eval_action": "mean", "allow_bounded_clip": True}
    per_episode = {"train_freq": [1, "episode"], "gradient_steps": -1, "buffer_size": 50_000}
    write_run(
        root,
        "pendulum",
        STAB,
        "bsac_clip_seed0",
        [-900, -100],
        every=25_000,
        options=reference,
        hyperparameters=per_episode,
    )
    write_run(
        root, "pendulum", STAB, "sac_none_seed0", [-900, -100], every=25_000, hyperparameters={"buffer_size": 50_000}
    )  # no options: an older run
    runs = discover_runs(root)
    text = reference_section(runs)
    assert (
        "| bsac σ_clip | 1 | on (VecNormalize) | per episode (train_freq=(1, episode), gradient_steps=-1) | mean | bsac + clip (the reference's) |"
        in text
    )
    assert "| sac (unconstrained) | 1 | off (not recorded: trainer before the option) | per step" in text
    note = buffer_note(runs, {"pendulum": 200_000})
    assert "holds every transition" in note and "the same as the paper's 200,000" in note
    write_run(
        root, "pendulum", STAB, "sac_none_seed0", [-900, -100], every=25_000, hyperparameters={"buffer_size": 10_000}
    )
    assert "differ in which transitions are evicted" in buffer_note(discover_runs(root), {"pendulum": 200_000})


# --------------------------------------------------------------------------------------------
# The whole report
# --------------------------------------------------------------------------------------------
def test_report_with_grid_statements_and_highway(tmp_path: Path):
    agents = highway_folder(pendulum_folder(tmp_path / "agents", seeds=1))
    grid = tmp_path / "tiny.toml"
    grid.write_text(GRID)
    out = tmp_path / "report" / "reproduction.md"
    result = generate_report(out, agents, episodes=1, grid=grid, highway_episodes=1)
    text = out.read_text()
    assert "## The paper's statements, checked one by one" in text and "## Runs: seeds per agent" in text
    assert len(result.statements) == 18 and text.count("(unknown) |") == sum(
        s.verdict == UNKNOWN for s in result.statements
    )
    verdicts = {s.verdict for s in result.statements}
    assert verdicts <= {PASS, FAIL, UNKNOWN} and UNKNOWN in verdicts  # one seed: comparisons undecided
    # the grid names 3 seeds per agent: seeds 1, 2 are missing and say so
    assert "pendulum/pendulum-stabilize/bsac_lin_seed1: missing" in result.missing
    assert "fig6" not in result.skipped and (out.parent / "figures" / "fig6_highway_training.png").exists()
    fig6 = text[text.index("## Fig 6") :]
    assert "| btd3 σ_lin | 2 (0, 1) | 100,000 |" in fig6 and "Not re-run: btd3_lin_seed0: no .zip" in fig6
    assert "50% of the paper's ~200,000" in fig6
    assert "Replay buffer: `sdab train` caps it" not in text  # synthetic runs record no buffer size
    assert not list(tmp_path.rglob(".*.tmp"))


def test_report_without_highway_skips_fig6_with_the_reason(tmp_path: Path):
    result = generate_report(
        tmp_path / "r.md", pendulum_folder(tmp_path / "agents", seeds=1, stab_only=True), episodes=1
    )
    assert "no finished highway run on highway-braking" in result.skipped["fig6"]
    assert "highway/highway-braking/btd3_lin_seed*: missing" in result.missing


def test_bad_highway_episodes_is_a_one_line_error(tmp_path: Path):
    from sdab_verify.errors import SdabError

    with pytest.raises(SdabError):
        generate_report(tmp_path / "r.md", tmp_path, highway_episodes=0)


class _Constant:
    """A policy that always answers ``action`` (normalized): stands in for a trained agent's zip."""

    def __init__(self, action: float) -> None:
        self.action = np.full(2, action, dtype=np.float32)

    def predict(self, obs, deterministic: bool = True):
        return self.action, None


def test_edge_share_of_a_saturated_and_a_centred_policy(tmp_path: Path, monkeypatch):
    from sdab_verify.reproduction import highway_agents, highway_training

    stem = write_run(tmp_path, "highway", "highway-braking", "btd3_lin_seed0", [150.0, 150.0], length=300.0)
    stem.with_suffix(".zip").write_bytes(b"")  # never read: load_model is replaced below
    (run,) = discover_runs(tmp_path)
    monkeypatch.setattr(highway_agents, "load_model", lambda agent: _Constant(1.0))
    saturated = highway_training.edge_use(run, 1)
    assert saturated.decisions > 0 and saturated.share == 1.0 and saturated.violations == 0
    monkeypatch.setattr(highway_agents, "load_model", lambda agent: _Constant(0.0))  # σ_lin: the middle
    centred = highway_training.edge_use(run, 1)
    assert centred.share < 0.5


def test_rescalers_that_are_the_same_map_are_called_out(tmp_path: Path):
    found = pendulum_statements(pendulum_folder(tmp_path, seeds=1, stab_only=True))
    stab = by_claim(found, "B.1, Fig 8 (stabilize)", "No significant differences")
    assert "bsac σ_lin and bsac σ_hyp execute the same actions on pendulum-stabilize" in stab.evidence
    assert "bsac σ_lin and bsac σ_pwl execute the same" not in stab.evidence  # σ_pwl differs there


def test_cli_grid_errors_are_one_line(tmp_path: Path, capsys):
    from sdab_verify.cli import main

    args = ["report", "--out", str(tmp_path / "r.md"), "--agents", str(tmp_path), "--episodes", "1"]
    assert main([*args, "--grid", str(tmp_path / "absent.toml")]) == 2
    (tmp_path / "bad.toml").write_text("[[grid]]\nenv = 'Pendulum-v1'\nspecs = ['no-such-spec']\n")
    assert main([*args, "--grid", str(tmp_path / "bad.toml")]) == 2
    assert "Traceback" not in capsys.readouterr().err
    assert not (tmp_path / "r.md").exists()  # no half-written report


def test_budget_sentence_follows_the_steps(tmp_path: Path):
    from sdab_verify.reproduction.runs import budget_paragraph

    pendulum_folder(tmp_path / "full", seeds=1, stab_only=True)  # 50,000 steps: the paper's
    assert "The paper's step budget" in budget_paragraph(discover_runs(tmp_path / "full"), "pendulum")
    write_run(tmp_path / "short", "pendulum", STAB, "bsac_lin_seed0", [-900.0, -100.0], every=5000)
    assert "A smaller budget than the paper's" in budget_paragraph(discover_runs(tmp_path / "short"), "pendulum")


def test_early_evaluations_inside_the_warm_up_are_said_to_be(tmp_path: Path):
    for seed in range(2):
        for stem in (f"sac_none_seed{seed}", f"bsac_lin_seed{seed}"):
            write_run(
                tmp_path,
                "pendulum",
                STAB,
                stem,
                curve(-900, -100, seed),
                every=5000,
                hyperparameters={"learning_starts": 10_000},
            )
    early = by_claim(pendulum_statements(tmp_path), "B.1, Fig 8 (stabilize)", "The stabilizing bounds give higher")
    assert "Every early evaluation lies in the warm-up (learning_starts ≥ 10,000" in early.evidence
