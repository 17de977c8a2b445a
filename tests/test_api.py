"""The Python API (labtool.open -> Store): DataFrames and typed results that the CLI mirrors."""

from __future__ import annotations

import io
import json
import math
import subprocess

import numpy as np
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

import labtool
from labtool.errors import LabtoolError
from conftest import PAPER_RUN, SAMPLE, Runner
from engines import ENGINES, db_path, module_target, pg_db, pg_server, sqlite_only  # noqa: F401
from labtool.api import CURVE_COLUMNS, records

# 3N50-1 by hand from the raw masses in sample_data/paper-3N/run.xlsx (as in test_import):
GMM_3N50 = (2074.8 / (2074.8 - 1241.4) + 2113.4 / (2113.4 - 1262.2)) / 2
GMB_3N50_1 = 4857.2 / (4865.4 - 2815.6)


@pytest.fixture(scope="module", params=ENGINES)
def paper(request, tmp_path_factory):
    """A store holding the paper-3N sample data, and a CLI runner on it (built once per engine)."""
    with module_target(request, tmp_path_factory, "paper.db") as path:
        with labtool.open(path, create=True) as store:
            store.import_files([SAMPLE / "paper-3N"])
        yield path, Runner(path)


@pytest.fixture
def store(paper):
    s = labtool.open(paper[0])
    yield s
    s.close()


def test_a_missing_store_is_an_error_unless_created(tmp_path):
    path = tmp_path / "typo.db"
    with pytest.raises(LabtoolError, match="no labtool store here.*create=True"):
        labtool.open(path)
    assert not path.exists()
    with labtool.open(path, create=True) as store:
        assert store.mixes().empty and list(store.curves().columns) == list(CURVE_COLUMNS)
    assert path.exists()


def test_import_files_reports_each_file_and_changes_nothing_on_a_dry_run(db_path, tmp_path):  # noqa: F811
    with labtool.open(db_path, create=True) as store:
        dry = store.import_files(PAPER_RUN, dry_run=True)
        assert store.mixes().empty
        result = store.import_files([PAPER_RUN])
        df = result.to_frame()
        assert list(df["file"]) == [str(PAPER_RUN)] and list(df["status"]) == ["imported"]
        assert df["added"].iloc[0] == dry.to_frame()["added"].iloc[0] > 0
        assert store.import_files([PAPER_RUN]).to_frame()["status"].iloc[0].startswith("already imported")
        with pytest.raises(LabtoolError, match="no such file"):
            store.import_files([tmp_path / "nope.xlsx"])


def test_curve_frame_equals_the_cli_csv_and_the_hand_computation(store, paper):
    df = store.curves(specimen="3N50-1")
    assert list(df.columns) == list(CURVE_COLUMNS)
    assert df["gyration"].dtype == np.int64 and set(df["specimen"]) == {"3N50-1"} and set(df["mix"]) == {"3N50"}
    by_n = df.set_index("gyration")
    # %Gmm(N) = 100·Gmb·h_final/(Gmm·h_N), final height 114.3 mm at N = 100, 133.2 mm at N = 1
    assert by_n.loc[1, "pct_gmm"] == pytest.approx(100 * GMB_3N50_1 * 114.3 / (GMM_3N50 * 133.2), rel=1e-12)
    assert by_n.loc[100, "pct_gmm"] == pytest.approx(100 * GMB_3N50_1 / GMM_3N50, rel=1e-12)
    assert by_n.loc[100, "gmb_est"] == pytest.approx(4858.3 / (math.pi * 150**2 / 4 * 114.3 / 1000), rel=1e-12)
    assert np.allclose(df["phi_mix"], df["pct_gmm"] / 100, rtol=0, atol=1e-15)

    csv_text = paper[1]("curve", "3N50-1", "--csv").stdout
    from_cli = pd.read_csv(io.StringIO(csv_text))
    assert_frame_equal(from_cli, df, check_exact=True)


@sqlite_only("paper")  # the sqlite3 shell and pandas' own reading of the file
def test_curve_frame_equals_the_sql_view_in_the_sqlite3_shell_and_pandas(store, paper):
    df = store.curves(specimen="3N50-1")
    # the sqlite3 shell (installed by scripts/setup.sh) sees the same numbers in the view
    shell = subprocess.run(["sqlite3", str(paper[0]), "SELECT pct_gmm FROM curves WHERE specimen_id='3N50-1' "
                            "ORDER BY gyration"], capture_output=True, text=True, check=True).stdout.split()
    assert [float(v) for v in shell] == pytest.approx(list(df["pct_gmm"]), rel=1e-13)

    view = pd.read_sql_query("SELECT specimen_id AS specimen, mix_id AS mix, gyration, height_mm, gmb_est, pct_gmm, "
                             "phi_mix FROM curves WHERE specimen_id = ? ORDER BY gyration", store.conn, params=("3N50-1",))
    assert_frame_equal(view, df, check_exact=False, rtol=1e-12, atol=0)


def test_curves_of_a_mix_is_the_long_form_of_its_specimens(store):
    df = store.curves("3N50")
    assert sorted(set(df["specimen"])) == ["3N50-1", "3N50-2", "3N50-3", "3N50-4"]
    one = df[df["specimen"] == "3N50-2"].reset_index(drop=True)
    assert_frame_equal(one, store.curves(specimen="3N50-2"))
    assert len(store.curves()) == sum(len(store.curves(m)) for m in store.mixes()["id"])
    with pytest.raises(LabtoolError, match="mix 'NOPE' is not in the store"):
        store.curves("NOPE")


def test_specimens_and_mixes_frames_are_what_the_cli_prints_as_json(store, paper):
    run = paper[1]
    specimens = store.specimens(mix="3N50")
    assert records(specimens) == json.loads(run("specimens", "--mix", "3N50", "--json").stdout)
    row = specimens.set_index("id").loc["3N50-1"]
    assert row["ndes"] == 100 and row["n_final"] == 100
    assert row["pct_gmm_ndes"] == pytest.approx(100 * GMB_3N50_1 / GMM_3N50, rel=1e-12)
    assert str(specimens["ndes"].dtype) == "Int64"
    mixes = store.mixes()
    assert list(mixes["id"]) == ["3N30", "3N50", "3N100"]  # natural order
    assert records(mixes) == json.loads(run("mixes", "--json").stdout)
    assert mixes.set_index("id").loc["3N50", "gmm"] == pytest.approx(GMM_3N50, rel=1e-12)


def test_volumetrics_of_a_specimen_by_hand(store, paper):
    v = store.volumetrics("3N50-1")
    assert v.kind == "specimen"
    # at Ndes = N_final the corrected Gmb is the measured one: Va = 100·(Gmm − Gmb)/Gmm (AASHTO R 35)
    assert v["va"] == pytest.approx(100 * (GMM_3N50 - GMB_3N50_1) / GMM_3N50, rel=1e-9)
    table = v.to_frame().set_index("quantity")
    assert table.loc["va", "value"] == v["va"] and table.loc["va", "unit"] == "%"
    checks = v.checks()
    assert "pass" in checks.columns and len(checks) == len(v["checks"])
    assert v.to_json_dict() == json.loads(paper[1]("volumetrics", "3N50-1", "--json").stdout)
    assert store.volumetrics("3N50").kind == "mix"


def test_predict_frame_and_phi0_from_a_specimen(store):
    p = store.predict("3N50", gyrations=50)
    df = p.to_frame()
    assert list(df["gyration"]) == list(range(1, 51)) and set(df["mix"]) == {"3N50"}
    assert np.allclose(df["pct_gmm"], 100 * df["phi"], rtol=1e-12)
    # Eq. 10, terminal reading (the default), and its air-voids bound (w = 0.01), written out
    t = p.prediction.prediction
    phi0, phi_t = t.inputs["phi0"]["value"], t.inputs["phi_terminal"]["value"]
    unbounded = phi0 + (phi_t - phi0) * t.progress
    assert np.allclose(df["phi"], 1 - 0.01 * np.logaddexp(0, (1 - unbounded) / 0.01), rtol=1e-12)
    # the paper's additive reading: the sum of the parts under the same bound
    a = store.predict("3N50", gyrations=50, options={"compaction": "additive"}).to_frame()
    total = a["phi_vp"] + a["xi"] * a["dphi_rp"]
    assert np.allclose(a["phi"], 1 - 0.01 * np.logaddexp(0, (1 - total) / 0.01), rtol=1e-12)
    measured = store.curves(specimen="3N50-1")
    first = measured.iloc[0]
    q = store.predict(specimen="3N50-1", gyrations=10)
    assert q.prediction.phi0 == pytest.approx(first["phi_mix"], rel=1e-15)
    assert q.prediction.phi0_source == f"specimen 3N50-1 at N = {first['gyration']}"
    with pytest.raises(LabtoolError, match="not '3N30'"):
        store.predict("3N30", specimen="3N50-1")


# the calibration's store side on both engines: tests/test_calibration.py, tests/test_api_face.py;
# here the sheets it goes on to write
def test_calibrate_calibrations_and_report(tmp_path):
    with labtool.open(tmp_path / "c.db", create=True) as store:
        store.import_files([SAMPLE / "paper-3N"])
        assert store.calibrations().empty and store.calibration() is None
        result = store.calibrate()
        assert result.stored and result.calibration.version == 1
        fits = result.to_frame()
        assert len(fits) == 11 and set(fits["mix"]) == {"3N30", "3N50", "3N100"}
        assert (fits["tau_rp"] > 0).all() and (fits["rmse_pct_gmm"] < 1.0).all()
        versions = store.calibrations()
        assert list(versions["version"]) == [1] and bool(versions["active"].iloc[0]) == result.activated
        # the synthetic paper logs are log-linear, not the model's shape: held out, the model does
        # worse than the other mixes' mean curve, so the version is stored but not made active,
        # and the guard says why
        overall = result.calibration.summary["skill"]["overall"]
        assert overall["rmse_hybrid"] > overall["rmse_mean_curve"]
        assert not result.activated and any("worse than the mean-curve baseline" in r for r in result.not_activated)
        assert (store.calibration() is not None) == result.activated
        assert versions["rmse_pct_gmm"].iloc[0] == pytest.approx(
            math.sqrt((fits["rmse_pct_gmm"] ** 2 * (fits["n_last"] - fits["n_first"] + 1)).sum()
                      / (fits["n_last"] - fits["n_first"] + 1).sum()), rel=1e-6)
        assert store.calibrate().unchanged_from == 1
        sheet = store.report("3N50", tmp_path / "out", date="2026-01-02")
        assert sheet.path == tmp_path / "out" / "3N50.pdf" and sheet.pages >= 1
        assert sheet.path.read_bytes().startswith(b"%PDF-")
        html = store.report(specimen="3N50-1", path=tmp_path / "s.html", date="2026-01-02")
        assert html.format == "html" and "3N50-1" in html.path.read_text()
        notes = tmp_path / "notes.txt"
        notes.write_text("mine", encoding="utf-8")
        with pytest.raises(LabtoolError, match="an existing file that is not a sheet"):
            store.report("3N50", notes, date="2026-01-02")
        assert notes.read_text(encoding="utf-8") == "mine"
