"""``sdab bench verify``: the verifier against sampling on the shipped unconstrained pendulum SAC agents.

Per agent, interleaved: the verifier (budget 600 s, it stops when every cell is decided), then
uniform sampling of the domain (θ, θ̇ uniform; states rounded to float32 like the environment's)
for the *same* wall time. Both are counted on the verifier's final partition: the violation cells
the verifier found (confirmed counterexample inside) and how many of those cells sampling hit;
sampled violations inside proved cells must be 0 (a soundness cross-check, reported, not asserted).
The decided share over time is one row per checkpoint. Numbers are recorded, never asserted.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

#: where the shipped agents live in a checkout (the benchmark needs the repository)
AGENTS = Path("reports/agents/pendulum/pendulum-stabilize")
CHECKPOINTS_S = (1, 2, 5, 10, 20, 30, 60, 120, 300, 600)


def _sampling(agent, spec, seconds: float, tree, seed: int) -> dict:
    """Uniform states for ``seconds``; violations located in the verifier's partition."""
    from sdab_verify.verify.network import policy_actions
    from sdab_verify.verify.search import CODES

    rng = np.random.default_rng(seed)
    lo, hi = float(spec.obs_low[2]), float(spec.obs_high[2])
    n = violating = in_proved = 0
    leaves_hit: set[int] = set()
    cells_hit: set[tuple] = set()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        theta, dtheta = rng.uniform(-np.pi, np.pi, 4096), rng.uniform(lo, hi, 4096)
        states = np.stack([np.cos(theta), np.sin(theta), dtheta], 1).astype(np.float32).astype(np.float64)
        actions = policy_actions(agent, states)
        low, high = spec.evaluate_unguarded(states)
        bad = np.any((actions < low) | (actions > high), axis=1)
        n += len(states)
        violating += int(bad.sum())
        if bad.any():
            codes = tree.locate(states[bad])
            in_proved += int(np.sum(codes == CODES["proved"]))
            for leaf in tree.leaf_ids(states[bad]):
                leaves_hit.add(int(leaf))
            for s in states[bad]:  # a grid of the same resolution, for sampling's own region count
                cells_hit.add(tuple(np.floor((s - spec.obs_low) / (spec.obs_high - spec.obs_low) * 64).astype(int)))
    return {
        "samples": n,
        "violating_samples": violating,
        "violations_in_proved_cells": in_proved,
        "leaves_hit": leaves_hit,
        "grid_cells_hit": len(cells_hit),
    }


def _row(agent: str, config: str, wall: float, result, cex_leaves: set[int], sampled: dict | None) -> dict:
    t999 = next((t for t, d in result.history if d >= 0.999), None)
    row = {
        "agent": agent,
        "config": config,
        "wall_s": wall,
        "t_99.9%_s": t999 if t999 is not None else float("nan"),
        "decided": _pct(result.decided_share),
        "proved": _pct(result.shares["proved"]),
        "violating": _pct(result.shares["counterexample"]),
        "unknown": _pct(result.shares["unknown"]),
        "verifier_violation_cells": len(cex_leaves),
        "sampling_hit_cells": "" if sampled is None else len(sampled["leaves_hit"] & cex_leaves),
        "sampling_samples": "" if sampled is None else sampled["samples"],
        "sampling_violating": "" if sampled is None else sampled["violating_samples"],
        "sampling_grid64_cells": "" if sampled is None else sampled["grid_cells_hit"],
        "sampled_violations_in_proved_cells": "" if sampled is None else sampled["violations_in_proved_cells"],
        "marabou_queries": result.stats["marabou_queries"],
    }
    for c in CHECKPOINTS_S:  # decided share vs time, one column per checkpoint
        row[f"decided@{c}s"] = _pct(max((d for t, d in result.history if t <= c), default=0.0))
    return row


def _pct(share: float) -> str:
    return f"{100 * share:.5f} %"


def bench_verify(budget_s: float = 600.0, agents_dir: str | Path = AGENTS) -> dict:
    """Rows: per agent the verifier's shares, time to 99.9 % decided, violation cells vs sampling's."""
    import torch

    from sdab_verify import spec as specs
    from sdab_verify.errors import SdabError
    from sdab_verify.verify.api import verify_agent
    from sdab_verify.verify.search import CODES, Options

    torch.set_num_threads(1)
    spec = specs.load("pendulum-stabilize")
    paths = sorted(Path(agents_dir).glob("sac_none_seed*.zip"))
    if not paths:
        raise SdabError(f"bench verify: no sac_none_seed*.zip under {agents_dir} (run it in the repository)")
    rows: list[dict] = []
    configs = (
        ("IBP+CROWN+Marabou", Options(), True),
        ("no Marabou", Options(), False),
        ("IBP only", Options(crown=False), True),
    )
    for k, path in enumerate(paths):
        for name, options, marabou in configs:  # interleaved per agent: full verifier + sampling, then ablations
            start = time.monotonic()
            result = verify_agent(path, spec, budget_s=budget_s, options=options, marabou=marabou)
            wall = time.monotonic() - start
            tree = result.search.tree
            cex_leaves = {i for i in tree.leaves() if tree.verdict[i] == CODES["counterexample"]}
            sampled = _sampling(result.search.agent, spec, wall, tree, seed=k) if name == configs[0][0] else None
            rows.append(_row(path.name, name, wall, result, cex_leaves, sampled))
    notes = (
        "Verifier (IBP+CROWN, mpmath.iv spec enclosures, Marabou leaves) on pendulum-stabilize's whole domain "
        "(the angle measure: share of theta x theta_dot), budget 600 s, torch 1 thread, 2 shared cores; "
        "then uniform sampling for the same wall time. Violation cells: leaves of the verifier's partition "
        "with a confirmed counterexample; sampling_hit_cells: of those, the ones a violating sample fell in; "
        "sampling_grid64_cells: sampling's own count on a 64^3 grid. Target (issue 15): >= 99.9 % decided "
        "within 10 minutes. decided@Ns: the decided share after N seconds. Ablations (no sampling run): the same "
        "search without Marabou (leaves unknown) and with IBP instead of CROWN."
    )
    return {"rows": rows, "notes": notes}
