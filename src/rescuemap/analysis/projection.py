"""The 2D map: a map's voxels between two heights projected onto the floor, as ``nav_msgs/OccupancyGrid``
holds it (:class:`Grid2D`, :func:`project`).

A cell is a column of voxels of the map's grid: cell ``(row, col)`` covers x in ``[x0 + col*r, x0 + (col+1)*r)``
and y in ``[y0 + row*r, y0 + (row+1)*r)`` of ``world``, where ``(x0, y0)`` is the grid's ``origin_xy_m``, the
lower-left corner of cell (0, 0) (row 0 is the lowest y, as in OccupancyGrid and as nav2 places the bottom row
of its image). The grid spans the x-y extent of every voxel of the map.

The voxels of a cell are those of its column whose centres lie at or above ``z_min_m`` and below
``z_max_m``; by default from the top of the floor (:func:`~rescuemap.analysis.voxelstates.floor_height`: the
voxels just above the floor's) to the floor plus the robot's height. As octomap_server projects its map, a cell
is **occupied** when one of its voxels is (P above ``threshold``), **free** when it holds voxels and none is
occupied, **unknown** when it holds none. Values: ``trinary`` mode gives 100, 0 and -1; ``scale`` mode gives
the highest P of the cell's voxels in percent (rounded) and -1 for unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array, check_choice, check_finite, check_positive
from rescuemap.errors import AnalysisError, ArrayError, ConfigError
from rescuemap.mapping.voxelmap import VoxelMap

from .robot import MAPPER, RobotSpec
from .voxelstates import floor_height, occupied_threshold_of

__all__ = ["FREE_CELL", "MAX_CELLS", "MODES", "OCCUPIED_CELL", "UNKNOWN_CELL", "Grid2D", "map_extent", "project"]

UNKNOWN_CELL = -1
FREE_CELL = 0
OCCUPIED_CELL = 100
#: How cell values are given: occupied / free / unknown only, or the occupancy in percent.
MODES = ("trinary", "scale")
#: Largest 2D map (cells): the projection holds about 10 bytes per cell (a float per cell for its highest P, the
#: int8 grid, the image or message), so a few stray voxels far apart cannot make it take gigabytes (two voxels
#: 1 km apart at 0.05 m were 400 M cells, 5.2 GB and a 400 MB image). 50 M cells is 350 m x 350 m at 0.05 m.
MAX_CELLS = 50_000_000


@dataclass(frozen=True, eq=False)
class Grid2D:
    """A grid of cells on the x-y plane of ``world``, valued as ``nav_msgs/OccupancyGrid``: -1 unknown, 0 to
    100 the occupancy (or, for a costmap, the cost) in percent.

    Attributes:
        data: (height, width) int8; row 0 is the lowest y, column 0 the lowest x.
        resolution_m: edge of a cell, metres.
        origin_xy_m: (x, y) metres of the lower-left corner of cell (0, 0).
        z_range_m: the heights (z_min, z_max) of ``world`` the cells were projected from, if any.

    Raises:
        ArrayError: ``data`` is not a 2D array of whole numbers in {-1} or [0, 100].
        ConfigError: ``resolution_m`` is not a finite number > 0, or the origin or a height is not finite.
    """

    data: NDArray[np.int8]
    resolution_m: float
    origin_xy_m: tuple[float, float]
    z_range_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        raw = np.asarray(self.data)
        if raw.ndim != 2 or raw.dtype.kind not in "iu":
            raise ArrayError(f"grid data must be a 2D array of integers, got {raw.dtype}{raw.shape}")
        bad = ~((raw == UNKNOWN_CELL) | ((raw >= 0) & (raw <= 100)))
        if np.any(bad):
            row, col = np.argwhere(bad)[0]
            raise ArrayError(f"grid cell ({row}, {col}) is {raw[row, col]}: values must be -1 or within [0, 100]")
        data = np.array(raw, dtype=np.int8, order="C", copy=True)
        data.setflags(write=False)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "resolution_m", check_positive("resolution_m", self.resolution_m))
        x, y = self.origin_xy_m
        object.__setattr__(self, "origin_xy_m", (check_finite("origin x", x), check_finite("origin y", y)))
        if self.z_range_m is not None:
            z0, z1 = self.z_range_m
            object.__setattr__(self, "z_range_m", (check_finite("z_min_m", z0), check_finite("z_max_m", z1)))

    @property
    def height(self) -> int:
        """Rows (cells along y)."""
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        """Columns (cells along x)."""
        return int(self.data.shape[1])

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) metres covered by the cells."""
        x0, y0 = self.origin_xy_m
        r = self.resolution_m
        return (x0, x0 + self.width * r, y0, y0 + self.height * r)

    def cell_centers(self) -> NDArray[np.float64]:
        """Centres (height, width, 2) of the cells, metres (x, y) in ``world``."""
        x0, y0 = self.origin_xy_m
        r = self.resolution_m
        xs = x0 + (np.arange(self.width) + 0.5) * r
        ys = y0 + (np.arange(self.height) + 0.5) * r
        X, Y = np.meshgrid(xs, ys)
        return np.stack([X, Y], axis=-1)

    def cells_of(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(row, col) (n,) of the cells holding points ``xy`` (n, 2) metres; they may lie off the grid."""
        x0, y0 = self.origin_xy_m
        col = np.floor((xy[:, 0] - x0) / self.resolution_m).astype(np.int64)
        row = np.floor((xy[:, 1] - y0) / self.resolution_m).astype(np.int64)
        return row, col

    def value_at(self, xy: ArrayLike) -> NDArray[np.int8]:
        """Values (n,) of the cells holding points ``xy`` (n, 2) metres; -1 outside the grid.

        Raises:
            ArrayError: ``xy`` is not (n, 2) finite numbers.
        """
        row, col = self.cells_of(check_array("xy", xy, (None, 2)))
        inside = (col >= 0) & (col < self.width) & (row >= 0) & (row < self.height)
        out = np.full(row.shape[0], UNKNOWN_CELL, dtype=np.int8)
        out[inside] = self.data[row[inside], col[inside]]
        return out


def map_extent(m: VoxelMap) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """((x_min, x_max), (y_min, y_max), (z_min, z_max)) metres spanned by the voxels of ``m`` (their faces).

    Raises:
        ArrayError: the map holds no voxel.
    """
    if len(m) == 0:
        raise ArrayError("the map holds no voxel: it has no extent")
    ijk = m.indices()
    r = m.resolution_m
    lo = ijk.min(axis=0) * r
    hi = (ijk.max(axis=0) + 1) * r
    return ((float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1])), (float(lo[2]), float(hi[2])))


def _describe(extent: tuple[tuple[float, float], ...]) -> str:
    return ", ".join(f"{a} [{lo:.3f}, {hi:.3f}] m" for a, (lo, hi) in zip("xyz", extent, strict=True))


def project(
    m: VoxelMap,
    *,
    z_min_m: float | None = None,
    z_max_m: float | None = None,
    robot: RobotSpec = MAPPER,
    mode: str = "trinary",
    threshold: float | None = None,
) -> Grid2D:
    """The 2D map of ``m`` (module docstring) from the voxels between ``z_min_m`` and ``z_max_m`` (metres in
    ``world``; defaults: the floor's top and that plus ``robot.height_m``, within the map's extent), occupied above
    ``threshold`` (None: the map's own, :func:`~rescuemap.analysis.voxelstates.occupied_threshold_of`, as
    ``rescuemap export`` takes it).

    Raises:
        ConfigError: ``mode`` is not ``trinary`` or ``scale``, ``threshold`` is not within [0, 1], a height is
            not finite or lies outside the map's extent (the message gives the extent), or ``z_min_m`` is not
            below ``z_max_m``.
        ArrayError: the map holds no voxel.
        AnalysisError: a default height is needed and the map has no occupied voxel (no floor), or nothing
            above its floor; or the grid would exceed :data:`MAX_CELLS` cells (the message gives the extent).
    """
    mode = check_choice("mode", mode, MODES)
    threshold = occupied_threshold_of(m, threshold)
    extent = map_extent(m)
    r = m.resolution_m
    ijk = m.indices()
    p = m.probabilities()
    z_lo, z_hi = extent[2]
    if z_min_m is None or z_max_m is None:
        # Defaults stay within the map: a map that ends below the robot's height is projected to its top.
        floor_m = floor_height(ijk, p > threshold, r)
        z_min_m = max(floor_m, z_lo) if z_min_m is None else z_min_m
        z_max_m = min(floor_m + robot.height_m, z_hi) if z_max_m is None else z_max_m
        if not z_min_m < z_max_m:
            raise AnalysisError(
                f"the map holds nothing above its floor at {floor_m:.3f} m (its voxels reach z = {z_hi:.3f} m): "
                "there is no 2D map to project"
            )
    for name, v in (("z_min_m", z_min_m), ("z_max_m", z_max_m)):
        check_finite(name, v)
        if not (z_lo <= v <= z_hi):
            raise ConfigError(f"{name} {v} m lies outside the map's extent: {_describe(extent)}")
    if not z_min_m < z_max_m:
        raise ConfigError(f"z_min_m {z_min_m} m must be below z_max_m {z_max_m} m")
    i0 = round(extent[0][0] / r)
    j0 = round(extent[1][0] / r)
    width = round(extent[0][1] / r) - i0
    height = round(extent[1][1] / r) - j0
    if width * height > MAX_CELLS:
        raise AnalysisError(
            f"the 2D map would be {width} x {height} cells of {r} m ({width * height:,}, at most {MAX_CELLS:,}): "
            f"the map's voxels span {_describe(extent)}"
        )
    cz = (ijk[:, 2] + 0.5) * r
    band = (cz >= z_min_m) & (cz < z_max_m)
    cell = (ijk[band, 1] - j0) * width + (ijk[band, 0] - i0)
    pmax = np.full(width * height, -1.0)
    if cell.size:
        # Sorted by cell, each cell's voxels are one stretch: its highest P is one reduction.
        order = np.argsort(cell, kind="stable")
        cell_sorted = cell[order]
        starts = np.flatnonzero(np.r_[True, cell_sorted[1:] != cell_sorted[:-1]])
        pmax[cell_sorted[starts]] = np.maximum.reduceat(p[band][order], starts)
    known = pmax >= 0.0
    data = np.full(width * height, UNKNOWN_CELL, dtype=np.int8)
    if mode == "trinary":
        data[known] = np.where(pmax[known] > threshold, OCCUPIED_CELL, FREE_CELL)
    else:
        data[known] = np.rint(100.0 * pmax[known]).astype(np.int8)
    return Grid2D(data.reshape(height, width), r, (i0 * r, j0 * r), (float(z_min_m), float(z_max_m)))
