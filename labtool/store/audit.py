"""The audit trail: who changed what in the store, when, with which command and file.

Every change to the store writes one row per affected entity with :func:`record`, *inside
the transaction that makes the change*, so that the change and its record commit together
or not at all. The table (``audit_log``, schemas/003_audit.sql) is append-only: SQL
triggers refuse UPDATE and DELETE on it.

Actions in use (an action is free text; keep to these words so that ``history`` reads well):

- ``import``: a file's import (entity ``file``) and each record it added (``mix``,
  ``specimen``, ``gmm``, ``gmb``).
- ``replace``: a record superseded by ``import --replace``; ``replaced`` names the
  ``superseded`` row that keeps the old record.
- ``calibrate``: a calibration version written (entity ``calibration``, id = version).
- ``activate``: a calibration version made the active one (``replaced``: the previous one).
- ``delete``: a record removed (call :func:`record` *before* the DELETE; a DELETE that was
  not announced is recorded by a trigger with user ``unknown``).
- ``rename``: a specimen (and its Gmb) stored under a new id by ``labtool rename``
  (``labtool.store.correct``); the old id gets a ``delete`` row naming the superseded copy.
- ``restore``: a superseded record put back by ``labtool restore`` (``replaced`` names the
  ``superseded`` row now keeping the record it replaced), or a store restored from a backup
  by ``labtool restore-backup`` (entity ``store``).
- ``migrate``: a schema migration (entity ``store``).
- ``exclude`` / ``include``: a specimen left out of (or back into) every mean, with the
  reason in ``details`` (``labtool.store.status``).
- ``approve``: a mix's sheet reviewed or approved by a named person (``details``: role and
  name; ``labtool.report.approvals``).
- ``simulate``: a finished DEM run stored (entity ``dem_run``); an imported run file is
  ``import`` of a ``dem_run``.
"""

from __future__ import annotations

import getpass
import json
import os
import sqlite3
import sys
from datetime import datetime, timezone

from labtool import __version__
from labtool.errors import NotFound, StoreError

ACTIONS = ("import", "replace", "restore", "calibrate", "activate", "delete", "rename", "migrate", "exclude", "include",
           "simulate", "approve")
ENTITIES = ("file", "mix", "specimen", "gmm", "gmb", "calibration", "store", "dem_run", "sample")
"""``sample``: a production sample (binder content and gradation, docs/qc.md), ``MIX / SAMPLE``."""


def os_user() -> str:
    """The operating-system user running labtool ('unknown' without a passwd entry)."""
    try:
        return getpass.getuser()
    except Exception:  # a container without a passwd entry for the uid
        return os.environ.get("USER") or os.environ.get("USERNAME") or "unknown"


def current_command() -> str:
    """The command line of this process as the audit trail records it ("labtool import run.xlsx"),
    any URL's password masked.

    Returns
    -------
    str
    """
    from labtool.store.engine import mask_url

    return mask_url(" ".join(["labtool"] + sys.argv[1:]))  # a store's URL is recorded without its password


def utc_now() -> str:
    """The time now in UTC, ISO 8601 to the second (``2026-05-01T14:03:00+00:00``).

    Returns
    -------
    str
    """
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def record(conn: sqlite3.Connection, action: str, entity: str, entity_id: str | int, *,
           file_sha256: str | None = None, replaced: dict | None = None, details: dict | None = None,
           mix_id: str | None = None, import_id: int | None = None, command: str | None = None) -> int:
    """Append one audit row; returns its id. Must be called inside the caller's open write
    transaction (``BEGIN IMMEDIATE``): the row commits or rolls back with the change.

    ``replaced`` says what the change replaced (e.g. ``{"superseded_id": 7}`` or
    ``{"version": 3}``); ``details`` anything else worth keeping (JSON-serialisable).
    ``mix_id`` is looked up for specimens, Gmm and Gmb results when not given."""
    if not conn.in_transaction:
        raise RuntimeError("audit.record must be called inside the write transaction that makes the change")
    if action not in ACTIONS:
        raise ValueError(f"unknown audit action {action!r}; expected one of {', '.join(ACTIONS)}")
    if entity not in ENTITIES:
        raise ValueError(f"unknown audit entity {entity!r}; expected one of {', '.join(ENTITIES)}")
    entity_id = str(entity_id)
    if mix_id is None:
        mix_id = _mix_of(conn, entity, entity_id)
    row = {"at": utc_now(), "os_user": os_user(), "command": command or current_command(), "tool_version": __version__,
           "action": action, "entity": entity, "entity_id": entity_id, "mix_id": mix_id, "import_id": import_id,
           "file_sha256": file_sha256,
           "replaced": None if replaced is None else json.dumps(replaced, default=str, sort_keys=True),
           "details": json.dumps(details or {}, default=str, sort_keys=True)}
    cursor = conn.execute(f"INSERT INTO audit_log ({', '.join(row)}) VALUES ({', '.join('?' * len(row))})",
                          tuple(row.values()))
    return int(cursor.lastrowid)  # type: ignore[arg-type]


def _mix_of(conn: sqlite3.Connection, entity: str, entity_id: str) -> str | None:
    if entity == "mix":
        return entity_id
    if entity == "specimen":
        row = conn.execute("SELECT mix_id FROM specimens WHERE id = ?", (entity_id,)).fetchone()
        return row[0] if row else None
    if entity == "gmb":
        row = conn.execute("SELECT mix_id FROM specimens WHERE id = ?", (entity_id,)).fetchone()
        return row[0] if row else None
    if entity in ("gmm", "sample") and " / " in entity_id:
        return entity_id.split(" / ", 1)[0]
    return None


def history(conn: sqlite3.Connection, target: str | None = None) -> list[dict]:
    """Audit rows, oldest first: all of them, or those of one specimen or mix.

    A specimen's history holds the specimen and its Gmb; a mix's holds the mix, its Gmm
    results, and its specimens with their Gmb. A ``replace`` row carries the superseded
    record (``superseded``: the old row and its child rows as stored before the replace)."""
    if not _has_audit(conn):
        raise StoreError(f"{_db_name(conn)}: store has no audit trail yet (schema older than 3); expected a store "
                           "opened by this labtool once (it migrates)")
    sql = "SELECT * FROM audit_log"
    args: tuple = ()
    if target is not None:
        # ... and the records that left the mix (a specimen moved to another one)
        from labtool.store.engine import json_text

        sql += (" WHERE entity_id = ? OR mix_id = ? OR (entity = 'gmm' AND entity_id LIKE ? ESCAPE '\\')"
                " OR EXISTS (SELECT 1 FROM superseded s WHERE s.id = "
                f"CAST({json_text(conn, 'audit_log.replaced', 'superseded_id')} AS INTEGER)"
                f" AND {json_text(conn, 's.snapshot', 'row', 'mix_id')} = ?)")
        like = target.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + " / %"
        args = (target, target, like, target)
    rows = conn.execute(sql + " ORDER BY id", args).fetchall()
    if target is not None and not rows:
        known = conn.execute("SELECT 1 FROM mixes WHERE id = ? UNION SELECT 1 FROM specimens WHERE id = ?", (target, target)).fetchone()
        if known is None:
            raise NotFound(f"'{target}' has no history in the store; expected a specimen or mix id "
                               "from 'labtool specimens' or 'labtool mixes'")
    out = []
    for r in rows:
        entry = {k: r[k] for k in r.keys()}
        entry["replaced"] = json.loads(r["replaced"]) if r["replaced"] else None
        entry["details"] = json.loads(r["details"])
        sup_id = (entry["replaced"] or {}).get("superseded_id") if isinstance(entry["replaced"], dict) else None
        if sup_id is not None:
            snap = conn.execute("SELECT snapshot FROM superseded WHERE id = ?", (sup_id,)).fetchone()
            entry["superseded"] = json.loads(snap[0]) if snap else None
            if entry["superseded"] is not None and r["entity"] in SNAPSHOT_TABLES and r["action"] != "delete":
                entry["changes"] = changes_after(conn, r["entity"], r["entity_id"], sup_id, entry["superseded"])
        out.append(entry)
    return out


SNAPSHOT_TABLES = {"mix": ("mixes", "id = ?"), "specimen": ("specimens", "id = ?"),
                   "gmm": ("gmm_results", "mix_id = ? AND sample = ?"), "gmb": ("gmb_results", "specimen_id = ?")}


def snapshot_content(entity: str, snap: dict) -> dict:
    """A superseded snapshot (or a stored record) shaped like the importers' content dicts,
    without provenance, for ``describe_changes``."""
    row = {k: v for k, v in snap["row"].items() if k not in ("import_id", "content_sha256")}
    if entity == "specimen":
        row["gyrations"] = [{k: g.get(k) for k in ("n", "height_mm", "pct_gmm_reported")} for g in snap.get("gyrations", [])]
    elif entity == "mix":
        row["sieves"] = [[g["sieve_mm"], g["pct_passing"]] for g in sorted(snap.get("gradations", []), key=lambda g: -g["sieve_mm"])]
    return row


def changes_after(conn: sqlite3.Connection, entity: str, entity_id: str, superseded_id: int, old: dict) -> list[str]:
    """What a replace (or restore) changed, field by field: the superseded version against
    the version that followed it (the next superseded one, or the record as stored now)."""
    from labtool.store.imports import describe_changes
    from labtool.store.restore import current_snapshot

    later = conn.execute("SELECT snapshot FROM superseded WHERE entity = ? AND entity_id = ? AND id > ? ORDER BY id LIMIT 1",
                         (entity, entity_id, superseded_id)).fetchone()
    new = json.loads(later[0]) if later else current_snapshot(conn, entity, entity_id)
    if new is None:
        return ["the record is no longer in the store"]
    before, after = snapshot_content(entity, old), snapshot_content(entity, new)
    out = []
    if entity == "specimen" and before.get("mix_id") != after.get("mix_id"):
        out.append(f"moved from mix {before.get('mix_id')} to mix {after.get('mix_id')}")
        before.pop("mix_id"), after.pop("mix_id")
    text = describe_changes(before, after)
    if text != "stored differently" or not out:
        out += text.split("; ")
    return out


def _has_audit(conn: sqlite3.Connection) -> bool:
    from labtool.store.db import has_table

    return has_table(conn, "audit_log")


def _db_name(conn: sqlite3.Connection) -> str:
    from labtool.store.db import db_file
    return db_file(conn)


def describe(entry: dict) -> str:
    """One line for a history entry."""
    what = f"{entry['action']} {entry['entity']} {entry['entity_id']}"
    bits = []
    if entry.get("file_sha256"):
        bits.append(f"file sha256 {entry['file_sha256'][:12]}")
    if entry.get("import_id") is not None:
        bits.append(f"import #{entry['import_id']}")
    replaced = entry.get("replaced")
    if replaced:
        if "superseded_id" in replaced:
            old = (entry.get("superseded") or {}).get("row", {})
            was = f", was import #{old['import_id']}" if old.get("import_id") is not None else ""
            bits.append(f"replaced: superseded #{replaced['superseded_id']}{was} (kept; see --json; "
                        f"'labtool restore --superseded {replaced['superseded_id']}' puts it back)")
            if entry.get("changes"):
                bits.append("changed: " + "; ".join(entry["changes"]))
        elif "row" in replaced:
            bits.append("deleted row kept in the record (see --json)")
        else:
            bits.append("replaced: " + ", ".join(f"{k} {v}" for k, v in replaced.items()))
    details = entry.get("details") or {}
    if "reason" in details:
        bits.append(f"reason: {details['reason']}")
    if "flag" in details:
        bits.append(f"flagged {details['flag']}")
    if "renamed_to" in details:
        bits.append(f"renamed to {details['renamed_to']}")
    if "renamed_from" in details:
        bits.append(f"renamed from {details['renamed_from']}")
    if "from_version" in details:
        bits.append(f"schema {details['from_version']} -> {details['to_version']}")
    if "restored_superseded_id" in details:
        bits.append(f"restored superseded #{details['restored_superseded_id']}")
    if details.get("backup"):
        bits.append(f"store restored from backup {details['backup']} (sha256 {str(details.get('sha256'))[:12]}); "
                    f"the store it replaced was saved as {details.get('previous_saved_as')}")
    if details.get("backfilled"):
        bits.append("recorded from the import log when the audit trail was added")
    tail = f" ({'; '.join(bits)})" if bits else ""
    return f"{entry['at']}  {entry['os_user']:<10} {what}{tail}  [{entry['command']}]"
