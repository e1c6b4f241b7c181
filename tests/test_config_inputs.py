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
