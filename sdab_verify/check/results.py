"""Verdicts: one obligation's result and one spec x rescaler's result (JSON shapes of ``sdab check --json``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from sdab_verify.vocab import PROVED, json_safe


@dataclass
class ObligationResult:
    """One obligation's verdict.

    :param name: e.g. ``non-empty[0]``.
    :param verdict: ``proved`` | ``counterexample`` | ``unknown``.
    :param method: how the verdict was reached (e.g. ``lp+exact-dual``).
    :param counterexample: the violating state and the evaluated bounds, or None.
    :param reason: why the verdict is ``unknown`` (or a note on a proof/counterexample).
    :param falsifier: None when the falsifier ran (or was not asked to); ``"failed: <reason>"`` when
        it crashed, so this obligation's float cross-check did not run (the verdict is the prover's).
    """

    name: str
    verdict: str
    method: str
    counterexample: dict | None = None
    reason: str | None = None
    regions: int = 0
    seconds: float = 0.0
    falsifier: str | None = None

    def to_json(self) -> dict:
        out = {"name": self.name, "verdict": self.verdict, "counterexample": self.counterexample, "method": self.method}
        if self.reason:
            out["reason"] = self.reason
        out["regions"] = self.regions
        if self.falsifier:
            out["falsifier"] = self.falsifier
        return out


@dataclass
class CheckResult:
    """All obligations of one spec for one rescaler (or all of them)."""

    spec: str
    rescale: str
    obligations: list[ObligationResult]
    seconds: float
    content_hash: str = ""
    #: how the spec relates to its installed environment (:mod:`sdab_verify.check.environment`)
    environment: dict = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return 0 if all(o.verdict == PROVED for o in self.obligations) else 1

    @property
    def proved(self) -> bool:
        return self.exit_code == 0

    def verdict(self, name: str) -> ObligationResult:
        for o in self.obligations:
            if o.name == name:
                return o
        raise KeyError(name)

    def to_json(self) -> dict:
        """The JSON of ``sdab check --json`` (non-finite numbers as the strings "nan", "inf")."""
        return json_safe(
            {
                "spec": self.spec,
                "rescale": self.rescale,
                "obligations": [o.to_json() for o in self.obligations],
                "seconds": round(self.seconds, 4),
                "environment": self.environment,
            }
        )
