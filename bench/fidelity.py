"""The speed/accuracy ladder of labtool's compaction curves, scored on mixes the rung was not
fitted to (docs/fidelity.md).

Held out, on the validation corpus of bench/validation.py (the 3 FHWA PITC mixes' 9
per-gyration logs and the 14 KYTC design summaries; KYTC is read from ../shared/data only,
and the held-out part is skipped, saying so, without it): leave-one-mix-out over the 17
mixes, and calibrated on the FHWA mixes predicting the KYTC designs. The rungs differ in
where Eq. 7's A, B, tau come from and in what is fitted:
  paper, nothing fitted: the paper's A, B, tau and the model's shipped defaults, phi0 =
      DEFAULT_PHI0 (what `labtool predict` gives without a calibration);
  calibrated: the paper's Eq. 7 held, the terminal reading's five pooled numbers fitted on
      the training mixes (`labtool calibrate`; bench/validation.py's model row);
  DEM RUN (log form): Eq. 7 from each shipped run of sample_data/dem/periodic and
      sample_data/dem/factors as `calibrate --eq7-from-dem RUN` takes it (the log form), the
      rest fitted the same way;
  DEM RUN (Knight free): the run's free Knight fit (A, B, tau), the rest fitted; then each
      end of its 95 % intervals in turn, the others at the estimate;
beside the best baseline of bench/validation.py on the same split (trained on the same
mixes, the same phi0 relation). Errors are predicted - measured %Gmm: KYTC at its three
design levels (Nini 7 / Ndes 65 / Nmax 105), FHWA at every logged gyration N = 1..50.
Cost per rung: the DEM run's LAMMPS CPU s (its run file), the calibration (fit and held-out
band on all 17 mixes, as `labtool calibrate` does) and one `predict_curve`.

The log form's leave-one-mix-out band is not computed (its calibration is 7-16 times slower;
the band needs 16 more calibrations in each fold); its FHWA -> KYTC band is. About 4 minutes
per DEM run on the shared machine.

--in-sample prints, instead, the earlier in-sample ladder: rungs (a)-(e) on the paper's
synthetic mixes and the FHWA curves, each fitted on the curves it is scored on, and the
mould sweep's DEM cost per gyration (--live-dem adds three live 300-grain LAMMPS runs).

Run: nice .venv/bin/python bench/fidelity.py [--dem RUN.json ...]
     nice .venv/bin/python bench/fidelity.py --in-sample [--dem-run NAME] [--live-dem]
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
sys.path.insert(0, str(ROOT / "bench"))

from labtool.calibration import predict_mix  # noqa: E402
from labtool.calibration.calibrate import Settings, calibrate, fit_calibration, with_skill  # noqa: E402
from labtool.dem.eq7 import POOL_WITH_DEM, eq7_from_run  # noqa: E402
from labtool.dem.store import import_run_files, load_run  # noqa: E402
from labtool.model import (DEFAULT_PHI0, ModelInputError, ModelOptions, parse_option_assignments,  # noqa: E402
                           predict_curve)
from labtool.model.params import option_assignments  # noqa: E402
from labtool.store.db import connect  # noqa: E402
from labtool.store.imports import import_files  # noqa: E402
from labtool.store.queries import load_curves, load_mix, mix_ids  # noqa: E402
from validation import DATA, METHODS, corpus_specimens, corpus_store, predictions, source  # noqa: E402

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
                o = parse_option_assignments(extra, base=opts) if extra else opts
                for mix, n, pct, phi0 in items:
                    if calibrated:  # a named version: without one predict_mix takes the active calibration
                        pred = predict_mix(conn, mix.id, n.tolist(), phi0=phi0, overrides=[f"vp_method={method}", *extra],
                                           calibration_version=CAL["dem" if key == "e" else "paper"]).prediction
                    else:
                        pred = predict_curve(mix, n.tolist(), o, phi0=phi0, phi0_source="specimen")
                    errs.append(rmse(pred.pct_gmm, pct))
                    if not calibrated:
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


# ---- held out, on the validation corpus ---------------------------------------------------------

DEM_RUNS = sorted((ROOT / "sample_data" / "dem" / "periodic").glob("*.json")) + sorted(
    (ROOT / "sample_data" / "dem" / "factors").glob("*.json"))
"""The periodic-scene runs the held-out ladder takes Eq. 7 from: whatever files are there."""
PAPER_EQ7 = {"rp_a": ModelOptions().rp_a, "rp_b": ModelOptions().rp_b, "rp_tau": ModelOptions().rp_tau}
EQ7_NAMES = {"a": "rp_a", "b": "rp_b", "tau": "rp_tau"}


def prepared(db: Path, eq7: dict, say: bool = False):
    """(specimens, options) of the store ``db`` with Eq. 7's rp_a, rp_b, rp_tau from ``eq7``."""
    options = ModelOptions().with_overrides(**eq7)
    return corpus_specimens(db, options, say_skipped=say), options


def heldout(specimens, options, settings, *, band: bool, lomo_band: bool | None = None) -> dict:
    """{"lomo": results, "transfer": results} as bench/validation.py's ``predictions`` gives
    them: leave-one-mix-out over every mix, and calibrated on FHWA predicting KYTC; with the
    95 % band if ``band`` (``lomo_band`` False: on the transfer split only; the band of each
    of the 17 folds costs 16 more calibrations)."""
    lomo_band = band if lomo_band is None else lomo_band
    fhwa = [s for s in specimens if source(s) == "FHWA"]
    kytc = [s for s in specimens if source(s) == "KYTC"]
    lomo = []
    for m in sorted({s.mix_id for s in specimens}):
        train = [s for s in specimens if s.mix_id != m]
        lomo += predictions(train, [s for s in specimens if s.mix_id == m], options, settings, band=lomo_band)[1]
    return {"lomo": lomo, "transfer": predictions(fhwa, kytc, options, settings, band=band)[1]}


def uncalibrated(specimens, options) -> dict:
    """The same splits for the model with nothing fitted: every specimen from its design alone,
    phi0 = DEFAULT_PHI0 (a rung with no training data is held out on every split)."""
    res, refused = [], []
    for s in specimens:
        try:
            pred = predict_curve(s.mix, s.n.tolist(), options, phi0=DEFAULT_PHI0, phi0_source="DEFAULT_PHI0")
        except ModelInputError as exc:  # e.g. the Table 1 tau_rp parabola gives tau_rp <= 0 at this r50
            refused.append(f"{s.mix_id}: {exc}")
            continue
        res.append((s, {"model": pred.pct_gmm}, None))
    for why in refused:
        print(f"  paper, nothing fitted: no curve for {why}")
    return {"lomo": res, "transfer": [r for r in res if source(r[0]) == "KYTC"]}


SPLITS = (("lomo", "KYTC"), ("lomo", "FHWA"), ("transfer", "KYTC"))
"""The scored cells: leave-one-mix-out on the KYTC designs and on the FHWA logs, and FHWA -> KYTC."""


def cell(results, method: str, group: str) -> dict:
    """RMSE and mean bias (predicted - measured, %Gmm) of ``method`` over the ``group``
    specimens' points, the KYTC ones also per level, and the 95 % band's coverage."""
    rows = [(s, row, h) for s, row, h in results if source(s) == group]
    err = [row[method] - 100 * s.phi for s, row, _ in rows]
    flat = np.concatenate(err)
    out = {"rmse": float(np.sqrt(np.mean(flat ** 2))), "bias": float(flat.mean()), "points": int(flat.size),
           "levels": None, "inside": None}
    if group == "KYTC":
        e = np.array(err)  # every design has the same three levels
        out["levels"] = np.sqrt(np.mean(e ** 2, axis=0)).tolist()
    halves = [(e, h) for e, (_, _, h) in zip(err, rows) if h is not None]
    if method == "model" and halves:
        inside = np.concatenate([np.abs(e) <= h for e, h in halves])
        out["inside"] = (int(inside.sum()), int(inside.size))
    return out


def scores(results: dict, method: str = "model") -> dict:
    return {f"{split} {group}": cell(results[split], method, group) for split, group in SPLITS}


def best_baseline(results: dict) -> dict:
    """Per cell, the bench/validation.py baseline with the lowest RMSE there (its name kept)."""
    out = {}
    for split, group in SPLITS:
        cells = {m: cell(results[split], m, group) for m in METHODS if m != "model"}
        name = min(cells, key=lambda m: cells[m]["rmse"])
        out[f"{split} {group}"] = {**cells[name], "name": name}
    return out


def calibration_seconds(specimens, options, settings, repeat: int = 3) -> float:
    """Median wall time of one calibration on all the mixes with its held-out band [s]."""
    def once():
        with_skill(fit_calibration(specimens, options, settings), specimens, options, settings)
    return timed(once, repeat=repeat)[1]


def curve_ms(specimens, options) -> float:
    """Median time of one ``predict_curve`` of a specimen's gyrations [ms]."""
    costs = []
    for s in specimens:
        try:
            costs.append(timed(lambda: predict_curve(s.mix, s.n.tolist(), options, phi0=DEFAULT_PHI0,
                                                     phi0_source="DEFAULT_PHI0"), repeat=3)[1])
        except ModelInputError:
            continue  # a mix the options cannot predict (uncalibrated tau_rp <= 0) is not timed
    return 1e3 * statistics.median(costs)


def knight_ends(fit: dict) -> list[tuple[str, dict]]:
    """(label, Eq. 7 options) at each end of the free Knight fit's 95 % intervals in turn, the
    other two at the estimate; a parameter at its bound (no interval) or an end outside the
    option's range (A <= 0) is left out."""
    base = {EQ7_NAMES[k]: fit[k] for k in EQ7_NAMES}
    out = []
    for k, opt in EQ7_NAMES.items():
        for end, value in zip(("low", "high"), fit.get(f"{k}_ci") or ()):
            if value > 0:
                out.append((f"{k} {end} {value:.4g}", {**base, opt: value}))
    return out


def dem_rungs(conn, paths: list[Path]) -> list[dict]:
    """One entry per DEM run: its Eq. 7 options (log form, as `--eq7-from-dem`; the free Knight
    fit and its interval ends), its source record and its cost."""
    ids = import_run_files(conn, paths)
    out = []
    for run_id in ids:
        rec = load_run(conn, run_id)
        log_options, src = eq7_from_run(conn, run_id)
        kf = rec["fit"]["global"]["knight_free"]
        s = rec["settings"]
        out.append({"run": run_id, "log": log_options, "source": src, "knight": kf,
                    "knight_options": {EQ7_NAMES[k]: kf[k] for k in EQ7_NAMES},
                    "ends": knight_ends(kf), "cpu_s": rec["rows"][-1]["cpu_s"], "gyrations": s["gyrations"],
                    "what": f"{s['grains']} grains, {s['gyrations']} gyr, {s['angle_deg']:g}°, mu {s['friction']:g}"})
    return out


def eq7_text(o: dict) -> str:
    return f"{o['rp_a']:.4g} / {o['rp_b']:.4g} / {o['rp_tau']:.4g}"


def heldout_ladder(dem_paths: list[Path]) -> int:
    if not (DATA / "kytc-bt3" / "mixes.csv").exists() or not (DATA / "fhwa-pitc" / "Data.xlsx").exists():
        print(f"fidelity (held out): skipped: the real data folder {DATA} is not here (it sits beside the "
              "checkout in the project's steering folder)")
        return 0
    import platform

    import scipy

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        db = corpus_store(Path(tmp))
        with connect(db) as conn:
            runs = dem_rungs(conn, dem_paths)

        rungs, ends = [], []
        specimens, options = prepared(db, PAPER_EQ7, say=True)
        rungs.append({"rung": "paper, nothing fitted", "eq7": PAPER_EQ7, "dem_cpu_s": None, "cal_s": None,
                      "ms": curve_ms(specimens, options), "scores": scores(uncalibrated(specimens, options))})
        settings = Settings()
        paper = heldout(specimens, options, settings, band=True)
        rungs.append({"rung": "calibrated (paper's Eq. 7 held)", "eq7": PAPER_EQ7, "dem_cpu_s": None,
                      "cal_s": calibration_seconds(specimens, options, settings),
                      "ms": curve_ms(specimens, options), "scores": scores(paper)})
        baseline = best_baseline(paper)
        for r in runs:
            dem_settings = Settings(pooled=POOL_WITH_DEM, eq7_source=r["source"])
            # the log form's calibration is about 20 times slower than the others' (its
            # rearrangement share stays near 0, so progress_weight and tau_rp are hardly
            # determined): its leave-one-mix-out band (289 calibrations) is not computed
            for label, eq7, lomo_band in ((f"DEM {r['run']} (log form)", r["log"], False),
                                          (f"DEM {r['run']} (Knight free)", r["knight_options"], True)):
                specimens, options = prepared(db, eq7)
                rungs.append({"rung": label, "eq7": eq7, "dem_cpu_s": r["cpu_s"],
                              "cal_s": calibration_seconds(specimens, options, dem_settings, repeat=1),
                              "ms": curve_ms(specimens, options),
                              "scores": scores(heldout(specimens, options, dem_settings, band=True,
                                                       lomo_band=lomo_band))})
            knight = rungs[-1]["scores"]
            for label, eq7 in r["ends"]:
                specimens, options = prepared(db, eq7)
                ends.append({"run": r["run"], "end": label, "eq7": eq7, "knight": knight,
                             "scores": scores(heldout(specimens, options, dem_settings, band=False))})

    keys = [f"{split} {group}" for split, group in SPLITS]

    def mean_rmse(sc):
        return statistics.mean(sc[k]["rmse"] for k in keys)

    rungs.sort(key=lambda r: mean_rmse(r["scores"]))
    print(f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, {platform.machine()}; "
          f"{len(runs)} DEM runs; held-out ladder in {time.perf_counter() - t0:.0f} s")
    print("\nHeld out, RMSE / mean bias (predicted - measured) %Gmm; rungs in order of the mean of the three RMSEs")
    print("| rank | rung | Eq. 7 A / B / tau | leave-one-mix-out: 14 KYTC designs (42 points) | "
          "leave-one-mix-out: 9 FHWA logs (450 points) | FHWA -> KYTC (42 points) | mean RMSE | 95 % band holds |")
    print("|---:|---|---|---|---|---|---:|---|")

    points = {keys[0]: 42, keys[1]: 450, keys[2]: 42}

    def rb(c, key):
        short = "" if c["points"] == points[key] else f" ({c['points']} points)"
        return f"{c['rmse']:.2f} / {c['bias']:+.2f}{short}"

    def held(sc):
        parts = [sc[k]["inside"] for k in keys]
        if all(p is None for p in parts):
            return "no band"
        return " · ".join("-" if p is None else f"{100 * p[0] / p[1]:.0f} %" for p in parts)

    for k, r in enumerate(rungs, 1):
        sc = r["scores"]
        print(f"| {k} | {r['rung']} | {eq7_text(r['eq7'])} | {rb(sc[keys[0]], keys[0])} | {rb(sc[keys[1]], keys[1])} | "
              f"{rb(sc[keys[2]], keys[2])} | {mean_rmse(sc):.2f} | {held(sc)} |")
    names = " · ".join(baseline[k]["name"] for k in keys)
    print(f"| - | best baseline ({names}) | - | {rb(baseline[keys[0]], keys[0])} | {rb(baseline[keys[1]], keys[1])} | "
          f"{rb(baseline[keys[2]], keys[2])} | {mean_rmse(baseline):.2f} | no band |")

    print("\nThe KYTC designs by level: RMSE %Gmm at Nini 7 / Ndes 65 / Nmax 105")
    print("| rung | leave-one-mix-out | FHWA -> KYTC |")
    print("|---|---|---|")
    for r in rungs + [{"rung": "best baseline", "scores": baseline}]:
        sc = r["scores"]
        print(f"| {r['rung']} | " + " | ".join(" / ".join(f"{v:.2f}" for v in sc[k]["levels"])
                                           for k in (keys[0], keys[2])) + " |")

    print("\nCost per rung (this shared 2-core machine)")
    print("| rung | DEM: LAMMPS CPU s of the run | calibration s (fit + held-out band, 17 mixes) | ms per curve |")
    print("|---|---:|---:|---:|")
    for r in rungs:
        dem = "-" if r["dem_cpu_s"] is None else f"{r['dem_cpu_s']:,.0f}"
        cal = "-" if r["cal_s"] is None else f"{r['cal_s']:.2f}"
        print(f"| {r['rung']} | {dem} | {cal} | {r['ms']:.2f} |")

    print("\nThe DEM runs' free Knight fits and the held-out error at each end of their 95 % intervals "
          "(one at a time, the others at the estimate; no band): mean RMSE %Gmm and its change from the estimate")
    print("| run | scene | A | B | tau | identified? | at the interval end | Eq. 7 A / B / tau | "
          "LOMO KYTC | LOMO FHWA | FHWA -> KYTC | mean RMSE (change) |")
    print("|---|---|---|---|---|---|---|---|---:|---:|---:|---|")

    def ci(kf, k):
        v = kf.get(f"{k}_ci")
        return f"{kf[k]:.4g}" + ("" if v is None else f" [{v[0]:.4g}, {v[1]:.4g}]") + (
            " (bound)" if k in kf.get("at_bound", []) else "")

    for r in runs:
        kf = r["knight"]
        mine = [e for e in ends if e["run"] == r["run"]] or [None]
        for e in mine:
            lead = f"| {r['run']} | {r['what']} | {ci(kf, 'a')} | {ci(kf, 'b')} | {ci(kf, 'tau')} | " \
                   f"{'yes' if kf['identifiable'] else 'no'} |"
            if e is None:
                print(lead + " no interval | - | - | - | - | - |")
                continue
            sc = e["scores"]
            print(lead + f" {e['end']} | {eq7_text(e['eq7'])} | " + " | ".join(f"{sc[k]['rmse']:.2f}" for k in keys)
                  + f" | {mean_rmse(sc):.2f} ({mean_rmse(sc) - mean_rmse(e['knight']):+.3f}) |")
    return 0


def in_sample(a) -> None:
    import platform

    import scipy

    with tempfile.TemporaryDirectory() as tmp:
        conn = connect(Path(tmp) / "bench.db")
        import_files(conn, list(SETS.values()))
        import_run_files(conn, sorted(a.sweep.glob("*.json")))
        eq7, source = eq7_from_run(conn, a.dem_run)
        dem_options = option_assignments(eq7)
        CAL["paper"] = calibrate(conn).calibration.version
        CAL["dem"] = calibrate(conn, pooled=(), overrides=dem_options, eq7_source=source).calibration.version
        rows = ladder(conn, a.dem_run, dem_options)
        costs = dem_costs(conn, a.live_dem, a.work)
    print(f"In sample. Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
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


def main() -> int:
    ap = argparse.ArgumentParser(description="speed/accuracy ladder, held out on the validation corpus")
    ap.add_argument("--dem", type=Path, nargs="*", default=DEM_RUNS,
                    help="DEM run files whose Eq. 7 the held-out ladder uses (default: sample_data/dem/periodic "
                         "and sample_data/dem/factors)")
    ap.add_argument("--in-sample", action="store_true",
                    help="the earlier in-sample ladder and the mould sweep's cost instead of the held-out ladder")
    ap.add_argument("--dem-run", default="sweep-700g-600kPa-s1", help="in sample: the mould run rung (e) uses")
    ap.add_argument("--sweep", type=Path, default=SWEEP, help="in sample: folder of mould-scene run files")
    ap.add_argument("--live-dem", action="store_true", help="in sample: add three live 300-grain LAMMPS runs")
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "dem-sweep.db.dem",
                    help="in sample: folder of the mould sweep's unfinished runs (their cost so far is included)")
    a = ap.parse_args()
    if a.in_sample:
        in_sample(a)
        return 0
    return heldout_ladder(list(a.dem))


if __name__ == "__main__":
    raise SystemExit(main())
