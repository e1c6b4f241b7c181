"""The hypothesis search: run a property on drawn cases until a failure (shrunk) or a budget.

:func:`search` wraps hypothesis with a fixed seed, a keyed example database (one namespace per
check in one shared directory; saved failures are replayed first next time) and the local-constant
pool pinned, so the same seed and database give the same examples in any process.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from sdab_verify.errors import SdabError
from sdab_verify.fuzz.harness import RolloutOutcome, guarded

__all__ = ["PropertyFailed", "SearchResult", "search", "keyed_database"]


class PropertyFailed(AssertionError):
    """Raised inside the property so hypothesis shrinks; carries the outcome's summary."""


@dataclass
class SearchResult:
    """One hypothesis run: totals over every executed example, and the shrunk failure if any.

    :param examples: property executions (generation, replay and shrinking).
    :param totals: summed counts of all executions.
    :param case: the minimal failing case (the last failing execution: hypothesis replays the
        shrunk example last), or None.
    :param outcome: its outcome.
    :param note: e.g. a flaky-failure message from hypothesis.
    """

    examples: int
    totals: RolloutOutcome
    case: Any = None
    outcome: RolloutOutcome | None = None
    note: str = ""

    @property
    def failed(self) -> bool:
        return self.case is not None


def search(
    strategy: Any,
    run: Callable[[Any], RolloutOutcome],
    *,
    seed: int = 0,
    max_examples: int = 100,
    database: str | os.PathLike | None = None,
    key: str = "sdab",
    reuse: bool = True,
) -> SearchResult:
    """Run ``run(case)`` on cases drawn from ``strategy`` until a failure (shrunk) or ``max_examples``.

    :param strategy: a hypothesis strategy of cases.
    :param run: returns a :class:`RolloutOutcome`; ``outcome.failed`` fails the property.
    :param seed: hypothesis seed (same seed and database -> same examples).
    :param max_examples: generated examples.
    :param database: a directory for hypothesis's example database (failures are saved there and
        replayed first next time), or None.
    :param key: namespace in the database (one per check).
    :param reuse: replay the database's saved examples first.
    :raises SdabError: bad input discovered by ``run`` (e.g. an unreadable agent file).
    """
    import hypothesis
    from hypothesis import HealthCheck, Phase, Verbosity, given, settings

    totals, failures, fatal = RolloutOutcome(), [], []
    count = [0]

    def prop(case: Any) -> None:
        if fatal:
            raise fatal[0]
        try:
            outcome = guarded(run, case)  # a crash of the rollout is a failure to report, shrunk
        except SdabError as err:
            fatal.append(err)
            raise
        count[0] += 1
        totals.add(outcome)
        if outcome.failed:
            failures.append((case, outcome))
            raise PropertyFailed(outcome.summary())

    phases = [Phase.explicit, Phase.generate, Phase.shrink]
    if reuse and database is not None:
        phases.insert(1, Phase.reuse)
    db = None if database is None else keyed_database(database, key)
    config = settings(
        max_examples=max(1, int(max_examples)),
        database=db,
        deadline=None,
        phases=phases,
        suppress_health_check=list(HealthCheck),
        report_multiple_bugs=False,
        print_blob=False,
        verbosity=Verbosity.quiet,
        derandomize=False,
    )
    # settings outermost: ``hypothesis.seed`` alone would switch the example database off
    test = config(hypothesis.seed(int(seed))(given(strategy)(prop)))
    note = ""
    try:
        with _pinned_hypothesis_constants():
            test()
    except PropertyFailed:
        pass
    except SdabError:
        raise
    except Exception as err:  # noqa: BLE001 - hypothesis' own errors (flaky, unsatisfiable)
        if fatal:
            raise fatal[0] from None
        if not failures:
            raise SdabError(f"the fuzz search itself failed: {type(err).__name__}: {err}", exit_code=1) from None
        note = f"hypothesis: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
    if fatal:
        raise fatal[0]
    case, outcome = failures[-1] if failures else (None, None)
    return SearchResult(count[0], totals, case, outcome, note)


@contextlib.contextmanager
def _pinned_hypothesis_constants() -> Iterator[None]:
    """Generate from the seed alone, not from which modules happen to be imported.

    hypothesis (>= 6.131) mixes numeric literals found in the source of every imported *local*
    module into its draws, so the same seed gives other examples in a process that imported one
    more module (a worker vs the parent, a plugin run vs the CLI). The certificate must be the same
    in any process, so that pool is pinned to empty during a search. This reaches into hypothesis'
    internals; if they move, nothing is patched and ``test_number_of_workers_does_not_change_the_content``
    reports the lost determinism.
    """
    try:
        from hypothesis.internal.conjecture import providers
    except ImportError:  # pragma: no cover - hypothesis reorganized
        yield
        return
    original = getattr(providers, "_get_local_constants", None)
    cache = getattr(providers, "CONSTANTS_CACHE", None)
    if original is None or not hasattr(providers, "Constants"):
        yield
        return
    empty = providers.Constants()
    providers._get_local_constants = lambda: empty
    if cache is not None:
        cache.cache.clear()
    try:
        yield
    finally:
        providers._get_local_constants = original
        if cache is not None:
            cache.cache.clear()


def _keyed_database_class() -> type:
    from hypothesis.database import DirectoryBasedExampleDatabase, ExampleDatabase

    class KeyedDatabase(ExampleDatabase):
        """A directory database whose keys are prefixed with the check's name (checks share the property)."""

        def __init__(self, path: str | os.PathLike, prefix: str) -> None:
            super().__init__()
            self._inner = DirectoryBasedExampleDatabase(str(path))
            self._prefix = hashlib.sha256(prefix.encode()).hexdigest()[:16].encode() + b"."

        def save(self, key: bytes, value: bytes) -> None:
            self._inner.save(self._prefix + key, value)

        def fetch(self, key: bytes) -> Any:
            yield from self._inner.fetch(self._prefix + key)

        def delete(self, key: bytes, value: bytes) -> None:
            self._inner.delete(self._prefix + key, value)

        def move(self, src: bytes, dest: bytes, value: bytes) -> None:
            self._inner.move(self._prefix + src, self._prefix + dest, value)

    return KeyedDatabase


def keyed_database(path: str | os.PathLike, prefix: str) -> Any:
    """hypothesis' directory database at ``path`` with every key prefixed by a hash of ``prefix``."""
    return _keyed_database_class()(path, prefix)
