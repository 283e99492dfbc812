"""A map as a ``sensor_msgs/PointCloud2`` in a ROS 2 bag: what RViz shows when the bag is played.

One message, fields x, y, z, probability (FLOAT32, little-endian, 16 bytes a point, ``height`` 1), stamped
``stamp_ns`` in frame ``frame_id``, on a topic offered with transient-local durability so that a late RViz
still receives it. :func:`read_pointcloud2_bag` reads such messages back (any PointCloud2 with float x, y, z).
With a 2D map (``grid``), the bag also carries it as a ``nav_msgs/OccupancyGrid`` on ``/map``, latched the
same way, in the same frame and at the same stamp (:func:`rescuemap.io.nav2.occupancy_grid_message`), so that
RViz and nav2 take it as they take a map_server's.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.analysis.projection import Grid2D
from rescuemap.checks import check_array
from rescuemap.errors import ArrayError, BagError

from .bags.read import unreadable_bag
from .bags.write import Storage, open_bag
from .nav2 import OCCUPANCY_GRID_TYPE, occupancy_grid_message

__all__ = ["FLOAT32", "POINTCLOUD2_TYPE", "cloud_arrays", "read_pointcloud2_bag", "write_pointcloud2_bag"]

POINTCLOUD2_TYPE = "sensor_msgs/msg/PointCloud2"
#: ``sensor_msgs/PointField`` datatypes and their numpy types.
FLOAT32 = 7
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def write_pointcloud2_bag(
    path: str | os.PathLike[str],
    points: ArrayLike,
    probability: ArrayLike,
    *,
    frame_id: str = "world",
    stamp_ns: int = 0,
    topic: str = "/rescuemap/map",
    storage: Storage = "sqlite3",
    distro: str = "humble",
    overwrite: bool = False,
    grid: Grid2D | None = None,
    grid_topic: str = "/map",
) -> Path:
    """Write ``points`` (n, 3) metres in ``frame_id`` with ``probability`` (n,) as one PointCloud2 in a bag, and
    ``grid``, if given, as an OccupancyGrid on ``grid_topic``.

    Raises:
        ArrayError: ``points`` are not finite (n, 3), or ``probability`` does not hold one value per point.
        ConfigError: a bad ``storage`` or ``distro``, or ``path`` exists and ``overwrite`` is false.
    """
    pts = check_array("points", np.atleast_2d(points) if np.ndim(points) == 1 else points, (None, 3))
    prob = np.asarray(probability, dtype=np.float64).reshape(-1)
    if prob.size != pts.shape[0]:
        raise ArrayError(f"{pts.shape[0]} points but {prob.size} probabilities")
    data = np.empty(pts.shape[0], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("probability", "<f4")])
    data["x"], data["y"], data["z"], data["probability"] = pts[:, 0], pts[:, 1], pts[:, 2], prob
    with open_bag(path, storage=storage, distro=distro, overwrite=overwrite) as bw:
        types = bw.typestore.types
        fields = [types["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=FLOAT32, count=1)
                  for i, n in enumerate(("x", "y", "z", "probability"))]  # fmt: skip
        msg = types[POINTCLOUD2_TYPE](
            header=bw.header(stamp_ns, frame_id), height=1, width=pts.shape[0], fields=fields, is_bigendian=False,
            point_step=16, row_step=16 * pts.shape[0], data=np.frombuffer(data.tobytes(), np.uint8), is_dense=True,
        )  # fmt: skip
        bw.write(topic, POINTCLOUD2_TYPE, msg, stamp_ns, latched=True)
        if grid is not None:
            grid_msg = occupancy_grid_message(types, grid, bw.header(stamp_ns, frame_id))
            bw.write(grid_topic, OCCUPANCY_GRID_TYPE, grid_msg, stamp_ns, latched=True)
    return Path(path)


def cloud_arrays(msg: Any) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """Points (n, 3) and every other scalar field (n,) of a PointCloud2 message (NaN points kept).

    Raises:
        BagError: the message lacks x, y, z fields or holds fewer bytes than its points need.
    """
    names = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= set(names):
        raise BagError(f"PointCloud2 fields {sorted(names)} lack x, y, z")
    order = ">" if msg.is_bigendian else "<"
    n = int(msg.width) * int(msg.height)
    buf = np.asarray(msg.data, dtype=np.uint8).tobytes()
    step = int(msg.point_step)
    if len(buf) < n * step:
        raise BagError(f"PointCloud2 holds {len(buf)} bytes for {n} points of {step} bytes")
    dtype = np.dtype({
        "names": list(names),
        "formats": [order + _DATATYPES[f.datatype] for f in names.values()],
        "offsets": [f.offset for f in names.values()],
        "itemsize": step,
    })  # fmt: skip
    arr = np.frombuffer(buf, dtype, count=n)
    pts = np.column_stack([arr["x"], arr["y"], arr["z"]]).astype(np.float64)
    return pts, {k: arr[k].astype(np.float64) for k in names if k not in ("x", "y", "z")}


def read_pointcloud2_bag(path: str | os.PathLike[str], topic: str | None = None) -> list[tuple[str, Any]]:
    """Every PointCloud2 message of a bag (on ``topic``, or any): ``[(frame_id, message), ...]`` in bag order.

    Raises:
        BagError: the bag cannot be read; the message names it.
    """
    from rosbags.highlevel import AnyReader

    p = Path(path)
    out = []
    try:
        with AnyReader([p]) as reader:
            conns = [c for c in reader.connections if c.msgtype == POINTCLOUD2_TYPE and topic in (None, c.topic)]
            for conn, _, raw in reader.messages(connections=conns):
                msg: Any = reader.deserialize(raw, conn.msgtype)
                out.append((msg.header.frame_id, msg))
    except Exception as err:
        raise BagError(unreadable_bag(p, err)) from err
    return out
