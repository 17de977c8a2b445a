"""Gravities sheets: one row per Rice (Gmm) or SSD (Gmb) result, as a value or as masses.

Header row (names matched loosely): Test (Gmm or Gmb), Mix, Specimen (Gmb rows), Sample
(optional, Gmm rows), Method (optional: value, bowl, flask, ssd — inferred from the masses
given), Value, A dry mass (g), B SSD mass (g), C mass in water (g), D flask + water (g),
E flask + water + sample (g), Lot and Sublot (optional, Gmb rows: the specimen's lot and
sublot, as a log's Lot and Sublot rows).
"""

from __future__ import annotations

import re

from labtool.errors import Problem, column_letter
from labtool.importers import limits, vocabulary
from labtool.importers.cells import clean_text, norm_label, parse_number
from labtool.importers.parsed import ParsedGmb, ParsedGmm, Where
from labtool.importers.tables import Sheet
from labtool.volumetrics.density import gmb_ssd, gmm_bowl, gmm_flask, ssd_absorption_pct

def _lettered(letter: str, key: str) -> re.Pattern:
    """A mass column: its letter first ('A', 'A dry mass (g)') or a spelling of the vocabulary."""
    return re.compile(rf"^{letter}\b|{vocabulary.BY_KEY[key].pattern.pattern}")


COLUMNS = {
    "test": re.compile(r"^(test|kind|type|property)$"),
    "mix": vocabulary.BY_KEY["mix_id"].pattern,
    "specimen": re.compile(r"^(specimen|spec)( id| no| number| name)?$"),
    "sample": re.compile(r"^(sample|sample id|replicate|rep)$"),
    "method": re.compile(r"^method$"),
    "value": re.compile(r"^(value|g|specific gravity|result)$"),
    "a": _lettered("a", "mass"),
    "b": _lettered("b", "mass_ssd"),
    "c": _lettered("c", "mass_in_water"),
    "d": re.compile(r"^d\b|^flask( and| \+)? water\b"),
    "e": re.compile(r"^e\b|^flask( and| \+)? (water )?(and |\+ )?sample\b"),
    "lot": vocabulary.BY_KEY["lot"].pattern,
    "sublot": vocabulary.BY_KEY["sublot"].pattern,
}
"""Columns of a gravities sheet: the masses are the shared vocabulary's, also headed by their
letter ('A dry mass (g)'); 'Sample' here is the Rice replicate, not the specimen."""


def find_header(sheet: Sheet) -> tuple[int, dict[str, int]] | None:
    """The header row of a gravities sheet and its columns, within the first 50 rows.

    Parameters
    ----------
    sheet : Sheet

    Returns
    -------
    tuple or None
        (0-based row, {column key: 0-based column}), or None when no row names the columns.
    """
    for r, row in enumerate(sheet.rows[:50]):
        cols: dict[str, int] = {}
        for i, cell in enumerate(row):
            label = norm_label(cell)
            for key, pattern in COLUMNS.items():
                if key not in cols and pattern.match(label):
                    cols[key] = i
                    break
        if "test" in cols and ("value" in cols or "a" in cols):
            return r, cols
        if "test" not in cols and implied_test(cols) is not None:
            return r, cols
    return None


def implied_test(cols: dict[str, int]) -> str | None:
    """A bench sheet without a Test column: a Specimen column with A, B and C masses is SSD
    Gmb; a Mix column with A and C (bowl) or A, D and E (flask) and no Specimen is Rice Gmm."""
    if "specimen" in cols and {"a", "b", "c"} <= cols.keys():
        return "gmb"
    if "mix" in cols and "specimen" not in cols and "b" not in cols and "a" in cols and ("c" in cols or {"d", "e"} <= cols.keys()):
        return "gmm"
    return None


def looks_like_gravities(sheet: Sheet) -> bool:
    """Whether a sheet holds Gmm/Gmb results (a header :func:`find_header` recognises).

    Parameters
    ----------
    sheet : Sheet

    Returns
    -------
    bool
    """
    return find_header(sheet) is not None


def parse_gravities(sheet: Sheet, file: str) -> tuple[list[ParsedGmm], list[ParsedGmb], list, list]:
    """Read a gravities sheet: Rice results (Gmm by bowl A/(A − C) or flask A/(A + D − E),
    AASHTO T 209) and bulk gravities (Gmb = A/(B − C), SSD, AASHTO T 166), masses in g.

    Parameters
    ----------
    sheet : Sheet
    file : str
        The file name for messages.

    Returns
    -------
    tuple
        (Gmm results, Gmb results, problems, warnings).
    """
    where = Where(file, sheet.name)
    problems: list[Problem] = []
    warnings: list[Problem] = []
    header = find_header(sheet)
    if header is None:
        return [], [], [where.problem("no header with a 'Test' column and a 'Value' or 'A' mass column")], []
    hrow, cols = header
    gmms: list[ParsedGmm] = []
    gmbs: list[ParsedGmb] = []
    sample_counter: dict[str, int] = {}
    for r in range(hrow + 1, len(sheet.rows)):
        row = sheet.rows[r]
        if all(c is None for c in row):
            continue
        rown = r + 1

        def cell(key):
            i = cols.get(key)
            return row[i] if i is not None and i < len(row) else None

        def num(key, label):
            try:
                return parse_number(cell(key))
            except ValueError as exc:
                problems.append(where.problem(f"{label}: {exc}; expected a number", rown, column_letter(cols[key])))
                raise

        test = norm_label(cell("test")) if "test" in cols else implied_test(cols)
        mix = clean_text(cell("mix"))
        if test == "rice" or vocabulary.BY_KEY["gmm"].matches(test):
            test = "gmm"
        elif test in ("bulk", "ssd") or vocabulary.BY_KEY["gmb"].matches(test):
            test = "gmb"
        else:
            problems.append(where.problem(f"test '{cell('test')}' is not Gmm or Gmb; expected 'Gmm' (Rice) or 'Gmb' (bulk)", rown, column_letter(cols["test"])))
            continue
        try:
            value = num("value", "value") if "value" in cols else None
            a = num("a", "A (dry mass)") if "a" in cols else None
            b = num("b", "B (SSD mass)") if "b" in cols else None
            c = num("c", "C (mass in water)") if "c" in cols else None
            d = num("d", "D (flask + water)") if "d" in cols else None
            e = num("e", "E (flask + water + sample)") if "e" in cols else None
        except ValueError:
            continue
        method = norm_label(cell("method")) or None
        first_col = column_letter(cols.get("value", cols.get("a", 0)))
        for mass, label, key in ((a, "A", "a"), (b, "B", "b"), (c, "C", "c"), (d, "D", "d"), (e, "E", "e")):
            if mass is not None and mass <= 0 and key != "c":
                problems.append(where.problem(f"{label} mass {mass:g} g is not positive; expected a mass in grams", rown, column_letter(cols[key])))
        if test == "gmm":
            if mix is None:
                problems.append(where.problem("Gmm row has no mix; expected the mix id", rown, column_letter(cols.get("mix", cols["test"]))))
                continue
            if clean_text(cell("lot")) is not None or clean_text(cell("sublot")) is not None:
                warnings.append(where.problem("Lot/Sublot of a Rice (Gmm) row is not kept: lots group specimens; "
                                              "expected them on the Gmb rows or in the logs", rown,
                                              column_letter(cols["lot" if "lot" in cols else "sublot"])))
            sample = clean_text(cell("sample"))
            numbered = sample is None
            if sample is None:
                sample_counter[mix] = sample_counter.get(mix, 0) + 1
                sample = str(sample_counter[mix])
            if method is None:
                method = "bowl" if a is not None and c is not None else "flask" if a is not None and d is not None and e is not None else "value"
            if method == "bowl":
                if a is None or c is None:
                    problems.append(where.problem("bowl method needs A (dry mass) and C (mass in water)", rown, first_col))
                    continue
                if a - c <= 0:
                    problems.append(where.problem(f"A − C = {a - c:g} g is not positive; expected C (in water) below A (dry)", rown, column_letter(cols["c"])))
                    continue
                g = gmm_bowl(a, c)
            elif method == "flask":
                if a is None or d is None or e is None:
                    problems.append(where.problem("flask method needs A, D and E masses", rown, first_col))
                    continue
                if a + d - e <= 0:
                    problems.append(where.problem(f"A + D − E = {a + d - e:g} g is not positive; expected E < A + D", rown, column_letter(cols["e"])))
                    continue
                g = gmm_flask(a, d, e)
            elif method == "value":
                if value is None:
                    problems.append(where.problem(_no_value("Gmm", {"A": a, "C": c, "D": d, "E": e}, "A and C (bowl) or A, D and E (flask)", cols),
                                                  rown, first_col))
                    continue
                g = value
            else:
                problems.append(where.problem(f"method '{method}' is not known for Gmm; expected value, bowl or flask", rown, column_letter(cols["method"])))
                continue
            if method != "value":
                _value_disagrees(warnings, where, value, g, "A/(A − C)" if method == "bowl" else "A/(A + D − E)",
                                 rown, cols)
            if not (limits.SPECIFIC_GRAVITY_RANGE[0] < g < limits.SPECIFIC_GRAVITY_RANGE[1]):
                problems.append(where.problem(f"Gmm {g:.4f} is outside 1.5–3.5; expected a specific gravity", rown, first_col))
                continue
            gmms.append(ParsedGmm(mix, sample, method, g, Where(file, sheet.name, rown),
                                  mass_dry_g=a, mass_in_water_g=c if method == "bowl" else None,
                                  mass_flask_water_g=d if method == "flask" else None,
                                  mass_flask_sample_water_g=e if method == "flask" else None,
                                  sample_numbered=numbered))
        else:
            specimen = clean_text(cell("specimen"))
            if specimen is None:
                problems.append(where.problem("Gmb row has no specimen; expected the specimen id", rown, column_letter(cols.get("specimen", cols["test"]))))
                continue
            if method is None:
                method = "ssd" if a is not None and b is not None and c is not None else "value"
            absorption = None
            if method == "ssd":
                if a is None or b is None or c is None:
                    problems.append(where.problem("SSD method needs A (dry), B (SSD) and C (in water) masses", rown, first_col))
                    continue
                if b - c <= 0 or b < a:
                    problems.append(where.problem(f"masses A {a:g}, B {b:g}, C {c:g} g are inconsistent; expected B ≥ A and B > C", rown, column_letter(cols["b"])))
                    continue
                g = gmb_ssd(a, b, c)
                absorption = ssd_absorption_pct(a, b, c)
                if absorption > limits.SSD_ABSORPTION_LIMIT_PCT:
                    warnings.append(where.problem(f"specimen {specimen}: water absorption {absorption:.2f} % exceeds 2.0 %; the SSD method is not valid (use AASHTO T 331 or T 275)", rown, column_letter(cols["b"])))
            elif method == "value":
                if value is None:
                    problems.append(where.problem(_no_value("Gmb", {"A": a, "B": b, "C": c}, "A (dry), B (SSD) and C (in water)", cols),
                                                  rown, first_col))
                    continue
                g = value
            else:
                problems.append(where.problem(f"method '{method}' is not known for Gmb; expected value or ssd", rown, column_letter(cols["method"])))
                continue
            if method == "ssd":
                _value_disagrees(warnings, where, value, g, "A/(B − C)", rown, cols)
            if not (limits.SPECIFIC_GRAVITY_RANGE[0] < g < limits.SPECIFIC_GRAVITY_RANGE[1]):
                problems.append(where.problem(f"Gmb {g:.4f} is outside 1.5–3.5; expected a specific gravity", rown, first_col))
                continue
            gmbs.append(ParsedGmb(specimen, method, g, Where(file, sheet.name, rown), mass_dry_g=a,
                                  mass_ssd_g=b, mass_in_water_g=c, absorption_pct=absorption, mix_id=mix,
                                  lot=clean_text(cell("lot")), sublot=clean_text(cell("sublot"))))
    if not gmms and not gmbs and not problems:
        problems.append(where.problem("no Gmm or Gmb rows under the header", hrow + 1))
    return gmms, gmbs, problems, warnings


MASS_NAMES = {"A": "'A dry mass (g)' or 'Mass in air (g)'", "B": "'B SSD mass (g)' or 'Mass SSD (g)'",
              "C": "'C mass in water (g)' or 'Mass in water (g)'", "D": "'D flask + water (g)'",
              "E": "'E flask + water + sample (g)'"}


def _no_value(test: str, masses: dict, needed: str, cols: dict) -> str:
    """Why a row without a Value has no result: which masses it has, which it lacks."""
    given = [k for k, v in masses.items() if v is not None]
    if not given:
        return f"{test} row has neither a value nor masses; expected a Value or the masses {needed}"
    lacking = [k for k in masses if masses[k] is None]
    hints = "; ".join(f"{k}: no column named {MASS_NAMES[k]}" if k.lower() not in cols else f"{k} is empty" for k in lacking)
    return f"{test} row has mass {', '.join(given)} but not {', '.join(lacking)} ({hints}); expected a Value or the masses {needed}"


VALUE_ROUNDING = 0.0005
"""A Value cell beside masses may be the rounded result (3 decimals); beyond this it disagrees."""


def _value_disagrees(warnings: list, where: Where, value: float | None, computed: float, formula: str,
                     rown: int, cols: dict[str, int]) -> None:
    """A row with both a Value and masses: the masses are used; say so when they disagree."""
    if value is not None and abs(value - computed) > VALUE_ROUNDING:
        warnings.append(where.problem(f"Value {value:g} differs from {formula} = {computed:.4f} from the masses; "
                                      "the masses are used (leave Value empty, or set Method to 'value' to use it)",
                                      rown, column_letter(cols["value"])))
