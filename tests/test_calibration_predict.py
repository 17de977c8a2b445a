"""labtool predict and predict_mix: columns, values, sources, errors (no calibration yet)."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
from click.testing import CliRunner
from numpy.testing import assert_allclose

from labtool.calibration import MixPrediction, active_calibration, predict_mix
from labtool.calibration.cli import calibrations_cmd, predict_cmd
from labtool.cli import LabtoolGroup, cli
from labtool.errors import LabtoolError
from labtool.model import DEFAULT_PHI0, ModelOptions, predict_curve
from labtool.store.queries import load_mix

from conftest import PAPER_RUN
from engines import SQLITE_ONLY, db_path, pg_db, pg_server  # noqa: F401


@pytest.fixture
def calrun(run):
    """The CLI runner with the calibration commands registered (as labtool/cli.py will)."""
    for command in (predict_cmd, calibrations_cmd):
        if command.name not in cli.commands:
            cli.add_command(command)
    run("import", PAPER_RUN)
    return run


def test_no_calibration_means_model_defaults(store):
    from labtool.store.imports import import_files
    import_files(store, [PAPER_RUN])
    assert active_calibration(store) is None
    mp = predict_mix(store, "3N50", 100)
    assert isinstance(mp, MixPrediction)
    assert mp.calibration_version is None
    assert mp.phi0 == DEFAULT_PHI0 and mp.phi0_source == "DEFAULT_PHI0 (no calibration)"
    assert mp.band_low_pct_gmm is None and mp.band_high_pct_gmm is None
    # the sample logs record 600 kPa and 1.16°: the prediction uses them, not the 1.25° default
    assert mp.prediction.inputs["angle_deg"] == {"value": 1.16, "unit": "deg",
                                                 "source": "median of those recorded on the specimens of 3N50"}
    ref = predict_curve(load_mix(store, "3N50"), 100, ModelOptions(angle_deg=1.16), phi0=DEFAULT_PHI0,
                        phi0_source="x")
    assert_allclose(mp.prediction.pct_gmm, ref.pct_gmm, rtol=0, atol=1e-12)
    at_default = predict_curve(load_mix(store, "3N50"), 100, ModelOptions(), phi0=DEFAULT_PHI0, phi0_source="x")
    assert mp.prediction.pct_gmm[-1] < at_default.pct_gmm[-1]  # a smaller angle compacts less
    d = mp.to_json_dict()
    assert d["calibration_version"] is None and d["band"] is None
    assert d["phi0"]["source"] == "DEFAULT_PHI0 (no calibration)"


def test_predict_csv_matches_predict_curve_with_option(calrun, store):
    out = calrun("predict", "3N50", "--gyrations", "160", "--option", "tau_rp=26.3",
                 "--phi0", "0.8", "--csv").stdout
    rows = list(csv.DictReader(io.StringIO(out)))
    assert list(rows[0])[:6] == ["gyration", "phi_vp", "dphi_rp", "xi", "phi", "pct_gmm"]
    assert [int(r["gyration"]) for r in rows] == list(range(1, 161))
    ref = predict_curve(load_mix(store, "3N50"), 160, ModelOptions(tau_rp=26.3, angle_deg=1.16), phi0=0.8,
                        phi0_source="--phi0")
    got = np.array([float(r["pct_gmm"]) for r in rows])
    assert_allclose(got, ref.pct_gmm, rtol=1e-7)
    assert_allclose([float(r["xi"]) for r in rows], ref.xi, rtol=1e-7)
    # Eq. 9 at N = 1: xi = 0.5 + 1/(1 + tau_rp)
    assert float(rows[0]["xi"]) == pytest.approx(0.5 + 1 / 27.3, rel=1e-7)


def test_predict_json_names_inputs_sources_and_version(calrun):
    d = json.loads(calrun("predict", "3N30", "--gyrations", "50", "--json").stdout)
    assert d["calibration_version"] is None
    assert d["inputs"]["phi0"]["source"] == "DEFAULT_PHI0 (no calibration)"
    assert d["inputs"]["tau_rp"]["source"] == "tau_rp(r50) curve"
    assert d["inputs"]["r50_mm"] == {"value": 1.41, "unit": "mm", "source": "override"}
    assert len(d["curve"]["pct_gmm"]) == 50 and d["curve"]["gyration"][-1] == 50
    assert "readings" in d and isinstance(d["warnings"], list)


@SQLITE_ONLY  # the options' checks; a version not in the store: tests/test_calibration.py on both engines
@pytest.mark.parametrize("args, message", [
    (["--option", "tau_rp=-1"], "tau_rp=-1.0 must be a finite number > 0"),
    (["--option", "nonsense=1"], "unknown model option 'nonsense'"),
    (["--phi0", "1.5"], "must lie in [0.5, 1]"),
    (["--calibration", "4"], "calibration version 4 is not in the store"),
])
def test_predict_errors_are_one_line(calrun, args, message):
    res = calrun("predict", "3N50", *args, expect=1)
    assert message in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


@SQLITE_ONLY  # an option's check, before the store is read
def test_predict_mix_raises_labtool_error(store):
    from labtool.store.imports import import_files
    import_files(store, [PAPER_RUN])
    with pytest.raises(LabtoolError, match="unknown model option"):
        predict_mix(store, "3N50", 10, overrides=["bogus=2"])


def test_commands_work_in_a_local_group(db_path):  # noqa: F811
    """The commands also run on their own group, not only through labtool.cli."""
    import click

    from labtool.cli import Context
    from labtool.store.db import connect

    connect(db_path).close()  # an empty store (only `import` creates one)

    @click.group(cls=LabtoolGroup)
    @click.pass_context
    def local(ctx):
        ctx.obj = Context(str(db_path), ctx.invoked_subcommand)

    local.add_command(calibrations_cmd)
    res = CliRunner().invoke(local, ["calibrations"])
    assert res.exit_code == 0 and "no calibration yet" in res.output


def test_predict_a_measured_specimen_starts_from_its_own_n0(calrun, db_path):  # noqa: F811
    """--specimen: phi0 is the specimen's own phi_mix at its first record (N = 0 here), hand
    checked from the raw data (100·Gmb·h_final/(Gmm·h_0) for 3N50-1: h_0 = 137.2 mm)."""
    from labtool.store.db import connect
    from labtool.store.queries import load_curve

    out = json.loads(calrun("predict", "--specimen", "3N50-1", "--gyrations", "50", "--json").stdout)
    gmm = (2074.8 / (2074.8 - 1241.4) + 2113.4 / (2113.4 - 1262.2)) / 2
    gmb = 4857.2 / (4865.4 - 2815.6)
    phi0 = gmb * 114.3 / (gmm * 137.2)
    assert out["inputs"]["phi0"]["value"] == pytest.approx(phi0, abs=1e-9)
    assert out["inputs"]["phi0"]["source"] == "specimen 3N50-1 at N = 0"
    conn = connect(db_path)
    assert load_curve(conn, "3N50-1").phi_mix[0] == pytest.approx(phi0, abs=1e-12)
    expected = predict_curve(load_mix(conn, "3N50"), 50, ModelOptions(angle_deg=1.16), phi0=phi0, phi0_source="x")
    assert out["inputs"]["angle_deg"]["source"] == "recorded on specimen 3N50-1"
    assert_allclose(out["curve"]["pct_gmm"], expected.pct_gmm, rtol=1e-12)
    assert "not '3N30'" in calrun("predict", "3N30", "--specimen", "3N50-1", expect=1).stderr
    calrun("predict", expect=2)
