"""Trial series and the optimum binder content; specimen exclusion; compaction dates.

The series are written here as a lab would give them (a run workbook: a mix design with a
Design ID row, a gravities sheet, one height log per specimen), from a known Va(Pb), so the
optimum is known in closed form."""

from __future__ import annotations

import json
import math

import numpy as np

import pytest
from openpyxl import Workbook

from conftest import SAMPLE
from engines import SQLITE_ONLY, db_path, dump_store, pg_db, pg_server, rows  # noqa: F401
from labtool.importers.dates import DateError, normalise_date

GSE, GSB, GB, NDES = 2.700, 2.650, 1.030, 100
AREA_CM2 = math.pi * 15.0 ** 2 / 4.0


def gmm_at(pb):
    return 100.0 / ((100.0 - pb) / GSE + pb / GB)


def write_series(path, design, pbs, va_of_pb, *, rice_at=None, scatter=(0.0, 0.0, 0.0), dates=None, no_gmb=()):
    """A run workbook of one trial series: per trial three specimens whose Va at Ndes is
    va_of_pb(pb) + scatter[k]; Rice results for every trial (rice_at None) or one trial."""
    wb = Workbook()
    wb.remove(wb.active)
    mixes = [f"{design}-{pb:.2f}" for pb in pbs]
    ws = wb.create_sheet("Mix design")
    for row in (["Mix ID", *mixes], ["Design ID", *[design] * len(pbs)], ["NMAS (mm)", *[9.5] * len(pbs)],
                ["Pb (%)", *pbs], ["Gb", *[GB] * len(pbs)], ["Gsb", *[GSB] * len(pbs)], ["Ndes", *[NDES] * len(pbs)],
                ["Design traffic (M ESALs)", *[10] * len(pbs)], [], ["Sieve (mm)", "% passing"],
                [12.5, *[100] * len(pbs)], [9.5, *[94.7] * len(pbs)], [4.75, *[61.3] * len(pbs)],
                [2.36, *[38.2] * len(pbs)], [0.6, *[16.4] * len(pbs)], [0.075, *[4.3] * len(pbs)]):
        ws.append(row)
    grav = wb.create_sheet("Gravities")
    grav.append(["Test", "Mix", "Specimen", "Sample", "Method", "Value"])
    for mix, pb in zip(mixes, pbs):
        if rice_at is None or pb == rice_at:
            grav.append(["Gmm", mix, None, "1", "value", round(gmm_at(pb), 4)])
    for i, (mix, pb) in enumerate(zip(mixes, pbs)):
        for k in range(3):
            sid = f"{mix}-{k + 1}"
            pct_final = 100.0 - va_of_pb(pb) - scatter[k]
            gmb = gmm_at(pb) * pct_final / 100.0
            height = 115.0
            mass = round(gmb * AREA_CM2 * height / 10.0, 1)
            gmb = mass / (AREA_CM2 * height / 10.0)  # the log's own final height gives this Gmb
            if sid not in no_gmb:
                grav.append(["Gmb", mix, sid, None, "value", round(gmb, 5)])
            log = wb.create_sheet(sid)
            date = dates[i] if dates else f"2024-06-{i + 1:02d}"
            for row in (["Specimen ID", sid], ["Mix ID", mix], ["Mass (g)", mass], ["Diameter (mm)", 150.0],
                        ["Pressure (kPa)", 600], ["Angle (deg)", 1.16], ["Date", date],
                        ["Compaction temperature (°C)", 150], ["Compactor", "SGC-7"], ["Operator", "R. Tester"],
                        [], ["Gyration", "Height (mm)"]):
                log.append(row)
            for n in range(0, NDES + 1):
                pct = pct_final + 8.3 * (math.log10(1 + n) - math.log10(1 + NDES))
                log.append([n, round(height * pct_final / pct, 3)])
    wb.save(path)
    return mixes


def hidden_va(pb):
    """Va(Pb) with its 4.0 % at Pb = 5.15 (closed form of the quadratic below)."""
    d = pb - 5.15
    return 4.0 - 2.2 * d + 0.35 * d * d


# ---------------------------------------------------------------------------- the optimum

def test_hidden_series_optimum_read_back(run, tmp_path):
    path = tmp_path / "hidden.xlsx"
    write_series(path, "HID", [4.5, 5.0, 5.5, 6.0], hidden_va, scatter=(0.12, -0.07, -0.05))
    run("import", path)
    r = json.loads(run("design", "HID", "--json").stdout)
    assert {"design", "trials", "optimum_pb", "at_optimum", "checks"} <= set(r)
    assert r["design"] == "HID" and [t["pb_pct"] for t in r["trials"]] == [4.5, 5.0, 5.5, 6.0]
    for t in r["trials"]:
        assert {"mix", "pb_pct", "va", "vma", "vfa", "pct_gmm_nini", "dp", "gmb"} <= set(t)
        # mean of the three specimens: the scatter averages to zero
        assert t["va"] == pytest.approx(hidden_va(t["pb_pct"]), abs=0.01)
        assert t["gmm_source"] == "Rice test of this trial" and t["n_specimens"] == 3
    assert r["optimum_pb"] == pytest.approx(5.15, abs=0.05)
    assert r["at_optimum"]["va"] == pytest.approx(4.0, abs=0.05)
    assert r["fits"]["va"]["kind"] == "quadratic" and not r["extrapolated"]
    # VMA at the optimum by hand: Gmb = Gmm·(100 - Va)/100, VMA = 100 - Gmb·Ps/Gsb
    gmb = gmm_at(5.15) * 0.96
    assert r["at_optimum"]["gmb"] == pytest.approx(gmb, abs=0.002)
    assert r["at_optimum"]["vma"] == pytest.approx(100 - gmb * (100 - 5.15) / GSB, abs=0.08)
    checks = {c["name"]: c for c in r["checks"]}
    assert checks["pct_gmm_ndes"]["value"] == pytest.approx(96.0, abs=0.05) and checks["pct_gmm_ndes"]["pass"]


@SQLITE_ONLY  # the Gse arithmetic; the series is read on both engines above
def test_gmm_carried_through_gse_from_one_rice_test(run, tmp_path):
    path = tmp_path / "one-rice.xlsx"
    write_series(path, "ONE", [4.5, 5.0, 5.5, 6.0], hidden_va, rice_at=5.0)
    run("import", path)
    r = json.loads(run("design", "ONE", "--json").stdout)
    by_pb = {t["pb_pct"]: t for t in r["trials"]}
    assert by_pb[5.0]["gmm_source"] == "Rice test of this trial"
    gse = (100 - 5.0) / (100 / round(gmm_at(5.0), 4) - 5.0 / GB)  # Gse = Ps/(100/Gmm - Pb/Gb)
    for pb in (4.5, 5.5, 6.0):
        assert "carried" in by_pb[pb]["gmm_source"]
        assert by_pb[pb]["gmm"] == pytest.approx(100 / ((100 - pb) / gse + pb / GB), rel=1e-9)
    assert r["gmm_method"] == "Gse carried from a trial with a Rice test to the others"
    assert r["optimum_pb"] == pytest.approx(5.15, abs=0.05)


def test_target_not_bracketed_is_refused_unless_extrapolate(run, tmp_path, db_path):  # noqa: F811
    path = tmp_path / "dry.xlsx"
    write_series(path, "DRY", [4.0, 4.5, 5.0], lambda pb: hidden_va(pb) + 0.0)  # Va 6.3..4.3, all above 4
    run("import", path)
    before = dump_store(db_path)
    refused = run("design", "DRY", expect=1)
    assert "target Va 4 % is not bracketed" in refused.stderr and "--extrapolate" in refused.stderr
    assert "add a trial at higher Pb" in refused.stderr
    r = json.loads(run("design", "DRY", "--extrapolate", "--json").stdout)
    assert r["extrapolated"] and r["optimum_pb"] > 5.0
    assert r["optimum_pb"] == pytest.approx(5.15, abs=0.05)  # the quadratic continues the true curve
    assert any("outside the trials' Pb" in n for n in r["notes"])
    assert dump_store(db_path) == before  # design reads only


def test_unknown_design_names_the_known_ones(run, tmp_path):
    path = tmp_path / "s.xlsx"
    write_series(path, "KNOWN", [4.5, 5.5], hidden_va)
    run("import", path)
    out = run("design", "NOPE", expect=1)
    assert "design 'NOPE' is not in the store; expected one of: KNOWN" in out.stderr
    r = json.loads(run("design", "KNOWN", "--json").stdout)
    assert r["fits"]["va"]["kind"] == "linear"  # two trials: a straight line
    va = [hidden_va(4.5), hidden_va(5.5)]
    assert r["optimum_pb"] == pytest.approx(4.5 + (va[0] - 4.0) / (va[0] - va[1]), abs=0.01)


# ---------------------------------------------------------------------------- exclusion

def test_exclusion_is_audited_and_never_averaged(run, tmp_path):
    path = tmp_path / "x.xlsx"
    mixes = write_series(path, "EXC", [4.5, 5.0, 5.5, 6.0], hidden_va, scatter=(0.0, 0.0, 1.5))
    run("import", path)
    odd = f"{mixes[1]}-3"
    trial = lambda r: next(t for t in r["trials"] if t["mix"] == mixes[1])  # noqa: E731
    with_odd = trial(json.loads(run("design", "EXC", "--json").stdout))
    assert with_odd["va"] == pytest.approx(hidden_va(5.0) + 0.5, abs=0.01)  # (0 + 0 + 1.5)/3
    run("exclude", odd, "--reason", "cracked on extrusion")
    r = json.loads(run("design", "EXC", "--json").stdout)
    t = trial(r)
    assert t["n_specimens"] == 2 and odd not in t["specimens"]
    assert t["va"] == pytest.approx(hidden_va(5.0), abs=0.01)
    assert t["left_out"] == [{"id": odd, "kind": "excluded", "reason": "excluded: cracked on extrusion",
                              "by": t["left_out"][0]["by"], "at": t["left_out"][0]["at"]}]
    vol = json.loads(run("volumetrics", mixes[1], "--json").stdout)
    assert vol["n_specimens"] == 2 and vol["va"] == pytest.approx(hidden_va(5.0), abs=0.01)
    listed = {s["id"]: s for s in json.loads(run("specimens", "--mix", mixes[1], "--json").stdout)}
    assert listed[odd]["excluded"] == "cracked on extrusion"
    run("include", odd)
    assert trial(json.loads(run("design", "EXC", "--json").stdout))["n_specimens"] == 3
    history = json.loads(run("history", odd, "--json").stdout)
    actions = [(e["action"], e["details"].get("reason"), (e["replaced"] or {}).get("reason")) for e in history]
    assert actions[-2:] == [("exclude", "cracked on extrusion", None), ("include", None, "cracked on extrusion")]
    assert "no reason given" in run("exclude", odd, "--reason", "  ", expect=1).stderr
    assert "not excluded" in run("include", odd, expect=1).stderr


def test_sheet_shows_the_excluded_specimen_and_leaves_it_out(run, tmp_path, store):
    from labtool.report.sheet import mix_sheet

    path = tmp_path / "x.xlsx"
    mixes = write_series(path, "EXS", [5.0, 5.5], hidden_va, scatter=(0.0, 0.0, 1.5))
    run("import", path)
    run("exclude", f"{mixes[0]}-3", "--reason", "bad SSD")
    sheet = mix_sheet(store, mixes[0], date="2024-06-30")
    rows = {s["id"]: s for s in sheet.data["specimens"]}
    assert rows[f"{mixes[0]}-3"]["excluded"] and rows[f"{mixes[0]}-3"]["status"] == "excluded: bad SSD"
    assert sheet.data["volumetrics"]["n_specimens"] == 2
    assert [c.id for c in sheet.curves] == [f"{mixes[0]}-1", f"{mixes[0]}-2"]
    assert "Not in the means" in sheet.data["left_out_note"]
    assert rows[f"{mixes[0]}-1"]["compaction_temp_c"] == 150 and rows[f"{mixes[0]}-1"]["operator"] == "R. Tester"


def test_specimen_without_measured_gmb_is_flagged_out_of_means(run, tmp_path):
    path = tmp_path / "g.xlsx"
    write_series(path, "NOG", [5.0, 5.5], hidden_va, no_gmb=("NOG-5.00-2",))
    run("import", path)
    t = json.loads(run("design", "NOG", "--json").stdout)["trials"][0]
    assert t["n_specimens"] == 2 and t["left_out"][0]["kind"] == "no measured Gmb"
    t = json.loads(run("design", "NOG", "--include-flagged", "--json").stdout)["trials"][0]
    assert t["n_specimens"] == 3


# ---------------------------------------------------------------------------- dates

@pytest.mark.parametrize("text, iso", [
    ("2024-06-05", "2024-06-05"), ("2024/6/5", "2024-06-05"), ("2024-06-05 00:00:00", "2024-06-05"),
    ("05.06.2024", "2024-06-05"), ("13/06/2024", "2024-06-13"), ("06/13/2024", "2024-06-13"),
    ("06/06/2024", "2024-06-06"), ("5 June 2024", "2024-06-05"), ("June 5, 2024", "2024-06-05"),
])
def test_dates_are_normalised_to_iso(text, iso):
    assert normalise_date(text) == iso


def test_ambiguous_date_is_refused_with_a_hint():
    with pytest.raises(DateError, match="ambiguous.*2024-06-05 day-first or 2024-05-06 month-first.*--date-format"):
        normalise_date("05/06/2024")
    assert normalise_date("05/06/2024", "DMY") == "2024-06-05"
    assert normalise_date("05/06/2024", "MDY") == "2024-05-06"
    assert normalise_date("05-06-2024", "%d-%m-%Y") == "2024-06-05"
    assert normalise_date("2024-06-05", "%d/%m/%Y") == "2024-06-05"  # ISO stays ISO
    with pytest.raises(DateError, match="does not match --date-format"):
        normalise_date("5 June 2024", "%d/%m/%Y")
    with pytest.raises(DateError, match="not a calendar date"):
        normalise_date("2024-02-30")


def test_import_refuses_an_ambiguous_date_and_leaves_the_store(run, tmp_path, db_path):  # noqa: F811
    run("import", SAMPLE / "paper-3N" / "run.xlsx")
    path = tmp_path / "amb.xlsx"
    write_series(path, "AMB", [5.0, 5.5], hidden_va, dates=["05/06/2024", "2024-06-07"])
    before = dump_store(db_path)
    out = run("import", path, expect=1)
    assert "amb.xlsx:AMB-5.00-1:7:B: date '05/06/2024' is ambiguous" in out.stderr
    assert "--date-format DMY" in out.stderr
    assert dump_store(db_path) == before
    run("import", path, "--date-format", "DMY")
    r = json.loads(run("specimens", "--mix", "AMB-5.00", "--json").stdout)
    assert rows(db_path, "SELECT compacted_on, compaction_temp_c, compactor_id, operator FROM specimens "
                "WHERE id = 'AMB-5.00-1'") == [("2024-06-05", 150.0, "SGC-7", "R. Tester")]
    assert len(r) == 3


# ---------------------------------------------------------------------------- the design sheet and config

def _pdf_text(path) -> str:
    from pypdf import PdfReader
    return "\n".join(page.extract_text() for page in PdfReader(str(path)).pages)


@SQLITE_ONLY  # the PDF's text; what it reads is read on both engines above
def test_design_sheet_pdf(run, tmp_path):
    path = tmp_path / "s.xlsx"
    write_series(path, "SHEET", [4.5, 5.0, 5.5, 6.0], hidden_va, scatter=(0.12, -0.07, -0.05))
    run("import", path)
    run("exclude", "SHEET-5.00-3", "--reason", "broken corner")
    out = tmp_path / "design.pdf"
    run("report", "--design", "SHEET", "-o", out, "--date", "2024-07-01")
    text = _pdf_text(out)
    r = json.loads(run("design", "SHEET", "--json").stdout)
    assert f"Pb = {r['optimum_pb']:.2f} %" in text
    for label in ("Va, air voids at Ndes", "VMA at Ndes", "VFA at Ndes", "%Gmm at Nini", "DP, dust proportion", "Gmb at Ndes"):
        assert label in text
    assert "EXCLUDED" in text and "broken corner" in text
    assert "Compaction record" in text and "R. Tester" in text and "SGC-7" in text and "2024-06-02" in text
    assert "No predicted series: no calibration in the store" in text
    # client-facing: no developer notes, no internal documents, no header nag
    for word in ("DOMAIN", "MODEL.md", "not confirmed", "laboratory not named", "LABTOOL_LAB_NAME", "check:"):
        assert word not in text
    assert "Criteria: AASHTO M 323 / R 35 Superpave volumetric design criteria; AASHTO M 323 and R 35 as quoted" in " ".join(text.split())


@SQLITE_ONLY  # labtool.toml beside the store's file
def test_lab_config_beside_the_store_and_given(run, tmp_path, db_path):  # noqa: F811
    from PIL import Image

    path = tmp_path / "s.xlsx"
    write_series(path, "CFG", [5.0, 5.5], hidden_va)
    run("import", path)
    Image.new("RGB", (40, 20), (200, 30, 30)).save(tmp_path / "logo.png")
    (db_path.parent / "labtool.toml").write_text('[lab]\nname = "County Materials Lab"\n'
                                                 'address = "12 Quarry Road\\nSpringfield"\nlogo = "logo.png"\n')
    out = tmp_path / "cfg.pdf"
    run("report", "CFG-5.00", "-o", out, "--units", "us")
    text = _pdf_text(out)
    assert "County Materials Lab" in text and "12 Quarry Road" in text and "Springfield" in text
    assert "No. 4" in text and "3/8 in" in text
    from pypdf import PdfReader
    assert any("/Image" in str(x) or "/XObject" in str(x) for x in PdfReader(str(out)).pages[0]["/Resources"].keys())
    run("report", "CFG-5.00", "-o", tmp_path / "o.pdf", "--lab", "Other Lab")
    named = _pdf_text(tmp_path / "o.pdf")
    assert "Other Lab" in named and "County Materials Lab" not in named and "12 Quarry Road" in named
    other = tmp_path / "other.toml"
    other.write_text('[lab]\nname = "Second Site"\n')
    run("report", "CFG-5.00", "-o", tmp_path / "g.pdf", "--config", other)
    assert "Second Site" in _pdf_text(tmp_path / "g.pdf")
    other.write_text('[lab]\nname = "x"\ncolour = "red"\n')
    bad = run("report", "CFG-5.00", "-o", tmp_path / "b.pdf", "--config", other, expect=1)
    assert f"{other}: [lab] has unknown key colour; expected name, address, logo" in bad.stderr
    other.write_text('[lab]\nname = "x"\nlogo = "missing.png"\n')
    assert "no such file" in run("report", "CFG-5.00", "-o", tmp_path / "b.pdf", "--config", other, expect=1).stderr
    other.write_text('[lab\nname = "x"\n')
    assert "not valid TOML" in run("report", "CFG-5.00", "-o", tmp_path / "b.pdf", "--config", other, expect=1).stderr
    assert not (tmp_path / "b.pdf").exists()


@SQLITE_ONLY  # the sheet's HTML
def test_no_config_no_lab_block(run, tmp_path):
    path = tmp_path / "s.xlsx"
    write_series(path, "NOC", [5.0, 5.5], hidden_va)
    run("import", path)
    run("report", "NOC-5.00", "-o", tmp_path / "n.html")
    html = (tmp_path / "n.html").read_text()
    assert "lab-block" not in html.split("</style>")[1] and "laboratory not named" not in html


def test_predicting_the_series_from_one_trial_by_hand():
    from labtool.design.predicted import _from_one_trial
    from labtool.design.series import evaluate, smooth_fit, solve_optimum

    # the model's Va runs 1 % per 0.5 % Pb below the measured, shifted by +0.5 at every trial
    rows = [{"mix": m, "pb_pct": pb, "va": va, "va_measured": meas}
            for m, pb, va, meas in (("A", 4.5, 5.5, 6.0), ("B", 5.0, 4.5, 5.0), ("C", 5.5, 3.5, 4.0))]
    work = [{"row": {"mix": r["mix"], "n_specimens": 3}} for r in rows]
    out = _from_one_trial(rows, work, {"target_va": 4.0, "optimum_pb": 5.5}, smooth_fit, solve_optimum, evaluate)
    assert [a["compacted"] for a in out] == ["A", "B", "C"]
    for a in out:  # the shift from any trial is +0.5: every other trial exactly right
        assert a["shift_va"] == pytest.approx(0.5) and a["va_rmse"] == pytest.approx(0.0, abs=1e-12)
        assert a["trials_saved"] == 2 and a["specimens_saved"] == 6
        assert a["optimum_pb"] == pytest.approx(5.5) and a["optimum_error"] == pytest.approx(0.0, abs=1e-9)
    rows[1]["va"] = 4.0  # B predicted 0.5 % too low against the others
    a = _from_one_trial(rows, work, {"target_va": 4.0, "optimum_pb": 5.5}, smooth_fit, solve_optimum, evaluate)[0]
    assert [p["error"] for p in a["predicted"]] == pytest.approx([-0.5, 0.0])
    assert a["va_rmse"] == pytest.approx(math.sqrt(0.125)) and a["va_max_abs_error"] == pytest.approx(0.5)


@SQLITE_ONLY  # PDFs byte for byte; report --all's workers on a server: tests/test_sheet_one_writer.py
def test_report_all_in_parallel_writes_the_same_files_as_one_by_one(run, tmp_path, monkeypatch):
    path = tmp_path / "s.xlsx"
    write_series(path, "PAR", [4.5, 5.0, 5.5], hidden_va)
    run("import", path)
    run("exclude", "PAR-5.00-2", "--reason", "chipped")
    run("report", "--all", "-o", tmp_path / "pool", "--date", "2024-07-01")
    monkeypatch.setenv("LABTOOL_REPORT_WORKER", "0")
    run("report", "--all", "-o", tmp_path / "serial", "--date", "2024-07-01")
    names = sorted(p.name for p in (tmp_path / "pool").iterdir())
    assert names == ["PAR-4.50.pdf", "PAR-5.00.pdf", "PAR-5.50.pdf"]
    assert names == sorted(p.name for p in (tmp_path / "serial").iterdir())
    for name in names:
        assert (tmp_path / "pool" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name
    assert "EXCLUDED" in _pdf_text(tmp_path / "pool" / "PAR-5.00.pdf")


@SQLITE_ONLY  # the model's series (a calibration is read on both: tests/test_calibration.py)
def test_model_series_gives_air_voids_falling_with_binder_content(run):
    """The demo's case: calibrated on the FHWA mixes, the terminal reading predicts the
    synthetic 3N50D trials' Va at Ndes falling 2-3 % per 1 % Pb (the rate designers see) and
    an optimum inside the trials' range. (The additive reading predicted no air voids at
    Ndes for every trial; each trial is predicted with the series' Gmm rule, the Gse of the
    trial with a Rice test carried to its Pb.)"""
    from conftest import FHWA

    run("import", SAMPLE / "design-3N50" / "trials.xlsx", FHWA)
    run("calibrate", "--quiet", "--mix", "20RAP", "--mix", "40RAP-B", "--mix", "40RAP-P")
    r = json.loads(run("design", "3N50D", "--json").stdout)
    predicted = r["predicted"]
    assert predicted["available"] is True
    pb = np.array([t["pb_pct"] for t in predicted["trials"]])
    va = np.array([t["va"] for t in predicted["trials"]])
    rates = -np.diff(va) / np.diff(pb)
    assert np.all((rates >= 2.0) & (rates <= 3.0)), rates
    assert pb.min() < predicted["optimum_pb"] < pb.max()
