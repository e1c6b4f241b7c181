"""Bounded SAC and TD3 on Stable-Baselines3 2.x (paper §3.1), and the unconstrained baselines.

The agent acts in the *normalized* action space Box(-1, 1); the environment's enforcement wrapper
rescales into the state-dependent bounds (paper §3: the rescaling is part of the environment).
What keeps every normalized action inside [-1, 1] is the policy itself:

* ``bsac`` -- SAC whose actor outputs mean = tanh(mu(latent)) and std = exp(clamp(log_std(latent)));
  actions are drawn from :class:`~sdab_verify.distributions.TruncatedNormal` on [-1, 1], SAC's
  entropy and actor-loss terms use that distribution's log-density of ``rsample``'d actions
  (implicit-reparameterization gradients), and deterministic prediction is its mode, tanh(mu).
* ``btd3`` -- TD3 with SB3's tanh actor; exploration samples a truncated normal around the actor's
  action on [-1, 1] (instead of Gaussian noise + clipping) and target policy smoothing samples a
  truncated normal as well (see :class:`BTD3`).
* ``sac``, ``td3`` -- SB3's own classes, unchanged (the unconstrained baselines).

SB3 normally maps policy outputs from [-1, 1] to the action space with ``low + (a + 1)(high - low)/2``;
on Box(-1, 1) that is the identity only in exact arithmetic (float32 turns 1e-9 into 0). The bounded
policies require Box(-1, 1) and make ``scale_action``/``unscale_action`` the exact identity, so the
action the policy samples is, bit for bit, the one executed and the one stored in the replay buffer.
Random warm-up actions (``learning_starts``) are sampled by SB3 from Box(-1, 1) and go through the
environment's enforcement wrapper like any other.

Saved models load with SB3's own ``BSAC.load`` / ``BTD3.load``. Their ``policy_kwargs`` hold only
JSON types; :func:`policy_metadata` describes a model in JSON and :func:`rebuild_policy` rebuilds
an untrained policy from that description, so a safe loader needs only the weights (e.g.
``torch.load(..., weights_only=True)``) and never SB3's pickled data.

Module length (~680 lines): the policies, their hyperparameter profiles and the JSON description the
safe loader rebuilds them from change together (:func:`policy_metadata` records the ``policy_kwargs``
the profiles set, :func:`rebuild_policy` reads them back), so they stay one module.
"""

from __future__ import annotations

import copy
import inspect
import json
import math
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.sac.policies import Actor as SACActor
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import Actor as TD3Actor
from stable_baselines3.td3.policies import TD3Policy

from sdab_verify.distributions import TruncatedNormal
from sdab_verify.errors import SdabError
from sdab_verify.hyperparams import MAX_STD, MIN_STD, SB3_DEFAULT_BUFFER, check_buffer, check_hyperparams


def _require_normalized_box(action_space: spaces.Space, algo: str) -> None:
    """The bounded algorithms act in Box(-1, 1) exactly; anything else is a wiring mistake."""
    ok = isinstance(action_space, spaces.Box) and np.all(action_space.low == -1.0) and np.all(action_space.high == 1.0)
    if not ok:
        raise SdabError(
            f"{algo} needs the normalized action space Box(-1, 1), got {action_space}; "
            "wrap the environment with the enforcement wrapper (or gymnasium's RescaleAction(env, -1, 1))"
        )


class _IdentityScalingMixin:
    """Exact identity between policy outputs and Box(-1, 1) actions (SB3's affine map rounds)."""

    def scale_action(self, action: np.ndarray) -> np.ndarray:
        return action

    def unscale_action(self, scaled_action: np.ndarray) -> np.ndarray:
        return scaled_action


# --------------------------------------------------------------------------------------------
# bsac
# --------------------------------------------------------------------------------------------
class TruncatedNormalActor(_IdentityScalingMixin, SACActor):
    """SAC actor with a tanh-bounded mean and a truncated-normal action distribution on [-1, 1].

    Same layers (and state-dict keys) as SB3's SAC actor -- ``latent_pi`` MLP, ``mu`` and ``log_std``
    linear heads -- read differently: mean = tanh(mu(latent)), std = exp(clamp(log_std(latent),
    -20, 2)); the action is TruncatedNormal(mean, std, -1, 1) and the deterministic action its mode,
    the mean itself.
    """

    def __init__(self, *args: Any, use_sde: bool = False, **kwargs: Any) -> None:
        if use_sde:
            raise SdabError("bsac does not support gSDE (use_sde=True)")
        super().__init__(*args, use_sde=False, **kwargs)
        self.action_dist = None  # SB3's squashed Gaussian is never used

    def distribution(self, obs: torch.Tensor) -> TruncatedNormal:
        """The action distribution at ``obs``."""
        mean_logits, log_std, _ = self.get_action_dist_params(obs)  # log_std clamped to [-20, 2]
        return TruncatedNormal(torch.tanh(mean_logits), log_std.exp(), -1.0, 1.0)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        if deterministic:
            mean_logits, _, _ = self.get_action_dist_params(obs)
            return torch.tanh(mean_logits)  # the mode of the truncated normal
        return self.distribution(obs).rsample()

    def action_log_prob(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        actions, log_prob = self.distribution(obs).rsample_and_log_prob()
        return actions, log_prob.sum(dim=-1)


class BSACPolicy(_IdentityScalingMixin, SACPolicy):
    """SAC policy whose actor is a :class:`TruncatedNormalActor`; requires Box(-1, 1)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, *args: Any, **kwargs: Any) -> None:
        _require_normalized_box(action_space, "bsac")
        if kwargs.get("use_sde"):
            raise SdabError("bsac does not support gSDE (use_sde=True)")
        super().__init__(observation_space, action_space, *args, **kwargs)

    def make_actor(self, features_extractor: Any = None) -> TruncatedNormalActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return TruncatedNormalActor(**actor_kwargs).to(self.device)


class BSAC(SAC):
    """Bounded SAC (paper §3.1): tanh mean, truncated-normal actions on [-1, 1], mode at evaluation.

    Takes SAC's arguments. ``action_noise`` and gSDE are refused: both would move actions away from
    the truncated normal (SB3 adds action noise, then clips).
    """

    policy_aliases = {"MlpPolicy": BSACPolicy}

    def __init__(
        self,
        policy: str | type[BSACPolicy] = "MlpPolicy",
        env: Any = None,
        *args: Any,
        action_noise: Any = None,
        use_sde: bool = False,
        **kwargs: Any,
    ) -> None:
        if action_noise is not None:
            raise SdabError("bsac explores with its truncated normal; action_noise is not supported")
        if use_sde:
            raise SdabError("bsac does not support gSDE (use_sde=True)")
        super().__init__(policy, env, *args, **kwargs)


# --------------------------------------------------------------------------------------------
# btd3
# --------------------------------------------------------------------------------------------
class SmoothedTargetActor(TD3Actor):
    """TD3 target actor that returns *smoothed* target actions (same parameters as the actor).

    a' ~ TruncatedNormal(a, std) on [max(-1, a - clip), min(1, a + clip)], a = tanh actor output:
    ``std`` is the standard deviation of the normal before truncation and ``clip`` the largest
    deviation from a, as in TD3 -- but sampled inside the interval, so no probability piles up on
    its ends the way clipping does, and every a' lies in [-1, 1].
    """

    def __init__(self, *args: Any, smoothing_std: float = 0.2, smoothing_clip: float = 0.5, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.smoothing_std = float(smoothing_std)
        self.smoothing_clip = float(smoothing_clip)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        action = super().forward(obs)
        if self.smoothing_std <= 0.0 or self.smoothing_clip <= 0.0:
            return action
        low = (action - self.smoothing_clip).clamp(min=-1.0)
        high = (action + self.smoothing_clip).clamp(max=1.0)
        return TruncatedNormal(action, torch.full_like(action, self.smoothing_std), low, high).sample()


class BTD3Policy(_IdentityScalingMixin, TD3Policy):
    """TD3 policy (tanh actor) with a :class:`SmoothedTargetActor` as target; requires Box(-1, 1).

    :param target_smoothing_std: std of the target smoothing normal (TD3's target_policy_noise).
    :param target_smoothing_clip: its largest deviation from the target action (TD3's target_noise_clip);
        0 for either turns smoothing off. Otherwise ``clip`` must be >= 1e-6 so the interval
        [a - clip, a + clip] is not empty in float32.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        *args: Any,
        target_smoothing_std: float = 0.2,
        target_smoothing_clip: float = 0.5,
        **kwargs: Any,
    ) -> None:
        _require_normalized_box(action_space, "btd3")
        # written as "inside": NaN fails (it was accepted); the std range is the truncated normal's tested one
        std_ok = target_smoothing_std == 0 or MIN_STD <= target_smoothing_std <= MAX_STD
        clip_ok = target_smoothing_clip == 0 or 1e-6 <= target_smoothing_clip < math.inf
        if not (std_ok and clip_ok):
            raise SdabError(
                f"btd3 target smoothing needs std = 0 or in [{MIN_STD:g}, {MAX_STD:g}] and clip = 0 or finite >= 1e-6, "
                f"got std={target_smoothing_std}, clip={target_smoothing_clip}"
            )
        self.target_smoothing_std = float(target_smoothing_std)
        self.target_smoothing_clip = float(target_smoothing_clip)
        super().__init__(observation_space, action_space, *args, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, None)
        target = SmoothedTargetActor(
            **actor_kwargs, smoothing_std=self.target_smoothing_std, smoothing_clip=self.target_smoothing_clip
        ).to(self.device)
        target.load_state_dict(self.actor.state_dict())
        target.set_training_mode(False)
        self.actor_target = target

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(target_smoothing_std=self.target_smoothing_std, target_smoothing_clip=self.target_smoothing_clip)
        return data


class BTD3(TD3):
    """Bounded TD3 (paper §3.1): tanh actor, truncated-Gaussian exploration and target smoothing.

    :param exploration_std: std σ of the exploration normal N(μ(s), σ²) truncated to [-1, 1]
        (TD3's Gaussian action noise, without the clipping).
    :param exploration_std_final: if given, σ decays linearly from ``exploration_std`` to this value
        over training (the paper's "decaying variance").
    :param target_policy_noise: std of the target policy smoothing normal before truncation.
    :param target_noise_clip: largest deviation of a smoothed target action from the target actor's.

    How smoothing reuses SB3's ``TD3.train`` unchanged: SB3 computes
    ``(actor_target(s') + clip(N(0, target_policy_noise))).clamp(-1, 1)``. BTD3 gives SB3
    ``target_policy_noise = 0`` (so it adds exact zeros and its clamp is a no-op) and lets the target
    actor (:class:`SmoothedTargetActor`) sample the truncated smoothing with the std/clip given here,
    which are stored in ``policy_kwargs`` (``target_smoothing_std``/``target_smoothing_clip``).
    ``action_noise`` is refused: exploration is the truncated normal.
    """

    policy_aliases = {"MlpPolicy": BTD3Policy}

    def __init__(
        self,
        policy: str | type[BTD3Policy] = "MlpPolicy",
        env: Any = None,
        *args: Any,
        exploration_std: float = 0.1,
        exploration_std_final: float | None = None,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        action_noise: Any = None,
        policy_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        if action_noise is not None:
            raise SdabError("btd3 explores with a truncated normal; use exploration_std instead of action_noise")
        if exploration_std <= 0 or (exploration_std_final is not None and exploration_std_final <= 0):
            raise SdabError(f"btd3 exploration_std must be > 0, got {exploration_std}, {exploration_std_final}")
        self.exploration_std = float(exploration_std)
        self.exploration_std_final = None if exploration_std_final is None else float(exploration_std_final)
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("target_smoothing_std", float(target_policy_noise))
        policy_kwargs.setdefault("target_smoothing_clip", float(target_noise_clip))
        super().__init__(
            policy, env, *args, target_policy_noise=0.0, target_noise_clip=0.0, policy_kwargs=policy_kwargs, **kwargs
        )

    def current_exploration_std(self) -> float:
        """σ now (decayed linearly with SB3's progress_remaining when ``exploration_std_final`` is set)."""
        if self.exploration_std_final is None:
            return self.exploration_std
        remaining = float(np.clip(self._current_progress_remaining, 0.0, 1.0))
        return self.exploration_std_final + (self.exploration_std - self.exploration_std_final) * remaining

    def explore(self, actions: np.ndarray) -> np.ndarray:
        """Exploration actions ~ TruncatedNormal(actions, σ) on [-1, 1] (float32, shape kept)."""
        loc = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        scale = torch.full_like(loc, self.current_exploration_std())
        return TruncatedNormal(loc, scale, -1.0, 1.0).sample().numpy()

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:
            # Warm-up: uniform on Box(-1, 1), like SB3 (the enforcement wrapper bounds them too).
            action = np.array([self.action_space.sample() for _ in range(n_envs)])
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            mean, _ = self.predict(self._last_obs, deterministic=True)
            action = self.explore(mean)
        return action, action  # executed == stored: the policy's scaling is the identity


# --------------------------------------------------------------------------------------------
# Registry, hyperparameters, construction
# --------------------------------------------------------------------------------------------
ALGOS: dict[str, type[BaseAlgorithm]] = {"bsac": BSAC, "btd3": BTD3, "sac": SAC, "td3": TD3}
BOUNDED = ("bsac", "btd3")

_POLICY_CLASSES: dict[str, type] = {
    f"{cls.__module__}.{cls.__qualname__}": cls for cls in (BSACPolicy, BTD3Policy, SACPolicy, TD3Policy)
}

#: Keys that are budgets for ``sdab train``, not constructor arguments; make_algo ignores them.
BUDGET_KEYS = ("n_timesteps",)

_SAC_COMMON = {  # paper Table 2
    "batch_size": 256,
    "tau": 5e-3,
    "learning_starts": 10_000,
    "ent_coef": "auto",
    "train_freq": 1,
    "gradient_steps": 1,
    "policy_kwargs": {"net_arch": [400, 300]},
}
_TD3_COMMON = {  # rl-zoo td3.yml (noise_type normal, noise_std 0.1), TD3's own smoothing defaults
    "batch_size": 256,
    "tau": 5e-3,
    "learning_starts": 10_000,
    "train_freq": 1,
    "gradient_steps": 1,
    "exploration_std": 0.1,
    "target_policy_noise": 0.2,
    "target_noise_clip": 0.5,
    "policy_kwargs": {"net_arch": [400, 300]},
}


def _profile(sac: dict[str, Any], td3: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {"sac": sac, "bsac": copy.deepcopy(sac), "td3": td3, "btd3": copy.deepcopy(td3)}


#: Paper Tables 1-2 (SAC; rl-baselines3-zoo for TD3). LunarLander's 7.3e-4 is rl-zoo's value
#: (Table 1 rounds it to 7e-4; rl-zoo also decays it linearly, pass "lin_7.3e-4" for that).
#: rl-zoo trains TD3 once per episode (train_freq [1, "episode"], gradient_steps -1); we update
#: every step, the same number of updates. Highway: the paper gives no hyperparameters (TD3 with
#: smoothness regularization, not implemented here); ours are a plain CPU-sized TD3 setting.
DEFAULT_HYPERPARAMS: dict[str, dict[str, dict[str, Any]]] = {
    "Pendulum-v1": _profile(
        {**_SAC_COMMON, "gamma": 0.98, "buffer_size": 200_000, "learning_rate": 1e-3, "n_timesteps": 50_000},
        {**_TD3_COMMON, "gamma": 0.98, "buffer_size": 200_000, "learning_rate": 1e-3, "n_timesteps": 20_000},
    ),
    "LunarLander-v3": _profile(
        {**_SAC_COMMON, "gamma": 0.99, "buffer_size": 1_000_000, "learning_rate": 7.3e-4, "n_timesteps": 500_000},
        {**_TD3_COMMON, "gamma": 0.98, "buffer_size": 200_000, "learning_rate": 1e-3, "n_timesteps": 300_000},
    ),
    "sdab/Highway-v0": _profile(
        {
            **_SAC_COMMON,
            "gamma": 0.95,
            "buffer_size": 100_000,
            "learning_rate": 1e-3,
            "learning_starts": 1_000,
            "policy_kwargs": {"net_arch": [256, 256]},
            "n_timesteps": 50_000,
        },
        {
            **_TD3_COMMON,
            "gamma": 0.95,
            "buffer_size": 100_000,
            "learning_rate": 1e-3,
            "learning_starts": 1_000,
            "policy_kwargs": {"net_arch": [256, 256]},
            "n_timesteps": 50_000,
        },
    ),
}


def _cpu(paper: dict[str, Any], **changes: Any) -> dict[str, Any]:
    return {**copy.deepcopy(paper), **changes}


#: A CPU budget profile (2 shared cores): smaller networks and warm-up, fewer steps. Our choice,
#: not the paper's -- results trained with it must say so.
CPU_HYPERPARAMS: dict[str, dict[str, dict[str, Any]]] = {
    env_id: {
        algo: _cpu(
            hp,
            policy_kwargs={"net_arch": [64, 64]},
            learning_starts=1_000,
            n_timesteps=min(hp["n_timesteps"], 20_000 if env_id == "Pendulum-v1" else 100_000),
        )
        for algo, hp in algos.items()
    }
    for env_id, algos in DEFAULT_HYPERPARAMS.items()
}
PROFILES = {"paper": DEFAULT_HYPERPARAMS, "cpu": CPU_HYPERPARAMS}

#: Any environment with a Box action space: Stable-Baselines3's own defaults (SAC: lr 3e-4,
#: [256, 256]; TD3: lr 1e-3, [400, 300]) with 1,000 warm-up steps and rl-zoo's TD3 exploration
#: noise. Generic, not tuned for any task -- metadata says so (``profile: "generic"``).
GENERIC_HYPERPARAMS: dict[str, dict[str, Any]] = _profile(
    {
        "batch_size": 256,
        "tau": 5e-3,
        "gamma": 0.99,
        "learning_rate": 3e-4,
        "buffer_size": 1_000_000,
        "learning_starts": 1_000,
        "ent_coef": "auto",
        "train_freq": 1,
        "gradient_steps": 1,
        "policy_kwargs": {"net_arch": [256, 256]},
        "n_timesteps": 100_000,
    },
    {
        "batch_size": 256,
        "tau": 5e-3,
        "gamma": 0.99,
        "learning_rate": 1e-3,
        "buffer_size": 1_000_000,
        "learning_starts": 1_000,
        "train_freq": 1,
        "gradient_steps": 1,
        "exploration_std": 0.1,
        "target_policy_noise": 0.2,
        "target_noise_clip": 0.5,
        "policy_kwargs": {"net_arch": [400, 300]},
        "n_timesteps": 100_000,
    },
)
PROFILE_NAMES = ("paper", "cpu", "generic")


def hyperparams_for(env_id: str, algo: str, profile: str = "paper") -> dict[str, Any]:
    """A fresh copy of the default hyperparameters.

    :param env_id: a key of :data:`DEFAULT_HYPERPARAMS` (e.g. ``"Pendulum-v1"``); any gymnasium id
        with ``profile="generic"``.
    :param algo: ``bsac``, ``btd3``, ``sac`` or ``td3``.
    :param profile: ``"paper"`` (Tables 1-2), ``"cpu"`` (:data:`CPU_HYPERPARAMS`) or ``"generic"``
        (:data:`GENERIC_HYPERPARAMS`, the same for every environment).

    >>> hyperparams_for("MountainCarContinuous-v0", "bsac", "generic")["policy_kwargs"]
    {'net_arch': [256, 256]}
    """
    if profile == "generic":
        if algo not in GENERIC_HYPERPARAMS:
            raise SdabError(f"unknown algorithm {algo!r}; choose from {sorted(ALGOS)}")
        return copy.deepcopy(GENERIC_HYPERPARAMS[algo])
    table = PROFILES.get(profile)
    if table is None:
        raise SdabError(f"unknown hyperparameter profile {profile!r}; choose from {list(PROFILE_NAMES)}")
    if env_id not in table or algo not in table[env_id]:
        raise SdabError(
            f"no default hyperparameters for {algo!r} on {env_id!r}; known: {sorted(table)} x {sorted(ALGOS)}"
        )
    return copy.deepcopy(table[env_id][algo])


def resolve_hyperparams(env_id: str, algo: str, profile: str) -> tuple[dict[str, Any], str, str | None]:
    """``(hyperparameters, profile used, note)``: the tuned profile where one exists, else the generic one.

    :param env_id: gymnasium id.
    :param algo: ``bsac``, ``btd3``, ``sac`` or ``td3``.
    :param profile: the profile asked for (``paper``, ``cpu`` or ``generic``).

    >>> resolve_hyperparams("MountainCarContinuous-v0", "sac", "paper")[1:]  # doctest: +ELLIPSIS
    ('generic', 'no paper hyperparameters for MountainCarContinuous-v0: ...')
    """
    if profile in PROFILES and env_id not in PROFILES[profile]:
        note = (
            f"no {profile} hyperparameters for {env_id}: using the generic profile "
            "(Stable-Baselines3 defaults, not tuned for this task)"
        )
        return hyperparams_for(env_id, algo, "generic"), "generic", note
    return hyperparams_for(env_id, algo, profile), profile, None


def _learning_rate(value: Any) -> float | Callable[[float], float]:
    """A number, or rl-zoo's ``"lin_<x>"`` (x decayed linearly to 0 over training)."""
    if isinstance(value, str) and value.startswith("lin_"):
        return LinearSchedule(float(value[4:]), 0.0, 1.0)
    return float(value)


def make_algo(name: str, env: gym.Env | Any, seed: int | None, hyperparams: dict[str, Any]) -> BaseAlgorithm:
    """Build an untrained model.

    :param name: ``bsac``, ``btd3``, ``sac`` or ``td3`` (a key of :data:`ALGOS`).
    :param env: a gymnasium env or SB3 VecEnv; bsac/btd3 need action space Box(-1, 1).
    :param seed: seed for SB3's random generators (python, numpy, torch, action space).
    :param hyperparams: JSON-simple constructor arguments (see :data:`DEFAULT_HYPERPARAMS`):
        ``policy_kwargs`` (e.g. ``{"net_arch": [400, 300]}``), ``learning_rate`` (number or
        ``"lin_<x>"``), ``train_freq`` (int or ``[n, "step"|"episode"]``), ``exploration_std``
        (td3: SB3 Gaussian action noise of that std, then clipping; btd3: truncated normal), and
        the keys in :data:`BUDGET_KEYS`, which are ignored here.
    :raises SdabError: unknown algorithm, unknown or non-JSON hyperparameters, wrong action space.
    """
    if name not in ALGOS:
        raise SdabError(f"unknown algorithm {name!r}; choose from {sorted(ALGOS)}")
    cls = ALGOS[name]
    try:
        json.dumps(hyperparams)
    except (TypeError, ValueError) as err:
        raise SdabError(f"hyperparameters for {name} must be JSON-simple: {err}") from None
    hp = {k: copy.deepcopy(v) for k, v in hyperparams.items() if k not in BUDGET_KEYS}
    check_hyperparams(name, hp)  # ranges, before SB3 allocates a buffer or a network
    check_buffer(name, hp.get("buffer_size", SB3_DEFAULT_BUFFER), env.observation_space, _action_space(env))
    exploration_std = hp.pop("exploration_std", None)
    if exploration_std is not None:
        if name == "btd3":
            hp["exploration_std"] = exploration_std
        elif name == "td3":
            act_dim = int(np.prod(_action_space(env).shape))
            hp["action_noise"] = NormalActionNoise(np.zeros(act_dim), float(exploration_std) * np.ones(act_dim))
        else:
            raise SdabError(f"exploration_std applies to td3/btd3, not {name}")
    if "learning_rate" in hp:
        hp["learning_rate"] = _learning_rate(hp["learning_rate"])
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    accepted = _constructor_keys(cls)
    unknown = sorted(set(hp) - accepted)
    if unknown:
        raise SdabError(f"unknown hyperparameters for {name}: {', '.join(unknown)}")
    try:
        return cls("MlpPolicy", env, seed=seed, **hp)
    except (ValueError, AssertionError, TypeError, MemoryError) as err:  # the user's input, one line
        # TypeError: a policy_kwargs entry a constructor does not take (features_extractor_kwargs,
        # optimizer_kwargs); MemoryError: an allocation the range checks did not foresee
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise SdabError(f"Stable-Baselines3 refused the hyperparameters for {name}: {text}") from None


def _constructor_keys(cls: type) -> set[str]:
    keys: set[str] = set()
    for klass in cls.__mro__:  # BSAC/BTD3 forward **kwargs to SAC/TD3, which fill in the rest
        if klass is OffPolicyAlgorithm:
            break
        params = inspect.signature(klass.__init__).parameters
        keys |= {p for p, v in params.items() if v.kind in (v.KEYWORD_ONLY, v.POSITIONAL_OR_KEYWORD)}
    return keys - {"self", "policy", "env", "seed", "_init_setup_model"}


def _action_space(env: Any) -> spaces.Space:
    return env.action_space


def algo_name(model: BaseAlgorithm) -> str:
    """The registry name of a model's class (``bsac``, ``btd3``, ``sac``, ``td3``)."""
    for name, cls in ALGOS.items():
        if type(model) is cls:
            return name
    raise SdabError(f"{type(model).__name__} is not one of sdab's algorithms {sorted(ALGOS)}")


def policy_metadata(model: BaseAlgorithm) -> dict[str, Any]:
    """A JSON description from which :func:`rebuild_policy` recreates the policy (without weights).

    Keys: ``algo``, ``policy_class`` (import path, also the whitelist key), ``policy_kwargs``
    (JSON-simple, including ``net_arch``), ``activation`` (always ReLU: SB3's default, not
    configurable here), ``observation_space`` and ``action_space`` (shape, low, high), and
    ``deterministic_action`` (how the deterministic action is computed from the weights).
    """
    name = algo_name(model)
    policy_cls = type(model.policy)
    kwargs = copy.deepcopy(model.policy_kwargs or {})
    json.dumps(kwargs)  # must stay JSON-simple; raises otherwise
    actions = {
        "bsac": "tanh(actor.mu(actor.latent_pi(obs)))  (mode of TruncatedNormal on [-1, 1])",
        "sac": "tanh(actor.mu(actor.latent_pi(obs))) rescaled affinely to the action space",
        "btd3": "actor.mu(obs)  (MLP ending in tanh), in [-1, 1]",
        "td3": "actor.mu(obs)  (MLP ending in tanh) rescaled affinely to the action space",
    }
    return {
        "algo": name,
        "policy_class": f"{policy_cls.__module__}.{policy_cls.__qualname__}",
        "policy_kwargs": kwargs,
        "activation": "ReLU",
        "observation_space": _box_json(model.observation_space),
        "action_space": _box_json(model.action_space),
        "deterministic_action": actions[name],
    }


def _box_json(space: spaces.Space) -> dict[str, Any]:
    if not isinstance(space, spaces.Box):
        raise SdabError(f"only Box spaces are supported, got {space}")
    return {
        "shape": list(space.shape),
        "dtype": str(space.dtype),
        "low": space.low.tolist(),
        "high": space.high.tolist(),
    }


def rebuild_policy(metadata: dict[str, Any]) -> torch.nn.Module:
    """Recreate an untrained policy from :func:`policy_metadata`'s description.

    Only the four known policy classes are accepted (no import of arbitrary paths); load weights
    afterwards with ``policy.load_state_dict(torch.load(path, weights_only=True))``.

    :raises SdabError: unknown policy class or malformed metadata.
    """
    try:
        policy_cls = _POLICY_CLASSES[metadata["policy_class"]]
        obs_space = _box_from_json(metadata["observation_space"])
        act_space = _box_from_json(metadata["action_space"])
        kwargs = dict(metadata.get("policy_kwargs") or {})
    except (KeyError, TypeError, ValueError) as err:
        raise SdabError(f"malformed or unsupported policy metadata: {err!r}") from None
    return policy_cls(obs_space, act_space, lambda _: 0.0, **kwargs)


def _box_from_json(desc: dict[str, Any]) -> spaces.Box:
    dtype = np.dtype(desc["dtype"])
    low = np.asarray(desc["low"], dtype=dtype).reshape(desc["shape"])
    high = np.asarray(desc["high"], dtype=dtype).reshape(desc["shape"])
    return spaces.Box(low, high, dtype=dtype)


# --------------------------------------------------------------------------------------------
# Benchmark
# --------------------------------------------------------------------------------------------
def _bench_env() -> gym.Env:
    one = np.ones(1, dtype=np.float32)
    return gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -one, one)


def bench_algos(
    steps: int = 2000, net_arch: list[int] | None = None, chunks: int = 4, seed: int = 0, threads: int | None = 1
) -> dict[str, Any]:
    """Training steps/s of bsac vs sac and btd3 vs td3 at equal budgets, measured side by side.

    Each model first fills its buffer untimed (``learning_starts`` = 256 random steps), then
    ``steps`` training steps (one env step + one gradient step each) are timed in ``chunks``
    alternating pieces (sac, bsac, sac, bsac, ...), so a load change on a shared machine hits both
    sides of a ratio alike. Same env (Pendulum-v1 rescaled to Box(-1, 1)), nets, batch and seed.

    :param steps: timed training steps per algorithm.
    :param net_arch: hidden layers of actor and critics (default the paper's [400, 300]).
    :param chunks: number of alternating timed pieces per algorithm.
    :param threads: torch intra-op threads during the benchmark (restored afterwards); None keeps
        the current setting. 1 by default: on a small shared machine torch's multi-threaded small
        reductions spin against other processes (we measured torch.min on a 256x2 tensor at ~7 ms
        with 2 threads vs ~2 µs with 1), which would swamp what is being compared.
    :returns: ``{"rows": [{"algo", "steps", "seconds", "steps_per_s"}], "ratios": [{"name",
        "value"}], "settings": {...}}``.
    """
    previous_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        return _bench_pairs(steps, net_arch or [400, 300], chunks, seed)
    finally:
        torch.set_num_threads(previous_threads)


def _bench_pairs(steps: int, net_arch: list[int], chunks: int, seed: int) -> dict[str, Any]:
    warmup = 256
    common = {
        "learning_starts": warmup,
        "batch_size": 256,
        "buffer_size": warmup + steps + 10,
        "policy_kwargs": {"net_arch": net_arch},
        "train_freq": 1,
        "gradient_steps": 1,
    }
    rows, ratios = [], []
    for baseline, bounded in (("sac", "bsac"), ("td3", "btd3")):
        extra = {"exploration_std": 0.1} if baseline == "td3" else {}
        models = {n: make_algo(n, _bench_env(), seed, {**common, **extra}) for n in (baseline, bounded)}
        seconds = {n: 0.0 for n in models}
        for model in models.values():
            model.learn(warmup, reset_num_timesteps=True)
        per_chunk = max(1, steps // chunks)
        for _ in range(chunks):
            for name, model in models.items():
                start = time.perf_counter()
                model.learn(per_chunk, reset_num_timesteps=False)
                seconds[name] += time.perf_counter() - start
        done = per_chunk * chunks
        for name in models:
            rows.append({"algo": name, "steps": done, "seconds": seconds[name], "steps_per_s": done / seconds[name]})
        ratios.append({"name": f"{bounded}/{baseline}", "value": seconds[baseline] / seconds[bounded]})
    settings = {
        "env": "Pendulum-v1 + RescaleAction(-1, 1)",
        "net_arch": net_arch,
        "batch_size": 256,
        "warmup_steps_untimed": warmup,
        "chunks": chunks,
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }
    return {"rows": rows, "ratios": ratios, "settings": settings}
