"""The true geometry on the maps' grid: an arena's true surface voxels and the distance from every cell to them.

The arena's surfaces are sampled (every half a voxel) and voxelised on the map's grid; those are the *true
surface voxels*. The true surface lies within ``res * sqrt(3) / 2`` of its voxel's centre, so the distances are
those of the grid, not of the continuous surface.

**How it is built, and how fast**: the surface samples are voxelised by scattering them into a boolean grid
(its true cells, in C order, are the sorted unique voxels), and the distance grid is an exact Euclidean
distance transform (Felzenszwalb and Huttenlocher's lower envelope of parabolas, one pass per axis, compiled
with numba) of squared distances in whole voxels, which are integers and so exact; the metres are
``sqrt(d2) * res`` rounded to float32. It equals scipy's ``distance_transform_edt`` (used before: 7-8x
slower here, and needing three int32 index grids besides) to within one float32 rounding, 4e-7 m at the
distances of an arena; on the three arenas at 0.02 m and yellow at 0.01 m it came out bit-identical
(``tests/experiment/test_truth_grid.py`` pins it against scipy's and against the analytic distances of a box).

A truth is saved and loaded by :mod:`rescuemap.experiment.truthfile`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.arenas import Arena
from rescuemap.checks import check_array, check_range
from rescuemap.errors import ArrayError
from rescuemap.geometry.grid import indices_of, pack_keys, unpack_keys

__all__ = ["Bounds", "Truth"]

#: An axis-aligned box (lo (x, y, z), hi (x, y, z)) metres in ``world``.
Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]

#: Most cells of a truth grid (the yellow arena at 0.005 m has 5.5e8): a larger one is a corrupt shape.
MAX_CELLS = 1 << 32


@kernel
def _envelope_1d(
    f: NDArray[np.float64], out: NDArray[np.float64], v: NDArray[np.int64], z: NDArray[np.float64]
) -> None:
    """``out[q] = min_p f[p] + (q - p)**2`` over one line (n,) of squared distances, inf where there is no
    finite ``f``; ``v`` (n,) and ``z`` (n + 1,) are scratch. Every intersection of two parabolas is compared
    with whole numbers only, where float64 division of integers cannot land on the wrong side."""
    n = f.size
    k = -1
    for q in range(n):
        fq = f[q]
        if fq == np.inf:
            continue
        s = -np.inf
        while k >= 0:
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k]:
                k -= 1
            else:
                break
        k += 1
        v[k] = q
        z[k] = s if k > 0 else -np.inf
        z[k + 1] = np.inf
    if k < 0:
        out[:] = np.inf
        return
    j = 0
    for q in range(n):
        while z[j + 1] < q:
            j += 1
        d = q - v[j]
        out[q] = d * d + f[v[j]]


@kernel
def _distance_grid(surface: NDArray[np.bool_], resolution_m: float) -> NDArray[np.float32]:
    """Euclidean distance (nx, ny, nz) float32 metres from each cell centre to the nearest ``surface`` cell
    centre (inf everywhere if there is none): squared distances in voxels along z, then y, then x.

    The y and x lines are strided in memory; each (ny, nz) or (nx, nz) slab is copied transposed into a
    small buffer first, so that the lines are read from cache, not from all over a grid of 100 M cells.
    """
    nx, ny, nz = surface.shape
    d2 = np.empty((nx, ny, nz), dtype=np.float64)
    v = np.empty(max(nx, ny, nz), dtype=np.int64)
    z = np.empty(max(nx, ny, nz) + 1)
    f = np.empty(nz)
    g = np.empty(nz)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                f[k] = 0.0 if surface[i, j, k] else np.inf
            _envelope_1d(f, g, v, z)
            d2[i, j, :] = g
    slab = np.empty((nz, ny))
    line = np.empty(ny)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                slab[k, j] = d2[i, j, k]
        for k in range(nz):
            _envelope_1d(slab[k], line, v, z)
            slab[k, :] = line
        for j in range(ny):
            for k in range(nz):
                d2[i, j, k] = slab[k, j]
    out = np.empty((nx, ny, nz), dtype=np.float32)
    slab = np.empty((nz, nx))
    line = np.empty(nx)
    for j in range(ny):
        for i in range(nx):
            for k in range(nz):
                slab[k, i] = d2[i, j, k]
        for k in range(nz):
            _envelope_1d(slab[k], line, v, z)
            slab[k, :] = line
        for i in range(nx):
            for k in range(nz):
                out[i, j, k] = np.sqrt(slab[k, i]) * resolution_m
    return out


@dataclass(frozen=True, eq=False)
class Truth:
    """The true surface voxels of an arena on a grid of ``resolution_m`` inside ``bounds_m``.

    Attributes:
        arena, seed: which arena.
        resolution_m: the grid (that of the maps it judges).
        lo_index: (3,) int64 voxel index of the grid's first cell.
        surface_keys: (s,) sorted packed keys of the true surface voxels.
        distance_m: (nx, ny, nz) float32, distance from each cell's centre to the nearest true surface voxel
            centre, metres (Euclidean distance transform; inf everywhere if no surface voxel is in the grid).
    """

    arena: str
    seed: int
    resolution_m: float
    lo_index: NDArray[np.int64]
    surface_keys: NDArray[np.int64]
    distance_m: NDArray[np.float32]

    @classmethod
    def from_arena(cls, arena: Arena, resolution_m: float, bounds_m: Bounds, *, seed: int = 0) -> Truth:
        """Sample the arena's visible surfaces every ``resolution_m / 2`` (seeded) and voxelise them.

        Each sample is moved ``resolution_m / 20`` into its solid first, so that a face lying on a voxel
        boundary (the floor at z = 0) belongs to the voxel of the solid, not to the free voxel above it.

        Raises:
            ConfigError: ``resolution_m`` is outside [0.005, 1] m.
            ArrayError: ``bounds_m`` is not two finite (x, y, z) corners, lo before hi.
        """
        check_range("resolution_m", resolution_m, 0.005, 1.0)
        box = check_array("bounds_m", bounds_m, (2, 3))
        if not np.all(box[0] <= box[1]):
            raise ArrayError(f"bounds_m must be (lo, hi) with lo <= hi, got {box.tolist()}")
        pts, normals, _ = arena.sample_surface_with_normals(resolution_m / 2, np.random.default_rng(seed))
        pts = pts - normals * (resolution_m / 20)
        lo_i = indices_of(box[0], resolution_m)[0]
        hi_i = indices_of(box[1], resolution_m)[0]
        shape = tuple(int(v) for v in hi_i - lo_i + 1)
        idx = indices_of(pts, resolution_m) - lo_i
        inside = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
        idx = idx[inside]
        surface = np.zeros(shape, dtype=bool)
        surface[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        keys = np.sort(pack_keys(np.argwhere(surface) + lo_i))
        return cls(arena.name, arena.seed, float(resolution_m), lo_i.astype(np.int64), keys,
                   _distance_grid(surface, float(resolution_m)))  # fmt: skip

    @classmethod
    def from_surface(
        cls,
        arena: str,
        seed: int,
        resolution_m: float,
        lo_index: ArrayLike,
        shape: tuple[int, int, int],
        surface_keys: ArrayLike,
        *,
        distance_m: ArrayLike | None = None,
    ) -> Truth:
        """The truth of the surface voxels ``surface_keys`` (s,) on the grid of ``shape`` cells from voxel
        ``lo_index`` (3,) (what a truth file holds): the distance grid is computed from them, unless it is given
        as ``distance_m`` (a file of version 1 holds it).

        Raises:
            ConfigError: ``resolution_m`` is not within [0.005, 1] m.
            ArrayError: ``lo_index`` is not 3 integers, ``shape`` not 3 counts >= 1 (at most :data:`MAX_CELLS`
                cells), the keys are not strictly ascending or lie outside the grid, or ``distance_m`` is not
                a finite-or-inf grid of ``shape``.
        """
        check_range("resolution_m", resolution_m, 0.005, 1.0)
        lo = check_array("lo_index", lo_index, (3,), dtype=np.int64)
        size = check_array("shape", shape, (3,), dtype=np.int64)
        keys = check_array("surface_keys", surface_keys, (None,), dtype=np.int64)
        if size.min() < 1 or int(np.prod(size, dtype=np.float64)) > MAX_CELLS:
            raise ArrayError(f"shape must be 3 counts >= 1 of at most {MAX_CELLS} cells, got {size.tolist()}")
        grid = tuple(int(v) for v in size)
        idx = unpack_keys(keys) - lo
        if keys.size and (idx.min() < 0 or np.any(idx.max(0) >= size)):
            raise ArrayError(f"surface voxels outside the truth's grid {grid}")
        if keys.size > 1 and not np.all(np.diff(keys) > 0):
            raise ArrayError("surface keys are not strictly ascending")
        res = float(resolution_m)
        if distance_m is not None:
            dist = check_array("distance_m", distance_m, grid, dtype=np.float32, finite=False)
            if np.isnan(dist).any():
                raise ArrayError("distance_m must hold distances, not NaN")
            return cls(str(arena), int(seed), res, lo, keys, dist)
        surface = np.zeros(grid, dtype=bool)
        surface[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        return cls(str(arena), int(seed), res, lo, keys, _distance_grid(surface, res))

    @property
    def shape(self) -> tuple[int, int, int]:
        """Cells (nx, ny, nz) of the grid."""
        nx, ny, nz = self.distance_m.shape
        return (int(nx), int(ny), int(nz))

    def distance_at(self, keys: ArrayLike) -> NDArray[np.float64]:
        """Distance (n,) metres from voxels ``keys`` (n,) to the nearest true surface voxel (centre to centre);
        voxels outside the grid get the distance of the nearest cell plus the way there (an upper bound).

        Raises:
            ArrayError: ``keys`` is not a 1-D array of integers.
        """
        k = check_array("keys", keys, (None,), dtype=np.int64)
        idx = unpack_keys(k) - self.lo_index
        hi = np.array(self.distance_m.shape) - 1
        clipped = np.clip(idx, 0, hi)
        extra: NDArray[np.float64] = np.linalg.norm((idx - clipped).astype(np.float64), axis=1) * self.resolution_m
        near: NDArray[np.float64] = np.asarray(self.distance_m[clipped[:, 0], clipped[:, 1], clipped[:, 2]], np.float64)
        return near + extra
