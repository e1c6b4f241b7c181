"""sb3-contrib's ARS policies (``ARSPolicy`` = ``MlpPolicy``, ``ARSLinearPolicy`` = ``LinearPolicy``)
rebuilt on SB3's ``BasePolicy`` and ``create_mlp``, without importing sb3-contrib.

The network is one ``action_net = nn.Sequential(create_mlp(...))`` on a ``FlattenExtractor``; for a
Box it ends in ``Tanh`` when ``squash_output`` (then ``predict`` rescales it to the box, else it
clips), for a Discrete space it outputs logits and the action is their argmax -- exactly
sb3-contrib's ``ARSPolicy.forward`` (checked bitwise against sb3-contrib in
tests/test_loading_real_world.py).
"""

from __future__ import annotations

import functools
from typing import Any

from sdab_verify.errors import AgentFileError

#: constructor keywords of each class and their defaults (sb3-contrib 2.x).
ARS_DEFAULTS = {
    "ARSPolicy": {"net_arch": None, "activation_fn": None, "with_bias": True, "squash_output": True},
    "ARSLinearPolicy": {"with_bias": False, "squash_output": False},
}


def ars_kwargs(name: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """The full constructor keywords of ``name`` (``ARSPolicy``/``ARSLinearPolicy``) from the file's.

    :raises AgentFileError: a keyword the class does not take.
    """
    unknown = set(kwargs) - set(ARS_DEFAULTS[name])
    if unknown:
        raise AgentFileError(f"ARS policy_kwargs {sorted(unknown)[:5]} are not supported by {name}")
    full = {**ARS_DEFAULTS[name], **kwargs}
    if name == "ARSLinearPolicy":
        full.update(net_arch=[], activation_fn=None)
    if full["net_arch"] is None:
        full["net_arch"] = [64, 64]
    return full


def ars_parameter_count(features: int, outputs: int, kwargs: dict[str, Any]) -> int:
    """Parameters of ``create_mlp(features, outputs, net_arch, with_bias=...)``."""
    total, last, bias = 0, features, 1 if kwargs["with_bias"] else 0
    for width in [*kwargs["net_arch"], outputs]:
        total, last = total + (last + bias) * width, width
    return total


@functools.cache
def ars_policy_class() -> type:
    """The rebuilt policy class (built on first use: SB3 and torch are imported lazily)."""
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.policies import BasePolicy
    from stable_baselines3.common.preprocessing import get_action_dim
    from stable_baselines3.common.torch_layers import create_mlp

    class ARSPolicy(BasePolicy):
        """sb3-contrib's ``ARSPolicy`` (its ``ARSLinearPolicy`` is this with ``net_arch=[]``)."""

        def __init__(
            self,
            observation_space: Any,
            action_space: Any,
            net_arch: list[int],
            activation_fn: Any = None,
            with_bias: bool = True,
            squash_output: bool = True,
        ) -> None:
            box = isinstance(action_space, spaces.Box)
            super().__init__(observation_space, action_space, squash_output=box and squash_output)
            self.net_arch = net_arch
            self.features_extractor = self.make_features_extractor()
            self.features_dim = self.features_extractor.features_dim
            activation = activation_fn or torch.nn.ReLU
            if box:
                outputs, squash = get_action_dim(action_space), squash_output
            elif isinstance(action_space, spaces.Discrete):
                outputs, squash = int(action_space.n), False
            else:
                raise AgentFileError(f"ARS: action space {type(action_space).__name__} is not supported")
            layers = create_mlp(
                self.features_dim, outputs, net_arch, activation, with_bias=with_bias, squash_output=squash
            )
            self.action_net = torch.nn.Sequential(*layers)

        def forward(self, obs: Any) -> Any:
            features = self.extract_features(obs, self.features_extractor)
            if isinstance(self.action_space, spaces.Box):
                return self.action_net(features)
            return torch.argmax(self.action_net(features), dim=1)

        def _predict(self, observation: Any, deterministic: bool = True) -> Any:
            return self(observation)

    return ARSPolicy
