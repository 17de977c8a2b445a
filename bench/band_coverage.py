"""Does the prediction band cover what it says, when its own assumptions hold?

Synthetic mixes are drawn from a known population: the model's curve (the additive reading
of Eq. 10 with its air-voids bound, whose per-specimen tau_rp the population varies) with a mix effect on phi0 (ln(phi0/packing index) with
sd 0.008, the spread of the FHWA mixes' N = 0 means around their packing index), a
specimen effect on phi0 (sd 0.007, the FHWA replicates' N = 0 scatter), ln tau_rp on a line
in r50 with a mix effect (sd 0.3) and a specimen effect (sd 0.2), and 0.05 %Gmm of noise
per point. Each study calibrates on k mixes (3 specimens each, N = 0..100), sizes the band
from their held-out errors as `labtool calibrate` does, and predicts 10 new mixes of the same
population from their design alone. Printed: the share of the new specimens' points N = 1..100
inside the band (pooled over the studies: 95 % if the band is right), its spread between
studies, the share of new mixes covered at 100 %, and the mean half-width.

    .venv/bin/python bench/band_coverage.py [--studies 40]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from labtool.calibration.calibrate import Settings, fit_calibration, with_skill  # noqa: E402
from labtool.calibration.crossval import hybrid_pct_gmm  # noqa: E402
from labtool.calibration.data import specimen_data  # noqa: E402
from labtool.calibration.predict import heldout_band  # noqa: E402
from labtool.model import ModelOptions, combine, mix_inputs, model_terms  # noqa: E402
from labtool.records import Gradation, Mix, SpecimenCurve  # noqa: E402

SIEVES_MM = (12.5, 9.5, 6.3, 4.75, 2.36, 1.18, 0.60, 0.30, 0.15, 0.075)
PASSING_PCT = (100, 94.7, 72.2, 61.3, 38.2, 24.9, 16.4, 9.9, 5.7, 4.3)
GYRATIONS = 100
REPLICATES = 3
NEW_MIXES = 10
PHI0_C = 0.975            # phi0 = c·packing index: 0.81 for this gradation (index 0.829), the FHWA median
SD_PHI0_MIX = 0.008       # ln(phi0/index) between mixes [-]
SD_PHI0_SPECIMEN = 0.007  # phi0 between replicates [-]
LN_TAU_LINE = (-2.0, 5.6)  # ln tau_rp = -2·r50 + 5.6 (tau_rp 15-25 gyrations over r50 1.45-1.75 mm)
SD_LN_TAU_MIX, SD_LN_TAU_SPECIMEN = 0.3, 0.2
NOISE_PCT_GMM = 0.05


def draw_mix(rng, name: str, options: ModelOptions):
    """One mix of the population and its replicates' (phi0, tau_rp) draws."""
    r50 = float(rng.uniform(1.45, 1.75))
    mix = Mix(id=name, gradation=Gradation(SIEVES_MM, PASSING_PCT), pb_pct=5.3, gb=1.03, gsb=2.65,
              gmm=2.49, ndes=GYRATIONS, r50_override_mm=r50, binder_viscosity_pa_s=0.25,
              binder_viscosity_defaulted=False)
    inputs = mix_inputs(mix, options)
    n = np.arange(0, GYRATIONS + 1, dtype=float)
    terms = model_terms(inputs, n, options)
    u = rng.normal(0, SD_PHI0_MIX)
    v = rng.normal(0, SD_LN_TAU_MIX)
    out = []
    for k in range(REPLICATES):
        phi0 = PHI0_C * inputs.packing_index * np.exp(u) + rng.normal(0, SD_PHI0_SPECIMEN)
        tau = float(np.exp(np.polyval(LN_TAU_LINE, r50) + v + rng.normal(0, SD_LN_TAU_SPECIMEN)))
        pct = 100 * combine(terms, phi0, tau) + rng.normal(0, NOISE_PCT_GMM, n.size)
        sid = f"{name}-{k}"
        curve = SpecimenCurve(id=sid, mix_id=name, gyration=n.astype(int), pct_gmm=pct)
        out.append(specimen_data(curve, mix, inputs, options, "0" * 64, f"{sid:0>64}"))
    return out


def study(rng, k: int, options: ModelOptions, settings: Settings) -> dict:
    train = [s for m in range(k) for s in draw_mix(rng, f"T{m}", options)]
    cal = with_skill(fit_calibration(train, options, settings), train, options, settings)
    inside, full, halves = [], [], []
    for m in range(NEW_MIXES):
        hits = []
        for s in draw_mix(rng, f"N{m}", options):
            use = s.n >= 1
            pred, _, _ = hybrid_pct_gmm(cal, s, options)
            low, high, _, _ = heldout_band(cal, s.n[use], pred[use])
            meas = 100 * s.phi[use]
            hits.append((meas >= low) & (meas <= high))
            halves.append(float(np.mean((high - low) / 2)))
        hits = np.concatenate(hits)
        inside.append(hits)
        full.append(bool(hits.all()))
    return {"inside": float(np.mean(np.concatenate(inside))), "full": float(np.mean(full)),
            "half": float(np.mean(halves))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--studies", type=int, default=40)
    args = parser.parse_args()
    options, settings = ModelOptions(compaction="additive"), Settings()
    print(f"Band coverage on synthetic mixes of a known population ({args.studies} studies per row, "
          f"{NEW_MIXES} new mixes of {REPLICATES} specimens each, N = 1..{GYRATIONS})\n")
    print("| training mixes k | points inside, pooled | per study: 10 % / 50 % / 90 % quantile "
          "| new mixes covered 100 % | mean half-width %Gmm | s per study |")
    print("|---:|---:|---|---:|---:|---:|")
    for k in (2, 3, 5, 10):
        rng = np.random.default_rng(1000 + k)
        t0 = time.perf_counter()
        rows = [study(rng, k, options, settings) for _ in range(args.studies)]
        cost = (time.perf_counter() - t0) / args.studies
        cover = np.array([r["inside"] for r in rows])
        q = np.quantile(cover, [0.1, 0.5, 0.9])
        print(f"| {k} | {100 * cover.mean():.1f} % | {100 * q[0]:.0f} / {100 * q[1]:.0f} / {100 * q[2]:.0f} % "
              f"| {100 * np.mean([r['full'] for r in rows]):.0f} % | {np.mean([r['half'] for r in rows]):.2f} "
              f"| {cost:.1f} |", flush=True)


if __name__ == "__main__":
    main()
