"""The labtool command line: a thin layer over the library functions.

Results go to stdout, progress and problems to stderr. Exit status 0 on success, 1 when
the input is bad or a command fails (one line per problem:
``FILE[:SHEET]:ROW[:COLUMN]: what is wrong; what was expected``), 2 on usage errors.
"""

from __future__ import annotations

import importlib
import math
import os
import signal
import sys
import threading
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

import click

from labtool import __version__
from labtool.api import open_store, restore_backup
from labtool.errors import MAX_PROBLEMS, LabtoolError, terminal_safe
from labtool.frames import records
from labtool.output import echo_csv, echo_json
from labtool.store.db import resolve_db_path, resolve_db_target
from labtool.store.engine import is_server_url, mask_url

if TYPE_CHECKING:
    from labtool.api import Store


CREATING_COMMANDS = {"import", "dem run", "dem resume", "dem import"}
"""Only these may create a new store (they bring data: files, or a DEM run); any other
command on a missing store is a mistyped --db or LABTOOL_DB, and says so instead of quietly
making an empty store."""


class Context:
    """The group's context object: the store (``labtool.open``), opened on first use; only
    CREATING_COMMANDS may create it."""

    def __init__(self, db: str | None, command: str | None = None):
        self.db = db
        self.command = command
        self._store: Store | None = None
        self.all_problems = False

    def store_exists(self) -> bool:
        if self._store is not None:
            return True
        target = resolve_db_target(self.db)  # a file's Path, or a PostgreSQL URL as text
        if isinstance(target, Path):
            return target.exists()
        from labtool.store.engine import has_store

        return has_store(target)

    @property
    def store(self):
        if self._store is None:
            self._store = open_store(self.db, create=self.command in CREATING_COMMANDS)
        return self._store

    def close(self) -> None:
        """Close the store when the command is done (its -wal and -shm files go with the last
        connection)."""
        if self._store is not None:
            self._store.close()
            self._store = None

    def restore_backup(self, backup_file: Path) -> dict:
        """``labtool.api.restore_backup`` onto the --db store, which is not opened first: a
        restore must work on a store this labtool cannot open, or where there is none."""
        return restore_backup(str(self.db) if is_server_url(self.db) else resolve_db_path(self.db), backup_file)

    @property
    def conn(self):
        return self.store.conn


def _fmt(x, digits=2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}f}"


LAZY_COMMANDS = {
    # name: (module, attribute) for commands that live beside the library code they drive;
    # imported only when used, so that `labtool import` does not pay for scipy or WeasyPrint.
    "predict": ("labtool.calibration.cli", "predict_cmd"),
    "calibrate": ("labtool.calibration.cli", "calibrate_cmd"),
    "calibrations": ("labtool.calibration.cli", "calibrations_cmd"),
    "report": ("labtool.report.cli", "report_cmd"),
    "export": ("labtool.report.cli", "export_cmd"),
    "design": ("labtool.design.cli", "design_cmd"),
    "exclude": ("labtool.store.cli", "exclude_cmd"),
    "approve": ("labtool.report.cli", "approve_cmd"),
    "include": ("labtool.store.cli", "include_cmd"),
    "history": ("labtool.store.cli", "history"),
    "backup": ("labtool.store.cli", "backup"),
    "check": ("labtool.store.cli", "check"),
    "restore": ("labtool.store.cli", "restore"),
    "rename": ("labtool.store.cli", "rename"),
    "delete": ("labtool.store.cli", "delete"),
    "restore-backup": ("labtool.store.cli", "restore_backup"),
    "dem": ("labtool.dem.cli", "dem_group"),
    "browse": ("labtool.store.cli", "browse"),
    "qc": ("labtool.qc.cli", "qc_cmd"),
    "server": ("labtool.store.cli", "server_group"),
    "migrate": ("labtool.store.cli", "migrate"),
}


class LabtoolGroup(click.Group):
    """Turns LabtoolError into exit 1 with one line per problem, and any other failure into
    one line (set LABTOOL_DEBUG=1 for the traceback). Loads LAZY_COMMANDS on first use.

    Like the Store's methods, the commands here import the library code they drive inside the
    command: importing the importers, numpy and the records with the group would cost every
    command (``labtool --help``, ``check``, ``backup``) about 0.3 s of CPU (bench/import_cost.py)."""

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(LAZY_COMMANDS))

    def get_command(self, ctx, name):
        command = super().get_command(ctx, name)
        if command is None and name in LAZY_COMMANDS:
            module, attr = LAZY_COMMANDS[name]
            command = getattr(importlib.import_module(module), attr)
            self.add_command(command, name)
        return command

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except LabtoolError as exc:
            for line in exc.lines(None if getattr(ctx.obj, "all_problems", False) else MAX_PROBLEMS):
                click.echo(mask_url(line), err=True)
            ctx.exit(1)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except BrokenPipeError:  # output piped into head/less that closed early
            sys.stderr.close()
            ctx.exit(0)
        except Exception as exc:  # noqa: BLE001 - the user gets one line, not a traceback
            if os.environ.get("LABTOOL_DEBUG"):
                traceback.print_exc()
            click.echo(mask_url(f"labtool: internal error: {type(exc).__name__}: {exc} (set LABTOOL_DEBUG=1 for details)"),
                       err=True)
            ctx.exit(1)


@click.group(cls=LabtoolGroup)
@click.option("--db", "db", type=click.Path(dir_okay=False), default=None, envvar="LABTOOL_DB",
              help="Store file (default ./labtool.db, or $LABTOOL_DB).")
@click.version_option(__version__, prog_name="labtool")
@click.pass_context
def cli(ctx, db):
    """labtool: SGC compaction data, volumetrics and the hybrid compaction model.

    \b
    Example:
      labtool import sample_data/paper-3N/run.xlsx
      labtool specimens --mix 3N50
      labtool curve 3N50-1 --csv
    """
    ctx.obj = Context(db, ctx.invoked_subcommand)
    ctx.call_on_close(ctx.obj.close)


@cli.command("import")
@click.argument("paths", nargs=-1, type=click.Path(exists=True, dir_okay=True, path_type=Path))
@click.option("--dry-run", is_flag=True, help="Check everything and report what would be written; write nothing.")
@click.option("--replace", is_flag=True, help="Supersede stored records whose values changed (the old ones stay retrievable).")
@click.option("--json", "as_json", is_flag=True, help="Print the outcome as JSON (on failure: the problems, exit 1).")
@click.option("--all-problems", is_flag=True, help="List every problem (default: the first 50).")
@click.option("--gmm-d2s", type=float, default=None, callback=lambda c, p, v: _d2s(v),
              help="Acceptable range of two Rice results (default 0.014; 0 to 1).")
@click.option("--gmb-d2s", type=float, default=None, callback=lambda c, p, v: _d2s(v),
              help="Acceptable range of replicate Gmb (default 0.02; 0 to 1).")
@click.option("--watch", "watch_dir", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Keep importing each new or changed file of this folder, one transaction per file, until stopped.")
@click.option("--interval", type=float, default=2.0, show_default=True, callback=lambda c, p, v: _seconds(v, "interval"),
              help="With --watch: seconds between looks at the folder (0.05–3600).")
@click.option("--quiet-period", "quiet_s", type=float, default=30.0, show_default=True,
              callback=lambda c, p, v: _seconds(v, "quiet"),
              help="With --watch: seconds a file must stay unchanged (size, time, content) before it is read (0–86400).")
@click.option("--date-format", default=None,
              help="How the logs write dates: DMY, MDY, YMD or a strftime pattern such as %d/%m/%Y "
                   "(needed only when a date such as 05/06/2024 can be read two ways).")
@click.pass_obj
def import_cmd(obj, paths, dry_run, replace, as_json, all_problems, gmm_d2s, gmb_d2s, watch_dir, interval, quiet_s,
               date_format):
    """Import SGC height logs, gravities, mix designs or run workbooks.

    All files of one command go in one transaction: on any problem nothing is written (and
    no store is created). A folder imports every file in it (sorted by name). With --watch,
    each file that appears in the folder is imported on its own, with a log line each.

    \b
    Example:
      labtool import run.xlsx logs/*.csv
      labtool import --watch C:/SGC/export
    """
    from labtool.importers import limits
    from labtool.store.imports import import_checked
    from labtool.store.watch import importable_files, outcome_line, warning_lines

    obj.all_problems = all_problems
    options = dict(replace=replace, gmm_d2s=limits.GMM_D2S if gmm_d2s is None else gmm_d2s,
                   gmb_d2s=limits.GMB_D2S if gmb_d2s is None else gmb_d2s, date_format=date_format)
    if watch_dir is not None:
        if paths or dry_run or as_json:
            raise click.UsageError("--watch takes a folder and no files, --dry-run or --json")
        _watch(obj, watch_dir, interval, quiet_s, options)
        return
    if not paths:
        raise click.UsageError("give the files or folders to import (or --watch FOLDER)")
    files: list[Path] = []
    for p in paths:
        files.extend(importable_files(p) if p.is_dir() else [p])
    try:
        outcomes = import_checked(lambda: obj.conn, obj.store_exists(), files, dry_run=dry_run, **options)
    except LabtoolError as exc:
        if as_json:
            echo_json(exc.to_json())
        raise
    flags = [w for o in outcomes for w in o.replicate]
    if as_json:
        echo_json({"ok": True, "files": [o.to_json() for o in outcomes], "warnings": flags})
    else:
        for o in outcomes:
            click.echo(outcome_line(o))
    for w in warning_lines(outcomes):
        click.echo(terminal_safe(f"warning: {w}"), err=True)


D2S_RANGE = (0.0, 1.0)
"""Acceptable range of two specific gravities [-]: AASHTO's d2s are 0.014-0.02, and a range
of 1 would accept any two gravities; NaN or infinity would silence every replicate check."""


def _d2s(value: float | None) -> float | None:
    """--gmm-d2s and --gmb-d2s: a finite number in D2S_RANGE (usage error otherwise)."""
    lo, hi = D2S_RANGE
    if value is not None and not (math.isfinite(value) and lo <= value <= hi):
        raise click.BadParameter(f"{value!r} is not a number from {lo:g} to {hi:g}")
    return value


def _seconds(value: float, which: str) -> float:
    """--interval and --quiet-period: finite, within the watch's range (usage error otherwise)."""
    from labtool.store import watch

    bounds = watch.INTERVAL_RANGE_S if which == "interval" else watch.QUIET_RANGE_S
    if (msg := watch.seconds_problem(value, bounds)) is not None:
        raise click.BadParameter(msg)
    return value


def _watch(obj, folder: Path, interval: float, quiet_s: float, options: dict) -> None:
    from labtool.store.watch import watch_folder

    stop = threading.Event()  # Ctrl+C or SIGTERM: the file being imported is finished, then the watch ends
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        watch_folder(folder, lambda: obj.conn, obj.store_exists, log=lambda line: click.echo(line), stop=stop,
                     interval_s=interval, quiet_s=quiet_s, command=f"labtool import --watch {folder}", **options)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@cli.command("mixes")
@click.option("--json", "as_json", is_flag=True)
@click.option("--csv", "as_csv", is_flag=True, help="CSV on stdout, one row per mix.")
@click.pass_obj
def mixes_cmd(obj, as_json, as_csv):
    """List the mixes in the store.

    \b
    Example:
      labtool mixes
      labtool mixes --csv > mixes.csv
    """
    df = obj.store.mixes()
    rows = records(df)
    if as_json:
        echo_json(rows)
        return
    if as_csv:
        echo_csv(df)
        return
    click.echo(f"{'mix':<12} {'NMAS mm':>8} {'Pb %':>6} {'Gmm':>7} {'Ndes':>5} {'eta_b Pa·s':>11} {'specimens':>9}")
    for r in rows:
        visc = _fmt(r["binder_viscosity_pa_s"]) + ("*" if r["binder_viscosity_defaulted"] else " ")
        click.echo(f"{r['id']:<12} {_fmt(r['nmas_mm'], 1):>8} {_fmt(r['pb_pct']):>6} {_fmt(r['gmm'], 3):>7} "
                   f"{r['ndes'] or '-':>5} {visc:>11} {r['specimens']:>9}")
    if any(r["binder_viscosity_defaulted"] for r in rows):
        click.echo("* binder viscosity defaulted to 0.28 Pa·s (Superpave compaction viscosity)")
    for r in rows:
        if r.get("design_summary"):
            click.echo(f"{r['id']}: design summary (mix design, not a specimen log): {r['design_summary']}")


@cli.command("specimens")
@click.option("--mix", "mix_id", default=None, help="Only the specimens of this mix.")
@click.option("--json", "as_json", is_flag=True)
@click.option("--csv", "as_csv", is_flag=True, help="CSV on stdout, one row per specimen.")
@click.pass_obj
def specimens_cmd(obj, mix_id, as_json, as_csv):
    """List specimens with %Gmm at Nini, Ndes and the final gyration.

    \b
    Example:
      labtool specimens --mix 3N50
      labtool specimens --csv > specimens.csv
    """
    from labtool.records import INCOMPLETE_FLAG

    df = obj.store.specimens(mix_id)
    rows = records(df)
    if as_json:
        echo_json(rows)
        return
    if as_csv:
        echo_csv(df.drop(columns="metadata"))
        return
    click.echo(f"{'specimen':<14} {'mix':<10} {'Nini':>4} {'%Gmm':>6} {'Ndes':>4} {'%Gmm':>6} {'Nfin':>4} {'%Gmm':>6}  {'C':<6} {'QC Gmm':>6}")
    for r in rows:
        click.echo(f"{r['id']:<14} {r['mix']:<10} {r['nini'] or '-':>4} {_fmt(r['pct_gmm_nini']):>6} "
                   f"{r['ndes'] or '-':>4} {_fmt(r['pct_gmm_ndes']):>6} {r['n_final'] or '-':>4} "
                   f"{_fmt(r['pct_gmm_final']):>6}  {_fmt(r['correction'], 4):<6} {_fmt(r['qc_gmm'], 3):>6} "
                   f"{r['qc_gmm_source'] or ''}"
                   + (f"  EXCLUDED: {r['excluded']}" if r["excluded"] else "")
                   + "".join(f"  FLAGGED {f}" for f in r["flags"] if f.startswith(INCOMPLETE_FLAG)))


@cli.command("volumetrics")
@click.argument("target")
@click.option("--ndes", type=click.IntRange(1, 1000), default=None, help="Design gyrations instead of the mix's (Nini and Nmax follow from the criteria set).")
@click.option("--criteria", "criteria_name", default=None, help="Criteria set name or TOML path (default: AASHTO M 323).")
@click.option("--include-flagged", is_flag=True, help="Average specimens flagged for an incomplete log, no measured Gmb or absorption > 2 % too.")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def volumetrics_cmd(obj, target, ndes, criteria_name, include_flagged, as_json):
    """Volumetrics, compaction indices and criteria checks of a specimen or a mix.

    \b
    Example:
      labtool volumetrics 3N50 --json
      labtool volumetrics 3N50-1 --ndes 75
    """
    v = obj.store.volumetrics(target, ndes, criteria_name, include_flagged=include_flagged)
    result, is_mix = v.result, v.kind == "mix"
    if as_json:
        echo_json(result)
        return
    click.echo(f"{'mix' if is_mix else 'specimen'} {v.target}: criteria {result['criteria']['name']} "
               f"(Nini {result.get('nini')}, Ndes {result.get('ndes')}, Nmax {result.get('nmax')}; {result.get('levels_source')})")
    for key, label, digits in (("pct_gmm_nini", "%Gmm at Nini", 2), ("pct_gmm_ndes", "%Gmm at Ndes", 2),
                               ("pct_gmm_nmax", "%Gmm at Nmax", 2), ("va", "Va %", 2), ("vma", "VMA %", 2),
                               ("vfa", "VFA %", 1), ("dp", "dust proportion", 2), ("n92", "N92", 1),
                               ("n96", "N96", 1), ("k", "slope k (%Gmm/decade)", 3), ("c1", "C1 %Gmm", 2),
                               ("cdi", "CDI", 1), ("tdi", "TDI", 1), ("locking_point", "locking point", 0)):
        value = result.get(key)
        note = result.get("not_available", {}).get(key)
        click.echo(f"  {label:<24} {_fmt(value, digits) if value is not None else (note or '-')}")
    click.echo("checks:")
    for c in result.get("checks", []):
        verdict = {True: "pass", False: "FAIL", None: "n/a"}[c["pass"]]
        click.echo(f"  {c['name']:<16} {_fmt(c['value']):>8}  {c['limit']:<24} {verdict}")
    for note in result.get("notes", []):
        click.echo(f"note: {note}", err=True)


@cli.command("curve")
@click.argument("specimen")
@click.option("--csv", "as_csv", is_flag=True, help="CSV on stdout (default is a table).")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def curve_cmd(obj, specimen, as_csv, as_json):
    """One row per gyration: height, Gmb_est, corrected %Gmm and phi_mix.

    \b
    Example:
      labtool curve 3N50-1 --csv > 3N50-1.csv
    """
    curve = obj.store.curve(specimen)
    c, df = curve.record, curve.to_frame()
    if as_json:
        echo_json(curve.to_json_dict())
        return
    if as_csv:
        echo_csv(df)
        return
    click.echo(f"specimen {c.id} (mix {c.mix_id}); Gmb {_fmt(c.gmb, 3)}, Gmm {_fmt(c.gmm, 3)}, C {_fmt(c.correction, 4)}")
    for f in c.flags:
        click.echo(f"  note: {f}")
    click.echo(f"{'N':>5} {'height mm':>10} {'Gmb_est':>8} {'%Gmm':>7} {'phi_mix':>8}")
    for g, h, e, p, phi in df[["gyration", "height_mm", "gmb_est", "pct_gmm", "phi_mix"]].itertuples(index=False):
        click.echo(f"{g:>5} {_fmt(h, 1):>10} {_fmt(e, 4):>8} {_fmt(p):>7} {_fmt(phi, 4):>8}")


def main() -> None:
    """The ``labtool`` console script."""
    cli(prog_name="labtool")


if __name__ == "__main__":
    main()
