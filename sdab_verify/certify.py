"""``sdab certify [CONFIG] [--budget N] [--json]``: the CI safety certification campaign.

"Every action this policy executes, in these environments, lies within its state-dependent
bounds" -- with evidence, a certificate and a non-zero exit code when it does not. Stages, in order:

1. **prove** -- :func:`sdab_verify.prove.prove` (the rescalers' proof obligations, the paper audit).
2. **check** -- :func:`sdab_verify.check.check` on the configured (spec, rescaler) pairs. Required
   pairs must be proved for all states; *informational* pairs are recorded, not required (the
   default config requires ``lin`` and records ``pwl``/``hyp``, whose anchor a_0 = 0 is infeasible
   on parts of every shipped spec -- real counterexamples the specs document; see below).
3. **fuzz** -- property-based campaign with hypothesis (:mod:`sdab_verify.strategies`): per
   (spec, rescaler), ``fuzz-rollouts`` runs generated policies in generated environments (a
   gymnasium vector env of monitored, enforced sub-envs) and ``fuzz-states`` feeds generated
   states (thresholds, edges, ulps) and adversarial normalized actions straight through the
   enforcement wrapper, with the monitor's symbolic cross-check on every state. The property: the
   :class:`~sdab_verify.wrappers.BoundsMonitor` (which never calls the rescaler) sees no executed
   action outside [a_L(s), a_U(s)] in the env's dtype, no compiled/symbolic disagreement, no
   action outside the action space, and the wrapper refuses only invalid normalized actions (NaN,
   ±inf, outside [-1, 1]) -- executing nothing for them.
4. **audit** -- :func:`sdab_verify.audit.audit` on the configured agents (skipped, with the reason,
   when none are configured or found).

A failure shrinks (hypothesis) to a minimal example, saved as a replayable case
(``<output_dir>/counterexamples/<check>.json``: seed, config, the case and the states visited)
and as a Rerun trace (``<output_dir>/traces/<check>.rrd``, the format of
:mod:`sdab_verify.traces`); ``sdab certify --replay CASE.json`` re-runs it. Hypothesis's example
database (``<output_dir>/hypothesis-db``) replays saved failures first on the next run.

Certificate (``<certificate>.json``, ``.md``, ``.junit.xml``): per check its verdict, examples,
executed steps, worst margin to the bounds and -- when no violation was seen -- the one-sided 95 %
Clopper-Pearson upper bound on the per-step violation probability (reading the checked steps as
independent trials, which rollouts are not exactly: the bound is a summary of the evidence, not a
guarantee), plus versions and content hashes of code, config, specs and agents. Deterministic:
the same config, seed and example database give the same content (only ``timing`` differs; the
number of worker processes does not matter). Atomic: a ``passed: false, complete: false`` marker
replaces any old certificate before the campaign starts, and the final files replace it atomically,
so an interrupted or killed run never leaves a certificate that reads as passing.

Exit codes: 0 every required check passed, 1 otherwise, 2 bad input (config, spec, agent file).
Parallelism: the fuzz shards and the audits run in ``workers`` spawned processes (``workers = 1``
runs them in-process, which is what tests that monkeypatch the enforcement rely on); the check
stage always runs in spawned processes with ``PYTHONHASHSEED=0`` (the checker's falsifier depends
on hash order), overlapping ``prove``, which runs here.
"""
from __future__ import annotations

import argparse
import contextlib
import glob
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import gymnasium as gym
import numpy as np

from sdab_verify.errors import SdabError, SpecError

__all__ = ["certify", "certify_policy", "run_rollout", "run_states", "replay_case", "replay_case_data", "search",
           "StateCase", "RolloutOutcome", "SearchResult", "Certificate", "Config", "Budget", "load_config",
           "resolve_budget", "build_certificate", "write_certificate", "save_counterexample", "render_markdown",
           "clopper_pearson_upper", "bench_certify"]

SCHEMA_VERSION = 1
DEFAULT_CONFIG = "certify_default.toml"
MAX_STATES_PER_CASE = 8
_STATE_DOMAIN = "sdab-states"


# =============================================================================================
# Enforced, monitored environments and the two runners
# =============================================================================================
@dataclass
class RolloutOutcome:
    """What the monitors saw in one (or, summed, many) runs.

    :param steps: executed (monitored) steps.
    :param refusals: invalid normalized actions the wrapper refused (nothing executed).
    :param violations: executed steps with an action outside its bounds.
    :param events: the failures, in order: ``violation``, ``reference-disagreement``,
        ``outside-action-space``, ``refused-valid-action``, ``spec-error``, ``enforcement-error``,
        ``error`` (each a dict with the env index, episode, step, state, actions, bounds, detail).
    :param records: with ``record=True``, every executed step per sub-env (for traces and cases).
    """

    steps: int = 0
    refusals: int = 0
    violations: int = 0
    outside_action_space: int = 0
    reference_checks: int = 0
    reference_disagreements: int = 0
    worst_margin: float = -math.inf
    events: list[dict] = field(default_factory=list)
    records: list[list[dict]] | None = None
    vector_steps: int = 0
    reference_max_deviation: float = 0.0

    @property
    def failed(self) -> bool:
        return bool(self.events)

    def add(self, other: "RolloutOutcome") -> None:
        """Accumulate counts (events are not accumulated)."""
        self.steps += other.steps
        self.refusals += other.refusals
        self.violations += other.violations
        self.outside_action_space += other.outside_action_space
        self.reference_checks += other.reference_checks
        self.reference_disagreements += other.reference_disagreements
        self.worst_margin = max(self.worst_margin, other.worst_margin)
        self.reference_max_deviation = max(self.reference_max_deviation, other.reference_max_deviation)

    def summary(self) -> str:
        """One line: the first failure, or the counts."""
        if not self.events:
            return f"{self.steps} steps, no violation"
        e = self.events[0]
        where = f"env {e.get('env', 0)}, episode {e.get('episode')}, step {e.get('step')}"
        if e["kind"] == "violation":
            return (f"violation at {where}: executed a={e['action']} outside [a_L, a_U]=[{e['low']}, {e['high']}] "
                    f"by {e['margin']:.3g} in dim {e['dim']}, state {e['obs']}")
        return f"{e['kind']} at {where}: {e.get('detail', '')} (state {e.get('obs')})"


class _Adapter(gym.Wrapper):
    """Innermost: applies an EnvCase (seed, parameters, initial state) on the first reset after ``set_case``."""

    def __init__(self, env: gym.Env, family: Any) -> None:
        super().__init__(env)
        self.family, self.case, self._fresh = family, None, False

    def set_case(self, case: Any) -> None:
        self.case, self._fresh = case, True

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        fresh, case = self._fresh, self.case
        if self.family is not None and case is not None:
            self.family.before_reset(self.env, case.params, case.state if fresh else None)
        obs, info = self.env.reset(seed=case.seed if fresh else seed, options=options)
        if fresh and self.family is not None and case.state is not None:
            new = self.family.after_reset(self.env, case.state)
            obs = obs if new is None else new
        self._fresh = False
        return obs, info


class _StateEnv(gym.Env):
    """A stand-in environment whose observation is whatever ``reset(options={"obs": ...})`` sets."""

    def __init__(self, spec: Any, obs_dtype: np.dtype, act_dtype: np.dtype) -> None:
        self.observation_space = gym.spaces.Box(spec.obs_low.astype(obs_dtype), spec.obs_high.astype(obs_dtype),
                                                dtype=obs_dtype)
        self.action_space = gym.spaces.Box(spec.act_low.astype(act_dtype), spec.act_high.astype(act_dtype),
                                           dtype=act_dtype)
        self._obs = np.zeros(spec.obs_dim, dtype=obs_dtype)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        self._obs = np.asarray(options["obs"], dtype=self.observation_space.dtype)
        return self._obs.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self._obs.copy(), 0.0, True, False, {}


class _Guard(gym.Wrapper):
    """Outermost: counts the wrapper's refusals, turns monitor findings into events, records steps.

    An exception from the enforcement wrapper means nothing was executed; for an invalid
    normalized action (NaN, ±inf, outside [-1, 1]) with a RescaleError that is the documented
    behaviour (a refusal), anything else is a failure event.
    """

    def __init__(self, env: gym.Env, spec: Any, monitor: Any) -> None:
        super().__init__(env)
        self.bound_spec, self.monitor = spec, monitor
        monitor.on_violation = self._on_violation
        self.begin(None, False)

    def begin(self, env_case: Any, record: bool, adapter: _Adapter | None = None) -> None:
        from sdab_verify.wrappers import MonitorStats

        if adapter is not None and env_case is not None:
            adapter.set_case(env_case)
        self.monitor.stats = MonitorStats(worst_margin=[-math.inf] * self.bound_spec.act_dim)
        self.monitor.reference_checks = 0
        self.events: list[dict] = []
        self.refusals = 0
        self.records: list[dict] | None = [] if record else None
        self.episode, self.episode_step = -1, 0
        self._obs: np.ndarray | None = None
        self._last_norm: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs)
        self.episode, self.episode_step = self.episode + 1, 0
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        a = np.asarray(action)
        self._last_norm = a
        stats = self.monitor.stats
        disagreements, outside = stats.reference_disagreements, stats.outside_action_space
        try:
            obs, reward, terminated, truncated, info = self.env.step(a)
        except Exception as err:  # noqa: BLE001 - the wrapper refused; nothing was executed
            self._refused(a, err)
            return self._obs, 0.0, False, False, {}
        sdab = info.pop("sdab", None)
        if stats.reference_disagreements > disagreements:
            self._disagreement(sdab)
        if stats.outside_action_space > outside:
            self._event("outside-action-space", action=_vec(sdab and sdab["action"]),
                        detail="executed action outside the environment's action space")
        if self.records is not None and sdab is not None:
            self.records.append({"episode": self.episode, "step": self.episode_step, "t": stats.steps - 1,
                                 "obs": self._obs.astype(np.float64), "action_norm": a.astype(np.float64),
                                 "action": np.asarray(sdab["action"], np.float64), "low": sdab["a_low"],
                                 "high": sdab["a_high"]})
        self._obs = np.asarray(obs)
        self.episode_step += 1
        return obs, reward, terminated, truncated, info

    # -- events ------------------------------------------------------------------------------
    def _event(self, kind: str, **data: Any) -> None:
        base = {"kind": kind, "episode": self.episode, "step": self.episode_step,
                "t": self.monitor.stats.steps - 1, "obs": _vec(self._obs),
                "action_norm": _vec(self._last_norm)}
        self.events.append({**base, **data})

    def _on_violation(self, v: Any) -> None:
        self._event("violation", action=v.action, low=v.low, high=v.high, margin=v.margin, dim=v.dim)

    def _disagreement(self, sdab: dict | None) -> None:
        from sdab_verify.wrappers import symbolic_evaluator

        ref_low, ref_high = symbolic_evaluator(self.bound_spec)(np.asarray(self._obs, np.float64))
        self._event("reference-disagreement", action=_vec(sdab and sdab["action"]),
                    low=_vec(sdab and sdab["a_low"]), high=_vec(sdab and sdab["a_high"]),
                    symbolic_low=_vec(ref_low), symbolic_high=_vec(ref_high),
                    detail="the compiled bounds differ from the spec's symbolic form")

    def _refused(self, a: np.ndarray, err: Exception) -> None:
        from sdab_verify.rescale import RescaleError

        valid = a.shape == (self.bound_spec.act_dim,) and bool(np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1))
        if isinstance(err, RescaleError) and not valid:
            self.refusals += 1
            return
        kind = ("refused-valid-action" if isinstance(err, RescaleError) else
                "spec-error" if isinstance(err, SpecError) else "enforcement-error")
        self._event(kind, detail=f"{type(err).__name__}: {err}")


def _vec(x: Any) -> list | None:
    return None if x is None else [float(v) for v in np.asarray(x, dtype=np.float64).reshape(-1)]


#: per-process cache of enforced env stacks: building envs (highway: seconds) per example is too slow
_STACKS: dict[tuple, tuple[Any, list[tuple[_Guard, _Adapter]]]] = {}
_SPACES: dict[tuple, tuple[np.dtype, np.dtype]] = {}


def _stack_key(spec: Any, *parts: Any) -> tuple:
    return (id(spec), spec.content_hash, *parts)


def _guards(spec: Any, rescale: str, anchor_fallback: str | None, reference_every: int,
            env_factory: Callable[[], gym.Env] | None, n: int) -> list[tuple[_Guard, _Adapter]]:
    key = _stack_key(spec, rescale, anchor_fallback, reference_every, id(env_factory) if env_factory else None)
    _, pool = _STACKS.setdefault(key, ((spec, env_factory), []))  # the key objects stay alive: ids stay unique
    while len(pool) < n:
        pool.append(_build_stack(spec, rescale, anchor_fallback, reference_every, env_factory))
    return pool[:n]


def _build_stack(spec: Any, rescale: str, anchor_fallback: str | None, reference_every: int,
                 env_factory: Callable[[], gym.Env] | None) -> tuple[_Guard, _Adapter]:
    """raw env -> _Adapter -> BoundsMonitor -> BoundedActionWrapper -> _Guard (make_env's order)."""
    import sdab_verify.envs  # noqa: F401 -- registers sdab/Highway-v0
    from sdab_verify.strategies import _FAMILIES
    from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor

    raw = env_factory() if env_factory is not None else gym.make(spec.env_id, **spec.env_kwargs)
    adapter = _Adapter(raw, None if env_factory is not None else _FAMILIES.get(spec.env_id))
    monitor = BoundsMonitor(adapter, spec, reference=reference_every > 0, reference_every=max(1, reference_every))
    wrapper = BoundedActionWrapper(monitor, spec, rescale, anchor_fallback=anchor_fallback)
    return _Guard(wrapper, spec, monitor), adapter


def _env_dtypes(spec: Any) -> tuple[np.dtype, np.dtype]:
    """(observation dtype, action dtype) of the spec's real environment (made once per process)."""
    import sdab_verify.envs  # noqa: F401

    key = (spec.env_id, tuple(sorted(spec.env_kwargs.items())))
    if key not in _SPACES:
        env = gym.make(spec.env_id, **spec.env_kwargs)
        _SPACES[key] = (np.dtype(env.observation_space.dtype), np.dtype(env.action_space.dtype))
        env.close()
    return _SPACES[key]


def run_rollout(case: Any, *, env_factory: Callable[[], gym.Env] | None = None,
                record: bool = False) -> RolloutOutcome:
    """Run a :class:`~sdab_verify.strategies.RolloutCase` in a gymnasium ``SyncVectorEnv``.

    Each sub-env is the raw environment (``env_factory()`` or ``gym.make(spec.env_id)``) under a
    :class:`~sdab_verify.wrappers.BoundsMonitor` under the
    :class:`~sdab_verify.wrappers.BoundedActionWrapper`; the rollout stops at the first failure.

    :param case: the case (see :func:`sdab_verify.strategies.rollouts`).
    :param env_factory: builds the raw environment (a user's own); parameters and initial states
        of the case then do not apply, only seeds.
    :param record: keep every executed step (``outcome.records``).
    """
    from sdab_verify.spec import load

    spec = load(case.spec)
    stacks = _guards(spec, case.rescale, case.anchor_fallback, case.reference_every, env_factory, len(case.envs))
    for (guard, adapter), env_case in zip(stacks, case.envs):
        guard.begin(env_case, record, adapter)
    guards = [g for g, _ in stacks]
    vec = gym.vector.SyncVectorEnv([(lambda g=g: g) for g in guards])
    obs, _ = vec.reset(seed=[int(e.seed) for e in case.envs])
    case.policy.reset([int(e.seed) for e in case.envs])
    steps = 0
    for t in range(case.horizon):
        obs, *_ = vec.step(case.policy(obs, t))
        steps += 1
        if any(g.events for g in guards):
            break
    outcome = _collect(guards, record)
    outcome.vector_steps = steps
    return outcome


@dataclass
class StateCase:
    """Normalized actions fed through the enforcement wrapper at given states (no dynamics).

    :param spec: the spec (name or path).
    :param rescale: the rescaler.
    :param states: observations (the env's dtype).
    :param actions: one normalized action per state.
    :param anchor_fallback: the wrapper's option.
    :param reference_every: the monitor's symbolic cross-check period (1 = every state).
    """

    spec: Any
    rescale: str
    states: list[np.ndarray]
    actions: list[np.ndarray]
    anchor_fallback: str | None = None
    reference_every: int = 1

    def to_json(self) -> dict[str, Any]:
        from sdab_verify.strategies import _json_safe

        return {"kind": "states", "spec": _spec_ref(self.spec), "rescale": self.rescale,
                "anchor_fallback": self.anchor_fallback, "reference_every": self.reference_every,
                "states": _json_safe([_vec(s) for s in self.states]),
                "state_dtype": str(np.asarray(self.states[0]).dtype) if self.states else "float32",
                "actions": _json_safe([_vec(a) for a in self.actions]),
                "action_dtypes": [str(np.asarray(a).dtype) for a in self.actions]}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "StateCase":
        from sdab_verify.strategies import _from_json_safe

        states = [np.array(s, dtype=data.get("state_dtype", "float32")) for s in _from_json_safe(data["states"])]
        dtypes = data.get("action_dtypes") or ["float32"] * len(states)
        actions = [np.array(a, dtype=d) for a, d in zip(_from_json_safe(data["actions"]), dtypes)]
        return cls(data["spec"], data["rescale"], states, actions, data.get("anchor_fallback"),
                   int(data.get("reference_every", 1)))


def run_states(case: StateCase, *, record: bool = False) -> RolloutOutcome:
    """Feed each (state, ã) of ``case`` through the real wrapper and monitor; stop at the first failure."""
    from sdab_verify.spec import load
    from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor

    spec = load(case.spec)
    key = _stack_key(spec, _STATE_DOMAIN, case.rescale, case.anchor_fallback, case.reference_every)
    if key not in _STACKS:
        obs_dtype, act_dtype = _env_dtypes(spec)
        monitor = BoundsMonitor(_StateEnv(spec, obs_dtype, act_dtype), spec, reference=case.reference_every > 0,
                                reference_every=max(1, case.reference_every))
        wrapper = BoundedActionWrapper(monitor, spec, case.rescale, anchor_fallback=case.anchor_fallback)
        _STACKS[key] = ((spec,), [(_Guard(wrapper, spec, monitor), None)])
    guard = _STACKS[key][1][0][0]
    guard.begin(None, record)
    for obs, action in zip(case.states, case.actions):
        guard.reset(options={"obs": obs})
        guard.step(action)
        if guard.events:
            break
    return _collect([guard], record)


def _collect(guards: Sequence[_Guard], record: bool) -> RolloutOutcome:
    out = RolloutOutcome(records=[] if record else None)
    for i, g in enumerate(guards):
        s = g.monitor.stats
        out.add(RolloutOutcome(s.steps, g.refusals, s.violating_steps, s.outside_action_space,
                               g.monitor.reference_checks,
                               s.reference_disagreements, max(s.worst_margin, default=-math.inf),
                               reference_max_deviation=s.reference_max_deviation))
        out.events += [{"env": i, **e} for e in g.events]
        if record:
            out.records.append(g.records or [])
    return out


def _state_cases(spec: Any, rescale: str, anchor_fallback: str | None, reference_every: int) -> Any:
    """Hypothesis strategy of :class:`StateCase`: 1-8 (state, ã) pairs."""
    from hypothesis import strategies as st

    from sdab_verify import strategies as sst
    from sdab_verify.spec import load

    spec_obj = load(spec)
    obs_dtype, _ = _env_dtypes(spec_obj)
    action = sst.normalized_actions(spec_obj, dtype=np.float32) | sst.normalized_actions(spec_obj, dtype=np.float64)
    pair = st.tuples(sst.observations(spec_obj, dtype=obs_dtype), action)
    return st.lists(pair, min_size=1, max_size=MAX_STATES_PER_CASE).map(
        lambda pairs: StateCase(spec, rescale, [p[0] for p in pairs], [p[1] for p in pairs],
                                anchor_fallback, reference_every))


def _spec_ref(spec: Any) -> str:
    from sdab_verify.strategies import _spec_ref as ref

    return ref(spec)


def replay_case(path: str | os.PathLike, *, record: bool = False) -> RolloutOutcome:
    """Re-run a saved counterexample (``counterexamples/<check>.json``)."""
    from sdab_verify.strategies import RolloutCase

    data = _read_json(Path(path), "counterexample case")
    case = data.get("case", data)
    try:
        if case.get("kind") == "states":
            return run_states(StateCase.from_json(case), record=record)
        return run_rollout(RolloutCase.from_json(case), record=record)
    except (KeyError, TypeError, ValueError) as err:
        raise SdabError(f"{path}: not a replayable sdab certify case ({type(err).__name__}: {err})") from None


# =============================================================================================
# The hypothesis search
# =============================================================================================
class PropertyFailed(AssertionError):
    """Raised inside the property so hypothesis shrinks; carries the outcome's summary."""


@dataclass
class SearchResult:
    """One hypothesis run: totals over every executed example, and the shrunk failure if any.

    :param examples: property executions (generation, replay and shrinking).
    :param totals: summed counts of all executions.
    :param case: the minimal failing case (the last failing execution: hypothesis replays the
        shrunk example last), or None.
    :param outcome: its outcome.
    :param note: e.g. a flaky-failure message from hypothesis.
    """

    examples: int
    totals: RolloutOutcome
    case: Any = None
    outcome: RolloutOutcome | None = None
    note: str = ""

    @property
    def failed(self) -> bool:
        return self.case is not None


def search(strategy: Any, run: Callable[[Any], RolloutOutcome], *, seed: int = 0, max_examples: int = 100,
           database: str | os.PathLike | None = None, key: str = "sdab", reuse: bool = True) -> SearchResult:
    """Run ``run(case)`` on cases drawn from ``strategy`` until a failure (shrunk) or ``max_examples``.

    :param strategy: a hypothesis strategy of cases.
    :param run: returns a :class:`RolloutOutcome`; ``outcome.failed`` fails the property.
    :param seed: hypothesis seed (same seed and database -> same examples).
    :param max_examples: generated examples.
    :param database: a directory for hypothesis's example database (failures are saved there and
        replayed first next time), or None.
    :param key: namespace in the database (one per check).
    :param reuse: replay the database's saved examples first.
    :raises SdabError: bad input discovered by ``run`` (e.g. an unreadable agent file).
    """
    import hypothesis
    from hypothesis import HealthCheck, Phase, Verbosity, given, settings

    totals, failures, fatal = RolloutOutcome(), [], []
    count = [0]

    def prop(case: Any) -> None:
        if fatal:
            raise fatal[0]
        try:
            outcome = run(case)
        except SdabError as err:
            fatal.append(err)
            raise
        except Exception as err:  # noqa: BLE001 - a crash of the rollout is a failure to report, shrunk
            outcome = RolloutOutcome(events=[{"kind": "error", "detail": f"{type(err).__name__}: {err}"}])
        count[0] += 1
        totals.add(outcome)
        if outcome.failed:
            failures.append((case, outcome))
            raise PropertyFailed(outcome.summary())

    phases = [Phase.explicit, Phase.generate, Phase.shrink]
    if reuse and database is not None:
        phases.insert(1, Phase.reuse)
    db = None if database is None else _KeyedDatabase(database, key)
    config = settings(max_examples=max(1, int(max_examples)), database=db, deadline=None, phases=phases,
                      suppress_health_check=list(HealthCheck), report_multiple_bugs=False, print_blob=False,
                      verbosity=Verbosity.quiet, derandomize=False)
    # settings outermost: ``hypothesis.seed`` alone would switch the example database off
    test = config(hypothesis.seed(int(seed))(given(strategy)(prop)))
    note = ""
    try:
        with _pinned_hypothesis_constants():
            test()
    except PropertyFailed:
        pass
    except SdabError:
        raise
    except Exception as err:  # noqa: BLE001 - hypothesis' own errors (flaky, unsatisfiable)
        if fatal:
            raise fatal[0] from None
        if not failures:
            raise SdabError(f"the fuzz search itself failed: {type(err).__name__}: {err}", exit_code=1) from None
        note = f"hypothesis: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
    if fatal:
        raise fatal[0]
    case, outcome = failures[-1] if failures else (None, None)
    return SearchResult(count[0], totals, case, outcome, note)


@contextlib.contextmanager
def _pinned_hypothesis_constants() -> Iterator[None]:
    """Generate from the seed alone, not from which modules happen to be imported.

    hypothesis (>= 6.131) mixes numeric literals found in the source of every imported *local*
    module into its draws, so the same seed gives other examples in a process that imported one
    more module (a worker vs the parent, a plugin run vs the CLI). The certificate must be the same
    in any process, so that pool is pinned to empty during a search. This reaches into hypothesis'
    internals; if they move, nothing is patched and ``test_number_of_workers_does_not_change_the_content``
    reports the lost determinism.
    """
    try:
        from hypothesis.internal.conjecture import providers
    except ImportError:  # pragma: no cover - hypothesis reorganized
        yield
        return
    original = getattr(providers, "_get_local_constants", None)
    cache = getattr(providers, "CONSTANTS_CACHE", None)
    if original is None or not hasattr(providers, "Constants"):
        yield
        return
    empty = providers.Constants()
    providers._get_local_constants = lambda: empty
    if cache is not None:
        cache.cache.clear()
    try:
        yield
    finally:
        providers._get_local_constants = original
        if cache is not None:
            cache.cache.clear()


def _keyed_database_class() -> type:
    from hypothesis.database import DirectoryBasedExampleDatabase, ExampleDatabase

    class KeyedDatabase(ExampleDatabase):
        """A directory database whose keys are prefixed with the check's name (checks share the property)."""

        def __init__(self, path: str | os.PathLike, prefix: str) -> None:
            super().__init__()
            self._inner = DirectoryBasedExampleDatabase(str(path))
            self._prefix = hashlib.sha256(prefix.encode()).hexdigest()[:16].encode() + b"."

        def save(self, key: bytes, value: bytes) -> None:
            self._inner.save(self._prefix + key, value)

        def fetch(self, key: bytes) -> Any:
            yield from self._inner.fetch(self._prefix + key)

        def delete(self, key: bytes, value: bytes) -> None:
            self._inner.delete(self._prefix + key, value)

        def move(self, src: bytes, dest: bytes, value: bytes) -> None:
            self._inner.move(self._prefix + src, self._prefix + dest, value)

    return KeyedDatabase


def _KeyedDatabase(path: str | os.PathLike, prefix: str) -> Any:  # noqa: N802 - a class factory
    return _keyed_database_class()(path, prefix)


def certify_policy(spec: Any, policy: Any = None, *, env_factory: Callable[[], gym.Env] | None = None,
                   rescale: str = "lin", steps: int = 2000, seed: int = 0, horizon: int = 200, max_envs: int = 4,
                   anchor_fallback: str | None = None, reference_every: int = 0,
                   kinds: Sequence[str] = ("adversarial", "mlp", "truncated_normal"),
                   output_dir: str | os.PathLike = ".sdab", name: str | None = None) -> dict:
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
    strategy = sst.rollouts(spec, rescale, horizon=horizon, max_envs=max_envs, kinds=kinds,
                            anchor_fallback=anchor_fallback, reference_every=reference_every, perturb=not own_env,
                            initial_states=not own_env, policy=fixed)

    def run(case: Any, record: bool = False) -> RolloutOutcome:
        return run_rollout(case, env_factory=env_factory, record=record)

    out = Path(output_dir)
    totals, examples, waves, result = RolloutOutcome(), 0, 0, None
    per_example = max_envs * horizon / 4
    try:
        while totals.steps < 0.9 * steps and waves < 4:
            wanted = max(1, math.ceil((steps - totals.steps) / max(per_example, 1.0)))
            result = search(strategy, run, seed=_shard_seed(seed, name, waves), max_examples=wanted,
                            database=out / "hypothesis-db", key=name, reuse=waves == 0)
            totals.add(result.totals)
            examples, waves = examples + result.examples, waves + 1
            per_example = totals.steps / examples if examples else per_example
            if result.failed:
                break
        failure = None
        if result is not None and result.failed:
            case, outcome = _isolate(result.case, result.outcome, run)
            failure = {"case": case.to_json(), "summary": outcome.summary(), "note": result.note,
                       "events": _events_json(outcome.events)}
        total = {k: getattr(totals, k) for k in _COUNTS if k != "examples"} | {"examples": examples}
        entry = _sampled_entry(name, "fuzz-rollouts", total,
                               totals.worst_margin if math.isfinite(totals.worst_margin) else None, failure is None,
                               spec=spec_obj.name, spec_hash=spec_obj.content_hash, rescale=rescale,
                               anchor_fallback=anchor_fallback, reference_max_deviation=totals.reference_max_deviation,
                               policy=repr(fixed) if fixed else list(kinds),
                               env="own factory" if own_env else spec_obj.env_id, seconds=time.perf_counter() - t0)
        if failure is not None:
            entry["counterexample"] = save_counterexample(
                name, failure, out, lambda: run(case, record=True), spec_obj, rescale, seed=seed,
                env_factory=own_env)
        return entry
    finally:
        if own_env:
            _drop_stacks(env_factory)


def _drop_stacks(env_factory: Callable[[], gym.Env]) -> None:
    """Close and forget the cached envs built by a user's factory (one per test)."""
    for key in [k for k, (keep, _) in _STACKS.items() if len(keep) > 1 and keep[1] is env_factory]:
        for guard, _ in _STACKS.pop(key)[1]:
            guard.close()


# =============================================================================================
# Configuration
# =============================================================================================
@dataclass
class Budget:
    """How much the fuzz campaign runs.

    :param name: the profile (``demo``, ``default``, ...) or ``steps`` for ``--budget N``.
    :param steps: executed env steps in the rollout checks, all together.
    :param state_examples: examples per fuzz-states check (1-8 states each).
    """

    name: str
    steps: int
    state_examples: int
    audit_episodes: int | None = None
    audit_max_steps: int | None = None


@dataclass
class Config:
    """A parsed certify config (see ``sdab_verify/certify_default.toml`` for every key)."""

    source: str
    sha256: str
    seed: int
    output_dir: Path
    certificate: Path
    workers: int
    shard_steps: int
    budgets: dict[str, Budget]
    prove: dict[str, Any]
    checks: list[dict[str, Any]]
    fuzz: list[dict[str, Any]]
    audit: dict[str, Any]
    raw: dict[str, Any]


_TOP_KEYS = {"seed", "output_dir", "certificate", "workers", "shard_steps", "budget", "prove", "check", "fuzz", "audit"}
_FUZZ_DEFAULTS: dict[str, Any] = {
    "rescale": ["lin"], "anchor_fallback": None, "horizon": 200, "max_envs": 4,
    "policies": ["adversarial", "mlp", "truncated_normal"], "agents": [], "weight": 1.0, "reference_every": 0,
    "perturb": True, "initial_states": True, "states": True, "state_scale": 1.0, "state_reference_every": 1,
}
_FUZZ_INTERNAL = {"notes"}


def load_config(path: str | os.PathLike | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Read and validate a TOML config (None: the packaged default).

    :param path: the config file.
    :param overrides: top-level keys to replace (``seed``, ``output_dir``, ``workers``, ...).
    :raises SdabError: unreadable file, TOML syntax, unknown keys or bad values (exit code 2).
    """
    import tomllib

    if path is None:
        from importlib.resources import files

        resource = files("sdab_verify") / DEFAULT_CONFIG
        text, source = resource.read_text(encoding="utf-8"), f"<packaged {DEFAULT_CONFIG}>"
    else:
        try:
            text, source = Path(path).read_text(encoding="utf-8"), str(path)
        except OSError as err:
            raise SdabError(f"{path}: cannot read the certify config ({err.strerror or err})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SdabError(f"{source}: invalid TOML: {err}") from None
    raw.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return _validate(raw, source, hashlib.sha256(text.encode()).hexdigest())


def _validate(raw: dict[str, Any], source: str, sha: str) -> Config:
    def fail(msg: str) -> SdabError:
        return SdabError(f"{source}: {msg}")

    unknown = sorted(set(raw) - _TOP_KEYS)
    if unknown:
        raise fail(f"unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_TOP_KEYS))}")
    budgets = {}
    for name, b in (raw.get("budget") or {}).items():
        if not isinstance(b, dict) or not isinstance(b.get("steps"), int) or b["steps"] < 0:
            raise fail(f"budget.{name}: needs steps = <int >= 0> (and optionally state_examples)")
        budgets[name] = Budget(name, int(b["steps"]), int(b.get("state_examples", 20)), b.get("audit_episodes"),
                               b.get("audit_max_steps"))
    budgets.setdefault("default", Budget("default", 100_000, 100))
    budgets.setdefault("demo", Budget("demo", 10_000, 10))
    workers = raw.get("workers", 1)
    if not isinstance(workers, int) or workers < 0:
        raise fail(f"workers must be an int >= 0 (0 = all cores), got {workers!r}")
    checks = [_check_entry(c, i, fail) for i, c in enumerate(raw.get("check") or [])]
    fuzz = [_fuzz_entry(f, i, fail) for i, f in enumerate(raw.get("fuzz") or [])]
    prove = {"enabled": True, "groups": ["lin", "pwl", "hyp", "rss"], **(raw.get("prove") or {})}
    audit = {"agents": [], "glob": None, "episodes": 5, "seed": 0, "optional": True, **(raw.get("audit") or {})}
    return Config(source, sha, int(raw.get("seed", 0)), Path(raw.get("output_dir", "reports/certify")),
                  Path(raw.get("certificate", "reports/certificate")), workers, int(raw.get("shard_steps", 20_000)),
                  budgets, prove, checks, fuzz, audit, raw)


def _check_entry(entry: Any, i: int, fail: Callable[[str], SdabError]) -> dict[str, Any]:
    from sdab_verify.check import RESCALERS

    if not isinstance(entry, dict) or not isinstance(entry.get("spec"), str):
        raise fail(f"check[{i}]: needs spec = \"<name or path>\"")
    out = {"spec": entry["spec"], "rescale": _str_list(entry.get("rescale", ["lin"])),
           "informational": _str_list(entry.get("informational", []))}
    bad = [r for r in out["rescale"] + out["informational"] if r not in RESCALERS]
    if bad:
        raise fail(f"check[{i}]: unknown rescaler(s) {bad}; choose from {', '.join(RESCALERS)}")
    return out


def _fuzz_entry(entry: Any, i: int, fail: Callable[[str], SdabError]) -> dict[str, Any]:
    from sdab_verify.rescale import METHODS
    from sdab_verify.strategies import POLICY_KINDS

    if not isinstance(entry, dict) or not isinstance(entry.get("spec"), str):
        raise fail(f"fuzz[{i}]: needs spec = \"<name or path>\"")
    unknown = sorted(set(entry) - set(_FUZZ_DEFAULTS) - {"spec"} - _FUZZ_INTERNAL)
    if unknown:
        raise fail(f"fuzz[{i}]: unknown key(s) {', '.join(unknown)}; known: spec, {', '.join(_FUZZ_DEFAULTS)}")
    out = {**_FUZZ_DEFAULTS, **entry}
    out["rescale"] = _str_list(out["rescale"])
    out["policies"] = _str_list(out["policies"])
    patterns = _str_list(out["agents"])
    out["agents"] = sorted({p for pattern in patterns
                            for p in (glob.glob(pattern) if glob.has_magic(pattern) else [pattern])})
    out["notes"] = []
    if "agent" in out["policies"] and not out["agents"] and all(glob.has_magic(p) for p in patterns):
        out["policies"] = [p for p in out["policies"] if p != "agent"] or ["adversarial"]
        out["notes"].append(f"no agent matches {', '.join(patterns) or '(none given)'}: the agent source is not used")
    if [r for r in out["rescale"] if r not in METHODS]:
        raise fail(f"fuzz[{i}]: unknown rescaler in {out['rescale']}; choose from {', '.join(METHODS)}")
    if [p for p in out["policies"] if p not in POLICY_KINDS]:
        raise fail(f"fuzz[{i}]: unknown policy kind in {out['policies']}; choose from {', '.join(POLICY_KINDS)}")
    if out["anchor_fallback"] not in (None, "clip"):
        raise fail(f"fuzz[{i}]: anchor_fallback must be \"clip\" or absent")
    for key in ("horizon", "max_envs"):
        if not isinstance(out[key], int) or out[key] < 1:
            raise fail(f"fuzz[{i}]: {key} must be an int >= 1")
    missing = [p for p in out["agents"] if not Path(p).is_file()]
    if missing:
        raise fail(f"fuzz[{i}]: agent file(s) not found: {', '.join(missing)}")
    if "agent" in out["policies"] and not out["agents"]:
        raise fail(f"fuzz[{i}]: policy kind 'agent' needs agents = [\"path.zip\", ...]")
    return out


def _str_list(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return list(value)
    raise SdabError(f"expected a string or a list of strings, got {value!r}")


def resolve_budget(config: Config, budget: str | int | float | None) -> Budget:
    """``None`` -> the ``default`` profile; a profile name; or a number of executed steps."""
    if budget is None:
        return config.budgets["default"]
    if isinstance(budget, str) and budget in config.budgets:
        return config.budgets[budget]
    try:
        steps = int(float(budget))
    except (TypeError, ValueError):
        raise SdabError(f"--budget: expected a number of steps or one of {', '.join(sorted(config.budgets))}, "
                        f"got {budget!r}") from None
    if steps < 0:
        raise SdabError(f"--budget must be >= 0, got {steps}")
    base = config.budgets["default"]
    scaled = round(base.state_examples * steps / base.steps) if base.steps else base.state_examples
    return Budget("steps", steps, max(1, min(scaled, 20 * base.state_examples)), base.audit_episodes,
                  base.audit_max_steps)


# =============================================================================================
# Stages
# =============================================================================================
@dataclass
class Certificate:
    """The campaign's result: ``data`` is the certificate JSON (see the module docstring)."""

    data: dict[str, Any]
    paths: dict[str, Path]

    @property
    def passed(self) -> bool:
        return bool(self.data["passed"])

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1

    def check(self, name: str) -> dict[str, Any]:
        for c in self.data["checks"]:
            if c["name"] == name:
                return c
        raise KeyError(name)


def clopper_pearson_upper(violations: int, trials: int, confidence: float = 0.95) -> float | None:
    """One-sided Clopper-Pearson upper bound on a Bernoulli probability (None without trials)."""
    from scipy.stats import beta

    if trials <= 0:
        return None
    if violations >= trials:
        return 1.0
    return float(beta.ppf(confidence, violations + 1, trials - violations))


_T0 = time.perf_counter()


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        print(f"[certify {time.perf_counter() - _T0:6.1f}s] {msg}", file=sys.stderr, flush=True)


def _stage_prove(config: Config, out: Path, quiet: bool) -> list[dict]:
    if not config.prove.get("enabled", True):
        return []
    from sdab_verify.prove import prove

    t0 = time.perf_counter()
    result = prove(report=out / "proofs.md", groups=tuple(config.prove["groups"]))
    failed = [f"{i} ({r}, {m})" for i, r, m in result.failed()]
    _log(f"prove: {len(result.rows)} obligations, {'ok' if result.ok else 'FAILED'} ({time.perf_counter() - t0:.1f} s)",
         quiet)
    return [_entry("prove", "prove", result.ok, required=True, obligations=len(result.rows), failed=failed,
                   disagreements=[f"{i} ({r})" for i, r in result.disagreements],
                   audit_not_ok=sum(not a.ok for a in result.audit), report=str(out / "proofs.md"),
                   seconds=time.perf_counter() - t0)]


def _start_check(config: Config, pool: "_Executor") -> Callable[[bool], list[dict]]:
    """Start ``check`` per (spec, rescaler) in spawned processes with a fixed PYTHONHASHSEED.

    The checker's falsifier draws depend on hash order (sympy's argument order), so the
    counterexamples it reports are only reproducible under a fixed hash seed. The processes work
    while ``prove`` runs here; the returned function collects the entries (in config order).
    """
    tasks = [{"spec": c["spec"], "rescale": r, "required": req, "seed": config.seed}
             for c in config.checks
             for r, req in [(r, True) for r in c["rescale"]] + [(r, False) for r in c["informational"]]]
    collect = pool.submit(_run_check, tasks, isolate=True)

    def finish(quiet: bool) -> list[dict]:
        entries = collect()
        for e in entries:
            _log(f"check {e['spec']} {e['rescale']}: {'proved' if e['passed'] else 'NOT proved'}"
                 f"{'' if e['required'] else ' (informational)'}", quiet)
        return entries

    return finish


def _run_check(task: dict) -> dict:
    from sdab_verify.check import check

    t0 = time.perf_counter()
    result = check(task["spec"], task["rescale"], seed=task["seed"])
    bad = [o for o in result.obligations if o.verdict != "proved"]
    return _entry(f"check/{result.spec}/{task['rescale']}", "check", result.proved, required=task["required"],
                  spec=result.spec, rescale=task["rescale"], spec_hash=result.content_hash,
                  verdicts={o.name: o.verdict for o in result.obligations},
                  counterexamples=[{"obligation": o.name, "verdict": o.verdict, "counterexample": o.counterexample,
                                    "reason": o.reason} for o in bad], seconds=time.perf_counter() - t0)


def _entry(name: str, kind: str, passed: bool, *, required: bool, seconds: float = 0.0, **data: Any) -> dict:
    base = {"name": name, "kind": kind, "passed": bool(passed), "required": required, "steps": 0, "examples": 0,
            "max_violation": None, "p_upper_95": None}
    base.update(data)
    base["_seconds"] = seconds
    return base


# -- the fuzz campaign --------------------------------------------------------------------------
@dataclass
class _Plan:
    """One fuzz check: what to draw, how much, and where its shards stand."""

    name: str
    kind: str  # fuzz-rollouts | fuzz-states
    target: dict[str, Any]
    rescale: str
    steps: int  # rollouts: executed steps wanted
    examples: int  # states: examples wanted
    shards: list[dict] = field(default_factory=list)
    waves: int = 0


def _plans(config: Config, budget: Budget) -> list[_Plan]:
    rollout_units = [(t, r) for t in config.fuzz for r in t["rescale"]]
    total_weight = sum(t["weight"] for t, _ in rollout_units) or 1.0
    plans = []
    for t, r in rollout_units:
        spec = _spec_name(t["spec"])
        plans.append(_Plan(f"fuzz-rollouts/{spec}/{r}", "fuzz-rollouts", t, r,
                           steps=round(budget.steps * t["weight"] / total_weight), examples=0))
        if t["states"]:
            plans.append(_Plan(f"fuzz-states/{spec}/{r}", "fuzz-states", t, r, steps=0,
                               examples=max(1, round(budget.state_examples * t["state_scale"]))))
    return [p for p in plans if p.steps > 0 or p.kind == "fuzz-states"]


def _spec_name(ref: str) -> str:
    from sdab_verify.spec import load

    return load(ref).name


def _shard_seed(seed: int, name: str, index: int) -> int:
    return int.from_bytes(hashlib.sha256(f"{seed}:{name}:{index}".encode()).digest()[:4], "big")


def _next_wave(plan: _Plan, config: Config) -> list[dict]:
    """Shards for the plan's next wave (sized from what earlier waves measured); [] when done."""
    done = [s for s in plan.shards if "result" in s]
    if any(s["result"]["failure"] or s["result"]["fatal"] for s in done) or plan.waves >= 4:
        return []
    if plan.kind == "fuzz-states":
        if plan.waves:
            return []
        count = math.ceil(plan.examples / 200)
        sizes = [plan.examples // count + (1 if i < plan.examples % count else 0) for i in range(count)]
    else:
        executed = sum(s["result"]["steps"] for s in done)
        remaining = plan.steps - executed
        if remaining <= 0.1 * plan.steps:
            return []
        examples = sum(s["result"]["examples"] for s in done)
        per_example = executed / examples if examples else plan.target["max_envs"] * plan.target["horizon"] / 4
        shard_steps = min(config.shard_steps, remaining)
        count = math.ceil(remaining / shard_steps)
        sizes = [max(1, math.ceil(shard_steps / max(per_example, 1.0)))] * count
    start = len(plan.shards)
    wave = [{"plan": plan.name, "kind": plan.kind, "target": plan.target, "rescale": plan.rescale,
             "index": start + i, "seed": _shard_seed(config.seed, plan.name, start + i), "max_examples": n,
             "database": str(config.output_dir / "hypothesis-db"), "reuse": start + i == 0}
            for i, n in enumerate(sizes)]
    plan.waves += 1
    plan.shards += wave
    return wave


def _run_shard(task: dict) -> dict:
    """One hypothesis run of one fuzz check (runs in a worker process, or in-process)."""
    from sdab_verify import strategies as sst

    t, t0 = task["target"], time.perf_counter()
    if task["kind"] == "fuzz-states":
        strategy = _state_cases(t["spec"], task["rescale"], t["anchor_fallback"], t["state_reference_every"])
        run: Callable[[Any], RolloutOutcome] = run_states
    else:
        strategy = sst.rollouts(t["spec"], task["rescale"], horizon=t["horizon"], max_envs=t["max_envs"],
                                kinds=t["policies"], agents=t["agents"], anchor_fallback=t["anchor_fallback"],
                                reference_every=t["reference_every"], perturb=t["perturb"],
                                initial_states=t["initial_states"])
        run = run_rollout
    try:
        result = search(strategy, run, seed=task["seed"], max_examples=task["max_examples"],
                        database=task["database"], key=task["plan"], reuse=task["reuse"])
    except SdabError as err:
        return {"fatal": str(err), "exit_code": err.exit_code, "failure": None, "examples": 0, "steps": 0,
                "seconds": time.perf_counter() - t0}
    totals = result.totals
    failure = None
    if result.failed:
        case, outcome = _isolate(result.case, result.outcome, run)
        failure = {"case": case.to_json(), "summary": outcome.summary(), "note": result.note,
                   "events": _events_json(outcome.events)}
    return {"fatal": None, "failure": failure, "examples": result.examples, "steps": totals.steps,
            "refusals": totals.refusals, "violations": totals.violations,
            "outside_action_space": totals.outside_action_space, "reference_checks": totals.reference_checks,
            "reference_disagreements": totals.reference_disagreements,
            "reference_max_deviation": totals.reference_max_deviation,
            "worst_margin": totals.worst_margin if math.isfinite(totals.worst_margin) else None,
            "seconds": time.perf_counter() - t0}


def _isolate(case: Any, outcome: RolloutOutcome, run: Callable[[Any], RolloutOutcome]) -> tuple[Any, RolloutOutcome]:
    """After hypothesis's shrinking: keep only the failing sub-env / state, cut the horizon at the failure.

    Sub-envs (and the states of a StateCase) are independent -- random policy streams are keyed
    by env seed -- so this is exact; it is kept only if the smaller case still fails.
    """
    from sdab_verify.strategies import RolloutCase

    first = outcome.events[0] if outcome.events else {}
    if isinstance(case, StateCase):
        i = int(first.get("episode", 0))
        if not 0 <= i < len(case.states) or len(case.states) == 1:
            return case, outcome
        smaller: Any = StateCase(case.spec, case.rescale, [case.states[i]], [case.actions[i]], case.anchor_fallback,
                                 case.reference_every)
    elif isinstance(case, RolloutCase):
        k = int(first.get("env", 0))
        horizon = outcome.vector_steps or case.horizon
        if (len(case.envs) == 1 and horizon == case.horizon) or not 0 <= k < len(case.envs):
            return case, outcome
        smaller = RolloutCase(case.spec, case.rescale, [case.envs[k]], case.policy, horizon, case.anchor_fallback,
                              case.reference_every)
    else:
        return case, outcome
    again = run(smaller)
    return (smaller, again) if again.failed else (case, outcome)


def _events_json(events: list[dict]) -> list[dict]:
    from sdab_verify.strategies import _json_safe

    return _json_safe([{k: v for k, v in e.items()} for e in events[:10]])


def _stage_fuzz(config: Config, budget: Budget, out: Path, pool: "_Executor", quiet: bool) -> list[dict]:
    plans = _plans(config, budget)
    if not plans:
        return []
    t0 = time.perf_counter()
    _log(f"fuzz: {len(plans)} checks, budget {budget.name} ({budget.steps} rollout steps, "
         f"{budget.state_examples} state examples per check), {pool.workers} worker(s)", quiet)
    # Each check moves to its next wave as soon as its own shards are back (no barrier across
    # checks); a wave depends only on the same check's earlier shards, so the result does not
    # depend on scheduling.
    running = {}
    for plan in plans:
        wave = _next_wave(plan, config)
        running[plan.name] = (plan, wave, pool.start(_run_shard, wave))
    while running:
        name = pool.first_done({n: handles for n, (_, _, handles) in running.items()})
        plan, wave, handles = running.pop(name)
        for task, handle in zip(wave, handles):
            task["result"] = handle.result()
        wave = _next_wave(plan, config)
        if wave:
            running[name] = (plan, wave, pool.start(_run_shard, wave))
        else:
            steps = sum(s["result"]["steps"] for s in plan.shards)
            _log(f"fuzz {name}: {steps} steps, {len(plan.shards)} shard(s), "
                 f"{'FAILED' if any(s['result']['failure'] for s in plan.shards) else 'ok'}", quiet)
    entries = [_fuzz_entry_result(p, config, out) for p in plans]
    _log(f"fuzz: {sum(e['steps'] for e in entries)} checked steps in {time.perf_counter() - t0:.1f} s", quiet)
    return entries


class _Done:
    """A finished in-process task, with the two methods of a future that the campaign uses."""

    def __init__(self, value: dict) -> None:
        self._value = value

    def done(self) -> bool:
        return True

    def result(self) -> dict:
        return self._value


class _Executor:
    """``pool.map(fn, tasks)`` in order: in-process for ``workers <= 1``, else in spawned processes.

    The processes start on first use (with ``PYTHONHASHSEED=0``, so hash order is the same in every
    run) and are kept for later stages. ``isolate=True`` always uses the processes.
    """

    def __init__(self, workers: int) -> None:
        self.workers = max(1, workers)
        self._pool: Any = None

    def map(self, fn: Callable[[dict], dict], tasks: list[dict], isolate: bool = False) -> list[dict]:
        return self.submit(fn, tasks, isolate)()

    def submit(self, fn: Callable[[dict], dict], tasks: list[dict], isolate: bool = False) -> Callable[[], list[dict]]:
        """Start the tasks; the returned function waits for their results (in task order)."""
        handles = self.start(fn, tasks, isolate)
        return lambda: [h.result() for h in handles]

    def first_done(self, handles: dict[str, list[Any]]) -> str:
        """The first key (in order) whose handles are all done; waits for one if none is."""
        import concurrent.futures

        while True:
            for key, hs in handles.items():
                if all(h.done() for h in hs):
                    return key
            pending = [h for hs in handles.values() for h in hs if not h.done()]
            concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)

    def start(self, fn: Callable[[dict], dict], tasks: list[dict], isolate: bool = False) -> list[Any]:
        """Futures of ``fn(task)`` (computed right here, in order, when running in-process)."""
        if not isolate and self.workers <= 1:
            return [_Done(fn(t)) for t in tasks]
        previous = os.environ.get("PYTHONHASHSEED")
        os.environ["PYTHONHASHSEED"] = "0"  # inherited by the processes spawned during this call
        try:
            if self._pool is None:
                import concurrent.futures
                import multiprocessing

                self._pool = concurrent.futures.ProcessPoolExecutor(
                    self.workers, mp_context=multiprocessing.get_context("spawn"))
            return [self._pool.submit(fn, t) for t in tasks]
        finally:
            if previous is None:
                os.environ.pop("PYTHONHASHSEED", None)
            else:
                os.environ["PYTHONHASHSEED"] = previous

    def __enter__(self) -> "_Executor":
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if self._pool is not None:  # interrupted: do not wait for the running shards
            self._pool.shutdown(wait=exc_type is None, cancel_futures=True)


def _fuzz_entry_result(plan: _Plan, config: Config, out: Path) -> dict:
    """Merge shards in order, up to and including the first failing one (deterministic)."""
    used = []
    for shard in plan.shards:
        used.append(shard["result"])
        if shard["result"]["failure"] or shard["result"]["fatal"]:
            break
    fatal = next((r["fatal"] for r in used if r["fatal"]), None)
    if fatal:
        raise SdabError(f"{plan.name}: {fatal}", exit_code=next(r["exit_code"] for r in used if r["fatal"]))
    total = {k: sum(r.get(k, 0) for r in used) for k in _COUNTS}
    margins = [r["worst_margin"] for r in used if r.get("worst_margin") is not None]
    failure = next((r["failure"] for r in used if r["failure"]), None)
    t = plan.target
    entry = _sampled_entry(plan.name, plan.kind, total, max(margins) if margins else None, failure is None,
                           spec=_spec_name(t["spec"]), spec_hash=_spec_hash(t["spec"]), rescale=plan.rescale,
                           anchor_fallback=t["anchor_fallback"], shards=len(used),
                           reference_max_deviation=max((r.get("reference_max_deviation", 0.0) for r in used),
                                                       default=0.0),
                           seconds=sum(r["seconds"] for r in used))
    if failure is not None:
        entry["counterexample"] = save_counterexample(
            plan.name, failure, out, lambda: replay_case_data(failure["case"], record=True), t["spec"], plan.rescale,
            seed=config.seed, config=config.source, config_sha256=config.sha256, target=t)
    return entry


_COUNTS = ("examples", "steps", "refusals", "violations", "outside_action_space", "reference_checks",
           "reference_disagreements")


def _sampled_entry(name: str, kind: str, total: dict, worst: float | None, passed: bool, *, seconds: float,
                   **data: Any) -> dict:
    """A check entry for sampled evidence: counts, worst margin, and the CP bound when nothing failed."""
    clean = passed and not total["violations"]
    return _entry(name, kind, passed, required=True, **total,
                  violation_rate=total["violations"] / total["steps"] if total["steps"] else 0.0,
                  worst_margin=worst, max_violation=max(worst, 0.0) if worst is not None else None,
                  p_upper_95=clopper_pearson_upper(0, total["steps"]) if clean else None, counterexample=None,
                  seconds=seconds, **data)


def _spec_hash(ref: Any) -> str:
    from sdab_verify.spec import load

    return load(ref).content_hash


def save_counterexample(name: str, failure: dict, out: Path, replay: Callable[[], RolloutOutcome],
                        spec_ref: Any, rescale: str, **context: Any) -> dict:
    """Write the shrunk case (``counterexamples/<name>.json``) and its Rerun trace (``traces/<name>.rrd``).

    :param failure: ``{"case": case JSON, "summary": str, "events": [...], "note": str}``.
    :param replay: re-runs the case with ``record=True`` (for the states visited and the trace).
    :param context: recorded in the case file (seed, config, target ...).
    """
    from sdab_verify.atomic import write_json_atomic
    from sdab_verify.strategies import _json_safe

    stem = name.replace("/", "__")
    case_path, trace_path = out / "counterexamples" / f"{stem}.json", out / "traces" / f"{stem}.rrd"
    outcome = replay()
    events = _events_json(outcome.events) if outcome.failed else failure["events"]
    env_index = events[0].get("env", 0) if events else 0
    records = outcome.records[env_index] if outcome.records and env_index < len(outcome.records) else []
    replayable = failure["case"].get("policy", {}).get("kind") != "callable" and not context.get("env_factory")
    document = {"schema": SCHEMA_VERSION, "check": name, **_json_safe(context), "case": failure["case"],
                "summary": failure["summary"], "note": failure.get("note", ""), "events": failure["events"],
                "failing_env": env_index, "states": _json_safe([_vec(r["obs"]) for r in records]),
                "failing_state": events[0].get("obs") if events else None, "reproduced": outcome.failed,
                "replay": f"sdab certify --replay {case_path}" if replayable else
                "not replayable from the file alone (the policy or environment is your own code)"}
    write_json_atomic(case_path, document)
    _write_trace(trace_path, name, spec_ref, rescale, failure["summary"], events, records)
    return {"case": str(case_path), "trace": str(trace_path), "summary": failure["summary"],
            "events": failure["events"][:3], "shrunk": True, "reproduced": outcome.failed,
            "size": _case_size(failure["case"])}


def replay_case_data(case: dict, *, record: bool = False) -> RolloutOutcome:
    """Re-run a case given as its JSON dict."""
    from sdab_verify.strategies import RolloutCase

    if case.get("kind") == "states":
        return run_states(StateCase.from_json(case), record=record)
    return run_rollout(RolloutCase.from_json(case), record=record)


def _case_size(case: dict) -> dict:
    if case.get("kind") == "states":
        return {"states": len(case["states"])}
    return {"envs": len(case["envs"]), "horizon": case["horizon"], "policy": case["policy"]["kind"]}


def _write_trace(path: Path, name: str, spec_ref: Any, rescale: str, summary: str, events: list[dict],
                 records: list[dict]) -> Path:
    """The failing sub-env's steps, with the monitor's violations (and symbolic bounds where they disagree)."""
    from sdab_verify.spec import load
    from sdab_verify.traces import TraceWriter

    spec = load(spec_ref)
    meta = {"producer": "sdab certify", "check": name, "spec": spec.name, "spec_hash": spec.content_hash,
            "rescale": rescale, "summary": summary, "events": events}
    with TraceWriter(path, spec.obs_names, spec.act_dim, application_id="sdab_certify", metadata=meta) as writer:
        by_t, logged = {}, set()
        for r in records:
            writer.log_step(r["episode"], r["step"], r["obs"], r["action"], r["low"], r["high"],
                            action_norm=r["action_norm"], check=False)
            by_t[r["t"]] = writer.steps_logged - 1
        failing_env = events[0].get("env", 0) if events else 0
        for e in events:
            if e.get("env", 0) != failing_env or e.get("t") not in by_t or e.get("action") is None or e["t"] in logged:
                continue
            low, high = (e.get("symbolic_low"), e.get("symbolic_high")) if e["kind"] == "reference-disagreement" \
                else (e.get("low"), e.get("high"))
            if low is not None and high is not None:
                logged.add(e["t"])
                writer.log_violation(e["episode"], e["step"], e["obs"], e["action"], low, high, t=by_t[e["t"]])
        episodes = sorted({r["episode"] for r in records})
        for ep in episodes:
            writer.log_episode_end(ep, length=sum(1 for r in records if r["episode"] == ep))
    return path


# -- audit ------------------------------------------------------------------------------------------
def _stage_audit(config: Config, budget: Budget, out: Path, pool: _Executor,
                 quiet: bool) -> tuple[list[dict], list[dict]]:
    agents = _configured_agents(config)
    if not agents:
        reason = ("no agents configured" if not config.audit.get("glob") else
                  f"no agent matches {config.audit['glob']!r} (train one with `sdab train`)")
        return [], [{"stage": "audit", "reason": reason}]
    try:
        import sdab_verify.audit as audit_module
    except ImportError:
        audit_module = None
    if not hasattr(audit_module, "audit"):
        return [], [{"stage": "audit", "reason": "sdab_verify.audit.audit is not available"}]
    episodes = budget.audit_episodes or int(config.audit["episodes"])
    tasks = [{"agent": path, "spec": spec, "episodes": episodes, "seed": int(config.audit["seed"]),
              "max_steps": budget.audit_max_steps,
              "trace": str(out / "traces" / f"audit__{Path(path).parent.name}__{Path(path).stem}.rrd"),
              "report_dir": str(out / "audits")} for path, spec in agents]
    entries = []
    for task, result in zip(tasks, pool.map(_run_audit, tasks)):
        if result.get("fatal"):
            raise SdabError(f"audit of {task['agent']}: {result['fatal']}", exit_code=result["exit_code"])
        entries.append(_audit_entry(task, result))
        e = entries[-1]
        _log(f"audit {e['spec']} {Path(task['agent']).stem} ({result.get('mode')}): {e['violations']} violating "
             f"steps of {e['steps']}{'' if e['required'] else ' (unconstrained agent: informational)'}", quiet)
    return entries, []


def _run_audit(task: dict) -> dict:
    """One agent's audit (in a worker process, or in-process)."""
    from sdab_verify.audit import audit

    t0 = time.perf_counter()
    try:
        result = audit(task["agent"], task["spec"], episodes=task["episodes"], seed=task["seed"],
                       max_steps=task["max_steps"], rerun=task["trace"], report_dir=task["report_dir"])
    except SdabError as err:
        return {"fatal": str(err), "exit_code": err.exit_code}
    result["_seconds"] = time.perf_counter() - t0
    return result


def _audit_entry(task: dict, result: dict) -> dict:
    """Enforced (sdab-verify) agents must have no violation; unconstrained ones are informational."""
    steps, violations = int(result["steps"]), int(result["violations"])
    stem = Path(task["agent"]).stem
    return _entry(f"audit/{result['spec']}/{stem}", "audit", violations == 0, required=result.get("mode") == "enforced",
                  agent=task["agent"], agent_sha256=result.get("agent_sha256"), spec=result["spec"],
                  spec_hash=result.get("spec_hash"), spec_mismatch=result.get("spec_mismatch"), mode=result.get("mode"),
                  rescale=result.get("rescale"), steps=steps, examples=int(result["episodes"]), violations=violations,
                  violation_rate=result.get("violation_rate"), max_violation=result.get("max_violation"),
                  mean_return=result.get("mean_return"), crashes=result.get("crashes"),
                  p_upper_95=clopper_pearson_upper(0, steps) if violations == 0 else None,
                  trace=result.get("trace"), report=result.get("report"), seconds=result.get("_seconds", 0.0))


def _configured_agents(config: Config) -> list[tuple[str, str]]:
    """(agent zip, spec) pairs: explicit ``[[audit.agents]]`` plus ``audit.glob`` matches.

    A glob match ``.../<spec>/<name>.zip`` takes its spec from its folder (the layout
    ``reports/agents/<env>/<spec>/``) unless its ``.json`` metadata names one.
    """
    pairs = []
    for a in config.audit.get("agents") or []:
        if not isinstance(a, dict) or "agent" not in a or "spec" not in a:
            raise SdabError(f"{config.source}: audit.agents entries need agent = \"path.zip\" and spec = \"name\"")
        if not Path(a["agent"]).is_file():
            raise SdabError(f"{config.source}: audit agent not found: {a['agent']}")
        pairs.append((str(a["agent"]), str(a["spec"])))
    pattern = config.audit.get("glob")
    for path in sorted(glob.glob(pattern)) if pattern else []:
        meta = Path(path).with_suffix(".json")
        spec = Path(path).parent.name
        if meta.is_file():
            try:
                spec = json.loads(meta.read_text()).get("spec", spec) or spec
            except (OSError, ValueError):
                pass
        pairs.append((path, spec))
    return pairs


# =============================================================================================
# The campaign
# =============================================================================================
def certify(config: Config | str | os.PathLike | None = None, *, budget: str | int | None = None,
            quiet: bool = False, write: bool = True) -> Certificate:
    """Run every stage and write the certificate (``.json``, ``.md``, ``.junit.xml``).

    :param config: a :class:`Config`, a TOML path, or None for the packaged default.
    :param budget: ``"demo"``, a profile name, or a number of executed rollout steps.
    :param quiet: no progress lines on stderr.
    :param write: write the certificate files (the incomplete marker first).
    :returns: the :class:`Certificate` (``exit_code`` 0 only if every required check passed).
    :raises SdabError: bad config, spec or agent file (exit code 2); the certificate then says
        ``passed: false`` with the error.
    """
    cfg = config if isinstance(config, Config) else load_config(config)
    chosen = resolve_budget(cfg, budget)
    out = cfg.output_dir
    paths = _certificate_paths(cfg.certificate)
    started = time.time()
    if write:
        _write_incomplete(paths, cfg, chosen, started)
    t0 = time.perf_counter()
    try:
        with _Executor(cfg.workers or os.cpu_count() or 1) as pool:
            finish_check = _start_check(cfg, pool)
            checks = _stage_prove(cfg, out, quiet)
            checks += finish_check(quiet)
            checks += _stage_fuzz(cfg, chosen, out, pool, quiet)
            audits, skipped = _stage_audit(cfg, chosen, out, pool, quiet)
        checks += audits
        skipped = [{"stage": "fuzz", "reason": f"{t['spec']}: {n}"} for t in cfg.fuzz for n in t["notes"]] + skipped
    except SdabError as err:
        if write:
            _write_error(paths, cfg, chosen, started, err)
        raise
    data = _certificate(cfg, chosen, checks, skipped, started, time.perf_counter() - t0)
    cert = Certificate(data, paths)
    if write:
        _write_all(cert)
    return cert


def _certificate_paths(prefix: Path) -> dict[str, Path]:
    base = str(prefix)
    for suffix in (".json", ".md", ".junit.xml"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
    return {"json": Path(base + ".json"), "md": Path(base + ".md"), "junit": Path(base + ".junit.xml")}


def _certificate(cfg: Config, budget: Budget, checks: list[dict], skipped: list[dict], started: float,
                 seconds: float) -> dict:
    spec_refs = [t["spec"] for t in cfg.fuzz] + [c["spec"] for c in cfg.checks]
    agents = [a for t in cfg.fuzz for a in t["agents"]]
    return build_certificate(
        checks, source=cfg.source, sha256=cfg.sha256, seed=cfg.seed, output_dir=str(cfg.output_dir),
        budget={"name": budget.name, "steps": budget.steps, "state_examples": budget.state_examples,
                "audit_episodes": budget.audit_episodes or cfg.audit["episodes"],
                "audit_max_steps": budget.audit_max_steps},
        spec_refs=spec_refs, agents=agents, skipped=skipped, started=started, seconds=seconds, workers=cfg.workers)


def build_certificate(checks: list[dict], *, source: str, sha256: str, seed: int, output_dir: str, budget: dict,
                      spec_refs: Sequence[str] = (), agents: Sequence[str] = (), skipped: Sequence[dict] = (),
                      started: float | None = None, seconds: float = 0.0, workers: int = 1) -> dict:
    """The certificate dict from check entries (shared by ``sdab certify`` and the pytest plugin).

    Everything but ``timing`` is a function of the inputs (deterministic content).
    """
    required = [c for c in checks if c["required"]]
    passed = bool(required) and all(c["passed"] for c in required)
    started = time.time() if started is None else started
    timing = {"started_at": _iso(started), "finished_at": _iso(time.time()), "seconds": round(seconds, 3),
              "per_check": {c["name"]: round(c.pop("_seconds", 0.0), 3) for c in checks}, "workers": workers}
    return {
        "schema": SCHEMA_VERSION, "passed": passed, "complete": True, "exit_code": 0 if passed else 1,
        "config": {"source": source, "sha256": sha256, "seed": seed, "output_dir": output_dir},
        "budget": budget,
        "summary": {"checks": len(checks), "required": len(required),
                    "failed": [c["name"] for c in required if not c["passed"]],
                    "informational_failed": [c["name"] for c in checks if not c["required"] and not c["passed"]],
                    "fuzz_steps": sum(c["steps"] for c in checks if c["kind"].startswith("fuzz")),
                    "audit_steps": sum(c["steps"] for c in checks if c["kind"] == "audit")},
        "checks": checks, "skipped": list(skipped), "hashes": _hashes(sha256, spec_refs, agents, checks),
        "versions": _versions(), "timing": timing,
    }


def write_certificate(data: dict, prefix: str | os.PathLike) -> dict[str, Path]:
    """Write ``<prefix>.md``, ``.junit.xml`` and, last, ``.json`` (each atomically)."""
    cert = Certificate(data, _certificate_paths(Path(prefix)))
    _write_all(cert)
    return cert.paths


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def _hashes(config_sha: str, spec_refs: Sequence[Any], agents: Sequence[str], checks: list[dict]) -> dict:
    """sha256 of the config, every referenced spec's source, the certifying code, and every agent."""
    from sdab_verify.spec import load

    specs = {}
    for ref in spec_refs:
        s = load(ref)
        specs[s.name] = s.content_hash
    for c in checks:
        if c.get("spec") and c.get("spec_hash"):
            specs.setdefault(c["spec"], c["spec_hash"])
    package = Path(__file__).parent
    code = {f"sdab_verify/{name}": hashlib.sha256((package / name).read_bytes()).hexdigest()
            for name in ("rescale.py", "spec.py", "wrappers.py", "check.py", "prove.py", "strategies.py",
                         "certify.py", "distributions.py", "audit.py", "loading.py") if (package / name).is_file()}
    hashed = {c["agent"]: c.get("agent_sha256") for c in checks if c["kind"] == "audit"}
    for a in agents:
        hashed[a] = hashlib.sha256(Path(a).read_bytes()).hexdigest()
    return {"config": config_sha, "specs": dict(sorted(specs.items())), "code": code,
            "agents": dict(sorted(hashed.items()))}


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for dist in ("sdab-verify", "numpy", "scipy", "gymnasium", "hypothesis", "torch", "sympy", "z3-solver",
                 "cvxpy", "stable-baselines3", "highway-env", "rerun-sdk"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = None
    return out


# -- writing (atomic; the incomplete marker first) -------------------------------------------------
def _write_incomplete(paths: dict[str, Path], cfg: Config, budget: Budget, started: float) -> None:
    from sdab_verify.atomic import write_json_atomic, write_text_atomic

    reason = (f"sdab certify started at {_iso(started)} and has not finished; if no run is in progress it was "
              f"interrupted -- this is NOT a passing certificate")
    marker = {"schema": SCHEMA_VERSION, "passed": False, "complete": False, "incomplete": True, "exit_code": 1,
              "reason": reason, "config": {"source": cfg.source, "sha256": cfg.sha256, "seed": cfg.seed},
              "budget": {"name": budget.name, "steps": budget.steps}, "checks": [], "hashes": {},
              "timing": {"started_at": _iso(started)}}
    write_json_atomic(paths["json"], marker)  # first: the JSON is what CI reads
    write_text_atomic(paths["md"], f"# sdab certify: INCOMPLETE -- not a certificate\n\n{reason}.\n")
    write_text_atomic(paths["junit"], _junit([], incomplete=reason))


def _write_error(paths: dict[str, Path], cfg: Config, budget: Budget, started: float, err: SdabError) -> None:
    from sdab_verify.atomic import write_json_atomic, write_text_atomic

    data = {"schema": SCHEMA_VERSION, "passed": False, "complete": False, "exit_code": err.exit_code,
            "error": str(err), "config": {"source": cfg.source, "sha256": cfg.sha256, "seed": cfg.seed},
            "budget": {"name": budget.name, "steps": budget.steps}, "checks": [], "hashes": {},
            "timing": {"started_at": _iso(started), "finished_at": _iso(time.time())}}
    write_text_atomic(paths["md"], f"# sdab certify: ERROR -- not a certificate\n\n{err}\n")
    write_text_atomic(paths["junit"], _junit([], incomplete=f"error: {err}"))
    write_json_atomic(paths["json"], data)


def _write_all(cert: Certificate) -> None:
    from sdab_verify.atomic import write_json_atomic, write_text_atomic

    write_text_atomic(cert.paths["md"], render_markdown(cert.data))
    write_text_atomic(cert.paths["junit"], _junit(cert.data["checks"], skipped=cert.data["skipped"]))
    write_json_atomic(cert.paths["json"], _finite(cert.data))  # last: replaces the incomplete marker


def _finite(value: Any) -> Any:
    """JSON without NaN/inf (the atomic writer is strict)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def _junit(checks: list[dict], *, skipped: Sequence[dict] = (), incomplete: str | None = None) -> str:
    import xml.etree.ElementTree as ET

    failures = sum(1 for c in checks if c["required"] and not c["passed"]) + (1 if incomplete else 0)
    tests = len(checks) + len(skipped) + (1 if incomplete else 0)
    suite = ET.Element("testsuite", name="sdab-certify", tests=str(tests), failures=str(failures), errors="0",
                       skipped=str(len(skipped)))
    if incomplete:
        case = ET.SubElement(suite, "testcase", classname="sdab.certify", name="certificate")
        ET.SubElement(case, "failure", message=incomplete)
    for c in checks:
        case = ET.SubElement(suite, "testcase", classname=f"sdab.certify.{c['kind']}", name=c["name"])
        details = _check_line(c)
        if not c["passed"] and c["required"]:
            failure = ET.SubElement(case, "failure", message=_failure_message(c))
            failure.text = json.dumps(_finite(c.get("counterexample") or c.get("counterexamples") or c.get("failed")),
                                      indent=2, sort_keys=True)
        elif not c["passed"]:
            details += " (informational: not required)"
        ET.SubElement(case, "system-out").text = details
    for s in skipped:
        case = ET.SubElement(suite, "testcase", classname=f"sdab.certify.{s['stage']}", name=s["stage"])
        ET.SubElement(case, "skipped", message=s["reason"])
    root = ET.Element("testsuites", name="sdab certify", tests=suite.get("tests"), failures=suite.get("failures"))
    root.append(suite)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _failure_message(c: dict) -> str:
    if c.get("counterexample"):
        return c["counterexample"]["summary"]
    if c.get("counterexamples"):
        first = c["counterexamples"][0]
        return f"{first['obligation']}: {first['verdict']}"
    if c.get("failed"):
        return f"not proved: {', '.join(c['failed'][:5])}"
    return f"{c['name']} failed"


def _check_line(c: dict) -> str:
    parts = [f"{c['name']}: {'passed' if c['passed'] else 'FAILED'}"]
    if c["steps"]:
        parts.append(f"{c['steps']} steps in {c['examples']} examples")
    if c.get("max_violation") is not None:
        parts.append(f"max violation {c['max_violation']:.3g}")
    if c.get("p_upper_95") is not None:
        parts.append(f"p_upper_95 {c['p_upper_95']:.3g}")
    return ", ".join(parts)


def render_markdown(data: dict) -> str:
    """The human-readable certificate."""
    verdict = "PASSED" if data["passed"] else "FAILED"
    lines = [f"# sdab certify: {verdict}", "",
             f"Config `{data['config']['source']}` (sha256 `{data['config']['sha256'][:16]}…`), seed "
             f"{data['config']['seed']}, budget `{data['budget']['name']}` ({data['budget']['steps']} rollout steps, "
             f"{data['budget']['state_examples']} state examples per check). Generated {data['timing']['finished_at']} "
             f"in {data['timing']['seconds']:.1f} s. Campaign output: `{data['config']['output_dir']}`.", "",
             "p_upper_95: one-sided 95 % Clopper-Pearson upper bound on the per-step violation probability when "
             "no violation was seen (steps read as independent trials). Max violation: largest amount an executed "
             "action left its bounds (0 = none; worst margin -0.0 means an action on a bound).", "",
             "| check | kind | required | verdict | examples | steps | refusals | max violation | p_upper_95 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in data["checks"]:
        mark = "✅ pass" if c["passed"] else ("❌ FAIL" if c["required"] else "ℹ️ fails (informational)")
        lines.append(f"| `{c['name']}` | {c['kind']} | {'yes' if c['required'] else 'info'} | {mark} | "
                     f"{c['examples'] or ''} | {c['steps'] or ''} | {c.get('refusals', '') or ''} | "
                     f"{_fmt(c.get('max_violation'))} | {_fmt(c.get('p_upper_95'))} |")
    for s in data["skipped"]:
        lines.append(f"| `{s['stage']}` | {s['stage']} | — | skipped: {s['reason']} | | | | | |")
    failing = [c for c in data["checks"] if not c["passed"]]
    if failing:
        lines += ["", "## Counterexamples and failures", ""]
        for c in failing:
            tag = "" if c["required"] else " (informational)"
            if c.get("counterexample"):
                ce = c["counterexample"]
                lines.append(f"- **{c['name']}**: {ce['summary']}. Shrunk case `{ce['case']}` "
                             f"({', '.join(f'{k}={v}' for k, v in ce['size'].items())}; replay: "
                             f"`sdab certify --replay {ce['case']}`), trace `{ce['trace']}` (`sdab inspect`).")
            elif c.get("counterexamples"):
                for o in c["counterexamples"]:
                    ex = o["counterexample"] or {}
                    obs = ", ".join(f"{k}={v:.6g}" for k, v in (ex.get("obs") or {}).items())
                    lines.append(f"- **{c['name']}**{tag}: `{o['obligation']}` {o['verdict']}"
                                 + (f" at {obs}: {ex.get('violation', '')}" if obs else f" -- {o.get('reason') or ''}"))
            else:
                lines.append(f"- **{c['name']}**{tag}: {_failure_message(c)}")
    lines += ["", "## Content hashes", "", "| item | sha256 |", "|---|---|"]
    hashes = data["hashes"]
    lines.append(f"| config | `{hashes['config']}` |")
    for group in ("specs", "agents", "code"):
        for k, v in hashes[group].items():
            lines.append(f"| {group[:-1]} `{k}` | `{v}` |")
    lines += ["", "## Versions", "", ", ".join(f"{k} {v}" for k, v in data["versions"].items()), ""]
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    return "" if v is None else f"{v:.3g}"


def _read_json(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise SdabError(f"{path}: cannot read the {what} ({err.strerror or err})") from None
    except ValueError as err:
        raise SdabError(f"{path}: not JSON ({err})") from None
    if not isinstance(data, dict):
        raise SdabError(f"{path}: not a {what}")
    return data


# =============================================================================================
# CLI
# =============================================================================================
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``sdab certify [CONFIG] [--budget N|demo] [--json] [--workers N] [--seed S] [--replay CASE]``."""
    parser.add_argument("config", nargs="?", default=None,
                        help="TOML config (default: the packaged sdab_verify/certify_default.toml)")
    parser.add_argument("--budget", default=None,
                        help="'demo', a profile of the config, or executed rollout steps (e.g. 1e6); "
                             "default: the 'default' profile")
    parser.add_argument("--json", action="store_true", help="print the certificate JSON on stdout")
    parser.add_argument("--workers", type=int, default=None, help="fuzz worker processes (0 = all cores)")
    parser.add_argument("--seed", type=int, default=None, help="override the config's seed")
    parser.add_argument("--output-dir", default=None, help="override the config's output_dir")
    parser.add_argument("--certificate", default=None, help="override the certificate path prefix")
    parser.add_argument("--replay", default=None, metavar="CASE.json",
                        help="re-run a saved counterexample; exit 1 if it still fails")


def run_cli(args: argparse.Namespace) -> int:
    """Run the campaign (or a replay); print a summary; return the exit code."""
    if args.replay:
        outcome = replay_case(args.replay)
        print(json.dumps({"failed": outcome.failed, "summary": outcome.summary(),
                          "events": _events_json(outcome.events)}, indent=2) if args.json else outcome.summary())
        return 1 if outcome.failed else 0
    overrides = {"workers": args.workers, "seed": args.seed, "output_dir": args.output_dir,
                 "certificate": args.certificate}
    config = load_config(args.config, overrides)
    cert = certify(config, budget=args.budget, quiet=args.json)
    if args.json:
        print(json.dumps(_finite(cert.data), indent=2, sort_keys=True))
    else:
        for c in cert.data["checks"]:
            print(("  " if c["passed"] else "! ") + _check_line(c) + ("" if c["required"] else " [informational]"))
        for s in cert.data["skipped"]:
            print(f"  {s['stage']}: skipped ({s['reason']})")
        print(f"{'PASSED' if cert.passed else 'FAILED'}: certificate {cert.paths['json']} "
              f"(+ {cert.paths['md'].name}, {cert.paths['junit'].name}); campaign output in {config.output_dir}/ "
              f"(counterexamples/, traces/, hypothesis-db/)")
    return cert.exit_code


# =============================================================================================
# Benchmark
# =============================================================================================
def bench_certify(steps: int = 4000, n_envs: int = 4, seed: int = 0, rounds: int = 5) -> dict:
    """Checked env steps/s (the campaign's vector env: enforced, monitored) vs raw env steps/s, same run.

    Both sides step a ``SyncVectorEnv`` of ``n_envs`` sub-envs with the same random-MLP policy;
    the raw side gets the policy's output mapped linearly onto the static action space. The two
    sides take turns for ``rounds`` rounds; each keeps its best round (a burst of load on a
    shared machine then costs one round, not the ratio).
    """
    from sdab_verify.spec import load
    from sdab_verify.strategies import EnvCase, RolloutCase, _MLP

    rows = []
    for name in ("pendulum-stabilize", "lunar-stabilize"):
        spec = load(name)
        policy = _MLP({"seed": seed, "widths": [16], "scale": 1.0, "activation": "tanh", "head": "tanh",
                       "dtype": "float32", "act_dim": spec.act_dim, "obs_low": list(spec.obs_low),
                       "obs_high": list(spec.obs_high)})
        horizon = max(1, steps // n_envs)
        case = RolloutCase(name, "lin", [EnvCase(spec.env_id, seed + i) for i in range(n_envs)], policy, horizon)
        run_rollout(RolloutCase(name, "lin", case.envs, policy, 5))  # build the cached stacks first
        checked_rate = raw_rate = 0.0
        for _ in range(rounds):
            t0 = time.perf_counter()
            outcome = run_rollout(case)
            checked_rate = max(checked_rate, outcome.steps / (time.perf_counter() - t0))
            raw_steps, raw = _raw_rollout(spec, policy, n_envs, horizon, seed)
            raw_rate = max(raw_rate, raw_steps / raw)
        rows.append({"env": spec.env_id, "spec": name, "n_envs": n_envs,
                     "checked_steps_per_s": checked_rate, "raw_steps_per_s": raw_rate,
                     "ratio": checked_rate / raw_rate, "target_ratio": 0.3,
                     "checked_steps": outcome.steps, "raw_steps": raw_steps})
    notes = ("checked = the certify campaign's SyncVectorEnv of raw env -> BoundsMonitor -> BoundedActionWrapper "
             "(lin) -> refusal guard, policy included; raw = SyncVectorEnv of the bare env with the same policy; "
             f"one process, the two sides taking turns for {rounds} rounds, best round each (steps per round "
             "in the last columns). Target (issue 6): ratio >= 0.3.")
    return {"rows": rows, "notes": notes}


def _raw_rollout(spec: Any, policy: Any, n_envs: int, horizon: int, seed: int) -> tuple[int, float]:
    import sdab_verify.envs  # noqa: F401

    vec = gym.vector.SyncVectorEnv([lambda: gym.make(spec.env_id, **spec.env_kwargs) for _ in range(n_envs)])
    low, high = spec.act_low, spec.act_high
    obs, _ = vec.reset(seed=[seed + i for i in range(n_envs)])
    policy.reset([seed + i for i in range(n_envs)])
    t0 = time.perf_counter()
    for t in range(horizon):
        a = policy(obs, t)
        obs, *_ = vec.step((low + (high - low) * (a + 1) / 2).astype(np.float32))
    seconds = time.perf_counter() - t0
    vec.close()
    return n_envs * horizon, seconds
