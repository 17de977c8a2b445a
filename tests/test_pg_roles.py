"""Roles on a store on PostgreSQL, enforced by the server (labtool.store.roles): ``labtool
server init`` makes the schema and the roles technician, engineer and admin; a technician's
activation is refused by the server and labtool says so in one line; no password is ever
printed. Against a real server (tests/pgserver.py)."""

from __future__ import annotations

import psycopg
import pytest
from click.testing import CliRunner

from labtool import open as labtool_open
from labtool.cli import cli
from labtool.errors import StoreError
from labtool.store import audit
from labtool.store.db import connect, transaction
from labtool.store.engine import mask_url
from pgserver import pg_db, pg_server  # noqa: F401

SECRET = "s3cr3t-Pa55"
CALIBRATION = ("INSERT INTO calibrations (version, created_at, inputs_sha256, tool_version, libraries, command, settings, "
               "options, tau_rp_curve, phi0_relation, correlations, diagnostics, summary) "
               "VALUES (1, '2026-01-01T00:00:00+00:00', ?, '0.1.0', '{}', 'test', '{}', '{}', '{}', '{}', '{}', '{}', '{}')")


def labtool(*args: str):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def lab(pg_server, pg_db):  # noqa: F811
    """A store made by 'labtool server init' and one login user per role (password SECRET):
    {role: URL with the password}."""
    done = labtool("server", "init", pg_db)
    assert done.exit_code == 0, done.output
    dbname = pg_db.rsplit("/", 1)[1]
    users = {}
    for role in ("technician", "engineer", "admin"):
        user = f"{role[:3]}_{dbname}"  # roles are the server's: one set of users per test database
        pg_server.sql(f"CREATE ROLE {user} LOGIN PASSWORD '{SECRET}' IN ROLE {role}")
        users[role] = pg_server.url(dbname, user=user, password=SECRET)
    yield {"init": done, "superuser": pg_db, **users}
    for url in users.values():
        pg_server.sql(f"DROP OWNED BY {url.split('//')[1].split(':')[0]}", dbname)
        pg_server.sql(f"DROP ROLE {url.split('//')[1].split(':')[0]}")


def _calibrate_as(url: str) -> None:
    conn = connect(url)
    with transaction(conn):
        conn.execute(CALIBRATION, ("a" * 64,))
        audit.record(conn, "calibrate", "calibration", "1")
    conn.close()


def test_server_init_makes_the_schema_and_the_roles(lab, pg_server):  # noqa: F811
    out = lab["init"].output
    assert "labtool schema version 9; roles technician, engineer, admin" in out
    assert pg_server.password not in out and "***" in out
    with psycopg.connect(lab["superuser"]) as conn:
        owners = {r[0] for r in conn.execute("SELECT DISTINCT tableowner FROM pg_tables WHERE schemaname = 'public'")}
        members = conn.execute("SELECT pg_has_role('engineer', 'technician', 'MEMBER'), "
                               "pg_has_role('admin', 'engineer', 'MEMBER'), "
                               "pg_has_role('technician', 'engineer', 'MEMBER')").fetchone()
    assert owners == {"admin"}
    assert members == (True, True, False)
    again = labtool("server", "init", lab["superuser"])  # repeating it changes nothing
    assert again.exit_code == 0 and "schema version 9" in again.output


def test_a_technicians_activation_is_refused_by_the_server_in_one_line(lab):
    _calibrate_as(lab["engineer"])
    done = labtool("--db", lab["technician"], "calibrations", "activate", "1")
    assert done.exit_code == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    line = lines[0]
    assert "(role technician) may not activate a calibration: the server refused it" in line
    assert "expected a user of role engineer" in line
    assert SECRET not in done.output and SECRET not in done.stderr and ":***@" in line
    with psycopg.connect(lab["superuser"]) as conn:  # nothing was written: no pointer, no audit row
        assert conn.execute("SELECT count(*) FROM active_calibration").fetchone()[0] == 0
        assert conn.execute("SELECT count(*) FROM audit_log WHERE action = 'activate'").fetchone()[0] == 0


def test_an_engineer_activates(lab):
    _calibrate_as(lab["engineer"])
    done = labtool("--db", lab["engineer"], "calibrations", "activate", "1")
    assert done.exit_code == 0, done.output
    with psycopg.connect(lab["superuser"]) as conn:
        assert conn.execute("SELECT version FROM active_calibration").fetchone()[0] == 1


def test_the_server_refuses_a_technician_even_without_labtool(lab):
    """The rights are the server's: a technician's own SQL (psql, a script) is refused too."""
    _calibrate_as(lab["engineer"])
    with psycopg.connect(lab["technician"], autocommit=True) as conn:
        with pytest.raises(psycopg.errors.InsufficientPrivilege):
            conn.execute("INSERT INTO active_calibration (slot, version, activated_at) VALUES (1, 1, 'now')")
        with pytest.raises(psycopg.errors.InsufficientPrivilege):  # row-level security on the audit trail
            conn.execute("INSERT INTO audit_log (at, os_user, command, tool_version, action, entity, entity_id) "
                         "VALUES ('t', 'ana', 'psql', '-', 'approve', 'mix', 'M1')")
        with pytest.raises(psycopg.errors.InsufficientPrivilege):
            conn.execute("INSERT INTO specimen_exclusions VALUES ('S1', 'why', 't', 'ana')")
        with pytest.raises(psycopg.errors.InsufficientPrivilege):
            conn.execute("CREATE TABLE notes (x text)")
        # what a technician may do: read, and record an import
        assert conn.execute("SELECT count(*) FROM calibrations").fetchone()[0] == 1
        conn.execute("INSERT INTO audit_log (at, os_user, command, tool_version, action, entity, entity_id) "
                     "VALUES ('t', 'ana', 'psql', '-', 'import', 'file', 'a.xlsx')")


def test_a_technician_may_not_calibrate_an_engineer_may_not_migrate(lab):
    with pytest.raises(StoreError, match=r"\(role technician\) may not calibrate: .*expected a user of role engineer"):
        _calibrate_as(lab["technician"])
    conn = connect(lab["engineer"])
    with pytest.raises(StoreError, match=r"\(role engineer\) may not migrate the schema or a store: .*role admin"):
        with transaction(conn):
            audit.record(conn, "migrate", "store", "schema")
    conn.close()


def test_a_wrong_password_is_one_line_without_it(lab):
    url = lab["technician"].replace(SECRET, "not-the-" + SECRET)
    done = labtool("--db", url, "specimens")
    assert done.exit_code == 1
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "cannot connect to the PostgreSQL store" in done.stderr and "password authentication failed" in done.stderr
    assert SECRET not in done.stderr


@pytest.mark.parametrize("text, shown", [
    ("postgresql://ana:pw@host/lab", "postgresql://ana:***@host/lab"),
    ("postgresql://ana:p%40ss@host:5432/lab?sslmode=require", "postgresql://ana:***@host:5432/lab?sslmode=require"),
    ("postgresql://ana@host/lab", "postgresql://ana@host/lab"),
    ("postgresql:///lab?host=/run/postgresql", "postgresql:///lab?host=/run/postgresql"),
    ("postgresql://host/lab?user=ana&password=pw", "postgresql://host/lab?user=ana&password=***"),
    ("cannot open postgres://a:b@h/d (x); and postgresql://c:d@e/f", "cannot open postgres://a:***@h/d (x); and "
                                                                     "postgresql://c:***@e/f"),
    ("labtool.db", "labtool.db"),
    ("postgresql:/ana:pw@host/lab.partial", "postgresql:/ana:***@host/lab.partial"),  # through a file path
])
def test_mask_url(text, shown):
    assert mask_url(text) == shown


def test_an_admin_moves_a_store_in_and_a_technician_may_not(lab, tmp_path):
    from conftest import FHWA

    path = tmp_path / "lab.db"
    with labtool_open(path, create=True) as store:
        store.import_files([FHWA])
    refused = labtool("--db", path, "migrate", "--to", lab["technician"])
    assert refused.exit_code == 1 and len(refused.stderr.strip().splitlines()) == 1
    assert "(role technician) may not migrate the schema or a store" in refused.stderr and "role admin" in refused.stderr
    assert SECRET not in refused.stderr
    done = labtool("--db", path, "migrate", "--to", lab["admin"])
    assert done.exit_code == 0, done.output
    assert "9 specimens" in done.output and SECRET not in done.output
    readers = labtool("--db", lab["technician"], "specimens", "--mix", "20RAP")
    assert readers.exit_code == 0 and "20RAP-R1" in readers.output


def test_each_role_does_its_own_work_through_labtool(lab):
    from conftest import FHWA

    tech, eng = lab["technician"], lab["engineer"]
    imported = labtool("--db", tech, "import", FHWA)
    assert imported.exit_code == 0, imported.output
    assert "imported (fhwa_workbook): 3 mix, 9 specimen, 3 gmm" in imported.output
    for args, right in ((("exclude", "20RAP-R1", "--reason", "cracked"), "exclude or include specimens"),
                        (("approve", "20RAP", "--by", "A. Tech"), "approve sheets"),
                        (("delete", "20RAP-R2", "--reason", "wrong bag"), "delete records")):
        refused = labtool("--db", tech, *args)
        assert refused.exit_code == 1, refused.output
        assert len(refused.stderr.strip().splitlines()) == 1, refused.stderr
        assert f"(role technician) may not {right}" in refused.stderr and "role engineer" in refused.stderr
    with psycopg.connect(lab["superuser"]) as conn:
        assert conn.execute("SELECT count(*) FROM specimens").fetchone()[0] == 9  # the refused delete deleted nothing
    for args in (("exclude", "20RAP-R1", "--reason", "cracked"), ("approve", "20RAP", "--by", "A. Engineer"),
                 ("delete", "20RAP-R2", "--reason", "wrong bag"), ("restore", "20RAP-R2")):
        done = labtool("--db", eng, *args)
        assert done.exit_code == 0, done.output
    with psycopg.connect(lab["superuser"]) as conn:
        actions = [r[0] for r in conn.execute("SELECT action FROM audit_log WHERE action <> 'migrate' ORDER BY id")]
        assert conn.execute("SELECT count(*) FROM specimens").fetchone()[0] == 9  # deleted, then restored
        assert conn.execute("SELECT count(*) FROM superseded").fetchone()[0] >= 1
    assert actions.count("import") == 1 + 3 + 9 + 3
    assert [a for a in actions if a != "import"][:3] == ["exclude", "approve", "delete"]
    assert actions[-1] == "restore"


def test_a_technician_replaces_a_corrected_log_and_the_old_one_is_kept(lab, tmp_path):
    from conftest import SAMPLE

    production = SAMPLE / "production-9.5"
    tech = lab["technician"]
    assert labtool("--db", tech, "import", production / "mix.csv", production / "rice.csv").exit_code == 0
    log = production / "logs" / "PLANT-9.5-00001.csv"
    assert labtool("--db", tech, "import", log).exit_code == 0
    corrected = tmp_path / log.name
    corrected.write_text(log.read_text().replace("\n5,124.5\n", "\n5,124.6\n"))
    done = labtool("--db", tech, "import", "--replace", corrected)
    assert done.exit_code == 0, done.output
    with psycopg.connect(lab["superuser"]) as conn:
        assert conn.execute("SELECT height_mm FROM gyrations WHERE specimen_id = 'PLANT-9.5-00001' AND n = 5"
                            ).fetchone()[0] == 124.6
        (snapshot,) = conn.execute("SELECT snapshot FROM superseded WHERE entity = 'specimen'").fetchone()
        assert '"n": 5, "height_mm": 124.5' in snapshot  # the replaced log stays retrievable
        assert conn.execute("SELECT count(*) FROM audit_log WHERE action = 'replace'").fetchone()[0] >= 1
