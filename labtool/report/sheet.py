"""Everything a mix or specimen sheet shows, gathered once as JSON-ready numbers.

The PDF/HTML template and the Excel export both read this one structure, so the sheet and
the workbook cannot disagree. Nothing here formats numbers for display or draws anything;
a value that cannot be computed is ``None`` with a sentence saying what is missing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labtool import __version__
from labtool.errors import LabtoolError
from labtool.records import Mix, SpecimenCurve, natural_sorted
from labtool.volumetrics.analysis import LISTED_IDS, list_ids

WIDE_BAND_PCT = 5.0
"""A 95 % band wider than this (%Gmm, high - low) at Ndes is flagged: the prediction then
says little about this mix."""

REPRESENT_RMSE_PCT = 1.0
"""A specimen whose measured curve is further than this (RMSE, %Gmm) from the prediction is
listed as a curve the model does not represent."""

MAIN_MODEL_INPUTS = ("d50c_mm", "r50_mm", "delta_c_mm", "tau_rp", "phi0")
"""The model inputs the sheet lists first; the mix-level inputs that may be
defaulted follow."""
DEFAULTABLE_MODEL_INPUTS = ("eta_b_pa_s", "pb_pct", "gsb", "gb")

INPUT_LABELS = {
    "d50c_mm": "d50c, median size of the coarse fraction",
    "r50_mm": "r50, median radius of the gradation",
    "delta_c_mm": "δc, FAM coating thickness",
    "tau_rp": "τrp, balancing point",
    "phi0": "φ0, volume fraction before gyration 1",
    "eta_b_pa_s": "ηb, binder viscosity",
    "pb_pct": "Pb, binder content",
    "gsb": "Gsb, aggregate bulk gravity",
    "gb": "Gb, binder gravity",
}


VOLUMETRIC_ROWS = (
    ("pct_gmm_nini", "%Gmm at Nini", "%", 2),
    ("pct_gmm_ndes", "%Gmm at Ndes", "%", 2),
    ("pct_gmm_nmax", "%Gmm at Nmax", "%", 2),
    ("va", "Va, air voids at Ndes", "%", 2),
    ("vma", "VMA at Ndes", "%", 2),
    ("vfa", "VFA at Ndes", "%", 2),
    ("gmb_ndes", "Gmb at Ndes", "-", 3),
    ("gse", "Gse", "-", 3),
    ("pba", "Pba, absorbed binder", "% agg.", 2),
    ("pbe", "Pbe, effective binder", "% mix", 2),
    ("p0075", "P0.075, passing 0.075", "%", 1),
    ("dp", "DP, dust proportion", "-", 2),
)
"""(key, label, unit, decimals) of the volumetrics table, in print order."""

INDEX_ROWS = (
    ("n89", "N89, gyrations to 89 %Gmm", "gyr.", 1),
    ("n92", "N92", "gyr.", 1),
    ("n96", "N96", "gyr.", 1),
    ("n98", "N98", "gyr.", 1),
    ("k", "k, slope per log10 N", "%Gmm", 2),
    ("c1", "C1, intercept at N = 1", "%Gmm", 2),
    ("cdi", "CDI, 8 gyr. to 92 %Gmm", "%Gmm·gyr.", 1),
    ("tdi", "TDI, 92 to 98 %Gmm", "%Gmm·gyr.", 1),
    ("locking_point", "Locking point", "gyr.", 1),
)
"""(key, label, unit, decimals) of the compaction-indices table."""


NO_CALIBRATION_REASON = ("no calibration yet: the model has not been fitted to this laboratory's specimens, "
                         "and uncalibrated its curve can be several %Gmm off. Run labtool calibrate once the "
                         "store holds compacted specimens of at least two mixes (labtool report --model "
                         "uncalibrated draws the uncalibrated curve anyway, labelled so)")
"""Why a mix sheet draws no curve when no calibration is active (and none was asked for)."""
NO_MODEL_REASON = "left off this sheet (--no-model)"

SUMMARY_ABOVE = 12
"""A mix with more specimens than this (a production mix) gets the summary sheet: the
compaction curves as a band with the latest specimens drawn, the per-specimen tables of the
chosen specimens only (default the latest SUMMARY_ABOVE), and control charts."""

DRAWN_LATEST = 8
"""Specimens drawn one by one beside the band on a summary sheet (the latest chosen)."""

BAND_PCT = (5.0, 95.0)
"""Envelope of the measured curves on a summary sheet, percentiles at each gyration."""

BAND_GRID_POINTS = 60
"""Log-spaced gyrations at which the band is read (plus Nini, Ndes and Nmax)."""


@dataclass(frozen=True)
class Selection:
    """Which specimens a sheet lists one by one: ``all``, the ``latest`` n by compaction date,
    those compacted ``from`` a date on, or the given ``ids``. Every specimen counts in the
    statistics, the band and the control charts whatever the selection."""

    kind: str = "latest"
    n: int | None = SUMMARY_ABOVE
    date: str | None = None
    ids: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str | None) -> "Selection":
        """``all``, ``latest:N`` or ``from:YYYY-MM-DD`` (None: the default, latest:12)."""
        import datetime as dt

        if text is None:
            return cls()
        kind, _, arg = text.strip().partition(":")
        if kind == "all" and not arg:
            return cls("all", None)
        if kind == "latest" and arg.isdigit() and int(arg) >= 1:
            return cls("latest", int(arg))
        if kind == "from":
            try:
                return cls("from", None, dt.date.fromisoformat(arg).isoformat())
            except ValueError:
                pass
        raise ValueError(f"{text!r}; expected all, latest:N (N >= 1) or from:YYYY-MM-DD")

    def label(self, total: int) -> str:
        if self.kind == "all" or (self.kind == "latest" and self.n is not None and self.n >= total):
            return "all specimens"
        if self.kind == "latest":
            return f"the latest {self.n} of {total} specimens"
        if self.kind == "from":
            return f"the specimens compacted from {self.date} on"
        return f"specimen {', '.join(self.ids)}"

    def pick(self, ordered: list[tuple[str, str | None]]) -> set[str]:
        """Ids chosen among ``ordered`` (id, ISO date or None), oldest first."""
        if self.kind == "all":
            return {i for i, _ in ordered}
        if self.kind == "latest" and self.n is not None:
            return {i for i, _ in ordered[-self.n:]}
        if self.kind == "from" and self.date is not None:
            return {i for i, d in ordered if d is not None and d >= self.date}
        return set(self.ids)


@dataclass
class Sheet:
    """``data`` is the JSON-ready content; ``curves``, ``predicted`` and ``band`` feed the plots."""

    data: dict
    curves: list[SpecimenCurve] = field(default_factory=list)
    """The specimens listed one by one (all of a small mix)."""
    predicted: dict | None = None
    """``{"gyration", "pct_gmm", "band_low", "band_high"}`` arrays, or None."""
    band: dict | None = None
    """Summary sheets: ``{"gyration", "median", "low", "high", "n"}`` over every specimen."""
    drawn: tuple[str, ...] | None = None
    """Ids of ``curves`` drawn one by one on the compaction plot (None: all)."""


def _finite(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _at(curve: SpecimenCurve, values, n: int | None):
    """The value of an array at gyration n, if the log has that gyration."""
    if values is None or n is None:
        return None
    hit = np.flatnonzero(curve.gyration == n)
    return _finite(values[hit[0]]) if hit.size else None


def _predict(conn, mix: Mix, n_max: int):
    """(MixPrediction, None), or (None, why) when the model refuses the mix."""
    from labtool.calibration import predict_mix

    try:
        return predict_mix(conn, mix.id, n_max), None
    except LabtoolError as exc:
        return None, "; ".join(p.message.removeprefix(f"predict {mix.id}: ") for p in exc.problems)


def _residuals(curve: SpecimenCurve, n_pred: np.ndarray, pct_pred: np.ndarray) -> dict:
    keep = (curve.gyration >= 1) & (curve.gyration <= n_pred[-1]) & np.isfinite(curve.pct_gmm)
    out = {"specimen_id": curve.id, "points": int(keep.sum()), "rmse": None, "mean": None,
           "max_abs": None, "n_from": None, "n_to": None}
    if not keep.any():
        return out
    n = curve.gyration[keep].astype(float)
    r = curve.pct_gmm[keep] - np.interp(n, n_pred, pct_pred)
    out.update(rmse=float(np.sqrt(np.mean(r * r))), mean=float(np.mean(r)),
               max_abs=float(np.max(np.abs(r))), n_from=int(n[0]), n_to=int(n[-1]))
    return out


def _gradation(mix: Mix, vol: dict, criteria) -> dict:
    from labtool.report.control_points import control_points

    if mix.gradation is None:
        return {"rows": [], "missing": "no gradation: the mix has no sieve analysis",
                "control": None, "max_size_mm": None, "target_label": None}
    nmas = vol.get("nmas_mm")
    cp = control_points(nmas, criteria)
    target = {float(s): float(p) for s, p in mix.extra.get("target_gradation", [])}
    sieves = sorted(set(mix.gradation.sieve_mm) | set(target) | ({p.sieve_mm for p in cp.points} if cp else set()),
                    reverse=True)
    passing = dict(zip(mix.gradation.sieve_mm, mix.gradation.pct_passing))
    rows = []
    for s in sieves:
        point = cp.at(s) if cp else None
        p = passing.get(s)
        rows.append({"sieve_mm": s, "pct_passing": p, "target_pct": target.get(s),
                     "control_min": point.min_pct if point else None,
                     "control_max": point.max_pct if point else None,
                     "control_label": point.label() if point else None,
                     "within_control": (point.contains(p) if point and p is not None else None)})
    # Maximum size (Superpave): the control row at 100 % passing, one sieve above the NMAS.
    max_size = next((p.sieve_mm for p in cp.points if p.min_pct == 100.0), None) if cp else None
    if max_size is None:
        full = [s for s, p in zip(mix.gradation.sieve_mm, mix.gradation.pct_passing) if p >= 100.0]
        max_size = min(full) if full else mix.gradation.sieve_mm[0]
    return {"rows": rows, "missing": None, "max_size_mm": max_size,
            "control": None if cp is None else {
                "nmas_mm": cp.nmas_mm, "source": cp.source, "confirmed": cp.confirmed,
                "points": [{"sieve_mm": p.sieve_mm, "min_pct": p.min_pct, "max_pct": p.max_pct} for p in cp.points]},
            "control_missing": None if cp is not None else (
                "no control points: NMAS not known" if nmas is None else f"no control points for NMAS {nmas:g} mm"),
            "target_label": "JMF target" if target else None}


def quantity_rows(vol: dict, spec: tuple, criteria=None) -> list[dict]:
    """One row per quantity: mean value, replicate range and sd, what is missing, and the
    criteria check of that quantity (if the set has one) with where its limit comes from."""
    checks = {c["name"]: c for c in vol.get("checks", [])}
    spread = vol.get("spread") or {}
    rows = []
    for key, label, unit, digits in spec:
        sp = spread.get(key) or {}
        c = checks.get(key)
        rows.append({"key": key, "label": label, "unit": unit, "digits": digits, "value": vol.get(key),
                     "n": sp.get("n"), "min": sp.get("min"), "max": sp.get("max"), "sd": sp.get("sd"),
                     "missing": vol.get("not_available", {}).get(key),
                     "check": None if c is None else {"limit": c["limit"], "pass": c["pass"],
                                                      "reason": c.get("reason"),
                                                      "source": limit_source(criteria, c["name"])}})
    return rows


def limit_source(criteria, check: str) -> str | None:
    """The document a check's limit comes from, as the criteria file states it (or says that
    it does not)."""
    if criteria is None:
        return None
    return criteria.limit_source(check) or "source not stated in the criteria file"


def _specimen_row(curve: SpecimenCurve, row, ndes: int | None, left_out: dict | None = None) -> dict:
    """One specimen as the sheet lists it, with its compaction record and whether the
    means use it (``status``: None, or the reason it is left out)."""
    keys = row.keys() if row is not None else ()
    record = {k: (row[k] if k in keys else None) for k in
              ("compacted_on", "compaction_temp_c", "compactor_id", "operator", "pressure_kpa", "angle_deg")}
    return {**record, "status": None if left_out is None else left_out["reason"],
            "excluded": left_out is not None and left_out["kind"] == "excluded",
            "id": curve.id, "mass_g": _finite(curve.mass_g), "diameter_mm": _finite(curve.diameter_mm),
            "height_ndes_mm": _at(curve, curve.height_mm, ndes),
            "n_final": int(curve.gyration[-1]) if len(curve.gyration) else None,
            "gmb": _finite(curve.gmb), "gmb_method": row["gmb_method"] if row is not None else None,
            "absorption_pct": _finite(row["absorption_pct"]) if row is not None else None,
            "gmm": _finite(curve.gmm), "correction": _finite(curve.correction),
            "pct_gmm_ndes": _at(curve, curve.pct_gmm, ndes),
            "curve_kind": "pct_gmm" if curve.height_mm is None else "heights",
            "flags": list(curve.flags)}


def _model_inputs(inputs: dict) -> list[dict]:
    rows = []
    for key in MAIN_MODEL_INPUTS + DEFAULTABLE_MODEL_INPUTS:
        q = inputs.get(key)
        if q is not None:
            rows.append({"key": key, "label": INPUT_LABELS[key], "value": q["value"], "unit": q["unit"],
                         "source": q["source"], "main": key in MAIN_MODEL_INPUTS})
    return rows


def _mix_design(mix: Mix, vol: dict) -> dict:
    return {"id": mix.id, "binder_grade": mix.binder_grade, "binder_viscosity_pa_s": mix.binder_viscosity_pa_s,
            "binder_viscosity_defaulted": mix.binder_viscosity_defaulted, "pb_pct": mix.pb_pct,
            "gsb": mix.gsb, "gsb_source": (mix.extra or {}).get("gsb_source"),
            "gb": mix.gb, "gse": vol.get("gse"), "gse_source": vol.get("gse_source"),
            "gmm": mix.gmm, "nmas_mm": vol.get("nmas_mm"), "nmas_source": vol.get("nmas_source"),
            "nmas_stated_mm": mix.nmas_mm, "ndes": mix.ndes, "traffic_mesal": mix.traffic_mesal,
            "r50_override_mm": mix.r50_override_mm, "notes": mix.notes}


def _header(kind: str, title_id: str, lab: dict | str | None, date: str, calibration_version, criteria) -> dict:
    """``lab``: the laboratory from ``labtool.report.config.load_lab`` (name, address lines,
    logo), or just a name."""
    if isinstance(lab, dict):
        name, address, logo = lab.get("name"), list(lab.get("address_lines") or []), lab.get("logo_uri")
    else:
        from labtool.report.config import lab_name

        name, address, logo = (None if lab is None else lab_name(lab, "--lab")), [], None
    return {"kind": kind, "id": title_id, "lab": name, "lab_address": address, "lab_logo": logo,
            "date": date, "tool_version": __version__, "criteria_line": criteria_line(criteria.describe()),
            "calibration_version": calibration_version,
            "calibration_label": ("no calibration" if calibration_version is None
                                  else f"calibration {calibration_version}"),
            "criteria": criteria.describe()}


SUBMITTAL_FIELDS = (("project", "Project"), ("client", "Client"), ("contract", "Contract"), ("lot", "Lot"),
                    ("sample", "Sample"), ("stockpile_blend", "Stockpile blend"))
"""The project block of a sheet, in print order: (key, label). Each from the mix design's
own row, else the ``[submittal]`` default of ``labtool.toml``; a field neither gives is left
out."""


def submittal(lab: dict | str | None, extra: dict | None, conn=None, mix_id: str | None = None,
              criteria=None) -> dict:
    """The sheet's project fields, test methods and review block: ``{"fields": [{label,
    value}], "test_methods": [...], "prepared_by", "reviewed", "approved"}`` (the last two
    ``{"by", "date"}`` from ``labtool approve``, or None)."""
    defaults = (lab.get("submittal") or {}) if isinstance(lab, dict) else {}
    own = (extra or {}).get("submittal") or {}
    fields = [{"label": label, "value": own.get(key) or defaults.get(key)} for key, label in SUBMITTAL_FIELDS
              if own.get(key) or defaults.get(key)]
    signed = {}
    if conn is not None and mix_id is not None:
        from labtool.report.approvals import sign_offs
        signed = sign_offs(conn, mix_id)
    methods = [str(m) for m in (criteria.data.get("test_methods", []) if criteria is not None else [])]
    return {"fields": fields, "test_methods": methods, "prepared_by": defaults.get("prepared_by"),
            "reviewed": signed.get("reviewed"), "approved": signed.get("approved")}


def criteria_line(crit: dict) -> str:
    """The criteria set as one plain line for a client: its title, edition and source."""
    parts = [crit.get("title") or crit["name"]]
    if crit.get("edition"):
        parts.append(str(crit["edition"]))
    line = "; ".join(parts)
    if crit.get("source"):
        line += ". Source: " + " ".join(str(crit["source"]).split())
    return line.rstrip(".") + "."


def _prediction_block(mp, reason: str | None, levels: dict) -> tuple[dict, dict | None]:
    """(prediction section, arrays for the plot and the residuals)."""
    if mp is None:
        return ({"available": False, "reason": reason, "inputs": [], "warnings": [], "phi0_source": None,
                 "uncalibrated": False,
                 "band": False, "band_at": {}, "predicted_at": {}, "skill": None,
                 "skill_statement": None, "band_note": None}, None)
    p = mp.prediction
    lo = None if mp.band_low_pct_gmm is None else np.asarray(mp.band_low_pct_gmm, dtype=float)
    hi = None if mp.band_high_pct_gmm is None else np.asarray(mp.band_high_pct_gmm, dtype=float)
    if mp.extrapolation is not None:
        # the band is sized from the errors on mixes like those calibrated: it says nothing
        # about a mix outside them, so an extrapolation is drawn without one
        lo = hi = None
    arrays: dict[str, Any] = {"gyration": np.asarray(p.gyration, dtype=float), "pct_gmm": np.asarray(p.pct_gmm, dtype=float),
                              "band_low": lo, "band_high": hi, "extrapolation": mp.extrapolation is not None,
                              "uncalibrated": mp.calibration_version is None}
    band_at = {}
    if lo is not None and hi is not None:
        for key, n in levels.items():
            hit = np.flatnonzero(arrays["gyration"] == n) if n else np.array([], dtype=int)
            if hit.size:
                band_at[key] = {"n": int(n), "low": float(lo[hit[0]]), "high": float(hi[hit[0]]),
                                "predicted": float(arrays["pct_gmm"][hit[0]])}
    section = {"available": True, "reason": None, "inputs": _model_inputs(p.inputs),
               "all_inputs": p.inputs, "warnings": list(mp.warnings),
               "phi0_stderr": mp.phi0_stderr, "tau_rp_stderr": mp.tau_rp_stderr,
               "phi0_source": p.inputs.get("phi0", {}).get("source"), "band": lo is not None and hi is not None,
               "band_at": band_at, "band_note": mp.band_note, "skill": mp.skill,
               "extrapolation": mp.extrapolation, "uncalibrated": mp.calibration_version is None,
               "skill_statement": mp.skill_statement,
               "predicted_at": {key: float(np.interp(n, arrays["gyration"], arrays["pct_gmm"]))
                                for key, n in levels.items() if n and n <= arrays["gyration"][-1]},
               "n_to": int(arrays["gyration"][-1])}
    return section, arrays


VP_RUNGS = {"closed_form": "hybrid model, closed-form Eq. 4a",
            "overdamped_ode": "hybrid model, overdamped Eq. 4a (ODE)",
            "second_order": "hybrid model, second-order Eq. 4a (stiff ODE)"}
"""Sheet label of the rung of the speed/accuracy ladder that produced the curve
(docs/fidelity.md), by the model's vp_method."""


def model_rung(conn, mp) -> str:
    """Which rung produced the predicted curve, and where Eq. 7's A, B, tau came from."""
    from labtool.model import ModelOptions

    r = mp.prediction.readings
    vp = VP_RUNGS.get(r.get("vp_method"), f"hybrid model, vp_method={r.get('vp_method')}")
    source = None
    if mp.calibration_version is not None:
        from labtool.calibration import load_calibration

        source = load_calibration(conn, mp.calibration_version).settings.get("eq7_source")
    if source is not None:
        from labtool.dem.eq7 import eq7_label

        return f"{vp}; {eq7_label(source)}, via calibration {mp.calibration_version}"
    paper = ModelOptions()
    a, b, tau = r.get("rp_a"), r.get("rp_b"), r.get("rp_tau")
    if (a, b, tau) == (paper.rp_a, paper.rp_b, paper.rp_tau):
        return f"{vp}; Eq. 7 with the paper's constants (A {a:g}, B {b:g}, tau {tau:g})"
    where = "" if mp.calibration_version is None else f" (calibration {mp.calibration_version})"
    return f"{vp}; Eq. 7 with A {a:.4g}, B {b:.4g}, tau {tau:.4g}{where}"


DIAGNOSTIC_KINDS = {"cannot_represent": "model cannot represent", "plateau": "plateau",
                    "outside_range": "r50 range",
                    "poor_fit": "calibration fit", "at_bound": "calibration fit",
                    "unidentifiable": "calibration fit"}
"""Sheet label of each calibration diagnostic kind that concerns one mix or its specimens."""


def _calibration_diagnostics(conn, version, mix_id: str, specimen_ids: list[str]) -> list[tuple[str, str]]:
    """(kind, message) of the calibration's diagnostics about this mix or its specimens."""
    if version is None:
        return []
    from labtool.calibration import load_calibration

    subjects = {mix_id, *specimen_ids}
    out: list[tuple[str, str]] = []
    more: dict[str, int] = {}  # kind -> diagnostics not listed
    for d in load_calibration(conn, version).diagnostics:
        if d.subject not in subjects:
            continue
        kind = DIAGNOSTIC_KINDS.get(d.kind, d.kind.replace("_", " "))
        if sum(k == kind for k, _ in out) < LISTED_IDS:
            out.append((kind, f"calibration {version}: {d.message}"))
        else:
            more[kind] = more.get(kind, 0) + 1
    out += [(kind, f"calibration {version}: {n:,} more diagnostics of this kind about this mix's specimens "
                   f"(labtool calibrations show {version})") for kind, n in more.items()]
    return out


def _warnings(mix: Mix, vol: dict, by_flag: dict[str, list[str]], model: dict, residuals: list[dict],
              replicate: list[str], diagnostics: list[tuple[str, str]], left_out: Sequence[dict] = ()) -> list[dict]:
    """Every warning the sheet prints, each with its kind. ``by_flag``: specimen flag -> the
    ids of every specimen of the mix that has it; ``residuals``: every specimen's."""
    out = []
    seen = set()

    def add(kind, text, details=False):
        if text not in seen:
            seen.add(text)
            out.append({"kind": kind, "text": text,
                        "audience": "details" if details or kind in DETAIL_KINDS else "client"})

    for flag, ids in by_flag.items():
        who = f"specimen {ids[0]}" if len(ids) == 1 else f"specimens {list_ids(ids)}"
        add("absorption" if "absorption" in flag else "specimen", f"{who}: {flag}")
    for x in left_out:
        add("not averaged", f"specimen {x['id']}: {x['reason']}; listed, but not in the means, plots or residuals")
    for text in replicate[:REPLICATE_SHOWN]:
        add("replicate spread", text)
    if len(replicate) > REPLICATE_SHOWN:
        add("replicate spread", f"{len(replicate) - REPLICATE_SHOWN} more replicate ranges above their d2s limit "
                                "(one per day or sample; every one in the export's Replicates worksheet)")
    if mix.binder_viscosity_defaulted:
        add("defaulted input", f"mix {mix.id}: binder viscosity not given; "
                               f"default {mix.binder_viscosity_pa_s:g} Pa·s used")
    for text in model.get("warnings", []):
        kind = ("model failure" if "model failure" in text else
                "r50 range" if "r50" in text and "range" in text else
                "defaulted input" if "default" in text else "model")
        add(kind, text)
    if not model["available"]:
        add("model", f"no predicted curve: {model['reason']}")
    poor = [r for r in residuals if r["rmse"] is not None and r["rmse"] > REPRESENT_RMSE_PCT]
    if len(poor) > LISTED_IDS:
        worst = max(poor, key=lambda r: r["rmse"])
        add("model fit", f"specimens {list_ids([r['specimen_id'] for r in poor])}: the model does not represent "
                         f"these {len(poor):,} curves (RMSE > {REPRESENT_RMSE_PCT:g} %Gmm; largest "
                         f"{worst['rmse']:.2f}, specimen {worst['specimen_id']})")
        poor = []
    for r in poor:
        add("model fit", f"specimen {r['specimen_id']}: the model does not represent this curve "
                         f"(RMSE {r['rmse']:.2f} %Gmm > {REPRESENT_RMSE_PCT:g})")
    for kind, text in diagnostics:  # the calibration's own findings
        add(kind, text, details=True)
    wide = model.get("band_at", {}).get("ndes")
    if wide and wide["high"] - wide["low"] > WIDE_BAND_PCT:
        add("wide band", f"the 95 % prediction interval at Ndes = {wide['n']} spans {wide['low']:.1f} to "
                         f"{wide['high']:.1f} %Gmm (wider than {WIDE_BAND_PCT:g}): the prediction says little "
                         "about this mix")
    if vol.get("tdi_extrapolated"):
        add("extrapolated", "TDI uses an extrapolation past the end of the log (see the indices)")
    labels = {key: label for key, label, _, _ in VOLUMETRIC_ROWS + INDEX_ROWS}
    for text in vol.get("notes", []):
        key, sep, rest = text.partition(": ")
        add("note", f"{labels[key]}: {rest}" if sep and key in labels else text)
    technical = sum(w["audience"] == "details" for w in out)
    if technical and model["available"]:
        out.append({"kind": "predicted curve", "audience": "client",
                    "text": f"{technical} technical note{'s' if technical != 1 else ''} on the model's inputs or its "
                            "calibration concern this mix (printed in the appendix of a sheet made with "
                            "--model-details): read the predicted curve as an estimate and judge the mix on "
                            "its measured values"})
    return out


DETAIL_KINDS = frozenset({"model", "model failure", "r50 range", "defaulted input", "calibration fit",
                          "model cannot represent", "plateau"})
"""Warnings about the model's inputs, readings or calibration: printed in the appendix of a
sheet made with ``--model-details``; the client pages carry one plain sentence for them."""


class _Band:
    """The 5–95 % envelope and median of many curves, read at a fixed grid of gyrations as
    the curves stream past (each curve leaves BAND_GRID_POINTS numbers, never its arrays)."""

    def __init__(self, n_max: int, levels: dict):
        grid = np.unique(np.round(np.logspace(0, np.log10(max(n_max, 2)), BAND_GRID_POINTS)))
        extra = [float(v) for v in levels.values() if v and v <= n_max]
        self.grid = np.unique(np.concatenate([grid, extra]))
        self.rows: list[np.ndarray] = []

    def add(self, curve: SpecimenCurve) -> None:
        ok = np.isfinite(curve.pct_gmm)
        n, y = curve.gyration[ok].astype(float), curve.pct_gmm[ok]
        if n.size < 2:
            return
        row = np.interp(self.grid, n, y)
        row[(self.grid < n[0]) | (self.grid > n[-1])] = np.nan
        self.rows.append(row.astype(np.float32))

    def result(self) -> dict | None:
        if not self.rows:
            return None
        table = np.vstack(self.rows).astype(float)
        count = np.sum(np.isfinite(table), axis=0)
        keep = count >= 2
        if not keep.any():
            return None
        table = table[:, keep]
        lo, med, hi = np.nanpercentile(table, [BAND_PCT[0], 50.0, BAND_PCT[1]], axis=0)
        return {"gyration": self.grid[keep], "median": med, "low": lo, "high": hi, "n": len(self.rows),
                "pct": BAND_PCT}


REPLICATE_SHOWN = 5
"""Replicate-range warnings the sheet prints one by one; a production mix can have one per day."""

TRIMMED_KEYS = ("specimen_id", "not_available", "tdi_extrapolated", "settings")
"""What a summary sheet keeps of the specimens it does not list: their numbers only."""


def _trim(vol: dict) -> dict:
    from labtool.volumetrics.analysis import SPECIMEN_QUANTITIES

    return {k: vol[k] for k in SPECIMEN_QUANTITIES + TRIMMED_KEYS if k in vol}


def mix_sheet(conn, mix_id: str, *, criteria=None, lab: dict | str | None = None, date: str,
              ndes: int | None = None, specimens: Selection | str | None = None,
              include_flagged: bool = False, model: str = "calibrated") -> Sheet:
    """All the content of a mix sheet. ``criteria`` is a name, a path or None (the default
    set); ``date`` is printed as given (the CLI passes today's date); ``specimens`` chooses
    the specimens listed one by one (``Selection``; default the latest SUMMARY_ABOVE).

    The specimens are read one at a time: every one counts in the statistics, the residual
    summary, the warnings, the band and the control charts, but only the chosen ones keep
    their curve and full rows, so memory stays bounded for a mix of thousands.

    Excluded specimens, and unless ``include_flagged`` the flagged ones
    (``labtool.store.status``), are listed with the reason but count nowhere. ``model``:
    ``calibrated`` draws the model's curve only when a calibration is active,
    ``uncalibrated`` draws it without one too (labelled so), ``none`` leaves it off."""
    from labtool.importers import limits
    from labtool.qc.series import (gmm_points, lots_and_pay, mix_limits, production_points, quantity_charts,
                                   sample_series, settings, specimen_gmm_rows)
    from labtool.store.imports import replicate_warnings
    from labtool.store.queries import compaction_date, iter_curves, load_mix_as_used, specimen_rows
    from labtool.store.status import exclusions, left_out_sentence, status_of
    from labtool.volumetrics import CriteriaError, load_criteria, specimen_volumetrics
    from labtool.volumetrics.analysis import combine_specimens

    selection = specimens if isinstance(specimens, Selection) else Selection.parse(specimens)
    mix = load_mix_as_used(conn, mix_id)
    try:
        crit = load_criteria(criteria)
    except CriteriaError as exc:
        raise LabtoolError(str(exc)) from None
    rows = {r["id"]: r for r in specimen_rows(conn, mix_id)}
    order = natural_sorted(((i, compaction_date(r["compacted_on"])) for i, r in rows.items()),
                           key=lambda x: (x[1] or "0000-00-00", x[0]))  # undated first
    chosen = selection.pick(order)
    summary = len(rows) > SUMMARY_ABOVE
    levels_obj = crit.levels(mix.traffic_mesal, mix.ndes, ndes)
    levels = {k: getattr(levels_obj, k) if levels_obj else None for k in ("nini", "ndes", "nmax")}
    n_levels = [v for k, v in levels.items() if k != "nini" and v]
    n_logs = [r["n_final"] for r in rows.values() if r["n_final"] is not None]
    n_max = max(n_levels + n_logs + [mix.ndes or 0, 1])
    from labtool.calibration import active_calibration

    active = active_calibration(conn)
    if model == "none":
        mp, reason = None, NO_MODEL_REASON
    elif active is None and model != "uncalibrated":
        mp, reason = None, NO_CALIBRATION_REASON
    else:
        mp, reason = _predict(conn, mix, n_max)
    model_section, predicted = _prediction_block(mp, reason, levels)
    model_section["not_run"] = reason in (NO_MODEL_REASON, NO_CALIBRATION_REASON)  # left off, not refused

    band = _Band(n_max, levels) if summary else None
    curves, kept_vols, all_vols, residuals = [], [], [], []
    by_flag: dict[str, list[str]] = {}
    excluded = exclusions(conn, mix_id)
    left_out: list[dict] = []
    listed: list[tuple[SpecimenCurve, dict | None]] = []  # each listed specimen, with why it is left out
    for curve in iter_curves(conn, mix_id, list(rows)):
        status = status_of(curve, excluded, rows[curve.id]["absorption_pct"], include_flagged)
        if status is not None:
            left_out.append(status)
            if curve.id in chosen:
                listed.append((curve, status))
            continue
        vol = specimen_volumetrics(curve, mix, crit, ndes)
        for flag in curve.flags:
            by_flag.setdefault(flag, []).append(curve.id)
        if predicted is not None:
            residuals.append(_residuals(curve, predicted["gyration"], predicted["pct_gmm"]))
        if band is not None:
            band.add(curve)
        if curve.id in chosen:
            curves.append(curve)
            kept_vols.append(vol)
            listed.append((curve, None))
        all_vols.append(vol if curve.id in chosen else _trim(vol))
    vol = combine_specimens(mix, all_vols, crit, ndes)
    vol["specimens"] = kept_vols
    del all_vols
    if mp is not None:
        model_section["rung"] = model_rung(conn, mp)
    calibration_version = mp.calibration_version if mp is not None else None if active is None else active.version
    specimen_table = [_specimen_row(c, rows.get(c.id), vol.get("ndes"), status) for c, status in listed]
    qc = None
    if summary:
        # production values: each specimen against its own day's Rice (labtool.store.gmm), a
        # second pass over the curves; the design values above keep the mix's pooled Gmm
        samples = sample_series(conn, mix, crit)
        limits_by_key, _ = mix_limits(conn, mix, crit, ndes, samples)
        points, undated_ids, qc_left_out = production_points(conn, mix, crit, ndes)
        qc = {"quantities": quantity_charts(points, limits_by_key, gmm_points(conn, mix, crit), samples),
              "n_samples": len(samples["points"]),
              "n_points": len(points), "undated": len(undated_ids), "left_out": len(qc_left_out),
              "gmm_sources": _gmm_sources(points), "gmm_points": settings(crit)[1],
              "specimen_gmm": specimen_gmm_rows(points), **lots_and_pay(points, limits_by_key, crit, samples),
              "samples": samples["points"],
              **_date_span([p["date"] for p in points] + [p["date"] for p in samples["points"]])}
    latest = [i for i, _ in order if i in chosen][-DRAWN_LATEST:] if summary else None
    data = {
        "header": _header("mix", mix.id, lab, date, calibration_version, crit),
        "submittal": submittal(lab, mix.extra, conn, mix.id, crit),
        "trial_of": mix.design_id,
        "mix": _mix_design(mix, vol),
        "gradation": _gradation(mix, vol, crit),
        "specimens": specimen_table,
        "specimens_missing": None if rows else "no specimens: nothing compacted for this mix yet",
        "left_out": left_out,
        "left_out_note": left_out_sentence(left_out),
        "selection": {"kind": selection.kind, "label": selection.label(len(rows)), "shown": len(curves),
                      "total": len(rows), "summary": summary, "drawn": latest},
        "volumetrics": {k: v for k, v in vol.items() if k != "specimens"},
        "volumetric_rows": quantity_rows(vol, VOLUMETRIC_ROWS, crit),
        "index_rows": quantity_rows(vol, INDEX_ROWS, crit),
        "specimen_volumetrics": vol["specimens"],
        "model": model_section,
        "design_summary": ((mix.extra or {}).get("design_summary") or {}).get("points") or None,
        "residuals": [r for r in residuals if r["specimen_id"] in chosen],
        "residual_summary": _residual_summary(residuals),
        "qc": qc,
    }
    data["replicates"] = replicate_warnings(conn, [mix.id], limits.GMM_D2S, limits.GMB_D2S)
    data["warnings"] = _warnings(mix, vol, by_flag, model_section, residuals, data["replicates"],
                                 _calibration_diagnostics(conn, calibration_version, mix.id, list(rows)), left_out)
    return Sheet(data=data, curves=curves, predicted=predicted, band=band.result() if band else None,
                 drawn=tuple(latest) if latest is not None else None)


def _date_span(dates: list[str]) -> dict:
    """``first_date`` and ``last_date`` of the charted specimens and samples (None: none)."""
    return {"first_date": min(dates) if dates else None, "last_date": max(dates) if dates else None}


def _gmm_sources(points: list[dict]) -> list[dict]:
    """How many charted specimens took their Gmm from each source (labtool.store.gmm)."""
    counts: dict = {}
    for p in points:
        kind = p["gmm_source"] or "none"
        counts[kind] = counts.get(kind, 0) + 1
    return [{"kind": k, "n": n} for k, n in counts.items()]


def nothing_to_show(sheet: Sheet) -> str | None:
    """Why a mix sheet would show no measured number (the mix has specimens, but none gives
    %Gmm, Gmb at Ndes or any volumetric quantity); None when it has something to show."""
    d = sheet.data
    if d["header"].get("kind") != "mix" or (not d["specimens"] and not d["left_out"]):
        return None
    from labtool.volumetrics.analysis import SPECIMEN_QUANTITIES

    vol = d["volumetrics"]
    if any(vol.get(k) is not None for k in SPECIMEN_QUANTITIES):
        return None
    na = vol.get("not_available", {})
    why = na.get("pct_gmm_ndes") or na.get("vma") or "no specimen gives a value"
    if not vol.get("n_specimens") and d["left_out"]:
        why = "; ".join(f"{x['id']} left out: {x['reason']}" for x in d["left_out"][:LISTED_IDS])
    return (f"mix {d['mix']['id']}: nothing to show: its specimens give no %Gmm, Gmb or volumetric value "
            f"({why.removeprefix('not available: ')})")


def _residual_summary(residuals: list[dict]) -> dict | None:
    """RMSE over every specimen of the mix: count, mean, largest and how many exceed
    REPRESENT_RMSE_PCT."""
    rmse = [r["rmse"] for r in residuals if r["rmse"] is not None]
    if not rmse:
        return None
    return {"n": len(rmse), "mean_rmse": float(np.mean(rmse)), "max_rmse": float(np.max(rmse)),
            "not_represented": sum(1 for x in rmse if x > REPRESENT_RMSE_PCT)}


def specimen_sheet(conn, specimen_id: str, *, criteria=None, lab: dict | str | None = None, date: str,
                   ndes: int | None = None, model: str = "calibrated") -> Sheet:
    """A one-specimen sheet: the specimen's curve against its mix's prediction, and its
    own volumetrics and checks."""
    from labtool.store.queries import load_curve

    curve = load_curve(conn, specimen_id)
    full = mix_sheet(conn, curve.mix_id, criteria=criteria, lab=lab, date=date, ndes=ndes,
                     specimens=Selection("ids", None, ids=(specimen_id,)), model=model)
    d = full.data
    vol = next((v for v in d["specimen_volumetrics"] if v["specimen_id"] == specimen_id), None)
    if vol is None:  # left out of the mix's means: its own numbers still belong on its sheet
        from labtool.store.queries import load_mix_as_used
        from labtool.volumetrics import specimen_volumetrics
        vol = specimen_volumetrics(curve, load_mix_as_used(conn, curve.mix_id), criteria, ndes)
    spec = next(s for s in d["specimens"] if s["id"] == specimen_id)
    residuals = [r for r in d["residuals"] if r["specimen_id"] == specimen_id]
    mix = d["mix"]
    def about_this(text: str) -> bool:
        if not text.startswith("specimen"):
            return True  # about the mix
        who = text.split(": ", 1)[0].split(" ", 1)[1]
        return specimen_id in who.split(", ")

    warnings = [w for w in d["warnings"] if about_this(w["text"])]
    from labtool.volumetrics import load_criteria
    crit = load_criteria(criteria)  # found and read already by mix_sheet
    data = dict(d, header=dict(d["header"], kind="specimen", id=specimen_id, mix_id=mix["id"]),
                specimens=[spec], volumetrics=vol, specimen_volumetrics=[vol], residuals=residuals,
                volumetric_rows=quantity_rows(vol, VOLUMETRIC_ROWS, crit),
                index_rows=quantity_rows(vol, INDEX_ROWS, crit),
                warnings=warnings, qc=None, selection=dict(d["selection"], summary=False, drawn=None))
    return Sheet(data=data, curves=[curve], predicted=full.predicted)
