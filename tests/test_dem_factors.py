"""bench/dem_factors.py: the paired comparison that says whether a DEM input moves Eq. 7's
coefficients beyond seed scatter (docs/dem.md, "The factor sweep")."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import dem_factors  # noqa: E402


def test_paired_effects_by_hand():
    # d_A = [0.5, 0.9] (mean 0.7), d_B = [-0.2, -0.4] (mean -0.3), C has one seed (d 0.1):
    # s² = (0.2² + 0.2² + 0.1² + 0.1²) / 2 = 0.05 on 2 dof; SE(A) = sqrt(0.05 / 2) = 0.158114
    values = {"base": {1: 1.0, 2: 2.0}, "A": {1: 1.5, 2: 2.9}, "B": {1: 0.8, 2: 1.6}, "C": {1: 1.1}}
    got = {e["case"]: e for e in dem_factors.paired_effects(values)}
    assert got["A"]["mean"] == pytest.approx(0.7)
    assert got["B"]["mean"] == pytest.approx(-0.3)
    assert got["A"]["dof"] == 2
    assert got["A"]["se"] == pytest.approx(math.sqrt(0.025))
    assert got["C"]["se"] == pytest.approx(math.sqrt(0.05))  # one seed: s / sqrt(1)
    t = 0.7 / math.sqrt(0.025)
    assert got["A"]["t"] == pytest.approx(t)
    # Student's t on 2 dof has the closed form p = 1 - |t| / sqrt(t² + 2) (two-sided)
    assert got["A"]["p"] == pytest.approx(1 - t / math.sqrt(t * t + 2), rel=1e-9)


def test_no_second_seed_means_no_scatter():
    got = dem_factors.paired_effects({"base": {1: 1.0}, "A": {1: 1.2}})
    assert got[0]["mean"] == pytest.approx(0.2)
    assert got[0]["se"] is None and got[0]["p"] is None


def test_shipped_sweep_pairs_by_seed():
    # the angle is applied only once gyration starts, so an angle case starts from the base's
    # packing of the same seed; friction acts during preparation, so its phi0 differs
    runs = dem_factors.load(ROOT / "sample_data" / "dem" / "factors")
    assert set(runs["base"]) == {1, 2}
    for seed in (1, 2):
        base_phi0 = runs["base"][seed]["phi"][0]
        assert runs["angle1.0"][seed]["phi"][0] == base_phi0
        assert runs["angle2.0"][seed]["phi"][0] == base_phi0
        assert runs["mu0.3"][seed]["phi"][0] != base_phi0


def test_a_case_equal_by_construction_leaves_the_scatter_alone():
    # A equals the base at both seeds (as phi0 of an angle case does): it is not a
    # measurement of scatter, so s² comes from B alone: (0.1² + 0.1²) / 1 = 0.02 on 1 dof
    values = {"base": {1: 1.0, 2: 2.0}, "A": {1: 1.0, 2: 2.0}, "B": {1: 0.8, 2: 1.6}}
    got = {e["case"]: e for e in dem_factors.paired_effects(values)}
    assert got["A"]["same"] and got["A"]["se"] is None
    assert got["B"]["dof"] == 1
    assert got["B"]["se"] == pytest.approx(math.sqrt(0.02 / 2))


def test_holm_steps_down_and_stops_at_the_first_kept():
    # m = 4: 0.010 <= 0.05/4, 0.015 <= 0.05/3, then 0.030 > 0.05/2 stops (0.04 kept too)
    assert dem_factors.holm([0.030, 0.010, None, 0.015, 0.040]) == [False, True, False, True, False]
    assert dem_factors.holm([0.2, 0.3]) == [False, False]
