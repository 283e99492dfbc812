"""The simulator: the Mapper robot in MuJoCo (headless), its sonar and IR by ray casting, NIST-style arenas.

The agent talks to :class:`SimBackend` and, where the backend has them, to its :class:`GroundTruthRanges`
(ideal readings); :class:`MujocoBackend` implements both (:class:`GroundTruthBackend`). Pictures of arenas come from
:mod:`rescuemap.sim.render` (imported on demand: it sets ``MUJOCO_GL=egl`` when unset).
"""

from __future__ import annotations

import os

# MuJoCo picks its OpenGL backend when it is first imported; headless machines need EGL (or OSMesa).
os.environ.setdefault("MUJOCO_GL", "egl")

from .backend import (
    GroundTruthBackend,
    GroundTruthRanges,
    MujocoBackend,
    PlaceTarget,
    SettleTimeoutError,
    SimBackend,
    UnstableSimulationError,
)
from .rangefinders import Rangefinder, RangeNoise, SonarPattern, cone_directions
from .robot import RobotParams
from .settings import SimConfig

__all__ = [
    "GroundTruthBackend",
    "GroundTruthRanges",
    "MujocoBackend",
    "PlaceTarget",
    "RangeNoise",
    "Rangefinder",
    "RobotParams",
    "SettleTimeoutError",
    "SimBackend",
    "SimConfig",
    "SonarPattern",
    "UnstableSimulationError",
    "cone_directions",
]
