"""labtool dem --scene periodic: the laterally periodic cell without side walls, sheared by the
gyration, and the free Knight fit with confidence intervals (docs/dem.md).

One tiny periodic run (120 grains, 2 short gyrations) runs once per module.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from labtool.dem.analysis import layer_phi, snapshot
from labtool.dem.fit import fit_knight_free, t_star
from labtool.dem.scene import SceneSettings, build, cell_side_m, geometry_problems, input_script
from labtool.model.rearrangement import rearrangement_group

from conftest import Runner

TINY = dict(grains=120, gyrations=2, seed=3, mould_diameters=6.0, period_s=0.005, scene="periodic")


def _atoms(data: str) -> np.ndarray:
    rows = data.split("Atoms # sphere\n\n", 1)[1].strip().splitlines()
    return np.array([[float(v) for v in line.split()] for line in rows])


# ---------------------------------------------------------------- scene (no engine)

def test_the_periodic_scene_is_a_square_cell_of_the_mould_area_with_rough_plates_and_no_side_wall():
    s = SceneSettings(**TINY)
    geo, data = build(s)
    side = math.sqrt(math.pi) * geo.r_in_m
    assert cell_side_m(geo.r_in_m) == pytest.approx(side, rel=1e-15)
    assert side ** 2 == pytest.approx(math.pi * geo.r_in_m ** 2, rel=1e-12)  # the mould's cross-section
    assert f"{0.0:.9e} {side:.9e} xlo xhi" in data and f"{0.0:.9e} {side:.9e} ylo yhi" in data
    atoms = _atoms(data)
    grains, lower, upper = (atoms[atoms[:, 1] == k] for k in (1, 2, 3))
    assert len(grains) == 120
    # both plates: n x n lattices spaced at most one wall sphere, tiling the cell
    n = math.ceil(side / geo.wall_d_m - 1e-9)
    assert len(lower) == len(upper) == n * n == geo.n_mould == geo.n_plate
    assert np.allclose(lower[:, 6], -0.5 * geo.wall_d_m) and np.ptp(upper[:, 6]) == 0
    assert upper[0, 6] > grains[:, 6].max()
    spacing = np.diff(np.unique(lower[:, 4]))
    assert np.allclose(spacing, side / n) and side / n <= geo.wall_d_m
    # the grains are inside the cell and do not overlap, also across the periodic edges
    pos, r = grains[:, 4:7], grains[:, 2] / 2
    assert pos[:, :2].min() >= 0 and pos[:, :2].max() < side and (pos[:, 2] - r).min() > 0
    delta = pos[:, None, :] - pos[None, :, :]
    delta[..., :2] -= side * np.round(delta[..., :2] / side)
    gap = np.sqrt((delta ** 2).sum(-1)) - (r[:, None] + r[None, :])
    assert gap[~np.eye(len(r), dtype=bool)].min() > 0
    assert geometry_problems(s, geo.__dict__) == []


def test_the_periodic_input_is_periodic_in_x_and_y_with_a_shearing_bottom_plate_and_no_mould():
    s = SceneSettings(**TINY)
    geo, _ = build(s)
    text = input_script(s, geo, "/nowhere/fix_gyrate.so")
    assert "boundary p p f" in text.splitlines()
    assert "plugin load" not in text and " gyrate " not in text.replace("fix gyrate mould move", "")
    assert "fix gyrate mould move variable v_dx v_dy v_zero v_vx v_vy v_zero" in text
    # the load is P over the cell's area, shared by the top plate's spheres
    per_atom = s.pressure_kpa * 1e3 * cell_side_m(geo.r_in_m) ** 2 / geo.n_plate
    assert f"fix load plate addforce 0.0 0.0 {-per_atom:.9e}" in text
    # the shear offset grows to 2·zc·tan(alpha) = H0·tan(alpha) over a quarter gyration
    assert f"2.0*${{zc0}}*{math.tan(math.radians(1.25)):.12e}*ternary(v_t<{0.005 / 4:.12e}" in text
    mould = input_script(SceneSettings(**{**TINY, "scene": "mould"}), build(SceneSettings(**{**TINY, "scene": "mould"}))[0],
                         "/p/fix_gyrate.so")
    assert "boundary f f f" in mould and "plugin load /p/fix_gyrate.so" in mould and "move variable" not in mould


def test_a_setting_stored_before_the_scene_existed_reads_as_the_mould_and_a_bad_scene_is_refused():
    d = SceneSettings().to_dict()
    assert "scene" not in d  # a mould run is written as runs were before the choice existed
    assert SceneSettings.checked(d).scene == "mould"
    periodic = SceneSettings(scene="periodic").to_dict()
    assert periodic["scene"] == "periodic" and SceneSettings.checked(periodic).scene == "periodic"
    with pytest.raises(ValueError, match="--scene 'box': expected one of mould, periodic"):
        SceneSettings(scene="box").check()


def test_periodic_phi_is_the_grain_volume_over_the_cell_and_the_core_sees_grains_across_the_edge():
    # one sphere of radius 2 mm centred on the cell's corner, 4 mm up in a 20 mm high cell:
    # its four quarters all count; the core (2.5 d from the plates) holds it whole
    r_in = 10e-3 / math.sqrt(math.pi)  # side 10 mm
    grains = np.array([[1, 0.0, 0.0, 10e-3, 2e-3]])
    plate_z = 20e-3 + 0.5e-3
    snap = snapshot(grains, plate_z, r_in, 1e-3, 0.0, 10e-3, 1e-3, grid_per_d=8, periodic=True)
    sphere = 4 / 3 * math.pi * 2e-3 ** 3
    assert snap.phi == pytest.approx(sphere / (10e-3 ** 2 * 20e-3), rel=1e-12)
    assert snap.phi_core == pytest.approx(sphere / (10e-3 ** 2 * 15e-3), rel=0.05)
    assert snap.escaped == 0 and snap.height_mm == pytest.approx(20.0)
    layers = layer_phi(grains, 20e-3, r_in, 1e-3, None, 10e-3, periodic=True, layers=True)
    assert layers["near_wall"] == 0.0 and layers["wall_layer"] == 0.0 and layers["core_grains"] == 1.0


# ---------------------------------------------------------------- free Knight fit

def test_the_free_knight_fit_recovers_a_b_tau_and_gives_intervals_that_cover_them():
    n = np.arange(0, 151)
    ts = t_star(n, 1e-3)
    truth = rearrangement_group(ts, 0.06, 0.8, 200.0)
    noise = np.random.default_rng(7).normal(0, 2e-4, size=len(n))
    noise[0] = 0.0
    f = fit_knight_free(ts, truth + noise)
    assert f["status"] == "fitted"
    assert f["a_ci"][0] < 0.06 < f["a_ci"][1] and f["b_ci"][0] < 0.8 < f["b_ci"][1]
    assert f["tau_ci"][0] < 200.0 < f["tau_ci"][1]
    assert 0 < f["a_half_width_rel"] <= 0.30 and f["identifiable"]
    assert -1 < f["corr_ab"] < 0  # a larger A goes with a smaller B
    exact = fit_knight_free(ts, truth)
    assert exact["a"] == pytest.approx(0.06, rel=1e-6) and exact["b"] == pytest.approx(0.8, rel=1e-5)


def test_a_run_far_from_its_asymptote_leaves_a_unidentified():
    # ten gyrations of a curve whose B·ln(1 + t*/tau) stays small: A and B trade off
    n = np.arange(0, 11)
    ts = t_star(n, 1e-3)
    y = rearrangement_group(ts, 0.06, 0.15, 20.0) + np.random.default_rng(2).normal(0, 3e-4, size=len(n)) * (n > 0)
    f = fit_knight_free(ts, y)
    assert not f["identifiable"]
    assert f["a_half_width_rel"] is None or f["a_half_width_rel"] > 0.30 or f["status"] == "at_bound"


# ---------------------------------------------------------------- a tiny run (engine)

@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny periodic run interrupted after gyration 1, then resumed by the CLI."""
    from labtool.dem.engine import find_engine
    from labtool.dem.run import advance, create_run, load_state, work_root
    from labtool.store.db import connect

    db = tmp_path_factory.mktemp("demper") / "store.db"
    connect(db).close()
    engine = find_engine()
    folder = create_run(work_root(db), "tiny", SceneSettings(**TINY), engine)

    def stop_after_first(message):
        if "gyration 1/2" in message:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        advance(folder, engine, stop_after_first)
    state = load_state(folder)
    run = Runner(db)
    resumed = json.loads(run("dem", "resume", "tiny", "--json").stdout)
    return state, resumed, folder


def test_a_tiny_periodic_run_compacts_keeps_every_grain_and_resumes(tiny):
    state, rec, folder = tiny
    assert state.done == 1 and len(state.rows) == 2  # interrupted after gyration 1
    assert rec["settings"]["scene"] == "periodic" and rec["sessions"] == 2
    assert rec["phi"][:2] == [r["phi"] for r in state.rows]  # the first session's rows kept as they were
    phi = rec["phi"]
    assert len(phi) == 3 and phi[0] < phi[2]
    assert 0.45 < phi[0] < 0.70
    assert rec["escaped"] == 0 and all(r["escaped"] == 0 for r in rec["rows"])
    assert not folder.exists()  # stored whole, folder removed


def test_a_curve_that_saturates_faster_than_knights_law_is_held_at_the_bound_and_not_called_identified():
    # dphi = A·k·t*/(1 + k·t*): Knight's form reaches it only as B -> infinity with B/tau = k
    n = np.arange(0, 61)
    ts = t_star(n, 1e-3)
    y = 0.03 * (ts / 100.0) / (1 + ts / 100.0)
    f = fit_knight_free(ts, y)
    assert f["status"] == "at_bound" and f["at_bound"] == ["b"] and f["b_ci"] is None
    assert f["b"] / f["tau"] == pytest.approx(1 / 100.0, rel=1e-3)
    assert f["a"] == pytest.approx(0.03, rel=1e-3) and f["a_ci"][0] <= f["a"] <= f["a_ci"][1]
    assert not f["identifiable"]


def test_the_factor_sweep_is_twelve_periodic_runs_one_factor_at_a_time():
    import importlib.util

    from conftest import ROOT

    spec = importlib.util.spec_from_file_location("dem_sweep", ROOT / "scripts" / "dem_sweep.py")
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    plan = sweep.factor_plan(300, 20, 4.0)
    assert len(plan) == 12 and len({name for name, _ in plan}) == 12
    base = {s.seed: s for name, s in plan if name.startswith("factors-base-")}
    assert sorted(base) == [1, 2]
    for name, s in plan:
        assert s.scene == "periodic" and s.gyrations == 20 and s.pressure_kpa == 600
        changed = {k for k in ("angle_deg", "friction", "gradation_mm") if getattr(s, k) != getattr(base[s.seed], k)}
        expected = {"angle": {"angle_deg"}, "mu": {"friction"}, "nmas19": {"gradation_mm"}, "base": set()}
        assert changed == next(v for k, v in expected.items() if name.split("-")[1].startswith(k))
    wide = dict(plan)["factors-nmas19-s1"]
    assert max(p[0] for p in wide.gradation_mm) > 19 and wide.grains > 300  # raised to the base's height
    assert sweep.loose_height_d(wide) >= 0.98 * sweep.loose_height_d(base[1])


def test_the_shipped_long_periodic_run_imports_with_its_free_knight_fit(tmp_path):
    from conftest import SAMPLE

    run = Runner(tmp_path / "store.db")
    res = json.loads(run("dem", "import", str(SAMPLE / "dem" / "periodic"), "--json").stdout)
    assert sorted(res["imported"]) == ["periodic-200g-900-s1", "periodic-200g-s1"]
    rec = json.loads(run("dem", "show", "periodic-200g-s1", "--json").stdout)
    assert rec["settings"]["scene"] == "periodic" and rec["settings"]["gyrations"] == 100
    assert len(rec["phi"]) == 101 and rec["escaped"] == 0 and rec["sessions"] == 2  # interrupted once, resumed
    kf = rec["fit"]["global"]["knight_free"]  # recomputed from phi(N) on import
    n = np.arange(101)
    again = fit_knight_free(t_star(n, 0.5e-3 * rec["settings"]["d_mm"]), np.array(rec["phi"]) - rec["phi"][0])
    assert kf["a"] == pytest.approx(again["a"], rel=1e-9) and kf["status"] == again["status"]
    assert "Eq. 7 free: A" in run("dem", "show", "periodic-200g-s1").stdout


def test_the_shipped_900_gyration_run_finished_over_three_sittings_and_identifies_a(tmp_path):
    """The long periodic run: 900 whole gyrations made in three sittings (resumed twice), no
    grain escaped, and its free Knight fit, recomputed from phi(N) on import, identifies A by
    the 30 % rule; the asymptote it puts phi at lies beyond random close packing of spheres."""
    from conftest import SAMPLE

    run = Runner(tmp_path / "store.db")
    run("dem", "import", str(SAMPLE / "dem" / "periodic" / "periodic-200g-900-s1.json"))
    rec = json.loads(run("dem", "show", "periodic-200g-900-s1", "--json").stdout)
    assert rec["settings"]["gyrations"] == 900 and len(rec["phi"]) == 901 and rec["sessions"] == 3
    assert rec["escaped"] == 0
    n = np.arange(901)
    again = fit_knight_free(t_star(n, 0.5e-3 * rec["settings"]["d_mm"]), np.array(rec["phi"]) - rec["phi"][0])
    kf = rec["fit"]["global"]["knight_free"]
    assert kf["a"] == pytest.approx(again["a"], rel=1e-9) and again["identifiable"]
    assert again["a_half_width_rel"] <= 0.30
    assert rec["phi"][0] + again["a"] > 0.66  # beyond random close packing: a shape parameter, not a density
    assert max(rec["phi"]) < 0.66
    shown = run("dem", "show", "periodic-200g-900-s1").stdout
    options = f"--option rp_a={kf['a']:.4g} --option rp_b={kf['b']:.4g} --option rp_tau={kf['tau']:.4g}"
    assert f"calibrate with it: labtool calibrate {options}" in shown
    # the 100-gyration run's A is not identified: no such line
    run("dem", "import", str(SAMPLE / "dem" / "periodic" / "periodic-200g-s1.json"))
    assert "calibrate with it" not in run("dem", "show", "periodic-200g-s1").stdout
