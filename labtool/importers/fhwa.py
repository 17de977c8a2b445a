"""Adapter for the FHWA Turner-Fairbank workbook (sample_data/fhwa-pitc/Data.xlsx).

Recognised by content: a sheet whose first cell is 'Number of gyrations' with mixture names
in the first row and 'Rep n' in the second (%Gmm at every gyration, no heights), a gradation
sheet with 'Sieve size (mm)' and '(as-produced)' columns, and a 'Parameter' sheet with
'As-designed'/'As-built' columns (the job-mix formula).

Readings (docs/import-formats.md):
- Mix ids are the names before any bracket or line break: '20RAP (Control)' -> '20RAP'.
- The curves were compacted from produced mix, so the mix takes the as-produced gradation and
  the as-built JMF values where the sheet gives them (as-designed otherwise); both are kept
  in the mix's extra values.
- Ndes (50) and NMAS (12.5 mm) are given once, under 40RAP-B; the study used them for all
  three mixes (every curve stops at N = 50), so they apply to all three.
- The binder viscosity at compaction is not given: the Superpave default 0.28 Pa·s is used
  and recorded as defaulted. Gsb and Gb are not given and stay empty.
- Specimen ids are MIX-R1..R3 for 'Rep 1..3'.
"""

from __future__ import annotations

import re

from labtool.errors import Problem, column_letter
from labtool.importers.cells import clean_text, norm_label, parse_number
from labtool.importers.parsed import ParsedGmm, ParsedGyration, ParsedMix, ParsedSpecimen, Where
from labtool.importers.tables import Sheet, Table
from labtool.volumetrics.formulas import gsb_from_vma


def mix_name(cell) -> str | None:
    """The mix id in an FHWA header cell: its first word ("20RAP (PG 64-22)" gives "20RAP").

    Parameters
    ----------
    cell : object
        The header cell (None or text).

    Returns
    -------
    str or None
    """
    text = clean_text(str(cell).replace("\n", " ")) if cell is not None else None
    if not text:
        return None
    return re.split(r"[\s(]", text, maxsplit=1)[0]


def _curve_sheet(table: Table) -> Sheet | None:
    for sheet in table.sheets:
        rows = sheet.rows
        if len(rows) > 2 and rows[0] and norm_label(rows[0][0]) == "number of gyrations" \
                and any(norm_label(c).startswith("rep") for c in rows[1]):
            return sheet
    return None


def _gradation_sheet(table: Table) -> Sheet | None:
    for sheet in table.sheets:
        rows = sheet.rows
        if len(rows) > 2 and any(norm_label(c) == "sieve size mm" for c in rows[0]) \
                and any("as produced" in norm_label(c) for c in rows[1]):
            return sheet
    return None


def _jmf_sheet(table: Table) -> Sheet | None:
    for sheet in table.sheets:
        rows = sheet.rows
        if len(rows) > 2 and rows[1] and norm_label(rows[1][0]) == "parameter" \
                and any(norm_label(c) == "as built" for c in rows[1]):
            return sheet
    return None


def looks_like_fhwa(table: Table) -> bool:
    """Whether a workbook has the FHWA PITC layout: a per-gyration %Gmm sheet, a gradation
    sheet and a job-mix-formula sheet (docs/import-formats.md).

    Parameters
    ----------
    table : Table

    Returns
    -------
    bool
    """
    return table.kind == "workbook" and all(f(table) is not None for f in (_curve_sheet, _gradation_sheet, _jmf_sheet))


JMF_FIELDS = {
    "gmm": "gmm", "gse": "gse", "ndes": "ndes", "nmas mm": "nmas_mm", "pb pct": "pb_pct",
    "base binder pg": "binder_grade",
}


def parse_fhwa(table: Table) -> tuple[list[ParsedMix], list[ParsedSpecimen], list[ParsedGmm], list, list]:
    """Read an FHWA PITC workbook: mixes from the job-mix formula and the gradations, curve-only
    specimens (%Gmm [% of Gmm] per gyration), and Gmm [-] per mix.

    Parameters
    ----------
    table : Table
        The workbook as read by ``labtool.importers.tables``.

    Returns
    -------
    tuple
        (mixes, specimens, Gmm results, problems, warnings); problems and warnings name file,
        sheet, row and column.
    """
    file = table.file
    problems: list[Problem] = []
    warnings: list[Problem] = []
    mixes: dict[str, ParsedMix] = {}

    # Job-mix formula: row 0 mix names over (as-designed, as-built) column pairs.
    jmf = _jmf_sheet(table)
    assert jmf is not None  # the caller has checked looks_like_fhwa
    names = jmf.rows[0]
    pairs = [(i, m) for i, c in enumerate(names) if (m := mix_name(c))]
    jmf_values: dict[str, dict[str, dict]] = {m: {"as_designed": {}, "as_built": {}} for _, m in pairs}
    for r, row in enumerate(jmf.rows[2:], start=2):
        label = norm_label(row[0]) if row else ""
        if not label:
            continue
        for i, m in pairs:
            for offset, which in ((0, "as_designed"), (1, "as_built")):
                cell = row[i + offset] if i + offset < len(row) else None
                if cell is None:
                    continue
                value: float | str | None
                try:
                    value = parse_number(cell)
                except ValueError:
                    value = clean_text(cell)
                jmf_values[m][which][label] = value
    shared_design = jmf_values[pairs[0][1]]["as_designed"] if pairs else {}
    for _, m in pairs:
        mix = ParsedMix(id=m, where=Where(file, jmf.name, 1))
        designed, built = jmf_values[m]["as_designed"], jmf_values[m]["as_built"]
        for label, attr in JMF_FIELDS.items():
            value = built.get(label, designed.get(label, shared_design.get(label) if attr in ("ndes", "nmas_mm") else None))
            if value is None:
                continue
            if attr == "binder_grade":
                mix.binder_grade = f"PG {value} (base binder, continuous grade)"
            elif attr == "ndes":
                mix.ndes = int(value)
            elif attr != "gmm":
                setattr(mix, attr, float(value))
        mix.notes = "FHWA TFHRC PITC study (MIT licence); as-built JMF values where given"
        mix.extra = {"jmf_as_designed": designed, "jmf_as_built": built}
        gmm, va, vma = (built.get(k, designed.get(k)) for k in ("gmm", "va at ndes pct", "vma pct"))
        if isinstance(gmm, float) and isinstance(va, float) and isinstance(vma, float) and mix.pb_pct is not None:
            # The workbook gives no Gsb; its JMF's VMA and Va at Ndes imply one (docs/import-formats.md).
            mix.gsb = gsb_from_vma(gmm, va, mix.pb_pct, vma)
            mix.extra["gsb_source"] = "JMF: Gsb = Gmm·(1 - Va/100)·(100 - Pb)/(100 - VMA)"
        mixes[m] = mix
    gmms = []
    for m, mix in mixes.items():
        g = jmf_values[m]["as_built"].get("gmm") or jmf_values[m]["as_designed"].get("gmm")
        if isinstance(g, float):
            gmms.append(ParsedGmm(m, "JMF as-built", "value", g, Where(file, jmf.name, 4)))

    # Gradation: sieve mm in the column headed 'Sieve size (mm)', mixes '(as-produced)'.
    grad = _gradation_sheet(table)
    assert grad is not None  # the caller has checked looks_like_fhwa
    sieve_col = next(i for i, c in enumerate(grad.rows[0]) if norm_label(c) == "sieve size mm")
    produced = [(i, mix_name(c)) for i, c in enumerate(grad.rows[1]) if "as produced" in norm_label(c)]
    target_col = next((i for i, c in enumerate(grad.rows[1]) if norm_label(c) == "target"), None)
    for i, m in produced:
        if m not in mixes:
            problems.append(Problem_at(file, grad.name, 2, i, f"gradation for mix '{m}' has no JMF column; expected the same mixes in both sheets"))
            continue
        target = []
        for r, row in enumerate(grad.rows[2:], start=2):
            size = parse_number(row[sieve_col]) if row[sieve_col] is not None else None
            if size is None:
                continue  # 'Pan'
            p = parse_number(row[i])
            if p is None:
                continue
            mixes[m].sieves.append((size, p))
            if target_col is not None and row[target_col] is not None:
                target.append((size, parse_number(row[target_col])))
        mixes[m].extra["target_gradation"] = target

    # Curves: %Gmm per gyration, mixture names every three columns.
    curves = _curve_sheet(table)
    assert curves is not None  # the caller has checked looks_like_fhwa
    top, reps = curves.rows[0], curves.rows[1]
    specimens = []
    current = None
    for i in range(1, len(reps)):
        if i < len(top) and top[i] is not None:
            current = mix_name(top[i])
        rep = clean_text(reps[i])
        if current is None or rep is None:
            continue
        digits = re.search(r"(\d+)", rep)
        spec_id = f"{current}-R{digits.group(1) if digits else i}"
        gyrations = []
        for r, row in enumerate(curves.rows[2:], start=2):
            n = parse_number(row[0]) if row[0] is not None else None
            if n is None:
                continue
            try:
                pct = parse_number(row[i])
            except ValueError as exc:
                problems.append(Problem_at(file, curves.name, r + 1, i, f"%Gmm: {exc}; expected a percentage"))
                continue
            if pct is None:
                continue
            gyrations.append(ParsedGyration(int(n), None, pct))
        if current not in mixes:
            problems.append(Problem_at(file, curves.name, 1, i, f"curve for mix '{current}' has no JMF column"))
            continue
        specimens.append(ParsedSpecimen(
            id=spec_id, mix_id=current, where=Where(file, curves.name, 2, column_letter(i)),
            curve_kind="pct_gmm", gyrations=gyrations, gyration_target=mixes[current].ndes))
    return list(mixes.values()), specimens, gmms, problems, warnings


def Problem_at(file: str, sheet: str | None, row: int, col0: int, message: str) -> Problem:
    return Problem(file, message, sheet, row, column_letter(col0))
