"""Gradation quantities (paper §2.2, docs/model.md), checked by hand on a small gradation."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from labtool.model import ModelInputError, ModelOptions, mix_inputs
from labtool.model import gradation as g
from labtool.records import Gradation, Mix
from test_model_mixes import TABLE1_PASSING, TABLE1_SIEVES_MM, table1_mix

SMALL_SIEVES = (4.75, 2.36, 1.18)
SMALL_PASSING = (100.0, 50.0, 20.0)


def test_size_groups_by_hand():
    groups = g.size_groups(SMALL_SIEVES, SMALL_PASSING)
    # 4.75-2.36: 50 %, 2.36-1.18: 30 %, pan 1.18-0.59 (half the finest sieve): 20 %
    assert_allclose(groups.psi, [0.5, 0.3, 0.2])
    assert_allclose(groups.lower_mm, [2.36, 1.18, 0.59])
    assert_allclose(groups.dbar_mm, [math.sqrt(4.75 * 2.36), math.sqrt(2.36 * 1.18),
                                     math.sqrt(1.18 * 0.59)])
    assert_allclose(groups.rbar_mm, groups.dbar_mm / 2)


def test_medians_by_hand():
    # Coarse fraction: 0 at 2.36 mm, 1 at 4.75 mm -> median at the log midpoint.
    assert_allclose(g.coarse_median_mm(SMALL_SIEVES, SMALL_PASSING), math.sqrt(4.75 * 2.36))
    # Fine fraction: 0 at 0.59, 20/50 = 0.4 at 1.18, 1 at 2.36 -> 1/6 of the way in log.
    assert_allclose(g.fine_median_mm(SMALL_SIEVES, SMALL_PASSING), 1.18 * 2 ** (1 / 6))
    # Whole gradation: 50 % passes exactly 2.36 mm -> r50 = 1.18 mm.
    assert_allclose(g.median_radius_mm(SMALL_SIEVES, SMALL_PASSING), 1.18)
    assert_allclose(g.median_radius_mm(SMALL_SIEVES, SMALL_PASSING, "linear"), 1.18)


def test_coating_thickness_by_hand():
    # Pb 5 %, Gsb 2.65, Gb 1.03, coarse share 0.5 of the aggregate:
    v_c = 0.95 * 0.5 / 2.65                 # 0.179245 per unit mix mass
    v_fam = 0.95 * 0.5 / 2.65 + 0.05 / 1.03  # 0.227789
    ratio = g.fam_to_coarse_volume_ratio(0.5, 5.0, 2.65, 1.03)
    assert_allclose(ratio, v_fam / v_c)
    assert_allclose(ratio, 1.270823, rtol=1e-6)
    d50c = math.sqrt(4.75 * 2.36)           # 3.348134 mm
    expected = 0.5 * 3.348134 * (2.270823 ** (1 / 3) - 1)  # 0.527157 mm
    assert_allclose(g.coating_thickness_mm(d50c, ratio), expected, rtol=1e-6)
    mix = Mix(id="small", gradation=Gradation(SMALL_SIEVES, SMALL_PASSING), pb_pct=5.0,
              gsb=2.65, gb=1.03, binder_viscosity_pa_s=0.25, binder_viscosity_defaulted=False)
    inputs = mix_inputs(mix)
    assert_allclose(inputs.delta_c_mm, expected, rtol=1e-6)
    assert_allclose(inputs.d50c_mm, d50c, rtol=1e-6)
    assert_allclose(inputs.d50f_mm, 1.18 * 2 ** (1 / 6))
    assert inputs.r50_source == "log_linear"


def test_table1_r50_by_standard_definitions():
    """Table 1's r50 (1.41/1.54/1.68) is not reproduced; these are ours (docs/model.md)."""
    got = {d: [g.median_radius_mm(TABLE1_SIEVES_MM, TABLE1_PASSING[n], d)
               for n in ("3N30", "3N50", "3N100")]
           for d in ("log_linear", "linear", "geometric_mean")}
    assert_allclose(got["log_linear"], [1.58, 1.69, 1.76], atol=0.005)
    assert_allclose(got["linear"], [1.68, 1.79, 1.86], atol=0.005)
    # Pan included (half the finest sieve); without the pan it gives 1.25/1.35/1.44 (docs/model.md).
    assert_allclose(got["geometric_mean"], [1.05, 1.14, 1.28], atol=0.005)


def test_r50_override_is_used_and_reported():
    inputs = mix_inputs(table1_mix("3N50", override_r50=True))
    assert inputs.r50_mm == 1.54 and inputs.r50_source == "override"
    assert inputs.as_dict()["r50_mm"]["source"] == "override"


@pytest.mark.parametrize("name", ["3N30", "3N50", "3N100"])
def test_weights_sum_to_one_including_pan(name):
    groups = g.size_groups(TABLE1_SIEVES_MM, TABLE1_PASSING[name])
    assert_allclose(groups.psi.sum(), 1.0, rtol=0, atol=1e-15)
    assert_allclose(groups.psi[-1], TABLE1_PASSING[name][-1] / 100)


def test_pan_lower_bound_barely_matters():
    mix = table1_mix("3N50")
    from labtool.model import predict_curve
    def curves(compaction):
        return {rule: predict_curve(mix, 300, ModelOptions(pan_lower=rule, compaction=compaction),
                                    phi0=0.81, phi0_source="test").phi
                for rule in ("half_finest", "quarter_finest", "tenth_finest")}

    # the additive reading: the pan enters Eqs. 7-8 only
    c = curves("additive")
    assert np.max(np.abs(c["quarter_finest"] - c["half_finest"])) < 2e-4
    assert np.max(np.abs(c["tenth_finest"] - c["half_finest"])) < 5e-4
    # the terminal reading: the pan is also a class of the packing model that sets phi_T; the
    # bound still moves phi by at most 0.1 / 0.2 %Gmm, under the replicate scatter (0.2-1.2)
    c = curves("terminal")
    assert np.max(np.abs(c["quarter_finest"] - c["half_finest"])) < 1.5e-3
    assert np.max(np.abs(c["tenth_finest"] - c["half_finest"])) < 2.5e-3


def test_missing_sieve_interpolates_236():
    # Drop the 2.36 mm sieve: the coarse/fine split is interpolated log-linearly.
    sieves = (12.5, 9.5, 6.3, 4.75, 1.18, 0.6, 0.3, 0.15, 0.075)
    passing = (100, 94.7, 72.2, 61.3, 24.9, 16.4, 9.9, 5.7, 4.3)
    share = g.passing_fraction_at(2.36, sieves, passing)
    expected = (24.9 + (61.3 - 24.9) * math.log(2.36 / 1.18) / math.log(4.75 / 1.18)) / 100
    assert_allclose(share, expected)
    inputs = mix_inputs(Mix(id="gap", gradation=Gradation(sieves, passing)))
    assert 2.36 < inputs.d50c_mm < 12.5 and 0.0375 < inputs.d50f_mm < 2.36


def test_top_sieve_below_100_is_closed_with_a_warning():
    d, p, warnings = g.checked_gradation((9.5, 4.75, 2.36, 0.075), (95, 60, 40, 5), "mix X")
    assert d[0] == 12.5 and p[0] == 100
    assert "retained on the coarsest sieve 9.5 mm" in warnings[0]


@pytest.mark.parametrize("sieves, passing, fragment", [
    ((4.75, 2.36, 1.18), (100, 60, 70), "passes more on the 1.18 mm sieve"),
    ((4.75, 4.75, 1.18), (100, 60, 50), "strictly decreasing"),
    ((4.75, 2.36), (100, 120), "outside 0-100"),
    ((), (), "no sieves"),
])
def test_bad_gradations_name_the_sieve(sieves, passing, fragment):
    with pytest.raises(ModelInputError, match=fragment):
        mix_inputs(Mix(id="bad", gradation=Gradation(sieves, passing)))


@pytest.mark.parametrize("passing, fragment", [
    ((100, 100, 100, 100, 100, 100, 100, 100, 100, 100), "no material coarser than 2.36 mm"),
    ((100, 90, 70, 50, 0, 0, 0, 0, 0, 0), "no material finer than 2.36 mm"),
    ((100, 100, 100, 100, 100, 80, 50, 30, 10, 5), "no material coarser than 2.36 mm"),
])
def test_all_fine_all_coarse_all_passing_are_refused(passing, fragment):
    mix = Mix(id="3N50", gradation=Gradation(TABLE1_SIEVES_MM, passing))
    with pytest.raises(ModelInputError, match=f"mix 3N50: gradation has {fragment}"):
        mix_inputs(mix)


def test_no_gradation_is_refused():
    with pytest.raises(ModelInputError, match="mix M: no gradation"):
        mix_inputs(Mix(id="M"))
