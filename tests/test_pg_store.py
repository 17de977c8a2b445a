"""The same work through ``labtool.open`` on both engines gives the same results: the sample
data imported into an SQLite file and into a PostgreSQL database (a real server,
tests/pgserver.py) list the same mixes, specimens and curves, calibrate to the same
parameters and write the same sheet."""

from __future__ import annotations

import uuid

import pandas as pd
import pytest
from click.testing import CliRunner

import labtool
from conftest import FHWA, SAMPLE
from labtool.cli import cli
from labtool.errors import StoreError
from pgserver import pg_server  # noqa: F401

FILES = [FHWA, SAMPLE / "paper-3N"]


@pytest.fixture(scope="module")
def stores(pg_server, tmp_path_factory):  # noqa: F811
    """{engine: Store} after the same import and calibration on each."""
    name = "m_" + uuid.uuid4().hex[:12]
    pg_server.sql(f"CREATE DATABASE {name}")
    opened = {"sqlite": labtool.open(tmp_path_factory.mktemp("lite") / "store.db", create=True),
              "postgresql": labtool.open(pg_server.url(name), create=True)}
    results = {}
    for engine, store in opened.items():
        results[engine] = {"import": store.import_files(FILES), "calibrate": store.calibrate()}
    yield opened, results
    for store in opened.values():
        store.close()
    pg_server.sql(f"DROP DATABASE {name} WITH (FORCE)")


def _same_frames(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b) > 0
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), check_dtype=False, rtol=1e-12)


def test_the_store_on_postgresql_is_a_postgresql_database(stores, pg_server):  # noqa: F811
    opened, _ = stores
    assert opened["postgresql"].conn.engine == "postgresql"
    assert opened["postgresql"].conn.execute("SELECT count(*) FROM specimens").fetchone()[0] == 20
    assert pg_server.password not in repr(opened["postgresql"]) and ":***@" in repr(opened["postgresql"])


def test_imports_report_the_same_outcomes(stores):
    _, results = stores
    lite, pg = (results[e]["import"] for e in ("sqlite", "postgresql"))
    assert [(o.status, o.added, o.warnings) for o in pg.files] == [(o.status, o.added, o.warnings) for o in lite.files]
    assert sum(o.added.get("specimen", 0) for o in pg.files) == 20


def test_the_same_mixes_specimens_and_curves(stores):
    opened, _ = stores
    lite, pg = opened["sqlite"], opened["postgresql"]
    _same_frames(lite.mixes(), pg.mixes())
    _same_frames(lite.specimens(), pg.specimens())
    _same_frames(lite.curves(), pg.curves())
    # one value by hand from the log: 3N50-1's last height is the one stored
    assert pg.curve("3N50-1").to_frame()["height_mm"].iloc[-1] == lite.curve("3N50-1").to_frame()["height_mm"].iloc[-1]


def test_the_same_volumetrics_and_qc(stores):
    opened, _ = stores
    _same_frames(opened["sqlite"].volumetrics("3N50").to_frame(), opened["postgresql"].volumetrics("3N50").to_frame())
    assert opened["postgresql"].qc("3N50").to_json_dict() == opened["sqlite"].qc("3N50").to_json_dict()


def test_the_same_calibration(stores):
    opened, results = stores
    lite, pg = (results[e]["calibrate"].calibration for e in ("sqlite", "postgresql"))
    assert pg.inputs_sha256 == lite.inputs_sha256  # the same specimens and settings went in
    assert set(pg.parameters) == set(lite.parameters)
    for name, p in lite.parameters.items():
        assert pg.parameters[name].value == pytest.approx(p.value, rel=1e-9, abs=1e-12), name
    assert results["postgresql"]["calibrate"].stored and results["postgresql"]["calibrate"].activated
    stored = opened["postgresql"].calibration()
    assert stored is not None and stored.version == 1
    assert {n: p.value for n, p in stored.parameters.items()} == {n: p.value for n, p in pg.parameters.items()}


def test_a_file_imported_again_is_recognised_by_its_hash(stores):
    opened, _ = stores
    again = opened["postgresql"].import_files([FHWA])
    assert again.files[0].status.startswith("already imported (#1,")


def test_the_same_sheet(stores, tmp_path):
    opened, _ = stores
    texts = {}
    for engine, store in opened.items():
        written = store.report("3N50", tmp_path / f"{engine}.html", format="html")
        assert not isinstance(written, list)
        texts[engine] = written.path.read_text()
    assert "3N50-1" in texts["postgresql"]
    assert texts["postgresql"] == texts["sqlite"]


def test_the_command_line_takes_the_url_and_never_shows_its_password(stores, pg_server):  # noqa: F811
    opened, _ = stores
    url = opened["postgresql"].url
    done = CliRunner().invoke(cli, ["--db", url, "history", "3N50-1"], catch_exceptions=False)
    assert done.exit_code == 0, done.output
    assert "import specimen 3N50-1" in done.output
    lines = CliRunner().invoke(cli, ["--db", url, "specimens", "--mix", "3N50"], catch_exceptions=False).output
    assert "3N50-1" in lines
    commands = [r[0] for r in opened["postgresql"].conn.execute("SELECT DISTINCT command FROM audit_log")]
    assert all(pg_server.password not in c for c in commands)


def test_the_audit_trail_records_a_url_without_its_password(monkeypatch):
    from labtool.store.audit import current_command

    monkeypatch.setattr("sys.argv", ["labtool", "--db", "postgresql://ana:Secret1@dbhost/lab", "import", "run.xlsx"])
    assert current_command() == "labtool --db postgresql://ana:***@dbhost/lab import run.xlsx"


def test_a_connection_the_server_ends_is_one_line(pg_server, tmp_path):  # noqa: F811
    name = "k_" + uuid.uuid4().hex[:12]
    pg_server.sql(f"CREATE DATABASE {name}")
    try:
        store = labtool.open(pg_server.url(name), create=True)
        pid = store.conn.execute("SELECT pg_backend_pid()").fetchone()[0]
        pg_server.sql(f"SELECT pg_terminate_backend({pid})")  # an administrator, or a restart, ends it
        with pytest.raises(StoreError) as caught:
            store.specimens()
        (line,) = caught.value.lines()
        assert "lost the connection to the server" in line and pg_server.password not in line
        store.close()
    finally:
        pg_server.sql(f"DROP DATABASE {name} WITH (FORCE)")


@pytest.mark.parametrize("sqlite_sql, with_params, pg_sql", [
    ("SELECT * FROM specimens WHERE id = ? AND mix_id = ?", True, "SELECT * FROM specimens WHERE id = %s AND mix_id = %s"),
    ("SELECT '?', 'it''s ?' FROM t WHERE a = ?", True, "SELECT '?', 'it''s ?' FROM t WHERE a = %s"),
    ("SELECT * FROM t WHERE id LIKE ? ESCAPE '\\' AND note LIKE '%x%'", True,
     "SELECT * FROM t WHERE id LIKE %s ESCAPE '\\' AND note LIKE '%%x%%'"),
    ("SELECT 100 % 7, '50%'", False, "SELECT 100 % 7, '50%'"),
    ("INSERT OR IGNORE INTO t (a) VALUES (?);", True, "INSERT INTO t (a) VALUES (%s) ON CONFLICT DO NOTHING"),
])
def test_the_adapter_translates_sqlites_dialect(sqlite_sql, with_params, pg_sql):
    from labtool.store.engine import translate

    assert translate(sqlite_sql, with_params) == pg_sql


def test_unfinished_dem_runs_of_a_store_on_a_server_live_in_the_current_folder(stores, tmp_path, monkeypatch):
    opened, _ = stores
    monkeypatch.chdir(tmp_path)
    name = opened["postgresql"].url.rsplit("/", 1)[1]
    assert opened["postgresql"]._dem_root() == tmp_path / f"{name}.dem"
    assert opened["postgresql"].dem_runs() == []  # nothing stored, nothing unfinished, no folder made
    assert not (tmp_path / f"{name}.dem").exists()
