"""Eq. 7's parameters from a stored DEM run, for ``predict``/``calibrate --eq7-from-dem RUN``
(docs/dem.md).

The run's stable quantity is the log form dphi ≈ c·ln(1 + t*/tau) of its global phi(N)
(A, B and tau of Knight's law are not separately identifiable in the gyrations a DEM can
afford, and with the paper's A = 0.052 fixed the fit often runs to a bound). The log form is
Eq. 7 in its small-B limit, so it goes into the model as Eq. 7 with B = SMALL_B, A = c/B and
the fitted tau: A·B·l/(1 + B·l) differs from c·l by the factor 1/(1 + B·l), less than 1 %
for l = ln(1 + t*/tau) < 10 (t*/tau up to 22,000). The run is recorded as the source.
"""

from __future__ import annotations

from typing import Mapping

from labtool.errors import InvalidInput

from .store import load_run

SMALL_B = 1e-3
"""B of Eq. 7 that carries the log form c·ln(1 + t*/tau) (A = c/B) [-]."""

POOL_WITH_DEM = ("eta_scale",)
"""What a calibration pools when Eq. 7 comes from a DEM run: only eta_scale, so that the
run's A, B and tau are held (pooling rp_a would refit what the run measured)."""


def eq7_from_run(conn, run_id: str) -> tuple[dict[str, float], dict]:
    """(model options rp_a, rp_b, rp_tau, source record) of Eq. 7 taken from DEM run ``run_id``."""
    rec = load_run(conn, run_id)
    fit = (rec["fit"].get("global") or {}).get("log")
    if fit is None:
        raise InvalidInput(f"DEM run '{run_id}' has too few gyrations for an Eq. 7 fit; expected at least 2")
    if fit["status"] != "fitted" or not fit["c"] > 0:
        raise InvalidInput(f"DEM run '{run_id}': the log form of Eq. 7 does not fit the run (c {fit['c']:.3g}, "
                           f"tau {fit['tau']:.3g}, {fit['status']}); expected a run that compacts")
    a, b, tau = fit["c"] / SMALL_B, SMALL_B, fit["tau"]
    options = {"rp_a": a, "rp_b": b, "rp_tau": tau}
    s = rec["settings"]
    source = {"kind": "dem", "run": run_id, "c": fit["c"], "a": a, "b": b, "tau": tau, "fit_rmse": fit["rmse"],
              "basis": "global phi, log form c*ln(1 + t*/tau) as Eq. 7 with B -> 0 (A = c/B)",
              "grains": s["grains"], "gyrations": s["gyrations"], "pressure_kpa": s["pressure_kpa"],
              "mix": s["mix"], "seed": s["seed"], "engine": rec["engine"]}
    return options, source


def with_eq7_from_run(conn, run_id: str, options: Mapping[str, object]) -> tuple[dict[str, object], dict]:
    """(model options, source) for ``predict``/``calibrate`` with Eq. 7 from DEM run
    ``run_id``: the run's rp_a, rp_b, rp_tau under the caller's ``options``, which win on a
    name both give."""
    dem_options, source = eq7_from_run(conn, run_id)
    return {**dem_options, **options}, source


def eq7_label(source: dict | None) -> str:
    """One line for outputs and the sheet: where Eq. 7's parameters came from."""
    if not source:
        return "Eq. 7: the paper's constants unless calibrated"
    return (f"Eq. 7 from DEM run {source['run']} ({source['grains']} grains, {source['gyrations']} gyrations, "
            f"{source['pressure_kpa']:g} kPa): log form c {source['c']:.4g}, tau {source['tau']:.4g} "
            f"(A·B = c, B -> 0)")
