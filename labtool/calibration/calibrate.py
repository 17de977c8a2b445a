"""Batch calibration: fit, relate across specimens, diagnose, and store a version.

:func:`fit_calibration` is pure (specimens in, :class:`Calibration` out; cross-validation
calls it on subsets); :func:`calibrate` reads the store, fits and stores a new version
unless nothing changed or ``dry_run``.
"""

from __future__ import annotations

import math
import platform
import sqlite3
import sys
from dataclasses import dataclass, replace
from datetime import datetime, timezone

import numpy as np

import labtool
from labtool.errors import InvalidInput
from labtool.store.audit import current_command
from labtool.model import ModelOptions, parse_option_assignments

from .data import SpecimenData, inputs_hash, load_specimens
from .fit import GLOBAL_PARAMS, fit_joint
from .result import DOMAIN_SLACK, PHI0_BASES, Calibration, Diagnostic, Parameter, Relation, SpecimenFit, basis_value
from .store import find_identical, load_calibration, save_calibration, activate
from .terminal import NAMES as TERMINAL_NAMES, UNITS as TERMINAL_UNITS, fit_terminal

CURVE_DEGREE = {"parabola": 2, "line": 1, "constant": 0}
FREE_CHOICES = ("tau_rp", "phi0", "eta_scale")
POOL_CHOICES = tuple(GLOBAL_PARAMS)
DEFAULT_POOL = ("eta_scale", "rp_a")
"""Pool Eq. 6a's eta_scale and Eq. 7's A by default (B and tau held at the paper's values).
Measured on the FHWA curves (docs/calibration.md, "What is pooled"): eta_scale must be
fitted (it sets the visco-plastic time scale); adding A lowers the in-sample RMSE from 0.77
to 0.65 %Gmm and the leave-one-mix-out RMSE; pooling tau as well drives it to its lower
bound (Eq. 7 saturated) and B, tau together are not identifiable (|corr| > 0.99)."""
DEFAULT_PHI0_BASIS = "packing_index"
"""The phi0 relation's x by default; chosen by measurement (docs/calibration.md)."""

WITHIN_LN_TAU_SD_DEFAULT = 0.5
"""Replicate scatter of ln tau_rp assumed when no mix has two specimens [-] (a factor of
1.65 either way; the FHWA replicates give 0.19-0.36 where tau_rp is determined)."""

CORRELATION_LIMIT = 0.95
WIDE_INTERVAL = 1.0
"""A parameter whose 95 % half-width exceeds this share of its value is unidentifiable."""
POOR_FIT_PCT_GMM = 1.0
OUTLIER_MIN_PCT_GMM = 1.0
OUTLIER_FACTOR = 2.5
"""A specimen is an outlier when its RMS distance to the mean of its replicates exceeds
both OUTLIER_MIN_PCT_GMM and OUTLIER_FACTOR times the median distance of its mix."""


def check_names(names, valid: tuple, what: str) -> tuple:
    """``names`` (an iterable of str) as a sorted tuple of distinct known names; InvalidInput
    naming the first one not in ``valid``."""
    items = tuple(sorted({str(n).strip() for n in names}))
    bad = [i for i in items if i not in valid]
    if bad:
        raise InvalidInput(f"{what} {bad[0]!r} is not known; choose from {', '.join(valid)}")
    return items


def weighted_polyfit(x, y, se, degree: int):
    """Weighted least-squares polynomial (highest power first) and its covariance.

    With standard errors ``se`` the covariance is scaled by the reduced chi² when that
    exceeds 1 (replicate scatter larger than the errors); with ``se=None`` (no error known
    per point) the points are weighted equally and the covariance is s²·(VᵀV)⁻¹ with s² the
    residual variance. Without residual degrees of freedom (as many points as coefficients)
    s² is unknown: the covariance is then NaN (no band), not (VᵀV)⁻¹, which would give each
    point a standard error of 1 in y's unit (100 %Gmm for phi0)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    known = se is not None
    w = 1.0 / np.asarray(se, float) ** 2 if known else np.ones_like(x)
    v = np.vander(x, degree + 1)
    info = v.T @ (w[:, None] * v)
    cov = np.linalg.inv(info)
    coef = cov @ (v.T @ (w * y))
    r = y - v @ coef
    dof = x.size - (degree + 1)
    chi2 = float((w * r ** 2).sum())
    if dof <= 0:
        # An exact fit through the points says nothing of its error: with known point errors
        # the unscaled inverse propagates them; without, the error is unknown.
        scale = 1.0 if known else float("nan")
    else:
        scale = max(1.0, chi2 / dof) if known else chi2 / dof
    resid_sd = float(np.sqrt((r ** 2).sum() / dof)) if dof > 0 else None
    return coef, cov * scale, resid_sd


def random_effects_curve(values, groups, x, requested: str, quantity: str = "ln_tau_rp",
                         basis: str = "r50_mm") -> tuple[Relation, dict]:
    """A polynomial through per-group means with a random group effect (one-way random
    effects meta-regression, DerSimonian-Laird moment estimate of the between-group variance).

    ``values`` are per-specimen values (here ln tau_rp), ``groups`` their mix, ``x`` the
    mix's r50. Each mix enters once, weighted by 1/(sd_between² + sd_within²/n), so
    replicates are not counted as independent mixes and the weights come from the scatter
    of the data, not from conditional standard errors. The degree falls back so that at
    least one mix is left over the coefficients (parabola needs 4 mixes, line 3, else a
    constant). Returns the relation and, per mix, the shrunken mix effect (BLUP) for the
    prior that ties each specimen to the curve: {mix: (mean, within_sd)}.
    """
    values = np.asarray(values, float)
    order = sorted(set(groups))
    means = np.array([values[[g == m for g in groups]].mean() for m in order])
    counts = np.array([sum(g == m for g in groups) for m in order], float)
    xs = np.array([x[list(groups).index(m)] for m in order], float)
    k = len(order)
    dev = sum(float(((values[[g == m for g in groups]] - mu) ** 2).sum()) for m, mu in zip(order, means))
    dof_w = int(counts.sum()) - k
    within_var = dev / dof_w if dof_w > 0 else WITHIN_LN_TAU_SD_DEFAULT ** 2
    degree = CURVE_DEGREE[requested]
    distinct = np.unique(np.round(xs, 9)).size
    while degree > 0 and (distinct < degree + 1 or k < degree + 2):
        degree -= 1
    kind = [n for n, d in CURVE_DEGREE.items() if d == degree][0]
    note = None if degree == CURVE_DEGREE[requested] else (
        f"{requested} requested but {k} mix{'es' if k != 1 else ''} ({distinct} distinct {basis}): "
        f"fitted a {kind} in ln tau_rp instead")
    v = np.vander(xs, degree + 1)
    w0 = counts / within_var
    between_var = 0.0
    if k > degree + 1:
        info = v.T @ (w0[:, None] * v)
        coef0 = np.linalg.solve(info, v.T @ (w0 * means))
        q = float((w0 * (means - v @ coef0) ** 2).sum())
        hat = np.trace(np.linalg.solve(info, v.T @ ((w0 ** 2)[:, None] * v)))
        between_var = max(0.0, (q - (k - degree - 1)) / (w0.sum() - hat))
    w = 1.0 / (between_var + within_var / counts)
    info = v.T @ (w[:, None] * v)
    cov = np.linalg.inv(info)
    coef = cov @ (v.T @ (w * means))
    fitted = v @ coef
    shrink = between_var / (between_var + within_var / counts) if between_var > 0 else np.zeros(k)
    blup = {m: (float(f + sh * (mu - f)), math.sqrt(within_var))
            for m, f, sh, mu in zip(order, fitted, shrink, means)}
    if k <= degree + 1 and between_var == 0.0:
        note = ((note + "; ") if note else "") + (
            "the mix-to-mix spread cannot be estimated from so few mixes: only the "
            "replicate scatter is in the curve's uncertainty")
    rel = Relation(quantity=quantity, basis=basis, kind=kind, requested=requested,
                   coefficients=tuple(float(c) for c in coef),
                   covariance=tuple(tuple(float(c) for c in row) for row in cov),
                   x_range=(float(xs.min()), float(xs.max())), n_specimens=int(values.size),
                   n_distinct_x=int(distinct), residual_sd=math.sqrt(between_var + within_var),
                   note=note, between_sd=math.sqrt(between_var), within_sd=math.sqrt(within_var),
                   n_groups=k)
    return rel, blup


def proportional_relation(quantity: str, basis: str, x, y, groups) -> Relation:
    """y = c·x with one coefficient c = exp(mean over mixes of ln(y/x)) [-]: each mix
    counts once (its specimens' mean), the spread of the mix means gives c's error."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    order = sorted(set(groups))
    logs = np.array([np.log(y[[g == m for g in groups]] / x[[g == m for g in groups]]).mean() for m in order])
    c = float(np.exp(logs.mean()))
    k = len(order)
    if k >= 2:
        sd = float(logs.std(ddof=1))
        var_c = (c * sd) ** 2 / k
        note = None
    else:
        sd, var_c = float("nan"), float("nan")
        note = "one mix: the coefficient's error is unknown"
    return Relation(quantity=quantity, basis=basis, kind="proportional", requested="proportional",
                    coefficients=(c, 0.0), covariance=((var_c, 0.0), (0.0, 0.0)),
                    x_range=(float(x.min()), float(x.max())), n_specimens=int(x.size),
                    n_distinct_x=int(np.unique(np.round(x, 9)).size),
                    residual_sd=None if not math.isfinite(sd) else sd * c * float(np.mean(x)),
                    note=note, between_sd=None if not math.isfinite(sd) else sd, n_groups=k)


def fit_relation(quantity: str, basis: str, x, y, se, requested: str) -> Relation:
    """A polynomial of the requested kind, falling back to a lower degree (said in ``note``)
    when there are too few distinct x for it."""
    x = np.asarray(x, float)
    distinct = np.unique(np.round(x, 9)).size
    degree = CURVE_DEGREE[requested]
    kind, note = requested, None
    while degree > 0 and distinct < degree + 1:
        degree -= 1
    if degree != CURVE_DEGREE[requested]:
        kind = [k for k, d in CURVE_DEGREE.items() if d == degree][0]
        note = (f"{requested} requested but only {distinct} distinct {basis} value"
                f"{'s' if distinct != 1 else ''}: fitted a {kind} instead")
    coef, cov, resid_sd = weighted_polyfit(x, y, se, degree)
    return Relation(quantity=quantity, basis=basis, kind=kind, requested=requested,
                    coefficients=tuple(float(c) for c in coef),
                    covariance=tuple(tuple(float(v) for v in row) for row in cov),
                    x_range=(float(x.min()), float(x.max())), n_specimens=int(x.size),
                    n_distinct_x=int(distinct), residual_sd=resid_sd, note=note)


def libraries() -> dict:
    """The versions a calibration records with its results (labtool, numpy, scipy, Python,
    SQLite), so a stored version says what computed it.

    Returns
    -------
    dict of str to str
    """
    import scipy
    return {"labtool": labtool.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "python": platform.python_version(), "sqlite": sqlite3.sqlite_version}


def _outliers(specimens: list[SpecimenData]) -> list[Diagnostic]:
    """Specimens far from the mean curve of their replicates (mixes with >= 3 specimens)."""
    out = []
    by_mix: dict[str, list[SpecimenData]] = {}
    for s in specimens:
        by_mix.setdefault(s.mix_id, []).append(s)
    for mix_id, group in by_mix.items():
        if len(group) < 3:
            continue
        common = sorted(set.intersection(*[set(s.n.tolist()) for s in group]))
        if len(common) < 3:
            continue
        ys = np.array([100 * s.phi[np.searchsorted(s.n, common)] for s in group])
        dist = []
        for k in range(len(group)):
            others = np.delete(ys, k, axis=0).mean(axis=0)
            dist.append(float(np.sqrt(np.mean((ys[k] - others) ** 2))))
        med = float(np.median(dist))
        for s, d in zip(group, dist):
            if d > OUTLIER_MIN_PCT_GMM and d > OUTLIER_FACTOR * med:
                out.append(Diagnostic("outlier", s.id, (
                    f"specimen {s.id} lies {d:.2f} %Gmm (RMS over N = {int(common[0])}..{int(common[-1])}) "
                    f"from the mean of its replicates in mix {mix_id} (median distance {med:.2f}); "
                    "kept in the fit - check it")))
    return out


def _identifiability(name: str, subject: str, p, corr, names, what: str) -> list[Diagnostic]:
    out = []
    if p.status == "at_bound":
        out.append(Diagnostic("at_bound", subject, f"{what}: {name} = {p.value:.4g} is at its bound; "
                                                    "its standard error is not meaningful"))
    elif p.stderr is None:
        out.append(Diagnostic("unidentifiable", subject, f"{what}: {name} has no standard error "
                                                         "(singular Jacobian): the data do not determine it"))
    elif p.relative_width is not None and p.relative_width > WIDE_INTERVAL:
        out.append(Diagnostic("unidentifiable", subject, (
            f"{what}: {name} = {p.value:.4g}, 95 % interval [{p.ci_low:.4g}, {p.ci_high:.4g}] is wider "
            f"than ±{100 * WIDE_INTERVAL:.0f} % of the value: the data hardly determine it")))
    return out


def _correlations(subject: str, corr, names, what: str) -> list[Diagnostic]:
    out: list[Diagnostic] = []
    if corr is None:
        return out
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            r = corr[i][j]
            if r is not None and np.isfinite(r) and abs(r) > CORRELATION_LIMIT:
                out.append(Diagnostic("correlated", subject, (
                    f"{what}: corr({names[i]}, {names[j]}) = {r:+.3f}: the data cannot separate them")))
    return out


def _tau_relation(fit, specimens, requested: str, *, censored_out: bool):
    """ln tau_rp(r50) with mixes as random groups from a joint fit's per-specimen values.

    ``censored_out``: leave out specimens whose tau_rp sits at a bound (first pass), unless
    every specimen of a mix does (then the mix enters at the bound, a censored value)."""
    rows = []
    for j, s in enumerate(specimens):
        p = fit.locals_[j]["tau_rp"]
        rows.append((s.mix_id, s.r50_mm, math.log(p.value), p.status == "at_bound"))
    if censored_out:
        determined = {m for m, _, _, bound in rows if not bound}
        rows = [r for r in rows if not r[3] or r[0] not in determined]
    return random_effects_curve([r[2] for r in rows], [r[0] for r in rows], [r[1] for r in rows],
                                requested)


def _prior_rows(fit, specimens, prior: dict):
    """(mean, weight) of each specimen's ln tau_rp prior row for :func:`fit_joint`: the mix's
    shrunken value on the curve, weighted so that it counts like one gyration of data
    (residual sd of the first pass / replicate sd of ln tau_rp)."""
    resid = np.concatenate([fit.model_pct[j] - 100.0 * s.phi for j, s in enumerate(specimens)])
    s_r = max(float(np.sqrt(np.mean(resid ** 2))), 1e-3)
    first = next(iter(prior.values()))
    mean = np.array([prior.get(s.mix_id, first)[0] for s in specimens])
    weight = np.array([s_r / max(prior.get(s.mix_id, first)[1], 1e-3) for s in specimens])
    return mean, weight


PHYSICAL_TAU_RP = (0.5, 5000.0)
"""Balancing points a calibrated curve may give inside its r50 range [gyrations]."""
PHYSICAL_PHI0 = (0.5, 0.98)
"""phi0 values a calibrated relation may give inside its range [-]."""


def _nonphysical(fit, tau_curve: Relation, phi0_rel: Relation) -> list[Diagnostic]:
    """Relations or pooled parameters outside what the physics allows: such a calibration is
    stored but not made active (see :func:`calibrate`)."""
    out = []
    for name, p in fit.globals_.items():
        if p.status == "at_bound":
            out.append(Diagnostic("nonphysical", "pooled fit", (
                f"pooled {name} = {p.value:.4g} sits at its bound: the model cannot represent "
                "these curves with a physical value")))
    lo, hi = tau_curve.x_range
    grid = np.linspace(lo, hi, 25)
    tau = np.polyval(tau_curve.coefficients, grid)
    tau = np.exp(tau) if tau_curve.quantity == "ln_tau_rp" else tau
    if np.any(tau < PHYSICAL_TAU_RP[0]) or np.any(tau > PHYSICAL_TAU_RP[1]):
        out.append(Diagnostic("nonphysical", "tau_rp(r50)", (
            f"tau_rp(r50) leaves {PHYSICAL_TAU_RP[0]:g}-{PHYSICAL_TAU_RP[1]:g} gyrations inside "
            f"its own r50 range ({tau.min():.3g}-{tau.max():.3g})")))
    plo, phi = phi0_rel.x_range
    values = np.polyval(phi0_rel.coefficients, np.linspace(plo, phi, 25))
    if np.any(values < PHYSICAL_PHI0[0]) or np.any(values > PHYSICAL_PHI0[1]):
        out.append(Diagnostic("nonphysical", "phi0 relation", (
            f"the phi0 relation leaves {PHYSICAL_PHI0[0]:g}-{PHYSICAL_PHI0[1]:g} inside its own "
            f"range ({values.min():.3f}-{values.max():.3f})")))
    return out


@dataclass(frozen=True)
class Settings:
    """What the user chose for one calibration (stored with it)."""

    free: tuple = ()
    curve: str = "parabola"
    pooled: tuple = DEFAULT_POOL
    phi0_basis: str = DEFAULT_PHI0_BASIS
    mixes: tuple = ()
    include_plateau: bool = False
    eq7_source: dict | None = None
    """Where Eq. 7's A, B, tau came from when not the paper's (a DEM run, labtool.dem.eq7)."""

    def as_dict(self) -> dict:
        d = {"free": ["tau_rp", *self.free], "curve": self.curve, "pooled": list(self.pooled),
             "phi0_basis": self.phi0_basis, "mixes": list(self.mixes),
             "include_plateau": self.include_plateau, "fit_range": "N = 1..Ndes",
             "phi0_free_without_n0": True}
        if self.eq7_source is not None:
            d["eq7_source"] = self.eq7_source
        return d


def fit_calibration(specimens: list[SpecimenData], options: ModelOptions, settings: Settings, *,
                    skipped=(), other_inputs=(), progress=None) -> Calibration:
    """Fit one calibration on ``specimens`` (no store involved).

    Plateau specimens (flat near 100 %Gmm: no information on the rates) are fitted on their own with the
    pooled Eq. 7 parameters held, and left out of the pooled fit and the curves unless
    ``settings.include_plateau``. ``other_inputs`` are (mix_id, MixInputs) of mixes to check
    against the calibrated r50 range.
    """
    if settings.phi0_basis not in PHI0_BASES:
        raise InvalidInput(f"phi0 basis {settings.phi0_basis!r} is not known; choose from {', '.join(PHI0_BASES)}")
    specimens = sorted(specimens, key=lambda s: s.id)
    if options.compaction == "terminal":
        return _terminal_calibration(specimens, options, settings, skipped=skipped,
                                     other_inputs=other_inputs)
    main = [s for s in specimens if settings.include_plateau or s.plateau is None]
    aside = [s for s in specimens if not (settings.include_plateau or s.plateau is None)]
    diagnostics: list[Diagnostic] = []
    for sid, why in skipped:
        diagnostics.append(Diagnostic("excluded", sid, f"specimen {sid} not fitted: {why}"))
    for s in specimens:
        if s.plateau:
            diagnostics.append(Diagnostic("plateau", s.id, f"specimen {s.id} {s.plateau}; "
                                          + ("kept in the pooled fit and curves (--include-plateau)"
                                             if settings.include_plateau else
                                             "fitted on its own, left out of the pooled fit and the curves")))
    if not main:
        main, aside = aside, []
        diagnostics.append(Diagnostic("fallback", "pooled fit", "every specimen is a plateau: the pooled "
                                      "fit uses them anyway; treat the result with suspicion"))
    pooled = tuple(settings.pooled) if len({s.mix_id for s in main}) >= 1 else ()
    # Two passes: the first gives each specimen's own ln tau_rp; the ln tau_rp(r50) curve with
    # mixes as random groups is fitted on those that are determined (not at a bound); the
    # second pass ties every specimen to that curve (a prior of the replicate scatter), so a
    # specimen whose curve hardly determines tau_rp is kept with the curve's value instead of
    # running to a bound (a censored value, not a dropped one). The curve is then refitted
    # on all of them.
    fit = fit_joint(main, options, free=set(settings.free), pooled=pooled, progress=progress)
    _, prior = _tau_relation(fit, main, settings.curve, censored_out=True)
    fit = fit_joint(main, options, free=set(settings.free), pooled=pooled, progress=progress,
                    tau_prior=_prior_rows(fit, main, prior))
    tau_curve, _ = _tau_relation(fit, main, settings.curve, censored_out=False)
    if not fit.success:
        diagnostics.append(Diagnostic("fallback", "pooled fit", f"least squares did not converge: {fit.message}"))
    fits = [(s, fit, j) for j, s in enumerate(main)]
    if aside:
        held = {k: p.value for k, p in fit.globals_.items()}
        side = fit_joint(aside, options, free=set(settings.free), pooled=(), fixed_globals=held)
        fits += [(s, side, j) for j, s in enumerate(aside)]
    fits.sort(key=lambda t: t[0].id)

    for name in fit.global_names:
        diagnostics += _identifiability(name, "pooled fit", fit.globals_[name], None, None, "pooled Eq. 7")
    diagnostics += _correlations("pooled fit", fit.global_corr, fit.global_names, "pooled Eq. 7")

    spec_fits = []
    for s, f, j in fits:
        params = f.locals_[j]
        in_main = f is fit  # identity: the pooled fit, not the plateau side fit
        for name, p in params.items():
            if p.status != "fixed":
                diagnostics += _identifiability(name, s.id, p, None, None, f"specimen {s.id}")
        free_names = [k for k, p in params.items() if p.status != "fixed"]
        diagnostics += _correlations(s.id, f.local_corr[j], free_names, f"specimen {s.id}")
        if f.rmse[j] > POOR_FIT_PCT_GMM:
            diagnostics.append(Diagnostic("poor_fit", s.id, f"specimen {s.id}: RMSE {f.rmse[j]:.2f} %Gmm "
                                          f"over N = 1..{s.ndes} (> {POOR_FIT_PCT_GMM:g})"))
        if np.nanmax(f.model_pct[j]) > 100.0:
            diagnostics.append(Diagnostic("cannot_represent", s.id, f"specimen {s.id}: the fitted model "
                                          "exceeds 100 %Gmm (negative air voids)"))
        tau = params["tau_rp"]
        usable = in_main
        notes = []
        if not in_main:
            notes.append("fitted with the pooled parameters held (plateau)")
        elif tau.status == "at_bound":
            notes.append("tau_rp at a bound even with the curve's prior: kept in ln tau_rp(r50) at the bound")
        spec_fits.append(SpecimenFit(
            specimen_id=s.id, mix_id=s.mix_id, import_sha256=s.import_sha256,
            content_sha256=s.content_sha256, r50_mm=s.r50_mm, n_points=int(s.n.size),
            n_first=int(s.n[0]), n_last=int(s.n[-1]), parameters=params,
            phi0_source=f.phi0_source[j], rmse_pct_gmm=f.rmse[j], r2=f.r2[j],
            bounds_hit=f.bounds_hit[j], used_in_curves=usable, notes=tuple(notes)))

    by_id = {s.id: s for s in specimens}
    used_fits = [f for f in spec_fits if f.used_in_curves]
    if tau_curve.note:
        diagnostics.append(Diagnostic("fallback", "tau_rp(r50)", f"ln tau_rp(r50): {tau_curve.note}"))
    lo, hi = tau_curve.x_range

    # phi0 relation over every fitted specimen, plateaus included (a plateau is a shape the
    # model cannot follow; its N = 0 reading is as good as any): proportional to the packing
    # index (default), or a line in r50 or the FAM fraction.
    phi0_x = [basis_value(by_id[f.specimen_id].inputs, settings.phi0_basis) for f in spec_fits]
    phi0_y = [f.parameters["phi0"].value for f in spec_fits]
    if settings.phi0_basis == "packing_index":
        phi0_rel = proportional_relation("phi0", settings.phi0_basis, phi0_x, phi0_y,
                                         [f.mix_id for f in spec_fits])
    else:
        phi0_rel = fit_relation("phi0", settings.phi0_basis, phi0_x, phi0_y, None, "line")
    diagnostics += _nonphysical(fit, tau_curve, phi0_rel)
    if phi0_rel.note:
        diagnostics.append(Diagnostic("fallback", "phi0 relation", f"phi0 relation: {phi0_rel.note}"))

    for mix_id, inputs in other_inputs:
        r50 = float(inputs.r50_mm)
        if not tau_curve.inside(r50):
            diagnostics.append(Diagnostic("outside_range", mix_id, (
                f"mix {mix_id}: r50 = {r50:.3f} mm lies outside the calibrated r50 range "
                f"{lo:.3f}-{hi:.3f} mm: its predictions extrapolate tau_rp(r50)")))
    diagnostics += _outliers(specimens)

    rms = float(np.sqrt(np.mean(np.concatenate([f.model_pct[j] - 100 * s.phi for s, f, j in fits]) ** 2)))
    summary = {"n_specimens": len(spec_fits), "n_mixes": len({s.mix_id for s in specimens}),
               "domain": domain_of(main),
               "n_pooled": len(main), "n_used_in_curves": len(used_fits), "fit_range": "N = 1..Ndes",
               "rmse_pct_gmm": rms, "objective_evaluations": fit.cost_evaluations,
               "converged": fit.success}
    names = fit.global_names
    corr = {"names": names, "matrix": None if fit.global_corr is None else
            [[float(v) for v in row] for row in fit.global_corr]}
    opts = options.readings()
    setd = settings.as_dict()
    return Calibration(
        version=None, created_at=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        inputs_sha256=inputs_hash(specimens, setd, opts), settings=setd, options=opts,
        parameters=fit.globals_, correlations=corr, tau_rp_curve=tau_curve,
        phi0_relation=phi0_rel, specimens=tuple(spec_fits), diagnostics=tuple(diagnostics),
        libraries=libraries(), summary=summary, tool_version=labtool.__version__,
        command=current_command() if sys.argv else "labtool calibrate")


def domain_of(specimens) -> dict:
    """The calibration's domain: the range of r50 [mm], NMAS [mm], packing index [-] and
    Pb [%] over the mixes it was fitted on ({name: [lo, hi]}; a quantity no mix gives is left
    out). A prediction for a mix outside it is an extrapolation (docs/report.md)."""
    values: dict[str, list] = {k: [] for k in DOMAIN_SLACK}
    for s in specimens:
        values["r50_mm"].append(float(s.r50_mm))
        values["packing_index"].append(float(s.inputs.packing_index))
        if s.mix.nmas_mm is not None:
            values["nmas_mm"].append(float(s.mix.nmas_mm))
        if s.mix.pb_pct is not None:
            values["pb_pct"].append(float(s.mix.pb_pct))
    return {k: [min(v), max(v)] for k, v in values.items() if v}


def _defaulted_gsb(s: SpecimenData) -> bool:
    return s.inputs.quantities["gsb"].source == "default"


def _terminal_calibration(specimens, options, settings, *, skipped=(), other_inputs=()) -> Calibration:
    """The terminal reading's calibration (labtool.calibration.terminal) as a stored version:
    pooled phi0_c, terminal_c, eta_scale, progress_weight and tau_rp; the phi0 relation
    phi0 = phi0_c·packing index; tau_rp one value (a constant ln tau_rp).

    A mix whose Gsb was not given is left out with a diagnostic: the packing index that
    carries phi0 and the terminal density is Phi_CPM·Gsb/(Gmm·Ps), and a defaulted Gsb would
    steer both silently. Plateau specimens stay in: a plateau is the terminal density the
    reading is built to reach."""
    diagnostics: list[Diagnostic] = [Diagnostic("excluded", sid, f"specimen {sid} not fitted: {why}")
                                     for sid, why in skipped]
    used = []
    for s in specimens:
        if _defaulted_gsb(s):
            diagnostics.append(Diagnostic("excluded", s.id, (
                f"specimen {s.id} not fitted: mix {s.mix_id} has no Gsb (the default would enter "
                "the packing index that sets phi0 and the terminal density)")))
        else:
            used.append(s)
    if not used:
        raise InvalidInput("calibrate: no specimen has a mix with a given Gsb; the terminal reading "
                           "needs Gsb (give it in the mix design, or use --option compaction=additive)")
    fit = fit_terminal(used, options)
    params = {}
    for name in TERMINAL_NAMES:
        value, se = fit.values[name], fit.stderr[name]
        status = "at_bound" if name in fit.at_bound else "fitted"
        lo = hi = None
        if se is not None and status == "fitted":
            if name in ("eta_scale", "tau_rp"):  # fitted in logs: a log-symmetric interval
                z = min(1.96 * se / value, 700.0)  # an undetermined one stays finite (and is flagged)
                lo, hi = value * math.exp(-z), value * math.exp(z)
            else:
                lo, hi = value - 1.96 * se, value + 1.96 * se
        params[name] = Parameter(name, value, se if status == "fitted" else None, lo, hi,
                                 TERMINAL_UNITS[name], status)
    for name in ("rp_a", "rp_b", "rp_tau"):
        params[name] = Parameter(name, getattr(options, name), unit="-", status="fixed")
    for name in TERMINAL_NAMES:
        diagnostics += _identifiability(name, "pooled fit", params[name], None, None, "terminal reading")
    diagnostics += _correlations("pooled fit", fit.corr, list(TERMINAL_NAMES), "terminal reading")
    if not fit.success:
        diagnostics.append(Diagnostic("fallback", "pooled fit", f"least squares did not converge: {fit.message}"))

    r50 = [s.r50_mm for s in used]
    ln_tau = math.log(fit.values["tau_rp"])
    se_ln = (fit.stderr["tau_rp"] / fit.values["tau_rp"]) if fit.stderr["tau_rp"] else float("nan")
    tau_curve = Relation(quantity="ln_tau_rp", basis="r50_mm", kind="constant", requested="constant",
                         coefficients=(ln_tau,), covariance=((se_ln ** 2,),),
                         x_range=(float(min(r50)), float(max(r50))), n_specimens=len(used),
                         n_distinct_x=len({round(x, 9) for x in r50}),
                         note="terminal reading: one pooled tau_rp")
    index = [float(s.inputs.packing_index) for s in used]
    c0, c0_se = fit.values["phi0_c"], fit.stderr["phi0_c"]
    measured: dict[str, list[float]] = {}  # mix -> ln(phi0 / packing index) of its N = 0 readings
    for s in used:
        if s.phi0_measured is not None:
            measured.setdefault(s.mix_id, []).append(math.log(s.phi0_measured / s.inputs.packing_index))
    means = [float(np.mean(v)) for v in measured.values()]
    between = float(np.std(means, ddof=1)) if len(means) >= 2 else None
    phi0_rel = Relation(quantity="phi0", basis="packing_index", kind="proportional", requested="proportional",
                        coefficients=(c0, 0.0), covariance=(((c0_se or float("nan")) ** 2, 0.0), (0.0, 0.0)),
                        x_range=(min(index), max(index)), n_specimens=len(used),
                        n_distinct_x=len({round(x, 9) for x in index}),
                        residual_sd=None if between is None else between * c0 * float(np.mean(index)),
                        note=None if measured else "no N = 0 reading: phi0_c rests on the design summaries' Nini",
                        between_sd=between, n_groups=len(means) or None)
    spec_fits = []
    for j, s in enumerate(used):
        phi0 = Parameter("phi0", fit.phi0_used[j], unit="-", status="fixed")
        tau = Parameter("tau_rp", fit.values["tau_rp"], unit="gyrations", status="fixed")
        source = ("measured at N = 0" if s.phi0_measured is not None else
                  f"phi0 relation ({s.curve.flags and 'design summary' or 'no N = 0 reading'})")
        resid = fit.model_pct[j] - 100 * s.phi
        ss_tot = float(np.sum((100 * s.phi - 100 * s.phi.mean()) ** 2))
        spec_fits.append(SpecimenFit(
            specimen_id=s.id, mix_id=s.mix_id, import_sha256=s.import_sha256,
            content_sha256=s.content_sha256, r50_mm=s.r50_mm, n_points=int(s.n.size),
            n_first=int(s.n[0]), n_last=int(s.n[-1]), parameters={"tau_rp": tau, "phi0": phi0},
            phi0_source=source, rmse_pct_gmm=fit.rmse[j],
            r2=None if ss_tot == 0 else 1.0 - float(resid @ resid) / ss_tot,
            bounds_hit=(), used_in_curves=True,
            notes=("plateau: kept (the terminal reading reaches it)",) if s.plateau else ()))
        if fit.rmse[j] > POOR_FIT_PCT_GMM:
            diagnostics.append(Diagnostic("poor_fit", s.id, f"specimen {s.id}: RMSE {fit.rmse[j]:.2f} %Gmm "
                                          f"over N = {int(s.n[0])}..{int(s.n[-1])} (> {POOR_FIT_PCT_GMM:g})"))
    for mix_id, inputs in other_inputs:
        x = float(inputs.packing_index)
        if not phi0_rel.inside(x):
            diagnostics.append(Diagnostic("outside_range", mix_id, (
                f"mix {mix_id}: packing index {x:.3f} lies outside the calibrated range "
                f"{phi0_rel.x_range[0]:.3f}-{phi0_rel.x_range[1]:.3f}: its predictions extrapolate")))
    diagnostics += _outliers(used)
    rms = float(np.sqrt(np.mean(np.concatenate([fit.model_pct[j] - 100 * s.phi for j, s in enumerate(used)]) ** 2)))
    summary = {"n_specimens": len(spec_fits), "n_mixes": len({s.mix_id for s in used}),
               "n_pooled": len(used), "n_used_in_curves": len(used), "fit_range": "N = 1..Ndes (design summaries: Nini, Ndes, Nmax)",
               "rmse_pct_gmm": rms, "objective_evaluations": fit.evaluations, "converged": fit.success,
               "n_design_summaries": sum(1 for s in used if "design_summary" in s.curve.flags),
               "domain": domain_of(used)}
    corr = {"names": list(TERMINAL_NAMES), "matrix": None if fit.corr is None else
            [[float(v) if np.isfinite(v) else None for v in row] for row in fit.corr]}
    opts = options.readings()
    setd = {**settings.as_dict(), "free": [], "pooled": list(TERMINAL_NAMES), "curve": "constant",
            "include_plateau": True}
    return Calibration(
        version=None, created_at=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        inputs_sha256=inputs_hash(used, setd, opts), settings=setd, options=opts,
        parameters=params, correlations=corr, tau_rp_curve=tau_curve,
        phi0_relation=phi0_rel, specimens=tuple(spec_fits), diagnostics=tuple(diagnostics),
        libraries=libraries(), summary=summary, tool_version=labtool.__version__,
        command=current_command() if sys.argv else "labtool calibrate")


@dataclass(frozen=True)
class CalibrationRun:
    """What :func:`calibrate` did: the calibration, whether it was stored and made active,
    and why not (``not_activated``: the guards' reasons)."""

    calibration: Calibration
    stored: bool
    unchanged_from: int | None = None
    activated: bool = False
    not_activated: tuple = ()

    def to_json_dict(self) -> dict:
        return {"stored": self.stored, "unchanged_from": self.unchanged_from,
                "activated": self.activated, "not_activated": list(self.not_activated),
                "calibration": self.calibration.to_json_dict()}


def activation_guards(cal: Calibration) -> list[str]:
    """Why a calibration must not become active on its own: relations or pooled parameters
    that are not physical, or a held-out error worse than the mean-curve baseline (a lab
    would do better averaging its other mixes than asking the model)."""
    reasons = [d.message for d in cal.diagnostics if d.kind == "nonphysical"]
    overall = (cal.summary.get("skill") or {}).get("overall") or {}
    h, m = overall.get("rmse_hybrid"), overall.get("rmse_mean_curve")
    if h is not None and m is not None and h > m:
        reasons.append(f"held-out RMSE of the model {h:.2f} %Gmm is worse than the mean-curve "
                       f"baseline's {m:.2f} %Gmm")
    return reasons


def with_skill(cal: Calibration, specimens, options, settings, progress=None) -> Calibration:
    """The calibration with its held-out skill and prediction band in ``summary["skill"]``."""
    from .crossval import cross_validate
    skill = cross_validate(specimens, options, settings, progress=progress)
    return replace(cal, summary={**cal.summary, "skill": skill})


def prepare(conn, mix_ids=(), overrides=()):
    """Model options and the prepared specimens of the store (or of ``mix_ids``)."""
    try:
        options = parse_option_assignments(list(overrides))
    except ValueError as exc:
        raise InvalidInput(f"calibrate: {exc}") from None
    specimens, skipped = load_specimens(conn, options, list(mix_ids) or None)
    return options, specimens, skipped


def store_mix_inputs(conn, options):
    """(mix_id, MixInputs) of every mix in the store the model can use."""
    from labtool.model import ModelInputError, mix_inputs
    from labtool.store.queries import load_mix_as_used, mix_ids
    out = []
    for m in mix_ids(conn):
        try:
            out.append((m, mix_inputs(load_mix_as_used(conn, m), options)))
        except (ModelInputError, ValueError):
            continue
    return out


def calibrate(conn: sqlite3.Connection, *, mix_ids=(), free=(), curve: str = "parabola",
              pooled=DEFAULT_POOL, phi0_basis: str = DEFAULT_PHI0_BASIS, overrides=(),
              include_plateau: bool = False, dry_run: bool = False, activate_anyway: bool = False,
              progress=None, eq7_source: dict | None = None) -> CalibrationRun:
    """Calibrate on the store's measured specimens and store a new version.

    Every version carries its held-out skill (``summary["skill"]``: per mix and overall RMSE
    of the model, the log-linear and the mean-curve baselines, and the prediction band's
    held-out errors). It becomes active unless :func:`activation_guards` object
    (non-physical relations, or worse than the mean-curve baseline held out); then it is
    stored, not activated, and the reasons are returned — ``activate_anyway`` overrides.

    A rerun on unchanged specimens and settings gives identical parameters and stores
    nothing new: the existing version is reported (and made active if the guards allow).
    ``dry_run`` fits and stores nothing.
    """
    if curve not in CURVE_DEGREE:
        raise InvalidInput(f"curve {curve!r} is not known; choose from {', '.join(CURVE_DEGREE)}")
    options, specimens, skipped = prepare(conn, mix_ids, overrides)
    settings = Settings(free=tuple(sorted(set(free) - {"tau_rp"})), curve=curve,
                        pooled=tuple(p for p in POOL_CHOICES if p in pooled), phi0_basis=phi0_basis,
                        mixes=tuple(sorted(set(mix_ids))), include_plateau=include_plateau,
                        eq7_source=eq7_source)
    cal = fit_calibration(specimens, options, settings, skipped=skipped,
                          other_inputs=store_mix_inputs(conn, options), progress=progress)
    cal = with_skill(cal, specimens, options, settings)
    guards = () if activate_anyway else tuple(activation_guards(cal))
    if dry_run:
        return CalibrationRun(cal, stored=False, not_activated=guards)
    same = find_identical(conn, cal.inputs_sha256)
    if same is not None:
        old = load_calibration(conn, same)
        if old.same_parameters(cal):
            if not guards:
                activate(conn, same)
            return CalibrationRun(load_calibration(conn, same), stored=False, unchanged_from=same,
                                  activated=not guards, not_activated=guards)
    version = save_calibration(conn, cal, activate=not guards)
    return CalibrationRun(load_calibration(conn, version), stored=True, activated=not guards,
                          not_activated=guards)
