"""Correcting mistakes: rename and delete keep what they remove (superseded), are audited,
and restore undoes them with the audit trail kept and `labtool check` clean; ids are
resolved ignoring letter case when unambiguous, with "did you mean" otherwise."""

from __future__ import annotations

import json

import pytest

from conftest import ROOT
from engines import check_store, db_path, dump_store, pg_db, pg_server, rows  # noqa: F401

LAYOUTS = ROOT / "tests" / "import_layouts"
MIX = LAYOUTS / "mix_lay.csv"
LOG = LAYOUTS / "log_without_gmb.csv"              # specimen LAY-G1
BENCH = LAYOUTS / "gravities_bench_no_test_column.csv"  # its Gmb by SSD masses
GMB_G1 = 4857.2 / (4865.4 - 2815.6)                # A/(B − C), AASHTO T 166
RECORDS = ("specimens", "gyrations", "gmb_results", "gmm_results", "mixes", "gradations", "specimen_exclusions")


def records(target) -> dict:
    return {t: v for t, v in dump_store(target).items() if t in RECORDS}


def audit_rows(target) -> list:
    return rows(target, "SELECT * FROM audit_log ORDER BY id")


@pytest.fixture
def lay(run, db_path):  # noqa: F811
    run("import", MIX, LOG, BENCH)
    run("exclude", "LAY-G1", "--reason", "cracked edge")
    return db_path


def test_rename_moves_everything_and_restore_undoes_it(run, lay, check_store):  # noqa: F811
    before, trail = records(lay), audit_rows(lay)
    out = run("rename", "lay-g1", "LAY-G9").stdout  # the old id typed in lower case
    assert "specimen LAY-G1 renamed LAY-G9" in out
    assert rows(lay, "SELECT id FROM specimens") == [("LAY-G9",)]
    assert rows(lay, "SELECT gmb FROM gmb_results WHERE specimen_id = 'LAY-G9'")[0][0] == pytest.approx(GMB_G1)
    assert rows(lay, "SELECT reason FROM specimen_exclusions") == [("cracked edge",)]
    assert rows(lay, "SELECT count(*) FROM gyrations WHERE specimen_id = 'LAY-G9'") == [(11,)]
    check_store()
    history = run("history", "LAY-G1").stdout
    assert "delete specimen LAY-G1" in history and "renamed to LAY-G9" in history
    curve = json.loads(run("curve", "LAY-G9", "--json").stdout)
    assert curve["gmb"] == pytest.approx(GMB_G1)

    run("restore", "LAY-G1")
    assert records(lay) == before  # the record as it was, with its Gmb and exclusion
    after = audit_rows(lay)
    assert after[:len(trail)] == trail and len(after) > len(trail)  # the trail only grows
    check_store()
    run("restore", "LAY-G9")  # the restore is undone the same way
    assert rows(lay, "SELECT id FROM specimens") == [("LAY-G9",)]
    check_store()


def test_rename_refuses_a_taken_or_bad_id(run, lay, tmp_path):
    other = tmp_path / "other.csv"
    other.write_text(LOG.read_text().replace("LAY-G1", "LAY-G2"))
    run("import", other)
    before = dump_store(lay)
    assert "specimen 'LAY-G2' is already in the store; expected a new id" in run("rename", "LAY-G1", "lay-g2", expect=1).stderr
    assert "new id '' is empty" in run("rename", "LAY-G1", " ", expect=1).stderr
    assert dump_store(lay) == before


def test_delete_and_restore_a_specimen(run, lay, check_store):  # noqa: F811
    before = records(lay)
    out = run("delete", "LAY-G1", "--reason", "compacted from the wrong bag").stdout
    sup = int(out.split("superseded #")[1].split(";")[0])
    assert rows(lay, "SELECT count(*) FROM specimens") == [(0,)]
    assert rows(lay, "SELECT count(*) FROM gmb_results") == [(0,)]
    check_store()
    history = run("history", "LAY-G1").stdout
    assert "delete specimen LAY-G1" in history and "reason: compacted from the wrong bag" in history
    assert "DELETE outside labtool" not in history
    run("restore", "--superseded", str(sup))
    assert records(lay) == before
    check_store()


def test_delete_needs_a_reason(run, lay):
    before = dump_store(lay)
    assert run("delete", "LAY-G1", expect=2).exit_code == 2
    assert "no reason given" in run("delete", "LAY-G1", "--reason", "  ", expect=1).stderr
    assert dump_store(lay) == before


def test_delete_a_mix_only_without_specimens(run, lay, tmp_path, check_store):  # noqa: F811
    assert "mix LAY has 1 specimen; expected a mix without specimens" in run("delete", "LAY", "--reason", "x", expect=1).stderr
    empty = tmp_path / "empty_mix.csv"
    empty.write_text(MIX.read_text().replace("Mix ID,LAY", "Mix ID,EMPTY"))
    run("import", empty)
    before = records(lay)
    out = run("delete", "empty", "--reason", "typed twice").stdout  # with its Rice result
    assert out.startswith("mix EMPTY deleted")
    assert rows(lay, "SELECT count(*) FROM gmm_results WHERE mix_id = 'EMPTY'") == [(0,)]
    sups = [r[0] for r in rows(lay, "SELECT id FROM superseded WHERE entity_id IN ('EMPTY', 'EMPTY / mix design') ORDER BY id")]
    check_store()
    for sup in reversed(sups):  # the mix, then its Rice result
        run("restore", "--superseded", str(sup))
    assert records(lay) == before
    check_store()


def test_delete_one_rice_result_or_a_gmb(run, lay, check_store):  # noqa: F811
    before = records(lay)
    out = run("delete", "LAY", "--rice", "mix design", "--reason", "bowl not de-aired").stdout
    assert out.startswith("gmm LAY / mix design deleted")
    assert "has no Rice result '9'; expected one of: none" in run("delete", "LAY", "--rice", "9", "--reason", "x", expect=1).stderr
    out = run("delete", "LAY-G1", "--gmb", "--reason", "wrong specimen weighed").stdout
    assert out.startswith("gmb LAY-G1 deleted")
    curve = json.loads(run("curve", "LAY-G1", "--json").stdout)
    assert curve["gmb"] is None and curve["gmm"] is None
    check_store()
    run("restore", "--superseded", "1")
    run("restore", "--superseded", "2")
    assert records(lay) == before
    check_store()


def test_ids_ignore_case_when_unambiguous_and_suggest_otherwise(run, lay, tmp_path):
    assert json.loads(run("curve", "lay-G1", "--json").stdout)["specimen"] == "LAY-G1"
    assert json.loads(run("volumetrics", "lay", "--json").stdout)["mix_id"] == "LAY"
    err = run("curve", "LAY-G2", expect=1).stderr
    assert "specimen 'LAY-G2' is not in the store; did you mean 'LAY-G1'?" in err
    twin = tmp_path / "twin.csv"
    twin.write_text(LOG.read_text().replace("LAY-G1", "lay-g1"))
    run("import", twin)
    err = run("curve", "Lay-G1", expect=1).stderr
    assert "'Lay-G1' matches 2 stored specimen ids that differ only in letter case; did you mean 'LAY-G1', 'lay-g1'?" in err
    assert json.loads(run("curve", "lay-g1", "--json").stdout)["specimen"] == "lay-g1"  # an exact id is never ambiguous
