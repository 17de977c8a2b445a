"""Sign-off of a mix's sheet: ``labtool approve MIX --by NAME`` records who reviewed or
approved it, as a row of the store's audit trail (action ``approve``, entity ``mix``; the
role and name in ``details``). Nothing else is stored: the trail is append-only, so every
sign-off stays on record, and the sheet prints the latest one of each role with its date.
"""

from __future__ import annotations

import json

import sqlite3

from labtool.errors import LabtoolError, NotFound
from labtool.store import audit
from labtool.store.db import begin_immediate, rollback_quietly, store_errors

ROLES = ("reviewed", "approved")


def approve(conn: sqlite3.Connection, mix_id: str, by: str, role: str = "approved") -> dict:
    """Record that ``by`` reviewed or approved mix ``mix_id``; returns what was recorded
    (``{"mix", "role", "by", "at"}``, ``at`` in UTC, ISO 8601)."""
    name = " ".join((by or "").split())
    if not name:
        raise LabtoolError(f"approve {mix_id}: no name given; expected --by NAME (who signs the sheet)")
    if role not in ROLES:
        raise LabtoolError(f"approve {mix_id}: role {role!r}; expected one of {', '.join(ROLES)}")
    if conn.execute("SELECT 1 FROM mixes WHERE id = ?", (mix_id,)).fetchone() is None:
        raise NotFound(f"mix {mix_id!r} is not in the store; expected a mix id from 'labtool mixes'")
    begin_immediate(conn)
    try:
        with store_errors(conn, "cannot record the approval"):
            audit.record(conn, "approve", "mix", mix_id, mix_id=mix_id, details={"role": role, "by": name})
            at = conn.execute("SELECT at FROM audit_log ORDER BY id DESC LIMIT 1").fetchone()[0]
            conn.execute("COMMIT")
    except BaseException:
        rollback_quietly(conn)
        raise
    return {"mix": mix_id, "role": role, "by": name, "at": at}


def sign_offs(conn: sqlite3.Connection, mix_id: str) -> dict:
    """The latest sign-off of each role for a mix: ``{role: {"by", "date"}}`` (date YYYY-MM-DD,
    UTC); a role nobody has signed is absent."""
    rows = conn.execute("SELECT at, details FROM audit_log WHERE action = 'approve' AND entity = 'mix' "
                        "AND entity_id = ? ORDER BY id", (mix_id,))
    signed = [(at, json.loads(details)) for at, details in rows]
    return {d.get("role"): {"by": d.get("by"), "date": at[:10]} for at, d in signed if d.get("role") in ROLES}
