"""kill -9 of an import at random moments: the store stays consistent, each file is fully
present or absent, and running the import again completes it without duplicates."""

from __future__ import annotations

import os
import random
import shutil
import signal
import sqlite3
import multiprocessing
from pathlib import Path

import pytest

from conftest import ROOT
from labtool.store.db import connect
from labtool.store.imports import import_files
from labtool.store.maintenance import check

TEMPLATE_RUN = ROOT / "templates" / "import" / "run_template.xlsx"
GYRATIONS = 40

def one_command(db: str, logs: str, ticks) -> None:
    """``labtool import LOGS``: the 30 files in one command (one transaction); one tick as it
    starts."""
    from labtool.cli import cli
    ticks.release()
    cli(["--db", db, "import", logs], prog_name="labtool")


def file_by_file(db: str, logs: str, ticks) -> None:
    """``labtool import FILE`` for each file in turn (one transaction each); a tick after
    each file's import returned (committed)."""
    conn = connect(db)
    for p in sorted(Path(logs).iterdir()):
        import_files(conn, [p], command="labtool import " + p.name)
        ticks.release()


def write_logs(folder: Path, n: int, prefix: str = "CR", gyrations: int = GYRATIONS) -> list[Path]:
    """``n`` valid height logs of the template mix EXAMPLE-MIX, specimens PREFIX-00 ..."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        lines = [f"Specimen ID,{prefix}-{i:02d}", "Mix ID,EXAMPLE-MIX", f"Mass (g),{4700 + i}", "Diameter (mm),150",
                 "Pressure (kPa),600", "Angle (deg),1.16", "Gmb,2.40", "", "Gyration,Height (mm)"]
        h = 130.0
        for g in range(gyrations + 1):
            lines.append(f"{g},{h:.1f}")
            h = max(h - max(0.1, 6.0 / (g + 1)), 110.0)
        path = folder / f"log{i:02d}.csv"
        path.write_text("\n".join(lines) + "\n")
        paths.append(path)
    return paths


@pytest.fixture(scope="module")
def seeded(tmp_path_factory):
    """A store holding the template mix, and 30 logs for it."""
    base = tmp_path_factory.mktemp("crash")
    db = base / "seed.db"
    conn = connect(db)
    import_files(conn, [TEMPLATE_RUN], command="labtool import run_template.xlsx")
    conn.close()  # checkpoints the WAL: the seed is one file
    logs = base / "logs"
    write_logs(logs, 30)
    return db, logs


def verify(db: Path, logs: Path, *, all_or_nothing: bool) -> int:
    """Consistency after a kill; returns how many of the logs are in the store."""
    conn = sqlite3.connect(db)
    conn.row_factory = sqlite3.Row
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
    specimens = {r["id"]: r for r in conn.execute("SELECT * FROM specimens WHERE id LIKE 'CR-%'")}
    files = {r["file_name"] for r in conn.execute("SELECT file_name FROM imports WHERE file_name LIKE 'log%'")}
    assert len(files) == len(specimens)  # no imports row without its records, nor records without theirs
    for sid in specimens:
        n_rows = conn.execute("SELECT count(*) FROM gyrations WHERE specimen_id = ?", (sid,)).fetchone()[0]
        assert n_rows == GYRATIONS + 1, sid
        assert conn.execute("SELECT gmb FROM gmb_results WHERE specimen_id = ?", (sid,)).fetchone()[0] == 2.40
        audit = conn.execute("SELECT count(*) FROM audit_log WHERE entity_id = ? AND action = 'import'", (sid,)).fetchone()[0]
        assert audit == 2, sid  # the specimen and its Gmb
    assert conn.execute("SELECT count(*) FROM audit_log WHERE entity = 'file' AND entity_id LIKE 'log%'").fetchone()[0] == len(files)
    conn.close()
    if all_or_nothing:
        assert len(specimens) in (0, 30)
    return len(specimens)


def rerun_completes(db: Path, logs: Path, full_check: bool = True) -> None:
    conn = connect(db)
    outcomes = import_files(conn, sorted(logs.iterdir()), command="labtool import logs")
    assert all(o.status == "imported" or o.status.startswith("already imported") for o in outcomes)
    assert conn.execute("SELECT count(*) FROM specimens WHERE id LIKE 'CR-%'").fetchone()[0] == 30
    assert conn.execute("SELECT count(DISTINCT sha256) = count(*) FROM imports").fetchone()[0] == 1
    assert conn.execute("SELECT count(*) FROM gyrations WHERE specimen_id LIKE 'CR-%'").fetchone()[0] == 30 * (GYRATIONS + 1)
    if full_check:
        report = check(conn)
        assert report.ok, [str(p) for p in report.problems]
    conn.close()


def kill_at_random(seeded, tmp_path, seeds: range, max_delay_s: float = 0.15) -> dict:
    """One child process per seed (forked, so that the time goes into importing rather than
    starting Python), sent SIGKILL at a random moment: a random delay after it started (one
    command) or after a random number of its files were committed (file by file), counted by
    the child's ticks, so that a slow or busy machine moves the moment but not the case; then
    the checks and the rerun. A file whose import returned is still there after the kill."""
    db_seed, logs = seeded
    fork = multiprocessing.get_context("fork")
    stats = {"killed": 0, "finished": 0, "present": []}
    for seed in seeds:
        rng = random.Random(seed)
        db = tmp_path / f"s{seed}.db"
        shutil.copy(db_seed, db)
        target = one_command if seed % 2 == 0 else file_by_file
        ticks = fork.Semaphore(0)
        proc = fork.Process(target=target, args=(str(db), str(logs), ticks))
        proc.start()
        committed = 0 if seed % 2 == 0 else rng.randint(1, 20)
        for _ in range(max(committed, 1)):
            assert ticks.acquire(timeout=120), "the import did not progress"
        proc.join(rng.uniform(0.0, max_delay_s * (0.7 if seed % 2 == 0 else 0.2)))  # into the next file(s)
        if proc.is_alive():
            os.kill(proc.pid, signal.SIGKILL)
            stats["killed"] += 1
        else:
            stats["finished"] += 1
        proc.join(30)
        assert proc.exitcode in (0, -signal.SIGKILL), proc.exitcode
        stats["present"].append(verify(db, logs, all_or_nothing=seed % 2 == 0))
        assert stats["present"][-1] >= committed, (seed, committed, stats["present"][-1])
        rerun_completes(db, logs, full_check=seed % 4 == 0)
    return stats


def test_kill_9_during_import_leaves_a_consistent_store(seeded, tmp_path):
    stats = kill_at_random(seeded, tmp_path, range(24))
    assert stats["killed"] >= 12, stats  # most runs die mid-way, not after the end
    assert any(0 < n < 30 for n in stats["present"]), stats  # some file-by-file runs die between commits
    assert sum(n in (0, 30) for n in stats["present"][::2]) == 12


@pytest.mark.slow
def test_kill_9_during_import_many_seeds(seeded, tmp_path):
    stats = kill_at_random(seeded, tmp_path, range(200))
    assert stats["killed"] >= 100, stats
