"""Held-out skill of the prediction on the FHWA PITC curves, for each reading tried, with
the band's coverage and the physical sensitivities: the tables in docs/calibration.md and
docs/model.md. Prints Markdown tables; writes nothing but a temporary store.

    .venv/bin/python bench/prediction_skill.py
"""

from __future__ import annotations

import shutil
import sqlite3
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import t as student_t

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from labtool.calibration.calibrate import calibrate  # noqa: E402
from labtool.calibration.calibrate import Settings, prepare  # noqa: E402
from labtool.calibration.crossval import cross_validate  # noqa: E402
from labtool.calibration.predict import predict_mix  # noqa: E402
from labtool.model import ModelOptions, predict_curve  # noqa: E402
from labtool.store.db import connect  # noqa: E402
from labtool.store.imports import import_files  # noqa: E402
from labtool.store.queries import load_curve, load_mix, specimen_rows  # noqa: E402

FHWA = ROOT / "sample_data" / "fhwa-pitc" / "Data.xlsx"
PAPER = ROOT / "sample_data" / "paper-3N" / "run.xlsx"
MIXES = ("20RAP", "40RAP-B", "40RAP-P")

CANDIDATES = [
    # (label, options, pooled, phi0 basis[, plateau specimens in the pooled fit])
    ("terminal reading of Eq. 10 (default): five pooled numbers, plateaus kept", [], (), "packing_index"),
    ("additive Eq. 10 (the paper's sum; the previous default): air-voids bound w = 0.01, pressure-imposed Eq. 6a, pool eta_scale + A, phi0 = c·packing", ["compaction=additive"], ("eta_scale", "rp_a"), "packing_index"),
    ("additive, unbounded Eq. 10 (voids_bound=none)", ["compaction=additive", "voids_bound=none"], ("eta_scale", "rp_a"), "packing_index"),
    ("air-voids bound w = 0.005", ["compaction=additive", "voids_bound_width=0.005"], ("eta_scale", "rp_a"), "packing_index"),
    ("air-voids bound w = 0.02", ["compaction=additive", "voids_bound_width=0.02"], ("eta_scale", "rp_a"), "packing_index"),
    ("additive, plateau specimens kept in the pooled fit (--include-plateau)", ["compaction=additive"], ("eta_scale", "rp_a"), "packing_index", True),
    ("additive, unbounded, plateau specimens kept in the pooled fit", ["compaction=additive", "voids_bound=none"], ("eta_scale", "rp_a"), "packing_index", True),
    ("legacy phi_s = phi_FAM Eq. 6a, same pooling", ["compaction=additive", "rheology=phi_fam"], ("eta_scale", "rp_a"), "packing_index"),
    ("legacy Eq. 6a, A pooled only, eta_scale 1 (the old default fit)", ["compaction=additive", "rheology=phi_fam"], ("rp_a",), "packing_index"),
    ("pool A only (eta_scale held at 1)", ["compaction=additive"], ("rp_a",), "packing_index"),
    ("pool eta_scale only", ["compaction=additive"], ("eta_scale",), "packing_index"),
    ("pool eta_scale + A + Eq. 7 tau", ["compaction=additive"], ("eta_scale", "rp_a", "rp_tau"), "packing_index"),
    ("Eq. 7 time in gyrations (t* = N), pool eta_scale + A + tau", ["compaction=additive", "rp_time=gyrations"], ("eta_scale", "rp_a", "rp_tau"), "packing_index"),
    ("phi0 from a line in r50 (the old default)", ["compaction=additive"], ("eta_scale", "rp_a"), "r50_mm"),
    ("phi0 from a line in the FAM fraction", ["compaction=additive"], ("eta_scale", "rp_a"), "fam_fraction"),
]


def per_mix_coverage_of_a_calibrated_band(errors, draws=200_000, seed=1):
    """How often one mix's points N = 1..50 fall 80-99 % inside a band that is exactly right.

    ``errors`` (mix, specimen, N): the held-out errors above. Their two-level structure — the
    mix mean curves (covariance over N from the 3 mixes) and each specimen's deviation from
    its mix (covariance from the 9 specimens) — is taken as the truth; new mixes of 3
    specimens are drawn from it and compared with the band 1.96·(true sd) at each N, which
    covers 95 % of all points by construction."""
    means = errors.mean(axis=1)
    dev = errors - means[:, None, :]
    c_mix = means.T @ means / means.shape[0]
    c_spec = np.einsum("msi,msj->ij", dev, dev) / (dev.shape[0] * (dev.shape[1] - 1))

    def root(c):
        w, q = np.linalg.eigh(c)
        return q * np.sqrt(np.clip(w, 0, None))

    rng = np.random.default_rng(seed)
    n = errors.shape[2]
    mix = rng.standard_normal((draws, n)) @ root(c_mix).T
    spec = rng.standard_normal((draws, errors.shape[1], n)) @ root(c_spec).T
    draw = mix[:, None, :] + spec
    sd = np.sqrt(np.diag(c_mix + c_spec))
    share = np.diag(c_mix) / sd ** 2
    print(f"\nA band that is exactly right (1.96 × the true sd at each N; errors drawn {draws:,} times "
          "from the two-level structure of the held-out errors above; mix-to-mix share of the "
          f"variance at N = 1 / 10 / 50: {share[0]:.2f} / {share[9]:.2f} / {share[49]:.2f}):\n")
    print("| band | all points inside | one mix: 100 % inside | one mix: 80-99 % | one mix: < 80 % | three mixes all 80-99 % |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, f in (("1.645 × sd (90 %)", 1.645), ("1.96 × sd (95 %)", 1.96)):
        cover = (np.abs(draw) <= f * sd).mean(axis=(1, 2))
        mid = np.mean((cover >= 0.80) & (cover <= 0.99))
        print(f"| {label} | {100 * cover.mean():.1f} % | {np.mean(cover == 1.0):.2f} | {mid:.2f} "
              f"| {np.mean(cover < 0.80):.2f} | {mid ** 3:.4f} |")


def fmt(x):
    return "—" if x is None else f"{x:.2f}"


def main():
    folder = Path(tempfile.mkdtemp(prefix="labtool-skill-"))
    try:
        db = folder / "fhwa.db"
        conn = connect(db)
        import_files(conn, [FHWA])
        print("## Held-out skill on the FHWA curves (3 mixes, 9 specimens, N = 1..50), RMSE %Gmm\n")
        print("| reading | model | log-linear | mean curve | mean shape + model phi0 | 20RAP | 40RAP-B | 40RAP-P |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|")
        for label, opts, pooled, basis, *plateau in CANDIDATES:
            options, specimens, _ = prepare(conn, MIXES, opts)
            t = cross_validate(specimens, options, Settings(pooled=pooled, phi0_basis=basis,
                                                            include_plateau=bool(plateau and plateau[0])))
            o = t["overall"]
            per = {r["mix"]: r["rmse_hybrid"] for r in t["mixes"]}
            print(f"| {label} | {fmt(o['rmse_hybrid'])} | {fmt(o['rmse_loglinear'])} | {fmt(o['rmse_mean_curve'])} "
                  f"| {fmt(o['rmse_mean_shape'])} | {fmt(per['20RAP'])} | {fmt(per['40RAP-B'])} | {fmt(per['40RAP-P'])} |")

        print("\n## Band coverage: calibrate on two FHWA mixes, predict the third (N = 1..50)\n")
        print("| held-out mix | points inside the 95 % band | half-width at N = 1 / 10 / 50 %Gmm "
              "| degrees of freedom N = 1 / 10 / 50 | held-out RMSE %Gmm | inside 1.0 / 1.5 / 1.96 × sd |")
        print("|---|---:|---|---|---:|---|")
        errors = []
        for held in MIXES:
            copy = folder / f"cov-{held}.db"
            target = sqlite3.connect(copy)
            conn.backup(target)
            target.close()
            c = connect(copy)
            run = calibrate(c, mix_ids=[m for m in MIXES if m != held], activate_anyway=True)
            p = predict_mix(c, held, 50, calibration_version=run.calibration.version)
            band = run.calibration.summary["skill"]["band"]
            meas = np.array([load_curve(c, r["id"]).pct_gmm[1:51] for r in specimen_rows(c, held)])
            err = meas - p.prediction.pct_gmm
            errors.append(err)
            inside = (meas >= p.band_low_pct_gmm) & (meas <= p.band_high_pct_gmm)
            half = np.asarray(band["half_width_pct_gmm"])
            dof = np.asarray(band["dof"])
            sd = half / student_t.ppf(0.975, dof)  # the band's standard deviation at each N
            scan = " / ".join(f"{100 * np.mean(np.abs(err) <= f * sd):.0f} %" for f in (1.0, 1.5, 1.96))
            print(f"| {held} | {inside.sum()}/{inside.size} ({100 * inside.mean():.0f} %) | "
                  f"{half[0]:.1f} / {half[9]:.1f} / {half[49]:.1f} | {dof[0]:.1f} / {dof[9]:.1f} / {dof[49]:.1f} "
                  f"| {np.sqrt(np.mean(err ** 2)):.2f} | {scan} |")
            c.close()
        per_mix_coverage_of_a_calibrated_band(np.array(errors))

        paper = folder / "paper.db"
        pc = connect(paper)
        import_files(pc, [PAPER])
        mix = load_mix(pc, "3N50")
        print("\n## Sensitivities, mix 3N50, phi0 = 0.80, %Gmm at N = 100 (uncalibrated defaults)\n")
        print("| input | values | default reading (pressure-imposed) | legacy reading (phi_s = phi_FAM) |")
        print("|---|---|---|---|")

        def at100(m, **kw):
            return predict_curve(m, [100], ModelOptions(**kw), phi0=0.80, phi0_source="bench").pct_gmm[0]

        from dataclasses import replace
        etas = (0.1, 0.3, 1.0, 3.0)
        row = lambda f: " / ".join(f"{f(v):.2f}" for v in v_list)  # noqa: E731
        v_list = etas
        print(f"| binder viscosity Pa·s | {' / '.join(map(str, etas))} | "
              f"{row(lambda v: at100(replace(mix, binder_viscosity_pa_s=v)))} | "
              f"{row(lambda v: at100(replace(mix, binder_viscosity_pa_s=v), rheology='phi_fam'))} |")
        v_list = (400.0, 600.0, 800.0)
        print(f"| pressure kPa | 400 / 600 / 800 | {row(lambda v: at100(mix, sigma_kpa=v))} | "
              f"{row(lambda v: at100(mix, sigma_kpa=v, rheology='phi_fam'))} |")
        v_list = (0.5, 1.16, 1.25, 2.5)
        print(f"| angle deg | 0.5 / 1.16 / 1.25 / 2.5 | {row(lambda v: at100(mix, angle_deg=v))} | "
              f"{row(lambda v: at100(mix, angle_deg=v, rheology='phi_fam'))} |")

        cal = calibrate(conn, mix_ids=MIXES, overrides=["compaction=additive"], activate_anyway=True).calibration
        print(f"\n## What each term contributes (additive reading), FHWA calibration v{cal.version}, "
              "phi0 from the packing index\n")
        print("| mix | N | phi_vp | xi·dphi_rp | sum | %Gmm (bounded) |")
        print("|---|---:|---:|---:|---:|---:|")
        for name in ("3N30", "3N50", "3N100"):
            m = load_mix(pc, name)
            from labtool.model import mix_inputs
            opts = cal.model_options()
            phi0, _, _ = cal.phi0_for(mix_inputs(m, opts))
            p = predict_curve(m, [1, 10, 50, 100, 300], opts, phi0=phi0, phi0_source="bench")
            for k, n in enumerate(p.gyration):
                rp = p.xi[k] * p.dphi_rp[k]
                print(f"| {name} | {int(n)} | {p.phi_vp[k]:.4f} | {rp:.4f} | {p.phi_vp[k] + rp:.4f} "
                      f"| {p.pct_gmm[k]:.2f} |")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
