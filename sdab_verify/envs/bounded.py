"""Bounded training from the tools people already use: rl-zoo3's ``env_wrapper`` and ``sdab/Bounded-v0``.

Both put the same stack around the environment as ``sdab train`` does (:func:`sdab_verify.wrappers.make_env`):
the independent :class:`~sdab_verify.wrappers.BoundsMonitor` directly around the raw env, the
enforcement wrapper outside it (normalized actions Box(-1, 1) in, bounded actions out).

* rl-zoo3, in a hyperparameter file::

      Pendulum-v1:
        env_wrapper:
          - sdab_verify.envs.bounded.bounded_wrapper: {spec: pendulum-stabilize, rescale: lin}

  and ``python -m sdab_verify.zoo train --algo bsac --env Pendulum-v1 -conf FILE.yml`` (rl-zoo3's
  own ``train`` with bsac/btd3 registered; ``--algo sac`` etc. work with plain ``python -m rl_zoo3.train``).
* Plain gymnasium / SB3::

      import sdab_verify.envs
      env = gymnasium.make("sdab/Bounded-v0", env_id="Pendulum-v1", spec="pendulum-stabilize", rescale="lin")

  ``env.unwrapped.monitor_stats()`` returns the monitor's counts (SB3: ``vec_env.env_method("monitor_stats")``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium as gym

from sdab_verify.errors import SdabError
from sdab_verify.vocab import RESCALERS

if TYPE_CHECKING:
    from sdab_verify.spec import Spec
    from sdab_verify.wrappers import MonitorStats

_RESCALES = (*RESCALERS, "none")


def _spec(spec: Spec | str) -> Spec:
    from sdab_verify.spec import load

    return load(spec)


def _check_rescale(rescale: str) -> str | None:
    if not isinstance(rescale, str) or rescale not in _RESCALES:
        raise SdabError(f"unknown rescale {rescale!r}; choose from {', '.join(_RESCALES)}")
    return None if rescale == "none" else rescale


def _check_options(anchor_fallback: Any, monitor: Any) -> None:
    """Checked here, not at the first infeasible anchor mid-training (``True`` is not ``"clip"``)."""
    if anchor_fallback is not None and anchor_fallback != "clip":
        raise SdabError(f"anchor_fallback must be None or 'clip', got {anchor_fallback!r}")
    if not isinstance(monitor, bool):  # "no" is truthy: it would have meant yes
        raise SdabError(f"monitor must be true or false, got {monitor!r}")


def bounded_wrapper(
    env: gym.Env, spec: Spec | str, rescale: str = "lin", anchor_fallback: str | None = None, monitor: bool = True
) -> gym.Env:
    """rl-zoo3 ``env_wrapper``: monitor + enforcement around an env rl-zoo3 made.

    :param env: the environment (rl-zoo3 passes ``gym.make(env_id)`` wrapped in SB3's ``Monitor``,
        which executes actions unchanged).
    :param spec: bound spec name or path (``path/to/spec.py[:NAME]``), or a loaded spec.
    :param rescale: ``lin``, ``pwl``, ``hyp``, ``clip``, or ``none`` (monitor only: an unconstrained agent).
    :param anchor_fallback: ``None`` or ``"clip"`` (pwl/hyp where the spec's anchor is infeasible).
    :param monitor: count the executed actions' violations (:class:`~sdab_verify.wrappers.BoundsMonitor`).

    >>> import gymnasium
    >>> env = bounded_wrapper(gymnasium.make("Pendulum-v1"), "pendulum-stabilize", rescale="lin")
    >>> env.action_space
    Box(-1.0, 1.0, (1,), float32)
    """
    from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor

    spec_obj, method = _spec(spec), _check_rescale(rescale)
    _check_options(anchor_fallback, monitor)
    env_id = getattr(env.unwrapped.spec, "id", None)
    if env_id is not None and env_id != spec_obj.env_id:
        raise SdabError(f"spec {spec_obj.name!r} is for {spec_obj.env_id}, not {env_id}")
    _require_no_action_wrapper(env)
    if monitor:
        env = BoundsMonitor(env, spec_obj)
    if method is not None:
        try:
            env = BoundedActionWrapper(env, spec_obj, method, anchor_fallback=anchor_fallback)
        except ValueError as err:
            raise SdabError(str(err)) from None
    return env


def _require_no_action_wrapper(env: gym.Env) -> None:
    """The monitor must see the actions the raw env executes: no gymnasium action wrapper under it."""
    layer = env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, gym.ActionWrapper):
            raise SdabError(
                f"bounded_wrapper needs the raw environment (rl-zoo3's gym.make + Monitor), but "
                f"{type(layer).__name__} changes actions under it: the monitor would not check the executed ones"
            )
        layer = layer.env


class BoundedEnv(gym.Env):
    """``sdab/Bounded-v0``: the spec's environment with the monitor and the enforcement wrapper inside.

    An env of its own (not a wrapper), so ``gymnasium.make`` leaves the inner environment's spec alone.

    :param spec: bound spec name or path, or a loaded spec.
    :param env_id: the gymnasium id (default: the spec's; another id is refused).
    :param rescale: ``lin`` (default), ``pwl``, ``hyp``, ``clip``, or ``none`` (monitor only).
    :param anchor_fallback: ``None`` or ``"clip"``.
    :param monitor: count violations of the executed actions.
    :param render_mode: passed to the inner ``gymnasium.make``.
    :param env_kwargs: keyword arguments of the inner ``gymnasium.make`` (over the spec's own).
    """

    metadata = {"render_modes": ["human", "rgb_array"]}

    def __init__(
        self,
        spec: Spec | str | None = None,
        env_id: str | None = None,
        rescale: str = "lin",
        anchor_fallback: str | None = None,
        monitor: bool = True,
        render_mode: str | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> None:
        from sdab_verify.wrappers import make_env

        if spec is None:
            raise SdabError("sdab/Bounded-v0 needs spec=NAME or spec='path/to/spec.py:NAME'")
        spec_obj, method = _spec(spec), _check_rescale(rescale)
        _check_options(anchor_fallback, monitor)
        if env_kwargs is not None and not isinstance(env_kwargs, dict):
            raise SdabError(f"env_kwargs must be a dict of gymnasium.make keyword arguments, got {env_kwargs!r}")
        env_kwargs = dict(env_kwargs or {})
        if not all(isinstance(key, str) for key in env_kwargs):  # Python's own TypeError otherwise
            raise SdabError(f"env_kwargs keys must be keyword names (strings), got {sorted(map(repr, env_kwargs))}")
        if "render_mode" in env_kwargs:  # one render mode: this parameter, or the keyword
            mode = env_kwargs.pop("render_mode")
            if render_mode is not None and mode != render_mode:
                raise SdabError(f"two render modes: render_mode={render_mode!r} and env_kwargs' {mode!r}")
            render_mode = mode
        if env_id is not None and env_id != spec_obj.env_id:
            raise SdabError(f"spec {spec_obj.name!r} is for {spec_obj.env_id}, not {env_id}")
        try:
            self.inner = make_env(
                spec_obj,
                method,
                monitor=monitor,
                anchor_fallback=anchor_fallback,
                render_mode=render_mode,
                **env_kwargs,
            )
        except ValueError as err:
            raise SdabError(str(err)) from None
        self.bound_spec, self.render_mode = spec_obj, render_mode
        self.action_space, self.observation_space = self.inner.action_space, self.inner.observation_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        return self.inner.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        return self.inner.step(action)

    def render(self) -> Any:
        return self.inner.render()

    def close(self) -> None:
        self.inner.close()

    def monitor_stats(self) -> MonitorStats | None:
        """The monitor's counts (None when built with ``monitor=False``)."""
        from sdab_verify.wrappers import find_monitor

        found = find_monitor(self.inner)
        return found.stats if found is not None else None
