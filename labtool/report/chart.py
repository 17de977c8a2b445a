"""Line charts as SVG text, written directly: axes (linear or log), lines, markers, filled
bands, reference lines, text and a legend. The sheets' plots are built on it.

Why not a plotting library: a sheet's charts are a few simple line charts, and importing
matplotlib and drawing them through it took a third of a single sheet's time (about a second
on the 2-core machine; docs/report.md). Written here, a chart costs milliseconds and reaches
WeasyPrint (which draws SVG element by element, in Python) as few elements: one path per
series of markers, one for the grid, one for the tick marks.

Geometry follows the conventions of a usual scientific plot (those of matplotlib, whose look
the sheets had): sizes in points (1/72 in), the SVG's user unit; tick marks outside the frame
(major 3.5 pt, minor 2 pt), tick labels 3.5 pt beyond them, axis labels 4 pt beyond the tick
labels, a title 6 pt above the frame; dashes scale with the line width. Text stays text in
the family the caller names (the sheet's ``@font-face`` of the bundled DejaVu Sans) and is
measured with that font's advance widths, so a legend box fits its labels. The output is
deterministic: the same chart gives the same bytes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from html import escape
from typing import Any, Sequence

import numpy as np

PT_PER_IN = 72.0
DEFAULT_FAMILY = "DejaVu Sans"
"""The family written when the caller names none (a viewer outside the sheet)."""

# DejaVu Sans vertical metrics, in em: the ascent of "l" and the descent of "p", which set
# where text sits against its anchor (the same for every label, whatever its letters)
ASCENT_EM = 1556 / 2048
DESCENT_EM = 426 / 2048

DASHES: dict[str, tuple[float, ...] | None] = {"-": None, "--": (3.7, 1.6), ":": (1.0, 1.65), "-.": (6.4, 1.6, 1.0, 1.6)}
"""Dash patterns as multiples of the line width."""

TICK_MAJOR_PT, TICK_MINOR_PT = 3.5, 2.0
TICK_MAJOR_WIDTH_PT, TICK_MINOR_WIDTH_PT = 0.8, 0.6
TICK_PAD_PT = 3.5
LABEL_PAD_PT = 4.0
TITLE_PAD_PT = 6.0
FRAME_WIDTH_PT = 0.6
GRID_COLOUR, GRID_WIDTH_PT = "#d0d0d0", 0.4
TICK_LABEL_PT, AXIS_LABEL_PT, TITLE_PT, TEXT_PT, LEGEND_PT = 7.0, 8.0, 8.5, 8.0, 7.0
MARGIN = 0.05
"""Fraction of the data range added on each side of an axis whose limits are not set."""

# legend spacing, in multiples of its font size
LEGEND = {"border": 0.4, "spacing": 0.5, "handle": 2.0, "handle_height": 0.7, "handle_pad": 0.8,
          "axes_pad": 0.5, "column_gap": 2.0}


@functools.cache
def _advances() -> tuple[dict[int, float], float]:
    """Advance width of each character of the bundled DejaVu Sans, in em (and that of a
    character the font lacks)."""
    from fontTools.ttLib import TTFont

    from labtool.report.render import font_dir

    font = TTFont(font_dir() / "DejaVuSans.ttf", lazy=True)
    per_em = font["head"].unitsPerEm
    metrics = font["hmtx"].metrics
    widths = {code: metrics[name][0] / per_em for code, name in font.getBestCmap().items()}
    return widths, metrics[".notdef"][0] / per_em


def text_width(text: str, size_pt: float) -> float:
    """Width of ``text`` set in DejaVu Sans at ``size_pt``, in points."""
    widths, missing = _advances()
    return size_pt * sum(widths.get(ord(ch), missing) for ch in text)


def _num(v: float) -> str:
    """A coordinate as short text (0.01 pt is far below what a page shows)."""
    s = f"{v:.2f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def nice_ticks(lo: float, hi: float, max_ticks: int, steps: Sequence[float] = (1, 2, 2.5, 5, 10)) -> list[float]:
    """Round tick values inside [lo, hi]: the smallest step of ``steps`` times a power of ten
    that needs at most ``max_ticks`` intervals."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / max(max_ticks, 1)
    scale = 10.0 ** math.floor(math.log10(raw))
    step = next((s * scale for s in steps if s * scale >= raw * (1 - 1e-9)), 10 * scale)
    first = math.ceil(lo / step - 1e-9)
    ticks = []
    k = first
    while k * step <= hi + step * 1e-9:
        ticks.append(round(k * step, 12))
        k += 1
    return ticks


def tick_label(value: float, step: float | None) -> str:
    """A tick value with as many decimals as the step between ticks needs (none for whole
    steps), with a true minus sign."""
    if step is None or step <= 0:
        text = f"{value:g}"
    else:
        decimals = max(0, -math.floor(math.log10(step) + 1e-9))
        if abs(round(step * 10 ** decimals) - step * 10 ** decimals) > 1e-6:
            decimals += 1  # a step such as 2.5 or 0.25 needs one more
        text = f"{value:.{decimals}f}"
    if text.startswith("-") and float(text) == 0:
        text = text[1:]
    return text.replace("-", "\u2212")


def marker_path(marker: str, x: float, y: float, size_pt: float) -> str:
    """Path data of one marker centred at (x, y) (SVG points, y down), ``size_pt`` across."""
    r = size_pt / 2
    if marker == "o" or marker == ".":
        r = r if marker == "o" else r / 2
        return (f"M{_num(x + r)} {_num(y)}A{_num(r)} {_num(r)} 0 1 0 {_num(x - r)} {_num(y)}"
                f"A{_num(r)} {_num(r)} 0 1 0 {_num(x + r)} {_num(y)}Z")
    if marker in ("_tickdown", "_tickright"):  # a tick mark: a line from the point, size long
        return f"M{_num(x)} {_num(y)}L{_num(x)} {_num(y + size_pt)}" if marker == "_tickdown" else \
            f"M{_num(x)} {_num(y)}L{_num(x + size_pt)} {_num(y)}"
    shapes: dict[str, list[tuple[float, float]]] = {
        "s": [(-1, -1), (1, -1), (1, 1), (-1, 1)],
        "^": [(0, -1), (-1, 1), (1, 1)],
        "v": [(0, 1), (-1, -1), (1, -1)],
        "D": [(0, -math.sqrt(2)), (math.sqrt(2), 0), (0, math.sqrt(2)), (-math.sqrt(2), 0)],  # a square on its corner
        "P": [(-1 / 3, -1), (1 / 3, -1), (1 / 3, -1 / 3), (1, -1 / 3), (1, 1 / 3), (1 / 3, 1 / 3), (1 / 3, 1),
              (-1 / 3, 1), (-1 / 3, 1 / 3), (-1, 1 / 3), (-1, -1 / 3), (-1 / 3, -1 / 3)],
        "X": [(-1, -2 / 3), (-2 / 3, -1), (0, -1 / 3), (2 / 3, -1), (1, -2 / 3), (1 / 3, 0), (1, 2 / 3),
              (2 / 3, 1), (0, 1 / 3), (-2 / 3, 1), (-1, 2 / 3), (-1 / 3, 0)],
        "*": [(math.sin(k * math.pi / 5) * (1 if k % 2 == 0 else 0.382),
               -math.cos(k * math.pi / 5) * (1 if k % 2 == 0 else 0.382)) for k in range(10)],
    }
    pts = shapes[marker]
    return "M" + "L".join(f"{_num(x + px * r)} {_num(y + py * r)}" for px, py in pts) + "Z"


def _style(**props: Any) -> str:
    return "; ".join(f"{k.replace('_', '-')}: {v}" for k, v in props.items() if v is not None)


def _line_style(color: str, width: float, ls: str, cap: str | None = None) -> str:
    """A stroke: solid lines end square (half the width beyond the end point), dashes butt."""
    dash = DASHES[ls]
    return _style(fill="none", stroke=color, stroke_width=_num(width),
                  stroke_dasharray=None if dash is None else ",".join(_num(d * width) for d in dash),
                  stroke_linecap=cap or ("square" if dash is None else "butt"), stroke_linejoin="round")


@dataclass
class _Series:
    kind: str  # 'line' (with or without markers) or 'fill'
    x: np.ndarray
    y: np.ndarray
    y2: np.ndarray | None = None
    color: str = "#000000"
    lw: float = 1.2
    ls: str | None = "-"
    marker: str | None = None
    ms: float = 6.0
    mew: float = 1.0
    mfc: str | None = None
    alpha: float = 1.0
    label: str | None = None
    zorder: float = 2.0
    cap: str | None = None


@dataclass
class _Text:
    x: float
    y: float
    text: str
    coords: tuple[str, str]
    ha: str
    va: str
    size: float
    color: str
    rotation: float
    zorder: float = 3.0


@dataclass
class Axes:
    """One plotting frame of a :class:`Chart`, ``box`` = (left, top, width, height) in points."""

    box: tuple[float, float, float, float]
    xscale: str = "linear"
    xlim: tuple[float, float] | None = None
    ylim: tuple[float, float] | None = None
    xticks: list[float] | None = None
    xtick_labels: list[str] | None = None
    xtick_vertical: bool = False
    """x tick labels turned to read upwards (long labels side by side)."""
    yticks: list[float] | None = None
    yformat: str | None = None
    y_steps: Sequence[float] = (1, 2, 2.5, 5, 10)
    y_max_ticks: int | None = None
    x_minor: list[float] = field(default_factory=list)
    y_side: str = "left"
    grid_axes: str = ""
    title: tuple[str, float, float] | None = None
    xlabel: str | None = None
    ylabel: str | None = None
    legend_spec: dict | None = None
    series: list[_Series] = field(default_factory=list)
    texts: list[_Text] = field(default_factory=list)
    hlines: list[tuple[float, str, float, str, float]] = field(default_factory=list)
    vlines: list[tuple[float, str, float, str, float]] = field(default_factory=list)
    _lims: tuple[tuple[float, float], tuple[float, float]] = field(init=False, default=((0.0, 1.0), (0.0, 1.0)))

    # ---- what a chart draws ------------------------------------------------------------

    def plot(self, x, y, *, color: str = "#000000", lw: float = 1.2, ls: str | None = "-", marker: str | None = None,
             ms: float = 6.0, mew: float = 1.0, mfc: str | None = None, label: str | None = None,
             zorder: float = 2.0, butt: bool = False) -> None:
        """A line through (x, y) (``ls`` None: markers only), ``lw`` points wide; a NaN or None
        breaks the line. Markers are ``ms`` points across with edges ``mew`` points wide,
        filled with ``mfc`` ('none': open; default the line's colour); ``butt`` ends a solid
        line at its end points."""
        self.series.append(_Series("line", _array(x), _array(y), color=color, lw=lw, ls=ls, marker=marker, ms=ms,
                                   mew=mew, mfc=mfc, label=label, zorder=zorder, cap="butt" if butt else None))

    def fill_between(self, x, low, high, *, color: str, alpha: float = 1.0, label: str | None = None,
                     zorder: float = 1.0) -> None:
        """The area between two curves over the same x."""
        self.series.append(_Series("fill", _array(x), _array(low), _array(high), color=color, alpha=alpha,
                                   label=label, zorder=zorder))

    def axhline(self, y: float, *, color: str, lw: float = 0.8, ls: str = "-", zorder: float = 2.0) -> None:
        """A horizontal line across the frame at ``y`` (data); it counts in the automatic y range."""
        self.hlines.append((float(y), color, lw, ls, zorder))

    def axvline(self, x: float, *, color: str, lw: float = 0.8, ls: str = "-", zorder: float = 2.0) -> None:
        """A vertical line across the frame at ``x`` (data)."""
        self.vlines.append((float(x), color, lw, ls, zorder))

    def text(self, x: float, y: float, text: str, *, coords: tuple[str, str] = ("data", "data"), ha: str = "left",
             va: str = "baseline", size: float = TEXT_PT, color: str = "#000000", rotation: float = 0.0) -> None:
        """Text at (x, y); each coordinate in 'data' or 'axes' (0 to 1 across the frame);
        ``ha`` left/center/right and ``va`` top/center/baseline/bottom place its box."""
        self.texts.append(_Text(x, y, text, coords, ha, va, size, color, rotation))

    def grid(self, axis: str = "both") -> None:
        """Grid lines at the major ticks of 'x', 'y' or 'both' axes."""
        self.grid_axes = "xy" if axis == "both" else axis

    def set_title(self, text: str, *, size: float = TITLE_PT, pad: float = TITLE_PAD_PT) -> None:
        """A title above the frame, at its left edge, its baseline ``pad`` points above it."""
        self.title = (text, size, pad)

    def legend(self, loc: str, *, frameon: bool = True, framealpha: float = 0.8, edgecolor: str = "#cccccc",
               ncols: int = 1, fontsize: float = LEGEND_PT) -> None:
        """A legend of the labelled series, in the order drawn, in a corner of the frame
        ('upper left', 'lower left', 'lower right', 'upper right')."""
        self.legend_spec = {"loc": loc, "frameon": frameon, "framealpha": framealpha, "edgecolor": edgecolor,
                            "ncols": ncols, "fontsize": fontsize}

    def labelled(self) -> list[_Series]:
        return [s for s in self.series if s.label]

    # ---- transforms --------------------------------------------------------------------

    def _fx(self, v):
        return np.log10(v) if self.xscale == "log" else v

    def limits(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(xlim, ylim): as set, or the data range with :data:`MARGIN` on each side."""
        def auto(values: list[np.ndarray], log: bool) -> tuple[float, float]:
            v = np.concatenate([a[np.isfinite(a)] for a in values]) if values else np.array([])
            if log:
                v = np.log10(v[v > 0])
            if not v.size:
                return (1.0, 10.0) if log else (0.0, 1.0)
            lo, hi = float(v.min()), float(v.max())
            if hi == lo:
                lo, hi = lo - 0.5, hi + 0.5
            pad = MARGIN * (hi - lo)
            lo, hi = lo - pad, hi + pad
            return (10 ** lo, 10 ** hi) if log else (lo, hi)

        xlim = self.xlim or auto([s.x for s in self.series] + [np.array([v[0] for v in self.vlines])],
                                 self.xscale == "log")
        ylim = self.ylim or auto([s.y for s in self.series] + [s.y2 for s in self.series if s.y2 is not None]
                                 + [np.array([h[0] for h in self.hlines])], False)
        return xlim, ylim

    def to_pt(self, x, y, coords=("data", "data")):
        """Data (or axes-fraction) coordinates to SVG points."""
        left, top, width, height = self.box
        (x0, x1), (y0, y1) = self._lims
        if coords[0] == "axes":
            px = left + np.asarray(x, dtype=float) * width
        else:
            f0, f1 = self._fx(x0), self._fx(x1)
            with np.errstate(divide="ignore", invalid="ignore"):
                px = left + (self._fx(np.asarray(x, dtype=float)) - f0) / (f1 - f0) * width
        if coords[1] == "axes":
            py = top + height - np.asarray(y, dtype=float) * height
        else:
            py = top + height - (np.asarray(y, dtype=float) - y0) / (y1 - y0) * height
        return px, py

    # ---- SVG ---------------------------------------------------------------------------

    def _ticks(self):
        (x0, x1), (y0, y1) = self._lims
        left, top, width, height = self.box
        if self.xticks is not None:
            xt = list(self.xticks)
            xl = self.xtick_labels if self.xtick_labels is not None else [f"{v:g}" for v in xt]
        else:
            xt = nice_ticks(x0, x1, max(1, min(9, int(width // (TICK_LABEL_PT * 3)))))
            step = xt[1] - xt[0] if len(xt) > 1 else None
            xl = [tick_label(v, step) for v in xt]
        if self.yticks is not None:
            yt = list(self.yticks)
            yl = [f"{v:g}" for v in yt]
        else:
            yt = nice_ticks(y0, y1, self.y_max_ticks or max(1, min(9, int(height // (TICK_LABEL_PT * 2)))),
                            self.y_steps)
            step = yt[1] - yt[0] if len(yt) > 1 else None
            yl = [(self.yformat % v).replace("-", "\u2212") if self.yformat else tick_label(v, step) for v in yt]
        lo_x, hi_x = min(x0, x1), max(x0, x1)
        keep_x = [(v, s) for v, s in zip(xt, xl) if lo_x - 1e-9 * abs(hi_x - lo_x) <= v <= hi_x + 1e-9 * abs(hi_x - lo_x)]
        keep_y = [(v, s) for v, s in zip(yt, yl) if y0 - 1e-9 * (y1 - y0) <= v <= y1 + 1e-9 * (y1 - y0)]
        return keep_x, keep_y

    def svg(self, out: list[tuple[float, str]], clip_id: str, family: str) -> None:
        """Append (zorder, element) pairs of this frame to ``out``."""
        self._lims = self.limits()
        left, top, width, height = self.box
        right, bottom = left + width, top + height
        clip = f' clip-path="url(#{clip_id})"'
        out.append((-1.0, f'<clipPath id="{clip_id}"><rect x="{_num(left)}" y="{_num(top)}" '
                          f'width="{_num(width)}" height="{_num(height)}"/></clipPath>'))
        out.append((0.0, f'<rect x="{_num(left)}" y="{_num(top)}" width="{_num(width)}" height="{_num(height)}" '
                         'style="fill: #ffffff"/>'))
        xt, yt = self._ticks()
        xs = [float(self.to_pt(v, 0)[0]) for v, _ in xt]
        ys = [float(self.to_pt(0, v)[1]) for v, _ in yt]
        # grid and tick marks (below the data, as the frame's axis is), the frame above it
        grid = []
        if "x" in self.grid_axes:
            grid += [f"M{_num(x)} {_num(top)}V{_num(bottom)}" for x in xs]
        if "y" in self.grid_axes:
            grid += [f"M{_num(left)} {_num(y)}H{_num(right)}" for y in ys]
        if grid:
            out.append((1.5, f'<path d="{"".join(grid)}" style="{_line_style(GRID_COLOUR, GRID_WIDTH_PT, "-")}; '
                             'stroke-linecap: butt"/>'))
        y_edge = left if self.y_side == "left" else right
        sign = -1 if self.y_side == "left" else 1
        major = [f"M{_num(x)} {_num(bottom)}v{_num(TICK_MAJOR_PT)}" for x in xs]
        major += [f"M{_num(y_edge)} {_num(y)}h{_num(sign * TICK_MAJOR_PT)}" for y in ys]
        if major:
            out.append((1.5, f'<path d="{"".join(major)}" style="stroke: #000000; stroke-width: '
                             f'{_num(TICK_MAJOR_WIDTH_PT)}"/>'))
        (x0, x1), _ = self._lims
        minor = [float(self.to_pt(v, 0)[0]) for v in self.x_minor if min(x0, x1) <= v <= max(x0, x1)]
        if minor:
            d = "".join(f"M{_num(x)} {_num(bottom)}v{_num(TICK_MINOR_PT)}" for x in minor)
            out.append((1.5, f'<path d="{d}" style="stroke: #000000; stroke-width: {_num(TICK_MINOR_WIDTH_PT)}"/>'))
        label_depth = 0.0  # how far below the frame the x tick labels reach
        for x, (_, text) in zip(xs, xt):
            y = bottom + TICK_MAJOR_PT + TICK_PAD_PT
            if self.xtick_vertical:
                label_depth = max(label_depth, text_width(text, TICK_LABEL_PT))
                out.append((3.0, _text_el(x + (ASCENT_EM - DESCENT_EM) / 2 * TICK_LABEL_PT, y, text, TICK_LABEL_PT,
                                          "end", "#000000", family, rotation=-90)))
            else:
                label_depth = (ASCENT_EM + DESCENT_EM) * TICK_LABEL_PT
                out.append((3.0, _text_el(x, y + ASCENT_EM * TICK_LABEL_PT, text, TICK_LABEL_PT, "middle", "#000000",
                                          family)))
        label_width = 0.0
        for y, (_, text) in zip(ys, yt):
            label_width = max(label_width, text_width(text, TICK_LABEL_PT))
            x = y_edge + sign * (TICK_MAJOR_PT + TICK_PAD_PT)
            out.append((3.0, _text_el(x, y + (ASCENT_EM - DESCENT_EM) / 2 * TICK_LABEL_PT, text, TICK_LABEL_PT,
                                      "end" if sign < 0 else "start", "#000000", family)))
        if self.xlabel:
            y = bottom + TICK_MAJOR_PT + TICK_PAD_PT + label_depth + LABEL_PAD_PT + ASCENT_EM * AXIS_LABEL_PT
            out.append((3.0, _text_el(left + width / 2, y, self.xlabel, AXIS_LABEL_PT, "middle", "#000000", family)))
        if self.ylabel:
            x = left - TICK_MAJOR_PT - TICK_PAD_PT - label_width - LABEL_PAD_PT - DESCENT_EM * AXIS_LABEL_PT
            out.append((3.0, _text_el(x, top + height / 2, self.ylabel, AXIS_LABEL_PT, "middle", "#000000", family,
                                      rotation=-90)))
        if self.title:
            text, size, pad = self.title
            out.append((3.0, _text_el(left, top - pad, text, size, "start", "#000000", family)))  # baseline pad above
        for y, color, lw, ls, z in self.hlines:
            py = float(self.to_pt(0, y)[1])
            out.append((z, f'<path d="M{_num(left)} {_num(py)}H{_num(right)}" style="{_line_style(color, lw, ls)}"{clip}/>'))
        for x, color, lw, ls, z in self.vlines:
            px = float(self.to_pt(x, 0)[0])
            out.append((z, f'<path d="M{_num(px)} {_num(top)}V{_num(bottom)}" style="{_line_style(color, lw, ls)}"{clip}/>'))
        for s in self.series:
            for el in self._series_svg(s):
                out.append((s.zorder, el + clip + "/>"))
        for t in self.texts:
            px, py = self.to_pt(t.x, t.y, t.coords)
            out.append((t.zorder, _placed_text(float(px), float(py), t, family)))
        out.append((2.5, f'<rect x="{_num(left)}" y="{_num(top)}" width="{_num(width)}" height="{_num(height)}" '
                         f'style="fill: none; stroke: #000000; stroke-width: {_num(FRAME_WIDTH_PT)}; '
                         'stroke-linejoin: miter"/>'))
        if self.legend_spec and self.labelled():
            out.extend((5.0, el) for el in self._legend_svg(family))

    def _series_svg(self, s: _Series) -> list[str]:
        """The elements of one series, each open (without its closing '/>')."""
        px, py = self.to_pt(s.x, s.y)
        ok = np.isfinite(px) & np.isfinite(py)
        if s.kind == "fill":
            assert s.y2 is not None
            _, py2 = self.to_pt(s.x, s.y2)
            ok &= np.isfinite(py2)
            d = "".join(
                "M" + "L".join(f"{_num(a)} {_num(b)}" for a, b in zip(px[run], py[run]))
                + "L" + "L".join(f"{_num(a)} {_num(b)}" for a, b in zip(px[run][::-1], py2[run][::-1])) + "Z"
                for run in _runs(ok))
            return [f'<path d="{d}" style="{_style(fill=s.color, fill_opacity=_num(s.alpha) if s.alpha < 1 else None, stroke="none")}"'] if d else []
        out = []
        if s.ls is not None:
            d = "".join("M" + "L".join(f"{_num(a)} {_num(b)}" for a, b in zip(px[run], py[run]))
                        for run in _runs(ok) if run.size > 1)
            if d:
                out.append(f'<path d="{d}" style="{_line_style(s.color, s.lw, s.ls, s.cap)}"')
        if s.marker is not None and ok.any():
            d = "".join(marker_path(s.marker, a, b, s.ms) for a, b in zip(px[ok], py[ok]))
            out.append(f'<path d="{d}" style="{_marker_style(s)}"')
        return out

    def _legend_svg(self, family: str) -> list[str]:
        spec = self.legend_spec
        assert spec is not None
        fs = spec["fontsize"]
        entries = self.labelled()
        ncols = max(1, min(spec["ncols"], len(entries)))
        per_col = math.ceil(len(entries) / ncols)
        columns = [entries[i * per_col:(i + 1) * per_col] for i in range(ncols)]
        columns = [c for c in columns if c]
        row_h = (ASCENT_EM + DESCENT_EM) * fs
        handle, pad, gap = LEGEND["handle"] * fs, LEGEND["handle_pad"] * fs, LEGEND["column_gap"] * fs
        col_w = [handle + pad + max(text_width(s.label or "", fs) for s in col) for col in columns]
        width = 2 * LEGEND["border"] * fs + sum(col_w) + gap * (len(columns) - 1)
        rows = max(len(c) for c in columns)
        height = 2 * LEGEND["border"] * fs + rows * row_h + (rows - 1) * LEGEND["spacing"] * fs
        left, top, w, h = self.box
        inset = LEGEND["axes_pad"] * fs
        x0 = left + inset if "left" in spec["loc"] else left + w - inset - width
        y0 = top + inset if "upper" in spec["loc"] else top + h - inset - height
        els = []
        if spec["frameon"]:
            els.append(f'<rect x="{_num(x0)}" y="{_num(y0)}" width="{_num(width)}" height="{_num(height)}" '
                       f'rx="{_num(0.2 * fs)}" style="{_style(fill="#ffffff", fill_opacity=_num(spec["framealpha"]), stroke=spec["edgecolor"], stroke_width="0.8")}"/>')
        cx = x0 + LEGEND["border"] * fs
        for col, cw in zip(columns, col_w):
            for i, s in enumerate(col):
                mid = y0 + LEGEND["border"] * fs + i * (row_h + LEGEND["spacing"] * fs) + row_h / 2
                if s.kind == "fill":
                    hh = LEGEND["handle_height"] * fs
                    els.append(f'<rect x="{_num(cx)}" y="{_num(mid - hh / 2)}" width="{_num(handle)}" height="{_num(hh)}" '
                               f'style="{_style(fill=s.color, fill_opacity=_num(s.alpha) if s.alpha < 1 else None)}"/>')
                else:
                    if s.ls is not None:
                        els.append(f'<path d="M{_num(cx)} {_num(mid)}H{_num(cx + handle)}" '
                                   f'style="{_line_style(s.color, s.lw, s.ls)}"/>')
                    if s.marker is not None:
                        els.append(f'<path d="{marker_path(s.marker, cx + handle / 2, mid, s.ms)}" '
                                   f'style="{_marker_style(s)}"/>')
                els.append(_text_el(cx + handle + pad, mid + (ASCENT_EM - DESCENT_EM) / 2 * fs, s.label or "", fs,
                                    "start", "#000000", family))
            cx += cw + gap
        return els


def _marker_style(s: _Series) -> str:
    face = s.color if s.mfc is None else s.mfc
    if s.marker in ("_tickdown", "_tickright"):
        face = "none"
    return _style(fill=face, stroke=s.color if s.mew > 0 else "none", stroke_width=_num(s.mew) if s.mew > 0 else None,
                  stroke_linejoin="miter")


def _array(v) -> np.ndarray:
    return np.array([np.nan if a is None else a for a in v], dtype=float) if isinstance(v, list) else \
        np.asarray(v, dtype=float)


def _runs(ok: np.ndarray) -> list[np.ndarray]:
    """Index runs of consecutive True values."""
    idx = np.flatnonzero(ok)
    if not idx.size:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def _text_el(x: float, y: float, text: str, size: float, anchor: str, color: str, family: str,
             rotation: float = 0.0) -> str:
    turn = f' transform="rotate({_num(rotation)} {_num(x)} {_num(y)})"' if rotation else ""
    return (f'<text x="{_num(x)}" y="{_num(y)}"{turn} style="font-size: {_num(size)}px; font-family: \'{family}\'; '
            f'text-anchor: {anchor}; fill: {color}">{escape(text, quote=False)}</text>')


def _placed_text(px: float, py: float, t: _Text, family: str) -> str:
    """A :class:`_Text` with its box placed by ``ha`` and ``va``."""
    anchor = {"left": "start", "center": "middle", "right": "end"}[t.ha]
    text = t.text
    if text.startswith(" "):  # SVG collapses leading spaces: shift the text by their width
        lead = len(text) - len(text.lstrip(" "))
        px += text_width(" " * lead, t.size) * (1 if anchor == "start" else 0)
        text = text.lstrip(" ")
    baseline = {"top": ASCENT_EM, "center": (ASCENT_EM - DESCENT_EM) / 2, "baseline": 0.0, "bottom": -DESCENT_EM}[t.va]
    return _text_el(px, py + baseline * t.size, text, t.size, anchor, t.color, family, t.rotation)


class Chart:
    """An SVG canvas ``width_in`` x ``height_in`` with any number of :class:`Axes`."""

    def __init__(self, width_in: float, height_in: float, font_family: str | None = None):
        self.width, self.height = width_in * PT_PER_IN, height_in * PT_PER_IN
        self.family = font_family or DEFAULT_FAMILY
        self.frames: list[Axes] = []

    def axes(self, left_in: float, right_in: float, bottom_in: float, top_in: float) -> Axes:
        """A frame with these margins to the chart's edges, in inches."""
        return self.axes_at(left_in * PT_PER_IN, top_in * PT_PER_IN, self.width - (left_in + right_in) * PT_PER_IN,
                            self.height - (top_in + bottom_in) * PT_PER_IN)

    def axes_at(self, left: float, top: float, width: float, height: float) -> Axes:
        """A frame at (left, top), ``width`` x ``height``, in points."""
        ax = Axes((left, top, width, height))
        self.frames.append(ax)
        return ax

    def grid(self, rows: int, cols: int, *, left_in: float, right_in: float, bottom_in: float, top_in: float,
             wspace: float, hspace: float) -> list[Axes]:
        """``rows`` x ``cols`` frames inside these margins, row by row; the gaps between them
        are ``wspace`` and ``hspace`` times a frame's width and height."""
        w_all = self.width - (left_in + right_in) * PT_PER_IN
        h_all = self.height - (top_in + bottom_in) * PT_PER_IN
        w = w_all / (cols + wspace * (cols - 1))
        h = h_all / (rows + hspace * (rows - 1))
        return [self.axes_at(left_in * PT_PER_IN + c * w * (1 + wspace), top_in * PT_PER_IN + r * h * (1 + hspace), w, h)
                for r in range(rows) for c in range(cols)]

    def svg(self) -> str:
        """The chart as a standalone SVG document."""
        parts: list[tuple[float, str]] = []
        for i, ax in enumerate(self.frames):
            frame: list[tuple[float, str]] = []
            ax.svg(frame, f"frame{i + 1}", self.family)
            # a stable sort: within one z-order, elements keep the order they were drawn in
            parts.extend(sorted(frame, key=lambda p: p[0]))
        defs = [el for z, el in parts if z < 0]
        body = [el for z, el in parts if z >= 0]
        return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{_num(self.width)}pt" height="{_num(self.height)}pt" '
                f'viewBox="0 0 {_num(self.width)} {_num(self.height)}" version="1.1">'
                f'<defs>{"".join(defs)}</defs>'
                f'<rect width="{_num(self.width)}" height="{_num(self.height)}" style="fill: #ffffff"/>'
                + "".join(body) + "</svg>")
