"""Readings for the bag tests: a raster scan of the synthetic box room, as the agent records it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rescuemap.arenas.synthetic import BoxRoom, raster_angles
from rescuemap.geometry.frames import PtzGeometry, pose_to_transform, sensor2world
from rescuemap.io.bags import BagWriter
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec

#: Where the scans start (seconds): a ROS-like epoch, so that stamps are far from zero.
T0_S = 1_700_000_000.0

#: A transform of :func:`tf_msg`: (stamp_ns, parent, child, xyz, quaternion xyzw).
TfRow = tuple[int, str, str, tuple[float, float, float], tuple[float, float, float, float]]


def scan_batches(
    step_rad: float = np.pi / 12,
    base_xy_yaw: tuple[float, float, float] = (1.0, 1.2, 0.3),
    *,
    seed: int | None = 0,
    dt_s: float = 0.05,
    t0_s: float = T0_S,
    specs: tuple[SensorSpec, ...] = (SONAR, IR),
) -> list[ReadingBatch]:
    """One ReadingBatch per sensor of a raster scan in :class:`BoxRoom`; both sensors read at each PTZ pose."""
    room = BoxRoom()
    ptz = PtzGeometry()
    angles = raster_angles(step_rad, ptz)
    x, y, yaw = base_xy_yaw
    base = pose_to_transform(x, y, 0.0, yaw=yaw)
    n = len(angles)
    stamps = t0_s + dt_s * np.arange(1, n + 1, dtype=np.float64)
    rng = np.random.default_rng(seed) if seed is not None else None
    out: list[ReadingBatch] = []
    for spec in specs:
        poses = np.stack([sensor2world(base, pan, tilt, spec.mount_xyz_m, ptz) for pan, tilt in angles])
        dist = room.read(spec, poses, rng)
        out.append(
            ReadingBatch(spec.name, stamps, dist, poses, np.repeat(base[None], n, axis=0), angles[:, 0], angles[:, 1])
        )
    return out


def range_msg(
    bw: BagWriter, stamp_ns: int, frame: str, rad: int, fov: float, rmin: float, rmax: float, value: float
) -> Any:
    """A sensor_msgs/Range of the bag writer's typestore (rosbags builds its message classes at run time)."""
    types = bw.typestore.types
    return types["sensor_msgs/msg/Range"](
        header=bw.header(stamp_ns, frame),
        radiation_type=rad,
        field_of_view=fov,
        min_range=rmin,
        max_range=rmax,
        range=value,
    )


def tf_msg(bw: BagWriter, rows: Sequence[TfRow]) -> Any:
    """A TFMessage of (stamp_ns, parent, child, xyz, quaternion xyzw) rows, quaternions written as given."""
    types = bw.typestore.types
    out: list[Any] = []
    for stamp, parent, child, xyz, q in rows:
        tr = types["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2])
        rot = types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
        out.append(
            types["geometry_msgs/msg/TransformStamped"](
                header=bw.header(stamp, parent),
                child_frame_id=child,
                transform=types["geometry_msgs/msg/Transform"](translation=tr, rotation=rot),
            )
        )
    return types["tf2_msgs/msg/TFMessage"](transforms=out)
