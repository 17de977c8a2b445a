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

from labtool.errors import LabtoolError
from labtool.model import (DEFAULT_PHI0, ModelInputError, ModelOptions, Prediction, mix_inputs,
                           parse_option_assignments, predict_curve)
from labtool.store.queries import load_mix

from .result import Z95, Calibration, basis_value
from .store import active_calibration, load_calibration

DEFAULT_GYRATIONS = 300


@dataclass(frozen=True)
class MixPrediction:
    """A model prediction for a mix, the calibration behind it and its uncertainty band.

    ``band_low_pct_gmm`` / ``band_high_pct_gmm`` are a 95 % band of the predicted mean curve
    from the calibration's uncertainty in tau_rp(r50) and in the phi0 relation (combined to
    first order; the pooled Eq. 7 parameters' uncertainty is not included). They are None
    without a calibration. Inputs the user fixed (``--phi0``, ``--option tau_rp=``)
    contribute no width.
    """

    prediction: Prediction
    calibration_version: int | None
    phi0: float
    phi0_source: str
    phi0_stderr: float | None = None
    tau_rp: float | None = None
    tau_rp_stderr: float | None = None
    band_low_pct_gmm: np.ndarray | None = None
    band_high_pct_gmm: np.ndarray | None = None
    warnings: list = field(default_factory=list)

    def to_json_dict(self) -> dict:
        out = self.prediction.to_json_dict()
        out["calibration_version"] = self.calibration_version
        out["phi0"] = {"value": self.phi0, "stderr": self.phi0_stderr, "source": self.phi0_source}
        out["tau_rp"] = {"value": self.tau_rp, "stderr": self.tau_rp_stderr,
                         "source": self.prediction.inputs["tau_rp"]["source"]}
        out["warnings"] = list(self.warnings)
        out["band"] = None if self.band_low_pct_gmm is None else {
            "level": 0.95, "what": "mean curve; from tau_rp(r50) and phi0-relation uncertainty",
            "low_pct_gmm": self.band_low_pct_gmm.tolist(),
            "high_pct_gmm": self.band_high_pct_gmm.tolist()}
        return out

    def csv_rows(self) -> list[list]:
        """The model's CSV rows plus ``band_low_pct_gmm,band_high_pct_gmm`` (empty without a
        calibration)."""
        rows = self.prediction.csv_rows()
        rows[0] = rows[0] + ["band_low_pct_gmm", "band_high_pct_gmm"]
        for k, row in enumerate(rows[1:]):
            if self.band_low_pct_gmm is None:
                row += ["", ""]
            else:
                row += [float(self.band_low_pct_gmm[k]), float(self.band_high_pct_gmm[k])]
        return rows


def resolve_calibration(conn: sqlite3.Connection, version: int | None) -> Calibration | None:
    """The named version, else the active one, else None."""
    if version is not None:
        return load_calibration(conn, version)
    return active_calibration(conn)


def predict_mix(conn: sqlite3.Connection, mix_id: str, gyrations=DEFAULT_GYRATIONS, *,
                phi0: float | None = None, phi0_source: str = "--phi0", overrides=(),
                calibration_version: int | None = None) -> MixPrediction:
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

    Raises
    ------
    LabtoolError
        Unknown mix or version, bad option, or an input the model refuses (one message).
    """
    mix = load_mix(conn, mix_id)
    cal = resolve_calibration(conn, calibration_version)
    try:
        base = cal.model_options() if cal is not None else ModelOptions()
        options = parse_option_assignments(list(overrides), base=base)
        inputs = mix_inputs(mix, options)
        phi0_se = None
        if phi0 is not None:
            phi0_value, phi0_se = float(phi0), 0.0
        elif cal is not None:
            phi0_value, phi0_se, phi0_source = cal.phi0_for(inputs)
        else:
            phi0_value, phi0_source = DEFAULT_PHI0, "DEFAULT_PHI0 (no calibration)"
        pred = predict_curve(mix, gyrations, options, phi0=phi0_value, phi0_source=phi0_source)
    except (ModelInputError, ValueError) as exc:
        raise LabtoolError(f"predict {mix_id}: {exc}") from None
    tau = float(pred.inputs["tau_rp"]["value"])
    warnings = list(pred.warnings)
    tau_se = None
    low = high = None
    if cal is not None:
        # tau_rp fixed by the user (a value, or a polynomial of their own) adds no width.
        fixed_tau = options.tau_rp is not None or \
            tuple(options.tau_rp_poly) != tuple(cal.tau_rp_curve.coefficients)
        tau_se = 0.0 if fixed_tau else cal.tau_rp_for(inputs.r50_mm)[1]
        x = basis_value(inputs, cal.phi0_relation.basis)
        if phi0 is None and not cal.phi0_relation.inside(x):
            warnings.append(f"mix {mix_id}: {cal.phi0_relation.basis} = {x:.3f} lies "
                            f"outside the range the phi0 relation of {cal.label} was fitted on "
                            f"({cal.phi0_relation.x_range[0]:.3f}-{cal.phi0_relation.x_range[1]:.3f})")
        unknown = [what for what, se in (("phi0 relation", phi0_se), ("tau_rp(r50) curve", tau_se))
                   if not math.isfinite(se)]
        if unknown:
            # e.g. a relation through as many points as coefficients: its error is unknown.
            warnings.append(f"mix {mix_id}: no 95 % band: the {' and the '.join(unknown)} of "
                            f"{cal.label} has no standard error (fitted on as many specimens as "
                            "coefficients, or not fitted)")
            phi0_se = phi0_se if math.isfinite(phi0_se) else None
            tau_se = tau_se if math.isfinite(tau_se) else None
        else:
            # First order: d phi/d phi0 = g_vp; d phi/d tau_rp = dphi_rp·d xi/d tau_rp (Eq. 9).
            n = pred.gyration
            dphi_dtau = -pred.dphi_rp * n / (n + tau) ** 2
            g_vp = pred.phi_vp / phi0_value
            half = Z95 * 100.0 * np.sqrt((g_vp * phi0_se) ** 2 + (dphi_dtau * tau_se) ** 2)
            low, high = pred.pct_gmm - half, pred.pct_gmm + half
    return MixPrediction(prediction=pred, calibration_version=None if cal is None else cal.version,
                         phi0=phi0_value, phi0_source=phi0_source, phi0_stderr=phi0_se, tau_rp=tau,
                         tau_rp_stderr=tau_se, band_low_pct_gmm=low, band_high_pct_gmm=high,
                         warnings=warnings)
