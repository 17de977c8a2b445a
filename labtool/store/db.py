"""The SQLite store: connection settings and schema migrations.

Every connection has foreign keys on, WAL journaling and a busy timeout. The schema lives as
reviewed SQL in ``schemas/NNN_name.sql`` (installed as the package ``labtool.schemas``, read with
``importlib.resources``, so an installed wheel migrates without the checkout); ``PRAGMA user_version`` holds the number of the
last file applied. Transactions are explicit (``BEGIN IMMEDIATE`` … ``COMMIT``): the Python
connection runs in autocommit mode so that nothing commits behind our back.
"""

from __future__ import annotations

import functools
import importlib.resources
import os
import random
import re
import signal
import sqlite3
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from labtool.errors import Problem, StoreError
from labtool.store.engine import is_server_url

SCHEMA_PACKAGE = "labtool.schemas"
DEFAULT_DB_PATH = "labtool.db"
BUSY_TIMEOUT_MS = 30_000
BUSY_RETRY_SECONDS = 120.0
"""How long ``begin_immediate`` keeps retrying a busy store (on top of each attempt's busy
timeout) before telling the user which store is busy."""
QUERY_TIME_LIMIT_S = 120.0
"""The longest one statement may run under :func:`query_time_limit` (``check`` and
``restore-backup``): labtool's own queries over a store of a million gyration rows take
seconds; a file whose SQL does not end is stopped here."""
LABTOOL_TABLES = frozenset({"imports", "mixes", "specimens", "gyrations", "gradations", "gmm_results", "gmb_results"})
"""The tables of ``schemas/001_initial.sql``: a file holding none of them is not a labtool store."""
SQLITE_STAT_TABLES = frozenset({"sqlite_stat1", "sqlite_stat2", "sqlite_stat3", "sqlite_stat4"})
"""Tables SQLite's ANALYZE makes (planner statistics, no SQL of their own): not compared."""


def schema_files():
    """Migration files in order: (version, file) for ``schemas/NNN_*.sql``.

    Each file is an ``importlib.resources`` Traversable (``.name``, ``.read_text()``). Raises
    RuntimeError when the package holds no schema file (a broken installation: a store opened
    then would have no tables) or when the numbers are not 001, 002, ... without a gap."""
    try:
        folder = importlib.resources.files(SCHEMA_PACKAGE)
    except ModuleNotFoundError as exc:
        raise RuntimeError(f"labtool is installed without its schemas ({SCHEMA_PACKAGE} is missing); "
                           "expected the SQL files of schemas/ inside the package (reinstall labtool)") from exc
    found = []
    for item in folder.iterdir():
        m = re.match(r"(\d{3})_.*\.sql$", item.name)
        if m and item.is_file():
            found.append((int(m.group(1)), item))
    found.sort(key=lambda vf: vf[0])
    if not found:
        raise RuntimeError(f"no schema files (NNN_name.sql) in {folder}; expected the SQL files of schemas/ "
                           "inside the package (reinstall labtool)")
    versions = [v for v, _ in found]
    if versions != list(range(1, len(versions) + 1)):
        raise RuntimeError(f"schema files in {folder} are not numbered 001, 002, ...: {versions}")
    return found


def latest_schema_version() -> int:
    """The schema version this labtool brings a store to: the number of schema files.

    Returns
    -------
    int

    Raises
    ------
    RuntimeError
        No schema files in the installation, or numbers with a gap (see :func:`schema_files`).
    """
    return len(schema_files())


def resolve_db_path(db_path: str | os.PathLike | None) -> Path:
    """``--db`` if given, else ``$LABTOOL_DB``, else ``./labtool.db``."""
    return Path(db_path or os.environ.get("LABTOOL_DB") or DEFAULT_DB_PATH)


def resolve_db_target(db_path: str | os.PathLike | None) -> Path | str:
    """As :func:`resolve_db_path`, but a PostgreSQL URL (given or in ``$LABTOOL_DB``) stays text."""
    target = db_path if db_path is not None else os.environ.get("LABTOOL_DB")
    return str(target) if is_server_url(target) else resolve_db_path(db_path)


MISSING_STORE_HINT = ("expected an existing store (check --db or LABTOOL_DB, or create one with 'labtool import' "
                      "or labtool.open(path, create=True))")


def connect(db_path: str | os.PathLike | None = None, *, migrate: bool = True, create: bool = True) -> sqlite3.Connection:
    """Open the store and bring its schema up to date.

    Parameters
    ----------
    db_path : str or path-like, optional
        The store file (default ``$LABTOOL_DB``, else ``./labtool.db``), or a PostgreSQL URL
        (``postgresql://user@host/dbname``: labtool.store.engine).
    migrate : bool
        Apply the schema migrations the store lacks.
    create : bool
        Make a new store when the file does not exist; when false, a missing file is a
        StoreError (a mistyped path is not quietly made into an empty store).
    """
    if is_server_url(db_path if db_path is not None else os.environ.get("LABTOOL_DB")):
        from labtool.store.engine import connect_pg

        return connect_pg(str(db_path or os.environ["LABTOOL_DB"]), migrate=migrate, create=create)  # type: ignore[return-value]
    path = resolve_db_path(db_path)
    if not create and not path.exists():
        raise StoreError([Problem(str(path), f"no labtool store here; {MISSING_STORE_HINT}")])
    if migrate:
        schema_files()  # a broken installation fails here, before it makes an empty store file
    if path.exists() and path.is_dir():
        raise StoreError(f"{path}: is a folder; expected a labtool store file (--db PATH)")
    if not path.parent.exists():
        raise StoreError(f"{path}: folder {path.parent} does not exist; expected a writable folder for the store")
    try:
        conn = sqlite3.connect(path, isolation_level=None, timeout=BUSY_TIMEOUT_MS / 1000)
    except sqlite3.Error as exc:
        raise store_error(path, exc, "cannot open the store") from exc
    try:
        conn.row_factory = sqlite3.Row
        conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        conn.execute("PRAGMA foreign_keys = ON")
        _refuse_foreign(conn, path)  # before the first write: another program's file stays as it was
        _retry_busy(lambda: conn.execute("PRAGMA journal_mode = WAL").fetchone())
        # FULL: a commit is on disk before the command reports it (a power cut, not only a
        # killed process, keeps every committed import).
        conn.execute("PRAGMA synchronous = FULL")
    except sqlite3.DatabaseError as exc:
        conn.close()
        if _kind(exc) in ("readonly", "full", "cantopen", "ioerr"):
            raise store_error(path, exc, "cannot open the store") from exc
        raise StoreError(f"{path}: cannot open as a labtool store ({exc}); expected an SQLite file made by labtool") from exc
    if migrate:
        try:
            migrate_schema(conn, path)
        except BaseException:
            conn.close()
            raise
    return conn


def _refuse_foreign(conn: sqlite3.Connection, path: Path) -> None:
    """Refuse a file that holds tables, views or triggers but none of labtool's tables (another
    program's SQLite file); an empty or new file becomes a store. Reads only."""
    names = _retry_busy(lambda: [r[0] for r in conn.execute("SELECT name FROM sqlite_master ORDER BY rowid")])
    if names and not LABTOOL_TABLES & set(names):
        shown = ", ".join(_short(n) for n in names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise StoreError([Problem(str(path), f"is an SQLite file of another program ({shown}; none of labtool's "
                                    "tables); expected a labtool store or a new file (nothing was changed)")])


def _short(name: str, n: int = 60) -> str:
    """A schema object's name for a message: at most ``n`` characters."""
    return name if len(name) <= n else name[:n] + "..."


def utils_db(conn: sqlite3.Connection):
    """sqlite-utils over labtool's own connection: inserts and upserts from dicts, and table,
    view and trigger introspection. Writes run inside labtool's open transaction (sqlite-utils
    nests them in a SAVEPOINT when a transaction is open, so nothing commits early); recursive
    triggers stay off, as labtool's triggers are written for."""
    if getattr(conn, "engine", "sqlite") == "postgresql":  # the same inserts and upserts (labtool.store.engine)
        from labtool.store.engine import PgWriter

        return PgWriter(conn)  # type: ignore[arg-type]
    import sqlite_utils

    return sqlite_utils.Database(conn, recursive_triggers=False)


def db_file(conn: sqlite3.Connection) -> str:
    """The file of the connection's main database ('' for an in-memory store); a store on a
    server: its URL, the password masked."""
    if getattr(conn, "engine", "sqlite") == "postgresql":
        return conn.shown  # type: ignore[attr-defined]
    try:
        for row in conn.execute("PRAGMA database_list"):
            if row[1] == "main":
                return row[2] or ":memory:"
    except sqlite3.Error:
        pass
    return "store"


def _kind(exc: BaseException) -> str | None:
    """Classify an SQLite failure the user can act on (None: anything else)."""
    name = getattr(exc, "sqlite_errorname", "") or ""
    text = str(exc).lower()
    if name.startswith("SQLITE_BUSY") or name.startswith("SQLITE_LOCKED") or "database is locked" in text or "database is busy" in text:
        return "busy"
    if name.startswith("SQLITE_READONLY") or "readonly database" in text or "read-only" in text:
        return "readonly"
    if name.startswith("SQLITE_FULL") or "disk is full" in text:
        return "full"
    if name.startswith("SQLITE_CANTOPEN") or "unable to open database" in text:
        return "cantopen"
    if name.startswith("SQLITE_IOERR") or "disk i/o error" in text:
        return "ioerr"
    if name.startswith("SQLITE_CORRUPT") or name.startswith("SQLITE_NOTADB") or "malformed" in text or "not a database" in text:
        return "corrupt"
    return None


def store_error(path: Path | str, exc: BaseException, doing: str = "cannot write to the store") -> StoreError:
    """A StoreError naming the store file and what the user can do about ``exc``."""
    kind = _kind(exc)
    folder = Path(str(path)).parent if str(path) not in ("", ":memory:") else Path(".")
    if kind in ("cantopen", "ioerr") and not _writable(Path(str(path)), folder):
        kind = "readonly"  # SQLite cannot create its -wal/-shm files next to the store
    hint = {
        "readonly": f"the store or its folder {folder} is read-only; expected write permission on both "
                    "(SQLite keeps -wal and -shm files next to the store)",
        "full": f"the disk holding {folder} is full; expected free space (nothing of this command was written)",
        "cantopen": f"the file cannot be opened; expected a readable and writable store in an existing folder {folder}",
        "ioerr": "the disk reported an I/O error; expected a working disk (nothing of this command was written; "
                 "run 'labtool check')",
        "busy": "another labtool process kept the store busy for too long; expected it to finish (retry the command)",
        "corrupt": "the store file is damaged; expected an intact SQLite file (restore the last 'labtool backup')",
    }.get(kind or "", "expected a working labtool store")
    return StoreError([Problem(str(path), f"{doing} ({exc}); {hint}")])


def _writable(path: Path, folder: Path) -> bool:
    try:
        return os.access(folder, os.W_OK) and (not path.exists() or os.access(path, os.W_OK))
    except OSError:
        return True


@contextmanager
def store_errors(conn_or_path, doing: str = "cannot write to the store") -> Iterator[None]:
    """Turn SQLite failures the user can act on (read-only, disk full, busy, damaged) into a
    StoreError naming the store; other SQLite errors pass through unchanged."""
    try:
        yield
    except sqlite3.Error as exc:
        if _kind(exc) is None:
            raise
        path = db_file(conn_or_path) if isinstance(conn_or_path, sqlite3.Connection) else conn_or_path
        raise store_error(path, exc, doing) from exc


def _retry_busy(fn, budget_s: float = BUSY_RETRY_SECONDS):
    """Call ``fn`` and retry while SQLite says busy/locked (SQLite returns SQLITE_BUSY without
    waiting in a few cases, e.g. while another connection recovers or changes the journal
    mode). Jittered backoff, so that waiting processes do not retry in step."""
    deadline = time.monotonic() + budget_s
    delay = 0.005
    while True:
        try:
            return fn()
        except sqlite3.OperationalError as exc:
            if _kind(exc) != "busy" or time.monotonic() >= deadline:
                raise
        time.sleep(delay * (0.5 + random.random()))
        delay = min(delay * 2, 0.5)


def begin_immediate(conn: sqlite3.Connection) -> None:
    """Start a write transaction, waiting (busy timeout, then retries) for other writers.
    Raises a StoreError naming the store if it stays busy or cannot be written."""
    with store_errors(conn, "cannot start a write transaction"):
        _retry_busy(lambda: conn.execute("BEGIN IMMEDIATE"))


def rollback_quietly(conn: sqlite3.Connection) -> None:
    """Roll back if a transaction is open (SQLite may already have rolled back on an I/O or
    disk-full error)."""
    if conn.in_transaction:
        try:
            conn.execute("ROLLBACK")
        except Exception:  # sqlite3.Error, or the server's connection already gone
            pass


def migrate_schema(conn: sqlite3.Connection, path: Path | str = "store", *, upto: int | None = None) -> int:
    """Apply the migrations the store lacks, each in its own transaction. Returns the version.

    The version is read again inside each write transaction: several processes opening a new
    store at once apply every migration exactly once. ``upto`` stops at that version (tests
    build stores of earlier versions with it)."""
    files = schema_files()
    if upto is not None:
        files = files[:upto]

    def version_now() -> int:
        return conn.execute("PRAGMA user_version").fetchone()[0]

    with store_errors(path, "cannot read the store's schema version"):
        current = version_now()
    if current > len(files):
        raise StoreError(
            f"{path}: store schema version {current} is newer than this labtool knows ({len(files)}); "
            "expected a store made by this or an older version (upgrade labtool)"
        )
    for version, sql_path in files[current:]:
        sql = sql_path.read_text(encoding="utf-8")
        try:
            begin_immediate(conn)
            before = version_now()
            if before >= version:  # another process applied it meanwhile
                conn.execute("COMMIT")
                continue
            # executescript would commit first; run statement by statement inside our transaction.
            for statement in split_sql(sql):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {version}")
            if _has_table(conn, "audit_log"):
                from labtool.store import audit
                audit.record(conn, "migrate", "store", "schema", details={"from_version": before, "to_version": version,
                                                                          "file": sql_path.name})
            conn.execute("COMMIT")
        except sqlite3.Error as exc:
            rollback_quietly(conn)
            raise StoreError(f"{path}: cannot apply schema {sql_path.name} ({exc}); expected a writable store") from exc
        except BaseException:
            rollback_quietly(conn)
            raise
    return len(files)


def has_table(conn: sqlite3.Connection, name: str) -> bool:
    """Whether the store holds table ``name`` (either engine)."""
    if getattr(conn, "engine", "sqlite") == "postgresql":
        return conn.execute("SELECT to_regclass(?) IS NOT NULL", (name,)).fetchone()[0] is True
    return conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)).fetchone() is not None


_has_table = has_table


def split_sql(script: str) -> list[str]:
    """Split a schema file into complete statements.

    Pieces between semicolons are joined until SQLite calls them a complete statement, so a
    trigger body (``BEGIN ... ; ... END``), a semicolon in a literal or in a comment is kept
    whole. Pieces holding only comments are dropped."""
    statements, buffer = [], ""
    for piece in script.split(";"):
        buffer += piece + ";"
        if sqlite3.complete_statement(buffer):
            if _strip_comments(buffer).strip(" \t\r\n;"):
                statements.append(buffer.strip())
            buffer = ""
    if _strip_comments(buffer).strip(" \t\r\n;"):
        raise RuntimeError(f"incomplete SQL statement at the end of a schema file: {buffer.strip()[:80]!r}")
    return statements


def _strip_comments(sql: str) -> str:
    """The SQL without ``--`` line comments (only to tell empty pieces; not for execution)."""
    return "\n".join(line.split("--", 1)[0] for line in sql.splitlines())


@contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One write transaction: everything inside commits together or not at all. Busy stores
    are waited for; read-only, full or failing disks become a StoreError naming the store."""
    begin_immediate(conn)
    try:
        with store_errors(conn):
            yield conn
            conn.execute("COMMIT")
    except BaseException:
        rollback_quietly(conn)
        raise


# ------------------------------------------------------------------ schema objects and time limit

@functools.lru_cache(maxsize=None)
def schema_objects(version: int) -> dict[tuple[str, str], tuple[str, str | None]]:
    """What ``schemas/001`` .. ``NNN`` (``version``) create: (type, name) -> (table, SQL text),
    read from an in-memory store migrated to that version."""
    conn = sqlite3.connect(":memory:", isolation_level=None)
    try:
        migrate_schema(conn, "reference store", upto=version)
        return _objects_of(conn)
    finally:
        conn.close()


def _objects_of(conn: sqlite3.Connection) -> dict[tuple[str, str], tuple[str, str | None]]:
    rows = conn.execute("SELECT type, name, tbl_name, sql FROM sqlite_master").fetchall()
    return {(r[0], r[1]): (r[2], r[3]) for r in rows if not (r[0] == "table" and r[1] in SQLITE_STAT_TABLES)}


def schema_differences(conn: sqlite3.Connection, version: int) -> list[tuple[str, str, str]]:
    """Tables, views, triggers and indexes of the store that differ from what the schema files
    up to ``version`` create: (what, type, name) with what 'extra', 'missing' or 'changed'.
    Anything extra or changed is SQL labtool did not write (a planted trigger, an endless view)."""
    expected, present = schema_objects(version), _objects_of(conn)
    found = [("extra", *k) for k in present.keys() - expected.keys()]
    found += [("missing", *k) for k in expected.keys() - present.keys()]
    found += [("changed", *k) for k in present.keys() & expected.keys() if present[k] != expected[k]]
    return sorted(found, key=lambda d: (d[0], d[1], d[2]))


def describe_difference(what: str, kind: str, name: str, version: int) -> str:
    """One line for a :func:`schema_differences` entry."""
    files = f"schemas 001-{version:03d}"
    if what == "extra":
        return f"{kind} {_short(name)!r} is not one labtool makes; expected only the objects of {files}"
    if what == "missing":
        return f"{kind} {_short(name)!r} is missing; expected every object of {files}"
    return f"{kind} {_short(name)!r} differs from the one {files} create; expected labtool's own SQL"


def _raise_for_signal(signum: int):
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise SystemExit(128 + signum)


@contextmanager
def query_time_limit(conn: sqlite3.Connection, what: str, seconds: float | None = None) -> Iterator[None]:
    """Inside the block, each statement on ``conn`` may run ``seconds`` (default
    :data:`QUERY_TIME_LIMIT_S`) from its start; a longer one is stopped (SQLite's progress
    handler) and becomes a StoreError naming ``what``. Ctrl-C, SIGTERM and SIGHUP stop a
    running statement too (Python alone would wait for it to return) and end the command as
    they would anywhere else (KeyboardInterrupt, or SystemExit 128 + signal)."""
    limit = QUERY_TIME_LIMIT_S if seconds is None else float(seconds)
    state: dict[str, Any] = {"deadline": time.monotonic() + limit, "signal": None}

    def started(_statement):
        state["deadline"] = time.monotonic() + limit

    def progress():
        return 1 if state["signal"] is not None or time.monotonic() > state["deadline"] else 0

    def on_signal(signum, frame):
        state["signal"] = signum
        _raise_for_signal(signum)  # in Python code this ends the command; inside SQLite, progress() does

    saved = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(sig) is not signal.SIG_IGN:
                saved[sig] = signal.signal(sig, on_signal)
    except (ValueError, AttributeError):  # not the main thread, or no such signal here
        pass
    conn.set_trace_callback(started)
    conn.set_progress_handler(progress, 10_000)
    try:
        yield
    except sqlite3.Error as exc:
        if state["signal"] is not None:  # stopped by the signal (inside SQLite or a Python callback of it)
            _raise_for_signal(state["signal"])
        if not isinstance(exc, sqlite3.OperationalError) or "interrupted" not in str(exc):
            raise
        raise StoreError([Problem(what, f"a query ran longer than {limit:g} s and was stopped; expected the SQL of "
                                    "a labtool store, which ends in seconds (nothing was changed)")]) from exc
    finally:
        conn.set_progress_handler(None, 0)
        conn.set_trace_callback(None)
        for sig, handler in saved.items():
            signal.signal(sig, handler)
