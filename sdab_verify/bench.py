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
import math
import os
import platform
import re
import sys
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.atomic import write_text_atomic
from sdab_verify.errors import SdabError
from sdab_verify.vocab import RESCALERS, SIGMAS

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


def _interleaved(
    fns: dict[str, Callable[[], Any]], rounds: int, slice_s: float = 0.002, repeat: int = 5
) -> dict[str, float]:
    """Best seconds per call of each function, the functions taking turns for ``rounds`` rounds;
    each round times ``repeat`` short slices of about ``slice_s`` per function and keeps the best,
    so a burst of load on a shared machine costs one slice, not a whole column."""
    numbers = {}
    for name, fn in fns.items():
        fn()  # warm-up (imports, caches)
        number, seconds = timeit.Timer(fn).autorange()
        numbers[name] = max(1, int(number * slice_s / seconds))
    best: dict[str, float] = {}
    for _ in range(rounds):
        for name, fn in fns.items():
            seconds = min(timeit.Timer(fn).repeat(repeat=repeat, number=numbers[name])) / numbers[name]
            best[name] = min(best.get(name, math.inf), seconds)
    return best


RESCALE_TARGETS = {  # issue 16: ratio to bare numpy, by (batch, backend) -> (lin, pwl, hyp)
    (1, "numpy"): (0.5, 0.5, 0.5),
    (1_000, "numpy"): (0.5, 0.3, 0.3),
    (1_000_000, "numpy"): (1.0, 0.5, 0.5),
    (1_000_000, "torch"): (0.5, 0.5, 0.5),
}


def bench_rescale(batches: tuple[int, ...] = (1, 1_000, 1_000_000), rounds: int = 15) -> dict:
    """Every rescaler vs the bare numpy expression of σ_lin on the same arrays, interleaved, with
    the compiled (numba) block and without it ("numpy only", the same call with
    ``use_compiled(False)``); the kernels' compile time in a fresh process; then the LunarLander-v3
    enforcement wrapper's overhead per step (raw env vs wrapped, interleaved)."""
    import torch

    from sdab_verify.rescale import rescale, use_compiled

    torch.set_num_threads(1)  # like the bare numpy expression: one core
    rows = []
    rng = np.random.default_rng(0)
    for batch in batches:
        x = rng.uniform(-1, 1, batch)
        lo, hi = rng.uniform(-3, -0.5, batch), rng.uniform(0.5, 3, batch)
        a0 = np.zeros(batch)
        tensors = {k: torch.from_numpy(v) for k, v in dict(x=x, lo=lo, hi=hi, a0=a0).items()}
        fns: dict[str, Callable[[], Any]] = {"bare": lambda lo=lo, hi=hi, x=x: lo + (hi - lo) * (x + 1) / 2}
        for backend, args in (("numpy", dict(x=x, lo=lo, hi=hi, a0=a0)), ("torch", tensors)):
            for method in RESCALERS:
                kwargs = {"anchor": args["a0"]} if method in ("pwl", "hyp") else {}
                if method == "clip":
                    kwargs = {"action_low": -3.0, "action_high": 3.0}
                fn = lambda a=args, m=method, k=kwargs: rescale(a["x"], a["lo"], a["hi"], m, **k)
                fns[f"{method}|rescale {backend}"] = fn
                if batch > 4 and method != "clip":  # the compiled block serves batches above 4
                    fns[f"{method}|rescale {backend}, numpy only"] = _without_compiled(fn, use_compiled)
        best = _interleaved(fns, rounds if batch < 100_000 else max(3, rounds // 3))
        bare = best.pop("bare")
        for name, seconds in best.items():
            method, what = name.split("|")
            target = RESCALE_TARGETS.get((batch, what.split()[1]))
            target = "" if target is None or method == "clip" or "only" in what else target[SIGMAS.index(method)]
            rows.append(
                {
                    "what": what,
                    "method": method,
                    "batch": batch,
                    "ratio_to_bare": bare / seconds,
                    "target": target,
                    "us_per_call": seconds * 1e6,
                    "bare_us_per_call": bare * 1e6,
                }
            )
    rows += _compile_seconds()
    rows += _bench_wrapper_overhead()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    notes = (
        f"Load average when it finished: {load:.1f} on {os.cpu_count()} cores. "
        "bare = `low + (high - low) * (x + 1) / 2` in numpy on the same arrays; bounds are per-element "
        "arrays (state-dependent), anchor 0; torch CPU tensors limited to 1 thread, ratio vs bare numpy. "
        "`rescale numpy`: as shipped (blocks above 4 elements through the numba kernels); `numpy only`: "
        "the same call with `use_compiled(False)` (the numpy block, the code before the kernels). "
        f"All functions of one batch take turns for {rounds} rounds (5 at 1e6) of 5 short slices "
        "each, best slice kept. "
        "Compile rows: us_per_call = the first call of each rescaler in a fresh process (lin's also "
        "imports numba), float64 blocks of 1000, no on-disk cache. "
        "Wrapper rows: BoundedActionWrapper with lunar-stabilize (pwl/hyp with anchor_fallback='clip', "
        "as `sdab bench train`) around a replay of 512 recorded LunarLander-v3 observations vs the "
        "replay alone, random normalized actions, interleaved like the rest; us_per_call = the "
        "wrapper's own cost per step (bare_us_per_call: the replay's). "
        "Targets: issue 16 (`target` column; wrapper <= 15 us/step)."
    )
    return {"rows": rows, "notes": notes}


def _without_compiled(fn: Callable[[], Any], use_compiled: Callable[[bool | None], bool]) -> Callable[[], Any]:
    def numpy_only() -> Any:
        previous = use_compiled(False)
        try:
            return fn()
        finally:
            use_compiled(previous)

    return numpy_only


_COMPILE_PROBE = """
import json, sys, time
import numpy as np
from sdab_verify.rescale import rescale
x, lo, hi, a0 = np.linspace(-1, 1, 1000), np.full(1000, -2.0), np.full(1000, 3.0), np.zeros(1000)
seconds = {}
for method in ("lin", "pwl", "hyp"):
    start = time.perf_counter()
    rescale(x, lo, hi, method, anchor=a0)
    seconds[method] = time.perf_counter() - start
print(json.dumps(seconds))
"""


def _compile_seconds() -> list[dict]:
    """First-call seconds of each compiled kernel, in a fresh process (so nothing is compiled yet)."""
    import subprocess

    done = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise SdabError(f"the compile-time probe failed: {done.stderr.strip()[-300:]}")
    return [
        {
            "what": "rescale numba compile, first call" + (" (+ numba import)" if method == "lin" else ""),
            "method": method,
            "batch": 1000,
            "ratio_to_bare": "",
            "target": "",
            "us_per_call": seconds * 1e6,
            "bare_us_per_call": "",
        }
        for method, seconds in json.loads(done.stdout).items()
    ]


def _bench_wrapper_overhead(rounds: int = 15) -> list[dict]:
    """Per-step cost of the enforcement wrapper on LunarLander-v3 (spec lunar-stabilize): the
    wrapper around a replay of 512 recorded observations vs the replay alone, so the env's own
    step time (and its noise) is not in the difference."""
    import gymnasium as gym

    from sdab_verify.spec import load
    from sdab_verify.wrappers import BoundedActionWrapper

    spec = load("lunar-stabilize")
    real = gym.make(spec.env_id, **spec.env_kwargs)
    real.reset(seed=0)
    real.action_space.seed(0)
    observations = []
    for _ in range(512):
        obs, _, terminated, truncated, _ = real.step(real.action_space.sample())
        observations.append(obs)
        if terminated or truncated:
            real.reset()

    class Replay(gym.Env):
        observation_space, action_space = real.observation_space, real.action_space

        def __init__(self) -> None:
            self.t = 0

        def reset(self, *, seed: Any = None, options: Any = None) -> tuple[Any, dict]:
            self.t = 0
            return observations[0], {}

        def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
            self.t = (self.t + 1) % len(observations)
            return observations[self.t], 0.0, False, False, {}

    actions = [a.astype(np.float32) for a in np.random.default_rng(0).uniform(-1, 1, (256, spec.act_dim))]
    envs = {"raw": Replay()}
    for method in SIGMAS:
        envs[method] = BoundedActionWrapper(Replay(), spec, method, None if method == "lin" else "clip")
    fns = {}
    for name, env in envs.items():
        env.reset()
        counter = iter(range(1 << 62))
        fns[name] = lambda env=env, counter=counter: env.step(actions[next(counter) & 255])
    best = _interleaved(fns, rounds)
    real.close()
    return [
        {
            "what": "wrapper overhead per step, LunarLander-v3",
            "method": method,
            "batch": 1,
            "ratio_to_bare": "",
            "target": 15.0,
            "us_per_call": 1e6 * (best[method] - best["raw"]),
            "bare_us_per_call": 1e6 * best["raw"],
        }
        for method in SIGMAS
    ]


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
    section = (
        f"## {target}\n\nMeasured: `sdab bench {target}` on {machine()}.\n"
        f"Versions: {_versions()}.\n\n{result.get('notes', '')}\n\n{markdown_table(result['rows'])}\n"
    )
    text = (
        report.read_text() if report.exists() else "# Benchmarks\n\nRegenerate a section with `sdab bench TARGET`.\n\n"
    )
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
    where.add_argument(
        "--record",
        default=str(REPORT),
        metavar="PATH",
        help="Markdown file whose section for TARGET is replaced (default: %(default)s, "
        "relative to the current directory)",
    )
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
