"""Shared test configuration.

Hypothesis profiles (``pytest --hypothesis-profile NAME`` or ``HYPOTHESIS_PROFILE=NAME``):

* ``ci`` (default): hypothesis's default example counts, no per-example deadline (the shared CI and
  development machines are noisy), failing examples printed as a reproducible blob.
* ``thorough``: 20x the examples for every test that does not pin its own ``max_examples``; for a
  nightly job or before a release (``make test-slow`` does not need it).

Tests that state ``@settings(max_examples=N)`` keep N under every profile: their count is part of
what they claim.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile("ci", deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", parent=settings.get_profile("ci"), max_examples=2000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
