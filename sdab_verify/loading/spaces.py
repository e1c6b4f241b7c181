"""Observation/action spaces: the environment's, checked against the file's readable fields, or
rebuilt from them. Every readable field is validated before use: shapes are small non-negative
integers with a capped element count, dtypes come from an allowlist, bounds are numbers with
low <= high. A pickled Box (``gym`` or ``gymnasium``) is read only by the restricted unpickler of
:mod:`~sdab_verify.loading.vecnormalize` (inert stand-ins, arrays from validated bytes) for its exact
bounds, which must agree with the readable ones; nothing in it runs.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from sdab_verify.errors import AgentFileError, SpaceMismatchError
from sdab_verify.loading.archive import ZipLimits

#: dtypes a space may declare (what SB3 writes: ``str(space.dtype)``).
SPACE_DTYPES = frozenset(
    {"float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "bool"}
)
_NUMBER = re.compile(r"[-+]?(?:inf|nan|(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")
_MAX_DIMS = 8


def checked_space(
    what: str, entry: Any, given: Any, notes: list[str], strict: bool, limits: ZipLimits, exact: bool = False
) -> Any:
    """The given space if it matches the file's readable description, else the described one.

    :param strict: the action space: bounds must match (SB3 rescales actions with them); without
        ``given`` a Box must be the exact pickled one (:func:`require_pickled_box`).
    :param exact: with ``given`` too, a Box must be the exact pickled one (``sdab audit``).
    :raises AgentFileError: the file holds no such space (``save(exclude=[...])``: SB3's load
        refuses it too, and the policy's trained bounds are unknown).
    """
    if not isinstance(entry, dict):
        raise AgentFileError(
            f"{what} is missing from the file (saved with exclude=[{what!r}]?); SB3's load refuses such a file "
            "too, and the bounds the policy was trained with are unknown"
        )
    described = describe_space(what, entry, limits)
    if given is None:
        if strict and not (described or {}).get("rounded"):  # rounded ones: that refusal says more
            require_pickled_box(what, described)
        space = space_from_description(what, described)
        if strict:
            require_pickled_box(what, described)
        return space
    if strict and exact and type(given).__name__ == "Box":
        require_pickled_box(what, described)
    kind = type(given).__name__
    if described["kind"] is not None and described["kind"] != kind:
        raise SpaceMismatchError(f"{what}: agent was trained on a {described['kind']}, the environment has a {kind}")
    if kind in ("MultiDiscrete", "MultiBinary") and described["shape"] not in (None, tuple(given.shape)):
        raise SpaceMismatchError(
            f"{what}: agent expects shape {described['shape']}, the environment has {tuple(given.shape)}"
        )
    if kind == "MultiDiscrete":
        _check_multi_discrete(what, described, given)
    if kind == "Box":
        _check_box(what, described, given, notes, strict)
        if (
            strict
            and described.get("rounded")
            and not described.get("exact")
            and not _prints_as_the_file(described, given, limits)
        ):
            # SB3 rescales actions with the trained Box; within tolerance is not exact
            raise AgentFileError(
                f"{what}: the file's readable bounds may be rounded (str() keeps 8 decimals), the environment's "
                "do not print as them, and its pickled Box is not one sdab reads: the bounds SB3 rescales "
                "actions with are unknown; refusing"
            )
        if (
            strict
            and described.get("exact")
            and described["dtype"] == str(given.dtype)
            and not _same_bounds(described, given)
        ):
            # SB3's load(path, env) keeps rescaling with the saved Box; so does the agent
            notes.append(
                f"{what}: bounds within tolerance of the environment's; the trained (saved) ones are used, as SB3 does"
            )
            return space_from_description(what, described)
    elif (
        kind == "Discrete"
        and described["n"] is not None
        and (described["n"], described["start"]) != (int(given.n), int(given.start))
    ):
        raise SpaceMismatchError(
            f"{what}: agent has {described['n']} discrete actions from {described['start']}, "
            f"the environment {given.n} from {given.start}"
        )
    return given


def require_pickled_box(what: str, described: dict[str, Any] | None) -> None:
    """SB3's ``load(path)`` builds the action Box from its pickle, and ``predict`` rescales (or
    clips) actions with *those* bounds; the readable ``low``/``high`` are only the file's claim. A
    pickle sdab does not read (a Box subclass pickled by value, another class) leaves the bounds the
    deployed policy acts in unknown: refused.

    :raises AgentFileError: a Box whose pickled bounds were not read.
    """
    if described is not None and described["kind"] in (None, "Box") and not described.get("exact"):
        raise AgentFileError(
            f"{what}: SB3 rescales actions with the file's pickled Box, and this one is not a Box sdab reads "
            "(another class, or none): the bounds the deployed policy acts in are unknown (the readable "
            "low/high are only the file's claim); refusing"
        )


def describe_space(what: str, entry: Any, limits: ZipLimits) -> dict[str, Any] | None:
    """Kind, shape, dtype, low/high (float64 or None), n/start from SB3's readable space fields.

    :raises AgentFileError: a field that is present but malformed (one line naming it).
    """
    if not isinstance(entry, dict):
        return None
    type_text = str(entry.get(":type:", ""))[:200]
    kind_match = re.search(r"\.(\w+)'>$", type_text)
    shape = _parse_shape(what, entry.get("_shape", entry.get("shape")), limits)
    size = int(np.prod(shape)) if shape is not None else None
    described = {
        "kind": kind_match.group(1) if kind_match else None,
        "shape": shape,
        "dtype": _parse_dtype(what, entry.get("dtype")),
        "low": _parse_array(what, "low", entry.get("low"), size, limits),
        "high": _parse_array(what, "high", entry.get("high"), size, limits),
        "n": None,
        "start": 0,
        "rounded": any(_may_be_rounded(entry.get(side), entry.get("dtype")) for side in ("low", "high")),
    }
    if described["kind"] in (None, "Discrete"):
        described["n"] = _parse_int(what, "n", entry.get("n"), 1, limits.max_space_elements)
        described["start"] = _parse_int(what, "start", entry.get("start"), -(2**62), 2**62) or 0
    elif described["kind"] == "MultiDiscrete":  # its nvec/start are arrays
        described["nvec"] = _parse_array(what, "nvec", entry.get("nvec"), size, limits)
        described["mstart"] = _parse_array(what, "start", entry.get("start"), size, limits)
    low, high = described["low"], described["high"]
    if low is not None and high is not None and (low.size == high.size or 1 in (low.size, high.size)):
        if bool(np.any(low > high)):
            raise AgentFileError(f"{what}: low > high in the file's bounds; refusing")
    if isinstance(entry.get(":serialized:"), str):
        _use_pickled_bounds(what, entry[":serialized:"], described, limits)
    return described


def _use_pickled_bounds(what: str, serialized: str, described: dict[str, Any], limits: ZipLimits) -> None:
    """Replace the readable bounds (``str(ndarray)``: ~8 digits, '...' past 1000 entries) by the
    exact arrays of the pickled Box, read with :class:`RestrictedUnpickler` (stand-ins, arrays from
    validated bytes; nothing runs); a pickled Discrete must have the readable ``n``. A blob it cannot
    read (another space class) keeps the readable fields; one that disagrees with them (another
    space kind, other bounds) is refused: SB3's load builds from the blob."""
    import base64
    import binascii
    import io

    from sdab_verify.loading.archive import count_pickle_ops
    from sdab_verify.loading.vecnormalize import restricted_space

    try:
        blob = base64.b64decode(serialized.encode("ascii"), validate=True)
    except (binascii.Error, UnicodeEncodeError):
        raise AgentFileError(f"{what}: serialized value is not base64") from None
    count_pickle_ops(io.BytesIO(blob), limits.max_pickle_ops, what)
    pickled = restricted_space(blob, what)
    if pickled is None:
        return
    kind, state = pickled
    if described["kind"] not in (None, kind):  # SB3 builds from the pickle (a Box fed raw, a Discrete one-hot)
        raise AgentFileError(
            f"{what}: the pickled space is a {kind}, the readable fields say {described['kind']}; refusing"
        )
    if kind == "Discrete":
        state = _parse_int(what, "n (pickled)", state, 1, limits.max_space_elements)
        if described["n"] not in (None, state):
            raise AgentFileError(f"{what}: the pickled Discrete has n = {state}, the readable fields {described['n']}")
        described["kind"], described["n"] = kind, state
        return
    shape, dtype, low, high = state
    shape = _parse_shape(what, list(shape), limits)
    if described["shape"] not in (None, shape) or described["dtype"] not in (None, dtype):
        raise AgentFileError(f"{what}: the pickled Box ({shape}, {dtype}) is not the readable one; refusing")
    size = int(np.prod(shape))
    if low.shape != shape or high.shape != shape or np.isnan(low).any() or np.isnan(high).any() or (low > high).any():
        raise AgentFileError(f"{what}: the pickled Box's bounds are malformed; refusing")
    for side, exact in (("low", low.astype(np.float64).ravel()), ("high", high.astype(np.float64).ravel())):
        readable = described[side]
        if readable is not None and not (
            readable.size in (1, size) and np.allclose(readable, exact, rtol=1e-6, atol=1e-7, equal_nan=True)
        ):
            raise AgentFileError(f"{what}.{side}: the pickled bounds are not the readable ones; refusing")
        described[side] = exact
    described["shape"], described["dtype"], described["exact"], described["kind"] = shape, dtype, True, "Box"


def _parse_shape(what: str, value: Any, limits: ZipLimits) -> tuple[int, ...] | None:
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) > _MAX_DIMS:
        raise AgentFileError(f"{what}: shape {str(value)[:60]} is not a list of at most {_MAX_DIMS} integers")
    if not all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= limits.max_space_elements for n in value):
        raise AgentFileError(
            f"{what}: shape {str(value)[:60]} holds an entry that is not an integer in [0, {limits.max_space_elements}]"
        )
    size = 1
    for n in value:
        size *= n
    if size > limits.max_space_elements:
        raise AgentFileError(
            f"{what}: shape {tuple(value)} has {size} elements, over the limit of {limits.max_space_elements}"
        )
    return tuple(value)


def _parse_dtype(what: str, value: Any) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or value not in SPACE_DTYPES:
        raise AgentFileError(
            f"{what}: dtype {str(value)[:40]!r} is not a numeric dtype ({', '.join(sorted(SPACE_DTYPES))})"
        )
    return value


def _parse_int(what: str, field: str, value: Any, lowest: int, highest: int) -> int | None:
    """An int stored as JSON or as ``str(numpy.int64)``, within [lowest, highest]."""
    if value is None:
        return None
    if isinstance(value, str) and re.fullmatch(r"\s*-?\d{1,19}\s*", value):
        value = int(value)
    if not isinstance(value, int) or isinstance(value, bool) or not lowest <= value <= highest:
        raise AgentFileError(f"{what}: {field} = {str(value)[:40]} is not an integer in [{lowest}, {highest}]")
    return value


def _parse_array(what: str, side: str, value: Any, size: int | None, limits: ZipLimits) -> np.ndarray | None:
    """Numbers from JSON or ``str(ndarray)`` (numpy may abbreviate with '...': then unknown).

    At most ``size`` (or ``max_space_elements``) numbers are parsed; NaN bounds are refused.
    """
    most = size if size is not None else limits.max_space_elements
    if isinstance(value, bool):
        value = None
    if isinstance(value, (int, float)):
        numbers = [float(value)]
    elif isinstance(value, list):
        if len(value) > most or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise AgentFileError(f"{what}.{side}: not a list of at most {most} numbers")
        numbers = [float(v) for v in value]
    elif isinstance(value, str) and "..." not in value:
        numbers = []
        for match in _NUMBER.finditer(value):
            numbers.append(float(match.group()))
            if len(numbers) > most:
                raise AgentFileError(f"{what}.{side}: more than {most} numbers for the declared shape")
        if not numbers:
            return None
    else:
        return None
    array = np.array(numbers, dtype=np.float64)
    if np.isnan(array).any():
        raise AgentFileError(f"{what}.{side}: NaN bound in the file; refusing")
    return array


def _may_be_rounded(text: Any, dtype: Any) -> bool:
    """Whether a readable ``str(ndarray)`` bound may have lost digits. numpy prints at most 8
    fractional digits (fewer only when fewer identify the value uniquely), so a number printed with
    8 may be rounded; in scientific notation 8 mantissa decimals (9 digits) identify any float32
    (and float16), not a float64.

    >>> _may_be_rounded("[-0.01234568 -2.        ]", "float32"), _may_be_rounded("[-2. 0.5]", "float32")
    (True, False)
    >>> _may_be_rounded("[1.23456789e-05 1.00000000e+00]", "float32"), _may_be_rounded("[1.23456789e-05]", "float64")
    (False, True)
    """
    if not isinstance(text, str):
        return False
    for match in _NUMBER.finditer(text):
        mantissa, _, exponent = match.group().lower().partition("e")
        decimals = len(mantissa.partition(".")[2])
        if decimals >= 8 and (not exponent or dtype not in ("float32", "float16")):
            return True
    return False


def _check_box(what: str, described: dict, given: Any, notes: list[str], strict: bool) -> None:
    shape = tuple(given.shape)
    if described["shape"] is not None and described["shape"] != shape:
        transposed = len(shape) == 3 and described["shape"] == (shape[2], shape[0], shape[1])
        hint = (
            " (SB3 transposed channel-last images to train it; that wrapper is not applied here)" if transposed else ""
        )
        raise SpaceMismatchError(f"{what}: agent expects shape {described['shape']}, the environment has {shape}{hint}")
    if described["dtype"] is not None and described["dtype"] != str(given.dtype):
        if "uint8" in (described["dtype"], str(given.dtype)):  # SB3 divides uint8 images by 255, nothing else
            raise SpaceMismatchError(
                f"{what}: agent was trained on dtype {described['dtype']}, the environment's is {given.dtype}; "
                "SB3 scales uint8 image observations, so the policy would see other inputs"
            )
        notes.append(
            f"{what}: agent was trained on dtype {described['dtype']}, the environment's is {given.dtype} "
            "(SB3's load refuses this environment; the environment's space is used)"
        )
    _check_image_scaling(what, described, given)
    for side in ("low", "high"):
        recorded = described[side]
        if recorded is None:
            continue
        actual = np.asarray(getattr(given, side), dtype=np.float64).ravel()
        if recorded.size != actual.size:
            raise SpaceMismatchError(
                f"{what}: agent's {side} has {recorded.size} entries, the environment's {actual.size}"
            )
        # str(ndarray) prints ~8 significant digits, so compare with a matching tolerance.
        if not np.allclose(recorded, actual, rtol=1e-6, atol=1e-7, equal_nan=True):
            message = f"{what}.{side} differs: agent {_short(recorded)}, environment {_short(actual)}"
            if strict:
                raise SpaceMismatchError(message)
            notes.append(message)


def _check_image_scaling(what: str, described: dict, given: Any) -> None:
    """SB3 divides an observation by 255 exactly when its space is an image (uint8, 3-D, bounds 0
    and 255: ``is_image_space``); SB3's load builds the policy on the saved space, this loader on
    the environment's, so the two must agree on it (else the policy sees inputs 255x apart)."""
    if str(given.dtype) != "uint8" or len(given.shape) != 3:
        return
    given_image = bool(np.all(given.low == 0) and np.all(given.high == 255))
    low, high = described["low"], described["high"]
    if not described.get("exact"):  # SB3 decides on the pickled Box; readable bounds are the file's claim
        raise SpaceMismatchError(
            f"{what}: the file's pickled uint8 Box is not one sdab reads, so whether SB3 scales these image "
            "observations by 1/255 (bounds 0..255 exactly) is unknown; refusing"
        )
    if low is None or high is None:
        raise SpaceMismatchError(
            f"{what}: the file's uint8 bounds are not readable, so whether SB3 scaled these image "
            "observations by 1/255 is unknown; refusing"
        )
    trained_image = bool(np.all(low == 0) and np.all(high == 255))
    if trained_image != given_image:
        trained, run = ("an image", "not one") if trained_image else ("not an image", "one")
        raise SpaceMismatchError(
            f"{what}: the agent's uint8 space is {trained} (bounds 0..255: SB3 scales it by 1/255), "
            f"the environment's is {run}; the policy would see other inputs"
        )


def _check_multi_discrete(what: str, described: dict, given: Any) -> None:
    """nvec [3, 4] and [4, 3] have the same one-hot width: the weights fit, the meaning does not."""
    for field, key, actual in (("nvec", "nvec", given.nvec), ("start", "mstart", getattr(given, "start", 0))):
        recorded = described.get(key)
        actual = np.broadcast_to(np.asarray(actual, dtype=np.float64), np.shape(given.nvec)).ravel()
        if recorded is not None and not (recorded.size == actual.size and np.array_equal(recorded, actual)):
            raise SpaceMismatchError(f"{what}: agent has {field} {_short(recorded)}, the environment {_short(actual)}")


def _same_bounds(described: dict, given: Any) -> bool:
    return all(
        np.array_equal(described[side], np.asarray(getattr(given, side), dtype=np.float64).ravel())
        for side in ("low", "high")
    )


def _prints_as_the_file(described: dict, given: Any, limits: ZipLimits) -> bool:
    """Whether the environment's bounds are the ones the file's rounded ``str()`` fields were
    printed from: equal to them, or printing (as numpy prints the Box's arrays, which is what SB3
    stores) to the very same numbers. ``-0.0123456789`` prints as ``-0.01234568`` and is accepted;
    ``-2`` prints as ``-2.`` and does not explain a file saying ``-2.00000001``."""
    for side in ("low", "high"):
        recorded = described[side]
        if recorded is None:
            continue
        actual = np.asarray(getattr(given, side), dtype=described["dtype"] or given.dtype)
        with np.printoptions(precision=8, threshold=1000, floatmode="maxprec", suppress=False, legacy=False):
            text = str(actual)  # numpy's defaults, as SB3 printed the trained Box (in its dtype)
        printed = _parse_array("environment", side, text, actual.size, limits)
        for candidate in (actual.astype(np.float64).ravel(), printed):
            if candidate is not None and recorded.size in (1, candidate.size) and bool(np.all(recorded == candidate)):
                break
        else:
            return False
    return True


def _short(values: np.ndarray) -> str:
    text = str(values.tolist())
    return text if len(text) <= 120 else text[:117] + "..."


def space_from_description(what: str, described: dict[str, Any] | None) -> Any:
    """A gymnasium Box/Discrete from validated readable fields (sizes were capped when parsed)."""
    from gymnasium import spaces

    if described is None:
        raise AgentFileError(f"{what}: not readable in the file; pass the environment")
    if described["kind"] == "Discrete" and described["n"] is not None:
        return spaces.Discrete(described["n"], start=described["start"])
    if (
        described["kind"] == "Box"
        and described["shape"] is not None
        and described["low"] is not None
        and described["high"] is not None
    ):
        shape = described["shape"]
        if described.get("rounded") and not described.get("exact"):
            raise AgentFileError(
                f"{what}: the file's readable bounds may be rounded (str() keeps 8 decimals) and its pickled Box "
                "is not one sdab reads; pass the environment"
            )
        if len(shape) == 0:  # SB3 policies flatten observations/actions into at least one dimension
            raise AgentFileError(f"{what}: a Box of shape () is not an SB3 space; pass the environment")
        size = int(np.prod(shape))
        low, high = described["low"], described["high"]
        if low.size not in (1, size) or high.size not in (1, size):
            raise AgentFileError(f"{what}: readable low/high do not match shape {shape}; pass the environment")
        dtype = np.dtype(described["dtype"] or "float32")
        _check_representable(what, dtype, low, high)
        low = np.broadcast_to(low.reshape(()), shape) if low.size == 1 else low.reshape(shape)
        high = np.broadcast_to(high.reshape(()), shape) if high.size == 1 else high.reshape(shape)
        if bool(np.any(low > high)):
            raise AgentFileError(f"{what}: low > high in the file's bounds; refusing")
        try:
            with np.errstate(all="ignore"):  # float16 overflow -> inf is the intended reading
                low, high = low.astype(dtype), high.astype(dtype)
            return spaces.Box(low, high, shape=shape, dtype=dtype)
        except (ValueError, TypeError, AssertionError, OverflowError) as err:
            raise AgentFileError(f"{what}: cannot rebuild the Box from the file ({str(err)[:120]})") from None
    raise AgentFileError(f"{what}: cannot rebuild a {described['kind']} space from the file; pass the environment")


def _check_representable(what: str, dtype: np.dtype, low: np.ndarray, high: np.ndarray) -> None:
    """Integer (and bool) spaces need finite bounds inside the dtype's range."""
    if dtype.kind not in "iub":
        return
    info = np.iinfo(dtype) if dtype.kind != "b" else np.iinfo(np.uint8)
    lowest, highest = (0, 1) if dtype.kind == "b" else (info.min, info.max)
    for side in (low, high):
        if not (np.isfinite(side).all() and side.min() >= lowest and side.max() <= highest):
            raise AgentFileError(f"{what}: bounds do not fit the {dtype} dtype; refusing")
