"""The fuzz layer's data: replayable cases and the normalized-action sources (policies).

A case is everything needed to re-run one example in another process: :class:`RolloutCase`
(environments x a policy x a horizon) and :class:`StateCase` (states x normalized actions, no
dynamics). Both are JSON round-trippable (non-finite floats through :mod:`sdab_verify.vocab`).
The policy classes here are public to the fuzz layer and the tests; users reach them through
:mod:`sdab_verify.strategies`.

>>> p = Constant({"value": [1.0], "dtype": "float32"})
>>> policy_from_json(p.to_json())(np.zeros((2, 3)), 0).tolist()
[[1.0], [1.0]]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec
from sdab_verify.vocab import from_json_safe, json_safe

__all__ = [
    "POLICY_KINDS",
    "Policy",
    "EnvCase",
    "RolloutCase",
    "StateCase",
    "Constant",
    "Cycle",
    "RandomExtremes",
    "MLP",
    "TruncNormal",
    "AgentPolicy",
    "CallablePolicy",
    "policy_from_json",
    "as_policy",
    "action_specials",
    "spec_ref",
    "vec",
]

#: the normalized-action sources :func:`sdab_verify.strategies.policies` knows, simplest first
POLICY_KINDS: tuple[str, ...] = ("adversarial", "mlp", "truncated_normal", "agent")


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
        return {"kind": self.kind, **json_safe(self.params)}

    def __repr__(self) -> str:
        shown = {k: v for k, v in self.params.items() if k not in ("obs_low", "obs_high")}
        return f"{self.kind}({', '.join(f'{k}={_short(v)}' for k, v in shown.items())})"


@dataclass
class EnvCase:
    """One environment instance: how it is reset, perturbed and started.

    :param env_id: the gymnasium id.
    :param seed: the seed of the first ``reset``.
    :param params: physical parameters (see :data:`sdab_verify.fuzz.families.PARAMETER_RANGES`).
    :param state: initial state set directly after the first reset (None: the env's own reset).
    """

    env_id: str
    seed: int = 0
    params: dict[str, float] = field(default_factory=dict)
    state: dict[str, float] | None = None

    def to_json(self) -> dict[str, Any]:
        return {"env_id": self.env_id, "seed": self.seed, "params": dict(self.params), "state": self.state}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EnvCase:
        return cls(
            str(data["env_id"]),
            _whole(data.get("seed", 0), "envs[].seed"),
            dict(data.get("params") or {}),
            None if data.get("state") is None else dict(data["state"]),
        )


def _whole(value: Any, what: str) -> int:
    """A case's count or seed as the fuzzer writes it (a non-negative int): ``int()`` read a tampered
    seed 1.5 as 1 and "3" as 3, so the replay ran another case than the file says."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise SdabError(f"case field {what}: {value!r} is not a non-negative integer (the fuzzer writes one)")
    return int(value)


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

    spec: str | Spec
    rescale: str
    envs: list[EnvCase]
    policy: Policy
    horizon: int
    anchor_fallback: str | None = None
    reference_every: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": "rollout",
            "spec": spec_ref(self.spec),
            "rescale": self.rescale,
            "anchor_fallback": self.anchor_fallback,
            "reference_every": self.reference_every,
            "horizon": self.horizon,
            "envs": [e.to_json() for e in self.envs],
            "policy": self.policy.to_json(),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RolloutCase:
        return cls(
            str(data["spec"]),
            str(data["rescale"]),
            [EnvCase.from_json(e) for e in data["envs"]],
            policy_from_json(data["policy"]),
            _whole(data["horizon"], "horizon"),
            data.get("anchor_fallback"),
            _whole(data.get("reference_every", 0), "reference_every"),
        )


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

    spec: str | Spec
    rescale: str
    states: list[np.ndarray]
    actions: list[np.ndarray]
    anchor_fallback: str | None = None
    reference_every: int = 1

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": "states",
            "spec": spec_ref(self.spec),
            "rescale": self.rescale,
            "anchor_fallback": self.anchor_fallback,
            "reference_every": self.reference_every,
            "states": json_safe([vec(s) for s in self.states]),
            "state_dtype": str(np.asarray(self.states[0]).dtype) if self.states else "float32",
            "actions": json_safe([vec(a) for a in self.actions]),
            "action_dtypes": [str(np.asarray(a).dtype) for a in self.actions],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> StateCase:
        states = [np.array(s, dtype=data.get("state_dtype", "float32")) for s in from_json_safe(data["states"])]
        dtypes = data.get("action_dtypes") or ["float32"] * len(states)
        actions = [np.array(a, dtype=d) for a, d in zip(from_json_safe(data["actions"]), dtypes)]
        return cls(
            data["spec"],
            data["rescale"],
            states,
            actions,
            data.get("anchor_fallback"),
            _whole(data.get("reference_every", 1), "reference_every"),
        )


# =============================================================================================
# The sources
# =============================================================================================
class Constant(Policy):
    """The same ã on every step."""

    kind = "constant"

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        value = np.array(self.params["value"], dtype=self.params["dtype"])
        return np.tile(value, (obs.shape[0], 1))


class Cycle(Policy):
    """values[(t // period) % len(values)] (alternating extremes are a cycle of two)."""

    kind = "cycle"

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        values = self.params["values"]
        value = np.array(values[(t // int(self.params["period"])) % len(values)], dtype=self.params["dtype"])
        return np.tile(value, (obs.shape[0], 1))


class RandomExtremes(Policy):
    """Each step, each env, each dim: an adversarial value drawn from a seeded stream."""

    kind = "random-extremes"

    def reset(self, env_seeds: Sequence[int]) -> None:
        self._rngs = _streams(self.params["seed"], env_seeds)
        self._values = np.array(
            action_specials(np.dtype(self.params["dtype"]), bool(self.params["valid_only"])), dtype=self.params["dtype"]
        )

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        d = int(self.params["act_dim"])
        picks = np.stack([rng.integers(0, len(self._values), size=d) for rng in self._rngs[: obs.shape[0]]])
        return self._values[picks]


class MLP(Policy):
    """A random MLP; weights ~ N(0, scale²/fan_in) from ``seed``, observation scaled to [-1, 1]."""

    kind = "mlp"

    def reset(self, env_seeds: Sequence[int]) -> None:
        p = self.params
        dtype = np.dtype(p["dtype"])
        rng = np.random.default_rng(int(p["seed"]))
        low, high = np.array(p["obs_low"]), np.array(p["obs_high"])
        self._centre, self._half = (low + high) / 2, np.where(high > low, (high - low) / 2, 1.0)
        sizes = [len(low), *p["widths"], int(p["act_dim"])]
        self._layers = [
            (
                (rng.standard_normal((m, n)) * p["scale"] / math.sqrt(m)).astype(dtype),
                (rng.standard_normal(n) * p["scale"] * 0.1).astype(dtype),
            )
            for m, n in zip(sizes, sizes[1:])
        ]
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


class TruncNormal(Policy):
    """Inverse-CDF samples of TruncatedNormal(μ, σ) on [-1, 1] from a seeded uniform stream."""

    kind = "truncated-normal"

    def reset(self, env_seeds: Sequence[int]) -> None:
        import torch

        from sdab_verify.distributions import TruncatedNormal

        tdtype = torch.float32 if self.params["dtype"] == "float32" else torch.float64
        self._dist = TruncatedNormal(
            torch.tensor(self.params["mu"], dtype=tdtype), torch.tensor(self.params["sigma"], dtype=tdtype)
        )
        self._rngs = _streams(self.params["seed"], env_seeds)

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        import torch

        u = np.stack([rng.random(len(self.params["mu"])) for rng in self._rngs[: obs.shape[0]]])
        return self._dist.icdf(torch.from_numpy(u)).numpy()


def _streams(seed: int, env_seeds: Sequence[int]) -> list[np.random.Generator]:
    """One generator per sub-env, keyed by (policy seed, env seed): independent of the batch."""
    return [np.random.default_rng([int(seed), int(s)]) for s in env_seeds]


_AGENTS: dict[tuple, Any] = {}


class AgentPolicy(Policy):
    """A trained agent acting deterministically in normalized actions."""

    kind = "agent"

    def reset(self, env_seeds: Sequence[int]) -> None:
        self._agent = _load_agent(self.params["path"])

    def __call__(self, obs: np.ndarray, t: int) -> np.ndarray:
        space = self._agent.observation_space
        if int(np.prod(space.shape)) != int(np.prod(np.shape(obs)[1:])):  # bad input, not a crash to report
            raise SdabError(
                f"{self.params['path']}: the agent observes {space}, the environment gives observations of "
                f"shape {tuple(np.shape(obs)[1:])}: an agent of another spec or environment?"
            )
        action, _ = self._agent.predict(np.asarray(obs, np.float32), deterministic=True)
        return np.asarray(action).reshape(obs.shape[0], -1)


def _load_agent(path: str) -> Any:
    """Load once per process and file version; refuse agents that do not act in normalized actions [-1, 1].

    The cache key holds the file's identity (inode, size, modification time): an agent saved over
    an earlier one at the same path is loaded again, never the old one fuzzed under its name.
    """
    import os

    try:
        st = os.stat(path)
        key = (path, st.st_ino, st.st_size, st.st_mtime_ns)
    except OSError:
        key = (path, None, None, None)  # load_agent says what is wrong with it
    if key not in _AGENTS:
        from sdab_verify.loading import load_agent

        agent = load_agent(path)
        space = agent.action_space
        if not (np.all(np.asarray(space.low) == -1.0) and np.all(np.asarray(space.high) == 1.0)):
            raise SdabError(
                f"{path}: the agent acts in raw action units {space}, not normalized ã in [-1, 1]; "
                f"audit it in monitor mode with `sdab audit` instead"
            )
        _AGENTS[key] = agent
    return _AGENTS[key]


class CallablePolicy(Policy):
    """A user's function ``f(obs_batch) -> actions`` or object with SB3's ``predict`` (not replayable)."""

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
    c.kind: c for c in (Constant, Cycle, RandomExtremes, MLP, TruncNormal, AgentPolicy)
}


def policy_from_json(data: dict[str, Any]) -> Policy:
    """Rebuild a policy from :meth:`Policy.to_json` (for replaying a saved case).

    :param data: the JSON dict (``kind`` plus the parameters).
    :raises SdabError: a kind that cannot be rebuilt from a file (a user's callable).
    """
    kind = data.get("kind")
    cls = _POLICY_CLASSES.get(kind)
    if cls is None:
        raise SdabError(f"cannot rebuild a policy of kind {kind!r} (replayable kinds: {', '.join(_POLICY_CLASSES)})")
    return cls({k: from_json_safe(v) for k, v in data.items() if k != "kind"})


def as_policy(obj: Any) -> Policy:
    """A :class:`Policy` from a Policy, an agent path, a callable or an SB3-like ``predict`` object.

    :param obj: the policy-like object.
    :raises SdabError: anything else.
    """
    if isinstance(obj, Policy):
        return obj
    if isinstance(obj, str) and obj.endswith(".zip"):
        return AgentPolicy({"path": obj})
    if callable(obj) or hasattr(obj, "predict"):
        return CallablePolicy(obj)
    raise SdabError(
        f"cannot use {type(obj).__name__} as a policy: give a callable obs_batch -> actions, "
        f"an object with predict(obs), or an agent .zip path"
    )


def action_specials(dtype: np.dtype, valid_only: bool) -> list[float]:
    """Adversarial normalized values in ``dtype``: ±1, one ulp inside, ±0.0, subnormals (+ invalid).

    :param dtype: the float type whose ulps are meant.
    :param valid_only: leave out ±1 ± ulp outside, NaN, ±inf and huge values.
    """
    info = np.finfo(dtype)
    one = dtype.type(1.0)
    inside = float(np.nextafter(one, dtype.type(0)))
    values = [
        1.0,
        -1.0,
        0.0,
        -0.0,
        inside,
        -inside,
        float(info.smallest_subnormal),
        -float(info.smallest_subnormal),
        float(info.tiny),
        0.5,
        -0.5,
    ]
    if not valid_only:
        outside = float(np.nextafter(one, dtype.type(2)))
        values += [outside, -outside, math.nan, math.inf, -math.inf, 1e30, -1e30]
    return values


def spec_ref(spec: str | Spec) -> str:
    """A string that reloads ``spec`` in another process: its shipped name, else its source path.

    :param spec: a spec reference or a loaded spec.
    """
    if isinstance(spec, str):
        return spec
    reference = getattr(spec, "reference", None)  # set by spec.load: the shipped name or "path.py:NAME"
    if reference:
        return reference
    from sdab_verify.spec import load

    try:
        if load(spec.name) is spec:
            return spec.name
    except SdabError:
        pass
    return str(spec.source)


def vec(x: Any) -> list | None:
    """A flat list of Python floats (None stays None): the JSON form of a state or an action."""
    return None if x is None else [float(v) for v in np.asarray(x, dtype=np.float64).reshape(-1)]


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."
