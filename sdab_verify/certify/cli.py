"""``sdab certify [CONFIG] [--budget N|demo] [--out DIR] [--agents DIR] [--backend process|ray] ...``."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from sdab_verify.atomic import require_writable
from sdab_verify.certify.backends import Interrupted, require_reachable
from sdab_verify.certify.campaign import certify
from sdab_verify.certify.certificate import certificate_paths, write_error
from sdab_verify.certify.config import BACKENDS, DEFAULT_OUT, load_config
from sdab_verify.certify.render import check_line, closing_summary
from sdab_verify.cli import seed as cli_seed
from sdab_verify.errors import SdabError
from sdab_verify.fuzz.harness import RolloutOutcome, events_json, replay_case_data
from sdab_verify.inputs import read_small_text
from sdab_verify.vocab import dumps, json_safe

__all__ = ["add_arguments", "run_cli", "replay_case", "MAX_CASE_BYTES"]

#: the largest counterexample case file replayed (a case holds its states, actions and events: kilobytes
#: to a few megabytes); a device or a FIFO is refused before it is read
MAX_CASE_BYTES = 256 * 1024 * 1024


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``sdab certify`` options."""
    parser.add_argument(
        "config", nargs="?", default=None, help="TOML config (default: the packaged sdab_verify/certify_default.toml)"
    )
    parser.add_argument(
        "--budget",
        default=None,
        help="'demo', a profile of the config, or executed rollout steps, e.g. 1e6 (default: the 'default' profile)",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help=f"where the certificate (DIR/certificate.json, .md, .junit.xml) and the campaign files "
        f"go (default: the config's, else ./{DEFAULT_OUT})",
    )
    parser.add_argument(
        "--agents",
        default=None,
        metavar="DIR",
        help="trained agents, laid out DIR/<env>/<spec>/*.zip: fuzzed as a policy source and "
        "audited (default: none -- the agent source and the audits are skipped)",
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="where fuzz shards and audits run: spawned processes, or Ray (default: process)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --backend ray: 'auto' or a cluster address (default: start a local instance)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes / local Ray CPUs (0 = all cores, 1 = in-process; default: the config's)",
    )
    parser.add_argument("--seed", type=cli_seed, default=None, help="override the config's seed")
    parser.add_argument("--output-dir", default=None, help="campaign files only (overrides --out for them)")
    parser.add_argument(
        "--certificate", default=None, metavar="PREFIX", help="certificate path prefix only (overrides --out for it)"
    )
    parser.add_argument("--json", action="store_true", help="print the certificate JSON on stdout")
    parser.add_argument(
        "--replay", default=None, metavar="CASE.json", help="re-run a saved counterexample; exit 1 if it still fails"
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run the campaign (or a replay); print a summary; return the exit code."""
    if args.replay is not None:  # '' too: an empty path is bad input, not "no replay" (it ran the campaign)
        outcome = replay_case(args.replay)
        print(
            dumps(
                {"failed": outcome.failed, "summary": outcome.summary(), "events": events_json(outcome.events)},
                indent=2,
            )
            if args.json
            else outcome.summary()
        )
        return 1 if outcome.failed else 0
    if args.workers is not None and args.workers < 0:
        raise SdabError(f"--workers must be >= 0, got {args.workers}")
    overrides = {
        "workers": args.workers,
        "seed": args.seed,
        "out": args.out,
        "output_dir": args.output_dir,
        "certificate": args.certificate,
        "agents_dir": args.agents,
        "backend": args.backend,
        "address": args.address,
    }
    prefix = args.certificate or (Path(args.out) / "certificate" if args.out else None)
    try:
        config = load_config(args.config, overrides)
        prefix = config.certificate
        if config.address is not None and config.backend != "ray":
            raise SdabError(f"--address {config.address} needs --backend ray")
        if config.address is not None:
            require_reachable(config.address)  # before the work: ray.init waits minutes on a dead address
        require_writable(config.output_dir, "--output-dir")  # before minutes of evidence
        for part in ("counterexamples", "traces", "hypothesis-db", "audits"):  # a file there: found now, not after
            require_writable(config.output_dir / part, f"--output-dir ({part}/)")
        require_writable(Path(config.certificate).parent, "--certificate")
    except SdabError as err:  # bad input: an earlier run's certificate where this one goes must not stay
        paths = certificate_paths(prefix) if prefix is not None else None  # readable (nothing new is created)
        if paths is not None and paths["json"].exists():
            write_error(paths, {"config": {"source": str(args.config)}}, time.time(), err, 2)
        raise
    try:
        cert = certify(config, budget=args.budget, quiet=args.json)
    except Interrupted as err:
        print(
            f"sdab: interrupted by {err.args[0]}: the workers are stopped; {config.certificate}.json says INCOMPLETE",
            file=sys.stderr,
        )
        return 128 + err.signum
    if args.json:
        print(json.dumps(json_safe(cert.data), indent=2, sort_keys=True, allow_nan=False))
        return cert.exit_code
    required = [c for c in cert.data["checks"] if c["required"]]
    informational = [c for c in cert.data["checks"] if not c["required"]]
    for c in required:
        print(("  " if c["passed"] else "! ") + check_line(c))
    if informational:
        print("informational (recorded, not required):")
        for c in informational:
            print("  i " + check_line(c))
    print()
    print(closing_summary(cert.data))
    verdict = "PASSED" if cert.passed else "FAILED"
    failed = cert.data["summary"]["failed"]
    cpu = sum(cert.data["timing"].get("cpu_seconds", {}).values())
    print(
        f"{verdict}: {len(required) - len(failed)} of {len(required)} required checks passed in "
        f"{cert.data['timing']['seconds']:.0f} s ({cpu:.0f} CPU s); certificate {cert.paths['json']} "
        f"(+ {cert.paths['md'].name}, {cert.paths['junit'].name}); campaign files in {config.output_dir}/"
    )
    return cert.exit_code


def replay_case(path: str | Path, *, record: bool = False) -> RolloutOutcome:
    """Re-run a saved counterexample (``counterexamples/<check>.json``).

    :param path: the case file.
    :param record: keep every executed step.
    :raises SdabError: unreadable or not a case file, or a case that executes no step and does not
        fail (no evidence that it no longer fails; exit code 2).
    """
    text = read_small_text(path, "the counterexample case", MAX_CASE_BYTES)
    path = Path(path)
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as err:
        raise SdabError(f"{path}: not JSON ({type(err).__name__}: {str(err)[:200]})") from None
    if not isinstance(data, dict):
        raise SdabError(f"{path}: not a counterexample case")
    case = data.get("case", data)
    if not isinstance(case, dict):
        raise SdabError(f"{path}: not a counterexample case")
    try:
        outcome = replay_case_data(case, record=record)
    except SdabError as err:
        raise SdabError(f"{path}: {err}", exit_code=err.exit_code) from None
    if not outcome.failed and not outcome.steps:  # "0 steps, no violation" is no evidence that it was fixed
        raise SdabError(f"{path}: the case executed 0 steps: no evidence either way (not a case to replay)")
    return outcome
