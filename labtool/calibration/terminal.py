"""Calibration of the terminal reading of Eq. 10 (labtool.model.terminal): five pooled numbers
fitted on every specimen at once, full per-gyration logs and design summaries alike.

Unknowns (one value for the whole calibration):

- ``phi0_c``: phi0 of an unmeasured mix = phi0_c·packing index (the phi0 relation);
- ``terminal_c``: terminal density phi_T = terminal_c·packing index;
- ``eta_scale``: Eq. 6a's multiplier (the visco-plastic time scale, Eq. 4);
- ``progress_weight``: the visco-plastic share w of the progress P(N);
- ``tau_rp``: Eq. 9's balancing point, one value (the data give no r50 trend).

A specimen with an N = 0 reading starts from it (its replicate's own phi0: that is what
makes replicates converge) and adds one residual, phi0_c·index − phi0, to the phi0
relation; a curve without one (a design summary: the mix's %Gmm at Nini, Ndes, Nmax; or a
log that starts at N = 1) starts from phi0_c·index. Each mix carries the same total weight: a point's weight is 1/sqrt(points of
its mix), so one lab's 50-gyration logs do not drown a state's three-point design summaries
(docs/calibration.md, "Terminal reading").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from labtool.model import voids_bound
from labtool.model.terminal import progress, rp_progress, unbounded_curve

from .data import SpecimenData
from .fit import dphi_rp_pooled, g_vp_scaled

NAMES = ("phi0_c", "terminal_c", "eta_scale", "progress_weight", "tau_rp")
UNITS = {"phi0_c": "-", "terminal_c": "-", "eta_scale": "-", "progress_weight": "-", "tau_rp": "gyrations"}
LOG_PARAMS = ("eta_scale", "tau_rp")
"""Fitted in logarithms (positive, scale-like)."""
START = {"phi0_c": 0.91, "terminal_c": 1.2, "eta_scale": 2.0, "progress_weight": 0.6, "tau_rp": 5.0}
BOUNDS = {"phi0_c": (0.5, 1.2), "terminal_c": (1.0, 1.6), "eta_scale": (1e-2, 1e2),
          "progress_weight": (0.0, 1.0), "tau_rp": (0.1, 1e3)}


def _to_x(name: str, value: float) -> float:
    return math.log(value) if name in LOG_PARAMS else value


def _from_x(name: str, x: float) -> float:
    return math.exp(x) if name in LOG_PARAMS else float(x)


def vp_share(s: SpecimenData, eta_scale: float, options) -> np.ndarray:
    """x(N)/h0 of a specimen at a trial eta_scale [-] (Eq. 4; g_vp rescaled, not re-solved)."""
    cell = s.inputs.cell
    g = g_vp_scaled(s, eta_scale, options)
    return (cell.cell_height_m / cell.h0_m) * (1.0 - 1.0 / g)


def rp_unit(s: SpecimenData, options) -> np.ndarray:
    """Eq. 8 with A = 1 at s.n [-]: the rearrangement share needs dphi_rp/A, which does not
    depend on A (Eq. 7 is linear in it)."""
    return s.dphi_rp / options.rp_a if options.rp_a > 0 else dphi_rp_pooled(s, 1.0, options.rp_b, options.rp_tau)


def specimen_curve(s: SpecimenData, values: dict, options, *, own_phi0: bool = True):
    """(phi at s.n, phi0 used, phi0 from the relation) for one specimen and trial values [-].

    ``own_phi0``: start from the specimen's N = 0 reading when it has one (calibration);
    False: from the relation, as for a mix the calibration has not seen (held-out skill)."""
    index = float(s.inputs.packing_index)
    phi0_rel = values["phi0_c"] * index
    phi0 = s.phi0_measured if (own_phi0 and s.phi0_measured is not None) else phi0_rel
    p = progress(vp_share(s, values["eta_scale"], options),
                 rp_progress(s.n, values["tau_rp"], rp_unit(s, options), 1.0),
                 values["progress_weight"])
    return voids_bound(unbounded_curve(phi0, values["terminal_c"] * index, p), options), phi0, phi0_rel


@dataclass(frozen=True)
class TerminalFit:
    values: dict
    stderr: dict  # name -> standard error (None when not determined)
    at_bound: tuple
    corr: np.ndarray | None
    model_pct: list  # per specimen, %Gmm at s.n
    phi0_used: list
    rmse: list
    success: bool
    message: str
    evaluations: int


def fit_terminal(specimens: list[SpecimenData], options) -> TerminalFit:
    """Least squares over the five pooled unknowns (module docstring); standard errors from
    the Jacobian at the optimum, scaled by the residual variance."""
    by_mix: dict[str, list[SpecimenData]] = {}
    for s in specimens:
        by_mix.setdefault(s.mix_id, []).append(s)
    weight = {m: 1.0 / math.sqrt(sum(s.n.size + (s.phi0_measured is not None) for s in g))
              for m, g in by_mix.items()}

    def unpack(x):
        return {name: _from_x(name, v) for name, v in zip(NAMES, x)}

    def residuals(x):
        values = unpack(x)
        out = []
        for s in specimens:
            w = weight[s.mix_id]
            phi, _, phi0_rel = specimen_curve(s, values, options)
            out.append(w * (phi - s.phi))
            if s.phi0_measured is not None:
                out.append(np.array([w * (phi0_rel - s.phi0_measured)]))
        return np.concatenate(out)

    x0 = np.array([_to_x(n, START[n]) for n in NAMES])
    lo = np.array([_to_x(n, BOUNDS[n][0]) for n in NAMES])
    hi = np.array([_to_x(n, BOUNDS[n][1]) for n in NAMES])
    res = least_squares(residuals, x0, bounds=(lo, hi), x_scale="jac")
    values = unpack(res.x)
    m, k = res.fun.size, len(NAMES)
    s2 = float(res.fun @ res.fun) / max(m - k, 1)
    span = hi - lo
    at_bound = tuple(n for n, v, a, b, d in zip(NAMES, res.x, lo, hi, span)
                     if min(v - a, b - v) < 1e-6 * max(d, 1.0))
    stderr: dict = {n: None for n in NAMES}
    corr = None
    try:
        jac = np.asarray(res.jac)  # dense: no jac_sparsity was given
        cov_x = s2 * np.linalg.inv(jac.T @ jac)
        sd_x = np.sqrt(np.clip(np.diag(cov_x), 0.0, None))
        corr = cov_x / np.outer(sd_x, sd_x)
        for i, n in enumerate(NAMES):
            if n in at_bound or not np.isfinite(sd_x[i]):
                continue
            # Delta method for the log-fitted parameters.
            stderr[n] = float(sd_x[i] * (values[n] if n in LOG_PARAMS else 1.0))
    except np.linalg.LinAlgError:
        pass
    model_pct, phi0_used, rmse = [], [], []
    for s in specimens:
        phi, phi0, _ = specimen_curve(s, values, options)
        model_pct.append(100.0 * phi)
        phi0_used.append(float(phi0))
        rmse.append(float(np.sqrt(np.mean((100.0 * (phi - s.phi)) ** 2))))
    return TerminalFit(values=values, stderr=stderr, at_bound=at_bound, corr=corr,
                       model_pct=model_pct, phi0_used=phi0_used, rmse=rmse,
                       success=bool(res.success), message=str(res.message), evaluations=int(res.nfev))
