"""The validation corpus and the transfer test: does a calibration carry to mixes it has not seen?

Real data only, read from the steering folder beside the checkout (../shared/data/):
- FHWA PITC (three mixes, 9 per-gyration logs N = 0..50; MIT licence), through labtool's
  FHWA importer;
- 14 approved Kentucky (KYTC) designs (design summaries: %Gmm at Nini 7 / Ndes 65 / Nmax 105
  with gradation, Pb, Gmm and Gsb). They carry no licence and are never copied into the
  project: this script writes them into a mix-design workbook in a temporary folder, imports
  it (the design-summary rows of docs/import-formats.md), and deletes it.

Tables (docs/validation.md):
(a) leave-one-mix-out over all 17 mixes; (b) leave-one-source-out: calibrate on FHWA, predict
KYTC, and the reverse. Each with the 95 % band's coverage of the held-out points and the
baselines, every one given the same phi0 (the trained phi0 relation's) and the same
air-voids bound as the model:
- mean curve: the training mixes' mean %Gmm at each N (each mix's mean curve, read linearly
  in log N) — at the design levels this is the training mixes' mean %Gmm at each level;
- mean shape: that mean curve shifted to start at the held-out mix's phi0;
- pooled slope: %Gmm(N) = 100·phi0 + a + k·log10 N, one a and k over the training points;
- volumetric anchor: Va at Ndes = the training mixes' mean VMA at Ndes less the mix's own
  effective binder volume (Pb, Gb, Gsb and Gmm via Gse), other levels along the training
  mixes' mean log-linear slope.

Skips, saying so, when ../shared/data is absent. Run: .venv/bin/python bench/validation.py
"""

from __future__ import annotations

import csv
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT))

from labtool.calibration.calibrate import Settings, fit_calibration, with_skill  # noqa: E402
from labtool.calibration.crossval import hybrid_pct_gmm, log_interp  # noqa: E402
from labtool.calibration.data import load_specimens  # noqa: E402
from labtool.calibration.predict import heldout_band  # noqa: E402
from labtool.model import ModelOptions, voids_bound  # noqa: E402
from labtool.volumetrics import formulas as vf  # noqa: E402

KYTC_SIEVES_MM = (50.0, 37.5, 25.0, 19.0, 12.5, 9.5, 4.75, 2.36, 1.18, 0.6, 0.3, 0.15, 0.075)
KYTC_GB = 1.030
"""KYTC's records state no Gb; 1.030 reproduces every stated Gmm from Gse and Pb to ±0.001
(the data's SOURCE.md)."""


def kytc_workbook(folder: Path) -> Path:
    """Write the KYTC designs as a labtool mix-design workbook in ``folder`` (temporary)."""
    from openpyxl import Workbook

    mixes = list(csv.DictReader(open(DATA / "kytc-bt3" / "mixes.csv", newline="")))
    grads = {r["mix_id"]: r for r in csv.DictReader(open(DATA / "kytc-bt3" / "gradations.csv", newline=""))}
    wb = Workbook()
    ws = wb.active
    ws.title = "Mix design"
    ids = [f"KY{m['mix_id']}" for m in mixes]
    rows = [["Mix ID", *ids],
            ["NMAS (mm)", *[float(m["nmas_mm_from_gradation"]) for m in mixes]],
            ["Pb (%)", *[float(m["pb_pct"]) for m in mixes]],
            ["Gsb", *[float(m["gsb_blend"]) for m in mixes]],
            ["Gse", *[float(m["gse"]) for m in mixes]],
            ["Gb", *[KYTC_GB for _ in mixes]],
            ["Gmm", *[float(m["gmm"]) for m in mixes]],
            ["Binder grade", *[m["binder_grade"] for m in mixes]],
            ["Ndes", *[int(m["n_des"]) for m in mixes]],
            ["Nini", *[int(m["n_ini"]) for m in mixes]],
            ["Nmax", *[int(m["n_max"]) for m in mixes]],
            ["%Gmm at Nini", *[float(m["pct_gmm_nini"]) for m in mixes]],
            ["%Gmm at Ndes", *[float(m["pct_gmm_ndes"]) for m in mixes]],
            ["%Gmm at Nmax", *[float(m["pct_gmm_nmax"]) for m in mixes]],
            ["Sieve (mm)", *["% passing" for _ in mixes]]]
    cols = [k for k in grads[mixes[0]["mix_id"]] if k.startswith("p_")]
    for size, col in zip(KYTC_SIEVES_MM, cols):
        rows.append([size, *[float(grads[m["mix_id"]][col]) for m in mixes]])
    for r in rows:
        ws.append(r)
    path = folder / "kytc-designs.xlsx"
    wb.save(path)
    return path


def corpus_store(folder: Path) -> Path:
    """A new store in ``folder`` holding the 9 FHWA logs and the 14 KYTC design summaries; its path."""
    import labtool

    db = folder / "validation.db"
    store = labtool.open(db, create=True)
    store.import_files([str(DATA / "fhwa-pitc" / "Data.xlsx"), str(kytc_workbook(folder))])
    store.close()
    return db


def corpus_specimens(db: Path, options: ModelOptions, *, say_skipped: bool = True) -> list:
    """The store's specimens prepared under ``options`` (Eq. 7's A, B, tau enter the
    preparation); the ones left out are printed unless ``say_skipped`` is False."""
    from labtool.store.db import connect

    with connect(db) as conn:
        specimens, skipped = load_specimens(conn, options)
    for sid, why in skipped if say_skipped else ():
        print(f"  left out: {sid}: {why}")
    return specimens


def load_corpus(folder: Path):
    """(specimens, options): the 9 FHWA logs and 14 KYTC design summaries, prepared."""
    options = ModelOptions()
    return corpus_specimens(corpus_store(folder), options), options


def source(s) -> str:
    return "KYTC" if s.mix_id.startswith("KY") else "FHWA"


def mix_mean(group):
    """(N, mean %Gmm) of one mix's specimens on their common gyrations."""
    common = np.asarray(sorted(set.intersection(*[set(s.n.tolist()) for s in group])), float)
    return common, np.mean([100.0 * s.phi[np.searchsorted(s.n, common)] for s in group], axis=0)


def vma_at_ndes(group) -> float:
    """A mix's VMA at Ndes from its own data: 100 - Gmb·Ps/Gsb, Gmb = Gmm·%Gmm(Ndes)/100 [%]."""
    n, pct = mix_mean(group)
    mix = group[0].mix
    at = float(log_interp([group[0].ndes], n, pct)[0])
    return vf.vma_pct(vf.gmb_from_pct_gmm(mix.gmm, at), mix.gsb, mix.pb_pct)


def slope_per_decade(group) -> float:
    """A mix's least-squares %Gmm slope per decade of N over its points with N >= 5."""
    n, pct = mix_mean(group)
    keep = n >= 5
    return float(np.polyfit(np.log10(n[keep]), pct[keep], 1)[0])


def anchor_pct_gmm(s, mean_vma: float, mean_slope: float) -> np.ndarray:
    """Volumetric anchor (module docstring) at s.n [%Gmm]."""
    mix = s.mix
    gb = s.inputs.quantities["gb"].value  # FHWA gives none: the model's documented 1.03
    gse = mix.gse if mix.gse is not None else vf.effective_gravity(mix.gmm, mix.pb_pct, gb)
    pbe = vf.effective_binder_pct(mix.pb_pct, vf.absorbed_binder_pct(gse, mix.gsb, gb))
    k = pbe * mix.gmm / gb  # Vbe = k·(1 - Va/100)
    va = (mean_vma - k) / (1.0 - k / 100.0)
    return 100.0 - va + mean_slope * np.log10(s.n / s.ndes)


def predictions(train, test, options, settings, *, band: bool):
    """Per test specimen: dict of method -> %Gmm at s.n, and the band's half-width."""
    cal = fit_calibration(train, options, settings)
    if band:
        cal = with_skill(cal, train, options, settings)
    mixes = sorted({s.mix_id for s in train})
    groups = {m: [s for s in train if s.mix_id == m] for m in mixes}
    curves = {m: mix_mean(g) for m, g in groups.items()}
    starts = [100 * np.mean([s.phi0_measured for s in g]) if all(s.phi0_measured is not None for s in g)
              else 100 * cal.phi0_for(g[0].inputs)[0] for g in groups.values()]
    start = float(np.mean(starts))
    # pooled slope: %Gmm - 100·phi0 = a + k·log10 N over the training points, each mix weighted equally
    xs, ys, ws = [], [], []
    for m, g in groups.items():
        for s in g:
            phi0 = s.phi0_measured if s.phi0_measured is not None else cal.phi0_for(s.inputs)[0]
            xs += list(np.log10(s.n))
            ys += list(100 * s.phi - 100 * phi0)
            ws += [1.0 / np.sqrt(sum(t.n.size for t in g))] * s.n.size
    k_pool, a_pool = np.polyfit(xs, ys, 1, w=ws)
    mean_vma = float(np.mean([vma_at_ndes(g) for g in groups.values()]))
    mean_slope = float(np.mean([slope_per_decade(g) for g in groups.values()]))
    out = []
    for s in test:
        model, phi0, _ = hybrid_pct_gmm(cal, s, options)
        mean = np.mean([log_interp(s.n, *curves[m]) for m in mixes], axis=0)

        def bound(pct):
            return 100.0 * voids_bound(np.asarray(pct) / 100.0, options)

        row = {"model": model, "mean curve": bound(mean), "mean shape": bound(mean - start + 100 * phi0),
               "pooled slope": bound(100 * phi0 + a_pool + k_pool * np.log10(s.n)),
               "volumetric anchor": bound(anchor_pct_gmm(s, mean_vma, mean_slope))}
        half = None
        if band:
            low, high, _, _ = heldout_band(cal, s.n, model)
            half = None if low is None else (model - low)
        out.append((s, row, half))
    return cal, out


METHODS = ("model", "volumetric anchor", "mean curve", "mean shape", "pooled slope")


def rmse(values) -> float:
    v = np.concatenate([np.atleast_1d(x) for x in values])
    return float(np.sqrt(np.mean(v ** 2)))


def level_table(results, title: str) -> None:
    """RMSE at the three KYTC levels (design summaries) per method, plus band coverage."""
    print(f"\n{title}")
    print("| method | Nini 7 | Ndes 65 | Nmax 105 | bias Nini / Ndes / Nmax |")
    print("|---|---:|---:|---:|---|")
    for method in METHODS:
        e = np.array([row[method] - 100 * s.phi for s, row, _ in results])
        r = np.sqrt(np.mean(e ** 2, axis=0))
        b = e.mean(axis=0)
        print(f"| {method} | {r[0]:.2f} | {r[1]:.2f} | {r[2]:.2f} | {b[0]:+.2f} / {b[1]:+.2f} / {b[2]:+.2f} |")
    halves = [h for _, _, h in results if h is not None]
    if halves:
        inside = [np.abs(row["model"] - 100 * s.phi) <= h for s, row, h in results if h is not None]
        inside = np.concatenate(inside)
        mean_half = np.mean(np.array(halves), axis=0)
        print(f"95 % band: holds {inside.sum()} of {inside.size} measured points ({100 * inside.mean():.0f} %); "
              f"mean half-width {mean_half[0]:.2f} / {mean_half[1]:.2f} / {mean_half[2]:.2f} %Gmm")


def curve_table(results, title: str) -> None:
    """RMSE over each held-out FHWA specimen's N = 1..50 per mix and method."""
    print(f"\n{title}")
    mixes = sorted({s.mix_id for s, _, _ in results})
    print("| method | " + " | ".join(mixes) + " | all |")
    print("|---|" + "---:|" * (len(mixes) + 1))
    for method in METHODS:
        cells = [rmse([row[method] - 100 * s.phi for s, row, _ in results if s.mix_id == m]) for m in mixes]
        allr = rmse([row[method] - 100 * s.phi for s, row, _ in results])
        print(f"| {method} | " + " | ".join(f"{c:.2f}" for c in cells) + f" | {allr:.2f} |")
    halves = [(s, row, h) for s, row, h in results if h is not None]
    if halves:
        inside = np.concatenate([np.abs(row["model"] - 100 * s.phi) <= h for s, row, h in halves])
        print(f"95 % band: holds {inside.sum()} of {inside.size} measured points ({100 * inside.mean():.0f} %)")


def main() -> int:
    if not (DATA / "kytc-bt3" / "mixes.csv").exists() or not (DATA / "fhwa-pitc" / "Data.xlsx").exists():
        print(f"validation: skipped: the real data folder {DATA} is not here (it sits beside the checkout "
              "in the project's steering folder)")
        return 0
    t0 = time.perf_counter()
    settings = Settings()
    with tempfile.TemporaryDirectory() as tmp:
        specimens, options = load_corpus(Path(tmp))
    fhwa = [s for s in specimens if source(s) == "FHWA"]
    kytc = [s for s in specimens if source(s) == "KYTC"]
    print(f"validation corpus: {len(fhwa)} FHWA logs of {len({s.mix_id for s in fhwa})} mixes, "
          f"{len(kytc)} KYTC design summaries; reading {options.compaction}")

    cal, res = predictions(fhwa, kytc, options, settings, band=True)
    p = cal.parameters
    print("\n(b1) calibrated on FHWA: " + ", ".join(f"{k} {p[k].value:.4g}" for k in
                                                   ("phi0_c", "terminal_c", "eta_scale", "progress_weight", "tau_rp") if k in p))
    level_table(res, "(b1) calibrate on the 3 FHWA mixes, predict the 14 KYTC designs: RMSE %Gmm")
    _, res = predictions(kytc, fhwa, options, settings, band=True)
    curve_table(res, "(b2) calibrate on the 14 KYTC designs, predict the 9 FHWA logs: RMSE %Gmm over N = 1..50")

    mixes = sorted({s.mix_id for s in specimens})
    lomo = []
    for m in mixes:
        train = [s for s in specimens if s.mix_id != m]
        test = [s for s in specimens if s.mix_id == m]
        lomo += predictions(train, test, options, settings, band=True)[1]
    level_table([r for r in lomo if source(r[0]) == "KYTC"],
                "(a) leave-one-mix-out over the 17 mixes: the 14 KYTC designs, RMSE %Gmm")
    curve_table([r for r in lomo if source(r[0]) == "FHWA"],
                "(a) leave-one-mix-out over the 17 mixes: the 9 FHWA logs, RMSE %Gmm over N = 1..50")
    print(f"\nvalidation: {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
