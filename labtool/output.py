"""Machine-readable output shared by every command: ``--json`` goes through ``echo_json``."""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import PurePath

from labtool.errors import LabtoolError



def _json_default(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, PurePath):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def echo_json(data) -> None:
    """Strict JSON on stdout (NaN and infinity are refused: a missing value is null). A result
    that still holds one is not printed: the command fails with one line naming where."""
    try:
        text = json.dumps(data, indent=2, default=_json_default, allow_nan=False)
    except ValueError:
        where = _non_finite(json.loads(json.dumps(data, default=_json_default)), "")
        raise LabtoolError(f"the result holds a non-finite number at {where or 'the top level'}, which JSON "
                           "cannot carry; nothing was printed") from None
    sys.stdout.write(text + "\n")


def _non_finite(value, path: str) -> str | None:
    """The key path (``curve.phi[533]``) of the first NaN or infinity in ``value``."""
    if isinstance(value, float) and not math.isfinite(value):
        return path
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        found = _non_finite(item, f"{path}[{key}]" if isinstance(key, int) else f"{path}.{key}" if path else str(key))
        if found is not None:
            return found
    return None


FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
"""A CSV cell starting with one of these is a formula to a spreadsheet (=HYPERLINK(...), @SUM(...))."""
_PLAIN_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def spreadsheet_text(value):
    """A CSV cell as it is written: text a spreadsheet would read as a formula gets a leading
    apostrophe (the spreadsheet then shows it as text); numbers, and text that is a plain
    number such as '-0.5', are written as they are."""
    if isinstance(value, str) and value.startswith(FORMULA_START) and not _PLAIN_NUMBER.match(value):
        return "'" + value
    return value


def echo_csv(df) -> None:
    """A DataFrame as CSV on stdout: a header, numbers as they are (full precision), empty for
    missing, lists joined by '; ', true/false as 1/0, text cells through
    :func:`spreadsheet_text`."""
    import pandas as pd
    from pandas.api.types import is_bool_dtype, is_numeric_dtype

    out = df.copy()
    out.columns = [spreadsheet_text(str(c)) for c in out.columns]
    for name in out.columns:
        if is_bool_dtype(out[name]):
            out[name] = out[name].astype(int)
        elif not is_numeric_dtype(out[name]):  # text, lists, mixed: an object column (a str one refuses the 1/0)
            out[name] = pd.Series([spreadsheet_text("; ".join(map(str, v)) if isinstance(v, list)
                                                    else int(v) if isinstance(v, bool) else v) for v in out[name]],
                                  index=out.index, dtype=object)
    out.to_csv(sys.stdout, index=False, lineterminator="\n", na_rep="")
