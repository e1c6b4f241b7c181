"""``sdab highway-report``: the highway agents on randomized traffic, crash cases, ``reports/highway.md``.

Issue 5 §4-§5. Every trained agent under ``reports/agents/highway/<spec>/`` (the layout
:mod:`sdab_verify.train` writes: ``<algo>_<rescale>_seed<S>.{zip,json,eval.jsonl}``) is run
deterministically for N episodes (default 200) of *randomized* traffic:

* episode k has seed ``seed + k`` and a traffic configuration drawn from ``default_rng([seed, k])``:
  ``vehicles_density`` uniform in :data:`DENSITY_RANGE` vehicles/km/lane, ``speed_spread`` in
  :data:`SPREAD_RANGE` m/s (traffic target speeds 30 ± spread), ``lane_keeper_fraction`` in
  :data:`KEEPER_RANGE`, and a time limit of ``duration`` s (default 20 s = 100 decisions; shorter
  than training's 60 s, to fit the CPU budget);
* through :func:`sdab_verify.wrappers.make_env` with the agent's recorded rescaler and anchor
  fallback (unconstrained agents act on the raw env), the independent :class:`BoundsMonitor`
  directly around the env counting every executed action outside the spec's bounds;
* a crash is ``info["crashed"]`` (collision with a vehicle, or the body touching a road boundary).

Every crash is kept as a replayable case ``reports/highway_crashes/<agent>__<spec>__ep<k>.json``
(agent file and hash, seed, configuration, step count, every observation, normalized and executed
action, bounds and reward, the ego's road state each step and the whole traffic over the last
:data:`TRAFFIC_TAIL` steps), plus the crash episodes in a Rerun trace
``<agent>__<spec>.crashes.rrd`` (:class:`sdab_verify.traces.TraceWriter`, with the monitor's
violations). An unconstrained agent's crashes after its first :data:`FULL_CASES` keep only the
replay key, the executed actions and the diagnosis (they still replay). :func:`replay_case`
re-runs a case -- with the agent, or open loop with its recorded actions -- and says whether it
reproduces exactly. :func:`diagnose` names the assumption of the
safety argument that failed (heuristic rules over the recorded facts, stated in the case).

Constrained agents are also run through ``highway-braking-rss`` (the agent's ã rescaled into the
RSS bounds instead), for fewer episodes; their recorded spec hash then differs on purpose.

The results go to ``reports/highway_crashes/summary.json``; the report (Fig 6 qualitatively:
training curves from the eval logs, crash counts in training and evaluation, next to the paper's
claim) is rendered from that file and the agents' logs, so ``--skip-eval`` regenerates it alone.
Exit code 1 when a constrained agent crashed or left its bounds in the evaluation, else 0.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sdab_verify.atomic import write_text_atomic
from sdab_verify.cli import seed as cli_seed
from sdab_verify.errors import SdabError
from sdab_verify.reproduction.highway_agents import (
    AGENTS_DIR,
    CRASH_DIR,
    DENSITY_RANGE,
    DURATION_S,
    EVAL_SEED,
    FIGURES_DIR,
    KEEPER_RANGE,
    REPORT,
    RSS_SPEC,
    SPEC,
    SPREAD_RANGE,
    SUMMARY_FORMAT,
    find_agents,
)
from sdab_verify.reproduction.highway_cases import evaluate_agent, load_case, replay_case
from sdab_verify.reproduction.highway_diagnose import case_digest
from sdab_verify.reproduction.highway_report import write_report


# --------------------------------------------------------------------------------------------
# The whole campaign
# --------------------------------------------------------------------------------------------
def run_campaign(
    agent_dir: str | Path,
    episodes: int,
    rss_episodes: int,
    *,
    seed: int = EVAL_SEED,
    duration: float = DURATION_S,
    crash_dir: str | Path = CRASH_DIR,
    seeds: Iterable[int] | None = None,
    log: Any = print,
) -> list[dict[str, Any]]:
    """Every agent under its training spec; the constrained ones also through the RSS spec.

    :param agent_dir: folder of the agents (``reports/agents/highway/highway-braking``).
    :param episodes: episodes per agent under its training spec.
    :param rss_episodes: episodes per constrained agent under ``highway-braking-rss`` (0: skip).
    :param seeds: the agents' training seeds to evaluate (None: all found).
    :param log: progress printer.
    """
    import torch

    torch.set_num_threads(1)  # small MLPs; deterministic replays; 2 shared cores
    agents = find_agents(agent_dir, seeds)
    if not agents:
        raise SdabError(
            f"no trained agents (STEM.json + STEM.zip) in {agent_dir}"
            + (f" with training seed in {sorted(seeds)}" if seeds is not None else "")
        )
    results = []
    for agent in agents:
        runs = [(agent.meta["spec"], episodes)] + (
            [(RSS_SPEC, rss_episodes)] if agent.constrained and rss_episodes else []
        )
        for spec_name, n in runs:
            result = evaluate_agent(agent, spec_name, n, seed=seed, duration=duration, crash_dir=crash_dir)
            log(
                f"{agent.name} / {spec_name}: {result['episodes']} episodes, {result['crashes']} crashes, "
                f"{result['violating_steps']} violating steps, {result['steps_per_s']:.0f} steps/s"
            )
            results.append(result)
    return results


def run_checks(specs: Iterable[str], timeout_s: float, rescale: str = "pwl") -> list[dict[str, Any]]:
    """``sdab check SPEC --rescale pwl --json`` in a subprocess per spec, with a time limit; the outcome
    (verdicts, or the error / time-out) recorded as it is."""
    from sdab_verify import check

    # which checker gave the verdicts (it is still evolving): every module of the check package
    digest = hashlib.sha256()
    for module in sorted(Path(check.__file__).parent.glob("*.py")):
        digest.update(module.name.encode() + b"\0" + module.read_bytes())
    checker = digest.hexdigest()
    results = []
    for spec in specs:
        cmd = [sys.executable, "-m", "sdab_verify.cli", "check", spec, "--rescale", rescale, "--json"]
        start = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            record = {"rc": proc.returncode, "timed_out": False, "stdout": proc.stdout, "stderr": proc.stderr}
        except subprocess.TimeoutExpired as err:
            record = {"rc": None, "timed_out": True, "stdout": _text(err.stdout), "stderr": _text(err.stderr)}
        record.update(
            {
                "spec": spec,
                "rescale": rescale,
                "timeout_s": timeout_s,
                "checker_sha256": checker,
                "wall_s": time.perf_counter() - start,
                "command": f"sdab check {spec} --rescale {rescale} --json",
            }
        )
        results.append(parse_check(record))
    return results


def _text(x: Any) -> str:
    return x.decode(errors="replace") if isinstance(x, bytes) else (x or "")


def parse_check(record: dict[str, Any]) -> dict[str, Any]:
    """Add ``verdicts`` ({obligation: status}) from the checker's JSON, when it printed one."""
    record = dict(record)
    record["verdicts"] = None
    try:
        data = json.loads(record.get("stdout") or "")
    except json.JSONDecodeError:
        data = None
    if isinstance(data, dict):
        record["verdicts"] = {o["name"]: o["verdict"] for o in data.get("obligations", [])}
        record["reasons"] = {o["name"]: o["reason"] for o in data.get("obligations", []) if o.get("reason")}
    record["stderr_tail"] = (record.get("stderr") or "").strip().splitlines()[-3:]
    record.pop("stdout", None)
    record.pop("stderr", None)
    return record


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def highway_report(
    agent_dir: str | Path = AGENTS_DIR / SPEC,
    *,
    episodes: int = 200,
    rss_episodes: int = 50,
    seed: int = EVAL_SEED,
    duration: float = DURATION_S,
    crash_dir: str | Path = CRASH_DIR,
    out: str | Path = REPORT,
    figures_dir: str | Path = FIGURES_DIR,
    skip_eval: bool = False,
    run_check_s: float = 0.0,
    bench_steps: int = 1000,
    seeds: Iterable[int] | None = None,
    keep_light_cases: bool = False,
    log: Any = print,
) -> dict[str, Any]:
    """Evaluate (unless ``skip_eval``), replay one crash, optionally run the checker and the env
    benchmark, store ``summary.json`` and write the report. Returns the summary.

    :param agent_dir: the agents' folder.
    :param episodes: evaluation episodes per agent (training spec).
    :param rss_episodes: episodes per constrained agent under the RSS spec (0: skip).
    :param skip_eval: reuse the stored evaluation (``crash_dir/summary.json``).
    :param run_check_s: > 0: run ``sdab check`` on both specs with this time limit each.
    :param bench_steps: > 0: run ``bench_highway_env(bench_steps)`` for the report.
    :param seeds: the agents' training seeds (None: all found); stored, and reused with ``skip_eval``.
    :param keep_light_cases: keep the case file of every crash. By default a *light* case (an
        unconstrained agent's crash after its first few, see ``full_cases`` of :func:`evaluate_agent`) is
        reduced to its digest in the summary and its file removed: it is regenerable, since the
        episodes are deterministic in their seed and configuration.
    """
    crash_dir = Path(crash_dir)
    summary_path = crash_dir / "summary.json"
    summary = _stored_summary(summary_path)
    if not skip_eval:
        summary["evaluations"] = run_campaign(
            agent_dir, episodes, rss_episodes, seed=seed, duration=duration, crash_dir=crash_dir, seeds=seeds, log=log
        )
        summary["setup"] = {
            "seed": seed,
            "duration_s": duration,
            "density_range": list(DENSITY_RANGE),
            "spread_range": list(SPREAD_RANGE),
            "keeper_range": list(KEEPER_RANGE),
            "episodes": episodes,
            "rss_episodes": rss_episodes,
            "training_seeds": None if seeds is None else sorted(seeds),
        }
        summary["replay"] = _replay_one(summary["evaluations"], log)
    for evaluation in summary.get("evaluations", []):
        record_crashes(evaluation, keep_light_cases)
    summary["crash_dir"] = str(crash_dir)
    if run_check_s > 0:
        summary["checks"] = run_checks([SPEC, RSS_SPEC], run_check_s)
    if bench_steps > 0:
        summary["bench"] = _bench(bench_steps)
    summary["format"] = SUMMARY_FORMAT
    summary["generated"] = time.strftime("%Y-%m-%d %H:%M:%S")
    crash_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(summary_path, json.dumps(pack_summary(summary), sort_keys=True, allow_nan=False) + "\n")
    chosen = summary.get("setup", {}).get("training_seeds") if skip_eval else seeds
    write_report(summary, find_agents(agent_dir, chosen), out, figures_dir)
    return summary


def record_crashes(evaluation: dict[str, Any], keep_light_cases: bool = False) -> list[dict[str, Any]]:
    """Store a digest of every crash in ``evaluation["crashes_detail"]``; drop light case files.

    Digests already stored are kept (their files may be gone); a case file that exists is (re)read.
    Full cases (every constrained crash, an unconstrained agent's first few) always keep their file.

    :param evaluation: one entry of the summary's ``evaluations`` (changed in place).
    :param keep_light_cases: keep light case files too.
    :return: the digests.
    """
    stored = {d["case"]: d for d in evaluation.get("crashes_detail", []) if d.get("case")}
    digests = [d for d in evaluation.get("crashes_detail", []) if not d.get("case")]
    for path in evaluation.get("cases", []):
        if Path(path).exists():
            digests.append(case_digest(load_case(path), path))
        elif path in stored:
            digests.append(stored[path])
        else:
            raise SdabError(f"{path}: crash case missing and not summarized; re-run the evaluation")
    for d in digests:
        if d["case"] and not d["full"] and not keep_light_cases:
            Path(d["case"]).unlink()
            d["case"] = None
    digests.sort(key=lambda d: d["episode"])
    evaluation["crashes_detail"] = digests
    evaluation["cases"] = [d["case"] for d in digests if d["case"]]
    return digests


#: the largest stored evaluation summary read back (the committed one is ~0.6 MB)
MAX_SUMMARY_BYTES = 256 * 1024 * 1024


def _stored_summary(path: Path) -> dict[str, Any]:
    """The stored evaluation, read back: a bounded read of a regular file (a FIFO there hung)."""
    from sdab_verify.inputs import read_small_text

    if not os.path.lexists(path):
        return {}
    text = read_small_text(path, "a stored highway evaluation summary", MAX_SUMMARY_BYTES)
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as err:
        raise SdabError(f"{path}: not valid JSON ({str(err)[:200]}); delete it and re-run the evaluation") from None
    if not isinstance(data, dict) or data.get("format") != SUMMARY_FORMAT:
        raise SdabError(f"{path}: not a {SUMMARY_FORMAT} summary")
    try:
        return unpack_summary(data)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise SdabError(f"{path}: a malformed {SUMMARY_FORMAT} summary ({type(err).__name__}: {err})") from None


def pack_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary with each run's per-episode rows stored as columns + rows (a tenth of the size)."""
    out = dict(summary)
    out["evaluations"] = [_pack_rows(e) for e in summary.get("evaluations", [])]
    return out


def unpack_summary(data: dict[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`pack_summary`."""
    out = dict(data)
    out["evaluations"] = [_unpack_rows(e) for e in data.get("evaluations", [])]
    return out


def _pack_rows(evaluation: dict) -> dict:
    rows = evaluation.get("episodes_detail", [])
    columns = list(rows[0]) if rows else []
    return {**evaluation, "episodes_detail": {"columns": columns, "rows": [[r[c] for c in columns] for r in rows]}}


def _unpack_rows(evaluation: dict) -> dict:
    packed = evaluation.get("episodes_detail")
    if not isinstance(packed, dict):
        return evaluation
    return {**evaluation, "episodes_detail": [dict(zip(packed["columns"], row)) for row in packed["rows"]]}


def _replay_one(evaluations: list[dict], log: Any) -> dict | None:
    """Replay the first constrained crash (else the first crash) both ways; None without crashes."""
    ordered = [e for e in evaluations if e["constrained"]] + [e for e in evaluations if not e["constrained"]]
    path = next((p for e in ordered for p in e["cases"]), None)
    if path is None:
        return None
    result = {"case": path, "agent": vars(replay_case(path, "agent")), "actions": vars(replay_case(path, "actions"))}
    log(f"replayed {path}: agent {result['agent']['reproduced']}, actions {result['actions']['reproduced']}")
    return result


def _bench(steps: int) -> dict:
    import os

    from sdab_verify.envs.highway import bench_highway_env

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    result = bench_highway_env(steps=steps)
    result["load"] = None if load is None else round(load, 2)
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--agents", default=str(AGENTS_DIR / SPEC), help="folder of the trained highway agents")
    parser.add_argument("--episodes", type=int, default=200, help="evaluation episodes per agent")
    parser.add_argument(
        "--rss-episodes",
        type=int,
        default=50,
        help="episodes per constrained agent through highway-braking-rss (0: skip)",
    )
    parser.add_argument("--seed", type=cli_seed, default=EVAL_SEED, help="episode k uses seed SEED + k")
    parser.add_argument("--duration", type=float, default=DURATION_S, help="evaluation episode length [s]")
    parser.add_argument("--crash-dir", default=str(CRASH_DIR), help="crash cases, trace and summary.json")
    parser.add_argument("--out", default=str(REPORT), help="the report (markdown)")
    parser.add_argument("--figures", default=str(FIGURES_DIR), help="folder of the report's figures")
    parser.add_argument("--skip-eval", action="store_true", help="reuse the stored evaluation (summary.json)")
    parser.add_argument(
        "--run-check",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="also run `sdab check` on both highway specs, SECONDS each (0: keep stored results)",
    )
    parser.add_argument("--bench-steps", type=int, default=1000, help="bench_highway_env steps per row (0: skip)")
    parser.add_argument(
        "--seeds", default=None, metavar="S,S,...", help="only the agents trained with these seeds (default: all found)"
    )
    parser.add_argument(
        "--keep-light-cases",
        action="store_true",
        help="keep a case file for every crash (default: an unconstrained agent's crashes after "
        "its first few are kept as digests in summary.json, their files removed)",
    )


#: the longest ``--run-check`` time limit (a day): beyond it a timer overflows
MAX_CHECK_S = 86_400.0


def run_cli(args: argparse.Namespace) -> int:
    from sdab_verify.cli import is_seed
    from sdab_verify.reproduction.report import require_agents_folder

    most = 1_000_000  # episodes per agent: more is a typo, not an evaluation that ends
    if not (1 <= args.episodes <= most and 0 <= args.rss_episodes <= most and 0 < args.duration < math.inf):
        raise SdabError(
            f"--episodes must be in [1, {most}], --rss-episodes in [0, {most}] and --duration a finite number > 0"
        )
    if not 0 <= args.run_check <= MAX_CHECK_S or not 0 <= args.bench_steps <= 10**7 or args.duration > MAX_CHECK_S:
        raise SdabError(
            f"--run-check and --duration must be at most {MAX_CHECK_S:g} seconds, --bench-steps in [0, 10**7]"
        )
    require_agents_folder(args.agents)
    try:
        seeds = None if args.seeds is None else [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        raise SdabError(f"--seeds {args.seeds!r}: give integers separated by commas, e.g. 0,1") from None
    if seeds is not None and not all(is_seed(s) for s in seeds):
        raise SdabError(f"--seeds {args.seeds!r}: every seed must be an integer in [0, 2**32 - 1]")
    summary = highway_report(
        args.agents,
        episodes=args.episodes,
        rss_episodes=args.rss_episodes,
        seed=args.seed,
        duration=args.duration,
        crash_dir=args.crash_dir,
        out=args.out,
        figures_dir=args.figures,
        skip_eval=args.skip_eval,
        run_check_s=args.run_check,
        bench_steps=args.bench_steps,
        seeds=seeds,
        keep_light_cases=args.keep_light_cases,
    )
    print(f"wrote {args.out}")
    constrained_crashes = sum(
        e["crashes"] + e["violating_steps"] for e in summary.get("evaluations", []) if e["constrained"]
    )
    return 1 if constrained_crashes else 0
