#!/usr/bin/env python3
"""How long a DEM run must be for Knight's A to be identified (docs/dem.md).

For a run file (as 'labtool dem show RUN --json' writes it), the free Knight fit (A, B and
tau, labtool.dem.fit.fit_knight_free) on the first N gyrations for growing N: A with its
95 % interval, the half-width as a share of A, corr(A, B). When the whole run does not
identify A (half-width > 30 %), the half-width's trend over the last windows (a power law
in N, fitted on the windows of at least half the run) gives the run length that would; when
it does, whether A holds: every window of the run's last third identifies an A inside the
whole run's interval.

    .venv/bin/python bench/dem_identifiability.py sample_data/dem/periodic/RUN.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from labtool.dem.fit import IDENTIFIABLE_HALF_WIDTH, fit_knight_free, t_star
from labtool.dem.store import reference_radius_m


def windows(n_max: int) -> list[int]:
    out = [n for n in (10, 20, 30, 40, 60, 80, 100, 120, 150, 200, 300, 400, 500, 600, 700, 800, 1000) if n < n_max]
    return out + [n_max]


def needed_length(ts_per_gyration: float, c: float, tau: float, noise: float, a: float, draws: int = 3) -> int | None:
    """Gyrations a run would need for the free fit to identify A (median 95 % half-width <= 30 %
    over ``draws`` noisy copies) if it followed Knight's law with this A and the run's own
    log-form slope c = A·B and tau, with white noise of the run's scatter about its fit; None
    beyond 5,000 gyrations. Real phi(N) noise is serially correlated, so this is a lower bound."""
    from labtool.model.rearrangement import rearrangement_group

    rng = np.random.default_rng(0)
    for n_max in (100, 150, 200, 300, 500, 750, 1000, 1500, 2000, 3000, 5000):
        ts = np.arange(n_max + 1) * ts_per_gyration
        truth = rearrangement_group(ts, a, c / a, tau)
        widths = []
        for _ in range(draws):
            y = truth + rng.normal(0, noise, size=len(ts)) * (ts > 0)
            f = fit_knight_free(ts, y)
            widths.append(f["a_half_width_rel"] if f["identifiable"] else np.inf)
        if np.median(widths) <= IDENTIFIABLE_HALF_WIDTH:
            return n_max
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_file", type=Path)
    ap.add_argument("--series", choices=["global", "core"], default="global")
    a = ap.parse_args()
    rec = json.loads(a.run_file.read_text())
    rows = rec["rows"]
    n = np.array([r["gyration"] for r in rows], dtype=float)
    y = np.array([r["phi" if a.series == "global" else "phi_core"] for r in rows], dtype=float)
    ts = t_star(n, reference_radius_m(rec["settings"]))
    print(f"{rec['run']} ({a.series} phi, {len(rows) - 1} gyrations)")
    print("| first N gyrations | dphi(N) | A | A 95 % CI | half-width / A | B | tau | corr(A, B) |")
    print("|---:|---:|---:|---|---:|---:|---:|---:|")
    trend = []
    late = []  # the fits of the windows of at least two thirds of the run
    for w in windows(int(n[-1])):
        keep = n <= w
        f = fit_knight_free(ts[keep], y[keep] - y[0])
        ci = "-" if f["a_ci"] is None else f"[{f['a_ci'][0]:.4f}, {f['a_ci'][1]:.4f}]"
        hw = "-" if f["a_half_width_rel"] is None else f"{f['a_half_width_rel']:.0%}"
        corr = "-" if f["corr_ab"] is None else f"{f['corr_ab']:+.3f}"
        print(f"| {w} | {y[keep][-1] - y[0]:.4f} | {f['a']:.4f} | {ci} | {hw} | {f['b']:.3g} | {f['tau']:.3g} | "
              f"{corr} |{'' if f['status'] == 'fitted' else ' ' + f['status']}")
        if f["a_half_width_rel"] is not None and w >= n[-1] / 2:
            trend.append((w, f["a_half_width_rel"]))
        if w >= 2 * n[-1] / 3:
            late.append((w, f))
    last = trend[-1][1] if trend else None
    if "a" in f["at_bound"]:
        print(f"A runs to its bound ({f['a']:g}) on the whole run: the run shows no asymptote (Knight's form in its "
              f"log limit, c = A·B = {f['a'] * f['b']:.4f}); A is not identified")
    elif f["status"] != "fitted":
        print(f"Knight's form runs to a bound ({', '.join(f['at_bound'])}) on the whole run: A is not identified "
              f"within it; A {f['a']:.4f} is the asymptote of its limit, its interval conditional on the bound")
    elif last is not None and last <= IDENTIFIABLE_HALF_WIDTH:
        print(f"A identified: half-width {last:.0%} <= {IDENTIFIABLE_HALF_WIDTH:.0%} at N = {int(n[-1])}")
        lo, hi = f["a_ci"]
        moved = [w for w, g in late if not g["identifiable"] or g["a_ci"][1] < lo or g["a_ci"][0] > hi]
        windows_named = ", ".join(str(w) for w, _ in late)
        if moved:
            print(f"  but not held: of the windows of the last third (N = {windows_named}), those ending at "
                  f"{', '.join(map(str, moved))} leave A unidentified or outside this interval; an A that one window "
                  "identifies is not yet evidence of an asymptote")
        else:
            print(f"  and held: every window of the last third (N = {windows_named}) identifies A within this interval")
    elif len(trend) >= 2 and trend[-1][1] < trend[0][1]:
        (w0, h0), (w1, h1) = trend[0], trend[-1]
        slope = math.log(h1 / h0) / math.log(w1 / w0)
        need = w1 * (IDENTIFIABLE_HALF_WIDTH / h1) ** (1 / slope)
        print(f"A not identified: half-width {h1:.0%} at N = {w1} (×{h1 / IDENTIFIABLE_HALF_WIDTH:.1f} the "
              f"{IDENTIFIABLE_HALF_WIDTH:.0%} target); trend N^{slope:.2f} from N = {w0}: about {need:.0f} gyrations needed")
    else:
        print("A not identified, and its half-width does not shrink with N in this run: no run length can be "
              "extrapolated from it")
    if not f["identifiable"]:
        from labtool.dem.fit import PAPER_A, fit_log

        lg = fit_log(ts, y - y[0])
        for a_hyp in (PAPER_A, 2 * PAPER_A):
            need = needed_length(float(ts[1]), lg["c"], lg["tau"], lg["rmse"], a_hyp)
            print(f"if it followed Knight's law with A = {a_hyp:g} (its c {lg['c']:.4f}, tau {lg['tau']:.3g}, scatter "
                  f"{lg['rmse']:.1e}): {'more than 5000' if need is None else f'about {need}'} gyrations would identify A")


if __name__ == "__main__":
    main()
