"""Hand-worked examples for every volumetric relation (arithmetic written out)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from labtool.records import Gradation
from labtool.volumetrics import formulas as f

# One mix used throughout: Gmm 2.500, Pb 5.0 %, Gb 1.030, Gsb 2.650, P0.075 4.5 %,
# a specimen at Gmb 2.400.  Ps = 100 - 5.0 = 95.0.


def test_effective_gravity():
    # Gse = Ps / (100/Gmm - Pb/Gb) = 95.0 / (40.0 - 4.854369) = 95.0 / 35.145631 = 2.703039
    assert_allclose(f.effective_gravity(2.500, 5.0, 1.030), 95.0 / (40.0 - 5.0 / 1.030))
    assert_allclose(f.effective_gravity(2.500, 5.0, 1.030), 2.703039, atol=1e-6)


def test_gmm_at_binder_content():
    gse = 95.0 / (40.0 - 5.0 / 1.030)
    # at Pb 5.5: Gmm = 100 / (94.5/2.703039 + 5.5/1.030) = 100 / (34.960647 + 5.339806)
    #          = 100 / 40.300453 = 2.481361
    assert_allclose(f.gmm_at_binder_content(5.5, gse, 1.030), 2.481361, atol=1e-6)
    # at the Rice test's own Pb it gives the Rice Gmm back
    assert_allclose(f.gmm_at_binder_content(5.0, gse, 1.030), 2.500, rtol=1e-12)


@given(gmm=st.floats(2.2, 2.8), pb=st.floats(3.0, 8.0), gb=st.floats(1.0, 1.06))
def test_gse_and_gmm_at_pb_are_inverses(gmm, pb, gb):
    assert_allclose(f.gmm_at_binder_content(pb, f.effective_gravity(gmm, pb, gb), gb), gmm,
                    rtol=1e-10)


def test_absorbed_and_effective_binder():
    # Pba = 100·Gb·(Gse - Gsb)/(Gse·Gsb) = 100·1.030·(2.703 - 2.650)/(2.703·2.650)
    #     = 5.459 / 7.16295 = 0.762116 % by aggregate mass
    pba = f.absorbed_binder_pct(2.703, 2.650, 1.030)
    assert_allclose(pba, 5.459 / 7.16295, rtol=1e-9)
    assert_allclose(pba, 0.762116, atol=1e-6)
    # Pbe = Pb - Pba·Ps/100 = 5.0 - 0.762116·0.95 = 5.0 - 0.724010 = 4.275990
    assert_allclose(f.effective_binder_pct(5.0, pba), 4.275990, atol=1e-6)


def test_air_voids_vma_vfa():
    # Va = 100·(2.500 - 2.400)/2.500 = 10.0/2.5 = 4.0
    assert_allclose(f.air_voids_pct(2.500, 2.400), 4.0)
    # VMA = 100 - Gmb·Ps/Gsb = 100 - 2.400·95.0/2.650 = 100 - 86.037736 = 13.962264
    assert_allclose(f.vma_pct(2.400, 2.650, 5.0), 13.962264, atol=1e-6)
    # VFA = 100·(VMA - Va)/VMA = 100·(13.962264 - 4.0)/13.962264 = 71.351351
    assert_allclose(f.vfa_pct(13.962264, 4.0), 71.351351, atol=1e-5)


def test_dust_proportion():
    # DP = P0.075/Pbe = 4.5 / 4.275990 = 1.052388
    assert_allclose(f.dust_proportion(4.5, 4.275990), 1.052388, atol=1e-6)


def test_gmb_from_pct_gmm():
    # Gmb = Gmm·%Gmm/100 = 2.500·96.0/100 = 2.400
    assert_allclose(f.gmb_from_pct_gmm(2.500, 96.0), 2.400)


SIEVES = (25.0, 19.0, 12.5, 9.5, 4.75, 2.36, 0.075)


@pytest.mark.parametrize(
    "passing, nmas",
    [
        # 9.5 mm is the first sieve retaining more than 10 % (100 - 85 = 15): one larger, 12.5
        ((100, 100, 95, 85, 55, 35, 5), 12.5),
        # 12.5 mm retains exactly 10 %, which is not "more than": 9.5 retains 25 -> NMAS 12.5
        ((100, 100, 90, 75, 50, 30, 5), 12.5),
        # 19 mm retains 12 % -> NMAS 25
        ((100, 88, 70, 60, 40, 25, 4), 25.0),
    ],
)
def test_nmas_from_gradation(passing, nmas):
    assert f.nmas_mm(Gradation(SIEVES, passing)) == nmas


def test_nmas_undefined_when_top_sieve_retains_or_nothing_does():
    # the coarsest sieve already retains 20 %: there is no larger sieve to name
    assert f.nmas_mm(Gradation(SIEVES, (80, 70, 60, 50, 40, 30, 5))) is None
    # no sieve retains more than 10 %
    assert f.nmas_mm(Gradation((4.75, 2.36), (100, 95))) is None


def test_passing_at():
    g = Gradation(SIEVES, (100, 100, 95, 85, 55, 35, 5))
    assert f.passing_at(g, 0.075) == 5.0
    assert f.passing_at(g, 0.15) is None
