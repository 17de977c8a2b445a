"""What a calibration fits: each measured specimen with its mix's model terms, computed once.

g_vp (Eq. 4) and the Eq. 7 time scales depend on neither tau_rp nor phi0, so they are
evaluated here once per specimen; the fit then only re-evaluates Eq. 7's closed form (when
A, B, tau are pooled) and Eq. 9-10.
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
from dataclasses import dataclass

import numpy as np

from labtool.errors import InvalidInput
from labtool.model import MixInputs, ModelInputError, ModelOptions, mix_inputs, model_terms
from labtool.model.rearrangement import eq7_time
from labtool.records import Mix, SpecimenCurve
from labtool.store.queries import load_curve, load_mix, load_mix_as_used, mix_ids as all_mix_ids, specimen_rows
from labtool.store.status import exclusions, status_of
from labtool.volumetrics import load_criteria

PLATEAU_MIN_PCT_GMM = 98.5
"""A curve that ends at or above this %Gmm and has stopped densifying is a plateau: the
air-voids bound of Eq. 10 follows it, but its flat part says nothing about how fast the mix
compacts (and the unbounded reading, voids_bound=none, keeps rising through it) [%Gmm]."""

PLATEAU_SLOPE_RATIO = 1.0
"""Plateau when the late slope (per decade of N, upper half of log N) falls below the early
slope (lower half). Curves that keep densifying steepen in log N: 1.2-1.3 on every sample
and FHWA specimen below 98.5 %Gmm; the three 40RAP-P specimens give 0.59-0.95."""


@dataclass(frozen=True)
class SpecimenData:
    """A specimen ready to fit: measured phi over N = 1..Ndes and its model terms."""

    curve: SpecimenCurve
    mix: Mix
    inputs: MixInputs
    n: np.ndarray  # fitted gyrations (1..Ndes, as recorded)
    phi: np.ndarray  # measured phi_mix at n
    g_vp: np.ndarray
    dphi_rp: np.ndarray  # Eq. 8 with the options' A, B, tau
    t_star: np.ndarray  # (len(n), groups) Eq. 7 dimensionless time per size group
    psi: np.ndarray  # group mass fractions matching t_star's columns
    phi0_measured: float | None  # phi at N = 0 when recorded
    phi0_first: float  # phi at the first recorded gyration (fallback)
    nini: int | None
    ndes: int
    import_sha256: str
    content_sha256: str
    plateau: str | None  # why it is a plateau near 100 %Gmm, or None

    @property
    def id(self) -> str:
        return self.curve.id

    @property
    def mix_id(self) -> str:
        return self.curve.mix_id

    @property
    def r50_mm(self) -> float:
        return float(self.inputs.r50_mm)


def plateau_reason(n: np.ndarray, pct: np.ndarray) -> str | None:
    """Why a measured curve is a plateau near 100 %Gmm (None if it is not)."""
    if pct.size < 6 or np.nanmax(pct) < PLATEAU_MIN_PCT_GMM:
        return None
    logn = np.log10(n)
    mid = 0.5 * (logn[0] + logn[-1])
    early, late = logn <= mid, logn >= mid
    if early.sum() < 3 or late.sum() < 3:
        return None
    s_early = np.polyfit(logn[early], pct[early], 1)[0]
    s_late = np.polyfit(logn[late], pct[late], 1)[0]
    if s_early > 0 and s_late < PLATEAU_SLOPE_RATIO * s_early:
        return (f"reaches {np.nanmax(pct):.1f} %Gmm and flattens (late slope {s_late:.2f} vs early "
                f"{s_early:.2f} %Gmm per decade of N): a plateau near 100 %Gmm, whose flat part "
                "carries no information on the compaction rates")
    return None


def specimen_data(curve: SpecimenCurve, mix: Mix, inputs: MixInputs, options: ModelOptions,
                  import_sha256: str, content_sha256: str) -> SpecimenData | str:
    """Prepare one specimen; returns a reason string when it cannot be used."""
    levels = load_criteria(None).levels(mix.traffic_mesal, mix.ndes,
                                        None if mix.ndes or mix.traffic_mesal else curve.gyration_target)
    n_all = np.asarray(curve.gyration, dtype=float)
    pct_all = np.asarray(curve.pct_gmm, dtype=float)
    ok = np.isfinite(pct_all)
    if not ok.any():
        return "no %Gmm (no Gmm for its mix)"
    ndes = int(levels.ndes) if levels else int(n_all[ok].max())
    use = ok & (n_all >= 1) & (n_all <= ndes)
    if use.sum() < 3:
        return f"fewer than 3 gyrations with %Gmm in N = 1..{ndes}"
    n = n_all[use]
    phi = pct_all[use] / 100.0
    zero = ok & (n_all == 0)
    phi0_measured = float(pct_all[zero][0] / 100.0) if zero.any() else None
    terms = model_terms(inputs, n, options)
    t_star, psi = eq7_time(terms.time_s, inputs.groups, options.rp_length, options.rp_time, n)
    return SpecimenData(
        curve=curve, mix=mix, inputs=inputs, n=n, phi=phi, g_vp=terms.g_vp, dphi_rp=terms.dphi_rp,
        t_star=t_star, psi=psi, phi0_measured=phi0_measured,
        phi0_first=float(phi[0]), nini=int(levels.nini) if levels else None, ndes=ndes,
        import_sha256=import_sha256, content_sha256=content_sha256,
        plateau=plateau_reason(n, pct_all[use]))


DESIGN_SUMMARY_FLAG = "design_summary"
"""Flag of the sparse curve a mix's design summary becomes (never a specimen log)."""


def summary_id(mix_id: str) -> str:
    """The id a mix's design summary goes by in calibrations: 'MIX (design summary)'."""
    return f"{mix_id} (design summary)"


def design_summary_data(mix: Mix, inputs: MixInputs, options: ModelOptions) -> SpecimenData | None:
    """A mix's design summary (its design specimens' %Gmm at Nini, Ndes, Nmax, from the mix
    design; docs/import-formats.md) as a sparse curve to fit, or None when it has fewer than
    two points. It has no N = 0 reading: phi0 comes from the calibration's phi0 relation."""
    points = ((mix.extra or {}).get("design_summary") or {}).get("points") or []
    if len(points) < 2:
        return None
    n = np.asarray([p[0] for p in points], dtype=float)
    pct = np.asarray([p[1] for p in points], dtype=float)
    curve = SpecimenCurve(id=summary_id(mix.id), mix_id=mix.id, gyration=n, pct_gmm=pct,
                          gmm=mix.gmm, flags=(DESIGN_SUMMARY_FLAG,))
    terms = model_terms(inputs, n, options)
    t_star, psi = eq7_time(terms.time_s, inputs.groups, options.rp_length, options.rp_time, n)
    digest = hashlib.sha256(json.dumps(points).encode("utf-8")).hexdigest()
    levels = (mix.extra or {})["design_summary"]
    return SpecimenData(
        curve=curve, mix=mix, inputs=inputs, n=n, phi=pct / 100.0, g_vp=terms.g_vp,
        dphi_rp=terms.dphi_rp, t_star=t_star, psi=psi, phi0_measured=None,
        phi0_first=float(pct[0] / 100.0), nini=levels.get("nini"), ndes=int(mix.ndes or n[-1]),
        import_sha256=digest, content_sha256=digest, plateau=None)


def specimen_options(options: ModelOptions, pressure_kpa, angle_deg) -> ModelOptions:
    """The options with a specimen's recorded vertical pressure [kPa] and angle [deg] (None
    or non-positive: not recorded, the options' value stands)."""
    changes = {}
    if pressure_kpa is not None and pressure_kpa > 0:
        changes["sigma_kpa"] = float(pressure_kpa)
    if angle_deg is not None and angle_deg > 0:
        changes["angle_deg"] = float(angle_deg)
    return options.with_overrides(**changes) if changes else options


def load_specimens(conn: sqlite3.Connection, options: ModelOptions, mix_ids=None
                   ) -> tuple[list[SpecimenData], list[tuple[str, str]]]:
    """Every specimen of the store (or of ``mix_ids``) that can be fitted, sorted by id, and
    the (specimen, reason) of those that cannot."""
    rows = []
    if mix_ids:
        for m in sorted(set(mix_ids)):
            load_mix(conn, m)  # unknown mix -> one clear error
            rows += specimen_rows(conn, m)
    else:
        rows = specimen_rows(conn)
    rows = sorted(rows, key=lambda r: r["id"])
    shas = dict(conn.execute("SELECT id, sha256 FROM imports").fetchall())
    excluded = exclusions(conn)
    inputs_of: dict[tuple, MixInputs | str]  # (mix, pressure, angle) -> the model's inputs, or why not
    mixes, inputs_of, skipped, out = {}, {}, [], []
    for r in rows:
        mix_id = r["mix_id"]
        if mix_id not in mixes:
            mixes[mix_id] = load_mix_as_used(conn, mix_id)  # the one Gmm rule
        # Each specimen is modelled at the pressure and angle it was compacted at (when the
        # log records them): both enter Eq. 4's time scale and Eq. 5's K.
        mine = specimen_options(options, r["pressure_kpa"], r["angle_deg"])
        key = (mix_id, mine.sigma_kpa, mine.angle_deg)
        if key not in inputs_of:
            try:
                inputs_of[key] = mix_inputs(mixes[mix_id], mine)
            except (ModelInputError, ValueError) as exc:
                inputs_of[key] = str(exc)
        inputs = inputs_of[key]
        if isinstance(inputs, str):
            skipped.append((r["id"], f"model cannot use mix {mix_id}: {inputs}"))
            continue
        curve = load_curve(conn, r["id"])
        # The same specimens a mix's means leave out: excluded by the user, a height log
        # without a measured Gmb (%Gmm not corrected), an invalid SSD Gmb.
        left_out = status_of(curve, excluded, r["absorption_pct"])
        if left_out is not None:
            skipped.append((r["id"], left_out["reason"]))
            continue
        try:
            prepared = specimen_data(curve, mixes[mix_id], inputs,
                                     options, shas.get(r["import_id"], ""), r["content_sha256"])
        except ModelInputError as exc:  # the model refuses this mix's inputs: leave it out, say why
            prepared = f"model cannot use mix {mix_id}: {exc}"
        if isinstance(prepared, str):
            skipped.append((r["id"], prepared))
        else:
            out.append(prepared)
    # Design summaries are calibration data too (one sparse curve per mix that has one).
    for mix_id in (sorted(set(mix_ids)) if mix_ids else all_mix_ids(conn)):
        mix = mixes.get(mix_id) or load_mix_as_used(conn, mix_id)
        if not (mix.extra or {}).get("design_summary"):
            continue
        if options.compaction != "terminal":
            skipped.append((summary_id(mix_id), "design summaries calibrate the terminal reading of "
                            "Eq. 10 only (compaction=terminal)"))
            continue
        try:
            inputs = mix_inputs(mix, options)
        except (ModelInputError, ValueError) as exc:
            skipped.append((summary_id(mix_id), f"model cannot use mix {mix_id}: {exc}"))
            continue
        summary = design_summary_data(mix, inputs, options)
        if summary is not None:
            out.append(summary)
    out.sort(key=lambda s: s.id)
    if not out:
        what = f"mixes {', '.join(sorted(set(mix_ids)))}" if mix_ids else "the store"
        reasons = "; ".join(f"{s}: {why}" for s, why in skipped[:5])
        raise InvalidInput(f"calibrate: no specimen of {what} has a measured curve to fit"
                           + (f" ({reasons})" if reasons else "; import SGC logs first"))
    return out, skipped


def inputs_hash(specimens: list[SpecimenData], settings: dict, options: dict) -> str:
    """sha256 over what determines a calibration: the specimens as imported, the settings
    and the model options (so an unchanged rerun is recognised)."""
    payload = {"specimens": [[s.id, s.content_sha256, s.import_sha256] for s in specimens],
               "settings": settings, "options": options}
    text = json.dumps(payload, sort_keys=True, default=lambda o: list(o) if isinstance(o, tuple) else str(o))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def finite_or_none(x) -> float | None:
    """``x`` as a float, or None when it is missing, NaN or infinite (for JSON output).

    Parameters
    ----------
    x : float or None

    Returns
    -------
    float or None
    """
    return float(x) if x is not None and math.isfinite(float(x)) else None
