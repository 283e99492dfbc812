"""Sensor specifications for the sonar and the IR of the thesis, and REP 117 classification of readings.

Values marked *thesis* come from thesis Table 10; values marked *project default* are our own choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_choice, check_finite, check_positive, check_range
from rescuemap.errors import ConfigError

__all__ = ["IR", "SONAR", "ReadingStatus", "SensorSpec", "classify_readings", "echo_band", "region_band"]


class ReadingStatus(IntEnum):
    """What a range reading means (ROS REP 117, plus USARSim's saturation at max range)."""

    VALID = 0
    #: +Inf, or a value equal to the max range: nothing echoed within range; carves free space only.
    NO_RETURN = 1
    #: -Inf: an object closer than the minimum range; no update.
    TOO_CLOSE = 2
    #: NaN: the sensor said the reading is invalid; no update.
    INVALID = 3
    #: Finite but outside [min_range, max_range] (negative values included); discarded.
    OUT_OF_RANGE = 4


@dataclass(frozen=True)
class SensorSpec:
    """One range sensor on the tilt link.

    Attributes:
        name: frame name of the sensor (``sonar`` or ``ir``).
        kind: ``cone`` (a beam of half angle ``half_angle_rad``) or ``line`` (a single ray).
        max_range_m: R, the maximum range (thesis: 5 m for both).
        max_error_m: the error at R (thesis: 0.05 m); the error curve is linear, E(d) = max_error_m * d / R.
        half_angle_rad: beta, half the full beam angle (thesis: 0.0873 rad full, so 0.04365); 0 for a line.
        min_range_m: readings below it are discarded (project default 0: the thesis has no minimum).
        mount_xyz_m: origin of the sensor frame in ``ptz_tilt`` (thesis Table 10); the sensor looks along +x.
        angular_term: for a line, whether the model's angular term (beta - alpha)/beta is taken as 1 (on the
            axis, alpha = 0: project default) or 0 (the thesis's literal wording, which puts line readings
            below 0.5 in Region I; kept for comparison). Cones always use the term.

    Raises:
        ConfigError: a field is missing its kind or out of range (the message names the sensor and the field).
    """

    name: str
    kind: Literal["cone", "line"]
    max_range_m: float = 5.0
    max_error_m: float = 0.05
    half_angle_rad: float = 0.0
    min_range_m: float = 0.0
    mount_xyz_m: tuple[float, float, float] = (0.06, 0.0, 0.0)
    angular_term: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"sensor name must be a non-empty string, got {self.name!r}")
        check_choice(f"{self.name}.kind", self.kind, ("cone", "line"))
        check_positive(f"{self.name}.max_range_m", self.max_range_m)
        check_positive(f"{self.name}.max_error_m", self.max_error_m, allow_zero=True)
        check_range(f"{self.name}.min_range_m", self.min_range_m, 0.0, self.max_range_m)
        if not (self.min_range_m < self.max_range_m):
            raise ConfigError(f"{self.name}.min_range_m must be below max_range_m, got {self.min_range_m}")
        if self.kind == "cone":
            check_range(f"{self.name}.half_angle_rad", self.half_angle_rad, 1e-6, np.pi / 3)
        elif self.half_angle_rad != 0.0:
            raise ConfigError(f"{self.name}.half_angle_rad must be 0 for a line sensor, got {self.half_angle_rad}")
        if len(self.mount_xyz_m) != 3:
            raise ConfigError(f"{self.name}.mount_xyz_m must have 3 components, got {self.mount_xyz_m!r}")
        # A tuple of floats whatever it came as (a TOML list): a spec is hashable, the mapping kernels' models are
        # kept by it.
        mount = tuple(check_finite(f"{self.name}.mount_xyz_m[{i}]", v) for i, v in enumerate(self.mount_xyz_m))
        object.__setattr__(self, "mount_xyz_m", mount)
        if not isinstance(self.angular_term, bool):
            raise ConfigError(f"{self.name}.angular_term must be true or false, got {self.angular_term!r}")

    def error_at(self, distance_m: ArrayLike) -> NDArray[np.float64]:
        """E(d) in metres for distances ``distance_m`` (any shape): linear, E(R) = max_error_m."""
        d = np.asarray(distance_m, dtype=np.float64)
        return self.max_error_m * d / self.max_range_m

    def ideal(self) -> SensorSpec:
        """The same sensor with zero error: the ideal sensor of the reference maps."""
        return replace(self, max_error_m=0.0)


#: The thesis's sonar (Table 10): R = 5 m, 0.05 m error at R, full beam 0.0873 rad, at (0.06, 0, +0.01).
SONAR = SensorSpec(
    name="sonar",
    kind="cone",
    max_range_m=5.0,
    max_error_m=0.05,
    half_angle_rad=0.0873 / 2,
    mount_xyz_m=(0.06, 0.0, 0.01),
)

#: The thesis's IR (Table 10): R = 5 m, 0.05 m error at R, a single ray, at (0.06, 0, -0.01).
IR = SensorSpec(
    name="ir",
    kind="line",
    max_range_m=5.0,
    max_error_m=0.05,
    mount_xyz_m=(0.06, 0.0, -0.01),
)


# The codes as plain ints: looking up an IntEnum member costs a microsecond, paid on every one-reading call.
_VALID, _NO_RETURN, _TOO_CLOSE, _INVALID, _OUT_OF_RANGE = (
    int(s)
    for s in (
        ReadingStatus.VALID,
        ReadingStatus.NO_RETURN,
        ReadingStatus.TOO_CLOSE,
        ReadingStatus.INVALID,
        ReadingStatus.OUT_OF_RANGE,
    )
)


def classify_readings(readings: ArrayLike, spec: SensorSpec) -> NDArray[np.int8]:
    """REP 117 status of each reading (any shape), as :class:`ReadingStatus` codes, dtype int8.

    The valid test is written ``min <= v < max`` so that NaN can never pass it. A reading equal to the max
    range is a no-return (USARSim and MuJoCo's rangefinder saturate there).
    """
    v = np.asarray(readings, dtype=np.float64)
    status = np.full(v.shape, _OUT_OF_RANGE, dtype=np.int8)
    status[(spec.min_range_m <= v) & (v < spec.max_range_m)] = _VALID
    status[(v == spec.max_range_m) | (v == np.inf)] = _NO_RETURN
    status[v == -np.inf] = _TOO_CLOSE
    status[np.isnan(v)] = _INVALID
    return status


def region_band(error_m: ArrayLike, resolution_m: float, cone: ArrayLike) -> NDArray[np.float64]:
    """The half width of Region I (the band ``|r - A| <= band``, :mod:`rescuemap.mapping.sensor_model`): the
    reading's error E, plus half a voxel for a cone, whose voxels are taken by their centres, so that an ideal
    reading (E = 0) still has a one-voxel-thick occupied shell; a line takes the voxels it crosses, E alone.

    Args:
        error_m: E (any shape), in the unit of ``resolution_m`` (metres, or 1 for voxel units).
        resolution_m: the voxel edge.
        cone: whether each reading's beam is a cone (broadcast with ``error_m``).

    Returns:
        float64 array of the broadcast shape. A no-return has no band (its caller gives it 0: it is all Region II).
    """
    return np.asarray(np.asarray(error_m, np.float64) + np.where(cone, 0.5 * resolution_m, 0.0), np.float64)


def echo_band(spec: SensorSpec, reading_m: ArrayLike, resolution_m: float) -> NDArray[np.float64]:
    """(n,) metres: how far beyond a reading ``reading_m`` (n,) a surface may lie and still be one its first echo
    could have come from: Region I's half width on the grid (:func:`region_band`: E(A), plus half a voxel for a
    cone, whose voxels are taken by their centres) plus a voxel's half diagonal, the farthest a hit point lies
    from its voxel's centre. A hit within it lies in a voxel whose centre the reading's Region I may hold; one
    beyond it does not, whichever voxel of the shell a model marks. The band of the experiment's own masks
    (:func:`rescuemap.experiment.visible.first_echoes`) and of the deconvolution's virtual rays
    (:mod:`rescuemap.mapping.deconvolve`)."""
    r = np.asarray(reading_m, np.float64)
    band: NDArray[np.float64] = region_band(spec.error_at(r), resolution_m, spec.kind == "cone") + (
        math.sqrt(3.0) / 2 * resolution_m
    )
    return band
