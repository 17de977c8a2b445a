"""The SQLite store: connection settings and schema migrations.

Every connection has foreign keys on, WAL journaling and a busy timeout. The schema lives as
reviewed SQL in ``schemas/NNN_name.sql``; ``PRAGMA user_version`` holds the number of the
last file applied. Transactions are explicit (``BEGIN IMMEDIATE`` … ``COMMIT``): the Python
connection runs in autocommit mode so that nothing commits behind our back.
"""

from __future__ import annotations

import os
import re
import sqlite3
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from labtool.errors import LabtoolError

SCHEMA_DIR = Path(__file__).resolve().parents[2] / "schemas"
DEFAULT_DB_PATH = "labtool.db"
BUSY_TIMEOUT_MS = 30_000


def schema_files() -> list[tuple[int, Path]]:
    """Migration files in order: (version, path) for ``schemas/NNN_*.sql``."""
    found = []
    for path in SCHEMA_DIR.glob("*.sql"):
        m = re.match(r"(\d{3})_", path.name)
        if m:
            found.append((int(m.group(1)), path))
    found.sort()
    versions = [v for v, _ in found]
    if versions != list(range(1, len(versions) + 1)):
        raise RuntimeError(f"schema files in {SCHEMA_DIR} are not numbered 001, 002, ...: {versions}")
    return found


def latest_schema_version() -> int:
    return len(schema_files())


def resolve_db_path(db_path: str | os.PathLike | None) -> Path:
    """``--db`` if given, else ``$LABTOOL_DB``, else ``./labtool.db``."""
    return Path(db_path or os.environ.get("LABTOOL_DB") or DEFAULT_DB_PATH)


def connect(db_path: str | os.PathLike | None = None, *, migrate: bool = True) -> sqlite3.Connection:
    """Open (creating if needed) the store and bring its schema up to date."""
    path = resolve_db_path(db_path)
    if path.exists() and path.is_dir():
        raise LabtoolError(f"{path}: is a folder; expected a labtool store file (--db PATH)")
    if not path.parent.exists():
        raise LabtoolError(f"{path}: folder {path.parent} does not exist; expected a writable folder for the store")
    try:
        conn = sqlite3.connect(path, isolation_level=None, timeout=BUSY_TIMEOUT_MS / 1000)
        conn.row_factory = sqlite3.Row
        conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        conn.execute("PRAGMA foreign_keys = ON")
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if mode.lower() != "wal" and str(path) != ":memory:":
            conn.execute("PRAGMA synchronous = FULL")
    except sqlite3.DatabaseError as exc:
        raise LabtoolError(f"{path}: cannot open as a labtool store ({exc}); expected an SQLite file made by labtool") from exc
    if migrate:
        migrate_schema(conn, path)
    return conn


def migrate_schema(conn: sqlite3.Connection, path: Path | str = "store") -> int:
    """Apply the migrations the store lacks, each in its own transaction. Returns the version."""
    current = conn.execute("PRAGMA user_version").fetchone()[0]
    files = schema_files()
    if current > len(files):
        raise LabtoolError(
            f"{path}: store schema version {current} is newer than this labtool knows ({len(files)}); "
            "expected a store made by this or an older version (upgrade labtool)"
        )
    for version, sql_path in files[current:]:
        sql = sql_path.read_text(encoding="utf-8")
        try:
            conn.execute("BEGIN IMMEDIATE")
            # executescript would commit first; run statement by statement inside our transaction.
            for statement in split_sql(sql):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {version}")
            conn.execute("COMMIT")
        except sqlite3.OperationalError as exc:
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise LabtoolError(f"{path}: cannot apply schema {sql_path.name} ({exc}); expected a writable store") from exc
    return len(files)


def split_sql(script: str) -> list[str]:
    """Split a schema file into statements (the files hold no semicolons inside literals)."""
    without_comments = "\n".join(line.split("--", 1)[0] for line in script.splitlines())
    return [s.strip() for s in without_comments.split(";") if s.strip()]


@contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One write transaction: everything inside commits together or not at all."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    else:
        conn.execute("COMMIT")
