"""Atomic file writes: a report is either the old file or the complete new one, never half.

Write to a temporary file in the same directory, flush and fsync, then ``os.replace`` it over
the target (atomic on POSIX). A process killed mid-write leaves at most a stray ``.tmp`` file.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def require_writable(folder: str | os.PathLike, what: str) -> Path:
    """Check that files can be written in ``folder`` before any work whose output would be lost (a
    rollout, a training run, minutes of proofs): the failure is one line naming ``what`` (the
    option). Creates nothing: a missing folder is judged by its nearest existing ancestor, in which
    the later write creates it.

    :raises SdabError: a file where a folder must be, or a folder that cannot be written (exit 2).
    """
    from sdab_verify.errors import SdabError

    path = Path(folder)
    existing = next((p for p in (path, *path.absolute().parents) if p.exists()), Path("/"))
    if not existing.is_dir():
        raise SdabError(f"{what}: cannot write in {path} ({existing} is not a directory)")
    try:
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".sdab-write-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise SdabError(f"{what}: cannot write in {path} ({err.strerror or err})") from None
    return path


def require_file_location(path: str | os.PathLike, what: str) -> Path:
    """Check, before the work whose output it receives, that ``path`` can take a file: absent or a
    regular file, in a folder that can be written.

    :raises SdabError: an empty path, or a folder, FIFO or device there (an atomic write replaces
        the path, so ``--report /dev/null`` run as root would replace the machine's /dev/null).
    """
    from sdab_verify.errors import SdabError

    if not str(path).strip():
        raise SdabError(f"{what}: an empty path is not a location")
    target = Path(path)
    _refuse_special(target, what)
    require_writable(target.parent, what)
    return target


def _refuse_special(target: Path, what: str) -> None:
    from sdab_verify.errors import SdabError

    if target.exists() and not target.is_file():  # follows links: a link to /dev/null is a device
        kind = "a folder" if target.is_dir() else "not a regular file (a FIFO or a device)"
        raise SdabError(f"{what}: {target} is {kind}; a report is written as a new regular file, never over one")


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Atomically replace ``path`` with ``data``; parent folders are created.

    :raises SdabError: ``path`` is a folder, a FIFO or a device (it is never replaced).
    """
    target = Path(path)
    _refuse_special(target, "cannot write")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; reports are for everyone to read
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return target


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Atomically replace ``path`` with UTF-8 ``text``."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically replace ``path`` with ``obj`` as indented, key-sorted JSON."""
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n")


def save_atomic(path: str | os.PathLike, save: Callable[[Path], Any]) -> Path:
    """Atomically replace ``path`` with what ``save(tmp)`` writes to a temporary path beside it.

    For savers that only take a path (Stable-Baselines3's ``model.save``, ``save_replay_buffer``):
    a process killed mid-save leaves the previous file intact. The temporary name keeps ``path``'s
    suffix, because SB3 appends ``.zip`` / ``.pkl`` to a path without it.
    """
    target = Path(path)
    _refuse_special(target, "cannot write")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=f".tmp{target.suffix}")
    os.close(fd)
    try:
        save(Path(tmp))
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
