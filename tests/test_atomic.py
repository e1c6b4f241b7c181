"""sdab_verify.atomic: a report is the old file or the complete new one, and never replaces what is
not a regular file (a folder, a FIFO, a device: ``--report /dev/null`` run as root replaced /dev/null)."""

from __future__ import annotations

import os
import stat

import pytest

from sdab_verify.atomic import require_file_location, write_json_atomic, write_text_atomic
from sdab_verify.errors import SdabError


def test_a_regular_file_is_replaced_whole(tmp_path):
    report = tmp_path / "sub" / "report.md"
    write_text_atomic(report, "old\n")
    write_text_atomic(report, "new\n")
    assert report.read_text() == "new\n" and stat.S_IMODE(report.stat().st_mode) == 0o644
    assert [p.name for p in report.parent.iterdir()] == ["report.md"]  # no temporary left


def test_a_fifo_is_refused_and_kept(tmp_path):
    fifo = tmp_path / "report.md"
    os.mkfifo(fifo)
    with pytest.raises(SdabError, match="not a regular file") as err:
        write_text_atomic(fifo, "# report\n")
    assert "\n" not in str(err.value)
    assert stat.S_ISFIFO(fifo.stat().st_mode)  # planted twin: an os.replace over it makes this a file


@pytest.mark.parametrize("target", ["/dev/null", "folder"])
def test_a_device_or_a_folder_behind_a_link_is_refused_before_the_work(tmp_path, target):
    (tmp_path / "folder").mkdir()
    link = tmp_path / "report.md"
    link.symlink_to(target if target.startswith("/") else tmp_path / target)
    with pytest.raises(SdabError, match="--report: .*(not a regular file|a folder)"):
        require_file_location(link, "--report")
    with pytest.raises(SdabError):
        write_json_atomic(link, {"a": 1})
    assert link.is_symlink()


def test_an_absent_file_in_a_folder_to_be_created_is_a_location(tmp_path):
    assert require_file_location(tmp_path / "a" / "b.md", "--report") == tmp_path / "a" / "b.md"
    with pytest.raises(SdabError, match="empty path"):
        require_file_location(" ", "--report")


@pytest.mark.parametrize("where", ["", "fifo", "folder"])
def test_sdab_check_refuses_an_unusable_report_location_before_the_proofs(tmp_path, monkeypatch, where):
    """``sdab check --all --report ''`` ran every proof and wrote nothing (an empty path read as "no
    report"); a FIFO there was replaced after a minute of proofs."""
    import sdab_verify.check.cli as check_cli
    from sdab_verify.cli import main

    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "folder").mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(check_cli, "check_all", lambda **kw: pytest.fail("the proofs ran first"))
    assert main(["check", "--all", "--report", where]) == 2
    assert stat.S_ISFIFO((tmp_path / "fifo").stat().st_mode)
