"""Make the synthetic sample data for the paper's three validation mixes (3N30, 3N50, 3N100)
and the import templates.

What is real and what is synthetic:
- REAL (T. Man's paper, Table 1): the gradations as printed, the binder (PG64-22, 250 cP =
  0.25 Pa·s at 135 °C), and r50 = 1.41 / 1.54 / 1.68 mm (kept as the mixes' r50 override).
- SYNTHETIC (the paper does not give them): Pb, Gb, Gsb, Gmm (Rice masses), the specimen
  masses, heights per gyration and SSD masses. Curves are log-linear in (1 + N),
  %Gmm(N) = p_0 + k·log10(1 + N), with finer mixes compacting more (as the paper observed),
  plus per-specimen scatter in p_0 and k, and heights rounded to 0.1 mm as a compactor
  records them. They are deliberately NOT made with the hybrid model, so that calibrating
  the model on them is not circular. A surface-texture correction C ≈ 0.985 is built in.

The trial series (sample_data/design-3N50/trials.xlsx): design 3N50D, the 3N50 gradation of Table 1 compacted at
four trial binder contents (5.0, 5.5, 6.0, 6.5 %), three specimens each, Ndes = 100 — all
SYNTHETIC except the gradation. The mean air voids follow a smooth decreasing curve through
4.0 % at Pb = 5.60 % (TRIAL_VA); Gmm comes from one aggregate effective gravity (Gse = 2.700),
and only the 5.5 % trial has Rice results, as when a lab carries Gse to the other trials.
Specimen masses give a 115 mm final height, so the lab's denser trials are shorter.

Run from the repository root: .venv/bin/python scripts/make_sample_data.py
Output is deterministic (fixed seed); the files in sample_data/ are its output.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from openpyxl import Workbook

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "sample_data" / "paper-3N"
TEMPLATES = ROOT / "templates" / "import"
SYNTHETIC_NOTE = "SYNTHETIC values except the Table 1 gradation, binder and r50 (scripts/make_sample_data.py)"

SIEVES_MM = [12.5, 9.5, 6.3, 4.75, 2.36, 1.18, 0.60, 0.30, 0.15, 0.075]
TABLE1 = {  # paper Table 1, % passing
    "3N30": [100, 94.1, 71.5, 60.5, 42.4, 29.2, 19.7, 11.5, 6.1, 4.6],
    "3N50": [100, 94.7, 72.2, 61.3, 38.2, 24.9, 16.4, 9.9, 5.7, 4.3],
    "3N100": [100, 95.3, 72.9, 62.0, 34.0, 20.4, 12.8, 7.6, 4.2, 3.0],
}
R50_MM = {"3N30": 1.41, "3N50": 1.54, "3N100": 1.68}
PB_PCT = {"3N30": 5.6, "3N50": 5.3, "3N100": 5.0}       # synthetic
GSB = {"3N30": 2.645, "3N50": 2.650, "3N100": 2.655}    # synthetic
GSE = 2.700                                             # synthetic
GB = 1.030
NDES, NMAX = 100, 160
# Curve parameters per mix (synthetic): %Gmm at N = 0 (p_0) and slope k per decade of (1 + N).
CURVE = {"3N30": (80.0, 8.6), "3N50": (79.3, 8.3), "3N100": (78.6, 8.0)}
CORRECTION = 0.985
DIAMETER_MM = 150.0
TARGET_HEIGHT_MM = 115.0


def gmm_of(pb: float) -> float:
    return 100.0 / ((100.0 - pb) / GSE + pb / GB)


def pct_gmm(mix: str, n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    p0, k = CURVE[mix]
    p0 += rng.normal(0, 0.2)
    k *= math.exp(rng.normal(0, 0.02))
    return p0 + k * np.log10(1.0 + n)


def make_specimen(mix: str, spec_id: str, n_final: int, rng: np.random.Generator) -> dict:
    n = np.arange(0, n_final + 1)
    return logged_specimen(spec_id, mix, n, pct_gmm(mix, n, rng), gmm_of(PB_PCT[mix]), 0.01, rng)


def logged_specimen(spec_id: str, mix: str, n: np.ndarray, pct: np.ndarray, gmm: float, height_sd: float,
                    rng: np.random.Generator) -> dict:
    """Mass, heights (0.1 mm) and SSD masses of a specimen whose true %Gmm curve is ``pct``."""
    gmb_true = gmm * pct[-1] / 100.0
    area_cm2 = math.pi * DIAMETER_MM**2 / 4.0 / 100.0
    h_final = TARGET_HEIGHT_MM * (1 + rng.normal(0, height_sd))
    mass = round(gmb_true / CORRECTION * area_cm2 * h_final / 10.0, 1)
    heights = np.round(h_final * pct[-1] / pct, 1)
    # SSD masses that give Gmb_true with ~0.4 % absorption, rounded to 0.1 g.
    a = mass - round(rng.uniform(0.5, 2.0), 1)
    vol = a / gmb_true
    b = round(a + 0.004 * vol, 1)
    c = round(b - vol, 1)
    return {"id": spec_id, "mix": mix, "n": n, "height": heights, "mass": mass, "ssd": (a, b, c)}


def mix_design_rows(mixes: list[str]) -> list[list]:
    rows = [
        ["Mix ID", *mixes],
        ["NMAS (mm)", *[9.5] * len(mixes)],
        ["Pb (%)", *[PB_PCT[m] for m in mixes]],
        ["Gb", *[GB] * len(mixes)],
        ["Gsb", *[GSB[m] for m in mixes]],
        ["Binder grade", *["PG 64-22"] * len(mixes)],
        ["Binder viscosity (Pa·s)", *[0.25] * len(mixes)],
        ["Ndes", *[NDES] * len(mixes)],
        ["Design traffic (M ESALs)", *[10] * len(mixes)],
        ["r50 override (mm)", *[R50_MM[m] for m in mixes]],
        ["Notes", *[SYNTHETIC_NOTE] * len(mixes)],
        [],
        ["Sieve (mm)", "% passing"],
    ]
    for i, size in enumerate(SIEVES_MM):
        rows.append([size, *[TABLE1[m][i] for m in mixes]])
    return rows


def log_rows(spec: dict, date: str, extra_meta: list[list] | None = None) -> list[list]:
    rows = [
        ["Specimen ID", spec["id"]],
        ["Mix ID", spec["mix"]],
        ["Mass (g)", spec["mass"]],
        ["Diameter (mm)", DIAMETER_MM],
        ["Pressure (kPa)", 600],
        ["Angle (deg)", 1.16],
        ["Gyration target", int(spec["n"][-1])],
        ["Date", date],
        *(extra_meta or []),
        [],
        ["Gyration", "Height (mm)"],
    ]
    rows += [[int(n), float(h)] for n, h in zip(spec["n"], spec["height"])]
    return rows


TRIAL_DESIGN = "3N50D"
TRIAL_PB_PCT = (5.0, 5.5, 6.0, 6.5)
TRIAL_OPTIMUM_PB_PCT = 5.60
TRIAL_NOTE = ("SYNTHETIC trial series: the 3N50 gradation of Table 1 at four binder contents; "
              "everything else made by scripts/make_sample_data.py")


def trial_va_pct(pb: float) -> float:
    """Mean air voids at Ndes of the synthetic trial series: 4.0 % at the optimum, about
    1.1 % less per 0.5 % more binder (a gently flattening curve, as trial series show)."""
    d = pb - TRIAL_OPTIMUM_PB_PCT
    return 4.0 - 2.4 * d + 0.4 * d * d


def trial_mix_id(pb: float) -> str:
    return f"3N50-Pb{pb:.1f}"


def make_trial_specimen(pb: float, k: int, rng: np.random.Generator) -> dict:
    """A trial specimen: %Gmm(N) = p_0 + s·log10(1 + N) through %Gmm(Ndes) = 100 - Va(Pb)
    (specimen scatter 0.15 % in Va), slope s rising a little with Pb (more binder, easier
    compaction)."""
    n = np.arange(0, NDES + 1)
    pct_ndes = 100.0 - trial_va_pct(pb) + rng.normal(0, 0.15)
    slope = (8.3 + 0.4 * (pb - 5.3)) * math.exp(rng.normal(0, 0.02))
    pct = pct_ndes + slope * (np.log10(1.0 + n) - math.log10(1.0 + NDES))
    return logged_specimen(f"{trial_mix_id(pb)}-{k}", trial_mix_id(pb), n, pct, gmm_of(pb), 0.005, rng)


def trial_series(rng: np.random.Generator) -> dict[str, list[list]]:
    """The sheets of trials.xlsx: mix design (with the Design ID row), gravities, one log per
    specimen with its compaction record."""
    mixes = [trial_mix_id(pb) for pb in TRIAL_PB_PCT]
    design = mix_design_rows(["3N50"] * len(mixes))
    design[0] = ["Mix ID", *mixes]
    design[2] = ["Pb (%)", *TRIAL_PB_PCT]
    design[10] = ["Notes", *[TRIAL_NOTE] * len(mixes)]
    design.insert(1, ["Design ID", *[TRIAL_DESIGN] * len(mixes)])
    gravities = [["Test", "Mix", "Specimen", "Sample", "Method", "Value", "A dry mass (g)", "B SSD mass (g)", "C mass in water (g)"]]
    for sample in (1, 2):  # Rice test at the 5.5 % trial only; Gse carries Gmm to the others
        g = gmm_of(5.5) + rng.normal(0, 0.002)
        a = round(rng.uniform(1800, 2200), 1)
        gravities.append(["Gmm", trial_mix_id(5.5), None, str(sample), "bowl", None, a, None, round(a - a / g, 1)])
    specimens = [make_trial_specimen(pb, k, rng) for pb in TRIAL_PB_PCT for k in (1, 2, 3)]
    for s in specimens:
        a, b, c = s["ssd"]
        gravities.append(["Gmb", s["mix"], s["id"], None, "ssd", None, a, b, c])
    sheets = {"Mix design": design, "Gravities": gravities}
    operators = ("A. Moreno", "K. Osei")
    for i, s in enumerate(specimens):
        record = [["Compaction temperature (°C)", 150], ["Compactor", "SGC-02"], ["Operator", operators[i % 2]]]
        sheets[s["id"]] = log_rows(s, f"2019-06-{3 + i // 3:02d}", record)
    return sheets


def write_xlsx(path: Path, sheets: dict[str, list[list]]) -> None:
    wb = Workbook()
    wb.remove(wb.active)
    for name, rows in sheets.items():
        ws = wb.create_sheet(name)
        for row in rows:
            ws.append(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    wb.save(path)


def main() -> None:
    rng = np.random.default_rng(20190601)
    mixes = list(TABLE1)
    specimens = [make_specimen(m, f"{m}-{k}", NDES, rng) for m in mixes for k in (1, 2, 3)]
    gravities = [["Test", "Mix", "Specimen", "Sample", "Method", "Value", "A dry mass (g)", "B SSD mass (g)", "C mass in water (g)"]]
    for m in mixes:
        for sample in (1, 2):
            g = gmm_of(PB_PCT[m]) + rng.normal(0, 0.002)
            a = round(rng.uniform(1800, 2200), 1)
            c = round(a - a / g, 1)
            gravities.append(["Gmm", m, None, str(sample), "bowl", None, a, None, c])
    for s in specimens:
        a, b, c = s["ssd"]
        gravities.append(["Gmb", s["mix"], s["id"], None, "ssd", None, a, b, c])

    sheets = {"Mix design": mix_design_rows(mixes), "Gravities": gravities}
    for i, s in enumerate(specimens):
        sheets[s["id"]] = log_rows(s, f"2019-05-{10 + i:02d}")
    write_xlsx(OUT / "run.xlsx", sheets)

    # An Nmax specimen of 3N50 as a plain-text printer dump, Gmb given in the header block.
    nmax = make_specimen("3N50", "3N50-4", NMAX, rng)
    gmb4 = nmax["ssd"][0] / (nmax["ssd"][1] - nmax["ssd"][2])
    lines = ["SGC COMPACTION REPORT (synthetic sample)", "",
             "Specimen ID: 3N50-4", "Mix ID: 3N50", f"Mass (g): {nmax['mass']:.1f}", "Diameter (mm): 150.0",
             "Pressure (kPa): 600", "Angle (deg): 1.16", f"Gyration target: {NMAX}", "Date: 2019-05-30",
             f"Gmb: {gmb4:.3f}", "", "Gyration    Height (mm)"]
    lines += [f"{int(n):>8}    {h:>8.1f}" for n, h in zip(nmax["n"], nmax["height"])]
    (OUT / "3N50-4_nmax.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")

    # A 3N30 replicate as a European semicolon CSV with decimal commas, cp1252 encoded.
    s5 = make_specimen("3N30", "3N30-4", NDES, rng)
    gmb5 = s5["ssd"][0] / (s5["ssd"][1] - s5["ssd"][2])
    rows = log_rows(s5, "30.05.2019", [["Gmb", round(gmb5, 3)]])
    text = "\n".join(";".join(str(c).replace(".", ",") if isinstance(c, float) else str(c) for c in row) for row in rows)
    text = text.replace("Angle (deg)", "Angle (°)")
    (OUT / "3N30-4_semicolon.csv").write_bytes((text + "\n").encode("cp1252"))

    # The synthetic trial series of one design (its own generator: the files above do not change).
    write_xlsx(ROOT / "sample_data" / "design-3N50" / "trials.xlsx", trial_series(np.random.default_rng(20190603)))

    # Templates: the same layout with a few example rows.
    example = make_specimen("3N50", "EXAMPLE-1", 5, rng)
    tmpl_log = log_rows(example, "2026-01-15", [["Gmb", 2.412], ["Gmm", 2.487]])
    tmpl_log[1][1] = "EXAMPLE-MIX"
    TEMPLATES.mkdir(parents=True, exist_ok=True)
    (TEMPLATES / "sgc_log_template.csv").write_text("\n".join(",".join(str(c) for c in r) for r in tmpl_log) + "\n", encoding="utf-8")
    write_xlsx(TEMPLATES / "sgc_log_template.xlsx", {"SGC log": tmpl_log})
    design = mix_design_rows(["3N50"])
    design[0][1] = "EXAMPLE-MIX"
    design[10][1] = "Replace these example values with your mix design"
    tmpl_grav = [gravities[0], ["Gmm", "EXAMPLE-MIX", None, "1", "bowl", None, 2000.0, None, 1195.8],
                 ["Gmm", "EXAMPLE-MIX", None, "2", "value", 2.488, None, None, None],
                 ["Gmb", "EXAMPLE-MIX", "EXAMPLE-1", None, "ssd", None, 4780.2, 4786.9, 2805.0]]
    run_log = [row for row in tmpl_log if row[:1] not in (["Gmb"], ["Gmm"])]  # gravities sheet holds them
    write_xlsx(TEMPLATES / "run_template.xlsx", {"Mix design": design, "Gravities": tmpl_grav, "EXAMPLE-1": run_log})


PRODUCTION_SIEVES_MM = [12.5, 9.5, 4.75, 2.36, 1.18, 0.60, 0.30, 0.15, 0.075]


def production_template_rows() -> list[list]:
    """The production sample template (docs/qc.md): three SYNTHETIC samples of EXAMPLE-MIX
    (the 3N50 design of the run template), ignition-oven results with the oven's calibration
    factor (AASHTO T 308) and the recovered gradation around the design's."""
    jmf = dict(zip(SIEVES_MM, TABLE1["3N50"]))
    header = ["Sample ID", "Mix ID", "Date", "Lot", "Sublot", "Measured binder content (%)", "Calibration factor (%)",
              "Corrected binder content (%)"] + [f"{s:g} mm" for s in PRODUCTION_SIEVES_MM]
    rows = [header]
    for i, (measured, shift) in enumerate(((5.62, 0.0), (5.55, 1.2), (5.70, -0.8))):
        factor = 0.31
        rows.append([f"EXAMPLE-P{i + 1}", "EXAMPLE-MIX", f"2026-01-{15 + i}", "1", f"1-{i + 1}", measured, factor,
                     round(measured - factor, 2)]
                    + [min(100.0, round(jmf[s] + (shift if s < 12.5 else 0.0) * (1 if s > 0.1 else 0.2), 1))
                       for s in PRODUCTION_SIEVES_MM])
    return rows


def write_production_template() -> None:
    """templates/import/production_samples_template.xlsx and .csv."""
    rows = production_template_rows()
    write_xlsx(TEMPLATES / "production_samples_template.xlsx", {"Production samples": rows})
    (TEMPLATES / "production_samples_template.csv").write_text(
        "\n".join(",".join("" if c is None else str(c) for c in r) for r in rows) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
    write_production_template()
