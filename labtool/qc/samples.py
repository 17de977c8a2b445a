"""Production samples: binder content and gradation per sample, charted against the JMF
(docs/qc.md, "Binder content and gradation").

A sample's binder content is the ignition-oven result corrected by the oven's calibration
factor for the mix (AASHTO T 308): P_b = P_b,measured − C_F, % by mass of mix. The store
keeps both raw values; the corrected one is computed here. % passing is charted on the
control sieves: the set's ``[production] control_sieves_mm`` (default CONTROL_SIEVES_MM) and
every sieve a ``[[tolerance]]`` row names.
"""

from __future__ import annotations

import sqlite3

from labtool.qc.tolerances import BINDER_KEY, passing_key, sample_quantities, tolerance_sieves
from labtool.records import natural_sorted

CONTROL_SIEVES_MM = (4.75, 2.36, 0.075)
"""Sieves charted when the criteria set names none: the fine-aggregate control sieves
production specifications commonly hold to the JMF."""


def corrected_binder_pct(measured_pct: float | None, factor_pct: float | None) -> float | None:
    """Binder content corrected by the ignition oven's calibration factor (AASHTO T 308),
    % by mass of mix: measured − factor (None without a measurement)."""
    if measured_pct is None or factor_pct is None:
        return None
    return measured_pct - factor_pct


def control_sieves(crit) -> list[float]:
    """The charted sieves (mm), coarsest first.

    Raises
    ------
    ValueError
        ``[production] control_sieves_mm`` is not a list of sizes in mm.
    """
    given = (crit.data.get("production", {}) if crit is not None else {}).get("control_sieves_mm", CONTROL_SIEVES_MM)
    if not isinstance(given, (list, tuple)) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in given):
        raise ValueError(f"{crit.path}: [production] control_sieves_mm {given!r}; expected a list of sieve openings "
                         "in mm, e.g. [4.75, 2.36, 0.075]")
    sizes = {float(x) for x in given} | set(tolerance_sieves(crit) if crit is not None else [])
    return sorted(sizes, reverse=True)


def sample_points(conn: sqlite3.Connection, mix_id: str, sieves_mm: list[float], date_from: str | None = None,
                  date_to: str | None = None) -> list[dict]:
    """One point per production sample of the mix sampled in ``date_from``..``date_to``
    (inclusive), in (date, sample) order: ``specimen`` (the sample id, as the charts name
    points), ``date``, ``lot``, ``sublot``, the raw ``binder_measured_pct`` and
    ``calibration_factor_pct``, the corrected ``binder_content`` and ``passing_<mm>`` of each
    control sieve (None where not tested)."""
    # only the bounds given: a bare "? IS NULL" has no type PostgreSQL can infer
    bounds = [(op, day) for op, day in ((">=", date_from), ("<=", date_to)) if day is not None]
    rows = conn.execute(
        "SELECT * FROM production_samples WHERE mix_id = ? AND sampled_on IS NOT NULL"
        + "".join(f" AND sampled_on {op} ?" for op, _ in bounds), (mix_id, *(day for _, day in bounds))).fetchall()
    passing: dict[str, dict[float, float]] = {}
    for sample, size, pct in conn.execute(
            "SELECT sample, sieve_mm, pct_passing FROM production_sieves WHERE mix_id = ?", (mix_id,)):
        passing.setdefault(sample, {})[size] = pct
    out = []
    for r in natural_sorted(rows, key=lambda r: (r["sampled_on"], r["sample"])):
        mine = passing.get(r["sample"], {})
        point = {"specimen": r["sample"], "date": r["sampled_on"], "lot": r["lot"], "sublot": r["sublot"],
                 "binder_measured_pct": r["binder_measured_pct"], "calibration_factor_pct": r["calibration_factor_pct"],
                 BINDER_KEY: corrected_binder_pct(r["binder_measured_pct"], r["calibration_factor_pct"])}
        for size in sieves_mm:
            point[passing_key(size)] = next((p for s, p in mine.items() if abs(s - size) < 1e-9), None)
        out.append(point)
    return out


def has_samples(conn: sqlite3.Connection, mix_id: str) -> bool:
    """Whether the store holds a production sample of the mix."""
    return conn.execute("SELECT 1 FROM production_samples WHERE mix_id = ? LIMIT 1", (mix_id,)).fetchone() is not None


def sample_keys(conn: sqlite3.Connection, mix_id: str, crit) -> tuple[tuple[str, str, str, int], ...]:
    """The sample quantities charted for the mix: none when it has no production sample."""
    return sample_quantities(control_sieves(crit)) if has_samples(conn, mix_id) else ()
