"""Eq. 10, terminal reading: each mix compacts from phi0 toward a terminal density of its own.

The paper adds the two mechanisms' volume fractions (Eq. 10: phi = phi_vp + xi·dphi_rp), so
the final density is proportional to phi0 and blind to the mix's volumetrics. The data say
otherwise: replicates of one mix converge (within an FHWA mix %Gmm at N = 50 moves 0.31 per
1 %Gmm of %Gmm at N = 0), and a mix's late density follows its aggregate packing and binder
content. The terminal reading keeps the mechanisms as the *rate* of compaction and takes the
*amplitude* from the mix design:

    phi_u(N) = phi0 + (phi_T - phi0)·P(N)                                   (Eq. 10, terminal)
    P(N)     = w·x(N)/h0 + (1 - w)·xi(N)·dphi_rp(N)/(1.5·A)                 (Eqs. 4, 7-9)
    phi_T    = c_T·Phi_CPM·Gsb/(Gmm·Ps)                                      (terminal density)
    phi(N)   = voids bound of phi_u (docs/model.md, "the air-voids bound")

x(N)/h0 is the share of the coating gap the visco-plastic cell has closed (Eq. 4, 0 at N = 0,
1 as N grows); xi·dphi_rp/(1.5·A) the share of Eq. 7-9's rearrangement done (xi tends to 1.5,
dphi_rp to A, so A cancels). P runs from 0 to 1; w (``progress_weight``) shares it between the
mechanisms. phi_T is the mixture fraction of a mix whose aggregate skeleton packs at c_T times
its compressible-packing density Phi_CPM (labtool.model.packing). Since VMA = Va + Vbe,
100·(1 - phi_T) reads as a terminal VMA, 100·(1 - c_T·Phi_CPM), less the effective binder
volume: denser as the gradation packs tighter and as Pb rises (Gmm falls). Fitted, phi_T is
an asymptote of the progress law, not a reachable state: c_T ≈ 1.26 puts it above 1 for real
mixes (1.08-1.10), and near 100 %Gmm the air-voids bound, not phi_T, sets the curve; what
carries from mix to mix is phi_T's dependence on the gradation, Pb, Gsb and Gmm. docs/model.md ("Eq. 10, terminal
reading") gives the measured effect and the choice of each piece.
"""

from __future__ import annotations

import numpy as np

from .redistribution import xi


def vp_progress(gap_m, h0_m: float):
    """Share of the coating gap closed by the visco-plastic cell, x/h0 = 1 - D/h0 [-] (Eq. 4).

    Parameters
    ----------
    gap_m : array_like
        Gap D(N) between the two coarse grains [m] (h0 at N = 0, decaying toward 0).
    h0_m : float
        Initial gap h0 = 2·delta_c [m].
    """
    return 1.0 - np.asarray(gap_m, dtype=float) / h0_m


def rp_progress(gyration, tau_rp, dphi_rp, rp_a: float):
    """Share of the rearrangement done, xi(N)·dphi_rp(N)/(1.5·A) [-] (Eqs. 7-9): 0 at N = 0,
    1 in the limit (xi -> 1.5, dphi_rp -> A).

    Parameters
    ----------
    gyration : array_like
        N [gyrations].
    tau_rp : float or array_like
        Eq. 9's balancing point [gyrations].
    dphi_rp : array_like
        Eq. 8 at each N with amplitude ``rp_a`` [-].
    rp_a : float
        Eq. 7's amplitude A [-] (> 0).
    """
    return xi(gyration, tau_rp) * np.asarray(dphi_rp, dtype=float) / (1.5 * rp_a)


def progress(vp_share, rp_share, weight: float):
    """P(N) = w·(visco-plastic share) + (1 - w)·(rearrangement share) [-], w in [0, 1]."""
    return weight * np.asarray(vp_share, dtype=float) + (1.0 - weight) * np.asarray(rp_share, dtype=float)


def terminal_fraction(packing_index: float, terminal_c: float) -> float:
    """phi_T = c_T·Phi_CPM·Gsb/(Gmm·Ps) [-]: the terminal mixture fraction, given the mix's
    packing index Phi_CPM·Gsb/(Gmm·Ps) (:func:`labtool.model.packing.mixture_fraction`).
    It may exceed 1 (an asymptote of the progress law); the air-voids bound holds the curve
    below 1."""
    return terminal_c * packing_index


def unbounded_curve(phi0, phi_terminal, progress_n):
    """phi_u(N) = phi0 + (phi_T - phi0)·P(N) [-], before the air-voids bound (broadcasts)."""
    phi0 = np.asarray(phi0, dtype=float)
    return phi0 + (np.asarray(phi_terminal, dtype=float) - phi0) * np.asarray(progress_n, dtype=float)
