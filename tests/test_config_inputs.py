"""Config files of ``sdab certify`` and ``sdab campaign`` that are not text: one line, exit 2.

(A non-UTF-8 certify config was a UnicodeDecodeError traceback; an oversized one was read whole.)
"""

from __future__ import annotations

import pytest

from sdab_verify.cli import main


@pytest.mark.parametrize("command", ["certify", "campaign"])
def test_a_binary_config_is_one_line_exit_2(tmp_path, capsys, command):
    path = tmp_path / "bad.toml"
    path.write_bytes(b"\xff\xfe\x00[campaign]\n")
    assert main([command, str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err and "bad.toml" in err


@pytest.mark.parametrize("command", ["certify", "campaign"])
def test_an_oversized_config_is_refused_before_it_is_read(tmp_path, capsys, command):
    path = tmp_path / "huge.toml"
    with open(path, "wb") as handle:
        handle.truncate(2 * 1024 * 1024)  # sparse: 2 MiB of zeros, nothing allocated
    assert main([command, str(path), "--out", str(tmp_path / "out")]) == 2
    assert "larger than 1048576 bytes" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text", ["seed = 'abc'\n", "seed = -5\n", "seed = 4294967296\n", "[audit]\nseed = true\n"])
def test_a_certify_seed_outside_the_seed_range_is_one_line(tmp_path, capsys, text):
    """'abc' was a ValueError traceback; -5 certified with a seed the libraries refuse."""
    path = tmp_path / "seed.toml"
    path.write_text(text)
    assert main(["certify", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "must be an integer in [0, 2**32 - 1]" in capsys.readouterr().err


_CAPPED = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))  # the old read of /dev/zero ends in MemoryError
from sdab_verify.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.parametrize(
    "argv",
    [
        ["campaign", "/dev/zero"],
        [
            "train",
            "--env",
            "Pendulum-v1",
            "--spec",
            "pendulum-stabilize",
            "--algo",
            "bsac",
            "--steps",
            "10",
            "--hyperparams",
            "/dev/zero",
        ],
    ],  # fmt: skip
    ids=["campaign", "train-hyperparams"],
)
def test_a_device_that_never_ends_is_refused_after_the_cap(tmp_path, argv):
    """/dev/zero reports size 0, so the size check passed and read_text() allocated until the
    machine ran out of memory (killed, or a MemoryError traceback under a memory limit)."""
    import subprocess
    import sys

    argv = [*argv, "--out", str(tmp_path / "out")]
    done = subprocess.run([sys.executable, "-c", _CAPPED, *argv], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr[-1500:]
    assert len(done.stderr.strip().splitlines()) == 1 and "not a regular file" in done.stderr
