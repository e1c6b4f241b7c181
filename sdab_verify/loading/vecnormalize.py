"""Normalization statistics (rl-zoo's ``vecnormalize.pkl``, a raw pickle) through
:class:`RestrictedUnpickler`, which resolves only numpy's array/scalar/dtype reconstruction and
inert stand-ins for SB3's ``VecNormalize`` / ``RunningMeanStd`` state; the statistics come back as
plain numpy arrays (:class:`NormalizationStats`). numpy never sees the file's array state: arrays
are rebuilt from validated raw bytes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import math
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.errors import AgentFileError
from sdab_verify.loading.archive import DEFAULT_LIMITS, ZipLimits, count_pickle_ops, one_line_errors
from sdab_verify.loading.archive import first_line as _first_line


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
    #: sha256 of the file's bytes these statistics were read from (None when built in memory): an
    #: agent's identity in a certificate is its zip *and* these bytes
    sha256: str | None = None

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """Normalize ``obs`` exactly as ``VecNormalize.normalize_obs`` does (float32 result)."""
        obs = np.asarray(obs)
        if not self.norm_obs or self.obs_mean is None:
            return obs
        scaled = (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)


@one_line_errors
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
    blob = path.read_bytes()
    count_pickle_ops(io.BytesIO(blob), limits.max_pickle_ops, str(path))
    root = restricted_loads(blob, what=str(path))
    stats = _normalization_from_state(root, path, obs_shape)
    stats.sha256 = hashlib.sha256(blob).hexdigest()
    return stats


# --------------------------------------------------------------------------------------------
# Restricted unpickling of normalization statistics
# --------------------------------------------------------------------------------------------
class _Record:
    """Inert stand-in for an allowlisted class: it only keeps the pickled state."""

    _sdab_name = "object"

    def __new__(cls, *_args: Any, **_kwargs: Any) -> _Record:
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

    def __init__(self, spec: object = None, *_args: Any) -> None:  # numpy's dtype spec ("f8"), not a bound Spec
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
        version, shape, dtype_record, fortran, raw = state
        if type(version) is not int or version not in (0, 1):  # numpy: "can't handle version N"
            raise pickle.UnpicklingError(f"numpy array state version {str(version)[:20]} (numpy reads 0 and 1)")
        return _array_from_bytes(raw, dtype_record.to_dtype(), shape, "F" if fortran else "C")


def _array_from_bytes(raw: Any, dtype: np.dtype, shape: Any, order: str) -> np.ndarray:
    if isinstance(raw, pickle.PickleBuffer):
        raw = bytes(raw.raw())
    if not isinstance(raw, (bytes, bytearray)):
        raise pickle.UnpicklingError("array data must be raw bytes")
    if not (isinstance(shape, tuple) and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise pickle.UnpicklingError("malformed array shape")
    # bounded before the product: exact products of huge pickled integers take seconds
    if len(shape) > 32 or any(n > 2**48 for n in shape):
        raise pickle.UnpicklingError("array shape has too many or too large dimensions")
    if math.prod(shape) * dtype.itemsize != len(raw):  # exact integers: no int64 wrap-around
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


def _safe_latin1(text: Any, encoding: Any = None) -> bytes:
    """``_codecs.encode(text, "latin1")``: how protocols 0-2 pickle ``bytes``; no other codec runs
    (``zlib_codec`` and friends would decompress on our side)."""
    if not (isinstance(text, str) and encoding in ("latin1", "latin-1")):
        raise pickle.UnpicklingError("_codecs.encode is allowed only as protocol 2's latin-1 bytes")
    return text.encode("latin1")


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
    # protocols 0-2 (pickle's Python 2 names, and bytes as latin-1 text): gym spaces cloudpickled so
    allowed[("copy_reg", "_reconstructor")] = _safe_reconstructor
    allowed[("__builtin__", "object")] = object
    allowed[("_codecs", "encode")] = _safe_latin1
    for qualified in (
        "stable_baselines3.common.vec_env.vec_normalize.VecNormalize",
        "stable_baselines3.common.running_mean_std.RunningMeanStd",
        "gymnasium.spaces.box.Box",
        "gym.spaces.box.Box",
        "gymnasium.spaces.discrete.Discrete",
        "gym.spaces.discrete.Discrete",
    ):
        module, name = qualified.rsplit(".", 1)
        allowed[(module, name)] = _record_class(qualified)
    ignored = [("numpy.random._pickle", n) for n in ("__generator_ctor", "__bit_generator_ctor", "__randomstate_ctor")]
    ignored += [
        ("numpy.random._pcg64", "PCG64"),
        ("numpy.random._mt19937", "MT19937"),
        ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
        ("numpy.random._generator", "Generator"),
        ("numpy.random.mtrand", "RandomState"),
    ]
    allowed.update({key: _Ignored for key in ignored})
    return allowed


def numpy_scalar_globals() -> dict[tuple[str, str], Any]:
    """The globals a pickled numpy scalar (``np.float64(0.5)``) names, mapped to the checked
    builders :class:`RestrictedUnpickler` uses (numeric dtypes, the value from validated bytes).

    >>> import pickle, numpy as np, io
    >>> class Scalars(pickle.Unpickler):
    ...     find_class = lambda self, module, name: numpy_scalar_globals()[(module, name)]
    >>> Scalars(io.BytesIO(pickle.dumps(np.float32(0.25)))).load()
    np.float32(0.25)
    """
    allowed: dict[tuple[str, str], Any] = {("numpy", "dtype"): _DtypeRecord}
    allowed.update(_numpy_names("multiarray.scalar", _safe_scalar))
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


@one_line_errors
def restricted_loads(blob: bytes, what: str = "pickle") -> Any:
    """Unpickle ``blob`` with :class:`RestrictedUnpickler`; every failure is an AgentFileError."""
    try:
        return RestrictedUnpickler(io.BytesIO(blob)).load()
    except pickle.UnpicklingError as err:
        raise AgentFileError(
            f"{what}: refused ({_first_line(err)}); it is not plain normalization statistics"
        ) from None
    except Exception as err:  # noqa: BLE001 - truncated/corrupt pickles raise many types
        raise AgentFileError(
            f"{what}: not a readable normalization pickle ({type(err).__name__}: {_first_line(err)})"
        ) from None


def restricted_space(blob: bytes, what: str) -> tuple[str, Any] | None:
    """What a pickled gym(nasium) space (SB3's ``data`` blob) holds, read with
    :class:`RestrictedUnpickler` (nothing runs): ``("Box", (shape, dtype, low, high))`` or
    ``("Discrete", n)``; None when the blob is not one it can read.
    """
    try:
        root = restricted_loads(blob, what=what)
    except AgentFileError:
        return None
    name = root._sdab_name if isinstance(root, _Record) else ""
    state = getattr(root, "state", {})
    try:
        if name.endswith("spaces.box.Box"):
            return "Box", _box_state(state)
        if name.endswith("spaces.discrete.Discrete"):
            n = state.get("n")
            if isinstance(n, (np.integer, int)) and not isinstance(n, bool):
                return "Discrete", int(n)
    except pickle.UnpicklingError:  # a space of another layout: the readable fields are used
        return None
    return None


def _box_state(state: dict) -> tuple[tuple[int, ...], str, np.ndarray, np.ndarray]:
    shape, dtype = state.get("_shape", state.get("shape")), state.get("dtype")
    low, high = state.get("low"), state.get("high")
    arrays = (_ArrayRecord, np.ndarray)  # _frombuffer (large arrays) already built a validated one
    if not (isinstance(dtype, _DtypeRecord) and isinstance(low, arrays) and isinstance(high, arrays)):
        raise pickle.UnpicklingError("not a Box's state")
    if not (isinstance(shape, tuple) and all(isinstance(n, int) and not isinstance(n, bool) for n in shape)):
        raise pickle.UnpicklingError("malformed shape")
    low, high = (a.to_array() if isinstance(a, _ArrayRecord) else a for a in (low, high))
    return shape, str(dtype.to_dtype()), low, high


def _normalization_from_state(root: Any, path: Path, obs_shape: tuple[int, ...] | None) -> NormalizationStats:
    if not (isinstance(root, _Record) and root._sdab_name.endswith(".VecNormalize")):
        raise AgentFileError(f"{path}: not a pickled VecNormalize")
    state = getattr(root, "state", {})
    obs_rms, ret_rms = state.get("obs_rms"), state.get("ret_rms")
    missing = [k for k in ("norm_obs", "clip_obs", "epsilon") if k not in state]
    if missing:  # every SB3 release pickles them; SB3's normalize_obs fails without (AttributeError)
        raise AgentFileError(f"{path}: the statistics lack {', '.join(missing)}, which SB3 normalizes with; refusing")
    norm_obs = _flag(state["norm_obs"], path, "norm_obs")
    obs_mean = obs_var = None
    obs_count = 0.0
    if norm_obs:
        if not isinstance(obs_rms, _Record):
            raise AgentFileError(f"{path}: observation statistics are missing or not arrays (dict observations?)")
        if not obs_rms._sdab_name.endswith(".RunningMeanStd"):  # SB3: assert isinstance(obs_rms, RunningMeanStd)
            raise AgentFileError(
                f"{path}: obs_rms is a pickled {obs_rms._sdab_name.rsplit('.', 1)[-1]}, not SB3's RunningMeanStd "
                "(SB3's normalize_obs refuses it); refusing"
            )
        obs_mean, obs_var, obs_count = _rms_arrays(obs_rms, path, "obs_rms")
        if obs_shape is not None and obs_mean.shape != tuple(obs_shape):
            raise AgentFileError(f"{path}: statistics have shape {obs_mean.shape}, observations {tuple(obs_shape)}")
    ret_mean = ret_var = None
    if isinstance(ret_rms, _Record):
        mean, var, _ = _rms_arrays(ret_rms, path, "ret_rms")
        if mean.size != 1:  # SB3's return statistics are one scalar
            raise AgentFileError(f"{path}: ret_rms holds {mean.size} numbers, not one")
        ret_mean, ret_var = float(mean.reshape(-1)[0]), float(var.reshape(-1)[0])
    stats = NormalizationStats(
        obs_mean=obs_mean,
        obs_var=obs_var,
        obs_count=obs_count,
        ret_mean=ret_mean,
        ret_var=ret_var,
        clip_obs=_finite_float(state["clip_obs"], path, "clip_obs"),
        clip_reward=_finite_float(state.get("clip_reward", 10.0), path, "clip_reward"),
        epsilon=_finite_float(state["epsilon"], path, "epsilon"),
        gamma=_finite_float(state.get("gamma", 0.99), path, "gamma"),
        norm_obs=norm_obs,
        norm_reward=bool(state.get("norm_reward", False)),
    )
    _check_usable(stats, path)
    return stats


def _check_usable(stats: NormalizationStats, path: Path) -> None:
    """Statistics VecNormalize would apply but no training produces: a zero or negative
    ``var + epsilon`` divides by zero or roots a negative (NaN observations, blamed on the policy),
    ``clip_obs <= 0`` shows the policy one constant observation."""
    if not stats.norm_obs or stats.obs_var is None:
        return
    if not bool(np.all(stats.obs_var + stats.epsilon > 0)):
        raise AgentFileError(
            f"{path}: var + epsilon is not positive (epsilon {stats.epsilon:g}); normalizing would divide "
            "by zero or take the root of a negative number"
        )
    if stats.clip_obs <= 0:
        raise AgentFileError(
            f"{path}: clip_obs {stats.clip_obs:g} is not positive; every normalized observation would be one constant"
        )


def _flag(value: Any, path: Path, what: str) -> bool:
    """A boolean as SB3 writes it: SB3's ``if self.norm_obs:`` raises on an array and reads any
    other object by its truth, which no VecNormalize it saved holds."""
    if not isinstance(value, (bool, np.bool_)):
        raise AgentFileError(f"{path}: {what} is a {type(value).__name__[:40]}, not true/false; refusing")
    return bool(value)


def _rms_arrays(record: Any, path: Path, what: str) -> tuple[np.ndarray, np.ndarray, float]:
    state = getattr(record, "state", {})
    mean = _float64_array(state.get("mean"), path, f"{what}.mean")
    var = _float64_array(state.get("var"), path, f"{what}.var")
    if mean.shape != var.shape or not (np.isfinite(mean).all() and np.isfinite(var).all()) or (var < 0).any():
        raise AgentFileError(f"{path}: {what} mean/var are inconsistent, non-finite or negative")
    return mean, var, _finite_float(state.get("count", 0.0), path, f"{what}.count")


def _float64_array(value: Any, path: Path, what: str) -> np.ndarray:
    """A restricted-unpickled array record (validated here) or numpy scalar holding float64 numbers.

    SB3's ``RunningMeanStd`` keeps float64 (its scalars, after an update, are ``np.float64``). In
    another dtype SB3 normalizes in that dtype (float32 - float16 is float32; a Python number is a
    weak scalar under NumPy 2), so computing in float64 would give other observations: refused.
    """
    try:
        if isinstance(value, _ArrayRecord):
            value = value.to_array()
        if not isinstance(value, (np.ndarray, np.floating)):
            raise pickle.UnpicklingError(f"expected a float64 array, found {type(value).__name__}")
        if not (value.dtype.kind == "f" and value.dtype.itemsize == 8):
            raise pickle.UnpicklingError(f"dtype {value.dtype}, not the float64 SB3's RunningMeanStd keeps")
        return np.array(value, dtype=np.float64)
    except pickle.UnpicklingError as err:
        raise AgentFileError(f"{path}: {what} refused ({_first_line(err)})") from None


def _finite_float(value: Any, path: Path, what: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):  # OverflowError: a pickled 10**400
        raise AgentFileError(f"{path}: {what} is not a number") from None
    if not np.isfinite(number):
        raise AgentFileError(f"{path}: {what} is not finite")
    return number
