"""The speed/accuracy ladder of labtool's compaction curves (docs/fidelity.md).

For every measured specimen of the paper's three mixes (sample_data/paper-3N, synthetic logs)
and the FHWA mixes (sample_data/fhwa-pitc, real curves): cost per curve and RMSE against the
measured %Gmm for
  (a) the log-linear fit %Gmm = C1 + k·log10(N) to the measured curve itself,
  (b) the hybrid model, closed-form Eq. 4a,
  (c) the hybrid model, overdamped Eq. 4a as an ODE (LSODA),
  (d) the hybrid model, second-order Eq. 4a (stiff, LSODA),
  (e) the hybrid model (closed form) with Eq. 7's A, B, tau from a DEM run of the shipped sweep,
each hybrid rung with the paper's constants and calibrated on the store (for (e) the
calibration holds Eq. 7 from the DEM run); phi0 is the specimen's own first reading.
Then the DEM itself: cost per gyration against grains (300 grains live, 700 and 2,000 from
the shipped sweep) and the run-to-run scatter over seeds.

Run: .venv/bin/python bench/fidelity.py [--dem-run NAME] [--no-live-dem]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from labtool.calibration import predict_mix  # noqa: E402
from labtool.calibration.calibrate import calibrate  # noqa: E402
from labtool.dem.eq7 import eq7_from_run  # noqa: E402
from labtool.dem.store import import_run_files, load_run  # noqa: E402
from labtool.model import ModelOptions, parse_option_assignments, predict_curve  # noqa: E402
from labtool.store.db import connect  # noqa: E402
from labtool.store.imports import import_files  # noqa: E402
from labtool.store.queries import load_curves, load_mix, mix_ids  # noqa: E402

SETS = {"paper": ROOT / "sample_data" / "paper-3N" / "run.xlsx", "FHWA": ROOT / "sample_data" / "fhwa-pitc" / "Data.xlsx"}
SWEEP = ROOT / "sample_data" / "dem"
RUNGS = {"b": ("closed_form", "hybrid, closed-form Eq. 4a"),
         "c": ("overdamped_ode", "hybrid, overdamped ODE (LSODA)"),
         "d": ("second_order", "hybrid, second-order stiff ODE (LSODA)")}


def measured(curve):
    keep = (curve.gyration >= 1) & np.isfinite(curve.pct_gmm)
    first = np.flatnonzero(np.isfinite(curve.pct_gmm))[0]
    return curve.gyration[keep].astype(int), curve.pct_gmm[keep], float(curve.phi_mix[first])


def timed(fn, repeat=5):
    best = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best.append(time.perf_counter() - t0)
    return out, statistics.median(best)


def rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def ladder(conn, dem_run: str, dem_options: list[str]) -> list[dict]:
    """One row per (set, rung, calibrated?): mean RMSE over specimens and median cost."""
    specimens = {name: [] for name in SETS}
    for mix_id in mix_ids(conn):
        mix = load_mix(conn, mix_id)
        group = "paper" if mix_id.startswith("3N") else "FHWA"
        for c in load_curves(conn, mix_id):
            n, pct, phi0 = measured(c)
            if len(n) >= 5:
                specimens[group].append((mix, n, pct, phi0))
    rows = []
    for group, items in specimens.items():
        # (a) log-linear fit of each measured curve
        errs, costs = [], []
        for _, n, pct, _ in items:
            v = np.vander(np.log10(n), 2)
            coef, cost = timed(lambda: np.linalg.lstsq(v, pct, rcond=None)[0])
            errs.append(rmse(v @ coef, pct))
            costs.append(cost)
        rows.append({"set": group, "rung": "a", "label": "log-linear fit to the measured curve", "calibrated": "-",
                     "specimens": len(items), "rmse": statistics.mean(errs), "cost_ms": 1e3 * statistics.median(costs)})
        for key, (method, label) in list(RUNGS.items()) + [("e", ("closed_form", f"hybrid + Eq. 7 from DEM {dem_run}"))]:
            extra = dem_options if key == "e" else []
            opts = ModelOptions().with_overrides(vp_method=method)
            for calibrated in (False, True):
                errs, costs = [], []
                for mix, n, pct, phi0 in items:
                    version = None
                    if calibrated:
                        version = CAL["dem" if key == "e" else "paper"]
                    mp = predict_mix(conn, mix.id, n.tolist(), phi0=phi0, overrides=[f"vp_method={method}", *extra],
                                     calibration_version=version) if calibrated or key == "e" else None
                    if mp is None:
                        pred = predict_curve(mix, n.tolist(), opts, phi0=phi0, phi0_source="specimen")
                    else:
                        pred = mp.prediction
                    errs.append(rmse(pred.pct_gmm, pct))
                    if not calibrated:
                        o = parse_option_assignments(extra, base=opts) if extra else opts
                        _, cost = timed(lambda: predict_curve(mix, n.tolist(), o, phi0=phi0, phi0_source="specimen"),
                                        repeat=3)
                        costs.append(cost)
                rows.append({"set": group, "rung": key, "label": label, "calibrated": "yes" if calibrated else "no",
                             "specimens": len(items), "rmse": statistics.mean(errs),
                             "cost_ms": 1e3 * statistics.median(costs) if costs else None})
    return rows


CAL: dict = {}


def _unfinished(work: Path | None) -> list[dict]:
    """Rows of unfinished runs (the sweep still running): cost only, never fits."""
    from labtool.dem.run import load_state

    out = []
    for folder in sorted(work.glob("*")) if work and work.is_dir() else []:
        if (folder / "state.json").exists():
            st = load_state(folder)
            if st.done >= 2:
                out.append({"settings": st.settings, "rows": st.rows, "phi": [r["phi"] for r in st.rows],
                            "phi_core": None, "fit": {}, "unfinished": True})
    return out


def dem_costs(conn, live: bool, work: Path | None) -> list[dict]:
    """LAMMPS CPU seconds per gyration and the run-to-run scatter, by scene size."""
    from labtool.dem.store import cpu_per_gyration

    runs = [load_run(conn, r[0]) for r in conn.execute("SELECT id FROM dem_runs ORDER BY id")]
    runs += _unfinished(work)
    if live:
        import subprocess

        with tempfile.TemporaryDirectory() as tmp:
            for seed in (1, 2, 3):
                out = subprocess.run([sys.executable, "-m", "labtool.cli", "--db", f"{tmp}/s.db", "dem", "run",
                                      "--grains", "300", "--gyrations", "2", "--seed", str(seed), "--json"],
                                     capture_output=True, text=True, check=True)
                runs.append(json.loads(out.stdout))
    groups: dict = {}
    for r in runs:
        s = r["settings"]
        groups.setdefault((s["grains"], s["mould_diameters"], s["pressure_kpa"]), []).append(r)
    out = []
    for (grains, k, p), rs in sorted(groups.items()):
        cpu = [c for c in (cpu_per_gyration(r["rows"]) for r in rs) if c is not None]
        finished = [r for r in rs if not r.get("unfinished")]
        scored = finished or rs  # unfinished runs count for the cost, for phi only if nothing finished
        g = min(len(r["rows"]) - 1 for r in scored)
        phi0 = [r["phi"][0] for r in scored]
        dphi = [r["phi"][g] - r["phi"][0] for r in scored]
        core = [r["phi_core"][g] - r["phi_core"][0] for r in finished if r["phi_core"]]
        c = [r["fit"]["global"]["log"]["c"] for r in finished if (r["fit"] or {}).get("global")]
        out.append({"grains": grains, "mould_d": k, "pressure_kpa": p, "gyrations": g, "runs": len(scored),
                    "unfinished": len(rs) - len(finished), "cost_runs": len(cpu),
                    "cpu_per_gyration": (statistics.mean(cpu), statistics.pstdev(cpu)) if cpu else None,
                    "phi0": (statistics.mean(phi0), statistics.pstdev(phi0)),
                    "dphi": (statistics.mean(dphi), statistics.pstdev(dphi)),
                    "dphi_core": (statistics.mean(core), statistics.pstdev(core)) if core else None,
                    "c": (statistics.mean(c), statistics.pstdev(c)) if c else None})
    return out


def pm(pair, digits=4):
    return "-" if pair is None else f"{pair[0]:.{digits}f} ± {pair[1]:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description="speed/accuracy ladder")
    ap.add_argument("--dem-run", default="sweep-700g-600kPa-s1", help="the shipped run whose Eq. 7 rung (e) uses")
    ap.add_argument("--sweep", type=Path, default=SWEEP, help="folder of DEM run files to import")
    ap.add_argument("--no-live-dem", action="store_true", help="skip the live 300-grain DEM runs")
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "dem-sweep.db.dem",
                    help="folder of the sweep's unfinished runs (their cost so far is included)")
    a = ap.parse_args()
    import platform

    import scipy

    with tempfile.TemporaryDirectory() as tmp:
        conn = connect(Path(tmp) / "bench.db")
        import_files(conn, list(SETS.values()))
        import_run_files(conn, sorted(a.sweep.glob("*.json")))
        dem_options, source = eq7_from_run(conn, a.dem_run)
        CAL["paper"] = calibrate(conn).calibration.version
        CAL["dem"] = calibrate(conn, pooled=(), overrides=dem_options, eq7_source=source).calibration.version
        rows = ladder(conn, a.dem_run, dem_options)
        costs = dem_costs(conn, not a.no_live_dem, a.work)
    print(f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"{platform.machine()}; Eq. 7 of rung (e): A {source['a']:g}, B {source['b']:.4g}, tau {source['tau']:.4g} "
          f"(DEM run {a.dem_run})")
    print()
    print("| set | rung | curve from | calibrated | specimens | mean RMSE %Gmm | median ms per curve |")
    print("|---|---|---|---|---:|---:|---:|")
    for r in rows:
        cost = "-" if r["cost_ms"] is None else f"{r['cost_ms']:.3f}"
        print(f"| {r['set']} | {r['rung']} | {r['label']} | {r['calibrated']} | {r['specimens']} | {r['rmse']:.2f} | {cost} |")
    print()
    print("| grains | mould (d) | P kPa | gyrations compared | runs (+ unfinished, cost only) | LAMMPS CPU s per gyration | phi0 | dphi global | dphi core | c of the log form |")
    print("|---:|---:|---:|---:|---|---|---|---|---|---|")
    for c in costs:
        print(f"| {c['grains']} | {c['mould_d']:g} | {c['pressure_kpa']:g} | {c['gyrations']} | {c['runs']} (+{c['unfinished']}) | "
              f"{pm(c['cpu_per_gyration'], 1)} | {pm(c['phi0'])} | {pm(c['dphi'])} | {pm(c['dphi_core'])} | {pm(c['c'], 5)} |")


if __name__ == "__main__":
    main()
