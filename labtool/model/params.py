"""Every constant of the hybrid compaction model, with its unit and source, and the
selectable readings (:class:`ModelOptions`).

The paper is T. Man, "A Hybrid Model to Predict the Gyratory Compaction of Hot Mixed
Asphalt" (preprint 2019); equation numbers below are the paper's. Where the paper leaves a
quantity undefined, the reading is the model card's (docs/model.md), which gives each
reading's measured effect. Units:
SI inside the code (m, s, Pa, kg); options use the lab's units (kPa, rpm, degrees, mm) and
say so in their names.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Iterable, Mapping

GRAVITY_M_S2 = 9.81
"""Gravitational acceleration [m/s²], used in Eq. 7's time scale t* = t·sqrt(g/r)."""

COARSE_LIMIT_MM = 2.36
"""Coarse aggregate is retained on 2.36 mm; the FAM is everything finer plus binder (paper §1)."""

DEFAULT_PHI0 = 0.81
"""Mixture volume fraction before the first gyration when neither the user nor a specimen
gives one [-]. It is the median (81.5 %Gmm, rounded down to 0.81) of the nine N = 0 values of
the FHWA PITC workbook (77.9-85.1 %Gmm), the only per-gyration data the project holds; see
docs/model.md. Calibration replaces it with a relation."""

DEFAULT_GSB = 2.65
"""Aggregate bulk specific gravity when the mix does not give one [-] (docs/model.md)."""

DEFAULT_GB = 1.03
"""Binder specific gravity when the mix does not give one [-] (docs/model.md)."""

DEFAULT_PB_PCT = 5.0
"""Binder content when the mix does not give one [% of mix mass]; a typical dense-graded
value, always reported as a defaulted input."""

WATER_DENSITY_KG_M3 = 1000.0
"""Density of water [kg/m³]; particle density rho_p = Gsb·1000."""

PRESSURE_IMPOSED_FACTOR = 60.0
"""Factor on the pressure-imposed Eq. 6a reading eta_t = factor·mu(K)·sigma/gammadot [-].

Unscaled, that reading gives an Eq. 4 time scale T = 1.5·mu/gammadot of about 6 s, so the
visco-plastic part would finish within the first gyrations; real curves keep densifying
for hundreds. The factor is the pooled eta_scale calibrated on the FHWA PITC curves
(63 with Eq. 7's A pooled beside it, 49 without), rounded; a calibration refits a pooled
multiplier eta_scale on top of it (docs/model.md, "Eq. 6a reading")."""

TERMINAL_C = 1.26
"""Uncalibrated terminal-packing coefficient of the terminal reading of Eq. 10 [-]: the value
calibrated on the three FHWA PITC mixes (1.263, with eta_scale 2.15, progress_weight 0.62 and
tau_rp 4.2 pooled), rounded; a calibration refits it (docs/model.md, "Eq. 10, terminal
reading")."""

PROGRESS_WEIGHT = 0.62
"""Uncalibrated share of the terminal reading's progress carried by the visco-plastic gap
closure [-] (FHWA PITC calibration, rounded; docs/model.md)."""

TABLE1_R50_MM = (1.41, 1.54, 1.68)
"""Median radii printed in the paper's Table 1 for 3N30, 3N50, 3N100 [mm]."""

TABLE1_TAU_RP = (27.6, 26.3, 24.4)
"""Balancing points printed in the paper's Table 1 for 3N30, 3N50, 3N100 [gyrations]."""

TABLE1_PARABOLA = (-13.2275, 29.0212, 12.9778)
"""Coefficients (highest power first, r50 in mm) of the only parabola through Table 1's
three (r50, tau_rp) points; Fig. 10's equation is missing from the paper (docs/model.md)."""


@dataclass(frozen=True)
class RheologyConstants:
    """Constants of the FAM rheology (Eqs. 5-6), after Trulsson et al. as quoted by the paper.

    All are dimensionless fitting parameters except where a unit is given in the field's
    metadata.
    """

    alpha: float = field(default=0.03, metadata={"unit": "-", "source": "Eq. 5a, paper §2.1"})
    mu1: float = field(default=0.265, metadata={"unit": "-", "source": "Eq. 5b, paper §2.1"})
    mu2: float = field(default=2.2, metadata={"unit": "-", "source": "Eq. 5b, paper §2.1"})
    k0: float = field(default=0.5, metadata={"unit": "-", "source": "Eq. 5b, paper §2.1"})
    phi_m: float = field(default=0.605, metadata={"unit": "-", "source": "Eq. 5c, paper §2.1"})
    beta_k: float = field(default=0.8, metadata={"unit": "-", "source": "Eq. 5c, paper §2.1"})
    exponent: float = field(default=-2.52, metadata={"unit": "-", "source": "Eq. 6a"})
    divisor: float = field(default=26.0, metadata={"unit": "-", "source": "Eq. 6a"})


RHEOLOGY = RheologyConstants()

# Named choices for the string options; the first of each tuple is the default.
CHOICES: dict[str, tuple[str, ...]] = {
    "rheology": ("pressure_imposed", "phi_fam"),
    "eta_s": ("eta_b", "eta_t"),
    "vp_method": ("closed_form", "overdamped_ode", "second_order"),
    "rp_length": ("radius", "diameter"),
    "rp_time": ("paper", "gyrations"),
    "voids_bound": ("soft", "none"),
    "compaction": ("terminal", "additive"),
    "pan_lower": ("half_finest", "quarter_finest", "tenth_finest"),
    "r50_definition": ("log_linear", "linear", "geometric_mean"),
    "ode_solver": ("LSODA", "RK45", "DOP853", "Radau", "BDF"),
}

OPTION_RANGES: dict[str, tuple[float, float, str]] = {
    "sigma_kpa": (100.0, 2000.0, "kPa"),
    "speed_rpm": (1.0, 120.0, "rpm"),
    "angle_deg": (0.1, 5.0, "deg"),
    "voids_bound_width": (0.0, 0.1, "-"),
    "eta_scale": (1e-6, 1e9, "-"),
    "ode_rtol": (1e-14, 0.1, "-"),
    "rp_a": (0.0, 1e4, "-"),
    "rp_b": (0.0, 1e3, "-"),
    "rp_tau": (0.0, 1e9, "-"),
    "tau_rp": (0.0, 1e6, "gyrations"),
    "terminal_c": (1.0, 2.0, "-"),
    "progress_weight": (0.0, 1.0, "-"),
}
"""Physical range (lo, hi, unit) of each numeric option, inclusive; a lower bound of 0 is
exclusive except for the amplitudes in ``_ZERO_ALLOWED``. Eq. 7's A may pass 1 because only
A·B matters as B -> 0 (a DEM log-form fit gives A = c/B with B = 1e-3). Far wider than any SGC (600 kPa,
30 rpm, 1.16-1.25 deg): they stop mistyped values (an angle of 1e300 deg, a bound width that
makes phi negative) before they reach the equations (docs/model.md, "Option ranges")."""

_ZERO_ALLOWED = ("rp_a", "rp_b", "progress_weight")

PHI0_RANGE = (0.5, 1.0)
"""phi0, the mixture volume fraction at N = 0, must lie in [0.5, 1] [-]: a loose mix in the
mould is at 75-88 %Gmm, and below 50 %Gmm (the import limit of a compactor's %Gmm) it is
not an asphalt specimen (docs/model.md, "Option ranges")."""



PAN_LOWER_FACTOR = {"half_finest": 0.5, "quarter_finest": 0.25, "tenth_finest": 0.1}
"""Lower bound of the pan group as a fraction of the finest sieve (docs/model.md)."""


def _opt(default, unit: str, source: str):
    return field(default=default, metadata={"unit": unit, "source": source})


@dataclass(frozen=True)
class ModelOptions:
    """The readings and adjustable parameters of one model run. Frozen: derive variants with
    :meth:`with_overrides` or :func:`parse_option_assignments`.

    Each field's metadata carries its unit and its source (paper equation or
    docs/model.md); :data:`CHOICES` lists the valid names of the string options.
    """

    rheology: str = _opt("pressure_imposed", "-",
                         "Eq. 6a reading: pressure-imposed eta_t = mu(K)·sigma/gammadot (default) "
                         "or phi_s = phi_FAM(K) (inverts the viscosity and pressure signs); docs/model.md")
    eta_s: str = _opt("eta_b", "-", "Eq. 6b suspending viscosity; docs/model.md (eta_t decompacts)")
    vp_method: str = _opt("closed_form", "-", "Eq. 4 solution; docs/model.md")
    ode_solver: str = _opt("LSODA", "-", "scipy solve_ivp method for the ODE variants")
    ode_rtol: float = _opt(1e-8, "-", "relative tolerance of the ODE variants")
    rp_length: str = _opt("radius", "-", "Eq. 7 length scale of t*; docs/model.md")
    rp_time: str = _opt("paper", "-", "Eq. 7 time mapping: t* = t·sqrt(g/L) (paper) or t* = N "
                        "(gyrations); docs/model.md")
    voids_bound: str = _opt("soft", "-", "Eq. 10 reading: phi held below 1 (no negative air voids) by a "
                            "smooth minimum of width voids_bound_width (soft, default) or the paper's "
                            "unbounded sum (none); docs/model.md")
    voids_bound_width: float = _opt(0.01, "-", "width of the soft air-voids bound, as a volume "
                                    "fraction (0.01 = 1 % air voids); docs/model.md")
    pan_lower: str = _opt("half_finest", "-", "pan group lower bound; docs/model.md")
    r50_definition: str = _opt("log_linear", "-", "median radius of the gradation; docs/model.md")
    sigma_kpa: float = _opt(600.0, "kPa", "SGC vertical pressure; paper §1")
    speed_rpm: float = _opt(30.0, "rpm", "SGC gyration speed; paper §1")
    angle_deg: float = _opt(1.25, "deg", "SGC gyration angle the model uses, as given (1.25 external "
                                "or 1.16 internal: the same nominal effort); docs/model.md")
    rp_a: float = _opt(0.052, "-", "Eq. 7 amplitude A")
    rp_b: float = _opt(0.17, "-", "Eq. 7 rate B")
    rp_tau: float = _opt(1.0, "-", "Eq. 7 dimensionless time tau; not in paper, docs/model.md")
    tau_rp: float | None = _opt(None, "gyrations", "Eq. 9 balancing point; None = from curve")
    tau_rp_poly: tuple[float, ...] = _opt(TABLE1_PARABOLA, "gyrations(mm)",
                                          "tau_rp(r50) polynomial, highest power first; docs/model.md")
    tau_rp_log: bool = _opt(False, "-", "tau_rp_poly gives ln(tau_rp) (calibrated curves, never <= 0) "
                            "instead of tau_rp (the Table 1 parabola)")
    tau_rp_r50_range_mm: tuple[float, float] = _opt((1.41, 1.68), "mm",
                                                    "r50 range the tau_rp curve was fitted on")
    eta_scale: float = _opt(1.0, "-", "multiplier on eta_t (ageing, RAP); docs/calibration.md")
    compaction: str = _opt("terminal", "-", "Eq. 10 reading: the mechanisms set the rate of "
                           "compaction toward the mix's own terminal density (terminal, default) or "
                           "their volume fractions add (additive, the paper's); docs/model.md")
    terminal_c: float = _opt(TERMINAL_C, "-", "terminal reading: the skeleton's terminal packing as a "
                             "multiple of its CPM packing, phi_T = c_T·Phi_CPM·Gsb/(Gmm·Ps); docs/model.md")
    progress_weight: float = _opt(PROGRESS_WEIGHT, "-", "terminal reading: share w of the progress "
                                  "P(N) carried by the visco-plastic gap closure (the rest by Eqs. 7-9)")

    def __post_init__(self) -> None:
        for name, valid in CHOICES.items():
            value = getattr(self, name)
            if value not in valid:
                raise ValueError(
                    f"option {name}={value!r} is not valid; choose one of {', '.join(valid)}")
        for name, (lo, hi, unit) in OPTION_RANGES.items():
            value = getattr(self, name)
            if name == "tau_rp" and value is None:
                continue
            open_lo = lo == 0 and name not in _ZERO_ALLOWED
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and (lo < value if open_lo else lo <= value) and value <= hi):
                shown = f"> {lo:g} and <= {hi:g}" if open_lo else f"from {lo:g} to {hi:g}"
                raise ValueError(f"option {name}={value!r} must be a finite number {shown}"
                                 f"{'' if unit == '-' else ' ' + unit} (docs/model.md, \"Option ranges\")")
        if len(self.tau_rp_poly) == 0 or not all(math.isfinite(c) for c in self.tau_rp_poly):
            raise ValueError(f"option tau_rp_poly={self.tau_rp_poly!r} needs finite coefficients")
        if len(self.tau_rp_r50_range_mm) != 2:
            raise ValueError(f"option tau_rp_r50_range_mm={self.tau_rp_r50_range_mm!r} needs two "
                             "numbers LO,HI [mm]")
        lo, hi = self.tau_rp_r50_range_mm
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"option tau_rp_r50_range_mm={self.tau_rp_r50_range_mm!r}: "
                             "needs finite numbers with LO <= HI")

    @property
    def sigma_pa(self) -> float:
        """Vertical pressure [Pa]."""
        return self.sigma_kpa * 1e3

    @property
    def speed_rev_s(self) -> float:
        """Gyration speed n [rev/s]; time t = N/n."""
        return self.speed_rpm / 60.0

    @property
    def shear_rate_1_s(self) -> float:
        """Average shear rate gammadot = 2·pi·n·theta [1/s] (paper §1, about 0.0685)."""
        return 2.0 * math.pi * self.speed_rev_s * math.radians(self.angle_deg)

    def with_overrides(self, **changes) -> ModelOptions:
        """A copy with some options changed; unknown names raise ValueError listing valid ones."""
        unknown = sorted(set(changes) - set(option_names()))
        if unknown:
            raise ValueError(f"unknown model option {unknown[0]!r}; valid options: "
                             + ", ".join(option_names()))
        return dataclasses.replace(self, **changes)

    def readings(self) -> dict:
        """The options as a JSON-ready dict (tuples as lists)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


def option_names() -> list[str]:
    """Names of every model option, in declaration order."""
    return [f.name for f in fields(ModelOptions)]


def _parse_value(name: str, text: str):
    kind = {f.name: f for f in fields(ModelOptions)}[name]
    default = kind.default
    text = text.strip()
    if name in CHOICES:
        return text
    if name == "tau_rp":
        return None if text.lower() in ("none", "") else float(text)
    if isinstance(default, bool):
        if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise ValueError(text)
        return text.lower() in ("true", "1", "yes")
    if isinstance(default, tuple):
        parts = [p for p in text.replace(";", ",").split(",") if p.strip()]
        return tuple(float(p) for p in parts)
    return float(text)


def option_assignments(values: Mapping[str, object]) -> list[str]:
    """Model options given as Python values (``{"tau_rp": 26.3, "compaction": "additive",
    "tau_rp_poly": (-13.2, 29.0, 13.0)}``) as the ``NAME=VALUE`` strings
    :func:`parse_option_assignments` reads, which checks them: the one reading of an option.
    None is ``none``, a bool ``true``/``false``, a sequence comma-separated, a number exactly
    (``repr``)."""
    def text(value) -> str:
        if value is None:
            return "none"
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, str):
            return value
        if isinstance(value, (list, tuple)):
            return ",".join(text(v) for v in value)
        return repr(float(value))

    return [f"{name}={text(value)}" for name, value in values.items()]


def option_values(assignments: Iterable[str]) -> dict[str, object]:
    """``NAME=VALUE`` strings (the CLI's ``--option``) as a mapping of option name to text,
    for the library's ``options=``: a string without ``=`` raises ValueError listing the valid
    names (the names and values are checked where the options are used)."""
    out: dict[str, object] = {}
    for item in assignments:
        if "=" not in item:
            raise ValueError(f"model option {item!r} is not NAME=VALUE; valid options: " + ", ".join(option_names()))
        name, text = item.split("=", 1)
        out[name.strip()] = text
    return out


def parse_option_assignments(assignments, base: ModelOptions | None = None) -> ModelOptions:
    """Build options from ``NAME=VALUE`` strings (the CLI's ``--option``).

    Tuples are comma-separated (``tau_rp_poly=-13.2275,29.0212,12.9778``); ``tau_rp=none``
    restores the curve. A bad name or value raises ValueError that names the option and lists
    the valid names or choices.
    """
    base = ModelOptions() if base is None else base
    names = option_names()
    changes = {}
    for item in assignments:
        if "=" not in item:
            raise ValueError(f"model option {item!r} is not NAME=VALUE; valid options: "
                             + ", ".join(names))
        name, text = item.split("=", 1)
        name = name.strip()
        if name not in names:
            raise ValueError(f"unknown model option {name!r}; valid options: "
                             + ", ".join(names))
        try:
            changes[name] = _parse_value(name, text)
        except ValueError:
            raise ValueError(f"model option {name}: cannot read {text!r} as a number") from None
    return base.with_overrides(**changes)
