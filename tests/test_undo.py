"""Undo: a superseded record comes back by re-importing its file with --replace, or with
``labtool restore``; both are audited, and ``history`` says what changed, field by field.
A store comes back from a backup with ``labtool restore-backup``."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

from conftest import ROOT
from engines import SQLITE_ONLY, check_store, db_path, dump_store, pg_db, pg_server, row, rows, seeded  # noqa: F401

LOG = ROOT / "templates" / "import" / "sgc_log_template.csv"


def version(tmp: Path, name: str, mass: str = "4341.0", mix: str = "EXAMPLE-MIX", gmb: bool = True) -> Path:
    text = LOG.read_text().replace("Mass (g),4341.0", f"Mass (g),{mass}").replace("Mix ID,EXAMPLE-MIX", f"Mix ID,{mix}")
    if not gmb:
        text = "\n".join(line for line in text.splitlines() if not line.startswith("Gmb,")) + "\n"
    path = tmp / name
    path.write_text(text)
    return path


def specimen(db: Path | str, ident: str = "EXAMPLE-1") -> dict:
    found = row(db, "SELECT * FROM specimens WHERE id = ?", (ident,))
    assert found is not None
    return found


def test_reimporting_the_old_file_with_replace_undoes_a_replace(run, seeded, tmp_path, check_store):  # noqa: F811
    """import v1; import --replace v2; import --replace v1 used to say 'already imported:
    nothing new' and keep v2."""
    v1 = version(tmp_path, "v1.csv", mass="4341.0")
    v2 = version(tmp_path, "v2.csv", mass="4350.5")
    run("import", "--replace", v1)  # EXAMPLE-1 already came with the template: the template's version
    run("import", "--replace", v2)
    assert specimen(seeded)["mass_g"] == 4350.5
    out = run("import", "--replace", v1).stdout
    assert "replaced 1 specimen" in out
    assert specimen(seeded)["mass_g"] == 4341.0
    # once back, importing it again changes nothing
    assert "already imported" in run("import", "--replace", v1).stdout
    check_store()
    history = run("history", "EXAMPLE-1").stdout
    assert "mass_g 4350.5 -> 4341" in history
    assert "mass_g 4341 -> 4350.5" in history


def test_restore_puts_back_the_superseded_version_and_is_audited(run, seeded, tmp_path, check_store):  # noqa: F811
    run("import", "--replace", version(tmp_path, "v2.csv", mass="4350.5"))
    entries = json.loads(run("history", "EXAMPLE-1", "--json").stdout)
    (replace,) = [e for e in entries if e["action"] == "replace" and e["entity"] == "specimen"]
    sup = replace["replaced"]["superseded_id"]
    before = dump_store(seeded)
    out = run("restore", "EXAMPLE-1").stdout
    assert f"specimen EXAMPLE-1: restored superseded #{sup}" in out
    assert specimen(seeded)["mass_g"] == 4341.0
    ((count,),) = rows(seeded, "SELECT count(*) FROM gyrations WHERE specimen_id = 'EXAMPLE-1'")
    ((snapshot,),) = rows(seeded, "SELECT snapshot FROM superseded WHERE id = ?", (sup,))
    assert count == len(json.loads(snapshot)["gyrations"]) == 6  # gyrations 0 to 5 of the log
    assert dump_store(seeded)["superseded"] != before["superseded"]  # the replaced version is kept in turn
    check_store()
    entries = json.loads(run("history", "EXAMPLE-1", "--json").stdout)
    restore = [e for e in entries if e["action"] == "restore"]
    assert len(restore) == 1 and restore[0]["details"]["restored_superseded_id"] == sup
    assert restore[0]["changes"] == ["mass_g 4350.5 -> 4341"]
    # the restore itself can be undone: the version it replaced is a superseded record
    kept = restore[0]["replaced"]["superseded_id"]
    run("restore", "--superseded", kept)
    assert specimen(seeded)["mass_g"] == 4350.5
    err = run("restore", "--superseded", kept, expect=1).stderr
    assert "already holds the version" in err
    assert "is not in the store" in run("restore", "--superseded", 999, expect=1).stderr
    assert "has no superseded version" in run("restore", "EXAMPLE-MIX", expect=1).stderr
    check_store()


def test_history_says_a_specimen_moved_to_another_mix(run, seeded, tmp_path):  # noqa: F811
    other = tmp_path / "mix.csv"
    other.write_text("Mix ID,OTHER-MIX\nPb (%),5.0\n\nSieve (mm),% passing\n12.5,100\n9.5,90\n4.75,60\n2.36,40\n0.075,5\n")
    run("import", other)
    run("import", "--replace", version(tmp_path, "moved.csv", mix="OTHER-MIX", gmb=False))
    line = next(l for l in run("history", "EXAMPLE-1").stdout.splitlines() if "replace specimen" in l)
    assert "moved from mix EXAMPLE-MIX to mix OTHER-MIX" in line
    # the mix it left shows the move too
    assert "moved from mix EXAMPLE-MIX to mix OTHER-MIX" in run("history", "EXAMPLE-MIX").stdout


def test_a_replacing_log_without_gmb_says_the_old_gmb_is_kept(run, seeded, tmp_path):  # noqa: F811
    result = run("import", "--replace", version(tmp_path, "nogmb.csv", mass="4350.5", gmb=False))
    assert "replaced by a log without a Gmb: its stored Gmb 2.412" in result.stderr
    assert "is kept for the new log" in result.stderr


@SQLITE_ONLY
def test_restore_backup_brings_the_store_back_and_keeps_the_replaced_one(run, seeded, tmp_path, check_store):  # noqa: F811
    copy = tmp_path / "copy.db"
    run("backup", copy)
    at_backup = {k: v for k, v in dump_store(seeded).items() if k != "audit_log"}
    run("import", "--replace", version(tmp_path, "v2.csv", mass="4350.5"))
    after_change = dump_store(seeded)
    out = run("restore-backup", copy).stdout
    assert "restored from" in out and "saved as" in out
    now = dump_store(seeded)
    assert {k: v for k, v in now.items() if k != "audit_log"} == at_backup
    assert specimen(seeded)["mass_g"] == 4341.0
    saved = next(tmp_path.glob("store.db.replaced-*.db"))
    assert dump_store(saved) == after_change  # nothing lost: the replaced store is kept whole
    entries = json.loads(run("history", "--json").stdout)
    assert entries[-1]["action"] == "restore" and entries[-1]["entity"] == "store"
    assert entries[-1]["details"]["previous_saved_as"] == str(saved)
    check_store()


@SQLITE_ONLY
def test_restore_backup_refuses_what_is_not_a_good_backup(run, seeded, tmp_path):  # noqa: F811
    before = dump_store(seeded)
    notes = tmp_path / "notes.db"
    notes.write_text("hello")
    assert "is not an SQLite file" in run("restore-backup", notes, expect=1).stderr
    other = tmp_path / "other.db"
    sqlite3.connect(other).execute("CREATE TABLE t (x)")
    assert "not a labtool store" in run("restore-backup", other, expect=1).stderr
    damaged = tmp_path / "damaged.db"
    run("backup", damaged)
    data = bytearray(damaged.read_bytes())
    data[4096 * 2: 4096 * 2 + 64] = b"\xff" * 64
    damaged.write_bytes(bytes(data))
    err = run("restore-backup", damaged, expect=1).stderr
    assert str(damaged) in err and "damaged" in err and "expected an intact" in err, err
    assert "is the store itself" in run("restore-backup", seeded, expect=1).stderr
    assert dump_store(seeded) == before
    assert not list(tmp_path.glob("store.db.replaced-*"))
