"""The laboratory's details for sheet headers, from ``labtool.toml``.

The file sits beside the store (``labtool.toml`` in the store's folder) or is named with
``--config PATH``::

    [lab]
    name = "County Materials Laboratory"
    address = "12 Quarry Road, Springfield"     # one line, or lines separated by newlines
    logo = "logo.png"                           # PNG, JPEG or SVG; relative to this file

Every key is optional. Without a file the header simply has no laboratory block. ``--lab``
(or ``LABTOOL_LAB_NAME``) replaces the name for one command.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from labtool.errors import LabtoolError, Problem

CONFIG_NAME = "labtool.toml"
LOGO_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}
MAX_LOGO_BYTES = 2_000_000
KEYS = ("name", "address", "logo")


def config_path(db_path: Path, given: str | Path | None) -> Path | None:
    """``--config`` if given (it must exist), else ``labtool.toml`` beside the store if there."""
    if given is not None:
        path = Path(given)
        if not path.is_file():
            raise LabtoolError([Problem(str(path), "no such configuration file; expected a labtool.toml (see docs/report.md)")])
        return path
    beside = Path(db_path).resolve().parent / CONFIG_NAME
    return beside if beside.is_file() else None


def load_lab(path: Path | None, name_override: str | None = None) -> dict | None:
    """``{"name", "address_lines", "logo_uri"}`` for the header, or None when there is
    nothing to show. Refuses a malformed file, an unknown key or a missing logo, naming the
    file."""
    lab: dict = {}
    if path is not None:
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise LabtoolError([Problem(str(path), f"cannot read the configuration ({exc}); expected a UTF-8 TOML file")]) from None
        except tomllib.TOMLDecodeError as exc:
            raise LabtoolError([Problem(str(path), f"not valid TOML ({exc}); expected e.g. [lab] name = \"...\"")]) from None
        section = data.get("lab", {})
        if not isinstance(section, dict):
            raise LabtoolError([Problem(str(path), "'lab' is not a table; expected a [lab] section")])
        unknown = sorted(set(section) - set(KEYS))
        if unknown:
            raise LabtoolError([Problem(str(path), f"[lab] has unknown key {', '.join(unknown)}; expected {', '.join(KEYS)}")])
        for key in KEYS:
            if key in section and not isinstance(section[key], str):
                raise LabtoolError([Problem(str(path), f"[lab] {key} is not text; expected a quoted string")])
        lab["name"] = section.get("name", "").strip() or None
        lab["address_lines"] = [line.strip() for line in section.get("address", "").splitlines() if line.strip()]
        lab["logo_uri"] = _logo(path, section["logo"]) if section.get("logo") else None
    if name_override:
        lab["name"] = name_override
    if not any(lab.get(k) for k in ("name", "address_lines", "logo_uri")):
        return None
    return {"name": lab.get("name"), "address_lines": lab.get("address_lines", []), "logo_uri": lab.get("logo_uri")}


def _logo(config: Path, text: str) -> str:
    import base64

    logo = (config.parent / text).resolve()
    kind = LOGO_TYPES.get(logo.suffix.lower())
    if kind is None:
        raise LabtoolError([Problem(str(config), f"[lab] logo {text}: expected a .png, .jpg or .svg file")])
    if not logo.is_file():
        raise LabtoolError([Problem(str(config), f"[lab] logo {text}: no such file (looked for {logo})")])
    data = logo.read_bytes()
    if len(data) > MAX_LOGO_BYTES:
        raise LabtoolError([Problem(str(config), f"[lab] logo {text} is {len(data) // 1000} kB; expected at most 2 MB")])
    return f"data:{kind};base64," + base64.b64encode(data).decode("ascii")


SUBMITTAL_KEYS = ("project", "client", "contract", "lot", "sample", "stockpile_blend", "prepared_by")
"""``[submittal]`` of ``labtool.toml``: defaults for the sheet's project block (a mix design's
own Project, Client, Contract, Lot, Sample and Stockpile blend rows win) and the name in
the review block's "prepared by" line."""


def load_submittal(path: Path | None) -> dict:
    """The ``[submittal]`` defaults of a ``labtool.toml`` ({} without a file or section);
    refuses an unknown key or a value that is not text, naming the file."""
    if path is None:
        return {}
    try:
        section = tomllib.loads(path.read_text(encoding="utf-8")).get("submittal", {})
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return {}  # load_lab has already refused an unreadable file with its reason
    if not isinstance(section, dict):
        raise LabtoolError([Problem(str(path), "'submittal' is not a table; expected a [submittal] section")])
    unknown = sorted(set(section) - set(SUBMITTAL_KEYS))
    if unknown:
        raise LabtoolError([Problem(str(path), f"[submittal] has unknown key {', '.join(unknown)}; "
                                               f"expected {', '.join(SUBMITTAL_KEYS)}")])
    bad = [k for k, v in section.items() if not isinstance(v, str)]
    if bad:
        raise LabtoolError([Problem(str(path), f"[submittal] {bad[0]} is not text; expected a quoted string")])
    return {k: " ".join(v.split()) for k, v in section.items() if v.strip()}
