"""Lots and sublots, percent within limits and pay factors (docs/qc.md, "Lots, percent within
limits and pay factors").

Quality-level analysis by the standard-deviation method (AASHTO R 9): a lot's n test results
(one per sublot: the mean of the sublot's specimens; or one per specimen when the lot names no
sublots) have mean x̄ and sample standard deviation s; for each specification limit

    Q_L = (x̄ − LSL) / s,    Q_U = (USL − x̄) / s,

and the percent of the lot within that limit is the minimum-variance unbiased estimate for a
normal population, the beta-distribution form from which the standard PWL tables are built:

    PWL = 100 · I_x(n/2 − 1, n/2 − 1),    x = clip(1/2 + Q·√n / (2(n − 1)), 0, 1),

I the regularized incomplete beta function. With both limits PWL = PWL_U + PWL_L − 100.
Closed forms for hand checks: n = 4 gives I_x(1, 1) = x; n = 5 gives
I_x(3/2, 3/2) = (2θ − sin(4θ)/2)/π with θ = asin(√x). n must be at least 3.

The pay factor of a characteristic is read from the criteria set's ``[[pay_factor]]`` rows
(``pwl_min``, ``factor``): the factor of the row with the highest ``pwl_min`` at or below the PWL.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

from labtool.importers.vocabulary import lot_of

PWL_QUANTITIES = ("va", "pct_gmm_nini", "pct_gmm_ndes", "gmb", "vma")
"""The specimen quantities analysed per lot (Gmm is a Rice test's, not a specimen's)."""


def specimen_lot(metadata: str | dict, bench_lot: str | None, bench_sublot: str | None) -> tuple[str | None, str | None]:
    """(lot, sublot) of a specimen: its log's Lot and Sublot rows, else its Gmb bench sheet's
    (the import refuses the two when they disagree)."""
    lot, sublot = lot_of(metadata)
    return (lot if lot is not None else bench_lot, sublot if sublot is not None else bench_sublot)


def pwl_one_side(q: float, n: int) -> float:
    """Percent within one limit, %, of a lot of ``n`` ≥ 3 results with quality index ``q``.

    Raises
    ------
    ValueError
        n < 3 (the estimate needs n − 2 > 0 degrees of freedom).
    """
    from scipy.special import betainc

    if n < 3:
        raise ValueError(f"PWL needs at least 3 results; got {n}")
    x = min(1.0, max(0.0, 0.5 + q * math.sqrt(n) / (2.0 * (n - 1))))
    a = n / 2.0 - 1.0
    return 100.0 * float(betainc(a, a, x))


def quality_level(values: list[float], low: float | None, high: float | None) -> dict:
    """Q_L, Q_U, PWL_L, PWL_U and PWL, % of ``values`` (one per sublot) against the limits
    (either may be None); PWL None when fewer than 3 values, no limit, or s = 0."""
    n = len(values)
    mean = statistics.fmean(values) if values else None
    s = statistics.stdev(values) if n > 1 else None
    out: dict[str, float | None] = {
        "n": n, "mean": mean, "sd": s, "lsl": low, "usl": high,
        "q_lower": None, "q_upper": None, "pwl_lower": None, "pwl_upper": None, "pwl": None}
    if n < 3 or mean is None or not s or (low is None and high is None):
        return out
    if low is not None:
        out["q_lower"] = q_lower = (mean - low) / s
        out["pwl_lower"] = pwl_one_side(q_lower, n)
    if high is not None:
        out["q_upper"] = q_upper = (high - mean) / s
        out["pwl_upper"] = pwl_one_side(q_upper, n)
    out["pwl"] = (out["pwl_lower"] if out["pwl_lower"] is not None else 100.0) \
        + (out["pwl_upper"] if out["pwl_upper"] is not None else 100.0) - 100.0
    return out


def pay_table(crit) -> tuple[list[tuple[float, float]], dict]:
    """The set's ``[[pay_factor]]`` rows as (pwl_min, factor), highest first, and the
    ``[pay]`` table's ``confirmed`` and ``note``.

    Raises
    ------
    ValueError
        A row without numbers (the message names the set and the row).
    """
    rows = []
    for i, row in enumerate(crit.data.get("pay_factor", [])):
        pwl_min, factor = row.get("pwl_min"), row.get("factor")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (pwl_min, factor)):
            raise ValueError(f"{crit.path}: [[pay_factor]] row {i + 1}: expected numbers pwl_min (%) and factor")
        rows.append((float(pwl_min), float(factor)))
    info = crit.data.get("pay", {})
    return sorted(rows, reverse=True), {"confirmed": bool(info.get("confirmed", True)), "note": info.get("note")}


def pay_factor(pwl: float | None, table: list[tuple[float, float]]) -> float | None:
    """The factor of the first row (highest ``pwl_min`` first) whose ``pwl_min`` ≤ ``pwl``."""
    if pwl is None:
        return None
    return next((factor for pwl_min, factor in table if pwl >= pwl_min - 1e-9), None)


def lot_results(points: list[dict], limits: dict, table: list[tuple[float, float]], samples: Sequence[dict] = (),
                sample_keys: tuple[str, ...] = ()) -> list[dict]:
    """Per lot (points or production samples carrying ``lot``, in order of first
    appearance): its sublots, and per quantity of PWL_QUANTITIES (the specimens') and
    ``sample_keys`` (the samples') the quality level of its sublot means and the pay factor."""
    lots: dict[str, dict[str, list[dict]]] = {}
    for kind, items in (("specimens", points), ("samples", samples)):
        for p in items:
            if p.get("lot") is not None:
                lots.setdefault(p["lot"], {"specimens": [], "samples": []})[kind].append(p)
    out = []
    for lot, parts in lots.items():
        grouped = {kind: _by_sublot(items) for kind, items in parts.items()}
        quantities = []
        for kind, keys in (("specimens", PWL_QUANTITIES), ("samples", sample_keys)):
            for key in keys:
                lim = limits.get(key)
                values = [statistics.fmean(v) for v in ([p[key] for p in g if p[key] is not None]
                                                        for g in grouped[kind].values()) if v]
                level = quality_level(values, lim.low if lim else None, lim.high if lim else None)
                quantities.append({"key": key, **level, "pay_factor": pay_factor(level["pwl"], table)})
        names = list(dict.fromkeys([*grouped["specimens"], *grouped["samples"]]))
        both = parts["specimens"] + parts["samples"]
        out.append({"lot": lot, "n_specimens": len(parts["specimens"]), "n_samples": len(parts["samples"]),
                    "first_date": min(p["date"] for p in both), "last_date": max(p["date"] for p in both),
                    "sublots": [{"sublot": name, "specimens": [p["specimen"] for p in grouped["specimens"].get(name, [])],
                                 "samples": [p["specimen"] for p in grouped["samples"].get(name, [])]} for name in names],
                    "quantities": quantities})
    return out


def _by_sublot(points: list[dict]) -> dict[str, list[dict]]:
    """The points by sublot (a point without one is its own group)."""
    groups: dict[str, list[dict]] = {}
    for p in points:
        groups.setdefault(p["sublot"] if p.get("sublot") is not None else p["specimen"], []).append(p)
    return groups
