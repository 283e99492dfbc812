"""The ground robot as the terrain analysis sees it: its footprint, wheels and height, and the limits of what
it drives over (:class:`RobotSpec`), and the robots known by name (``mapper``).

The Mapper's body (SPEC §1, thesis Table 9, and the MJCF of :mod:`rescuemap.sim.robot`, whose numbers these
repeat and a test keeps equal): wheels of radius 0.131 m and width 0.095 m on axles at x = +-0.132 m,
y = +-0.204 m, so the wheels span x in [-0.263, 0.263] m and y in [-0.2515, 0.2515] m of ``base_link``; the
pan-tilt unit on its bracket reaches x = 0.36 m (pan axis at 0.30 m, sensors 0.06 m ahead of it); the deck on
the chassis is the highest part, 0.28 m above the ground. The readings come from the pan-tilt unit: its origin
(the pan and tilt axes) is at (0.30, 0, 0.145) m of ``base_link`` (SPEC §1), and the sensors sit 0.06 m ahead
of it on the tilt link, 0.01 m above and below its axis: the distances of the analysis (a voxel's from the
sensor, for its error band; a void's from the robot) are from that origin, not from the base on the floor.

The limits are **project defaults** (the thesis gives none), after the rated values of the Pioneer 3-AT, the
P2AT's successor: a step of 0.10 m (about three quarters of the wheel radius), a grade of 35 % (19.3 degrees),
and a clearance of the robot's height plus 0.02 m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rescuemap.checks import check_finite, check_positive, check_range
from rescuemap.errors import ConfigError

__all__ = ["MAPPER", "ROBOTS", "RobotSpec", "robot_spec"]


@dataclass(frozen=True)
class RobotSpec:
    """A ground robot: its body (metres, frame ``base_link``: x forward, y left, z up, origin on the ground
    under the body's centre) and the terrain it can drive over.

    Attributes:
        name: what the robot is called (``mapper``).
        footprint_m: ``(x_min, x_max, y_min, y_max)`` of the body's outline seen from above, wheels and
            pan-tilt unit included; the origin lies inside it.
        wheel_radius_m: radius of the wheels.
        height_m: height of the body's highest part above the ground.
        max_step_m: the highest step between neighbouring ground columns it drives over.
        max_slope_rad: the steepest slope it drives on.
        min_clearance_m: the least free height above the ground it drives under (at least ``height_m``).
        sensor_xyz_m: where its range sensors look from: the origin of the pan-tilt unit, ``base_link``.

    Raises:
        ConfigError: a value is not a finite number, the footprint does not hold the origin, a length is not
            > 0, the slope is not within (0, pi/2), or ``min_clearance_m`` is below ``height_m``.
    """

    name: str
    footprint_m: tuple[float, float, float, float]
    wheel_radius_m: float
    height_m: float
    max_step_m: float = 0.10
    max_slope_rad: float = math.atan(0.35)
    min_clearance_m: float = 0.30
    sensor_xyz_m: tuple[float, float, float] = (0.30, 0.0, 0.145)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"robot name must be a non-empty string, got {self.name!r}")
        if len(self.footprint_m) != 4:
            raise ConfigError(f"robot {self.name!r}: footprint_m must be (x_min, x_max, y_min, y_max)")
        x0, x1, y0, y1 = (check_finite(f"robot {self.name!r} footprint_m[{i}]", v) for i, v in
                          enumerate(self.footprint_m))  # fmt: skip
        if not (x0 < 0.0 < x1 and y0 < 0.0 < y1):
            raise ConfigError(
                f"robot {self.name!r}: footprint_m {self.footprint_m} must hold the origin (x_min < 0 < x_max, "
                "y_min < 0 < y_max)"
            )
        object.__setattr__(self, "footprint_m", (x0, x1, y0, y1))
        if len(self.sensor_xyz_m) != 3:
            raise ConfigError(f"robot {self.name!r}: sensor_xyz_m must be (x, y, z)")
        sx, sy, sz = (check_finite(f"robot {self.name!r} sensor_xyz_m[{i}]", v) for i, v in
                      enumerate(self.sensor_xyz_m))  # fmt: skip
        object.__setattr__(self, "sensor_xyz_m", (sx, sy, sz))
        for field in ("wheel_radius_m", "height_m", "max_step_m", "min_clearance_m"):
            object.__setattr__(self, field, check_positive(f"robot {self.name!r} {field}", getattr(self, field)))
        slope = check_range(f"robot {self.name!r} max_slope_rad", self.max_slope_rad, 1e-6, math.pi / 2 - 1e-6)
        object.__setattr__(self, "max_slope_rad", slope)
        if not self.min_clearance_m >= self.height_m:
            raise ConfigError(
                f"robot {self.name!r}: min_clearance_m {self.min_clearance_m} m is below its height {self.height_m} m"
            )

    @property
    def inscribed_radius_m(self) -> float:
        """Radius of the largest circle about the origin inside the footprint: closer to an obstacle than
        this, the robot collides whatever its heading."""
        x0, x1, y0, y1 = self.footprint_m
        return min(-x0, x1, -y0, y1)

    @property
    def circumscribed_radius_m(self) -> float:
        """Radius of the smallest circle about the origin holding the footprint: farther from every obstacle
        than this, the robot turns on the spot without touching one."""
        x0, x1, y0, y1 = self.footprint_m
        return max(math.hypot(x, y) for x in (x0, x1) for y in (y0, y1))

    def sensor_origin(self, base_xyz_m: Sequence[float], yaw_rad: float | None) -> tuple[float, float, float]:
        """Where the sensors look from (``world``, metres), the robot's ``base_link`` at ``base_xyz_m`` heading
        ``yaw_rad`` (about +z, REP 103). Without the heading only the height is known: the point above the base
        at the sensors' height (off by at most the unit's reach ahead of the base, 0.30 m for the Mapper)."""
        x, y, z = (float(v) for v in base_xyz_m)
        sx, sy, sz = self.sensor_xyz_m
        if yaw_rad is None:
            return (x, y, z + sz)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        return (x + c * sx - s * sy, y + s * sx + c * sy, z + sz)

    def to_dict(self) -> dict[str, Any]:
        """Plain values for JSON (angles also in degrees, for people)."""
        return {
            "name": self.name,
            "footprint_m": list(self.footprint_m),
            "wheel_radius_m": self.wheel_radius_m,
            "height_m": self.height_m,
            "max_step_m": self.max_step_m,
            "max_slope_rad": self.max_slope_rad,
            "max_slope_deg": math.degrees(self.max_slope_rad),
            "min_clearance_m": self.min_clearance_m,
            "sensor_xyz_m": list(self.sensor_xyz_m),
            "inscribed_radius_m": self.inscribed_radius_m,
            "circumscribed_radius_m": self.circumscribed_radius_m,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RobotSpec:
        """The robot written by :meth:`to_dict` (derived values are ignored; without ``sensor_xyz_m``, as files
        written before it was recorded, the Mapper's).

        Raises:
            ConfigError: a key is missing, or a value is not valid for :class:`RobotSpec`.
        """
        try:
            x0, x1, y0, y1 = (float(v) for v in d["footprint_m"])
            sx, sy, sz = (float(v) for v in d.get("sensor_xyz_m", cls.sensor_xyz_m))
            return cls(
                name=str(d["name"]),
                footprint_m=(x0, x1, y0, y1),
                wheel_radius_m=d["wheel_radius_m"],
                height_m=d["height_m"],
                max_step_m=d["max_step_m"],
                max_slope_rad=d["max_slope_rad"],
                min_clearance_m=d["min_clearance_m"],
                sensor_xyz_m=(sx, sy, sz),
            )
        except ConfigError:
            raise
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"robot description {d!r} is incomplete ({type(err).__name__}: {err})") from err


#: The Mapper of SPEC §1 with the project's default limits (module docstring).
MAPPER = RobotSpec(
    name="mapper",
    footprint_m=(-0.263, 0.36, -0.2515, 0.2515),
    wheel_radius_m=0.131,
    height_m=0.28,
)

#: Robots by the name ``rescuemap analyze --robot`` takes.
ROBOTS = {MAPPER.name: MAPPER}


def robot_spec(name: str) -> RobotSpec:
    """The robot called ``name`` (see :data:`ROBOTS`).

    Raises:
        ConfigError: no robot has that name; the message lists the known ones.
    """
    try:
        return ROBOTS[name]
    except KeyError:
        raise ConfigError(f"unknown robot {name!r}; known robots: {', '.join(ROBOTS)}") from None
