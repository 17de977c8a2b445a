#!/usr/bin/env python3
"""Which inputs of the DEM factor sweep move Eq. 7's coefficients beyond seed scatter
(docs/dem.md, "The factor sweep").

Reads the run files of ``scripts/dem_sweep.py --plan factors`` (``factors-CASE-sSEED.json``,
as ``labtool dem show RUN --json`` writes them) and prints two tables:

1. per run: phi0, the gain dphi over the run, the log-form fit of Eq. 7
   (dphi = c·ln(1 + t*/tau)) globally and in the core, and the cost;
2. per case against the base, paired by seed (the cases of one seed start from the same
   packing wherever their preparation is the same): the mean difference over the seeds,
   its standard error from the seed-to-seed scatter of the differences pooled over all
   cases, Student's t and the two-sided p on the pooled degrees of freedom (one per case
   with both seeds). A difference is beyond seed scatter when Holm's step-down test over
   the cases of one quantity keeps it at a family-wise 5 % (p < 0.05 alone is also shown).

    .venv/bin/python bench/dem_factors.py [sample_data/dem/factors]
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
NAME = re.compile(r"^factors-(?P<case>.+)-s(?P<seed>\d+)$")
# the quantities compared: (label, how to read it from a run file)
QUANTITIES = {
    "phi0": lambda r: r["phi"][0],
    "dphi (global)": lambda r: r["fit"]["global"]["dphi_final"],
    "log-form c (global)": lambda r: r["fit"]["global"]["log"]["c"],
    "log-form tau (global)": lambda r: r["fit"]["global"]["log"]["tau"],
    "dphi (core)": lambda r: r["fit"]["core"]["dphi_final"],
}


def paired_effects(values: dict[str, dict[int, float]], base: str = "base") -> list[dict]:
    """Each case's difference from ``base``, paired by seed.

    ``values[case][seed]`` is one quantity. For case L and seed s, d_Ls = x_Ls - x_base,s.
    The scatter of a difference about its case mean is pooled over the cases that have two
    or more seeds: s² = Σ_L Σ_s (d_Ls - d̄_L)² / Σ_L (n_L - 1). The standard error of d̄_L is
    s/√n_L, t = d̄_L / SE on the pooled degrees of freedom. Returns one dict per case with
    keys case, seeds, mean, se, t, dof, p (se, t, p None when no case has two seeds)."""
    diffs: dict[str, list[float]] = {}
    for case, by_seed in values.items():
        if case == base:
            continue
        d = [by_seed[s] - values[base][s] for s in sorted(by_seed) if s in values.get(base, {})]
        if d:
            diffs[case] = d
    # a case equal to the base at every seed is so by construction (e.g. phi0 of a case that
    # changes nothing before gyration starts): it says nothing about the scatter
    scattered = {case: d for case, d in diffs.items() if any(x != 0.0 for x in d)}
    ss = sum(sum((x - sum(d) / len(d)) ** 2 for x in d) for d in scattered.values())
    dof = sum(len(d) - 1 for d in scattered.values())
    s = math.sqrt(ss / dof) if dof > 0 else None
    out = []
    for case, d in diffs.items():
        mean = sum(d) / len(d)
        same = case not in scattered
        se = s / math.sqrt(len(d)) if s is not None and not same else None
        t = mean / se if se else None
        p = float(2 * stats.t.sf(abs(t), dof)) if t is not None else None
        out.append({"case": case, "seeds": len(d), "mean": mean, "se": se, "t": t, "dof": dof, "p": p, "same": same})
    return out


def holm(ps: list[float | None], alpha: float = 0.05) -> list[bool]:
    """Holm's step-down test over one family of p values: which are beyond chance at
    family-wise level ``alpha`` (None: not tested, never beyond)."""
    order = sorted((p, i) for i, p in enumerate(ps) if p is not None)
    beyond = [False] * len(ps)
    for rank, (p, i) in enumerate(order):
        if p > alpha / (len(order) - rank):
            break
        beyond[i] = True
    return beyond


def load(folder: Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = {}
    for path in sorted(folder.glob("factors-*.json")):
        rec = json.loads(path.read_text())
        m = NAME.match(rec["run"])
        if m is None:
            raise SystemExit(f"{path}: run name {rec['run']!r} is not factors-CASE-sSEED")
        runs.setdefault(m["case"], {})[int(m["seed"])] = rec
    if "base" not in runs:
        raise SystemExit(f"{folder}: no factors-base-s*.json run, nothing to compare against")
    return runs


def fit_text(fit: dict, key: str) -> str:
    status = fit["status"]
    return f"{fit[key]:.4f}" + ("" if status == "fitted" else f" ({status})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", nargs="?", type=Path, default=ROOT / "sample_data" / "dem" / "factors")
    a = ap.parse_args()
    runs = load(a.folder)
    print(f"{sum(len(v) for v in runs.values())} runs in {a.folder}\n")
    print("| run | grains | gyrations | phi0 | dphi | log c | log tau | core dphi | core log c | CPU s per gyration |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for case in runs:
        for seed, r in sorted(runs[case].items()):
            g, c = r["fit"]["global"], r["fit"]["core"]
            print(f"| {r['run']} | {r['settings']['grains']} | {len(r['phi']) - 1} | {r['phi'][0]:.4f} "
                  f"| {g['dphi_final']:.4f} | {fit_text(g['log'], 'c')} | {g['log']['tau']:.0f} "
                  f"| {c['dphi_final']:.4f} | {fit_text(c['log'], 'c')} | {r['cpu_s_per_gyration']:.1f} |")
    print("\nDifference from the base case, paired by seed (pooled seed scatter; p two-sided):\n")
    print("| quantity | case | seeds | mean difference | SE | t | dof | p | p < 0.05 | beyond, Holm over the cases |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|---|")
    for label, read in QUANTITIES.items():
        values = {case: {s: read(r) for s, r in by_seed.items()} for case, by_seed in runs.items()}
        effects = paired_effects(values)
        for e, family in zip(effects, holm([e["p"] for e in effects]), strict=True):
            if e["se"] is None:
                why = "equal to the base by construction" if e["same"] else "no second seed yet"
                print(f"| {label} | {e['case']} | {e['seeds']} | {e['mean']:+.4g} | - | - | - | - | {why} | |")
                continue
            print(f"| {label} | {e['case']} | {e['seeds']} | {e['mean']:+.4g} | {e['se']:.3g} | {e['t']:+.2f} "
                  f"| {e['dof']} | {e['p']:.3f} | {'yes' if e['p'] < 0.05 else 'no'} | {'yes' if family else 'no'} |")


if __name__ == "__main__":
    main()
