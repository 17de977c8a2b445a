"""The structural cuts that make a single sheet cheaper to render, each checked by what it
changes: the plots reach WeasyPrint (which draws SVG element by element, in Python) with
few elements and draw the same picture, and a sheet process loads no library it does not
use."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from labtool.records import SpecimenCurve
from labtool.report import plots
from labtool.report.render import FONT_FAMILY, _pdf_from_html, _data_uri, font_faces
from labtool.store.db import connect
from labtool.store.imports import import_files

from conftest import SAMPLE

DATE = "2024-05-01"


def _curves(count: int) -> list[SpecimenCurve]:
    n = np.arange(0, 161, dtype=float)
    return [SpecimenCurve(id=f"R{i}", mix_id="M", gyration=n, pct_gmm=84.0 + 3.0 * i / count + 6.5 * np.log10(1 + n))
            for i in range(count)]


def _elements(svg: str) -> list[str]:
    return re.findall(r"<([A-Za-z][\w:]*)", svg)


def _raster(svg: str) -> np.ndarray:
    """The SVG drawn by WeasyPrint on a page, as grey pixels."""
    import pypdfium2 as pdfium

    faces = "".join(f'@font-face {{ font-family: "{f["family"]}"; font-weight: {f["weight"]}; '
                    f'font-style: {f["style"]}; src: url("{f["url"]}"); }}' for f in font_faces())
    html = (f"<html><head><style>{faces} @page {{ size: 200mm 100mm; margin: 5mm }}</style></head><body>"
            f'<img style="width: 190mm" src="{_data_uri(svg)}"></body></html>')
    pdf, _ = _pdf_from_html(html, None)
    page = pdfium.PdfDocument(pdf)[0]
    return np.asarray(page.render(scale=2.0).to_pil().convert("L"), dtype=int)


@pytest.fixture(scope="module")
def compaction_svgs():
    """The compaction plot of eight replicates (about 30 markers each), as matplotlib writes it and
    as the sheet gets it."""
    captured = {}
    real = plots.simplify_svg

    def keep(svg):
        captured["raw"] = svg
        return real(svg)

    levels = {"nini": 8, "ndes": 100, "nmax": 160}
    plots.simplify_svg, saved = keep, plots.simplify_svg
    try:
        sheet = plots.compaction_plot(_curves(8), None, levels, font_family=FONT_FAMILY)
    finally:
        plots.simplify_svg = saved
    return captured["raw"], sheet


def test_markers_reach_the_page_as_one_path_per_series(compaction_svgs):
    raw, svg = compaction_svgs
    assert raw.count("<use") > 8 * 25  # matplotlib: one element per marker and per tick mark
    assert "<use" not in svg
    # 8 series of markers + the frame, grid, ticks, level lines and the legend; matplotlib's
    # own output has several times as many
    assert len(_elements(svg)) <= 160, len(_elements(svg))
    assert len(_elements(raw)) > 3 * len(_elements(svg))
    assert svg.count("<text") == raw.count("<text")  # text stays text


def test_the_simplified_plot_draws_the_same_picture(compaction_svgs):
    raw, svg = compaction_svgs
    before, after = _raster(raw), _raster(svg)
    assert before.shape == after.shape
    inked = before < 200
    assert inked.mean() > 0.02  # a drawn plot, not an empty page
    # anti-aliasing may move an edge pixel's grey level; no shape moves
    assert (np.abs(before - after) > 64).mean() < 1e-4


def test_simplified_marker_paths_keep_their_place():
    svg = ('<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink">'
           '<defs><path id="m1" d="M 0 -1 L 1 0 L 0 1 z" style="stroke: #000000"/></defs>'
           '<g id="line2d_1"><g clip-path="url(#c)">'
           '<use xlink:href="#m1" x="10" y="20" style="fill: #ff0000; stroke: #000000"/>'
           '<use xlink:href="#m1" x="30.5" y="40" style="fill: #ff0000; stroke: #000000"/>'
           '</g></g></svg>')
    out = plots.simplify_svg(svg)
    paths = re.findall(r'<path d="([^"]*)" style="([^"]*)"', out)
    assert paths == [("M 10 19 L 11 20 L 10 21 z M 30.5 39 L 31.5 40 L 30.5 41 z", "fill: #ff0000; stroke: #000000")]
    assert 'clip-path="url(#c)"' in out and 'id="line2d_1"' not in out


@pytest.fixture(scope="module")
def sample_db(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("speed") / "sample.db"
    conn = connect(path)
    import_files(conn, sorted((SAMPLE / "paper-3N").iterdir()))
    conn.close()
    return path


# Runs in a fresh interpreter: one `labtool report` sheet, then the modules it loaded.
SHEET_PROCESS = r"""
import json, sys
from labtool.cli import cli
from labtool.report.cli import report_cmd
if "report" not in cli.commands:
    cli.add_command(report_cmd)
cli(["--db", sys.argv[1], "report", "3N50", "-o", sys.argv[2], "--date", "2024-05-01"], standalone_mode=False)
loaded = sorted(m for m in sys.modules if m.startswith(("fontTools", "mpl_toolkits")))
import weasyprint.pdf.fonts as pdf_fonts
import fontTools.varLib.instancer as instancer
print(json.dumps({"loaded": loaded, "subsetter": pdf_fonts.subset.Subsetter.__module__,
                  "instancer": instancer.instantiateVariableFont.__module__}))
"""


def test_a_sheet_process_leaves_fonttools_subsetter_and_variable_fonts_unloaded(sample_db, tmp_path):
    out = tmp_path / "3N50.pdf"
    done = subprocess.run([sys.executable, "-c", SHEET_PROCESS, str(sample_db), str(out)],
                          capture_output=True, text=True, check=True)
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert out.read_bytes().startswith(b"%PDF")
    # the static DejaVu files are subset by HarfBuzz: fontTools' subsetter and variable-font
    # instancer (with its OpenType tables) are never needed for a sheet
    unused = [m for m in got["loaded"] if m.startswith(("fontTools.subset", "fontTools.varLib",
                                                          "fontTools.ttLib.tables.otTables"))]
    assert unused == []
    # both still work for WeasyPrint when it needs them, and other imports get the real modules
    assert got["subsetter"] == "fontTools.subset"
    assert got["instancer"] == "fontTools.varLib.instancer"


def _log_plot(axis) -> str:
    import matplotlib

    with matplotlib.rc_context(plots.RC):
        fig = plots._figure(4.0, 2.0)
        ax = fig.add_subplot()
        n = np.arange(1, 161)
        ax.plot(n, 84 + 6.5 * np.log10(n), color="black")
        axis(ax)
        return plots._svg(fig, FONT_FAMILY)


def _matplotlib_log_axis(ax, minor: bool = True) -> None:
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, ScalarFormatter

    ax.set_xscale("log")
    ax.set_xlim(1, 173)
    ax.xaxis.set_major_locator(FixedLocator([1, 2, 5, 10, 20, 50, 100]))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    if not minor:
        ax.xaxis.set_minor_locator(NullLocator())


def test_log_axis_minor_tick_marks_look_as_matplotlibs_own():
    own = _raster(_log_plot(_matplotlib_log_axis))
    ours = _raster(_log_plot(lambda ax: plots.log_n_axis(ax, 173)))
    without = _raster(_log_plot(lambda ax: _matplotlib_log_axis(ax, minor=False)))
    differ = lambda a, b: int((np.abs(a - b) > 64).sum())  # noqa: E731
    assert differ(own, without) > 50  # the minor tick marks are visible at this size
    assert differ(own, ours) == 0


# Runs in a fresh interpreter: the HTML of one sheet, counting the templates Jinja2 compiled.
HTML_PROCESS = r"""
import hashlib, json, sys
import jinja2
compiled = []
real = jinja2.Environment.compile
def counting(self, source, name=None, *a, **k):
    compiled.append(name)
    return real(self, source, name, *a, **k)
jinja2.Environment.compile = counting
from labtool.report.render import render_html
from labtool.report.sheet import mix_sheet
from labtool.store.db import connect
html = render_html(mix_sheet(connect(sys.argv[1]), "3N50", date="2024-05-01"))
print(json.dumps({"compiled": compiled, "html": hashlib.sha256(html.encode()).hexdigest()}))
"""


def _html_process(db: Path, tmp: Path) -> dict:
    import os

    done = subprocess.run([sys.executable, "-c", HTML_PROCESS, str(db)], env=dict(os.environ, TMPDIR=str(tmp)),
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_second_sheet_process_loads_the_compiled_templates(sample_db, tmp_path):
    first = _html_process(sample_db, tmp_path)
    assert "sheet.html" in first["compiled"] and "sheet.css" in first["compiled"]
    second = _html_process(sample_db, tmp_path)
    assert second["compiled"] == []  # every template came from the cache
    assert second["html"] == first["html"]
    # a damaged cache (say a truncated file) is compiled afresh, never a failed sheet
    entries = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert entries
    for entry in entries:
        entry.write_bytes(entry.read_bytes()[:20])
    third = _html_process(sample_db, tmp_path)
    assert "sheet.html" in third["compiled"] and third["html"] == first["html"]
