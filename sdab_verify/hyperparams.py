"""Range checks of training hyperparameters, before Stable-Baselines3 builds (and allocates) anything.

Values come from ``--set``, rl-zoo YAML files and campaign configs: user input. SB3 answers a bad
value with a traceback (``batch_size=-1``: numpy's "negative dimensions"; ``train_freq=0``: an
assert deep inside ``learn``) or with the allocation itself (``net_arch=[100000, 100000]``: 40 GB of
weights). Here each known key gets its range and a one-line error; unknown keys are left to
:func:`sdab_verify.algos.make_algo`, which refuses them.

>>> check_hyperparams("sac", {"batch_size": 256, "policy_kwargs": {"net_arch": [400, 300]}})
>>> check_hyperparams("sac", {"batch_size": 0})
Traceback (most recent call last):
...
sdab_verify.errors.SdabError: hyperparameter batch_size for sac: must be an integer from 1 to 1,000,000, got 0
"""

from __future__ import annotations

import math
import re
from typing import Any

from sdab_verify.errors import SdabError

#: the largest network built from user hyperparameters (weights of consecutive hidden layers), as
#: :mod:`sdab_verify.loading` caps the agents it reads
MAX_WEIGHTS = 25_000_000
MAX_WIDTH = 65_536
#: the standard deviations :class:`~sdab_verify.distributions.TruncatedNormal` is tested for
MIN_STD, MAX_STD = 1e-6, 1e3
MAX_CRITICS = 100
#: SB3 draws batch_size indices per update: 1e10 would be 80 GB
MAX_BATCH = 1_000_000
#: the largest replay buffer built from user hyperparameters (SB3 allocates it whole, up front:
#: buffer_size=1e12 on Pendulum was numpy's MemoryError for 10.9 TiB); the paper's largest
#: (LunarLander, 1e6 transitions) takes 80 MB
MAX_BUFFER_BYTES = 16 * 2**30
SB3_DEFAULT_BUFFER = 1_000_000


def replay_buffer_bytes(buffer_size: int, obs_space: Any, action_space: Any) -> int:
    """What SB3's ``ReplayBuffer`` allocates: observations and next observations, actions,
    rewards, dones and timeouts (float32), for ``buffer_size`` transitions.

    >>> import gymnasium as gym
    >>> replay_buffer_bytes(10**6, gym.spaces.Box(-1, 1, (8,)), gym.spaces.Box(-1, 1, (2,)))
    84000000
    """
    import numpy as np

    obs = int(np.prod(obs_space.shape)) * np.dtype(obs_space.dtype).itemsize
    act = int(np.prod(action_space.shape)) * np.dtype(action_space.dtype).itemsize
    return int(buffer_size) * (2 * obs + act + 3 * 4)


def check_buffer(algo: str, buffer_size: Any, obs_space: Any, action_space: Any) -> None:
    """Raise :class:`SdabError` where the replay buffer would exceed :data:`MAX_BUFFER_BYTES`.

    :param algo: the algorithm's name, for the message.
    :param buffer_size: the hyperparameter (already range-checked as an integer >= 1).
    :param obs_space: the environment's observation space (a Box).
    :param action_space: its action space (a Box).
    """
    if getattr(obs_space, "shape", None) is None or getattr(action_space, "shape", None) is None:
        return  # a Dict or other space without one shape: Stable-Baselines3's MlpPolicy refuses it itself
    size = replay_buffer_bytes(buffer_size, obs_space, action_space)
    if size > MAX_BUFFER_BYTES:
        raise SdabError(
            f"hyperparameter buffer_size for {algo}: {buffer_size:,} transitions take {size / 2**30:,.1f} GiB, "
            f"more than {MAX_BUFFER_BYTES / 2**30:g} GiB; use a smaller buffer"
        )


def check_hyperparams(algo: str, hp: dict[str, Any]) -> None:
    """Raise :class:`SdabError` (one line naming the key) for a value outside its range.

    :param algo: the algorithm's name, for the message.
    :param hp: constructor arguments as given (before SB3 sees them).
    """
    for key, check in _CHECKS.items():
        if key in hp and (problem := check(hp[key])) is not None:
            raise SdabError(f"hyperparameter {key} for {algo}: {problem}, got {hp[key]!r}")
    kwargs = hp.get("policy_kwargs")
    if kwargs is not None and not isinstance(kwargs, dict):
        raise SdabError(f"hyperparameter policy_kwargs for {algo}: must be a dict, got {kwargs!r}")
    if isinstance(kwargs, dict) and "net_arch" in kwargs and (problem := _net_arch(kwargs["net_arch"])):
        raise SdabError(f"hyperparameter policy_kwargs.net_arch for {algo}: {problem}")
    if isinstance(kwargs, dict) and "n_critics" in kwargs and (problem := _n_critics(kwargs)):
        raise SdabError(f"hyperparameter policy_kwargs.n_critics for {algo}: {problem}, got {kwargs['n_critics']!r}")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _int_at_least(low: int) -> Any:
    return lambda v: None if _integer(v) and v >= low else f"must be an integer >= {low}"


def _in_range(low: float, high: float, open_low: bool = False) -> Any:
    def check(v: Any) -> str | None:
        inside = _number(v) and (low < v if open_low else low <= v) and v <= high
        return None if inside else f"must be a number in {'(' if open_low else '['}{low}, {high}]"

    return check


def _learning_rate(value: Any) -> str | None:
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            value = float(value[4:])
        except ValueError:
            return "must be a positive number or 'lin_<positive number>'"
    return None if _number(value) and value > 0 else "must be a positive number or 'lin_<positive number>'"


def _train_freq(value: Any) -> str | None:
    if _integer(value) and value >= 1:
        return None
    if isinstance(value, (list, tuple)) and len(value) == 2 and _integer(value[0]) and value[0] >= 1:
        return None if value[1] in ("step", "episode") else "the unit must be 'step' or 'episode'"
    return "must be an integer >= 1 or [n >= 1, 'step' | 'episode']"


def _gradient_steps(value: Any) -> str | None:
    return None if _integer(value) and (value >= 1 or value == -1) else "must be an integer >= 1, or -1"


def _truncated_normal_std(value: Any) -> str | None:
    """A std of btd3's truncated normal: the range it is accurate in. Below, float32 rounds it to 0
    (torch refuses, mid-training); far above, every sample came out as the mean itself."""
    inside = _number(value) and MIN_STD <= value <= MAX_STD
    return None if inside else f"must be a number in [{MIN_STD:g}, {MAX_STD:g}] (0 for target_policy_noise: off)"


def _ent_coef(value: Any) -> str | None:
    if value == "auto" or (isinstance(value, str) and value.startswith("auto_")):
        return None
    return None if _number(value) and value >= 0 else "must be 'auto', 'auto_<init>' or a number >= 0"


def _n_critics(kwargs: dict) -> str | None:
    """1 to MAX_CRITICS critics, and all of them together within MAX_WEIGHTS (100,000 critics of
    [8] were 23 GB before the first step)."""
    n = kwargs["n_critics"]
    if not (_integer(n) and 1 <= n <= MAX_CRITICS):
        return f"must be an integer from 1 to {MAX_CRITICS}"
    arch = kwargs.get("net_arch", [256, 256])
    layers = arch.get("qf", []) if isinstance(arch, dict) else arch
    weights = sum(a * b for a, b in zip(layers, layers[1:])) if isinstance(layers, list) else 0
    if n * weights > MAX_WEIGHTS:
        return f"{n} critics of {layers} have {n * weights:,} hidden weights, more than {MAX_WEIGHTS:,}"
    return None


def _device(value: Any) -> str | None:
    if isinstance(value, str) and (value in ("auto", "cpu", "cuda", "mps") or re.fullmatch(r"cuda:\d{1,3}", value)):
        return None
    return "must be 'auto', 'cpu', 'cuda', 'cuda:N' or 'mps'"


def _tensorboard_log(value: Any) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        return "must be a folder path"
    import importlib.util

    # SB3 raises ImportError at the start of learn(), after the model was built
    return (
        None if importlib.util.find_spec("tensorboard") else "needs the tensorboard package (pip install tensorboard)"
    )


def _net_arch(value: Any) -> str | None:
    layers = list(value.values()) if isinstance(value, dict) else [value]
    for widths in layers:
        if not isinstance(widths, list) or not all(_integer(w) and 1 <= w <= MAX_WIDTH for w in widths):
            return f"must be a list of layer widths (integers 1 to {MAX_WIDTH}), or a dict of such lists"
        weights = sum(a * b for a, b in zip(widths, widths[1:]))
        if weights > MAX_WEIGHTS:
            return f"{widths} has {weights:,} hidden weights, more than {MAX_WEIGHTS:,}"
    return None


_CHECKS = {
    "learning_rate": _learning_rate,
    "batch_size": lambda v: (
        None if _integer(v) and 1 <= v <= MAX_BATCH else f"must be an integer from 1 to {MAX_BATCH:,}"
    ),
    "device": _device,
    "tensorboard_log": _tensorboard_log,
    "buffer_size": _int_at_least(1),
    "learning_starts": _int_at_least(0),
    "gamma": _in_range(0.0, 1.0),
    "tau": _in_range(0.0, 1.0, open_low=True),
    "train_freq": _train_freq,
    "gradient_steps": _gradient_steps,
    "ent_coef": _ent_coef,
    "target_entropy": lambda v: None if v == "auto" or _number(v) else "must be 'auto' or a number",
    "policy_delay": _int_at_least(1),
    "target_policy_noise": lambda v: None if v == 0 else _truncated_normal_std(v),
    "target_noise_clip": _in_range(0.0, math.inf),
    "exploration_std": _truncated_normal_std,
    "exploration_std_final": lambda v: None if v is None else _truncated_normal_std(v),
}
