"""bounds/ and proofs/ ship inside the package (sdab_verify.bounds, sdab_verify.proofs), never as
generic top-level packages; the installed `sdab` finds the shipped specs."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import sdab_verify

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_maps_bounds_and_proofs_under_the_package(tmp_path):
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-v", "-w", str(tmp_path)]
    run = subprocess.run([*build, str(ROOT)], check=True, capture_output=True, text=True)
    # setuptools warns about deprecated metadata (e.g. `project.license` as a table) only in the build log
    deprecated = [line for line in (run.stdout + run.stderr).splitlines() if "deprecated" in line.lower()]
    assert not deprecated, deprecated
    (wheel,) = tmp_path.glob("sdab_verify-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "sdab_verify/bounds/pendulum_stabilize.py" in names
    assert "sdab_verify/bounds/paper_as_printed/__init__.py" in names
    assert "sdab_verify/proofs/rss.py" in names
    assert "sdab_verify/certify_default.toml" in names  # `sdab certify` without a config needs it
    assert "sdab_verify/reproduction/highway_eval.py" in names and "sdab_verify/reproduction/report.py" in names
    packages = {str(Path(n).parent) for n in names if n.endswith("/__init__.py")}
    on_disk = {str(p.parent.relative_to(ROOT)) for p in (ROOT / "sdab_verify").rglob("__init__.py")}
    assert on_disk <= packages, f"subpackages missing from pyproject's packages: {on_disk - packages}"
    assert not [n for n in names if n.startswith(("bounds/", "proofs/", "tests/"))]
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "sdab = sdab_verify.cli:main" in text and "sdab_verify.pytest_plugin" in text


def test_installed_package_resolves_specs_outside_the_source_tree(tmp_path):
    code = "import sdab_verify.spec as s, sdab_verify.bounds as b; print(s.load('pendulum-stabilize').name, b.__file__)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, check=True, capture_output=True, text=True)
    name, path = out.stdout.split()
    assert name == "pendulum-stabilize" and Path(path).parent.name == "bounds"
    assert Path(sdab_verify.__file__).parent.name == "sdab_verify"


def test_sdab_help_lists_the_subcommands():
    out = subprocess.run([str(Path(sys.executable).parent / "sdab"), "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    listed = {line.split()[0] for line in out.stdout.splitlines() if line.startswith("    ") and line.split()}
    assert {"prove", "check", "train", "certify", "audit", "inspect", "bench", "report"} <= listed


def _architecture_table() -> list[str]:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    table = text[text.index("| module | owns |") :].split("\n\n")[0]
    return [re.findall(r"`([^`]+)`", row.split("|")[1]) for row in table.splitlines()[2:]]


def test_architecture_table_names_every_module_and_nothing_else():
    named = {name for row in _architecture_table() for name in row}
    package = ROOT / "sdab_verify"
    tree = {p.name for p in package.glob("*.py") if p.name != "__init__.py"}
    tree |= {p.parent.name + "/" for p in package.glob("*/__init__.py")} | {"certify_default.toml"}
    assert tree - named == set(), "modules missing from docs/architecture.md"
    assert all((package / n).exists() or (ROOT / n).exists() for n in named), named - tree


def test_relative_links_in_readme_and_docs_resolve():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8")):
            if not re.match(r"[a-z]+:", target) and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not broken
