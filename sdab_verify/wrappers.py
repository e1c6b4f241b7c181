"""The enforcement wrapper and the independent monitor (paper §3: the rescaling is part of the env).

``BoundedActionWrapper`` -- the agent's side. Action space ``Box(-1, 1, (act_dim,), float32)``
(normalized actions ã); observation space unchanged. Each step it evaluates the spec's bounds at the
current observation, rescales ã with the chosen σ into [a_L(s), a_U(s)] *in the dtype of the
wrapped env's action space*, and executes that. ``info["sdab"]`` carries ``a_low``, ``a_high``,
``action_norm`` and ``action`` (executed). The agent stores ã in its replay buffer.

``BoundsMonitor`` -- the auditor's side. Wrap it *inside* the enforcement wrapper (directly around
the raw env) so it sees exactly the action the environment executes. It re-evaluates the spec at
the observation it saw and compares, in exact float comparisons, with no tolerance; it never calls
the rescaler, so a broken rescaler cannot hide its own violations. Its counts are what tests and
reports trust. Optionally (``reference=True``) it also re-derives the bounds from the spec's
*symbolic* form (:func:`symbolic_evaluator`: sympy's mpmath printer, 30 significant digits) and
counts disagreements of the compiled evaluator.

Bad input: a NaN/inf/out-of-range normalized action, or one that is not one real number per action
dim (wrong size, complex, strings), raises :class:`~sdab_verify.rescale.RescaleError` (one line,
exit code 2 in the CLI) and nothing is executed; a non-finite observation or an empty interval
raises :class:`~sdab_verify.errors.SpecError`. Never an out-of-bounds action.

What both wrappers refuse when they are built (:class:`EnvLayoutError`, one line): an action space
that is not a float ``Box`` of the spec's shape (an integer Box: "round inward to the dtype" is a
float rule, and int64 executed 0 in [-1.5, -0.5]), an observation space of another size, and a
gymnasium ``ActionWrapper`` or ``ObservationWrapper`` *under* them: the spec's bounds are written
for the raw environment's observations (``NormalizeObservation`` would feed them running-normalized
ones) and the monitor must see the action the environment executes (``TransformAction`` would
change it after the check), nor one that executes an action on several states (``RepeatAction``,
``MaxAndSkipObservation``). Observations are copied (an in-place edit outside cannot move the
state the next bounds are evaluated at) and read flat, in the environment's order (a Box of shape
``(obs_dim, 1)`` is the same state as one of shape ``(obs_dim,)``). SB3's ``VecNormalize`` wraps
the vectorized env, outside every sub-env's enforcement, so the bounds always see raw observations.

Module length (~720 lines): the enforcement wrapper, the monitor, the input rules both apply (one
definition of what an observation and an action are) and the monitor's symbolic cross-check are
audited together (tests/test_wrappers.py, tests/test_enforce_round5.py). Splitting them would put
the two sides of one check in two files.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import zip_longest
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from sdab_verify.errors import SdabError, SpecError
from sdab_verify.rescale import METHODS, RescaleError, anchor_feasible, inward_to_dtype, rescale
from sdab_verify.vocab import margin

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

#: disagreement between compiled (float64) and symbolic (30-digit) bounds, in units of
#: max(1, |bound|), that counts as an evaluator bug. Not 1e-15: float64 evaluation of a bound is not
#: always that accurate. Next to a zero of a sqrt (the highway speed bound sqrt(v² - 2 b d) at the
#: braking distance) cancellation in the argument costs ~sqrt(eps · |terms|): hypothesis found a state
#: where the compiled v_U is 1.69e-7 and the exact one 1.32e-7 (3.6e-8 m/s apart). A wrong printer,
#: branch or constant is off by far more; the deviation actually seen is reported
#: (``MonitorStats.reference_max_deviation``, the certificate's ``reference_max_deviation``).
REFERENCE_RTOL = 1e-6

#: numpy dtype kinds read as real numbers (bool, signed, unsigned, float); complex, strings and
#: objects are refused rather than converted (numpy drops an imaginary part, parses "0.5")
_REAL_KINDS = frozenset("biuf")


class EnvLayoutError(SdabError, ValueError):
    """The environment cannot be enforced or monitored as given (its spaces, a wrapper under us).

    A ``ValueError`` (what these constructors always raised) and an :class:`SdabError` (one line)."""


class BoundedActionWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Normalized actions in, state-dependent bounded actions out.

    :param env: the environment, with a ``Box`` action space matching ``spec.act_dim``.
    :param spec: a loaded bound spec (:func:`sdab_verify.spec.load`).
    :param method: the rescaler: ``"lin"``, ``"pwl"``, ``"hyp"`` or ``"clip"`` (baseline).
    :param anchor_fallback: ``None`` (default) raises where the spec's anchor is infeasible for
        pwl/hyp; ``"clip"`` opts into moving it (counted in ``anchor_moved``, shown in ``info``).
    """

    def __init__(self, env: gym.Env, spec: Spec, method: str = "lin", anchor_fallback: str | None = None) -> None:
        # recorded, so that env.spec.make() / gymnasium.make(env.spec) rebuild the enforcement too
        # (gymnasium deep-copies the arguments: a built Spec's deep copy is the spec itself)
        gym.utils.RecordConstructorArgs.__init__(self, spec=spec, method=method, anchor_fallback=anchor_fallback)
        super().__init__(env)
        if method not in METHODS:
            raise ValueError(f"unknown rescaler {method!r}; choose one of {', '.join(METHODS)}")
        _require_fit(env, spec)
        space = env.action_space
        if space.dtype.kind != "f":
            raise EnvLayoutError(
                f"the enforcement needs a floating-point Box action space, the env's is {space.dtype} ({space}): "
                "the rescalers map onto real intervals and round inward to a float grid"
            )
        _require_raw_below(env, "the enforcement wrapper")
        _require_inside_action_space(spec, space)
        self.bound_spec, self.method, self.anchor_fallback = spec, method, anchor_fallback
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=space.shape, dtype=np.float32)
        self._env_dtype = space.dtype
        self._static = (np.asarray(space.low, np.float64), np.asarray(space.high, np.float64))
        if method == "clip" and not bool(np.all(np.isfinite(self._static))):
            raise EnvLayoutError(
                f"the clipping baseline maps ã linearly onto the env's action box, which must be finite: {space}"
            )
        self._obs: np.ndarray | None = None
        self._constant_anchor = _constant_anchor(spec)
        # bounds lie in the spec's box: where its width is finite, every interval's is; the clipping
        # baseline maps onto the env's box (which holds the spec's), so for it that box decides
        box = self._static if method == "clip" else (np.asarray(spec.act_low, np.float64), spec.act_high)
        with np.errstate(over="ignore"):
            self._box_overflows = not bool(np.all(box[1] - box[0] < math.inf))
        self.anchor_moved = 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        self._obs = None  # a reset that raises leaves no state to bound: step() is ResetNeeded, not stale bounds
        obs, info = self.env.reset(**kwargs)
        self._obs = _flat_obs(obs, self.bound_spec)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        action_norm = _real_action(action, self.bound_spec.act_dim, "normalized action")
        low, high = self.bound_spec.bounds(self._obs)
        executed = self.executed_action(action_norm, low, high)
        self._obs = None  # a step that raises may have moved the env: no stale state to bound next
        obs, reward, terminated, truncated, info = self.env.step(executed)
        info["sdab"] = {"a_low": low, "a_high": high, "action_norm": action_norm, "action": executed}
        self._obs = _flat_obs(obs, self.bound_spec)
        return obs, reward, terminated, truncated, info

    def executed_action(self, action_norm: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        """σ(ã; s) in the env's dtype, inside [low, high] exactly."""
        anchor = None
        if self.method in ("pwl", "hyp"):
            anchor = self._constant_anchor if self._constant_anchor is not None else self.bound_spec.anchor(self._obs)
        if anchor is not None and self.anchor_fallback is not None:
            self.anchor_moved += False in anchor_feasible(low, high, anchor, self.method).tolist()
        static = self._static if self.method == "clip" else (None, None)  # only the baseline maps onto it
        if self._box_overflows and (self.method == "clip" or not _finite_widths(low, high)):
            return self._halved(action_norm, low, high, anchor, static)
        return rescale(
            action_norm,
            low,
            high,
            self.method,
            anchor=anchor,
            anchor_fallback=self.anchor_fallback,
            dtype=self._env_dtype,
            action_low=static[0],
            action_high=static[1],
        )

    def _halved(self, action_norm: np.ndarray, low: np.ndarray, high: np.ndarray, anchor: Any, static: tuple) -> Any:
        """σ where high - low overflows float64 (a box of ±1.7e308): 2·σ(ã; low/2, high/2), which
        the rescaler refuses to compute on the full interval. Halving and doubling are exact for
        normal floats, so every rounding step is the one σ would make with an unbounded exponent;
        a subnormal end may round, hence the clamp into [low, high] rounded inward to the env's dtype
        (what keeps the bound hard, as in :func:`~sdab_verify.rescale.rescale`). σ_hyp refuses
        widths above 1e150 either way."""
        half = [None if v is None else np.asarray(v, np.float64) / 2 for v in (anchor, *static)]
        # the halving path runs where a width overflows: silence numpy's warnings for those steps
        with np.errstate(over="ignore", invalid="ignore"):
            lo_in, hi_in = inward_to_dtype(low, high, self._env_dtype)
        y = 2 * rescale(
            action_norm,
            low / 2,
            high / 2,
            self.method,
            anchor=half[0],
            anchor_fallback=self.anchor_fallback,
            dtype=np.float64,
            action_low=half[1],
            action_high=half[2],
        )
        return np.clip(y, lo_in, hi_in).astype(self._env_dtype)


@dataclass
class Violation:
    """One executed action outside its bounds (margin > 0 is by how much)."""

    step: int
    episode: int
    obs: list[float]
    action: list[float]
    low: list[float]
    high: list[float]
    margin: float
    dim: int


@dataclass
class MonitorStats:
    """What the monitor saw: counts, worst margins per action dim and the first violations.

    Field names are stable (training metadata and reports record them): ``steps`` (actions
    checked), ``violating_steps``, ``violations`` (violating dims), ``non_finite_actions``
    (actions stopped before execution: NaN/±inf, or not ``act_dim`` real numbers), ``outside_action_space``, ``reference_checks``
    (steps cross-checked against the symbolic form), ``reference_disagreements``,
    ``reference_max_deviation``.
    """

    steps: int = 0
    episodes: int = 0
    violations: int = 0
    violating_steps: int = 0
    outside_action_space: int = 0
    reference_disagreements: int = 0
    worst_margin: list[float] = field(default_factory=list)  # max over steps of max(low - a, a - high)
    first_violations: list[Violation] = field(default_factory=list)
    #: largest |compiled - symbolic| / max(1, |symbolic|) over the cross-checked steps (finite bounds)
    reference_max_deviation: float = 0.0
    reference_checks: int = 0
    non_finite_actions: int = 0

    @property
    def executed_steps(self) -> int:
        """Actions the environment actually executed (a non-finite one is stopped, not executed)."""
        return self.steps - self.non_finite_actions

    def merge(self, other: MonitorStats) -> MonitorStats:
        """The counts of both; margins per dim the larger (a dim only one side saw keeps its margin).

        >>> a = MonitorStats(steps=2, violating_steps=1, worst_margin=[0.5])
        >>> a.merge(MonitorStats(steps=1, worst_margin=[-1.0, 2.0])).counts()["steps"]
        3
        >>> a.merge(MonitorStats(worst_margin=[-1.0, 2.0])).worst_margin
        [0.5, 2.0]
        """
        worst = [max(a, b) for a, b in zip_longest(self.worst_margin, other.worst_margin, fillvalue=-math.inf)]
        return MonitorStats(
            steps=self.steps + other.steps,
            episodes=self.episodes + other.episodes,
            violations=self.violations + other.violations,
            violating_steps=self.violating_steps + other.violating_steps,
            outside_action_space=self.outside_action_space + other.outside_action_space,
            reference_disagreements=self.reference_disagreements + other.reference_disagreements,
            worst_margin=worst,
            first_violations=(self.first_violations + other.first_violations)[:KEEP_VIOLATIONS],
            reference_max_deviation=max(self.reference_max_deviation, other.reference_max_deviation),
            reference_checks=self.reference_checks + other.reference_checks,
            non_finite_actions=self.non_finite_actions + other.non_finite_actions,
        )

    def counts(self) -> dict[str, Any]:
        """The stable counters as a plain dict (for metadata and reports)."""
        return {
            "steps": self.steps,
            "executed_steps": self.executed_steps,
            "episodes": self.episodes,
            "violating_steps": self.violating_steps,
            "violations": self.violations,
            "non_finite_actions": self.non_finite_actions,
            "outside_action_space": self.outside_action_space,
            "reference_checks": self.reference_checks,
            "reference_disagreements": self.reference_disagreements,
            "reference_max_deviation": self.reference_max_deviation,
        }


KEEP_VIOLATIONS = 100
#: the sampled reference's default: the fraction of steps cross-checked (plus those near a threshold)
REFERENCE_RATE = 0.01
#: a step is "near a switching threshold" when some switching expression g has |g(s)| <= this
REFERENCE_NEAR = 1e-3
_GOLDEN = 0x9E3779B97F4A7C15  # Fibonacci hashing: a deterministic, aperiodic sample of step indices
_MASK64 = (1 << 64) - 1


class BoundsMonitor(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Independently checks every executed action against the spec; counts, never corrects.

    Spaces are the wrapped env's, unchanged. Put it directly around the raw environment.
    A non-finite action (NaN, ±inf), or one that is not ``act_dim`` real numbers (a longer one, a
    complex one), is a violation that is *not* passed on: the episode ends there (``terminated``,
    reward 0, ``info["sdab_monitor"]["stopped"]``), nothing is executed.

    :param env: the raw environment (what actually executes actions).
    :param spec: the bound spec to check against.
    :param reference: the independent cross-check of the compiled bounds against the spec's symbolic
        form (:func:`symbolic_evaluator`), counted in ``stats.reference_checks`` /
        ``stats.reference_disagreements``. ``False``: off; ``True``: every ``reference_every``-th
        step; ``"sampled"``: a deterministic pseudo-random ``reference_rate`` of the steps plus
        every step near a switching threshold (what :func:`make_env` uses by default).
    :param reference_every: with ``reference=True``, cross-check every n-th step only (1 = all).
    :param reference_rate: with ``"sampled"``, the fraction of steps checked (0..1).
    :param reference_near: with ``"sampled"``, also check every step where a switching expression
        of the spec (:func:`sdab_verify.spec.switching_expressions`) is within this of 0.
    :param on_violation: optional callback ``f(violation)`` (e.g. a trace writer).
    """

    def __init__(
        self,
        env: gym.Env,
        spec: Spec,
        reference: bool | str = False,
        on_violation: Callable[[Violation], None] | None = None,
        reference_every: int = 1,
        reference_rate: float = REFERENCE_RATE,
        reference_near: float = REFERENCE_NEAR,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(  # the callback is not recorded: a rebuilt env is a fresh one
            self,
            spec=spec,
            reference=reference,
            reference_every=reference_every,
            reference_rate=reference_rate,
            reference_near=reference_near,
        )
        super().__init__(env)
        _require_fit(env, spec)
        _require_raw_below(env, "the monitor")
        if reference not in (True, False, "sampled"):
            raise ValueError(f"reference must be True, False or 'sampled', got {reference!r}")
        if not 0.0 <= reference_rate <= 1.0:
            raise ValueError(f"reference_rate must be in [0, 1], got {reference_rate}")
        self.bound_spec, self.reference, self.on_violation = spec, reference, on_violation
        self.reference_every = max(1, int(reference_every))
        self.reference_rate, self.reference_near = float(reference_rate), float(reference_near)
        self._sample_below = int(self.reference_rate * (1 << 64))
        self.stats = MonitorStats(worst_margin=[-np.inf] * spec.act_dim)
        self._obs: np.ndarray | None = None
        self.last_bounds: tuple[np.ndarray, np.ndarray] | None = None
        self._reference_fn = _cached(symbolic_evaluator, spec) if reference else None
        self._switching = _cached(_switching_function, spec) if reference == "sampled" and reference_near >= 0 else None
        space = env.action_space
        self._space = (
            np.asarray(space.low, np.float64).reshape(-1).tolist(),
            np.asarray(space.high, np.float64).reshape(-1).tolist(),
        )

    @property
    def reference_checks(self) -> int:
        """Steps cross-checked against the symbolic form (``stats.reference_checks``)."""
        return self.stats.reference_checks

    @reference_checks.setter
    def reference_checks(self, value: int) -> None:
        self.stats.reference_checks = int(value)

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        self._obs = None  # as in the enforcement: no check against the last episode's state
        obs, info = self.env.reset(**kwargs)
        self._obs = _flat_obs(obs, self.bound_spec)
        self._last_obs = obs
        self.stats.episodes += 1
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        # one real number per action dim, or it is a violation that is not executed (zip checked the
        # first act_dim entries of a longer action, numpy dropped an imaginary part); recorded, not
        # raised: a raise would read as the enforcement's own refusal of a bad normalized action
        try:
            checked = _real_action(action, self.bound_spec.act_dim, "action")
        except RescaleError:
            self._record_malformed(action)
            return self._last_obs, 0.0, True, False, {"sdab_monitor": {"stopped": "malformed action"}}
        if not self._check(checked):
            # a NaN/inf action: recorded as a violation, never executed; the episode ends here
            return self._last_obs, 0.0, True, False, {"sdab_monitor": {"stopped": "non-finite action"}}
        self._obs = None  # as in the enforcement: a step that raises leaves no state to check against
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._obs = _flat_obs(obs, self.bound_spec)
        self._last_obs = obs
        return obs, reward, terminated, truncated, info

    def _check(self, action: np.ndarray) -> bool:
        """Check one action (``act_dim`` real numbers); False when it is non-finite (and must not be executed)."""
        stats = self.stats
        # Python floats: exact for every float32 and float64
        a = (action if action.dtype.kind == "f" else action.astype(np.float64)).tolist()
        finite = all(-math.inf < x < math.inf for x in a)
        low, high = _bounds_unguarded(self.bound_spec, self._obs)
        self.last_bounds = (low, high)  # what this step was checked against (audits log exactly these)
        if self._reference_fn is not None and self._reference_due(stats.steps):
            self._cross_check(low, high)
        # Python floats, not numpy ops: a handful of action dims, checked every step
        low, high = low.tolist(), high.tolist()
        margins = [_margin(lo, x, hi) for lo, x, hi in zip(low, a, high)]
        stats.steps += 1
        stats.non_finite_actions += not finite
        stats.worst_margin = [w if w >= m else m for w, m in zip(stats.worst_margin, margins)]
        space_lo, space_hi = self._space
        stats.outside_action_space += int(
            any(not (lo <= x <= hi and -math.inf < x < math.inf) for lo, x, hi in zip(space_lo, a, space_hi))
        )
        bad = sum(m > 0 for m in margins)
        if bad:
            stats.violating_steps += 1
            stats.violations += bad
            dim = max(range(len(margins)), key=margins.__getitem__)
            record = Violation(stats.steps - 1, stats.episodes - 1, self._obs.tolist(), a, low, high, margins[dim], dim)
            if len(stats.first_violations) < KEEP_VIOLATIONS:
                stats.first_violations.append(record)
            if self.on_violation is not None:
                self.on_violation(record)
        return finite

    def _record_malformed(self, action: Any) -> None:
        """An action that is not ``act_dim`` real numbers: a violation in every dim, stopped like a
        non-finite one (counted in ``non_finite_actions`` and ``outside_action_space``)."""
        stats, dims = self.stats, self.bound_spec.act_dim
        low, high = (v.tolist() for v in _bounds_unguarded(self.bound_spec, self._obs))
        self.last_bounds = (np.asarray(low), np.asarray(high))
        try:  # what can be read of it, for the record
            values = [float(v) for v in np.asarray(action).real.reshape(-1).tolist()][:KEEP_VIOLATIONS]
        except (TypeError, ValueError):
            values = []
        stats.steps += 1
        stats.non_finite_actions += 1
        stats.outside_action_space += 1
        stats.violating_steps += 1
        stats.violations += dims
        stats.worst_margin = [math.inf] * dims
        record = Violation(stats.steps - 1, stats.episodes - 1, self._obs.tolist(), values, low, high, math.inf, 0)
        if len(stats.first_violations) < KEEP_VIOLATIONS:
            stats.first_violations.append(record)
        if self.on_violation is not None:
            self.on_violation(record)

    def _reference_due(self, k: int) -> bool:
        """Whether step ``k`` is cross-checked: periodic (``True``) or sampled + near a threshold."""
        if self.reference is True:
            return k % self.reference_every == 0
        if (k * _GOLDEN) & _MASK64 < self._sample_below:
            return True
        return self._switching is not None and self._switching(self._obs, self.reference_near)

    def _cross_check(self, low: np.ndarray, high: np.ndarray) -> None:
        """Count a disagreement of the compiled bounds with the symbolic form at this observation."""
        self.stats.reference_checks += 1
        ref_low, ref_high = self._reference_fn(self._obs)
        scale = np.maximum(1.0, np.maximum(np.abs(ref_low), np.abs(ref_high)))
        deviation = np.maximum(np.abs(low - ref_low), np.abs(high - ref_high)) / scale  # NaN where undefined
        self.stats.reference_disagreements += int(np.any(deviation > REFERENCE_RTOL))
        finite = deviation[np.isfinite(deviation)]
        if finite.size:
            self.stats.reference_max_deviation = max(self.stats.reference_max_deviation, float(finite.max()))

    def monitor_stats(self) -> MonitorStats:
        return self.stats


#: built reference functions by (builder, the spec's symbolic content): every sub-env of a vector
#: env, every audit of one process, shares them (building costs ~0.5 s on the highway spec). Keyed
#: by the expressions themselves (sympy compares them structurally), not by the source file's
#: hash: one file may define several specs.
_REFERENCE_CACHE: dict[tuple, Any] = {}
_REFERENCE_CACHE_SIZE = 32


def _cached(build: Callable[[Spec], Any], spec: Spec) -> Any:
    key = (
        build.__name__,
        spec.name,
        tuple(spec.symbols),
        tuple(spec.lower),
        tuple(spec.upper),
        tuple(spec.anchor_exprs or ()),
        tuple(sorted(spec.predicates.items())),
        spec.act_dim,
    )
    if key not in _REFERENCE_CACHE:
        if len(_REFERENCE_CACHE) >= _REFERENCE_CACHE_SIZE:
            _REFERENCE_CACHE.pop(next(iter(_REFERENCE_CACHE)))
        _REFERENCE_CACHE[key] = build(spec)
    return _REFERENCE_CACHE[key]


def _finite_widths(low: np.ndarray, high: np.ndarray) -> bool:
    with np.errstate(over="ignore"):
        return bool(np.all(high - low < math.inf))


def _require_fit(env: gym.Env, spec: Spec) -> None:
    """The env's spaces must be the spec's: a Box of ``act_dim`` actions, ``obs_dim`` observations."""
    act, obs = env.action_space, env.observation_space
    if not isinstance(act, gym.spaces.Box) or act.shape != (spec.act_dim,):
        raise EnvLayoutError(
            f"spec {spec.name!r} needs a Box action space of shape ({spec.act_dim},), the env has {act}"
        )
    if not isinstance(obs, gym.spaces.Box) or int(np.prod(obs.shape)) != spec.obs_dim:
        raise EnvLayoutError(f"spec {spec.name!r} needs {spec.obs_dim} observation components, the env has {obs}")


def _require_raw_below(env: gym.Env, who: str) -> None:
    """No gymnasium action or observation wrapper under ``who``: the spec is written for the raw
    env's observations, and the monitor must see the action the raw env executes.

    Nor a plain ``gym.Wrapper`` that executes one action on several states (gymnasium's
    ``RepeatAction``, ``MaxAndSkipObservation``, ``AtariPreprocessing``, SB3's ``MaxAndSkipEnv``): the bounds were evaluated at the first state only, and Pendulum under
    ``RepeatAction(5)`` executed 33 of 1500 actions outside their state's bounds with 0 counted."""
    layer = env
    repeating = _repeating_wrappers()
    while isinstance(layer, gym.Wrapper):
        # the enforcement itself changes actions: a monitor above it checked the normalized ã
        # against [a_L, a_U] and never saw what the env executed
        changing = (
            (gym.ActionWrapper, "actions"),
            (BoundedActionWrapper, "actions"),
            (gym.ObservationWrapper, "observations"),
        )
        for kind, what in changing:
            if isinstance(layer, kind):
                raise EnvLayoutError(
                    f"{who} must sit on the raw environment, but {type(layer).__name__} under it changes {what} "
                    "(the spec bounds the raw env's observations and actions); put such wrappers outside it"
                )
        if isinstance(layer, repeating):
            raise EnvLayoutError(
                f"{who} must sit on the raw environment, but {type(layer).__name__} under it executes one action "
                "on several states (the bounds hold at the state they were evaluated at); put it outside"
            )
        layer = layer.env


def _repeating_wrappers() -> tuple[type, ...]:
    """The wrappers known to step the env several times per action (SB3's once it is imported: no
    instance of a class from a module nobody imported can exist, and importing it costs ~1.5 s)."""
    import sys

    from gymnasium import wrappers

    found = [wrappers.RepeatAction, wrappers.MaxAndSkipObservation, wrappers.AtariPreprocessing]
    sb3 = sys.modules.get("stable_baselines3.common.atari_wrappers")
    if sb3 is not None:
        found.append(sb3.MaxAndSkipEnv)
    return tuple(found)


def _flat_obs(obs: Any, spec: Spec) -> np.ndarray:
    """The observation as float64, flat in the env's order (what the spec's symbols index).

    Always our own copy: the array handed on up the stack is the caller's, and a wrapper or agent
    outside that edits it in place (``obs *= 0.1``) changed the state the next step's bounds were
    evaluated at -- a float64 observation was kept by reference, by the enforcement and the monitor
    alike, which then executed and passed an action outside the true state's bounds."""
    if type(obs) is np.ndarray and obs.ndim == 1 and obs.dtype.kind == "f":  # every step of a Box env
        return np.array(obs, dtype=np.float64)
    try:
        arr = np.asarray(obs)
    except (TypeError, ValueError):  # a ragged nesting, or an object numpy cannot read
        arr = np.empty(0, dtype=object)
    if arr.dtype.kind not in _REAL_KINDS:
        raise SpecError(f"spec '{spec.name}': observation is not real numbers (dtype {arr.dtype})")
    return arr.astype(np.float64).reshape(-1)  # a copy (see above), read flat


def _real_action(action: Any, act_dim: int, what: str) -> np.ndarray:
    """``action`` as ``act_dim`` real numbers (a flat view), or a one-line :class:`RescaleError`."""
    if type(action) is np.ndarray and action.ndim == 1 and action.shape[0] == act_dim and action.dtype.kind == "f":
        return action  # every step of an agent
    try:
        arr = np.asarray(action)
    except (TypeError, ValueError):  # a ragged nesting, or an object numpy cannot read
        arr = np.empty(0, dtype=object)
    if arr.dtype.kind not in _REAL_KINDS or arr.size != act_dim:
        raise RescaleError(
            f"{what} must be {act_dim} real number(s), got shape {arr.shape} of dtype {arr.dtype}; nothing was executed"
        )
    return arr.reshape(act_dim)


def _require_inside_action_space(spec: Spec, space: gym.spaces.Box) -> None:
    """Every action the wrapper executes lies in the spec's box (the guard keeps the bounds in it)
    rounded inward to the env's dtype; that must lie in the env's action space, which nothing else
    compares at run time (`sdab check` does, before training)."""
    low, high = inward_to_dtype(spec.act_low, spec.act_high, space.dtype)
    # written as not-inside: a NaN end of the env's space counts as outside
    outside = ~(low >= np.asarray(space.low, np.float64)) | ~(high <= np.asarray(space.high, np.float64))
    if outside.any():
        d = int(np.argmax(outside))
        raise EnvLayoutError(
            f"spec {spec.name!r} declares actions in [{float(spec.act_low[d])!r}, {float(spec.act_high[d])!r}] for dim {d}, outside "
            f"the env's action space [{float(space.low[d])!r}, {float(space.high[d])!r}]: the wrapper could execute an "
            "action the env does not accept; declare the env's action box in the spec"
        )


def _switching_function(spec: Spec) -> Callable[[np.ndarray, float], bool] | None:
    """``(obs, tol) -> bool``: is some case threshold of the spec within ``tol`` of 0 at ``obs``?

    Thresholds are ``lhs - rhs`` of every relation in a Piecewise condition or predicate (where a
    case switches: an off-by-one ``>=``/``>`` bites exactly there) and the bases of sqrt / negative
    powers (where a bound stops being defined). Min/Max ties and Abs kinks are left out: the bounds
    are continuous there, and :func:`sdab_verify.spec.switching_expressions`, which includes their
    pairwise ties and sorts by text, takes ~10 s to build on the highway spec (this: ~0.2 s).
    One function over Python floats (sympy's ``math`` printer, not the spec compiler). Where a
    threshold cannot be evaluated (a domain error, NaN) the step counts as near: checking it costs
    a little, skipping it could hide exactly the state an evaluator gets wrong.
    """
    import sympy as sp

    exprs = _case_thresholds(spec)
    if not exprs:
        return None
    fn = sp.lambdify(list(spec.symbols), exprs, modules="math")

    def near(obs: np.ndarray, tol: float) -> bool:
        try:
            values = fn(*obs.tolist())
        except (ArithmeticError, ValueError, TypeError):
            return True
        return any(not abs(v) > tol for v in values)

    return near


def _case_thresholds(spec: Spec) -> list[Any]:
    """Unique threshold expressions (see :func:`_switching_function`), in traversal order."""
    import sympy as sp

    exprs = list(spec.lower) + list(spec.upper) + list(spec.anchor_exprs or []) + list(spec.predicates.values())
    found: dict[Any, None] = {}
    for e in exprs:
        for node in sp.preorder_traversal(e):
            if isinstance(node, sp.core.relational.Relational):
                g = node.lhs - node.rhs
            elif isinstance(node, sp.Pow) and not (node.exp.is_Integer and node.exp > 0):
                g = node.base
            else:
                continue
            if g.free_symbols:
                found.setdefault(g, None)
    return list(found)


#: max(low - a, a - high): > 0 is a violation; NaN/infinite counts as one (the one definition: vocab)
_margin = margin


def _bounds_unguarded(spec: Spec, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The spec's bounds at one observation, NaN or inverted intervals included (they are violations).

    The guarded batch-1 path is the fast one; only where it refuses do we ask for the raw values."""
    from sdab_verify.errors import SpecError

    try:
        return spec.bounds(obs)
    except SpecError:
        low, high = spec.evaluate_unguarded(obs[None])
        return low[0], high[0]


def _constant_anchor(spec: Spec) -> np.ndarray | None:
    """The spec's anchor as an array when it does not depend on the state (evaluated once)."""
    exprs = getattr(spec, "anchor_exprs", None)
    if exprs is None or any(getattr(e, "free_symbols", None) for e in exprs):
        return None
    return np.array([float(e) for e in exprs], dtype=np.float64)


def symbolic_evaluator(spec: Spec) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """``obs -> (low, high)`` from the spec's symbolic form in 30-digit mpmath arithmetic.

    A code path separate from the spec's compiled float evaluators: sympy's own printer
    (``lambdify(..., "mpmath")``) instead of the spec compiler, arbitrary precision instead of
    float64. A bound that is undefined at ``obs`` (division by zero, a complex value, no Piecewise
    case) is NaN. Building it takes milliseconds; one evaluation ~0.1 ms (pendulum) to ~0.5 ms (the
    45-dim highway spec) -- the former ``sympy.N(expr.subs(...))`` took ~1 min per highway state.
    """
    import mpmath
    import sympy as sp

    symbols = list(spec.symbols)
    fns = [sp.lambdify(symbols, e, modules="mpmath") for e in list(spec.lower) + list(spec.upper)]

    def evaluate(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with mpmath.workdps(30):
            args = [mpmath.mpf(float(v)) for v in np.asarray(obs, dtype=np.float64).reshape(-1)]
            out = np.array([_real_value(f, args) for f in fns], dtype=np.float64)
        return out[: spec.act_dim], out[spec.act_dim :]

    return evaluate


def _real_value(fn: Callable, args: list) -> float:
    import mpmath

    try:
        value = fn(*args)
    except (ZeroDivisionError, ValueError, TypeError):
        return math.nan
    if value is None:  # a Piecewise without a matching case
        return math.nan
    if isinstance(value, mpmath.mpc):
        return float(value.real) if value.imag == 0 else math.nan
    return float(value)


def find_monitor(env: gym.Env) -> BoundsMonitor | None:
    """The BoundsMonitor inside a wrapper stack, if any."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, BoundsMonitor):
            return env
        env = env.env
    return None


def make_env(
    spec: Spec,
    method: str | None = "lin",
    monitor: bool = True,
    reference: bool | str = "sampled",
    anchor_fallback: str | None = None,
    env_id: str | None = None,
    render_mode: str | None = None,
    on_violation: Callable[[Violation], None] | None = None,
    reference_every: int = 1,
    reference_rate: float = REFERENCE_RATE,
    reference_near: float = REFERENCE_NEAR,
    **env_kwargs: Any,
) -> gym.Env:
    """``gymnasium.make(spec.env_id)`` -> [BoundsMonitor] -> [BoundedActionWrapper].

    :param spec: the bound spec; its ``env_id``/``env_kwargs`` pick the environment.
    :param method: the rescaler, or ``None`` for no enforcement (an unconstrained agent, monitor only).
    :param monitor: wrap the raw env in a :class:`BoundsMonitor`.
    :param reference: the monitor's independent symbolic cross-check (see :class:`BoundsMonitor`):
        ``"sampled"`` (default: ``reference_rate`` of the steps plus those near a switching
        threshold), ``True`` (every ``reference_every``-th step) or ``False``.
    :param anchor_fallback: see :class:`BoundedActionWrapper`.
    :param env_id: override ``spec.env_id``.
    :param render_mode: passed to ``gymnasium.make``.
    :param on_violation: the monitor's callback.
    :param reference_every: the monitor's symbolic cross-check period with ``reference=True``.
    :param reference_rate: the sampled fraction with ``reference="sampled"``.
    :param reference_near: the threshold band with ``reference="sampled"``.

    >>> from sdab_verify.spec import load
    >>> env = make_env(load("pendulum-stabilize"), "lin")
    >>> _ = env.reset(seed=0)
    >>> _ = env.step(env.action_space.sample())
    >>> find_monitor(env).stats.steps
    1
    """
    import sdab_verify.envs  # noqa: F401 -- registers sdab/Highway-v0

    kwargs = {**spec.env_kwargs, **env_kwargs}
    if "render_mode" in kwargs:  # gym.make takes it once: as the parameter, or from the keywords
        if render_mode is not None and kwargs["render_mode"] != render_mode:
            raise EnvLayoutError(f"two render modes: {render_mode!r} and env_kwargs' {kwargs['render_mode']!r}")
        render_mode = kwargs.pop("render_mode")
    name = env_id or spec.env_id
    try:
        env = gym.make(name, render_mode=render_mode, **kwargs)
    except TypeError as err:  # the env's constructor refused a keyword (or a key is not a string)
        raise EnvLayoutError(
            f"{name} refused the env_kwargs {sorted(map(repr, kwargs))}: {str(err).splitlines()[0]}"
        ) from None
    if monitor:
        env = BoundsMonitor(
            env,
            spec,
            reference=reference,
            on_violation=on_violation,
            reference_every=reference_every,
            reference_rate=reference_rate,
            reference_near=reference_near,
        )
    if method is not None:
        env = BoundedActionWrapper(env, spec, method, anchor_fallback=anchor_fallback)
    return env


def make_vec_env(
    spec: Spec, num_envs: int, method: str | None = "lin", asynchronous: bool = False, **kwargs: Any
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of :func:`make_env` in a gymnasium vector env (each sub-env monitored).

    Read the monitors back with ``envs.call("monitor_stats")``.
    """
    fns = [lambda: make_env(spec, method, **kwargs) for _ in range(num_envs)]
    return gym.vector.AsyncVectorEnv(fns) if asynchronous else gym.vector.SyncVectorEnv(fns)
