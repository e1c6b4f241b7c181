"""`sdab highway-report` on a tiny budget: crash and violation counts agree with each other and with an
independent recount, crash cases replay exactly (and a tampered case does not), the diagnosis rules,
and the report generator on synthetic logs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from sdab_verify import highway_eval as he
from sdab_verify.algos import hyperparams_for, make_algo
from sdab_verify.cli import main
from sdab_verify.errors import SdabError
from sdab_verify.spec import load
from sdab_verify.traces import read_trace
from sdab_verify.wrappers import make_env

SPEC = "highway-braking"
DURATION = 6.0  # 30 decisions per episode: enough for a policy steering hard left to crash


def saturated_agent(directory: Path, algo: str, rescale: str, normalized=(5.0, -5.0)) -> he.Agent:
    """A freshly built (untrained) agent whose actor always outputs tanh(normalized) ≈ (+1, -1):
    full speed and hard left. Saved with the metadata sidecar `sdab train` writes."""
    spec = load(SPEC)
    env = make_env(spec, None if rescale == "none" else rescale, monitor=False)
    params = {**hyperparams_for(spec.env_id, algo, "cpu"), "buffer_size": 64, "learning_starts": 8}
    model = make_algo(algo, env, seed=0, hyperparams=params)
    last = model.policy.actor.mu[-2]  # Linear before the tanh
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(normalized))
    stem = directory / f"{algo}_{rescale}_seed0"
    model.save(stem.with_suffix(".zip"))
    meta = {
        "format": "sdab-agent/1",
        "env_id": spec.env_id,
        "spec": SPEC,
        "spec_hash": spec.content_hash,
        "algo": algo,
        "rescale": rescale,
        "anchor_fallback": None,
        "seed": 0,
        "steps": 0,
        "eval_log": stem.name + ".eval.jsonl",
        "train_outcomes": {},
    }
    stem.with_suffix(".json").write_text(json.dumps(meta))
    env.close()
    return he.Agent(stem, meta)


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    root = tmp_path_factory.mktemp("agents")
    return {"td3": saturated_agent(root, "td3", "none"), "btd3": saturated_agent(root, "btd3", "lin"), "root": root}


@pytest.fixture(scope="module")
def unconstrained(agents, tmp_path_factory):
    crash_dir = tmp_path_factory.mktemp("crashes")
    result = he.evaluate_agent(agents["td3"], SPEC, 3, seed=7, duration=DURATION, crash_dir=crash_dir, full_cases=2)
    return result, crash_dir


def margins_outside(case: dict) -> int:
    """Steps outside [low, high], recounted from the case's own arrays (not the monitor's)."""
    a, low, high = (np.asarray(case[k]) for k in ("action", "low", "high"))
    return int(np.sum(np.any((a < low) | (a > high), axis=1)))


def test_traffic_is_randomized_reproducibly_within_the_stated_ranges():
    configs = [he.traffic_config(5, k) for k in range(50)]
    assert configs[3] == he.traffic_config(5, 3) and configs[3] != configs[4]
    for key, (lo, hi) in (
        ("vehicles_density", he.DENSITY_RANGE),
        ("speed_spread", he.SPREAD_RANGE),
        ("lane_keeper_fraction", he.KEEPER_RANGE),
    ):
        values = [c[key] for c in configs]
        assert lo <= min(values) and max(values) <= hi and np.ptp(values) > 0.5 * (hi - lo)
    assert all(c["duration"] == he.DURATION_S for c in configs)


def test_unconstrained_agent_crashes_and_counts_agree(unconstrained):
    result, crash_dir = unconstrained
    detail = result["episodes_detail"]
    crashed = sum(r["crashed"] for r in detail)
    assert result["crashes"] == crashed == len(result["cases"]) == 3  # hard left at full speed: every episode
    assert result["violating_steps"] == sum(r["violating_steps"] for r in detail) > 0
    assert result["violations"] == sum(r["violations"] for r in detail) >= result["violating_steps"]
    assert result["steps"] == sum(r["steps"] for r in detail) < 3 * 5 * DURATION
    full, light = [], []
    for path, row in zip(result["cases"], [r for r in detail if r["crashed"]]):
        case = he.load_case(path)
        assert case["crashed"] and (case["offroad"] or case["collision"])
        assert case["seed"] == row["seed"] and case["steps"] == row["steps"]
        assert len(case["violating_steps"]) == row["violating_steps"]
        (full if case["full"] else light).append(case)
    assert len(full) == 2 and len(light) == 1 and "obs" not in light[0] and light[0]["action"]
    for case in full:
        assert margins_outside(case) == len(case["violating_steps"])  # the monitor agrees with a recount
        assert len(case["obs"]) == case["steps"] + 1 and case["diagnosis"]["assumption"] == "bounds-left"
    trace = read_trace(crash_dir / "td3_none_seed0__highway-braking.crashes.rrd")  # full cases only
    assert sorted(set(trace.episode.tolist())) == [c["episode"] for c in full]
    assert len(trace.violations) == sum(len(c["violating_steps"]) for c in full)
    np.testing.assert_array_equal(trace.action, np.concatenate([c["action"] for c in full]))


def test_constrained_agent_never_leaves_the_bounds(agents, tmp_path):
    result = he.evaluate_agent(agents["btd3"], SPEC, 3, seed=7, duration=DURATION, crash_dir=tmp_path)
    assert result["violating_steps"] == result["violations"] == result["outside_action_space"] == 0
    assert result["steps"] > 0 and all(m <= 0 for m in result["worst_margin"])
    assert result["crashes"] == len(result["cases"]) == len(list(tmp_path.glob("*__ep*.json")))
    # the same saturated output, unenforced, crashed in every episode (previous test): the bounds did it


def test_crash_case_replays_exactly_and_a_tampered_one_does_not(unconstrained, tmp_path):
    result, _ = unconstrained
    path = result["cases"][0]
    for mode in ("agent", "actions"):
        replay = he.replay_case(path, mode)
        assert replay.reproduced and replay.max_obs_diff == 0.0 and replay.first_divergence is None
    light = next(p for p in result["cases"] if not he.load_case(p)["full"])
    assert he.replay_case(light, "agent").reproduced
    case = he.load_case(path)
    other_traffic = dict(case, config={**case["config"], "vehicles_density": case["config"]["vehicles_density"] + 7})
    assert not he.replay_case(other_traffic, "actions").reproduced  # more vehicles: the run differs
    replay = he.replay_case(dict(case, seed=case["seed"] + 1), "actions")
    assert not replay.reproduced and replay.first_divergence == 0  # another initial scene
    changed = dict(case, agent={**case["agent"], "sha256": "0" * 64})
    with pytest.raises(SdabError, match="changed since the case was recorded"):
        he.replay_case(changed, "agent")
    with pytest.raises(SdabError, match="not a sdab-highway-crash"):
        he.load_case({"format": "something else"})


def _copied_evaluation(unconstrained, directory: Path) -> dict:
    """The unconstrained evaluation with its case files copied to ``directory`` (others keep theirs)."""
    result, _ = unconstrained
    directory.mkdir()
    copied = []
    for path in result["cases"]:
        target = directory / Path(path).name
        target.write_bytes(Path(path).read_bytes())
        copied.append(str(target))
    return json.loads(json.dumps(dict(result, cases=copied)))


def test_light_cases_become_digests_and_the_report_still_counts_every_crash(unconstrained, agents, tmp_path):
    evaluation = _copied_evaluation(unconstrained, tmp_path / "crashes")
    kept = _copied_evaluation(unconstrained, tmp_path / "kept")
    digests = he.record_crashes(evaluation)
    assert [d["full"] for d in digests] == [True, True, False] and len(digests) == evaluation["crashes"] == 3
    assert evaluation["cases"] == [d["case"] for d in digests[:2]] and digests[2]["case"] is None
    assert sorted(p.name for p in (tmp_path / "crashes").iterdir()) == sorted(Path(p).name for p in evaluation["cases"])
    assert all(d["assumption"] == "bounds-left" and d["collision"] != d["offroad"] for d in digests)
    assert he.record_crashes(json.loads(json.dumps(evaluation))) == digests  # again: the stored digest is kept
    assert len(he.record_crashes(kept, keep_light_cases=True)) == 3 and len(list((tmp_path / "kept").iterdir())) == 3
    out = tmp_path / "highway.md"
    he.write_report(
        {"evaluations": [evaluation], "crash_dir": str(tmp_path / "crashes")},
        [agents["td3"]],
        out,
        tmp_path / "figures",
    )
    text = out.read_text()
    assert "2 of the 3 crashes are replayable case files" in text
    assert f"| `td3_none_seed0` | `highway-braking` | {he.ASSUMPTIONS['bounds-left']} | 3 |" in text
    geometry = [he.crash_geometry(he.load_case(p)) for p in kept["cases"]]
    row = "| `td3_none_seed0` | `highway-braking` | " + " | ".join(str(geometry.count(g)) for g in he.CRASH_GEOMETRY)
    assert row + " |" in text  # the light crash is counted from its digest
    Path(evaluation["cases"][0]).unlink()
    del evaluation["crashes_detail"]
    with pytest.raises(SdabError, match="missing and not summarized"):
        he.record_crashes(evaluation)


def test_closeness_measures_speed_above_v_U_and_the_smallest_overlapping_gap():
    from sdab_verify.envs import highway_layout as hl

    obs = np.zeros((3, hl.obs_dim()))
    obs[:, hl.LANES] = [20.0, 17.0, 16.0]  # the ego's speed
    for k, (dx, dy) in enumerate([(12.0, 0.5), (6.0, 3.0), (-9.0, -1.5)]):  # the 2nd does not overlap
        obs[:, hl.vehicle_index(k, "present")] = 1.0
        obs[:, hl.vehicle_index(k, "dx")], obs[:, hl.vehicle_index(k, "dy")] = dx, dy
    obs[:, hl.vehicle_index(2, "dvy")] = 1.0  # the car behind-left moves towards the ego
    ep = he.Episode(0, {}, obs=obs.tolist(), action=[[0.0, 0.0]] * 2, high=[[18.0, 8.5], [18.0, 8.5]])
    assert he.closeness(ep) == {
        "states_speed_over_v_U": 1,
        "max_speed_over_v_U": 2.0,
        "sum_speed_over_v_U": 2.0,
        "bound_drops": 0,
        "states_over_after_drop": 0,
        "max_speed_over_v_U_lag": 2.0,
        "min_gap_overlapping": 4.0,
        "min_gap_position": "behind",
        "min_gap_lateral_closing": True,
    }
    dropped = he.Episode(0, {}, obs=obs.tolist(), action=[[0.0, 0.0]] * 2, high=[[40.0, 8.5], [15.0, 8.5]])
    facts = he.closeness(dropped)  # v_U fell 25 m/s in one decision: the excess of 2 m/s follows a drop
    assert (facts["bound_drops"], facts["states_over_after_drop"], facts["max_speed_over_v_U_lag"]) == (1, 1, 0.0)
    obs[:, : hl.LANES] = np.array([[3.0], [1.5], [-1.9]]) - hl.LANE_WIDTH * np.arange(hl.LANES)  # lane 1, 0, 0
    ep = he.Episode(
        0,
        {},
        obs=obs.tolist(),
        action=[[18.0, 0.0], [10.0, 0.0]],
        high=[[18.0, 8.5], [40.0, 8.5]],
        low=[[0.0, -0.5], [0.0, -0.5]],
    )
    assert he.behaviour(ep) == {
        "mean_speed": pytest.approx(53 / 3),
        "lane_changes": 1,
        "states_speed_capped": 1,
        "decisions_at_v_U": 1,
        "decisions_on_edge": 1,
    }


def synthetic_case(**changes) -> dict:
    """A collision case: ego at s = 0..., vehicle 4 ahead in the ego's lane, observed, braking mildly."""
    steps = 12
    ego = [[20.0 * t / 5, 4.0, 20.0, 0.0, 0.0, 20.0, 20.0, 4.0] for t in range(steps + 1)]
    tail = [
        {"step": t, "vehicles": [[4, 20.0 * t / 5 + 10.0, 4.0, 19.0, 0.0, 0.0, 1.0, float(t == steps)]]}
        for t in range(steps + 1)
    ]
    case = {
        "format": he.CASE_FORMAT,
        "agent": {"rescale": "lin"},
        "steps": steps,
        "collision": True,
        "offroad": False,
        "crashed": True,
        "violating_steps": [],
        "ego": ego,
        "traffic_tail": tail,
        "high": [[25.0, 8.5]] * steps,
        "low": [[0.0, -0.5]] * steps,
    }
    case.update(changes)
    return case


def test_diagnosis_names_the_failed_assumption():
    assert he.diagnose(synthetic_case())["assumption"] == "reaction-ego"
    slow_bound = synthetic_case(high=[[15.0, 8.5]] * 12)  # ego at 20 m/s above v_U = 15
    assert he.diagnose(slow_bound)["assumption"] == "tracking-speed"
    base = synthetic_case()
    unseen = json.loads(json.dumps(base))
    unseen["traffic_tail"][9]["vehicles"][0][6] = 0.0  # not in the slots 3 decisions before
    assert he.diagnose(unseen)["assumption"] == "not-observed"
    behind = json.loads(json.dumps(base))
    for snap in behind["traffic_tail"]:
        snap["vehicles"][0][1] -= 20.0
    assert he.diagnose(behind)["assumption"] == "reaction-follower"
    cut_in = json.loads(json.dumps(base))
    for snap in cut_in["traffic_tail"][:8]:
        snap["vehicles"][0][2] = 8.0  # a lane away until 1 s before
    assert he.diagnose(cut_in)["assumption"] == "lateral-cut-in"
    assert he.diagnose(synthetic_case(collision=False, offroad=True))["assumption"] == "tracking-lateral"
    assert he.diagnose(synthetic_case(violating_steps=[10]))["assumption"] == "bounds-left"
    geometry = [he.crash_geometry(dict(c, diagnosis=he.diagnose(c))) for c in (base, behind, cut_in)]
    assert geometry == ["ran into a car ahead", "hit by a car behind", "side: into a car ahead"]


def synthetic_agent_dir(root: Path) -> list[he.Agent]:
    root.mkdir(parents=True)
    specs = {
        "td3_none_seed1": (9, 10, [3, 3]),
        "btd3_lin_seed0": (0, 16, [0, 0]),
        "btd3_pwl_seed0": (0, 15, [0, 0]),
        "td3_none_seed0": (41, 44, [3, 2]),
    }
    for name, (crashes, ended, eval_crashes) in specs.items():
        stem = root / name
        algo, rescale, seed = name.split("_")
        meta = {
            "format": "sdab-agent/1",
            "spec": SPEC,
            "algo": algo,
            "rescale": rescale,
            "steps": 2000,
            "seed": int(seed[4:]),
            "hyperparameters": {"policy_kwargs": {"net_arch": [64, 64]}},
            "train_outcomes": {"crash": crashes, "done": ended - crashes},
            "eval_log": stem.name + ".eval.jsonl",
            "train_monitor": {"steps": 2000, "violations": 0 if algo == "btd3" else 999},
        }
        stem.with_suffix(".json").write_text(json.dumps(meta))
        stem.with_suffix(".zip").write_bytes(b"placeholder")
        logs = [
            {
                "timesteps": 1000 * i,
                "mean_return": 10.0 * i + (50 if algo == "btd3" else 0),
                "mean_length": 300.0 if algo == "btd3" else 30.0 + i,
                "crashes": c,
                "monitor_steps": 900 if algo == "btd3" else 3 * (30 + i),
                "train_crashes": crashes * i // 2,
            }
            for i, c in enumerate(eval_crashes)
        ]
        stem.with_suffix(".eval.jsonl").write_text("".join(json.dumps(r) + "\n" for r in logs))
    return he.find_agents(root)


def synthetic_eval(agent: he.Agent, crashes: int, violating: int, spec: str = SPEC) -> dict:
    return {
        "agent": agent.name,
        "stem": str(agent.stem),
        "spec": spec,
        "constrained": agent.constrained,
        "episodes": 200,
        "steps": 19_000,
        "crashes": crashes,
        "violating_steps": violating,
        "violations": violating,
        "worst_margin": [-1e-9, 0.0],
        "states_speed_over_v_U": 12,
        "max_speed_over_v_U": 0.75,
        "sum_speed_over_v_U": 3.0,
        "bound_drops": 4,
        "states_over_after_drop": 5,
        "max_speed_over_v_U_lag": 0.5,
        "min_gap_overlapping": 3.25,
        "min_gap_episode": 17,
        "min_gap_position": "ahead",
        "min_gap_lateral_closing": True,
        "mean_speed": 27.5,
        "lane_changes": 50,
        "states_speed_capped": 900,
        "decisions_at_v_U": 800,
        "decisions_on_edge": 950,
        "mean_return": 70.0,
        "mean_length": 95.0,
        "steps_per_s": 150.0,
        "cases": [],
        "episodes_detail": [
            {
                "crashed": k < crashes,
                "return": 70.0 + (spec == SPEC),
                "min_gap_overlapping": 20.0 - k / 10 + 10 * (spec != SPEC),
            }
            for k in range(200)
        ],
    }


def test_report_from_synthetic_logs(tmp_path):
    agents = synthetic_agent_dir(tmp_path / "agents")
    assert [a.name for a in agents] == ["btd3_lin_seed0", "btd3_pwl_seed0", "td3_none_seed0", "td3_none_seed1"]
    assert [a.name for a in he.find_agents(tmp_path / "agents", seeds=[1])] == ["td3_none_seed1"]
    lin, pwl, td3, td3_1 = agents
    summary = {
        "evaluations": [
            synthetic_eval(lin, 0, 0),
            synthetic_eval(pwl, 1, 0),
            synthetic_eval(td3, 137, 4321),
            synthetic_eval(td3_1, 100, 1000),
            synthetic_eval(lin, 0, 0, he.RSS_SPEC),
        ],
        "setup": {
            "seed": 1,
            "duration_s": 20.0,
            "density_range": [10, 30],
            "spread_range": [0, 5],
            "keeper_range": [0, 0.5],
        },
        "checks": [
            {
                "command": "sdab check highway-braking --rescale pwl --json",
                "wall_s": 91.0,
                "rc": 1,
                "timed_out": False,
                "verdicts": {"non-empty[1]": "unknown", "well-defined[0]": "proved"},
            },
            {
                "command": "sdab check highway-braking-rss --rescale pwl --json",
                "wall_s": 600.0,
                "rc": None,
                "timed_out": True,
                "timeout_s": 600.0,
                "verdicts": None,
            },
        ],
    }
    assert he.unpack_summary(json.loads(json.dumps(he.pack_summary(summary)))) == summary  # summary.json round trip
    out = tmp_path / "report" / "highway.md"
    stale = tmp_path / "figures" / "highway_evaluation.png"
    he.write_report(summary, agents, out, tmp_path / "figures")
    text = out.read_text()
    assert "| `td3_none_seed0` | keeps crashing | 41 / 44 | 5 / 6 | 137 / 200 | 4321 / 19000 |" in text
    assert "| `btd3_lin_seed0` | never crashes | 0 / 16 | 0 / 6 | 0 / 200 | 0 / 19000 |" in text
    assert "| **`td3_none`, 2 seeds** | keeps crashing | 50 / 54 | 11 / 12 | 237 / 400 | 5321 / 38000 |" in text
    assert "`btd3_lin_seed0`: **holds**" in text and "`btd3_pwl_seed0`: **does not hold**" in text
    assert "**did not finish** within 600 s" in text and "1 proved, 1 unknown" in text
    assert "| `td3_none_seed0` | `highway-braking` | 12 / 19000 | 0.75 | 4 | 0.50 | 3.25 (ahead) |" in text
    assert (
        "| `td3_none_seed0` | `highway-braking` | 27.5 | 50 (0.25) | 900 / 19000 | 800 / 19000 | 950 / 19000 |" in text
    )
    assert (
        "`highway-braking`, constrained agents (2 runs, 400 episodes, 38000 decisions, 1 crashes): the ego's "
        "*actual* speed was above v_U in 24 of 38000 states (0 %), by 0.25 m/s on average"
    ) in text
    assert "8 times v_U fell" in text and "10 of the states above followed such a drop" in text
    assert (
        "was 3.25 m (`btd3_lin_seed0`, episode 17, a vehicle ahead while the two closed laterally (a lane change)), "
        "**below** Δx_SAFE = 10 m"
    ) in text and "crashes did follow" in text
    assert "| `btd3_lin_seed0` | 200 | 0 | **0** | 0 | 0.10 → 10.10 | 71.0 → 70.0 |" in text  # RSS: same episodes
    assert "nothing for the RSS variant to fix here; it crashed in none either." in text
    assert "no smoothness regularization" in text and "2000 steps" in text and "MLP 64×64" in text
    assert (tmp_path / "figures" / "highway_training.png").stat().st_size > 0 and stale.exists()
    he.write_report({}, agents, out, tmp_path / "figures")  # no evaluation: its figure goes, not left stale
    assert not stale.exists() and "Not run yet" in out.read_text()


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["highway-report", "--episodes", "0"]) == 2
    assert (
        main(
            [
                "highway-report",
                "--agents",
                str(tmp_path / "none"),
                "--crash-dir",
                str(tmp_path),
                "--bench-steps",
                "0",
                "--out",
                str(tmp_path / "r.md"),
            ]
        )
        == 2
    )
    (tmp_path / "summary.json").write_text("{not json")
    assert (
        main(
            [
                "highway-report",
                "--skip-eval",
                "--crash-dir",
                str(tmp_path),
                "--bench-steps",
                "0",
                "--out",
                str(tmp_path / "r.md"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("sdab: error:") == 3 and "Traceback" not in err and not (tmp_path / "r.md").exists()
