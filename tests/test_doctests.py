"""The `>>>` examples in the package's docstrings and the README's Python examples run, and pass.

Every module of ``sdab_verify`` (and of ``sdab_verify.bounds`` / ``sdab_verify.proofs``) is collected,
so a module gains doctests by writing them; modules without examples pass trivially. Examples run in
a temporary working directory, so an example that writes a file never writes into the repository.
"""

from __future__ import annotations

import doctest
import importlib
import io
import pkgutil
import re
import sys
import types
from pathlib import Path

import pytest

import sdab_verify

ROOT = Path(__file__).resolve().parents[1]
#: modules that are not documentation: the pytest plugin is loaded by pytest itself (importing it
#: again as a doctest module would register it twice)
NOT_DOCTESTED = {"sdab_verify.pytest_plugin"}
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _module_names() -> list[str]:
    names = ["sdab_verify"]
    for root in ("sdab_verify", "sdab_verify.bounds", "sdab_verify.proofs"):
        package = importlib.import_module(root)
        names += [root] if root != "sdab_verify" else []
        names += [info.name for info in pkgutil.walk_packages(package.__path__, root + ".")]
    return sorted(set(names) - NOT_DOCTESTED)


def run_doctests(module: types.ModuleType) -> tuple[int, int, str]:
    """(failed, attempted, report) for the examples of ``module`` (only those defined in it)."""
    out = io.StringIO()
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    for test in doctest.DocTestFinder().find(module, module.__name__):
        runner.run(test, out=out.write)
    failed, attempted = runner.summarize(verbose=False)
    return failed, attempted, out.getvalue()


@pytest.mark.parametrize("name", _module_names())
def test_docstring_examples_pass(name, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    failed, _, report = run_doctests(importlib.import_module(name))
    assert failed == 0, report


def test_the_public_modules_have_examples_and_they_run():
    # the collection above finds real examples (a runner that runs nothing would pass everything)
    for name in ("sdab_verify.vocab", "sdab_verify.cli"):
        failed, attempted, report = run_doctests(importlib.import_module(name))
        assert attempted >= 1 and failed == 0, (name, report)


def test_a_wrong_example_fails():
    planted = types.ModuleType("planted_doctest")
    exec('def f():\n    """\n    >>> 1 + 1\n    3\n    """\n', planted.__dict__)
    planted.f.__module__ = "planted_doctest"
    failed, attempted, report = run_doctests(planted)
    assert (failed, attempted) == (1, 1) and "Expected:\n    3" in report


def _readme_python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_readme_python_examples_run(monkeypatch, tmp_path, capsys):
    blocks = _readme_python_blocks()
    assert blocks, "the README has Python examples"
    monkeypatch.chdir(tmp_path)
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {"__name__": "readme_example"})
    assert not list(tmp_path.iterdir())  # the examples write nothing
    assert sys.modules["sdab_verify"] is sdab_verify
