"""Start-up cost of labtool's modules and the packages they could pull in: why a Store method
imports the subsystem it drives on first call (docs/data-flow.md "Layers").

Each row: the median CPU time of importing the module in a fresh interpreter [ms], and what
a command that needs it pays on top of ``labtool.cli`` (the click group, the API and the
store) [ms].

    .venv/bin/python bench/import_cost.py [--runs 5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from store_speed import import_time  # noqa: E402

MODULES = (
    ("labtool.cli", "every command: click, the API, the store"),
    ("labtool.api", "the Python API without a table"),
    ("labtool.store.imports", "labtool import"),
    ("labtool.store.maintenance", "labtool check, backup"),
    ("pandas", "the first table (mixes, specimens, --csv)"),
    ("labtool.calibration.predict", "labtool predict"),
    ("labtool.calibration.calibrate", "labtool calibrate (scipy)"),
    ("labtool.dem.store", "labtool dem, --eq7-from-dem (scipy)"),
    ("labtool.qc", "labtool qc"),
    ("labtool.report.sheet", "a sheet's numbers"),
    ("labtool.report.render", "a sheet's PDF (WeasyPrint on use)"),
    ("labtool.report.plots", "the sheet's plots (written as SVG)"),
    ("scipy.optimize", "scipy's optimisers"),
    ("weasyprint", "the PDF renderer"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    runs = parser.parse_args().runs
    base = import_time("labtool.cli", runs)
    print(f"start-up cost of importing a module, median CPU time of {runs} fresh interpreters; Python "
          f"{sys.version.split()[0]}")
    print()
    print(f"| {'module':<30} | {'needed by':<46} | {'import':>9} | {'over labtool.cli':>16} |")
    print(f"|{'-' * 32}|{'-' * 48}|{'-' * 10}:|{'-' * 17}:|")
    for module, what in MODULES:
        t = base if module == "labtool.cli" else import_time(module, runs)
        extra = import_time(f"labtool.cli; import {module}", runs) - base if module != "labtool.cli" else 0.0
        print(f"| {module:<30} | {what:<46} | {t * 1000:>6.0f} ms | {extra * 1000:>13.0f} ms |")


if __name__ == "__main__":
    main()
