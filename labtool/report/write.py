"""The one sheet writer: :func:`write_report` is what ``labtool report`` and
``Store.report`` both call, with the same options and the same output rule.

Output rule (docs/report.md, "Where a sheet goes"): a path ending in ``.pdf`` or ``.html``
is the file, and its suffix is the format; any other path is a folder (made if missing)
that receives ``<id>.pdf`` (``<id>.html`` with ``fmt="html"``); no path: the current
folder, or ``./reports`` for every mix. Names made from ids never leave the folder.

Imports: this module is imported by ``labtool.api`` (and so by every command that opens a
store), so only light modules are imported at its top. The sheet's own modules — which pull
numpy, the model, Jinja2 and WeasyPrint, about a second of start-up — are
imported inside :func:`write_report` and :func:`_all_sheets` when a sheet is made: that is
the report path's one lazy-import place.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from labtool.dates import iso_date, today
from labtool.errors import LabtoolError, Problem
from labtool.files import KIND_NAMES, OutputFile, check_target, store_file_role, write_error
from labtool.report.config import config_path, load_lab, load_submittal
from labtool.store.db import db_file
from labtool.store.ids import resolve_id

MODEL_CHOICES = ("calibrated", "uncalibrated", "none")
"""What a mix sheet draws of the model: ``calibrated`` (default) its curve when a calibration
is active and none otherwise; ``uncalibrated`` its curve even without a calibration,
labelled as uncalibrated; ``none`` no curve."""
UNITS = ("si", "us")
FORMATS = ("pdf", "html")
DEFAULT_ALL_DIR = "reports"
"""The folder of ``report --all`` when no path is given."""


@dataclass(frozen=True)
class WrittenSheet:
    """A sheet :func:`write_report` wrote: kind (mix, specimen or design), id, path, format,
    pages (None for HTML)."""

    kind: str
    id: str
    path: Path
    format: str
    pages: int | None

    def to_json_dict(self) -> dict:
        return {"kind": self.kind, "id": self.id, "path": str(self.path), "format": self.format, "pages": self.pages}


def sheet_date(value: str | None) -> str:
    """The date a sheet prints: ``value`` (YYYY-MM-DD) checked, else today
    (``labtool.dates.today``: SOURCE_DATE_EPOCH for reproducible builds)."""
    return iso_date(value, "report: date") or today()


def target_path(output: str | os.PathLike | None, ident: str, fmt: str | None,
                store: str | os.PathLike | None = None) -> tuple[Path, str]:
    """(file, format) of one sheet by the output rule of this module. The store and the
    files SQLite keeps beside it are refused as a file and as a folder."""
    from labtool.report.render import path_inside, safe_name

    given = None if output is None else Path(output)
    if given is not None and store_file_role(given, store) is not None:
        check_target(given, fmt or "pdf", force=False, store=store)  # refuses, naming the store
    suffix = given.suffix.lower().lstrip(".") if given is not None else ""
    if given is not None and suffix in FORMATS and not given.is_dir():
        if fmt is not None and fmt != suffix:
            raise LabtoolError(f"{given}: ends in .{suffix} but the format asked for is {fmt}; "
                               f"expected a path ending in .{fmt}, or a folder")
        given.parent.mkdir(parents=True, exist_ok=True)
        return given, suffix
    fmt = fmt or "pdf"
    folder = given if given is not None else Path(".")
    _folder(folder)
    return path_inside(folder, safe_name(ident) + "." + fmt), fmt


def _folder(folder: Path) -> None:
    if folder.exists() and not folder.is_dir():
        raise LabtoolError(f"{folder}: an existing file that is not a sheet; expected a folder, "
                           "or a path ending in .pdf or .html")
    folder.mkdir(parents=True, exist_ok=True)


def model_choice(model: str | bool) -> str:
    """``model`` as one of :data:`MODEL_CHOICES` (True: ``calibrated``; False: ``none``)."""
    if model is True or model is False:
        return "calibrated" if model else "none"
    if model not in MODEL_CHOICES:
        raise LabtoolError(f"report: model {model!r}; expected one of {', '.join(MODEL_CHOICES)}")
    return model


def lab_details(folder: Path, lab: str | None, config: str | os.PathLike | None,
                warn: Callable[[str], None]) -> dict | None:
    """The header's laboratory (``labtool.toml`` in ``folder``, or ``config``; ``lab``
    replaces its name) with the ``[submittal]`` defaults."""
    toml = config_path(folder, config)
    details = load_lab(toml, lab)
    for line in (details or {}).get("warnings", []):
        warn(line)
    submittal = load_submittal(toml)
    if submittal:
        details = dict(details or {"name": None, "address_lines": [], "logo_uri": None}, submittal=submittal)
    return details


def write_report(conn, mix: str | None = None, output: str | os.PathLike | None = None, *,
                 specimen: str | None = None, design: str | None = None, all_mixes: bool = False,
                 fmt: str | None = None, criteria: str | None = None, ndes: int | None = None,
                 lab: str | None = None, config: str | os.PathLike | None = None, units: str = "si",
                 target_va: float = 4.0, include_flagged: bool = False, linear: bool = False,
                 model: str | bool = "calibrated", model_details: bool = False, date: str | None = None,
                 page_size: str = "letter", specimens: str | None = None, force: bool = False,
                 warn: Callable[[str], None] | None = None,
                 progress: Callable[[str, int], None] | None = None) -> list[WrittenSheet]:
    """Write the sheet of one mix, specimen or design, or one sheet per mix; the sheets
    written, in order. Parameters are those of ``Store.report`` (docs/api.md); ``warn``
    receives each warning line (default: :func:`warnings.warn`), ``progress`` is called with
    (mix id, total) after each mix of ``all_mixes``."""
    from labtool.report.sheet import Selection

    if [mix is not None, specimen is not None, design is not None, all_mixes].count(True) != 1:
        raise LabtoolError("report: give exactly one of a mix, a specimen, a design or all mixes")
    if units not in UNITS:
        raise LabtoolError(f"report: units {units!r}; expected si or us")
    if fmt is not None and fmt not in FORMATS:
        raise LabtoolError(f"report: format {fmt!r}; expected pdf or html")
    if page_size.lower() not in ("letter", "a4"):
        raise LabtoolError(f"report: page size {page_size!r}; expected letter or a4")
    try:
        chosen = Selection.parse(specimens)
    except ValueError as exc:
        raise LabtoolError(f"report: specimens {exc}") from None
    model = model_choice(model)
    warn = warn or (lambda line: warnings.warn(line, stacklevel=3))
    store = Path(db_file(conn))
    # labtool.toml sits beside a store file; a store on a server has no folder: the current one
    toml_folder = Path.cwd() if getattr(conn, "engine", "sqlite") == "postgresql" else store.resolve().parent
    common: dict[str, Any] = dict(criteria=criteria, lab=lab_details(toml_folder, lab, config, warn),
                                  date=sheet_date(date))
    render: dict[str, Any] = dict(linear=linear, page_size=page_size, units=units, model_details=model_details)
    mix_options: dict[str, Any] = dict(common, ndes=ndes, include_flagged=include_flagged, specimens=chosen, model=model)
    if all_mixes:
        return _all_sheets(conn, store, output, fmt, mix_options, render, force, progress)
    mix, specimen, design = (resolve_id(conn, mix, "mix"), resolve_id(conn, specimen),
                             resolve_id(conn, design, "design"))
    if specimen is not None:
        from labtool.report.sheet import specimen_sheet
        sheet, kind, ident = specimen_sheet(conn, specimen, ndes=ndes, model=model, **common), "specimen", specimen
    elif design is not None:
        from labtool.report.design_sheet import design_sheet
        sheet, kind, ident = (design_sheet(conn, design, target_va=target_va, include_flagged=include_flagged,
                                           model=model != "none", **common), "design", design)
    else:
        from labtool.report.sheet import mix_sheet, nothing_to_show
        assert mix is not None  # one of mix, specimen, design, all_mixes: checked above
        sheet, kind, ident = mix_sheet(conn, mix, **mix_options), "mix", mix
        if not force and (empty := nothing_to_show(sheet)):
            raise LabtoolError(f"report: {empty}; the sheet is not written (--force writes it anyway)")
    path, fmt = target_path(output, ident, fmt, store)
    pages = _write(sheet, OutputFile(path, fmt, force=force, store=store), fmt, render)
    return [WrittenSheet(kind, ident, path, fmt, pages)]


def _write(sheet, out, fmt: str, render: dict) -> int | None:
    """Write one sheet into ``out``'s temporary file, give it its name and return its page
    count (None for HTML). One sheet is rendered in this process: a helper process would cost
    more to start than it saves."""
    from labtool.report.render import _pdf_from_html, render_html

    html = render_html(sheet, **render)
    if fmt == "html":
        with out as tmp:
            tmp.write_text(html, encoding="utf-8")
        return None
    try:
        pages = _pdf_from_html(html, str(out.tmp))[1]
    except OSError as exc:
        out.discard()
        raise write_error(out.target, exc, out.what) from exc
    except BaseException:
        out.discard()
        raise
    out.commit()
    return pages


def _all_sheets(conn, store: Path, output, fmt: str | None, options: dict, render: dict, force: bool,
                progress: Callable[[str, int], None] | None) -> list[WrittenSheet]:
    """One sheet per mix into a folder, made side by side by the workers of
    ``labtool.report.batch``. A mix that cannot be written does not stop the others; the
    error names every such mix after the others are written."""
    from labtool.report.batch import SheetPool
    from labtool.report.render import path_inside, safe_name
    from labtool.store.queries import mix_ids

    folder = Path(output if output is not None else DEFAULT_ALL_DIR)
    if store_file_role(folder, store) is not None:
        check_target(folder, fmt or "pdf", force=False, store=store)  # refuses, naming the store
    if folder.suffix.lower().lstrip(".") in FORMATS and not folder.is_dir():
        raise LabtoolError(f"{folder}: every mix gets its own sheet; expected a folder, not a file name")
    if folder.exists() and not folder.is_dir():
        raise LabtoolError(f"{folder}: not a folder; every mix gets its own sheet in a folder")
    fmt = fmt or "pdf"
    ids = mix_ids(conn)
    if not ids:
        raise LabtoolError("the store holds no mixes; expected at least one (import a mix design first)")
    _folder(folder)
    failed: list[Problem] = []  # one per line, named by its mix
    outs: dict[str, OutputFile] = {}
    for ident in ids:
        try:
            outs[ident] = OutputFile(path_inside(folder, safe_name(ident) + "." + fmt), fmt, force=force, store=store)
        except LabtoolError as exc:  # an existing sheet without force: that mix only
            failed.extend(Problem(f"mix {ident}", line) for line in exc.lines())
    todo = [i for i in ids if i in outs]
    # each worker opens its own connection to the store (a server's by its URL, not the shown
    # one, whose password is masked); this process's is never used there
    target = conn.url if getattr(conn, "engine", "sqlite") == "postgresql" else str(store)
    tasks = [(target, ident, str(outs[ident].tmp), fmt, options, render) for ident in todo]
    done: list[WrittenSheet] = []
    try:
        with SheetPool() as pool:
            for ident, result in zip(todo, pool.map(tasks)):
                if "errors" in result:
                    failed.extend(Problem(f"mix {ident}", line) for line in result["errors"])
                else:
                    outs[ident].commit()
                    done.append(WrittenSheet("mix", ident, outs[ident].target, fmt, result["pages"]))
                if progress is not None:
                    progress(ident, len(todo))
    except OSError as exc:  # a full disk or a disk error in a worker
        target = next((o.target for o in outs.values() if str(o.tmp) == exc.filename), folder)
        raise write_error(Path(target), exc, KIND_NAMES[fmt]) from exc
    finally:
        for out in outs.values():
            out.discard()  # the sheets not written
    if failed:
        raise PartlyWritten(failed, done)
    return done


class PartlyWritten(LabtoolError):
    """Some sheets of a batch could not be written: ``.written`` holds those that were."""

    def __init__(self, problems: list[Problem], written: list[WrittenSheet]):
        super().__init__(problems)
        self.written = written
