"""Nine processes at once on one store, all writing the same specimen id with different
values: without --replace exactly one wins and the others are refused with the stored
record named; with --replace every one lands as a replace of the one before, each kept as
superseded. Never "database is locked", never a lost or half-written record."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


from conftest import ROOT
from labtool.store.db import connect
from labtool.store.maintenance import check

LOG = ROOT / "templates" / "import" / "sgc_log_template.csv"
PROCESSES = 9


def logs(tmp: Path) -> list[Path]:
    out = []
    for i in range(PROCESSES):
        path = tmp / f"race{i}.csv"
        path.write_text(LOG.read_text().replace("Specimen ID,EXAMPLE-1", "Specimen ID,RACE-1")
                        .replace("Mass (g),4341.0", f"Mass (g),{4400 + i}.0"))
        out.append(path)
    return out


def race(db: Path, files: list[Path], *extra: str) -> list[subprocess.CompletedProcess]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    children = [subprocess.Popen([sys.executable, "-m", "labtool.cli", "--db", str(db), "import", *extra, str(f)],
                                 env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for f in files]
    results = []
    for c in children:
        out, err = c.communicate(timeout=600)
        results.append(subprocess.CompletedProcess(c.args, c.returncode, out, err))
    return results


def test_same_id_without_replace_one_wins(seeded, tmp_path):
    results = race(seeded, logs(tmp_path))
    won = [r for r in results if r.returncode == 0]
    lost = [r for r in results if r.returncode != 0]
    assert len(won) == 1, [r.stderr for r in results]
    for r in lost:
        assert r.returncode == 1 and "specimen 'RACE-1' is already in the store with different values" in r.stderr, r.stderr
        assert "locked" not in r.stderr and "internal error" not in r.stderr
    winner = int(Path(won[0].args[-1]).stem[4:])
    conn = connect(seeded)
    assert conn.execute("SELECT mass_g FROM specimens WHERE id = 'RACE-1'").fetchone()[0] == 4400 + winner
    assert conn.execute("SELECT count(*) FROM superseded").fetchone()[0] == 0
    assert check(conn).ok
    conn.close()


def test_same_id_with_replace_every_version_is_kept(seeded, tmp_path):
    results = race(seeded, logs(tmp_path), "--replace")
    assert all(r.returncode == 0 for r in results), [r.stderr for r in results]
    assert not any("locked" in r.stderr for r in results)
    conn = connect(seeded)
    final = conn.execute("SELECT mass_g FROM specimens WHERE id = 'RACE-1'").fetchone()[0]
    kept = [json.loads(s)["row"]["mass_g"] for (s,) in
            conn.execute("SELECT snapshot FROM superseded WHERE entity = 'specimen' AND entity_id = 'RACE-1' ORDER BY id")]
    # every version is either the stored one or a superseded one: none lost
    assert sorted(kept + [final]) == [4400.0 + i for i in range(PROCESSES)]
    replaces = conn.execute("SELECT count(*) FROM audit_log WHERE action = 'replace' AND entity = 'specimen' "
                            "AND entity_id = 'RACE-1'").fetchone()[0]
    assert replaces == PROCESSES - 1
    assert check(conn).ok
    conn.close()
