"""Tables as pandas DataFrames, and DataFrames as the plain rows ``--json`` prints: the
helpers the library's results and the command line share (neither imports the other).

pandas is imported on the first table (:func:`pandas`), not with labtool: it costs more
than the rest of a command that prints none (``labtool import``, ``check``, ``backup``;
bench/import_cost.py measures it).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Iterable

if TYPE_CHECKING:
    import pandas as pd


def pandas():
    """The pandas module, imported on first use."""
    import pandas

    return pandas


def frame(rows: list[dict], columns: Iterable[str], integer_columns: Iterable[str] = ()) -> pd.DataFrame:
    """A DataFrame of ``rows`` with the given column order; ``integer_columns`` become the
    nullable ``Int64`` dtype, so a missing whole number stays a whole number (not 75.0)."""
    df = pandas().DataFrame(rows, columns=list(columns))
    for name in integer_columns:
        df[name] = df[name].astype("Int64")
    return df


def records(df: pd.DataFrame) -> list[dict]:
    """A DataFrame's rows as plain Python dicts for JSON: NaN and NA become None, numpy
    scalars Python numbers."""
    na = pandas().NA
    out = []
    for row in df.to_dict(orient="records"):
        clean: dict[str, Any] = {}
        for key, value in row.items():
            if isinstance(value, (list, tuple, dict)):
                clean[key] = value
                continue
            if value is None or value is na or (isinstance(value, float) and math.isnan(value)):
                clean[key] = None
            elif hasattr(value, "item"):
                clean[key] = value.item()
            else:
                clean[key] = value
        out.append(clean)
    return out
