"""Readings for the bag tests: a raster scan of the synthetic box room, as the agent records it."""

from __future__ import annotations

import numpy as np

from rescuemap.frames import PtzGeometry, pose_to_transform, sensor2world
from rescuemap.readings import ReadingBatch
from rescuemap.sensors import IR, SONAR, SensorSpec
from rescuemap.synthetic import BoxRoom, raster_angles

#: Where the scans start (seconds): a ROS-like epoch, so that stamps are far from zero.
T0_S = 1_700_000_000.0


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
    stamps = t0_s + dt_s * np.arange(1, n + 1)
    rng = np.random.default_rng(seed) if seed is not None else None
    out = []
    for spec in specs:
        poses = np.stack([sensor2world(base, pan, tilt, spec.mount_xyz_m, ptz) for pan, tilt in angles])
        dist = room.read(spec, poses, rng)
        out.append(
            ReadingBatch(spec.name, stamps, dist, poses, np.repeat(base[None], n, axis=0), angles[:, 0], angles[:, 1])
        )
    return out
