"""Last checks of a parsed file before anything reaches the store: id rules, a plausible
range for every stored number, text the exporters can write, and look-alike ids.

The readers check what they read where they read it; these checks run on the records they
produce, whatever reader produced them, so that no file layout can carry an absurd value or
an unusable id into the store. The rules and ranges are listed in docs/import-formats.md
("Limits").

Id rules (mix, specimen and Gmm sample ids):
- at most :data:`MAX_ID_CHARS` characters;
- letters, digits, marks, punctuation, symbols and plain spaces (U+0020) only: no control
  characters (``A\\x01B``, escape sequences), no invisible or format characters (zero-width
  space, joiners, bidirectional controls, soft hyphen, fillers), no other spaces;
- stored in Unicode NFC (an id typed with decomposed accents is the same id);
- an id that only looks like another one (Cyrillic or Greek letters, case, 0/O, 1/l,
  dashes) is imported with a warning naming the id it resembles.
"""

from __future__ import annotations

import math
import unicodedata

from labtool.errors import Problem
from labtool.importers import limits
from labtool.importers.parsed import ParsedFile, Where
from labtool.records import incomplete_sentence

MAX_ID_CHARS = 64
"""A specimen or mix id longer than this is a pasted paragraph, not an id."""
MAX_TEXT_CHARS = 2000
"""Notes, binder grades and other text fields."""

INVISIBLE_LETTERS = {"\u115f", "\u1160", "\u3164", "\uffa0", "\u2800"}
"""Characters Unicode counts as letters or symbols that show as blank (Hangul fillers,
the blank Braille pattern)."""


def shown(text: str, limit: int = 40) -> str:
    """An id as a message may print it: control and invisible characters escaped, long ids
    cut (a 5-million-character id must not become a 5-million-character message)."""
    cut = text[:limit]
    out = "".join(c if unicodedata.category(c)[0] not in "CZ" or c == " " else f"\\u{ord(c):04x}" for c in cut)
    return out + (f"… ({len(text):,} characters)" if len(text) > limit else "")


def _bad_character(text: str, free_text: bool = False) -> str | None:
    for c in text:
        cat = unicodedata.category(c)
        if free_text and (c in "\n\t" or cat == "Zs"):
            continue
        if cat[0] == "C" or (cat[0] == "Z" and c != " ") or c in INVISIBLE_LETTERS:
            name = unicodedata.name(c, "control character" if cat == "Cc" else "unnamed character")
            kind = "a control character" if cat == "Cc" else "an invisible or format character" if cat != "Zs" else "a special space"
            return f"holds {kind}, U+{ord(c):04X} ({name})"
    return None


def id_problem(text: str) -> str | None:
    """What is wrong with an id by the rules above (None: nothing)."""
    if len(text) > MAX_ID_CHARS:
        return f"is {len(text):,} characters long; expected at most {MAX_ID_CHARS}"
    bad = _bad_character(text)
    if bad is not None:
        return f"{bad}; expected letters, digits, punctuation and plain spaces only"
    return None


def text_problem(text: str) -> str | None:
    if len(text) > MAX_TEXT_CHARS:
        return f"is {len(text):,} characters long; expected at most {MAX_TEXT_CHARS:,}"
    bad = _bad_character(text, free_text=True)
    if bad is not None:
        return f"{bad}; expected printable text"
    return None


# ---------------------------------------------------------------------- records

_ID_FIELDS = {
    "mixes": ("mix", ("id", "design_id")),
    "specimens": ("specimen", ("id", "mix_id")),
    "gmm": ("Gmm result", ("mix_id", "sample")),
    "gmb": ("Gmb result", ("specimen_id", "mix_id")),
    "samples": ("production sample", ("mix_id", "sample")),
}
_TEXT_FIELDS = {"mixes": ("binder_grade", "notes"), "specimens": ("compacted_on", "compactor_id", "operator"),
                "gmm": ("method",), "gmb": ("method", "lot", "sublot"), "samples": ("lot", "sublot")}

_RANGES = {
    # record list -> field -> (low, high, what, unit)
    "mixes": {
        "nmas_mm": (*limits.NMAS_RANGE_MM, "NMAS", "mm"),
        "pb_pct": (*limits.BINDER_CONTENT_RANGE_PCT, "Pb", "% of mix"),
        "gb": (*limits.GB_RANGE, "Gb", ""),
        "gsb": (*limits.SPECIFIC_GRAVITY_RANGE, "Gsb", ""),
        "gse": (*limits.SPECIFIC_GRAVITY_RANGE, "Gse", ""),
        "binder_viscosity_pa_s": (*limits.BINDER_VISCOSITY_RANGE_PA_S, "binder viscosity", "Pa·s"),
        "traffic_mesal": (*limits.TRAFFIC_RANGE_MESAL, "design traffic", "M ESALs"),
        "ndes": (*limits.NDES_RANGE, "Ndes", "gyrations"),
        "r50_override_mm": (*limits.R50_RANGE_MM, "r50", "mm"),
    },
    "specimens": {
        "mass_g": (*limits.MASS_RANGE_G, "specimen mass", "g"),
        "diameter_mm": (*limits.DIAMETER_RANGE_MM, "diameter", "mm"),
        "pressure_kpa": (*limits.PRESSURE_RANGE_KPA, "pressure", "kPa"),
        "angle_deg": (*limits.ANGLE_RANGE_DEG, "angle", "degrees"),
        "gyration_target": (1, limits.MAX_GYRATIONS, "gyration target", "gyrations"),
        "compaction_temp_c": (*limits.COMPACTION_TEMPERATURE_RANGE_C, "compaction temperature", "°C"),
    },
    "gmm": {
        "gmm": (*limits.SPECIFIC_GRAVITY_RANGE, "Gmm", ""),
        "mass_dry_g": (*limits.GRAVITY_MASS_RANGE_G, "dry mass", "g"),
        "mass_in_water_g": (*limits.GRAVITY_MASS_RANGE_G, "mass in water", "g"),
        "mass_flask_water_g": (*limits.GRAVITY_MASS_RANGE_G, "mass of flask and water", "g"),
        "mass_flask_sample_water_g": (*limits.GRAVITY_MASS_RANGE_G, "mass of flask, sample and water", "g"),
    },
    "samples": {
        "binder_measured_pct": (*limits.BINDER_CONTENT_RANGE_PCT, "measured binder content", "% of mix"),
        "calibration_factor_pct": (*limits.CALIBRATION_FACTOR_RANGE_PCT, "calibration factor", "% of mix"),
    },
    "gmb": {
        "gmb": (*limits.SPECIFIC_GRAVITY_RANGE, "Gmb", ""),
        "mass_dry_g": (*limits.GRAVITY_MASS_RANGE_G, "dry mass", "g"),
        "mass_ssd_g": (*limits.GRAVITY_MASS_RANGE_G, "SSD mass", "g"),
        "mass_in_water_g": (*limits.GRAVITY_MASS_RANGE_G, "mass in water", "g"),
        "absorption_pct": (*limits.ABSORPTION_RANGE_PCT, "water absorption", "%"),
    },
}
GYRATION_RANGES = {
    "n": (0, limits.MAX_GYRATIONS, "gyration", ""),
    "height_mm": (*limits.HEIGHT_RANGE_MM, "height", "mm"),
    "pct_gmm_reported": (*limits.PCT_GMM_RANGE, "%Gmm", "%"),
}


def value_range_problem(value, low: float, high: float, what: str, unit: str) -> str | None:
    """A message when ``value`` is not a finite number in [low, high] (None: fine)."""
    if value is None or isinstance(value, str):
        return None
    try:
        ok = math.isfinite(value) and low <= value <= high
    except (TypeError, OverflowError):
        ok = False
    if ok:
        return None
    u = f" {unit}" if unit else ""
    return f"{what} {value:g}{u} is outside the plausible range {low:g}–{high:g}{u}"


def _label(kind: str, rec) -> str:
    ident = getattr(rec, "id", None) or getattr(rec, "specimen_id", None) or getattr(rec, "mix_id", "")
    if kind == "samples":
        ident = f"{rec.mix_id} / {rec.sample}"
    return f"{_ID_FIELDS[kind][0]} '{shown(str(ident))}'"


def check_records(parsed: ParsedFile) -> list[Problem]:
    """Normalise ids to NFC (in place) and return every rule or range broken by a record
    of ``parsed``, located at the record."""
    problems: list[Problem] = []
    for kind, (what, id_fields) in _ID_FIELDS.items():
        for rec in getattr(parsed, kind):
            where: Where = rec.where
            for name in id_fields:
                value = getattr(rec, name)
                if not isinstance(value, str):
                    continue
                msg = id_problem(value)
                if msg is not None:
                    problems.append(where.problem(f"{what} id '{shown(value)}' {msg}"))
                    continue
                setattr(rec, name, unicodedata.normalize("NFC", value))
            for name in _TEXT_FIELDS.get(kind, ()):
                value = getattr(rec, name, None)
                if isinstance(value, str) and (msg := text_problem(value)) is not None:
                    problems.append(where.problem(f"{_label(kind, rec)}: {name.replace('_', ' ')} {msg}"))
            for name, (low, high, label, unit) in _RANGES[kind].items():
                msg = value_range_problem(getattr(rec, name, None), low, high, label, unit)
                if msg is not None:
                    problems.append(where.problem(f"{_label(kind, rec)}: {msg}; expected a value in {unit or 'its unit'}"))
    for kind, rec in [("mixes", m) for m in parsed.mixes] + [("samples", p) for p in parsed.samples]:
        for size, pct in rec.sieves:
            for msg in (value_range_problem(size, *limits.SIEVE_RANGE_MM, "sieve", "mm"),
                        value_range_problem(pct, 0.0, 100.0, "% passing", "%")):
                if msg is not None:
                    problems.append(rec.where.problem(f"{_label(kind, rec)}: {msg}"))
    for spec in parsed.specimens:
        for g in spec.gyrations:
            for name, (low, high, label, unit) in GYRATION_RANGES.items():
                msg = value_range_problem(getattr(g, name), low, high, label, unit)
                if msg is not None:
                    problems.append(spec.where.problem(f"{_label('specimens', spec)} at gyration {g.n}: {msg}"))
                    break
    return problems[:200]


# ---------------------------------------------------------------------- look-alikes

_LOOKALIKE = str.maketrans({
    # Cyrillic
    "а": "a", "в": "b", "е": "e", "ё": "e", "к": "k", "м": "m", "н": "h", "о": "o", "р": "p", "с": "c", "т": "t",
    "у": "y", "х": "x", "ѕ": "s", "і": "i", "ї": "i", "ј": "j", "һ": "h", "ԁ": "d", "ԛ": "q", "ԝ": "w", "ү": "y",
    # Greek
    "α": "a", "β": "b", "ε": "e", "η": "n", "ι": "i", "κ": "k", "μ": "u", "ν": "v", "ο": "o", "ρ": "p", "τ": "t",
    "υ": "u", "χ": "x", "ζ": "z",
    # digits and punctuation that pass for letters or for each other
    "0": "o", "1": "l", "|": "l", "‐": "-", "‑": "-", "‒": "-", "–": "-", "—": "-", "―": "-", "−": "-",
    "_": "-", "·": ".", "․": ".",
})


def skeleton(text: str) -> str:
    """What an id looks like: compatibility forms folded, case folded, look-alike letters of
    other scripts mapped to Latin, spaces dropped. Two different ids with one skeleton are
    easily mistaken for each other."""
    folded = unicodedata.normalize("NFKC", text).casefold().translate(_LOOKALIKE)
    return "".join(c for c in unicodedata.normalize("NFKD", folded) if not unicodedata.combining(c) and not c.isspace())


def incomplete_warnings(parsed: ParsedFile) -> list[Problem]:
    """A warning for each specimen whose log ends before its gyration target: it is stored,
    flagged, and left out of means and calibration (``labtool.store.status``)."""
    out = []
    for s in parsed.specimens:
        last = max((g.n for g in s.gyrations), default=None)
        if (short := incomplete_sentence(last, s.gyration_target)) is not None:
            out.append(s.where.problem(f"specimen {shown(s.id)}: {short}; stored flagged as incomplete: left out of "
                                       "the means (unless --include-flagged) and of calibration"))
    return out


def lookalike_warnings(files: list[ParsedFile], stored: dict[str, list[str]]) -> None:
    """Add a warning to each file for an id that looks like another, different id in the
    store or in the same command (``stored``: entity -> ids already in the store)."""
    for entity, kind in (("mix", "mixes"), ("specimen", "specimens")):
        known: dict[str, str] = {}
        for ident in stored.get(entity, []):
            known.setdefault(skeleton(ident), ident)
        for f in files:
            for rec in getattr(f, kind):
                key = skeleton(rec.id)
                other = known.get(key)
                if other is not None and other != rec.id:
                    differs = next(((a, b) for a, b in zip(rec.id, other) if a != b), None)
                    detail = ""
                    if differs is not None:
                        a, b = differs
                        detail = (f" ('{a}' U+{ord(a):04X} {unicodedata.name(a, '?')} where it has "
                                  f"'{b}' U+{ord(b):04X} {unicodedata.name(b, '?')})")
                    warning = rec.where.problem(
                        f"{entity} '{shown(rec.id)}' looks like {entity} '{shown(other)}'{detail}; imported as a "
                        "different id: check it is not a typo")
                    if warning not in f.warnings:  # a command may check the same files twice
                        f.warnings.append(warning)
                else:
                    known.setdefault(key, rec.id)


# ---------------------------------------------------------------------- text files

def trim_row(row: list) -> list:
    """A row without its trailing empty cells, so the work done on a row is bounded by what
    it holds (a CSV of mostly empty columns used to take 47 s for 50 MB)."""
    end = len(row)
    while end and row[end - 1] is None:
        end -= 1
    return row if end == len(row) else row[:end]


def strip_trailing_delimiters(lines: list[str], delimiter: str) -> list[str]:
    """Lines without the run of empty fields at their end (C speed, before the CSV reader
    makes an object of each). A line holding a quote is kept whole: its last delimiter may
    be inside a quoted field that continues on the next line."""
    strip = delimiter + " "
    return [ln if '"' in ln else ln.rstrip(strip) for ln in lines]


def split_lines(text: str) -> list[str]:
    """Lines of a text file: split at CR, LF or CRLF only. (``str.splitlines`` also splits
    at U+001C–U+001E, U+0085, U+2028 and U+2029, which silently cut a cell in two.)"""
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")[: None if not text.endswith(("\n", "\r")) else -1]
