"""The ``sdab`` command: a thin dispatcher.

Each subcommand lives in the module that owns its concern and exposes two functions,
``add_arguments(parser)`` and ``run_cli(args) -> int``; tests call the same public functions
the subcommands call. Modules are imported lazily so ``sdab --help`` stays fast. A new subcommand
is one line in :data:`COMMANDS`.

Conventions for every subcommand (applied here, so no module has to): ``--help`` shows each option's
default (:class:`DefaultsHelpFormatter`); a usage error is one line on stderr and exit code 2
(:class:`OneLineErrorParser`), like an :class:`~sdab_verify.errors.SdabError`; ``sdab --version``.

>>> parser = build_parser("bench")
>>> parser.prog
'sdab'
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from sdab_verify import __version__
from sdab_verify.errors import SdabError

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "prove": ("sdab_verify.prove", "machine-check the rescalers' proofs and audit the paper's formulas"),
    "check": ("sdab_verify.check", "verify a bound spec for all states: proof or counterexample"),
    "train": ("sdab_verify.train", "train a bounded (or baseline) agent on an environment"),
    "certify": ("sdab_verify.certify", "run the CI safety certification campaign"),
    "audit": ("sdab_verify.audit", "audit a trained agent's actions against a bound spec"),
    "inspect": ("sdab_verify.traces", "open a Rerun trace written by audit or certify"),
    "report": (
        "sdab_verify.reproduction.report",
        "paper reproduction: write the reproduction report and its figures from the agents' logs",
    ),
    "highway-report": (
        "sdab_verify.reproduction.highway_eval",
        "paper reproduction: evaluate the highway agents on randomized traffic, write the report",
    ),
    "verify": (
        "sdab_verify.verify",
        "formally verify a policy network against a bound spec: proved / counterexample / unknown regions",
    ),
    "campaign": ("sdab_verify.campaign.cli", "run a grid of training runs (on Ray), then audits and reports"),
    "bench": ("sdab_verify.bench", "benchmarks measured side by side (rescale, check, train, ...)"),
}


def _available() -> dict[str, tuple[str, str]]:
    found = {}
    for name, (module, help_text) in COMMANDS.items():
        try:
            present = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:  # its parent package is not installed in this build
            present = False
        if present:
            found[name] = (module, help_text)
    return found


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to an option's help unless the help already states its default.

    Nothing is appended where there is no value to show: flags (default False), options whose
    default is None ("not set") or empty, and required positionals. An option without help text
    still gets its default shown.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not _default_worth_showing(action) or "%(default)" in text or "default" in text.lower():
            return action.help
        return f"{text} (default: %(default)s)"


def _default_worth_showing(action: argparse.Action) -> bool:
    default = action.default
    nothing_to_show = (
        default is None
        or default is False
        or default is argparse.SUPPRESS
        or (isinstance(default, (list, tuple, dict)) and not default)
    )
    positional_required = not action.option_strings and action.nargs not in ("?", "*")
    return not (nothing_to_show or positional_required)


#: the seeds every subcommand accepts: what numpy's legacy seeding, SB3 and gymnasium all take
SEED_RANGE = (0, 2**32 - 1)


def seed(text: str) -> int:
    """argparse ``type=`` for a ``--seed`` option: an integer in :data:`SEED_RANGE`.

    :param text: the option's value as typed.

    >>> seed("7")
    7
    """
    try:
        return check_seed(int(text))
    except (ValueError, SdabError) as err:
        message = str(err) if isinstance(err, SdabError) else f"expected an integer seed, got {text!r}"
        raise argparse.ArgumentTypeError(message) from None


def check_seed(value: int) -> int:
    """Return ``value`` if it is a seed in :data:`SEED_RANGE`, else raise :class:`SdabError`.

    :param value: a seed given to the Python API or on the command line.
    """
    if not is_seed(value):
        raise SdabError(f"seed must be an integer in [0, 2**32 - 1], got {value!r}")
    return value


def is_seed(value: object) -> bool:
    """Whether ``value`` is an integer (not a bool) in :data:`SEED_RANGE`: the one seed rule of
    the CLI, the Python API and the certify / campaign files.

    >>> is_seed(0), is_seed(-1), is_seed(True), is_seed(2**32)
    (True, False, False, False)
    """
    low, high = SEED_RANGE
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def number_in(kind: type, low: float, high: float) -> Callable[[str], Any]:
    """argparse ``type=`` for a count or an amount in [``low``, ``high``]: NaN, ±inf and values past
    any real run (10**20 episodes, a budget of 10**300 s) are usage errors, not requests that run
    for ever or overflow later.

    :param kind: ``int`` or ``float``.
    :param low: the smallest value accepted.
    :param high: the largest value accepted.

    >>> number_in(int, 1, 10**6)("10")
    10
    """

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
            ) from None
        if not low <= value <= high:  # NaN fails both comparisons
            raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}], got {text!r}")
        return value

    parse.__name__ = f"bounded_{kind.__name__}"
    return parse


class OneLineErrorParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr and exit code 2 (no usage dump)."""

    def error(self, message: str) -> NoReturn:
        """:param message: argparse's description of what is wrong with the command line."""
        first = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {first} (see `{self.prog} --help`)\n")


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; only the ``selected`` subcommand's module is imported (for speed).

    :param selected: the subcommand whose options are added (None: only the list of subcommands).
    """
    parser = OneLineErrorParser(
        prog="sdab",
        formatter_class=DefaultsHelpFormatter,
        description="sdab-verify: prove, check, enforce, certify and audit state-dependent action bounds.",
    )
    parser.add_argument(
        "--version", action="version", version=f"sdab-verify {__version__}", help="print the version and exit"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    for name, (module, help_text) in _available().items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text, formatter_class=DefaultsHelpFormatter)
        sub_parser.set_defaults(_module=module)
        if name == selected:
            importlib.import_module(module).add_arguments(sub_parser)
            _give_every_option_help(sub_parser)
    return parser


def _give_every_option_help(parser: argparse.ArgumentParser) -> None:
    """argparse prints nothing for an option without help; give it one so its default is shown."""
    for action in parser._actions:
        if action.help is None and action.option_strings and _default_worth_showing(action):
            action.help = "(default: %(default)s)"


def main(argv: list[str] | None = None) -> int:
    """Run ``sdab`` with ``argv`` (default: ``sys.argv[1:]``); return the exit code.

    :param argv: the command line without the program name.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    selected = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(selected)
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help, --version or a usage error: argparse has printed what to say
        return stop.code if isinstance(stop.code, int) else 0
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
    except OSError as err:  # a location that cannot be read or written (disk full, a file as folder, ...)
        where = f"{err.filename}: " if err.filename else ""
        print(f"sdab: error: {where}{err.strerror or err} (an input or output location)", file=sys.stderr)
        return 2
    except (RecursionError, MemoryError) as err:  # an input nested or sized past what a parser can hold
        what = "nested too deeply" if isinstance(err, RecursionError) else "too large for memory"
        print(f"sdab: error: {args.command}: an input is {what} ({type(err).__name__})", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
