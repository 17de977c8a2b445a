"""Eqs. 7-10 and the public API: Table 1, xi, Eq. 8 weights, no clipping, options, extremes."""

import csv
import io
import json

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from labtool.model import (CSV_COLUMNS, DEFAULT_PHI0, ModelInputError, ModelOptions, combine,
                           mix_inputs, model_terms, parse_option_assignments, predict_curve,
                           tau_rp_curve, voids_bound, voids_bound_slope, xi)
from labtool.model.params import TABLE1_PARABOLA
from labtool.model.rearrangement import rearrangement_group, rearrangement_total
from labtool.records import Gradation, Mix
from test_model_mixes import TABLE1_R50_MM, TABLE1_SIEVES_MM, TABLE1_TAU_RP, table1_mix


ADDITIVE = ModelOptions(compaction="additive")
"""Most tests here check the paper's additive Eq. 10; the terminal reading (the default) has
its own in tests/test_model_terminal.py."""


def predict(mix, gyrations=300, options=ADDITIVE, phi0=0.81):
    return predict_curve(mix, gyrations, options, phi0=phi0, phi0_source="test")


@pytest.mark.parametrize("name", ["3N30", "3N50", "3N100"])
def test_table1_tau_rp(name):
    assert abs(tau_rp_curve(TABLE1_R50_MM[name], TABLE1_PARABOLA) - TABLE1_TAU_RP[name]) <= 0.05
    pred = predict(table1_mix(name, override_r50=True))
    assert abs(pred.inputs["tau_rp"]["value"] - TABLE1_TAU_RP[name]) <= 0.05
    assert pred.inputs["tau_rp"]["source"] == "tau_rp(r50) curve"
    assert not any("outside the r50 range" in w for w in pred.warnings)


def test_r50_outside_calibration_range_warns():
    pred = predict(table1_mix("3N100"))  # log-linear r50 = 1.76 mm
    assert any("outside the r50 range 1.41-1.68 mm" in w for w in pred.warnings)


def test_xi_limits():
    assert xi(0, 25.0) == 0.5
    assert_allclose(xi(1e12, 25.0), 1.5)
    assert xi(25.0, 25.0) == 1.0
    # broadcasting over trial tau_rp for calibration
    assert xi(np.arange(5), np.array([[10.0], [20.0]])).shape == (2, 5)


def test_eq7_endpoints():
    assert rearrangement_group(0.0) == 0.0
    assert_allclose(rearrangement_group(1e300), 0.052 * (1 - 1 / (1 + 0.17 * np.log1p(1e300))))
    t_star = np.array([1.0, 1e3, 1e6])
    literal = 0.052 - 0.052 / (1 + 0.17 * np.log(1 + t_star / 1.0))
    assert_allclose(rearrangement_group(t_star), literal, rtol=1e-12)


def test_eq8_weights_sum_to_one_with_pan():
    inputs = mix_inputs(table1_mix("3N50"))
    assert_allclose(inputs.groups.psi.sum(), 1.0, atol=1e-15)
    # With Eq. 7 replaced by a constant per group (huge t*), Eq. 8 returns that constant.
    total = rearrangement_total(np.array([1e200]), inputs.groups, tau=1.0)
    assert_allclose(total, rearrangement_group(1e200 * np.sqrt(9.81 / 1e-3)), rtol=1e-2)
    assert_allclose(inputs.groups.psi[-1], 0.043)


UNBOUNDED = ModelOptions(voids_bound="none", compaction="additive")


def test_phi_is_sum_of_parts_and_monotone():
    pred = predict(table1_mix("3N50"), options=UNBOUNDED)
    assert_allclose(pred.phi, pred.phi_vp + pred.xi * pred.dphi_rp, rtol=1e-15)
    assert_allclose(pred.pct_gmm, 100 * pred.phi)
    for arr in (pred.phi_vp, pred.dphi_rp, pred.xi, pred.phi):
        assert np.all(np.diff(arr) > 0)


def test_voids_bound_closed_form():
    # phi = 1 - w·ln(1 + exp((1 - phi_u)/w)), w = 0.01, by hand:
    # phi_u = 1.00 -> 1 - 0.01·ln 2 = 0.9930685; 0.99 -> 1 - 0.01·ln(1 + e) = 0.9868674;
    # 0.80 -> 0.80 - 0.01·ln(1 + e^-20) = 0.80 - 2.06e-11; 1.10 -> 1 - 0.01·ln(1 + e^-10).
    opts = ModelOptions()
    got = voids_bound(np.array([1.0, 0.99, 0.80, 1.10]), opts)
    assert_allclose(got, [0.99306853, 0.98686738, 0.80 - 2.0612e-11, 1 - 4.53989e-7],
                    rtol=0, atol=1e-8)
    assert abs(got[2] - 0.80) < 1e-10
    # Its slope is the logistic function of (1 - phi_u)/w: 0.5 at phi_u = 1.
    assert_allclose(voids_bound_slope(np.array([1.0, 0.99]), opts), [0.5, 1 / (1 + np.exp(-1))])
    h = 1e-7
    assert_allclose((voids_bound(0.995 + h, opts) - voids_bound(0.995 - h, opts)) / (2 * h),
                    voids_bound_slope(0.995, opts), rtol=1e-6)
    assert_allclose(voids_bound(np.array([1.3, 0.9]), UNBOUNDED), [1.3, 0.9], rtol=0)


def test_default_curve_is_bounded_sum_of_parts():
    pred = predict(table1_mix("3N50"))
    total = pred.phi_vp + pred.xi * pred.dphi_rp
    assert_allclose(pred.phi, voids_bound(total, ModelOptions()), rtol=1e-15)
    assert np.all(pred.phi < 1.0) and np.all(np.diff(pred.phi) > 0)
    # Far below phi = 1 the bound changes nothing that shows: N = 1 (phi_u about 0.85).
    assert abs(pred.phi[0] - total[0]) < 1e-6


def test_eq10_not_clipped_when_unbounded():
    pred = predict(table1_mix("3N30"), 1000, phi0=0.85, options=UNBOUNDED)
    assert pred.phi.max() > 1.0
    assert any("model failure: negative air voids" in w for w in pred.warnings)
    ok = predict(table1_mix("3N30"), 20, phi0=0.7, options=UNBOUNDED)
    assert not any("negative air voids" in w for w in ok.warnings)


def test_default_bound_says_where_the_terms_pass_one():
    pred = predict(table1_mix("3N30"), 1000, phi0=0.85)
    assert pred.phi.max() < 1.0
    total = pred.phi_vp + pred.xi * pred.dphi_rp
    first = int(pred.gyration[total > 1].min())
    assert any(f"pass phi = 1 from N = {first} " in w for w in pred.warnings)
    assert not any("negative air voids" in w for w in pred.warnings)


def test_terms_reused_by_combine_match_predict():
    mix = table1_mix("3N50", override_r50=True)
    pred = predict(mix, 120)
    terms = model_terms(mix, 120, ADDITIVE)
    assert_allclose(combine(terms, 0.81, pred.inputs["tau_rp"]["value"]), pred.phi, rtol=1e-15)
    assert_allclose(terms.g_vp * 0.81, pred.phi_vp)
    # phi_vp is linear in phi0 (the unbounded sum; low phi0 keeps the bound out of the way)
    free = model_terms(mix, 120, UNBOUNDED)
    assert_allclose(combine(free, 0.7, 20.0) - combine(free, 0.6, 20.0), 0.1 * free.g_vp)
    trials = combine(terms, 0.81, np.array([[10.0], [30.0]]))
    assert trials.shape == (2, 120)


def test_fifty_gyrations_do_not_pay_for_300():
    short = model_terms(table1_mix("3N50"), 50, ModelOptions(vp_method="overdamped_ode"))
    long = model_terms(table1_mix("3N50"), 300, ModelOptions(vp_method="overdamped_ode"))
    assert short.g_vp.shape == (50,)
    assert_allclose(short.g_vp, long.g_vp[:50], atol=1e-8)


def test_n_zero_gives_phi0():
    pred = predict(table1_mix("3N50"), [0, 1, 2])
    assert pred.xi[0] == 0.5 and pred.dphi_rp[0] == 0.0
    # The air-voids bound lowers phi0 = 0.81 by 0.01·ln(1 + e^-19) = 5.6e-11.
    assert abs(pred.phi[0] - (0.81 - 5.6028e-11)) < 1e-14
    assert predict(table1_mix("3N50"), [0, 1], UNBOUNDED).phi[0] == 0.81


@pytest.mark.parametrize("method", ["overdamped_ode", "second_order"])
def test_methods_agree_through_the_api(method):
    mix = table1_mix("3N50")
    base = predict(mix, 100)
    other = predict(mix, 100, ModelOptions(compaction="additive", vp_method=method, ode_rtol=1e-10))
    assert np.max(np.abs(other.phi - base.phi)) < 1e-8


def test_outputs_json_and_csv():
    pred = predict(table1_mix("3N50"), 5)
    doc = json.loads(json.dumps(pred.to_json_dict()))
    for name in ("d50c_mm", "d50f_mm", "r50_mm", "delta_c_mm", "eta_t_pa_s", "tau_rp", "phi0"):
        assert set(doc["inputs"][name]) == {"value", "unit", "source"}
    assert doc["inputs"]["phi0"] == {"value": 0.81, "unit": "-", "source": "test"}
    assert doc["readings"]["eta_s"] == "eta_b" and doc["readings"]["vp_method"] == "closed_form"
    assert doc["curve"]["gyration"] == [1, 2, 3, 4, 5]
    buf = io.StringIO()
    csv.writer(buf).writerows(pred.csv_rows())
    rows = list(csv.reader(io.StringIO(buf.getvalue())))
    assert tuple(rows[0]) == CSV_COLUMNS == ("gyration", "phi_vp", "dphi_rp", "xi", "phi", "pct_gmm")
    assert len(rows) == 6 and rows[1][0] == "1"


def test_defaulted_inputs_are_warned():
    mix = Mix(id="bare", gradation=Gradation(TABLE1_SIEVES_MM, (100, 94.7, 72.2, 61.3, 38.2,
                                                                 24.9, 16.4, 9.9, 5.7, 4.3)))
    pred = predict(mix, 10, phi0=DEFAULT_PHI0)
    text = " | ".join(pred.warnings)
    for fragment in ("Gsb not given; default 2.65", "Gb not given; default 1.03",
                     "binder viscosity not given; default 0.28 Pa·s", "Pb not given"):
        assert fragment in text
    assert pred.inputs["gsb"]["source"] == "default"


def test_option_parsing():
    opts = parse_option_assignments(["eta_s=eta_t", "rp_length=diameter", "sigma_kpa=500",
                                     "tau_rp=25", "tau_rp_poly=-1,2,3"])
    assert opts.eta_s == "eta_t" and opts.rp_length == "diameter" and opts.sigma_kpa == 500
    assert opts.tau_rp == 25 and opts.tau_rp_poly == (-1.0, 2.0, 3.0)
    assert parse_option_assignments(["tau_rp=none"], opts).tau_rp is None
    with pytest.raises(ValueError, match="unknown model option .bogus.; valid options: rheology, eta_s"):
        parse_option_assignments(["bogus=1"])
    with pytest.raises(ValueError, match="eta_s='eta_x' is not valid; choose one of eta_b, eta_t"):
        parse_option_assignments(["eta_s=eta_x"])
    with pytest.raises(ValueError, match="sigma_kpa: cannot read 'abc'"):
        parse_option_assignments(["sigma_kpa=abc"])
    with pytest.raises(ValueError, match="NAME=VALUE"):
        parse_option_assignments(["eta_s"])
    with pytest.raises(ValueError, match="unknown model option"):
        ModelOptions().with_overrides(nope=1)


def test_alternative_readings_run():
    mix = table1_mix("3N50")
    for change in ({"rp_length": "diameter"}, {"r50_definition": "linear"},
                   {"r50_definition": "geometric_mean", "tau_rp": 26.3},
                   {"eta_scale": 2.0}, {"angle_deg": 1.16}, {"rp_tau": 100.0}):
        pred = predict(mix, 50, ModelOptions(**change))
        assert np.all(np.isfinite(pred.phi)) and np.all(np.diff(pred.phi) > 0)


def test_bad_phi0_and_gyrations():
    with pytest.raises(ModelInputError, match="phi0"):
        predict(table1_mix("3N50"), 10, phi0=1.2)
    with pytest.raises(ModelInputError, match="gyrations"):
        predict(table1_mix("3N50"), [-1, 2])


def test_curve_beyond_parabola_is_refused_naming_r50():
    with pytest.raises(ModelInputError, match="r50 = 3.000 mm gives tau_rp"):
        predict(table1_mix("3N50", r50_override_mm=3.0))


def _gradation(cuts):
    """Percent passing on Table 1's sieves from sorted cut fractions (100 % at the top)."""
    p = np.concatenate(([100.0], np.sort(np.asarray(cuts))[::-1] * 100.0))
    return tuple(float(x) for x in p)


@settings(max_examples=60, deadline=None)
@given(eta_b=st.floats(0.01, 100.0),
       cuts=st.lists(st.floats(0.0, 1.0), min_size=9, max_size=9),
       nmax=st.sampled_from([1, 50, 300, 10000]),
       drop=st.sets(st.integers(1, 9), max_size=4))
@example(eta_b=1.0, cuts=[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.875], nmax=1, drop=set())
def test_extremes_give_finite_monotone_bounded_curve_or_named_error(eta_b, cuts, nmax, drop):
    passing = _gradation(cuts)
    keep = [k for k in range(10) if k not in drop]
    mix = Mix(id="X", gradation=Gradation(tuple(TABLE1_SIEVES_MM[k] for k in keep),
                                          tuple(passing[k] for k in keep)),
              binder_viscosity_pa_s=eta_b, binder_viscosity_defaulted=False)
    try:
        pred = predict(mix, nmax, ModelOptions(tau_rp=25.0))
    except ModelInputError as exc:
        # a gradation the model cannot read, or one whose terminal density lies below the
        # starting density (a mix that would loosen): both are refusals that name the mix
        assert str(exc).startswith("mix X:")
        assert "gradation" in str(exc) or "lies below phi0" in str(exc)
        return
    inputs = mix_inputs(mix)
    bound = 0.81 * inputs.cell.cell_height_m / inputs.cell.d50c_m + 1.5 * 0.052
    assert np.all(np.isfinite(pred.phi))
    assert np.all(np.diff(pred.phi) >= 0)
    assert np.all(pred.phi <= bound * (1 + 1e-12)) and pred.phi[0] >= 0.81 - 1e-10
    assert np.all(pred.phi <= 1.0)  # the default air-voids bound (1 in floating point far above)


@settings(max_examples=25, deadline=None)
@given(eta_b=st.floats(0.01, 100.0))
def test_binder_viscosity_extremes_through_the_api(eta_b):
    pred = predict(table1_mix("3N50", binder_viscosity_pa_s=eta_b), 10000)
    assert np.all(np.isfinite(pred.phi)) and np.all(np.diff(pred.phi) >= 0)


@pytest.mark.parametrize("rp_length, factor", [("radius", 0.5), ("diameter", 1.0)])
def test_eq7_eq8_by_hand(rp_length, factor):
    """Eq. 8 over the groups of a 3-sieve gradation, the pan included, with Eq. 7 as printed
    and t* = t·sqrt(g/L), L = rbar_i (or dbar_i) in metres, written out here."""
    sieves, passing = (4.75, 2.36, 1.18), (100.0, 50.0, 20.0)
    from labtool.model.gradation import size_groups
    groups = size_groups(sieves, passing)
    dbar_m = np.sqrt(np.array([4.75 * 2.36, 2.36 * 1.18, 1.18 * 0.59])) * 1e-3
    psi = np.array([0.5, 0.3, 0.2])
    for t in (2.0, 200.0, 2000.0):  # N = 1, 100, 1000 at 30 rpm
        t_star = t * np.sqrt(9.81 / (factor * dbar_m))
        each = 0.052 - 0.052 / (1 + 0.17 * np.log(1 + t_star / 1.0))
        assert_allclose(rearrangement_total(np.array([t]), groups, rp_length), [psi @ each],
                        rtol=1e-12)
    # t = 200 s, radius: t* = 200·sqrt(9.81/1.674e-3) = 15,311 for the top group
    assert_allclose(200 * np.sqrt(9.81 / (0.5 * dbar_m[0])), 1.5311e4, rtol=1e-4)


def test_xi_is_eq9_as_printed():
    n = np.array([1.0, 7.0, 50.0, 300.0, 1e4])
    assert_allclose(xi(n, 26.3), 0.5 + 1 / (1 + 26.3 / n), rtol=1e-15)


def test_coating_beyond_tested_range_is_warned():
    """delta_c/d50c = (1/2)·[(1 + V_FAM/V_c)^(1/3) − 1]. With 0.01 % coarser than 2.36 mm the
    ratio V_FAM/V_c is in the thousands: the grains float in FAM (warned, not refused); the
    Table 1 mixes (ratio ~0.85, delta_c/d50c ~0.11) are not warned."""
    fine = Mix("F", Gradation((4.75, 2.36, 1.18, 0.6, 0.3, 0.075), (100, 99.99, 80, 60, 30, 8)), pb_pct=7.0)
    inputs = mix_inputs(fine)
    assert inputs.delta_c_mm / inputs.d50c_mm > 0.5
    assert any("delta_c/d50c" in w and "exceeds 0.5" in w for w in inputs.warnings)
    assert not any("delta_c/d50c" in w for w in mix_inputs(table1_mix("3N50")).warnings)
