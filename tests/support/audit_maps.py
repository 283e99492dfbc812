"""Maps the team's own tests never used, for the issue 17 audit (``tests/e2e/test_audit_outputs.py``): scenes of
solids (``rescuemap.arenas`` shapes: ramps at other slopes, steps of other heights, slabs at other clearances,
cavities of other sizes and shapes) turned into the map an ideal scan of them would give, and their truth.

The map of a scene (:func:`ideal_map`) is what a scan that saw every face of the air gives: a voxel whose centre
lies in a solid and that has a face-neighbour in the air is occupied (the solid's observed surface), a voxel of
air is free, and the inside of solids and of each ``unseen`` region (a cavity nobody looked into) is unknown. It
is built from the voxel centres, so the truth of each check is the geometry itself, not another map.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from rescuemap.arenas import Box, Shape
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.voxelmap import VoxelMap

P_OCC = 0.95
P_FREE = 0.05


def grid_centres(lo: Sequence[float], hi: Sequence[float], r: float) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Index of the lowest voxel (3,) and centres (nx, ny, nz, 3) of the voxels of resolution ``r`` filling the box
    ``lo``..``hi`` (metres)."""
    i0 = np.floor(np.asarray(lo, dtype=np.float64) / r + 1e-9).astype(np.int64)
    i1 = np.ceil(np.asarray(hi, dtype=np.float64) / r - 1e-9).astype(np.int64)
    axes = [(np.arange(a, b) + 0.5) * r for a, b in zip(i0, i1, strict=True)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return i0, np.stack([X, Y, Z], axis=-1)


def inside(shapes: Sequence[Shape], centres: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether each centre (..., 3) lies in one of ``shapes``."""
    flat = centres.reshape(-1, 3)
    out = np.zeros(flat.shape[0], dtype=bool)
    for s in shapes:
        # Only the points in the shape's bounds are asked (the exact distances are the cost).
        lo, hi = s.aabb()
        near = np.flatnonzero(np.all((flat >= lo - 1e-9) & (flat <= hi + 1e-9), axis=1) & ~out)
        out[near] |= s.contains(flat[near])
    return out.reshape(centres.shape[:-1])


def ideal_map(
    solids: Sequence[Shape],
    lo: Sequence[float],
    hi: Sequence[float],
    r: float,
    *,
    carved: Sequence[Shape] = (),
    unseen: Sequence[Shape] = (),
    method: str = "dumb",
    **metadata: object,
) -> VoxelMap:
    """The map of ``solids`` less what ``carved`` cuts out of them, in the box ``lo``..``hi`` at resolution ``r``
    (module docstring); the air inside ``unseen`` is left unknown. Outside the box nothing is known: the box's
    faces are not surfaces."""
    i0, c = grid_centres(lo, hi, r)
    solid = inside(solids, c)
    if carved:
        solid &= ~inside(carved, c)
    hidden = inside(unseen, c) & ~solid if unseen else np.zeros_like(solid)
    air = ~solid
    # A solid voxel is seen when a face-neighbour is observed air (a hidden cavity's walls are not seen from it).
    seen_air = air & ~hidden
    near_air = ndimage.binary_dilation(seen_air, structure=ndimage.generate_binary_structure(3, 1))
    occupied = solid & near_air
    free = seen_air
    known = occupied | free
    abc = np.argwhere(known)
    ijk = abc + i0
    p = np.where(occupied[known], P_OCC, P_FREE)
    m = VoxelMap(r, method, metadata=dict(metadata))
    keys = pack_keys(ijk)
    order = np.argsort(keys)
    m.update_voxels(keys[order], p[order])
    return m


def floor_slab(x: tuple[float, float], y: tuple[float, float], top_m: float, thick_m: float = 0.1) -> Box:
    """A floor whose top is at ``top_m``."""
    return Box(
        "floor",
        center=((x[0] + x[1]) / 2, (y[0] + y[1]) / 2, top_m - thick_m / 2),
        half_size=((x[1] - x[0]) / 2, (y[1] - y[0]) / 2, thick_m / 2),
    )


def ramp(name: str, x0: float, length_m: float, y: tuple[float, float], slope_deg: float, floor_m: float = 0.0) -> Box:
    """A solid ramp rising along +x from the floor at ``x0`` at ``slope_deg``: a box tilted about y whose top face
    starts on the floor at ``x0``, thick enough to reach into the floor under its whole length (no air below)."""
    a = math.radians(slope_deg)
    t = length_m * math.sin(a) + 0.1
    c, s = math.cos(a), math.sin(a)
    # Rotation about -y turns local +x up towards +z (pitch up).
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    centre = np.array([x0 + c * length_m / 2 + s * t / 2, (y[0] + y[1]) / 2, floor_m + s * length_m / 2 - c * t / 2])
    return Box(name, center=centre, rotation=rot, half_size=(length_m / 2, (y[1] - y[0]) / 2, t / 2))


def block(name: str, lo: Sequence[float], hi: Sequence[float]) -> Box:
    """An axis-aligned box from corner ``lo`` to corner ``hi``."""
    a, b = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return Box(name, center=(a + b) / 2, half_size=(b - a) / 2)


def hollow(name: str, lo: Sequence[float], hi: Sequence[float], wall_m: float) -> tuple[list[Box], Box]:
    """The six walls of a closed box from ``lo`` to ``hi`` with walls ``wall_m`` thick, and its cavity."""
    a, b = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    walls: list[Box] = []
    for axis in range(3):
        for side in (0, 1):
            w0, w1 = a.copy(), b.copy()
            if side == 0:
                w1[axis] = a[axis] + wall_m
            else:
                w0[axis] = b[axis] - wall_m
            walls.append(block(f"{name}_wall{axis}{side}", w0.tolist(), w1.tolist()))
    return walls, block(f"{name}_cavity", (a + wall_m).tolist(), (b - wall_m).tolist())


def column_truth(
    solids: Sequence[Shape], xy: NDArray[np.float64], r: float, z0: float, z1: float, dz: float = 0.004
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per column centred at ``xy`` (n, 2), the (lowest, highest) true ground and clearance over 3 x 3 points of
    its closed square (an edge may cross it; on a plane the corners are the extremes), from vertical profiles
    between ``z0`` and ``z1`` every ``dz``: the ground is the top of the lowest run of solid, the clearance the
    air above it up to the next solid (+inf if none)."""
    s = np.linspace(-r / 2 - 1e-3, r / 2 + 1e-3, 3)
    U, V = np.meshgrid(s, s)
    pts = (xy[:, None, :] + np.stack([U.ravel(), V.ravel()], axis=-1)[None]).reshape(-1, 2)
    zs = np.arange(z0, z1, dz)
    p = np.column_stack([np.repeat(pts, zs.size, axis=0), np.tile(zs, pts.shape[0])])
    solid = inside(solids, p).reshape(pts.shape[0], zs.size)
    first = np.argmax(solid, axis=1)
    # The first air above the lowest solid, then the first solid above that.
    above = np.arange(zs.size)[None, :] > first[:, None]
    air = ~solid & above
    gap = np.where(air.any(axis=1), np.argmax(air, axis=1), zs.size)
    roof = solid & (np.arange(zs.size)[None, :] >= gap[:, None])
    top = np.where(solid.any(axis=1), zs[np.minimum(gap, zs.size - 1)] - dz / 2, np.nan)
    ceiling = np.where(roof.any(axis=1), zs[np.argmax(roof, axis=1)] - dz / 2, np.inf)
    ground = top.reshape(xy.shape[0], -1)
    clear = (ceiling - top).reshape(xy.shape[0], -1)
    return (np.stack([ground.min(axis=1), ground.max(axis=1)], axis=1),
            np.stack([clear.min(axis=1), clear.max(axis=1)], axis=1))  # fmt: skip


def room(slope_deg: float, step_m: float, slab_clearance_m: float, floor_m: float = 0.0) -> list[Shape]:
    """A room of 3.2 x 2.4 m with its floor's top at ``floor_m``: a ramp of 1 m at ``slope_deg`` (x 0.4 m on, y
    0.2 to 0.9 m) up to a platform, a step field of three 0.5 m blocks ``step_m``, twice that and ``step_m``
    high (y 1.3 to 2.1 m), and a slab 0.08 m thick ``slab_clearance_m`` above the floor on one leg (x 2.2 to
    3.0 m, y 0.3 to 1.2 m)."""
    a = math.radians(slope_deg)
    z = floor_m
    end = 0.4 + math.cos(a)
    return [
        floor_slab((0.0, 3.2), (0.0, 2.4), z),
        ramp("ramp", 0.4, 1.0, (0.2, 0.9), slope_deg, z),
        block("platform", (end, 0.2, z - 0.05), (end + 0.3, 0.9, z + math.sin(a))),
        block("step_1", (0.4, 1.3, z - 0.05), (0.9, 2.1, z + step_m)),
        block("step_2", (0.9, 1.3, z - 0.05), (1.4, 2.1, z + 2 * step_m)),
        block("step_3", (1.4, 1.3, z - 0.05), (1.9, 2.1, z + step_m)),
        block("slab", (2.2, 0.3, z + slab_clearance_m), (3.0, 1.2, z + slab_clearance_m + 0.08)),
        block("leg", (2.2, 0.3, z - 0.05), (2.28, 1.2, z + slab_clearance_m)),
    ]
