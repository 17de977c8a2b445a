"""Reading records out of the store: mixes and specimen curves, with derived values
(Gmb_est, correction factor, %Gmm) recomputed from the raw rows every time."""

from __future__ import annotations

import json
import re
import sqlite3

import numpy as np

from labtool.errors import LabtoolError, NotFound
from labtool.records import Gradation, Mix, SpecimenCurve, incomplete_sentence, natural_sorted
from labtool.volumetrics.density import density_curve


def mix_ids(conn: sqlite3.Connection) -> list[str]:
    """The ids of the mixes in the store, in natural order ("3N30" before "3N100").

    Parameters
    ----------
    conn : sqlite3.Connection
        An open store (``labtool.store.db.connect``).

    Returns
    -------
    list of str
    """
    return natural_sorted(r[0] for r in conn.execute("SELECT id FROM mixes"))


def mix_gmm(conn: sqlite3.Connection, mix_id: str) -> float | None:
    """The mix's Gmm: the mean of its stored Rice results (None when it has none)."""
    row = conn.execute("SELECT avg(gmm), count(*) FROM gmm_results WHERE mix_id = ?", (mix_id,)).fetchone()
    return row[0] if row[1] else None


def specimen_gmm(conn: sqlite3.Connection, mix_id: str) -> tuple[float | None, str]:
    """(Gmm, where it came from) that the specimens of a mix use: the one rule every command
    follows (specimens, volumetrics, calibrate, design, sheets, export; docs/volumetrics.md).

    The mean of the mix's Rice results (AASHTO T 209); for a trial of a design series (a mix
    with a Design ID) without a Rice result of its own, the design rule of
    ``labtool.store.trials.trial_gmm`` (its own Gse, else the Gse of the series' trial with a
    Rice test nearest in Pb, carried to its Pb); otherwise none. Design mode only: a mix
    without a Design ID (production) uses its own Rice results alone."""
    rice = mix_gmm(conn, mix_id)
    if rice is not None:
        return rice, "Rice test of this mix"
    row = conn.execute("SELECT design_id FROM mixes WHERE id = ?", (mix_id,)).fetchone()
    if row is None or row["design_id"] is None:
        return None, "no Rice result"
    from labtool.store.trials import trial_gmm, trial_mixes  # trials loads mixes with load_mix

    try:
        trials = trial_mixes(conn, row["design_id"])
    except LabtoolError:  # a series that is no series (mixed Ndes): each trial on its own Rice
        return None, "no Rice result"
    mix = next(t for t in trials if t.id == mix_id)
    return trial_gmm(mix, trials)


def load_mix_as_used(conn: sqlite3.Connection, mix_id: str) -> Mix:
    """:func:`load_mix` with the Gmm its specimens use (:func:`specimen_gmm`), for the
    volumetrics of a mix (Gse, Pba, Pbe and DP follow from it)."""
    mix = load_mix(conn, mix_id)
    if mix.gmm is None:
        from dataclasses import replace

        mix = replace(mix, gmm=specimen_gmm(conn, mix_id)[0])
    return mix


def load_mix(conn: sqlite3.Connection, mix_id: str) -> Mix:
    """One stored mix design as a :class:`labtool.records.Mix`.

    Parameters
    ----------
    conn : sqlite3.Connection
    mix_id : str

    Returns
    -------
    Mix
        Gradation (sieve sizes [mm], percent passing [%]), Pb [% by mass of mix], Gb, Gsb, Gse,
        Gmm [-] (the mean of the stored Rice results, AASHTO T 209), binder viscosity [Pa·s],
        Ndes [gyrations], traffic [million ESALs].

    Raises
    ------
    labtool.errors.LabtoolError
        The mix is not in the store (the message lists the ids that are).
    """
    row = conn.execute("SELECT * FROM mixes WHERE id = ?", (mix_id,)).fetchone()
    if row is None:
        known = ", ".join(mix_ids(conn)) or "none"
        raise NotFound(f"mix '{mix_id}' is not in the store; expected one of: {known}")
    sieves = conn.execute("SELECT sieve_mm, pct_passing FROM gradations WHERE mix_id = ? ORDER BY sieve_mm DESC", (mix_id,)).fetchall()
    gradation = Gradation(tuple(s[0] for s in sieves), tuple(s[1] for s in sieves)) if sieves else None
    return Mix(
        id=row["id"], gradation=gradation, pb_pct=row["pb_pct"], gb=row["gb"], gsb=row["gsb"], gse=row["gse"],
        gmm=mix_gmm(conn, mix_id), nmas_mm=row["nmas_mm"], binder_grade=row["binder_grade"],
        binder_viscosity_pa_s=row["binder_viscosity_pa_s"],
        binder_viscosity_defaulted=bool(row["binder_viscosity_defaulted"]), ndes=row["ndes"],
        traffic_mesal=row["traffic_mesal"], r50_override_mm=row["r50_override_mm"], notes=row["notes"],
        extra=json.loads(row["extra"]), design_id=row["design_id"] if "design_id" in row.keys() else None,
    )


def specimen_rows(conn: sqlite3.Connection, mix_id: str | None = None) -> list[sqlite3.Row]:
    """The stored specimen rows (of one mix, or all), with their measured Gmb.

    Parameters
    ----------
    conn : sqlite3.Connection
    mix_id : str, optional
        Only this mix's specimens.

    Returns
    -------
    list of sqlite3.Row
        The ``specimens`` columns plus gmb [-], gmb_method, absorption_pct [% by volume], n_rows
        (recorded gyrations) and n_final [gyrations]; ordered by mix and id, naturally.
    """
    sql = """SELECT s.*, b.gmb, b.method AS gmb_method, b.absorption_pct,
                    (SELECT count(*) FROM gyrations g WHERE g.specimen_id = s.id) AS n_rows,
                    (SELECT max(n) FROM gyrations g WHERE g.specimen_id = s.id) AS n_final
             FROM specimens s LEFT JOIN gmb_results b ON b.specimen_id = s.id"""
    args: tuple = ()
    if mix_id is not None:
        sql += " WHERE s.mix_id = ?"
        args = (mix_id,)
    return natural_sorted(conn.execute(sql, args).fetchall(), key=lambda r: (r["mix_id"], r["id"]))


def load_curve(conn: sqlite3.Connection, specimen_id: str, gmm: float | None = None, *,
               own_rice_only: bool = False) -> SpecimenCurve:
    """A specimen with its %Gmm at every gyration, recomputed from heights and gravities.

    ``gmm`` replaces the Gmm the mix's specimens use (:func:`specimen_gmm`); ``own_rice_only``:
    the mix's own Rice results only, as the SQL views compute it."""
    row = conn.execute(
        "SELECT s.*, b.gmb, b.absorption_pct FROM specimens s LEFT JOIN gmb_results b ON b.specimen_id = s.id WHERE s.id = ?",
        (specimen_id,)).fetchone()
    if row is None:
        raise NotFound(f"specimen '{specimen_id}' is not in the store; expected an id from 'labtool specimens'")
    g = conn.execute("SELECT n, height_mm, pct_gmm_reported FROM gyrations WHERE specimen_id = ? ORDER BY n", (specimen_id,)).fetchall()
    if gmm is None:
        gmm = mix_gmm(conn, row["mix_id"]) if own_rice_only else specimen_gmm(conn, row["mix_id"])[0]
    return _curve(row, g, gmm)


def _curve(row, g: list, gmm: float | None) -> SpecimenCurve:
    """A SpecimenCurve from its specimen row (with gmb, absorption_pct) and its gyration rows
    (n, height_mm, pct_gmm_reported)."""
    n = np.array([r[0] for r in g], dtype=int)
    flags = []
    if (short := incomplete_sentence(int(n[-1]) if len(n) else None, row["gyration_target"])) is not None:
        flags.append(short)
    if row["absorption_pct"] is not None and row["absorption_pct"] > 2.0:
        flags.append(f"water absorption {row['absorption_pct']:.2f} % > 2.0 %: SSD Gmb not valid")
    common = dict(id=row["id"], mix_id=row["mix_id"], gyration=n, gmb=row["gmb"], gmm=gmm, mass_g=row["mass_g"],
                  diameter_mm=row["diameter_mm"], pressure_kpa=row["pressure_kpa"], angle_deg=row["angle_deg"],
                  gyration_target=row["gyration_target"])
    if row["curve_kind"] == "pct_gmm":
        pct = np.array([r[2] for r in g], dtype=float)
        flags.append("curve-only: %Gmm as reported by the compactor software (no heights)")
        return SpecimenCurve(pct_gmm=pct, flags=tuple(flags), **common)
    heights = np.array([r[1] for r in g], dtype=float)
    dens = density_curve(row["mass_g"], row["diameter_mm"], heights, row["gmb"], gmm)
    if gmm is None:
        flags.append("no Gmm for the mix: %Gmm not available")
    elif not dens.corrected:
        flags.append("no measured Gmb: %Gmm uncorrected (C = 1)")
    return SpecimenCurve(pct_gmm=dens.pct_gmm, height_mm=heights, gmb_est=dens.gmb_est,
                         correction=dens.correction, flags=tuple(flags), **common)


def load_curves(conn: sqlite3.Connection, mix_id: str | None = None, gmm: float | None = None) -> list[SpecimenCurve]:
    """Every specimen curve of a mix (or of the store), as :func:`load_curve` builds them.

    Parameters
    ----------
    conn : sqlite3.Connection
    mix_id : str, optional
    gmm : float, optional
        Gmm [-] to use instead of the mix's (see :func:`load_curve`).

    Returns
    -------
    list of SpecimenCurve
        %Gmm [% of Gmm] at each recorded gyration, recomputed from heights and gravities
        (AASHTO T 312; docs/volumetrics.md).
    """
    return [load_curve(conn, r["id"], gmm) for r in specimen_rows(conn, mix_id)]


ISO_DATE = re.compile(r"^\d{4}-\d{2}-\d{2}")
"""A compaction date that sorts as text in time order (YYYY-MM-DD, with or without a time)."""


def compaction_date(text: str | None) -> str | None:
    """The YYYY-MM-DD of a stored ``compacted_on``, or None when it is not an ISO 8601 date."""
    if text is None or not ISO_DATE.match(text.strip()):
        return None
    return text.strip()[:10]


def dated_specimens(conn: sqlite3.Connection, mix_id: str, date_from: str | None = None,
                    date_to: str | None = None) -> tuple[list[sqlite3.Row], list[str]]:
    """A mix's specimens in compaction order (date, then id in natural order) within ``date_from``..``date_to``
    (YYYY-MM-DD, both inclusive), and the ids of those whose date is missing or not ISO 8601
    (they cannot be placed in time). Rows: id, compacted_on, gmb, import_id. Uses the index
    on (mix_id, compacted_on)."""
    sql = ["SELECT s.id, s.compacted_on, s.import_id, b.gmb FROM specimens s",
           "LEFT JOIN gmb_results b ON b.specimen_id = s.id WHERE s.mix_id = ? AND s.compacted_on >= ?"]
    args: list = [mix_id, date_from or "0000"]
    if date_to is not None:
        sql.append("AND s.compacted_on < ?")
        args.append(date_to + "~")  # '~' sorts after any time written after the date
    rows = natural_sorted((r for r in conn.execute(" ".join(sql), args) if compaction_date(r["compacted_on"]) is not None),
                          key=lambda r: (r["compacted_on"], r["id"]))
    undated = natural_sorted(i for i, d in conn.execute("SELECT id, compacted_on FROM specimens WHERE mix_id = ?", (mix_id,))
                             if compaction_date(d) is None)
    return rows, undated


def iter_curves(conn: sqlite3.Connection, mix_id: str, specimen_ids=None, gmm_of: dict | None = None):
    """The curves of a mix one at a time (``specimen_ids``: only these, in this order;
    default every specimen in id order), so that a mix of thousands of specimens is never
    held in memory at once. Same values as ``load_curve``; ``gmm_of`` (specimen id -> Gmm or
    None) replaces the mix's Gmm per specimen (production QC, ``labtool.store.gmm``)."""
    gmm = specimen_gmm(conn, mix_id)[0]
    if specimen_ids is None:
        specimen_ids = natural_sorted(r[0] for r in conn.execute("SELECT id FROM specimens WHERE mix_id = ?", (mix_id,)))
    for specimen_id in specimen_ids:
        row = conn.execute(
            "SELECT s.*, b.gmb, b.absorption_pct FROM specimens s LEFT JOIN gmb_results b ON b.specimen_id = s.id "
            "WHERE s.id = ?", (specimen_id,)).fetchone()
        if row is None:
            continue
        g = conn.execute("SELECT n, height_mm, pct_gmm_reported FROM gyrations WHERE specimen_id = ? ORDER BY n",
                         (specimen_id,)).fetchall()
        yield _curve(row, g, gmm if gmm_of is None else gmm_of.get(specimen_id))
