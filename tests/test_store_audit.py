"""The audit trail: every change recorded with time, user, command and file hash, in the
change's own transaction; append-only; deletions never silent; replaced records retrievable."""

from __future__ import annotations

import hashlib
import json
import sqlite3

import psycopg
import pytest

from conftest import PAPER_RUN, ROOT, SAMPLE
from engines import db_path, pg_db, pg_server  # noqa: F401
from labtool.cli import cli
from labtool.store import audit
from labtool.store.cli import register
from labtool.store.db import transaction

register(cli)
TEMPLATES = ROOT / "templates" / "import"


def sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def history(run, *args):
    return json.loads(run("history", *args, "--json").stdout)


def test_import_records_file_and_every_record(run, store):
    run("import", PAPER_RUN)
    entries = history(run, "3N50-1")
    assert [(e["action"], e["entity"]) for e in entries] == [("import", "specimen"), ("import", "gmb")]
    for e in entries:
        assert e["file_sha256"] == sha(PAPER_RUN)
        assert e["os_user"] == audit.os_user()
        assert e["at"].endswith("+00:00")
        assert e["command"].startswith("labtool")  # sys.argv: the real command line when run from a shell
    files = [e for e in history(run) if e["entity"] == "file"]
    assert [(f["entity_id"], f["details"]["added"]) for f in files] == [
        ("run.xlsx", {"mix": 3, "specimen": 9, "gmm": 6, "gmb": 9})]
    mix = history(run, "3N50")
    assert {e["entity"] for e in mix} == {"mix", "specimen", "gmm", "gmb"}
    assert sum(e["entity"] == "specimen" for e in mix) == 3
    text = run("history", "3N50-1").stdout
    assert "import specimen 3N50-1" in text and sha(PAPER_RUN)[:12] in text


def test_every_stored_record_has_an_audit_row(run, store):
    run("import", SAMPLE / "paper-3N", SAMPLE / "fhwa-pitc" / "Data.xlsx")
    n_records = sum(store.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
                    for t in ("mixes", "specimens", "gmm_results", "gmb_results"))
    n_audit = store.execute("SELECT count(*) FROM audit_log WHERE action = 'import' AND entity != 'file'").fetchone()[0]
    assert n_audit == n_records


def test_replace_is_recorded_and_the_old_record_retrievable(run, store, tmp_path):
    src = TEMPLATES / "sgc_log_template.csv"
    run("import", TEMPLATES / "run_template.xlsx")
    changed = tmp_path / "log.csv"
    changed.write_text(src.read_text().replace("5,113.6", "5,113.5"))
    run("import", changed, expect=1)  # refused without --replace: nothing recorded
    before = store.execute("SELECT count(*) FROM audit_log").fetchone()[0]
    outcome = json.loads(run("import", changed, "--replace", "--json").stdout)["files"][0]
    entries = history(run, "EXAMPLE-1")
    replace = [e for e in entries if e["action"] == "replace" and e["entity"] == "specimen"]
    assert len(replace) == 1
    r = replace[0]
    assert r["file_sha256"] == sha(changed)
    assert r["replaced"]["import_id"] == 1
    old = r["superseded"]
    assert old["row"]["import_id"] == 1
    assert [g["height_mm"] for g in old["gyrations"]][-1] == 113.6
    assert store.execute("SELECT height_mm FROM gyrations WHERE specimen_id = 'EXAMPLE-1' AND n = 5").fetchone()[0] == 113.5
    assert "superseded #" in run("history", "EXAMPLE-1").stdout
    added = store.execute("SELECT count(*) FROM audit_log").fetchone()[0] - before
    # the file, and one row per record added or replaced; unchanged records are no change
    assert added == 1 + sum(outcome["added"].values()) + sum(outcome["replaced"].values())
    assert outcome["replaced"]["specimen"] == 1


def test_gravity_replace_updates_in_place_without_a_deletion(run, store, tmp_path):
    run("import", TEMPLATES / "run_template.xlsx")
    log = tmp_path / "log.csv"
    log.write_text((TEMPLATES / "sgc_log_template.csv").read_text().replace("Gmb,2.412", "Gmb,2.415"))
    run("import", log, "--replace")
    actions = [(e["action"], e["entity"]) for e in history(run, "EXAMPLE-1")]
    assert ("replace", "gmb") in actions and ("delete", "gmb") not in actions
    assert store.execute("SELECT gmb FROM gmb_results WHERE specimen_id = 'EXAMPLE-1'").fetchone()[0] == 2.415


def test_dry_run_and_refused_imports_record_nothing(run, store, tmp_path):
    run("import", TEMPLATES / "run_template.xlsx", "--dry-run")
    assert store.execute("SELECT count(*) FROM audit_log WHERE action != 'migrate'").fetchone()[0] == 0
    bad = tmp_path / "bad.csv"
    bad.write_text("Specimen ID,X\nMix ID,NOPE\nMass (g),4800\nDiameter (mm),150\n\nGyration,Height (mm)\n0,130\n1,125\n")
    run("import", bad, expect=1)
    assert store.execute("SELECT count(*) FROM audit_log WHERE action != 'migrate'").fetchone()[0] == 0


def test_audit_log_superseded_and_imports_are_append_only(run, store, tmp_path):
    run("import", TEMPLATES / "run_template.xlsx")
    changed = tmp_path / "log.csv"
    changed.write_text((TEMPLATES / "sgc_log_template.csv").read_text().replace("5,113.6", "5,113.5"))
    run("import", changed, "--replace")
    for sql in ("UPDATE audit_log SET os_user = 'someone else'", "DELETE FROM audit_log",
                "UPDATE imports SET os_user = 'x'", "DELETE FROM imports WHERE id = 1",
                "UPDATE superseded SET snapshot = '{}'", "DELETE FROM superseded"):
        with pytest.raises((sqlite3.IntegrityError, psycopg.IntegrityError), match="append-only"):
            with transaction(store):
                store.execute(sql)


def test_a_delete_outside_labtool_is_recorded_with_the_row(run, store):
    run("import", TEMPLATES / "run_template.xlsx")
    with transaction(store):
        store.execute("DELETE FROM specimens WHERE id = 'EXAMPLE-1'")  # cascades to gyrations and its Gmb
    deleted = [e for e in history(run, "EXAMPLE-1") if e["action"] == "delete"]
    assert {e["entity"] for e in deleted} == {"specimen", "gmb"}
    spec = next(e for e in deleted if e["entity"] == "specimen")
    assert spec["replaced"]["row"]["mass_g"] == 4341.0
    assert spec["mix_id"] == "EXAMPLE-MIX"
    assert "DELETE outside labtool" in spec["command"]


def test_an_announced_delete_is_recorded_once(run, store):
    run("import", TEMPLATES / "run_template.xlsx")
    with transaction(store):
        audit.record(store, "delete", "gmb", "EXAMPLE-1", details={"reason": "test"})
        store.execute("DELETE FROM gmb_results WHERE specimen_id = 'EXAMPLE-1'")
    deleted = [e for e in history(run, "EXAMPLE-1") if e["action"] == "delete"]
    assert len(deleted) == 1 and deleted[0]["details"] == {"reason": "test"}
    assert deleted[0]["os_user"] == audit.os_user()


def test_record_refuses_to_run_outside_a_transaction(store):
    with pytest.raises(RuntimeError, match="inside the write transaction"):
        audit.record(store, "calibrate", "calibration", 1)
    with pytest.raises(ValueError, match="unknown audit action"):
        with transaction(store):
            audit.record(store, "tweak", "calibration", 1)


def test_record_rolls_back_with_the_change(store):
    with pytest.raises(ZeroDivisionError):
        with transaction(store):
            audit.record(store, "calibrate", "calibration", 7, details={"rmse": 0.3})
            1 / 0
    assert store.execute("SELECT count(*) FROM audit_log WHERE entity = 'calibration'").fetchone()[0] == 0
    with transaction(store):
        audit.record(store, "activate", "calibration", 7, replaced={"version": 6})
    row = store.execute("SELECT * FROM audit_log WHERE entity = 'calibration'").fetchone()
    assert row["action"] == "activate" and json.loads(row["replaced"]) == {"version": 6}


def test_history_of_an_unknown_id_is_a_clean_refusal(run, store):
    result = run("history", "NOPE", expect=1)
    assert "'NOPE' has no history" in result.stderr and "Traceback" not in result.stderr


def test_schema_migration_is_in_the_history(run, store):
    migrations = [e for e in history(run) if e["action"] == "migrate"]
    from labtool.store.db import latest_schema_version

    assert migrations and migrations[-1]["details"]["to_version"] == latest_schema_version()
