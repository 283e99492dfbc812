"""Maps of known voxels for the analysis, nav2 and viewer tests: each voxel set by index, occupied (P 0.9) or free
(P 0.1), as boxes of voxels (:class:`Scene`)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.voxelmap import VoxelMap

P_OCC = 0.9
P_FREE = 0.1


def box_ijk(lo: Iterable[int], hi: Iterable[int]) -> NDArray[np.int64]:
    """Indices (n, 3) of the voxels of the box ``lo`` <= (i, j, k) < ``hi``."""
    a = [np.arange(a0, a1) for a0, a1 in zip(lo, hi, strict=True)]
    grid = np.meshgrid(*a, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1).astype(np.int64)


class Scene:
    """Voxels set one box at a time; a later box replaces what an earlier one set."""

    def __init__(self, resolution_m: float) -> None:
        self.resolution_m = resolution_m
        self.voxels: dict[tuple[int, int, int], float] = {}

    def set(self, lo: Iterable[int], hi: Iterable[int], p: float) -> Scene:
        for ijk in box_ijk(lo, hi):
            self.voxels[(int(ijk[0]), int(ijk[1]), int(ijk[2]))] = p
        return self

    def occupied(self, lo: Iterable[int], hi: Iterable[int]) -> Scene:
        return self.set(lo, hi, P_OCC)

    def free(self, lo: Iterable[int], hi: Iterable[int]) -> Scene:
        return self.set(lo, hi, P_FREE)

    def clear(self, lo: Iterable[int], hi: Iterable[int]) -> Scene:
        """Make the voxels of the box unknown again."""
        for ijk in box_ijk(lo, hi):
            self.voxels.pop((int(ijk[0]), int(ijk[1]), int(ijk[2])), None)
        return self

    def map(self, **metadata: object) -> VoxelMap:
        m = VoxelMap(self.resolution_m, "dumb", metadata=dict(metadata))
        if self.voxels:
            ijk = np.array(list(self.voxels), dtype=np.int64)
            keys = pack_keys(ijk)
            order = np.argsort(keys)
            m.update_voxels(keys[order], np.array(list(self.voxels.values()))[order])
        return m


def shell(scene: Scene, lo: tuple[int, int, int], hi: tuple[int, int, int]) -> Scene:
    """Occupied faces of the box ``lo`` <= ijk < ``hi`` with its inside left as it was."""
    for axis in range(3):
        for side in (lo[axis], hi[axis] - 1):
            a = list(lo)
            b = list(hi)
            a[axis] = side
            b[axis] = side + 1
            scene.occupied(a, b)
    return scene


def box_room(resolution_m: float = 0.05) -> Scene:
    """40 x 30 columns of floor (layer -1) under free air, a closed box whose inside (8 x 8 x 7 voxels, 0.056 m^3
    at 0.05 m) was never seen, and a post 0.3 m high: the scene of the CLI's and the viewer's analysis tests."""
    s = Scene(resolution_m).occupied((0, 0, -1), (40, 30, 0)).free((0, 0, 0), (40, 30, 16))
    shell(s, (10, 10, 0), (20, 20, 9)).clear((11, 11, 1), (19, 19, 8))
    return s.occupied((30, 5, 0), (32, 7, 6))
