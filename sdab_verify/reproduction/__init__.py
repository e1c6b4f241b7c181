"""Paper reproduction: the scripts that regenerate this repository's reports from its trained agents.

This subpackage is *not* the toolkit: nothing in ``sdab_verify`` outside it imports it. It owns

* ``sdab report`` (:mod:`.report`): ``reproduction.md`` and the paper's Figs 3, 5, 6, 8-11, computed from
  what ``sdab train`` left under an agents folder (:mod:`.runs`; which runs count as evidence:
  :mod:`.screening`; :mod:`.rescaler_figures`,
  :mod:`.pendulum`, :mod:`.lunar`, :mod:`.highway_training`), the runs against a campaign grid and the
  reference-implementation settings per curve (:mod:`.settings`), and the paper's statements checked
  one by one (:mod:`.claims`, with the verdict rules in :mod:`.statements`);
* ``sdab highway-report`` (:mod:`.highway_eval`): the highway agents on randomized traffic, crash cases
  and their replay, the diagnosis of a crash, ``highway.md`` (:mod:`.highway_agents`,
  :mod:`.highway_cases`, :mod:`.highway_diagnose`, :mod:`.highway_report`).

Every input and output location is an option of those commands; the defaults (``reports/...``) are
relative to the current directory, so they match this repository's layout when run from its root.
The old import paths :mod:`sdab_verify.report` and :mod:`sdab_verify.highway_eval` re-export these
modules' public names.
"""
