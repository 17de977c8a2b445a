"""Production quality control: control limits and run rules by hand, a synthetic production
mix with a hidden out-of-tolerance specimen and a hidden run, date filters, cheap repeats
of an import, and the query plans of the listing commands. The tests of the store run on an
SQLite file and on a PostgreSQL database (tests/engines.py; the production store once per
engine), but for the query plans (SQLite's) and the PDF's rendering."""

from __future__ import annotations

import json
import sys

import pytest

from conftest import PAPER_RUN, ROOT
from engines import db_path, module_db_path, pg_db, pg_server, store_copy  # noqa: F401  (both engines)
from labtool.qc import charts
from labtool.store.imports import import_files

sys.path.insert(0, str(ROOT / "scripts"))
from make_production_logs import MIX_ID, specimen_id, write_production_logs  # noqa: E402


# ---- charts, by hand -----------------------------------------------------------------------

def test_control_limits_by_hand():
    c = charts.control_limits([1.0, 2.0, 3.0, 2.0, 1.0])
    # mR = 1, 1, 1, 1 -> mR-bar 1; sigma = 1/1.128; limits = 1.8 ± 3/1.128; mR UCL = 3.267
    assert c["centre"] == pytest.approx(1.8)
    assert c["mr_centre"] == pytest.approx(1.0)
    assert c["sigma"] == pytest.approx(0.886525, abs=1e-6)
    assert c["ucl"] == pytest.approx(1.8 + 2.659574, abs=1e-6)
    assert c["lcl"] == pytest.approx(1.8 - 2.659574, abs=1e-6)
    assert c["mr_ucl"] == pytest.approx(3.267)
    assert c["sd"] == pytest.approx(0.83666, abs=1e-5)  # sample sd of 1,2,3,2,1


def _ids(n):
    return [f"S{i}" for i in range(n)]


def test_run_of_eight_on_one_side_is_flagged_seven_is_not():
    base, after = [0.1, -0.1] * 5, [-0.1, 0.1] * 5
    seven = base + [0.05, 0.2, 0.05, 0.2, 0.05, 0.2, 0.05] + after
    eight = base + [0.05, 0.2, 0.05, 0.2, 0.05, 0.2, 0.05, 0.2] + after
    for values, expected in ((seven, []), (eight, [list(range(10, 18))])):
        lim = charts.control_limits(values)
        runs = [f for f in charts.run_rules(_ids(len(values)), values, lim) if f["rule"] == "run"]
        # the centre line is the mean (slightly above 0): the run is the stretch above it
        assert [list(range(f["first"], f["last"] + 1)) for f in runs] == expected
        if expected:
            assert runs[0]["specimens"] == [f"S{i}" for i in range(10, 18)] and "above" in runs[0]["text"]


def test_trend_of_six_is_flagged_five_is_not():
    flat = [0.0, 2.0] * 4  # ends high and starts low: the trend's neighbours do not extend it
    five = flat + [1.0, 1.1, 1.2, 1.3, 1.4] + flat
    six = flat + [1.0, 1.1, 1.2, 1.3, 1.4, 1.5] + flat
    assert not [f for f in charts.run_rules(_ids(len(five)), five, charts.control_limits(five)) if f["rule"] == "trend"]
    trends = [f for f in charts.run_rules(_ids(len(six)), six, charts.control_limits(six)) if f["rule"] == "trend"]
    assert [(f["first"], f["last"]) for f in trends] == [(8, 13)] and "6 points" in trends[0]["text"]


def test_beyond_tolerance_and_control_limits():
    values = [4.0, 4.1, 3.9, 4.0, 5.3, 4.0, 3.95, 4.05]
    flags = charts.run_rules(_ids(8), values, charts.control_limits(values), 3.0, 5.0)
    assert [(f["rule"], f["specimens"]) for f in flags if f["rule"] == "beyond tolerance"] == [("beyond tolerance", ["S4"])]
    # mR-bar = (0.1+0.2+0.1+1.3+1.3+0.05+0.1)/7 = 0.45 -> UCL = 4.1625 + 3·0.45/1.128 = 5.359: 5.3 is inside
    assert not [f for f in flags if f["rule"] == "beyond control limits"]
    lim = charts.control_limits(values)
    assert lim["ucl"] == pytest.approx(4.1625 + 3 * 0.45 / 1.128) and lim["mr_ucl"] == pytest.approx(3.267 * 0.45)
    # the jumps of 1.3 stay under the mR limit 1.470
    assert not [f for f in flags if f["rule"] == "moving range"]
    bigger = values[:4] + [5.9] + values[5:]
    jumps = [f["specimens"] for f in charts.run_rules(_ids(8), bigger, charts.control_limits(bigger)) if f["rule"] == "moving range"]
    # mR-bar = (0.1+0.2+0.1+1.9+1.9+0.05+0.1)/7 = 0.6214, limit 2.030: 1.9 is under it too
    assert jumps == []


# ---- a production mix ----------------------------------------------------------------------

HIDDEN = 17          # its %Gmm is 1.6 lower: Va about 5.6, above the 5.0 tolerance
RUN = range(24, 32)  # eight specimens 0.5 %Gmm denser: Va about 3.5, inside the tolerance


@pytest.fixture(scope="module")
def production(tmp_path_factory, module_db_path):  # noqa: F811
    from labtool.store.db import connect

    folder = tmp_path_factory.mktemp("plant")
    shift = {HIDDEN: -1.6, **{i: 0.5 for i in RUN}}
    logs = write_production_logs(folder, 48, seed=7, shift_pct=shift, scatter=0.4, gmm_in_log=True)
    db = module_db_path
    conn = connect(db)
    import_files(conn, [folder / "mix.csv", folder / "rice.csv", *logs])
    conn.close()
    return db


def _qc(db, *args):
    from click.testing import CliRunner

    from labtool.cli import cli

    result = CliRunner().invoke(cli, ["--db", str(db), "qc", MIX_ID, *args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def test_qc_flags_the_hidden_specimen_and_the_run(production):
    out = json.loads(_qc(production, "--json", "--criteria", "dot-production").stdout)
    q = {x["key"]: x for x in out["quantities"]}
    assert out["n_specimens"] == 48 and out["undated"] == []
    va = q["va"]
    assert va["limits"]["target"] == pytest.approx(4.0) and va["limits"]["low"] == pytest.approx(3.0)
    assert va["limits"]["high"] == pytest.approx(5.0) and va["limits"]["confirmed"] is False
    beyond = [f["specimens"] for f in va["flags"] if f["rule"] == "beyond tolerance"]
    assert beyond == [[specimen_id(HIDDEN)]]
    assert [f["specimens"] for f in q["pct_gmm_ndes"]["flags"] if f["rule"] == "beyond tolerance"] == [[specimen_id(HIDDEN)]]
    runs = [f for f in va["flags"] if f["rule"] == "run"]
    hidden_run = {specimen_id(i) for i in RUN}
    assert any(hidden_run <= set(f["specimens"]) and "below" in f["text"] for f in runs), runs
    # the points are in compaction order, Va = 100 - %Gmm at Ndes, dates from the logs
    pts = va["points"]
    assert [p["specimen"] for p in pts] == [specimen_id(i) for i in range(48)]
    assert pts[HIDDEN]["value"] == pytest.approx(100 - q["pct_gmm_ndes"]["points"][HIDDEN]["value"])
    assert pts[0]["date"] == "2026-04-01" and pts[47]["date"] == "2026-04-06"
    assert pts[1]["moving_range"] == pytest.approx(abs(pts[1]["value"] - pts[0]["value"]))
    # Gmm: one point per day (the set's gmm_points), limits around the design Rice results (2.488, 2.492)
    assert q["gmm"]["limits"]["target"] == pytest.approx(2.490) and len(q["gmm"]["points"]) == 6
    assert q["gmb"]["limits"]["target"] == pytest.approx(2.490 * 0.96)


def test_qc_values_are_those_of_specimens_and_volumetrics(production):
    from click.testing import CliRunner

    from labtool.cli import cli

    q = {x["key"]: x for x in json.loads(_qc(production, "--json").stdout)["quantities"]}
    listed = json.loads(CliRunner().invoke(cli, ["--db", str(production), "specimens", "--mix", MIX_ID, "--json"]).stdout)
    by_id = {r["id"]: r for r in listed}
    # production QC judges each specimen against its own log's Rice (qc_gmm), the listing's
    # %Gmm columns use the mix's pooled Gmm: %Gmm scales as 1/Gmm
    for p in q["pct_gmm_nini"]["points"]:
        r = by_id[p["specimen"]]
        assert r["qc_gmm_source"] == "own"
        assert p["value"] == pytest.approx(r["pct_gmm_nini"] * r["gmm"] / r["qc_gmm"], abs=1e-9)
    for p in q["gmb"]["points"]:
        assert p["value"] == by_id[p["specimen"]]["gmb"]
    vol = json.loads(CliRunner().invoke(cli, ["--db", str(production), "volumetrics", specimen_id(HIDDEN), "--json"]).stdout)
    r = by_id[specimen_id(HIDDEN)]
    assert q["va"]["points"][HIDDEN]["value"] == pytest.approx(100 - (100 - vol["va"]) * r["gmm"] / r["qc_gmm"], abs=1e-9)


def test_qc_default_criteria_are_the_design_criteria(production):
    out = json.loads(_qc(production, "--json").stdout)
    q = {x["key"]: x for x in out["quantities"]}
    assert q["va"]["limits"]["source"].startswith("aashto-m323 design criteria")
    assert q["pct_gmm_nini"]["limits"]["high"] == pytest.approx(89.0)  # 10 M ESALs row
    assert q["vma"]["limits"]["low"] == pytest.approx(15.0)            # NMAS 9.5 mm
    assert q["gmb"]["limits"] is None


def test_qc_date_range_and_text_output(production):
    out = json.loads(_qc(production, "--json", "--from", "2026-04-03", "--to", "2026-04-04").stdout)
    assert out["n_specimens"] == 16
    assert {p["date"] for p in out["quantities"][0]["points"]} == {"2026-04-03", "2026-04-04"}
    text = _qc(production, "--criteria", "dot-production").stdout
    assert f"va: beyond tolerance: {specimen_id(HIDDEN)} (2026-04-03)" in text


def test_qc_leaves_out_an_excluded_specimen_and_says_so(production, tmp_path, store_copy):  # noqa: F811
    """An excluded specimen counts in no mean: not in the charts or their control limits
    (as on the mix sheet), but listed with its reason."""
    from click.testing import CliRunner

    from labtool.cli import cli

    db = store_copy(production)
    hidden = specimen_id(HIDDEN)
    out = CliRunner().invoke(cli, ["--db", str(db), "exclude", hidden, "--reason", "mould leaked"])
    assert out.exit_code == 0, out.output
    before = {x["key"]: x for x in json.loads(_qc(production, "--json").stdout)["quantities"]}
    res = json.loads(_qc(db, "--json", "--criteria", "dot-production").stdout)
    assert res["n_specimens"] == 47
    assert res["left_out"] == [{"id": hidden, "kind": "excluded", "reason": "excluded: mould leaked",
                                "by": res["left_out"][0]["by"], "at": res["left_out"][0]["at"],
                                "date": "2026-04-03"}]
    q = {x["key"]: x for x in res["quantities"]}
    assert hidden not in [p["specimen"] for p in q["va"]["points"]]
    assert not [f for f in q["va"]["flags"] if f["rule"] == "beyond tolerance"]
    # the centre line is the mean of the 47 others
    others = [p["value"] for p in before["va"]["points"] if p["specimen"] != hidden]
    assert q["va"]["control"]["centre"] == pytest.approx(sum(others) / 47, rel=1e-12)
    text = _qc(db).stdout
    assert f"not charted (1, left out of the mix's means): {hidden} (excluded: mould leaked)" in text
    # the export keeps every specimen and says which one the means leave out, and why
    from openpyxl import load_workbook

    xlsx = tmp_path / "plant.xlsx"
    out = CliRunner().invoke(cli, ["--db", str(db), "export", MIX_ID, "-o", str(xlsx)], catch_exceptions=False)
    assert out.exit_code == 0, out.output
    rows = list(load_workbook(xlsx, read_only=True)["Specimens"].iter_rows(values_only=True))
    assert rows[0][-1] == "left out of the means"
    status = {r[0]: r[-1] for r in rows[1:] if r[0]}
    assert len(status) == 48 and status[hidden] == "excluded: mould leaked"
    assert {v for k, v in status.items() if k != hidden} == {None}  # an empty cell
    # the summary sheet's charts leave it out too, and do not count it as undated
    from labtool.report.sheet import mix_sheet
    from labtool.store.db import connect

    conn = connect(db)
    qc = mix_sheet(conn, MIX_ID, date="2026-12-01").data["qc"]
    conn.close()
    assert qc["n_points"] == 47 and qc["left_out"] == 1 and qc["undated"] == 0
    va = next(x for x in qc["quantities"] if x["key"] == "va")
    assert va["control"]["centre"] == pytest.approx(q["va"]["control"]["centre"], rel=1e-12)


def test_qc_lists_specimens_without_an_iso_date(run, tmp_path):
    # import stores dates as ISO 8601 ('30.05.2019' becomes 2019-05-30); a log without a date is undated
    log = (ROOT / "sample_data" / "paper-3N" / "3N30-4_semicolon.csv").read_bytes().decode("cp1252")
    undated = tmp_path / "3N30-4_undated.csv"
    undated.write_text("\n".join(line for line in log.splitlines() if not line.startswith("Date;")) + "\n", encoding="cp1252")
    run("import", PAPER_RUN, undated)
    out = json.loads(run("qc", "3N30", "--json").stdout)
    assert out["undated"] == ["3N30-4"] and out["n_specimens"] == 3
    assert run("qc", "3N30", "--from", "30.05.2019", expect=2).exit_code == 2


def test_qc_of_an_unknown_mix_is_a_clear_error(run):
    run("import", PAPER_RUN)
    result = run("qc", "NOPE", expect=1)
    assert "mix 'NOPE' is not in the store" in result.stderr


# ---- cheap repeats ---------------------------------------------------------------------------

def test_a_file_already_stored_is_not_parsed_again(store, tmp_path, monkeypatch):
    logs = write_production_logs(tmp_path, 3)
    files = [tmp_path / "mix.csv", tmp_path / "rice.csv", *logs]
    first = import_files(store, files)
    assert [o.status for o in first] == ["imported"] * 5

    def refuse(*args, **kwargs):
        raise AssertionError("a stored file was parsed again")

    import labtool.store.imports as imports
    monkeypatch.setattr(imports, "read_file", refuse)
    again = import_files(store, files)
    assert [o.status.split(" (")[0] for o in again] == ["already imported"] * 5
    assert [o.import_id for o in again] == [o.import_id for o in first]
    assert [o.kind for o in again] == [o.kind for o in first]


# ---- query plans -----------------------------------------------------------------------------

@pytest.mark.parametrize("module_db_path", ["sqlite"], indirect=True)  # the query plans are SQLite's
def test_listing_and_qc_queries_use_indexes(production):
    """Every statement `specimens --mix`, `mixes` and `qc` run on the store finds its rows
    through an index: no full scan of specimens, gyrations or results, no sort."""
    import sqlite3

    from labtool.qc import qc_charts
    from labtool.store.db import connect

    conn = connect(production)
    seen: list[str] = []
    conn.set_trace_callback(seen.append)
    qc_charts(conn, MIX_ID)
    from labtool.store.queries import specimen_rows
    specimen_rows(conn, MIX_ID)
    conn.set_trace_callback(None)
    statements = sorted({s for s in seen if s.lstrip().upper().startswith("SELECT")})
    assert len(statements) > 5
    plain = sqlite3.connect(production)
    for sql in statements:
        plan = " | ".join(r[3] for r in plain.execute("EXPLAIN QUERY PLAN " + sql))
        assert "TEMP B-TREE" not in plan, (sql, plan)
        scans = [step for step in plan.split(" | ") if step.startswith("SCAN")]
        assert not scans, (sql, plan)


# ---- the summary sheet of a production mix ------------------------------------------------------

@pytest.fixture(scope="module")
def production_sheet(production):
    from labtool.report.sheet import mix_sheet
    from labtool.store.db import connect

    conn = connect(production)
    try:
        return mix_sheet(conn, MIX_ID, date="2026-12-01")
    finally:
        conn.close()  # no session left on the store (store_copy makes a server's copy from it)


def test_summary_sheet_lists_the_latest_and_counts_every_specimen(production_sheet):
    import numpy as np

    sheet = production_sheet
    d = sheet.data
    latest = [specimen_id(i) for i in range(36, 48)]
    assert d["selection"]["summary"] and d["selection"]["total"] == 48 and d["selection"]["shown"] == 12
    assert [s["id"] for s in d["specimens"]] == latest
    assert [s["specimen_id"] for s in d["specimen_volumetrics"]] == latest
    assert [c.id for c in sheet.curves] == latest and sheet.drawn == tuple(latest[-8:])
    # statistics over all 48: the design values (the mix's pooled Gmm) of the specimens the
    # control charts show against their own Rice; %Gmm scales as 1/Gmm
    va = next(r for r in d["volumetric_rows"] if r["key"] == "va")
    qc_va = next(q for q in d["qc"]["quantities"] if q["key"] == "va")
    own = {r["specimen"]: r["gmm"] for r in d["qc"]["specimen_gmm"]}
    pooled = d["mix"]["gmm"]
    values = [100 - (100 - p["value"]) * own[p["specimen"]] / pooled for p in qc_va["points"]]
    assert va["n"] == 48 and va["value"] == pytest.approx(np.mean(values))
    assert va["sd"] == pytest.approx(np.std(values, ddof=1)) and va["max"] == pytest.approx(max(values))
    # the band at Ndes = 100 (a grid point, a logged gyration): percentiles of %Gmm at Ndes
    band = sheet.band
    at = np.flatnonzero(band["gyration"] == 100)[0]
    ndes = [p["value"] * own[p["specimen"]] / pooled
            for p in next(q for q in d["qc"]["quantities"] if q["key"] == "pct_gmm_ndes")["points"]]
    assert band["n"] == 48
    assert band["median"][at] == pytest.approx(np.median(ndes))
    assert band["low"][at] == pytest.approx(np.percentile(ndes, 5)) and band["high"][at] == pytest.approx(np.percentile(ndes, 95))
    # the hidden specimen is flagged on the sheet's control chart too
    assert [f["specimens"] for f in qc_va["flags"] if f["rule"] == "beyond tolerance"] == [[specimen_id(HIDDEN)]]


def test_summary_sheet_selection(production):
    from labtool.report.sheet import Selection, mix_sheet
    from labtool.store.db import connect

    conn = connect(production)
    d = mix_sheet(conn, MIX_ID, date="2026-12-01", specimens="from:2026-04-06").data
    assert [s["id"] for s in d["specimens"]] == [specimen_id(i) for i in range(40, 48)]
    d = mix_sheet(conn, MIX_ID, date="2026-12-01", specimens=Selection.parse("latest:3")).data
    assert [s["id"] for s in d["specimens"]] == [specimen_id(i) for i in range(45, 48)]
    assert len(mix_sheet(conn, MIX_ID, date="2026-12-01", specimens="all").data["specimens"]) == 48
    for bad in ("latest:0", "latest:x", "from:2026-13-01", "everything"):
        with pytest.raises(ValueError, match="expected all, latest:N"):
            Selection.parse(bad)


@pytest.mark.parametrize("module_db_path", ["sqlite"], indirect=True)  # the PDF's rendering: one engine is enough
def test_summary_sheet_pdf_has_at_most_six_pages_and_the_charts(production, tmp_path):
    from click.testing import CliRunner
    from pypdf import PdfReader

    from labtool.cli import cli

    out = tmp_path / "plant.pdf"
    result = CliRunner().invoke(cli, ["--db", str(production), "report", MIX_ID, "-o", str(out), "--json",
                                      "--criteria", "dot-production", "--date", "2026-12-01"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)[0]["pages"] <= 6
    text = "\n".join(p.extract_text() for p in PdfReader(out).pages)
    assert "Control charts: 48 specimens, 2026-04-01 to 2026-04-06" in text
    assert "the latest 12 of 48 specimens" in text and "not confirmed" in text
    # the hidden out-of-tolerance specimen is listed under its quantity's plain name
    assert f"Va, air voids at Ndes beyond tolerance: {specimen_id(HIDDEN)}" in " ".join(text.split())
    bad = CliRunner().invoke(cli, ["--db", str(production), "report", MIX_ID, "--specimens", "latest:0"])
    assert bad.exit_code == 2 and "--specimens" in bad.output


def test_export_of_a_production_mix_has_every_specimen(production, tmp_path):
    from click.testing import CliRunner
    from openpyxl import load_workbook

    from labtool.cli import cli

    out = tmp_path / "plant.xlsx"
    result = CliRunner().invoke(cli, ["--db", str(production), "export", MIX_ID, "-o", str(out)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    ws = load_workbook(out, read_only=True)["Specimens"]
    ids = [r[0] for r in ws.iter_rows(min_row=2, values_only=True) if r[0]]
    assert ids == [specimen_id(i) for i in range(48)]
    charts_ws = load_workbook(out, read_only=True)["Control charts"]
    hidden = [r for r in charts_ws.iter_rows(min_row=2, values_only=True) if r[0] == "va" and r[1] == specimen_id(HIDDEN)]
    assert len(hidden) == 1 and hidden[0][2] == "2026-04-03" and "beyond tolerance" in hidden[0][-1]


def test_specimen_sheet_of_a_production_specimen(production):
    from labtool.report.sheet import specimen_sheet
    from labtool.store.db import connect

    conn = connect(production)
    d = specimen_sheet(conn, specimen_id(HIDDEN), date="2026-12-01").data
    assert [s["id"] for s in d["specimens"]] == [specimen_id(HIDDEN)] and d["qc"] is None
    assert d["volumetrics"]["va"] == pytest.approx(100 - d["volumetrics"]["pct_gmm_ndes"])


LAB_QC_SET = """
name = "lab-qc"
extends = "dot-production"
version = "1"
source = "test"

[[tolerance]]
quantity = "gmb"
target = "jmf"
minus = 0.010
plus = 0.030

[jmf."PLANT-9.5"]
gmb = 2.400
"""


def test_a_lab_set_gives_its_own_jmf_and_tolerance(production, tmp_path, monkeypatch):
    from labtool.volumetrics import CRITERIA_DIR_ENV

    (tmp_path / "lab.toml").write_text(LAB_QC_SET)
    monkeypatch.setenv(CRITERIA_DIR_ENV, str(tmp_path))
    out = json.loads(_qc(production, "--json", "--criteria", "lab-qc").stdout)
    q = {x["key"]: x for x in out["quantities"]}
    # the lab's row replaces the list: gmb 2.400 -0.010/+0.030, nothing else has a row
    assert q["gmb"]["limits"]["target"] == pytest.approx(2.400)
    assert q["gmb"]["limits"]["low"] == pytest.approx(2.390) and q["gmb"]["limits"]["high"] == pytest.approx(2.430)
    assert "JMF of mix PLANT-9.5 in lab-qc" in q["gmb"]["limits"]["source"] and q["gmb"]["limits"]["confirmed"]
    assert q["va"]["limits"]["source"].startswith("lab-qc design criteria")
    # every point below 2.390 is beyond tolerance, and only those
    low = [p["specimen"] for p in q["gmb"]["points"] if p["value"] < 2.390]
    assert [f["specimens"][0] for f in q["gmb"]["flags"] if f["rule"] == "beyond tolerance"] == low and low


def test_a_bad_tolerance_row_is_a_clear_error(production, tmp_path, monkeypatch):
    from click.testing import CliRunner

    from labtool.cli import cli

    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nversion = "1"\nsource = "x"\n[[tolerance]]\nquantity = "airvoids"\nmax = 5.0\n')
    result = CliRunner().invoke(cli, ["--db", str(production), "qc", MIX_ID, "--criteria", str(bad)])
    assert result.exit_code == 1
    assert f"{bad}: [[tolerance]] row 1: quantity 'airvoids' is not one of va, pct_gmm_nini" in result.stderr


def test_the_python_api_gives_the_same_charts(production):
    import labtool

    with labtool.open(production) as store:
        out = store.qc(MIX_ID, "2026-04-03", "2026-04-03", criteria="dot-production")
    va = next(q for q in out.quantities if q["key"] == "va")
    assert out.n_specimens == 8 and [f["specimens"] for f in va["flags"] if f["rule"] == "beyond tolerance"] == [[specimen_id(HIDDEN)]]
