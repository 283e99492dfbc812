"""rescuemap: probabilistic 3D maps of disaster sites from a sonar and an IR sensor on a pan-tilt unit.

The public API, loaded on first use (the mapping kernels bring numba, which the viewer's server and the CLI's
help need not import). Importing the package changes nothing in the process: no file or folder is created, no
environment variable set, no allocator tuned (numba's cache is written when a kernel is first compiled, the
allocator is tuned when the first map is made)::

    from rescuemap import VoxelMap, SONAR, IR, Bayes, occupancy
"""

from __future__ import annotations

import importlib
from typing import Any

from rescuemap.errors import (
    AnalysisError,
    ArrayError,
    ConfigError,
    MapFormatError,
    PoseError,
    ReadingError,
    RequestError,
    RescuemapError,
    SimulationError,
)
from rescuemap.mapping.sensors import IR, SONAR, ReadingStatus, SensorSpec

__version__ = "0.1.0"

_LAZY = {
    "VoxelMap": "rescuemap.mapping.voxelmap",
    "InsertStats": "rescuemap.mapping.voxelmap",
    "Dumb": "rescuemap.mapping.fusion",
    "Bayes": "rescuemap.mapping.fusion",
    "LogOdds": "rescuemap.mapping.fusion",
    "make_fusion": "rescuemap.mapping.fusion",
    "occupancy": "rescuemap.mapping.sensor_model",
    "reading_voxels": "rescuemap.mapping.sensor_model",
    "ReadingBatch": "rescuemap.mapping.readings",
    "PtzGeometry": "rescuemap.geometry.frames",
    "sensor2world": "rescuemap.geometry.frames",
    "pose_to_transform": "rescuemap.geometry.frames",
}

__all__ = [
    "IR",
    "SONAR",
    "AnalysisError",
    "ArrayError",
    "Bayes",
    "ConfigError",
    "Dumb",
    "InsertStats",
    "LogOdds",
    "MapFormatError",
    "PoseError",
    "PtzGeometry",
    "ReadingBatch",
    "ReadingError",
    "ReadingStatus",
    "RequestError",
    "RescuemapError",
    "SensorSpec",
    "SimulationError",
    "VoxelMap",
    "__version__",
    "make_fusion",
    "occupancy",
    "pose_to_transform",
    "reading_voxels",
    "sensor2world",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rescuemap' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
