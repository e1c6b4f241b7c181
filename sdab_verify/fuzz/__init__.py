"""The fuzz layer: replayable cases, the enforced-and-monitored harness, the hypothesis search.

What it owns:

* :mod:`~sdab_verify.fuzz.cases` -- :class:`RolloutCase`, :class:`StateCase`, :class:`EnvCase`
  and the normalized-action sources (:class:`Policy` and its kinds), JSON round-trippable;
* :mod:`~sdab_verify.fuzz.observations` and :mod:`~sdab_verify.fuzz.families` -- the engines
  behind :mod:`sdab_verify.strategies` (threshold-weighted states; environment parameters and
  initial states);
* :mod:`~sdab_verify.fuzz.harness` -- :func:`run_rollout` / :func:`run_states` under the real
  :class:`~sdab_verify.wrappers.BoundedActionWrapper` and :class:`~sdab_verify.wrappers.BoundsMonitor`;
* :mod:`~sdab_verify.fuzz.search` -- :func:`search` (hypothesis, seeded, keyed example database);
* :mod:`~sdab_verify.fuzz.replay_checks` -- the fields of a saved case, checked before a replay runs it.

Users draw cases with :mod:`sdab_verify.strategies`; :mod:`sdab_verify.certify` runs campaigns
of searches. Nothing here imports :mod:`sdab_verify.certify`.
"""

from sdab_verify.fuzz.cases import EnvCase, Policy, RolloutCase, StateCase
from sdab_verify.fuzz.harness import RolloutOutcome, replay_case_data, run_rollout, run_states
from sdab_verify.fuzz.search import SearchResult, search

__all__ = [
    "EnvCase",
    "Policy",
    "RolloutCase",
    "StateCase",
    "RolloutOutcome",
    "run_rollout",
    "run_states",
    "replay_case_data",
    "SearchResult",
    "search",
]
