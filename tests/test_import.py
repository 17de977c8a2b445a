"""Importing the sample data, the FHWA workbook and the templates; %Gmm by hand. The tests run
on an SQLite file and on a PostgreSQL database (tests/engines.py), but for the whole sample data
and the FHWA workbook, which tests/test_pg_store.py imports on both engines and compares."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import FHWA, PAPER_RUN, ROOT, SAMPLE
from engines import SQLITE_ONLY, db_path, dump_store, pg_db, pg_server  # noqa: F401
from labtool.store.queries import load_curve, load_mix


@SQLITE_ONLY  # these files on a server: tests/test_pg_store.py (every mix, specimen and curve against SQLite's)
def test_sample_data_and_fhwa_import(run, store):
    result = run("import", SAMPLE / "paper-3N", FHWA, "--json")
    outcome = json.loads(result.stdout)
    assert [f["status"] for f in outcome["files"]] == ["imported"] * 4
    mixes = json.loads(run("mixes", "--json").stdout)
    assert sorted(m["id"] for m in mixes) == ["20RAP", "3N100", "3N30", "3N50", "40RAP-B", "40RAP-P"]
    specimens = json.loads(run("specimens", "--json").stdout)
    assert len(specimens) == 9 + 2 + 9
    assert {s["id"]: s["mix"] for s in specimens}["3N50-4"] == "3N50"


def test_hand_computation_of_pct_gmm(run):
    """3N50-1 from the raw masses and heights in sample_data/paper-3N/run.xlsx.

    Rice (bowl): Gmm1 = 2074.8/(2074.8 − 1241.4) = 2.48956, Gmm2 = 2113.4/(2113.4 − 1262.2)
    = 2.48285, mean Gmm = 2.48620. SSD: Gmb = 4857.2/(4865.4 − 2815.6) = 2.36960.
    Final height (N = 100) 114.3 mm; %Gmm(N) = 100·Gmb·h_final/(Gmm·h_N).
    """
    run("import", PAPER_RUN)
    gmm = (2074.8 / (2074.8 - 1241.4) + 2113.4 / (2113.4 - 1262.2)) / 2
    gmb = 4857.2 / (4865.4 - 2815.6)
    by_hand = {1: 100 * gmb * 114.3 / (gmm * 133.2), 100: 100 * gmb * 114.3 / (gmm * 114.3)}
    assert by_hand[1] == pytest.approx(81.786, abs=0.001)
    assert by_hand[100] == pytest.approx(95.310, abs=0.001)
    rows = run("curve", "3N50-1", "--csv").stdout.strip().splitlines()
    assert rows[0] == "specimen,mix,gyration,height_mm,gmb_est,pct_gmm,phi_mix"
    table = {int(r.split(",")[2]): r.split(",")[2:] for r in rows[1:]}
    for n in (1, 100):  # N = 1, Ndes, and N_final (= Ndes for this specimen)
        assert float(table[n][3]) == pytest.approx(by_hand[n], abs=0.01)
        assert float(table[n][4]) == pytest.approx(by_hand[n] / 100, abs=1e-4)
    # Gmb_est(N) = W_m/(π·d²/4·h_N)/γ_w with W_m = 4858.3 g, d = 150 mm, γ_w = 1 g/cm³
    assert float(table[100][2]) == pytest.approx(4858.3 / (np.pi * 150**2 / 4 * 114.3 / 1000), abs=1e-4)
    curve = json.loads(run("curve", "3N50-1", "--json").stdout)
    assert curve["correction"] == pytest.approx(gmb / (4858.3 / (np.pi * 150**2 / 4 * 114.3 / 1000)), abs=1e-9)


def test_nmax_specimen_from_text_dump(run, store):
    """The printer dump carries Gmb in its header: 3N50-4 compacted to N = 160."""
    run("import", PAPER_RUN, SAMPLE / "paper-3N" / "3N50-4_nmax.txt")
    c = load_curve(store, "3N50-4")
    assert c.gyration[0] == 0 and c.gyration[-1] == 160
    assert c.gmb == pytest.approx(2.429, abs=0.0005)
    assert c.pct_gmm[-1] == pytest.approx(100 * 2.429 / c.gmm, abs=0.03)  # C makes %Gmm(final) = Gmb/Gmm


def test_semicolon_decimal_comma_cp1252(run, store):
    run("import", PAPER_RUN, SAMPLE / "paper-3N" / "3N30-4_semicolon.csv")
    c = load_curve(store, "3N30-4")
    assert c.angle_deg == pytest.approx(1.16)
    assert c.mass_g == pytest.approx(float((SAMPLE / "paper-3N" / "3N30-4_semicolon.csv").read_bytes()
                                           .decode("cp1252").splitlines()[2].split(";")[1].replace(",", ".")))
    assert c.height_mm[0] > c.height_mm[-1] > 100


@SQLITE_ONLY  # the FHWA workbook on a server: tests/test_pg_store.py (its mixes and curves against SQLite's)
def test_fhwa_workbook_values(run, store):
    run("import", FHWA)
    m = load_mix(store, "20RAP")
    assert m.ndes == 50 and m.nmas_mm == 12.5
    assert m.pb_pct == pytest.approx(5.826666666666667)
    assert m.gmm == pytest.approx(2.683333333333333)
    assert m.binder_viscosity_pa_s == 0.28 and m.binder_viscosity_defaulted
    assert dict(zip(m.gradation.sieve_mm, m.gradation.pct_passing))[12.5] == pytest.approx(99.36666666666667)
    # the workbook gives no Gsb; its as-built JMF's VMA and Va at Ndes imply one, by hand:
    # Gmm·(1 - Va/100)·(100 - Pb)/(100 - VMA) = 2.683333·0.965·94.173333/83.312958
    assert m.gsb == pytest.approx(2.683333333 * 0.965 * 94.173333333 / 83.312957650, rel=1e-8)
    assert "VMA" in m.extra["gsb_source"]
    c = load_curve(store, "20RAP-R1")
    assert list(c.gyration) == list(range(51))
    assert c.pct_gmm[0] == pytest.approx(78.29) and c.pct_gmm[50] == pytest.approx(96.53)
    assert load_curve(store, "40RAP-P-R2").pct_gmm[50] == pytest.approx(99.89)


def test_same_file_twice_is_one_copy(run, db_path):  # noqa: F811
    run("import", PAPER_RUN)
    before = dump_store(db_path)
    second = json.loads(run("import", PAPER_RUN, "--json").stdout)
    assert second["files"][0]["status"].startswith("already imported")
    assert dump_store(db_path) == before


def test_resaved_file_with_same_content_is_unchanged(run, db_path, tmp_path):  # noqa: F811
    """A copy with other bytes but the same records (here: a CSV with CRLF line ends)."""
    src = ROOT / "templates" / "import"
    run("import", src / "run_template.xlsx")
    csv = tmp_path / "log.csv"
    text = (src / "sgc_log_template.csv").read_text().replace("Gmb,2.412\n", "").replace("Gmm,2.487\n", "")
    csv.write_bytes(text.replace("\n", "\r\n").encode())
    before = {k: v for k, v in dump_store(db_path).items() if k != "imports"}
    out = json.loads(run("import", csv, "--json").stdout)
    assert out["files"][0]["status"] == "unchanged"
    assert {k: v for k, v in dump_store(db_path).items() if k != "imports"} == before


def test_changed_file_needs_replace_and_keeps_history(run, store, tmp_path):
    run("import", PAPER_RUN, SAMPLE / "paper-3N" / "3N50-4_nmax.txt")
    text = (SAMPLE / "paper-3N" / "3N50-4_nmax.txt").read_text()
    changed = tmp_path / "3N50-4_nmax.txt"
    changed.write_text(text.replace("Gmb: 2.429", "Gmb: 2.435"))
    refused = run("import", changed, expect=1)
    assert "gmb '3N50-4' is already in the store with different values" in refused.stderr
    assert "--replace" in refused.stderr
    run("import", changed, "--replace")
    assert load_curve(store, "3N50-4").gmb == pytest.approx(2.435)
    snap = store.execute("SELECT snapshot FROM superseded WHERE entity = 'gmb' AND entity_id = '3N50-4'").fetchone()
    assert json.loads(snap[0])["row"]["gmb"] == pytest.approx(2.429)


@SQLITE_ONLY  # a dry run on a server store: test_import_messages.py (both engines)
def test_dry_run_writes_nothing(run, db_path):  # noqa: F811
    run("import", FHWA)
    before = dump_store(db_path)
    out = json.loads(run("import", PAPER_RUN, "--dry-run", "--json").stdout)
    assert out["files"][0]["status"] == "would import"
    assert dump_store(db_path) == before


def test_templates_import(run, store):
    tmpl = ROOT / "templates" / "import"
    run("import", tmpl / "run_template.xlsx")
    c = load_curve(store, "EXAMPLE-1")
    assert c.mix_id == "EXAMPLE-MIX" and len(c.gyration) == 6
    assert c.gmb == pytest.approx(4780.2 / (4786.9 - 2805.0))


def test_height_in_inches_and_tab_separated(run, store, tmp_path):
    run("import", ROOT / "templates" / "import" / "run_template.xlsx")
    log = tmp_path / "inch.tsv"
    log.write_text("Specimen ID\tIN-1\nMix ID\tEXAMPLE-MIX\nMass (g)\t4800\nDiameter (in)\t5.906\n\n"
                   "Gyration No.\tHeight (in)\tShear (kPa)\n1\t5.0\t300\n2\t4.9\t310\n3\t4.85\t305\n")
    run("import", log)
    c = load_curve(store, "IN-1")
    assert c.height_mm == pytest.approx([127.0, 124.46, 123.19])
    assert c.diameter_mm == pytest.approx(150.01, abs=0.01)
    extra = store.execute("SELECT extra FROM gyrations WHERE specimen_id = 'IN-1' AND n = 2").fetchone()[0]
    assert json.loads(extra) == {"Shear (kPa)": "310"}  # extra columns are kept
