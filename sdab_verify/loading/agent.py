"""The loaded agent and the entry points: :func:`load_agent`, :func:`read_agent_metadata`."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.errors import AgentFileError
from sdab_verify.loading import archive, policy, spaces, zoo
from sdab_verify.loading.archive import DEFAULT_LIMITS, ZipLimits, one_line_errors, printable
from sdab_verify.loading.vecnormalize import NormalizationStats, load_vecnormalize

#: the lower-case algorithm kind per allowlisted policy (see :func:`_kind`).
_KINDS = {
    "SAC": "sac",
    "TD3": "td3",
    "TQC": "tqc",
    "ARS": "ars",
    "ARSLinear": "ars",
    "DQN": "dqn",
    "PPO/A2C": "ppo",
    "sdab:BSACPolicy": "bsac",
    "sdab:BTD3Policy": "btd3",
}


@dataclasses.dataclass
class LoadedAgent:
    """A policy rebuilt from an agent file; the SB3 algorithm object is never created.

    The network to analyse is :attr:`actor`: a ``torch.nn.Module`` in evaluation mode that maps a
    batch of (already normalized, see :attr:`normalization`) float32 observations to the policy's
    deterministic output, *before* SB3 rescales it to the action space:

    * ``sac``/``tqc``/``bsac``: SB3's SAC ``Actor``; ``actor(obs, deterministic=True)`` is
      ``tanh(mu(latent_pi(obs)))`` in [-1, 1] (bsac: the same layers, same output); layers
      ``actor.latent_pi`` (Linear/activation), ``actor.mu`` (Linear, or Linear+Hardtanh with gSDE).
    * ``td3``/``ddpg``/``btd3``: SB3's TD3 ``Actor``; ``actor(obs)`` is ``actor.mu(obs)``, an
      ``nn.Sequential`` of Linear/activation layers ending in ``Tanh``.
    * ``ppo``/``a2c``/``trpo``: the ``ActorCriticPolicy`` itself (mean = ``action_net(mlp_extractor.policy_net(obs))``);
      ``dqn``: the Q-network ``policy.q_net`` (action = argmax).

    SB3 maps a squashed output ``u`` in [-1, 1] to ``low + (u + 1) (high - low) / 2`` (sdab-verify's
    own policies: identity), and clips unsquashed outputs to the Box; :meth:`predict` does exactly that.

    :param policy: the rebuilt SB3 policy (a ``torch.nn.Module``), in evaluation mode; for TQC the
        actor (SB3's SAC ``Actor``, a full ``BasePolicy`` with ``predict``).
    :param algo: a short algorithm name ("SAC", "TD3", "TQC", "PPO/A2C", "DQN" or "sdab:<Class>").
    :param policy_class: ``module.ClassName`` of the policy the file names.
    :param data: the zip's ``data`` JSON with every ``":serialized:"`` blob removed.
    :param warnings: what did not match exactly but was accepted (e.g. observation bounds).
    :param kind: lower-case algorithm: sac, td3, ddpg, tqc, ppo, a2c, trpo, dqn, bsac, btd3 (or sdab).
    :param trained_env: the env id and ``env_kwargs`` rl-zoo's ``args.yml``/``env_kwargs.yml`` beside
        the file say it was trained with (:func:`~sdab_verify.loading.zoo.training_env`): the
        file's claim, never applied; None when none is recorded.

    >>> import gymnasium as gym, tempfile, os
    >>> from stable_baselines3 import TD3
    >>> path = os.path.join(tempfile.mkdtemp(), "td3.zip")
    >>> TD3("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, device="cpu").save(path)
    >>> agent = load_agent(path)
    >>> agent.kind, type(agent.actor).__name__, agent.action_space.shape
    ('td3', 'Actor', (1,))
    """

    policy: Any
    algo: str
    policy_class: str
    observation_space: Any
    action_space: Any
    data: dict[str, Any]
    sb3_version: str | None
    source: Path
    sha256: str
    normalization: NormalizationStats | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)
    kind: str = ""
    trained_env: dict[str, Any] | None = None

    @property
    def actor(self) -> Any:
        """The actor network (see the class docstring for what each kind's module computes)."""
        if self.kind == "dqn":
            return self.policy.q_net
        return getattr(self.policy, "actor", None) or self.policy

    def predict(self, obs: Any, deterministic: bool = True, state: Any = None, episode_start: Any = None):
        """Return ``(action, state)`` like SB3's ``model.predict`` (observations normalized first).

        :param obs: one observation or a batch (leading batch dimension).
        :param deterministic: the policy's mode (mean/argmax) rather than a sample.
        """
        if self.normalization is not None:
            # a VecEnv stores observations in its space's dtype before VecNormalize sees them: an
            # env returning float64 for a float32 space is normalized from the float32 values
            obs = self.normalization.normalize_obs(np.asarray(obs).astype(self.observation_space.dtype, copy=False))
        return self.policy.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


@one_line_errors
def load_agent(
    path: str | Path,
    env: Any = None,
    *,
    observation_space: Any = None,
    action_space: Any = None,
    vecnormalize: str | Path | None = None,
    limits: ZipLimits = DEFAULT_LIMITS,
    companions: bool = True,
    exact_action_bounds: bool = False,
) -> LoadedAgent:
    """Load an SB3, sb3-contrib TQC (actor only) or sdab-verify agent zip without unpickling anything.

    Every size is capped before it is decompressed or allocated (:class:`ZipLimits`): the network's
    parameter count is computed from the metadata and checked against the limit and against what
    ``policy.pth`` stores before any module is built.

    :param path: the agent ``.zip``.
    :param env: the environment to run it in (gymnasium ``Env`` or SB3 ``VecEnv``); its spaces are
        used and checked against the file's readable metadata. Without it (and without explicit
        spaces) the spaces are rebuilt from the readable metadata.
    :param observation_space: overrides ``env.observation_space``.
    :param action_space: overrides ``env.action_space``.
    :param vecnormalize: an rl-zoo ``vecnormalize.pkl`` to read with :func:`load_vecnormalize`
        (default: found next to the agent, see ``companions``).
    :param limits: size caps (zip bombs, oversized networks).
    :param companions: read rl-zoo's files next to the agent (:mod:`~sdab_verify.loading.zoo`):
        its normalization statistics (``<stem>/vecnormalize.pkl`` or ``vec_normalize.pkl``) are
        applied, and a ``config.yml`` declaring stacked frames, observation-changing wrappers or a
        normalization without statistics is refused. False: the zip alone.
    :param exact_action_bounds: with an environment too, refuse an action Box whose pickle sdab
        does not read (without one it is always refused): SB3's ``load(path)`` rescales with the
        pickled bounds, and ``sdab audit`` runs the actions SB3 deploys.
    :raises AgentFileError: corrupt, truncated, oversized, unsupported or refused file (one line).
    """
    path = Path(path)
    members, sha256 = archive.read_agent(path, limits)
    data = archive.parse_data_json(members["data"])
    notes: list[str] = []
    trained: dict[str, Any] = {}
    declared: dict[str, Any] = {}
    if companions:
        vecnormalize = zoo.companion_files(path, vecnormalize, notes, trained, declared)
    policy_cls, algo = policy.resolve_policy_class(data.get("policy_class"))  # first: the clearest refusal
    obs_space = observation_space if observation_space is not None else getattr(env, "observation_space", None)
    act_space = action_space if action_space is not None else getattr(env, "action_space", None)
    obs_space = spaces.checked_space(
        "observation_space", data.get("observation_space"), obs_space, notes, strict=False, limits=limits
    )
    act_space = spaces.checked_space(
        "action_space",
        data.get("action_space"),
        act_space,
        notes,
        strict=True,
        limits=limits,
        exact=exact_action_bounds,
    )
    kwargs = policy.policy_kwargs(data, algo, notes, limits)
    count = policy.parameter_count(policy_cls, algo, obs_space, act_space, kwargs)
    if count > limits.max_parameters:  # before the weights are even read
        policy.check_parameter_budget(count, {}, algo, limits)
    state = archive.load_weights(members["policy.pth"], limits)
    archive.check_pytorch_variables(members, limits)  # SB3's load applies them after the weights
    policy.check_layout(state, algo, _version(members))
    policy.check_parameter_budget(count, state, algo, limits)
    module = policy.build_policy(policy_cls, algo, obs_space, act_space, kwargs, state)
    module_name, class_name = policy.policy_class_name(data.get("policy_class"))
    agent = LoadedAgent(
        policy=module,
        algo=algo,
        policy_class=f"{module_name}.{class_name}",
        observation_space=obs_space,
        action_space=act_space,
        data=archive.readable(data),
        sb3_version=_version(members),
        source=path,
        sha256=sha256,
        warnings=[printable(note) for note in notes],  # notes quote the file's own strings
        kind=_kind(algo, data),
        trained_env=trained or None,
    )
    if vecnormalize is not None:
        if type(obs_space).__name__ != "Box":  # VecNormalize asserts Box (or Dict) observations
            raise AgentFileError(
                f"{vecnormalize}: normalization statistics apply to Box observations only, "
                f"this agent observes a {type(obs_space).__name__}"
            )
        agent.normalization = load_vecnormalize(vecnormalize, obs_shape=tuple(obs_space.shape), limits=limits)
        zoo.check_declared_normalization(declared, vecnormalize, agent.normalization.norm_obs)
    return agent


def _version(members: dict[str, bytes]) -> str | None:
    """The SB3 release the file says wrote it, as one printable line of at most 64 characters."""
    text = members.get("_stable_baselines3_version", b"").decode("utf-8", "replace").strip()
    return printable(text)[:64] or None


def _kind(algo: str, data: dict[str, Any]) -> str:
    """sac/td3/ddpg/tqc/ppo/a2c/trpo/dqn/bsac/btd3 (DDPG, A2C and TRPO told apart by their saved attributes)."""
    kind = _KINDS.get(algo, "sdab" if algo.startswith("sdab:") else algo.lower())
    if kind == "td3" and policy.is_ddpg(data):
        return "ddpg"
    if kind == "ppo" and "cg_max_steps" in data:  # sb3-contrib's TRPO saves SB3's ActorCriticPolicy
        return "trpo"
    if kind == "ppo" and "clip_range" not in data:
        return "a2c"
    return kind


@one_line_errors
def read_agent_metadata(path: str | Path, limits: ZipLimits = DEFAULT_LIMITS) -> tuple[dict[str, Any], str]:
    """The zip's readable metadata (blobs removed) and its policy class ``module.Name``; no weights.

    For deciding how to run an agent before building its environment (e.g. whether it acts in
    the normalized action space of the enforcement wrapper). Nothing is unpickled or imported.

    :raises AgentFileError: as :func:`load_agent`.
    """
    members, _ = archive.read_agent(Path(path), limits)
    data = archive.parse_data_json(members["data"])
    module, name = policy.policy_class_name(data.get("policy_class"))
    return archive.readable(data), f"{module}.{name}"
