"""The throw-away PostgreSQL server the store's PostgreSQL tests run against
(scripts/pg_server.sh through tests/pgserver.py): real, on loopback only, with password
authentication over TCP."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import psycopg
import pytest

from pgserver import pg_db, pg_server  # noqa: F401


def test_server_answers_on_loopback_only(pg_server):  # noqa: F811
    with psycopg.connect(pg_server.url()) as conn:
        assert conn.execute("SHOW listen_addresses").fetchone()[0] == "127.0.0.1"
        assert int(conn.execute("SHOW port").fetchone()[0]) == pg_server.port
        assert conn.execute("SHOW server_version_num").fetchone()[0] >= "150000"


def test_tcp_needs_the_password(pg_server):  # noqa: F811
    with pytest.raises(psycopg.OperationalError, match="password authentication failed"):
        psycopg.connect(pg_server.url(password="wrong"), connect_timeout=10)


def test_each_test_has_its_own_empty_database(pg_db):  # noqa: F811
    with psycopg.connect(pg_db) as conn:
        tables = conn.execute("SELECT count(*) FROM pg_tables WHERE schemaname = 'public'").fetchone()[0]
    assert tables == 0


def test_without_the_server_binaries_the_tests_say_to_run_setup(tmp_path):
    """A machine without PostgreSQL fails these tests with one message naming scripts/setup.sh
    (CI installs the package), not a skip and not a traceback."""
    env = {**os.environ, "PG_BIN": str(tmp_path / "no-postgresql")}
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                           f"{Path(__file__).parent / 'test_pg_server.py'}::test_tcp_needs_the_password"],
                          capture_output=True, text=True, env=env, cwd=tmp_path)
    assert done.returncode == 1, done.stdout
    assert "PostgreSQL server binaries not found" in done.stdout and "run scripts/setup.sh" in done.stdout
    assert "Traceback" not in done.stdout
