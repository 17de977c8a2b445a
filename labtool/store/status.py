"""Which specimens count: exclusions by the user, and the flags that keep a specimen out of
a mix's means by default.

- ``exclude`` / ``include`` change a specimen's status, each with an audit row in the same
  transaction (actions ``exclude`` and ``include``; the reason is kept in both the status
  table and the audit row). Nothing about the specimen itself changes.
- ``split_specimens`` divides a mix's curves into those its means use and those left out,
  with the reason for each: excluded by a user, a log that ends before its gyration target
  (an interrupted compaction or a file read before it was written in full: its correction
  and its %Gmm at the last gyrations are not those of the specimen), no measured Gmb on a
  height log (%Gmm not corrected, C = 1), or SSD water absorption above 2 % (the SSD Gmb is
  not valid). Flagged specimens come back in with ``include_flagged=True``; excluded ones
  never do.
"""

from __future__ import annotations

import sqlite3

from labtool.errors import InvalidInput, NotFound
from labtool.importers.limits import SSD_ABSORPTION_LIMIT_PCT
from labtool.records import SpecimenCurve, incomplete_sentence
from labtool.store import audit
from labtool.store.db import begin_immediate, rollback_quietly, store_errors

EXCLUDED, INCOMPLETE, NO_GMB, ABSORPTION = "excluded", "incomplete", "no measured Gmb", "absorption"


def _specimen_mix(conn: sqlite3.Connection, specimen_id: str) -> str:
    row = conn.execute("SELECT mix_id FROM specimens WHERE id = ?", (specimen_id,)).fetchone()
    if row is None:
        raise NotFound(f"specimen '{specimen_id}' is not in the store; expected an id from 'labtool specimens'")
    return row[0]


def exclusions(conn: sqlite3.Connection, mix_id: str | None = None) -> dict[str, dict]:
    """specimen id -> {"reason", "excluded_at", "os_user"} of the excluded specimens."""
    sql = """SELECT e.specimen_id, e.reason, e.excluded_at, e.os_user FROM specimen_exclusions e
             JOIN specimens s ON s.id = e.specimen_id"""
    args: tuple = ()
    if mix_id is not None:
        sql += " WHERE s.mix_id = ?"
        args = (mix_id,)
    return {r[0]: {"reason": r[1], "excluded_at": r[2], "os_user": r[3]} for r in conn.execute(sql, args)}


def exclude(conn: sqlite3.Connection, specimen_id: str, reason: str) -> dict:
    """Exclude a specimen from every mean, with the reason. Excluding an excluded specimen
    again with a new reason records the new reason."""
    reason = " ".join((reason or "").split())
    if not reason:
        raise InvalidInput(f"exclude {specimen_id}: no reason given; expected --reason TEXT (what is wrong with the specimen)")
    mix_id = _specimen_mix(conn, specimen_id)
    previous = exclusions(conn, mix_id).get(specimen_id)
    begin_immediate(conn)
    try:
        with store_errors(conn, "cannot record the exclusion"):
            conn.execute("""INSERT INTO specimen_exclusions (specimen_id, reason, excluded_at, os_user) VALUES (?,?,?,?)
                            ON CONFLICT (specimen_id) DO UPDATE SET reason = excluded.reason,
                            excluded_at = excluded.excluded_at, os_user = excluded.os_user""",
                         (specimen_id, reason, audit.utc_now(), audit.os_user()))
            audit.record(conn, "exclude", "specimen", specimen_id, mix_id=mix_id, details={"reason": reason},
                         replaced=None if previous is None else {"reason": previous["reason"]})
            conn.execute("COMMIT")
    except BaseException:
        rollback_quietly(conn)
        raise
    return {"specimen": specimen_id, "mix": mix_id, "status": "excluded", "reason": reason,
            "was": None if previous is None else previous["reason"]}


def include(conn: sqlite3.Connection, specimen_id: str) -> dict:
    """Undo an exclusion (the audit trail keeps both)."""
    mix_id = _specimen_mix(conn, specimen_id)
    previous = exclusions(conn, mix_id).get(specimen_id)
    if previous is None:
        from labtool.store.queries import load_curve

        flag = flag_of(load_curve(conn, specimen_id), absorption_by_specimen(conn, mix_id).get(specimen_id))
        why = (f" (it is flagged, {flag[1]}: --include-flagged counts it in the means of volumetrics, report and "
               "design)") if flag else ""
        raise InvalidInput(f"include {specimen_id}: the specimen is not excluded{why}; expected a specimen excluded "
                           "with 'labtool exclude'")
    begin_immediate(conn)
    try:
        with store_errors(conn, "cannot record the inclusion"):
            audit.record(conn, "include", "specimen", specimen_id, mix_id=mix_id,
                         replaced={"reason": previous["reason"], "excluded_at": previous["excluded_at"]})
            conn.execute("DELETE FROM specimen_exclusions WHERE specimen_id = ?", (specimen_id,))
            conn.execute("COMMIT")
    except BaseException:
        rollback_quietly(conn)
        raise
    return {"specimen": specimen_id, "mix": mix_id, "status": "included", "was": previous["reason"]}


def flag_of(curve: SpecimenCurve, absorption_pct: float | None) -> tuple[str, str] | None:
    """(kind, sentence) when a specimen is flagged out of means by default, else None."""
    last = int(curve.gyration[-1]) if len(curve.gyration) else None
    if (short := incomplete_sentence(last, curve.gyration_target)) is not None:
        return INCOMPLETE, short
    if curve.height_mm is not None and curve.gmb is None:
        return NO_GMB, "no measured Gmb: %Gmm not corrected (C = 1)"
    if absorption_pct is not None and absorption_pct > SSD_ABSORPTION_LIMIT_PCT:
        return ABSORPTION, (f"water absorption {absorption_pct:.2f} % > {SSD_ABSORPTION_LIMIT_PCT:g} %: "
                            "the SSD Gmb is not valid")
    return None


def status_of(curve: SpecimenCurve, excluded: dict[str, dict], absorption_pct: float | None,
              include_flagged: bool = False) -> dict | None:
    """Why a specimen is left out of its mix's means (``{"id", "kind", "reason"}``), or None
    when it counts. ``excluded``: from :func:`exclusions`."""
    if curve.id in excluded:
        e = excluded[curve.id]
        return {"id": curve.id, "kind": EXCLUDED, "reason": f"excluded: {e['reason']}", "by": e["os_user"],
                "at": e["excluded_at"]}
    flag = flag_of(curve, absorption_pct)
    if flag is not None and not include_flagged:
        return {"id": curve.id, "kind": flag[0], "reason": flag[1]}
    return None


def absorption_by_specimen(conn: sqlite3.Connection, mix_id: str) -> dict[str, float | None]:
    """specimen id -> SSD water absorption [%] of its Gmb result, for :func:`status_of`."""
    return dict(conn.execute("""SELECT s.id, b.absorption_pct FROM specimens s JOIN gmb_results b
                                ON b.specimen_id = s.id WHERE s.mix_id = ?""", (mix_id,)).fetchall())


def split_specimens(conn: sqlite3.Connection, mix_id: str, curves: list[SpecimenCurve], *,
                    include_flagged: bool = False) -> tuple[list[SpecimenCurve], list[dict]]:
    """(curves the mix's means use, left out: [{"id", "kind", "reason"}]) in curve order."""
    excluded = exclusions(conn, mix_id)
    absorption = absorption_by_specimen(conn, mix_id)
    used, left_out = [], []
    for c in curves:
        status = status_of(c, excluded, absorption.get(c.id), include_flagged)
        if status is None:
            used.append(c)
        else:
            left_out.append(status)
    return used, left_out


def left_out_sentence(left_out: list[dict]) -> str | None:
    """'Not in the means: S3 (excluded: cracked), S4 (no measured Gmb ...)', or None."""
    if not left_out:
        return None
    return "Not in the means: " + "; ".join(f"{x['id']} ({x['reason']})" for x in left_out)
