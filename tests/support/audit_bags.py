"""Bags of issue 15's two kinds that the project was not tuned on: other rooms, rasters, corridors, rings, noise,
odometry rates, frame names and message orders, each with its truth (:class:`~target_bags.TargetBag`).

* :func:`raster_room_bag` -- kind A: :func:`target_bags.ptz_room_bag`'s PTZ raster (ideal readings) of any
  :class:`BoxRoom`, base pose, step, PTZ limits, storage (ROS 2 sqlite3 or MCAP, or ROS 1), fixed frame and
  topic names.
* :func:`ring_bag` -- kind B generalised: a base driving a polyline of waypoints (turning on the spot at each),
  a ring of ``n_sonars`` cones and one forward IR, odometry on ``/tf`` at ``odom_hz``, each sonar firing in turn
  within a 5 Hz cycle (so its stamps lie between odometry stamps), Gaussian noise, specular misses reported as
  ``max_range`` or REP 117's ``+inf``, REP 105 frames (``map -> odom -> base_link``, or odometry alone),
  frames given any names, and messages logged late by a delay of their own (the bag's order is not its stamps').

:data:`ROOM_VARIANTS` and :data:`RING_VARIANTS` are the audit's cases; ``python tests/support/audit_bags.py``
maps each with ``rescuemap map-bag BAG --out m.npz`` and ``rescuemap export m.npz --format ply --out m.ply``
(default options) and prints both targets' shares.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import math
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from bag_scenes import T0_S, range_msg, tf_msg
from numpy.typing import NDArray
from target_bags import TargetBag, cloud_scores, first_echoes, ptz_room_bag, surface_points

from rescuemap.arenas.synthetic import BoxRoom
from rescuemap.geometry.frames import PtzGeometry, invert_transform, pose_to_transform
from rescuemap.geometry.quaternions import matrix_to_quaternion
from rescuemap.io.bags import Storage, open_bag
from rescuemap.mapping.sensors import SensorSpec

__all__ = ["RING_VARIANTS", "ROOM_VARIANTS", "Frames", "map_and_score", "raster_room_bag", "ring_bag"]

_F64 = NDArray[np.float64]
_Box = tuple[tuple[float, float, float], tuple[float, float, float]]


def raster_room_bag(
    path: Path,
    room: BoxRoom,
    *,
    base_xy_yaw: tuple[float, float, float],
    beam_deg: float = 5.0,
    step_deg: float = 2.5,
    ptz: PtzGeometry | None = None,
    storage: Storage = "sqlite3",
    fixed_frame: str = "world",
) -> TargetBag:
    """Kind A in ``room``: a PTZ raster of ``step_deg`` over ``ptz``'s limits, ideal readings, ``storage``."""
    return ptz_room_bag(path, room=room, beam_deg=beam_deg, step_deg=step_deg, base_xy_yaw=base_xy_yaw, ptz=ptz,
                        storage=storage, fixed_frame=fixed_frame)  # fmt: skip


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
) -> TargetBag:
    """Kind B generalised (see the module's docstring) at ``path``; the sonars get no echo from floor or ceiling.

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
    t_cycle = np.arange(0.1, duration - cycle, cycle)
    # Each sonar fires in turn within the cycle (one at a time, so they do not hear each other); the IR with the
    # first: stamps between odometry's, where tf must interpolate.
    fire = list(range(0, ring.n_sonars, 2)) + list(range(1, ring.n_sonars, 2)) if burst else list(range(ring.n_sonars))
    phase = [cycle * fire.index(k) / ring.n_sonars for k in range(ring.n_sonars)] + [0.0]
    t_odom = np.arange(0.0, duration, 1.0 / odom_hz)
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
        dist, hit = first_echoes(room, spec, base @ mount, floor_echoes=spec.kind == "line")
        truth[spec.name.lstrip("/")] = (np.round((T0_S + t) * 1e9).astype(np.int64), base @ mount)
        noisy = dist + rng.normal(0.0, noise, dist.shape) * dist
        miss = rng.random(dist.shape) < miss_rate
        n_miss += int(miss.sum())
        saturated = miss | (dist >= spec.max_range_m)
        noisy = np.clip(noisy, 0.0, np.nextafter(spec.max_range_m, 0.0))
        value = spec.max_range_m if miss_value is None else miss_value
        noisy = np.where(saturated, value, noisy)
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


# -- the audit's cases ---------------------------------------------------------------------------------------


def _wall(x0: float, y0: float, x1: float, y1: float, h: float) -> _Box:
    return ((x0, y0, 0.0), (x1, y1, h))


def _t_corridor(w: float = 1.6, h: float = 1.2) -> BoxRoom:
    """A T: a bar 7 m along x, w wide, at the top of a 5 m room; a stem w wide down its middle."""
    lx, ly = 7.0, 5.0
    xs = (lx - w) / 2
    return BoxRoom((lx, ly, h), (_wall(0.0, 0.0, xs, ly - w, h), _wall(xs + w, 0.0, lx, ly - w, h)))


def _u_corridor(w: float = 1.4, h: float = 1.2) -> BoxRoom:
    """A U: two legs 5 m long joined along the bottom of a 5.5 m room, the block between them solid."""
    lx, ly = 5.5, 5.0
    return BoxRoom((lx, ly, h), (_wall(w, w, lx - w, ly, h),))


def _wide_l(w: float = 2.5, h: float = 1.5) -> BoxRoom:
    return BoxRoom((8.0, 7.0, h), (_wall(w, w, 8.0, 7.0, h),))


def _room_with_pillars(h: float = 1.4) -> BoxRoom:
    return BoxRoom((6.0, 4.5, h), (_wall(2.0, 1.6, 2.5, 2.1, h), _wall(4.0, 2.8, 4.8, 3.4, h)))


@dataclass(frozen=True)
class RingCase:
    """One bag of kind B: its room, route, ring and the rest of :func:`ring_bag`'s options."""

    room: Callable[[], BoxRoom]
    waypoints: list[tuple[float, float]]
    options: dict[str, Any] = field(default_factory=dict)


#: Kind B, other than the project's L corridors (label -> case).
RING_VARIANTS: dict[str, RingCase] = {
    "T, 8 x 15 deg, 1 %, 5 %, 20 Hz, map->odom": RingCase(
        _t_corridor, [(0.8, 4.2), (6.2, 4.2), (3.5, 4.2), (3.5, 0.8)], {"seed": 11}),
    "U, 6 x 25 deg, 2 %, 10 %, 10 Hz, odom root, ROS 2": RingCase(
        _u_corridor, [(0.7, 4.5), (0.7, 0.7), (4.8, 0.7), (4.8, 4.5)],
        {"seed": 12, "ring": Ring(6, 25.0), "noise": 0.02, "miss_rate": 0.10, "odom_hz": 10.0,
         "frames": Frames(map=None), "storage": "sqlite3"}),
    "wide L 2.5 m, 12 x 10 deg, 0.5 %, 2 %, 50 Hz, misses +inf": RingCase(
        _wide_l, [(1.25, 6.0), (1.25, 1.25), (7.0, 1.25)],
        {"seed": 13, "ring": Ring(12, 10.0, radius_m=0.25), "noise": 0.005, "miss_rate": 0.02, "odom_hz": 50.0,
         "miss_value": math.inf}),
    "room with pillars, 16 x 30 deg, 1.5 %, 5 %, 30 Hz, MCAP": RingCase(
        _room_with_pillars, [(0.8, 0.8), (5.2, 0.8), (5.2, 3.85), (0.8, 3.85), (0.8, 1.5)],
        {"seed": 14, "ring": Ring(16, 30.0, radius_m=0.25), "noise": 0.015, "odom_hz": 30.0, "storage": "mcap"}),
    "L, 8 x 20 deg, logged late (<= 80 ms), one /sonar topic": RingCase(
        lambda: BoxRoom((6.5, 5.5, 1.2), (_wall(1.7, 1.7, 6.5, 5.5, 1.2),)),
        [(0.85, 5.0), (0.85, 0.85), (6.0, 0.85)],
        {"seed": 15, "ring": Ring(8, 20.0), "log_delay_s": 0.08, "one_sonar_topic": True}),
    "L, 8 x 20 deg, one /sonar topic, interleaved firing published per cycle": RingCase(
        lambda: BoxRoom((6.5, 5.5, 1.2), (_wall(1.7, 1.7, 6.5, 5.5, 1.2),)),
        [(0.85, 5.0), (0.85, 0.85), (6.0, 0.85)],
        {"seed": 17, "ring": Ring(8, 20.0), "one_sonar_topic": True, "burst": True}),
    "T, 10 x 15 deg, frames /odom, base_footprint, a ring frame, map offset": RingCase(
        lambda: _t_corridor(1.8), [(0.9, 4.1), (6.1, 4.1), (3.5, 4.1), (3.5, 0.9)],
        {"seed": 16, "ring": Ring(10, 15.0), "odom_hz": 15.0,
         "frames": Frames(map="map", odom="/odom", base="base_footprint", mount="sonar_ring",
                          sonar="range_{k}_link", ir="ir_front_link", map_to_odom=(0.9, 4.1, 0.0))}),
}  # fmt: skip


@dataclass(frozen=True)
class RoomCase:
    room: BoxRoom
    base_xy_yaw: tuple[float, float, float]
    options: dict[str, Any] = field(default_factory=dict)


#: Kind A, other than the project's two rooms (label -> case).
ROOM_VARIANTS: dict[str, RoomCase] = {
    "3 x 3.5 m, one box, step 2.5, ROS 1": RoomCase(
        BoxRoom((3.0, 3.5, 1.2), (((1.9, 2.3, 0.0), (2.5, 2.9, 0.7)),)), (0.8, 0.9, 0.6), {"storage": "ros1"}),
    "5 x 4 m, two boxes, step 2, MCAP": RoomCase(
        BoxRoom((5.0, 4.0, 1.5), (((3.2, 0.6, 0.0), (4.0, 1.4, 0.8)), ((1.2, 2.8, 0.0), (1.8, 3.3, 1.1)))),
        (1.4, 1.1, 0.5), {"step_deg": 2.0, "storage": "mcap"}),
    "8 x 6 m, two boxes, step 2.5, ROS 2, fixed frame map": RoomCase(
        BoxRoom((8.0, 6.0, 2.0), (((5.0, 1.0, 0.0), (6.0, 2.5, 1.0)), ((2.0, 4.0, 0.0), (3.0, 4.6, 0.6)))),
        (2.5, 2.0, -0.3), {"fixed_frame": "map"}),
    "4.5 x 3.5 m, pan +-60 tilt -30..+60, step 1.5, ROS 1": RoomCase(
        BoxRoom((4.5, 3.5, 1.3), (((3.0, 2.2, 0.0), (3.6, 2.9, 0.5)),)), (1.2, 1.0, 0.2),
        {"step_deg": 1.5, "storage": "ros1",
         "ptz": PtzGeometry(pan_limits_rad=(-math.pi / 3, math.pi / 3), tilt_limits_rad=(-math.pi / 6, math.pi / 3))}),
}  # fmt: skip


def build(kind: str, label: str, folder: Path) -> TargetBag:
    """The bag of case ``label`` of ``kind`` (``A`` or ``B``) in ``folder``."""
    name = "".join(c if c.isalnum() else "_" for c in label)
    if kind == "A":
        a = ROOM_VARIANTS[label]
        ros1 = a.options.get("storage") == "ros1"
        return raster_room_bag(folder / (name + (".bag" if ros1 else "")), a.room, base_xy_yaw=a.base_xy_yaw,
                               **a.options)  # fmt: skip
    b = RING_VARIANTS[label]
    ros1 = b.options.get("storage", "ros1") == "ros1"
    return ring_bag(folder / (name + (".bag" if ros1 else "")), b.room(), b.waypoints, **b.options)


def map_and_score(bag: TargetBag, folder: Path, *options: str) -> tuple[float, float, int, str]:
    """``rescuemap map-bag BAG --out m.npz [options]`` then ``rescuemap export m.npz --format ply --out m.ply``:
    (share on a surface, share of hits covered, points, map-bag's summary)."""
    from rescuemap.cli import main
    from rescuemap.io.ply import read_ply

    m, ply = folder / f"{bag.path.name}.npz", folder / f"{bag.path.name}.ply"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        if main(["map-bag", str(bag.path), "--out", str(m), "--no-progress", "--force", *options]):
            raise RuntimeError(f"map-bag failed on {bag.path}")
        if main(["export", str(m), "--format", "ply", "--out", str(ply), "--force"]):
            raise RuntimeError(f"export failed on {m}")
    cloud = read_ply(ply).points
    on_surface, covered = cloud_scores(cloud, bag.surfaces, bag.hits)
    return on_surface, covered, int(cloud.shape[0]), out.getvalue()


def main() -> None:
    """Print the audit's table: every case through the two commands, default options."""
    wanted = set(sys.argv[1:])
    print("| kind | bag | on surface | hits covered | points | pass | s |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for kind, cases in (("A", ROOM_VARIANTS), ("B", RING_VARIANTS)):
            for label in cases:
                if wanted and not any(w in label for w in wanted):
                    continue
                t0 = time.process_time()
                bag = build(kind, label, Path(tmp))
                s, c, n, summary = map_and_score(bag, Path(tmp))
                ok = "yes" if s >= 0.95 and c >= 0.90 else "**no**"
                print(f"| {kind} | {label} | {s:.3f} | {c:.3f} | {n:,} | {ok} | {time.process_time() - t0:.0f} |",
                      flush=True)  # fmt: skip
                if "--verbose" in wanted or ok != "yes":
                    print(summary, file=sys.stderr)


if __name__ == "__main__":
    main()
