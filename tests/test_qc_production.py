"""Production QC as a plant lab runs it: each specimen against its own day's Rice, results
that do not move when a later day arrives, one Gmm point per Rice test or day, and
replicate checks within a day. The tests run on an SQLite file and on a PostgreSQL database
(tests/engines.py), but for the PDF report's glyphs and the lots' sheet (SQLite only: they test
the rendering of what the other tests read on both engines)."""

from __future__ import annotations

import json
import sys

import pytest
from click.testing import CliRunner

from conftest import ROOT
from engines import SQLITE_ONLY, db_path, module_db_path, pg_db, pg_server  # noqa: F401
from labtool.cli import cli
from labtool.store.db import connect
from labtool.store.imports import import_files

sys.path.insert(0, str(ROOT / "scripts"))
from make_production_logs import MIX_ID, write_production_logs  # noqa: E402

PER_DAY = 4
DAYS = 12
# the day's Rice: varies by up to ±0.04 around the design's 2.490; day 5 has no Rice test
DAILY_RICE = [2.490, 2.530, 2.450, 2.512, None, 2.468, 2.527, 2.455, 2.501, 2.479, 2.520, 2.545]
SAMPLE_DAY = 3   # that day's Rice comes from a bench sheet, as the Rice of the sample the logs name


def _add_rows(path, rows: list[str]) -> None:
    """Metadata rows into a log, after its Date row."""
    lines = path.read_text(encoding="utf-8").split("\n")
    at = next(i for i, line in enumerate(lines) if line.startswith("Date,")) + 1
    path.write_text("\n".join(lines[:at] + rows + lines[at:]), encoding="utf-8")


def _plant(folder):
    """(design files, logs per day): the first log of each day carries the day's Rice (the
    others take the day's), except SAMPLE_DAY (its logs name sample S-4, whose Rice is in
    rice-s4.csv) and day 5 (no Rice: the nearest earlier day's)."""
    logs = write_production_logs(folder, PER_DAY * DAYS, seed=3, per_day=PER_DAY, scatter=0.4)
    days = [logs[d * PER_DAY:(d + 1) * PER_DAY] for d in range(DAYS)]
    for d, rice in enumerate(DAILY_RICE):
        if d == SAMPLE_DAY:
            for log in days[d]:
                _add_rows(log, ["Production sample,S-4"])
        elif rice is not None:
            _add_rows(days[d][0], [f"Gmm,{rice:.3f}"])
    (folder / "rice-s4.csv").write_text(f"Test,Mix,Specimen,Sample,Method,Value\nGmm,{MIX_ID},,S-4,value,"
                                        f"{DAILY_RICE[SAMPLE_DAY]:.3f}\n", encoding="utf-8")
    return [folder / "mix.csv", folder / "rice.csv", folder / "rice-s4.csv"], days


def _day_gmm(d: int) -> float:
    return DAILY_RICE[d] if DAILY_RICE[d] is not None else DAILY_RICE[d - 1]


def _qc(db, *args) -> dict:
    r = CliRunner().invoke(cli, ["--db", str(db), "qc", MIX_ID, "--json", *args], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def _by_key(out: dict) -> dict:
    return {q["key"]: q for q in out["quantities"]}


@pytest.fixture(scope="module")
def plant(tmp_path_factory, module_db_path):  # noqa: F811
    folder = tmp_path_factory.mktemp("daily")
    design, days = _plant(folder)
    db = module_db_path
    conn = connect(db)
    import_files(conn, design + [log for day in days[:-1] for log in day])
    conn.close()
    before = _qc(db, "--criteria", "dot-production")
    before_test = _qc(db)
    conn = connect(db)
    import_files(conn, days[-1])
    conn.close()
    return {"db": db, "days": days, "before": before, "before_test": before_test,
            "after": _qc(db, "--criteria", "dot-production"), "after_test": _qc(db)}


def test_every_va_is_against_its_own_days_rice(plant):
    """Va = 100 − %Gmm(Ndes) = 100·(1 − Gmb/Gmm of the day): the logs end at Ndes, so the
    corrected %Gmm at Ndes is 100·Gmb/Gmm exactly; the pooled mean would be off by up to
    1.6 % air voids here."""
    for out, n_days in ((plant["before"], DAYS - 1), (plant["after"], DAYS)):
        q = _by_key(out)
        gmb = {p["specimen"]: p["value"] for p in q["gmb"]["points"]}
        day_of = {log.stem: d for d, day in enumerate(plant["days"]) for log in day}
        assert len(q["va"]["points"]) == PER_DAY * n_days
        for p in q["va"]["points"]:
            expected = 100 * (1 - gmb[p["specimen"]] / _day_gmm(day_of[p["specimen"]]))
            assert abs(p["value"] - expected) < 0.02, p
            assert p["value"] == pytest.approx(expected, abs=1e-9)
        sources = {s["specimen"]: s["gmm_source"] for s in out["specimens"]}
        first = [day[0].stem for day in plant["days"][:n_days]]
        assert sources[first[0]] == "own" and sources[plant["days"][0][1].stem] == "day"
        assert {sources[log.stem] for log in plant["days"][SAMPLE_DAY]} == {"own"}
        assert {sources[log.stem] for log in plant["days"][4]} == {"earlier"}
        text = next(s["gmm_source_text"] for s in out["specimens"] if s["specimen"] == plant["days"][4][0].stem)
        assert "2026-04-04, the nearest earlier date within 7 days" in text


def test_results_do_not_move_when_a_later_day_arrives(plant):
    """Every earlier specimen's Va, %Gmm and chart point are the same to the last digit after
    a later day's log (its Rice 2.545, far from the season's mean) is imported."""
    for before, after in ((plant["before"], plant["after"]), (plant["before_test"], plant["after_test"])):
        b, a = _by_key(before), _by_key(after)
        for key in ("va", "pct_gmm_ndes", "pct_gmm_nini", "gmb", "vma", "gmm"):
            old = [(p["specimen"], p["date"], p["value"]) for p in b[key]["points"]]
            new = [(p["specimen"], p["date"], p["value"]) for p in a[key]["points"]]
            assert old and new[:len(old)] == old, key
            assert len(new) > len(old)
        assert after["specimens"][:len(before["specimens"])] == before["specimens"]


def test_specimens_listing_shows_the_production_gmm(plant):
    rows = json.loads(CliRunner().invoke(cli, ["--db", str(plant["db"]), "specimens", "--mix", MIX_ID, "--json"]).stdout)
    by_id = {r["id"]: r for r in rows}
    for d, day in enumerate(plant["days"]):
        for log in day:
            assert by_id[log.stem]["qc_gmm"] == pytest.approx(_day_gmm(d), abs=1e-12)
    # the %Gmm columns keep the mix's pooled Gmm (design mode)
    pooled = (sum(r for r in DAILY_RICE if r is not None) + 2.488 + 2.492) / 13  # 11 daily tests, 2 design
    assert all(r["gmm"] == pytest.approx(pooled, abs=1e-12) for r in rows)
    text = CliRunner().invoke(cli, ["--db", str(plant["db"]), "specimens", "--mix", MIX_ID]).stdout
    line = next(x for x in text.splitlines() if x.startswith(plant["days"][4][0].stem))
    assert line.split()[-2:] == [f"{DAILY_RICE[3]:.3f}", "earlier"]


def test_gmm_chart_has_one_point_per_rice_test_or_per_day(plant):
    gmm = _by_key(plant["after_test"])["gmm"]
    # one per Rice test: 10 logs' Rice and sample S-4's; the design Rice has no date
    assert [p["value"] for p in gmm["points"]] == [r for r in DAILY_RICE if r is not None]
    assert gmm["points"][SAMPLE_DAY]["specimen"] == "S-4" and gmm["points"][SAMPLE_DAY]["date"] == "2026-04-04"
    by_day = _by_key(plant["after"])["gmm"]["points"]
    assert [p["date"] for p in by_day] == [f"2026-04-{d + 1:02d}" for d in range(DAYS) if DAILY_RICE[d] is not None]


def test_window_and_design_fallback(tmp_path, db_path):  # noqa: F811
    """A specimen 10 days after the last Rice takes the design's with the default 7-day
    window, the earlier day's with a 14-day window; a day's two Rice tests are averaged."""
    logs = write_production_logs(tmp_path, 3, seed=5, per_day=1)
    _add_rows(logs[0], ["Gmm,2.520"])
    # the third specimen ten days later
    text = logs[2].read_text(encoding="utf-8").replace("Date,2026-04-03", "Date,2026-04-11")
    logs[2].write_text(text, encoding="utf-8")
    (tmp_path / "second.csv").write_text(logs[0].read_text(encoding="utf-8").replace(
        "PLANT-9.5-00001", "PLANT-9.5-00009").replace("Gmm,2.520", "Gmm,2.510"), encoding="utf-8")
    db = db_path
    conn = connect(db)
    import_files(conn, [tmp_path / "mix.csv", tmp_path / "rice.csv", *logs, tmp_path / "second.csv"])
    conn.close()
    src = {s["specimen"]: s for s in _qc(db)["specimens"]}
    assert src["PLANT-9.5-00002"]["gmm"] == pytest.approx(2.515) and src["PLANT-9.5-00002"]["gmm_source"] == "earlier"
    assert src["PLANT-9.5-00003"]["gmm"] == pytest.approx(2.490) and src["PLANT-9.5-00003"]["gmm_source"] == "design"
    crit = tmp_path / "wide.toml"
    crit.write_text('name = "wide"\nextends = "dot-production"\nversion = "1"\nsource = "test"\n[production]\nrice_window_days = 14\n', encoding="utf-8")
    src = {s["specimen"]: s for s in _qc(db, "--criteria", str(crit))["specimens"]}
    assert src["PLANT-9.5-00003"]["gmm"] == pytest.approx(2.515) and src["PLANT-9.5-00003"]["gmm_source"] == "earlier"
    crit.write_text('name = "bad"\nextends = "dot-production"\nversion = "1"\nsource = "test"\n[production]\nrice_window_days = "a week"\n',
                    encoding="utf-8")
    r = CliRunner().invoke(cli, ["--db", str(db), "qc", MIX_ID, "--criteria", str(crit)])
    assert r.exit_code == 1 and "[production] rice_window_days 'a week'; expected a whole number" in r.output


def test_d2s_compares_replicates_of_one_day_only(tmp_path, db_path):  # noqa: F811
    """Daily Rice 0.06 apart over two days is no replicate range; two tests of one day
    0.020 apart are (d2s 0.014)."""
    from labtool.importers import limits
    from labtool.store.imports import replicate_warnings

    logs = write_production_logs(tmp_path, 4, seed=5, per_day=2)
    for log, rice in zip(logs, ("2.460", "2.462", "2.520", "2.500")):
        _add_rows(log, [f"Gmm,{rice}"])
    conn = connect(db_path)
    import_files(conn, [tmp_path / "mix.csv", tmp_path / "rice.csv", *logs])
    warnings = [w for w in replicate_warnings(conn, [MIX_ID], limits.GMM_D2S, limits.GMB_D2S) if "Gmm" in w]
    conn.close()
    assert warnings == [f"mix {MIX_ID}: Gmm Rice tests of 2026-04-02 range 2.500–2.520 (0.020) exceeds d2s 0.014"]


def test_export_and_sheet_carry_the_production_gmm(plant, tmp_path):
    from openpyxl import load_workbook

    out = tmp_path / "plant.xlsx"
    r = CliRunner().invoke(cli, ["--db", str(plant["db"]), "export", MIX_ID, "-o", str(out), "--criteria", "dot-production"],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    wb = load_workbook(out, read_only=True)
    rows = list(wb["Production Gmm"].iter_rows(min_row=2, values_only=True))
    day_of = {log.stem: d for d, day in enumerate(plant["days"]) for log in day}
    assert len(rows) == PER_DAY * DAYS
    for specimen, _, gmm, source, _ in rows:
        assert gmm == pytest.approx(_day_gmm(day_of[specimen]), abs=1e-12) and source in ("own", "day", "earlier")
    va = {r[1]: r[3] for r in wb["Control charts"].iter_rows(min_row=2, values_only=True) if r[0] == "va"}
    assert va == {p["specimen"]: pytest.approx(p["value"], abs=1e-12) for p in _by_key(plant["after"])["va"]["points"]}


@pytest.mark.parametrize("module_db_path", ["sqlite"], indirect=True)  # the sheet's rendering: one engine is enough
def test_production_report_title_glyphs_and_captions(plant, tmp_path):
    """The production report is titled as one; every character of its charts is in the font
    the sheet embeds (no combining marks, which drew an empty box beside "x"); the caption
    names the colours the charts are drawn in."""
    import re
    import unicodedata

    from fontTools.ttLib import TTFont
    from pypdf import PdfReader

    from labtool.report import plots
    from labtool.report.render import font_dir, render_html
    from labtool.report.sheet import mix_sheet

    conn = connect(plant["db"])
    sheet = mix_sheet(conn, MIX_ID, criteria="dot-production", date="2026-12-01")
    conn.close()
    html = render_html(sheet)
    title = "Production quality control — PLANT-9.5, 2026-04-01 to 2026-04-12"
    assert f"<h1>{title}</h1>" in html and "Mix design sheet" not in html
    charset = set(TTFont(font_dir() / "DejaVuSans.ttf", lazy=True).getBestCmap())
    svgs = [plots.control_chart(q) for q in sheet.data["qc"]["quantities"]]
    for svg in svgs:
        text = "".join(re.findall(r">([^<>]+)</text>", svg))
        assert text and all(ord(ch) in charset and not unicodedata.combining(ch) for ch in text), text
    caption = re.search(r"<p class=\"fine\">Individuals in compaction order.*?</p>", html, re.S).group(0)
    va_svg = svgs[0].lower()
    for key, words in (("tolerance", "tolerance limits LTL/UTL (solid {})"), ("target", "JMF target (dotted {})"),
                       ("control", "control limits mean ± 3σ (dashed {}"), ("point", "compaction order ({})")):
        assert words.format(plots.CHART_COLOUR_NAMES[key]) in caption, key
        assert plots.CHART_COLOURS[key].lower() in va_svg, key  # the colour named is the one drawn
    drawn = {k for k, v in plots.CHART_COLOURS.items() if v.lower() in va_svg}
    assert {"flag", "signal"} <= drawn  # the hidden specimens are drawn in the colours the caption names
    assert f"{plots.CHART_COLOUR_NAMES['flag'].capitalize()} diamonds: beyond tolerance" in caption
    assert "(red)" not in caption and "x̄" not in html
    out = tmp_path / "plant.pdf"
    r = CliRunner().invoke(cli, ["--db", str(plant["db"]), "report", MIX_ID, "-o", str(out), "--criteria",
                                 "dot-production", "--date", "2026-12-01"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    reader = PdfReader(out)
    assert title in " ".join(reader.pages[0].extract_text().split())


# ---- lots, percent within limits, pay factors ---------------------------------------------

def test_pwl_closed_forms_and_bounds():
    """n = 4: I_x(1, 1) = x; n = 5: I_x(3/2, 3/2) = (2θ − sin 4θ / 2)/π, θ = asin √x; at
    Q ≥ (n − 1)/√n everything is within the limit."""
    import math

    from labtool.qc.pwl import pwl_one_side

    for q in (-1.2, 0.0, 0.45, 1.3):
        x = min(1.0, max(0.0, 0.5 + q * 2 / 6))
        assert pwl_one_side(q, 4) == pytest.approx(100 * x, abs=1e-9)
        x = 0.5 + q * math.sqrt(5) / 8
        th = math.asin(math.sqrt(x))
        assert pwl_one_side(q, 5) == pytest.approx(100 * (2 * th - math.sin(4 * th) / 2) / math.pi, abs=1e-9)
    assert pwl_one_side(4 / math.sqrt(5), 5) == pytest.approx(100.0) and pwl_one_side(3.0, 5) == 100.0
    assert pwl_one_side(-3.0, 5) == 0.0 and pwl_one_side(0.0, 12) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="at least 3"):
        pwl_one_side(1.0, 2)


def _lot_logs(folder):
    """Lot 1: five sublots of two specimens, Va (sublot means) 3.2, 4.6, 4.9, 3.5, 4.3 % with
    Gmm 2.500 in each log (Va = 100·(1 − Gmb/Gmm) exactly: the logs end at Ndes). Then two
    specimens of lot 2 and one without a lot."""
    import re

    va_pairs = [(3.1, 3.3), (4.5, 4.7), (4.8, 5.0), (3.4, 3.6), (4.2, 4.4)]
    logs = write_production_logs(folder, 13, seed=9, per_day=2)
    for i, log in enumerate(logs):
        va = va_pairs[i // 2][i % 2] if i < 10 else 4.0
        text = re.sub(r"\nGmb,[0-9.]+\n", f"\nGmb,{2.5 * (1 - va / 100):.6f}\n", log.read_text(encoding="utf-8"))
        log.write_text(text, encoding="utf-8")
        lot = ["Lot,1", f"Sublot,1-{i // 2 + 1}"] if i < 10 else (["Lot,2", f"Sublot,2-{i - 9}"] if i < 12 else [])
        _add_rows(log, ["Gmm,2.500", *lot])
    return logs


def test_pwl_and_pay_factor_of_a_lot_of_five_sublots(tmp_path, db_path):  # noqa: F811
    """The hand example of docs/qc.md: x̄ = 4.10, s = 0.72457; Q_L = 1.51814 → PWL_L 96.548,
    Q_U = 1.24212 → PWL_U 90.337 (closed form for n = 5); PWL = 86.885 → pay factor 0.96
    (dot-production's example table: 80 ≤ PWL < 90)."""
    logs = _lot_logs(tmp_path)
    db = db_path
    conn = connect(db)
    import_files(conn, [tmp_path / "mix.csv", tmp_path / "rice.csv", *logs])
    conn.close()
    out = _qc(db, "--criteria", "dot-production")
    assert [lot["lot"] for lot in out["lots"]] == ["1", "2"]
    lot = out["lots"][0]
    assert [s["sublot"] for s in lot["sublots"]] == [f"1-{i}" for i in range(1, 6)] and lot["n_specimens"] == 10
    va = next(q for q in lot["quantities"] if q["key"] == "va")
    assert va["n"] == 5 and va["mean"] == pytest.approx(4.10, abs=1e-9) and va["sd"] == pytest.approx(0.724569, abs=1e-6)
    assert (va["lsl"], va["usl"]) == (pytest.approx(3.0), pytest.approx(5.0))
    assert va["q_lower"] == pytest.approx(1.518144, abs=1e-6) and va["q_upper"] == pytest.approx(1.242118, abs=1e-6)
    assert va["pwl_lower"] == pytest.approx(96.5479, abs=1e-4) and va["pwl_upper"] == pytest.approx(90.3368, abs=1e-4)
    assert va["pwl"] == pytest.approx(86.8847, abs=1e-4) and va["pay_factor"] == 0.96
    assert out["pay"]["confirmed"] is False and out["pay"]["table"][0] == {"pwl_min": 95.0, "factor": 1.04}
    # lot 2 has two sublots: too few for a PWL
    assert all(q["pwl"] is None and q["pay_factor"] is None for q in out["lots"][1]["quantities"])
    r = CliRunner().invoke(cli, ["--db", str(db), "qc", MIX_ID, "--by", "lot", "--criteria", "dot-production"])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.stdout.splitlines() if x.strip().startswith("va "))
    assert line.split() == ["va", "5", "4.10", "0.725", "3.00", "5.00", "1.52", "1.24", "86.9", "0.96"]
    assert "lot 1: 2026-04-01 to 2026-04-05, 5 sublots, 10 specimens" in r.stdout
    assert "pay factors are not confirmed" in r.stderr


@SQLITE_ONLY  # the sheet and workbook lay out the lots read on both engines (the test above)
def test_lots_on_the_sheet_and_in_the_export(tmp_path, db_path):  # noqa: F811
    from openpyxl import load_workbook

    from labtool.report.render import render_html
    from labtool.report.sheet import mix_sheet

    logs = _lot_logs(tmp_path)
    db = db_path
    conn = connect(db)
    import_files(conn, [tmp_path / "mix.csv", tmp_path / "rice.csv", *logs])
    sheet = mix_sheet(conn, MIX_ID, criteria="dot-production", date="2026-12-01")
    conn.close()
    html = render_html(sheet)
    assert "<td>Va, air voids at Ndes</td><td class=\"num\">4.100</td><td class=\"num\">0.725</td>" in html
    assert "<td class=\"num\">86.9</td><td class=\"num\">0.96</td>" in html
    assert "no PWL: fewer than 3 sublots" in html and "(not confirmed)" in html
    out = tmp_path / "lots.xlsx"
    r = CliRunner().invoke(cli, ["--db", str(db), "export", MIX_ID, "-o", str(out), "--criteria", "dot-production"],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    rows = [r for r in load_workbook(out, read_only=True)["Lots"].iter_rows(min_row=2, values_only=True)]
    va = next(r for r in rows if r[0] == "1" and r[5] == "va")
    assert va[3:5] == (5, 10) and va[15] == pytest.approx(86.8847, abs=1e-4) and va[16] == 0.96


def test_replacing_a_rice_moves_only_the_specimens_that_use_it(tmp_path, db_path):  # noqa: F811
    """Sample S-4's Rice (day 4) replaced: day 4's specimens and day 5's (no Rice of its
    own: it takes day 4's) move; every other specimen stays to the last digit."""
    design, days = _plant(tmp_path)
    db = db_path
    conn = connect(db)
    import_files(conn, design + [log for day in days for log in day])
    conn.close()
    before = {p["specimen"]: p["value"] for p in _by_key(_qc(db))["va"]["points"]}
    rice = tmp_path / "rice-s4.csv"
    rice.write_text(rice.read_text(encoding="utf-8").replace(f"{DAILY_RICE[SAMPLE_DAY]:.3f}", "2.540"), encoding="utf-8")
    conn = connect(db)
    import_files(conn, [rice], replace=True)
    conn.close()
    after = {p["specimen"]: p["value"] for p in _by_key(_qc(db))["va"]["points"]}
    moved = {log.stem for d in (SAMPLE_DAY, SAMPLE_DAY + 1) for log in days[d]}
    assert {s for s in before if before[s] != after[s]} == moved
    assert all(after[s] > before[s] for s in moved)  # a higher Gmm: more air voids


def test_many_daily_replicate_warnings_are_summarised_on_the_sheet(tmp_path, db_path):  # noqa: F811
    """Seven days whose two specimens' Gmb are 0.03 apart (d2s 0.02): seven warnings, one per
    day; the sheet prints five and says how many more, the export lists all seven."""
    import re

    from openpyxl import load_workbook

    from labtool.report.sheet import mix_sheet

    logs = write_production_logs(tmp_path, 14, seed=2, per_day=2)
    for i, log in enumerate(logs):
        text = re.sub(r"\nGmb,[0-9.]+\n", f"\nGmb,{2.380 + 0.030 * (i % 2):.3f}\n", log.read_text(encoding="utf-8"))
        log.write_text(text, encoding="utf-8")
    db = db_path
    conn = connect(db)
    import_files(conn, [tmp_path / "mix.csv", tmp_path / "rice.csv", *logs])
    d = mix_sheet(conn, MIX_ID, date="2026-12-01").data
    conn.close()
    assert len(d["replicates"]) == 7
    assert d["replicates"][0] == (f"mix {MIX_ID}: Gmb of specimens compacted to N = 100 on 2026-04-01 range "
                                  "2.380–2.410 (0.030) exceeds d2s 0.02")
    shown = [w["text"] for w in d["warnings"] if w["kind"] == "replicate spread"]
    assert shown == d["replicates"][:5] + ["2 more replicate ranges above their d2s limit (one per day or sample; "
                                           "every one in the export's Replicates worksheet)"]
    out = tmp_path / "r.xlsx"
    assert CliRunner().invoke(cli, ["--db", str(db), "export", MIX_ID, "-o", str(out)]).exit_code == 0
    rows = [r[0] for r in load_workbook(out, read_only=True)["Replicates"].iter_rows(min_row=2, values_only=True)]
    assert rows == d["replicates"]


def test_specimen_volumetrics_keep_the_mix_gmm_and_name_the_production_one(plant):
    """Design mode: a specimen's volumetrics use the pooled Gmm, and say what QC uses."""
    sid = plant["days"][4][0].stem  # day 5: no Rice of its own, takes day 4's sample S-4
    r = CliRunner().invoke(cli, ["--db", str(plant["db"]), "volumetrics", sid, "--json"])
    vol = json.loads(r.stdout)
    assert vol["production_gmm"] == {"gmm": DAILY_RICE[SAMPLE_DAY], "kind": "earlier",
                                     "source": "the Rice test S-4 of 2026-04-04, the nearest earlier date within 7 days"}
    pooled = (sum(x for x in DAILY_RICE if x is not None) + 2.488 + 2.492) / 13
    qc_va = next(p["value"] for p in _by_key(plant["after"])["va"]["points"] if p["specimen"] == sid)
    assert vol["va"] == pytest.approx(100 - (100 - qc_va) * DAILY_RICE[SAMPLE_DAY] / pooled, abs=1e-9)
    assert any(n.startswith("production QC (labtool qc) judges this specimen against Gmm 2.512") for n in vol["notes"])
