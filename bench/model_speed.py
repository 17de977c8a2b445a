"""Speed against accuracy of the ways to get phi_vp(N) (Eq. 4), N = 1..300, mix 3N50.

Run: .venv/bin/python bench/model_speed.py   (a few minutes at most)

Prints, for each method: the median wall time per curve, max |delta phi| against a
high-precision reference (overdamped Eq. 4a with its normal-stress term, DOP853 at
rtol 1e-13), and the speed-up against the second-order form solved by LSODA at rtol 1e-8,
measured in the same run. The naive baseline (explicit RK45 on the second-order form) is
stopped after a fixed wall-time budget and reported as not finishing. A second table gives
phi at N = 50 and 100 under each alternative reading (for docs/model.md).
"""

from __future__ import annotations

import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.integrate import RK45

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from labtool.model import ModelOptions, mix_inputs, predict_curve  # noqa: E402
from labtool.model import viscoplastic as vp  # noqa: E402
from labtool.records import Gradation, Mix  # noqa: E402

PHI0 = 0.81
N = np.arange(1, 301, dtype=float)
RTOLS = (1e-3, 1e-4, 1e-6, 1e-8, 1e-10)
BUDGET_S = 3.0          # wall time given to the naive explicit baseline
TIME_PER_METHOD_S = 0.6  # repeat a method until this much time or 25 runs (at least 3)

MIX = Mix(id="3N50", gradation=Gradation((12.5, 9.5, 6.3, 4.75, 2.36, 1.18, 0.6, 0.3, 0.15, 0.075),
                                         (100, 94.7, 72.2, 61.3, 38.2, 24.9, 16.4, 9.9, 5.7, 4.3)),
          pb_pct=5.0, gsb=2.65, gb=1.03, binder_viscosity_pa_s=0.25,
          binder_viscosity_defaulted=False)


def timed(fn):
    """Median wall time of fn() [s] and its last result."""
    times, result = [], None
    start = time.perf_counter()
    while len(times) < 25 and (len(times) < 3 or time.perf_counter() - start < TIME_PER_METHOD_S):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def naive_explicit(cell, t_s, budget_s):
    """Explicit RK45 on the second-order form until the budget runs out."""
    rhs, _ = vp.second_order_system(cell.a_m2 / cell.h0_m ** 2, cell.kappa, cell.inertia_ratio)
    tau_end = t_s[-1] / cell.time_scale_s
    solver = RK45(rhs, 0.0, [0.0, 0.0], tau_end, rtol=1e-6, atol=1e-6)
    steps, start = 0, time.perf_counter()
    with np.errstate(all="ignore"):
        while solver.status == "running" and time.perf_counter() - start < budget_s:
            solver.step()
            steps += 1
    return steps, solver.t / tau_end, time.perf_counter() - start


def main() -> None:
    cell = mix_inputs(MIX).cell
    t_s = N / ModelOptions().speed_rev_s

    def phi_of(gap):
        return PHI0 * vp.compaction_ratio(gap, cell)

    reference = phi_of(vp.gap_overdamped_ode(t_s, cell, "DOP853", 1e-13, 1e-14))

    rows = []  # (label, time_s, error)

    def run(label, fn):
        try:
            secs, gap = timed(fn)
            rows.append((label, secs, float(np.max(np.abs(phi_of(gap) - reference)))))
        except Exception as exc:  # a solver that fails is a result too
            rows.append((label, float("nan"), f"failed: {exc}"))

    run("closed form (default)", lambda: vp.gap_closed_form(t_s, cell))
    for method in ("RK45", "LSODA", "Radau", "BDF"):
        for rtol in RTOLS:
            run(f"overdamped ODE {method} rtol {rtol:.0e}",
                lambda m=method, r=rtol: vp.gap_overdamped_ode(t_s, cell, m, r))
    for method in ("LSODA", "Radau"):
        for rtol in (1e-6, 1e-8, 1e-10):
            run(f"second order {method} rtol {rtol:.0e}",
                lambda m=method, r=rtol: vp.gap_second_order(t_s, cell, m, r))
    base = next(secs for label, secs, _ in rows if label == "second order LSODA rtol 1e-08")

    api_secs, _ = timed(lambda: predict_curve(MIX, 300, phi0=PHI0, phi0_source="bench"))
    steps, reached, spent = naive_explicit(cell, t_s, BUDGET_S)

    print(f"# phi_vp(N), N = 1..300, mix 3N50 (T = {cell.time_scale_s:.1f} s, "
          f"eps0 = m·h0/(T²F0) = {cell.inertia_ratio:.2e}, kappa = {cell.kappa:.2e})")
    print(f"# Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"{platform.machine()}")
    print("# reference: overdamped Eq. 4a with normal-stress term, DOP853 rtol 1e-13 atol 1e-14")
    print()
    print("| method | median time per curve | max abs(delta phi) | speed-up vs 2nd-order LSODA 1e-8 |")
    print("|---|---:|---:|---:|")
    for label, secs, err in rows:
        err_s = err if isinstance(err, str) else f"{err:.1e}"
        ratio = f"{base / secs:.3g}x" if secs == secs else "-"
        print(f"| {label} | {secs * 1e3:.3f} ms | {err_s} | {ratio} |")
    needed = steps / reached if reached > 0 else float("inf")
    print(f"| naive explicit RK45, second order | did not finish: {steps:,} steps in {spent:.1f} s "
          f"reached {reached:.1e} of N = 300 (about {needed:.0e} steps needed) | - | - |")
    print()
    print(f"Whole predict_curve(3N50, 300) with the default closed form: {api_secs * 1e3:.3f} ms")
    print()
    readings_table()


def readings_table() -> None:
    """phi at N = 50 and 100 for 3N50 under each alternative reading (phi0 = 0.81)."""
    cases = [
        ("default (see docs/model.md)", ModelOptions(), MIX),
        ("r50 override 1.54 mm (Table 1)", ModelOptions(), _mix(r50_override_mm=1.54)),
        ("r50_definition=linear", ModelOptions(r50_definition="linear"), MIX),
        ("r50_definition=geometric_mean", ModelOptions(r50_definition="geometric_mean"), MIX),
        ("rp_length=diameter", ModelOptions(rp_length="diameter"), MIX),
        ("pan_lower=quarter_finest", ModelOptions(pan_lower="quarter_finest"), MIX),
        ("pan_lower=tenth_finest", ModelOptions(pan_lower="tenth_finest"), MIX),
        ("rp_tau=1000", ModelOptions(rp_tau=1000.0), MIX),
        ("angle_deg=1.16", ModelOptions(angle_deg=1.16), MIX),
        ("eta_scale=2", ModelOptions(eta_scale=2.0), MIX),
        ("voids_bound=none (the paper's unbounded Eq. 10)", ModelOptions(voids_bound="none"), MIX),
        ("voids_bound_width=0.02", ModelOptions(voids_bound_width=0.02), MIX),
        ("binder 2.5 Pa·s (x10)", ModelOptions(), _mix(binder_viscosity_pa_s=2.5)),
        ("vp_method=overdamped_ode", ModelOptions(vp_method="overdamped_ode"), MIX),
        ("vp_method=second_order", ModelOptions(vp_method="second_order"), MIX),
    ]
    print("| reading (3N50, phi0 = 0.81) | tau_rp | phi(50) | phi(100) | delta phi(100) vs default |")
    print("|---|---:|---:|---:|---:|")
    ref = None
    for label, options, mix in cases:
        pred = predict_curve(mix, [50, 100], options, phi0=PHI0, phi0_source="bench")
        ref = pred.phi[1] if ref is None else ref
        print(f"| {label} | {pred.inputs['tau_rp']['value']:.2f} | {pred.phi[0]:.4f} | "
              f"{pred.phi[1]:.4f} | {pred.phi[1] - ref:+.4f} |")
    try:
        mix_inputs(MIX, ModelOptions(eta_s="eta_t"))
    except ValueError as exc:
        print(f"| eta_s=eta_t (literal Eq. 6b) | refused: {exc} | | | |")


def _mix(**changes) -> Mix:
    from dataclasses import replace
    return replace(MIX, **changes)


if __name__ == "__main__":
    main()
