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
    """Strict JSON on stdout (NaN and infinity are refused: a missing value is null)."""
    click.echo(json.dumps(data, indent=2, default=_json_default, allow_nan=False))
