"""Readers: turn the files a lab produces into parsed records (see ``parsed.py``).

``read_file`` recognises each sheet by its content — an SGC log, a gravities table, a mix
design, or the FHWA workbook — never by its name. Readers only read and check; writing is
the store's job (``labtool.store.imports``).
"""

from __future__ import annotations

from pathlib import Path

from labtool.importers import vocabulary
from labtool.importers.fhwa import looks_like_fhwa, parse_fhwa
from labtool.importers.gravities import looks_like_gravities, parse_gravities
from labtool.importers.mix_design import looks_like_mix_design, missing_gradation, parse_mix_design
from labtool.importers.parsed import ParsedFile
from labtool.importers.production import looks_like_production_samples, parse_production_samples
from labtool.importers.sgc_log import ACCEPTED_HEADERS, header_candidate, looks_like_sgc_log, parse_sgc_log
from labtool.importers.tables import read_table_file
from labtool.errors import Problem, fold_repeats


def read_file(path: Path, display_name: str | None = None, date_format: str | None = None) -> ParsedFile:
    """Read and check one file. Problems are collected in ``ParsedFile.problems``.
    ``date_format`` says how the file writes dates (``import --date-format``)."""
    path = Path(path)
    name = display_name or str(path)
    table = read_table_file(path, name)  # checks the size before reading, reads the bytes once
    parsed = ParsedFile(name, "unknown", table.sha256, problems=list(table.problems))
    if table.problems and not table.sheets:
        return parsed
    if looks_like_fhwa(table):
        mixes, specimens, gmms, problems, warnings = parse_fhwa(table)
        parsed.kind = "fhwa_workbook"
        parsed.mixes, parsed.specimens, parsed.gmm = mixes, specimens, gmms
        parsed.problems += problems
        parsed.warnings += warnings
        return parsed
    kinds = []
    skipped = []
    for sheet in table.sheets:
        if not any(any(c is not None for c in row) for row in sheet.rows):
            continue
        if looks_like_mix_design(sheet):
            mixes, gmms, problems, warnings = parse_mix_design(sheet, name)
            parsed.mixes += mixes
            parsed.gmm += gmms
            kinds.append("mix_design")
        elif looks_like_gravities(sheet):
            gmms, gmbs, problems, warnings = parse_gravities(sheet, name)
            parsed.gmm += gmms
            parsed.gmb += gmbs
            kinds.append("gravities")
        elif looks_like_sgc_log(sheet):
            specs, gmbs, gmms, problems, warnings = parse_sgc_log(sheet, name, date_format)
            parsed.specimens += specs
            parsed.gmb += gmbs
            parsed.gmm += gmms
            kinds.append("sgc_log")
        elif looks_like_production_samples(sheet):  # last: no sheet the other readers take changes kind
            samples, problems, warnings = parse_production_samples(sheet, name, date_format)
            parsed.samples += samples
            kinds.append("production_samples")
        else:
            if (problem := missing_gradation(sheet, name)) is not None:
                parsed.problems.append(problem)
                continue
            if table.kind == "text":
                parsed.problems.append(not_recognised(sheet, name))
            else:
                skipped.append(sheet)
            continue
        parsed.problems += problems
        parsed.warnings += warnings
    for sheet in skipped:  # a workbook's other sheets (notes, charts) are skipped; with nothing else, the file is refused
        seen = not_recognised(sheet, name)
        if kinds or parsed.problems:
            parsed.warnings.append(Problem(name, "sheet not recognised as an SGC log, gravities or mix design; skipped", sheet.name))
        else:
            parsed.problems.append(seen)
    parsed.problems = once_per_cell(parsed.problems)
    parsed.warnings = fold_repeats(parsed.warnings)
    if not kinds and not parsed.problems:
        parsed.problems.append(Problem(name, "holds no SGC log, gravities or mix design; expected at least one (see docs/import-formats.md)"))
    distinct = sorted(set(kinds))
    parsed.kind = distinct[0] if len(distinct) == 1 else "run_workbook"
    _check_duplicates(parsed)
    return parsed


def not_recognised(sheet, name: str) -> Problem:
    """What a sheet that is none of the known layouts holds, and what would have been accepted."""
    accepted = (f"expected an SGC log ({ACCEPTED_HEADERS}), a gravities table ('Test' and 'Value', or 'Specimen' "
                "with the masses in air, SSD and in water such as 'Wt in air (g)', 'Wt SSD (g)', 'Wt in water (g)'), "
                "a mix design ('Mix ID' and 'Sieve (mm)' rows) or production samples ('Sample ID', 'Mix ID', 'Date' "
                "and binder content or sieve columns)")
    seen = header_candidate(sheet.rows) or _near_header(sheet.rows)
    if seen is None:
        return Problem(name, f"content not recognised; {accepted}", sheet.name)
    r, cells = seen
    columns = ", ".join(f"'{c}'" for c in cells)
    near = _nearest_labels(cells)
    hint = f" ({'; '.join(f'{a!r} is nearest to the accepted {b!r}' for a, b in near)})" if near else ""
    return Problem(name, f"content not recognised: the table header has columns {columns}{hint}; {accepted}", sheet.name, r + 1)


def _nearest_labels(cells: list[str]) -> list[tuple[str, str]]:
    """(label, accepted spelling) for header cells no field claims but one nearly does."""
    out = []
    for cell in cells:
        if vocabulary.field_of(cell, HEADER_FIELDS) is None:
            hits = [hit for key in HEADER_FIELDS if (hit := vocabulary.nearest(key, [cell])) is not None]
            if hits:
                out.append(max(hits, key=lambda h: vocabulary.closeness(h[0], h[1])))
    return out


def _near_header(rows) -> tuple[int, list[str]] | None:
    """A row of the first 20 whose labels nearly name header columns (a bench sheet's
    'Wgt in wtr (g)'), for the message; None when there is none."""
    for r, row in enumerate(rows[:20]):
        texts = [t for c in row if isinstance(c, str) and (t := " ".join(c.split()))]
        if len(texts) >= 2 and _nearest_labels(texts):
            return r, texts
    return None


HEADER_FIELDS = ("gyration", "height", "mass", "mass_ssd", "mass_in_water", "specimen_id", "mix_id")
"""The vocabulary fields a table header of a log or a bench sheet is made of."""


def once_per_cell(problems: list[Problem]) -> list[Problem]:
    """Each bad cell once: the first problem found for a cell (e.g. a formula without a saved
    value) hides what the readers then say about the empty cell it reads as."""
    seen, out = set(), []
    for p in problems:
        key = (p.file, p.sheet, p.row, p.column) if p.column else (p.file, p.sheet, p.row, p.message)
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def _check_duplicates(parsed: ParsedFile) -> None:
    """The same specimen, mix or result twice in one file is a mistake, not a replace."""
    for label, records, key in (
        ("mix", parsed.mixes, lambda m: m.id),
        ("specimen", parsed.specimens, lambda s: s.id),
        ("Gmb of specimen", parsed.gmb, lambda g: g.specimen_id),
        ("Gmm sample", parsed.gmm, lambda g: f"{g.mix_id} / {g.sample}"),
        ("production sample", parsed.samples, lambda p: f"{p.mix_id} / {p.sample}"),
    ):
        seen: dict[str, str] = {}
        for rec in records:
            k = key(rec)
            if k in seen:
                w = rec.where
                parsed.problems.append(Problem(w.file, f"{label} '{k}' appears twice in this file (also at {seen[k]}); expected it once", w.sheet, w.row, w.column))
            else:
                w = rec.where
                seen[k] = ":".join(str(x) for x in (w.sheet, w.row) if x is not None) or "above"
