"""Building agent files for the tests: payloads, zip surgery, pickle rewriting, early-SB3 (0.x)
layouts and the corpus of hostile files. Everything is generated from code into a given folder."""

from __future__ import annotations

import base64
import importlib.abc
import io
import json
import pickle
import pickletools
import struct
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


# --------------------------------------------------------------------------------------------
# payloads, zip surgery, pickle string rewriting, an import blocker
# --------------------------------------------------------------------------------------------
class Payload:
    """Unpickling this runs code: it writes ``marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('payload ran')",))


def payload_bytes(marker: Path) -> bytes:
    return pickle.dumps(Payload(marker))


def zip_members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def write_zip(path: Path, members: dict[str, bytes], compression: int = zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression=compression) as archive:
        for name, blob in members.items():
            archive.writestr(name, blob)
    return path


def with_data(src: Path, dst: Path, edit: Callable[[dict], dict]) -> Path:
    """Copy an agent zip, passing its data JSON through ``edit(dict) -> dict``."""
    members = zip_members(src)
    members["data"] = json.dumps(edit(json.loads(members["data"]))).encode()
    return write_zip(dst, members, compression=zipfile.ZIP_DEFLATED)


def torch_bytes(obj: Any) -> bytes:
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def state_of(path: Path) -> dict:
    import torch

    return torch.load(io.BytesIO(zip_members(path)["policy.pth"]), weights_only=True)


def with_weights(src: Path, dst: Path, weights: Any) -> Path:
    """Copy an agent zip with ``policy.pth`` replaced (bytes, or an object to torch.save)."""
    members = zip_members(src)
    members["policy.pth"] = weights if isinstance(weights, bytes) else torch_bytes(weights)
    return write_zip(dst, members, compression=zipfile.ZIP_DEFLATED)


def rewrite_pickle_strings(blob: bytes, mapping: dict[str, str]) -> bytes:
    """Rename SHORT_BINUNICODE strings in a pickle (dropping FRAME hints, whose lengths change)."""
    out, last = bytearray(), 0
    for op, arg, pos in pickletools.genops(blob):
        if op.name == "FRAME":
            out += blob[last:pos]
            last = pos + 9
        elif op.name == "SHORT_BINUNICODE" and arg in mapping:
            new = mapping[arg].encode()
            out += blob[last:pos] + b"\x8c" + bytes([len(new)]) + new
            last = pos + 2 + len(arg.encode())
    return bytes(out + blob[last:])


OLD_NAMES = {
    "gymnasium.spaces.box": "gym.spaces.box",
    "gymnasium.spaces.discrete": "gym.spaces.discrete",
    "numpy._core.numeric": "numpy.core.numeric",
    "numpy._core.multiarray": "numpy.core.multiarray",
}


class ImportRecorder(importlib.abc.MetaPathFinder):
    """Records (and blocks) every attempt to import the given top-level packages."""

    def __init__(self, blocked: tuple[str, ...] = ("gym",)) -> None:
        self.blocked = blocked
        self.attempts: list[str] = []

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.blocked:
            self.attempts.append(name)
            raise ImportError(f"{name} is blocked in this test")
        return None


# --------------------------------------------------------------------------------------------
# layouts of older SB3 / gym releases
# --------------------------------------------------------------------------------------------
def old_gym_zip(src: Path, dst: Path, old_net_arch: bool = False) -> Path:
    """SB3 1.x + gym 0.21: pickled spaces reference ``gym``, readable ``shape`` instead of ``_shape``."""
    members = zip_members(src)
    data = json.loads(members["data"])
    _to_old_gym(data)
    if old_net_arch:  # SB3 < 1.8 on-policy format: a list holding one dict
        data["policy_kwargs"]["net_arch"] = [{"pi": [8], "vf": [8]}]
    members["data"] = json.dumps(data).encode()
    members["_stable_baselines3_version"] = b"1.6.2"
    members["system_info.txt"] = b"- OS: Linux\n- Python: 3.8.10\n- Stable-Baselines3: 1.6.2\n- Gym: 0.21.0\n"
    return write_zip(dst, members)


def _to_old_gym(data: dict) -> None:
    for key in ("observation_space", "action_space"):
        entry = data[key]
        blob = base64.b64decode(entry[":serialized:"])
        entry[":serialized:"] = base64.b64encode(rewrite_pickle_strings(blob, OLD_NAMES)).decode()
        entry[":type:"] = entry[":type:"].replace("gymnasium.", "gym.")
        entry["shape"] = entry.pop("_shape")  # gym < 0.21 named it `shape`
        entry["np_random"] = entry.pop("_np_random", None)
        entry.pop("low_repr", None), entry.pop("high_repr", None)


def early_sb3_zip(src: Path, dst: Path) -> Path:
    """The layout of an SB3 0.x zip (as in the RL Zoo's 2020-21 agents), from a current SB3 save.

    No ``_stable_baselines3_version`` or ``system_info.txt`` member; ``device`` stored inside
    ``policy_kwargs``, which (holding a torch.device) is cloudpickled, so its readable fields are
    ``str()`` reprs (``activation_fn`` as ``<class 'torch.nn.modules.activation.ReLU'>``);
    pickled ``gym`` spaces with a readable ``shape``; the torch ``pytorch_variables.pth`` and the
    optimizers beside ``policy.pth``.
    """
    members = zip_members(src)
    data = json.loads(members["data"])
    _to_old_gym(data)
    import torch

    kwargs = data.get("policy_kwargs") or {}
    # the real values, as SB3 0.x pickled them (this file is ours: unpickling it here is safe)
    values = pickle.loads(base64.b64decode(kwargs[":serialized:"])) if ":serialized:" in kwargs else dict(kwargs)
    kwargs = {k: v for k, v in kwargs.items() if not k.startswith(":")}
    readable = {
        k: (f"<class 'torch.nn.modules.activation.{v}'>" if k.endswith("_fn") and "<" not in v else v)
        for k, v in kwargs.items()
    }
    data["policy_kwargs"] = {
        ":type:": "<class 'dict'>",
        ":serialized:": base64.b64encode(pickle.dumps({**values, "device": torch.device("cpu")})).decode(),
        **readable,
        "device": "cpu",
    }
    members["data"] = json.dumps(data).encode()
    for name in ("_stable_baselines3_version", "system_info.txt"):
        members.pop(name, None)
    return write_zip(dst, members, compression=zipfile.ZIP_DEFLATED)


# --------------------------------------------------------------------------------------------
# the hostile corpus: every file here must be refused with one line and exit code 2
# --------------------------------------------------------------------------------------------
def _text_data(src: Path, dst: Path, edit: Callable[[dict], dict], replace: dict[str, str]) -> Path:
    """Like :func:`with_data`, then raw text substitutions (for literals json.dumps cannot write)."""
    members = zip_members(src)
    text = json.dumps(edit(json.loads(members["data"])))
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    members["data"] = text.encode()
    return write_zip(dst, members, compression=zipfile.ZIP_DEFLATED)


def _space(key: str, **fields: Any) -> Callable[[dict], dict]:
    def edit(data: dict) -> dict:
        data[key].update(fields)
        return data

    return edit


def _kwargs(**fields: Any) -> Callable[[dict], dict]:
    def edit(data: dict) -> dict:
        data["policy_kwargs"] = {**(data.get("policy_kwargs") or {}), **fields}
        return data

    return edit


def _set(key: str, value: Any) -> Callable[[dict], dict]:
    def edit(data: dict) -> dict:
        data[key] = value
        return data

    return edit


def _data_cases(sac: Path, folder: Path, markers: Path) -> dict[str, Path]:
    d = {}
    t = folder
    d["int 5000 digits"] = _text_data(sac, t / "int5000.zip", _set("big", 7), {'"big": 7': '"big": ' + "9" * 5000})
    d["shape 5000 digits"] = _text_data(
        sac, t / "shape5000.zip", _space("action_space", _shape=[7]), {"[7]": "[" + "9" * 5000 + "]"}
    )
    d["shape infinity"] = _text_data(sac, t / "shapeinf.zip", _space("action_space", _shape=[7]), {"[7]": "[Infinity]"})
    d["shape nan"] = _text_data(sac, t / "shapenan.zip", _space("observation_space", _shape=[7]), {"[7]": "[NaN]"})
    for label, shape in (
        ("string", ["a"]),
        ("float", [1.5]),
        ("negative", [-1]),
        ("huge", [100_000, 100_000]),
        ("bool", [True]),
        ("20 dims", [1] * 20),
        ("not a list", "1"),
        ("1e300", [1e300]),
    ):
        d[f"shape {label}"] = with_data(sac, t / f"shape-{label}.zip", _space("observation_space", _shape=shape))
    for label, dtype in (("bogus", "bogus"), ("object", "object"), ("number", 32), ("structured", "[('a', '<f4')]")):
        d[f"dtype {label}"] = with_data(sac, t / f"dtype-{label}.zip", _space("action_space", dtype=dtype))
    d["low > high"] = with_data(
        sac, t / "lowhigh.zip", _space("action_space", low="[2.]", high="[-2.]", low_repr="2.0", high_repr="-2.0")
    )
    d["low nan"] = with_data(sac, t / "lownan.zip", _space("action_space", low="[nan]", low_repr="nan"))
    d["bounds string bomb"] = with_data(sac, t / "boundsbomb.zip", _space("observation_space", low="1 " * 1_000_000))
    d["discrete n 1e12"] = with_data(
        sac,
        t / "discrete.zip",
        _space("action_space", **{":type:": "<class 'gymnasium.spaces.discrete.Discrete'>", "n": 10**12, "_shape": []}),
    )
    discrete = {":type:": "<class 'gymnasium.spaces.discrete.Discrete'>", "n": 3, "_shape": [], "dtype": "int64"}
    discrete.update(dict.fromkeys(("low", "high", "bounded_below", "bounded_above", "low_repr", "high_repr")))
    d["pickled box, readable discrete"] = with_data(  # one-hot of 3 = the Box's 3 inputs: the weights fit both
        sac, t / "box-as-discrete.zip", _space("observation_space", **discrete)
    )
    from gymnasium import spaces

    onehot = base64.b64encode(pickle.dumps(spaces.Discrete(3))).decode()  # one-hot of 3 = the Box's 3 inputs
    d["pickled discrete, readable box"] = with_data(
        sac, t / "discrete-as-box.zip", _space("observation_space", **{":serialized:": onehot})
    )
    for label, box in _pickled_boxes().items():  # the readable fields stay Pendulum's [-2, 2]
        serialized = base64.b64encode(pickle.dumps(box)).decode()
        d[label] = with_data(
            sac, t / f"{label.replace(' ', '-')}.zip", _space("action_space", **{":serialized:": serialized})
        )
    d["pickled policy_kwargs nested 100k deep"] = with_data(
        sac, t / "kwargs-deep.zip", _set("policy_kwargs", _deep_kwargs())
    )
    members = zip_members(sac)
    d["nesting bomb"] = write_zip(
        t / "nest.zip", {**members, "data": b"[" * 200_000 + b"]" * 200_000}, zipfile.ZIP_DEFLATED
    )
    d["data not utf-8"] = write_zip(t / "utf.zip", {**members, "data": b"\xff\xfe" + members["data"]})
    d["data ratio bomb"] = write_zip(
        t / "ratio.zip", {**members, "data": b'{"a": "' + b" " * (4 * 2**20 - 16) + b'"}'}, zipfile.ZIP_DEFLATED
    )
    d["data list bomb"] = write_zip(
        t / "lists.zip", {**members, "data": b"[" + b"[]," * 1_390_000 + b"[]]"}, zipfile.ZIP_DEFLATED
    )
    d["data not json"] = write_zip(t / "badjson.zip", {**members, "data": b"{not json"})
    d["data not object"] = write_zip(t / "list.zip", {**members, "data": b"[1, 2]"})
    return d


def _deep_kwargs(depth: int = 100_000) -> dict:
    """A pickled ``policy_kwargs`` of ``{"net_arch": [[[...]]]}``, ``depth`` lists deep (pickle builds
    it without recursion; comparing it recursively with the readable fields would not)."""
    blob = b"\x80\x02}X\x08\x00\x00\x00net_arch" + b"]" * depth + b"a" * (depth - 1) + b"s."
    return {":type:": "<class 'dict'>", ":serialized:": base64.b64encode(blob).decode(), "net_arch": [8]}


def _pickled_boxes() -> dict[str, Any]:
    """gymnasium Boxes for the pickled ``action_space`` blob, each contradicting the readable fields."""
    from gymnasium import spaces

    other = spaces.Box(-1.0, 1.0, (1,), np.float32)
    nan = spaces.Box(-2.0, 2.0, (1,), np.float32)
    nan.low = np.array([np.nan], np.float32)
    huge = spaces.Box(-2.0, 2.0, (1,), np.float32)
    huge._shape = (10**6, 10**6)
    wide = spaces.Box(-2.0, 2.0, (1,), np.float64)
    return {
        "pickled box other bounds": other,
        "pickled box nan": nan,
        "pickled box huge shape": huge,
        "pickled box float64": wide,
    }


def _kwargs_cases(sac: Path, folder: Path) -> dict[str, Path]:
    d = {}
    cases = {
        "net_arch 8192x8192": {"net_arch": [8192, 8192]},
        "net_arch 2000x2000": {"net_arch": [2000, 2000]},
        "net_arch negative": {"net_arch": [-8]},
        "net_arch float": {"net_arch": [8.5]},
        "net_arch 1000 layers": {"net_arch": [8] * 1000},
        "net_arch 1e9": {"net_arch": [10**9]},
        "net_arch bad keys": {"net_arch": {"evil": [8]}},
        "net_arch string": {"net_arch": "big"},
        "n_critics 5000": {"n_critics": 5000},
        "n_critics string": {"n_critics": "2"},
        "n_critics zero": {"n_critics": 0},
        "n_critics bool": {"n_critics": True},
        "use_sde string": {"use_sde": "yes"},
        "sde_net_arch": {"sde_net_arch": [64]},
        "activation string": {"activation_fn": "os.system"},
        "unknown kwarg": {"evil": 1},
    }
    for label, fields in cases.items():
        d[f"kwargs {label}"] = with_data(sac, folder / f"kw-{label}.zip", _kwargs(**fields))
    d["kwargs log_std_init NaN"] = _text_data(sac, folder / "kw-nan.zip", _kwargs(log_std_init=7.25), {"7.25": "NaN"})
    d["kwargs not a mapping"] = with_data(sac, folder / "kw-list.zip", _set("policy_kwargs", [1, 2]))
    d["tqc n_quantiles 1e9"] = with_data(sac, folder / "tqc-q.zip", _tqc_class(n_quantiles=10**9))
    return d


def class_ref(module: str, name: str) -> bytes:
    """A pickle that is one bare global reference (what cloudpickle writes for an importable class)."""

    def string(text: str) -> bytes:
        return b"\x8c" + bytes([len(text)]) + text.encode()

    return b"\x80\x04" + string(module) + string(name) + b"\x93."


def _tqc_class(**fields: Any) -> Callable[[dict], dict]:
    def edit(data: dict) -> dict:
        data["policy_class"] = {
            ":type:": "<class 'abc.ABCMeta'>",
            "__module__": "sb3_contrib.tqc.policies",
            ":serialized:": base64.b64encode(class_ref("sb3_contrib.tqc.policies", "TQCPolicy")).decode(),
        }
        data["policy_kwargs"] = {**(data.get("policy_kwargs") or {}), **fields}
        return data

    return edit


def _class_cases(sac: Path, folder: Path, markers: Path) -> dict[str, Path]:
    import builtins
    import os

    def policy_class(blob: bytes, module: str | None = None) -> Callable[[dict], dict]:
        def edit(data: dict) -> dict:
            data["policy_class"][":serialized:"] = base64.b64encode(blob).decode()
            if module is not None:
                data["policy_class"]["__module__"] = module
            return data

        return edit

    return {
        "class payload": with_data(sac, folder / "cls-payload.zip", policy_class(payload_bytes(markers / "class"))),
        "class os.system": with_data(
            sac, folder / "cls-os.zip", policy_class(pickle.dumps(os.system), os.system.__module__)
        ),
        "class builtins.eval": with_data(
            sac, folder / "cls-eval.zip", policy_class(pickle.dumps(builtins.eval), "builtins")
        ),
        "class missing": with_data(
            sac, folder / "cls-missing.zip", lambda d: {k: v for k, v in d.items() if k != "policy_class"}
        ),
        "class not base64": with_data(
            sac,
            folder / "cls-b64.zip",
            lambda d: {**d, "policy_class": {**d["policy_class"], ":serialized:": "!!not base64!!"}},
        ),
        "class inconsistent": with_data(
            sac,
            folder / "cls-inc.zip",
            lambda d: {**d, "policy_class": {**d["policy_class"], "__module__": "stable_baselines3.td3.policies"}},
        ),
    }


def _weights_cases(sac: Path, td3: Path, folder: Path, markers: Path) -> dict[str, Path]:
    import torch

    state = state_of(sac)
    first = next(iter(state))

    def replaced(tensor: Any) -> dict:
        return {**state, first: tensor}

    live = state[first]
    nan, inf = live.clone(), live.clone()
    nan.view(-1)[0], inf.view(-1)[-1] = float("nan"), float("inf")
    complex_nan = torch.complex(live.clone(), torch.zeros_like(live))
    complex_nan.view(-1)[0] = complex(0.0, float("nan"))
    shared = torch.zeros(25_000)
    d = {
        "weights raw pickle payload": with_weights(sac, folder / "w-pickle.zip", payload_bytes(markers / "pickle")),
        "weights torch.save payload": with_weights(
            sac, folder / "w-torch.zip", {first: Payload(markers / "torchsave")}
        ),
        "weights meta tensor": with_weights(
            sac, folder / "w-meta.zip", replaced(torch.empty(live.shape, device="meta"))
        ),
        "weights sparse": with_weights(sac, folder / "w-sparse.zip", replaced(live.to_sparse())),
        "weights sparse csr": with_weights(sac, folder / "w-csr.zip", replaced(live.to_sparse_csr())),
        "weights complex": with_weights(sac, folder / "w-complex.zip", replaced(live.to(torch.complex64))),
        "weights complex NaN": with_weights(sac, folder / "w-complexnan.zip", replaced(complex_nan)),
        "weights expanded 1e12": with_weights(
            sac, folder / "w-expand.zip", replaced(torch.zeros(1, 1).expand(10**6, 10**6))
        ),
        "weights expanded small": with_weights(sac, folder / "w-expand2.zip", replaced(live[:1].expand(*live.shape))),
        "weights transposed": with_weights(sac, folder / "w-t.zip", replaced(torch.zeros(live.shape[::-1]).t())),
        "weights int": with_weights(sac, folder / "w-int.zip", replaced(live.to(torch.int32))),
        "weights bool": with_weights(sac, folder / "w-bool.zip", replaced(live > 0)),
        "weights quantized": with_weights(
            sac, folder / "w-q.zip", replaced(torch.quantize_per_tensor(live, 0.1, 0, torch.qint8))
        ),
        "weights NaN": with_weights(sac, folder / "w-nan.zip", replaced(nan)),
        "weights inf": with_weights(sac, folder / "w-inf.zip", replaced(inf)),
        "weights aliasing views": with_data(
            with_weights(sac, folder / "w-alias0.zip", {f"k{i}": shared for i in range(3000)}),
            folder / "w-alias.zip",
            _kwargs(net_arch=[1500, 1500]),
        ),
        "weights 5000 tensors": with_weights(
            sac, folder / "w-many.zip", {f"k{i}": torch.zeros(1) for i in range(5000)}
        ),
        "weights other architecture": with_weights(sac, folder / "w-td3.zip", state_of(td3)),
        "weights a list": with_weights(sac, folder / "w-list.zip", list(state.values())),
        "weights nested": with_weights(sac, folder / "w-nested.zip", {"actor": dict(state)}),
        "weights garbage": with_weights(sac, folder / "w-garbage.zip", b"\x00" * 100),
        "weights legacy huge storage": with_weights(sac, folder / "w-legacy.zip", _legacy_huge_storage()),
        "weights zero bomb": with_weights(sac, folder / "w-zeros.zip", {first: torch.zeros(8 * 2**20)}),
        "weights inner deflated": with_weights(sac, folder / "w-inner.zip", _deflated_torch_zip(state)),
        "weights pickle set bomb": with_weights(sac, folder / "w-sets.zip", _set_bomb_torch_zip()),
        "weights legacy set bomb": with_weights(sac, folder / "w-lsets.zip", _set_bomb_pickle()),
        # finite as float64, inf once cast to the float32 policy (the NaN check ran on the float64)
        "weights float64 beyond float32": with_weights(
            sac, folder / "w-f64big.zip", {k: v.double() * (1e300 if k == first else 1) for k, v in state.items()}
        ),
    }
    return d


def _legacy_huge_storage() -> bytes:
    """torch's legacy (pre-1.6) format declaring a 2**40-element storage but holding 8 bytes."""
    import torch

    buffer = io.BytesIO()
    torch.save({"w": torch.zeros(2)}, buffer, _use_new_zipfile_serialization=False)
    blob = buffer.getvalue()
    two = struct.pack("<Q", 2)
    assert two in blob
    return blob.replace(two, struct.pack("<Q", 2**40))


def _set_bomb_pickle(count: int = 4 * 2**20 - 64) -> bytes:
    """A pickle of ~4 M empty-set opcodes: 1 byte each in the file, ~200 bytes each in memory."""
    return b"\x80\x04" + b"\x8f" * count + b"."


def _set_bomb_torch_zip() -> bytes:
    """A torch.save archive whose data.pkl is :func:`_set_bomb_pickle`."""
    import torch

    inner = zipfile.ZipFile(io.BytesIO(torch_bytes({"w": torch.zeros(1)})))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:
        for info in inner.infolist():
            bomb = info.filename.endswith("data.pkl")
            archive.writestr(info.filename, _set_bomb_pickle(4 * 2**20 - 4096) if bomb else inner.read(info))
    return out.getvalue()


def _deflated_torch_zip(state: dict) -> bytes:
    inner = zipfile.ZipFile(io.BytesIO(torch_bytes(state)))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for info in inner.infolist():
            archive.writestr(info.filename, inner.read(info))
    return out.getvalue()


def _zip_cases(sac: Path, folder: Path) -> dict[str, Path]:
    whole = sac.read_bytes()
    members = zip_members(sac)
    d = {
        "empty file": folder / "empty.zip",
        "random bytes": folder / "random.zip",
        "truncated": folder / "truncated.zip",
        "bad crc": folder / "crc.zip",
        "no data": write_zip(folder / "nodata.zip", {k: v for k, v in members.items() if k != "data"}),
        "no policy": write_zip(folder / "nopolicy.zip", {k: v for k, v in members.items() if k != "policy.pth"}),
        "300 members": write_zip(folder / "many.zip", {**members, **{f"x{i}": b"" for i in range(300)}}),
        "version member oversized": write_zip(
            folder / "version.zip", {**members, "_stable_baselines3_version": b"1" * 1000}
        ),
        "encrypted flag": folder / "encrypted.zip",
    }
    d["empty file"].write_bytes(b"")
    d["random bytes"].write_bytes(np.random.default_rng(1).bytes(4096))
    d["truncated"].write_bytes(whole[: len(whole) * 6 // 10])
    d["bad crc"].write_bytes(flip_member_byte(whole, sac, "data"))
    d["encrypted flag"].write_bytes(_encrypted(write_zip(folder / "plain.zip", members).read_bytes()))
    dup = folder / "dup.zip"
    with zipfile.ZipFile(dup, "w") as archive, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, blob in members.items():
            archive.writestr(name, blob)
        archive.writestr("policy.pth", members["policy.pth"])
    d["duplicate member"] = dup
    return d


def flip_member_byte(whole: bytes, path: Path, member: str) -> bytes:
    """The zip's bytes with one byte of ``member``'s data flipped (a CRC mismatch)."""
    blob = bytearray(whole)
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(member)
    name_len, extra_len = struct.unpack("<HH", blob[info.header_offset + 26 : info.header_offset + 30])
    blob[info.header_offset + 30 + name_len + extra_len + 10] ^= 0xFF
    return bytes(blob)


def _encrypted(blob: bytes) -> bytes:
    """Set the 'encrypted' flag bit in every local and central header."""
    out = bytearray(blob)
    for signature, flag_at in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):
        start = 0
        while (start := out.find(signature, start)) >= 0:
            out[start + flag_at] |= 0x01
            start += 4
    return bytes(out)


def hostile_corpus(sac: Path, td3: Path, folder: Path, markers: Path) -> dict[str, Path]:
    """Every crafted agent file: label -> path (each <= 1 MB; payloads would write into ``markers``)."""
    folder.mkdir(parents=True, exist_ok=True)
    markers.mkdir(parents=True, exist_ok=True)
    corpus = {}
    corpus.update(_data_cases(sac, folder, markers))
    corpus.update(_kwargs_cases(sac, folder))
    corpus.update(_class_cases(sac, folder, markers))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch: sparse CSR is beta, quantized tensors are deprecated
        corpus.update(_weights_cases(sac, td3, folder, markers))
    corpus.update(_zip_cases(sac, folder))
    return corpus


def hostile_vecnormalize(folder: Path, markers: Path) -> dict[str, Path]:
    """Crafted ``vecnormalize.pkl`` files (label -> path)."""
    import os

    folder.mkdir(parents=True, exist_ok=True)
    markers.mkdir(parents=True, exist_ok=True)
    files = {
        "vecnormalize payload": payload_bytes(markers / "vecnormalize"),
        "vecnormalize os.system": pickle.dumps(os.system),
        "vecnormalize object array": pickle.dumps(np.array([Payload(markers / "objarray"), 1.0], dtype=object)),
        "vecnormalize truncated": pickle.dumps({"a": np.arange(100.0)})[:50],
        "vecnormalize set bomb": _set_bomb_pickle(),
        "vecnormalize empty return statistics": _vecnormalize_pickle(ret_rms={"mean": np.zeros(0), "var": np.zeros(0)}),
        "vecnormalize clip_obs 10**400": _vecnormalize_pickle(clip_obs=10**400),
        "vecnormalize count 10**400": _vecnormalize_pickle(obs_rms={"count": -(10**400)}),
        "vecnormalize var + epsilon = 0": _vecnormalize_pickle(obs_rms={"var": np.zeros(3)}, epsilon=0.0),
        "vecnormalize negative epsilon": _vecnormalize_pickle(epsilon=-1.0),
        "vecnormalize clip_obs 0": _vecnormalize_pickle(clip_obs=0.0),
    }
    out = {}
    for index, (label, blob) in enumerate(files.items()):
        out[label] = folder / f"vn{index}.pkl"
        out[label].write_bytes(blob)
    return out


def _vecnormalize_pickle(obs_rms: dict | None = None, ret_rms: dict | None = None, **state: Any) -> bytes:
    """A Pendulum ``VecNormalize`` pickle as SB3 writes it, with fields of its state replaced."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    normalizer = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    for stats, fields in ((normalizer.obs_rms, obs_rms), (normalizer.ret_rms, ret_rms)):
        for key, value in (fields or {}).items():
            setattr(stats, key, value)
    for key, value in state.items():
        setattr(normalizer, key, value)
    return pickle.dumps(normalizer)  # VecNormalize.__getstate__ drops the env, as save() does


# -- planted-violation networks (formal verification: audit --formal, certify's verify stage) ----------
#: the planted spike of :func:`planted_sac`: cos(theta) within 1e-4 of X0, rarely visited by rollouts
SPIKE_X0, SPIKE_HALF_WIDTH = 0.123456, 1e-4


def upper_one_spec(tmp_path: Path) -> Path:
    """A spec file (``SPEC``): the pendulum action must stay <= 1 (the spike reaches 1.99)."""
    path = tmp_path / "upper_one.py"
    path.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\n"
        "c, s, w = sp.symbols('cos_theta sin_theta theta_dot', real=True)\n"
        "SPEC = Spec(name='upper-one', env_id='Pendulum-v1', obs=[c, s, w], obs_low=[-1, -1, -8],\n"
        "            obs_high=[1, 1, 8], act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-2)],\n"
        "            upper=[sp.Integer(1)], relations=[c**2 + s**2 - 1])\n"
    )
    return path


def planted_sac(tmp_path: Path, spike: bool) -> Path:
    """A real SB3 SAC on Pendulum ([3, 3]) acting 0 everywhere, or with a 1.99 spike 1e-4 wide."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [3, 3]}, buffer_size=10, device="cpu", seed=0
    )
    l1, l2, mu = model.policy.actor.latent_pi[0], model.policy.actor.latent_pi[2], model.policy.actor.mu
    with torch.no_grad():
        for layer in (l1, l2, mu):
            layer.weight.zero_()
            layer.bias.zero_()
        if spike:  # pre-activation -3 + (6/d) * hat(cos_theta - SPIKE_X0): action 2*tanh(3) = 1.99 at the peak
            d = SPIKE_HALF_WIDTH
            l1.weight[:, 0] = 1.0
            l1.bias.copy_(torch.tensor([-SPIKE_X0 + d, -SPIKE_X0, -SPIKE_X0 - d]))
            l2.weight.copy_(torch.eye(3))
            mu.weight.copy_(torch.tensor([[1.0, -2.0, 1.0]]) * (6 / d))
            mu.bias.fill_(-3.0)
    path = tmp_path / ("spike.zip" if spike else "zero.zip")
    model.save(path)
    return path


def run_capped_child(script: str, request: dict) -> dict:
    """Run ``script`` in a child Python with ``request`` as JSON on stdin and at most 4 GiB of data
    (a runaway allocation fails in the child instead of taking the machine); its stdout's JSON."""
    import resource
    import subprocess
    import sys

    limit = 4 * 1024**3
    child = subprocess.run(
        [sys.executable, "-c", script],
        input=json.dumps(request),
        capture_output=True,
        text=True,
        timeout=600,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_DATA, (limit, limit)),
    )
    assert child.returncode == 0, child.stderr[-2000:]
    return json.loads(child.stdout)
