"""Redistribution of the rearrangement effect: Eq. 9 and the balancing point tau_rp(r50)
(paper §2.3 and Fig. 10, whose equation is missing; docs/model.md).
"""

from __future__ import annotations

import numpy as np

from .gradation import ModelInputError


def xi(gyration, tau_rp):
    """Eq. 9: xi(N) = 0.5 + 1/(1 + tau_rp/N), evaluated as 0.5 + N/(N + tau_rp) [-].

    xi(0) = 0.5 exactly and xi -> 1.5 as N grows. Broadcasts, so a calibration can pass an
    array of trial tau_rp (e.g. shape (k, 1) against N of shape (n,)).

    Parameters
    ----------
    gyration : array_like
        Gyration number N >= 0 [-].
    tau_rp : array_like
        Balancing point > 0 [gyrations].
    """
    n = np.asarray(gyration, dtype=float)
    return 0.5 + n / (n + np.asarray(tau_rp, dtype=float))


def tau_rp_curve(r50_mm, coefficients):
    """tau_rp(r50) as a polynomial in r50 [mm], coefficients highest power first [gyrations].

    The default coefficients (:data:`labtool.model.params.TABLE1_PARABOLA`) give the only
    parabola through Table 1: -13.2275·r50² + 29.0212·r50 + 12.9778.
    """
    return np.polyval(np.asarray(coefficients, dtype=float), np.asarray(r50_mm, dtype=float))


def balancing_point(r50_mm: float, options, where: str = "mix") -> tuple[float, str, list[str]]:
    """tau_rp for a run: the option ``tau_rp`` when set, else the tau_rp(r50) curve.

    Returns ``(tau_rp, source, warnings)``. Warns when r50 lies outside the range the curve
    was fitted on (``options.tau_rp_r50_range_mm``).

    Raises
    ------
    ModelInputError
        When the curve gives tau_rp <= 0 at this r50 (Eq. 9 would be singular).
    """
    if options.tau_rp is not None:
        return float(options.tau_rp), "option tau_rp", []
    value = float(tau_rp_curve(r50_mm, options.tau_rp_poly))
    if options.tau_rp_log:
        value = float(np.exp(value))
    warnings = []
    lo, hi = options.tau_rp_r50_range_mm
    if not lo - 1e-9 <= r50_mm <= hi + 1e-9:
        warnings.append(
            f"{where}: r50 = {r50_mm:.3f} mm lies outside the r50 range {lo:g}-{hi:g} mm the "
            f"tau_rp(r50) curve was fitted on; tau_rp = {value:.3g} is an extrapolation")
    if not (np.isfinite(value) and value > 0):
        crossing = _zero_crossing(options.tau_rp_poly, r50_mm) if not options.tau_rp_log else None
        at = "" if crossing is None else f"; it reaches 0 at r50 = {crossing:.3f} mm"
        raise ModelInputError(
            f"{where}: r50 = {r50_mm:.3f} mm gives tau_rp = {value:.3g} <= 0 from the tau_rp(r50) "
            f"curve (fitted on {lo:g}-{hi:g} mm{at}); give option tau_rp=VALUE or an r50 override")
    return value, "ln tau_rp(r50) curve" if options.tau_rp_log else "tau_rp(r50) curve", warnings


def _zero_crossing(coefficients, r50_mm: float) -> float | None:
    """The real root of the tau_rp(r50) polynomial nearest to ``r50_mm`` [mm] (the r50 past
    which the curve gives tau_rp <= 0), or None."""
    roots = [r.real for r in np.roots(np.asarray(coefficients, dtype=float)) if abs(r.imag) < 1e-12]
    return min(roots, key=lambda r: abs(r - r50_mm)) if roots else None
