"""The viewer sink's rate limit: a snapshot held back by it is sent with a later frame, never dropped."""

from __future__ import annotations

import numpy as np

from rescuemap.geometry.grid import indices_of, pack_keys
from rescuemap.live.changes import Changes
from rescuemap.live.session import LiveFrame
from rescuemap.live.viewer_sink import ViewerSink
from rescuemap.mapping.voxelmap import VoxelMap

_NONE = Changes(np.empty(0, np.int64), np.empty((0, 3), np.float32), np.empty(0, np.int64),
                np.empty((0, 3), np.float32))  # fmt: skip


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _frame(seq: int, *, snapshot: bool = True, final: bool = False) -> LiveFrame:
    return LiveFrame(seq, float(seq), np.empty(0, np.int64), np.empty((0, 3), np.float32), _NONE, None, (),
                     final=final, snapshot=snapshot)  # fmt: skip


def _grow(vmap: VoxelMap, x_m: float) -> None:
    """One more occupied voxel at (x_m, 0, 0.3) m."""
    vmap.update_voxels(pack_keys(indices_of(np.array([[x_m, 0.0, 0.3]]), vmap.resolution_m)), [0.9])


def test_a_held_snapshot_goes_out_with_the_next_frame_once_the_limit_allows() -> None:
    clock = _Clock()
    vmap = VoxelMap(0.05, "logodds")
    sink = ViewerSink(vmap, min_interval_s=1.0, clock=clock)
    try:
        _grow(vmap, 1.0)
        sink.publish(_frame(0))
        assert sink.updates == 1 and len(sink.server.layers[0]) == len(vmap) > 0
        _grow(vmap, 2.0)
        clock.now = 0.5
        sink.publish(_frame(1))  # within the limit: held back
        assert sink.updates == 1 and len(sink.server.layers[0]) < len(vmap)
        sink.publish(_frame(2, snapshot=False))  # still within it
        assert sink.updates == 1
        clock.now = 1.5
        sink.publish(_frame(3, snapshot=False))  # a change frame after the limit carries the held map
        assert sink.updates == 2 and len(sink.server.layers[0]) == len(vmap)
        clock.now = 3.0
        sink.publish(_frame(4, snapshot=False))  # nothing held: a change frame sends nothing
        assert sink.updates == 2
        _grow(vmap, 3.0)
        clock.now = 3.1
        sink.publish(_frame(5, final=True))  # the final frame goes out whatever the limit
        assert sink.updates == 3 and len(sink.server.layers[0]) == len(vmap)
    finally:
        sink.close()
