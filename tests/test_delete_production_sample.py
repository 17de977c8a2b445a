"""`labtool delete MIX --sample ID`: a production sample deleted by mistake or for cause
leaves the charts and PWL, is kept whole in ``superseded`` and comes back with `restore`."""

from __future__ import annotations

import json

from engines import db_path, dump_store, pg_db, pg_server, rows  # noqa: F401
from test_qc_binder_gradation import MIX_ID, _cli, _csv, _mix, _qc, _rows


def _store(tmp_path, db):
    _cli(db, "import", _mix(tmp_path), _csv(tmp_path / "samples.csv", _rows()))
    return db


def _sample_rows(db, sample):
    head = rows(db, "SELECT * FROM production_samples WHERE mix_id = ? AND sample = ?", (MIX_ID, sample))
    sieves = rows(db, "SELECT * FROM production_sieves WHERE mix_id = ? AND sample = ? ORDER BY sieve_mm", (MIX_ID, sample))
    return head, sieves


def test_deleting_a_sample_takes_it_off_the_charts_and_restore_puts_it_back(tmp_path, db_path):  # noqa: F811
    db = _store(tmp_path, db_path)
    before = _sample_rows(db, "P-06")
    assert len(before[0]) == 1 and len(before[1]) == 5  # 12.5, 9.5, 4.75, 2.36, 0.075 mm
    out = json.loads(_cli(db, "delete", MIX_ID, "--sample", "P-06", "--reason", "split mislabelled", "--json").stdout)
    assert (out["deleted"], out["id"], out["reason"]) == ("sample", f"{MIX_ID} / P-06", "split mislabelled")
    assert _sample_rows(db, "P-06") == ([], [])
    binder = {x["key"]: x for x in _qc(db)["quantities"]}["binder_content"]
    # P-06 (5.72 %) was the one sample beyond the 5.7 % tolerance: its flag goes with it
    assert [p["specimen"] for p in binder["points"]] == [f"P-{i:02d}" for i in (1, 2, 3, 4, 5, 7, 8, 9, 10)]
    assert binder["flags"] == []
    history = _cli(db, "history", MIX_ID).stdout
    assert "split mislabelled" in history
    (sup,) = out["superseded_ids"]
    _cli(db, "restore", "--superseded", sup)
    assert _sample_rows(db, "P-06") == before  # the row and its sieves exactly as imported
    binder = {x["key"]: x for x in _qc(db)["quantities"]}["binder_content"]
    assert [f["specimens"] for f in binder["flags"]] == [["P-06"]]


def test_an_unknown_sample_is_named_with_the_ones_there_and_nothing_changes(tmp_path, db_path):  # noqa: F811
    db = _store(tmp_path, db_path)
    snapshot = dump_store(db)
    r = _cli(db, "delete", MIX_ID, "--sample", "P-99", "--reason", "x", expect=1)
    assert f"mix {MIX_ID} has no production sample 'P-99'; expected one of: P-01, P-02" in r.output
    assert dump_store(db) == snapshot


def test_a_mix_with_production_samples_is_not_deleted_and_options_do_not_combine(tmp_path, db_path):  # noqa: F811
    db = _store(tmp_path, db_path)  # the mix, its 10 samples, no specimens
    snapshot = dump_store(db)
    r = _cli(db, "delete", MIX_ID, "--reason", "x", expect=1)
    assert (f"mix {MIX_ID} has 10 production samples; expected a mix without production samples "
            "(delete them first: --sample ID)") in r.output
    r = _cli(db, "delete", MIX_ID, "--sample", "P-01", "--rice", "1", "--reason", "x", expect=2)
    assert "give one of --rice, --sample or --gmb" in r.output
    assert dump_store(db) == snapshot
