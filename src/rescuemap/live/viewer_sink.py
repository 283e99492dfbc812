"""Our own viewer as a live sink: the map served by :class:`~rescuemap.viewer.server.ViewerServer`, its layer
replaced as the map grows, and the open pages redrawing it in place (``/api/live``) without reloading.

The viewer shows every stored voxel with its probability (as ``rescuemap view`` does), so a layer is built from
the whole map: O(voxels). To keep that from dominating a run on a large map, a layer goes out at most every
``min_interval_s`` and at least four times what building the last one took apart, and always with the final
frame. A snapshot held back by that limit is not dropped: the map goes out with the first frame (a snapshot or a
change frame) once the limit allows, so the page never stays behind a map that has stopped changing for longer
than the session's next frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from rescuemap.analysis.projection import Grid2D
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.viewer.layers import MapLayer, layer_from_map
from rescuemap.viewer.server import ViewerServer

from .session import LiveFrame

__all__ = ["ViewerSink"]


class ViewerSink:
    """Serve ``vmap`` in the web viewer on ``host:port`` (0: a free port) and update the page as it grows.

    Raises:
        ConfigError: as :class:`~rescuemap.viewer.server.ViewerServer` (a port out of range or in use, a host that
            is not a loopback address without ``allow_remote``).
    """

    def __init__(
        self,
        vmap: VoxelMap,
        *,
        port: int = 0,
        host: str = "127.0.0.1",
        allow_remote: bool = False,
        min_interval_s: float = 0.5,
        name: str = "live",
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.vmap = vmap
        self.name = name
        self.min_interval_s = float(min_interval_s)
        self.clock = clock
        empty = MapLayer(np.zeros((0, 3)), np.zeros(0), vmap.resolution_m, _method(vmap), name)
        self.server = ViewerServer([empty], host=host, port=port, allow_remote=allow_remote).start()
        self.updates = 0
        self._next = 0.0
        self._cost_s = 0.0
        self._held = False  # a snapshot was held back by the limit: the page is behind the map

    @property
    def url(self) -> str:
        """The page's address."""
        return self.server.url

    def publish(self, frame: LiveFrame) -> None:
        """Replace the served layer by the map as it is now, on a snapshot frame (throttled, see the module's
        docstring)."""
        now = self.clock()
        if not frame.final and now < self._next:
            self._held = self._held or frame.snapshot
            return
        if not (frame.final or frame.snapshot or self._held):
            return
        t0 = self.clock()
        self.server.replace_layer(0, layer_from_map(self.vmap, self.name))
        self._cost_s = self.clock() - t0
        self._next = now + max(self.min_interval_s, 4.0 * self._cost_s)
        self.updates += 1
        self._held = False

    def publish_grid(self, grid: Grid2D, frame: LiveFrame) -> None:
        """The viewer draws its 2D map from the layer itself: nothing to send."""

    def close(self) -> None:
        """Stop the server (the pages keep what they drew)."""
        self.server.stop()


def _method(vmap: VoxelMap) -> str:
    method = str(vmap.method)
    return method if method in ("dumb", "bayes", "logodds") else "unknown"
