"""Compaction indices on small hand-worked curves."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from labtool.volumetrics import indices as ix

# A short curve: records every 2 gyrations from N = 0.
N = [0, 2, 4, 6, 8, 10, 12]
G = [80.0, 84.0, 87.0, 89.0, 90.0, 92.0, 93.0]


def test_pct_gmm_at_records_and_between():
    assert ix.pct_gmm_at(N, G, 8) == 90.0
    # N = 9 between (8, 90.0) and (10, 92.0): 90.0 + (9 - 8)/(10 - 8)·2.0 = 91.0
    assert ix.pct_gmm_at(N, G, 9) == 91.0
    assert ix.pct_gmm_at(N, G, 13) is None  # beyond the last record: not read


def test_n_at_level_interpolated():
    assert ix.n_at_pct_gmm(N, G, 89.0) == 6.0  # reached at a record
    # 90.5 between (8, 90.0) and (10, 92.0): 8 + (90.5 - 90.0)·(10 - 8)/(92.0 - 90.0) = 8.5
    assert ix.n_at_pct_gmm(N, G, 90.5) == 8.5
    assert ix.n_at_pct_gmm(N, G, 96.0) is None  # never reached: None, not the last N
    # already above the level at the first record: that record's N
    assert ix.n_at_pct_gmm(N, G, 79.0) == 0.0


def test_log_linear_fit_three_points():
    # x = log10 N = 0, 1, 2; y = 80, 90, 101; mean x 1, mean y 90.3333
    # k = sum((x - 1)(y - 90.3333)) / sum((x - 1)^2) = (10.3333 + 0 + 10.6667) / 2 = 10.5
    # C1 = 90.3333 - 10.5·1 = 79.8333
    fit = ix.log_linear_fit([1, 10, 100], [80.0, 90.0, 101.0])
    assert_allclose(fit.k, 10.5)
    assert_allclose(fit.c1, 79.833333, atol=1e-6)
    assert (fit.n_from, fit.n_to, fit.points) == (1.0, 100.0, 3)


def test_log_linear_fit_leaves_out_n0_and_respects_range():
    n = np.arange(0, 51)
    g = np.where(n > 0, 80.0 + 10.0 * np.log10(np.maximum(n, 1)), 75.0)
    fit = ix.log_linear_fit(n, g, n_from=1, n_to=30)
    assert_allclose([fit.k, fit.c1, fit.r2], [10.0, 80.0, 1.0], atol=1e-9)
    assert (fit.n_from, fit.n_to, fit.points) == (1.0, 30.0, 30)
    assert ix.log_linear_fit([0, 1], [70.0, 80.0]) is None  # one usable point


def test_cdi_hand_worked():
    # from N = 8 (G 90.0) to N92 = 10, above the line at G(8) = 90.0:
    # trapezoid (0.0 + 2.0)/2 · (10 - 8) = 2.0
    c = ix.cdi(N, G)
    assert c.value == 2.0 and c.baseline == "G(N=8)" and (c.n_from, c.n_to) == (8, 10.0)
    # the same area above 0 %Gmm instead: (90 + 92)/2 · 2 = 182.0
    assert ix.cdi(N, G, baseline=0).value == 182.0


def test_cdi_when_92_reached_before_8_and_never():
    early = ix.cdi([0, 4, 8, 12], [88.0, 93.0, 95.0, 96.0])
    assert early.value == 0.0 and "before N = 8" in early.note
    never = ix.cdi(N, [g - 5 for g in G])
    assert never.value is None and "never reaches 92" in never.note


def test_tdi_hand_worked():
    n, g = [10, 20, 30, 40], [92.0, 95.0, 97.0, 99.0]
    # N98 between (30, 97) and (40, 99): 35. Area above 92:
    # 10..20: (0 + 3)/2·10 = 15; 20..30: (3 + 5)/2·10 = 40; 30..35: (5 + 6)/2·5 = 27.5
    t = ix.tdi(n, g)
    assert t.value == 82.5 and not t.extrapolated and t.baseline == "92 %Gmm"


def test_tdi_extrapolated_on_an_exact_log_curve():
    # G = 80 + 10·log10 N recorded at N = 1..50 reaches 92 at 10^1.2 = 15.85 but 98 only at
    # 10^1.8 = 63.10, past the last record: the tail is extrapolated with k = 10.
    n = np.arange(1, 51)
    g = 80.0 + 10.0 * np.log10(n)
    t = ix.tdi(n, g)
    assert t.extrapolated and "extrapolated" in t.note
    assert_allclose(t.n_to, 10**1.8, rtol=1e-9)

    # exact area: integral of (G - 92) dN = [-12 N + 10·(N ln N - N)/ln 10] from a to b
    def area(x):
        return -12.0 * x + 10.0 * (x * math.log(x) - x) / math.log(10.0)

    exact = area(10**1.8) - area(10**1.2)
    # recorded part is a trapezoid of a concave curve (slightly low), so 0.2 % tolerance
    assert_allclose(t.value, exact, rtol=2e-3)
    assert ix.tdi(n, g, extrapolate=False).value is None


def test_locking_point_2_2_3():
    n = list(range(1, 11))
    h = [115.0, 114.0, 113.5, 113.2, 113.2, 113.0, 113.0, 112.9, 112.9, 112.9]
    # runs of equal heights: 1, 1, 1, 2 (113.2), 2 (113.0), 3 (112.9, N = 8..10)
    lp = ix.locking_point(n, h)
    assert lp.n == 8.0 and lp.rule == "2-2-3" and lp.resolution_mm == 0.1
    assert ix.locking_point(n, h, rule="3-3").n is None


def test_locking_point_rounds_to_resolution():
    n = list(range(1, 8))
    # at 0.1 mm: 113.2, 113.2, 113.0, 113.0, 112.9, 112.9, 112.9 -> runs 2, 2, 3 -> N = 5
    h = [113.21, 113.18, 113.04, 112.96, 112.93, 112.87, 112.91]
    assert ix.locking_point(n, h).n == 5.0


def test_locking_point_bad_rule():
    with pytest.raises(ValueError, match="2-2-3"):
        ix.locking_point([1, 2], [1.0, 1.0], rule="two")
