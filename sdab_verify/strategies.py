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
        from sdab_verify.certify import run_rollout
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
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from hypothesis import strategies as st

from sdab_verify.errors import SdabError

__all__ = [
    "observations", "normalized_actions", "policies", "adversarial_policies", "mlp_policies",
    "truncated_normal_policies", "agent_policies", "environments", "rollouts",
    "Policy", "EnvCase", "RolloutCase", "policy_from_json", "as_policy", "PARAMETER_RANGES", "POLICY_KINDS",
]

#: the normalized-action sources :func:`policies` knows, simplest first (shrinking goes that way)
POLICY_KINDS: tuple[str, ...] = ("adversarial", "mlp", "truncated_normal", "agent")

#: physical parameters per environment: name -> (low, high, default). Values outside these ranges
#: are either refused by the environment (lunar gravity must be in (-12, 0)) or leave the regime
#: the environment documents (wind_power <= 20, turbulence_power <= 2, highway speed_limit +
#: speed_spread <= 40 m/s).
PARAMETER_RANGES: dict[str, dict[str, tuple[float, float, float]]] = {
    "Pendulum-v1": {"g": (8.0, 12.0, 10.0), "m": (0.5, 2.0, 1.0), "l": (0.5, 2.0, 1.0)},
    "LunarLander-v3": {"gravity": (-11.9, -1.0, -10.0), "enable_wind": (0.0, 1.0, 0.0),
                       "wind_power": (0.0, 20.0, 15.0), "turbulence_power": (0.0, 2.0, 1.5)},
    "sdab/Highway-v0": {"vehicles_density": (5.0, 40.0, 15.0), "speed_spread": (0.0, 8.0, 3.0),
                        "speed_limit": (20.0, 30.0, 30.0), "lane_keeper_fraction": (0.0, 1.0, 0.25)},
}


# =============================================================================================
# Public types
# =============================================================================================
class Policy:
    """A normalized-action source: ``policy(obs, t)`` maps a batch of observations to ã.

    :param kind: the source's name (``constant``, ``cycle``, ``random-extremes``, ``mlp``,
        ``truncated-normal``, ``agent``, ``callable``).
    :param params: JSON-able parameters that rebuild the policy (:func:`policy_from_json`).

    Call :meth:`reset` with the sub-envs' reset seeds before each rollout: random sources keep
    one stream per sub-env, keyed by (policy seed, env seed), so a replay is exact and a sub-env
    replays alone. ``__call__`` gets ``obs`` of shape (n_envs, obs_dim) and the step index ``t``
    and returns (n_envs, act_dim) -- in the policy's own dtype, which may hold NaN or values
    outside [-1, 1] for adversarial sources.
    """

    kind = "policy"

    def __init__(self, params: dict[str, Any]) -> None:
        self.params = params

    def reset(self, env_seeds: Sequence[int]) -> None:
        """Restart the random streams, one per sub-env (no-op for deterministic sources)."""

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_json(self) -> dict[str, Any]:
        """Everything needed to rebuild this policy (:func:`policy_from_json`)."""
        return {"kind": self.kind, **_json_safe(self.params)}

    def __repr__(self) -> str:
        shown = {k: v for k, v in self.params.items() if k not in ("obs_low", "obs_high")}
        return f"{self.kind}({', '.join(f'{k}={_short(v)}' for k, v in shown.items())})"


@dataclass
class EnvCase:
    """One environment instance: how it is reset, perturbed and started.

    :param env_id: the gymnasium id.
    :param seed: the seed of the first ``reset``.
    :param params: physical parameters (see :data:`PARAMETER_RANGES`); missing ones take defaults.
    :param state: initial state set directly after the first reset (None: the env's own reset).
    """

    env_id: str
    seed: int = 0
    params: dict[str, float] = field(default_factory=dict)
    state: dict[str, float] | None = None

    def to_json(self) -> dict[str, Any]:
        return {"env_id": self.env_id, "seed": self.seed, "params": dict(self.params), "state": self.state}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "EnvCase":
        return cls(str(data["env_id"]), int(data.get("seed", 0)), dict(data.get("params") or {}),
                   None if data.get("state") is None else dict(data["state"]))


@dataclass
class RolloutCase:
    """A rollout to check: every action the environments execute must lie in [a_L(s), a_U(s)].

    :param spec: the spec (shipped name or ``path.py[:NAME]``, or a loaded spec for in-process runs).
    :param rescale: ``lin`` | ``pwl`` | ``hyp`` | ``clip``.
    :param envs: one :class:`EnvCase` per sub-environment of the vector env.
    :param policy: the normalized-action source.
    :param horizon: vector-env steps (episodes that end are reset automatically).
    :param anchor_fallback: the wrapper's ``anchor_fallback`` (``None`` or ``"clip"``).
    :param reference_every: the monitor's symbolic cross-check period (0 = off).
    """

    spec: Any
    rescale: str
    envs: list[EnvCase]
    policy: Policy
    horizon: int
    anchor_fallback: str | None = None
    reference_every: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"kind": "rollout", "spec": _spec_ref(self.spec), "rescale": self.rescale,
                "anchor_fallback": self.anchor_fallback, "reference_every": self.reference_every,
                "horizon": self.horizon,
                "envs": [e.to_json() for e in self.envs], "policy": self.policy.to_json()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "RolloutCase":
        return cls(str(data["spec"]), str(data["rescale"]), [EnvCase.from_json(e) for e in data["envs"]],
                   policy_from_json(data["policy"]), int(data["horizon"]), data.get("anchor_fallback"),
                   int(data.get("reference_every", 0)))


# =============================================================================================
# Public strategies
# =============================================================================================
def observations(spec: Any, *, dtype: Any = np.float64, thresholds: bool = True,
                 relations: bool = True) -> st.SearchStrategy[np.ndarray]:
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
    core = _obs_core(_spec(spec), np.dtype(dtype))
    return _observation(core, thresholds, relations)


def normalized_actions(spec: Any, *, dtype: Any = np.float32,
                       valid_only: bool = False) -> st.SearchStrategy[np.ndarray]:
    """One normalized action ã of shape ``(act_dim,)``, adversarial values weighted.

    :param spec: a spec (for ``act_dim``), or an int ``act_dim``.
    :param dtype: the action's dtype (what the policy emits).
    :param valid_only: only finite values in [-1, 1]; otherwise also ±1 ± ulp outside, ±inf, NaN
        and huge values (the wrapper must refuse them, executing nothing).
    """
    act_dim = spec if isinstance(spec, int) else _spec(spec).act_dim
    dt = np.dtype(dtype)
    specials = _action_specials(dt, valid_only)
    coord = st.one_of(st.sampled_from(specials), st.floats(-1.0, 1.0, width=_width(dt)))
    return st.lists(coord, min_size=act_dim, max_size=act_dim).map(lambda v: np.array(v, dtype=dt))


def adversarial_policies(spec: Any, *, dtype: Any = np.float32, valid_only: bool = False) -> st.SearchStrategy[Policy]:
    """Adversarial emitters: constant ã, alternating extremes, short cycles, random extremes.

    :param spec: a spec (for ``act_dim``).
    :param dtype: the emitted dtype.
    :param valid_only: emit only finite values in [-1, 1] (see :func:`normalized_actions`).
    """
    spec = _spec(spec)
    name = np.dtype(dtype).name
    one = normalized_actions(spec, dtype=dtype, valid_only=valid_only)
    constant = one.map(lambda a: _Constant({"value": _floats(a), "dtype": name}))
    extremes = st.lists(st.sampled_from([-1.0, 1.0]), min_size=spec.act_dim, max_size=spec.act_dim)
    alternating = st.tuples(extremes, st.integers(1, 8)).map(
        lambda p: _Cycle({"values": [p[0], [-v for v in p[0]]], "period": p[1], "dtype": name}))
    cycle = st.tuples(st.lists(one, min_size=2, max_size=6), st.integers(1, 4)).map(
        lambda p: _Cycle({"values": [_floats(a) for a in p[0]], "period": p[1], "dtype": name}))
    random_extremes = st.integers(0, 2**32 - 1).map(
        lambda s: _RandomExtremes({"seed": s, "act_dim": spec.act_dim, "dtype": name, "valid_only": valid_only}))
    return st.one_of(constant, alternating, cycle, random_extremes)


def mlp_policies(spec: Any) -> st.SearchStrategy[Policy]:
    """Random MLP policies: 0-3 hidden layers of 1-64 units, weight scales 1e-2..1e2.

    The observation is first mapped from the declared domain to [-1, 1]. Heads: ``tanh`` and
    ``clip`` saturate (``clip`` hits ±1 exactly), ``sin`` does not saturate but stays in [-1, 1],
    ``raw`` is the unbounded linear output (values outside [-1, 1] must be refused by the wrapper).
    """
    spec = _spec(spec)
    return st.builds(
        lambda seed, widths, scale, activation, head, dtype: _MLP({
            "seed": seed, "widths": widths, "scale": scale, "activation": activation, "head": head, "dtype": dtype,
            "act_dim": spec.act_dim, "obs_low": _floats(spec.obs_low), "obs_high": _floats(spec.obs_high)}),
        st.integers(0, 2**32 - 1),
        st.lists(st.integers(1, 64), min_size=0, max_size=3),
        st.sampled_from([1.0, 0.01, 0.1, 3.0, 10.0, 100.0]) | st.floats(0.01, 100.0),
        st.sampled_from(["tanh", "relu"]),
        st.sampled_from(["tanh", "clip", "sin", "raw"]),
        st.sampled_from(["float32", "float64"]),
    )


def truncated_normal_policies(spec: Any) -> st.SearchStrategy[Policy]:
    """The truncated-normal sampler on [-1, 1] with extreme parameters (μ ∈ ±1e3, σ ∈ [1e-6, 1e3]).

    Samples come from :class:`sdab_verify.distributions.TruncatedNormal` (inverse CDF of a
    seeded uniform stream), in float32 or float64.
    """
    spec = _spec(spec)
    mu = st.sampled_from([0.0, 1.0, -1.0, 1e3, -1e3, 10.0, -10.0, 0.999]) | st.floats(-1e3, 1e3)
    sigma = st.sampled_from([1.0, 1e-6, 1e3, 1e-3, 0.1, 10.0]) | st.floats(1e-6, 1e3)
    dims = lambda s: st.lists(s, min_size=spec.act_dim, max_size=spec.act_dim)  # noqa: E731
    return st.builds(lambda m, s, seed, dtype: _TruncNormal({"mu": m, "sigma": s, "seed": seed, "dtype": dtype}),
                     dims(mu), dims(sigma), st.integers(0, 2**32 - 1), st.sampled_from(["float32", "float64"]))


def agent_policies(paths: Sequence[str]) -> st.SearchStrategy[Policy]:
    """Trained sdab-verify agents (zips acting in normalized actions), loaded without unpickling.

    :param paths: agent ``.zip`` files; each is loaded once per process
        (:func:`sdab_verify.loading.load_agent`) and acts deterministically.
    """
    if not paths:
        raise SdabError("agent_policies needs at least one agent .zip path")
    return st.sampled_from(sorted(str(p) for p in paths)).map(lambda p: _Agent({"path": p}))


def policies(spec: Any, kinds: Sequence[str] = ("adversarial", "mlp", "truncated_normal"),
             agents: Sequence[str] = (), *, valid_only: bool = False) -> st.SearchStrategy[Policy]:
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
    table = {"adversarial": lambda: adversarial_policies(spec, valid_only=valid_only),
             "mlp": lambda: mlp_policies(spec), "truncated_normal": lambda: truncated_normal_policies(spec),
             "agent": lambda: agent_policies(agents)}
    return st.one_of([table[k]() for k in kinds])


def environments(spec: Any, *, perturb: bool = True, initial_states: bool = True,
                 env_id: str | None = None) -> st.SearchStrategy[EnvCase]:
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
    family = _FAMILIES.get(env_id)
    seeds = st.integers(0, 2**31 - 1)
    if family is None:
        return seeds.map(lambda s: EnvCase(env_id, s))
    params = _params(PARAMETER_RANGES[env_id]) if perturb else st.just({})
    state = st.none() | family.states(spec) if initial_states else st.none()
    return st.builds(lambda s, p, x: EnvCase(env_id, s, p, x), seeds, params, state)


def rollouts(spec: Any, rescale: str = "lin", *, horizon: int = 200, max_envs: int = 4,
             kinds: Sequence[str] = ("adversarial", "mlp", "truncated_normal"), agents: Sequence[str] = (),
             anchor_fallback: str | None = None, reference_every: int = 0, perturb: bool = True,
             initial_states: bool = True, policy: Policy | None = None) -> st.SearchStrategy[RolloutCase]:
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
    envs = st.lists(environments(spec_obj, perturb=perturb, initial_states=initial_states),
                    min_size=1, max_size=max_envs)
    source = st.just(policy) if policy is not None else policies(spec_obj, kinds, agents)
    keep = spec if isinstance(spec, str) else spec_obj  # an object stays in-process (it may be patched)
    return st.builds(lambda e, p, h: RolloutCase(keep, rescale, e, p, h, anchor_fallback, reference_every),
                     envs, source, st.integers(1, horizon))


def policy_from_json(data: dict[str, Any]) -> Policy:
    """Rebuild a policy from :meth:`Policy.to_json` (for replaying a saved case)."""
    kind = data.get("kind")
    cls = _POLICY_CLASSES.get(kind)
    if cls is None:
        raise SdabError(f"cannot rebuild a policy of kind {kind!r} (replayable kinds: {', '.join(_POLICY_CLASSES)})")
    return cls({k: _from_json_safe(v) for k, v in data.items() if k != "kind"})


# =============================================================================================
# Private core: policies
# =============================================================================================
class _Constant(Policy):
    kind = "constant"

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        value = np.array(self.params["value"], dtype=self.params["dtype"])
        return np.tile(value, (obs.shape[0], 1))


class _Cycle(Policy):
    """values[(t // period) % len(values)] (alternating extremes are a cycle of two)."""

    kind = "cycle"

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        values = self.params["values"]
        value = np.array(values[(t // int(self.params["period"])) % len(values)], dtype=self.params["dtype"])
        return np.tile(value, (obs.shape[0], 1))


class _RandomExtremes(Policy):
    """Each step, each env, each dim: an adversarial value drawn from a seeded stream."""

    kind = "random-extremes"

    def reset(self, env_seeds: Sequence[int]) -> None:
        self._rngs = _streams(self.params["seed"], env_seeds)
        self._values = np.array(_action_specials(np.dtype(self.params["dtype"]), bool(self.params["valid_only"])),
                                dtype=self.params["dtype"])

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        d = int(self.params["act_dim"])
        picks = np.stack([rng.integers(0, len(self._values), size=d) for rng in self._rngs[: obs.shape[0]]])
        return self._values[picks]


class _MLP(Policy):
    """A random MLP; weights ~ N(0, scale²/fan_in) from ``seed``, observation scaled to [-1, 1]."""

    kind = "mlp"

    def reset(self, env_seeds: Sequence[int]) -> None:
        p = self.params
        dtype = np.dtype(p["dtype"])
        rng = np.random.default_rng(int(p["seed"]))
        low, high = np.array(p["obs_low"]), np.array(p["obs_high"])
        self._centre, self._half = (low + high) / 2, np.where(high > low, (high - low) / 2, 1.0)
        sizes = [len(low), *p["widths"], int(p["act_dim"])]
        self._layers = [((rng.standard_normal((m, n)) * p["scale"] / math.sqrt(m)).astype(dtype),
                         (rng.standard_normal(n) * p["scale"] * 0.1).astype(dtype)) for m, n in zip(sizes, sizes[1:])]
        self._dtype = dtype

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        x = ((np.asarray(obs, np.float64) - self._centre) / self._half).astype(self._dtype)
        with np.errstate(all="ignore"):
            for i, (w, b) in enumerate(self._layers):
                x = x @ w + b
                if i < len(self._layers) - 1:
                    x = np.tanh(x) if self.params["activation"] == "tanh" else np.maximum(x, 0)
            head = self.params["head"]
            if head == "tanh":
                return np.tanh(x)
            if head == "clip":
                return np.clip(x, -1, 1)
            if head == "sin":
                return np.sin(x)
            return x


class _TruncNormal(Policy):
    """Inverse-CDF samples of TruncatedNormal(μ, σ) on [-1, 1] from a seeded uniform stream."""

    kind = "truncated-normal"

    def reset(self, env_seeds: Sequence[int]) -> None:
        import torch

        from sdab_verify.distributions import TruncatedNormal

        tdtype = torch.float32 if self.params["dtype"] == "float32" else torch.float64
        self._dist = TruncatedNormal(torch.tensor(self.params["mu"], dtype=tdtype),
                                     torch.tensor(self.params["sigma"], dtype=tdtype))
        self._rngs = _streams(self.params["seed"], env_seeds)

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        import torch

        u = np.stack([rng.random(len(self.params["mu"])) for rng in self._rngs[: obs.shape[0]]])
        return self._dist.icdf(torch.from_numpy(u)).numpy()


def _streams(seed: int, env_seeds: Sequence[int]) -> list[np.random.Generator]:
    """One generator per sub-env, keyed by (policy seed, env seed): independent of the batch."""
    return [np.random.default_rng([int(seed), int(s)]) for s in env_seeds]


_AGENTS: dict[str, Any] = {}


class _Agent(Policy):
    """A trained agent acting deterministically in normalized actions."""

    kind = "agent"

    def reset(self, env_seeds: Sequence[int]) -> None:
        self._agent = _load_agent(self.params["path"])

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        action, _ = self._agent.predict(np.asarray(obs, np.float32), deterministic=True)
        return np.asarray(action).reshape(obs.shape[0], -1)


def _load_agent(path: str) -> Any:
    """Load once per process; refuse agents that do not act in normalized actions [-1, 1]."""
    if path not in _AGENTS:
        from sdab_verify.loading import load_agent

        agent = load_agent(path)
        space = agent.action_space
        if not (np.all(np.asarray(space.low) == -1.0) and np.all(np.asarray(space.high) == 1.0)):
            raise SdabError(f"{path}: the agent acts in raw action units {space}, not normalized ã in [-1, 1]; "
                            f"audit it in monitor mode with `sdab audit` instead")
        _AGENTS[path] = agent
    return _AGENTS[path]


class _Callable(Policy):
    """A user's function ``f(obs_batch) -> actions`` or object with SB3's ``predict``."""

    kind = "callable"

    def __init__(self, fn: Any) -> None:
        name = getattr(fn, "__qualname__", type(fn).__name__)
        super().__init__({"name": name})
        self._fn = fn

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        if hasattr(self._fn, "predict"):
            action, _ = self._fn.predict(obs, deterministic=True)
        else:
            action = self._fn(obs)
        return np.asarray(action).reshape(obs.shape[0], -1)


_POLICY_CLASSES: dict[str, type[Policy]] = {
    c.kind: c for c in (_Constant, _Cycle, _RandomExtremes, _MLP, _TruncNormal, _Agent)}


def as_policy(obj: Any) -> Policy:
    """A :class:`Policy` from a Policy, an agent path, a callable or an SB3-like ``predict`` object."""
    if isinstance(obj, Policy):
        return obj
    if isinstance(obj, str) and obj.endswith(".zip"):
        return _Agent({"path": obj})
    if callable(obj) or hasattr(obj, "predict"):
        return _Callable(obj)
    raise SdabError(f"cannot use {type(obj).__name__} as a policy: give a callable obs_batch -> actions, "
                    f"an object with predict(obs), or an agent .zip path")


def _action_specials(dtype: np.dtype, valid_only: bool) -> list[float]:
    """Adversarial normalized values in ``dtype``: ±1, one ulp inside, ±0.0, subnormals (+ invalid)."""
    info = np.finfo(dtype)
    one = dtype.type(1.0)
    inside = float(np.nextafter(one, dtype.type(0)))
    values = [1.0, -1.0, 0.0, -0.0, inside, -inside, float(info.smallest_subnormal), -float(info.smallest_subnormal),
              float(info.tiny), 0.5, -0.5]
    if not valid_only:
        outside = float(np.nextafter(one, dtype.type(2)))
        values += [outside, -outside, math.nan, math.inf, -math.inf, 1e30, -1e30]
    return values


# =============================================================================================
# Private core: observations
# =============================================================================================
@dataclass
class _Threshold:
    """g(obs) = 0 is a switching point; ``coords`` are the obs indices g depends on."""

    g: Callable[..., float]
    coords: tuple[int, ...]
    text: str


@dataclass
class _Relation:
    """Solutions x_i = f(obs) of one relation, per coordinate i it can be solved for."""

    solutions: dict[int, list[Callable[..., float]]]


@dataclass
class _ObsCore:
    low: np.ndarray
    high: np.ndarray
    dtype: np.dtype
    specials: list[list[float]]
    thresholds: list[_Threshold]
    relations: list[_Relation]


_OBS_CORES: dict[tuple, _ObsCore] = {}
_MAX_THRESHOLDS = 300


def _obs_core(spec: Any, dtype: np.dtype) -> _ObsCore:
    key = (spec.name, spec.content_hash, str(spec.source), dtype.name)
    if key not in _OBS_CORES:
        low, high = _inward(spec.obs_low, spec.obs_high, dtype)
        specials = [_coordinate_specials(lo, hi, dtype) for lo, hi in zip(low, high)]
        _OBS_CORES[key] = _ObsCore(low, high, dtype, specials, _thresholds(spec), _relations(spec))
    return _OBS_CORES[key]


def _inward(low: np.ndarray, high: np.ndarray, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """The domain rounded inward to ``dtype`` (every drawn value is in the declared float64 box)."""
    lo, hi = low.astype(dtype), high.astype(dtype)
    lo = np.where(lo.astype(np.float64) < low, np.nextafter(lo, dtype.type(np.inf)), lo)
    hi = np.where(hi.astype(np.float64) > high, np.nextafter(hi, dtype.type(-np.inf)), hi)
    return lo.astype(np.float64), hi.astype(np.float64)


def _coordinate_specials(lo: float, hi: float, dtype: np.dtype) -> list[float]:
    """Edges, the floats next to them, ±0.0 and tiny/subnormal values -- those inside [lo, hi]."""
    t = dtype.type
    info = np.finfo(dtype)
    candidates = [lo, hi, float(np.nextafter(t(lo), t(np.inf))), float(np.nextafter(t(hi), t(-np.inf))),
                  0.0, -0.0, float(info.smallest_subnormal), -float(info.smallest_subnormal),
                  float(info.tiny), -float(info.tiny)]
    out: list[float] = []
    for v in candidates:
        if lo <= v <= hi and not any(v == w and math.copysign(1, v) == math.copysign(1, w) for w in out):
            out.append(v)
    return out


def _thresholds(spec: Any) -> list[_Threshold]:
    """Zero sets of predicates, Piecewise conditions, Min/Max ties and Abs arguments."""
    import sympy as sp

    from sdab_verify.spec import switching_expressions

    found = switching_expressions(spec, domain_zeros=False)  # sorted: draws replay in any process
    out, seen = [], set()
    index = {s: i for i, s in enumerate(spec.symbols)}
    for g in found:
        if not g.free_symbols or g in seen or len(out) >= _MAX_THRESHOLDS:
            continue
        seen.add(g)
        coords = tuple(sorted(index[s] for s in g.free_symbols if s in index))
        out.append(_Threshold(sp.lambdify(list(spec.symbols), g, modules="math"), coords, str(g)))
    return out


def _relations(spec: Any) -> list[_Relation]:
    import sympy as sp

    out = []
    for r in spec.relations:
        solutions: dict[int, list[Callable[..., float]]] = {}
        for i, s in enumerate(spec.symbols):
            if s in r.free_symbols and sp.degree(r, s) <= 2:
                roots = sorted(sp.solve(r, s), key=str)
                if roots:
                    solutions[i] = [sp.lambdify(list(spec.symbols), root, modules="math") for root in roots]
        if solutions:
            out.append(_Relation(solutions))
    return out


def _observation(core: _ObsCore, thresholds: bool, relations: bool) -> st.SearchStrategy[np.ndarray]:
    width = _width(core.dtype)
    coords = [st.sampled_from(sp) | st.floats(lo, hi, width=width) if lo < hi else st.just(lo)
              for sp, lo, hi in zip(core.specials, core.low, core.high)]
    moves = st.lists(st.tuples(st.integers(0, max(len(core.thresholds) - 1, 0)), st.integers(0, 10**6),
                               st.sampled_from([0, -1, 1])), max_size=2 if thresholds and core.thresholds else 0)

    def build(values: list[float], chosen: list[tuple[int, int, int]]) -> np.ndarray:
        x = np.array(values, dtype=np.float64)
        fixed: set[int] = set()
        for which, pick, offset in chosen:
            _move_onto(core, core.thresholds[which], x, pick, offset, fixed)
        if relations:
            _project(core, x, fixed)
        return x.astype(core.dtype)

    return st.builds(build, st.tuples(*coords).map(list), moves)


def _move_onto(core: _ObsCore, thr: _Threshold, x: np.ndarray, pick: int, offset: int, fixed: set[int]) -> None:
    """Set one coordinate of x to a root of thr.g (adjacent floats bracketing the sign change) ± ulp."""
    free = [c for c in thr.coords if c not in fixed and core.low[c] < core.high[c]]
    if not free:
        return
    c = free[pick % len(free)]
    root = _bracket_root(thr.g, x, c, core.low[c], core.high[c], core.dtype)
    if root is None:
        return
    t = core.dtype.type
    value = t(root)
    if offset:
        value = np.nextafter(value, t(math.inf) if offset > 0 else t(-math.inf))
    if core.low[c] <= float(value) <= core.high[c]:
        x[c] = float(value)
        fixed.add(c)


def _bracket_root(g: Callable[..., float], x: np.ndarray, c: int, lo: float, hi: float,
                  dtype: np.dtype) -> float | None:
    """The float (of ``dtype``) where g changes sign along coordinate c: bisection to adjacent floats."""
    def sign(v: float) -> float:
        y = x.copy()
        y[c] = v
        try:
            r = float(g(*y))
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):
            return math.nan
        return 0.0 if r == 0 else math.copysign(1.0, r)

    a, b = lo, hi
    sa, sb = sign(a), sign(b)
    if sa == 0:
        return a
    if sb == 0:
        return b
    if not (sa * sb < 0):
        return None
    t = dtype.type
    for _ in range(200):
        if float(np.nextafter(t(a), t(b))) >= b:
            break
        m = float(t((a + b) / 2))
        if m <= a or m >= b:
            m = float(np.nextafter(t(a), t(b)))
        sm = sign(m)
        if sm == 0:
            return m
        if math.isnan(sm):
            return None
        a, b = (m, b) if sm == sa else (a, m)
    return a if sign(a) == 0 else b


def _project(core: _ObsCore, x: np.ndarray, fixed: set[int]) -> None:
    """Satisfy each relation by solving for a coordinate that no threshold move fixed."""
    for rel in core.relations:
        for c, roots in rel.solutions.items():
            if c in fixed:
                continue
            best = None
            for f in roots:
                try:
                    v = complex(f(*x))
                except (ValueError, ZeroDivisionError, OverflowError, TypeError):
                    continue
                if v.imag == 0 and core.low[c] <= v.real <= core.high[c]:
                    if best is None or abs(v.real - x[c]) < abs(best - x[c]):
                        best = v.real
            if best is not None:
                x[c] = best
                fixed.add(c)
                break


# =============================================================================================
# Private core: environment families (parameters and initial states)
# =============================================================================================
class _Family:
    """How to perturb one environment and set its initial state.

    ``before_reset(env, params, state)`` runs before every reset (parameters that the env reads
    on reset, restored to defaults when absent); ``after_reset(env, state)`` sets the state after
    the first reset and returns the new observation (or None when ``before_reset`` did it).
    """

    env_id = ""

    def states(self, spec: Any) -> st.SearchStrategy[dict[str, float]]:
        raise NotImplementedError

    def before_reset(self, env: Any, params: dict[str, float], state: dict[str, float] | None) -> None:
        raise NotImplementedError

    def after_reset(self, env: Any, state: dict[str, float]) -> np.ndarray | None:
        return None


def _with_defaults(env_id: str, params: dict[str, float]) -> dict[str, float]:
    return {name: params.get(name, default) for name, (_, _, default) in PARAMETER_RANGES[env_id].items()}


class _Pendulum(_Family):
    """Pendulum-v1: g, m, l attributes; state (θ, θ̇) set on ``unwrapped.state``."""

    env_id = "Pendulum-v1"

    def states(self, spec: Any) -> st.SearchStrategy[dict[str, float]]:
        if spec.env_id == self.env_id and spec.obs_dim == 3:  # [cos θ, sin θ, θ̇]: use the spec's thresholds
            return observations(spec, dtype=np.float32).map(
                lambda o: {"theta": math.atan2(float(o[1]), float(o[0])), "theta_dot": float(o[2])})
        return st.fixed_dictionaries({"theta": st.floats(-math.pi, math.pi), "theta_dot": st.floats(-8.0, 8.0)})

    def before_reset(self, env: Any, params: dict[str, float], state: dict[str, float] | None) -> None:
        u = env.unwrapped
        p = _with_defaults(self.env_id, params)
        u.g, u.m, u.l = float(p["g"]), float(p["m"]), float(p["l"])

    def after_reset(self, env: Any, state: dict[str, float]) -> np.ndarray:
        u = env.unwrapped
        u.state = np.array([state["theta"], state["theta_dot"]], dtype=np.float64)
        return u._get_obs()


class _LunarLander(_Family):
    """LunarLander-v3: gravity/wind/turbulence attributes (read on reset); lander velocities set after it.

    The state is (vx, vy, angular_vel) in observation units; after setting the bodies' velocities
    one engines-off step (as the env's own reset does) computes the observation.
    """

    env_id = "LunarLander-v3"
    _RANGES = {"vx": (-3.0, 3.0), "vy": (-3.0, 1.0), "angular_vel": (-3.0, 3.0)}

    def states(self, spec: Any) -> st.SearchStrategy[dict[str, float]]:
        def clipped(o: np.ndarray) -> dict[str, float]:
            picked = {"vx": float(o[2]), "vy": float(o[3]), "angular_vel": float(o[5])}
            return {k: min(max(v, self._RANGES[k][0]), self._RANGES[k][1]) for k, v in picked.items()}

        if spec.env_id == self.env_id and spec.obs_dim == 8:
            return observations(spec, dtype=np.float32, relations=False).map(clipped)
        return st.fixed_dictionaries({k: st.floats(lo, hi) for k, (lo, hi) in self._RANGES.items()})

    def before_reset(self, env: Any, params: dict[str, float], state: dict[str, float] | None) -> None:
        u = env.unwrapped
        p = _with_defaults(self.env_id, params)
        u.gravity = float(p["gravity"])
        u.enable_wind = bool(p["enable_wind"] >= 0.5)
        u.wind_power, u.turbulence_power = float(p["wind_power"]), float(p["turbulence_power"])

    def after_reset(self, env: Any, state: dict[str, float]) -> np.ndarray:
        from gymnasium.envs.box2d import lunar_lander as ll

        u = env.unwrapped
        velocity = (state["vx"] * ll.FPS / (ll.VIEWPORT_W / ll.SCALE / 2),
                    state["vy"] * ll.FPS / (ll.VIEWPORT_H / ll.SCALE / 2))
        for body in [u.lander, *u.legs]:
            body.linearVelocity = velocity
            body.angularVelocity = state["angular_vel"] * ll.FPS / 20.0
        obs, *_ = env.step(np.zeros(2, dtype=np.float32))
        return obs


class _Highway(_Family):
    """sdab/Highway-v0: config overrides (density, speeds, lane keepers; ego lane and speed) before reset."""

    env_id = "sdab/Highway-v0"

    def states(self, spec: Any) -> st.SearchStrategy[dict[str, float]]:
        return st.fixed_dictionaries({"ego_lane": st.sampled_from([0, 1, 2]),
                                      "ego_speed": st.sampled_from([0.0, 30.0, 38.0]) | st.floats(0.0, 38.0)})

    def before_reset(self, env: Any, params: dict[str, float], state: dict[str, float] | None) -> None:
        config: dict[str, Any] = dict(_with_defaults(self.env_id, params))
        config["ego_lane"] = None if state is None else int(state["ego_lane"])
        top = config["speed_limit"] + config["speed_spread"]
        speed = None if state is None else min(float(state["ego_speed"]), top)
        config["ego_speed"] = (25.0, 30.0) if speed is None else (speed, speed)
        env.unwrapped.configure(config)


_FAMILIES: dict[str, _Family] = {f.env_id: f for f in (_Pendulum(), _LunarLander(), _Highway())}


def _params(ranges: dict[str, tuple[float, float, float]]) -> st.SearchStrategy[dict[str, float]]:
    """Each parameter shrinks to its default; else a range end or a float inside."""
    def one(lo: float, hi: float, default: float) -> st.SearchStrategy[float]:
        return st.just(default) | st.sampled_from([lo, hi]) | st.floats(lo, hi)

    return st.fixed_dictionaries({name: one(*r) for name, r in ranges.items()})


# =============================================================================================
# Small helpers
# =============================================================================================
def _spec(spec: Any) -> Any:
    from sdab_verify.spec import load

    return load(spec)


def _spec_ref(spec: Any) -> str:
    """A string that reloads ``spec`` in another process: its shipped name, else its source path."""
    if isinstance(spec, str):
        return spec
    from sdab_verify.spec import load

    try:
        if load(spec.name) is spec:
            return spec.name
    except SdabError:
        pass
    return str(spec.source)


def _width(dtype: np.dtype) -> int:
    return 32 if dtype == np.float32 else 64


def _floats(a: Any) -> list[float]:
    return [float(v) for v in np.asarray(a).reshape(-1)]


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _json_safe(value: Any) -> Any:
    """NaN/±inf as strings, so a case survives strict JSON (``allow_nan=False``)."""
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def _from_json_safe(value: Any) -> Any:
    if isinstance(value, str) and value in ("nan", "inf", "-inf"):
        return float(value)
    if isinstance(value, dict):
        return {k: _from_json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_json_safe(v) for v in value]
    return value
