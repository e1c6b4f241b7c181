"""Small in-process certify configs for the certify tests (tests/test_certify*.py, test_evidence_certify.py)."""

from __future__ import annotations

import textwrap
from pathlib import Path


def write_config(
    tmp_path: Path, fuzz: str, *, steps: int = 1500, state_examples: int = 15, extra: str = "", top: str = ""
) -> Path:
    """A small in-process config (no prove/check/audit unless ``extra`` adds them; ``top``: top-level keys)."""
    text = (
        top
        + textwrap.dedent(f"""
        seed = 0
        output_dir = "{tmp_path / "out"}"
        certificate = "{tmp_path / "certificate"}"
        workers = 1
        [budget.default]
        steps = {steps}
        state_examples = {state_examples}
        [prove]
        enabled = false
    """)
        + textwrap.dedent(extra)
        + textwrap.dedent(fuzz)
    )
    path = tmp_path / "certify.toml"
    path.write_text(text)
    return path


def write_audit_and_verify_config(tmp_path: Path, glob: str, verify_glob: str | None = None) -> str:
    """In-process: the lin agents of ``glob`` audited (enforced, one short episode) and verified by
    construction (the verify entry names them by ``verify_glob``, default the same glob)."""
    text = textwrap.dedent(f"""
        seed = 0
        output_dir = "{tmp_path / "out"}"
        certificate = "{tmp_path / "certificate"}"
        workers = 1
        [budget.default]
        steps = 100
        audit_episodes = 1
        audit_max_steps = 20
        [prove]
        enabled = false
        [verify]
        budget_s = 30
        [[verify.agents]]
        glob = "{verify_glob or glob}"
        enforce = "lin"
        [audit]
        seed = 0
        [[audit.agents]]
        glob = "{glob}"
        enforce = "lin"
    """)
    path = tmp_path / "certify.toml"
    path.write_text(text)
    return str(path)


def write_verify_config(tmp_path: Path, agents: str, settings: str = "budget_s = 30") -> str:
    """An in-process config of a ``[verify]`` section (``settings``) and its entries (``agents``), nothing else."""
    text = textwrap.dedent(f"""
        seed = 0
        output_dir = "{tmp_path / "out"}"
        certificate = "{tmp_path / "certificate"}"
        workers = 1
        [budget.default]
        steps = 100
        [prove]
        enabled = false
        [verify]
        {settings}
    """) + textwrap.dedent(agents)
    path = tmp_path / "certify.toml"
    path.write_text(text)
    return str(path)
