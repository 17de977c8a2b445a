"""A real PostgreSQL server for the tests of the store on PostgreSQL: one throw-away cluster
per test session (per pytest-xdist worker), started with scripts/pg_server.sh in a temporary
folder and stopped at the end; each test gets a database of its own in it. Nothing mocked.

A test module uses it with ``from pgserver import pg_server, pg_db  # noqa: F401``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import pytest

from conftest import ROOT

SCRIPT = ROOT / "scripts" / "pg_server.sh"


@dataclass(frozen=True)
class PgServer:
    folder: Path
    port: int
    password: str  # the superuser's (postgres)

    def url(self, dbname: str = "postgres", user: str = "postgres", password: str | None = None) -> str:
        """A URL over TCP on loopback; the superuser's password unless another is given."""
        secret = self.password if password is None and user == "postgres" else password
        auth = quote(user) + (":" + quote(secret, safe="") if secret else "")
        return f"postgresql://{auth}@127.0.0.1:{self.port}/{dbname}"

    def sql(self, statement: str, dbname: str = "postgres") -> None:
        """Run one statement as the superuser (autocommit: CREATE DATABASE needs it)."""
        import psycopg

        with psycopg.connect(self.url(dbname), autocommit=True) as conn:
            conn.execute(statement)


def _binaries_present() -> bool:
    """Debian's server binaries (or those in $PG_BIN, as scripts/pg_server.sh reads it)."""
    if os.environ.get("PG_BIN"):
        return Path(os.environ["PG_BIN"], "pg_ctl").exists()
    return any(Path(p, "pg_ctl").exists() for p in Path("/usr/lib/postgresql").glob("*/bin"))


MISSING = ("PostgreSQL server binaries not found (pg_ctl in /usr/lib/postgresql/*/bin or $PG_BIN); "
           "run scripts/setup.sh (it installs Debian's postgresql package)")


_RUNNING: list[PgServer] = []
"""This process's server. Each test module that imports ``pg_server`` holds a fixture of its
own (session-scoped, but one per module): the first one started starts the server, the others
share it, and the first one, torn down last at the session's end, stops it."""


@pytest.fixture(scope="session")
def pg_server():
    if _RUNNING:
        yield _RUNNING[0]
        return
    if not _binaries_present():
        pytest.fail(MISSING, pytrace=False)
    # under /tmp (searchable by everyone): as root the server runs as the user postgres,
    # which must reach the folder
    folder = Path(tempfile.mkdtemp(prefix="labtool-pg-", dir="/tmp"))
    done = subprocess.run(["bash", str(SCRIPT), "start", str(folder)], capture_output=True, text=True)
    if done.returncode != 0:
        shutil.rmtree(folder, ignore_errors=True)
        pytest.fail(f"scripts/pg_server.sh start failed: {done.stderr.strip()}", pytrace=False)
    server = PgServer(folder, int(done.stdout.split()[-1]), (folder / "superuser_password").read_text().strip())
    _RUNNING.append(server)
    try:
        yield server
    finally:
        _RUNNING.clear()
        subprocess.run(["bash", str(SCRIPT), "stop", str(folder)], capture_output=True, text=True)
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture
def pg_db(pg_server):
    """A new, empty database for one test: its superuser URL. Dropped afterwards."""
    name = "t_" + uuid.uuid4().hex[:12]
    pg_server.sql(f"CREATE DATABASE {name}")
    yield pg_server.url(name)
    pg_server.sql(f"DROP DATABASE {name} WITH (FORCE)")
