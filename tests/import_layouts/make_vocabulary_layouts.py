"""Write one small file per accepted label spelling (labtool/importers/vocabulary.py) into
this folder: ``vocab_<field>_<n>.csv``. Run from the project root:

    .venv/bin/python tests/import_layouts/make_vocabulary_layouts.py

tests/test_import_vocabulary.py checks that the files here are the ones this script writes
and that each imports with its value read. The log is mix LAY's (mix_lay.csv), heights H1 of
tests/test_import_layouts.py; masses in air 4858.3 g, SSD 4866.0 g, in water 2816.1 g give
Gmb = 4858.3/(4866.0 − 2816.1) = 2.3700 (AASHTO T 166).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from labtool.importers.vocabulary import BY_KEY  # noqa: E402

HEIGHTS = [130.0, 125.2, 122.4, 120.5, 119.1, 118.0, 117.1, 116.4, 115.8, 115.3, 114.9]
AIR_G, SSD_G, WATER_G = 4858.3, 4866.0, 2816.1


def _unit(spelling: str, unit: str) -> str:
    return spelling if "(" in spelling else f"{spelling} ({unit})"


def log(specimen: str, *, specimen_label="Specimen ID", mix_label="Mix ID", mass_label="Mass (g)",
        gmb_rows=(("Gmb", "2.370"),), extra_rows=(), gyration_label="Gyration", height_label="Height (mm)") -> str:
    inch = "in" in re.findall(r"[a-z]+", height_label.lower())
    rows = [f"{specimen_label},{specimen}", f"{mix_label},LAY", f"{mass_label},{AIR_G}", "Diameter (mm),150",
            *(f"{label},{value}" for label, value in gmb_rows), *(f"{label},{value}" for label, value in extra_rows),
            "", f"{gyration_label},{height_label}"]
    rows += [f"{n},{h / 25.4:.4f}" if inch else f"{n},{h}" for n, h in enumerate(HEIGHTS)]
    return "\n".join(rows) + "\n"


def files() -> dict[str, str]:
    """File name -> text, for every spelling."""
    out: dict[str, str] = {}

    def add(key: str, n: int, text: str) -> None:
        out[f"vocab_{key}_{n}.csv"] = text

    for n, s in enumerate(BY_KEY["specimen_id"].spellings, 1):
        add("specimen_id", n, log(f"VOC-SP{n}", specimen_label=s))
    for n, s in enumerate(BY_KEY["mix_id"].spellings, 1):
        add("mix_id", n, log(f"VOC-MX{n}", mix_label=s))
        add("mix_id_design", n, (HERE / "mix_lay.csv").read_text().replace("Mix ID,LAY", f"{s},VOC{n}"))
    for n, s in enumerate(BY_KEY["mass"].spellings, 1):
        add("mass", n, log(f"VOC-M{n}", mass_label=_unit(s, "g")))
    masses = {"mass": ("Mass in air (g)", AIR_G), "mass_ssd": ("SSD mass (g)", SSD_G), "mass_in_water": ("Mass in water (g)", WATER_G)}
    for key in ("mass_ssd", "mass_in_water"):
        for n, s in enumerate(BY_KEY[key].spellings, 1):
            rows = [(_unit(s, "g") if k == key else label, value) for k, (label, value) in masses.items() if k != "mass"]
            add(key, n, log(f"VOC-{'B' if key == 'mass_ssd' else 'C'}{n}", gmb_rows=rows))
    for key, letter in (("mass", "A"), ("mass_ssd", "B"), ("mass_in_water", "C")):
        for n, s in enumerate(BY_KEY[key].spellings, 1):
            header = ["Specimen", "Mix"] + [_unit(s, "g") if k == key else label for k, (label, _) in masses.items()]
            add(f"gravities_{key}", n, ",".join(header) + f"\nVOC-G{letter}{n},LAY,{AIR_G},{SSD_G},{WATER_G}\n")
    for n, s in enumerate(BY_KEY["gmb"].spellings, 1):
        add("gmb", n, log(f"VOC-GB{n}", gmb_rows=((s, "2.370"),)))
    for n, s in enumerate(BY_KEY["gmm"].spellings, 1):
        add("gmm", n, log(f"VOC-GM{n}", extra_rows=((s, "2.486"),)))
        add("gmm_design", n, (HERE / "mix_lay.csv").read_text().replace("Mix ID,LAY", f"Mix ID,VOCG{n}")
            .replace("Gmm,2.486", f"{s},2.486"))
    for n, s in enumerate(BY_KEY["gyration"].spellings, 1):
        add("gyration", n, log(f"VOC-N{n}", gyration_label=s))
    for n, s in enumerate(BY_KEY["height"].spellings, 1):
        add("height", n, log(f"VOC-H{n}", height_label=s))
    return out


def main() -> None:
    for old in HERE.glob("vocab_*.csv"):
        old.unlink()
    for name, text in files().items():
        (HERE / name).write_text(text)
    print(f"wrote {len(files())} files to {HERE}")


if __name__ == "__main__":
    main()
