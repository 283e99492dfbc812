"""The two kinds of bag of issue 15's targets, built with their true geometry, and the two measures of a map's
cloud against it.

* **A** (:func:`ptz_room_bag`): a thesis-like PTZ raster of a :class:`BoxRoom` from one base pose, a narrow sonar
  (5 degrees by default) and the IR, ideal readings, a ROS 2 bag (:func:`~rescuemap.io.bags.write_readings_bag`,
  the messages ``rescuemap record`` writes).
* **B** (:func:`corridor_bag`, by :func:`ring_bag`, which drives any route with any ring): a base driving down an
  L-shaped corridor (a :class:`BoxRoom` with one box filling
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

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from bag_scenes import T0_S, range_msg, tf_msg
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rescuemap.arenas.synthetic import BoxRoom, raster_angles
from rescuemap.geometry.frames import PtzGeometry, invert_transform, pose_to_transform, sensor2world
from rescuemap.geometry.quaternions import matrix_to_quaternion
from rescuemap.io.bags import Storage, open_bag, write_readings_bag
from rescuemap.mapping.readings import ReadingBatch
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec

__all__ = [
    "SURFACE_STEP_M",
    "Frames",
    "Ring",
    "TargetBag",
    "cloud_scores",
    "corridor_bag",
    "corridor_room",
    "first_echoes",
    "ptz_room_bag",
    "ring_bag",
    "surface_points",
]

#: Spacing of the samples of the true surfaces, metres.
SURFACE_STEP_M = 0.01
#: Rays across a beam: rings about this far apart (radians, about a degree), at least three.
_RING_STEP_RAD = math.radians(1.0)
_F64 = NDArray[np.float64]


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
    inside: NDArray[np.bool_] = np.all((p > 0.0) & (p < np.asarray(room.size_m)), axis=1)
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
    stamps = T0_S + 0.05 * np.arange(1, n + 1, dtype=np.float64)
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


@dataclass(frozen=True)
class Frames:
    """The frame names of a ring robot. ``map`` None: odometry is the root (no ``map -> odom``). ``sonar`` is a
    pattern of ``k`` (the sonar's index); ``mount`` an optional frame between ``base`` and the sensors."""

    map: str | None = "map"
    odom: str = "odom"
    base: str = "base_link"
    mount: str | None = None
    sonar: str = "sonar_{k}"
    ir: str = "ir"
    #: The map -> odom offset (x, y, yaw): where odometry started in the map.
    map_to_odom: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _pose_table(waypoints: _F64, speed: float, turn_rate: float) -> tuple[_F64, _F64]:
    """Knot times (k,) s and poses (k, 3) x, y, yaw (unwrapped) of a drive through ``waypoints`` (w, 2): at each
    waypoint the base turns on the spot to the next leg's heading, then drives it."""
    times, poses = [0.0], []
    heading = math.atan2(*(waypoints[1] - waypoints[0])[::-1])
    poses.append((*waypoints[0], heading))
    t = 0.0
    for a, b in itertools.pairwise(waypoints):
        want = math.atan2(b[1] - a[1], b[0] - a[0])
        turn = (want - heading + math.pi) % (2 * math.pi) - math.pi
        if abs(turn) > 1e-9:
            t += abs(turn) / turn_rate
            heading += turn
            times.append(t)
            poses.append((*a, heading))
        t += float(np.hypot(*(b - a))) / speed
        times.append(t)
        poses.append((*b, heading))
    return np.asarray(times), np.asarray(poses)


def _poses_at(times: _F64, table: _F64, t: _F64) -> _F64:
    return np.column_stack([np.interp(t, times, table[:, c]) for c in range(3)])


@dataclass(frozen=True)
class Ring:
    """A ring of ``n_sonars`` cones of ``beam_deg`` on a circle of ``radius_m`` at ``height_m``, the first facing
    forward, and a forward IR just below it."""

    n_sonars: int = 8
    beam_deg: float = 15.0
    radius_m: float = 0.2
    height_m: float = 0.3

    def specs(self, frames: Frames) -> tuple[list[SensorSpec], list[float]]:
        half = math.radians(self.beam_deg) / 2
        yaws = [2 * math.pi * k / self.n_sonars for k in range(self.n_sonars)]
        out = [SensorSpec(frames.sonar.format(k=k), "cone", half_angle_rad=half,
                          mount_xyz_m=(self.radius_m * math.cos(w), self.radius_m * math.sin(w), self.height_m))
               for k, w in enumerate(yaws)]  # fmt: skip
        out.append(SensorSpec(frames.ir, "line", mount_xyz_m=(self.radius_m + 0.02, 0.0, self.height_m - 0.05)))
        return out, [*yaws, 0.0]


def ring_bag(
    path: Path,
    room: BoxRoom,
    waypoints: list[tuple[float, float]],
    *,
    seed: int = 0,
    ring: Ring | None = None,
    noise: float = 0.01,
    miss_rate: float = 0.05,
    miss_value: float | None = None,
    odom_hz: float = 20.0,
    speed_mps: float = 0.4,
    turn_rate: float = math.pi / 6,
    frames: Frames | None = None,
    storage: Storage = "ros1",
    log_delay_s: float = 0.0,
    one_sonar_topic: bool = False,
    burst: bool = False,
    in_turn: bool = True,
    floor_echoes: bool = False,
) -> TargetBag:
    """Bag B generalised at ``path``: a base driving the polyline ``waypoints`` (x, y) at ``speed_mps``, turning
    on the spot at ``turn_rate`` rad/s at each; ``ring``'s sonars and its forward IR read every 0.2 s, each sonar
    in turn within the cycle (``in_turn``: its stamps lie between odometry's) or all at its start; odometry
    ``frames.odom -> frames.base`` on ``/tf`` at ``odom_hz``, the mounts (and ``frames.map -> frames.odom``) on
    ``/tf_static``; Gaussian noise of ``noise`` x the range, a share ``miss_rate`` of specular misses. The sonars
    get no echo from the floor and ceiling unless ``floor_echoes`` (:func:`first_echoes`), the IR does.

    ``miss_value`` is what a specular miss reads (None: the max range; ``math.inf``: REP 117's no return).
    ``log_delay_s`` > 0 logs each message up to that late (a delay of each topic's own plus a little jitter, so
    the bag's order differs from the stamps' across topics). ``one_sonar_topic`` publishes the whole ring on
    ``/sonar`` (frames telling the sonars apart), as many ring drivers do. ``burst`` fires the ring interleaved
    (the even sonars, then the odd ones, so that neighbours do not hear each other) and publishes each cycle's
    readings at its end in the sonars' order: on one topic, the bag's order is then not the stamps'.
    """
    ring = ring or Ring()
    frames = frames or Frames()
    rng = np.random.default_rng(seed)
    specs, yaws = ring.specs(frames)
    times, table = _pose_table(np.asarray(waypoints, float), speed_mps, turn_rate)
    duration = float(times[-1])
    cycle = 0.2
    # Each sonar fires in turn within the cycle (one at a time, so they do not hear each other); the IR with the
    # first: stamps between odometry's, where tf must interpolate.
    fire = list(range(0, ring.n_sonars, 2)) + list(range(1, ring.n_sonars, 2)) if burst else list(range(ring.n_sonars))
    phase = [cycle * fire.index(k) / ring.n_sonars if in_turn else 0.0 for k in range(ring.n_sonars)] + [0.0]
    t_cycle = np.arange(0.1, duration - max(phase), cycle)
    t_odom = np.arange(0.0, duration + 1.0 / odom_hz, 1.0 / odom_hz)
    map2odom = pose_to_transform(*frames.map_to_odom[:2], 0.0, yaw=frames.map_to_odom[2])
    odom2map = invert_transform(map2odom)
    hits, n_miss = [], 0
    rows: list[tuple[int, str, SensorSpec, float]] = []
    truth: dict[str, tuple[NDArray[np.int64], _F64]] = {}
    for spec, yaw, ph in zip(specs, yaws, phase, strict=True):
        t = t_cycle + ph
        xyw = _poses_at(times, table, t)
        base = np.stack([pose_to_transform(x, y, 0.0, yaw=w) for x, y, w in xyw])
        mount = pose_to_transform(*spec.mount_xyz_m, yaw=yaw)
        dist, hit = first_echoes(room, spec, base @ mount, floor_echoes=floor_echoes or spec.kind == "line")
        truth[spec.name.lstrip("/")] = (np.round((T0_S + t) * 1e9).astype(np.int64), base @ mount)
        noisy = dist + rng.normal(0.0, noise, dist.shape) * dist
        miss = rng.random(dist.shape) < miss_rate
        n_miss += int(miss.sum())
        # A miss, nothing in range, or noise past the max range: the sensor saturates (reads its max range).
        noisy = np.where(miss | (dist >= spec.max_range_m), spec.max_range_m, np.clip(noisy, 0.0, spec.max_range_m))
        if miss_value is not None:
            noisy = np.where(noisy == spec.max_range_m, miss_value, noisy)
        hits.append(hit[~miss])
        topic = "/sonar" if one_sonar_topic and spec.kind == "cone" else f"/{spec.name}"
        rows.extend((round((T0_S + s) * 1e9), topic, spec, float(v)) for s, v in zip(t, noisy, strict=True))
    # (log time, kind, index): kind 0 tf, 1 a reading; each topic logged late by its own delay plus jitter.
    topics = sorted({r[1] for r in rows})
    delay = dict(zip(topics, rng.uniform(0.0, log_delay_s, len(topics)), strict=True))
    jitter = 0.1 * log_delay_s
    events = [(round((T0_S + t) * 1e9 + 1e9 * rng.uniform(0.0, log_delay_s / 2)), 0, i)
              for i, t in enumerate(t_odom)]  # fmt: skip
    log = [r[0] + 1e9 * (delay[r[1]] + rng.uniform(0.0, jitter)) for r in rows]
    if burst:  # at the cycle's end, in the sonars' order (1 ms apart)
        k_of = {spec.name: k for k, spec in enumerate(specs)}
        t_end = [T0_S * 1e9 + 1e9 * (0.1 + cycle * (1 + (r[0] - T0_S * 1e9 - 1e8) // (cycle * 1e9))) for r in rows]
        log = [e + 1e6 * k_of[r[2].name] + (v - r[0]) for e, r, v in zip(t_end, rows, log, strict=True)]
    events += [(round(v), 1, i) for i, v in enumerate(log)]
    events.sort()
    odom_xyw = _poses_at(times, table, t_odom)
    with open_bag(path, storage=storage) as bw:
        t0 = round(T0_S * 1e9)
        static: list[tuple[int, str, str, tuple[float, float, float], tuple[float, float, float, float]]] = []
        if frames.map is not None:
            static.append((t0, frames.map, frames.odom, tuple(map2odom[:3, 3]), _quat(map2odom)))
        parent = frames.base
        if frames.mount is not None:
            static.append((t0, frames.base, frames.mount, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))
            parent = frames.mount
        for spec, yaw in zip(specs, yaws, strict=True):
            static.append((t0, parent, spec.name, spec.mount_xyz_m, (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))))
        bw.write("/tf_static", "tf2_msgs/msg/TFMessage", tf_msg(bw, static), t0, latched=True)
        for log_ns, kind, i in events:
            if kind == 0:
                x, y, w = odom_xyw[i]
                odom2base = odom2map @ pose_to_transform(x, y, 0.0, yaw=w)
                stamp = round((T0_S + t_odom[i]) * 1e9)
                row = (stamp, frames.odom, frames.base, tuple(odom2base[:3, 3]), _quat(odom2base))
                bw.write("/tf", "tf2_msgs/msg/TFMessage", tf_msg(bw, [row]), log_ns)
            else:
                stamp, topic, spec, value = rows[i]
                rad = 0 if spec.kind == "cone" else 1
                msg = range_msg(bw, stamp, spec.name, rad, 2 * spec.half_angle_rad, 0.0, spec.max_range_m, value)
                bw.write(topic, "sensor_msgs/msg/Range", msg, log_ns)
    h = np.concatenate(hits)
    return TargetBag(path, surface_points(room), h[np.isfinite(h[:, 0])], len(rows), n_miss, truth)


def _quat(T: _F64) -> tuple[float, float, float, float]:
    q = matrix_to_quaternion(T[:3, :3])
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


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
    """Bag B at ``path`` (a ROS 1 file): down the y leg of :func:`corridor_room`, a turn on the spot at the corner
    (3 s), along x; the ring of eight and the IR read at once every 0.2 s, odometry at 20 Hz (:func:`ring_bag`)."""
    room = corridor_room(width_m, legs_m)
    mid = width_m / 2
    route = [(mid, legs_m[1] - mid), (mid, mid), (legs_m[0] - mid, mid)]
    return ring_bag(path, room, route, seed=seed, ring=Ring(8, beam_deg, 0.2, ring_height_m), noise=noise,
                    miss_rate=miss_rate, speed_mps=speed_mps, frames=Frames(map=None), in_turn=False,
                    floor_echoes=floor_echoes)  # fmt: skip
