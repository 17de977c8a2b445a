"""A production mix's results over time: one point per specimen and quantity, in
compaction order, with the control charts and run rules of each quantity.

``production_points`` reads the specimens one at a time (``iter_curves``), so a mix of
thousands of specimens never has all its curves in memory; each point keeps a handful of
numbers. Values are the ones every other command shows: %Gmm at Nini and Ndes, Va and VMA
from ``level_volumetrics`` (the corrected curve, the mix's Gmm), Gmb as measured, and Gmm
from the Rice result that came with the specimen's own log (the importer stores it as
sample ``log <specimen id>``); Rice results imported without a specimen carry no date and
are not charted.
"""

from __future__ import annotations

import sqlite3

from labtool.errors import LabtoolError
from labtool.qc import charts
from labtool.qc.tolerances import QC_QUANTITIES, ToleranceError, quantity_limits
from labtool.store.queries import compaction_date, dated_specimens, iter_curves, load_mix
from labtool.store.status import absorption_by_specimen, exclusions, status_of
from labtool.volumetrics import CriteriaError, load_criteria, mix_properties
from labtool.volumetrics.analysis import level_volumetrics

LOG_SAMPLE_PREFIX = "log "
"""Sample name the importer gives a Gmm found in a specimen's log (``log <specimen id>``)."""


def log_gmm(conn: sqlite3.Connection, mix_id: str) -> dict[str, float]:
    """specimen id -> the Gmm its own log carried."""
    n = len(LOG_SAMPLE_PREFIX)
    return {sample[n:]: gmm for sample, gmm in conn.execute(
        "SELECT sample, gmm FROM gmm_results WHERE mix_id = ? AND substr(sample, 1, ?) = ?",
        (mix_id, n, LOG_SAMPLE_PREFIX))}


def design_gmm(conn: sqlite3.Connection, mix_id: str) -> float | None:
    """Mean of the mix's Rice results that did not come with a specimen's log (the design's);
    all of them when every result came with a log."""
    n = len(LOG_SAMPLE_PREFIX)
    own = conn.execute("SELECT avg(gmm) FROM gmm_results WHERE mix_id = ? AND substr(sample, 1, ?) <> ?",
                       (mix_id, n, LOG_SAMPLE_PREFIX)).fetchone()[0]
    if own is not None:
        return own
    return conn.execute("SELECT avg(gmm) FROM gmm_results WHERE mix_id = ?", (mix_id,)).fetchone()[0]


def point(row, vol: dict, gmm_of_log: float | None) -> dict:
    """One specimen's values of the charted quantities (None where not available)."""
    return {"specimen": row["id"], "date": compaction_date(row["compacted_on"]),
            "va": vol.get("va"), "pct_gmm_nini": vol.get("pct_gmm_nini"), "pct_gmm_ndes": vol.get("pct_gmm_ndes"),
            "gmb": row["gmb"], "gmm": gmm_of_log, "vma": vol.get("vma")}


def load_set(criteria):
    """A criteria set from a loaded set, a name or a TOML path (default AASHTO M 323).

    Parameters
    ----------
    criteria : CriteriaSet or str or None

    Returns
    -------
    CriteriaSet

    Raises
    ------
    labtool.errors.LabtoolError
        The set cannot be found or read.
    """
    try:
        return criteria if hasattr(criteria, "data") else load_criteria(criteria)
    except CriteriaError as exc:
        raise LabtoolError(str(exc)) from None


def production_points(conn: sqlite3.Connection, mix, crit, ndes: int | None = None,
                      date_from: str | None = None, date_to: str | None = None):
    """(points, undated ids, left out): a point per dated specimen of ``mix`` in compaction
    order, with the design-level values of ``level_volumetrics`` (the same numbers
    ``specimen_volumetrics`` gives, without its curve indices). The specimens the mix's means
    leave out (excluded with ``labtool exclude``, or flagged: no measured Gmb, SSD absorption
    above 2 %; ``labtool.store.status``) are not charted, as on the mix sheet: they come back
    in ``left out`` as ``{"id", "kind", "reason", "date"}``."""
    rows, undated = dated_specimens(conn, mix.id, date_from, date_to)
    gmms = log_gmm(conn, mix.id)
    by_id = {r["id"]: r for r in rows}
    levels = crit.levels(mix.traffic_mesal, mix.ndes, ndes)
    excluded = exclusions(conn, mix.id)
    absorption = absorption_by_specimen(conn, mix.id)
    points, left_out = [], []
    for curve in iter_curves(conn, mix.id, [r["id"] for r in rows]):
        status = status_of(curve, excluded, absorption.get(curve.id))
        if status is not None:
            left_out.append({**status, "date": compaction_date(by_id[curve.id]["compacted_on"])})
            continue
        values, _, _ = level_volumetrics(curve, mix, levels)
        points.append(point(by_id[curve.id], values, gmms.get(curve.id)))
    return points, undated, left_out


def quantity_charts(points: list[dict], limits: dict) -> list[dict]:
    """Per quantity: the points that have it, limits, control limits and run-rule flags."""
    out = []
    for key, label, unit, digits in QC_QUANTITIES:
        have = [p for p in points if charts.is_number(p[key])]
        values = [float(p[key]) for p in have]
        ids = [p["specimen"] for p in have]
        lim = limits.get(key)
        control = charts.control_limits(values)
        flags = charts.run_rules(ids, values, control, lim.low if lim else None, lim.high if lim else None)
        for fl in flags:
            fl["dates"] = [have[fl["first"]]["date"], have[fl["last"]]["date"]]
        mr = charts.moving_ranges(values)
        out.append({"key": key, "label": label, "unit": unit, "digits": digits,
                    "limits": lim.to_dict() if lim else None, "control": control,
                    "points": [{"specimen": p["specimen"], "date": p["date"], "value": v, "moving_range": r}
                               for p, v, r in zip(have, values, mr)],
                    "not_available": len(points) - len(have),
                    "out_of_tolerance": sum(1 for fl in flags if fl["rule"] == "beyond tolerance"),
                    "flags": flags})
    return out


def mix_limits(conn, mix, crit, ndes: int | None = None) -> tuple[dict, object]:
    """(limits per quantity, levels) of a mix under ``crit``."""
    levels = crit.levels(mix.traffic_mesal, mix.ndes, ndes)
    values, _, _ = mix_properties(mix)
    try:
        return quantity_limits(crit, mix, levels, values.get("nmas_mm"), design_gmm(conn, mix.id)), levels
    except ToleranceError as exc:
        raise LabtoolError(str(exc)) from None


def qc_charts(conn: sqlite3.Connection, mix_id: str, criteria=None, date_from: str | None = None,
              date_to: str | None = None, ndes: int | None = None) -> dict:
    """Control charts of a production mix: every quantity of QC_QUANTITIES per specimen over
    compaction date (``date_from``..``date_to``, YYYY-MM-DD, inclusive), against the target
    and tolerance limits of the criteria set (``[[tolerance]]`` rows, else its design
    criteria), with the individuals/moving-range control limits and the run-rule flags.
    Specimens the mix's means leave out are listed in ``left_out`` with the reason, not
    charted. JSON-ready."""
    mix = load_mix(conn, mix_id)
    crit = load_set(criteria)
    limits, levels = mix_limits(conn, mix, crit, ndes)
    points, undated, left_out = production_points(conn, mix, crit, ndes, date_from, date_to)
    return {"mix": mix.id, "criteria": crit.describe(), "from": date_from, "to": date_to,
            "nini": levels.nini if levels else None, "ndes": levels.ndes if levels else None,
            "n_specimens": len(points), "first_date": points[0]["date"] if points else None,
            "last_date": points[-1]["date"] if points else None, "undated": undated,
            "left_out": left_out,
            "rules": {"run_length": charts.RUN_LENGTH, "trend_length": charts.TREND_LENGTH,
                      "sigma_limits": charts.SIGMA_LIMITS},
            "quantities": quantity_charts(points, limits)}
