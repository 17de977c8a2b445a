"""A production mix's results over time: one point per specimen and quantity, in
compaction order, with the control charts and run rules of each quantity.

``production_points`` reads the specimens one at a time (``iter_curves``), so a mix of
thousands of specimens never has all its curves in memory; each point keeps a handful of
numbers. %Gmm at Nini and Ndes, Va and VMA come from ``level_volumetrics`` (the corrected
curve) against the specimen's production Gmm (``labtool.store.gmm``: its own Rice, else its
day's, else the nearest earlier day's within the window, else the design's), Gmb as
measured. The Gmm chart has one point per dated Rice test (or per day); Rice results of no
specimen (the design's) carry no date and are not charted. A mix with production samples
adds their corrected binder content and % passing the control sieves, one point per sample
(``labtool.qc.samples``).
"""

from __future__ import annotations

import sqlite3
import statistics

from labtool.errors import InvalidInput
from labtool.qc import charts
from labtool.store.gmm import SpecimenGmm, production_settings, rice_points, rice_tests, specimen_gmms
from labtool.qc.pwl import lot_results, pay_table, specimen_lot
from labtool.qc.samples import sample_keys, sample_points
from labtool.qc.tolerances import QC_KEYS, QC_QUANTITIES, ToleranceError, quantity_limits
from labtool.store.queries import compaction_date, dated_specimens, iter_curves, load_mix
from labtool.store.status import absorption_by_specimen, exclusions, status_of
from labtool.volumetrics import CriteriaError, Levels, load_criteria, mix_properties
from labtool.volumetrics.analysis import level_volumetrics


def design_gmm(conn: sqlite3.Connection, mix_id: str) -> float | None:
    """Mean of the mix's Rice results that belong to no specimen (the design's); all of
    them when every result belongs to a specimen."""
    tests = rice_tests(conn, mix_id)
    design = [t.gmm for t in tests if not t.specimens] or [t.gmm for t in tests]
    return statistics.fmean(design) if design else None


def point(row, vol: dict, gmm: SpecimenGmm, lot: tuple = (None, None)) -> dict:
    """One specimen's values of the charted quantities (None where not available), with the
    production Gmm its %Gmm, Va and VMA were computed against and its (lot, sublot)."""
    return {"specimen": row["id"], "date": compaction_date(row["compacted_on"]),
            "va": vol.get("va"), "pct_gmm_nini": vol.get("pct_gmm_nini"), "pct_gmm_ndes": vol.get("pct_gmm_ndes"),
            "gmb": row["gmb"], "vma": vol.get("vma"), "gmm_used": gmm.gmm, "gmm_source": gmm.kind,
            "gmm_source_text": gmm.source, "lot": lot[0], "sublot": lot[1]}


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
    labtool.errors.InvalidInput
        The set cannot be found or read.
    """
    try:
        return criteria if hasattr(criteria, "data") else load_criteria(criteria)
    except CriteriaError as exc:
        raise InvalidInput(str(exc)) from None


def production_points(conn: sqlite3.Connection, mix, crit, ndes: int | None = None,
                      date_from: str | None = None, date_to: str | None = None):
    """(points, undated ids, left out): a point per dated specimen of ``mix`` in compaction
    order, with the design-level values of ``level_volumetrics`` computed against the
    specimen's production Gmm (``labtool.store.gmm.specimen_gmms``, window from the set's
    ``[production]`` table). The specimens the mix's means leave out (excluded with
    ``labtool exclude``, or flagged: no measured Gmb, SSD absorption above 2 %;
    ``labtool.store.status``) are not charted, as on the mix sheet: they come back in
    ``left out`` as ``{"id", "kind", "reason", "date"}``."""
    rows, undated = dated_specimens(conn, mix.id, date_from, date_to)
    window, _ = settings(crit)
    gmms = specimen_gmms(conn, mix.id, window)
    by_id = {r["id"]: r for r in rows}
    levels = crit.levels(mix.traffic_mesal, mix.ndes, ndes)
    excluded = exclusions(conn, mix.id)
    absorption = absorption_by_specimen(conn, mix.id)
    points, left_out = [], []
    gmm_of = {sid: g.gmm for sid, g in gmms.items()}
    lots = {r[0]: specimen_lot(r[1], r[2], r[3]) for r in conn.execute(
        "SELECT s.id, s.metadata, b.lot, b.sublot FROM specimens s LEFT JOIN gmb_results b ON b.specimen_id = s.id "
        "WHERE s.mix_id = ?", (mix.id,))}
    for curve in iter_curves(conn, mix.id, [r["id"] for r in rows], gmm_of):
        status = status_of(curve, excluded, absorption.get(curve.id))
        if status is not None:
            left_out.append({**status, "date": compaction_date(by_id[curve.id]["compacted_on"])})
            continue
        values, _, _ = level_volumetrics(curve, mix, levels)
        points.append(point(by_id[curve.id], values, gmms[curve.id], lots[curve.id]))
    return points, undated, left_out


def specimen_gmm_rows(points: list[dict]) -> list[dict]:
    """Per charted specimen: the production Gmm it was judged against and its source."""
    return [{"specimen": p["specimen"], "date": p["date"], "gmm": p["gmm_used"], "gmm_source": p["gmm_source"],
             "gmm_source_text": p["gmm_source_text"]} for p in points]


def lots_and_pay(points: list[dict], limits: dict, crit, samples: dict | None = None) -> dict:
    """``{"lots", "pay"}``: per lot the quality level (PWL) of each quantity and its pay
    factor from the set's ``[[pay_factor]]`` rows (``labtool.qc.pwl``); ``samples``
    (``sample_series``) adds the production-sample quantities."""
    try:
        table, info = pay_table(crit)
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    samples = samples or {"points": [], "quantities": ()}
    return {"lots": lot_results(points, limits, table, samples["points"], tuple(q[0] for q in samples["quantities"])),
            "pay": {**info, "table": [{"pwl_min": a, "factor": b} for a, b in table]}}


def settings(crit) -> tuple[int, str]:
    """``production_settings`` with a bad value as an InvalidInput."""
    try:
        return production_settings(crit)
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None


def gmm_points(conn: sqlite3.Connection, mix, crit, date_from: str | None = None,
               date_to: str | None = None) -> list[dict]:
    """The Gmm chart's points: one per Rice test or per day (the set's ``gmm_points``),
    keyed like the specimens' points (``specimen`` is the test's sample or the day)."""
    _, per = settings(crit)
    return [{"specimen": p["specimen"], "date": p["date"], "gmm": p["gmm"], "tests": p["tests"]}
            for p in rice_points(rice_tests(conn, mix.id), per, date_from, date_to)]


def sample_series(conn: sqlite3.Connection, mix, crit, date_from: str | None = None,
                  date_to: str | None = None) -> dict:
    """``{"quantities": (key, label, unit, decimals) ..., "points": one per sample}`` of the
    mix's production samples (``labtool.qc.samples``); no quantities when it has none."""
    try:
        quantities = sample_keys(conn, mix.id, crit)
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    sieves = [float(k[len("passing_"):]) for k, *_ in quantities if k.startswith("passing_")]
    return {"quantities": quantities,
            "points": sample_points(conn, mix.id, sieves, date_from, date_to) if quantities else []}


def quantity_charts(points: list[dict], limits: dict, rice: list[dict], samples: dict | None = None) -> list[dict]:
    """Per quantity: the points that have it, limits, control limits and run-rule flags.
    The specimens' ``points`` give every quantity of QC_QUANTITIES but Gmm; ``rice``
    (``gmm_points``) gives the Gmm chart, one point per Rice test (or day), not one per
    specimen; ``samples`` (``sample_series``) the binder content and % passing, one point
    per production sample."""
    samples = samples or {"points": [], "quantities": ()}
    out = []
    for key, label, unit, digits in (*QC_QUANTITIES, *samples["quantities"]):
        source, per = ((rice, "rice") if key == "gmm" else (points, "specimen") if key in QC_KEYS
                       else (samples["points"], "sample"))
        have = [p for p in source if charts.is_number(p[key])]
        values = [float(p[key]) for p in have]
        ids = [p["specimen"] for p in have]
        lim = limits.get(key)
        control = charts.control_limits(values)
        flags = charts.run_rules(ids, values, control, lim.low if lim else None, lim.high if lim else None)
        for fl in flags:
            fl["dates"] = [have[fl["first"]]["date"], have[fl["last"]]["date"]]
        mr = charts.moving_ranges(values)
        out.append({"key": key, "label": label, "unit": unit, "digits": digits, "per": per,
                    "limits": lim.to_dict() if lim else None, "control": control,
                    "points": [{"specimen": p["specimen"], "date": p["date"], "value": v, "moving_range": r}
                               for p, v, r in zip(have, values, mr)],
                    "not_available": len(source) - len(have),
                    "out_of_tolerance": sum(1 for fl in flags if fl["rule"] == "beyond tolerance"),
                    "flags": flags})
    return out


def mix_limits(conn, mix, crit, ndes: int | None = None, samples: dict | None = None) -> tuple[dict, Levels | None]:
    """(limits per quantity, levels) of a mix under ``crit``; ``samples`` (``sample_series``)
    adds the limits of the production-sample quantities."""
    levels = crit.levels(mix.traffic_mesal, mix.ndes, ndes)
    values, _, _ = mix_properties(mix)
    extra = tuple(q[0] for q in (samples or {}).get("quantities", ()))
    try:
        return quantity_limits(crit, mix, levels, values.get("nmas_mm"), design_gmm(conn, mix.id), extra), levels
    except ToleranceError as exc:
        raise InvalidInput(str(exc)) from None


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
    samples = sample_series(conn, mix, crit, date_from, date_to)
    limits, levels = mix_limits(conn, mix, crit, ndes, samples)
    points, undated, left_out = production_points(conn, mix, crit, ndes, date_from, date_to)
    window, per = settings(crit)
    return {"mix": mix.id, "criteria": crit.describe(), "from": date_from, "to": date_to,
            "nini": levels.nini if levels else None, "ndes": levels.ndes if levels else None,
            "n_specimens": len(points), "first_date": points[0]["date"] if points else None,
            "last_date": points[-1]["date"] if points else None, "undated": undated,
            "left_out": left_out,
            "rules": {"run_length": charts.RUN_LENGTH, "trend_length": charts.TREND_LENGTH,
                      "sigma_limits": charts.SIGMA_LIMITS},
            "gmm_rule": {"window_days": window, "gmm_points": per},
            "specimens": specimen_gmm_rows(points),
            "samples": [{"sample": p["specimen"], "date": p["date"], "lot": p["lot"], "sublot": p["sublot"],
                         "binder_measured_pct": p["binder_measured_pct"],
                         "calibration_factor_pct": p["calibration_factor_pct"],
                         "binder_content_pct": p["binder_content"]} for p in samples["points"]],
            **lots_and_pay(points, limits, crit, samples),
            "quantities": quantity_charts(points, limits, gmm_points(conn, mix, crit, date_from, date_to), samples)}
