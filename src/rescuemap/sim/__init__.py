"""The simulator: the interface the agent talks to, and the Mapper robot in MuJoCo (headless) behind it.

:mod:`.protocol` holds the interface (:class:`SimBackend`, :class:`GroundTruthRanges` for the ideal readings,
:class:`GroundTruthBackend` for both) and imports without MuJoCo, so a ROS robot or a replayed bag can stand in
for the simulator on a machine without it. :class:`MujocoBackend` implements both; it, the ray-casting
rangefinders and the other MuJoCo-backed names are loaded on first use, so ``import rescuemap.sim`` and
``from rescuemap.sim import SimBackend`` never import MuJoCo. Pictures of arenas come from
:mod:`rescuemap.sim.render` (imported on demand: it sets ``MUJOCO_GL=egl`` when unset).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .protocol import GroundTruthBackend, GroundTruthRanges, PlaceTarget, SettleTimeoutError, SimBackend
from .robot import RobotParams

if TYPE_CHECKING:
    from .backend import MujocoBackend, UnstableSimulationError
    from .rangefinders import Rangefinder, RangeNoise, SonarPattern, cone_directions
    from .settings import SimConfig

_LAZY = {
    "MujocoBackend": "rescuemap.sim.backend",
    "UnstableSimulationError": "rescuemap.sim.backend",
    "Rangefinder": "rescuemap.sim.rangefinders",
    "RangeNoise": "rescuemap.sim.rangefinders",
    "SonarPattern": "rescuemap.sim.rangefinders",
    "cone_directions": "rescuemap.sim.rangefinders",
    "SimConfig": "rescuemap.sim.settings",  # it holds a SonarPattern, which lives with the ray caster
}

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


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rescuemap.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
