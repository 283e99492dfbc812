"""The live map as Foxglove messages, to the Foxglove SDK's WebSocket server and/or an MCAP file.

Topics (schemas of ``foxglove.messages``; frame names of :mod:`.frames`, REP 103):

* ``/map/changes`` (``foxglove.PointCloud``), every frame: what changed since the last frame, x/y/z float32 and
  ``occupied`` float32 (1: became occupied, 0: stopped being), for a client that keeps its own copy: much
  smaller than the whole set once the map is large, and what a reading's voxels leave in first;
* ``/map/occupied`` (``foxglove.PointCloud``), every snapshot frame: the centre of every occupied voxel, x/y/z
  float32. Foxglove's 3D panel replaces a topic's cloud with each message, so this one carries the whole set;
* ``/tf`` (``foxglove.FrameTransforms``): the simulated robot's ``world -> base_link -> ptz_pan -> ptz_tilt ->
  sonar | ir``, or the transforms a real robot sends, at the latest reading's stamp;
* ``/scene`` (``foxglove.SceneUpdate``): the robot's body (a box in ``base_link``) and the current beams (a
  line along each sensor's +x to its reading, green for a hit, grey to the max range for no return; a sonar's
  cone edges too);
* ``/map/grid`` (``foxglove.Grid``): the 2D map (:func:`~rescuemap.analysis.projection.project`), int8 cells
  ``value`` as ``nav_msgs/OccupancyGrid`` (-1 unknown, 0 free, 100 occupied), at the floor's height.

The clouds and the grid are in the map's frame (:attr:`~rescuemap.live.session.LiveFrame.map_frame`: ``world``
for the simulator, the fixed frame of a robot's stream, which its own ``/tf`` places).

Every message is stamped with the robot's clock (its ``timestamp`` and the log time). The server binds
127.0.0.1 unless asked otherwise; the MCAP file is written under a temporary name and renamed when closed
(:mod:`rescuemap.atomic`), so a run killed mid-way leaves no half file.
"""

from __future__ import annotations

import contextlib
import math
import threading
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    FrameTransformsChannel,
    GridChannel,
    PointCloudChannel,
    SceneUpdateChannel,
)
from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    Grid,
    LinePrimitive,
    LinePrimitiveLineType,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector2,
    Vector3,
)
from foxglove.websocket import ServerListener
from numpy.typing import NDArray

from rescuemap.analysis.projection import Grid2D
from rescuemap.analysis.robot import MAPPER, RobotSpec
from rescuemap.atomic import atomic_path
from rescuemap.errors import ConfigError
from rescuemap.geometry.quaternions import matrix_to_quaternion

from .frames import Beam, FrameTree
from .session import LiveFrame

__all__ = [
    "TOPICS",
    "FoxgloveSink",
    "changes_cloud",
    "frame_transforms",
    "grid_message",
    "occupied_cloud",
    "scene_update",
]

#: Topic -> schema name of every channel the sink opens.
TOPICS = {
    "/map/occupied": "foxglove.PointCloud",
    "/map/changes": "foxglove.PointCloud",
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/map/grid": "foxglove.Grid",
}

_F32 = PackedElementFieldNumericType.Float32
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _stamp(stamp_s: float) -> Timestamp:
    return Timestamp.from_epoch_secs(max(stamp_s, 0.0))


def _fields(names: str) -> list[PackedElementField]:
    return [PackedElementField(name=n, offset=4 * i, type=_F32) for i, n in enumerate(names.split())]


def occupied_cloud(xyz: NDArray[np.float32], stamp_s: float, frame_id: str = "world") -> PointCloud:
    """``xyz`` (n, 3) float32 metres in ``frame_id`` as a point cloud of fields x, y, z (float32, stride 12)."""
    data = np.ascontiguousarray(xyz, dtype=np.float32)
    return PointCloud(timestamp=_stamp(stamp_s), frame_id=frame_id, pose=Pose(orientation=_IDENTITY),
                      point_stride=12, fields=_fields("x y z"), data=data.tobytes())  # fmt: skip


def changes_cloud(
    added_xyz: NDArray[np.float32], removed_xyz: NDArray[np.float32], stamp_s: float, frame_id: str = "world"
) -> PointCloud:
    """Voxels that became occupied (``added_xyz`` (a, 3)) and stopped being (``removed_xyz`` (r, 3)), float32
    metres, as one cloud of fields x, y, z, occupied (1 or 0; float32, stride 16)."""
    rows = np.zeros((added_xyz.shape[0] + removed_xyz.shape[0], 4), np.float32)
    rows[: added_xyz.shape[0], :3] = added_xyz
    rows[: added_xyz.shape[0], 3] = 1.0
    rows[added_xyz.shape[0] :, :3] = removed_xyz
    return PointCloud(timestamp=_stamp(stamp_s), frame_id=frame_id, pose=Pose(orientation=_IDENTITY),
                      point_stride=16, fields=_fields("x y z occupied"), data=rows.tobytes())  # fmt: skip


def frame_transforms(tree: FrameTree) -> FrameTransforms:
    """Every edge of ``tree`` as a ``FrameTransform`` (the child's pose in its parent) at the tree's stamp."""
    out = []
    for parent, child, T in tree.edges:
        qx, qy, qz, qw = matrix_to_quaternion(T[:3, :3], check=False).tolist()
        out.append(FrameTransform(
            timestamp=_stamp(tree.stamp_s), parent_frame_id=parent, child_frame_id=child,
            translation=Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
        ))  # fmt: skip
    return FrameTransforms(transforms=out)


def _line(points: list[tuple[float, float, float]], color: Color, kind: LinePrimitiveLineType) -> LinePrimitive:
    return LinePrimitive(type=kind, pose=Pose(orientation=_IDENTITY), thickness=2.0, scale_invariant=True,
                         points=[Point3(x=x, y=y, z=z) for x, y, z in points], color=color)  # fmt: skip


def _beam_entity(beam: Beam, stamp_s: float) -> SceneEntity:
    d = beam.shown_m
    rgb = (0.1, 0.9, 0.2) if beam.returned else (0.6, 0.6, 0.6)
    lines = [_line([(0.0, 0.0, 0.0), (d, 0.0, 0.0)], Color(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0),
                   LinePrimitiveLineType.LineStrip)]  # fmt: skip
    if beam.half_angle_rad > 0.0:
        rr = d * math.tan(beam.half_angle_rad)
        edges: list[tuple[float, float, float]] = []
        for a in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False):
            edges += [(0.0, 0.0, 0.0), (d, rr * math.cos(a), rr * math.sin(a))]
        lines.append(_line(edges, Color(r=rgb[0], g=rgb[1], b=rgb[2], a=0.4), LinePrimitiveLineType.LineList))
    return SceneEntity(timestamp=_stamp(stamp_s), frame_id=beam.sensor, id=f"beam/{beam.sensor}",
                       frame_locked=True, lines=lines)  # fmt: skip


def scene_update(beams: tuple[Beam, ...], stamp_s: float, robot: RobotSpec = MAPPER) -> SceneUpdate:
    """The robot's body (a box of its footprint and height in ``base_link``) and one entity per beam."""
    x0, x1, y0, y1 = robot.footprint_m
    body = CubePrimitive(
        pose=Pose(position=Vector3(x=(x0 + x1) / 2, y=(y0 + y1) / 2, z=robot.height_m / 2), orientation=_IDENTITY),
        size=Vector3(x=x1 - x0, y=y1 - y0, z=robot.height_m), color=Color(r=0.95, g=0.75, b=0.1, a=0.5),
    )  # fmt: skip
    entities = [SceneEntity(timestamp=_stamp(stamp_s), frame_id="base_link", id="robot", frame_locked=True,
                            cubes=[body])]  # fmt: skip
    entities += [_beam_entity(b, stamp_s) for b in beams]
    return SceneUpdate(entities=entities)


def grid_message(grid: Grid2D, stamp_s: float, frame_id: str = "world") -> Grid:
    """The 2D map as a ``foxglove.Grid`` of int8 cells ``value``, row 0 the lowest y, its lower-left corner at
    the grid's origin and the bottom of its height band."""
    w = grid.data.shape[1]
    z = 0.0 if grid.z_range_m is None else grid.z_range_m[0]
    ox, oy = grid.origin_xy_m
    field = PackedElementField(name="value", offset=0, type=PackedElementFieldNumericType.Int8)
    return Grid(timestamp=_stamp(stamp_s), frame_id=frame_id,
                pose=Pose(position=Vector3(x=ox, y=oy, z=z), orientation=_IDENTITY), column_count=w,
                cell_size=Vector2(x=grid.resolution_m, y=grid.resolution_m), row_stride=w, cell_stride=1,
                fields=[field], data=np.ascontiguousarray(grid.data).tobytes())  # fmt: skip


class _Listener(ServerListener):
    """Sets ``event`` when a client subscribes (the SDK calls it from its own thread)."""

    def __init__(self, event: threading.Event) -> None:
        self.event = event

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.event.set()


class FoxgloveSink:
    """A :class:`~rescuemap.live.session.Sink` logging every frame to a Foxglove WebSocket server on
    ``host:port`` (``port`` None: no server; 0: a free port, see :attr:`port`) and/or an MCAP file ``mcap``.

    Raises:
        ConfigError: neither a port nor an MCAP file is given, or the server cannot listen there.
    """

    def __init__(self, *, port: int | None = None, mcap: str | Path | None = None, host: str = "127.0.0.1") -> None:
        if port is None and mcap is None:
            raise ConfigError("a Foxglove sink needs a server port, an MCAP file, or both")
        self.context = foxglove.Context()
        self._stack = contextlib.ExitStack()
        self._subscribed = threading.Event()
        self.server: Any = None
        self.mcap = None if mcap is None else Path(mcap)
        self.messages = dict.fromkeys(TOPICS, 0)
        self.bytes = dict.fromkeys(TOPICS, 0)
        try:
            if self.mcap is not None:
                tmp = self._stack.enter_context(atomic_path(self.mcap))
                writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=self.context)
                self._stack.callback(writer.close)  # closed (summary written) before the rename
            if port is not None:
                try:
                    listener = _Listener(self._subscribed)
                    self.server = foxglove.start_server(name="rescuemap live", host=host, port=port,
                                                        context=self.context, server_listener=listener)  # fmt: skip
                except Exception as err:  # the SDK raises its own error types for a port in use
                    raise ConfigError(f"--foxglove {port}: cannot listen on {host}:{port} ({err})") from err
                self._stack.callback(self.server.stop)
        except BaseException as err:  # unwound with the error, so the MCAP begun is removed, not renamed
            self._stack.__exit__(type(err), err, err.__traceback__)
            raise
        ctx = self.context
        self._occupied = PointCloudChannel("/map/occupied", context=ctx)
        self._changes = PointCloudChannel("/map/changes", context=ctx)
        self._tf = FrameTransformsChannel("/tf", context=ctx)
        self._scene = SceneUpdateChannel("/scene", context=ctx)
        self._grid = GridChannel("/map/grid", context=ctx)

    @property
    def port(self) -> int | None:
        """The port the server listens on (None without a server)."""
        return None if self.server is None else int(self.server.port)

    def wait_for_subscriber(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` seconds until a client of the server subscribes to a topic; returns whether
        one did (False at once without a server)."""
        return self.server is not None and self._subscribed.wait(timeout_s)

    def _log(self, channel: Any, topic: str, msg: Any, log_time: int) -> None:
        channel.log(msg, log_time=log_time)
        self.messages[topic] += 1

    def publish(self, frame: LiveFrame) -> None:
        """Log ``frame``: the changes, the frames when known and the scene; the whole occupied cloud too when the
        frame is a snapshot. Clouds are in the frame's ``map_frame``."""
        t = round(max(frame.stamp_s, 0.0) * 1e9)
        s, where = frame.stamp_s, frame.map_frame
        ch = frame.changes
        # The changes first: they are what a reading's voxels leave in soonest.
        self._log(self._changes, "/map/changes", changes_cloud(ch.added_xyz, ch.removed_xyz, s, where), t)
        self.bytes["/map/changes"] += 16 * len(ch)
        if frame.snapshot:
            self._log(self._occupied, "/map/occupied", occupied_cloud(frame.occupied_xyz, s, where), t)
            self.bytes["/map/occupied"] += frame.occupied_xyz.nbytes
        if frame.frames is not None:
            self._log(self._tf, "/tf", frame_transforms(frame.frames), t)
        self._log(self._scene, "/scene", scene_update(frame.beams, s), t)

    def publish_grid(self, grid: Grid2D, frame: LiveFrame) -> None:
        """Log the 2D map, stamped and placed as ``frame``."""
        t = round(max(frame.stamp_s, 0.0) * 1e9)
        self._log(self._grid, "/map/grid", grid_message(grid, frame.stamp_s, frame.map_frame), t)
        self.bytes["/map/grid"] += grid.data.nbytes

    def close(self) -> None:
        """Stop the server and finish the MCAP file (written, then renamed to its name)."""
        self._stack.close()
