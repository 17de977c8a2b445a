"""Mix design sheets: a label column and one column per mix.

    Mix ID            | 3N30    | 3N50
    Pb (%)            | 5.5     | 5.3
    Gb                | 1.03    | 1.03
    ...
    Sieve (mm)        | % passing
    12.5              | 100     | 100
    9.5               | 94.1    | 94.7

Property rows come first (any order), then the 'Sieve (mm)' row, then one row per sieve,
coarsest first. See docs/import-formats.md for every recognised label.
"""

from __future__ import annotations

import re

from labtool.errors import column_letter
from labtool.importers import limits, vocabulary
from labtool.importers.cells import clean_text, norm_label, parse_number
from labtool.importers.parsed import ParsedGmm, ParsedMix, Where
from labtool.importers.tables import Sheet

MIX_ID = vocabulary.BY_KEY["mix_id"].pattern
SIEVE = re.compile(r"^sieve( size)?( mm)?$|^sieve opening( mm)?$")

PROPERTIES: list[tuple[str, re.Pattern, str]] = [
    # The design summary (design specimens' averages, as DOT design forms report them):
    # first, so that 'Gmm at Nini (%)' is not read as the Gmm row.
    ("summary_pct_gmm_nini", re.compile(r"^(pct )?gmm (at |@ )?n ?ini(tial)?\b"), "summary_pct"),
    ("summary_pct_gmm_ndes", re.compile(r"^(pct )?gmm (at |@ )?n ?des(ign)?\b"), "summary_pct"),
    ("summary_pct_gmm_nmax", re.compile(r"^(pct )?gmm (at |@ )?n ?max(imum)?\b"), "summary_pct"),
    ("summary_va_ndes_pct", re.compile(r"^(va|air voids) (at |@ )?n ?des(ign)?\b"), "summary_pct"),
    ("summary_nini", re.compile(r"^(n ?ini(tial)?|initial gyrations)$"), "integer"),
    ("summary_nmax", re.compile(r"^(n ?max(imum)?|maximum gyrations)$"), "integer"),
    ("design_id", re.compile(r"^(design|trial series)( id| name| no)?$"), "text"),
    ("nmas_mm", re.compile(r"^(nmas|nominal maximum (aggregate )?size)\b"), "number"),
    ("pb_pct", re.compile(r"^(pb|binder content|asphalt content|ac)\b"), "number"),
    ("gsb", re.compile(r"^(gsb|aggregate bulk specific gravity|bulk specific gravity of aggregate)\b"), "number"),
    ("gse", re.compile(r"^(gse|effective specific gravity)\b"), "number"),
    ("gb", re.compile(r"^(gb|binder specific gravity)\b"), "number"),
    ("gmm", vocabulary.BY_KEY["gmm"].pattern, "number"),
    ("binder_viscosity_pa_s", re.compile(r"^(binder )?viscosity\b"), "viscosity"),
    ("binder_grade", re.compile(r"^(binder grade|binder|pg|performance grade|binder pg)\b"), "text"),
    ("traffic_mesal", re.compile(r"^(design )?traffic\b|^esals?\b"), "number"),
    ("ndes", re.compile(r"^(ndes|n design|design gyrations|ndesign)\b"), "integer"),
    ("r50_override_mm", re.compile(r"^r50\b"), "number"),
    ("notes", re.compile(r"^(notes?|remarks?|comments?)\b"), "text"),
    # submittal fields, printed in the sheet's project block (kept in the mix's extra)
    ("submittal_project", re.compile(r"^project( name| no| number| id)?$"), "submittal"),
    ("submittal_client", re.compile(r"^(client|owner|agency)( name)?$"), "submittal"),
    ("submittal_contract", re.compile(r"^contract( no| number| id)?$"), "submittal"),
    ("submittal_lot", re.compile(r"^lot( no| number| id)?$"), "submittal"),
    ("submittal_sample", re.compile(r"^sample( no| number| id)?$"), "submittal"),
    ("submittal_stockpile_blend", re.compile(r"^(stockpile blend|stockpile percentages|blend)$"), "submittal"),
]

US_SIEVES_MM = {
    "2 in": 50.0, "1 1 2 in": 37.5, "1 in": 25.0, "3 4 in": 19.0, "1 2 in": 12.5, "3 8 in": 9.5,
    "1 4 in": 6.3, "no 4": 4.75, "no 8": 2.36, "no 16": 1.18, "no 30": 0.6, "no 50": 0.3,
    "no 100": 0.15, "no 200": 0.075,
}


def _find_rows(sheet: Sheet) -> tuple[int | None, int | None]:
    mix_row = sieve_row = None
    for r, row in enumerate(sheet.rows[:300]):
        label = norm_label(row[0]) if row else ""
        if mix_row is None and MIX_ID.match(label):
            mix_row = r
        elif sieve_row is None and SIEVE.match(label):
            sieve_row = r
    return mix_row, sieve_row


def looks_like_mix_design(sheet: Sheet) -> bool:
    """Whether a sheet has the mix design layout: a 'Mix ID' row above a 'Sieve (mm)' row.

    Parameters
    ----------
    sheet : Sheet

    Returns
    -------
    bool
    """
    mix_row, sieve_row = _find_rows(sheet)
    return mix_row is not None and sieve_row is not None and mix_row < sieve_row


GRADATION_MISSING_HINTS = ("nmas_mm", "pb_pct", "gsb", "gb")
"""Property rows that only a mix design has: with one of them and no 'Sieve (mm)' row, the
sheet is a mix design that lost its gradation, not some other sheet."""


def missing_gradation(sheet: Sheet, file: str):
    """A problem for a mix design sheet without a 'Sieve (mm)' row, else None."""
    mix_row, sieve_row = _find_rows(sheet)
    if mix_row is None or sieve_row is not None:
        return None
    keys = {k for row in sheet.rows[mix_row + 1:300] if row
            for k, pat, _ in PROPERTIES if pat.match(norm_label(row[0]))}
    if not keys & set(GRADATION_MISSING_HINTS):
        return None
    return Where(file, sheet.name).problem(
        "mix design has no 'Sieve (mm)' row; expected the gradation below the properties: a 'Sieve (mm)' row, "
        "then one row per sieve with % passing", mix_row + 1, "A")


def _check_summary(mix: ParsedMix, at: dict, where: Where) -> list:
    """Check a mix's design summary and store it as points (gyration, %Gmm): each %Gmm needs
    its gyration level (Nini, Ndes, Nmax rows), Va at Ndes stands for %Gmm = 100 - Va, and
    density must rise with the gyrations (docs/import-formats.md, "Design summaries")."""
    d = mix.extra["design_summary"]
    problems = []
    if "va_ndes_pct" in d:
        pct = 100.0 - d["va_ndes_pct"]
        if "pct_gmm_ndes" in d and abs(d["pct_gmm_ndes"] - pct) > 0.05:
            problems.append(where.problem(
                f"mix {mix.id}: %Gmm at Ndes {d['pct_gmm_ndes']:g} and Va at Ndes {d['va_ndes_pct']:g} % "
                "disagree; expected %Gmm = 100 - Va", *at["va_ndes_pct"]))
        d.setdefault("pct_gmm_ndes", pct)
    levels = {"nini": d.get("nini"), "ndes": mix.ndes, "nmax": d.get("nmax")}
    points = []
    for level, name in (("nini", "Nini"), ("ndes", "Ndes"), ("nmax", "Nmax")):
        key = f"pct_gmm_{level}"
        if key not in d:
            continue
        where_at = at.get(key) or at["va_ndes_pct"]  # %Gmm at Ndes may stand for the Va row
        if levels[level] is None:
            problems.append(where.problem(f"mix {mix.id}: %Gmm at {name} given without an '{name}' row; "
                                          f"expected the gyration count {name}", *where_at))
            continue
        points.append((int(levels[level]), float(d[key]), where_at))
    for (n1, p1, _), (n2, p2, w2) in zip(points, points[1:]):
        if not n2 > n1:
            problems.append(where.problem(f"mix {mix.id}: design summary gyrations {n1} then {n2}; "
                                          "expected Nini < Ndes < Nmax", *w2))
        elif not p2 > p1:
            problems.append(where.problem(f"mix {mix.id}: %Gmm {p2:g} at N = {n2} is not above {p1:g} at "
                                          f"N = {n1}; expected density to rise with gyrations", *w2))
    d["points"] = [[n, p] for n, p, _ in points]
    return problems


def sieve_size_mm(cell) -> float | None:
    """Sieve opening in mm from '12.5', 12.5, '12.5 mm', 'No. 4', 'No.4', '#4', '3/8 in', '3/8"'."""
    try:
        x = parse_number(cell)
        return x
    except ValueError:
        pass
    label = norm_label(str(cell).replace("/", " ").replace('"', " in").replace("#", " no "))
    m = re.fullmatch(r"(\d+(?: \d+)?) mm", label)
    if m:
        return float(m.group(1).replace(" ", "."))
    label = label.replace("inches", "in").replace("inch", "in").replace("number", "no")
    return US_SIEVES_MM.get(label)


def parse_mix_design(sheet: Sheet, file: str) -> tuple[list[ParsedMix], list[ParsedGmm], list, list]:
    """Read a mix design sheet: gradation (sieve [mm], passing [%]), Pb [% by mass of mix],
    Gsb, Gb, binder grade and viscosity [Pa·s], Ndes [gyrations], traffic [million ESALs], and
    Rice results given with the design (docs/import-formats.md).

    Parameters
    ----------
    sheet : Sheet
    file : str
        The file name for messages.

    Returns
    -------
    tuple
        (mixes, Gmm results, problems, warnings).
    """
    where = Where(file, sheet.name)
    problems, warnings = [], []
    rows = sheet.rows
    mix_row, sieve_row = _find_rows(sheet)
    if mix_row is None or sieve_row is None:
        return [], [], [where.problem("no 'Mix ID' row followed by a 'Sieve (mm)' row; expected the mix design layout")], []
    ids_row = rows[mix_row]
    columns = [(i, t) for i, c in enumerate(ids_row) if i > 0 and (t := clean_text(c)) is not None]
    if not columns:
        return [], [], [where.problem("'Mix ID' row has no mix ids; expected one column per mix", mix_row + 1)], []
    seen: dict[str, int] = {}
    for i, mix_id in columns:
        if mix_id in seen:
            problems.append(where.problem(f"mix '{mix_id}' appears in two columns ({column_letter(seen[mix_id])} and {column_letter(i)}); expected each mix once", mix_row + 1, column_letter(i)))
        seen[mix_id] = i
    mixes = {i: ParsedMix(id=mix_id, where=Where(file, sheet.name, mix_row + 1, column_letter(i))) for i, mix_id in columns}
    gmms: list[ParsedGmm] = []
    summary_rows: dict[int, dict] = {}

    for r in range(mix_row + 1, sieve_row):
        row = rows[r]
        if not row or row[0] is None:
            continue
        label = norm_label(row[0])
        prop = next(((k, kind) for k, pat, kind in PROPERTIES if pat.match(label)), None)
        if prop is None:
            warnings.append(where.problem(f"row label '{row[0]}' is not a known mix property; row kept out of the store", r + 1, "A"))
            continue
        key, kind = prop
        for i, mix in mixes.items():
            cell = row[i] if i < len(row) else None
            if cell is None:
                continue
            at = (r + 1, column_letter(i))
            if kind == "text":
                setattr(mix, key, clean_text(cell))
                continue
            if kind == "submittal":
                mix.extra.setdefault("submittal", {})[key[len("submittal_"):]] = clean_text(cell)
                continue
            try:
                x = parse_number(cell)
                if x is None:  # a text cell with no digits at all, such as '%'
                    raise ValueError(f"'{cell}' is not a number")
            except ValueError as exc:
                problems.append(where.problem(f"{row[0]}: {exc}; expected a number", *at))
                continue
            if kind == "viscosity":
                words = set(label.split())
                if words & {"cp", "mpa"}:
                    x = x / 1000.0
                lo, hi = limits.BINDER_VISCOSITY_RANGE_PA_S
                if not lo <= x <= hi:
                    problems.append(where.problem(f"binder viscosity {x:g} Pa·s is outside {lo:g}–{hi:g}; expected Pa·s (or label the row 'Viscosity (cP)')", *at))
                    continue
            if kind == "integer":
                if x != int(x) or x <= 0:
                    problems.append(where.problem(f"{row[0]} {x:g} is not a positive whole number", *at))
                    continue
                x = int(x)
            if key == "pb_pct" and not limits.BINDER_CONTENT_RANGE_PCT[0] <= x <= limits.BINDER_CONTENT_RANGE_PCT[1]:
                problems.append(where.problem(f"Pb {x:g} % is outside 0.5–15 %; expected binder content in percent of total mix mass", *at))
                continue
            if key == "gb" and not limits.GB_RANGE[0] <= x <= limits.GB_RANGE[1]:
                problems.append(where.problem(f"Gb {x:g} is outside 0.95–1.15; expected a binder specific gravity", *at))
                continue
            if key in ("gsb", "gse", "gmm") and not limits.SPECIFIC_GRAVITY_RANGE[0] < x < limits.SPECIFIC_GRAVITY_RANGE[1]:
                problems.append(where.problem(f"{row[0]} {x:g} is outside 1.5–3.5; expected a specific gravity", *at))
                continue
            if (key in ("nmas_mm", "r50_override_mm") and x <= 0) or (key == "traffic_mesal" and x < 0):
                problems.append(where.problem(f"{row[0]} {x:g} is not positive", *at))
                continue
            if key == "gmm":
                gmms.append(ParsedGmm(mix.id, "mix design", "value", x, Where(file, sheet.name, *at)))
            elif key.startswith("summary_"):
                if kind == "summary_pct" and not 0 < x <= 100:
                    problems.append(where.problem(f"{row[0]} {x:g} is outside 0–100; expected a percentage", *at))
                    continue
                mix.extra.setdefault("design_summary", {})[key[len("summary_"):]] = x
                summary_rows.setdefault(i, {})[key[len("summary_"):]] = at
            else:
                setattr(mix, key, x)

    for r in range(sieve_row + 1, len(rows)):
        row = rows[r]
        if not row or all(c is None for c in row):
            continue
        if norm_label(row[0]) == "pan":
            continue
        size = sieve_size_mm(row[0])
        if size is None or size <= 0:
            problems.append(where.problem(f"sieve '{row[0]}' is not a sieve size; expected an opening in mm (e.g. 4.75) or a US name (No. 4)", r + 1, "A"))
            continue
        for i, mix in mixes.items():
            cell = row[i] if i < len(row) else None
            try:
                p = parse_number(cell)
            except ValueError as exc:
                problems.append(where.problem(f"% passing: {exc}; expected a percentage", r + 1, column_letter(i)))
                continue
            if p is None:
                continue  # a mix may skip a sieve
            if not 0 <= p <= 100:
                problems.append(where.problem(f"% passing {p:g} is outside 0–100", r + 1, column_letter(i)))
                continue
            if mix.sieves:
                prev_size, prev_p = mix.sieves[-1]
                if size >= prev_size:
                    problems.append(where.problem(f"sieve {size:g} mm follows {prev_size:g} mm; expected sieves from coarsest to finest", r + 1, "A"))
                    continue
                if p > prev_p + 1e-9:
                    problems.append(where.problem(f"mix {mix.id}: {p:g} % passes {size:g} mm but only {prev_p:g} % passes {prev_size:g} mm; expected % passing not to increase toward finer sieves", r + 1, column_letter(i)))
                    continue
            mix.sieves.append((size, p))
    for i, mix in mixes.items():
        if "design_summary" in mix.extra:
            problems += _check_summary(mix, summary_rows.get(i, {}), where)
        if len(mix.sieves) < 2:
            problems.append(where.problem(f"mix {mix.id} has {len(mix.sieves)} sieve rows; expected a gradation with at least two sieves", sieve_row + 1, column_letter(i)))
    return list(mixes.values()), gmms, problems, warnings
