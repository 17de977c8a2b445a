"""Production samples: ignition-oven binder content (AASHTO T 308, measured − calibration
factor) and gradation per sample, imported one row per sample and charted against the JMF
(the mix design's Pb and gradation) and the tolerance rows of the criteria set. The tests run
on an SQLite file and on a PostgreSQL database (tests/engines.py), but for the upgrade of a
schema-8 file (SQLite's own) and the sheet's charts (rendering)."""

from __future__ import annotations

import json
import math
import sqlite3
import statistics
import sys

import pytest
from click.testing import CliRunner
from openpyxl import Workbook

from conftest import ROOT
from engines import SQLITE_ONLY, db_path, dump_store, no_store, pg_db, pg_server  # noqa: F401
from engines import row as store_row
from engines import rows as store_rows
from labtool.cli import cli
from labtool.store.db import connect, latest_schema_version, migrate_schema, schema_differences

sys.path.insert(0, str(ROOT / "scripts"))
from make_production_logs import MIX_ID, write_production_logs  # noqa: E402

TEMPLATES = ROOT / "templates" / "import"
HEADER = ["Sample ID", "Mix ID", "Date", "Lot", "Sublot", "Measured binder content (%)", "Calibration factor (%)",
          "12.5 mm", "9.5 mm", "4.75 mm", "2.36 mm", "0.075 mm"]
FACTOR = 0.30
# The mix (scripts/make_production_logs.py): Pb 5.4 %, % passing 4.75 / 2.36 / 0.075 mm = 62.0 / 40.0 / 4.6.
# dot-production: binder JMF ± 0.3 → 5.1..5.7 %; 4.75 mm ± 5 → 57..67; 2.36 mm ± 4 → 36..44; 0.075 mm ± 1 → 3.6..5.6.
BINDER = [5.45, 5.15, 5.60, 5.25, 5.55, 5.72, 5.30, 5.50, 5.20, 5.40]   # corrected; P-06 above 5.7
P475 = [60.5, 64.0, 67.6, 61.0, 65.0, 59.0, 63.5, 60.0, 64.5, 62.0]     # P-03 above 67
P236 = [39.0, 41.5, 43.0, 38.5, 41.0, 37.5, 40.5, 38.0, 42.0, 40.0]
P0075 = [4.4, 4.9, 5.2, 4.3, 4.8, 4.2, 4.7, 4.4, 5.0, 4.6]


def _rows(binder=BINDER, lots=None) -> list[list]:
    rows = []
    for i, pb in enumerate(binder):
        lot, sublot = lots[i] if lots else (None, None)
        rows.append([f"P-{i + 1:02d}", MIX_ID, f"2026-04-{i + 1:02d}", lot, sublot, round(pb + FACTOR, 2), FACTOR,
                     100.0, 95.0, P475[i % 10], P236[i % 10], P0075[i % 10]])
    return rows


def _csv(path, rows, header=HEADER):
    path.write_text("\n".join(",".join("" if c is None else str(c) for c in r) for r in [header, *rows]) + "\n",
                    encoding="utf-8")
    return path


def _xlsx(path, rows, sheet="Ignition", header=HEADER):
    wb = Workbook()
    ws = wb.active
    ws.title = sheet
    for r in [header, *rows]:
        ws.append(r)
    wb.save(path)
    return path


def _mix(folder):
    write_production_logs(folder, 0)
    return folder / "mix.csv"


def _cli(db, *args, expect=0):
    r = CliRunner().invoke(cli, ["--db", str(db), *map(str, args)], catch_exceptions=False)
    assert r.exit_code == expect, r.output
    return r


def _qc(db, *args) -> dict:
    return json.loads(_cli(db, "qc", MIX_ID, "--json", "--criteria", "dot-production", *args).stdout)


def test_out_of_tolerance_samples_are_flagged_by_name(tmp_path, db_path):  # noqa: F811
    """Ten samples; P-06's corrected binder content 5.72 % and P-03's 67.6 % passing 4.75 mm
    are outside the JMF tolerance (5.1–5.7 %, 57–67 %) but inside the control limits
    (mean + 2.66·mR̄ = 5.412 + 2.66·0.2989 = 6.207 %; 62.71 + 2.66·4.30 = 74.15 %): the flags
    name exactly those samples, and no other rule fires."""
    db = db_path
    _cli(db, "import", _mix(tmp_path), _csv(tmp_path / "samples.csv", _rows()))
    out = _qc(db)
    q = {x["key"]: x for x in out["quantities"]}
    binder, p475 = q["binder_content"], q["passing_4.75"]
    assert (binder["limits"]["low"], binder["limits"]["target"], binder["limits"]["high"]) == \
        (pytest.approx(5.1), pytest.approx(5.4), pytest.approx(5.7))
    assert (p475["limits"]["low"], p475["limits"]["high"]) == (pytest.approx(57.0), pytest.approx(67.0))
    assert [f["specimens"] for f in binder["flags"]] == [["P-06"]] and binder["flags"][0]["rule"] == "beyond tolerance"
    assert [f["specimens"] for f in p475["flags"]] == [["P-03"]] and p475["flags"][0]["rule"] == "beyond tolerance"
    assert binder["control"]["ucl"] == pytest.approx(5.412 + 3 * (2.69 / 9) / 1.128, abs=1e-9)
    assert p475["control"]["ucl"] == pytest.approx(62.71 + 3 * 4.3 / 1.128, abs=1e-9)
    assert q["passing_2.36"]["flags"] == [] and q["passing_0.075"]["flags"] == []
    assert [p["specimen"] for p in binder["points"]] == [f"P-{i:02d}" for i in range(1, 11)]
    assert all(x["per"] == "sample" for x in (binder, p475))
    text = _cli(db, "qc", MIX_ID, "--criteria", "dot-production").stdout
    assert "binder_content: beyond tolerance: P-06 (2026-04-06): 5.72 above the upper tolerance limit 5.7" in text
    assert "passing_4.75: beyond tolerance: P-03 (2026-04-03): 67.6 above the upper tolerance limit 67" in text


def test_corrected_binder_content_is_measured_minus_the_calibration_factor(tmp_path, db_path):  # noqa: F811
    """T 308 by hand: measured 5.71 %, calibration factor 0.31 % → 5.40 %. Both raw values
    are stored; the corrected one is not a column of the store."""
    db = db_path
    row = ["S-1", MIX_ID, "2026-05-02", "3", "3-1", 5.71, 0.31, 100, 95.4, 61.2, 39.9, 4.5]
    _cli(db, "import", _mix(tmp_path), _xlsx(tmp_path / "one.xlsx", [row]))
    stored = store_rows(db, "SELECT sampled_on, lot, sublot, binder_measured_pct, calibration_factor_pct "
                        "FROM production_samples")
    sieves = store_rows(db, "SELECT sieve_mm, pct_passing FROM production_sieves ORDER BY sieve_mm DESC")
    columns = list(store_row(db, "SELECT * FROM production_samples"))
    assert stored == [("2026-05-02", "3", "3-1", 5.71, 0.31)]
    assert sieves == [(12.5, 100.0), (9.5, 95.4), (4.75, 61.2), (2.36, 39.9), (0.075, 4.5)]
    assert not any("corrected" in c for c in columns)
    out = _qc(db)
    assert out["samples"][0]["binder_content_pct"] == pytest.approx(5.40, abs=1e-12)
    assert next(q for q in out["quantities"] if q["key"] == "binder_content")["points"][0]["value"] == \
        pytest.approx(5.40, abs=1e-12)


@pytest.mark.parametrize("column, changes, message", [
    ("F", {5: "5.6O"}, "measured binder content: '5.6O' is not a number; expected a percentage by mass of mix"),
    ("J", {8: 60.0}, "61 % passes 4.75 mm but only 60 % passes 9.5 mm; expected % passing not to increase"),
    ("G", {6: 8.5}, "calibration factor 8.5 % is outside -2–4 %; expected the oven calibration factor"),
    ("C", {2: "31/31/2026"}, "date '31/31/2026' is not a calendar date"),
])
def test_a_bad_cell_names_file_sheet_row_and_column_and_changes_nothing(tmp_path, db_path, column, changes, message):  # noqa: F811
    """Sample P-04 (row 5 of sheet 'Ignition') with one bad cell: one error line naming the
    file, sheet, row and column; the store as it was, the file's good rows not written."""
    db = db_path
    _cli(db, "import", _mix(tmp_path), _csv(tmp_path / "first.csv", _rows()[:3]))
    before = dump_store(db)
    rows = _rows()
    for i, value in changes.items():
        rows[3][i] = value
    bad = _xlsx(tmp_path / "bad.xlsx", rows)
    r = _cli(db, "import", bad, expect=1)
    errors = [line for line in r.stderr.splitlines() if "bad.xlsx" in line]
    assert len(errors) == 1, r.stderr
    assert f"{bad}:Ignition:5:{column}: {message}" in errors[0], errors[0]
    assert dump_store(db) == before


def test_binder_columns_that_hide_the_raw_values_are_refused(tmp_path, db_path):  # noqa: F811
    """Only the corrected number, or a plain 'Binder content' that may be either: refused at
    the header cell; a corrected column that disagrees with measured − factor: at its cell."""
    db = db_path
    mix = _mix(tmp_path)
    plain = _csv(tmp_path / "plain.csv", [["P-1", MIX_ID, "2026-04-01", 5.4]],
                 header=["Sample ID", "Mix ID", "Date", "Binder content (%)"])
    r = _cli(db, "import", mix, plain, expect=1)
    assert f"{plain}:1:D: column 'Binder content (%)' does not say whether it is the measured or the corrected" in r.stderr
    only = _csv(tmp_path / "only.csv", [["P-1", MIX_ID, "2026-04-01", 5.4]],
                header=["Sample ID", "Mix ID", "Date", "Corrected binder content (%)"])
    r = _cli(db, "import", mix, only, expect=1)
    assert f"{only}:1:D: binder content needs the measured value and the oven's calibration factor" in r.stderr
    wrong = _csv(tmp_path / "wrong.csv", [["P-1", MIX_ID, "2026-04-01", 5.71, 0.31, 5.30]],
                 header=["Sample ID", "Mix ID", "Date", "Measured binder content (%)", "Calibration factor (%)",
                         "Corrected AC"])
    r = _cli(db, "import", mix, wrong, expect=1)
    assert f"{wrong}:2:F: corrected binder content 5.3 % is not measured 5.71 − calibration factor 0.31 = 5.40 %" in r.stderr
    assert no_store(db)


def _r9_closed_form(values, low, high):
    """PWL for n = 5 by the closed form of docs/qc.md: I_x(3/2, 3/2) = (2θ − sin(4θ)/2)/π,
    θ = asin(√x), x = 1/2 + Q·√5/8."""
    mean, s = statistics.fmean(values), statistics.stdev(values)

    def one(q):
        th = math.asin(math.sqrt(min(1.0, max(0.0, 0.5 + q * math.sqrt(5) / 8))))
        return 100 * (2 * th - math.sin(4 * th) / 2) / math.pi
    return mean, s, one((mean - low) / s) + one((high - mean) / s) - 100


def test_pwl_of_binder_content_for_a_lot_of_five_sublots(tmp_path, db_path):  # noqa: F811
    """Lot 7: five sublots of two samples, corrected binder content (sublot means) 5.12,
    5.62, 5.28, 5.55, 5.35 %, limits 5.1 to 5.7 %. x̄ = 5.384, s = √(0.16492/4) = 0.203052;
    Q_L = 0.284/0.203052 = 1.39866, Q_U = 0.316/0.203052 = 1.55625; x_L = 0.890937,
    θ_L = 1.234231, PWL_L = 94.0896 %; x_U = 0.934986, θ_U = 1.312971, PWL_U = 97.2413 %;
    PWL = 91.3309 % → pay factor 1.00 (dot-production: 90 ≤ PWL < 95)."""
    pairs = [(5.10, 5.14), (5.60, 5.64), (5.26, 5.30), (5.53, 5.57), (5.33, 5.37)]
    binder = [x for pair in pairs for x in pair]
    lots = [("7", f"7-{i // 2 + 1}") for i in range(10)]
    db = db_path
    _cli(db, "import", _mix(tmp_path), _csv(tmp_path / "lot.csv", _rows(binder, lots)))
    out = _qc(db)
    (lot,) = out["lots"]
    assert lot["n_samples"] == 10 and lot["n_specimens"] == 0
    assert [s["sublot"] for s in lot["sublots"]] == [f"7-{i}" for i in range(1, 6)]
    assert lot["sublots"][0]["samples"] == ["P-01", "P-02"]
    q = next(x for x in lot["quantities"] if x["key"] == "binder_content")
    mean, s, pwl = _r9_closed_form([5.12, 5.62, 5.28, 5.55, 5.35], 5.1, 5.7)
    assert (mean, s, pwl) == (pytest.approx(5.384), pytest.approx(0.203052, abs=1e-6), pytest.approx(91.3309, abs=1e-4))
    assert q["n"] == 5 and q["mean"] == pytest.approx(mean, abs=1e-9) and q["sd"] == pytest.approx(s, abs=1e-9)
    assert q["q_lower"] == pytest.approx(1.39866, abs=1e-5) and q["q_upper"] == pytest.approx(1.55625, abs=1e-5)
    assert q["pwl_lower"] == pytest.approx(94.0896, abs=1e-4) and q["pwl_upper"] == pytest.approx(97.2413, abs=1e-4)
    assert q["pwl"] == pytest.approx(pwl, abs=1e-9) and q["pay_factor"] == 1.00
    text = _cli(db, "qc", MIX_ID, "--by", "lot", "--criteria", "dot-production").stdout
    assert "lot 7: 2026-04-01 to 2026-04-10, 5 sublots, 0 specimens, 10 samples" in text
    line = next(x for x in text.splitlines() if x.strip().startswith("binder_content "))
    assert line.split() == ["binder_content", "5", "5.38", "0.203", "5.10", "5.70", "1.40", "1.56", "91.3", "1.00"]


def test_reimport_is_deduplicated_audited_and_a_changed_sample_supersedes(tmp_path, db_path):  # noqa: F811
    db = db_path
    mix = _mix(tmp_path)
    first = _csv(tmp_path / "samples.csv", _rows()[:4])
    _cli(db, "import", mix, first)
    before = dump_store(db)
    again = _cli(db, "import", first)
    assert "already imported" in again.stdout and dump_store(db) == before
    history = json.loads(_cli(db, "history", MIX_ID, "--json").stdout)
    assert [h["entity_id"] for h in history if h["entity"] == "sample"] == [f"{MIX_ID} / P-0{i}" for i in range(1, 5)]
    rows = _rows()[:4]
    rows[1][6] = 0.35  # P-02's calibration factor
    changed = _csv(tmp_path / "changed.csv", rows)
    r = _cli(db, "import", changed, expect=1)
    assert f"sample '{MIX_ID} / P-02' is already in the store with different values (calibration_factor_pct 0.3 -> 0.35)" \
        in r.stderr
    assert dump_store(db) == before
    _cli(db, "import", changed, "--replace")
    ((snapshot,),) = store_rows(db, "SELECT snapshot FROM superseded WHERE entity = 'sample'")
    (now,) = store_rows(db, "SELECT calibration_factor_pct FROM production_samples WHERE sample = 'P-02'")
    old = json.loads(snapshot)
    assert old["row"]["calibration_factor_pct"] == 0.3 and len(old["sieves"]) == 5 and now == (0.35,)
    # the kept version goes back with its gradation; the replaced one is kept in turn
    _cli(db, "restore", "--superseded", "1")
    (back,) = store_rows(db, "SELECT calibration_factor_pct FROM production_samples WHERE sample = 'P-02'")
    (sieves,) = store_rows(db, "SELECT count(*) FROM production_sieves WHERE sample = 'P-02'")
    (kept,) = store_rows(db, "SELECT count(*) FROM superseded WHERE entity = 'sample'")
    assert back == (0.3,) and sieves == (5,) and kept == (2,)
    assert _qc(db)["samples"][1]["binder_content_pct"] == pytest.approx(BINDER[1], abs=1e-12)


def test_the_template_imports(tmp_path, db_path):  # noqa: F811
    """templates/import/production_samples_template.xlsx (scripts/make_sample_data.py) and
    its CSV twin hold the same three samples of the run template's EXAMPLE-MIX."""
    db = db_path
    r = _cli(db, "import", TEMPLATES / "run_template.xlsx", TEMPLATES / "production_samples_template.xlsx")
    assert "production_samples_template.xlsx: imported (production_samples): 3 sample" in r.stdout
    r = _cli(db, "import", TEMPLATES / "production_samples_template.csv")
    assert "unchanged" in r.stdout
    out = json.loads(_cli(db, "qc", "EXAMPLE-MIX", "--json").stdout)
    assert [s["binder_content_pct"] for s in out["samples"]] == \
        [pytest.approx(5.62 - 0.31), pytest.approx(5.55 - 0.31), pytest.approx(5.70 - 0.31)]


def test_a_store_of_schema_8_keeps_its_superseded_rows(tmp_path):
    """Schema 9 rebuilds superseded to admit production samples: its rows and append-only
    triggers survive, and the store matches a new one."""
    path = tmp_path / "old.db"
    conn = connect(path, migrate=False)
    migrate_schema(conn, path, upto=8)
    conn.execute("INSERT INTO imports (file_name, sha256, kind, imported_at, tool_version, os_user, command, row_counts) "
                 "VALUES ('a.csv', ?, 'sgc_log', '2026-01-01T00:00:00+00:00', '0', 'lab', 'labtool import', '{}')",
                 ("a" * 64,))
    conn.execute("INSERT INTO superseded (entity, entity_id, replaced_by, snapshot) VALUES ('specimen', 'X-1', 1, '{}')")
    migrate_schema(conn, path)
    assert [tuple(r) for r in conn.execute("SELECT id, entity, entity_id, replaced_by FROM superseded")] == \
        [(1, "specimen", "X-1", 1)]
    with pytest.raises(sqlite3.DatabaseError, match="append-only"):
        conn.execute("DELETE FROM superseded")
    conn.execute("BEGIN")
    conn.execute("INSERT INTO superseded (entity, entity_id, replaced_by, snapshot) VALUES ('sample', 'M / S-1', 1, '{}')")
    conn.execute("ROLLBACK")
    assert schema_differences(conn, latest_schema_version()) == []
    conn.close()


@SQLITE_ONLY  # the sheet and workbook chart what the qc tests above read on both engines
def test_the_sheet_and_export_chart_the_samples(tmp_path, db_path):  # noqa: F811
    from openpyxl import load_workbook

    from labtool.report.render import render_html
    from labtool.report.sheet import mix_sheet

    logs = write_production_logs(tmp_path, 13, seed=5, per_day=2)
    db = db_path
    _cli(db, "import", tmp_path / "mix.csv", tmp_path / "rice.csv", *logs, _csv(tmp_path / "s.csv", _rows()))
    conn = connect(db)
    sheet = mix_sheet(conn, MIX_ID, criteria="dot-production", date="2026-12-01")
    conn.close()
    html = render_html(sheet)
    assert "Control charts: 13 specimens and 10 production samples" in html
    assert 'alt="control chart Binder content (T 308)"' in html and 'alt="control chart Passing 4.75 mm"' in html
    assert "AASHTO T 308: measured − factor" in html
    assert "Binder content (T 308) beyond tolerance:</span> P-06 (2026-04-06)" in html
    out = tmp_path / "qc.xlsx"
    _cli(db, "export", MIX_ID, "-o", out, "--criteria", "dot-production")
    wb = load_workbook(out, read_only=True)
    rows = list(wb["Production samples"].iter_rows(values_only=True))
    assert rows[0][:7] == ("sample", "date", "lot", "sublot", "binder measured %", "calibration factor %",
                           "binder corrected %")
    assert rows[6][0] == "P-06" and rows[6][4:7] == (pytest.approx(6.02), 0.3, pytest.approx(5.72))
    charted = [r for r in wb["Control charts"].iter_rows(min_row=2, values_only=True) if r[0] == "binder_content"]
    assert [r[1] for r in charted if "beyond tolerance" in (r[11] or "")] == ["P-06"]


def _bench_sheet(folder, logs, lots) -> tuple:
    """The logs' Gmb moved to a gravities bench sheet with Lot and Sublot columns."""
    import re

    rows = ["Test,Mix,Specimen,Method,Value,Lot,Sublot"]
    for log, (lot, sublot) in zip(logs, lots):
        text = log.read_text(encoding="utf-8")
        gmb = re.search(r"\nGmb,([0-9.]+)\n", text).group(1)
        log.write_text(text.replace(f"\nGmb,{gmb}\n", "\n"), encoding="utf-8")
        rows.append(f"Gmb,{MIX_ID},{log.stem},value,{gmb},{lot},{sublot}")
    return _csv_text(folder / "bench.csv", rows)


def _csv_text(path, lines):
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_a_bench_sheet_names_the_lot_and_sublot_as_a_log_does(tmp_path, db_path):  # noqa: F811
    """Six specimens whose logs name no lot; the bench sheet puts them in lot 4, sublots
    4-1..4-3 (two each): the lot analysis groups them so, and the Va of a sublot is the mean
    of its two specimens."""
    logs = write_production_logs(tmp_path, 6, seed=2, per_day=2)
    lots = [("4", f"4-{i // 2 + 1}") for i in range(6)]
    bench = _bench_sheet(tmp_path, logs, lots)
    db = db_path
    _cli(db, "import", tmp_path / "mix.csv", tmp_path / "rice.csv", *logs, bench)
    out = _qc(db)
    (lot,) = out["lots"]
    assert lot["lot"] == "4" and lot["n_specimens"] == 6
    assert [(s["sublot"], s["specimens"]) for s in lot["sublots"]] == \
        [(f"4-{k}", [logs[2 * k - 2].stem, logs[2 * k - 1].stem]) for k in (1, 2, 3)]
    va = {p["specimen"]: p["value"] for p in next(q for q in out["quantities"] if q["key"] == "va")["points"]}
    va_lot = next(q for q in lot["quantities"] if q["key"] == "va")
    means = [(va[logs[2 * k].stem] + va[logs[2 * k + 1].stem]) / 2 for k in range(3)]
    assert va_lot["n"] == 3 and va_lot["mean"] == pytest.approx(statistics.fmean(means), abs=1e-12)
    assert va_lot["sd"] == pytest.approx(statistics.stdev(means), abs=1e-12)
    # the same bench sheet again: nothing new; its hash of a Gmb without lot columns is unchanged
    assert "already imported" in _cli(db, "import", bench).stdout


def test_a_bench_sheet_lot_that_contradicts_the_log_is_refused(tmp_path, db_path):  # noqa: F811
    logs = write_production_logs(tmp_path, 2, seed=2, per_day=2)
    text = logs[1].read_text(encoding="utf-8")
    logs[1].write_text(text.replace("\nDate,", "\nLot,5\nDate,", 1), encoding="utf-8")
    bench = _bench_sheet(tmp_path, logs, [("5", "5-1"), ("6", "6-1")])
    db = db_path
    r = _cli(db, "import", tmp_path / "mix.csv", tmp_path / "rice.csv", *logs, bench, expect=1)
    assert f"{bench}:3: Gmb row of specimen '{logs[1].stem}' says lot '6', but its log says lot '5'" in r.stderr
    assert no_store(db)


def test_a_plant_sheet_with_us_sieve_names_and_short_labels_imports(tmp_path, db_path):  # noqa: F811
    """'Ignition AC (%)', 'CF', 'Corrected AC', 'Sampled on', 'Lot no.', US sieve names
    ('3/8 in', '% Passing No. 4', '#8', 'No. 200'): the same values as the mm layout."""
    header = ["Sample", "Mix", "Sampled on", "Lot no.", "Sub-lot", "Ignition AC (%)", "CF", "Corrected AC",
              "3/8 in", "% Passing No. 4", "#8", "No. 200"]
    db = db_path
    sheet = _csv(tmp_path / "plant.csv", [["P-1", MIX_ID, "2026-04-01", "2", "2-1", 5.71, 0.31, 5.40, 95.0, 61.2,
                                           39.9, 4.5]], header=header)
    _cli(db, "import", _mix(tmp_path), sheet)
    assert store_rows(db, "SELECT lot, sublot, binder_measured_pct, calibration_factor_pct FROM production_samples"
                      ) == [("2", "2-1", 5.71, 0.31)]
    assert store_rows(db, "SELECT sieve_mm, pct_passing FROM production_sieves ORDER BY sieve_mm DESC") == \
        [(9.5, 95.0), (4.75, 61.2), (2.36, 39.9), (0.075, 4.5)]
