"""Held-out skill of the hybrid model against two baselines, and the prediction band sized
from the held-out errors.

For each fold (one mix, or a group of mixes when there are many): calibrate on the other
mixes, predict the left-out specimens from their mix design alone (phi0 from the phi0
relation, tau_rp from ln tau_rp(r50), the pooled parameters) and compare with the
measurements over N = 1..Ndes. Baselines, fitted on the same training specimens:

- log-linear: %Gmm = C1 + k·log10(N), C1 and k regressed on r50 like the tau_rp curve;
- mean curve: the mean %Gmm(N) of the training mixes (each mix's mean curve, then the mean
  over mixes), the answer of someone who has seen the other mixes and knows nothing of this
  one;
- mean shape with the hybrid's phi0 (reported, not a gate): the mean curve shifted to start
  at the phi0 the hybrid model predicts, which separates the value of the model's *shape*
  from the value of its phi0.

The band (:func:`prediction_band`) is a 95 % prediction interval for one new specimen of a
mix the calibration has not seen, from the held-out errors at each gyration split into a
mix-to-mix and a specimen-to-specimen part (docs/calibration.md "The band").
"""

from __future__ import annotations

import numpy as np
from scipy.stats import t as student_t

from labtool.model import voids_bound, xi

from .data import SpecimenData
from .fit import dphi_rp_pooled, g_vp_scaled
from .terminal import specimen_curve

LEAVE_ONE_OUT_MIXES = 10
"""Up to this many mixes, each mix is held out in turn."""
MAX_FOLDS = 5
"""More mixes than LEAVE_ONE_OUT_MIXES are held out in this many groups (mixes sorted by id,
dealt in turn), so a store of hundreds of mixes calibrates in bounded time: the held-out
skill then costs about MAX_FOLDS times the fit (bench/calibration_speed.py)."""


def loglinear_fit(s: SpecimenData):
    """(C1, k) and their standard errors for %Gmm = C1 + k·log10(N) over the fitted N."""
    x = np.log10(s.n)
    v = np.vander(x, 2)
    y = 100.0 * s.phi
    coef, *_ = np.linalg.lstsq(v, y, rcond=None)
    r = y - v @ coef
    s2 = float(r @ r) / max(x.size - 2, 1)
    cov = s2 * np.linalg.inv(v.T @ v)
    k, c1 = coef
    return c1, k, max(np.sqrt(cov[1, 1]), 1e-6), max(np.sqrt(cov[0, 0]), 1e-6)


def hybrid_pct_gmm(cal, s: SpecimenData, options) -> tuple[np.ndarray, float, float]:
    """The calibration's prediction of a specimen from its mix design alone: (%Gmm at s.n,
    phi0, tau_rp). Eq. 10 with phi0 from the phi0 relation, tau_rp from the curve, and the
    pooled eta_scale (Eq. 6a) and Eq. 7 parameters; g_vp is rescaled, not re-solved."""
    g = {name: p.value for name, p in cal.parameters.items()}
    if "terminal_c" in g:  # the terminal reading: pooled values, phi0 from the relation
        phi, phi0, _ = specimen_curve(s, g, options, own_phi0=False)
        return 100.0 * phi, phi0, g["tau_rp"]
    phi0, _, _ = cal.phi0_for(s.inputs)
    tau, _ = cal.tau_rp_for(s.r50_mm)
    tau = max(tau, 1e-6)
    gvp = g_vp_scaled(s, g.get("eta_scale", options.eta_scale), options)
    dphi = dphi_rp_pooled(s, g["rp_a"], g["rp_b"], g["rp_tau"])
    return 100.0 * voids_bound(phi0 * gvp + xi(s.n, tau) * dphi, options), phi0, tau


def log_interp(n, n_ref, y_ref) -> np.ndarray:
    """y at gyrations n from points (n_ref, y_ref), linear in log10 N, extended beyond the
    points along the nearest segment (a design summary has only Nini, Ndes and Nmax)."""
    x, xr, yr = np.log10(np.asarray(n, float)), np.log10(np.asarray(n_ref, float)), np.asarray(y_ref, float)
    if xr.size == 1:
        return np.full(x.shape, yr[0])
    y = np.interp(x, xr, yr)
    lo, hi = x < xr[0], x > xr[-1]
    y[lo] = yr[0] + (x[lo] - xr[0]) * (yr[1] - yr[0]) / (xr[1] - xr[0])
    y[hi] = yr[-1] + (x[hi] - xr[-1]) * (yr[-1] - yr[-2]) / (xr[-1] - xr[-2])
    return y


def mean_curve(train: list[SpecimenData]) -> tuple[np.ndarray, np.ndarray, float]:
    """(N, mean %Gmm over the mixes of their mean curves, mean %Gmm at N = 0 of those with
    a reading) on every gyration any training specimen has; each mix's mean curve is taken
    on its own gyrations and read at the others linearly in log N (:func:`log_interp`)."""
    n = np.asarray(sorted(set().union(*[set(s.n.tolist()) for s in train])), float)
    by_mix: dict[str, list] = {}
    for s in train:
        by_mix.setdefault(s.mix_id, []).append(s)
    curves, starts = [], []
    for group in by_mix.values():
        common = np.asarray(sorted(set.intersection(*[set(s.n.tolist()) for s in group])), float)
        own = np.mean([100.0 * s.phi[np.searchsorted(s.n, common)] for s in group], axis=0)
        curves.append(log_interp(n, common, own))
        zero = [100.0 * s.phi0_measured for s in group if s.phi0_measured is not None]
        if zero:
            starts.append(float(np.mean(zero)))
    return n, np.mean(curves, axis=0), float(np.mean(starts)) if starts else float("nan")


def folds(mixes: list[str]) -> list[list[str]]:
    """One mix per fold up to LEAVE_ONE_OUT_MIXES mixes, else MAX_FOLDS groups dealt in turn."""
    if len(mixes) <= LEAVE_ONE_OUT_MIXES:
        return [[m] for m in mixes]
    return [mixes[k::MAX_FOLDS] for k in range(MAX_FOLDS)]


def _bounded(pct_gmm, options) -> np.ndarray:
    """A baseline's %Gmm held below 100 by the model's air-voids bound."""
    return 100.0 * voids_bound(np.asarray(pct_gmm, float) / 100.0, options)


def _rms(chunks) -> float | None:
    chunks = [c for c in chunks if c.size]
    return float(np.sqrt(np.mean(np.concatenate(chunks) ** 2))) if chunks else None


def prediction_band(errors: dict, n_mixes: int, n_train: float) -> dict:
    """95 % prediction interval for one new specimen of an unseen mix, at each gyration, from
    held-out errors ``errors[N][mix] = [predicted - measured %Gmm of each specimen]``.

    Two-level error model: e = u (the mix's own error, variance B for a mix mean) + w (a
    specimen's scatter about its mix, variance S). With k mixes held out in turn:

    - S = sum of squared deviations from each mix's mean error / sum(n_m - 1), dof k·(n - 1);
    - MS = mean over mixes of (mix mean error)²; a held-out mix is predicted by a calibration
      on ``n_train`` mixes, whose own estimates add B/n_train, so B = MS / (1 + 1/n_train),
      with k - 1 degrees of freedom;
    - a new specimen of a new mix, predicted from all ``n_mixes``, has variance
      V = B·(1 + 1/n_mixes) + S·(1 - 1/n), n the harmonic mean of the specimens per mix;
    - half-width = Student's t(97.5 %, dof)·sqrt(V), dof by Welch–Satterthwaite.

    Gyrations with errors from fewer than two mixes are left out (no mix-to-mix spread)."""
    gyrations, half, rms, sd_mix, sd_spec, dofs = [], [], [], [], [], []
    for n in sorted(errors):
        by_mix = [np.asarray(v, float) for v in errors[n].values()]
        k = len(by_mix)
        if k < 2:
            continue
        means = np.array([v.mean() for v in by_mix])
        sizes = np.array([v.size for v in by_mix])
        dof_w = int((sizes - 1).sum())
        s_w = float(sum(((v - v.mean()) ** 2).sum() for v in by_mix) / dof_w) if dof_w else 0.0
        b = float(np.mean(means ** 2)) / (1.0 + 1.0 / n_train)
        n_h = float(k / np.sum(1.0 / sizes))
        parts = [(b * (1.0 + 1.0 / n_mixes), k - 1), (s_w * (1.0 - 1.0 / n_h), dof_w)]
        v = sum(p for p, _ in parts)
        if v <= 0:
            continue
        dof = v ** 2 / sum(p ** 2 / d for p, d in parts if d > 0 and p > 0)
        gyrations.append(int(n))
        half.append(float(student_t.ppf(0.975, dof) * np.sqrt(v)))
        rms.append(float(np.sqrt(np.mean(np.concatenate(by_mix) ** 2))))
        sd_mix.append(float(np.sqrt(b)))
        sd_spec.append(float(np.sqrt(s_w)))
        dofs.append(float(dof))
    return {"gyration": gyrations, "half_width_pct_gmm": half, "rms_error_pct_gmm": rms,
            "sd_mix_pct_gmm": sd_mix, "sd_specimen_pct_gmm": sd_spec, "dof": dofs,
            "n_mixes": n_mixes, "level": 0.95,
            "what": ("95 % prediction interval for one new specimen of a mix the calibration has "
                     "not seen, from the held-out errors at each gyration: mix-to-mix and "
                     "specimen-to-specimen parts, Student's t with Welch–Satterthwaite degrees "
                     "of freedom")}


def cross_validate(specimens: list[SpecimenData], options, settings, progress=None) -> dict:
    """Held-out skill per fold and overall (RMSE in %Gmm) and the band's held-out error.

    The left-out mix enters nothing but its design: its phi0 comes from the phi0 relation,
    never from its own N = 0 reading. Plateau specimens are left out of training as in a
    calibration, and scored like any other when held out.
    """
    from .calibrate import fit_calibration, fit_relation  # calibrate imports this module

    mixes = sorted({s.mix_id for s in specimens})
    if len(mixes) < 2:
        return {"mixes": [], "overall": {"rmse_hybrid": None, "rmse_loglinear": None,
                                         "rmse_mean_curve": None, "rmse_mean_shape": None},
                "band": None, "notes": ["held-out skill needs at least 2 mixes"]}
    err: dict[str, list[np.ndarray]]  # method -> held-out errors per specimen [%Gmm]
    rows, err = [], {"hybrid": [], "loglinear": [], "mean_curve": [], "mean_shape": []}
    band_err: dict[int, dict[str, list[float]]] = {}  # gyration -> mix -> errors [%Gmm]
    for k, fold in enumerate(folds(mixes)):
        train = [s for s in specimens if s.mix_id not in fold]
        test = [s for s in specimens if s.mix_id in fold]
        cal = fit_calibration(train, options, settings)
        fitted = [s for s in train if settings.include_plateau or s.plateau is None] or train
        base = [loglinear_fit(s) for s in fitted]
        x = [s.r50_mm for s in fitted]
        rel_c1 = fit_relation("C1", "r50_mm", x, [b[0] for b in base], [b[2] for b in base], settings.curve)
        rel_k = fit_relation("k", "r50_mm", x, [b[1] for b in base], [b[3] for b in base], settings.curve)
        mc_n, mc_pct, mc_start = mean_curve(train)
        notes = sorted({d.message for d in cal.diagnostics if d.kind in ("fallback", "nonphysical")})
        for mix_id in fold:
            mine = [s for s in test if s.mix_id == mix_id]
            e: dict[str, list[np.ndarray]] = {key: [] for key in err}
            at: dict[str, list[float]] = {"nini": [], "ndes": []}
            for s in mine:
                pred, phi0, _ = hybrid_pct_gmm(cal, s, options)
                meas = 100.0 * s.phi
                loglin = rel_c1.value(s.r50_mm)[0] + rel_k.value(s.r50_mm)[0] * np.log10(s.n)
                mean = log_interp(s.n, mc_n, mc_pct)
                e["hybrid"].append(pred - meas)
                # the baselines get the model's air-voids bound (and the shape its phi0)
                e["loglinear"].append(_bounded(loglin, options) - meas)
                e["mean_curve"].append(mean - meas)
                e["mean_shape"].append(_bounded(mean - mc_start + 100.0 * phi0, options) - meas)
                for name, level in (("nini", s.nini), ("ndes", s.ndes)):
                    hit = s.n == level
                    if level is not None and hit.any():
                        at[name].append(float((pred - meas)[hit][0]))
                for n_k, e_k in zip(s.n.astype(int), pred - meas):
                    band_err.setdefault(int(n_k), {}).setdefault(mix_id, []).append(float(e_k))
            for key in err:
                err[key] += e[key]
            rows.append({
                "mix": mix_id, "n_specimens": len(mine), "r50_mm": mine[0].r50_mm,
                "inside_calibrated_r50_range": cal.tau_rp_curve.inside(mine[0].r50_mm),
                "rmse_hybrid": _rms(e["hybrid"]), "rmse_loglinear": _rms(e["loglinear"]),
                "rmse_mean_curve": _rms(e["mean_curve"]), "rmse_mean_shape": _rms(e["mean_shape"]),
                "error_nini_hybrid": float(np.mean(at["nini"])) if at["nini"] else None,
                "error_ndes_hybrid": float(np.mean(at["ndes"])) if at["ndes"] else None,
                "phi0_predicted": float(cal.phi0_for(mine[0].inputs)[0]),
                "phi0_measured": (float(np.mean([s.phi0_measured for s in mine if s.phi0_measured is not None]))
                                  if any(s.phi0_measured is not None for s in mine) else None),
                "plateau_specimens": sum(1 for s in mine if s.plateau),
                "tau_rp_curve": cal.tau_rp_curve.kind, "notes": notes})
        if progress is not None:
            progress(k + 1)
    n_folds = len(folds(mixes))
    n_train = float(np.mean([len(mixes) - len(f) for f in folds(mixes)]))
    band = prediction_band(band_err, len(mixes), n_train)
    band["n_folds"] = n_folds
    overall = {f"rmse_{key}": _rms(chunks) for key, chunks in err.items()}
    overall.update({"n_mixes": len(mixes), "n_specimens": len(specimens), "n_folds": n_folds})
    return {"mixes": rows, "overall": overall, "band": band,
            "definition": ("held out by mix; errors = predicted - measured %Gmm; RMSE over "
                           "N = 1..Ndes pooled over the mix's specimens; errors at Nini/Ndes are "
                           "means over its specimens"),
            "notes": []}
