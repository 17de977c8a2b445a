"""The schema objects of a store on either engine, in one form both engines share.

On SQLite, ``labtool check`` compares the text of every object in ``sqlite_master`` with what
the schema files create (labtool.store.db.schema_differences). A server keeps no such text;
its catalog is compared instead: the tables (columns with type, NOT NULL and default, primary
and foreign keys), indexes, views (their columns) and triggers (table, timing, event), read
from PostgreSQL's catalog (:func:`pg_catalog`), against the same read of an SQLite store
migrated by the schema files (:func:`sqlite_catalog`); and each trigger's function and
arguments, and each function's body, against the text of ``schemas/postgresql/NNN_*.sql``.
The two readers agree on a store made by labtool (tests/test_pg_schema.py), so a difference
is an object changed on the server outside labtool.
"""

from __future__ import annotations

import functools
import re
import sqlite3

SQLITE_TYPES = {"INTEGER": "bigint", "REAL": "double precision", "TEXT": "text"}
"""SQLite's column types as PostgreSQL's catalog names them (schemas/postgresql/)."""


def sqlite_catalog(conn: sqlite3.Connection) -> dict:
    """Tables, columns, primary and foreign keys, indexes, views and triggers of an SQLite store."""
    objects = conn.execute("SELECT type, name, tbl_name, sql FROM sqlite_master").fetchall()
    tables = sorted(n for t, n, _, _ in objects if t == "table" and not n.startswith("sqlite_"))
    cat: dict = {"tables": tables, "columns": {}, "primary_keys": {}, "foreign_keys": {}}
    for table in tables:
        info = conn.execute(f"PRAGMA table_info({table})").fetchall()
        cat["columns"][table] = [(c[1], SQLITE_TYPES.get(c[2], c[2]), bool(c[3]) or c[5] > 0, c[4]) for c in info]
        cat["primary_keys"][table] = [c[1] for c in sorted((c for c in info if c[5]), key=lambda c: c[5])]
        fks: dict = {}
        for fk in conn.execute(f"PRAGMA foreign_key_list({table})"):
            fks.setdefault(fk[0], [fk[2], [], [], fk[6]])
            fks[fk[0]][1].append(fk[3])
            fks[fk[0]][2].append(fk[4])
        cat["foreign_keys"][table] = sorted((t, tuple(f), tuple(r), d) for t, f, r, d in fks.values())
    cat["indexes"] = sorted((n, tbl, tuple(r[2] for r in conn.execute(f"PRAGMA index_info({n})")))
                            for t, n, tbl, sql in objects if t == "index" and sql is not None)
    cat["views"] = {n: [c[1] for c in conn.execute(f"PRAGMA table_info({n})")] for t, n, _, _ in objects if t == "view"}
    triggers = {}
    for t, n, _tbl, sql in objects:
        if t == "trigger":
            m = re.search(r"\b(BEFORE|AFTER)\s+(UPDATE|DELETE|INSERT)\s+ON\s+(\w+)", sql, re.IGNORECASE)
            triggers[n] = (m.group(3), m.group(1).upper(), m.group(2).upper()) if m else (None, None, None)
    cat["triggers"] = triggers
    return cat


def pg_catalog(conn, skip_tables: frozenset[str] = frozenset()) -> dict:
    """The same read of a store on PostgreSQL (its ``public`` schema), without ``skip_tables``."""
    q = conn.execute
    tables = sorted(r[0] for r in q("SELECT tablename FROM pg_tables WHERE schemaname = 'public'")
                    if r[0] not in skip_tables)
    cat: dict = {"tables": tables, "columns": {}, "primary_keys": {}, "foreign_keys": {}}
    for table in tables:
        cols = q("SELECT column_name, data_type, is_nullable = 'NO', column_default, is_identity = 'YES' "
                 "FROM information_schema.columns WHERE table_schema = 'public' AND table_name = ? "
                 "ORDER BY ordinal_position", (table,)).fetchall()
        # defaults as SQLite reports them: the literal's text ('{}'::text -> '{}')
        cat["columns"][table] = [(c[0], c[1], c[2], None if c[3] is None else c[3].split("::")[0]) for c in cols]
        cat["primary_keys"][table] = [r[0] for r in q(
            "SELECT a.attname FROM pg_index i JOIN pg_attribute a ON a.attrelid = i.indrelid "
            "AND a.attnum = ANY(i.indkey) WHERE i.indrelid = ?::regclass AND i.indisprimary "
            "ORDER BY array_position(i.indkey, a.attnum)", (table,))]
        fks = q("SELECT c.confrelid::regclass::text, "
                "ARRAY(SELECT attname FROM unnest(c.conkey) WITH ORDINALITY k(n, o) JOIN pg_attribute "
                "ON attrelid = c.conrelid AND attnum = k.n ORDER BY k.o), "
                "ARRAY(SELECT attname FROM unnest(c.confkey) WITH ORDINALITY k(n, o) JOIN pg_attribute "
                "ON attrelid = c.confrelid AND attnum = k.n ORDER BY k.o), c.confdeltype "
                "FROM pg_constraint c WHERE c.contype = 'f' AND c.conrelid = ?::regclass", (table,)).fetchall()
        actions = {"a": "NO ACTION", "c": "CASCADE", "r": "RESTRICT", "n": "SET NULL", "d": "SET DEFAULT"}
        cat["foreign_keys"][table] = sorted((t, tuple(f), tuple(r), actions[d]) for t, f, r, d in fks)
    cat["indexes"] = sorted(
        (r[0], r[1], tuple(r[2])) for r in q(
            "SELECT ic.relname, t.relname, ARRAY(SELECT a.attname FROM unnest(i.indkey) WITH ORDINALITY k(n, o) "
            "JOIN pg_attribute a ON a.attrelid = i.indrelid AND a.attnum = k.n ORDER BY k.o) "
            "FROM pg_index i JOIN pg_class ic ON ic.oid = i.indexrelid JOIN pg_class t ON t.oid = i.indrelid "
            "JOIN pg_namespace s ON s.oid = t.relnamespace "
            "WHERE s.nspname = 'public' AND NOT i.indisprimary AND NOT i.indisunique"))
    cat["views"] = {r[0]: [c[0] for c in q("SELECT column_name FROM information_schema.columns WHERE "
                                           "table_schema = 'public' AND table_name = ? ORDER BY ordinal_position",
                                           (r[0],))]
                    for r in q("SELECT viewname FROM pg_views WHERE schemaname = 'public'")}
    # pg_trigger, not information_schema.triggers: that one hides the triggers of tables the
    # user may only read (a technician's calibrations), this one shows every user
    cat["triggers"] = {r[0]: (r[1], r[2], r[3]) for r in q(
        "SELECT t.tgname, c.relname, CASE WHEN t.tgtype & 2 <> 0 THEN 'BEFORE' WHEN t.tgtype & 64 <> 0 "
        "THEN 'INSTEAD OF' ELSE 'AFTER' END, CASE WHEN t.tgtype & 4 <> 0 THEN 'INSERT' WHEN t.tgtype & 8 <> 0 "
        "THEN 'DELETE' WHEN t.tgtype & 16 <> 0 THEN 'UPDATE' ELSE 'TRUNCATE' END "
        "FROM pg_trigger t JOIN pg_class c ON c.oid = t.tgrelid JOIN pg_namespace n ON n.oid = c.relnamespace "
        "WHERE n.nspname = 'public' AND NOT t.tgisinternal")}
    return cat


def _objects(cat: dict) -> dict[tuple[str, str], object]:
    """A catalog as (type, name) -> its definition, the form of labtool.store.db.schema_differences."""
    out: dict[tuple[str, str], object] = {}
    for t in cat["tables"]:
        out[("table", t)] = (cat["columns"][t], cat["primary_keys"][t], cat["foreign_keys"][t])
    for name, table, columns in cat["indexes"]:
        out[("index", name)] = (table, columns)
    for name, columns in cat["views"].items():
        out[("view", name)] = columns
    for name, definition in cat["triggers"].items():
        out[("trigger", name)] = definition
    return out


@functools.lru_cache(maxsize=None)
def expected_objects(version: int) -> dict[tuple[str, str], object]:
    """What the schema files up to ``version`` make, read from an in-memory SQLite store."""
    from labtool.store.db import migrate_schema

    conn = sqlite3.connect(":memory:", isolation_level=None)
    try:
        migrate_schema(conn, "reference store", upto=version)
        return _objects(sqlite_catalog(conn))
    finally:
        conn.close()


_FUNCTION = re.compile(r"CREATE\s+(?:OR\s+REPLACE\s+)?FUNCTION\s+(\w+)\s*\(.*?\bAS\s+\$\$(.*?)\$\$", re.IGNORECASE | re.DOTALL)
_TRIGGER = re.compile(r"CREATE\s+TRIGGER\s+(\w+)\b.*?\bEXECUTE\s+(?:FUNCTION|PROCEDURE)\s+(\w+)\s*\((.*?)\)\s*;",
                      re.IGNORECASE | re.DOTALL)


def _literals(text: str) -> tuple[str, ...]:
    """The SQL string literals of a trigger's argument list."""
    return tuple(m.replace("''", "'") for m in re.findall(r"'((?:[^']|'')*)'", text))


@functools.lru_cache(maxsize=None)
def expected_pg_code(version: int) -> tuple[dict[str, str], dict[str, tuple[str, tuple[str, ...]]]]:
    """The functions (name -> body) and triggers (name -> (function, arguments)) the
    PostgreSQL schema files up to ``version`` create; a later file's definition replaces an
    earlier one, a DROP removes it."""
    from labtool.store.engine import pg_schema_files

    functions: dict[str, str] = {}
    triggers: dict[str, tuple[str, tuple[str, ...]]] = {}
    for _v, sql_file in pg_schema_files()[:version]:
        text = sql_file.read_text(encoding="utf-8")
        for name in re.findall(r"DROP\s+TRIGGER\s+(?:IF\s+EXISTS\s+)?(\w+)", text, re.IGNORECASE):
            triggers.pop(name, None)
        for name in re.findall(r"DROP\s+FUNCTION\s+(?:IF\s+EXISTS\s+)?(\w+)", text, re.IGNORECASE):
            functions.pop(name, None)
        functions.update({m.group(1): m.group(2) for m in _FUNCTION.finditer(text)})
        triggers.update({m.group(1): (m.group(2), _literals(m.group(3))) for m in _TRIGGER.finditer(text)})
    return functions, triggers


def pg_schema_differences(conn, version: int) -> list[tuple[str, str, str]]:
    """The store on a server against schema ``version``: (what, type, name) with what 'extra',
    'missing' or 'changed', as labtool.store.db.schema_differences gives them on SQLite."""
    from labtool.store.engine import VERSION_TABLE

    expected, present = expected_objects(version), _objects(pg_catalog(conn, frozenset({VERSION_TABLE})))
    found = [("extra", *k) for k in present.keys() - expected.keys()]
    found += [("missing", *k) for k in expected.keys() - present.keys()]
    found += [("changed", *k) for k in present.keys() & expected.keys() if present[k] != expected[k]]
    functions, triggers = expected_pg_code(version)
    bodies = {r[0]: r[1] for r in conn.execute(
        "SELECT p.proname, p.prosrc FROM pg_proc p JOIN pg_namespace n ON n.oid = p.pronamespace "
        "WHERE n.nspname = 'public'")}
    found += [("extra", "function", f) for f in bodies.keys() - functions.keys()]
    found += [("missing", "function", f) for f in functions.keys() - bodies.keys()]
    found += [("changed", "function", f) for f in bodies.keys() & functions.keys() if bodies[f] != functions[f]]
    changed = {k[2] for k in found if k[0] == "changed" and k[1] == "trigger"}
    for name, function, args in conn.execute(
            "SELECT t.tgname, p.proname, t.tgargs FROM pg_trigger t JOIN pg_proc p ON p.oid = t.tgfoid "
            "JOIN pg_class c ON c.oid = t.tgrelid JOIN pg_namespace n ON n.oid = c.relnamespace "
            "WHERE n.nspname = 'public' AND NOT t.tgisinternal").fetchall():
        given = tuple(bytes(args).decode("utf-8").split("\0")[:-1])  # each argument ends in a NUL byte
        if name in triggers and name not in changed and triggers[name] != (function, given):
            found.append(("changed", "trigger", name))
    return sorted(found, key=lambda d: (d[0], d[1], d[2]))

