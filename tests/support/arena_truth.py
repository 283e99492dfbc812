"""True geometry for the analysis checks (tests/analysis, the CLI's end-to-end test) from an arena's solids
(``contains``), and a small scene with voids.

A column of the map's grid covers a square; a step edge may run through it, so its truth is a range: the
lowest and highest true value over points of its closed square (5 x 5, reaching 1 mm past its edges, where a
face lying on a voxel boundary is hit from either side).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rescuemap.analysis.voids import void_regions
from rescuemap.analysis.voxelstates import FREE, OCCUPIED, UNKNOWN, VoxelStates
from rescuemap.arenas import Arena, Box, NamedPosition

_DZ = 0.002


def square_points(xy: NDArray[np.float64], r: float) -> NDArray[np.float64]:
    """Points (n, 25, 2) over the closed squares of the columns centred at ``xy`` (n, 2)."""
    s = np.linspace(-r / 2 - 1e-3, r / 2 + 1e-3, 5)
    U, V = np.meshgrid(s, s)
    return xy[:, None, :] + np.stack([U.ravel(), V.ravel()], axis=-1)[None]


def _solid_columns(arena: Arena, pts: NDArray[np.float64], z0: float, z1: float) -> NDArray[np.bool_]:
    zs = np.arange(z0, z1, _DZ)
    flat = pts.reshape(-1, 2)
    p = np.column_stack([np.repeat(flat, zs.size, axis=0), np.tile(zs, flat.shape[0])])
    return arena.contains(p).reshape(flat.shape[0], zs.size)


def true_tops(arena: Arena, xy: NDArray[np.float64], r: float, z_cap: float = 0.6) -> NDArray[np.float64]:
    """(n, 2) lowest and highest top of the solids under ``z_cap`` over each column's square."""
    pts = square_points(xy, r)
    solid = _solid_columns(arena, pts, -0.1, z_cap)[:, ::-1]  # from z_cap down
    first = np.argmax(solid, axis=1)
    top = z_cap - first * _DZ
    top = np.where(solid.any(axis=1), top, np.nan).reshape(pts.shape[:2])
    return np.stack([np.nanmin(top, axis=1), np.nanmax(top, axis=1)], axis=1)


def true_clearances(arena: Arena, xy: NDArray[np.float64], r: float, z_top: float = 1.0) -> NDArray[np.float64]:
    """(n, 2) lowest and highest free height above the ground over each column's square: the gap above the
    lowest stack of solids (solids closer than ``r`` are one stack), +inf if nothing lies above it."""
    pts = square_points(xy, r)
    solid = _solid_columns(arena, pts, -0.1, z_top)
    merge = math.ceil(r / _DZ)
    out = np.full(solid.shape[0], np.inf)
    for n, s in enumerate(solid):
        k = int(np.argmax(s))
        while True:
            run = np.argmax(~s[k:])
            if not (~s[k:]).any():
                break
            g = k + int(run)
            if not s[g:].any():
                break
            k = g + int(np.argmax(s[g:]))
            if k - g >= merge:
                out[n] = (k - g) * _DZ
                break
    c = out.reshape(pts.shape[:2])
    return np.stack([c.min(axis=1), c.max(axis=1)], axis=1)


def truth_states(arena: Arena, lo: tuple[float, float, float], hi: tuple[float, float, float], r: float,
                 floor_m: float) -> VoxelStates:  # fmt: skip
    """The arena's solids as voxel states on the grid of resolution ``r`` in the box ``lo``..``hi``: a voxel
    whose centre lies in a solid is occupied, every other one unknown (nothing observed: only the box's sides
    and top are a way out)."""
    i0 = np.floor(np.asarray(lo) / r).astype(int)
    i1 = np.ceil(np.asarray(hi) / r).astype(int)
    shape = tuple(int(v) for v in i1 - i0)
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1).reshape(-1, 3)
    solid = arena.contains((grid + i0 + 0.5) * r).reshape(shape)
    state = np.where(solid, OCCUPIED, UNKNOWN).astype(np.int8)
    return VoxelStates(state, (int(i0[0]), int(i0[1]), int(i0[2])), r, floor_m)


TrueVoid = tuple[NDArray[np.int64], float, NDArray[np.float64]]


def true_voids(arena: Arena, lo: tuple[float, float, float], hi: tuple[float, float, float], r: float,
               closing_m: float, floor_m: float = 0.0) -> list[TrueVoid]:  # fmt: skip
    """The enclosed empty spaces of the arena in the box, by the map's definition of a void applied to the truth,
    largest first: for each, its voxels' indices (n, 3) on the grid of resolution ``r``, its volume (m^3) and
    its centroid (3,)."""
    states = truth_states(arena, lo, hi, r, floor_m)
    out = []
    for abc in void_regions(states, closing_m=closing_m, min_volume_m3=0.0):
        ijk = abc + np.asarray(states.origin_ijk)
        out.append((ijk, abc.shape[0] * r**3, (ijk.mean(axis=0) + 0.5) * r))
    return out


def seen_into(states: VoxelStates, ijk: NDArray[np.int64]) -> int:
    """How many of the voxels ``ijk`` (n, 3; the map's grid) the map ``states`` holds as observed free."""
    ab = ijk - np.asarray(states.origin_ijk)
    ok = np.all((ab >= 0) & (ab < np.asarray(states.shape)), axis=1)
    return int((states.state[ab[ok, 0], ab[ok, 1], ab[ok, 2]] == FREE).sum())


# ------------------------------------------------------------------------------------------------ the tents


def _tent(name: str, cx: float, cy: float, *, slot_m: float = 0.0) -> list[Box]:
    """An A-frame of two panels at 45 degrees (ridge 0.4 m high along x, 1 m long, feet 0.8 m apart), closed at
    both ends; the west end has a vertical slot ``slot_m`` wide in its middle (none if 0)."""
    h, length, t = 0.4, 1.0, 0.04
    slant = h * math.sqrt(2)
    shapes = []
    for side in (1, -1):
        y_axis = np.array([0.0, side, -1.0]) / math.sqrt(2)  # down the slope
        z_axis = np.array([0.0, side, 1.0]) / math.sqrt(2)  # the outward normal
        rot = np.column_stack([[side, 0.0, 0.0], y_axis, z_axis])
        c = np.array([cx, cy + side * h / 2, h / 2]) + z_axis * t / 2
        shapes.append(Box(f"{name}_panel_{side:+d}", center=tuple(c), half_size=(length / 2, slant / 2 + t, t / 2),
                          rotation=rot, kind="panel"))  # fmt: skip
    half_w, half_h = h + t, h / 2 + t / 2
    for sx in (-1, 1):
        x = cx + sx * (length / 2 + t / 2)
        if sx < 0 and slot_m > 0:
            w = (half_w - slot_m / 2) / 2  # half width of each side piece
            shapes.extend(Box(f"{name}_end_w{sy:+d}", center=(x, cy + sy * (slot_m / 2 + w), h / 2),
                              half_size=(t / 2, w, half_h), kind="wall") for sy in (-1, 1))  # fmt: skip
            shapes.append(Box(f"{name}_end_w_sill", center=(x, cy, 0.025), half_size=(t / 2, slot_m / 2, 0.025),
                              kind="wall"))  # fmt: skip
            shapes.append(Box(f"{name}_end_w_head", center=(x, cy, 0.37), half_size=(t / 2, slot_m / 2, 0.07),
                              kind="wall"))  # fmt: skip
        else:
            shapes.append(Box(f"{name}_end_{sx:+d}", center=(x, cy, h / 2), half_size=(t / 2, half_w, half_h),
                              kind="wall"))  # fmt: skip
    return shapes


def tents() -> Arena:
    """A room with two tents (voids of about 0.16 m^3 each): ``closed`` at y = 1 m, and ``slot`` at y = -1 m,
    whose west end has a slot 0.08 m wide (narrower than twice the voids' closing: enclosed all the same) that
    the robot at position 1 looks through; four positions around them."""
    shapes = [Box("floor", center=(0, 0, -0.05), half_size=(3.0, 3.7, 0.05), material="floor", kind="floor")]
    for n, (c, h) in enumerate([((0, 3.21, 0.6), (2.5, 0.01, 0.6)), ((0, -3.21, 0.6), (2.5, 0.01, 0.6)),
                                ((2.51, 0, 0.6), (0.01, 3.2, 0.6)), ((-2.51, 0, 0.6), (0.01, 3.2, 0.6))]):  # fmt: skip
        shapes.append(Box(f"wall_{n}", center=c, half_size=h, kind="wall"))
    shapes += _tent("closed", 0.0, 1.0)
    shapes += _tent("slot", 0.0, -1.0, slot_m=0.08)
    positions = [
        NamedPosition("1", -1.6, -1.0, 0.0, "west of the slotted tent, looking east through its slot"),
        NamedPosition("2", 1.6, 0.0, math.pi, "east, looking west"),
        NamedPosition("3", 0.0, 2.6, -math.pi / 2, "north, looking south"),
        NamedPosition("4", 0.0, -2.6, math.pi / 2, "south, looking north"),
        NamedPosition("5", -1.6, 1.0, 0.0, "west of the closed tent, looking east"),
    ]
    return Arena("tents", 0, "two tents, one closed, one with a slot", shapes, positions, extent=(-2.5, -3.2, 2.5, 3.2))
