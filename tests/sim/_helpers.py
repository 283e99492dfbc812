"""Small arenas with known geometry for analytic sensor tests."""

from __future__ import annotations

import math

import numpy as np

from rescuemap.arenas import Arena, Box, Cylinder, NamedPosition, Shape
from rescuemap.arenas.shapes import rotation_about_z

#: The face of the test wall the robot looks at (x, metres).
WALL_FACE_X = 2.99


def wall_arena(*extra: Shape, wall_yaw: float = 0.0, name: str = "wall") -> Arena:
    """A floor, a wall with its face at x = 2.99 m before a robot at the origin heading +x, and extras."""
    shapes: list[Shape] = [
        Box("floor", center=(0.5, 0, -0.05), half_size=(3.0, 3.0, 0.05), material="floor", kind="floor"),
        Box(
            "wall_0",
            center=(WALL_FACE_X + 0.01, 0, 0.6),
            half_size=(0.01, 2.5, 0.6),
            rotation=rotation_about_z(wall_yaw),
            kind="wall",
        ),
        *extra,
    ]
    return Arena(name, 0, "test", shapes, [NamedPosition("1", 0.0, 0.0, 0.0)], extent=(-2.0, -2.5, 3.0, 2.5))


def post(name: str, x: float, y: float, radius: float = 0.01) -> Cylinder:
    return Cylinder(name, center=(x, y, 0.6), radius=radius, half_length=0.6, kind="pipe", material="pipe")


def sensor_ray_distance_to_wall(T: np.ndarray) -> float:
    """Distance along the +x axis of a sensor pose ``T`` to the plane x = WALL_FACE_X."""
    origin, direction = T[:3, 3], T[:3, 0]
    return float((WALL_FACE_X - origin[0]) / direction[0])


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, float(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b)))))
