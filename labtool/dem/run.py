"""Run a DEM scene with LAMMPS, gyration by gyration, resumably (docs/dem.md).

A run lives in a work folder (``<store>.dem/NAME/``) until it has finished: the scene, the
input script, the LAMMPS restart files of the last two whole gyrations, and ``state.json``
with the settings and phi(N) so far (written atomically after each gyration). Interrupting
(Ctrl-C, SIGTERM, a killed process) leaves that folder; ``resume`` continues from the last
restart. Only a finished run is stored, in one transaction, and then its folder is removed.
"""

from __future__ import annotations

import ctypes
import fcntl
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from labtool.errors import InvalidInput, LabtoolError, NotFound, StoreError
from labtool.model.gradation import coarse_median_mm, size_groups
from labtool.model.params import COARSE_LIMIT_MM
from labtool.store.queries import load_mix

from .analysis import read_dump, snapshot
from .engine import Engine
from .scene import SceneSettings, build, input_script
from .store import (MAX_RUN_FILE_BYTES, load_run, make_record, normal_rows, run_ids, run_name_problem, run_problems,
                    store_run)

STATE = "state.json"
_STATE_KEYS = ("name", "settings", "geometry", "engine", "started_at", "centre_z_m", "wall_s", "cpu_s", "sessions", "rows")
_LINE = re.compile(r"^LABTOOL_(GYRATION|CENTRE|PREPARED) (\S+)(?: (\S+))?")


@dataclass
class RunState:
    name: str
    settings: dict
    geometry: dict
    engine: str
    started_at: str
    centre_z_m: float | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0
    sessions: int = 0
    rows: list | None = None

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in _STATE_KEYS}

    @property
    def done(self) -> int:
        """Gyrations finished (-1: not even prepared)."""
        return self.rows[-1]["gyration"] if self.rows else -1

    @property
    def complete(self) -> bool:
        return self.done >= self.settings["gyrations"]


def work_root(db_path: Path) -> Path:
    """Folder of unfinished runs beside the store."""
    return Path(str(db_path) + ".dem")


def run_folder(root: Path, name: str) -> Path:
    """The work folder of run ``name`` under ``root`` (``<store>.dem``): the one place a run
    folder's path is made, and checked again before a folder is locked or removed. The name
    must be a run name (store.run_name_problem: no '..', no '/', no absolute path) and the
    folder, if it exists, a real folder, not a symbolic link to somewhere else."""
    if (bad := run_name_problem(name)) is not None:
        raise InvalidInput(f"DEM run {bad}")
    folder = Path(root) / name
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise InvalidInput(f"{folder}: is a symbolic link; expected a run folder made by 'labtool dem run'"
                           if folder.is_symlink() else f"{folder}: is not a folder; expected a run folder made by "
                           "'labtool dem run'")
    return folder


def unfinished_folders(root: Path) -> list[Path]:
    """The run folders under ``root`` that hold a state.json, by name (other entries are not
    runs and are left alone)."""
    if not Path(root).is_dir():
        return []
    return sorted(p for p in Path(root).iterdir() if run_name_problem(p.name) is None and not p.is_symlink()
                  and p.is_dir() and (p / STATE).is_file())


def remove_run_folder(folder: Path) -> None:
    """Remove a finished run's work folder (and nothing outside it)."""
    shutil.rmtree(run_folder(folder.parent, folder.name), ignore_errors=True)


def available_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def ranks_problem(ranks: int) -> str | None:
    """More MPI ranks than cores make the ranks wait for each other (docs/dem.md)."""
    cores = available_cores()
    if ranks > cores:
        return (f"--ranks {ranks}: this machine has {cores} cores; expected at most {cores} ranks (oversubscribed "
                "MPI ranks busy-wait for each other and run far slower than one rank)")
    return None


def load_state(folder: Path) -> RunState:
    """A run's state.json, checked as data (store.run_problems): every value it holds is typed
    and in range, its geometry is the one its settings derive, and its name is the folder's.
    A state that fails is refused naming the key; it never reaches the LAMMPS input or the store."""
    path = folder / STATE
    try:
        if path.stat().st_size > MAX_RUN_FILE_BYTES:
            raise ValueError(f"larger than {MAX_RUN_FILE_BYTES:,} bytes")
        data = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError) as exc:
        raise InvalidInput(f"{path}: cannot read the run's state ({exc}); expected a run folder "
                           "made by 'labtool dem run'") from None
    if not isinstance(data, dict) or set(data) != set(_STATE_KEYS):
        raise InvalidInput(f"{path}: expected the keys {', '.join(_STATE_KEYS)} (a run folder made by 'labtool dem run')")
    problems = run_problems(data, id_key="name", time_key="started_at", complete=False)
    if not problems and data["name"] != folder.name:
        problems.append(f"key 'name' {data['name']!r}: expected the folder's name {folder.name!r}")
    for key in ("centre_z_m", "cpu_s"):
        v = data[key]
        if not (v is None and key == "centre_z_m") and (isinstance(v, bool) or not isinstance(v, (int, float))
                                                         or not math.isfinite(v) or not 0 <= v < 1e9):
            problems.append(f"key '{key}' {str(v)[:40]!r}: expected a finite number >= 0")
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InvalidInput(f"{path}: {problems[0]}{more}; expected the state of a run made by 'labtool dem run' "
                           "(it was changed outside labtool; start the run again under a new name)")
    data["settings"] = SceneSettings.checked(data["settings"]).to_dict()
    data["rows"] = normal_rows(data["rows"])
    return RunState(**data)


def _save_state(folder: Path, state: RunState) -> None:
    tmp = folder / (STATE + ".tmp")
    tmp.write_text(json.dumps(state.to_dict(), indent=1))
    os.replace(tmp, folder / STATE)


def create_run(root: Path, name: str, settings: SceneSettings, engine: Engine) -> Path:
    """A new run folder with its scene; refuses a name that is already in progress, and more
    MPI ranks than this machine has cores."""
    folder = run_folder(root, name)
    if (bad := ranks_problem(settings.ranks)) is not None:
        raise InvalidInput(bad)
    if folder.exists():
        raise InvalidInput(f"{folder}: a run named '{name}' is already in progress; expected a new --name, "
                           f"or 'labtool dem resume {name}'")
    geo, data = build(settings)
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".{name}.{os.getpid()}.new"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    (tmp / "scene.data").write_text(data)
    state = RunState(name=name, settings=settings.to_dict(), geometry=geo.__dict__.copy(), engine=engine.version(),
                     started_at=datetime.now(timezone.utc).isoformat(timespec="seconds"), rows=[])
    _save_state(tmp, state)
    os.replace(tmp, folder)
    return folder


def _cpu_seconds(pid: int) -> float | None:
    """CPU time (user + system) used so far by process ``pid`` [s]; None where /proc is
    missing. Unlike wall time it does not depend on what else the machine runs."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _die_with_parent() -> None:  # runs in the child before exec: LAMMPS ends if labtool is killed
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class _Terminated(Exception):
    pass


def advance(folder: Path, engine: Engine, progress: Callable[[str], None] = lambda s: None,
            keep_dumps: bool = False) -> RunState:
    """Run (or resume) the scene in ``folder`` until all gyrations are done. Each finished
    gyration is recorded in state.json before the next one is reported. Raises
    KeyboardInterrupt on Ctrl-C or SIGTERM after LAMMPS has stopped (the folder stays resumable).
    One process at a time: a second one on the same folder is refused. ``keep_dumps`` keeps
    each gyration's grain dump (``grains_k.dump``) for a bench to look at."""
    folder = run_folder(folder.parent, folder.name)
    if not (folder / STATE).is_file():
        raise NotFound(f"{folder}: no unfinished DEM run '{folder.name}' (no {STATE}); expected a run folder made "
                           "by 'labtool dem run'")
    link = next((p for p in folder.iterdir() if p.is_symlink()), None)
    if link is not None:  # labtool and LAMMPS write these names: a link would send the writes elsewhere
        raise InvalidInput(f"{link}: is a symbolic link; expected a run folder holding only the files labtool wrote")
    lock = open(folder / "lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        raise StoreError(f"{folder}: run '{folder.name}' is being advanced by another labtool process; "
                           "expected it to finish (or that process to be stopped) first") from None
    try:
        return _advance_locked(folder, engine, progress, keep_dumps)
    finally:
        lock.close()


def _advance_locked(folder: Path, engine: Engine, progress: Callable[[str], None], keep_dumps: bool) -> RunState:
    from .scene import Geometry

    state = load_state(folder)
    settings = SceneSettings.from_dict(state.settings)
    geo = Geometry(**state.geometry)
    if state.complete:
        return state
    if (bad := ranks_problem(settings.ranks)) is not None:
        progress(f"warning: {bad}")
    restart = None
    if state.done >= 0:
        restart = f"gyration_{state.done}.restart"
        if not (folder / restart).exists():
            raise InvalidInput(f"{folder / restart}: the restart file of gyration {state.done} is missing; "
                               "expected it beside state.json (the run cannot be resumed; start it again)")
    script = input_script(settings, geo, str(engine.plugin()), start_gyration=max(state.done, 0),
                          restart_file=restart, centre_z_m=state.centre_z_m)
    (folder / "scene.in").write_text(script)
    state.sessions += 1
    _save_state(folder, state)
    base_wall, base_cpu = state.wall_s, state.cpu_s
    t0 = time.monotonic()
    old_term = signal.getsignal(signal.SIGTERM)

    def on_term(signum, frame):
        raise _Terminated()

    signal.signal(signal.SIGTERM, on_term)
    proc = subprocess.Popen(engine.command(settings.ranks) + ["-in", "scene.in", "-log", "lammps.log", "-nocite"],
                            cwd=folder, env=engine.environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, bufsize=1, preexec_fn=_die_with_parent)
    tail: list[str] = []
    assert proc.stdout is not None and state.rows is not None  # a pipe; a started run has its rows list
    try:
        for line in proc.stdout:
            tail = (tail + [line.rstrip()])[-15:]
            m = _LINE.match(line)
            if not m:
                continue
            kind, value, extra = m.groups()
            if kind == "CENTRE":
                state.centre_z_m = float(value)
            elif kind == "GYRATION":
                k, plate_z = int(value), float(extra)
                assert state.centre_z_m is not None  # the scene prints CENTRE before its first gyration
                alpha = math.radians(settings.angle_deg) if k > 0 else 0.0
                snap = snapshot(read_dump(folder / f"grains_{k}.dump"), plate_z, geo.r_in_m, geo.d_ref_m, alpha,
                                state.centre_z_m, geo.wall_d_m, periodic=settings.scene == "periodic")
                state.wall_s = base_wall + (time.monotonic() - t0)
                cpu = _cpu_seconds(proc.pid) if settings.ranks == 1 else None  # mpiexec: not its ranks
                if cpu is not None:
                    state.cpu_s = base_cpu + cpu
                state.rows.append({"gyration": k, "phi": snap.phi, "phi_core": snap.phi_core,
                                   "height_mm": snap.height_mm, "escaped": snap.escaped,
                                   "wall_s": round(state.wall_s, 3),
                                   "cpu_s": None if cpu is None else round(state.cpu_s, 3)})
                _save_state(folder, state)
                if not keep_dumps:
                    (folder / f"grains_{k}.dump").unlink(missing_ok=True)
                (folder / f"gyration_{k - 2}.restart").unlink(missing_ok=True)
                core = "-" if snap.phi_core is None else f"{snap.phi_core:.4f}"
                progress(f"dem {state.name}: gyration {k}/{settings.gyrations}  phi {snap.phi:.4f}  core {core}  "
                         f"escaped {snap.escaped}  {state.wall_s:.1f} s")
        code = proc.wait()
    except (KeyboardInterrupt, _Terminated):
        _stop(proc)
        state.wall_s = base_wall + (time.monotonic() - t0) if not state.rows else state.wall_s
        _save_state(folder, state)
        raise KeyboardInterrupt from None
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if proc.poll() is None:
            _stop(proc)
    if code != 0 or not state.complete:
        detail = " | ".join(line for line in tail if line.strip())[-600:]
        raise LabtoolError(f"{folder / 'lammps.log'}: LAMMPS stopped (exit {code}) after gyration {state.done} of "
                           f"{settings.gyrations}: {detail}; the run stays resumable with 'labtool dem resume {state.name}'")
    return state


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def progress_to_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


class Interrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM: ``folder`` holds it, resumable with
    ``labtool dem resume`` (``Store.resume_dem``)."""

    def __init__(self, folder: Path):
        super().__init__(str(folder))
        self.folder = folder


def mix_coarse_fraction(conn, mix_id: str) -> tuple[tuple[tuple[float, float], ...], float]:
    """The coarse (> 2.36 mm) size groups of a stored mix as (dbar mm, mass fraction) and its
    coarse median d50c [mm]: the grains the rearrangement part needs (the finer matrix is the
    model's continuum part). The scene scales them to its own volume-mean diameter."""
    mix = load_mix(conn, mix_id)
    if mix.gradation is None:
        raise InvalidInput(f"mix '{mix_id}' has no gradation; expected a mix design with a sieve analysis for --mix")
    pairs, d50c = coarse_fraction(mix.gradation.sieve_mm, mix.gradation.pct_passing)
    if not pairs:
        raise InvalidInput(f"mix '{mix_id}' has nothing coarser than {COARSE_LIMIT_MM} mm; expected a coarse fraction "
                           "to simulate (use --d-mm for a monodisperse scene)")
    return pairs, d50c


def coarse_fraction(sieve_mm, pct_passing) -> tuple[tuple[tuple[float, float], ...], float]:
    """The coarse (> 2.36 mm) size groups of a gradation as (dbar mm, mass fraction), empty
    when nothing is coarser, and its coarse median d50c [mm]."""
    groups = size_groups(sieve_mm, pct_passing)
    keep = (groups.lower_mm >= COARSE_LIMIT_MM - 1e-9) & (groups.psi > 0)
    if not keep.any():
        return (), float("nan")
    psi = groups.psi[keep] / groups.psi[keep].sum()
    pairs = tuple((float(d), float(p)) for d, p in zip(groups.dbar_mm[keep], psi))
    return pairs, float(coarse_median_mm(sieve_mm, pct_passing))


def new_settings(conn=None, *, mix: str | None = None, spread: float = 0.2, **scene) -> SceneSettings:
    """The settings of a new run from the options of ``dem run`` (``scene``: grains,
    gyrations, pressure_kpa, angle_deg, d_mm, mould_diameters, friction, seed, ranks,
    period_s). With ``mix`` (and ``conn``) the grains are the mix's coarse fraction
    (:func:`mix_coarse_fraction`) and ``spread`` is 0; without ``conn`` the mix's
    gradation is left out (the option checks of :func:`new_run_problem` only)."""
    gradation, reference_d = mix_coarse_fraction(conn, mix) if mix is not None and conn is not None else (None, None)
    return SceneSettings(spread=0.0 if mix else spread, mix=mix, gradation_mm=gradation, reference_d_mm=reference_d,
                         **scene)


def default_run_name(settings: SceneSettings) -> str:
    """A run's id when none is given: ``MIX-700g-600kPa-s1`` (``mono`` without a mix;
    ``-periodic`` added for the periodic scene)."""
    return (f"{settings.mix or 'mono'}-{settings.grains}g-{settings.pressure_kpa:g}kPa-s{settings.seed}"
            + ("-periodic" if settings.scene == "periodic" else ""))


def new_run_problem(settings: SceneSettings, name: str) -> str | None:
    """Why a new run with these settings and this name cannot start (a bad option value, run
    name or rank count), or None: the one check of the options of ``dem run``."""
    try:
        settings.check()
    except ValueError as exc:
        return str(exc)
    if (bad := run_name_problem(name)) is not None:
        return f"--name {bad}"
    return ranks_problem(settings.ranks)


def finish_run(conn, folder: Path, state: RunState) -> dict:
    """Store a finished run (one transaction) and remove its work folder; its record."""
    assert state.rows is not None  # a finished run has its rows
    record = make_record(state.name, state.settings, state.geometry, state.rows, engine=state.engine,
                         created_at=state.started_at, sessions=state.sessions, wall_s=state.wall_s)
    store_run(conn, record, "run")
    remove_run_folder(folder)
    return record


THIN_SAMPLE_LAYERS = 4
"""A prepared sample fewer grain diameters high than this has no core: wall layers dominate."""


def thin_sample_warning(record: dict) -> str | None:
    """A warning when the run's prepared sample is too thin to measure a core."""
    layers = record["rows"][0]["height_mm"] / (1e3 * record["geometry"]["d_ref_m"])
    if layers < THIN_SAMPLE_LAYERS:
        return (f"the prepared sample is only {layers:.1f} grain diameters high: wall layers dominate phi and no core "
                "is measured; use more --grains or a smaller --mould-diameters")
    return None


def list_runs(conn, root: Path) -> list[dict]:
    """The stored runs (status ``stored``, with their main numbers) and the unfinished ones
    under ``root`` (``unfinished``); a run that fails the checks is listed as ``invalid``
    with the problem, never fatal (stored by an earlier labtool that checked less)."""
    runs: list[dict] = []
    for run_id in run_ids(conn):
        try:
            rec = load_run(conn, run_id)
        except LabtoolError as exc:
            runs.append({"run": run_id, "status": "invalid", "problem": exc.problems[0].message})
            continue
        g = rec["fit"].get("global") or {}
        runs.append({"run": run_id, "status": "stored", "source": rec["source"], "grains": rec["settings"]["grains"],
                     "gyrations": rec["settings"]["gyrations"], "pressure_kpa": rec["settings"]["pressure_kpa"],
                     "mix": rec["settings"]["mix"], "seed": rec["seed"], "ranks": rec["ranks"],
                     "wall_s": rec["wall_s"], "phi0": rec["phi"][0], "phi_final": rec["phi"][-1],
                     "dphi_final": g.get("dphi_final"), "c": (g.get("log") or {}).get("c"),
                     "escaped": rec["escaped"]})
    for folder in unfinished_folders(root):
        try:
            st = load_state(folder)
        except LabtoolError as exc:
            runs.append({"run": folder.name, "status": "invalid", "problem": exc.problems[0].message})
            continue
        runs.append({"run": st.name, "status": "unfinished", "done_gyrations": max(st.done, 0),
                     "gyrations": st.settings["gyrations"], "grains": st.settings["grains"]})
    return runs
