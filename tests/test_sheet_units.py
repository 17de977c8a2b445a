"""`--units us` converts what the sheet shows, not only the sieve names: heights in inches,
compaction temperatures in °F, pressures in psi (masses stay in grams). The converted
values are computed here by hand from the log this test writes."""

from __future__ import annotations

import math

from pypdf import PdfReader

from conftest import PAPER_RUN

DATE = "2024-05-01"
TEMP_C = 143.0
PRESSURE_KPA = 600.0
MASS_G = 4858.3


def _height(n: int) -> float:
    return round(137.2 - 9.5 * math.log10(1 + n), 1)


def _log(path, ident: str) -> None:
    rows = [f"Specimen ID,{ident}", "Mix ID,3N50", f"Mass (g),{MASS_G}", "Diameter (mm),150",
            f"Pressure (kPa),{PRESSURE_KPA:g}", "Angle (deg),1.16", "Gyration target,100", "Date,2024-04-30",
            f"Compaction temperature (°C),{TEMP_C:g}", "Gmb,2.370", "", "Gyration,Height (mm)"]
    rows += [f"{n},{_height(n):.1f}" for n in range(101)]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")


def _text(path) -> str:
    return " ".join(" ".join((p.extract_text() or "") for p in PdfReader(path).pages).split())


def test_us_units_convert_heights_temperatures_and_pressures(run, tmp_path, db_path):
    run("import", PAPER_RUN)
    log = tmp_path / "US-1.csv"
    _log(log, "US-1")
    run("import", log)
    import sqlite3
    ndes = sqlite3.connect(db_path).execute("SELECT ndes FROM mixes WHERE id = '3N50'").fetchone()[0]
    height_mm = _height(ndes)
    for units in ("si", "us"):
        run("report", "--specimen", "US-1", "-o", tmp_path / f"{units}.pdf", "--units", units, "--date", DATE)
    si, us = _text(tmp_path / "si.pdf"), _text(tmp_path / "us.pdf")
    # by hand: 143 °C = 143 × 9/5 + 32 = 289.4 °F; 600 kPa / 6.894757 = 87.02 psi; mm / 25.4
    assert "height at Ndes in" in us and "temperature °F" in us and "pressure psi" in us
    assert "289" in us.split("temperature °F", 1)[1] and "87.0" in us.split("pressure psi", 1)[1]
    assert f"{height_mm / 25.4:.3f}" in us
    assert f"{height_mm:.1f}" in si and "height at Ndes mm" in si and "temperature °C" in si and "143" in si
    assert "°C" not in us.split("Compaction record", 1)[1].split("As recorded", 1)[0]
    # masses stay in grams in both; sieves and the NMAS get their US names
    assert f"{MASS_G:.1f}" in us and "mass g" in us
    assert "3/8 in" in us and "No. 200" in us and "9.5 mm" in si
