"""phi0 from the mix design: the loose packing before the first gyration, from the
compressible packing model (CPM) of de Larrard.

The paper gives no phi0; the visco-plastic part scales with it (phi_vp = phi0·g_vp), so an
unmeasured mix needs one. The CPM turns the gradation into the solid volume fraction of
the aggregate skeleton at a given compaction effort; one pooled coefficient (calibrated on
the store's N = 0 readings) carries it to the hot mix in the mould:

    phi0 = c · Phi_CPM · Gsb / (Gmm · Ps)

since a mixture whose aggregate occupies a volume fraction Phi has Gmb = Phi·Gsb/Ps and
%Gmm/100 = Gmb/Gmm. Reference: F. de Larrard, *Concrete Mixture Proportioning: a
scientific approach*, E & FN Spon, 1999, ch. 1 (Eqs. 1.37 for gamma_i and 1.42 for K).
The measured effect of this choice is in docs/model.md ("phi0 from the design").
"""

from __future__ import annotations

import numpy as np

from .gradation import SizeGroups

CPM_BETA = 0.60
"""Virtual packing density of each monosized class [-]: crushed aggregate, de Larrard's
measured range 0.55-0.65 for angular grains."""

CPM_K = 9.0
"""Compaction index [-] of the CPM packing the coefficient c is referred to (de Larrard:
4.1 simple pouring, 4.75 rodding, 9 vibration + compression)."""


def virtual_packing(d_mm, y, beta=CPM_BETA) -> np.ndarray:
    """Virtual packing density gamma_i of the mixture when class i dominates [-].

    gamma_i = beta_i / (1 - sum_{j<i} [1 - beta_i + b_ij·beta_i·(1 - 1/beta_j)]·y_j
                          - sum_{j>i} [1 - a_ij·beta_i/beta_j]·y_j)

    with classes coarsest first, the wall effect of coarser grains
    b_ij = 1 - (1 - d_i/d_j)^1.50 and the loosening effect of finer grains
    a_ij = sqrt(1 - (1 - d_j/d_i)^1.02).

    Parameters
    ----------
    d_mm : array_like
        Class sizes, strictly decreasing [mm].
    y : array_like
        Solid volume fractions of the classes, summing to 1 [-].
    beta : float or array_like
        Virtual packing density of each class alone [-].
    """
    d = np.asarray(d_mm, dtype=float)
    y = np.asarray(y, dtype=float)
    beta = np.broadcast_to(np.asarray(beta, dtype=float), d.shape)
    n = d.size
    gamma = np.empty(n)
    for i in range(n):
        total = 0.0
        for j in range(i):  # coarser classes: wall effect
            b = 1.0 - (1.0 - d[i] / d[j]) ** 1.5
            total += (1.0 - beta[i] + b * beta[i] * (1.0 - 1.0 / beta[j])) * y[j]
        for j in range(i + 1, n):  # finer classes: loosening effect
            a = np.sqrt(1.0 - (1.0 - d[j] / d[i]) ** 1.02)
            total += (1.0 - a * beta[i] / beta[j]) * y[j]
        gamma[i] = beta[i] / (1.0 - total)
    return gamma


def packing_density(d_mm, y, k_index: float = CPM_K, beta=CPM_BETA) -> float:
    """Actual packing density Phi of the CPM at compaction index K [-].

    Solves K = sum_i (y_i/beta_i)/(1/Phi - 1/gamma_i) for 0 < Phi < min gamma_i (the sum
    rises from 0 to infinity on that interval, so the root is unique).
    """
    d = np.asarray(d_mm, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = y > 0
    d, y = d[keep], y[keep] / y[keep].sum()
    beta_arr = np.broadcast_to(np.asarray(beta, dtype=float), np.asarray(d_mm).shape)[keep]
    gamma = virtual_packing(d, y, beta_arr)
    top = float(gamma.min())

    def excess(phi):
        return float(np.sum((y / beta_arr) / (1.0 / phi - 1.0 / gamma))) - k_index

    return _rising_root(excess, 1e-9, top * (1.0 - 1e-12))


def _rising_root(f, lo: float, hi: float) -> float:
    """The root of an increasing function with f(lo) < 0 < f(hi), by bisection until the
    bracket cannot shrink in floating point (within one or two ulps of the root; scipy's
    optimizers are not imported, they cost a second of start-up on every sheet)."""
    for _ in range(2000):  # each step halves the bracket: ~60 reach float resolution
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if f(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return lo if abs(f(lo)) <= abs(f(hi)) else hi


def aggregate_packing(groups: SizeGroups, k_index: float = CPM_K, beta=CPM_BETA) -> float:
    """Phi_CPM of a gradation's size groups (the pan included), each group one class of
    size dbar = sqrt(upper·lower) and volume fraction psi (one aggregate density) [-]."""
    return packing_density(groups.dbar_mm, groups.psi, k_index, beta)


def mixture_fraction(phi_aggregate: float, gsb: float, gmm: float, pb_pct: float) -> float:
    """%Gmm/100 of a mixture whose aggregate fills ``phi_aggregate`` of its volume [-]:
    Phi·Gsb/(Gmm·Ps), Ps = 1 - Pb/100 (from VMA = 100 - Gmb·Ps/Gsb)."""
    return phi_aggregate * gsb / (gmm * (1.0 - pb_pct / 100.0))


def max_theoretical_gravity(gsb: float, gb: float, pb_pct: float) -> float:
    """Gmm of a mix with no absorbed binder, 100/(Ps/Gsb + Pb/Gb) [-]: the fallback when a
    mix design gives no Gmm (its effective gravity then equals Gsb)."""
    return 100.0 / ((100.0 - pb_pct) / gsb + pb_pct / gb)
