"""Certify one policy in one environment: the building block of the pytest plugin.

:func:`certify_policy` runs the fuzz search in-process (hypothesis, seeded, the example database
under ``output_dir``) until about ``steps`` executed steps or a failure, shrinks and saves the
failure, and returns a check entry in the certificate's format. A run with 0 executed steps
fails ("no evidence"), e.g. a policy whose every action the wrapper refuses.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sdab_verify.certify.campaign import shard_seed
from sdab_verify.certify.certificate import COUNTS, sampled_entry, save_counterexample
from sdab_verify.errors import SdabError
from sdab_verify.fuzz.harness import RolloutOutcome, drop_stacks, failure_record, run_rollout
from sdab_verify.fuzz.search import search
from sdab_verify.spec import Spec

__all__ = ["certify_policy", "watch_refusals"]


def certify_policy(
    spec: str | Spec,
    policy: Any = None,
    *,
    env_factory: Callable[[], gym.Env] | None = None,
    rescale: str = "lin",
    steps: int = 2000,
    seed: int = 0,
    horizon: int = 200,
    max_envs: int = 4,
    anchor_fallback: str | None = None,
    reference_every: int = 0,
    kinds: Sequence[str] = ("adversarial", "mlp", "truncated_normal"),
    output_dir: str | os.PathLike = ".sdab",
    name: str | None = None,
) -> dict:
    """Fuzz one policy (or, with ``policy=None``, generated ones) in one environment; return its check entry.

    The building block of the pytest plugin, usable on its own. Runs hypothesis in-process until
    about ``steps`` executed steps or a failure, which is shrunk and saved under ``output_dir``
    (``counterexamples/``, ``traces/``; the example database ``hypothesis-db/`` replays it first
    next time).

    :param spec: the bound spec (name, path or loaded).
    :param policy: a callable ``obs_batch -> normalized actions``, an object with SB3's
        ``predict``, an agent ``.zip``, a :class:`~sdab_verify.strategies.Policy`, or None.
    :param env_factory: builds the raw environment (default: ``gym.make(spec.env_id)`` with
        perturbed parameters and initial states).
    :param rescale: the enforcement wrapper's rescaler.
    :param steps: executed steps to aim for.
    :param seed: hypothesis seed.
    :param horizon: the most vector-env steps per example.
    :param max_envs: the most sub-envs per example.
    :param anchor_fallback: the wrapper's option for infeasible pwl/hyp anchors.
    :param reference_every: the monitor's symbolic cross-check period (0 = off).
    :param kinds: generated policy sources when ``policy`` is None.
    :param output_dir: where counterexamples, traces and the example database go.
    :param name: the check's name (default ``fuzz-rollouts/<spec>/<rescale>``).
    :returns: the check entry (``passed``, ``steps``, ``examples``, ``p_upper_95``, ``counterexample``, ...).
    """
    from sdab_verify import strategies as sst
    from sdab_verify.spec import load

    t0 = time.perf_counter()
    spec_obj = load(spec)
    name = name or f"fuzz-rollouts/{spec_obj.name}/{rescale}"
    fixed = None if policy is None else sst.as_policy(policy)
    own_env = env_factory is not None
    strategy = sst.rollouts(
        spec,
        rescale,
        horizon=horizon,
        max_envs=max_envs,
        kinds=kinds,
        anchor_fallback=anchor_fallback,
        reference_every=reference_every,
        perturb=not own_env,
        initial_states=not own_env,
        policy=fixed,
    )

    def run(case: Any, record: bool = False) -> RolloutOutcome:
        return run_rollout(case, env_factory=env_factory, record=record)

    out = Path(output_dir)
    totals, examples, waves, result = RolloutOutcome(), 0, 0, None
    per_example = max_envs * horizon / 4
    try:
        while totals.steps < 0.9 * steps and waves < 4:
            wanted = max(1, math.ceil((steps - totals.steps) / max(per_example, 1.0)))
            result = search(
                strategy,
                run,
                seed=shard_seed(seed, name, waves),
                max_examples=wanted,
                database=out / "hypothesis-db",
                key=name,
                reuse=waves == 0,
            )
            totals.add(result.totals)
            examples, waves = examples + result.examples, waves + 1
            per_example = totals.steps / examples if examples else per_example
            if result.failed:
                break
        failure = None
        if result is not None and result.failed:
            case, failure = failure_record(result.case, result.outcome, result.note, run)
        total = {k: getattr(totals, k) for k in COUNTS if k != "examples"} | {"examples": examples}
        result_entry = sampled_entry(
            name,
            "fuzz-rollouts",
            total,
            totals.worst_margin if math.isfinite(totals.worst_margin) else None,
            failure is None,
            spec=spec_obj.name,
            spec_hash=spec_obj.content_hash,
            rescale=rescale,
            anchor_fallback=anchor_fallback,
            reference_max_deviation=totals.reference_max_deviation,
            policy=repr(fixed) if fixed else list(kinds),
            env="own factory" if own_env else spec_obj.env_id,
            seconds=time.perf_counter() - t0,
        )
        if failure is not None:
            result_entry["counterexample"] = save_counterexample(
                name, failure, out, lambda: run(case, record=True), spec_obj, rescale, seed=seed, env_factory=own_env
            )
        return result_entry
    finally:
        if own_env:
            drop_stacks(env_factory)


def watch_refusals(policy: Any, limit: int) -> Any:
    """The policy, as a :class:`sdab_verify.strategies.Policy` that raises (one line) after ``limit``
    consecutive batches in which the wrapper must refuse every action (non-finite, or outside
    [-1, 1]) instead of fuzzing on without evidence (the pytest plugin's ``max_refusals``). Defined
    lazily: the plugin loads in every pytest run, hypothesis and sympy only when a test certifies.

    :param policy: anything :func:`sdab_verify.strategies.as_policy` takes.
    :param limit: consecutive all-refused batches before it raises.
    """
    from sdab_verify.strategies import Policy, as_policy

    inner = as_policy(policy)

    class RefusalWatch(Policy):
        kind = inner.kind

        def __init__(self) -> None:
            super().__init__(inner.params)
            self.run = 0

        def reset(self, env_seeds: Any) -> None:
            inner.reset(env_seeds)

        def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
            actions = inner(obs, t)
            a = np.asarray(actions, dtype=np.float64).reshape(np.shape(obs)[0], -1)
            valid = (np.isfinite(a) & (np.abs(a) <= 1.0)).all(axis=1)
            self.run = 0 if valid.any() else self.run + 1
            if self.run >= limit:
                bad = a[0][~(np.isfinite(a[0]) & (np.abs(a[0]) <= 1.0))]
                raise SdabError(
                    f"the policy's last {limit} actions were all refused by the enforcement wrapper "
                    f"(e.g. {float(bad[0])!r}): it must emit normalized actions, finite and in [-1, 1], which "
                    f"the wrapper maps onto [a_L(s), a_U(s)]; un-normalized (environment-unit) actions?",
                    exit_code=1,
                )
            return actions

        def to_json(self) -> dict[str, Any]:
            return inner.to_json()

        def __repr__(self) -> str:
            return repr(inner)

    return RefusalWatch()
