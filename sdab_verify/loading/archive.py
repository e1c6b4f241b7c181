"""The agent zip and its members, read under caps fixed before anything is decompressed or allocated.

* the zip: size on disk, entry count, each member's decompressed size *and* its expansion over the
  compressed bytes (a zip bomb is refused by ratio, so a small file can never expand to much);
* ``data``: plain JSON, integers of at most :data:`MAX_INT_DIGITS` digits, nesting bounded;
* ``policy.pth``: the inner ``torch.save`` archive is inspected (stored entries, entry count, sizes,
  the opcode count of its pickle) before ``torch.load(weights_only=True)``; every tensor is then checked as metadata only -- plain
  strided CPU tensor, real floating dtype, contiguous (no stride-0 expansion), element count capped --
  before anything computes on it, and only then for NaN/inf.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import hashlib
import io
import json
import pickletools
import re
import warnings
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sdab_verify.errors import AgentFileError

MiB = 1024 * 1024
#: longest integer literal accepted in ``data`` (SB3 writes seeds and step counts: < 40 digits).
MAX_INT_DIGITS = 64


@dataclasses.dataclass(frozen=True)
class ZipLimits:
    """Caps on what an agent file may make us read or allocate; all are checked *before* the
    corresponding decompression, allocation or module construction.

    :param max_file_bytes: the zip file on disk.
    :param max_members: entries in the zip's central directory.
    :param max_data_bytes: the ``data`` JSON member, decompressed.
    :param max_weights_bytes: the ``policy.pth`` member, decompressed.
    :param max_pickle_bytes: a ``vecnormalize.pkl`` file.
    :param max_compression_ratio: a member may expand to at most this many times its compressed
        size (beyond ``ratio_slack_bytes``); real weights barely compress (~1.1x).
    :param ratio_slack_bytes: members up to this size are exempt from the ratio rule.
    :param max_parameters: parameters the rebuilt network may have (computed from ``net_arch``,
        ``n_critics`` and the spaces before any module is built).
    :param max_tensors: tensors in ``policy.pth``.
    :param max_tensor_elements: elements of one tensor.
    :param max_space_elements: elements of an observation/action space rebuilt from the file.
    :param max_layers: hidden layers of one network in ``net_arch``.
    :param max_critics: ``n_critics``.
    :param max_width: units of one layer (and ``n_quantiles``).
    :param max_pickle_ops: opcodes in the pickles of ``policy.pth`` and ``vecnormalize.pkl``,
        counted by a static scan before unpickling (each opcode can allocate an object; a real
        state dict needs ~30 per tensor).

    >>> ZipLimits(max_parameters=10_000).max_parameters
    10000
    """

    max_file_bytes: int = 1024 * MiB
    max_members: int = 256
    max_data_bytes: int = 4 * MiB
    max_weights_bytes: int = 512 * MiB
    max_pickle_bytes: int = 16 * MiB
    max_compression_ratio: float = 20.0
    ratio_slack_bytes: int = 4 * MiB
    max_parameters: int = 25_000_000
    max_tensors: int = 4096
    max_tensor_elements: int = 25_000_000
    max_space_elements: int = 1_000_000
    max_layers: int = 64
    max_critics: int = 64
    max_width: int = 65_536
    max_pickle_ops: int = 300_000


DEFAULT_LIMITS = ZipLimits()


def printable(text: str) -> str:
    """``text`` with every non-printable character escaped (``\\n``, ``\\x1b``, ``\\u2028``): messages
    and notes quote the file's own strings, which must not add lines or drive the terminal.

    >>> printable("a\\nb\\x1b[31m")
    'a\\\\nb\\\\x1b[31m'
    """
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in text)


def inline_code(value: Any, table_cell: bool = False) -> str:
    """``value`` as markdown inline code that text from an agent file (or its name) cannot close,
    end or use to drive the terminal: :func:`printable`, backticks as quotes, and in a table cell
    pipes escaped.

    >>> inline_code("a`b\\n")
    "`a'b\\\\n`"
    """
    text = printable(str(value)).replace("`", "'")
    return "`" + (text.replace("|", "\\|") if table_cell else text) + "`"


def one_line_errors(function: Callable[..., Any]) -> Callable[..., Any]:
    """Re-raise the :class:`AgentFileError` of ``function`` with its text made :func:`printable`."""

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return function(*args, **kwargs)
        except AgentFileError as err:
            text = str(err)
            if text.isprintable():
                raise
            raise AgentFileError(printable(text), err.exit_code) from None

    return wrapper


def first_line(err: BaseException) -> str:
    """One short line of an exception's text (never torch's multi-line advice)."""
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0][:300]


# --------------------------------------------------------------------------------------------
# The zip
# --------------------------------------------------------------------------------------------
@one_line_errors
def read_agent_zip(path: str | Path, limits: ZipLimits = DEFAULT_LIMITS) -> dict[str, bytes]:
    """Read the members we need from an agent zip, each capped in decompressed size.

    :returns: ``{"data": ..., "policy.pth": ..., ["_stable_baselines3_version": ...]}``.
    :raises AgentFileError: not a zip, truncated, corrupt, oversized, encrypted, missing member.
    """
    return read_agent(Path(path), limits)[0]


def read_agent(path: Path, limits: ZipLimits) -> tuple[dict[str, bytes], str]:
    """The members and the sha256 of the very bytes they were read from (the file is read once)."""
    if path.is_dir():  # a HuggingFace sb3/* download holds the model unzipped in <name>/ too
        raise AgentFileError(f"{path} is a folder (an unzipped model or an rl-zoo run?); pass the agent's .zip")
    if not path.is_file():
        raise AgentFileError(f"agent file not found: {path}")
    if path.stat().st_size > limits.max_file_bytes:
        raise AgentFileError(f"{path}: {path.stat().st_size} bytes exceeds the {limits.max_file_bytes}-byte limit")
    raw = path.read_bytes()
    caps = {
        "data": limits.max_data_bytes,
        "policy.pth": limits.max_weights_bytes,
        "_stable_baselines3_version": 256,
        **dict.fromkeys(VARIABLES_MEMBERS, MAX_VARIABLES_BYTES),
    }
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
                    out[name] = _read_capped(archive, archive.getinfo(name), cap, path, limits)
    except AgentFileError:
        raise
    except (
        zipfile.BadZipFile,
        zipfile.LargeZipFile,
        EOFError,
        zlib.error,
        OSError,
        RuntimeError,
        NotImplementedError,
        ValueError,
        KeyError,
        OverflowError,
    ) as err:
        raise AgentFileError(f"{path}: not a readable agent zip ({first_line(err)})") from None
    for required in ("data", "policy.pth"):
        if required not in out:
            if any(name.endswith("/data.pkl") for name in names):  # torch.save's layout
                raise AgentFileError(
                    f"{path}: a torch.save file (SB3's policy.save()?), not an SB3 agent zip; "
                    "save the whole model with model.save()"
                )
            raise AgentFileError(f"{path}: not an SB3 agent zip (member {required!r} is missing)")
    _check_weight_members(names, path)
    return out, hashlib.sha256(raw).hexdigest()


#: the ``.pth`` members SB3's save writes besides ``policy.pth``: optimizer states (an optimizer's
#: ``load_state_dict`` never touches a weight) and the variables (:data:`VARIABLES_MEMBERS`)
OPTIMIZER_MEMBERS = frozenset(
    {"policy.optimizer.pth", "actor.optimizer.pth", "critic.optimizer.pth", "ent_coef_optimizer.pth"}
)
#: ``pytorch_variables.pth`` (``tensors.pth`` before SB3 0.9): SB3's load writes each entry into the
#: model by name, after the weights (``recursive_setattr(model, name + ".data", value)``)
VARIABLES_MEMBERS = ("pytorch_variables.pth", "tensors.pth")
#: what SB3's algorithms keep there (SAC/TQC: the entropy coefficient, never used to act)
PYTORCH_VARIABLES = frozenset({"log_ent_coef", "ent_coef_tensor"})
#: a genuine variables member is ~1 KB (one scalar tensor)
MAX_VARIABLES_BYTES = 1 * MiB


def _check_weight_members(names: list[str], path: Path) -> None:
    """SB3's ``load`` applies *every* ``.pth`` member (``os.path.splitext`` ext) to the model
    attribute its name says (``actor.pth`` into ``model.actor``): weights other than policy.pth's
    would run where SB3 deploys the file (SB3 then refuses names it does not save; either way
    policy.pth is not what SB3 deploys)."""
    import os

    known = {"policy.pth", *OPTIMIZER_MEMBERS, *VARIABLES_MEMBERS}
    other = next((n for n in names if os.path.splitext(n)[1] == ".pth" and n not in known), None)
    if other is not None:
        raise AgentFileError(
            f"{path}: member {other[:80]!r} holds weights SB3's load applies to the model besides policy.pth "
            f"(it loads every .pth member into the attribute the name says); not an SB3 save, refusing"
        )


def check_pytorch_variables(members: dict[str, bytes], limits: ZipLimits) -> None:
    """Refuse ``pytorch_variables.pth``/``tensors.pth`` entries other than the entropy coefficient.

    SB3's ``load`` sets ``model.<name>.data`` for each entry *after* ``policy.pth`` is loaded: an
    entry named ``policy.actor.mu.bias`` deploys other actions than the weights audited.

    :raises AgentFileError: not a weights-only dict, or an entry SB3 never saves there.
    """
    import torch

    for member in VARIABLES_MEMBERS:
        blob = members.get(member)
        if blob is None:
            continue
        _check_inner_torch_zip(blob, limits, member)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                variables = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - any failure here is a refused/corrupt file
            raise AgentFileError(_weights_refusal(err, member)) from None
        if not isinstance(variables, dict):
            raise AgentFileError(f"{member} does not hold a dict of named variables (SB3's load applies it by name)")
        other = [str(k)[:80] for k in variables if k not in PYTORCH_VARIABLES]
        if other:
            raise AgentFileError(
                f"{member} sets {other[0]!r}, which SB3's load applies to the model after policy.pth "
                f"(SB3 keeps only {', '.join(sorted(PYTORCH_VARIABLES))} there): the deployed policy "
                f"would not be policy.pth's; refusing"
            )


def _read_capped(archive: zipfile.ZipFile, info: zipfile.ZipInfo, cap: int, path: Path, limits: ZipLimits) -> bytes:
    """Decompress one member, stopping as soon as it exceeds its cap (headers may lie)."""
    if info.file_size > cap:
        raise AgentFileError(f"{path}: member {info.filename!r} is {info.file_size} bytes, over the {cap}-byte limit")
    by_ratio = max(limits.ratio_slack_bytes, int(limits.max_compression_ratio * info.compress_size))
    allowed = min(cap, by_ratio)
    if info.file_size > allowed:
        raise AgentFileError(
            f"{path}: member {info.filename!r} expands {info.file_size} bytes from "
            f"{info.compress_size} (over {limits.max_compression_ratio:g}x; a zip bomb?)"
        )
    with archive.open(info) as handle:
        blob = handle.read(allowed + 1)
    if len(blob) > allowed:
        raise AgentFileError(f"{path}: member {info.filename!r} decompresses past the {allowed}-byte limit")
    return blob


# --------------------------------------------------------------------------------------------
# data: bounded JSON
# --------------------------------------------------------------------------------------------
def _bounded_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise AgentFileError(f"agent 'data' holds a {digits}-digit integer (more than {MAX_INT_DIGITS}); refusing")
    return int(text)


def parse_data_json(blob: bytes) -> dict[str, Any]:
    """The ``data`` member as a JSON object (ints bounded, nesting bounded by Python's recursion limit)."""
    collecting = gc.isenabled()
    gc.disable()  # a JSON of a million empty lists makes the cyclic GC quadratic (seconds per load)
    try:
        data = json.loads(blob.decode("utf-8"), parse_int=_bounded_int)
    except (UnicodeDecodeError, ValueError, RecursionError) as err:  # JSONDecodeError is a ValueError
        raise AgentFileError(f"agent 'data' member is not valid JSON ({first_line(err)})") from None
    finally:
        if collecting:
            gc.enable()
    if not isinstance(data, dict):
        raise AgentFileError("agent 'data' member is not a JSON object")
    return data


def readable(data: dict[str, Any]) -> dict[str, Any]:
    """The metadata with every cloudpickle blob removed (safe to show, log or re-serialize)."""
    out = {}
    for key, value in data.items():
        if isinstance(value, dict) and ":serialized:" in value:
            value = {k: v for k, v in value.items() if k != ":serialized:"}
        out[key] = value
    return out


# --------------------------------------------------------------------------------------------
# policy.pth: weights only, tensors checked as metadata before any computation
# --------------------------------------------------------------------------------------------
_UNSUPPORTED_GLOBAL = re.compile(r"Unsupported global[^A-Za-z0-9]*(?:GLOBAL )?([\w.<>]+)")
_UNSUPPORTED_OPCODE = re.compile(r"Unsupported operand (\d+)")


def load_weights(blob: bytes, limits: ZipLimits) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` of policy.pth; a state dict of plain, finite, real tensors."""
    import torch

    records = _check_inner_torch_zip(blob, limits)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch warns about the pickle protocol of crafted files
            state = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any failure here is a refused/corrupt file
        raise AgentFileError(_weights_refusal(err)) from None
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise AgentFileError("policy.pth does not hold a state dict (str -> tensor)")
    if len(state) > limits.max_tensors:
        raise AgentFileError(f"policy.pth holds {len(state)} tensors, over the limit of {limits.max_tensors}")
    for key, tensor in state.items():
        _check_tensor(key, tensor, limits)
    total = sum(tensor.numel() for tensor in state.values())
    if total > 4 * limits.max_parameters:  # views may alias one storage: bound the work below too
        raise AgentFileError(f"policy.pth's tensors hold {total} elements, over 4x the parameter limit")
    if records is not None:
        _check_storages_hold_records(state, records)
    for key, tensor in state.items():  # only now compute on them: each is a dense, bounded float tensor
        if not bool(torch.isfinite(tensor).all()):
            raise AgentFileError(f"policy.pth: weight {key!r} holds NaN or inf")
    return state


@dataclasses.dataclass(frozen=True)
class _Records:
    """What the archive's storage records hold, read (CRC-checked) by Python's zipfile."""

    digests: frozenset
    big_endian: bool


def _storage_bytes(tensor: Any) -> Any:
    """The bytes of the tensor's whole storage as a uint8 numpy *view* (no copy)."""
    import torch

    return torch.empty(0, dtype=torch.uint8).set_(tensor.untyped_storage()).numpy()


def _check_storages_hold_records(state: dict[str, Any], records: _Records) -> None:
    """Every storage torch materialized must hold the bytes of one record of the archive.

    torch's zip reader trusts headers Python's ``zipfile`` ignores: a record whose central-directory
    attributes were altered came back as *uninitialized memory* (other weights on every load, for
    this audit and for SB3's deployment alike), with nothing raised.
    """
    import numpy as np

    seen: set[int] = set()
    for key, tensor in state.items():
        storage = tensor.untyped_storage()
        if storage.data_ptr() in seen or storage.nbytes() == 0:
            continue
        seen.add(storage.data_ptr())
        raw = _storage_bytes(tensor)
        if records.big_endian:  # torch swapped each element to the native order after reading
            raw = raw.view(np.dtype(f"u{tensor.element_size()}")).byteswap()
        if hashlib.sha256(memoryview(raw).cast("B")).digest() not in records.digests:
            raise AgentFileError(
                f"policy.pth: weight {key[:80]!r} is not what the archive stores (torch read other bytes than "
                f"its record holds: altered zip headers?); refusing"
            )


def _weights_refusal(err: BaseException, what: str = "policy.pth") -> str:
    """Our own one line; torch's text advises retrying with the unsafe loader, which we never repeat."""
    match = _UNSUPPORTED_GLOBAL.search(str(err))
    if match:
        return (
            f"{what} is not a weights-only PyTorch state dict: it references {match.group(1)}, "
            f"which plain weights never do (refused; nothing in it was run)"
        )
    match = _UNSUPPORTED_OPCODE.search(str(err))
    if match:
        return (
            f"{what} is not a weights-only PyTorch state dict: it uses pickle opcode {match.group(1)}, "
            f"which torch's weights-only reader does not run (refused; nothing in it was run)"
        )
    lines = [line for line in str(err).splitlines() if line.strip()]
    safe = next(
        (
            line.strip()
            for line in lines
            if "weights_only" not in line and "Weights only" not in line and "trust" not in line
        ),
        type(err).__name__,
    )
    return f"{what} is not a weights-only PyTorch state dict (refused: {safe[:200]})"


#: dtypes a weight may have: real floating point only (complex would slip past a NaN check on
#: its real part and be silently truncated by ``load_state_dict``).
def _real_float_dtypes() -> frozenset:
    import torch

    return frozenset({torch.float16, torch.bfloat16, torch.float32, torch.float64})


def _check_tensor(key: str, tensor: Any, limits: ZipLimits) -> None:
    """Metadata checks only: nothing here reads or materializes the tensor's values."""
    import torch

    what = f"policy.pth: weight {key[:80]!r}"
    if type(tensor) not in (torch.Tensor, torch.nn.Parameter):
        raise AgentFileError(f"{what} is a {type(tensor).__name__}, not a plain tensor")
    if tensor.layout != torch.strided or tensor.is_quantized or tensor.is_nested:
        raise AgentFileError(f"{what} is a {tensor.layout} tensor; weights are dense (strided) tensors")
    if tensor.device.type != "cpu":
        raise AgentFileError(f"{what} is on the {tensor.device.type} device, not materialized weights")
    if tensor.dtype not in _real_float_dtypes():
        raise AgentFileError(f"{what} has dtype {tensor.dtype}; weights are real floating point")
    if tensor.numel() > limits.max_tensor_elements:
        raise AgentFileError(f"{what} has {tensor.numel()} elements, over the limit of {limits.max_tensor_elements}")
    if not tensor.is_contiguous():
        raise AgentFileError(
            f"{what} is a strided or expanded view (strides {tuple(tensor.stride())[:8]}), not a plain weight"
        )
    needed = (tensor.storage_offset() + tensor.numel()) * tensor.element_size()
    if tensor.untyped_storage().nbytes() < needed:
        raise AgentFileError(f"{what} points past its storage")


def storage_elements(tensors: list[Any]) -> int:
    """Elements actually stored behind ``tensors``, each storage counted once (views may alias)."""
    seen: dict[int, int] = {}
    for tensor in tensors:
        storage = tensor.untyped_storage()
        seen[storage.data_ptr()] = max(seen.get(storage.data_ptr(), 0), storage.nbytes() // tensor.element_size())
    return sum(seen.values())


def _check_inner_torch_zip(blob: bytes, limits: ZipLimits, what: str = "policy.pth") -> _Records | None:
    """torch.save writes an uncompressed zip; a compressed one could hide a second zip bomb.

    :returns: the digests of its storage records (``<archive>/data/<key>``), read and CRC-checked
        by Python's zipfile; None for torch's legacy (non-zip) format.
    """
    if not blob.startswith(b"PK"):
        _check_legacy_pickles(blob, limits, what)
        return None
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as inner:
            infos = inner.infolist()
            if len(infos) > limits.max_tensors + 16 or any(i.compress_type != zipfile.ZIP_STORED for i in infos):
                raise AgentFileError(f"{what} is not a plain torch.save archive (compressed or too many entries)")
            if sum(i.file_size for i in infos) > min(limits.max_weights_bytes, len(blob)):
                raise AgentFileError(f"{what} declares more data than it holds")
            pickles = [i for i in infos if i.filename.endswith("/data.pkl") or i.filename == "data.pkl"]
            if len(pickles) != 1:
                raise AgentFileError(f"{what} is not a torch.save archive (no single data.pkl)")
            data_pkl = inner.read(pickles[0])
            prefix = pickles[0].filename[: -len("data.pkl")]
            digests = frozenset(
                hashlib.sha256(inner.read(i)).digest() for i in infos if i.filename.startswith(prefix + "data/")
            )
            order = [i for i in infos if i.filename == prefix + "byteorder"]
            big_endian = bool(order) and inner.read(order[0]).strip() == b"big"
    except AgentFileError:
        raise
    except Exception as err:  # noqa: BLE001 - zipfile raises many types on crafted archives
        raise AgentFileError(f"{what} is a corrupt archive ({type(err).__name__}: {first_line(err)})") from None
    count_pickle_ops(io.BytesIO(data_pkl), limits.max_pickle_ops, what)
    return _Records(digests, big_endian)


def _check_legacy_pickles(blob: bytes, limits: ZipLimits, what: str = "policy.pth") -> None:
    """torch's legacy format is five pickles (magic, protocol, sys info, objects, storage keys)
    followed by raw storage bytes; the pickles are scanned like data.pkl."""
    stream = io.BytesIO(blob)
    budget = limits.max_pickle_ops
    for _ in range(5):
        if stream.tell() >= len(blob):
            return  # fewer pickles than the format has: torch's loader says what is wrong
        budget -= count_pickle_ops(stream, budget, what)


#: the widest integer a pickle may hold (numpy's PCG64 state: 128 bits); Python cannot even print an
#: int past 4300 decimal digits (ValueError), and refusals quote the values they refuse.
MAX_PICKLE_INT_BITS = 1024


def count_pickle_ops(stream: io.BytesIO, max_ops: int, what: str) -> int:
    """Opcodes of the pickle at the stream's position, read statically (``pickletools.genops``
    executes nothing), refusing past ``max_ops``: each opcode may allocate an object, so a small
    file of empty-set opcodes could otherwise expand ~200x in memory. Integers past
    :data:`MAX_PICKLE_INT_BITS` bits are refused too."""
    count = 0
    try:
        for _op, arg, _pos in pickletools.genops(stream):
            count += 1
            if count > max_ops:
                raise AgentFileError(f"{what}: its pickle has more than {max_ops} opcodes; refusing (a memory bomb?)")
            if type(arg) is int and arg.bit_length() > MAX_PICKLE_INT_BITS:
                raise AgentFileError(
                    f"{what}: its pickle holds a {arg.bit_length()}-bit integer (more than {MAX_PICKLE_INT_BITS}); refusing"
                )
    except AgentFileError:
        raise
    except (ValueError, EOFError, UnicodeDecodeError, KeyError, IndexError, OverflowError) as err:
        raise AgentFileError(f"{what}: not a readable pickle ({first_line(err)})") from None
    return count
