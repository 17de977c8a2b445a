"""Moving a store between engines: ``labtool migrate --to URL`` and ``--from URL`` copy every
record, superseded record, calibration version and the audit trail; a round trip SQLite ->
PostgreSQL -> SQLite gives back the same tables; ``labtool check --against`` compares both
sides and names a table that differs. Against a real server (tests/pgserver.py)."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

import labtool
from conftest import FHWA, SAMPLE
from labtool.cli import cli
from labtool.store.transfer import ORDER, TABLES
from pgserver import pg_db, pg_server  # noqa: F401


def labtool_cli(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def source(tmp_path):
    """An SQLite store with something in every kind of table: records, a rename and a
    deletion (superseded records), an exclusion, an approval, two calibration versions (the
    first active)."""
    path = tmp_path / "lab.db"
    with labtool.open(path, create=True) as store:
        store.import_files([FHWA, SAMPLE / "paper-3N", SAMPLE / "production-9.5"])
        store.rename("3N50-4", "3N50-4b")
        store.delete("3N30-4", reason="dropped on the floor")
        store.exclude("3N50-2", "cracked")
        store.approve("3N50", "A. Engineer", "reviewed")
        store.calibrate(["3N30", "3N50", "3N100"])
        store.calibrate()
        store.activate_calibration(1)
    return path


def table_rows(target, table: str) -> list[tuple]:
    """Every row of ``table`` in key order; ``audit_log`` without ids and migration rows (each
    store records its own)."""
    with labtool.open(target) as store:
        cursor = store.conn.execute(f"SELECT * FROM {table} ORDER BY {ORDER[table]}")
        names = [d[0] for d in cursor.description]
        rows = [tuple(r) for r in cursor.fetchall()]
    if table == "audit_log":
        action, at = names.index("action"), names.index("id")
        rows = [tuple(v for i, v in enumerate(r) if i != at) for r in rows if r[action] != "migrate"]
    return rows


def test_a_round_trip_sqlite_postgresql_sqlite_gives_back_every_table(source, pg_db, tmp_path):  # noqa: F811
    assert labtool_cli("server", "init", pg_db).exit_code == 0
    to = labtool_cli("--db", source, "migrate", "--to", pg_db)
    assert to.exit_code == 0, to.output
    specimens = len(table_rows(source, "specimens"))
    assert f"({specimens} specimens, 2 calibration versions" in to.output and ":***@" in to.output
    back = tmp_path / "back.db"
    fro = labtool_cli("--db", back, "migrate", "--from", pg_db)
    assert fro.exit_code == 0, fro.output
    kinds = set()
    for table in TABLES:
        original = table_rows(source, table)
        assert table_rows(pg_db, table) == original, table
        assert table_rows(back, table) == original, table
        if original:
            kinds.add(table)
    # the test's store exercises what matters: superseded records, calibration versions, history
    assert {"superseded", "calibrations", "calibration_specimens", "active_calibration", "specimen_exclusions",
            "gyrations", "audit_log"} <= kinds
    with labtool.open(back) as store:
        assert store.calibration().version == 1  # the active version stays the active one
        assert len(store.calibrations()) == 2
        moves = store.conn.execute("SELECT details FROM audit_log WHERE action = 'migrate' AND entity_id = 'copy'").fetchall()
        assert len(moves) == 2  # each copy is in the history
        assert store.check().ok, store.check().problems
    check = labtool_cli("--db", back, "check", "--against", pg_db)
    assert check.exit_code == 0, check.output
    assert "the two stores hold the same rows in all 18 tables" in check.output


def test_the_copy_on_the_server_goes_on_working(source, pg_db):  # noqa: F811
    assert labtool_cli("--db", source, "migrate", "--to", pg_db).exit_code == 0
    with labtool.open(pg_db) as store:
        before = store.conn.execute("SELECT max(id) FROM imports").fetchone()[0]
        done = store.import_files([SAMPLE / "design-3N50" / "trials.xlsx"])
        assert done.files[0].import_id == before + 1  # ids go on after the copied ones
        assert store.import_files([FHWA]).files[0].status.startswith("already imported (#1,")
        assert store.history("3N50-4b")[-1]["action"] == "rename"


def test_check_against_names_the_table_that_differs(source, pg_db):  # noqa: F811
    assert labtool_cli("--db", source, "migrate", "--to", pg_db).exit_code == 0
    with labtool.open(pg_db) as store:
        store.conn.execute("UPDATE gmb_results SET gmb = gmb + 0.001 WHERE specimen_id = '3N50-1'")
    done = labtool_cli("--db", source, "check", "--against", pg_db)
    assert done.exit_code == 1
    assert "gmb_results" in done.stderr and "1 of 18 tables differ" in done.stderr
    assert "gyrations" not in done.stderr


def test_a_target_holding_data_is_refused_and_left_as_it_was(source, pg_db, tmp_path):  # noqa: F811
    assert labtool_cli("--db", source, "migrate", "--to", pg_db).exit_code == 0
    rows = {t: len(table_rows(pg_db, t)) for t in TABLES}
    again = labtool_cli("--db", source, "migrate", "--to", pg_db)
    assert again.exit_code == 1
    assert len(again.stderr.strip().splitlines()) == 1
    assert "already holds data" in again.stderr and "nothing was copied" in again.stderr
    assert {t: len(table_rows(pg_db, t)) for t in TABLES} == rows
    usage = labtool_cli("--db", source, "migrate")
    assert usage.exit_code == 2


def test_backup_of_a_store_on_the_server_is_a_checked_sqlite_copy(source, pg_db, tmp_path):  # noqa: F811
    assert labtool_cli("--db", source, "migrate", "--to", pg_db).exit_code == 0
    copy = tmp_path / "backup.db"
    done = labtool_cli("--db", pg_db, "backup", copy)
    assert done.exit_code == 0, done.output
    assert f"{copy}: backup of postgresql://postgres:***@" in done.output
    for table in TABLES:
        assert table_rows(copy, table) == table_rows(source, table), table
    assert labtool_cli("--db", copy, "check").exit_code == 0
    checked = labtool_cli("--db", pg_db, "check")  # the full check, on the server's own rows
    assert checked.exit_code == 0 and ": ok (foreign keys, schema" in checked.output, checked.output
    refused = labtool_cli("--db", pg_db, "browse")  # Datasette reads SQLite files: one line, what to do instead
    assert refused.exit_code == 1 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr
    assert ("'browse' works on an SQLite store; on PostgreSQL browse its SQLite copy ('labtool backup copy.db', "
            "then 'labtool --db copy.db browse')") in refused.stderr
