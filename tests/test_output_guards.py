"""Output files never destroy data: report/export/backup never write over the store, its
-wal/-shm, an input workbook or any file that is not labtool's own output; an existing file
needs --force; nothing half-written or left behind (temporary files, WeasyPrint's font
folders); a full disk is one line."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import PAPER_RUN, ROOT, dump_store
from labtool.files import is_labtool_output, sweep_partials

LABTOOL = [sys.executable, "-m", "labtool.cli"]
DATE = "2026-05-01"


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def paper(filled, run):
    return run


def _store_state(db_path: Path):
    return sha(db_path), dump_store(db_path)


@pytest.mark.parametrize("command", [["report", "3N30"], ["report", "3N30", "--format", "html"]])
@pytest.mark.parametrize("suffix", ["", "-wal", "-shm"])
def test_report_and_export_never_write_over_the_store(paper, db_path, command, suffix):
    target = Path(str(db_path) + suffix)
    rows = dump_store(db_path)
    existed = target.exists() and suffix != ""  # (the store file itself changes by checkpoints: its rows are compared)
    before = target.read_bytes() if existed else None
    for force in ([], ["--force"]):
        result = paper(*command, "-o", target, "--date", DATE, *force, expect=1)
        assert "the store" in result.stderr and "never written over" in result.stderr, result.stderr
        assert "internal error" not in result.stderr
    assert (target.read_bytes() if existed else None) == before
    assert dump_store(db_path) == rows
    assert sqlite3.connect(db_path).execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_export_never_writes_over_a_store_named_xlsx(tmp_path):
    """(export insists on a .xlsx name, so only a store named like a workbook could be hit)"""
    db = tmp_path / "store.xlsx"
    from click.testing import CliRunner
    from labtool.cli import cli

    r = CliRunner()
    assert r.invoke(cli, ["--db", str(db), "import", str(PAPER_RUN)]).exit_code == 0
    rows = dump_store(db)
    result = r.invoke(cli, ["--db", str(db), "export", "3N30", "-o", str(db), "--force"])
    assert result.exit_code == 1 and "is the store itself" in result.stderr
    assert dump_store(db) == rows


def test_export_never_replaces_the_input_workbook(paper, tmp_path):
    """``export MIX -o run.xlsx`` used to replace the lab's workbook with the export."""
    workbook = tmp_path / "run.xlsx"
    shutil.copy(PAPER_RUN, workbook)
    before = sha(workbook)
    err = paper("export", "3N30", "-o", workbook, expect=1).stderr
    assert "already exists" in err and "--force" in err
    err = paper("export", "3N30", "-o", workbook, "--force", expect=1).stderr
    assert "is not an exported workbook written by labtool" in err, err
    assert sha(workbook) == before


def test_existing_output_needs_force_and_only_labtool_output_is_replaced(paper, tmp_path):
    for fmt, suffix in (("pdf", ".pdf"), ("html", ".html")):
        target = tmp_path / f"sheet{suffix}"
        paper("report", "3N30", "-o", target, "--format", fmt, "--date", DATE)
        assert is_labtool_output(target, fmt)
        first = sha(target)
        err = paper("report", "3N30", "-o", target, "--format", fmt, "--date", DATE, expect=1).stderr
        assert f"{target}: already exists" in err
        assert sha(target) == first
        paper("report", "3N50", "-o", target, "--format", fmt, "--date", DATE, "--force")
        assert sha(target) != first and is_labtool_output(target, fmt)
        # a file of the user's under that name is never replaced, --force or not
        target.write_text("my notes\n")
        err = paper("report", "3N30", "-o", target, "--format", fmt, "--force", expect=1).stderr
        assert "not a" in err and "written by labtool" in err
        assert target.read_text() == "my notes\n"
    # an exported workbook may be replaced by a new export with --force
    book = tmp_path / "3N30.xlsx"
    paper("export", "3N30", "-o", book, "--date", DATE)
    assert is_labtool_output(book, "xlsx") and not is_labtool_output(PAPER_RUN, "xlsx")
    paper("export", "3N30", "-o", book, "--date", DATE, expect=1)
    paper("export", "3N30", "-o", book, "--date", DATE, "--force")
    # a PDF sheet is not an HTML sheet
    pdf = tmp_path / "sheet.pdf"
    paper("report", "3N30", "-o", pdf, "--date", DATE, "--force", expect=1)  # holds "my notes"
    assert not list(tmp_path.glob(".*partial*"))


def test_report_all_refuses_existing_sheets_per_mix(paper, tmp_path):
    out = tmp_path / "sheets"
    paper("report", "--all", "-o", out, "--format", "html", "--date", DATE)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["3N100.html", "3N30.html", "3N50.html"]
    err = paper("report", "--all", "-o", out, "--format", "html", "--date", DATE, expect=1).stderr
    assert err.count("already exists") == 3 and "mix 3N30:" in err
    paper("report", "--all", "-o", out, "--format", "html", "--date", DATE, "--force")
    assert sorted(p.name for p in out.iterdir()) == names  # no temporary file left


@pytest.mark.parametrize("suffix", ["", "-wal", "-shm"])
def test_backup_never_targets_the_store_or_its_wal_or_shm(paper, db_path, suffix):
    """``backup s.db-wal --force`` used to write over the live WAL and corrupt the store."""
    from labtool.store.db import connect

    conn = connect(db_path)  # keeps -wal and -shm in place while the backup is refused
    conn.execute("SELECT count(*) FROM specimens").fetchone()
    rows = dump_store(db_path)
    target = Path(str(db_path) + suffix)
    for force in ([], ["--force"]):
        err = paper("backup", target, *force, expect=1).stderr
        assert "never written over" in err, err
    # through a symlink as well
    link = db_path.parent / f"link{suffix}.db"
    link.symlink_to(target)
    assert "never written over" in paper("backup", link, "--force", expect=1).stderr
    conn.close()
    assert dump_store(db_path) == rows
    assert sqlite3.connect(db_path).execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_backup_force_replaces_only_an_sqlite_file(paper, tmp_path):
    notes = tmp_path / "notes.db"
    notes.write_text("not a store\n")
    err = paper("backup", notes, "--force", expect=1).stderr
    assert "not a backup written by labtool" in err
    assert notes.read_text() == "not a store\n"


def _child_env(tmp_path: Path, **extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


PAUSED_BACKUP = """
import sys, time
from pathlib import Path
from labtool import files
from labtool.cli import cli

def paused(self):
    Path(sys.argv[2]).write_text("copied")  # the copy is complete, not yet named
    time.sleep(60)
files.OutputFile.commit = paused
cli(["--db", sys.argv[1], "backup", sys.argv[3]], prog_name="labtool")
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_backup_leaves_nothing_behind(paper, db_path, tmp_path, sig):
    """A backup killed before it takes its name leaves no file under that name. SIGTERM
    removes its temporary file itself; after kill -9 the next backup into the folder does."""
    folder = tmp_path / "backups"
    folder.mkdir()
    target = folder / "copy.db"
    ready = tmp_path / "ready"
    child = subprocess.Popen([sys.executable, "-c", PAUSED_BACKUP, str(db_path), str(ready), str(target)],
                             env=_child_env(tmp_path), stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not ready.exists():
        assert child.poll() is None, child.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    partials = list(folder.glob(".copy.db.partial-*"))
    assert [p.name for p in partials] == [f".copy.db.partial-{child.pid}"]
    child.send_signal(sig)
    child.wait(30)
    assert not target.exists()
    left = list(folder.glob(".copy.db.partial-*"))
    if sig == signal.SIGTERM:
        assert left == []
    else:
        assert left == partials  # a killed process cannot clean up ...
        paper("backup", target)  # ... the next backup into the folder does
        assert list(folder.iterdir()) == [target]
        assert sqlite3.connect(target).execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_sweep_keeps_the_temporary_files_of_running_processes(tmp_path):
    target = tmp_path / "x.pdf"
    mine = tmp_path / f".x.pdf.partial-{os.getpid()}"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    gone = tmp_path / f".x.pdf.partial-{dead.pid}"
    other = tmp_path / ".y.pdf.partial-1"
    for p in (mine, gone, other):
        p.write_text("x")
    assert sweep_partials(target) == [gone]
    assert mine.exists() and other.exists() and not gone.exists()


@pytest.mark.parametrize("worker", ["1", "0"])
def test_pdf_report_leaves_no_temporary_font_folder(paper, db_path, tmp_path, worker):
    """Every PDF used to leave a 2.7 MB /tmp/weasyprint-* folder (the forked helper never
    removed the fonts WeasyPrint copies there). What a sheet may keep in the temporary folder
    is Jinja2's bytecode cache of the templates, one private folder per user, reused by the
    next sheet (labtool.report.render), and nothing else."""
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    env = _child_env(tmp_path, TMPDIR=str(tmp), LABTOOL_REPORT_WORKER=worker)
    out = tmp_path / "sheets"
    for _ in range(2):  # the second sheet reuses the cache and adds nothing
        result = subprocess.run([*LABTOOL, "--db", str(db_path), "report", "3N30", "-o", f"{out}/", "--date", DATE,
                                 "--force"], env=env, capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        assert sorted(p.name for p in out.iterdir()) == ["3N30.pdf"]
        cache = tmp / f"_jinja2-cache-{os.getuid()}"
        assert list(tmp.iterdir()) == [cache]
        assert cache.stat().st_mode & 0o777 == 0o700


def test_the_python_api_never_writes_a_sheet_over_the_store(tmp_path):
    import labtool
    from labtool.errors import LabtoolError

    db = tmp_path / "lab.pdf"  # a store whose name looks like a sheet
    with labtool.open(db, create=True) as store:
        store.import_files([PAPER_RUN])
    rows = dump_store(db)
    with labtool.open(db) as store:
        with pytest.raises(LabtoolError, match="is the store itself"):
            store.report("3N30", db, date=DATE, force=True)
        sheet = tmp_path / "a.html"
        store.report("3N30", sheet, date=DATE)
        with pytest.raises(LabtoolError, match="already exists"):
            store.report("3N30", sheet, date=DATE)
        store.report("3N30", sheet, date=DATE, force=True)
    assert dump_store(db) == rows
