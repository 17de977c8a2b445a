"""A corpus of malformed files, one fault each: every one is refused with exit 1, a message
that names the file and the row/column, and a store left exactly as it was. The whole corpus runs on an SQLite file; the faults found only
against the store's rows, and the tests of several files, also on a PostgreSQL database
(tests/engines.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from openpyxl import Workbook

from engines import SQLITE_ONLY, db_path, dump_store, pg_db, pg_server, seeded  # noqa: F401

GOOD_LOG = [
    "Specimen ID,BAD-1",         # 1
    "Mix ID,EXAMPLE-MIX",        # 2
    "Mass (g),4800",             # 3
    "Diameter (mm),150",         # 4
    "Pressure (kPa),600",        # 5
    "Angle (deg),1.16",          # 6
    "",                          # 7
    "Gyration,Height (mm)",      # 8
    "0,130.0",                   # 9
    "1,125.0",                   # 10
    "2,122.0",                   # 11
    "3,120.5",                   # 12
]


def log_with(line_no: int, text: str | None) -> str:
    """The good log with line ``line_no`` (1-based) replaced, or removed when text is None."""
    lines = list(GOOD_LOG)
    if text is None:
        del lines[line_no - 1]
    else:
        lines[line_no - 1] = text
    return "\n".join(lines) + "\n"


def xlsx_bytes(tmp: Path, sheets: dict[str, list[list]], formula_cell: tuple[str, str, str] | None = None) -> bytes:
    wb = Workbook()
    wb.remove(wb.active)
    for name, rows in sheets.items():
        ws = wb.create_sheet(name)
        for r in rows:
            ws.append(r)
    if formula_cell:
        sheet, ref, formula = formula_cell
        wb[sheet][ref] = formula  # openpyxl stores the formula with no cached value
    path = tmp / "_tmp.xlsx"
    wb.save(path)
    return path.read_bytes()


def log_rows(spec_id: str = "BAD-1") -> list[list]:
    rows = [[c if not c.replace(".", "").isdigit() else float(c) for c in line.split(",")] if line else [] for line in GOOD_LOG]
    rows[0][1] = spec_id
    return rows


MIX_CSV = "Mix ID,M-2\nPb (%),5.0\n\nSieve (mm),% passing\n12.5,100\n9.5,90\n4.75,{p475}\n2.36,40\n0.075,5\n"
GRAV_CSV = "Test,Mix,Specimen,Method,Value,A dry mass (g),B SSD mass (g),C mass in water (g)\n{row}\n"

# (case id, file name, content (str, bytes, or a callable of tmp_path), expected text, expected location suffix)
CASES = [
    ("gyration-decreasing", "log.csv", log_with(11, "0,121.0"), "expected gyration numbers strictly increasing", ":11:A:"),
    ("gyration-duplicate", "log.csv", log_with(12, "2,122.0"), "appears twice", ":12:A:"),
    ("gyration-fraction", "log.csv", log_with(11, "2.5,122.0"), "not a whole number", ":11:A:"),
    ("gyration-huge", "log.csv", log_with(12, "20000,120.5"), "not a whole number in 0–10000", ":12:A:"),
    ("gyration-text", "log.csv", log_with(10, "one,125.0"), "is not a number", ":10:A:"),
    ("height-rises", "log.csv", log_with(11, "2,125.5"), "height rises from 125 to 125.5 mm", ":11:B:"),
    ("height-negative", "log.csv", log_with(11, "2,-5"), "outside 30–200 mm", ":11:B:"),
    ("height-text", "log.csv", log_with(11, "2,abc"), "'abc' is not a number", ":11:B:"),
    ("height-empty", "log.csv", log_with(11, "2,"), "height is empty", ":11:B:"),
    ("no-specimen-id", "log.csv", log_with(1, None), "missing Specimen ID", ":7:"),
    ("no-mass", "log.csv", log_with(3, None), "missing Mass (g)", ":7:"),
    ("mass-text", "log.csv", log_with(3, "Mass (g),heavy"), "'heavy' is not a number", ":3:B:"),
    ("diameter-odd", "log.csv", log_with(4, "Diameter (mm),120"), "not a mould size", ":4:B:"),
    ("pressure-unit", "log.csv", log_with(5, "Pressure (kPa),60"), "pressure 60 kPa is implausible", ":5:B:"),
    ("angle-odd", "log.csv", log_with(6, "Angle (deg),12"), "angle 12° is implausible", ":6:B:"),
    ("gmb-above-gmm", "log.csv", log_with(7, "Gmb,2.60\nGmm,2.50"), "not below Gmm", ":7:B:"),
    ("gmb-range", "log.csv", log_with(7, "Gmb,5.0"), "outside 1.5–3.5", ":7:B:"),
    ("unknown-mix", "log.csv", log_with(2, "Mix ID,NOPE"), "mix 'NOPE' is not in the store", "log.csv:"),
    ("no-rows", "log.csv", "\n".join(GOOD_LOG[:8]) + "\n", "no gyration rows", ":8:"),
    ("no-header", "log.csv", "Specimen ID,X\nfoo,bar\n1,2\n", "content not recognised", "log.csv:"),
    ("empty", "log.csv", "", "file is empty", "log.csv:"),
    ("blank-lines", "log.csv", "\n\n  \n", "only blank lines", "log.csv:"),
    ("binary-as-csv", "log.csv", bytes(range(256)) * 4, "binary", "log.csv:"),
    ("text-as-xlsx", "log.xlsx", "\n".join(GOOD_LOG), "is not a .xlsx workbook", "log.xlsx:"),
    ("uncached-formula", "log.xlsx", lambda tmp: xlsx_bytes(tmp, {"S1": log_rows()}, ("S1", "B12", "=B11-1.5")),
     "formula has no saved value", "log.xlsx:S1:12:B:"),
    ("same-specimen-twice", "run.xlsx", lambda tmp: xlsx_bytes(tmp, {"A": log_rows(), "B": log_rows()}),
     "specimen 'BAD-1' appears twice", "run.xlsx:B:"),
    ("passing-increases", "mix.csv", MIX_CSV.format(p475=95), "expected % passing not to increase", ":7:B:"),
    ("passing-over-100", "mix.csv", MIX_CSV.format(p475=170), "outside 0–100", ":7:B:"),
    ("ssd-inconsistent", "grav.csv", GRAV_CSV.format(row="Gmb,EXAMPLE-MIX,EXAMPLE-1,ssd,,4800,4790,2800"), "inconsistent", ":2:G:"),
    ("unknown-test", "grav.csv", GRAV_CSV.format(row="Density,EXAMPLE-MIX,EXAMPLE-1,,2.3,,,"), "is not Gmm or Gmb", ":2:A:"),
    ("gmb-unknown-specimen", "grav.csv", GRAV_CSV.format(row="Gmb,EXAMPLE-MIX,GHOST,value,2.3,,,"), "specimen 'GHOST'", ":2:"),
]


# refused only against the store's rows (an unknown mix or specimen, Gmb against the stored Gmm,
# a specimen twice) or at parsing with a location in a sheet: these run on both engines
ON_BOTH = {"unknown-mix", "gmb-unknown-specimen", "gmb-above-gmm", "same-specimen-twice", "ssd-inconsistent"}


@pytest.fixture
def before(seeded):  # noqa: F811
    return dump_store(seeded)


@SQLITE_ONLY
@pytest.mark.parametrize("case_id,name,content,expected,location", CASES, ids=[c[0] for c in CASES])
def test_malformed_file_is_refused_cleanly(run, db_path, before, tmp_path, case_id, name, content, expected, location):  # noqa: F811
    _refused_cleanly(run, db_path, before, tmp_path, content, name, expected, location)


@pytest.mark.parametrize("case_id,name,content,expected,location", [c for c in CASES if c[0] in ON_BOTH],
                         ids=[c[0] for c in CASES if c[0] in ON_BOTH])
def test_malformed_file_is_refused_cleanly_on_either_engine(run, db_path, before, tmp_path, case_id, name, content,  # noqa: F811
                                                            expected, location):
    _refused_cleanly(run, db_path, before, tmp_path, content, name, expected, location)


def _refused_cleanly(run, db_path, before, tmp_path, content, name, expected, location):  # noqa: F811
    if callable(content):
        content = content(tmp_path)
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    result = run("import", path, expect=1)
    lines = result.stderr.strip().splitlines()
    match = [ln for ln in lines if expected in ln]
    assert match, f"expected '{expected}' in:\n{result.stderr}"
    assert str(path) in match[0] and location in match[0], match[0]
    assert "Traceback" not in result.stderr
    assert dump_store(db_path) == before


def test_corpus_is_large_enough():
    assert len(CASES) >= 20 and ON_BOTH <= {c[0] for c in CASES}


@SQLITE_ONLY  # refused while the file is read
def test_all_problems_of_a_file_reported_at_once(run, db_path, before, tmp_path):  # noqa: F811
    bad = log_with(4, "Diameter (mm),120").replace("2,122.0", "2,abc").replace("3,120.5", "3,500")
    path = tmp_path / "many.csv"
    path.write_text(bad)
    err = run("import", path, expect=1).stderr
    assert "not a mould size" in err and "'abc' is not a number" in err and "500 mm is outside" in err
    assert dump_store(db_path) == before


def test_one_bad_file_blocks_the_whole_command(run, db_path, before, tmp_path):  # noqa: F811
    good = tmp_path / "good.csv"
    good.write_text(log_with(1, "Specimen ID,GOOD-1"))
    bad = tmp_path / "bad.csv"
    bad.write_text(log_with(11, "2,125.5"))
    run("import", good, bad, expect=1)
    assert dump_store(db_path) == before
