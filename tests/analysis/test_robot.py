"""The robot the analysis judges the terrain for: its numbers, their checks, and that they are the simulator's."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rescuemap.analysis.robot import MAPPER, ROBOTS, RobotSpec, robot_spec
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import PtzGeometry
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.sim.robot import WHEEL_POSITIONS_M, WHEEL_RADIUS_M, WHEEL_WIDTH_M, RobotParams, robot_mjcf


def test_the_mapper_radii_and_limits() -> None:
    assert MAPPER.inscribed_radius_m == pytest.approx(0.2515)
    assert MAPPER.circumscribed_radius_m == pytest.approx(math.hypot(0.36, 0.2515))
    assert MAPPER.max_step_m == 0.10
    assert math.degrees(MAPPER.max_slope_rad) == pytest.approx(19.29, abs=0.01)  # a 35 % grade
    assert MAPPER.min_clearance_m == pytest.approx(MAPPER.height_m + 0.02)
    assert robot_spec("mapper") is MAPPER and ROBOTS == {"mapper": MAPPER}


def test_the_mapper_is_the_simulated_robot() -> None:
    """The body's numbers repeat those of the MJCF the simulator builds: the wheels, the PTZ's reach, the deck."""
    xs = [x for x, _, _ in WHEEL_POSITIONS_M.values()]
    ys = [y for _, y, _ in WHEEL_POSITIONS_M.values()]
    assert MAPPER.wheel_radius_m == WHEEL_RADIUS_M
    x0, x1, y0, y1 = MAPPER.footprint_m
    assert x0 == pytest.approx(min(xs) - WHEEL_RADIUS_M)
    assert y1 == pytest.approx(max(ys) + WHEEL_WIDTH_M / 2) and y0 == pytest.approx(-y1)
    # The PTZ reaches its pan axis plus the sensors' mount ahead of it (both sensors at 0.06 m on the tilt link).
    assert x1 == pytest.approx(PtzGeometry().ptz_xyz_m[0] + max(SONAR.mount_xyz_m[0], IR.mount_xyz_m[0]))
    xml = robot_mjcf(PtzGeometry(), SONAR, IR, RobotParams(), pos=(0, 0, 0), quat=(1, 0, 0, 0))
    deck = re.search(r'name="deck" type="box" pos="([^"]+)" size="([^"]+)"', xml)
    assert deck is not None
    top = float(deck.group(1).split()[2]) + float(deck.group(2).split()[2])
    assert MAPPER.height_m == pytest.approx(top)


def test_the_sensors_look_from_the_pan_tilt_unit() -> None:
    """The distances start at the PTZ's origin, 0.30 m ahead of the base and 0.145 m up (SPEC §1): from a base at
    (1, 2, 0) heading 90 degrees, at (1, 2.3, 0.145); heading unknown, at (1, 2, 0.145), the height alone."""
    assert MAPPER.sensor_xyz_m == PtzGeometry().ptz_xyz_m
    assert MAPPER.sensor_origin((1.0, 2.0, 0.0), math.pi / 2) == pytest.approx((1.0, 2.3, 0.145))
    assert MAPPER.sensor_origin((1.0, 2.0, 0.0), 0.0) == pytest.approx((1.3, 2.0, 0.145))
    assert MAPPER.sensor_origin((1.0, 2.0, 0.0), None) == pytest.approx((1.0, 2.0, 0.145))


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-1, 1), st.floats(-10, 10))
def test_the_sensors_are_the_units_reach_from_the_base_at_any_heading(x: float, y: float, z: float, yaw: float) -> None:
    sx, sy, sz = MAPPER.sensor_origin((x, y, z), yaw)
    assert math.hypot(sx - x, sy - y) == pytest.approx(math.hypot(*MAPPER.sensor_xyz_m[:2]), abs=1e-9)
    assert sz == pytest.approx(z + 0.145) and MAPPER.sensor_origin((x, y, z), None)[2] == sz
    # Ahead of the base: along the heading.
    assert (sx - x) * math.cos(yaw) + (sy - y) * math.sin(yaw) == pytest.approx(0.30, abs=1e-9)


def test_round_trip_and_bad_values() -> None:
    assert RobotSpec.from_dict(MAPPER.to_dict()) == MAPPER
    old = {k: v for k, v in MAPPER.to_dict().items() if k != "sensor_xyz_m"}  # a file written before it was kept
    assert RobotSpec.from_dict(old) == MAPPER
    with pytest.raises(ConfigError, match=r"sensor_xyz_m\[2\]"):
        replace(MAPPER, sensor_xyz_m=(0.3, 0.0, math.nan))
    with pytest.raises(ConfigError, match="must hold the origin"):
        replace(MAPPER, footprint_m=(0.1, 0.3, -0.2, 0.2))
    with pytest.raises(ConfigError, match="below its height"):
        replace(MAPPER, min_clearance_m=0.2)
    with pytest.raises(ConfigError, match="max_slope_rad"):
        replace(MAPPER, max_slope_rad=math.pi / 2)
    with pytest.raises(ConfigError, match="max_step_m must be > 0"):
        replace(MAPPER, max_step_m=0.0)
    with pytest.raises(ConfigError, match="unknown robot 'rover'; known robots: mapper"):
        robot_spec("rover")
    with pytest.raises(ConfigError, match="incomplete"):
        RobotSpec.from_dict({"name": "x"})
