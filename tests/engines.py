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
import uuid
from pathlib import Path
from urllib.parse import urlsplit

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
def check_store(db_path):
    """``check_store()`` runs the full ``labtool check`` on this test's store (a file, or the
    server's own rows and catalog) and expects it clean."""
    def check():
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


# ---- module-scoped stores on either engine ---------------------------------------------------

@contextlib.contextmanager
def server_database(server, prefix: str = "m"):
    """A new database on the test server (``pg_server``) for a module's shared store: its URL;
    dropped after."""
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


# ---- the import and QC tests on both engines ------------------------------------------------

def no_store(target) -> bool:
    """Nothing of a store at ``target``: no SQLite file, or a database without any table (a
    refused import or a dry run on an empty database must not create labtool's schema)."""
    if is_server_url(target):
        import psycopg

        with psycopg.connect(target, autocommit=True) as conn:
            return conn.execute("SELECT count(*) FROM pg_tables WHERE schemaname = current_schema()").fetchone()[0] == 0
    return not Path(target).exists()


@pytest.fixture
def db_path_sqlite_first(request, tmp_path) -> Path | str:
    """``db_path`` for a module of tests that mostly check how a file is read: an SQLite file,
    and also a PostgreSQL database for the tests marked ON_BOTH_ENGINES. A module takes it with
    ``from engines import ON_BOTH_ENGINES, db_path_sqlite_first as db_path``."""
    if getattr(request, "param", "sqlite") == "sqlite":
        return tmp_path / "store.db"
    return request.getfixturevalue("pg_db")


ON_BOTH_ENGINES = pytest.mark.parametrize("db_path", ENGINES, indirect=True)


@pytest.fixture(scope="module", params=ENGINES)
def module_db_path(request, tmp_path_factory) -> Path | str:
    """A store that the tests of one module share (built once by a module fixture), once per
    engine: a file path on SQLite, the URL of a database of its own on PostgreSQL."""
    with module_target(request, tmp_path_factory, "store.db") as target:
        yield target


@pytest.fixture
def store_copy(tmp_path):
    """``store_copy(source)``: a copy of the store ``source`` (a module's shared store) for one
    test to change, on the same engine: the file copied on SQLite; on PostgreSQL a new database
    made with the source as its template (dropped after the test)."""
    made: list[str] = []

    def copy(source: Path | str) -> Path | str:
        if not is_server_url(source):
            return Path(shutil.copy(source, tmp_path / "copy.db"))
        import gc

        gc.collect()  # a template must have no session: the in-process commands' connections go now
        parts = urlsplit(str(source))
        made.append(parts._replace(path="/c_" + uuid.uuid4().hex[:12]).geturl())
        _on_server(source, f"CREATE DATABASE {_dbname(made[-1])} TEMPLATE {_dbname(source)}")
        return made[-1]

    yield copy
    for url in made:
        _on_server(url, f"DROP DATABASE {_dbname(url)} WITH (FORCE)")


def _dbname(url: str) -> str:
    return urlsplit(str(url)).path.lstrip("/")


def _on_server(url: str, statement: str) -> None:
    """One statement on the server of ``url``, from its database postgres (autocommit)."""
    import psycopg

    with psycopg.connect(urlsplit(str(url))._replace(path="/postgres").geturl(), autocommit=True) as admin:
        admin.execute(statement)
