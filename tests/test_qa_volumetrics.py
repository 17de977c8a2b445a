"""QA regressions: volumetrics of specimens whose mix has no Gmm (no %Gmm curve)."""

from __future__ import annotations

import json
import math

import pytest

MIX_NO_GMM = """Mix ID,NOGMM
NMAS (mm),9.5
Pb (%),5.3
Gb,1.03
Gsb,2.65
Ndes,100
Sieve (mm),% passing
12.5,100
9.5,94.7
4.75,60
2.36,40
0.075,5
"""


def _log(specimen: str, mix: str, gmb: bool = True) -> str:
    lines = [f"Specimen ID,{specimen}", f"Mix ID,{mix}", "Mass (g),4858.3", "Diameter (mm),150"]
    lines += ["Gmb,2.370"] if gmb else []
    lines += ["", "Gyration,Height (mm)"]
    lines += [f"{n},{137.2 - 12 * math.log10(1 + n):.1f}" for n in range(0, 101)]
    return "\n".join(lines) + "\n"


def _store_without_gmm(run, tmp_path):
    (tmp_path / "mix.csv").write_text(MIX_NO_GMM)
    (tmp_path / "ng1.csv").write_text(_log("NG-1", "NOGMM"))
    (tmp_path / "ng2.csv").write_text(_log("NG-2", "NOGMM", gmb=False))
    run("import", tmp_path / "mix.csv", tmp_path / "ng1.csv", tmp_path / "ng2.csv")


def test_specimen_without_gmm_is_not_available_not_fail(run, tmp_path):
    _store_without_gmm(run, tmp_path)
    out = json.loads(run("volumetrics", "NG-1", "--json").stdout)
    reason = "not available: no %Gmm (specimen and mix have no Gmm)"
    for key in ("pct_gmm_nini", "pct_gmm_ndes", "pct_gmm_nmax", "n92", "k", "c1", "cdi", "tdi"):
        assert out[key] is None, key
        assert out["not_available"][key] == reason, key
    assert out["va"] is None
    checks = {c["name"]: c["pass"] for c in out["checks"]}
    # a %Gmm that does not exist is not checked, never a FAIL
    assert checks["pct_gmm_nini"] is None and checks["pct_gmm_ndes"] is None


@pytest.mark.filterwarnings("error::UserWarning")  # no empty legend on a plot without %Gmm curves
def test_mix_without_gmm_volumetrics_report_export(run, tmp_path):
    _store_without_gmm(run, tmp_path)
    out = json.loads(run("volumetrics", "NOGMM", "--json").stdout)
    assert out["pct_gmm_ndes"] is None and out["spread"]["pct_gmm_ndes"] is None
    r = run("report", "NOGMM", "-o", tmp_path / "ng.html", "--format", "html")
    assert "internal error" not in r.stderr
    assert (tmp_path / "ng.html").exists()
    run("report", "--specimen", "NG-2", "-o", tmp_path / "ng2.html", "--format", "html")
    run("export", "NOGMM", "-o", tmp_path / "ng.xlsx")
    assert (tmp_path / "ng.xlsx").exists()
