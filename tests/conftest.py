"""Shared test configuration.

Hypothesis profiles (``pytest --hypothesis-profile NAME`` or ``HYPOTHESIS_PROFILE=NAME``):

* ``dev`` (default outside CI): hypothesis's default example counts, no per-example deadline (the
  shared machines are noisy), failing examples printed as a reproducible blob; random draws, so
  every local run explores new inputs.
* ``ci`` (default where ``CI`` is set): the same, derandomized -- a CI verdict is reproducible and
  does not depend on the draw; the exploration happens in ``dev`` and ``thorough`` runs.
* ``thorough``: 20x the examples for every test that does not pin its own ``max_examples``; for a
  nightly job or before a release (``make test-slow`` does not need it).

Tests that state ``@settings(max_examples=N)`` keep N under every profile: their count is part of
what they claim.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile("dev", deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("ci", parent=settings.get_profile("dev"), derandomize=True)
settings.register_profile("thorough", parent=settings.get_profile("dev"), max_examples=2000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))
