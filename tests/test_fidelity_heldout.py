"""The held-out ladder of bench/fidelity.py (docs/fidelity.md): its scoring agrees with
bench/validation.py's tables, and Eq. 7's A does not enter the terminal reading."""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "bench"))


def _fhwa_store(tmp_path):
    import labtool

    db = tmp_path / "fhwa.db"
    store = labtool.open(db, create=True)
    store.import_files([str(ROOT / "sample_data" / "fhwa-pitc" / "Data.xlsx")])
    store.close()
    return db


def _errors(db, eq7):
    """Held-out errors (%Gmm) of each 40RAP-P specimen, calibrated on the other two FHWA mixes."""
    from fidelity import prepared
    from validation import predictions

    from labtool.calibration.calibrate import Settings

    specimens, options = prepared(db, eq7)
    train = [s for s in specimens if s.mix_id != "40RAP-P"]
    test = [s for s in specimens if s.mix_id == "40RAP-P"]
    _, res = predictions(train, test, options, Settings(), band=False)
    return np.concatenate([row["model"] - 100 * s.phi for s, row, _ in res])


def test_eq7_amplitude_cancels_in_the_terminal_reading_but_its_time_scale_does_not(tmp_path):
    # The log form from a DEM run (B = 0.001, A = c/B): doubling c leaves every held-out error
    # as it was (the reading uses dphi_rp/A), while a tenfold tau moves them.
    db = _fhwa_store(tmp_path)
    base = _errors(db, {"rp_a": 9.75, "rp_b": 0.001, "rp_tau": 165.0})
    doubled = _errors(db, {"rp_a": 19.5, "rp_b": 0.001, "rp_tau": 165.0})
    slower = _errors(db, {"rp_a": 9.75, "rp_b": 0.001, "rp_tau": 1650.0})
    assert base.size == 150  # three specimens x N = 1..50
    assert np.max(np.abs(doubled - base)) < 1e-6
    assert np.max(np.abs(slower - base)) > 1e-3


def test_knight_ends_vary_one_parameter_and_skip_what_has_no_interval():
    from fidelity import knight_ends

    fit = {"a": 1.0, "b": 0.0105, "tau": 188.0, "a_ci": None, "b_ci": [0.0101, 0.0109], "tau_ci": [-5.0, 221.0]}
    ends = knight_ends(fit)
    assert [label for label, _ in ends] == ["b low 0.0101", "b high 0.0109", "tau high 221"]
    assert ends[0][1] == {"rp_a": 1.0, "rp_b": 0.0101, "rp_tau": 188.0}
    assert ends[2][1] == {"rp_a": 1.0, "rp_b": 0.0105, "rp_tau": 221.0}


@pytest.mark.skipif(not (SHARED / "kytc-bt3" / "mixes.csv").exists(),
                    reason="the validation corpus reads the real KYTC designs from ../shared/data (not shipped); absent here")
def test_paper_rung_scores_what_validation_prints_for_the_model(tmp_path, capsys):
    # FHWA -> KYTC: the ladder's calibrated rung with the paper's Eq. 7, scored by its own
    # cell(), equals bench/validation.py's model row (its own options, its own level table).
    from fidelity import PAPER_EQ7, cell, prepared
    from validation import corpus_store, level_table, load_corpus, predictions, source

    from labtool.calibration.calibrate import Settings

    specimens, options = prepared(corpus_store(tmp_path), PAPER_EQ7)
    fhwa = [s for s in specimens if source(s) == "FHWA"]
    kytc = [s for s in specimens if source(s) == "KYTC"]
    ours = cell(predictions(fhwa, kytc, options, Settings(), band=False)[1], "model", "KYTC")

    other = tmp_path / "v"
    other.mkdir()
    v_specimens, v_options = load_corpus(other)
    v_res = predictions([s for s in v_specimens if source(s) == "FHWA"],
                        [s for s in v_specimens if source(s) == "KYTC"], v_options, Settings(), band=False)[1]
    capsys.readouterr()
    level_table(v_res, "t")
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| model |"))
    printed = [float(x) for x in row.split("|")[2:5]]
    assert ours["points"] == 42
    assert [round(v, 2) for v in ours["levels"]] == printed
    assert ours["rmse"] == pytest.approx(np.sqrt(np.mean(np.square(ours["levels"]))), rel=1e-12)
