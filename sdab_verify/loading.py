"""Load Stable-Baselines3 agent files without running any code they contain.

An agent file is untrusted input. SB3's ``load`` cloudpickles the zip's ``data`` entries back into
objects, and unpickling runs code. Here nothing is ever unpickled:

* ``data`` is read as plain JSON. The ``":serialized:"`` cloudpickle blobs are never decoded into
  objects; only the *readable* fields SB3 stores beside them are used (the spaces' ``low`` /
  ``high`` / ``shape`` / ``dtype``, the policy's ``policy_kwargs``). The one blob we look into is
  ``policy_class``, and only *statically* (``pickletools.genops`` parses opcodes, it executes
  nothing): it must be a bare class reference, which is then resolved through an allowlist.
* ``policy.pth`` is read with ``torch.load(weights_only=True)`` (tensors and containers only) and
  loaded into the rebuilt policy with ``strict=True``.
* The spaces come from the environment the caller gives, checked against the readable fields, so
  files saved with the old ``gym`` package (whose pickled spaces reference ``gym.spaces``) load
  without ``gym`` installed. Without an environment the spaces are rebuilt from the readable fields.
* Every member read is capped in its *decompressed* size (zip bombs), and any corrupt, truncated or
  crafted file ends in one :class:`AgentFileError` line (exit code 2).

Normalization statistics (rl-zoo's ``vecnormalize.pkl``, a raw pickle) go through
:class:`RestrictedUnpickler`, which resolves only numpy's array/scalar/dtype reconstruction and
inert stand-ins for SB3's ``VecNormalize`` / ``RunningMeanStd`` state; the statistics come back
as plain numpy arrays (:class:`NormalizationStats`).
"""
from __future__ import annotations

import base64
import binascii
import dataclasses
import hashlib
import importlib
import io
import json
import pickle
import pickletools
import re
import warnings
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.errors import AgentFileError

MiB = 1024 * 1024


@dataclasses.dataclass(frozen=True)
class ZipLimits:
    """Caps on what an agent file may make us read (all sizes decompressed, in bytes).

    :param max_file_bytes: the zip file on disk.
    :param max_members: entries in the zip's central directory.
    :param max_data_bytes: the ``data`` JSON member.
    :param max_weights_bytes: the ``policy.pth`` member.
    :param max_pickle_bytes: a ``vecnormalize.pkl`` file.
    """

    max_file_bytes: int = 1024 * MiB
    max_members: int = 256
    max_data_bytes: int = 16 * MiB
    max_weights_bytes: int = 512 * MiB
    max_pickle_bytes: int = 16 * MiB


DEFAULT_LIMITS = ZipLimits()

#: (module, class name) of policies we rebuild. sdab-verify's own policies (module
#: ``sdab_verify.algos``) are admitted by :func:`_resolve_policy_class` as well.
SB3_POLICY_CLASSES: dict[tuple[str, str], str] = {
    ("stable_baselines3.sac.policies", "SACPolicy"): "SAC",
    ("stable_baselines3.td3.policies", "TD3Policy"): "TD3",  # TD3 and DDPG
    ("stable_baselines3.common.policies", "ActorCriticPolicy"): "PPO/A2C",
    ("stable_baselines3.dqn.policies", "DQNPolicy"): "DQN",
}
SDAB_POLICY_MODULE = "sdab_verify.algos"

#: activation functions a ``policy_kwargs`` string repr may name (torch.nn attribute names).
ACTIVATIONS = frozenset(
    {"ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus", "Mish", "SELU", "Identity"}
)
#: ``policy_kwargs`` keys that only matter for training; dropped when they are not plain JSON.
TRAINING_ONLY_KWARGS = frozenset({"optimizer_class", "optimizer_kwargs"})


# --------------------------------------------------------------------------------------------
# The loaded agent
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass
class NormalizationStats:
    """Observation/return normalization statistics (SB3 ``VecNormalize``), as plain numbers.

    :param obs_mean: running mean of observations, or None when observations were not normalized.
    :param obs_var: running variance of observations.
    :param clip_obs: normalized observations are clipped to [-clip_obs, clip_obs].
    :param epsilon: added to the variance before the square root.
    """

    obs_mean: np.ndarray | None
    obs_var: np.ndarray | None
    obs_count: float
    ret_mean: float | None
    ret_var: float | None
    clip_obs: float
    clip_reward: float
    epsilon: float
    gamma: float
    norm_obs: bool
    norm_reward: bool

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """Normalize ``obs`` exactly as ``VecNormalize.normalize_obs`` does (float32 result)."""
        obs = np.asarray(obs)
        if not self.norm_obs or self.obs_mean is None:
            return obs
        scaled = (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)


@dataclasses.dataclass
class LoadedAgent:
    """A policy rebuilt from an agent file; the SB3 algorithm object is never created.

    :param policy: the rebuilt SB3 policy (a ``torch.nn.Module``), in evaluation mode.
    :param algo: a short algorithm name ("SAC", "TD3", "PPO/A2C", "DQN" or "sdab:<Class>").
    :param policy_class: ``module.ClassName`` of the policy.
    :param data: the zip's ``data`` JSON with every ``":serialized:"`` blob removed.
    :param warnings: what did not match exactly but was accepted (e.g. observation bounds).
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

    def predict(self, obs: Any, deterministic: bool = True, state: Any = None, episode_start: Any = None):
        """Return ``(action, state)`` like SB3's ``model.predict`` (observations normalized first).

        :param obs: one observation or a batch (leading batch dimension).
        :param deterministic: the policy's mode (mean/argmax) rather than a sample.
        """
        if self.normalization is not None:
            obs = self.normalization.normalize_obs(obs)
        return self.policy.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------
def load_agent(
    path: str | Path,
    env: Any = None,
    *,
    observation_space: Any = None,
    action_space: Any = None,
    vecnormalize: str | Path | None = None,
    limits: ZipLimits = DEFAULT_LIMITS,
) -> LoadedAgent:
    """Load an SB3 (or sdab-verify) agent zip without unpickling anything.

    :param path: the agent ``.zip``.
    :param env: the environment to run it in (gymnasium ``Env`` or SB3 ``VecEnv``); its spaces are
        used and checked against the file's readable metadata. Without it (and without explicit
        spaces) the spaces are rebuilt from the readable metadata.
    :param observation_space: overrides ``env.observation_space``.
    :param action_space: overrides ``env.action_space``.
    :param vecnormalize: an rl-zoo ``vecnormalize.pkl`` to read with :func:`load_vecnormalize`.
    :param limits: size caps (zip bombs).
    :raises AgentFileError: corrupt, truncated, oversized, unsupported or refused file.
    """
    path = Path(path)
    members, sha256 = _read_agent(path, limits)
    data = _parse_data_json(members["data"])
    obs_space = observation_space if observation_space is not None else getattr(env, "observation_space", None)
    act_space = action_space if action_space is not None else getattr(env, "action_space", None)
    notes: list[str] = []
    obs_space = _checked_space("observation_space", data.get("observation_space"), obs_space, notes, strict=False)
    act_space = _checked_space("action_space", data.get("action_space"), act_space, notes, strict=True)
    policy_cls, algo = _resolve_policy_class(data.get("policy_class"))
    kwargs = _policy_kwargs(data, policy_cls, notes)
    state_dict = _load_weights(members["policy.pth"], limits)
    policy = _build_policy(policy_cls, obs_space, act_space, kwargs, state_dict)
    agent = LoadedAgent(
        policy=policy,
        algo=algo,
        policy_class=f"{policy_cls.__module__}.{policy_cls.__qualname__}",
        observation_space=obs_space,
        action_space=act_space,
        data=_readable(data),
        sb3_version=members.get("_stable_baselines3_version", b"").decode("utf-8", "replace").strip() or None,
        source=path,
        sha256=sha256,
        warnings=notes,
    )
    if vecnormalize is not None:
        agent.normalization = load_vecnormalize(vecnormalize, obs_shape=_shape_of(obs_space), limits=limits)
    return agent


def read_agent_metadata(path: str | Path, limits: ZipLimits = DEFAULT_LIMITS) -> tuple[dict[str, Any], str]:
    """The zip's readable metadata (blobs removed) and its policy class ``module.Name``; no weights.

    For deciding how to run an agent before building its environment (e.g. whether it acts in
    the normalized action space of the enforcement wrapper). Nothing is unpickled or imported.

    :raises AgentFileError: as :func:`load_agent`.
    """
    members, _ = _read_agent(Path(path), limits)
    data = _parse_data_json(members["data"])
    entry = data.get("policy_class")
    if not isinstance(entry, dict) or not isinstance(entry.get(":serialized:"), str):
        raise AgentFileError("agent metadata has no policy_class")
    module, name = pickled_global(_b64decode(entry[":serialized:"], "policy_class"))
    return _readable(data), f"{module}.{name}"


def read_agent_zip(path: str | Path, limits: ZipLimits = DEFAULT_LIMITS) -> dict[str, bytes]:
    """Read the members we need from an agent zip, each capped in decompressed size.

    :returns: ``{"data": ..., "policy.pth": ..., ["_stable_baselines3_version": ...]}``.
    :raises AgentFileError: not a zip, truncated, corrupt, oversized, encrypted, missing member.
    """
    return _read_agent(Path(path), limits)[0]


def _read_agent(path: Path, limits: ZipLimits) -> tuple[dict[str, bytes], str]:
    """The members and the sha256 of the very bytes they were read from (the file is read once)."""
    if not path.is_file():
        raise AgentFileError(f"agent file not found: {path}")
    if path.stat().st_size > limits.max_file_bytes:
        raise AgentFileError(f"{path}: {path.stat().st_size} bytes exceeds the {limits.max_file_bytes}-byte limit")
    raw = path.read_bytes()
    caps = {"data": limits.max_data_bytes, "policy.pth": limits.max_weights_bytes, "_stable_baselines3_version": 256}
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            infos = archive.infolist()
            if len(infos) > limits.max_members:
                raise AgentFileError(f"{path}: {len(infos)} zip entries exceeds the limit of {limits.max_members}")
            names = [info.filename for info in infos]
            out: dict[str, bytes] = {}
            for name, cap in caps.items():
                if names.count(name) > 1:
                    raise AgentFileError(f"{path}: zip holds {name!r} twice (ambiguous; refusing)")
                if name in names:
                    out[name] = _read_capped(archive, archive.getinfo(name), cap, path)
    except AgentFileError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, zlib.error, OSError, RuntimeError,
            NotImplementedError, ValueError, KeyError) as err:
        raise AgentFileError(f"{path}: not a readable agent zip ({_first_line(err)})") from None
    for required in ("data", "policy.pth"):
        if required not in out:
            raise AgentFileError(f"{path}: not an SB3 agent zip (member {required!r} is missing)")
    return out, hashlib.sha256(raw).hexdigest()


def load_vecnormalize(
    path: str | Path, obs_shape: tuple[int, ...] | None = None, limits: ZipLimits = DEFAULT_LIMITS
) -> NormalizationStats:
    """Read an SB3/rl-zoo ``vecnormalize.pkl`` with :class:`RestrictedUnpickler`.

    :param path: the pickle file.
    :param obs_shape: the observation shape the statistics must have (checked when given).
    :raises AgentFileError: unreadable, refused (a global outside the allowlist) or inconsistent.
    """
    path = Path(path)
    if not path.is_file():
        raise AgentFileError(f"normalization file not found: {path}")
    if path.stat().st_size > limits.max_pickle_bytes:
        raise AgentFileError(f"{path}: larger than the {limits.max_pickle_bytes}-byte limit for normalization stats")
    root = restricted_loads(path.read_bytes(), what=str(path))
    return _normalization_from_state(root, path, obs_shape)


# --------------------------------------------------------------------------------------------
# Zip members
# --------------------------------------------------------------------------------------------
def _read_capped(archive: zipfile.ZipFile, info: zipfile.ZipInfo, cap: int, path: Path) -> bytes:
    """Decompress one member, stopping as soon as it exceeds ``cap`` (headers may lie)."""
    if info.file_size > cap:
        raise AgentFileError(f"{path}: member {info.filename!r} is {info.file_size} bytes, over the {cap}-byte limit")
    with archive.open(info) as handle:
        blob = handle.read(cap + 1)
    if len(blob) > cap:
        raise AgentFileError(f"{path}: member {info.filename!r} decompresses past the {cap}-byte limit")
    return blob


def _parse_data_json(blob: bytes) -> dict[str, Any]:
    try:
        data = json.loads(blob.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise AgentFileError(f"agent 'data' member is not valid JSON ({_first_line(err)})") from None
    if not isinstance(data, dict):
        raise AgentFileError("agent 'data' member is not a JSON object")
    return data


def _readable(data: dict[str, Any]) -> dict[str, Any]:
    """The metadata with every cloudpickle blob removed (safe to show, log or re-serialize)."""
    out = {}
    for key, value in data.items():
        if isinstance(value, dict) and ":serialized:" in value:
            value = {k: v for k, v in value.items() if k != ":serialized:"}
        out[key] = value
    return out


def _load_weights(blob: bytes, limits: ZipLimits) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` of policy.pth; a state dict of finite tensors only."""
    import torch

    _check_inner_torch_zip(blob, limits)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch warns about the pickle protocol of crafted files
            state = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any failure here is a refused/corrupt file
        raise AgentFileError(f"policy.pth is not a weights-only PyTorch state dict ({_first_line(err)})") from None
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise AgentFileError("policy.pth does not hold a state dict (str -> tensor)")
    for key, tensor in state.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise AgentFileError(f"policy.pth: weight {key!r} holds NaN or inf")
    return state


def _check_inner_torch_zip(blob: bytes, limits: ZipLimits) -> None:
    """torch.save writes an uncompressed zip; a compressed one could hide a second zip bomb."""
    if not blob.startswith(b"PK"):
        return  # legacy torch format: a plain pickle, handled by the weights-only unpickler
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as inner:
            infos = inner.infolist()
    except (zipfile.BadZipFile, EOFError, ValueError, OSError) as err:
        raise AgentFileError(f"policy.pth is a corrupt archive ({_first_line(err)})") from None
    if len(infos) > 100_000 or any(i.compress_type != zipfile.ZIP_STORED for i in infos):
        raise AgentFileError("policy.pth is not a plain torch.save archive (compressed or oversized entries)")
    if sum(i.file_size for i in infos) > limits.max_weights_bytes:
        raise AgentFileError("policy.pth declares more data than the weights limit")


# --------------------------------------------------------------------------------------------
# Policy class: a static look at a class-reference pickle, then an allowlist
# --------------------------------------------------------------------------------------------
_STRING_OPS = {"SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE"}
_NOOP_OPS = {"PROTO", "FRAME", "MEMOIZE", "PUT", "BINPUT", "LONG_BINPUT"}


def pickled_global(blob: bytes) -> tuple[str, str]:
    """``(module, name)`` of a pickle that is nothing but one global reference.

    Parses opcodes with :func:`pickletools.genops` (which executes nothing); any other opcode
    (a call, an object build) means the blob is not a bare class reference.

    :raises AgentFileError: anything but a bare reference.
    """
    strings: list[str] = []
    found: tuple[str, str] | None = None
    try:
        for opcode, arg, _pos in pickletools.genops(blob):
            name = opcode.name
            if name in _NOOP_OPS:
                continue
            if name in _STRING_OPS and found is None:
                strings.append(arg)
            elif name == "STACK_GLOBAL" and found is None and len(strings) == 2:
                found, strings = (strings[0], strings[1]), []
            elif name == "GLOBAL" and found is None and not strings:
                module, _, qualname = str(arg).partition(" ")
                found = (module, qualname)
            elif name == "STOP" and found is not None and not strings:
                return found
            else:
                break
    except (ValueError, EOFError, UnicodeDecodeError) as err:
        raise AgentFileError(f"policy_class: malformed serialized value ({_first_line(err)})") from None
    raise AgentFileError("policy_class is not a plain class reference; refusing (it may contain code)")


def _resolve_policy_class(entry: Any) -> tuple[type, str]:
    """Map the zip's ``policy_class`` entry to an allowlisted class (imported by us, not the file)."""
    if not isinstance(entry, dict) or not isinstance(entry.get(":serialized:"), str):
        raise AgentFileError("agent metadata has no policy_class")
    module, name = pickled_global(_b64decode(entry[":serialized:"], "policy_class"))
    readable_module = entry.get("__module__")
    if readable_module is not None and readable_module != module:
        raise AgentFileError(f"policy_class is inconsistent ({readable_module!r} vs {module!r}); refusing")
    if (module, name) in SB3_POLICY_CLASSES:
        return getattr(importlib.import_module(module), name), SB3_POLICY_CLASSES[(module, name)]
    if module == SDAB_POLICY_MODULE or module.startswith(SDAB_POLICY_MODULE + "."):
        return _sdab_policy_class(module, name), f"sdab:{name}"
    raise AgentFileError(
        f"policy class {module}.{name} is not supported (allowed: SB3 SAC/TD3/DDPG/PPO/A2C/DQN MlpPolicy "
        f"and {SDAB_POLICY_MODULE} policies)"
    )


def _sdab_policy_class(module: str, name: str) -> type:
    from stable_baselines3.common.policies import BasePolicy

    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        raise AgentFileError(f"policy class {module}.{name} does not exist in this sdab-verify") from None
    if not (isinstance(cls, type) and issubclass(cls, BasePolicy)):
        raise AgentFileError(f"{module}.{name} is not a policy class")
    return cls


def _b64decode(text: str, what: str) -> bytes:
    try:
        return base64.b64decode(text.encode("ascii"), validate=True)
    except (binascii.Error, UnicodeEncodeError):
        raise AgentFileError(f"{what}: serialized value is not base64") from None


# --------------------------------------------------------------------------------------------
# policy_kwargs: JSON values, or the readable fields of a cloudpickled dict
# --------------------------------------------------------------------------------------------
_REPR = re.compile(r"^<(?:class|function) '?([A-Za-z_][\w.]*)'?(?: at 0x[0-9a-f]+)?>$")


def _policy_kwargs(data: dict[str, Any], policy_cls: type, notes: list[str]) -> dict[str, Any]:
    raw = data.get("policy_kwargs") or {}
    if not isinstance(raw, dict):
        raise AgentFileError("policy_kwargs is not a mapping")
    pickled = ":serialized:" in raw
    kwargs: dict[str, Any] = {}
    for key, value in raw.items():
        if key.startswith(":"):
            continue
        resolved = _kwarg_value(key, value, pickled, notes)
        if resolved is not _DROP:
            kwargs[key] = resolved
    _add_algorithm_kwargs(data, policy_cls, kwargs)
    return kwargs


_DROP = object()


def _kwarg_value(key: str, value: Any, pickled: bool, notes: list[str]) -> Any:
    """A readable value; in a cloudpickled dict, non-JSON values are only their ``str()``."""
    if not (pickled and isinstance(value, str)):
        return value
    match = _REPR.match(value)
    if key in TRAINING_ONLY_KWARGS:
        notes.append(f"policy_kwargs[{key!r}] ignored (only used for training)")
        return _DROP
    if key == "activation_fn" and match and match.group(1).startswith("torch.nn."):
        short = match.group(1).rsplit(".", 1)[-1]
        if short in ACTIVATIONS:
            import torch

            return getattr(torch.nn, short)
    if key == "features_extractor_class" and match and match.group(1).endswith(".FlattenExtractor"):
        from stable_baselines3.common.torch_layers import FlattenExtractor

        return FlattenExtractor
    if match or value.startswith("<"):
        raise AgentFileError(f"policy_kwargs[{key!r}] = {value[:80]} is not supported (only plain values, "
                             f"torch.nn activations and FlattenExtractor are rebuilt)")
    return value  # a plain string kwarg


def _add_algorithm_kwargs(data: dict[str, Any], policy_cls: type, kwargs: dict[str, Any]) -> None:
    """On-policy algorithms pass ``use_sde`` to the policy outside policy_kwargs (SB3 _setup_model)."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    if issubclass(policy_cls, ActorCriticPolicy) and "use_sde" not in kwargs:
        kwargs["use_sde"] = bool(data.get("use_sde", False))


def _build_policy(policy_cls: type, obs_space: Any, act_space: Any, kwargs: dict[str, Any], state: dict) -> Any:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SB3's net_arch format deprecation for old zips
            policy = policy_cls(obs_space, act_space, lambda _progress: 0.0, **kwargs)
    except Exception as err:  # noqa: BLE001 - our own class, fed the file's JSON kwargs
        raise AgentFileError(
            f"cannot rebuild {policy_cls.__name__} from the agent metadata ({_first_line(err)})") from None
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise AgentFileError(
            f"policy.pth does not match {policy_cls.__name__} for these spaces ({_first_line(err)})") from None
    policy.set_training_mode(False)
    return policy


# --------------------------------------------------------------------------------------------
# Spaces: the environment's, checked against the readable metadata
# --------------------------------------------------------------------------------------------
_NUMBER = re.compile(r"[-+]?(?:inf|nan|(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")


def _checked_space(what: str, entry: Any, given: Any, notes: list[str], strict: bool) -> Any:
    """The given space if it matches the file's readable description, else the described one."""
    described = _describe_space(entry)
    if given is None:
        return _space_from_description(what, described)
    if described is None:
        notes.append(f"{what}: no readable description in the file; using the environment's")
        return given
    kind = type(given).__name__
    if described["kind"] is not None and described["kind"] != kind:
        raise AgentFileError(f"{what}: agent was trained on a {described['kind']}, the environment has a {kind}")
    if kind == "Box":
        _check_box(what, described, given, notes, strict)
    elif kind == "Discrete" and described["n"] is not None and (described["n"], described["start"]) != (
            int(given.n), int(given.start)):
        raise AgentFileError(f"{what}: agent has {described['n']} discrete actions from {described['start']}, "
                             f"the environment {given.n} from {given.start}")
    return given


def _describe_space(entry: Any) -> dict[str, Any] | None:
    """Kind, shape, dtype, low/high (float64 or None) from SB3's readable space fields."""
    if not isinstance(entry, dict):
        return None
    type_text = str(entry.get(":type:", ""))
    kind_match = re.search(r"\.(\w+)'>$", type_text)
    shape = entry.get("_shape", entry.get("shape"))
    return {
        "kind": kind_match.group(1) if kind_match else None,
        "shape": tuple(int(s) for s in shape) if isinstance(shape, list) else None,
        "dtype": entry.get("dtype") if isinstance(entry.get("dtype"), str) else None,
        "low": _parse_array(entry.get("low")),
        "high": _parse_array(entry.get("high")),
        "n": _parse_int(entry.get("n")),
        "start": _parse_int(entry.get("start")) or 0,
    }


def _parse_int(value: Any) -> int | None:
    """An int stored as JSON or as ``str(numpy.int64)``."""
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, str) and re.fullmatch(r"-?\d{1,18}", value.strip()):
        return int(value)
    return None


def _parse_array(value: Any) -> np.ndarray | None:
    """Numbers from ``str(ndarray)`` (numpy may abbreviate with '...': then unknown)."""
    if isinstance(value, (int, float)):
        return np.array([value], dtype=np.float64)
    if isinstance(value, list):
        try:
            return np.asarray(value, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            return None
    if not isinstance(value, str) or "..." in value:
        return None
    numbers = _NUMBER.findall(value)
    return np.array([float(n) for n in numbers], dtype=np.float64) if numbers else None


def _check_box(what: str, described: dict, given: Any, notes: list[str], strict: bool) -> None:
    shape = tuple(given.shape)
    if described["shape"] is not None and described["shape"] != shape:
        raise AgentFileError(f"{what}: agent expects shape {described['shape']}, the environment has {shape}")
    for side in ("low", "high"):
        recorded = described[side]
        if recorded is None:
            continue
        actual = np.asarray(getattr(given, side), dtype=np.float64).ravel()
        if recorded.size != actual.size:
            raise AgentFileError(f"{what}: agent's {side} has {recorded.size} entries, the environment's {actual.size}")
        # str(ndarray) prints ~8 significant digits, so compare with a matching tolerance.
        if not np.allclose(recorded, actual, rtol=1e-6, atol=1e-7, equal_nan=True):
            message = f"{what}.{side} differs: agent {recorded.tolist()}, environment {actual.tolist()}"
            if strict:
                raise AgentFileError(message)
            notes.append(message)


def _space_from_description(what: str, described: dict[str, Any] | None) -> Any:
    from gymnasium import spaces

    if described is None:
        raise AgentFileError(f"{what}: not readable in the file; pass the environment")
    if described["kind"] == "Discrete" and described["n"] is not None:
        return spaces.Discrete(described["n"], start=described["start"])
    if described["kind"] == "Box" and described["shape"] is not None and described["low"] is not None \
            and described["high"] is not None:
        shape = described["shape"]
        low, high = described["low"], described["high"]
        if low.size not in (1, int(np.prod(shape))) or high.size not in (1, int(np.prod(shape))):
            raise AgentFileError(f"{what}: readable low/high do not match shape {shape}; pass the environment")
        dtype = np.dtype(described["dtype"] or "float32")
        low = np.broadcast_to(low.astype(dtype), shape) if low.size == 1 else low.astype(dtype).reshape(shape)
        high = np.broadcast_to(high.astype(dtype), shape) if high.size == 1 else high.astype(dtype).reshape(shape)
        return spaces.Box(low, high, shape=shape, dtype=dtype)
    raise AgentFileError(f"{what}: cannot rebuild a {described['kind']} space from the file; pass the environment")


def _shape_of(space: Any) -> tuple[int, ...] | None:
    shape = getattr(space, "shape", None)
    return tuple(shape) if shape else None


# --------------------------------------------------------------------------------------------
# Restricted unpickling of normalization statistics
# --------------------------------------------------------------------------------------------
class _Record:
    """Inert stand-in for an allowlisted class: it only keeps the pickled state."""

    _sdab_name = "object"

    def __new__(cls, *_args: Any, **_kwargs: Any) -> "_Record":
        return object.__new__(cls)

    def __init__(self, *_args: Any, **_kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2 and all(isinstance(s, (dict, type(None))) for s in state):
            state = {**(state[0] or {}), **(state[1] or {})}  # (dict, slots)
        object.__setattr__(self, "state", state if isinstance(state, dict) else {})

    def __repr__(self) -> str:
        return f"<record {self._sdab_name}>"


class _Ignored(_Record):
    """Stand-in for state we never use (a space's random generator); takes and drops anything."""

    _sdab_name = "ignored"

    def __setstate__(self, state: Any) -> None:
        pass


def _record_class(qualified: str) -> type:
    return type(qualified.rsplit(".", 1)[-1], (_Record,), {"_sdab_name": qualified})


#: dtypes a statistics array may have: bool, (unsigned) integers, floats -- never objects.
_SIMPLE_DTYPE = re.compile(r"^(?:b1|\?|[iu][1248]|f[248])$")


class _DtypeRecord(_Record):
    """``numpy.dtype(spec, align, copy)`` + its BUILD state, kept as data; see :meth:`to_dtype`."""

    _sdab_name = "numpy.dtype"

    def __init__(self, spec: Any = None, *_args: Any) -> None:
        self.spec = spec

    def __setstate__(self, state: Any) -> None:
        self.numpy_state = state

    def to_dtype(self) -> np.dtype:
        state = getattr(self, "numpy_state", None)
        byteorder = "="
        if state is not None:
            # numpy's dtype state: (version, byteorder, subarray, names, fields, elsize, alignment, flags)
            if not (isinstance(state, tuple) and len(state) >= 5 and all(x is None for x in state[2:5])):
                raise pickle.UnpicklingError("structured or sub-array dtypes are not allowed")
            byteorder = state[1] if state[1] in ("<", ">", "|", "=") else "="
        spec = self.spec.decode("ascii", "replace") if isinstance(self.spec, bytes) else self.spec
        if not (isinstance(spec, str) and _SIMPLE_DTYPE.match(spec)):
            raise pickle.UnpicklingError(f"dtype {spec!r} is not allowed (numbers and booleans only)")
        dtype = np.dtype(spec)
        return dtype.newbyteorder(byteorder) if byteorder in ("<", ">") and dtype.itemsize > 1 else dtype


class _ArrayClass(_Record):
    """What ``numpy.ndarray`` resolves to: only a marker that :func:`_safe_reconstruct` accepts."""


class _ArrayRecord(_Record):
    """``ndarray.__setstate__`` arguments, kept as data; :meth:`to_array` validates and builds."""

    _sdab_name = "numpy.ndarray"

    def __setstate__(self, state: Any) -> None:
        self.numpy_state = state

    def to_array(self) -> np.ndarray:
        state = getattr(self, "numpy_state", None)
        # (version, shape, dtype, is_fortran, raw bytes); object arrays carry a list -> refused
        if not (isinstance(state, tuple) and len(state) == 5 and isinstance(state[2], _DtypeRecord)):
            raise pickle.UnpicklingError("malformed numpy array state")
        _version, shape, dtype_record, fortran, raw = state
        return _array_from_bytes(raw, dtype_record.to_dtype(), shape, "F" if fortran else "C")


def _array_from_bytes(raw: Any, dtype: np.dtype, shape: Any, order: str) -> np.ndarray:
    if isinstance(raw, pickle.PickleBuffer):
        raw = bytes(raw.raw())
    if not isinstance(raw, (bytes, bytearray)):
        raise pickle.UnpicklingError("array data must be raw bytes")
    if not (isinstance(shape, tuple) and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise pickle.UnpicklingError("malformed array shape")
    if int(np.prod(shape, dtype=np.int64)) * dtype.itemsize != len(raw):
        raise pickle.UnpicklingError("array data does not match its shape")
    return np.frombuffer(bytes(raw), dtype=dtype).reshape(shape, order=order).copy()


def _safe_reconstruct(subtype: Any, _shape: Any = None, _dtype: Any = None) -> _ArrayRecord:
    if subtype is not _ArrayClass:
        raise pickle.UnpicklingError("only plain numpy arrays may be reconstructed")
    return _ArrayRecord()


def _safe_scalar(dtype: Any, raw: Any = None) -> Any:
    if not isinstance(dtype, _DtypeRecord) or not isinstance(raw, bytes):
        raise pickle.UnpicklingError("numpy scalar must be built from a numeric dtype and raw bytes")
    return _array_from_bytes(raw, dtype.to_dtype(), (), "C")[()]


def _safe_frombuffer(raw: Any, dtype: Any, shape: Any, order: Any = "C") -> np.ndarray:
    if not isinstance(dtype, _DtypeRecord):
        raise pickle.UnpicklingError("array buffer needs a numeric dtype")
    return _array_from_bytes(raw, dtype.to_dtype(), tuple(shape), "F" if order == "F" else "C")


def _safe_reconstructor(cls: Any, base: Any, _state: Any = None) -> Any:
    """copyreg._reconstructor (pickle protocols 0-1), for our stand-ins only."""
    if isinstance(cls, type) and issubclass(cls, _Record) and base is object:
        return cls()
    raise pickle.UnpicklingError("copyreg reconstruction is only allowed for normalization state")


def _numpy_names(name: str, target: Any) -> dict[tuple[str, str], Any]:
    """numpy 1.x pickles say ``numpy.core``, numpy 2.x ``numpy._core``."""
    module, attr = name.rsplit(".", 1)
    return {(f"numpy.core.{module}", attr): target, (f"numpy._core.{module}", attr): target}


def _allowed_globals() -> dict[tuple[str, str], Any]:
    """Every global a statistics pickle may name, mapped to an inert stand-in or a checked builder."""
    allowed: dict[tuple[str, str], Any] = {("numpy", "ndarray"): _ArrayClass, ("numpy", "dtype"): _DtypeRecord}
    allowed.update(_numpy_names("multiarray._reconstruct", _safe_reconstruct))
    allowed.update(_numpy_names("multiarray.scalar", _safe_scalar))
    allowed.update(_numpy_names("numeric._frombuffer", _safe_frombuffer))
    allowed[("copyreg", "_reconstructor")] = _safe_reconstructor
    allowed[("builtins", "object")] = object
    for qualified in (
        "stable_baselines3.common.vec_env.vec_normalize.VecNormalize",
        "stable_baselines3.common.running_mean_std.RunningMeanStd",
        "gymnasium.spaces.box.Box", "gym.spaces.box.Box",
        "gymnasium.spaces.discrete.Discrete", "gym.spaces.discrete.Discrete",
    ):
        module, name = qualified.rsplit(".", 1)
        allowed[(module, name)] = _record_class(qualified)
    ignored = [("numpy.random._pickle", n) for n in ("__generator_ctor", "__bit_generator_ctor", "__randomstate_ctor")]
    ignored += [("numpy.random._pcg64", "PCG64"), ("numpy.random._mt19937", "MT19937"),
                ("numpy.random.bit_generator", "SeedSequence"),
                ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
                ("numpy.random._generator", "Generator"), ("numpy.random.mtrand", "RandomState")]
    allowed.update({key: _Ignored for key in ignored})
    return allowed


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler whose ``find_class`` admits only numpy array/scalar/dtype reconstruction and inert
    stand-ins for VecNormalize state. Every other global is refused before anything is called, and
    numpy never sees the file's array state: arrays are rebuilt from validated raw bytes."""

    _ALLOWED: dict[tuple[str, str], Any] | None = None

    def find_class(self, module: str, name: str) -> Any:
        if RestrictedUnpickler._ALLOWED is None:
            RestrictedUnpickler._ALLOWED = _allowed_globals()
        try:
            return RestrictedUnpickler._ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"global '{module}.{name}' is not allowed") from None

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("persistent ids are not allowed")


def restricted_loads(blob: bytes, what: str = "pickle") -> Any:
    """Unpickle ``blob`` with :class:`RestrictedUnpickler`; every failure is an AgentFileError."""
    try:
        return RestrictedUnpickler(io.BytesIO(blob)).load()
    except pickle.UnpicklingError as err:
        raise AgentFileError(
            f"{what}: refused ({_first_line(err)}); it is not plain normalization statistics") from None
    except Exception as err:  # noqa: BLE001 - truncated/corrupt pickles raise many types
        raise AgentFileError(
            f"{what}: not a readable normalization pickle ({type(err).__name__}: {_first_line(err)})") from None


def _normalization_from_state(root: Any, path: Path, obs_shape: tuple[int, ...] | None) -> NormalizationStats:
    if not (isinstance(root, _Record) and root._sdab_name.endswith(".VecNormalize")):
        raise AgentFileError(f"{path}: not a pickled VecNormalize")
    state = getattr(root, "state", {})
    obs_rms, ret_rms = state.get("obs_rms"), state.get("ret_rms")
    norm_obs = bool(state.get("norm_obs", True))
    obs_mean = obs_var = None
    obs_count = 0.0
    if norm_obs:
        if not isinstance(obs_rms, _Record):
            raise AgentFileError(f"{path}: observation statistics are missing or not arrays (dict observations?)")
        obs_mean, obs_var, obs_count = _rms_arrays(obs_rms, path, "obs_rms")
        if obs_shape is not None and obs_mean.shape != tuple(obs_shape):
            raise AgentFileError(f"{path}: statistics have shape {obs_mean.shape}, observations {tuple(obs_shape)}")
    ret_mean = ret_var = None
    if isinstance(ret_rms, _Record):
        mean, var, _ = _rms_arrays(ret_rms, path, "ret_rms")
        ret_mean, ret_var = float(mean.reshape(-1)[0]), float(var.reshape(-1)[0])
    return NormalizationStats(
        obs_mean=obs_mean, obs_var=obs_var, obs_count=obs_count, ret_mean=ret_mean, ret_var=ret_var,
        clip_obs=_finite_float(state.get("clip_obs", 10.0), path, "clip_obs"),
        clip_reward=_finite_float(state.get("clip_reward", 10.0), path, "clip_reward"),
        epsilon=_finite_float(state.get("epsilon", 1e-8), path, "epsilon"),
        gamma=_finite_float(state.get("gamma", 0.99), path, "gamma"),
        norm_obs=norm_obs, norm_reward=bool(state.get("norm_reward", False)),
    )


def _rms_arrays(record: Any, path: Path, what: str) -> tuple[np.ndarray, np.ndarray, float]:
    state = getattr(record, "state", {})
    mean = _float_array(state.get("mean"), path, f"{what}.mean")
    var = _float_array(state.get("var"), path, f"{what}.var")
    if mean.shape != var.shape or not (np.isfinite(mean).all() and np.isfinite(var).all()) or (var < 0).any():
        raise AgentFileError(f"{path}: {what} mean/var are inconsistent, non-finite or negative")
    return mean, var, _finite_float(state.get("count", 0.0), path, f"{what}.count")


def _float_array(value: Any, path: Path, what: str) -> np.ndarray:
    """A restricted-unpickled array record (validated here) or number, as a float64 array."""
    try:
        if isinstance(value, _ArrayRecord):
            value = value.to_array()
        if not isinstance(value, (np.ndarray, np.number, int, float)) or isinstance(value, bool):
            raise pickle.UnpicklingError(f"expected numbers, found {type(value).__name__}")
        return np.array(value, dtype=np.float64)
    except pickle.UnpicklingError as err:
        raise AgentFileError(f"{path}: {what} refused ({_first_line(err)})") from None


def _finite_float(value: Any, path: Path, what: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise AgentFileError(f"{path}: {what} is not a number") from None
    if not np.isfinite(number):
        raise AgentFileError(f"{path}: {what} is not finite")
    return number


def _first_line(err: BaseException) -> str:
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0][:300]
