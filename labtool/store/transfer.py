"""Moving a store between engines (``labtool migrate --to URL`` / ``--from URL``) and comparing
two stores table by table (``labtool check --against STORE``).

A copy takes every row of every table: records, superseded records, calibration versions,
exclusions, DEM runs and the audit trail, ids as they are. The target must hold a labtool
schema and no data (a new file, or a database after ``labtool server init``): its own
migration rows in ``audit_log`` are all it may have. Source rows of ``audit_log`` follow those
with new ids in their order (nothing refers to an audit row's id); one more row records the
copy itself (action ``migrate``, entity ``store``). Everything is written in one transaction
on the target: a copy is complete or absent. Both stores are brought to this labtool's schema
version first.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from labtool.errors import Problem, StoreError
from labtool.store import audit
from labtool.store.db import connect, db_file, rollback_quietly

TABLES = ("imports", "mixes", "gradations", "specimens", "gyrations", "gmm_results", "gmb_results", "superseded",
          "production_samples", "production_sieves", "specimen_exclusions", "calibrations", "calibration_parameters",
          "calibration_specimens", "active_calibration", "dem_runs", "dem_phi", "audit_log")
"""Every table of the schema, each after the tables it refers to."""

ORDER = {"imports": "id", "superseded": "id", "audit_log": "id", "mixes": "id", "specimens": "id",
         "gradations": "mix_id, sieve_mm", "gyrations": "specimen_id, n", "gmm_results": "mix_id, sample",
         "gmb_results": "specimen_id", "production_samples": "mix_id, sample",
         "production_sieves": "mix_id, sample, sieve_mm", "specimen_exclusions": "specimen_id",
         "calibrations": "version", "calibration_parameters": "version, name",
         "calibration_specimens": "version, specimen_id", "active_calibration": "slot", "dem_runs": "id",
         "dem_phi": "run_id, gyration"}
"""A total order of each table's rows (its primary key)."""

BATCH_ROWS = 5_000


def _columns(conn, table: str) -> list[str]:
    cursor = conn.execute(f"SELECT * FROM {table} WHERE 1 = 0")
    return [d[0] for d in cursor.description]


def _rows(conn, table: str, columns: list[str]):
    return conn.execute(f"SELECT {', '.join(columns)} FROM {table} ORDER BY {ORDER[table]}")


def _holds_data(conn) -> list[str]:
    """The tables of ``conn`` holding rows beyond a new store's own (its migration rows)."""
    full = [t for t in TABLES if t != "audit_log" and conn.execute(f"SELECT 1 FROM {t} LIMIT 1").fetchone()]
    if conn.execute("SELECT 1 FROM audit_log WHERE action <> 'migrate' LIMIT 1").fetchone():
        full.append("audit_log")
    return full


def copy_store(source: str, target: str, *, target_name: str | None = None) -> dict:
    """Copy every row of the store ``source`` into the new store ``target`` (file paths or
    PostgreSQL URLs). Returns ``{"from", "to", "rows": {table: n}}``; raises StoreError, with
    ``target`` unchanged, when it already holds data. ``target_name``: the name the copy's
    audit row gives the target (a file written under a temporary name, then renamed)."""
    src = connect(source, create=False)
    try:
        dst = connect(target, create=True)
    except BaseException:
        src.close()
        raise
    try:
        _read_snapshot(src)  # every table as of one moment, while others go on writing
        return copy_into(src, dst, target_name=target_name)
    finally:
        src.close()
        dst.close()


def copy_into(src, dst, *, target_name: str | None = None) -> dict:
    """Copy every row of the open store ``src`` (read in one snapshot or under its write lock:
    the caller's transaction) into the new store ``dst``, in one transaction on ``dst`` with
    the audit row of the copy. Returns ``{"from", "to", "rows": {table: n}}``; a ``dst``
    holding data is refused and left as it was."""
    src_name, dst_name = db_file(src), target_name or db_file(dst)
    full = _holds_data(dst)
    if full:
        raise StoreError([Problem(dst_name, f"already holds data ({', '.join(full)}); expected a new store "
                                  "(a new file, or a database after 'labtool server init') (nothing was copied)")])
    dst.execute("BEGIN IMMEDIATE")
    try:
        counts = copy_rows(src, dst)
        audit.record(dst, "migrate", "store", "copy", details={"from": src_name, "to": dst_name, "rows": counts})
        dst.execute("COMMIT")
    except BaseException:
        rollback_quietly(dst)
        raise
    return {"from": src_name, "to": dst_name, "rows": counts}


def copy_rows(src, dst) -> dict[str, int]:
    """Every row of every table of ``src`` appended to ``dst`` inside ``dst``'s open write
    transaction (ids as they are; audit rows get new ids in their order). Returns the rows
    copied per table."""
    counts: dict[str, int] = {}
    for table in TABLES:
        columns = _columns(src, table)
        if table == "audit_log":
            columns = [c for c in columns if c != "id"]
        insert = (f"INSERT INTO {table} ({', '.join(columns)}) VALUES ({', '.join('?' * len(columns))})")
        cursor = _rows(src, table, columns)
        n = 0
        while batch := cursor.fetchmany(BATCH_ROWS):
            dst.executemany(insert, [tuple(r) for r in batch])
            n += len(batch)
        counts[table] = n
    if getattr(dst, "engine", "sqlite") == "postgresql":
        for table in ("imports", "superseded"):  # identity columns continue after the copied ids
            dst.execute(f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), "
                        f"coalesce((SELECT max(id) FROM {table}), 0) + 1, false)")
    return counts


def _read_snapshot(conn) -> None:
    """Start a read-only transaction: what follows reads one consistent state of the store."""
    if getattr(conn, "engine", "sqlite") == "postgresql":
        conn.raw.execute("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY")
    else:
        conn.execute("BEGIN")  # deferred: SQLite's snapshot of the WAL from the first read on


def _value(v: Any) -> Any:
    """A value as both engines give it back: floats to their shortest repr (17 digits hold a
    double exactly), everything else as is."""
    return repr(float(v)) if isinstance(v, float) else v


def table_digest(conn, table: str) -> tuple[int, str]:
    """(rows, sha256 of the rows in key order). ``audit_log`` without ids and without its
    ``migrate`` rows: schema migrations and copies are each store's own events (a new store
    records its migrations, a copy adds a row); the history of the records is compared."""
    columns = _columns(conn, table)
    rows = _rows(conn, table, columns).fetchall()
    if table == "audit_log":
        at = columns.index("id")
        keep = [i for i in range(len(columns)) if i != at]
        rows = [r for r in rows if r[columns.index("action")] != "migrate"]
        rows = [tuple(r[i] for i in keep) for r in rows]
    h = hashlib.sha256()
    for r in rows:
        h.update(json.dumps([_value(v) for v in r], default=str).encode())
    return len(rows), h.hexdigest()


def compare_stores(a: str, b: str) -> list[dict]:
    """Table by table: ``{"table", "rows": (a, b), "same": bool}`` for the stores ``a`` and ``b``."""
    out = []
    ca = connect(a, create=False)
    try:
        cb = connect(b, create=False)
        try:
            for table in TABLES:
                (na, da), (nb, db) = table_digest(ca, table), table_digest(cb, table)
                out.append({"table": table, "rows": (na, nb), "same": da == db})
        finally:
            cb.close()
    finally:
        ca.close()
    return out
