"""The label vocabulary every reader shares (labtool/importers/vocabulary.py): each accepted
spelling has a file in tests/import_layouts/ (vocab_*.csv, written by
make_vocabulary_layouts.py) that imports with its value read; a missing field names the
labels seen and the nearest accepted one. The tests run on an SQLite file; those marked
ON_BOTH_ENGINES also on a PostgreSQL database (tests/engines.py)."""

from __future__ import annotations

import importlib.util
import json
import math
import re

import numpy as np
import pytest

from conftest import ROOT
from engines import ON_BOTH_ENGINES, no_store, pg_db, pg_server  # noqa: F401
from engines import db_path_sqlite_first as db_path  # noqa: F401
from labtool.importers.vocabulary import BY_KEY, FIELDS, field_of, nearest
from labtool.store.queries import load_curve
from test_import_layouts import GMM, H1, assert_hand_formula

LAYOUTS = ROOT / "tests" / "import_layouts"
MIX = LAYOUTS / "mix_lay.csv"
_spec = importlib.util.spec_from_file_location("make_vocabulary_layouts", LAYOUTS / "make_vocabulary_layouts.py")
make = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make)

GMB_FROM_MASSES = 4858.3 / (4866.0 - 2816.1)  # A/(B − C), AASHTO T 166: 2.37002
LOG_FIELDS = ("specimen_id", "mix_id", "mass", "mass_ssd", "mass_in_water", "gmb", "gmm", "gyration", "height")


def test_files_in_the_folder_are_the_scripts():
    written = make.files()
    on_disk = {p.name: p.read_text() for p in LAYOUTS.glob("vocab_*.csv")}
    assert on_disk == written
    # one file per spelling of every field the readers share
    for key in LOG_FIELDS:
        assert sum(1 for n in written if re.fullmatch(rf"vocab_{key}_\d+\.csv", n)) == len(BY_KEY[key].spellings)


def test_each_spelling_means_its_own_field_only():
    keys = tuple(f.key for f in FIELDS)
    for f in FIELDS:
        for s in f.spellings:
            assert field_of(s, keys) == f.key, s
            assert field_of(f"{s} (g)", keys) in (f.key, None) or f.key in ("height", "gyration")


def _log_files(key):
    return sorted(p.name for p in LAYOUTS.glob(f"vocab_{key}_*.csv") if re.fullmatch(rf"vocab_{key}_\d+\.csv", p.name))


@pytest.mark.parametrize("name", [n for key in LOG_FIELDS for n in _log_files(key)])
def test_log_spelling_imports(run, store, name):
    run("import", MIX, LAYOUTS / name)
    specimen = re.search(r"^[^,]+,(VOC-\w+)$", (LAYOUTS / name).read_text(), re.M).group(1)
    from_masses = name.startswith(("vocab_mass_ssd", "vocab_mass_in_water"))
    assert_hand_formula(store, specimen, H1, GMB_FROM_MASSES if from_masses else 2.370)
    if from_masses:
        row = store.execute("SELECT method, mass_dry_g, mass_ssd_g, mass_in_water_g FROM gmb_results "
                            "WHERE specimen_id = ?", (specimen,)).fetchone()
        assert tuple(row) == ("ssd", 4858.3, 4866.0, 2816.1)


@pytest.mark.parametrize("name", [n for key in ("mass", "mass_ssd", "mass_in_water") for n in _log_files(f"gravities_{key}")])
def test_bench_sheet_spelling_imports(run, store, tmp_path, name):
    specimen = (LAYOUTS / name).read_text().splitlines()[1].split(",")[0]
    log = tmp_path / "log.csv"
    log.write_text(make.log(specimen, gmb_rows=()))
    run("import", MIX, log, LAYOUTS / name)
    assert load_curve(store, specimen).gmb == pytest.approx(GMB_FROM_MASSES, abs=1e-9)


@pytest.mark.parametrize("name", _log_files("mix_id_design") + _log_files("gmm_design"))
def test_mix_design_spelling_imports(run, store, name):
    run("import", LAYOUTS / name)
    mix = re.search(r"^[^,]+,(VOC\w*)$", (LAYOUTS / name).read_text(), re.M).group(1)
    gmm = store.execute("SELECT gmm FROM gmm_results WHERE mix_id = ?", (mix,)).fetchone()
    assert gmm[0] == pytest.approx(GMM)


@ON_BOTH_ENGINES
def test_twelve_logs_with_sample_weight_import_unedited(run, store, tmp_path):
    paths = []
    for k in range(1, 13):
        path = tmp_path / f"log{k:02d}.csv"
        path.write_text(make.log(f"LAY-{k}", mass_label="Sample Weight (g)"))
        paths.append(path)
    run("import", MIX, *paths)
    assert store.execute("SELECT COUNT(*) FROM specimens WHERE mass_g = 4858.3").fetchone()[0] == 12


@ON_BOTH_ENGINES
def test_missing_mass_names_the_labels_seen_and_the_nearest(run, db_path, tmp_path):  # noqa: F811
    path = tmp_path / "typo.csv"
    path.write_text(make.log("LAY-T", mass_label="Sampel Wieght (g)"))
    err = run("import", MIX, path, expect=1).stderr
    assert err.count("\n") == 1
    assert (f"{path}:7: missing Mass (g); expected a 'Mass (g)' row above the gyration table (labels seen in this "
            "block: 'Specimen ID', 'Mix ID', 'Sampel Wieght (g)', 'Diameter (mm)', 'Gmb'; 'Sampel Wieght (g)' is nearest "
            "to the accepted 'Sample Weight')") in err
    assert no_store(db_path)


def test_nearest_ignores_units_and_says_nothing_when_far():
    assert nearest("mass", ["Specimn mass (g)"]) == ("Specimn mass (g)", "Specimen mass")
    assert nearest("mass", ["Operator"]) is None


@ON_BOTH_ENGINES
def test_mix_no_and_max_specific_gravity_mean_the_same_in_a_log_and_a_mix_design(run, store, tmp_path):
    design = tmp_path / "design.csv"
    design.write_text(MIX.read_text().replace("Mix ID,LAY", "Mix No,LAY").replace("Gmm,2.486", "Max specific gravity,2.486"))
    log = tmp_path / "log.csv"
    log.write_text(make.log("LAY-MS", mix_label="Mix No", extra_rows=(("Max specific gravity", "2.486"),)))
    run("import", design, log)
    sources = sorted(r[0] for r in store.execute("SELECT sample FROM gmm_results WHERE mix_id = 'LAY'"))
    assert sources == ["log LAY-MS", "mix design"]
    assert_hand_formula(store, "LAY-MS", H1, 2.370)


# ---------------------------------------------------------------- checks at the door, quiet output

def warning_lines(result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("warning:")]


def _mix_without_gmm(run, tmp_path, specimen: str, gmb_rows=(("Gmb", "2.370"),)):
    """Mix LAY without its Gmm row and one log of it; returns (design, log, import result)."""
    design = tmp_path / "design.csv"
    design.write_text(MIX.read_text().replace("Gmm,2.486\n", ""))
    log = tmp_path / "log.csv"
    log.write_text(make.log(specimen, gmb_rows=gmb_rows))
    return design, log, run("import", design, log)


def test_log_without_gmm_is_reported_once_and_vma_is_computed(run, tmp_path):
    _, log, result = _mix_without_gmm(run, tmp_path, "LAY-NG")
    warnings = warning_lines(result)
    assert warnings == [f"warning: {log}: mix LAY has no Gmm (no Rice result in the store or this import): %Gmm, air "
                        "voids and VFA of its specimen LAY-NG will not be computed (Gmb at Ndes and VMA still are, from a measured Gmb); "
                        "import a Rice result for the mix"]
    out = json.loads(run("volumetrics", "LAY", "--ndes", "8", "--json").stdout)
    gmb_8 = 2.370 * H1[-1] / H1[8]  # Gmb measured·h_final/h_Ndes
    assert out["gmb_ndes"] == pytest.approx(gmb_8, abs=1e-9)
    assert out["vma"] == pytest.approx(100 - gmb_8 * (100 - 5.2) / 2.650, abs=1e-9)  # VMA = 100 − Gmb·Ps/Gsb
    assert out["va"] is None and "no Gmm" in out["not_available"]["va"]


def test_a_mix_whose_only_specimen_is_left_out_says_so(run, tmp_path):
    _mix_without_gmm(run, tmp_path, "LAY-NB", gmb_rows=())
    out = json.loads(run("volumetrics", "LAY", "--json").stdout)
    assert out["not_available"]["pct_gmm_ndes"] == ("not available: its 1 specimen is left out (no measured Gmb: %Gmm not corrected (C = 1); "
                                                    "--include-flagged averages flagged ones)")


def test_correction_factor_outside_the_band_is_one_warning_naming_the_specimen(run, tmp_path):
    log = tmp_path / "log.csv"
    log.write_text(make.log("LAY-C92", gmb_rows=(("Gmb", "2.201"),)))
    warnings = warning_lines(run("import", MIX, log))
    est = 4858.3 / (math.pi * 150.0 ** 2 / 4 * H1[-1] / 1000)  # Gmb_est at the final gyration, g/cm³ over water
    c = 2.201 / est
    assert round(c, 3) == 0.920
    assert warnings == [f"warning: {log}:1:B: specimen LAY-C92: correction factor C = Gmb measured/Gmb estimated = "
                        f"2.201/{est:.3f} = 0.920 is outside 0.95–1.05; expected C near 1: check the mass, diameter, final "
                        "height and Gmb of this specimen"]
    quiet = warning_lines(run("import", LAYOUTS / "vocab_mass_1.csv"))  # C = 0.991
    assert not any("correction factor" in w for w in quiet)


def test_inch_heights_in_a_mm_column_give_one_message(run, db_path, tmp_path):  # noqa: F811
    log = tmp_path / "inches.csv"
    heights = [5.12 - 0.0095 * n for n in range(51)]  # in, N = 0..50, under a 'Height (mm)' header
    log.write_text(make.log("LAY-IN").split("Gyration,")[0] + "Gyration,Height (mm)\n"
                   + "".join(f"{n},{h:.3f}\n" for n, h in enumerate(heights)))
    err = run("import", MIX, log, expect=1).stderr.strip().splitlines()
    assert err == [f"{log}:8:B: height 5.12 mm is outside 30–200 mm (if the log is in inches, name the column "
                   "'Height (in)'); expected a specimen height [51 times: also rows 9, 10, 11 and 47 more]"]
    assert not db_path.exists()


def _dated_logs(tmp_path, date: str, count: int = 3, prefix: str = "D") -> list:
    paths = []
    for k in range(count):
        path = tmp_path / f"dated{prefix}{k}.csv"
        path.write_text(make.log(f"LAY-{prefix}{k}", extra_rows=(("Date", date),)))
        paths.append(path)
    return paths


@ON_BOTH_ENGINES
def test_date_format_silences_the_warning_it_resolves(run, store, tmp_path):
    result = run("import", MIX, *_dated_logs(tmp_path, "05/06/2024"), "--date-format", "DMY")
    assert warning_lines(result) == []
    assert {r[0] for r in store.execute("SELECT compacted_on FROM specimens")} == {"2024-06-05"}


def test_a_warning_repeated_across_files_is_printed_once_with_a_count(run, tmp_path):
    paths = _dated_logs(tmp_path, "13/06/2024", count=5)
    warnings = warning_lines(run("import", MIX, *paths))
    assert warnings == [f"warning: {paths[0]}:6:B: date '13/06/2024' stored as 2024-06-13 (ISO 8601) "
                        f"[5 files: also {paths[1]}, {paths[2]}, {paths[3]} and 1 more]"]
    listed = json.loads(run("import", *_dated_logs(tmp_path, "14/06/2024", prefix="E"), "--json", "--dry-run").stdout)
    assert sum(len(f["warnings"]) for f in listed["files"]) == 3  # --json keeps every warning


def test_docs_list_every_spelling():
    docs = (ROOT / "docs" / "import-formats.md").read_text()
    missing = [s for key in LOG_FIELDS for s in BY_KEY[key].spellings if f"`{s}`" not in docs]
    assert missing == []


# ---------------------------------------------------------------- one Gmm rule, empty sheets

def test_trials_without_rice_use_the_design_rule_in_every_command(run, store):
    run("import", ROOT / "sample_data" / "design-3N50" / "trials.xlsx")
    rice = store.execute("SELECT avg(gmm) FROM gmm_results WHERE mix_id = '3N50-Pb5.5'").fetchone()[0]
    gb, = {r[0] for r in store.execute("SELECT gb FROM mixes")}
    gse = (100 - 5.5) / (100 / rice - 5.5 / gb)  # effective gravity of the trial with a Rice test (AASHTO R 35)
    gmm_5 = 100 / ((100 - 5.0) / gse + 5.0 / gb)  # carried to Pb 5.0 %
    listed = {r["id"]: r for r in json.loads(run("specimens", "--mix", "3N50-Pb5.0", "--json").stdout)}
    assert listed["3N50-Pb5.0-1"]["gmm"] == pytest.approx(gmm_5, abs=1e-12)
    design = json.loads(run("design", "3N50D", "--json").stdout)
    trial = next(t for t in design["trials"] if t["mix"] == "3N50-Pb5.0")
    assert trial["gmm"] == pytest.approx(gmm_5, abs=1e-12)
    vol = json.loads(run("volumetrics", "3N50-Pb5.0", "--json").stdout)
    assert vol["va"] == pytest.approx(trial["va"], abs=1e-9) and vol["dp"] == pytest.approx(trial["dp"], abs=1e-9)
    assert load_curve(store, "3N50-Pb5.0-1").gmm == pytest.approx(gmm_5, abs=1e-12)  # what calibrate and sheets read
    run("check")  # the SQL views keep the mix's own Rice results: check still agrees with them


def test_a_sheet_with_nothing_to_show_is_not_written_unless_forced(run, tmp_path):
    _mix_without_gmm(run, tmp_path, "LAY-E", gmb_rows=())
    sheet = tmp_path / "LAY.html"
    err = run("report", "LAY", "-o", sheet, "--format", "html", expect=1).stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("labtool: report: mix LAY: nothing to show: its specimens give no %Gmm, "
                                               "Gmb or volumetric value (LAY-E left out: no measured Gmb")
    assert err[0].endswith("the sheet is not written (--force writes it anyway)")
    assert not sheet.exists()
    run("report", "LAY", "-o", sheet, "--format", "html", "--force")
    assert sheet.exists()


def test_export_design_writes_the_design_workbook(run, tmp_path):
    from openpyxl import load_workbook

    run("import", ROOT / "sample_data" / "design-3N50" / "trials.xlsx")
    design = json.loads(run("design", "3N50D", "--json").stdout)
    out = tmp_path / "3N50D.xlsx"
    assert "workbook of design 3N50D" in run("export", "--design", "3n50d", "-o", out).stdout
    wb = load_workbook(out)
    assert wb.sheetnames == ["Optimum", "Trials", "Properties vs Pb", "Specimens"]
    optimum = {r[0]: r[1] for r in wb["Optimum"].iter_rows(min_row=2, values_only=True)}
    assert optimum["optimum Pb (%)"] == pytest.approx(design["optimum_pb"], abs=1e-12)
    trials = list(wb["Trials"].iter_rows(min_row=2, values_only=True))
    assert [(t[0], t[1]) for t in trials] == [(t["mix"], t["pb_pct"]) for t in design["trials"]]
    assert [t[5] for t in trials] == pytest.approx([t["va"] for t in design["trials"]], abs=1e-12)
    fitted = {round(r[0], 2): r for r in wb["Properties vs Pb"].iter_rows(min_row=2, values_only=True)
              if isinstance(r[0], float | int)}
    va_fit, vma_fit = design["fits"]["va"], design["fits"]["vma"]

    def at_5_5(fit):  # a polynomial fit by its coefficients; a piecewise-linear one passes through the trial at 5.5 %
        return float(np.polyval(fit["coefficients"], 5.5)) if fit["coefficients"] else fit["values"][fit["pb_pct"].index(5.5)]

    va, vma = at_5_5(va_fit), at_5_5(vma_fit)
    assert fitted[5.5][1] == pytest.approx(va, abs=1e-12) and fitted[5.5][2] == pytest.approx(vma, abs=1e-12)
    assert fitted[5.5][3] == pytest.approx(100 * (vma - va) / vma, abs=1e-12)  # VFA from the fits
    assert len(list(wb["Specimens"].iter_rows(min_row=2))) == 12
    assert "did you mean '3N50D'?" in run("export", "--design", "3N50", "-o", out, expect=1).stderr


def test_unrecognised_bench_sheet_names_the_nearest_mass_column(run, db_path, tmp_path):  # noqa: F811
    path = tmp_path / "bench.csv"
    path.write_text("Specimen,Wgt in air (g),Wt SSD (g),Wgt in wtr (g)\nLAY-G1,4857.2,4865.4,2815.6\n")
    err = run("import", MIX, path, expect=1).stderr.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"{path}:1: content not recognised: the table header has columns 'Specimen', "
                             "'Wgt in air (g)', 'Wt SSD (g)', 'Wgt in wtr (g)' ('Wgt in wtr (g)' is nearest to the "
                             "accepted 'Wt in water'); expected")
    assert "'Wt in water (g)'" in err[0] and not db_path.exists()
