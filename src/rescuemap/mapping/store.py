"""The voxel store behind :class:`~rescuemap.mapping.voxelmap.VoxelMap`: sparse bricks of 8 x 8 x 8 voxels.

The thesis keeps its voxels in one ordered list searched by binary search (3.6.3). That order survives here,
inside each brick; the bricks themselves are found by hashing, so that a ray or a cone, whose voxels are
neighbours, touches a few bricks and finds each next voxel in memory it has just read:

* a **brick** is the 512 voxels ``(i, j, k)`` sharing ``(i >> 3, j >> 3, k >> 3)``; its key is a voxel key
  (:mod:`rescuemap.geometry.grid`) with the low 3 bits of each index cleared, its voxel's *local index* is
  ``(i & 7) << 6 | (j & 7) << 3 | (k & 7)``;
* an **open-addressing hash** (linear probing, load <= 1/2) maps brick keys to brick numbers;
* per brick, a **512-bit occupancy mask** (8 words, word ``i & 7``) and the running count of set bits before
  each word: a voxel's rank among its brick's voxels is one population count;
* the **values** (float32) of a brick sit in ascending local index in one segment of a shared pool, so a
  voxel's value is at ``start + rank``: no key is stored per voxel. A segment has room for 4, 8, 12, 16, 24,
  32, 48, ... 192 values; a full one moves to a segment of the next size, and the one it leaves goes on the
  free list of its size (linked through the pool), where the next brick needing that size takes it. The pool
  is compacted only when a quarter of it is still left behind;
* a brick past :data:`DENSE_FROM` (192) voxels is **dense**: a segment of 512 values, each at its local index
  (no rank, and a new voxel moves nothing). A brick that far full is one rays keep crossing (near a sensor);
  turning it dense at 192 rather than 384 voxels made building faster (the README's numbers) for 0.4-0.9 bytes
  more a voxel.

New voxels of one brick that come in ascending local index (a cone's voxels, listed brick by brick; a ray's
stretch through a brick) are merged into its segment in one pass from the back.

Memory is the value (4 bytes), the segments' spare room and the bricks' 104 bytes of bookkeeping shared by
their voxels: 6-9 bytes per voxel for maps of rays and cones (the bench measures resident memory).

Voxel order: keys sort by i, then j, then k; within one brick that is ascending local index, so the ordered
list of the whole map is read out brick by brick without sorting voxels (:func:`sorted_items`), and an ordered
list is read in by appending (:meth:`VoxelStore.from_sorted`).

Every kernel that adds voxels stops *before* the voxel it has no room for and says which array must grow
(``NEED_*``); the caller grows it and calls again from there, so an update is applied exactly once.

A map inserted by N threads keeps its bricks in N such stores (:class:`ShardedStore`): each brick lives in the
one :func:`owner` names (bits of its Fibonacci hash), each thread fills its own store, and look-ups and listings
go to the owner (:func:`shard_of`, :func:`brick_of`, :func:`value_in`: one look-up serves the point queries and
the ray casts).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import types
from numba.core import cgutils as _cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from rescuemap._jitcache import kernel
from rescuemap.geometry.grid import BITS, BRICK_BITS, MASK, OFFSET, outside_grid
from rescuemap.mapping._memory import fix_mmap_threshold
from rescuemap.mapping.fusion import BAYES, DUMB, LOGODDS, fuse

__all__ = ["BRICK_EDGE", "BrickBatch", "ShardedStore", "VoxelStore"]

#: Voxels per brick edge (the kernels below are written for 8: masks of 8 words of 64 bits).
BRICK_EDGE = 1 << BRICK_BITS
assert BRICK_EDGE == 8
_LOW = (7 << (2 * BITS)) | (7 << BITS) | 7
#: Clears the in-brick bits of a key (a Python int that numba folds in as a constant).
_BRICK = ~_LOW
#: The same, public: a voxel key ``& BRICK_MASK`` is its brick's key.
BRICK_MASK = _BRICK
EMPTY = -1
MIN_SEGMENT = 4
MAX_SEGMENT = 512
#: A brick of more voxels than this is dense (MAX_SEGMENT values at their local indices).
DENSE_FROM = 192
#: Segment size classes: 4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512 (those above DENSE_FROM but
#: 512 unused, kept so that the classes do not depend on it).
N_SIZES = 14
#: Pools longer than this (values) are compacted as soon as a quarter of them is left-behind segments.
COMPACT_FROM = 1 << 14
#: A full pool is copied into one this many times its size (:meth:`VoxelStore.grow`).
POOL_GROWTH = 4
# Fibonacci hashing: the golden-ratio multiplier as a wrapping int64 (0x9E3779B97F4A7C15 - 2**64).
_HASH_MULT = 0x9E3779B97F4A7C15 - (1 << 64)

# Kernel outcomes: done, or the array that must grow before the kernel can go on.
OK = 0
NEED_HASH = 1
NEED_BRICKS = 2
NEED_POOL = 3

# Slots of the state array.
S_BRICKS = 0
S_VOXELS = 1
S_END = 2
S_GARBAGE = 3
S_SHIFT = 4

#: (hk, hv, bkey, bm, bpre, bstart, bcount, bsize, vals, links, free, state), as the kernels take them.
StoreArrays = tuple[
    NDArray[np.int64], NDArray[np.int32], NDArray[np.int64], NDArray[np.int64], NDArray[np.int16],
    NDArray[np.int64], NDArray[np.int32], NDArray[np.int32], NDArray[np.float32], NDArray[np.int64],
    NDArray[np.int64], NDArray[np.int64],
]  # fmt: skip


def _ctpop(typingctx: Any, x: Any) -> Any:
    """Set bits of an integer: LLVM's ctpop, one instruction where the CPU has it."""
    if not isinstance(x, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.ctpop(args[0])

    return x(x), codegen


_popcount = cast(Callable[[int], int], intrinsic(_ctpop))


@kernel(inline="always")
def _slot(bk: int, shift: int, mask: int) -> int:
    return ((bk * _HASH_MULT) >> shift) & mask


@kernel(inline="always")
def owner(bk: int, shards: int) -> int:
    """The shard (0 to ``shards - 1``) that holds brick ``bk`` (a brick key): bits of its Fibonacci hash other
    than those that pick its hash slot, so that neighbouring bricks spread evenly over the shards."""
    return (((bk * _HASH_MULT) >> 24) & 0x7FFFFFFF) % shards


@kernel
def owners(keys: NDArray[np.int64], shards: int, out: NDArray[np.int64]) -> None:
    """The shard of every voxel key (n,) into ``out`` (n,)."""
    for m in range(keys.size):
        out[m] = owner(keys[m] & _BRICK, shards)


@kernel(inline="always")
def _local(q: int) -> int:
    return (((q >> (2 * BITS)) & 7) << 6) | (((q >> BITS) & 7) << 3) | (q & 7)


@kernel(inline="always")
def _next_size(c: int) -> int:
    """The segment size after ``c``: steps of 4 up to 16, then alternately x1.5 and x4/3 (24, 32, 48, ...), and
    the dense size after DENSE_FROM."""
    if c < 16:
        return c + 4
    if c >= DENSE_FROM:
        return MAX_SEGMENT
    if c & (c - 1) == 0:
        return min(c + (c >> 1), MAX_SEGMENT)
    return min(c + c // 3, MAX_SEGMENT)


@kernel(inline="always")
def _size_for(n: int) -> int:
    c = MIN_SEGMENT
    while c < n:
        c = _next_size(c)
    return c


@kernel(inline="always")
def _size_class(size: int) -> int:
    """Index of a segment size among 4, 8, 12, 16, 24, 32, 48, ... 512 (0 to N_SIZES - 1)."""
    if size <= 16:
        return size // 4 - 1
    p = 0
    while (2 << p) <= size:
        p += 1
    # size is 2**p or 1.5 * 2**p
    return 2 * (p - 4) + (3 if size == 1 << p else 4)


@kernel(inline="always")
def _alloc(size: int, vals: NDArray[np.float32], links: NDArray[np.int64], free: NDArray[np.int64],
           state: NDArray[np.int64]) -> int:  # fmt: skip
    """Start of a free segment of ``size`` values: a left-behind one of that size, else the pool's end; -1 if
    the pool is full."""
    c = _size_class(size)
    start = int(free[c])
    if start >= 0:
        free[c] = links[start >> 1]
        state[S_GARBAGE] -= size
        return start
    start = int(state[S_END])
    if start + size > vals.size:
        return -1
    state[S_END] = start + size
    return start


@kernel(inline="always")
def _release(start: int, size: int, links: NDArray[np.int64], free: NDArray[np.int64],
             state: NDArray[np.int64]) -> None:  # fmt: skip
    # A left-behind segment holds the start of the next one of its size (segments start at multiples of 4
    # values, so the link is an aligned int64 of the pool seen as int64).
    c = _size_class(size)
    links[start >> 1] = free[c]
    free[c] = start
    state[S_GARBAGE] += size


@kernel(inline="always")
def in_bounds(key: int, ib: NDArray[np.int64]) -> bool:
    """Whether voxel ``key`` lies in the index box ``ib`` = (i0, j0, k0, i1, j1, k1), inclusive."""
    i = ((key >> (2 * BITS)) & MASK) - OFFSET
    j = ((key >> BITS) & MASK) - OFFSET
    k = (key & MASK) - OFFSET
    return bool(ib[0] <= i <= ib[3] and ib[1] <= j <= ib[4] and ib[2] <= k <= ib[5])


@kernel(inline="always")
def _find_brick(hk: NDArray[np.int64], hv: NDArray[np.int32], bk: int, shift: int) -> int:
    """The hash slot of brick key ``bk``: its slot, or the empty slot where it would go."""
    mask = hk.size - 1
    s = _slot(bk, shift, mask)
    while hk[s] != EMPTY and hk[s] != bk:
        s = (s + 1) & mask
    return s


@kernel(inline="always")
def _add_brick(st: StoreArrays, s: int, bk: int) -> int:
    """A new brick ``bk`` at empty hash slot ``s``: its number, or ``-NEED_*`` when an array is full."""
    hk, hv, bkey, bm, bpre, bstart, bcount, bsize, vals, links, free, state = st
    nb_ = state[S_BRICKS]
    if 2 * (nb_ + 1) > hk.size:
        return -NEED_HASH
    if nb_ >= bkey.size:
        return -NEED_BRICKS
    start = _alloc(MIN_SEGMENT, vals, links, free, state)
    if start < 0:
        return -NEED_POOL
    hk[s] = bk
    hv[s] = nb_
    bkey[nb_] = bk
    bm[nb_, :] = 0
    bpre[nb_, :] = 0
    bstart[nb_] = start
    bcount[nb_] = 0
    bsize[nb_] = MIN_SEGMENT
    state[S_BRICKS] = nb_ + 1
    return int(nb_)


@kernel(inline="always")
def _resize(st: StoreArrays, b: int, size: int) -> int:
    """Give brick ``b`` a segment of ``size`` values (in place at the pool's end, else a free or new one; the
    dense layout for MAX_SEGMENT). Returns OK, or NEED_POOL with nothing changed."""
    _hk, _hv, _bkey, bm, _bpre, bstart, bcount, bsize, vals, links, free, state = st
    start = bstart[b]
    c = bcount[b]
    end = state[S_END]
    if start + bsize[b] == end:
        # The last segment of the pool grows where it is.
        if start + size > vals.size:
            return NEED_POOL
        state[S_END] = start + size
        new_start = start
    else:
        if end > COMPACT_FROM and 4 * (state[S_GARBAGE] + bsize[b]) > end:
            return NEED_POOL
        new_start = _alloc(size, vals, links, free, state)
        if new_start < 0:
            return NEED_POOL
    if size == MAX_SEGMENT:
        # The brick turns dense: each value at its local index. From the top down, so that in place no value
        # is overwritten before it moves (a value's local index is at least its rank).
        j = start + c - 1
        for loc in range(MAX_SEGMENT - 1, -1, -1):
            if (bm[b, loc >> 6] >> (loc & 63)) & 1:
                vals[new_start + loc] = vals[j]
                j -= 1
    elif new_start != start:
        vals[new_start : new_start + c] = vals[start : start + c]
    if new_start != start:
        _release(start, bsize[b], links, free, state)
        bstart[b] = new_start
    bsize[b] = size
    return OK


@kernel(inline="always")
def _recount(bm: NDArray[np.int64], bpre: NDArray[np.int16], b: int) -> None:
    """Brick ``b``'s running counts of set bits before each of its mask's 8 words, after new voxels were set."""
    total = 0
    for w in range(8):
        bpre[b, w] = total
        total += _popcount(bm[b, w])


@kernel
def apply_updates(
    st: StoreArrays,
    q_keys: NDArray[np.int64],
    q_p: NDArray[np.float64],
    m0: int,
    n: int,
    method: int,
    a: float,
    lo: float,
    hi: float,
    use_bounds: bool,
    ib: NDArray[np.int64],
    shard: int,
    shards: int,
    counts: NDArray[np.int64],
) -> tuple[int, int]:
    """Fuse ``q_p[m0:n]`` into voxels ``q_keys[m0:n]`` in list order (a voxel may repeat).

    Voxels outside the index box ``ib`` are skipped when ``use_bounds``, and so are those of bricks that another
    shard holds (:func:`owner`: this store is shard ``shard`` of ``shards``). ``counts`` accumulates (updates,
    new voxels). Returns ``(n, OK)``, or ``(m, NEED_*)`` when voxel ``m`` needs room: nothing of ``m`` and after
    it has been applied.

    A dense brick's updates are taken at once, as long as the list stays in it (each value at its local index,
    the counts before each word redone once); a sparse brick's seen voxels one by one, its new ones in a run
    merged in one pass. An update that leaves its value :func:`_unchanged` is not written (nor its logarithm
    taken): a log-odds value at its bound pushed further that way, the same bits as
    :func:`~rescuemap.mapping.fusion.fuse` would store; the batch kernels skip the same updates.
    """
    hk, hv, _bkey, bm, bpre, bstart, bcount, bsize, vals, _links, _free, state = st
    shift = state[S_SHIFT]
    lo32, hi32, stick_lo, stick_hi = _sticks(method, lo, hi)
    # Counted here and added to ``counts`` on return: an array's element updated per voxel is a load and a store
    # the compiler cannot keep in a register (it might alias the store's arrays).
    last_bk = -1
    mine = True
    b = 0
    m = m0
    upd = 0
    new = 0
    while m < n:
        q = q_keys[m]
        if use_bounds and not in_bounds(q, ib):
            m += 1
            continue
        bk = q & _BRICK
        if bk != last_bk:
            mine = shards == 1 or owner(bk, shards) == shard
            if mine:
                s = _find_brick(hk, hv, bk, shift)
                b = hv[s] if hk[s] != EMPTY else _add_brick(st, s, bk)
                if b < 0:
                    counts[0] += upd
                    counts[1] += new
                    return m, -b
            last_bk = bk
        if not mine:
            m += 1
            continue
        if bsize[b] == MAX_SEGMENT:
            # A dense brick: the brick's updates from m on at once, each value at its local index; the counts
            # before each word redone once at the end.
            start = bstart[b]
            fresh = 0
            t = m
            while t < n:
                q2 = q_keys[t]
                if q2 & _BRICK != bk:
                    break
                t += 1
                if use_bounds and not in_bounds(q2, ib):
                    continue
                loc = _local(q2)
                w = loc >> 6
                bit = 1 << (loc & 63)
                word = bm[b, w]
                p = q_p[t - 1]
                if word & bit:
                    v = vals[start + loc]
                    if not _unchanged(method, v, p, lo32, hi32, stick_lo, stick_hi):
                        vals[start + loc] = fuse(method, v, True, p, a, lo, hi)
                else:
                    vals[start + loc] = fuse(method, 0.0, False, p, a, lo, hi)
                    bm[b, w] = word | bit
                    fresh += 1
                upd += 1
            if fresh:
                _recount(bm, bpre, b)
                bcount[b] += fresh
                state[S_VOXELS] += fresh
                new += fresh
            m = t
            continue
        # A sparse brick: a seen voxel's value at its rank.
        loc = _local(q)
        w = loc >> 6
        word = bm[b, w]
        if (word >> (loc & 63)) & 1:
            pos = bstart[b] + bpre[b, w] + _popcount(word & ((1 << (loc & 63)) - 1))
            v = vals[pos]
            p = q_p[m]
            if not _unchanged(method, v, p, lo32, hi32, stick_lo, stick_hi):
                vals[pos] = fuse(method, v, True, p, a, lo, hi)
            upd += 1
            m += 1
            continue
        # A new voxel starts a run: the updates from m on that stay in this brick in ascending local index (a
        # cone's column, a ray's stretch through the brick); its new voxels are merged in one pass.
        prev = loc
        e = m + 1
        fresh = 1
        while e < n:
            q2 = q_keys[e]
            loc2 = _local(q2)
            if q2 & _BRICK != bk or loc2 <= prev or (use_bounds and not in_bounds(q2, ib)):
                break
            fresh += 1 - ((bm[b, loc2 >> 6] >> (loc2 & 63)) & 1)
            prev = loc2
            e += 1
        if bcount[b] + fresh > bsize[b]:
            size = _size_for(bcount[b] + fresh)
            if _resize(st, b, size) != OK:
                counts[0] += upd
                counts[1] += new
                return m, NEED_POOL
            if size == MAX_SEGMENT:
                continue  # the run again, through the dense path
        # Merge from the back: old values above each update move up by the new voxels below them. (Written
        # here, not in a helper: as an inlined function it ran 18% slower.)
        start = bstart[b]
        c = bcount[b]
        w = start + c + fresh - 1
        j = start + c - 1
        for t in range(e - 1, m - 1, -1):
            loc = _local(q_keys[t])
            word = bm[b, loc >> 6]
            rank = start + bpre[b, loc >> 6] + _popcount(word & ((1 << (loc & 63)) - 1))
            seen = (word >> (loc & 63)) & 1
            while j >= rank + seen:
                vals[w] = vals[j]
                w -= 1
                j -= 1
            if seen:
                v = vals[j]
                p = q_p[t]
                if not _unchanged(method, v, p, lo32, hi32, stick_lo, stick_hi):
                    v = fuse(method, v, True, p, a, lo, hi)
                vals[w] = v
                j -= 1
            else:
                vals[w] = fuse(method, 0.0, False, q_p[t], a, lo, hi)
            w -= 1
        for t in range(m, e):
            loc = _local(q_keys[t])
            bm[b, loc >> 6] |= 1 << (loc & 63)
        _recount(bm, bpre, b)
        bcount[b] = c + fresh
        state[S_VOXELS] += fresh
        upd += e - m
        new += fresh
        m = e
    counts[0] += upd
    counts[1] += new
    return n, OK


# -- Grouped insertion: a batch's updates applied brick by brick ------------------------------------------------
#
# A beam's updates are handed to :func:`batch_add`, which stores each one's local index and P in the batch and
# each stretch of them through one brick (a *run*) with its brick. :func:`batch_apply` then sorts the updates by
# brick (a counting sort over the runs: stable, so each brick's updates stay in batch order) and takes brick
# after brick: its new voxels are known before any is written, so its segment grows and its values move once per
# batch (not once per run), and its updates are applied in batch order while its values are in cache. Every
# voxel still gets its updates in reading order, so the map is the one that one-by-one insertion gives.

#: Slots of a batch's state array (:class:`BrickBatch`).
B_FILL = 0  # updates held
B_RUNS = 1  # runs held
B_TOUCHED = 2  # bricks with updates (set by the sort)
B_DONE = 3  # bricks already applied (where batch_apply resumes)
B_LAST_BK = 4  # brick key of the last run (-1: none), so that a run may go on across beams
B_LAST_B = 5  # its brick number (-1: another shard's brick)
B_UPDATES = 6  # updates applied so far (accumulates over batches)
B_NEW = 7  # new voxels so far
B_FLUSHING = 8  # 1 while batch_apply has bricks left to apply
B_SORTED = 9  # 1 once the batch is sorted by brick
B_PEAK = 10  # the most updates it has held
#: Returned by :func:`batch_add` when the batch has no room for a beam's updates: apply it, then add again.
NEED_FLUSH = 5
#: Returned by :func:`batch_add` when the batch's counts (one per brick of the store) must grow with the store.
NEED_LINKS = 6

#: (loc, p, the same two in brick order, run_b, run_start, touched, touched's first sorted update, count per
#: brick, state, the look-ahead's runs (2, AHEAD + 1)), as the batch kernels take them.
BatchArrays = tuple[
    NDArray[np.int16], NDArray[np.float64], NDArray[np.int16], NDArray[np.float64], NDArray[np.int32],
    NDArray[np.int32], NDArray[np.int32], NDArray[np.int32], NDArray[np.int32], NDArray[np.int64],
    NDArray[np.int64],
]  # fmt: skip
#: The index of the state array in :data:`BatchArrays`.
BATCH_STATE = 9


def _ctlz(typingctx: Any, x: Any) -> Any:
    """Leading zero bits of an integer (LLVM's ctlz; the word must not be 0)."""
    if not isinstance(x, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.ctlz(args[0], context.get_constant(types.boolean, True))

    return x(x), codegen


_leading_zeros = cast(Callable[[int], int], intrinsic(_ctlz))
# numba's code-generation helpers are untyped: used untyped here, behind the batch tests.
cgutils: Any = _cgutils


def _prefetch_at(typingctx: Any, arr: Any, idx: Any) -> Any:
    """Prefetch the cache line of ``arr[idx]`` (a 1-d or C-contiguous array, flat index) for reading: LLVM's
    prefetch, a hint that never faults (an index past the end prefetches nothing useful, and nothing wrong)."""
    if not isinstance(arr, types.Array) or not isinstance(idx, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i64 = ir.IntType(64)
        item = builder.gep(builder.bitcast(ary.data, context.get_data_type(signature.args[0].dtype).as_pointer()),
                           [builder.sext(args[1], i64) if args[1].type != i64 else args[1]])  # fmt: skip
        i8p = builder.bitcast(item, ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p.type, i32, i32, i32]), "llvm.prefetch.p0"
        )
        builder.call(fn, [i8p, i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.void(arr, idx), codegen


_prefetch = cast(Callable[[Any, int], None], intrinsic(_prefetch_at))
#: Runs a batch looks ahead over (:func:`batch_add`): bricks looked up and prefetched before their updates.
AHEAD = 32
#: How many runs ahead :func:`batch_add` prefetches a dense brick's values.
PREFETCH_RUNS = 2


@kernel(inline="always")
def _sticks(method: int, lo: float, hi: float) -> tuple[float, float, bool, bool]:
    """The stored (float32) bounds of a clamping method's values and whether each one *sticks*: an update on its
    side (P <= 0.5 at the lower, >= 0.5 at the upper) leaves a value at it as it is, bit for bit
    (:func:`_unchanged`). ``fuse`` returns the float64 bound when the sum passes it, stored as its float32; a
    value already at that float32 adds a log-odds of the bound's sign, so it passes the bound as long as the
    float32 lies on the far side of the float64 (``f32(lo) <= lo``, ``f32(hi) >= hi``), as it does for every
    clamp the tests draw and the defaults (checked here, per call, for any other). A bound of 0 never sticks."""
    lo32 = float(np.float32(lo))
    hi32 = float(np.float32(hi))
    clamps = method in (BAYES, LOGODDS)
    # A bound of 0 (clamps at P = 0.5) does not stick: -0.0 == 0.0, and -0.0 + 0.0 is +0.0.
    return lo32, hi32, clamps and lo32 <= lo and lo32 != 0.0, clamps and hi32 >= hi and hi32 != 0.0


@kernel(inline="always")
def _unchanged(method: int, v: float, p: float, lo32: float, hi32: float, stick_lo: bool, stick_hi: bool) -> bool:
    """Whether fusing P ``p`` into a seen voxel of stored value ``v`` gives ``v`` again, bit for bit, so that the
    ``log`` and the store's write can be skipped (the result is the same as calling :func:`fuse`).

    Log-odds and Bayes: ``v`` at a bound that sticks (:func:`_sticks`) and ``p`` on its side: ``logit(p)`` is then
    <= 0 (>= 0 at the upper), since ``p / (1 - p)`` rounds to at most 1 for ``p <= 0.5``, and the sum is clamped
    back to the bound. The dumb mean: ``p == v`` (not -0.0 and +0.0), whose mean ``0.5 * (v + p)`` is ``v``
    exactly. Near a sensor
    most updates are of these (half of the single-origin cloud's: voxels every ray crosses sit at the lower
    clamp).
    """
    if method == DUMB:
        # -0.0 == 0.0, but 0.5 * (-0.0 + 0.0) is +0.0: a -0.0 value and a +0.0 P are no no-op.
        return v == p and math.copysign(1.0, v) >= math.copysign(1.0, p)
    return (stick_lo and v == lo32 and p <= 0.5) or (stick_hi and v == hi32 and p >= 0.5)


@kernel(inline="always")
def _prefetch_run(
    bsize: NDArray[np.int32], bstart: NDArray[np.int64], vals: NDArray[np.float32], q_keys: NDArray[np.int64],
    ahead: NDArray[np.int64], j: int,
) -> None:  # fmt: skip
    """Prefetch the values of look-ahead run ``j``'s voxels if its brick is dense (:func:`batch_add`)."""
    bb = ahead[1, j]
    if bb >= 0 and bsize[bb] == MAX_SEGMENT:
        s0 = bstart[bb]
        for u in range(ahead[0, j], ahead[0, j + 1]):
            _prefetch(vals, s0 + _local(q_keys[u]))


@kernel
def batch_add(
    st: StoreArrays,
    bt: BatchArrays,
    q_keys: NDArray[np.int64],
    q_p: NDArray[np.float64],
    m0: int,
    n: int,
    use_bounds: bool,
    ib: NDArray[np.int64],
    shard: int,
    shards: int,
    method: int,
    a: float,
    lo: float,
    hi: float,
) -> tuple[int, int]:
    """Add updates ``q_keys[m0:n]``/``q_p[m0:n]`` to the batch ``bt`` (those of this shard's bricks, inside
    ``ib`` when ``use_bounds``), making their bricks. Returns ``(n, OK)``; ``(m0, NEED_FLUSH)`` when the batch
    might not hold them (nothing added); ``(m, NEED_*)`` when voxel ``m``'s brick needs room in the store
    (updates before ``m`` added).

    The updates of a brick that is dense are fused at once (``method``, ``a``, ``lo``, ``hi`` as for
    :func:`~rescuemap.mapping.fusion.fuse`): only :func:`batch_apply` turns a brick dense, so such a brick was
    dense when the batch began and none of its updates wait in it; in order for each of its voxels all the same.

    Two passes over each stretch of :data:`AHEAD` runs (a run: the updates between two changes of brick): the
    first looks up (or makes, in the same order as one pass would) the runs' bricks and prefetches their
    bookkeeping, the second adds or fuses the updates, prefetching the values of the next dense run's voxels as it
    starts a run. A line walks out of the bricks it has just used into ones that are cold; looked up one by one,
    each brick's hash slot, bookkeeping and values were three dependent cache misses in a row.

    Compiled on its own (a call a beam or a bucket), not inlined into its two callers: each of them took numba
    seven seconds more to compile on a cold cache, and the rates are the same.
    """
    hk, hv, _bkey, bm, bpre, bstart, bcount, bsize, vals, _links, _free, state = st
    shift = state[S_SHIFT]
    loc_a, p_a, _sl, _sp, run_b, run_start, _touched, _tbeg, cnt, bs, ahead = bt
    lo32, hi32, stick_lo, stick_hi = _sticks(method, lo, hi)
    fill = bs[B_FILL]
    runs = bs[B_RUNS]
    # Each update may start a run; run_start keeps one slot for the end of the last run.
    if m0 == 0 and (fill + n > loc_a.size or runs + n >= run_start.size):
        return m0, NEED_FLUSH
    last_bk = bs[B_LAST_BK]
    b = bs[B_LAST_B]
    code = OK
    updates = 0
    fresh = 0
    m = m0
    while m < n:
        # Pass 1: the bricks of up to AHEAD runs from m; ahead[0, j] is where run j starts, ahead[1, j] its brick
        # (-1: another shard's). Updates before ahead[0, 0] go on in the brick of before (b).
        b_before = b
        nr = 0
        e = m
        while e < n:
            q = q_keys[e]
            if use_bounds and not in_bounds(q, ib):
                e += 1
                continue
            bk = q & _BRICK
            if bk != last_bk:
                if nr == AHEAD:
                    break
                if shards == 1 or owner(bk, shards) == shard:
                    s = _find_brick(hk, hv, bk, shift)
                    nb_ = hv[s] if hk[s] != EMPTY else _add_brick(st, s, bk)
                    if nb_ < 0:
                        code = -nb_
                        break
                    if nb_ >= cnt.size:
                        code = NEED_LINKS
                        break
                    b = nb_
                    _prefetch(bsize, b)
                    _prefetch(bstart, b)
                    _prefetch(bm, b * 8)
                else:
                    b = -1
                ahead[0, nr] = e
                ahead[1, nr] = b
                nr += 1
                last_bk = bk
            e += 1
        ahead[0, nr] = e
        # Pass 2: the updates of [m, e), run by run (j = -1: the stretch that goes on in the brick of before).
        for j in range(-1, nr):
            u0 = m if j < 0 else ahead[0, j]
            u1 = ahead[0, j + 1]
            bb = b_before if j < 0 else ahead[1, j]
            if j < 0:
                # The first runs' values before any is needed, then each run's PREFETCH_RUNS runs ahead.
                for k in range(min(PREFETCH_RUNS, nr)):
                    _prefetch_run(bsize, bstart, vals, q_keys, ahead, k)
            elif j + PREFETCH_RUNS < nr:
                _prefetch_run(bsize, bstart, vals, q_keys, ahead, j + PREFETCH_RUNS)
            if bb < 0 or u0 >= u1:
                continue
            if bsize[bb] == MAX_SEGMENT:
                start = bstart[bb]
                for u in range(u0, u1):
                    q = q_keys[u]
                    if use_bounds and not in_bounds(q, ib):
                        continue
                    loc = _local(q)
                    pos = start + loc
                    w = loc >> 6
                    word = bm[bb, w]
                    if (word >> (loc & 63)) & 1:
                        if not _unchanged(method, vals[pos], q_p[u], lo32, hi32, stick_lo, stick_hi):
                            vals[pos] = fuse(method, vals[pos], True, q_p[u], a, lo, hi)
                    else:
                        vals[pos] = fuse(method, 0.0, False, q_p[u], a, lo, hi)
                        bm[bb, w] = word | (1 << (loc & 63))
                        for w2 in range(w + 1, 8):
                            bpre[bb, w2] += 1
                        bcount[bb] += 1
                        fresh += 1
                    updates += 1
            else:
                if j >= 0:
                    run_b[runs] = bb
                    run_start[runs] = fill
                    runs += 1
                for u in range(u0, u1):
                    q = q_keys[u]
                    if use_bounds and not in_bounds(q, ib):
                        continue
                    loc_a[fill] = _local(q)
                    p_a[fill] = q_p[u]
                    fill += 1
        m = e
        if code != OK:
            break
    state[S_VOXELS] += fresh
    bs[B_NEW] += fresh
    bs[B_UPDATES] += updates
    run_start[runs] = fill
    bs[B_FILL] = fill
    bs[B_PEAK] = max(bs[B_PEAK], fill)
    bs[B_RUNS] = runs
    bs[B_LAST_BK] = last_bk
    bs[B_LAST_B] = b
    return m, code


@kernel(inline="always")
def _batch_sort(bt: BatchArrays) -> None:
    """Copy the batch's updates into brick order (a counting sort over its runs: bricks in order of first
    appearance, each brick's updates in batch order), so that a brick's updates are read in one stream."""
    loc_a, p_a, sl, sp, run_b, run_start, touched, tbeg, cnt, bs, _ahead = bt
    runs = bs[B_RUNS]
    nt = 0
    for r in range(runs):
        b = run_b[r]
        if cnt[b] == 0:
            touched[nt] = b
            nt += 1
        cnt[b] += run_start[r + 1] - run_start[r]
    # cnt becomes each brick's next place in the sorted arrays.
    at = 0
    for t in range(nt):
        b = touched[t]
        tbeg[t] = at
        at += cnt[b]
        cnt[b] = tbeg[t]
    tbeg[nt] = at
    for r in range(runs):
        b = run_b[r]
        d = cnt[b]
        for u in range(run_start[r], run_start[r + 1]):
            sl[d] = loc_a[u]
            sp[d] = p_a[u]
            d += 1
        cnt[b] = d
    for t in range(nt):
        cnt[touched[t]] = 0
    bs[B_TOUCHED] = nt
    bs[B_SORTED] = 1


@kernel
def batch_apply(st: StoreArrays, bt: BatchArrays, method: int, a: float, lo: float, hi: float) -> int:
    """Fuse the batch ``bt`` into the store, brick by brick, and empty it. Returns OK, or NEED_POOL when a
    brick's segment must grow first (the bricks before it are applied; call again after growing)."""
    _hk, _hv, _bkey, bm, bpre, bstart, bcount, bsize, vals, _links, _free, state = st
    _loc, _p, sl, sp, _run_b, _run_start, touched, tbeg, _cnt, bs, _ahead = bt
    if not bs[B_SORTED]:
        _batch_sort(bt)
    lo32, hi32, stick_lo, stick_hi = _sticks(method, lo, hi)
    fm = np.zeros(8, np.int64)
    t = bs[B_DONE]
    nt = bs[B_TOUCHED]
    while t < nt:
        b = touched[t]
        u0 = tbeg[t]
        u1 = tbeg[t + 1]
        # The bricks come in order of first appearance, scattered in memory: the bookkeeping of the brick after
        # next and the values of the next one are prefetched while this one is applied.
        if t + 2 < nt:
            b2 = touched[t + 2]
            _prefetch(bm, b2 * 8)
            _prefetch(bpre, b2 * 8)
            _prefetch(bstart, b2)
            _prefetch(bsize, b2)
            _prefetch(bcount, b2)
        if t + 1 < nt:
            b1 = touched[t + 1]
            s1 = bstart[b1]
            for i in range(0, bsize[b1] if bsize[b1] != MAX_SEGMENT else 0, 16):
                _prefetch(vals, s1 + i)
        if bsize[b] == MAX_SEGMENT:
            # A dense brick's values sit at their local indices: a new voxel moves nothing, so its updates need
            # no pass of their own to find the new voxels first.
            start = bstart[b]
            fresh = 0
            for u in range(u0, u1):
                loc = sl[u]
                w = loc >> 6
                bit = loc & 63
                word = bm[b, w]
                if (word >> bit) & 1:
                    if not _unchanged(method, vals[start + loc], sp[u], lo32, hi32, stick_lo, stick_hi):
                        vals[start + loc] = fuse(method, vals[start + loc], True, sp[u], a, lo, hi)
                else:
                    vals[start + loc] = fuse(method, 0.0, False, sp[u], a, lo, hi)
                    bm[b, w] = word | (1 << bit)
                    fresh += 1
            if fresh:
                _recount(bm, bpre, b)
                bcount[b] += fresh
                state[S_VOXELS] += fresh
            bs[B_UPDATES] += u1 - u0
            bs[B_NEW] += fresh
            t += 1
            continue
        fm[:] = 0
        for u in range(u0, u1):
            loc = sl[u]
            fm[loc >> 6] |= 1 << (loc & 63)
        fresh = 0
        for w in range(8):
            fm[w] &= ~bm[b, w]
            fresh += _popcount(fm[w])
        dense = False
        c = bcount[b]
        if fresh:
            if c + fresh > bsize[b]:
                size = _size_for(c + fresh)
                if _resize(st, b, size) != OK:
                    bs[B_DONE] = t
                    return NEED_POOL
                dense = size == MAX_SEGMENT
            if not dense:
                # Open a gap at each new voxel's rank, from the top: the values above the highest one move up
                # by all of them, those below it by one fewer, ... each value moves once.
                start = bstart[b]
                top = c
                shift = fresh
                for w in range(7, -1, -1):
                    word = fm[w]
                    while word != 0:
                        hb = 63 - _leading_zeros(word)
                        below = bpre[b, w] + _popcount(bm[b, w] & ((1 << hb) - 1))
                        for i in range(top - 1, below - 1, -1):
                            vals[start + i + shift] = vals[start + i]
                        top = below
                        shift -= 1
                        word &= ~(1 << hb)
            total = 0
            for w in range(8):
                bm[b, w] |= fm[w]
                bpre[b, w] = total
                total += _popcount(bm[b, w])
            bcount[b] = c + fresh
            state[S_VOXELS] += fresh
        # The updates, in batch order: a new voxel's first one starts from the prior.
        start = bstart[b]
        for u in range(u0, u1):
            loc = sl[u]
            w = loc >> 6
            bit = loc & 63
            pos = start + (loc if dense else bpre[b, w] + _popcount(bm[b, w] & ((1 << bit) - 1)))
            if (fm[w] >> bit) & 1:
                vals[pos] = fuse(method, 0.0, False, sp[u], a, lo, hi)
                fm[w] &= ~(1 << bit)
            elif not _unchanged(method, vals[pos], sp[u], lo32, hi32, stick_lo, stick_hi):
                vals[pos] = fuse(method, vals[pos], True, sp[u], a, lo, hi)
        bs[B_UPDATES] += u1 - u0
        bs[B_NEW] += fresh
        t += 1
    bs[B_FILL] = 0
    bs[B_RUNS] = 0
    bs[B_TOUCHED] = 0
    bs[B_DONE] = 0
    bs[B_SORTED] = 0
    bs[B_LAST_BK] = -1
    bs[B_LAST_B] = -1
    return OK


@kernel(inline="always")
def brick_of(st: StoreArrays, bk: int) -> int:
    """The number of brick ``bk`` (a brick key) in one store, or -1 where it has none."""
    hk, hv = st[0], st[1]
    s = _find_brick(hk, hv, bk, st[11][S_SHIFT])
    return -1 if hk[s] == EMPTY else int(hv[s])


@kernel(inline="always")
def value_in(st: StoreArrays, b: int, q: int) -> float:
    """Stored value of voxel key ``q`` of brick number ``b`` (-1: none) in one store, NaN where it has none."""
    if b < 0:
        return np.nan
    bm, bpre, bstart, bsize, vals = st[3], st[4], st[5], st[7], st[8]
    loc = _local(q)
    w = loc >> 6
    bit = loc & 63
    word = bm[b, w]
    if not (word >> bit) & 1:
        return np.nan
    dense = bsize[b] == MAX_SEGMENT
    return float(vals[bstart[b] + (loc if dense else bpre[b, w] + _popcount(word & ((1 << bit) - 1)))])


@kernel(inline="always")
def shard_of(shards: int, q: int) -> int:
    """The shard of voxel key ``q`` among ``shards`` (0 for one)."""
    return 0 if shards == 1 else owner(q & _BRICK, shards)


@kernel
def _lookup(stores: tuple[StoreArrays, ...], keys: NDArray[np.int64], out: NDArray[np.float64]) -> None:
    """Stored value of every key (n,) into ``out`` (n,), NaN where the stores have no such voxel."""
    n = len(stores)
    for m in range(keys.size):
        q = keys[m]
        st = stores[shard_of(n, q)]
        out[m] = value_in(st, brick_of(st, q & _BRICK), q)


@kernel
def _values_at_points(
    stores: tuple[StoreArrays, ...], points: NDArray[np.float64], res: float, out: NDArray[np.float64]
) -> int:
    """Stored value of the voxel of every point (n, 3) (finite metres) into ``out`` (n,), NaN if none; returns -1,
    or the index of the first point outside the addressable grid (``out`` is then incomplete). Checking here costs
    three compares a point where a bounds pass over the points before (numpy's min and max along axis 0) took a
    fifth of a query of 1 M points."""
    n = len(stores)
    for m in range(points.shape[0]):
        i = math.floor(points[m, 0] / res)
        j = math.floor(points[m, 1] / res)
        k = math.floor(points[m, 2] / res)
        if not (-OFFSET <= i < OFFSET and -OFFSET <= j < OFFSET and -OFFSET <= k < OFFSET):
            return m
        q = ((i + OFFSET) << (2 * BITS)) | ((j + OFFSET) << BITS) | (k + OFFSET)
        st = stores[shard_of(n, q)]
        out[m] = value_in(st, brick_of(st, q & _BRICK), q)
    return -1


@kernel
def _sorted_items(
    st: StoreArrays, order: NDArray[np.int64], out_keys: NDArray[np.int64], out_vals: NDArray[np.float32]
) -> int:
    """Every voxel's key and value in ascending key order; ``order`` lists the bricks by ascending key.

    Keys sort by i, then j, then k, so the voxels of a slab of bricks (one ``i >> 3``) come out plane by plane
    (``i & 7``), each plane column by column of bricks (``j >> 3``), row by row (``j & 7``), and each row brick
    after brick (``k >> 3``): one byte of a brick's mask is one such row.
    """
    _hk, _hv, bkey, bm, bpre, bstart, _bcount, bsize, vals, _links, _free, _state = st
    n = 0
    nb_ = order.size
    s = 0
    while s < nb_:
        slab = bkey[order[s]] >> (2 * BITS)
        e = s
        while e < nb_ and bkey[order[e]] >> (2 * BITS) == slab:
            e += 1
        for li in range(8):
            c = s
            while c < e:
                col = (bkey[order[c]] >> BITS) & MASK
                ce = c
                while ce < e and (bkey[order[ce]] >> BITS) & MASK == col:
                    ce += 1
                for lj in range(8):
                    sh = 8 * lj
                    for t in range(c, ce):
                        b = order[t]
                        word = bm[b, li]
                        row = (word >> sh) & 0xFF
                        if row == 0:
                            continue
                        dense = bsize[b] == MAX_SEGMENT
                        if dense:
                            pos = bstart[b] + (li << 6) + (lj << 3)
                        else:
                            pos = bstart[b] + bpre[b, li] + _popcount(word & ((1 << sh) - 1))
                        base = bkey[b] | (li << (2 * BITS)) | (lj << BITS)
                        for lk in range(8):
                            if (row >> lk) & 1:
                                out_keys[n] = base | lk
                                out_vals[n] = vals[pos + lk] if dense else vals[pos]
                                pos += 0 if dense else 1
                                n += 1
                c = ce
        s = e
    return n


@kernel
def _count_bricks(keys: NDArray[np.int64], hk: NDArray[np.int64], hv: NDArray[np.int32], shift: int) -> int:
    """Hash the distinct bricks of ascending ``keys``, numbered in order of first appearance; returns their count.

    Returns -1 (the hash left half full) when there are more bricks than half the hash holds.
    """
    nb_ = 0
    last = -1
    for m in range(keys.size):
        bk = keys[m] & _BRICK
        if bk == last:
            continue
        last = bk
        s = _find_brick(hk, hv, bk, shift)
        if hk[s] == EMPTY:
            if 2 * (nb_ + 1) > hk.size:
                return -1
            hk[s] = bk
            hv[s] = nb_
            nb_ += 1
    return nb_


@kernel
def _layout_sorted(st: StoreArrays, keys: NDArray[np.int64]) -> int:
    """Count the voxels of each brick (already hashed) of ``keys`` and place their segments; returns the end."""
    hk, hv, bkey, _bm, _bpre, bstart, bcount, bsize, _vals, _links, _free, state = st
    shift = state[S_SHIFT]
    for m in range(keys.size):
        q = keys[m]
        b = hv[_find_brick(hk, hv, q & _BRICK, shift)]
        bkey[b] = q & _BRICK
        bcount[b] += 1
    end = 0
    for b in range(bkey.size):
        bstart[b] = end
        bsize[b] = _size_for(bcount[b])
        end += bsize[b]
    return end


@kernel
def _fill_sorted(st: StoreArrays, keys: NDArray[np.int64], values: NDArray[np.float32]) -> None:
    """Write ascending ``keys`` with their ``values`` into segments placed by :func:`_layout_sorted`."""
    hk, hv, _bkey, bm, bpre, bstart, bcount, bsize, vals, _links, _free, state = st
    shift = state[S_SHIFT]
    bcount[:] = 0
    last = -1
    b = 0
    for m in range(keys.size):
        q = keys[m]
        bk = q & _BRICK
        if bk != last:
            b = hv[_find_brick(hk, hv, bk, shift)]
            last = bk
        loc = _local(q)
        # Ascending keys reach each brick in ascending local index: every voxel is appended (or, in a dense
        # brick, written at its local index).
        vals[bstart[b] + (loc if bsize[b] == MAX_SEGMENT else bcount[b])] = values[m]
        bcount[b] += 1
        bm[b, loc >> 6] |= 1 << (loc & 63)
    for b in range(bstart.size):
        c = 0
        for w in range(8):
            bpre[b, w] = c
            c += _popcount(bm[b, w])


@kernel
def _rehash(bkey: NDArray[np.int64], nb_: int, hk: NDArray[np.int64], hv: NDArray[np.int32], shift: int) -> None:
    for b in range(nb_):
        s = _find_brick(hk, hv, bkey[b], shift)
        hk[s] = bkey[b]
        hv[s] = b


@kernel
def _compact(
    nb_: int,
    bstart: NDArray[np.int64],
    bcount: NDArray[np.int32],
    bsize: NDArray[np.int32],
    vals: NDArray[np.float32],
    out: NDArray[np.float32],
) -> int:
    """Copy every brick's values to ``out`` without gaps (each segment the smallest size that holds it)."""
    end = 0
    for b in range(nb_):
        # A dense brick stays dense (its values at their local indices); a sparse one keeps its count.
        c = MAX_SEGMENT if bsize[b] == MAX_SEGMENT else bcount[b]
        out[end : end + c] = vals[bstart[b] : bstart[b] + c]
        bstart[b] = end
        bsize[b] = _size_for(c)
        end += bsize[b]
    return end


@kernel
def _relax(
    nb_: int, bstart: NDArray[np.int64], bcount: NDArray[np.int32], bsize: NDArray[np.int32],
    vals: NDArray[np.float32], target: float, factor: float,
) -> None:  # fmt: skip
    """Every stored value ``v`` becomes ``target + (v - target) * factor``; segments left behind are not touched
    (they hold the free lists' links)."""
    for b in range(nb_):
        # A dense brick's unused slots are never read, so the whole segment is relaxed; a sparse one its count.
        c = MAX_SEGMENT if bsize[b] == MAX_SEGMENT else bcount[b]
        s = bstart[b]
        for i in range(s, s + c):
            vals[i] = target + (vals[i] - target) * factor


@kernel
def _brick_max(
    nb_: int, bm: NDArray[np.int64], bstart: NDArray[np.int64], bcount: NDArray[np.int32],
    bsize: NDArray[np.int32], vals: NDArray[np.float32], out: NDArray[np.float32],
) -> None:  # fmt: skip
    """The largest stored value of each of the first ``nb_`` bricks into ``out`` (nb_,) (-inf for none)."""
    for b in range(nb_):
        top = np.float32(-np.inf)
        s = bstart[b]
        if bsize[b] == MAX_SEGMENT:
            # A dense brick's unused slots hold anything: only the voxels its mask names.
            for loc in range(MAX_SEGMENT):
                if (bm[b, loc >> 6] >> (loc & 63)) & 1 and vals[s + loc] > top:
                    top = vals[s + loc]
        else:
            for i in range(s, s + bcount[b]):
                if vals[i] > top:
                    top = vals[i]
        out[b] = top


#: The per-brick arrays: name, dtype, and width (0 for one value a brick).
_BRICK_ARRAYS = (
    ("bkey", np.int64, 0), ("bm", np.int64, 8), ("bpre", np.int16, 8), ("bstart", np.int64, 0),
    ("bcount", np.int32, 0), ("bsize", np.int32, 0),
)  # fmt: skip


class VoxelStore:
    """The arrays of a brick store and their growth (see the module docstring for the layout).

    Kernels receive :meth:`arrays`; when one returns a ``NEED_*`` code, :meth:`grow` makes room and the kernel
    is called again from where it stopped.
    """

    # Per brick (set by _new_bricks): key, occupancy mask, set bits before each word, segment start, count, size.
    bkey: NDArray[np.int64]
    bm: NDArray[np.int64]
    bpre: NDArray[np.int16]
    bstart: NDArray[np.int64]
    bcount: NDArray[np.int32]
    bsize: NDArray[np.int32]

    def __init__(self, bricks: int = 256, pool: int = 4096) -> None:
        fix_mmap_threshold()  # the first store of the process tunes the allocator (see _memory), not the import
        # [bricks, voxels, end of the pool, values left behind in it, shift of the multiplicative hash]
        self.state = np.zeros(5, np.int64)
        self._new_hash(4 * bricks)
        self._new_bricks(bricks)
        self.vals = np.zeros(pool, np.float32)
        # First left-behind segment of each size (-1: none); each holds the start of the next (see _release).
        self.free = np.full(N_SIZES, -1, np.int64)
        self._sorted: tuple[NDArray[np.int64], NDArray[np.float32]] | None = None
        self._bmax: NDArray[np.float32] | None = None

    def _new_bricks(self, rows: int, keep: int = 0) -> None:
        """Brick arrays with room for ``rows`` bricks, keeping the first ``keep`` of the current ones."""
        for name, dtype, width in _BRICK_ARRAYS:
            new = np.zeros((rows, width) if width else rows, dtype)
            if keep:
                new[:keep] = getattr(self, name)[:keep]
            setattr(self, name, new)

    def _new_hash(self, capacity: int) -> None:
        cap = 1 << max(int(capacity - 1).bit_length(), 4)
        self.hk = np.full(cap, EMPTY, np.int64)
        self.hv = np.zeros(cap, np.int32)
        self.state[S_SHIFT] = 64 - (cap.bit_length() - 1)

    def arrays(self) -> StoreArrays:
        """The arrays, for a kernel that may change the store (:data:`StoreArrays`)."""
        self._sorted = None
        self._bmax = None
        return self._arrays()

    def _arrays(self) -> StoreArrays:
        # The pool is passed also as int64, for the free lists' links.
        return (
            self.hk, self.hv, self.bkey, self.bm, self.bpre, self.bstart, self.bcount, self.bsize, self.vals,
            self.vals.view(np.int64), self.free, self.state,
        )  # fmt: skip

    def __len__(self) -> int:
        return int(self.state[S_VOXELS])

    @property
    def bricks(self) -> int:
        """Bricks in use."""
        return int(self.state[S_BRICKS])

    @property
    def nbytes(self) -> int:
        """Bytes of the store in use: the hash, the bricks' bookkeeping and the pool up to its end."""
        nb_ = self.bricks
        per_brick = (
            self.bkey.itemsize + 8 * self.bm.itemsize + 8 * self.bpre.itemsize + self.bstart.itemsize
            + self.bcount.itemsize + self.bsize.itemsize
        )  # fmt: skip
        return int(self.hk.nbytes + self.hv.nbytes + nb_ * per_brick + self.state[S_END] * self.vals.itemsize)

    def grow(self, need: int) -> None:
        """Make room for what a kernel returned ``need`` (a ``NEED_*`` code) for."""
        nb_ = self.bricks
        if need == NEED_HASH:
            self._new_hash(2 * self.hk.size)
            _rehash(self.bkey, nb_, self.hk, self.hv, int(self.state[S_SHIFT]))
        elif need == NEED_BRICKS:
            self._new_bricks(2 * self.bkey.size, keep=nb_)
        elif need == NEED_POOL:
            end = int(self.state[S_END])
            # The kernel asks with room to spare only when a quarter of the pool is segments left behind.
            left_behind = self.state[S_GARBAGE] * 4 >= end or self.vals.size - end >= MAX_SEGMENT
            if end > COMPACT_FROM and left_behind:
                # Lay the live segments out again, into room for as many again.
                live = int(self.bsize[:nb_].sum())
                new_vals = np.empty(max(2 * live, 4096), np.float32)
                self.state[S_END] = _compact(nb_, self.bstart, self.bcount, self.bsize, self.vals, new_vals)
                self.state[S_GARBAGE] = 0
                self.free[:] = -1
            else:
                new_vals = self._larger_pool()
                new_vals[:end] = self.vals[:end]
            self.vals = new_vals
        else:  # pragma: no cover - the kernels return only the codes above
            raise ValueError(f"unknown store request {need}")

    def _larger_pool(self) -> NDArray[np.float32]:
        """An empty pool POOL_GROWTH times the size (twice where that much address space is refused).

        Only the values up to the pool's end are ever written, and a large array's pages that are never written
        take no memory (they are mapped on first write), so a larger step costs address space, not resident
        memory, and saves copies: each copy writes, and so page-faults, memory the step after it drops.
        """
        try:
            return np.empty(max(POOL_GROWTH * self.vals.size, 4096), np.float32)
        except MemoryError:
            return np.empty(max(2 * self.vals.size, 4096), np.float32)

    def apply(
        self,
        keys: NDArray[np.int64],
        p: NDArray[np.float64],
        fusion: tuple[int, float, float, float],
        ib: NDArray[np.int64] | None,
        shard: int = 0,
        shards: int = 1,
    ) -> tuple[int, int]:
        """Fuse P(occupied) ``p`` (n,) into voxels ``keys`` (n,) in order; returns (updates, new voxels).

        As shard ``shard`` of ``shards`` (:class:`ShardedStore`), only the voxels of its own bricks.
        """
        counts = np.zeros(2, np.int64)
        code, a, lo, hi = fusion
        box = ib if ib is not None else np.zeros(6, np.int64)
        m = 0
        while True:
            m, need = apply_updates(
                self.arrays(), keys, p, m, keys.size, code, a, lo, hi, ib is not None, box, shard, shards, counts
            )  # fmt: skip
            if need == OK:
                return int(counts[0]), int(counts[1])
            self.grow(need)

    def relax(self, target: float, factor: float) -> None:
        """Pull every stored value towards ``target``: ``v <- target + (v - target) * factor``."""
        self._sorted = None
        self._bmax = None
        _relax(self.bricks, self.bstart, self.bcount, self.bsize, self.vals, target, factor)

    def lookup(self, keys: NDArray[np.int64]) -> NDArray[np.float64]:
        """Stored values (n,) of voxel ``keys`` (n,), NaN where the store has none."""
        out = np.empty(keys.size, np.float64)
        _lookup((self._arrays(),), keys, out)
        return out

    def brick_max(self) -> NDArray[np.float32]:
        """The largest value (float32) of each brick, by brick number (kept until the next change): a ray cast
        passes a brick whose largest value is not above its threshold without looking at its voxels."""
        if self._bmax is None:
            out = np.empty(max(self.bricks, 1), np.float32)
            _brick_max(self.bricks, self.bm, self.bstart, self.bcount, self.bsize, self.vals, out)
            self._bmax = out
        return self._bmax

    def sorted_items(self) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Every voxel's key (n,) and value (n,), ascending keys (read-only arrays, kept until the next change)."""
        if self._sorted is None:
            nb_ = self.bricks
            order = np.argsort(self.bkey[:nb_], kind="stable")
            keys = np.empty(len(self), np.int64)
            vals = np.empty(len(self), np.float32)
            n = _sorted_items(self._arrays(), order, keys, vals)
            if n != keys.size:  # pragma: no cover - a broken invariant, never a user error
                raise AssertionError(f"the store holds {keys.size} voxels but lists {n}")
            keys.flags.writeable = False
            vals.flags.writeable = False
            self._sorted = (keys, vals)
        return self._sorted

    @classmethod
    def from_sorted(cls, keys: NDArray[np.int64], values: NDArray[np.float32]) -> VoxelStore:
        """A store holding strictly ascending ``keys`` (n,) with ``values`` (n,)."""
        store = cls()
        if keys.size == 0:
            return store
        # Bricks hold a few to 512 voxels: a hash sized for a brick per 8 voxels rarely has to grow twice.
        cap = max(1024, keys.size // 4)
        while True:
            store._new_hash(cap)
            nb_ = _count_bricks(keys, store.hk, store.hv, int(store.state[S_SHIFT]))
            if nb_ >= 0:
                break
            cap *= 4
        store._new_bricks(nb_)
        end = _layout_sorted(store._arrays(), keys)
        store.vals = np.empty(end + MAX_SEGMENT, np.float32)
        _fill_sorted(store._arrays(), keys, values)
        store.state[S_BRICKS] = nb_
        store.state[S_VOXELS] = keys.size
        store.state[S_END] = end
        store.state[S_GARBAGE] = 0
        return store

    def copy(self) -> VoxelStore:
        """A deep copy, laid out without gaps."""
        keys, vals = self.sorted_items()
        return VoxelStore.from_sorted(keys, vals)


class BrickBatch:
    """The arrays of one batch of :func:`batch_add` / :func:`batch_apply`: room for ``updates`` updates (20 bytes
    each: local index and P, as added and in brick order; 4 more for its share of runs) and a count per brick of
    a store of ``bricks``.

    The update arrays are allocated, not written: only the pages a batch fills become resident.
    """

    def __init__(self, updates: int, bricks: int) -> None:
        self.cnt = np.zeros(bricks, np.int32)
        self.state = np.zeros(11, np.int64)
        self.ahead = np.zeros((2, AHEAD + 1), np.int64)
        self._room(updates, max(updates // 4, 1))
        self.state[B_LAST_BK] = -1
        self.state[B_LAST_B] = -1

    def _room(self, updates: int, runs: int) -> None:
        self.loc = np.empty(updates, np.int16)
        self.p = np.empty(updates, np.float64)
        self.sorted_loc = np.empty(updates, np.int16)
        self.sorted_p = np.empty(updates, np.float64)
        self.run_b = np.empty(runs, np.int32)
        self.run_start = np.empty(runs + 1, np.int32)
        self.touched = np.empty(runs, np.int32)
        self.tbeg = np.empty(runs + 1, np.int32)

    def arrays(self) -> BatchArrays:
        """The arrays, for the batch kernels (:data:`BatchArrays`)."""
        return (
            self.loc, self.p, self.sorted_loc, self.sorted_p, self.run_b, self.run_start, self.touched, self.tbeg,
            self.cnt, self.state, self.ahead,
        )  # fmt: skip

    @property
    def empty(self) -> bool:
        """Whether the batch holds no update."""
        return bool(self.state[B_FILL] == 0 and self.state[B_RUNS] == 0)

    def hold(self, updates: int) -> None:
        """Room for a beam of ``updates`` updates in an empty batch (every one of them might start a run)."""
        if not self.empty:  # pragma: no cover - the kernels ask only when empty
            raise AssertionError("a batch grows only when empty")
        self._room(max(updates, self.loc.size), max(updates, self.run_b.size))

    def link(self, bricks: int) -> None:
        """Counts for a store grown to room for ``bricks`` bricks (all zero between batches)."""
        if bricks > self.cnt.size:
            self.cnt = np.zeros(bricks, np.int32)

    def due(self, updates: int) -> bool:
        """Whether adding ``updates`` more updates (each possibly a run of its own) might find the batch full: the
        test :func:`batch_add` makes before it adds a stretch, so that a caller can flush it first."""
        if self.empty:
            return False
        fill, runs = int(self.state[B_FILL]), int(self.state[B_RUNS])
        return fill + updates > self.loc.size or runs + updates >= self.run_start.size

    @property
    def peak(self) -> int:
        """The most updates the batch has held (its pages written so far are about 20 bytes each)."""
        return int(self.state[B_PEAK])

    @property
    def counts(self) -> tuple[int, int]:
        """(updates, new voxels) applied so far."""
        return int(self.state[B_UPDATES]), int(self.state[B_NEW])


@kernel
def _merge_sorted(
    keys: tuple[NDArray[np.int64], ...],
    vals: tuple[NDArray[np.float32], ...],
    out_keys: NDArray[np.int64],
    out_vals: NDArray[np.float32],
) -> None:
    """Merge ascending key lists (and their values), disjoint, into one ascending list."""
    parts = len(keys)
    at = np.zeros(parts, np.int64)
    for n in range(out_keys.size):
        best = -1
        for s in range(parts):
            if at[s] < keys[s].size and (best < 0 or keys[s][at[s]] < keys[best][at[best]]):
                best = s
        out_keys[n] = keys[best][at[best]]
        out_vals[n] = vals[best][at[best]]
        at[best] += 1


class ShardedStore:
    """A map's voxels in ``shards`` :class:`VoxelStore` s, each brick in one (:func:`owner`), so that as many
    threads insert at once into stores of their own, each voxel still getting its updates in order.

    With one shard it is one store. Listings (:meth:`sorted_items`) and look-ups are of the whole map.
    """

    def __init__(self, shards: int = 1, parts: list[VoxelStore] | None = None) -> None:
        self.parts = parts if parts is not None else [VoxelStore() for _ in range(shards)]
        self._sorted: tuple[NDArray[np.int64], NDArray[np.float32]] | None = None

    @property
    def shards(self) -> int:
        """Number of stores."""
        return len(self.parts)

    def __len__(self) -> int:
        return sum(len(p) for p in self.parts)

    @property
    def bricks(self) -> int:
        """Bricks in use, over all shards."""
        return sum(p.bricks for p in self.parts)

    @property
    def nbytes(self) -> int:
        """Bytes of the stores in use (:attr:`VoxelStore.nbytes`)."""
        return sum(p.nbytes for p in self.parts)

    def arrays(self) -> tuple[StoreArrays, ...]:
        """Every shard's arrays, for a kernel that may change the stores."""
        self._sorted = None
        return tuple(p.arrays() for p in self.parts)

    def read_arrays(self) -> tuple[StoreArrays, ...]:
        """Every shard's arrays, for a kernel that only reads them (:func:`value_in`)."""
        return tuple(p._arrays() for p in self.parts)

    def brick_max(self) -> tuple[NDArray[np.float32], ...]:
        """Every shard's :meth:`VoxelStore.brick_max`, in the order of :meth:`read_arrays`."""
        return tuple(p.brick_max() for p in self.parts)

    def owners(self, keys: NDArray[np.int64]) -> NDArray[np.int64]:
        """The shard (n,) of each voxel key (n,)."""
        out = np.empty(keys.size, np.int64)
        owners(keys, self.shards, out)
        return out

    def apply(
        self,
        keys: NDArray[np.int64],
        p: NDArray[np.float64],
        fusion: tuple[int, float, float, float],
        ib: NDArray[np.int64] | None,
    ) -> tuple[int, int]:
        """Fuse P(occupied) ``p`` (n,) into voxels ``keys`` (n,) in order; returns (updates, new voxels)."""
        self._sorted = None
        done = [s.apply(keys, p, fusion, ib, i, self.shards) for i, s in enumerate(self.parts)]
        return sum(d[0] for d in done), sum(d[1] for d in done)

    def lookup(self, keys: NDArray[np.int64]) -> NDArray[np.float64]:
        """Stored values (n,) of voxel ``keys`` (n,), NaN where the map has none."""
        out = np.empty(keys.size, np.float64)
        _lookup(self.read_arrays(), keys, out)
        return out

    def relax(self, target: float, factor: float) -> None:
        """Every stored value pulled toward ``target`` (:meth:`VoxelStore.relax`), in every shard."""
        self._sorted = None
        for part in self.parts:
            part.relax(target, factor)

    def values_at(self, points: NDArray[np.float64], resolution_m: float) -> NDArray[np.float64]:
        """Stored values (n,) of the voxels of ``points`` (n, 3) (finite metres), NaN where the map has none.

        Raises:
            ArrayError: a point lies outside the addressable grid of ``resolution_m``
                (:func:`~rescuemap.geometry.grid.outside_grid`).
        """
        out = np.empty(points.shape[0], np.float64)
        p = np.ascontiguousarray(points, np.float64)
        if _values_at_points(self.read_arrays(), p, resolution_m, out) >= 0:
            raise outside_grid(resolution_m)
        return out

    def sorted_items(self) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """Every voxel's key (n,) and value (n,), ascending keys (read-only arrays, kept until the next change)."""
        if self.shards == 1:
            return self.parts[0].sorted_items()
        if self._sorted is None:
            items = [s.sorted_items() for s in self.parts]
            keys = np.empty(len(self), np.int64)
            vals = np.empty(len(self), np.float32)
            _merge_sorted(tuple(k for k, _ in items), tuple(v for _, v in items), keys, vals)
            keys.flags.writeable = False
            vals.flags.writeable = False
            self._sorted = (keys, vals)
        return self._sorted

    @classmethod
    def from_sorted(cls, keys: NDArray[np.int64], values: NDArray[np.float32], shards: int = 1) -> ShardedStore:
        """``shards`` stores holding strictly ascending ``keys`` (n,) with ``values`` (n,)."""
        if shards == 1:
            return cls(parts=[VoxelStore.from_sorted(keys, values)])
        own = np.empty(keys.size, np.int64)
        owners(keys, shards, own)
        return cls(parts=[VoxelStore.from_sorted(keys[own == i], values[own == i]) for i in range(shards)])

    def copy(self) -> ShardedStore:
        """A deep copy, laid out without gaps."""
        return ShardedStore(parts=[p.copy() for p in self.parts])
