"""``labtool check`` and ``labtool restore-backup`` on both engines: the full check of a store
on a server reads the server's rows and catalog and reports a change made behind labtool's back
(on the server: as the superuser, triggers and foreign keys off) with the same line as on an
SQLite file; ``restore-backup`` onto a server is the admin's, checks the backup first, keeps
what it replaces as an SQLite copy beside the backup, and is one transaction."""

from __future__ import annotations

import contextlib
import hashlib
import json
import signal
import sqlite3
import subprocess
import sys

import psycopg
import pytest

import labtool
from conftest import FHWA, ROOT, SAMPLE, Runner
from engines import db_path, dump_store, pg_db, pg_server, rows  # noqa: F401
from labtool.store.engine import is_server_url, mask_url
from labtool.store.transfer import ORDER, TABLES
from test_pg_roles import SECRET, lab  # noqa: F401

TEMPLATES = ROOT / "templates" / "import"


@pytest.fixture
def store(db_path):  # noqa: F811
    """The paper's run workbook and its logs, and the import template (its mix and specimen)."""
    run = Runner(db_path)
    with contextlib.chdir(ROOT):
        run("import", SAMPLE / "paper-3N")
        run("import", TEMPLATES / "run_template.xlsx")
    return run


def behind_labtool(target, *statements: str) -> None:
    """Run SQL on the store outside labtool: on SQLite a plain connection (foreign keys off,
    as in a hand edit); on a server the superuser with triggers and foreign keys off. A
    statement given as {"sqlite": ..., "postgresql": ...} has a text per engine."""
    engine = "postgresql" if is_server_url(target) else "sqlite"
    texts = [sql[engine] if isinstance(sql, dict) else sql for sql in statements]
    if engine == "postgresql":
        with psycopg.connect(target, autocommit=True) as conn:
            conn.execute("SET session_replication_role = replica")
            for sql in texts:
                conn.execute(sql)
        return
    conn = sqlite3.connect(target)
    for sql in texts:
        conn.execute(sql)
    conn.commit()
    conn.close()


def problems(run) -> list[str]:
    """The problems ``labtool check`` lists, without the store's name (a path or a URL)."""
    result = run("check", expect=1)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    prefix = f"{run.db}: " if not is_server_url(run.db) else f"{mask_url(str(run.db))}: "
    assert all(line.startswith(prefix) for line in lines), result.stderr
    assert lines[-1].endswith("problems found; expected none")
    return [line[len(prefix):] for line in lines[:-1]]


def test_the_full_check_passes_and_counts_the_same_on_both_engines(store, db_path):  # noqa: F811
    out = store("check").stdout
    assert ": ok (" in out and "no orphans" in out
    report = json.loads(store("check", "--json").stdout)
    assert report["ok"], report["problems"]
    checked = report["checked"]
    count = lambda table: rows(db_path, f"SELECT count(*) FROM {table}")[0][0]  # noqa: E731
    # the paper's 11 specimens and the template's one, each hashed and its curve compared
    # with the views row by row; every record with its audit row
    assert (checked["specimen_hash"], checked["mix_hash"], checked["view_summary_rows"]) == (12, 4, 12)
    assert checked["view_curve_rows"] == count("gyrations") > 1000
    assert checked["gmb_recomputed"] == rows(db_path, "SELECT count(*) FROM gmb_results WHERE method = 'ssd'")[0][0] > 0
    assert checked["audit_rows"] == 12 + 4 + count("gmm_results") + count("gmb_results")
    assert checked["schema_objects"] > 40 and "foreign_key_check" in checked


NO_AUDIT_DELETE_TRIGGER = {"sqlite": "DROP TRIGGER audit_log_no_delete", "postgresql": "SELECT 1"}
"""SQLite has no switch that turns triggers off: a hand edit drops the trigger first."""


@pytest.mark.parametrize("tamper, expected", [
    (["UPDATE gyrations SET height_mm = height_mm - 0.1 WHERE specimen_id = '3N50-2' AND n = 50"],
     "specimen 3N50-2: its stored rows (gyrations, masses) differ from what was imported (content hash mismatch); "
     "expected changes only through 'labtool import --replace'"),
    (["UPDATE mixes SET pb_pct = 9 WHERE id = '3N30'"],
     "mix 3N30: its stored rows (gradation, properties) differ from what was imported (content hash mismatch); "
     "expected changes only through 'labtool import --replace'"),
    ([NO_AUDIT_DELETE_TRIGGER, "DELETE FROM audit_log WHERE entity = 'specimen' AND entity_id = '3N30-2'"],
     "specimen 3N30-2: no audit row for its import #{import_id}; expected every stored record in 'labtool history'"),
    (["DELETE FROM gyrations WHERE specimen_id = '3N30-1'"],
     "specimen 3N30-1: has no gyration rows; expected its height log or %Gmm curve"),
    (["INSERT INTO gyrations (specimen_id, n, height_mm) VALUES ('GHOST', 0, 120)"],
     "gyrations: rows of specimen 'GHOST', which is not in the store (orphans)"),
    (["DROP VIEW specimen_summary"],
     "views specimen_summary missing; expected the views of the schema (they show %Gmm to other SQLite clients)"),
], ids=["gyration", "mix", "audit", "no-gyrations", "orphan", "view"])
def test_a_change_behind_labtools_back_is_reported_alike_on_both_engines(store, db_path, tamper, expected):  # noqa: F811
    import_id = rows(db_path, "SELECT import_id FROM specimens WHERE id = '3N30-2'")[0][0]
    behind_labtool(db_path, *tamper)
    assert expected.format(import_id=import_id) in problems(store)


def test_a_changed_gmb_is_recomputed_from_its_masses(store, db_path):  # noqa: F811
    a, b, c, gmb = rows(db_path, "SELECT mass_dry_g, mass_ssd_g, mass_in_water_g, gmb FROM gmb_results "
                                 "WHERE specimen_id = '3N50-1'")[0]
    behind_labtool(db_path, "UPDATE gmb_results SET gmb = gmb + 0.01 WHERE specimen_id = '3N50-1'")
    # AASHTO T 166: Gmb = A / (B - C)
    assert f"Gmb of specimen 3N50-1: stored {gmb + 0.01:.4f} but masses A, B, C give {a / (b - c):.4f}; expected " \
           "equal within 0.0005" in problems(store)


def test_a_changed_superseded_record_is_reported(store, db_path, tmp_path):  # noqa: F811
    edited = tmp_path / "changed.csv"
    edited.write_text((TEMPLATES / "sgc_log_template.csv").read_text().replace("5,113.6", "5,113.5"))
    store("import", edited, "--replace")
    assert store("check").exit_code == 0
    (kept, snapshot), = rows(db_path, "SELECT id, snapshot FROM superseded WHERE entity = 'specimen'")
    snap = json.loads(snapshot)
    assert (snap["gyrations"][-1]["n"], snap["gyrations"][-1]["height_mm"]) == (5, 113.6)  # the log before the edit
    snap["gyrations"] = snap["gyrations"][:-1]  # the kept log loses a row, as a hand edit would do it
    text = json.dumps(snap).replace("'", "''")
    behind_labtool(db_path, {"sqlite": "DROP TRIGGER superseded_no_update", "postgresql": "SELECT 1"},
                   f"UPDATE superseded SET snapshot = '{text}' WHERE id = {kept}")
    assert f"superseded #{kept} (specimen EXAMPLE-1): the kept record differs from the one it replaced (content hash " \
           "mismatch); expected superseded records to stay as they were" in problems(store)


def test_a_broken_foreign_key_on_the_server_is_found(store, db_path):  # noqa: F811
    behind_labtool(db_path, "INSERT INTO gmb_results (specimen_id, import_id, method, gmb) VALUES ('GHOST', 1, 'value', 2.4)")
    found = problems(store)
    assert "gmb_results: rows of specimen 'GHOST', which is not in the store (orphans)" in found
    fk = [p for p in found if p.startswith("foreign key: gmb_results")]
    assert len(fk) == 1 and fk[0].endswith("refers to a specimens row that is not in the store")
    if is_server_url(db_path):
        assert fk[0] == ("foreign key: gmb_results row (specimen_id) = (GHOST) refers to a specimens row that is not "
                         "in the store")


@pytest.mark.parametrize("statement, expected", [
    ("CREATE OR REPLACE FUNCTION labtool_refuse() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN RETURN NEW; END; $$",
     "function 'labtool_refuse' differs from the one schemas 001-009 create; expected labtool's own SQL"),
    ("CREATE TRIGGER planted AFTER INSERT ON mixes FOR EACH ROW EXECUTE FUNCTION labtool_delete_recorded()",
     "trigger 'planted' is not one labtool makes; expected only the objects of schemas 001-009"),
    ("DROP TRIGGER imports_no_update ON imports; CREATE TRIGGER imports_no_update BEFORE UPDATE ON imports FOR EACH ROW "
     "EXECUTE FUNCTION labtool_refuse('ok')",
     "trigger 'imports_no_update' differs from the one schemas 001-009 create; expected labtool's own SQL"),
    ("ALTER TABLE specimens ADD COLUMN note text",
     "table 'specimens' differs from the one schemas 001-009 create; expected labtool's own SQL"),
    ("CREATE INDEX gyrations_height ON gyrations (height_mm)",
     "index 'gyrations_height' is not one labtool makes; expected only the objects of schemas 001-009"),
])
def test_the_servers_catalog_is_compared_with_the_schema(pg_db, statement, expected):  # noqa: F811
    """On a server the catalog stands in for SQLite's schema text: a function body, a trigger's
    arguments, a column or an index that labtool's schema files do not make is named, and the
    checks of the data (which would run it) are skipped."""
    run = Runner(pg_db)
    run("import", TEMPLATES / "run_template.xlsx")
    assert run("check").exit_code == 0
    behind_labtool(pg_db, statement)
    found = problems(run)
    assert expected in found
    assert found[-1].startswith("the checks of the data were skipped")


def test_a_statement_of_the_check_on_a_server_stops_at_the_time_limit(pg_db, monkeypatch):  # noqa: F811
    """The server's statement timeout stands in for SQLite's progress handler: a read kept
    waiting (here by a lock another session holds) ends the check with one line, not a hang."""
    run = Runner(pg_db)
    run("import", TEMPLATES / "run_template.xlsx")
    monkeypatch.setattr("labtool.store.maintenance.QUERY_TIME_LIMIT_S", 1.0)
    with psycopg.connect(pg_db) as holder:  # one transaction until the block ends
        holder.execute("LOCK TABLE gyrations IN ACCESS EXCLUSIVE MODE")
        stopped = run("check", expect=1)
    lines = stopped.stderr.strip().splitlines()
    assert len(lines) == 1 and "a query ran longer than 1 s and was stopped" in lines[0], stopped.stderr
    assert run("check").exit_code == 0  # nothing was left behind


# --------------------------------------------------------------------- restore-backup onto a server

def table_rows(target, table: str) -> list[tuple]:
    """Every row of ``table`` in key order; ``audit_log`` without its ids."""
    with labtool.open(target) as store:
        cursor = store.conn.execute(f"SELECT * FROM {table} ORDER BY {ORDER[table]}")
        names = [d[0] for d in cursor.description]
        found = [tuple(r) for r in cursor.fetchall()]
    if table == "audit_log":
        at = names.index("id")
        found = [tuple(v for i, v in enumerate(r) if i != at) for r in found]
    return found


@pytest.fixture
def on_server(lab, tmp_path):  # noqa: F811
    """A store on the server with records, a deletion (a superseded record) and an exclusion, and
    its backup (``labtool backup``) in tmp_path; then more work after the backup."""
    admin, eng = Runner(lab["admin"]), Runner(lab["engineer"])
    with contextlib.chdir(ROOT):
        admin("import", SAMPLE / "paper-3N")
    eng("exclude", "3N50-2", "--reason", "cracked")
    eng("delete", "3N30-4", "--reason", "dropped")
    backup = tmp_path / "lab.db"
    admin("backup", backup)
    admin("import", FHWA)  # after the backup: the restore takes it away, the saved copy keeps it
    eng("include", "3N50-2")
    return {**lab, "backup": backup, "before": {t: table_rows(lab["superuser"], t) for t in TABLES}}


def saved_copies(folder) -> list:
    return sorted(folder.glob("t_*.replaced-*.db"))


def test_an_admin_restores_a_backup_onto_the_server_table_by_table(on_server, tmp_path):
    backup = on_server["backup"]
    sha = hashlib.sha256(backup.read_bytes()).hexdigest()  # before reading it below (an open sets WAL mode)
    done = Runner(on_server["admin"])("restore-backup", backup, "--json")
    result = json.loads(done.stdout)
    assert SECRET not in done.stdout and ":***@" in result["store"]
    for table in TABLES:
        expected = table_rows(backup, table)
        got = table_rows(on_server["superuser"], table)
        if table == "audit_log":  # the backup's history, and the restore itself
            assert got[:-1] == expected
            restore_row = dict(zip(("at", "os_user", "command", "tool_version", "action", "entity", "entity_id"), got[-1]))
            assert (restore_row["action"], restore_row["entity"], restore_row["entity_id"]) == ("restore", "store", "backup")
        else:
            assert got == expected, table
    (details, file_sha) = rows(on_server["superuser"], "SELECT details, file_sha256 FROM audit_log "
                                                       "WHERE action = 'restore' AND entity = 'store'")[0]
    assert file_sha == sha == result["sha256"] and json.loads(details)["backup_schema_version"] == 9
    # nothing is lost: what the restore replaced is the SQLite copy beside the backup
    (saved,) = saved_copies(tmp_path)
    assert result["previous_saved_as"] == str(saved)
    for table in TABLES:
        kept = table_rows(saved, table)
        if table == "audit_log":  # the copy adds its own migration rows and the row of the copy
            kept = [r for r in kept if r[4] != "migrate"]
            assert kept == [r for r in on_server["before"][table] if r[4] != "migrate"]
        else:
            assert kept == on_server["before"][table], table
    # the FHWA workbook's 9 specimens, imported after the backup
    assert len(table_rows(saved, "specimens")) == len(table_rows(backup, "specimens")) + 9
    assert Runner(on_server["superuser"])("check").exit_code == 0
    # the store goes on: ids after the restored ones
    again = Runner(on_server["admin"])("import", FHWA)
    assert "imported" in again.stdout
    assert rows(on_server["superuser"], "SELECT max(id) FROM imports")[0][0] == len(table_rows(backup, "imports")) + 1


def test_only_an_admin_restores_a_backup(on_server, tmp_path):
    before = dump_store(on_server["superuser"])
    for role in ("technician", "engineer"):
        # every role may check: the catalog it reads shows a reader every trigger
        assert ": ok (" in Runner(on_server[role])("check").stdout
        refused = Runner(on_server[role])("restore-backup", on_server["backup"], expect=1)
        lines = refused.stderr.strip().splitlines()
        assert len(lines) == 1, refused.stderr
        assert f"(role {role}) may not restore a backup (replace the store's contents): the server refused it" in lines[0]
        assert "expected a user of role admin (nothing was changed)" in lines[0] and SECRET not in lines[0]
        assert dump_store(on_server["superuser"]) == before
        assert saved_copies(tmp_path) == []


def _not_sqlite(path):
    path.write_text("mix,sample\n")


def _damaged(path):
    data = bytearray(path.read_bytes())
    data[100:4096] = b"\xff" * (4096 - 100)
    path.write_bytes(bytes(data))


def _fails_check(path):
    conn = sqlite3.connect(path)
    conn.execute("UPDATE gmb_results SET gmb = gmb + 0.05 WHERE specimen_id = '3N50-1'")
    conn.commit()
    conn.close()


BAD_BACKUPS = ((_not_sqlite, "is not an SQLite file; expected a backup written by 'labtool backup'"),
               (_damaged, "bad.db: cannot read the backup (database disk image is malformed)"),
               (_fails_check, "the backup fails 'labtool check' (1 problems); expected a good backup (the store "
                              "postgresql://"))


def test_a_bad_backup_is_refused_and_the_server_is_unchanged(on_server, tmp_path):
    before = dump_store(on_server["superuser"])
    bad = tmp_path / "bad.db"
    for spoil, expected in BAD_BACKUPS:
        bad.write_bytes(on_server["backup"].read_bytes())
        spoil(bad)
        refused = Runner(on_server["admin"])("restore-backup", bad, expect=1)
        assert expected in refused.stderr and "Traceback" not in refused.stderr, refused.stderr
        assert dump_store(on_server["superuser"]) == before
        assert saved_copies(tmp_path) == []
    missing = Runner(on_server["admin"])("restore-backup", tmp_path / "nope.db", expect=1)
    assert "no such file; expected a backup written by 'labtool backup'" in missing.stderr


def test_a_killed_restore_leaves_the_server_as_it_was(on_server, tmp_path):
    """The restore is killed with its copy written and every table emptied and refilled, inside
    its transaction: the test holds the lock on the sequence of import ids that the restore
    takes last (setval, before its audit row and COMMIT), and kills it while it waits there."""
    url = on_server["superuser"]
    before = dump_store(url)
    holder = psycopg.connect(url)  # a transaction, until rolled back below
    holder.execute("ALTER SEQUENCE imports_id_seq MAXVALUE 9223372036854775806")
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from labtool.cli import main; sys.argv[0] = 'labtool'; "
                             "main()", "--db", on_server["admin"], "restore-backup", str(on_server["backup"])],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        with psycopg.connect(url, autocommit=True) as watch:
            while proc.poll() is None:  # wait for the condition (the restore blocked on the lock), not for a time
                waiting = watch.execute("SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = 'Lock' "
                                        "AND query LIKE 'SELECT setval%'").fetchone()[0]
                if waiting:
                    break
                watch.execute("SELECT pg_sleep(0.05)")
            assert proc.poll() is None, proc.stderr.read().decode()
            # the restore's transaction holds every table emptied and refilled
            assert watch.execute("SELECT count(*) FROM pg_locks l JOIN pg_class c ON c.oid = l.relation "
                                 "WHERE c.relname = 'gyrations' AND l.mode = 'AccessExclusiveLock' AND l.granted"
                                 ).fetchone()[0] == 1
            proc.send_signal(signal.SIGKILL)
            proc.wait()
    finally:
        holder.rollback()
        holder.close()
    assert dump_store(url) == before  # waits for the server to roll back the killed transaction
    (saved,) = saved_copies(tmp_path)  # written before the tables were emptied: a whole copy
    assert len(table_rows(saved, "specimens")) == len(on_server["before"]["specimens"])
    saved.unlink()
    done = Runner(on_server["admin"])("restore-backup", on_server["backup"])  # the server is free again
    assert "restored from" in done.stdout


# --------------------------------------------------------------------- backup over an earlier one

def test_backup_writes_over_an_earlier_backup_only_with_force(store, tmp_path):
    """On both engines: an existing file needs --force and must be an SQLite backup; a refused
    backup leaves the file as it was, and no partial file stays in the folder."""
    target = tmp_path / "lab.db"
    store("backup", target)
    first = hashlib.sha256(target.read_bytes()).hexdigest()
    done = store("backup", target, expect=1)
    assert "already exists; expected a new file name (or --force to replace a backup labtool wrote)" in done.stderr
    assert hashlib.sha256(target.read_bytes()).hexdigest() == first
    with contextlib.chdir(ROOT):
        store("import", FHWA)
    store("backup", target, "--force")
    assert len(table_rows(target, "specimens")) == len(table_rows(store.db, "specimens"))
    if is_server_url(store.db):  # the copy's audit row names the file, not the temporary name it was written under
        conn = sqlite3.connect(target)
        details = conn.execute("SELECT details FROM audit_log WHERE action = 'migrate' AND entity = 'store' "
                               "AND entity_id = 'copy'").fetchall()
        conn.close()
        assert [json.loads(d)["to"] for d, in details] == [str(target.resolve())]
    notes = tmp_path / "notes.db"
    notes.write_text("not a store\n")
    done = store("backup", notes, "--force", expect=1)
    assert "is not a backup written by labtool" in done.stderr and notes.read_text() == "not a store\n"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
