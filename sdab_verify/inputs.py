"""Bounded reads of the small text files a user names (configs, hyperparameter tables, cases).

A size check before reading (``stat().st_size``) bounds nothing: ``/dev/zero`` and ``/dev/urandom``
report size 0 and never end, a FIFO blocks the read forever, and a file can grow between the check
and the read. So only a *regular* file is read (judged on the descriptor, opened non-blocking), and
at most ``limit + 1`` bytes are ever allocated; anything else is refused in one line (exit code 2).

>>> import tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "c.toml"
>>> _ = path.write_text("seed = 1\\n")
>>> read_small_text(path, "the certify config", 1024)
'seed = 1\\n'
>>> read_small_text("/dev/zero", "the certify config", 10)
Traceback (most recent call last):
...
sdab_verify.errors.SdabError: /dev/zero: not a regular file (a character device): cannot be the certify config
"""

from __future__ import annotations

import os
import stat

from sdab_verify.errors import SdabError

__all__ = ["read_small_text"]


def read_small_text(path: str | os.PathLike, what: str, limit: int) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes, read without blocking.

    :param path: the file.
    :param what: what the file is, for the error (``"the certify config"``).
    :param limit: the most bytes accepted.
    :raises SdabError: an empty path, not a regular file, unreadable, too large or not UTF-8 (exit 2).
    """
    if not str(path):
        raise SdabError(f"an empty path cannot be {what}")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise SdabError(f"{path}: cannot read {what} ({err.strerror or err})") from None
    try:
        _require_regular(path, os.fstat(fd).st_mode, what)  # before fdopen, which refuses a folder by fd number
    except SdabError:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as handle:
        try:
            data = handle.read(limit + 1)
        except OSError as err:
            raise SdabError(f"{path}: cannot read {what} ({err.strerror or err})") from None
    if len(data) > limit:  # whatever the size said before the read
        raise SdabError(f"{path}: larger than {limit} bytes; not {what}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SdabError(f"{path}: not a UTF-8 text file ({err.reason} at byte {err.start})") from None


def _require_regular(path: str | os.PathLike, mode: int, what: str) -> None:
    if stat.S_ISREG(mode):
        return
    if stat.S_ISDIR(mode):
        raise SdabError(f"{path}: cannot read {what} (Is a directory)")
    kind = "a FIFO" if stat.S_ISFIFO(mode) else "a character device" if stat.S_ISCHR(mode) else "a special file"
    raise SdabError(f"{path}: not a regular file ({kind}): cannot be {what}")
