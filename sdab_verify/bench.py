"""``sdab bench TARGET``: benchmarks that measure side by side in one run and print ratios.

Every target returns ``{"rows": [dict, ...], "notes": str}``; the rows are printed as a table (or
JSON with ``--json``) and recorded in ``reports/bench.md`` under the target's own heading, with the
machine and package versions, replacing only that section. Nothing here is a test: the machines
are shared and noisy, so numbers are recorded, never asserted.
"""
from __future__ import annotations

import argparse
import importlib
import json
import platform
import re
import sys
import timeit
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sdab_verify.atomic import write_text_atomic
from sdab_verify.errors import SdabError

REPORT = Path("reports/bench.md")

#: target -> "module:function" returning {"rows": [...], "notes": str}
TARGETS: dict[str, str] = {
    "rescale": "sdab_verify.bench:bench_rescale",
    "check": "sdab_verify.check:bench_check",
    "train": "sdab_verify.train:bench_train",
    "certify": "sdab_verify.certify:bench_certify",
    "audit": "sdab_verify.audit:bench_audit",
    "highway": "sdab_verify.envs.highway:bench_highway_env",
    "verify": "sdab_verify.verify:bench_verify",
}


def best_seconds(fn: Callable[[], Any], min_total: float = 0.2, repeat: int = 5) -> float:
    """Best per-call time over ``repeat`` rounds, each at least ``min_total`` seconds long."""
    timer = timeit.Timer(fn)
    number, _ = timer.autorange()
    number = max(1, int(number * min_total / 0.2))
    return min(timer.repeat(repeat=repeat, number=number)) / number


def bench_rescale(batches: tuple[int, ...] = (1, 1_000, 1_000_000)) -> dict:
    """Throughput and latency of every rescaler vs the bare numpy expression of σ_lin, same run."""
    import torch

    from sdab_verify.rescale import rescale

    torch.set_num_threads(1)  # like the bare numpy expression: one core
    rows = []
    rng = np.random.default_rng(0)
    for batch in batches:
        x = rng.uniform(-1, 1, batch)
        lo, hi = rng.uniform(-3, -0.5, batch), rng.uniform(0.5, 3, batch)
        a0 = np.zeros(batch)
        bare = best_seconds(lambda: lo + (hi - lo) * (x + 1) / 2)
        tensors = {k: torch.from_numpy(v) for k, v in dict(x=x, lo=lo, hi=hi, a0=a0).items()}
        for backend, args in (("numpy", dict(x=x, lo=lo, hi=hi, a0=a0)), ("torch", tensors)):
            for method in ("lin", "pwl", "hyp", "clip"):
                kwargs = {"anchor": args["a0"]} if method in ("pwl", "hyp") else {}
                if method == "clip":
                    kwargs = {"action_low": -3.0, "action_high": 3.0}
                call = lambda: rescale(args["x"], args["lo"], args["hi"], method, **kwargs)  # noqa: E731
                seconds = best_seconds(call)
                rows.append({
                    "method": method, "backend": backend, "batch": batch,
                    "elements_per_s": batch / seconds, "ratio_to_bare": bare / seconds,
                    "us_per_call": seconds * 1e6, "bare_us_per_call": bare * 1e6,
                })
    notes = ("bare = `low + (high - low) * (x + 1) / 2` in numpy at the same batch, timed in the same run; "
             "bounds are per-element arrays (state-dependent); torch limited to 1 thread. "
             "Targets (issue 2): batch 1e6 ratio >= 0.5 (lin), >= 0.25 (hyp); batch-1 numpy <= 10 us.")
    return {"rows": rows, "notes": notes}


def _versions() -> str:
    names = ["numpy", "torch", "gymnasium", "stable_baselines3", "highway_env", "sympy", "z3", "cvxpy", "rerun"]
    found = []
    for name in names:
        try:
            module = importlib.import_module(name)
        except Exception:  # noqa: BLE001 -- a missing optional package is just not listed
            continue
        version = getattr(module, "__version__", None) or getattr(module, "get_version_string", lambda: "?")()
        found.append(f"{name} {version}")
    return ", ".join(found)


def machine() -> str:
    import os

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.3e}"
    return str(value)


def markdown_table(rows: list[dict]) -> str:
    if not rows:
        return "(no rows)\n"
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def record(target: str, result: dict, report: Path = REPORT) -> Path:
    """Replace the ``## <target>`` section of the report with this run's table (atomically)."""
    section = (f"## {target}\n\nMeasured: `sdab bench {target}` on {machine()}.\n"
               f"Versions: {_versions()}.\n\n{result.get('notes', '')}\n\n{markdown_table(result['rows'])}\n")
    text = report.read_text() if report.exists() else "# Benchmarks\n\nRegenerate a section with `sdab bench TARGET`.\n\n"
    pattern = re.compile(rf"^## {re.escape(target)}\n.*?(?=^## |\Z)", re.S | re.M)
    text = pattern.sub(lambda _: section, text) if pattern.search(text) else text.rstrip("\n") + "\n\n" + section
    return write_text_atomic(report, text)


def run_bench(target: str) -> dict:
    if target not in TARGETS:
        raise SdabError(f"unknown benchmark {target!r}; choose one of {', '.join(TARGETS)}")
    module, func = TARGETS[target].split(":")
    try:
        fn = getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError) as err:
        raise SdabError(f"benchmark {target!r} is not available in this build ({err})") from err
    return fn()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", choices=sorted(TARGETS), help="what to benchmark")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--record", default=str(REPORT), metavar="PATH",
                       help="Markdown file whose section for TARGET is replaced (default: %(default)s, "
                            "relative to the current directory)")
    where.add_argument("--no-record", action="store_true", help="print only, record nowhere")


def run_cli(args: argparse.Namespace) -> int:
    result = run_bench(args.target)
    if not args.no_record:
        path = record(args.target, result, Path(args.record))
        print(f"recorded in {path}", file=sys.stderr)
    if args.json:
        print(json.dumps({"rows": result["rows"]}, indent=2))
    else:
        print(result.get("notes", ""))
        print(markdown_table(result["rows"]))
    return 0
