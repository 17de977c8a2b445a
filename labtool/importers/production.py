"""Production sample sheets: one row per sample of a production mix, with its ignition-oven
binder content (AASHTO T 308) and the gradation of the recovered aggregate.

    Sample ID | Mix ID | Date       | Lot | Sublot | Measured binder content (%) | Calibration factor (%) | 19 mm | 12.5 mm | ... | 0.075 mm
    P-01      | PLANT  | 2026-05-04 | 1   | 1      | 5.62                        | 0.28                   | 100   | 96.2    | ... | 5.1

A header row names the columns (labels matched loosely, docs/import-formats.md); a column
whose header is a sieve ('4.75 mm', '4.75', 'No. 4', '3/8 in', '% passing 4.75 mm') holds %
passing that sieve. The measured binder content and the calibration factor are both kept:
the corrected binder content (measured − factor) is computed when shown, never stored. A
'Corrected binder content' column is optional and checked against the two.
"""

from __future__ import annotations

import re

from labtool.errors import column_letter
from labtool.importers import limits, vocabulary
from labtool.importers.cells import clean_text, norm_label, parse_number
from labtool.importers.dates import DateError, normalise_date
from labtool.importers.mix_design import sieve_size_mm
from labtool.importers.parsed import ParsedSample, Where
from labtool.importers.tables import Sheet

COLUMNS = {
    "sample": re.compile(rf"{vocabulary.BY_KEY['specimen_id'].pattern.pattern}|^(production|plant) sample( id| no| number)?$"),
    "mix": vocabulary.BY_KEY["mix_id"].pattern,
    "date": re.compile(rf"{vocabulary.BY_KEY['date'].pattern.pattern}|^(sample|sampling) date$|^date sampled$|^sampled on$"),
    "lot": vocabulary.BY_KEY["lot"].pattern,
    "sublot": vocabulary.BY_KEY["sublot"].pattern,
    "measured": vocabulary.BY_KEY["binder_measured"].pattern,
    "factor": vocabulary.BY_KEY["calibration_factor"].pattern,
    "corrected": vocabulary.BY_KEY["binder_corrected"].pattern,
}
"""Columns other than the sieves. 'Sample ID' here is the production sample."""
PLAIN_BINDER = re.compile(r"^(binder|asphalt|ac|pb)( content)?( pct)?$")
"""A binder column that does not say whether it is the measured or the corrected value."""
CORRECTED_ROUNDING_PCT = 0.01
"""A corrected value given to two decimals may differ from measured − factor by this much."""
_PASSING = re.compile(r"^\s*(%\s*)?(passing|pass)\s+|\s*(\(\s*%\s*\)|%\s*passing|%|passing)\s*$", re.I)


def sieve_of_header(cell) -> float | None:
    """The sieve (mm) a header cell names: '4.75 mm', 4.75, 'No. 4', '3/8 in', '% passing
    4.75 mm', '4.75 mm (%)'; None when it names none."""
    if cell is None:
        return None
    if isinstance(cell, (int, float)) and not isinstance(cell, bool):
        return float(cell) if cell > 0 else None
    text = str(cell)
    for _ in range(2):
        text = _PASSING.sub("", text).strip()
    if not text:
        return None
    try:
        size = sieve_size_mm(text)
    except (ValueError, TypeError):
        return None
    return size if size is not None and size > 0 else None


def find_header(sheet: Sheet) -> tuple[int, dict[str, int], dict[float, int]] | None:
    """(0-based row, {column key: column}, {sieve mm: column}) of the header row of a
    production sample sheet within the first 50 rows: a sample and a mix column with binder
    or sieve columns. None when no row is one."""
    for r, row in enumerate(sheet.rows[:50]):
        cols: dict[str, int] = {}
        sieves: dict[float, int] = {}
        plain = False
        for i, cell in enumerate(row):
            label = norm_label(cell)
            if not label:
                continue
            key = next((k for k, p in COLUMNS.items() if k not in cols and p.match(label)), None)
            if key is not None:
                cols[key] = i
            elif PLAIN_BINDER.match(label):
                plain = True
            elif (size := sieve_of_header(cell)) is not None:
                sieves.setdefault(size, i)
        if {"sample", "mix"} <= cols.keys() and (sieves or plain or {"measured", "factor", "corrected"} & cols.keys()):
            return r, cols, sieves
    return None


def looks_like_production_samples(sheet: Sheet) -> bool:
    """Whether a sheet holds production samples (a header :func:`find_header` recognises)."""
    return find_header(sheet) is not None


def parse_production_samples(sheet: Sheet, file: str, date_format: str | None = None) -> tuple[list[ParsedSample], list, list]:
    """Read a production sample sheet: per row the sample, its mix and date, optional lot
    and sublot, the measured binder content and calibration factor [% by mass of mix] and %
    passing per sieve [mm].

    Returns
    -------
    tuple
        (samples, problems, warnings).
    """
    where = Where(file, sheet.name)
    found = find_header(sheet)
    if found is None:
        return [], [where.problem("no header with 'Sample ID', 'Mix ID' and binder content or sieve columns")], []
    hrow, cols, sieve_cols = found
    problems, warnings = _header_problems(sheet.rows[hrow], cols, sieve_cols, where, hrow + 1)
    if problems:
        return [], problems, warnings
    by_size = sorted(sieve_cols.items(), reverse=True)  # coarsest first
    samples = []
    for r in range(hrow + 1, len(sheet.rows)):
        row = sheet.rows[r]
        if all(c is None for c in row):
            continue
        sample = _row(row, r + 1, cols, by_size, where, problems, date_format)
        if sample is not None:
            samples.append(sample)
    if not samples and not problems:
        problems.append(where.problem("no sample rows under the header", hrow + 1))
    return samples, problems, warnings


def _header_problems(header: list, cols: dict, sieve_cols: dict, where: Where, rown: int) -> tuple[list, list]:
    problems, warnings = [], []
    used = set(cols.values()) | set(sieve_cols.values())
    for i, cell in enumerate(header):
        label = norm_label(cell)
        if not label or i in used:
            continue
        if PLAIN_BINDER.match(label):
            problems.append(where.problem(
                f"column '{cell}' does not say whether it is the measured or the corrected binder content; expected "
                "'Measured binder content (%)' and 'Calibration factor (%)' (AASHTO T 308: both are kept), and "
                "optionally 'Corrected binder content (%)'", rown, column_letter(i)))
        elif (size := sieve_of_header(cell)) is not None:
            problems.append(where.problem(f"sieve {size:g} mm has two columns ({column_letter(sieve_cols[size])} and "
                                          f"{column_letter(i)}); expected each sieve once", rown, column_letter(i)))
        else:
            warnings.append(where.problem(f"column '{cell}' is not a production sample field; its values are kept out "
                                          "of the store", rown, column_letter(i)))
    if "date" not in cols:
        problems.append(where.problem("no 'Date' column; expected the sampling date of each sample (YYYY-MM-DD)", rown,
                                      column_letter(len(header))))
    if ("measured" in cols) != ("factor" in cols) or ("corrected" in cols and "measured" not in cols):
        have = next(k for k in ("measured", "factor", "corrected") if k in cols)
        lacking = "'Calibration factor (%)'" if "measured" in cols else "'Measured binder content (%)'" \
            if "factor" in cols else "'Measured binder content (%)' and 'Calibration factor (%)'"
        problems.append(where.problem(f"binder content needs the measured value and the oven's calibration factor; "
                                      f"expected a column {lacking} (AASHTO T 308: the raw values are kept, the "
                                      "corrected one is computed)", rown, column_letter(cols[have])))
    return problems, warnings


def _row(row: list, rown: int, cols: dict, by_size: list, where: Where, problems: list,
         date_format: str | None) -> ParsedSample | None:
    def cell(key):
        i = cols.get(key)
        return row[i] if i is not None and i < len(row) else None

    def at(key):
        return rown, column_letter(cols[key])

    before = len(problems)
    sample, mix = clean_text(cell("sample")), clean_text(cell("mix"))
    if sample is None:
        problems.append(where.problem("sample row has no sample id; expected the sample's id", *at("sample")))
    if mix is None:
        problems.append(where.problem("sample row has no mix; expected the mix id", *at("mix")))
    date = None
    if cell("date") is None:
        problems.append(where.problem("sample row has no date; expected the sampling date (YYYY-MM-DD)", *at("date")))
    else:
        try:
            date = normalise_date(cell("date"), date_format)
        except DateError as exc:
            problems.append(where.problem(str(exc), *at("date")))
    values = {}
    for key, label, (lo, hi) in (("measured", "measured binder content", limits.BINDER_CONTENT_RANGE_PCT),
                                 ("factor", "calibration factor", limits.CALIBRATION_FACTOR_RANGE_PCT),
                                 ("corrected", "corrected binder content", limits.BINDER_CONTENT_RANGE_PCT)):
        if key not in cols:
            continue
        try:
            x = parse_number(cell(key))
        except ValueError as exc:
            problems.append(where.problem(f"{label}: {exc}; expected a percentage by mass of mix", *at(key)))
            continue
        if x is not None and not lo <= x <= hi:
            problems.append(where.problem(f"{label} {x:g} % is outside {lo:g}–{hi:g} %; expected "
                                          f"{'the oven calibration factor' if key == 'factor' else 'binder content'} "
                                          "in percent by mass of mix", *at(key)))
            continue
        values[key] = x
    measured, factor, corrected = values.get("measured"), values.get("factor"), values.get("corrected")
    if len(problems) == before:
        if (measured is None) != (factor is None):
            empty = "factor" if measured is not None else "measured"
            problems.append(where.problem(
                f"{'calibration factor' if empty == 'factor' else 'measured binder content'} is empty beside the "
                f"{'measured binder content' if empty == 'factor' else 'calibration factor'}; expected both "
                "(a factor of 0 for an oven that needs none)", *at(empty)))
        elif corrected is not None and measured is None:
            problems.append(where.problem("corrected binder content without the measured value and the calibration "
                                          "factor; expected both (the raw values are kept)", *at("corrected")))
        elif (corrected is not None and measured is not None and factor is not None
              and abs(measured - factor - corrected) > CORRECTED_ROUNDING_PCT + 1e-9):
            problems.append(where.problem(
                f"corrected binder content {corrected:g} % is not measured {measured:g} − calibration factor "
                f"{factor:g} = {measured - factor:.2f} %; expected the two to agree (AASHTO T 308)", *at("corrected")))
        elif measured is not None and factor is not None and not limits.BINDER_CONTENT_RANGE_PCT[0] <= measured - factor:
            problems.append(where.problem(f"measured {measured:g} − calibration factor {factor:g} leaves "
                                          f"{measured - factor:.2f} % binder; expected a factor below the measured "
                                          "content", *at("factor")))
    sieves = _sieves(row, rown, by_size, where, problems)
    if len(problems) > before:
        return None
    if measured is None and not sieves:
        problems.append(where.problem("sample row has neither a binder content nor % passing; expected the ignition "
                                      "oven result, the gradation or both", rown))
        return None
    assert mix is not None and sample is not None  # each missing one is a problem above
    return ParsedSample(mix, sample, Where(where.file, where.sheet, rown, column_letter(cols["sample"])), date,
                        clean_text(cell("lot")), clean_text(cell("sublot")), measured, factor, sieves)


def _sieves(row: list, rown: int, by_size: list, where: Where, problems: list) -> list[tuple[float, float]]:
    """(sieve mm, % passing) of the row, coarsest first; a problem for a cell that is no
    percentage or that passes more than a coarser sieve."""
    out: list[tuple[float, float]] = []
    for size, i in by_size:
        raw = row[i] if i < len(row) else None
        try:
            p = parse_number(raw)
        except ValueError as exc:
            problems.append(where.problem(f"% passing {size:g} mm: {exc}; expected a percentage 0–100", rown,
                                          column_letter(i)))
            continue
        if p is None:
            continue  # a sample may skip a sieve
        if not 0 <= p <= 100:
            problems.append(where.problem(f"% passing {size:g} mm {p:g} is outside 0–100; expected a percentage",
                                          rown, column_letter(i)))
            continue
        if out and p > out[-1][1] + 1e-9:
            problems.append(where.problem(f"{p:g} % passes {size:g} mm but only {out[-1][1]:g} % passes "
                                          f"{out[-1][0]:g} mm; expected % passing not to increase toward finer sieves",
                                          rown, column_letter(i)))
            continue
        out.append((size, p))
    return out
