"""The voxels of a map on a dense box: each one unknown (never observed), free or occupied, and the floor.

The terrain (:mod:`rescuemap.analysis.terrain`) and the voids (:mod:`rescuemap.analysis.voids`) look at every
voxel of a column or a neighbourhood, observed or not, so they work on a dense array rather than on the map's
sparse bricks. The box (:func:`voxel_states`) spans the map's occupied voxels on x and y, one voxel more on
each side; on z, from the lowest occupied voxel (at most ``max_height_m`` below the floor) to ``max_height_m``
above the floor, one voxel more below. Voxels above that are left out: the robot looks for ground, overhead
cover and voids near the floor, and free rays that went up to the sensors' range would only make the box tall.

A voxel is *occupied* when its P(occupied) is above ``threshold``, *free* when the map holds it with P at or below
that, *unknown* when the map does not hold it (no reading ever touched it). The threshold is by default the map's
own: that of the preset its fusion and model are (:func:`~rescuemap.mapping.presets.map_threshold`, what
``rescuemap export`` exports: 0.7 for a map of the default preset, whose occupied voxels need one strong or
several agreeing hits; 0.5 for the thesis's method and a map of no preset).

**The floor** (:func:`floor_height`): for each column of voxels the lowest occupied one is found; the most
common height among them is the floor's voxel layer (a floor seen from the side of the room fills most
columns). A floor surface that lies on the boundary between two layers puts its hits into both in about equal
numbers, so the floor is the top of the highest layer within two voxels of the most common one that holds at
least a quarter as many columns: everything above that top is "above the floor".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rescuemap.checks import check_positive, check_range
from rescuemap.errors import AnalysisError
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = [
    "FREE",
    "MAX_VOXELS",
    "OCCUPIED",
    "UNKNOWN",
    "VoxelStates",
    "floor_height",
    "occupied_threshold_of",
    "voxel_states",
]

#: Voxel states of :attr:`VoxelStates.state`.
UNKNOWN, FREE, OCCUPIED = 0, 1, 2
#: Largest box analysed (voxels): an int8 per voxel and a few masks of the same size must fit in memory.
MAX_VOXELS = 120_000_000
#: Fewest columns the occupied voxels must span on x and on y.
MIN_COLUMNS = 3
#: Project default: how far above (and below) the floor the analysis looks, metres.
MAX_HEIGHT_M = 2.0


@dataclass(frozen=True, eq=False)
class VoxelStates:
    """The voxel states of a map in a box.

    Attributes:
        state: (nx, ny, nz) int8, :data:`UNKNOWN`, :data:`FREE` or :data:`OCCUPIED`; ``state[a, b, c]`` is the
            voxel of index ``origin_ijk + (a, b, c)`` of the map's grid.
        origin_ijk: index (3,) of the voxel ``state[0, 0, 0]``.
        resolution_m: voxel edge, metres.
        floor_m: height of the floor's top surface, metres in ``world`` (:func:`floor_height`).
        threshold: P(occupied) above which a voxel counts as occupied.
    """

    state: NDArray[np.int8]
    origin_ijk: tuple[int, int, int]
    resolution_m: float
    floor_m: float
    threshold: float = 0.5

    @property
    def shape(self) -> tuple[int, int, int]:
        """(nx, ny, nz)."""
        nx, ny, nz = self.state.shape
        return int(nx), int(ny), int(nz)

    @property
    def lo_m(self) -> tuple[float, float, float]:
        """The lowest corner of the box, metres in ``world``."""
        r = self.resolution_m
        return (self.origin_ijk[0] * r, self.origin_ijk[1] * r, self.origin_ijk[2] * r)

    def centers(self, abc: NDArray[np.int64]) -> NDArray[np.float64]:
        """Centres (n, 3), metres in ``world``, of the voxels at box positions ``abc`` (n, 3)."""
        out: NDArray[np.float64] = (
            np.asarray(abc, dtype=np.float64) + np.asarray(self.origin_ijk) + 0.5
        ) * self.resolution_m
        return out


def _lowest_occupied(ijk: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index (m, 3) of the lowest occupied voxel of each column, from occupied ``ijk`` (n, 3) in key order."""
    col = pack_keys(np.column_stack([ijk[:, 0], ijk[:, 1], np.zeros(len(ijk), np.int64)]))
    # Keys sort by i, then j, then k: the first voxel of each column in key order is its lowest.
    _, first = np.unique(col, return_index=True)
    return ijk[first]


def floor_height(ijk: NDArray[np.int64], occupied: NDArray[np.bool_], resolution_m: float) -> float:
    """The top of the floor (metres in ``world``; module docstring) from voxel indices ``ijk`` (n, 3) in key
    order and which of them are occupied (n,).

    Raises:
        AnalysisError: no voxel is occupied (a map without ground).
    """
    occ = np.asarray(ijk)[np.asarray(occupied, dtype=bool)]
    if occ.shape[0] == 0:
        raise AnalysisError("the map has no occupied voxel: there is no ground to analyse")
    k = _lowest_occupied(occ)[:, 2]
    layers, counts = np.unique(k, return_counts=True)
    mode = int(layers[np.argmax(counts)])
    near = (np.abs(layers - mode) <= 2) & (counts >= 0.25 * counts.max())
    return float((int(layers[near].max()) + 1) * resolution_m)


def occupied_threshold_of(m: VoxelMap, threshold: float | None = None) -> float:
    """``threshold`` (checked), or when None the occupied threshold of the preset ``m``'s fusion and model are
    (:func:`~rescuemap.mapping.presets.map_threshold`; 0.5 for a map of no preset).

    Raises:
        ConfigError: ``threshold`` is not within [0, 1].
    """
    from rescuemap.mapping.presets import map_threshold

    return map_threshold(m.method, m.model) if threshold is None else check_range("threshold", threshold, 0.0, 1.0)


def voxel_states(
    m: VoxelMap,
    *,
    threshold: float | None = None,
    max_height_m: float = MAX_HEIGHT_M,
    max_voxels: int = MAX_VOXELS,
) -> VoxelStates:
    """The states of ``m``'s voxels in the box of the module docstring, occupied above ``threshold`` (None: the
    map's own, :func:`occupied_threshold_of`).

    Raises:
        ConfigError: ``threshold`` is not within [0, 1] or ``max_height_m`` not > 0.
        AnalysisError: the map has no occupied voxel (no ground), its occupied voxels span fewer than
            :data:`MIN_COLUMNS` columns on x or y (too small), or the box would exceed ``max_voxels``.
    """
    threshold = occupied_threshold_of(m, threshold)
    max_height_m = check_positive("max_height_m", max_height_m)
    r = m.resolution_m
    ijk = m.indices()
    p = m.probabilities()
    occupied = p > threshold
    floor_m = floor_height(ijk, occupied, r)
    occ = ijk[occupied]
    lo = occ.min(axis=0)
    hi = occ.max(axis=0)
    span = hi - lo + 1
    if span[0] < MIN_COLUMNS or span[1] < MIN_COLUMNS:
        raise AnalysisError(
            f"the map is too small to analyse: its occupied voxels span {int(span[0])} x {int(span[1])} columns "
            f"of {r} m (at least {MIN_COLUMNS} x {MIN_COLUMNS})"
        )
    reach = math.ceil(max_height_m / r)
    k_floor = round(floor_m / r)
    k_lo = max(int(lo[2]), k_floor - reach) - 1
    k_hi = k_floor + reach
    origin = np.array([lo[0] - 1, lo[1] - 1, k_lo], dtype=np.int64)
    shape = (int(span[0]) + 2, int(span[1]) + 2, k_hi - k_lo + 1)
    size = shape[0] * shape[1] * shape[2]
    if size > max_voxels:
        raise AnalysisError(
            f"the map is too large to analyse at {r} m: its box of {shape[0]} x {shape[1]} x {shape[2]} voxels "
            f"holds {size:,} (at most {max_voxels:,}); use a coarser map or a lower max_height_m"
        )
    state = np.zeros(shape, dtype=np.int8)
    rel = ijk - origin
    inside = np.all((rel >= 0) & (rel < np.array(shape)), axis=1)
    rel = rel[inside]
    state[rel[:, 0], rel[:, 1], rel[:, 2]] = np.where(occupied[inside], OCCUPIED, FREE).astype(np.int8)
    return VoxelStates(state, (int(origin[0]), int(origin[1]), int(origin[2])), r, floor_m, threshold)
