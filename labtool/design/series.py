"""A mix design's trial series: the trial mixes of one Design ID (same aggregate blend,
different binder contents), their mean volumetrics at Ndes, and the optimum binder content
where the air voids reach the target (docs/design.md).

Gmm of each trial: its own Rice results when it has them; else the effective gravity Gse
(the trial's own, or the one of the trial with a Rice test nearest in Pb) carried to its Pb
with Gmm = 100/(Ps/Gse + Pb/Gb), the usual assumption that Gse does not change with Pb.
Each trial says which (``gmm_source``).

The optimum: a least-squares quadratic of Va against Pb through the trials' mean Va (a
straight line for two trials), solved for Va = target inside the Pb range of the trials.
When that quadratic is not monotone over the range, the trials' means are joined by straight
lines instead (the fit says which). A target that the trials' mean Va do not bracket is
refused unless ``extrapolate``. Every other property at the optimum comes from the same kind
of fit of that property against Pb, VFA from VMA and Va there.
"""

from __future__ import annotations

import math
import sqlite3
from dataclasses import replace
from typing import Any

import numpy as np

from labtool.errors import InvalidInput
from labtool.records import Mix
from labtool.store.trials import trial_gmm, trial_mixes
from labtool.volumetrics import formulas as f

PROPERTIES = ("va", "vma", "vfa", "pct_gmm_nini", "pct_gmm_nmax", "dp", "gmb")
"""The per-trial means a design reports (gmb is Gmb at Ndes)."""
FITTED = ("va", "vma", "pct_gmm_nini", "pct_gmm_nmax", "dp", "gmb")
"""Properties read at the optimum from their own fit against Pb (VFA follows from VMA, Va)."""
DEFAULT_TARGET_VA_PCT = 4.0

MAX_EXTRAPOLATION_PB_PCT = 0.5
"""How far beyond the trials' Pb range ``extrapolate`` may read the fit [% of mix mass]: one
usual trial step (AASHTO R 35 spaces trials 0.5 % apart). Farther, the fitted curve says
nothing about the mix, and the optimum is refused (docs/design.md)."""


def _fit_kind(x: np.ndarray, y: np.ndarray) -> tuple[str, np.ndarray | None]:
    """('quadratic' | 'linear', polynomial coefficients, highest power first), or
    ('piecewise linear', None) when the quadratic turns inside the trials' range."""
    if len(x) >= 3 and len(set(x.tolist())) >= 3:
        c = np.polyfit(x, y, 2)
        turn = -c[1] / (2 * c[0]) if c[0] != 0 else math.inf
        if not (x.min() < turn < x.max()):
            return "quadratic", c
        return "piecewise linear", None
    return "linear", np.polyfit(x, y, 1)


def smooth_fit(pb: list[float], values: list[float | None]) -> dict | None:
    """The fit of one property against Pb over the trials that have it; None with fewer than
    two distinct Pb."""
    pairs = [(p, v) for p, v in zip(pb, values) if v is not None and math.isfinite(v)]
    if len({p for p, _ in pairs}) < 2:
        return None
    x = np.array([p for p, _ in pairs])
    y = np.array([v for _, v in pairs])
    kind, coef = _fit_kind(x, y)
    out = {"kind": kind, "pb_pct": x.tolist(), "values": y.tolist(),
           "coefficients": None if coef is None else coef.tolist()}
    if coef is not None:
        resid = y - np.polyval(coef, x)
        out["rmse"] = float(np.sqrt(np.mean(resid ** 2)))
    return out


def evaluate(fit: dict | None, pb: float) -> float | None:
    if fit is None:
        return None
    if fit["coefficients"] is not None:
        return float(np.polyval(fit["coefficients"], pb))
    x, y = np.array(fit["pb_pct"]), np.array(fit["values"])
    order = np.argsort(x)
    return float(np.interp(pb, x[order], y[order]))


def solve_optimum(va_fit: dict, target_va: float, extrapolate: bool = False) -> tuple[float, bool]:
    """(Pb where the fitted Va equals the target, whether it lies outside the trials' Pb).

    Raises LabtoolError when the trials' mean Va do not bracket the target (unless
    ``extrapolate``) or the fit never reaches it."""
    x = np.array(va_fit["pb_pct"])
    y = np.array(va_fit["values"])
    lo_pb, hi_pb = float(x.min()), float(x.max())
    bracketed = float(y.min()) <= target_va <= float(y.max())
    if not bracketed and not extrapolate:
        side = "above" if target_va > y.max() else "below"
        need = "lower" if target_va > y.max() else "higher"
        raise InvalidInput(f"target Va {target_va:g} % is not bracketed by the trials: their mean Va run from "
                           f"{y.max():.2f} % to {y.min():.2f} %, all {'below' if side == 'above' else 'above'} the target; "
                           f"expected a trial on each side of the target (add a trial at {need} Pb), "
                           "or --extrapolate to read the fit beyond the trials")
    coef = va_fit["coefficients"]
    if coef is None:  # piecewise linear through the means, by increasing Pb
        order = np.argsort(x)
        xs, ys = x[order], y[order]
        for i in range(len(xs) - 1):
            a, b = ys[i] - target_va, ys[i + 1] - target_va
            if a == 0:
                return float(xs[i]), False
            if a * b <= 0:
                return float(xs[i] + (xs[i + 1] - xs[i]) * a / (a - b)), False
        raise InvalidInput(f"the trials' Va never reach the target {target_va:g} %; expected a bracketing trial")
    c = np.array(coef, dtype=float)
    c[-1] -= target_va
    roots = [r.real for r in np.roots(c) if abs(r.imag) < 1e-9]
    if not roots:
        raise InvalidInput(f"the fitted Va(Pb) never reaches the target {target_va:g} %; expected trials that bracket it")
    mid = 0.5 * (lo_pb + hi_pb)
    inside = [r for r in roots if lo_pb - 1e-9 <= r <= hi_pb + 1e-9]
    pb = min(inside or roots, key=lambda r: abs(r - mid))
    beyond = max(lo_pb - pb, pb - hi_pb, 0.0)
    if beyond > MAX_EXTRAPOLATION_PB_PCT + 1e-9:
        need = "higher" if pb > hi_pb else "lower"
        raise InvalidInput(f"the fit reaches the target Va {target_va:g} % at Pb {pb:.3g} %, {beyond:.3g} % beyond the "
                           f"trials' Pb {lo_pb:g}-{hi_pb:g} %; extrapolation reads the fit at most "
                           f"{MAX_EXTRAPOLATION_PB_PCT:g} % of Pb beyond the trials (docs/design.md): "
                           f"expected a trial at {need} Pb")
    return float(pb), not (lo_pb - 1e-9 <= pb <= hi_pb + 1e-9)


def _trial(conn, mix: Mix, trials: list[Mix], crit, include_flagged: bool) -> dict:
    from labtool.store.queries import load_curves
    from labtool.store.status import split_specimens
    from labtool.volumetrics import mix_volumetrics

    gmm, gmm_source = trial_gmm(mix, trials)
    own = replace(mix, gmm=gmm)
    curves = load_curves(conn, mix.id, gmm if mix.gmm is None else None)
    used, left_out = split_specimens(conn, mix.id, curves, include_flagged=include_flagged)
    vol = mix_volumetrics(own, used, crit)
    row: dict[str, Any] = {"mix": mix.id, "pb_pct": mix.pb_pct, "gmm": gmm, "gmm_source": gmm_source,
           "n_specimens": len(used), "specimens": [c.id for c in used], "left_out": left_out}
    for key in PROPERTIES:
        row[key] = vol.get("gmb_ndes" if key == "gmb" else key)
    row["pct_gmm_ndes"] = vol.get("pct_gmm_ndes")
    row["spread"] = {k: (vol["spread"] or {}).get("gmb_ndes" if k == "gmb" else k) for k in PROPERTIES if k != "dp"}
    row["not_available"] = {k: v for k, v in vol["not_available"].items() if k in PROPERTIES or k == "gmb_ndes"}
    return {"row": row, "mix": own, "curves": used, "all_curves": curves, "volumetrics": vol}


def design_series(conn: sqlite3.Connection, design_id: str, *, target_va: float = DEFAULT_TARGET_VA_PCT,
                  criteria=None, extrapolate: bool = False, include_flagged: bool = False,
                  predicted: bool = True) -> dict:
    """Everything ``labtool design`` reports, JSON-ready (see the module docstring).

    Keys: design, target_va, criteria, levels, trials, fits, optimum_pb, extrapolated,
    at_optimum, checks, gmm_method, notes, predicted (None without a model prediction);
    ``_work`` holds the trials' records for the design sheet (not JSON)."""
    from labtool.volumetrics import CriteriaError, check_values, load_criteria

    try:
        crit = load_criteria(criteria)
    except CriteriaError as exc:
        raise InvalidInput(str(exc)) from None
    if not (0 < target_va < 20):
        raise InvalidInput(f"--target-va {target_va:g} is not an air-void content; expected a percentage, e.g. 4.0")
    mixes = trial_mixes(conn, design_id)
    work = [_trial(conn, m, mixes, crit, include_flagged) for m in mixes]
    trials = [w["row"] for w in work]
    empty = [t["mix"] for t in trials if t["va"] is None]
    usable = [t for t in trials if t["va"] is not None]
    notes = []
    if empty:
        notes.append("trials without a mean Va at Ndes (not in the fit): " + "; ".join(
            f"{t['mix']} ({t['not_available'].get('va', 'no specimens').removeprefix('not available: ')})"
            for t in trials if t["va"] is None))
    if len({t["pb_pct"] for t in usable}) < 2:
        raise InvalidInput(f"design {design_id}: {len(usable)} trial{'s' if len(usable) != 1 else ''} with a mean Va at Ndes; "
                           "expected at least two trials at different Pb with compacted specimens")
    pb = [t["pb_pct"] for t in usable]
    fits = {k: smooth_fit(pb, [t[k] for t in usable]) for k in FITTED}
    va_fit = fits["va"]
    assert va_fit is not None  # at least two trials at different Pb have a Va
    optimum, extrapolated = solve_optimum(va_fit, target_va, extrapolate)
    at: dict[str, Any] = {"pb_pct": optimum}
    for k in FITTED:
        at[k] = evaluate(fits[k], optimum)
    at["vfa"] = f.vfa_pct(at["vma"], at["va"]) if at["vma"] is not None and at["va"] is not None else None
    at["pct_gmm_ndes"] = 100.0 - at["va"]
    levels = crit.levels(mixes[0].traffic_mesal, mixes[0].ndes, None)
    nmas = work[0]["volumetrics"].get("nmas_mm")
    na = {k: "not available: no trial has it" for k in PROPERTIES if at.get(k) is None}
    if at.get("pct_gmm_nmax") is None:
        na["pct_gmm_nmax"] = "not available: no trial was compacted to Nmax"
    at["gradation_class"] = work[0]["volumetrics"].get("gradation_class")
    checks = check_values(at, crit, levels, nmas, na)
    if extrapolated:
        notes.append(f"optimum Pb {optimum:.2f} % lies outside the trials' Pb "
                     f"({min(pb):g}–{max(pb):g} %): read from the fit beyond the trials")
    sources = {t["gmm_source"] == "Rice test of this trial" for t in trials}
    gmm_method = ("each trial's own Rice test" if sources == {True} else
                  "Gse carried from a trial with a Rice test to the others" if True in sources else
                  "from the trials' stated Gse")
    out = {
        "design": design_id, "target_va": target_va, "criteria": crit.describe(),
        "levels": None if levels is None else {"nini": levels.nini, "ndes": levels.ndes, "nmax": levels.nmax},
        "nmas_mm": nmas, "trials": trials, "fits": fits, "optimum_pb": optimum, "extrapolated": extrapolated,
        "at_optimum": at, "checks": checks, "gmm_method": gmm_method, "notes": notes, "predicted": None,
    }
    if predicted:
        from labtool.design.predicted import predicted_series
        out["predicted"] = predicted_series(conn, work, out)
    out["_work"] = work
    return out


def json_ready(value):
    """The result without the records kept for the sheet (keys starting with '_')."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items() if not (isinstance(k, str) and k.startswith("_"))}
    if isinstance(value, list):
        return [json_ready(v) for v in value]
    return value
