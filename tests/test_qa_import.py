"""QA regressions: import edge cases a lab produces. The tests that reach the store run on an
SQLite file and on a PostgreSQL database (tests/engines.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import ROOT
from engines import SQLITE_ONLY, db_path, dump_store, no_store, pg_db, pg_server  # noqa: F401
from labtool.store.engine import is_server_url, mask_url
from labtool.store.db import connect

TEMPLATES = ROOT / "templates" / "import"


def _changed_log(tmp_path: Path) -> Path:
    """The CSV log template with one height changed: same specimen id, other values."""
    text = (TEMPLATES / "sgc_log_template.csv").read_text()
    assert "\n5,113.6" in text
    out = tmp_path / "changed.csv"
    out.write_text(text.replace("\n5,113.6", "\n5,113.5"))
    return out


def test_two_files_of_one_command_disagree_refused_even_with_replace(run, db_path, tmp_path):  # noqa: F811
    changed = _changed_log(tmp_path)
    connect(db_path).close()  # an empty store
    before = dump_store(db_path)
    for args in ((), ("--replace",)):
        r = run("import", *args, TEMPLATES / "run_template.xlsx", changed, expect=1)
        lines = r.stderr.strip().splitlines()
        assert f"{changed}:1:B: specimen 'EXAMPLE-1' is also in {TEMPLATES / 'run_template.xlsx'}:EXAMPLE-1:1 of this import" in lines[0]
        assert "already in the store" not in r.stderr
        assert dump_store(db_path) == before


def test_conflict_with_the_store_names_the_row(run, tmp_path):
    changed = _changed_log(tmp_path)
    run("import", TEMPLATES / "run_template.xlsx")
    r = run("import", changed, expect=1)
    assert r.stderr.splitlines()[0].startswith(
        f"{changed}:1:B: specimen 'EXAMPLE-1' is already in the store with different values")
    r = run("import", "--replace", changed)
    assert "replaced 1 specimen" in r.stdout


def _commands(group, prefix=()):
    import click

    ctx = click.Context(group)
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        yield (*prefix, name), cmd
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, (*prefix, name))


@SQLITE_ONLY  # the commands' help: no store is read
def test_every_command_help_has_an_example(run):
    from labtool.cli import cli

    missing = [" ".join(path) for path, _ in _commands(cli) if "Example" not in run(*path, "--help").stdout]
    assert missing == []


@pytest.mark.parametrize("args", [("mixes",), ("specimens", "--json"), ("calibrate",), ("check",),
                                  ("report", "--all"), ("history",)])
def test_a_mistyped_store_path_is_an_error_not_a_new_empty_store(run, db_path, args):  # noqa: F811
    """On a server: a database without labtool's schema is left without it."""
    r = run(*args, expect=1)
    if is_server_url(db_path):
        assert r.stderr.strip() == (f"{mask_url(db_path)}: no labtool store in this database; expected one made by "
                                    "'labtool server init URL'")
    else:
        assert r.stderr.strip() == (f"{db_path}: no labtool store here; expected an existing store "
                                    "(check --db or LABTOOL_DB, or create one with 'labtool import' "
                                    "or labtool.open(path, create=True))")
    assert no_store(db_path)


def test_report_all_on_a_store_without_mixes_says_so(run, store, tmp_path):
    run("import", ROOT / "templates" / "import" / "run_template.xlsx", "--dry-run")  # writes nothing
    r = run("report", "--all", "-o", tmp_path / "sheets", expect=1)
    assert "the store holds no mixes" in r.stderr


def test_rice_result_without_sample_id_never_replaces_a_stored_one(run, db_path, tmp_path):  # noqa: F811
    from conftest import PAPER_RUN

    run("import", PAPER_RUN)  # 3N50 has Rice samples '1' and '2'
    rice = tmp_path / "rice.csv"
    rice.write_text("Test,Mix,Value\nGmm,3N50,2.485\n")
    before = dump_store(db_path)
    for args in ((), ("--replace",)):
        r = run("import", *args, rice, expect=1)
        assert r.stderr.strip() == (
            f"{rice}:2: Gmm row has no Sample id, so it was numbered '1', and mix '3N50' already has a Gmm "
            "sample '1' with another value; expected a Sample id: a new one to add this result, or the stored "
            "one with --replace to correct it")
        assert dump_store(db_path) == before
    rice.write_text("Test,Mix,Sample,Value\nGmm,3N50,3,2.485\n")
    assert "1 gmm" in run("import", rice).stdout


def _log_csv(specimen: str, mix: str) -> str:
    import math

    rows = [f"{n},{137.2 - 12 * math.log10(1 + n):.1f}" for n in range(0, 101)]
    return "\n".join([f"Specimen ID,{specimen}", f"Mix ID,{mix}", "Mass (g),4858.3", "Diameter (mm),150", "",
                      "Gyration,Height (mm)", *rows]) + "\n"


def test_gmb_from_gravities_not_below_mix_gmm_is_refused(run, db_path, tmp_path):  # noqa: F811
    from conftest import PAPER_RUN

    run("import", PAPER_RUN)
    log, grav = tmp_path / "hi.csv", tmp_path / "hi-gmb.csv"
    log.write_text(_log_csv("HI-1", "3N50"))
    grav.write_text("Test,Mix,Specimen,Value\nGmb,3N50,HI-1,2.60\n")
    before = dump_store(db_path)
    r = run("import", log, grav, expect=1)
    assert r.stderr.strip() == (f"{grav}:2: Gmb 2.600 of specimen 'HI-1' is not below Gmm 2.486 of mix '3N50' "
                                "(the mean of its Rice results); expected Gmb < Gmm (air voids > 0)")
    assert dump_store(db_path) == before
    # a Rice result that pulls the mix's Gmm below its specimens' Gmb is refused too
    low = tmp_path / "low.csv"
    low.write_text("Test,Mix,Sample,Value\nGmm,3N50,3,1.9\n")
    r = run("import", low, expect=1)
    assert f"{low}:2: Gmb 2.370 of specimen '3N50-1' is not below Gmm 2.291 of mix '3N50'" in r.stderr
    assert dump_store(db_path) == before


@SQLITE_ONLY  # refused as usage (exit 2) before the store is read
def test_report_and_export_ndes_must_be_positive(run, tmp_path):
    from conftest import PAPER_RUN

    run("import", PAPER_RUN)
    for args in (("report", "3N50", "-o", tmp_path / "x.pdf"), ("export", "3N50", "-o", tmp_path / "x.xlsx")):
        for bad in ("0", "-5"):
            r = run(*args, "--ndes", bad, expect=2)
            assert "Invalid value for '--ndes'" in r.stderr
            assert "internal error" not in r.stderr
    assert not (tmp_path / "x.pdf").exists() and not (tmp_path / "x.xlsx").exists()


def test_d2s_options(run):
    from conftest import PAPER_RUN

    r = run("import", "--gmm-d2s", "-1", PAPER_RUN, expect=2)
    assert "Invalid value for '--gmm-d2s'" in r.stderr
    # 0 is a limit (every spread is reported), not "use the default"
    r = run("import", "--gmm-d2s", "0", PAPER_RUN)
    assert "warning: mix 3N50: Gmm results range" in r.stderr


def test_gravity_value_beside_disagreeing_masses_is_warned(run, tmp_path):
    from conftest import PAPER_RUN

    run("import", PAPER_RUN)
    f = tmp_path / "rice.csv"
    f.write_text("Test,Mix,Sample,Value,A dry mass (g),C mass in water (g)\n"
                 "Gmm,3N50,7,2.300,2074.8,1241.4\nGmm,3N50,8,2.490,2074.8,1241.4\n")
    r = run("import", f)
    assert r.stderr.strip() == (f"warning: {f}:2:D: Value 2.3 differs from A/(A − C) = 2.4896 from the masses; "
                                "the masses are used (leave Value empty, or set Method to 'value' to use it)")


def test_mix_design_without_sieve_row_says_so(run, db_path, tmp_path):  # noqa: F811
    f = tmp_path / "mix.csv"
    f.write_text("Mix ID,M1\nNMAS (mm),9.5\nPb (%),5.3\nGb,1.03\nGsb,2.65\n")
    connect(db_path).close()  # an empty store
    before = dump_store(db_path)
    r = run("import", f, expect=1)
    assert r.stderr.strip() == (f"{f}:1:A: mix design has no 'Sieve (mm)' row; expected the gradation below the "
                                "properties: a 'Sieve (mm)' row, then one row per sieve with % passing")
    assert dump_store(db_path) == before
