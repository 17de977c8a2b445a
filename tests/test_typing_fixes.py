"""Bugs the type checker found: each is refused cleanly now, where it used to crash."""

from __future__ import annotations

from conftest import ROOT
from engines import db_path, dump_store, pg_db, pg_server  # noqa: F401


def test_mix_design_cell_without_digits_is_one_clear_error(run, db_path, tmp_path):  # noqa: F811
    # parse_number reads '%' as an empty cell (None); the mix property checks compared it with
    # the Pb range and stopped with a TypeError instead of naming the cell.
    run("import", ROOT / "templates" / "import" / "run_template.xlsx")
    before = dump_store(db_path)
    path = tmp_path / "mix.csv"
    path.write_text("Mix ID,M-2\nPb (%),%\n\nSieve (mm),% passing\n12.5,100\n9.5,90\n4.75,60\n2.36,40\n0.075,5\n")
    err = run("import", path, expect=1).stderr
    assert f"{path}:2:B: Pb (%): '%' is not a number; expected a number" in err.splitlines()
    assert "internal error" not in err and "Traceback" not in err
    assert dump_store(db_path) == before


def test_log_metadata_cell_without_digits_is_one_clear_error(run, db_path, tmp_path):  # noqa: F811
    # The same '%' as a compaction log's mass stopped with a TypeError while scaling it to grams.
    run("import", ROOT / "templates" / "import" / "run_template.xlsx")
    before = dump_store(db_path)
    path = tmp_path / "log.csv"
    path.write_text("Specimen ID,BAD-1\nMix ID,EXAMPLE-MIX\nMass (g),%\nDiameter (mm),150\n\n"
                    "Gyration,Height (mm)\n0,130.0\n1,125.0\n2,122.0\n3,120.5\n")
    err = run("import", path, expect=1).stderr
    assert f"{path}:3:B: Mass (g): '%' is not a number; expected a number" in err.splitlines()
    assert "internal error" not in err and "Traceback" not in err
    assert dump_store(db_path) == before
