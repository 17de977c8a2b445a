"""The sheet's charts as SVG text: the 0.45-power gradation chart, the compaction plot
(measured replicates as markers, predicted curve as a line with its band) and the control
charts of a production report, drawn with :mod:`labtool.report.chart`.

Text stays text in the family the sheet's ``@font-face`` gives the bundled DejaVu Sans
(``font_family``), so WeasyPrint draws it with those files and no system font is looked up,
and the plot labels can be searched in the PDF. No date or random id is written: the same
sheet gives the same bytes.
"""

from __future__ import annotations

import math

import numpy as np

from labtool.records import SpecimenCurve
from labtool.report.chart import Axes, Chart

POWER = 0.45
"""Exponent of the gradation chart's x axis and of the maximum density line."""

MARKER_POINTS = 40
"""Markers per measured curve on the plot (log-spaced gyrations, plus Ndes and the last
record); residuals use every record."""

# Okabe-Ito colours (distinguishable with colour-vision deficiency) and distinct shapes, so
# replicates are told apart in greyscale print too.
COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def _sieve_label(s: float) -> str:
    return f"{s:g}"


def gradation_chart(gradation: dict, mix_sieves, mix_passing, *, width_in=3.7, height_in=3.0,
                    font_family: str | None = None, units: str = "si") -> str:
    """0.45-power chart: the mix gradation, the JMF target if any, the control points and
    the maximum density line from 0 to the maximum size. ``gradation`` is the sheet's
    gradation section; ``units`` 'us' labels the sieves with their US designations."""
    from labtool.report.render import sieve

    chart = Chart(width_in, height_in, font_family)
    ax = chart.axes(0.5, 0.12, 0.62, 0.1)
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
            label = "control points" if first else None
            if lo is not None and hi is not None:
                ax.plot([x, x], [lo, hi], lw=2.2, color="#D55E00", label=label, butt=True)
                ax.plot([x - 0.05, x + 0.05, None, x - 0.05, x + 0.05], [lo, lo, None, hi, hi],
                        lw=0.9, color="#D55E00")
            else:
                ax.plot([x], [hi if lo is None else lo], ls=None, marker="v" if lo is None else "^",
                        ms=5, color="#D55E00", label=label)
            first = False
    ticks = sorted(set(shown) | ({max_size} if max_size ** POWER <= x_top else set()))
    labels = [_sieve_label(s) for s in ticks] if units != "us" else [sieve(s, "us").removesuffix(" mm") for s in ticks]
    ax.xticks, ax.xtick_labels, ax.xtick_vertical = [s ** POWER for s in ticks], labels, True
    ax.xlim, ax.ylim = (0.0, x_top), (0.0, 102.0)
    ax.yticks = list(range(0, 101, 10))
    ax.grid()
    ax.xlabel = "sieve size, mm (scale: size^0.45)" if units != "us" else "sieve (scale: opening^0.45)"
    ax.ylabel = "% passing"
    ax.legend("upper left", frameon=False)
    return chart.svg()


LOG_N_TICKS = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
"""Labelled gyrations of a log N axis."""


def log_n_axis(ax: Axes, n_max: float) -> None:
    """A log gyration axis from 1 to ``n_max``, labelled at 1, 2, 5, 10, 20, ..., with minor
    tick marks at 2 to 9 times each power of ten."""
    ax.xscale = "log"
    ax.xlim = (1.0, n_max)
    ax.xticks = [float(t) for t in LOG_N_TICKS if t <= n_max]
    ax.xtick_labels = [str(t) for t in LOG_N_TICKS if t <= n_max]
    ax.x_minor = [float(m * 10 ** e) for e in range(0, 4) for m in range(2, 10) if m * 10 ** e <= n_max]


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


def level_lines(ax: Axes, levels: dict, n_right: float | None = None) -> None:
    """Dotted vertical lines at Nini, Ndes and Nmax, labelled above the frame (where no data
    can be hidden under the labels); only those left of ``n_right`` when given."""
    for key, name in (("nini", "Nini"), ("ndes", "Ndes"), ("nmax", "Nmax")):
        at = levels.get(key)
        if at and (n_right is None or at <= n_right):
            ax.axvline(at, color="#888888", lw=0.7, ls=":", zorder=1)
            ax.text(at, 1.01, f"{name} {at}", coords=("data", "axes"), va="bottom", ha="center", size=6.5,
                    color="#444444")


def pct_gmm_range(ys: list[np.ndarray], floor_pct: float) -> tuple[float, float]:
    """The y range of a %Gmm plot: whole numbers around the curves, up to at least
    ``floor_pct``."""
    y_all = np.concatenate(ys) if ys else np.array([80.0, 100.0])
    return (math.floor(float(np.nanmin(y_all)) - 0.5), math.ceil(max(float(np.nanmax(y_all)), floor_pct) + 0.5))


def compaction_plot(curves: list[SpecimenCurve], predicted: dict | None, levels: dict,
                    *, linear: bool = False, width_in=7.1, height_in=3.0,
                    font_family: str | None = None, band: dict | None = None) -> str:
    """%Gmm against gyrations: each replicate as markers, the prediction as a line with its
    band, and vertical lines at Nini, Ndes and Nmax. ``levels`` has nini, ndes, nmax.
    ``band`` (a mix of many specimens): their median and 5–95 % envelope, drawn under the
    replicates given in ``curves``."""
    chart = Chart(width_in, height_in, font_family)
    ax = chart.axes(0.55, 0.3, 0.45, 0.2)
    ys = []
    n_hi = 1.0
    if band is not None:
        n = band["gyration"]
        keep = n >= (0 if linear else 1)
        lo_pct, hi_pct = band["pct"]
        ax.fill_between(n[keep], band["low"][keep], band["high"][keep], color="#56B4E9", alpha=0.35,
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
            ax.fill_between(n[keep], lo[keep], hi[keep], color="#bbbbbb", alpha=0.6,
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
        ax.plot(n[idx], y[idx], ls=None, marker=MARKERS[i % len(MARKERS)], ms=3.6, mew=0.8,
                mfc="none", color=COLOURS[i % len(COLOURS)], label=f"measured {c.id}", zorder=4)
        ys.append(y)
        n_hi = max(n_hi, float(n.max()))
    if not ys:
        ax.text(0.5, 0.5, "no measured or predicted curve", coords=("axes", "axes"), ha="center", va="center")
    ax.ylim = y_lo, y_hi = pct_gmm_range(ys, 98.0)
    ax.yformat, ax.y_max_ticks = "%g", 10
    if linear:
        ax.xlim = (0.0, n_hi * 1.02)
    else:
        log_n_axis(ax, n_hi * 1.08)
    level_lines(ax, levels)
    if y_hi > 100:
        ax.axhline(100.0, color="#D55E00", lw=0.7, ls="--", zorder=1)
        ax.text(0.0 if linear else 1.0, 100.0, " 100 %Gmm (no air voids)", va="bottom", ha="left", size=6.5, color="#D55E00")
    ax.grid()
    ax.xlabel = "gyrations N" + ("" if linear else " (log scale)")
    ax.ylabel = "%Gmm (corrected)"
    # with a band the curves fill the lower right; the upper left stays clear; a plot with
    # nothing labelled (a mix without Gmm has no %Gmm curves) gets no empty legend box
    ax.legend("upper left" if band is not None else "lower right", framealpha=0.9, ncols=2 if len(curves) > 4 else 1)
    return chart.svg()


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
    chart = Chart(width_in, height_in, font_family)
    w, h = chart.width, chart.height
    ax = chart.axes_at(0.075 * w, 0.15 * h, 0.62 * w, 0.6 * h)
    mx = chart.axes_at(0.79 * w, 0.15 * h, 0.15 * w, 0.6 * h)
    mx.y_side = "right"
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
            ax.plot(x[idx], y[idx], ls=None, marker=marker, ms=ms + 1.4, color=colour, mew=0, zorder=4)
    span = [v for v in (c.get("lcl"), c.get("ucl"), lim.get("low"), lim.get("high")) if v is not None]
    span += list(y[np.isfinite(y)])
    lo, hi = (min(span), max(span)) if span else (0.0, 1.0)
    pad = (hi - lo) * 0.08 or 0.5 * 10 ** -q["digits"]
    ax.ylim = (lo - pad, hi + pad)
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
            ax.text(1.005, value, f"{text} {value:.{q['digits']}f}", coords=("axes", "data"), va="center",
                    ha="left", size=5.5, color=colour)
    ax.xlim = (-0.5, max(len(pts), 1) - 0.5)
    if len(pts):
        # at most 6 dates, evenly spaced (rounded linspace put two neighbours side by side)
        ticks = np.arange(0, len(pts), max(1, math.ceil((len(pts) - 1) / 5)))
        ax.xticks, ax.xtick_labels = [float(t) for t in ticks], [pts[i]["date"] or "" for i in ticks]
    else:
        ax.xticks = []
    ax.grid("y")
    unit = f" ({q['unit']})" if q["unit"] else ""
    ax.set_title(f"{q['label']}{unit}: individuals, n = {len(pts):,}", size=7.5, pad=3)
    mr = np.array([p["moving_range"] if p["moving_range"] is not None else np.nan for p in pts], dtype=float)
    if len(pts) > 1:
        mx.plot(x, mr, color=CHART_COLOURS["point"], lw=0.35 if dense else 0.7, marker=None if dense else "o",
                ms=ms * 0.8, mew=0)
        for value, style in ((c.get("mr_centre"), "-"), (c.get("mr_ucl"), "--")):
            if value is not None:
                mx.axhline(value, color=CHART_COLOURS["control"], ls=style, lw=0.8)
        jumps = sorted({fl["last"] for fl in q["flags"] if fl["rule"] == "moving range"})
        if jumps:
            mx.plot(x[jumps], mr[jumps], ls=None, marker="o", ms=ms + 1, color=CHART_COLOURS["signal"], mew=0)
        top = max(np.nanmax(mr), c.get("mr_ucl") or 0)
        mx.ylim = (0.0, float(top * 1.1) or 1.0)
    else:
        mx.ylim = (0.0, 1.0)
    mx.xlim = (-0.5, max(len(pts), 1) - 0.5)
    mx.xticks = []
    mx.yformat, mx.y_max_ticks, mx.y_steps = "%g", 4, (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10)
    mx.set_title("moving range", size=7.0, pad=3)
    mx.grid("y")
    if not len(pts):
        ax.text(0.5, 0.5, "no values", coords=("axes", "axes"), ha="center", va="center")
    return chart.svg()
