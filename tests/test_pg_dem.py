"""The DEM commands on a store on a PostgreSQL server (a real one, tests/pgserver.py): `dem run`
interrupted after its first gyration keeps a resumable run folder in the current folder,
named after the database (a store on a server has no folder beside it, docs/dem.md), and
stores nothing; `dem resume` finishes and stores it whole and removes only its own folder;
`dem show`, `calibrate --eq7-from-dem` and `dem delete` read and change the stored run.

One run of test_dem.py's smoke scene (300 grains, 2 gyrations, seed 1) for the module."""

from __future__ import annotations

import contextlib
import json
import uuid

import pytest

from conftest import PAPER_RUN, Runner
from engines import rows
from pgserver import pg_db, pg_server  # noqa: F401

RUN = "pg-300g"


@pytest.fixture(scope="module")
def server_run(pg_server, tmp_path_factory):  # noqa: F811
    """`dem run` on a server's store, interrupted after gyration 1 (as Ctrl-C would), in a
    fresh current folder: (runner, URL, database name, folder, interrupted result)."""
    import labtool.dem.cli as dem_cli

    name = "dem_" + uuid.uuid4().hex[:12]
    pg_server.sql(f"CREATE DATABASE {name}")
    url = pg_server.url(name)
    here = tmp_path_factory.mktemp("cwd")
    (here / f"{name}.dem").mkdir()
    (here / f"{name}.dem" / "notes.txt").write_text("a user's file\n")  # not labtool's: left alone

    def stop_after_first(line):
        if "gyration 1/2" in line:
            raise KeyboardInterrupt

    run = Runner(url)
    with contextlib.chdir(here), pytest.MonkeyPatch.context() as mp:
        run("import", PAPER_RUN)
        mp.setattr(dem_cli, "progress_to_stderr", stop_after_first)
        stopped = run("dem", "run", "--grains", "300", "--gyrations", "2", "--seed", "1", "--name", RUN, expect=130)
        mp.undo()
        yield run, url, name, here, stopped
    pg_server.sql(f"DROP DATABASE {name} WITH (FORCE)")


def test_an_interrupted_run_on_a_server_is_kept_beside_in_the_current_folder_and_not_stored(server_run):
    run, url, name, here, stopped = server_run
    folder = here / f"{name}.dem" / RUN
    assert f"the run is kept in {folder}" in stopped.stderr
    state = json.loads((folder / "state.json").read_text())
    assert [r["gyration"] for r in state["rows"]] == [0, 1]
    assert rows(url, "SELECT count(*) FROM dem_runs") == [(0,)]
    assert rows(url, "SELECT count(*) FROM dem_phi") == [(0,)]
    listed = json.loads(run("dem", "list", "--json").stdout)
    assert listed == [{"run": RUN, "status": "unfinished", "done_gyrations": 1, "gyrations": 2, "grains": 300}]


def test_resume_stores_the_run_whole_and_removes_only_its_own_folder(server_run):
    run, url, name, here, _ = server_run
    folder = here / f"{name}.dem" / RUN
    before = json.loads((folder / "state.json").read_text())["rows"]
    resumed = json.loads(run("dem", "resume", RUN, "--json").stdout)
    assert resumed["sessions"] == 2 and resumed["phi"][:2] == [r["phi"] for r in before]  # bitwise
    assert resumed["phi"][0] < resumed["phi"][2] and resumed["escaped"] == 0
    assert not folder.exists()
    assert (here / f"{name}.dem" / "notes.txt").read_text() == "a user's file\n"
    stored = rows(url, "SELECT id, seed, ranks, sessions, grains FROM dem_runs")
    assert stored == [(RUN, 1, 1, 2, 300)]
    phi = rows(url, "SELECT gyration, phi FROM dem_phi WHERE run_id = ? ORDER BY gyration", (RUN,))
    assert phi == [(n, p) for n, p in enumerate(resumed["phi"])]
    shown = json.loads(run("dem", "show", RUN, "--json").stdout)
    assert shown["phi"] == resumed["phi"] and shown["fit"] == resumed["fit"]
    assert json.loads(run("dem", "list", "--json").stdout)[0]["status"] == "stored"
    assert "already stored" in run("dem", "run", "--grains", "300", "--gyrations", "1", "--name", RUN,
                                   expect=1).stderr


def test_calibrate_takes_eq7_from_the_run_stored_on_the_server(server_run):
    run, url, _, _, _ = server_run
    rec = json.loads(run("dem", "show", RUN, "--json").stdout)
    out = json.loads(run("calibrate", "--eq7-from-dem", RUN, "--activate-anyway", "--json").stdout)
    assert out["eq7_source"]["run"] == RUN
    version = out["calibration"]["version"]
    shown = json.loads(run("calibrations", "show", str(version), "--json").stdout)
    assert shown["settings"]["eq7_source"]["c"] == pytest.approx(rec["fit"]["global"]["log"]["c"], rel=1e-12)
    settings = rows(url, "SELECT settings FROM calibrations WHERE version = ?", (version,))[0][0]
    assert json.loads(settings)["eq7_source"]["run"] == RUN


def test_delete_removes_the_stored_run_and_keeps_it_in_the_audit_trail(server_run, tmp_path):
    run, url, _, _, _ = server_run
    saved = tmp_path / "run.json"
    saved.write_text(run("dem", "show", RUN, "--json").stdout)
    n_rows = rows(url, "SELECT count(*) FROM dem_phi WHERE run_id = ?", (RUN,))[0][0]
    assert n_rows == 3
    out = json.loads(run("dem", "delete", RUN, "--json").stdout)
    assert out == {"deleted": RUN, "rows": 3, "rows_kept": 3}
    assert rows(url, "SELECT count(*) FROM dem_runs") == [(0,)]
    assert rows(url, "SELECT count(*) FROM dem_phi") == [(0,)]
    kept = rows(url, "SELECT details FROM audit_log WHERE action = 'delete' AND entity = 'dem_run' AND entity_id = ?",
                (RUN,))
    assert len(kept) == 1 and json.loads(kept[0][0])["row_count"] == 3
    history = json.loads(run("history", RUN, "--json").stdout)
    assert [e["action"] for e in history] == ["simulate", "delete"]
    assert [r["phi"] for r in history[-1]["details"]["rows"]] == json.loads(saved.read_text())["phi"]
    # the append-only guards are back: a deletion outside labtool is refused
    import psycopg

    assert "imported 1 DEM run(s)" in run("dem", "import", saved).stdout
    with pytest.raises(psycopg.Error, match="stored DEM runs are not deleted"):
        with psycopg.connect(url, autocommit=True) as conn:
            conn.execute("DELETE FROM dem_phi WHERE run_id = %s", (RUN,))


def test_on_a_server_with_roles_only_an_admin_deletes_a_stored_run(pg_server, pg_db):  # noqa: F811
    """Stored runs are append-only to everyone but the tables' owner: an engineer stores a run
    (dem import) but its deletion is refused in one line with nothing changed; an admin's works."""
    from conftest import SAMPLE
    from engines import dump_store

    assert Runner("")("server", "init", pg_db).exit_code == 0
    dbname = pg_db.rsplit("/", 1)[1]
    urls = {}
    for role in ("engineer", "admin"):
        user = f"{role[:3]}_{dbname}"
        pg_server.sql(f"CREATE ROLE {user} LOGIN PASSWORD 'pw' IN ROLE {role}")
        urls[role] = pg_server.url(dbname, user=user, password="pw")
    try:
        run_file = sorted((SAMPLE / "dem").glob("*.json"))[0]
        Runner(urls["engineer"])("dem", "import", run_file)
        (stored,) = rows(pg_db, "SELECT id FROM dem_runs")
        before = dump_store(pg_db)
        refused = Runner(urls["engineer"])("dem", "delete", stored[0], expect=1).stderr
        assert len(refused.strip().splitlines()) == 1
        assert f"user 'eng_{dbname}' (role engineer) may not" in refused and "expected a user of role admin" in refused
        assert "(nothing was changed)" in refused and "pw@" not in refused
        assert dump_store(pg_db) == before
        Runner(urls["admin"])("dem", "delete", stored[0])
        assert rows(pg_db, "SELECT count(*) FROM dem_runs") == [(0,)]
    finally:
        for url in urls.values():
            user = url.split("//")[1].split(":")[0]
            pg_server.sql(f"DROP OWNED BY {user}", dbname)
            pg_server.sql(f"DROP ROLE {user}")


def test_the_work_folder_is_named_after_the_database_however_the_url_names_it(pg_server, pg_db, tmp_path,  # noqa: F811
                                                                              monkeypatch):
    """`postgresql://host/?dbname=lab` (libpq's parameter) is the database lab, as
    `postgresql://host/lab` is: the same folder `lab.dem`, never one shared by every database
    named that way (a run started on one store would be resumed into another)."""
    import labtool

    monkeypatch.chdir(tmp_path)
    dbname = pg_db.rsplit("/", 1)[1]
    as_parameter = pg_db.rsplit("/", 1)[0] + f"/?dbname={dbname}"
    for url in (pg_db, as_parameter):
        store = labtool.open(url, create=True)
        try:
            assert store._dem_root() == tmp_path / f"{dbname}.dem"
        finally:
            store.close()
