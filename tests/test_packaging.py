"""bounds/ and proofs/ ship inside the package (sdab_verify.bounds, sdab_verify.proofs), never as
generic top-level packages; the installed `sdab` finds the shipped specs."""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import sdab_verify

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_maps_bounds_and_proofs_under_the_package(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("sdab_verify-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "sdab_verify/bounds/pendulum_stabilize.py" in names
    assert "sdab_verify/bounds/paper_as_printed/__init__.py" in names
    assert "sdab_verify/proofs/rss.py" in names
    assert "sdab_verify/certify_default.toml" in names  # `sdab certify` without a config needs it
    assert not [n for n in names if n.startswith(("bounds/", "proofs/", "tests/"))]
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "sdab = sdab_verify.cli:main" in text and "sdab_verify.pytest_plugin" in text


def test_installed_package_resolves_specs_outside_the_source_tree(tmp_path):
    code = ("import sdab_verify.spec as s, sdab_verify.bounds as b; "
            "print(s.load('pendulum-stabilize').name, b.__file__)")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, check=True, capture_output=True, text=True)
    name, path = out.stdout.split()
    assert name == "pendulum-stabilize" and Path(path).parent.name == "bounds"
    assert Path(sdab_verify.__file__).parent.name == "sdab_verify"


def test_sdab_help_lists_the_subcommands():
    out = subprocess.run([str(Path(sys.executable).parent / "sdab"), "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    listed = {line.split()[0] for line in out.stdout.splitlines() if line.startswith("    ") and line.split()}
    assert {"prove", "check", "train", "certify", "audit", "inspect", "bench", "report"} <= listed
