"""``labtool report`` and ``labtool export``: the mix-design sheet as PDF/HTML, and its
numbers as a workbook. Registered on the main group by labtool/cli.py. ``report`` parses its
arguments, calls ``Store.report`` (``labtool.report.write.write_report``) and prints what was
written.

Only click and the standard library are imported at module level: WeasyPrint and
openpyxl load inside the commands, so ``labtool --help`` stays fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from labtool.errors import LabtoolError
from labtool.files import removed_on_terminate
from labtool.output import echo_json

LAB_ENV = "LABTOOL_LAB_NAME"


def _date(value: str | None) -> str:
    from labtool.report.write import sheet_date

    return sheet_date(value)


def _checked(check, param_hint: str):
    """A click callback running the library's own check of an option's text (a wrong value
    is a usage error, exit 2), passing the text on unchanged."""
    def callback(ctx, param, value):
        if value is not None:
            try:
                check(value)
            except (LabtoolError, ValueError) as exc:
                why = exc.problems[0].message.removeprefix("report: ") if isinstance(exc, LabtoolError) else str(exc)
                raise click.BadParameter(why, param_hint=param_hint) from None
        return value
    return callback


def _check_selection(text: str) -> None:
    from labtool.report.sheet import Selection

    Selection.parse(text)


def _say(done: list, as_json: bool) -> None:
    if as_json:
        echo_json([w.to_json_dict() for w in done])
        return
    for w in done:
        what = f"{w.pages} page{'s' if w.pages != 1 else ''}" if w.pages is not None else w.format
        click.echo(f"{w.path}: {w.kind} sheet {w.id} ({what})")


@click.command("report")
@click.argument("mix_id", required=False)
@click.option("-o", "--output", type=click.Path(),
              help="A file ending in .pdf or .html, or a folder (made if missing) that receives ID.pdf; "
                   "with --all a folder (default ./reports).")
@click.option("--specimen", "specimen_id", default=None, help="A one-specimen sheet instead of a mix sheet.")
@click.option("--design", "design_id", default=None, help="A design sheet of a trial series (its Design ID).")
@click.option("--all", "all_mixes", is_flag=True, help="One sheet per mix in the store.")
@click.option("--criteria", default=None, help="Criteria set name or TOML file (default aashto-m323).")
@click.option("--ndes", type=click.IntRange(1, 1000), default=None, help="Design gyrations to use instead of the mix's.")
@click.option("--format", "fmt", type=click.Choice(["pdf", "html"]), default=None,
              help="Format of sheets written into a folder (default pdf; a file name's .pdf/.html decides for it).")
@click.option("--lab", default=None, envvar=LAB_ENV, help=f"Laboratory name for the header (or ${LAB_ENV}); replaces the name in labtool.toml.")
@click.option("--config", "config", type=click.Path(dir_okay=False), default=None,
              help="Laboratory details (name, address, logo) from this TOML file (default: labtool.toml beside the store; on a server, in the current folder).")
@click.option("--units", type=click.Choice(["si", "us"]), default="si", show_default=True,
              help="si, or us: US sieve names, heights in inches, temperatures in °F, pressures in psi.")
@click.option("--target-va", type=float, default=4.0, show_default=True, help="With --design: air voids at Ndes to design for, %.")
@click.option("--include-flagged", is_flag=True, help="Average specimens flagged for an incomplete log, no measured Gmb or absorption > 2 % too.")
@click.option("--linear", is_flag=True, help="Linear gyration axis on the compaction plot (default log).")
@click.option("--model", "model", type=click.Choice(["calibrated", "uncalibrated"]), default="calibrated",
              show_default=True,
              help="calibrated: the model's curve only with an active calibration; uncalibrated: draw it without one, "
                   "labelled so.")
@click.option("--no-model", "no_model", is_flag=True, help="Leave the model's predicted curve off the sheet.")
@click.option("--model-details", "model_details", is_flag=True,
              help="Add an appendix page with the model's inputs, readings and technical notes.")
@click.option("--date", "date_text", default=None, callback=_checked(_date, "--date"),
              help="Date printed on the sheet, YYYY-MM-DD (default today).")
@click.option("--page-size", type=click.Choice(["letter", "a4"], case_sensitive=False), default="letter",
              show_default=True)
@click.option("--specimens", "selection", default=None, metavar="all|latest:N|from:DATE",
              callback=_checked(_check_selection, "--specimens"),
              help="Specimens listed one by one on a mix sheet (default latest:12; every specimen "
                   "counts in the statistics, band and control charts).")
@click.option("--force", is_flag=True, help="Replace existing sheets that labtool wrote (never other files).")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
@click.pass_obj
def report_cmd(obj, mix_id, output, specimen_id, design_id, all_mixes, criteria, ndes, fmt, lab, config, units,
               target_va, include_flagged, linear, model, no_model, model_details, date_text, page_size, selection,
               force, as_json):
    """Write the mix-design sheet of MIX: design, gradation, specimens, measured and
    predicted compaction curves, volumetrics with criteria checks, warnings. With --design,
    the sheet of a trial series: the design binder content at the target air voids, the
    properties against Pb, the checks, the predicted series. Without an active calibration
    no predicted curve is drawn unless --model uncalibrated asks for it.

    \b
    Example:
      labtool report 3N50                      # ./3N50.pdf
      labtool report 3N50 -o sheets/3N50.pdf   # that file
      labtool report --design 3N50D -o sheets  # sheets/3N50D.pdf
      labtool report 20RAP -o sheets/ --lab "County Lab" --units us
      labtool report --specimen 3N50-1 --format html
      labtool report --all -o reports/
    """
    from labtool.report.write import PartlyWritten

    if [mix_id is not None, specimen_id is not None, design_id is not None, all_mixes].count(True) != 1:
        raise click.UsageError("give exactly one of MIX, --specimen ID, --design ID or --all")
    bar = _Progress() if all_mixes and sys.stderr.isatty() else None
    try:
        with removed_on_terminate():
            try:
                done = obj.store.report(mix_id, output, specimen=specimen_id, design=design_id,
                                        all_mixes=all_mixes, format=fmt, criteria=criteria, ndes=ndes, lab=lab,
                                        config=config, units=units, target_va=target_va,
                                        include_flagged=include_flagged, linear=linear,
                                        model="none" if no_model else model, model_details=model_details,
                                        date=date_text, page_size=page_size, specimens=selection, force=force,
                                        warn=lambda line: click.echo(f"warning: {line}", err=True), progress=bar)
            finally:  # the fonts' temporary folder goes with the command, while SIGTERM still unwinds
                render = sys.modules.get("labtool.report.render")
                if render is not None:
                    render.release_fonts()
    except PartlyWritten as exc:
        _say(exc.written, False)
        raise
    finally:
        if bar is not None:
            bar.close()
    _say(done if all_mixes else [done], as_json)


class _Progress:
    """The progress bar of ``report --all`` on a terminal (stderr), made on the first sheet."""

    def __init__(self):
        self.bar = None

    def __call__(self, ident: str, total: int) -> None:
        if self.bar is None:
            self.bar = click.progressbar(length=total, label="sheets", file=sys.stderr, show_pos=True)
        self.bar.update(1, ident)  # type: ignore[arg-type]  # click shows the item given (its stubs say int)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.render_finish()


@click.command("export")
@click.argument("mix_id", required=False)
@click.option("--design", "design_id", default=None, help="Export this trial series' design workbook instead of a mix's.")
@click.option("--target-va", type=float, default=4.0, show_default=True, help="With --design: air voids at Ndes to design for, %.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Workbook to write (.xlsx).")
@click.option("--criteria", default=None, help="Criteria set name or TOML file (default aashto-m323).")
@click.option("--ndes", type=click.IntRange(1, 1000), default=None, help="Design gyrations to use instead of the mix's.")
@click.option("--lab", default=None, envvar=LAB_ENV, help=f"Laboratory name (or ${LAB_ENV}).")
@click.option("--date", "date_text", default=None, callback=_checked(_date, "--date"),
              help="Date recorded in the workbook, YYYY-MM-DD.")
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
