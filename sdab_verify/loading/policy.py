"""The policy: an allowlisted class, ``policy_kwargs`` from plain JSON or from their pickle read as
inert data (SB3 builds from that one; it must agree with the readable fields), a parameter count computed
from ``net_arch``/``n_critics``/the spaces and capped *before* any module is built, then the module
and a strict ``load_state_dict``.

sb3-contrib's TQC is rebuilt as its actor alone -- SB3's SAC ``Actor``, which TQC's actor copies
layer for layer -- so auditing a TQC agent needs neither sb3-contrib nor its critics.

Module length (~720 lines): the class allowlist, the keyword checks (and the globals SB3's
unpickling resolves), the parameter count and the build are one pipeline whose rules must agree
(the count is tested against the builds); ARS lives in :mod:`~sdab_verify.loading.ars`.
"""

from __future__ import annotations

import base64
import binascii
import importlib
import math
import pickle
import pickletools
import re
import warnings
from typing import Any

from sdab_verify.errors import AgentFileError
from sdab_verify.loading import ars
from sdab_verify.loading.archive import ZipLimits, first_line, storage_elements
from sdab_verify.loading.vecnormalize import numpy_scalar_globals

#: (module, class name) of policies we rebuild. sdab-verify's own policies (module
#: ``sdab_verify.algos``) are admitted by :func:`resolve_policy_class` as well.
SB3_POLICY_CLASSES: dict[tuple[str, str], str] = {
    ("stable_baselines3.sac.policies", "SACPolicy"): "SAC",
    ("stable_baselines3.td3.policies", "TD3Policy"): "TD3",  # TD3 and DDPG
    ("stable_baselines3.common.policies", "ActorCriticPolicy"): "PPO/A2C",
    ("stable_baselines3.dqn.policies", "DQNPolicy"): "DQN",
}
#: sb3-contrib policies rebuilt from SB3 classes (never imported from sb3-contrib).
CONTRIB_POLICY_CLASSES: dict[tuple[str, str], str] = {
    ("sb3_contrib.tqc.policies", "TQCPolicy"): "TQC",
    ("sb3_contrib.ars.policies", "ARSPolicy"): "ARS",
    ("sb3_contrib.ars.policies", "ARSLinearPolicy"): "ARSLinear",
}
#: the sb3-contrib class behind each ARS algorithm name (see :mod:`~sdab_verify.loading.ars`).
_ARS_CLASSES = {"ARS": "ARSPolicy", "ARSLinear": "ARSLinearPolicy"}
SDAB_POLICY_MODULE = "sdab_verify.algos"

#: activation functions a ``policy_kwargs`` string repr may name (torch.nn attribute names): the
#: parameter-free ones SB3's ``create_mlp`` can build without arguments and that act the same in
#: training and evaluation. Refused: PReLU (its slopes are weights the parameter count does not
#: know), RReLU (random while training), Softmax & co. (need a ``dim``).
ACTIVATIONS = frozenset(
    {
        "ReLU",
        "Tanh",
        "ELU",
        "LeakyReLU",
        "SiLU",
        "GELU",
        "Sigmoid",
        "Softplus",
        "Mish",
        "SELU",
        "Identity",
        "CELU",
        "ReLU6",
        "Hardswish",
        "Hardsigmoid",
        "Hardtanh",
        "Softsign",
        "LogSigmoid",
        "Tanhshrink",
        "Softshrink",
        "Hardshrink",
    }
)
#: ``policy_kwargs`` keys that only matter for training; dropped (we never train).
TRAINING_ONLY_KWARGS = frozenset({"optimizer_class", "optimizer_kwargs"})
_BOOL_KWARGS = (
    "use_sde",
    "full_std",
    "use_expln",
    "squash_output",
    "ortho_init",
    "share_features_extractor",
    "normalize_images",
    "with_bias",
)
_FLOAT_KWARGS = ("log_std_init", "clip_mean")
_TQC_ACTOR_KWARGS = (
    "net_arch",
    "activation_fn",
    "use_sde",
    "log_std_init",
    "use_expln",
    "clip_mean",
    "normalize_images",
)


# --------------------------------------------------------------------------------------------
# The class: a static look at a class-reference pickle, then an allowlist
# --------------------------------------------------------------------------------------------
_STRING_OPS = {"SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE"}
_NOOP_OPS = {"PROTO", "FRAME", "MEMOIZE", "PUT", "BINPUT", "LONG_BINPUT"}


def pickled_global(blob: bytes) -> tuple[str, str]:
    """``(module, name)`` of a pickle that is nothing but one global reference.

    Parses opcodes with :func:`pickletools.genops` (which executes nothing); any other opcode
    (a call, an object build) means the blob is not a bare class reference.

    :raises AgentFileError: anything but a bare reference.

    >>> import pickle, collections
    >>> pickled_global(pickle.dumps(collections.OrderedDict))
    ('collections', 'OrderedDict')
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
        raise AgentFileError(f"policy_class: malformed serialized value ({first_line(err)})") from None
    raise AgentFileError("policy_class is not a plain class reference; refusing (it may contain code)")


def policy_class_name(entry: Any) -> tuple[str, str]:
    """``(module, name)`` the zip's ``policy_class`` entry refers to (checked, never imported)."""
    if not isinstance(entry, dict) or not isinstance(entry.get(":serialized:"), str):
        raise AgentFileError("agent metadata has no policy_class")
    module, name = pickled_global(_b64decode(entry[":serialized:"], "policy_class"))
    readable_module = entry.get("__module__")
    if readable_module is not None and readable_module != module:
        raise AgentFileError(f"policy_class is inconsistent ({str(readable_module)[:80]!r} vs {module!r}); refusing")
    return module, name


def resolve_policy_class(entry: Any) -> tuple[type, str]:
    """Map the zip's ``policy_class`` entry to an allowlisted class (imported by us, not the file).

    :returns: the class we build and the short algorithm name ("SAC", "TQC", "sdab:BSACPolicy", ...).
    """
    module, name = policy_class_name(entry)
    if (module, name) in SB3_POLICY_CLASSES:
        return getattr(importlib.import_module(module), name), SB3_POLICY_CLASSES[(module, name)]
    if (module, name) in CONTRIB_POLICY_CLASSES:
        from stable_baselines3.sac.policies import Actor

        algo = CONTRIB_POLICY_CLASSES[(module, name)]
        return (ars.ars_policy_class() if algo in _ARS_CLASSES else Actor), algo
    if module == SDAB_POLICY_MODULE or module.startswith(SDAB_POLICY_MODULE + "."):
        return _sdab_policy_class(module, name), f"sdab:{name}"
    raise AgentFileError(
        f"policy class {module[:80]}.{name[:80]} is not supported (allowed: SB3 SAC/TD3/DDPG/PPO/A2C/DQN "
        f"MlpPolicy, sb3-contrib TQC MlpPolicy and ARS Mlp/LinearPolicy, and {SDAB_POLICY_MODULE} policies)"
    )


def _sdab_policy_class(module: str, name: str) -> type:
    from stable_baselines3.common.policies import BasePolicy

    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        raise AgentFileError(f"policy class {module[:80]}.{name[:80]} does not exist in this sdab-verify") from None
    if not (isinstance(cls, type) and issubclass(cls, BasePolicy)):
        raise AgentFileError(f"{module}.{name} is not a policy class")
    if (cls.__module__, cls.__qualname__) != (module, name):  # SB3's SACPolicy is imported there too
        raise AgentFileError(
            f"{module}.{name} is {cls.__module__}.{cls.__qualname__}, not an sdab-verify policy; "
            "a file names a class by where it is defined"
        )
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
_DROP = object()


def policy_kwargs(data: dict[str, Any], algo: str, notes: list[str], limits: ZipLimits) -> dict[str, Any]:
    """The constructor keywords, each validated; SB3-load conventions applied (``device`` dropped,
    the pre-1.8 ``[dict(pi=..., vf=...)]`` net_arch unwrapped)."""
    raw = data.get("policy_kwargs") or {}
    if not isinstance(raw, dict):
        raise AgentFileError("policy_kwargs is not a mapping")
    pickled = ":serialized:" in raw
    kwargs = _resolved_kwargs(raw, pickled, notes)
    if pickled:  # after the readable fields: an unsupported class is named there in plain words
        # SB3's load builds from the pickle: so does this loader (read as inert data, checked
        # against the readable fields)
        kwargs = _resolved_kwargs(_pickled_kwargs(raw, limits), pickled, [])
    if algo == "PPO/A2C":  # on-policy: SB3 passes use_sde=self.use_sde beside **policy_kwargs
        if "use_sde" in kwargs:  # SB3's load: "got multiple values for keyword argument 'use_sde'"
            raise AgentFileError(
                "policy_kwargs holds use_sde, which PPO/A2C pass to the policy themselves; SB3's load "
                "cannot build this file (multiple values for use_sde), refusing"
            )
        kwargs["use_sde"] = data.get("use_sde", False)
    if algo == "TD3" and is_ddpg(data) and "n_critics" not in kwargs:
        kwargs["n_critics"] = 1  # DDPG's __init__ adds it; absent only from save(exclude=["policy_kwargs"])
    _validate_kwargs(kwargs, limits)
    if algo in _ARS_CLASSES:
        kwargs = ars.ars_kwargs(_ARS_CLASSES[algo], kwargs)
        _check_net_arch(kwargs["net_arch"], limits)
    return kwargs


def _resolved_kwargs(values: dict[Any, Any], pickled: bool, notes: list[str]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        if not isinstance(key, str) or key.startswith(":"):
            continue
        resolved = _kwarg_value(key, value, pickled, notes)
        if resolved is not _DROP:
            kwargs[key] = resolved
    return kwargs


def is_ddpg(data: dict[str, Any]) -> bool:
    """SB3's DDPG is TD3 with one policy update per critic update and no target smoothing."""
    return data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0


class _KwargsUnpickler(pickle.Unpickler):
    """Reads a pickled ``policy_kwargs`` dict as data. A class it names is never imported: it
    becomes the string SB3 writes as its readable field (``"<class 'torch.nn.modules.activation.Tanh'>"``),
    which refuses to be called or given state; only ``torch.device("cpu")`` (SB3 0.x kept the device
    here) is rebuilt, as its string, an ``OrderedDict`` as a dict, and a numpy scalar (``np.log(0.3)``,
    ``np.int64(64)``) through :class:`RestrictedUnpickler`'s checked builders (numeric dtypes, the
    value from validated raw bytes).

    SB3's ``load`` unpickles the same blob for real and, where that raises (``AttributeError``,
    ``TypeError``, ``RuntimeError``), *warns, drops policy_kwargs and builds the default policy*.
    So every step that fails there fails here too: a named global must exist, in a module already
    imported (:func:`existing_global`), ``torch.device`` must accept its argument, and a class
    takes no state."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("torch", "device"):
            return _device
        if (module, name) == ("collections", "OrderedDict"):  # policy_kwargs=OrderedDict(...): SB3 reads it as a dict
            return dict
        scalar = numpy_scalar_globals().get((module, name))
        if scalar is not None:
            return scalar
        existing_global(module, name)
        return _ClassName(f"<class '{module}.{name}'>")

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("persistent ids are not allowed")


class _ClassName(str):
    """A class named by the pickle, kept as SB3's ``str()`` of it; calling it is refused, and so is
    giving it state (a BUILD on a class raises in SB3's unpickler: policy_kwargs dropped there)."""

    def __call__(self, *_args: Any, **_kwargs: Any) -> Any:
        raise pickle.UnpicklingError(f"it calls {self[:120]}")

    def __setstate__(self, _state: Any) -> None:
        raise pickle.UnpicklingError(f"it sets state on {self[:120]}")


#: SB3's own modules a ``policy_kwargs`` class comes from that importing SB3 does not import
#: (rl-zoo's A2C/PPO hyperparameters write ``RMSpropTFLike``); sdab imports them itself.
SB3_KWARGS_MODULES = ("stable_baselines3.common.sb2_compat.rmsprop_tf_like",)


def existing_global(module: str, name: str) -> Any:
    """The object SB3's unpickler finds for a pickled ``module.name``, looked up without importing
    anything a file names: the module must already be imported (torch, SB3, numpy, gymnasium...:
    :data:`SB3_KWARGS_MODULES` are imported here) and hold ``name`` itself (no dotted paths, no
    module ``__getattr__``).

    :raises pickle.UnpicklingError: a module sdab does not import, or a name it does not hold --
        where SB3's load would import the module, or drop ``policy_kwargs`` and build the default
        policy (``AttributeError``).

    >>> existing_global("torch.nn.modules.activation", "Tanh").__name__
    'Tanh'
    """
    import sys

    import stable_baselines3  # noqa: F401 - what any load imports anyway (torch.nn, torch.optim, SB3)

    if module in SB3_KWARGS_MODULES:
        importlib.import_module(module)
    loaded = sys.modules.get(module)
    if loaded is None:
        raise pickle.UnpicklingError(
            f"it names {module[:80]}.{name[:80]}, from a module sdab does not import (SB3's load would import it)"
        )
    if "." in name or name not in vars(loaded):
        raise pickle.UnpicklingError(
            f"it names {module[:80]}.{name[:80]}, which does not exist: SB3's load cannot deserialize "
            "policy_kwargs, drops them and builds the default policy instead"
        )
    return vars(loaded)[name]


def _device(kind: Any, index: Any = None) -> str:
    """``str(torch.device(kind, index))`` for the pickled arguments; a device torch refuses raises
    here as in SB3's unpickler (which then drops policy_kwargs)."""
    import torch

    if not isinstance(kind, str) or not (index is None or (isinstance(index, int) and not isinstance(index, bool))):
        raise pickle.UnpicklingError("malformed torch.device")
    try:
        return str(torch.device(kind) if index is None else torch.device(kind, index))
    except (RuntimeError, TypeError, ValueError) as err:
        raise pickle.UnpicklingError(f"torch.device refuses {kind[:40]!r} ({first_line(err)[:80]})") from None


def _plain(value: Any) -> Any:
    """JSON's view of a value (tuples are lists), as SB3's readable fields hold it."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return str(value) if isinstance(value, _ClassName) else value


_ANY_STRING = object()


def _readable_form(value: Any) -> Any:
    """The readable field SB3's ``data_to_json`` writes for a pickled ``policy_kwargs`` value: the
    value itself where ``json.dumps`` takes it (tuples become lists), else its ``str()`` -- which
    for numpy scalars differs between numpy 1 and 2 (``8`` vs ``np.int64(8)``): any string."""
    if isinstance(value, _ClassName):
        return str(value)
    return _plain(value) if _json_plain(value) else _ANY_STRING


def _json_plain(value: Any) -> bool:
    if isinstance(value, _ClassName):
        return False
    if value is None or isinstance(value, (bool, int, float, str)):  # np.float64 is a float: JSON takes it
        return True
    if isinstance(value, (list, tuple)):
        return all(_json_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _json_plain(v) for k, v in value.items())
    return False


def _to_python(key: str, value: Any) -> Any:
    """Inert pickled data as plain Python: numpy scalars as the Python numbers SB3's layers take
    them as (``nn.Linear(8, np.int64(4))`` is ``nn.Linear(8, 4)``); anything else is refused."""
    import numpy as np

    if isinstance(value, _ClassName):
        return str(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_to_python(key, v) for v in value]
    if isinstance(value, dict):
        return {k: _to_python(key, v) for k, v in value.items()}
    raise AgentFileError(f"policy_kwargs[{key[:40]!r}] holds a {type(value).__name__[:40]}, not plain data; refusing")


def _pickled_kwargs(raw: dict[str, Any], limits: ZipLimits) -> dict[str, Any]:
    """The *pickled* ``policy_kwargs`` SB3's load builds the policy from, read as inert data, as
    plain Python values. They must say what the readable fields beside them say (a file showing
    ReLU over a pickled Tanh is refused, not audited as one or the other)."""
    import io

    from sdab_verify.loading.archive import count_pickle_ops

    blob = _b64decode(raw[":serialized:"], "policy_kwargs") if isinstance(raw[":serialized:"], str) else b""
    count_pickle_ops(io.BytesIO(blob), limits.max_pickle_ops, "policy_kwargs")
    try:
        pickled = _KwargsUnpickler(io.BytesIO(blob)).load()
    except Exception as err:  # noqa: BLE001 - any failure: the pickled kwargs cannot be compared
        raise AgentFileError(
            f"policy_kwargs: the pickled value cannot be read as plain data ({first_line(err)}); refusing"
        ) from None
    readable = {k: v for k, v in raw.items() if not (isinstance(k, str) and k.startswith(":"))}
    try:
        keys = sorted(map(str, set(pickled) ^ set(readable))) if isinstance(pickled, dict) else []
        if isinstance(pickled, dict):
            keys += [k for k in readable if k in pickled and not _says_the_same(readable[k], pickled[k])]
        if keys or not isinstance(pickled, dict):
            raise AgentFileError(
                f"policy_kwargs: the readable fields are not the pickled ones SB3's load uses "
                f"(differing: {', '.join(map(str, keys))[:120] or 'the whole value'}); refusing"
            )
        return {k: _to_python(str(k), v) for k, v in pickled.items()}
    except RecursionError:  # pickle builds 100 000-deep lists without recursing; comparing them recurses
        raise AgentFileError("policy_kwargs: the pickled value is nested too deeply; refusing") from None


def _says_the_same(readable: Any, pickled: Any) -> bool:
    form = _readable_form(pickled)
    return isinstance(readable, str) if form is _ANY_STRING else form == readable


def _kwarg_value(key: str, value: Any, pickled: bool, notes: list[str]) -> Any:
    """A readable value; in a cloudpickled dict, non-JSON values are only their ``str()``."""
    if key == "device":  # SB3 0.x stored the device here; SB3's own load drops it
        notes.append("policy_kwargs['device'] dropped (as SB3's load does)")
        return _DROP
    if key in TRAINING_ONLY_KWARGS:
        notes.append(f"policy_kwargs[{key!r}] ignored (only used for training)")
        return _DROP
    if key == "sde_net_arch" and value is None:  # SB3 < 1.7 default; removed since
        return _DROP
    if not (pickled and isinstance(value, str)):
        return value
    match = _REPR.match(value)
    target = _named_object(match.group(1)) if match else None
    if key == "activation_fn" and target is not None:
        import torch

        short = match.group(1).rsplit(".", 1)[-1]
        if short in ACTIVATIONS and target is getattr(torch.nn, short):  # by its full path, as SB3 finds it
            return target
    if key == "features_extractor_class" and target is not None:
        from stable_baselines3.common.torch_layers import FlattenExtractor

        if target is FlattenExtractor:
            return FlattenExtractor
    if match or value.startswith("<"):
        raise AgentFileError(
            f"policy_kwargs[{key!r}] = {value[:80]} is not supported (only plain values, "
            f"torch.nn activations and FlattenExtractor are rebuilt)"
        )
    return value  # a plain string kwarg


def _named_object(path: str) -> Any:
    """The object a readable ``module.Name`` stands for (:func:`existing_global`), or None."""
    module, _, name = path.rpartition(".")
    try:
        return existing_global(module, name)
    except pickle.UnpicklingError:
        return None


def _validate_kwargs(kwargs: dict[str, Any], limits: ZipLimits) -> None:
    for key in _BOOL_KWARGS:
        if key in kwargs and not isinstance(kwargs[key], bool):
            raise AgentFileError(f"policy_kwargs[{key!r}] = {str(kwargs[key])[:40]} is not true/false")
    for key in _FLOAT_KWARGS:
        value = kwargs.get(key, 0.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise AgentFileError(f"policy_kwargs[{key!r}] = {str(value)[:40]} is not a finite number")
    for key, highest in (("n_critics", limits.max_critics), ("n_quantiles", limits.max_width)):
        if key in kwargs:
            _check_count(f"policy_kwargs[{key!r}]", kwargs[key], highest)
    if "sde_net_arch" in kwargs:
        raise AgentFileError("policy_kwargs['sde_net_arch'] is not supported (removed in SB3 1.7)")
    net_arch = kwargs.get("net_arch")
    if isinstance(net_arch, list) and net_arch and isinstance(net_arch[0], dict):
        kwargs["net_arch"] = net_arch = net_arch[0]  # SB3 < 1.8 on-policy format, as SB3's load converts it
    if net_arch is not None:
        _check_net_arch(net_arch, limits)


def _check_count(what: str, value: Any, highest: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= highest:
        raise AgentFileError(f"{what} = {str(value)[:40]} is not an integer in [1, {highest}]")


def _check_net_arch(net_arch: Any, limits: ZipLimits) -> None:
    if isinstance(net_arch, list) and any(isinstance(layer, dict) for layer in net_arch):
        raise AgentFileError(
            f"policy_kwargs['net_arch'] = {str(net_arch)[:60]} has shared layers before its pi/vf split "
            "(SB3 < 1.8); SB3 >= 1.8 cannot build such a policy and neither can sdab (not supported)"
        )
    nets = net_arch.values() if isinstance(net_arch, dict) else [net_arch]
    if isinstance(net_arch, dict) and not set(net_arch) <= {"pi", "qf", "vf"}:
        raise AgentFileError(f"policy_kwargs['net_arch'] has keys {sorted(map(str, net_arch))[:5]}; expected pi/qf/vf")
    for layers in nets:
        if not isinstance(layers, list) or len(layers) > limits.max_layers:
            raise AgentFileError(
                f"policy_kwargs['net_arch'] = {str(net_arch)[:60]} is not a list (or pi/qf/vf "
                f"lists) of at most {limits.max_layers} layer sizes"
            )
        for width in layers:
            _check_count("a net_arch layer size", width, limits.max_width)


# --------------------------------------------------------------------------------------------
# The parameter count, before anything is built
# --------------------------------------------------------------------------------------------
def _mlp(inputs: int, layers: list[int], outputs: int = 0) -> int:
    """Parameters of SB3's ``create_mlp(inputs, outputs, layers)`` (Linear layers with biases)."""
    total, last = 0, inputs
    for width in layers:
        total, last = total + (last + 1) * width, width
    return total + ((last + 1) * outputs if outputs > 0 else 0)


def _arch(net_arch: Any, default: Any, keys: tuple[str, str], require_both: bool) -> tuple[list[int], list[int]]:
    net_arch = default if net_arch is None else net_arch
    if isinstance(net_arch, list):
        return net_arch, net_arch
    if require_both and not all(key in net_arch for key in keys):
        raise AgentFileError(f"policy_kwargs['net_arch'] needs both {keys[0]!r} and {keys[1]!r}")
    return net_arch.get(keys[0], []), net_arch.get(keys[1], [])


def _action_outputs(action_space: Any) -> int:
    """Units of the layer that parameterizes the action distribution."""
    import numpy as np
    from gymnasium import spaces

    if isinstance(action_space, spaces.Discrete):
        return int(action_space.n)
    if isinstance(action_space, spaces.MultiDiscrete):
        return int(np.sum(action_space.nvec))
    return int(np.prod(action_space.shape))


def parameter_count(policy_cls: type, algo: str, obs_space: Any, act_space: Any, kwargs: dict[str, Any]) -> int:
    """Parameters the module :func:`build_policy` would allocate, from metadata alone.

    Exact for the supported MLP policies (tested against real builds); never an overestimate.

    :param policy_cls: the class :func:`resolve_policy_class` returned.
    :param algo: its short name ("TQC" counts the actor only: that is all that is built).
    :param obs_space: the observation space the policy is built for.
    :param act_space: the action space.
    :param kwargs: validated ``policy_kwargs`` (:func:`policy_kwargs`).
    :raises AgentFileError: a policy or space without a counting rule.

    >>> import gymnasium as gym
    >>> from stable_baselines3.td3.policies import TD3Policy
    >>> box = gym.spaces.Box(-1, 1, (2,))
    >>> parameter_count(TD3Policy, "TD3", box, box, {"net_arch": [4], "n_critics": 1})  # 2 x 22 (actors) + 2 x 25 (critics)
    94
    """
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.preprocessing import get_flattened_obs_dim
    from stable_baselines3.dqn.policies import DQNPolicy
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    try:
        features = int(get_flattened_obs_dim(obs_space))
    except (AssertionError, NotImplementedError, TypeError, ValueError, AttributeError):
        raise AgentFileError(f"observation space {type(obs_space).__name__} is not supported by MLP policies") from None
    actions = _action_outputs(act_space)
    if algo in _ARS_CLASSES:
        return ars.ars_parameter_count(features, actions, kwargs)
    net_arch, sde, full_std = kwargs.get("net_arch"), kwargs.get("use_sde", False), kwargs.get("full_std", True)
    if algo == "TQC" or issubclass(policy_cls, SACPolicy):
        pi, qf = _arch(net_arch, [256, 256], ("pi", "qf"), require_both=True)
        last = pi[-1] if pi else features
        head = (last + 1) * actions + (last * actions if sde else (last + 1) * actions)
        actor = _mlp(features, pi) + head
        critics = kwargs.get("n_critics", 2) * _mlp(features + actions, qf, 1)
        return actor if algo == "TQC" else actor + 2 * critics
    if issubclass(policy_cls, TD3Policy):
        pi, qf = _arch(net_arch, [400, 300], ("pi", "qf"), require_both=True)
        return 2 * _mlp(features, pi, actions) + 2 * kwargs.get("n_critics", 2) * _mlp(features + actions, qf, 1)
    if issubclass(policy_cls, DQNPolicy):
        return 2 * _mlp(features, net_arch if net_arch is not None else [64, 64], actions)
    if issubclass(policy_cls, ActorCriticPolicy):
        pi, vf = _arch(net_arch, {"pi": [64, 64], "vf": [64, 64]}, ("pi", "vf"), require_both=False)
        last_pi, last_vf = (pi[-1] if pi else features), (vf[-1] if vf else features)
        head = (last_pi + 1) * actions
        from gymnasium import spaces

        if isinstance(act_space, spaces.Box):
            head += last_pi * (actions if full_std else 1) if sde else actions  # log_std
        return _mlp(features, pi) + _mlp(features, vf) + head + (last_vf + 1)
    raise AgentFileError(f"{policy_cls.__name__}: no parameter-count rule; refusing to build it")


def check_layout(state: dict[str, Any], algo: str, sb3_version: str | None) -> None:
    """Refuse weights laid out as SB3 >= 1.8 cannot build, saying why (before the count compares
    them with the metadata, which would only call the file inconsistent).

    SB3 < 1.8 read an on-policy ``net_arch`` list (``[8]``) as layers shared by the actor and the
    critic (``mlp_extractor.shared_net``); SB3 >= 1.8 reads the same list as separate layers.
    """
    if algo == "PPO/A2C" and any(key.startswith("mlp_extractor.shared_net.") for key in state):
        raise AgentFileError(
            f"policy.pth holds layers of SB3 < 1.8 shared by the actor and the critic "
            f"(mlp_extractor.shared_net: an on-policy net_arch list then; the file says SB3 "
            f"{str(sb3_version)[:20]}); SB3 >= 1.8 cannot build such a policy and neither can sdab (not supported)"
        )


def check_parameter_budget(count: int, state: dict[str, Any], algo: str, limits: ZipLimits) -> None:
    """Refuse before building when the metadata implies more parameters than allowed, or than the
    weights file actually stores (then ``load_state_dict`` could only fail, after the allocation)."""
    if count > limits.max_parameters:
        raise AgentFileError(
            f"the agent metadata implies a network of {count} parameters, over the limit of "
            f"{limits.max_parameters} (net_arch/n_critics/spaces)"
        )
    tensors = [t for k, t in state.items() if algo != "TQC" or k.startswith("actor.")]
    stored = storage_elements(tensors)
    if count > stored:
        raise AgentFileError(
            f"the agent metadata implies {count} parameters but policy.pth stores {stored}; "
            "the file does not describe its weights"
        )


# --------------------------------------------------------------------------------------------
# Building
# --------------------------------------------------------------------------------------------
def build_policy(
    policy_cls: type, algo: str, obs_space: Any, act_space: Any, kwargs: dict[str, Any], state: dict
) -> Any:
    """The module, its weights loaded with ``strict=True``, in evaluation mode."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SB3's net_arch format deprecation for old zips
            if algo == "TQC":
                policy, state = _tqc_actor(obs_space, act_space, kwargs, state)
            elif algo in _ARS_CLASSES:  # no learning-rate schedule
                policy = policy_cls(obs_space, act_space, **kwargs)
            else:
                policy = policy_cls(obs_space, act_space, lambda _progress: 0.0, **kwargs)
    except AgentFileError:
        raise
    except Exception as err:  # noqa: BLE001 - our own class, fed the file's validated JSON kwargs
        raise AgentFileError(
            f"cannot rebuild {policy_cls.__name__} from the agent metadata ({first_line(err)})"
        ) from None
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as err:
        raise AgentFileError(
            f"policy.pth does not match {policy_cls.__name__} for these spaces ({first_line(err)})"
        ) from None
    _check_finite_after_cast(policy)
    policy.set_training_mode(False)
    return policy


def _check_finite_after_cast(policy: Any) -> None:
    """The weights were finite in the file's dtype; ``load_state_dict`` casts them to the policy's
    (float64 1e300 becomes float32 inf), so the module itself is checked once more."""
    import torch

    for name, tensor in [*policy.named_parameters(), *policy.named_buffers()]:
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise AgentFileError(
                f"policy.pth: weight {name[:80]!r} is not finite in the policy's {tensor.dtype} "
                "(out of its range in the file's dtype)"
            )


def _tqc_actor(obs_space: Any, act_space: Any, kwargs: dict[str, Any], state: dict) -> tuple[Any, dict]:
    """TQC's actor as SB3's SAC ``Actor`` (same layers, same forward) and its share of the weights."""
    from stable_baselines3.common.torch_layers import FlattenExtractor
    from stable_baselines3.sac.policies import Actor

    extractor_cls = kwargs.get("features_extractor_class", FlattenExtractor)
    if extractor_cls is not FlattenExtractor or kwargs.get("features_extractor_kwargs"):
        raise AgentFileError("TQC: only the default FlattenExtractor is supported")
    unknown = (
        set(kwargs)
        - set(_TQC_ACTOR_KWARGS)
        - {
            "n_critics",
            "n_quantiles",
            "share_features_extractor",
            "features_extractor_class",
            "features_extractor_kwargs",
        }
    )
    if unknown:
        raise AgentFileError(f"TQC policy_kwargs {sorted(unknown)[:5]} are not supported")
    strangers = [k for k in state if not k.startswith(("actor.", "critic.", "critic_target."))]
    if strangers:
        raise AgentFileError(f"policy.pth holds {strangers[0][:80]!r}, which is not part of a TQC policy")
    actor_kwargs = {k: kwargs[k] for k in _TQC_ACTOR_KWARGS if k in kwargs}
    actor_kwargs["net_arch"] = _arch(actor_kwargs.get("net_arch"), [256, 256], ("pi", "qf"), True)[0]
    extractor = FlattenExtractor(obs_space)
    actor = Actor(
        obs_space, act_space, features_extractor=extractor, features_dim=extractor.features_dim, **actor_kwargs
    )
    return actor, {k[len("actor.") :]: v for k, v in state.items() if k.startswith("actor.")}
