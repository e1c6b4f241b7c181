"""Formal verification of a policy network against a state-dependent bound spec (``sdab verify``).

This subpackage owns the verifier: :mod:`.network` (the actor as layers), :mod:`.propagate`
(sound IBP/CROWN bounds of the float32 network), :mod:`.spec_bounds` (``mpmath.iv`` enclosures
of a_L, a_U and the relations), :mod:`.marabou` (leaf queries), :mod:`.search` (branch and
bound), :mod:`.api` (:func:`verify_agent`, :class:`VerifyResult`), :mod:`.output` (JSON, PNG,
Rerun), :mod:`.command` (the CLI) and :mod:`.bench` (``sdab bench verify``). Reference:
docs/verify.md.
"""

from sdab_verify.verify.api import SCHEMA, VerifyResult, verify_agent
from sdab_verify.verify.command import add_arguments, run_cli
from sdab_verify.verify.search import Options

__all__ = ["verify_agent", "VerifyResult", "Options", "SCHEMA", "add_arguments", "run_cli", "bench_verify"]


def bench_verify(*args, **kwargs):  # noqa: ANN002, ANN003 -- thin lazy alias for sdab bench
    """``sdab bench verify`` (see :func:`sdab_verify.verify.bench.bench_verify`)."""
    from sdab_verify.verify.bench import bench_verify as run

    return run(*args, **kwargs)
