"""What the readers produce: plain records of what a file says, with where it said it.

Readers check each value against what the lab could have meant (plausible ranges, units)
and report problems with their location; they compute nothing from the model. The store
writes these records as they are.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from labtool.errors import Problem


@dataclass(frozen=True)
class Where:
    file: str
    sheet: str | None = None
    row: int | None = None
    column: str | None = None

    def problem(self, message: str, row: int | None = None, column: str | None = None) -> Problem:
        return Problem(self.file, message, self.sheet, row if row is not None else self.row,
                       column if column is not None else self.column)


OPTIONAL_MIX_FIELDS = ("design_id",)
OPTIONAL_SPECIMEN_FIELDS = ("compaction_temp_c", "compactor_id", "operator")
OPTIONAL_GMB_FIELDS = ("lot", "sublot")
"""Fields added after the first stores were written: hashed only when given, so that a
record imported before them keeps its content hash."""


def _content(record, optional: tuple[str, ...]) -> dict:
    d = asdict(record)
    d.pop("where")
    for key in optional:
        if d.get(key) is None:
            d.pop(key, None)
    return d


@dataclass
class ParsedMix:
    id: str
    where: Where
    sieves: list[tuple[float, float]] = field(default_factory=list)
    """(sieve size mm, percent passing), coarsest first."""
    nmas_mm: float | None = None
    pb_pct: float | None = None
    gb: float | None = None
    gsb: float | None = None
    gse: float | None = None
    binder_grade: str | None = None
    binder_viscosity_pa_s: float | None = None
    traffic_mesal: float | None = None
    ndes: int | None = None
    r50_override_mm: float | None = None
    notes: str | None = None
    extra: dict = field(default_factory=dict)
    design_id: str | None = None
    """The trial series this mix belongs to (mixes of one design differ in Pb)."""

    def content(self) -> dict:
        return _content(self, OPTIONAL_MIX_FIELDS)


@dataclass
class ParsedGyration:
    n: int
    height_mm: float | None
    pct_gmm_reported: float | None
    extra: dict | None = None


@dataclass
class ParsedSpecimen:
    id: str
    mix_id: str
    where: Where
    curve_kind: str  # 'heights' or 'pct_gmm'
    gyrations: list[ParsedGyration]
    mass_g: float | None = None
    diameter_mm: float | None = None
    pressure_kpa: float | None = None
    angle_deg: float | None = None
    compacted_on: str | None = None
    gyration_target: int | None = None
    extra_columns: list[str] = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    """Label/value rows of the log that name no field above (e.g. 'Final height (mm)' in a
    footer), as written."""
    mix_where: Where | None = None
    """Where the log names its mix (the Mix ID cell)."""
    compaction_temp_c: float | None = None
    compactor_id: str | None = None
    operator: str | None = None

    def content(self) -> dict:
        d = _content(self, OPTIONAL_SPECIMEN_FIELDS)
        d.pop("mix_where")
        if not d["metadata"]:
            d.pop("metadata")  # a log without extra labels hashes as it did before they were kept
        return d


@dataclass
class ParsedGmm:
    mix_id: str
    sample: str
    method: str  # 'value', 'bowl', 'flask'
    gmm: float
    where: Where
    mass_dry_g: float | None = None
    mass_in_water_g: float | None = None
    mass_flask_water_g: float | None = None
    mass_flask_sample_water_g: float | None = None
    sample_numbered: bool = False
    """True when the Sample cell was empty and the sample id is the row's count in the file."""

    def content(self) -> dict:
        d = asdict(self)
        d.pop("where")
        d.pop("sample_numbered")
        return d


@dataclass
class ParsedGmb:
    specimen_id: str
    method: str  # 'value', 'ssd'
    gmb: float
    where: Where
    mass_dry_g: float | None = None
    mass_ssd_g: float | None = None
    mass_in_water_g: float | None = None
    absorption_pct: float | None = None
    mix_id: str | None = None
    lot: str | None = None
    sublot: str | None = None
    """The specimen's lot and sublot as a bench sheet names them (hashed only when given)."""

    def content(self) -> dict:
        d = _content(self, OPTIONAL_GMB_FIELDS)
        d.pop("mix_id")
        return d


@dataclass
class ParsedSample:
    """One production sample: the ignition-oven binder content as measured and the oven's
    calibration factor (AASHTO T 308; corrected = measured − factor, computed when shown),
    and the gradation of the recovered aggregate."""

    mix_id: str
    sample: str
    where: Where
    sampled_on: str | None = None
    """YYYY-MM-DD."""
    lot: str | None = None
    sublot: str | None = None
    binder_measured_pct: float | None = None
    """Binder content as the oven measured it, % by mass of mix."""
    calibration_factor_pct: float | None = None
    """The oven's calibration factor for the mix, % (subtracted from the measured value)."""
    sieves: list[tuple[float, float]] = field(default_factory=list)
    """(sieve size mm, percent passing), coarsest first."""

    def content(self) -> dict:
        return _content(self, ())


@dataclass
class ParsedFile:
    """Everything one file holds, and what is wrong with it."""

    file: str
    kind: str
    sha256: str
    mixes: list[ParsedMix] = field(default_factory=list)
    specimens: list[ParsedSpecimen] = field(default_factory=list)
    gmm: list[ParsedGmm] = field(default_factory=list)
    gmb: list[ParsedGmb] = field(default_factory=list)
    samples: list[ParsedSample] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)

    def row_counts(self) -> dict:
        return {
            "mixes": len(self.mixes),
            "specimens": len(self.specimens),
            "gyrations": sum(len(s.gyrations) for s in self.specimens),
            "gmm_results": len(self.gmm),
            "gmb_results": len(self.gmb),
            **({"production_samples": len(self.samples)} if self.samples else {}),
        }


def content_hash(content: dict) -> str:
    """sha256 of a record's content in canonical JSON: equal content, equal hash."""
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()
