"""The spec compared with its environment: ``gymnasium.make(env_id, **env_kwargs)``.

A proof is about the spec's declared domain and action box; it says nothing about an environment
whose action box is wider, whose dimensions differ, or which does not exist. So, when the
environment is installed, ``sdab check`` confirms that it can be made, that the observation and
action dimensions match, and that the declared action box *equals* the env's after rounding to the
env's dtype (a mismatch is bad input, exit 2). How the declared observation box relates to the env's
observation space is reported: states outside the verified box are not covered by any proof.
"""

from __future__ import annotations

import contextlib
import warnings
from typing import Any

import numpy as np

from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec

_SKIP_HINT = "pass --no-env (check(..., env=False)) to check the spec without its environment"
_CACHE: dict[tuple[str, str], dict] = {}


def compare_environment(spec: Spec, required: bool | None = True) -> dict:
    """Compare ``spec`` with ``gymnasium.make(spec.env_id, **spec.env_kwargs)``.

    :param spec: the loaded spec.
    :param required: True: the env must exist; None: compare only when the id is registered
        (else the result says it was not compared); False: do not compare.
    :returns: ``{"compared": bool, "env_id", "action_box", "observation_box", "note"}``.
    :raises SdabError: the env cannot be made (when required) or does not match the spec (exit 2).
    """
    if required is False:
        return {"compared": False, "env_id": spec.env_id, "note": "not compared (--no-env)"}
    key = (spec.env_id, repr(sorted(spec.env_kwargs.items())))
    if key not in _CACHE:
        _CACHE[key] = _spaces(spec, required)
    spaces = _CACHE[key]
    if spaces.get("missing"):
        if required:
            raise SdabError(spaces["missing"])
        return {"compared": False, "env_id": spec.env_id, "note": spaces["missing"]}
    return _relate(spec, spaces["observation"], spaces["action"], spaces.get("emitted"))


def _spaces(spec: Spec, required: bool | None) -> dict:
    import gymnasium as gym

    import sdab_verify.envs  # noqa: F401  (registers sdab/Highway-v0)

    if spec.env_id not in gym.envs.registry:
        return {
            "missing": f"spec '{spec.name}': env id {spec.env_id!r} is not registered in gymnasium "
            f"(install the package that provides it, or {_SKIP_HINT})"
        }
    try:
        env = gym.make(spec.env_id, **spec.env_kwargs)
    except Exception as err:  # noqa: BLE001  (a third-party constructor: report in one line)
        return {
            "missing": f"spec '{spec.name}': gymnasium.make({spec.env_id!r}, **{spec.env_kwargs!r}) failed: "
            f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''} ({_SKIP_HINT})"
        }
    try:  # third-party code again (a space property): one line, never a traceback
        spaces = {"observation": env.observation_space, "action": env.action_space, "emitted": _emitted_dtype(env)}
    except Exception as err:  # noqa: BLE001
        return {
            "missing": f"spec '{spec.name}': reading the spaces of gymnasium.make({spec.env_id!r}) failed: "
            f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''} ({_SKIP_HINT})"
        }
    finally:
        # a close() that raises changes nothing read: the env is still compared (were it "missing",
        # check(env=None) would prove in float32 what the env's float16 actions refute)
        with contextlib.suppress(Exception):
            env.close()
    return spaces


def _emitted_dtype(env: Any) -> np.dtype | None:
    """The dtype of the observation the env emits at reset: an env may declare a float32 Box and
    emit float64 arrays (the float32 part of non-empty takes a bare observation for a float32 number
    only when it is one). None when the reset fails (the declared dtype is used)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # gymnasium's checker warns about exactly this mismatch
            obs, _ = env.reset(seed=0)
        dtype = np.asarray(obs).dtype
        return dtype if np.issubdtype(dtype, np.number) else None
    except Exception:  # noqa: BLE001  (a third-party reset: the declared space is what is compared)
        return None


def _relate(spec: Spec, obs_space: Any, act_space: Any, emitted: np.dtype | None = None) -> dict:
    import gymnasium as gym

    where = f"spec '{spec.name}' vs env {spec.env_id!r}"
    if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
        raise SdabError(f"{where}: the env's action space {act_space} is not a 1-D Box ({_SKIP_HINT})")
    if act_space.shape[0] != spec.act_dim:
        raise SdabError(f"{where}: action dim {spec.act_dim} != the env's {act_space.shape[0]} ({_SKIP_HINT})")
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise SdabError(f"{where}: the env's observation space {obs_space} is not a 1-D Box ({_SKIP_HINT})")
    if obs_space.shape[0] != spec.obs_dim:
        raise SdabError(f"{where}: observation dim {spec.obs_dim} != the env's {obs_space.shape[0]} ({_SKIP_HINT})")
    dtype = act_space.dtype
    low, high = np.asarray(act_space.low, np.float64), np.asarray(act_space.high, np.float64)
    declared_low = spec.act_low.astype(dtype).astype(np.float64)
    declared_high = spec.act_high.astype(dtype).astype(np.float64)
    if not (np.array_equal(declared_low, low) and np.array_equal(declared_high, high)):
        raise SdabError(
            f"{where}: declared action box [{spec.act_low.tolist()}, {spec.act_high.tolist()}] != the "
            f"env's [{low.tolist()}, {high.tolist()}] ({dtype}); the proofs are about the declared box "
            f"({_SKIP_HINT})"
        )
    return {
        "compared": True,
        "env_id": spec.env_id,
        "action_box": "equal",
        "action_dtype": np.dtype(dtype).name,
        "observation_dtype": np.result_type(obs_space.dtype, emitted or obs_space.dtype).name,
        "observation_box": _observation_relation(spec, obs_space),
        "note": "",
    }


def _observation_relation(spec: Spec, space: Any) -> str:
    """How the declared box relates to the env's, compared exactly: a declared end within half an
    ulp of the env's (7.9999999 for float32 8.0) rounds to it, yet the env emits 8.0, a state the
    proofs do not cover -- so the declared values are not rounded here."""
    env_low = np.asarray(space.low, np.float64)
    env_high = np.asarray(space.high, np.float64)
    low, high = spec.obs_low, spec.obs_high
    if np.array_equal(low, env_low) and np.array_equal(high, env_high):
        return "equal"
    narrower = [
        f"{n} [{lo!r}, {hi!r}] vs env [{el!r}, {eh!r}]"
        for n, lo, hi, el, eh in zip(spec.obs_names, low, high, env_low, env_high)
        if lo > el or hi < eh
    ]
    if not narrower:
        return "declared box contains the env's observation space"
    return (
        "declared box is narrower than the env's observation space in "
        + "; ".join(narrower)
        + ": states outside the declared box are not covered by the proofs"
    )
