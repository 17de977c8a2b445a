"""Correcting mistakes: ``labtool rename SPECIMEN NEW_ID`` and ``labtool delete ID --reason``.

Nothing a user imported is lost: as ``import --replace`` does, each command keeps every record
it removes in ``superseded`` (the whole row with its gyrations or gradation, and a specimen's
Gmb and exclusion with it), names itself in the import log (an entry of kind ``rename`` or
``delete``, the snapshot's sha256 in place of a file's) and writes its audit rows in the same
transaction. ``labtool restore`` puts a removed record back: a deleted one as it was, a renamed
one under its old id (the new id is then kept as superseded in turn, so the restore can be
undone the same way).

Deleting: a specimen (with its Gmb), a mix that has no specimens (with its Rice results), one
Rice result (``--rice SAMPLE`` of a mix) or a specimen's Gmb result alone (``--gmb``).
"""

from __future__ import annotations

import hashlib
import json
import sqlite3

from labtool import __version__
from labtool.errors import InvalidInput, NotFound
from labtool.importers.guards import id_problem, shown
from labtool.importers.parsed import content_hash
from labtool.store import audit
from labtool.store.db import transaction
from labtool.store.ids import candidates, match, resolve
from labtool.store.imports import _snapshot
from labtool.store.maintenance import specimen_content


def _reason(reason: str | None, what: str) -> str:
    text = " ".join((reason or "").split())
    if not text:
        raise InvalidInput(f"{what}: no reason given; expected --reason TEXT (what was wrong)")
    return text


def _entry(conn, kind: str, label: str, snapshot: dict, counts: dict, command: str) -> int:
    digest = hashlib.sha256(json.dumps(snapshot, sort_keys=True, default=str).encode("utf-8")).hexdigest()
    return conn.execute(
        "INSERT INTO imports (file_name, sha256, kind, imported_at, tool_version, os_user, command, row_counts) "
        "VALUES (?,?,?,?,?,?,?,?)",
        (label, digest, kind, audit.utc_now(), __version__, audit.os_user(), command, json.dumps(counts))).lastrowid


def specimen_snapshot(conn, specimen_id: str) -> dict:
    """A specimen as ``superseded`` keeps it, with its Gmb result and exclusion (``attached``)."""
    row = conn.execute("SELECT * FROM specimens WHERE id = ?", (specimen_id,)).fetchone()
    snap = _snapshot(conn, "specimen", row)
    gmb = conn.execute("SELECT * FROM gmb_results WHERE specimen_id = ?", (specimen_id,)).fetchone()
    excl = conn.execute("SELECT * FROM specimen_exclusions WHERE specimen_id = ?", (specimen_id,)).fetchone()
    snap["attached"] = {"gmb_results": [dict(gmb)] if gmb else [], "specimen_exclusions": [dict(excl)] if excl else []}
    return snap


def remove_specimen(conn, specimen_id: str, entry: int, command: str, details: dict, renamed_to: str | None = None) -> int:
    """Keep a specimen (and its Gmb) in ``superseded``, announce the deletions, delete; returns the superseded id."""
    snap = specimen_snapshot(conn, specimen_id)
    if renamed_to is not None:
        snap["renamed_to"] = renamed_to
    sup = conn.execute("INSERT INTO superseded (entity, entity_id, replaced_by, snapshot) VALUES (?,?,?,?)",
                       ("specimen", specimen_id, entry, json.dumps(snap, default=str))).lastrowid
    mix_id = snap["row"]["mix_id"]
    if snap["attached"]["gmb_results"]:
        audit.record(conn, "delete", "gmb", specimen_id, mix_id=mix_id, import_id=entry, command=command,
                     replaced={"superseded_id": sup}, details=details)
    audit.record(conn, "delete", "specimen", specimen_id, mix_id=mix_id, import_id=entry, command=command,
                 replaced={"superseded_id": sup}, details=details)
    conn.execute("DELETE FROM specimens WHERE id = ?", (specimen_id,))  # gyrations, Gmb and exclusion cascade
    return sup


def insert_specimen(conn, snap: dict, new_id: str | None = None, import_id: int | None = None) -> None:
    """Put a specimen snapshot (with its attached rows) into the store, under ``new_id`` and
    with ``import_id`` when given (a rename), else exactly as it was kept."""
    row = dict(snap["row"])
    if new_id is not None:
        row["id"] = new_id
        row["import_id"] = import_id
    conn.execute(f"INSERT INTO specimens ({', '.join(row)}) VALUES ({', '.join('?' for _ in row)})", list(row.values()))
    for g in snap.get("gyrations", []):
        g = {**g, "specimen_id": row["id"]}
        conn.execute(f"INSERT INTO gyrations ({', '.join(g)}) VALUES ({', '.join('?' for _ in g)})", list(g.values()))
    for table, rows in snap.get("attached", {}).items():
        for r in rows:
            r = {**r, "specimen_id": row["id"]}
            if new_id is not None and "import_id" in r:
                r["import_id"] = import_id
            conn.execute(f"INSERT INTO {table} ({', '.join(r)}) VALUES ({', '.join('?' for _ in r)})", list(r.values()))
    if new_id is not None:  # the id is part of the content the hash covers
        stored = conn.execute("SELECT * FROM specimens WHERE id = ?", (new_id,)).fetchone()
        conn.execute("UPDATE specimens SET content_sha256 = ? WHERE id = ?",
                     (content_hash(specimen_content(conn, stored)), new_id))


def _check_new_id(conn, new_id: str, old_id: str) -> str:
    new_id = (new_id or "").strip()
    bad = "is empty; expected an id" if not new_id else id_problem(new_id)
    if bad:
        raise InvalidInput(f"rename {old_id}: new id '{shown(new_id)}' {bad}")
    taken = match(new_id, candidates(conn, "specimen"))
    if taken is not None and taken != old_id:
        raise InvalidInput(f"rename {old_id}: specimen '{taken}' is already in the store; expected a new id")
    return new_id


def rename_specimen(conn: sqlite3.Connection, specimen: str, new_id: str, *, command: str | None = None) -> dict:
    """Give a specimen a new id, with its gyrations, Gmb and exclusion. The old record is kept
    in ``superseded`` (``labtool restore OLD_ID`` puts it back under its old id)."""
    command = command or audit.current_command()
    _, old_id = resolve(conn, specimen, ("specimen",))
    new_id = _check_new_id(conn, new_id, old_id)
    if new_id == old_id:
        raise InvalidInput(f"rename {old_id}: the new id is the id it has; nothing to rename")
    with transaction(conn):
        snap = specimen_snapshot(conn, old_id)
        entry = _entry(conn, "rename", f"rename {old_id} -> {new_id}", snap, {"specimen": 1}, command)
        sup = remove_specimen(conn, old_id, entry, command, {"renamed_to": new_id}, renamed_to=new_id)
        insert_specimen(conn, snap, new_id, entry)
        mix_id = snap["row"]["mix_id"]
        audit.record(conn, "rename", "specimen", new_id, mix_id=mix_id, import_id=entry, command=command,
                     details={"renamed_from": old_id, "superseded_id": sup})
        if snap["attached"]["gmb_results"]:
            audit.record(conn, "rename", "gmb", new_id, mix_id=mix_id, import_id=entry, command=command,
                         details={"renamed_from": old_id, "superseded_id": sup})
    return {"renamed": old_id, "to": new_id, "superseded_id": sup, "entry": entry}


def delete(conn: sqlite3.Connection, target: str, reason: str | None, *, rice: str | None = None, gmb: bool = False,
           sample: str | None = None, command: str | None = None) -> dict:
    """Delete a specimen (with its Gmb), a mix without specimens or production samples (with
    its Rice results), one Rice result of a mix (``rice``: its sample), one production sample
    of a mix (``sample``: its id, with its sieves) or a specimen's Gmb result (``gmb``). Every
    removed record is kept in ``superseded``; returns what was deleted and where it is kept."""
    command = command or audit.current_command()
    if sum((rice is not None, sample is not None, gmb)) > 1:
        raise InvalidInput(f"delete {target}: give one of rice, sample or gmb")
    kinds = ("mix",) if rice is not None or sample is not None else ("specimen",) if gmb else ("specimen", "mix")
    kind, key = resolve(conn, target, kinds)
    why = _reason(reason, f"delete {key}")
    details = {"reason": why}
    with transaction(conn):
        if rice is not None:
            row = conn.execute("SELECT * FROM gmm_results WHERE mix_id = ? AND sample = ?", (key, rice)).fetchone()
            if row is None:
                samples = ", ".join(r[0] for r in conn.execute("SELECT sample FROM gmm_results WHERE mix_id = ?", (key,)))
                raise NotFound(f"mix {key} has no Rice result '{rice}'; expected one of: {samples or 'none'}")
            kept = [_remove_row(conn, "gmm", f"{key} / {rice}", row, command, details, f"delete Rice {key} / {rice}")]
        elif sample is not None:
            row = conn.execute("SELECT * FROM production_samples WHERE mix_id = ? AND sample = ?", (key, sample)).fetchone()
            if row is None:
                samples = ", ".join(r[0] for r in conn.execute(
                    "SELECT sample FROM production_samples WHERE mix_id = ? ORDER BY sample", (key,)))
                raise NotFound(f"mix {key} has no production sample '{sample}'; expected one of: {samples or 'none'}")
            kept = [_remove_row(conn, "sample", f"{key} / {sample}", row, command, details,
                                f"delete production sample {key} / {sample}")]
        elif gmb:
            row = conn.execute("SELECT * FROM gmb_results WHERE specimen_id = ?", (key,)).fetchone()
            if row is None:
                raise NotFound(f"specimen {key} has no Gmb result; nothing to delete")
            kept = [_remove_row(conn, "gmb", key, row, command, details, f"delete Gmb {key}")]
        elif kind == "specimen":
            snap = specimen_snapshot(conn, key)
            entry = _entry(conn, "delete", f"delete specimen {key}", snap, {"specimen": 1}, command)
            kept = [remove_specimen(conn, key, entry, command, details)]
        else:
            count = conn.execute("SELECT count(*) FROM specimens WHERE mix_id = ?", (key,)).fetchone()[0]
            if count:
                raise InvalidInput(f"mix {key} has {count} specimen{'s' if count > 1 else ''}; expected a mix without "
                                   "specimens (delete or rename its specimens first)")
            count = conn.execute("SELECT count(*) FROM production_samples WHERE mix_id = ?", (key,)).fetchone()[0]
            if count:
                raise InvalidInput(f"mix {key} has {count} production sample{'s' if count > 1 else ''}; expected a mix "
                                   "without production samples (delete them first: --sample ID)")
            kept = [_remove_row(conn, "gmm", f"{key} / {r['sample']}", r, command, details, f"delete mix {key}")
                    for r in conn.execute("SELECT * FROM gmm_results WHERE mix_id = ?", (key,)).fetchall()]
            row = conn.execute("SELECT * FROM mixes WHERE id = ?", (key,)).fetchone()
            kept.append(_remove_row(conn, "mix", key, row, command, details, f"delete mix {key}"))
    entity = "gmm" if rice is not None else "sample" if sample is not None else "gmb" if gmb else kind
    part = rice if rice is not None else sample
    return {"deleted": entity, "id": f"{key} / {part}" if part is not None else key, "reason": why, "superseded_ids": kept}


def _remove_row(conn, entity: str, key: str, row: sqlite3.Row, command: str, details: dict, label: str) -> int:
    snap = _snapshot(conn, entity, row)
    entry = _entry(conn, "delete", label, snap, {entity: 1}, command)
    sup = conn.execute("INSERT INTO superseded (entity, entity_id, replaced_by, snapshot) VALUES (?,?,?,?)",
                       (entity, key, entry, json.dumps(snap, default=str))).lastrowid
    audit.record(conn, "delete", entity, key, import_id=entry, command=command, replaced={"superseded_id": sup},
                 details=details)
    table, where = {"mix": ("mixes", "id = ?"), "gmm": ("gmm_results", "mix_id = ? AND sample = ?"),
                    "sample": ("production_samples", "mix_id = ? AND sample = ?"),  # its sieves cascade
                    "gmb": ("gmb_results", "specimen_id = ?")}[entity]
    conn.execute(f"DELETE FROM {table} WHERE {where}", tuple(key.split(" / ", 1)) if entity in ("gmm", "sample") else (key,))
    return sup
