"""Eq. 10 and the public API: mix inputs, the tau_rp-independent model terms, and a
predicted compaction curve.

phi_u(N) = phi_vp(N) + xi(N)·dphi_rp(N)                                 (Eq. 10)
phi_vp(N) = phi0·g_vp(N),  g_vp = H0/(H0 - x(N))                       (docs/model.md)
phi(N) = 1 - w·ln(1 + exp((1 - phi_u)/w))   (voids_bound=soft, w = 0.01; docs/model.md)

g_vp and dphi_rp do not depend on tau_rp or phi0, so a calibration computes them once with
:func:`model_terms` and evaluates :func:`combine` for each trial (tau_rp, phi0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from labtool.records import Mix

from . import gradation as grad
from . import packing, rheology, viscoplastic
from .gradation import ModelInputError, SizeGroups
from .params import (COARSE_LIMIT_MM, DEFAULT_GB, DEFAULT_GSB, DEFAULT_PB_PCT,
                     PHI0_RANGE, PRESSURE_IMPOSED_FACTOR, WATER_DENSITY_KG_M3, ModelOptions)
from .rearrangement import rearrangement_total
from .redistribution import balancing_point, xi
from .terminal import progress, rp_progress, terminal_fraction, unbounded_curve, vp_progress

CSV_COLUMNS = ("gyration", "phi_vp", "dphi_rp", "xi", "phi", "pct_gmm")
"""Columns of :meth:`Prediction.csv_rows`."""


@dataclass(frozen=True)
class Quantity:
    """One model input as used: value, unit, and where it came from."""

    value: object
    unit: str
    source: str

    def as_dict(self) -> dict:
        value = self.value
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        return {"value": value, "unit": self.unit, "source": self.source}


@dataclass(frozen=True)
class MixInputs:
    """Everything the model derives from a mix before any gyration (SI inside ``cell``).

    ``quantities`` maps a name (``d50c_mm``, ``r50_mm``, ``delta_c_mm``, ``eta_t_pa_s``...)
    to a :class:`Quantity`; the attributes repeat the numbers the code needs.
    """

    mix_id: str
    groups: SizeGroups
    coarse_fraction: float
    d50c_mm: float
    d50f_mm: float
    r50_mm: float
    r50_source: str
    delta_c_mm: float
    vfam_over_vc: float
    eta_b_pa_s: float
    eta_t_pa_s: float
    eta_n_pa_s: float
    packing_index: float
    """Phi_CPM·Gsb/(Gmm·Ps), the compressible-packing estimate of phi_mix [-]; phi0 of an
    unmeasured mix is a calibrated multiple of it."""
    cell: viscoplastic.ContactCell
    quantities: dict
    warnings: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        """``{name: {"value", "unit", "source"}}``, JSON-ready."""
        return {name: q.as_dict() for name, q in self.quantities.items()}


MAX_COATING_RATIO = 0.5
"""delta_c/d50c above this (the closed form is tested over 1e-4..0.5, docs/model.md) gets a
warning: the coarse grains
float in FAM rather than forming the skeleton Eq. 4's cell assumes."""


def _positive(value, name: str, where: str) -> float:
    if value is None or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ModelInputError(f"{where}: {name} = {value!r} must be a finite number > 0")
    return float(value)


def mix_inputs(mix: Mix, options: ModelOptions = ModelOptions()) -> MixInputs:
    """Derive the model's inputs from a mix design (paper §2, docs/model.md).

    Parameters
    ----------
    mix : labtool.records.Mix
        Needs a gradation; binder content, Gsb, Gb and binder viscosity fall back to
        documented defaults with a warning.
    options : ModelOptions
        Readings (r50 definition, pan bound, eta_s, loading, eta_scale).

    Returns
    -------
    MixInputs

    Raises
    ------
    ModelInputError
        Naming the input at fault: no gradation, no coarse or no fine fraction, invalid
        numbers, or the decompacting eta_s reading.
    """
    where = f"mix {mix.id}"
    if mix.gradation is None:
        raise ModelInputError(f"{where}: no gradation; the model needs the sieve analysis")
    sieve, pct, warnings = grad.checked_gradation(mix.gradation.sieve_mm, mix.gradation.pct_passing, where)
    q: dict[str, Quantity] = {}

    def given_or_default(value, default, name, unit, what):
        if value is None:
            shown = f"{default:g}" if unit == "-" else f"{default:g} {unit}"
            warnings.append(f"{where}: {what} not given; default {shown} used")
            q[name] = Quantity(float(default), unit, "default")
            return float(default)
        q[name] = Quantity(_positive(value, name, where), unit, "mix")
        return float(value)

    gsb = given_or_default(mix.gsb, DEFAULT_GSB, "gsb", "-", "aggregate bulk specific gravity Gsb")
    gb = given_or_default(mix.gb, DEFAULT_GB, "gb", "-", "binder specific gravity Gb")
    pb = given_or_default(mix.pb_pct, DEFAULT_PB_PCT, "pb_pct", "%", "binder content Pb")
    if not pb < 100:
        raise ModelInputError(f"{where}: pb_pct = {pb} must be below 100")
    eta_b = _positive(mix.binder_viscosity_pa_s, "binder_viscosity_pa_s", where)
    if mix.binder_viscosity_defaulted:
        warnings.append(f"{where}: binder viscosity not given; default {eta_b:g} Pa·s used")
    q["eta_b_pa_s"] = Quantity(eta_b, "Pa·s", "default" if mix.binder_viscosity_defaulted else "mix")

    pan = options.pan_lower
    fine_share = grad.passing_fraction_at(COARSE_LIMIT_MM, sieve, pct, pan)
    coarse_fraction = 1.0 - fine_share
    if coarse_fraction <= 0:
        raise ModelInputError(
            f"{where}: gradation has no material coarser than {COARSE_LIMIT_MM} mm; "
            "the visco-plastic part needs a coarse fraction")
    if fine_share <= 0:
        raise ModelInputError(
            f"{where}: gradation has no material finer than {COARSE_LIMIT_MM} mm; "
            "the FAM rheology (Eqs. 5-6) needs a fine fraction")
    groups = grad.size_groups(sieve, pct, pan)
    d50c = grad.coarse_median_mm(sieve, pct, pan)
    d50f = grad.fine_median_mm(sieve, pct, pan)
    if mix.r50_override_mm is not None:
        r50 = _positive(mix.r50_override_mm, "r50_override_mm", where)
        r50_source = "override"
    else:
        r50 = grad.median_radius_mm(sieve, pct, options.r50_definition, pan)
        r50_source = options.r50_definition
    ratio = grad.fam_to_coarse_volume_ratio(coarse_fraction, pb, gsb, gb)
    delta_c = float(grad.coating_thickness_mm(d50c, ratio))
    if delta_c / d50c > MAX_COATING_RATIO:
        warnings.append(
            f"{where}: FAM coating delta_c/d50c = {delta_c / d50c:.2f} exceeds {MAX_COATING_RATIO} "
            f"(coarse fraction {coarse_fraction:.1%}): the coarse grains hardly touch, outside the "
            "range the visco-plastic cell was built and tested for (docs/model.md)")

    sigma = options.sigma_pa
    rate = options.shear_rate_1_s
    rho_p = gsb * WATER_DENSITY_KG_M3
    k = float(rheology.rheology_number(rheology.viscous_number(eta_b, rate, sigma),
                                       rheology.inertial_number(d50f * 1e-3, rate, sigma, rho_p)))
    mu_eff = float(rheology.friction_coefficient(k))
    phi_fam = float(rheology.fam_solid_fraction(k))
    if options.rheology == "pressure_imposed":
        eta_t_raw = PRESSURE_IMPOSED_FACTOR * float(rheology.pressure_imposed_viscosity(mu_eff, sigma, rate))
        eta_t_src = f"Eq. 6a, pressure-imposed: {PRESSURE_IMPOSED_FACTOR:g}·mu(K)·sigma/gammadot"
    else:
        eta_t_raw = float(rheology.tangential_viscosity(eta_b, rate, d50f * 1e-3, rho_p,
                                                        rheology.fam_jamming_gap(k)))
        eta_t_src = "Eq. 6a, phi_s = phi_FAM"
    eta_t = options.eta_scale * eta_t_raw
    eta_n = float(rheology.normal_viscosity(eta_b if options.eta_s == "eta_b" else eta_t, mu_eff))
    cell = viscoplastic.contact_cell(d50c * 1e-3, delta_c * 1e-3, eta_t, eta_n, sigma, rate, rho_p)
    viscoplastic.check_compacts(cell, options.eta_s)
    if viscoplastic.method_used(cell, options.vp_method) != options.vp_method:
        warnings.append(
            f"{where}: the normal-stress term of Eq. 4a is {cell.kappa:.3g} of the driving force per "
            f"unit G_f (binder viscosity {eta_b:g} Pa·s), above the {viscoplastic.CLOSED_FORM_MAX_KAPPA:g} "
            "the closed form may neglect: Eq. 4 is solved with the overdamped ODE (docs/model.md)")

    phi_cpm = packing.aggregate_packing(groups)
    if mix.gmm is not None:
        gmm = _positive(mix.gmm, "gmm", where)
        gmm_src = "mix"
    else:
        gmm = packing.max_theoretical_gravity(gsb, gb, pb)
        gmm_src = "100/(Ps/Gsb + Pb/Gb): no Gmm given, no absorbed binder assumed"
    packing_index = packing.mixture_fraction(phi_cpm, gsb, gmm, pb)

    gsrc = f"gradation, {pan} pan"
    q.update({
        "coarse_fraction": Quantity(coarse_fraction, "-", f"gradation, share > {COARSE_LIMIT_MM} mm"),
        "d50c_mm": Quantity(d50c, "mm", f"{gsrc}, log-linear median of the coarse fraction"),
        "d50f_mm": Quantity(d50f, "mm", f"{gsrc}, log-linear median of the fine fraction"),
        "r50_mm": Quantity(r50, "mm", r50_source),
        "vfam_over_vc": Quantity(ratio, "-", "Pb, Gb, Gsb, coarse fraction (docs/model.md)"),
        "delta_c_mm": Quantity(delta_c, "mm", "FAM shell on each coarse grain (docs/model.md)"),
        "rho_p_kg_m3": Quantity(rho_p, "kg/m³", "Gsb·1000"),
        "shear_rate_1_s": Quantity(rate, "1/s", "2·pi·n·theta (paper §1)"),
        "rheology_k": Quantity(k, "-", "Eq. 5a"),
        "mu_eff": Quantity(mu_eff, "-", "Eq. 5b"),
        "phi_fam": Quantity(phi_fam, "-", "Eq. 5c"),
        "eta_t_pa_s": Quantity(eta_t, "Pa·s", eta_t_src
                               + (f", times eta_scale {options.eta_scale:g}" if options.eta_scale != 1 else "")),
        "eta_n_pa_s": Quantity(eta_n, "Pa·s", f"Eq. 6b, eta_s = {options.eta_s}"),
        "phi_cpm": Quantity(phi_cpm, "-", f"compressible packing model, K = {packing.CPM_K:g}, "
                            f"beta = {packing.CPM_BETA:g} per size group"),
        "gmm": Quantity(gmm, "-", gmm_src),
        "packing_index": Quantity(packing_index, "-", "Phi_CPM·Gsb/(Gmm·Ps): the CPM packing as %Gmm/100"),
        "time_scale_s": Quantity(cell.time_scale_s, "s", "T = 6·pi·eta_t·R_eff²/F0 (Eq. 4)"),
        "normal_ratio": Quantity(cell.kappa, "-", "eta_n·gammadot·pi·R_eff²/F0 (Eq. 4a)"),
    })
    return MixInputs(
        mix_id=mix.id, groups=groups, coarse_fraction=coarse_fraction, d50c_mm=d50c,
        d50f_mm=d50f, r50_mm=r50, r50_source=r50_source, delta_c_mm=delta_c,
        vfam_over_vc=ratio, eta_b_pa_s=eta_b, eta_t_pa_s=eta_t, eta_n_pa_s=eta_n,
        packing_index=packing_index, cell=cell,
        quantities=q, warnings=tuple(warnings))


def gyration_array(gyrations) -> np.ndarray:
    """Gyrations requested: an int n means N = 1..n; otherwise the given numbers (>= 0)."""
    if isinstance(gyrations, (int, np.integer)):
        if gyrations < 1:
            raise ModelInputError(f"gyrations = {gyrations} must be >= 1")
        return np.arange(1, int(gyrations) + 1, dtype=float)
    n = np.asarray(gyrations, dtype=float).ravel()
    if n.size == 0 or not np.all(np.isfinite(n)) or np.any(n < 0):
        raise ModelInputError("gyrations must be a non-empty list of finite numbers >= 0")
    return n


@dataclass(frozen=True)
class ModelTerms:
    """The tau_rp- and phi0-independent pieces of Eq. 10 at each requested gyration.

    ``g_vp`` = H0/(H0 - x(N)) so that phi_vp = phi0·g_vp; ``dphi_rp`` is Eq. 8.
    """

    gyration: np.ndarray
    time_s: np.ndarray
    gap_m: np.ndarray
    g_vp: np.ndarray
    dphi_rp: np.ndarray
    inputs: MixInputs
    options: ModelOptions


def model_terms(mix_or_inputs, gyrations, options: ModelOptions = ModelOptions()) -> ModelTerms:
    """Compute g_vp (Eq. 4) and dphi_rp (Eqs. 7-8) at the requested gyrations only.

    Parameters
    ----------
    mix_or_inputs : Mix or MixInputs
        A mix (its inputs are derived with ``options``) or inputs already derived.
    gyrations : int or array_like
        An int n for N = 1..n, or gyration numbers >= 0 in any order.
    options : ModelOptions
    """
    inputs = mix_or_inputs if isinstance(mix_or_inputs, MixInputs) else mix_inputs(mix_or_inputs, options)
    n = gyration_array(gyrations)
    t = n / options.speed_rev_s
    d = viscoplastic.gap(t, inputs.cell, options.vp_method, options.ode_solver, options.ode_rtol)
    g_vp = viscoplastic.compaction_ratio(d, inputs.cell)
    dphi = rearrangement_total(t, inputs.groups, options.rp_length, options.rp_a,
                               options.rp_b, options.rp_tau, rp_time=options.rp_time,
                               gyration=n)
    return ModelTerms(gyration=n, time_s=t, gap_m=d, g_vp=g_vp, dphi_rp=dphi,
                      inputs=inputs, options=options)


def voids_bound(phi_u, options: ModelOptions):
    """Eq. 10's sum phi_u held below phi = 1 (no negative air voids) [-].

    Reading ``voids_bound=soft`` (default, docs/model.md "Eq. 10 reading: the air-voids
    bound"): phi = 1 - w·ln(1 + exp((1 - phi_u)/w)), a smooth minimum of phi_u and 1 of width
    w = ``voids_bound_width`` (a volume fraction of air voids). It changes phi by less than
    w·exp(-(1 - phi_u)/w): under 2e-11 at phi_u = 0.80, 5e-4 at 0.97; phi -> 1 as phi_u grows.
    ``voids_bound=none`` is the paper's unbounded sum.
    """
    phi_u = np.asarray(phi_u, dtype=float)
    if options.voids_bound == "none":
        return phi_u
    w = options.voids_bound_width
    # Below phi_u = 1 the same function is written phi_u - w·ln(1 + exp((phi_u - 1)/w)), so
    # that each side is computed without cancellation (and stays monotone in floating point).
    z = -np.abs(phi_u - 1.0) / w
    return np.where(phi_u <= 1.0, phi_u, 1.0) - w * np.log1p(np.exp(z))


def voids_bound_slope(phi_u, options: ModelOptions):
    """d phi / d phi_u of :func:`voids_bound` [-]: 1/(1 + exp(-(1 - phi_u)/w)), in (0, 1]."""
    phi_u = np.asarray(phi_u, dtype=float)
    if options.voids_bound == "none":
        return np.ones_like(phi_u)
    return 0.5 * (1.0 + np.tanh(0.5 * (1.0 - phi_u) / options.voids_bound_width))


def combine(terms: ModelTerms, phi0, tau_rp):
    """Eq. 10 from precomputed terms [-], held below 1 by :func:`voids_bound`, in the terms'
    reading: terminal, bound(phi0 + (phi_T - phi0)·P(N)); additive,
    bound(phi0·g_vp + xi(N, tau_rp)·dphi_rp).

    ``phi0`` and ``tau_rp`` broadcast against the gyrations (pass shape (k, 1) arrays to
    evaluate k trials at once).
    """
    phi0 = np.asarray(phi0, dtype=float)
    if terms.options.compaction == "terminal":
        phi_t = terminal_fraction(terms.inputs.packing_index, terms.options.terminal_c)
        return voids_bound(unbounded_curve(phi0, phi_t, terminal_progress(terms, tau_rp)), terms.options)
    return voids_bound(phi0 * terms.g_vp + xi(terms.gyration, tau_rp) * terms.dphi_rp, terms.options)


@dataclass(frozen=True)
class Prediction:
    """A predicted compaction curve with everything needed to report it."""

    mix_id: str
    gyration: np.ndarray
    phi_vp: np.ndarray
    dphi_rp: np.ndarray
    xi: np.ndarray
    phi: np.ndarray
    pct_gmm: np.ndarray
    inputs: dict
    readings: dict
    warnings: list = field(default_factory=list)
    progress: np.ndarray | None = None
    """Terminal reading: P(N), the share of the way from phi0 to phi_T [-] (None: additive)."""
    phi_unbounded: np.ndarray | None = None
    """Terminal reading: phi0 + (phi_T - phi0)·P(N) before the air-voids bound [-]."""

    @property
    def phi_terms(self) -> np.ndarray:
        """Eq. 10 before the air-voids bound [-] (phi is the bounded curve; the two agree below
        about 0.97): the terminal reading's phi0 + (phi_T - phi0)·P(N), or the additive sum
        phi_vp + xi·dphi_rp."""
        if self.phi_unbounded is not None:
            return self.phi_unbounded
        return self.phi_vp + self.xi * self.dphi_rp

    def to_json_dict(self) -> dict:
        """JSON-ready dict: mix, inputs (value/unit/source), readings, warnings, curve."""
        curve = {name: getattr(self, name).tolist() for name in CSV_COLUMNS}
        curve["gyration"] = [_number(v) for v in self.gyration]
        return {"mix_id": self.mix_id, "inputs": self.inputs, "readings": self.readings,
                "warnings": list(self.warnings), "curve": curve}

    def csv_rows(self, header: bool = True) -> list[list]:
        """Rows for ``csv.writer``: the header :data:`CSV_COLUMNS` first, then one per N."""
        rows = [list(CSV_COLUMNS)] if header else []
        for k in range(self.gyration.size):
            rows.append([_number(self.gyration[k])] + [float(getattr(self, c)[k]) for c in CSV_COLUMNS[1:]])
        return rows


def _number(v):
    v = float(v)
    return int(v) if v.is_integer() else v


def check_phi0(phi0, source: str, where: str) -> float:
    """phi0 as a float, or a ModelInputError naming where it came from and the range
    :data:`labtool.model.params.PHI0_RANGE` (the one check of phi0)."""
    lo, hi = PHI0_RANGE
    if not (isinstance(phi0, (int, float)) and not isinstance(phi0, bool) and math.isfinite(phi0)
            and lo <= phi0 <= hi):
        raise ModelInputError(f"{where}: phi0 = {phi0!r} ({source}) must lie in [{lo:g}, {hi:g}] "
                              "(volume fraction at N = 0; docs/model.md, \"Option ranges\")")
    return float(phi0)


def predict_curve(mix: Mix, gyrations, options: ModelOptions = ModelOptions(), *,
                  phi0: float, phi0_source: str) -> Prediction:
    """Predict phi(N) for a mix design (Eq. 10).

    Parameters
    ----------
    mix : labtool.records.Mix
    gyrations : int or array_like
        An int n for N = 1..n, or gyration numbers >= 0.
    options : ModelOptions
        Readings and parameters; defaults as in docs/model.md.
    phi0 : float
        Mixture volume fraction before the first gyration, within :data:`PHI0_RANGE` [-].
    phi0_source : str
        Where phi0 came from (``"--phi0"``, ``"specimen S1 at N = 0"``, ``"DEFAULT_PHI0"``);
        reported with the inputs.

    Returns
    -------
    Prediction
        Arrays gyration, phi_vp, dphi_rp, xi, phi, pct_gmm = 100·phi. phi is Eq. 10's sum
        phi_vp + xi·dphi_rp held below 1 by :func:`voids_bound`; a warning says from which N
        the sum itself passes 1. With ``voids_bound=none`` phi is the unbounded sum and
        phi > 1 is returned with a "model failure: negative air voids" warning.
    """
    where = f"mix {mix.id}"
    phi0 = check_phi0(phi0, phi0_source, where)
    inputs = mix_inputs(mix, options)
    terms = model_terms(inputs, gyrations, options)
    tau_rp, tau_source, tau_warnings = balancing_point(inputs.r50_mm, options, where)
    xi_n = xi(terms.gyration, tau_rp)
    phi_vp = phi0 * terms.g_vp
    warnings = list(inputs.warnings) + tau_warnings
    share = phi_terminal = None
    if options.compaction == "terminal":
        share = terminal_progress(terms, tau_rp)
        phi_terminal = terminal_fraction(inputs.packing_index, options.terminal_c)
        if phi_terminal < phi0:
            raise ModelInputError(
                f"{where}: terminal density {phi_terminal:.4f} (terminal_c {options.terminal_c:g} × packing index "
                f"{inputs.packing_index:.4f}) lies below phi0 = {phi0:.4f} ({phi0_source}): the mix would loosen "
                "under gyration; give a larger terminal_c or check phi0 and the mix's gravities")
        phi_u = unbounded_curve(phi0, phi_terminal, share)
    else:
        phi_u = phi_vp + xi_n * terms.dphi_rp
    phi = voids_bound(phi_u, options)
    over = phi_u > 1.0
    if share is not None:
        if np.any(over):
            first = _number(terms.gyration[over].min())
            warnings.append(
                f"{where}: the terminal reading's curve before the air-voids bound passes phi = 1 "
                f"from N = {first}; from there the curve is the bound (no air voids left)")
    elif np.any(over):
        first = _number(terms.gyration[over].min())
        if options.voids_bound == "none":
            warnings.append(
                f"{where}: model failure: negative air voids (phi > 1) from N = {first} "
                f"(max phi {phi.max():.4f}); values are returned unclipped")
        else:
            warnings.append(
                f"{where}: the model's terms phi_vp + xi·dphi_rp pass phi = 1 from N = {first} "
                f"(max {phi_u.max():.4f}); from there the curve is the air-voids bound "
                f"(voids_bound=soft), not a prediction of the terms")
    used = inputs.as_dict()
    used["tau_rp"] = Quantity(tau_rp, "gyrations", tau_source).as_dict()
    used["phi0"] = Quantity(float(phi0), "-", phi0_source).as_dict()
    if phi_terminal is not None:
        used["phi_terminal"] = Quantity(float(phi_terminal), "-", (
            f"c_T·Phi_CPM·Gsb/(Gmm·Ps), c_T = {options.terminal_c:.4g} (terminal reading of Eq. 10)")).as_dict()
    return Prediction(mix_id=mix.id, gyration=terms.gyration, phi_vp=phi_vp,
                      dphi_rp=terms.dphi_rp, xi=xi_n, phi=phi, pct_gmm=100.0 * phi,
                      inputs=used, readings=options.readings(), warnings=warnings,
                      progress=share, phi_unbounded=phi_u if share is not None else None)


def terminal_progress(terms: ModelTerms, tau_rp):
    """P(N) of the terminal reading from precomputed terms [-]: the options' progress_weight
    times the gap closed (Eq. 4) plus the rest times the rearrangement done (Eqs. 7-9)."""
    opts = terms.options
    dphi, a = terms.dphi_rp, opts.rp_a
    if not a > 0:  # the share does not depend on A (Eq. 8 is linear in it): take A = 1
        dphi, a = rearrangement_total(terms.time_s, terms.inputs.groups, opts.rp_length, 1.0, opts.rp_b,
                                      opts.rp_tau, rp_time=opts.rp_time, gyration=terms.gyration), 1.0
    return progress(vp_progress(terms.gap_m, terms.inputs.cell.h0_m),
                    rp_progress(terms.gyration, tau_rp, dphi, a), opts.progress_weight)
