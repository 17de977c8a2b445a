"""Calendar dates the user gives or a sheet prints: one reading of ``YYYY-MM-DD`` for every
option that takes a date (report, export, qc), and the date of today's sheets."""

from __future__ import annotations

import datetime as dt
import os

from labtool.errors import InvalidInput


def today() -> str:
    """The date printed on a sheet: SOURCE_DATE_EPOCH (reproducible builds) if set, else today."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch:
        return dt.datetime.fromtimestamp(int(epoch), tz=dt.timezone.utc).date().isoformat()
    return dt.date.today().isoformat()


def iso_date(value: str | None, what: str) -> str | None:
    """``value`` as an ISO 8601 date (None stays None); ``what`` names the option in the
    InvalidInput for anything that is not a date."""
    if value is None:
        return None
    try:
        return dt.date.fromisoformat(value).isoformat()
    except (TypeError, ValueError):
        raise InvalidInput(f"{what}: {value!r} is not a date; expected YYYY-MM-DD") from None
