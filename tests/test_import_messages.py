"""Import messages that name the real cause and place, no trace left by a failed import, and
the scripting side: --json on failure, --csv listings, natural order, d2s warnings once. The
tests that reach the store run on an SQLite file and on a PostgreSQL database (tests/engines.py);
those refused before any store is read run on SQLite only."""

from __future__ import annotations

import csv
import io
import json

from openpyxl import Workbook

from conftest import ROOT
from engines import SQLITE_ONLY, db_path, dump_store, no_store, pg_db, pg_server  # noqa: F401
from labtool.store.engine import is_server_url

TEMPLATES = ROOT / "templates" / "import"
LAYOUTS = ROOT / "tests" / "import_layouts"
MIX = LAYOUTS / "mix_lay.csv"


def log_text(specimen: str, heights=(130.0, 125.2, 122.4, 120.5), mass="4858.3", gmb="2.370", mix="LAY") -> str:
    rows = [f"Specimen ID,{specimen}", f"Mix ID,{mix}", f"Mass (g),{mass}", "Diameter (mm),150", f"Gmb,{gmb}", "",
            "Gyration,Height (mm)"] + [f"{n},{h}" for n, h in enumerate(heights)]
    return "\n".join(rows) + "\n"


def test_changed_record_names_each_changed_field(run, tmp_path):
    path = tmp_path / "log.csv"
    path.write_text(log_text("LAY-1"))
    run("import", MIX, path)
    path.write_text(log_text("LAY-1", heights=(130.0, 125.2, 122.3, 120.5), mass="4860.1"))
    err = run("import", path, expect=1).stderr
    assert ("log.csv:1:B: specimen 'LAY-1' is already in the store with different values (gyration 2 height_mm 122.4 -> 122.3; "
            "mass_g 4858.3 -> 4860.1); expected new ids, or --replace") in err


def test_changed_gravity_names_the_mass(run, tmp_path):
    grav = tmp_path / "grav.csv"
    grav.write_text("Test,Mix,Specimen,A dry mass (g),B SSD mass (g),C mass in water (g)\nGmb,LAY,LAY-1,4857.2,4865.4,2815.6\n")
    log = tmp_path / "log.csv"
    log.write_text(log_text("LAY-1").replace("Gmb,2.370\n", ""))
    run("import", MIX, log, grav)
    grav.write_text(grav.read_text().replace("4865.4", "4866.0"))
    err = run("import", grav, expect=1).stderr
    # Gmb = A/(B − C): 4857.2/(4865.4 − 2815.6) = 2.3696 -> 4857.2/(4866.0 − 2815.6) = 2.3689
    assert ("grav.csv:2: gmb 'LAY-1' is already in the store with different values (gmb 2.3696 -> 2.3689; "
            "mass_ssd_g 4865.4 -> 4866; absorption_pct 0.400039 -> 0.429185)") in err


def test_missing_mix_points_at_the_mix_id_cell(run, db_path, tmp_path):  # noqa: F811
    path = tmp_path / "nomix.csv"
    path.write_text(log_text("X-1", mix="NOPE"))
    err = run("import", path, expect=1).stderr
    assert f"{path}:2:B: specimen X-1: mix 'NOPE' is not in the store or in this import" in err


@SQLITE_ONLY  # refused while the file is read, before any store is opened
def test_formula_cell_without_saved_value_reported_once(run, tmp_path):
    wb = Workbook()
    ws = wb.active
    for row in [["Specimen ID", "F-1"], ["Mix ID", "LAY"], ["Mass (g)", 4858.3], ["Diameter (mm)", 150], [],
                ["Gyration", "Height (mm)"], [0, 130.0], [1, "=B7-4.8"], [2, "=B8-2.8"]]:
        ws.append(row)
    wb.save(tmp_path / "f.xlsx")
    err = run("import", MIX, tmp_path / "f.xlsx", expect=1).stderr.strip().splitlines()
    assert [ln.split(": ", 1)[0][-len("f.xlsx:Sheet:8:B"):] for ln in err if ":8:B" in ln] == ["f.xlsx:Sheet:8:B"]
    assert len(err) == 1 and err[0].endswith("[2 times: also row 9]")  # the same problem in B9, folded
    assert all("formula has no saved value" in ln for ln in err)
    err = run("import", MIX, tmp_path / "f.xlsx", "--all-problems", expect=1).stderr.strip().splitlines()
    assert sum(":9:B" in ln for ln in err) == 1 and len(err) == 2


@SQLITE_ONLY  # refused while the file is read, before any store is opened
def test_all_problems_lifts_the_cap(run, tmp_path):
    path = tmp_path / "many.csv"
    path.write_text(log_text("M-1", heights=[f"x{i}" for i in range(70)]))
    err = run("import", MIX, path, expect=1).stderr.strip().splitlines()  # one kind of problem: one line
    assert err == [f"{path}:8:B: height: 'x0' is not a number; expected a height in mm [70 times: also rows 9, 10, 11 and 66 more]"]
    err = run("import", MIX, path, "--all-problems", expect=1).stderr.strip().splitlines()
    assert len(err) == 70 and all("is not a number" in ln for ln in err)
    assert err[-1].endswith(f"many.csv:{8 + 69}:B: height: 'x69' is not a number; expected a height in mm")


def test_failed_import_and_dry_run_create_no_store(run, db_path, tmp_path):  # noqa: F811
    """On a server: no labtool schema in the empty database."""
    bad = tmp_path / "bad.csv"
    bad.write_text(log_text("B-1", mix="NOPE"))  # readable, refused only against the (empty) store
    run("import", bad, expect=1)
    assert no_store(db_path)
    run("import", bad, "--json", expect=1)
    assert no_store(db_path)
    out = run("import", MIX, "--dry-run", "--json").stdout
    assert json.loads(out)["files"][0]["status"] == "would import"
    assert no_store(db_path) and (is_server_url(db_path) or not list(tmp_path.glob("store.db*")))
    run("import", MIX)
    assert not no_store(db_path)


def test_failed_import_json_lists_the_problems(run, tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text(log_text("J-1").replace("2,122.4", "2,abc"))
    result = run("import", MIX, path, "--json", expect=1)
    out = json.loads(result.stdout)
    assert out["ok"] is False
    assert out["problems"] == [{"file": str(path), "sheet": None, "row": 10, "column": "B",
                                "message": "height: 'abc' is not a number; expected a height in mm",
                                "text": f"{path}:10:B: height: 'abc' is not a number; expected a height in mm"}]
    assert f"{path}:10:B: height" in result.stderr
    ok = json.loads(run("import", MIX, "--json").stdout)
    assert ok["ok"] is True


def test_natural_order_and_csv_listings(run, tmp_path):
    for i in (1, 2, 3, 10, 20, 21):
        (tmp_path / f"LAB12-{i}.csv").write_text(log_text(f"LAB12-{i}"))
    run("import", MIX, tmp_path)
    ids = [r["id"] for r in json.loads(run("specimens", "--json").stdout)]
    assert ids == ["LAB12-1", "LAB12-2", "LAB12-3", "LAB12-10", "LAB12-20", "LAB12-21"]
    rows = list(csv.DictReader(io.StringIO(run("specimens", "--csv").stdout)))
    assert [r["id"] for r in rows] == ids
    # %Gmm at the final gyration = 100·Gmb/Gmm (h_N = h_final); Gmm 2.486 is the mix design's
    assert abs(float(rows[0]["pct_gmm_final"]) - 100 * 2.370 / 2.486) < 0.01
    assert rows[0]["mix"] == "LAY" and float(rows[0]["mass_g"]) == 4858.3
    mixes = list(csv.DictReader(io.StringIO(run("mixes", "--csv").stdout)))
    assert [(m["id"], m["specimens"], m["gmm"]) for m in mixes] == [("LAY", "6", "2.486")]


def test_d2s_warning_given_once_by_the_import_that_causes_it(run, tmp_path):
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    a.write_text(log_text("D-1", gmb="2.370"))
    b.write_text(log_text("D-2", gmb="2.400"))  # 0.030 from D-1 at the same N: beyond d2s 0.02
    c.write_text(log_text("D-3", gmb="2.380", heights=(131.0, 126.0, 123.0, 121.0, 120.0)))  # another N_final
    run("import", MIX, a)
    second = run("import", b)
    assert second.stderr.count("exceeds d2s") == 1
    assert "mix LAY: Gmb of specimens compacted to N = 3 range 2.370–2.400 (0.030) exceeds d2s 0.02" in second.stderr
    third = run("import", c, "--json")
    assert "exceeds d2s" not in third.stderr and json.loads(third.stdout)["warnings"] == []


def test_replicate_warning_in_a_dry_run_is_the_one_it_would_cause(run, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text(log_text("D-1", gmb="2.370"))
    b.write_text(log_text("D-2", gmb="2.400"))
    run("import", MIX, a)
    before = dump_store(run.db)
    out = json.loads(run("import", b, "--dry-run", "--json").stdout)
    assert len(out["warnings"]) == 1 and "exceeds d2s" in out["warnings"][0]
    assert dump_store(run.db) == before


def test_changed_mix_names_the_property_and_the_sieve(run, tmp_path):
    mix = tmp_path / "mix.csv"
    mix.write_text(MIX.read_text())
    run("import", mix)
    mix.write_text(MIX.read_text().replace("Pb (%),5.2", "Pb (%),5.4").replace("#4,60", "#4,61"))
    err = run("import", mix, expect=1).stderr
    assert f"{mix}:1:B: mix 'LAY' is already in the store with different values (sieve 4.75 mm pct_passing 60 -> 61; pb_pct 5.2 -> 5.4)" in err


def test_natural_order_sorts_empty_and_digit_leading_ids():
    """An empty id beside ids that start with digits used to raise TypeError (str vs int)."""
    from labtool.records import natural_sorted

    assert natural_sorted(["LAB12-10", "", "12", "LAB12-2", "2", "lab12-3"]) == \
        ["", "2", "12", "LAB12-2", "lab12-3", "LAB12-10"]
