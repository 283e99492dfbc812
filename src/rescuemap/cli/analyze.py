"""``rescuemap analyze``: what a rescue team does with a map: the 2D map for nav2, where the robot can drive
(the terrain, a costmap, a figure) and the voids where victims may be (:mod:`rescuemap.analysis`)."""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path
from typing import Any

from rescuemap.errors import ConfigError

__all__ = ["register", "run_analyze"]


def register(sub: Any) -> None:
    """Add the ``analyze`` sub-command."""
    from rescuemap.analysis.robot import ROBOTS

    p = sub.add_parser(
        "analyze",
        help="2D map for nav2, where the robot can drive, and the voids of a map",
        description="Writes OUT/map.yaml with map.pgm (the 2D map, as `rescuemap export --format nav2`), "
        "OUT/costmap.yaml with costmap.png (a nav2 costmap, scale mode), OUT/terrain.npz (the 2.5D layer: ground "
        "height, steps, slope, overhead clearance, obstacles, cost, the traversable mask), OUT/voids.json (unseen "
        "volumes enclosed by occupied voxels, largest first), the figures traversability.png and voids.png, and "
        "OUT/analysis.json (a summary). The robot stood at --robot-at (heading --robot-yaw), else at the map's robot "
        "position (metadata robot_positions, or the arena's named position it was scanned from); distances are "
        "from its sensors (the pan-tilt unit, 0.145 m above the Mapper's base). The terrain rests on the surface "
        "evidence unless --no-surface-evidence.",
    )
    p.add_argument("map", help="map file (.npz)")
    p.add_argument("--out", required=True, help="folder to write")
    p.add_argument("--robot", choices=sorted(ROBOTS), default="mapper", help="the robot (default mapper)")
    p.add_argument("--max-step", type=float, default=None, metavar="M", help="highest step it drives over, metres")
    p.add_argument("--max-slope", type=float, default=None, metavar="DEG", help="steepest slope, degrees")
    p.add_argument("--min-clearance", type=float, default=None, metavar="M", help="least overhead clearance, metres")
    p.add_argument("--z-min", type=float, default=None, metavar="M", help="2D map: lowest height (default: floor)")
    p.add_argument(
        "--z-max", type=float, default=None, metavar="M", help="2D map: highest height (default: floor + robot height)"
    )
    p.add_argument("--mode", choices=("trinary", "scale"), default="trinary", help="2D map mode (default trinary)")
    p.add_argument("--threshold", type=float, default=None, help="occupied above this P (default: the map's "
                   "preset's, as export takes it: 0.7 for the default preset, 0.5 for the thesis's)")  # fmt: skip
    p.add_argument("--min-void", type=float, default=None, metavar="M3", help="smallest void reported, m^3 (0.02)")
    p.add_argument("--closing", type=float, default=None, metavar="M", help="voids: gaps closed in surfaces (0.1 m)")
    p.add_argument("--robot-at", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="the robot's base_link in world, metres, for the distances")  # fmt: skip
    p.add_argument("--robot-yaw", type=float, default=None, metavar="DEG",
                   help="with --robot-at: the robot's heading, degrees (REP 103), to place its sensors")  # fmt: skip
    p.add_argument(
        "--scan",
        nargs="+",
        default=[],
        metavar="SCAN",
        help="the scan file(s) the map was built from: the terrain then rests only on occupied voxels the IR's "
        "readings placed (a sonar cone's arcs place a surface only to within the cone's width)",
    )
    p.add_argument(
        "--surface-evidence",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the terrain rests only on the occupied voxels that are evidence of a surface (one on-axis "
        "reading's support, not seen through within the error band); --no-surface-evidence: on every occupied "
        "voxel (default: on)",
    )
    p.set_defaults(func=run_analyze)


def _robot_position(vmap: Any) -> tuple[tuple[float, float, float] | None, float | None, str]:
    """The robot's position and heading (None if unknown) from the map's metadata, and where they came from."""
    from rescuemap.analysis.analyze import robot_position_of, robot_yaw_of

    found = robot_position_of(vmap.metadata)
    if found is not None:
        return found, robot_yaw_of(vmap.metadata), "the map's robot_positions"
    meta = vmap.metadata
    if "arena" in meta and "position" in meta:
        from rescuemap.arenas import get_arena

        try:
            arena = get_arena(str(meta["arena"]), int(meta.get("arena_seed", 0)))
            pos = arena.position(str(meta["position"]))
        except (ConfigError, TypeError, ValueError):
            return None, None, ""
        return (pos.x, pos.y, arena.floor_z), pos.yaw, f"position {pos.name} of the {arena.name} arena"
    return None, None, ""


def run_analyze(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap analyze``.

    Raises:
        ConfigError: an option is out of range, or a height lies outside the map's extent.
    """
    from rescuemap.agent.scan import Scan
    from rescuemap.analysis.analyze import analyze_map
    from rescuemap.analysis.robot import robot_spec
    from rescuemap.analysis.voids import CLOSING_M, MIN_VOLUME_M3
    from rescuemap.io.analysis_folder import write_analysis_folder
    from rescuemap.mapping.voxelmap import VoxelMap

    base = robot_spec(args.robot)
    robot = dataclasses.replace(
        base,
        max_step_m=base.max_step_m if args.max_step is None else args.max_step,
        max_slope_rad=base.max_slope_rad if args.max_slope is None else math.radians(args.max_slope),
        min_clearance_m=base.min_clearance_m if args.min_clearance is None else args.min_clearance,
    )
    if args.robot_yaw is not None and args.robot_at is None:
        raise ConfigError("--robot-yaw gives the heading of --robot-at; give --robot-at X Y Z too")
    if args.scan and not args.surface_evidence:
        raise ConfigError("--scan places the surface evidence: it has no use with --no-surface-evidence")
    vmap = VoxelMap.load(args.map)
    scans = [Scan.load(p) for p in args.scan]
    where: tuple[float, float, float] | None
    yaw: float | None
    if args.robot_at is not None:
        x, y, z = args.robot_at
        where, source = (float(x), float(y), float(z)), "--robot-at"
        yaw = None if args.robot_yaw is None else math.radians(args.robot_yaw)
    else:
        where, yaw, source = _robot_position(vmap)
    analysis = analyze_map(
        vmap,
        robot=robot,
        z_min_m=args.z_min,
        z_max_m=args.z_max,
        mode=args.mode,
        threshold=args.threshold,
        min_volume_m3=MIN_VOLUME_M3 if args.min_void is None else args.min_void,
        closing_m=CLOSING_M if args.closing is None else args.closing,
        robot_xyz_m=where,
        robot_yaw_rad=yaw,
        surface_evidence=args.surface_evidence,
        line_readings=[s.batch("ir", ideal=False) for s in scans],
    )
    name = Path(args.map).name
    paths = write_analysis_folder(args.out, analysis, mode=args.mode, source=name, title=name)
    n = analysis.traversability.counts()
    print(f"analysed {name} for the {robot.name}: {n['traversable']} traversable, {n['obstacle']} obstacle "
          f"(step {n['obstacle_step']}, slope {n['obstacle_slope']}, clearance {n['obstacle_clearance']}), "
          f"{n['unknown']} unknown columns of {analysis.grid.resolution_m} m")  # fmt: skip
    if scans:
        print(f"the terrain rests on the voxels placed by {analysis.parameters['line_readings']} IR readings of "
              f"{len(scans)} scan(s)")  # fmt: skip
    if where is None:
        print("robot position unknown (give --robot-at X Y Z): voids have no distance from the robot")
    else:
        print(f"robot at ({where[0]:.2f}, {where[1]:.2f}, {where[2]:.2f}) m, from {source}")
        s = analysis.sensor_xyz_m
        assert s is not None
        known = "" if yaw is not None else " (heading unknown: above the base)"
        print(f"distances from its sensors at ({s[0]:.3f}, {s[1]:.3f}, {s[2]:.3f}) m{known}")
    print(f"{len(analysis.voids)} void(s) of at least {analysis.parameters['min_volume_m3']} m^3")
    for v in analysis.voids[:5]:
        c = v.centroid_m
        far = "" if v.robot_distance_m is None else f", {v.robot_distance_m:.2f} m from the robot"
        print(f"  {v.rank}. {v.volume_m3:.3f} m^3 at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m{far}")
    print(f"wrote {Path(args.out)}: " + ", ".join(sorted(p.name for p in paths.values())))
    return 0
