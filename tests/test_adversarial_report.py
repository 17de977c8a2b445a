"""Hostile inputs to the sheet, the criteria sets and the design workflow: each refused with
one line naming the file and the key (or drawn safely), never an internal error."""

from __future__ import annotations

import json

import pytest

from conftest import PAPER_RUN
from labtool.volumetrics import CriteriaError, check_values, load_criteria

# ---- criteria numbers: one validation point -------------------------------------------------

HEAD = 'name = "lab"\nversion = "1"\nsource = "test"\nextends = "aashto-m323"\n'


def _criteria(tmp_path, body: str, name: str = "lab.toml"):
    path = tmp_path / name
    path.write_text(HEAD + body, encoding="utf-8")
    return path


@pytest.mark.parametrize("body, message", [
    ("[pct_gmm]\nndes_tolerance = inf\n", "[pct_gmm] ndes_tolerance = inf: expected a finite number from 0 to 10 %Gmm"),
    ("[pct_gmm]\nndes_tolerance = nan\n", "[pct_gmm] ndes_tolerance = nan: expected a finite number from 0 to 10"),
    ("[pct_gmm]\nndes_target = nan\n", "[pct_gmm] ndes_target = nan: expected a finite number from 50 to 100 %Gmm"),
    ("[pct_gmm]\nndes_tolerance = -1.0\n", "[pct_gmm] ndes_tolerance = -1.0: expected"),
    ("[pct_gmm]\nndes_target = \"96\"\n", "[pct_gmm] ndes_target = '96': expected a finite number"),
    ("[pct_gmm]\nnmax_max = 1e300\n", "[pct_gmm] nmax_max = 1e+300: expected"),
    ("pct_gmm = 5\n", "pct_gmm is not a table"),
    ("[dust_proportion]\nmin = 1.4\nmax = 0.6\n", "[dust_proportion] min = 1.4 is above max = 0.6"),
    ("[[gyration]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nnini = 7\nndes = 6.5\nnmax = 10\n",
     "[[gyration]] row 1 ndes = 6.5: expected a whole number from 1 to 1000 gyrations"),
    ("[[gyration]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nnini = 70\nndes = 60\nnmax = 100\n",
     "[[gyration]] row 1 nini = 70 is not below ndes = 60"),
    ("[[gyration]]\ntraffic_min_mesal = nan\ntraffic_max_mesal = inf\nnini = 7\nndes = 60\nnmax = 100\n",
     "[[gyration]] row 1 traffic_min_mesal = nan"),
    ("[[vma_min]]\nnmas_mm = 9.5\nmin_pct = inf\n", "[[vma_min]] row 1 min_pct = inf"),
    ("[[vfa]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nmin_pct = 80.0\nmax_pct = 70.0\n",
     "[[vfa]] row 1 min_pct = 80.0 is above max_pct = 70.0"),
    ("[[vfa_exception]]\ntraffic_min_mesal = 0.0\ntraffic_max_mesal = inf\nmin_pct = 60.0\n",
     "[[vfa_exception]] row 1 lacks 'nmas_mm'"),
    ("gyration = 5\n", "gyration is not a list of tables"),
    ("[[tolerance]]\nquantity = \"va\"\ntarget = \"jmf\"\nminus = nan\nplus = 1.0\n",
     "[[tolerance]] row 1 minus = nan: expected a number from 0 to 100"),
    ("[jmf.\"M1\"]\nva = inf\n", "[jmf.'M1'] va = inf: expected a finite number"),
])
def test_criteria_values_outside_their_range_are_refused_naming_file_and_key(tmp_path, body, message):
    path = _criteria(tmp_path, body)
    with pytest.raises(CriteriaError) as info:
        load_criteria(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_deeply_nested_criteria_toml_is_a_clear_error(tmp_path):
    path = _criteria(tmp_path, "x = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(CriteriaError, match="nested too deeply to read"):
        load_criteria(path)


def test_binary_criteria_file_is_a_clear_error(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"name = \"\xff\xfe\"\n")
    with pytest.raises(CriteriaError, match="not UTF-8 text"):
        load_criteria(path)


def test_valid_lab_set_still_checks_by_hand(tmp_path):
    """A set that moves the Ndes band: 96.5 +/- 0.5 gives [96.0, 97.0] (unrounded values)."""
    crit = load_criteria(_criteria(tmp_path, "[pct_gmm]\nndes_target = 96.5\nndes_tolerance = 0.5\n"))
    levels = crit.levels(ndes=100)
    checks = {c["name"]: c for c in check_values({"pct_gmm_ndes": 95.99}, crit, levels, 9.5)}
    assert (checks["pct_gmm_ndes"]["min"], checks["pct_gmm_ndes"]["max"]) == (96.0, 97.0)
    assert checks["pct_gmm_ndes"]["pass"] is False
    assert check_values({"pct_gmm_ndes": 96.0}, crit, levels, 9.5)[1]["pass"] is True


@pytest.mark.parametrize("command", [["volumetrics", "3N50", "--json"], ["report", "3N50", "--format", "html"]])
def test_cli_refuses_an_infinite_tolerance_with_one_line(run, tmp_path, command, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run("import", PAPER_RUN)
    path = _criteria(tmp_path, "[pct_gmm]\nndes_tolerance = inf\n")
    result = run(*command, "--criteria", path, expect=1)
    assert result.stdout == ""
    assert result.stderr.strip().splitlines() == [
        f"labtool: {path}: [pct_gmm] ndes_tolerance = inf: expected a finite number from 0 to 10 %Gmm "
        "(docs/volumetrics.md, criteria sets)"]
    assert not list(tmp_path.glob("*.html"))


def test_cli_json_of_a_valid_set_has_no_nan(run, tmp_path):
    run("import", PAPER_RUN)
    path = _criteria(tmp_path, "[pct_gmm]\nndes_tolerance = 0.5\n")
    out = run("volumetrics", "3N50", "--json", "--criteria", path).stdout
    assert "NaN" not in out and "Infinity" not in out
    json.loads(out)


# ---- design: extrapolation bounded ---------------------------------------------------------

from labtool.design.series import MAX_EXTRAPOLATION_PB_PCT, solve_optimum  # noqa: E402
from labtool.errors import LabtoolError  # noqa: E402

DESIGN = PAPER_RUN.parent.parent / "design-3N50" / "trials.xlsx"


def _linear(pb, va):
    import numpy as np
    return {"kind": "linear", "pb_pct": list(pb), "values": list(va), "coefficients": np.polyfit(pb, va, 1).tolist()}


def test_extrapolation_is_read_up_to_its_limit():
    """Va falls 0.3 % per 0.5 % Pb from 4.6 % at Pb 5.0: Va = 4 % at Pb 6.0, exactly
    MAX_EXTRAPOLATION_PB_PCT beyond the last trial (5.5)."""
    assert MAX_EXTRAPOLATION_PB_PCT == 0.5
    pb, extrapolated = solve_optimum(_linear([5.0, 5.5], [4.6, 4.3]), 4.0, extrapolate=True)
    assert pb == pytest.approx(6.0, abs=1e-9) and extrapolated


@pytest.mark.parametrize("va, where", [([4.7, 4.45], "at Pb 6.4 %, 0.9 % beyond"),
                                       ([3.0, 3.0 + 1e-15], "beyond the trials' Pb 5-5.5 %")])
def test_extrapolation_past_its_limit_is_refused(va, where):
    """A slope of -0.5 % Va per % Pb from 4.45 % at Pb 5.5 reaches 4 % at Pb 6.4 (0.9 beyond);
    a flat fit (the 5.2e14 % Pb optimum) is refused the same way."""
    with pytest.raises(LabtoolError) as info:
        solve_optimum(_linear([5.0, 5.5], va), 4.0, extrapolate=True)
    message = info.value.problems[0].message
    assert where in message and "at most 0.5 % of Pb beyond the trials" in message


def test_design_cli_refuses_a_far_extrapolation_and_keeps_a_near_one(run):
    import numpy as np
    run("import", DESIGN)
    far = run("design", "3N50D", "--target-va", "1", "--extrapolate", expect=1)
    assert "beyond the trials' Pb 5-6.5 %" in far.stderr and "expected a trial at higher Pb" in far.stderr
    near = json.loads(run("design", "3N50D", "--target-va", "2", "--extrapolate", "--json").stdout)
    fit = near["fits"]["va"]
    c = np.polyfit(fit["pb_pct"], fit["values"], 2)
    c[-1] -= 2.0
    expected = min((r.real for r in np.roots(c) if abs(r.imag) < 1e-9), key=lambda r: abs(r - 5.75))
    assert near["optimum_pb"] == pytest.approx(expected, abs=1e-9)
    assert 6.5 < near["optimum_pb"] <= 6.5 + MAX_EXTRAPOLATION_PB_PCT and near["extrapolated"] is True
