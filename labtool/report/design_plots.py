"""The design sheet's charts as SVG text: the six properties against binder content with
the optimum marked, and the trials' compaction curves. Same fonts and determinism as
``labtool.report.plots``, drawn with :mod:`labtool.report.chart`."""

from __future__ import annotations

import math

import numpy as np

from labtool.report.chart import Chart
from labtool.report.plots import COLOURS, MARKERS, _marker_positions, level_lines, log_n_axis, pct_gmm_range

LIMIT_COLOUR = "#D55E00"
MODEL_COLOUR = "#555555"
EXTRAPOLATION_LABEL = "model extrapolation (not validated for this trial)"


def _limits(check: dict | None, key: str) -> list[float]:
    """Horizontal limit lines of one panel, in the panel's unit."""
    if check is None:
        return []
    lines = [v for v in (check.get("min"), check.get("max")) if v is not None]
    if key == "va":  # the check is on %Gmm at Ndes: Va = 100 - %Gmm
        lines = [100.0 - v for v in lines]
    return lines


def property_plots(result: dict, predicted: dict, panels, *, width_in=7.3, height_in=4.9,
                   font_family: str | None = None) -> str:
    """2 x 3 panels, one per (key, label, unit, decimals) of ``panels``: each specimen (small
    dots), each trial's mean (markers), the fit through the means, the criteria limits, the
    optimum (vertical line) and, for Va and %Gmm at Nini, the model's predicted trials."""
    from labtool.report.design_sheet import CHECK_OF, fitted_line

    work = result["_work"]
    pb = [w["row"]["pb_pct"] for w in work]
    lo, hi = min(pb), max(pb)
    opt = result["optimum_pb"]
    lo, hi = min(lo, opt), max(hi, opt)
    pad = 0.08 * (hi - lo or 1.0)
    checks = {c["name"]: c for c in result["checks"]}
    model = {r["mix"]: r for r in predicted.get("trials", [])} if predicted.get("available") else {}
    chart = Chart(width_in, height_in, font_family)
    frames = chart.grid(2, 3, left_in=0.55, right_in=0.12, bottom_in=0.42, top_in=0.18, wspace=0.42, hspace=0.42)
    for i, ((key, label, unit, digits), ax) in enumerate(zip(panels, frames)):
        specimen_key = "gmb_ndes" if key == "gmb" else key
        xs, ys = [], []
        for w in work:
            for s in w["volumetrics"]["specimens"]:
                if s.get(specimen_key) is not None:
                    xs.append(w["row"]["pb_pct"])
                    ys.append(s[specimen_key])
        ax.plot(xs, ys, ls=None, marker=".", ms=3, color="#999999", label="specimens")
        means = [(w["row"]["pb_pct"], w["row"][key]) for w in work if w["row"][key] is not None]
        line = fitted_line(result["fits"].get(key) if key != "vfa" else None, lo - pad, hi + pad)
        if key == "vfa":  # VFA from the fitted VMA and Va, as at the optimum
            va, vma = (fitted_line(result["fits"].get(k), lo - pad, hi + pad) for k in ("va", "vma"))
            if va is not None and vma is not None:
                line = (va[0], 100.0 * (vma[1] - va[1]) / vma[1])
        if line is not None:
            ax.plot(line[0], line[1], color=COLOURS[0], lw=1.1, label="fit")
        ax.plot([m[0] for m in means], [m[1] for m in means], ls=None, marker="o", ms=4.5,
                color=COLOURS[0], label="trial mean")
        if key in ("va", "pct_gmm_nini") and model:
            mk = [(m["pb_pct"], m[key]) for m in model.values() if m.get(key) is not None]
            extrapolated = bool(predicted.get("extrapolation"))
            ax.plot([p for p, _ in mk], [v for _, v in mk], ls="--" if extrapolated else "-", marker="D", ms=3.5,
                    mfc="none", color=MODEL_COLOUR, lw=0.8,
                    label="model extrapolation" if extrapolated else "model")
        for y in _limits(checks.get(CHECK_OF.get(key, "")), key):
            ax.axhline(y, color=LIMIT_COLOUR, lw=0.8, ls=":")
        if key == "va":
            ax.axhline(result["target_va"], color=LIMIT_COLOUR, lw=0.9, ls="--")
        ax.axvline(opt, color="black", lw=0.8, ls="--")
        at = result["at_optimum"].get(key)
        if at is not None and math.isfinite(at):
            ax.plot([opt], [at], marker="*", ms=8, color="black", ls=None, label="optimum")
        ax.xlim = (lo - pad, hi + pad)
        ax.set_title(label + ("" if unit == "-" else f", {unit}"))
        ax.xlabel = "Pb, % of mix"
        ax.grid()
        if i == 0:
            ax.legend("lower left", framealpha=0.9, fontsize=5.8)
    return chart.svg()


def trial_curves_plot(work: list[dict], model_curves: dict | None, levels: dict, *, width_in=7.3,
                      height_in=3.0, font_family: str | None = None) -> str:
    """%Gmm against gyrations (log N): each trial's specimens in its colour and marker, and
    the model's curve of that trial as a dashed line."""
    chart = Chart(width_in, height_in, font_family)
    ax = chart.axes(0.55, 0.3, 0.45, 0.2)
    ys, n_hi, shown = [], 1.0, set()
    for i, w in enumerate(work):
        colour, marker = COLOURS[i % len(COLOURS)], MARKERS[i % len(MARKERS)]
        label = f"Pb {w['row']['pb_pct']:g} % ({w['row']['mix']})"
        for j, c in enumerate(w["curves"]):
            ok = np.isfinite(c.pct_gmm) & (c.gyration >= 1)
            n, y = c.gyration[ok], c.pct_gmm[ok]
            if not n.size:
                continue
            idx = _marker_positions(n, levels.get("ndes"), points=18)
            ax.plot(n[idx], y[idx], ls=None, marker=marker, ms=3.0, mew=0.7, mfc="none", color=colour,
                    label=label if j == 0 else None)
            ys.append(y)
            n_hi = max(n_hi, float(n.max()))
        if model_curves and w["row"]["mix"] in model_curves:
            # a curve the calibration backs is solid; an extrapolation dashed and named so
            m = model_curves[w["row"]["mix"]]
            keep = m["gyration"] >= 1
            extrapolated = m.get("extrapolation") is not None
            ax.plot(m["gyration"][keep], m["pct_gmm"][keep], color=colour, lw=1.0, ls="--" if extrapolated else "-",
                    label=(EXTRAPOLATION_LABEL if extrapolated else "model") if extrapolated not in shown else None)
            shown.add(extrapolated)
    ax.ylim = pct_gmm_range(ys, 97.0)
    log_n_axis(ax, n_hi * 1.08)
    level_lines(ax, levels, n_hi * 1.08)
    ax.grid()
    ax.xlabel = "gyrations N (log scale)"
    ax.ylabel = "%Gmm (corrected)"
    ax.legend("lower right", framealpha=0.9, fontsize=6.5)
    return chart.svg()
