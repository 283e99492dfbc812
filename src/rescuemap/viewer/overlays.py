"""The analysis drawn over the maps (``rescuemap view MAP --analysis DIR``): the 2D map, where the robot can
drive, and the voids, as layers the user switches on (:class:`AnalysisOverlay`).

An :class:`AnalysisOverlay` is read from the folder ``rescuemap analyze`` writes
(:func:`rescuemap.io.analysis_folder.read_analysis_folder`):

* **2D map**: one square per known cell of ``map.yaml``, at the bottom of the projected band (the floor's top),
  coloured from free to occupied (:data:`MAP2D_FREE`, :data:`MAP2D_OCCUPIED`; a scale-mode value in between);
* **traversability**: one square per known column of the costmap, one voxel above its ground height, coloured
  by cost: traversable (0 to 98) from :data:`COST_EASY` to :data:`COST_HARD`, the robot's centre cannot be
  there (99) :data:`COST_INSCRIBED`, obstacle (100) :data:`COST_LETHAL`;
* **voids**: each void's box as edges (:data:`VOID_COLOUR`) with its rank and volume, its centroid, and a
  dashed line to the free voxel to look from (:data:`LOOK_FROM_COLOUR`).

Cells travel in the maps' wire form (:func:`rescuemap.viewer.layers.encode_layer`), the value in percent over
100 where a map's probability goes; the page colours value ``v`` with row ``v`` of the palette of
:func:`palettes_json`, and the browser tests check the pixels against :func:`overlay_colour`. Colours are
project defaults, chosen to stand out from the maps' four colours and the background.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.analysis.voids import Void
from rescuemap.checks import check_choice

__all__ = [
    "COST_EASY",
    "COST_HARD",
    "COST_INSCRIBED",
    "COST_LETHAL",
    "KINDS",
    "LOOK_FROM_COLOUR",
    "MAP2D_FREE",
    "MAP2D_OCCUPIED",
    "VOID_COLOUR",
    "AnalysisOverlay",
    "load_overlay",
    "overlay_colour",
    "palette",
    "palettes_json",
]

#: The layers of cells (the voids are drawn from their list).
KINDS = ("map2d", "traversability")
MAP2D_FREE = (70, 130, 180)
MAP2D_OCCUPIED = (245, 245, 245)
COST_EASY = (0, 200, 90)
COST_HARD = (190, 215, 40)
COST_INSCRIBED = (255, 150, 30)
COST_LETHAL = (200, 20, 60)
VOID_COLOUR = (255, 0, 255)
LOOK_FROM_COLOUR = (0, 220, 255)


def _ramp(a: tuple[int, int, int], b: tuple[int, int, int], n: int) -> NDArray[np.float64]:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) * np.asarray(a, dtype=np.float64) + t * np.asarray(b, dtype=np.float64)


def palette(kind: str) -> NDArray[np.uint8]:
    """The colours (101, 3) uint8 of values 0 to 100 of the layer ``kind`` (:data:`KINDS`).

    Raises:
        ConfigError: ``kind`` is not one of :data:`KINDS`.
    """
    check_choice("overlay kind", kind, KINDS)
    if kind == "map2d":
        table = _ramp(MAP2D_FREE, MAP2D_OCCUPIED, 101)
    else:
        table = np.vstack([_ramp(COST_EASY, COST_HARD, 99), [COST_INSCRIBED], [COST_LETHAL]])
    return np.rint(table).astype(np.uint8)


def overlay_colour(kind: str, values: ArrayLike) -> NDArray[np.uint8]:
    """sRGB colours (n, 3) the page draws for cells of ``values`` (n,), 0 to 100, of the layer ``kind``.

    Raises:
        ConfigError: ``kind`` is not one of :data:`KINDS`.
    """
    v = np.clip(np.rint(np.asarray(values, dtype=np.float64).reshape(-1)), 0, 100).astype(np.int64)
    return palette(kind)[v]


def palettes_json() -> dict[str, Any]:
    """The tables the page colours the overlays with."""
    return {
        **{kind: palette(kind).tolist() for kind in KINDS},
        "void": list(VOID_COLOUR),
        "look_from": list(LOOK_FROM_COLOUR),
    }


@dataclass(frozen=True, eq=False)
class AnalysisOverlay:
    """An analysis folder as the page draws it: cell centres (n, 3) float32 metres in ``world`` and values
    (n,) float32 (percent over 100) per layer of :data:`KINDS`, the cells' edges, the voids and the summary."""

    name: str
    cells: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]]
    cell_size_m: dict[str, float]
    voids: tuple[Void, ...]
    summary: dict[str, Any]

    def count(self, kind: str) -> int:
        """Cells of the layer ``kind``."""
        return int(self.cells[kind][1].shape[0])

    def to_json(self) -> dict[str, Any]:
        """``/api/analysis.json``: the layers' sizes, the voids, the palettes, the summary."""
        return {
            "name": self.name,
            "layers": {k: {"count": self.count(k), "cell_m": self.cell_size_m[k]} for k in KINDS},
            "voids": [v.to_dict() for v in self.voids],
            "palettes": palettes_json(),
            "summary": self.summary,
        }


def load_overlay(folder: str | os.PathLike[str]) -> AnalysisOverlay:
    """The overlay of an analysis folder (module docstring).

    Raises:
        MapFormatError: the folder or one of its files is missing or unreadable.
    """
    from rescuemap.io.analysis_folder import read_analysis_folder

    p = Path(folder)
    got = read_analysis_folder(p)
    g = got.grid
    z_floor = float(got.summary.get("parameters", {}).get("z_min_m", got.traversability.terrain.floor_m))
    rows, cols = np.nonzero(g.data >= 0)
    x0, y0 = g.origin_xy_m
    r = g.resolution_m
    map_pos = np.column_stack([x0 + (cols + 0.5) * r, y0 + (rows + 0.5) * r, np.full(rows.size, z_floor)])
    map_val = g.data[rows, cols].astype(np.float32) / 100.0
    t = got.traversability.terrain
    cost = got.traversability.cost
    rows, cols = np.nonzero((cost >= 0) & np.isfinite(t.ground_m))
    tx0, ty0 = t.origin_xy_m
    tr = t.resolution_m
    trav_pos = np.column_stack([tx0 + (cols + 0.5) * tr, ty0 + (rows + 0.5) * tr, t.ground_m[rows, cols] + tr])
    trav_val = cost[rows, cols].astype(np.float32) / 100.0
    return AnalysisOverlay(
        name=p.name,
        cells={
            "map2d": (map_pos.astype(np.float32), map_val),
            "traversability": (trav_pos.astype(np.float32), trav_val),
        },
        cell_size_m={"map2d": r, "traversability": tr},
        voids=got.voids,
        summary=got.summary,
    )
