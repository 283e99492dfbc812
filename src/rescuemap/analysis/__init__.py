"""What a rescue team does with a 3D map: a 2D map for navigation, where the robot can drive, and the voids
where victims may be trapped.

* :mod:`~rescuemap.analysis.projection`: the voxels between two heights projected onto a 2D grid valued as
  ``nav_msgs/OccupancyGrid`` (:class:`Grid2D`, :func:`project`); :mod:`rescuemap.io.nav2` writes it for nav2.
* :mod:`~rescuemap.analysis.voxelstates`: a map's voxels on a dense box, unknown, free or occupied, and the
  floor (:func:`voxel_states`).
* :mod:`~rescuemap.analysis.evidence`: the sensors' error band, and which occupied voxels are evidence of a
  surface (:func:`surface_states`).
* :mod:`~rescuemap.analysis.terrain`: the 2.5D layer, per column the ground height, the step to each
  neighbour, the slope and the overhead clearance (:func:`terrain`).
* :mod:`~rescuemap.analysis.robot` and :mod:`~rescuemap.analysis.traversability`: a robot's footprint and
  limits (:class:`RobotSpec`, the Mapper as :data:`MAPPER`) and, from the terrain, its obstacles, a nav2
  costmap and the places it can drive (:func:`traversability`).
* :mod:`~rescuemap.analysis.voids`: unseen volumes enclosed by occupied voxels (:func:`find_voids`).
* :mod:`~rescuemap.analysis.analyze`: all of it for one map (:func:`analyze_map`); the pictures are in
  :mod:`rescuemap.analysis.figures` (imported on use: it brings matplotlib).

The analysis works on a map alone, as it would on one from a real robot: it never imports the simulator or
the arenas' true geometry. Names are loaded on first use, so that ``rescuemap.analysis.robot`` (the CLI's help
lists the robots) does not bring numba.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "MapAnalysis": "rescuemap.analysis.analyze",
    "analyze_map": "rescuemap.analysis.analyze",
    "robot_position_of": "rescuemap.analysis.analyze",
    "robot_yaw_of": "rescuemap.analysis.analyze",
    "error_band_m": "rescuemap.analysis.evidence",
    "one_reading_support": "rescuemap.analysis.evidence",
    "surface_states": "rescuemap.analysis.evidence",
    "FREE_CELL": "rescuemap.analysis.projection",
    "OCCUPIED_CELL": "rescuemap.analysis.projection",
    "UNKNOWN_CELL": "rescuemap.analysis.projection",
    "Grid2D": "rescuemap.analysis.projection",
    "map_extent": "rescuemap.analysis.projection",
    "project": "rescuemap.analysis.projection",
    "MAPPER": "rescuemap.analysis.robot",
    "ROBOTS": "rescuemap.analysis.robot",
    "RobotSpec": "rescuemap.analysis.robot",
    "robot_spec": "rescuemap.analysis.robot",
    "NEIGHBOURS": "rescuemap.analysis.terrain",
    "Terrain": "rescuemap.analysis.terrain",
    "terrain": "rescuemap.analysis.terrain",
    "Traversability": "rescuemap.analysis.traversability",
    "traversability": "rescuemap.analysis.traversability",
    "Void": "rescuemap.analysis.voids",
    "find_voids": "rescuemap.analysis.voids",
    "read_voids": "rescuemap.analysis.voids",
    "write_voids": "rescuemap.analysis.voids",
    "FREE": "rescuemap.analysis.voxelstates",
    "OCCUPIED": "rescuemap.analysis.voxelstates",
    "UNKNOWN": "rescuemap.analysis.voxelstates",
    "VoxelStates": "rescuemap.analysis.voxelstates",
    "floor_height": "rescuemap.analysis.voxelstates",
    "voxel_states": "rescuemap.analysis.voxelstates",
}

__all__ = [
    "FREE",
    "FREE_CELL",
    "MAPPER",
    "NEIGHBOURS",
    "OCCUPIED",
    "OCCUPIED_CELL",
    "ROBOTS",
    "UNKNOWN",
    "UNKNOWN_CELL",
    "Grid2D",
    "MapAnalysis",
    "RobotSpec",
    "Terrain",
    "Traversability",
    "Void",
    "VoxelStates",
    "analyze_map",
    "error_band_m",
    "find_voids",
    "floor_height",
    "map_extent",
    "one_reading_support",
    "project",
    "read_voids",
    "robot_position_of",
    "robot_spec",
    "robot_yaw_of",
    "surface_states",
    "terrain",
    "traversability",
    "voxel_states",
    "write_voids",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rescuemap.analysis' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
