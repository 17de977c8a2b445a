"""DEM runs in the store (schemas/008_dem_runs.sql) and as shippable JSON files.

``run_record`` is the one shape of a run everywhere: what ``dem show --json`` prints, what
``dem run --json`` prints, the file the offline sweep writes to sample_data/dem/, and what
``dem import`` reads back (the derived keys ``phi``, ``phi_core`` and ``fit`` are recomputed,
never trusted from a file).
"""

from __future__ import annotations

import contextlib
import json
import re
import sqlite3
from datetime import datetime
from pathlib import Path

from labtool import __version__
from labtool.errors import InvalidInput, NotFound, Problem, StoreError
from labtool.store import audit
from labtool.store.db import transaction

from .fit import PAPER_A, fit_run
from .scene import MAX_GYRATIONS, SceneSettings, _is_number, geometry_problems

FORMAT = "labtool-dem-run"
ROW_KEYS = ("gyration", "phi", "phi_core", "height_mm", "escaped", "wall_s")


def _exists(conn: sqlite3.Connection, run_id: str) -> bool:
    return conn.execute("SELECT 1 FROM dem_runs WHERE id = ?", (run_id,)).fetchone() is not None


def store_run(conn: sqlite3.Connection, record: dict, source: str) -> None:
    """Store a finished run whole, in one transaction (refuses an existing id)."""
    run_id = record["run"]
    with transaction(conn):
        if _exists(conn, run_id):
            raise InvalidInput(f"DEM run '{run_id}' is already stored; expected a new name (--name)")
        _insert_nested(conn, record, source)


def run_ids(conn: sqlite3.Connection) -> list[str]:
    return [r[0] for r in conn.execute("SELECT id FROM dem_runs ORDER BY created_at, id")]


def load_run(conn: sqlite3.Connection, run_id: str, a: float = PAPER_A) -> dict:
    """A stored run as its record, fits included. A run that fails the checks of a run file
    (stored by an earlier labtool that checked less) is a LabtoolError naming what is wrong
    and how to remove it, never an internal error."""
    row = conn.execute("SELECT * FROM dem_runs WHERE id = ?", (run_id,)).fetchone()
    if row is None:
        known = ", ".join(run_ids(conn)[:10]) or "none stored"
        raise NotFound(f"no DEM run '{run_id}' in the store; expected one of: {known} ('labtool dem list')")
    n_rows = conn.execute("SELECT count(*) FROM dem_phi WHERE run_id = ?", (run_id,)).fetchone()[0]
    rows = [] if n_rows > MAX_GYRATIONS + 1 else [dict(r) for r in conn.execute(  # a huge run is not read whole
        "SELECT gyration, phi, phi_core, height_mm, escaped, wall_s, cpu_s FROM dem_phi WHERE run_id = ? "
        "ORDER BY gyration",
        (run_id,))]
    data = {"run": run_id, "created_at": row["created_at"], "engine": row["engine"], "sessions": row["sessions"],
            "wall_s": row["wall_s"], "rows": rows}
    try:
        if len(row["settings"]) + len(row["geometry"]) > MAX_RUN_FILE_BYTES:
            raise ValueError(f"larger than {MAX_RUN_FILE_BYTES:,} bytes")
        data.update(settings=json.loads(row["settings"]), geometry=json.loads(row["geometry"]))
        problems = run_problems(data, id_key="run", time_key="created_at", complete=True)
    except (ValueError, RecursionError) as exc:
        problems = [f"settings or geometry cannot be read ({exc})"]
    if n_rows > MAX_GYRATIONS + 1:
        problems.insert(0, f"{n_rows:,} phi rows; expected at most {MAX_GYRATIONS + 1} (gyrations + 1)")
    if problems:
        raise StoreError(f"DEM run '{run_id}' in the store: {'; '.join(problems[:5])}; expected a run that passes the checks of "
                           f"'dem import' (remove it with 'labtool dem delete RUN')")
    return make_record(run_id, data["settings"], data["geometry"], rows,
                       engine=row["engine"], created_at=row["created_at"], sessions=row["sessions"],
                       wall_s=row["wall_s"], source=row["source"], tool_version=row["tool_version"], a=a)


def delete_run(conn: sqlite3.Connection, run_id: str) -> dict:
    """Remove a stored run, whole, in one transaction, with an audit ``delete`` row that keeps
    it (its dem_runs row and phi rows as stored: ``labtool history RUN --json``). Stored runs
    are otherwise append-only: the schema's triggers refuse any other DELETE, and are put
    back, unchanged, inside the same transaction."""
    with transaction(conn):
        row = conn.execute("SELECT * FROM dem_runs WHERE id = ?", (run_id,)).fetchone()
        if row is None:
            known = ", ".join(run_ids(conn)[:10]) or "none stored"
            raise NotFound(f"no DEM run '{run_id}' in the store; expected one of: {known} ('labtool dem list')")
        n_rows = conn.execute("SELECT count(*) FROM dem_phi WHERE run_id = ?", (run_id,)).fetchone()[0]
        # a run has at most MAX_GYRATIONS + 1 rows; one with more (stored before the checks) is
        # kept by its first rows and row count, not read whole into memory
        rows = [dict(r) for r in conn.execute("SELECT * FROM dem_phi WHERE run_id = ? ORDER BY gyration LIMIT ?",
                                              (run_id, MAX_GYRATIONS + 1))]
        kept = {"run": dict(row), "rows": rows, "row_count": n_rows}
        audit.record(conn, "delete", "dem_run", run_id, details=kept)
        with _delete_guards_lifted(conn):
            conn.execute("DELETE FROM dem_phi WHERE run_id = ?", (run_id,))
            conn.execute("DELETE FROM dem_runs WHERE id = ?", (run_id,))
    return kept


_DELETE_GUARDS = (("dem_runs", "dem_runs_no_delete"), ("dem_phi", "dem_phi_no_delete"))


@contextlib.contextmanager
def _delete_guards_lifted(conn):
    """Inside a write transaction: the append-only DELETE triggers of the DEM tables lifted,
    and put back, unchanged, before it commits (SQLite: dropped and created again from their
    stored text; PostgreSQL: disabled and enabled, which only the tables' owner may do)."""
    if getattr(conn, "engine", "sqlite") == "postgresql":
        for table, name in _DELETE_GUARDS:
            conn.execute(f"ALTER TABLE {table} DISABLE TRIGGER {name}")
        yield
        for table, name in _DELETE_GUARDS:
            conn.execute(f"ALTER TABLE {table} ENABLE TRIGGER {name}")
        return
    names = [name for _, name in _DELETE_GUARDS]
    guards = conn.execute("SELECT name, sql FROM sqlite_master WHERE type = 'trigger' "
                          f"AND name IN ({', '.join('?' * len(names))})", names).fetchall()
    for name, _ in guards:
        conn.execute(f'DROP TRIGGER "{name}"')
    yield
    for _, sql in guards:
        conn.execute(sql)


def reference_radius_m(settings: dict) -> float:
    """r_ref of the t* mapping: half the real grain size the scene stands for."""
    return 0.5e-3 * float(settings.get("reference_d_mm") or settings["d_mm"])


def make_record(run_id: str, settings: dict, geometry: dict, rows: list[dict], *, engine: str, created_at: str,
                sessions: int, wall_s: float, source: str = "run", tool_version: str | None = None,
                a: float = PAPER_A) -> dict:
    gyr = [r["gyration"] for r in rows]
    phi = [r["phi"] for r in rows]
    core = [r["phi_core"] for r in rows]
    g = max(int(settings["gyrations"]), 1)
    return {"format": FORMAT, "format_version": 1, "run": run_id, "created_at": created_at, "source": source,
            "engine": engine, "tool_version": tool_version or __version__, "seed": settings["seed"],
            "ranks": settings["ranks"], "sessions": sessions, "wall_s": wall_s,
            "wall_s_per_gyration": (rows[-1]["wall_s"] - rows[0]["wall_s"]) / g if rows else None,
            "cpu_s_per_gyration": cpu_per_gyration(rows),
            "escaped": max((r["escaped"] for r in rows), default=0),
            "settings": settings, "geometry": geometry, "rows": rows, "phi": phi,
            "phi_core": core if all(c is not None for c in core) else None,
            "fit": fit_run(gyr, phi, core if all(c is not None for c in core) else None,
                           reference_radius_m(settings), a)}


def cpu_per_gyration(rows: list[dict]) -> float | None:
    """LAMMPS CPU seconds per gyration over the gyrations with a CPU reading (None if fewer
    than two): the cost of the scene whatever else the machine was running."""
    timed = [(r["gyration"], r["cpu_s"]) for r in rows if r.get("cpu_s") is not None and r["gyration"] >= 1]
    if len(timed) < 2:
        return None
    (n0, c0), (n1, c1) = timed[0], timed[-1]
    return (c1 - c0) / (n1 - n0)


MAX_RUN_FILE_BYTES = 2_000_000
"""A run file is a few kB per 10 gyrations (about 250 kB at the most gyrations a run may
have); anything larger is not a run file and is refused before it is read."""

RUN_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,79}$")
RUN_NAME_RULE = "a run name of letters, digits, '.', '_' or '-', starting with a letter or digit, at most 80 characters"


def run_name_problem(name) -> str | None:
    """What is wrong with a DEM run id (None: nothing). The one rule for run ids in the store,
    run files and the work folders beside the store (``<store>.dem/NAME/``): a plain file
    name, so that a run id can never name another folder ('..', '/', a path)."""
    if isinstance(name, str) and RUN_NAME.match(name):
        return None
    return f"{_short(name)}: expected {RUN_NAME_RULE}"


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:60] + "…"


def _number(v) -> bool:
    """A finite number >= 0 (not a bool, not a text)."""
    return _is_number(v) and v >= 0


def _count(v, lo: int = 0, hi: int = 10 ** 8) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi


def _time_problem(v) -> str | None:
    try:
        if isinstance(v, str) and len(v) <= 40:
            datetime.fromisoformat(v)
            return None
    except ValueError:
        pass
    return f"{_short(v)}: expected a time in ISO 8601 (2026-05-01T09:30:00+00:00)"


def _text_problem(v, limit: int = 200) -> str | None:
    from labtool.importers.guards import text_problem

    if not isinstance(v, str) or not v or len(v) > limit:
        return f"{_short(v)}: expected one line of text of at most {limit} characters"
    if "\n" in v or "\t" in v:
        return f"{_short(v)}: holds a line break or tab; expected one line of text"
    bad = text_problem(v)
    return None if bad is None else f"{_short(v)}: {bad}"


def row_problems(rows, gyrations: int, complete: bool) -> list[str]:
    """What is wrong with phi(N) rows read back from disk or the store: one per gyration
    N = 0, 1, ... (all gyrations + 1 of them when ``complete``), each value typed and in range."""
    if not isinstance(rows, list):
        return [f"key 'rows' {_short(rows)}: expected a list of rows"]
    problems = []
    if len(rows) > gyrations + 1 or (complete and len(rows) != gyrations + 1):
        problems.append(f"key 'rows' holds {len(rows)} rows; expected gyrations + 1 = {gyrations + 1} (N = 0 included)")
    for i, r in enumerate(rows[:gyrations + 1]):
        where = f"rows[{i}]"
        if not isinstance(r, dict) or any(k not in r for k in ROW_KEYS):
            problems.append(f"{where}: expected the keys {', '.join(ROW_KEYS)}")
            continue
        if r["gyration"] != i or not _count(r["gyration"]):
            problems.append(f"{where}: gyration {_short(r['gyration'])}; expected {i} (rows for N = 0, 1, 2, ...)")
        for key in ("phi", "phi_core"):
            v = r[key]
            if v is None and key == "phi_core":
                continue
            if not _number(v) or not 0 < v < 1:
                problems.append(f"{where}: {key} {_short(v)}; expected a volume fraction between 0 and 1")
        if not _number(r["height_mm"]) or not 0 < r["height_mm"] < 1e4:
            problems.append(f"{where}: height_mm {_short(r['height_mm'])}; expected a positive height below 10 m")
        if not _count(r["escaped"]):
            problems.append(f"{where}: escaped {_short(r['escaped'])}; expected a count >= 0")
        for key in ("wall_s", "cpu_s"):
            v = r.get(key)
            if (key == "wall_s" or v is not None) and not _number(v):
                problems.append(f"{where}: {key} {_short(v)}; expected seconds >= 0")
    return problems


def run_problems(data: dict, *, id_key: str, time_key: str, complete: bool) -> list[str]:
    """What is wrong with a run read back from disk: a run file (``dem show --json``) or a
    run's ``state.json``. Every key the run is stored or rebuilt from is checked for type
    and range: the id, times, engine, sessions, the settings (SceneSettings.checked), the
    geometry against them (scene.geometry_problems) and phi(N) (row_problems)."""
    problems = []
    if (bad := run_name_problem(data.get(id_key))) is not None:
        problems.append(f"key '{id_key}' {bad}")
    if (bad := _time_problem(data.get(time_key))) is not None:
        problems.append(f"key '{time_key}' {bad}")
    for key in ("engine",) + (("tool_version",) if data.get("tool_version") is not None else ()):
        if (bad := _text_problem(data.get(key))) is not None:
            problems.append(f"key '{key}' {bad}")
    if not _count(data.get("sessions"), 1 if complete else 0, 10 ** 6):
        problems.append(f"key 'sessions' {_short(data.get('sessions'))}: expected a whole number of sessions "
                        f">= {1 if complete else 0}")
    if not _number(data.get("wall_s")):
        problems.append(f"key 'wall_s' {_short(data.get('wall_s'))}: expected seconds >= 0")
    try:
        settings = SceneSettings.checked(data.get("settings"))
    except ValueError as exc:
        return problems + [f"key 'settings': {exc}"]
    problems += [f"key 'geometry': {p}" for p in geometry_problems(settings, data.get("geometry"))]
    return problems + row_problems(data.get("rows"), settings.gyrations, complete)


def normal_rows(rows: list[dict]) -> list[dict]:
    """Checked rows with only the keys a row has (cpu_s None where it was not measured)."""
    return [{k: r.get(k) for k in ROW_KEYS + ("cpu_s",)} for r in rows]


def read_run_file(path: Path) -> dict:
    """A run file (as ``dem show --json`` writes it), checked (run_problems); the problems name
    file and key. Returns the run with only the keys that are stored, settings normalised."""
    name = str(path)
    try:
        path = Path(path)
        if not path.is_file():
            raise InvalidInput([Problem(name, "is not a regular file; expected a DEM run file written by "
                                              "'labtool dem show RUN --json'")])
        with path.open("rb") as f:
            raw = f.read(MAX_RUN_FILE_BYTES + 1)
        if len(raw) > MAX_RUN_FILE_BYTES:
            raise InvalidInput([Problem(name, f"is larger than {MAX_RUN_FILE_BYTES:,} bytes; expected a DEM run file of "
                                              f"at most {MAX_RUN_FILE_BYTES:,} bytes (a run is a few kB)")])
        data = json.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        detail = "nested too deeply" if isinstance(exc, RecursionError) else exc
        raise InvalidInput([Problem(name, f"cannot read as JSON ({detail}); expected a DEM run file written by "
                                          "'labtool dem show RUN --json'")]) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = _short(data.get("format")) if isinstance(data, dict) else None
        raise InvalidInput([Problem(name, f"key 'format' is {got}; expected '{FORMAT}' (a file written by "
                                          "'labtool dem show RUN --json')")])
    problems = run_problems(data, id_key="run", time_key="created_at", complete=True)
    if (bad := _text_problem(path.name)) is not None:
        problems.append(f"the file name {bad} (it is stored as the run's source; rename the file)")
    if problems:
        raise InvalidInput([Problem(name, p) for p in problems])
    rec = {k: data[k] for k in ("run", "created_at", "engine", "sessions", "wall_s", "geometry")}
    rec.update(tool_version=data.get("tool_version"), settings=SceneSettings.checked(data["settings"]).to_dict(),
               rows=normal_rows(data["rows"]), source=path.name)
    return rec


def import_run_files(conn: sqlite3.Connection, paths: list[Path]) -> list[str]:
    """Import run files, all or nothing (runs already stored with the same id are refused)."""
    records = [(p, read_run_file(p)) for p in paths]
    ids = [r["run"] for _, r in records]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise InvalidInput(f"the files hold the run id(s) {', '.join(dupes)} more than once; expected one file per run")
    stored = [i for i in ids if _exists(conn, i)]
    if stored:
        raise InvalidInput(f"DEM run(s) {', '.join(stored)} already stored; expected runs not in the store "
                           "(stored runs are never replaced)")
    with transaction(conn):
        for path, rec in records:
            _insert_nested(conn, rec, rec["source"])
    return ids


def _insert_nested(conn: sqlite3.Connection, record: dict, source: str) -> None:
    """store_run's inserts inside an open transaction (import_run_files stores many at once)."""
    s = record["settings"]
    run_id = record["run"]
    conn.execute(
        """INSERT INTO dem_runs (id, created_at, stored_at, source, engine, tool_version, seed, ranks, grains,
           gyrations, sessions, wall_s, settings, geometry) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)""",
        (run_id, record["created_at"], audit.utc_now(), source, record["engine"],
         record.get("tool_version") or __version__, int(s["seed"]), int(s["ranks"]), int(s["grains"]),
         int(s["gyrations"]), int(record["sessions"]), float(record["wall_s"]),
         json.dumps(s, sort_keys=True), json.dumps(record["geometry"], sort_keys=True)))
    conn.executemany(
        "INSERT INTO dem_phi (run_id, gyration, phi, phi_core, height_mm, escaped, wall_s, cpu_s) "
        "VALUES (?,?,?,?,?,?,?,?)",
        [(run_id, r["gyration"], r["phi"], r["phi_core"], r["height_mm"], r["escaped"], r["wall_s"], r.get("cpu_s"))
         for r in record["rows"]])
    audit.record(conn, "simulate" if source == "run" else "import", "dem_run", run_id,
                 details={"source": source, "grains": s["grains"], "gyrations": s["gyrations"]})
