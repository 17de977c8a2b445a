"""Sheets a lab signs and sends: the client pages speak plain words (the model's inputs and
readings only in the appendix of --model-details), each warning once, and a sheet process
that loads only what a sheet uses."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys

import pytest
from pypdf import PdfReader

from engines import SQLITE_ONLY, db_path, pg_db, pg_server  # noqa: F401
from labtool.store.db import connect

DATE = "2024-05-01"

INTERNAL_WORDS = ("d50c", "r50", "δc", "τrp", "tau_rp", "phi_vp", "phi0", "φ0", "voids_bound", "eta_scale",
                  "docs/", "DEFAULT_PHI0", "degrees of freedom", "Student", "Eq. ", "vp_method", "packing_index",
                  "pct_gmm", "Model inputs")
"""Developer words a client page must not carry: parameter and option names, equation
numbers, file references, the band's statistics."""


def _text(pdf: bytes) -> str:
    return "\n".join(page.extract_text() for page in PdfReader(io.BytesIO(pdf)).pages)


def _ours(text: str) -> str:
    """The sheet's own words: the lab's typed mix notes are left out (they are its data)."""
    return "\n".join(line for line in text.splitlines() if not line.startswith("Mix notes:"))


@pytest.fixture(scope="module")
def demo_db(demo_store):
    """The demo's store (conftest: the paper mixes, the trial series, FHWA and the plant's
    production mix, calibrated on the real curves as scripts/demo.sh does); read only."""
    return demo_store


def _sheets(db, model_details: bool) -> dict[str, tuple[str, object]]:
    """(PDF text, sheet) of a mix sheet (real and synthetic), a design, a single-specimen and a
    production sheet."""
    from labtool.report.design_sheet import design_sheet
    from labtool.report.render import render_pdf
    from labtool.report.sheet import mix_sheet, specimen_sheet

    conn = connect(db)
    try:
        sheets = {"20RAP": mix_sheet(conn, "20RAP", date=DATE), "3N50": mix_sheet(conn, "3N50", date=DATE),
                  "design 3N50D": design_sheet(conn, "3N50D", date=DATE),
                  "specimen 3N50-2": specimen_sheet(conn, "3N50-2", date=DATE),
                  "production": mix_sheet(conn, "PLANT-9.5", criteria="dot-production", date=DATE)}
    finally:
        conn.close()
    return {name: (_text(render_pdf(s, model_details=model_details)[0]), s) for name, s in sheets.items()}


def test_client_pages_carry_no_internal_words(demo_db):
    for name, (text, sheet) in _sheets(demo_db, model_details=False).items():
        flat = " ".join(_ours(text).split())
        found = [w for w in INTERNAL_WORDS if w in flat]
        assert not found, (name, found)
        if sheet.data["header"]["kind"] != "design":
            listed = [w["text"] for w in sheet.data["warnings"] if w["audience"] == "client"]
            assert len(listed) == len(set(listed)), name  # each warning once
            assert "Appendix" not in flat


def test_model_details_adds_the_appendix(demo_db):
    sheets = _sheets(demo_db, model_details=True)
    flat = " ".join(sheets["3N50"][0].split())
    assert "Appendix: the model behind the predicted curve" in flat
    for word in ("d50c", "r50", "δc", "τrp", "φ0", "Model inputs", "Technical notes"):
        assert word in flat, word
    # 3N50 lies outside the calibration's mixes, so its curve has no band; 20RAP's has one,
    # and the appendix says how it was sized
    assert "Student's t" in " ".join(sheets["20RAP"][0].split())
    # the warnings the client pages summarise are listed here one by one
    technical = [w["text"] for w in sheets["3N50"][1].data["warnings"] if w["audience"] == "details"]
    assert technical and all(" ".join(t.split())[:40] in flat for t in technical)
    client = " ".join(_ours(sheets["3N50"][0].split("Appendix: the model")[0]).split())
    assert f"{len(technical)} technical notes on the model's inputs or its calibration" in client


def test_t_quantile_closed_forms():
    from scipy.special import stdtrit

    from labtool.calibration.result import t_quantile_975

    # dof 1: Cauchy, t = tan(0.475 pi); dof 2: P(|T| < t) = t / sqrt(2 + t^2) = 0.95
    assert t_quantile_975(1) == pytest.approx(math.tan(0.475 * math.pi), rel=1e-13)
    assert t_quantile_975(2) == pytest.approx(0.95 * math.sqrt(2 / (1 - 0.95 ** 2)), rel=1e-13)
    assert t_quantile_975(10) == pytest.approx(2.228138851986, rel=1e-11)  # printed tables: 2.228
    for dof in range(1, 300):
        assert t_quantile_975(dof) == pytest.approx(float(stdtrit(dof, 0.975)), rel=1e-12), dof
    with pytest.raises(ValueError):
        t_quantile_975(2.5)


def test_packing_root_is_the_bisection_limit():
    from labtool.model.packing import _rising_root

    assert _rising_root(lambda x: x ** 3 - 2.0, 0.0, 2.0) == pytest.approx(2.0 ** (1 / 3), rel=1e-15)


def test_a_sheet_process_loads_no_scipy_and_no_worker_pool(demo_db, tmp_path):
    """scipy (stats, optimize: a second or more of start-up) and a helper process are not
    needed to make one sheet."""
    code = ("import sys\nfrom labtool.cli import cli\n"
            "try:\n    cli(sys.argv[1:], prog_name='labtool')\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy' or m == 'multiprocessing.pool'))")
    out = subprocess.run([sys.executable, "-c", code, "--db", str(demo_db), "report", "20RAP", "-o",
                          str(tmp_path / "s.pdf"), "--date", DATE], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
    assert (tmp_path / "s.pdf").read_bytes().startswith(b"%PDF")


# ---- submittal fields, test methods, review block -----------------------------------------

MIX_CSV = """Mix ID,SUB-1
Project,SR 12 resurfacing
Lot,L-07
Stockpile blend,"40 % #57, 35 % #8, 25 % sand"
NMAS (mm),12.5
Pb (%),5.2
Gb,1.03
Gsb,2.65
Gmm,2.49
Ndes,75
Sieve (mm),% passing
19,100
12.5,95
9.5,85
4.75,55
2.36,35
0.6,18
0.075,5
"""


def _sheet_html(run, tmp_path, *args) -> str:
    import re

    out = tmp_path / "sheet.html"
    run("report", *args, "-o", str(out), "--format", "html", "--force")
    return " ".join(re.sub(r"<[^>]+>", " ", out.read_text(encoding="utf-8")).split())


@SQLITE_ONLY  # labtool.toml beside the store's file
def test_project_fields_from_the_mix_design_and_labtool_toml(run, db_path, tmp_path):  # noqa: F811
    (tmp_path / "mix.csv").write_text(MIX_CSV, encoding="utf-8")
    run("import", tmp_path / "mix.csv")
    (db_path.parent / "labtool.toml").write_text(
        '[submittal]\nproject = "Default project"\nclient = "State DOT District 4"\nprepared_by = "P. Technician"\n',
        encoding="utf-8")
    text = _sheet_html(run, tmp_path, "SUB-1")
    assert "Mix sheet — SUB-1" in text
    assert "Project SR 12 resurfacing" in text and "Default project" not in text  # the mix's own row wins
    assert "Client State DOT District 4" in text and "Lot L-07" in text
    assert "Stockpile blend 40 % #57, 35 % #8, 25 % sand" in text
    assert "Contract" not in text and "Sample " not in text  # neither gives them: left out
    assert "Prepared by P. Technician" in text
    # the criteria file's test methods, as it states them
    for method in ("AASHTO R 35", "AASHTO M 323", "AASHTO T 312", "AASHTO T 166", "AASHTO T 209"):
        assert method in text


@SQLITE_ONLY  # labtool.toml beside the store's file
def test_an_unknown_submittal_key_is_refused_naming_the_file(run, db_path, tmp_path):  # noqa: F811
    (tmp_path / "mix.csv").write_text(MIX_CSV, encoding="utf-8")
    run("import", tmp_path / "mix.csv")
    (db_path.parent / "labtool.toml").write_text('[submittal]\nproject = "P"\nengineer = "X"\n', encoding="utf-8")
    result = run("report", "SUB-1", "-o", str(tmp_path / "x.pdf"), expect=1)
    assert "labtool.toml" in result.stderr and "[submittal] has unknown key engineer" in result.stderr
    assert not (tmp_path / "x.pdf").exists()


def test_approve_is_audited_and_printed_in_the_review_block(run, db_path, tmp_path):  # noqa: F811
    from engines import dump_store

    (tmp_path / "mix.csv").write_text(MIX_CSV, encoding="utf-8")
    run("import", tmp_path / "mix.csv")
    text = _sheet_html(run, tmp_path, "SUB-1")
    assert "Review name date signature Prepared by Reviewed by Approved by" in text  # blank lines to sign
    before = dump_store(db_path)
    assert "no name given" in run("approve", "SUB-1", "--by", "  ", expect=1).stderr
    assert "'NOPE' is not in the store" in run("approve", "NOPE", "--by", "A. Engineer", expect=1).stderr
    assert dump_store(db_path) == before  # refused: nothing written
    run("approve", "SUB-1", "--by", "R. Reviewer", "--as", "reviewed")
    out = run("approve", "SUB-1", "--by", "A. Engineer", "--json")
    done = json.loads(out.stdout)
    assert done["by"] == "A. Engineer" and done["role"] == "approved"
    assert "approve mix SUB-1" in run("history", "SUB-1").stdout
    conn = connect(db_path)
    rows = conn.execute("SELECT entity, entity_id, mix_id, details FROM audit_log WHERE action = 'approve' "
                        "ORDER BY id").fetchall()
    conn.close()
    assert [(r[0], r[1], r[2], json.loads(r[3])) for r in rows] == [
        ("mix", "SUB-1", "SUB-1", {"role": "reviewed", "by": "R. Reviewer"}),
        ("mix", "SUB-1", "SUB-1", {"role": "approved", "by": "A. Engineer"})]
    text = _sheet_html(run, tmp_path, "SUB-1")
    day = done["at"][:10]
    assert f"Reviewed by R. Reviewer {day}" in text and f"Approved by A. Engineer {day}" in text


def test_each_kind_of_sheet_has_its_own_title(demo_db):
    from labtool.report.render import render_html
    from labtool.report.design_sheet import design_sheet
    from labtool.report.sheet import mix_sheet, specimen_sheet

    conn = connect(demo_db)
    try:
        titles = {kind: render_html(s).split("<title>")[1].split("</title>")[0] for kind, s in (
            ("mix", mix_sheet(conn, "20RAP", date=DATE)), ("trial", mix_sheet(conn, "3N50-Pb5.5", date=DATE)),
            ("design", design_sheet(conn, "3N50D", date=DATE)), ("specimen", specimen_sheet(conn, "3N50-2", date=DATE)))}
    finally:
        conn.close()
    assert titles == {"mix": "Mix sheet — 20RAP", "trial": "Trial mix sheet — 3N50-Pb5.5, a trial of design 3N50D",
                      "design": "Design sheet — 3N50D", "specimen": "Single-specimen sheet — 3N50-2"}


def test_design_sheet_gravities_at_the_optimum(demo_db):
    from labtool.report.design_sheet import design_sheet

    conn = connect(demo_db)
    try:
        sheet = design_sheet(conn, "3N50D", date=DATE)
    finally:
        conn.close()
    rows = {r["key"]: r["value"] for r in sheet.data["optimum_rows"]}
    pb = sheet.data["design"]["optimum_pb"]
    gse = sum(t["volumetrics"]["gse"] for t in sheet.predicted["series"]["_work"]) / len(sheet.data["trials"])
    gb, gsb = sheet.data["blend"]["gb"], sheet.data["blend"]["gsb"]
    # AASHTO R 35 by hand: Gmm = 100/(Ps/Gse + Pb/Gb), Pba = 100 Gb (Gse - Gsb)/(Gse Gsb), Pbe = Pb - Pba Ps/100
    assert rows["gse"] == pytest.approx(gse, rel=1e-12)
    assert rows["gmm"] == pytest.approx(100 / ((100 - pb) / gse + pb / gb), rel=1e-12)
    pba = 100 * gb * (gse - gsb) / (gse * gsb)
    assert rows["pba"] == pytest.approx(pba, rel=1e-12)
    assert rows["pbe"] == pytest.approx(pb - pba * (100 - pb) / 100, rel=1e-12)
    assert {"dp", "pct_gmm_nmax"} <= set(rows)  # dust proportion and the Nmax check are in the same table


# ---- where each limit comes from -----------------------------------------------------------

def test_each_limit_prints_its_document_and_a_choice_is_labelled_so(demo_db):
    from labtool.report.sheet import mix_sheet

    conn = connect(demo_db)
    try:
        rows = {r["key"]: r["check"] for r in mix_sheet(conn, "3N50", date=DATE).data["volumetric_rows"] if r["check"]}
    finally:
        conn.close()
    # the default set states that the band around 96 %Gmm at Ndes is not an M 323 value
    assert rows["pct_gmm_ndes"]["source"].startswith("lab or agency choice: ")
    assert "AASHTO M 323 designs to" in rows["pct_gmm_ndes"]["source"]
    for key in ("pct_gmm_nini", "pct_gmm_nmax", "vma", "vfa", "dp"):
        assert rows[key]["source"] == "AASHTO M 323", key


def test_a_criteria_file_that_does_not_say_is_not_given_a_source(tmp_path):
    from labtool.report.sheet import limit_source
    from labtool.volumetrics import load_criteria

    own = tmp_path / "own.toml"
    own.write_text('name = "own"\nversion = "1"\nsource = "our lab"\n[pct_gmm]\nndes_target = 96.0\n', encoding="utf-8")
    assert limit_source(load_criteria(own), "pct_gmm_ndes") == "source not stated in the criteria file"


def test_dust_proportion_range_follows_the_gradation_class():
    from types import SimpleNamespace

    from labtool.volumetrics import load_criteria
    from labtool.volumetrics.criteria import check_values

    crit = load_criteria()
    # 12.5 mm NMAS: the primary control sieve is 2.36 mm, control point 39 % passing
    coarse = SimpleNamespace(sieve_mm=(19.0, 12.5, 2.36, 0.075), pct_passing=(100.0, 95.0, 38.9, 5.0))
    fine = SimpleNamespace(sieve_mm=(19.0, 12.5, 2.36, 0.075), pct_passing=(100.0, 95.0, 39.0, 5.0))
    assert crit.gradation_class(12.5, coarse) == "coarse" and crit.gradation_class(12.5, fine) == "fine"
    assert crit.gradation_class(12.5, None) is None and crit.gradation_class(6.3, fine) is None

    def dp_check(grading, dp):
        return next(c for c in check_values({"dp": dp, "gradation_class": grading}, crit, None, 12.5) if c["name"] == "dp")

    assert dp_check("coarse", 1.4)["pass"] is True and dp_check("coarse", 1.4)["limit"] == "0.8 to 1.6 (coarse-graded)"
    assert dp_check("coarse", 0.7)["pass"] is False
    assert dp_check("fine", 1.4)["pass"] is False and dp_check("fine", 1.4)["limit"] == "0.6 to 1.2 (fine-graded)"
    assert dp_check(None, 0.7)["limit"] == "0.6 to 1.2"


def test_store_report_takes_model_details_like_the_command(tmp_path):
    import labtool
    from conftest import FHWA

    with labtool.open(tmp_path / "s.db", create=True) as store:
        store.import_files([FHWA])
        plain = store.report("20RAP", tmp_path / "plain.html", date=DATE)
        full = store.report("20RAP", tmp_path / "full.html", date=DATE, model_details=True)
    assert "Appendix: the model behind the predicted curve" in full.path.read_text(encoding="utf-8")
    assert "Appendix: the model behind the predicted curve" not in plain.path.read_text(encoding="utf-8")
