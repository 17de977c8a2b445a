"""Sheet -> HTML (Jinja2, autoescaped) -> PDF (WeasyPrint), and safe output file names.

The PDF uses only the DejaVu Sans files shipped in the package (templates/fonts/, DejaVu
2.35, with their licence), loaded by ``@font-face`` under a family name no system font has,
so the same input gives the same pages on every machine. WeasyPrint and Jinja2 are imported here
only.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.resources
import math
import re
import sys
import types
from pathlib import Path
from typing import Any

from labtool.report.sheet import Sheet

TEMPLATE_PACKAGE = "labtool.templates"
"""templates/ of the repository, installed inside the package; the sheet's files are in report/."""
PAGE_SIZES = {"letter": "letter", "a4": "A4"}
PDF_IDENTIFIER = b"labtool-report"
"""Fixed PDF /ID so that two renders of the same sheet are byte-identical."""

_FONT_FILES = {("normal", "normal"): "DejaVuSans.ttf", ("bold", "normal"): "DejaVuSans-Bold.ttf",
               ("normal", "italic"): "DejaVuSans-Oblique.ttf", ("bold", "italic"): "DejaVuSans-BoldOblique.ttf"}
FONT_FAMILY = "labtool-dejavu"


def font_dir() -> Path:
    """The folder of the sheet's DejaVu Sans files, inside the installed package."""
    return Path(str(importlib.resources.files(TEMPLATE_PACKAGE) / "fonts"))


FONT_SCHEME = "labtool-font"
"""URL scheme of the bundled fonts in the sheet (``labtool-font:DejaVuSans.ttf``): the HTML
names no local path, and only :class:`SheetFetcher` resolves it (a browser shows the HTML
sheet with its own fonts)."""


def font_faces() -> list[dict]:
    """The ``@font-face`` entries of the sheet: the bundled DejaVu fonts under
    :data:`FONT_FAMILY`, as ``labtool-font:`` URLs (the same glyphs on every machine).

    Returns
    -------
    list of dict
        ``family``, ``weight``, ``style`` and ``url`` of each face.
    """
    return [{"family": FONT_FAMILY, "weight": w, "style": s, "url": f"{FONT_SCHEME}:{name}"}
            for (w, s), name in _FONT_FILES.items()]


def _import_weasyprint() -> None:
    """Import WeasyPrint, skipping the library search that costs a third of its import.

    WeasyPrint loads pango, harfbuzz, fontconfig and GObject by trying several names per
    library (``libpango-1.0-0``, ``pango-1.0``, ..., ``libpango-1.0.so.0``); cffi hands every
    name without a dot to ``ctypes.util.find_library``, which on Linux starts ``ldconfig``,
    ``gcc`` and ``ld`` processes for each (about 20 processes, 0.4-0.6 s here). On Linux
    the names WeasyPrint ends with (``lib*.so.0``) are opened by the dynamic loader
    directly, so while WeasyPrint is first imported the search answers "not found" at
    once and the loader finds the same files. Elsewhere the import is left as it is."""
    if "weasyprint" in sys.modules:
        return
    with _font_tools_deferred():
        if not sys.platform.startswith("linux"):
            import weasyprint  # noqa: F401 - the import is the point
            return
        import ctypes.util

        search = ctypes.util.find_library
        ctypes.util.find_library = lambda name: None
        try:
            import weasyprint  # noqa: F401 - the import is the point
        finally:
            ctypes.util.find_library = search


_DEFERRED_FONT_TOOLS = {"fontTools.subset": (), "fontTools.varLib.instancer": ("instantiateVariableFont",)}
"""The fontTools modules WeasyPrint imports at its start but uses only for fonts a sheet never
has (subsetting when HarfBuzz cannot, variable fonts; the sheet's DejaVu files are static
and HarfBuzz subsets them), with the names WeasyPrint imports from them."""


class _DeferredModule(types.ModuleType):
    """A stand-in for a module, importing the real one on the first use of any attribute."""

    def __getattr__(self, attr):
        if attr.startswith("__"):  # the import system's probes (__path__, ...) are no use
            raise AttributeError(attr)
        if sys.modules.get(self.__name__) is self:
            del sys.modules[self.__name__]
        return getattr(importlib.import_module(self.__name__), attr)


@contextlib.contextmanager
def _font_tools_deferred():
    """While WeasyPrint is imported, the modules of :data:`_DEFERRED_FONT_TOOLS` are
    stand-ins that import the real module when WeasyPrint first uses it (about a tenth of a
    second of start-up otherwise: fontTools' subsetter and its OpenType tables). Afterwards
    the stand-ins leave ``sys.modules``, so any other import gets the real modules."""
    stand_ins = {}
    for name, functions in _DEFERRED_FONT_TOOLS.items():
        if name in sys.modules:
            continue
        module = stand_ins[name] = _DeferredModule(name)
        for function in functions:
            setattr(module, function, _deferred_function(name, function))
        sys.modules[name] = module
    try:
        yield
    finally:
        for name, module in stand_ins.items():
            if sys.modules.get(name) is module:
                del sys.modules[name]


def _deferred_function(module: str, name: str):
    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = name
    return call


def _sheet_fetcher():
    """WeasyPrint's URL fetcher for a sheet: ``data:`` URIs (plots, the checked logo) and the
    bundled fonts, nothing else. Anything else a sheet names (an SVG logo's ``http:`` or
    ``file:`` reference, a FIFO, ``/dev/zero``) is refused unread; WeasyPrint then leaves
    that image out with a warning (:func:`_pdf_from_html` reports it)."""
    _import_weasyprint()
    from weasyprint.urls import URLFetcher, URLFetcherResponse

    class SheetFetcher(URLFetcher):
        def fetch(self, url, headers=None):
            scheme, _, rest = url.partition(":")
            if scheme.lower() == "data":
                return super().fetch(url, headers)
            if scheme == FONT_SCHEME and rest in _FONT_FILES.values():
                body = (font_dir() / rest).read_bytes()
                return URLFetcherResponse(url, body, {"Content-Type": "font/ttf"})
            raise ValueError(f"the sheet loads only data: URIs and its own fonts, not {url[:80]!r}")

    return SheetFetcher(allowed_protocols=("data", FONT_SCHEME))


# ---- number formatting used by the template ----------------------------------------------

def fmt(x, digits: int = 2, dash: str = "—") -> str:
    """A number with fixed decimals; a dash for a missing value."""
    if x is None or isinstance(x, str):
        return dash if x is None else x
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float) and not math.isfinite(x):
        return dash
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}f}"


def fmt_g(x, dash: str = "—") -> str:
    """A number in its shortest form (sieve sizes, limits)."""
    if x is None:
        return dash
    return f"{x:g}"


def fmt_sig(x, sig: int = 4, dash: str = "—") -> str:
    """A number to ``sig`` significant figures (model inputs spanning many magnitudes)."""
    if x is None or not isinstance(x, (int, float)) or isinstance(x, bool):
        return dash if x is None else str(x)
    if not math.isfinite(x):
        return dash
    if x != 0 and (abs(x) >= 1e5 or abs(x) < 1e-3):
        return f"{x:.{sig - 1}e}"
    return f"{x:.{sig}g}"


US_SIEVE_NAMES = {50.0: "2 in", 37.5: "1 1/2 in", 25.0: "1 in", 19.0: "3/4 in", 12.5: "1/2 in", 9.5: "3/8 in",
                  6.3: "1/4 in", 4.75: "No. 4", 2.36: "No. 8", 1.18: "No. 16", 0.6: "No. 30", 0.3: "No. 50",
                  0.15: "No. 100", 0.075: "No. 200"}
"""US sieve designations by opening in mm (ASTM E11)."""


def sieve(size_mm, units: str = "si") -> str:
    """A sieve as the sheet names it: '4.75 mm', or with US units 'No. 4' ('3/8 in')."""
    if size_mm is None:
        return "—"
    if units == "us":
        name = next((n for s, n in US_SIEVE_NAMES.items() if abs(s - size_mm) < 1e-6), None)
        if name is not None:
            return name
    return f"{size_mm:g} mm"


MM_PER_IN = 25.4
KPA_PER_PSI = 6.894757
US_QUANTITIES = {
    # kind: (SI unit, US unit, SI -> US, decimals in US units)
    "length": ("mm", "in", lambda mm: mm / MM_PER_IN, 3),
    "temperature": ("°C", "°F", lambda c: c * 9.0 / 5.0 + 32.0, 0),
    "pressure": ("kPa", "psi", lambda kpa: kpa / KPA_PER_PSI, 1),
}
"""What ``--units us`` converts on a sheet: heights and other lengths to inches,
temperatures to °F, pressures to psi. Masses stay in grams (specimens are weighed in grams
in US laboratories too, AASHTO T 166 and T 312); sieves take their US designations
(:func:`sieve`)."""


def quantity(x, kind: str, units: str = "si", digits: int = 1, dash: str = "—") -> str:
    """A stored SI value (mm, °C, kPa) as the sheet prints it in ``units``: unchanged with
    ``digits`` decimals for si, converted with the US decimals of :data:`US_QUANTITIES`."""
    if units != "us" or x is None or isinstance(x, str):
        return fmt(x, digits, dash)
    _, _, convert, us_digits = US_QUANTITIES[kind]
    return fmt(convert(float(x)), us_digits, dash)


def unit(kind: str, units: str = "si") -> str:
    """The unit a sheet prints a quantity of ``kind`` in (``mm`` or ``in``, ...)."""
    si, us, _, _ = US_QUANTITIES[kind]
    return us if units == "us" else si


def verdict(passed) -> str:
    """The word the sheet prints for a criteria check.

    Parameters
    ----------
    passed : bool or None
        The check's result; None when it could not be made.

    Returns
    -------
    str
        "PASS", "FAIL" or "not checked".
    """
    return {True: "PASS", False: "FAIL"}.get(passed, "not checked")


# ---- file names --------------------------------------------------------------------------

_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(1, 10)), *(f"LPT{i}" for i in range(1, 10))}


def safe_name(text: str, max_len: int = 80) -> str:
    """A file name stem from a user-typed id: letters, digits, ``.``, ``_``, ``-`` only, never
    starting with a dot. When the id had to be changed, a short hash of it is appended so two
    ids never share a file (``<script>`` -> ``script-3f2a…``; ``../../x`` -> ``x-…``)."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-")[:max_len]
    if stem != text or not stem or stem.split(".")[0].upper() in _RESERVED:
        digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:8]
        stem = f"{stem}-{digest}" if stem else f"id-{digest}"
    return stem


def path_inside(folder: Path, name: str) -> Path:
    """``folder/name``, refusing anything that would land outside ``folder``."""
    folder = Path(folder)
    target = (folder / name).resolve()
    if target.parent != folder.resolve():
        raise ValueError(f"refusing to write {name!r} outside {folder}")
    return folder / name


# ---- rendering ---------------------------------------------------------------------------

@functools.cache
def _environment():
    """The templates' environment, made once per process: each template is compiled on its
    first use only (a batch renders every sheet from the same compiled templates), and
    its compiled code is kept in Jinja2's bytecode cache (:func:`_template_cache`), so a
    new process loads it instead of compiling the templates again."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader(TEMPLATE_PACKAGE, "report"),
                             autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True, bytecode_cache=_template_cache())
    env.filters.update(fmt=fmt, fmt_g=fmt_g, fmt_sig=fmt_sig, verdict=verdict, sieve=sieve, quantity=quantity)
    env.globals.update(unit=unit)
    return env


def _template_cache():
    """Jinja2's bytecode cache in its default folder (``_jinja2-cache-<uid>`` in the
    temporary folder, made private to this user, its owner checked by Jinja2): compiling
    the sheet's templates costs about 0.2 s of a single sheet's process, loading them
    0.005 s. An entry is used only for the same template source (Jinja2 keys it by a
    checksum of the source), so an edited template is compiled afresh. A folder that
    cannot be made or written means no cache, never a failed sheet."""
    import jinja2

    class Cache(jinja2.FileSystemBytecodeCache):
        def load_bytecode(self, bucket):
            try:
                super().load_bytecode(bucket)
            except Exception:  # an unreadable or damaged entry (say a truncated file): compile
                bucket.reset()

        def dump_bytecode(self, bucket):
            with contextlib.suppress(OSError):
                super().dump_bytecode(bucket)

    try:
        return Cache()
    except (OSError, RuntimeError):  # no private cache folder can be made here
        return None


def _plots(sheet: Sheet, linear: bool, units: str = "si") -> dict:
    from labtool.report import plots

    d = sheet.data
    out: dict[str, Any] = {"gradation": None, "compaction": None}  # SVG text per chart
    grad = d["gradation"]
    if grad["rows"]:
        rows = [r for r in grad["rows"] if r["pct_passing"] is not None]
        out["gradation"] = plots.gradation_chart(grad, [r["sieve_mm"] for r in rows],
                                                 [r["pct_passing"] for r in rows], font_family=FONT_FAMILY, units=units)
    if sheet.curves or sheet.predicted is not None or sheet.band is not None:
        v = d["volumetrics"]
        drawn = sheet.curves if sheet.drawn is None else [c for c in sheet.curves if c.id in set(sheet.drawn)]
        out["compaction"] = plots.compaction_plot(drawn, sheet.predicted,
                                                  {k: v.get(k) for k in ("nini", "ndes", "nmax")},
                                                  linear=linear, font_family=FONT_FAMILY, band=sheet.band)
    out["qc"] = [plots.control_chart(q, font_family=FONT_FAMILY) if q["points"] else None
                 for q in (d.get("qc") or {}).get("quantities", [])]
    return out


def _data_uri(svg: str | None) -> str | None:
    if svg is None:
        return None
    import base64
    return "data:image/svg+xml;base64," + base64.b64encode(svg.encode("utf-8")).decode("ascii")


def _design_plots(sheet: Sheet) -> dict:
    from labtool.report import design_plots
    from labtool.report.design_sheet import PLOTTED

    extra = sheet.predicted
    assert extra is not None  # a design sheet keeps its series and model curves here
    result = extra["series"]
    predicted = sheet.data["predicted"]
    return {"properties": design_plots.property_plots(result, predicted, PLOTTED, font_family=FONT_FAMILY),
            "curves": design_plots.trial_curves_plot(result["_work"], extra["model"], result["levels"] or {},
                                                     font_family=FONT_FAMILY)}


def render_html(sheet: Sheet, *, linear: bool = False, page_size: str = "letter", units: str = "si",
                model_details: bool = False) -> str:
    """The sheet as one self-contained HTML page (plots inline as SVG data URIs). A design
    sheet (header kind 'design') has its own template; ``units`` 'us' names sieves in US
    designations; ``model_details`` adds the appendix of the model's inputs and readings."""
    env = _environment()
    design = sheet.data["header"]["kind"] == "design"
    raw = _design_plots(sheet) if design else _plots(sheet, linear, units)
    plots = {k: [_data_uri(x) for x in v] if isinstance(v, list) else _data_uri(v) for k, v in raw.items()}
    css = env.get_template("sheet.css").render(fonts=font_faces(), page_size=PAGE_SIZES[page_size.lower()],
                                               family=FONT_FAMILY)
    from labtool.store.gmm import SOURCE_NAMES
    from labtool.report.plots import CHART_COLOUR_NAMES

    return env.get_template("design.html" if design else "sheet.html").render(
        d=sheet.data, plots=plots, css=css, linear=linear, units=units, qc_colours=CHART_COLOUR_NAMES,
        gmm_source_names=SOURCE_NAMES, model_details=model_details)


_FONT_CONFIG = None
"""WeasyPrint's font configuration, kept for every sheet this process renders: the
``@font-face`` files are then loaded once, not per sheet (same bytes out, a batch of
sheets renders about 40 % faster)."""


def warm_fonts() -> None:
    """Load the sheet's fonts into this process's font configuration (and the charts' font
    widths) with a one-line page, so that processes forked afterwards share them."""
    from labtool.report.chart import text_width

    env = _environment()
    css = env.get_template("sheet.css").render(fonts=font_faces(), page_size=PAGE_SIZES["letter"], family=FONT_FAMILY)
    _pdf_from_html(f"<html><head><style>{css}</style></head><body><p>labtool <b>b</b> <i>i</i> <b><i>bi</i></b></p>"
                   "</body></html>", None)
    text_width("labtool", 8.0)


def _pdf_from_html(html: str, target: str | None) -> tuple[bytes | None, int]:
    global _FONT_CONFIG
    _import_weasyprint()
    from weasyprint import HTML
    from weasyprint.text.fonts import FontConfiguration

    if _FONT_CONFIG is None:
        _FONT_CONFIG = FontConfiguration()
        _remove_fonts_at_exit()
    # The page is self-contained (CSS inline, plots and logo as data URIs, bundled fonts).
    with _undrawn_images() as undrawn:
        doc = HTML(string=html, url_fetcher=_sheet_fetcher()).render(font_config=_FONT_CONFIG)
        pdf = doc.write_pdf(target=target, pdf_identifier=PDF_IDENTIFIER)
    for message in undrawn:
        sys.stderr.write(f"warning: the sheet leaves out an image it cannot draw: {message}\n")
    return pdf, len(doc.pages)


@contextlib.contextmanager
def _undrawn_images():
    """The messages WeasyPrint logs for images it leaves out (an unreadable logo, a reference
    the sheet's fetcher refuses), collected so that the sheet says so instead of dropping the
    image silently."""
    import logging

    found: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record):
            text = record.getMessage()
            if "image" in text.lower():
                found.append(text[:300])

    logger = logging.getLogger("weasyprint")
    handler = Collect(logging.WARNING)
    logger.addHandler(handler)
    try:
        yield found
    finally:
        logger.removeHandler(handler)


def _remove_font_folder() -> None:
    folder = getattr(_FONT_CONFIG, "_folder", None)
    if folder:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)


def release_fonts() -> None:
    """Remove WeasyPrint's copy of the sheet fonts now, for a command whose sheets are
    written: a signal after the command (when the default handler, which runs no exit code,
    is back) cannot leave it behind. A later sheet in this process loads the fonts afresh."""
    global _FONT_CONFIG
    _remove_font_folder()
    _FONT_CONFIG = None


def _remove_fonts_at_exit() -> None:
    """WeasyPrint copies the @font-face fonts into a temporary folder (2.7 MB) that it removes
    only when the configuration is garbage-collected, which never happens in a forked helper
    (it ends without running atexit): remove it when this process ends, either way."""
    import atexit
    import multiprocessing.util

    atexit.register(_remove_font_folder)  # this process's normal end
    multiprocessing.util.Finalize(None, _remove_font_folder, exitpriority=10)  # a pool worker's end


def render_pdf(sheet: Sheet, target: Path | None = None, *, linear: bool = False,
               page_size: str = "letter", model_details: bool = False) -> tuple[bytes | None, int]:
    """Write the PDF to ``target`` (or return its bytes when None) and the page count."""
    html = render_html(sheet, linear=linear, page_size=page_size, model_details=model_details)
    return _pdf_from_html(html, None if target is None else str(target))
