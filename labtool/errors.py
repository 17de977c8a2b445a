"""Errors that reach the user as one line per problem, never as a traceback."""

from __future__ import annotations

import re
from dataclasses import dataclass

MAX_PROBLEMS = 50
"""Report at most this many problems for one command (the rest are counted)."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input, located as precisely as the input allows.

    Printed as ``FILE[:SHEET]:ROW[:COLUMN]: what is wrong; what was expected``.
    ``row`` is 1-based as a spreadsheet or text editor shows it; ``column`` is a
    spreadsheet letter (A, B, ...).
    """

    file: str
    message: str
    sheet: str | None = None
    row: int | None = None
    column: str | None = None

    def __str__(self) -> str:
        where = [self.file]
        if self.sheet:
            where.append(self.sheet)
        if self.row is not None:
            where.append(str(self.row))
            if self.column:
                where.append(self.column)
        return terminal_safe(":".join(where) + ": " + self.message)


MAX_LINE_CHARS = 2000
_UNSAFE = re.compile("[\x00-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def terminal_safe(text: str) -> str:
    """A line as it may be printed: control characters (escape sequences) and bidirectional
    overrides written as ``\\xNN``/``\\uNNNN``, so that text from a file can never move the
    cursor, recolour the terminal or reorder the line; at most MAX_LINE_CHARS characters."""
    text = _UNSAFE.sub(lambda m: f"\\x{ord(m.group()):02x}" if ord(m.group()) < 256 else f"\\u{ord(m.group()):04x}", text)
    if len(text) > MAX_LINE_CHARS:
        text = text[:MAX_LINE_CHARS] + f"… ({len(text) - MAX_LINE_CHARS:,} more characters)"
    return text


def column_letter(index0: int) -> str:
    """Spreadsheet column letter of a 0-based column index (0 -> A, 26 -> AA)."""
    letters = ""
    n = index0 + 1
    while n:
        n, rem = divmod(n - 1, 26)
        letters = chr(ord("A") + rem) + letters
    return letters


class LabtoolError(Exception):
    """A failed command: bad input or a state the store refuses. Exit status 1.

    The library raises one of its subclasses: :class:`NotFound` (an unknown id),
    :class:`InvalidInput` (a bad file, value or option) or :class:`StoreError` (the store
    cannot be used); catching LabtoolError catches them all."""

    def __init__(self, problems: list[Problem] | str):
        if isinstance(problems, str):
            problems = [Problem(file="labtool", message=problems)]
        self.problems = list(problems)
        super().__init__("\n".join(self.lines()))

    def lines(self, limit: int | None = MAX_PROBLEMS) -> list[str]:
        """One line per problem, at most ``limit``, and a line counting the rest; problems that
        repeat down a column are folded into one line (``fold_repeats``). ``limit`` None: every
        problem on a line of its own (``--all-problems``)."""
        problems = self.problems if limit is None else fold_repeats(self.problems)
        shown = [str(p) for p in (problems if limit is None else problems[:limit])]
        hidden = len(problems) - len(shown)
        if hidden > 0:
            shown.append(f"... and {hidden} more problems not shown (--all-problems lists them all)")
        return shown

    def to_json(self) -> dict:
        """The problems as data, for ``--json`` output of a failed command."""
        return {"ok": False, "problems": [{"file": p.file, "sheet": p.sheet, "row": p.row, "column": p.column,
                                           "message": p.message, "text": str(p)} for p in self.problems]}


class NotFound(LabtoolError):
    """An id that is not in the store: a mix, specimen, design, calibration version, DEM run
    or superseded record. Exit status 1."""


class InvalidInput(LabtoolError):
    """A bad file, value or option: what was given cannot be used as it is. Exit status 1."""


class StoreError(LabtoolError):
    """The store itself cannot be used: missing, a folder, corrupt, locked, read-only, full,
    another program's SQLite file or newer than this labtool. Exit status 1."""


class ImportFailed(InvalidInput):
    """An import refused; nothing of it was written."""


SHOWN_PLACES = 3
"""A repeated problem names this many further places, then counts the rest."""

NUMBER = re.compile(r"\d+(?:[.,]\d+)?")


def fold_repeats(problems: list[Problem]) -> list[Problem]:
    """Each kind of problem once per file, sheet and column: problems at rows whose messages
    differ only in their numbers (one unit mistake down a column, one date style in every row)
    become the first of them, with the count and the next few rows. Order is kept."""
    def key(p):  # a problem without a row (a store check, say), or a plain line, is its own
        if isinstance(p, Problem) and p.row is not None:
            return (p.file, p.sheet, p.column, NUMBER.sub("#", p.message))
        return id(p)

    groups: dict = {}
    for p in problems:
        groups.setdefault(key(p), []).append(p)
    out = []
    for p in problems:
        group = groups[key(p)]
        if group[0] is not p:
            continue
        out.append(p if len(group) == 1 else Problem(p.file, f"{p.message} [{len(group)} times: {places(group)}]",
                                                      p.sheet, p.row, p.column))
    return out


def places(group: list[Problem]) -> str:
    """'rows 8, 9, 10 and 48 more' for the repeats after the first of a group."""
    rest = group[1:]
    shown = [str(q.row) for q in rest[:SHOWN_PLACES]]
    more = f" and {len(rest) - SHOWN_PLACES} more" if len(rest) > SHOWN_PLACES else ""
    return f"also row{'s' if len(rest) > 1 else ''} {', '.join(shown)}{more}"
