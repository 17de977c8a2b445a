"""The laboratory's details for sheet headers, from ``labtool.toml``.

The file sits beside the store (``labtool.toml`` in the store's folder) or is named with
``--config PATH``::

    [lab]
    name = "County Materials Laboratory"
    address = "12 Quarry Road, Springfield"     # one line, or lines separated by newlines
    logo = "logo.png"                           # PNG, JPEG or SVG; relative to this file

Every key is optional. Without a file the header simply has no laboratory block. ``--lab``
(or ``LABTOOL_LAB_NAME``) replaces the name for one command.

Limits (docs/report.md, "Laboratory details"): the file at most 64 kB; the name at most
:data:`MAX_NAME_CHARS` characters, the address :data:`MAX_ADDRESS_LINES` lines of
:data:`MAX_ADDRESS_LINE_CHARS`; the logo a regular file of at most 2 MB, a PNG or JPEG of at
most :data:`MAX_LOGO_PIXELS` pixels, or an SVG that references nothing outside itself. Sizes
are checked before anything is read whole or decoded.
"""

from __future__ import annotations

import os
import re
import stat
import struct
import tomllib
from pathlib import Path

from labtool.errors import LabtoolError, Problem

CONFIG_NAME = "labtool.toml"
LOGO_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}
MAX_LOGO_BYTES = 2_000_000
MAX_LOGO_PIXELS = 16_000_000
"""A PNG or JPEG logo of at most 16 megapixels (4000 x 4000): decoded, 64 MB at most."""
MAX_CONFIG_BYTES = 64_000
MAX_NAME_CHARS = 120
MAX_ADDRESS_LINES = 6
MAX_ADDRESS_LINE_CHARS = 120
MAX_SVG_ELEMENTS = 20_000
"""Elements of an SVG logo once every ``<use>`` is expanded."""
KEYS = ("name", "address", "logo")


def config_path(folder: Path, given: str | os.PathLike | None) -> Path | None:
    """``--config`` if given (it must exist), else ``labtool.toml`` in ``folder`` if there
    (the store file's folder; for a store on a server, which has no folder, the current one)."""
    if given is not None:
        path = Path(given)
        if not path.is_file():
            raise LabtoolError([Problem(str(path), "no such configuration file; expected a labtool.toml (see docs/report.md)")])
        return path
    beside = Path(folder) / CONFIG_NAME
    return beside if beside.is_file() else None


def load_lab(path: Path | None, name_override: str | None = None) -> dict | None:
    """``{"name", "address_lines", "logo_uri"}`` for the header, or None when there is
    nothing to show. Refuses a malformed file, an unknown key or a missing logo, naming the
    file."""
    lab: dict = {"warnings": []}
    if path is not None:
        try:
            data = tomllib.loads(_read_limited(path, MAX_CONFIG_BYTES, "configuration").decode("utf-8"))
        except LabtoolError:
            raise
        except RecursionError:
            raise LabtoolError([Problem(str(path), "nested too deeply; expected a [lab] section of quoted strings")]) from None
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
        lab["name"] = lab_name(section.get("name", ""), f"{path}: [lab] name")
        lab["address_lines"] = [line.strip() for line in section.get("address", "").splitlines() if line.strip()]
        if len(lab["address_lines"]) > MAX_ADDRESS_LINES or any(len(x) > MAX_ADDRESS_LINE_CHARS
                                                               for x in lab["address_lines"]):
            raise LabtoolError([Problem(str(path), f"[lab] address is too long; expected at most {MAX_ADDRESS_LINES} "
                                                   f"lines of {MAX_ADDRESS_LINE_CHARS} characters")])
        if section.get("logo"):
            lab["logo_uri"], warning = _logo(path, section["logo"])
            if warning:
                lab["warnings"].append(warning)
    if name_override:
        lab["name"] = lab_name(name_override, "--lab")
    if not any(lab.get(k) for k in ("name", "address_lines", "logo_uri")):
        return None if not lab["warnings"] else {"name": None, "address_lines": [], "logo_uri": None,
                                                 "warnings": lab["warnings"]}
    return {"name": lab.get("name"), "address_lines": lab.get("address_lines", []), "logo_uri": lab.get("logo_uri"),
            "warnings": lab["warnings"]}


def lab_name(text: str, where: str) -> str | None:
    """The laboratory name as the header prints it (stripped; None when empty), refused past
    :data:`MAX_NAME_CHARS` characters: the one check of the name, whether it comes from
    labtool.toml, ``--lab`` or the Python API."""
    text = text.strip()
    if len(text) > MAX_NAME_CHARS:
        raise LabtoolError([Problem(where, f"the laboratory name is {len(text)} characters; expected at most "
                                           f"{MAX_NAME_CHARS}")])
    return text or None


def _read_limited(path: Path, limit: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes. Opened without blocking (a FIFO
    is refused, not waited on) and checked with fstat before any byte is read, so a device,
    a folder or a huge file costs nothing."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as exc:
        raise LabtoolError([Problem(str(path), f"cannot open the {what} ({exc.strerror})")]) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise LabtoolError([Problem(str(path), f"the {what} is not a regular file; expected a file")])
        if info.st_size > limit:
            raise LabtoolError([Problem(str(path), f"the {what} is {info.st_size // 1000} kB; expected at most "
                                                   f"{limit // 1000} kB")])
        with os.fdopen(fd, "rb") as fh:
            fd = -1  # the file object closes it
            data = fh.read(limit + 1)
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > limit:  # grew after the check
        raise LabtoolError([Problem(str(path), f"the {what} is over {limit // 1000} kB; expected at most {limit // 1000} kB")])
    return data


def _logo(config: Path, text: str) -> tuple[str | None, str | None]:
    """(data URI, None) for a logo that can be drawn; (None, warning) for one whose content
    cannot be decoded. Refuses, naming the file, a missing or irregular file, one too large
    or of too many pixels, content that is not what its name says, or an SVG that
    references anything outside itself."""
    import base64

    def refuse(why: str):
        return LabtoolError([Problem(str(config), f"[lab] logo {text}: {why}")])

    logo = (config.parent / text).resolve()
    kind = LOGO_TYPES.get(logo.suffix.lower())
    if kind is None:
        raise refuse("expected a .png, .jpg or .svg file")
    if not logo.exists():
        raise refuse(f"no such file (looked for {logo})")
    try:
        data = _read_limited(logo, MAX_LOGO_BYTES, "logo")
    except LabtoolError as exc:
        raise refuse(exc.problems[0].message) from None
    if kind == "image/svg+xml":
        check_svg(data, refuse)
    else:
        width, height = _raster_size(data, kind, refuse)
        if width * height > MAX_LOGO_PIXELS:
            raise refuse(f"{width} x {height} pixels; expected at most {MAX_LOGO_PIXELS // 1_000_000} megapixels "
                         "(e.g. 4000 x 4000)")
        problem = _undrawable(data)
        if problem:
            return None, f"{config}: [lab] logo {text} cannot be drawn ({problem}); the sheet has no logo"
    return f"data:{kind};base64," + base64.b64encode(data).decode("ascii"), None


_PNG = b"\x89PNG\r\n\x1a\n"


def _raster_size(data: bytes, kind: str, refuse) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR or a JPEG's frame header, read without decoding."""
    if kind == "image/png":
        if not (data.startswith(_PNG) and data[12:16] == b"IHDR" and len(data) >= 24):
            raise refuse("not a PNG image (no PNG signature and header)")
        return struct.unpack(">II", data[16:24])
    if not data.startswith(b"\xff\xd8"):
        raise refuse("not a JPEG image (no JPEG start marker)")
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            i += 1
            continue
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            i += 1 if marker == 0xFF else 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if i + 9 > len(data):
                break
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        i += 2 + length
    raise refuse("a JPEG without a frame header; expected a complete JPEG image")


def _undrawable(data: bytes) -> str | None:
    """Why a raster logo (its pixel count already bounded) cannot be decoded, or None."""
    import io

    from PIL import Image, ImageFile

    # WeasyPrint sets LOAD_TRUNCATED_IMAGES once it has drawn a sheet in this process; a
    # broken logo must be found all the same (a second sheet from Python, a batch)
    saved, ImageFile.LOAD_TRUNCATED_IMAGES = ImageFile.LOAD_TRUNCATED_IMAGES, False
    try:
        with Image.open(io.BytesIO(data)) as image:
            image.load()
    except Exception as exc:  # any decoder failure: the logo is left out with a warning
        return f"{type(exc).__name__}: {exc}"[:200]
    finally:
        ImageFile.LOAD_TRUNCATED_IMAGES = saved
    return None


_SVG_FORBIDDEN = {"script", "foreignObject", "image", "feImage", "iframe", "object", "embed", "audio", "video",
                  "handler", "listener"}
_EXTERNAL_URL = re.compile(r"url\(\s*+['\"]?+\s*+(?!#)", re.IGNORECASE)


def check_svg(data: bytes, refuse) -> None:
    """Refuse an SVG logo that could reach outside itself or expand without bound: a DOCTYPE
    or entity, scripts, embedded images or documents, an ``href`` or ``url()`` that is not a
    ``#fragment`` of the logo itself, CSS ``@import``, or more than :data:`MAX_SVG_ELEMENTS`
    elements once its ``<use>`` references are expanded."""
    import xml.etree.ElementTree as ET

    head = data[:4096].lower()
    if b"<!doctype" in data.lower() or b"<!entity" in head:
        raise refuse("an SVG with a DOCTYPE or entities; expected a plain SVG (export it without a DOCTYPE)")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise refuse(f"not a well-formed SVG ({exc})") from None
    if _local(root.tag) != "svg":
        raise refuse(f"the root element is <{_local(root.tag)}>; expected an <svg> image")
    ids = {}
    for el in root.iter():
        name = _local(el.tag)
        if name in _SVG_FORBIDDEN:
            raise refuse(f"an SVG with <{name}>; expected shapes and text only (export embedded images "
                         "into the SVG's paths, or use a PNG)")
        texts = list(el.attrib.items()) + ([("style", el.text or "")] if name == "style" else [])
        for key, value in texts:
            attr = _local(key)
            if attr.lower().startswith("on"):
                raise refuse(f"an SVG with an event attribute {attr}; expected none")
            if attr == "href" and not value.strip().startswith("#"):
                raise refuse(f"an SVG that references {value[:60]!r}; expected references inside the logo only (#id)")
            if _EXTERNAL_URL.search(value) or "@import" in value.lower():
                raise refuse(f"an SVG whose {attr} loads {value[:60]!r}; expected url(#id) references only")
        if "id" in el.attrib:
            ids[el.attrib["id"]] = el
    if _expanded_size(root, ids, {}, ()) > MAX_SVG_ELEMENTS:
        raise refuse(f"an SVG of more than {MAX_SVG_ELEMENTS} elements once its <use> references are expanded")


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _expanded_size(el, ids: dict, memo: dict, stack: tuple) -> int:
    """Elements drawn for ``el``, each ``<use>`` counted as the element it references (a
    reference loop counts as unbounded)."""
    key = id(el)
    if key in memo:
        return memo[key]
    if key in stack or len(stack) > 200:
        return MAX_SVG_ELEMENTS + 1
    total = 1
    for child in el:
        total += _expanded_size(child, ids, memo, stack + (key,))
    if _local(el.tag) == "use":
        ref = next((v for k, v in el.attrib.items() if _local(k) == "href"), "").strip()[1:]
        if ref in ids:
            total += _expanded_size(ids[ref], ids, memo, stack + (key,))
    memo[key] = total = min(total, MAX_SVG_ELEMENTS + 1)
    return total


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
