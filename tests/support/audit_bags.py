"""Bags of issue 15's two kinds that the project was not tuned on: other rooms, rasters, corridors, rings, noise,
odometry rates, frame names and message orders, each with its truth (:class:`~target_bags.TargetBag`).

* :func:`raster_room_bag` -- kind A: :func:`target_bags.ptz_room_bag`'s PTZ raster (ideal readings) of any
  :class:`BoxRoom`, base pose, step, PTZ limits, storage (ROS 2 sqlite3 or MCAP, or ROS 1) and fixed frame.
* kind B through :func:`target_bags.ring_bag` (the generator of the project's corridors too): a base driving a
  polyline of waypoints (turning on the spot at each), a ring of ``n_sonars`` cones and one forward IR,
  odometry on ``/tf`` at ``odom_hz``, each sonar firing in turn within a 5 Hz cycle (so its stamps lie between
  odometry stamps), Gaussian noise, specular misses reported as ``max_range`` or REP 117's ``+inf``, REP 105
  frames (``map -> odom -> base_link``, or odometry alone) under any names, messages logged late by a delay of
  their own (the bag's order is not its stamps'), a ring on one topic.

:data:`ROOM_VARIANTS` and :data:`RING_VARIANTS` are the audit's cases; ``python tests/support/audit_bags.py``
maps each with ``rescuemap map-bag BAG --out m.npz`` and ``rescuemap export m.npz --format ply --out m.ply``
(default options) and prints both targets' shares.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from target_bags import Frames, Ring, TargetBag, cloud_scores, ptz_room_bag, ring_bag

from rescuemap.arenas.synthetic import BoxRoom
from rescuemap.geometry.frames import PtzGeometry
from rescuemap.io.bags import Storage

__all__ = ["RING_VARIANTS", "ROOM_VARIANTS", "build", "map_and_score", "raster_room_bag"]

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
    # Session 10's, for map-bag --deconvolve: other heights, steps and beams than the four above.
    "6 x 5 x 2.6 m, one box, step 3, MCAP": RoomCase(
        BoxRoom((6.0, 5.0, 2.6), (((3.8, 3.0, 0.0), (4.6, 4.2, 1.3)),)), (2.0, 1.6, 0.9),
        {"step_deg": 3.0, "storage": "mcap"}),
    "4 x 4 x 1.8 m, two boxes, 12 deg sonar, step 2.5": RoomCase(
        BoxRoom((4.0, 4.0, 1.8), (((2.6, 0.4, 0.0), (3.4, 1.2, 0.5)), ((0.5, 2.8, 0.0), (1.1, 3.5, 1.4)))),
        (1.5, 1.7, -1.2), {"beam_deg": 12.0}),
    "7 x 3 x 1.6 m, 15 deg sonar, step 2, ROS 1": RoomCase(
        BoxRoom((7.0, 3.0, 1.6), (((4.5, 1.8, 0.0), (5.3, 3.0, 0.9)),)), (1.3, 1.2, 0.4),
        {"beam_deg": 15.0, "step_deg": 2.0, "storage": "ros1"}),
    "5 x 5 x 3 m, 10 deg sonar, step 3, tilt -20..+80": RoomCase(
        BoxRoom((5.0, 5.0, 3.0), (((3.0, 3.2, 0.0), (3.9, 4.0, 1.0)),)), (2.2, 2.0, 2.3),
        {"beam_deg": 10.0, "step_deg": 3.0,
         "ptz": PtzGeometry(tilt_limits_rad=(-math.radians(20), math.radians(80)))}),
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
    """Print the audit's table: every case through the two commands, default options (and, with
    ``--deconvolve``, each bag again with map-bag's ``--deconvolve``: a row of each)."""
    # Arguments: A or B (one kind), or words of the labels to run; --verbose prints map-bag's summaries.
    flags = {"--verbose", "--deconvolve"}
    kinds = {k for k in sys.argv[1:] if k in ("A", "B")} or {"A", "B"}
    wanted = set(sys.argv[1:]) - kinds - flags
    runs = [[], ["--deconvolve"]] if "--deconvolve" in sys.argv else [[]]
    print("| kind | bag | options | on surface | hits covered | points | pass | CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for kind, cases in (("A", ROOM_VARIANTS), ("B", RING_VARIANTS)):
            for label in cases:
                if kind not in kinds or (wanted and not any(w in label for w in wanted)):
                    continue
                bag = build(kind, label, Path(tmp))
                for options in runs:
                    t0 = time.process_time()
                    s, c, n, summary = map_and_score(bag, Path(tmp), *options)
                    ok = "yes" if s >= 0.95 and c >= 0.90 else "**no**"
                    print(f"| {kind} | {label} | {' '.join(options) or '-'} | {s:.3f} | {c:.3f} | {n:,} | {ok} | "
                          f"{time.process_time() - t0:.0f} |", flush=True)  # fmt: skip
                    if "--verbose" in sys.argv or ok != "yes":
                        print(summary, file=sys.stderr)


if __name__ == "__main__":
    main()
