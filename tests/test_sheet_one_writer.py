"""`labtool report` and `Store.report` are one sheet writer: the same arguments write the same
file under the same name (one output rule), with the same options; with no calibration no
curve is drawn unless asked for; a design series outside the calibration's domain is drawn
as an extrapolation."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pypdf import PdfReader

import labtool
from labtool.errors import LabtoolError
from labtool.store.engine import is_server_url

from conftest import FHWA, PAPER_RUN, SAMPLE
from engines import SQLITE_ONLY, db_path, pg_db, pg_server  # noqa: F401

DATE = "2024-05-01"
DESIGN = SAMPLE / "design-3N50" / "trials.xlsx"


def _pages(path: Path) -> list[str]:
    return [" ".join((p.extract_text() or "").split()) for p in PdfReader(path).pages]


def _text(html: str) -> str:
    return " ".join(re.sub(r"<[^>]+>", " ", html).split())


CASES = [
    # (CLI arguments, Store.report keyword arguments), both with the path -o/path appended
    (["20RAP"], {"mix": "20RAP"}),
    (["20RAP", "--units", "us", "--model", "uncalibrated", "--page-size", "a4"],
     {"mix": "20RAP", "units": "us", "model": "uncalibrated", "page_size": "a4"}),
    (["--design", "3N50D", "--target-va", "4.5", "--no-model"],
     {"design": "3N50D", "target_va": 4.5, "model": "none"}),
    (["--specimen", "3N50-1", "--model-details"], {"specimen": "3N50-1", "model_details": True}),
]


@pytest.mark.parametrize("cli_args,kwargs", CASES, ids=["mix", "mix-us-uncalibrated", "design", "specimen"])
@SQLITE_ONLY  # the PDF writer's two faces; a sheet on both engines: tests/test_pg_store.py
def test_cli_and_store_write_the_same_file(run, db_path, tmp_path, cli_args, kwargs):  # noqa: F811
    run("import", PAPER_RUN, FHWA, DESIGN)
    out = tmp_path / "sheets"  # no .pdf suffix: a folder receiving ID.pdf, for both
    ident = kwargs.get("mix") or kwargs.get("design") or kwargs.get("specimen")
    expected = out / f"{ident}.pdf"
    printed = run("report", *cli_args, "-o", out, "--date", DATE).stdout
    assert printed.startswith(f"{expected}: ")
    by_cli, cli_bytes = _pages(expected), expected.read_bytes()
    expected.unlink()
    with labtool.open(db_path) as store:
        written = store.report(path=out, date=DATE, **kwargs)
    assert written.path == expected and written.pages == len(by_cli)
    assert _pages(expected) == by_cli
    assert expected.read_bytes() == cli_bytes  # the sheet is deterministic: byte for byte the same


@SQLITE_ONLY  # output paths, not the store
def test_one_output_rule_for_files_and_folders(run, db_path, tmp_path):  # noqa: F811
    run("import", PAPER_RUN)
    with labtool.open(db_path) as store:
        for name, fmt in (("a.pdf", "pdf"), ("b.html", "html")):
            run("report", "3N50", "-o", tmp_path / "cli" / name, "--date", DATE)
            w = store.report("3N50", tmp_path / "api" / name, date=DATE)
            assert w.path == tmp_path / "api" / name and w.format == fmt
            assert (tmp_path / "cli" / name).exists() and (tmp_path / "cli" / name).stat().st_size > 1000
        # a folder gets ID.html with format html
        run("report", "3N50", "-o", tmp_path / "cli" / "f", "--format", "html", "--date", DATE)
        assert store.report("3N50", tmp_path / "api" / "f", format="html", date=DATE).path == \
            tmp_path / "api" / "f" / "3N50.html"
        assert (tmp_path / "cli" / "f" / "3N50.html").exists()
        # a file name whose suffix contradicts the format asked for, and an existing file as a folder
        err = run("report", "3N50", "-o", tmp_path / "c.html", "--format", "pdf", expect=1).stderr
        assert "c.html: ends in .html but the format asked for is pdf" in err
        with pytest.raises(LabtoolError, match="ends in .html but the format asked for is pdf"):
            store.report("3N50", tmp_path / "c.html", format="pdf")
        (tmp_path / "notes").write_text("mine\n")
        err = run("report", "3N50", "-o", tmp_path / "notes", expect=1).stderr
        assert "notes: an existing file that is not a sheet; expected a folder" in err
        with pytest.raises(LabtoolError, match="an existing file that is not a sheet"):
            store.report("3N50", tmp_path / "notes")
        assert (tmp_path / "notes").read_text() == "mine\n"


def test_all_mixes_from_python_as_from_the_command(run, db_path, tmp_path):  # noqa: F811
    run("import", PAPER_RUN)
    run("report", "--all", "-o", tmp_path / "cli", "--format", "html", "--date", DATE)
    with labtool.open(db_path) as store:
        written = store.report(all_mixes=True, path=tmp_path / "api", format="html", date=DATE)
    names = sorted(p.name for p in (tmp_path / "cli").iterdir())
    assert names == ["3N100.html", "3N30.html", "3N50.html"]
    assert sorted(w.path.name for w in written) == names and {w.kind for w in written} == {"mix"}
    for name in names:
        assert (tmp_path / "api" / name).read_text(encoding="utf-8") == (tmp_path / "cli" / name).read_text(
            encoding="utf-8")


def test_lab_config_beside_the_store_reaches_python_too(run, db_path, tmp_path, monkeypatch):  # noqa: F811
    run("import", PAPER_RUN)
    # beside a store file; a store on a server has no folder: the one the command runs in
    folder = tmp_path / "site" if is_server_url(db_path) else db_path.parent
    folder.mkdir(exist_ok=True)
    monkeypatch.chdir(folder if is_server_url(db_path) else tmp_path.parent)
    (folder / "labtool.toml").write_text('[lab]\nname = "County Lab"\n[submittal]\nproject = "SR 7"\n')
    with labtool.open(db_path) as store:
        html = store.report("3N50", tmp_path / "s.html", date=DATE).path.read_text(encoding="utf-8")
        other = tmp_path / "other.toml"
        other.write_text('[lab]\nname = "Second Site"\n')
        named = store.report("3N50", tmp_path / "t.html", date=DATE, config=other).path.read_text(encoding="utf-8")
    assert "County Lab" in html and "SR 7" in html
    assert "Second Site" in named and "County Lab" not in named


# ---- no curve from an uncalibrated model unless asked ---------------------------------------

@SQLITE_ONLY  # the sheet's words; no active calibration read on both: tests/test_calibration_predict.py
def test_without_a_calibration_no_curve_is_drawn_and_the_sheet_says_why(run, db_path, tmp_path):  # noqa: F811
    run("import", FHWA)  # a fresh store with the sample data: no calibration
    out = tmp_path / "s"
    run("report", "20RAP", "-o", out, "--format", "html", "--date", DATE)
    html = (out / "20RAP.html").read_text(encoding="utf-8")
    text = _text(html)
    assert "No predicted curve: no calibration yet" in text and "Run labtool calibrate" in text
    assert "model extrapolation" not in html and "model, uncalibrated" not in html
    assert "the hybrid model's prediction" not in text
    # the reason is printed once on the client pages (the design-levels table points to it)
    assert text.count("no calibration yet") == 1
    with labtool.open(db_path) as store:
        from labtool.report.sheet import mix_sheet
        assert mix_sheet(store.conn, "20RAP", date=DATE).predicted is None
        # asked for: drawn, dashed and labelled uncalibrated, without a band
        asked = mix_sheet(store.conn, "20RAP", date=DATE, model="uncalibrated")
        assert asked.predicted is not None and asked.predicted["band_low"] is None
        w = store.report("20RAP", tmp_path / "u.html", date=DATE, model="uncalibrated")
    drawn = w.path.read_text(encoding="utf-8")
    assert "the model's uncalibrated curve for this mix design, drawn because it was asked for" in _text(drawn)
    assert "no calibration yet" not in _text(drawn)
    import base64
    svgs = [base64.b64decode(m).decode("utf-8") for m in re.findall(r"data:image/svg\+xml;base64,([A-Za-z0-9+/=]+)",
                                                                  drawn)]
    assert any("model, uncalibrated" in svg for svg in svgs)


# ---- the design sheet's predicted series outside the calibration's domain --------------------

@SQLITE_ONLY  # the model's domain on the sheet (calibrations on both: tests/test_calibration.py)
def test_design_series_outside_the_domain_is_an_extrapolation(run, db_path, tmp_path):  # noqa: F811
    run("import", FHWA, DESIGN)
    # calibrated on the FHWA mixes only (NMAS 12.5 mm): the 9.5 mm trials lie outside its domain
    run("calibrate", "--quiet", "--mix", "20RAP", "--mix", "40RAP-B", "--mix", "40RAP-P")
    with labtool.open(db_path) as store:
        from labtool.report.design_sheet import design_sheet
        sheet = design_sheet(store.conn, "3N50D", date=DATE)
        p = sheet.data["predicted"]
        assert p["available"]
        assert all("NMAS 9.5 mm (calibrated 12.5 mm)" in t["extrapolation"] for t in p["trials"])
        # one sentence for the series, each quantity once with the trials' values
        assert p["extrapolation"].startswith("every trial lies outside the mixes the calibration was fitted on: "
                                             "NMAS 9.5 mm (calibrated 12.5 mm)")
        assert p["extrapolation"].count("NMAS") == 1
        w = store.report(design="3N50D", path=tmp_path / "d.html", date=DATE)
    html = w.path.read_text(encoding="utf-8")
    text = _text(html)
    assert "Extrapolation, not a prediction: every trial lies outside the mixes the calibration" in text
    assert text.count("NMAS 9.5 mm (calibrated 12.5 mm)") == 1  # said once on the sheet
    assert text.count("(extrapolated)") == len(p["trials"])
    assert "dashed where it is an extrapolation, not a prediction" in text
    import base64
    svgs = [base64.b64decode(m).decode("utf-8") for m in re.findall(r"data:image/svg\+xml;base64,([A-Za-z0-9+/=]+)",
                                                                  html)]
    assert any("model extrapolation (not validated for this trial)" in svg for svg in svgs)
    assert any("model extrapolation" in svg and "Pb, % of mix" in svg for svg in svgs)


def test_a_broken_logo_is_found_after_a_sheet_was_drawn_in_this_process(tmp_path):
    # WeasyPrint, once imported, lets Pillow load truncated images: the logo check must not
    import weasyprint  # noqa: F401
    from PIL import ImageFile

    from labtool.report.config import load_lab
    from test_adversarial_report import _lab, _png

    assert ImageFile.LOAD_TRUNCATED_IMAGES is True
    lab = load_lab(_lab(tmp_path, "broken.png", _png(10, 10, rows=b"not zlib data"), 'name = "Lab"\n'))
    assert lab["logo_uri"] is None and "cannot be drawn" in lab["warnings"][0]
    assert ImageFile.LOAD_TRUNCATED_IMAGES is True  # WeasyPrint's setting left as it was
