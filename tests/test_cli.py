"""The `sdab` command's conventions: --version, defaults in every --help, one-line usage errors (exit 2)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

import sdab_verify
from sdab_verify.cli import COMMANDS, DefaultsHelpFormatter, build_parser, main, seed

SDAB = str(Path(sys.executable).parent / "sdab")


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser(name)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if not isinstance(a, argparse._HelpAction)]


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"sdab-verify {sdab_verify.__version__}"


@pytest.mark.parametrize(
    "argv",
    [["train"], ["check", "--rescale", "nope"], ["audit", "--bogus"], ["nope"], ["prove", "--report"], ["bench"]],
)
def test_usage_error_is_one_line_on_stderr_and_exit_2(argv, capsys):
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("sdab") and "error:" in err and "usage:" not in err


def test_usage_error_from_the_installed_console_script():
    run = subprocess.run([SDAB, "train", "--steps", "x"], capture_output=True, text=True)
    assert run.returncode == 2
    assert len(run.stderr.strip().splitlines()) == 1 and "usage:" not in run.stderr


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_with_a_default_shows_it_in_help(name):
    parser = _subparser(name)
    text = parser.format_help()
    for action in _options(parser):
        shown = action.help and parser._get_formatter()._get_help_string(action) or ""
        meaningful = action.default not in (None, False, argparse.SUPPRESS, [], ()) and (
            action.option_strings or action.nargs in ("?", "*")
        )
        if meaningful and action.default is not True:
            assert "default" in shown.lower(), f"sdab {name} {action.option_strings or action.dest}: {shown!r}"
    assert "usage: sdab " + name in text


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_has_help_text(name):
    missing = [
        a.option_strings or [a.dest] for a in _options(_subparser(name)) if not a.help or a.help.startswith("(default")
    ]
    assert not missing, f"sdab {name}: options without help: {missing}"


def test_formatter_does_not_repeat_a_default_the_help_states():
    parser = argparse.ArgumentParser(formatter_class=DefaultsHelpFormatter)
    parser.add_argument("--a", default=3, help="three (default 3)")
    parser.add_argument("--b", default=0, help="zero")  # 0 is a value to show, not "unset"
    parser.add_argument("--c", action="store_true", help="a flag")
    parser.add_argument("--d", default=None, help="unset")
    text = " ".join(parser.format_help().split())
    assert "three (default 3) --b" in text and "zero (default: 0)" in text
    assert "a flag --d" in text and "unset (default" not in text


def test_every_command_module_exists_and_has_the_two_functions():
    import importlib

    for name, (module, help_text) in COMMANDS.items():
        mod = importlib.import_module(module)
        assert callable(mod.add_arguments) and callable(mod.run_cli), name
        assert help_text and "\n" not in help_text


def test_bench_records_where_told(monkeypatch, tmp_path, capsys):
    from sdab_verify import bench

    monkeypatch.setattr(bench, "run_bench", lambda target: {"rows": [{"ratio": 0.5}], "notes": "planted"})
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "elsewhere" / "b.md"
    assert main(["bench", "rescale", "--record", str(out)]) == 0
    assert "## rescale" in out.read_text() and "0.5" in out.read_text()
    assert main(["bench", "rescale", "--no-record"]) == 0
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["b.md", "elsewhere"]  # nothing else written
    assert main(["bench", "rescale", "--no-record", "--record", str(out)]) == 2


@pytest.mark.parametrize(
    "name, option",
    [
        ("prove", "--report"),
        ("report", "--out"),
        ("highway-report", "--out"),
        ("highway-report", "--crash-dir"),
        ("highway-report", "--figures"),
        ("bench", "--record"),
    ],
)
def test_writing_commands_default_relative_to_the_current_directory(name, option):
    action = next(a for a in _options(_subparser(name)) if option in a.option_strings)
    assert action.default is None or not Path(action.default).is_absolute()


def test_a_command_whose_module_is_absent_is_left_out(monkeypatch, capsys):
    monkeypatch.setitem(COMMANDS, "ghost", ("sdab_verify.no_such_package.cli", "not in this build"))
    assert main(["--help"]) == 0
    assert "ghost" not in capsys.readouterr().out
    assert main(["ghost"]) == 2


def test_every_seed_option_refuses_seeds_the_libraries_reject(capsys):
    """Was a traceback (gymnasium: negative seed; SB3: >= 2**32) or, in check, a silently broken falsifier."""
    with_seed = [n for n in sorted(COMMANDS) if any("--seed" in a.option_strings for a in _options(_subparser(n)))]
    assert {"audit", "certify", "check", "train", "verify"} <= set(with_seed)
    for name in with_seed:
        action = next(a for a in _options(_subparser(name)) if "--seed" in a.option_strings)
        assert action.type is seed, f"sdab {name} --seed"
    for bad in ("-1", str(2**32), "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="seed"):
            seed(bad)
    assert seed(str(2**32 - 1)) == 2**32 - 1
    assert main(["audit", "agent.zip", "--spec", "pendulum-stabilize", "--seed", "-1"]) == 2
    assert "seed must be an integer in [0, 2**32 - 1], got -1" in capsys.readouterr().err


def test_the_python_apis_refuse_a_negative_seed(tmp_path):
    from sdab_verify.audit import audit
    from sdab_verify.errors import SdabError
    from sdab_verify.train import TrainRun

    agent = Path(__file__).resolve().parents[1] / "reports/agents/pendulum/pendulum-stabilize/sac_none_seed0.zip"
    with pytest.raises(SdabError, match="seed must be"):
        audit(agent, "pendulum-stabilize", episodes=1, seed=-1, report_dir=None)
    with pytest.raises(SdabError, match="seed must be"):
        TrainRun("Pendulum-v1", "pendulum-stabilize", "sac", "none", 10, seed=-1, out=str(tmp_path / "a"))
