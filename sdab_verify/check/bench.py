"""``sdab bench check``: checker time per shipped spec."""

from __future__ import annotations

import time

from sdab_verify.check.core import check_all, shipped_specs
from sdab_verify.vocab import PROVED


def bench_check() -> dict:
    """Time per shipped spec (corrected and as printed) for all obligations x all rescalers,
    measured side by side in one run, as ``sdab check --all`` runs them."""
    rows = []
    total_start = time.perf_counter()
    for name in shipped_specs():
        t0 = time.perf_counter()
        results = check_all([name])
        seconds = time.perf_counter() - t0
        rows.append(
            {
                "spec": name,
                "seconds": round(seconds, 4),
                "obligations": sum(len(r.obligations) for r in results),
                "proved": sum(o.verdict == PROVED for r in results for o in r.obligations),
            }
        )
    total = time.perf_counter() - total_start
    for row in rows:
        row["share_of_total"] = round(row["seconds"] / total, 4) if total else None
    return {
        "name": "check",
        "rows": rows,
        "total_seconds": round(total, 4),
        "limit_seconds": 20.0,
        "within_limit": total <= 20.0,
    }
