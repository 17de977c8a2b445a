"""Memory and time of the Python side of a DEM scene at the grain bound (docs/dem.md).

For each scene: the scene built as 'dem run' builds it (labtool.dem.scene), then the snapshot that a
gyration's measurement takes (labtool.dem.analysis: phi, the core grid of 8 points per
diameter) on the inserted grains squeezed to phi 0.55 (about a prepared sample's height).
Each scene runs in its own process so that the peak resident memory is its own. LAMMPS
itself is not run.

    .venv/bin/python bench/dem_memory.py [--grains 700 2000 10000] [--moulds 4 10 20 60]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

ONE = r"""
import json, math, resource, sys, time
import numpy as np
from labtool.dem.analysis import snapshot
from labtool.dem.scene import SceneSettings, build, grain_diameters_m, insert_grains
from labtool.errors import LabtoolError
n, mould = int(sys.argv[1]), float(sys.argv[2])
s = SceneSettings(grains=n, mould_diameters=mould)
t0 = time.process_time()
try:
    build(s)  # the scene and its LAMMPS data file, as 'dem run' makes them
except LabtoolError as exc:
    print(json.dumps({"refused": str(exc)}))
    sys.exit(0)
t1 = time.process_time()
rng = np.random.default_rng(s.seed)  # the same grains again, for the snapshot
d = grain_diameters_m(s, rng)
d_ref = float(np.sum(d ** 4) / np.sum(d ** 3))
r_in = 0.5 * mould * d_ref
pos, h = insert_grains(d, r_in, rng)
t1b = time.process_time()
squeeze = 0.30 / 0.55
pos[:, 2] *= squeeze
grains = np.column_stack([np.arange(n), pos, 0.5 * d])
snap = snapshot(grains, h * squeeze + 0.5e-3, r_in, d_ref, math.radians(1.25), 0.5 * h * squeeze, 1e-3)
t2 = time.process_time()
print(json.dumps({"build_s": t1 - t0, "snapshot_s": t2 - t1b, "core": snap.phi_core is not None,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, nargs="+", default=[700, 2000, 10000])
    ap.add_argument("--moulds", type=float, nargs="+", default=[4, 10, 20, 60])
    args = ap.parse_args()
    print(f"{'grains':>7} {'mould d':>8} {'build CPU s':>13} {'snapshot CPU s':>15} {'core':>5} {'peak MB':>8}")
    for n in args.grains:
        for mould in args.moulds:
            out = subprocess.run([sys.executable, "-c", ONE, str(n), str(mould)], capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{n:>7} {mould:>8g}  failed: {out.stderr.strip().splitlines()[-1]}")
                continue
            r = json.loads(out.stdout)
            if "refused" in r:
                print(f"{n:>7} {mould:>8g}  refused by 'dem run': too few grains for the mould")
                continue
            print(f"{n:>7} {mould:>8g} {r['build_s']:>13.1f} {r['snapshot_s']:>15.1f} {'yes' if r['core'] else 'no':>5} "
                  f"{r['peak_mb']:>8.0f}")


if __name__ == "__main__":
    main()
