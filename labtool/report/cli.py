"""``labtool report`` and ``labtool export``: the mix-design sheet as PDF/HTML, and its
numbers as a workbook. Registered on the main group by labtool/cli.py.

Only click and the standard library are imported at module level: WeasyPrint, matplotlib
and openpyxl load inside the commands, so ``labtool --help`` stays fast.
"""

from __future__ import annotations

import datetime as dt
import os
import sys
from pathlib import Path

import click

from labtool.dates import today
from labtool.errors import LabtoolError, Problem
from labtool.files import KIND_NAMES, OutputFile, removed_on_terminate, write_error
from labtool.output import echo_json

LAB_ENV = "LABTOOL_LAB_NAME"
DEFAULT_ALL_DIR = "reports"


def _date(value: str | None) -> str:
    if value is None:
        return today()
    try:
        return dt.date.fromisoformat(value).isoformat()
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a date; expected YYYY-MM-DD", param_hint="--date") from None


def _target(output: str | None, stem: str, suffix: str) -> Path:
    """Where one sheet goes: ``-o`` as given, inside ``-o`` if it is a folder, else
    ``./<safe id><suffix>``. Names derived from ids never leave the chosen folder."""
    from labtool.report.render import path_inside, safe_name

    name = safe_name(stem) + suffix
    if output is None:
        return path_inside(Path("."), name)
    if output.endswith(("/", os.sep)) or Path(output).is_dir():
        Path(output).mkdir(parents=True, exist_ok=True)
        return path_inside(Path(output), name)
    Path(output).parent.mkdir(parents=True, exist_ok=True)
    return Path(output)


def _write(sheet, out: OutputFile, fmt: str, render: dict):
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


def _say(done: list[dict], as_json: bool) -> None:
    if as_json:
        echo_json(done)
        return
    for r in done:
        what = f"{r['pages']} page{'s' if r['pages'] != 1 else ''}" if r["pages"] is not None else r["format"]
        click.echo(f"{r['path']}: {r['kind']} sheet {r['id']} ({what})")


@click.command("report")
@click.argument("mix_id", required=False)
@click.option("-o", "--output", type=click.Path(),
              help="Output file, or a folder (ending in / or existing); with --all a folder (default ./reports).")
@click.option("--specimen", "specimen_id", default=None, help="A one-specimen sheet instead of a mix sheet.")
@click.option("--design", "design_id", default=None, help="A design sheet of a trial series (its Design ID).")
@click.option("--all", "all_mixes", is_flag=True, help="One sheet per mix in the store.")
@click.option("--criteria", default=None, help="Criteria set name or TOML file (default aashto-m323).")
@click.option("--ndes", type=click.IntRange(1, 1000), default=None, help="Design gyrations to use instead of the mix's.")
@click.option("--format", "fmt", type=click.Choice(["pdf", "html"]), default="pdf", show_default=True)
@click.option("--lab", default=None, envvar=LAB_ENV, help=f"Laboratory name for the header (or ${LAB_ENV}); replaces the name in labtool.toml.")
@click.option("--config", "config", type=click.Path(dir_okay=False), default=None,
              help="Laboratory details (name, address, logo) from this TOML file (default: labtool.toml beside the store).")
@click.option("--units", type=click.Choice(["si", "us"]), default="si", show_default=True,
              help="Sieves in mm (si) or in US designations (us).")
@click.option("--target-va", type=float, default=4.0, show_default=True, help="With --design: air voids at Ndes to design for, %.")
@click.option("--include-flagged", is_flag=True, help="Average specimens flagged for an incomplete log, no measured Gmb or absorption > 2 % too.")
@click.option("--linear", is_flag=True, help="Linear gyration axis on the compaction plot (default log).")
@click.option("--no-model", "no_model", is_flag=True, help="Leave the model's predicted curve off the sheet.")
@click.option("--model-details", "model_details", is_flag=True,
              help="Add an appendix page with the model's inputs, readings and technical notes.")
@click.option("--date", "date_text", default=None, help="Date printed on the sheet, YYYY-MM-DD (default today).")
@click.option("--page-size", type=click.Choice(["letter", "a4"], case_sensitive=False), default="letter",
              show_default=True)
@click.option("--specimens", "selection", default=None, metavar="all|latest:N|from:DATE",
              help="Specimens listed one by one on a mix sheet (default latest:12; every specimen "
                   "counts in the statistics, band and control charts).")
@click.option("--force", is_flag=True, help="Replace existing sheets that labtool wrote (never other files).")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
@click.pass_obj
def report_cmd(obj, mix_id, output, specimen_id, design_id, all_mixes, criteria, ndes, fmt, lab, config, units,
               target_va, include_flagged, linear, no_model, model_details, date_text, page_size, selection, force,
               as_json):
    """Write the mix-design sheet of MIX: design, gradation, specimens, measured and
    predicted compaction curves, volumetrics with criteria checks, model inputs, warnings.
    With --design, the sheet of a trial series: the design binder content at the target
    air voids, the properties against Pb, the checks, the predicted series.

    \b
    Example:
      labtool report 3N50                      # ./3N50.pdf
      labtool report --design 3N50D -o sheets/
      labtool report 20RAP -o sheets/ --lab "County Lab" --units us
      labtool report --specimen 3N50-1 --format html
      labtool report --all -o reports/
    """
    from labtool.report.config import config_path, load_lab, load_submittal
    from labtool.store.db import resolve_db_path

    if [mix_id is not None, specimen_id is not None, design_id is not None, all_mixes].count(True) != 1:
        raise click.UsageError("give exactly one of MIX, --specimen ID, --design ID or --all")
    date = _date(date_text)
    chosen = _selection(selection)
    toml = config_path(resolve_db_path(obj.db), config)
    lab_details = load_lab(toml, lab)
    for line in (lab_details or {}).get("warnings", []):
        click.echo(f"warning: {line}", err=True)
    submittal = load_submittal(toml)
    if submittal:
        lab_details = dict(lab_details or {"name": None, "address_lines": [], "logo_uri": None}, submittal=submittal)
    common = dict(criteria=criteria, lab=lab_details, date=date)
    render = dict(linear=linear, page_size=page_size, units=units, model_details=model_details)
    if all_mixes:
        from labtool.report.batch import SheetPool

        # the workers fork before this process opens the store
        with SheetPool() as pool, removed_on_terminate():
            done = _all_sheets(obj, pool, output, fmt,
                               dict(common, ndes=ndes, include_flagged=include_flagged, specimens=chosen,
                                    model=not no_model), render, force)
        _say(done, as_json)
        return
    with removed_on_terminate():
        done = _report(obj, mix_id, output, specimen_id, design_id, fmt, render, common, ndes,
                       dict(target_va=target_va, include_flagged=include_flagged, model=not no_model),
                       chosen, force)
    _say(done, as_json)


def _selection(text: str | None):
    from labtool.report.sheet import Selection

    try:
        return Selection.parse(text)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--specimens") from None


def _report(obj, mix_id, output, specimen_id, design_id, fmt, render, common,
            ndes, design_options, selection, force) -> list[dict]:
    from labtool.report.sheet import mix_sheet, nothing_to_show, specimen_sheet
    from labtool.store.db import db_file
    from labtool.store.ids import resolve_id

    suffix = "." + fmt
    conn = obj.conn
    mix_id, specimen_id, design_id = (resolve_id(conn, mix_id, "mix"), resolve_id(conn, specimen_id),
                                      resolve_id(conn, design_id, "design"))
    flagged = dict(include_flagged=design_options["include_flagged"], model=design_options.get("model", True))
    if specimen_id is not None:
        sheet, kind, ident = specimen_sheet(conn, specimen_id, ndes=ndes, **common), "specimen", specimen_id
    elif design_id is not None:
        from labtool.report.design_sheet import design_sheet
        only = {k: v for k, v in design_options.items() if k != "model"}
        sheet, kind, ident = design_sheet(conn, design_id, **common, **only), "design", design_id
    else:
        sheet, kind, ident = mix_sheet(conn, mix_id, ndes=ndes, specimens=selection, **common, **flagged), "mix", mix_id
        if not force and (empty := nothing_to_show(sheet)):
            raise LabtoolError(f"report: {empty}; the sheet is not written (--force writes it anyway)")
    path = _target(output, ident, suffix)
    out = OutputFile(path, fmt, force=force, store=db_file(conn))
    pages = _write(sheet, out, fmt, render)
    return [{"kind": kind, "id": ident, "path": str(path), "format": fmt, "pages": pages}]


def _all_sheets(obj, pool, output, fmt, options: dict, render: dict, force: bool = False) -> list[dict]:
    """One sheet per mix into a folder, made by the pool's workers side by side."""
    from labtool.report.render import path_inside, safe_name
    from labtool.store.db import db_file
    from labtool.store.queries import mix_ids

    folder = Path(output if output is not None else DEFAULT_ALL_DIR)
    if folder.exists() and not folder.is_dir():
        raise LabtoolError(f"{folder}: not a folder; --all writes one file per mix into a folder")
    conn = obj.conn
    ids = mix_ids(conn)
    if not ids:
        raise LabtoolError("the store holds no mixes; expected at least one (import a mix design first)")
    folder.mkdir(parents=True, exist_ok=True)
    paths = [path_inside(folder, safe_name(ident) + "." + fmt) for ident in ids]
    failed: list[Problem] = []  # one per line, named by its mix
    outs: dict[str, OutputFile] = {}
    for ident, path in zip(ids, paths):
        try:
            outs[ident] = OutputFile(path, fmt, force=force, store=db_file(conn))
        except LabtoolError as exc:  # an existing sheet without --force: that mix only
            failed.extend(Problem(f"mix {ident}", line) for line in exc.lines())
    # the workers write each sheet to its temporary name; it gets its own name here
    tasks = [(db_file(conn), ident, str(outs[ident].tmp), fmt, options, render) for ident in ids if ident in outs]
    done = []
    show = sys.stderr.isatty()
    results = zip([i for i in ids if i in outs], [p for i, p in zip(ids, paths) if i in outs], pool.map(tasks))
    try:
        with click.progressbar(results, length=len(tasks), label="sheets", file=sys.stderr, show_pos=True,
                               item_show_func=lambda r: r[0] if r else "") if show else _plain(results) as items:
            for ident, path, result in items:
                if "errors" in result:
                    failed.extend(Problem(f"mix {ident}", line) for line in result["errors"])
                else:
                    outs[ident].commit()
                    done.append({"kind": "mix", "id": ident, "path": str(path), "format": fmt, "pages": result["pages"]})
    except OSError as exc:  # a full disk or a disk error in a worker
        target = next((o.target for o in outs.values() if str(o.tmp) == exc.filename), folder)
        raise write_error(Path(target), exc, KIND_NAMES[fmt]) from exc
    finally:
        for out in outs.values():
            out.discard()  # the sheets not written
    if failed:
        _say(done, False)
        raise LabtoolError(failed)
    return done


class _plain:
    """The progress bar's stand-in when stderr is not a terminal: no output at all."""

    def __init__(self, items):
        self.items = items

    def __enter__(self):
        return iter(self.items)

    def __exit__(self, *exc):
        return False


@click.command("export")
@click.argument("mix_id", required=False)
@click.option("--design", "design_id", default=None, help="Export this trial series' design workbook instead of a mix's.")
@click.option("--target-va", type=float, default=4.0, show_default=True, help="With --design: air voids at Ndes to design for, %.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Workbook to write (.xlsx).")
@click.option("--criteria", default=None, help="Criteria set name or TOML file (default aashto-m323).")
@click.option("--ndes", type=click.IntRange(1, 1000), default=None, help="Design gyrations to use instead of the mix's.")
@click.option("--lab", default=None, envvar=LAB_ENV, help=f"Laboratory name (or ${LAB_ENV}).")
@click.option("--date", "date_text", default=None, help="Date recorded in the workbook, YYYY-MM-DD.")
@click.option("--force", is_flag=True, help="Replace an existing workbook that labtool exported (never other files).")
@click.pass_obj
def export_cmd(obj, mix_id, design_id, target_va, output, criteria, ndes, lab, date_text, force):
    """Write the numbers of MIX's sheet to an Excel workbook, one worksheet per section
    (unrounded values; curves gyration by gyration; every specimen, however many). With
    --design, the design workbook of a trial series: the optimum with its checks, the trials,
    the six properties against Pb (fitted) and the specimens.

    \b
    Example:
      labtool export 3N50 -o 3N50.xlsx
      labtool export --design 3N50D -o 3N50D.xlsx
    """
    if (mix_id is None) == (design_id is None):
        raise click.UsageError("give MIX or --design ID (one of them)")
    if output.suffix.lower() != ".xlsx":
        raise click.BadParameter(f"{output}: expected a .xlsx file name", param_hint="-o")
    with removed_on_terminate():
        written = obj.store.export(mix_id, output, design=design_id, target_va=target_va, criteria=criteria, ndes=ndes,
                                   lab=lab, date=_date(date_text), force=force)
    click.echo(f"{output}: workbook of {written.kind} {written.id}")



@click.command("approve")
@click.argument("mix_id")
@click.option("--by", "by", required=True, help="Who signs: the name printed in the sheet's review block.")
@click.option("--as", "role", type=click.Choice(["reviewed", "approved"]), default="approved", show_default=True,
              help="Sign as the reviewer or as the approver.")
@click.option("--json", "as_json", is_flag=True, help="Print what was recorded as JSON.")
@click.pass_obj
def approve_cmd(obj, mix_id, by, role, as_json):
    """Record that NAME reviewed or approved the sheet of MIX (in the audit trail, with the
    date); the mix's sheets print the latest reviewer and approver in their review block.

    \b
    Example:
      labtool approve 20RAP --by "A. Engineer"
      labtool approve 20RAP --by "B. Reviewer" --as reviewed
    """
    done = obj.store.approve(mix_id, by, role)
    if as_json:
        echo_json(done)
    else:
        click.echo(f"mix {done['mix']}: {done['role']} by {done['by']} ({done['at']})")
