#!/usr/bin/env python3
"""The offline DEM sweeps shipped in sample_data/dem/ (docs/dem.md).

``--plan pressure`` (the first sweep, sample_data/dem/*.json): monodisperse 2 mm ± 20 %
grains in the mould scene, pressure 400/600/800 kPa × seeds 1-3 at 700 grains (mould 10
grain diameters), and one 2,000-grain run at 600 kPa (mould 14 diameters), 10 gyrations each.

``--plan factors`` (sample_data/dem/factors/): the periodic scene, one factor at a time
around a base case (the coarse fraction of a 9.5 mm mix, 1.25°, friction 0.5, 600 kPa):
angle 1.0 and 2.0°, friction 0.3 and 0.7, the coarse fraction of a 19 mm mix; two seeds
each, 12 runs, one at a time, seed 1 of every case before seed 2.

Resumable: a run whose file is in the output folder is skipped, an interrupted one is
resumed from its last whole gyration, each finished run is written there the moment it
finishes (the format 'labtool dem import' reads). Run it in the background, e.g.

    setsid nice -n 10 .venv/bin/python scripts/dem_sweep.py --plan factors > out/dem-factors.log 2>&1 < /dev/null &
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LABTOOL = [sys.executable, "-m", "labtool.cli"]


def plan(gyrations: int) -> list[tuple[str, list[str]]]:
    # the run-to-run scatter (600 kPa, three seeds) first, then the pressures, then the
    # 2,000-grain run (three times the cost of a 700-grain run)
    order = [(600, 1), (600, 2), (600, 3), (400, 1), (800, 1), (400, 2), (800, 2), (400, 3), (800, 3)]
    runs = [(f"sweep-700g-{p}kPa-s{seed}", ["--grains", "700", "--mould-diameters", "10", "--pressure-kpa", str(p),
                                            "--seed", str(seed)]) for p, seed in order]
    runs.append(("sweep-2000g-600kPa-s1", ["--grains", "2000", "--mould-diameters", "14", "--pressure-kpa", "600",
                                           "--seed", "1"]))
    return [(name, args + ["--gyrations", str(gyrations)]) for name, args in runs]


def one(name: str, args: list[str], db: Path, out: Path) -> str:
    target = out / f"{name}.json"
    if target.exists():
        return f"{name}: already in {target}"
    base = LABTOOL + ["--db", str(db), "dem"]
    stored = subprocess.run(base + ["show", name, "--json"], capture_output=True, text=True)
    if stored.returncode != 0:
        pending = Path(str(db) + ".dem") / name
        cmd = base + (["resume", name] if pending.is_dir() else ["run", *args, "--name", name])
        t0 = time.monotonic()
        done = subprocess.run(cmd, stdout=subprocess.DEVNULL, text=True)
        if done.returncode != 0:
            return f"{name}: FAILED (exit {done.returncode}) after {time.monotonic() - t0:.0f} s"
        stored = subprocess.run(base + ["show", name, "--json"], capture_output=True, text=True, check=True)
    tmp = target.with_suffix(".json.tmp")
    tmp.write_text(stored.stdout)
    os.replace(tmp, target)
    return f"{name}: written to {target}"


# Mid-band gradations inside the AASHTO M 323 control points (sieve mm, % passing); only their
# coarse (> 2.36 mm) fractions enter the scene.
GRADATIONS = {
    "9.5": ([12.5, 9.5, 4.75, 2.36, 1.18, 0.6, 0.3, 0.15, 0.075], [100, 95, 67, 47, 32, 22, 14, 8, 5]),
    "19": ([25, 19, 12.5, 9.5, 4.75, 2.36, 1.18, 0.6, 0.3, 0.15, 0.075], [100, 95, 80, 68, 46, 32, 22, 15, 10, 7, 4.5]),
}
FACTOR_BASE = {"angle_deg": 1.25, "friction": 0.5, "nmas": "9.5"}
FACTOR_CASES = [("base", {}), ("angle1.0", {"angle_deg": 1.0}), ("angle2.0", {"angle_deg": 2.0}),
                ("mu0.3", {"friction": 0.3}), ("mu0.7", {"friction": 0.7}), ("nmas19", {"nmas": "19"})]


def loose_height_d(settings) -> float:
    """Height of the scene's loose column in reference grain diameters [-]."""
    import numpy as np

    from labtool.dem.scene import _column_height, cell_side_m, grain_diameters_m

    d = grain_diameters_m(settings, np.random.default_rng(settings.seed))
    d_ref = float(np.sum(d ** 4) / np.sum(d ** 3))
    r_in = 0.5 * settings.mould_diameters * d_ref
    return _column_height(d, r_in, cell_side_m(r_in)) / d_ref


def factor_plan(grains: int, gyrations: int, mould_diameters: float) -> list[tuple[str, object]]:
    """The factor runs. A wider grading puts most of its grains in the finest group, so at the
    base's grain count its sample would be a layer or two high: its grain count is raised
    until its loose column is as high (in reference diameters) as the base's."""
    from dataclasses import replace

    from labtool.dem.run import coarse_fraction
    from labtool.dem.scene import SceneSettings

    runs = []
    for seed in (1, 2):
        target = None
        for label, change in FACTOR_CASES:
            case = {**FACTOR_BASE, **change}
            pairs, d50c = coarse_fraction(*GRADATIONS[case["nmas"]])
            settings = SceneSettings(grains=grains, gyrations=gyrations, angle_deg=case["angle_deg"],
                                     friction=case["friction"], spread=0.0, gradation_mm=pairs, reference_d_mm=d50c,
                                     mould_diameters=mould_diameters, seed=seed, scene="periodic")
            if target is None:
                target = loose_height_d(settings)
            for _ in range(3):
                h = loose_height_d(settings)
                if h >= 0.98 * target:
                    break
                settings = replace(settings, grains=int(round(settings.grains * target / h)))
            settings.check()
            runs.append((f"factors-{label}-s{seed}", settings))
    return runs


def one_factor(name: str, settings, root: Path, out: Path) -> str:
    """Run (or resume) one factor run through the library and write its run file."""
    import json

    from labtool.dem.engine import find_engine
    from labtool.dem.run import advance, create_run, progress_to_stderr, remove_run_folder, run_folder
    from labtool.dem.store import make_record

    target = out / f"{name}.json"
    if target.exists():
        return f"{name}: already in {target}"
    engine = find_engine()
    folder = run_folder(root, name)
    if not folder.exists():
        folder = create_run(root, name, settings, engine)
    t0 = time.monotonic()
    try:
        state = advance(folder, engine, progress_to_stderr)
    except Exception as exc:  # a failed run stays resumable; the sweep goes on with the next
        return f"{name}: FAILED after {time.monotonic() - t0:.0f} s ({exc})"
    record = make_record(state.name, state.settings, state.geometry, state.rows, engine=state.engine,
                         created_at=state.started_at, sessions=state.sessions, wall_s=state.wall_s)
    tmp = target.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=2, allow_nan=False))
    os.replace(tmp, target)
    remove_run_folder(folder)
    return f"{name}: written to {target}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--plan", choices=["pressure", "factors"], default="pressure")
    ap.add_argument("--gyrations", type=int, default=None, help="per run (pressure: 10, factors: 20)")
    ap.add_argument("--grains", type=int, default=300, help="factors: grains of the base case")
    ap.add_argument("--mould-diameters", type=float, default=4.0,
                    help="factors: the periodic cell has the area of a mould this many grain diameters across")
    ap.add_argument("--workers", type=int, default=2, help="pressure: runs at a time (each on one MPI rank)")
    ap.add_argument("--db", type=Path, default=ROOT / "out" / "dem-sweep.db")
    ap.add_argument("--out", type=Path, default=None, help="default sample_data/dem (factors: its factors/ folder)")
    a = ap.parse_args()
    out = a.out or ROOT / "sample_data" / "dem" / ("factors" if a.plan == "factors" else "")
    out.mkdir(parents=True, exist_ok=True)
    a.db.parent.mkdir(parents=True, exist_ok=True)
    if a.plan == "factors":  # one LAMMPS process at a time
        root = a.db.parent / "dem-factors.runs"
        for name, settings in factor_plan(a.grains, a.gyrations or 20, a.mould_diameters):
            print(time.strftime("%H:%M:%S"), one_factor(name, settings, root, out), flush=True)
        return
    with ThreadPoolExecutor(a.workers) as pool:
        for message in pool.map(lambda r: one(r[0], r[1], a.db, out), plan(a.gyrations or 10)):
            print(time.strftime("%H:%M:%S"), message, flush=True)


if __name__ == "__main__":
    main()
