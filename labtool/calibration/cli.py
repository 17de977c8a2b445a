"""Click commands of the calibration layer: ``calibrate``, ``calibrations`` (``show``,
``activate``) and ``predict``. They are registered on the main group in labtool/cli.py;
each is a thin layer over a ``Store`` method (``predict``, ``calibrate``,
``cross_validate``, ``calibrations``, ``calibration``, ``activate_calibration``).
"""

from __future__ import annotations

import sys

import click

from labtool.errors import InvalidInput
from labtool.frames import records
from labtool.model.params import option_values
from labtool.output import echo_csv, echo_json


def _progress_wanted(quiet: bool, as_json: bool) -> bool:
    return not (quiet or as_json) and sys.stderr.isatty()


def _names(text: str | None) -> list[str] | None:
    """A comma-separated list option (``--free``, ``--pool``) as names; ``none`` is the empty list."""
    if text is None:
        return None
    names = [p.strip() for p in text.split(",") if p.strip()]
    return [] if names == ["none"] else names


def _options(command: str, assignments) -> dict:
    """``--option NAME=VALUE`` (repeatable) as the mapping the Store takes."""
    try:
        return option_values(assignments)
    except ValueError as exc:
        raise InvalidInput(f"{command}: {exc}") from None


@click.command("predict")
@click.argument("mix_id", metavar="[MIX]", required=False)
@click.option("--specimen", "specimen_id", default=None,
              help="Predict this measured specimen: its mix, and phi0 from its own first record (N = 0 if logged).")
@click.option("--gyrations", type=click.IntRange(1, 10_000), default=300, show_default=True,
              help="Predict N = 1..GYRATIONS.")
@click.option("--phi0", type=float, default=None,
              help="Volume fraction before the first gyration (default: the calibration's phi0 "
                   "relation, else DEFAULT_PHI0).")
@click.option("--option", "options", multiple=True, metavar="NAME=VALUE",
              help="Model option on top of the calibration (repeatable), e.g. tau_rp=26.3.")
@click.option("--calibration", "version", type=int, default=None,
              help="Use this stored calibration version instead of the active one.")
@click.option("--eq7-from-dem", "eq7_run", default=None, metavar="RUN",
              help="Eq. 7's A, B, tau from this stored DEM run instead of the paper's (or calibrated) values.")
@click.option("--csv", "as_csv", is_flag=True, help="One CSV row per gyration on stdout.")
@click.option("--json", "as_json", is_flag=True, help="Inputs with sources, readings, warnings, curve.")
@click.pass_obj
def predict_cmd(obj, mix_id, specimen_id, gyrations, phi0, options, version, eq7_run, as_csv, as_json):
    """Predict a mix's compaction curve from its design with the active calibration.

    \b
    Example:
      labtool predict 3N50 --gyrations 160 --csv > 3N50-model.csv
      labtool predict 3N50 --option tau_rp=26.3 --phi0 0.80 --json
      labtool predict --specimen 3N50-1 --gyrations 100 --csv
      labtool predict 3N50 --eq7-from-dem sweep-700g-600kPa-s1
    """
    if as_csv and as_json:
        raise InvalidInput("predict: choose one of --csv and --json")
    if specimen_id is not None and phi0 is not None:
        raise click.UsageError("--specimen takes phi0 from the specimen; give --phi0 without --specimen")
    if specimen_id is None and mix_id is None:
        raise click.UsageError("give a MIX, or --specimen ID")
    result = obj.store.predict(mix_id, gyrations, phi0, specimen=specimen_id, options=_options("predict", options),
                               calibration=version, eq7_from_dem=eq7_run)
    mp, mix_id, eq7_source = result.prediction, result.mix, result.eq7_source
    if as_json:
        echo_json(result.to_json_dict())
        return
    if as_csv:
        # the columns of the model's CSV (the mix is named on the command line)
        echo_csv(result.to_frame().drop(columns="mix"))
    else:
        p = mp.prediction
        used = "model defaults (no calibration)" if mp.calibration_version is None else \
            f"calibration v{mp.calibration_version}"
        span = "" if mp.phi0_interval is None else \
            f", 95 % for a new mix {mp.phi0_interval[0]:.3f}-{mp.phi0_interval[1]:.3f}"
        click.echo(f"mix {mix_id}: {used}; phi0 = {mp.phi0:.4f} ({mp.phi0_source}{span}); "
                   f"tau_rp = {mp.tau_rp:.3g} ({p.inputs['tau_rp']['source']})")
        if eq7_source is not None:
            click.echo(result.eq7_label())
        band = mp.band_low_pct_gmm is not None
        terminal = p.progress is not None
        if terminal:
            click.echo(f"terminal density {100 * p.inputs['phi_terminal']['value']:.2f} %Gmm "
                       f"({p.inputs['phi_terminal']['source']}); P = share of the way from phi0 to it")
            click.echo(f"{'N':>6} {'P':>7} {'%Gmm':>7}" + ("  95 % band" if band else ""))
        else:
            click.echo(f"{'N':>6} {'phi_vp':>8} {'dphi_rp':>8} {'xi':>6} {'%Gmm':>7}" + ("  95 % band" if band else ""))
        wanted = {1, 2, 5, 8, 10, 20, 50, 75, 100, 125, 160, 200, 300, 500, 1000, int(p.gyration[-1])}
        for k, n in enumerate(p.gyration):
            if int(n) in wanted:
                extra = f"  {mp.band_low_pct_gmm[k]:.2f}-{mp.band_high_pct_gmm[k]:.2f}" if band else ""
                terms = (f"{p.progress[k]:>7.4f}" if terminal else
                         f"{p.phi_vp[k]:>8.4f} {p.dphi_rp[k]:>8.4f} {p.xi[k]:>6.3f}")
                click.echo(f"{int(n):>6} {terms} {p.pct_gmm[k]:>7.2f}{extra}")
    for w in mp.warnings:
        click.echo(f"warning: {w}", err=True)
    if mp.extrapolation is not None:
        click.echo(f"warning: mix {mix_id}: an extrapolation, not a validated prediction: {mp.extrapolation}", err=True)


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
    rows = records(ctx.obj.store.calibrations())
    if as_json:  # the full records: settings and summary included
        echo_json(rows)
        return
    if not rows:
        click.echo("no calibration yet: predictions use the model defaults (run 'labtool calibrate')")
        return
    click.echo(f"{'':1} {'version':>7} {'created (UTC)':<25} {'specimens':>9} {'mixes':>5} "
               f"{'RMSE %Gmm':>9} {'diagnostics':>11}")
    for r in rows:
        click.echo(f"{'*' if r['active'] else ' '} {r['version']:>7} {r['created_at']:<25} "
                   f"{r['n_specimens']:>9} {r['n_mixes']:>5} "
                   f"{r['rmse_pct_gmm'] if r['rmse_pct_gmm'] is not None else float('nan'):>9.3f} "
                   f"{r['n_diagnostics']:>11}")


@calibrations_cmd.command("show")
@click.argument("version", type=int)
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def calibrations_show(obj, version, as_json):
    """Print one stored calibration: parameters, curves, specimens, diagnostics.

    \b
    Example:
      labtool calibrations show 2 --json
    """
    cal = obj.store.calibration(version)
    if as_json:
        echo_json(cal.to_json_dict())
    else:
        click.echo(cal.report())


@calibrations_cmd.command("activate")
@click.argument("version", type=int)
@click.pass_obj
def calibrations_activate(obj, version):
    """Make VERSION the calibration that predictions and reports use.

    \b
    Example:
      labtool calibrations activate 1
    """
    obj.store.activate_calibration(version)
    click.echo(f"calibration v{version} is now active")


@click.command("calibrate")
@click.option("--mix", "mix_ids", multiple=True, metavar="ID", help="Only these mixes (repeatable).")
@click.option("--free", "free", default=None, metavar="LIST",
              help="Per-specimen parameters to fit: tau_rp (always), phi0 (default only when a "
                   "specimen has no N = 0 reading), eta_scale. Comma-separated.")
@click.option("--curve", type=click.Choice(["parabola", "line"]), default="parabola", show_default=True,
              help="Form of ln tau_rp(r50) across mixes (falls back to fewer coefficients "
                   "when there are too few mixes).")
@click.option("--pool", "pool", default=None, metavar="LIST",
              help="Parameters fitted across all specimens: any of eta_scale,rp_a,rp_b,rp_tau, or "
                   "'none' to keep the model's (default eta_scale,rp_a, docs/calibration.md: why these; "
                   "eta_scale with --eq7-from-dem).")
@click.option("--eq7-from-dem", "eq7_run", default=None, metavar="RUN",
              help="Eq. 7's A, B, tau from this stored DEM run (held, not pooled, unless --pool says so).")
@click.option("--phi0-basis", type=click.Choice(["packing_index", "r50_mm", "fam_fraction"]),
              default="packing_index", show_default=True,
              help="x of the phi0 relation used for unmeasured mixes.")
@click.option("--option", "options", multiple=True, metavar="NAME=VALUE", help="Model reading (repeatable).")
@click.option("--include-plateau", is_flag=True,
              help="Keep plateau curves (flat near 100 %Gmm) in the pooled fit and curves.")
@click.option("--cross-validate", "cross", is_flag=True,
              help="Only the held-out skill table (model vs log-linear vs mean-curve baselines); "
                   "stores nothing. Every stored calibration carries the same table.")
@click.option("--activate-anyway", is_flag=True,
              help="Make the new version active even when the guards object (non-physical "
                   "relations, or held-out error worse than the mean-curve baseline).")
@click.option("--dry-run", is_flag=True, help="Fit and report; store nothing.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def calibrate_cmd(obj, mix_ids, free, curve, pool, eq7_run, phi0_basis, options, include_plateau, cross,
                  activate_anyway, dry_run, quiet, as_json):
    """Calibrate the model on the measured specimens and store a new version.

    Per specimen tau_rp (and optional free parameters); across specimens ln tau_rp(r50)
    with mixes as groups, the pooled eta_scale and Eq. 7 A, and the phi0 relation. Each
    version stores its held-out skill; it becomes active unless its relations are
    non-physical or its held-out error is worse than the mean-curve baseline (then it is
    stored and the reason printed; --activate-anyway overrides). A rerun on unchanged data
    stores nothing new.

    \b
    Example:
      labtool calibrate
      labtool calibrate --mix 3N30 --mix 3N50 --curve line --dry-run
      labtool calibrate --cross-validate --json
      labtool calibrate --eq7-from-dem sweep-700g-600kPa-s1
    """
    fit = dict(free=_names(free) or (), curve=curve, pool=_names(pool),
               phi0_basis=phi0_basis, options=_options("calibrate", options), include_plateau=include_plateau,
               eq7_from_dem=eq7_run)
    show = _progress_wanted(quiet, as_json)
    if cross:
        n_mixes = (len(mix_ids) or len(obj.store.mixes())) if show else 0  # the bar's length only
        with click.progressbar(length=n_mixes, label="leave-one-mix-out", file=sys.stderr) if show \
                else _NoBar() as bar:
            cv = obj.store.cross_validate(mix_ids, progress=lambda k: bar.update(1), **fit)
        if as_json:
            echo_json(cv.to_json_dict())
        else:
            click.echo(cv.report())
        return
    with click.progressbar(length=1000, label="calibrating", file=sys.stderr) if show else _NoBar() as bar:
        result = obj.store.calibrate(mix_ids, dry_run=dry_run, activate_anyway=activate_anyway,
                                     progress=lambda k: bar.update(1) if k < 1000 else None, **fit)
    run, eq7_source = result.run, result.eq7_source
    if as_json:
        echo_json(result.to_json_dict())
        return
    cal = run.calibration
    state = "active" if run.activated else "NOT activated"
    if dry_run:
        click.echo("dry run: nothing stored")
    elif run.unchanged_from is not None:
        click.echo(f"unchanged: same specimens, settings and parameters as v{run.unchanged_from} "
                   f"(nothing new stored; {state})")
    else:
        click.echo(f"stored calibration v{cal.version} ({state})")
    for why in run.not_activated:
        click.echo(f"not activated: {why} (use --activate-anyway to activate it)", err=True)
    if eq7_source is not None:
        click.echo(result.eq7_label())
    click.echo(cal.report())


class _NoBar:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n):
        pass
