"""Putting back a superseded record: ``labtool restore SUPERSEDED_ID``.

``import --replace`` keeps the record it replaces in ``superseded`` (the whole row with its
gyrations or gradation). Restoring copies that snapshot back, after keeping the record it
now replaces in ``superseded`` in turn, so a restore is itself undoable and nothing is ever
lost. The restore is one transaction with its audit row (action ``restore``), and it is
recorded in the import log as a ``restore`` entry (the snapshot's sha256 in place of a
file's), so that the new superseded row, like every other, names the entry that replaced it.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3

from labtool import __version__
from labtool.errors import InvalidInput, NotFound
from labtool.store import audit
from labtool.store.db import transaction
from labtool.store.imports import _snapshot

TABLES: dict[str, tuple[str, tuple[str, ...], str | None, tuple[str, ...] | None, str | None]] = {
    # entity: (table, key columns, child table, child key column, snapshot key of the children)
    "mix": ("mixes", ("id",), "gradations", ("mix_id",), "gradations"),
    "specimen": ("specimens", ("id",), "gyrations", ("specimen_id",), "gyrations"),
    "gmm": ("gmm_results", ("mix_id", "sample"), None, None, None),
    "gmb": ("gmb_results", ("specimen_id",), None, None, None),
    "sample": ("production_samples", ("mix_id", "sample"), "production_sieves", ("mix_id", "sample"), "sieves"),
}


def _row_of(conn, table: str, keys: tuple[str, ...], values: tuple):
    where = " AND ".join(f"{k} = ?" for k in keys)
    return conn.execute(f"SELECT * FROM {table} WHERE {where}", values).fetchone()


def current_snapshot(conn: sqlite3.Connection, entity: str, entity_id: str) -> dict | None:
    """The record ``entity_id`` as stored now, shaped like a superseded snapshot."""
    table, keys, *_ = TABLES[entity]
    values = tuple(entity_id.split(" / ", 1)) if entity in ("gmm", "sample") else (entity_id,)
    row = _row_of(conn, table, keys, values)
    return None if row is None else _snapshot(conn, entity, row)


def latest_superseded(conn: sqlite3.Connection, record_id: str) -> int:
    """The newest superseded version of mix or specimen ``record_id`` (a specimen first; an
    id that differs only in letter case from one kept is that one, as ``labtool.store.ids`` resolves)."""
    from labtool.store.ids import match

    kept = [r[0] for r in conn.execute("SELECT DISTINCT entity_id FROM superseded WHERE entity IN ('specimen', 'mix')")]
    record_id = match(record_id, kept) or record_id
    for entity in ("specimen", "mix"):
        row = conn.execute("SELECT max(id) FROM superseded WHERE entity = ? AND entity_id = ?", (entity, record_id)).fetchone()
        if row[0] is not None:
            return row[0]
    raise NotFound(f"'{record_id}' has no superseded version in the store; expected a mix or specimen replaced "
                       "by 'labtool import --replace' (see 'labtool history ID')")


def _comparable(snap: dict) -> str:
    """A snapshot without its provenance (import id), to tell whether two versions differ."""
    row = {k: v for k, v in snap["row"].items() if k != "import_id"}
    return json.dumps({**snap, "row": row}, sort_keys=True, default=str)


def restore(conn: sqlite3.Connection, superseded_id: int, *, command: str | None = None) -> dict:
    """Put superseded record ``superseded_id`` back in place of the current one. Returns
    what was restored and the superseded id now keeping the record it replaced."""
    command = command or audit.current_command()
    with transaction(conn):
        sup = conn.execute("SELECT * FROM superseded WHERE id = ?", (superseded_id,)).fetchone()
        if sup is None:
            raise NotFound(f"superseded record #{superseded_id} is not in the store; expected a number from "
                               "'labtool history ID' (the 'superseded #N' of a replace)")
        entity, key = sup["entity"], sup["entity_id"]
        snap = json.loads(sup["snapshot"])
        table, keys, child, child_key, snap_key = TABLES[entity]
        row = snap["row"]
        key_values = tuple(row[k] for k in keys)
        current = _row_of(conn, table, keys, key_values)
        if current is not None and _comparable(_snapshot(conn, entity, current)) == _comparable(snap):
            raise InvalidInput(f"{entity} {key}: the store already holds the version kept as superseded "
                               f"#{superseded_id}; nothing to restore")
        if entity == "specimen" and conn.execute("SELECT 1 FROM mixes WHERE id = ?", (row["mix_id"],)).fetchone() is None:
            raise InvalidInput(f"specimen {key}: its mix '{row['mix_id']}' is not in the store; expected the mix first")
        digest = hashlib.sha256(sup["snapshot"].encode("utf-8")).hexdigest()
        entry = conn.execute(
            "INSERT INTO imports (file_name, sha256, kind, imported_at, tool_version, os_user, command, row_counts) "
            "VALUES (?,?,?,?,?,?,?,?)",
            (f"superseded #{superseded_id}", digest, "restore", audit.utc_now(), __version__, audit.os_user(), command,
             json.dumps({entity: 1}))).lastrowid
        assert entry is not None  # the INSERT gave the row its id
        replaced = None
        if current is not None:
            kept = conn.execute("INSERT INTO superseded (entity, entity_id, replaced_by, snapshot) VALUES (?,?,?,?)",
                                (entity, key, entry, json.dumps(_snapshot(conn, entity, current), default=str))).lastrowid
            replaced = {"superseded_id": kept, "import_id": current["import_id"],
                        "content_sha256": current["content_sha256"] if "content_sha256" in current.keys() else None}
            if child and child_key is not None:
                conn.execute(f"DELETE FROM {child} WHERE " + " AND ".join(f"{k} = ?" for k in child_key),
                             key_values[:len(child_key)])
            columns = [c for c in row if c not in keys]
            conn.execute(f"UPDATE {table} SET {', '.join(f'{c} = ?' for c in columns)} WHERE "
                         + " AND ".join(f"{k} = ?" for k in keys), [row[c] for c in columns] + list(key_values))
        else:
            conn.execute(f"INSERT INTO {table} ({', '.join(row)}) VALUES ({', '.join('?' for _ in row)})", list(row.values()))
        for child_row in snap.get(snap_key, []) if child else []:
            conn.execute(f"INSERT INTO {child} ({', '.join(child_row)}) VALUES ({', '.join('?' for _ in child_row)})",
                         list(child_row.values()))
        if current is None:
            _put_back_attached(conn, snap, entry, command)
        renamed_to = snap.get("renamed_to")
        if renamed_to is not None and _row_of(conn, table, keys, (renamed_to,)) is not None:
            # undoing a rename: the record under the new id is kept in turn (restoring it renames again)
            from labtool.store.correct import remove_specimen

            kept = remove_specimen(conn, renamed_to, entry, command, {"renamed_to": key}, renamed_to=key)
            replaced = {"superseded_id": kept, "renamed_to": renamed_to}
        audit.record(conn, "restore", entity, key, import_id=entry, command=command, replaced=replaced,
                     details={"restored_superseded_id": superseded_id, "restored_import_id": row.get("import_id")})
    return {"entity": entity, "id": key, "restored": superseded_id,
            "kept_as": None if replaced is None else replaced["superseded_id"], "entry": entry}


def _put_back_attached(conn, snap: dict, entry: int, command: str) -> None:
    """A deleted or renamed specimen's Gmb result and exclusion, kept with it (``labtool.store.correct``)."""
    row = snap["row"]
    for table, rows in snap.get("attached", {}).items():
        for r in rows:
            if conn.execute(f"SELECT 1 FROM {table} WHERE specimen_id = ?", (r["specimen_id"],)).fetchone() is not None:
                continue  # a newer result was imported since: it stays
            conn.execute(f"INSERT INTO {table} ({', '.join(r)}) VALUES ({', '.join('?' for _ in r)})", list(r.values()))
            if table == "gmb_results":
                audit.record(conn, "restore", "gmb", r["specimen_id"], mix_id=row["mix_id"], import_id=entry, command=command,
                             details={"restored_import_id": r.get("import_id")})
