"""Superpave volumetric relations (AASHTO R 35 / M 323; docs/volumetrics.md).

One plain function per relation, scalars in, scalar out. Percentages are percent by
total mix mass (``pb_pct``, ``pba_pct`` by aggregate mass) or by volume (``va_pct``,
``vma_pct``, ``vfa_pct``); specific gravities (G*) are dimensionless.

Symbols: Pb binder content, Ps = 100 - Pb aggregate content, Gb binder, Gsb aggregate
bulk, Gse aggregate effective, Gmm maximum, Gmb bulk specific gravity of the compacted mix.
"""

from __future__ import annotations

from labtool.records import Gradation

NMAS_RETAINED_PCT = 10.0
"""NMAS: one sieve larger than the first sieve that retains more than this (cumulative %)."""


def aggregate_content_pct(pb_pct: float) -> float:
    """Ps = 100 - Pb [% by total mix mass]."""
    return 100.0 - pb_pct


def effective_gravity(gmm: float, pb_pct: float, gb: float) -> float:
    """Effective specific gravity of the aggregate, Gse = Ps / (100/Gmm - Pb/Gb).

    The Rice test's voidless mix volume, less the binder volume, is the volume the
    aggregate occupies including the pores binder does not reach.
    """
    return aggregate_content_pct(pb_pct) / (100.0 / gmm - pb_pct / gb)


def gmm_at_binder_content(pb_pct: float, gse: float, gb: float) -> float:
    """Gmm at another binder content, Gmm = 100 / (Ps/Gse + Pb/Gb).

    Holds while Gse stays constant with Pb (the usual R 35 assumption when a lab runs
    one Rice test and estimates Gmm at the other trial binder contents).
    """
    return 100.0 / (aggregate_content_pct(pb_pct) / gse + pb_pct / gb)


def absorbed_binder_pct(gse: float, gsb: float, gb: float) -> float:
    """Absorbed binder Pba = 100·Gb·(Gse - Gsb)/(Gse·Gsb) [% by aggregate mass]."""
    return 100.0 * gb * (gse - gsb) / (gse * gsb)


def effective_binder_pct(pb_pct: float, pba_pct: float) -> float:
    """Effective binder Pbe = Pb - Pba·Ps/100 [% by total mix mass]."""
    return pb_pct - pba_pct * aggregate_content_pct(pb_pct) / 100.0


def air_voids_pct(gmm: float, gmb: float) -> float:
    """Air voids Va = 100·(Gmm - Gmb)/Gmm [% by volume]."""
    return 100.0 * (gmm - gmb) / gmm


def vma_pct(gmb: float, gsb: float, pb_pct: float) -> float:
    """Voids in the mineral aggregate VMA = 100 - Gmb·Ps/Gsb [% by volume]."""
    return 100.0 - gmb * aggregate_content_pct(pb_pct) / gsb


def gsb_from_vma(gmm: float, va_pct: float, pb_pct: float, vma_pct: float) -> float:
    """Aggregate bulk gravity a job-mix formula implies, Gsb = Gmm·(1 - Va/100)·(100 - Pb)/(100 - VMA)
    [-]: :func:`vma_pct` solved for Gsb with Gmb = Gmm·(1 - Va/100) (for a JMF that gives VMA
    and Va at Ndes but no Gsb)."""
    gmb = gmm * (1.0 - va_pct / 100.0)
    return gmb * aggregate_content_pct(pb_pct) / (100.0 - vma_pct)


def vfa_pct(vma: float, va: float) -> float:
    """Voids filled with asphalt VFA = 100·(VMA - Va)/VMA [% of VMA]."""
    return 100.0 * (vma - va) / vma


def dust_proportion(p0075_pct: float, pbe_pct: float) -> float:
    """Dust proportion DP = P0.075/Pbe (percent passing 0.075 mm over effective binder)."""
    return p0075_pct / pbe_pct


def gmb_from_pct_gmm(gmm: float, pct_gmm: float) -> float:
    """Gmb = Gmm·%Gmm/100: the bulk gravity a corrected %Gmm value stands for."""
    return gmm * pct_gmm / 100.0


def passing_at(gradation: Gradation, sieve_mm: float, tol_mm: float = 1e-6) -> float | None:
    """Percent passing the given sieve, or ``None`` when the gradation lacks that sieve."""
    for size, passing in zip(gradation.sieve_mm, gradation.pct_passing):
        if abs(size - sieve_mm) <= tol_mm:
            return float(passing)
    return None


def nmas_mm(gradation: Gradation, retained_pct: float = NMAS_RETAINED_PCT) -> float | None:
    """Nominal maximum aggregate size [mm] from a gradation.

    One sieve larger than the first sieve (coarsest first) whose cumulative retained
    share, 100 - passing, exceeds ``retained_pct``. ``None`` when no sieve retains that
    much, or when the coarsest sieve already does (no larger sieve to name).
    """
    for i, passing in enumerate(gradation.pct_passing):
        if 100.0 - passing > retained_pct:
            return float(gradation.sieve_mm[i - 1]) if i > 0 else None
    return None
