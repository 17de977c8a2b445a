"""The terminal reading of Eq. 10: closed-form properties, replicate convergence, the binder
content response a designer expects, design summaries as calibration data, and (when the
real data folder is beside the checkout) the transfer test FHWA -> KYTC."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from labtool.model import ModelOptions, mix_inputs, predict_curve
from labtool.model.terminal import progress, rp_progress, terminal_fraction, unbounded_curve, vp_progress
from labtool.records import Gradation, Mix
from labtool.volumetrics import formulas as vf

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"

# A 12.5 mm dense gradation (the FHWA 20RAP as-produced blend) with its JMF gravities.
MIX = Mix(id="T", gradation=Gradation((19.0, 12.5, 9.5, 4.75, 2.36, 0.6, 0.3, 0.075),
                                      (99.8, 99.37, 91.2, 61.1, 37.37, 17.6, 13.37, 6.87)),
          pb_pct=5.83, gsb=2.927, gb=1.03, gmm=2.683, ndes=50)


def test_progress_pieces_closed_form():
    # x/h0 = 1 - D/h0; the rearrangement share at N = tau_rp with dphi_rp = A is (0.5 + 0.5)/1.5.
    assert vp_progress([1e-3, 5e-4, 0.0], 1e-3).tolist() == [0.0, 0.5, 1.0]
    assert rp_progress([4.0], 4.0, [0.052], 0.052)[0] == pytest.approx(1.0 / 1.5)
    assert rp_progress([0.0], 4.0, [0.0], 0.052)[0] == 0.0
    assert progress(0.5, 0.2, 0.6) == pytest.approx(0.6 * 0.5 + 0.4 * 0.2)
    assert terminal_fraction(0.8, 1.25) == pytest.approx(1.0)
    assert unbounded_curve(0.8, 1.0, [0.0, 0.5, 1.0]).tolist() == pytest.approx([0.8, 0.9, 1.0])


def test_curve_starts_at_phi0_and_rises_toward_the_terminal_density():
    opts = ModelOptions(tau_rp=4.0)
    pred = predict_curve(MIX, [0, 1, 10, 50, 1e4, 1e7], opts, phi0=0.78, phi0_source="test")
    assert pred.phi[0] == pytest.approx(0.78, abs=1e-10)  # the soft bound moves it by 3e-12
    assert np.all(np.diff(pred.progress) > 0) and 0 <= pred.progress.min() and pred.progress.max() < 1
    phi_t = pred.inputs["phi_terminal"]["value"]
    inputs = mix_inputs(MIX, opts)
    assert phi_t == pytest.approx(opts.terminal_c * inputs.packing_index)
    # Eq. 10, terminal reading, before the bound; P tends to 1 (slowly: Eq. 7 is logarithmic).
    assert pred.phi_terms == pytest.approx(0.78 + (phi_t - 0.78) * pred.progress)
    assert pred.progress[-1] > 0.9


def test_replicates_converge_by_the_share_still_to_go():
    # d phi(N)/d phi0 = 1 - P(N): a denser start helps less and less (the data: 0.31 at N = 50).
    opts = ModelOptions(tau_rp=4.0, terminal_c=1.1)  # terminal below the bound: no compression
    a = predict_curve(MIX, [8, 50], opts, phi0=0.78, phi0_source="test")
    b = predict_curve(MIX, [8, 50], opts, phi0=0.79, phi0_source="test")
    slope = (b.phi - a.phi) / 0.01
    assert slope == pytest.approx(1.0 - a.progress, rel=1e-3)
    assert slope[1] < slope[0] < 1.0


def _va_at_ndes(mix, pb, options):
    gse = mix.gse
    gmm = vf.gmm_at_binder_content(pb, gse, mix.gb)
    trial = replace(mix, pb_pct=pb, gmm=gmm)
    pred = predict_curve(trial, [mix.ndes], options, phi0=0.91 * mix_inputs(trial, options).packing_index,
                         phi0_source="test")
    return 100.0 - pred.pct_gmm[0]


def _assert_designer_rate(mix, options):
    # About 2-3 % air voids less per 1 % more binder near the optimum (Superpave design practice).
    pb = mix.pb_pct
    rate = (_va_at_ndes(mix, pb - 0.5, options) - _va_at_ndes(mix, pb + 0.5, options)) / 1.0
    assert 2.0 <= rate <= 3.0, f"{mix.id}: {rate:.2f} % air voids per 1 % Pb"


def test_air_voids_fall_with_binder_content_at_a_designers_rate():
    mix = replace(MIX, gse=2.979, ndes=50)
    _assert_designer_rate(mix, ModelOptions(tau_rp=4.19, eta_scale=2.15, terminal_c=1.22))


@pytest.mark.skipif(not (SHARED / "kytc-bt3" / "gradations.csv").exists(),
                    reason="the real KYTC designs are read from ../shared/data (not shipped); absent here")
def test_air_voids_fall_with_binder_content_on_the_kytc_gradations():
    sys.path.insert(0, str(ROOT / "bench"))
    import csv
    from validation import KYTC_GB, KYTC_SIEVES_MM

    grads = {r["mix_id"]: r for r in csv.DictReader(open(SHARED / "kytc-bt3" / "gradations.csv"))}
    opts = ModelOptions(tau_rp=4.19, eta_scale=2.15)
    for m in csv.DictReader(open(SHARED / "kytc-bt3" / "mixes.csv")):
        pct = tuple(float(grads[m["mix_id"]][k]) for k in grads[m["mix_id"]] if k.startswith("p_"))
        mix = Mix(id=m["mix_id"], gradation=Gradation(KYTC_SIEVES_MM, pct), pb_pct=float(m["pb_pct"]),
                  gsb=float(m["gsb_blend"]), gse=float(m["gse"]), gb=KYTC_GB, gmm=float(m["gmm"]), ndes=65)
        _assert_designer_rate(mix, opts)


def _summary_workbook(path: Path):
    from openpyxl import Workbook

    wb = Workbook()
    ws = wb.active
    for row in (["Mix ID", "DS1"], ["Pb (%)", 5.8], ["Gsb", 2.927], ["Gb", 1.03], ["Gmm", 2.683],
                ["Ndes", 50], ["Nini", 7], ["Nmax", 75], ["%Gmm at Nini", 87.6], ["Va at Ndes (%)", 3.5],
                ["%Gmm at Nmax", 97.6], ["Sieve (mm)", "% passing"], [19.0, 99.8], [12.5, 99.37],
                [9.5, 91.2], [4.75, 61.1], [2.36, 37.37], [0.6, 17.6], [0.3, 13.37], [0.075, 6.87]):
        ws.append(row)
    wb.save(path)


def test_design_summary_rows_import_and_calibrate(tmp_path):
    import labtool
    from labtool.calibration.data import load_specimens
    from labtool.store.db import connect

    _summary_workbook(tmp_path / "ds.xlsx")
    store = labtool.open(tmp_path / "s.db", create=True)
    store.import_files([str(tmp_path / "ds.xlsx"), str(ROOT / "sample_data" / "fhwa-pitc" / "Data.xlsx")])
    store.close()
    with connect(tmp_path / "s.db") as conn:
        specimens, _ = load_specimens(conn, ModelOptions())
    summary = next(s for s in specimens if s.mix_id == "DS1")
    assert summary.id == "DS1 (design summary)" and "design_summary" in summary.curve.flags
    assert summary.n.tolist() == [7, 50, 75]
    assert (100 * summary.phi).tolist() == pytest.approx([87.6, 96.5, 97.6])  # Va 3.5 -> 96.5
    assert summary.phi0_measured is None


def test_design_summary_out_of_order_is_refused_naming_the_cell(tmp_path):
    from openpyxl import Workbook

    import labtool
    from labtool.errors import LabtoolError

    wb = Workbook()
    ws = wb.active
    for row in (["Mix ID", "DS2"], ["Pb (%)", 5.8], ["Ndes", 50], ["Nini", 7], ["%Gmm at Nini", 97.0],
                ["%Gmm at Ndes", 96.0], ["Sieve (mm)", "% passing"], [12.5, 100], [4.75, 60], [0.075, 6]):
        ws.append(row)
    wb.save(tmp_path / "bad.xlsx")
    store = labtool.open(tmp_path / "s.db", create=True)
    with pytest.raises(LabtoolError) as err:
        store.import_files([str(tmp_path / "bad.xlsx")])
    assert "bad.xlsx" in str(err.value) and ":6:B" in str(err.value) and "rise with gyrations" in str(err.value)
    assert store.mixes().empty


@pytest.mark.skipif(not (SHARED / "kytc-bt3" / "mixes.csv").exists(),
                    reason="the transfer test reads the real KYTC designs from ../shared/data (not shipped); absent here")
def test_transfer_fhwa_to_kytc(tmp_path):
    sys.path.insert(0, str(ROOT / "bench"))
    from validation import load_corpus, predictions, source

    from labtool.calibration.calibrate import Settings

    specimens, options = load_corpus(tmp_path)
    fhwa = [s for s in specimens if source(s) == "FHWA"]
    kytc = [s for s in specimens if source(s) == "KYTC"]
    _, res = predictions(fhwa, kytc, options, Settings(), band=False)
    err = {m: np.array([row[m] - 100 * s.phi for s, row, _ in res]) for m in ("model", "volumetric anchor")}
    rmse = {m: np.sqrt(np.mean(e ** 2, axis=0)) for m, e in err.items()}
    assert np.all(rmse["model"] <= [1.2, 1.0, 1.0]), rmse["model"]
    assert np.all(rmse["model"] < rmse["volumetric anchor"]), rmse


def test_a_terminal_density_below_phi0_is_refused():
    # terminal_c 1.0 x packing index 0.87 = 0.87 < phi0 0.95: the mix would loosen under gyration
    from labtool.model import ModelInputError

    with pytest.raises(ModelInputError, match="terminal density 0.8.* lies below phi0 = 0.9500"):
        predict_curve(MIX, 50, ModelOptions(terminal_c=1.0), phi0=0.95, phi0_source="test")
