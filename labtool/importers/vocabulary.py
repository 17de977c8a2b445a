"""The labels labs write, in one place: every reader (SGC log, gravities, mix design) asks
this module what a label means, so that 'Mix No' or 'Max specific gravity' means the same in
every file kind.

Labels are matched on ``norm_label()`` of the cell (lower case, words only, units in brackets
kept as trailing words: 'Sample Weight (g)' -> 'sample weight g'). Each field has a pattern
and the spellings it is documented and tested with (docs/import-formats.md, one test file per
spelling in tests/import_layouts/); the spellings also give the nearest accepted label for a
message when a required field is missing (``nearest``).
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

from labtool.importers.cells import norm_label


@dataclass(frozen=True)
class Field:
    key: str
    label: str
    """How messages name the field."""
    pattern: re.Pattern
    spellings: tuple[str, ...]
    """Spellings as a lab writes them (documented, each with a test file)."""

    def matches(self, cell) -> bool:
        return bool(self.pattern.match(norm_label(cell)))


_WEIGHT = r"(mass|weight|wt|wgt)"
_NOT_WATER_OR_SSD = r"(?!.*\b(water|submerged|ssd|surface|saturated)\b)"

FIELDS: tuple[Field, ...] = (
    Field("specimen_id", "Specimen ID",
          re.compile(r"^(specimen|sample|spec)( id| no| number| name)?$|^id$"),
          ("Specimen ID", "Sample ID", "Specimen No", "Spec ID")),
    Field("mix_id", "Mix ID",
          re.compile(r"^(mix|mix design|mixture|job mix|jmf)( id| name| no| number)?$"),
          ("Mix ID", "Mix No", "Mix", "Mix design", "JMF")),
    Field("mass_in_water", "Mass in water (g)",
          re.compile(rf"^((specimen|sample) )?{_WEIGHT}( in| under)? water\b|^submerged( {_WEIGHT})?\b|^{_WEIGHT} submerged\b"),
          ("Mass in water", "Weight in water", "Wt in water", "Submerged", "Submerged mass")),
    Field("mass_ssd", "SSD mass (g)",
          re.compile(rf"^((specimen|sample) )?(ssd|surface dry|saturated surface dry)( {_WEIGHT})?\b|"
                     rf"^{_WEIGHT}( in)? (ssd|surface dry|saturated surface dry)\b"),
          ("SSD mass", "Mass SSD", "Wt SSD", "Surface dry", "Saturated surface dry mass")),
    Field("mass", "Mass (g)",
          re.compile(rf"^{_NOT_WATER_OR_SSD}((specimen|sample|dry) )?(dry )?{_WEIGHT}( in air)?( dry)?"
                     rf"( of (the )?(specimen|sample))?( g| kg| gr| gram| grams| lb| lbs)?$"),
          ("Mass", "Sample Weight", "Weight", "Wt", "Specimen mass", "Dry weight", "Wt in air", "Mass in air")),
    Field("diameter", "Diameter (mm)", re.compile(r"^(mould |mold |specimen )?(diameter|dia)\b"),
          ("Diameter", "Mould diameter", "Dia")),
    Field("pressure", "Pressure (kPa)", re.compile(r"^(ram |vertical |consolidation )?pressure\b"),
          ("Pressure", "Ram pressure", "Vertical pressure")),
    Field("angle", "Angle (deg)", re.compile(r"^(internal |external |gyration |gyratory )?angle\b"),
          ("Angle", "Internal angle", "Gyration angle")),
    Field("date", "Date", re.compile(r"^(test |compaction )?date$|^compacted on$"),
          ("Date", "Test date", "Compaction date", "Compacted on")),
    Field("gyration_target", "Gyration target",
          re.compile(r"^(gyration target|target gyrations|gyrations target|target|n design|ndes|design gyrations|"
                     r"number of gyrations target)\b"),
          ("Gyration target", "Target gyrations", "Ndes", "Design gyrations")),
    Field("gmb", "Gmb",
          re.compile(r"^(measured )?(gmb|bulk specific gravity|bulk sp gr|bulk sg)\b(?! of agg)"),
          ("Gmb", "Bulk specific gravity", "Bulk Sp Gr", "Measured Gmb")),
    Field("temperature", "Temperature (°C)", re.compile(r"^(compaction |mould |mold |specimen )?temp(erature)?\b"),
          ("Compaction temperature", "Temperature", "Temp")),
    Field("compactor", "Compactor",
          re.compile(r"^(gyratory |sgc )?compactor( id| no| number| serial| serial no| name)?$|^sgc (id|no|number|serial)$"),
          ("Compactor", "Compactor ID", "SGC ID")),
    Field("operator", "Operator",
          re.compile(r"^(operator|technician|tech|compacted by)( name| id)?$"),
          ("Operator", "Technician", "Compacted by")),
    Field("gmm", "Gmm",
          re.compile(r"^(gmm|max(imum)? (theoretical )?(specific gravity|sp gr|sg)|theoretical max(imum)? specific gravity|"
                     r"rice( specific gravity| gravity| sg)?)\b"),
          ("Gmm", "Max specific gravity", "Maximum specific gravity", "Theoretical maximum specific gravity",
           "Rice", "Max Sp Gr")),
    Field("gyration", "Gyration",
          re.compile(r"^(gyration|gyrations|gyr|n|no of gyrations|number of gyrations|gyration number|"
                     r"cycle|cycles|rev|revs|revolution|revolutions)( no| number| count| n)?$"),
          ("Gyration", "Gyration No.", "Gyrations", "N", "Number of gyrations", "Cycle", "Rev", "Revolutions",
           "Gyration count")),
    Field("height", "Height (mm)",
          re.compile(r"^((specimen|sample) )?(height|h|ht|hgt|hght)( mm| in| inch| inches)?$"),
          ("Height (mm)", "Ht (mm)", "Hgt", "H", "Specimen height", "Sample height", "Height (in)")),
)

_BINDER = r"(binder|asphalt|ac|pb)( content)?"
PRODUCTION_FIELDS: tuple[Field, ...] = (
    Field("lot", "Lot", re.compile(r"^lot( no| number)?$"), ("Lot", "Lot no.", "Lot number")),
    Field("sublot", "Sublot", re.compile(r"^sub ?lot( no| number)?$"), ("Sublot", "Sub-lot", "Sublot no.")),
    Field("binder_measured", "Measured binder content (%)",
          re.compile(rf"^(measured|uncorrected|ignition|oven) {_BINDER}\b|^{_BINDER} (measured|uncorrected)\b"),
          ("Measured binder content (%)", "Uncorrected binder content", "Ignition AC (%)", "AC measured")),
    Field("calibration_factor", "Calibration factor (%)",
          re.compile(r"^((ignition|oven|binder|ac) )?(calibration|cal) factor\b|^(cf|c f)( pct)?$"),
          ("Calibration factor (%)", "Cal factor", "Ignition calibration factor", "CF")),
    Field("binder_corrected", "Corrected binder content (%)",
          re.compile(rf"^corrected {_BINDER}\b|^{_BINDER} corrected\b"),
          ("Corrected binder content (%)", "Corrected AC", "AC corrected")),
)
"""The columns of a production sample sheet (ignition oven, AASHTO T 308, and gradation)
beyond the shared ones; 'Lot' and 'Sublot' are also log metadata rows (labtool.qc.pwl)."""
FIELDS = FIELDS + PRODUCTION_FIELDS

BY_KEY = {f.key: f for f in FIELDS}

LOG_METADATA = ("specimen_id", "mix_id", "mass_in_water", "mass_ssd", "mass", "diameter", "pressure", "angle",
                "date", "gyration_target", "gmb", "temperature", "compactor", "operator", "gmm")
"""The label/value rows of an SGC log, in the order they are tried (first match wins: the
mass in water and SSD before the dry mass)."""


def field_of(cell, keys: tuple[str, ...] = LOG_METADATA) -> str | None:
    """The key of the first field among ``keys`` whose pattern matches the label, else None.

    Parameters
    ----------
    cell : Cell
        A label as written.
    keys : tuple of str

    Returns
    -------
    str or None
    """
    norm = norm_label(cell)
    return next((k for k in keys if BY_KEY[k].pattern.match(norm)), None)


def nearest(key: str, seen: list[str]) -> tuple[str, str] | None:
    """The label among ``seen`` closest to an accepted spelling of field ``key``, and that
    spelling (difflib ratio of the normalised labels, at least 0.6), else None.

    Parameters
    ----------
    key : str
    seen : list of str
        Labels the reader saw and did not recognise.

    Returns
    -------
    tuple of (seen label, accepted spelling) or None
    """
    best = None
    spellings = {norm_label(s): s for s in BY_KEY[key].spellings}
    for label in seen:
        norm = _without_units(norm_label(label))
        for close in difflib.get_close_matches(norm, list(spellings), n=1, cutoff=0.6):
            ratio = closeness(label, spellings[close])
            if best is None or ratio > best[0]:
                best = (ratio, label, spellings[close])
    return None if best is None else (best[1], best[2])


def closeness(label: str, spelling: str) -> float:
    """How alike a label and a spelling are (difflib ratio of the normalised words, units left out)."""
    return difflib.SequenceMatcher(None, _without_units(norm_label(label)), norm_label(spelling)).ratio()


_UNIT_WORDS = {"g", "kg", "mm", "in", "kpa", "deg", "c", "f"}


def _without_units(norm: str) -> str:
    words = norm.split()
    while len(words) > 1 and words[-1] in _UNIT_WORDS:
        words.pop()
    return " ".join(words)


def missing_hint(key: str, seen: list[str], unknown: list[str]) -> str:
    """The end of a 'missing FIELD' message: the labels seen in the block and, among the
    ``unknown`` ones (no field's), the one nearest an accepted spelling ('' when nothing was seen)."""
    if not seen:
        return ""
    shown = ", ".join(f"'{s}'" for s in seen[:8]) + (f" and {len(seen) - 8} more" if len(seen) > 8 else "")
    close = nearest(key, unknown)
    near = f"; '{close[0]}' is nearest to the accepted '{close[1]}'" if close else ""
    return f" (labels seen in this block: {shown}{near})"
