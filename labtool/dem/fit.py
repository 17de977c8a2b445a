"""Eq. 7 from a DEM run: Knight's law and its stable two-parameter log form (docs/dem.md).

Time mapping (the paper's t* = t·sqrt(g/r), §2.2): the DEM compacts per gyration, not per
second (the simulated gyration is 100× faster than the lab's and gives the same dphi per
gyration), so gyration N is mapped to the lab time t = N·60/n with n = 30 rpm, and
t* = t·sqrt(g/r_ref), r_ref the radius of the grains the scene stands for (half of --d-mm;
for a mix, half of its coarse median d50c). For r_ref = 1 mm one gyration is t* = 198.

Fits, on dphi(N) = phi(N) − phi(0), N = 0..G:
- log form: dphi ≈ c·ln(1 + t*/tau), the small-B limit of Eq. 7 (c = A·B); c is what
  ≤ 40 gyrations identify.
- Knight (Eq. 7) with A fixed: dphi = A − A/(1 + B·ln(1 + t*/tau)), B and tau fitted.
- Knight free: A, B and tau fitted, with 95 % confidence intervals and corr(A, B): A is
  identified only when the run reaches its asymptote.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from labtool.model.params import GRAVITY_M_S2
from labtool.model.rearrangement import rearrangement_group

PAPER_A = 0.052
"""Eq. 7's amplitude from the paper's DEM; the default fixed A of the Knight fit [-]."""

SECONDS_PER_GYRATION = 2.0
"""Lab time of one gyration at 30 rpm [s]."""

LOG_TAU_BOUNDS = (math.log(1e-3), math.log(1e7))


def t_star(gyrations, r_ref_m: float) -> np.ndarray:
    """t* of gyration N: N·2 s·sqrt(g/r_ref) [-]."""
    return np.asarray(gyrations, dtype=float) * SECONDS_PER_GYRATION * math.sqrt(GRAVITY_M_S2 / r_ref_m)


def _summary(resid: np.ndarray, dphi: np.ndarray, n_params: int) -> dict:
    ss = float(np.sum(resid ** 2))
    tot = float(np.sum((dphi - dphi.mean()) ** 2))
    return {"rmse": math.sqrt(ss / len(dphi)), "r2": (1 - ss / tot) if tot > 0 else None,
            "points": int(len(dphi)), "dof": int(len(dphi) - n_params)}


def fit_log(ts: np.ndarray, dphi: np.ndarray) -> dict:
    """dphi ≈ c·ln(1 + t*/tau): least squares in (c, ln tau)."""
    from scipy.optimize import least_squares  # scipy loads only when a run is fitted

    ts, dphi = np.asarray(ts, float), np.asarray(dphi, float)

    def resid(p):
        return p[0] * np.log1p(ts / math.exp(p[1])) - dphi

    best = None
    for guess in (1.0, 100.0, 1e4):
        c0 = float(dphi[-1] / max(math.log1p(ts[-1] / guess), 1e-12))
        r = least_squares(resid, [c0, math.log(guess)], bounds=([-1.0, LOG_TAU_BOUNDS[0]], [1.0, LOG_TAU_BOUNDS[1]]),
                          xtol=1e-14, ftol=1e-14, gtol=1e-14)
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None  # three starts were tried
    c, log_tau = best.x
    at_bound = bool(np.any(np.isclose(log_tau, LOG_TAU_BOUNDS, atol=1e-6)))
    return {"form": "dphi = c*ln(1 + t*/tau)", "c": float(c), "tau": math.exp(log_tau),
            "status": "at_bound" if at_bound else "fitted", **_summary(best.fun, dphi, 2)}


def fit_knight(ts: np.ndarray, dphi: np.ndarray, a: float = PAPER_A) -> dict:
    """Eq. 7 with A fixed: least squares in (ln B, ln tau)."""
    from scipy.optimize import least_squares  # scipy loads only when a run is fitted

    ts, dphi = np.asarray(ts, float), np.asarray(dphi, float)
    bounds = ([math.log(1e-6), LOG_TAU_BOUNDS[0]], [math.log(1e3), LOG_TAU_BOUNDS[1]])

    def resid(p):
        return rearrangement_group(ts, a, math.exp(p[0]), math.exp(p[1])) - dphi

    best = None
    for guess_b in (0.01, 0.17, 1.0):
        for guess_tau in (1.0, 100.0, 1e4):
            r = least_squares(resid, [math.log(guess_b), math.log(guess_tau)], bounds=bounds,
                              xtol=1e-14, ftol=1e-14, gtol=1e-14)
            if best is None or r.cost < best.cost:
                best = r
    assert best is not None  # nine starts were tried
    log_b, log_tau = best.x
    at_bound = bool(np.any(np.isclose(best.x, bounds[0], atol=1e-6) | np.isclose(best.x, bounds[1], atol=1e-6)))
    notes = []
    if float(np.max(dphi)) >= a:
        notes.append(f"dphi reaches {float(np.max(dphi)):.4f} >= A = {a}: Eq. 7 with this A cannot follow the run")
    return {"form": "dphi = A - A/(1 + B*ln(1 + t*/tau)), A fixed", "a": a, "b": math.exp(log_b),
            "tau": math.exp(log_tau), "status": "at_bound" if at_bound else "fitted", "notes": notes,
            **_summary(best.fun, dphi, 2)}


IDENTIFIABLE_HALF_WIDTH = 0.30
"""Knight's A counts as identified when its 95 % confidence half-width is at most this
fraction of A [-]."""


def fit_knight_free(ts: np.ndarray, dphi: np.ndarray) -> dict:
    """Eq. 7 with A, B and tau all fitted (least squares in A, ln B, ln tau), with 95 %
    confidence intervals from the linearised covariance s²·(JᵀJ)⁻¹ (Student t on the residual
    degrees of freedom; B and tau in log space, so their intervals are asymmetric) and the
    correlation of A and B. A parameter that runs to its bound is held there and reported in
    ``at_bound``; the other parameters' intervals are then conditional on it (B at its upper
    bound with tau large is the hyperbolic limit A·k·t*/(1 + k·t*), k = B/tau), and A does
    not count as identified. The residuals of phi(N) are serially correlated, so these
    intervals are a lower bound on the true uncertainty (docs/dem.md compares seeds)."""
    from scipy.optimize import least_squares  # scipy loads only when a run is fitted

    from scipy.special import stdtrit  # Student t quantile (scipy.stats is slow to import)

    ts, dphi = np.asarray(ts, float), np.asarray(dphi, float)
    lo = [1e-6, math.log(1e-6), LOG_TAU_BOUNDS[0]]
    hi = [1.0, math.log(1e3), LOG_TAU_BOUNDS[1]]

    def resid(p):
        return rearrangement_group(ts, p[0], math.exp(p[1]), math.exp(p[2])) - dphi

    def jac(p):
        a, b, tau = p[0], math.exp(p[1]), math.exp(p[2])
        x = ts / tau
        ell = np.log1p(x)
        q = 1.0 + b * ell
        return np.column_stack([b * ell / q, a * b * ell / q ** 2, -a * b / q ** 2 * x / (1.0 + x)])

    top = float(max(np.max(dphi), 1e-6))
    log = fit_log(ts, dphi)  # starts: the log form's slope c = A·B split at a few A
    c, tau0 = max(log["c"], 1e-6), min(max(log["tau"], 1e-2), 1e6)
    tries = [least_squares(resid, [min(guess_a, 0.99), math.log(min(max(c / guess_a, 1e-5), 1e2)), math.log(guess_tau)],
                           jac=jac, bounds=(lo, hi), xtol=1e-13, ftol=1e-13, gtol=1e-13)
             for guess_a in (1.2 * top, 2 * top, 5 * top) for guess_tau in (tau0, 10 * tau0)]
    best = min(tries, key=lambda r: r.cost)
    a, log_b, log_tau = best.x
    pinned = np.isclose(best.x, lo, atol=1e-6) | np.isclose(best.x, hi, atol=1e-6)
    at_bound = bool(np.any(pinned))
    out = {"form": "dphi = A - A/(1 + B*ln(1 + t*/tau)), A, B, tau fitted", "a": float(a), "b": math.exp(log_b),
           "tau": math.exp(log_tau), "status": "at_bound" if at_bound else "fitted",
           "at_bound": [name for name, p in zip(("a", "b", "tau"), pinned) if p], **_summary(best.fun, dphi, 3)}
    dof = len(dphi) - 3
    ci: dict[str, Any] = {"a_ci": None, "b_ci": None, "tau_ci": None, "a_half_width_rel": None, "corr_ab": None,
          "identifiable": False}
    free = np.flatnonzero(~pinned)  # a parameter at its bound is held there: the others' intervals are conditional
    jac_end = np.asarray(best.jac)  # the dense Jacobian jac() returned, at the solution
    jtj = jac_end[:, free].T @ jac_end[:, free]
    if dof > 0 and len(free) and np.linalg.matrix_rank(jtj) == len(free):
        cov = np.zeros((3, 3))
        cov[np.ix_(free, free)] = np.linalg.inv(jtj) * (2 * best.cost / dof)
        se = np.sqrt(np.maximum(np.diag(cov), 0))
        q = float(stdtrit(dof, 0.975))

        def interval(i, log):
            if pinned[i]:
                return None
            x = best.x[i]
            return [math.exp(x - q * se[i]), math.exp(x + q * se[i])] if log else [float(x - q * se[i]), float(x + q * se[i])]

        half = q * se[0]
        ci = {"a_ci": interval(0, False), "b_ci": interval(1, True), "tau_ci": interval(2, True),
              "a_half_width_rel": None if pinned[0] else float(half / a),
              "corr_ab": float(cov[0, 1] / (se[0] * se[1])) if se[0] > 0 and se[1] > 0 else None,
              "identifiable": bool(not at_bound and half / a <= IDENTIFIABLE_HALF_WIDTH)}
    return {**out, **ci}


def fit_run(gyration, phi, phi_core, r_ref_m: float, a: float = PAPER_A) -> dict:
    """Both fits on the global and (when measured) the core phi of a run."""
    n = np.asarray(gyration, dtype=float)
    ts = t_star(n, r_ref_m)
    out: dict[str, object] = {"t_star_per_gyration": float(t_star(1, r_ref_m)), "r_ref_mm": r_ref_m * 1e3}
    for key, series in (("global", phi), ("core", phi_core)):
        if series is None or any(v is None for v in series) or len(series) < 3:
            out[key] = None
            continue
        y = np.asarray(series, dtype=float)
        dphi = y - y[0]
        out[key] = {"dphi_final": float(dphi[-1]), "log": fit_log(ts, dphi), "knight": fit_knight(ts, dphi, a),
                    "knight_free": fit_knight_free(ts, dphi) if len(dphi) >= 5 else None}
    return out
