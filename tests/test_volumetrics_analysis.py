"""specimen_volumetrics / mix_volumetrics on a hand-built mix, and the edge cases."""

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from labtool.records import Gradation, Mix, SpecimenCurve
from labtool.volumetrics import load_criteria, mix_volumetrics, specimen_volumetrics

REQUIRED_KEYS = {"pct_gmm_nini", "pct_gmm_ndes", "pct_gmm_nmax", "va", "vma", "vfa", "dp",
                 "n89", "n92", "n96", "n98", "k", "c1", "cdi", "tdi", "locking_point",
                 "checks", "gse", "pba", "pbe", "nini", "ndes", "nmax", "levels_source",
                 "not_available"}

# Mix of test_volumetrics_formulas: Gmm 2.500, Pb 5.0, Gb 1.030, Gsb 2.650, P0.075 4.5,
# NMAS 12.5 from the gradation, 1 M ESALs -> Nini 7 / Ndes 75 / Nmax 115.
GRADATION = Gradation((19.0, 12.5, 9.5, 4.75, 2.36, 0.075), (100, 95, 85, 55, 35, 4.5))
MIX = Mix(id="M1", gradation=GRADATION, pb_pct=5.0, gb=1.030, gsb=2.650, gmm=2.500,
          traffic_mesal=1.0)

# A curve exactly log-linear: G = C1 + 9·log10 N with C1 chosen so that G(75) = 96.0:
# C1 = 96.0 - 9·log10 75 = 96.0 - 9·1.8750613 = 79.124448.  Recorded N = 0..115 (N = 0 at 75 %).
K = 9.0
C1 = 96.0 - K * np.log10(75)
N_ALL = np.arange(0, 116)
G_ALL = np.where(N_ALL > 0, C1 + K * np.log10(np.maximum(N_ALL, 1)), 75.0)


def curve(n=N_ALL, g=G_ALL, cid="S1", mix_id="M1", **kw):
    return SpecimenCurve(id=cid, mix_id=mix_id, gyration=np.asarray(n, float),
                         pct_gmm=np.asarray(g, float), gmm=2.500, **kw)


def by_name(checks):
    return {c["name"]: c for c in checks}


def test_specimen_hand_worked():
    r = specimen_volumetrics(curve(), MIX, load_criteria())
    assert REQUIRED_KEYS <= set(r)
    assert (r["nini"], r["ndes"], r["nmax"]) == (7, 75, 115)
    # %Gmm(7) = 79.124448 + 9·0.845098 = 86.730330
    # %Gmm(115) = 79.124448 + 9·2.060698 = 97.670729
    assert_allclose([r["pct_gmm_nini"], r["pct_gmm_ndes"], r["pct_gmm_nmax"]],
                    [86.730330, 96.0, 97.670729], atol=1e-6)
    # Gmb(Ndes) = 2.500·96.0/100 = 2.400; Va = 100 - 96.0 = 4.0
    # VMA = 100 - 2.400·95/2.650 = 13.962264; VFA = 100·(13.962264 - 4)/13.962264 = 71.3514
    assert_allclose([r["gmb_ndes"], r["va"], r["vma"], r["vfa"]],
                    [2.400, 4.0, 13.962264, 71.351351], atol=1e-6)
    # Gse = 95/(40 - 5/1.03) = 2.7030387
    # Pba = 100·1.03·(2.7030387 - 2.65)/(2.7030387·2.65) = 5.462986/7.163053 = 0.762661
    # Pbe = 5.0 - 0.762661·0.95 = 5.0 - 0.724528 = 4.275472; DP = 4.5/4.275472 = 1.052515
    assert r["gse_source"] == "computed from Gmm, Pb and Gb"
    assert_allclose([r["gse"], r["pba"], r["pbe"], r["dp"]],
                    [2.703039, 0.762661, 4.275472, 1.052515], atol=1e-6)
    assert r["nmas_mm"] == 12.5 and r["nmas_source"].startswith("gradation")
    # exact log curve: k = 9, C1 = 79.124448 over N = 1..75; N92 = 10^((92 - C1)/9) = 10^1.430617 = 26.95
    assert_allclose([r["k"], r["c1"]], [K, C1], atol=1e-9)
    assert (r["fit"]["n_from"], r["fit"]["n_to"]) == (1.0, 75.0)
    assert_allclose(r["n92"], 10 ** ((92 - C1) / K), rtol=1e-3)
    assert r["n98"] is None and "never reaches 98" in r["not_available"]["n98"]
    assert r["tdi_extrapolated"] is True and r["tdi"] > 0
    assert r["locking_point"] is None
    assert r["not_available"]["locking_point"] == "not available: curve has no heights"

    checks = by_name(r["checks"])
    assert checks["pct_gmm_nini"]["pass"] is True and checks["pct_gmm_nini"]["max"] == 90.5
    assert checks["pct_gmm_ndes"]["pass"] is True
    assert checks["pct_gmm_nmax"]["pass"] is True
    # VMA 13.96 < 14.0 for 12.5 mm NMAS: fails (compared unrounded)
    assert checks["vma"]["pass"] is False and checks["vma"]["min"] == 14.0
    assert checks["vfa"]["pass"] is True and (checks["vfa"]["min"], checks["vfa"]["max"]) == (65, 78)
    assert checks["dp"]["pass"] is True
    json.dumps(r, allow_nan=False)


def test_ndes_override_moves_levels_and_va():
    r = specimen_volumetrics(curve(), MIX, None, ndes=100)
    assert (r["nini"], r["ndes"], r["nmax"]) == (8, 100, 160)
    assert r["levels_source"].startswith("Ndes 100 given as override")
    # %Gmm(100) = 79.124448 + 9·2 = 97.124448 -> Va = 2.875552
    assert_allclose(r["va"], 100 - (C1 + 18.0), atol=1e-9)
    assert r["pct_gmm_nmax"] is None
    assert r["not_available"]["pct_gmm_nmax"] == \
        "not available: curve ends at N = 115, before Nmax = 160"
    assert by_name(r["checks"])["pct_gmm_nmax"]["pass"] is None


def test_curve_never_reaching_92():
    n = np.arange(0, 76)
    g = np.where(n > 0, 80.0 + 5.0 * np.log10(np.maximum(n, 1)), 75.0)  # ends at 89.4
    r = specimen_volumetrics(curve(n, g), MIX)
    assert r["n89"] is not None
    for key in ("n92", "n96", "n98", "cdi", "tdi"):
        assert r[key] is None
        assert "never reaches" in r["not_available"][key]
    assert r["va"] == pytest.approx(100 - g[-1])


def test_log_without_n0():
    with_0 = specimen_volumetrics(curve(), MIX)
    without = specimen_volumetrics(curve(N_ALL[1:], G_ALL[1:]), MIX)
    for key in ("pct_gmm_nini", "pct_gmm_ndes", "va", "vma", "n92", "k", "c1", "cdi", "tdi"):
        assert without[key] == pytest.approx(with_0[key])


def test_log_starting_after_nini():
    r = specimen_volumetrics(curve(N_ALL[10:], G_ALL[10:]), MIX)
    assert r["pct_gmm_nini"] is None
    assert r["not_available"]["pct_gmm_nini"] == \
        "not available: curve starts at N = 10, after Nini = 7"


def test_mix_without_gsb_reports_vma_not_available_never_zero():
    no_gsb = Mix(id="M1", gradation=GRADATION, pb_pct=5.0, gb=1.030, gmm=2.500,
                 traffic_mesal=1.0)
    r = specimen_volumetrics(curve(), no_gsb)
    assert r["vma"] is None and r["vfa"] is None and r["pba"] is None and r["dp"] is None
    assert r["not_available"]["vma"] == "not available: mix has no Gsb"
    assert r["not_available"]["vfa"] == "not available: needs VMA (mix has no Gsb)"
    assert r["not_available"]["dp"] == "not available: needs Pbe (needs Pba (mix has no Gsb))"
    vma = by_name(r["checks"])["vma"]
    assert vma["value"] is None and vma["pass"] is None and "Gsb" in vma["reason"]
    assert r["va"] == pytest.approx(4.0)  # Va needs no Gsb
    m = mix_volumetrics(no_gsb, [curve()])
    assert m["vma"] is None and m["not_available"]["vma"] == "not available: mix has no Gsb"


def test_mix_without_ndes_or_traffic():
    bare = Mix(id="M1", pb_pct=5.0, gsb=2.650, gmm=2.500, gb=1.03)
    r = specimen_volumetrics(curve(), bare)
    assert r["ndes"] is None and r["va"] is None
    assert "give --ndes" in r["not_available"]["pct_gmm_ndes"]
    assert r["fit"]["n_to"] == 115.0  # fitted over every record with N >= 1, and said so
    assert any("Ndes not known" in note for note in r["notes"])


def test_locking_point_from_heights():
    n = np.arange(1, 11)
    h = np.array([115.0, 114.0, 113.5, 113.2, 113.2, 113.0, 113.0, 112.9, 112.9, 112.9])
    g = 100 * 2.4 * h[-1] / (2.5 * h)  # %Gmm from heights, Gmb 2.4 at the end
    r = specimen_volumetrics(curve(n, g, height_mm=h), MIX, ndes=10 ** 2)
    assert r["locking_point"] == 8.0
    assert r["locking_detail"]["rule"] == "2-2-3"
    r33 = specimen_volumetrics(curve(n, g, height_mm=h), MIX, locking_rule="3-3")
    assert r33["locking_point"] is None and r33["locking_detail"]["rule"] == "3-3"


def test_mix_mean_and_spread_of_replicates():
    # three replicates shifted by -0.5, 0, +0.5 %Gmm: mean Va = 4.0, range 1.0,
    # sd = sqrt((0.25 + 0 + 0.25)/2) = 0.5
    curves = [curve(g=G_ALL + d, cid=f"S{i}") for i, d in enumerate((-0.5, 0.0, 0.5))]
    m = mix_volumetrics(MIX, curves)
    assert m["n_specimens"] == 3 and m["specimen_ids"] == ["S0", "S1", "S2"]
    assert m["va"] == pytest.approx(4.0)
    assert m["spread"]["va"]["range"] == pytest.approx(1.0)
    assert m["spread"]["va"]["sd"] == pytest.approx(0.5)
    assert REQUIRED_KEYS <= set(m) and len(m["specimens"]) == 3
    assert by_name(m["checks"])["pct_gmm_ndes"]["value"] == pytest.approx(96.0)
    json.dumps(m, allow_nan=False)


def test_mix_mean_is_none_when_a_replicate_lacks_the_value():
    low = G_ALL - 6.0  # never reaches 92 within 115 gyrations (ends at 91.67)
    m = mix_volumetrics(MIX, [curve(cid="A"), curve(g=low, cid="B")])
    assert m["n92"] is None and m["spread"]["n92"]["n"] == 1
    assert m["not_available"]["n92"].startswith("not available for 1 of 2 specimens (B)")


def test_single_specimen_mix():
    m = mix_volumetrics(MIX, [curve()])
    assert m["va"] == pytest.approx(4.0)
    assert m["spread"]["va"] == {"n": 1, "min": m["va"], "max": m["va"], "range": 0.0,
                                 "sd": None}


def test_mix_refuses_other_mixes_specimens():
    with pytest.raises(ValueError, match="do not belong to mix M1"):
        mix_volumetrics(MIX, [curve(mix_id="other")])


def test_mix_pct_gmm_nmax_from_the_nmax_specimens_only():
    # two Ndes specimens stop at N = 75; one Nmax specimen runs to 115 (97.670729 at Nmax)
    short = [curve(N_ALL[:76], G_ALL[:76], cid=c) for c in ("D1", "D2")]
    m = mix_volumetrics(MIX, short + [curve(cid="X1")])
    assert m["pct_gmm_nmax"] == pytest.approx(97.670729, abs=1e-6)
    assert any("1 of 3 specimens whose log reaches Nmax (X1)" in n for n in m["notes"])
    assert by_name(m["checks"])["pct_gmm_nmax"]["pass"] is True
