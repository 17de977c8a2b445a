"""`labtool dem`: run, resume, list, show and import DEM runs of the gyratory scene
(docs/dem.md). A thin layer over labtool.dem.run and labtool.dem.store."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import click

from labtool.errors import LabtoolError
from labtool.output import echo_json

def _db_path(obj) -> Path:
    from labtool.store.db import resolve_db_path

    return resolve_db_path(obj.db)


def mix_coarse_fraction(conn, mix_id: str) -> tuple[tuple[tuple[float, float], ...], float]:
    """The coarse (> 2.36 mm) size groups of a stored mix as (dbar mm, mass fraction) and its
    coarse median d50c [mm]: the grains the rearrangement part needs (the finer matrix is the
    model's continuum part)."""
    from labtool.model.params import COARSE_LIMIT_MM
    from labtool.store.queries import load_mix

    mix = load_mix(conn, mix_id)
    if mix.gradation is None:
        raise LabtoolError(f"mix '{mix_id}' has no gradation; expected a mix design with a sieve analysis for --mix")
    pairs, d50c = coarse_fraction(mix.gradation.sieve_mm, mix.gradation.pct_passing)
    if not pairs:
        raise LabtoolError(f"mix '{mix_id}' has nothing coarser than {COARSE_LIMIT_MM} mm; expected a coarse fraction "
                           "to simulate (use --d-mm for a monodisperse scene)")
    return pairs, d50c


def coarse_fraction(sieve_mm, pct_passing) -> tuple[tuple[tuple[float, float], ...], float]:
    """The coarse (> 2.36 mm) size groups of a gradation as (dbar mm, mass fraction), empty
    when nothing is coarser, and its coarse median d50c [mm]."""
    from labtool.model.gradation import coarse_median_mm, size_groups
    from labtool.model.params import COARSE_LIMIT_MM

    groups = size_groups(sieve_mm, pct_passing)
    keep = (groups.lower_mm >= COARSE_LIMIT_MM - 1e-9) & (groups.psi > 0)
    if not keep.any():
        return (), float("nan")
    psi = groups.psi[keep] / groups.psi[keep].sum()
    pairs = tuple((float(d), float(p)) for d, p in zip(groups.dbar_mm[keep], psi))
    return pairs, float(coarse_median_mm(sieve_mm, pct_passing))


def _finish(obj, folder: Path, state, as_json: bool) -> None:
    from .run import remove_run_folder
    from .store import make_record, store_run

    record = make_record(state.name, state.settings, state.geometry, state.rows, engine=state.engine,
                         created_at=state.started_at, sessions=state.sessions, wall_s=state.wall_s)
    store_run(obj.conn, record, "run")
    remove_run_folder(folder)
    _print_run(record, as_json)
    layers = record["rows"][0]["height_mm"] / (1e3 * state.geometry["d_ref_m"])
    if layers < 4:
        click.echo(f"warning: the prepared sample is only {layers:.1f} grain diameters high: wall layers dominate "
                   "phi and no core is measured; use more --grains or a smaller --mould-diameters", err=True)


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
            click.echo(f"fit ({key}): {knight_free_line(f['knight_free'])}")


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
    from .engine import find_engine
    from .run import create_run, work_root
    from .scene import SceneSettings

    obj.command = "dem run"
    engine = find_engine()
    gradation, reference_d = None, None
    if mix_id is not None:
        gradation, reference_d = mix_coarse_fraction(obj.conn, mix_id)
    settings = SceneSettings(grains=grains, gyrations=gyrations, pressure_kpa=pressure_kpa, angle_deg=angle_deg,
                             d_mm=d_mm, spread=0.0 if mix_id else spread, mix=mix_id, mould_diameters=mould_diameters,
                             friction=friction, seed=seed, ranks=ranks, period_s=period_s, gradation_mm=gradation,
                             reference_d_mm=reference_d, scene=scene)
    try:
        settings.check()
    except ValueError as exc:
        raise click.UsageError(str(exc)) from exc
    name = name or (f"{mix_id or 'mono'}-{grains}g-{pressure_kpa:g}kPa-s{seed}" + ("-periodic" if scene == "periodic" else ""))
    from .run import ranks_problem
    from .store import _exists, run_name_problem

    if (bad := run_name_problem(name)) is not None:
        raise click.UsageError(f"--name {bad}")
    if (bad := ranks_problem(ranks)) is not None:
        raise click.UsageError(bad)

    if _exists(obj.conn, name):
        raise LabtoolError(f"DEM run '{name}' is already stored; expected a new --name")
    folder = create_run(work_root(_db_path(obj)), name, settings, engine)
    _advance_and_finish(obj, folder, engine, as_json)


def _advance_and_finish(obj, folder, engine, as_json):
    from .run import advance, progress_to_stderr

    try:
        state = advance(folder, engine, progress_to_stderr)
    except KeyboardInterrupt:
        click.echo(f"dem: interrupted; the run is kept in {folder}; continue with 'labtool dem resume {folder.name}'",
                   err=True)
        sys.exit(130)
    _finish(obj, folder, state, as_json)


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
    from .engine import find_engine
    from .run import STATE, run_folder, unfinished_folders, work_root

    obj.command = "dem resume"
    root = work_root(_db_path(obj))
    folder = run_folder(root, run)
    if not (folder / STATE).is_file():
        pending = [p.name for p in unfinished_folders(root)]
        raise LabtoolError(f"{folder}: no unfinished DEM run '{run}'; expected one of: {', '.join(pending) or 'none'}")
    _advance_and_finish(obj, folder, find_engine(), as_json)


@dem_group.command("list")
@click.option("--json", "as_json", is_flag=True)
@click.pass_obj
def list_cmd(obj, as_json):
    """Stored DEM runs (and unfinished ones waiting for 'dem resume').

    \b
    Example:
      labtool dem list --json
    """
    from labtool.errors import terminal_safe

    from .run import load_state, unfinished_folders, work_root
    from .store import load_run, run_ids

    runs = []
    for run_id in run_ids(obj.conn):
        try:
            rec = load_run(obj.conn, run_id)
        except LabtoolError as exc:  # stored by an earlier labtool that checked less: listed, not fatal
            runs.append({"run": run_id, "status": "invalid", "problem": exc.problems[0].message})
            continue
        g = rec["fit"].get("global") or {}
        runs.append({"run": run_id, "status": "stored", "source": rec["source"], "grains": rec["settings"]["grains"],
                     "gyrations": rec["settings"]["gyrations"], "pressure_kpa": rec["settings"]["pressure_kpa"],
                     "mix": rec["settings"]["mix"], "seed": rec["seed"], "ranks": rec["ranks"],
                     "wall_s": rec["wall_s"], "phi0": rec["phi"][0], "phi_final": rec["phi"][-1],
                     "dphi_final": g.get("dphi_final"), "c": (g.get("log") or {}).get("c"),
                     "escaped": rec["escaped"]})
    for folder in unfinished_folders(work_root(_db_path(obj))):
        try:
            st = load_state(folder)
        except LabtoolError as exc:
            runs.append({"run": folder.name, "status": "invalid", "problem": exc.problems[0].message})
            continue
        runs.append({"run": st.name, "status": "unfinished", "done_gyrations": max(st.done, 0),
                     "gyrations": st.settings["gyrations"], "grains": st.settings["grains"]})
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
    from .store import ROW_KEYS, load_run

    rec = load_run(obj.conn, run)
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
    from .store import import_run_files

    obj.command = "dem import"
    files = []
    for p in paths:
        files.extend(sorted(p.glob("*.json")) if p.is_dir() else [p])
    if not files:
        raise LabtoolError(f"{paths[0]}: no .json run files; expected files written by 'labtool dem show RUN --json'")
    ids = import_run_files(obj.conn, files)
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
    from labtool.errors import terminal_safe

    from .store import delete_run

    obj.command = "dem delete"
    kept = delete_run(obj.conn, run)
    n, whole = kept["row_count"], kept["row_count"] == len(kept["rows"])
    if as_json:
        echo_json({"deleted": run, "rows": n, "rows_kept": len(kept["rows"])})
    else:
        what = f"{n} rows" if whole else f"{n:,} rows, the first {len(kept['rows'])} of them"
        click.echo(terminal_safe(f"deleted DEM run {run} ({what} kept in the audit trail: labtool history {run} --json)"))
