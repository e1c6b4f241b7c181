"""``sdab verify AGENT --spec SPEC [--budget S] [--out DIR] [--enforce R]``: the command line."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

from sdab_verify.atomic import require_writable
from sdab_verify.cli import number_in
from sdab_verify.cli import seed as cli_seed
from sdab_verify.errors import SdabError
from sdab_verify.vocab import RESCALERS

#: default output folder, relative to the current directory
DEFAULT_OUT = Path("verify-out")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``sdab verify``."""
    from sdab_verify.verify.search import Options

    d = Options()
    parser.add_argument("agent", help="agent .zip (SB3 SAC/TD3/DDPG or sdab-verify bsac/btd3)")
    parser.add_argument("--spec", required=True, help="bound spec: shipped name or path/to/spec.py[:NAME]")
    parser.add_argument(
        "--budget",
        type=number_in(float, 1e-3, 1e7),
        default=d.budget_s,
        metavar="SECONDS",
        help=f"wall-clock budget of the search (default {d.budget_s:.0f})",
    )
    parser.add_argument(
        "--out",
        default=str(DEFAULT_OUT),
        metavar="DIR",
        help=f"output folder: verify.json, verify.md, regions.png, verify.rrd (default ./{DEFAULT_OUT})",
    )
    parser.add_argument(
        "--enforce",
        default=None,
        choices=RESCALERS,
        help="the agent runs behind this rescaler: the bound holds by construction (cited), "
        "verify that the actor is finite on the domain",
    )
    parser.add_argument(
        "--anchor-fallback",
        default=None,
        choices=["clip"],
        help="with --enforce pwl|hyp: the agent runs with the wrapper's anchor fallback (an infeasible "
        "anchor moved into [a_L, a_U]): the anchor obligations are the fallback's business",
    )
    parser.add_argument(
        "--relation-tol",
        type=number_in(float, 0.0, 1.0),
        default=d.relation_tol,
        help=f"a state satisfies a relation r when |r(s)| <= this (default {d.relation_tol:g})",
    )
    parser.add_argument(
        "--min-width",
        type=number_in(float, 1e-12, 1.0),
        default=d.min_width,
        help=f"leaf cell size as a fraction of the domain width (default {d.min_width:g})",
    )
    parser.add_argument(
        "--resolution",
        type=number_in(float, 1e-12, 1.0),
        default=d.resolution,
        help=f"counterexample cells are refined down to this fraction (default {d.resolution:g})",
    )
    parser.add_argument(
        "--leaf-timeout",
        type=number_in(float, 1e-3, 1e7),
        default=d.leaf_timeout_s,
        help=f"Marabou timeout per leaf query in seconds (default {d.leaf_timeout_s:g})",
    )
    parser.add_argument(
        "--vecnormalize",
        default=None,
        metavar="PKL",
        help="the agent's rl-zoo vecnormalize.pkl (default: found beside the agent in rl-zoo's or HuggingFace's "
        "layout); verified as the agent runs it: the normalization in front of the network",
    )
    parser.add_argument("--no-marabou", action="store_true", help="bound propagation only (leaves stay unknown)")
    parser.add_argument("--no-png", action="store_true", help="do not write regions.png")
    parser.add_argument("--no-rrd", action="store_true", help="do not write verify.rrd")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print verify.json to stdout")
    parser.add_argument("--seed", type=cli_seed, default=0, help="seed of the random candidate states (default 0)")


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise SdabError(f"verify: {name} must be a positive finite number, got {value!r}")
    return float(value)


def run_cli(args: argparse.Namespace) -> int:
    """Run the verification; exit 0 all proved, 1 counterexample or unknown left, 2 bad input.

    An earlier run's files in ``--out`` are replaced by an ``unknown`` marker when the run starts,
    and again, with the reason, when it ends without a result (bad input, an internal error, an
    interrupt): the last "proved" never stays readable. ``verify.json`` is written last.
    """
    import time

    from sdab_verify.verify.output import retract

    if not str(args.out).strip():  # '' was the current directory: verify.json and 3 more files in it
        raise SdabError("--out: an empty path is not a location")
    out = require_writable(args.out, "--out")
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    retract(out, f"sdab verify started at {started} and has not finished (or was killed): not a result")
    try:
        code, failure = _run(args)
    except BaseException as err:
        retract(out, "interrupted" if isinstance(err, KeyboardInterrupt) else _first_line(err))
        raise
    if failure is not None:
        retract(out, failure)
    return code


def _first_line(err: BaseException) -> str:
    text = str(err) if isinstance(err, SdabError) else f"{type(err).__name__}: {err}"
    return (text.splitlines() or [type(err).__name__])[0][:300]


def _run(args: argparse.Namespace) -> tuple[int, str | None]:
    """The exit code, and why there is no result (None: a result was written)."""
    from sdab_verify import spec as specs
    from sdab_verify.verify.api import verify_agent
    from sdab_verify.verify.output import summary_markdown, write_all
    from sdab_verify.verify.search import Options
    from sdab_verify.vocab import dumps

    options = Options(
        relation_tol=_positive("--relation-tol", args.relation_tol),
        min_width=_positive("--min-width", args.min_width),
        resolution=_positive("--resolution", args.resolution),
        leaf_timeout_s=_positive("--leaf-timeout", args.leaf_timeout),
        seed=args.seed,
    )
    budget = _positive("--budget", args.budget)
    if not Path(args.agent).is_file():
        raise SdabError(f"verify: agent file {args.agent} not found")
    spec = specs.load(args.spec)
    bar = None if args.no_progress else _ProgressBar()
    try:
        result, failure = _verify_or_unknown(
            verify_agent,
            args.agent,
            spec,
            budget_s=budget,
            enforce=args.enforce,
            anchor_fallback=args.anchor_fallback,
            options=dataclasses.replace(options, budget_s=budget),
            marabou=not args.no_marabou,
            on_progress=None if bar is None else bar.update,
            vecnormalize=args.vecnormalize,
        )
    finally:
        if bar is not None:
            bar.close()
    if result is None:
        return 1, f"internal error ({failure}); nothing was proved"
    paths = write_all(result, spec, Path(args.out), png=not args.no_png, rrd=not args.no_rrd)
    if args.json:
        print(dumps(result.to_json(), indent=2, sort_keys=True))
    else:
        print(summary_markdown(result) + "\nwritten: " + ", ".join(paths.values()))
    return result.exit_code, None


def _verify_or_unknown(verify_agent: Any, *args: Any, **kwargs: Any) -> tuple[Any, str | None]:
    """``(verify_agent(...), None)``; a failure that is not bad input is "unknown" (exit 1) with one
    line on stderr, never a traceback (nothing is proved): ``(None, the line)``."""
    try:
        return verify_agent(*args, **kwargs), None
    except SdabError:
        raise
    except Exception as err:  # noqa: BLE001
        line = _first_line(err)
        print(f"verify: unknown -- internal error ({line}); nothing was proved", file=sys.stderr)
        return None, line


class _ProgressBar:
    """tqdm bar on stderr: the decided share of the domain (1e-5 steps)."""

    def __init__(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=100_000,
            desc="decided",
            file=sys.stderr,
            leave=True,
            mininterval=0.5,
            bar_format="{desc}: {percentage:7.3f}% of the domain |{bar}| {elapsed}",
        )

    def update(self, elapsed: float, share: float) -> None:
        self.bar.update(int(100_000 * min(max(share, 0.0), 1.0)) - self.bar.n)

    def close(self) -> None:
        self.bar.close()
