"""The model's view of a trial series: each trial's predicted curve (binder content enters
the model through the trial's Gmm, which sets the terminal density of Eq. 10's terminal
reading, and the volume of the fine-aggregate matrix that coats the coarse grains),
the predicted Va(Pb) and optimum, and what predicting the trials from one compacted trial
would have saved the lab, measured against the trials it did compact.

From one compacted trial: the model's Va at the other binder contents, shifted by the
difference between the compacted trial's measured and predicted Va (the model gives the
change with Pb, the compacted trial the level). Each trial serves as the compacted one in
turn; the error is the shifted prediction minus the measured mean Va of every other trial.
"""

from __future__ import annotations

import math
import re
import sqlite3

import numpy as np

from labtool.errors import LabtoolError


def predict_trial(conn: sqlite3.Connection, mix_id: str, n_max: int) -> dict:
    """The model's curve of one stored trial mix with the active calibration:
    ``{"gyration", "pct_gmm", "terms_pct_gmm", "band_low", "band_high", "calibration_version",
    "warnings", "extrapolation"}`` (``extrapolation``: why the curve is not a prediction the
    calibration backs, e.g. the trial lies outside its domain; None when it is); ``terms_pct_gmm`` is Eq. 10's sum before its air-voids bound. The one place
    the design code calls the model. Raises LabtoolError when the model refuses the mix."""
    from labtool.calibration import predict_mix

    mp = predict_mix(conn, mix_id, n_max)
    p = mp.prediction
    return {"gyration": p.gyration, "pct_gmm": p.pct_gmm,
            "terms_pct_gmm": 100.0 * p.phi_terms,
            "band_low": mp.band_low_pct_gmm, "band_high": mp.band_high_pct_gmm,
            "calibration_version": mp.calibration_version, "warnings": list(mp.warnings),
            "extrapolation": mp.extrapolation, "outside": list(mp.outside)}


def _at(curve: dict, n: int | None, key: str = "pct_gmm") -> float | None:
    if n is None:
        return None
    hit = np.flatnonzero(curve["gyration"] == n)
    if not hit.size:
        return None
    value = float(curve[key][hit[0]])
    return value if math.isfinite(value) else None


def predicted_series(conn: sqlite3.Connection, work: list[dict], result: dict) -> dict:
    """The ``predicted`` block of a design result (``available`` False with a reason when
    there is no calibration or the model refuses a trial)."""
    from labtool.calibration import active_calibration
    from labtool.design.series import evaluate, smooth_fit, solve_optimum

    levels = result["levels"] or {}
    if not levels.get("ndes"):
        return {"available": False, "reason": "the design has no Ndes or traffic level"}
    if active_calibration(conn) is None:
        return {"available": False, "reason": "no calibration in the store (run 'labtool calibrate')"}
    n_logs = [int(c.gyration[-1]) for w in work for c in w["curves"] if len(c.gyration)]
    n_max = max([levels.get("nmax") or 0, levels["ndes"]] + n_logs)
    curves, rows = {}, []
    for w in work:
        mix_id = w["row"]["mix"]
        try:
            curve = predict_trial(conn, mix_id, n_max)
        except LabtoolError as exc:
            return {"available": False, "reason": f"the model refuses trial {mix_id}: "
                    + "; ".join(p.message for p in exc.problems)}
        curves[mix_id] = curve
        pct_ndes = _at(curve, levels["ndes"])
        row = {"mix": mix_id, "pb_pct": w["row"]["pb_pct"],
               "pct_gmm_nini": _at(curve, levels.get("nini")), "pct_gmm_ndes": pct_ndes,
               "pct_gmm_nmax": _at(curve, levels.get("nmax")),
               "va": None if pct_ndes is None else 100.0 - pct_ndes,
               "va_measured": w["row"]["va"], "problem": None, "extrapolation": curve["extrapolation"],
               "outside": curve["outside"]}
        terms_ndes = _at(curve, levels["ndes"], "terms_pct_gmm")
        if terms_ndes is not None and terms_ndes >= 100.0:
            # no air voids left: the model's terms pass phi = 1 before Ndes, so its Va there is
            # the air-voids bound's, not the mechanisms' (docs/model.md)
            row["problem"] = f"{terms_ndes:.1f} %Gmm"
            row["va"] = None
        rows.append(row)
    version = next(iter(curves.values()))["calibration_version"]
    failed = [r for r in rows if r["problem"]]
    if len(rows) - len(failed) < 2:
        which = "every trial" if len(failed) == len(rows) else ", ".join(r["mix"] for r in failed)
        detail = ", ".join(f"{r['problem']} at Pb {r['pb_pct']:g} %" for r in failed)
        reason = (f"with calibration {version} the model predicts no air voids left at Ndes for {which} "
                  f"(its terms reach {detail}), outside what it describes" if failed
                  else "fewer than two trials with a predicted Va")
        return {"available": False, "calibration_version": version, "reason": reason, "trials": rows}
    va_fit = smooth_fit([r["pb_pct"] for r in rows], [r["va"] for r in rows])
    optimum, why = None, None
    if va_fit is not None:
        try:
            optimum = solve_optimum(va_fit, result["target_va"], extrapolate=True)[0]
        except LabtoolError as exc:
            why = exc.problems[0].message
    return {"available": True, "calibration_version": version, "trials": rows, "va_fit": va_fit,
            "extrapolation": series_extrapolation(rows),
            "optimum_pb": optimum, "optimum_reason": why,
            "from_one_trial": _from_one_trial(rows, work, result, smooth_fit, solve_optimum, evaluate),
            "_curves": curves}


_OUTSIDE = re.compile(r"^(?P<name>[A-Za-z][A-Za-z ]*?) (?P<value>-?[\d.]+)(?P<unit>[^()]*?) "
                      r"\(calibrated (?P<span>[^)]*)\)$")


def series_extrapolation(rows: list[dict]) -> str | None:
    """Why the predicted series is an extrapolation, in one sentence for the whole series
    (None when every trial's curve is a prediction the calibration backs): which trials, and
    each quantity outside the calibration's domain once, with the trials' values."""
    out = [r for r in rows if r["extrapolation"]]
    if not out:
        return None
    which = "every trial" if len(out) == len(rows) else ("trial " if len(out) == 1 else "trials ") + \
        ", ".join(r["mix"] for r in out)
    if not all(r["outside"] for r in out):  # not the domain: no calibration errors to size a band
        return f"{which}: " + "; ".join(dict.fromkeys(r["extrapolation"] for r in out))
    by_name: dict[str, dict] = {}
    for r in out:
        for item in r["outside"]:
            m = _OUTSIDE.match(item)
            key = m["name"] if m else item
            entry = by_name.setdefault(key, {"match": m, "values": []})
            if m and m["value"] not in entry["values"]:
                entry["values"].append(m["value"])
    parts = [f"{name} {', '.join(e['values'])}{e['match']['unit']} (calibrated {e['match']['span']})"
             if e["match"] else name for name, e in by_name.items()]
    verb = "lie" if which.startswith("trials ") else "lies"
    return f"{which} {verb} outside the mixes the calibration was fitted on: " + "; ".join(parts)


def _from_one_trial(rows, work, result, smooth_fit, solve_optimum, evaluate) -> list[dict]:
    """Per compacted trial: the others predicted from it, their Va error, and the optimum."""
    measured = {w["row"]["mix"]: w["row"] for w in work}
    out = []
    for anchor in rows:
        if anchor["va"] is None or anchor["va_measured"] is None:
            continue
        shift = anchor["va_measured"] - anchor["va"]
        others = [r for r in rows if r is not anchor and r["va"] is not None and r["va_measured"] is not None]
        if not others:
            continue
        errors = [(r["va"] + shift) - r["va_measured"] for r in others]
        series = [(anchor["pb_pct"], anchor["va_measured"])] + [(r["pb_pct"], r["va"] + shift) for r in others]
        fit = smooth_fit([p for p, _ in series], [v for _, v in series])
        try:
            optimum = solve_optimum(fit, result["target_va"], extrapolate=True)[0] if fit else None
        except LabtoolError:
            optimum = None
        out.append({
            "compacted": anchor["mix"], "pb_pct": anchor["pb_pct"], "shift_va": shift,
            "predicted": [{"mix": r["mix"], "pb_pct": r["pb_pct"], "va": r["va"] + shift,
                           "va_measured": r["va_measured"], "error": e} for r, e in zip(others, errors)],
            "trials_saved": len(others),
            "specimens_saved": sum(measured[r["mix"]]["n_specimens"] for r in others),
            "va_rmse": float(np.sqrt(np.mean(np.square(errors)))),
            "va_max_abs_error": float(np.max(np.abs(errors))),
            "optimum_pb": optimum,
            "optimum_error": None if optimum is None else optimum - result["optimum_pb"],
        })
    return out
