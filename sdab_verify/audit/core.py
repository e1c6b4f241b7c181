"""The audit itself: ``sdab audit``'s CLI, :func:`audit`, the mode plan, the monitored rollout, the result.

See :mod:`sdab_verify.audit` for what an audit guarantees; reports are :mod:`sdab_verify.audit.report`.

Module length (~930 lines): the plan, the environment stack, the rollout and the result are one
pipeline whose steps hand each other the same plan and notes; the report, the bench and the formal
stage already live in their own modules of :mod:`sdab_verify.audit`.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import heapq
import json
import math
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from sdab_verify.atomic import require_writable
from sdab_verify.audit.progress import RolloutProgress
from sdab_verify.audit.report import REPORT_DIR, exact, report_folder, retract_report, write_report
from sdab_verify.cli import check_seed, number_in
from sdab_verify.cli import seed as cli_seed
from sdab_verify.errors import AgentFileError, SdabError, SpaceMismatchError, SpecError
from sdab_verify.loading.archive import one_line_errors, printable
from sdab_verify.vocab import FAIL, PASS, SIGMAS, json_safe

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

KEEP_WORST = 5


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``sdab audit AGENT --spec SPEC [--enforce lin|pwl|hyp] [--env ENV] [--episodes N] ...``."""
    parser.add_argument("agent", help="agent .zip (sdab-verify or any Stable-Baselines3 zip)")
    parser.add_argument("--spec", required=True, help="bound spec: shipped name or path/to/spec.py[:NAME]")
    parser.add_argument("--env", default=None, help="gymnasium id (default: the spec's env_id)")
    parser.add_argument("--episodes", type=number_in(int, 1, 10**7), default=10, help="episodes to run (default 10)")
    parser.add_argument("--seed", type=cli_seed, default=0, help="episode i is reset with seed S+i (default 0)")
    parser.add_argument("--rerun", default=None, metavar="OUT.rrd", help="write a Rerun trace (default: none)")
    parser.add_argument("--frames", action="store_true", help="log environment frames into the trace")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--enforce",
        default=None,
        choices=SIGMAS,
        help="audit the enforced deployment: the agent acts in normalized actions and runs "
        "through the wrapper with this rescaler (default: monitor mode, the policy's "
        "actions executed as they are)",
    )
    parser.add_argument(
        "--anchor-fallback",
        default=None,
        choices=("clip",),
        help="with --enforce pwl|hyp: let the wrapper move an infeasible anchor (default: refuse)",
    )
    parser.add_argument("--vecnormalize", default=None, help="rl-zoo vecnormalize.pkl (default: found next to AGENT)")
    parser.add_argument(
        "--max-steps",
        type=number_in(int, 1, 10**9),
        default=None,
        help="cap on steps per episode (default: the environment's own limit)",
    )
    parser.add_argument("--report-dir", default=str(REPORT_DIR), help=f"where reports go (default {REPORT_DIR})")
    parser.add_argument("--no-report", action="store_true", help="do not write a report folder")
    parser.add_argument(
        "--formal",
        action="store_true",
        help="after the rollouts, verify the policy formally over the whole domain (sdab verify)",
    )
    parser.add_argument(
        "--formal-budget",
        type=number_in(float, 1e-3, 1e7),
        default=120.0,
        metavar="SECONDS",
        help="wall-clock budget of --formal (default 120)",
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress on stderr (default: a live line with an ETA on a terminal, "
        "one line per episode or per ~10%% of them in logs)",
    )


class AuditInterrupted(KeyboardInterrupt):
    """Ctrl-C during an audit's rollout, raised once the evidence of what ran is written (the trace,
    the report). ``result`` is that partial result: verdict ``fail`` ("incomplete: ...")."""

    def __init__(self, result: dict[str, Any]) -> None:
        super().__init__(result["interrupted"])
        self.result = result

    def __reduce__(self) -> tuple:  # rebuilt from its result (a worker hands it back pickled)
        return (type(self), (self.result,))


def run_cli(args: argparse.Namespace) -> int:
    try:
        result = _audit_from_args(args)
    except AuditInterrupted as stop:  # the partial evidence is written: say what it holds
        _show(stop.result, args.json)
        print(f"sdab: {stop}: the evidence so far is kept (verdict fail, incomplete)", file=sys.stderr)
        return 130
    _show(result, args.json)
    return exit_code(result)


def _show(result: dict[str, Any], as_json: bool) -> None:
    print(json.dumps(result, indent=2, sort_keys=True, allow_nan=False) if as_json else summary(result))


def _audit_from_args(args: argparse.Namespace) -> dict[str, Any]:
    return audit(
        args.agent,
        args.spec,
        env_id=args.env,
        episodes=args.episodes,
        seed=args.seed,
        rerun=args.rerun,
        frames=args.frames,
        enforce=args.enforce,
        anchor_fallback=args.anchor_fallback,
        vecnormalize=args.vecnormalize,
        max_steps=args.max_steps,
        report_dir=None if args.no_report else args.report_dir,
        formal_budget_s=args.formal_budget if args.formal else None,
        progress=not args.no_progress,
    )


def exit_code(result: dict[str, Any]) -> int:
    """0 when the verdict is ``pass``, 1 otherwise."""
    return 0 if result["verdict"] == PASS else 1


# --------------------------------------------------------------------------------------------
# The audit
# --------------------------------------------------------------------------------------------
def audit(
    agent_path: str | Path,
    spec: Spec | str,
    *,
    env_id: str | None = None,
    episodes: int = 10,
    seed: int = 0,
    rerun: str | Path | None = None,
    frames: bool = False,
    enforce: str | None = None,
    anchor_fallback: str | None = None,
    vecnormalize: str | Path | None = None,
    max_steps: int | None = None,
    report_dir: str | Path | None = REPORT_DIR,
    formal_budget_s: float | None = None,
    progress: bool | TextIO = False,
) -> dict[str, Any]:
    """Run ``episodes`` episodes of the agent and monitor every executed action against ``spec``.

    :param agent_path: the agent zip.
    :param spec: a loaded spec, or a spec name or path (loaded here, once).
    :param env_id: gymnasium id (default ``spec.env_id``).
    :param episodes: episodes (>= 1); episode i is reset with ``seed + i``.
    :param rerun: write an .rrd trace here (a file path, not a directory).
    :param frames: log ``render_mode="rgb_array"`` frames into the trace.
    :param enforce: ``None`` (default): monitor mode, the policy's actions executed as they are;
        ``"lin"``/``"pwl"``/``"hyp"``: enforced mode through the wrapper with that rescaler. The
        agent's recorded metadata never chooses; a contradicting record is an error.
    :param anchor_fallback: ``"clip"`` (only with ``enforce`` pwl/hyp) lets the wrapper move an
        infeasible anchor; default: refuse.
    :param vecnormalize: rl-zoo normalization statistics (default: what the loader finds beside the
        agent in rl-zoo's or HuggingFace's layout, applied where their config.yml says so).
    :param max_steps: cap on steps per episode (>= 1; default: the environment's own limit).
    :param report_dir: parent of the report folder; None writes no report.
    :param formal_budget_s: also verify the policy formally (:mod:`sdab_verify.audit.formal`) with
        this budget after the rollouts; None (default) skips it.
    :param progress: show progress on stderr (or on this stream): episodes, steps and an ETA, live
        on a terminal, one line per episode (at most ~10 lines) elsewhere. Default False (the CLI
        turns it on; ``--no-progress`` turns it off).
    :returns: the result dict (see the module docstring); ``result["report"]`` is the folder.
    :raises SdabError: bad agent file, spec, environment or arguments (exit code 2).
    """
    from sdab_verify import spec as spec_module
    from sdab_verify.loading import read_agent_metadata
    from sdab_verify.wrappers import find_monitor

    _check_arguments(episodes, max_steps, rerun, enforce, anchor_fallback, report_dir)
    check_seed(seed)
    if formal_budget_s is not None and not (math.isfinite(formal_budget_s) and formal_budget_s > 0):
        raise SdabError(f"--formal-budget must be a positive number of seconds, got {formal_budget_s!r}")
    spec_obj = spec_module.load(spec)
    agent_path = Path(agent_path)
    if report_dir is not None:  # until this audit's report replaces it, an earlier one is no result
        retract_report(
            report_folder(agent_path, spec_obj.name, seed, report_dir),
            f"an audit started at {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} has not written its "
            "report (it stopped on an error or was killed: see its exit code); this is not a result",
        )
    with _warnings_as_notes() as warned:
        metadata, policy_class = read_agent_metadata(agent_path)
        recorded, notes = recorded_metadata(agent_path, metadata)
        plan = _plan(recorded, policy_class, spec_obj, enforce, anchor_fallback, notes)
        # the user's statistics, else None: the loader finds rl-zoo's / HuggingFace's companions itself
        # and applies them only where their config.yml says so (one source of truth)
        norm_path = Path(vecnormalize) if vecnormalize is not None else None
        recorder = _Recorder()
        env = _make_env(spec_obj, plan, env_id, frames, recorder)
        try:
            agent = _load(agent_path, env, plan, norm_path, notes)
            if _canonical(agent.data) != _canonical(metadata):  # the plan was read from another file
                raise AgentFileError(
                    f"{agent_path}: the agent file changed while the audit read it (a training run re-saving "
                    "it?); audit it again once it is written"
                )
            # the trace is closed atomically when the rollout completes and dropped when it fails
            with _trace_writer(rerun, spec_obj, agent_path, agent, plan, frames) or contextlib.nullcontext() as w:
                recorder.writer = w
                shown = RolloutProgress(episodes, max_steps or _time_limit(env), progress) if progress else None
                try:
                    log = rollout(
                        agent,
                        env,
                        spec_obj,
                        episodes=episodes,
                        seed=seed,
                        recorder=recorder,
                        frames=frames,
                        max_steps=max_steps,
                        progress=shown,
                    )
                    if shown is not None:
                        shown.finish()
                finally:
                    if shown is not None:
                        shown.close()
            stats = find_monitor(env).stats
        finally:
            env.close()
    notes += warned
    if shown is not None and formal_budget_s is not None:
        shown.note(f"formal verification over the whole domain (budget {formal_budget_s:g} s) ...")
    result = _result(agent_path, agent, spec_obj, env_id or spec_obj.env_id, plan, log, recorder, stats, seed, notes)
    result["trace"] = str(rerun) if rerun is not None else None
    if formal_budget_s is not None and not log.interrupted:
        from sdab_verify.audit.formal import apply_formal, formal_section

        out = None if report_dir is None else Path(report_dir) / f"{agent_path.stem}__formal"
        formal = formal_section(
            agent_path,
            spec_obj,
            plan["rescale"],
            formal_budget_s,
            out,
            vecnormalize=norm_path,
            sha256=agent.sha256,
            normalization=agent.normalization,
            anchor_fallback=plan["anchor_fallback"],
        )
        result = apply_formal(result, formal)
    result["report"] = str(write_report(result, log, spec_obj, report_dir)) if report_dir is not None else None
    if log.interrupted:
        if type(log.interrupt) is not KeyboardInterrupt and log.interrupt is not None:
            raise log.interrupt  # a caller's signal (certify: SIGTERM, exit 128 + 15), the evidence written
        raise AuditInterrupted(result)
    return result


def _check_arguments(
    episodes: int, max_steps: int | None, rerun: Any, enforce: str | None, anchor_fallback: str | None, report_dir: Any
) -> None:
    if episodes < 1:
        raise SdabError(f"--episodes must be >= 1, got {episodes}")
    if max_steps is not None and max_steps < 1:
        raise SdabError(f"--max-steps must be >= 1, got {max_steps}")
    if rerun is not None and Path(rerun).is_dir():
        raise SdabError(f"--rerun {rerun}: is a directory; give the .rrd file to write")
    for flag, folder in (("--rerun", None if rerun is None else Path(rerun).parent), ("--report-dir", report_dir)):
        if folder is not None:  # before the rollout: an unwritable output must not cost the evidence
            require_writable(folder, flag)
    if enforce is not None and enforce not in SIGMAS:
        raise SdabError(f"--enforce {str(enforce)[:40]!r}: choose one of {', '.join(SIGMAS)}")
    if anchor_fallback not in (None, "clip"):
        raise SdabError(f"--anchor-fallback {str(anchor_fallback)[:40]!r}: the only fallback is 'clip'")
    if anchor_fallback is not None and enforce not in ("pwl", "hyp"):
        raise SdabError("--anchor-fallback applies to --enforce pwl or hyp only")


MAX_WARNING_NOTES = 20


@contextlib.contextmanager
def _warnings_as_notes() -> Iterator[list[str]]:
    """Collect warnings (gymnasium's deprecations, checker notes) as result notes, not stderr lines.

    Deduplicated as they arrive (an env that warns every step costs no memory), at most
    :data:`MAX_WARNING_NOTES` distinct ones."""
    seen: dict[str, None] = {}

    def collect(message: Any, *_args: Any, **_kwargs: Any) -> None:
        text = (str(message).strip().splitlines() or [""])[0][:300]
        if text and len(seen) < MAX_WARNING_NOTES:
            seen.setdefault(text, None)

    notes: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = collect
        try:
            yield notes
        finally:
            notes += [f"warning: {text}" for text in seen]


SIDECAR_FORMAT = "sdab-agent/"
MAX_SIDECAR_BYTES = 1024 * 1024


@one_line_errors  # the sidecar's path quotes the agent's file name: one printable line
def recorded_metadata(agent_path: Path, data: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """What an sdab-verify agent records about its training: spec, spec_hash, rescale, anchor_fallback.

    Read from the zip's ``data["sdab"]`` (a dict an algorithm attribute ``sdab`` saves), else from
    the ``sdab train`` sidecar ``<stem>.json`` (``"format": "sdab-agent/1"``) whose ``model``
    names this zip. Both are plain JSON; an empty dict means nothing is recorded (a third-party zip).
    The audit only checks it against the user's flags; it never picks the mode.

    :raises AgentFileError: a sidecar that is oversized or not a JSON object.
    """
    if isinstance(data.get("sdab"), dict):
        return data["sdab"], []
    from sdab_verify.loading.zoo import check_inside

    sidecar = agent_path.with_suffix(".json")
    if not sidecar.is_file():
        return {}, []
    check_inside(sidecar, agent_path)  # a link out of the agent's folder is not its metadata
    if sidecar.stat().st_size > MAX_SIDECAR_BYTES:
        raise AgentFileError(f"{sidecar}: larger than {MAX_SIDECAR_BYTES} bytes; not agent metadata")
    try:
        meta = json.loads(sidecar.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:  # ValueError: JSON, 5000-digit ints
        raise AgentFileError(f"{sidecar}: agent metadata is not valid JSON ({str(err).splitlines()[0]})") from None
    if not (isinstance(meta, dict) and str(meta.get("format", "")).startswith(SIDECAR_FORMAT)):
        return {}, [f"{sidecar.name} is not sdab-verify agent metadata; ignored"]
    if meta.get("model") not in (None, agent_path.name):
        return {}, [f"{sidecar.name} describes {str(meta.get('model'))[:80]!r}, not {agent_path.name}; ignored"]
    return meta, [f"training metadata read from {sidecar.name}"]


def _plan(
    recorded: dict[str, Any],
    policy_class: str,
    spec: Spec,
    enforce: str | None,
    anchor_fallback: str | None,
    notes: list[str],
) -> dict[str, Any]:
    """The user's mode, checked against what the agent's metadata records (never chosen by it)."""
    recorded_rescale = recorded.get("rescale")
    recorded_rescale = None if recorded_rescale in (None, "none") else _quoted(recorded_rescale)[:40]
    if enforce is not None:
        if recorded_rescale is not None and recorded_rescale != enforce:
            raise SdabError(
                f"--enforce {enforce} contradicts the agent's metadata (rescale {recorded_rescale!r}); "
                f"audit it with the rescaler it is deployed with, or without --enforce (monitor mode)"
            )
        recorded_fallback = recorded.get("anchor_fallback")
        if recorded_rescale is not None and recorded_fallback not in (None, anchor_fallback):
            raise SdabError(
                f"--anchor-fallback {anchor_fallback} contradicts the agent's metadata "
                f"(anchor_fallback {str(recorded_fallback)[:40]!r})"
            )
    elif recorded_rescale is not None:
        hint = (
            f"pass --enforce {recorded_rescale} to audit the enforced deployment"
            if recorded_rescale in SIGMAS
            else f"{recorded_rescale!r} is not an enforcement the audit accepts ({', '.join(SIGMAS)})"
        )
        notes.append(
            f"the agent's metadata records rescale {recorded_rescale!r}; the file does not choose the "
            f"audit's mode: audited in monitor mode ({hint})"
        )
    elif policy_class.startswith("sdab_verify.algos."):
        notes.append(
            f"{policy_class} acts in normalized actions; monitor mode executes them unchanged "
            f"(pass --enforce lin|pwl|hyp to audit the enforced deployment)"
        )
    mismatch = None
    if recorded.get("spec_hash") is not None or recorded.get("spec") is not None:
        mismatch = (
            recorded.get("spec_hash") not in (None, spec.content_hash)
            or recorded.get("spec_built_hash") not in (None, spec.built_hash)  # same source, other spec
            or recorded.get("spec") not in (None, spec.name)
        )
    return {
        "mode": "enforced" if enforce is not None else "monitor",
        "mode_source": "user: --enforce "
        + enforce
        + (f" --anchor-fallback {anchor_fallback}" if anchor_fallback else "")
        if enforce
        else "user: default (no --enforce)",
        "rescale": enforce,
        "anchor_fallback": anchor_fallback,
        "policy_class": policy_class,
        "recorded_rescale": recorded_rescale,
        "recorded_spec": _quoted(recorded.get("spec")),
        "recorded_spec_hash": _quoted(recorded.get("spec_hash")),
        "recorded_spec_built_hash": _quoted(recorded.get("spec_built_hash")),
        "spec_mismatch": mismatch,
    }


def _quoted(value: Any) -> str | None:
    """A recorded value as the result, summary and report quote it: the file's text, one printable
    line of at most 200 characters (it must not add lines to the report or drive the terminal)."""
    from sdab_verify.loading import printable

    return None if value is None else printable(str(value))[:200]


def _make_env(spec: Spec, plan: dict, env_id: str | None, frames: bool, recorder: _Recorder) -> Any:
    """The monitored (and, enforced, wrapped) env; an env that does not fit the spec is bad input."""
    import gymnasium as gym

    from sdab_verify.wrappers import make_env

    name = env_id or spec.env_id
    try:
        return make_env(
            spec,
            method=plan["rescale"],
            monitor=True,
            env_id=env_id,
            anchor_fallback=plan["anchor_fallback"],
            render_mode="rgb_array" if frames else None,
            on_violation=recorder.on_violation,
        )
    except gym.error.Error as err:
        raise SdabError(f"cannot make environment {name!r}: {_first_line(err)}") from None
    except TypeError as err:  # e.g. another env's env_kwargs
        raise SdabError(
            f"cannot make environment {name!r} with the spec's env_kwargs {spec.env_kwargs}: {_first_line(err)}"
        ) from None
    except ValueError as err:  # the env's spaces do not fit the spec
        raise SdabError(f"environment {name!r} does not fit spec {spec.name!r}: {_first_line(err)}") from None


def _canonical(data: dict[str, Any]) -> str:
    """The readable metadata as one comparable string (a NaN in it equals itself here)."""
    return json.dumps(data, sort_keys=True, default=str)


def _first_line(err: BaseException) -> str:
    return (str(err).strip().splitlines() or [type(err).__name__])[0][:300]


def _load(agent_path: Path, env: Any, plan: dict, norm_path: Path | None, notes: list[str]) -> Any:
    """Enforced: the agent must act in the wrapper's ã space. Monitor: in the space it was trained
    on (what ``predict`` returns is what the environment receives), with the env's shape."""
    from sdab_verify.loading import load_agent

    if plan["mode"] == "enforced":
        try:
            agent = load_agent(agent_path, env, vecnormalize=norm_path, exact_action_bounds=True)
        except SpaceMismatchError as err:  # only a sound file trained on another action space is reworded
            if not str(err).startswith("action_space"):
                raise
            raise AgentFileError(
                f"--enforce {plan['rescale']} needs an agent that acts in normalized actions "
                f"[-1, 1] (the wrapper's space); this one does not ({err}); audit it without "
                f"--enforce (monitor mode)"
            ) from None
    else:  # the file's own Box, exactly as SB3's load(path) rebuilds it (never the environment's)
        agent = load_agent(agent_path, observation_space=env.observation_space, vecnormalize=norm_path)
        _check_action_space(agent.action_space, env.action_space, notes)
    notes += agent.warnings
    return agent


def _check_action_space(agent_space: Any, env_space: Any, notes: list[str]) -> None:
    if type(agent_space).__name__ != "Box" or tuple(agent_space.shape) != tuple(env_space.shape):
        raise SdabError(f"the agent acts in {agent_space}, the environment takes {env_space}")
    same = all(
        np.array_equal(np.asarray(getattr(agent_space, k), np.float64), np.asarray(getattr(env_space, k), np.float64))
        for k in ("low", "high")
    )
    if not same:
        notes.append(
            f"the agent acts in [{agent_space.low.tolist()}, {agent_space.high.tolist()}], the "
            f"environment's action space is [{env_space.low.tolist()}, {env_space.high.tolist()}]: "
            f"its actions are executed unchanged (monitor mode)"
        )


def _trace_writer(rerun: Any, spec: Spec, agent_path: Path, agent: Any, plan: dict, frames: bool) -> Any:
    if rerun is None:
        return None
    from sdab_verify.traces import TraceWriter

    metadata = {
        "agent": str(agent_path),
        "agent_sha256": agent.sha256,
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "mode": plan["mode"],
        "mode_source": plan["mode_source"],
        "rescale": plan["rescale"],
        "policy_class": plan["policy_class"],
        "producer": "sdab audit",
    }
    return TraceWriter(
        rerun,
        spec.obs_names,
        spec.act_dim,
        application_id="sdab_audit",
        action_names=getattr(spec, "act_names", None),
        metadata=metadata,
        frames=frames,
    )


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
        entry = (
            margin,
            self.seq,
            {
                "episode": self.episode,
                "step": self.step,
                "dim": record.dim,
                "margin": record.margin,
                "obs": record.obs,
                "action": record.action,
                "low": record.low,
                "high": record.high,
            },
        )
        self.seq += 1
        (heapq.heappush if len(self.worst) < KEEP_WORST else heapq.heappushpop)(self.worst, entry)
        if self.writer is not None:
            self.writer.log_violation(
                self.episode, self.step, record.obs, record.action, record.low, record.high, t=self.writer.steps_logged
            )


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
    #: normalized actions the enforcement wrapper refused (nothing executed; the episode ended)
    refused: list[dict] = dataclasses.field(default_factory=list)
    #: steps whose bounds could not be evaluated (a non-finite observation, or bounds the guard
    #: refuses): nothing executed, the episode ended there -- evidence the audit keeps
    unchecked: list[dict] = dataclasses.field(default_factory=list)
    #: where the user interrupted the rollout (None: it ran to the end)
    interrupted: str | None = None
    #: the interrupt itself: a caller's own (``sdab certify``'s SIGTERM) is raised again as it came
    interrupt: BaseException | None = None

    def arrays(self, obs_dim: int, act_dim: int) -> dict[str, np.ndarray]:
        """``obs`` (steps, obs_dim), ``action``/``low``/``high`` (steps, act_dim); zero steps included."""
        return {
            k: np.asarray(getattr(self, k), dtype=np.float64).reshape(len(self.episode), dim)
            for k, dim in (("obs", obs_dim), ("action", act_dim), ("low", act_dim), ("high", act_dim))
        }


def rollout(
    agent: Any,
    env: Any,
    spec: Spec,
    *,
    episodes: int,
    seed: int,
    recorder: _Recorder | None = None,
    frames: bool = False,
    max_steps: int | None = None,
    progress: RolloutProgress | None = None,
) -> RolloutLog:
    """Run the agent deterministically; log each action with its bounds (and to the trace).

    A NaN/inf action is stopped by the monitor (a violation; the episode ends unexecuted); a
    normalized action the enforcement wrapper refuses ends the episode and is logged in ``refused``;
    a state whose bounds cannot be evaluated (a non-finite observation; in enforced mode also bounds
    the spec's guard refuses) ends the episode unexecuted and is logged in ``unchecked``. An
    interrupt (Ctrl-C) ends the rollout: the log keeps what ran and says where (``interrupted``).

    :param env: from :func:`sdab_verify.wrappers.make_env` (monitor inside, optional enforcement).
    """
    from sdab_verify.wrappers import find_monitor

    monitor = find_monitor(env)
    recorder = recorder or _Recorder()
    log = RolloutLog()
    episode = 0
    try:
        for episode in range(episodes):
            _episode(agent, env, monitor, recorder, log, episode, seed, frames, max_steps, progress)
    except KeyboardInterrupt as err:  # keep what ran: the trace and the report say where it stopped
        who = "the user" if type(err) is KeyboardInterrupt or not str(err) else str(err)
        log.interrupted = f"interrupted by {who} in episode {episode} ({episode} of {episodes} episodes complete)"
        log.interrupt = err
    return log


def _episode(
    agent: Any,
    env: Any,
    monitor: Any,
    recorder: _Recorder,
    log: RolloutLog,
    episode: int,
    seed: int,
    frames: bool,
    max_steps: int | None,
    progress: RolloutProgress | None,
) -> None:
    from sdab_verify.rescale import RescaleError

    writer = recorder.writer
    obs, _info = env.reset(seed=seed + episode)
    total, step, done, crashed, info, stopped = 0.0, 0, False, False, {}, ""
    try:
        while not done and (max_steps is None or step < max_steps):
            recorder.episode, recorder.step = episode, step
            frame = env.render() if frames else None
            action = _predict(agent, obs)
            try:
                next_obs, reward, terminated, truncated, info = env.step(action)
            except RescaleError as err:  # enforced: the wrapper refused ã, nothing was executed
                log.refused.append(
                    {"episode": episode, "step": step, "action_norm": np.asarray(action).tolist(), "error": str(err)}
                )
                break
            except SpecError as err:  # the bounds at this state are undefined: nothing was executed
                log.unchecked.append(
                    {"episode": episode, "step": step, "obs": np.asarray(obs, np.float64).tolist(), "error": str(err)}
                )
                stopped = "stopped: bounds undefined at this state"
                break
            sdab = info.get("sdab")
            if sdab is not None:
                executed, low, high, norm = sdab["action"], sdab["a_low"], sdab["a_high"], sdab["action_norm"]
            else:  # monitor mode: the bounds the monitor checked this action against
                executed, norm = np.asarray(action), None
                low, high = monitor.last_bounds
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
            if progress is not None:
                progress.step(monitor.stats.violating_steps)
    except KeyboardInterrupt:  # an interrupted episode is logged as far as it ran
        _end_episode(log, recorder.writer, monitor, progress, episode, total, step, crashed, "interrupted")
        raise
    note = "stopped: non-finite action" if "sdab_monitor" in info else stopped
    _end_episode(log, recorder.writer, monitor, progress, episode, total, step, crashed, note)


def _end_episode(
    log: RolloutLog,
    writer: Any,
    monitor: Any,
    progress: RolloutProgress | None,
    episode: int,
    total: float,
    step: int,
    crashed: bool,
    note: str,
) -> None:
    if progress is not None:
        progress.episode_end(episode, step, monitor.stats.violating_steps, total)
    log.returns.append(total)
    log.lengths.append(step)
    log.crashed.append(crashed)
    if writer is not None:
        writer.log_episode_end(episode, episode_return=total, length=step, crashed=crashed, note=note)


def _time_limit(env: Any) -> int | None:
    """The environment's own episode limit (gymnasium's TimeLimit), if registered with one."""
    spec = getattr(env, "spec", None)
    limit = getattr(spec, "max_episode_steps", None)
    return int(limit) if limit else None


def _predict(agent: Any, obs: Any) -> np.ndarray:
    """The agent's deterministic action; a NaN distribution parameter gives a NaN action, not an error.

    torch validates distribution parameters by default and raises on a NaN mean; the audit wants
    the action the policy would emit (NaN), which the monitor then records and stops.
    """
    import torch

    previous = torch.distributions.Distribution._validate_args
    torch.distributions.Distribution.set_default_validate_args(False)
    try:
        action, _ = agent.predict(obs, deterministic=True)
    finally:
        torch.distributions.Distribution.set_default_validate_args(previous)
    return action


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
def _result(
    agent_path: Path,
    agent: Any,
    spec: Spec,
    env_id: str,
    plan: dict,
    log: RolloutLog,
    recorder: _Recorder,
    stats: Any,
    seed: int,
    notes: list[str],
) -> dict[str, Any]:
    """The audit's strict-JSON result; every violation figure comes from the monitor's ``stats``."""
    steps = stats.steps
    max_violation = max(stats.worst_margin, default=-math.inf) if stats.violating_steps else 0.0
    failures = _failures(stats, log)
    trained_env, training_env_mismatch = _training_claim(agent, env_id, spec)
    result = {
        "agent": str(agent_path),
        "agent_sha256": agent.sha256,
        "normalization_sha256": getattr(agent.normalization, "sha256", None),  # the statistics that ran
        "algo": agent.algo,
        "policy_class": plan["policy_class"],
        "sb3_version": agent.sb3_version,
        "env": env_id,
        "spec": spec.name,
        "spec_hash": spec.content_hash,
        "spec_built_hash": spec.built_hash,
        "recorded_spec": plan["recorded_spec"],
        "recorded_spec_hash": plan["recorded_spec_hash"],
        "recorded_spec_built_hash": plan["recorded_spec_built_hash"],
        "recorded_rescale": plan["recorded_rescale"],
        "spec_mismatch": plan["spec_mismatch"],
        "trained_env": trained_env,
        "training_env_mismatch": training_env_mismatch,
        "mode": plan["mode"],
        "mode_source": plan["mode_source"],
        "rescale": plan["rescale"],
        "anchor_fallback": plan["anchor_fallback"],
        "verdict": FAIL if failures else PASS,
        "failures": failures,
        "episodes": len(log.returns),
        "seed": seed,
        "steps": steps,
        "executed_steps": stats.executed_steps,
        "violations": stats.violating_steps,
        "violating_dims": stats.violations,
        "violation_rate": stats.violating_steps / steps if steps else 0.0,
        "max_violation": max(max_violation, 0.0),
        "worst_margin_per_dim": list(stats.worst_margin),
        "worst_violations": [e[2] for e in sorted(recorder.worst, key=lambda e: (-e[0], e[1]))],
        "non_finite_actions": stats.non_finite_actions,
        "refused_actions": len(log.refused),
        "first_refusals": log.refused[:KEEP_WORST],
        "unchecked_states": len(log.unchecked),
        "first_unchecked": log.unchecked[:KEEP_WORST],
        "interrupted": log.interrupted,
        "outside_action_space": stats.outside_action_space,
        "reference_checks": stats.reference_checks,
        "reference_disagreements": stats.reference_disagreements,
        "reference_max_deviation": stats.reference_max_deviation,
        "returns": log.returns,
        "mean_return": float(np.mean(log.returns)),
        "lengths": log.lengths,
        "crashes": int(sum(log.crashed)),
        "warnings": [printable(note) for note in notes],  # notes quote file names and the file's text
    }
    return json_safe(result)


def _training_claim(agent: Any, env_id: str, spec: Spec) -> tuple[dict[str, Any] | None, bool | None]:
    """What rl-zoo's files beside the agent say it was trained on, and whether that differs from
    what the audit ran (the spec's environment: the claim is never applied). (None, None): no claim."""
    record = getattr(agent, "trained_env", None)
    if not record:
        return None, None
    kwargs = record.get("kwargs")
    try:
        same_kwargs = isinstance(kwargs, dict) and bool(kwargs == dict(spec.env_kwargs))
    except Exception:  # noqa: BLE001 - an exotic value that does not even compare: not the same
        same_kwargs = False
    claim = {
        "env": record.get("env"),
        "env_kwargs": record.get("env_kwargs"),
        "source": printable(str(record.get("source")))[:200],
        "audited_env_kwargs": printable(str(dict(spec.env_kwargs)))[:200],
    }
    return claim, not (same_kwargs and record.get("env") in (None, env_id))


def _failures(stats: Any, log: RolloutLog) -> list[str]:
    """Why the verdict is ``fail`` (empty: ``pass``)."""
    out = []
    if stats.executed_steps == 0:
        out.append("no evidence: 0 executed steps")
    if stats.violating_steps:
        out.append(
            f"{stats.violating_steps} steps with an action outside its bounds"
            + (
                f" ({stats.non_finite_actions} non-finite or malformed, stopped unexecuted)"
                if stats.non_finite_actions
                else ""
            )
        )
    outside = stats.outside_action_space - stats.non_finite_actions  # a non-finite one is counted there too, unexecuted
    if outside > 0:
        out.append(
            f"{outside} executed actions outside the environment's action space (the environment may "
            f"clip them: what ran is not the action checked against the bounds)"
        )
    if log.refused:
        out.append(
            f"{len(log.refused)} normalized actions refused by the enforcement wrapper "
            f"(first: {log.refused[0]['error']})"
        )
    if log.unchecked:
        out.append(
            f"{len(log.unchecked)} states where the bounds could not be evaluated, nothing executed "
            f"(first: episode {log.unchecked[0]['episode']} step {log.unchecked[0]['step']}: {log.unchecked[0]['error']})"
        )
    if log.interrupted:
        out.append(f"incomplete: {log.interrupted}")
    if stats.reference_disagreements:
        out.append(
            f"{stats.reference_disagreements} steps where the compiled bounds disagree with the spec's "
            f"symbolic form (an evaluator bug: the bounds checked may be wrong)"
        )
    return out


def summary(result: dict[str, Any]) -> str:
    """Human-readable summary lines (numbers exact: ``repr``)."""
    lines = [
        f"agent {printable(result['agent'])} ({result['algo']}, {result['mode']}"  # a file name is untrusted text
        + (f", rescale={result['rescale']}" if result["rescale"] else "")
        + f"; {result['mode_source']}) "
        f"on {result['env']}",
        f"spec {result['spec']}: {result['violations']} violating steps of {result['steps']} "
        f"({100 * result['violation_rate']:.2f}%), max violation {exact(result['max_violation'])}",
        f"episodes {result['episodes']}: mean return {result['mean_return']:.2f}, crashes {result['crashes']}",
        f"verdict: {result['verdict']}" + "".join(f"\n  - {f}" for f in result["failures"]),
    ]
    if result["spec_mismatch"]:
        lines.append(
            f"WARNING: the agent was trained for spec {result['recorded_spec']!r} "
            f"(sha256 {str(result['recorded_spec_hash'])[:16]}...{_built(result.get('recorded_spec_built_hash'))}), "
            f"audited against {result['spec']!r} (sha256 {result['spec_hash'][:16]}...{_built(result.get('spec_built_hash'))})"
        )
    if result.get("training_env_mismatch"):
        lines.append(f"WARNING: {training_env_warning(result)}")
    lines += [f"note: {w}" for w in result["warnings"]]
    formal = result.get("formal")
    if formal:
        shares = ", ".join(f"{k} {100 * v:.4f}%" for k, v in formal["shares"].items())
        lines.append(
            f"formal: {formal['verdict']} over the whole domain ({shares}; "
            f"{formal['n_counterexamples']} counterexamples)" + (f": {formal['reason']}" if "reason" in formal else "")
        )
        if formal["files"]:
            lines.append(f"formal files: {', '.join(formal['files'].values())}")
    if result.get("trace"):
        lines.append(f"trace: {result['trace']}  (open with: sdab inspect {result['trace']})")
    if result.get("report"):
        lines.append(f"report: {result['report']}")
    return "\n".join(lines)


def training_env_warning(result: dict[str, Any]) -> str:
    """The sentence for a training environment (rl-zoo's claim) other than the audited one."""
    claim = result["trained_env"]
    return (
        f"the agent was trained on {claim['env'] or 'its environment'} with env_kwargs {claim['env_kwargs']} "
        f"(its {claim['source']}), audited on {result['env']} with the spec's env_kwargs "
        f"{claim['audited_env_kwargs']}; the file's env_kwargs are not applied"
    )


def _built(digest: str | None) -> str:
    return f", built {digest[:16]}..." if digest else ""
