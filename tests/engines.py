"""The same store-level tests on both engines: a test module that imports these fixtures

    from engines import check_store, db_path, pg_db, pg_server, seeded  # noqa: F401

runs each of its tests twice, on an SQLite file and on a PostgreSQL database of its own (a
real server, tests/pgserver.py, started only when a PostgreSQL variant runs). ``db_path`` is
then the store's target, a path or a URL, as ``--db`` and ``labtool.open`` take it; the
``run`` fixture of conftest.py follows it. Tests read the store through labtool's own
connection (:func:`rows`, :func:`dump_store`), never through ``sqlite3``.
"""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

import pytest

from conftest import ROOT, TEMPLATE, Runner
from labtool.store.db import connect
from labtool.store.engine import is_server_url
from pgserver import pg_db, pg_server  # noqa: F401

ENGINES = ("sqlite", "postgresql")
# on a test of what only an SQLite file has (restore-backup, the file itself): SQLite only
SQLITE_ONLY = pytest.mark.parametrize("db_path", ["sqlite"], indirect=True)


@pytest.fixture(params=ENGINES)
def db_path(request, tmp_path) -> Path | str:
    """This test's store: a file path on SQLite, a new database's URL on PostgreSQL."""
    if request.param == "sqlite":
        return tmp_path / "store.db"
    return request.getfixturevalue("pg_db")


@pytest.fixture
def seeded(db_path, request) -> Path | str:
    """As conftest's ``seeded`` (the import template's mix EXAMPLE-MIX, specimen EXAMPLE-1 and
    gravities), on either engine: the SQLite file is copied, the server's store imported."""
    if is_server_url(db_path):
        with contextlib.chdir(ROOT):
            Runner(db_path)("import", TEMPLATE)
    else:
        shutil.copy(request.getfixturevalue("_template_store"), db_path)
    return db_path


@pytest.fixture
def check_store(db_path, tmp_path_factory):
    """``check_store()`` runs ``labtool check`` on this test's store and expects it clean. On
    a server, where the full check works on SQLite files only, it checks the server's rows
    in their ``labtool backup`` copy (every table, one consistent snapshot)."""
    def check():
        if is_server_url(db_path):
            copy = tmp_path_factory.mktemp("check") / "copy.db"
            Runner(db_path)("backup", copy)
            return Runner(copy)("check")
        return Runner(db_path)("check")
    return check


@contextlib.contextmanager
def _reading(target):
    conn = connect(target, migrate=False, create=False)
    try:
        yield conn
    finally:
        conn.close()


def rows(target, sql: str, params: tuple = ()) -> list[tuple]:
    """The rows of one query, as plain tuples, read through labtool's connection."""
    with _reading(target) as conn:
        return [tuple(r) for r in conn.execute(sql, params).fetchall()]


def row(target, sql: str, params: tuple = ()) -> dict | None:
    """The first row of one query by column name (None: no row)."""
    with _reading(target) as conn:
        found = conn.execute(sql, params).fetchone()
        return None if found is None else dict(zip(found.keys(), found))


def tables(conn) -> list[str]:
    if getattr(conn, "engine", "sqlite") == "postgresql":
        sql = "SELECT tablename FROM pg_tables WHERE schemaname = current_schema() ORDER BY tablename"
    else:
        sql = "SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name"
    return [r[0] for r in conn.execute(sql)]


def dump_store(target, columns: dict[str, list[str]] | None = None) -> dict:
    """Every row of every table of the store on either engine (only the given ``columns`` of
    each table when given), for comparing a store before and after a command."""
    with _reading(target) as conn:
        select = lambda t: ", ".join(columns[t]) if columns and t in columns else "*"  # noqa: E731
        return {t: sorted(repr(tuple(r)) for r in conn.execute(f"SELECT {select(t)} FROM {t}").fetchall())
                for t in tables(conn)}


# ---- branch pgcal: module-scoped stores on either engine ----------------------------------------

@contextlib.contextmanager
def server_database(server, prefix: str = "m"):
    """A new database on the test server (``pg_server``) for a module's shared store: its URL;
    dropped after."""
    import uuid

    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    server.sql(f"CREATE DATABASE {name}")
    try:
        yield server.url(name)
    finally:
        server.sql(f"DROP DATABASE {name} WITH (FORCE)")


@contextlib.contextmanager
def module_target(request, tmp_path_factory, filename: str):
    """The target of a module-scoped store fixture with ``params=ENGINES``: a new file on
    SQLite, a new database on PostgreSQL (``yield`` inside it; the database goes after)."""
    if request.param == "sqlite":
        yield tmp_path_factory.mktemp(Path(filename).stem) / filename
        return
    with server_database(request.getfixturevalue("pg_server")) as url:
        yield url


def sqlite_only(fixture: str):
    """SQLITE_ONLY for a test on a module-scoped store fixture named ``fixture``."""
    return pytest.mark.parametrize(fixture, ["sqlite"], indirect=True)
