"""The two kinds of bag of issue 15's targets, built with their true geometry, and the two measures of a map's
cloud against it.

* **A** (:func:`ptz_room_bag`): a thesis-like PTZ raster of a :class:`BoxRoom` from one base pose, a narrow sonar
  (5 degrees by default) and the IR, ideal readings, a ROS 2 bag (:func:`~rescuemap.io.bags.write_readings_bag`,
  the messages ``rescuemap record`` writes).
* **B** (:func:`corridor_bag`): a base driving down an L-shaped corridor (a :class:`BoxRoom` with one box filling
  the inside of the L), a ring of eight sonars (15 degrees by default) and one forward IR on ``base_link``,
  odometry on ``/tf`` (``odom -> base_link`` at 20 Hz, readings at 5 Hz between its stamps), the mounts on
  ``/tf_static``, Gaussian noise of 1 % of the range, and 5 % of the readings specular misses reported as the
  max range; a ROS 1 bag.

Readings are first echoes: the shortest distance over rays sampling the beam (its axis and rings about a
degree apart), exact ray/box intersections. The true hit point of a reading is the point that ray hit (none
for a miss or nothing within range). The true surfaces are the faces of the room and its boxes that border the
free space, sampled every :data:`SURFACE_STEP_M` (so a distance to them is within half a sample diagonal, 7 mm,
of the exact one).

:func:`cloud_scores` gives the two measures of the targets: the share of a cloud's points within ``tol_m`` of a
true surface (precision) and the share of the true hit points within ``tol_m`` of a cloud point (coverage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from bag_scenes import T0_S, range_msg, tf_msg
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rescuemap.arenas.synthetic import BoxRoom, raster_angles
from rescuemap.geometry.frames import PtzGeometry, pose_to_transform, sensor2world
from rescuemap.io.bags import Storage, open_bag, write_readings_bag
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec

__all__ = [
    "SURFACE_STEP_M",
    "TargetBag",
    "cloud_scores",
    "corridor_bag",
    "corridor_room",
    "first_echoes",
    "ptz_room_bag",
    "surface_points",
]

#: Spacing of the samples of the true surfaces, metres.
SURFACE_STEP_M = 0.01
#: Rays across a beam: rings about this far apart (radians, about a degree), at least three.
_RING_STEP_RAD = math.radians(1.0)


@dataclass(frozen=True)
class TargetBag:
    """A bag on disk and its truth: ``surfaces`` (m, 3) and ``hits`` (h, 3), metres in the bag's fixed frame;
    ``poses`` maps a sensor frame to the stamps (n,) ns of its readings and its true poses (n, 4, 4) then."""

    path: Path
    surfaces: NDArray[np.float64]
    hits: NDArray[np.float64]
    readings: int
    misses: int
    poses: dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]] = field(default_factory=dict)


def _beam_dirs(spec: SensorSpec) -> NDArray[np.float64]:
    """Unit directions (k, 3) in the sensor frame sampling the beam: the axis, then rings out to its edge."""
    out = [np.array([1.0, 0.0, 0.0])]
    if spec.kind == "cone":
        rings = max(3, math.ceil(spec.half_angle_rad / _RING_STEP_RAD))
        for ring in range(1, rings + 1):
            a = spec.half_angle_rad * ring / rings
            n = 8 * ring
            phi = 2 * np.pi * np.arange(n) / n
            out.extend(np.column_stack([np.full(n, np.cos(a)), np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi)]))
    return np.stack(out)


def first_echoes(
    room: BoxRoom, spec: SensorSpec, poses: NDArray[np.float64], *, floor_echoes: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Ideal first-echo distances (n,) metres of ``spec`` from sensor poses (n, 4, 4), capped at the max range,
    and the hit points (n, 3) (NaN where nothing lies within the range).

    Without ``floor_echoes`` the floor and the ceiling give no echo: a ray that meets them first is lost, as
    sound is at the grazing incidence of a horizontal sonar ring (it reflects away, specularly); the walls and
    boxes, which the obstacles of :func:`corridor_room` span floor to ceiling, still do.
    """
    local = _beam_dirs(spec)
    dirs = np.einsum("nij,rj->nri", poses[:, :3, :3], local)
    origins = np.broadcast_to(poses[:, None, :3, 3], dirs.shape)
    if floor_echoes:
        t = room.cast(origins.reshape(-1, 3), dirs.reshape(-1, 3)).reshape(len(poses), -1)
    else:
        # The walls alone: the same room made so tall that its floor and ceiling lie beyond any range, the
        # rays lifted to its middle; a wall met below the floor or above the ceiling is no echo.
        lift = 1e4
        tall = BoxRoom((room.size_m[0], room.size_m[1], 2 * lift),
                       tuple(((*lo[:2], 0.0), (*hi[:2], 2 * lift)) for lo, hi in room.obstacles))  # fmt: skip
        o = origins.reshape(-1, 3) + np.array([0.0, 0.0, lift])
        t = tall.cast(o, dirs.reshape(-1, 3))
        z = o[:, 2] - lift + t * dirs.reshape(-1, 3)[:, 2]
        t = np.where((z >= 0.0) & (z <= room.size_m[2]), t, np.inf).reshape(len(poses), -1)
    best = np.argmin(t, axis=1)
    dist = t[np.arange(len(poses)), best]
    hit = poses[:, :3, 3] + dirs[np.arange(len(poses)), best] * dist[:, None]
    seen = dist < spec.max_range_m
    return np.where(seen, dist, spec.max_range_m), np.where(seen[:, None], hit, np.nan)


def surface_points(room: BoxRoom, step_m: float = SURFACE_STEP_M) -> NDArray[np.float64]:
    """Samples (m, 3) of the faces of ``room`` and its boxes that border its free space, ``step_m`` apart."""
    size = np.asarray(room.size_m)
    boxes = [(np.zeros(3), size, -1.0)] + [(np.asarray(lo), np.asarray(hi), 1.0) for lo, hi in room.obstacles]
    out = []
    for lo, hi, outward in boxes:
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            su = np.arange(lo[u] + step_m / 2, hi[u], step_m)
            sv = np.arange(lo[v] + step_m / 2, hi[v], step_m)
            U, V = np.meshgrid(su, sv, indexing="ij")
            for side, sign in ((lo[axis], -1.0), (hi[axis], 1.0)):
                p = np.empty((U.size, 3))
                p[:, u], p[:, v], p[:, axis] = U.ravel(), V.ravel(), side
                probe = p.copy()
                probe[:, axis] += sign * outward * 1e-3  # a millimetre into the side the face looks at
                out.append(p[_free(room, probe)])
    return np.concatenate(out)


def _free(room: BoxRoom, p: NDArray[np.float64]) -> NDArray[np.bool_]:
    inside = np.all((p > 0.0) & (p < np.asarray(room.size_m)), axis=1)
    for lo, hi in room.obstacles:
        inside &= ~np.all((p > np.asarray(lo)) & (p < np.asarray(hi)), axis=1)
    return inside


def cloud_scores(
    cloud: NDArray[np.float64], surfaces: NDArray[np.float64], hits: NDArray[np.float64], tol_m: float = 0.10
) -> tuple[float, float]:
    """(share of ``cloud`` (n, 3) within ``tol_m`` of ``surfaces`` (m, 3), share of ``hits`` (h, 3) within
    ``tol_m`` of ``cloud``); an empty cloud scores (0, 0)."""
    if cloud.shape[0] == 0:
        return 0.0, 0.0
    near_surface, _ = cKDTree(surfaces).query(cloud, distance_upper_bound=2 * tol_m)
    near_cloud, _ = cKDTree(cloud).query(hits, distance_upper_bound=2 * tol_m)
    return float(np.mean(near_surface <= tol_m)), float(np.mean(near_cloud <= tol_m))


def ptz_room_bag(
    path: Path,
    *,
    room: BoxRoom | None = None,
    beam_deg: float = 5.0,
    step_deg: float = 2.5,
    base_xy_yaw: tuple[float, float, float] = (1.0, 1.2, 0.3),
    ptz: PtzGeometry | None = None,
    storage: Storage = "sqlite3",
    fixed_frame: str = "world",
) -> TargetBag:
    """Bag A at ``path`` (a ROS 2 folder, or a ROS 1 file with ``storage="ros1"``): a PTZ raster of ``step_deg``
    over ``ptz``'s limits from one base pose, ideal readings, the robot's tree under ``fixed_frame``."""
    room = room or BoxRoom()
    sonar = SensorSpec("sonar", "cone", half_angle_rad=math.radians(beam_deg) / 2, mount_xyz_m=SONAR.mount_xyz_m)
    ptz = ptz or PtzGeometry()
    angles = raster_angles(math.radians(step_deg), ptz)
    base = pose_to_transform(base_xy_yaw[0], base_xy_yaw[1], 0.0, yaw=base_xy_yaw[2])
    n = len(angles)
    stamps = T0_S + 0.05 * np.arange(1, n + 1)
    batches, hits, truth = [], [], {}
    for spec in (sonar, IR):
        poses = sensor2world(base, angles[:, 0], angles[:, 1], spec.mount_xyz_m, ptz)
        dist, hit = first_echoes(room, spec, poses)
        hits.append(hit)
        truth[spec.name] = (np.round(stamps * 1e9).astype(np.int64), poses)
        batches.append(ReadingBatch(spec.name, stamps, dist, poses, np.repeat(base[None], n, axis=0),
                                    angles[:, 0], angles[:, 1]))  # fmt: skip
    write_readings_bag(
        path, batches, specs={"sonar": sonar, "ir": IR}, ptz=ptz, storage=storage, fixed_frame=fixed_frame
    )
    h = np.concatenate(hits)
    return TargetBag(path, surface_points(room), h[np.isfinite(h[:, 0])], 2 * n, 0, truth)


def corridor_room(width_m: float = 1.5, legs_m: tuple[float, float] = (6.0, 5.0), height_m: float = 1.2) -> BoxRoom:
    """An L-shaped corridor ``width_m`` wide: along x at y < width, and along y at x < width."""
    lx, ly = legs_m
    return BoxRoom(size_m=(lx, ly, height_m), obstacles=(((width_m, width_m, 0.0), (lx, ly, height_m)),))


def _path(room: BoxRoom, width_m: float, t: NDArray[np.float64], speed: float) -> NDArray[np.float64]:
    """(n, 3) x, y, yaw of the base at times ``t`` s: down the y leg, a turn on the spot at the corner, along x."""
    mid = width_m / 2
    lx, ly = room.size_m[0], room.size_m[1]
    leg1 = ly - 2 * mid  # from (mid, ly - mid) to (mid, mid), heading -y
    turn_s = 3.0
    leg2 = lx - 2 * mid
    t1 = leg1 / speed
    out = np.empty((t.size, 3))
    a = t <= t1
    out[a] = np.column_stack([np.full(a.sum(), mid), ly - mid - speed * t[a], np.full(a.sum(), -np.pi / 2)])
    b = (t > t1) & (t <= t1 + turn_s)
    out[b] = np.column_stack(
        [np.full(b.sum(), mid), np.full(b.sum(), mid), -np.pi / 2 + (t[b] - t1) / turn_s * np.pi / 2]
    )
    c = t > t1 + turn_s
    s = np.minimum(speed * (t[c] - t1 - turn_s), leg2)
    out[c] = np.column_stack([mid + s, np.full(c.sum(), mid), np.zeros(c.sum())])
    return out


def corridor_bag(
    path: Path,
    *,
    seed: int = 0,
    beam_deg: float = 15.0,
    width_m: float = 1.5,
    legs_m: tuple[float, float] = (6.0, 5.0),
    speed_mps: float = 0.4,
    noise: float = 0.01,
    miss_rate: float = 0.05,
    ring_height_m: float = 0.3,
    floor_echoes: bool = False,
) -> TargetBag:
    """Bag B at ``path`` (a ROS 1 file): the ring and the IR read at 5 Hz along the corridor's path; the sonars
    get no echo from the floor and ceiling unless ``floor_echoes`` (:func:`first_echoes`), the IR does."""
    room = corridor_room(width_m, legs_m)
    rng = np.random.default_rng(seed)
    duration = (legs_m[1] - width_m) / speed_mps + 3.0 + (legs_m[0] - width_m) / speed_mps
    t_read = np.arange(0.1, duration, 0.2)
    t_tf = np.arange(0.0, duration + 0.05, 0.05)
    half = math.radians(beam_deg) / 2
    specs = [SensorSpec(f"sonar_{k}", "cone", half_angle_rad=half, mount_xyz_m=(0.2 * math.cos(k * math.pi / 4),
                        0.2 * math.sin(k * math.pi / 4), ring_height_m)) for k in range(8)]  # fmt: skip
    specs.append(SensorSpec("ir", "line", mount_xyz_m=(0.22, 0.0, ring_height_m - 0.05)))
    yaws = [k * math.pi / 4 for k in range(8)] + [0.0]
    xyyaw = _path(room, width_m, t_read, speed_mps)
    base = np.stack([pose_to_transform(x, y, 0.0, yaw=w) for x, y, w in xyyaw])
    hits, n_miss = [], 0
    readings: list[tuple[int, str, SensorSpec, float]] = []
    for spec, yaw in zip(specs, yaws, strict=True):
        mount = pose_to_transform(*spec.mount_xyz_m, yaw=yaw)
        dist, hit = first_echoes(room, spec, base @ mount, floor_echoes=floor_echoes or spec.kind == "line")
        noisy = dist + rng.normal(0.0, noise, dist.shape) * dist
        miss = rng.random(dist.shape) < miss_rate
        n_miss += int(miss.sum())
        noisy = np.where(miss | (dist >= spec.max_range_m), spec.max_range_m, np.clip(noisy, 0.0, spec.max_range_m))
        hits.append(hit[~miss])
        readings.extend(
            (round(((T0_S + t) * 1e9)), f"/{spec.name}", spec, float(v)) for t, v in zip(t_read, noisy, strict=True)
        )
    readings.sort(key=lambda r: r[0])
    tf_xyyaw = _path(room, width_m, t_tf, speed_mps)
    with open_bag(path, storage="ros1") as bw:
        t0 = round((T0_S + t_tf[0]) * 1e9)
        static = []
        for spec, yaw in zip(specs, yaws, strict=True):
            static.append(
                (t0, "base_link", spec.name, spec.mount_xyz_m, (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))
            )
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, static), t0, latched=True)
        events = [(round((T0_S + t) * 1e9), 0, i) for i, t in enumerate(t_tf)]
        events += [(r[0], 1, i) for i, r in enumerate(readings)]
        events.sort()
        for stamp, kind, i in events:
            if kind == 0:
                x, y, w = tf_xyyaw[i]
                row = (
                    stamp,
                    "odom",
                    "base_link",
                    (float(x), float(y), 0.0),
                    (0.0, 0.0, math.sin(w / 2), math.cos(w / 2)),
                )
                bw.write("/tf", "tf2_msgs/msg/TFMessage", tf_msg(bw, [row]), stamp)
            else:
                _, topic, spec, value = readings[i]
                rad = 0 if spec.kind == "cone" else 1
                msg = range_msg(bw, stamp, spec.name, rad, 2 * spec.half_angle_rad, 0.0, spec.max_range_m, value)
                bw.write(topic, "sensor_msgs/msg/Range", msg, stamp)
    h = np.concatenate(hits)
    return TargetBag(path, surface_points(room), h[np.isfinite(h[:, 0])], len(readings), n_miss)
