"""The check kinds a certificate holds, in one registry: how each is judged and described.

A check entry is a dict with at least ``name``, ``kind``, ``passed``, ``required``, ``steps``,
``examples``. Its kind says which stage produced it, whether its evidence is *sampled* (executed,
monitored steps: then 0 steps is "no evidence" and fails, and a clean run gets a Clopper-Pearson
bound) or a *decision* (a proof or a counterexample), and how a failure reads in one line.

Adding a kind (e.g. a formal ``verify`` stage) is one :func:`register` call plus the stage that
produces its entries (see :data:`sdab_verify.certify.stages.STAGES`)::

    register(CheckKind("verify", stage="verify", sampled=False, describe=lambda e: e.get("reason", "")))

>>> describe_failure({"kind": "fuzz-states", "steps": 0, "passed": False})
'no evidence: 0 executed steps'
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["CheckKind", "KINDS", "register", "kind_of", "describe_failure", "NO_EVIDENCE"]

NO_EVIDENCE = "no evidence: 0 executed steps"


@dataclass(frozen=True)
class CheckKind:
    """One kind of check.

    :param name: the ``kind`` field of its entries.
    :param stage: the campaign stage that produces it.
    :param sampled: evidence is executed steps (0 steps fails; a clean run gets ``p_upper_95``).
    :param describe: a failing entry -> what failed, in a few words (no trailing period).
    """

    name: str
    stage: str
    sampled: bool
    describe: Callable[[dict], str]


KINDS: dict[str, CheckKind] = {}


def register(kind: CheckKind) -> CheckKind:
    """Add (or replace) a kind in :data:`KINDS`.

    :param kind: the kind.
    """
    KINDS[kind.name] = kind
    return kind


def kind_of(entry: dict) -> CheckKind:
    """The registered kind of ``entry`` (a generic decision kind when unknown)."""
    return KINDS.get(entry["kind"]) or CheckKind(entry["kind"], entry["kind"], False, lambda e: f"{e['name']} failed")


def describe_failure(entry: dict) -> str:
    """What failed in ``entry``: the failure kind and its first detail.

    :param entry: a failing (or informational) check entry.
    """
    kind = kind_of(entry)
    if kind.sampled and not entry.get("steps"):
        why = entry.get("reason")
        text = why if isinstance(why, str) and why.startswith(NO_EVIDENCE) else NO_EVIDENCE
        found = (entry.get("counterexample") or {}).get("summary")  # why nothing ran, e.g. an env that cannot step
        return f"{text}; the first example failed: {found}" if found else text
    return kind.describe(entry)


def _prove(e: dict) -> str:
    return f"not proved: {', '.join(e.get('failed') or [])[:200]}" if e.get("failed") else "the prover failed"


def _check(e: dict) -> str:
    found = e.get("counterexamples") or []
    if not found:
        return "not proved"
    names = sorted({o["obligation"] for o in found})
    verdicts = sorted({o["verdict"] for o in found})
    return f"{' / '.join(verdicts)}: {', '.join(names[:4])}{' ...' if len(names) > 4 else ''}"


def _fuzz(e: dict) -> str:
    ce = e.get("counterexample")
    if ce:
        first = (ce.get("events") or [{}])[0]
        return f"{first.get('kind', 'failure')}: {ce['summary']}"
    return e.get("reason") or "failed"


def _audit(e: dict) -> str:
    mode = e.get("mode") or "?"
    text = f"{e.get('violations', 0)} violating steps of {e.get('steps', 0)}"
    if e.get("max_violation"):
        text += f", largest {e['max_violation']:.3g} outside the bounds"
    return f"{text} ({mode} mode)"


register(CheckKind("prove", "prove", False, _prove))
register(CheckKind("check", "check", False, _check))
register(CheckKind("fuzz-rollouts", "fuzz", True, _fuzz))
register(CheckKind("fuzz-states", "fuzz", True, _fuzz))
register(CheckKind("audit", "audit", True, _audit))
# the pytest plugin: a test requesting sdab_certify that failed, errored or xfailed outside its calls
register(CheckKind("pytest-test", "pytest", False, lambda e: e.get("reason") or "the test did not pass"))
