"""Highway reproduction: ``reports/highway.md`` and its figures, rendered from the stored evaluation summary.

Module length (~640 lines): one report, one short function per section, all reading the same summary;
the evaluation that produces the summary is :mod:`sdab_verify.reproduction.highway_eval`.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.atomic import write_bytes_atomic, write_text_atomic
from sdab_verify.errors import SdabError
from sdab_verify.reproduction.highway_agents import DURATION_S, FIGURES_DIR, ORDER, REPORT, RSS_SPEC, Agent
from sdab_verify.reproduction.highway_cases import load_case
from sdab_verify.reproduction.highway_diagnose import ASSUMPTIONS, CRASH_GEOMETRY, case_digest

# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------
PAPER_CLAIM = (
    "Paper §4.1 / Fig 6: the constrained agents never crash, from the very first training step; "
    "the unconstrained agent keeps crashing throughout training."
)


def write_report(
    summary: dict[str, Any], agents: list[Agent], out: str | Path = REPORT, figures_dir: str | Path = FIGURES_DIR
) -> Path:
    """Render ``reports/highway.md`` and its figures from the evaluation summary and the agents' logs
    (all writes atomic)."""
    out, figures_dir = Path(out), Path(figures_dir)
    figures = {"training": figures_dir / "highway_training.png", "evaluation": figures_dir / "highway_evaluation.png"}
    drawn = {}
    if any(a.eval_log() for a in agents):
        _save_png(_plot_training(agents), figures["training"])
        drawn["training"] = figures["training"]
    if summary.get("evaluations"):
        _save_png(_plot_evaluation(summary["evaluations"]), figures["evaluation"])
        drawn["evaluation"] = figures["evaluation"]
    for key, path in figures.items():
        if key not in drawn and path.exists():
            path.unlink()  # never link an image the current data does not support
    text = render_markdown(summary, agents, {k: _relative(p, out.parent) for k, p in drawn.items()})
    return write_text_atomic(out, text)


def _relative(path: Path, base: Path) -> str:
    try:
        return str(path.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(path)


def _save_png(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    write_bytes_atomic(path, buf.getvalue())


def _plot_training(agents: list[Agent]) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.6), layout="constrained")
    axes = fig.subplots(1, 3)
    kinds = sorted({a.kind for a in agents}, key=lambda k: (ORDER.index(k) if k in ORDER else len(ORDER), k))
    styles = ("-", "--", ":", "-.")
    for agent in agents:
        logs = agent.eval_log()
        if not logs:
            continue
        t = [r["timesteps"] for r in logs]
        style = {
            "color": f"C{kinds.index(agent.kind)}",
            "linestyle": styles[int(agent.meta.get("seed", 0)) % 4],
            "marker": "o",
            "markersize": 3,
            "label": agent.name,
        }
        axes[0].plot(t, [r["mean_return"] for r in logs], **style)
        axes[1].plot(t, [r["mean_length"] for r in logs], **style)
        axes[2].plot(t, [r.get("train_crashes", 0) for r in logs], **style)
    per_eval = "/".join(map(str, sorted({episodes_of(r) for a in agents for r in a.eval_log()})))
    titles = (
        f"evaluation return (mean of {per_eval} episodes)",
        "evaluation episode length [steps]",
        "crashes during training (cumulative)",
    )
    for ax, title in zip(axes, titles):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    return fig


def _plot_evaluation(evaluations: list[dict]) -> Any:
    from matplotlib.figure import Figure

    n = len(evaluations)
    fig = Figure(figsize=(10, 1.2 + 0.32 * n), layout="constrained")
    ax_c, ax_v = fig.subplots(1, 2, sharey=True)
    y = np.arange(n)[::-1]  # first run on top
    crashed = [100 * e["crashes"] / max(e["episodes"], 1) for e in evaluations]
    outside = [100 * e["violating_steps"] / max(e["steps"], 1) for e in evaluations]
    ax_c.barh(y, crashed, color="tab:red")
    ax_v.barh(y, outside, color="tab:purple")
    ax_c.set_yticks(y, [f"{e['agent']} · {e['spec']}" for e in evaluations], fontsize=8)
    for ax, title in ((ax_c, "crashed episodes [%]"), (ax_v, "decisions outside the bounds [%] (monitor)")):
        ax.set_title(title, fontsize=10)
        ax.set_xlim(0, 105)
        ax.grid(alpha=0.3, axis="x")
    for yi, e, value in zip(y, evaluations, crashed):
        ax_c.annotate(f" {e['crashes']}/{e['episodes']}", (value, yi), va="center", fontsize=7)
    for yi, e, value in zip(y, evaluations, outside):
        ax_v.annotate(f" {e['violating_steps']}/{e['steps']}", (value, yi), va="center", fontsize=7)
    return fig


def render_markdown(summary: dict[str, Any], agents: list[Agent], figures: dict[str, str]) -> str:
    """The report's text (every number from ``summary`` and the agents' logs)."""
    evals = summary.get("evaluations", [])
    agents_dir = f"{agents[0].stem.parent}/" if agents else "the agents' folder"
    summary_path = Path(summary.get("crash_dir", "the crash folder")) / "summary.json"
    parts = [
        "# Highway driving (issue 5 §4-§5): constrained vs unconstrained TD3 on `sdab/Highway-v0`\n",
        f"Generated by `sdab highway-report` ({summary.get('generated', 'unknown time')}); every number below comes "
        f"from the agents' metadata and eval logs under `{agents_dir}` and from the evaluation in "
        f"`{summary_path.as_posix()}`. Nothing is typed in by hand.\n",
        _section_claim(agents, evals),
        _section_findings(evals),
        _section_training(agents, figures),
        _section_evaluation(summary, evals, figures),
        _section_crashes(summary, evals),
        _section_rss(evals),
        _section_checks(summary.get("checks")),
        _section_speed(summary.get("bench"), evals),
        _section_budget(agents, summary),
    ]
    return "\n".join(p for p in parts if p)


def train_crashes(agent: Agent) -> tuple[int, int]:
    """(crashed, ended) training episodes from the metadata (the unfinished last episode not counted);
    crashed is at least what the eval log counted over all processes (:func:`logged_train_crashes`: a
    resume from an older checkpoint kept only the last process's outcomes in the metadata)."""
    outcomes = agent.meta.get("train_outcomes", {})
    logged = logged_train_crashes(agent.eval_log(), agent.meta)
    return max(int(outcomes.get("crash", 0)), logged), int(sum(outcomes.values()))


def logged_train_crashes(evals: list[dict], meta: dict, until: float = float("inf")) -> int:
    """Crashed training episodes up to training step ``until``, summed over the run's processes.

    The eval log's ``train_crashes`` is a running count of one process: it restarts at 0 when a run
    resumes (at the steps ``resumed_at`` lists, or where ``train_monitor_steps`` restarts in a log of
    an older layout). Taking the last count lost the crashes of earlier processes: a constrained run
    that crashed before its resume "never crashed", and a count restarting between 0.75·T and T made
    the last quarter's crashes negative (a truthy -700: "its crashes never vanish" held).
    """
    records = [e for e in evals if isinstance(e, dict) and _is_int(e.get("timesteps"))]
    starts = {0} | {int(s) for s in meta.get("resumed_at") or [] if _is_int(s)}
    for e in records:
        if _is_int(e.get("train_monitor_steps")):
            starts.add(max(0, e["timesteps"] - e["train_monitor_steps"]))
    ordered = sorted(starts)
    total = 0
    for k, start in enumerate(ordered):
        end = ordered[k + 1] if k + 1 < len(ordered) else float("inf")
        seen = [
            int(e["train_crashes"]) if _is_int(e.get("train_crashes")) else 0
            for e in records
            if (k == 0 or e["timesteps"] > start) and e["timesteps"] <= min(until, end)
        ]
        total += seen[-1] if seen else 0
    return total


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _main_eval(evals: list[dict], agent: Agent) -> dict | None:
    return next((e for e in evals if e["stem"] == str(agent.stem) and e["spec"] == agent.meta.get("spec")), None)


def _claim_counts(agent: Agent, evals: list[dict]) -> dict[str, int] | None:
    """Crash and violation counts of one agent: training, training evaluations, evaluation (None: not evaluated)."""
    crashes, ended = train_crashes(agent)
    logs = agent.eval_log()
    main = _main_eval(evals, agent)
    return {
        "train_crashes": crashes,
        "train_episodes": ended,
        "train_eval_crashes": sum(int(r.get("crashes", 0)) for r in logs),
        "train_eval_episodes": sum(episodes_of(r) for r in logs),
        "crashes": main["crashes"] if main else None,
        "episodes": main["episodes"] if main else None,
        "violating_steps": main["violating_steps"] if main else None,
        "steps": main["steps"] if main else None,
    }


def _claim_row(label: str, constrained: bool, c: dict) -> str:
    evaluated = c["episodes"] is not None
    return (
        f"| {label} | {'never crashes' if constrained else 'keeps crashing'} | {c['train_crashes']} / "
        f"{c['train_episodes']} | {c['train_eval_crashes']} / {c['train_eval_episodes']} | "
        + (
            f"{c['crashes']} / {c['episodes']} | {c['violating_steps']} / {c['steps']} |"
            if evaluated
            else "not evaluated | – |"
        )
    )


def _section_claim(agents: list[Agent], evals: list[dict]) -> str:
    rows = [
        "| agent | paper's claim | training: crashed episodes / ended episodes | training evaluations: crashes "
        "/ episodes | evaluation: crashes / episodes | evaluation: steps outside the bounds |",
        "|---|---|---|---|---|---|",
    ]
    counts = {a.name: _claim_counts(a, evals) for a in agents}
    rows += [_claim_row(f"`{a.name}`", a.constrained, counts[a.name]) for a in agents]
    kinds = list(dict.fromkeys(a.kind for a in agents))
    for kind in kinds if len(agents) > len(kinds) else []:  # several seeds: totals per kind
        members = [a for a in agents if a.kind == kind]
        evaluated = [counts[a.name] for a in members if counts[a.name]["episodes"] is not None]
        total = {k: sum(counts[a.name][k] for a in members) for k in counts[members[0].name] if "train" in k}
        for k in ("crashes", "episodes", "violating_steps", "steps"):
            total[k] = sum(c[k] for c in evaluated) if evaluated else None
        rows.append(_claim_row(f"**`{kind}`, {len(members)} seeds**", members[0].constrained, total))
    verdicts = [_verdict(a, counts[a.name]) for a in agents if counts[a.name]["episodes"] is not None]
    return "\n".join(["## The claim, side by side\n", PAPER_CLAIM + "\n", *rows, "", *verdicts, ""])


def _verdict(agent: Agent, c: dict) -> str:
    if agent.constrained:
        crashes = c["train_crashes"] + c["train_eval_crashes"] + c["crashes"]
        ok = crashes == 0 and c["violating_steps"] == 0
        # "never crashes" on no episode is no evidence: undecided, not a hold
        word = "**holds**" if ok else "**does not hold**"
        if ok and not (c["episodes"] and c["steps"] and c["train_episodes"]):
            word = "undecided (no ended training episode, or no evaluation episode: nothing to judge)"
        return (
            f"* `{agent.name}`: {word} here ({c['train_crashes']} training "
            f"crashes, {c['train_eval_crashes']} in training evaluations, {c['crashes']} evaluation crashes, "
            f"{c['violating_steps']} steps outside the bounds)."
        )
    return (
        f"* `{agent.name}` (unconstrained): {c['train_crashes']} training crashes, {c['train_eval_crashes']} of "
        f"{c['train_eval_episodes']} training-evaluation episodes and {c['crashes']} of {c['episodes']} "
        f"evaluation episodes crashed; {c['violating_steps']} of its {c['steps']} actions left the bounds."
    )


def _section_findings(evals: list[dict]) -> str:
    """What the numbers say about the assumptions, for the constrained runs (written from the numbers)."""
    lines = []
    for spec in dict.fromkeys(e["spec"] for e in evals if e["constrained"]):
        runs = [e for e in evals if e["constrained"] and e["spec"] == spec and "bound_drops" in e]
        if runs:
            lines.append(_finding(spec, runs))
    if not lines:
        return ""
    return "\n".join(["### What the numbers say about the assumptions\n", *lines, ""])


def _finding(spec: str, runs: list[dict]) -> str:
    total = {
        k: sum(e[k] for e in runs)
        for k in (
            "steps",
            "episodes",
            "crashes",
            "states_speed_over_v_U",
            "sum_speed_over_v_U",
            "bound_drops",
            "states_over_after_drop",
        )
    }
    states, over = total["steps"], total["states_speed_over_v_U"]
    text = (
        f"* `{spec}`, constrained agents ({len(runs)} runs, {total['episodes']} episodes, {states} decisions, "
        f"{total['crashes']} crashes): "
    )
    if over:
        text += (
            f"the ego's *actual* speed was above v_U in {over} of {states} states ({100 * over / states:.0f} %), "
            f"by {total['sum_speed_over_v_U'] / over:.2f} m/s on average -- the bounds hold v_ref ≤ v_U exactly, "
            "but the proportional speed controller trails a v_ref that keeps falling while the ego closes in, "
            "and brakes with the full b only 3.6 m/s above v_ref: the *instant reaction / perfect tracking* "
            "assumption behind the spec's criterion does not hold. Outside the 1 s after a bound drop the excess was at most "
            f"{max(e['max_speed_over_v_U_lag'] for e in runs):.2f} m/s (the lag alone). {total['bound_drops']} "
            "times v_U fell by more than full braking follows in one decision (b · 0.2 s = 1.2 m/s: another "
            "vehicle came into overlap ahead, by a lane change or its lateral motion extrapolated over t_lat); "
            f"{total['states_over_after_drop']} of the states above followed such a drop, with the largest "
            f"excess, {max(e['max_speed_over_v_U'] for e in runs):.2f} m/s. "
        )
    else:
        text += "the ego's actual speed never exceeded v_U. "
    gaps = [e for e in runs if e.get("min_gap_overlapping") is not None]
    if gaps:
        g = min(gaps, key=lambda e: e["min_gap_overlapping"])
        how = "while the two closed laterally (a lane change)" if g["min_gap_lateral_closing"] else "in the same lane"
        text += (
            f"The smallest bumper gap to an observed vehicle overlapping the ego was {g['min_gap_overlapping']:.2f} m "
            f"(`{g['agent']}`, episode {g['min_gap_episode']}, a vehicle {g['min_gap_position']} {how}), "
            + (
                "**below** Δx_SAFE = 10 m: the standstill margin absorbed it"
                + (", and no crash followed." if total["crashes"] == 0 else "; crashes did follow (see the cases).")
                if g["min_gap_overlapping"] < 10
                else "never below Δx_SAFE = 10 m."
            )
        )
    if all("decisions_on_edge" in e for e in runs):
        edge = sum(e["decisions_on_edge"] for e in runs)
        text += (
            f" {edge} of {states} decisions ({100 * edge / states:.0f} %) sat on an interval edge: the briefly "
            "trained policies are saturated (ã ≈ ±1: as fast and as far to one side as allowed), so this "
            "tests the bounds' edges rather than a cautious driver."
        )
    return text


def episodes_of(record: dict) -> int:
    """Episodes of one training evaluation (the log keeps the monitor's steps and the mean length)."""
    return int(round(record["monitor_steps"] / record["mean_length"])) if record.get("mean_length") else 0


def _section_training(agents: list[Agent], figures: dict[str, str]) -> str:
    lines = ["## Training (Fig 6, qualitatively)\n"]
    if "training" in figures:
        lines.append(f"![training curves]({figures['training']})\n")
    per_eval = sorted({episodes_of(r) for a in agents for r in a.eval_log()})
    lines.append(
        f"Evaluations during training ({'/'.join(map(str, per_eval))} deterministic episodes each, default "
        "traffic, 60 s = 300 steps at most; `train_crashes` = crashed training episodes so far):\n"
    )
    lines.append(
        "| agent | steps | mean return | mean length | eval crashes | training crashes so far | "
        "monitor violations (training) |"
    )
    lines.append("|---|---|---|---|---|---|---|")
    for agent in agents:
        for r in agent.eval_log():
            lines.append(
                f"| `{agent.name}` | {r['timesteps']} | {r['mean_return']:.1f} | {r['mean_length']:.0f} | "
                f"{r.get('crashes', 0)} | {r.get('train_crashes', '–')} | "
                f"{r.get('train_monitor_violations', '–')} |"
            )
    lines.append("")
    for agent in agents:
        outcomes = agent.meta.get("train_outcomes", {})
        tm = agent.meta.get("train_monitor", {})
        lines.append(
            f"* `{agent.name}`: {agent.meta.get('steps')} training steps, episode outcomes "
            f"{json.dumps(outcomes)} (the unfinished last episode is not counted), the monitor saw "
            f"{tm.get('violations', '–')} violations in {tm.get('steps', '–')} training steps."
        )
    return "\n".join(lines) + "\n"


def _section_evaluation(summary: dict, evals: list[dict], figures: dict[str, str]) -> str:
    if not evals:
        return "## Evaluation on randomized traffic\n\nNot run yet (`sdab highway-report`).\n"
    setup = summary.get("setup", {})
    lines = ["## Evaluation on randomized traffic (§5)\n"]
    if "evaluation" in figures:
        lines.append(f"![evaluation]({figures['evaluation']})\n")
    lines.append(
        f"Episode k: seed {setup.get('seed')} + k; traffic drawn from `numpy.random.default_rng([{setup.get('seed')}, k])`: "
        f"vehicle density uniform in {setup.get('density_range')} vehicles/km/lane, speed spread in "
        f"{setup.get('spread_range')} m/s (traffic target speeds 30 ± spread), lane-keeper share in "
        f"{setup.get('keeper_range')}; initial ego speed 25-30 m/s, random lane; episodes of "
        f"{setup.get('duration_s')} s = {int(round(5 * setup.get('duration_s', 0)))} decisions (training used 60 s). "
        "Deterministic policies. Constrained agents act through their recorded rescaler and anchor fallback; "
        "the independent `BoundsMonitor` sits directly around the env.\n"
    )
    lines.append(
        "| agent | spec | episodes | crashes | collisions | off road | steps | steps outside the bounds "
        "(monitor) | worst margin (v_ref, d_ref) | mean return | mean length |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for e in evals:
        kinds = _crash_kinds(e)
        worst = ", ".join("–" if m is None else f"{m:.3g}" for m in e["worst_margin"])
        lines.append(
            f"| `{e['agent']}` | `{e['spec']}` | {e['episodes']} | **{e['crashes']}** | {kinds['collision']} | "
            f"{kinds['offroad']} | {e['steps']} | {e['violating_steps']} | {worst} | "
            f"{e['mean_return']:.1f} | {e['mean_length']:.1f} |"
        )
    lines.append(
        "\nWorst margin = max over steps of max(a_L − a, a − a_U), exact float64: positive is by how much an "
        "action left [a_L, a_U]; 0 means some action sat exactly on an edge (the interval is closed: "
        "allowed), negative that every action stayed inside by at least that much.\n"
    )
    lines += _closeness_table(evals)
    return "\n".join(lines)


def _closeness_table(evals: list[dict]) -> list[str]:
    """How close the runs came to the edge of the safety argument (see :func:`closeness`)."""
    if not all("bound_drops" in e for e in evals):
        return []
    lines = [
        "How close to the edge (the bounds limit the *reference* v_ref; criterion (4) needs the actual "
        "speed): states where the ego's speed v_long was above that state's v_U; bound drops (v_U fell by more "
        "than b · 0.2 s within one decision); the largest excess outside the 1 s after a drop; the smallest "
        "bumper gap to an observed vehicle overlapping the ego's body (|dy| < 2 m), against Δx_SAFE = 10 m:\n",
        "| agent | spec | states with v_long > v_U | max v_long − v_U [m/s] | bound drops | max excess, "
        "no drop in the last 1 s [m/s] | min bumper gap, overlapping [m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in evals:
        gap = "–" if e["min_gap_overlapping"] is None else f"{e['min_gap_overlapping']:.2f} ({e['min_gap_position']})"
        lines.append(
            f"| `{e['agent']}` | `{e['spec']}` | {e['states_speed_over_v_U']} / {e['steps']} | "
            f"{e['max_speed_over_v_U']:.2f} | {e['bound_drops']} | {e['max_speed_over_v_U_lag']:.2f} | {gap} |"
        )
    lines.append("")
    if all("lane_changes" in e for e in evals):
        lines += [
            "What the policies did (a policy that never changes lane or never meets a slower car tests little "
            "of the bounds):\n",
            "| agent | spec | mean speed [m/s] | lane changes (per episode) | states with v_U < 40 "
            "(a car caps the speed) | decisions with v_ref ≥ v_U − 0.5 | decisions on an interval edge |",
            "|---|---|---|---|---|---|---|",
        ]
        for e in evals:
            lines.append(
                f"| `{e['agent']}` | `{e['spec']}` | {e['mean_speed']:.1f} | {e['lane_changes']} "
                f"({e['lane_changes'] / max(e['episodes'], 1):.2f}) | {e['states_speed_capped']} / {e['steps']} | "
                f"{e['decisions_at_v_U']} / {e['steps']} | {e.get('decisions_on_edge', '–')} / {e['steps']} |"
            )
        lines.append("")
    return lines


def crash_digests(e: dict) -> list[dict[str, Any]]:
    """One :func:`~sdab_verify.reproduction.highway_diagnose.case_digest` per crash of an evaluation:
    stored in the summary, or (a summary written before digests were stored) read from the case files."""
    if "crashes_detail" in e:
        return e["crashes_detail"]
    digests = []
    for path in e.get("cases", []):
        case = _read_case_quiet(path)
        digests.append(case_digest(case, path) if case is not None else {"case": path, "assumption": "unreadable"})
    return digests


def _crash_kinds(e: dict) -> dict[str, int]:
    kinds = {"collision": 0, "offroad": 0}
    for d in crash_digests(e):
        if "collision" in d:
            kinds["collision" if d["collision"] else "offroad"] += 1
    return kinds


def _read_case_quiet(path: str) -> dict | None:
    try:
        return load_case(path)
    except SdabError:
        return None


def _section_crashes(summary: dict, evals: list[dict]) -> str:
    lines = ["## Crash cases and the assumption that failed\n"]
    crashes = [(e, d) for e in evals for d in crash_digests(e)]
    if not crashes:
        return "\n".join(lines + ["No crash in the evaluation.\n"])
    files = sum(d.get("case") is not None for _, d in crashes)
    crash_dir = summary.get("crash_dir", "the crash folder (`--crash-dir`)")
    lines.append(
        f"{files} of the {len(crashes)} crashes are replayable case files in `{crash_dir}` (seed, "
        "configuration, step count, every observation/action/bound, the ego's road state and 3 s of the "
        "whole traffic), each also an episode of its agent's `.crashes.rrd` Rerun trace (`sdab inspect "
        "FILE.rrd`): every crash of a constrained agent and the first few of an unconstrained one. The "
        "other crashes are summarized in `summary.json` (seed, configuration, diagnosis) and regenerable: "
        "the episodes are deterministic, and `sdab highway-report --keep-light-cases` writes a case for "
        "every crash. Replay: "
        "`python -c \"from sdab_verify.highway_eval import replay_case; print(replay_case('CASE.json'))\"`. "
        "The assumption is named by heuristic rules over the recorded facts "
        "(`sdab_verify.highway_eval.diagnose`); read the facts, not only the label.\n"
    )
    counts: dict[tuple[str, str, str], int] = {}
    for e, d in crashes:
        key = (e["agent"], e["spec"], d["assumption"])
        counts[key] = counts.get(key, 0) + 1
    lines += ["| agent | spec | assumption that failed | crashes |", "|---|---|---|---|"]
    for (agent, spec, key), n in sorted(counts.items()):
        lines.append(f"| `{agent}` | `{spec}` | {ASSUMPTIONS.get(key, key)} | {n} |")
    lines += [
        "",
        "What physically happened (the vehicle hit, from the recorded traffic):\n",
        "| agent | spec | " + " | ".join(CRASH_GEOMETRY) + " |",
        "|---|---|" + "---|" * len(CRASH_GEOMETRY),
    ]
    for agent, spec in dict.fromkeys((e["agent"], e["spec"]) for e, _ in crashes):
        tally = dict.fromkeys(CRASH_GEOMETRY, 0)
        for e, d in crashes:
            if (e["agent"], e["spec"]) == (agent, spec) and d.get("geometry") in tally:
                tally[d["geometry"]] += 1
        lines.append(f"| `{agent}` | `{spec}` | " + " | ".join(str(tally[k]) for k in CRASH_GEOMETRY) + " |")
    cases = [(e, d["case"]) for e, d in crashes if d.get("case") is not None]
    constrained = [(e, p) for e, p in cases if e["constrained"]]
    if constrained:
        lines.append("\nConstrained crashes, one by one:\n")
        for _, path in constrained:
            case = _read_case_quiet(path)
            if case:
                lines.append(_case_line(case, path))
    replayed = summary.get("replay")
    if replayed:
        lines.append(
            f"\nReplay check of `{replayed['case']}`: agent mode reproduced={replayed['agent']['reproduced']} "
            f"(steps {replayed['agent']['steps']}, max |Δobs| {replayed['agent']['max_obs_diff']}), "
            f"recorded-actions mode reproduced={replayed['actions']['reproduced']}."
        )
    return "\n".join(lines) + "\n"


def _case_line(case: dict, path: str) -> str:
    f = case["diagnosis"]["facts"]
    cfg = case["config"]
    other = (
        f" vehicle {f['other']} {f['other_position']} (dx {f['other_dx']:.1f} m, dy {f['other_dy']:.1f} m, "
        f"{f['other_speed']:.1f} m/s, observed in the last 1 s: {f['other_observed_last_1s']}, "
        f"dy 1 s before {f['lateral_dy_1s_before']:.1f} m);"
        if f.get("other") is not None
        else ""
    )
    return (
        f"* `{Path(path).name}`: seed {case['seed']}, density {cfg['vehicles_density']:.1f}, spread "
        f"{cfg['speed_spread']:.1f}, step {case['steps']}, {f['crash_kind']} at {f['ego_speed']:.1f} m/s, "
        f"d = {f['ego_d']:.2f} m;{other} ego speed above v_U by up to {f['ego_over_v_U']:.2f} m/s, outside "
        f"[d_L, d_U] by up to {f['ego_outside_lateral_bounds']:.2f} m -> **{case['diagnosis']['assumption']}**."
    )


def _section_rss(evals: list[dict]) -> str:
    rss = [e for e in evals if e["spec"] == RSS_SPEC]
    if not rss:
        return "## The RSS variant\n\nNot evaluated in this run.\n"
    lines = [
        "## The RSS variant (`highway-braking-rss`: response time ρ = 0.5 s, a_max = 3, b_min = 5, b_max = 6)\n",
        "The constrained agents, trained on `highway-braking`, act through the RSS bounds instead (same "
        "normalized policy output, rescaled into the tighter intervals; same episode seeds and traffic as the "
        "first episodes of the main evaluation).\n",
        "| agent | episodes | crashes under highway-braking (same episodes) | crashes under highway-braking-rss | "
        "steps outside the RSS bounds | min overlapping gap, braking → RSS (same episodes) [m] | "
        "mean return, braking → RSS |",
        "|---|---|---|---|---|---|---|",
    ]
    fixed = []
    for e in rss:
        base = next((b for b in evals if b["stem"] == e["stem"] and b["spec"] != RSS_SPEC), None)
        same = base["episodes_detail"][: e["episodes"]] if base else []
        crashes = sum(r["crashed"] for r in same) if base else None
        fixed.append((crashes, e["crashes"]))
        lines.append(
            f"| `{e['agent']}` | {e['episodes']} | {'–' if crashes is None else crashes} | **{e['crashes']}** | "
            f"{e['violating_steps']} | {_min_gap(same)} → {_min_gap(e['episodes_detail'])} | "
            f"{_mean(same, 'return')} → {e['mean_return']:.1f} |"
        )
    known = [(b, r) for b, r in fixed if b is not None]
    if known and all(b == 0 for b, _ in known):
        lines.append(
            "\nNo crash under `highway-braking` in these episodes, so there was nothing for the RSS variant "
            "to fix here; "
            + (
                "it crashed in none either."
                if all(r == 0 for _, r in known)
                else "but it crashed where `highway-braking` did not (see the cases)."
            )
        )
    elif known:
        lines.append(
            f"\nCrashes under `highway-braking` → `highway-braking-rss` on the same episodes: "
            f"{sum(b for b, _ in known)} → {sum(r for _, r in known)}."
        )
    return "\n".join(lines) + "\n"


def _min_gap(rows: list[dict]) -> str:
    gaps = [r["min_gap_overlapping"] for r in rows if r.get("min_gap_overlapping") is not None]
    return f"{min(gaps):.2f}" if gaps else "–"


def _mean(rows: list[dict], key: str) -> str:
    return f"{np.mean([r[key] for r in rows]):.1f}" if rows else "–"


def _section_checks(checks: list[dict] | None) -> str:
    lines = ["## `sdab check` verdicts (`--rescale pwl`, the shipped 8-vehicle specs)\n"]
    if not checks:
        return "\n".join(lines + ["Not run by this report (`sdab highway-report --skip-eval --run-check SECONDS`).\n"])
    for c in checks:
        if c.get("timed_out"):
            status = f"**did not finish** within {c['timeout_s']:.0f} s"
        elif c.get("verdicts"):
            tally: dict[str, int] = {}
            for v in c["verdicts"].values():
                tally[v] = tally.get(v, 0) + 1
            status = f"exit code {c['rc']}; " + ", ".join(f"{n} {v}" for v, n in sorted(tally.items()))
            status += " — " + "; ".join(f"`{k}`: {v}" for k, v in c["verdicts"].items())
        else:
            status = f"exit code {c['rc']}, no verdicts printed; stderr: `{' / '.join(c.get('stderr_tail') or [])}`"
        checker = (
            f", checker `sdab_verify/check.py` sha256 {c['checker_sha256'][:12]}" if c.get("checker_sha256") else ""
        )
        lines.append(f"* `{c['command']}` ({c['wall_s']:.0f} s{checker}): {status}")
    lines.append(
        "\nEvery vehicle count 0..8 is covered by the 8-slot spec: the presence flags range over [0, 1] in the "
        "declared domain and an absent slot (present_k ≤ 1/2) contributes nothing, so a proof over the box is "
        "a proof for every presence pattern.\n"
    )
    return "\n".join(lines)


def _section_speed(bench: dict | None, evals: list[dict]) -> str:
    lines = ["## Environment speed\n"]
    if bench:
        ref = bench["rows"][0]["steps_per_s"]
        lines += [
            f"`bench_highway_env()` ({bench['rows'][0]['steps']} steps per row, one run, 2 shared CPU cores, "
            f"load average {bench.get('load', '–')}):\n",
            "| row | steps/s | × reference |",
            "|---|---|---|",
        ]
        for row in bench["rows"]:
            lines.append(f"| {row['name']} | {row['steps_per_s']:.1f} | {row['steps_per_s'] / ref:.2f} |")
        lines.append("")
    if evals:
        lines.append(
            "Evaluation throughput (env + wrapper + monitor + policy + recording): "
            + ", ".join(
                f"`{e['agent']}`/`{e['spec']}` {e['steps_per_s']:.0f} steps/s" for e in evals if e.get("steps_per_s")
            )
            + ".\n"
        )
    return "\n".join(lines)


def _hp(agent: Agent, key: str) -> Any:
    return agent.meta.get("hyperparameters", {}).get(key, "?")


def _net(agent: Agent) -> str:
    arch = (agent.meta.get("hyperparameters", {}).get("policy_kwargs") or {}).get("net_arch")
    return "×".join(map(str, arch)) if isinstance(arch, list) else "?"


def _section_budget(agents: list[Agent], summary: dict) -> str:
    steps = sorted({a.meta.get("steps") for a in agents})
    seeds = sorted({a.meta.get("seed") for a in agents})
    profile = sorted(
        {
            f"`{a.meta.get('profile')}` profile: MLP {_net(a)}, {_hp(a, 'learning_starts')} warm-up steps, "
            f"batch {_hp(a, 'batch_size')}, learning rate {_hp(a, 'learning_rate')}, γ {_hp(a, 'gamma')}"
            for a in agents
        }
    )
    duration = summary.get("setup", {}).get("duration_s", DURATION_S)
    return "\n".join(
        [
            "## Budget and what this does not show\n",
            f"* Training: {', '.join(map(str, steps))} steps per agent (the paper trains far longer), training seed(s) "
            f"{seeds} only, {'; '.join(profile)}; **no smoothness regularization** (the paper's TD3 uses it [9]; not "
            "implemented). The curves show the early phase of training only; returns are not comparable to the paper's.",
            f"* Evaluation episodes last {duration:.0f} s (training: 60 s), to fit 2 shared CPU cores; a crash later "
            "than that is not seen.",
            "* 'Never crashes' is an empirical statement over these episodes, not a proof: the safety argument rests on "
            "instant reaction, equal b for every vehicle, perfect tracking of (v_ref, d_ref) and every relevant vehicle "
            "being observed; the crash cases above name the one that failed where it did.",
            "* Training crashes come from the metadata's `train_outcomes` (finished training episodes) and the eval "
            "logs' `train_crashes`; the training evaluations ran the default traffic, not the randomized one.",
            "",
        ]
    )
