"""The SVG chart writer the sheets' plots are drawn with: where data land on the page (closed
forms of the linear and log scales), round ticks, the font's own widths for the legend, and
that WeasyPrint draws what is written."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from labtool.report import chart
from labtool.report.chart import Chart, marker_path, nice_ticks, text_width, tick_label


def _frame(xlim=(0.0, 10.0), ylim=(0.0, 100.0), log=False):
    c = Chart(4.0, 2.0)
    ax = c.axes(0.5, 0.25, 0.4, 0.1)  # left, right, bottom, top margins in inches
    ax.xlim, ax.ylim = xlim, ylim
    if log:
        ax.xscale = "log"
    return c, ax


# the frame of _frame in points: left 36, top 7.2, width 4 in - 0.75 in, height 2 in - 0.5 in
LEFT, TOP, WIDTH, HEIGHT = 36.0, 7.2, 3.25 * 72, 1.5 * 72


def _circle_centres(svg: str) -> list[tuple[float, float]]:
    """Centres of the circle markers of the SVG (each written as two arcs from its right)."""
    out = []
    for d in re.findall(r'<path d="(M[^"]*A[^"]*)"', svg):
        for x, y, r in re.findall(r"M([-\d.]+) ([-\d.]+)A([\d.]+) ", d):
            out.append((float(x) - float(r), float(y)))
    return out


def test_linear_scale_puts_a_point_where_the_closed_form_says():
    c, ax = _frame()
    ax.plot([2.5], [80.0], ls=None, marker="o", ms=4)
    (x, y), = _circle_centres(c.svg())
    assert x == pytest.approx(LEFT + 0.25 * WIDTH, abs=0.006)
    assert y == pytest.approx(TOP + HEIGHT * (1 - 0.80), abs=0.006)  # SVG y runs down


def test_log_scale_puts_a_point_where_the_closed_form_says():
    c, ax = _frame(xlim=(1.0, 173.0), log=True)
    ax.plot([8.0, 100.0], [50.0, 50.0], ls=None, marker="o", ms=4)
    xs = [x for x, _ in _circle_centres(c.svg())]
    want = [LEFT + math.log10(n) / math.log10(173.0) * WIDTH for n in (8.0, 100.0)]
    assert xs == pytest.approx(want, abs=0.006)


def test_round_ticks():
    # a %Gmm axis from 80 to 99 at most 10 intervals of 1, 2, 2.5 or 5 times a power of ten
    assert nice_ticks(80.0, 99.0, 10) == [80, 82, 84, 86, 88, 90, 92, 94, 96, 98]
    # a moving-range axis up to 1.05 in at most 4 intervals, steps as the control chart's
    assert nice_ticks(0.0, 1.05, 4, (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10)) == [0, 0.3, 0.6, 0.9]
    assert nice_ticks(0.0, 0.0042, 4, (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10)) == [0, 0.0015, 0.003]
    assert nice_ticks(-1.2, 1.2, 5) == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert tick_label(-0.5, 0.5) == "\u22120.5" and tick_label(0.0, 0.5) == "0.0"
    assert tick_label(4.0, 0.25) == "4.00" and tick_label(90.0, 10.0) == "90"


def test_an_automatic_axis_covers_the_data_and_its_reference_lines():
    c = Chart(4.0, 2.0)
    ax = c.axes(0.5, 0.25, 0.4, 0.1)
    ax.plot([5.0, 6.0], [2.0, 3.0])
    ax.axhline(4.0, color="#D55E00")
    (x0, x1), (y0, y1) = ax.limits()
    assert (x0, x1) == pytest.approx((5.0 - 0.05, 6.0 + 0.05))
    assert (y0, y1) == pytest.approx((2.0 - 0.1, 4.0 + 0.1))  # 5 % of the range beyond each end


def test_widths_are_the_bundled_fonts_advances():
    # DejaVu Sans 2.35: "0" advances 1303 and "l" 569 of 2048 units per em
    assert text_width("0", 10.0) == pytest.approx(10.0 * 1303 / 2048)
    assert text_width("l0l", 7.0) == pytest.approx(7.0 * (2 * 569 + 1303) / 2048)


def test_the_legend_box_fits_its_longest_label():
    c, ax = _frame()
    ax.plot([1, 2], [10, 20], label="short")
    ax.plot([1, 2], [30, 40], label="a much longer label of this series")
    ax.legend("upper left")
    box = re.search(r'<rect x="([\d.]+)" y="([\d.]+)" width="([\d.]+)" height="([\d.]+)" rx', c.svg())
    x, y, w, h = map(float, box.groups())
    fs = chart.LEGEND_PT
    assert x == pytest.approx(LEFT + 0.5 * fs, abs=0.006) and y == pytest.approx(TOP + 0.5 * fs, abs=0.006)
    label = text_width("a much longer label of this series", fs)
    assert w == pytest.approx(2 * 0.4 * fs + 2.0 * fs + 0.8 * fs + label, abs=0.01)
    assert h == pytest.approx(2 * 0.4 * fs + 2 * (chart.ASCENT_EM + chart.DESCENT_EM) * fs + 0.5 * fs, abs=0.01)


def test_a_gap_in_the_data_breaks_the_line():
    c, ax = _frame()
    ax.plot([1.0, 2.0, None, 4.0, 5.0], [10.0, 20.0, None, 40.0, np.nan], color="#123456")
    d = re.search(r'<path d="([^"]*)" style="fill: none; stroke: #123456', c.svg()).group(1)
    assert d.count("M") == 1 and d.count("L") == 1  # only the run of two points is a line


def test_text_is_escaped_and_the_document_is_well_formed():
    c, ax = _frame()
    ax.plot([1, 2], [10, 20], label="mix <A> & B")
    ax.legend("lower right")
    ax.xlabel = "N & more"
    svg = c.svg()
    root = ET.fromstring(svg)
    texts = [el.text for el in root.iter("{http://www.w3.org/2000/svg}text")]
    assert "mix <A> & B" in texts and "N & more" in texts
    assert c.svg() == svg  # the same chart, the same bytes


def test_markers_are_their_size_across():
    # a square of side 4 and a triangle 4 wide and high, centred on (10, 20)
    assert marker_path("s", 10, 20, 4) == "M8 18L12 18L12 22L8 22Z"
    assert marker_path("^", 10, 20, 4) == "M10 18L8 22L12 22Z"
    assert marker_path("o", 10, 20, 4) == "M12 20A2 2 0 1 0 8 20A2 2 0 1 0 12 20Z"


def _raster(svg: str) -> np.ndarray:
    """The SVG drawn by WeasyPrint on a page 4 in x 2 in (the chart's size), as grey pixels
    at 100 pixels per inch."""
    import pypdfium2 as pdfium

    from labtool.report.render import _data_uri, _pdf_from_html

    html = ('<html><head><style>@page { size: 4in 2in; margin: 0 } body { margin: 0 }</style></head><body>'
            f'<img style="width: 4in; display: block" src="{_data_uri(svg)}"></body></html>')
    pdf, _ = _pdf_from_html(html, None)
    page = pdfium.PdfDocument(pdf)[0]
    return np.asarray(page.render(scale=100 / 72).to_pil().convert("L"), dtype=int)


def test_weasyprint_draws_a_marker_where_it_was_written():
    c, ax = _frame()
    ax.plot([2.5], [80.0], ls=None, marker="o", ms=10, color="#000000")
    px = _raster(c.svg())
    assert px.shape == (200, 400)
    # the marker's centre in pixels (100 per inch = 100/72 per point)
    cx, cy = round((LEFT + 0.25 * WIDTH) * 100 / 72), round((TOP + 0.2 * HEIGHT) * 100 / 72)
    assert px[cy, cx] < 60  # filled black
    assert px[cy, cx + 12] > 200 and px[cy + 12, cx] > 200  # 10 pt across: 7 px of radius, white beyond


def test_titles_sit_their_pad_above_the_frame_and_inside_the_chart():
    # the design sheet's 2 x 3 panels: 0.18 in (13 pt) above the first row for its titles
    c = Chart(7.3, 4.9)
    frames = c.grid(2, 3, left_in=0.55, right_in=0.12, bottom_in=0.42, top_in=0.18, wspace=0.42, hspace=0.42)
    for i, ax in enumerate(frames):
        ax.plot([5.0, 6.5], [1.0, 2.0])
        ax.set_title(f"panel {i}")
    svg = c.svg()
    for i, ax in enumerate(frames):
        y = float(re.search(rf'<text x="[\d.]+" y="([\d.]+)"[^>]*>panel {i}</text>', svg).group(1))
        assert y == pytest.approx(ax.box[1] - chart.TITLE_PAD_PT, abs=0.006)  # the baseline, 6 pt above
        assert y - chart.ASCENT_EM * chart.TITLE_PT >= 0  # the letters' tops are on the page, not cut off
