"""The actor of a loaded agent as plain affine/activation layers (float64 copies of its float32 weights).

What the verifier reasons about is exactly what ``LoadedAgent.predict(obs, deterministic=True)``
computes: the observation normalized by the loader's own ``normalize_obs`` when the agent has
observation statistics (rl-zoo's ``vecnormalize.pkl``; a monotone map per coordinate, see
:func:`~sdab_verify.verify.propagate.network_input_box`), cast to float32, the MLP in float32, the
output squash ``tanh`` and SB3's affine ``unscale_action`` to the action box (or the identity for
sdab's bounded policies). Anything else (state-dependent exploration, a non-flatten features
extractor, an activation without a sound relaxation here) is refused with one
:class:`~sdab_verify.errors.SdabError` line, never approximated.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from sdab_verify.errors import SdabError

#: activation name (as in the layer list) -> torch.nn class name
ACTIVATIONS = {"relu": "ReLU", "tanh": "Tanh"}


@dataclasses.dataclass
class ActorNet:
    """A feed-forward actor ``a = affine(tanh(net(float32(obs))))``.

    :param weights: per layer, W of shape (out, in), float64 (exact copies of float32 values).
    :param biases: per layer, b of shape (out,).
    :param activations: per layer, ``"relu"``, ``"tanh"`` or ``"identity"`` (the last is ``"identity"``:
        the output squash is separate).
    :param squash: ``"tanh"`` (SAC/TD3) -- the pre-activation output goes through tanh.
    :param action_low: the action box the squashed output is mapped to (float32 values).
    :param action_high: its upper corner.
    :param identity_scaling: True when the squashed output *is* the action (sdab's bounded policies).
    :param action_dtype: the action Box's dtype (``float32`` or ``float64``): SB3's ``unscale_action``
        runs in it.
    :param aux_heads: (W, b) of Linear heads on the last hidden layer that ``predict`` computes too
        (SAC's ``log_std``): they do not change the action, but one that overflows to NaN makes
        torch's Normal raise, so they are bounded for overflow like the actor's own layers.
    :param normalization: the loader's :class:`~sdab_verify.loading.NormalizationStats` applied to
        the observation before the network (None: the network reads the observation itself).
    """

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    activations: list[str]
    squash: str
    action_low: np.ndarray
    action_high: np.ndarray
    identity_scaling: bool
    description: str = ""
    action_dtype: str = "float32"
    aux_heads: list[tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=list)
    normalization: Any = None

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The network's input for observations ``obs`` (batch, in_dim): the loader's own
        ``normalize_obs`` (what ``LoadedAgent.predict`` runs; float32 values), as float64.

        >>> net = ActorNet([np.eye(1)], [np.zeros(1)], ["identity"], "tanh", -np.ones(1), np.ones(1), False)
        >>> net.normalize(np.array([[0.25]])).tolist()
        [[0.25]]
        """
        obs = np.asarray(obs, dtype=np.float64)
        if self.normalization is None:
            return obs
        with np.errstate(all="ignore"):  # an observation beyond float32's range normalizes to the clip
            return np.asarray(self.normalization.normalize_obs(obs), dtype=np.float64)

    def observation_of(self, inputs: np.ndarray) -> np.ndarray:
        """An observation whose network input is (about) ``inputs`` -- the inverse of the affine part
        of the normalization (for mapping Marabou's witnesses back; they are re-executed anyway)."""
        inputs = np.asarray(inputs, dtype=np.float64)
        if self.normalization is None:
            return inputs
        return self.normalization.obs_mean + inputs * self.input_std()

    def input_std(self) -> np.ndarray:
        """Per observation dim, what the normalization divides by (1 without one)."""
        if self.normalization is None:
            return np.ones(self.in_dim)
        return np.sqrt(self.normalization.obs_var + self.normalization.epsilon)

    @property
    def in_dim(self) -> int:
        return int(self.weights[0].shape[1])

    @property
    def out_dim(self) -> int:
        return int(self.weights[-1].shape[0])

    def pre_activation(self, x: np.ndarray) -> np.ndarray:
        """The real-valued (float64) pre-squash output for inputs ``x`` (batch, in_dim)."""
        h = np.asarray(x, dtype=np.float64)
        for W, b, act in zip(self.weights, self.biases, self.activations):
            h = h @ W.T + b
            if act == "relu":
                h = np.maximum(h, 0.0)
            elif act == "tanh":
                h = np.tanh(h)
        return h

    def to_torch(self, bias_scale: float = 1.0) -> Any:
        """The pre-squash network as a float64 ``torch.nn.Sequential`` (for the ONNX export).

        :param bias_scale: multiplies every bias (a power of two: exact). For a ReLU network this
            computes ``bias_scale * m(x / bias_scale)``, every neuron scaled by the same factor."""
        import torch

        modules: list[Any] = []
        for W, b, act in zip(self.weights, self.biases, self.activations):
            linear = torch.nn.Linear(W.shape[1], W.shape[0]).double()
            with torch.no_grad():
                linear.weight.copy_(torch.from_numpy(W))
                linear.bias.copy_(torch.from_numpy(b * bias_scale))
            modules.append(linear)
            if act in ACTIVATIONS:
                modules.append(getattr(torch.nn, ACTIVATIONS[act])())
        return torch.nn.Sequential(*modules)


def _layers_of(module: Any, what: str) -> list[tuple[Any, str]]:
    """``[(Linear, following activation), ...]`` of a Sequential/Linear; anything else is refused."""
    import torch

    children = list(module) if isinstance(module, torch.nn.Sequential) else [module]
    out: list[tuple[Any, str]] = []
    for child in children:
        if isinstance(child, torch.nn.Linear):
            out.append((child, "identity"))
        elif isinstance(child, (torch.nn.ReLU, torch.nn.Tanh)) and out and out[-1][1] == "identity":
            out[-1] = (out[-1][0], "relu" if isinstance(child, torch.nn.ReLU) else "tanh")
        elif isinstance(child, torch.nn.Identity):
            continue
        else:
            raise SdabError(
                f"verify: unsupported layer {type(child).__name__} in {what} (supported: Linear, ReLU, Tanh)"
            )
    return out


def _check_flatten(actor: Any) -> None:
    from stable_baselines3.common.torch_layers import FlattenExtractor

    extractor = getattr(actor, "features_extractor", None)
    if extractor is not None and not isinstance(extractor, FlattenExtractor):
        raise SdabError(f"verify: unsupported features extractor {type(extractor).__name__} (only FlattenExtractor)")


def extract_actor(agent: Any) -> ActorNet:
    """The deterministic actor of a :class:`~sdab_verify.loading.LoadedAgent` as an :class:`ActorNet`.

    :param agent: a loaded agent (SAC, TD3/DDPG, sdab's bsac/btd3).
    :raises SdabError: an actor this verifier cannot represent exactly.
    """
    policy = agent.policy
    # TQC is loaded as its actor alone (the policy *is* SB3's SAC Actor); the others hold it as .actor
    actor = policy if agent.kind == "tqc" else getattr(policy, "actor", None)
    if actor is None:
        raise SdabError(f"verify: {agent.algo} has no deterministic actor (supported: SAC, TD3/DDPG, bsac, btd3)")
    _check_flatten(actor)
    if getattr(actor, "use_sde", False):
        raise SdabError("verify: SAC with state-dependent exploration (use_sde) is not supported")
    if hasattr(actor, "latent_pi") and hasattr(actor, "mu"):  # SAC-style: tanh(mu(latent_pi(obs)))
        layers = _layers_of(actor.latent_pi, "actor.latent_pi") + _layers_of(actor.mu, "actor.mu")
        if layers[-1][1] != "identity":
            raise SdabError("verify: actor.mu must end in a Linear layer")
    elif hasattr(actor, "mu"):  # TD3-style: mu = MLP ending in Tanh
        layers = _layers_of(actor.mu, "actor.mu")
        if layers[-1][1] != "tanh":
            raise SdabError("verify: a TD3/DDPG actor must end in Tanh")
        layers[-1] = (layers[-1][0], "identity")
    else:
        raise SdabError(f"verify: unrecognised actor {type(actor).__name__}")
    if not getattr(policy, "squash_output", True) and not agent.algo.startswith("sdab:"):
        raise SdabError("verify: the policy does not squash its output with tanh")
    space = agent.action_space
    dtype = np.dtype(getattr(space, "dtype", None) or np.float32)
    if dtype not in (np.float32, np.float64):  # float16: SB3's high - low rounds far above the float32 margin
        raise SdabError(f"verify: action space dtype {dtype} is not supported (float32 or float64)")
    low = np.asarray(space.low, dtype=np.float64).reshape(-1)
    high = np.asarray(space.high, dtype=np.float64).reshape(-1)
    identity = type(policy).unscale_action is not _sb3_unscale()
    weights = [lin.weight.detach().cpu().double().numpy().copy() for lin, _ in layers]
    biases = [
        lin.bias.detach().cpu().double().numpy().copy() if lin.bias is not None else np.zeros(lin.weight.shape[0])
        for lin, _ in layers
    ]
    net = ActorNet(
        weights,
        biases,
        [act for _, act in layers],
        "tanh",
        low,
        high,
        identity,
        description=" -> ".join(f"{w.shape[1]}x{w.shape[0]} {a}" for w, (_, a) in zip(weights, layers)),
        action_dtype=str(dtype),
        aux_heads=_aux_heads(actor),
        normalization=_observation_normalization(agent, weights[0].shape[1]),
    )
    if net.normalization is not None:
        net.description = f"vecnormalize(clip {net.normalization.clip_obs:g}) -> {net.description}"
    _check_shapes(net, agent)
    return net


def _observation_normalization(agent: Any, in_dim: int) -> Any:
    """The agent's observation statistics as ``predict`` applies them, or None (none, or reward-only).

    Only the loader's own :class:`~sdab_verify.loading.NormalizationStats` is accepted: its
    ``normalize_obs`` is elementwise ``float32(clip((x - mean) / sqrt(var + eps), -c, c))`` in float64,
    monotone in each coordinate under round-to-nearest, which is what the network-input box relies on."""
    from sdab_verify.loading.vecnormalize import NormalizationStats

    norm = agent.normalization
    if norm is None or not norm.norm_obs or norm.obs_mean is None:
        return None
    if type(norm) is not NormalizationStats:
        raise SdabError(f"verify: unrecognised observation normalization {type(norm).__name__}")
    mean, var = np.asarray(norm.obs_mean), np.asarray(norm.obs_var)
    if mean.shape != (in_dim,) or var.shape != (in_dim,) or mean.dtype != np.float64 or var.dtype != np.float64:
        raise SdabError(
            f"verify: normalization statistics of shape {mean.shape} do not match the actor's input ({in_dim},)"
        )
    std = np.sqrt(var + norm.epsilon)
    usable = np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)
    if not (usable and math.isfinite(norm.clip_obs) and norm.clip_obs > 0):
        raise SdabError("verify: the normalization statistics are not finite, positive numbers")
    _check_monotone_model(norm, mean, std)
    return norm


def _check_monotone_model(norm: Any, mean: np.ndarray, std: np.ndarray) -> None:
    """Refuse when the loader's ``normalize_obs`` is not (any longer) the elementwise map the
    network-input box assumes monotone: compared bit for bit with it on probes around the mean,
    the clip and far out (a guard against drift of that code, not a proof)."""
    c = norm.clip_obs
    offsets = np.array([-1e30, -2 * c, -c, -c / 3, -1e-3, 0.0, 1e-3, c / 3, c, 2 * c, 1e30])
    probe = mean + offsets[:, None] * std
    with np.errstate(all="ignore"):
        probe = np.concatenate([probe, probe.astype(np.float32).astype(np.float64)])
        expected = np.clip((probe - mean) / std, -c, c).astype(np.float32)
        got = np.asarray(norm.normalize_obs(probe))
    if got.dtype != np.float32 or got.shape != expected.shape or not np.array_equal(got, expected):
        raise SdabError(
            "verify: the loader's observation normalization is not float32(clip((x - mean) / sqrt(var + eps))) "
            "elementwise, which the verifier's input box assumes"
        )


def _aux_heads(actor: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    import torch

    head = getattr(actor, "log_std", None)
    if not isinstance(head, torch.nn.Linear):
        return []
    W = head.weight.detach().cpu().double().numpy().copy()
    b = head.bias.detach().cpu().double().numpy().copy() if head.bias is not None else np.zeros(W.shape[0])
    return [(W, b)]


def _sb3_unscale() -> Any:
    from stable_baselines3.common.policies import BasePolicy

    return BasePolicy.unscale_action


def _check_shapes(net: ActorNet, agent: Any) -> None:
    obs_shape = getattr(agent.observation_space, "shape", None)
    if obs_shape is None or len(obs_shape) != 1 or obs_shape[0] != net.in_dim:
        raise SdabError(f"verify: observation shape {obs_shape} does not match the actor's input {net.in_dim}")
    if net.out_dim != net.action_low.size:
        raise SdabError(f"verify: the actor has {net.out_dim} outputs, the action space {net.action_low.size} dims")
    for W, b in list(zip(net.weights, net.biases)) + net.aux_heads:
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
            raise SdabError("verify: the actor's weights are not all finite")


def policy_actions(agent: Any, states: np.ndarray) -> np.ndarray:
    """The real policy's deterministic actions (batch, act_dim) for float states (batch, obs_dim).

    A state on which the policy raises (SB3's distributions refuse a NaN mean, e.g. after a float32
    overflow inside the network) gets NaN actions: it acts no number, a violation of any bound."""
    import torch

    states32 = np.asarray(states, dtype=np.float32)
    with torch.no_grad():
        try:
            actions, _ = agent.predict(states32, deterministic=True)
        except Exception:  # noqa: BLE001 -- find the rows that raise, one at a time
            return np.stack([_one_action(agent, s) for s in states32]) if len(states32) else np.zeros((0, 1))
    return np.asarray(actions, dtype=np.float64).reshape(len(states), -1)


def policy_actions_one_by_one(agent: Any, states: np.ndarray) -> np.ndarray:
    """As :func:`policy_actions`, each state asked alone (as an environment asks the policy; torch
    may round a batch differently)."""
    import torch

    states32 = np.asarray(states, dtype=np.float32)
    with torch.no_grad():
        rows = [_one_action(agent, s) for s in states32]
    return np.stack(rows) if rows else np.zeros((0, 1))


def _one_action(agent: Any, state: np.ndarray) -> np.ndarray:
    size = int(np.prod(getattr(getattr(agent, "action_space", None), "shape", (1,)) or (1,)))
    try:
        action, _ = agent.predict(state[None], deterministic=True)
    except Exception:  # noqa: BLE001 -- the policy fails on this state: no action
        return np.full(size, np.nan)
    return np.asarray(action, dtype=np.float64).reshape(-1)
