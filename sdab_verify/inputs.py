"""Bounded reads of the small text files a user names (configs, hyperparameter tables, sidecars).

A size check before reading (``stat().st_size``) does not bound anything: ``/dev/zero``,
``/dev/urandom``, a FIFO or ``/proc`` files report size 0 and never end, and a file can grow between
the check and the read. So the file is read with a cap -- at most ``limit + 1`` bytes are ever
allocated -- and anything longer is refused in one line (exit code 2).

>>> import tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "c.toml"
>>> _ = path.write_text("seed = 1\\n")
>>> read_text_capped(path, 1024, "certify config")
'seed = 1\\n'
>>> read_text_capped("/dev/zero", 1024, "certify config")
Traceback (most recent call last):
...
sdab_verify.errors.SdabError: /dev/zero: the certify config is larger than 1024 bytes (not a certify config?)
"""

from __future__ import annotations

import os

from sdab_verify.errors import SdabError


def read_bytes_capped(path: str | os.PathLike, limit: int, what: str) -> bytes:
    """The bytes of ``path``, refused when it holds more than ``limit`` bytes (only ``limit + 1`` are read).

    :param path: the file (any kind: a regular file, a FIFO, a device).
    :param limit: the most bytes accepted.
    :param what: what the file is, for the message ("campaign file").
    :raises SdabError: missing, unreadable, a directory, or longer than ``limit``.
    """
    try:
        with open(path, "rb") as handle:
            data = handle.read(limit + 1)
    except OSError as err:
        raise SdabError(f"{os.fspath(path)}: cannot read the {what} ({err.strerror or err})") from None
    if len(data) > limit:
        raise SdabError(f"{os.fspath(path)}: the {what} is larger than {limit} bytes (not a {what}?)")
    return data


def read_text_capped(path: str | os.PathLike, limit: int, what: str) -> str:
    """The UTF-8 text of ``path``, read as :func:`read_bytes_capped` reads it.

    :raises SdabError: as :func:`read_bytes_capped`, or not UTF-8 text.
    """
    data = read_bytes_capped(path, limit, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SdabError(f"{os.fspath(path)}: the {what} is not UTF-8 text ({err.reason} at byte {err.start})") from None
