"""Environments of sdab-verify, registered with gymnasium on import.

``import sdab_verify.envs`` registers ``sdab/Highway-v0`` (entry point
:class:`sdab_verify.envs.highway.SdabHighwayEnv`) and ``sdab/Bounded-v0`` (any spec's environment
with the monitor and the enforcement wrapper inside, :mod:`sdab_verify.envs.bounded`); without importing anything first,
``gym.make("sdab_verify.envs:sdab/Highway-v0")`` does the same through gymnasium's
``module:env-id`` form. Registration is idempotent and imports neither highway-env nor the
environment module (that happens on ``gym.make``).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

HIGHWAY_ID = "sdab/Highway-v0"
#: any spec's environment, bounded: ``gym.make(BOUNDED_ID, env_id=..., spec=..., rescale="lin")``
#: (:class:`sdab_verify.envs.bounded.BoundedEnv`; rl-zoo3's ``env_wrapper`` is
#: :func:`sdab_verify.envs.bounded.bounded_wrapper`)
BOUNDED_ID = "sdab/Bounded-v0"


def register_envs() -> None:
    """Register sdab-verify's environments with gymnasium (safe to call repeatedly)."""
    if HIGHWAY_ID not in registry:
        # No max_episode_steps: the environment truncates itself at config["duration"] seconds,
        # which stays right when policy_frequency or duration is reconfigured.
        register(id=HIGHWAY_ID, entry_point="sdab_verify.envs.highway:SdabHighwayEnv")
    if BOUNDED_ID not in registry:
        # no max_episode_steps: the inner environment keeps its own TimeLimit
        register(id=BOUNDED_ID, entry_point="sdab_verify.envs.bounded:BoundedEnv")


register_envs()
