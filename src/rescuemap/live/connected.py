"""A real robot's stream fused into a live session (``rescuemap live --connect``).

:class:`RobotFeed` is the sink of :class:`~rescuemap.io.bridge.BridgeClient`: it hands the decoded Range and tf
messages to :class:`~rescuemap.agent.stream.StreamMapper` (map-bag's rules, live: arrival order, readings wait
for tf), whose readings reach the map through :meth:`LiveSession.fuse <rescuemap.live.session.LiveSession.fuse>`,
so that what it streams (changes, snapshots, the 2D map, saves) is what the simulated run streams: one path.
With each batch of readings the session gets

* the robot's frames: every transform the robot has sent (``parent -> child``, as its ``/tf`` and
  ``/tf_static`` name them), looked up in the mapper's tf buffer at the batch's newest stamp (an edge that has
  no sample around it is left out); the map's frame is the mapper's fixed frame, the root of that tree;
* the beams: the last reading of each sensor frame in the batch (its range, its message's max range and half
  the field of view).

With decay on, a batch is fused in runs of one stamp, so that each reading is fused after the decay up to its
own stamp (the session decays once per call).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from rescuemap.agent.stream import StreamMapper, StreamOptions
from rescuemap.io.bags.read import RangeStream
from rescuemap.io.bags.tf import normalize_frame
from rescuemap.mapping.sensors import SensorSpec
from rescuemap.mapping.voxelmap import InsertStats

from .frames import Beam, FrameTree
from .session import LiveSession

__all__ = ["RobotFeed"]


class RobotFeed:
    """Maps a robot's messages by ``options`` (:class:`~rescuemap.agent.stream.StreamOptions`) into ``session``
    (its map, its sinks); a :class:`~rescuemap.io.bridge.Sink`. :attr:`mapper` reports what was fused and
    skipped; :meth:`finish` ends the stream (the session is closed by its owner)."""

    def __init__(self, session: LiveSession, options: StreamOptions | None = None) -> None:
        self.session = session
        self.mapper = StreamMapper(session.map, options, live=True, insert=self._insert)
        #: child -> parent of every transform the robot sent that the buffer took.
        self.edges: dict[str, str] = {}

    # -- the bridge's sink ---------------------------------------------------------------------------------

    def add_ranges(self, s: RangeStream) -> None:
        """Offer one topic's Range messages to the mapper."""
        self.mapper.add_ranges(s)

    def add_transforms(
        self, parent: str, child: str, stamps_ns: NDArray[np.int64], values: NDArray[np.float64], *, static: bool
    ) -> int:
        """Add transform samples to the mapper's tf buffer (and remember the edge, to stream it)."""
        n = self.mapper.add_transforms(parent, child, stamps_ns, values, static=static)
        if n:
            self.edges[normalize_frame(child)] = normalize_frame(parent)
        return n

    def flush(self) -> None:
        """Fuse what tf now covers, then let the session publish or save if due."""
        self.mapper.flush()
        self.session.poll()

    def finish(self) -> None:
        """End the stream: the readings still waiting are resolved and fused (as :meth:`StreamMapper.finish`).

        Raises:
            BagError: as :meth:`~rescuemap.agent.stream.StreamMapper.finish`.
        """
        self.mapper.finish()

    # -- the mapper's insertion ----------------------------------------------------------------------------

    def frame_tree(self, stamp_ns: int) -> FrameTree | None:
        """The robot's transforms at ``stamp_ns`` (those with data there), or None when none has."""
        tf = self.mapper.tf
        at = np.array([stamp_ns], np.int64)
        edges = []
        for child, parent in self.edges.items():
            T, ok = tf.lookup(parent, child, at)
            if ok[0]:
                edges.append((parent, child, T[0]))
        return FrameTree(stamp_ns / 1e9, tuple(edges)) if edges else None

    def _insert(
        self,
        specs: Sequence[SensorSpec],
        sensor: NDArray[np.int64],
        sensor2world: NDArray[np.float64],
        distances_m: NDArray[np.float64],
        *,
        error_m: NDArray[np.float64] | None,
        max_reading_voxels: int,
        stamps_ns: NDArray[np.int64],
    ) -> InsertStats:
        session = self.session
        session.map_frame = self.mapper.fixed_frame or session.map_frame
        vmap = session.map
        vmap.metadata.update({"fixed_frame": session.map_frame,
                              "topics": [t.topic for t in self.mapper.report().topics]})  # fmt: skip
        if session.decay is None:
            cuts = [0, stamps_ns.size]
        else:  # a run of one stamp a call: each reading decayed up to its own stamp
            cuts = [0, *(np.flatnonzero(np.diff(stamps_ns)) + 1).tolist(), stamps_ns.size]
        total = InsertStats()
        for a, b in itertools.pairwise(cuts):
            newest = int(stamps_ns[a:b].max())
            # The last reading of each sensor (a burst holds a few per sensor frame).
            which, back = np.unique(sensor[a:b][::-1], return_index=True)
            last: dict[str, Beam] = {}
            for k, j in sorted(zip(which.tolist(), (b - 1 - back).tolist(), strict=True), key=lambda kj: kj[1]):
                spec = specs[k]
                last[spec.name] = Beam(spec.name, float(distances_m[j]), spec.max_range_m, spec.half_angle_rad)
            total.add(session.fuse(
                sensor[a:b], sensor2world[a:b], distances_m[a:b], stamp_s=newest / 1e9,
                error_m=None if error_m is None else error_m[a:b], frames=self.frame_tree(newest),
                beams=tuple(last.values()), specs=specs, max_reading_voxels=max_reading_voxels,
            ))  # fmt: skip
        return total
