"""Silence native libraries that print to file descriptor 1 (cvxpy's solvers, Marabou's C++ core).

Python's ``sys.stdout`` redirection cannot reach C/C++ code, so the descriptor itself is pointed at
``/dev/null`` for the duration and restored afterwards (progress bars and ``--json`` output stay clean).

>>> import os
>>> with silenced_stdout():
...     written = os.write(1, b"chatter of a native library: not shown")
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def silenced_stdout() -> Iterator[None]:
    """Point file descriptor 1 at /dev/null inside the block (a no-op where fd 1 cannot be duplicated)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
