"""The numbers of a mix sheet as an Excel workbook (openpyxl), one worksheet per section.

Cells hold the unrounded values the sheet prints rounded; a number format shows them at
the sheet's precision. Text a user typed is always written as text (an id starting with
``=`` is never a formula).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from labtool.report.sheet import REPLICATE_SHOWN, Sheet


def _put(ws, row: int, col: int, value, number_format: str | None = None):
    cell = ws.cell(row=row, column=col)
    if isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, (list, tuple)):
        value = "; ".join(str(v) for v in value)
    if isinstance(value, dict):
        value = str(value)
    if isinstance(value, str):
        from openpyxl.cell.cell import ILLEGAL_CHARACTERS_RE

        # a control character (a store filled before ids were checked) would make the whole
        # workbook unwritable: write it visibly escaped instead
        value = ILLEGAL_CHARACTERS_RE.sub(lambda m: f"\\x{ord(m.group()):02x}", value)
    cell.value = value
    if isinstance(value, str):
        cell.data_type = "s"  # never a formula, whatever the text starts with
    elif number_format and isinstance(value, (int, float)) and not isinstance(value, bool):
        cell.number_format = number_format
    return cell


def _table(ws, header: list[str], rows: list[list], formats: Sequence[str | None] | None = None, start: int = 1):
    from openpyxl.styles import Font

    for j, h in enumerate(header, 1):
        _put(ws, start, j, h).font = Font(bold=True)
    for i, values in enumerate(rows, start + 1):
        for j, value in enumerate(values, 1):
            _put(ws, i, j, value, formats[j - 1] if formats else None)
    for j, h in enumerate(header, 1):
        width = max([len(str(h))] + [len(str(r[j - 1])) for r in rows if r[j - 1] is not None][:200])
        ws.column_dimensions[ws.cell(row=1, column=j).column_letter].width = min(max(8, width + 2), 70)
    return start + len(rows) + 1


def _decimals(d: int) -> str:
    return "0" if d == 0 else "0." + "0" * d


def write_workbook(sheet: Sheet, path: Path) -> None:
    """Write the sheet's numbers to ``path`` (.xlsx)."""
    from openpyxl import Workbook

    d = sheet.data
    h, m, g, v = d["header"], d["mix"], d["gradation"], d["volumetrics"]
    wb = Workbook()
    wb.properties.creator = "labtool"
    wb.properties.keywords = "labtool export"  # how a later --force knows the file is labtool's
    ws = wb.active
    assert ws is not None  # a new workbook has its first sheet
    ws.title = "Sheet"
    crit = h["criteria"]
    _table(ws, ["item", "value"], [
        ["laboratory", h["lab"]], ["mix", h["id"]], ["date", h["date"]],
        ["labtool version", h["tool_version"]], ["calibration", h["calibration_label"]],
        ["criteria set", f"{crit['name']} v{crit['version']}"], ["criteria source", crit["source"]]])

    ws = wb.create_sheet("Mix design")
    _table(ws, ["quantity", "value", "unit", "note"], [
        ["binder", m["binder_grade"], "", ""],
        ["binder viscosity", m["binder_viscosity_pa_s"], "Pa·s",
         "default (not given)" if m["binder_viscosity_defaulted"] else "given"],
        ["Pb", m["pb_pct"], "% of mix", ""], ["Gb", m["gb"], "-", ""], ["Gsb", m["gsb"], "-", ""],
        ["Gse", m["gse"], "-", m["gse_source"]], ["Gmm", m["gmm"], "-", "mean of Rice results"],
        ["NMAS", m["nmas_mm"], "mm", m["nmas_source"]], ["traffic", m["traffic_mesal"], "M ESALs", ""],
        ["Nini", v.get("nini"), "gyrations", v.get("levels_source")], ["Ndes", v.get("ndes"), "gyrations", ""],
        ["Nmax", v.get("nmax"), "gyrations", ""], ["notes", m["notes"], "", ""]])

    ws = wb.create_sheet("Gradation")
    if g["rows"]:
        _table(ws, ["sieve mm", "% passing", "JMF target %", "control min %", "control max %", "within control"],
               [[r["sieve_mm"], r["pct_passing"], r["target_pct"], r["control_min"], r["control_max"],
                 r["within_control"]] for r in g["rows"]], [None, "0.0", "0.0", None, None, None])
    else:
        _put(ws, 1, 1, g["missing"])

    ws = wb.create_sheet("Specimens")
    _table(ws, ["specimen", "mass g", "height at Ndes mm", "N final", "Gmb", "absorption %", "Gmm",
                "correction C", "%Gmm at Ndes", "flags", "left out of the means"],
           [[s["id"], s["mass_g"], s["height_ndes_mm"], s["n_final"], s["gmb"], s["absorption_pct"], s["gmm"],
             s["correction"], s["pct_gmm_ndes"], s["flags"], s["status"] or ""] for s in d["specimens"]],
           [None, "0.0", "0.0", "0", "0.000", "0.00", "0.000", "0.0000", "0.00", None, None])

    ws = wb.create_sheet("Volumetrics")
    end = _quantity_table(ws, d["volumetric_rows"], checks=True)
    _table(ws, ["specimen", "%Gmm Nini", "%Gmm Ndes", "%Gmm Nmax", "Va %", "VMA %", "VFA %", "Gmb Ndes"],
           [[s["specimen_id"], s["pct_gmm_nini"], s["pct_gmm_ndes"], s["pct_gmm_nmax"], s["va"], s["vma"],
             s["vfa"], s["gmb_ndes"]] for s in d["specimen_volumetrics"]],
           [None] + ["0.00"] * 6 + ["0.000"], start=end + 2)

    ws = wb.create_sheet("Indices")
    _quantity_table(ws, d["index_rows"], checks=False)

    ws = wb.create_sheet("Residuals")
    _table(ws, ["specimen", "records", "N from", "N to", "RMSE %Gmm", "mean %Gmm", "max |r| %Gmm"],
           [[r["specimen_id"], r["points"], r["n_from"], r["n_to"], r["rmse"], r["mean"], r["max_abs"]]
            for r in d["residuals"]], [None, "0", "0", "0", "0.00", "0.00", "0.00"])

    ws = wb.create_sheet("Model inputs")
    model = d["model"]
    if model["available"]:
        _table(ws, ["input", "value", "unit", "source"],
               [[k, q["value"], q["unit"], q["source"]] for k, q in model["all_inputs"].items()])
    else:
        _put(ws, 1, 1, f"model not run: {model['reason']}")

    ws = wb.create_sheet("Curves")
    _curves(ws, sheet)

    if d.get("qc"):
        ws = wb.create_sheet("Control charts")
        _control_charts(ws, d["qc"])
        ws = wb.create_sheet("Production Gmm")
        _table(ws, ["specimen", "date", "Gmm", "source", "from"],
               [[r["specimen"], r["date"], r["gmm"], r["gmm_source"] or "none", r["gmm_source_text"]]
                for r in d["qc"]["specimen_gmm"]], [None, None, "0.000", None, None])
        if d["qc"].get("samples"):
            ws = wb.create_sheet("Production samples")
            _production_samples(ws, d["qc"])
        if d["qc"]["lots"]:
            ws = wb.create_sheet("Lots")
            _table(ws, ["lot", "first date", "last date", "sublots", "specimens", "quantity", "n", "mean", "sd", "LSL",
                        "USL", "Q_L", "Q_U", "PWL_L %", "PWL_U %", "PWL %", "pay factor"],
                   [[lot["lot"], lot["first_date"], lot["last_date"], len(lot["sublots"]), lot["n_specimens"], q["key"],
                     q["n"], q["mean"], q["sd"], q["lsl"], q["usl"], q["q_lower"], q["q_upper"], q["pwl_lower"],
                     q["pwl_upper"], q["pwl"], q["pay_factor"]] for lot in d["qc"]["lots"] for q in lot["quantities"]],
                   [None] * 7 + ["0.000"] * 6 + ["0.0"] * 3 + ["0.00"])

    ws = wb.create_sheet("Warnings")
    _table(ws, ["kind", "warning"], [[w["kind"], w["text"]] for w in d["warnings"]])
    if len(d.get("replicates", [])) > REPLICATE_SHOWN:
        ws = wb.create_sheet("Replicates")
        _table(ws, ["replicate range above d2s"], [[text] for text in d["replicates"]])
    buffer = io.BytesIO()  # built in memory: a full disk then fails one plain write, not zipfile's close
    wb.save(buffer)
    Path(path).write_bytes(buffer.getvalue())


def _production_samples(ws, qc: dict) -> None:
    """One row per production sample: the raw ignition-oven values, the corrected binder
    content (measured − calibration factor, AASHTO T 308) and % passing the control sieves."""
    sieves = [q for q in qc["quantities"] if q["key"].startswith("passing_")]
    _table(ws, ["sample", "date", "lot", "sublot", "binder measured %", "calibration factor %",
                "binder corrected %"] + [f"{q['label']} %" for q in sieves],
           [[p["specimen"], p["date"], p["lot"], p["sublot"], p["binder_measured_pct"], p["calibration_factor_pct"],
             p["binder_content"]] + [p[q["key"]] for q in sieves] for p in qc["samples"]],
           [None] * 4 + ["0.00"] * 3 + ["0.0"] * len(sieves))


def _control_charts(ws, qc: dict) -> None:
    """Per quantity its limits, then one row per charted specimen with the signals it is in."""
    header = ["quantity", "specimen", "date", "value", "moving range", "target", "lower tolerance",
              "upper tolerance", "centre", "lower control", "upper control", "signals"]
    rows = []
    for q in qc["quantities"]:
        lim, c = q["limits"] or {}, q["control"]
        signals: dict[int, list[str]] = {}
        for fl in q["flags"]:
            for i in range(fl["first"], fl["last"] + 1):
                signals.setdefault(i, []).append(fl["rule"])
        for i, p in enumerate(q["points"]):
            rows.append([q["key"], p["specimen"], p["date"], p["value"], p["moving_range"], lim.get("target"),
                         lim.get("low"), lim.get("high"), c["centre"], c["lcl"], c["ucl"],
                         sorted(set(signals.get(i, [])))])
    _table(ws, header, rows, [None, None, None] + ["0.000"] * 8 + [None])


def _quantity_table(ws, rows: list[dict], checks: bool) -> int:
    header = ["quantity", "value", "unit", "n", "min", "max", "sd", "not available because"]
    if checks:
        header += ["limit", "verdict"]
    body = []
    for r in rows:
        line = [r["label"], r["value"], r["unit"], r["n"], r["min"], r["max"], r["sd"], r["missing"]]
        if checks:
            c = r["check"]
            line += [c["limit"] if c else None,
                     None if c is None else {True: "PASS", False: "FAIL"}.get(c["pass"], "not checked")]
        body.append(line)
    end = _table(ws, header, body)
    for i, r in enumerate(rows, 2):
        for col in (2, 5, 6, 7):
            if isinstance(ws.cell(row=i, column=col).value, float):
                ws.cell(row=i, column=col).number_format = _decimals(r["digits"])
    return end


def _curves(ws, sheet: Sheet) -> None:
    """One row per gyration: predicted %Gmm, its band, and each specimen's measured %Gmm."""
    p = sheet.predicted
    ns = set()
    if p is not None:
        ns |= {int(n) for n in p["gyration"]}
    measured = []
    for c in sheet.curves:
        values = {int(n): float(y) for n, y in zip(c.gyration, c.pct_gmm) if np.isfinite(y)}
        measured.append(values)
        ns |= set(values)
    header = ["N", "predicted %Gmm", "band low %Gmm", "band high %Gmm"] + [f"{c.id} %Gmm" for c in sheet.curves]
    pred = {}
    if p is not None:
        for k, n in enumerate(p["gyration"]):
            lo = None if p["band_low"] is None else float(p["band_low"][k])
            hi = None if p["band_high"] is None else float(p["band_high"][k])
            pred[int(n)] = (float(p["pct_gmm"][k]), lo, hi)
    rows = [[n, *pred.get(n, (None, None, None)), *[mv.get(n) for mv in measured]] for n in sorted(ns)]
    _table(ws, header, rows, ["0"] + ["0.000"] * (len(header) - 1))


DESIGN_TRIAL_COLUMNS = (
    ("mix", "trial", None), ("pb_pct", "Pb (%)", "0.00"), ("gmm", "Gmm", "0.000"), ("gmm_source", "Gmm from", None),
    ("n_specimens", "specimens", "0"), ("va", "Va (%)", "0.00"), ("vma", "VMA (%)", "0.00"), ("vfa", "VFA (%)", "0.0"),
    ("pct_gmm_nini", "%Gmm at Nini", "0.00"), ("pct_gmm_ndes", "%Gmm at Ndes", "0.00"),
    ("pct_gmm_nmax", "%Gmm at Nmax", "0.00"), ("dp", "DP", "0.00"), ("gmb", "Gmb at Ndes", "0.000"),
)
PB_STEP_PCT = 0.05
"""Pb step of the fitted properties table [% by mass of mix]."""


def write_design_workbook(sheet: Sheet, path: Path) -> None:
    """Write a design sheet's numbers (``labtool.report.design_sheet``) to ``path`` (.xlsx):
    the trials, the six properties against Pb (each trial's value and the fitted line, every
    PB_STEP_PCT), the optimum with its checks, and the specimens."""
    from openpyxl import Workbook

    from labtool.design.series import evaluate
    from labtool.report.design_sheet import PLOTTED

    d = sheet.data
    design = d["design"]
    wb = Workbook()
    ws = wb.active
    assert ws is not None  # a new workbook has its first sheet
    ws.title = "Optimum"
    rows = [["design", d["header"]["id"], None, None, None], ["target Va (%)", design["target_va"], None, None, None],
            ["optimum Pb (%)", design["optimum_pb"], None, None, None],
            ["extrapolated", "yes" if design["extrapolated"] else "no", None, None, None],
            ["Gmm of the trials", design["gmm_method"], None, None, None]]
    rows += [[r["label"], r["value"], r["unit"], (r["check"] or {}).get("limit"),
              None if r["check"] is None else {True: "pass", False: "FAIL", None: "n/a"}[r["check"]["pass"]]]
             for r in d["optimum_rows"]]
    _table(ws, ["quantity", "value", "unit", "limit", "check"], rows, [None, "0.000", None, None, None])

    ws = wb.create_sheet("Trials")
    _table(ws, [label for _, label, _ in DESIGN_TRIAL_COLUMNS],
           [[t.get(key) for key, _, _ in DESIGN_TRIAL_COLUMNS] for t in d["trials"]],
           [fmt for _, _, fmt in DESIGN_TRIAL_COLUMNS])

    ws = wb.create_sheet("Properties vs Pb")
    fits = design["fits"]
    pbs = [t["pb_pct"] for t in d["trials"]]
    steps = int(round((max(pbs) - min(pbs)) / PB_STEP_PCT))
    grid = [min(pbs) + k * PB_STEP_PCT for k in range(steps + 1)]
    header = ["Pb (%)"] + [f"{label} ({unit}), fitted" for _, label, unit, _ in PLOTTED]
    table = [[pb] + [_fitted(fits, key, pb, evaluate) for key, *_ in PLOTTED] for pb in grid]
    end = _table(ws, header, table, ["0.00"] + [_decimals(dg) for *_, dg in PLOTTED])
    kinds = [["fit"] + [fits[key]["kind"] if fits.get(key) else "100·(VMA − Va)/VMA" if key == "vfa" else None
                        for key, *_ in PLOTTED]]
    _table(ws, ["", *(label for _, label, _, _ in PLOTTED)], kinds, start=end + 1)

    ws = wb.create_sheet("Specimens")
    specimens = d["specimens"]
    keys = list(dict.fromkeys(k for s in specimens for k in s if not isinstance(s[k], (dict, list))))
    _table(ws, keys, [[s.get(k) for k in keys] for s in specimens])
    buffer = io.BytesIO()
    wb.save(buffer)
    Path(path).write_bytes(buffer.getvalue())


def _fitted(fits: dict, key: str, pb: float, evaluate) -> float | None:
    """A property's fitted value at ``pb``; VFA from the Va and VMA fits, VFA = 100·(VMA − Va)/VMA."""
    if fits.get(key) is not None:
        return evaluate(fits[key], pb)
    if key == "vfa" and fits.get("va") and fits.get("vma"):
        vma = evaluate(fits["vma"], pb)
        return 100.0 * (vma - evaluate(fits["va"], pb)) / vma
    return None
