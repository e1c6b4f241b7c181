"""The ``sdab`` command: a thin dispatcher.

Each subcommand lives in the module that owns its concern and exposes two functions,
``add_arguments(parser)`` and ``run_cli(args) -> int``; tests call the same public functions
the subcommands call. Modules are imported lazily so ``sdab --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from sdab_verify.errors import SdabError

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "prove": ("sdab_verify.prove", "machine-check the rescalers' proofs and audit the paper's formulas"),
    "check": ("sdab_verify.check", "verify a bound spec for all states: proof or counterexample"),
    "train": ("sdab_verify.train", "train a bounded (or baseline) agent on an environment"),
    "certify": ("sdab_verify.certify", "run the CI safety certification campaign"),
    "audit": ("sdab_verify.audit", "audit a trained agent's actions against a bound spec"),
    "inspect": ("sdab_verify.traces", "open a Rerun trace written by audit or certify"),
    "report": ("sdab_verify.report", "regenerate reports/reproduction.md and its figures from the logs"),
    "highway-report": ("sdab_verify.highway_eval",
                       "evaluate the highway agents on randomized traffic and write reports/highway.md"),
    "bench": ("sdab_verify.bench", "benchmarks measured side by side (rescale, check, train, ...)"),
}


def _available() -> dict[str, tuple[str, str]]:
    found = {}
    for name, (module, help_text) in COMMANDS.items():
        if importlib.util.find_spec(module) is not None:
            found[name] = (module, help_text)
    return found


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; only the ``selected`` subcommand's module is imported (for speed)."""
    parser = argparse.ArgumentParser(
        prog="sdab",
        description="sdab-verify: prove, check, enforce, certify and audit state-dependent action bounds.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in _available().items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        sub_parser.set_defaults(_module=module)
        if name == selected:
            importlib.import_module(module).add_arguments(sub_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    selected = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(selected)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(importlib.import_module(args._module).run_cli(args))
    except SdabError as err:
        print(f"sdab: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("sdab: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
