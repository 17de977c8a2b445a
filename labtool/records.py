"""Plain records passed between the store, the model, volumetrics and reports.

The store builds these from SQLite rows; the model, volumetrics and report code take them
as input and never touch SQLite themselves (data flow: importers -> store -> records ->
volumetrics / model / calibration -> report).

Units are in the field names: ``_mm`` millimetres, ``_pct`` percent, ``_g`` grams,
``_pa_s`` pascal-seconds, ``_kpa`` kilopascals, ``_deg`` degrees. Specific gravities (G*)
are dimensionless.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

DEFAULT_BINDER_VISCOSITY_PA_S = 0.28
"""Superpave compacts where the binder viscosity is 0.28 +/- 0.03 Pa·s (docs/volumetrics.md)."""


@dataclass(frozen=True)
class Gradation:
    """Percent passing by sieve, coarsest sieve first (sieve sizes strictly decreasing).

    The pan is implicit: everything passing the finest sieve.
    """

    sieve_mm: tuple[float, ...]
    pct_passing: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.sieve_mm) != len(self.pct_passing):
            raise ValueError("sieve_mm and pct_passing must have the same length")


@dataclass(frozen=True)
class Mix:
    """A mix design as stored. ``None`` means the lab did not give the value."""

    id: str
    gradation: Gradation | None = None
    pb_pct: float | None = None
    """Binder content, percent by total mix mass."""
    gb: float | None = None
    """Binder specific gravity."""
    gsb: float | None = None
    """Bulk specific gravity of the combined aggregate."""
    gse: float | None = None
    """Effective specific gravity of the aggregate, when the lab reports one."""
    gmm: float | None = None
    """Theoretical maximum specific gravity of the mix (mean of its Rice results)."""
    nmas_mm: float | None = None
    binder_grade: str | None = None
    binder_viscosity_pa_s: float = DEFAULT_BINDER_VISCOSITY_PA_S
    """Binder viscosity at the compaction temperature."""
    binder_viscosity_defaulted: bool = True
    ndes: int | None = None
    traffic_mesal: float | None = None
    """Design traffic, million ESALs over 20 years."""
    r50_override_mm: float | None = None
    """Median radius to use instead of the computed one (reproduces the paper's Table 1)."""
    notes: str | None = None
    extra: dict = field(default_factory=dict)
    """Other values the mix file carried (for example the FHWA JMF's as-built values)."""
    design_id: str | None = None
    """The trial series the mix belongs to: mixes of one design share the aggregate blend
    and differ in binder content."""


@dataclass(frozen=True)
class SpecimenCurve:
    """One compacted specimen and its densification curve.

    ``pct_gmm`` is corrected %Gmm at each gyration (AASHTO T 312: 100·C·Gmb_est(N)/Gmm; docs/volumetrics.md).
    For curve-only specimens (the compactor software already converted heights), the height
    and Gmb_est arrays are ``None``.
    """

    id: str
    mix_id: str
    gyration: np.ndarray
    """Gyration numbers, strictly increasing (an N = 0 row is allowed)."""
    pct_gmm: np.ndarray
    height_mm: np.ndarray | None = None
    gmb_est: np.ndarray | None = None
    gmb: float | None = None
    """Measured bulk specific gravity of the specimen at the end of compaction."""
    gmm: float | None = None
    """Gmm used for this specimen's %Gmm."""
    correction: float | None = None
    """Correction factor C = Gmb_measured / Gmb_est(N_final)."""
    mass_g: float | None = None
    diameter_mm: float | None = None
    pressure_kpa: float | None = None
    angle_deg: float | None = None
    gyration_target: int | None = None
    flags: tuple[str, ...] = ()

    @property
    def phi_mix(self) -> np.ndarray:
        """Mixture volume fraction phi_mix = %Gmm/100 at each gyration."""
        return self.pct_gmm / 100.0


INCOMPLETE_FLAG = "incomplete:"
"""How the flag of a log that ends before its gyration target starts."""


def incomplete_sentence(last_gyration: int | None, target: int | None) -> str | None:
    """'incomplete: the log ends at gyration 59 before its target of 160' when a log stops
    short of its gyration target, else None (also when the log gives no target)."""
    if target is None or last_gyration is None or last_gyration >= target:
        return None
    return f"{INCOMPLETE_FLAG} the log ends at gyration {last_gyration} before its target of {target}"


def natural_key(text) -> list | tuple:
    """Sort key that reads digit runs as numbers: LAB12-2 before LAB12-10 (ids everywhere).
    A tuple of ids (mix, specimen) sorts by each in turn."""
    if isinstance(text, tuple):
        return [natural_key(t) for t in text]
    parts = re.split(r"(\d+)", str(text))
    # Text at even positions, numbers at odd ones, so two keys never compare a str with an
    # int; the raw text breaks ties (case, leading zeros) after the parts.
    return (tuple(int(t) if i % 2 else t.casefold() for i, t in enumerate(parts)), str(text))


def natural_sorted(ids, key=None) -> list:
    """``sorted`` in natural order; ``key`` picks the id out of each item."""
    return sorted(ids, key=(lambda x: natural_key(key(x))) if key else natural_key)

