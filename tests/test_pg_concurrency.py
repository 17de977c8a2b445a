"""Many writers at once on a store on PostgreSQL: twelve ``labtool import`` processes, released
together, import different and overlapping files into one store. No import is lost, no file is
imported twice, no specimen is duplicated, and the store holds exactly what one process
importing the same files one after another writes into an SQLite store. Against a real server
(tests/pgserver.py)."""

from __future__ import annotations

import subprocess
import sys

import labtool
from conftest import SAMPLE
from pgserver import pg_db, pg_server  # noqa: F401

PRODUCTION = SAMPLE / "production-9.5"
LOGS = sorted((PRODUCTION / "logs").glob("*.csv"))
RUN = SAMPLE / "paper-3N" / "run.xlsx"
WRITERS = 12

# Each child loads labtool, then waits for one byte on stdin: the parent releases all of them
# together once every one is loaded (no sleep decides who starts when).
CHILD = ("import sys\n"
         "from labtool.cli import main\n"
         "sys.stdin.read(1)\n"
         "sys.argv = ['labtool', *sys.argv[1:]]\n"
         "main()\n")


def _files_of(writer: int) -> list[str]:
    """Writer i imports logs 2i .. 2i+3 (each log by two writers) and every third one the run
    workbook too."""
    files = [str(LOGS[(2 * writer + k) % len(LOGS)]) for k in range(4)]
    return files + ([str(RUN)] if writer % 3 == 0 else [])


def test_twelve_concurrent_importers_lose_nothing_and_duplicate_nothing(pg_db, tmp_path):  # noqa: F811
    assert len(LOGS) == 24
    with labtool.open(pg_db, create=True) as store:
        store.import_files([PRODUCTION / "mix.csv", PRODUCTION / "rice.csv"])
    children = [subprocess.Popen([sys.executable, "-c", CHILD, "--db", pg_db, "import", *_files_of(i)],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                for i in range(WRITERS)]
    for child in children:  # every child is running; release them together
        child.stdin.write("x")
        child.stdin.flush()
    for child in children:
        child.stdin.close()
    outputs = [(child.wait(timeout=600), child.stdout.read(), child.stderr.read()) for child in children]
    for status, out, err in outputs:
        assert status == 0, err
    statuses = [line for _, out, _ in outputs for line in out.splitlines()]
    imported = [line for line in statuses if ": imported (" in line]
    already = [line for line in statuses if ": already imported (#" in line]
    assert len(imported) == 24 + 1  # every log and the workbook once, by whichever writer came first
    assert len(imported) + len(already) == sum(len(_files_of(i)) for i in range(WRITERS))

    reference = tmp_path / "serial.db"  # the same files, one after another, on SQLite
    with labtool.open(reference, create=True) as serial:
        serial.import_files([PRODUCTION / "mix.csv", PRODUCTION / "rice.csv"])
        serial.import_files(LOGS + [RUN])
    with labtool.open(pg_db) as store, labtool.open(reference) as serial:
        q, r = store.conn.execute, serial.conn.execute
        assert q("SELECT count(*), count(DISTINCT sha256) FROM imports").fetchone()[:] == (27, 27)
        assert q("SELECT count(*) FROM audit_log WHERE action = 'import' AND entity = 'file'").fetchone()[0] == 27
        assert q("SELECT count(*) FROM audit_log WHERE action = 'import' AND entity = 'specimen'").fetchone()[0] == 33
        for table, columns in (("specimens", "id, mix_id, content_sha256, mass_g, compacted_on"),
                               ("gyrations", "specimen_id, n, height_mm"),
                               ("gmb_results", "specimen_id, gmb"), ("mixes", "id, content_sha256")):
            key = columns.split(",")[0] + (", n" if table == "gyrations" else "")
            on_server = [tuple(x) for x in q(f"SELECT {columns} FROM {table} ORDER BY {key}")]
            one_by_one = [tuple(x) for x in r(f"SELECT {columns} FROM {table} ORDER BY {key}")]
            assert on_server == one_by_one, table
        assert len([x for x in q("SELECT id FROM specimens")]) == 33


# A writer that holds the store's write lock with half an import written, says so, and waits.
HALF_WRITTEN = ("import sys\n"
                "from labtool.store import audit\n"
                "from labtool.store.db import begin_immediate, connect\n"
                "conn = connect(sys.argv[1])\n"
                "begin_immediate(conn)\n"
                "conn.execute(\"INSERT INTO imports (file_name, sha256, kind, imported_at, tool_version, os_user, \"\n"
                "             \"command, row_counts) VALUES ('half.csv', ?, 'sgc_log', 't', '-', 'x', 'x', '{}')\", ('e' * 64,))\n"
                "audit.record(conn, 'import', 'file', 'half.csv')\n"
                "print('holding', flush=True)\n"
                "sys.stdin.read()\n")


def test_a_writer_killed_mid_transaction_leaves_nothing_and_frees_the_store(pg_db):  # noqa: F811
    with labtool.open(pg_db, create=True) as store:
        store.import_files([PRODUCTION / "mix.csv"])
        before = store.conn.execute("SELECT count(*) FROM audit_log").fetchone()[0]
    child = subprocess.Popen([sys.executable, "-c", HALF_WRITTEN, pg_db], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "holding"  # it holds the write lock now
    child.kill()  # kill -9: the client never commits nor rolls back
    child.wait(timeout=60)
    with labtool.open(pg_db) as store:
        # the next writer gets the store (the server ended the dead client's transaction and its lock)
        done = store.import_files([LOGS[0]])
        assert done.files[0].status.startswith("imported")
        q = store.conn.execute
        assert q("SELECT count(*) FROM imports WHERE file_name = 'half.csv'").fetchone()[0] == 0
        assert q("SELECT count(*) FROM audit_log WHERE entity_id = 'half.csv'").fetchone()[0] == 0
        assert q("SELECT count(*) FROM audit_log").fetchone()[0] > before
