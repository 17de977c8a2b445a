"""The labtool command line: a thin layer over the library functions.

Results go to stdout, progress and problems to stderr. Exit status 0 on success, 1 when
the input is bad or a command fails (one line per problem:
``FILE[:SHEET]:ROW[:COLUMN]: what is wrong; what was expected``), 2 on usage errors.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import traceback
from pathlib import Path

import click

from labtool import __version__
from labtool.errors import LabtoolError


class Context:
    def __init__(self, db: str | None):
        self.db = db
        self._conn = None

    @property
    def conn(self):
        if self._conn is None:
            from labtool.store.db import connect
            self._conn = connect(self.db)
        return self._conn


def _fmt(x, digits=2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}f}"


def _json_default(o):
    import numpy as np
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def echo_json(data) -> None:
    click.echo(json.dumps(data, indent=2, default=_json_default, allow_nan=False))


def _nan_to_none(values):
    return [None if (v is None or (isinstance(v, float) and math.isnan(v))) else v for v in values]


class LabtoolGroup(click.Group):
    """Turns LabtoolError into exit 1 with one line per problem, and any other failure into
    one line (set LABTOOL_DEBUG=1 for the traceback)."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except LabtoolError as exc:
            for line in exc.lines():
                click.echo(line, err=True)
            ctx.exit(1)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except Exception as exc:  # noqa: BLE001 - the user gets one line, not a traceback
            if os.environ.get("LABTOOL_DEBUG"):
                traceback.print_exc()
            click.echo(f"labtool: internal error: {type(exc).__name__}: {exc} (set LABTOOL_DEBUG=1 for details)", err=True)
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
    ctx.obj = Context(db)


@cli.command("import")
@click.argument("paths", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=True, path_type=Path))
@click.option("--dry-run", is_flag=True, help="Check everything and report what would be written; write nothing.")
@click.option("--replace", is_flag=True, help="Supersede stored records whose values changed (the old ones stay retrievable).")
@click.option("--json", "as_json", is_flag=True, help="Print the outcome as JSON.")
@click.option("--gmm-d2s", type=float, default=None, help="Acceptable range of two Rice results (default 0.014).")
@click.option("--gmb-d2s", type=float, default=None, help="Acceptable range of replicate Gmb (default 0.02).")
@click.pass_obj
def import_cmd(obj, paths, dry_run, replace, as_json, gmm_d2s, gmb_d2s):
    """Import SGC height logs, gravities, mix designs or run workbooks.

    All files of one command go in one transaction: on any problem nothing is written.
    A folder imports every file in it (sorted by name).

    \b
    Example:
      labtool import run.xlsx logs/*.csv
    """
    from labtool.importers import limits
    from labtool.store.imports import import_files, replicate_warnings

    from labtool.importers.tables import TEXT_EXTENSIONS, WORKBOOK_EXTENSIONS

    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and not q.name.startswith((".", "~$"))
                           and q.suffix.lower() in (WORKBOOK_EXTENSIONS | TEXT_EXTENSIONS) - {""})
            files.extend(found)
        else:
            files.append(p)
    outcomes = import_files(obj.conn, files, replace=replace, dry_run=dry_run)
    touched = {m for o in outcomes if o.added or o.replaced for m in o.mixes}
    flags = [] if dry_run else replicate_warnings(obj.conn, sorted(touched), gmm_d2s or limits.GMM_D2S, gmb_d2s or limits.GMB_D2S)
    if as_json:
        echo_json({"files": [o.to_json() for o in outcomes], "warnings": flags})
    else:
        for o in outcomes:
            added = ", ".join(f"{v} {k}" for k, v in o.added.items()) or "nothing new"
            extra = "".join(f"; replaced {v} {k}" for k, v in o.replaced.items())
            click.echo(f"{o.file}: {o.status} ({o.kind}): {added}{extra}")
    for o in outcomes:
        for w in o.warnings:
            click.echo(f"warning: {w}", err=True)
    for w in flags:
        click.echo(f"warning: {w}", err=True)


@cli.command("mixes")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def mixes_cmd(obj, as_json):
    """List the mixes in the store."""
    from labtool.store.queries import load_mix, mix_ids, specimen_rows

    rows = []
    for mix_id in mix_ids(obj.conn):
        m = load_mix(obj.conn, mix_id)
        rows.append({"id": m.id, "nmas_mm": m.nmas_mm, "pb_pct": m.pb_pct, "gsb": m.gsb, "gb": m.gb, "gmm": m.gmm,
                     "binder_grade": m.binder_grade, "binder_viscosity_pa_s": m.binder_viscosity_pa_s,
                     "binder_viscosity_defaulted": m.binder_viscosity_defaulted, "ndes": m.ndes,
                     "traffic_mesal": m.traffic_mesal, "r50_override_mm": m.r50_override_mm,
                     "sieves": len(m.gradation.sieve_mm) if m.gradation else 0,
                     "specimens": len(specimen_rows(obj.conn, m.id))})
    if as_json:
        echo_json(rows)
        return
    click.echo(f"{'mix':<12} {'NMAS mm':>8} {'Pb %':>6} {'Gmm':>7} {'Ndes':>5} {'eta_b Pa·s':>11} {'specimens':>9}")
    for r in rows:
        visc = _fmt(r["binder_viscosity_pa_s"]) + ("*" if r["binder_viscosity_defaulted"] else " ")
        click.echo(f"{r['id']:<12} {_fmt(r['nmas_mm'], 1):>8} {_fmt(r['pb_pct']):>6} {_fmt(r['gmm'], 3):>7} "
                   f"{r['ndes'] or '-':>5} {visc:>11} {r['specimens']:>9}")
    if any(r["binder_viscosity_defaulted"] for r in rows):
        click.echo("* binder viscosity defaulted to 0.28 Pa·s (Superpave compaction viscosity)")


def nini_for(ndes: int) -> int:
    """Nini from Ndes by log Nini = 0.45·log Ndes (reproduces the M 323 table)."""
    return round(10 ** (0.45 * math.log10(ndes)))


def _pct_at(curve, n: int | None) -> float | None:
    if n is None:
        return None
    hit = curve.gyration == n
    return float(curve.pct_gmm[hit][0]) if hit.any() and not math.isnan(curve.pct_gmm[hit][0]) else None


@cli.command("specimens")
@click.option("--mix", "mix_id", default=None, help="Only the specimens of this mix.")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def specimens_cmd(obj, mix_id, as_json):
    """List specimens with %Gmm at Nini, Ndes and the final gyration."""
    from labtool.store.queries import load_curve, load_mix, specimen_rows

    if mix_id is not None:
        load_mix(obj.conn, mix_id)  # clear error for an unknown mix
    rows = []
    ndes_of = {}
    for r in specimen_rows(obj.conn, mix_id):
        curve = load_curve(obj.conn, r["id"])
        if r["mix_id"] not in ndes_of:
            ndes_of[r["mix_id"]] = load_mix(obj.conn, r["mix_id"]).ndes
        ndes = ndes_of[r["mix_id"]] or r["gyration_target"]
        nini = nini_for(ndes) if ndes else None
        rows.append({"id": r["id"], "mix": r["mix_id"], "curve_kind": r["curve_kind"], "mass_g": r["mass_g"],
                     "diameter_mm": r["diameter_mm"], "gmb": r["gmb"], "gmm": curve.gmm, "correction": curve.correction,
                     "n_final": int(curve.gyration[-1]) if len(curve.gyration) else None,
                     "nini": nini, "ndes": ndes, "pct_gmm_nini": _pct_at(curve, nini),
                     "pct_gmm_ndes": _pct_at(curve, ndes),
                     "pct_gmm_final": _pct_at(curve, int(curve.gyration[-1])) if len(curve.gyration) else None,
                     "flags": list(curve.flags)})
    if as_json:
        echo_json(rows)
        return
    click.echo(f"{'specimen':<14} {'mix':<10} {'Nini':>4} {'%Gmm':>6} {'Ndes':>4} {'%Gmm':>6} {'Nfin':>4} {'%Gmm':>6}  C")
    for r in rows:
        click.echo(f"{r['id']:<14} {r['mix']:<10} {r['nini'] or '-':>4} {_fmt(r['pct_gmm_nini']):>6} "
                   f"{r['ndes'] or '-':>4} {_fmt(r['pct_gmm_ndes']):>6} {r['n_final'] or '-':>4} "
                   f"{_fmt(r['pct_gmm_final']):>6}  {_fmt(r['correction'], 4)}")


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
    from labtool.store.queries import load_curve

    c = load_curve(obj.conn, specimen)
    n = len(c.gyration)
    cols = {
        "gyration": [int(x) for x in c.gyration],
        "height_mm": _nan_to_none(list(c.height_mm)) if c.height_mm is not None else [None] * n,
        "gmb_est": _nan_to_none(list(c.gmb_est)) if c.gmb_est is not None else [None] * n,
        "pct_gmm": _nan_to_none(list(c.pct_gmm)),
        "phi_mix": _nan_to_none(list(c.phi_mix)),
    }
    if as_json:
        echo_json({"specimen": c.id, "mix": c.mix_id, "gmb": c.gmb, "gmm": c.gmm, "correction": c.correction,
                   "flags": list(c.flags), "rows": [dict(zip(cols, vals)) for vals in zip(*cols.values())]})
        return
    if as_csv:
        w = csv.writer(sys.stdout, lineterminator="\n")
        w.writerow(cols.keys())
        for vals in zip(*cols.values()):
            w.writerow(["" if v is None else (f"{v:.6g}" if isinstance(v, float) else v) for v in vals])
        return
    click.echo(f"specimen {c.id} (mix {c.mix_id}); Gmb {_fmt(c.gmb, 3)}, Gmm {_fmt(c.gmm, 3)}, C {_fmt(c.correction, 4)}")
    for f in c.flags:
        click.echo(f"  note: {f}")
    click.echo(f"{'N':>5} {'height mm':>10} {'Gmb_est':>8} {'%Gmm':>7} {'phi_mix':>8}")
    for g, h, e, p, phi in zip(*cols.values()):
        click.echo(f"{g:>5} {_fmt(h, 1):>10} {_fmt(e, 4):>8} {_fmt(p):>7} {_fmt(phi, 4):>8}")


def main() -> None:
    cli(prog_name="labtool")


if __name__ == "__main__":
    main()
