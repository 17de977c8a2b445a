"""Everything a design sheet shows (``labtool report --design ID``): the trial series, the
optimum binder content and the checks there, the six plots against Pb, the trials'
compaction curves, the predicted series, and every specimen with its compaction record.

The numbers come from ``labtool.design.design_series``; this module only arranges them.
"""

from __future__ import annotations

import numpy as np

from labtool.report.sheet import Sheet, _header, _specimen_row, limit_source, submittal

PLOTTED = (
    ("va", "Va, air voids at Ndes", "%", 2),
    ("vma", "VMA at Ndes", "%", 2),
    ("vfa", "VFA at Ndes", "%", 1),
    ("pct_gmm_nini", "%Gmm at Nini", "%", 2),
    ("dp", "DP, dust proportion", "-", 2),
    ("gmb", "Gmb at Ndes", "-", 3),
)
"""The six properties plotted against Pb, in print order: (key, label, unit, decimals)."""

TABLE = PLOTTED[:4] + (("pct_gmm_nmax", "%Gmm at Nmax", "%", 2),) + PLOTTED[4:]

CHECK_OF = {"va": "pct_gmm_ndes", "vma": "vma", "vfa": "vfa", "pct_gmm_nini": "pct_gmm_nini",
            "pct_gmm_nmax": "pct_gmm_nmax", "dp": "dp"}
"""The criteria check that judges each property at the optimum (Va through %Gmm at Ndes)."""


def design_sheet(conn, design_id: str, *, criteria=None, lab=None, date: str, target_va: float = 4.0,
                 extrapolate: bool = False, include_flagged: bool = False, model: bool = True) -> Sheet:
    """The content of a design sheet (refuses as ``labtool design`` does); ``model`` False
    leaves the predicted series off."""
    from labtool.design import design_series, json_ready
    from labtool.store.queries import specimen_rows

    r = design_series(conn, design_id, target_va=target_va, criteria=criteria, extrapolate=extrapolate,
                      include_flagged=include_flagged, predicted=model)
    from labtool.volumetrics import load_criteria
    crit = load_criteria(criteria)
    work = r["_work"]
    predicted = r["predicted"] or {"available": False, "reason": "left off this sheet (--no-model)"}
    version = predicted.get("calibration_version") if predicted.get("available") else None
    checks = {c["name"]: c for c in r["checks"]}
    optimum_rows = []
    for key, label, unit, digits in TABLE:
        c = checks.get(CHECK_OF.get(key, ""))
        value = r["at_optimum"].get(key)
        optimum_rows.append({"key": key, "label": label, "unit": unit, "digits": digits, "value": value,
                             "check": None if c is None else {"limit": c["limit"], "pass": c["pass"],
                                                              "reason": c.get("reason"),
                                                              "value": c.get("value"),
                                                              "source": limit_source(crit, c["name"])}})
    optimum_rows += _gravities_at(r["optimum_pb"], work)
    specimens = []
    for w in work:
        rows = {row["id"]: row for row in specimen_rows(conn, w["row"]["mix"])}
        status = {x["id"]: x for x in w["row"]["left_out"]}
        ndes = (r["levels"] or {}).get("ndes")
        for c in w["all_curves"]:
            specimens.append(dict(_specimen_row(c, rows.get(c.id), ndes, status.get(c.id)),
                                  mix=w["row"]["mix"], pb_pct=w["row"]["pb_pct"]))
    left_out = [dict(x, mix=t["mix"]) for t in r["trials"] for x in t["left_out"]]
    first = work[0]["mix"]
    data = {
        "header": _header("design", design_id, lab, date, version, crit),
        "submittal": submittal(lab, first.extra, criteria=crit),
        "design": json_ready({k: v for k, v in r.items() if k not in ("trials", "predicted")}),
        "trials": json_ready(r["trials"]),
        "optimum_rows": optimum_rows,
        "blend": _blend(first, work[0]["volumetrics"]),
        "specimens": specimens,
        "record_mix_column": True,
        "left_out": left_out,
        "predicted": json_ready(predicted),
        "notes": list(r["notes"]),
    }
    curves = {w["row"]["mix"]: w["curves"] for w in work}
    model_curves = predicted.get("_curves") if predicted.get("available") else None
    return Sheet(data=data, curves=[c for w in work for c in w["curves"]],
                 predicted={"series": r, "by_trial": curves, "model": model_curves})


GRAVITY_ROWS = (("gmm", "Gmm, maximum specific gravity", "-", 3), ("gse", "Gse, effective gravity", "-", 3),
                ("pba", "Pba, absorbed binder", "% agg.", 2), ("pbe", "Pbe, effective binder", "% mix", 2))
"""Rows of the optimum table computed from the trials' gravities (no criteria check)."""


def _gravities_at(pb_pct, work: list[dict]) -> list[dict]:
    """Gmm, Gse, Pba and Pbe at the design binder content: Gse the mean of the trials' (it
    stays constant with Pb, AASHTO R 35), Gmm = 100/(Ps/Gse + Pb/Gb), Pba and Pbe from Gse,
    Gsb and Gb (labtool.volumetrics.formulas). Each None when an input is missing."""
    from labtool.volumetrics import formulas as f

    mix = work[0]["mix"]
    gses = [w["volumetrics"].get("gse") for w in work if w["volumetrics"].get("gse") is not None]
    gse = float(np.mean(gses)) if gses else None
    gmm = pba = None
    if gse is not None and pb_pct is not None and mix.gb is not None:
        gmm = f.gmm_at_binder_content(pb_pct, gse, mix.gb)
        pba = f.absorbed_binder_pct(gse, mix.gsb, mix.gb) if mix.gsb is not None else None
    values = {"gse": gse, "gmm": gmm}
    values.update(pba=pba, pbe=f.effective_binder_pct(pb_pct, pba) if pba is not None else None)
    return [{"key": k, "label": label, "unit": unit, "digits": digits, "value": values[k], "check": None}
            for k, label, unit, digits in GRAVITY_ROWS]


def _blend(mix, vol: dict) -> dict:
    """The aggregate blend and binder the trials share (taken from the first trial)."""
    g = mix.gradation
    return {"binder_grade": mix.binder_grade, "gb": mix.gb, "gsb": mix.gsb, "nmas_mm": vol.get("nmas_mm"),
            "binder_viscosity_pa_s": mix.binder_viscosity_pa_s,
            "binder_viscosity_defaulted": mix.binder_viscosity_defaulted, "traffic_mesal": mix.traffic_mesal,
            "sieves": [] if g is None else [{"sieve_mm": s, "pct_passing": p} for s, p in zip(g.sieve_mm, g.pct_passing)],
            "notes": mix.notes}


def fitted_line(fit: dict | None, lo: float, hi: float, points: int = 60) -> tuple[np.ndarray, np.ndarray] | None:
    """The fit of one property against Pb, sampled over [lo, hi] for the plots."""
    from labtool.design.series import evaluate

    if fit is None:
        return None
    x = np.linspace(lo, hi, points)
    return x, np.array([evaluate(fit, v) for v in x])
