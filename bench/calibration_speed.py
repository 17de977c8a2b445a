"""Calibration speed: recalibrating 1,000 synthetic specimens x 200 gyrations.

Fast path (labtool.calibration): g_vp and the Eq. 7 time scales once per specimen, then one
sparse least-squares problem (per-specimen tau_rp + pooled Eq. 7 A by default; also timed
with A, B, tau pooled and with nothing pooled). Naive baseline:
a per-specimen tau_rp fit whose objective re-solves the model (``model_terms``: Eq. 4 and
Eqs. 7-8) at every call. The naive fit runs on a subset and is scaled to 1,000 specimens
(said in the table). Run: .venv/bin/python bench/calibration_speed.py
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import least_squares

from labtool.calibration.calibrate import Settings, fit_calibration
from labtool.calibration.crossval import cross_validate
from labtool.calibration.data import specimen_data
from labtool.model import ModelOptions, combine, mix_inputs, model_terms
from labtool.records import Gradation, Mix, SpecimenCurve

N_SPECIMENS, N_GYRATIONS, N_MIXES, NAIVE_SUBSET = 1000, 200, 100, 25
SIEVES = (12.5, 9.5, 6.3, 4.75, 2.36, 1.18, 0.60, 0.30, 0.15, 0.075)
PASSING = np.array([100, 94.7, 72.2, 61.3, 38.2, 24.9, 16.4, 9.9, 5.7, 4.3])


def make_data(options):
    rng = np.random.default_rng(2024)
    curves = []
    n = np.arange(0, N_GYRATIONS + 1)
    for m in range(N_MIXES):
        shift = float(np.clip(rng.normal(0, 1.0), -2, 2))
        passing = np.minimum(PASSING * np.where(PASSING < 100, 1 + 0.02 * shift, 1.0), 99.0 + (PASSING == 100))
        mix = Mix(id=f"M{m:03d}", gradation=Gradation(SIEVES, tuple(float(p) for p in passing)),
                  pb_pct=5.0 + rng.normal(0, 0.2), gb=1.03, gsb=2.65, gmm=2.49, ndes=N_GYRATIONS,
                  r50_override_mm=1.40 + 0.3 * m / N_MIXES, binder_viscosity_pa_s=0.25,
                  binder_viscosity_defaulted=False)
        inputs = mix_inputs(mix, options)
        terms = model_terms(inputs, n, options)
        for k in range(N_SPECIMENS // N_MIXES):
            tau = float(np.polyval((-20.0, 57.0), inputs.r50_mm)) * float(np.exp(rng.normal(0, 0.05)))
            pct = 100 * combine(terms, 0.80 + rng.normal(0, 0.005), tau) + rng.normal(0, 0.1, n.size)
            curves.append((mix, inputs, SpecimenCurve(id=f"{mix.id}-{k}", mix_id=mix.id, gyration=n, pct_gmm=pct)))
    return curves


def naive_fit(mix, curve, options):
    """tau_rp by least squares, re-solving the model at every objective call."""
    keep = curve.gyration >= 1
    n, y, phi0 = curve.gyration[keep], curve.pct_gmm[keep] / 100, curve.pct_gmm[0] / 100
    calls = [0]

    def residual(p):
        calls[0] += 1
        terms = model_terms(mix, n, options)  # re-derives inputs and re-solves Eq. 4, 7-8
        return 100 * (combine(terms, phi0, np.exp(p[0])) - y)

    res = least_squares(residual, [np.log(25.0)], bounds=([np.log(0.5)], [np.log(2000.0)]))
    return float(np.exp(res.x[0])), calls[0]


def main() -> None:
    options = ModelOptions()
    curves = make_data(options)
    rows = []

    t0 = time.perf_counter()
    specimens = [specimen_data(c, mix, inp, options, "0" * 64, "0" * 64) for mix, inp, c in curves]
    t_prep = time.perf_counter() - t0

    t0 = time.perf_counter()
    cal = fit_calibration(specimens, options, Settings())  # default: pool eta_scale and A
    t_pooled = time.perf_counter() - t0
    t0 = time.perf_counter()
    skill = cross_validate(specimens, options, Settings())
    t_skill = time.perf_counter() - t0
    t0 = time.perf_counter()
    cal_all = fit_calibration(specimens, options, Settings(pooled=("rp_a", "rp_b", "rp_tau")))
    t_all = time.perf_counter() - t0
    t0 = time.perf_counter()
    cal_tau = fit_calibration(specimens, options, Settings(pooled=()))
    t_tau = time.perf_counter() - t0

    t0 = time.perf_counter()
    naive_calls = 0
    naive_tau = []
    for mix, _, c in curves[:: N_SPECIMENS // NAIVE_SUBSET][:NAIVE_SUBSET]:
        tau, calls = naive_fit(mix, c, options)
        naive_tau.append(tau)
        naive_calls += calls
    t_naive = (time.perf_counter() - t0) * N_SPECIMENS / NAIVE_SUBSET
    fast_tau = [cal_tau.specimens[i].parameters["tau_rp"].value
                for i in range(0, N_SPECIMENS, N_SPECIMENS // NAIVE_SUBSET)][:NAIVE_SUBSET]
    agree = float(np.max(np.abs(np.array(fast_tau) - np.array(naive_tau)) / np.array(naive_tau)))

    total_fast = t_prep + t_pooled
    rows.append(("model terms once per specimen (Eq. 4, Eq. 7 time scales)", t_prep, ""))
    rows.append(("joint fit (default): two passes (ln tau_rp prior), tau_rp per specimen + pooled eta_scale, A",
                 t_pooled, f"{cal.summary['objective_evaluations']} objective calls in the second pass"))
    rows.append(("  total, default fit", total_fast, ""))
    rows.append((f"held-out skill stored with every version ({skill['overall']['n_folds']} folds of mixes)",
                 t_skill, f"{t_skill / t_pooled:.1f}x the fit"))
    rows.append(("  total, `labtool calibrate` (terms, fit, held-out skill)", total_fast + t_skill, ""))
    rows.append(("joint fit: tau_rp per specimen + pooled A, B, tau (--pool rp_a,rp_b,rp_tau)", t_all,
                 f"{cal_all.summary['objective_evaluations']} objective calls"))
    rows.append(("tau_rp per specimen only (pool none), after the terms", t_tau,
                 f"{cal_tau.summary['objective_evaluations']} objective calls"))
    rows.append((f"naive: re-solve the model every call, {NAIVE_SUBSET} specimens scaled x{N_SPECIMENS // NAIVE_SUBSET}",
                 t_naive, f"{naive_calls} calls on the subset"))
    print(f"Calibration speed: {N_SPECIMENS} synthetic specimens x {N_GYRATIONS} gyrations "
          f"({N_MIXES} mixes), target <= 10 s")
    print("| step | time s | note |\n|---|---:|---|")
    for name, t, note in rows:
        print(f"| {name} | {t:.2f} | {note} |")
    print(f"\nratio naive / fast (tau_rp only, same task, terms included): "
          f"{t_naive / (t_prep + t_tau):.1f}x; naive / default calibration: {t_naive / total_fast:.1f}x")
    print(f"fast and naive tau_rp agree within {100 * agree:.2g} % on the subset")
    print(f"pooled: {cal.parameters['eta_scale'].line()}; {cal.parameters['rp_a'].line()}; overall RMSE {cal.summary['rmse_pct_gmm']:.3f} %Gmm; "
          f"converged {cal.summary['converged']}")
    print("target (fit) met" if total_fast <= 10 else "TARGET (fit) MISSED")


if __name__ == "__main__":
    main()
