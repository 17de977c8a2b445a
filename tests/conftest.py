"""Shared fixtures: a fresh store per test and a CLI runner against it."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import settings


from labtool.cli import cli
from labtool.store.db import connect

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"
PAPER_RUN = SAMPLE / "paper-3N" / "run.xlsx"
FHWA = SAMPLE / "fhwa-pitc" / "Data.xlsx"

# Property tests draw the same examples on every run, so a CI result does not depend on
# the draw; a case worth keeping is pinned with @example beside its test.
settings.register_profile("labtool", derandomize=True, database=None)
settings.load_profile("labtool")


@pytest.fixture
def db_path(tmp_path) -> Path:
    return tmp_path / "store.db"


@pytest.fixture
def store(db_path) -> sqlite3.Connection:
    conn = connect(db_path)
    yield conn
    conn.close()


class Runner:
    def __init__(self, db: Path):
        self.db = db
        self.runner = CliRunner()

    def __call__(self, *args: str, expect: int | None = 0):
        result = self.runner.invoke(cli, ["--db", str(self.db), *map(str, args)], catch_exceptions=False)
        if expect is not None:
            assert result.exit_code == expect, f"exit {result.exit_code}\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}"
        return result


@pytest.fixture
def run(db_path) -> Runner:
    return Runner(db_path)


def dump_store(path: Path, columns: dict[str, list[str]] | None = None) -> dict:
    """Every row of every table, for comparing a store before and after a command (only the
    given ``columns`` of each table when given)."""
    conn = sqlite3.connect(path)
    tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
    select = lambda t: ", ".join(columns[t]) if columns and t in columns else "*"  # noqa: E731
    out = {t: sorted(map(repr, conn.execute(f"SELECT {select(t)} FROM {t}").fetchall())) for t in tables}
    conn.close()
    return out
