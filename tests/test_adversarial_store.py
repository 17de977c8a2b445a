"""Hostile files against the store's own surfaces: backups planted with SQL labtool did not
write (an endless view, a trigger, a wrong schema version, a fake of three tables),
another program's SQLite file opened as a store, a backup written over a store in use, a
backup with changes still in its -wal, and ``labtool browse`` open to a visitor's SQL or to
other computers. Each case was a defect of an adversarial round; docs/store.md lists them."""

from __future__ import annotations

import hashlib
import json
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

import labtool
from conftest import SAMPLE, TEMPLATE, dump_store
from pgserver import pg_db, pg_server  # noqa: F401
from labtool.errors import LabtoolError
from labtool.store.db import latest_schema_version

SCHEMAS = f"schemas 001-{latest_schema_version():03d}"
"""How messages name the schema files (every migration moves the number)."""

LABTOOL = [sys.executable, "-m", "labtool.cli"]
ENDLESS = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT count(*) FROM c"


def cli(db: Path, *args, timeout: float = 120) -> subprocess.CompletedProcess:
    """labtool in its own process (a hang becomes TimeoutExpired, not a stuck test run)."""
    return subprocess.run([*LABTOOL, "--db", str(db), *map(str, args)], capture_output=True, text=True, timeout=timeout)


def tampered_backup(run, tmp_path: Path, name: str, sql: str) -> Path:
    """A backup of the seeded store, then ``sql`` run on it (as someone with the file could)."""
    path = tmp_path / name
    run("backup", path)
    conn = sqlite3.connect(path)
    conn.executescript(sql)
    conn.close()
    return path


ENDLESS_CURVES = ("DROP VIEW curves; CREATE VIEW curves AS WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) "
                  "SELECT 'EXAMPLE-1' AS specimen_id, x AS gyration, 1.0 AS height_mm, 1.0 AS gmb_est, 1.0 AS pct_gmm, "
                  "1.0 AS phi_mix FROM c;")
PLANTED_TRIGGER = ("CREATE TRIGGER gmb_results_adjust AFTER INSERT ON gmb_results BEGIN "
                   "UPDATE gmb_results SET gmb = gmb * 0.99 WHERE specimen_id = NEW.specimen_id; END;")


def assert_store_as_it_was(db: Path, before: dict, tmp_path: Path) -> None:
    assert dump_store(db) == before
    assert not list(tmp_path.glob("*.replaced-*")), "nothing was replaced, so nothing is saved as replaced"
    assert not list(tmp_path.glob(".*partial-*")), "the temporary copy is removed"


# ----------------------------------------------------------------- restore-backup and check

def test_restore_backup_refuses_an_endless_curves_view_without_touching_the_store(run, seeded, tmp_path):
    hostile = tampered_backup(run, tmp_path, "endless.db", ENDLESS_CURVES)
    before = dump_store(seeded)
    result = cli(seeded, "restore-backup", hostile, timeout=90)  # it used to hang for good, the store replaced
    assert result.returncode == 1, result.stderr
    assert f"view 'curves' differs from the one {SCHEMAS} create" in result.stderr
    assert f"{hostile}: is not a store labtool made (1 schema objects differ" in result.stderr
    assert_store_as_it_was(seeded, before, tmp_path)


def test_check_reports_an_endless_view_and_ends(seeded, tmp_path):
    conn = sqlite3.connect(seeded)
    conn.executescript(ENDLESS_CURVES)
    conn.close()
    result = cli(seeded, "check", "--json", timeout=90)  # it used to hang past SIGTERM and Ctrl-C
    assert result.returncode == 1
    problems = json.loads(result.stdout)["problems"]
    assert problems[0] == f"{seeded}: view 'curves' differs from the one {SCHEMAS} create; expected labtool's own SQL"
    assert "checks of the data were skipped" in problems[1] and len(problems) == 2


def test_restore_backup_refuses_a_planted_trigger_and_check_reports_it(run, seeded, tmp_path):
    hostile = tampered_backup(run, tmp_path, "trigger.db", PLANTED_TRIGGER)
    before = dump_store(seeded)
    err = run("restore-backup", hostile, expect=1).stderr
    assert f"trigger 'gmb_results_adjust' is not one labtool makes; expected only the objects of {SCHEMAS}" in err
    assert_store_as_it_was(seeded, before, tmp_path)
    # the same trigger planted in the live store: check names it (it used to pass)
    conn = sqlite3.connect(seeded)
    conn.executescript(PLANTED_TRIGGER)
    conn.close()
    problems = run("check", "--json", expect=1).stdout
    assert "trigger 'gmb_results_adjust' is not one labtool makes" in problems


@pytest.mark.parametrize("case", ["user_version 3", "three tables", "extra index"])
def test_restore_backup_refuses_a_backup_no_command_could_open_and_the_store_still_opens(run, seeded, tmp_path, case):
    if case == "user_version 3":  # the objects of schema 8 under the number 3: the migration would fail
        hostile = tampered_backup(run, tmp_path, "v3.db", "PRAGMA user_version = 3;")
        expected = "differ from schema version 3"
    elif case == "three tables":
        hostile = tmp_path / "fake.db"
        conn = sqlite3.connect(hostile)
        conn.executescript("CREATE TABLE imports (id); CREATE TABLE mixes (id); CREATE TABLE specimens (id); "
                           "PRAGMA user_version = 8;")
        conn.close()
        expected = "table 'mixes' differs from the one schemas 001-008 create"  # the version the fake claims
    else:
        hostile = tampered_backup(run, tmp_path, "index.db", "CREATE INDEX mixes_by_notes ON mixes (notes);")
        expected = "index 'mixes_by_notes' is not one labtool makes"
    before = dump_store(seeded)
    assert expected in run("restore-backup", hostile, expect=1).stderr
    assert_store_as_it_was(seeded, before, tmp_path)
    assert "EXAMPLE-MIX" in run("mixes").stdout


def test_restore_backup_refuses_a_backup_that_fails_check(run, seeded, tmp_path):
    """Raw rows edited behind labtool's back (a Gmb that its masses do not give): refused
    before the store is touched, where it used to replace the store and complain after."""
    edited = tampered_backup(run, tmp_path, "edited.db", "UPDATE gmb_results SET gmb = 2.5;")
    before = dump_store(seeded)
    err = run("restore-backup", edited, expect=1).stderr
    assert "Gmb of specimen EXAMPLE-1: stored 2.5000 but masses A, B, C give" in err
    assert f"the backup fails 'labtool check' (1 problems); expected a good backup (the store {seeded} was not changed)" in err
    assert_store_as_it_was(seeded, before, tmp_path)


def test_a_backup_in_wal_mode_restores_and_nothing_is_left_beside_it(run, seeded, tmp_path):
    """'labtool --db BACKUP check' turns a backup to WAL mode; restoring it used to leave a
    -wal and -shm beside it (the backup was opened read-only), and the next restore of it
    would read those too."""
    backup = tmp_path / "b.db"
    run("backup", backup)
    assert cli(backup, "check").returncode == 0
    assert backup.read_bytes()[18:20] == b"\x02\x02"  # WAL mode in the file header
    digest = hashlib.sha256(backup.read_bytes()).hexdigest()
    run("restore-backup", backup)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("b.db")) == ["b.db"]
    entries = json.loads(run("history", "--json").stdout)
    assert entries[-1]["action"] == "restore" and entries[-1]["file_sha256"] == digest


def test_a_backup_of_another_page_size_restores_into_a_store_in_wal_mode(run, seeded, tmp_path):
    """SQLite's backup API copies no other page size into a store in WAL mode: the restore
    used to fail after the store was saved, with a message blaming a read-only folder."""
    backup = tmp_path / "b.db"
    run("backup", backup)
    conn = sqlite3.connect(backup)
    conn.execute("PRAGMA page_size = 8192")
    conn.execute("VACUUM")
    conn.close()
    at_backup = {k: v for k, v in dump_store(backup).items() if k != "audit_log"}
    run("import", "--replace", SAMPLE / "paper-3N")
    run("restore-backup", backup)
    assert {k: v for k, v in dump_store(seeded).items() if k != "audit_log"} == at_backup
    assert sqlite3.connect(seeded).execute("PRAGMA page_size").fetchone()[0] == 4096


def test_restore_backup_refuses_a_backup_with_changes_in_its_wal(run, seeded, tmp_path):
    """The audited sha256 covers the backup file only: a backup whose -wal holds changes is
    refused (they would be restored without being in the hash)."""
    backup = tmp_path / "b.db"
    run("backup", backup)
    holder = sqlite3.connect(backup, isolation_level=None)
    holder.execute("PRAGMA journal_mode = WAL")
    holder.execute("PRAGMA wal_autocheckpoint = 0")
    holder.execute("UPDATE mixes SET notes = 'changed in the wal'")
    try:
        assert Path(f"{backup}-wal").stat().st_size > 0
        before = dump_store(seeded)
        err = run("restore-backup", backup, expect=1).stderr
        assert f"{backup}: has b.db-wal beside it with changes not yet in the file" in err
        assert_store_as_it_was(seeded, before, tmp_path)
    finally:
        holder.close()


def test_a_query_past_the_time_limit_is_stopped_with_one_line(tmp_path):
    from labtool.store.db import query_time_limit

    conn = sqlite3.connect(":memory:")
    started = time.monotonic()
    with pytest.raises(LabtoolError, match=r"^labtool\.db: a query ran longer than 0\.2 s and was stopped"):
        with query_time_limit(conn, "labtool.db", 0.2):
            conn.execute(ENDLESS).fetchone()
    assert time.monotonic() - started < 30
    assert conn.execute("SELECT 1 + 1").fetchone() == (2,)  # the handler is gone afterwards


@pytest.mark.parametrize("signum, returncode", [(signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGINT, None)])
def test_sigterm_and_ctrl_c_stop_a_running_query(signum, returncode):
    """The child prints 'running' from inside the endless query (an SQL function it calls),
    so the signal arrives while SQLite runs it."""
    # A process started in the background by a shell inherits SIGINT ignored, and the store
    # rightly leaves an ignored signal ignored: the child restores Python's Ctrl-C first.
    code = ("import signal, sqlite3, sys\n"
            "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "from labtool.store.db import query_time_limit\n"
            "conn = sqlite3.connect(':memory:')\n"
            "conn.create_function('running', 0, lambda: print('running', flush=True) or 1)\n"
            "with query_time_limit(conn, 'store', 600):\n"
            "    conn.execute(\"WITH RECURSIVE c(x) AS (SELECT running() UNION ALL SELECT x + 1 FROM c) "
            "SELECT count(*) FROM c\").fetchone()\n")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "running\n"
        child.send_signal(signum)
        child.wait(timeout=30)  # without the progress handler it ran on until killed
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    if returncode is not None:
        assert child.returncode == returncode
    else:
        assert "KeyboardInterrupt" in child.stderr.read() or child.returncode == -signal.SIGINT


# ---------------------------------------------------------------- backup over a live store

def test_backup_force_refuses_a_store_in_use_and_leaves_it_whole(run, seeded, tmp_path):
    other = tmp_path / "other.db"
    with labtool.open(other, create=True) as store:
        store.import_files([SAMPLE / "paper-3N"])
    holder = sqlite3.connect(other, isolation_level=None)  # another program using it, changes in its -wal
    holder.execute("PRAGMA wal_autocheckpoint = 0")
    holder.execute("UPDATE mixes SET notes = 'in the wal'")
    try:
        before = dump_store(other)
        err = run("backup", other, "--force", expect=1).stderr
        assert f"{other}: is an SQLite file in use or not closed cleanly (other.db-wal beside it" in err
        assert dump_store(other) == before
        assert holder.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        holder.close()
    # an earlier backup that nothing holds open is still replaced with --force
    run("backup", other, "--force")
    assert dump_store(other) == dump_store(seeded)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("other.db")) == ["other.db"]


# ---------------------------------------------------------------- another program's file

def foreign_file(path: Path) -> str:
    conn = sqlite3.connect(path)
    conn.executescript("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT); INSERT INTO notes (text) VALUES ('keep');")
    conn.close()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_another_programs_sqlite_file_is_refused_before_any_write(tmp_path):
    other = tmp_path / "other.db"
    digest = foreign_file(other)
    result = cli(other, "mixes")
    assert result.returncode == 1
    assert result.stderr.strip() == (f"{other}: is an SQLite file of another program (notes; none of labtool's tables); "
                                     "expected a labtool store or a new file (nothing was changed)")
    with pytest.raises(LabtoolError, match="another program"):
        labtool.open(other)
    with pytest.raises(LabtoolError, match="another program"):
        labtool.open(other, create=True)
    assert hashlib.sha256(other.read_bytes()).hexdigest() == digest  # no tables added, no switch to WAL
    assert other.read_bytes()[18:20] == b"\x01\x01"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.db"]


def test_an_empty_file_still_becomes_a_store(tmp_path):
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    assert cli(empty, "import", TEMPLATE).returncode == 0
    with labtool.open(empty) as store:
        assert list(store.mixes()["id"]) == ["EXAMPLE-MIX"]


# ---------------------------------------------------------------------------------- browse

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get(url: str) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(url, timeout=60) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode()


@pytest.fixture
def browse_server(run, seeded):
    """Start ``labtool browse`` (with extra options) in its own process; wait for its port."""
    pytest.importorskip("datasette")
    started = []

    def start(*options) -> tuple[subprocess.Popen, str]:
        port = free_port()
        proc = subprocess.Popen([*LABTOOL, "--db", str(seeded), "browse", "--port", str(port), *options],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        started.append(proc)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read()
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                return proc, f"http://127.0.0.1:{port}/{seeded.stem}"
            except OSError:
                time.sleep(0.1)  # polling for the port to open
        raise AssertionError("labtool browse did not start")

    yield start
    for proc in started:
        proc.terminate()
        proc.wait(timeout=30)


def test_browse_serves_the_canned_queries_but_no_visitors_sql(browse_server, seeded):
    _, base = browse_server()
    status, body = get(f"{base}/curve_of_specimen.json?specimen=EXAMPLE-1&_shape=array")
    stored = [r[0] for r in sqlite3.connect(seeded).execute("SELECT n FROM gyrations WHERE specimen_id = 'EXAMPLE-1' ORDER BY n")]
    assert status == 200 and [r["gyration"] for r in json.loads(body)] == stored and len(stored) == 6
    status, _ = get(f"{base}.json?sql=select+1")
    assert status == 403  # it used to run any SQL a visitor typed


def test_browse_allow_sql_bounds_sqlite_memory(browse_server):
    proc, base = browse_server("--allow-sql")
    assert get(f"{base}.json?sql=select+6*7+as+x&_shape=array")[1] == '[{"x": 42}]'
    status, _ = get(f"{base}.json?sql=select+length(hex(randomblob(200000000)))")
    assert status != 200
    peak_kb = next(int(line.split()[1]) for line in Path(f"/proc/{proc.pid}/status").read_text().splitlines()
                   if line.startswith("VmHWM:"))
    assert peak_kb < 400 * 1024, f"server peak {peak_kb / 1024:.0f} MB"  # unbounded: about 600 MB for this query


@pytest.mark.parametrize("host, warned", [("0.0.0.0", True), ("192.168.1.20", True), ("::", True),
                                          ("127.0.0.1", False), ("localhost", False), ("::1", False)])
def test_browse_warns_when_the_store_is_reachable_from_other_computers(run, seeded, monkeypatch, host, warned):
    served = []
    monkeypatch.setattr("labtool.store.browse.serve", lambda *a, **k: served.append((a, k)))
    err = run("browse", "--host", host, "--port", "8123").stderr
    warning = (f"warning: --host {host} makes the store {seeded} reachable from other computers on port 8123, "
               "without a password: every mix, specimen and gravity, the audit trail with user names and command "
               "lines, and the canned queries; use --host 127.0.0.1 to keep it on this computer")
    assert (warning in err) is warned
    assert served and served[0][1]["host"] == host


# ------------------------------------------------------------ another program's database on a server

def test_another_programs_database_on_a_server_is_refused_before_any_write(pg_db):  # noqa: F811
    """A PostgreSQL database holding another program's tables (none of labtool's) is refused
    in one line, by the command line and by labtool.open, and gets no table of labtool's."""
    import psycopg

    with psycopg.connect(pg_db, autocommit=True) as conn:
        conn.execute("CREATE TABLE invoices (id bigint PRIMARY KEY, total double precision)")
        conn.execute("INSERT INTO invoices VALUES (1, 99.5)")
    tables = "SELECT tablename FROM pg_tables WHERE schemaname = 'public' ORDER BY tablename"
    result = cli(pg_db, "import", TEMPLATE)
    assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1
    assert result.stderr.strip().endswith(": the database holds tables of another program (invoices; none of "
                                          "labtool's); expected a labtool store or an empty database (nothing was "
                                          "changed)")
    assert "***@" in result.stderr and pg_db.split(":")[2].split("@")[0] not in result.stderr  # password masked
    with pytest.raises(LabtoolError, match="another program"):
        labtool.open(pg_db, create=True)
    with psycopg.connect(pg_db) as conn:
        assert [r[0] for r in conn.execute(tables)] == ["invoices"]
        assert conn.execute("SELECT * FROM invoices").fetchall() == [(1, 99.5)]


def test_a_store_on_a_server_of_a_newer_schema_is_refused_and_left_as_it_was(pg_db):  # noqa: F811
    import psycopg

    with labtool.open(pg_db, create=True) as store:
        store.import_files([TEMPLATE])
    with psycopg.connect(pg_db, autocommit=True) as conn:
        conn.execute("INSERT INTO labtool_schema_version VALUES (999, '999_future.sql', '2030-01-01T00:00:00+00:00')")
    from engines import dump_store

    before = dump_store(pg_db)
    result = cli(pg_db, "mixes")
    assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1
    assert "store schema version 999 is newer than this labtool knows" in result.stderr
    with pytest.raises(LabtoolError, match="newer than this labtool"):
        labtool.open(pg_db)
    assert dump_store(pg_db) == before
