"""The schema on PostgreSQL (schemas/postgresql/NNN_*.sql, translations of schemas/NNN_*.sql)
cannot drift from SQLite's: after migrating, both engines' catalogs hold the same tables,
columns, keys, indexes, views and triggers, and the triggers refuse and record the same
things. Against a real server (tests/pgserver.py)."""

from __future__ import annotations

import json
import sqlite3

import psycopg
import pytest

from labtool.store import engine
from labtool.store.catalog import pg_catalog as _pg_catalog, sqlite_catalog
from labtool.store.db import connect, latest_schema_version, migrate_schema
from pgserver import pg_db, pg_server  # noqa: F401

PG_ONLY_TABLES = frozenset({engine.VERSION_TABLE})


def _sqlite_store() -> sqlite3.Connection:
    conn = sqlite3.connect(":memory:", isolation_level=None)
    conn.execute("PRAGMA foreign_keys = ON")
    migrate_schema(conn, "reference")
    return conn


def pg_catalog(conn) -> dict:
    return _pg_catalog(conn, PG_ONLY_TABLES)


@pytest.fixture
def pg_store(pg_db):  # noqa: F811
    conn = connect(pg_db)
    yield conn
    conn.close()


def test_postgresql_store_migrates_to_the_latest_version_once(pg_db):  # noqa: F811
    conn = connect(pg_db)
    assert engine.schema_version(conn) == latest_schema_version() == 9
    conn.close()
    again = connect(pg_db)  # nothing left to apply
    rows = again.execute(f"SELECT version, file FROM {engine.VERSION_TABLE} ORDER BY version").fetchall()
    assert [r[0] for r in rows] == list(range(1, 10))
    assert rows[0]["file"] == "001_initial.sql"
    migrations = again.execute("SELECT details FROM audit_log WHERE action = 'migrate' ORDER BY id").fetchall()
    assert len(migrations) == 7  # 003 (which makes audit_log) to 009
    again.close()


def test_both_engines_have_the_same_catalog(pg_store):
    sqlite_cat = sqlite_catalog(_sqlite_store())
    pg_cat = pg_catalog(pg_store)
    assert (len(sqlite_cat["tables"]), len(sqlite_cat["triggers"]), len(sqlite_cat["indexes"]), len(sqlite_cat["views"]),
            sum(map(len, sqlite_cat["foreign_keys"].values()))) == (18, 21, 9, 3, 18)
    for part in ("tables", "columns", "primary_keys", "foreign_keys", "indexes", "views", "triggers"):
        assert pg_cat[part] == sqlite_cat[part], part


def test_the_catalog_comparison_sees_a_drifted_column(pg_store):
    pg_store.execute("ALTER TABLE specimens ADD COLUMN operator_note text")
    assert pg_catalog(pg_store)["columns"]["specimens"] != sqlite_catalog(_sqlite_store())["columns"]["specimens"]


CALIBRATION = ("INSERT INTO calibrations (version, created_at, inputs_sha256, tool_version, libraries, command, settings, "
               "options, tau_rp_curve, phi0_relation, correlations, diagnostics, summary) "
               "VALUES (1, '2026-01-01T00:00:00+00:00', ?, '0.1.0', '{}', 'test', '{}', '{}', '{}', '{}', '{}', '{}', '{}')")
IMPORT = ("INSERT INTO imports (file_name, sha256, kind, imported_at, tool_version, os_user, command, row_counts) "
          "VALUES ('a.xlsx', ?, 'run_workbook', '2026-01-01T00:00:00+00:00', '0.1.0', 'ana', 'test', '{}')")


def _refusal(conn, sql: str, errors) -> str:
    with pytest.raises(errors) as caught:
        conn.execute(sql)
    return str(caught.value).splitlines()[0]


@pytest.mark.parametrize("statement", ["UPDATE calibrations SET command = 'x'", "DELETE FROM calibrations",
                                       "UPDATE imports SET kind = 'x'", "DELETE FROM imports",
                                       "UPDATE audit_log SET action = 'x'", "DELETE FROM audit_log"])
def test_immutable_rows_are_refused_with_the_same_message(pg_store, statement):
    lite = _sqlite_store()
    for conn in (lite, pg_store):
        conn.execute(CALIBRATION, ("a" * 64,))
        conn.execute(IMPORT, ("b" * 64,))
        conn.execute("INSERT INTO audit_log (at, os_user, command, tool_version, action, entity, entity_id) "
                     "VALUES ('2026-01-01', 'ana', 'test', '0.1.0', 'import', 'file', 'a.xlsx')")
    expected = _refusal(lite, statement, sqlite3.IntegrityError)
    got = _refusal(pg_store, statement, psycopg.errors.RestrictViolation)
    assert got == expected
    assert "cannot be" in got or "stays" in got


def test_a_delete_outside_labtool_is_recorded_on_both_engines(pg_store):
    lite = _sqlite_store()
    recorded = []
    for conn in (lite, pg_store):
        conn.execute(IMPORT, ("c" * 64,))
        conn.execute("INSERT INTO mixes (id, import_id, content_sha256, binder_viscosity_pa_s, "
                     "binder_viscosity_defaulted) VALUES ('M1', 1, 'h', 0.17, 1)")
        conn.execute("DELETE FROM mixes WHERE id = 'M1'")
        row = conn.execute("SELECT action, entity, entity_id, mix_id, import_id, command, os_user, details "
                           "FROM audit_log WHERE entity = 'mix'").fetchall()
        recorded.append([(*r[:7], json.loads(r[7])) for r in row])
    assert recorded[0] == recorded[1]
    assert recorded[1][0][:7] == ("delete", "mix", "M1", "M1", 1, "DELETE outside labtool", "unknown")


def test_the_views_compute_the_same_densities_on_both_engines(pg_store):
    lite = _sqlite_store()
    # one 150 mm specimen of 4700 g with three heights, Gmb 2.40 and two Rice results
    for conn in (lite, pg_store):
        conn.execute(IMPORT, ("d" * 64,))
        conn.execute("INSERT INTO mixes (id, import_id, content_sha256, binder_viscosity_pa_s, "
                     "binder_viscosity_defaulted, ndes) VALUES ('M1', 1, 'h', 0.17, 1, 2)")
        conn.execute("INSERT INTO specimens (id, mix_id, import_id, content_sha256, curve_kind, mass_g, diameter_mm) "
                     "VALUES ('S1', 'M1', 1, 'h', 'heights', 4700, 150)")
        for n, h in ((0, 130.0), (1, 125.0), (2, 118.0)):
            conn.execute("INSERT INTO gyrations (specimen_id, n, height_mm) VALUES (?, ?, ?)", ("S1", n, h))
        conn.execute("INSERT INTO gmb_results (specimen_id, import_id, method, gmb) VALUES ('S1', 1, 'value', 2.40)")
        conn.execute("INSERT INTO gmm_results (mix_id, sample, import_id, method, gmm) VALUES ('M1', 'a', 1, 'value', 2.50)")
        conn.execute("INSERT INTO gmm_results (mix_id, sample, import_id, method, gmm) VALUES ('M1', 'b', 1, 'value', 2.52)")
    lite_rows = [tuple(r) for r in lite.execute("SELECT * FROM curves ORDER BY gyration")]
    pg_rows = [tuple(r) for r in pg_store.execute("SELECT * FROM curves ORDER BY gyration")]
    assert len(pg_rows) == 3
    for a, b in zip(lite_rows, pg_rows):
        assert a[:3] == b[:3]
        assert b[4:] == pytest.approx(a[4:], rel=1e-12)
    # by hand at N = 2: the correction is 1 (Gmb measured at the final height), so
    # %Gmm = 100 * 2.40 / 2.51
    assert pg_rows[2][5] == pytest.approx(100 * 2.40 / 2.51, rel=1e-12)
    lite_sum = tuple(lite.execute("SELECT * FROM specimen_summary").fetchone())
    pg_sum = tuple(pg_store.execute("SELECT * FROM specimen_summary").fetchone())
    assert len(pg_sum) == len(lite_sum)
    for a, b in zip(lite_sum, pg_sum):
        assert b == (pytest.approx(a, rel=1e-12) if isinstance(a, float) else a)
    assert pg_sum[-1] == pytest.approx(100 * 2.40 / 2.51, rel=1e-12)  # %Gmm at the mix's Ndes = 2


def _statements(path) -> list[str]:
    text = "\n".join(line for line in path.read_text().splitlines() if not line.lstrip().startswith("--"))
    return [" ".join(s.split()) for s in text.split(";") if s.strip()]


def test_the_views_are_the_same_sql_on_both_engines():
    from conftest import ROOT

    assert _statements(ROOT / "schemas" / "postgresql" / "006_views.sql") == _statements(ROOT / "schemas" / "006_views.sql")


def test_every_sqlite_schema_file_has_its_translation():
    files = engine.pg_schema_files()
    assert [v for v, _ in files] == list(range(1, latest_schema_version() + 1))
    assert all(f.read_text().startswith("-- labtool store on PostgreSQL, schema version") for _, f in files)
