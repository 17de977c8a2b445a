"""Predict a stored mix with the active (or a named) calibration, with an uncertainty band.

Precedence of each input: the user's ``--phi0`` / ``--option`` first, then the calibration,
then the model defaults (``DEFAULT_PHI0``, the Table 1 tau_rp parabola, Eq. 7's paper
values). Every prediction names the calibration version it used (None for the defaults).
"""

from __future__ import annotations


import math
import sqlite3
from dataclasses import dataclass, field

import numpy as np

from labtool.errors import InvalidInput
from labtool.model import (DEFAULT_PHI0, ModelInputError, ModelOptions, Prediction, mix_inputs,
                           parse_option_assignments, predict_curve)
from labtool.store.queries import load_mix_as_used

from .result import DOMAIN_SLACK, Calibration, basis_value
from .store import active_calibration, load_calibration

DEFAULT_GYRATIONS = 300


@dataclass(frozen=True)
class MixPrediction:
    """A model prediction for a mix, the calibration behind it and its uncertainty band.

    ``band_low_pct_gmm`` / ``band_high_pct_gmm`` are a 95 % prediction interval for one new
    specimen of a mix the calibration did not see, sized from the calibration's held-out
    errors (:func:`labtool.calibration.crossval.prediction_band`: mix-to-mix and
    specimen-to-specimen parts, Student's t at Welch–Satterthwaite degrees of freedom; versions
    stored before it: held-out RMS error × t with one degree of freedom per fold). None without a
    calibration, or when the calibration has no held-out errors (fewer than two mixes).
    ``band_note`` says what the band is in words (the sheet prints it).
    """

    prediction: Prediction
    calibration_version: int | None
    phi0: float
    phi0_source: str
    phi0_stderr: float | None = None
    phi0_interval: tuple | None = None
    """95 % prediction interval of phi0 for a new mix (from the calibration), or None."""
    tau_rp: float | None = None
    tau_rp_stderr: float | None = None
    band_low_pct_gmm: np.ndarray | None = None
    band_high_pct_gmm: np.ndarray | None = None
    band_note: str | None = None
    outside: tuple[str, ...] = ()
    """What of this mix lies outside the calibration's range (``r50``, ``packing index``)."""
    skill: dict | None = None
    """The calibration's held-out skill: ``overall`` RMSEs (model, log-linear, mean curve,
    mean shape) and ``this_mix`` (its row when the mix was among those held out), or None."""
    warnings: list = field(default_factory=list)

    @property
    def skill_statement(self) -> str | None:
        """One plain sentence on whether the prediction has shown skill held out."""
        o = (self.skill or {}).get("overall") or {}
        h = o.get("rmse_hybrid")
        if h is None:
            return None
        rivals = {"a straight line in log N": o.get("rmse_loglinear"),
                  "the other mixes' average curve": o.get("rmse_mean_curve"),
                  "that average curve started at the model's starting density": o.get("rmse_mean_shape")}
        worse = [name for name, v in rivals.items() if v is not None and h >= v]
        caveat = ""
        if self.outside:
            caveat = (f" This mix lies outside the mixes the calibration was fitted on ({'; '.join(self.outside)}): "
                      "its curve is an extrapolation and its own error may be larger.")
        if worse:
            return ("No demonstrated skill: predicting mixes left out of the calibration, the model "
                    f"did no better ({h:.2f} %Gmm typical error) than {' or '.join(worse)}." + caveat)
        best = min(v for v in rivals.values() if v is not None) if any(v is not None for v in rivals.values()) else None
        return ("Predicting mixes left out of the calibration, the model did better "
                f"({h:.2f} %Gmm typical error) than the simple alternatives"
                + (f" (best {best:.2f} %Gmm)" if best is not None else "") + "." + caveat)

    @property
    def extrapolation(self) -> str | None:
        """Why this curve is not a prediction the lab's data back (None when it is): no
        calibration, no held-out errors, or a mix outside the calibration's domain."""
        if self.calibration_version is None:
            return "no calibration in the store, so the curve has no held-out evidence of its error"
        if self.band_low_pct_gmm is None:
            return "the calibration has no held-out error to size an interval (it needs two mixes)"
        if self.outside:
            return "this mix lies outside the mixes the calibration was fitted on: " + "; ".join(self.outside)
        return None

    def to_json_dict(self) -> dict:
        out = self.prediction.to_json_dict()
        out["calibration_version"] = self.calibration_version
        out["phi0"] = {"value": self.phi0, "stderr": self.phi0_stderr, "source": self.phi0_source,
                       "interval_95": None if self.phi0_interval is None else list(self.phi0_interval)}
        out["tau_rp"] = {"value": self.tau_rp, "stderr": self.tau_rp_stderr,
                         "source": self.prediction.inputs["tau_rp"]["source"]}
        out["warnings"] = list(self.warnings)
        out["extrapolation"] = self.extrapolation
        out["outside_calibration"] = list(self.outside)
        out["skill"] = self.skill
        out["band"] = None if self.band_low_pct_gmm is None or self.band_high_pct_gmm is None else {
            "level": 0.95, "what": self.band_note,
            "low_pct_gmm": self.band_low_pct_gmm.tolist(),
            "high_pct_gmm": self.band_high_pct_gmm.tolist()}
        return out

    def csv_rows(self) -> list[list]:
        """The model's CSV rows plus ``band_low_pct_gmm,band_high_pct_gmm`` (empty without a
        calibration)."""
        rows = self.prediction.csv_rows()
        rows[0] = rows[0] + ["band_low_pct_gmm", "band_high_pct_gmm"]
        for k, row in enumerate(rows[1:]):
            if self.band_low_pct_gmm is None or self.band_high_pct_gmm is None:
                row += ["", ""]
            else:
                row += [float(self.band_low_pct_gmm[k]), float(self.band_high_pct_gmm[k])]
        return rows


def resolve_calibration(conn: sqlite3.Connection, version: int | None) -> Calibration | None:
    """The named version, else the active one, else None."""
    if version is not None:
        return load_calibration(conn, version)
    return active_calibration(conn)


def recorded_loading(conn: sqlite3.Connection, mix_id: str, specimen_id: str | None = None
                     ) -> tuple[list[str], str | None]:
    """The compactor settings to predict with, as ``NAME=VALUE`` options, and where they
    came from: the specimen's recorded pressure and angle, else the median of those recorded
    on the mix's specimens; ([], None) when none were recorded (the options' 600 kPa and
    1.25° then stand)."""
    if specimen_id is not None:
        rows = conn.execute("SELECT pressure_kpa, angle_deg FROM specimens WHERE id = ?", (specimen_id,)).fetchall()
        where = f"recorded on specimen {specimen_id}"
    else:
        rows = conn.execute("SELECT pressure_kpa, angle_deg FROM specimens WHERE mix_id = ?", (mix_id,)).fetchall()
        where = f"median of those recorded on the specimens of {mix_id}"
    out = []
    for option, column in (("sigma_kpa", "pressure_kpa"), ("angle_deg", "angle_deg")):
        values = [r[column] for r in rows if r[column] is not None and r[column] > 0]
        if values:
            out.append(f"{option}={float(np.median(values)):.6g}")
    return out, (where if out else None)


def predict_mix(conn: sqlite3.Connection, mix_id: str, gyrations=DEFAULT_GYRATIONS, *,
                phi0: float | None = None, phi0_source: str = "--phi0", overrides=(),
                calibration_version: int | None = None, specimen_id: str | None = None) -> MixPrediction:
    """Predict the compaction curve of a stored mix from its design.

    Parameters
    ----------
    conn : sqlite3.Connection
    mix_id : str
    gyrations : int or array_like
        An int n for N = 1..n (default 300), or gyration numbers >= 0.
    phi0 : float, optional
        Starting volume fraction; default from the calibration's phi0 relation, else
        :data:`labtool.model.DEFAULT_PHI0`.
    phi0_source : str
        Where a given ``phi0`` came from, reported with the inputs (``"--phi0"``, or
        ``"specimen S1 at N = 0"`` when predicting a measured specimen).
    overrides : list of str
        ``NAME=VALUE`` model options, applied on top of the calibration.
    calibration_version : int, optional
        A stored version; default the active one (none: the model defaults).
    specimen_id : str, optional
        Predict with this specimen's recorded pressure and angle (default: the median of
        those recorded on the mix's specimens); ``overrides`` still win.

    Raises
    ------
    LabtoolError
        Unknown mix or version, bad option, or an input the model refuses (one message).
    """
    mix = load_mix_as_used(conn, mix_id)  # the one Gmm rule (a trial without Rice: its series')
    cal = resolve_calibration(conn, calibration_version)
    try:
        base = cal.model_options() if cal is not None else ModelOptions()
        loading, loading_source = recorded_loading(conn, mix_id, specimen_id)
        options = parse_option_assignments(loading + list(overrides), base=base)
        inputs = mix_inputs(mix, options)
        phi0_se = None
        if phi0 is not None:
            phi0_value, phi0_se = float(phi0), 0.0
        elif cal is not None:
            phi0_value, phi0_se, phi0_source = cal.phi0_for(inputs)
        else:
            phi0_value, phi0_source = DEFAULT_PHI0, "DEFAULT_PHI0 (no calibration)"
        pred = predict_curve(mix, gyrations, options, phi0=phi0_value, phi0_source=phi0_source)
        given = {o.split("=", 1)[0].strip() for o in overrides}
        for option, unit in (("sigma_kpa", "kPa"), ("angle_deg", "deg")):
            source = "--option" if option in given else (
                loading_source if any(o.startswith(option + "=") for o in loading) else "model default")
            pred.inputs[option] = {"value": getattr(options, option), "unit": unit, "source": source}
    except (ModelInputError, ValueError) as exc:
        raise InvalidInput(f"predict {mix_id}: {exc}") from None
    tau = float(pred.inputs["tau_rp"]["value"])
    warnings = list(pred.warnings)
    tau_se = None
    low = high = note = interval = None
    outside: tuple[str, ...] = ()
    if cal is not None:
        fixed_tau = options.tau_rp is not None or \
            tuple(options.tau_rp_poly) != tuple(cal.tau_rp_curve.coefficients)
        tau_se = 0.0 if fixed_tau else cal.tau_rp_for(inputs.r50_mm)[1]
        tau_se = tau_se if math.isfinite(tau_se) else None
        phi0_se = phi0_se if phi0_se is not None and math.isfinite(phi0_se) else None
        x = basis_value(inputs, cal.phi0_relation.basis)
        if phi0 is None and not cal.phi0_relation.inside(x):
            warnings.append(f"mix {mix_id}: {cal.phi0_relation.basis} = {x:.3f} lies "
                            f"outside the range the phi0 relation of {cal.label} was fitted on "
                            f"({cal.phi0_relation.x_range[0]:.3f}-{cal.phi0_relation.x_range[1]:.3f})")
        interval = cal.phi0_interval(inputs) if phi0 is None else None
        domain = (cal.summary or {}).get("domain")
        if domain:
            outside = outside_domain(mix, inputs, domain)
        else:  # versions stored before the domain was recorded
            outside = tuple(name for name, inside in (
                (f"r50 {inputs.r50_mm:.2f} mm", cal.tau_rp_curve.inside(inputs.r50_mm)),
                (f"{cal.phi0_relation.basis.replace('_', ' ')} {x:.3f}", phi0 is not None or cal.phi0_relation.inside(x)))
                if not inside)
        if inputs.quantities["gsb"].source == "default":
            outside += (f"Gsb not given (the default {inputs.quantities['gsb'].value:g} was used)",)
        low, high, note, band_warnings = heldout_band(cal, pred.gyration, pred.pct_gmm,
                                                      phi0_given=phi0 is not None)
        warnings += [f"mix {mix_id}: {w}" for w in band_warnings]
    return MixPrediction(prediction=pred, calibration_version=None if cal is None else cal.version,
                         phi0=phi0_value, phi0_source=phi0_source, phi0_stderr=phi0_se,
                         phi0_interval=interval, tau_rp=tau,
                         tau_rp_stderr=tau_se, band_low_pct_gmm=low, band_high_pct_gmm=high,
                         band_note=note, outside=outside, skill=_skill_of(cal, mix_id), warnings=warnings)


DOMAIN_LABELS = {"r50_mm": ("r50", " mm", "{:.2f}"), "nmas_mm": ("NMAS", " mm", "{:g}"),
                 "packing_index": ("packing index", "", "{:.3f}"), "pb_pct": ("Pb", " %", "{:.2f}")}


def outside_domain(mix, inputs, domain: dict) -> tuple:
    """What of a mix lies outside a calibration's domain (``summary["domain"]``), each as
    plain words with the calibrated range: ("NMAS 25 mm (calibrated 12.5 mm)", ...)."""
    values = {"r50_mm": inputs.r50_mm, "packing_index": inputs.packing_index,
              "nmas_mm": mix.nmas_mm, "pb_pct": mix.pb_pct}
    out = []
    for key, (lo, hi) in domain.items():
        v = values.get(key)
        if v is None or key not in DOMAIN_LABELS:
            continue
        slack = DOMAIN_SLACK.get(key, 0.0)
        if lo - slack - 1e-9 <= v <= hi + slack + 1e-9:
            continue
        name, unit, fmt = DOMAIN_LABELS[key]
        span = fmt.format(lo) if lo == hi else f"{fmt.format(lo)}–{fmt.format(hi)}"
        out.append(f"{name} {fmt.format(v)}{unit} (calibrated {span}{unit})")
    return tuple(out)


def _skill_of(cal: Calibration | None, mix_id: str) -> dict | None:
    skill = ((cal.summary or {}).get("skill") if cal is not None else None) or {}
    if not skill.get("overall") or skill["overall"].get("rmse_hybrid") is None:
        return None
    mine = next((r for r in skill.get("mixes", []) if r["mix"] == mix_id), None)
    return {"overall": skill["overall"], "this_mix": mine}


def heldout_band(cal: Calibration, gyration, pct_gmm, *, phi0_given: bool = False):
    """The 95 % prediction interval around ``pct_gmm`` from the calibration's held-out
    errors: (low, high, what it is in words, warnings); (None, None, None, [why]) when the
    calibration holds no held-out errors.

    Between the held-out gyrations the RMS error is interpolated; before the first and
    after the last it is held at the nearest value (and a warning says so past the last)."""
    band = ((cal.summary or {}).get("skill") or {}).get("band")
    if not band or not band.get("gyration"):
        return None, None, None, [f"no prediction band: {cal.label} holds no held-out errors "
                                  "(it needs specimens of at least two mixes)"]
    n_ref = np.asarray(band["gyration"], float)
    n = np.asarray(gyration, float)
    if "half_width_pct_gmm" in band:
        half = np.interp(n, n_ref, np.asarray(band["half_width_pct_gmm"], float))
        how = (f"mix-to-mix and specimen-to-specimen error, Student's t with "
               f"{min(band['dof']):.1f}-{max(band['dof']):.1f} degrees of freedom")
    else:  # versions stored before the two-level band: held-out RMS error × t(folds)
        half = band["t_factor"] * np.interp(n, n_ref, np.asarray(band["rms_error_pct_gmm"], float))
        how = f"held-out RMS error × {band['t_factor']:.2f}"
    warnings = []
    if "dof" in band and min(band["dof"]) < 2:
        warnings.append(f"the prediction band rests on {band['n_mixes']} mixes: its mix-to-mix part has "
                        f"as little as {min(band['dof']):.1f} degrees of freedom, so it is wide; it "
                        "narrows as mixes are added to the calibration")
    if n.max() > n_ref.max():
        warnings.append(f"the prediction band beyond N = {int(n_ref.max())} holds the width of "
                        f"N = {int(n_ref.max())}: no held-out specimen was measured further")
    high = np.minimum(pct_gmm + half, 100.0)  # no specimen exceeds 100 %Gmm (no air voids)
    note = (f"95 % prediction interval for a new specimen of a mix not in calibration "
            f"{cal.label}, sized from the errors of predicting held-out mixes "
            f"({band['n_folds']} held out in turn; {how})")
    if phi0_given:
        note += "; phi0 was given, so the band (which includes the error of a predicted phi0) is wide"
    if np.any(pct_gmm + half > 100.0):
        note += "; its upper limit is capped at 100 %Gmm (no air voids)"
    return pct_gmm - half, high, note, warnings
