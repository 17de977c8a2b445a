"""Hostile and unlucky input on the import and output surfaces: a log that ends before its
gyration target, a watched file whose writer pauses, CSV cells a spreadsheet would run,
escape sequences in file names, a watched folder that vanishes or links outside itself,
watch intervals that are no numbers, dates of year 1 and 9999. The tests that reach the store
run on an SQLite file and on a PostgreSQL database (tests/engines.py)."""

from __future__ import annotations

import csv
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import FHWA, ROOT
from engines import SQLITE_ONLY, db_path, no_store, pg_db, pg_server, row  # noqa: F401
from labtool.store.db import connect

MIX = ROOT / "tests" / "import_layouts" / "mix_lay.csv"
GMB, GMM = 2.370, 2.486  # the logs' Gmb; mix LAY's Gmm (mix_lay.csv)
HEIGHTS = (130.0, 125.2, 122.4, 120.5, 119.0, 117.9, 117.0, 116.3, 115.8)  # gyrations 0..8


def log_text(specimen: str, n_last: int = 8, target: int | None = 8, date: str = "2024-06-05") -> str:
    head = [f"Specimen ID,{specimen}", "Mix ID,LAY", "Mass (g),4858.3", "Diameter (mm),150", f"Gmb,{GMB}",
            f"Date,{date}"] + ([f"Gyration target,{target}"] if target is not None else [])
    return "\n".join(head + ["", "Gyration,Height (mm)"] + [f"{n},{HEIGHTS[n]}" for n in range(n_last + 1)]) + "\n"


# ---------------------------------------------------------------- logs that end before their target

@pytest.fixture
def short_store(run, db_path, tmp_path):  # noqa: F811
    """Mix LAY with S-FULL (gyrations 0..8 of a target of 8) and S-SHORT (0..5 of 8)."""
    full, short = tmp_path / "full.csv", tmp_path / "short.csv"
    full.write_text(log_text("S-FULL"))
    short.write_text(log_text("S-SHORT", n_last=5))
    result = run("import", MIX, full, short)
    return run, result


def test_a_log_that_ends_before_its_target_is_stored_flagged_and_said_at_import(short_store):
    run, result = short_store
    warning = [line for line in result.stderr.splitlines() if "S-SHORT" in line]
    assert len(warning) == 1
    assert "short.csv:1:B: specimen S-SHORT: incomplete: the log ends at gyration 5 before its target of 8" in warning[0]
    assert "left out of the means" in warning[0]
    assert not any("S-FULL" in line for line in result.stderr.splitlines())
    table = {line.split()[0]: line for line in run("specimens").stdout.splitlines()[1:]}
    assert "FLAGGED incomplete: the log ends at gyration 5 before its target of 8" in table["S-SHORT"]
    assert "FLAGGED" not in table["S-FULL"]
    history = run("history", "S-SHORT").stdout
    assert "flagged incomplete: the log ends at gyration 5 before its target of 8" in history


def test_an_incomplete_log_is_left_out_of_the_mix_means_unless_included(short_store, db_path):  # noqa: F811
    import labtool

    with labtool.open(db_path) as store:
        v = store.volumetrics("LAY", 8).result
        # only S-FULL counts: at its last gyration the corrected %Gmm is 100 Gmb / Gmm
        assert v["pct_gmm_ndes"] == pytest.approx(100 * GMB / GMM, abs=1e-9)
        assert [(x["id"], x["kind"]) for x in v["left_out"]] == [("S-SHORT", "incomplete")]
        assert store.volumetrics("LAY", 8, include_flagged=True).result["left_out"] == []


def test_include_of_an_incomplete_log_says_how_to_count_it(short_store):
    run, _ = short_store
    result = run("include", "S-SHORT", expect=1)
    assert result.stderr.strip() == ("labtool: include S-SHORT: the specimen is not excluded (it is flagged, incomplete: "
                                     "the log ends at gyration 5 before its target of 8: --include-flagged counts it in "
                                     "the means of volumetrics, report and design); expected a specimen excluded with "
                                     "'labtool exclude'")


def test_an_incomplete_log_is_left_out_of_calibration(short_store, db_path):  # noqa: F811
    from labtool.calibration.data import load_specimens
    from labtool.model import ModelOptions

    conn = connect(db_path)
    try:
        fitted, skipped = load_specimens(conn, ModelOptions(), ["LAY"])
    finally:
        conn.close()
    assert [s.curve.id for s in fitted] == ["S-FULL"]
    assert dict(skipped)["S-SHORT"] == "incomplete: the log ends at gyration 5 before its target of 8"


def test_the_mix_sheet_says_an_incomplete_log_is_not_in_the_means(short_store, db_path):  # noqa: F811
    from labtool.report.sheet import mix_sheet

    conn = connect(db_path)
    try:
        data = mix_sheet(conn, "LAY", date="2026-01-01", ndes=8).data
    finally:
        conn.close()
    assert data["left_out_note"] == ("Not in the means: S-SHORT (incomplete: the log ends at gyration 5 before its "
                                     "target of 8)")


def test_a_log_without_a_target_or_past_it_is_not_flagged(run, tmp_path):
    (tmp_path / "a.csv").write_text(log_text("S-NOTARGET", n_last=5, target=None))
    (tmp_path / "b.csv").write_text(log_text("S-PAST", n_last=8, target=6))
    result = run("import", MIX, tmp_path / "a.csv", tmp_path / "b.csv")
    assert "incomplete" not in result.stderr
    assert "FLAGGED" not in run("specimens").stdout


# ---------------------------------------------------------------- the watcher: quiet period and re-check

class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def watcher(folder: Path, quiet_s: float = 30.0):
    """A FolderWatch on a hand-driven clock that records, for each import, the file's text then."""
    from labtool.store.watch import FolderWatch

    seen, log = [], []
    clock = Clock()
    w = FolderWatch(folder, lambda p: seen.append((p.name, p.read_text())) or 1, log.append, quiet_s=quiet_s, clock=clock)
    return w, clock, seen, log


def test_a_writer_that_pauses_mid_file_is_waited_for(tmp_path):
    folder = tmp_path / "export"
    folder.mkdir()
    full = log_text("W-1")
    half = full[: full.index("5,")]
    path = folder / "w1.csv"
    path.write_text(half)
    w, clock, seen, _ = watcher(folder)
    for t in (0, 2, 4, 6):  # the writer pauses 6 s: two looks at the same size and time no longer take it
        clock.t = t
        assert w.poll() == 0
    with open(path, "a") as f:
        f.write(full[len(half):])
    for t in (8, 10, 36):
        clock.t = t
        assert w.poll() == 0
    clock.t = 38.5  # 30 s after the last change
    assert w.poll() == 1
    assert seen == [("w1.csv", full)]
    clock.t = 60
    assert w.poll() == 0  # handled: not read again while its size and time stay


def test_the_content_is_checked_again_right_before_the_import(tmp_path):
    folder = tmp_path / "export"
    folder.mkdir()
    path = folder / "w1.csv"
    path.write_text(log_text("W-1"))
    st = path.stat()
    w, clock, seen, _ = watcher(folder, quiet_s=5)
    assert w.poll() == 0
    # same size and same time, other bytes (a writer that restores the time, or a coarse clock)
    path.write_text(log_text("W-1").replace("115.8", "115.7"))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    clock.t = 6
    assert w.poll() == 0
    assert seen == []
    clock.t = 11.5
    assert w.poll() == 1
    assert seen == [("w1.csv", log_text("W-1").replace("115.8", "115.7"))]


def test_watch_logs_a_vanished_folder_once_and_its_return(tmp_path):
    folder = tmp_path / "export"
    folder.mkdir()
    w, clock, _, log = watcher(folder)
    w.poll()
    shutil.rmtree(folder)
    w.poll()
    w.poll()
    gone = [line for line in log if "the folder is gone" in line]
    assert len(gone) == 1 and str(folder) in gone[0]
    folder.mkdir()
    w.poll()
    assert "the folder is back" in log[-1]


def test_watch_logs_an_unreadable_subfolder(tmp_path, monkeypatch):
    folder = tmp_path / "export"
    (folder / "locked").mkdir(parents=True)
    real = os.scandir

    def scandir(path):
        if Path(path).name == "locked":  # root reads any folder: make this one unreadable
            raise PermissionError(13, "Permission denied", str(path))
        return real(path)

    monkeypatch.setattr("labtool.store.watch.os.scandir", scandir)
    w, _, _, log = watcher(folder)
    w.poll()
    w.poll()
    said = [line for line in log if "locked" in line]
    assert len(said) == 1 and "cannot read this folder (Permission denied)" in said[0]


def test_a_link_to_a_file_outside_the_watched_folder_is_refused(tmp_path):
    folder, outside = tmp_path / "export", tmp_path / "secret.csv"
    folder.mkdir()
    outside.write_text(log_text("OUT"))
    (folder / "link.csv").symlink_to(outside)
    (folder / "inside.csv").write_text(log_text("IN"))
    (folder / "link-inside.csv").symlink_to(folder / "inside.csv")
    w, clock, seen, log = watcher(folder, quiet_s=0)
    w.poll()
    clock.t = 1
    w.poll()
    assert sorted(name for name, _ in seen) == ["inside.csv", "link-inside.csv"]
    said = [line for line in log if "link.csv" in line]
    assert len(said) == 1 and f"a link to {outside}, outside {folder}; not followed" in said[0]


def test_import_of_a_folder_refuses_a_link_outside_it(run, tmp_path, db_path):  # noqa: F811
    folder = tmp_path / "logs"
    folder.mkdir()
    (tmp_path / "secret.csv").write_text(log_text("OUT"))
    (folder / "link.csv").symlink_to(tmp_path / "secret.csv")
    result = run("import", MIX, folder, expect=1)
    assert "link.csv: a link to" in result.stderr and "not followed" in result.stderr
    assert no_store(db_path)


@pytest.mark.parametrize("flag, value", [("--interval", "nan"), ("--interval", "inf"), ("--interval", "0"),
                                         ("--quiet-period", "nan"), ("--quiet-period", "-1"),
                                         ("--quiet-period", "inf")])
def test_watch_refuses_seconds_that_are_no_finite_number_in_range(tmp_path, flag, value):
    # a subprocess with a timeout: on the old code --interval nan busy-looped for ever
    p = subprocess.run([sys.executable, "-m", "labtool.cli", "--db", str(tmp_path / "s.db"), "import", "--watch",
                        str(tmp_path), flag, value], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "is not a number of seconds in" in p.stderr
    assert not (tmp_path / "s.db").exists()


# ---------------------------------------------------------------- CSV cells a spreadsheet would run

def test_spreadsheet_text_rule():
    from labtool.output import spreadsheet_text

    assert spreadsheet_text('=HYPERLINK("http://x","y")') == '\'=HYPERLINK("http://x","y")'
    assert spreadsheet_text("@SUM(A1:A9)") == "'@SUM(A1:A9)"
    assert spreadsheet_text("+1+cmd") == "'+1+cmd"
    assert spreadsheet_text("-2+3") == "'-2+3"
    assert spreadsheet_text("\tx") == "'\tx"
    assert spreadsheet_text("\r=1") == "'\r=1"
    for number in ("-0.5", "+1.25", "-3e-4", "-.5"):
        assert spreadsheet_text(number) == number
    assert spreadsheet_text(-0.5) == -0.5
    assert spreadsheet_text("3N50-1") == "3N50-1"


def test_csv_outputs_write_formulas_as_text(run, tmp_path):
    mix = tmp_path / "mix.csv"
    mix.write_text(MIX.read_text().replace("Mix ID,LAY", "Mix ID,@SUM(A1)"))
    log = tmp_path / "log.csv"
    quoted = '"=HYPERLINK(""http://x.test"",""y"")"'  # the CSV field of the id =HYPERLINK("http://x.test","y")
    log.write_text(log_text(quoted).replace("Mix ID,LAY", "Mix ID,@SUM(A1)"))
    run("import", mix, log)

    def cells(*args):
        return list(csv.reader(io.StringIO(run(*args).stdout)))

    mixes = cells("mixes", "--csv")
    assert mixes[1][0] == "'@SUM(A1)"
    specimens = cells("specimens", "--csv")
    header = specimens[0]
    row = dict(zip(header, specimens[1]))
    assert row["id"] == "'=HYPERLINK(\"http://x.test\",\"y\")"
    assert row["mix"] == "'@SUM(A1)"
    assert float(row["pct_gmm_final"]) == pytest.approx(100 * GMB / GMM, abs=1e-9)  # numbers stay numbers
    curve = cells("curve", '=HYPERLINK("http://x.test","y")', "--csv")
    first = dict(zip(curve[0], curve[1]))
    assert not any(c.startswith(("=", "@", "+")) for r in curve for c in r)
    assert float(first["height_mm"]) == HEIGHTS[0]


# ---------------------------------------------------------------- escape sequences in file names

def test_escape_sequences_in_file_names_are_printed_escaped(run, tmp_path):
    name = "log\x1b[2J\x1b[31mred.csv"
    path = tmp_path / name
    path.write_text(log_text("E-1"))
    result = run("import", MIX, path)
    assert "\x1b" not in result.stdout + result.stderr
    assert "log\\x1b[2J\\x1b[31mred.csv: imported (sgc_log)" in result.stdout
    history = run("history").stdout
    assert "\x1b" not in history and "log\\x1b[2J\\x1b[31mred.csv" in history


def test_the_watch_log_escapes_file_names(tmp_path):
    folder = tmp_path / "export"
    folder.mkdir()
    outside = tmp_path / "x.csv"
    outside.write_text("x")
    (folder / "a\x1b]0;pwned\x07.csv").symlink_to(outside)
    w, _, _, log = watcher(folder)
    w.poll()
    assert log and not any("\x1b" in line or "\x07" in line for line in log)
    assert any("a\\x1b]0;pwned\\x07.csv" in line for line in log)


# ---------------------------------------------------------------- dates

@pytest.mark.parametrize("date", ["0001-01-01", "9999-12-31", "1949-12-31"])
def test_implausible_dates_are_refused_at_their_cell(run, tmp_path, db_path, date):  # noqa: F811
    path = tmp_path / "log.csv"
    path.write_text(log_text("D-1", date=date))
    result = run("import", MIX, path, expect=1)
    assert result.stderr.splitlines()[0].startswith(f"{path}:6:B: date '{date}' is not a plausible compaction date; "
                                                    "expected a date from 1950-01-01 to ")
    assert no_store(db_path)


def test_an_implausible_excel_date_is_refused_at_its_sheet_and_cell(run, tmp_path, db_path):  # noqa: F811
    import datetime

    import openpyxl

    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "Log"
    for line in log_text("D-1").splitlines():
        ws.append([float(c) if c.replace(".", "").isdigit() else c for c in line.split(",")] if line else [])
    ws["B6"] = datetime.datetime(9999, 12, 31)
    path = tmp_path / "log.xlsx"
    wb.save(path)
    result = run("import", MIX, path, expect=1)
    assert result.stderr.splitlines()[0].startswith(f"{path}:Log:6:B: date '9999-12-31' is not a plausible "
                                                    "compaction date; expected a date from 1950-01-01 to ")
    assert no_store(db_path)


def test_a_plausible_date_is_kept(run, tmp_path, db_path):  # noqa: F811
    path = tmp_path / "log.csv"
    path.write_text(log_text("D-1", date="1950-01-01"))
    run("import", MIX, path)
    assert row(db_path, "SELECT compacted_on FROM specimens WHERE id = 'D-1'") == {"compacted_on": "1950-01-01"}


def test_scan_lists_only_importable_files(tmp_path):
    from labtool.store.watch import scan_folder

    (tmp_path / "a.csv").write_text("x")
    (tmp_path / ".hidden.csv").write_text("x")
    (tmp_path / "~$lock.xlsx").write_text("x")
    (tmp_path / "notes.pdf").write_text("x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.txt").write_text("xy")
    scan = scan_folder(tmp_path)
    assert sorted(Path(p).relative_to(tmp_path).as_posix() for p in scan.files) == ["a.csv", "sub/b.txt"]
    assert scan.files[str(tmp_path / "sub" / "b.txt")][0] == 2
    assert scan.notes == []


@SQLITE_ONLY  # refused as usage (exit 2) before any store is opened
@pytest.mark.parametrize("value", ["nan", "inf", "-0.1", "2"])
def test_d2s_options_refuse_values_that_would_silence_the_replicate_checks(run, value):
    result = run("import", "--gmm-d2s", value, str(FHWA), expect=2)
    assert "--gmm-d2s" in result.output and "is not a number from 0 to 1" in result.output
    result = run("import", "--gmb-d2s", value, str(FHWA), expect=2)
    assert "--gmb-d2s" in result.output
