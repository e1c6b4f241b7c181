"""Hypothesis strategies for state-dependent action bounds: states, action sources, environments.

Use them in your own tests, or let ``sdab certify`` (:mod:`sdab_verify.certify`) run them::

    from hypothesis import given
    from sdab_verify import strategies as sst
    from sdab_verify.rescale import rescale
    from sdab_verify.spec import load

    spec = load("pendulum-stabilize")

    @given(obs=sst.observations(spec), a=sst.normalized_actions(spec, valid_only=True))
    def test_rescaled_action_is_in_bounds(obs, a):
        low, high = spec.bounds(obs)
        y = rescale(a, low, high, "lin", dtype="float32")
        assert (low <= y).all() and (y <= high).all()

    @given(case=sst.rollouts(spec, rescale="lin"))
    def test_every_executed_action_is_bounded(case):
        from sdab_verify.fuzz import run_rollout
        assert not run_rollout(case).failed

Public surface (everything else here is private):

* :func:`observations` -- states in the spec's declared domain, weighted toward predicate
  thresholds (on, and one ulp either side of, every threshold), domain edges, ±0.0 and
  extreme-but-legal floats; optionally projected onto the spec's relations (cos² + sin² = 1).
* :func:`normalized_actions` -- one normalized action ã, adversarial values included
  (±1, ±1 ∓ ulp, ±0.0, subnormals; with ``valid_only=False`` also ±1 ± ulp outside, NaN, ±inf).
* normalized-action *sources* (:class:`Policy` objects, replayable from JSON):
  :func:`adversarial_policies` (constant, alternating extremes, cycles, random extremes),
  :func:`mlp_policies` (random widths, weights, scales; tanh/clip saturating heads, sin and raw
  non-saturating heads), :func:`truncated_normal_policies` (the truncated-normal sampler of
  :mod:`sdab_verify.distributions` with extreme μ, σ), :func:`agent_policies` (trained sdab-verify
  agents), and :func:`policies`, one of them.
* :func:`environments` -- :class:`EnvCase`: a reset seed, physical parameters perturbed within the
  ranges in :data:`PARAMETER_RANGES` (pendulum g, m, l; lunar lander gravity, wind, turbulence;
  highway density, speeds, lane keepers) and an initial state set directly (pendulum θ, θ̇;
  lunar lander velocities; highway ego lane and speed).
* :func:`rollouts` -- :class:`RolloutCase`: spec, rescaler, a batch of environments (one gymnasium
  vector env), a policy and a horizon; run it with :func:`sdab_verify.certify.run_rollout`.
* :func:`policy_from_json` rebuilds a saved source; :func:`as_policy` wraps your own (a callable
  ``obs_batch -> ã``, an SB3-like ``predict`` object, or an agent ``.zip``).

Every drawn object shrinks toward the simplest case (default parameters, native reset, the first
action source, one environment, short horizons), so a failure reads as a minimal example.

This module is the public face only: the engines (threshold solving, environment families, the
policy classes, the runners) live in :mod:`sdab_verify.fuzz`.

>>> from hypothesis import find
>>> find(normalized_actions(1, valid_only=True), lambda a: a[0] == 1.0).tolist()
[1.0]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from hypothesis import strategies as st

from sdab_verify.errors import SdabError
from sdab_verify.fuzz.cases import (  # the public types live in the fuzz layer
    MLP,
    POLICY_KINDS,
    AgentPolicy,
    Constant,
    Cycle,
    EnvCase,
    Policy,
    RandomExtremes,
    RolloutCase,
    StateCase,
    TruncNormal,
    action_specials,
    as_policy,
    policy_from_json,
)
from sdab_verify.fuzz.families import FAMILIES, PARAMETER_RANGES, free_parameters, parameter_strategy
from sdab_verify.fuzz.observations import float_width, observation_strategy
from sdab_verify.spec import Spec

__all__ = [
    "observations",
    "normalized_actions",
    "policies",
    "adversarial_policies",
    "mlp_policies",
    "truncated_normal_policies",
    "agent_policies",
    "environments",
    "rollouts",
    "state_cases",
    "Policy",
    "EnvCase",
    "RolloutCase",
    "StateCase",
    "policy_from_json",
    "as_policy",
    "PARAMETER_RANGES",
    "POLICY_KINDS",
]


# =============================================================================================
# Public strategies
# =============================================================================================
def observations(
    spec: str | Spec, *, dtype: Any = np.float64, thresholds: bool = True, relations: bool = True
) -> st.SearchStrategy[np.ndarray]:
    """States in ``spec``'s declared domain (shape ``(obs_dim,)``), weighted toward its edges.

    Each coordinate is a float in [obs_low, obs_high], or one of the domain edges, the floats
    next to them, ±0.0, the smallest subnormal and normal numbers (when in the domain). Then up
    to two coordinates are moved onto a *threshold* -- a predicate's, a Piecewise condition's, a
    Min/Max switch point's -- or one ulp (of ``dtype``) either side of it, solved along that
    coordinate with the others fixed. Finally the state is projected onto the spec's relations
    (e.g. cos = ±sqrt(1 - sin²)), solving for a coordinate no threshold move fixed.

    :param spec: a loaded spec or its name/path.
    :param dtype: the float type whose grid "one ulp" refers to (the env's: float32 for Box).
    :param thresholds: move coordinates onto thresholds.
    :param relations: project onto the spec's relations where possible.
    """
    return observation_strategy(_spec(spec), np.dtype(dtype), thresholds, relations)


def normalized_actions(
    spec: int | str | Spec, *, dtype: Any = np.float32, valid_only: bool = False
) -> st.SearchStrategy[np.ndarray]:
    """One normalized action ã of shape ``(act_dim,)``, adversarial values weighted.

    :param spec: a spec (for ``act_dim``), or an int ``act_dim``.
    :param dtype: the action's dtype (what the policy emits).
    :param valid_only: only finite values in [-1, 1]; otherwise also ±1 ± ulp outside, ±inf, NaN
        and huge values (the wrapper must refuse them, executing nothing).
    """
    act_dim = spec if isinstance(spec, int) else _spec(spec).act_dim
    dt = np.dtype(dtype)
    specials = action_specials(dt, valid_only)
    coord = st.one_of(st.sampled_from(specials), st.floats(-1.0, 1.0, width=float_width(dt)))
    return st.lists(coord, min_size=act_dim, max_size=act_dim).map(lambda v: np.array(v, dtype=dt))


def adversarial_policies(
    spec: str | Spec, *, dtype: Any = np.float32, valid_only: bool = False
) -> st.SearchStrategy[Policy]:
    """Adversarial emitters: constant ã, alternating extremes, short cycles, random extremes.

    :param spec: a spec (for ``act_dim``).
    :param dtype: the emitted dtype.
    :param valid_only: emit only finite values in [-1, 1] (see :func:`normalized_actions`).
    """
    spec = _spec(spec)
    name = np.dtype(dtype).name
    one = normalized_actions(spec, dtype=dtype, valid_only=valid_only)
    constant = one.map(lambda a: Constant({"value": _floats(a), "dtype": name}))
    extremes = st.lists(st.sampled_from([-1.0, 1.0]), min_size=spec.act_dim, max_size=spec.act_dim)
    alternating = st.tuples(extremes, st.integers(1, 8)).map(
        lambda p: Cycle({"values": [p[0], [-v for v in p[0]]], "period": p[1], "dtype": name})
    )
    cycle = st.tuples(st.lists(one, min_size=2, max_size=6), st.integers(1, 4)).map(
        lambda p: Cycle({"values": [_floats(a) for a in p[0]], "period": p[1], "dtype": name})
    )
    random_extremes = st.integers(0, 2**32 - 1).map(
        lambda s: RandomExtremes({"seed": s, "act_dim": spec.act_dim, "dtype": name, "valid_only": valid_only})
    )
    return st.one_of(constant, alternating, cycle, random_extremes)


def mlp_policies(spec: str | Spec) -> st.SearchStrategy[Policy]:
    """Random MLP policies: 0-3 hidden layers of 1-64 units, weight scales 1e-2..1e2.

    The observation is first mapped from the declared domain to [-1, 1]. Heads: ``tanh`` and
    ``clip`` saturate (``clip`` hits ±1 exactly), ``sin`` does not saturate but stays in [-1, 1],
    ``raw`` is the unbounded linear output (values outside [-1, 1] must be refused by the wrapper).
    """
    spec = _spec(spec)
    return st.builds(
        lambda seed, widths, scale, activation, head, dtype: MLP(
            {
                "seed": seed,
                "widths": widths,
                "scale": scale,
                "activation": activation,
                "head": head,
                "dtype": dtype,
                "act_dim": spec.act_dim,
                "obs_low": _floats(spec.obs_low),
                "obs_high": _floats(spec.obs_high),
            }
        ),
        st.integers(0, 2**32 - 1),
        st.lists(st.integers(1, 64), min_size=0, max_size=3),
        st.sampled_from([1.0, 0.01, 0.1, 3.0, 10.0, 100.0]) | st.floats(0.01, 100.0),
        st.sampled_from(["tanh", "relu"]),
        st.sampled_from(["tanh", "clip", "sin", "raw"]),
        st.sampled_from(["float32", "float64"]),
    )


def truncated_normal_policies(spec: str | Spec) -> st.SearchStrategy[Policy]:
    """The truncated-normal sampler on [-1, 1] with extreme parameters (μ ∈ ±1e3, σ ∈ [1e-6, 1e3]).

    Samples come from :class:`sdab_verify.distributions.TruncatedNormal` (inverse CDF of a
    seeded uniform stream), in float32 or float64.
    """
    spec = _spec(spec)
    mu = st.sampled_from([0.0, 1.0, -1.0, 1e3, -1e3, 10.0, -10.0, 0.999]) | st.floats(-1e3, 1e3)
    sigma = st.sampled_from([1.0, 1e-6, 1e3, 1e-3, 0.1, 10.0]) | st.floats(1e-6, 1e3)
    dims = lambda s: st.lists(s, min_size=spec.act_dim, max_size=spec.act_dim)  # noqa: E731
    return st.builds(
        lambda m, s, seed, dtype: TruncNormal({"mu": m, "sigma": s, "seed": seed, "dtype": dtype}),
        dims(mu),
        dims(sigma),
        st.integers(0, 2**32 - 1),
        st.sampled_from(["float32", "float64"]),
    )


def agent_policies(paths: Sequence[str]) -> st.SearchStrategy[Policy]:
    """Trained sdab-verify agents (zips acting in normalized actions), loaded without unpickling.

    :param paths: agent ``.zip`` files; each is loaded once per process
        (:func:`sdab_verify.loading.load_agent`) and acts deterministically.
    """
    if not paths:
        raise SdabError("agent_policies needs at least one agent .zip path")
    return st.sampled_from(sorted(str(p) for p in paths)).map(lambda p: AgentPolicy({"path": p}))


def policies(
    spec: str | Spec,
    kinds: Sequence[str] = ("adversarial", "mlp", "truncated_normal"),
    agents: Sequence[str] = (),
    *,
    valid_only: bool = False,
) -> st.SearchStrategy[Policy]:
    """One of the normalized-action sources named in ``kinds`` (order = shrinking preference).

    :param spec: the spec.
    :param kinds: any of :data:`POLICY_KINDS`; ``"agent"`` needs ``agents``.
    :param agents: agent zips for the ``agent`` source.
    :param valid_only: adversarial emitters emit only finite values in [-1, 1].
    """
    spec = _spec(spec)
    unknown = [k for k in kinds if k not in POLICY_KINDS]
    if unknown or not kinds:
        raise SdabError(f"unknown policy kind(s) {unknown or kinds!r}; choose from {', '.join(POLICY_KINDS)}")
    if "agent" in kinds and not agents:
        raise SdabError("policy kind 'agent' needs agent .zip paths (agents=[...])")
    table = {
        "adversarial": lambda: adversarial_policies(spec, valid_only=valid_only),
        "mlp": lambda: mlp_policies(spec),
        "truncated_normal": lambda: truncated_normal_policies(spec),
        "agent": lambda: agent_policies(agents),
    }
    return st.one_of([table[k]() for k in kinds])


def environments(
    spec: str | Spec, *, perturb: bool = True, initial_states: bool = True, env_id: str | None = None
) -> st.SearchStrategy[EnvCase]:
    """An :class:`EnvCase` for ``spec``'s environment: seed, perturbed parameters, initial state.

    Environments without an entry in :data:`PARAMETER_RANGES` get seeds only.

    :param spec: the spec (its ``env_id``; initial states come from :func:`observations`, so they
        are weighted toward the spec's thresholds too).
    :param perturb: draw physical parameters (each shrinks to its default).
    :param initial_states: draw an initial state (shrinks to the env's own reset).
    :param env_id: override ``spec.env_id``.
    """
    spec = _spec(spec)
    env_id = env_id or spec.env_id
    family = FAMILIES.get(env_id)
    seeds = st.integers(0, 2**31 - 1)
    if family is None:
        return seeds.map(lambda s: EnvCase(env_id, s))
    # the parameters the spec's env_kwargs set are the spec's environment: drawn are only the others
    free = free_parameters(env_id, spec.env_kwargs if env_id == spec.env_id else None)
    params = parameter_strategy(free) if perturb and free else st.just({})
    state = st.none() | family.states(spec) if initial_states else st.none()
    return st.builds(lambda s, p, x: EnvCase(env_id, s, p, x), seeds, params, state)


def rollouts(
    spec: str | Spec,
    rescale: str = "lin",
    *,
    horizon: int = 200,
    max_envs: int = 4,
    kinds: Sequence[str] = ("adversarial", "mlp", "truncated_normal"),
    agents: Sequence[str] = (),
    anchor_fallback: str | None = None,
    reference_every: int = 0,
    perturb: bool = True,
    initial_states: bool = True,
    policy: Policy | None = None,
) -> st.SearchStrategy[RolloutCase]:
    """A :class:`RolloutCase`: 1..``max_envs`` environments, a policy, 1..``horizon`` steps.

    :param spec: the spec (a name or path is kept in the case, so it replays in another process).
    :param rescale: the wrapper's rescaler.
    :param horizon: the most vector-env steps.
    :param max_envs: the most sub-environments (one gymnasium ``SyncVectorEnv``).
    :param kinds: normalized-action sources (see :func:`policies`).
    :param agents: agent zips for the ``agent`` source.
    :param anchor_fallback: the wrapper's option for infeasible pwl/hyp anchors.
    :param reference_every: the monitor's symbolic cross-check period (0 = off).
    :param perturb: perturb physical parameters.
    :param initial_states: set initial states directly.
    :param policy: a fixed policy instead of ``kinds`` (e.g. the user's own).
    """
    from sdab_verify.rescale import METHODS

    spec_obj = _spec(spec)
    if rescale not in METHODS:
        raise SdabError(f"unknown rescaler {rescale!r}; choose one of {', '.join(METHODS)}")
    if horizon < 1 or max_envs < 1:
        raise SdabError(f"horizon and max_envs must be >= 1, got {horizon} and {max_envs}")
    envs = st.lists(
        environments(spec_obj, perturb=perturb, initial_states=initial_states), min_size=1, max_size=max_envs
    )
    source = st.just(policy) if policy is not None else policies(spec_obj, kinds, agents)
    keep = spec if isinstance(spec, str) else spec_obj  # an object stays in-process (it may be patched)
    return st.builds(
        lambda e, p, h: RolloutCase(keep, rescale, e, p, h, anchor_fallback, reference_every),
        envs,
        source,
        st.integers(1, horizon),
    )


def state_cases(
    spec: str | Spec,
    rescale: str = "lin",
    *,
    anchor_fallback: str | None = None,
    reference_every: int = 1,
    max_states: int = 8,
    obs_dtype: Any = np.float32,
) -> st.SearchStrategy[StateCase]:
    """A :class:`StateCase`: 1..``max_states`` (state, ã) pairs fed straight through the wrapper.

    States come from :func:`observations` (in the env's observation dtype), actions from
    :func:`normalized_actions` in float32 or float64, adversarial values included.

    :param spec: the spec (a name or path is kept in the case, so it replays in another process).
    :param rescale: the wrapper's rescaler.
    :param anchor_fallback: the wrapper's option for infeasible pwl/hyp anchors.
    :param reference_every: the monitor's symbolic cross-check period (1 = every state).
    :param max_states: the most pairs per case.
    :param obs_dtype: the observation dtype (the env's).
    """
    spec_obj = _spec(spec)
    action = normalized_actions(spec_obj, dtype=np.float32) | normalized_actions(spec_obj, dtype=np.float64)
    pair = st.tuples(observations(spec_obj, dtype=obs_dtype), action)
    return st.lists(pair, min_size=1, max_size=max_states).map(
        lambda pairs: StateCase(
            spec, rescale, [p[0] for p in pairs], [p[1] for p in pairs], anchor_fallback, reference_every
        )
    )


def _spec(spec: str | Spec) -> Spec:
    from sdab_verify.spec import load

    return load(spec)


def _floats(a: Any) -> list[float]:
    return [float(v) for v in np.asarray(a).reshape(-1)]
