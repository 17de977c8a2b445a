"""Mix-design sheets: the numbers in the PDF are the ones volumetrics computes, the page is
not blank, the same input gives the same document, and user text is escaped and never
chooses where a file goes."""

from __future__ import annotations

import io
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from pypdf import PdfReader

import labtool
from labtool.cli import cli
from labtool.report.cli import export_cmd, report_cmd
from labtool.report.render import FONT_FAMILY, path_inside, render_html, render_pdf, safe_name
from labtool.report.sheet import mix_sheet, specimen_sheet
from labtool.store.db import connect
from labtool.store.imports import import_files
from labtool.store.queries import load_curves, load_mix
from labtool.volumetrics import mix_volumetrics

from conftest import FHWA, SAMPLE

DATE = "2024-05-01"
for command in (report_cmd, export_cmd):
    if command.name not in cli.commands:
        cli.add_command(command)

ODD_IDS = ("<script>alert(1)</script>", "../../x", "=1+1")

MIX_DESIGN_CSV = """Mix ID,<script>alert(1)</script>,../../x,=1+1
NMAS (mm),9.5,19,
Pb (%),5.3,5.0,
Gb,1.03,,
Gsb,2.65,,
Gmm,2.486,,
Ndes,100,,
Notes,<i>note</i> & more,,
Sieve (mm),% passing
25,100,100,100
19,100,95,100
12.5,100,40,100
9.5,94.7,10,94.7
4.75,61.3,2,61.3
2.36,38.2,0,38.2
0.6,16.4,0,16.4
0.075,4.3,0,4.3
"""


def _odd_log() -> str:
    rows = ["Specimen ID,<b>S1</b>", "Mix ID,<script>alert(1)</script>", "Mass (g),4858.3",
            "Diameter (mm),150", "Gyration target,100", "Gmb,2.370", "", "Gyration,Height (mm)"]
    rows += [f"{n},{137.2 - 9.5 * math.log10(1 + n):.1f}" for n in range(101)]
    return "\n".join(rows) + "\n"


@pytest.fixture(scope="module")
def sample_db(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("report") / "sample.db"
    conn = connect(path)
    import_files(conn, sorted((SAMPLE / "paper-3N").iterdir()) + [FHWA])
    conn.close()
    return path


@pytest.fixture(scope="module")
def calibrated_db(sample_db, tmp_path_factory) -> Path:
    from labtool.calibration.calibrate import calibrate

    path = tmp_path_factory.mktemp("report-cal") / "cal.db"
    path.write_bytes(sample_db.read_bytes())
    conn = connect(path)
    # the real curves only, as the demo does (the synthetic paper logs are kept out)
    assert calibrate(conn, mix_ids=("20RAP", "40RAP-B", "40RAP-P")).activated
    conn.close()
    return path


@pytest.fixture(scope="module")
def odd_db(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("odd")
    (folder / "mixes.csv").write_text(MIX_DESIGN_CSV, encoding="utf-8")
    (folder / "log.csv").write_text(_odd_log(), encoding="utf-8")
    path = folder / "odd.db"
    conn = connect(path)
    import_files(conn, [folder / "mixes.csv", folder / "log.csv"])
    conn.close()
    return path


def _text(pdf: bytes) -> str:
    return "\n".join(page.extract_text() for page in PdfReader(io.BytesIO(pdf)).pages)


def _render(db: Path, mix_id: str, model_details: bool = False, **kw) -> tuple[bytes, int, str]:
    conn = connect(db)
    try:
        pdf, pages = render_pdf(mix_sheet(conn, mix_id, lab="Test Lab", date=DATE, **kw), model_details=model_details)
    finally:
        conn.close()
    return pdf, pages, _text(pdf)


@pytest.fixture(scope="module")
def sheet_3n50(sample_db):
    return _render(sample_db, "3N50")


@pytest.fixture(scope="module")
def sheet_20rap(calibrated_db):
    return _render(calibrated_db, "20RAP", model_details=True)


def _volumetrics(db: Path, mix_id: str) -> dict:
    conn = connect(db)
    try:
        return mix_volumetrics(load_mix(conn, mix_id), load_curves(conn, mix_id))
    finally:
        conn.close()


def test_3n50_sheet_prints_the_volumetrics_numbers(sample_db, sheet_3n50):
    pdf, pages, text = sheet_3n50
    vol = _volumetrics(sample_db, "3N50")
    assert 1 <= pages <= 4
    assert "Mix sheet — 3N50" in text
    assert "Test Lab" in text and DATE in text and "labtool 0.1.0" in text
    assert f"%Gmm at Ndes = {vol['ndes']}" in text
    assert f"{vol['pct_gmm_ndes']:.2f}" in text
    assert f"{vol['va']:.2f}" in text and f"{vol['vma']:.2f}" in text
    checks = {c["name"]: c for c in vol["checks"]}
    assert checks["vma"]["pass"] is False and checks["pct_gmm_ndes"]["pass"] is True
    vma_line = next(line for line in text.splitlines() if line.startswith("VMA at Ndes"))
    assert f"{vol['vma']:.2f}" in vma_line and "FAIL" in vma_line
    assert "no calibration" in text
    for specimen in vol["specimen_ids"]:
        assert specimen in text


def test_3n50_sheet_lists_model_inputs_and_warnings(sample_db):
    # the appendix of --model-details; with no calibration the curve is drawn only when asked
    text = _render(sample_db, "3N50", model_details=True, model="uncalibrated")[2]
    for label in ("d50c", "r50", "δc", "τrp", "φ0"):
        assert label in text
    assert "override" in text  # r50 source for the paper mixes
    # uncalibrated, the curve is shown as an extrapolation and says why
    assert "no calibration in the store" in " ".join(text.split())
    # 3N50-1..3, compacted to Ndes (3N50-4 to Nmax), span less than the Gmb d2s of 0.020:
    # the sheet raises no replicate warning
    with labtool.open(sample_db) as store:
        gmb = store.specimens(mix="3N50").set_index("id")["gmb"][["3N50-1", "3N50-2", "3N50-3"]]
    assert gmb.max() - gmb.min() < 0.020
    assert "exceeds d2s" not in text


def test_20rap_sheet_names_calibration_band_and_missing_inputs(calibrated_db, sheet_20rap):
    pdf, pages, text = sheet_20rap
    conn = connect(calibrated_db)
    from labtool.calibration import active_calibration
    version = active_calibration(conn).version
    conn.close()
    vol = _volumetrics(calibrated_db, "20RAP")
    assert 1 <= pages <= 5  # with the appendix of --model-details
    assert f"calibration {version}" in text
    flat = " ".join(text.split())
    assert "95 % prediction interval for a new specimen of a mix not in calibration" in flat
    assert "held-out RMSE" in flat and "the model did better" in flat and "than the simple alternatives" in flat
    assert f"{vol['pct_gmm_ndes']:.2f}" in text
    assert "not checked" in text and "PASS" in text
    assert "JMF target" in text  # the FHWA target gradation beside the as-built one
    # the workbook gives no Gsb: the one its JMF implies is used and said so
    assert "implied by the JMF's VMA and air voids" in flat
    assert f"{vol['vma']:.2f}" in text
    # inside the calibration's domain: drawn as a prediction, not an extrapolation
    assert "Line: the hybrid model's prediction for this mix design" in flat
    assert "shown as an extrapolation" not in flat


def test_page_one_is_not_blank(sheet_3n50):
    import pypdfium2 as pdfium

    doc = pdfium.PdfDocument(sheet_3n50[0])
    image = np.asarray(doc[0].render(scale=1.0).to_pil().convert("L"))
    inked = (image < 200).mean()
    assert 0.02 < inked < 0.5, inked


def test_same_input_gives_the_same_document(sample_db, sheet_3n50):
    again = _render(sample_db, "3N50")
    assert again[2] == sheet_3n50[2]
    assert again[0] == sheet_3n50[0]  # byte for byte: fixed PDF id, no dates, fixed SVG ids


def test_only_the_bundled_font_is_embedded(sheet_3n50):
    reader = PdfReader(io.BytesIO(sheet_3n50[0]))
    names = set()
    for page in reader.pages:
        for font in page["/Resources"]["/Font"].values():
            names.add(str(font.get_object()["/BaseFont"]).split("+", 1)[-1])
    assert names and all(n == FONT_FAMILY or n.startswith(FONT_FAMILY + "-") for n in names), names


def test_the_sheet_fonts_are_the_bundled_dejavu_files_with_their_licence():
    from fontTools.ttLib import TTFont

    from labtool.report.render import _FONT_FILES, font_dir

    assert font_dir().parts[-2:] == ("templates", "fonts")  # inside the package, not a plotting library
    assert "Bitstream Vera" in (font_dir() / "LICENSE_DEJAVU").read_text(encoding="utf-8")
    for (weight, style), name in _FONT_FILES.items():
        font = TTFont(font_dir() / name, lazy=True)
        family = font["name"].getDebugName(1)
        subfamily = font["name"].getDebugName(2)
        assert family == "DejaVu Sans", name
        assert ("Bold" in subfamily) == (weight == "bold") and ("Oblique" in subfamily) == (style == "italic")


def test_linear_axis_and_html(sample_db):
    conn = connect(sample_db)
    sheet = mix_sheet(conn, "3N50", date=DATE)
    conn.close()
    html = render_html(sheet, linear=True)
    assert "Linear N axis" in html and "data:image/svg+xml;base64," in html


def test_specimen_sheet(sample_db):
    conn = connect(sample_db)
    sheet = specimen_sheet(conn, "3N50-2", date=DATE)
    conn.close()
    pdf, pages = render_pdf(sheet)
    text = _text(pdf)
    assert "Single-specimen sheet — 3N50-2" in text and "mix 3N50" in text
    assert f"{sheet.data['volumetrics']['pct_gmm_ndes']:.2f}" in text
    assert "3N50-1" not in text.split("Warnings")[0].split("Specimens")[1].split("Compaction")[0]


def test_user_text_is_escaped_in_html_and_literal_in_pdf(odd_db):
    conn = connect(odd_db)
    sheet = mix_sheet(conn, ODD_IDS[0], date=DATE)
    conn.close()
    html = render_html(sheet)
    assert "<script>" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "<i>note</i>" not in html and "&lt;i&gt;note&lt;/i&gt; &amp; more" in html
    text = _text(render_pdf(sheet)[0])
    assert "<script>alert(1)</script>" in text and "<b>S1</b>" in text


def test_a_mix_the_model_refuses_still_gets_a_sheet(odd_db):
    pdf, pages, text = _render(odd_db, "../../x", model="uncalibrated")
    assert 1 <= pages <= 4
    assert "no material finer than 2.36 mm" in text
    assert "no specimens" in text
    details = _render(odd_db, "../../x", model_details=True, model="uncalibrated")[2]
    assert "The model could not run" in details and "no material finer than 2.36 mm" in details


def test_file_names_from_ids_stay_in_the_folder(odd_db, tmp_path, monkeypatch):
    run = CliRunner()
    out = tmp_path / "sheets"
    result = run.invoke(cli, ["--db", str(odd_db), "report", "--all", "-o", str(out), "--date", DATE, "--json"])
    assert result.exit_code == 0, result.output
    written = sorted(p.name for p in out.iterdir())
    assert len(written) == 3
    assert all(p.parent == out for p in out.iterdir())
    assert not any(tmp_path.parent.glob("x*.pdf"))
    assert all("/" not in n and not n.startswith(".") for n in written)
    assert result.stderr == ""  # no progress bar when stderr is not a terminal

    cwd = tmp_path / "deep" / "cwd"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    result = run.invoke(cli, ["--db", str(odd_db), "report", "../../x", "--date", DATE])
    assert result.exit_code == 0, result.output
    assert [p.name for p in cwd.iterdir()] == [safe_name("../../x") + ".pdf"]
    assert not (tmp_path / "x.pdf").exists() and not (tmp_path / "x").exists()


def test_safe_name():
    assert safe_name("3N50") == "3N50"
    assert safe_name("40RAP-B") == "40RAP-B"
    for odd in ("../../x", "<script>", "..", ".hidden", "a/b", "CON", "", "é"):
        name = safe_name(odd)
        assert name and not name.startswith(".") and "/" not in name and "\\" not in name
        assert name != odd
    assert safe_name("a/b") != safe_name("a_b")
    with pytest.raises(ValueError):
        path_inside(Path("out"), "../x.pdf")


def test_export_workbook_has_the_same_numbers(sample_db, odd_db, tmp_path):
    from openpyxl import load_workbook

    target = tmp_path / "3N50.xlsx"
    result = CliRunner().invoke(cli, ["--db", str(sample_db), "export", "3N50", "-o", str(target), "--date", DATE])
    assert result.exit_code == 0, result.output
    wb = load_workbook(target)
    vol = _volumetrics(sample_db, "3N50")
    rows = {r[0]: r for r in wb["Volumetrics"].iter_rows(values_only=True) if r[0]}
    assert rows["%Gmm at Ndes"][1] == pytest.approx(vol["pct_gmm_ndes"], abs=1e-12)
    assert rows["VMA at Ndes"][-1] == "FAIL"
    curves = list(wb["Curves"].iter_rows(values_only=True))
    assert curves[0][:2] == ("N", "predicted %Gmm") and len(curves) > 100

    odd = tmp_path / "odd.xlsx"
    result = CliRunner().invoke(cli, ["--db", str(odd_db), "export", "=1+1", "-o", str(odd)])
    assert result.exit_code == 0, result.output
    cell = load_workbook(odd)["Sheet"]["B3"]
    assert cell.value == "=1+1" and cell.data_type == "s"  # text, not a formula


def test_cli_usage_errors(sample_db):
    run = CliRunner()
    assert run.invoke(cli, ["--db", str(sample_db), "report"]).exit_code == 2
    assert run.invoke(cli, ["--db", str(sample_db), "report", "3N50", "--all"]).exit_code == 2
    bad = run.invoke(cli, ["--db", str(sample_db), "report", "NOPE"])
    assert bad.exit_code == 1 and "mix 'NOPE' is not in the store" in bad.stderr


def test_report_module_starts_light():
    code = ("import sys, labtool.report.cli; "
            "print(any(m in sys.modules for m in ('weasyprint', 'openpyxl', 'jinja2')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_worker_pool_and_serial_write_the_same_pdf(odd_db, tmp_path, monkeypatch):
    run = CliRunner()
    out = {}
    for flag in ("1", "0"):
        monkeypatch.setenv("LABTOOL_REPORT_WORKER", flag)
        folder = tmp_path / f"w{flag}"
        result = run.invoke(cli, ["--db", str(odd_db), "report", "--all", "-o", str(folder), "--date", DATE])
        assert result.exit_code == 0, result.output
        out[flag] = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert len(out["1"]) == 3 and out["1"] == out["0"]
