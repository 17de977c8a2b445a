"""What a DEM snapshot says: volume fraction of the whole sample and of its core, and the
grains that left the mould (docs/dem.md).

phi = sum(V_grain) / (pi·R_in²·H / cos(alpha)), H = top plate's lower surface − bottom plate
(z = 0), alpha the mould's tilt at that moment: the tilted mould cut by two horizontal plates
holds pi·R_in²·H/cos(alpha). The core keeps CORE_OFFSET_D reference diameters from the mould
wall and both plates; its phi is measured on a grid of points (the fraction inside a grain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .scene import CORE_OFFSET_D, cell_side_m


@dataclass(frozen=True)
class Snapshot:
    phi: float
    phi_core: float | None
    height_mm: float
    escaped: int


def read_dump(path: Path) -> np.ndarray:
    """Columns id, x, y, z, radius [m] of a LAMMPS ``write_dump ... custom id x y z radius``."""
    lines = Path(path).read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS")) + 1
    return np.loadtxt(lines[start:], ndmin=2)


def mould_axis(alpha_rad: float) -> np.ndarray:
    """Unit axis of the mould at the end of a whole gyration: the tilt axis is then h = x."""
    return np.array([0.0, -math.sin(alpha_rad), math.cos(alpha_rad)])


def _covered(pos: np.ndarray, rad: np.ndarray, pts: np.ndarray, lo: np.ndarray, h: float) -> np.ndarray:
    """Which points of the regular grid ``pts`` (spacing h, first point lo) lie inside a grain."""
    covered = np.zeros(pts.shape[:3], dtype=bool)
    shape = np.array(pts.shape[:3])
    for c, r in zip(pos, rad):
        i0 = np.maximum(np.floor((c - r - lo) / h).astype(int), 0)
        i1 = np.minimum(np.ceil((c + r - lo) / h).astype(int) + 1, shape)
        if np.any(i1 <= i0):
            continue
        block = pts[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]]
        covered[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]] |= np.sum((block - c) ** 2, axis=-1) < r * r
    return covered


def _periodic_images(pos: np.ndarray, rad: np.ndarray, side: float) -> tuple[np.ndarray, np.ndarray]:
    """The grains wrapped into [0, side)² and their images across the x and y edges that
    reach into the cell."""
    p = pos.copy()
    p[:, :2] %= side
    reach = float(rad.max())
    ps, rs = [p], [rad]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == sy == 0:
                continue
            q = p + np.array([sx * side, sy * side, 0.0])
            near = ((q[:, 0] > -reach) & (q[:, 0] < side + reach) & (q[:, 1] > -reach) & (q[:, 1] < side + reach))
            ps.append(q[near])
            rs.append(rad[near])
    return np.vstack(ps), np.concatenate(rs)


def _wall_distance(pts: np.ndarray, height: float, r_in_m: float, axis: np.ndarray | None, centre_z_m: float):
    """Distance of points to the nearest wall [m] and whether they are inside the sample: the
    plates z = 0 and z = height and, in the mould (``axis`` given), the tilted cylinder."""
    z = pts[..., 2]
    dist = np.minimum(z, height - z)
    inside = (z >= 0) & (z <= height)
    if axis is not None:
        rel = pts - np.array([0.0, 0.0, centre_z_m])
        radial = np.linalg.norm(rel - (rel @ axis)[..., None] * axis, axis=-1)
        dist = np.minimum(dist, r_in_m - radial)
        inside &= radial <= r_in_m
    return dist, inside


def snapshot(grains: np.ndarray, plate_z_m: float, r_in_m: float, d_ref_m: float, alpha_rad: float,
             centre_z_m: float, wall_d_m: float, grid_per_d: int = 8, periodic: bool = False) -> Snapshot:
    """phi, phi_core and escaped grains of one dump (``grains`` as from read_dump); ``periodic``:
    the laterally periodic cell of side sqrt(pi)·r_in (no side wall, plates horizontal)."""
    pos, rad = grains[:, 1:4], grains[:, 4]
    height = plate_z_m - 0.5 * wall_d_m
    volume = float(np.sum(4.0 / 3.0 * np.pi * rad ** 3))
    if periodic:
        side = cell_side_m(r_in_m)
        phi = volume / (side ** 2 * height)
        escaped = int(np.sum((pos[:, 2] < 0) | (pos[:, 2] > plate_z_m)))
        return Snapshot(phi=phi, phi_core=layer_phi(grains, height, r_in_m, d_ref_m, None, centre_z_m,
                                                    grid_per_d, periodic=True)["core"],
                        height_mm=height * 1e3, escaped=escaped)
    phi = volume / (math.pi * r_in_m ** 2 * height / math.cos(alpha_rad))
    axis = mould_axis(alpha_rad)
    rel = pos - np.array([0.0, 0.0, centre_z_m])
    radial = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    escaped = int(np.sum((pos[:, 2] < 0) | (pos[:, 2] > plate_z_m) | (radial > r_in_m + 0.5 * wall_d_m)))
    return Snapshot(phi=phi, phi_core=layer_phi(grains, height, r_in_m, d_ref_m, axis, centre_z_m, grid_per_d)["core"],
                    height_mm=height * 1e3, escaped=escaped)


def layer_phi(grains: np.ndarray, height: float, r_in_m: float, d_ref_m: float, axis: np.ndarray | None,
              centre_z_m: float, grid_per_d: int = 8, periodic: bool = False, layers: bool = False) -> dict:
    """Volume fractions measured on a grid of ``grid_per_d`` points per reference diameter:
    ``core``, the region CORE_OFFSET_D diameters from every wall (None when the sample has
    none); with ``layers``, also ``wall_layer``, the region within one diameter of a wall,
    and ``near_wall``, the fraction of grains whose centre is within one diameter of a wall."""
    pos, rad = grains[:, 1:4], grains[:, 4]
    off = CORE_OFFSET_D * d_ref_m
    h = d_ref_m / grid_per_d
    if periodic:
        side = cell_side_m(r_in_m)
        xs = np.arange(h / 2, side, h)
        ys = xs
        pos, rad = _periodic_images(pos, rad, side)
    else:
        extent = r_in_m if layers else r_in_m - off
        xs = ys = np.arange(-extent, extent + h / 2, h)
    zs = np.arange(0.0 if layers else off, (height if layers else height - off) + h / 2, h)
    out: dict = {"core": None}
    has_core = height - off > off and (periodic or r_in_m - off > 0)
    if not (has_core or layers):
        return out
    gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
    pts = np.stack([gx, gy, gz], axis=-1)
    dist, inside = _wall_distance(pts, height, r_in_m, axis, centre_z_m)
    covered = _covered(pos, rad, pts, np.array([xs[0], ys[0], zs[0]]), h)
    core = inside & (dist >= off - 1e-12)
    if has_core and core.any():
        out["core"] = float((covered & core).sum() / core.sum())
    if layers:
        shell = inside & (dist < d_ref_m)
        out["wall_layer"] = float((covered & shell).sum() / shell.sum())
        own = grains[:, 1:4].copy()
        if periodic:
            own[:, :2] %= cell_side_m(r_in_m)
        gdist, _ = _wall_distance(own, height, r_in_m, axis, centre_z_m)
        out["near_wall"] = float(np.mean(gdist < d_ref_m))
        out["core_grains"] = float(np.mean(gdist >= off))
    return out
