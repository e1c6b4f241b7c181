"""The fuzz harness: gymnasium environments under the real enforcement wrapper and monitor.

One stack per sub-env, in :func:`sdab_verify.wrappers.make_env`'s order::

    raw env -> Adapter (applies an EnvCase) -> BoundsMonitor -> BoundedActionWrapper -> Guard

:func:`run_rollout` steps a :class:`~sdab_verify.fuzz.cases.RolloutCase` in a gymnasium
``SyncVectorEnv`` of such stacks; :func:`run_states` feeds a :class:`~sdab_verify.fuzz.cases.StateCase`
through a stand-in env (:class:`StateEnv`). The :class:`Guard` turns what the monitor saw into
events (violation, reference disagreement, action outside the action space, a valid action refused,
an enforcement error); the monitor never calls the rescaler, so it is an independent witness.
Stacks are cached per process (building a highway env takes seconds).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from sdab_verify.errors import SdabError, SpecError
from sdab_verify.fuzz.cases import RolloutCase, StateCase, vec
from sdab_verify.spec import Spec
from sdab_verify.vocab import json_safe
from sdab_verify.wrappers import MonitorStats

__all__ = [
    "RolloutOutcome",
    "Adapter",
    "StateEnv",
    "Guard",
    "run_rollout",
    "run_states",
    "replay_case_data",
    "isolate",
    "guarded",
    "events_json",
    "drop_stacks",
    "env_dtypes",
]

_STATE_DOMAIN = "sdab-states"


@dataclass
class RolloutOutcome:
    """What the monitors saw in one (or, summed, many) runs.

    The counters are the monitors' own :class:`~sdab_verify.wrappers.MonitorStats` (one
    definition); this adds only what the harness itself sees around the wrapper.

    :param stats: the monitors' counters, merged over sub-envs (and runs, by :meth:`add`).
    :param refusals: invalid normalized actions the wrapper refused (nothing executed).
    :param outside_domain: executed steps whose state lies outside the spec's declared domain (the
        check stage's proofs do not cover them; a wrong environment shows here).
    :param events: the failures, in order: ``violation``, ``reference-disagreement``,
        ``outside-action-space``, ``refused-valid-action``, ``spec-error``, ``enforcement-error``,
        ``error`` (each a dict with the env index, episode, step, state, actions, bounds, detail).
    :param records: with ``record=True``, every executed step per sub-env (for traces and cases).
    :param vector_steps: steps of the vector env in a rollout (its horizon, cut at a failure).

    >>> from sdab_verify.wrappers import MonitorStats
    >>> total = RolloutOutcome()
    >>> total.add(RolloutOutcome(MonitorStats(steps=3, violating_steps=1, worst_margin=[0.5, -1.0]), refusals=2))
    >>> total.steps, total.violations, total.refusals, total.worst_margin
    (3, 1, 2, 0.5)
    """

    stats: MonitorStats = field(default_factory=MonitorStats)
    refusals: int = 0
    outside_domain: int = 0
    events: list[dict] = field(default_factory=list)
    records: list[list[dict]] | None = None
    vector_steps: int = 0

    # -- the monitors' counters, under the names the certificate records ------------------------
    @property
    def steps(self) -> int:
        """Monitored steps (non-finite actions included: they are stopped, and counted)."""
        return self.stats.steps

    @property
    def violations(self) -> int:
        """Steps with an action outside its bounds (``stats.violating_steps``, not violating dims)."""
        return self.stats.violating_steps

    @property
    def outside_action_space(self) -> int:
        return self.stats.outside_action_space

    @property
    def reference_checks(self) -> int:
        return self.stats.reference_checks

    @property
    def reference_disagreements(self) -> int:
        return self.stats.reference_disagreements

    @property
    def reference_max_deviation(self) -> float:
        return self.stats.reference_max_deviation

    @property
    def worst_margin(self) -> float:
        """The largest margin over all dims and steps (``-inf`` when nothing was checked)."""
        return max(self.stats.worst_margin, default=-math.inf)

    @property
    def failed(self) -> bool:
        return bool(self.events)

    def add(self, other: RolloutOutcome) -> None:
        """Accumulate counts (events, records and vector steps are not accumulated)."""
        self.stats = self.stats.merge(other.stats)
        self.refusals += other.refusals
        self.outside_domain += other.outside_domain

    def summary(self) -> str:
        """One line: the first failure, or the counts."""
        if not self.events:
            return f"{self.steps} steps, no violation"
        e = self.events[0]
        where = f"env {e.get('env', 0)}, episode {e.get('episode')}, step {e.get('step')}"
        if e["kind"] == "violation":
            return (
                f"violation at {where}: executed a={e['action']} outside [a_L, a_U]=[{e['low']}, {e['high']}] "
                f"by {e['margin']:.3g} in dim {e['dim']}, state {e['obs']}"
            )
        return f"{e['kind']} at {where}: {e.get('detail', '')} (state {e.get('obs')})"


class Adapter(gym.Wrapper):
    """Innermost: applies an EnvCase (seed, parameters, initial state) on the first reset after ``set_case``."""

    def __init__(self, env: gym.Env, family: Any, fixed: dict[str, Any] | None = None) -> None:
        super().__init__(env)
        self.family, self.case, self._fresh = family, None, False
        self.fixed = dict(fixed or {})  # the spec's env_kwargs: the family never overrides them

    def set_case(self, case: Any) -> None:
        self.case, self._fresh = case, True

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        fresh, case = self._fresh, self.case
        if self.family is not None and case is not None:
            self.family.before_reset(self.env, case.params, case.state if fresh else None, self.fixed)
        obs, info = self.env.reset(seed=case.seed if fresh else seed, options=options)
        if fresh and self.family is not None and case.state is not None:
            new = self.family.after_reset(self.env, case.state)
            obs = obs if new is None else new
        self._fresh = False
        return obs, info


class StateEnv(gym.Env):
    """A stand-in environment whose observation is whatever ``reset(options={"obs": ...})`` sets."""

    def __init__(self, spec: Spec, obs_dtype: np.dtype, act_dtype: np.dtype) -> None:
        self.observation_space = gym.spaces.Box(
            spec.obs_low.astype(obs_dtype), spec.obs_high.astype(obs_dtype), dtype=obs_dtype
        )
        self.action_space = gym.spaces.Box(
            spec.act_low.astype(act_dtype), spec.act_high.astype(act_dtype), dtype=act_dtype
        )
        self._obs = np.zeros(spec.obs_dim, dtype=obs_dtype)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        self._obs = np.asarray(options["obs"], dtype=self.observation_space.dtype)
        return self._obs.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self._obs.copy(), 0.0, True, False, {}


class Guard(gym.Wrapper):
    """Outermost: counts the wrapper's refusals, turns monitor findings into events, records steps.

    An exception from the enforcement wrapper means nothing was executed; for an invalid
    normalized action (NaN, ±inf, outside [-1, 1]) with a RescaleError that is the documented
    behaviour (a refusal), anything else is a failure event.
    """

    def __init__(self, env: gym.Env, spec: Spec, monitor: Any) -> None:
        super().__init__(env)
        self.bound_spec, self.monitor = spec, monitor
        self._domain = list(zip(spec.obs_low.tolist(), spec.obs_high.tolist()))
        monitor.on_violation = self._on_violation
        self.begin(None, False)

    def begin(self, env_case: Any, record: bool, adapter: Adapter | None = None) -> None:
        if adapter is not None and env_case is not None:
            adapter.set_case(env_case)
        self.monitor.stats = MonitorStats(worst_margin=[-math.inf] * self.bound_spec.act_dim)
        self.events: list[dict] = []
        self.refusals = 0
        self.outside_domain = 0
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
        if self._obs is not None and self._outside_domain(self._obs):
            self.outside_domain += 1
        if stats.reference_disagreements > disagreements:
            self._disagreement(sdab)
        if stats.outside_action_space > outside:
            self._event(
                "outside-action-space",
                action=vec(sdab and sdab["action"]),
                detail="executed action outside the environment's action space",
            )
        if self.records is not None and sdab is not None:
            self.records.append(
                {
                    "episode": self.episode,
                    "step": self.episode_step,
                    "t": stats.steps - 1,
                    "obs": self._obs.astype(np.float64),
                    "action_norm": a.astype(np.float64),
                    "action": np.asarray(sdab["action"], np.float64),
                    "low": sdab["a_low"],
                    "high": sdab["a_high"],
                }
            )
        self._obs = np.asarray(obs)
        self.episode_step += 1
        return obs, reward, terminated, truncated, info

    def _outside_domain(self, obs: np.ndarray) -> bool:
        x = obs.reshape(-1).tolist()  # Python floats: ~1.5 us a step where numpy takes ~9
        return len(x) != len(self._domain) or not all(lo <= v <= hi for (lo, hi), v in zip(self._domain, x))

    # -- events ------------------------------------------------------------------------------
    def _event(self, kind: str, **data: Any) -> None:
        base = {
            "kind": kind,
            "episode": self.episode,
            "step": self.episode_step,
            "t": self.monitor.stats.steps - 1,
            "obs": vec(self._obs),
            "action_norm": vec(self._last_norm),
        }
        self.events.append({**base, **data})

    def _on_violation(self, v: Any) -> None:
        self._event("violation", action=v.action, low=v.low, high=v.high, margin=v.margin, dim=v.dim)

    def _disagreement(self, sdab: dict | None) -> None:
        from sdab_verify.wrappers import symbolic_evaluator

        ref_low, ref_high = symbolic_evaluator(self.bound_spec)(np.asarray(self._obs, np.float64))
        self._event(
            "reference-disagreement",
            action=vec(sdab and sdab["action"]),
            low=vec(sdab and sdab["a_low"]),
            high=vec(sdab and sdab["a_high"]),
            symbolic_low=vec(ref_low),
            symbolic_high=vec(ref_high),
            detail="the compiled bounds differ from the spec's symbolic form",
        )

    def _refused(self, a: np.ndarray, err: Exception) -> None:
        from sdab_verify.rescale import RescaleError

        valid = a.shape == (self.bound_spec.act_dim,) and bool(np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1))
        if isinstance(err, RescaleError) and not valid:
            self.refusals += 1
            return
        kind = (
            "refused-valid-action"
            if isinstance(err, RescaleError)
            else "spec-error"
            if isinstance(err, SpecError)
            else "enforcement-error"
        )
        self._event(kind, detail=f"{type(err).__name__}: {err}")


#: per-process cache of enforced env stacks: building envs (highway: seconds) per example is too slow
_STACKS: dict[tuple, tuple[Any, list[tuple[Guard, Adapter]]]] = {}
_SPACES: dict[tuple, tuple[np.dtype, np.dtype]] = {}


def _stack_key(spec: Spec, *parts: Any) -> tuple:
    return (id(spec), spec.content_hash, *parts)


def _guards(
    spec: Spec,
    rescale: str,
    anchor_fallback: str | None,
    reference_every: int,
    env_factory: Callable[[], gym.Env] | None,
    n: int,
) -> list[tuple[Guard, Adapter]]:
    key = _stack_key(spec, rescale, anchor_fallback, reference_every, id(env_factory) if env_factory else None)
    _, pool = _STACKS.setdefault(key, ((spec, env_factory), []))  # the key objects stay alive: ids stay unique
    while len(pool) < n:
        pool.append(_build_stack(spec, rescale, anchor_fallback, reference_every, env_factory))
    return pool[:n]


def _build_stack(
    spec: Spec,
    rescale: str,
    anchor_fallback: str | None,
    reference_every: int,
    env_factory: Callable[[], gym.Env] | None,
) -> tuple[Guard, Adapter]:
    """raw env -> Adapter -> BoundsMonitor -> BoundedActionWrapper -> Guard (make_env's order)."""
    import sdab_verify.envs  # noqa: F401 -- registers sdab/Highway-v0
    from sdab_verify.fuzz.families import FAMILIES
    from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor

    raw = env_factory() if env_factory is not None else gym.make(spec.env_id, **spec.env_kwargs)
    adapter = Adapter(raw, None if env_factory is not None else FAMILIES.get(spec.env_id), spec.env_kwargs)
    monitor = BoundsMonitor(adapter, spec, reference=reference_every > 0, reference_every=max(1, reference_every))
    wrapper = BoundedActionWrapper(monitor, spec, rescale, anchor_fallback=anchor_fallback)
    return Guard(wrapper, spec, monitor), adapter


def env_dtypes(spec: Spec) -> tuple[np.dtype, np.dtype]:
    """(observation dtype, action dtype) of the spec's real environment (made once per process)."""
    import sdab_verify.envs  # noqa: F401

    key = (spec.env_id, tuple(sorted(spec.env_kwargs.items())))
    if key not in _SPACES:
        try:
            env = gym.make(spec.env_id, **spec.env_kwargs)
        except Exception as err:  # noqa: BLE001 - gymnasium's errors for an unknown or broken id are many
            first = (str(err).splitlines() or [""])[0][:200]
            raise SdabError(
                f"spec {spec.name!r}: its environment {spec.env_id!r} cannot be made ({type(err).__name__}: {first})"
            ) from None
        try:
            _require_box_spaces(spec, env)
            _SPACES[key] = (np.dtype(env.observation_space.dtype), np.dtype(env.action_space.dtype))
        finally:
            env.close()
    return _SPACES[key]


def _require_box_spaces(spec: Spec, env: gym.Env) -> None:
    """The spec's env must act and observe in float Boxes of the spec's sizes: a Discrete action space
    (whose int64 dtype the states check took for the action dtype) or image observations are a wrong
    env for the spec, bad input -- not a check that passes or fails on something else."""
    act, obs = env.action_space, env.observation_space
    if not (isinstance(act, gym.spaces.Box) and act.shape == (spec.act_dim,) and act.dtype.kind == "f"):
        raise SdabError(
            f"spec {spec.name!r}: its environment {spec.env_id!r} has the action space {act}, "
            f"not a float Box of shape ({spec.act_dim},)"
        )
    if not (isinstance(obs, gym.spaces.Box) and int(np.prod(obs.shape)) == spec.obs_dim and obs.dtype.kind == "f"):
        raise SdabError(
            f"spec {spec.name!r}: its environment {spec.env_id!r} observes {obs}, "
            f"not a float Box of {spec.obs_dim} components"
        )


def run_rollout(
    case: RolloutCase, *, env_factory: Callable[[], gym.Env] | None = None, record: bool = False
) -> RolloutOutcome:
    """Run a :class:`~sdab_verify.fuzz.cases.RolloutCase` in a gymnasium ``SyncVectorEnv``.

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


def run_states(case: StateCase, *, record: bool = False) -> RolloutOutcome:
    """Feed each (state, ã) of ``case`` through the real wrapper and monitor; stop at the first failure."""
    from sdab_verify.spec import load
    from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor

    spec = load(case.spec)
    key = _stack_key(spec, _STATE_DOMAIN, case.rescale, case.anchor_fallback, case.reference_every)
    if key not in _STACKS:
        obs_dtype, act_dtype = env_dtypes(spec)
        monitor = BoundsMonitor(
            StateEnv(spec, obs_dtype, act_dtype),
            spec,
            reference=case.reference_every > 0,
            reference_every=max(1, case.reference_every),
        )
        wrapper = BoundedActionWrapper(monitor, spec, case.rescale, anchor_fallback=case.anchor_fallback)
        _STACKS[key] = ((spec,), [(Guard(wrapper, spec, monitor), None)])
    guard = _STACKS[key][1][0][0]
    guard.begin(None, record)
    for obs, action in zip(case.states, case.actions):
        guard.reset(options={"obs": obs})
        guard.step(action)
        if guard.events:
            break
    return _collect([guard], record)


def _collect(guards: Sequence[Guard], record: bool) -> RolloutOutcome:
    out = RolloutOutcome(records=[] if record else None)
    for i, g in enumerate(guards):
        out.add(RolloutOutcome(g.monitor.stats, g.refusals, g.outside_domain))
        out.events += [{"env": i, **e} for e in g.events]
        if record:
            out.records.append(g.records or [])
    return out


def replay_case_data(case: dict, *, record: bool = False) -> RolloutOutcome:
    """Re-run a case given as its JSON dict (``RolloutCase.to_json`` or ``StateCase.to_json``).

    :param case: the case dict.
    :param record: keep every executed step.
    :raises SdabError: not a replayable case.
    """
    try:
        if case.get("kind") == "states":
            parsed: Any = StateCase.from_json(case)
        else:
            parsed = RolloutCase.from_json(case)
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as err:
        raise SdabError(f"not a replayable sdab certify case ({type(err).__name__}: {err})") from None
    if isinstance(parsed, RolloutCase) and not parsed.envs:  # nothing can run (gymnasium raises IndexError)
        raise SdabError("the case has no environment: it executes no step, no evidence either way")
    from sdab_verify.fuzz.replay_checks import require_replayable  # the case file's fields, before it runs

    require_replayable(parsed)
    run = run_states if isinstance(parsed, StateCase) else run_rollout
    return guarded(run, parsed, record=record)  # a crash of the env or the policy: an error event, one line


def guarded(run: Callable[..., RolloutOutcome], case: Any, **kwargs: Any) -> RolloutOutcome:
    """``run(case, **kwargs)``, a crash of the rollout (the environment's reset or step, the policy)
    turned into an ``error`` event: a failure to report, never a traceback, wherever a case is run
    (the search, cutting the case down, the replay for its case file). Bad input (:class:`SdabError`)
    is raised as is.

    >>> def broken(case):
    ...     raise ValueError("boom")
    >>> guarded(broken, None).events[0]["detail"]
    'ValueError: boom'
    """
    try:
        return run(case, **kwargs)
    except SdabError:
        raise
    except Exception as err:  # noqa: BLE001 - whatever the user's env or policy raised
        return RolloutOutcome(events=[{"kind": "error", "detail": f"{type(err).__name__}: {err}"}])


def isolate(case: Any, outcome: RolloutOutcome, run: Callable[[Any], RolloutOutcome]) -> tuple[Any, RolloutOutcome]:
    """After hypothesis's shrinking: keep only the failing sub-env / state, cut the horizon at the failure.

    Sub-envs (and the states of a StateCase) are independent -- random policy streams are keyed
    by env seed -- so this is exact; it is kept only if the smaller case still fails.
    """
    first = outcome.events[0] if outcome.events else {}
    if isinstance(case, StateCase):
        i = int(first.get("episode", 0))
        if not 0 <= i < len(case.states) or len(case.states) == 1:
            return case, outcome
        smaller: Any = StateCase(
            case.spec, case.rescale, [case.states[i]], [case.actions[i]], case.anchor_fallback, case.reference_every
        )
    elif isinstance(case, RolloutCase):
        k = int(first.get("env", 0))
        horizon = outcome.vector_steps or case.horizon
        if (len(case.envs) == 1 and horizon == case.horizon) or not 0 <= k < len(case.envs):
            return case, outcome
        smaller = RolloutCase(
            case.spec, case.rescale, [case.envs[k]], case.policy, horizon, case.anchor_fallback, case.reference_every
        )
    else:
        return case, outcome
    again = guarded(run, smaller)
    return (smaller, again) if again.failed else (case, outcome)


def failure_record(
    case: Any, outcome: RolloutOutcome, note: str, run: Callable[[Any], RolloutOutcome]
) -> tuple[Any, dict]:
    """A failing search result as certify records it: the :func:`isolate`-d case, and its record
    (the case's JSON, the summary, the search's note and the first events, JSON-safe)."""
    case, outcome = isolate(case, outcome, run)
    record = {"case": case.to_json(), "summary": outcome.summary(), "note": note, "events": events_json(outcome.events)}
    return case, record


def events_json(events: list[dict]) -> list[dict]:
    """The first ten events, JSON-safe (for case files and certificates)."""
    return json_safe([{k: v for k, v in e.items()} for e in events[:10]])


def drop_stacks(env_factory: Callable[[], gym.Env]) -> None:
    """Close and forget the cached envs built by a user's factory (one per test)."""
    for key in [k for k, (keep, _) in _STACKS.items() if len(keep) > 1 and keep[1] is env_factory]:
        for guard, _ in _STACKS.pop(key)[1]:
            guard.close()
