"""The command line stays on top: only labtool/cli.py and the subcommand modules
(labtool/*/cli.py) import click, wherever in a module the import sits (at the top or inside a
function). The layers contract itself is the lint-imports gate of `make test`
(pyproject.toml)."""

from __future__ import annotations

import ast
from pathlib import Path

LIBRARY = Path(__file__).resolve().parents[1] / "labtool"


def click_imports(source: str) -> list[int]:
    """Line numbers of every import of click (or a click submodule) in ``source``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        if any(n == "click" or n.startswith("click.") for n in names):
            lines.append(node.lineno)
    return lines


def is_command_line(path: Path) -> bool:
    rel = path.relative_to(LIBRARY)
    return rel.name == "cli.py" and len(rel.parts) <= 2


def test_the_check_finds_click_at_the_top_and_inside_a_function():
    source = "import os\nimport click.testing\n\ndef f():\n    from click import echo\n    return echo\n"
    assert click_imports(source) == [2, 5]
    assert click_imports("import clickhouse\nfrom clicks import x\n") == []


def test_only_the_command_line_modules_import_click():
    modules = sorted(LIBRARY.rglob("*.py"))
    assert len(modules) > 80  # the whole package was read
    assert {p.relative_to(LIBRARY).as_posix() for p in modules if is_command_line(p)} >= {
        "cli.py", "calibration/cli.py", "dem/cli.py", "qc/cli.py", "store/cli.py"}
    offenders = {p.relative_to(LIBRARY).as_posix(): lines for p in modules if not is_command_line(p)
                 if (lines := click_imports(p.read_text(encoding="utf-8")))}
    assert offenders == {}
