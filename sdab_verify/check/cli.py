"""``sdab check``: arguments and the command."""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

from sdab_verify.atomic import require_file_location
from sdab_verify.check.core import check, check_all
from sdab_verify.check.fuzz import run_fuzzer
from sdab_verify.check.report import write_report
from sdab_verify.check.results import CheckResult
from sdab_verify.cli import number_in
from sdab_verify.cli import seed as cli_seed
from sdab_verify.errors import SdabError
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED, RESCALERS, UNKNOWN


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sdab check``."""
    parser.add_argument("spec", nargs="?", help="shipped spec name or path/to/spec.py[:NAME]")
    parser.add_argument(
        "--rescale", choices=RESCALERS, default=None, help="obligations for one rescaler (default: all four)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--all", action="store_true", help="check every shipped spec (corrected and as printed) x every rescaler"
    )
    parser.add_argument("--report", metavar="PATH", help="with --all: write the markdown report (atomically)")
    parser.add_argument("--seed", type=cli_seed, default=0, help="falsifier seed")
    parser.add_argument(
        "--no-env",
        action="store_true",
        help="do not compare the spec with gymnasium.make(env_id, **env_kwargs) (for envs not installed)",
    )
    parser.add_argument(
        "--fuzz",
        type=number_in(int, 0, 10**6),
        default=200,
        metavar="N",
        help="with --all --report: also run the soundness fuzzer on N generated specs and record the counts",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``sdab check``; returns the exit code (0 all proved, 1 counterexample/unknown)."""
    if args.all:
        if args.spec:
            raise SdabError("give either SPEC or --all, not both")
        rescalers = (args.rescale,) if args.rescale else RESCALERS
        if args.report is not None:
            require_file_location(args.report, "--report")  # before a minute of proofs
        results = check_all(rescalers=rescalers, seed=args.seed, env=not args.no_env)
        if args.report:
            fuzz = run_fuzzer(args.fuzz, seed=args.seed) if args.fuzz > 0 else None
            write_report(args.report, results, fuzz=fuzz)
        if args.json:
            print(json.dumps([r.to_json() for r in results], indent=2, allow_nan=False))
        else:
            for r in results:
                _print_human(r, r.spec)
            if args.report:
                print(f"report written to {args.report}")
        return max(r.exit_code for r in results)
    if not args.spec:
        raise SdabError("missing SPEC (a shipped name, path/to/spec.py[:NAME]) or --all")
    if args.report is not None:
        raise SdabError("--report needs --all")
    result = check(args.spec, args.rescale, seed=args.seed, env=not args.no_env)
    if args.json:
        print(json.dumps(result.to_json(), indent=2, allow_nan=False))
    else:
        _print_human(result, args.spec)
    return result.exit_code


def replay_hint(spec_ref: str, obs: list[float]) -> str:
    """A shell command that re-evaluates the spec's bounds (and anchor) at ``obs``, exactly.

    ``spec_ref`` is what the user gave (a shipped name or ``path/to/spec.py[:NAME]``; a path is
    made absolute, so the command works from any directory); every number is its ``repr``, and
    the code is quoted for the shell.

    >>> print(replay_hint("pendulum-stabilize", [0.5000000000000001, 0.0, 1.0]))  # doctest: +ELLIPSIS
    python -c 'from sdab_verify.spec import load; s = load("pendulum-stabilize"); ...([[0.5000000000000001, 0.0, 1.0]])...'
    """
    head, sep, tail = spec_ref.rpartition(":")
    path, suffix = (head, sep + tail) if sep and head.endswith(".py") else (spec_ref, "")
    if Path(path).is_file():
        spec_ref = str(Path(path).resolve()) + suffix
    state = "[[" + ", ".join(repr(float(v)) for v in obs) + "]]"
    code = (
        f"from sdab_verify.spec import load; s = load({json.dumps(spec_ref)}); "
        f"lo, hi = s.evaluate_unguarded({state}); a0 = s.anchor_unguarded({state}); "
        'print("a_L", lo[0].tolist(), "a_U", hi[0].tolist(), "anchor", None if a0 is None else a0[0].tolist())'
    )
    return f"python -c {shlex.quote(code)}"


def _print_human(result: CheckResult, spec_ref: str) -> None:
    """Verdicts per obligation; a counterexample's state exactly (``repr``) with a replay command."""
    marks = {PROVED: "proved        ", COUNTEREXAMPLE: "COUNTEREXAMPLE", UNKNOWN: "unknown       "}
    print(f"{result.spec} (rescale {result.rescale}): {result.seconds:.2f} s")
    env = result.environment
    if env.get("compared"):
        print(
            f"  environment {env['env_id']}: action box {env['action_box']}; observation box: {env['observation_box']}"
        )
    elif env:
        print(f"  environment {env.get('env_id')}: {env.get('note')}")
    for o in result.obligations:
        line = f"  {marks[o.verdict]}  {o.name:<28} {o.method}"
        if o.counterexample:
            c = o.counterexample
            obs = ", ".join(f"{k}={float(v)!r}" for k, v in c["obs"].items())
            line += f"\n      at {obs}: {c['violation']} ({c['exact']})"
            line += f"\n      replay: {replay_hint(spec_ref, c.get('obs_vector') or list(c['obs'].values()))}"
        elif o.reason:
            line += f"\n      reason: {o.reason}"
        if o.falsifier:
            line += f"\n      falsifier {o.falsifier} (no float cross-check ran; the verdict is the prover's)"
        print(line)
