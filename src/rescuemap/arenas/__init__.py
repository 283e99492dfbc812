"""Rescue arenas described as solids, with their true geometry; no simulator code here.

``get_arena(name, seed)`` builds one of the arenas of :func:`list_arenas` (``yellow``, ``orange``, ``red``),
with its named positions and the routes between them (``Arena.route``); the simulator (:mod:`rescuemap.sim`)
turns its shapes into MuJoCo geoms, and the evaluation compares maps with its true surfaces
(``sample_surface``, ``contains``, ``surface_distance``).
"""

from __future__ import annotations

from .arena import ROBOT_KEEPOUT_RADIUS_M, Arena, NamedPosition, Victim, Waypoints
from .library import REQUIRED_POSITIONS, describe_arena, get_arena, list_arenas
from .shapes import Box, Capsule, ConvexMesh, Cylinder, Shape, Sphere

__all__ = [
    "REQUIRED_POSITIONS",
    "ROBOT_KEEPOUT_RADIUS_M",
    "Arena",
    "Box",
    "Capsule",
    "ConvexMesh",
    "Cylinder",
    "NamedPosition",
    "Shape",
    "Sphere",
    "Victim",
    "Waypoints",
    "describe_arena",
    "get_arena",
    "list_arenas",
]
