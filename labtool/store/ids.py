"""Ids as users type them: every command that takes a mix, specimen or design id resolves it
here. An exact id is used as it is; otherwise an id that differs only in letter case is used
when exactly one matches; otherwise the command stops, naming the nearest stored ids."""

from __future__ import annotations

import difflib
import sqlite3

from labtool.errors import NotFound

QUERIES = {
    "specimen": "SELECT id FROM specimens",
    "mix": "SELECT id FROM mixes",
    "design": "SELECT DISTINCT design_id FROM mixes WHERE design_id IS NOT NULL",
}
LISTS = {"specimen": "labtool specimens", "mix": "labtool mixes", "design": "labtool mixes --json (design_id)"}


class UnknownId(NotFound):
    """An id that is not stored; ``suggestions``: the nearest stored ids (may be empty)."""

    def __init__(self, message: str, suggestions: list[str]):
        super().__init__(message)
        self.suggestions = suggestions


def candidates(conn: sqlite3.Connection, kind: str) -> list[str]:
    """Every stored id of ``kind`` ('specimen', 'mix' or 'design')."""
    try:
        return [r[0] for r in conn.execute(QUERIES[kind])]
    except sqlite3.OperationalError:  # a store from before the column (migrated on open)
        return []


def match(text: str, ids: list[str]) -> str | None:
    """``text`` itself if it is one of ``ids``, else the one id equal to it ignoring case, else None."""
    if text in ids:
        return text
    same = [i for i in ids if i.casefold() == text.casefold()]
    return same[0] if len(same) == 1 else None


def resolve(conn: sqlite3.Connection, text: str, kinds: tuple[str, ...] = ("specimen",)) -> tuple[str, str]:
    """(kind, stored id) of the id a user typed, the kinds tried in order.

    Parameters
    ----------
    conn : sqlite3.Connection
    text : str
    kinds : tuple of str

    Returns
    -------
    tuple of (kind, id)

    Raises
    ------
    UnknownId (a NotFound)
        No id matches (or several match ignoring case); the message names the nearest ids.
    """
    every = {kind: candidates(conn, kind) for kind in kinds}
    for kind in kinds:
        found = match(text, every[kind])
        if found is not None:
            return kind, found
    pool = [i for kind in kinds for i in every[kind]]
    same = [i for i in pool if i.casefold() == text.casefold()]
    near = same or difflib.get_close_matches(text, pool, n=3, cutoff=0.6) or \
        [i for i in pool if i.casefold() in {c.casefold() for c in
                                              difflib.get_close_matches(text.casefold(), [p.casefold() for p in pool], n=3, cutoff=0.6)}]
    what = " or ".join(kinds)
    if not near:
        raise UnknownId(f"{what} '{text}' is not in the store; expected an id from '{LISTS[kinds[0]]}'", [])
    hint = f"; did you mean {', '.join(repr(i) for i in near[:3])}?"
    if same:
        raise UnknownId(f"'{text}' matches {len(same)} stored {what} ids that differ only in letter case{hint} "
                        "(give it exactly)", near)
    raise UnknownId(f"{what} '{text}' is not in the store{hint}", near)


def resolve_id(conn: sqlite3.Connection, text: str | None, *kinds: str) -> str | None:
    """The stored id a command was given (None stays None): as :func:`resolve`, except that an
    id like no stored one is passed on as typed, for the command's own message about it."""
    if text is None:
        return None
    try:
        return resolve(conn, text, kinds or ("specimen",))[1]
    except UnknownId as exc:
        if exc.suggestions:
            raise
        return text
