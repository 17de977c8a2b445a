"""A prediction is drawn as one only where it is earned: inside the calibration's domain, with
held-out errors; otherwise it is an extrapolation, said so in plain words; --no-model leaves
it off; synthetic sample data are labelled as such."""

from __future__ import annotations

import re

from conftest import FHWA, PAPER_RUN


def _html(run, tmp_path, *args) -> str:
    out = tmp_path / "sheets"
    out.mkdir(exist_ok=True)
    run("report", *args, "-o", str(out), "--format", "html", "--force")
    name = args[0] if not args[0].startswith("-") else args[1]
    return (out / f"{name}.html").read_text(encoding="utf-8")


def _text(html: str) -> str:
    return " ".join(re.sub(r"<[^>]+>", " ", html).split())


def test_inside_the_domain_the_curve_is_a_prediction(run, tmp_path):
    run("import", FHWA)
    run("calibrate", "--quiet")
    text = _text(_html(run, tmp_path, "20RAP"))
    assert "Line: the hybrid model's prediction for this mix design" in text
    assert "shown as an extrapolation" not in text
    # the terminal calibration beats every bounded baseline held out on FHWA
    assert "the model did better" in text and "No demonstrated skill" not in text


def test_outside_the_domain_the_curve_is_an_extrapolation_with_the_reason(run, tmp_path):
    run("import", PAPER_RUN, FHWA)
    run("calibrate", "--quiet", "--mix", "20RAP", "--mix", "40RAP-B", "--mix", "40RAP-P")
    text = _text(_html(run, tmp_path, "3N50"))
    assert "Dashed line: the model's curve for this mix design, shown as an extrapolation, not a prediction" in text
    assert "NMAS 9.5 mm (calibrated 12.5 mm)" in text
    # no band: the held-out errors that size it come from mixes unlike this one
    assert "No uncertainty band: the held-out errors that size it come from mixes unlike this one" in text
    # the paper mixes' logs are synthetic: the sheet says so
    assert "Synthetic sample data" in text


def test_without_a_calibration_the_curve_is_drawn_only_when_asked(run, tmp_path):
    run("import", FHWA)
    assert "No predicted curve: no calibration yet" in _text(_html(run, tmp_path, "20RAP"))
    text = _text(_html(run, tmp_path, "20RAP", "--model", "uncalibrated"))
    assert "the model's uncalibrated curve for this mix design, drawn because it was asked for" in text


def test_no_model_leaves_the_curve_off(run, tmp_path):
    run("import", FHWA)
    run("calibrate", "--quiet")
    text = _text(_html(run, tmp_path, "20RAP", "--no-model"))
    assert "No predicted curve: left off this sheet (--no-model)" in text
    assert "the hybrid model's prediction" not in text
