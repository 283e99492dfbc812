"""What the agent needs from a robot, simulated or real: the :class:`SimBackend` protocol (no MuJoCo here).

The agent of the experiment, a ROS robot driver or a bag replayer all look the same to the mapping code: they
command the pan-tilt unit, wait for it to settle, read both range sensors and ask for the ground-truth pose.
This module holds only that interface, so that a backend that is not MuJoCo (a robot, a replayed bag) and the
agent itself import without MuJoCo installed; :class:`~rescuemap.sim.backend.MujocoBackend` implements it.

A simulator knows more than a real robot: the ideal (noise-free) reading of the rays a sensor casts. That is
:class:`GroundTruthRanges`, a separate protocol because a robot or a bag replay cannot give it; a backend that
has both is a :class:`GroundTruthBackend`, which the MuJoCo backend declares it implements (so mypy checks it
does). The agent asks ``isinstance(backend, GroundTruthRanges)`` and records NaN ideal readings for a backend
without them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from rescuemap.errors import SimulationError
from rescuemap.geometry.frames import PtzGeometry
from rescuemap.mapping.sensors import SensorSpec

__all__ = ["GroundTruthBackend", "GroundTruthRanges", "PlaceTarget", "SettleTimeoutError", "SimBackend"]

_F64 = NDArray[np.float64]
#: A named position, (x, y, yaw) on the floor, or a (4, 4) ``base_link -> world`` pose.
PlaceTarget = str | Sequence[float] | NDArray[np.float64]


class SettleTimeoutError(SimulationError):
    """The pan-tilt unit did not settle within the timeout (:meth:`SimBackend.settle`)."""


@runtime_checkable
class SimBackend(Protocol):
    """What the agent needs from a robot, simulated or real. Angles in radians, lengths in metres.

    Range readings follow SPEC §2: the sensor's max range when nothing echoes; REP 117 values (NaN, +-inf)
    may come from backends that replay real data.
    """

    @property
    def sonar(self) -> SensorSpec:
        """The sonar's specification (as simulated or as mounted)."""
        ...

    @property
    def ir(self) -> SensorSpec:
        """The IR's specification."""
        ...

    @property
    def ptz(self) -> PtzGeometry:
        """Where the pan-tilt unit sits and its limits (which the backend enforces)."""
        ...

    def set_ptz(self, pan_rad: float, tilt_rad: float) -> None:
        """Command the pan-tilt unit.

        Raises:
            ConfigError: an angle beyond the limits or not finite.
        """
        ...

    def ptz_state(self) -> tuple[float, float, bool]:
        """Measured (pan, tilt) and whether the unit has settled on its command."""
        ...

    def settle(self, timeout_s: float | None = None) -> float:
        """Wait until the PTZ has settled; returns the (simulated) seconds it took.

        Raises:
            SettleTimeoutError: the PTZ did not settle within ``timeout_s`` (the backend's default if None).
        """
        ...

    def read_sonar(self) -> float:
        """One sonar reading."""
        ...

    def read_ir(self) -> float:
        """One IR reading."""
        ...

    def pose(self) -> _F64:
        """Ground truth ``base_link -> world`` (4, 4)."""
        ...

    def drive(self, left_mps: float, right_mps: float) -> None:
        """Set the wheel speeds of the left and right sides (teleoperation)."""
        ...

    def step(self, seconds: float) -> None:
        """Let time pass."""
        ...

    def time(self) -> float:
        """Seconds since the backend started."""
        ...

    def place(self, where: PlaceTarget) -> None:
        """Put the robot at a named position, at (x, y, yaw) on the floor, or at a (4, 4) pose."""
        ...


@runtime_checkable
class GroundTruthRanges(Protocol):
    """The ideal readings a simulator can give besides the noisy ones: same rays, same state, no noise drawn.

    Each is what the matching ``read_*`` would return without noise if called now (SPEC §2 values: the max
    range when nothing echoes, -inf closer than the min range), metres.
    """

    def true_sonar(self) -> float:
        """The ideal sonar reading of the current state."""
        ...

    def true_ir(self) -> float:
        """The ideal IR reading of the current state."""
        ...


@runtime_checkable
class GroundTruthBackend(SimBackend, GroundTruthRanges, Protocol):
    """A :class:`SimBackend` that also gives :class:`GroundTruthRanges` (a simulator, not a robot or a bag)."""
