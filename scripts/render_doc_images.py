"""Render the sample sheets shown in docs/report.md (docs/img/report-3N50.png, -20RAP.png).

Builds a store from sample_data/ in a temporary folder, calibrates, writes the 3N50 and 20RAP
sheets with a fixed lab name and date, and puts each sheet's pages side by side in one PNG.
Run from the repository root: .venv/bin/python scripts/render_doc_images.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pypdfium2 as pdfium
from click.testing import CliRunner
from PIL import Image

from labtool.cli import cli

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "img"


def main() -> None:
    runner = CliRunner()
    with tempfile.TemporaryDirectory() as tmp:
        db = str(Path(tmp) / "docs.db")

        def run(*args: str) -> None:
            result = runner.invoke(cli, ["--db", db, *args], catch_exceptions=False)
            if result.exit_code != 0:
                raise SystemExit(f"labtool {' '.join(args)} failed:\n{result.stderr}")

        run("import", str(ROOT / "sample_data" / "paper-3N"), str(ROOT / "sample_data" / "fhwa-pitc" / "Data.xlsx"))
        run("calibrate", "--quiet")
        OUT.mkdir(parents=True, exist_ok=True)
        for mix in ("3N50", "20RAP"):
            pdf_path = Path(tmp) / f"{mix}.pdf"
            run("report", mix, "-o", str(pdf_path), "--lab", "Example Asphalt Laboratory", "--date", "2024-05-01")
            pages = [p.render(scale=1.4).to_pil().convert("RGB") for p in pdfium.PdfDocument(str(pdf_path))]
            gap = 24
            width = sum(p.width for p in pages) + gap * (len(pages) + 1)
            height = max(p.height for p in pages) + 2 * gap
            sheet = Image.new("RGB", (width, height), (200, 200, 200))
            x = gap
            for page in pages:
                sheet.paste(page, (x, gap))
                x += page.width + gap
            sheet.save(OUT / f"report-{mix}.png", optimize=True)
            print(f"{OUT / f'report-{mix}.png'}: {len(pages)} pages")


if __name__ == "__main__":
    main()
