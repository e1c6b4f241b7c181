"""``sdab check``: arguments and the command."""

from __future__ import annotations

import argparse
import json

from sdab_verify.check.core import check, check_all
from sdab_verify.check.fuzz import run_fuzzer
from sdab_verify.check.report import write_report
from sdab_verify.check.results import CheckResult
from sdab_verify.errors import SdabError
from sdab_verify.vocab import RESCALERS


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
    parser.add_argument("--seed", type=int, default=0, help="falsifier seed")
    parser.add_argument(
        "--no-env",
        action="store_true",
        help="do not compare the spec with gymnasium.make(env_id, **env_kwargs) (for envs not installed)",
    )
    parser.add_argument(
        "--fuzz",
        type=int,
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
        results = check_all(rescalers=rescalers, seed=args.seed, env=not args.no_env)
        if args.report:
            fuzz = run_fuzzer(args.fuzz, seed=args.seed) if args.fuzz > 0 else None
            write_report(args.report, results, fuzz=fuzz)
        if args.json:
            print(json.dumps([r.to_json() for r in results], indent=2, allow_nan=False))
        else:
            for r in results:
                _print_human(r)
            if args.report:
                print(f"report written to {args.report}")
        return max(r.exit_code for r in results)
    if not args.spec:
        raise SdabError("missing SPEC (a shipped name, path/to/spec.py[:NAME]) or --all")
    if args.report:
        raise SdabError("--report needs --all")
    result = check(args.spec, args.rescale, seed=args.seed, env=not args.no_env)
    if args.json:
        print(json.dumps(result.to_json(), indent=2, allow_nan=False))
    else:
        _print_human(result)
    return result.exit_code


def _print_human(result: CheckResult) -> None:
    marks = {"proved": "proved        ", "counterexample": "COUNTEREXAMPLE", "unknown": "unknown       "}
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
            obs = ", ".join(f"{k}={v:.6g}" for k, v in c["obs"].items())
            line += f"\n      at {obs}: {c['violation']} ({c['exact']})"
        elif o.reason:
            line += f"\n      reason: {o.reason}"
        print(line)
