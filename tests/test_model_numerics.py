"""Numerics at the edges of the model: solver results that are not finite, option and phi0
ranges, NaN-free output (docs/model.md, "Option ranges")."""

import json
import math

import numpy as np
import pytest

from labtool.model import ModelInputError, ModelOptions, parse_option_assignments, predict_curve
from labtool.model.params import OPTION_RANGES, PHI0_RANGE
from test_model_mixes import table1_mix
from conftest import PAPER_RUN

STIFF_SECOND_ORDER = ModelOptions(vp_method="second_order", eta_scale=1e-3)
"""A time scale T 1000 times shorter than the default: the second-order solver's state leaves
the range it can follow within the first 1000 gyrations."""


def test_second_order_solver_refuses_a_non_finite_gap():
    with pytest.raises(ModelInputError, match="vp_method=second_order: solver LSODA gave a non-finite gap"):
        predict_curve(table1_mix("3N50"), 1000, STIFF_SECOND_ORDER, phi0=0.8, phi0_source="test")


def test_second_order_still_agrees_with_the_closed_form_where_it_is_finite():
    """The check refuses only non-finite results: at the default scale both readings give the
    same curve (kappa ~ 3e-8, inertia ~ 1e-14)."""
    mix = table1_mix("3N50")
    closed = predict_curve(mix, 300, ModelOptions(), phi0=0.8, phi0_source="test")
    second = predict_curve(mix, 300, ModelOptions(vp_method="second_order"), phi0=0.8, phi0_source="test")
    assert np.all(np.isfinite(second.phi))
    assert np.max(np.abs(second.phi - closed.phi)) < 1e-6


def test_predict_json_of_a_diverging_solver_is_one_error_line_and_no_nan(run):
    run("import", PAPER_RUN)
    args = ["predict", "3N50", "--phi0", "0.8", "--gyrations", "1000", "--option", "eta_scale=0.001",
            "--option", "vp_method=second_order"]
    for extra in ("--json", "--csv"):
        result = run(*args, extra, expect=1)
        assert result.stdout == ""
        lines = result.stderr.strip().splitlines()
        assert lines[-1].startswith("labtool: predict 3N50: option vp_method=second_order")


def test_predict_json_is_strict_json_without_nan(run):
    run("import", PAPER_RUN)
    out = run("predict", "3N50", "--gyrations", "50", "--option", "vp_method=second_order", "--json").stdout
    assert "NaN" not in out and "Infinity" not in out
    curve = json.loads(out)["curve"]
    assert all(math.isfinite(v) for v in curve["phi"])


@pytest.mark.parametrize("assignment, name", [
    ("angle_deg=1e300", "angle_deg"),
    ("voids_bound_width=1e300", "voids_bound_width"),
    ("sigma_kpa=6e5", "sigma_kpa"),
    ("speed_rpm=1e-300", "speed_rpm"),
    ("rp_a=2e4", "rp_a"),
    ("rp_b=-0.1", "rp_b"),
    ("tau_rp=1e300", "tau_rp"),
    ("eta_scale=1e-300", "eta_scale"),
    ("tau_rp_r50_range_mm=1,inf", "tau_rp_r50_range_mm"),
])
def test_options_outside_their_physical_range_are_refused_naming_the_option(assignment, name):
    with pytest.raises(ValueError, match=f"option {name}="):
        parse_option_assignments([assignment])


def test_range_ends_are_accepted_and_give_finite_bounded_curves():
    mix = table1_mix("3N50")
    for name, (lo, hi, _unit) in OPTION_RANGES.items():
        if name in ("ode_rtol", "eta_scale", "rp_tau", "tau_rp"):
            continue  # solver tolerances and time scales: their ends are valid but slow or stiff
        for value in (hi, lo if lo > 0 or name in ("rp_a", "rp_b") else None):
            if value is None:
                continue
            pred = predict_curve(mix, 50, ModelOptions(**{name: value}), phi0=0.8, phi0_source="test")
            assert np.all(np.isfinite(pred.phi)), (name, value)
            assert np.all((pred.phi >= 0.8 - 1e-12) & (pred.phi <= 1.0)), (name, value)


def test_widest_voids_bound_keeps_phi_between_phi0_and_one():
    """At the widest bound (w = 0.1) phi = 1 - w·ln(1 + exp((1 - phi_u)/w)) stays a volume
    fraction: at phi_u = 1 it is 1 - 0.1·ln 2 = 0.9307, never negative."""
    opts = ModelOptions(voids_bound_width=0.1, voids_bound="soft")
    from labtool.model import voids_bound
    assert float(voids_bound(1.0, opts)) == pytest.approx(1 - 0.1 * math.log(2), abs=1e-15)
    assert float(voids_bound(50.0, opts)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("phi0", [1e-300, 0.49, 1.0000001, float("nan"), float("inf")])
def test_phi0_outside_its_range_is_refused(phi0):
    with pytest.raises(ModelInputError, match=r"phi0 = .* \(test\) must lie in \[0.5, 1\]"):
        predict_curve(table1_mix("3N50"), 10, phi0=phi0, phi0_source="test")


def test_phi0_range_ends_are_accepted():
    for phi0 in PHI0_RANGE:
        pred = predict_curve(table1_mix("3N50"), 1, phi0=phi0, phi0_source="test")
        assert pred.phi_vp[0] >= phi0


def test_cli_phi0_out_of_range_is_one_line(run):
    run("import", PAPER_RUN)
    result = run("predict", "3N50", "--phi0", "1e-300", expect=1)
    assert "phi0 = 1e-300 (--phi0) must lie in [0.5, 1]" in result.stderr


# ---- a stiff binder: the closed form gives way to the ODE; a refused mix is left out ------

def _stiff_run(tmp_path):
    """The paper-3N workbook with 3N100's binder at 1000 Pa·s (the import limit) and its first
    specimen compacted at 400 kPa: the normal-stress term is then 1.27e-4 of the driving
    force, above what the closed form may neglect."""
    import openpyxl

    wb = openpyxl.load_workbook(PAPER_RUN)
    design = wb["Mix design"]
    row = next(r for r in range(1, design.max_row + 1) if str(design.cell(r, 1).value).startswith("Binder viscosity"))
    col = next(c for c in range(2, design.max_column + 1) if design.cell(1, c).value == "3N100")
    design.cell(row, col).value = 1000.0
    sheet = wb["3N100-1"]
    prow = next(r for r in range(1, 12) if str(sheet.cell(r, 1).value).startswith("Pressure"))
    sheet.cell(prow, 2).value = 400
    path = tmp_path / "stiff.xlsx"
    wb.save(path)
    return path


def test_closed_form_refused_cell_is_solved_by_the_overdamped_ode():
    mix = table1_mix("3N100", binder_viscosity_pa_s=1000.0)
    opts = ModelOptions(sigma_kpa=400.0)
    from labtool.model import mix_inputs
    from labtool.model import viscoplastic as vp
    cell = mix_inputs(mix, opts).cell
    # kappa = eta_n·gammadot/(4·sigma), eta_n = eta_b/mu_eff: size-independent, by hand
    mu = mix_inputs(mix, opts).quantities["mu_eff"].value
    assert cell.kappa == pytest.approx(1000.0 / mu * opts.shear_rate_1_s / (4 * 400e3), rel=1e-12)
    assert cell.kappa > vp.CLOSED_FORM_MAX_KAPPA
    closed = predict_curve(mix, 100, opts, phi0=0.8, phi0_source="test")
    ode = predict_curve(mix, 100, ModelOptions(sigma_kpa=400.0, vp_method="overdamped_ode"), phi0=0.8,
                        phi0_source="test")
    assert np.array_equal(closed.phi, ode.phi)
    assert any("solved with the overdamped ODE" in w for w in closed.warnings)


def test_calibrate_with_a_stiff_binder_fits_every_mix(run, tmp_path):
    run("import", _stiff_run(tmp_path))
    out = json.loads(run("calibrate", "--dry-run", "--json", "--mix", "3N100", "--mix", "3N50").stdout)
    fitted = {s["specimen"] for s in out["calibration"]["specimens"]}
    assert {"3N100-1", "3N100-2", "3N100-3"} <= fitted


def test_calibrate_leaves_out_a_mix_the_model_refuses_and_says_why(run, monkeypatch):
    """Whatever the model refuses in a mix (here its solver, made to fail for 3N100 alone),
    that mix's specimens are left out with a diagnostic naming the mix and the reason; the
    other mixes are calibrated."""
    import labtool.calibration.data as data
    real = data.model_terms

    def refusing(inputs, n, options):
        if inputs.mix_id == "3N100":
            raise ModelInputError("option vp_method=overdamped_ode: solver LSODA failed: test")
        return real(inputs, n, options)

    monkeypatch.setattr(data, "model_terms", refusing)
    run("import", PAPER_RUN)
    out = json.loads(run("calibrate", "--dry-run", "--json").stdout)["calibration"]
    fitted = {s["specimen"] for s in out["specimens"]}
    assert fitted == {f"{m}-{k}" for m in ("3N30", "3N50") for k in (1, 2, 3)}
    left_out = {d["subject"]: d["message"] for d in out["diagnostics"] if d["kind"] == "excluded"}
    assert left_out["3N100-2"] == ("specimen 3N100-2 not fitted: model cannot use mix 3N100: option "
                                   "vp_method=overdamped_ode: solver LSODA failed: test")


def test_json_output_never_carries_nan_and_names_where_it_was(capsys):
    """Whatever command builds a result, --json prints strict JSON or fails with one line
    naming the value that JSON cannot carry."""
    from labtool.errors import LabtoolError
    from labtool.output import echo_json

    echo_json({"curve": {"phi": [0.8, 0.9]}, "band": None})
    assert json.loads(capsys.readouterr().out) == {"curve": {"phi": [0.8, 0.9]}, "band": None}
    with pytest.raises(LabtoolError) as info:
        echo_json({"curve": {"phi": np.array([0.8, float("nan")])}})
    assert info.value.lines() == ["labtool: the result holds a non-finite number at curve.phi[1], which JSON "
                                  "cannot carry; nothing was printed"]
    assert capsys.readouterr().out == ""


def test_r50_past_the_table1_parabola_root_is_refused_naming_the_root():
    """-13.2275·r² + 29.0212·r + 12.9778 = 0 at r = (29.0212 + sqrt(29.0212² + 4·13.2275·12.9778))
    / (2·13.2275) = 2.5752 mm; at r50 = 3.0 the parabola gives -13.2275·9 + 29.0212·3 + 12.9778 = -18.99."""
    root = (29.0212 + math.sqrt(29.0212 ** 2 + 4 * 13.2275 * 12.9778)) / (2 * 13.2275)
    assert f"{root:.3f}" == "2.575"
    with pytest.raises(ModelInputError) as info:
        predict_curve(table1_mix("3N50", r50_override_mm=3.0), 10, phi0=0.8, phi0_source="test")
    assert str(info.value) == ("mix 3N50: r50 = 3.000 mm gives tau_rp = -19 <= 0 from the tau_rp(r50) curve "
                               "(fitted on 1.41-1.68 mm; it reaches 0 at r50 = 2.575 mm); give option "
                               "tau_rp=VALUE or an r50 override")
    just_inside = predict_curve(table1_mix("3N50", r50_override_mm=2.57), 10, phi0=0.8, phi0_source="test")
    expected = -13.2275 * 2.57 ** 2 + 29.0212 * 2.57 + 12.9778  # 0.196 gyrations, still > 0
    assert just_inside.inputs["tau_rp"]["value"] == pytest.approx(expected, rel=1e-12)
    assert np.all(np.isfinite(just_inside.phi))
