"""The 2.5D terrain: for each column of voxels, the height of the ground, the step to each of its eight
neighbours, the slope and the overhead clearance (:class:`Terrain`, :func:`terrain`).

Columns are the cells of :mod:`rescuemap.analysis.projection` (row 0 the lowest y); every array is
(rows, cols), metres or radians, in ``world``.

**The ground of a column** (the compiled loop :func:`_columns`). Going up from the column's lowest occupied
voxel, its occupied voxels form *clusters*: two runs of occupied voxels belong to one cluster unless the
voxels between them include a free one (a ray passed between them). Where no ray passed, we cannot tell a gap
from the inside of a solid, so the runs are one object: the sparse hits on the side of a post are one post.
The ground is the height of the highest voxel of the lowest cluster; the **clearance** is the height from
there to the lowest voxel of the next cluster (+inf when none lies above, within the analysed box). Heights
are those of voxel centres: a surface anywhere inside a voxel is then off by half a voxel at most, and a
clearance by less than one voxel (top and bottom faces would be off by up to two). When free
voxels lie more than :data:`MIN_OVERHEAD_M` below the column's lowest occupied voxel, that voxel is overhead
(the underside of a slab, seen from beneath): the column has no ground of its own, and its clearance is
measured from the ground given to it by the filling below. (Less than that is within the sensors' error band,
and the voxel is taken as ground.)

**Filling** (project choice). IR rays hit the floor in sparse rows, so most columns hold no occupied voxel.
A column without ground takes the ground of the nearest column that has one (the nearest neighbour, which
keeps steps as sharp as they were seen, where interpolating would turn a post into a ramp), but never above
the voxel below the column's own lowest free voxel: the ground cannot be above space a ray crossed. It does so
if that column lies within ``fill_radius_m``; or within ``support_radius_m`` when that column's ground is the
floor (at most the floor's top) and the column's free space begins just above it (at most
:data:`MIN_OVERHEAD_M` above, not below): the rays bound for farther rows of hits pass just above the floor
between them, so that floor is seen to be free of anything taller. (Only the floor is carried that far: rays
passing over a column at some height say nothing of how high a neighbouring post is.) ``measured`` tells the
columns whose ground is their own.

**The overhead of a column without one** (project choice). A reading places its hit only within its error band
(2E, 0.04 m at 2 m: :func:`~rescuemap.analysis.evidence.error_band_m`), so an underside hit in one column is, as
far as the map can tell, as much over its neighbours within the band. A map whose line readings mark their end
voxel alone (the default model since session 11: ``line_band_share`` 0) holds one voxel per reading: a column
rarely holds both a floor hit and an underside hit, and without this its clearance would be +inf (nothing above)
under a slab the map saw. So a column with a ground and no overhead of its own takes the overhead of the nearest
column within ``overhead_radius_m`` that has one above its ground (:data:`OVERHEAD_RADIUS_M`, 2E at 2 m: two
columns at 0.02 m, none at 0.05 m, where one column holds the band); ``overhead_filled`` tells those columns.
(Within each column's own band, 2E at its distance, 0.02 to 0.03 m under the red arena's slab seen from 1 to
1.5 m, it took 6 to 8 columns' overheads there where 0.04 m takes 11 to 16, all within one voxel of the truth
within their band either way.)

**Steps** are ``ground[neighbour] - ground[column]`` (up is positive) towards the neighbours of
:data:`NEIGHBOURS`, NaN where either ground is unknown. **Slope**: the least-squares plane through the ground
heights within ``slope_radius_m`` of the column (at least a third of that disc known), ``atan`` of its
gradient's length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from rescuemap._jitcache import kernel
from rescuemap.checks import check_positive

from .voxelstates import FREE, OCCUPIED, VoxelStates

__all__ = [
    "FILL_RADIUS_M",
    "MIN_OVERHEAD_M",
    "NEIGHBOURS",
    "OVERHEAD_RADIUS_M",
    "SLOPE_RADIUS_M",
    "SUPPORT_RADIUS_M",
    "Terrain",
    "terrain",
]

_F64 = NDArray[np.float64]

#: The eight neighbours, (d_col, d_row) = (dx, dy) in cells: east first, then counter-clockwise (REP 103).
NEIGHBOURS = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
#: Project defaults: how far a column's ground fills its neighbours unconditionally, how far where free space
#: begins within MIN_OVERHEAD_M above it, and the radius of the slope's plane fit (about the Mapper's inscribed
#: radius: the robot tilts with the ground under its body, and over a smaller disc the voxels' steps of a
#: flat floor seen in two layers read as slopes of 10 to 25 degrees at 0.05 m).
FILL_RADIUS_M = 0.10
SUPPORT_RADIUS_M = 0.50
SLOPE_RADIUS_M = 0.25
#: Free space at least this far below a column's lowest occupied voxel makes that voxel overhead (project
#: default: twice the sensors' largest error, 0.05 m at 5 m, so that an error band is never taken for a roof).
MIN_OVERHEAD_M = 0.10
#: How far a column without an overhead of its own takes its neighbour's (project default: the sensors' error band
#: 2E at 2 m, ``2 * 0.01 * 2``; module docstring). Measured on the red arena's slab at 0.02 m (the default's IR maps,
#: noise seeds 7 and 8): within 0.04 m every such clearance is within one voxel of the truth within its band, within
#: 0.06 m 96-97 % and within 0.10 m 92-98 % (the underside slopes by 15.6 degrees: 0.028 m of height in 0.10 m).
OVERHEAD_RADIUS_M = 0.04


@kernel
def _columns(state: NDArray[np.int8], min_gap: int) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.int32]]:
    """Per column (nx, ny) of ``state`` (nx, ny, nz): the index of the ground's top voxel, of the lowest
    voxel of the cluster above it (or, where the lowest occupied voxel is overhead, of that voxel), and of the
    lowest free voxel; -1 where there is none (module docstring; ``min_gap`` is MIN_OVERHEAD_M in voxels)."""
    nx, ny, nz = state.shape
    ground = np.full((nx, ny), -1, np.int32)
    over = np.full((nx, ny), -1, np.int32)
    low_free = np.full((nx, ny), -1, np.int32)
    for a in range(nx):
        for b in range(ny):
            col = state[a, b]
            k0 = -1
            for k in range(nz):
                if col[k] == FREE and low_free[a, b] < 0:
                    low_free[a, b] = k
                if col[k] == OCCUPIED:
                    k0 = k
                    break
            if k0 < 0:
                continue
            lf = low_free[a, b]
            if lf >= 0 and k0 - lf >= min_gap:
                over[a, b] = k0
                continue
            top = k0
            k = k0
            while k < nz:
                while k < nz and col[k] == OCCUPIED:
                    top = k
                    k += 1
                free_seen = False
                while k < nz and col[k] != OCCUPIED:
                    if col[k] == FREE:
                        free_seen = True
                    k += 1
                if k < nz and free_seen:
                    over[a, b] = k
                    break
            ground[a, b] = top
    return ground, over, low_free


@dataclass(frozen=True, eq=False)
class Terrain:
    """The 2.5D layer of a map (module docstring). Arrays are (rows, cols) of the grid at ``origin_xy_m``.

    Attributes:
        ground_m: top of the ground, metres in ``world``; NaN where unknown.
        measured: whether the column's ground is its own (not filled from a neighbour).
        step_m: (8, rows, cols) ``ground[neighbour] - ground[column]`` for the neighbours of
            :data:`NEIGHBOURS`; NaN where either is unknown or off the grid.
        slope_rad: slope of the plane fitted to the ground around the column; NaN where too little is known.
        clearance_m: free height above the ground; +inf where nothing lies above (over the column or, where it has
            no overhead of its own, within ``overhead_radius_m``), NaN where the ground is unknown.
        resolution_m: edge of a column, metres.
        origin_xy_m: lower-left corner (x, y) of column (0, 0), metres.
        floor_m: height of the floor (:func:`~rescuemap.analysis.voxelstates.floor_height`).
        fill_radius_m, support_radius_m, slope_radius_m, overhead_radius_m: the parameters it was built with.
        overhead_filled: whether the column's overhead is a neighbour's (module docstring); None: not recorded
            (a terrain read from a file).
    """

    ground_m: _F64
    measured: NDArray[np.bool_]
    step_m: _F64
    slope_rad: _F64
    clearance_m: _F64
    resolution_m: float
    origin_xy_m: tuple[float, float]
    floor_m: float
    fill_radius_m: float = FILL_RADIUS_M
    support_radius_m: float = SUPPORT_RADIUS_M
    slope_radius_m: float = SLOPE_RADIUS_M
    overhead_radius_m: float = OVERHEAD_RADIUS_M
    overhead_filled: NDArray[np.bool_] | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return int(self.ground_m.shape[0]), int(self.ground_m.shape[1])

    @property
    def known(self) -> NDArray[np.bool_]:
        """Columns whose ground is known (their own or filled)."""
        return np.asarray(np.isfinite(self.ground_m))

    def max_step_m(self) -> _F64:
        """The largest step (either way) from each column to a neighbour with known ground; NaN if none."""
        steps = np.abs(self.step_m)
        out = np.full(self.shape, np.nan)
        any_known = np.any(np.isfinite(steps), axis=0)
        out[any_known] = np.nanmax(steps[:, any_known], axis=0)
        return out

    def cell_centers(self) -> _F64:
        """Centres (rows, cols, 2) of the columns, metres (x, y) in ``world``."""
        rows, cols = self.shape
        x0, y0 = self.origin_xy_m
        xs = x0 + (np.arange(cols) + 0.5) * self.resolution_m
        ys = y0 + (np.arange(rows) + 0.5) * self.resolution_m
        X, Y = np.meshgrid(xs, ys)
        return np.stack([X, Y], axis=-1)


def _steps(ground: _F64) -> _F64:
    rows, cols = ground.shape
    pad = np.full((rows + 2, cols + 2), np.nan)
    pad[1:-1, 1:-1] = ground
    out = np.empty((len(NEIGHBOURS), rows, cols))
    for n, (dx, dy) in enumerate(NEIGHBOURS):
        out[n] = pad[1 + dy : rows + 1 + dy, 1 + dx : cols + 1 + dx] - ground
    return out


def _slope(ground: _F64, resolution_m: float, radius_m: float) -> _F64:
    """Slope (rows, cols) of the least-squares plane through the known ``ground`` within ``radius_m``."""
    R = max(1, round(radius_m / resolution_m))
    off = np.arange(-R, R + 1)
    V, U = np.meshgrid(off, off, indexing="ij")  # kernels are indexed [d_row, d_col] = [dy, dx]
    disc = (U**2 + V**2 <= R * R).astype(np.float64)
    u = U * resolution_m * disc
    v = V * resolution_m * disc
    w = np.isfinite(ground).astype(np.float64)
    z = np.where(w > 0, ground, 0.0)

    def corr(a: _F64, k: _F64) -> _F64:
        return np.asarray(ndimage.correlate(a, k, mode="constant", cval=0.0))

    S, Su, Sv = corr(w, disc), corr(w, u), corr(w, v)
    Suu, Suv, Svv = corr(w, u * u), corr(w, u * v), corr(w, v * v)
    Sz, Suz, Svz = corr(z, disc), corr(z, u), corr(z, v)
    out = np.full(ground.shape, np.nan)
    enough = (max(6.0, disc.sum() / 3.0) <= S) & (w > 0)
    if not enough.any():
        return out
    M = np.stack([np.stack([Suu, Suv, Su], -1), np.stack([Suv, Svv, Sv], -1), np.stack([Su, Sv, S], -1)], -2)[enough]
    rhs = np.stack([Suz, Svz, Sz], -1)[enough]
    det = np.linalg.det(M)
    ok = np.abs(det) > 1e-12 * np.maximum(1.0, np.abs(M).max(axis=(1, 2))) ** 3
    sol = np.full((M.shape[0], 3), np.nan)
    if ok.any():
        sol[ok] = np.linalg.solve(M[ok], rhs[ok][..., None])[..., 0]
    out[enough] = np.arctan(np.hypot(sol[:, 0], sol[:, 1]))
    return out


def terrain(
    states: VoxelStates,
    *,
    fill_radius_m: float = FILL_RADIUS_M,
    support_radius_m: float = SUPPORT_RADIUS_M,
    slope_radius_m: float = SLOPE_RADIUS_M,
    min_overhead_m: float = MIN_OVERHEAD_M,
    overhead_radius_m: float = OVERHEAD_RADIUS_M,
) -> Terrain:
    """The 2.5D terrain of ``states`` (module docstring).

    Raises:
        ConfigError: ``slope_radius_m`` or ``min_overhead_m`` is not a finite number > 0, or a fill radius is
            not >= 0.
    """
    fill_radius_m = check_positive("fill_radius_m", fill_radius_m, allow_zero=True)
    support_radius_m = check_positive("support_radius_m", support_radius_m, allow_zero=True)
    overhead_radius_m = check_positive("overhead_radius_m", overhead_radius_m, allow_zero=True)
    slope_radius_m = check_positive("slope_radius_m", slope_radius_m)
    min_overhead_m = check_positive("min_overhead_m", min_overhead_m)
    r = states.resolution_m
    z0 = states.origin_ijk[2]
    gap = max(1, math.ceil(min_overhead_m / r - 1e-9))
    g_k, o_k, f_k = _columns(np.ascontiguousarray(states.state), gap)
    # Columns (nx, ny) to rows and columns (ny, nx).
    g_k, o_k, f_k = g_k.T, o_k.T, f_k.T
    measured = g_k >= 0
    # Heights are voxel centres: a surface anywhere in a voxel is then off by half a voxel at most, and a
    # clearance (centre to centre) by less than one voxel.
    ground = np.where(measured, (g_k + 0.5 + z0) * r, np.nan)
    overhead = np.where(o_k >= 0, (o_k + 0.5 + z0) * r, np.inf)
    # The lowest free voxel's centre; a filled ground is at most the centre of the voxel below it.
    low_free = np.where(f_k >= 0, (f_k + 0.5 + z0) * r, np.inf)
    reach = max(fill_radius_m, support_radius_m)
    if measured.any() and reach > 0:
        dist, (rows, cols) = ndimage.distance_transform_edt(~measured, return_indices=True)
        dist_m = dist * r
        nearest = ground[rows, cols]
        guess = np.minimum(nearest, low_free - r)
        # Supported: the nearest ground is floor, and carried here it lies just under the column's free space.
        above = low_free - nearest
        supported = (
            (dist_m <= support_radius_m + 1e-9)
            & (nearest <= states.floor_m)
            & (above >= r - 1e-9)
            & (above <= min_overhead_m + 1e-9)
        )
        fill = ~measured & ((dist_m <= fill_radius_m + 1e-9) | supported)
        ground[fill] = guess[fill]
    own = np.isfinite(overhead)
    borrowed = np.zeros(own.shape, dtype=bool)
    if own.any() and overhead_radius_m > 0:
        # The nearest column's overhead within the band, where it lies above this column's ground.
        dist, (rows, cols) = ndimage.distance_transform_edt(~own, return_indices=True)
        nearest = overhead[rows, cols]
        borrowed = ~own & np.isfinite(ground) & (dist * r <= overhead_radius_m + 1e-9) & (nearest > ground)
        overhead = np.where(borrowed, nearest, overhead)
    clearance = np.where(np.isfinite(ground), overhead - ground, np.nan)
    x0 = (states.origin_ijk[0]) * r
    y0 = (states.origin_ijk[1]) * r
    return Terrain(
        ground_m=ground,
        measured=measured,
        step_m=_steps(ground),
        slope_rad=_slope(ground, r, slope_radius_m),
        clearance_m=clearance,
        resolution_m=r,
        origin_xy_m=(x0, y0),
        floor_m=states.floor_m,
        fill_radius_m=fill_radius_m,
        support_radius_m=support_radius_m,
        slope_radius_m=slope_radius_m,
        overhead_radius_m=overhead_radius_m,
        overhead_filled=borrowed,
    )
