"""Sheets a lab signs and sends: the client pages speak plain words (the model's inputs and
readings only in the appendix of --model-details), each warning once, and a sheet process
that loads only what a sheet uses."""

from __future__ import annotations

import io
import math
import subprocess
import sys

import pytest
from pypdf import PdfReader

from conftest import FHWA, ROOT, SAMPLE
from labtool.store.db import connect
from labtool.store.imports import import_files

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
def demo_db(tmp_path_factory):
    """The demo's store: the paper mixes, the trial series and FHWA, calibrated on the real
    curves as scripts/demo.sh does; and a plant's production mix."""
    from labtool.calibration import calibrate

    sys.path.insert(0, str(ROOT / "scripts"))
    from make_production_logs import write_production_logs

    folder = tmp_path_factory.mktemp("demo")
    logs = write_production_logs(folder / "plant", 16, seed=3, per_day=4, scatter=0.4)
    db = folder / "demo.db"
    conn = connect(db)
    import_files(conn, sorted((SAMPLE / "paper-3N").iterdir()) + [SAMPLE / "design-3N50" / "trials.xlsx", FHWA])
    import_files(conn, [folder / "plant" / "mix.csv", folder / "plant" / "rice.csv", *logs])
    assert calibrate(conn, mix_ids=("20RAP", "40RAP-B", "40RAP-P")).activated
    conn.close()
    return db


def _sheets(db, model_details: bool) -> dict[str, tuple[str, object]]:
    """(PDF text, sheet) of a mix sheet (real and synthetic), a design, a single-specimen and a
    production sheet."""
    from make_production_logs import MIX_ID

    from labtool.report.design_sheet import design_sheet
    from labtool.report.render import render_pdf
    from labtool.report.sheet import mix_sheet, specimen_sheet

    conn = connect(db)
    try:
        sheets = {"20RAP": mix_sheet(conn, "20RAP", date=DATE), "3N50": mix_sheet(conn, "3N50", date=DATE),
                  "design 3N50D": design_sheet(conn, "3N50D", date=DATE),
                  "specimen 3N50-2": specimen_sheet(conn, "3N50-2", date=DATE),
                  "production": mix_sheet(conn, MIX_ID, criteria="dot-production", date=DATE)}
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
    for word in ("d50c", "r50", "δc", "τrp", "φ0", "Student's t", "Model inputs", "Technical notes"):
        assert word in flat, word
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
