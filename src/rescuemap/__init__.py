"""rescuemap: probabilistic 3D maps of disaster sites from a sonar and an IR sensor on a pan-tilt unit."""

from __future__ import annotations

from rescuemap.errors import (
    ConfigError,
    MapFormatError,
    PoseError,
    ReadingError,
    RescuemapError,
    SimulationError,
)
from rescuemap.sensors import IR, SONAR, ReadingStatus, SensorSpec

__version__ = "0.1.0"

__all__ = [
    "IR",
    "SONAR",
    "ConfigError",
    "MapFormatError",
    "PoseError",
    "ReadingError",
    "ReadingStatus",
    "RescuemapError",
    "SensorSpec",
    "SimulationError",
    "__version__",
]
