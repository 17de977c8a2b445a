"""The gyratory scene for LAMMPS: grains, the particle mould, the top plate, and the input
script that prepares the sample under load and gyrates it (docs/dem.md).

SI units throughout (m, s, kg, Pa). The scene is built here in Python (grain sizes and
positions, wall spheres) and written as a LAMMPS data file; the input script only moves and
integrates. Same settings and seed give the same files, byte for byte.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from labtool.errors import InvalidInput

WALL_SPHERE_D_M = 1.0e-3
"""Diameter of the spheres that make the mould wall and the top plate [m], at most; smaller
(5/8 of the smallest grain) when the grains are finer than 1.6 mm."""

PLATE_CLEARANCE_D = 0.25
"""Gap between the top plate's perimeter ring and the mould's inner surface, in smallest
grain diameters (0.4 mm for 1.6 mm grains): without it the horizontal plate touches the
tilted mould, with much more a grain slips past."""


def wall_sphere_d_m(d_min_m: float) -> float:
    return min(WALL_SPHERE_D_M, 0.625 * d_min_m)

INSERT_PHI = 0.30
"""Volume fraction of the loose random insertion (counted over the volume the grain centres can
reach) before the plate compresses it [-]."""

CORE_OFFSET_D = 2.5
"""The core (bulk) region keeps this many mean grain diameters from every wall [-]."""

ATOM_GRAIN, ATOM_MOULD, ATOM_PLATE = 1, 2, 3


@dataclass(frozen=True)
class SceneSettings:
    """Everything that defines a DEM run; stored with the run as its provenance."""

    grains: int = 700
    gyrations: int = 20
    pressure_kpa: float = 600.0
    angle_deg: float = 1.25
    d_mm: float = 2.0
    spread: float = 0.2
    mix: str | None = None
    mould_diameters: float = 10.0
    friction: float = 0.5
    restitution: float = 0.5
    youngs_gpa: float = 5.0
    poisson: float = 0.3
    density_kg_m3: float = 2650.0
    period_s: float = 0.02
    seed: int = 1
    ranks: int = 1
    gradation_mm: tuple[tuple[float, float], ...] | None = field(default=None)
    """A mix's coarse size groups as (diameter mm, mass fraction) pairs, scaled to the scene."""
    reference_d_mm: float | None = None
    """The real grain size the scene stands for (a mix's d50c); None: d_mm. Sets Eq. 7's t*."""
    scene: str = "mould"
    """'mould': the particle mould that gyrates; 'periodic': a laterally periodic cell of the
    same cross-section between two rough plates, sheared by the gyration (no side wall)."""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["gradation_mm"] = [list(p) for p in self.gradation_mm] if self.gradation_mm else None
        if d["scene"] == "mould":  # a mould run keeps the form runs had before there was a choice
            del d["scene"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SceneSettings":
        """Settings from a dict (unknown keys dropped), not yet checked: see ``checked``."""
        d = {k: v for k, v in d.items() if k in cls.__dataclass_fields__}
        g = d.get("gradation_mm")
        if isinstance(g, list) and all(isinstance(p, list) for p in g):
            d["gradation_mm"] = tuple(tuple(p) for p in g)
        return cls(**d)

    @classmethod
    def checked(cls, d) -> "SceneSettings":
        """Settings read from disk or the store (state.json, a run file, a stored run): every
        field present, then ``check``. Raises ValueError naming the field."""
        if not isinstance(d, dict):
            raise ValueError(f"{_short(d)}: expected an object with the settings of a labtool DEM run")
        missing = [k for k in cls.__dataclass_fields__ if k not in d and k not in _DEFAULTED]
        if missing:
            raise ValueError(f"{', '.join(missing)} missing; expected every setting of a labtool DEM run")
        s = cls.from_dict(d)
        s.check()
        return s

    def check(self) -> None:
        """Refuse settings the scene cannot honour, naming the option: the one check of
        settings typed on the command line, read back from a run's state.json, imported
        from a run file or loaded from the store (types first, then ranges)."""
        problems = []
        for name, (kind, lo, hi, rule) in _RANGES.items():
            v = getattr(self, name)
            if v is None and name in _OPTIONAL:
                continue
            option = "--" + name.replace("_", "-") if name in _OPTIONS else name
            if not _is_number(v) or (kind is int and not isinstance(v, int)):
                problems.append(f"{option} {_short(v)}: expected {'an integer' if kind is int else 'a number'}, {rule}")
            elif not lo <= v <= hi or (name in _OPEN_LOW and v == lo) or (name in _OPEN_HIGH and v == hi):
                problems.append(f"{option} {_short(v)}: expected {rule}")
        if self.scene not in SCENES:
            problems.append(f"--scene {_short(self.scene)}: expected one of {', '.join(SCENES)}")
        if self.mix is not None:
            from labtool.importers.guards import id_problem

            bad = id_problem(self.mix) if isinstance(self.mix, str) and self.mix else "is not a mix id"
            if bad:
                problems.append(f"--mix {_short(self.mix)}: {bad}")
        if self.gradation_mm is not None:
            problems += _gradation_problems(self.gradation_mm)
        if problems:
            raise ValueError("; ".join(problems))


MAX_GRAINS = 10_000
"""Most grains of one scene: building it and measuring its core on a grid of 8 points per
grain diameter peak at 435 MB at this size (bench/dem_memory.py); a 700-grain gyration costs
about 12 CPU seconds, so 10,000 grains cost nearly 3 CPU minutes per gyration."""
MAX_GYRATIONS = 1000
MAX_SEED = 2 ** 32 - 1
MAX_GRADATION_GROUPS = 40

_RANGES = {  # field: (type, low, high, rule as the message says it)
    "grains": (int, 20, MAX_GRAINS, f"20 to {MAX_GRAINS:,}".replace(",", "")),
    "gyrations": (int, 1, MAX_GYRATIONS, f"1 to {MAX_GYRATIONS}"),
    "pressure_kpa": (float, 0, 5000, "0 < P <= 5000 kPa"),
    "angle_deg": (float, 0, 5, "0 to 5 degrees"),
    "d_mm": (float, 0.5, 10, "0.5 to 10 mm"),
    "spread": (float, 0, 0.5, "0 <= F < 0.5 (d uniform in [d(1-F), d(1+F)])"),
    "mould_diameters": (float, 4, 60, "4 to 60 grain diameters"),
    "friction": (float, 0, 2, "0 to 2"),
    "restitution": (float, 0.05, 0.95, "0.05 to 0.95"),
    "youngs_gpa": (float, 0.1, 1000, "0.1 to 1000 GPa"),
    "poisson": (float, 0, 0.5, "0 <= nu < 0.5"),
    "density_kg_m3": (float, 500, 20000, "500 to 20000 kg/m3"),
    "period_s": (float, 0.001, 2, "0.001 to 2 s of simulated time per gyration"),
    "seed": (int, 0, MAX_SEED, f"0 to {MAX_SEED}"),
    "ranks": (int, 1, 64, "1 to 64"),
    "reference_d_mm": (float, 0.5, 100, "0.5 to 100 mm (the real grain size the scene stands for)"),
}
_OPTIONS = {"grains", "gyrations", "pressure_kpa", "angle_deg", "d_mm", "spread", "mould_diameters", "friction",
            "period_s", "seed", "ranks", "reference_d_mm"}
_OPEN_LOW = {"pressure_kpa"}
_OPEN_HIGH = {"spread", "poisson"}
_OPTIONAL = {"reference_d_mm"}
_DEFAULTED = {"scene"}
"""Settings a run stored before they existed may lack: such a run has the default."""
SCENES = ("mould", "periodic")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _short(v) -> str:
    """A value as a message shows it: repr, cut to 40 characters."""
    text = f"{v:g}" if isinstance(v, float) and not isinstance(v, bool) else repr(v)
    return text if len(text) <= 40 else text[:40] + "…"


def _gradation_problems(groups) -> list[str]:
    if not isinstance(groups, (list, tuple)) or not 1 <= len(groups) <= MAX_GRADATION_GROUPS:
        return [f"gradation_mm {_short(groups)}: expected 1 to {MAX_GRADATION_GROUPS} (diameter mm, mass fraction) pairs"]
    for i, pair in enumerate(groups):
        if (not isinstance(pair, (list, tuple)) or len(pair) != 2 or not all(map(_is_number, pair))
                or not 0 < pair[0] <= 200 or not 0 < pair[1] <= 1):
            return [f"gradation_mm[{i}] {_short(pair)}: expected (diameter 0 to 200 mm, mass fraction 0 to 1)"]
    total = sum(p[1] for p in groups)
    if abs(total - 1) > 1e-6:
        return [f"gradation_mm: mass fractions sum to {total:.6g}; expected 1"]
    return []


@dataclass(frozen=True)
class Geometry:
    """Derived sizes of one scene [m]."""

    d_ref_m: float          # reference grain diameter (volume-weighted mean)
    d_min_m: float
    r_in_m: float           # mould inner radius (periodic: of the mould of the same cross-section)
    h_insert_m: float       # height of the loose column
    dt_s: float
    steps_per_gyration: int
    n_mould: int            # mould wall spheres (periodic: spheres of the bottom plate)
    n_plate: int            # top plate spheres
    wall_d_m: float = WALL_SPHERE_D_M


def geometry_problems(s: SceneSettings, g) -> list[str]:
    """What is wrong with a scene's geometry read back from disk (a run's state.json or a run
    file), against its checked settings ``s``: every size a finite number of the right type,
    and the derived ones (mould radius, wall spheres, time step, steps per gyration, sphere
    counts) what ``build`` derives from the grain sizes. The LAMMPS input is written from
    these numbers only."""
    if not isinstance(g, dict) or set(g) != set(Geometry.__dataclass_fields__):
        return [f"{_short(g)}: expected the keys {', '.join(Geometry.__dataclass_fields__)}"]
    problems = []
    for key in ("d_ref_m", "d_min_m", "r_in_m", "h_insert_m", "dt_s", "wall_d_m"):
        if not _is_number(g[key]) or not 0 < g[key] < 1:
            problems.append(f"{key} {_short(g[key])}: expected a length or time between 0 and 1 (m, s)")
    for key in ("steps_per_gyration", "n_mould", "n_plate"):
        if not isinstance(g[key], int) or isinstance(g[key], bool) or not 1 <= g[key] <= 10 ** 8:
            problems.append(f"{key} {_short(g[key])}: expected a whole number from 1 to 100000000")
    if problems:
        return problems
    d_lo = s.d_mm * 1e-3 * (1 - (0 if s.gradation_mm else s.spread)) * (1 - 1e-9)
    d_hi = s.d_mm * 1e-3 * (1 + (0 if s.gradation_mm else s.spread)) * (1 + 1e-9)
    if not d_lo <= g["d_ref_m"] <= d_hi or g["d_min_m"] > g["d_ref_m"] or (not s.gradation_mm and g["d_min_m"] < d_lo):
        return [f"d_ref_m {g['d_ref_m']:g}, d_min_m {g['d_min_m']:g}: expected grain sizes of --d-mm {s.d_mm:g} "
                f"(spread {s.spread:g})"]
    r_in, dw = 0.5 * s.mould_diameters * g["d_ref_m"], wall_sphere_d_m(g["d_min_m"])
    dt, steps = time_step(s, g["d_min_m"])
    for key, v in (("r_in_m", r_in), ("wall_d_m", dw), ("dt_s", dt)):
        if not math.isclose(g[key], v, rel_tol=1e-9):
            return [f"{key} {g[key]:g}: expected {v:g} (derived from the settings and grain sizes)"]
    if g["h_insert_m"] > 3000 * g["d_ref_m"]:
        return [f"h_insert_m {g['h_insert_m']:g}: expected a loose column under 3000 grain diameters"]
    if s.scene == "periodic":
        n_lower = n_upper = len(cell_plate_spheres(cell_side_m(r_in), 0.0, dw))
    else:
        n_ring, rings = _mould_rings(r_in, g["h_insert_m"], dw)
        n_lower, n_upper = n_ring * rings, len(plate_spheres(r_in, 0.0, dw, PLATE_CLEARANCE_D * g["d_min_m"]))
    for key, v in (("steps_per_gyration", steps), ("n_mould", n_lower), ("n_plate", n_upper)):
        if g[key] != v:
            return [f"{key} {g[key]}: expected {v} (derived from the settings and grain sizes)"]
    return []


def time_step(s: SceneSettings, d_min_m: float) -> tuple[float, int]:
    """(time step [s], steps per gyration): 0.12 of the Rayleigh time of the smallest grain,
    shortened so that a whole number of steps makes one gyration of ``period_s``."""
    steps = max(1, int(round(s.period_s / (0.12 * rayleigh_time_s(0.5 * d_min_m, s)))))
    return s.period_s / steps, steps


def grain_diameters_m(s: SceneSettings, rng: np.random.Generator) -> np.ndarray:
    """The grains' diameters [m], largest first.

    Monodisperse ± spread: d uniform in [d(1 − F), d(1 + F)]. A mix: sizes drawn from its
    coarse size groups with number weights psi_i/dbar_i³ (mass fractions turned into counts),
    log-uniform within a group's sieve interval (± half a sieve step), the whole set scaled
    so that the volume-weighted mean diameter is ``d_mm``.
    """
    n = s.grains
    if s.gradation_mm:
        dbar = np.array([p[0] for p in s.gradation_mm], dtype=float)
        psi = np.array([p[1] for p in s.gradation_mm], dtype=float)
        weights = psi / dbar ** 3
        weights /= weights.sum()
        group = rng.choice(len(dbar), size=n, p=weights)
        half_step = 0.5 * np.log(np.sqrt(2.0))  # standard sieves step by about sqrt(2)
        d = dbar[group] * np.exp(rng.uniform(-half_step, half_step, size=n))
        d *= s.d_mm / (np.sum(d ** 4) / np.sum(d ** 3))
        d *= 1e-3
    else:
        lo, hi = s.d_mm * (1 - s.spread), s.d_mm * (1 + s.spread)
        d = rng.uniform(lo, hi, size=n) * 1e-3 if s.spread > 0 else np.full(n, s.d_mm * 1e-3)
    return np.sort(d)[::-1]


def rayleigh_time_s(radius_m: float, s: SceneSettings) -> float:
    """Rayleigh wave time of a grain, the usual bound on the DEM time step [s]."""
    shear = s.youngs_gpa * 1e9 / (2 * (1 + s.poisson))
    return math.pi * radius_m * math.sqrt(s.density_kg_m3 / shear) / (0.1631 * s.poisson + 0.8766)


def _column_height(d: np.ndarray, r_in: float, side_m: float | None) -> float:
    """Height of the loose column [m] that holds the grains at INSERT_PHI over the area their
    centres reach (the mould less half a mean grain; a periodic cell all of its side²)."""
    area = side_m ** 2 if side_m is not None else np.pi * (r_in - 0.5 * float(d.mean())) ** 2
    return float(np.sum(np.pi * d ** 3 / 6)) / (INSERT_PHI * area)


def insert_grains(d: np.ndarray, r_in: float, rng: np.random.Generator, max_tries: int = 20000,
                  side_m: float | None = None) -> tuple[np.ndarray, float]:
    """Random sequential insertion of spheres (diameters d [m], largest first) in a cylinder
    of radius r_in, or (``side_m`` given) in a cell periodic in x and y over [0, side_m)², at
    the loose volume fraction INSERT_PHI. Returns (centres [m], height [m])."""
    height = _column_height(d, r_in, side_m)
    periodic = side_m is not None
    cell = float(d.max())
    side = side_m if side_m is not None else 0.0  # the periodic cell's side [m] (0: the mould)
    n_cells = max(1, int(side // cell)) if periodic else 0
    if periodic:
        cell = side / n_cells
    grid: dict[tuple[int, int, int], list[int]] = {}
    pos = np.empty((len(d), 3))
    gap = 0.02 * float(d.max())

    def key_of(p):
        if periodic:
            return (int(p[0] / cell) % n_cells, int(p[1] / cell) % n_cells, int(p[2] / cell))
        return (int((p[0] + r_in) / cell), int((p[1] + r_in) / cell), int(p[2] / cell))

    def neighbours(key):
        keys = {((key[0] + dx) % n_cells, (key[1] + dy) % n_cells, key[2] + dz) if periodic
                else (key[0] + dx, key[1] + dy, key[2] + dz)
                for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)}
        return (j for k in keys for j in grid.get(k, ()))

    for i, di in enumerate(d):
        ri = 0.5 * di
        for _ in range(max_tries):
            if periodic:
                p = np.array([rng.uniform(0, side), rng.uniform(0, side), rng.uniform(ri + gap, height - ri - gap)])
            else:
                rho = (r_in - ri - gap) * math.sqrt(rng.uniform())
                ang = rng.uniform(0, 2 * math.pi)
                p = np.array([rho * math.cos(ang), rho * math.sin(ang), rng.uniform(ri + gap, height - ri - gap)])
            key = key_of(p)
            ok = True
            for j in neighbours(key):
                delta = pos[j] - p
                if periodic:
                    delta[:2] -= side_m * np.round(delta[:2] / side_m)
                if np.sum(delta ** 2) < (ri + 0.5 * d[j] + gap) ** 2:
                    ok = False
                    break
            if ok:
                pos[i] = p
                grid.setdefault(key, []).append(i)
                break
        else:
            raise RuntimeError(f"could not insert grain {i + 1} of {len(d)} at phi {INSERT_PHI}")
    return pos, height


def _mould_rings(r_in: float, height: float, dw: float) -> tuple[int, int]:
    """(spheres per ring, rings) of the mould wall."""
    n_ring = int(math.floor(2 * math.pi * (r_in + 0.5 * dw) / dw))
    return n_ring, int(math.ceil((height + 2 * dw) / (dw * math.sqrt(3) / 2))) + 1


def mould_spheres(r_in: float, height: float, dw: float) -> np.ndarray:
    """Centres of the mould's wall spheres [m]: hex-staggered rings of touching spheres whose
    inner surface is the radius r_in, from the bottom plate to above the loose column."""
    rw = r_in + 0.5 * dw
    n_ring, rings = _mould_rings(r_in, height, dw)
    dz = dw * math.sqrt(3) / 2
    out = []
    for k in range(rings):
        offset = 0.5 * (k % 2) * 2 * math.pi / n_ring
        ang = offset + 2 * math.pi * np.arange(n_ring) / n_ring
        z = 0.5 * dw + k * dz
        out.append(np.column_stack([rw * np.cos(ang), rw * np.sin(ang), np.full(n_ring, z)]))
    return np.vstack(out)


def plate_spheres(r_in: float, z: float, dw: float, clearance: float) -> np.ndarray:
    """Centres of the top plate's spheres [m]: a hexagonal disk plus a perimeter ring whose
    outer surface stays ``clearance`` inside the mould."""
    r_ring = r_in - clearance - 0.5 * dw
    n_ring = int(math.floor(2 * math.pi * r_ring / dw))
    ang = 2 * math.pi * np.arange(n_ring) / n_ring
    pts = [np.column_stack([r_ring * np.cos(ang), r_ring * np.sin(ang)])]
    dy = dw * math.sqrt(3) / 2
    rows = int(math.ceil(r_ring / dy))
    for j in range(-rows, rows + 1):
        y = j * dy
        xs = np.arange(-r_ring, r_ring + dw, dw) + 0.5 * dw * (j % 2)
        keep = xs ** 2 + y ** 2 <= (r_ring - dw) ** 2
        pts.append(np.column_stack([xs[keep], np.full(int(keep.sum()), y)]))
    xy = np.vstack(pts)
    return np.column_stack([xy, np.full(len(xy), z)])


def cell_side_m(r_in: float) -> float:
    """Side of the periodic cell [m]: the square of the same cross-section as the mould of
    radius r_in (side = sqrt(pi)·r_in), so both scenes hold the same grains at the same height."""
    return math.sqrt(math.pi) * r_in


def cell_plate_spheres(side: float, z: float, dw: float) -> np.ndarray:
    """Centres of a rough plate that tiles the periodic cell [m]: a square lattice of spheres
    of diameter dw, as many per side as make the spacing at most dw (the gaps let no grain
    through: a square hole passes spheres below 0.41·dw)."""
    n = int(math.ceil(side / dw - 1e-9))
    c = (np.arange(n) + 0.5) * side / n
    gx, gy = np.meshgrid(c, c, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(n * n, z)])


def build(s: SceneSettings) -> tuple[Geometry, str]:
    """The scene's geometry and its LAMMPS data file text (atom style sphere)."""
    rng = np.random.default_rng(s.seed)
    d = grain_diameters_m(s, rng)
    d_ref = float(np.sum(d ** 4) / np.sum(d ** 3))
    r_in = 0.5 * s.mould_diameters * d_ref
    periodic = s.scene == "periodic"
    side = cell_side_m(r_in) if periodic else None
    column = _column_height(d, r_in, side)
    room = 1.1 * float(d.max())  # the largest grain and the insertion gaps
    if column < room:
        raise InvalidInput(f"--grains {s.grains}: too few grains for a mould of {s.mould_diameters:g} grain diameters "
                           f"(a loose column {column / d_ref:.2f} grain diameters high); expected at least "
                           f"{math.ceil(s.grains * room / column)} grains or a smaller --mould-diameters")
    try:
        pos, height = insert_grains(d, r_in, rng, side_m=side)
    except RuntimeError as exc:
        raise InvalidInput(f"--grains {s.grains}: {exc}; expected more grains or a larger --mould-diameters") from None
    dw = wall_sphere_d_m(float(d.min()))
    plate_z = height + 0.5 * dw + 0.05 * d_ref
    if periodic:  # the bottom plate's spheres touch z = 0 from below
        assert side is not None  # the periodic cell has a side
        lower = cell_plate_spheres(side, -0.5 * dw, dw)
        plate = cell_plate_spheres(side, plate_z, dw)
        xy = (0.0, side)
    else:
        lower = mould_spheres(r_in, height, dw)
        plate = plate_spheres(r_in, plate_z, dw, PLATE_CLEARANCE_D * float(d.min()))
        half = r_in + 2 * dw + 0.2 * s.mould_diameters * d_ref
        xy = (-half, half)
    dt, steps = time_step(s, float(d.min()))
    geo = Geometry(d_ref, float(d.min()), r_in, height, dt, steps, len(lower), len(plate), dw)
    lines = ["labtool gyratory scene", "",
             f"{len(d) + len(lower) + len(plate)} atoms", "3 atom types", "",
             f"{xy[0]:.9e} {xy[1]:.9e} xlo xhi", f"{xy[0]:.9e} {xy[1]:.9e} ylo yhi",
             f"{-3 * dw:.9e} {plate_z + 0.5 * height + 4 * dw:.9e} zlo zhi", "",
             "Atoms # sphere", ""]
    k = 0
    for kind, centres, diam in ((ATOM_GRAIN, pos, d), (ATOM_MOULD, lower, None), (ATOM_PLATE, plate, None)):
        for i, c in enumerate(centres):
            k += 1
            di = diam[i] if diam is not None else dw
            lines.append(f"{k} {kind} {di:.9e} {s.density_kg_m3:.6g} {c[0]:.9e} {c[1]:.9e} {c[2]:.9e}")
    return geo, "\n".join(lines) + "\n"


PREP_RAMP_S = 4e-3
"""The load on the top plate ramps from 0 to P over this time during preparation [s]."""

PREP_SPEED_M_S = 1.0
"""Terminal speed of the damped top plate under the full load during preparation [m/s]."""

PREP_SETTLED_M_S = 2e-3
"""Preparation ends once the top plate moves slower than this [m/s]."""

GYRATION_PLATE_SPEED_M_S = 4.0
"""During gyration the top plate's damping is set so its terminal speed under the load would
be this: it damps the plate's rattle without resisting the slow settlement [m/s]."""


def _materials(s: SceneSettings) -> str:
    """Contact law shared by grain-grain, grain-wall-sphere and grain-plane contacts."""
    return (f"hertz/material {s.youngs_gpa * 1e9:.6g} {s.restitution:.6g} {s.poisson:.6g} "
            f"tangential mindlin NULL 1.0 {s.friction:.6g} damping tsuji")


def input_script(s: SceneSettings, geo: Geometry, plugin_path: str, *, start_gyration: int = 0, restart_file: str | None = None,
                 centre_z_m: float | None = None) -> str:
    """LAMMPS input: preparation then gyrations 1..G (fresh), or gyrations k+1..G from the
    restart file written at the end of gyration k (resume). Prints one line
    ``LABTOOL_GYRATION k plate_z`` after each gyration k (k = 0 is the prepared sample) and
    writes ``grains_k.dump`` and ``gyration_k.restart`` before it.

    The mould scene gyrates the particle mould (plugin fix gyrate). The periodic scene has no
    side wall: x and y are periodic, and the bottom plate moves on a horizontal circle of
    radius H0·tan(alpha) (H0 the prepared height) under the top plate, which is free only
    along z: the sample is sheared by alpha in a direction that turns once per gyration, as
    the mould's tilt shears it, with the plates horizontal. Both ramp in over 1/4 gyration."""
    periodic = s.scene == "periodic"
    area = cell_side_m(geo.r_in_m) ** 2 if periodic else math.pi * geo.r_in_m ** 2
    load_n = s.pressure_kpa * 1e3 * area
    a = [
        "# labtool gyratory compaction scene (written by labtool.dem.scene)",
        "units si", "atom_style sphere", "atom_modify map array", f"boundary {'p p' if periodic else 'f f'} f",
        "newton off", "comm_modify vel yes", "processors * * 1",
    ]
    if not periodic:
        a.append(f"plugin load {plugin_path}")
    if restart_file is None:
        a += ["read_data scene.data", "fix x0 all property/atom d_x0 d_y0 d_z0 ghost no"]
    else:
        a += [f"read_restart {restart_file}", "fix x0 all property/atom d_x0 d_y0 d_z0 ghost no"]
    a += [
        f"group grains type {ATOM_GRAIN}", f"group mould type {ATOM_MOULD}", f"group plate type {ATOM_PLATE}",
        "pair_style granular", f"pair_coeff * * {_materials(s)}",
        f"neighbor {0.1 * geo.d_ref_m:.6g} bin",
        "neigh_modify delay 0 every 1 check yes exclude group mould mould exclude group plate plate "
        "exclude group mould plate",
        f"timestep {geo.dt_s:.9e}",
        "fix integrate grains nve/sphere",
        "fix gravity grains gravity 9.81 vector 0 0 -1",
        # periodic: a plane one sphere below the rough bottom plate only as a backstop
        f"fix bottom grains wall/gran granular {_materials(s)} zplane {f'{-geo.wall_d_m:.9e}' if periodic else '0.0'} NULL",
        "fix top plate rigid single force * off off on torque * off off off",
        "variable zp equal xcm(plate,z)", "variable vzp equal vcm(plate,z)",
        "thermo_style custom step time v_zp v_vzp", "thermo 1000000", "thermo_modify lost error norm no",
    ]
    per_atom_load = load_n / geo.n_plate
    if restart_file is None:
        a += [
            f"variable fz equal -{per_atom_load:.9e}*ternary(step*dt<{PREP_RAMP_S:.6g},step*dt/{PREP_RAMP_S:.6g},1.0)",
            "fix load plate addforce 0.0 0.0 v_fz",
            f"fix damp plate viscous {load_n / PREP_SPEED_M_S / geo.n_plate:.9e}",
            "variable k loop 1000",
            "label prepare",
            "run 2000",
            f"if \"$(step*dt) > {2 * PREP_RAMP_S:.6g} && $(abs(v_vzp)) < {PREP_SETTLED_M_S:.6g}\" then \"jump SELF prepared\"",
            "next k",
            "jump SELF prepare",
            "label prepared",
            "print \"LABTOOL_PREPARED $(step)\"",
            "unfix load", "unfix damp",
            "reset_timestep 0",
            "variable mx atom x", "variable my atom y", "variable mz atom z",
            "set group all d_x0 v_mx", "set group all d_y0 v_my", "set group all d_z0 v_mz",
            "velocity mould set 0.0 0.0 0.0",
        ]
    zc = centre_z_m if centre_z_m is not None else None
    a += [
        f"fix load plate addforce 0.0 0.0 {-per_atom_load:.9e}",
        f"fix damp plate viscous {load_n / GYRATION_PLATE_SPEED_M_S / geo.n_plate:.9e}",
    ]
    if zc is None:
        a += ["variable zc equal 0.5*(v_zp-0.5*%.9e)" % geo.wall_d_m, "variable zc0 equal ${zc}"]
    else:
        a += [f"variable zc0 equal {zc:.9e}"]
    alpha, ramp = math.radians(s.angle_deg), s.period_s / 4
    if periodic:
        # the shear: the bottom plate's offset r(t)·(cos wt, sin wt), r ramped to 2·zc·tan(alpha)
        w = 2 * math.pi / s.period_s
        a += [
            "variable t equal step*dt",
            f"variable r equal 2.0*${{zc0}}*{math.tan(alpha):.12e}*ternary(v_t<{ramp:.12e},v_t/{ramp:.12e},1.0)",
            f"variable rd equal ternary(v_t<{ramp:.12e},2.0*${{zc0}}*{math.tan(alpha):.12e}/{ramp:.12e},0.0)",
            f"variable dx equal v_r*cos({w:.12e}*v_t)", f"variable dy equal v_r*sin({w:.12e}*v_t)",
            f"variable vx equal v_rd*cos({w:.12e}*v_t)-v_r*{w:.12e}*sin({w:.12e}*v_t)",
            f"variable vy equal v_rd*sin({w:.12e}*v_t)+v_r*{w:.12e}*cos({w:.12e}*v_t)",
            "variable zero equal 0.0",
            "fix gyrate mould move variable v_dx v_dy v_zero v_vx v_vy v_zero",
        ]
    else:
        # true gyration (plugin fix gyrate, labtool/dem/plugin/fix_gyrate.cpp): the mould turns
        # by the tilt alpha(t) about the horizontal axis h(t) = (cos wt, sin wt, 0) through
        # (0, 0, zc); the axis precesses, the mould does not spin; tilt ramped over 1/4 gyration.
        a.append(f"fix gyrate mould gyrate {alpha:.12e} {s.period_s:.12e} {ramp:.12e} ${{zc0}}")
    a.append("print \"LABTOOL_CENTRE ${zc0}\"")
    if restart_file is None:
        a += ["write_dump grains custom grains_0.dump id x y z radius modify sort id",
              "write_restart gyration_0.restart",
              "print \"LABTOOL_GYRATION 0 ${zp}\""]
    if start_gyration < s.gyrations:
        a += [
            f"variable g loop {start_gyration + 1} {s.gyrations}",
            "label gyrate",
            f"run {geo.steps_per_gyration:d}",
            "write_dump grains custom grains_${g}.dump id x y z radius modify sort id",
            "write_restart gyration_${g}.restart",
            "print \"LABTOOL_GYRATION ${g} ${zp}\"",
            "next g",
            "jump SELF gyrate",
        ]
    return "\n".join(a) + "\n"
