"""The sparse voxel map: the thesis's ordered point store (3.6.3), made fast for whole readings at a time.

Layout (chosen by measurement, see the README's benchmark section):

* a **sorted run** of packed voxel keys (int64, :mod:`rescuemap.grid`) with one float32 value beside each: the
  thesis's ordered list searched by binary search, without its links: 12 bytes per voxel;
* a small **open-addressing hash** (linear probing, load <= 1/2) that takes voxels seen for the first time;
  when it is half full it is sorted and merged into the run (amortised O(1) moves per new voxel). Its capacity
  follows the run (a power of two between a twelfth and a sixth of it): 1-2 bytes per voxel.

A reading's voxels come out of the cone kernel in ascending key order, so the run is searched by galloping
from the previous hit: one reading costs O(n log(N/n)) probes, mostly in cache. Everything from voxel
enumeration to the update runs in one compiled loop per batch of readings (:meth:`VoxelMap.insert_readings`).

The value per voxel is defined by the fusion method (:mod:`rescuemap.fusion`): a probability for the dumb
method, a log-odds for Bayes and log-odds fusion; :meth:`VoxelMap.probabilities` converts.

Map files (``.npz``, :meth:`VoxelMap.save` / :meth:`VoxelMap.load`) hold a JSON header (format, version,
resolution, method and its parameters, metadata, count, SHA-256 of the arrays), the sorted keys as differences
(``keys_delta``, first one absolute) and the values, deflated;
they are written to a temporary file and renamed, and every length and the checksum are checked on load.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._memory import fix_mmap_threshold
from rescuemap.atomic import atomic_path
from rescuemap.errors import ConfigError, MapFormatError, PoseError, ReadingError
from rescuemap.frames import ROTATION_TOLERANCE
from rescuemap.fusion import Fusion, fuse, make_fusion
from rescuemap.grid import (
    BITS,
    INDEX_LIMIT,
    MASK,
    OFFSET,
    centers_of,
    check_resolution,
    indices_of,
    pack_keys,
    unpack_keys,
)
from rescuemap.sensor_model import angular_mode, cone_kernel, line_kernel
from rescuemap.sensors import ReadingStatus, SensorSpec, classify_readings

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "InsertStats", "VoxelMap"]

fix_mmap_threshold()

FORMAT_NAME = "rescuemap-map"
FORMAT_VERSION = 2
#: Versions :meth:`VoxelMap.load` reads (1: raw keys, uncompressed; 2: delta-coded keys, deflated).
READABLE_VERSIONS = (1, 2)
EMPTY = -1
MIN_HASH_CAPACITY = 1 << 16
#: Lines fused as one sorted group (readings stay in order for every voxel: see _sort_group).
LINE_GROUP = 1024
#: The column index may hold at most one entry (8 bytes) per this many voxels (at most 2 bytes per voxel).
COLUMN_INDEX_RATIO = 4
# Fibonacci hashing: the golden-ratio multiplier as a wrapping int64 (0x9E3779B97F4A7C15 - 2**64).
_HASH_MULT = 0x9E3779B97F4A7C15 - (1 << 64)


@dataclass
class InsertStats:
    """Counts of one insertion call (or, in :attr:`VoxelMap.stats`, of the map's whole life).

    ``readings`` counts every reading offered; ``by_status`` splits them by :class:`ReadingStatus` name;
    ``voxel_updates`` counts voxel writes and ``new_voxels`` those that created a voxel.
    """

    readings: int = 0
    voxel_updates: int = 0
    new_voxels: int = 0
    by_status: dict[str, int] = field(default_factory=lambda: {s.name.lower(): 0 for s in ReadingStatus})

    def add(self, other: InsertStats) -> None:
        """Accumulate ``other`` into this one."""
        self.readings += other.readings
        self.voxel_updates += other.voxel_updates
        self.new_voxels += other.new_voxels
        for k, v in other.by_status.items():
            self.by_status[k] = self.by_status.get(k, 0) + v

    @property
    def skipped(self) -> int:
        """Readings that changed nothing (invalid, too close, out of range)."""
        return self.readings - self.by_status["valid"] - self.by_status["no_return"]

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for JSON output."""
        return {
            "readings": self.readings,
            "voxel_updates": self.voxel_updates,
            "new_voxels": self.new_voxels,
            "skipped": self.skipped,
            **{f"readings_{k}": v for k, v in self.by_status.items()},
        }


# ---------------------------------------------------------------------------------------------------------
# Compiled store kernels.


@nb.njit(cache=True, inline="always")
def _hash_slot(key: int, shift: int, mask: int) -> int:
    # Runs of 8 consecutive k (one cone column) share one hashed block of 8 slots: one cache line of keys.
    # The block index is the top bits of the wrapped product (masking undoes the arithmetic shift's sign).
    return ((((key >> 3) * _HASH_MULT) >> (shift + 3)) << 3 | (key & 7)) & mask


@nb.njit(cache=True, inline="always")
def _gallop(keys: NDArray[np.int64], q: int, lo: int) -> int:
    """First index >= lo with keys[index] >= q (keys sorted), by exponential then binary search."""
    n = keys.size
    if lo >= n or keys[lo] >= q:
        return lo
    step = 1
    hi = lo + 1
    while hi < n and keys[hi] < q:
        lo = hi
        step *= 2
        hi = lo + step
    if hi > n:
        hi = n
    # keys[lo] < q <= keys[hi] (or hi == n)
    lo += 1
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < q:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, inline="always")
def _in_bounds(key: int, ib: NDArray[np.int64]) -> bool:
    i = ((key >> (2 * BITS)) & MASK) - OFFSET
    j = ((key >> BITS) & MASK) - OFFSET
    k = (key & MASK) - OFFSET
    return bool(ib[0] <= i <= ib[3] and ib[1] <= j <= ib[4] and ib[2] <= k <= ib[5])


@nb.njit(cache=True, inline="always")
def _find(run_keys: NDArray[np.int64], columns: NDArray[np.int64], grid: NDArray[np.int64], q: int, hint: int) -> int:
    """Index of key ``q`` in the sorted run, or -1.

    With a column index (``grid[2] > 0``) only q's (i, j) column is searched, starting where q would lie if the
    column had no gaps; without one, the whole run is galloped from ``hint``.
    """
    if grid[2] > 0:
        i = ((q >> (2 * BITS)) & MASK) - OFFSET - grid[0]
        j = ((q >> BITS) & MASK) - OFFSET - grid[1]
        if i < 0 or j < 0 or i >= grid[2] or j >= grid[3]:
            return -1
        c = i * grid[3] + j
        s = columns[c]
        e = columns[c + 1]
        if s == e:
            return -1
        # Columns are runs of ascending k: guess q's place from the first k (exact in a dense column).
        g = s + (q - run_keys[s])
        if g < s:
            return -1
        if g >= e:
            g = e - 1
        if run_keys[g] == q:
            return int(g)
        if run_keys[g] > q:
            e = g
        else:
            s = g + 1
        while s < e:
            mid = (s + e) >> 1
            if run_keys[mid] < q:
                s = mid + 1
            else:
                e = mid
        if s < columns[c + 1] and run_keys[s] == q:
            return int(s)
        return -1
    lo = hint if 0 <= hint < run_keys.size and run_keys[hint] <= q else 0
    pos = _gallop(run_keys, q, lo)
    if pos < run_keys.size and run_keys[pos] == q:
        return pos
    return -1


@nb.njit(cache=True)
def _apply(
    run_keys: NDArray[np.int64],
    run_vals: NDArray[np.float32],
    columns: NDArray[np.int64],
    grid: NDArray[np.int64],
    h_keys: NDArray[np.int64],
    h_vals: NDArray[np.float32],
    h_state: NDArray[np.int64],
    q_keys: NDArray[np.int64],
    q_p: NDArray[np.float64],
    n: int,
    method: int,
    a: float,
    lo: float,
    hi: float,
    use_bounds: bool,
    ib: NDArray[np.int64],
    pend_k: NDArray[np.int64],
    pend_p: NDArray[np.float64],
) -> tuple[int, int, int]:
    """Fuse ``q_p[:n]`` into voxels ``q_keys[:n]`` (a voxel may repeat: updates apply in list order).

    Voxels found in the sorted run are updated in place; the others go to the hash. When the hash has no room
    for all of them (load 1/2), none goes in: they are left in ``pend_*`` (in order) and their count returned,
    for the caller to merge the hash into the run and apply them then. This is exact: a voxel's updates are
    either all applied now or all later, in order. Returns (updates, new voxels, pending).
    """
    hint = 0
    updates = 0
    n_pend = 0
    for m in range(n):
        q = q_keys[m]
        if use_bounds and not _in_bounds(q, ib):
            continue
        updates += 1
        # Fast path: the next voxel of a column run (a cone's voxels come in ascending k).
        if hint + 1 < run_keys.size and run_keys[hint + 1] == q:
            pos = hint + 1
        else:
            pos = _find(run_keys, columns, grid, q, hint)
        if pos >= 0:
            run_vals[pos] = fuse(method, run_vals[pos], True, q_p[m], a, lo, hi)
            hint = pos
        else:
            pend_k[n_pend] = q
            pend_p[n_pend] = q_p[m]
            n_pend += 1
    if h_state[0] + n_pend > h_keys.size // 2:
        return updates, 0, n_pend
    mask = h_keys.size - 1
    shift = h_state[1]
    new = 0
    for m in range(n_pend):
        q = pend_k[m]
        s = _hash_slot(q, shift, mask)
        while h_keys[s] != EMPTY and h_keys[s] != q:
            s = (s + 1) & mask
        if h_keys[s] == q:
            h_vals[s] = fuse(method, h_vals[s], True, pend_p[m], a, lo, hi)
        else:
            h_keys[s] = q
            h_vals[s] = fuse(method, 0.0, False, pend_p[m], a, lo, hi)
            h_state[0] += 1
            new += 1
    return updates, new, 0


@nb.njit(cache=True)
def _insert_batch(
    kind_cone: bool,
    origins: NDArray[np.float64],
    dirs: NDArray[np.float64],
    readings: NDArray[np.float64],
    tols: NDArray[np.float64],
    start: int,
    beta: float,
    max_range: float,
    max_occ: float,
    mode: int,
    binary: bool,
    bounded: bool,
    res: float,
    run_keys: NDArray[np.int64],
    run_vals: NDArray[np.float32],
    columns: NDArray[np.int64],
    grid: NDArray[np.int64],
    h_keys: NDArray[np.int64],
    h_vals: NDArray[np.float32],
    h_state: NDArray[np.int64],
    method: int,
    a: float,
    lo: float,
    hi: float,
    use_bounds: bool,
    ib: NDArray[np.int64],
    keys: NDArray[np.int64],
    p: NDArray[np.float64],
    region: NDArray[np.int8],
    tk: NDArray[np.int64],
    tp: NDArray[np.float64],
    pend_k: NDArray[np.int64],
    pend_p: NDArray[np.float64],
    line_group: int,
) -> tuple[int, int, int, int, int]:
    """Insert readings ``start..`` in order until done, a group needs more scratch, or the hash is full.

    Returns (next reading index, voxel updates, new voxels, scratch size needed or 0, pending voxels): with
    pending voxels the group before the returned index was applied except those, left in ``pend_*`` (see
    :func:`_apply`), which the caller applies after merging the hash.
    """
    updates = 0
    new = 0
    group_max = 1 if kind_cone else line_group
    i = start
    while i < readings.size:
        # A group of readings: one cone, or up to LINE_GROUP lines whose voxels are sorted together.
        g = 0
        off = 0
        while g < group_max and i + g < readings.size:
            r = i + g
            if kind_cone:
                n = cone_kernel(
                    origins[r], dirs[r], beta, readings[r], tols[r], max_range, max_occ, binary, bounded, res,
                    keys[off:], p[off:], region[off:],
                )  # fmt: skip
            else:
                n = line_kernel(
                    origins[r], dirs[r], readings[r], tols[r], max_range, max_occ, mode, binary, bounded, res,
                    keys[off:], p[off:], region[off:],
                )  # fmt: skip
            if n < 0:
                if g == 0:
                    return i, updates, new, off - n, 0
                break
            off += n
            g += 1
        qk, qp = keys, p
        if g > 1 and _sort_group(keys, p, off, tk, tp):
            qk, qp = tk, tp
        u, w, pending = _apply(
            run_keys, run_vals, columns, grid, h_keys, h_vals, h_state, qk, qp, off, method, a, lo, hi, use_bounds,
            ib, pend_k, pend_p,
        )  # fmt: skip
        updates += u
        new += w
        i += g
        if pending:
            return i, updates, new, 0, pending
    return readings.size, updates, new, 0, 0


@nb.njit(cache=True)
def _radix_order(keys: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """Stable sorting permutation of ``keys[:n]``, or an empty array if their span is too wide for it.

    Voxels of one group of readings, or of one map, span a bounded box, so their (i, j, k) offsets from the
    minimum fit in a compact code, sorted by a least-significant-digit radix sort (11-bit digits): a few linear
    passes instead of a comparison sort.
    """
    lo = np.full(3, 1 << 30, np.int64)
    hi = np.full(3, -(1 << 30), np.int64)
    for m in range(n):
        q = keys[m]
        for a, shift in ((0, 2 * BITS), (1, BITS), (2, 0)):
            v = (q >> shift) & MASK
            if v < lo[a]:
                lo[a] = v
            if v > hi[a]:
                hi[a] = v
    bits = np.empty(3, np.int64)
    for a in range(3):
        span = hi[a] - lo[a] + 1
        b = 0
        while (1 << b) < span:
            b += 1
        bits[a] = b
    total = bits[0] + bits[1] + bits[2]
    if n == 0 or total > 44:
        return np.empty(0, np.int64)
    code = np.empty(n, np.int64)
    for m in range(n):
        q = keys[m]
        ci = ((q >> (2 * BITS)) & MASK) - lo[0]
        cj = ((q >> BITS) & MASK) - lo[1]
        ck = (q & MASK) - lo[2]
        code[m] = (ci << (bits[1] + bits[2])) | (cj << bits[2]) | ck
    idx = np.arange(n)
    tmp_idx = np.empty(n, np.int64)
    tmp_code = np.empty(n, np.int64)
    count = np.empty(2049, np.int64)
    shift = 0
    while shift < total:
        count[:] = 0
        for m in range(n):
            count[((code[m] >> shift) & 2047) + 1] += 1
        for d in range(2048):
            count[d + 1] += count[d]
        for m in range(n):
            d = (code[m] >> shift) & 2047
            pos = count[d]
            count[d] = pos + 1
            tmp_code[pos] = code[m]
            tmp_idx[pos] = idx[m]
        code, tmp_code = tmp_code, code
        idx, tmp_idx = tmp_idx, idx
        shift += 11
    return idx


@nb.njit(cache=True)
def _sort_group(
    keys: NDArray[np.int64], p: NDArray[np.float64], n: int, out_k: NDArray[np.int64], out_p: NDArray[np.float64]
) -> bool:
    """Stable sort of ``keys[:n]`` (with ``p``) into ``out_*``; False (nothing written) if the span is too wide.

    Stability keeps the readings' order for a voxel that several of them touch, so the fused values equal
    sequential insertion.
    """
    idx = _radix_order(keys, n)
    if idx.size == 0:
        return False
    for m in range(n):
        out_k[m] = keys[idx[m]]
        out_p[m] = p[idx[m]]
    return True


@nb.njit(cache=True)
def _build_columns(run_keys: NDArray[np.int64], grid: NDArray[np.int64]) -> NDArray[np.int64]:
    """Start of every (i, j) column of the grid ``(i0, j0, nx, ny)`` in the sorted run (nx*ny + 1,)."""
    i0, j0, ny = grid[0], grid[1], grid[3]
    ncells = grid[2] * ny
    starts = np.empty(ncells + 1, np.int64)
    cur = 0
    for m in range(run_keys.size):
        q = run_keys[m]
        c = (((q >> (2 * BITS)) & MASK) - OFFSET - i0) * ny + (((q >> BITS) & MASK) - OFFSET - j0)
        while cur <= c:
            starts[cur] = m
            cur += 1
    while cur <= ncells:
        starts[cur] = run_keys.size
        cur += 1
    return starts


@nb.njit(cache=True)
def _merge(
    a_keys: NDArray[np.int64], a_vals: NDArray[np.float32], b_keys: NDArray[np.int64], b_vals: NDArray[np.float32]
) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """Merge a sorted run ``a`` with a smaller sorted run ``b`` of other keys.

    Each key of b finds its place in a by galloping from the previous one, and the stretch of a before it is
    block-copied: about one comparison per key of b, and memory-speed copies for a.
    """
    n = a_keys.size + b_keys.size
    keys = np.empty(n, np.int64)
    vals = np.empty(n, np.float32)
    i = 0
    m = 0
    for j in range(b_keys.size):
        p = _gallop(a_keys, b_keys[j], i)
        length = p - i
        if length:
            keys[m : m + length] = a_keys[i:p]
            vals[m : m + length] = a_vals[i:p]
            m += length
            i = p
        keys[m] = b_keys[j]
        vals[m] = b_vals[j]
        m += 1
    keys[m:] = a_keys[i:]
    vals[m:] = a_vals[i:]
    return keys, vals


# ---------------------------------------------------------------------------------------------------------

_SCRATCH = threading.local()
#: Voxels the per-thread scratch buffers hold at first (they grow for the largest cone asked for).
SCRATCH_VOXELS = 1 << 18


def _scratch(need: int = 0) -> tuple[NDArray[Any], ...]:
    """This thread's scratch buffers (keys, p, region, sorted keys, sorted p, pending keys, pending p).

    Shared by every map of the thread, so that a call with one reading allocates (and page-faults) nothing.
    """
    buf: tuple[NDArray[Any], ...] | None = getattr(_SCRATCH, "buffers", None)
    if buf is None or buf[0].size < need:
        n = max(SCRATCH_VOXELS, need, 0 if buf is None else 2 * buf[0].size)
        buf = (
            np.empty(n, np.int64), np.empty(n, np.float64), np.empty(n, np.int8), np.empty(n, np.int64),
            np.empty(n, np.float64), np.empty(n, np.int64), np.empty(n, np.float64),
        )  # fmt: skip
        _SCRATCH.buffers = buf
    return buf


def _check_poses(poses: NDArray[np.float64]) -> None:
    """Raise PoseError naming the first pose (n, 4, 4) that is not a finite rigid transform."""
    finite = np.all(np.isfinite(poses), axis=(1, 2))
    R = poses[:, :3, :3]
    err = np.max(np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)), axis=(1, 2))
    det = np.linalg.det(R) if len(R) else np.empty(0)
    last = np.all(np.abs(poses[:, 3] - (0.0, 0.0, 0.0, 1.0)) <= 1e-9, axis=1)
    bad = ~(finite & (err <= ROTATION_TOLERANCE) & (det > 0) & last)
    if np.any(bad):
        i = int(np.argmax(bad))
        if not finite[i]:
            why = "is not finite"
        elif not last[i]:
            why = "has a last row other than (0, 0, 0, 1)"
        else:
            why = f"has a rotation that is not orthonormal with det +1 (|R^T R - I| = {err[i]:.3g})"
        raise PoseError(f"sensor pose {i} {why}")


class VoxelMap:
    """A sparse 3D occupancy map on a cubic grid.

    Args:
        resolution_m: voxel edge in metres (project default 0.02; 1 mm to 1 m accepted).
        fusion: the method (``"dumb"``, ``"bayes"``, ``"logodds"``, a dict with ``name`` and parameters, or a
            :class:`~rescuemap.fusion.Fusion`).
        max_occupied: cap of Region I of the sensor model (0.98).
        bounded_model: use the bounded form of the sensor model (:func:`rescuemap.sensor_model.occupancy`).
        bounds_m: optional ``((xmin, ymin, zmin), (xmax, ymax, zmax))`` in world metres: only voxels whose centres
            lie inside are stored (a ray that leaves the bounds keeps its in-bounds part).
        metadata: free JSON-serialisable information saved with the map (robot positions, sensor, ...).
    """

    def __init__(
        self,
        resolution_m: float = 0.02,
        fusion: str | dict[str, object] | Fusion = "bayes",
        *,
        max_occupied: float = 0.98,
        bounded_model: bool = False,
        bounds_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        self.resolution_m = check_resolution(resolution_m)
        self.fusion = make_fusion(fusion)
        if not (0.0 < max_occupied <= 1.0):
            raise ConfigError(f"max_occupied must be within (0, 1], got {max_occupied!r}")
        self.max_occupied = float(max_occupied)
        self.bounded_model = bool(bounded_model)
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.bounds_m = bounds_m
        self._ib = np.array([-INDEX_LIMIT] * 3 + [INDEX_LIMIT - 1] * 3, dtype=np.int64)
        if bounds_m is not None:
            lo = np.asarray(bounds_m[0], dtype=np.float64)
            hi = np.asarray(bounds_m[1], dtype=np.float64)
            if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(lo < hi)):
                raise ConfigError(f"bounds_m must be two finite corners with min < max, got {bounds_m!r}")
            # Voxels whose centres lie inside the box.
            r = self.resolution_m
            indices_of(np.stack([lo, hi]), r)  # range check
            self._ib = np.concatenate([np.ceil(lo / r - 0.5), np.floor(hi / r - 0.5)]).astype(np.int64)
        self._keys = np.empty(0, np.int64)
        self._vals = np.empty(0, np.float32)
        self._grid = np.zeros(4, np.int64)
        self._columns = np.zeros(1, np.int64)
        self._jrange: tuple[int, int] | None = None  # j range of the run's keys (None: compute on next index)
        self._new_hash(MIN_HASH_CAPACITY)
        self.stats = InsertStats()

    # -- store management --------------------------------------------------------------------------------

    def _new_hash(self, capacity: int) -> None:
        cap = 1 << max(int(capacity - 1).bit_length(), 4)
        self._hkeys = np.full(cap, EMPTY, np.int64)
        self._hvals = np.zeros(cap, np.float32)
        # [count, shift of the multiplicative hash]
        self._hstate = np.array([0, 64 - (cap.bit_length() - 1)], np.int64)

    def _index_columns(self) -> None:
        """Rebuild the (i, j) column index of the sorted run, or drop it when it would be too large."""
        n = self._keys.size
        self._grid = np.zeros(4, np.int64)
        self._columns = np.zeros(1, np.int64)
        if n < 1024:
            return
        # Keys sort by i first: the i range comes from the two ends; the j range is kept up to date by _compact.
        i0 = int(unpack_keys(self._keys[:1])[0, 0])
        i1 = int(unpack_keys(self._keys[-1:])[0, 0])
        if self._jrange is None:
            j = (self._keys >> BITS) & MASK
            self._jrange = (int(j.min()) - OFFSET, int(j.max()) - OFFSET)
        j0, j1 = self._jrange
        cells = (i1 - i0 + 1) * (j1 - j0 + 1)
        if cells > max(n // COLUMN_INDEX_RATIO, 1):
            return
        self._grid = np.array([i0, j0, i1 - i0 + 1, j1 - j0 + 1], np.int64)
        self._columns = _build_columns(self._keys, self._grid)

    def _compact(self, need: int = 0) -> None:
        """Merge the hash into the sorted run; size the new hash for ``need`` more voxels."""
        if self._hstate[0]:
            used = self._hkeys != EMPTY
            hk = self._hkeys[used]
            hv = self._hvals[used]
            order = _radix_order(hk, hk.size)
            if order.size != hk.size:
                order = np.argsort(hk)
            if self._keys.size and self._jrange is not None:
                j = (hk >> BITS) & MASK
                self._jrange = (
                    min(self._jrange[0], int(j.min()) - OFFSET),
                    max(self._jrange[1], int(j.max()) - OFFSET),
                )
            else:
                self._jrange = None
            self._keys, self._vals = _merge(self._keys, self._vals, hk[order], hv[order])
            self._index_columns()
        # A power of two between a twelfth and a sixth of the run (but room for ``need`` at half load).
        target = max(MIN_HASH_CAPACITY, self._keys.size // 6)
        cap = max(1 << (target.bit_length() - 1), 2 * need + 2)
        if cap > self._hkeys.size or self._hkeys.size > 2 * cap:
            self._new_hash(cap)
        elif self._hstate[0]:
            self._hkeys.fill(EMPTY)
            self._hstate[0] = 0

    # -- insertion ---------------------------------------------------------------------------------------

    def insert_reading(
        self, spec: SensorSpec, sensor2world: ArrayLike, distance_m: float, *, strict: bool = False
    ) -> InsertStats:
        """Fuse one reading of ``spec`` taken from pose ``sensor2world`` (4, 4), distance in metres."""
        return self.insert_readings(spec, np.asarray(sensor2world)[None], [distance_m], strict=strict)

    def insert_readings(
        self,
        spec: SensorSpec,
        sensor2world: ArrayLike,
        distances_m: ArrayLike,
        *,
        strict: bool = False,
    ) -> InsertStats:
        """Fuse readings in order: ``sensor2world`` (n, 4, 4) poses in world, ``distances_m`` (n,) metres.

        Readings are classified by REP 117 (:func:`~rescuemap.sensors.classify_readings`): NaN, -Inf and
        out-of-range values change nothing and are counted; +Inf and the max range carve free space only. With
        ``strict`` any such reading raises :class:`ReadingError` instead, before the map is touched. A bad pose
        raises :class:`PoseError`, also before the map is touched.
        """
        poses = np.asarray(sensor2world, dtype=np.float64)
        dist = np.asarray(distances_m, dtype=np.float64).reshape(-1)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or poses.shape[0] != dist.size:
            raise ConfigError(f"need (n, 4, 4) poses for n readings; got poses {poses.shape} for {dist.size} readings")
        _check_poses(poses)
        status = classify_readings(dist, spec)
        stats = InsertStats(readings=int(dist.size))
        for s in ReadingStatus:
            stats.by_status[s.name.lower()] = int(np.count_nonzero(status == s))
        use = (status == ReadingStatus.VALID) | (status == ReadingStatus.NO_RETURN)
        if strict and not np.all(use):
            i = int(np.argmin(use))
            raise ReadingError(
                f"{spec.name} reading {i} = {float(dist[i])} m is {ReadingStatus(int(status[i])).name.lower()} "
                f"(valid: {spec.min_range_m} <= d < {spec.max_range_m}, or +inf/max for no return)"
            )
        origins = np.ascontiguousarray(poses[use, :3, 3])
        axes = poses[use, :3, 0]
        dirs = np.ascontiguousarray(axes / np.linalg.norm(axes, axis=1, keepdims=True))
        lim = (INDEX_LIMIT - 1) * self.resolution_m - spec.max_range_m
        if origins.size and not np.all(np.abs(origins) < lim):
            raise PoseError(f"a sensor origin lies outside the addressable grid (|x|, |y|, |z| < {lim:.0f} m)")
        readings = np.where(status[use] == ReadingStatus.NO_RETURN, np.inf, dist[use])
        binary = self.fusion.binary
        res = self.resolution_m
        finite = np.where(np.isinf(readings), 0.0, readings)
        err = np.zeros_like(readings) if binary else spec.max_error_m * finite / spec.max_range_m
        tols = np.ascontiguousarray(err + (0.5 * res if spec.kind == "cone" else 0.0))
        a, lo, hi = self.fusion.params
        use_bounds = self.bounds_m is not None
        i = 0
        while i < readings.size:
            b_keys, b_p, b_region, b_tk, b_tp, b_pk, b_pp = _scratch()
            i, updates, new, need_scratch, pending = _insert_batch(
                spec.kind == "cone", origins, dirs, readings, tols, i, spec.half_angle_rad, spec.max_range_m,
                self.max_occupied, angular_mode(spec), binary, self.bounded_model, res, self._keys, self._vals,
                self._columns, self._grid, self._hkeys, self._hvals, self._hstate, self.fusion.code, a, lo, hi,
                use_bounds, self._ib, b_keys, b_p, b_region, b_tk, b_tp, b_pk, b_pp, LINE_GROUP,
            )  # fmt: skip
            stats.voxel_updates += updates
            stats.new_voxels += new
            if pending:
                stats.new_voxels += self._apply_pending(b_pk, b_pp, pending)
            if need_scratch:
                _scratch(need_scratch)
        self.stats.add(stats)
        return stats

    def _apply_pending(self, pend_k: NDArray[np.int64], pend_p: NDArray[np.float64], n: int) -> int:
        """Merge the hash into the run, then apply the ``n`` pending updates; returns the new voxels."""
        self._compact(n)
        a, lo, hi = self.fusion.params
        _, new, left = _apply(
            self._keys, self._vals, self._columns, self._grid, self._hkeys, self._hvals, self._hstate, pend_k, pend_p,
            n, self.fusion.code, a, lo, hi, False, self._ib, np.empty(n, np.int64), np.empty(n, np.float64),
        )  # fmt: skip
        if left:  # pragma: no cover - _compact(n) leaves room for n
            raise AssertionError("the map store lost updates")
        return int(new)

    def update_voxels(self, keys: ArrayLike, p_occupied: ArrayLike) -> InsertStats:
        """Fuse P(occupied) ``p_occupied`` (n,) into voxels ``keys`` (n,) int64, each key at most once."""
        k = np.ascontiguousarray(keys, dtype=np.int64).reshape(-1)
        p = np.ascontiguousarray(p_occupied, dtype=np.float64).reshape(-1)
        if k.shape != p.shape:
            raise ConfigError(f"keys {k.shape} and probabilities {p.shape} differ in length")
        if not (np.all(p >= 0.0) and np.all(p <= 1.0)):
            raise ConfigError("probabilities must lie in [0, 1]")
        if np.unique(k).size != k.size:
            raise ConfigError("a voxel may be updated at most once per call")
        a, lo, hi = self.fusion.params
        pend_k = np.empty(k.size, np.int64)
        pend_p = np.empty(k.size, np.float64)
        updates, new, pending = _apply(
            self._keys, self._vals, self._columns, self._grid, self._hkeys, self._hvals, self._hstate, k, p, k.size,
            self.fusion.code, a, lo, hi, self.bounds_m is not None, self._ib, pend_k, pend_p,
        )  # fmt: skip
        if pending:
            new += self._apply_pending(pend_k, pend_p, pending)
        stats = InsertStats(voxel_updates=updates, new_voxels=new)
        self.stats.add(stats)
        return stats

    # -- queries -----------------------------------------------------------------------------------------

    def __len__(self) -> int:
        return int(self._keys.size + self._hstate[0])

    @property
    def method(self) -> str:
        """Name of the fusion method."""
        return self.fusion.name

    @property
    def keys(self) -> NDArray[np.int64]:
        """Packed voxel keys (n,), ascending (read-only)."""
        self._compact()
        out = self._keys.view()
        out.flags.writeable = False
        return out

    @property
    def values(self) -> NDArray[np.float32]:
        """Stored values (n,) float32 beside :attr:`keys` (probability or log-odds, by method; read-only)."""
        self._compact()
        out = self._vals.view()
        out.flags.writeable = False
        return out

    def indices(self) -> NDArray[np.int64]:
        """Voxel indices (n, 3) of every voxel, in key order."""
        return unpack_keys(self.keys)

    def centers(self) -> NDArray[np.float64]:
        """Voxel centres (n, 3), metres in ``world``, in key order."""
        return centers_of(self.indices(), self.resolution_m)

    def probabilities(self) -> NDArray[np.float64]:
        """P(occupied) (n,) of every voxel, in key order."""
        return self.fusion.to_probability(self.values)

    def probability_at(self, points: ArrayLike) -> NDArray[np.float64]:
        """P(occupied) (n,) at points (n, 3) metres in ``world``; NaN where the map knows nothing."""
        keys = pack_keys(indices_of(points, self.resolution_m))
        run = self.keys
        pos = np.searchsorted(run, keys)
        pos_c = np.minimum(pos, max(run.size - 1, 0))
        found = (pos < run.size) & (run[pos_c] == keys) if run.size else np.zeros(keys.size, bool)
        out = np.full(keys.size, np.nan)
        out[found] = self.fusion.to_probability(self._vals[pos_c[found]])
        return out

    def query_box(self, lo_m: ArrayLike, hi_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Centres (m, 3) and P(occupied) (m,) of the voxels whose centres lie in the box [lo_m, hi_m] (world)."""
        lo = np.asarray(lo_m, dtype=np.float64)
        hi = np.asarray(hi_m, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo <= hi):
            raise ConfigError(f"box corners must be (3,) with lo <= hi, got {lo.tolist()} and {hi.tolist()}")
        c = self.centers()
        inside = np.all((c >= lo) & (c <= hi), axis=1)
        return c[inside], self.probabilities()[inside]

    def query_probability(
        self, p_min: float = 0.5, p_max: float = 1.0, *, exclusive_min: bool = True
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Centres (m, 3) and P (m,) of voxels with ``p_min < P <= p_max`` (``p_min <= P`` if not exclusive)."""
        p = self.probabilities()
        sel = ((p > p_min) if exclusive_min else (p >= p_min)) & (p <= p_max)
        return self.centers()[sel], p[sel]

    def occupied(self, threshold: float = 0.5) -> NDArray[np.float64]:
        """Centres (m, 3) of the voxels with P(occupied) above ``threshold``."""
        return self.query_probability(threshold, 1.0)[0]

    @property
    def nbytes(self) -> int:
        """Bytes held by the store's arrays (the sorted run and the hash)."""
        return int(
            self._keys.nbytes + self._vals.nbytes + self._hkeys.nbytes + self._hvals.nbytes + self._columns.nbytes
        )

    def copy(self) -> VoxelMap:
        """A deep copy."""
        other = VoxelMap(
            self.resolution_m, self.fusion, max_occupied=self.max_occupied, bounded_model=self.bounded_model,
            bounds_m=self.bounds_m,
            metadata=json.loads(json.dumps(self.metadata)),
        )  # fmt: skip
        other._keys = self.keys.copy()
        other._vals = self.values.copy()
        other._index_columns()
        other.stats.add(self.stats)
        return other

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, VoxelMap):
            return NotImplemented
        return (
            self.resolution_m == other.resolution_m
            and self.fusion == other.fusion
            and self.max_occupied == other.max_occupied
            and self.bounded_model == other.bounded_model
            and np.array_equal(self.keys, other.keys)
            and np.array_equal(self.values, other.values)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"VoxelMap({len(self)} voxels, {self.resolution_m} m, {self.method})"

    # -- files -------------------------------------------------------------------------------------------

    def header(self) -> dict[str, Any]:
        """The JSON header written in map files (without the checksum)."""
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "resolution_m": self.resolution_m,
            "method": self.method,
            "fusion": self.fusion.to_dict(),
            "max_occupied": self.max_occupied,
            "bounded_model": self.bounded_model,
            "bounds_m": [list(self.bounds_m[0]), list(self.bounds_m[1])] if self.bounds_m else None,
            "count": len(self),
            "metadata": self.metadata,
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the map to ``path`` (``.npz``) atomically; the map in memory is unchanged. Returns the path."""
        keys = np.ascontiguousarray(self.keys)
        vals = np.ascontiguousarray(self.values)
        header = self.header()
        header["sha256"] = _checksum(keys, vals)
        blob = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8)
        target = Path(path)
        # Sorted keys differ by small steps: stored as differences they deflate about a hundredfold, so a fast
        # compression level suffices (the file stays a plain .npz for numpy).
        deltas = np.diff(keys, prepend=np.int64(0))
        with (
            atomic_path(target, suffix=".npz") as tmp,
            zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf,
        ):
            for name, arr in (("header", blob), ("keys_delta", deltas), ("values", vals)):
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.ascontiguousarray(arr), allow_pickle=False)
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> VoxelMap:
        """Read a map file; raises :class:`MapFormatError` naming the file if it is not a valid map."""
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                names = set(z.files)
                key_member = "keys_delta" if "keys_delta" in names else "keys"
                missing = {"header", key_member, "values"} - names
                if missing:
                    raise MapFormatError(f"{p}: not a rescuemap map file (missing {', '.join(sorted(missing))})")
                header = json.loads(bytes(z["header"]).decode("utf-8"))
                keys = z[key_member]
                vals = z["values"]
            if key_member == "keys_delta" and keys.dtype == np.int64:
                keys = np.cumsum(keys)
        except MapFormatError:
            raise
        except FileNotFoundError as err:
            raise MapFormatError(f"{p}: no such map file") from err
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, UnicodeDecodeError) as err:
            raise MapFormatError(f"{p}: truncated or corrupt map file ({type(err).__name__}: {err})") from err
        if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
            raise MapFormatError(f"{p}: not a rescuemap map file (format {header.get('format')!r})")
        if header.get("version") not in READABLE_VERSIONS:
            raise MapFormatError(f"{p}: map format version {header.get('version')!r} is not one of {READABLE_VERSIONS}")
        if keys.dtype != np.int64 or vals.dtype != np.float32 or keys.ndim != 1 or keys.shape != vals.shape:
            raise MapFormatError(f"{p}: arrays have wrong types or lengths ({keys.dtype}{keys.shape}, "
                                 f"{vals.dtype}{vals.shape})")  # fmt: skip
        if header.get("count") != keys.size:
            raise MapFormatError(f"{p}: header says {header.get('count')} voxels, file holds {keys.size}")
        if header.get("sha256") != _checksum(keys, vals):
            raise MapFormatError(f"{p}: checksum mismatch (the file is corrupt)")
        if keys.size > 1 and not np.all(np.diff(keys) > 0):
            raise MapFormatError(f"{p}: voxel keys are not strictly ascending")
        try:
            bounds = header.get("bounds_m")
            m = cls(
                header["resolution_m"], header["fusion"], max_occupied=header.get("max_occupied", 0.98),
                bounded_model=bool(header.get("bounded_model", False)),
                bounds_m=(tuple(bounds[0]), tuple(bounds[1])) if bounds else None,
                metadata=header.get("metadata") or {},
            )  # fmt: skip
        except (ConfigError, KeyError, TypeError, IndexError) as err:
            raise MapFormatError(f"{p}: bad header ({err})") from err
        m._keys = np.ascontiguousarray(keys)
        m._vals = np.ascontiguousarray(vals)
        m._index_columns()
        m._compact()
        return m


def _checksum(keys: NDArray[np.int64], vals: NDArray[np.float32]) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(keys, dtype="<i8").tobytes())
    h.update(np.ascontiguousarray(vals, dtype="<f4").tobytes())
    return h.hexdigest()


def bytes_per_voxel(m: VoxelMap) -> float:
    """The store's array bytes per voxel (an accounting figure; benchmarks measure resident memory)."""
    return m.nbytes / max(len(m), 1) if len(m) else math.nan
