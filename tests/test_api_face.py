"""One face: every command is a call of a Store method, so the command line and the Python
API give the same result on the same store; and the library's errors say what kind of
problem they are (NotFound, InvalidInput, StoreError, all LabtoolError) while the command
line keeps exit status 1 and its one-line messages."""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
import sys

import openpyxl
import pytest

import labtool
from conftest import FHWA, ROOT, SAMPLE, Runner
from engines import ENGINES, db_path, module_target, pg_db, pg_server, sqlite_only  # noqa: F401
from labtool.api import restore_backup
from labtool.errors import InvalidInput, LabtoolError, NotFound, StoreError

sys.path.insert(0, str(ROOT / "scripts"))
from make_production_logs import MIX_ID, write_production_logs  # noqa: E402


@pytest.fixture(scope="module", params=ENGINES)
def paper(request, tmp_path_factory):
    """The paper-3N sample, the 3N50D trial series and the shipped DEM sweep in one store."""
    with module_target(request, tmp_path_factory, "paper.db") as path:
        with labtool.open(path, create=True) as store:
            store.import_files([SAMPLE / "paper-3N", SAMPLE / "design-3N50" / "trials.xlsx", FHWA])
            store.import_dem_runs(SAMPLE / "dem")
        yield path, Runner(path)


@pytest.fixture(scope="module", params=ENGINES)
def production(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("plant")
    logs = write_production_logs(folder, 24, seed=3, shift_pct={5: -1.6}, scatter=0.4, gmm_in_log=True)
    with module_target(request, tmp_path_factory, "plant.db") as path:
        with labtool.open(path, create=True) as store:
            store.import_files([folder / "mix.csv", folder / "rice.csv", *logs])
        yield path, Runner(path)


def _json(run, *args):
    return json.loads(run(*args).stdout)


# ---- the same result through the command line and the Store ----------------------------------

def test_qc_json_is_the_store_result_and_its_frame_lists_every_point(production):
    path, run = production
    printed = _json(run, "qc", MIX_ID, "--criteria", "dot-production", "--json")
    with labtool.open(path) as store:
        result = store.qc(MIX_ID, criteria="dot-production")
    assert printed == json.loads(json.dumps(result.to_json_dict()))
    assert result.mix == MIX_ID and result.n_specimens == 24 and result.date_from is None
    df = result.to_frame()
    va = next(q for q in printed["quantities"] if q["key"] == "va")
    rows = df[df["quantity"] == "va"]
    assert list(rows["specimen"]) == [p["specimen"] for p in va["points"]]
    assert list(rows["value"]) == [p["value"] for p in va["points"]]
    assert set(rows["ucl"]) == {va["control"]["ucl"]} and set(rows["high"]) == {va["limits"]["high"]}
    # the flag column marks exactly the points the JSON's flags span
    flagged = {va["points"][k]["specimen"] for f in va["flags"] for k in range(f["first"], f["last"] + 1)}
    assert flagged and set(rows.loc[rows["flags"] != "", "specimen"]) == flagged
    # the number of rows is the number of points of every chart
    assert len(df) == sum(len(q["points"]) for q in printed["quantities"])


def test_qc_dates_through_the_store_are_checked_like_the_command_line(production):
    path, run = production
    with labtool.open(path) as store:
        with pytest.raises(InvalidInput, match="is not a date; expected YYYY-MM-DD"):
            store.qc(MIX_ID, "2026-13-01")
        with pytest.raises(InvalidInput, match="is after"):
            store.qc(MIX_ID, "2026-05-02", "2026-05-01")
        with pytest.raises(NotFound):
            store.qc("NO-SUCH-MIX")
    assert run("qc", MIX_ID, "--from", "2026-13-01", expect=2).exit_code == 2
    missing = run("qc", "NO-SUCH-MIX", expect=1)
    assert len(missing.stderr.strip().splitlines()) == 1 and "NO-SUCH-MIX" in missing.stderr


def test_design_json_is_the_store_result_and_its_frame_the_trials(paper):
    path, run = paper
    printed = _json(run, "design", "3N50D", "--json")
    with labtool.open(path) as store:
        result = store.design("3N50D")
    assert printed == json.loads(json.dumps(result.to_json_dict()))
    df = result.to_frame()
    assert list(df["mix"]) == [t["mix"] for t in printed["trials"]]
    assert list(df["va"]) == pytest.approx([t["va"] for t in printed["trials"]])
    assert list(df["pb_pct"]) == [t["pb_pct"] for t in printed["trials"]]
    # the optimum is where the fitted Va crosses the target
    assert result.at_optimum["va"] == pytest.approx(result.target_va, abs=1e-9)
    assert min(df["pb_pct"]) <= result.optimum_pb <= max(df["pb_pct"])


# versions and activation on both engines: tests/test_calibration.py (this one's cost is the cross-validation)
def test_calibrations_show_activate_and_cross_validation(tmp_path):
    path = tmp_path / "cal.db"
    with labtool.open(path, create=True) as store:
        store.import_files([SAMPLE / "paper-3N"])
    run = Runner(path)
    additive = ("--option", "compaction=additive")
    for _ in range(2):  # two versions: the second stays active after the first run
        run("calibrate", *additive, "--mix", "3N30", "--mix", "3N50", "--activate-anyway", "--json")
        additive = additive + ("--curve", "line")
    with labtool.open(path) as store:
        assert list(store.calibrations()["version"]) == [1, 2]
        assert _json(run, "calibrations", "show", "1", "--json") == json.loads(
            json.dumps(store.calibration(1).to_json_dict()))
        assert run("calibrations", "show", "1").stdout.strip() == store.calibration(1).report().strip()
        run("calibrations", "activate", "1")
        assert list(store.calibrations()["active"]) == [True, False]
        store.activate_calibration(2)
    listed = _json(run, "calibrations", "--json")
    assert [r["active"] for r in listed] == [False, True]
    assert listed[1]["settings"]["curve"] == "line" and listed[0]["settings"]["curve"] == "parabola"
    with labtool.open(path) as store:
        with pytest.raises(NotFound, match="calibration version 9"):
            store.calibration(9)
        with pytest.raises(NotFound):
            store.activate_calibration(9)
        cv = store.cross_validate(["3N30", "3N50", "3N100"], options={"compaction": "additive"})
    printed = _json(run, "calibrate", "--cross-validate", "--option", "compaction=additive", "--mix", "3N30",
                    "--mix", "3N50", "--mix", "3N100", "--json")
    assert printed == json.loads(json.dumps(cv.to_json_dict()))
    frame = cv.to_frame()
    assert sorted(frame["mix"]) == ["3N100", "3N30", "3N50"]
    assert list(frame["rmse_hybrid"]) == [m["rmse_hybrid"] for m in printed["mixes"]]
    assert run("calibrate", "--cross-validate", "--option", "compaction=additive", "--mix", "3N30", "--mix",
               "3N50", "--mix", "3N100").stdout.strip() == cv.report().strip()


def _cells(path):
    book = openpyxl.load_workbook(path, read_only=True)
    return {ws.title: [tuple(r) for r in ws.iter_rows(values_only=True)] for ws in book.worksheets}


def test_export_writes_the_same_workbook_through_both(paper, tmp_path):
    path, run = paper
    run("export", "3N50", "-o", tmp_path / "cli.xlsx", "--date", "2026-01-02")
    with labtool.open(path) as store:
        written = store.export("3N50", tmp_path / "api.xlsx", date="2026-01-02")
        assert (written.kind, written.id, written.format) == ("mix", "3N50", "xlsx")
        with pytest.raises(InvalidInput, match="expected a .xlsx file name"):
            store.export("3N50", tmp_path / "x.csv")
        with pytest.raises(NotFound):
            store.export("NOPE", tmp_path / "n.xlsx")
        store.export(design="3N50D", path=tmp_path / "d-api.xlsx", date="2026-01-02")
    cli, api = _cells(tmp_path / "cli.xlsx"), _cells(written.path)
    assert cli == api and len(cli) > 3
    run("export", "--design", "3N50D", "-o", tmp_path / "d-cli.xlsx", "--date", "2026-01-02")
    assert _cells(tmp_path / "d-cli.xlsx") == _cells(tmp_path / "d-api.xlsx")


@sqlite_only("paper")  # restore-backup restores SQLite files (on a server: tests/test_pg_migrate.py)
def test_backup_and_restore_backup_through_both(paper, tmp_path):
    src, _ = paper
    path = tmp_path / "live.db"
    shutil.copy(src, path)
    run = Runner(path)
    printed = _json(run, "backup", tmp_path / "cli-backup.db", "--json")
    with labtool.open(path) as store:
        summary = store.backup(tmp_path / "api-backup.db")
        assert summary["rows"] == printed["rows"] and summary["rows"]["specimens"] == len(store.specimens())
        n_mixes = len(store.mixes())
        store.delete("3N50-1", reason="test")
        assert len(store.specimens()) == summary["rows"]["specimens"] - 1
        restored = store.restore_backup(tmp_path / "api-backup.db")
        assert restored["rows"]["mixes"] == n_mixes
        # this connection sees the restored store
        assert len(store.specimens()) == summary["rows"]["specimens"]
    # the command line restores by path, without opening the store first: onto a store this
    # labtool refuses to open (a newer schema), and onto no store at all
    damaged = tmp_path / "refused.db"
    shutil.copy(tmp_path / "api-backup.db", damaged)
    conn = sqlite3.connect(damaged)
    conn.execute("PRAGMA user_version = 999")
    conn.close()
    with pytest.raises(StoreError, match="newer than this labtool"):
        labtool.open(damaged)
    done = _json(Runner(damaged), "restore-backup", tmp_path / "cli-backup.db", "--json")
    restored_rows = {**printed["rows"], "audit_log": printed["rows"]["audit_log"] + 1}  # + the restore's own row
    assert done["rows"] == restored_rows
    with labtool.open(damaged) as store:
        assert len(store.specimens()) == printed["rows"]["specimens"]
    again = restore_backup(tmp_path / "new.db", tmp_path / "api-backup.db")
    assert again["rows"] == restored_rows and again["previous_saved_as"] is None


@sqlite_only("paper")  # every 'dem list' refits the shipped sweep (~45 s); on a server: tests/test_pg_dem.py
def test_dem_list_show_import_delete_through_both(paper, tmp_path):
    path, run = paper
    with labtool.open(path) as store:
        runs = store.dem_runs()
        assert _json(run, "dem", "list", "--json") == json.loads(json.dumps(runs))
        assert {r["run"] for r in runs} == {p.stem for p in (SAMPLE / "dem").glob("*.json")}
        name = "sweep-700g-600kPa-s1"
        record = store.dem_run(name)
        assert _json(run, "dem", "show", name, "--json") == json.loads(json.dumps(record))
        with pytest.raises(NotFound, match="no DEM run 'nope'"):
            store.dem_run("nope")
    copy = tmp_path / "dem.db"
    with labtool.open(copy, create=True) as store:
        assert store.import_dem_runs([SAMPLE / "dem" / f"{name}.json"]) == [name]
        kept = store.delete_dem_run(name)
        assert kept["row_count"] == len(record["rows"]) and store.dem_runs() == []
        with pytest.raises(InvalidInput, match="no .json run files"):
            store.import_dem_runs(tmp_path)
    out = _json(Runner(copy), "dem", "import", SAMPLE / "dem" / f"{name}.json", "--json")
    assert out == {"imported": [name]}


@sqlite_only("paper")  # the run read as 'dem show' reads it (on a server: tests/test_pg_dem.py), refitted
def test_predict_with_eq7_from_a_dem_run_through_both(paper):
    path, run = paper
    name = "sweep-700g-600kPa-s1"
    printed = _json(run, "predict", "3N50", "--gyrations", "50", "--eq7-from-dem", name, "--option",
                    "compaction=additive", "--json")
    with labtool.open(path) as store:
        result = store.predict("3N50", 50, eq7_from_dem=name, options={"compaction": "additive"})
        c = store.dem_run(name)["fit"]["global"]["log"]["c"]
        # the caller's options win over the run's: rp_tau given wins, A and B stay the run's
        mine = store.predict("3N50", 50, eq7_from_dem=name, options={"compaction": "additive", "rp_tau": 7.0})
    assert printed == json.loads(json.dumps(result.to_json_dict()))
    assert result.eq7_source["run"] == name and result.eq7_source["c"] == c
    assert result.eq7_source["a"] * result.eq7_source["b"] == pytest.approx(c, rel=1e-12)
    readings = mine.to_json_dict()["readings"]
    assert readings["rp_tau"] == 7.0 and readings["rp_a"] == pytest.approx(result.eq7_source["a"], rel=1e-12)
    assert result.to_json_dict()["readings"]["rp_tau"] == pytest.approx(result.eq7_source["tau"], rel=1e-12)


# ---- options as Python values -----------------------------------------------------------------

def test_model_options_are_a_mapping_of_python_values(paper):
    path, _ = paper
    with labtool.open(path) as store:
        text = store.predict("3N50", 40, options={"compaction": "additive", "tau_rp": "26.3"}).to_frame()
        value = store.predict("3N50", 40, options={"compaction": "additive", "tau_rp": 26.3}).to_frame()
        other = store.predict("3N50", 40, options={"compaction": "additive", "tau_rp": 40.0}).to_frame()
        assert text.equals(value) and not value["pct_gmm"].equals(other["pct_gmm"])
        with pytest.raises(InvalidInput, match="unknown model option 'nope'"):
            store.predict("3N50", 40, options={"nope": 1.0})
        with pytest.raises(InvalidInput, match="list of parameter names"):
            store.calibrate(free="phi0")
        with pytest.raises(InvalidInput, match="--pool parameter 'rp_x' is not known"):
            store.calibrate(pool=["rp_x"], dry_run=True)


# ---- errors: one class per kind of problem ------------------------------------------------------

def test_an_unknown_mix_is_not_found_through_predict_and_curves(paper):
    path, run = paper
    with labtool.open(path) as store:
        for call in (lambda: store.predict("NO-MIX"), lambda: store.curves("NO-MIX"),
                     lambda: store.volumetrics("NO-MIX"), lambda: store.specimens("NO-MIX"),
                     lambda: store.curve("NO-SPECIMEN"), lambda: store.design("NO-DESIGN")):
            with pytest.raises(NotFound) as caught:
                call()
            assert isinstance(caught.value, LabtoolError)
        # a near miss names the stored id, still NotFound
        with pytest.raises(NotFound, match="did you mean '3N50'"):
            store.curves("3N5")
        # the same wrong call is the same class through both
        with pytest.raises(InvalidInput):
            store.curves("3N50", specimen="3N50-1")
        with pytest.raises(InvalidInput):
            store.predict("3N30", specimen="3N50-1")
    for args in (("predict", "NO-MIX"), ("curve", "NO-SPECIMEN"), ("volumetrics", "NO-MIX")):
        out = run(*args, expect=1)
        assert len(out.stderr.strip().splitlines()) == 1 and args[1] in out.stderr


def test_corrections_and_runs_say_which_kind_of_problem(db_path, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.chdir(tmp_path)  # a store on a server keeps its DEM runs in the current folder
    with labtool.open(db_path, create=True) as store:
        store.import_files([SAMPLE / "paper-3N"])
        with pytest.raises(InvalidInput, match="no reason given"):
            store.exclude("3N50-1", " ")
        with pytest.raises(InvalidInput, match="not excluded"):
            store.include("3N50-1")
        with pytest.raises(NotFound, match="no Rice result 'Z'"):
            store.delete("3N50", reason="test", rice="Z")
        with pytest.raises(InvalidInput, match="has 4 specimens"):
            store.delete("3N50", reason="test")
        with pytest.raises(InvalidInput, match="is already in the store"):
            store.rename("3N50-1", "3N50-2")
        with pytest.raises(NotFound, match="no superseded version"):
            store.restore("3N50-1")
        with pytest.raises(NotFound, match="no history"):
            store.history("NO-SUCH-ID")
        with pytest.raises(NotFound, match="no unfinished DEM run 'nope'"):
            store.resume_dem("nope")
        with pytest.raises(InvalidInput, match="--grains 5"):
            store.run_dem(grains=5)
        with pytest.raises(NotFound):
            store.approve("NO-MIX", "A. Engineer")


# a backup of a store on a server is its SQLite copy, with its own tests (tests/test_pg_migrate.py)
def test_a_backup_onto_an_existing_file_is_invalid_input(tmp_path):
    with labtool.open(tmp_path / "c.db", create=True) as store:
        store.import_files([SAMPLE / "paper-3N"])
        done = store.backup(tmp_path / "b.db")
        with pytest.raises(InvalidInput, match="already exists"):
            store.backup(tmp_path / "b.db")
        assert done["rows"]["specimens"] == len(store.specimens())


def test_store_problems_are_store_errors(tmp_path):
    with pytest.raises(StoreError, match="no labtool store here"):
        labtool.open(tmp_path / "missing.db")
    with pytest.raises(StoreError, match="is a folder"):
        labtool.open(tmp_path)
    foreign = tmp_path / "other.db"
    conn = sqlite3.connect(foreign)
    conn.execute("CREATE TABLE invoices (id INTEGER)")
    conn.close()
    with pytest.raises(StoreError, match="another program"):
        labtool.open(foreign)
    newer = tmp_path / "newer.db"
    labtool.open(newer, create=True).close()
    conn = sqlite3.connect(newer)
    conn.execute("PRAGMA user_version = 999")
    conn.close()
    with pytest.raises(StoreError, match="newer than this labtool"):
        labtool.open(newer)
    out = Runner(tmp_path / "missing.db")("mixes", expect=1)
    assert len(out.stderr.strip().splitlines()) == 1


def test_a_bad_import_file_is_invalid_input(db_path, tmp_path):  # noqa: F811
    bad = tmp_path / "log.csv"
    bad.write_text("Specimen,S1\nGyration,Height mm\n1,abc\n")
    with labtool.open(db_path, create=True) as store:
        with pytest.raises(InvalidInput) as caught:
            store.import_files([bad])
        assert str(bad) in str(caught.value)
        with pytest.raises(InvalidInput, match="no such file or folder"):
            store.import_files([tmp_path / "nothing.csv"])
        assert store.mixes().empty


def test_qc_frame_columns_are_numbers_where_a_limit_is_missing(production):
    path, _ = production
    with labtool.open(path) as store:
        df = store.qc(MIX_ID).to_frame()
    assert df["value"].dtype == "float64" and df["ucl"].dtype == "float64"
    first = df.groupby("quantity").head(1)
    assert first["moving_range"].isna().all()  # the first point has no moving range
    assert not any(isinstance(v, float) and math.isinf(v) for v in df["value"])
