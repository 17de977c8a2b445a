"""backup and check, and schema migrations from every earlier version with data."""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
import time

import pytest

from conftest import FHWA, ROOT, SAMPLE, Runner, dump_store
from labtool.cli import cli
from labtool.store.cli import register
from labtool.store.db import connect, latest_schema_version, migrate_schema, schema_files, split_sql, transaction
from labtool.store.maintenance import check

register(cli)
TEMPLATES = ROOT / "templates" / "import"


@pytest.fixture(scope="module")
def sample_file(tmp_path_factory):
    """The sample data and FHWA workbook, with one specimen and its Gmb replaced (built once)."""
    base = tmp_path_factory.mktemp("sample")
    run = Runner(base / "sample.db")
    run("import", SAMPLE / "paper-3N", FHWA)
    run("import", TEMPLATES / "run_template.xlsx")
    changed = base / "changed.csv"
    changed.write_text((TEMPLATES / "sgc_log_template.csv").read_text().replace("5,113.6", "5,113.5"))
    run("import", changed, "--replace")
    sqlite3.connect(run.db).execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
    return run.db


@pytest.fixture
def sample_store(sample_file, db_path, run):
    shutil.copy(sample_file, db_path)
    return run


# ---------------------------------------------------------------------------------- check

def test_check_passes_on_the_sample_data(sample_store):
    out = sample_store("check").stdout
    assert ": ok (" in out and "Gmb recomputed" in out
    report = json.loads(sample_store("check", "--json").stdout)
    assert report["ok"] and report["checked"]["gmb_recomputed"] >= 9 and report["checked"]["specimen_hash"] == 21
    n_gyrations = sqlite3.connect(sample_store.db).execute("SELECT count(*) FROM gyrations").fetchone()[0]
    assert report["checked"]["view_curve_rows"] == n_gyrations and report["checked"]["view_summary_rows"] == 21


@pytest.mark.parametrize("tamper,expected", [
    ("UPDATE gmb_results SET gmb = gmb + 0.01 WHERE specimen_id = '3N50-1'", "Gmb of specimen 3N50-1: stored"),
    ("UPDATE gmm_results SET mass_dry_g = mass_dry_g + 5 WHERE mix_id = '3N50' AND sample = '1'", "Gmm of mix 3N50 sample 1"),
    ("UPDATE gmb_results SET absorption_pct = 9 WHERE specimen_id = '3N50-1'", "water absorption"),
    ("UPDATE gyrations SET height_mm = height_mm - 0.1 WHERE specimen_id = '3N50-2' AND n = 50", "specimen 3N50-2: its stored rows"),
    ("UPDATE mixes SET pb_pct = 9 WHERE id = '3N30'", "mix 3N30: its stored rows"),
    ("DELETE FROM gyrations WHERE specimen_id = '3N30-1'", "specimen 3N30-1: has no gyration rows"),
    ("DROP TRIGGER audit_log_no_delete", "trigger audit_log_no_delete is missing"),
    ("DROP VIEW specimen_summary", "views specimen_summary missing"),
])
def test_check_lists_what_was_changed_behind_labtool(sample_store, db_path, tamper, expected):
    conn = sqlite3.connect(db_path)
    conn.execute(tamper)
    conn.commit()
    conn.close()
    result = sample_store("check", expect=1)
    assert expected in result.stderr, result.stderr
    assert str(db_path) in result.stderr and "Traceback" not in result.stderr
    assert "problems found" in result.stderr.splitlines()[-1]


def test_check_finds_orphans_and_broken_foreign_keys(sample_store, db_path):
    conn = sqlite3.connect(db_path)  # foreign keys off, as in a hand edit
    conn.execute("INSERT INTO gyrations (specimen_id, n, height_mm) VALUES ('GHOST', 0, 120)")
    conn.commit()
    conn.close()
    err = sample_store("check", expect=1).stderr
    assert "foreign key: gyrations" in err and "gyrations: rows of specimen 'GHOST'" in err


def test_check_of_a_damaged_file(tmp_path):
    from click.testing import CliRunner

    path = tmp_path / "store.db"
    conn = connect(path)
    conn.close()
    data = bytearray(path.read_bytes())
    data[100:4096] = b"\xff" * (4096 - 100)
    path.write_bytes(bytes(data))
    result = CliRunner().invoke(cli, ["--db", str(path), "check"])
    assert result.exit_code == 1 and str(path) in result.stderr and "Traceback" not in result.stderr


# --------------------------------------------------------------------------------- backup

def test_backup_copies_everything_and_refuses_to_overwrite(sample_store, db_path, tmp_path):
    target = tmp_path / "backup.db"
    out = sample_store("backup", target).stdout
    assert "backup of" in out and target.exists()
    assert not list(tmp_path.glob(".backup.db.partial-*"))
    source_rows = dump_store(db_path)
    assert dump_store(target) == source_rows
    assert sqlite3.connect(target).execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    before = target.read_bytes()
    err = sample_store("backup", target, expect=1).stderr
    assert "already exists" in err and "--force" in err
    assert target.read_bytes() == before
    sample_store("backup", target, "--force")
    assert dump_store(target) == source_rows
    report = check(sqlite3.connect(target))
    assert report.ok, report.problems
    assert "is the store itself" in sample_store("backup", db_path, "--force", expect=1).stderr
    assert "does not exist" in sample_store("backup", tmp_path / "nope" / "b.db", expect=1).stderr


def _write_logs(folder, n, prefix="BK"):
    from test_store_crash import write_logs
    return write_logs(folder, n, prefix)


def test_backup_while_another_process_imports_is_consistent(run, db_path, tmp_path):
    """Backups taken while a second process imports 30 files one command at a time: each is
    intact and holds a whole number of imports (each specimen with all its rows)."""
    run("import", TEMPLATES / "run_template.xlsx")
    logs = _write_logs(tmp_path / "logs", 30)
    script = ("import sys\nfrom labtool.store.db import connect\nfrom labtool.store.imports import import_files\n"
              "conn = connect(sys.argv[1])\nfor p in sys.argv[2:]:\n    import_files(conn, [p], command='bench')\n")
    proc = subprocess.Popen([sys.executable, "-c", script, str(db_path), *map(str, logs)], cwd=ROOT)
    backups = []
    try:
        while proc.poll() is None and len(backups) < 20:
            target = tmp_path / f"b{len(backups)}.db"
            run("backup", target)
            backups.append(target)
            time.sleep(0.02)
    finally:
        assert proc.wait(timeout=60) == 0
    assert backups
    for b in backups:
        conn = sqlite3.connect(b)
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
        per_file = conn.execute("SELECT s.id, count(g.n) FROM specimens s JOIN gyrations g ON g.specimen_id = s.id "
                                "WHERE s.id LIKE 'BK-%' GROUP BY s.id").fetchall()
        assert all(n == 41 for _, n in per_file)
        assert len(per_file) == conn.execute("SELECT count(*) FROM imports").fetchone()[0] - 1
        conn.close()


# ----------------------------------------------------------------------------- migrations

def test_split_sql_keeps_trigger_bodies_and_literals_whole():
    script = ("CREATE TABLE t (a TEXT); -- a comment; with a semicolon\n"
              "CREATE TRIGGER x BEFORE DELETE ON t BEGIN SELECT RAISE(ABORT, 'no; never'); END;\n"
              "INSERT INTO t VALUES ('a;b');\n-- trailing comment\n")
    parts = split_sql(script)
    assert len(parts) == 3 and parts[1].endswith("END;") and "'a;b'" in parts[2]


def _old_store(source_db, path, version: int) -> None:
    """A store at schema ``version`` holding the rows the source has in that version's tables
    (what labtool of that version had written for the same imports)."""
    conn = sqlite3.connect(path, isolation_level=None)
    migrate_schema(conn, path, upto=version)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == version
    tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
    conn.execute("ATTACH DATABASE ? AS src", (str(source_db),))
    conn.execute("BEGIN")
    for t in ("imports", "mixes", "gradations", "specimens", "gyrations", "gmm_results", "gmb_results", "superseded",
              *sorted(set(tables) - {"imports", "mixes", "gradations", "specimens", "gyrations", "gmm_results",
                                      "gmb_results", "superseded"})):
        if t == "audit_log":
            # the old store has its own 'migrate' rows already: the source's other rows after them
            cols = ", ".join(r[1] for r in conn.execute("PRAGMA main.table_info(audit_log)") if r[1] != "id")
            conn.execute(f"INSERT INTO main.audit_log ({cols}) SELECT {cols} FROM src.audit_log "
                         "WHERE action <> 'migrate' ORDER BY id")
        elif t in tables:  # the columns that version had (a later one may have added some)
            cols = ", ".join(r[1] for r in conn.execute(f"PRAGMA main.table_info({t})"))
            conn.execute(f"INSERT INTO main.{t} ({cols}) SELECT {cols} FROM src.{t}")
    conn.execute("COMMIT")
    conn.execute("DETACH DATABASE src")
    conn.close()


def _columns(path) -> dict[str, list[str]]:
    conn = sqlite3.connect(path)
    tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
    out = {t: [r[1] for r in conn.execute(f"PRAGMA table_info({t})")] for t in tables}
    conn.close()
    return out


def _add_calibration(path) -> None:
    conn = sqlite3.connect(path)
    conn.execute("""INSERT INTO calibrations (version, created_at, inputs_sha256, tool_version, libraries, command, settings,
                    options, tau_rp_curve, phi0_relation, correlations, diagnostics, summary)
                    VALUES (1, '2026-01-01T00:00:00+00:00', ?, '0.1.0', '{}', 'labtool calibrate', '{}', '{}', '{}', '{}',
                    '{}', '{}', '{"rmse": 0.4}')""", ("a" * 64,))
    conn.execute("INSERT INTO active_calibration (slot, version, activated_at) VALUES (1, 1, '2026-01-01T00:00:00+00:00')")
    conn.commit()
    conn.close()


@pytest.mark.parametrize("version", range(1, latest_schema_version()))
def test_migration_from_every_earlier_version_keeps_the_data(sample_store, db_path, tmp_path, version):
    old = tmp_path / f"v{version}.db"
    _old_store(db_path, old, version)
    if version >= 2:
        _add_calibration(old)
    before = dump_store(old)
    old_columns = _columns(old)
    conn = connect(old)  # migrates
    assert conn.execute("PRAGMA user_version").fetchone()[0] == latest_schema_version()
    after = dump_store(old, old_columns)  # the columns the old version had (later ones may add columns)
    for table, rows in before.items():
        if table == "audit_log":  # the migration adds its own rows
            assert set(rows) <= set(after[table])
            continue
        assert after[table] == rows, table
    report = check(conn)
    assert report.ok, [str(p) for p in report.problems]
    # before schema 3 the audit trail was filled from the import log: every record, the replace with its superseded row
    n_records = sum(conn.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in ("mixes", "specimens", "gmm_results", "gmb_results"))
    backfilled = "AND json_extract(details, '$.backfilled') IS NOT NULL" if version < 3 else ""  # else: as written
    assert conn.execute("SELECT count(*) FROM audit_log WHERE entity NOT IN ('file', 'store') AND action = 'import' "
                        f"{backfilled}").fetchone()[0] >= n_records
    replaced = conn.execute("SELECT * FROM audit_log WHERE action = 'replace' AND entity = 'specimen'").fetchall()
    assert [r["entity_id"] for r in replaced] == ["EXAMPLE-1"]
    assert json.loads(replaced[0]["replaced"])["import_id"] == 5  # run_template.xlsx, after the 4 sample files
    migrated = conn.execute("SELECT details FROM audit_log WHERE action = 'migrate'").fetchall()
    assert [json.loads(d[0])["from_version"] for d in migrated][-1] == latest_schema_version() - 1
    conn.close()


def test_a_store_newer_than_labtool_is_refused(tmp_path):
    path = tmp_path / "new.db"
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {len(schema_files()) + 1}")
    conn.close()
    from labtool.errors import LabtoolError
    with pytest.raises(LabtoolError, match="newer than this labtool"):
        connect(path)


def test_processes_opening_a_new_store_at_once_migrate_it_once(tmp_path):
    path = tmp_path / "fresh.db"
    script = "import sys\nfrom labtool.store.db import connect\nconnect(sys.argv[1]).close()\n"
    procs = [subprocess.Popen([sys.executable, "-c", script, str(path)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
             for _ in range(6)]
    errors = [p.communicate(timeout=60)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * 6, errors
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == latest_schema_version()
    # each step from the one that creates the audit trail on is recorded exactly once
    steps = [r[0] for r in conn.execute("SELECT json_extract(details, '$.to_version') FROM audit_log "
                                        "WHERE action = 'migrate' ORDER BY id")]
    assert steps == list(range(3, latest_schema_version() + 1))
    with transaction(connect(path)) as c:
        assert c.execute("SELECT count(*) FROM imports").fetchone()[0] == 0


def test_schema_files_are_the_numbered_sql_files_of_the_package():
    files = schema_files()
    assert [v for v, _ in files] == list(range(1, len(files) + 1))
    assert files[0][1].name == "001_initial.sql"
    assert "CREATE TABLE mixes" in files[0][1].read_text(encoding="utf-8")
    assert {f.name for _, f in files} == {p.name for p in (ROOT / "schemas").glob("[0-9][0-9][0-9]_*.sql")}


@pytest.mark.parametrize("package, expected", [("labtool.templates", "no schema files"),
                                               ("labtool.no_such_package", "installed without its schemas")])
def test_an_installation_without_schemas_fails_loudly_and_makes_no_store(tmp_path, monkeypatch, package, expected):
    import labtool.store.db as db

    monkeypatch.setattr(db, "SCHEMA_PACKAGE", package)
    with pytest.raises(RuntimeError, match=expected):
        schema_files()
    with pytest.raises(RuntimeError, match=expected):
        connect(tmp_path / "new.db")
    assert not (tmp_path / "new.db").exists()


def test_check_finds_a_view_that_disagrees_with_the_python_computation(sample_store, db_path, monkeypatch):
    """A curves view without the correction factor C (uncorrected %Gmm = 100·Gmb_est/Gmm), as
    a schema file that disagrees with the Python computation would make it (the comparison of
    schema objects, which reports the edited view, is left out here)."""
    monkeypatch.setattr("labtool.store.maintenance.schema_differences", lambda conn, version: [])
    conn = sqlite3.connect(db_path)
    sql = conn.execute("SELECT sql FROM sqlite_master WHERE name = 'curves'").fetchone()[0]
    assert "100.0 * correction * gmb_est / gmm" in sql
    conn.executescript("DROP VIEW curves; " + sql.replace("100.0 * correction * gmb_est / gmm", "100.0 * gmb_est / gmm") + ";")
    conn.close()
    problems = json.loads(sample_store("check", "--json", expect=1).stdout)["problems"]
    assert any("view curves, specimen 3N50-1, N = 0: pct_gmm 80.597" in p and "labtool computes" in p for p in problems)
    assert any("view specimen_summary, specimen 3N50-1: pct_gmm_final 96.745" in p and "computes 95.309" in p for p in problems)
    assert not any("FHWA" in p or "specimen 20RAP" in p for p in problems)  # curve-only specimens have no C
