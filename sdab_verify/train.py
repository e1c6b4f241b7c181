"""``sdab train``: train a bounded (bsac, btd3) or baseline (sac, td3) agent, resumably.

Any gymnasium environment with a ``Box`` action space trains, given a bound spec for it: Pendulum,
LunarLander and ``sdab/Highway-v0`` have tuned profiles (``paper``: Tables 1-2; ``cpu``: smaller),
every other environment gets the ``generic`` profile (Stable-Baselines3's defaults, stated in the
metadata), or an rl-zoo3 hyperparameter file (``--hyperparams FILE.yml``).

Layout of one run, for ``--out STEM`` (default ``reports/agents/<env>/<spec>/<algo>_<rescale>_seed<S>``
relative to the current directory):

* ``STEM.zip``        the final model (Stable-Baselines3 format),
* ``STEM.json``       metadata: spec name and content hash, rescaler, algorithm, hyperparameters and
                      the training options, steps, seed, package versions, the monitor's counts during
                      training (violations, reference cross-checks and disagreements),
* ``STEM.eval.jsonl`` one line per periodic evaluation (return, crash/astray fractions for the
                      lunar lander, the independent monitor's violations),
* ``RUNS/<STEM name>-<hash of STEM's absolute path>/`` checkpoints (``--runs-dir``, default ``runs``
  relative to the current directory): an interrupted run resumes from the last one; ``progress.json``
  there says how far it is (what ``sdab campaign`` shows); a lock keeps two processes off one run.

Bounded agents train on the enforcement wrapper (normalized actions, paper §3), with the monitor
directly around the raw env, so the random warm-up actions are enforced and checked too.
Unconstrained baselines (``--rescale none``) train on the raw action space, monitored: the monitor
counts how often they would leave the bounds.

Options where our defaults differ from the paper's reference implementation (issue 18.3), each
recorded under ``options`` in the metadata: ``norm_reward`` (``VecNormalize(norm_obs=False,
norm_reward=True)`` during training), ``update_per_episode`` (``train_freq=(1, "episode")``,
``gradient_steps=-1``), ``eval_action`` (``mode`` -- what the agent deploys -- or the truncated
normal's ``mean``, bsac only, for the evaluation curves) and ``allow_bounded_clip`` (the reference's
clip baseline, bsac/btd3 acting through ``clip``).

Module length (~740 lines): one :class:`TrainRun` -- resume, checkpoints, evaluation log, metadata --
and the CLI that builds it share the run's pieces (options, stems, run folders, the monitor's counts);
splitting them would put one run's layout in two places. The benchmark is :mod:`sdab_verify.train_bench`.
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import hashlib
import json
import math
import numbers
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.atomic import require_writable, save_atomic, write_json_atomic, write_text_atomic
from sdab_verify.cli import check_seed
from sdab_verify.cli import seed as cli_seed
from sdab_verify.errors import SdabError
from sdab_verify.vocab import RESCALERS as ENFORCED_RESCALERS
from sdab_verify.vocab import versions

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

BOUNDED_ALGOS = ("bsac", "btd3")
BASELINE_ALGOS = ("sac", "td3")
#: the wrapper's rescalers, and ``none``: the raw action space (an unconstrained baseline)
RESCALERS = (*ENFORCED_RESCALERS, "none")
ENV_SHORT = {"Pendulum-v1": "pendulum", "LunarLander-v3": "lunar", "sdab/Highway-v0": "highway"}
RUNS_DIR = Path("runs")
PROGRESS_EVERY = 1000  # steps between progress.json updates
#: an evaluation episode ends here at the latest: an environment without a time limit (registered
#: without max_episode_steps, never terminating) made every evaluation, and so the run, endless
MAX_EVAL_EPISODE_STEPS = 100_000


def default_stem(env_id: str, spec_name: str, algo: str, rescale: str, seed: int) -> Path:
    """``reports/agents/<env>/<spec>/<algo>_<rescale>_seed<S>`` (relative to the current directory).

    >>> default_stem("MountainCarContinuous-v0", "my-spec", "bsac", "lin", 0).as_posix()
    'reports/agents/mountaincarcontinuous-v0/my-spec/bsac_lin_seed0'
    """
    return Path("reports/agents") / env_short(env_id) / spec_name / f"{algo}_{rescale}_seed{seed}"


def run_dir_for(stem: str | Path, runs_dir: str | Path = RUNS_DIR) -> Path:
    """The checkpoint folder of the run with output stem ``stem``: ``runs_dir/<name>-<hash>``.

    The hash is of the stem's absolute path: the same file name under two specs never shares
    checkpoints, and the folder is the same whichever directory the command runs from.
    """
    stem = Path(stem)
    digest = hashlib.sha1(str(stem.resolve()).encode()).hexdigest()[:10]
    return Path(runs_dir) / f"{stem.name}-{digest}"


def env_short(env_id: str) -> str:
    """The folder name of an environment (``pendulum``, ``lunar``, ``highway``, else the id)."""
    return ENV_SHORT.get(env_id, env_id.replace("/", "-").lower())


@dataclasses.dataclass(frozen=True)
class TrainOptions:
    """Training settings where the paper's reference implementation differs from our defaults.

    :param norm_reward: train on ``VecNormalize(norm_obs=False, norm_reward=True)`` rewards.
    :param update_per_episode: ``train_freq=(1, "episode")``, ``gradient_steps=-1`` (as the reference's SAC).
    :param eval_action: ``"mode"`` (the deterministic action the agent deploys) or ``"mean"`` of the
        truncated normal (bsac only) for the periodic evaluations.
    :param allow_bounded_clip: allow bsac/btd3 with the ``clip`` rescaler (the reference's clip baseline).
    """

    norm_reward: bool = False
    update_per_episode: bool = False
    eval_action: str = "mode"
    allow_bounded_clip: bool = False

    def nondefault(self) -> dict[str, Any]:
        """The settings that differ from the defaults (what a checkpoint must match)."""
        default = TrainOptions()
        return {k: v for k, v in dataclasses.asdict(self).items() if getattr(default, k) != v}


def episode_outcome(env_id: str, obs: np.ndarray, reward: float, terminated: bool, info: dict) -> str:
    """'crash', 'astray', 'landed' or 'timeout' for the lunar lander (paper Fig 10); 'crash' or
    'done' elsewhere (highway-env reports ``info['crashed']``)."""
    if env_id.startswith("LunarLander"):
        if not terminated:
            return "timeout"
        if abs(float(obs[0])) >= 1.0:
            return "astray"
        return "crash" if reward <= -100 else "landed"
    return "crash" if info.get("crashed") else "done"


def _policy_action(model: Any, obs: np.ndarray, action: str) -> np.ndarray:
    if action == "mode":
        return model.predict(obs, deterministic=True)[0]
    import torch

    with torch.no_grad():  # bsac: the truncated normal's mean (the reference implementation's choice)
        obs_tensor, _ = model.policy.obs_to_tensor(obs)
        return model.policy.actor.distribution(obs_tensor).mean.cpu().numpy().reshape(model.action_space.shape)


def evaluate(model: Any, env: Any, episodes: int, seed: int, env_id: str, action: str = "mode") -> dict:
    """Deterministic evaluation: mean/std return, length, outcome fractions, monitor counts.

    :param action: ``"mode"`` (``predict(deterministic=True)``) or ``"mean"`` (bsac's truncated normal).
    """
    from sdab_verify.wrappers import find_monitor

    returns, lengths, outcomes = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done, total, length = False, 0.0, 0
        while not done:
            obs, reward, terminated, truncated, info = env.step(_policy_action(model, obs, action))
            total, length = total + float(reward), length + 1
            done = terminated or truncated or length >= MAX_EVAL_EPISODE_STEPS
        returns.append(total)
        lengths.append(length)
        outcomes.append(episode_outcome(env_id, obs, float(reward), terminated, info))
    stats = find_monitor(env).stats
    fractions = {o: outcomes.count(o) / episodes for o in sorted(set(outcomes))}
    return {
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "mean_length": float(np.mean(lengths)),
        "outcomes": fractions,
        "crashes": outcomes.count("crash"),
        "monitor_steps": stats.steps,
        "monitor_violations": stats.violations,
        "eval_action": action,
    }


def _episode_outcomes_wrapper() -> type:
    import gymnasium as gym

    class EpisodeOutcomes(gym.Wrapper):
        """Counts how training episodes end (crash, astray, landed, ...); spaces unchanged."""

        def __init__(self, env: Any, env_id: str) -> None:
            super().__init__(env)
            self.env_id, self.outcomes = env_id, {}

        def step(self, action: Any) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                outcome = episode_outcome(self.env_id, obs, float(reward), terminated, info)
                self.outcomes[outcome] = self.outcomes.get(outcome, 0) + 1
            return obs, reward, terminated, truncated, info

    return EpisodeOutcomes


def EpisodeOutcomes(env: Any, env_id: str) -> Any:  # noqa: N802 -- a class built lazily (gymnasium import)
    return _episode_outcomes_wrapper()(env, env_id)


def _callback(run: TrainRun) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class EvalAndCheckpoint(BaseCallback):
        """Periodic evaluation (appended to the eval log), checkpoints (model + replay buffer), progress."""

        def _on_step(self) -> bool:
            t = self.num_timesteps
            if run.eval_every and t % run.eval_every == 0:
                run.log_eval(self.model, t)
            if run.checkpoint_every and t % run.checkpoint_every == 0:
                run.checkpoint(self.model)
            if t % PROGRESS_EVERY == 0:
                run.require_finite(self.model)  # a baseline acting NaN would go on (the monitor stops each action)
                run.write_progress(t, "running")
            return True

    return EvalAndCheckpoint()


def non_finite_parameter(model: Any) -> str | None:
    """The name of the first NaN/infinite weight of ``model`` (policy, critics, SAC's entropy
    coefficient), or None: a diverged update leaves them, and the agent then acts NaN."""
    import torch

    named = list(model.policy.named_parameters())
    if getattr(model, "log_ent_coef", None) is not None:
        named.append(("log_ent_coef", model.log_ent_coef))
    with torch.no_grad():
        return next((name for name, p in named if not bool(torch.isfinite(p).all())), None)


def env_versions(env_id: str) -> dict[str, str | None]:
    """The packages that define the environment's dynamics (a checkpoint resumes only under the same)."""
    found = versions()
    packages = ("gymnasium", "highway-env") if "highway" in env_id.lower() else ("gymnasium",)
    return {name: found.get(name) for name in packages}


def rescaler_fingerprint(method: str | None, anchor_fallback: str | None = None) -> str | None:
    """SHA-256 of what the rescaler executes on fixed probes (normalized actions x intervals x anchors,
    float32 and float64): the same map, the same fingerprint, whatever the code's text. A checkpoint
    resumes only under the same map -- its replay buffer holds transitions the old map executed, and
    a changed σ would train one agent on two enforcements. None for an unconstrained run.

    >>> rescaler_fingerprint("lin") == rescaler_fingerprint("lin"), rescaler_fingerprint("lin") == rescaler_fingerprint("pwl")
    (True, False)
    """
    from sdab_verify.rescale import rescale

    if method is None:
        return None
    x = np.concatenate([np.linspace(-1.0, 1.0, 41), [-0.0, np.nextafter(1.0, 0), np.nextafter(-1.0, 0), 1e-7]])
    cases = [(-2.0, 2.0, 0.0), (-1.0, 3.0, 0.5), (0.1, 0.7, 0.3), (-5e-3, 7.0, 6.9), (-1.0, -1.0, -1.0)]
    if anchor_fallback is not None:
        cases.append((-1.0, 1.0, 4.0))  # an infeasible anchor: the fallback decides
    digest = hashlib.sha256(f"{method}/{anchor_fallback}".encode())
    for low, high, anchor in cases:
        if method == "hyp" and anchor_fallback is None and not low < anchor < high:
            continue
        for dtype in (np.float32, np.float64):
            for value in x:  # one action dim at a time: the path an env step takes
                y = rescale(
                    np.array([value]), low, high, method, anchor=anchor if method in ("pwl", "hyp") else None,
                    anchor_fallback=anchor_fallback, dtype=dtype, action_low=-9.0, action_high=9.0,
                )  # fmt: skip
                digest.update(np.ascontiguousarray(y).tobytes())
    return digest.hexdigest()


#: identity keys added after the first checkpoints were written: compared only where recorded
LATER_IDENTITY_KEYS = (
    "spec_built_hash",
    "anchor_fallback",
    "profile",
    "hyperparameters",
    "env_versions",
    "rescaler_fingerprint",
)


def monitor_counts(monitor: Any) -> dict[str, Any]:
    """The monitor's counts as JSON (``MonitorStats.counts()``) plus the worst margin per action dim.

    Includes ``reference_checks``/``reference_disagreements``: the steps whose compiled bounds the
    independent symbolic evaluator re-derived (sampled, on by default in ``make_env``) and how many
    disagreed -- a compiler bug the bounds check itself cannot see (issue 13.6).
    """
    stats = getattr(monitor, "stats", monitor)  # a monitor or its MonitorStats
    counts = dict(stats.counts())
    deviation = counts.get("reference_max_deviation")
    if deviation is not None and not np.isfinite(deviation):
        counts["reference_max_deviation"] = None
    # None: no step seen (JSON has no -inf)
    counts["worst_margin"] = [m if np.isfinite(m) else None for m in stats.worst_margin]
    return counts


class TrainRun:
    """One training run: environments, algorithm, evaluation log, checkpoints, metadata.

    :param env_id: gymnasium id (must be the spec's environment; any env with a Box action space).
    :param spec_name: bound spec name or path (``sdab_verify.spec.load``), or a loaded spec.
    :param algo: ``bsac``, ``btd3``, ``sac`` or ``td3``.
    :param rescale: ``lin``/``pwl``/``hyp`` (bounded algos), ``clip`` or ``none`` (baselines).
    :param steps: total environment steps (None: the hyperparameters' ``n_timesteps``).
    :param seed: RNG seed for the algorithm, the env and the evaluations.
    :param out: path stem of the outputs (see the module docstring).
    :param profile: hyperparameter profile: ``paper`` (Tables 1-2), ``cpu`` (smaller, stated) or
        ``generic`` (any env; also used, with a note, where the env has no tuned profile).
    :param eval_every: steps between evaluations (0: only at the end).
    :param eval_episodes: episodes per evaluation.
    :param checkpoint_every: steps between checkpoints (0: none).
    :param anchor_fallback: ``None`` or ``"clip"`` (see :class:`~sdab_verify.wrappers.BoundedActionWrapper`).
    :param overrides: hyperparameters that replace the profile's (or the file's).
    :param hyperparams_file: an rl-zoo3 YAML file; its entry for ``env_id`` replaces the profile.
    :param options: :class:`TrainOptions` (reference-implementation settings).
    :param runs_dir: parent folder of the checkpoint folders (default ``runs`` in the current directory).
    """

    def __init__(
        self,
        env_id: str,
        spec_name: Spec | str,
        algo: str,
        rescale: str,
        steps: int | None,
        seed: int,
        out: str | Path | None = None,
        profile: str = "cpu",
        eval_every: int = 0,
        eval_episodes: int = 5,
        checkpoint_every: int = 0,
        anchor_fallback: str | None = None,
        overrides: dict | None = None,
        progress_bar: bool = False,
        threads: int = 1,
        hyperparams_file: str | Path | None = None,
        options: TrainOptions | None = None,
        runs_dir: str | Path | None = None,
    ) -> None:
        from sdab_verify.spec import load

        self.options = options or TrainOptions()
        self.anchor_fallback_arg = anchor_fallback
        self._check_choices(algo, rescale)
        self.spec = load(spec_name)
        if env_id != self.spec.env_id:
            raise SdabError(f"spec {self.spec.name!r} is for {self.spec.env_id}, not {env_id}")
        self.env_id, self.algo, self.rescale, self.seed = env_id, algo, rescale, seed
        self.method = None if rescale == "none" else rescale
        self.overrides = dict(overrides or {})
        if hyperparams_file is not None and not str(hyperparams_file):  # '' is a typo, not "no file"
            raise SdabError("--hyperparams: an empty path is not a hyperparameter file")
        self.hyperparams_file = Path(hyperparams_file) if hyperparams_file is not None else None
        self._base, self.profile, self.profile_note = self._base_hyperparameters(profile)
        self.steps = _step_budget(steps, self._base.get("n_timesteps"))
        for name, value in (("--eval-every", eval_every), ("--checkpoint-every", checkpoint_every)):
            if value < 0:
                raise SdabError(f"{name} must be >= 0, got {value}")
        if eval_episodes < 1:
            raise SdabError(f"--eval-episodes must be >= 1, got {eval_episodes}")
        check_seed(seed)
        self.stem = Path(out) if out else default_stem(env_id, self.spec.name, algo, rescale, seed)
        for suffix in (".zip", ".json", ".eval.jsonl"):  # SB3 would save to "<dir>_2" and say nothing
            if self.stem.with_suffix(suffix).is_dir():
                raise SdabError(
                    f"--out {out}: {self.stem.with_suffix(suffix)} is a directory; give the agent's file stem"
                )
        self.eval_every, self.eval_episodes = eval_every, eval_episodes
        self.checkpoint_every = checkpoint_every
        self.anchor_fallback, self.progress_bar, self.threads = anchor_fallback, progress_bar, threads
        self.runs_dir = Path(runs_dir) if runs_dir is not None else RUNS_DIR
        self.run_dir = run_dir_for(self.stem, self.runs_dir)
        self.eval_log = self.stem.with_suffix(".eval.jsonl")

    def _check_choices(self, algo: str, rescale: str) -> None:
        if algo not in BOUNDED_ALGOS + BASELINE_ALGOS:
            raise SdabError(f"unknown algorithm {algo!r}; choose one of {', '.join(BOUNDED_ALGOS + BASELINE_ALGOS)}")
        if rescale not in RESCALERS:
            raise SdabError(f"unknown rescaler {rescale!r}; choose one of {', '.join(RESCALERS)}")
        if algo in BOUNDED_ALGOS and rescale == "clip" and not self.options.allow_bounded_clip:
            raise SdabError(
                f"{algo} needs a bijective rescaler (lin, pwl or hyp); use sac/td3 for 'clip', "
                "or --allow-bounded-clip for the reference implementation's bsac + clip baseline"
            )
        if algo in BOUNDED_ALGOS and rescale == "none":
            raise SdabError(f"{algo} needs a bijective rescaler (lin, pwl or hyp); use sac/td3 for 'none'")
        if algo in BASELINE_ALGOS and rescale not in ("none", "clip"):
            raise SdabError(f"{algo} is the unconstrained baseline: use --rescale none or clip, or bsac/btd3")
        if self.anchor_fallback_arg not in (None, "clip"):
            raise SdabError(f"anchor_fallback must be None or 'clip', got {self.anchor_fallback_arg!r}")
        if self.options.eval_action not in ("mode", "mean"):
            raise SdabError(f"eval_action must be 'mode' or 'mean', got {self.options.eval_action!r}")
        if self.options.eval_action == "mean" and algo != "bsac":
            raise SdabError("--eval-action mean is the truncated normal's mean: bsac only")

    def _base_hyperparameters(self, profile: str) -> tuple[dict, str, str | None]:
        from sdab_verify.algos import resolve_hyperparams
        from sdab_verify.zoo import load_zoo_hyperparams

        if self.hyperparams_file is None:
            return resolve_hyperparams(self.env_id, self.algo, profile)
        params, file_options = load_zoo_hyperparams(self.hyperparams_file, self.env_id)
        if file_options.get("norm_reward"):
            self.options = dataclasses.replace(self.options, norm_reward=True)
        return params, f"file:{self.hyperparams_file.name}", None

    # -- pieces ------------------------------------------------------------------------------
    def make_env(self, seed: int) -> Any:
        import gymnasium as gym

        from sdab_verify.wrappers import make_env

        try:
            env = make_env(self.spec, self.method, monitor=True, anchor_fallback=self.anchor_fallback)
        except (ValueError, gym.error.Error) as err:  # no Box action space of the spec's shape, unknown id
            raise SdabError(f"cannot train on {self.env_id}: {str(err).splitlines()[0]}") from None
        env = EpisodeOutcomes(env, self.env_id)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        return env

    def requested_hyperparameters(self) -> dict:
        """Profile (or file), options and ``--set`` overrides, before the budget clamps (a run's identity)."""
        params = dict(self._base)
        if self.options.update_per_episode:
            params.update(train_freq=[1, "episode"], gradient_steps=-1)
        params.update(self.overrides)
        return params

    def hyperparameters(self) -> dict:
        """The constructor arguments: :meth:`requested_hyperparameters` with the budget clamps."""
        params = self.requested_hyperparameters()
        params["learning_starts"] = min(int(params.get("learning_starts", 100)), max(self.steps // 5, 1))
        params["buffer_size"] = min(int(params.get("buffer_size", self.steps)), self.steps)
        return params

    def log_eval(self, model: Any, timesteps: int) -> dict:

        env = self.make_env(self.seed + 10_000)
        try:
            record = evaluate(model, env, self.eval_episodes, self.seed + 10_000, self.env_id, self.options.eval_action)
        finally:
            env.close()  # one env per evaluation: highway-env holds its road and any viewer until closed
        train_stats = self.train_monitor()
        record.update(
            {
                "timesteps": timesteps,
                "wall_s": round(time.time() - self._t0, 1),
                "train_monitor_steps": train_stats.steps,
                "train_monitor_violations": train_stats.violations,
                "train_crashes": self._train_env.outcomes.get("crash", 0),
            }
        )
        lines = self.eval_log.read_text() if self.eval_log.exists() else ""
        write_text_atomic(self.eval_log, lines + json.dumps(record) + "\n")
        self.evals.append(record)
        return record

    def _logged_evaluation(self, timesteps: int) -> dict | None:
        """The eval log's record at ``timesteps`` (a session killed after its final evaluation and
        checkpoint, before the metadata): the final evaluation, not evaluated a second time (a log
        with one timestep twice is unreadable to ``sdab report``)."""
        if not self.eval_log.exists():
            return None
        for line in reversed(self.eval_log.read_text().splitlines()):
            try:
                record = json.loads(line)
            except ValueError:
                continue
            if isinstance(record, dict) and record.get("timesteps") == timesteps:
                return record
        return None

    def _drop_lost_evaluations(self, timesteps: int) -> None:
        """A resumed run: drop the log's records past the checkpoint (a model that no longer exists)."""
        kept = []
        for line in self.eval_log.read_text().splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue  # a line torn by an older, non-atomic write
            if (
                isinstance(record, dict)
                and isinstance(record.get("timesteps"), int)
                and record["timesteps"] <= timesteps
            ):
                kept.append(line + "\n")
        write_text_atomic(self.eval_log, "".join(kept))

    def write_progress(self, timesteps: int, state: str) -> None:
        """``run_dir/progress.json``: how far this run is (read by ``sdab campaign``)."""
        write_json_atomic(
            self.run_dir / "progress.json",
            {
                "state": state,
                "timesteps": int(timesteps),
                "total": self.steps,
                "pid": os.getpid(),
                "updated": time.time(),
                "stem": str(self.stem),
            },
        )

    def checkpoint(self, model: Any) -> None:
        self.require_finite(model)  # a diverged model never replaces the last good checkpoint
        self.run_dir.mkdir(parents=True, exist_ok=True)
        # The run's state (monitor counts, outcomes, resumes) travels inside the model's zip, so it
        # always describes exactly the steps the model was trained for.
        model.sdab_run_state = self._run_state()
        try:
            # each file atomically: a session killed mid-checkpoint must leave a checkpoint that resumes
            save_atomic(self.run_dir / "checkpoint.zip", model.save)
        finally:
            del model.sdab_run_state
        if hasattr(model, "save_replay_buffer"):
            save_atomic(self.run_dir / "replay_buffer.pkl", model.save_replay_buffer)
        if self.options.norm_reward:
            save_atomic(self.run_dir / "vecnormalize.pkl", lambda tmp: model.get_env().save(str(tmp)))
        write_json_atomic(self.run_dir / "checkpoint.json", {"timesteps": int(model.num_timesteps), **self.identity()})

    def _run_state(self) -> dict:
        from sdab_verify.wrappers import find_monitor

        stats = self._prior_monitor.merge(find_monitor(self._train_env).stats)
        counts = {f.name: getattr(stats, f.name) for f in dataclasses.fields(stats) if f.name != "first_violations"}
        outcomes = dict(self._prior_outcomes)
        for key, n in self._train_env.outcomes.items():
            outcomes[key] = outcomes.get(key, 0) + n
        return {"monitor": counts, "outcomes": outcomes, "resumed_at": list(self._resumed_at)}

    def _restore_run_state(self, model: Any) -> None:
        from sdab_verify.wrappers import MonitorStats

        state = model.__dict__.pop("sdab_run_state", None)
        if state is None:  # a checkpoint of an older layout: its sessions' counts were not kept
            self._prior_monitor_missing = True
            return
        self._prior_monitor = MonitorStats(**state["monitor"])
        self._prior_outcomes = dict(state["outcomes"])
        self._resumed_at = [*state["resumed_at"]]

    def train_monitor(self) -> Any:
        """The monitor's stats over every session of this run (earlier sessions from the checkpoint)."""
        from sdab_verify.wrappers import find_monitor

        return self._prior_monitor.merge(find_monitor(self._train_env).stats)

    def require_finite(self, model: Any) -> None:
        """Raise (one line, exit 1) if any weight of ``model`` is NaN or infinite: training diverged."""
        bad = non_finite_parameter(model)
        if bad is None:
            return
        t = int(model.num_timesteps)
        self.write_progress(t, "diverged")
        kept = self.run_dir / "checkpoint.zip"
        last = f"the last good checkpoint is kept in {self.run_dir}" if kept.exists() else "no checkpoint was written"
        raise SdabError(
            f"training diverged by step {t}: non-finite weights ({bad}); {self.stem.with_suffix('.zip')} "
            f"was not saved; {last} (try a lower learning_rate)",
            exit_code=1,
        )

    def identity(self) -> dict:
        """What a checkpoint must match to be resumed by this run."""
        ident = {
            "env_id": self.env_id,
            "spec_hash": self.spec.content_hash,
            "spec_built_hash": self.spec.built_hash,
            "algo": self.algo,
            "rescale": self.rescale,
            "seed": self.seed,
            "stem": str(self.stem),
            "stem_abs": str(self.stem.resolve()),
            "anchor_fallback": self.anchor_fallback,
            "profile": self.profile,
            "hyperparameters": json.loads(json.dumps(self.requested_hyperparameters(), default=repr)),
            "env_versions": env_versions(self.env_id),
            "rescaler_fingerprint": rescaler_fingerprint(self.method, self.anchor_fallback),
        }
        if self.options.nondefault():
            ident["options"] = self.options.nondefault()
        return ident

    def _differences(self, saved: dict) -> list[str]:
        """The identity keys in which checkpoint record ``saved`` is another run (empty: the same run)."""
        mine = self.identity()
        for key in LATER_IDENTITY_KEYS:  # older checkpoints did not record these: compared where present
            if key not in saved:
                mine.pop(key)
        differ = [k for k in mine if k not in ("stem", "stem_abs", "options") and saved.get(k) != mine[k]]
        if saved.get("options", {}) != mine.get("options", {}):
            differ.append("options")
        if "stem_abs" in saved:
            same_stem = saved["stem_abs"] == mine["stem_abs"]
        else:  # older checkpoints: a relative stem was relative to the folder holding runs/ (the command's cwd)
            theirs = Path(saved.get("stem", ""))
            base = self.runs_dir.resolve().parent
            same_stem = (theirs if theirs.is_absolute() else base / theirs).resolve() == self.stem.resolve()
        return differ + ([] if same_stem else ["stem"])

    def _training_env(self, env: Any, resume: bool) -> Any:
        if not self.options.norm_reward:
            return env
        from stable_baselines3.common.monitor import Monitor
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        venv = DummyVecEnv([lambda: Monitor(env)])
        stats = self.run_dir / "vecnormalize.pkl"
        if resume and stats.exists():
            return VecNormalize.load(str(stats), venv)  # our own checkpoint: trusted
        return VecNormalize(
            venv, norm_obs=False, norm_reward=True, gamma=float(self.hyperparameters().get("gamma", 0.99))
        )

    def _resume_or_new(self, env: Any) -> Any:
        from sdab_verify.algos import ALGOS, make_algo

        ckpt = self.run_dir / "checkpoint.zip"
        if ckpt.exists():
            saved = self._checkpoint_record()
            differ = self._differences(saved)
            if differ:
                theirs = {k: saved.get(k) for k in differ if k not in ("hyperparameters", "stem")}
                raise SdabError(
                    f"checkpoint {ckpt} belongs to another run (it differs in {', '.join(differ)}: {theirs}); "
                    f"delete {self.run_dir} or choose another --out"
                )
            model = self._load_checkpoint(ALGOS[self.algo], ckpt, env)
            self._restore_run_state(model)
            self._resumed_at.append(int(model.num_timesteps))
            print(f"resuming {self.stem.name} from {model.num_timesteps} steps", flush=True)
            return model
        return make_algo(self.algo, self._training_env(env, resume=False), self.seed, self.hyperparameters())

    def _checkpoint_record(self) -> dict:
        record = self.run_dir / "checkpoint.json"
        try:
            saved = json.loads(record.read_text())
        except (OSError, ValueError) as err:
            raise self._corrupt(f"{record.name}: {type(err).__name__}") from None
        if not isinstance(saved, dict):
            raise self._corrupt(f"{record.name} is not a JSON object")
        return saved

    def _load_checkpoint(self, algo_class: type, ckpt: Path, env: Any) -> Any:
        """Our own checkpoint from an interrupted run of this command: trusted, SB3's loaders."""
        part = ckpt.name
        try:
            model = algo_class.load(ckpt, env=self._training_env(env, resume=True), seed=self.seed)
            buffer = self.run_dir / "replay_buffer.pkl"
            if buffer.exists():
                part = buffer.name
                model.load_replay_buffer(buffer)
        except Exception as err:  # noqa: BLE001 -- zip, pickle, torch and SB3 each raise their own
            raise self._corrupt(
                f"{part}: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
            ) from None
        return model

    def _corrupt(self, what: str) -> SdabError:
        return SdabError(
            f"checkpoint in {self.run_dir} cannot be resumed ({what}); delete {self.run_dir} to start over"
        )

    def _lock(self) -> Any:
        """An exclusive lock on the run folder (released when the process ends, even when killed)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        handle = open(self.run_dir / "lock", "w")  # noqa: SIM115 -- held for the whole run
        for attempt in range(20):  # a status probe (sdab campaign --plan) holds it for microseconds
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return handle
            except BlockingIOError:
                time.sleep(0.1 * (attempt < 19))
        handle.close()
        raise SdabError(f"{self.stem} is being trained by another process (lock {self.run_dir / 'lock'})")

    # -- the run -----------------------------------------------------------------------------
    def run(self) -> dict:
        import torch

        # small networks: one thread is faster than two fighting over 2 shared cores
        torch.set_num_threads(self.threads)
        require_writable(self.stem.parent, "--out")  # before hours of training, not at the first save
        require_writable(self.run_dir, "--runs-dir")
        lock = self._lock()
        try:
            return self._run()
        finally:
            lock.close()

    def _run(self) -> dict:
        from sdab_verify.wrappers import MonitorStats

        self._t0 = time.time()
        self.evals: list[dict] = []
        self._prior_monitor, self._prior_outcomes, self._resumed_at = MonitorStats(), {}, []
        self._prior_monitor_missing = False
        env = self._train_env = self.make_env(self.seed)
        model = self._resume_or_new(env)
        if model.num_timesteps == 0 and self.eval_log.exists():
            self.eval_log.unlink()  # a fresh run starts a fresh log
        elif self.eval_log.exists():
            self._drop_lost_evaluations(model.num_timesteps)
        self.write_progress(model.num_timesteps, "running")
        if model.num_timesteps == 0 and self.eval_every:
            self.log_eval(model, 0)
        remaining = self.steps - model.num_timesteps
        if remaining > 0:
            try:
                model.learn(
                    total_timesteps=remaining,
                    callback=_callback(self),
                    reset_num_timesteps=False,
                    progress_bar=self.progress_bar,
                )
            except Exception:
                # a NaN actor makes torch's distributions raise their own (multi-line) ValueError
                self.require_finite(model)
                raise
        self.require_finite(model)
        last = self.evals[-1] if self.evals else self._logged_evaluation(model.num_timesteps)
        final = last if last and last["timesteps"] == model.num_timesteps else self.log_eval(model, model.num_timesteps)
        self.stem.parent.mkdir(parents=True, exist_ok=True)
        save_atomic(self.stem.with_suffix(".zip"), model.save)
        meta = self.metadata(model, final)
        write_json_atomic(self.stem.with_suffix(".json"), meta)
        self.write_progress(model.num_timesteps, "finished")
        return meta

    def metadata(self, model: Any, final: dict) -> dict:
        used = self.hyperparameters()
        # the budget clamps of the session that built the model (a resumed model keeps its own)
        used.update(learning_starts=int(model.learning_starts), buffer_size=int(model.buffer_size))
        params = {
            k: (v if isinstance(v, (int, float, str, bool, type(None), list, dict)) else repr(v))
            for k, v in used.items()
        }
        outcomes = dict(self._prior_outcomes)
        for key, n in self._train_env.outcomes.items():
            outcomes[key] = outcomes.get(key, 0) + n
        return {
            "format": "sdab-agent/1",
            "env_id": self.env_id,
            "spec": self.spec.name,
            "spec_hash": self.spec.content_hash,
            "spec_built_hash": self.spec.built_hash,
            "algo": self.algo,
            "rescale": self.rescale,
            "enforced": self.method is not None,
            "anchor_fallback": self.anchor_fallback,
            "seed": self.seed,
            "steps": int(model.num_timesteps),
            "resumed_at": list(self._resumed_at),
            "profile": self.profile,
            "profile_note": self.profile_note,
            "hyperparameters": params,
            "options": dataclasses.asdict(self.options),
            "versions": versions(),
            "train_monitor": monitor_counts(self.train_monitor()),
            # an older checkpoint's sessions were not counted: say so rather than under-count silently
            "train_monitor_complete": not self._prior_monitor_missing,
            "train_outcomes": outcomes,
            "final_eval": final,
            "eval_log": self.eval_log.name,
            "model": self.stem.with_suffix(".zip").name,
        }


def train(
    env_id: str, spec: Spec | str, algo: str, rescale: str, steps: int | None, seed: int = 0, **kwargs: Any
) -> dict:
    """Train one agent (see :class:`TrainRun`); returns its metadata."""
    return TrainRun(env_id, spec, algo, rescale, steps, seed, **kwargs).run()


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``sdab train [ENV] --env ENV --spec SPEC --algo ALGO [--steps N] ...`` (the CLI's formatter shows defaults)."""
    from sdab_verify.algos import PROFILE_NAMES

    parser.add_argument(
        "env_positional",
        nargs="?",
        default=None,
        metavar="ENV",
        help="gymnasium id (the same as --env; kept for older command lines)",
    )
    parser.add_argument(
        "--env",
        default=None,
        help="gymnasium id with a Box action space, e.g. Pendulum-v1, LunarLander-v3, sdab/Highway-v0",
    )
    parser.add_argument("--spec", required=True, help="bound spec: shipped name or path/to/spec.py[:NAME]")
    parser.add_argument(
        "--algo",
        required=True,
        choices=BOUNDED_ALGOS + BASELINE_ALGOS,
        help="bsac/btd3 (bounded) or sac/td3 (unconstrained baselines)",
    )
    parser.add_argument(
        "--rescale", default=None, choices=RESCALERS, help="rescaler (default: lin for bsac/btd3, none for sac/td3)"
    )
    parser.add_argument(
        "--steps", default=None, help="environment steps, e.g. 50000 or 5e4 (default: the hyperparameters' n_timesteps)"
    )
    parser.add_argument("--seed", type=cli_seed, default=0, help="seed of the algorithm, the env and the evaluations")
    parser.add_argument(
        "--out",
        default=None,
        help="output path stem (default reports/agents/<env>/<spec>/<algo>_<rescale>_seed<S>, "
        "relative to the current directory)",
    )
    parser.add_argument(
        "--runs-dir", default=str(RUNS_DIR), help="checkpoint folders go here (relative to the current directory)"
    )
    parser.add_argument(
        "--profile",
        default="cpu",
        choices=PROFILE_NAMES,
        help="hyperparameters: paper Tables 1-2, the smaller CPU budget, or generic (any env; "
        "used with a note where the env has no tuned profile)",
    )
    parser.add_argument(
        "--hyperparams",
        default=None,
        metavar="FILE.yml",
        help="rl-zoo3 hyperparameter file; its entry for the env replaces --profile",
    )
    parser.add_argument("--eval-every", type=int, default=0, help="steps between evaluations (0: only at the end)")
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation")
    parser.add_argument("--checkpoint-every", type=int, default=0, help="steps between checkpoints (0: none)")
    parser.add_argument(
        "--anchor-fallback",
        default=None,
        choices=("clip",),
        help="pwl/hyp: move the anchor into [a_L, a_U] where the spec's is infeasible",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="override a hyperparameter, e.g. --set learning_rate=0.001 (repeatable)",
    )
    parser.add_argument(
        "--norm-reward",
        action="store_true",
        help="train on VecNormalize(norm_obs=False, norm_reward=True) rewards (reference code)",
    )
    parser.add_argument(
        "--update-per-episode",
        action="store_true",
        help='train_freq=(1, "episode"), gradient_steps=-1 (the reference code\'s SAC)',
    )
    parser.add_argument(
        "--eval-action",
        default="mode",
        choices=("mode", "mean"),
        help="evaluate with the deployed action (mode) or the truncated normal's mean (bsac)",
    )
    parser.add_argument(
        "--allow-bounded-clip",
        action="store_true",
        help="allow bsac/btd3 with --rescale clip (the reference code's clip baseline)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_steps(text: str | int | float | None) -> int | None:
    """``"5e4"`` -> 50000; a positive whole number, as ``certify --budget 1e6`` accepts.

    >>> parse_steps("1e4"), parse_steps("300"), parse_steps(None)
    (10000, 300, None)
    """
    if text is None:
        return None
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise SdabError(f"--steps must be a number such as 50000 or 5e4, got {text!r}") from None
    if not (value.is_integer() and 0 < value < 2**53):
        raise SdabError(f"--steps must be a positive whole number, got {text!r}")
    return int(value)


def _step_budget(steps: Any, n_timesteps: Any) -> int:
    """``steps`` (else the hyperparameters' ``n_timesteps``) as a whole number in [1, 2**53)."""
    value, what = (steps, "--steps") if steps is not None else (n_timesteps, "the hyperparameters' n_timesteps")
    if value is None:
        raise SdabError("--steps must be positive (the hyperparameters give no n_timesteps)")
    real = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if not (real and math.isfinite(value) and float(value).is_integer() and 0 < value < 2**53):
        raise SdabError(f"{what} must be a positive whole number below 2**53, got {value!r}")
    return int(value)


def _env_argument(args: argparse.Namespace) -> str:
    given = {e for e in (args.env_positional, args.env) if e}
    if len(given) > 1:
        raise SdabError(f"two environments given: {args.env_positional!r} and --env {args.env!r}")
    if not given:
        raise SdabError("no environment: give --env ID (e.g. --env Pendulum-v1)")
    return given.pop()


def _overrides(items: list[str]) -> dict[str, Any]:
    overrides = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            raise SdabError(f'--set {item!r}: value must be JSON (e.g. 0.001, [64, 64], "auto")') from None
    return overrides


def run_cli(args: argparse.Namespace) -> int:
    env_id = _env_argument(args)
    rescale = args.rescale or ("lin" if args.algo in BOUNDED_ALGOS else "none")
    options = TrainOptions(
        norm_reward=args.norm_reward,
        update_per_episode=args.update_per_episode,
        eval_action=args.eval_action,
        allow_bounded_clip=args.allow_bounded_clip,
    )
    run = TrainRun(
        env_id,
        args.spec,
        args.algo,
        rescale,
        parse_steps(args.steps),
        args.seed,
        out=args.out,
        profile=args.profile,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        checkpoint_every=args.checkpoint_every,
        anchor_fallback=args.anchor_fallback,
        overrides=_overrides(args.set),
        progress_bar=not args.no_progress,
        hyperparams_file=args.hyperparams,
        options=options,
        runs_dir=args.runs_dir,
    )
    if run.profile_note:
        print(f"note: {run.profile_note}", flush=True)
    meta = run.run()
    final = meta["final_eval"]
    print(
        f"trained {meta['algo']} ({meta['rescale']}) on {meta['env_id']} / {meta['spec']} for {meta['steps']} steps: "
        f"mean return {final['mean_return']:.1f}, monitor violations train {meta['train_monitor']['violations']} "
        f"eval {final['monitor_violations']}"
    )
    print(f"model: {run.stem.with_suffix('.zip')}")
    return 0


# --------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------
def bench_train(env_steps: int = 4000, train_steps: int = 1000) -> dict:
    """``sdab bench train`` (:func:`sdab_verify.train_bench.bench_train`)."""
    from sdab_verify.train_bench import bench_train as run

    return run(env_steps, train_steps)
