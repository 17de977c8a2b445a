"""Visco-plastic part, Eq. 4: two coarse grains of diameter d50c closing a FAM-filled gap
under the SGC pressure, solved three ways.

Eq. 4a: m·x'' = F0 - eta_n·gammadot·pi·G_f·R_eff² - 6·pi·eta_t·R_eff²·G_f²/(h0 - x)·x'
Eq. 4b: G_f = 1 - [1 + 2·V_L/(pi·R_eff·(h0 - x)²)]^-1/2

with F0 = sigma·pi·d50c²/4, R_eff = d50c/4, h0 = 2·delta_c, V_L = 8·delta_c³,
m = rho_p·pi·d50c³/6 (docs/model.md). Write D = h0 - x for the gap, a = 2·V_L/(pi·R_eff),
w = sqrt(1 + a/D²) (so G_f = 1 - 1/w), T = 6·pi·eta_t·R_eff²/F0 and
kappa = eta_n·gammadot·pi·R_eff²/F0 (the normal-stress resistance per unit G_f, relative
to the driving force).

- :func:`gap_closed_form`: overdamped (m = 0) and kappa = 0. Then dD/dt = -D/(T·G_f²),
  which integrates to t/T = f(w(D)) - f(w(h0)) with f(w) = ln((w + 1)²/w), and inverts
  exactly: (w + 1)²/w = E is a quadratic in w.
- :func:`gap_overdamped_ode`: m = 0 with the normal-stress term, stepped in
  sigma = ln(D/h0) (the gap never closes; a solver in x lets it go negative).
- :func:`gap_second_order`: the full Eq. 4a in (sigma, p) with p = -T·dsigma/dt, for a
  stiff solver; the inertial time m/c is 1e-9..1e-6 s against T ~ 100..1000 s.

Time is made dimensionless as tau = t/T in the solvers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from .gradation import ModelInputError

# The solve_ivp methods; the model's ode_solver option is validated against a subset (params).
IvpMethod = Literal["RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA"]

CLOSED_FORM_MAX_KAPPA = 1e-4
"""Largest normal-stress ratio kappa the closed form may neglect [-]. The default reading
(eta_s = eta_b) gives 2e-8..1e-5 for eta_b 0.01..100 Pa·s; its measured effect on phi is
in docs/model.md."""

_LOG4 = math.log(4.0)


@dataclass(frozen=True)
class ContactCell:
    """Geometry and scales of the Eq. 4 computational cell (paper Fig. 5), SI units.

    Attributes
    ----------
    d50c_m : coarse median size, the grain diameter [m]
    h0_m : initial gap 2·delta_c [m]
    r_eff_m : effective radius d50c/4 [m]
    v_l_m3 : FAM volume between the grains 8·delta_c³ [m³]
    a_m2 : 2·V_L/(pi·R_eff) [m²]
    cell_height_m : H0 = d50c + h0 [m]
    force_n : F0 = sigma·pi·d50c²/4 [N]
    mass_kg : grain mass rho_p·pi·d50c³/6 [kg]
    time_scale_s : T = 6·pi·eta_t·R_eff²/F0 [s]
    kappa : eta_n·gammadot·pi·R_eff²/F0 [-]
    """

    d50c_m: float
    h0_m: float
    r_eff_m: float
    v_l_m3: float
    a_m2: float
    cell_height_m: float
    force_n: float
    mass_kg: float
    time_scale_s: float
    kappa: float

    @property
    def inertia_ratio(self) -> float:
        """epsilon0 = m·h0/(T²·F0) [-]: inertia against viscous drag at the initial gap."""
        return self.mass_kg * self.h0_m / (self.time_scale_s ** 2 * self.force_n)


def contact_cell(d50c_m: float, delta_c_m: float, eta_t_pa_s: float, eta_n_pa_s: float,
                 sigma_pa: float, shear_rate_1_s: float, rho_p_kg_m3: float) -> ContactCell:
    """Build the Eq. 4 cell from the coarse median size and the coating thickness.

    Parameters
    ----------
    d50c_m : float
        Coarse median size [m].
    delta_c_m : float
        FAM coating thickness [m].
    eta_t_pa_s, eta_n_pa_s : float
        Effective tangential and normal viscosities of the FAM (Eqs. 6a, 6b) [Pa·s].
    sigma_pa : float
        Vertical pressure [Pa].
    shear_rate_1_s : float
        gammadot [1/s].
    rho_p_kg_m3 : float
        Grain density [kg/m³].
    """
    r_eff = d50c_m / 4.0
    h0 = 2.0 * delta_c_m
    v_l = 8.0 * delta_c_m ** 3
    force = sigma_pa * math.pi * d50c_m ** 2 / 4.0
    return ContactCell(
        d50c_m=d50c_m, h0_m=h0, r_eff_m=r_eff, v_l_m3=v_l,
        a_m2=2.0 * v_l / (math.pi * r_eff), cell_height_m=d50c_m + h0, force_n=force,
        mass_kg=rho_p_kg_m3 * math.pi * d50c_m ** 3 / 6.0,
        time_scale_s=6.0 * math.pi * eta_t_pa_s * r_eff ** 2 / force,
        kappa=eta_n_pa_s * shear_rate_1_s * math.pi * r_eff ** 2 / force,
    )


def film_coefficient(gap_m, v_l_m3: float, r_eff_m: float):
    """Eq. 4b: G_f = 1 - [1 + 2·V_L/(pi·R_eff·D²)]^-1/2 for gap D [-].

    Evaluated as z/((sqrt(1+z) + 1)·sqrt(1+z)), z = 2·V_L/(pi·R_eff·D²), which keeps
    precision when G_f is small (wide gap).
    """
    z = 2.0 * v_l_m3 / (math.pi * r_eff_m * np.asarray(gap_m, dtype=float) ** 2)
    return _film_from_z(z)


def _film_from_z(z):
    # Both forms are exact; the first keeps precision for small z, the second survives z = inf
    # (solver trial steps far outside the solution).
    with np.errstate(all="ignore"):
        root = np.sqrt(1.0 + z)
        return np.where(z < 1.0, z / ((root + 1.0) * root), 1.0 - 1.0 / root)


def check_compacts(cell: ContactCell, eta_s: str = "eta_b") -> None:
    """Refuse a cell whose normal-stress resistance exceeds the driving force at t = 0.

    Eq. 4a then pushes the grains apart: the specimen would decompact, which no SGC shows.
    That happens with the literal reading eta_s = eta_t of Eq. 6b (docs/model.md).
    """
    g0 = float(_film_from_z(cell.a_m2 / cell.h0_m ** 2))
    ratio = cell.kappa * g0
    if ratio >= 1.0:
        raise ModelInputError(
            f"option eta_s={eta_s}: the normal-stress resistance of Eq. 4a is {ratio:.3g} times "
            "the driving force at N = 0, so the grains are pushed apart and the specimen would "
            "decompact; use eta_s=eta_b (docs/model.md)")


def _unique_times(tau):
    tau = np.asarray(tau, dtype=float)
    grid, inverse = np.unique(tau, return_inverse=True)
    return grid, inverse.reshape(tau.shape)


def log_gap_closed_form(tau, a_over_h0sq: float):
    """ln(D/h0) of the overdamped, kappa = 0 solution at dimensionless times tau = t/T [-].

    Inverts t/T = f(w) - f(w0), f(w) = ln((w + 1)²/w), w = sqrt(1 + a/D²). With
    u = f(w) - ln 4 >= 0 and e = expm1(u) the root is w - 1 = 2·e + 2·sqrt(e·(1 + e));
    for u > 30 the same root is taken in logarithms so nothing overflows.

    Parameters
    ----------
    tau : array_like
        t/T, non-negative [-].
    a_over_h0sq : float
        a/h0² = 2·V_L/(pi·R_eff·h0²) [-].
    """
    tau = np.asarray(tau, dtype=float)
    z0 = a_over_h0sq
    q0 = z0 / (math.sqrt(1.0 + z0) + 1.0)                 # w0 - 1, without cancellation
    u0 = 2.0 * math.log1p(0.5 * q0) - math.log1p(q0)      # f(w0) - ln 4
    u = u0 + tau
    out = np.empty_like(u)
    small = u <= 30.0
    e = np.expm1(u[small])
    q = 2.0 * e + 2.0 * np.sqrt(e * (1.0 + e))            # w - 1
    # D² = a/(w² - 1) = a/(q(q + 2)); relative to h0²: z0/(q(q + 2)).
    out[small] = 0.5 * (math.log(z0) - np.log(q) - np.log(q + 2.0))
    big = ~small
    if np.any(big):
        c = u[big] + _LOG4
        y = np.exp(-c)
        log_w = c + np.log(0.5 * (1.0 - 2.0 * y + np.sqrt(1.0 - 4.0 * y)))
        out[big] = 0.5 * math.log(z0) - log_w - 0.5 * np.log1p(-np.exp(-2.0 * log_w))
    # At tau = 0 the expression returns 0 up to rounding; make N = 0 exact.
    out[tau == 0.0] = 0.0
    return out


def gap_closed_form(t_s, cell: ContactCell):
    """Gap D(t) [m] of the overdamped Eq. 4a without the normal-stress term (closed form).

    Raises
    ------
    ModelInputError
        When kappa exceeds :data:`CLOSED_FORM_MAX_KAPPA`: the neglected term would matter;
        use ``vp_method="overdamped_ode"``.
    """
    if cell.kappa > CLOSED_FORM_MAX_KAPPA:
        raise ModelInputError(
            f"option vp_method=closed_form neglects the normal-stress term of Eq. 4a, here "
            f"{cell.kappa:.3g} of the driving force per unit G_f (limit {CLOSED_FORM_MAX_KAPPA:g}); "
            "use vp_method=overdamped_ode")
    tau = np.asarray(t_s, dtype=float) / cell.time_scale_s
    return cell.h0_m * np.exp(log_gap_closed_form(tau, cell.a_m2 / cell.h0_m ** 2))


def _overdamped_rhs(z0: float, kappa: float):
    def rhs(_tau, y):
        with np.errstate(all="ignore"):
            z = z0 * np.exp(-2.0 * y[0])
            g = _film_from_z(z)
            return [-(1.0 - kappa * g) / g ** 2]

    def jac(_tau, y):
        with np.errstate(all="ignore"):
            z = z0 * np.exp(-2.0 * y[0])
            w = np.sqrt(1.0 + z)
            g = _film_from_z(z)
            dg = -z / w ** 3
            return [[dg * (2.0 - kappa * g) / g ** 3]]

    return rhs, jac


def _check_finite(log_gap, tau, vp_method: str, method: str) -> None:
    """Refuse a solver result that is not finite everywhere (the one check of both ODE
    readings): an empty or NaN value must never reach a curve."""
    bad = ~np.isfinite(log_gap)
    if np.any(bad):
        other = "closed_form" if vp_method != "closed_form" else "overdamped_ode"
        raise ModelInputError(
            f"option vp_method={vp_method}: solver {method} gave a non-finite gap from "
            f"t/T = {float(np.asarray(tau)[bad].min()):.3g} on (the solution left the range the solver can "
            f"follow); use vp_method={other}, another ode_solver or a tighter ode_rtol")


def log_gap_overdamped_ode(tau, a_over_h0sq: float, kappa: float = 0.0, method: str = "LSODA",
                           rtol: float = 1e-8, atol: float | None = None):
    """ln(D/h0) from the overdamped Eq. 4a stepped in sigma = ln(D/h0) [-].

    dsigma/dtau = -(1 - kappa·G_f)/G_f², tau = t/T, sigma(0) = 0.

    Parameters
    ----------
    tau : array_like
        Dimensionless times t/T >= 0, any order [-].
    a_over_h0sq : float
        a/h0² [-].
    kappa : float
        Normal-stress ratio (0 reproduces the closed form) [-].
    method : str
        scipy ``solve_ivp`` method (RK45, DOP853, LSODA, Radau, BDF).
    rtol, atol : float
        Tolerances; atol defaults to rtol (sigma is a log, so atol is a relative gap error).
    """
    grid, inverse = _unique_times(tau)
    out = np.zeros_like(grid)
    if grid[-1] > 0:
        rhs, jac = _overdamped_rhs(a_over_h0sq, kappa)
        extra = {"jac": jac} if method in ("Radau", "BDF", "LSODA") else {}
        with np.errstate(all="ignore"):  # rejected trial steps may overflow; results are checked
            from scipy.integrate import solve_ivp  # only the ODE readings need it (start-up cost)

            sol = solve_ivp(rhs, (0.0, grid[-1]), [0.0], method=cast(IvpMethod, method), t_eval=grid, rtol=rtol,
                            atol=rtol if atol is None else atol, **extra)
        if not sol.success:
            raise ModelInputError(f"option vp_method=overdamped_ode: solver {method} failed: {sol.message}")
        out = sol.y[0]
        _check_finite(out, grid, "overdamped_ode", method)
    return out[inverse]


def gap_overdamped_ode(t_s, cell: ContactCell, method: str = "LSODA", rtol: float = 1e-8,
                       atol: float | None = None):
    """Gap D(t) [m] of the overdamped Eq. 4a with its normal-stress term (ODE in ln gap)."""
    tau = np.asarray(t_s, dtype=float) / cell.time_scale_s
    return cell.h0_m * np.exp(log_gap_overdamped_ode(
        tau, cell.a_m2 / cell.h0_m ** 2, cell.kappa, method, rtol, atol))


def second_order_system(a_over_h0sq: float, kappa: float, eps0: float):
    """Right-hand side and Jacobian of the full Eq. 4a in (sigma, p), time tau = t/T.

    dsigma/dtau = -p,  dp/dtau = p² + (1 - kappa·G_f - G_f²·p)/eps,  eps = eps0·exp(sigma),
    with p = -dsigma/dtau (p = 0 at rest) and eps0 = m·h0/(T²·F0). Derived from
    m·x'' = F0·(1 - kappa·G_f) - F0·T·G_f²·x'/D with x = h0·(1 - exp(sigma)).
    """
    def rhs(_tau, y):
        sig, p = y
        g = _film_from_z(a_over_h0sq * np.exp(-2.0 * sig))
        return [-p, p * p + (1.0 - kappa * g - g * g * p) / (eps0 * np.exp(sig))]

    def jac(_tau, y):
        sig, p = y
        z = a_over_h0sq * np.exp(-2.0 * sig)
        w = np.sqrt(1.0 + z)
        g = _film_from_z(z)
        dg = -z / w ** 3
        inv_eps = 1.0 / (eps0 * np.exp(sig))
        d_sig = (-(kappa + 2.0 * g * p) * dg - (1.0 - kappa * g - g * g * p)) * inv_eps
        return [[0.0, -1.0], [d_sig, 2.0 * p - g * g * inv_eps]]

    return rhs, jac


def log_gap_second_order(tau, a_over_h0sq: float, kappa: float, eps0: float,
                         method: str = "Radau", rtol: float = 1e-8, atol: float | None = None):
    """ln(D/h0) from the full second-order Eq. 4a with a stiff solver [-].

    Starts at rest (x = 0, x' = 0). ``method`` should be implicit (Radau, BDF, LSODA):
    eps0 is ~1e-14, so an explicit method needs ~1/eps0 steps.
    """
    grid, inverse = _unique_times(tau)
    out = np.zeros_like(grid)
    if grid[-1] > 0:
        rhs, jac = second_order_system(a_over_h0sq, kappa, eps0)
        tol = rtol if atol is None else atol
        with np.errstate(all="ignore"):
            from scipy.integrate import solve_ivp  # only the ODE readings need it (start-up cost)

            sol = solve_ivp(rhs, (0.0, grid[-1]), [0.0, 0.0], method=cast(IvpMethod, method), t_eval=grid,
                            rtol=rtol, atol=tol, jac=jac)
        if not sol.success:
            raise ModelInputError(f"option vp_method=second_order: solver {method} failed: {sol.message}")
        out = sol.y[0]
        _check_finite(out, grid, "second_order", method)
    return out[inverse]


def gap_second_order(t_s, cell: ContactCell, method: str = "Radau", rtol: float = 1e-8,
                     atol: float | None = None):
    """Gap D(t) [m] of the full second-order Eq. 4a (reference solution)."""
    tau = np.asarray(t_s, dtype=float) / cell.time_scale_s
    return cell.h0_m * np.exp(log_gap_second_order(
        tau, cell.a_m2 / cell.h0_m ** 2, cell.kappa, cell.inertia_ratio, method, rtol, atol))


def compaction_ratio(gap_m, cell: ContactCell):
    """g_vp = H0/(H0 - x) = H0/(d50c + D) [-]; phi_vp = phi0·g_vp (1-D, docs/model.md)."""
    return cell.cell_height_m / (cell.d50c_m + np.asarray(gap_m))


def method_used(cell: ContactCell, vp_method: str) -> str:
    """The way Eq. 4 is solved for this cell: ``vp_method``, except that the closed form gives
    way to the overdamped ODE where the normal-stress term it neglects exceeds
    :data:`CLOSED_FORM_MAX_KAPPA` (a stiff binder, e.g. 1000 Pa·s at 400 kPa)."""
    if vp_method == "closed_form" and cell.kappa > CLOSED_FORM_MAX_KAPPA:
        return "overdamped_ode"
    return vp_method


def gap(t_s, cell: ContactCell, vp_method: str = "closed_form", ode_solver: str = "LSODA",
        ode_rtol: float = 1e-8):
    """Gap D(t) [m] by the chosen way to solve Eq. 4 (``ModelOptions.vp_method``, as
    :func:`method_used` routes it)."""
    vp_method = method_used(cell, vp_method)
    if vp_method == "closed_form":
        return gap_closed_form(t_s, cell)
    if vp_method == "overdamped_ode":
        return gap_overdamped_ode(t_s, cell, ode_solver, ode_rtol)
    if vp_method == "second_order":
        method = ode_solver if ode_solver in ("Radau", "BDF", "LSODA") else "Radau"
        return gap_second_order(t_s, cell, method, ode_rtol)
    raise ValueError(f"unknown vp_method {vp_method!r}")
