"""The store's second engine: PostgreSQL, behind the same connection face as SQLite.

A store is an SQLite file (the default, one PC) or a PostgreSQL database named by a URL
(``postgresql://user@host/dbname``; several PCs, an agency's labs). The store code keeps one
SQL text where it can: :class:`PgConnection` takes the calls it makes on an
``sqlite3.Connection`` (``execute`` with ``?`` placeholders, rows read by index or by name,
``lastrowid``, ``in_transaction``, ``BEGIN IMMEDIATE`` ... ``COMMIT``) and says them to
PostgreSQL:

- ``?`` becomes ``%s`` (outside quoted text), ``INSERT OR IGNORE`` becomes ``INSERT ... ON
  CONFLICT DO NOTHING``; an INSERT into a table with an identity id returns the new id.
- ``BEGIN IMMEDIATE`` (SQLite: one writer at a time, the store's write lock taken at the
  start) becomes ``BEGIN`` and a transaction-level advisory lock on the store: writers take
  turns exactly as on SQLite, each seeing everything committed before it began, so no write
  transaction can fail half-way on a serialisation conflict and need its Python code run
  again; readers never wait (docs/store.md, "Engines").
- The schema is the reviewed translation in ``schemas/postgresql/NNN_*.sql`` of each SQLite
  file, with the same numbers; the table ``labtool_schema_version`` holds what SQLite's
  ``PRAGMA user_version`` holds.

A refusal by the server's roles (labtool.store.roles) becomes one StoreError line naming the
user, their role and the role the change needs. A URL in any message has its password masked
(:func:`mask_url`).
"""

from __future__ import annotations

import importlib.resources
import re
from typing import Any, Iterator, Sequence

from labtool.errors import Problem, StoreError

URL_SCHEMES = ("postgresql://", "postgres://")
PG_SCHEMA_FOLDER = "postgresql"
VERSION_TABLE = "labtool_schema_version"
WRITE_LOCK_KEY = 0x6C6162746F6F6C  # 'labtool': the advisory lock every write transaction takes
IDENTITY_TABLES = frozenset({"imports", "superseded", "audit_log"})
"""Tables whose ``id`` is an identity column (SQLite's INTEGER PRIMARY KEY)."""
CONNECT_TIMEOUT_S = 30


def is_server_url(target: object) -> bool:
    """True for a PostgreSQL URL (``postgresql://...``), false for a file path."""
    return isinstance(target, str) and target.startswith(URL_SCHEMES)


_PASSWORD_IN_URL = re.compile(r"(\b[a-z][a-z0-9+.-]*:/{1,2}[^:/?#@\s]*:)([^@/\s]*)(@)", re.IGNORECASE)
"""``scheme://user:password@`` (and ``scheme:/user:...@``: a URL that went through a file path,
which folds the double slash)."""
_PASSWORD_PARAM = re.compile(r"(\bpassword=)([^&\s]*)", re.IGNORECASE)


def mask_url(text: str) -> str:
    """``text`` with the password of every URL in it (``user:secret@``, ``?password=secret``)
    replaced by ``***``; everything else unchanged."""
    return _PASSWORD_PARAM.sub(r"\1***", _PASSWORD_IN_URL.sub(r"\1***\3", str(text)))


def json_text(conn, column: str, *keys: str) -> str:
    """SQL for the value at ``keys`` in the JSON text ``column``, per engine (SQLite's
    ``json_extract``; PostgreSQL's ``#>>``, which gives text: cast it where a number is meant)."""
    if getattr(conn, "engine", "sqlite") == "postgresql":
        return f"({column}::json #>> '{{{','.join(keys)}}}')"
    return f"json_extract({column}, '$.{'.'.join(keys)}')"


# ------------------------------------------------------------------------------ schema files

def pg_schema_files():
    """The PostgreSQL translations, (version, file) in order: one per SQLite schema file, with
    the same name (RuntimeError when one is missing or extra: the engines would differ)."""
    from labtool.store.db import SCHEMA_PACKAGE, schema_files

    folder = importlib.resources.files(SCHEMA_PACKAGE) / PG_SCHEMA_FOLDER
    found = {item.name: item for item in folder.iterdir() if item.name.endswith(".sql")} if folder.is_dir() else {}
    sqlite_files = schema_files()
    names = [f.name for _, f in sqlite_files]
    if sorted(found) != names:
        missing = sorted(set(names) - set(found))
        extra = sorted(set(found) - set(names))
        raise RuntimeError(f"the PostgreSQL schema files in {folder} do not match schemas/*.sql (missing: "
                           f"{', '.join(missing) or 'none'}; extra: {', '.join(extra) or 'none'}); expected one "
                           "translation per SQLite file (reinstall labtool)")
    return [(v, found[f.name]) for v, f in sqlite_files]


# ------------------------------------------------------------------------------ rows and SQL

class Row(tuple):
    """A result row read by index or by column name, as ``sqlite3.Row``."""

    _names: tuple[str, ...] = ()

    def __getitem__(self, key):
        if isinstance(key, str):
            try:
                return tuple.__getitem__(self, self._names.index(key))
            except ValueError:
                raise IndexError(f"no such column: {key}") from None
        return tuple.__getitem__(self, key)

    def keys(self) -> list[str]:
        return list(self._names)


def _row_factory(cursor):
    names = tuple(d.name for d in cursor.description or ())
    cls = type("Row", (Row,), {"_names": names, "__slots__": ()})
    return lambda values: cls(values)


def translate(sql: str, with_params: bool) -> str:
    """SQLite's dialect of the store code as PostgreSQL's: ``?`` -> ``%s`` (and ``%`` -> ``%%``
    when parameters are passed), ``INSERT OR IGNORE`` -> ``ON CONFLICT DO NOTHING``. Quoted
    text and identifiers are left as they are."""
    out = []
    i, n = 0, len(sql)
    while i < n:
        c = sql[i]
        if c in "'\"":
            j = i + 1
            while j < n:
                if sql[j] == c:
                    if j + 1 < n and sql[j + 1] == c:
                        j += 2
                        continue
                    break
                j += 1
            piece = sql[i:j + 1]
            out.append(piece.replace("%", "%%") if with_params else piece)
            i = j + 1
            continue
        if c == "?" and with_params:
            out.append("%s")
        elif c == "%" and with_params:
            out.append("%%")
        else:
            out.append(c)
        i += 1
    text = "".join(out)
    if re.match(r"\s*INSERT\s+OR\s+IGNORE\b", text, re.IGNORECASE):
        text = re.sub(r"^\s*INSERT\s+OR\s+IGNORE", "INSERT", text, flags=re.IGNORECASE).rstrip().rstrip(";")
        text += " ON CONFLICT DO NOTHING"
    return text


class PgCursor:
    """What ``PgConnection.execute`` returns: ``fetchone``, ``fetchall``, iteration,
    ``rowcount``, ``lastrowid`` (the id of a row inserted into an identity table)."""

    def __init__(self, cursor, lastrowid: int | None = None) -> None:
        self._cursor = cursor
        self.lastrowid = lastrowid
        self.rowcount = cursor.rowcount
        self.description = cursor.description

    def fetchone(self):
        return self._cursor.fetchone() if self._cursor.description else None

    def fetchall(self) -> list:
        return self._cursor.fetchall() if self._cursor.description else []

    def fetchmany(self, size: int) -> list:
        return self._cursor.fetchmany(size) if self._cursor.description else []

    def __iter__(self) -> Iterator:
        return iter(self.fetchall())


_IDENTITY_INSERT = re.compile(r"^\s*INSERT\s+INTO\s+(\w+)", re.IGNORECASE)


class PgConnection:
    """A PostgreSQL store behind the face of ``sqlite3.Connection`` that the store code uses."""

    engine = "postgresql"

    def __init__(self, raw, url: str) -> None:
        self.raw = raw
        self.url = url
        self.shown = mask_url(url)

    # -- what sqlite3.Connection offers -------------------------------------------------
    @property
    def in_transaction(self) -> bool:
        from psycopg.pq import TransactionStatus

        return self.raw.info.transaction_status != TransactionStatus.IDLE

    def execute(self, sql: str, params: Sequence[Any] | None = None) -> PgCursor:
        import psycopg

        stripped = sql.strip().rstrip(";").upper()
        if stripped in ("BEGIN IMMEDIATE", "BEGIN"):
            return self._begin()
        text = translate(sql, params is not None)
        table = _IDENTITY_INSERT.match(text)
        returning = bool(table and table.group(1).lower() in IDENTITY_TABLES and "RETURNING" not in text.upper())
        if returning:
            text = text.rstrip().rstrip(";") + " RETURNING id"
        cursor = self.raw.cursor(row_factory=_row_factory)
        try:
            cursor.execute(text, None if params is None else tuple(params))
        except psycopg.errors.InsufficientPrivilege as exc:
            raise self.refused(exc, text, params) from None
        except psycopg.Error as exc:
            if self.raw.closed or self.raw.broken:
                raise self.lost(exc) from None
            if _is_refusal(exc):
                raise self.refused(exc, text, params) from None
            raise
        lastrowid = None
        if returning:
            row = cursor.fetchone()
            lastrowid = None if row is None else int(row[0])
        return PgCursor(cursor, lastrowid)

    def executemany(self, sql: str, rows) -> None:
        """One statement for many rows, sent in one round trip (psycopg's pipeline)."""
        import psycopg

        batch = [tuple(r) for r in rows]
        try:
            self.raw.cursor().executemany(translate(sql, True), batch)
        except psycopg.Error as exc:
            if _is_refusal(exc):
                raise self.refused(exc, sql, batch, many=True) from None
            raise

    def close(self) -> None:
        self.raw.close()

    def _begin(self) -> PgCursor:
        """``BEGIN IMMEDIATE``: a transaction holding the store's write lock until it ends."""
        cursor = self.raw.cursor()
        cursor.execute("BEGIN ISOLATION LEVEL READ COMMITTED")
        cursor.execute("SELECT pg_advisory_xact_lock(%s)", (WRITE_LOCK_KEY,))
        return PgCursor(cursor)

    def lost(self, exc: BaseException) -> StoreError:
        """A StoreError for a connection the server ended or a server that stopped answering."""
        first = mask_url((str(exc).strip().splitlines() or [type(exc).__name__])[0])
        return StoreError([Problem(self.shown, f"lost the connection to the server ({first}); expected a running "
                                   "server (what this command had not committed was not written; run it again)")])

    # -- refusals by the server's roles ---------------------------------------------------
    def refused(self, exc: BaseException, sql: str, params, many: bool = False) -> StoreError:
        """A StoreError for a change the server's roles refused: who, which role, what right."""
        from labtool.store import roles

        if self.in_transaction:
            self.raw.execute("ROLLBACK")
        user, held = self.raw.execute("SELECT current_user").fetchone()[0], None
        try:
            held = roles.held_role(self)
        except Exception:  # the refusal is what matters; the role is only named if it can be read
            pass
        if many:  # the row needing the highest role names the right
            right, needed = max((roles.right_refused(str(exc), sql, row) for row in params or [()]),
                                key=lambda rn: roles.ROLES.index(rn[1]))
        else:
            right, needed = roles.right_refused(str(exc), sql, params)
        who = f"user {user!r} ({'role ' + held if held else 'no labtool role'})"
        detail = str(exc).strip().splitlines()[0]
        return StoreError([Problem(self.shown, f"{who} may not {right}: the server refused it ({detail}); "
                                   f"expected a user of role {needed} (nothing was changed)")])


def _is_refusal(exc: BaseException) -> bool:
    """Row-level security's refusal (SQLSTATE 42501 is InsufficientPrivilege; a policy's is too)."""
    return getattr(getattr(exc, "diag", None), "sqlstate", None) == "42501"


class PgTable:
    """Inserts and upserts from dicts on one table, as the store code writes them through
    sqlite-utils on SQLite (``insert(row).last_rowid``, ``insert_all``, ``upsert(row, pk=)``)."""

    def __init__(self, conn: PgConnection, name: str) -> None:
        self.conn, self.name = conn, name
        self.last_rowid: int | None = None

    def insert(self, row: dict) -> "PgTable":
        cols = ", ".join(row)
        self.last_rowid = self.conn.execute(f"INSERT INTO {self.name} ({cols}) VALUES ({', '.join('?' * len(row))})",
                                            tuple(row.values())).lastrowid
        return self

    def insert_all(self, rows) -> "PgTable":
        """Rows with the same columns in one round trip (a log's gyrations: hundreds of rows)."""
        by_columns: dict[tuple[str, ...], list[tuple]] = {}
        for row in rows:
            by_columns.setdefault(tuple(row), []).append(tuple(row.values()))
        for cols, values in by_columns.items():
            self.conn.executemany(f"INSERT INTO {self.name} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                                  values)
        return self

    def upsert(self, row: dict, pk: str | tuple[str, ...] = "id") -> "PgTable":
        keys = (pk,) if isinstance(pk, str) else tuple(pk)
        others = [c for c in row if c not in keys]
        sets = ", ".join(f"{c} = excluded.{c}" for c in others)
        self.conn.execute(f"INSERT INTO {self.name} ({', '.join(row)}) VALUES ({', '.join('?' * len(row))}) "
                          f"ON CONFLICT ({', '.join(keys)}) DO " + (f"UPDATE SET {sets}" if sets else "NOTHING"),
                          tuple(row.values()))
        return self


class PgWriter:
    """``writer[table]``: a :class:`PgTable` (what ``labtool.store.db.utils_db`` gives on PostgreSQL)."""

    def __init__(self, conn: PgConnection) -> None:
        self.conn = conn

    def __getitem__(self, table: str) -> PgTable:
        return PgTable(self.conn, table)


# ------------------------------------------------------------------------------ connect and migrate

def connect_pg(url: str, *, migrate: bool = True, create: bool = True) -> PgConnection:
    """Open the PostgreSQL store at ``url`` and bring its schema up to date.

    ``create`` false: a database without a labtool schema is a StoreError (``labtool server
    init URL`` makes one). A URL's password never appears in a message."""
    import psycopg

    shown = mask_url(url)
    try:
        raw = psycopg.connect(url, autocommit=True, connect_timeout=CONNECT_TIMEOUT_S)
    except psycopg.Error as exc:
        first = mask_url(str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
        raise StoreError([Problem(shown, f"cannot connect to the PostgreSQL store ({first}); expected a running "
                                  "server, an existing database and a user it accepts")]) from None
    conn = PgConnection(raw, url)
    try:
        version = schema_version(conn)
        if version is None:
            _refuse_foreign(conn)
            if not create:
                raise StoreError([Problem(shown, "no labtool store in this database; expected one made by "
                                          "'labtool server init URL'")])
        if migrate:
            migrate_pg(conn)
    except BaseException:
        conn.close()
        raise
    return conn


def has_store(url: str) -> bool:
    """Whether the database at ``url`` holds a labtool store already; nothing is created (an
    import into an empty database is tried first, and makes the schema only when it passes)."""
    conn = connect_pg(url, migrate=False)
    try:
        return schema_version(conn) is not None
    finally:
        conn.close()


def schema_version(conn: PgConnection) -> int | None:
    """The last schema file applied (None: the database holds no labtool schema)."""
    if conn.execute("SELECT to_regclass(?) IS NOT NULL", (VERSION_TABLE,)).fetchone()[0] is not True:
        return None
    return int(conn.execute(f"SELECT coalesce(max(version), 0) FROM {VERSION_TABLE}").fetchone()[0])


def _may_act_as_admin(conn: PgConnection) -> bool:
    """The server has labtool's roles, this database was given to them (``labtool server init``:
    ``admin`` may create in its schema) and the user may act as ``admin``."""
    row = conn.execute("SELECT pg_has_role(current_user, oid, 'MEMBER') AND has_schema_privilege(oid, "
                       "current_schema(), 'CREATE') FROM pg_roles WHERE rolname = 'admin'").fetchone()
    return bool(row and row[0])


def _refuse_foreign(conn: PgConnection) -> None:
    from labtool.store.db import LABTOOL_TABLES

    names = [r[0] for r in conn.execute("SELECT tablename FROM pg_tables WHERE schemaname = current_schema() "
                                        "ORDER BY tablename")]
    if names and not LABTOOL_TABLES & set(names):
        shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise StoreError([Problem(conn.shown, f"the database holds tables of another program ({shown}; none of "
                                  "labtool's); expected a labtool store or an empty database (nothing was changed)")])


def migrate_pg(conn: PgConnection, *, upto: int | None = None) -> int:
    """Apply the PostgreSQL schema files the store lacks, each in its own transaction under the
    store's write lock (several processes opening a new store apply each file once)."""
    from labtool.store.db import rollback_quietly

    files = pg_schema_files()
    if upto is not None:
        files = files[:upto]
    current = schema_version(conn) or 0
    if current > len(files):
        raise StoreError([Problem(conn.shown, f"store schema version {current} is newer than this labtool knows "
                                  f"({len(files)}); expected a store made by this or an older version (upgrade labtool)")])
    as_admin = _may_act_as_admin(conn)
    for version, sql_file in files[current:]:
        try:
            conn.execute("BEGIN IMMEDIATE")
            if as_admin:  # the role admin owns the schema's objects (labtool.store.roles)
                conn.execute("SET LOCAL ROLE admin")
            conn.execute(f"CREATE TABLE IF NOT EXISTS {VERSION_TABLE} (version bigint PRIMARY KEY, "
                         "file text NOT NULL, applied_at text NOT NULL)")
            before = schema_version(conn) or 0
            if before >= version:  # another process applied it meanwhile
                conn.execute("COMMIT")
                continue
            conn.raw.execute(sql_file.read_text(encoding="utf-8"))  # the whole file: plpgsql bodies hold ';'
            from labtool.store import audit

            conn.execute(f"INSERT INTO {VERSION_TABLE} (version, file, applied_at) VALUES (?, ?, ?)",
                         (version, sql_file.name, audit.utc_now()))
            if version >= 3:
                audit.record(conn, "migrate", "store", "schema",  # type: ignore[arg-type]
                             details={"from_version": before, "to_version": version,
                                      "file": f"{PG_SCHEMA_FOLDER}/{sql_file.name}"})
            if as_admin:  # a new table gets its rights in the same transaction
                from labtool.store.roles import grant_statements, public_tables

                for statement in grant_statements(public_tables(conn)):
                    conn.execute(statement)
            conn.execute("COMMIT")
        except StoreError:
            rollback_quietly(conn)  # type: ignore[arg-type]
            raise
        except Exception as exc:
            rollback_quietly(conn)  # type: ignore[arg-type]
            import psycopg

            if isinstance(exc, psycopg.Error):
                first = str(exc).strip().splitlines()[0]
                raise StoreError([Problem(conn.shown, f"cannot apply schema {PG_SCHEMA_FOLDER}/{sql_file.name} ({first}); "
                                          "expected a user allowed to change the schema (role admin)")]) from None
            raise
        except BaseException:
            rollback_quietly(conn)  # type: ignore[arg-type]
            raise
    return len(files)
