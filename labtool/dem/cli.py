"""`labtool dem`: run, resume, list, show, import and delete DEM runs of the gyratory scene
(docs/dem.md). A thin layer over the Store's DEM methods (``run_dem``, ``resume_dem``,
``dem_runs``, ``dem_run``, ``import_dem_runs``, ``delete_dem_run``)."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import click

from labtool.errors import terminal_safe
from labtool.output import echo_json

from .run import Interrupted, default_run_name, new_run_problem, new_settings, progress_to_stderr, thin_sample_warning
from .store import ROW_KEYS


def _say_finished(record: dict, as_json: bool) -> None:
    _print_run(record, as_json)
    if (warning := thin_sample_warning(record)) is not None:
        click.echo(f"warning: {warning}", err=True)


def _print_run(record: dict, as_json: bool) -> None:
    if as_json:
        echo_json(record)
        return
    s = record["settings"]
    click.echo(f"DEM run {record['run']}: {s.get('scene', 'mould')} scene, {s['grains']} grains, {s['gyrations']} gyrations at {s['pressure_kpa']:g} kPa, "
               f"{s['angle_deg']:g} deg, seed {s['seed']}, {s['ranks']} rank(s); {record['engine']}; "
               f"wall {record['wall_s']:.1f} s")
    click.echo(f"{'N':>4} {'phi':>8} {'phi_core':>9} {'height mm':>10} {'escaped':>8}")
    for r in record["rows"]:
        core = "-" if r["phi_core"] is None else f"{r['phi_core']:.4f}"
        click.echo(f"{r['gyration']:>4} {r['phi']:>8.4f} {core:>9} {r['height_mm']:>10.3f} {r['escaped']:>8}")
    for key in ("global", "core"):
        f = record["fit"].get(key)
        if not f:
            continue
        lg, kn = f["log"], f["knight"]
        click.echo(f"fit ({key}): dphi {f['dphi_final']:.4f}; log form c {lg['c']:.5f}, tau {lg['tau']:.4g} "
                   f"(rmse {lg['rmse']:.1e}); Eq. 7 A {kn['a']:g} fixed: B {kn['b']:.4g}, tau {kn['tau']:.4g} "
                   f"(rmse {kn['rmse']:.1e}, {kn['status']})")
        if f.get("knight_free"):
            kf = f["knight_free"]
            click.echo(f"fit ({key}): {knight_free_line(kf)}")
            if key == "global" and kf["identifiable"]:  # Eq. 7 as this run identifies it, for calibrate
                click.echo(f"  calibrate with it: labtool calibrate --option rp_a={kf['a']:.4g} "
                           f"--option rp_b={kf['b']:.4g} --option rp_tau={kf['tau']:.4g}")


def knight_free_line(kf: dict) -> str:
    """One line of the free Knight fit with its 95 % intervals."""
    def span(key, fmt):
        ci = kf[f"{key}_ci"]
        return "at its bound" if key in kf.get("at_bound", []) else "-" if ci is None else \
            f"[{ci[0]:{fmt}}, {ci[1]:{fmt}}]"

    hw = "" if kf["a_half_width_rel"] is None else f" (±{kf['a_half_width_rel']:.0%})"
    corr = "-" if kf["corr_ab"] is None else f"{kf['corr_ab']:+.3f}"
    held = f"; held at a bound: {', '.join(kf['at_bound'])}" if kf.get("at_bound") else ""
    return (f"Eq. 7 free: A {kf['a']:.4f} {span('a', '.4f')}{hw}, B {kf['b']:.4g} {span('b', '.3g')}, "
            f"tau {kf['tau']:.4g} {span('tau', '.3g')}, corr(A, B) {corr}; A "
            f"{'identified' if kf['identifiable'] else 'not identified'} (95 % half-width <= 30 %){held}")


@click.group("dem")
def dem_group():
    """DEM of the gyratory compactor with LAMMPS: rearrangement of the coarse grains (Eq. 7).

    \b
    Example:
      labtool dem run --grains 300 --gyrations 2 --seed 1
      labtool dem list
      labtool dem import sample_data/dem
    """


@dem_group.command("run")
@click.option("--grains", type=click.IntRange(min=20), default=700, show_default=True, help="Number of grains (at most 10000).")
@click.option("--gyrations", type=click.IntRange(min=1), default=20, show_default=True)
@click.option("--pressure-kpa", type=float, default=600.0, show_default=True, help="Dead load on the top plate.")
@click.option("--angle-deg", type=float, default=1.25, show_default=True, help="Mould tilt.")
@click.option("--mix", "mix_id", default=None, help="Grains from the coarse (> 2.36 mm) fraction of this stored mix.")
@click.option("--d-mm", type=float, default=2.0, show_default=True,
              help="Grain diameter (with --mix: the scene's volume-mean diameter the coarse fraction is scaled to).")
@click.option("--spread", type=float, default=0.2, show_default=True, help="Diameters uniform in [d(1-F), d(1+F)].")
@click.option("--mould-diameters", type=float, default=10.0, show_default=True, help="Mould inner diameter in grain diameters.")
@click.option("--friction", type=float, default=0.5, show_default=True, help="Coulomb friction of every contact.")
@click.option("--seed", type=int, default=1, show_default=True, help="Random seed, 0 to 4294967295.")
@click.option("--ranks", type=click.IntRange(min=1, max=64), default=1, show_default=True,
              help="MPI ranks, at most the machine's cores (the same seed and rank count reproduce a run exactly).")
@click.option("--period-s", type=float, default=0.02, show_default=True, help="Simulated time of one gyration [s], 0.001 to 2.")
@click.option("--scene", type=click.Choice(["mould", "periodic"]), default="mould", show_default=True,
              help="mould: the gyrating particle mould; periodic: a laterally periodic cell of the same cross-section "
                   "between rough plates, sheared by the gyration angle (no side wall).")
@click.option("--name", default=None, help="Run id (default: from the settings).")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def run_cmd(obj, grains, gyrations, pressure_kpa, angle_deg, mix_id, d_mm, spread, mould_diameters, friction, seed,
            ranks, period_s, scene, name, as_json):
    """Generate, prepare under load, gyrate and store one DEM run; progress on stderr.

    Ctrl-C or kill leaves a resumable run ('labtool dem resume NAME'), never a half-stored one.

    \b
    Example:
      labtool dem run --grains 300 --gyrations 2 --seed 1 --json
      labtool dem run --mix 3N50 --grains 700 --pressure-kpa 600 --name 3N50-a
    """
    obj.command = "dem run"
    options = dict(grains=grains, gyrations=gyrations, pressure_kpa=pressure_kpa, angle_deg=angle_deg, mix=mix_id,
                   d_mm=d_mm, spread=spread, mould_diameters=mould_diameters, friction=friction, seed=seed,
                   ranks=ranks, period_s=period_s, scene=scene)
    settings = new_settings(**options)  # the options alone: a bad one is a usage error
    if (bad := new_run_problem(settings, name or default_run_name(settings))) is not None:
        raise click.UsageError(bad)
    with _interrupt_message():
        record = obj.store.run_dem(name=name, progress=progress_to_stderr, **options)
    _say_finished(record, as_json)


class _interrupt_message:
    """Ctrl-C or SIGTERM during a run: say where the run is kept and how to continue; exit 130."""

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, Interrupted):
            click.echo(f"dem: interrupted; the run is kept in {exc.folder}; continue with "
                       f"'labtool dem resume {exc.folder.name}'", err=True)
            sys.exit(130)
        return False


@dem_group.command("resume")
@click.argument("run")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def resume_cmd(obj, run, as_json):
    """Continue an interrupted run from its last whole gyration (LAMMPS restart file).

    \b
    Example:
      labtool dem resume mono-700g-600kPa-s1
    """
    obj.command = "dem resume"
    with _interrupt_message():
        record = obj.store.resume_dem(run, progress=progress_to_stderr)
    _say_finished(record, as_json)


@dem_group.command("list")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def list_cmd(obj, as_json):
    """Stored DEM runs (and unfinished ones waiting for 'dem resume').

    \b
    Example:
      labtool dem list --json
    """
    runs = obj.store.dem_runs()
    if as_json:
        echo_json(runs)
        return
    click.echo(f"{'run':<28} {'status':<10} {'grains':>6} {'N':>4} {'P kPa':>6} {'phi0':>7} {'phi(G)':>7} {'c':>8} {'wall s':>8}")
    for r in runs:
        name = terminal_safe(r["run"])
        if r["status"] == "stored":
            click.echo(f"{name:<28} {r['status']:<10} {r['grains']:>6} {r['gyrations']:>4} {r['pressure_kpa']:>6g} "
                       f"{r['phi0']:>7.4f} {r['phi_final']:>7.4f} {r['c'] if r['c'] is None else format(r['c'], '.5f'):>8} "
                       f"{r['wall_s']:>8.0f}")
        elif r["status"] == "unfinished":
            click.echo(f"{name:<28} {r['status']:<10} {r['grains']:>6} {r['done_gyrations']:>2}/{r['gyrations']:<2}"
                       "  (labtool dem resume)")
        else:
            click.echo(f"{name:<28} {r['status']:<10} {terminal_safe(r['problem'])[:200]}")


@dem_group.command("show")
@click.argument("run")
@click.option("--csv", "as_csv", is_flag=True, help="gyration,phi,phi_core,height_mm,escaped,wall_s,cpu_s on stdout.")
@click.option("--json", "as_json", is_flag=True, help="The whole run (the file format 'dem import' reads).")
@click.pass_obj
def show_cmd(obj, run, as_csv, as_json):
    """One stored run: settings, phi(N) and the Eq. 7 fits.

    \b
    Example:
      labtool dem show mono-300g-600kPa-s1 --csv
      labtool dem show mono-700g-600kPa-s1 --json > run.json
    """
    rec = obj.store.dem_run(run)
    if as_csv:
        keys = ROW_KEYS + ("cpu_s",)
        w = csv.writer(sys.stdout, lineterminator="\n")
        w.writerow(keys)
        for r in rec["rows"]:
            w.writerow(["" if r.get(k) is None else (f"{r[k]:.8g}" if isinstance(r[k], float) else r[k]) for k in keys])
        return
    _print_run(rec, as_json)


@dem_group.command("import")
@click.argument("paths", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def import_cmd(obj, paths, as_json):
    """Import DEM run files (e.g. the shipped sweep in sample_data/dem/), all or nothing.

    \b
    Example:
      labtool dem import sample_data/dem
    """
    obj.command = "dem import"
    ids = obj.store.import_dem_runs(paths)
    if as_json:
        echo_json({"imported": ids})
    else:
        click.echo(f"imported {len(ids)} DEM run(s): {', '.join(ids)}")


@dem_group.command("delete")
@click.argument("run")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def delete_cmd(obj, run, as_json):
    """Remove a stored run (e.g. one that 'dem list' shows as invalid). The run is kept whole
    in the audit trail ('labtool history RUN --json').

    \b
    Example:
      labtool dem delete mono-300g-600kPa-s1
    """
    obj.command = "dem delete"
    kept = obj.store.delete_dem_run(run)
    n, whole = kept["row_count"], kept["row_count"] == len(kept["rows"])
    if as_json:
        echo_json({"deleted": run, "rows": n, "rows_kept": len(kept["rows"])})
    else:
        what = f"{n} rows" if whole else f"{n:,} rows, the first {len(kept['rows'])} of them"
        click.echo(terminal_safe(f"deleted DEM run {run} ({what} kept in the audit trail: labtool history {run} --json)"))
