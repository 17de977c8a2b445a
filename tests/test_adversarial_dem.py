"""Hostile input to the DEM commands: run names and folders, a tampered run state, bad run
files, bad rows already in the store, and settings that would exhaust the machine
(docs/dem.md, "What a run folder may hold and what is checked").

Most cases need no LAMMPS run: a finished run's state is planted from a shipped sweep file.
The two that start LAMMPS use a 50-grain scene."""

from __future__ import annotations

import json
import resource
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from labtool.dem.engine import find_engine
from labtool.dem.run import create_run, work_root
from labtool.dem.scene import SceneSettings
from labtool.store.db import connect

from conftest import PAPER_RUN, SAMPLE, Runner, dump_store

SWEEP_FILE = SAMPLE / "dem" / "sweep-700g-600kPa-s1.json"


def _sweep_record() -> dict:
    return json.loads(SWEEP_FILE.read_text())


def _finished_state(name: str) -> dict:
    """The state.json of a finished run (from the shipped sweep file): 'dem resume' on it
    goes straight to storing the run and removing its folder."""
    rec = _sweep_record()
    return {"name": name, "settings": rec["settings"], "geometry": rec["geometry"], "engine": rec["engine"],
            "started_at": rec["created_at"], "centre_z_m": 0.008, "wall_s": 10.0, "cpu_s": 0.0, "sessions": 1,
            "rows": rec["rows"]}


def _store(tmp_path) -> Runner:
    lab = tmp_path / "lab"
    lab.mkdir()
    connect(lab / "store.db").close()
    return Runner(lab / "store.db")


def _one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    return lines[0]


def _dem_runs(db) -> list:
    conn = sqlite3.connect(db)
    try:
        return [r[0] for r in conn.execute("SELECT id FROM dem_runs")]
    finally:
        conn.close()


# ------------------------------------------------------------ run names and run folders

@pytest.mark.parametrize("name", ["..", ".", "../lab", "a/b", "", "_x", "x" * 81, "a\x1b[2Jb"])
def test_resume_of_a_name_that_is_not_a_run_name_is_refused_and_touches_nothing(tmp_path, name):
    run = _store(tmp_path)
    lab = run.db.parent
    (lab / "state.json").write_text(json.dumps(_finished_state("lab")))  # planted beside the store
    work_root(run.db).mkdir()
    before = sorted(p.name for p in lab.iterdir())
    res = run("dem", "resume", name, expect=1)
    line = _one_line(res.stderr)
    assert "expected a run name of letters, digits" in line and "\x1b" not in line
    assert sorted(p.name for p in lab.iterdir()) == before  # the store's folder is intact, no lock file
    assert not (lab / "lock").exists() and not list(work_root(run.db).iterdir())
    assert _dem_runs(run.db) == []


def test_resume_of_an_absolute_path_is_refused(tmp_path):
    run = _store(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    (other / "state.json").write_text(json.dumps(_finished_state("other")))
    res = run("dem", "resume", str(other), expect=1)
    assert "expected a run name of letters, digits" in _one_line(res.stderr)
    assert sorted(p.name for p in other.iterdir()) == ["state.json"]
    assert _dem_runs(run.db) == []


def test_a_run_folder_that_is_a_symbolic_link_is_neither_locked_nor_removed(tmp_path):
    run = _store(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    (other / "state.json").write_text(json.dumps(_finished_state("link")))
    work_root(run.db).mkdir()
    (work_root(run.db) / "link").symlink_to(other)
    res = run("dem", "resume", "link", expect=1)
    assert "is a symbolic link; expected a run folder made by 'labtool dem run'" in _one_line(res.stderr)
    assert sorted(p.name for p in other.iterdir()) == ["state.json"]
    assert _dem_runs(run.db) == []


def test_a_symbolic_link_inside_a_run_folder_is_refused_before_anything_is_written(tmp_path):
    run = _store(tmp_path)
    folder = work_root(run.db) / "linked"
    folder.mkdir(parents=True)
    (folder / "state.json").write_text(json.dumps(_finished_state("linked")))
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    (folder / "lock").symlink_to(precious)
    res = run("dem", "resume", "linked", expect=1)
    assert f"{folder / 'lock'}: is a symbolic link" in _one_line(res.stderr)
    assert precious.read_text() == "keep me" and _dem_runs(run.db) == []


def test_resume_of_a_valid_name_without_a_run_writes_nothing(tmp_path):
    run = _store(tmp_path)
    (work_root(run.db) / "empty").mkdir(parents=True)
    res = run("dem", "resume", "empty", expect=1)
    assert "no unfinished DEM run 'empty'" in _one_line(res.stderr)
    assert list((work_root(run.db) / "empty").iterdir()) == []  # no lock file


def test_a_finished_planted_run_under_a_valid_name_is_stored_and_only_its_folder_removed(tmp_path):
    run = _store(tmp_path)
    folder = work_root(run.db) / "planted"
    folder.mkdir(parents=True)
    (folder / "state.json").write_text(json.dumps(_finished_state("planted")))
    out = json.loads(run("dem", "resume", "planted", "--json").stdout)
    assert out["run"] == "planted" and out["phi"] == _sweep_record()["phi"]
    assert not folder.exists() and work_root(run.db).is_dir() and run.db.exists()


# ------------------------------------------------------------ a run's state is data

def _tamper(state: dict, path: tuple, value) -> dict:
    target = state
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return state


FINISHED_TAMPERS = [
    (("name",), "../../lab", "key 'name'"),
    (("rows", 3, "escaped"), -3, "rows[3]: escaped -3"),
    (("rows", 2, "phi"), "0.5", "rows[2]: phi '0.5'"),
    (("settings", "reference_d_mm"), -5, "--reference-d-mm -5"),
    (("settings", "friction"), "0.5 damping tsuji\nshell touch PWNED", "--friction"),
    (("geometry", "steps_per_gyration"), "10\nshell touch PWNED", "steps_per_gyration"),
    (("geometry", "steps_per_gyration"), 10 ** 9, "steps_per_gyration 1000000000"),
    (("centre_z_m",), "0.01\nshell touch PWNED", "key 'centre_z_m'"),
    (("engine",), "x\x1b[2J", "key 'engine'"),
    (("sessions",), True, "key 'sessions'"),
]


@pytest.mark.parametrize("path, value, expected", FINISHED_TAMPERS)
def test_a_tampered_finished_state_is_refused_and_never_stored(tmp_path, path, value, expected):
    run = _store(tmp_path)
    folder = work_root(run.db) / "tampered"
    folder.mkdir(parents=True)
    state = _tamper(_finished_state("tampered"), path, value)
    (folder / "state.json").write_text(json.dumps(state))
    before = dump_store(run.db)
    res = run("dem", "resume", "tampered", expect=1)
    line = _one_line(res.stderr)
    assert str(folder / "state.json") in line and expected in line and "internal error" not in line
    assert "\x1b" not in line and "\n" not in line
    assert dump_store(run.db) == before and folder.is_dir()  # kept for the user to look at
    assert not (folder / "PWNED").exists()
    listed = json.loads(run("dem", "list", "--json").stdout)
    assert [(r["run"], r["status"]) for r in listed] == [("tampered", "invalid")] and expected in listed[0]["problem"]


def test_a_tampered_unfinished_state_never_reaches_lammps(tmp_path):
    """The reported attack: a shell command in steps_per_gyration of a run in progress."""
    run = _store(tmp_path)
    folder = create_run(work_root(run.db), "inject", SceneSettings(grains=50, gyrations=1), find_engine())
    state = json.loads((folder / "state.json").read_text())
    state["geometry"]["steps_per_gyration"] = f"10\nshell touch {tmp_path / 'PWNED'}"
    (folder / "state.json").write_text(json.dumps(state))
    res = run("dem", "resume", "inject", expect=1)
    assert "key 'geometry': steps_per_gyration" in _one_line(res.stderr)
    assert not (tmp_path / "PWNED").exists()
    assert not (folder / "scene.in").exists() and not (folder / "lammps.log").exists()
    assert _dem_runs(run.db) == []


# ------------------------------------------------------------ run files

def _import_file(tmp_path, name="bad.json", **changes) -> Path:
    rec = _sweep_record()
    for dotted, value in changes.items():
        _tamper(rec, tuple(int(k) if k.isdigit() else k for k in dotted.split("__")), value)
    path = tmp_path / name
    path.write_text(json.dumps(rec))
    return path


BAD_IMPORTS = [
    ({"settings__reference_d_mm": -5}, "--reference-d-mm -5"),
    ({"settings__grains": 10 ** 18}, "--grains 1000000000000000000: expected 20 to 10000"),
    ({"settings__seed": -5}, "--seed -5"),
    ({"settings__pressure_kpa": "600"}, "--pressure-kpa '600'"),
    ({"settings__gradation_mm": "3N50"}, "gradation_mm"),
    ({"settings__mix": "3N50\x1b[31m"}, "--mix"),
    ({"geometry__d_ref_m": "x"}, "key 'geometry': d_ref_m 'x'"),
    ({"geometry": "tall"}, "key 'geometry'"),
    ({"run": "../../etc"}, "key 'run'"),
    ({"run": "run\x1b[2J"}, "key 'run'"),
    ({"sessions": 0}, "key 'sessions' 0"),
    ({"wall_s": -1.0}, "key 'wall_s' -1.0"),
    ({"created_at": "yesterday"}, "key 'created_at'"),
    ({"rows__4__escaped": True}, "rows[4]: escaped True"),
]


@pytest.mark.parametrize("changes, expected", BAD_IMPORTS)
def test_a_bad_run_file_is_refused_with_one_line_and_the_store_is_unchanged(tmp_path, changes, expected):
    run = _store(tmp_path)
    path = _import_file(tmp_path, **changes)
    before = dump_store(run.db)
    res = run("dem", "import", str(path), expect=1)
    line = _one_line(res.stderr)
    assert line.startswith(f"{path}: ") and expected in line and "internal error" not in line and "\x1b" not in line
    assert dump_store(run.db) == before


def test_a_deeply_nested_run_file_is_refused(tmp_path):
    run = _store(tmp_path)
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    res = run("dem", "import", str(path), expect=1)
    assert "cannot read as JSON" in _one_line(res.stderr) and "internal error" not in res.stderr


def test_a_run_file_larger_than_the_bound_is_refused_before_it_is_read(tmp_path):
    from labtool.dem.store import MAX_RUN_FILE_BYTES

    run = _store(tmp_path)
    path = _import_file(tmp_path, padding="x" * MAX_RUN_FILE_BYTES)
    res = run("dem", "import", str(path), expect=1)
    assert f"expected a DEM run file of at most {MAX_RUN_FILE_BYTES:,} bytes" in _one_line(res.stderr)


def test_an_imported_run_keeps_only_the_known_settings(tmp_path):
    run = _store(tmp_path)
    path = _import_file(tmp_path, name="extra.json", settings__notes="x" * 1000)
    run("dem", "import", str(path))
    stored = json.loads(run("dem", "show", "sweep-700g-600kPa-s1", "--json").stdout)
    assert "notes" not in stored["settings"] and stored["settings"] == _sweep_record()["settings"]


def test_the_shipped_sweep_passes_every_check():
    from labtool.dem.store import read_run_file

    for path in sorted((SAMPLE / "dem").glob("*.json")):
        assert read_run_file(path)["run"] == path.stem


# ------------------------------------------------------------ bad rows already stored

def _plant_bad_stored_run(db, run_id: str, **settings_changes) -> None:
    """What an earlier labtool let 'dem import' store: a copy of a stored run with bad settings."""
    conn = sqlite3.connect(db)
    with conn:
        row = conn.execute("SELECT * FROM dem_runs").fetchone()
        cols = [d[0] for d in conn.execute("SELECT * FROM dem_runs").description]
        rec = dict(zip(cols, row))
        settings = json.loads(rec["settings"])
        settings.update(settings_changes)
        old_id = rec["id"]
        rec.update(id=run_id, settings=json.dumps(settings))
        conn.execute(f"INSERT INTO dem_runs ({', '.join(rec)}) VALUES ({', '.join('?' * len(rec))})", list(rec.values()))
        conn.execute("INSERT INTO dem_phi SELECT ?, gyration, phi, phi_core, height_mm, escaped, wall_s, cpu_s "
                     "FROM dem_phi WHERE run_id = ?", (run_id, old_id))
    conn.close()


def test_a_bad_stored_run_does_not_break_list_or_eq7_and_can_be_deleted(tmp_path):
    run = _store(tmp_path)
    run("import", str(PAPER_RUN))
    run("dem", "import", str(SWEEP_FILE))
    _plant_bad_stored_run(run.db, "neg\x1b[31m", reference_d_mm=-5)
    listed = json.loads(run("dem", "list", "--json").stdout)
    by_run = {r["run"]: r for r in listed}
    assert by_run["sweep-700g-600kPa-s1"]["status"] == "stored" and by_run["sweep-700g-600kPa-s1"]["phi0"] == \
        _sweep_record()["phi"][0]
    assert by_run["neg\x1b[31m"]["status"] == "invalid" and "--reference-d-mm -5" in by_run["neg\x1b[31m"]["problem"]
    text = run("dem", "list").stdout
    assert "\x1b" not in text and "invalid" in text
    res = run("predict", "3N50", "--gyrations", "50", "--eq7-from-dem", "neg\x1b[31m", expect=1)
    assert "--reference-d-mm -5" in _one_line(res.stderr) and "internal error" not in res.stderr
    good = json.loads(run("predict", "3N50", "--gyrations", "50", "--eq7-from-dem", "sweep-700g-600kPa-s1",
                          "--json").stdout)
    assert good["eq7_source"]["run"] == "sweep-700g-600kPa-s1"
    res = run("dem", "delete", "neg\x1b[31m")
    assert "deleted DEM run" in res.stdout and "\x1b" not in res.stdout
    assert [r["run"] for r in json.loads(run("dem", "list", "--json").stdout)] == ["sweep-700g-600kPa-s1"]


def test_a_stored_run_with_too_many_rows_is_listed_invalid_without_being_read_whole(tmp_path):
    run = _store(tmp_path)
    run("dem", "import", str(SWEEP_FILE))
    conn = sqlite3.connect(run.db)
    with conn:
        cols = [d[0] for d in conn.execute("SELECT * FROM dem_runs").description]
        rec = dict(zip(cols, conn.execute("SELECT * FROM dem_runs").fetchone()))
        rec.update(id="huge", settings=json.dumps({**json.loads(rec["settings"]), "gyrations": 2999}), gyrations=2999)
        conn.execute(f"INSERT INTO dem_runs ({', '.join(rec)}) VALUES ({', '.join('?' * len(rec))})", list(rec.values()))
        conn.executemany("INSERT INTO dem_phi VALUES (?,?,?,?,?,?,?,?)",
                         [("huge", i, 0.5, None, 10.0, 0, 1.0, None) for i in range(3000)])
    conn.close()
    listed = {r["run"]: r for r in json.loads(run("dem", "list", "--json").stdout)}
    assert listed["huge"]["status"] == "invalid" and "3,000 phi rows; expected at most 1001" in listed["huge"]["problem"]
    out = json.loads(run("dem", "delete", "huge", "--json").stdout)
    assert out == {"deleted": "huge", "rows": 3000, "rows_kept": 1001}
    kept = json.loads(run("history", "huge", "--json").stdout)[-1]["details"]
    assert kept["row_count"] == 3000 and [r["gyration"] for r in kept["rows"]] == list(range(1001))


def test_deleting_a_stored_run_is_audited_and_keeps_the_run_in_the_audit_trail(tmp_path):
    run = _store(tmp_path)
    run("dem", "import", str(SWEEP_FILE))
    shown = json.loads(run("dem", "show", "sweep-700g-600kPa-s1", "--json").stdout)
    run("dem", "delete", "sweep-700g-600kPa-s1")
    assert _dem_runs(run.db) == []
    history = json.loads(run("history", "sweep-700g-600kPa-s1", "--json").stdout)
    assert [e["action"] for e in history] == ["import", "delete"]
    kept = history[-1]["details"]
    assert [r["phi"] for r in kept["rows"]] == shown["phi"] and json.loads(kept["run"]["settings"]) == shown["settings"]
    # the append-only triggers are back: a DELETE outside 'dem delete' is still refused
    run("dem", "import", str(SWEEP_FILE))
    conn = sqlite3.connect(run.db)
    with pytest.raises(sqlite3.IntegrityError, match="stored DEM runs are not deleted"):
        conn.execute("DELETE FROM dem_runs")
    conn.close()
    assert "no DEM run 'nope'" in _one_line(run("dem", "delete", "nope", expect=1).stderr)


# ------------------------------------------------------------ settings that would exhaust the machine

def _labtool_with_memory_limit(args, cwd, limit_bytes=2 * 1024 ** 3):
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-m", "labtool.cli", *args], cwd=cwd, capture_output=True, text=True,
                          preexec_fn=limit, timeout=300)


def test_a_billion_grains_is_refused_before_anything_is_allocated(tmp_path):
    done = _labtool_with_memory_limit(["--db", "s.db", "dem", "run", "--grains", "1000000000"], tmp_path)
    assert done.returncode == 2, done.stderr
    assert "--grains 1000000000: expected 20 to 10000" in done.stderr
    assert not (tmp_path / "s.db.dem").exists()


@pytest.mark.parametrize("args, expected", [
    (["--period-s", "-1"], "--period-s -1"), (["--period-s", "0"], "--period-s 0"),
    (["--period-s", "nan"], "--period-s nan"), (["--period-s", "1e9"], "--period-s 1e+09"),
    (["--seed", "-5"], "--seed -5"), (["--gyrations", "100000"], "--gyrations 100000"),
])
def test_bad_run_settings_are_one_usage_line(tmp_path, args, expected):
    run = Runner(tmp_path / "s.db")
    res = run("dem", "run", "--grains", "50", *args, expect=2)
    assert expected in res.stderr and "internal error" not in res.stderr
    assert not (tmp_path / "s.db.dem").exists()


@pytest.mark.parametrize("grains", [20, 25, 30])
def test_too_few_grains_for_the_mould_is_one_clear_line(tmp_path, grains):
    run = Runner(tmp_path / "s.db")
    res = run("dem", "run", "--grains", str(grains), "--gyrations", "1", expect=1)
    line = _one_line(res.stderr)
    assert f"--grains {grains}: too few grains for a mould of 10 grain diameters" in line
    assert "expected at least" in line and "internal error" not in line
    assert not (tmp_path / "s.db.dem").exists() or not list((tmp_path / "s.db.dem").iterdir())


def test_more_ranks_than_cores_is_refused(tmp_path, monkeypatch):
    import labtool.dem.run as dem_run

    monkeypatch.setattr(dem_run, "available_cores", lambda: 2, raising=False)
    run = Runner(tmp_path / "s.db")
    res = run("dem", "run", "--grains", "50", "--gyrations", "1", "--ranks", "3", expect=2)
    assert "Error: --ranks 3: this machine has 2 cores; expected at most 2 ranks" in res.stderr
    assert not (tmp_path / "s.db.dem").exists()
