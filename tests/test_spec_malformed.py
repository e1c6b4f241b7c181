"""Malformed specs: one clear line naming the file and the field, exit code 2, no traceback."""

from __future__ import annotations

import pytest

from sdab_verify.cli import main
from sdab_verify.errors import SpecError
from sdab_verify.spec import load

HEADER = "import sympy as sp\nfrom sdab_verify.spec import Spec\nx, y = sp.symbols('x y', real=True)\n"
GOOD = dict(
    name="'toy'",
    env_id="'Toy-v0'",
    obs="[x, y]",
    obs_low="[0, 0]",
    obs_high="[1, 1]",
    act_low="[-1]",
    act_high="[1]",
    lower="[sp.Min(x, 0)]",
    upper="[1]",
)


def _spec_source(**overrides: str | None) -> str:
    fields = {**GOOD, **overrides}
    args = ", ".join(f"{k}={v}" for k, v in fields.items() if v is not None)
    return HEADER + f"SPEC = Spec({args})\n"


#: (id, file content, text the one-line error must contain)
MALFORMED = [
    ("syntax-error", HEADER + "SPEC = Spec(name='toy',\n", "syntax error at line"),
    ("missing-field", _spec_source(upper=None), "field 'upper': missing"),
    ("wrong-act-dims", _spec_source(lower="[x, y]"), "field 'lower': expected 1 expression"),
    ("wrong-obs-dims", _spec_source(obs_low="[0, 0, 0]"), "field 'obs_low': expected 2 entries"),
    ("unknown-name", _spec_source(lower="[sp.Symbol('z') + x]"), "field 'lower[0]': unknown name 'z'"),
    (
        "python-code",
        _spec_source(lower="[lambda s: s[0]]"),
        "field 'lower[0]': expected a sympy expression, got Python code",
    ),
    ("string-bound", _spec_source(upper="['x + 1']"), "field 'upper[0]': expected a sympy expression, got a string"),
    ("boolean-bound", _spec_source(lower="[x > 0]"), "field 'lower[0]': expected a number-valued expression"),
    ("complex-bound", _spec_source(upper="[sp.I * x]"), "field 'upper[0]'"),
    ("nan-bound", _spec_source(upper="[sp.nan]"), "field 'upper[0]'"),
    ("empty-domain", _spec_source(obs_low="[0, 2]"), "field 'obs_low': domain is empty"),
    ("infinite-domain", _spec_source(obs_high="[1, float('inf')]"), "field 'obs_high': entries must be finite"),
    ("empty-action-space", _spec_source(act_low="[2]"), "field 'act_low': action space is empty"),
    ("duplicate-obs", _spec_source(obs="[x, sp.Symbol('x')]"), "field 'obs': duplicate observation name 'x'"),
    ("unknown-function", _spec_source(lower="[sp.Function('f')(x)]"), "field 'lower[0]': unsupported function"),
    ("bad-parameter", _spec_source(parameters="{'eps': 'big'}"), "field 'parameters[eps]': expected a finite number"),
    ("bad-anchor-dims", _spec_source(anchor="[0, 0]"), "field 'anchor': expected 1 expression"),
    ("bad-predicate", _spec_source(predicates="{'P': x + 1}"), "field 'predicates[P]': expected a boolean"),
    ("bad-name", _spec_source(name="'Has Spaces'"), "field 'name'"),
    ("no-spec-attribute", HEADER + "OTHER = 1\n", "field 'SPEC': missing"),
    ("not-a-spec", HEADER + "SPEC = {'lower': [x]}\n", "field 'SPEC': expected a sdab_verify.spec.Spec, got dict"),
    ("raises-while-executing", HEADER + "SPEC = 1 / 0\n", "error while executing the spec: ZeroDivisionError"),
]


@pytest.mark.parametrize("label, source, expected", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_spec_is_one_line_naming_file_and_field(tmp_path, label, source, expected):
    path = tmp_path / f"{label}.py"
    path.write_text(source)
    with pytest.raises(SpecError) as info:
        load(str(path))
    message = str(info.value)
    assert str(path) in message and expected in message, message
    assert "\n" not in message and info.value.exit_code == 2


@pytest.mark.parametrize("label, source, expected", MALFORMED[:12], ids=[m[0] for m in MALFORMED[:12]])
def test_sdab_check_exits_2_without_traceback(tmp_path, capsys, label, source, expected):
    path = tmp_path / f"{label}.py"
    path.write_text(source)
    assert main(["check", f"{path}:SPEC"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("sdab: error: ") and captured.err.count("\n") == 1
    assert "Traceback" not in captured.err and expected in captured.err


def test_the_good_baseline_loads():
    """The malformed variants differ from this valid spec in one field each."""
    import os
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "good.py")
        with open(path, "w") as f:
            f.write(_spec_source())
        assert load(path).name == "toy"


@pytest.mark.parametrize(
    "body,message",
    [
        ("import sys\nsys.exit(0)\n", r"called sys.exit\(0\) while loading"),
        ("raise SystemExit\n", r"called sys.exit\(None\)"),
        ("raise GeneratorExit\n", "GeneratorExit"),
    ],
)
def test_a_spec_that_exits_while_loading_is_exit_2_never_a_silent_0(tmp_path, capsys, body, message):
    """Was exit 0 with no output: `sdab check` "passed" a spec it never loaded (a CI step green)."""
    path = tmp_path / "exits.py"
    path.write_text(body)
    assert main(["check", str(path), "--rescale", "lin"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    with pytest.raises(SpecError, match=message):
        load(str(path))


def test_ctrl_c_while_a_spec_loads_is_still_an_interrupt(tmp_path):
    path = tmp_path / "interrupts.py"
    path.write_text("raise KeyboardInterrupt\n")
    with pytest.raises(KeyboardInterrupt):
        load(str(path))
