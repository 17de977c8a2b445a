"""Injected disk faults (an LD_PRELOAD shim, tests/shims/faultfs.c) on real labtool runs: a
full disk or a disk error while writing a sheet, a workbook, a backup or an import, and a
read error in the middle of an imported file. Each is one line naming the file, exit 1,
nothing half-written under the name asked for, the earlier file and the store unchanged."""

from __future__ import annotations

import errno
import hashlib
import shutil
from pathlib import Path

import pytest

import faultfs
from conftest import PAPER_RUN, dump_store

DATE = "2026-05-01"


@pytest.fixture(scope="module")
def shim(tmp_path_factory):
    return faultfs.build(tmp_path_factory.mktemp("shim"))


def _one_line(result, target: Path, text: str) -> None:
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"{target}:") and text in lines[0], lines[0]
    assert "internal error" not in result.stderr and "Traceback" not in result.stderr


FULL, EIO = (errno.ENOSPC, "is full; expected free space"), (errno.EIO, "I/O error")


@pytest.mark.parametrize("args, name, code, text", [
    (["report", "3N30", "--date", DATE], "3N30.pdf", *FULL),
    (["report", "3N30", "--format", "html", "--date", DATE], "3N30.html", *FULL),
    (["report", "3N30", "--format", "html", "--date", DATE], "3N30.html", *EIO),
    (["export", "3N30", "--date", DATE], "3N30.xlsx", *FULL),
    (["export", "3N30", "--date", DATE], "3N30.xlsx", *EIO),
    (["backup"], "copy.db", *FULL),
    (["backup"], "copy.db", *EIO),
])
def test_full_or_failing_disk_while_writing_output_is_one_line(shim, filled, tmp_path, args, name, code, text):
    """``report`` on a full disk used to end in 'internal error: OSError [Errno 28]'."""
    target = tmp_path / "out" / name
    target.parent.mkdir()
    cmd = ["--db", filled, *args, target] if args == ["backup"] else ["--db", filled, *args, "-o", target]
    # an earlier output under that name, replaced with --force: a failed write keeps it
    assert faultfs.labtool(shim, cmd).returncode == 0
    before = hashlib.sha256(target.read_bytes()).hexdigest()
    rows = dump_store(filled)
    result = faultfs.labtool(shim, [*cmd, "--force"], FAULT_ENOSPC_PATH=".partial-", FAULT_ENOSPC_AFTER=1500,
                             FAULT_ERRNO=code)
    _one_line(result, target, text)
    assert hashlib.sha256(target.read_bytes()).hexdigest() == before
    assert [p.name for p in target.parent.iterdir()] == [name]  # no temporary file left
    assert dump_store(filled) == rows


@pytest.mark.parametrize("after", [0, 9_000, 30_000])
def test_disk_full_during_an_import_writes_nothing(shim, filled, tmp_path, after):
    """The store's -wal fills up at several points of the import transaction."""
    rows = dump_store(filled)
    logs = tmp_path / "log.csv"
    lines = ["Specimen ID,DF-1", "Mix ID,3N30", "Mass (g),4700", "Diameter (mm),150", "", "Gyration,Height (mm)"]
    lines += [f"{g},{130 - g * 0.1:.1f}" for g in range(101)]
    logs.write_text("\n".join(lines) + "\n")
    result = faultfs.labtool(shim, ["--db", filled, "import", logs], FAULT_ENOSPC_PATH=filled.name + "-wal",
                             FAULT_ENOSPC_AFTER=after)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "is full" in result.stderr and "nothing of this command was written" in result.stderr
    assert "internal error" not in result.stderr
    assert dump_store(filled) == rows


def test_read_error_in_the_middle_of_a_file_is_refused(shim, filled, tmp_path):
    copy = tmp_path / "run-copy.xlsx"
    shutil.copy(PAPER_RUN, copy)
    rows = dump_store(filled)
    result = faultfs.labtool(shim, ["--db", filled, "import", copy], FAULT_EIO_READ_PATH=copy.name,
                             FAULT_EIO_READ_AFTER=4096)
    _one_line(result, copy, "cannot read file (Input/output error)")
    assert dump_store(filled) == rows
