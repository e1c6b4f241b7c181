"""Where a campaign's tasks run: in-process, in spawned processes, or on Ray.

Every backend has the same three operations: :meth:`submit` a task (``fn(task) -> dict``, a
module-level function) and get a handle with ``done()`` and ``result()``; :meth:`wait` until one
of some handles is done; and leaving the ``with`` block, which on an exception (an interrupt, a
SIGTERM turned into :class:`Interrupted`) stops every worker at once -- nothing keeps running after
the campaign. Results never depend on the backend: tasks carry their own seeds.

* ``process`` (:class:`ProcessBackend`): a ``concurrent.futures.ProcessPoolExecutor`` of spawned
  processes; ``workers <= 1`` runs tasks right here (what tests that monkeypatch rely on). Workers
  ignore SIGINT (the campaign decides) and, on Linux, die with their parent.
* ``ray`` (:class:`RayBackend`): Ray tasks, on an existing cluster (``address="auto"`` or an
  address) or on a local instance with ``workers`` CPUs started (and shut down) here.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = [
    "Interrupted",
    "make_backend",
    "require_reachable",
    "InProcessBackend",
    "ProcessBackend",
    "RayBackend",
    "stop_on_signals",
]

Task = dict
Fn = Callable[[Task], dict]


class Interrupted(KeyboardInterrupt):
    """The campaign received SIGTERM or SIGINT (``signum`` says which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Turn SIGTERM and SIGINT into :class:`Interrupted` while the block runs (main thread only)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise Interrupted(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class _Done:
    """A finished in-process task, with the two methods of a future the campaign uses (``result``
    raises what the task raised, as a future does)."""

    def __init__(self, value: dict | None, error: Exception | None = None) -> None:
        self._value, self._error = value, error

    def done(self) -> bool:
        return True

    def result(self) -> dict:
        if self._error is not None:
            raise self._error
        return self._value  # type: ignore[return-value]


class InProcessBackend:
    """Runs each task right away, in this process, in submission order."""

    name = "in-process"
    workers = 1

    def submit(self, fn: Fn, task: Task) -> Any:
        try:
            return _Done(fn(task))
        except Exception as err:  # noqa: BLE001 - taken in like a worker's: the campaign names the task
            return _Done(None, err)

    def wait(self, handles: Sequence[Any]) -> None:
        return None

    def __enter__(self) -> InProcessBackend:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None


def _worker_init() -> None:
    """In each worker: leave SIGINT to the campaign; die when the campaign process dies (Linux)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


class ProcessBackend:
    """Spawned worker processes (started on first use, kept for every stage, stopped on exit)."""

    name = "process"

    def __init__(self, workers: int) -> None:
        self.workers = max(1, workers)
        self._pool: Any = None

    def submit(self, fn: Fn, task: Task) -> Any:
        if self._pool is None:
            import concurrent.futures
            import multiprocessing

            self._pool = concurrent.futures.ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init
            )
        return self._pool.submit(fn, task)

    def wait(self, handles: Sequence[Any]) -> None:
        import concurrent.futures

        concurrent.futures.wait([h for h in handles if not h.done()], return_when=concurrent.futures.FIRST_COMPLETED)

    def pids(self) -> list[int]:
        """The worker processes' ids (for tests and diagnostics)."""
        return sorted(getattr(self._pool, "_processes", None) or {}) if self._pool is not None else []

    def __enter__(self) -> ProcessBackend:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if self._pool is None:
            return
        if exc_type is None:
            self._pool.shutdown(wait=True)
            return
        # interrupted or failed: do not wait for running shards -- stop the workers now
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            with contextlib.suppress(Exception):
                p.terminate()
        for p in processes:
            with contextlib.suppress(Exception):
                p.join(5)
                if p.is_alive():
                    p.kill()


class _RayHandle:
    def __init__(self, ref: Any) -> None:
        self.ref = ref

    def done(self) -> bool:
        import ray

        ready, _ = ray.wait([self.ref], timeout=0)
        return bool(ready)

    def result(self) -> dict:
        import ray

        return ray.get(self.ref)


class RayBackend:
    """Ray tasks: ``address`` None starts a local instance with ``workers`` CPUs (on 127.0.0.1).

    :param workers: CPUs of the local instance (ignored on an existing cluster).
    :param address: ``"auto"`` or ``"ray://host:port"`` / ``"host:port"`` of a running cluster.
    """

    name = "ray"

    def __init__(self, workers: int, address: str | None = None) -> None:
        self.workers = max(1, workers)
        self.address = address
        self._started = False
        self._remote: dict[Any, Any] = {}
        self._pending: list[_RayHandle] = []

    def _init(self) -> None:
        import ray

        if ray.is_initialized():
            return
        from pathlib import Path

        import sdab_verify

        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
            "ignore_reinit_error": True,
            # workers import this very source tree (an editable install or a checkout)
            "runtime_env": {"env_vars": {"PYTHONPATH": str(Path(sdab_verify.__file__).resolve().parents[1])}},
        }
        if self.address is None:
            kwargs.update(num_cpus=self.workers, _node_ip_address="127.0.0.1")
        else:
            require_reachable(self.address)  # ray.init retries an address with nothing behind it for minutes
            kwargs["address"] = self.address
        # a local node must register within Ray's fixed 30 s; on a loaded machine it may not: try again
        attempts = 3 if self.address is None else 1
        for attempt in range(attempts):
            try:
                ray.init(**kwargs)
                break
            except Exception as err:  # noqa: BLE001 - ray's errors are many; the user needs one line
                with contextlib.suppress(Exception):
                    ray.shutdown()
                if attempt + 1 < attempts:
                    continue
                from sdab_verify.errors import SdabError

                where = "local instance" if self.address is None else self.address
                first = str(err).splitlines()[0] if str(err) else ""
                raise SdabError(f"cannot start Ray ({where}): {type(err).__name__}: {first}") from None
        self._started = True

    def submit(self, fn: Fn, task: Task) -> Any:
        import ray

        self._init()
        if fn not in self._remote:
            self._remote[fn] = ray.remote(num_cpus=1, max_retries=0)(fn)
        handle = _RayHandle(self._remote[fn].remote(task))
        self._pending.append(handle)
        return handle

    def wait(self, handles: Sequence[Any]) -> None:
        import ray

        refs = [h.ref for h in handles]
        if refs:
            ray.wait(refs, num_returns=1)

    def __enter__(self) -> RayBackend:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if not self._started:
            return
        import ray

        if exc_type is not None:
            for h in self._pending:
                with contextlib.suppress(Exception):
                    ray.cancel(h.ref, force=True)
        if self.address is None:  # our own local instance: stop it (its workers with it)
            ray.shutdown()


def require_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A ``HOST:PORT`` (or ``ray://HOST:PORT``) Ray address must accept a TCP connection within
    ``timeout_s``: with nothing there, ``ray.init`` waited minutes before failing (``auto`` and
    ``local``, which ``ray.init`` documents too, are resolved by Ray itself and not checked here).

    :raises SdabError: not ``HOST:PORT``, or nothing answers there (exit code 2).

    >>> require_reachable("auto")
    """
    import socket

    from sdab_verify.errors import SdabError

    if address in ("auto", "local"):
        return
    where = address.split("://", 1)[-1]
    host, _, port = where.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SdabError(f"--address {address!r}: expected 'auto', 'local' or HOST:PORT (e.g. 10.0.0.5:6379)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as err:
        raise SdabError(f"--address {address}: no Ray cluster answers there ({err.strerror or err})") from None


def make_backend(kind: str, workers: int, address: str | None = None) -> Any:
    """The backend for ``kind`` (``process`` | ``ray``) with ``workers`` workers.

    :param kind: one of :data:`sdab_verify.certify.config.BACKENDS`.
    :param workers: worker processes / local CPUs (``process`` with ``workers <= 1``: in-process).
    :param address: Ray cluster address (``ray`` only).
    """
    if kind == "ray":
        return RayBackend(workers, address)
    return InProcessBackend() if workers <= 1 else ProcessBackend(workers)
