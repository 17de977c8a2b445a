"""Machine-readable output shared by every command: ``--json`` goes through ``echo_json``."""

from __future__ import annotations

import json
from pathlib import PurePath

import click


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
        from labtool.errors import LabtoolError

        where = _non_finite(json.loads(json.dumps(data, default=_json_default)), "")
        raise LabtoolError(f"the result holds a non-finite number at {where or 'the top level'}, which JSON "
                           "cannot carry; nothing was printed") from None
    click.echo(text)


def _non_finite(value, path: str) -> str | None:
    """The key path (``curve.phi[533]``) of the first NaN or infinity in ``value``."""
    import math

    if isinstance(value, float) and not math.isfinite(value):
        return path
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        found = _non_finite(item, f"{path}[{key}]" if isinstance(key, int) else f"{path}.{key}" if path else str(key))
        if found is not None:
            return found
    return None
