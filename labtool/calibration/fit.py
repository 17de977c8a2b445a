"""The calibration fit (docs/calibration.md): per-specimen tau_rp (+ optional phi0, eta_scale) and
Eq. 7's A, B, tau pooled over all specimens, as ONE sparse least-squares problem; then the
tau_rp(r50) curve and the phi0 relation across specimens.

Residuals are in %Gmm over N = 1..Ndes. Positive parameters are fitted in log space
(tau_rp, eta_scale, B, tau); standard errors come from the Jacobian at the optimum
(s²·(JᵀJ)⁻¹, delta method back to the natural unit), 95 % intervals from the fitted space
(so they stay positive). The pooled parameters' covariance accounts for the per-specimen
parameters (Schur complement of the block-sparse JᵀJ); a specimen's own standard errors
are conditional on the pooled values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from labtool.model import ModelOptions, voids_bound, voids_bound_slope, xi
from labtool.model import viscoplastic
from labtool.model.rearrangement import rearrangement_group

from .data import SpecimenData
from .result import Z95, Parameter

# name: (unit, fitted in log space, lower, upper) in the natural unit
LOCAL_PARAMS = {
    "tau_rp": ("gyrations", True, 0.5, 1e5),
    "phi0": ("-", False, 0.5, 0.99),
    "eta_scale": ("-", True, 0.01, 100.0),
}
GLOBAL_PARAMS = {
    "rp_a": ("-", False, 0.0, 0.2),
    "rp_b": ("-", True, 1e-3, 10.0),
    "rp_tau": ("-", True, 1e-3, 1e6),
    "eta_scale": ("-", True, 1e-2, 1e5),
}
GLOBAL_OPTION = {"rp_a": "rp_a", "rp_b": "rp_b", "rp_tau": "rp_tau", "eta_scale": "eta_scale"}
SPARSE_MIN_UNKNOWNS = 3
"""Fits with fewer unknowns use the dense trust-region solver (see :func:`fit_joint`)."""
TAU_RP_GRID = np.geomspace(1.0, 1000.0, 61)
"""Deterministic starting grid for tau_rp (no random starts)."""


def _to_fit(name: str, value: float, table: dict) -> float:
    return math.log(value) if table[name][1] else value


def _from_fit(name: str, value, table: dict):
    return np.exp(value) if table[name][1] else value


def _bounds(names, table):
    lo = [math.log(table[n][2]) if table[n][1] else table[n][2] for n in names]
    hi = [math.log(table[n][3]) if table[n][1] else table[n][3] for n in names]
    return lo, hi


@dataclass
class FitOutcome:
    """Raw result of the joint fit, for :mod:`labtool.calibration.calibrate` to report."""

    globals_: dict  # name -> Parameter
    global_corr: np.ndarray | None
    global_names: list
    locals_: list  # per specimen: dict name -> Parameter
    local_corr: list  # per specimen: correlation matrix (or None)
    phi0_source: list
    model_pct: list  # per specimen: model %Gmm at its n
    rmse: list
    r2: list
    bounds_hit: list
    cost_evaluations: int
    success: bool
    message: str


def dphi_rp_pooled(s: SpecimenData, a: float, b: float, tau: float) -> np.ndarray:
    """Eq. 8 with trial A, B, tau from the precomputed Eq. 7 time scales (closed form)."""
    return rearrangement_group(s.t_star, a, b, tau) @ s.psi


def g_vp_scaled(s: SpecimenData, eta_scale: float, options: ModelOptions) -> np.ndarray:
    """g_vp with eta_t multiplied by eta_scale (absolute, not relative to the options).

    Eq. 4 depends on t/T and T ∝ eta_t, so this is g_vp at times
    t·options.eta_scale/eta_scale: exact for the overdamped readings; the second-order form's
    inertia changes it by < 1e-6."""
    factor = eta_scale / options.eta_scale  # s.g_vp was computed with options.eta_scale
    if factor == 1.0:
        return s.g_vp
    t = s.n / options.speed_rev_s / factor
    d = viscoplastic.gap(t, s.inputs.cell, options.vp_method, options.ode_solver, options.ode_rtol)
    return viscoplastic.compaction_ratio(d, s.inputs.cell)


def fit_joint(specimens: list[SpecimenData], options: ModelOptions, *, free: set,
              pooled: tuple, fixed_globals: dict | None = None, tau_prior=None,
              progress=None) -> FitOutcome:
    """Fit every specimen's local parameters and the pooled parameters at once.

    ``free`` holds the optional local parameters (``phi0``, ``eta_scale``); phi0 is free for
    a specimen without an N = 0 reading whatever ``free`` says. ``pooled`` lists the
    parameters fitted across specimens (Eq. 7's A, B, tau and Eq. 6a's eta_scale; others
    stay at ``fixed_globals`` or the options).

    ``tau_prior`` = (mean, weight), arrays over the specimens: one extra residual
    weight·(ln tau_rp - mean) per specimen, the random-effects term that ties each
    specimen's tau_rp to the ln tau_rp(r50) relation (see :mod:`labtool.calibration.calibrate`).
    A specimen whose curve hardly determines tau_rp then takes the relation's value instead
    of running to a bound.
    """
    if "eta_scale" in free and "eta_scale" in pooled:
        raise ValueError("eta_scale cannot be both pooled and free per specimen")
    gvals = {k: getattr(options, GLOBAL_OPTION[k]) for k in GLOBAL_PARAMS}
    gvals.update(fixed_globals or {})
    gnames = [k for k in GLOBAL_PARAMS if k in pooled]
    ng = len(gnames)
    phi0_fixed: list[float | None]  # the N = 0 reading a specimen's phi0 is held at, None when fitted
    local_names, phi0_fixed, phi0_source = [], [], []
    for s in specimens:
        names = ["tau_rp"]
        if "phi0" in free or s.phi0_measured is None:
            names.append("phi0")
            phi0_fixed.append(None)
            phi0_source.append("fitted" + ("" if s.phi0_measured is not None else " (no N = 0 reading)"))
        else:
            phi0_fixed.append(s.phi0_measured)
            phi0_source.append("measured at N = 0")
        if "eta_scale" in free:
            names.append("eta_scale")
        local_names.append(names)
    offsets = np.cumsum([ng] + [len(n) for n in local_names])
    rows = np.cumsum([0] + [s.n.size for s in specimens])

    # Deterministic starts: the best tau_rp of a grid per specimen, phi0 at its reading.
    phi0_starts = [p0 if p0 is not None else s.phi0_first - 0.02 for s, p0 in zip(specimens, phi0_fixed)]
    if "eta_scale" in gnames:
        # Eq. 4 saturates within a gyration when eta_t is far too small, leaving no gradient:
        # start the pooled eta_scale from the best of a grid.
        gvals["eta_scale"] = _eta_scale_start(specimens, phi0_starts, options)
    starts = [_to_fit(k, gvals[k], GLOBAL_PARAMS) for k in gnames]
    for s, names, phi0_start in zip(specimens, local_names, phi0_starts):
        gvp = g_vp_scaled(s, gvals["eta_scale"], options)
        trial = voids_bound(phi0_start * gvp + xi(s.n, TAU_RP_GRID[:, None]) * s.dphi_rp, options)
        best = TAU_RP_GRID[int(np.argmin(((trial - s.phi) ** 2).sum(axis=1)))]
        start = {"tau_rp": best, "phi0": min(max(phi0_start, 0.51), 0.98),
                 "eta_scale": gvals["eta_scale"]}
        starts += [_to_fit(k, start[k], LOCAL_PARAMS) for k in names]
    x0 = np.array(starts, dtype=float)
    lo, hi = _bounds(gnames, GLOBAL_PARAMS)
    for names in local_names:
        llo, lhi = _bounds(names, LOCAL_PARAMS)
        lo += llo
        hi += lhi
    lo, hi = np.array(lo), np.array(hi)
    x0 = np.clip(x0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))

    def unpack(x):
        g = dict(gvals)
        for i, k in enumerate(gnames):
            g[k] = float(_from_fit(k, x[i], GLOBAL_PARAMS))
        return g

    # Specimens of one mix measured at the same gyrations share Eq. 8: evaluate it once per
    # such group and call (1,000 specimens of 100 mixes need 100 evaluations, not 1,000).
    shape_key = [(s.mix_id, s.n.tobytes()) for s in specimens]

    # Eq. 4 also depends on the specimen's cell (its recorded pressure and angle).
    cell_key = [(s.mix_id, s.n.tobytes(), s.inputs.cell) for s in specimens]
    gvp_held = None if "eta_scale" in gnames else np.concatenate(
        [g_vp_scaled(s, gvals["eta_scale"], options) for s in specimens])

    def gvp_all(g):
        if gvp_held is not None:
            return gvp_held
        cache = {}
        for key, s in zip(cell_key, specimens):
            if key not in cache:
                cache[key] = g_vp_scaled(s, g["eta_scale"], options)
        return np.concatenate([cache[key] for key in cell_key])

    def dphi_all(g):
        if not any(k in gnames for k in ("rp_a", "rp_b", "rp_tau")):
            return [_dphi_fixed(s, g, options) for s in specimens]
        cache = {}
        for key, s in zip(shape_key, specimens):
            if key not in cache:
                cache[key] = dphi_rp_pooled(s, g["rp_a"], g["rp_b"], g["rp_tau"])
        return [cache[key] for key in shape_key]

    def local_values(j, x):
        return dict(zip(local_names[j], _local_values(local_names[j], x[offsets[j]:offsets[j + 1]])))

    evaluations = [0]

    # Flat arrays over all specimens, so one objective call is a few vector operations.
    owner = np.repeat(np.arange(len(specimens)), [s.n.size for s in specimens])
    n_flat = np.concatenate([s.n for s in specimens])
    phi_flat = np.concatenate([s.phi for s in specimens])
    col = {name: np.array([offsets[j] + names.index(name) if name in names else -1
                           for j, names in enumerate(local_names)])
           for name in ("tau_rp", "phi0", "eta_scale")}
    phi0_const = np.array([p if p is not None else np.nan for p in phi0_fixed])
    if tau_prior is not None:
        prior_mu, prior_w = (np.asarray(a, dtype=float) for a in tau_prior)

    def residuals(x):
        g = unpack(x)
        dphi = np.concatenate(dphi_all(g))
        tau = np.exp(x[col["tau_rp"]])[owner]
        phi0 = np.where(col["phi0"] >= 0, x[np.maximum(col["phi0"], 0)], phi0_const)[owner]
        if "eta_scale" in free:
            gvp = np.concatenate([g_vp_scaled(s, float(np.exp(x[col["eta_scale"][j]])), options)
                                  for j, s in enumerate(specimens)])
        else:
            gvp = gvp_all(g)
        out = 100.0 * (voids_bound(phi0 * gvp + xi(n_flat, tau) * dphi, options) - phi_flat)
        if tau_prior is not None:
            out = np.concatenate([out, prior_w * (x[col["tau_rp"]] - prior_mu)])
        evaluations[0] += 1
        if progress is not None:
            progress(evaluations[0])
        return out

    # Each specimen's residuals depend on the pooled parameters and on its own only.
    r_parts, c_parts = [], []
    for j in range(len(specimens)):
        cols = np.r_[np.arange(ng), np.arange(offsets[j], offsets[j + 1])]
        rr = np.arange(rows[j], rows[j + 1])
        r_parts.append(np.repeat(rr, cols.size))
        c_parts.append(np.tile(cols, rr.size))
    n_rows = rows[-1]
    if tau_prior is not None:  # one prior row per specimen, on its own tau_rp only
        r_parts.append(rows[-1] + np.arange(len(specimens)))
        c_parts.append(col["tau_rp"])
        n_rows += len(specimens)
    r_idx, c_idx = np.concatenate(r_parts), np.concatenate(c_parts)
    sparsity = coo_matrix((np.ones(r_idx.size, dtype=np.int8), (r_idx, c_idx)),
                          shape=(n_rows, x0.size)).tocsr()
    # The sparse (lsmr) trust-region step needs at least two unknowns: scipy's 2-D subspace
    # step fails on one (a single plateau specimen fitted alone). Tiny problems go dense.
    sparse = x0.size >= SPARSE_MIN_UNKNOWNS
    res = least_squares(residuals, x0, bounds=(lo, hi), method="trf",
                        **({"jac_sparsity": sparsity, "tr_solver": "lsmr"} if sparse else {"tr_solver": "exact"}),
                        x_scale="jac", xtol=1e-8, ftol=1e-8, gtol=1e-8, max_nfev=200 * (1 + ng))
    x = res.x
    # Pooled columns from the solver's Jacobian (dense, few); each specimen's own block
    # analytically (tau_rp, phi0) or by a central difference (eta_scale).
    # With jac_sparsity the solver returns its Jacobian as a sparse matrix, else as an array.
    jac = res.jac.toarray() if sparse else np.asarray(res.jac)  # type: ignore[union-attr]
    jac_g = jac[:rows[-1], :ng] if ng else np.zeros((rows[-1], 0))
    dphi_final = dphi_all(unpack(res.x))
    # trf keeps iterates strictly inside the bounds, so "at a bound" also means within a
    # hair of one (in the fitted space).
    at_bound = (res.active_mask != 0) | (np.minimum(x - lo, hi - x) <= 1e-4 * (hi - lo))
    g = unpack(x)

    # Per specimen: statistics and conditional covariance from the local Jacobian block.
    locals_, local_corr, model_pct, rmse, r2, hits = [], [], [], [], [], []
    schur = np.zeros((ng, ng))
    gtg = np.zeros((ng, ng))
    for j, s in enumerate(specimens):
        r = res.fun[rows[j]:rows[j + 1]]
        m = r.size
        p = len(local_names[j])
        jl = _local_jacobian(s, local_names[j], {"eta_scale": g["eta_scale"], **local_values(j, x)},
                             phi0_fixed[j], dphi_final[j], options)
        jg = jac_g[rows[j]:rows[j + 1]]
        s2 = float(r @ r) / max(m - p, 1)
        cov, corr = _covariance(jl, s2)
        params, hit = {}, []
        for i, name in enumerate(local_names[j]):
            k = offsets[j] + i
            params[name] = _parameter(name, x[k], cov, i, at_bound[k], LOCAL_PARAMS)
            if at_bound[k]:
                hit.append(name)
        if (held := phi0_fixed[j]) is not None:
            params["phi0"] = Parameter("phi0", held, unit="-", status="fixed")
        params = {k: params[k] for k in ("tau_rp", "phi0", "eta_scale") if k in params}
        locals_.append(params)
        local_corr.append(corr)
        pct = 100.0 * s.phi + r
        model_pct.append(pct)
        rmse.append(float(np.sqrt(np.mean(r ** 2))))
        ss_tot = float(((100.0 * s.phi - 100.0 * s.phi.mean()) ** 2).sum())
        r2.append(1.0 - float(r @ r) / ss_tot if ss_tot > 0 else None)
        hits.append(tuple(hit))
        if ng:
            gtg += jg.T @ jg
            try:
                schur += jg.T @ jl @ np.linalg.solve(jl.T @ jl, jl.T @ jg)
            except np.linalg.LinAlgError:
                schur += jg.T @ jl @ np.linalg.pinv(jl.T @ jl) @ jl.T @ jg

    globals_ = {}
    gcorr = None
    if ng:
        dof = max(rows[-1] - x.size, 1)
        fun = res.fun[:rows[-1]]
        s2 = float(fun @ fun) / dof
        info = gtg - schur
        cov, gcorr = _covariance_from_info(info, s2)
        for i, name in enumerate(gnames):
            globals_[name] = _parameter(name, x[i], cov, i, at_bound[i], GLOBAL_PARAMS)
    for name in GLOBAL_PARAMS:
        if name not in globals_:
            globals_[name] = Parameter(name, float(gvals[name]), unit="-", status="fixed")
    return FitOutcome(globals_=globals_, global_corr=gcorr, global_names=gnames, locals_=locals_,
                      local_corr=local_corr, phi0_source=phi0_source, model_pct=model_pct,
                      rmse=rmse, r2=r2, bounds_hit=hits, cost_evaluations=evaluations[0],
                      success=bool(res.success), message=str(res.message))


ETA_SCALE_GRID = np.geomspace(1e-2, 1e5, 29)
"""Deterministic starting grid for a pooled eta_scale [-] (factor 1.78 apart)."""
ETA_START_SPECIMENS = 60
"""At most this many specimens (evenly spaced in id order) choose the eta_scale start."""


def _eta_scale_start(specimens, phi0_starts, options) -> float:
    """The grid eta_scale whose best per-specimen tau_rp leaves the smallest squared error
    (on a deterministic subset of at most ETA_START_SPECIMENS specimens; the solver refines)."""
    step = max(1, len(specimens) // ETA_START_SPECIMENS)
    chosen = list(zip(specimens, phi0_starts))[::step]
    xi_grid = {}
    best, best_ssr = float(options.eta_scale), np.inf
    for eta in ETA_SCALE_GRID:
        ssr = 0.0
        for s, p0 in chosen:
            key = s.n.tobytes()
            if key not in xi_grid:
                xi_grid[key] = xi(s.n, TAU_RP_GRID[:, None])
            trial = voids_bound(p0 * g_vp_scaled(s, float(eta), options) + xi_grid[key] * s.dphi_rp,
                                options)
            ssr += float(((trial - s.phi) ** 2).sum(axis=1).min())
        if ssr < best_ssr:
            best, best_ssr = float(eta), ssr
    return best


def _local_values(names, values):
    return [float(_from_fit(n, v, LOCAL_PARAMS)) for n, v in zip(names, values)]


def _dphi_fixed(s: SpecimenData, g: dict, options: ModelOptions):
    same = (g["rp_a"], g["rp_b"], g["rp_tau"]) == (options.rp_a, options.rp_b, options.rp_tau)
    return s.dphi_rp if same else dphi_rp_pooled(s, g["rp_a"], g["rp_b"], g["rp_tau"])


def _local_jacobian(s: SpecimenData, names, values: dict, phi0_fixed, dphi, options) -> np.ndarray:
    """d(100·phi)/d(fitted local parameters) for one specimen at the optimum."""
    phi0 = values.get("phi0", phi0_fixed)
    eta = values.get("eta_scale", 1.0)
    tau = values["tau_rp"]
    g_vp = g_vp_scaled(s, eta, options)
    # Chain rule through Eq. 10's air-voids bound: d phi = slope·d phi_u.
    slope = voids_bound_slope(phi0 * g_vp + xi(s.n, tau) * dphi, options)
    cols = []
    for name in names:
        if name == "tau_rp":  # fitted as ln(tau_rp): d xi/d ln tau = -N·tau/(N + tau)²
            cols.append(-100.0 * slope * dphi * s.n * tau / (s.n + tau) ** 2)
        elif name == "phi0":
            cols.append(100.0 * slope * g_vp)
        else:  # ln(eta_scale), central difference
            h = 1e-5
            up, down = g_vp_scaled(s, eta * np.exp(h), options), g_vp_scaled(s, eta * np.exp(-h), options)
            cols.append(100.0 * slope * phi0 * (up - down) / (2 * h))
    return np.column_stack(cols)


def _covariance(j: np.ndarray, s2: float):
    return _covariance_from_info(j.T @ j, s2)


def _covariance_from_info(info: np.ndarray, s2: float):
    """Covariance s²·info⁻¹ and the correlation matrix; None entries when singular."""
    try:
        if np.linalg.cond(info) > 1e14:
            raise np.linalg.LinAlgError
        cov = s2 * np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return None, None
    d = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(d, d)
    return cov, corr


def _parameter(name, x_fit, cov, i, at_bound, table) -> Parameter:
    unit, logged, _, _ = table[name]
    value = float(_from_fit(name, x_fit, table))
    if at_bound:
        return Parameter(name, value, unit=unit, status="at_bound")
    if cov is None or not np.isfinite(cov[i, i]) or cov[i, i] < 0:
        return Parameter(name, value, unit=unit, status="fitted")
    se_fit = math.sqrt(cov[i, i])
    if logged:
        se = value * se_fit
        spread = min(Z95 * se_fit, 700.0)  # beyond that the interval is [0, inf) anyway
        lo, hi = value * math.exp(-spread), value * math.exp(spread)
    else:
        se, lo, hi = se_fit, value - Z95 * se_fit, value + Z95 * se_fit
    return Parameter(name, value, stderr=se, ci_low=lo, ci_high=hi, unit=unit)
