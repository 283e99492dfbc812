"""What a batch of readings changed, and the occupied voxels kept up to date from it.

Fusing a reading writes only the voxels of its cone or line, so the voxels whose state (occupied or not) can
have changed since the last message are those of the readings fused since then. :func:`beam_keys` lists them
with the map's own preparation and kernel (:func:`~rescuemap.mapping.beams.prepare_beams`,
:func:`~rescuemap.mapping.sensor_model.beam_voxels`: the voxels the map fused), and :class:`OccupiedSet` turns
their values now into the voxels that became occupied and those that stopped being: the work is that of the new
readings, not of the whole map, so a message of a map of millions of voxels costs what its new readings cost.

Occupied means P(occupied) > ``threshold`` (0.5, as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.occupied`).
A change that touches every voxel (decay toward a prior other than 0.5, which may cross the threshold) is
followed by :meth:`OccupiedSet.reset`, which reads the whole map.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.geometry.grid import centers_of, union_keys, unique_keys, unpack_keys
from rescuemap.mapping.beams import MAX_READING_VOXELS, BeamModel, Beams, beam_model, prepare_beams
from rescuemap.mapping.sensor_model import beam_voxels, scratch_buffers
from rescuemap.mapping.sensors import SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap

__all__ = ["Changes", "OccupiedSet", "beam_keys"]

_I64 = NDArray[np.int64]
_F32 = NDArray[np.float32]

_DONE = -1
_NEED_OUT = 0


@kernel
def _collect(
    model: BeamModel,
    beams: Beams,
    r0: int,
    out: _I64,
    n0: int,
    kbuf: _I64,
    pbuf: NDArray[np.float64],
    rbuf: NDArray[np.int8],
) -> tuple[int, int, int]:
    """Append the keys of beams ``r0..`` to ``out`` from ``n0``; returns ``(beam, n, code)``: ``_DONE``, or
    ``_NEED_OUT`` (grow ``out`` and call again from ``beam``), or the scratch size beam ``beam`` needs (> 0)."""
    r = r0
    n = n0
    while r < beams.reading.size:
        c = beam_voxels(model, beams, r, kbuf, pbuf, rbuf)
        if c < 0:
            return r, n, -c
        if n + c > out.size:
            return r, n, _NEED_OUT
        out[n : n + c] = kbuf[:c]
        n += c
        r += 1
    return r, n, _DONE


def beam_keys(
    vmap: VoxelMap,
    specs: Sequence[SensorSpec],
    sensor: ArrayLike,
    sensor2world: ArrayLike,
    distances_m: ArrayLike,
    *,
    error_m: ArrayLike | None = None,
    max_reading_voxels: int = MAX_READING_VOXELS,
) -> _I64:
    """Keys (m,) int64 of every voxel the readings write when fused into ``vmap`` (as
    :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed` takes them: ``sensor`` (n,) indices into ``specs``,
    ``sensor2world`` (n, 4, 4) world poses, ``distances_m`` (n,) metres, REP 117, ``max_reading_voxels``: a
    reading over the limit writes none), a voxel once per reading that touches it.

    Raises:
        ArrayError, PoseError: as :meth:`~rescuemap.mapping.voxelmap.VoxelMap.insert_mixed`.
    """
    model = beam_model(specs, vmap.resolution_m, models=vmap.sensor_models(specs), binary=vmap.fusion.binary,
                       cone_error_scale=vmap.fusion.cone_error_scale)  # fmt: skip
    beams, _ = prepare_beams(specs, model, sensor, sensor2world, np.ravel(distances_m), error_m=error_m,
                             max_reading_voxels=max_reading_voxels)  # fmt: skip
    out = np.empty(min(max(1024, 4096 * beams.reading.size), 1 << 22), np.int64)  # doubled when full
    r, n, need = 0, 0, 0
    while True:
        kbuf, pbuf, rbuf = scratch_buffers(max(need, 0))
        r, n, code = _collect(model, beams, r, out, n, kbuf, pbuf, rbuf)
        if code == _DONE:
            return out[:n]
        if code == _NEED_OUT:
            grown = np.empty(2 * out.size, np.int64)
            grown[:n] = out[:n]
            out = grown
        need = code


@dataclass(frozen=True)
class Changes:
    """Voxels that became occupied (``added``) and stopped being (``removed``): keys (k,) int64 ascending,
    centres (k, 3) float32 metres in ``world``."""

    added_keys: _I64
    added_xyz: _F32
    removed_keys: _I64
    removed_xyz: _F32

    def __len__(self) -> int:
        return int(self.added_keys.size + self.removed_keys.size)


def _centers32(keys: _I64, resolution_m: float) -> _F32:
    return centers_of(unpack_keys(keys), resolution_m).astype(np.float32)


def _members(sorted_keys: _I64, keys: _I64) -> NDArray[np.bool_]:
    if sorted_keys.size == 0:
        return np.zeros(keys.size, np.bool_)
    pos = np.minimum(np.searchsorted(sorted_keys, keys), sorted_keys.size - 1)
    found: NDArray[np.bool_] = sorted_keys[pos] == keys
    return found


class OccupiedSet:
    """The occupied voxels of one map, kept in step with it by :meth:`update` (or read anew by :meth:`reset`).

    :attr:`keys` (n,) int64 ascending and :attr:`xyz` (n, 3) float32 world metres are the voxels with
    P > ``threshold``, in key order: :meth:`~rescuemap.mapping.voxelmap.VoxelMap.occupied` of the map, in float32.

    An update costs what its touched voxels cost, whatever the size of the set: the changes since the last time
    :attr:`keys` was read are held apart (those added, those removed, both small and sorted) and merged into the
    sorted set, one pass over it, when it is read (a snapshot, at the stream's slower rate) or when they grow to
    a sixteenth of it.
    """

    def __init__(self, vmap: VoxelMap, threshold: float = 0.5) -> None:
        self.map = vmap
        self.threshold = threshold
        self._keys: _I64 = np.empty(0, np.int64)
        self._xyz: _F32 | None = np.empty((0, 3), np.float32)
        # The set is (_keys minus _minus) plus _plus, with _minus within _keys and _plus outside it.
        self._plus: _I64 = np.empty(0, np.int64)
        self._minus: _I64 = np.empty(0, np.int64)
        self.reset()

    def __len__(self) -> int:
        return int(self._keys.size - self._minus.size + self._plus.size)

    def _merge(self) -> None:
        if self._plus.size or self._minus.size:
            kept = self._keys[~_members(self._minus, self._keys)] if self._minus.size else self._keys
            # Both sorted and apart: one insertion pass, not a sort of the whole set.
            self._keys = np.insert(kept, np.searchsorted(kept, self._plus), self._plus) if self._plus.size else kept
            self._plus = self._minus = np.empty(0, np.int64)
            self._xyz = None

    @property
    def keys(self) -> _I64:
        """The occupied voxels' keys (n,) int64, ascending."""
        self._merge()
        return self._keys

    @property
    def xyz(self) -> _F32:
        """Their centres (n, 3) float32, metres in ``world``, in key order."""
        self._merge()
        if self._xyz is None:
            self._xyz = _centers32(self._keys, self.map.resolution_m)
        return self._xyz

    def reset(self) -> Changes:
        """Read the occupied voxels from the whole map; returns what differs from the set before."""
        before = self.keys
        keys = self.map.keys
        now = np.ascontiguousarray(keys[self.map.probabilities() > self.threshold]) if keys.size else keys
        added = now[~_members(before, now)]
        removed = before[~_members(now, before)]
        self._keys, self._xyz = now.copy(), None
        r = self.map.resolution_m
        return Changes(added, _centers32(added, r), removed, _centers32(removed, r))

    def update(self, touched: ArrayLike) -> Changes:
        """Bring the set up to date after readings wrote the voxels ``touched`` (m,) int64 (repeats allowed,
        :func:`beam_keys`); returns what changed. Voxels not touched keep their state, as fusing leaves them."""
        t = unique_keys(touched)  # by a sort: a frame's touched voxels can be millions
        if t.size == 0:
            empty = np.empty(0, np.int64)
            return Changes(empty, np.empty((0, 3), np.float32), empty, np.empty((0, 3), np.float32))
        # Only a touched voxel can change state: the work is that of the new readings (searches of the sorted
        # set per touched voxel), never a pass over the whole occupied set.
        occ = self.map.probability_of_keys(t) > self.threshold  # NaN (never stored: out of bounds) is not
        in_keys = _members(self._keys, t)
        in_minus = _members(self._minus, t)
        was = (in_keys & ~in_minus) | _members(self._plus, t)
        added, removed = t[occ & ~was], t[~occ & was]
        # Added: back from _minus if it was in _keys, else into _plus; removed: out of _plus, else into _minus.
        back = occ & ~was & in_keys
        gone = ~occ & was & in_keys
        if added.size or removed.size:
            self._minus = union_keys(np.setdiff1d(self._minus, t[back], assume_unique=True), t[gone])
            self._plus = union_keys(np.setdiff1d(self._plus, t[~occ & was & ~in_keys], assume_unique=True),
                                    t[occ & ~was & ~in_keys])  # fmt: skip
            if 16 * (self._plus.size + self._minus.size) > self._keys.size:
                self._merge()
        r = self.map.resolution_m
        return Changes(added, _centers32(added, r), removed, _centers32(removed, r))
