"""``sdab train``: train a bounded (bsac, btd3) or baseline (sac, td3) agent, resumably.

Layout of one run, for ``--out STEM`` (default ``reports/agents/<env>/<spec>/<algo>_<rescale>_seed<S>``):

* ``STEM.zip``        the final model (Stable-Baselines3 format),
* ``STEM.json``       metadata: spec name and content hash, rescaler, algorithm, hyperparameters,
                      steps, seed, package versions, the monitor's counts during training,
* ``STEM.eval.jsonl`` one line per periodic evaluation (return, crash/astray fractions for the
                      lunar lander, the independent monitor's violations),
* ``runs/<STEM name>/`` (outside git) checkpoints -- an interrupted run resumes from the last one.

Bounded agents train on the enforcement wrapper (normalized actions, paper §3), with the monitor
directly around the raw env, so the random warm-up actions are enforced and checked too.
Unconstrained baselines (``--rescale none``) train on the raw action space, monitored: the monitor
counts how often they would leave the bounds.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.atomic import write_json_atomic, write_text_atomic
from sdab_verify.errors import SdabError

BOUNDED_ALGOS = ("bsac", "btd3")
BASELINE_ALGOS = ("sac", "td3")
RESCALERS = ("lin", "pwl", "hyp", "clip", "none")
ENV_SHORT = {"Pendulum-v1": "pendulum", "LunarLander-v3": "lunar", "sdab/Highway-v0": "highway"}
RUNS_DIR = Path("runs")


def default_stem(env_id: str, spec_name: str, algo: str, rescale: str, seed: int) -> Path:
    short = ENV_SHORT.get(env_id, env_id.replace("/", "-").lower())
    return Path("reports/agents") / short / spec_name / f"{algo}_{rescale}_seed{seed}"


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    import sdab_verify

    return {"sdab_verify": sdab_verify.__version__, "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gymnasium.__version__, "torch": torch.__version__, "numpy": np.__version__}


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


def evaluate(model: Any, env: Any, episodes: int, seed: int, env_id: str) -> dict:
    """Deterministic evaluation: mean/std return, length, outcome fractions, monitor counts."""
    from sdab_verify.wrappers import find_monitor

    returns, lengths, outcomes = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done, total, length = False, 0.0, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total, length, done = total + float(reward), length + 1, terminated or truncated
        returns.append(total)
        lengths.append(length)
        outcomes.append(episode_outcome(env_id, obs, float(reward), terminated, info))
    stats = find_monitor(env).stats
    fractions = {o: outcomes.count(o) / episodes for o in sorted(set(outcomes))}
    return {"mean_return": float(np.mean(returns)), "std_return": float(np.std(returns)),
            "mean_length": float(np.mean(lengths)), "outcomes": fractions,
            "crashes": outcomes.count("crash"), "monitor_steps": stats.steps,
            "monitor_violations": stats.violations}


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


def _callback(run: "TrainRun") -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class EvalAndCheckpoint(BaseCallback):
        """Periodic evaluation (appended to the eval log) and checkpoints (model + replay buffer)."""

        def _on_step(self) -> bool:
            t = self.num_timesteps
            if run.eval_every and t % run.eval_every == 0:
                run.log_eval(self.model, t)
            if run.checkpoint_every and t % run.checkpoint_every == 0:
                run.checkpoint(self.model)
            return True

    return EvalAndCheckpoint()


class TrainRun:
    """One training run: environments, algorithm, evaluation log, checkpoints, metadata.

    :param env_id: gymnasium id (must be the spec's environment).
    :param spec_name: bound spec name or path (``sdab_verify.spec.load``).
    :param algo: ``bsac``, ``btd3``, ``sac`` or ``td3``.
    :param rescale: ``lin``/``pwl``/``hyp`` (bounded algos), ``clip`` or ``none`` (baselines).
    :param steps: total environment steps.
    :param seed: RNG seed for the algorithm, the env and the evaluations.
    :param out: path stem of the outputs (see the module docstring).
    :param profile: hyperparameter profile, ``paper`` (Tables 1-2) or ``cpu`` (smaller, stated).
    :param eval_every: steps between evaluations (0: only at the end).
    :param eval_episodes: episodes per evaluation.
    :param anchor_fallback: ``None`` or ``"clip"`` (see :class:`~sdab_verify.wrappers.BoundedActionWrapper`).
    :param overrides: hyperparameters that replace the profile's.
    """

    def __init__(self, env_id: str, spec_name: str, algo: str, rescale: str, steps: int, seed: int,
                 out: str | Path | None = None, profile: str = "cpu", eval_every: int = 0,
                 eval_episodes: int = 5, checkpoint_every: int = 0, anchor_fallback: str | None = None,
                 overrides: dict | None = None, progress_bar: bool = False, threads: int = 1) -> None:
        from sdab_verify.spec import load

        if algo not in BOUNDED_ALGOS + BASELINE_ALGOS:
            raise SdabError(f"unknown algorithm {algo!r}; choose one of {', '.join(BOUNDED_ALGOS + BASELINE_ALGOS)}")
        if rescale not in RESCALERS:
            raise SdabError(f"unknown rescaler {rescale!r}; choose one of {', '.join(RESCALERS)}")
        if algo in BOUNDED_ALGOS and rescale in ("none", "clip"):
            raise SdabError(f"{algo} needs a bijective rescaler (lin, pwl or hyp); use sac/td3 for '{rescale}'")
        if algo in BASELINE_ALGOS and rescale not in ("none", "clip"):
            raise SdabError(f"{algo} is the unconstrained baseline: use --rescale none or clip, or bsac/btd3")
        if steps <= 0:
            raise SdabError("--steps must be positive")
        self.spec = load(spec_name)
        if env_id != self.spec.env_id:
            raise SdabError(f"spec {self.spec.name!r} is for {self.spec.env_id}, not {env_id}")
        self.env_id, self.algo, self.rescale, self.steps, self.seed = env_id, algo, rescale, steps, seed
        self.method = None if rescale == "none" else rescale
        self.stem = Path(out) if out else default_stem(env_id, self.spec.name, algo, rescale, seed)
        self.profile, self.overrides = profile, dict(overrides or {})
        self.eval_every, self.eval_episodes = eval_every, eval_episodes
        self.checkpoint_every = checkpoint_every
        self.anchor_fallback, self.progress_bar, self.threads = anchor_fallback, progress_bar, threads
        # unique per output path: the same file name under two specs must not share checkpoints
        digest = hashlib.sha1(str(self.stem.resolve()).encode()).hexdigest()[:10]
        self.run_dir = RUNS_DIR / f"{self.stem.name}-{digest}"
        self.eval_log = self.stem.with_suffix(".eval.jsonl")

    # -- pieces ------------------------------------------------------------------------------
    def make_env(self, seed: int) -> Any:
        from sdab_verify.wrappers import make_env

        env = EpisodeOutcomes(make_env(self.spec, self.method, monitor=True, anchor_fallback=self.anchor_fallback),
                              self.env_id)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        return env

    def hyperparameters(self) -> dict:
        from sdab_verify.algos import hyperparams_for

        params = hyperparams_for(self.env_id, self.algo, self.profile)
        params.update(self.overrides)
        params["learning_starts"] = min(int(params.get("learning_starts", 0)), max(self.steps // 5, 1))
        params["buffer_size"] = min(int(params.get("buffer_size", self.steps)), self.steps)
        return params

    def log_eval(self, model: Any, timesteps: int) -> dict:
        from sdab_verify.wrappers import find_monitor

        record = evaluate(model, self.make_env(self.seed + 10_000), self.eval_episodes, self.seed + 10_000, self.env_id)
        train_stats = find_monitor(model.get_env().envs[0]).stats
        record.update({"timesteps": timesteps, "wall_s": round(time.time() - self._t0, 1),
                       "train_monitor_steps": train_stats.steps,
                       "train_monitor_violations": train_stats.violations,
                       "train_crashes": self._train_crashes()})
        lines = self.eval_log.read_text() if self.eval_log.exists() else ""
        write_text_atomic(self.eval_log, lines + json.dumps(record) + "\n")
        self.evals.append(record)
        return record

    def _train_crashes(self) -> int:
        return sum(e.outcomes.get("crash", 0) for e in self._train_outcomes)

    def checkpoint(self, model: Any) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        model.save(self.run_dir / "checkpoint.zip")
        if hasattr(model, "save_replay_buffer"):
            model.save_replay_buffer(self.run_dir / "replay_buffer.pkl")
        write_json_atomic(self.run_dir / "checkpoint.json", {"timesteps": int(model.num_timesteps), **self.identity()})

    def identity(self) -> dict:
        """What a checkpoint must match to be resumed by this run."""
        return {"env_id": self.env_id, "spec_hash": self.spec.content_hash, "algo": self.algo,
                "rescale": self.rescale, "seed": self.seed, "stem": str(self.stem)}

    def _resume_or_new(self, env: Any) -> Any:
        from sdab_verify.algos import ALGOS, make_algo

        ckpt = self.run_dir / "checkpoint.zip"
        if ckpt.exists():
            saved = json.loads((self.run_dir / "checkpoint.json").read_text())
            theirs = {k: saved.get(k) for k in self.identity()}
            if theirs != self.identity():
                raise SdabError(f"checkpoint {ckpt} belongs to another run ({theirs}); delete {self.run_dir} "
                                "or choose another --out")
            # our own checkpoint from an interrupted run of this command: trusted, SB3's loader
            model = ALGOS[self.algo].load(ckpt, env=env, seed=self.seed)
            buffer = self.run_dir / "replay_buffer.pkl"
            if buffer.exists():
                model.load_replay_buffer(buffer)
            print(f"resuming {self.stem.name} from {model.num_timesteps} steps")
            return model
        return make_algo(self.algo, env, self.seed, self.hyperparameters())

    # -- the run -----------------------------------------------------------------------------
    def run(self) -> dict:
        from stable_baselines3.common.monitor import Monitor  # noqa: F401 -- SB3 wraps envs itself

        import torch

        from sdab_verify.wrappers import find_monitor

        # small networks: one thread is faster than two fighting over 2 shared cores
        torch.set_num_threads(self.threads)
        self._t0 = time.time()
        self.evals: list[dict] = []
        env = self.make_env(self.seed)
        self._train_outcomes = [env]
        model = self._resume_or_new(env)
        if model.num_timesteps == 0 and self.eval_log.exists():
            self.eval_log.unlink()  # a fresh run starts a fresh log
        if model.num_timesteps == 0 and self.eval_every:
            self.log_eval(model, 0)
        remaining = self.steps - model.num_timesteps
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=_callback(self), reset_num_timesteps=False,
                        progress_bar=self.progress_bar)
        final = self.log_eval(model, model.num_timesteps) if not self.evals or self.evals[-1]["timesteps"] != model.num_timesteps else self.evals[-1]
        self.stem.parent.mkdir(parents=True, exist_ok=True)
        model.save(self.stem.with_suffix(".zip"))
        stats = find_monitor(model.get_env().envs[0]).stats
        meta = self.metadata(model, stats, final)
        write_json_atomic(self.stem.with_suffix(".json"), meta)
        return meta

    def metadata(self, model: Any, stats: Any, final: dict) -> dict:
        params = {k: (v if isinstance(v, (int, float, str, bool, type(None), list, dict)) else repr(v))
                  for k, v in self.hyperparameters().items()}
        return {
            "format": "sdab-agent/1", "env_id": self.env_id, "spec": self.spec.name,
            "spec_hash": self.spec.content_hash, "algo": self.algo, "rescale": self.rescale,
            "anchor_fallback": self.anchor_fallback, "seed": self.seed, "steps": int(model.num_timesteps),
            "profile": self.profile, "hyperparameters": params, "versions": _versions(),
            "train_monitor": {"steps": stats.steps, "violations": stats.violations, "episodes": stats.episodes,
                              # None: no step seen (JSON has no -inf)
                              "worst_margin": [m if np.isfinite(m) else None for m in stats.worst_margin]},
            "train_outcomes": dict(self._train_outcomes[0].outcomes),
            "final_eval": final, "eval_log": self.eval_log.name,
            "model": self.stem.with_suffix(".zip").name,
        }


def train(env_id: str, spec: str, algo: str, rescale: str, steps: int, seed: int = 0, **kwargs: Any) -> dict:
    """Train one agent (see :class:`TrainRun`); returns its metadata."""
    return TrainRun(env_id, spec, algo, rescale, steps, seed, **kwargs).run()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("env", help="gymnasium id, e.g. Pendulum-v1, LunarLander-v3, sdab/Highway-v0")
    parser.add_argument("--spec", required=True, help="bound spec name or path.py:NAME")
    parser.add_argument("--algo", required=True, choices=BOUNDED_ALGOS + BASELINE_ALGOS)
    parser.add_argument("--rescale", default=None, choices=RESCALERS,
                        help="rescaler (default: lin for bsac/btd3, none for sac/td3)")
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="output path stem (default reports/agents/<env>/<spec>/...)")
    parser.add_argument("--profile", default="cpu", choices=("cpu", "paper"),
                        help="hyperparameters: paper Tables 1-2, or the smaller CPU budget profile")
    parser.add_argument("--eval-every", type=int, default=0, help="steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--checkpoint-every", type=int, default=0)
    parser.add_argument("--anchor-fallback", default=None, choices=("clip",),
                        help="pwl/hyp: move the anchor into [a_L, a_U] where the spec's is infeasible")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                        help="override a hyperparameter, e.g. --set learning_rate=0.001")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_cli(args: argparse.Namespace) -> int:
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            raise SdabError(f"--set {item!r}: value must be JSON (e.g. 0.001, [64, 64], \"auto\")") from None
    rescale = args.rescale or ("lin" if args.algo in BOUNDED_ALGOS else "none")
    meta = train(args.env, args.spec, args.algo, rescale, args.steps, args.seed, out=args.out,
                 profile=args.profile, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                 checkpoint_every=args.checkpoint_every, anchor_fallback=args.anchor_fallback,
                 overrides=overrides, progress_bar=not args.no_progress)
    final = meta["final_eval"]
    print(f"trained {meta['algo']} ({meta['rescale']}) on {meta['env_id']} / {meta['spec']} for {meta['steps']} steps: "
          f"mean return {final['mean_return']:.1f}, monitor violations train {meta['train_monitor']['violations']} "
          f"eval {final['monitor_violations']}")
    print(f"model: {Path(args.out or default_stem(args.env, meta['spec'], args.algo, rescale, args.seed)).with_suffix('.zip')}")
    return 0


def _env_steps_per_s(makers: dict[str, Any], steps: int, rounds: int = 5, seed: int = 0) -> dict[str, float]:
    """Steps/s of each env, measured interleaved: ``rounds`` rounds of ``steps`` steps per env, the
    envs taking turns, best round kept (so a burst of load on a shared machine hits one round of
    one env, not a whole column)."""
    envs, actions, best = {}, {}, {}
    for name, make in makers.items():
        env = envs[name] = make()
        env.reset(seed=seed)
        env.action_space.seed(seed)
        actions[name] = [env.action_space.sample() for _ in range(256)]
    for _ in range(rounds):
        for name, env in envs.items():
            acts = actions[name]
            start = time.perf_counter()
            for t in range(steps):
                _, _, term, trunc, _ = env.step(acts[t % 256])
                if term or trunc:
                    env.reset()
            best[name] = max(best.get(name, 0.0), steps / (time.perf_counter() - start))
    for env in envs.values():
        env.close()
    return best


def bench_train(env_steps: int = 4000, train_steps: int = 1000) -> dict:
    """`sdab bench train`: env steps/s raw vs wrapped (enforcement, enforcement + monitor) and the
    training steps/s of bsac vs sac and btd3 vs td3 (:func:`sdab_verify.algos.bench_algos`), same run."""
    import gymnasium as gym

    from sdab_verify.algos import bench_algos
    from sdab_verify.spec import load
    from sdab_verify.wrappers import make_env

    rows = []
    variants = (("wrapped lin", "lin", False), ("wrapped pwl", "pwl", False), ("wrapped hyp", "hyp", False),
                ("wrapped lin + monitor", "lin", True))
    for env_id, spec_name in (("Pendulum-v1", "pendulum-stabilize"), ("LunarLander-v3", "lunar-stabilize")):
        spec = load(spec_name)
        makers = {"raw": lambda: gym.make(env_id, **spec.env_kwargs)}
        for label, method, monitor in variants:
            fallback = "clip" if method in ("pwl", "hyp") else None
            makers[label] = (lambda m=method, mon=monitor, fb=fallback:
                             make_env(spec, m, monitor=mon, anchor_fallback=fb))
        rates = _env_steps_per_s(makers, env_steps)
        raw = rates["raw"]
        for label, _, _ in variants:
            wrapped = rates[label]
            rows.append({"what": f"{env_id} {label}", "raw_steps_per_s": raw, "steps_per_s": wrapped,
                         "ratio": wrapped / raw, "overhead_us_per_step": 1e6 * (1 / wrapped - 1 / raw)})
    algos = bench_algos(steps=train_steps)
    for r in algos["ratios"]:
        rows.append({"what": f"training {r['name']}", "raw_steps_per_s": "", "steps_per_s": "",
                     "ratio": r["value"], "overhead_us_per_step": ""})
    for r in algos["rows"]:
        rows.append({"what": f"training {r['algo']} steps/s", "raw_steps_per_s": "", "steps_per_s": r["steps_per_s"],
                     "ratio": "", "overhead_us_per_step": ""})
    notes = ("Env rows: random actions, raw = gymnasium.make alone; the wrapper evaluates the spec and "
             "rescales every step (pwl/hyp with anchor_fallback=clip); raw and wrapped envs take turns, "
             f"5 rounds of {env_steps} steps each, best round per env. Training rows: "
             f"{algos.get('settings', {})}. Targets (issue 4): bsac/sac >= 0.9; wrapper overhead <= 20 us/step "
             "on Pendulum.")
    return {"rows": rows, "notes": notes}
