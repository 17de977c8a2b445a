"""The sheet's two charts as SVG text: the 0.45-power gradation chart and the compaction
plot (measured replicates as markers, predicted curve as a line with its band).

Deterministic output: matplotlib lays the text out with its own bundled DejaVu Sans, and the
SVG keeps the text as text under the family name the report's ``@font-face`` gives those
same files (``font_family``), so WeasyPrint draws it with them and no system font is looked
up; the SVG id salt is fixed and no date is written. (Text as text is also three times
faster to render than glyph paths, and the plot labels can be searched in the PDF.)
matplotlib is imported here only, so the CLI starts without it.
"""

from __future__ import annotations

import io
import math
import re
from typing import TYPE_CHECKING, Any

import numpy as np

from labtool.records import SpecimenCurve

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

POWER = 0.45
"""Exponent of the gradation chart's x axis and of the maximum density line."""

MARKER_POINTS = 40
"""Markers per measured curve on the plot (log-spaced gyrations, plus Ndes and the last
record); residuals use every record."""

# Okabe-Ito colours (distinguishable with colour-vision deficiency) and distinct shapes, so
# replicates are told apart in greyscale print too.
COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")

MPL_FAMILY = "DejaVu Sans"
"""The family matplotlib measures text with (its bundled files, see the font test)."""

RC: dict[RcKeyType, Any] = {
    "svg.fonttype": "none",
    "svg.hashsalt": "labtool-report",
    "font.family": MPL_FAMILY,
    "font.size": 8.0,
    "axes.titlesize": 8.5,
    "axes.labelsize": 8.0,
    "legend.fontsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "axes.linewidth": 0.6,
    "grid.linewidth": 0.4,
    "grid.color": "#d0d0d0",
    "lines.linewidth": 1.2,
    "text.parse_math": False,  # ids such as "$x$" are printed as typed, never as math
    "text.usetex": False,
    "axes.unicode_minus": True,
}


def _svg(fig, font_family: str | None) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    svg = simplify_svg(buf.getvalue())
    if font_family is not None:
        svg = svg.replace(f"font-family: '{MPL_FAMILY}'", f"font-family: '{font_family}'")
    return svg


_SVG_NS = "http://www.w3.org/2000/svg"
_XLINK_HREF = "{http://www.w3.org/1999/xlink}href"
_PATH_TOKEN = re.compile(r"[MLCQz]|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|\S")


def _style(text: str | None) -> dict[str, str]:
    pairs = (part.split(":", 1) for part in (text or "").split(";") if ":" in part)
    return {key.strip(): value.strip() for key, value in pairs}


def _moved(d: str, dx: float, dy: float) -> str | None:
    """Path data ``d`` (matplotlib's absolute M, L, C, Q and z) moved by (dx, dy); None for
    anything else."""
    out, k = [], 0
    for tok in _PATH_TOKEN.findall(d):
        if tok in "MLCQz":
            out.append(tok)
        elif tok[0].isdigit() or tok[0] in "+-.":
            out.append(f"{float(tok) + (dy if k % 2 else dx):.6f}".rstrip("0").rstrip("."))
            k += 1
        else:
            return None
    return " ".join(out)


def simplify_svg(svg: str) -> str:
    """matplotlib's SVG with the same drawing in fewer elements, which WeasyPrint (it draws
    SVG element by element, in Python) renders in about half the time: the groups that only
    carry an id are dissolved into their parent, each marker (a ``<use>`` of a marker
    shape) becomes a path, and the markers of one series, side by side with the same style,
    become one path of many closed shapes (markers are opaque or unfilled, so overlapping
    shapes look the same). Text stays text; the metadata block is dropped."""
    import xml.etree.ElementTree as ET

    ET.register_namespace("", _SVG_NS)
    ET.register_namespace("xlink", "http://www.w3.org/1999/xlink")
    root = ET.fromstring(svg)
    tag = lambda name: f"{{{_SVG_NS}}}{name}"  # noqa: E731
    shapes = {el.get("id"): el for el in root.iter(tag("path")) if el.get("id")}

    markers: set[int] = set()  # the paths made from markers here (ids of the elements)

    def visit(parent):
        kids: list = []
        for el in list(parent):
            if el.tag == tag("metadata"):
                continue
            visit(el)
            if el.tag == tag("g") and set(el.attrib) <= {"id"}:
                kids.extend(list(el))
                continue
            shape = shapes.get((el.get(_XLINK_HREF) or "").lstrip("#")) if el.tag == tag("use") else None
            d = None if shape is None else _moved(shape.get("d", ""), float(el.get("x", 0)), float(el.get("y", 0)))
            if shape is None or d is None:
                kids.append(el)
                continue
            style = {**_style(el.get("style")), **_style(shape.get("style"))}  # the shape's own win
            text = "; ".join(f"{k}: {v}" for k, v in style.items())
            opaque = all(v in ("0", "1") for k, v in style.items() if k.endswith("opacity"))
            prev = kids[-1] if kids else None
            if opaque and prev is not None and id(prev) in markers and prev.get("style") == text:
                prev.set("d", prev.get("d", "") + " " + d)
            else:
                path = ET.Element(tag("path"), {"d": d, "style": text})
                markers.add(id(path))
                kids.append(path)
        parent[:] = kids

    visit(root)
    return ET.tostring(root, encoding="unicode")


def _figure(width_in: float, height_in: float, left_in=0.5, right_in=0.12, bottom_in=0.45, top_in=0.1):
    """A figure with fixed margins in inches (a layout engine would cost a second draw)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width_in, height_in))
    fig.subplots_adjust(left=left_in / width_in, right=1 - right_in / width_in,
                        bottom=bottom_in / height_in, top=1 - top_in / height_in)
    return fig


def warm() -> None:
    """Draw one empty figure: matplotlib loads its fonts and caches (before a fork)."""
    import matplotlib

    with matplotlib.rc_context(RC):
        fig = _figure(1.0, 1.0)
        fig.add_subplot().set_title("x")
        _svg(fig, None)


def _sieve_label(s: float) -> str:
    return f"{s:g}"


def gradation_chart(gradation: dict, mix_sieves, mix_passing, *, width_in=3.7, height_in=3.0,
                    font_family: str | None = None, units: str = "si") -> str:
    """0.45-power chart: the mix gradation, the JMF target if any, the control points and
    the maximum density line from 0 to the maximum size. ``gradation`` is the sheet's
    gradation section; ``units`` 'us' labels the sieves with their US designations."""
    from labtool.report.render import sieve

    import matplotlib

    with matplotlib.rc_context(RC):
        fig = _figure(width_in, height_in, bottom_in=0.62)
        ax = fig.add_subplot()
        max_size = gradation["max_size_mm"]
        x_top = max_size ** POWER * 1.04
        shown = [s for s in mix_sieves if s ** POWER <= x_top]
        ax.plot([0.0, max_size ** POWER], [0.0, 100.0], color="#777777", lw=0.9, ls="--",
                label=f"maximum density line (D = {sieve(max_size, units)})")
        target = [(r["sieve_mm"], r["target_pct"]) for r in gradation["rows"]
                  if r["target_pct"] is not None and r["sieve_mm"] ** POWER <= x_top]
        if target:
            ax.plot([t[0] ** POWER for t in target], [t[1] for t in target], color="#009E73", lw=1.0,
                    ls=":", marker="s", ms=3, mfc="none", label=gradation["target_label"])
        pairs = [(s, p) for s, p in zip(mix_sieves, mix_passing) if s ** POWER <= x_top]
        ax.plot([s ** POWER for s, _ in pairs], [p for _, p in pairs], color="#0072B2", marker="o",
                ms=3.5, label="mix gradation")
        control = gradation.get("control")
        if control:
            first = True
            for pt in control["points"]:
                x = pt["sieve_mm"] ** POWER
                lo, hi = pt["min_pct"], pt["max_pct"]
                kw = {"color": "#D55E00", "label": "control points" if first else None}
                if lo is not None and hi is not None:
                    ax.plot([x, x], [lo, hi], lw=2.2, solid_capstyle="butt", **kw)
                    ax.plot([x - 0.05, x + 0.05, None, x - 0.05, x + 0.05], [lo, lo, None, hi, hi],
                            lw=0.9, color="#D55E00")
                else:
                    ax.plot([x], [hi if lo is None else lo], ls="none", marker="v" if lo is None else "^",
                            ms=5, **kw)
                first = False
        ticks = sorted(set(shown) | ({max_size} if max_size ** POWER <= x_top else set()))
        labels = [_sieve_label(s) for s in ticks] if units != "us" else [sieve(s, "us").removesuffix(" mm") for s in ticks]
        ax.set_xticks([s ** POWER for s in ticks], labels, rotation=90)
        ax.set_xlim(0.0, x_top)
        ax.set_ylim(0.0, 102.0)
        ax.set_yticks(range(0, 101, 10))
        ax.grid(True)
        ax.set_xlabel("sieve size, mm (scale: size^0.45)" if units != "us" else "sieve (scale: opening^0.45)")
        ax.set_ylabel("% passing")
        ax.legend(loc="upper left", frameon=False)
        return _svg(fig, font_family)


def log_n_axis(ax, n_max: float) -> None:
    """A log gyration axis from 1 to ``n_max``, labelled at 1, 2, 5, 10, 20, ... Its minor
    tick marks (2 to 9 times each power of ten, where matplotlib's log axis puts them) are
    drawn as one series of tick-shaped markers that looks the same as matplotlib's own
    minor ticks: each of those is an object with its own lines and label, about a third of
    a compaction plot's drawing time."""
    from matplotlib import rcParams
    from matplotlib.markers import TICKDOWN
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, ScalarFormatter

    ax.set_xscale("log")
    ax.set_xlim(1, n_max)
    ax.xaxis.set_major_locator(FixedLocator([t for t in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000) if t <= n_max]))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    minor = [float(t) for t in ax.xaxis.get_minor_locator()() if 1 <= t <= n_max]
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.plot(minor, [0.0] * len(minor), transform=ax.get_xaxis_transform(), ls="none", marker=TICKDOWN,
            ms=rcParams["xtick.minor.size"], mew=rcParams["xtick.minor.width"], color=rcParams["xtick.color"],
            clip_on=False)


def _marker_positions(n: np.ndarray, ndes: int | None, points: int = MARKER_POINTS) -> np.ndarray:
    """Indices of the records to mark: log-spaced gyrations, Ndes and the last record."""
    pos = n >= 1
    if not pos.any():
        return np.arange(n.size)
    wanted = np.unique(np.round(np.logspace(0, math.log10(max(n[pos].max(), 1)), points)))
    if ndes is not None:
        wanted = np.append(wanted, ndes)
    idx = np.flatnonzero(np.isin(n, wanted))
    return np.unique(np.append(idx, n.size - 1))


def compaction_plot(curves: list[SpecimenCurve], predicted: dict | None, levels: dict,
                    *, linear: bool = False, width_in=7.1, height_in=3.0,
                    font_family: str | None = None, band: dict | None = None) -> str:
    """%Gmm against gyrations: each replicate as markers, the prediction as a line with its
    band, and vertical lines at Nini, Ndes and Nmax. ``levels`` has nini, ndes, nmax.
    ``band`` (a mix of many specimens): their median and 5–95 % envelope, drawn under the
    replicates given in ``curves``."""
    import matplotlib

    with matplotlib.rc_context(RC):
        fig = _figure(width_in, height_in, left_in=0.55, right_in=0.3, top_in=0.2)
        ax = fig.add_subplot()
        ys = []
        n_hi = 1.0
        if band is not None:
            n = band["gyration"]
            keep = n >= (0 if linear else 1)
            lo_pct, hi_pct = band["pct"]
            ax.fill_between(n[keep], band["low"][keep], band["high"][keep], color="#56B4E9", alpha=0.35, lw=0,
                            label=f"{lo_pct:g}–{hi_pct:g} % of {band['n']:,} specimens", zorder=2)
            ax.plot(n[keep], band["median"][keep], color="#0072B2", lw=1.1, ls="--",
                    label=f"median of {band['n']:,} specimens", zorder=2.5)
            ys += [band["low"][keep], band["high"][keep]]
            n_hi = max(n_hi, float(n.max()))
        if predicted is not None:
            n, y = predicted["gyration"], predicted["pct_gmm"]
            keep = n >= (0 if linear else 1)
            lo, hi = predicted["band_low"], predicted["band_high"]
            if lo is not None and hi is not None:
                # the band never sets the y range: a wide band would flatten the curves
                ax.fill_between(n[keep], lo[keep], hi[keep], color="#bbbbbb", alpha=0.6, lw=0,
                                label="95 % prediction interval (held-out error)")
            if predicted.get("uncalibrated"):
                # drawn only when asked for: no calibration has fitted the model to this lab's specimens
                ax.plot(n[keep], y[keep], color="#555555", lw=1.3, ls="--",
                        label="model, uncalibrated (not fitted to this lab's specimens)", zorder=3)
            elif predicted.get("extrapolation"):
                # not earned: drawn dashed and named for what it is (the sheet says why)
                ax.plot(n[keep], y[keep], color="#555555", lw=1.3, ls="--",
                        label="model extrapolation (not validated for this mix)", zorder=3)
            else:
                ax.plot(n[keep], y[keep], color="black", lw=1.4, label="predicted (model)", zorder=3)
            ys.append(y[keep])
            n_hi = max(n_hi, float(n.max()))
        for i, c in enumerate(curves):
            ok = np.isfinite(c.pct_gmm) & (c.gyration >= (0 if linear else 1))
            n, y = c.gyration[ok], c.pct_gmm[ok]
            if n.size == 0:
                continue
            idx = _marker_positions(n, levels.get("ndes"))
            ax.plot(n[idx], y[idx], ls="none", marker=MARKERS[i % len(MARKERS)], ms=3.6, mew=0.8,
                    mfc="none", color=COLOURS[i % len(COLOURS)], label=f"measured {c.id}", zorder=4)
            ys.append(y)
            n_hi = max(n_hi, float(n.max()))
        if not ys:
            ax.text(0.5, 0.5, "no measured or predicted curve", ha="center", va="center",
                    transform=ax.transAxes)
        y_all = np.concatenate(ys) if ys else np.array([80.0, 100.0])
        y_lo = math.floor(float(np.nanmin(y_all)) - 0.5)
        y_hi = math.ceil(max(float(np.nanmax(y_all)), 98.0) + 0.5)
        ax.set_ylim(y_lo, y_hi)
        from matplotlib.ticker import FormatStrFormatter, MaxNLocator
        ax.yaxis.set_major_locator(MaxNLocator(nbins=10, steps=[1, 2, 2.5, 5, 10]))
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        if linear:
            ax.set_xlim(0, n_hi * 1.02)
        else:
            log_n_axis(ax, n_hi * 1.08)
        for key, name in (("nini", "Nini"), ("ndes", "Ndes"), ("nmax", "Nmax")):
            at = levels.get(key)
            if at:
                # labels above the frame, where no data can be hidden under them
                ax.axvline(at, color="#888888", lw=0.7, ls=":", zorder=1)
                ax.text(at, 1.01, f"{name} {at}", transform=ax.get_xaxis_transform(), va="bottom",
                        ha="center", fontsize=6.5, color="#444444")
        if y_hi > 100:
            ax.axhline(100.0, color="#D55E00", lw=0.7, ls="--", zorder=1)
            ax.text(ax.get_xlim()[0], 100.0, " 100 %Gmm (no air voids)", va="bottom", ha="left",
                    fontsize=6.5, color="#D55E00")
        ax.grid(True, which="major")
        ax.set_xlabel("gyrations N" + ("" if linear else " (log scale)"))
        ax.set_ylabel("%Gmm (corrected)")
        # with a band the curves fill the lower right; the upper left stays clear; a plot with
        # nothing labelled (a mix without Gmm has no %Gmm curves) gets no empty legend box
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left" if band is not None else "lower right", frameon=True, framealpha=0.9,
                      edgecolor="#cccccc", ncols=2 if len(curves) > 4 else 1)
        return _svg(fig, font_family)


MARKED_POINTS = 200
"""A control chart marks every point up to this many; beyond, the series is one line."""

CHART_COLOURS = {"point": "#0072B2", "tolerance": "#D55E00", "control": "#555555", "target": "#009E73",
                 "flag": "#C00000", "signal": "#E69F00"}
CHART_COLOUR_NAMES = {"point": "blue", "tolerance": "vermilion", "control": "grey", "target": "green",
                      "flag": "dark red", "signal": "orange"}
"""The names the sheet's caption gives the colours of CHART_COLOURS (same keys)."""


def control_chart(q: dict, *, width_in=7.1, height_in=1.35, font_family: str | None = None) -> str:
    """One quantity of ``labtool qc``: the individuals chart (points in compaction order, centre
    line (the mean), mean ± 3σ control limits, tolerance limits and target) and, beside it, the moving-range
    chart with its limit. Points beyond tolerance are filled red, points in another signal
    orange. The x axis is the specimen's place in the series, labelled with dates."""
    import matplotlib

    with matplotlib.rc_context(RC):
        from matplotlib.figure import Figure
        fig = Figure(figsize=(width_in, height_in))
        ax = fig.add_axes((0.075, 0.25, 0.62, 0.6))
        mx = fig.add_axes((0.79, 0.25, 0.15, 0.6))
        mx.yaxis.tick_right()
        pts = q["points"]
        x = np.arange(len(pts))
        y = np.array([p["value"] for p in pts], dtype=float)
        c, lim = q["control"], q["limits"] or {}
        # up to MARKED_POINTS every point is a marker; beyond, one line (thousands of markers
        # cannot be told apart and make the page slow to draw); flagged points stay marked
        dense = len(pts) > MARKED_POINTS
        ms = 1.8 if dense else 2.6
        if len(pts):
            ax.plot(x, y, color=CHART_COLOURS["point"], lw=0.35 if dense else 0.7, marker=None if dense else "o",
                    ms=ms, mew=0, zorder=3)
        tolerance: set[int] = set()  # indices of the points each kind of flag marks
        other: set[int] = set()
        for fl in q["flags"]:
            (tolerance if fl["rule"] == "beyond tolerance" else other).update(range(fl["first"], fl["last"] + 1))
        other -= tolerance
        for idx, colour, marker in ((sorted(other), CHART_COLOURS["signal"], "o"),
                                    (sorted(tolerance), CHART_COLOURS["flag"], "D")):
            if idx:
                ax.plot(x[idx], y[idx], ls="none", marker=marker, ms=ms + 1.4, color=colour, mew=0, zorder=4)
        span = [v for v in (c.get("lcl"), c.get("ucl"), lim.get("low"), lim.get("high")) if v is not None]
        span += list(y[np.isfinite(y)])
        lo, hi = (min(span), max(span)) if span else (0.0, 1.0)
        pad = (hi - lo) * 0.08 or 0.5 * 10 ** -q["digits"]
        ax.set_ylim(lo - pad, hi + pad)
        labelled: list[float] = []
        for value, colour, style, text in ((c.get("centre"), CHART_COLOURS["control"], "-", "mean"),
                                           (lim.get("target"), CHART_COLOURS["target"], ":", "JMF"),
                                           (lim.get("low"), CHART_COLOURS["tolerance"], "-", "LTL"),
                                           (lim.get("high"), CHART_COLOURS["tolerance"], "-", "UTL"),
                                           (c.get("lcl"), CHART_COLOURS["control"], "--", "−3σ"),
                                           (c.get("ucl"), CHART_COLOURS["control"], "--", "+3σ")):
            if value is None:
                continue
            ax.axhline(value, color=colour, ls=style, lw=0.8, zorder=2)
            # labels closer than a tenth of the axis to one already written would overprint it
            if all(abs(value - v) > (hi - lo + 2 * pad) / 10 for v in labelled):
                labelled.append(value)
                ax.text(1.005, value, f"{text} {value:.{q['digits']}f}", transform=ax.get_yaxis_transform(),
                        va="center", ha="left", fontsize=5.5, color=colour)
        ax.set_xlim(-0.5, max(len(pts), 1) - 0.5)
        if len(pts):
            # at most 6 dates, evenly spaced (rounded linspace put two neighbours side by side)
            ticks = np.arange(0, len(pts), max(1, math.ceil((len(pts) - 1) / 5)))
            ax.set_xticks(ticks, [pts[i]["date"] or "" for i in ticks])
        ax.grid(True, axis="y")
        unit = f" ({q['unit']})" if q["unit"] else ""
        ax.set_title(f"{q['label']}{unit}: individuals, n = {len(pts):,}", loc="left", fontsize=7.5, pad=3)
        mr = np.array([p["moving_range"] if p["moving_range"] is not None else np.nan for p in pts], dtype=float)
        if len(pts) > 1:
            mx.plot(x, mr, color=CHART_COLOURS["point"], lw=0.35 if dense else 0.7, marker=None if dense else "o",
                    ms=ms * 0.8, mew=0)
            for value, style in ((c.get("mr_centre"), "-"), (c.get("mr_ucl"), "--")):
                if value is not None:
                    mx.axhline(value, color=CHART_COLOURS["control"], ls=style, lw=0.8)
            jumps = sorted({fl["last"] for fl in q["flags"] if fl["rule"] == "moving range"})
            if jumps:
                mx.plot(x[jumps], mr[jumps], ls="none", marker="o", ms=ms + 1, color=CHART_COLOURS["signal"], mew=0)
            top = max(np.nanmax(mr), c.get("mr_ucl") or 0)
            mx.set_ylim(0, top * 1.1 or 1)
        mx.set_xlim(-0.5, max(len(pts), 1) - 0.5)
        mx.set_xticks([])
        from matplotlib.ticker import FormatStrFormatter, MaxNLocator
        mx.yaxis.set_major_locator(MaxNLocator(nbins=4))
        mx.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        mx.set_title("moving range", loc="left", fontsize=7.0, pad=3)
        mx.grid(True, axis="y")
        if not len(pts):
            ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
        return _svg(fig, font_family)
