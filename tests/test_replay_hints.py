"""Replay hints of ``sdab check`` and ``sdab certify`` work for a spec given by path (not only a
shipped name), quoted for the shell; counterexamples are printed exactly (``repr``)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from sdab_verify.cli import main as sdab_main

#: empty interval for x > 1/2: the falsifier finds x = 0.5 + 1 ulp, which %g prints as 0.5
PLANTED = """
import sympy as sp
from sdab_verify.spec import Spec
x, y = sp.symbols("x y", real=True)
COMMON = dict(env_id="Toy-v0", obs=[x, y], obs_low=[0, -1], obs_high=[1, 1], act_low=[-1], act_high=[1])
MINE = Spec(name="planted-step", lower=[sp.Piecewise((1, x > sp.Rational(1, 2)), (-1, True))],
            upper=[sp.Piecewise((sp.Rational(1, 2), x > sp.Rational(1, 2)), (1, True))], **COMMON)
c, s, w = sp.symbols("c s w", real=True)
SANE = Spec(name="sane-box", env_id="Pendulum-v1", obs=[c, s, w], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],
            act_low=[-2], act_high=[2], lower=[sp.Rational(-1, 2)], upper=[sp.Rational(1, 2)])
"""


@pytest.fixture
def spec_dir(tmp_path, monkeypatch):
    """``my specs/planted.py`` (a space: the hint must be quoted), the cwd at ``tmp_path``."""
    folder = tmp_path / "my specs"
    folder.mkdir()
    (folder / "planted.py").write_text(textwrap.dedent(PLANTED))
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _run(command: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run a printed hint as a shell would split it (``python``/``sdab`` from this interpreter)."""
    argv = shlex.split(command)
    argv = [sys.executable, *argv[1:]] if argv[0] == "python" else [sys.executable, "-m", "sdab_verify.cli", *argv[1:]]
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=120)


def test_check_prints_the_counterexample_exactly_and_its_replay_works_from_anywhere(spec_dir, capsys):
    ref = "my specs/planted.py:MINE"
    assert sdab_main(["check", ref, "--rescale", "lin", "--no-env"]) == 1
    out = capsys.readouterr().out
    assert "x=0.5000000000000001" in out and "x=0.5," not in out  # 0.5 itself is inside: no violation there
    (hint,) = [line.split("replay: ", 1)[1] for line in out.splitlines() if "replay: " in line]
    done = _run(hint, spec_dir / "elsewhere")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["a_L", "[1.0]", "a_U", "[0.5]", "anchor", "None"]  # a_L > a_U: the violation
    at_half = _run(hint.replace("0.5000000000000001", "0.5"), spec_dir / "elsewhere")
    assert at_half.stdout.split()[:4] == ["a_L", "[-1.0]", "a_U", "[1.0]"]  # why the digits matter


def test_a_shipped_name_stays_a_name():
    from sdab_verify.check.cli import replay_hint

    assert 'load("pendulum-avoid")' in replay_hint("pendulum-avoid", [0.1, 0.2, 0.3])


def test_certify_fuzz_replay_hint_works_for_a_spec_given_by_path(spec_dir):
    """The hint certify renders for a saved case replays it (exit 0: no longer failing, 1: still
    failing; never 2: the spec reference or the quoting broke)."""
    from sdab_verify.certify.certificate import save_counterexample
    from sdab_verify.certify.render import _finding
    from sdab_verify.fuzz.cases import StateCase
    from sdab_verify.fuzz.harness import replay_case_data

    ref = "my specs/planted.py:SANE"
    case = StateCase(ref, "lin", [np.float32([0.6, 0.8, 0.0])], [np.float32([1.0])]).to_json()
    failure = {"case": case, "summary": "planted", "events": []}
    ce = save_counterexample(
        "fuzz/sane", failure, Path("out dir"), lambda: replay_case_data(case, record=True), ref, "lin"
    )
    text = _finding({"name": "fuzz/sane", "required": True, "counterexample": ce})
    (hint,) = re.findall(r"replay: `([^`]+)`", text)
    assert hint == "sdab certify --replay 'out dir/counterexamples/fuzz__sane.json'"
    done = _run(hint, spec_dir)
    assert done.returncode in (0, 1), done.stderr


def test_certify_check_counterexamples_replay_for_a_spec_given_by_path(spec_dir):
    from sdab_verify.certify.render import _finding
    from sdab_verify.check import check

    ref = "my specs/planted.py:MINE"
    result = check(ref, "lin", env=False)
    bad = [
        {"obligation": o.name, "verdict": o.verdict, "counterexample": o.counterexample, "reason": o.reason}
        for o in result.obligations
        if o.verdict != "proved"
    ]
    entry = {"name": "check/planted-step/lin", "required": False, "spec": result.spec, "spec_ref": ref}
    text = _finding({**entry, "counterexamples": bad})
    assert "x=0.5000000000000001" in text
    (hint,) = re.findall(r"replay: `([^`]+)`", text)
    done = _run(hint, spec_dir / "elsewhere")
    assert done.returncode == 0 and done.stdout.split()[:4] == ["a_L", "[1.0]", "a_U", "[0.5]"], done.stderr
