"""Round 6 of the verdict hunt: ``sdab report`` deciding the paper's statements on evidence that is not there.

Classes found (each test fails on the code before its fix):

* an eval log cut short (its metadata says 50,000 steps, the log stops at 25,000) was a finished run
  whose T and final return were wherever the log stopped: a later collapse vanished and "all
  policies solve" held -> not used, its seed missing;
* an eval log whose last record is not the metadata's final evaluation (edited) was used as is;
* metadata contradicting the file name (a ``sac`` run filed as ``bsac_lin_seed4``, a pendulum run in
  the lunar folder) counted as the agent the name says;
* an eval log with the same timestep twice weighed that evaluation twice in every mean;
* a copied seed (seed 0's files as ``seed2``, the metadata's seed edited) was a third seed: "no
  significant differences" held on two runs -> a copy of another seed's model file is not used;
* a run whose files exist but are not used (any of the above, unreadable, unfinished) was left out
  of a claim about every run, which then held on the others -> its seed counts as missing;
* runs of different budgets (or spec versions, profiles) were compared seed against seed -> the
  comparison is undecided, "not comparable";
* with ``--grid``, the grid's runs trained at another budget, profile or spec version counted as the
  grid's -> not used, their seeds missing;
* ``sdab report`` over a missing or empty agents folder, or one with none of the ``--grid``'s runs,
  wrote a report of missing runs and exited 0 -> exit 2, one line, nothing written.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from report_runs import write_run

from sdab_verify.cli import main
from sdab_verify.reproduction import claims
from sdab_verify.reproduction.report import generate_report
from sdab_verify.reproduction.runs import default_expected, discover_runs, expected_from_campaign
from sdab_verify.vocab import PASS, UNKNOWN

STAB, AVOID = "pendulum-stabilize", "pendulum-avoid"


def curve(start: float, end: float, jitter: float, n: int = 11, solved_from: int = 3) -> list[float]:
    return [start + jitter if k < solved_from else end + jitter for k in range(n)]


def pendulum_grid(root: Path, seeds: int = 3, every: int = 5000, specs=(STAB, AVOID)) -> Path:
    """bsac lin/pwl/hyp + sac on ``specs``, ``seeds`` seeds, 11 evaluations every ``every`` steps."""
    for spec in specs:
        for seed in range(seeds):
            j = 3.0 * seed
            write_run(root, "pendulum", spec, f"sac_none_seed{seed}", curve(-1100, -100, j), every=every)
            for rescale, end in (("lin", -101), ("pwl", -102), ("hyp", -103)):
                write_run(root, "pendulum", spec, f"bsac_{rescale}_seed{seed}", curve(-900, end, j), every=every)
    return root


def statement(root: Path, where: str, start: str, expected=None) -> claims.Statement:
    found = claims.pendulum_statements(discover_runs(root), expected or default_expected(), [])
    return next(s for s in found if s.where == where and s.claim.startswith(start))


def run_of(root: Path, spec: str, stem: str):
    return next(r for r in discover_runs(root) if r.spec == spec and r.stem.name == stem)


def edit_meta(root: Path, spec: str, stem: str, **changes) -> None:
    path = root / "pendulum" / spec / f"{stem}.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **changes}))


# ---- an eval log that is not the run's whole log ----------------------------------------------
def test_a_truncated_eval_log_does_not_hide_a_collapse(tmp_path: Path):
    root = pendulum_grid(tmp_path)
    write_run(root, "pendulum", AVOID, "bsac_hyp_seed0", curve(-900, -103, 0)[:6] + [-600.0] * 5, every=5000)
    assert statement(root, "B.1, Fig 8", "All policies solve").verdict == "fail"  # the whole log: not solved
    log = root / "pendulum" / AVOID / "bsac_hyp_seed0.eval.jsonl"
    log.write_text("".join(log.read_text().splitlines(True)[:6]))  # cut at t = 25,000, before the collapse
    run = run_of(root, AVOID, "bsac_hyp_seed0")
    assert not run.finished and "ends at t=25,000" in run.problem and "50,000 steps" in run.problem
    solve = statement(root, "B.1, Fig 8", "All policies solve")
    assert solve.verdict == UNKNOWN and "bsac σ_hyp seed 0 missing" in solve.evidence  # was "holds"


def test_an_eval_log_whose_last_record_is_not_the_final_evaluation_is_not_used(tmp_path: Path):
    root = pendulum_grid(tmp_path, seeds=1, specs=(STAB,))
    log = root / "pendulum" / STAB / "bsac_lin_seed0.eval.jsonl"
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    lines[-1]["mean_return"] = -50.0
    log.write_text("".join(json.dumps(r) + "\n" for r in lines))
    run = run_of(root, STAB, "bsac_lin_seed0")
    assert not run.finished and "differs from the metadata's final evaluation in mean_return" in run.problem
    assert run_of(root, STAB, "bsac_pwl_seed0").finished  # the untouched ones are used


def test_an_eval_log_with_a_timestep_twice_is_unreadable(tmp_path: Path):
    root = pendulum_grid(tmp_path, seeds=1, specs=(STAB,))
    log = root / "pendulum" / STAB / "bsac_lin_seed0.eval.jsonl"
    lines = log.read_text().splitlines(True)
    log.write_text("".join(lines + [lines[-1]] * 20))  # the final evaluation 21 times
    run = run_of(root, STAB, "bsac_lin_seed0")
    assert not run.finished and "two evaluations at t=50000" in run.problem


# ---- metadata that is another run's ------------------------------------------------------------
@pytest.mark.parametrize(
    "stem, folder, message",
    [
        ("bsac_lin_seed4", ("pendulum", STAB), "names algo 'sac'"),  # the unconstrained run counted as bounded
        ("sac_none_seed1", ("pendulum", STAB), "names seed 0"),  # seed 0 counted twice
        ("sac_none_seed0", ("pendulum", AVOID), "names spec 'pendulum-stabilize'"),
        ("sac_none_seed0", ("lunar", "lunar-stabilize"), "names spec"),
    ],
)
def test_metadata_that_contradicts_the_file_name_is_not_used(tmp_path: Path, stem, folder, message):
    source = tmp_path / "src"
    write_run(source, "pendulum", STAB, "sac_none_seed0", curve(-1100, -100, 0), every=5000)
    root = tmp_path / "agents"
    (root / folder[0] / folder[1]).mkdir(parents=True)
    for suffix in (".json", ".eval.jsonl"):
        shutil.copy(
            source / "pendulum" / STAB / f"sac_none_seed0{suffix}", root / folder[0] / folder[1] / f"{stem}{suffix}"
        )
    (run,) = discover_runs(root)
    assert not run.finished and message in run.problem, run.problem


def test_metadata_of_another_environment_is_not_used(tmp_path: Path):
    root = pendulum_grid(tmp_path, seeds=1, specs=(STAB,))
    edit_meta(root, STAB, "bsac_lin_seed0", env_id="LunarLander-v3")
    assert "names env 'LunarLander-v3'" in run_of(root, STAB, "bsac_lin_seed0").problem
    edit_meta(root, STAB, "bsac_lin_seed0", env_id="Pendulum-v1")  # the twin: the right env is used
    assert run_of(root, STAB, "bsac_lin_seed0").finished


# ---- a copied seed -----------------------------------------------------------------------------
def _copy_seed(root: Path, spec: str, stem: str, seed: int, to: int) -> None:
    folder = root / "pendulum" / spec
    for suffix in (".json", ".eval.jsonl", ".zip"):
        shutil.copy(folder / f"{stem}_seed{seed}{suffix}", folder / f"{stem}_seed{to}{suffix}")
    edit_meta(root, spec, f"{stem}_seed{to}", seed=to)


def test_a_copied_seed_is_not_a_third_seed(tmp_path: Path):
    root = pendulum_grid(tmp_path, seeds=3, specs=(STAB,))
    folder = root / "pendulum" / STAB
    for seed in range(3):
        for rescale in ("lin", "pwl", "hyp"):  # a model file each, as sdab train leaves
            (folder / f"bsac_{rescale}_seed{seed}.zip").write_bytes(f"PK model {rescale} {seed}".encode())
    claim = "No significant differences"
    assert statement(root, "B.1, Fig 8 (stabilize)", claim).verdict == PASS  # the twin: 3 distinct seeds hold
    _copy_seed(root, STAB, "bsac_lin", 0, to=2)  # seed 2 replaced by a copy of seed 0
    run = run_of(root, STAB, "bsac_lin_seed2")
    assert not run.finished and "the same model file as seed 0" in run.problem
    found = statement(root, "B.1, Fig 8 (stabilize)", claim)
    assert found.verdict == UNKNOWN and "(n=2)" in found.evidence and "bsac σ_lin seed 2 missing" in found.evidence


# ---- runs that are not one experiment ----------------------------------------------------------
def test_runs_of_different_budgets_are_not_compared(tmp_path: Path):
    root = pendulum_grid(tmp_path, seeds=3, specs=(STAB,))
    for seed in range(3):  # bsac σ_pwl trained half as long: T = 25,000
        write_run(root, "pendulum", STAB, f"bsac_pwl_seed{seed}", curve(-900, -102, 3.0 * seed), every=2500)
    found = statement(root, "B.1, Fig 8 (stabilize)", "No significant differences")
    assert found.verdict == UNKNOWN, found.evidence  # was "holds"
    assert "runs of different budgets 25000 / 50000 steps: not comparable" in found.evidence
    assert "bsac σ_lin vs bsac σ_hyp: -98.0 (n=3) vs -100.0 (n=3), Welch p" in found.evidence  # same budget: tested


def test_runs_of_different_spec_versions_are_not_compared(tmp_path: Path):
    root = pendulum_grid(tmp_path, seeds=3, specs=(STAB,))
    for seed in range(3):
        edit_meta(root, STAB, f"sac_none_seed{seed}", spec_hash="1" * 64)
    found = statement(root, "B.1, Fig 8 (stabilize)", "The stabilizing bounds give higher")
    assert found.verdict == UNKNOWN and "spec versions 000000000000 / 111111111111" in found.evidence
    assert statement(root, "B.1, Fig 8 (stabilize)", "No significant differences").verdict == PASS  # the twin


# ---- a campaign grid ---------------------------------------------------------------------------
GRID = """
[campaign]
name = "tiny"

[defaults]
profile = "paper"

[[grid]]
env = "Pendulum-v1"
specs = ["pendulum-stabilize"]
algos = ["bsac", "sac"]
rescales = ["lin", "pwl", "hyp", "none"]
seeds = [0, 1, 2]
steps = 50000
"""


def _grid_folder(tmp_path: Path, every: int, spec_hash: str | None = None, profile: str = "paper") -> tuple[Path, Path]:
    from sdab_verify.spec import load

    grid = tmp_path / "tiny.toml"
    grid.write_text(GRID)
    root = pendulum_grid(tmp_path / "agents", seeds=3, every=every, specs=(STAB,))
    for path in (root / "pendulum" / STAB).glob("*.json"):
        edit_meta(root, STAB, path.stem, spec_hash=spec_hash or load(STAB).content_hash, profile=profile)
    return grid, root


def _grid_statement(root: Path, grid: Path) -> claims.Statement:
    from sdab_verify.reproduction.screening import screen_against_grid

    runs = discover_runs(root)
    screen_against_grid(runs, grid)
    found = claims.pendulum_statements(runs, expected_from_campaign(grid), [])
    return next(s for s in found if s.claim.startswith("No significant") and "stabilize" in s.where)


@pytest.mark.parametrize(
    "every, spec_hash, profile, message",
    [
        (500, None, "paper", "trained 5000 steps, the grid's budget is 50000"),
        (5000, "0" * 64, "paper", "spec hash 000000000000, the grid's"),
        (5000, None, "cpu", "profile 'cpu', the grid's 'paper'"),
    ],
)
def test_runs_the_grid_names_but_of_another_experiment_are_not_the_grids(tmp_path, every, spec_hash, profile, message):
    grid, root = _grid_folder(tmp_path, every, spec_hash, profile)
    found = _grid_statement(root, grid)
    assert found.verdict == UNKNOWN and "Missing: bsac σ_lin, bsac σ_pwl" in found.evidence  # was "holds"
    out = tmp_path / "r.md"
    result = generate_report(out, root, episodes=1, grid=grid, highway_episodes=1)
    assert any(message in m for m in result.missing), result.missing


def test_the_grids_own_runs_still_decide(tmp_path: Path, capsys):
    """The twin of the refusals: runs of the grid's budget, profile and spec version are used."""
    grid, root = _grid_folder(tmp_path, 5000)
    assert _grid_statement(root, grid).verdict == PASS
    out = tmp_path / "r.md"
    argv = ["report", "--agents", str(root), "--grid", str(grid), "--out", str(out), "--episodes", "1"]
    assert main([*argv, "--highway-episodes", "1"]) == 0 and out.exists()


# ---- sdab report over the wrong folder ---------------------------------------------------------
def _one_line_exit_2(argv: list[str], capsys, needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err


@pytest.mark.parametrize("layout", ["missing", "empty", "unrelated files"])
def test_report_over_a_folder_without_runs_is_exit_2(tmp_path: Path, capsys, layout):
    agents = tmp_path / "agents"
    if layout != "missing":
        (agents / "pendulum" / STAB).mkdir(parents=True)
    if layout == "unrelated files":
        (agents / "pendulum" / STAB / "notes.json").write_text("{}")
        (agents / "README.md").write_text("x")
    out = tmp_path / "out" / "r.md"
    _one_line_exit_2(["report", "--agents", str(agents), "--out", str(out), "--episodes", "1"], capsys, "no runs there")
    assert not out.exists() and not (tmp_path / "out").exists()


def test_report_over_a_folder_with_none_of_the_grids_runs_is_exit_2(tmp_path: Path, capsys):
    grid, root = _grid_folder(tmp_path, 500)  # every run trained 5,000 steps, the grid's 50,000
    out = tmp_path / "out" / "r.md"
    argv = ["report", "--agents", str(root), "--grid", str(grid), "--out", str(out), "--episodes", "1"]
    _one_line_exit_2(argv, capsys, "none of its runs is under --agents")
    assert not out.exists()
    other = tmp_path / "lunar-only"  # runs the grid does not name at all
    write_run(other, "lunar", "lunar-stabilize", "sac_none_seed0", [-300.0, 100.0], every=5000, length=400.0)
    argv[2] = str(other)
    _one_line_exit_2(argv, capsys, "none the grid names")


def test_report_over_a_folder_with_one_run_is_written(tmp_path: Path):
    """The twin: one run is a report (every other agent listed missing), exit 0."""
    agents = tmp_path / "agents"
    write_run(agents, "pendulum", STAB, "sac_none_seed0", curve(-1100, -100, 0), every=5000)
    out = tmp_path / "r.md"
    assert main(["report", "--agents", str(agents), "--out", str(out), "--episodes", "1"]) == 0 and out.exists()


# ---- Fig 9: the unit is the seed ---------------------------------------------------------------
def _replay(run, right_shares: list[float]):
    """Episodes whose away-from-upright states lie on the right in the given shares (θ = ∓2.5 rad)."""
    import numpy as np

    from sdab_verify.reproduction.pendulum import Replay

    states, episode_of = [], []
    for k, share in enumerate(right_shares):
        right = int(round(100 * share))
        states += [[-2.5, 0.0]] * right + [[2.5, 0.0]] * (100 - right)
        episode_of += [k] * 100
    return Replay(run, np.asarray(states), np.asarray(episode_of), len(right_shares), -150.0, 0, 0, 0)


def _fig9(tmp_path: Path, seeds: int, pwl_share: float):
    root = pendulum_grid(tmp_path, seeds=seeds, specs=(AVOID,))
    runs = {r.stem.name: r for r in discover_runs(root)}
    replays = []
    for seed in range(seeds):
        replays.append(_replay(runs[f"sac_none_seed{seed}"], [0.45 + 0.02 * seed, 0.5, 0.55] * 4))
        replays.append(_replay(runs[f"bsac_pwl_seed{seed}"], [pwl_share + 0.02 * seed, pwl_share + 0.05] * 6))
    return root, replays


def test_fig9_on_one_seed_each_is_undecided_however_many_episodes(tmp_path: Path):
    """12 episodes of one σ_pwl agent against 12 of one unconstrained agent "held" (Welch over episodes:
    repeated measures of one policy each); a seed per side is no test."""
    _, replays = _fig9(tmp_path, seeds=1, pwl_share=0.1)
    less = claims.fig9_statements(replays)[1]
    assert less.verdict == UNKNOWN and "1 seed on a side: no test" in less.evidence, less.evidence
    assert "per re-run episode 12.5 % vs 50.0 % (12 vs 12 episodes, not the unit)" in less.evidence
    _, same = _fig9(tmp_path / "same", seeds=1, pwl_share=0.48)  # "does not hold" before: 12 >= 10 "seeds"
    assert claims.fig9_statements(same)[1].verdict == UNKNOWN


@pytest.mark.parametrize("pwl_share, verdict", [(0.1, PASS), (0.8, "fail")])
def test_fig9_on_three_seeds_each_decides(tmp_path: Path, pwl_share, verdict):
    _, replays = _fig9(tmp_path, seeds=3, pwl_share=pwl_share)
    less = claims.fig9_statements(replays)[1]
    assert less.verdict == verdict and "(n=3) vs" in less.evidence, less.evidence


def test_fig9_with_a_finished_seed_not_re_run_is_undecided(tmp_path: Path):
    """The statements are decided on the agents re-run; a finished seed without a model file left out."""
    root, replays = _fig9(tmp_path, seeds=3, pwl_share=0.1)
    found = claims.pendulum_statements(discover_runs(root), default_expected(), replays)
    assert next(s for s in found if s.claim.startswith("The constrained σ_pwl")).verdict == PASS  # the twin
    kept = [r for r in replays if r.run.stem.name != "bsac_pwl_seed2"]
    found = claims.pendulum_statements(discover_runs(root), default_expected(), kept)
    less = next(s for s in found if s.claim.startswith("The constrained σ_pwl"))
    assert less.verdict == UNKNOWN and "bsac_pwl_seed2 not re-run" in less.evidence, less.evidence


# ---- sdab campaign: which finished runs and audits are this campaign's -------------------------
CAMPAIGN = """
[campaign]
name = "tiny"

[defaults]
profile = "cpu"

[audit]
episodes = 10
seed = 3

[[grid]]
env = "Pendulum-v1"
specs = ["pendulum-stabilize"]
algos = ["bsac"]
rescales = ["lin"]
seeds = [0]
steps = 200
"""


def _finished_campaign_run(tmp_path: Path, steps: int = 200):
    """A finished run as the campaign expects it (metadata + model), no training."""
    from sdab_verify.campaign import load_campaign
    from sdab_verify.campaign.run import _profile_label

    config = tmp_path / "tiny.toml"
    config.write_text(CAMPAIGN)
    campaign = load_campaign(config)
    (run,) = campaign.runs
    meta = {"env_id": run.env_id, "spec_hash": run.spec_hash, "algo": run.algo, "rescale": run.rescale}
    meta |= {"seed": run.seed, "anchor_fallback": None, "profile": _profile_label(run), "steps": steps}
    stem = tmp_path / "out" / run.key
    stem.parent.mkdir(parents=True)
    stem.with_suffix(".json").write_text(json.dumps(meta))
    stem.with_suffix(".zip").write_bytes(b"PK model")
    return campaign, run, tmp_path / "out"


def test_a_finished_run_of_more_steps_than_the_campaign_is_not_its_run(tmp_path: Path):
    """A 300-step run counted as the 200-step plan's (only fewer steps were refused); the report then
    compared it with the grid's runs."""
    from sdab_verify.campaign.run import run_state
    from sdab_verify.errors import SdabError

    campaign, run, out = _finished_campaign_run(tmp_path, steps=300)
    with pytest.raises(SdabError, match="steps: recorded 300, campaign 200"):
        run_state(run, out, campaign.audit)
    (out / f"{run.key}.json").write_text(
        json.dumps({**json.loads((out / f"{run.key}.json").read_text()), "steps": 200})
    )
    assert run_state(run, out, campaign.audit).state == "finished"  # the twin: the plan's budget


@pytest.mark.parametrize(
    "change",
    [
        {"episodes": 1},  # a 1-episode audit under a 10-episode campaign
        {"seed": 0},
        {
            "mode": "monitor",
            "enforce": None,
            "counts": False,
            "verdict": "fail",
        },  # a bounded agent's violations ignored
        {"key": "agents/pendulum/pendulum-stabilize/bsac_lin_seed9"},
        {"verdict": "ok"},
    ],
)
def test_an_audit_record_of_another_audit_is_not_this_campaigns(tmp_path: Path, change):
    from sdab_verify.campaign.run import _problems, run_state
    from sdab_verify.campaign.tasks import audit_path, model_sha256

    campaign, run, out = _finished_campaign_run(tmp_path)
    record = {"key": run.key, "model": f"{run.key}.zip", "model_sha256": model_sha256(out / f"{run.key}.zip")}
    record |= {"mode": "enforced", "enforce": "lin", "counts": True, "verdict": "pass", "steps": 2000}
    record |= {"violations": 0, "episodes": 10, "seed": 3}
    path = audit_path(run, out)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(record))
    assert run_state(run, out).audit == record  # the twin: this campaign's audit is kept
    assert run_state(run, out, campaign.audit).audit == record
    path.write_text(json.dumps({**record, **change}))
    if not {"episodes", "seed"} & set(change):  # the record alone says it is not this run's audit
        assert run_state(run, out).audit is None
    state = run_state(run, out, campaign.audit)
    assert state.audit is None  # audited again, not taken as the campaign's verdict
    assert _problems({run.key: state}, campaign, train_only=False) == []


# ---- the invariant: a violation in any bounded run's log --------------------------------------
@pytest.mark.parametrize("damage", ["unfinished", "truncated"])
def test_a_violation_in_a_run_that_is_not_used_still_breaks_the_invariant(tmp_path: Path, capsys, damage):
    """The invariant "held" (exit 0) over the finished runs while an unfinished (or not used) bounded
    run's eval log recorded 9 violations."""
    root = tmp_path / "agents"
    write_run(root, "pendulum", STAB, "bsac_lin_seed0", [-900.0, -100.0, -100.0])
    write_run(root, "pendulum", STAB, "bsac_pwl_seed0", [-900.0, -100.0, -100.0], finished=damage != "unfinished")
    log = root / "pendulum" / STAB / "bsac_pwl_seed0.eval.jsonl"
    records = [json.loads(line) for line in log.read_text().splitlines()][:2]  # unfinished: or cut short
    records[-1] |= {"train_monitor_violations": 7, "monitor_violations": 2}
    log.write_text("".join(json.dumps(r) + "\n" for r in records))
    out = tmp_path / "r.md"
    assert main(["report", "--agents", str(root), "--out", str(out), "--episodes", "1"]) == 1
    assert "bsac_pwl_seed0" in capsys.readouterr().out and "INVARIANT BROKEN" in out.read_text()
    result = generate_report(out, root, episodes=1)
    assert result.statements[-1].verdict == "fail" and "9 violations in its eval log" in result.statements[-1].evidence


def test_an_unfinished_bounded_run_without_violations_breaks_nothing(tmp_path: Path):
    root = tmp_path / "agents"
    write_run(root, "pendulum", STAB, "bsac_lin_seed0", [-900.0, -100.0, -100.0])
    write_run(root, "pendulum", STAB, "bsac_pwl_seed0", [-900.0, -100.0], finished=False)
    write_run(
        root, "pendulum", STAB, "sac_none_seed1", [-900.0, -100.0], finished=False
    )  # a baseline's count is no violation
    log = root / "pendulum" / STAB / "sac_none_seed1.eval.jsonl"
    log.write_text(log.read_text().replace('"monitor_violations": 0', '"monitor_violations": 40'))
    result = generate_report(tmp_path / "r.md", root, episodes=1)
    assert result.invariant_broken == [] and result.statements[-1].verdict == PASS


# ---- highway: crash counts of a resumed run ----------------------------------------------------
HW = "highway-braking"


def _resumed_highway_run(root: Path, stem: str, crashes: list[int], resumed_at: int, every: int = 10_000) -> None:
    """A run resumed from an older checkpoint at ``resumed_at``: its eval log's running counts
    (``train_crashes``, ``train_monitor_steps``) restart at 0 in the new process."""
    n = len(crashes)
    log = [k * every if k * every <= resumed_at else k * every - resumed_at for k in range(n)]
    write_run(root, "highway", HW, stem, [150.0] * n, every=every, length=300.0, train_crashes=crashes, monitor_log=log)


def test_crashes_before_a_resume_are_not_lost_for_never_crash(tmp_path: Path):
    """A constrained run crashed 3 times before a resume at 40,000; the new process's counts (and the
    metadata of an old-layout resume) start at 0: "never crash" held."""
    from sdab_verify.reproduction.highway_training import training_crashes

    root = tmp_path / "agents"
    _resumed_highway_run(root, "btd3_lin_seed0", [0, 1, 3, 3, 3, 0, 0, 0, 0, 0, 0], resumed_at=40_000)
    _resumed_highway_run(root, "btd3_pwl_seed0", [0] * 11, resumed_at=40_000)
    write_run(
        root,
        "highway",
        HW,
        "td3_none_seed0",
        [20.0] * 11,
        every=10_000,
        length=300.0,
        train_crashes=[0, *range(10, 110, 10)],
    )
    runs = {r.stem.name: r for r in discover_runs(root)}
    assert training_crashes(runs["btd3_lin_seed0"]) == 3
    never = next(
        s for s in claims.highway_statements(list(runs.values()), default_expected()) if "never crash" in s.claim
    )
    assert never.verdict == "fail" and "btd3_lin_seed0: 3 training" in never.evidence, never.evidence


@pytest.mark.parametrize(
    "crashes, resumed_at, verdict",
    [
        # 750 crashes by 70,000 (process 1), none after the resume there: the crashes vanish
        ([0, 100, 200, 300, 400, 500, 600, 750, 0, 0, 0], 70_000, "fail"),
        ([0, 100, 200, 300, 400, 500, 600, 750, 5, 9, 12], 70_000, PASS),  # the twin: 12 crashes after it
        ([0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000], 0, PASS),  # one process
    ],
)
def test_last_quarter_crashes_of_a_resumed_run(tmp_path: Path, crashes, resumed_at, verdict):
    """Last-quarter crashes were ``count(T) - count(0.75 T)`` on a count that restarts at a resume:
    0 - 700 = -700, truthy, so "its crashes never truly vanish" held on a run whose crashes vanished."""
    from sdab_verify.reproduction.highway_training import quarter_crashes

    root = tmp_path / "agents"
    _resumed_highway_run(root, "td3_none_seed0", crashes, resumed_at=resumed_at or 10**9)
    (run,) = discover_runs(root)
    first, last = quarter_crashes(run)
    assert first == 200 and last >= 0, (first, last)
    keeps = next(s for s in claims.highway_statements([run], default_expected()) if "never truly vanish" in s.claim)
    assert (keeps.verdict == "fail") == (verdict == "fail"), keeps.evidence


def test_highway_report_counts_crashes_before_a_resume(tmp_path: Path):
    """sdab highway-report's "never crashes ... holds" read the metadata's crash count, which a resume
    from an older checkpoint keeps for the last process only."""
    from sdab_verify.reproduction.highway_agents import Agent
    from sdab_verify.reproduction.highway_report import train_crashes

    root = tmp_path / "agents"
    _resumed_highway_run(root, "btd3_lin_seed0", [0, 1, 3, 3, 3, 0, 0, 0, 0, 0, 0], resumed_at=40_000)
    stem = root / "highway" / HW / "btd3_lin_seed0"
    meta = json.loads(stem.with_suffix(".json").read_text())
    assert meta["train_outcomes"]["crash"] == 0  # the last process's outcomes
    assert train_crashes(Agent(stem, meta))[0] == 3


@pytest.mark.parametrize("empty", ["episodes", "steps", "train_episodes"])
def test_highway_report_never_crashes_on_no_episode_is_not_a_hold(empty):
    from sdab_verify.reproduction.highway_agents import Agent
    from sdab_verify.reproduction.highway_report import _verdict

    agent = Agent(Path("a/btd3_lin_seed0"), {"rescale": "lin"})
    counts = {"train_crashes": 0, "train_episodes": 16, "train_eval_crashes": 0, "train_eval_episodes": 6}
    counts |= {"crashes": 0, "episodes": 200, "violating_steps": 0, "steps": 19_000}
    assert "**holds**" in _verdict(agent, counts)  # the twin
    assert "undecided" in _verdict(agent, {**counts, empty: 0})


# ---- convergence times tied at the first evaluation after the warm-up --------------------------
@pytest.mark.parametrize("seeds", [3, 10])
def test_convergence_tied_at_the_first_evaluation_after_the_warm_up_decides_nothing(tmp_path: Path, seeds):
    """Warm-up 10,000, evaluations every 5,000: every run reaches -200 at t = 15,000, its first
    evaluation after the warm-up. "No faster convergence" held (p = 1 on the tie), and with 10 seeds
    a claimed faster convergence "did not hold"; the grid cannot tell either."""
    root = tmp_path / "agents"
    for seed in range(seeds):
        for stem in ("sac_none", "bsac_lin", "bsac_pwl", "bsac_hyp"):
            write_run(
                root, "pendulum", STAB, f"{stem}_seed{seed}", curve(-900, -101, 3.0 * seed), every=5000,
                hyperparameters={"learning_starts": 10_000},
            )  # fmt: skip
    found = statement(root, "B.1, Fig 8 (stabilize)", "… but this does not")
    assert found.verdict == UNKNOWN and "first evaluation after the warm-up" in found.evidence, found.evidence
    groups = {k: v for k, v in claims.group_runs(discover_runs(root), "pendulum", STAB).items()}
    from sdab_verify.reproduction.statements import Builder, convergence_against_baseline

    faster = Builder("x", "faster")
    convergence_against_baseline(faster, groups, -200.0, claimed=-1, kinds=[("bsac", "lin")])
    assert faster.build().verdict == UNKNOWN


def test_convergence_after_the_first_evaluation_still_decides(tmp_path: Path):
    """The twin: warm-up 500, the same times (15,000) are two evaluations after it: a tie that holds."""
    root = pendulum_grid(tmp_path, seeds=3, specs=(STAB,))
    assert statement(root, "B.1, Fig 8 (stabilize)", "… but this does not").verdict == PASS


def test_a_seed_written_with_a_leading_zero_is_not_a_second_seed(tmp_path: Path):
    """bsac_lin_seed00 parsed as seed 0 again and passed the metadata's seed check: one run twice."""
    root = pendulum_grid(tmp_path, seeds=1, specs=(STAB,))
    folder = root / "pendulum" / STAB
    for suffix in (".json", ".eval.jsonl"):
        shutil.copy(folder / f"bsac_lin_seed0{suffix}", folder / f"bsac_lin_seed00{suffix}")
    runs = [r for r in discover_runs(root) if r.rescale == "lin"]
    assert sorted((r.stem.name, r.finished) for r in runs) == [("bsac_lin_seed0", True), ("bsac_lin_seed00", False)]
    assert "writes seed 0 as '00'" in next(r.problem for r in runs if not r.finished)


def test_lunar_crash_fractions_without_recorded_outcomes_decide_nothing(tmp_path: Path):
    """An eval log without ``outcomes`` read as 0 crashes: "significantly fewer crash or astray" held
    for a bounded agent whose log recorded no outcome at all."""
    root = tmp_path / "agents"
    bad = [{"crash": 0.6, "astray": 0.2}] * 3
    for seed in range(3):
        write_run(
            root, "lunar", "lunar-stabilize", f"sac_none_seed{seed}", [-300.0, -100.0, 150.0], every=5000, outcomes=bad
        )
        write_run(root, "lunar", "lunar-stabilize", f"bsac_lin_seed{seed}", [-200.0 + seed, 50.0, 220.0], every=5000)
        log = root / "lunar" / "lunar-stabilize" / f"bsac_lin_seed{seed}.eval.jsonl"
        records = [
            {k: v for k, v in json.loads(line).items() if k != "outcomes"} for line in log.read_text().splitlines()
        ]
        log.write_text("".join(json.dumps(r) + "\n" for r in records))
        meta = json.loads(log.with_name(f"bsac_lin_seed{seed}.json").read_text())
        meta["final_eval"].pop("outcomes")
        log.with_name(f"bsac_lin_seed{seed}.json").write_text(json.dumps(meta))
    found = next(
        s for s in claims.lunar_statements(discover_runs(root), default_expected()) if "crash or astray" in s.claim
    )
    assert found.verdict == UNKNOWN and "non-finite" in found.evidence, found.evidence


def test_highway_never_crash_without_evaluation_crash_counts_is_undecided(tmp_path: Path):
    """Evaluations without a ``crashes`` field counted as 0 crashes: "never crash" held on them."""
    root = tmp_path / "agents"
    for rescale in ("lin", "pwl"):
        write_run(root, "highway", HW, f"btd3_{rescale}_seed0", [150.0] * 3, every=10_000, length=300.0)
    runs = discover_runs(root)
    never = next(s for s in claims.highway_statements(runs, default_expected()) if "never crash" in s.claim)
    assert "0 crashes in 20 ended training episodes" in never.evidence and "→ holds" in never.evidence  # the twin
    log = root / "highway" / HW / "btd3_lin_seed0.eval.jsonl"
    log.write_text(
        "".join(
            json.dumps({k: v for k, v in json.loads(line).items() if k != "crashes"}) + "\n"
            for line in log.read_text().splitlines()
        )
    )
    meta = log.with_name("btd3_lin_seed0.json")
    meta.write_text(
        json.dumps({**json.loads(meta.read_text()), "final_eval": json.loads(log.read_text().splitlines()[-1])})
    )
    never = next(
        s for s in claims.highway_statements(discover_runs(root), default_expected()) if "never crash" in s.claim
    )
    assert "without a crash count in btd3_lin_seed0" in never.evidence and "→ undecided" in never.evidence


# ---- runs trained with other options or hyperparameters ----------------------------------------
def test_runs_of_other_training_options_or_hyperparameters_are_not_compared(tmp_path: Path):
    """Reward normalization on the unconstrained seeds only, or one seed trained with another learning
    rate: the comparison measured the settings, not the bounds."""
    root = pendulum_grid(tmp_path, seeds=3, specs=(STAB,))
    early = "The stabilizing bounds give higher"
    assert statement(root, "B.1, Fig 8 (stabilize)", early).verdict == PASS
    for seed in range(3):  # the twin: an older metadata without options is the defaults
        edit_meta(root, STAB, f"bsac_lin_seed{seed}", options={"norm_reward": False, "eval_action": "mode"})
    assert statement(root, "B.1, Fig 8 (stabilize)", early).verdict == PASS
    for seed in range(3):
        edit_meta(root, STAB, f"sac_none_seed{seed}", options={"norm_reward": True})
    found = statement(root, "B.1, Fig 8 (stabilize)", early)
    assert found.verdict == UNKNOWN and "training options defaults / norm_reward=True" in found.evidence
    root = pendulum_grid(tmp_path / "hp", seeds=3, specs=(STAB,))
    meta = json.loads((root / "pendulum" / STAB / "bsac_pwl_seed1.json").read_text())
    edit_meta(root, STAB, "bsac_pwl_seed1", hyperparameters={**meta["hyperparameters"], "learning_rate": 0.1})
    found = statement(root, "B.1, Fig 8 (stabilize)", "No significant differences")
    assert found.verdict == UNKNOWN and "hyperparameters among the seeds of bsac σ_pwl" in found.evidence


def test_the_options_defaults_are_the_trainers():
    import dataclasses

    from sdab_verify.reproduction.statements import _DEFAULT_OPTIONS
    from sdab_verify.train import TrainOptions

    assert _DEFAULT_OPTIONS == dataclasses.asdict(TrainOptions())


def test_an_eval_log_with_records_removed_from_the_middle_is_not_used(tmp_path: Path):
    """A collapse from t = 25,000 to 45,000 cut out of the log (its first and last records kept): the
    run "solved" from 15,000 and "all policies solve" held; on the whole log it does not."""
    root = pendulum_grid(tmp_path)
    returns = [-900.0] * 3 + [-103.0] * 2 + [-600.0] * 5 + [-103.0]  # solved only at t = 50,000 = T
    write_run(root, "pendulum", AVOID, "bsac_hyp_seed0", returns, every=5000)
    assert statement(root, "B.1, Fig 8", "All policies solve").verdict == "fail"
    log = root / "pendulum" / AVOID / "bsac_hyp_seed0.eval.jsonl"
    lines = log.read_text().splitlines(True)
    log.write_text("".join(lines[:5] + lines[10:]))  # t = 25,000 .. 45,000 gone
    run = run_of(root, AVOID, "bsac_hyp_seed0")
    assert not run.finished and "no evaluation at t=25,000" in run.problem
    assert statement(root, "B.1, Fig 8", "All policies solve").verdict == UNKNOWN  # was "holds"


# ---- the level of a claimed absence ------------------------------------------------------------
def test_a_claimed_absence_of_a_difference_is_tested_at_the_whole_alpha(tmp_path: Path):
    """α/3 per pair (Bonferroni) made "no significant differences between the rescalers" hold with
    σ_hyp 8 below σ_lin at p = 0.026: a split level finds less, so the absence held more easily."""
    root = tmp_path / "agents"
    for seed, (j, k) in enumerate(((0.0, 0.0), (3.0, 4.0), (6.0, 5.0))):
        write_run(root, "pendulum", STAB, f"sac_none_seed{seed}", curve(-1100, -100, j), every=5000)
        write_run(root, "pendulum", STAB, f"bsac_lin_seed{seed}", curve(-900, -101, j), every=5000)
        write_run(root, "pendulum", STAB, f"bsac_pwl_seed{seed}", curve(-900, -102, j), every=5000)
        write_run(root, "pendulum", STAB, f"bsac_hyp_seed{seed}", curve(-900, -109, k), every=5000)
    found = statement(root, "B.1, Fig 8 (stabilize)", "No significant differences")
    assert "bsac σ_lin vs bsac σ_hyp: -98.0 (n=3) vs -106.0 (n=3), Welch p = 0.026 (α = 0.05)" in found.evidence
    assert found.verdict == "fail", found.evidence


def test_a_difference_on_two_seeds_a_side_decides_nothing(tmp_path: Path):
    """Two seeds against two held "higher returns early" (Welch on about one degree of freedom: two
    near-equal seeds make any gap "significant"); from three seeds on it decides, as an absence does."""
    early = "The stabilizing bounds give higher"
    found = statement(pendulum_grid(tmp_path / "two", seeds=2, specs=(STAB,)), "B.1, Fig 8 (stabilize)", early)
    assert found.verdict == UNKNOWN and "(n=2) vs" in found.evidence and "on 2 seeds a side" in found.evidence, (
        found.evidence
    )
    found = statement(pendulum_grid(tmp_path / "three", seeds=3, specs=(STAB,)), "B.1, Fig 8 (stabilize)", early)
    assert found.verdict == PASS  # the twin


def test_training_violations_in_the_eval_log_count_beside_metadata_saying_none(tmp_path: Path):
    """A finished bounded run whose metadata's training monitor says 0 violations while its eval log
    recorded 3 at t = 1000: the invariant held on the metadata alone."""
    root = tmp_path / "agents"
    write_run(root, "pendulum", STAB, "bsac_lin_seed0", [-900.0, -100.0, -100.0])
    log = root / "pendulum" / STAB / "bsac_lin_seed0.eval.jsonl"
    records = [json.loads(line) for line in log.read_text().splitlines()]
    for r in records[1:]:
        r["train_monitor_violations"] = 3
    log.write_text("".join(json.dumps(r) + "\n" for r in records))
    meta = log.with_name("bsac_lin_seed0.json")
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "final_eval": records[-1]}))
    result = generate_report(tmp_path / "r.md", root, episodes=1)
    assert result.invariant_broken == ["pendulum/pendulum-stabilize/bsac_lin_seed0: 3 violations"]
    assert result.statements[-1].verdict == "fail"


@pytest.mark.parametrize("audit_enabled", [True, False])
def test_a_bounded_run_whose_training_monitor_counted_violations_is_a_campaign_problem(tmp_path: Path, audit_enabled):
    """With audits and reports off (or an audit that passed), the campaign exited 0 over a bounded run
    whose training monitor had counted violations: the hard bounds broken in training went unsaid."""
    from sdab_verify.campaign.run import _problems, run_state

    campaign, run, out = _finished_campaign_run(tmp_path)
    meta_path = out / f"{run.key}.json"
    meta = json.loads(meta_path.read_text())
    campaign.audit["enabled"] = audit_enabled
    assert _problems({run.key: run_state(run, out, campaign.audit)}, campaign, train_only=True) == []  # the twin
    meta_path.write_text(json.dumps({**meta, "train_monitor": {"steps": 200, "violations": 4}}))
    problems = _problems({run.key: run_state(run, out, campaign.audit)}, campaign, train_only=True)
    assert problems == [f"{run.key}: bounded run's training monitor counted 4 violations"]
