"""The work a campaign hands out: one training run, one audit; the same functions run in-process or as Ray tasks.

Each task catches its own failure and returns it as one line (``{"error": ...}``), with the full
traceback of an unexpected exception in ``<out>/logs/<run>.err``: a failed run is recorded, it does not
stop the campaign, and nothing but plain data crosses process boundaries.
"""

from __future__ import annotations

import hashlib
import os
import traceback
from pathlib import Path
from typing import Any

from sdab_verify.atomic import write_json_atomic, write_text_atomic
from sdab_verify.campaign.config import RunPlan
from sdab_verify.errors import SdabError


def set_priority(nice: int | None) -> None:
    """Run this worker at ``nice`` (absolute, not an increment: Ray reuses worker processes)."""
    if nice is not None:
        os.setpriority(os.PRIO_PROCESS, 0, max(os.getpriority(os.PRIO_PROCESS, 0), int(nice)))


def _failure(run: RunPlan, out: Path, what: str, err: BaseException) -> dict[str, Any]:
    if isinstance(err, SdabError):
        return {"key": run.key, "error": str(err).splitlines()[0] if str(err) else type(err).__name__}
    log = out / "logs" / (run.key.replace("/", "__") + f".{what}.err")
    write_text_atomic(log, "".join(traceback.format_exception(err)))
    first = (str(err).splitlines() or [""])[0]
    return {"key": run.key, "error": f"{type(err).__name__}: {first} (traceback in {log})"}


def train_task(run: RunPlan, out: str, nice: int | None = None) -> dict[str, Any]:
    """Train (or resume) one run; returns ``{"key", "steps", "mean_return", "train_violations"}`` or ``{"key", "error"}``."""
    from sdab_verify.train import train

    out_dir = Path(out)
    set_priority(nice)
    try:
        meta = train(**run.train_kwargs(out_dir))
    except Exception as err:  # recorded, the campaign goes on
        return _failure(run, out_dir, "train", err)
    return {
        "key": run.key,
        "steps": meta["steps"],
        "mean_return": meta["final_eval"]["mean_return"],
        "train_violations": meta["train_monitor"]["violations"],
    }


def audit_path(run: RunPlan, out: Path) -> Path:
    """``<out>/audits/<key>.audit.json``: the campaign's record of this agent's audit."""
    key = (
        run.key.replace("agents/", "audits/", 1)
        if run.key.startswith("agents/")
        else run.key.replace("/agents/", "/audits/", 1)
    )
    return out / f"{key}.audit.json"


def model_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def audit_task(run: RunPlan, out: str, episodes: int, seed: int, nice: int | None = None) -> dict[str, Any]:
    """Audit one finished agent with :func:`sdab_verify.audit.audit`, in the mode the campaign chose.

    Bounded agents (lin/pwl/hyp) are audited *enforced* with their rescaler and anchor fallback --
    the campaign file is the user's explicit choice, recorded as ``mode_source``; baselines (none,
    clip) in monitor mode (their violations are informational). Writes :func:`audit_path`.
    """
    from sdab_verify.audit import audit

    out_dir = Path(out)
    set_priority(nice)
    model = out_dir / f"{run.key}.zip"
    record_path = audit_path(run, out_dir)
    try:
        result = audit(
            model,
            run.spec,
            enforce=run.enforced,
            anchor_fallback=run.anchor_fallback if run.enforced in ("pwl", "hyp") else None,
            episodes=episodes,
            seed=seed,
            report_dir=record_path.parent,
        )
    except Exception as err:
        return _failure(run, out_dir, "audit", err)
    verdict = result.get("verdict", "pass" if not result["violations"] else "fail")
    record = {
        "key": run.key,
        "model": model.name,
        "model_sha256": model_sha256(model),
        "mode": "enforced" if run.enforced else "monitor",
        "enforce": run.enforced,
        "mode_source": f"campaign file: {'enforce ' + run.enforced if run.enforced else 'monitor (baseline)'}",
        "counts": run.enforced is not None,
        "verdict": verdict,
        "steps": result.get("steps"),
        "violations": result.get("violations"),
        "report": result.get("report"),
        "episodes": episodes,
        "seed": seed,
    }
    write_json_atomic(record_path, record)
    return record
