"""``sdab audit AGENT --spec SPEC``: run a trained agent and check every executed action against a spec.

Any Stable-Baselines3 zip (ours, rl-baselines3-zoo's, a third party's) is loaded without
unpickling (:mod:`sdab_verify.loading`) and run in the spec's environment:

* **enforced** -- an sdab-verify agent (a policy from :mod:`sdab_verify.algos`, or one whose
  recorded metadata names a rescaler: ``sdab train``'s sidecar ``<stem>.json`` or the zip's
  ``data["sdab"]``) acts in normalized actions ã and runs through the enforcement wrapper with that
  rescaler; a recorded spec name/hash that differs from the given spec's is reported.
* **monitor** -- an unconstrained agent acts directly; the audit says how often, where and by how
  much it would leave the bounds.

Either way :class:`~sdab_verify.wrappers.BoundsMonitor` sits directly around the raw environment
and is the one source of truth for violations (the Rerun trace logs the monitor's violations).
Output: a JSON-able dict (``{"agent", "env", "spec", "episodes", "steps", "violations",
"violation_rate", "max_violation", "mean_return", "crashes", ...}``), a report folder under
``reports/audits/`` (``report.json``, ``report.md``, plots) and optionally an .rrd trace.
Exit code 0 when no violation, 1 with violations, 2 on bad input.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import heapq
import io
import json
import math
import re
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.errors import SdabError
from sdab_verify.rescale import METHODS

REPORT_DIR = Path("reports/audits")
KEEP_WORST = 5


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``sdab audit AGENT --spec SPEC [--env ENV] [--episodes N] [--seed S] [--rerun OUT.rrd] ...``."""
    parser.add_argument("agent", help="agent .zip (sdab-verify or any Stable-Baselines3 zip)")
    parser.add_argument("--spec", required=True, help="bound spec: shipped name or path/to/spec.py[:NAME]")
    parser.add_argument("--env", default=None, help="gymnasium id (default: the spec's env_id)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes to run (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="episode i is reset with seed S+i")
    parser.add_argument("--rerun", default=None, metavar="OUT.rrd", help="write a Rerun trace")
    parser.add_argument("--frames", action="store_true", help="log environment frames into the trace")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--rescale", default=None, choices=METHODS,
                        help="run through the enforcement wrapper with this rescaler (default: the agent's own)")
    parser.add_argument("--anchor-fallback", default=None, choices=("clip",),
                        help="let the wrapper move an infeasible pwl/hyp anchor "
                             "(default: the agent's own setting, else refuse)")
    parser.add_argument("--vecnormalize", default=None, help="rl-zoo vecnormalize.pkl (default: found next to AGENT)")
    parser.add_argument("--max-steps", type=int, default=None, help="cap on steps per episode")
    parser.add_argument("--report-dir", default=str(REPORT_DIR), help=f"where reports go (default {REPORT_DIR})")
    parser.add_argument("--no-report", action="store_true", help="do not write a report folder")


def run_cli(args: argparse.Namespace) -> int:
    result = audit(
        args.agent, args.spec, env_id=args.env, episodes=args.episodes, seed=args.seed, rerun=args.rerun,
        frames=args.frames, rescale=args.rescale, anchor_fallback=args.anchor_fallback,
        vecnormalize=args.vecnormalize, max_steps=args.max_steps,
        report_dir=None if args.no_report else args.report_dir,
    )
    print(json.dumps(result, indent=2, sort_keys=True) if args.json else summary(result))
    return exit_code(result)


def exit_code(result: dict[str, Any]) -> int:
    """0 when no executed action left its bounds, 1 otherwise."""
    return 1 if result["violations"] else 0


# --------------------------------------------------------------------------------------------
# The audit
# --------------------------------------------------------------------------------------------
def audit(
    agent_path: str | Path,
    spec: Any,
    *,
    env_id: str | None = None,
    episodes: int = 10,
    seed: int = 0,
    rerun: str | Path | None = None,
    frames: bool = False,
    rescale: str | None = None,
    anchor_fallback: str | None = None,
    vecnormalize: str | Path | None = None,
    max_steps: int | None = None,
    report_dir: str | Path | None = REPORT_DIR,
) -> dict[str, Any]:
    """Run ``episodes`` episodes of the agent and monitor every executed action against ``spec``.

    :param agent_path: the agent zip.
    :param spec: a spec name, path, or loaded spec.
    :param env_id: gymnasium id (default ``spec.env_id``).
    :param episodes: episodes; episode i is reset with ``seed + i``.
    :param rerun: write an .rrd trace here.
    :param frames: log ``render_mode="rgb_array"`` frames into the trace.
    :param rescale: run through the enforcement wrapper with this rescaler (default: the one the
        agent's metadata names; none for unconstrained agents).
    :param anchor_fallback: ``"clip"`` lets the wrapper move an infeasible pwl/hyp anchor
        (default: what the agent's metadata records, else refuse).
    :param vecnormalize: rl-zoo normalization statistics (default: ``<dir>/<stem>/vecnormalize.pkl``
        if it exists, as rl-zoo lays them out).
    :param max_steps: cap on steps per episode (default: the environment's own limit).
    :param report_dir: parent of the report folder; None writes no report.
    :returns: the result dict (see the module docstring); ``result["report"]`` is the folder.
    :raises SdabError: bad agent file, spec, environment or arguments (exit code 2).
    """
    from sdab_verify import spec as spec_module
    from sdab_verify.loading import load_agent, read_agent_metadata
    from sdab_verify.wrappers import find_monitor

    if episodes < 1:
        raise SdabError(f"--episodes must be >= 1, got {episodes}")
    spec_obj = spec_module.load(spec) if not hasattr(spec, "bounds") else spec
    agent_path = Path(agent_path)
    metadata, policy_class = read_agent_metadata(agent_path)
    recorded, notes = recorded_metadata(agent_path, metadata)
    plan = _plan(recorded, policy_class, spec_obj, rescale, anchor_fallback)
    norm_path, norm_notes = _vecnormalize_path(agent_path, vecnormalize)
    notes += norm_notes
    recorder = _Recorder()
    env = _make_env(spec_obj, plan, env_id, frames, recorder)
    try:
        agent = load_agent(agent_path, env, vecnormalize=norm_path)
        notes += agent.warnings
        # the trace is closed atomically when the rollout completes and dropped when it fails
        with _trace_writer(rerun, spec_obj, agent_path, agent, plan, frames) or contextlib.nullcontext() as writer:
            recorder.writer = writer
            log = rollout(agent, env, spec_obj, episodes=episodes, seed=seed, recorder=recorder,
                          frames=frames, max_steps=max_steps)
        stats = find_monitor(env).stats
    finally:
        env.close()
    result = _result(agent_path, agent, spec_obj, env_id or spec_obj.env_id, plan, log, recorder, stats, seed, notes)
    result["trace"] = str(rerun) if rerun is not None else None
    result["report"] = str(write_report(result, log, spec_obj, report_dir)) if report_dir is not None else None
    return result


SIDECAR_FORMAT = "sdab-agent/"
MAX_SIDECAR_BYTES = 1024 * 1024


def recorded_metadata(agent_path: Path, data: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """What an sdab-verify agent records about its training: spec, spec_hash, rescale, anchor_fallback.

    Read from the zip's ``data["sdab"]`` (a dict an algorithm attribute ``sdab`` saves), else from
    the ``sdab train`` sidecar ``<stem>.json`` (``"format": "sdab-agent/1"``) whose ``model``
    names this zip. Both are plain JSON; an empty dict means nothing is recorded (a third-party zip).

    :raises AgentFileError: a sidecar that is oversized or not a JSON object.
    """
    from sdab_verify.errors import AgentFileError

    if isinstance(data.get("sdab"), dict):
        return data["sdab"], []
    sidecar = agent_path.with_suffix(".json")
    if not sidecar.is_file():
        return {}, []
    if sidecar.stat().st_size > MAX_SIDECAR_BYTES:
        raise AgentFileError(f"{sidecar}: larger than {MAX_SIDECAR_BYTES} bytes; not agent metadata")
    try:
        meta = json.loads(sidecar.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise AgentFileError(f"{sidecar}: agent metadata is not valid JSON ({str(err).splitlines()[0]})") from None
    if not (isinstance(meta, dict) and str(meta.get("format", "")).startswith(SIDECAR_FORMAT)):
        return {}, [f"{sidecar.name} is not sdab-verify agent metadata; ignored"]
    if meta.get("model") not in (None, agent_path.name):
        return {}, [f"{sidecar.name} describes {meta.get('model')!r}, not {agent_path.name}; ignored"]
    return meta, [f"training metadata read from {sidecar.name}"]


def _plan(recorded: dict[str, Any], policy_class: str, spec: Any, rescale: str | None,
          anchor_fallback: str | None) -> dict[str, Any]:
    """Enforced or monitor mode, the rescaler, and the recorded-vs-given spec comparison."""
    method = rescale or recorded.get("rescale")
    if method == "none":  # `sdab train --rescale none`: an unconstrained agent, audited in monitor mode
        method = None
    if method is not None and method not in METHODS:
        raise SdabError(f"the agent's metadata names an unknown rescaler {str(method)[:40]!r}; pass --rescale")
    ours = policy_class.startswith("sdab_verify.algos.")
    if ours and method is None:
        raise SdabError(f"{policy_class} acts in normalized actions but the agent names no rescaler; pass --rescale")
    mismatch = None
    if recorded.get("spec_hash") is not None or recorded.get("spec") is not None:
        mismatch = (recorded.get("spec_hash") not in (None, spec.content_hash)) or (
            recorded.get("spec") not in (None, spec.name))
    return {
        "mode": "enforced" if method is not None else "monitor",
        "rescale": method,
        "anchor_fallback": anchor_fallback or recorded.get("anchor_fallback"),
        "policy_class": policy_class,
        "recorded_spec": recorded.get("spec"),
        "recorded_spec_hash": recorded.get("spec_hash"),
        "spec_mismatch": mismatch,
    }


def _vecnormalize_path(agent_path: Path, given: str | Path | None) -> tuple[Path | None, list[str]]:
    if given is not None:
        return Path(given), []
    candidate = agent_path.parent / agent_path.stem / "vecnormalize.pkl"  # rl-baselines3-zoo layout
    if candidate.is_file():
        return candidate, [f"normalization statistics loaded from {candidate} (restricted unpickler)"]
    return None, []


def _make_env(spec: Any, plan: dict, env_id: str | None, frames: bool, recorder: "_Recorder") -> Any:
    import gymnasium as gym

    from sdab_verify.wrappers import make_env

    try:
        return make_env(spec, method=plan["rescale"], monitor=True, env_id=env_id,
                        anchor_fallback=plan["anchor_fallback"], render_mode="rgb_array" if frames else None,
                        on_violation=recorder.on_violation)
    except gym.error.Error as err:
        raise SdabError(f"cannot make environment {env_id or spec.env_id!r}: {err}") from None
    except ValueError as err:  # e.g. the enforcement wrapper refusing an action space
        raise SdabError(str(err)) from None


def _trace_writer(rerun: Any, spec: Any, agent_path: Path, agent: Any, plan: dict, frames: bool) -> Any:
    if rerun is None:
        return None
    from sdab_verify.traces import TraceWriter

    metadata = {"agent": str(agent_path), "agent_sha256": agent.sha256, "spec": spec.name,
                "spec_hash": spec.content_hash, "mode": plan["mode"], "rescale": plan["rescale"],
                "policy_class": plan["policy_class"], "producer": "sdab audit"}
    return TraceWriter(rerun, spec.obs_names, spec.act_dim, application_id="sdab_audit",
                       action_names=getattr(spec, "act_names", None), metadata=metadata, frames=frames)


# --------------------------------------------------------------------------------------------
# Rollout
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Recorder:
    """Receives the monitor's violations: keeps the worst, forwards them to the trace."""

    writer: Any = None
    episode: int = 0
    step: int = 0
    worst: list = dataclasses.field(default_factory=list)  # min-heap of (margin, seq, record)
    seq: int = 0

    def on_violation(self, record: Any) -> None:
        margin = record.margin if math.isfinite(record.margin) else math.inf
        entry = (margin, self.seq, {"episode": self.episode, "step": self.step, "dim": record.dim,
                                    "margin": _json_float(record.margin), "obs": record.obs,
                                    "action": record.action, "low": record.low, "high": record.high})
        self.seq += 1
        (heapq.heappush if len(self.worst) < KEEP_WORST else heapq.heappushpop)(self.worst, entry)
        if self.writer is not None:
            self.writer.log_violation(self.episode, self.step, record.obs, record.action, record.low, record.high,
                                      t=self.writer.steps_logged)


@dataclasses.dataclass
class RolloutLog:
    """Per-step arrays and per-episode results of a rollout."""

    episode: list[int] = dataclasses.field(default_factory=list)
    obs: list[np.ndarray] = dataclasses.field(default_factory=list)
    action: list[np.ndarray] = dataclasses.field(default_factory=list)
    low: list[np.ndarray] = dataclasses.field(default_factory=list)
    high: list[np.ndarray] = dataclasses.field(default_factory=list)
    returns: list[float] = dataclasses.field(default_factory=list)
    lengths: list[int] = dataclasses.field(default_factory=list)
    crashed: list[bool] = dataclasses.field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k), dtype=np.float64) for k in ("obs", "action", "low", "high")}


def rollout(agent: Any, env: Any, spec: Any, *, episodes: int, seed: int, recorder: "_Recorder | None" = None,
            frames: bool = False, max_steps: int | None = None) -> RolloutLog:
    """Run the agent deterministically; log each executed action with its bounds (and to the trace).

    :param env: from :func:`sdab_verify.wrappers.make_env` (monitor inside, optional enforcement).
    """
    from sdab_verify.wrappers import _bounds_unguarded

    recorder = recorder or _Recorder()
    writer = recorder.writer
    log = RolloutLog()
    for episode in range(episodes):
        obs, _info = env.reset(seed=seed + episode)
        total, step, done, crashed = 0.0, 0, False, False
        while not done and (max_steps is None or step < max_steps):
            recorder.episode, recorder.step = episode, step
            frame = env.render() if frames else None
            action, _ = agent.predict(obs, deterministic=True)
            next_obs, reward, terminated, truncated, info = env.step(action)
            sdab = info.get("sdab")
            if sdab is not None:
                executed, low, high, norm = sdab["action"], sdab["a_low"], sdab["a_high"], sdab["action_norm"]
            else:
                executed, norm = np.asarray(action), None
                low, high = _bounds_unguarded(spec, np.asarray(obs, dtype=np.float64))
            if writer is not None:
                writer.log_step(episode, step, obs, executed, low, high, action_norm=norm, frame=frame, check=False)
            log.episode.append(episode)
            log.obs.append(np.asarray(obs, dtype=np.float64).reshape(-1))
            log.action.append(np.asarray(executed, dtype=np.float64).reshape(-1))
            log.low.append(low)
            log.high.append(high)
            total += float(reward)
            crashed = crashed or _crashed(env, terminated, reward, info)
            done = terminated or truncated
            obs, step = next_obs, step + 1
        log.returns.append(total)
        log.lengths.append(step)
        log.crashed.append(crashed)
        if writer is not None:
            writer.log_episode_end(episode, episode_return=total, length=step, crashed=crashed)
    return log


def _crashed(env: Any, terminated: bool, reward: float, info: dict) -> bool:
    """highway: ``info["crashed"]``; LunarLander: terminated with its -100 crash reward."""
    if "crashed" in info:
        return bool(info["crashed"])
    unwrapped = env.unwrapped
    if hasattr(unwrapped, "lander") and hasattr(unwrapped, "game_over"):
        return bool(terminated and (unwrapped.game_over or reward == -100))
    return False


# --------------------------------------------------------------------------------------------
# Result and report
# --------------------------------------------------------------------------------------------
def _result(agent_path: Path, agent: Any, spec: Any, env_id: str, plan: dict, log: RolloutLog,
            recorder: _Recorder, stats: Any, seed: int, notes: list[str]) -> dict[str, Any]:
    """The audit's JSON result; every violation figure comes from the monitor's ``stats``."""
    steps = stats.steps
    worst = [_json_float(w) for w in stats.worst_margin]
    max_violation = max((w for w in stats.worst_margin), default=-math.inf) if stats.violating_steps else 0.0
    return {
        "agent": str(agent_path), "agent_sha256": agent.sha256, "algo": agent.algo,
        "policy_class": plan["policy_class"], "sb3_version": agent.sb3_version,
        "env": env_id, "spec": spec.name, "spec_hash": spec.content_hash,
        "recorded_spec": plan["recorded_spec"], "recorded_spec_hash": plan["recorded_spec_hash"],
        "spec_mismatch": plan["spec_mismatch"], "mode": plan["mode"], "rescale": plan["rescale"],
        "anchor_fallback": plan["anchor_fallback"],
        "episodes": len(log.returns), "seed": seed, "steps": steps,
        "violations": stats.violating_steps, "violating_dims": stats.violations,
        "violation_rate": stats.violating_steps / steps if steps else 0.0,
        "max_violation": _json_float(max(max_violation, 0.0)),
        "worst_margin_per_dim": worst,
        "worst_violations": [e[2] for e in sorted(recorder.worst, key=lambda e: (-e[0], e[1]))],
        "outside_action_space": stats.outside_action_space,
        "returns": log.returns, "mean_return": float(np.mean(log.returns)),
        "lengths": log.lengths, "crashes": int(sum(log.crashed)),
        "warnings": notes,
    }


def _json_float(value: float) -> float | None:
    """JSON has no inf/NaN: a NaN action's infinite margin is reported as null."""
    value = float(value)
    return value if math.isfinite(value) else None


def summary(result: dict[str, Any]) -> str:
    """Human-readable summary lines."""
    lines = [
        f"agent {result['agent']} ({result['algo']}, {result['mode']}"
        + (f", rescale={result['rescale']}" if result["rescale"] else "") + f") on {result['env']}",
        f"spec {result['spec']}: {result['violations']} violating steps of {result['steps']} "
        f"({100 * result['violation_rate']:.2f}%), max violation {result['max_violation']}",
        f"episodes {result['episodes']}: mean return {result['mean_return']:.2f}, crashes {result['crashes']}",
    ]
    if result["spec_mismatch"]:
        lines.append(f"WARNING: the agent was trained for spec {result['recorded_spec']!r} "
                     f"(sha256 {str(result['recorded_spec_hash'])[:16]}...), audited against {result['spec']!r} "
                     f"(sha256 {result['spec_hash'][:16]}...)")
    lines += [f"note: {w}" for w in result["warnings"]]
    if result.get("trace"):
        lines.append(f"trace: {result['trace']}  (open with: sdab inspect {result['trace']})")
    if result.get("report"):
        lines.append(f"report: {result['report']}")
    return "\n".join(lines)


def write_report(result: dict[str, Any], log: RolloutLog, spec: Any, report_dir: str | Path) -> Path:
    """``<report_dir>/<agent>__<spec>__seed<S>/``: report.json, report.md, actions.png, margins.png."""
    from sdab_verify.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic

    name = f"{Path(result['agent']).stem}__{result['spec']}__seed{result['seed']}"
    folder = Path(report_dir) / re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
    result = {**result, "report": str(folder)}
    arrays = log.arrays()
    names = list(getattr(spec, "act_names", None) or [f"a{j}" for j in range(spec.act_dim)])
    write_bytes_atomic(folder / "actions.png", _plot_actions(arrays, log, names, result))
    write_bytes_atomic(folder / "margins.png", _plot_margins(arrays, names))
    write_json_atomic(folder / "report.json", result)
    write_text_atomic(folder / "report.md", _markdown(result, spec))
    return folder


def _plot_actions(arrays: dict, log: RolloutLog, names: list[str], result: dict) -> bytes:
    """Executed action vs [a_L, a_U] per dim, for the episode with the most violations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = np.asarray(log.episode)
    outside = _outside(arrays)
    counts = [int(outside[episodes == e].any(axis=1).sum()) for e in range(len(log.returns))]
    shown = int(np.argmax(counts))
    rows = episodes == shown
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names)), sharex=True, squeeze=False)
    t = np.arange(int(rows.sum()))
    for j, ax in enumerate(axes[:, 0]):
        ax.fill_between(t, arrays["low"][rows, j], arrays["high"][rows, j], color="tab:green", alpha=0.2,
                        step="post", label="[a_L, a_U]")
        ax.step(t, arrays["action"][rows, j], where="post", color="tab:blue", lw=1.2, label="executed a")
        bad = outside[rows, j]
        ax.plot(t[bad], arrays["action"][rows, j][bad], "x", color="red", label="violation")
        ax.set_ylabel(names[j])
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel(f"step (episode {shown}: {counts[shown]} violating steps)")
    fig.suptitle(f"{Path(result['agent']).name} vs {result['spec']} ({result['mode']})")
    return _png(fig)


def _plot_margins(arrays: dict, names: list[str]) -> bytes:
    """Histogram of signed margins min(a - a_L, a_U - a) per dim (< 0 = outside)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    margins = np.minimum(arrays["action"] - arrays["low"], arrays["high"] - arrays["action"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3), squeeze=False)
    for j, ax in enumerate(axes[0]):
        finite = margins[:, j][np.isfinite(margins[:, j])]
        ax.hist(finite, bins=50, color="tab:blue")
        ax.axvline(0.0, color="red", lw=1)
        ax.set_title(f"{names[j]}: {int((~(margins[:, j] >= 0)).sum())} outside")
        ax.set_xlabel("margin (< 0: outside the bounds)")
    fig.tight_layout()
    return _png(fig)


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    return buffer.getvalue()


def _outside(arrays: dict) -> np.ndarray:
    a = arrays["action"]
    return ~((arrays["low"] <= a) & (a <= arrays["high"]))


def _markdown(result: dict, spec: Any) -> str:
    lines = [f"# Audit: `{Path(result['agent']).name}` against `{result['spec']}`", "",
             "| field | value |", "|---|---|"]
    for key in ("agent", "agent_sha256", "algo", "policy_class", "sb3_version", "env", "spec", "spec_hash", "mode",
                "rescale", "episodes", "seed", "steps", "violations", "violation_rate", "max_violation",
                "worst_margin_per_dim", "outside_action_space", "mean_return", "crashes", "trace"):
        lines.append(f"| {key} | `{result[key]}` |")
    if result["spec_mismatch"]:
        lines += ["", f"**Spec mismatch:** the agent records spec `{result['recorded_spec']}` "
                      f"(sha256 `{result['recorded_spec_hash']}`); it was audited against `{result['spec']}` "
                      f"(sha256 `{result['spec_hash']}`)."]
    if result["worst_violations"]:
        lines += ["", "## Worst violations", "", "| episode | step | dim | margin | action | [a_L, a_U] | state |",
                  "|---|---|---|---|---|---|---|"]
        for v in result["worst_violations"]:
            j = v["dim"]
            lines.append(f"| {v['episode']} | {v['step']} | {j} | {v['margin']} | {v['action'][j]:.6g} | "
                         f"[{v['low'][j]:.6g}, {v['high'][j]:.6g}] | "
                         + ", ".join(f"{n}={x:.4g}" for n, x in zip(spec.obs_names, v["obs"])) + " |")
    lines += ["", "Margins are by how much the executed action is outside its bound (monitor, exact float64).",
              "", "![actions vs bounds](actions.png)", "", "![margins](margins.png)", ""]
    if result["warnings"]:
        lines += ["## Notes", ""] + [f"- {w}" for w in result["warnings"]] + [""]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Benchmark: audit (monitor + Rerun trace) vs a raw rollout of the same agent, same run
# --------------------------------------------------------------------------------------------
def bench_audit(rounds: int = 5, steps_per_round: int = 200, seed: int = 0) -> dict[str, Any]:
    """Seconds per step of a raw rollout vs ``audit``'s rollout (monitor + Rerun logging) on Pendulum.

    Same loaded agent (an untrained SB3 SAC with the paper's [400, 300] networks, loaded safely),
    same seeds, torch on one thread; raw and audited episodes alternate ``rounds`` times so machine
    load hits both sides. The audit side is timed like a real audit of ``rounds`` episodes: making
    the monitored env and opening the trace once, each episode, and closing the trace.
    """
    import gymnasium as gym
    import rerun  # noqa: F401 -- a process start-up cost, paid before timing like torch's and SB3's
    import torch
    from stable_baselines3 import SAC

    from sdab_verify import spec as spec_module
    from sdab_verify.loading import load_agent
    from sdab_verify.traces import TraceWriter
    from sdab_verify.wrappers import make_env

    torch.set_num_threads(1)
    spec = spec_module.load("pendulum-stabilize")
    seconds = {"raw": 0.0, "audit": 0.0}
    steps = {"raw": 0, "audit": 0}
    with tempfile.TemporaryDirectory() as tmp:
        zip_path = Path(tmp) / "sac.zip"
        SAC("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [400, 300]}, buffer_size=1,
            seed=seed, device="cpu").save(zip_path)
        raw_env = gym.make("Pendulum-v1", max_episode_steps=steps_per_round)
        agent = load_agent(zip_path, raw_env)
        _raw_rollout(agent, raw_env, seed)  # untimed warm-ups: torch's first calls, rerun's lazy imports
        TraceWriter(Path(tmp) / "warmup.rrd", spec.obs_names, spec.act_dim).close()

        start = time.perf_counter()
        recorder = _Recorder()
        env = make_env(spec, method=None, monitor=True, on_violation=recorder.on_violation,
                       max_episode_steps=steps_per_round)
        recorder.writer = writer = TraceWriter(Path(tmp) / "audit.rrd", spec.obs_names, spec.act_dim)
        seconds["audit"] += time.perf_counter() - start
        for r in range(rounds):
            start = time.perf_counter()
            steps["raw"] += _raw_rollout(agent, raw_env, seed + r)
            seconds["raw"] += time.perf_counter() - start

            start = time.perf_counter()
            steps["audit"] += len(rollout(agent, env, spec, episodes=1, seed=seed + r, recorder=recorder).episode)
            seconds["audit"] += time.perf_counter() - start
        start = time.perf_counter()
        writer.close()
        seconds["audit"] += time.perf_counter() - start
        env.close()
    raw_us, audit_us = (1e6 * seconds[k] / steps[k] for k in ("raw", "audit"))
    rows = [
        {"mode": "raw rollout (predict + env.step)", "steps": steps["raw"], "seconds": seconds["raw"],
         "us_per_step": raw_us, "ratio_to_raw": 1.0},
        {"mode": "audit (monitor + Rerun trace)", "steps": steps["audit"], "seconds": seconds["audit"],
         "us_per_step": audit_us, "ratio_to_raw": audit_us / raw_us},
    ]
    notes = (f"Pendulum-v1, spec pendulum-stabilize, untrained SB3 SAC [400, 300] loaded by sdab_verify.loading, "
             f"torch 1 thread, {rounds} alternating episodes of {steps_per_round} steps each side, deterministic "
             f"actions; the audit side includes making the monitored env, opening and closing the .rrd trace "
             f"(once, as one audit of {rounds} episodes does); imports and one warm-up of each side are not timed. "
             f"Target (issue 7): audit <= 2x raw.")
    return {"rows": rows, "notes": notes}


def _raw_rollout(agent: Any, env: Any, seed: int) -> int:
    obs, _ = env.reset(seed=seed)
    steps, done = 0, False
    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        obs, _reward, terminated, truncated, _info = env.step(action)
        done = terminated or truncated
        steps += 1
    return steps

