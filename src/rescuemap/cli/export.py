"""``rescuemap export`` (a map to PLY, PCD, OctoMap .bt, a PointCloud2 bag or a nav2 map) and ``rescuemap import``
(a PLY or PCD point cloud, such as a reference scan, to a map)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rescuemap.atomic import check_output
from rescuemap.checks import check_range
from rescuemap.errors import AnalysisError, ArrayError, ConfigError, MapFormatError
from rescuemap.geometry.grid import indices_of, pack_keys

if TYPE_CHECKING:
    from rescuemap.mapping.voxelmap import VoxelMap

__all__ = ["register"]

FORMATS = ("ply", "pcd", "bt", "pointcloud2-bag", "nav2")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``export`` and ``import`` sub-commands."""
    p = sub.add_parser(
        "export",
        help="write a map as PLY, PCD, OctoMap .bt, a ROS 2 bag with a PointCloud2, or a nav2 map",
        description="Occupied voxels are those with P(occupied) above --threshold. PLY and PCD hold the voxel "
        "centres with their probability (the occupied ones, or all with --all); .bt holds every voxel as an "
        "occupied or free leaf; the bag holds the occupied voxels as one sensor_msgs/PointCloud2 and the 2D map "
        "as a nav_msgs/OccupancyGrid on /map; nav2 writes OUT/map.yaml and OUT/map.pgm (OUT/map.png in scale "
        "mode) as nav2's map_server reads them. The 2D map projects the voxels between --z-min and --z-max "
        "(default: from just above the floor to the Mapper's height).",
    )
    p.add_argument("map", help="map file (.npz)")
    p.add_argument("--format", required=True, choices=FORMATS)
    p.add_argument("--out", required=True, help="file (or bag folder, or nav2 folder) to write")
    p.add_argument("--threshold", type=float, default=None, help="occupied above this P (default: the map's "
                   "preset's, 0.7 for the default preset's method and model, else 0.5)")  # fmt: skip
    p.add_argument("--all", action="store_true", help="PLY/PCD: every known voxel, not only the occupied")
    p.add_argument("--ascii", action="store_true", help="PLY/PCD: text instead of binary")
    p.add_argument("--frame-id", default=None, help="bag: frame of the cloud (default: the map's fixed frame)")
    p.add_argument("--topic", default="/rescuemap/map", help="bag: topic (default /rescuemap/map)")
    p.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="bag: storage (sqlite3)")
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.add_argument(
        "--z-min", type=float, default=None, metavar="M",
        help="nav2, bag's /map: lowest height projected, metres (default: the floor's top)",
    )  # fmt: skip
    p.add_argument(
        "--z-max", type=float, default=None, metavar="M",
        help="nav2, bag's /map: height projected up to, metres (default: the floor plus the robot's height)",
    )  # fmt: skip
    p.add_argument(
        "--mode", choices=("trinary", "scale"), default="trinary",
        help="nav2, bag's /map: occupied, free or unknown; or the occupancy in percent (default trinary)",
    )  # fmt: skip
    p.set_defaults(func=run_export)

    i = sub.add_parser(
        "import",
        help="turn a PLY or PCD point cloud (a reference scan), or an OctoMap .bt, into a map",
        description="Each point marks its voxel; a voxel takes the highest 'probability' field of its points, "
        "or --probability when the cloud has none. The map's value is that probability (method dumb; with "
        "logodds it is held within OctoMap's clamping bounds, 0.1192 to 0.971). An OctoMap .bt gives its "
        "leaves, occupied at 0.971 and free at 0.1192 (what OctoMap reads them back as), on its own grid.",
    )
    i.add_argument("cloud", help="PLY, PCD or .bt file")
    i.add_argument("--out", required=True, help="map file to write (.npz)")
    i.add_argument("--resolution", type=float, default=None, help="voxel edge in metres (default 0.02; a .bt "
                   "keeps its own)")  # fmt: skip
    i.add_argument("--probability", type=float, default=1.0, help="P of points without a field (default 1)")
    i.add_argument("--method", choices=("dumb", "logodds"), default="dumb", help="map method (default dumb)")
    i.add_argument("--force", action="store_true", help="replace an existing output")
    i.set_defaults(func=run_import)


def _threshold(given: float | None, vmap: VoxelMap) -> float:
    """``--threshold``, or the occupied threshold of the preset the map was made with (0.7 for a log-odds map of the
    default model, :mod:`rescuemap.mapping.presets`), else 0.5."""
    from rescuemap.mapping.presets import map_threshold

    return map_threshold(vmap.method, vmap.model) if given is None else given


def run_export(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap export``.

    Raises:
        ConfigError: ``--threshold`` is outside [0, 1], or (nav2) a height lies outside the map's extent.
    """
    from rescuemap.analysis.projection import project
    from rescuemap.mapping.voxelmap import VoxelMap

    if args.threshold is not None:
        check_range("--threshold", args.threshold, 0.0, 1.0)
    if args.format == "nav2":  # a folder of its own files: map.yaml is the one that makes it a map
        check_output(Path(args.out) / "map.yaml", force=args.force)
        out = Path(args.out)
    else:
        out = check_output(args.out, force=args.force, folder=args.format == "pointcloud2-bag")
    vmap = VoxelMap.load(args.map)
    threshold = _threshold(args.threshold, vmap)
    p = vmap.probabilities()
    occupied = p > threshold
    if args.format in ("ply", "pcd"):
        sel = np.ones_like(occupied) if args.all else occupied
        centres = vmap.centers()[sel]
        if args.format == "ply":
            from rescuemap.io.ply import write_ply

            write_ply(out, centres, p[sel], ascii=args.ascii)
        else:
            from rescuemap.io.pcd import write_pcd

            write_pcd(out, centres, p[sel], ascii=args.ascii)
        what = f"{int(sel.sum())} {'voxels' if args.all else 'occupied voxels'}"
    elif args.format == "bt":
        from rescuemap.io.octomap_bt import write_bt

        write_bt(out, vmap.indices(), occupied, vmap.resolution_m)
        what = f"{int(occupied.sum())} occupied and {int((~occupied).sum())} free voxels"
    elif args.format == "nav2":
        from rescuemap.io.nav2 import write_nav2

        grid = project(vmap, z_min_m=args.z_min, z_max_m=args.z_max, mode=args.mode, threshold=threshold)
        files = write_nav2(out, grid, mode=args.mode)
        what = f"{_grid_summary(grid)}; {files.yaml.name} and {files.image.name}"
    else:
        from rescuemap.io.pointcloud2 import write_pointcloud2_bag

        frame = args.frame_id or str(vmap.metadata.get("fixed_frame", "world"))
        try:
            grid = project(vmap, z_min_m=args.z_min, z_max_m=args.z_max, mode=args.mode, threshold=threshold)
        except AnalysisError as err:
            # A map with nothing occupied has no floor to project above: the cloud alone, as before /map was.
            print(f"rescuemap: note: no /map in the bag: {err} (give --z-min and --z-max)")
            grid = None
        write_pointcloud2_bag(out, vmap.centers()[occupied], p[occupied], frame_id=frame, topic=args.topic,
                              storage=args.storage, overwrite=args.force, grid=grid)  # fmt: skip
        what = f"{int(occupied.sum())} occupied voxels on {args.topic} in frame {frame}"
        if grid is not None:
            what += f", /map: {_grid_summary(grid)}"
    print(f"wrote {out} ({args.format}: {what}, threshold {threshold})")
    return 0


def _grid_summary(grid: Any) -> str:
    data = grid.data
    z0, z1 = grid.z_range_m
    return (f"{grid.width} x {grid.height} cells of {grid.resolution_m} m from z {z0:.3f} to {z1:.3f} m, "
            f"{int((data == 100).sum())} occupied, {int(((data >= 0) & (data < 100)).sum())} free or partly, "
            f"{int((data < 0).sum())} unknown")  # fmt: skip


def run_import(args: argparse.Namespace) -> int:
    """Entry point of ``rescuemap import``.

    Raises:
        ConfigError: the extension is not ``.ply``, ``.pcd`` or ``.bt``, an option is out of range, or
            ``--resolution`` differs from a tree's.
        MapFormatError: the cloud or tree is unreadable, or its ``probability`` values leave [0, 1].
    """
    from rescuemap.mapping.voxelmap import VoxelMap

    src = Path(args.cloud)
    prob_default = check_range("--probability", args.probability, 0.0, 1.0)
    if args.resolution is not None:  # the map's own limits, before the cloud is read (0 was taken as 0.02)
        VoxelMap(args.resolution, args.method)
    check_output(args.out, force=args.force)
    suffix = src.suffix.lower()
    if suffix == ".bt":
        return _import_bt(src, args)
    if suffix == ".ply":
        from rescuemap.io.ply import read_ply

        points, prob, dropped = read_ply(src)
    elif suffix == ".pcd":
        from rescuemap.io.pcd import read_pcd

        points, prob, dropped = read_pcd(src)
    else:
        raise ConfigError(f"{src}: cannot tell the format from the extension {src.suffix!r} (.ply or .pcd)")
    if prob is None:
        prob = np.full(points.shape[0], prob_default)
    else:
        if not (np.all(prob >= 0.0) and np.all(prob <= 1.0)):
            raise MapFormatError(f"{src}: 'probability' values outside [0, 1]")
    vmap = VoxelMap(0.02 if args.resolution is None else args.resolution, args.method)
    try:
        keys = pack_keys(indices_of(points, vmap.resolution_m))
    except ArrayError as err:  # the grid's own limit: which file, and its farthest point
        far = points[int(np.argmax(np.abs(points).max(axis=1)))]
        raise MapFormatError(
            f"{src}: {err}; its farthest point is ({far[0]:.6g}, {far[1]:.6g}, {far[2]:.6g}) m"
        ) from err
    # One value per voxel: the most confident point in it.
    order = np.lexsort((-prob, keys))
    keys, prob = keys[order], prob[order]
    first = np.ones(keys.size, dtype=bool)
    first[1:] = keys[1:] != keys[:-1]
    vmap.update_voxels(keys[first], prob[first])
    vmap.metadata.update({"source": "import", "cloud": src.name, "points": int(points.shape[0]),
                          "dropped_points": dropped})  # fmt: skip
    out = vmap.save(args.out)
    nan = f"; {dropped} points with a NaN or infinite coordinate dropped" if dropped else ""
    print(f"wrote {out} ({len(vmap)} voxels from {points.shape[0]} points of {src.name}, {vmap.resolution_m} m"
          f"{nan})")  # fmt: skip
    return 0


def _import_bt(src: Path, args: argparse.Namespace) -> int:
    from rescuemap.io.octomap_bt import read_bt
    from rescuemap.mapping.voxelmap import VoxelMap

    tree = read_bt(src)
    if args.resolution is not None and args.resolution != tree.resolution_m:
        raise ConfigError(f"{src} is a tree of {tree.resolution_m} m voxels; --resolution {args.resolution} differs")
    ijk, occupied = tree.voxels()
    vmap = VoxelMap(tree.resolution_m, args.method)
    p = np.where(occupied, 0.971, 0.1192)  # OctoMap's clamping bounds, the values it reads leaves back as
    keys = pack_keys(ijk)
    order = np.argsort(keys)
    vmap.update_voxels(keys[order], p[order])
    vmap.metadata.update({"source": "import", "tree": src.name})
    out = vmap.save(args.out)
    print(f"wrote {out} ({len(vmap)} voxels from {len(tree.size)} leaves of {src.name}, {vmap.resolution_m} m)")
    return 0
