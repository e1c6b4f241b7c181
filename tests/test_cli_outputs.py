"""An output location that cannot be written is one line and exit 2, found before the work.

Each case gives an output path under a regular *file* (a folder cannot be created there, also as
root). Before: tracebacks after the work (a training run, a rollout, minutes of replays), and
the evidence of an audit lost."""

from __future__ import annotations

from pathlib import Path

import pytest

from sdab_verify.cli import main

AGENTS = Path(__file__).resolve().parents[1] / "reports" / "agents"
AGENT = str(AGENTS / "pendulum" / "pendulum-stabilize" / "bsac_lin_seed0.zip")


def _commands(blocked: Path, tmp_path: Path) -> dict[str, list[str]]:
    runs = ["--runs-dir", str(tmp_path / "runs"), "--no-progress"]
    train = ["train", "--env", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "sac", "--steps", "20"]
    audit = ["audit", AGENT, "--spec", "pendulum-stabilize", "--episodes", "1", "--max-steps", "3", "--no-progress"]
    return {
        "train --out": [*train, "--out", str(blocked / "agent"), *runs],
        "train --runs-dir": [
            *train,
            "--out",
            str(tmp_path / "agent"),
            "--runs-dir",
            str(blocked / "r"),
            "--no-progress",
        ],
        "audit --rerun": [*audit, "--rerun", str(blocked / "t.rrd")],
        "audit --report-dir": [*audit, "--report-dir", str(blocked / "rep")],
        "check --report": ["check", "--all", "--rescale", "lin", "--report", str(blocked / "specs.md")],
        "verify --out": [
            "verify",
            AGENT,
            "--spec",
            "pendulum-stabilize",
            "--enforce",
            "lin",
            "--out",
            str(blocked / "v"),
        ],
        "report --out": ["report", "--agents", str(tmp_path / "none"), "--out", str(blocked / "r.md")],
        "certify --output-dir": ["certify", "--budget", "demo", "--output-dir", str(blocked / "o")],
        "certify --certificate": ["certify", "--budget", "demo", "--certificate", str(blocked / "c")],
    }


@pytest.mark.parametrize(
    "case",
    [
        "train --out",
        "train --runs-dir",
        "audit --rerun",
        "audit --report-dir",
        "check --report",
        "verify --out",
        "report --out",
        "certify --output-dir",
        "certify --certificate",
    ],
)
def test_an_unwritable_output_is_one_line_before_the_work(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    assert main(_commands(blocked, tmp_path)[case]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdab: error: ") and "a-file" in err[0], err
    assert "Traceback" not in err[0]


def test_any_os_error_of_a_command_is_one_line(monkeypatch, capsys):
    import sdab_verify.check as check_cli

    def disk_full(args):
        raise OSError(28, "No space left on device", "/tmp/somewhere/specs.md")

    monkeypatch.setattr(check_cli, "run_cli", disk_full)
    assert main(["check", "pendulum-stabilize"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["sdab: error: /tmp/somewhere/specs.md: No space left on device (an input or output location)"]


@pytest.mark.parametrize(
    "argv",
    [
        ["audit", "a.zip", "--spec", "pendulum-stabilize", "--episodes", "99999999999999999999"],
        ["audit", "a.zip", "--spec", "pendulum-stabilize", "--formal-budget", "nan"],  # without --formal too
        ["check", "--all", "--fuzz", "-1"],
        ["verify", "a.zip", "--spec", "pendulum-stabilize", "--budget", "1e999"],
        ["verify", "a.zip", "--spec", "pendulum-stabilize", "--relation-tol", "inf"],
        ["campaign", "c.toml", "--plan", "--num-cpus", "-1"],
        ["campaign", "c.toml", "--plan", "--progress-every", "nan"],
    ],
)
def test_a_count_or_amount_past_any_real_run_is_a_usage_error(argv, capsys):
    """10**20 episodes ran 'for ever', NaN budgets were taken without --formal, -1 fuzz specs and
    -1 CPUs were accepted: each is one line, exit 2, before anything is read."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "must be in [" in err


def test_a_recursion_or_memory_error_of_any_command_is_one_line(monkeypatch, capsys):
    """Parsers of hostile input (YAML, TOML, JSON, sympy) recurse per nesting level; what escaped a
    command's own handling was a traceback."""
    import sdab_verify.check as check_cli  # the module the CLI table names for `check`

    for error in (RecursionError, MemoryError):

        def explode(_args, error=error):
            raise error("deep")

        monkeypatch.setattr(check_cli, "run_cli", explode)
        assert main(["check", "pendulum-stabilize"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "sdab: error: check:" in err and "Traceback" not in err
