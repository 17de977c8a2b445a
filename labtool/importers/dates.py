"""Compaction dates as the store keeps them: ISO 8601 (YYYY-MM-DD).

A log's date cell may be an Excel date, ISO text, day.month.year with dots (the European
convention), a month name ('10 May 2019', 'May 10, 2019'), or numbers separated by slashes or
dashes. The last is read only when it cannot mean two dates: 13/06/2024 is 13 June (no
month 13), 06/13/2024 is 13 June too, but 05/06/2024 is 5 June or 6 May and is refused;
``--date-format`` (a strftime pattern such as ``%d/%m/%Y``, or ``DMY`` / ``MDY`` / ``YMD``)
says how the file writes the dates that do not start with the year.

A compaction date must be plausible: from ``limits.EARLIEST_COMPACTION_DATE`` (1950-01-01)
to tomorrow (a day of slack for time zones); year 1 or 9999 is a typo or an unfilled
template cell, and is refused.
"""

from __future__ import annotations

import re
from datetime import date, datetime, timedelta

from labtool.importers.limits import EARLIEST_COMPACTION_DATE

SHORTHANDS = {"dmy": "%d/%m/%Y", "mdy": "%m/%d/%Y", "ymd": "%Y/%m/%d"}
NAMED_MONTH_FORMATS = ("%d %b %Y", "%d %B %Y", "%b %d %Y", "%B %d %Y", "%d-%b-%Y", "%d-%B-%Y")

_ISO = re.compile(r"^(\d{4})[-/.](\d{1,2})[-/.](\d{1,2})(?:[ T].*)?$")
_DOTTED = re.compile(r"^(\d{1,2})\.(\d{1,2})\.(\d{4})(?: .*)?$")
_NUMERIC = re.compile(r"^(\d{1,2})[/-](\d{1,2})[/-](\d{2}|\d{4})(?: .*)?$")


class DateError(ValueError):
    """A date that cannot be read, or can be read two ways; the message says what to do."""


def _build(year: int, month: int, day: int, text: str) -> str:
    try:
        return date(year, month, day).isoformat()
    except ValueError:
        raise DateError(f"date '{text}' is not a calendar date; expected e.g. 2024-06-05") from None


def _with_format(text: str, date_format: str) -> str:
    pattern = SHORTHANDS.get(date_format.strip().lower(), date_format)
    head = text if " " in pattern else text.split(" ")[0]  # '2024-06-05 00:00:00' -> the date
    candidates = [head]
    if date_format.strip().lower() in SHORTHANDS:
        candidates.append(re.sub(r"[-.]", "/", head))  # DMY also reads 05.06.2024 and 05-06-2024
    for candidate in candidates:
        try:
            return datetime.strptime(candidate, pattern).date().isoformat()
        except ValueError:
            continue
    raise DateError(f"date '{text}' does not match --date-format {date_format}; expected dates written as {pattern}")


def normalise_date(value, date_format: str | None = None) -> str | None:
    """The ISO 8601 date a cell stands for (None for an empty cell). Raises DateError with
    the reason and a hint when the text is no date, is ambiguous, or is outside
    EARLIEST_COMPACTION_DATE..tomorrow."""
    iso = _read_date(value, date_format)
    if iso is not None:
        latest = date.today() + timedelta(days=1)
        if not EARLIEST_COMPACTION_DATE <= iso <= latest.isoformat():
            typed = " ".join(str(value).split())
            read = "" if typed.split(" ")[0] == iso else f" ({iso})"
            raise DateError(f"date '{typed}'{read} is not a plausible compaction date; "
                            f"expected a date from {EARLIEST_COMPACTION_DATE} to {latest.isoformat()}")
    return iso


def _read_date(value, date_format: str | None) -> str | None:
    if value is None:
        return None
    if isinstance(value, datetime):
        return value.date().isoformat()
    if isinstance(value, date):
        return value.isoformat()
    text = " ".join(str(value).split())
    if not text:
        return None
    if m := _ISO.match(text):  # year first is never ambiguous, whatever --date-format says
        return _build(int(m.group(1)), int(m.group(2)), int(m.group(3)), text)
    if date_format:
        return _with_format(text, date_format)
    if m := _DOTTED.match(text):
        return _build(int(m.group(3)), int(m.group(2)), int(m.group(1)), text)
    if m := _NUMERIC.match(text):
        a, b, y = int(m.group(1)), int(m.group(2)), m.group(3)
        if len(y) == 2:
            raise DateError(f"date '{text}' has a two-digit year; expected a four-digit year, or "
                            "--date-format (e.g. %d/%m/%y)")
        if a > 12 >= b:
            return _build(int(y), b, a, text)
        if b > 12 >= a:
            return _build(int(y), a, b, text)
        if a == b:
            return _build(int(y), a, b, text)
        raise DateError(f"date '{text}' is ambiguous ({_build(int(y), b, a, text)} day-first or "
                        f"{_build(int(y), a, b, text)} month-first); expected an ISO date (YYYY-MM-DD), "
                        "or give --date-format DMY or --date-format MDY")
    cleaned = text.replace(",", "")
    for fmt in NAMED_MONTH_FORMATS:
        try:
            return datetime.strptime(cleaned, fmt).date().isoformat()
        except ValueError:
            continue
    raise DateError(f"date '{text}' is not a date labtool can read; expected YYYY-MM-DD, or give --date-format "
                    "(e.g. %d/%m/%Y)")
