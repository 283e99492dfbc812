"""The cubic voxel grid: world points <-> integer voxel indices <-> packed 64-bit keys.

Voxel ``(i, j, k)`` of a grid of resolution ``res`` (metres) covers ``[i*res, (i+1)*res)`` on x (likewise y,
z) of frame ``world``; its centre is ``((i, j, k) + 0.5) * res``. A key packs the three indices, each offset
by ``2**20``, into 21 bits: ``key = (i + 2**20) << 42 | (j + 2**20) << 21 | (k + 2**20)``. Keys therefore
sort by i, then j, then k, and an index must lie in ``[-2**20, 2**20)`` (about +-10 km at 0.01 m).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array, check_range
from rescuemap.errors import ArrayError

__all__ = [
    "BRICK_BITS",
    "INDEX_LIMIT",
    "centers_of",
    "check_resolution",
    "indices_of",
    "outside_grid",
    "pack_keys",
    "union_keys",
    "unique_keys",
    "unpack_keys",
]

BITS = 21
OFFSET = 1 << (BITS - 1)
MASK = (1 << BITS) - 1
#: Bricks of the grid: the 2**BRICK_BITS cubed voxels sharing ``(i, j, k) >> BRICK_BITS`` (the map's store keeps
#: voxels by brick, and the cone kernel lists them so).
BRICK_BITS = 3
#: Voxel indices must satisfy ``-INDEX_LIMIT <= i < INDEX_LIMIT``.
INDEX_LIMIT = OFFSET
#: Finest and coarsest grids accepted (metres).
RESOLUTION_RANGE_M = (1e-3, 1.0)


def check_resolution(resolution_m: object) -> float:
    """The resolution as a float, metres.

    Raises:
        ConfigError: it is not a number within [1 mm, 1 m].
    """
    return check_range("resolution_m", resolution_m, *RESOLUTION_RANGE_M)


def indices_of(points: ArrayLike, resolution_m: float) -> NDArray[np.int64]:
    """Voxel indices (n, 3) int64 of ``points`` ((n, 3) or (3,), metres in ``world``).

    Raises:
        ArrayError: the points are not a finite (n, 3) or (3,) array, or lie outside the key range.
    """
    p = check_array("points", np.atleast_2d(points) if np.ndim(points) == 1 else points, (None, 3))
    idx = np.floor(p / resolution_m)
    if idx.size and not (np.all(idx >= -INDEX_LIMIT) and np.all(idx < INDEX_LIMIT)):
        raise outside_grid(resolution_m)
    return idx.astype(np.int64)


def outside_grid(resolution_m: float) -> ArrayError:
    """The error of points beyond the addressable grid of ``resolution_m`` (for the caller to raise)."""
    return ArrayError(
        f"points lie outside the addressable grid (+-{INDEX_LIMIT * resolution_m:.0f} m at {resolution_m} m)"
    )


def centers_of(ijk: ArrayLike, resolution_m: float) -> NDArray[np.float64]:
    """Centres (n, 3) metres in ``world`` of voxel indices ``ijk`` (n, 3)."""
    return (np.asarray(ijk, dtype=np.float64).reshape(-1, 3) + 0.5) * resolution_m


def pack_keys(ijk: ArrayLike) -> NDArray[np.int64]:
    """Packed keys (n,) int64 of voxel indices ``ijk`` (n, 3); order of keys = lexicographic (i, j, k)."""
    a = np.asarray(ijk, dtype=np.int64).reshape(-1, 3) + OFFSET
    return (a[:, 0] << (2 * BITS)) | (a[:, 1] << BITS) | a[:, 2]


def unique_keys(keys: ArrayLike) -> NDArray[np.int64]:
    """The distinct ``keys`` (n,) int64, ascending: ``np.unique`` by one sort.

    numpy 2.3+ answers a plain ``np.unique`` of integers from a hash table, which on voxel keys (spread over 63
    bits) is some 50 times slower than sorting them (4.6 s against 0.09 s for 3 M keys on this machine), and
    ``np.union1d`` or ``np.intersect1d`` without ``assume_unique`` call it.

    >>> unique_keys([5, 1, 5, 3, 1]).tolist()
    [1, 3, 5]
    """
    s = np.sort(np.asarray(keys, dtype=np.int64).reshape(-1))
    if s.size < 2:
        return s
    keep = np.empty(s.size, dtype=np.bool_)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def union_keys(a: ArrayLike, b: ArrayLike) -> NDArray[np.int64]:
    """The keys in ``a`` or ``b``, distinct and ascending (``np.union1d`` by one sort, see :func:`unique_keys`).

    >>> union_keys([3, 1], [2, 3]).tolist()
    [1, 2, 3]
    """
    return unique_keys(np.concatenate([np.asarray(a, dtype=np.int64).reshape(-1),
                                       np.asarray(b, dtype=np.int64).reshape(-1)]))  # fmt: skip


def unpack_keys(keys: ArrayLike) -> NDArray[np.int64]:
    """Voxel indices (n, 3) int64 of packed ``keys`` (n,)."""
    k = np.asarray(keys, dtype=np.int64).reshape(-1)
    out = np.empty((k.size, 3), dtype=np.int64)
    out[:, 0] = ((k >> (2 * BITS)) & MASK) - OFFSET
    out[:, 1] = ((k >> BITS) & MASK) - OFFSET
    out[:, 2] = (k & MASK) - OFFSET
    return out
