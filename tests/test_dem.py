"""labtool dem: the LAMMPS gyratory scene, its fits of Eq. 7 and the stored runs.

The smoke scene (300 grains, 2 gyrations, seed 1) runs once per module (~25 s on this
machine); the fits are checked on synthetic Knight curves with known parameters.
"""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from labtool.dem.engine import find_engine
from labtool.dem.fit import PAPER_A, fit_knight, fit_log, fit_run, t_star
from labtool.dem.scene import SceneSettings, build, grain_diameters_m, insert_grains
from labtool.model.rearrangement import rearrangement_group

from conftest import PAPER_RUN, SAMPLE, Runner, dump_store

SWEEP = SAMPLE / "dem"


# ---------------------------------------------------------------- fits (no engine)

def test_one_gyration_is_t_star_198_for_1_mm_grains():
    # t* = N * 2 s * sqrt(g/r): 2 * sqrt(9.81/0.001) = 198.09
    assert t_star(1, 1e-3) == pytest.approx(2 * math.sqrt(9.81 / 1e-3), rel=1e-12)
    assert t_star(1, 1e-3) == pytest.approx(198.09, abs=0.01)


@pytest.mark.parametrize("b, tau", [(0.17, 1.0), (0.17, 50.0), (0.5, 1000.0), (0.05, 5.0)])
def test_knight_fit_with_a_fixed_recovers_b_and_tau(b, tau):
    n = np.arange(0, 21)
    ts = t_star(n, 1e-3)
    dphi = rearrangement_group(ts, PAPER_A, b, tau)
    f = fit_knight(ts, dphi)
    assert f["status"] == "fitted" and not f["notes"]
    assert f["b"] == pytest.approx(b, rel=1e-5)
    assert f["tau"] == pytest.approx(tau, rel=1e-4)
    assert f["rmse"] < 1e-10 and f["dof"] == 19


def test_log_fit_recovers_c_and_tau_and_is_the_small_b_limit_of_knight():
    n = np.arange(0, 21)
    ts = t_star(n, 1e-3)
    exact = fit_log(ts, 0.0095 * np.log1p(ts / 30.0))
    assert exact["c"] == pytest.approx(0.0095, rel=1e-8) and exact["tau"] == pytest.approx(30.0, rel=1e-6)
    # Knight with small B: dphi = A·B·l/(1 + B·l) ~ A·B·l; over 20 gyrations B·l <= 0.06
    knight = rearrangement_group(ts, 0.052, 0.01, 50.0)
    f = fit_log(ts, knight)
    assert f["c"] == pytest.approx(0.052 * 0.01, rel=0.08)
    assert f["rmse"] < 1e-5


def test_knight_fit_says_when_the_run_compacts_beyond_a():
    n = np.arange(0, 21)
    ts = t_star(n, 1e-3)
    f = fit_knight(ts, 0.012 * np.log1p(ts / 10.0))  # reaches 0.073 > A
    assert any("cannot follow" in note for note in f["notes"])


def test_fit_run_fits_global_and_core_from_phi_of_n():
    n = np.arange(0, 11)
    ts = t_star(n, 1e-3)
    phi = 0.55 + rearrangement_group(ts, PAPER_A, 0.2, 20.0)
    core = 0.60 + rearrangement_group(ts, PAPER_A, 0.1, 20.0)
    out = fit_run(n, phi, core, 1e-3)
    assert out["global"]["knight"]["b"] == pytest.approx(0.2, rel=1e-5)
    assert out["core"]["knight"]["b"] == pytest.approx(0.1, rel=1e-5)
    assert out["global"]["dphi_final"] == pytest.approx(phi[-1] - phi[0], abs=1e-15)


# ---------------------------------------------------------------- scene (no engine)

def test_monodisperse_grains_stay_in_their_spread_and_do_not_overlap():
    s = SceneSettings(grains=300, seed=4)
    d = grain_diameters_m(s, np.random.default_rng(4))
    assert d.min() >= 1.6e-3 and d.max() <= 2.4e-3 and np.all(np.diff(d) <= 0)
    pos, height = insert_grains(d, 10e-3, np.random.default_rng(5))
    gap = np.linalg.norm(pos[:, None] - pos[None], axis=-1) - 0.5 * (d[:, None] + d[None])
    np.fill_diagonal(gap, 1.0)
    assert gap.min() > 0
    assert np.all(np.hypot(pos[:, 0], pos[:, 1]) + 0.5 * d <= 10e-3)
    assert np.all(pos[:, 2] - 0.5 * d >= 0) and np.all(pos[:, 2] + 0.5 * d <= height)


def test_a_mix_coarse_fraction_is_scaled_to_the_scene_grain_size():
    s = SceneSettings(grains=500, d_mm=2.0, spread=0.0, mix="X",
                      gradation_mm=((15.9, 0.2), (11.2, 0.3), (7.9, 0.3), (3.3, 0.2)), reference_d_mm=8.0)
    d = grain_diameters_m(s, np.random.default_rng(1))
    assert np.sum(d ** 4) / np.sum(d ** 3) == pytest.approx(2.0e-3, rel=1e-12)  # volume-weighted mean
    assert d.max() / d.min() > 4  # the size ratio of the coarse fraction is kept


def test_same_settings_and_seed_give_the_same_scene_byte_for_byte():
    a = build(SceneSettings(grains=100, seed=3))[1]
    assert a == build(SceneSettings(grains=100, seed=3))[1]
    assert a != build(SceneSettings(grains=100, seed=4))[1]


def test_bad_settings_are_refused_naming_the_option():
    with pytest.raises(ValueError, match="--spread 0.7"):
        SceneSettings(spread=0.7).check()
    with pytest.raises(ValueError, match="--mould-diameters 2"):
        SceneSettings(mould_diameters=2).check()


# ---------------------------------------------------------------- the engine

def test_plugin_moves_the_mould_by_the_exact_precessing_rotation(tmp_path):
    """fix gyrate against scipy's rotation by alpha(t) about h(t) = (cos wt, sin wt, 0)."""
    engine = find_engine()
    x0 = np.array([[0.5, 0.0, 0.2], [0.0, 0.5, -0.3], [0.3, 0.4, 0.6]])
    script = "\n".join([
        "units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
        "region box block -1 1 -1 1 -1 1", "create_box 1 box",
        *[f"create_atoms 1 single {x} {y} {z}" for x, y, z in x0],
        "set group all diameter 0.01 density 1000", f"plugin load {engine.plugin()}",
        "fix x0 all property/atom d_x0 d_y0 d_z0 ghost no",
        "variable mx atom x", "variable my atom y", "variable mz atom z",
        "set group all d_x0 v_mx", "set group all d_y0 v_my", "set group all d_z0 v_mz",
        "pair_style zero 0.1", "pair_coeff * *", "timestep 0.001",
        "fix g all gyrate 0.3 1.0 0.25 0.1", "run 137",
        "write_dump all custom d.dump id x y z vx vy vz omegax omegay omegaz modify sort id format float %.15g", ""])
    (tmp_path / "t.in").write_text(script)
    done = subprocess.run(engine.command(1) + ["-in", "t.in", "-log", "none"], cwd=tmp_path, env=engine.environment(),
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-2000:]
    lines = (tmp_path / "d.dump").read_text().splitlines()
    got = np.loadtxt(lines[lines.index(next(l for l in lines if l.startswith("ITEM: ATOMS"))) + 1:])
    centre = np.array([0.0, 0.0, 0.1])

    def rot(t):
        theta = 2 * math.pi * t
        return Rotation.from_rotvec(0.3 * min(t / 0.25, 1.0) * np.array([math.cos(theta), math.sin(theta), 0.0]))

    t, e = 0.137, 1e-6
    assert np.abs(got[:, 1:4] - (centre + rot(t).apply(x0 - centre))).max() < 1e-12
    velocity = (rot(t + e).apply(x0 - centre) - rot(t - e).apply(x0 - centre)) / (2 * e)
    assert np.abs(got[:, 4:7] - velocity).max() < 1e-7
    spin = (rot(t + e).as_matrix() - rot(t - e).as_matrix()) / (2 * e) @ rot(t).as_matrix().T
    assert got[0, 7:10] == pytest.approx([spin[2, 1], spin[0, 2], spin[1, 0]], abs=1e-7)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """`labtool dem run --grains 300 --gyrations 2 --seed 1 --json` in a fresh folder."""
    db = tmp_path_factory.mktemp("dem") / "store.db"
    run = Runner(db)
    res = run("dem", "run", "--grains", "300", "--gyrations", "2", "--seed", "1", "--json")
    return run, json.loads(res.stdout), res.stderr


def test_smoke_scene_compacts_and_keeps_every_grain(smoke):
    run, rec, stderr = smoke
    phi = rec["phi"]
    assert len(phi) == 3 and phi[0] < phi[1] < phi[2]
    assert 0.45 < phi[0] < 0.65
    assert rec["escaped"] == 0 and all(r["escaped"] == 0 for r in rec["rows"])
    assert rec["settings"]["grains"] == 300 and rec["settings"]["seed"] == 1 and rec["settings"]["ranks"] == 1
    assert rec["engine"].startswith("LAMMPS 22 Jul 2025") and rec["wall_s"] > 0
    assert rec["fit"]["global"]["log"]["c"] > 0
    assert "gyration 2/2" in stderr  # progress per gyration
    # 300 grains in a 10-diameter mould settle 3.6 diameters high: said, not hidden
    assert rec["rows"][0]["height_mm"] / (1e3 * rec["geometry"]["d_ref_m"]) < 4
    assert "only 3.6 grain diameters high" in stderr
    listed = json.loads(run("dem", "list", "--json").stdout)
    assert [r["run"] for r in listed] == [rec["run"]] and listed[0]["status"] == "stored"
    csv_rows = run("dem", "show", rec["run"], "--csv").stdout.strip().splitlines()
    assert csv_rows[0] == "gyration,phi,phi_core,height_mm,escaped,wall_s,cpu_s" and len(csv_rows) == 4
    assert 0 < rec["cpu_s_per_gyration"] and rec["rows"][2]["cpu_s"] > rec["rows"][1]["cpu_s"] > 0
    assert float(csv_rows[3].split(",")[1]) == pytest.approx(phi[2], rel=1e-7)
    assert not (run.db.parent / "store.db.dem" / rec["run"]).exists()  # work folder gone once stored


def test_same_seed_and_ranks_reproduce_and_an_interrupted_run_resumes(smoke, tmp_path):
    """A second run of the smoke scene, interrupted after gyration 1: N = 0 and 1 equal the
    first run's exactly; nothing is stored until 'dem resume' finishes it."""
    from labtool.dem.run import advance, create_run, load_state, work_root

    from labtool.store.db import connect

    _, first, _ = smoke
    run = Runner(tmp_path / "store.db")
    connect(run.db).close()
    engine = find_engine()
    settings = SceneSettings(grains=300, gyrations=2, seed=1)
    folder = create_run(work_root(run.db), "again", settings, engine)

    def stop_after_first(message):
        if "gyration 1/2" in message:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        advance(folder, engine, stop_after_first)
    state = load_state(folder)
    assert state.done == 1
    assert [r["phi"] for r in state.rows] == first["phi"][:2]  # bitwise
    listed = json.loads(run("dem", "list", "--json").stdout)
    assert listed == [{"run": "again", "status": "unfinished", "done_gyrations": 1, "gyrations": 2, "grains": 300}]
    assert run("dem", "show", "again", expect=1).stderr.startswith("labtool: no DEM run 'again'")
    resumed = json.loads(run("dem", "resume", "again", "--json").stdout)
    assert resumed["sessions"] == 2 and resumed["phi"][:2] == first["phi"][:2]
    assert resumed["phi"][2] == pytest.approx(first["phi"][2], abs=2e-3)
    assert resumed["escaped"] == 0 and not folder.exists()


def test_a_run_name_in_use_is_refused(smoke):
    run, rec, _ = smoke
    res = run("dem", "run", "--grains", "300", "--gyrations", "1", "--name", rec["run"], expect=1)
    assert "already stored" in res.stderr


# ---------------------------------------------------------------- files, import, the model

def _write_run_file(path, rec, **changes):
    data = json.loads(json.dumps(rec))
    data.update(changes)
    path.write_text(json.dumps(data))
    return path


def test_show_json_round_trips_through_import(smoke, tmp_path):
    run, rec, _ = smoke
    f = tmp_path / "one.json"
    f.write_text(run("dem", "show", rec["run"], "--json").stdout)
    other = Runner(tmp_path / "other.db")
    assert "imported 1 DEM run(s)" in other("dem", "import", str(f)).stdout
    back = json.loads(other("dem", "show", rec["run"], "--json").stdout)
    assert back["phi"] == rec["phi"] and back["fit"] == rec["fit"] and back["source"] == "one.json"
    assert "already stored" in other("dem", "import", str(f), expect=1).stderr


def test_a_bad_run_file_names_file_and_row_and_leaves_the_store_unchanged(smoke, tmp_path):
    run, rec, _ = smoke
    rows = json.loads(json.dumps(rec["rows"]))
    rows[1]["phi"] = 1.7
    good = _write_run_file(tmp_path / "good.json", rec, run="good-one")
    bad = _write_run_file(tmp_path / "bad.json", rec, run="bad-one", rows=rows)
    before = dump_store(run.db)
    res = run("dem", "import", str(good), str(bad), expect=1)
    assert f"{bad}: rows[1]: phi 1.7; expected a volume fraction between 0 and 1" in res.stderr
    assert dump_store(run.db) == before
    res = run("dem", "import", str(_write_run_file(tmp_path / "x.json", rec, format="csv")), expect=1)
    assert "key 'format' is 'csv'" in res.stderr


def test_the_shipped_sweep_imports_and_predict_takes_eq7_from_it(tmp_path):
    files = sorted(SWEEP.glob("*.json"))
    assert files, "sample_data/dem/ holds the shipped DEM sweep"
    run = Runner(tmp_path / "store.db")
    run("import", str(PAPER_RUN))
    run("dem", "import", str(SWEEP))
    listed = json.loads(run("dem", "list", "--json").stdout)
    assert len(listed) == len(files) and all(r["escaped"] == 0 for r in listed)
    assert all(r["phi_final"] > r["phi0"] for r in listed)
    name = listed[0]["run"]
    rec = json.loads(run("dem", "show", name, "--json").stdout)
    log = rec["fit"]["global"]["log"]
    out = json.loads(run("predict", "3N50", "--gyrations", "50", "--eq7-from-dem", name, "--json").stdout)
    assert out["eq7_source"]["run"] == name and out["eq7_source"]["kind"] == "dem"
    r = out["readings"]
    assert r["rp_a"] * r["rp_b"] == pytest.approx(log["c"], rel=1e-12) and r["rp_b"] == 1e-3
    assert r["rp_tau"] == pytest.approx(log["tau"], rel=1e-12)
    # Eq. 7 with B -> 0 is the run's log form: dphi_i within 1 % of c*ln(1 + t*/tau) at N = 50
    ts = t_star(50, 1e-3)
    assert rearrangement_group(ts, r["rp_a"], r["rp_b"], r["rp_tau"]) == pytest.approx(
        log["c"] * math.log1p(ts / log["tau"]), rel=0.01)
    paper = json.loads(run("predict", "3N50", "--gyrations", "50", "--json").stdout)
    assert out["eq7_source"] and paper["eq7_source"] is None
    assert paper["readings"]["rp_b"] == 0.17
    text = run("predict", "3N50", "--gyrations", "50", "--eq7-from-dem", name).stdout
    assert f"Eq. 7 from DEM run {name}" in text


def test_missing_engine_says_how_to_install(monkeypatch):
    import importlib.metadata

    from labtool.dem import engine as eng
    from labtool.errors import LabtoolError

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(eng.importlib.metadata, "version", missing)
    with pytest.raises(LabtoolError, match="LAMMPS is not installed; install the DEM engine with 'bash scripts/setup.sh'"):
        eng.find_engine()


def test_calibrate_with_eq7_from_a_dem_run_records_it_and_the_sheet_says_so(smoke, tmp_path):
    run, rec, _ = smoke
    run("import", str(PAPER_RUN))
    out = json.loads(run("calibrate", "--eq7-from-dem", rec["run"], "--activate-anyway", "--json").stdout)
    assert out["eq7_source"]["run"] == rec["run"]
    shown = json.loads(run("calibrations", "show", str(out["calibration"]["version"]), "--json").stdout)
    assert shown["settings"]["eq7_source"]["c"] == pytest.approx(rec["fit"]["global"]["log"]["c"], rel=1e-12)
    assert "rp_a" not in shown["settings"]["pooled"]  # Eq. 7 held from the run, not pooled
    html = tmp_path / "3N50.html"
    run("report", "3N50", "--format", "html", "--model-details", "-o", str(html))  # the rung is a model detail
    text = html.read_text()
    assert f"Eq. 7 from DEM run {rec['run']}" in text and "closed-form Eq. 4a" in text


def test_a_run_being_advanced_elsewhere_is_not_advanced_twice(tmp_path):
    import fcntl

    from labtool.dem.run import advance, create_run
    from labtool.errors import LabtoolError

    engine = find_engine()
    folder = create_run(tmp_path / "runs", "busy", SceneSettings(grains=50, gyrations=1), engine)
    with open(folder / "lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(LabtoolError, match="being advanced by another labtool process"):
            advance(folder, engine)


def test_a_mix_scene_takes_the_coarse_groups_of_its_gradation(store):
    from labtool.dem.run import mix_coarse_fraction
    from labtool.model.gradation import coarse_median_mm
    from labtool.store.imports import import_files
    from labtool.store.queries import load_mix

    import_files(store, [PAPER_RUN])
    pairs, d50c = mix_coarse_fraction(store, "3N50")
    g = load_mix(store, "3N50").gradation
    assert d50c == pytest.approx(coarse_median_mm(g.sieve_mm, g.pct_passing), rel=1e-12)
    assert sum(p for _, p in pairs) == pytest.approx(1.0, abs=1e-12)
    assert all(d > 2.36 for d, _ in pairs)
    # mass fractions of the coarse groups, renormalised: (P_i - P_i+1) over (100 - P_2.36)
    passing = dict(zip(g.sieve_mm, g.pct_passing))
    coarse = 100.0 - passing[2.36]
    assert pairs[-1][1] == pytest.approx((passing[4.75] - passing[2.36]) / coarse, rel=1e-9)
    geo, _ = build(SceneSettings(grains=200, spread=0.0, mix="3N50", gradation_mm=pairs, reference_d_mm=d50c))
    assert geo.d_ref_m == pytest.approx(2e-3, rel=1e-12) and geo.wall_d_m < 1e-3  # finer walls for finer grains
