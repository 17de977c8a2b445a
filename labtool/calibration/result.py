"""Calibration result objects: named parameters with uncertainty, per-specimen fits, and a
:class:`Calibration` that can be stored, printed and compared (values, standard errors, correlations and a printable report).

A calibration turns into model options (:meth:`Calibration.model_options`): the pooled
Eq. 7 A, B, tau and the tau_rp(r50) polynomial with its r50 range. The phi0 relation
(:meth:`Calibration.phi0_for`) gives the starting volume fraction of a mix with no
specimen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from labtool.model import ModelOptions

Z95 = 1.959963984540054
"""Two-sided 95 % normal quantile, for intervals from standard errors."""


def _clean(value):
    """JSON-ready: floats that are not finite become None, numpy scalars plain numbers."""
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_clean(v) for v in value]
    return value


@dataclass(frozen=True)
class Parameter:
    """One fitted (or fixed) parameter: value, standard error, 95 % interval and status.

    ``status`` is ``fitted``, ``fixed`` (not fitted, value given) or ``at_bound`` (the
    optimum sits on a bound: the standard error is not meaningful and is None).
    """

    name: str
    value: float
    stderr: float | None = None
    ci_low: float | None = None
    ci_high: float | None = None
    unit: str = "-"
    status: str = "fitted"

    @property
    def relative_width(self) -> float | None:
        """Half-width of the 95 % interval over |value| (inf when value is 0)."""
        if self.ci_low is None or self.ci_high is None:
            return None
        if self.value == 0:
            return math.inf
        return 0.5 * (self.ci_high - self.ci_low) / abs(self.value)

    def to_json_dict(self) -> dict:
        return _clean({"value": self.value, "stderr": self.stderr, "ci_low": self.ci_low,
                       "ci_high": self.ci_high, "unit": self.unit, "status": self.status})

    @classmethod
    def from_json_dict(cls, name: str, d: dict) -> Parameter:
        return cls(name=name, value=d["value"], stderr=d.get("stderr"), ci_low=d.get("ci_low"),
                   ci_high=d.get("ci_high"), unit=d.get("unit", "-"), status=d.get("status", "fitted"))

    def line(self) -> str:
        """``name = value ± stderr [lo, hi] unit (status)`` for text reports."""
        se = "" if self.stderr is None else f" ± {self.stderr:.3g}"
        ci = "" if self.ci_low is None else f" [{self.ci_low:.4g}, {self.ci_high:.4g}]"
        unit = "" if self.unit == "-" else f" {self.unit}"
        status = "" if self.status == "fitted" else f" ({self.status})"
        return f"{self.name} = {self.value:.5g}{se}{ci}{unit}{status}"


@dataclass(frozen=True)
class SpecimenFit:
    """One specimen's own fit, with the pooled Eq. 7 parameters held at their values."""

    specimen_id: str
    mix_id: str
    import_sha256: str
    content_sha256: str
    r50_mm: float
    n_points: int
    n_first: int
    n_last: int
    parameters: dict  # name -> Parameter (tau_rp always, phi0, eta_scale)
    phi0_source: str
    rmse_pct_gmm: float
    r2: float | None
    bounds_hit: tuple[str, ...] = ()
    used_in_curves: bool = True
    notes: tuple[str, ...] = ()

    def to_json_dict(self) -> dict:
        return _clean({
            "specimen": self.specimen_id, "mix": self.mix_id, "import_sha256": self.import_sha256,
            "content_sha256": self.content_sha256, "r50_mm": self.r50_mm,
            "n_points": self.n_points, "n_first": self.n_first, "n_last": self.n_last,
            "parameters": {k: p.to_json_dict() for k, p in self.parameters.items()},
            "phi0_source": self.phi0_source, "rmse_pct_gmm": self.rmse_pct_gmm, "r2": self.r2,
            "bounds_hit": list(self.bounds_hit), "used_in_curves": self.used_in_curves,
            "notes": list(self.notes)})


@dataclass(frozen=True)
class Relation:
    """A polynomial y(x) fitted across specimens, highest power first, with its covariance.

    Used for tau_rp(r50) and for phi0(r50 or FAM fraction). ``kind`` is what was fitted
    (``parabola``, ``line``, ``constant``); ``requested`` what was asked for; ``note`` says
    why they differ.
    """

    quantity: str
    basis: str
    kind: str
    requested: str
    coefficients: tuple[float, ...]
    covariance: tuple[tuple[float, ...], ...]
    x_range: tuple[float, float]
    n_specimens: int
    n_distinct_x: int
    residual_sd: float | None = None
    note: str | None = None
    between_sd: float | None = None
    """Random-effects relations (ln tau_rp): sd of a mix's own effect around the curve."""
    within_sd: float | None = None
    """Random-effects relations: sd between specimens of one mix."""
    n_groups: int | None = None
    """Random-effects relations: number of mixes the curve was fitted on."""

    def value(self, x: float) -> tuple[float, float]:
        """(y, standard error of the fitted mean at x)."""
        degree = len(self.coefficients) - 1
        v = np.array([x ** (degree - k) for k in range(degree + 1)], dtype=float)
        y = float(v @ np.asarray(self.coefficients, dtype=float))
        cov = np.asarray(self.covariance, dtype=float)
        var = float(v @ cov @ v) if cov.size else 0.0
        return y, math.sqrt(max(var, 0.0))

    def inside(self, x: float, slack: float = 1e-9) -> bool:
        return self.x_range[0] - slack <= x <= self.x_range[1] + slack

    def to_json_dict(self) -> dict:
        return _clean({
            "quantity": self.quantity, "basis": self.basis, "kind": self.kind,
            "requested": self.requested, "coefficients": list(self.coefficients),
            "covariance": [list(r) for r in self.covariance], "x_range": list(self.x_range),
            "n_specimens": self.n_specimens, "n_distinct_x": self.n_distinct_x,
            "residual_sd": self.residual_sd, "note": self.note, "between_sd": self.between_sd,
            "within_sd": self.within_sd, "n_groups": self.n_groups})

    @classmethod
    def from_json_dict(cls, d: dict) -> Relation:
        return cls(quantity=d["quantity"], basis=d["basis"], kind=d["kind"],
                   requested=d["requested"], coefficients=tuple(d["coefficients"]),
                   covariance=tuple(tuple(float("nan") if v is None else v for v in r)
                                    for r in d["covariance"]),
                   x_range=tuple(d["x_range"]), n_specimens=d["n_specimens"],
                   n_distinct_x=d["n_distinct_x"], residual_sd=d.get("residual_sd"),
                   note=d.get("note"), between_sd=d.get("between_sd"),
                   within_sd=d.get("within_sd"), n_groups=d.get("n_groups"))


@dataclass(frozen=True)
class Diagnostic:
    """Something the user must know about a calibration: never dropped silently.

    ``kind``: ``at_bound``, ``unidentifiable``, ``correlated``, ``outlier``,
    ``outside_range``, ``plateau``, ``cannot_represent``, ``poor_fit``, ``fallback``, ``excluded``,
    ``nonphysical``.
    """

    kind: str
    subject: str
    message: str

    def to_json_dict(self) -> dict:
        return {"kind": self.kind, "subject": self.subject, "message": self.message}


@dataclass(frozen=True)
class Calibration:
    """One calibration: pooled parameters, relations across specimens, per-specimen fits.

    ``version`` is None for a result that was not stored (``--dry-run``, cross-validation).
    """

    version: int | None
    created_at: str
    inputs_sha256: str
    settings: dict
    options: dict
    parameters: dict  # name -> Parameter (rp_a, rp_b, rp_tau)
    correlations: dict  # {"names": [...], "matrix": [[...]]}
    tau_rp_curve: Relation
    phi0_relation: Relation
    specimens: tuple[SpecimenFit, ...]
    diagnostics: tuple[Diagnostic, ...]
    libraries: dict
    summary: dict = field(default_factory=dict)
    tool_version: str = ""
    command: str = ""
    active: bool = False

    @property
    def label(self) -> str:
        return "uncommitted" if self.version is None else f"v{self.version}"

    def model_options(self, base: ModelOptions | None = None) -> ModelOptions:
        """The stored model readings with the calibrated Eq. 7 parameters and tau_rp(r50)."""
        if base is None:
            # Readings added later take the value that was in force before they existed.
            known = {"rheology": "phi_fam", "rp_time": "paper", "voids_bound": "none",
                     "compaction": "additive", **self.options}
            for k, v in list(known.items()):
                if isinstance(v, list):
                    known[k] = tuple(v)
            base = ModelOptions(**known)
        lo, hi = self.tau_rp_curve.x_range
        terminal = {k: self.parameters[k].value for k in ("terminal_c", "progress_weight")
                    if k in self.parameters}
        return base.with_overrides(**terminal,
            rp_a=self.parameters["rp_a"].value, rp_b=self.parameters["rp_b"].value,
            rp_tau=self.parameters["rp_tau"].value,
            eta_scale=self.parameters["eta_scale"].value if "eta_scale" in self.parameters else base.eta_scale,
            tau_rp_poly=tuple(float(c) for c in self.tau_rp_curve.coefficients),
            tau_rp_log=self.tau_rp_log,
            tau_rp_r50_range_mm=(float(lo), float(hi)))

    @property
    def tau_rp_log(self) -> bool:
        """True when the curve gives ln(tau_rp) (every calibration since the log fit)."""
        return self.tau_rp_curve.quantity == "ln_tau_rp"

    def tau_rp_for(self, r50_mm: float) -> tuple[float, float]:
        """tau_rp from the calibrated curve at r50, with the standard error of the curve
        (delta method for the log curve)."""
        y, se = self.tau_rp_curve.value(r50_mm)
        if self.tau_rp_log:
            return math.exp(y), math.exp(y) * se
        return y, se

    def phi0_for(self, inputs) -> tuple[float, float, str]:
        """(phi0, standard error, source) for a mix's :class:`labtool.model.MixInputs`."""
        x = basis_value(inputs, self.phi0_relation.basis)
        y, se = self.phi0_relation.value(x)
        source = (f"calibrated phi0 relation {self.label} (vs {self.phi0_relation.basis}, "
                  f"{self.phi0_relation.kind})")
        return y, se, source

    def phi0_interval(self, inputs) -> tuple[float, float] | None:
        """95 % prediction interval of phi0 for a new mix [-]: the relation's own error plus
        the mix-to-mix scatter around it, Student's t with (mixes - 1) degrees of freedom
        (proportional relation: in ln phi0). None with fewer than two mixes."""
        rel = self.phi0_relation
        y, se = self.phi0_for(inputs)[:2]
        if rel.kind == "proportional":
            k = rel.n_groups or 0
            if k < 2 or rel.between_sd is None:
                return None
            half = t_quantile_975(k - 1) * rel.between_sd * math.sqrt(1 + 1 / k)
            return y * math.exp(-half), y * math.exp(half)
        dof = rel.n_specimens - len(rel.coefficients)
        if dof < 1 or rel.residual_sd is None or not math.isfinite(se):
            return None
        half = t_quantile_975(dof) * math.sqrt(se ** 2 + rel.residual_sd ** 2)
        return y - half, y + half

    def to_json_dict(self) -> dict:
        return _clean({
            "version": self.version, "active": self.active, "created_at": self.created_at,
            "inputs_sha256": self.inputs_sha256, "tool_version": self.tool_version,
            "command": self.command, "libraries": self.libraries, "settings": self.settings,
            "options": self.options,
            "parameters": {k: p.to_json_dict() for k, p in self.parameters.items()},
            "correlations": self.correlations, "tau_rp_curve": self.tau_rp_curve.to_json_dict(),
            "phi0_relation": self.phi0_relation.to_json_dict(), "summary": self.summary,
            "specimens": [s.to_json_dict() for s in self.specimens],
            "diagnostics": [d.to_json_dict() for d in self.diagnostics]})

    def same_parameters(self, other: Calibration) -> bool:
        """True when the fitted numbers are identical (for reruns on unchanged data)."""
        def numbers(c: Calibration) -> dict:
            d = c.to_json_dict()
            return {k: d[k] for k in ("parameters", "tau_rp_curve", "phi0_relation", "correlations")} | {
                "specimens": [s["parameters"] for s in d["specimens"]]}
        return numbers(self) == numbers(other)

    def report(self) -> str:
        """A printable report: parameters, relations, specimens, diagnostics."""
        lines = [f"calibration {self.label}" + (" (active)" if self.active else "")
                 + (f", {self.created_at}" if self.created_at else "")]
        s = self.summary
        if s:
            lines.append(f"  {s.get('n_specimens')} specimens of {s.get('n_mixes')} mixes, "
                         f"fit over {s.get('fit_range')}; overall RMSE "
                         f"{s.get('rmse_pct_gmm', float('nan')):.3f} %Gmm")
        terminal = "terminal_c" in self.parameters
        lines.append("pooled parameters (terminal reading of Eq. 10: phi0_c, terminal_c, progress_weight, "
                     "tau_rp; eta_scale: Eq. 6a; rp_a, rp_b, rp_tau: Eq. 7):" if terminal else
                     "pooled parameters (eta_scale: Eq. 6a; rp_a, rp_b, rp_tau: Eq. 7):")
        lines += ["  " + p.line() for p in self.parameters.values()]
        held = [name for name, p in self.parameters.items() if p.status == "fixed"]
        if held and terminal:
            lines.append(f"  held, not fitted: {', '.join(held)} — in the terminal reading Eq. 7 sets only "
                         "the rearrangement's share of the progress, and A cancels from it (docs/model.md)")
        elif held:
            lines.append(f"  held, not fitted: {', '.join(held)} — the data cannot separate them: Eq. 7's "
                         "B and tau trade against A (|corr| > 0.99 when pooled together), and A against "
                         "each specimen's tau_rp through A·xi(N); each tau_rp is tied to ln tau_rp(r50) "
                         "by a prior of the replicate scatter (docs/calibration.md)")
        names = self.correlations.get("names", [])
        matrix = self.correlations.get("matrix", [])
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                r = matrix[i][j]
                if r is not None:
                    lines.append(f"  corr({names[i]}, {names[j]}) = {r:+.3f}")
        for rel in (self.tau_rp_curve, self.phi0_relation):
            coef = ", ".join(f"{c:.6g}" for c in rel.coefficients)
            lines.append(f"{rel.quantity}({rel.basis}): {rel.kind} [{coef}] (highest power first), "
                         f"fitted on {rel.n_specimens} specimens, {rel.basis} "
                         f"{rel.x_range[0]:.3f}-{rel.x_range[1]:.3f}"
                         + (f"; {rel.note}" if rel.note else ""))
        lines.append(f"{'specimen':<14} {'mix':<10} {'r50 mm':>6} {'tau_rp':>18} {'phi0':>7} "
                     f"{'RMSE':>6} {'R2':>6}  notes")
        for f in self.specimens:
            tau = f.parameters["tau_rp"]
            tau_txt = f"{tau.value:.3g}" + (f" ± {tau.stderr:.2g}" if tau.stderr is not None else "")
            notes = ", ".join(list(f.bounds_hit and [f"at bound: {', '.join(f.bounds_hit)}"] or [])
                              + ([] if f.used_in_curves else ["not in curves"]))
            r2 = "-" if f.r2 is None else f"{f.r2:.3f}"
            lines.append(f"{f.specimen_id:<14} {f.mix_id:<10} {f.r50_mm:>6.3f} {tau_txt:>18} "
                         f"{f.parameters['phi0'].value:>7.4f} {f.rmse_pct_gmm:>6.3f} {r2:>6}  {notes}")
        skill = s.get("skill") if s else None
        if skill:
            lines.append("held-out skill:")
            lines += ["  " + line for line in skill_lines(skill)]
        if self.diagnostics:
            lines.append("diagnostics:")
            lines += [f"  {d.kind}: {d.message}" for d in self.diagnostics]
        else:
            lines.append("diagnostics: none")
        return "\n".join(lines)


def _f(x, digits=2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def skill_lines(skill: dict) -> list[str]:
    """The held-out skill table as text lines (RMSE in %Gmm over N = 1..Ndes)."""
    lines = [f"{'held-out mix':<12} {'specimens':>9} {'r50 mm':>6} {'model':>6} {'log-lin':>7} "
             f"{'mean':>6} {'shape*':>6} {'phi0 pred/meas':>15}  notes"]
    for r in skill.get("mixes", []):
        notes = "; ".join([f"ln tau_rp(r50) {r['tau_rp_curve']}"]
                          + ([] if r["inside_calibrated_r50_range"] else ["r50 outside the training range"])
                          + (["non-physical relation"] if any("leaves" in n for n in r["notes"]) else []))
        p0 = f"{_f(r.get('phi0_predicted'), 3)}/{_f(r.get('phi0_measured'), 3)}"
        lines.append(f"{r['mix']:<12} {r['n_specimens']:>9} {r['r50_mm']:>6.3f} {_f(r['rmse_hybrid']):>6} "
                     f"{_f(r['rmse_loglinear']):>7} {_f(r['rmse_mean_curve']):>6} "
                     f"{_f(r['rmse_mean_shape']):>6} {p0:>15}  {notes}")
    o = skill.get("overall", {})
    if o.get("rmse_hybrid") is not None:
        lines.append(f"{'overall':<12} {o['n_specimens']:>9} {'':>6} {_f(o['rmse_hybrid']):>6} "
                     f"{_f(o['rmse_loglinear']):>7} {_f(o['rmse_mean_curve']):>6} {_f(o['rmse_mean_shape']):>6}")
        lines.append("RMSE %Gmm of predictions for mixes held out of the calibration; model = this "
                     "calibration's prediction from the mix design; log-lin = C1 + k·log10 N regressed "
                     "on r50; mean = the other mixes' mean curve; shape* = that mean curve started at "
                     "the model's phi0 (shows what the model's shape adds); --json gives each fold's notes")
    band = skill.get("band") or {}
    if band.get("half_width_pct_gmm"):
        n, half, dof = band["gyration"], band["half_width_pct_gmm"], band["dof"]
        picks = sorted({0, len(n) // 2, len(n) - 1})
        lines.append("95 % band for a new specimen of an unseen mix: ± "
                     + " / ".join(f"{half[k]:.2f}" for k in picks) + " %Gmm at N = "
                     + " / ".join(str(n[k]) for k in picks)
                     + f" (Student's t with {min(dof):.1f}-{max(dof):.1f} degrees of freedom, "
                     f"from {band['n_mixes']} mixes)")
    lines += skill.get("notes", [])
    return lines


def t_quantile_975(dof: int) -> float:
    """The 97.5 % quantile of Student's t with a whole number of degrees of freedom [-].

    Closed form of the two-sided probability P(|T| < t) for integer dof (Abramowitz and
    Stegun 26.7.3 and 26.7.4, in theta = atan(t / sqrt(dof))), inverted by bisection to
    floating-point resolution: the same numbers as scipy's ``t.ppf`` to about 1e-14, without
    importing scipy on every sheet."""
    if dof < 1 or int(dof) != dof:
        raise ValueError(f"dof {dof!r}: expected a whole number >= 1")
    nu = int(dof)

    def two_sided(theta: float) -> float:
        c2, s = math.cos(theta) ** 2, math.sin(theta)
        if nu % 2:  # odd: (2/pi)(theta + sin cos (1 + 2/3 cos^2 + 2·4/(3·5) cos^4 + ...))
            term, total = 1.0, 1.0 if nu > 1 else 0.0
            for k in range(1, (nu - 1) // 2):
                term *= c2 * (2 * k) / (2 * k + 1)
                total += term
            return 2.0 / math.pi * (theta + s * math.cos(theta) * total)
        term, total = 1.0, 1.0  # even: sin (1 + 1/2 cos^2 + 1·3/(2·4) cos^4 + ...)
        for k in range(1, nu // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        return s * total

    lo, hi = 0.0, math.pi / 2
    while True:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        lo, hi = (mid, hi) if two_sided(mid) < 0.95 else (lo, mid)
    return math.sqrt(nu) * math.tan(0.5 * (lo + hi))


DOMAIN_SLACK = {"r50_mm": 0.05, "nmas_mm": 0.0, "packing_index": 0.005, "pb_pct": 0.25}
"""How far past the training mixes' range a mix may lie and still count as inside the
calibration's domain [the quantity's unit]: about the rounding of each quantity (r50 to
0.05 mm, the packing index to 0.005, Pb to 0.25 %; NMAS is a sieve size, so none)."""

PHI0_BASES = {
    "packing_index": "compressible-packing estimate Phi_CPM·Gsb/(Gmm·Ps) of phi_mix [-]; "
                     "phi0 = c·index, one coefficient",
    "r50_mm": "median radius r50 of the gradation [mm]",
    "fam_fraction": "FAM share of the aggregate mass (finer than 2.36 mm) [-]",
}


def basis_value(inputs, basis: str) -> float:
    """The x of a relation for a mix: r50 [mm] or the FAM (fine) fraction [-]."""
    if basis == "packing_index":
        return float(inputs.packing_index)
    if basis == "r50_mm":
        return float(inputs.r50_mm)
    if basis == "fam_fraction":
        return float(1.0 - inputs.coarse_fraction)
    raise ValueError(f"unknown relation basis {basis!r}; choose one of {', '.join(PHI0_BASES)}")
