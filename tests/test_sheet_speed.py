"""The structural cuts that make a single sheet cheaper to render, each checked by what it
changes: the plots reach WeasyPrint (which draws SVG element by element, in Python) with
few elements, and a sheet process loads no library it does not use."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from labtool.records import SpecimenCurve
from labtool.report import plots
from labtool.report.render import FONT_FAMILY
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


def test_the_compaction_plot_reaches_the_page_in_few_elements():
    """Eight replicates of about 30 markers each: one path per series of markers, one for the
    grid, one for the tick marks (a plotting library's SVG had an element per marker and per
    tick mark, each in its own groups: several times as many for WeasyPrint to draw)."""
    levels = {"nini": 8, "ndes": 100, "nmax": 160}
    svg = plots.compaction_plot(_curves(8), None, levels, font_family=FONT_FAMILY)
    kinds = _elements(svg)
    assert "use" not in kinds and "g" not in kinds
    marker_paths = [d for d in re.findall(r'<path d="([^"]*)"', svg) if d.count("A") >= 2 * 25 or d.count("Z") >= 25]
    assert len(marker_paths) == 8  # one per replicate, each with all its markers
    # 8 marker series + frame, grid, major and minor ticks, 3 level lines, tick and axis
    # labels, the level labels and the legend (box, 8 handles, 8 labels)
    assert len(kinds) <= 90, len(kinds)
    assert all(f"measured R{i}" in svg for i in range(8))


def test_the_log_axis_has_its_minor_tick_marks_at_2_to_9_times_each_power_of_ten():
    from labtool.report.chart import TICK_MINOR_PT, Chart

    chart = Chart(4.0, 2.0)
    ax = chart.axes(0.5, 0.1, 0.4, 0.1)
    plots.log_n_axis(ax, 173)
    ax.plot(np.arange(1, 161), 84 + 6.5 * np.log10(np.arange(1, 161)))
    svg = chart.svg()
    left, width = 0.5 * 72, (4.0 - 0.6) * 72
    minor = re.search(r'<path d="([^"]*)" style="stroke: #000000; stroke-width: 0.6"', svg).group(1)
    xs = [float(x) for x in re.findall(r"M([\d.]+) [\d.]+v" + str(TICK_MINOR_PT).rstrip("0").rstrip("."), minor)]
    # 2..9, 20..90 and 200 is beyond 173
    want = [left + math.log10(m * 10 ** e) / math.log10(173) * width for e in (0, 1) for m in range(2, 10)]
    assert xs == pytest.approx(want, abs=0.006)
    labels = re.findall(r">(\d+)</text>", svg)
    assert labels[:6] == ["1", "2", "5", "10", "20", "50"] and "100" in labels and "200" not in labels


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
loaded = sorted(m for m in sys.modules if m.startswith(("fontTools", "matplotlib")))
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
    assert not [m for m in got["loaded"] if m.startswith("matplotlib")]  # the charts are written directly
    # both still work for WeasyPrint when it needs them, and other imports get the real modules
    assert got["subsetter"] == "fontTools.subset"
    assert got["instancer"] == "fontTools.varLib.instancer"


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
