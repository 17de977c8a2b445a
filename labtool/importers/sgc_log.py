"""SGC height logs: label/value metadata rows, a header row with a gyration column and a height
(or %Gmm) column, an optional units row, one row per gyration, optional label/value footer rows.

One sheet or file may hold several specimens, recognised by content:

- stacked: metadata block + table, again down the sheet; each metadata block (from its
  'Specimen ID' or 'Mix ID' row) starts a specimen, and the rows between a table and the next
  block are the first table's footer;
- side by side in one table: one metadata value column per specimen and one height column
  each (the Specimen ID above a height column goes with it, otherwise the k-th Specimen ID with
  the k-th height column); a height column may instead be headed by its specimen's id;
- side by side as separate tables: each gyration column of a header row starts a band of
  columns that is read as a log of its own.

See docs/import-formats.md for the recognised labels; templates/import/ holds a template.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from labtool.errors import column_letter
from labtool.importers import limits, vocabulary
from labtool.importers.dates import DateError, normalise_date
from labtool.importers.cells import INCH_MM, clean_text, is_number, norm_label, parse_number
from labtool.importers.parsed import ParsedGmb, ParsedGmm, ParsedGyration, ParsedSpecimen, Where
from labtool.importers.tables import Cell, Sheet
from labtool.volumetrics.density import gmb_ssd, ssd_absorption_pct

FOOTER_LIKE = ("temperature", "compactor", "operator")
"""Compaction-record rows that a log writes after its table as often as before it: between
two stacked blocks they stay with the block above (as other footer rows do)."""

GYRATION_HEADER = vocabulary.BY_KEY["gyration"].pattern
HEIGHT_HEADER = vocabulary.BY_KEY["height"].pattern
PCT_GMM_HEADER = re.compile(r"^(pct gmm|gmm pct|pct of gmm|percent gmm|corrected pct gmm|pct gmm corrected)$")
ACCEPTED_HEADERS = ("a gyration column ('Gyration', 'Gyration No.', 'N', 'Cycle', 'Rev') and a height column "
                    "('Height (mm)', 'Ht (mm)', 'Hgt', 'Specimen height', 'Height (in)') or a '%Gmm' column")

_LABEL_TEXT = re.compile(r"[A-Za-z]{3,}")
"""A cell with a word in it is a label, never a gyration number, a time or a date."""
_LETTER = re.compile(r"[A-Za-z]")
_NUMBER_TYPO = re.compile(r"^[\s\dOoIl.,+\-]*\d[\s\dOoIl.,+\-]*$")
"""A gyration cell that is a number with a typo ('1O0') is a bad data row, not a footer."""


def _unit_scale(label: str, quantity: str) -> tuple[float, str | None]:
    """Scale to the internal unit from the words in a label; (factor, error)."""
    words = set(label.split())
    if quantity == "length":
        if words & {"in", "inch", "inches"}:
            return INCH_MM, None
        return 1.0, None
    if quantity == "mass":
        if "kg" in words:
            return 1000.0, None
        if words & {"lb", "lbs"}:
            return 0.0, "mass in pounds is not accepted; expected grams (g) or kilograms (kg)"
        return 1.0, None
    if quantity == "pressure":
        if "mpa" in words:
            return 1000.0, None
        if "psi" in words:
            return 6.894757, None
        return 1.0, None
    return 1.0, None


def _meta_key(label: str) -> str | None:
    return vocabulary.field_of(label)


@dataclass
class Header:
    row: int
    """0-based row of the header."""
    gyrations: list[int]
    heights: list[int]
    pcts: list[int]
    named: dict[int, str] = field(default_factory=dict)
    """Height columns headed by their specimen's id: column -> id."""


def _label_values(row: list[Cell]) -> tuple[str, int, list[tuple[int, Cell]]] | None:
    """(label, label column, [(column, value), ...]) of a label/value row, else None."""
    cells: list[tuple[int, Cell]] = [(i, c) for i, c in enumerate(row) if c is not None]
    if not cells:
        return None
    i, label_cell = cells[0]
    values = cells[1:]
    label = str(label_cell)
    if not values and ":" in label:  # 'Specimen ID: S1' in one cell
        label, _, rest = label.partition(":")
        values = [(i, rest.strip())] if rest.strip() else []
    if is_number(label_cell) or not _LETTER.search(label):
        return None
    return " ".join(label.split()), i, values


def _ids_above(rows: list[list[Cell]], lo: int, hi: int) -> set[str]:
    for r in range(max(lo, hi - 60), hi):
        lv = _label_values(rows[r])
        if lv and _meta_key(lv[0]) == "specimen_id":
            return {t for _, v in lv[2] if (t := clean_text(v)) is not None}
    return set()


def _header_at(rows: list[list[Cell]], r: int, lo: int) -> Header | None:
    row = rows[r]
    if not any(isinstance(c, str) and _LETTER.search(c) for c in row):  # a row of numbers (most rows) is no header
        return None
    labels = [norm_label(c) if isinstance(c, str) else "" for c in row]
    gyr = [i for i, s in enumerate(labels) if GYRATION_HEADER.match(s)]
    if not gyr:
        return None
    heights = [i for i, s in enumerate(labels) if i not in gyr and HEIGHT_HEADER.match(s)]
    pcts = [i for i, s in enumerate(labels) if i not in gyr and PCT_GMM_HEADER.match(s)]
    named: dict[int, str] = {}
    if not heights and not pcts:
        ids = _ids_above(rows, lo, r)
        kinds = {}
        for i, c in enumerate(row):
            if i not in gyr and (found := _named_column(c, ids)) is not None:
                named[i], kinds[i] = found
        if not named:
            return None
        heights = sorted(i for i in named if kinds[i] == "height")
        pcts = sorted(i for i in named if kinds[i] == "pct")
    return Header(r, gyr, heights, pcts, named)


def _named_column(cell: Cell, ids: set[str]) -> tuple[str, str] | None:
    """(specimen id, 'height' or 'pct') of a column headed by a specimen id, alone ('S1') or
    with a height or %Gmm label ('S1 Height (mm)', 'Height (in) - S1', '%Gmm S1'); else None."""
    text = clean_text(cell)
    if text is None:
        return None
    for sid in sorted(ids, key=len, reverse=True):
        if text == sid:
            return sid, "height"
        if sid in text:
            rest = norm_label(text.replace(sid, " "))
            if HEIGHT_HEADER.match(rest):
                return sid, "height"
            if PCT_GMM_HEADER.match(rest):
                return sid, "pct"
    return None


def _header_words(cell: Cell, sid: str | None) -> str:
    """The normalised header of a column without the specimen id in it (for its unit)."""
    text = clean_text(cell) or ""
    return norm_label(text.replace(sid, " ") if sid else text)


def find_headers(rows: list[list[Cell]]) -> list[Header]:
    """Every per-gyration table header in the rows of a sheet (stacked or side-by-side
    specimens give several), top to bottom.

    Parameters
    ----------
    rows : list of list of Cell

    Returns
    -------
    list of Header
    """
    headers: list[Header] = []
    lo = 0
    for r in range(len(rows)):
        h = _header_at(rows, r, lo)
        if h is not None:
            headers.append(h)
            lo = r + 1
    return headers


def looks_like_sgc_log(sheet: Sheet) -> bool:
    """Whether a sheet holds an SGC height log (a gyration/height table header anywhere).

    Parameters
    ----------
    sheet : Sheet

    Returns
    -------
    bool
    """
    return any(_header_at(sheet.rows, r, 0) is not None for r in range(len(sheet.rows)))


def header_candidate(rows: list[list[Cell]]) -> tuple[int, list[str]] | None:
    """The row that looks most like a table header (text cells over rows of numbers), for a
    message about a sheet that was not recognised: (0-based row, its cells)."""
    for r in range(len(rows) - 1):
        texts = [t for c in rows[r] if (t := clean_text(c)) is not None]
        if len(texts) >= 2 and not any(is_number(c) for c in rows[r] if c is not None):
            below = [c for c in rows[r + 1] if c is not None]
            if below and all(is_number(c) for c in below):
                return r, texts
    return None


def _is_data(row: list[Cell], gcol: int) -> bool:
    """A gyration row: a number (or a number with a typo) in the gyration column, and no label
    to the left of it (a footer such as 'Final height (mm),114.2' is not a gyration row)."""
    if gcol >= len(row) or row[gcol] is None:
        return False
    cell = row[gcol]
    if not (isinstance(cell, (int, float)) or _NUMBER_TYPO.match(str(cell))):
        return False
    return not any(c is not None and isinstance(c, str) and _LABEL_TEXT.search(c) for c in row[:gcol])


def _is_units_row(row: list[Cell]) -> bool:
    """The row under a header that names units ('', 'mm', 'kPa'): no number in it."""
    cells = [c for c in row if c is not None]
    return bool(cells) and not any(is_number(c) for c in cells)


def _window(rows: list[list[Cell]], r0: int, r1: int, c0: int, c1: int) -> list[list[Cell]]:
    """The sheet with everything outside rows [r0, r1) and columns [c0, c1) blanked, so that
    row numbers and column letters stay those of the sheet."""
    empty: list[Cell] = []
    return [empty] * r0 + [[c if c0 <= j < c1 else None for j, c in enumerate(rows[r])] for r in range(r0, r1)] + \
        [empty] * (len(rows) - r1)


def parse_sgc_log(sheet: Sheet, file: str, date_format: str | None = None
                  ) -> tuple[list[ParsedSpecimen], list[ParsedGmb], list[ParsedGmm], list, list]:
    """Parse every specimen of one sheet. Returns (specimens, gmb results, gmm results, problems, warnings).

    Dates are stored as ISO 8601 (``labtool.importers.dates``; ``date_format`` as the
    command's ``--date-format``)."""
    rows = sheet.rows
    where = Where(file, sheet.name)
    headers = find_headers(rows)
    if not headers:
        return [], [], [], [where.problem(f"no header row with {ACCEPTED_HEADERS}")], []
    # stacked blocks: [header, first metadata row, end (exclusive), last gyration row, repeated header rows]
    blocks: list[list] = []
    for i, h in enumerate(headers):
        end = headers[i + 1].row if i + 1 < len(headers) else len(rows)
        last = h.row if end == len(rows) else max(  # the last gyration row, where the next block may start
            (r for r in range(h.row + 1, end) if any(_is_data(rows[r], g) for g in h.gyrations)), default=h.row)
        if not blocks:
            blocks.append([h, 0, end, last, set()])
            continue
        prev = blocks[-1]
        start = next((r for r in range(prev[3] + 1, h.row)
                      if (lv := _label_values(rows[r])) and _meta_key(lv[0]) in ("specimen_id", "mix_id")), None)
        if start is None and _same_columns(prev[0], h):  # the header again (a printout's next page): same table
            prev[2], prev[3] = end, max(prev[3], last)
            prev[4].add(h.row)
            continue
        if start is None:
            start = prev[3] + 1
        while start - 1 > prev[3] and (lv := _label_values(rows[start - 1])) and lv[2] \
                and _meta_key(lv[0]) not in (None, "specimen_id", "mix_id", *FOOTER_LIKE):
            start -= 1  # metadata rows (Date, Mass, ...) just above the Specimen ID row belong to its block
        prev[2] = start
        blocks.append([h, start, end, last, set()])
    out: tuple[list, list, list, list, list] = ([], [], [], [], [])
    for h, r0, r1, _, repeated in blocks:
        gyr = sorted(h.gyrations)
        for j, gcol in enumerate(gyr):  # side-by-side tables: one band of columns per gyration column
            c0 = 0 if j == 0 else gcol
            c1 = gyr[j + 1] if j + 1 < len(gyr) else max(len(rows[r]) for r in range(r0, r1)) + 1
            band = Header(h.row, [gcol], [c for c in h.heights if c0 <= c < c1], [c for c in h.pcts if c0 <= c < c1],
                          {c: t for c, t in h.named.items() if c0 <= c < c1})
            rows_w = _window(rows, r0, r1, c0, c1) if (len(gyr) > 1 or len(blocks) > 1) else rows
            for acc, part in zip(out, _parse_band(rows_w, band, r0, r1, file, sheet.name, repeated, date_format)):
                acc.extend(part)
    return out


@dataclass
class _Spec:
    """One specimen of a band while it is read."""

    id_col: int | None
    hcol: int | None
    pcol: int | None
    meta: dict = field(default_factory=dict)
    """key -> (value cell, normalised label, row0, col0)."""
    extra: dict = field(default_factory=dict)
    labels: list = field(default_factory=list)
    """Every label read for this specimen, as written (for a message about a missing field)."""
    last_row: int = 0
    gyrations: list = field(default_factory=list)
    last_h: float | None = None

    @property
    def curve_col(self) -> int:
        col = self.hcol if self.hcol is not None else self.pcol
        assert col is not None  # a band's specimen has a height or a %Gmm column
        return col


PER_SPECIMEN = {"specimen_id", "mass", "gmb"}
"""Side by side, these are each specimen's own: never taken from a row's single value."""


def _value_for(values: list[tuple[int, Cell]], spec: _Spec, key: str | None,
               groups: list[tuple[set[int], str]]) -> tuple[int, Cell] | None:
    """A specimen's value in a label/value row. Side by side, a row's values stand either in
    the Specimen ID columns (the block above the table) or in the height columns (a footer
    under the table): the first group of ``groups`` (columns, which of the specimen's
    columns) that holds all of the row's values decides. A single value holds for every
    specimen when it is common to all (mix, diameter, ...) and not in a later specimen's column."""
    if not values:
        return None
    if spec.id_col is None:
        return values[0]
    cols = {c for c, _ in values}
    for group, which in groups:
        if cols <= group:
            mine = spec.id_col if which == "id" else spec.curve_col
            for c, v in values:
                if c == mine:
                    return c, v
            shared = len(values) == 1 and key not in PER_SPECIMEN and values[0][0] == min(group)
            return values[0] if shared else None
    return values[0] if len(values) == 1 and key not in PER_SPECIMEN else None


def _same_columns(a: Header, b: Header) -> bool:
    return (a.gyrations, a.heights, a.pcts, a.named) == (b.gyrations, b.heights, b.pcts, b.named)


def _parse_band(rows: list[list[Cell]], h: Header, r0: int, r1: int, file: str, sheet: str | None, repeated: set[int],
                date_format: str | None = None):
    where = Where(file, sheet)
    problems, warnings = [], []
    gcol = h.gyrations[0]
    hrow = h.row
    if not h.heights and not h.pcts:
        return [], [], [], [where.problem(f"gyration column {column_letter(gcol)} has no height or %Gmm column beside it; "
                                          f"expected {ACCEPTED_HEADERS}", hrow + 1, column_letter(gcol))], []
    last = max((r for r in range(hrow + 1, r1) if _is_data(rows[r], gcol)), default=hrow)
    units = rows[hrow + 1] if hrow + 1 <= last and hrow + 1 < r1 and _is_units_row(rows[hrow + 1]) else None
    if units is None and hrow + 1 < r1 and hrow + 1 > last and _is_units_row(rows[hrow + 1]):
        units = rows[hrow + 1]  # a units row over an empty table
    first = hrow + 2 if units is not None else hrow + 1

    meta_rows = [(r, lv) for r in range(r0, hrow) if (lv := _label_values(rows[r])) is not None and lv[2]]
    footer = []
    for r in range(last + 1, r1):
        if r == hrow + 1 and units is not None:
            continue
        if not any(c is not None for c in rows[r]):
            continue
        lv = _label_values(rows[r])
        if lv is None or not lv[2]:
            text = ", ".join(str(c) for c in rows[r] if c is not None)
            warnings.append(where.problem(f"row after the gyration table is not a label/value pair ('{text}'); not read", r + 1))
            continue
        footer.append((r, lv))

    specs, problem = _match_specimens(h, meta_rows, where)
    if problem is not None:
        return [], [], [], [problem], []
    multi = len(specs) > 1
    if not multi:  # one specimen: a row of several words or values is no label/value pair
        for r, (label, _, values) in [f for f in footer if _meta_key(f[1][0]) is None and len(f[1][2]) > 1]:
            text = ", ".join([label] + [str(v) for _, v in values])
            warnings.append(where.problem(f"row after the gyration table is not a label/value pair ('{text}'); not read", r + 1))
        footer = [f for f in footer if _meta_key(f[1][0]) is not None or len(f[1][2]) == 1]
    by_id = ({s.id_col for s in specs if s.id_col is not None}, "id")
    by_curve = ({s.curve_col for s in specs}, "curve")
    for rows_of, groups, is_footer in ((meta_rows, [by_id, by_curve], False), (footer, [by_curve, by_id], True)):
        for r, (label, _, values) in rows_of:
            read = [_take(spec, groups, r, label, values, warnings, where, footer=is_footer) for spec in specs]
            if multi and not any(read) and len(values) > 1:
                letters = ", ".join(column_letter(c) for c, _ in values)
                warnings.append(where.problem(f"'{label}' has values in columns {letters}, which are neither the Specimen ID "
                                              "columns nor the height columns; not read", r + 1))
    for spec in specs:
        cols = [c for c in (spec.hcol, spec.pcol) if c is not None]
        spec.last_row = max((r for r in range(first, last + 1) if any(c < len(rows[r]) and rows[r][c] is not None for c in cols)),
                            default=last) if multi else last

    def unit_of(col: int) -> str | None:
        return clean_text(units[col]) if units is not None and col < len(units) else None

    scales = {}
    for spec in specs:
        if spec.hcol is not None:
            scale, err = _height_scale(_header_words(rows[hrow][spec.hcol], h.named.get(spec.hcol)), unit_of(spec.hcol))
            if err:
                problems.append(where.problem(err, hrow + 2 if unit_of(spec.hcol) else hrow + 1, column_letter(spec.hcol)))
            scales[spec.hcol] = scale
    used = {gcol} | {c for s in specs for c in (s.hcol, s.pcol) if c is not None}
    extra_cols = []
    for i, c in enumerate(rows[hrow]):
        if i in used or c is None:
            continue
        name, unit = clean_text(c), unit_of(i)
        extra_cols.append((i, f"{name} ({unit})" if unit and name and "(" not in name and "[" not in name else name))

    skip = set(repeated) | {r + 1 for r in repeated if r + 1 < len(rows) and _is_units_row(rows[r + 1])}
    _read_rows(rows, first, last, gcol, specs, scales, extra_cols, problems, warnings, where, skip)

    warnings.sort(key=lambda w: w.row or 0)  # footers are looked at before the rows above them
    results: tuple[list, list, list, list, list] = ([], [], [], problems, warnings)
    for spec in specs:
        built = _build(spec, h, extra_cols, file, sheet, problems, warnings, multi, date_format)
        if built is None:
            continue
        s, gmbs, gmms = built
        results[0].append(s)
        results[1].extend(gmbs)
        results[2].extend(gmms)
    return results


def _height_scale(header_norm: str, unit: str | None) -> tuple[float, str | None]:
    """mm or inches, from the header's words and the units row; (factor to mm, error)."""
    said = {"in" if set(header_norm.split()) & {"in", "inch", "inches"} else "mm" if "mm" in header_norm.split() else None}
    said.discard(None)
    if unit is not None:
        u = norm_label(unit)
        if u in ("in", "inch", "inches"):
            said.add("in")
        elif u in ("mm", "millimeter", "millimeters", "millimetre", "millimetres"):
            said.add("mm")
        elif u:
            return 1.0, f"height unit '{unit}' is not a length; expected mm or in"
    if len(said) > 1:
        return 1.0, "the header and the units row give the height different units (mm and in); expected one"
    return (INCH_MM if said == {"in"} else 1.0), None


def _match_specimens(h: Header, meta_rows, where: Where) -> tuple[list[_Spec], object]:
    """One _Spec per curve column, with the metadata column that belongs to it."""
    id_row = next(((r, lv) for r, lv in meta_rows if _meta_key(lv[0]) == "specimen_id"), None)
    ids = id_row[1][2] if id_row else []
    if h.named and len(h.named) > 1:  # columns headed by their specimen ids: matched by id
        by_id = {clean_text(v): c for c, v in ids}
        heights = {h.named[c]: c for c in h.heights}
        pct_cols = {h.named[c]: c for c in h.pcts}
        lead = heights or pct_cols
        if (unmatched := [t for t in by_id if t not in lead]) and id_row is not None:
            return [], where.problem(f"Specimen ID {', '.join(map(str, unmatched))} has no {'height' if heights else '%Gmm'} column headed "
                                     f"with its id; expected one column per specimen", id_row[0] + 1)
        return [_Spec(by_id[t], heights.get(t), pct_cols.get(t)) for t, _ in sorted(lead.items(), key=lambda x: x[1])], None
    curve = h.heights or h.pcts
    pcts = h.pcts if h.heights else []
    if pcts and len(pcts) != len(curve):
        return [], where.problem(f"the table has {len(curve)} height columns and {len(pcts)} %Gmm columns; expected one %Gmm "
                                 "column per height column, or none", h.row + 1)
    pair = dict(zip(curve, pcts)) if pcts else {}
    if len(curve) == 1 and len(ids) <= 1:
        return [_Spec(None, curve[0] if h.heights else None, pair.get(curve[0]) if h.heights else curve[0])], None
    kind = "height" if h.heights else "%Gmm"
    letters = ", ".join(column_letter(c) for c in curve)
    if len(ids) != len(curve):
        at = (id_row[0] + 1, None) if id_row else (h.row + 1, None)
        return [], where.problem(f"the table has {len(curve)} {kind} column{'s' if len(curve) > 1 else ''} ({letters}) but the "
                                 f"Specimen ID row names {len(ids)} specimen{'s' if len(ids) != 1 else ''}; expected one "
                                 f"Specimen ID per {kind} column (one metadata value column per specimen)", *at)
    id_cols = [c for c, _ in ids]
    order = curve if sorted(id_cols) != sorted(curve) else id_cols
    return [_Spec(ic, cc if h.heights else None, pair.get(cc) if h.heights else cc) for ic, cc in zip(id_cols, order)], None


def _take(spec: _Spec, groups, r: int, label: str, values, notes: list, where: Where, footer: bool) -> bool:
    """A label/value row into a specimen's metadata: a known label fills its field, any
    other is kept as a metadata entry. A second value for a field (a footer that disagrees
    with the block above) is kept as metadata, with a warning; the first is used."""
    key = _meta_key(label)
    got = _value_for(values, spec, key, groups)
    if got is None:
        return False
    col, value = got
    if label not in spec.labels:
        spec.labels.append(label)
    if key is None:
        if spec.id_col is None and len(values) > 1:
            return False  # a title or a note split into words, not a label and its value
        text = clean_text(value)
        if text is not None:
            spec.extra.setdefault(label, text)
        return True
    if key in spec.meta:
        if clean_text(spec.meta[key][0]) != clean_text(value):  # the first is used; the other is kept, and said
            pr = spec.meta[key][2]
            spec.extra.setdefault(f"{label} (row {r + 1})", clean_text(value))
            where_said = "after the table" if footer else f"in row {r + 1}"
            notes.append(where.problem(f"'{label}' {where_said} is {clean_text(value)} but row {pr + 1} says "
                                       f"{clean_text(spec.meta[key][0])}; row {pr + 1} is used, the other kept as metadata",
                                       r + 1, column_letter(col)))
        return True
    spec.meta[key] = (value, norm_label(label), r, col)
    return True


def _read_rows(rows, first: int, last: int, gcol: int, specs: list[_Spec], scales: dict, extra_cols,
               problems: list, warnings: list, where: Where, skip: set[int]) -> None:
    """Gyration rows: the gyration number once per row, each specimen's height or %Gmm. A
    repeated header (and its units row) is passed over; a row with a word in the gyration
    column and no plausible reading (a page footer such as 'Page 2 of 3') is passed over with
    a warning."""
    last_n = None
    gl = column_letter(gcol)
    for r in range(first, last + 1):
        row = rows[r]
        if r in skip or all(c is None for c in row):
            continue
        n_cell = row[gcol] if gcol < len(row) else None
        if isinstance(n_cell, str) and _LABEL_TEXT.search(n_cell) and not any(_plausible(row, s, scales) for s in specs):
            text = ", ".join(str(c) for c in row if c is not None)
            warnings.append(where.problem(f"row inside the gyration table holds no reading ('{text}'); not read", r + 1))
            continue
        get = lambda i: row[i] if i is not None and i < len(row) else None  # noqa: E731
        rown = r + 1
        try:
            n_val = parse_number(n_cell)
        except ValueError:
            problems.append(where.problem(f"gyration '{n_cell}' is not a number; expected a whole number of gyrations", rown, gl))
            continue
        if n_val is None:
            problems.append(where.problem("gyration number is empty; expected a whole number", rown, gl))
            continue
        if n_val < 0 or n_val != int(n_val) or n_val > limits.MAX_GYRATIONS:
            problems.append(where.problem(f"gyration {n_val:g} is not a whole number in 0–{limits.MAX_GYRATIONS}", rown, gl))
            continue
        n = int(n_val)
        if last_n is not None and n == last_n:
            problems.append(where.problem(f"gyration {n} appears twice (duplicate row); expected each gyration once", rown, gl))
            continue
        if last_n is not None and n < last_n:
            problems.append(where.problem(f"gyration {n} follows {last_n}; expected gyration numbers strictly increasing", rown, gl))
            continue
        last_n = n
        extra = {name or column_letter(i): clean_text(get(i)) for i, name in extra_cols if get(i) is not None} or None
        for spec in specs:
            if r > spec.last_row:
                continue
            g = _read_curve_cells(get, spec, scales, rown, problems, where)
            if g is not None:
                spec.gyrations.append(ParsedGyration(n, g[0], g[1], extra))


def _plausible(row: list[Cell], spec: _Spec, scales: dict) -> bool:
    """Whether a row holds what could be a reading of this specimen (a height or %Gmm in range)."""
    for col, lo_hi, scale in ((spec.hcol, limits.HEIGHT_RANGE_MM, scales.get(spec.hcol, 1.0)), (spec.pcol, limits.PCT_GMM_RANGE, 1.0)):
        if col is not None and col < len(row) and is_number(row[col]):
            if (x := parse_number(row[col])) is not None and lo_hi[0] <= x * scale <= lo_hi[1]:
                return True
    return False


def _read_curve_cells(get, spec: _Spec, scales: dict, rown: int, problems: list, where: Where):
    """(height mm, %Gmm) of one specimen in one row, or None when a cell is bad (reported)."""
    height = pct = None
    hcol, pcol = spec.hcol, spec.pcol
    if hcol is not None:
        scale = scales.get(hcol, 1.0)
        try:
            h = parse_number(get(hcol))
        except ValueError as exc:
            problems.append(where.problem(f"height: {exc}; expected a height in {'in' if scale != 1 else 'mm'}", rown, column_letter(hcol)))
            return None
        if h is None:
            problems.append(where.problem("height is empty; expected a height for every gyration", rown, column_letter(hcol)))
            return None
        height = h * scale
        lo, hi = limits.HEIGHT_RANGE_MM
        if not (lo <= height <= hi):
            hint = " (if the log is in inches, name the column 'Height (in)')" if 0 < height < 10 else ""
            problems.append(where.problem(f"height {height:g} mm is outside {lo:g}–{hi:g} mm{hint}; expected a specimen height", rown, column_letter(hcol)))
            return None
        if spec.last_h is not None and height > spec.last_h + limits.HEIGHT_RISE_TOLERANCE_MM + 1e-9:
            problems.append(where.problem(f"height rises from {spec.last_h:g} to {height:g} mm; expected heights that do not rise by more than 0.1 mm", rown, column_letter(hcol)))
        spec.last_h = height if spec.last_h is None else min(spec.last_h, height)
    if pcol is not None:
        try:
            pct = parse_number(get(pcol))
        except ValueError as exc:
            problems.append(where.problem(f"%Gmm: {exc}; expected a percentage", rown, column_letter(pcol)))
            return None
        if pct is None and hcol is None:
            problems.append(where.problem("%Gmm is empty; expected a value for every gyration", rown, column_letter(pcol)))
            return None
        if pct is not None and not (limits.PCT_GMM_RANGE[0] <= pct <= limits.PCT_GMM_RANGE[1]):
            problems.append(where.problem(f"%Gmm {pct:g} is outside {limits.PCT_GMM_RANGE[0]:g}–{limits.PCT_GMM_RANGE[1]:g}; expected a percentage of Gmm", rown, column_letter(pcol)))
            return None
    return height, pct


def _build(spec: _Spec, h: Header, extra_cols, file: str, sheet: str | None, problems: list, warnings: list, multi: bool,
           date_format: str | None = None):
    """Check a specimen's metadata and make its records; None when its id or mix is missing."""
    where = Where(file, sheet)
    meta = spec.meta
    hrow = h.row
    who = ""

    def missing(key: str, label: str) -> None:
        column = f" (column {column_letter(spec.id_col)})" if multi and spec.id_col is not None else ""
        hint = vocabulary.missing_hint(key, spec.labels, [s for s in spec.labels if _meta_key(s) is None])
        problems.append(where.problem(f"{who}missing {label}{column}; expected a '{label}' row above the gyration table"
                                      f"{hint}", row=hrow + 1))

    def meta_text(key: str, label: str, required: bool) -> str | None:
        if key not in meta or clean_text(meta[key][0]) is None:
            if required:
                missing(key, label)
            return None
        return clean_text(meta[key][0])

    def loc(key: str) -> tuple[int, str]:
        _, _, r, c = meta[key]
        return r + 1, column_letter(c)

    def meta_number(key: str, label: str, quantity: str | None, required: bool) -> float | None:
        if key not in meta or meta[key][0] is None:
            if required:
                missing(key, label)
            return None
        value, norm, _, _ = meta[key]
        try:
            x = parse_number(value)
            if x is None:  # a text cell with no digits at all, such as '%'
                raise ValueError(f"'{value}' is not a number")
        except ValueError as exc:
            problems.append(where.problem(f"{label}: {exc}; expected a number", *loc(key)))
            return None
        if quantity:
            scale, err = _unit_scale(norm, quantity)
            if err:
                problems.append(where.problem(f"{label}: {err}", *loc(key)))
                return None
            x *= scale
        return x

    specimen_id = meta_text("specimen_id", "Specimen ID", True)
    who = f"specimen {specimen_id}: " if multi and specimen_id else ""
    mix_id = meta_text("mix_id", "Mix ID", True)
    kind = "heights" if spec.hcol is not None else "pct_gmm"
    mass = meta_number("mass", "Mass (g)", "mass", kind == "heights")
    diameter = meta_number("diameter", "Diameter (mm)", "length", kind == "heights")
    pressure = meta_number("pressure", "Pressure (kPa)", "pressure", False)
    angle = meta_number("angle", "Angle (deg)", None, False)
    target = meta_number("gyration_target", "Gyration target", None, False)
    gmb = meta_number("gmb", "Gmb", None, False)
    gmm = meta_number("gmm", "Gmm", None, False)
    mass_ssd = meta_number("mass_ssd", "SSD mass (g)", "mass", False)
    mass_in_water = meta_number("mass_in_water", "Mass in water (g)", "mass", False)
    date = None
    if "date" in meta and meta["date"][0] is not None:
        try:
            date = normalise_date(meta["date"][0], date_format)
        except DateError as exc:
            problems.append(where.problem(f"{who}{exc}", *loc("date")))
        else:
            typed = clean_text(meta["date"][0])
            if date is not None and typed is not None and typed.split(" ")[0] != date and date_format is None:
                warnings.append(where.problem(f"{who}date '{typed}' stored as {date} (ISO 8601)", *loc("date")))
    temperature = meta_number("temperature", "Temperature (°C)", None, False)
    if temperature is not None:
        if set(meta["temperature"][1].split()) & {"f", "degf", "fahrenheit"}:
            temperature = (temperature - 32.0) * 5.0 / 9.0
        lo, hi = limits.COMPACTION_TEMPERATURE_RANGE_C
        if not lo <= temperature <= hi:
            problems.append(where.problem(f"{who}compaction temperature {temperature:.0f} °C is outside {lo:g}–{hi:g} °C; "
                                          "expected °C (or label the row 'Temperature (°F)')", *loc("temperature")))
            temperature = None
    compactor = meta_text("compactor", "Compactor", False)
    operator = meta_text("operator", "Operator", False)

    if mass is not None and not (limits.MASS_RANGE_G[0] <= mass <= limits.MASS_RANGE_G[1]):
        problems.append(where.problem(f"mass {mass:g} g is outside {limits.MASS_RANGE_G[0]:g}–{limits.MASS_RANGE_G[1]:g} g; expected the specimen mass in grams", *loc("mass")))
    if diameter is not None and not any(abs(diameter - d) <= limits.DIAMETER_TOLERANCE_MM for d in limits.MOULD_DIAMETERS_MM):
        problems.append(where.problem(f"diameter {diameter:g} mm is not a mould size; expected 100, 101.6 or 150 mm ± 0.5", *loc("diameter")))
    if pressure is not None:
        if not (limits.PRESSURE_RANGE_KPA[0] <= pressure <= limits.PRESSURE_RANGE_KPA[1]):
            problems.append(where.problem(f"pressure {pressure:g} kPa is implausible; expected about 600 kPa (give the unit in the label: kPa, MPa or psi)", *loc("pressure")))
        elif abs(pressure - limits.PRESSURE_NOMINAL_KPA) > limits.PRESSURE_TOLERANCE_KPA:
            warnings.append(where.problem(f"pressure {pressure:g} kPa is outside 600 ± 18 kPa (AASHTO T 312)", *loc("pressure")))
    if angle is not None:
        if not (limits.ANGLE_RANGE_DEG[0] <= angle <= limits.ANGLE_RANGE_DEG[1]):
            problems.append(where.problem(f"angle {angle:g}° is implausible; expected about 1.16° (internal) or 1.25° (external)", *loc("angle")))
        elif min(abs(angle - a) for a in limits.ANGLE_NOMINALS_DEG) > limits.ANGLE_TOLERANCE_DEG:
            warnings.append(where.problem(f"angle {angle:g}° is neither 1.16° nor 1.25° (± 0.03)", *loc("angle")))
    if target is not None and (target <= 0 or target != int(target) or target > limits.MAX_GYRATIONS):
        problems.append(where.problem(f"gyration target {target:g} is not a whole number of gyrations in 1–{limits.MAX_GYRATIONS}", *loc("gyration_target")))
        target = None
    for key, value, label in (("gmb", gmb, "Gmb"), ("gmm", gmm, "Gmm")):
        if value is not None and not (limits.SPECIFIC_GRAVITY_RANGE[0] < value < limits.SPECIFIC_GRAVITY_RANGE[1]):
            problems.append(where.problem(f"{label} {value:g} is outside 1.5–3.5; expected a specific gravity", *loc(key)))
    if gmb is not None and gmm is not None and gmb >= gmm:
        problems.append(where.problem(f"Gmb {gmb:g} is not below Gmm {gmm:g}; expected Gmb < Gmm (air voids > 0)", *loc("gmb")))

    if not spec.gyrations and not any(p.row and p.row > hrow + 1 for p in problems):
        col = column_letter(spec.curve_col) if multi else None
        problems.append(where.problem(f"{who}no gyration rows under the header; expected one row per gyration", hrow + 1, col))
    if specimen_id is None or mix_id is None:
        return None

    def at(key: str) -> Where:
        return Where(file, sheet, *loc(key))

    s = ParsedSpecimen(
        id=specimen_id, mix_id=mix_id, where=at("specimen_id"), curve_kind=kind, gyrations=spec.gyrations,
        mass_g=mass, diameter_mm=diameter, pressure_kpa=pressure, angle_deg=angle,
        compacted_on=date, gyration_target=int(target) if target else None,
        extra_columns=[name or column_letter(i) for i, name in extra_cols],
        metadata=dict(spec.extra), mix_where=at("mix_id"),
        compaction_temp_c=temperature, compactor_id=compactor, operator=operator,
    )
    gmbs = [ParsedGmb(specimen_id, "value", gmb, at("gmb"), mix_id=mix_id)] if gmb is not None else []
    if gmb is None and mass_ssd is not None and mass_in_water is not None:
        gmbs = _gmb_from_masses(specimen_id, mix_id, mass, mass_ssd, mass_in_water, at("mass_ssd"), problems, warnings, who)
    gmms = [ParsedGmm(mix_id, f"log {specimen_id}", "value", gmm, at("gmm"))] if gmm is not None else []
    return s, gmbs, gmms


def _gmb_from_masses(specimen_id: str, mix_id: str, dry_g: float | None, ssd_g: float, water_g: float, at: Where,
                     problems: list, warnings: list, who: str) -> list[ParsedGmb]:
    """A log that gives the specimen's masses in air, SSD and in water instead of its Gmb:
    Gmb = A/(B − C) by the SSD method (AASHTO T 166), as a gravities sheet would give it."""
    if dry_g is None:
        return []
    if ssd_g - water_g <= 0 or ssd_g < dry_g:
        problems.append(at.problem(f"{who}masses in air {dry_g:g}, SSD {ssd_g:g}, in water {water_g:g} g are inconsistent; "
                                   "expected SSD ≥ in air and SSD > in water"))
        return []
    absorption = ssd_absorption_pct(dry_g, ssd_g, water_g)
    if absorption > limits.SSD_ABSORPTION_LIMIT_PCT:
        warnings.append(at.problem(f"specimen {specimen_id}: water absorption {absorption:.2f} % exceeds 2.0 %; the SSD "
                                   "method is not valid (use AASHTO T 331 or T 275)"))
    return [ParsedGmb(specimen_id, "ssd", gmb_ssd(dry_g, ssd_g, water_g), at, mass_dry_g=dry_g, mass_ssd_g=ssd_g,
                      mass_in_water_g=water_g, absorption_pct=absorption, mix_id=mix_id)]
