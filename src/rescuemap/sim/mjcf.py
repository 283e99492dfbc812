"""Turn an :class:`~rescuemap.arenas.Arena` and the Mapper into one MJCF document.

Every arena shape becomes one static geom of the world body with the shape's name, so that the true geometry
of the arena and what MuJoCo simulates are the same solids: boxes, cylinders, capsules and spheres map to the
primitives of the same name (same centre, rotation and sizes), convex meshes to a ``<mesh>`` asset whose
vertices are given in ``world`` (the geom sits at the origin, so MuJoCo's recentring of the mesh is undone by
the geom frame it computes).

Physics options (project defaults): a 2 ms step with the ``implicitfast`` integrator (the servos' damping is
integrated implicitly, so stiff servos stay stable) and two ``noslip`` iterations, which stop MuJoCo's soft
contacts from letting a parked robot creep down a ramp (without them it slides about 2 mm/s on 14 degrees).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rescuemap.arenas import Arena, Box, Capsule, ConvexMesh, Cylinder, Shape, Sphere
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import PtzGeometry
from rescuemap.geometry.quaternions import matrix_to_quaternion, xyzw_to_wxyz
from rescuemap.mapping.sensors import SensorSpec

from .robot import RobotParams, robot_actuators_mjcf, robot_mjcf

__all__ = ["MATERIAL_RGBA", "WORLD_GEOM_GROUP", "arena_geoms_mjcf", "mujoco_quat", "world_mjcf"]

#: Geom group of the arena's solids (seen by the range sensors' rays).
WORLD_GEOM_GROUP = 0

#: Colours of the arena's materials (project defaults; the thesis arena is yellow-painted plywood).
MATERIAL_RGBA = {
    "floor": (0.55, 0.55, 0.52, 1.0),
    "plywood": (0.88, 0.74, 0.42, 1.0),
    "wood": (0.58, 0.4, 0.24, 1.0),
    "pipe": (0.78, 0.78, 0.82, 1.0),
    "metal": (0.35, 0.42, 0.5, 1.0),
    "concrete": (0.63, 0.62, 0.6, 1.0),
    "rubble": (0.52, 0.47, 0.42, 1.0),
    "victim": (0.93, 0.74, 0.6, 1.0),
    "cloth": (0.95, 0.42, 0.08, 1.0),
    "foam": (0.9, 0.88, 0.35, 1.0),
}
_ROBOT_RGBA = {
    "chassis": (0.75, 0.12, 0.1, 1.0),
    "deck": (0.15, 0.15, 0.15, 1.0),
    "tyre": (0.08, 0.08, 0.08, 1.0),
    "hub": (0.7, 0.7, 0.7, 1.0),
    "ptz": (0.2, 0.2, 0.22, 1.0),
    "sonar": (0.75, 0.75, 0.2, 1.0),
    "ir": (0.15, 0.15, 0.6, 1.0),
}


def _f(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def mujoco_quat(R: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The unit quaternion of a rotation (3, 3) in MuJoCo's order (w, x, y, z), w >= 0, as MJCF and ``qpos``
    take it.

    Raises:
        PoseError: ``R`` is not a rotation matrix.
    """
    w, x, y, z = xyzw_to_wxyz(matrix_to_quaternion(R)).tolist()
    return (w, x, y, z)


def _geom(shape: Shape) -> tuple[str, str]:
    """(asset XML, geom XML) of one shape."""
    common = f'name="{shape.name}" material="{shape.material}" group="{WORLD_GEOM_GROUP}" '
    common += 'contype="1" conaffinity="2"'
    if isinstance(shape, ConvexMesh):
        verts = " ".join(_f(*v) for v in np.asarray(shape.vertices))
        faces = " ".join(" ".join(str(int(i)) for i in f) for f in shape.faces)
        asset = f'<mesh name="mesh_{shape.name}" vertex="{verts}" face="{faces}"/>'
        return asset, f'<geom {common} type="mesh" mesh="mesh_{shape.name}"/>'
    if isinstance(shape, Box | Cylinder | Capsule | Sphere):
        pos = f'pos="{_f(*np.asarray(shape.center))}" quat="{_f(*mujoco_quat(shape.rot))}"'
        if isinstance(shape, Box):
            return "", f'<geom {common} type="box" {pos} size="{_f(*shape.h)}"/>'
        if isinstance(shape, Cylinder):
            return "", f'<geom {common} type="cylinder" {pos} size="{_f(shape.radius, shape.half_length)}"/>'
        if isinstance(shape, Capsule):
            return "", f'<geom {common} type="capsule" {pos} size="{_f(shape.radius, shape.half_length)}"/>'
        return "", f'<geom {common} type="sphere" {pos} size="{_f(shape.radius)}"/>'
    raise ConfigError(f"shape {shape.name!r} of type {type(shape).__name__} has no MuJoCo counterpart")


def arena_geoms_mjcf(arena: Arena) -> tuple[str, str]:
    """(assets, world-body geoms) XML of the arena's solids, in the arena's order."""
    assets, geoms = [], []
    for shape in arena.shapes:
        a, g = _geom(shape)
        if a:
            assets.append(a)
        geoms.append(g)
    return "\n".join(assets), "\n".join(geoms)


def world_mjcf(
    arena: Arena,
    *,
    ptz: PtzGeometry,
    sonar: SensorSpec,
    ir: SensorSpec,
    params: RobotParams,
    timestep_s: float,
    robot_pos: tuple[float, float, float],
    robot_quat: tuple[float, float, float, float],
) -> str:
    """The whole MJCF document: options, materials, the arena's solids and the robot."""
    assets, geoms = arena_geoms_mjcf(arena)
    lo, hi = arena.bounds()
    x0, y0, x1, y1 = arena.extent
    materials = "\n".join(
        f'<material name="{n}" rgba="{_f(*rgba)}" specular="0.15" shininess="0.2"/>'
        for n, rgba in {**MATERIAL_RGBA, **_ROBOT_RGBA}.items()
        if n != "floor"
    )
    center = ((x0 + x1) / 2, (y0 + y1) / 2)
    return f"""<mujoco model="rescuemap_{arena.name}_{arena.seed}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep_s!r}" integrator="implicitfast" cone="pyramidal" noslip_iterations="2"/>
  <statistic center="{_f(center[0], center[1], 0.5)}" extent="{_f(max(hi[0] - lo[0], hi[1] - lo[1]))}"/>
  <visual>
    <global offwidth="2560" offheight="1600" fovy="40"/>
    <quality shadowsize="8192" offsamples="4"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
    <map znear="0.01" zfar="60"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.6 0.6 0.57" rgb2="0.5 0.5 0.48" width="256"
             height="256" mark="edge" markrgb="0.35 0.35 0.35"/>
    <material name="floor" texture="grid" texrepeat="{_f(1 / 1.2, 1 / 1.2)}" texuniform="true"
              specular="0.05" reflectance="0"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.88 0.92" rgb2="0.45 0.5 0.58"
             width="256" height="256"/>
    {materials}
    {assets}
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="{_f(center[0], center[1], 10.0)}" dir="0.2 0.3 -1"
           diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1" castshadow="true"/>
    {geoms}
    {robot_mjcf(ptz, sonar, ir, params, pos=robot_pos, quat=robot_quat)}
  </worldbody>
  <actuator>{robot_actuators_mjcf(params)}</actuator>
</mujoco>
"""
