"""Backups and consistency checks of the store.

- :func:`backup`: SQLite's online backup API copies a consistent snapshot while other
  processes keep importing (WAL readers do not block writers). The copy is written to a
  temporary file next to the target, checked, synced and only then given its name, so a
  crash or a full disk never leaves a half-written backup under the name asked for.
- :func:`check`: SQLite's own integrity and foreign-key checks, then labtool's: schema
  version, append-only triggers present, derived values (Gmm, Gmb, water absorption)
  recomputed from the stored masses with ``labtool.volumetrics.density``, each record's
  content hash recomputed from its stored rows (a record changed outside labtool shows up),
  orphans, an audit row for every imported record, and the SQL views (``curves``,
  ``specimen_summary``) against the same values computed in Python. On a store on a server
  the same checks read the server's rows; its catalog (labtool.store.catalog) stands in for
  SQLite's schema text, a lookup of every reference for its foreign-key check.
- :func:`restore_backup`: an SQLite store, or a store on a server (role admin), made a copy of
  a checked backup; what it replaces is saved first.
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator

from labtool.errors import InvalidInput, NotFound, Problem, StoreError
from labtool.files import SQLITE_HEADER, OutputFile, write_error
from labtool.importers.parsed import OPTIONAL_MIX_FIELDS, OPTIONAL_SPECIMEN_FIELDS, content_hash
from labtool.store.catalog import expected_objects, pg_schema_differences
from labtool.store.db import (QUERY_TIME_LIMIT_S, describe_difference, has_table, latest_schema_version, query_time_limit,
                              rollback_quietly, schema_differences, schema_files, schema_objects, store_error, store_errors,
                              transaction, utils_db as _introspect)
from labtool.volumetrics.density import gmb_ssd, gmm_bowl, gmm_flask, ssd_absorption_pct

GRAVITY_TOLERANCE = 5e-4
"""A stored Gmm/Gmb may differ from the one recomputed from its masses by this much (a value
typed with three decimals next to its masses)."""
ABSORPTION_TOLERANCE_PCT = 0.01

VIEWS = ("mix_gmm", "curves", "specimen_summary")
"""The views of ``schemas/NNN_views.sql``: results computed from the raw rows in SQL."""
VIEW_RTOL = 1e-9
"""Relative tolerance between a view's number and Python's (both compute in doubles; they
agree to about 1e-15)."""

APPEND_ONLY_TRIGGERS = ("audit_log_no_update", "audit_log_no_delete", "superseded_no_update", "superseded_no_delete",
                        "imports_no_update", "imports_no_delete")


# --------------------------------------------------------------------------------- backup

def backup(conn: sqlite3.Connection, target: Path, *, force: bool = False) -> dict:
    """Copy the store to ``target`` (a single self-contained SQLite file). Refuses the store
    itself or its -wal/-shm files, an existing ``target`` unless ``force`` and it is an
    SQLite file (labtool.files), and one with a -wal, hot -journal or -shm beside it (another
    store in use: SQLite would replay them onto the copy). Returns what was copied (schema
    version, row counts)."""
    source = _main_file(conn)

    def fill(tmp: Path) -> str:
        dest = sqlite3.connect(tmp, isolation_level=None)
        try:
            conn.backup(dest)  # one step: a single consistent snapshot of the source
        finally:
            dest.close()
        return source

    return _write_backup(Path(target), fill, force=force, store=source)


def backup_server(url: str, target: Path, *, force: bool = False) -> dict:
    """Copy the store on a server at ``url`` to ``target``: one SQLite file made from one
    consistent snapshot of the server's tables, under the same rules as :func:`backup`."""
    from labtool.store.transfer import copy_store

    target = Path(target)
    return _write_backup(target, lambda tmp: copy_store(url, str(tmp), target_name=str(target.resolve()))["from"],
                         force=force, store=None)


def _write_backup(target: Path, fill, *, force: bool, store: str | None) -> dict:
    """The backup file: ``fill(path)`` writes the copy to a temporary file and returns the
    source's name; the copy is made one file (no -wal) and must pass SQLite's integrity check
    before it gets its name, so a failed backup leaves no file."""
    out = OutputFile(target, "backup", force=force, store=store)
    pending = _side_files(target) if target.exists() else []
    if pending:  # a live store: its -wal would be replayed onto the copy, its users' writes lost
        raise InvalidInput([Problem(str(target), f"is an SQLite file in use or not closed cleanly ({pending[0].name} beside "
                                    "it, which SQLite would replay onto the new backup); expected a backup no program "
                                    "holds open (labtool never writes over a live store, even with --force)")])
    try:
        with store_errors(target, "cannot write the backup"):
            source = fill(out.tmp)
            dest = sqlite3.connect(out.tmp, isolation_level=None)
            try:
                dest.execute("PRAGMA journal_mode = DELETE")  # one file, no -wal beside it
                ok = dest.execute("PRAGMA integrity_check").fetchall()
                if [r[0] for r in ok] != ["ok"]:
                    raise StoreError(f"{target}: the copy failed its integrity check ({ok[0][0]}); expected an intact copy "
                                       "(run 'labtool check' on the store)")
                summary = {"backup": str(target), "source": source,
                           "schema_version": dest.execute("PRAGMA user_version").fetchone()[0], "rows": _row_counts(dest)}
            finally:
                dest.close()
        out.commit()
    except OSError as exc:
        raise write_error(target, exc, "backup") from exc
    finally:
        out.discard()
    return summary


def restore_backup(store: Path | str, backup_file: Path, *, command: str | None = None) -> dict:
    """Make the store at ``store`` a copy of ``backup_file`` (a file ``labtool backup``
    wrote). Nothing of the live store changes until the backup has passed every check
    (a store on a server, ``store`` a URL: :func:`_restore_onto_server`):

    1. the backup's bytes are copied, and hashed, to a temporary file beside the store
       (nothing is opened or made beside the backup; one with changes in a -wal or hot
       -journal beside it is refused, as its hash would not cover them);
    2. that copy must be intact, a labtool store of a known schema version whose tables,
       views, triggers and indexes are exactly what the schema files create (SQL labtool did
       not write is never run), then it is migrated, passes :func:`check` and gets the audit
       row of the restore; every statement runs under a time limit;
    3. the store it replaces is saved beside it as ``STORE.replaced-UTCTIME.db`` (never
       overwritten), and the copy goes through SQLite's backup API into the live store, so
       other processes holding it open see either the old or the restored store.

    The sha256 recorded in the audit row is that of exactly the bytes restored."""
    from labtool.files import partial_name, sweep_partials
    from labtool.store import audit
    from labtool.store.engine import is_server_url

    if is_server_url(store):
        return _restore_onto_server(str(store), Path(backup_file), command=command)
    store, backup_file = Path(store), Path(backup_file)
    _refuse_unusable(backup_file, store)
    saved = None
    if store.exists():
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        saved = store.with_name(f"{store.name}.replaced-{stamp}.db")
    sweep_partials(store)
    tmp = partial_name(store)
    try:
        digest, version, conn = _checked_backup(backup_file, tmp, _page_size(store), str(store))
        try:
            with transaction(conn):
                audit.record(conn, "restore", "store", "backup", file_sha256=digest, command=command,
                             details={"backup": str(backup_file), "sha256": digest,
                                      "previous_saved_as": str(saved) if saved else None, "backup_schema_version": version})
            rows = _row_counts(conn)
            conn.execute("PRAGMA journal_mode = DELETE")  # the copy is one file again
        finally:
            conn.close()
        if saved is not None:
            current = sqlite3.connect(store, isolation_level=None, timeout=30)
            try:
                backup(current, saved)  # refuses an existing name: never overwrites
            finally:
                current.close()
        _swap_in(tmp, store, saved)
    finally:
        for leftover in [tmp, *_side_files(tmp)]:
            leftover.unlink(missing_ok=True)
    return {"store": str(store), "backup": str(backup_file), "sha256": digest, "previous_saved_as": None if saved is None else str(saved),
            "schema_version_of_backup": version, "rows": rows, "check_ok": True, "problems": []}


def _refuse_unusable(backup_file: Path, store: Path | None) -> None:
    """Refuse a backup file that is missing, is the store ``store`` itself (or one of its files),
    or has changes beside it that its hash would not cover."""
    from labtool.files import store_file_role

    if not backup_file.is_file():
        raise NotFound(f"{backup_file}: no such file; expected a backup written by 'labtool backup'")
    if store is not None and store_file_role(backup_file, store) is not None:
        raise InvalidInput(f"{backup_file}: is the store itself or one of its -wal/-shm files; expected a backup file")
    pending = _pending_changes(backup_file)
    if pending:
        raise InvalidInput(f"{backup_file}: has {pending[0].name} beside it with changes not yet in the file (the backup "
                           "is open, or was not closed cleanly: its hash would not cover what is restored); expected a "
                           "single-file backup as 'labtool backup' writes (close what holds it open)")


def _checked_backup(backup_file: Path, tmp: Path, page_size: int | None, store: str):
    """Copy ``backup_file`` to ``tmp``, check it before anything runs its SQL, migrate it and
    run :func:`check` on it. Returns (sha256 of the bytes copied, the backup's schema version,
    the open connection to the checked copy); a bad backup is an InvalidInput saying the store
    ``store`` was not changed."""
    from labtool.store.db import connect

    digest = _copy_hashed(backup_file, tmp)  # the hash covers exactly the bytes restored
    version = _checked_copy_version(backup_file, tmp, page_size)
    conn = connect(tmp)  # migrates a backup made by an older labtool (its schema is labtool's own)
    try:
        report = check(conn, name=str(backup_file))  # its schema objects again, after the migration
        if not report.ok:
            raise InvalidInput(report.problems + [Problem(str(backup_file), f"the backup fails 'labtool check' "
                                                  f"({len(report.problems)} problems); expected a good backup "
                                                  f"(the store {store} was not changed)")])
    except BaseException:
        conn.close()
        raise
    return digest, version, conn


def _restore_onto_server(url: str, backup_file: Path, *, command: str | None = None) -> dict:
    """``restore-backup`` onto the store on a server at ``url`` (role admin: the server refuses
    anyone else). The backup is checked as for an SQLite store (in a temporary folder); then,
    in one transaction under the store's write lock, the server's current rows are written to
    an SQLite copy beside the backup (``DBNAME.replaced-UTCTIME.db``, as ``labtool backup``
    writes it), every table is emptied (TRUNCATE: the append-only triggers are for rows, not
    for a restore), the backup's rows are copied in (labtool.store.transfer) and the restore is
    audited. A failure or a killed process at any point leaves the server as it was."""
    import tempfile
    from urllib.parse import urlsplit

    from labtool.store import audit
    from labtool.store.db import connect
    from labtool.store.transfer import TABLES, copy_rows

    _refuse_unusable(backup_file, None)
    conn = connect(url, create=False)
    try:
        shown = conn.shown  # type: ignore[attr-defined]
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        saved = backup_file.with_name(f"{urlsplit(url).path.strip('/') or 'labtool'}.replaced-{stamp}.db")
        if saved.exists():
            raise InvalidInput(f"{saved}: exists; expected a new file for the copy of the store the restore replaces "
                               f"(run the restore again; the store {shown} was not changed)")
        with tempfile.TemporaryDirectory(prefix="labtool-restore-") as folder:
            digest, version, copy = _checked_backup(backup_file, Path(folder) / "backup.db", None, shown)
            try:
                conn.execute("BEGIN IMMEDIATE")  # the store's write lock until the restore commits or rolls back
                try:
                    # the server's own refusal (role admin only), before anything is written
                    conn.execute("SAVEPOINT may_restore")
                    conn.execute("TRUNCATE " + ", ".join(TABLES))
                    conn.execute("ROLLBACK TO SAVEPOINT may_restore")
                    _save_copy(conn, saved)
                    conn.execute("TRUNCATE " + ", ".join(TABLES))
                    rows = copy_rows(copy, conn)
                    audit.record(conn, "restore", "store", "backup", file_sha256=digest, command=command,
                                 details={"backup": str(backup_file), "sha256": digest, "previous_saved_as": str(saved),
                                          "backup_schema_version": version})
                    conn.execute("COMMIT")
                except BaseException:
                    rollback_quietly(conn)
                    raise
            finally:
                copy.close()
        rows["audit_log"] = rows.get("audit_log", 0) + 1
        return {"store": shown, "backup": str(backup_file), "sha256": digest, "previous_saved_as": str(saved),
                "schema_version_of_backup": version, "rows": rows, "check_ok": True, "problems": []}
    finally:
        conn.close()


def _save_copy(conn, saved: Path) -> None:
    """The rows of the store on a server, as its write transaction ``conn`` sees them, into the
    new SQLite store ``saved`` (as ``labtool backup`` copies a store on a server); a copy that
    fails half-way is removed."""
    from labtool.store.db import connect
    from labtool.store.transfer import copy_into

    kept = connect(saved, create=True)
    try:
        copy_into(conn, kept)
    except BaseException:
        kept.close()
        for leftover in [saved, *_side_files(saved)]:
            leftover.unlink(missing_ok=True)
        raise
    kept.close()

def _pending_changes(path: Path) -> list[Path]:
    """The -wal and -journal files beside an SQLite file that hold something SQLite would
    replay onto it."""
    found = [Path(f"{path}{suffix}") for suffix in ("-wal", "-journal")]
    return [f for f in found if f.exists() and f.stat().st_size > 0]


def _side_files(path: Path) -> list[Path]:
    """The -wal, -journal and -shm files beside an SQLite file that exist."""
    return [f for f in (Path(f"{path}{suffix}") for suffix in ("-wal", "-journal", "-shm")) if f.exists()]


def _copy_hashed(backup_file: Path, tmp: Path) -> str:
    """Copy the bytes of ``backup_file`` to ``tmp`` (nothing is opened or created beside the
    backup). Returns their sha256; refuses a file that is not SQLite."""
    digest, size = hashlib.sha256(), 0
    try:
        with open(backup_file, "rb") as f, open(tmp, "wb") as out:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                if size == 0 and not chunk.startswith(SQLITE_HEADER):
                    break
                digest.update(chunk)
                out.write(chunk)
                size += len(chunk)
    except OSError as exc:
        raise write_error(tmp, exc, f"copy of {backup_file} (the store was not changed)") from exc
    if size == 0:
        raise InvalidInput(f"{backup_file}: is not an SQLite file; expected a backup written by 'labtool backup'")
    return digest.hexdigest()


def _page_size(path: Path) -> int | None:
    """The page size in an SQLite file's header [bytes] (None: no such file, or not SQLite)."""
    try:
        with open(path, "rb") as f:
            head = f.read(18)
    except OSError:
        return None
    if len(head) < 18 or not head.startswith(SQLITE_HEADER):
        return None
    size = int.from_bytes(head[16:18], "big")
    return 65536 if size == 1 else size


def _checked_copy_version(backup_file: Path, tmp: Path, page_size: int | None) -> int:
    """Check the copy ``tmp`` of ``backup_file`` before anything runs its SQL: intact, a
    labtool schema version, and exactly the schema objects of that version; then give it
    ``page_size`` (the live store's: SQLite copies no other size into a store in WAL mode).
    Returns the version."""
    with store_errors(backup_file, "cannot read the backup"):
        dest = sqlite3.connect(tmp, isolation_level=None)
        try:
            with query_time_limit(dest, str(backup_file)):
                dest.execute("PRAGMA journal_mode = DELETE")  # one file, whatever mode the backup was in
                ok = [r[0] for r in dest.execute("PRAGMA integrity_check")]
                if ok != ["ok"]:
                    raise InvalidInput(f"{backup_file}: the backup is damaged ({ok[0]}); expected an intact backup "
                                       "(try an older one)")
                version = dest.execute("PRAGMA user_version").fetchone()[0]
                latest = latest_schema_version()
                tables = {r[0] for r in dest.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
                if version == 0 or not tables:
                    raise InvalidInput(f"{backup_file}: is an SQLite file but not a labtool store (schema version "
                                       f"{version}); expected a backup written by 'labtool backup'")
                if version > latest:
                    raise InvalidInput(f"{backup_file}: schema version {version} is newer than this labtool knows "
                                       f"({latest}); expected a backup made by this or an older version")
                differences = schema_differences(dest, version)
                if not differences and page_size and dest.execute("PRAGMA page_size").fetchone()[0] != page_size:
                    dest.execute(f"PRAGMA page_size = {int(page_size)}")
                    dest.execute("VACUUM")
        finally:
            dest.close()
    if differences:
        raise InvalidInput([Problem(str(backup_file), describe_difference(*d, version)) for d in differences[:20]]
                           + [Problem(str(backup_file), f"is not a store labtool made ({len(differences)} schema objects "
                                      f"differ from schema version {version}); expected a backup written by 'labtool backup' "
                                      "(nothing was changed)")])
    return version


def _swap_in(tmp: Path, store: Path, saved: Path | None) -> None:
    """Copy the checked ``tmp`` into the live ``store`` (SQLite's backup API, one write
    transaction: readers see the old or the new store). A failure names the saved store."""
    source = sqlite3.connect(f"file:{tmp}?mode=ro", uri=True, isolation_level=None)
    try:
        target = sqlite3.connect(store, isolation_level=None, timeout=30)
        try:
            source.backup(target)
        finally:
            target.close()
    except sqlite3.Error as exc:
        kept = f"; the store before the restore is saved as {saved}" if saved else ""
        raise store_error(store, exc, f"cannot write the restored store{kept}") from exc
    finally:
        source.close()


def _main_file(conn: sqlite3.Connection) -> str:
    for row in conn.execute("PRAGMA database_list"):
        if row[1] == "main":
            return row[2] or ""
    return ""


def _row_counts(conn: sqlite3.Connection) -> dict[str, int]:
    db = _introspect(conn)
    return {t: db[t].count for t in sorted(db.table_names())}


# ---------------------------------------------------------------------------------- check

@dataclass
class CheckReport:
    """What ``labtool check`` found: the problems (each naming the store) and how many things
    of each kind were checked (``checked``: e.g. view_curve_rows, gmb_recomputed)."""

    store: str
    problems: list[Problem] = field(default_factory=list)
    checked: dict[str, int] = field(default_factory=dict)

    def add(self, message: str) -> None:
        self.problems.append(Problem(self.store, message))

    def count(self, what: str, n: int = 1) -> None:
        self.checked[what] = self.checked.get(what, 0) + n

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_json(self) -> dict:
        return {"store": self.store, "ok": self.ok, "checked": self.checked, "problems": [str(p) for p in self.problems]}


def check(conn: sqlite3.Connection, *, name: str | None = None) -> CheckReport:
    """Every check; problems are collected, not raised. Each statement runs under the time
    limit of :func:`labtool.store.db.query_time_limit` (on a server, its statement timeout);
    when the store holds tables, views, triggers or indexes labtool's schema does not make (or
    made otherwise), that is reported and the checks that would run them are skipped.
    ``name``: how problems name the store (default its file, or its URL with the password
    masked). On a server the same checks run on its rows; the server's catalog stands in for
    SQLite's schema text and its foreign keys are looked up row by row (:func:`_check_server`)."""
    server = _on_server(conn)
    report = CheckReport(name or (conn.shown if server else _main_file(conn)) or "store")  # type: ignore[attr-defined]
    with _one_snapshot(conn, report.store, server):
        # a damaged file, or SQL labtool did not write, makes the other checks meaningless or unsafe
        # (on a server the foreign keys are looked up by SQL built from its catalog: after the schema is known)
        if (_check_schema(conn, report) and _check_server(conn, report)) if server else \
                (_check_sqlite(conn, report) and _check_schema(conn, report)):
            _check_gravities(conn, report)
            _check_records(conn, report)
            _check_orphans(conn, report)
            _check_audit(conn, report)
            _check_views(conn, report)
    return report


def _on_server(conn) -> bool:
    return getattr(conn, "engine", "sqlite") == "postgresql"


@contextmanager
def _one_snapshot(conn, store: str, server: bool) -> Iterator[None]:
    """Read one snapshot of the store (an import committing meanwhile is not half seen), each
    statement under the time limit; nothing is written."""
    if not server:
        row_factory, conn.row_factory = conn.row_factory, sqlite3.Row
        try:
            with store_errors(conn, "cannot read the store"), query_time_limit(conn, store):
                conn.execute("BEGIN")
                try:
                    yield
                finally:
                    rollback_quietly(conn)
        finally:
            conn.row_factory = row_factory
        return
    import psycopg

    conn.raw.execute("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY")
    try:
        conn.raw.execute(f"SET LOCAL statement_timeout = {int(QUERY_TIME_LIMIT_S * 1000)}")
        yield
    except psycopg.errors.QueryCanceled as exc:
        raise StoreError([Problem(store, f"a query ran longer than {QUERY_TIME_LIMIT_S:g} s and was stopped; expected "
                                  "the SQL of a labtool store, which ends in seconds (nothing was changed)")]) from exc
    finally:
        rollback_quietly(conn)


def _schema_version(conn) -> int:
    if _on_server(conn):
        from labtool.store.engine import schema_version

        return schema_version(conn) or 0
    return conn.execute("PRAGMA user_version").fetchone()[0]


def _check_server(conn, report: CheckReport) -> bool:
    """What SQLite's foreign-key check does, on a server: the server enforces its foreign keys,
    but a superuser can write with them off (``session_replication_role = replica``), so
    every row's references are looked up. Always True (a server has no damaged file to stop at;
    its data checks go on)."""
    fks = conn.execute(
        "SELECT c.conrelid::regclass::text, c.confrelid::regclass::text, "
        "ARRAY(SELECT quote_ident(a.attname) FROM unnest(c.conkey) WITH ORDINALITY k(n, o) JOIN pg_attribute a "
        "ON a.attrelid = c.conrelid AND a.attnum = k.n ORDER BY k.o), "
        "ARRAY(SELECT quote_ident(a.attname) FROM unnest(c.confkey) WITH ORDINALITY k(n, o) JOIN pg_attribute a "
        "ON a.attrelid = c.confrelid AND a.attnum = k.n ORDER BY k.o) "
        "FROM pg_constraint c JOIN pg_namespace n ON n.oid = c.connamespace "
        "WHERE c.contype = 'f' AND n.nspname = 'public' ORDER BY 1, 2").fetchall()
    for table, parent, columns, parent_columns in fks:
        given = " AND ".join(f"t.{c} IS NOT NULL" for c in columns)
        match = " AND ".join(f"p.{pc} = t.{c}" for c, pc in zip(columns, parent_columns))
        for r in conn.execute(f"SELECT {', '.join('t.' + c for c in columns)} FROM {table} t WHERE {given} AND NOT EXISTS "
                              f"(SELECT 1 FROM {parent} p WHERE {match}) ORDER BY 1"):
            key = ", ".join(str(v) for v in r)
            report.add(f"foreign key: {table} row ({', '.join(columns)}) = ({key}) refers to a {parent} row that is "
                       "not in the store")
    report.count("foreign_key_check")
    return True


def _check_sqlite(conn, report: CheckReport) -> bool:
    """SQLite's checks; False when the file is damaged (the other checks are skipped)."""
    rows = [r[0] for r in conn.execute("PRAGMA integrity_check")]
    report.count("integrity_check")
    if rows != ["ok"]:
        for r in rows[:20]:
            report.add(f"integrity check: {r}; expected an intact file (restore the last 'labtool backup')")
        return False
    for table, rowid, parent, _ in conn.execute("PRAGMA foreign_key_check"):
        row = f"row {rowid}" if rowid is not None else "a row"
        report.add(f"foreign key: {table} {row} refers to a {parent} row that is not in the store")
    report.count("foreign_key_check")
    return True


def _check_schema(conn, report: CheckReport) -> bool:
    """The schema version and every schema object against what the schema files create.
    False (the data checks are skipped) when an object is extra or changed, or a table is
    missing: the data checks would run SQL labtool did not write, or fail on it."""
    version = _schema_version(conn)
    latest = latest_schema_version()
    if version != latest:
        report.add(f"schema version {version}; expected {latest} (open the store with this labtool to migrate)")
    report.count("schema")
    if not 1 <= version <= latest:
        return False
    safe = True
    server = _on_server(conn)
    for what, kind, name in (pg_schema_differences(conn, version) if server else schema_differences(conn, version)):
        if what == "missing" and kind == "trigger" and name in APPEND_ONLY_TRIGGERS:
            report.add(f"trigger {name} is missing; expected the append-only triggers of schema 003 (the audit trail can be altered)")
            continue
        report.add(describe_difference(what, kind, name, version))
        safe = safe and what == "missing" and kind != "table"
    report.count("schema_objects", len(expected_objects(version) if server else schema_objects(version)))
    if not safe:
        report.add("the checks of the data were skipped: they would run SQL that labtool's schema does not make; "
                   "expected a store made by labtool (restore the last 'labtool backup')")
    return safe


def _differs(a: float | None, b: float | None, tol: float) -> bool:
    return a is None or b is None or not math.isfinite(a) or not math.isfinite(b) or abs(a - b) > tol


def _check_gravities(conn, report: CheckReport) -> None:
    for r in conn.execute("SELECT * FROM gmm_results ORDER BY mix_id, sample"):
        label = f"Gmm of mix {r['mix_id']} sample {r['sample']}"
        recomputed = None
        try:
            if r["method"] == "bowl":
                recomputed = gmm_bowl(r["mass_dry_g"], r["mass_in_water_g"])
            elif r["method"] == "flask":
                recomputed = gmm_flask(r["mass_dry_g"], r["mass_flask_water_g"], r["mass_flask_sample_water_g"])
            else:
                continue
        except (TypeError, ZeroDivisionError):
            report.add(f"{label}: method {r['method']} but its masses are missing or zero; expected the masses it was computed from")
            continue
        report.count("gmm_recomputed")
        if _differs(recomputed, r["gmm"], GRAVITY_TOLERANCE):
            report.add(f"{label}: stored {r['gmm']:.4f} but its masses give {recomputed:.4f}; expected equal within {GRAVITY_TOLERANCE}")
    for r in conn.execute("SELECT * FROM gmb_results ORDER BY specimen_id"):
        if r["method"] != "ssd":
            continue
        label = f"Gmb of specimen {r['specimen_id']}"
        try:
            recomputed = gmb_ssd(r["mass_dry_g"], r["mass_ssd_g"], r["mass_in_water_g"])
            absorption = ssd_absorption_pct(r["mass_dry_g"], r["mass_ssd_g"], r["mass_in_water_g"])
        except (TypeError, ZeroDivisionError):
            report.add(f"{label}: method ssd but its masses are missing or inconsistent; expected masses A, B, C")
            continue
        report.count("gmb_recomputed")
        if _differs(recomputed, r["gmb"], GRAVITY_TOLERANCE):
            report.add(f"{label}: stored {r['gmb']:.4f} but masses A, B, C give {recomputed:.4f}; expected equal within {GRAVITY_TOLERANCE}")
        if r["absorption_pct"] is not None and _differs(absorption, r["absorption_pct"], ABSORPTION_TOLERANCE_PCT):
            report.add(f"{label}: stored water absorption {r['absorption_pct']:.3f} % but the masses give {absorption:.3f} %")


def specimen_content(conn, row: sqlite3.Row | dict, gyrations: list | None = None) -> dict:
    """A stored specimen as the content dict its importer hashed (ParsedSpecimen.content());
    its gyration rows read from the store, or ``gyrations`` (a superseded snapshot's)."""
    if gyrations is None:
        gyrations = conn.execute("SELECT * FROM gyrations WHERE specimen_id = ? ORDER BY n", (row["id"],)).fetchall()
    gyrations = [{"n": g["n"], "height_mm": g["height_mm"], "pct_gmm_reported": g["pct_gmm_reported"],
                  "extra": json.loads(g["extra"]) if g["extra"] else None} for g in gyrations]
    content = {"id": row["id"], "mix_id": row["mix_id"], "curve_kind": row["curve_kind"], "gyrations": gyrations,
               "mass_g": row["mass_g"], "diameter_mm": row["diameter_mm"], "pressure_kpa": row["pressure_kpa"],
               "angle_deg": row["angle_deg"], "compacted_on": row["compacted_on"], "gyration_target": row["gyration_target"],
               "extra_columns": json.loads(row["extra_columns"])}
    metadata = json.loads(row["metadata"])
    if metadata:  # as ParsedSpecimen.content(): an empty one is left out
        content["metadata"] = metadata
    content.update(_given(row, OPTIONAL_SPECIMEN_FIELDS))
    return content


def mix_content(conn, row: sqlite3.Row | dict, gradations: list | None = None) -> dict:
    """A stored mix as the content dict its importer hashed (ParsedMix.content()); its
    gradation read from the store, or ``gradations`` (a superseded snapshot's)."""
    if gradations is None:
        gradations = conn.execute("SELECT sieve_mm, pct_passing FROM gradations WHERE mix_id = ?", (row["id"],)).fetchall()
    sieves = sorted(([g["sieve_mm"], g["pct_passing"]] for g in gradations), key=lambda s: s[0], reverse=True)
    keys = ("id", "nmas_mm", "pb_pct", "gb", "gsb", "gse", "binder_grade", "traffic_mesal", "ndes", "r50_override_mm", "notes")
    content = {k: row[k] for k in keys}
    content["sieves"] = sieves
    content["binder_viscosity_pa_s"] = None if row["binder_viscosity_defaulted"] else row["binder_viscosity_pa_s"]
    content["extra"] = json.loads(row["extra"])
    content.update(_given(row, OPTIONAL_MIX_FIELDS))
    return content


def _given(row: sqlite3.Row | dict, fields: tuple[str, ...]) -> dict:
    """The optional fields a stored row holds (hashed only when given, as the importer does)."""
    keys = list(row.keys())
    return {k: row[k] for k in fields if k in keys and row[k] is not None}


def _check_records(conn, report: CheckReport) -> None:
    for row in conn.execute("SELECT * FROM specimens ORDER BY id"):
        report.count("specimen_hash")
        if content_hash(specimen_content(conn, row)) != row["content_sha256"]:
            report.add(f"specimen {row['id']}: its stored rows (gyrations, masses) differ from what was imported "
                       "(content hash mismatch); expected changes only through 'labtool import --replace'")
        if row["curve_kind"] == "heights":
            bad = conn.execute("SELECT count(*) FROM gyrations WHERE specimen_id = ? AND height_mm IS NULL", (row["id"],)).fetchone()[0]
            if bad:
                report.add(f"specimen {row['id']}: {bad} gyration rows without a height; expected a height at every gyration of a height log")
    for row in conn.execute("SELECT * FROM mixes ORDER BY id"):
        report.count("mix_hash")
        if content_hash(mix_content(conn, row)) != row["content_sha256"]:
            report.add(f"mix {row['id']}: its stored rows (gradation, properties) differ from what was imported "
                       "(content hash mismatch); expected changes only through 'labtool import --replace'")
    _check_superseded(conn, report)


class _SnapshotRow(dict):
    """A superseded record's row; a column its schema version did not have yet reads as the
    migration that added it fills it (NULL; an empty JSON object or list)."""

    EMPTY_JSON = {"metadata": "{}", "extra": "{}", "extra_columns": "[]"}

    def __missing__(self, key: str):
        return self.EMPTY_JSON.get(key)


def _check_superseded(conn, report: CheckReport) -> None:
    """Each superseded mix and specimen against the content hash it was stored with: the rows
    kept in ``superseded`` are those that were replaced (the append-only triggers keep them so;
    this finds a change made with the triggers off)."""
    contents = {"specimen": (specimen_content, "gyrations"), "mix": (mix_content, "gradations")}
    for sid, entity, entity_id, snapshot in conn.execute(
            "SELECT id, entity, entity_id, snapshot FROM superseded WHERE entity IN ('specimen', 'mix') ORDER BY id"):
        report.count("superseded_hash")
        try:
            snap = json.loads(snapshot)
            content, children = contents[entity]
            row = _SnapshotRow(snap["row"])
            same = content_hash(content(conn, row, snap.get(children, []))) == row["content_sha256"]
        except (ValueError, KeyError, TypeError):
            same = False
        if not same:
            report.add(f"superseded #{sid} ({entity} {entity_id}): the kept record differs from the one it replaced "
                       "(content hash mismatch); expected superseded records to stay as they were")


def _check_orphans(conn, report: CheckReport) -> None:
    for (sid,) in conn.execute("SELECT id FROM specimens s WHERE NOT EXISTS (SELECT 1 FROM gyrations g WHERE g.specimen_id = s.id) ORDER BY id"):
        report.add(f"specimen {sid}: has no gyration rows; expected its height log or %Gmm curve")
    orphan_queries = (
        ("gyrations", "SELECT DISTINCT specimen_id FROM gyrations g WHERE NOT EXISTS (SELECT 1 FROM specimens s WHERE s.id = g.specimen_id)", "specimen"),
        ("gradations", "SELECT DISTINCT mix_id FROM gradations g WHERE NOT EXISTS (SELECT 1 FROM mixes m WHERE m.id = g.mix_id)", "mix"),
        ("gmm_results", "SELECT DISTINCT mix_id FROM gmm_results g WHERE NOT EXISTS (SELECT 1 FROM mixes m WHERE m.id = g.mix_id)", "mix"),
        ("gmb_results", "SELECT DISTINCT specimen_id FROM gmb_results g WHERE NOT EXISTS (SELECT 1 FROM specimens s WHERE s.id = g.specimen_id)", "specimen"),
        ("superseded", "SELECT DISTINCT replaced_by FROM superseded s WHERE NOT EXISTS (SELECT 1 FROM imports i WHERE i.id = s.replaced_by)", "import"),
    )
    for table, sql, parent in orphan_queries:
        for (key,) in conn.execute(sql):
            report.add(f"{table}: rows of {parent} '{key}', which is not in the store (orphans)")
    report.count("orphans")


def _check_audit(conn, report: CheckReport) -> None:
    if not has_table(conn, "audit_log"):
        return
    checks = (
        ("mix", "SELECT id, import_id FROM mixes"),
        ("specimen", "SELECT id, import_id FROM specimens"),
        ("gmm", "SELECT mix_id || ' / ' || sample, import_id FROM gmm_results"),
        ("gmb", "SELECT specimen_id, import_id FROM gmb_results"),
        ("sample", "SELECT mix_id || ' / ' || sample, import_id FROM production_samples"),
    )
    has_samples = has_table(conn, "production_samples")
    for entity, sql in checks:
        if entity == "sample" and not has_samples:  # a store older than schema 9
            continue
        for key, import_id in conn.execute(sql):
            report.count("audit_rows")
            hit = conn.execute("SELECT 1 FROM audit_log WHERE entity = ? AND entity_id = ? AND import_id = ? "
                               "AND action IN ('import', 'replace', 'rename') LIMIT 1", (entity, key, import_id)).fetchone()
            if hit is None:
                report.add(f"{entity} {key}: no audit row for its import #{import_id}; expected every stored record in 'labtool history'")


def _views_version() -> int:
    """The schema version that added the views (the file named NNN_views.sql)."""
    return next(v for v, f in schema_files() if f.name.endswith("_views.sql"))


def _close(a, b) -> bool:
    """Two numbers from the view and from Python agree (None and NaN mean missing)."""
    missing_a = a is None or (isinstance(a, float) and math.isnan(a))
    missing_b = b is None or (isinstance(b, float) and math.isnan(b))
    if missing_a or missing_b:
        return missing_a and missing_b
    return math.isclose(float(a), float(b), rel_tol=VIEW_RTOL, abs_tol=0.0)


def _check_views(conn, report: CheckReport) -> None:
    """The views give, row by row, what labtool computes in Python (load_curve)."""
    from labtool.store.queries import load_curve
    from labtool.volumetrics.indices import pct_gmm_at

    if _schema_version(conn) < _views_version():
        return
    present = {r[0] for r in conn.execute("SELECT viewname FROM pg_views WHERE schemaname = 'public'")} \
        if _on_server(conn) else set(_introspect(conn).view_names())
    missing = [v for v in VIEWS if v not in present]
    if missing:
        report.add(f"views {', '.join(missing)} missing; expected the views of the schema (they show %Gmm to other "
                   "SQLite clients)")
        return
    # a specimen without gyration rows is reported by the orphan check
    for (sid,) in conn.execute("SELECT id FROM specimens s WHERE EXISTS (SELECT 1 FROM gyrations g "
                               "WHERE g.specimen_id = s.id) ORDER BY id").fetchall():
        c = load_curve(conn, sid, own_rice_only=True)  # the views use the mix's own Rice results only
        rows = conn.execute("SELECT gyration, height_mm, gmb_est, pct_gmm, phi_mix FROM curves WHERE specimen_id = ? "
                            "ORDER BY gyration", (sid,)).fetchall()
        report.count("view_curve_rows", len(rows))
        if [r[0] for r in rows] != [int(n) for n in c.gyration]:
            report.add(f"view curves, specimen {sid}: gyrations differ from the stored log; expected one row per gyration")
            continue
        python = {"height_mm": c.height_mm, "gmb_est": c.gmb_est, "pct_gmm": c.pct_gmm, "phi_mix": c.phi_mix}
        for column, values in python.items():
            for k, r in enumerate(rows):
                expected = None if values is None else float(values[k])
                if not _close(r[column], expected):
                    report.add(f"view curves, specimen {sid}, N = {r['gyration']}: {column} {r[column]} but labtool "
                               f"computes {expected}; expected the view to agree with the Python computation")
                    break
        s = conn.execute("SELECT * FROM specimen_summary WHERE specimen_id = ?", (sid,)).fetchone()
        report.count("view_summary_rows")
        at_ndes = None
        if s is not None and s["ndes"] is not None and int(s["ndes"]) in {int(n) for n in c.gyration}:
            at_ndes = pct_gmm_at(c.gyration, c.pct_gmm, int(s["ndes"]))
        summary = {"gmb": c.gmb, "gmm": c.gmm, "correction": c.correction,
                   "n_first": int(c.gyration[0]) if len(c.gyration) else None,
                   "n_final": int(c.gyration[-1]) if len(c.gyration) else None,
                   "pct_gmm_first": float(c.pct_gmm[0]) if len(c.pct_gmm) else None,
                   "pct_gmm_final": float(c.pct_gmm[-1]) if len(c.pct_gmm) else None, "pct_gmm_ndes": at_ndes}
        for column, value in summary.items():
            if s is None or not _close(s[column], value):
                report.add(f"view specimen_summary, specimen {sid}: {column} {None if s is None else s[column]} but "
                           f"labtool computes {value}; expected the view to agree with the Python computation")
