#!/usr/bin/env python3
"""The mould scene against the laterally periodic one, on the same grains (docs/dem.md).

Both scenes get the same grains (same count, sizes and seed) and the same cross-section (the
periodic cell is the square of the mould's area), are prepared under the same load and
gyrated a few times on one LAMMPS rank. For the prepared sample (N = 0) and the last
gyration it prints: the share of grains whose centre lies within one reference diameter of
a wall (side wall or plate), the volume fraction of that wall layer and of the core
(2.5 diameters from every wall), phi, and the LAMMPS CPU seconds per gyration (CPU time,
not wall time, so the machine's other load does not enter).

    nice -n 10 .venv/bin/python bench/dem_scenes.py --grains 700 --gyrations 3
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from labtool.dem.analysis import layer_phi, mould_axis, read_dump
from labtool.dem.engine import find_engine
from labtool.dem.run import advance, create_run
from labtool.dem.scene import SceneSettings


def measure(scene: str, grains: int, gyrations: int, seed: int, mould_diameters: float, root: Path) -> dict:
    engine = find_engine()
    settings = SceneSettings(grains=grains, gyrations=gyrations, seed=seed, mould_diameters=mould_diameters,
                             scene=scene)
    t0 = time.monotonic()
    folder = create_run(root, f"{scene}-{grains}g-s{seed}", settings, engine)
    state = advance(folder, engine, keep_dumps=True)
    geo = state.geometry
    out = {"scene": scene, "grains": grains, "seed": seed, "wall_s": time.monotonic() - t0,
           "wall_spheres": geo["n_mould"] + geo["n_plate"], "rows": state.rows}
    for k in (0, gyrations):
        row = state.rows[k]
        alpha = 0.0 if k == 0 or scene == "periodic" else settings.angle_deg * 3.141592653589793 / 180
        axis = None if scene == "periodic" else mould_axis(alpha)
        stats = layer_phi(read_dump(folder / f"grains_{k}.dump"), row["height_mm"] * 1e-3, geo["r_in_m"],
                          geo["d_ref_m"], axis, state.centre_z_m, periodic=scene == "periodic", layers=True)
        out[f"N{k}"] = {"phi": row["phi"], **stats}
    timed = [r for r in state.rows if r["gyration"] >= 1 and r.get("cpu_s") is not None]
    out["cpu_s_per_gyration"] = ((timed[-1]["cpu_s"] - timed[0]["cpu_s"]) / (timed[-1]["gyration"] - timed[0]["gyration"])
                                 if len(timed) >= 2 else None)
    out["cpu_s_prepare"] = state.rows[0]["cpu_s"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, default=700)
    ap.add_argument("--gyrations", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mould-diameters", type=float, default=10.0)
    ap.add_argument("--json", type=Path, default=None, help="also write the measurements here")
    a = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for scene in ("mould", "periodic"):  # one LAMMPS process at a time
            results.append(measure(scene, a.grains, a.gyrations, a.seed, a.mould_diameters, Path(tmp)))
    print(f"{a.grains} grains, seed {a.seed}, mould {a.mould_diameters:g} d (periodic cell of the same area), "
          f"{a.gyrations} gyrations, one rank")
    print("| scene | wall spheres | N | grains within 1 d of a wall | grains in the core | phi wall layer "
          "| phi core | phi | CPU s/gyration |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        for k in (0, a.gyrations):
            m = r[f"N{k}"]
            cost = f"{r['cpu_s_per_gyration']:.1f}" if k and r["cpu_s_per_gyration"] else ""
            print(f"| {r['scene']} | {r['wall_spheres']} | {k} | {m['near_wall']:.1%} | {m['core_grains']:.1%} | "
                  f"{m['wall_layer']:.3f} | {m['core'] if m['core'] is None else format(m['core'], '.3f')} | "
                  f"{m['phi']:.4f} | {cost} |")
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
