"""The FHWA PITC workbook: recompute what its JMF sheet allows from the other sheets.

Read straight from the sheets with python-calamine (the importer labtool.importers.fhwa is
another module's job). What the data allow, and what it does not:

- Gse from Gmm and Pb: the sheet gives no binder gravity; Gb = 1.03 is assumed (a common
  PG binder value). Checked for every mix, as designed and as built.
- Va at Ndes = 50: 100 - mean %Gmm(50) of the three replicate curves, against the JMF's
  as-built Va (the as-designed Va belongs to the design specimens, not these curves).
- Gsb is not in the workbook, so VMA, Pba, Pbe and the dust proportion cannot be computed
  from first principles: labtool must say "not available" for them. Gsb can be
  back-computed from the JMF's own Va and VMA (Gsb = Gmb·Ps/(100 - VMA) with
  Gmb = Gmm·(1 - Va/100)); with it, the as-built dust-to-binder ratio is recomputed from the
  as-produced P0.075. That is a consistency check of the sheet, not an independent one.
- NMAS by the 10 % retained rule on the as-produced gradations, against the JMF's 12.5 mm.
"""

from pathlib import Path

import numpy as np
import pytest
from python_calamine import CalamineWorkbook

from labtool.records import Gradation, Mix, SpecimenCurve
from labtool.volumetrics import formulas as f
from labtool.volumetrics import mix_volumetrics

DATA = Path(__file__).resolve().parents[1] / "sample_data" / "fhwa-pitc" / "Data.xlsx"
GB_ASSUMED = 1.03
MIXES = ("40RAP-B", "40RAP-P", "20RAP")  # order of the JMF and curve column groups


@pytest.fixture(scope="module")
def sheets():
    wb = CalamineWorkbook.from_path(str(DATA))
    return {name: wb.get_sheet_by_name(name).to_python()
            for name in ("JMF", "Compaction Curves", "Gradation Curves")}


@pytest.fixture(scope="module")
def jmf(sheets):
    """{mix: {"design": {param: value}, "built": {...}}}; columns B.. in pairs per mix."""
    rows = {str(r[0]).strip(): r for r in sheets["JMF"][2:]}
    out = {}
    for i, mix in enumerate(MIXES):
        col = 1 + 2 * i
        out[mix] = {kind: {p: rows[p][col + k] for p in rows}
                    for k, kind in enumerate(("design", "built"))}
    return out


@pytest.fixture(scope="module")
def curves(sheets):
    """{mix: [SpecimenCurve x 3]}: two header rows, then N = 0..50; 3 reps per mix."""
    body = sheets["Compaction Curves"][2:]
    n = np.array([r[0] for r in body], dtype=float)
    return {mix: [SpecimenCurve(id=f"{mix}-rep{rep + 1}", mix_id=mix, gyration=n,
                                pct_gmm=np.array([r[1 + 3 * i + rep] for r in body], float))
                  for rep in range(3)]
            for i, mix in enumerate(MIXES)}


@pytest.fixture(scope="module")
def gradations(sheets):
    """As-produced gradations (columns C..E) and the target (F); the Pan row is left out."""
    body = [r for r in sheets["Gradation Curves"][2:] if r[1] != ""]
    sieves = tuple(float(r[1]) for r in body)
    cols = dict(zip(MIXES + ("target",), (2, 3, 4, 5)))
    return {name: Gradation(sieves, tuple(float(r[c]) for r in body))
            for name, c in cols.items()}


def test_gse_from_gmm_and_pb(jmf):
    # Gse = (100 - Pb)/(100/Gmm - Pb/1.03). E.g. 40RAP-B as designed:
    # 94.2/(100/2.696 - 5.8/1.03) = 94.2/(37.0920 - 5.6311) = 94.2/31.4609 = 2.9942 (sheet 2.994)
    for mix, kind, tol in [("40RAP-B", "design", 3e-4), ("40RAP-B", "built", 1e-4),
                           ("20RAP", "design", 3e-4), ("20RAP", "built", 1e-4)]:
        v = jmf[mix][kind]
        assert f.effective_gravity(v["Gmm"], v["Pb (%)"], GB_ASSUMED) == \
            pytest.approx(v["Gse"], abs=tol), (mix, kind)
    # 40RAP-P does not reproduce: as designed the sheet repeats Gse 2.994 although its design
    # Gmm is 2.699 (-> 2.9981); as built it gives 2.9196 where Gmm 2.6213 and Pb 5.985 give
    # 2.9073 with Gb 1.03 (Gb 1.006 would match, or the sheet averaged per-sample Gse values
    # while Gmm and Pb are means). The data cannot say which: recorded, not asserted equal.
    p = jmf["40RAP-P"]
    assert f.effective_gravity(p["design"]["Gmm"], 5.8, GB_ASSUMED) == pytest.approx(2.9981, abs=1e-4)
    assert f.effective_gravity(p["built"]["Gmm"], p["built"]["Pb (%)"], GB_ASSUMED) == \
        pytest.approx(2.9073, abs=1e-4)


def test_as_built_va_from_the_curves(jmf, curves):
    # Va(50) = 100 - mean %Gmm(50): 40RAP-B 100 - (98.54 + 99.32 + 99.25)/3 = 0.963 (sheet 1.0)
    # 40RAP-P 100 - (99.43 + 99.89 + 99.70)/3 = 0.327 (0.3); 20RAP 100 - (96.53 + 96.36 +
    # 96.71)/3 = 3.467 (3.5). The sheet rounds Va to 0.1, so agreement within 0.05 is all
    # that can be asked.
    for mix in MIXES:
        v = jmf[mix]["built"]
        m = Mix(id=mix, gmm=v["Gmm"], pb_pct=v["Pb (%)"], gse=v["Gse"], ndes=50, nmas_mm=12.5)
        r = mix_volumetrics(m, curves[mix])
        assert r["ndes"] == 50 and r["nini"] == 6 and r["nmax"] == 75
        assert r["va"] == pytest.approx(v["Va at Ndes (%)"], abs=0.05), mix
        assert r["spread"]["va"]["n"] == 3
        # no Gsb in the workbook: VMA, VFA, Pba, Pbe and DP are "not available", never 0
        for key in ("vma", "vfa", "pba", "pbe", "dp"):
            assert r[key] is None and r["not_available"][key].startswith("not available")
        assert r["not_available"]["vma"] == "not available: mix has no Gsb"
        # Ndes specimens stop at 50 < Nmax 75
        assert r["pct_gmm_nmax"] is None


def test_as_built_dust_to_binder_with_back_computed_gsb(jmf, gradations, curves):
    # 40RAP-B as built: Gmb = 2.66267·(1 - 0.010) = 2.63640; Gsb = 2.63640·94.447/(100 - 14.619)
    # = 2.91594; Pba = 103·(2.93639 - 2.91594)/(2.93639·2.91594) = 0.2460;
    # Pbe = 5.5533 - 0.2460·0.94447 = 5.3210; DP = 7.0667/5.3210 = 1.3281 (sheet 1.3271).
    # 40RAP-P inherits the Gse mismatch above, hence its wider tolerance.
    for mix, tol in (("40RAP-B", 0.002), ("20RAP", 0.005), ("40RAP-P", 0.03)):
        v = jmf[mix]["built"]
        gmb = v["Gmm"] * (1 - v["Va at Ndes (%)"] / 100)
        gsb = gmb * (100 - v["Pb (%)"]) / (100 - v["VMA (%)"])
        m = Mix(id=mix, gmm=v["Gmm"], pb_pct=v["Pb (%)"], gse=v["Gse"], gb=GB_ASSUMED,
                gsb=gsb, ndes=50, nmas_mm=12.5, gradation=gradations[mix])
        r = mix_volumetrics(m, curves[mix])
        assert r["dp"] == pytest.approx(v["Dust to Binder Ratio"], abs=tol), mix
        # VMA from the curves' Gmm·%Gmm(50)/100 with that Gsb is close to the sheet's, off by
        # about the Va difference (circular: Gsb came from the sheet's VMA)
        assert r["vma"] == pytest.approx(v["VMA (%)"], abs=0.1), mix
    # The as-designed ratios (1.3, 1.3, 1.2) cannot be reproduced: with the back-computed
    # design Gsb and the target P0.075 of 7.8 they come out 1.46, 1.45, 1.40; the design
    # P0.075 behind them is not in the workbook.


def test_nmas_rule_against_the_jmf(gradations):
    # JMF: 12.5 mm for all three. 40RAP-B: 9.5 mm passes 88.1 (retains 11.9 > 10) -> 12.5 mm.
    # 40RAP-P (92.1), 20RAP (91.2) and the target (91.0) pass more than 90 % at 9.5 mm, so
    # 4.75 mm is the first sieve retaining over 10 % and the rule gives 9.5 mm. labtool uses
    # the mix's stated NMAS when it has one, and notes the disagreement.
    assert f.nmas_mm(gradations["40RAP-B"]) == 12.5
    for name in ("40RAP-P", "20RAP", "target"):
        assert f.nmas_mm(gradations[name]) == 9.5
    assert f.passing_at(gradations["40RAP-B"], 0.075) == pytest.approx(7.0667, abs=1e-4)


def test_indices_on_real_curves(curves):
    m = Mix(id="20RAP", ndes=50)
    r = mix_volumetrics(m, curves["20RAP"])
    # 20RAP Rep 1 passes 92 between N = 17 (91.84) and 18 (92.07):
    # 17 + (92 - 91.84)/(92.07 - 91.84) = 17.696
    assert r["specimens"][0]["n92"] == pytest.approx(17 + 0.16 / 0.23, abs=1e-9)
    # none of the 20RAP replicates reaches 98 by N = 50: TDI is extrapolated and flagged
    assert r["n98"] is None and r["tdi_extrapolated"] is True
    assert all(s["tdi_detail"]["extrapolated"] for s in r["specimens"])
    # a log-linear fit over N = 1..50 describes these curves well (r2 > 0.98)
    assert all(s["fit"]["r2"] > 0.98 and s["fit"]["n_to"] == 50 for s in r["specimens"])
    assert 8 < r["k"] < 12
    # 40RAP-P reaches 92 %Gmm before N = 8 in every replicate: CDI is 0 with a note
    p = mix_volumetrics(Mix(id="40RAP-P", ndes=50), curves["40RAP-P"])
    assert p["cdi"] == 0.0
    assert all("before N = 8" in s["cdi_detail"]["note"] for s in p["specimens"])
