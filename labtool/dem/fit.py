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
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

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
        out[key] = {"dphi_final": float(dphi[-1]), "log": fit_log(ts, dphi), "knight": fit_knight(ts, dphi, a)}
    return out
