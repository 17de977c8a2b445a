"""Several labtool processes against one store at once, and stores that cannot be written
(read-only folder, full disk): every row once, and clear errors instead of tracebacks."""

from __future__ import annotations

import os
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from conftest import PAPER_RUN, ROOT
from labtool.errors import LabtoolError
from labtool.store.db import connect
from labtool.store.imports import import_files
from labtool.store.maintenance import check
from test_store_crash import TEMPLATE_RUN, write_logs

IMPORTER = """
import sys
from labtool.cli import cli
from labtool.errors import LabtoolError
for path in sys.argv[2:]:
    # one 'labtool import FILE' command per file, in this process (a new connection each time)
    try:
        cli(["--db", sys.argv[1], "import", path], prog_name="labtool", standalone_mode=False)
    except SystemExit as exc:
        if exc.code:
            sys.exit(exc.code)
"""
CALIBRATOR = """
import sys
import click
from labtool.cli import cli
from labtool.calibration import cli as calibration_cli
for obj in vars(calibration_cli).values():  # the calibrate command, registered as labtool.cli will
    if isinstance(obj, click.Command) and obj.name not in cli.commands:
        cli.add_command(obj)
cli(["--db", sys.argv[1], "calibrate"], prog_name="labtool", standalone_mode=False)
"""
READER = """
import sys
from labtool.cli import cli
for _ in range(int(sys.argv[2])):
    cli(["--db", sys.argv[1], "specimens", "--json"], prog_name="labtool", standalone_mode=False)
"""


def _has_calibrate() -> bool:
    try:
        from labtool.calibration import cli as calibration_cli
    except ImportError:
        return False
    return any(getattr(o, "name", None) == "calibrate" for o in vars(calibration_cli).values())


def test_four_importers_and_a_calibration_at_once(tmp_path):
    db = tmp_path / "shared.db"
    conn = connect(db)
    import_files(conn, [TEMPLATE_RUN, PAPER_RUN], command="seed")
    conn.close()
    groups = [write_logs(tmp_path / f"logs{k}", 10, prefix=f"C{k}") for k in range(4)]
    procs = [subprocess.Popen([sys.executable, "-c", IMPORTER, str(db), *map(str, g)], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for g in groups]
    other = CALIBRATOR if _has_calibrate() else READER
    procs.append(subprocess.Popen([sys.executable, "-c", other, str(db), "5"], cwd=ROOT,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 5, errors
    for err in errors:
        assert "locked" not in err and "busy" not in err and "Traceback" not in err, err
    conn = connect(db)
    for k in range(4):
        ids = [r[0] for r in conn.execute("SELECT id FROM specimens WHERE id LIKE ? ORDER BY id", (f"C{k}-%",))]
        assert ids == [f"C{k}-{i:02d}" for i in range(10)]
    assert conn.execute("SELECT count(*) FROM gyrations WHERE specimen_id GLOB 'C[0-3]-*'").fetchone()[0] == 40 * 41
    assert conn.execute("SELECT count(*) FROM imports").fetchone()[0] == 2 + 40
    assert conn.execute("SELECT count(*) FROM audit_log WHERE entity = 'specimen' AND entity_id GLOB 'C[0-3]-*'").fetchone()[0] == 40
    if other is CALIBRATOR:
        assert conn.execute("SELECT count(*) FROM calibrations").fetchone()[0] >= 1
    report = check(conn)
    assert report.ok, [str(p) for p in report.problems]


def test_busy_store_is_waited_for_not_reported(tmp_path):
    """A writer holding the store for a second: the import waits and then succeeds."""
    db = tmp_path / "busy.db"
    conn = connect(db)
    import_files(conn, [TEMPLATE_RUN], command="seed")
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sqlite3, sys, time\nc = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
                               "c.execute('BEGIN IMMEDIATE')\nprint('held', flush=True)\ntime.sleep(1.0)\nc.execute('COMMIT')\n",
                               str(db)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    logs = write_logs(tmp_path / "logs", 2, prefix="BZ")
    outcomes = import_files(conn, logs, command="labtool import")
    assert [o.status for o in outcomes] == ["imported", "imported"]
    holder.wait(timeout=10)


# ----------------------------------------------------------------- stores that cannot be written

def _seeded_world_readable_dir() -> Path:
    """A folder outside pytest's private tmp (which other users cannot enter), with a store."""
    folder = Path(tempfile.mkdtemp(prefix="labtool-ro-"))
    os.chmod(folder, 0o755)
    conn = connect(folder / "store.db")
    import_files(conn, [TEMPLATE_RUN], command="seed")
    conn.close()
    log = write_logs(folder / "logs", 1, prefix="RO")[0]
    os.chmod(folder / "logs", 0o755)
    os.chmod(log, 0o644)
    return folder


@pytest.mark.skipif(sys.platform == "win32" or os.geteuid() == 0,
                    reason="POSIX permissions; root writes anyway (the next test covers root)")
def test_read_only_folder_is_a_clear_error(tmp_path):
    folder = _seeded_world_readable_dir()
    try:
        before = sqlite3.connect(folder / "store.db").execute("SELECT count(*) FROM audit_log").fetchone()[0]
        os.chmod(folder / "store.db", 0o444)
        os.chmod(folder, 0o555)
        result = subprocess.run([sys.executable, "-m", "labtool.cli", "--db", str(folder / "store.db"), "import",
                                 str(folder / "logs" / "log00.csv")], cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert result.returncode == 1, result.stderr
        assert str(folder / "store.db") in result.stderr and "read-only" in result.stderr, result.stderr
        assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    finally:
        os.chmod(folder, 0o755)
        os.chmod(folder / "store.db", 0o644)
    after = sqlite3.connect(folder / "store.db").execute("SELECT count(*) FROM audit_log").fetchone()[0]
    assert after == before
    shutil.rmtree(folder)


def test_read_only_store_is_a_clear_error(tmp_path, monkeypatch):
    """SQLite's own 'attempt to write a readonly database' (the store opened read-only, as
    SQLite does when it cannot write the file), on import and on migration."""
    import labtool.store.db as db_module

    db = tmp_path / "ro.db"
    connect(db).close()
    real_connect = sqlite3.connect

    def read_only(path, **kwargs):
        return real_connect(f"file:{path}?mode=ro", uri=True, **kwargs)

    monkeypatch.setattr(db_module.sqlite3, "connect", read_only)
    conn = connect(db)
    with pytest.raises(LabtoolError) as err:
        import_files(conn, [TEMPLATE_RUN], command="labtool import")
    message = str(err.value)
    assert message.startswith(str(db)) and "read-only" in message and "readonly database" in message
    old = tmp_path / "old.db"
    real = real_connect(old, isolation_level=None)
    db_module.migrate_schema(real, old, upto=1)
    real.close()
    with pytest.raises(LabtoolError, match="cannot apply schema|read-only"):
        connect(old)


def test_full_database_is_a_clear_error_and_writes_nothing(tmp_path):
    """SQLite's 'database or disk is full' (here from a page limit) mid-import."""
    db = tmp_path / "full.db"
    conn = connect(db)
    import_files(conn, [TEMPLATE_RUN], command="seed")
    pages = conn.execute("PRAGMA page_count").fetchone()[0]
    conn.execute(f"PRAGMA max_page_count = {pages + 2}")
    logs = write_logs(tmp_path / "logs", 30, prefix="FULL", gyrations=400)
    with pytest.raises(LabtoolError) as err:
        import_files(conn, logs, command="labtool import")
    assert str(db) in str(err.value) and "full" in str(err.value)
    assert conn.execute("SELECT count(*) FROM specimens WHERE id LIKE 'FULL-%'").fetchone()[0] == 0
    assert check(conn).ok


def test_disk_running_out_mid_import_is_a_clear_error(tmp_path):
    """A real write failure from the OS: the file-size limit (RLIMIT_FSIZE) stands in for a
    full disk; the import fails with one line naming the store and writes nothing."""
    db = tmp_path / "disk.db"
    conn = connect(db)
    import_files(conn, [TEMPLATE_RUN], command="seed")
    conn.close()
    logs = tmp_path / "logs"
    write_logs(logs, 30, prefix="DF", gyrations=2000)

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))

    result = subprocess.run([sys.executable, "-m", "labtool.cli", "--db", str(db), "import", str(logs)], cwd=ROOT,
                            capture_output=True, text=True, preexec_fn=limit, timeout=60)
    assert result.returncode == 1, result.stderr
    assert str(db) in result.stderr and "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
    conn = connect(db)
    assert conn.execute("SELECT count(*) FROM specimens WHERE id LIKE 'DF-%'").fetchone()[0] == 0
    assert check(conn).ok
