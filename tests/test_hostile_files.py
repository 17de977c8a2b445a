"""Files built to hurt: huge declared or real cell areas, endless ids, absurd numbers,
control and invisible characters, look-alike ids, very wide CSVs. Each is refused with the
file, sheet, row and column named (or imported with a warning), the store unchanged; none
may take more than 1 GB of memory (imports run in a child process under RLIMIT_AS)."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import unicodedata
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, TEMPLATE, dump_store
from labtool.importers import read_file
from labtool.importers.extent import MAX_CELL_AREA
from labtool.importers.guards import MAX_ID_CHARS, skeleton

LOG_TEMPLATE = ROOT / "templates" / "import" / "sgc_log_template.csv"
MEMORY_LIMIT = 1 << 30
"""Peak address space allowed to one import of a hostile file (1 GiB)."""


# ---------------------------------------------------------------------- the corpus

def patched_template(path: Path, sheet1) -> Path:
    """The run template with its first sheet's XML changed by ``sheet1(xml) -> xml``."""
    with zipfile.ZipFile(TEMPLATE) as zin, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "xl/worksheets/sheet1.xml":
                data = sheet1(data.decode()).encode()
            zout.writestr(info.filename, data)
    return path


def far_cell(ref: str, declared: str | None = None):
    row = int("".join(c for c in ref if c.isdigit()))

    def edit(xml: str) -> str:
        xml = xml.replace("</sheetData>", f'<row r="{row}"><c r="{ref}" t="n"><v>1</v></c></row></sheetData>')
        return xml.replace('ref="A1:B23"', f'ref="{declared}"') if declared else xml
    return edit


ODS_CONTENT = """<?xml version="1.0" encoding="UTF-8"?>
<office:document-content xmlns:office="urn:oasis:names:tc:opendocument:xmlns:office:1.0"
 xmlns:table="urn:oasis:names:tc:opendocument:xmlns:table:1.0" xmlns:text="urn:oasis:names:tc:opendocument:xmlns:text:1.0"
 office:version="1.2"><office:body><office:spreadsheet><table:table table:name="Log">{rows}</table:table>
</office:spreadsheet></office:body></office:document-content>"""


def ods(path: Path, rows: str) -> Path:
    manifest = ('<?xml version="1.0" encoding="UTF-8"?><manifest:manifest xmlns:manifest="urn:oasis:names:tc:opendocument:'
                'xmlns:manifest:1.0" manifest:version="1.2"><manifest:file-entry manifest:full-path="/" manifest:media-type='
                '"application/vnd.oasis.opendocument.spreadsheet"/><manifest:file-entry manifest:full-path="content.xml" '
                'manifest:media-type="text/xml"/></manifest:manifest>')
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("mimetype", "application/vnd.oasis.opendocument.spreadsheet", compress_type=zipfile.ZIP_STORED)
        z.writestr("META-INF/manifest.xml", manifest, compress_type=zipfile.ZIP_DEFLATED)
        z.writestr("content.xml", ODS_CONTENT.format(rows=rows), compress_type=zipfile.ZIP_DEFLATED)
    return path


REPEATED_CELLS = ('<table:table-row table:number-rows-repeated="100000"><table:table-cell '
                  'table:number-columns-repeated="16384" office:value-type="float" office:value="1">'
                  '<text:p>1</text:p></table:table-cell></table:table-row>')
"""840 bytes that the reader would lay out as 1.6 billion cells."""
TRAILING_EMPTY = ('<table:table-row><table:table-cell office:value-type="string"><text:p>Mix ID</text:p>'
                  '</table:table-cell><table:table-cell table:number-columns-repeated="16383"/></table:table-row>'
                  '<table:table-row table:number-rows-repeated="1048575"><table:table-cell '
                  'table:number-columns-repeated="16384"/></table:table-row>')
"""What LibreOffice writes after the data: empty cells and rows repeated to the sheet's end."""


def log_csv(path: Path, specimen: str = "EXAMPLE-1", mix: str = "EXAMPLE-MIX", **replace: str) -> Path:
    text = LOG_TEMPLATE.read_text().replace("Specimen ID,EXAMPLE-1", f"Specimen ID,{specimen}")
    text = text.replace("Mix ID,EXAMPLE-MIX", f"Mix ID,{mix}")
    for old, new in replace.items():
        text = text.replace(old, new)
    path.write_bytes(text.encode("utf-8"))
    return path


MIX_CSV = "Mix ID,{mix}\nNMAS (mm),{nmas}\nPb (%),5.0\nTraffic (M ESALs),{traffic}\nNdes,{ndes}\nr50 (mm),{r50}\n\n" \
          "Sieve (mm),% passing\n12.5,100\n9.5,90\n{sieve},60\n2.36,40\n0.075,5\n"


def mix_csv(path: Path, mix="HM-1", nmas="12.5", traffic="3", ndes="100", r50="1.5", sieve="4.75") -> Path:
    path.write_text(MIX_CSV.format(mix=mix, nmas=nmas, traffic=traffic, ndes=ndes, r50=r50, sieve=sieve))
    return path


# ---------------------------------------------------------------------- running imports

def limited_import(db: Path, *files: Path) -> subprocess.CompletedProcess:
    """``labtool import`` in a child process whose address space is capped at 1 GiB."""
    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))

    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "labtool.cli", "--db", str(db), "import", *map(str, files)],
                          capture_output=True, text=True, env=env, preexec_fn=cap, timeout=300)


def refused(db: Path, path: Path, *expected: str) -> str:
    before = dump_store(db)
    result = limited_import(db, path)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "internal error" not in result.stderr and "Traceback" not in result.stderr, result.stderr
    for text in expected:
        assert text in result.stderr, result.stderr
    assert len(result.stderr) < 4000
    assert dump_store(db) == before
    return result.stderr


# ---------------------------------------------------------------------- cell areas

@pytest.mark.parametrize("ref, declared", [("XFD20000", "A1:XFD20000"), ("XFD199000", None), ("XFD1000", None),
                                           ("C1000000", None)])
def test_a_far_cell_is_refused_before_the_grid_is_built(seeded, tmp_path, ref, declared):
    """One value at XFD20000 in a 5 KB copy of the template used to abort the process
    (a 10 GB allocation); at XFD1000 it cost 11 s and 793 MB."""
    path = patched_template(tmp_path / "far.xlsx", far_cell(ref, declared))
    assert path.stat().st_size < 10_000
    refused(seeded, path, f"{path}:Mix design: sheet uses cells up to {ref}", "expected at most")


def test_repeated_ods_cells_are_refused(seeded, tmp_path):
    """840 bytes of ODS asked for 7.2 GB, then SIGABRT."""
    path = ods(tmp_path / "repeat.ods", REPEATED_CELLS)
    assert path.stat().st_size < 1000
    refused(seeded, path, f"{path}:Log: sheet uses cells up to XFD100000")


def test_limits_count_cells_with_content_not_formatting(tmp_path):
    """Empty formatted cells, a lying <dimension>, and LibreOffice's trailing repeats do not
    count: such files are read as usual."""
    empty = patched_template(tmp_path / "empty.xlsx", lambda x: x.replace(
        "</sheetData>", '<row r="20000"><c r="XFD20000" s="0"/></row></sheetData>').replace("A1:B23", "A1:XFD1048576"))
    parsed = read_file(empty)
    assert not parsed.problems and [m.id for m in parsed.mixes] == ["EXAMPLE-MIX"]
    from labtool.importers.extent import _ods_extents

    with zipfile.ZipFile(ods(tmp_path / "lo.ods", TRAILING_EMPTY)) as zf:
        (extent,) = _ods_extents(zf)
    assert (extent.rows, extent.columns) == (1, 1)


def test_cell_area_limit_is_exact(tmp_path):
    """A sheet of exactly MAX_CELL_AREA cells passes the check; one more row is refused."""
    from labtool.importers.extent import sheet_area_problems

    cols = 100
    rows = MAX_CELL_AREA // cols
    last = f"CV{rows}"  # column 100
    for r, expect in ((rows, []), (rows + 1, ["CV"])):
        path = patched_template(tmp_path / f"a{r}.xlsx", far_cell(f"CV{r}"))
        with zipfile.ZipFile(path) as zf:
            problems = sheet_area_problems(zf, path.name)
        assert [str(p).split("up to ")[1][:2] for p in problems] == expect, (last, problems)


def test_doctype_in_a_sheet_is_refused(seeded, tmp_path):
    path = patched_template(tmp_path / "dtd.xlsx", lambda x: x.replace(
        "<worksheet", '<!DOCTYPE x [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><worksheet'))
    refused(seeded, path, "DOCTYPE")


# ---------------------------------------------------------------------- ids

def test_a_five_million_character_id_is_refused(seeded, tmp_path):
    """It used to import in 1.1 s; 'report' then ran past 400 s at 2 GB."""
    book = patched_template(tmp_path / "long.xlsx", lambda x: x.replace("<t>EXAMPLE-MIX</t>", f"<t>{'X' * 5_000_000}</t>"))
    err = refused(seeded, book, f"{book}:Mix design:1:B: mix id 'XXXX",
                  f"is 5,000,000 characters long; expected at most {MAX_ID_CHARS}")
    assert "5,000,000 characters)" in err  # the id itself is cut in the message


@pytest.mark.parametrize("ident, what", [
    ("A\x01B", "U+0001"),
    ("A\x1b[31mB", "U+001B"),
    ("A\x1eB", "U+001E"),          # used to be cut to 'A' (a line break for str.splitlines)
    ("A\u200bB", "U+200B (ZERO WIDTH SPACE)"),
    ("A\u202eB", "U+202E (RIGHT-TO-LEFT OVERRIDE)"),
    ("A\u00a0B", "U+00A0 (NO-BREAK SPACE)"),
    ("A\u3164B", "U+3164 (HANGUL FILLER)"),
    ("A\u2028B", "U+2028"),
])
def test_control_and_invisible_characters_in_ids_are_refused(seeded, tmp_path, ident, what):
    path = log_csv(tmp_path / "id.csv", specimen=ident)
    err = refused(seeded, path, f"{path}:1", what, "expected letters, digits, punctuation and plain spaces only")
    assert "\x1b" not in err and "\x01" not in err  # never printed raw to the terminal


def test_ids_are_stored_in_nfc(run, seeded, tmp_path):
    decomposed = unicodedata.normalize("NFD", "Mélange-1")
    assert decomposed != "Mélange-1"
    run("import", log_csv(tmp_path / "nfd.csv", specimen=decomposed))
    import sqlite3

    ids = [r[0] for r in sqlite3.connect(seeded).execute("SELECT id FROM specimens")]
    assert "Mélange-1" in ids and decomposed not in ids


@pytest.mark.parametrize("lookalike, stored", [("ЕXAMPLE-1", "EXAMPLE-1"), ("example-1", "EXAMPLE-1"),
                                               ("EXAMPLE-l", "EXAMPLE-1"), ("EXAMPLE–1", "EXAMPLE-1")])
def test_lookalike_ids_get_a_warning(run, seeded, tmp_path, lookalike, stored):
    assert skeleton(lookalike) == skeleton(stored)
    result = run("import", log_csv(tmp_path / "look.csv", specimen=lookalike))
    assert f"specimen '{lookalike}' looks like specimen '{stored}'" in result.stderr
    assert "check it is not a typo" in result.stderr


def test_distinct_ids_get_no_lookalike_warning(run, seeded, tmp_path):
    result = run("import", log_csv(tmp_path / "other.csv", specimen="EXAMPLE-2"))
    assert "looks like" not in result.stderr


# ---------------------------------------------------------------------- numbers

@pytest.mark.parametrize("field, value, text", [
    ("ndes", "1e300", "Ndes 1e+300 gyrations is outside the plausible range"),
    ("ndes", "10000000000", "Ndes 1e+10 gyrations is outside"),
    ("sieve", "5e-324", "sieve 4.94066e-324 mm is outside"),
    ("nmas", "1e308", "NMAS 1e+308 mm is outside"),
    ("r50", "1e308", "r50 1e+308 mm is outside"),
    ("traffic", "1e308", "design traffic 1e+308 M ESALs is outside"),
])
def test_absurd_mix_design_numbers_are_refused(seeded, tmp_path, field, value, text):
    """Ndes 1e300 used to end in 'internal error: OverflowError'; Ndes 1e10 imported and
    the report then asked for 74.5 GiB; a 5e-324 sieve made the report fail on NaN."""
    path = mix_csv(tmp_path / "mix.csv", **{field: value})
    refused(seeded, path, f"{path}:", text)


def test_plausible_mix_design_imports(run, seeded, tmp_path):
    """The same file with ordinary numbers (the control of the refusals above) is stored as written."""
    run("import", mix_csv(tmp_path / "mix.csv"))
    (mix,) = [m for m in json.loads(run("mixes", "--json").stdout) if m["id"] == "HM-1"]
    assert (mix["nmas_mm"], mix["pb_pct"], mix["ndes"]) == (12.5, 5.0, 100)


# ---------------------------------------------------------------------- memory

@pytest.mark.parametrize("name", ["far_cell", "row1000", "ods", "long_id", "wide_csv", "many_rows"])
def test_peak_memory_of_hostile_imports_stays_below_1_gib(seeded, tmp_path, name):
    """Each hostile file, imported in a child capped at 1 GiB of address space, ends with
    exit 1 and a message (not a crash: 134 SIGABRT, 137 killed, or MemoryError)."""
    if name == "far_cell":
        path = patched_template(tmp_path / "f.xlsx", far_cell("XFD199000"))
    elif name == "row1000":
        path = patched_template(tmp_path / "f.xlsx", far_cell("XFD1000"))
    elif name == "ods":
        path = ods(tmp_path / "f.ods", REPEATED_CELLS)
    elif name == "long_id":
        path = log_csv(tmp_path / "f.csv", specimen="Y" * 99_000)
    elif name == "wide_csv":  # one 40 MB line
        path = log_csv(tmp_path / "f.csv", **{"0,122.8": "0,122.8" + "," * 40_000_000})
    else:
        path = tmp_path / "f.csv"
        path.write_text("Specimen ID,M\nMix ID,EXAMPLE-MIX\n" + "1,2\n" * 300_000)
    result = limited_import(seeded, path)
    assert result.returncode == 1, result.stderr
    assert "MemoryError" not in result.stderr and "internal error" not in result.stderr, result.stderr
    assert str(path) in result.stderr


def test_a_49_mb_csv_of_empty_columns_imports_within_the_memory_limit(run, seeded, tmp_path):
    """A 10,000-gyration log padded to 49 MB with empty fields used to take 47 s and 600 MB:
    trailing empty fields are dropped before the CSV reader makes cells of them, so the work
    follows the content (bench/wide_csv.py measures the time)."""
    pad = "," * 4900
    lines = ["Specimen ID,W-1", "Mix ID,EXAMPLE-MIX", "Mass (g),4341.0", "Diameter (mm),150.0", "", "Gyration,Height (mm)"]
    lines += [f"{g},{max(130.0 - 0.002 * g, 110.0):.1f}" for g in range(10_001)]
    path = tmp_path / "wide.csv"
    path.write_text("\n".join(line + pad for line in lines) + "\n")
    assert path.stat().st_size > 45 * 2**20
    parsed = read_file(path)
    assert not parsed.problems and len(parsed.specimens[0].gyrations) == 10_001
    result = limited_import(seeded, path)
    assert result.returncode == 0, result.stderr
    assert "1 specimen" in result.stdout


@pytest.mark.parametrize("command", [["report", "EXAMPLE-MIX"], ["export", "EXAMPLE-MIX", "-o", "x.xlsx"],
                                     ["volumetrics", "EXAMPLE-MIX"], ["qc", "EXAMPLE-MIX"]])
def test_ndes_typed_on_the_command_line_is_bounded_like_the_files(run, seeded, command):
    """``--ndes 10000000000`` is a usage error, not a 74 GiB request; the bound is the one
    the importers apply (limits.NDES_RANGE)."""
    from labtool.importers.limits import NDES_RANGE

    result = run(*command, "--ndes", NDES_RANGE[1] + 1, expect=2)
    assert f"1<=x<={NDES_RANGE[1]}" in result.output


def test_predicted_gyrations_are_bounded_like_a_log(run, seeded):
    from labtool.importers.limits import MAX_GYRATIONS

    result = run("predict", "EXAMPLE-MIX", "--gyrations", MAX_GYRATIONS + 1, expect=2)
    assert f"1<=x<={MAX_GYRATIONS}" in result.output


def test_documented_limits_are_the_ones_applied():
    """docs/import-formats.md "Limits" lists the ranges of labtool/importers/limits.py."""
    from labtool.importers import limits

    doc = (ROOT / "docs" / "import-formats.md").read_text()

    def span(r, unit=""):
        return f"{r[0]:g}–{r[1]:g}{unit}".replace("10000", "10,000").replace("15000", "15000")
    for label, rng, unit in (("NMAS", limits.NMAS_RANGE_MM, " mm"), ("sieve opening", limits.SIEVE_RANGE_MM, " mm"),
                             ("Pb", limits.BINDER_CONTENT_RANGE_PCT, " % of mix"), ("Gb", limits.GB_RANGE, ""),
                             ("Gsb, Gse, Gmm, Gmb", limits.SPECIFIC_GRAVITY_RANGE, ""),
                             ("binder viscosity", limits.BINDER_VISCOSITY_RANGE_PA_S, " Pa·s"),
                             ("design traffic", limits.TRAFFIC_RANGE_MESAL, " M ESALs"),
                             ("Ndes", limits.NDES_RANGE, " gyrations"), ("r50", limits.R50_RANGE_MM, " mm"),
                             ("specimen mass", limits.MASS_RANGE_G, " g"), ("pressure", limits.PRESSURE_RANGE_KPA, " kPa"),
                             ("height", limits.HEIGHT_RANGE_MM, " mm"), ("reported %Gmm", limits.PCT_GMM_RANGE, " %"),
                             ("water absorption", limits.ABSORPTION_RANGE_PCT, " %")):
        assert f"| {label} | {span(rng, unit)} |" in doc, label
    assert f"at most {MAX_ID_CHARS} characters" in doc
    assert f"at most {MAX_CELL_AREA:,} cells" in doc
