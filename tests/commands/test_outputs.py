"""Outputs written after the work (issue 12): a late write failure is one line on stderr and does
not replace the work's verdict."""
from __future__ import annotations

import errno

from habc_mission.commands.outputs import write_late


def test_a_late_write_error_is_one_line_and_does_not_raise(capsys):
    def full():
        raise OSError(errno.ENOSPC, "No space left on device")
    said = []
    write_late("--report", "/mnt/full/report.json", full, say=said.append)
    err = capsys.readouterr().err
    assert err == "habc-mission: error: --report /mnt/full/report.json: cannot write: No space left on device\n"
    assert said == []


def test_a_write_that_works_says_what_it_wrote(tmp_path):
    said = []
    write_late("--out", tmp_path, lambda: (tmp_path / "a", tmp_path / "b"), say=said.append)
    assert said == [f"wrote {tmp_path / 'a'}, {tmp_path / 'b'}"]


def test_an_input_error_from_the_writer_is_printed_as_it_is(capsys):
    from habc_mission.errors import InputError

    def refuse():
        raise InputError("--out /x: cannot write: Read-only file system")
    write_late("--out", "/x", refuse)
    assert capsys.readouterr().err == "habc-mission: error: --out /x: cannot write: Read-only file system\n"
