"""Shared fixtures: a fresh store per test and a CLI runner against it."""

from __future__ import annotations

import contextlib
import gc
import shlex
import shutil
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
TEMPLATE = ROOT / "templates" / "import" / "run_template.xlsx"
DEMO_SH = ROOT / "scripts" / "demo.sh"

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


def _built_store(path: Path, calls: list[list]) -> Path:
    """A store made by these labtool calls, run from the repository root, built once per test
    process and left as one file (its WAL checkpointed) for tests to copy."""
    run = Runner(path)
    with contextlib.chdir(ROOT):
        for args in calls:
            run(*args)
    gc.collect()  # the in-process commands' connection
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    return path


@pytest.fixture(scope="session")
def _template_store(tmp_path_factory) -> Path:
    return _built_store(tmp_path_factory.mktemp("template-store") / "store.db", [["import", TEMPLATE]])


@pytest.fixture(scope="session")
def _paper_store(tmp_path_factory) -> Path:
    return _built_store(tmp_path_factory.mktemp("paper-store") / "store.db", [["import", PAPER_RUN]])


@pytest.fixture
def seeded(_template_store, db_path) -> Path:
    """This test's store holding the import template (templates/import/run_template.xlsx):
    its mix EXAMPLE-MIX, specimen EXAMPLE-1 and gravities, as `labtool import` leaves them."""
    shutil.copy(_template_store, db_path)
    return db_path


@pytest.fixture
def filled(_paper_store, db_path) -> Path:
    """This test's store holding sample_data/paper-3N/run.xlsx (mixes 3N30, 3N50, 3N100)."""
    shutil.copy(_paper_store, db_path)
    return db_path


def demo_store_commands() -> list[list[str]]:
    """The labtool calls of scripts/demo.sh that build its store: its imports and calibration."""
    calls = [shlex.split(line)[1:] for line in DEMO_SH.read_text(encoding="utf-8").splitlines() if line.startswith("$L ")]
    return [c for c in calls if c[0] in ("import", "calibrate")]


@pytest.fixture(scope="session")
def demo_store(tmp_path_factory) -> Path:
    """The store `make demo` builds (scripts/demo.sh's import and calibrate lines, run from
    the repository root), built once per test process: read it, or copy it to change it."""
    return _built_store(tmp_path_factory.mktemp("demo") / "demo.db", demo_store_commands())


def dump_store(path: Path, columns: dict[str, list[str]] | None = None) -> dict:
    """Every row of every table, for comparing a store before and after a command (only the
    given ``columns`` of each table when given)."""
    conn = sqlite3.connect(path)
    tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
    select = lambda t: ", ".join(columns[t]) if columns and t in columns else "*"  # noqa: E731
    out = {t: sorted(map(repr, conn.execute(f"SELECT {select(t)} FROM {t}").fetchall())) for t in tables}
    conn.close()
    return out
