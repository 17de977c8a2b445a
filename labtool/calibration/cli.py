"""Click commands of the calibration layer: ``calibrate``, ``calibrations`` (``show``,
``activate``) and ``predict``. They are registered on the main group in labtool/cli.py;
each is a thin layer over the library functions the tests also call.
"""

from __future__ import annotations

import csv
import sys

import click

from labtool.errors import LabtoolError


def _echo_json(data) -> None:
    from labtool.cli import echo_json  # late: labtool.cli imports this module to register it
    echo_json(data)


def _progress_wanted(quiet: bool, as_json: bool) -> bool:
    return not (quiet or as_json) and sys.stderr.isatty()


@click.command("predict")
@click.argument("mix_id", metavar="MIX")
@click.option("--gyrations", type=click.IntRange(min=1), default=300, show_default=True,
              help="Predict N = 1..GYRATIONS.")
@click.option("--phi0", type=float, default=None,
              help="Volume fraction before the first gyration (default: the calibration's phi0 "
                   "relation, else DEFAULT_PHI0).")
@click.option("--option", "options", multiple=True, metavar="NAME=VALUE",
              help="Model option on top of the calibration (repeatable), e.g. tau_rp=26.3.")
@click.option("--calibration", "version", type=int, default=None,
              help="Use this stored calibration version instead of the active one.")
@click.option("--csv", "as_csv", is_flag=True, help="One CSV row per gyration on stdout.")
@click.option("--json", "as_json", is_flag=True, help="Inputs with sources, readings, warnings, curve.")
@click.pass_obj
def predict_cmd(obj, mix_id, gyrations, phi0, options, version, as_csv, as_json):
    """Predict a mix's compaction curve from its design with the active calibration.

    \b
    Example:
      labtool predict 3N50 --gyrations 160 --csv > 3N50-model.csv
      labtool predict 3N50 --option tau_rp=26.3 --phi0 0.80 --json
    """
    from .predict import predict_mix

    if as_csv and as_json:
        raise LabtoolError("predict: choose one of --csv and --json")
    mp = predict_mix(obj.conn, mix_id, gyrations, phi0=phi0, overrides=list(options),
                     calibration_version=version)
    if as_json:
        _echo_json(mp.to_json_dict())
        return
    if as_csv:
        w = csv.writer(sys.stdout, lineterminator="\n")
        for row in mp.csv_rows():
            w.writerow([f"{v:.8g}" if isinstance(v, float) else v for v in row])
    else:
        p = mp.prediction
        used = "model defaults (no calibration)" if mp.calibration_version is None else \
            f"calibration v{mp.calibration_version}"
        click.echo(f"mix {mix_id}: {used}; phi0 = {mp.phi0:.4f} ({mp.phi0_source}); "
                   f"tau_rp = {mp.tau_rp:.3g} ({p.inputs['tau_rp']['source']})")
        band = mp.band_low_pct_gmm is not None
        click.echo(f"{'N':>6} {'phi_vp':>8} {'dphi_rp':>8} {'xi':>6} {'%Gmm':>7}" + ("  95 % band" if band else ""))
        wanted = {1, 2, 5, 8, 10, 20, 50, 75, 100, 125, 160, 200, 300, 500, 1000, int(p.gyration[-1])}
        for k, n in enumerate(p.gyration):
            if int(n) in wanted:
                extra = f"  {mp.band_low_pct_gmm[k]:.2f}-{mp.band_high_pct_gmm[k]:.2f}" if band else ""
                click.echo(f"{int(n):>6} {p.phi_vp[k]:>8.4f} {p.dphi_rp[k]:>8.4f} {p.xi[k]:>6.3f} "
                           f"{p.pct_gmm[k]:>7.2f}{extra}")
    for w in mp.warnings:
        click.echo(f"warning: {w}", err=True)


@click.group("calibrations", invoke_without_command=True)
@click.option("--json", "as_json", is_flag=True)
@click.pass_context
def calibrations_cmd(ctx, as_json):
    """List the stored calibration versions (the active one is marked *).

    \b
    Example:
      labtool calibrations
      labtool calibrations show 2
      labtool calibrations activate 1
    """
    if ctx.invoked_subcommand is not None:
        return
    from .store import list_calibrations

    rows = list_calibrations(ctx.obj.conn)
    if as_json:
        _echo_json(rows)
        return
    if not rows:
        click.echo("no calibration yet: predictions use the model defaults (run 'labtool calibrate')")
        return
    click.echo(f"{'':1} {'version':>7} {'created (UTC)':<25} {'specimens':>9} {'mixes':>5} "
               f"{'RMSE %Gmm':>9} {'diagnostics':>11}")
    for r in rows:
        s = r["summary"]
        click.echo(f"{'*' if r['active'] else ' '} {r['version']:>7} {r['created_at']:<25} "
                   f"{s.get('n_specimens', 0):>9} {s.get('n_mixes', 0):>5} "
                   f"{s.get('rmse_pct_gmm') or float('nan'):>9.3f} {r['n_diagnostics']:>11}")


@calibrations_cmd.command("show")
@click.argument("version", type=int)
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def calibrations_show(obj, version, as_json):
    """Print one stored calibration: parameters, curves, specimens, diagnostics."""
    from .store import load_calibration

    cal = load_calibration(obj.conn, version)
    if as_json:
        _echo_json(cal.to_json_dict())
    else:
        click.echo(cal.report())


@calibrations_cmd.command("activate")
@click.argument("version", type=int)
@click.pass_obj
def calibrations_activate(obj, version):
    """Make VERSION the calibration that predictions and reports use."""
    from .store import activate

    activate(obj.conn, version)
    click.echo(f"calibration v{version} is now active")
