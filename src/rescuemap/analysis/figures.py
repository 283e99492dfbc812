"""The analysis's pictures, drawn headless with matplotlib (Agg): the terrain and where the robot can drive
(:func:`traversability_figure`), the voids over the 2D map (:func:`voids_figure`), and both for one map
(:func:`analysis_figures`, which the experiment's report calls for each position).

Top views, x to the right and y up (``world``, metres), one pixel per column drawn with ``imshow`` at the
cells' true places; the robot's position is a white cross.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.patches import Rectangle
from numpy.typing import NDArray

from rescuemap.atomic import write_atomic
from rescuemap.mapping.voxelmap import VoxelMap

from .analyze import MapAnalysis, analyze_map
from .projection import FREE_CELL, OCCUPIED_CELL, UNKNOWN_CELL, Grid2D
from .traversability import INSCRIBED

__all__ = ["analysis_figures", "traversability_figure", "voids_figure"]

_UNKNOWN_RGB = (0.55, 0.55, 0.58)


def _save(fig: Any, path: str | os.PathLike[str]) -> Path:
    # Through a file object: the temporary then needs no extension and has no name until it is renamed.
    write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=90, bbox_inches="tight"))
    plt.close(fig)
    return Path(path)


def _extent(origin: tuple[float, float], shape: tuple[int, int], r: float) -> list[float]:
    x0, y0 = origin
    return [x0, x0 + shape[1] * r, y0, y0 + shape[0] * r]


def _robot(ax: Any, a: MapAnalysis) -> None:
    if a.robot_xyz_m is not None:
        ax.plot(a.robot_xyz_m[0], a.robot_xyz_m[1], "+", color="white", ms=14, mew=2.5)
        ax.plot(a.robot_xyz_m[0], a.robot_xyz_m[1], "+", color="black", ms=10, mew=1.0)


def _field(ax: Any, fig: Any, values: NDArray[np.float64], a: MapAnalysis, title: str, label: str,
           cmap: str, vmin: float, vmax: float) -> None:  # fmt: skip
    t = a.traversability.terrain
    cm = plt.get_cmap(cmap).with_extremes(bad=_UNKNOWN_RGB)
    im = ax.imshow(np.ma.masked_invalid(values), origin="lower", extent=_extent(t.origin_xy_m, t.shape,
                   t.resolution_m), cmap=cm, vmin=vmin, vmax=vmax, interpolation="nearest")  # fmt: skip
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)
    ax.set_title(title)
    _robot(ax, a)


def traversability_figure(a: MapAnalysis, path: str | os.PathLike[str], *, title: str = "") -> Path:
    """Four panels of the terrain of ``a``: ground height, slope, overhead clearance, and the cost with the
    traversable places; unknown columns grey. Written to ``path`` (PNG) atomically."""
    trav = a.traversability
    t = trav.terrain
    robot = trav.robot
    fig, axes = plt.subplots(2, 2, figsize=(13, 10), constrained_layout=True)
    ground = t.ground_m
    lo = float(np.nanpercentile(ground, 1)) if np.isfinite(ground).any() else 0.0
    hi = float(np.nanpercentile(ground, 99)) if np.isfinite(ground).any() else 1.0
    _field(axes[0, 0], fig, ground, a, "ground height", "m", "viridis", lo, max(hi, lo + t.resolution_m))
    slope = np.degrees(t.slope_rad)
    _field(axes[0, 1], fig, slope, a, f"slope (limit {math.degrees(robot.max_slope_rad):.1f} deg)", "degrees",
           "magma", 0.0, 45.0)  # fmt: skip
    clear = np.where(np.isinf(t.clearance_m), 2.0, t.clearance_m)
    _field(
        axes[1, 0],
        fig,
        np.minimum(clear, 2.0),
        a,
        f"overhead clearance (limit {robot.min_clearance_m:.2f} m; 2 m: none above)",
        "m",
        "cividis",
        0.0,
        2.0,
    )
    cost = trav.cost.astype(np.float64)
    cost[trav.cost < 0] = np.nan
    # Traversable by cost in greens, the robot's centre cannot be (inscribed) orange, obstacles red.
    colours = [*plt.get_cmap("Greens_r")(np.linspace(0.15, 0.75, 8)), (1.0, 0.6, 0.1, 1.0), (0.8, 0.0, 0.0, 1.0)]
    cm = ListedColormap(colours).with_extremes(bad=_UNKNOWN_RGB)
    bounds = [*np.linspace(0, INSCRIBED, 9), INSCRIBED + 0.5, 100.5]
    ax = axes[1, 1]
    im = ax.imshow(np.ma.masked_invalid(cost), origin="lower", extent=_extent(t.origin_xy_m, t.shape,
                   t.resolution_m), cmap=cm, norm=BoundaryNorm(bounds, cm.N), interpolation="nearest")  # fmt: skip
    fig.colorbar(im, ax=ax, label="nav2 cost (99 inscribed, 100 obstacle)", shrink=0.85)
    n = trav.counts()
    ax.set_title(f"cost for the {robot.name}: {n['traversable']} traversable, {n['obstacle']} obstacle, "
                 f"{n['unknown']} unknown columns")  # fmt: skip
    _robot(ax, a)
    for axis in axes.ravel():
        axis.set_xlabel("x (m)")
        axis.set_ylabel("y (m)")
        axis.set_aspect("equal")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def _grid_rgb(grid: Grid2D) -> NDArray[np.float64]:
    rgb = np.empty((*grid.data.shape, 3))
    rgb[...] = _UNKNOWN_RGB
    d = grid.data
    known = d != UNKNOWN_CELL
    # Free white, occupied black, a scale-mode value grey in between.
    shade = 1.0 - np.clip(d.astype(np.float64), 0, 100) / 100.0
    rgb[known] = shade[known, None]
    rgb[d == FREE_CELL] = 1.0
    rgb[d == OCCUPIED_CELL] = 0.0
    return rgb


def voids_figure(a: MapAnalysis, path: str | os.PathLike[str], *, title: str = "", show: int = 10) -> Path:
    """The 2D map of ``a`` from above with its ``show`` largest voids: each one's box, rank and volume, and a
    line from the free voxel to look from. Written to ``path`` (PNG) atomically."""
    g = a.grid
    fig, ax = plt.subplots(figsize=(10, 8), constrained_layout=True)
    ax.imshow(_grid_rgb(g), origin="lower", extent=g.extent_m, interpolation="nearest")
    for v in a.voids[:show]:
        x0, y0, _ = v.bbox_min_m
        x1, y1, _ = v.bbox_max_m
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="magenta", lw=2))
        cx, cy, cz = v.centroid_m
        ax.plot(cx, cy, "o", color="magenta", ms=5)
        ax.annotate(f"{v.rank}: {v.volume_m3:.3f} m$^3$, z {cz:.2f} m", (x1, y1), color="magenta", fontsize=9,
                    xytext=(3, 3), textcoords="offset points")  # fmt: skip
        if v.look_from_m is not None:
            ax.plot([v.look_from_m[0], cx], [v.look_from_m[1], cy], "--", color="deepskyblue", lw=1.2)
            ax.plot(v.look_from_m[0], v.look_from_m[1], "s", color="deepskyblue", ms=5)
    _robot(ax, a)
    z0, z1 = g.z_range_m if g.z_range_m is not None else (math.nan, math.nan)
    info = (f"voids: {len(a.voids)} found (boxes, rank: volume; dashed: the free voxel to look from); "
            f"2D map of z in [{z0:.2f}, {z1:.2f}) m")  # fmt: skip
    ax.set_title(f"{title}\n{info}" if title else info)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    return _save(fig, path)


def analysis_figures(
    m: VoxelMap, out_dir: str | os.PathLike[str], *, prefix: str = "analysis", title: str = "", **options: Any
) -> list[Path]:
    """Analyse ``m`` (:func:`~rescuemap.analysis.analyze.analyze_map` with ``options``) and draw its
    traversability and voids figures into ``out_dir`` as ``PREFIX_traversability.png`` and
    ``PREFIX_voids.png``; returns their paths.

    Raises:
        ConfigError: an option is out of range.
        ArrayError: the map holds no voxel.
        AnalysisError: the map is too small to analyse, too large, or has no ground.
    """
    a = analyze_map(m, **options)
    out = Path(out_dir)
    return [
        traversability_figure(a, out / f"{prefix}_traversability.png", title=title),
        voids_figure(a, out / f"{prefix}_voids.png", title=title),
    ]
