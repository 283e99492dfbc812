"""The whole analysis of one map, as ``rescuemap analyze`` and the report's figures run it: the 2D map, the
terrain, where the robot can drive and the voids (:func:`analyze_map`, :class:`MapAnalysis`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rescuemap.checks import check_array, check_finite
from rescuemap.errors import ConfigError
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap

from .evidence import line_hits, surface_states
from .projection import Grid2D, project
from .robot import MAPPER, RobotSpec
from .terrain import FILL_RADIUS_M, OVERHEAD_RADIUS_M, SLOPE_RADIUS_M, SUPPORT_RADIUS_M, terrain
from .traversability import Traversability, traversability
from .voids import CLOSING_M, MIN_VOLUME_M3, Void, find_voids
from .voxelstates import MAX_HEIGHT_M, occupied_threshold_of, voxel_states

__all__ = ["MapAnalysis", "analyze_map", "robot_position_of", "robot_yaw_of"]


@dataclass(frozen=True, eq=False)
class MapAnalysis:
    """What :func:`analyze_map` finds in a map.

    Attributes:
        grid: the 2D map (:func:`~rescuemap.analysis.projection.project`).
        traversability: the terrain and where the robot can drive (its ``terrain`` is the 2.5D layer).
        voids: the voids, largest first.
        robot_xyz_m: the robot's position (its ``base_link``), if known.
        sensor_xyz_m: where its sensors looked from (:meth:`~rescuemap.analysis.robot.RobotSpec.sensor_origin`),
            what the distances are measured from; None when the robot's position is unknown.
        parameters: every parameter used, for the record.
    """

    grid: Grid2D
    traversability: Traversability
    voids: tuple[Void, ...]
    robot_xyz_m: tuple[float, float, float] | None
    sensor_xyz_m: tuple[float, float, float] | None
    parameters: dict[str, Any] = field(default_factory=dict)


def robot_yaw_of(metadata: Mapping[str, Any]) -> float | None:
    """The heading (radians) of the map's last robot position (``robot_positions``' ``yaw``), or None if it has
    none.

    Raises:
        ConfigError: the yaw is there but not a finite number.
    """
    raw = metadata.get("robot_positions")
    if not isinstance(raw, Sequence) or isinstance(raw, str | bytes) or not raw:
        return None
    last = raw[-1]
    if not isinstance(last, Mapping) or "yaw" not in last:
        return None
    return check_finite("robot position yaw", last["yaw"])


def robot_position_of(metadata: Mapping[str, Any]) -> tuple[float, float, float] | None:
    """The robot's last position ``(x, y, z)`` in a map's metadata (``robot_positions``, as the viewer reads
    them), or None if it has none.

    Raises:
        ConfigError: ``robot_positions`` is there but its last entry lacks x, y or z, or they are not finite.
    """
    raw = metadata.get("robot_positions")
    if not isinstance(raw, Sequence) or isinstance(raw, str | bytes) or not raw:
        return None
    last = raw[-1]
    if not isinstance(last, Mapping) or not all(k in last for k in ("x", "y", "z")):
        raise ConfigError(f"the map's last robot position {last!r} lacks x, y or z")
    return (
        check_finite("robot position x", last["x"]),
        check_finite("robot position y", last["y"]),
        check_finite("robot position z", last["z"]),
    )


def analyze_map(
    m: VoxelMap,
    *,
    robot: RobotSpec = MAPPER,
    z_min_m: float | None = None,
    z_max_m: float | None = None,
    mode: str = "trinary",
    threshold: float | None = None,
    max_height_m: float = MAX_HEIGHT_M,
    fill_radius_m: float = FILL_RADIUS_M,
    support_radius_m: float = SUPPORT_RADIUS_M,
    slope_radius_m: float = SLOPE_RADIUS_M,
    overhead_radius_m: float = OVERHEAD_RADIUS_M,
    closing_m: float = CLOSING_M,
    min_volume_m3: float = MIN_VOLUME_M3,
    robot_xyz_m: Sequence[float] | None = None,
    robot_yaw_rad: float | None = None,
    surface_evidence: bool = True,
    line_readings: Sequence[ReadingBatch] = (),
    line_spec: SensorSpec = IR,
) -> MapAnalysis:
    """The 2D map (between ``z_min_m`` and ``z_max_m``, in ``mode``), the terrain and traversability for
    ``robot``, and the voids of ``m``. The robot stood at ``robot_xyz_m`` heading ``robot_yaw_rad`` or, without
    them, at the map's last robot position (:func:`robot_position_of`, :func:`robot_yaw_of`), if any; the
    distances (a voxel's from the sensor, a void's from the robot) are from where its sensors looked from
    (:meth:`~rescuemap.analysis.robot.RobotSpec.sensor_origin`: the pan-tilt unit, 0.145 m above the Mapper's
    base; without the heading, the point at that height above the base). A voxel is occupied above ``threshold``,
    by default the map's own (its preset's, as ``rescuemap export`` exports it: 0.7 for the default preset's maps;
    :func:`~rescuemap.analysis.voxelstates.occupied_threshold_of`), for the 2D map, the terrain and the voids alike.

    With ``surface_evidence`` the terrain rests only on the occupied voxels that are evidence of a surface
    (:func:`~rescuemap.analysis.evidence.surface_states`: one on-axis reading's support, not seen through within
    the error band), the distances to the sensor taken from that origin (the range of the sensors when it is
    unknown); the voids always see every occupied voxel (a weak one still closes a wall).

    Raises:
        ConfigError: a parameter is out of range, a height lies outside the map's extent, or ``robot_yaw_rad``
            is not a finite number.
        ArrayError: the map holds no voxel, or ``robot_xyz_m`` is not three finite numbers.
        AnalysisError: the map is too small to analyse, too large, or has no ground.
    """
    # The dense box first: it says why a map is too small or has no ground before any height is looked at.
    threshold = occupied_threshold_of(m, threshold)
    states = voxel_states(m, threshold=threshold, max_height_m=max_height_m)
    grid = project(m, z_min_m=z_min_m, z_max_m=z_max_m, robot=robot, mode=mode, threshold=threshold)
    if robot_xyz_m is None:
        where = robot_position_of(m.metadata)
        yaw = robot_yaw_of(m.metadata) if robot_yaw_rad is None else check_finite("robot_yaw_rad", robot_yaw_rad)
    else:
        x, y, z = (float(v) for v in check_array("robot_xyz_m", robot_xyz_m, (3,)))
        where = (x, y, z)
        yaw = None if robot_yaw_rad is None else check_finite("robot_yaw_rad", robot_yaw_rad)
    sensor = None if where is None else robot.sensor_origin(where, yaw)
    placed = None
    if surface_evidence and line_readings:
        placed = np.zeros(states.state.shape, dtype=bool)
        for b in line_readings:
            placed |= line_hits(states, line_spec, b.sensor2world, b.distance_m)
    ground_states = surface_states(states, m, sensor_xyz_m=sensor, placed=placed)[0] if surface_evidence else states
    layer = terrain(
        ground_states,
        fill_radius_m=fill_radius_m,
        support_radius_m=support_radius_m,
        slope_radius_m=slope_radius_m,
        overhead_radius_m=overhead_radius_m,
    )
    trav = traversability(layer, robot)
    voids = find_voids(states, min_volume_m3=min_volume_m3, closing_m=closing_m, robot_xyz_m=sensor)
    xyz = None if where is None else (float(where[0]), float(where[1]), float(where[2]))
    assert grid.z_range_m is not None
    parameters = {
        "robot": robot.to_dict(),
        "z_min_m": grid.z_range_m[0],
        "z_max_m": grid.z_range_m[1],
        "mode": mode,
        "threshold": threshold,
        "floor_m": states.floor_m,
        "max_height_m": max_height_m,
        "fill_radius_m": fill_radius_m,
        "support_radius_m": support_radius_m,
        "slope_radius_m": slope_radius_m,
        "overhead_radius_m": overhead_radius_m,
        "closing_m": closing_m,
        "min_volume_m3": min_volume_m3,
        "surface_evidence": surface_evidence,
        "line_readings": int(sum(len(b) for b in line_readings)),
        "robot_xyz_m": None if xyz is None else list(xyz),
        "robot_yaw_rad": yaw,
        "sensor_xyz_m": None if sensor is None else list(sensor),
    }
    return MapAnalysis(grid, trav, voids, xyz, sensor, parameters)
