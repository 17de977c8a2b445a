"""Synthetic production logs: one plant mix compacted day after day, for the scale bench
and the quality-control tests. Everything here is SYNTHETIC.

A folder gets a mix design (``mix.csv``), the design's two Rice results (``rice.csv``) and one
SGC height log per specimen (``logs/<id>.csv``, the CSV layout of
templates/import/sgc_log_template.csv), ``per_day`` specimens a day from ``start``.
Curves are log-linear, %Gmm(N) = p0 + k·log10(1 + N), with specimen scatter in p0 and k,
a surface-texture correction C = 0.985 between the measured Gmb and the one the final height
gives, and heights rounded to 0.1 mm. ``shift_pct`` adds a %Gmm offset to chosen specimens
(a hidden out-of-tolerance specimen, a run), ``gmm_in_log`` writes a Rice result in each
log (the plant's daily Gmm).

    .venv/bin/python scripts/make_production_logs.py OUT_DIR --specimens 2000

sample_data/production-9.5/ is the small sample the demo imports (tests/test_docs.py checks it
is what this writes):

    .venv/bin/python scripts/make_production_logs.py sample_data/production-9.5 --specimens 24 --per-day 3 --start 2026-05-01 --gmm-in-log
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
from pathlib import Path

import numpy as np

MIX_ID = "PLANT-9.5"
SIEVES_MM = [12.5, 9.5, 4.75, 2.36, 1.18, 0.60, 0.30, 0.15, 0.075]
PASSING = [100, 95.0, 62.0, 40.0, 27.0, 18.0, 11.0, 7.0, 4.6]
PB_PCT, GB, GSB = 5.4, 1.030, 2.680
GMM = 2.490
NDES = 100
P0_PCT, K_PCT = 79.97, 8.0      # %Gmm(N) = p0 + k·log10(1 + N): 96.0 at Ndes = 100
P0_SD, K_SD_REL, GMM_SD = 0.20, 0.01, 0.004
CORRECTION = 0.985
DIAMETER_MM, MASS_G = 150.0, 4800.0


def _height_mm(mass_g: float, gmb_est: np.ndarray) -> np.ndarray:
    area_cm2 = math.pi * (DIAMETER_MM / 20.0) ** 2
    return np.round(mass_g / gmb_est / area_cm2 * 10.0, 1)


def specimen_id(i: int, mix_id: str = MIX_ID) -> str:
    return f"{mix_id}-{i + 1:05d}"


def write_production_logs(folder: Path, n_specimens: int, *, seed: int = 1, per_day: int = 8,
                          start: str = "2026-04-01", mix_id: str = MIX_ID, shift_pct: dict | None = None,
                          gmm_in_log: bool = False, gyrations: int = NDES, scatter: float = 1.0) -> list[Path]:
    """Write the files; returns the log paths in compaction order. ``scatter`` scales the
    specimen-to-specimen scatter (1.0: %Gmm at Ndes with an sd of about 0.26)."""
    folder = Path(folder)
    (folder / "logs").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    shift_pct = shift_pct or {}
    design = [f"Mix ID,{mix_id}", "NMAS (mm),9.5", f"Pb (%),{PB_PCT}", f"Gb,{GB}", f"Gsb,{GSB}",
              "Binder grade,PG 64-22", "Ndes,100", "Design traffic (M ESALs),10",
              "Notes,SYNTHETIC production mix (scripts/make_production_logs.py)", "", "Sieve (mm),% passing"]
    design += [f"{s},{p}" for s, p in zip(SIEVES_MM, PASSING)]
    (folder / "mix.csv").write_text("\n".join(design) + "\n", encoding="utf-8")
    (folder / "rice.csv").write_text(
        "Test,Mix,Specimen,Sample,Method,Value\n"
        f"Gmm,{mix_id},,design-1,value,{GMM - 0.002:.3f}\nGmm,{mix_id},,design-2,value,{GMM + 0.002:.3f}\n",
        encoding="utf-8")
    day0 = dt.date.fromisoformat(start)
    n = np.arange(gyrations + 1, dtype=float)
    paths = []
    for i in range(n_specimens):
        sid = specimen_id(i, mix_id)
        p0 = P0_PCT + rng.normal(0.0, P0_SD * scatter) + shift_pct.get(i, 0.0)
        k = K_PCT * math.exp(rng.normal(0.0, K_SD_REL * scatter))
        gmm = GMM + rng.normal(0.0, GMM_SD * scatter)
        pct = p0 + k * np.log10(1.0 + n)
        gmb = GMM * pct[-1] / 100.0  # the mix Gmm the store will use
        heights = _height_mm(MASS_G, GMM * pct / 100.0 / CORRECTION)
        date = day0 + dt.timedelta(days=i // per_day)
        lines = [f"Specimen ID,{sid}", f"Mix ID,{mix_id}", f"Mass (g),{MASS_G:.1f}", f"Diameter (mm),{DIAMETER_MM:.1f}",
                 "Pressure (kPa),600", "Angle (deg),1.16", f"Gyration target,{gyrations}", f"Date,{date.isoformat()}",
                 f"Gmb,{gmb:.3f}"]
        if gmm_in_log:
            lines.append(f"Gmm,{gmm:.3f}")
        lines += ["", "Gyration,Height (mm)"] + [f"{int(g)},{h:.1f}" for g, h in zip(n, heights)]
        path = folder / "logs" / f"{sid}.csv"
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        paths.append(path)
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--specimens", type=int, default=500)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--per-day", type=int, default=8, help="specimens compacted a day")
    ap.add_argument("--start", default="2026-04-01", help="the first compaction date, YYYY-MM-DD")
    ap.add_argument("--gmm-in-log", action="store_true", help="a Rice result in each log")
    args = ap.parse_args()
    write_production_logs(args.folder, args.specimens, seed=args.seed, per_day=args.per_day, start=args.start,
                          gmm_in_log=args.gmm_in_log)


if __name__ == "__main__":
    main()
