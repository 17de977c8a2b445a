"""Height logs as compactors and lab benches save them (files in tests/import_layouts/, one per
layout): every specimen imports and its %Gmm per gyration equals the hand formula
100·Gmb·h_final/(Gmm·h_N) within 0.01 %Gmm.

The heights below are the ones written in the files; Gmm 2.486 is the mix design's (the only
Rice result of mix LAY in these tests), Gmb the value each log gives. The tests run on an SQLite
file; those marked ON_BOTH_ENGINES (the JSON columns, a footer's metadata, two tables in one
file, a refused file) also on a PostgreSQL database (tests/engines.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from openpyxl import Workbook

from engines import ON_BOTH_ENGINES, no_store, pg_db, pg_server  # noqa: F401
from engines import db_path_sqlite_first as db_path  # noqa: F401
from labtool.importers.mix_design import sieve_size_mm
from labtool.store.queries import load_curve, load_mix

LAYOUTS = Path(__file__).resolve().parent / "import_layouts"
MIX = LAYOUTS / "mix_lay.csv"
GMM = 2.486
H1 = [130.0, 125.2, 122.4, 120.5, 119.1, 118.0, 117.1, 116.4, 115.8, 115.3, 114.9]  # N = 0..10, Gmb 2.370, 4858.3 g
H2 = [131.5, 126.1, 123.0, 121.0, 119.6, 118.4, 117.5, 116.7, 116.1, 115.6, 115.2, 114.8, 114.5]  # N = 0..12, Gmb 2.375


def assert_hand_formula(store, specimen_id: str, heights: list[float], gmb: float, mass_g: float = 4858.3) -> None:
    c = load_curve(store, specimen_id)
    assert list(c.gyration) == list(range(len(heights)))
    assert c.gmb == pytest.approx(gmb, abs=1e-9) and c.gmm == pytest.approx(GMM, abs=1e-9)
    assert c.mass_g == pytest.approx(mass_g) and c.diameter_mm == 150
    by_hand = [100 * gmb * heights[-1] / (GMM * h) for h in heights]
    assert np.max(np.abs(c.pct_gmm - np.array(by_hand))) < 0.01
    assert by_hand[0] == pytest.approx(100 * gmb * heights[-1] / (GMM * heights[0]))


def import_layout(run, *names: str, expect: int = 0):
    return run("import", MIX, *(LAYOUTS / n for n in names), "--json", expect=expect)


@pytest.mark.parametrize("name,specimen", [
    ("spelling_n_ht.csv", "LAY-SP1"),                   # N, Ht (mm)
    ("spelling_cycle_hgt.tsv", "LAY-SP2"),              # Cycle, Hgt (tab separated)
    ("spelling_rev_specimen_height.csv", "LAY-SP3"),    # Rev, Specimen height (mm)
    ("leading_time_column.csv", "LAY-L1"),              # Time (s) before the gyration column
    ("leading_index_and_clock.csv", "LAY-L2"),          # Index and a clock time before Cycle
    ("units_row.csv", "LAY-U1"),                        # Gyration,Height then ,mm
    ("units_row_inches.csv", "LAY-U2"),                 # Gyration,Height then -,in (heights in inches)
])
def test_one_specimen_layouts(run, store, name, specimen):
    import_layout(run, name)
    assert_hand_formula(store, specimen, H1, 2.370)


@ON_BOTH_ENGINES
def test_units_row_names_the_extra_columns_unit(run, store):
    import_layout(run, "units_row.csv")
    row = store.execute("SELECT extra_columns FROM specimens WHERE id = 'LAY-U1'").fetchone()
    assert json.loads(row[0]) == ["Ram pressure (kPa)"]
    extra = store.execute("SELECT extra FROM gyrations WHERE specimen_id = 'LAY-U1' AND n = 3").fetchone()[0]
    assert json.loads(extra) == {"Ram pressure (kPa)": "600"}


def test_leading_columns_kept_with_each_row(run, store):
    import_layout(run, "leading_index_and_clock.csv")
    extra = store.execute("SELECT extra FROM gyrations WHERE specimen_id = 'LAY-L2' AND n = 4").fetchone()[0]
    assert json.loads(extra) == {"Index": "5", "Clock": "10:00:08"}


@ON_BOTH_ENGINES
def test_footer_kept_as_metadata_and_fills_gmb(run, store):
    out = import_layout(run, "footer_summary.csv")
    assert_hand_formula(store, "LAY-F1", H1, 2.370)  # the Gmb is only in the footer
    meta = json.loads(store.execute("SELECT metadata FROM specimens WHERE id = 'LAY-F1'").fetchone()[0])
    assert meta == {"Final height (mm)": "114.9"}
    assert store.execute("SELECT operator FROM specimens WHERE id = 'LAY-F1'").fetchone()[0] == "JS"  # a field of its own
    warnings = [w for f in json.loads(out.stdout)["files"] for w in f["warnings"]]
    assert len(warnings) == 1 and "footer_summary.csv:22: row after the gyration table is not a label/value pair ('End of report')" in warnings[0]


def test_footer_that_contradicts_the_block_above_is_warned_and_kept(run, store, tmp_path):
    path = tmp_path / "contradicts.csv"
    path.write_text((LAYOUTS / "footer_summary.csv").read_text().replace("Diameter (mm),150", "Diameter (mm),150\nGmb,2.371"))
    out = json.loads(run("import", MIX, path, "--json").stdout)
    warnings = [w for f in out["files"] for w in f["warnings"]]
    assert (f"{path}:22:B: 'Gmb' after the table is 2.370 but row 5 says 2.371; row 5 is used, the other kept as metadata"
            in warnings)
    assert_hand_formula(store, "LAY-F1", H1, 2.371)
    meta = json.loads(store.execute("SELECT metadata FROM specimens WHERE id = 'LAY-F1'").fetchone()[0])
    assert meta["Gmb (row 22)"] == "2.370"


@ON_BOTH_ENGINES
def test_stacked_specimens(run, store):
    import_layout(run, "stacked_specimens.csv")
    assert_hand_formula(store, "LAY-S1", H1, 2.370)
    assert_hand_formula(store, "LAY-S2", H2, 2.375, mass_g=4861.0)
    # the footer of the first table, not the start of the second block
    operators = dict(store.execute("SELECT id, operator FROM specimens WHERE id IN ('LAY-S1', 'LAY-S2')").fetchall())
    assert operators == {"LAY-S1": "JS", "LAY-S2": None}


@pytest.mark.parametrize("name,first,second", [
    ("side_by_side_columns.csv", "LAY-C1", "LAY-C2"),        # one metadata value column and one height column each
    ("side_by_side_named_columns.csv", "LAY-N1", "LAY-N2"),  # height columns headed by the ids (in the other order)
    ("side_by_side_tables.csv", "LAY-T1", "LAY-T2"),         # two tables next to each other
    ("side_by_side_ids_in_height_headers.csv", "LAY-H1", "LAY-H2"),  # 'Height (in) - LAY-H2', 'LAY-H1 height (in)'
    ("side_by_side_footer_under_heights.csv", "LAY-E1", "LAY-E2"),   # ids in B, C; heights and footer in C, D
])
def test_side_by_side_specimens(run, store, name, first, second):
    import_layout(run, name)
    assert_hand_formula(store, first, H1, 2.370)
    assert_hand_formula(store, second, H2, 2.375, mass_g=4861.0)


def test_side_by_side_in_a_workbook(run, store, tmp_path):
    wb = Workbook()
    ws = wb.active
    ws.append(["Specimen ID", "LAY-W1", "LAY-W2"])
    ws.append(["Mix ID", "LAY", "LAY"])
    ws.append(["Mass (g)", 4858.3, 4861.0])
    ws.append(["Diameter (mm)", 150, 150])
    ws.append(["Gmb", 2.370, 2.375])
    ws.append(["Gyration", "Height (mm)", "Height (mm)"])
    for n, h in enumerate(H2):
        ws.append([n, H1[n] if n < len(H1) else None, h])
    wb.save(tmp_path / "two.xlsx")
    run("import", MIX, tmp_path / "two.xlsx")
    assert_hand_formula(store, "LAY-W1", H1, 2.370)
    assert_hand_formula(store, "LAY-W2", H2, 2.375, mass_g=4861.0)


@ON_BOTH_ENGINES
def test_side_by_side_with_fewer_ids_than_height_columns_is_refused_not_dropped(run, db_path, tmp_path):  # noqa: F811
    """One id for three height columns used to import the first specimen and drop the others."""
    text = (LAYOUTS / "side_by_side_columns.csv").read_text()
    text = text.replace("Specimen ID,LAY-C1,LAY-C2", "Specimen ID,LAY-C1").replace("Height (mm),Height (mm)", "Height (mm),Height (mm),Height (mm)")
    path = tmp_path / "three.csv"
    path.write_text(text)
    err = run("import", MIX, path, expect=1).stderr
    assert ("three.csv:1: the table has 3 height columns (B, C, D) but the Specimen ID row names 1 specimen; "
            "expected one Specimen ID per height column") in err
    assert no_store(db_path)


def test_side_by_side_missing_mass_names_the_specimen(run, tmp_path):
    text = (LAYOUTS / "side_by_side_columns.csv").read_text().replace("Mass (g),4858.3,4861.0", "Mass (g),,4861.0")
    path = tmp_path / "nomass.csv"
    path.write_text(text)
    err = run("import", MIX, path, expect=1).stderr
    assert "nomass.csv:7: specimen LAY-C1: missing Mass (g) (column B); expected a 'Mass (g)' row above the gyration table" in err
    assert "LAY-C2" not in err


def test_gravities_with_mass_words(run, store):
    import_layout(run, "log_without_gmb.csv", "gravities_mass_words.csv")
    gmb = 4857.2 / (4865.4 - 2815.6)
    assert_hand_formula(store, "LAY-G1", H1, gmb)
    row = store.execute("SELECT method, mass_ssd_g FROM gmb_results WHERE specimen_id = 'LAY-G1'").fetchone()
    assert tuple(row) == ("ssd", 4865.4)


def test_gravities_without_a_recognised_ssd_column_say_which_mass_is_missing(run, tmp_path):
    grav = tmp_path / "grav.csv"
    grav.write_text("Test,Mix,Specimen,Mass in air (g),Saturated (g),Mass in water (g)\nGmb,LAY,LAY-G1,4857.2,4865.4,2815.6\n")
    err = run("import", MIX, LAYOUTS / "log_without_gmb.csv", grav, expect=1).stderr
    assert ("grav.csv:2:D: Gmb row has mass A, C but not B (B: no column named 'B SSD mass (g)' or 'Mass SSD (g)'); "
            "expected a Value or the masses A (dry), B (SSD) and C (in water)") in err


def test_sieve_spellings(run, store):
    run("import", MIX)
    m = load_mix(store, "LAY")
    assert m.gradation.sieve_mm == (19.0, 12.5, 9.5, 4.75, 2.36, 1.18, 0.6, 0.3, 0.15, 0.075)
    assert [sieve_size_mm(s) for s in ("#4", "No.4", "No 4", "# 8", "#200", '3/8"')] == [4.75, 4.75, 4.75, 2.36, 0.075, 9.5]


def test_unrecognised_header_lists_what_it_saw_and_accepts(run, tmp_path):
    path = tmp_path / "odd.csv"
    path.write_text("Specimen ID,X\nMix ID,LAY\n\nStep,Reading\n0,130.0\n1,125.0\n")
    err = run("import", path, expect=1).stderr
    assert ("odd.csv:4: content not recognised: the table header has columns 'Step', 'Reading'; expected an SGC log "
            "(a gyration column ('Gyration', 'Gyration No.', 'N', 'Cycle', 'Rev') and a height column") in err
    assert "'Ht (mm)'" in err and "a gravities table" in err and "a mix design" in err


def test_leading_time_column_with_a_footer_value_under_the_gyration_column(run, store):
    """'Final height (mm),114.9' puts 114.9 in the gyration column: a footer, not gyration 114.9."""
    import_layout(run, "leading_time_column.csv")
    meta = json.loads(store.execute("SELECT metadata FROM specimens WHERE id = 'LAY-L1'").fetchone()[0])
    assert meta == {"Final height (mm)": "114.9"}
    extra = store.execute("SELECT extra FROM gyrations WHERE specimen_id = 'LAY-L1' AND n = 10").fetchone()[0]
    assert json.loads(extra) == {"Time (s)": "18.70"}


def test_side_by_side_pct_gmm_curves(run, store):
    import_layout(run, "side_by_side_pct_gmm.csv")
    assert list(load_curve(store, "LAY-P1").pct_gmm) == [78.2, 81.5, 83.4, 84.7, 85.6]
    assert list(load_curve(store, "LAY-P2").pct_gmm) == [77.9, 81.0, 83.1, 84.5, 85.5, 86.3]


def test_bench_gravities_without_a_test_column(run, store):
    """A Specimen column with A, B, C masses is SSD Gmb; a Mix column with A and C is a bowl Rice."""
    import_layout(run, "log_without_gmb.csv", "gravities_bench_no_test_column.csv", "rice_bench_no_test_column.csv")
    gmm = (2.486 + 2074.8 / (2074.8 - 1241.4) + 2113.4 / (2113.4 - 1262.2)) / 3  # with the mix design's 2.486
    gmb = 4857.2 / (4865.4 - 2815.6)
    c = load_curve(store, "LAY-G1")
    assert c.gmm == pytest.approx(gmm, abs=1e-9) and c.gmb == pytest.approx(gmb, abs=1e-9)
    by_hand = [100 * gmb * H1[-1] / (gmm * h) for h in H1]
    assert np.max(np.abs(c.pct_gmm - np.array(by_hand))) < 0.01


def test_units_row_that_contradicts_the_header_is_refused(run, tmp_path):
    path = tmp_path / "units.csv"
    path.write_text((LAYOUTS / "units_row.csv").read_text().replace("Gyration,Height,", "Gyration,Height (mm),").replace(",mm,kPa", ",in,kPa"))
    err = run("import", MIX, path, expect=1).stderr
    assert "units.csv:8:B: the header and the units row give the height different units (mm and in); expected one" in err
    path.write_text((LAYOUTS / "units_row.csv").read_text().replace(",mm,kPa", ",g,kPa"))
    err = run("import", MIX, path, expect=1).stderr
    assert "units.csv:8:B: height unit 'g' is not a length; expected mm or in" in err


def test_workbook_with_no_known_sheet_names_its_columns(run, tmp_path):
    wb = Workbook()
    ws = wb.active
    ws.title = "Run"
    for row in [["Specimen ID", "X"], ["Step", "Reading"], [0, 130.0], [1, 125.0]]:
        ws.append(row)
    wb.save(tmp_path / "odd.xlsx")
    err = run("import", tmp_path / "odd.xlsx", expect=1).stderr
    assert "odd.xlsx:Run:2: content not recognised: the table header has columns 'Step', 'Reading'; expected an SGC log" in err


def test_printout_with_page_headers(run, store):
    """A printer dump that repeats the title and the header on its second page: one table."""
    out = import_layout(run, "printout_page_headers.txt")
    assert_hand_formula(store, "LAY-PG1", H1, 2.370)
    warnings = [w.split(": ", 1)[1] for f in json.loads(out.stdout)["files"] for w in f["warnings"]]
    assert warnings == ["row inside the gyration table holds no reading ('Page, 1, of, 2'); not read",
                        "row inside the gyration table holds no reading ('SGC, COMPACTION, REPORT'); not read",
                        "row after the gyration table is not a label/value pair ('Page, 2, of, 2'); not read"]
    row = store.execute("SELECT metadata, operator FROM specimens WHERE id = 'LAY-PG1'").fetchone()
    assert (json.loads(row[0]), row[1]) == ({}, "JS")  # the operator is a field of its own


def test_stacked_without_blank_lines(run, store):
    """The second block's Date row, above its Specimen ID row, is its own; 'Operator' is the first's footer."""
    import_layout(run, "stacked_no_blank_lines.csv")
    assert_hand_formula(store, "LAY-S3", H1, 2.370)
    assert_hand_formula(store, "LAY-S4", H2, 2.375, mass_g=4861.0)
    rows = {r[0]: (r[1], json.loads(r[2]), r[3]) for r in store.execute("SELECT id, compacted_on, metadata, operator FROM specimens")}
    assert rows == {"LAY-S3": ("2026-03-02", {}, "JS"), "LAY-S4": ("2026-03-03", {}, None)}  # 'Operator' a field now


def test_side_by_side_footer_values_go_with_the_height_column_above_them(run, store):
    """The ids stand in B and C, the heights in C and D (a time column first): a footer's
    values under the height columns belong to the specimen of that column."""
    import_layout(run, "side_by_side_footer_under_heights.csv")
    meta = {r[0]: (json.loads(r[1]), r[2]) for r in store.execute("SELECT id, metadata, operator FROM specimens")}
    assert meta == {"LAY-E1": ({"Final height (mm)": "114.9"}, "JS"),  # the operator is a field of its own
                    "LAY-E2": ({"Final height (mm)": "114.5"}, "JS")}


def test_side_by_side_named_columns_with_an_id_without_a_column_is_refused(run, db_path, tmp_path):  # noqa: F811
    path = tmp_path / "named.csv"
    path.write_text((LAYOUTS / "side_by_side_named_columns.csv").read_text()
                    .replace("Specimen ID,LAY-N1,LAY-N2", "Specimen ID,LAY-N1,LAY-N2,LAY-N3"))
    err = run("import", MIX, path, expect=1).stderr
    assert "named.csv:1: Specimen ID LAY-N3 has no height column headed with its id; expected one column per specimen" in err
    assert not db_path.exists()
