"""``sdab campaign CONFIG.toml [--out DIR] [--address auto] ...`` (see ``docs/campaign.md``)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from sdab_verify.campaign.config import load_campaign
from sdab_verify.campaign.run import BACKENDS, run_campaign
from sdab_verify.cli import number_in

DEFAULT_OUT = Path("campaigns-out")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = (
        "exit status: 0 every run finished and every bounded agent's audit passed; 1 a run failed "
        "or is unfinished, or an audit/report found a violation; 2 bad input"
    )
    parser.add_argument("config", help="campaign file (TOML; format in docs/campaign.md)")
    parser.add_argument(
        "--out",
        default=None,
        help=f"campaign folder (default: {DEFAULT_OUT}/<campaign name>, relative to the current "
        "directory); agents/, runs/, audits/, reports/, summary.md go there",
    )
    parser.add_argument(
        "--backend",
        default="ray",
        choices=sorted(BACKENDS),
        help="ray (default): runs are Ray tasks; inprocess: one after the other, no Ray",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join: 'auto' (the one running on this machine) or host:port "
        "(default: start a local Ray instance)",
    )
    parser.add_argument(
        "--num-cpus",
        type=number_in(int, 1, 1 << 16),
        default=None,
        help=f"CPUs of a local Ray instance (default: this machine's, {os.cpu_count()})",
    )
    parser.add_argument(
        "--host",
        default=None,
        choices=("127.0.0.1",),
        help="bind the local Ray instance to loopback only (default: Ray's choice)",
    )
    parser.add_argument(
        "--cpus-per-run",
        type=number_in(float, 1e-3, 1 << 16),
        default=1.0,
        help="Ray CPUs per training run and audit (default 1)",
    )
    parser.add_argument(
        "--nice",
        type=number_in(int, 0, 19),
        default=None,
        help="run training and audits at this niceness (default: unchanged)",
    )
    parser.add_argument(
        "--progress-every",
        type=number_in(float, 0.1, 1e7),
        default=30.0,
        help="seconds between progress lines (default 30)",
    )
    parser.add_argument("--train-only", action="store_true", help="stop after training: no audits, no reports")
    parser.add_argument("--plan", action="store_true", help="print the runs and their states, run nothing")


def run_cli(args: argparse.Namespace) -> int:
    from sdab_verify.errors import SdabError

    campaign = load_campaign(args.config)
    out = Path(args.out) if args.out else DEFAULT_OUT / campaign.name
    if args.plan:
        from sdab_verify.campaign.run import run_state

        for run in campaign.runs:
            state = run_state(run, out.resolve())
            print(f"{state.state:9s} {state.steps:>9,}/{run.steps:,}  {run.key}")
        print(f"{len(campaign.runs)} runs -> {out}")
        return 0
    if args.num_cpus is not None and args.num_cpus < 1:
        raise SdabError("--num-cpus must be >= 1")
    if args.cpus_per_run <= 0 or args.progress_every <= 0:
        raise SdabError("--cpus-per-run and --progress-every must be > 0")
    result = run_campaign(
        campaign,
        out,
        args.backend,
        address=args.address,
        num_cpus=args.num_cpus,
        host=args.host,
        cpus_per_run=args.cpus_per_run,
        nice=args.nice,
        progress_every=args.progress_every,
        train_only=args.train_only,
        echo=lambda line: print(line, flush=True),
    )
    for problem in result.problems:
        print(f"sdab campaign: {problem}", flush=True)
    print(f"summary: {result.out / 'summary.md'}")
    return result.exit_code
