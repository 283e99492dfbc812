"""Ray casting through a map: the first voxel above a threshold along each ray, as OctoMap's ``castRay``.

A ray walks the grid voxel by voxel (Amanatides & Woo with OctoMap's tie rule, as the IR line of
:mod:`rescuemap.mapping.sensor_model`), from the voxel of its origin on, and stops at the first voxel whose stored
value is above the threshold's, or when the next voxel begins beyond ``max_range`` metres from the origin.
Voxels the map does not hold (unknown) are passed through, as OctoMap's ``castRay(..., ignoreUnknownCells=True)``;
a ray whose origin voxel is occupied hits it at distance 0.

A ray looks each brick it enters up once. A brick the map does not hold, or whose largest value is not above the
threshold (free space: :meth:`~rescuemap.mapping.store.VoxelStore.brick_max`, computed at the first cast after a
change), is stepped through without reading its voxels: the walk and its result are those of the voxel-by-voxel
walk, at a few integer steps a voxel.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from rescuemap._jitcache import kernel
from rescuemap.geometry.grid import BITS, OFFSET
from rescuemap.mapping.store import BRICK_MASK, StoreArrays, brick_of, shard_of, value_in

__all__ = ["RayHits", "cast_rays"]


class RayHits(NamedTuple):
    """What :meth:`~rescuemap.mapping.voxelmap.VoxelMap.cast_ray` found along each of n rays.

    Attributes:
        hit: (n,) bool, the ray met a voxel above the threshold within its range.
        centers_m: (n, 3) float64, that voxel's centre, metres in ``world`` (NaN where no hit).
        distance_m: (n,) float64, the distance from the origin at which the ray enters it, metres (NaN where no
            hit; 0 when the origin's own voxel is above the threshold).
    """

    hit: NDArray[np.bool_]
    centers_m: NDArray[np.float64]
    distance_m: NDArray[np.float64]


@kernel
def cast_rays(
    stores: tuple[StoreArrays, ...],
    bmax: tuple[NDArray[np.float32], ...],
    origins: NDArray[np.float64],
    dirs: NDArray[np.float64],
    max_range: float,
    above: float,
    res: float,
    out_ijk: NDArray[np.int64],
    out_t: NDArray[np.float64],
) -> None:
    """Walk rays ``origins`` (n, 3) metres in world along unit ``dirs`` (n, 3) through the ``stores``, whose
    bricks' largest values are ``bmax`` (:meth:`~rescuemap.mapping.store.VoxelStore.brick_max`, one array a store).

    Writes the voxel index (n, 3) of each ray's first voxel with a stored value ``> above`` into ``out_ijk`` and
    the distance at which the ray enters it (metres) into ``out_t``; ``out_t`` is NaN for a ray that meets none
    within ``max_range`` metres.
    """
    shards = len(stores)
    cur = np.empty(3, np.int64)
    step = np.empty(3, np.int64)
    t_max = np.empty(3, np.float64)
    t_delta = np.empty(3, np.float64)
    for r in range(origins.shape[0]):
        for a in range(3):
            o = origins[r, a]
            d = dirs[r, a]
            cur[a] = math.floor(o / res)
            if d > 0.0:
                step[a] = 1
                t_max[a] = ((cur[a] + 1) * res - o) / d
                t_delta[a] = res / d
            elif d < 0.0:
                step[a] = -1
                t_max[a] = (cur[a] * res - o) / d
                t_delta[a] = -res / d
            else:
                step[a] = 0
                t_max[a] = math.inf
                t_delta[a] = math.inf
        out_t[r] = math.nan
        t0 = 0.0
        last_bk = -1
        st = stores[0]
        b = -1
        skip = False
        while t0 <= max_range:
            q = ((cur[0] + OFFSET) << (2 * BITS)) | ((cur[1] + OFFSET) << BITS) | (cur[2] + OFFSET)
            bk = q & BRICK_MASK
            if bk != last_bk:  # a ray crosses a brick in several voxels: one look-up for them all
                s = shard_of(shards, q)
                st = stores[s]
                b = brick_of(st, bk)
                # Unknown bricks and bricks with nothing above the threshold (free space): their voxels are
                # stepped through without a look-up, the same walk as voxel by voxel.
                skip = b < 0 or not bmax[s][b] > above
                last_bk = bk
            if skip:
                v = math.nan
            else:
                v = value_in(st, b, q)
            if v > above:  # False for NaN: unknown voxels are passed through
                out_ijk[r, 0] = cur[0]
                out_ijk[r, 1] = cur[1]
                out_ijk[r, 2] = cur[2]
                out_t[r] = t0
                break
            if t_max[0] < t_max[1]:
                dim = 0 if t_max[0] < t_max[2] else 2
            else:
                dim = 1 if t_max[1] < t_max[2] else 2
            t0 = t_max[dim]
            cur[dim] += step[dim]
            t_max[dim] += t_delta[dim]
