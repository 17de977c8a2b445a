"""Write the printed outputs of docs/api.md's walk-through from the code, not by hand.

Each ```python block of the walk-through runs in turn, in one namespace, in a fresh folder
that sees the repository's sample_data/ (as if run from the repository root into a new
``lab.db``). When an unlabelled ``` block follows it, that block is replaced by what an
interactive session prints for the python block's last expression (its ``repr``, pandas at
the display options below). tests/test_docs.py checks that the file is what this writes.

    .venv/bin/python scripts/docs_outputs.py           # rewrite docs/api.md
    .venv/bin/python scripts/docs_outputs.py --check   # exit 1, with a diff, if it differs
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import difflib
import os
import re
import sys
import tempfile
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
API_MD = ROOT / "docs" / "api.md"
START, END = "\n## A walk-through", "\n## Reference"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n", re.S | re.M)


def _last_value(code: str, namespace: dict):
    """Run ``code``; the value of its last statement when that is an expression, else None."""
    tree = ast.parse(code)
    last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
    exec(compile(tree, "<docs/api.md>", "exec"), namespace)
    if last is None:
        return None
    return eval(compile(ast.Expression(last.value), "<docs/api.md>", "eval"), namespace)


def render_walkthrough(text: str) -> str:
    """``text`` (docs/api.md) with each output block of the walk-through regenerated."""
    head, rest = text.split(START, 1)
    body, tail = rest.split(END, 1)
    blocks = list(FENCE.finditer(body))
    namespace: dict = {"__name__": "__docs__"}
    out, pos = [], 0
    with tempfile.TemporaryDirectory() as tmp, contextlib.chdir(tmp), pd.option_context(
            "display.width", 200, "display.max_columns", None, "display.max_colwidth", 60,
            "display.precision", 3):
        os.symlink(ROOT / "sample_data", Path(tmp) / "sample_data")
        value = None
        for i, block in enumerate(blocks):
            language, code = block.group(1), block.group(2)
            if language == "python":
                value = _last_value(code, namespace)
                continue
            previous = blocks[i - 1] if i else None
            if (language == "" and previous is not None and previous.group(1) == "python"
                    and not body[previous.end():block.start()].strip()):
                if value is None:
                    raise SystemExit(f"docs/api.md: the block before output block {i} ends in no expression")
                out += [body[pos:block.start()], "```\n", repr(value), "\n```\n"]
                pos = block.end()
            value = None
        if "store" in namespace:
            namespace["store"].close()
    out.append(body[pos:])
    return head + START + "".join(out) + END + tail


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 if docs/api.md differs")
    args = ap.parse_args()
    old = API_MD.read_text(encoding="utf-8")
    new = render_walkthrough(old)
    if args.check:
        diff = list(difflib.unified_diff(old.splitlines(), new.splitlines(), "docs/api.md", "generated", lineterm=""))
        print("\n".join(diff))
        return 1 if diff else 0
    API_MD.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
