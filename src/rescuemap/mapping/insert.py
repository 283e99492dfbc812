"""The compiled insertion loop, on one thread or several: the sensor model's kernels feeding the stores.

Every beam's voxels come from :func:`~rescuemap.mapping.sensor_model.beam_voxels` (the kernel of
:func:`~rescuemap.mapping.sensor_model.reading_voxels` too) and go straight into the store
(:func:`~rescuemap.mapping.store.apply_updates`), beam after beam, so every voxel sees its updates in reading
order: the map equals one-by-one insertion.

**Threads.** A map of ``threads`` = N keeps its bricks in N stores (:class:`~rescuemap.mapping.store.ShardedStore`,
each brick in the one :func:`~rescuemap.mapping.store.owner` names), each filled by one thread at a time with the
same arithmetic as on one thread (no ``fastmath``, nothing reassociated), so the map is the same bit for bit
whatever N is.

**Split.** A batch of :data:`GROUPED_FROM` line beams or more on N >= 2 threads goes through
:func:`_insert_split`, each beam walked once: in rounds, phase 1 has thread t walk the t-th contiguous share of
the round's beams into buckets of its own, one a shard (:func:`_walk_share`: bounds applied, each update to its
brick's owner's bucket, in reading order; a round ends at the beam that would overflow a bucket), and phase 2 has
thread s add shard s's buckets of thread 0, 1, ... in that order into its batch and store
(:func:`_apply_buckets`, as the grouped path below). Each shard so gets its updates in reading order, as on one
thread. The buckets (:data:`BUCKET_UPDATES`, about 4 MB a thread) and the shards' batches are the calling
thread's, kept between calls. On the single-origin cloud at 0.02 m this took the CPU-bound ratio of 2 threads
(one thread's CPU time over the busiest of two threads') from x1.45 to x1.97, on the robot's clouds from x1.39 to
x1.81 (one process, before/after, medians of 5). The shards' batches are fused in the same round, first, once one
of them might come full in it (:meth:`~rescuemap.mapping.store.BrickBatch.due`): fused whenever each found itself
full, they came due in different rounds and the other threads waited at each round's end (on the single-origin
cloud at 0.02 m, process CPU time over wall time on 2 threads went from 1.35 to 1.6-1.8).

Smaller batches and scans of cones on N threads: each of N threads runs the whole loop over all the beams and
fuses only the voxels of its own store's bricks. The cost is that every thread computes every beam's voxels, so
N threads run about ``1 / (c + (1 - c) / N)`` times faster for a share ``c`` of that work.

**Grouped by brick.** A batch of :data:`GROUPED_FROM` line beams or more goes through
:func:`_insert_grouped` instead: the beams' updates are collected in a bounded batch
(:class:`~rescuemap.mapping.store.BrickBatch`, :data:`BATCH_UPDATES`), copied into brick order by a stable sort,
and fused brick by brick (:func:`~rescuemap.mapping.store.batch_apply`), so that a brick's new voxels of the
whole batch are laid out in one pass instead of one merge per stretch of a ray. Voxels are independent and the
sort keeps each one's updates in reading order, so the map is the same bit for bit; on the single-origin cloud
a build takes about a fifth less CPU time (the README's numbers). There, the updates that would leave a value as
it is (a log-odds at its clamp pushed further, :func:`~rescuemap.mapping.store._unchanged`: half of that cloud's)
are skipped, and each beam's bricks are looked up and prefetched some runs ahead of its updates
(:func:`~rescuemap.mapping.store.batch_add`; the README's eighth pass).

The kernels release the GIL; the helper threads are a pool made at first use (:func:`_pool`), one per process
and size, so importing this module starts nothing. A batch of few beams is inserted on the caller's thread,
each beam's voxels computed once and fused into shard after shard: handing it to threads would cost more than it
saves.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

from rescuemap._jitcache import kernel
from rescuemap.mapping.beams import BeamModel, Beams
from rescuemap.mapping.sensor_model import beam_voxels, scratch_buffers
from rescuemap.mapping.store import (
    B_FILL,
    B_FLUSHING,
    B_RUNS,
    BATCH_STATE,
    BRICK_MASK,
    NEED_FLUSH,
    NEED_LINKS,
    OK,
    BatchArrays,
    BrickBatch,
    ShardedStore,
    StoreArrays,
    VoxelStore,
    apply_updates,
    batch_add,
    batch_apply,
    in_bounds,
    owner,
)

__all__ = ["PARALLEL_FROM", "default_threads", "insert_beams"]

#: Returned by :func:`_insert_batch` when a reading's voxels do not fit the scratch buffers.
NEED_SCRATCH = 4
#: Beams of a batch from which its shards are inserted by threads of their own (fewer: one after the other).
PARALLEL_FROM = 64
#: Line beams of a batch from which its updates are grouped by brick (:func:`_insert_grouped`; fewer: beam by beam).
GROUPED_FROM = 64


def _grouped(model: BeamModel, beams: Beams) -> bool:
    """Whether a batch's updates go through the grouped path: it has :data:`GROUPED_FROM` line beams or more.

    A cone already lists its voxels brick by brick, each brick's new ones merged in one pass, so a scan of cones
    gains nothing from grouping and pays its passes (the README's measurements).
    """
    return int(np.count_nonzero(~model.cone[beams.sensor])) >= GROUPED_FROM


#: Updates a grouped batch holds at most (about 24 bytes each): a larger call is grouped in batches of this many.
BATCH_UPDATES = 1 << 20
#: Updates a thread's batch may have held for it to be kept for the next call (about 20 bytes each resident).
BATCH_KEEP = 1 << 18


def default_threads() -> int:
    """The cores this process may run on (``os.sched_getaffinity``; ``os.cpu_count`` where that is missing)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@kernel
def _insert_batch(
    model: BeamModel,
    beams: Beams,
    r0: int,
    m0: int,
    n0: int,
    store: StoreArrays,
    method: int,
    a: float,
    lo: float,
    hi: float,
    use_bounds: bool,
    ib: NDArray[np.int64],
    shard: int,
    shards: int,
    keys: NDArray[np.int64],
    p: NDArray[np.float64],
    region: NDArray[np.int8],
    counts: NDArray[np.int64],
) -> tuple[int, int, int, int]:
    """Insert beams ``r0..`` in order into shard ``shard`` of ``shards``, each one's voxels computed into
    ``keys``/``p`` and then fused (those of the shard's bricks).

    To resume, beam ``r0``'s ``n0`` voxels are already in the buffers and those before ``m0`` applied
    (``n0 = -1``: not computed yet). Returns ``(beam, voxel, count, code)``: code ``OK`` when every beam is in;
    a ``NEED_*`` code of :mod:`rescuemap.mapping.store` when the store must grow (then call again with the same
    three numbers); ``NEED_SCRATCH`` when the buffers must hold ``count`` voxels (then call again with
    ``(beam, 0, -1)``). ``method``, ``a``, ``lo``, ``hi`` are the fusion's (:func:`~rescuemap.mapping.fusion.fuse`),
    ``ib`` the index box kept when ``use_bounds``; ``counts`` accumulates (updates, new voxels).
    """
    r = r0
    m = m0
    n = n0
    while r < beams.reading.size:
        if n < 0:
            n = beam_voxels(model, beams, r, keys, p, region)
            if n < 0:
                return r, 0, -n, NEED_SCRATCH
            m = 0
        m, code = apply_updates(store, keys, p, m, n, method, a, lo, hi, use_bounds, ib, shard, shards, counts)
        if code != OK:
            return r, m, n, code
        r += 1
        n = -1
    return r, 0, -1, OK


@kernel
def _insert_grouped(
    model: BeamModel,
    beams: Beams,
    r0: int,
    m0: int,
    n0: int,
    store: StoreArrays,
    batch: BatchArrays,
    method: int,
    a: float,
    lo: float,
    hi: float,
    use_bounds: bool,
    ib: NDArray[np.int64],
    shard: int,
    shards: int,
    keys: NDArray[np.int64],
    p: NDArray[np.float64],
    region: NDArray[np.int8],
) -> tuple[int, int, int, int]:
    """:func:`_insert_batch` with the updates grouped by brick: the beams' updates go into ``batch``
    (:func:`~rescuemap.mapping.store.batch_add`) and, whenever it is full and after the last beam, are fused
    brick by brick (:func:`~rescuemap.mapping.store.batch_apply`). Returns and resumes as :func:`_insert_batch`,
    and with ``NEED_FLUSH`` when the empty batch must hold ``count`` updates, ``NEED_LINKS`` when its links must
    grow with the store's bricks; the counts accumulate in the batch."""
    bs = batch[BATCH_STATE]
    r = r0
    m = m0
    n = n0
    while True:
        if bs[B_FLUSHING]:
            code = batch_apply(store, batch, method, a, lo, hi)
            if code != OK:
                return r, m, n, code
            bs[B_FLUSHING] = 0
        if r >= beams.reading.size:
            if bs[B_FILL] == 0 and bs[B_RUNS] == 0:
                return r, 0, -1, OK
            bs[B_FLUSHING] = 1
            continue
        if n < 0:
            n = beam_voxels(model, beams, r, keys, p, region)
            if n < 0:
                return r, 0, -n, NEED_SCRATCH
            m = 0
        m, code = batch_add(store, batch, keys, p, m, n, use_bounds, ib, shard, shards, method, a, lo, hi)
        if code == NEED_FLUSH:
            if bs[B_FILL] == 0 and bs[B_RUNS] == 0:
                return r, m, n, NEED_FLUSH
            bs[B_FLUSHING] = 1
            continue
        if code != OK:
            return r, m, n, code
        r += 1
        n = -1


@kernel
def _insert_all(
    model: BeamModel,
    beams: Beams,
    r0: int,
    s0: int,
    m0: int,
    n0: int,
    stores: tuple[StoreArrays, ...],
    method: int,
    a: float,
    lo: float,
    hi: float,
    use_bounds: bool,
    ib: NDArray[np.int64],
    keys: NDArray[np.int64],
    p: NDArray[np.float64],
    region: NDArray[np.int8],
    counts: NDArray[np.int64],
) -> tuple[int, int, int, int, int]:
    """:func:`_insert_batch` on one thread for every shard: each beam's voxels computed once, then fused into
    shard after shard. Returns and resumes as it does, with the shard: ``(beam, shard, voxel, count, code)``."""
    r = r0
    s = s0
    m = m0
    n = n0
    shards = len(stores)
    while r < beams.reading.size:
        if n < 0:
            n = beam_voxels(model, beams, r, keys, p, region)
            if n < 0:
                return r, 0, 0, -n, NEED_SCRATCH
            s = 0
            m = 0
        while s < shards:
            m, code = apply_updates(stores[s], keys, p, m, n, method, a, lo, hi, use_bounds, ib, s, shards, counts)
            if code != OK:
                return r, s, m, n, code
            s += 1
            m = 0
        r += 1
        n = -1
    return r, 0, 0, -1, OK


def _insert_serial(
    stores: ShardedStore,
    model: BeamModel,
    beams: Beams,
    fusion: tuple[int, float, float, float],
    ib: NDArray[np.int64] | None,
) -> NDArray[np.int64]:
    """Every beam into every shard on the caller's thread (:func:`_insert_all`); returns the counts."""
    method, a, lo, hi = fusion
    use_bounds = ib is not None
    box = ib if ib is not None else np.zeros(6, np.int64)
    counts = np.zeros(2, np.int64)
    r, s, m, n = 0, 0, 0, -1
    while r < beams.reading.size:
        keys, p, region = scratch_buffers()
        r, s, m, n, code = _insert_all(
            model, beams, r, s, m, n, stores.arrays(), method, a, lo, hi, use_bounds, box, keys, p, region, counts
        )  # fmt: skip
        if code == NEED_SCRATCH:
            scratch_buffers(n)
            s, m, n = 0, 0, -1
        elif code != OK:
            stores.parts[s].grow(code)
    return counts


def _insert_shard(
    store: VoxelStore,
    shard: int,
    shards: int,
    model: BeamModel,
    beams: Beams,
    fusion: tuple[int, float, float, float],
    ib: NDArray[np.int64] | None,
) -> NDArray[np.int64]:
    """Every beam into one shard, growing its store and this thread's buffers as the kernel asks; returns the
    counts (updates, new voxels). A batch of many line beams has its updates grouped by brick
    (:func:`_insert_shard_grouped`)."""
    if _grouped(model, beams):
        return _insert_shard_grouped(store, shard, shards, model, beams, fusion, ib)
    method, a, lo, hi = fusion
    use_bounds = ib is not None
    box = ib if ib is not None else np.zeros(6, np.int64)
    counts = np.zeros(2, np.int64)
    r, m, n = 0, 0, -1
    while r < beams.reading.size:
        keys, p, region = scratch_buffers()
        r, m, n, code = _insert_batch(
            model, beams, r, m, n, store.arrays(), method, a, lo, hi, use_bounds, box, shard, shards, keys, p,
            region, counts,
        )  # fmt: skip
        if code == NEED_SCRATCH:
            scratch_buffers(n)
            m, n = 0, -1
        elif code != OK:
            store.grow(code)
    return counts


def _insert_shard_grouped(
    store: VoxelStore,
    shard: int,
    shards: int,
    model: BeamModel,
    beams: Beams,
    fusion: tuple[int, float, float, float],
    ib: NDArray[np.int64] | None,
) -> NDArray[np.int64]:
    """:func:`_insert_shard` through :func:`_insert_grouped`, a batch of its own for this call; returns the
    counts (updates, new voxels)."""
    method, a, lo, hi = fusion
    use_bounds = ib is not None
    box = ib if ib is not None else np.zeros(6, np.int64)
    batch = _batch(store.bkey.size)
    u0, n0 = batch.counts
    r, m, n = 0, 0, -1
    while True:
        keys, p, region = scratch_buffers()
        r, m, n, code = _insert_grouped(
            model, beams, r, m, n, store.arrays(), batch.arrays(), method, a, lo, hi, use_bounds, box, shard,
            shards, keys, p, region,
        )  # fmt: skip
        if code == OK:
            u1, n1 = batch.counts
            if batch.peak > BATCH_KEEP:
                # A batch this call filled past BATCH_KEEP updates is resident memory the map would carry.
                _BATCH.batch = None
            return np.array([u1 - u0, n1 - n0], np.int64)
        if code == NEED_SCRATCH:
            scratch_buffers(n)
            m, n = 0, -1
        elif code == NEED_FLUSH:
            batch.hold(n)
        elif code != NEED_LINKS:
            store.grow(code)
        batch.link(store.bkey.size)


_BATCH = threading.local()


def _batch(bricks: int) -> BrickBatch:
    """This thread's batch, with counts for a store of ``bricks`` bricks: kept between calls (a small cloud's
    call then page-faults nothing), unless a call filled more of it than :data:`BATCH_KEEP`."""
    batch: BrickBatch | None = getattr(_BATCH, "batch", None)
    if batch is None or batch.loc.size != BATCH_UPDATES:
        batch = _BATCH.batch = BrickBatch(BATCH_UPDATES, bricks)
    batch.link(bricks)
    return batch


#: Returned by :func:`_walk_share` when a beam's updates would overflow one of its thread's buckets.
BUCKET_FULL = 7
#: Updates a thread's buckets hold in all (16 bytes each: about 4 MB a thread), split evenly over the shards.
BUCKET_UPDATES = 1 << 18
#: Share of the buckets a round aims to fill, from the updates per beam of the rounds before: a round that
#: overflows a bucket wastes the walks of the threads after the one that overflowed.
ROUND_FILL = 0.7


@kernel
def _walk_share(
    model: BeamModel,
    beams: Beams,
    r0: int,
    r1: int,
    use_bounds: bool,
    ib: NDArray[np.int64],
    shards: int,
    keys: NDArray[np.int64],
    p: NDArray[np.float64],
    region: NDArray[np.int8],
    bucket_keys: NDArray[np.int64],
    bucket_p: NDArray[np.float64],
    fill: NDArray[np.int64],
) -> tuple[int, int, int]:
    """Phase 1 of a split insertion (:func:`_insert_split`): beams ``r0..r1-1`` walked in order
    (:func:`~rescuemap.mapping.sensor_model.beam_voxels`) into one thread's buckets, ``bucket_keys``/``bucket_p``
    (shards, capacity) with ``fill`` (shards,) updates each: every update inside ``ib`` (when ``use_bounds``) to
    the bucket of its brick's :func:`~rescuemap.mapping.store.owner`, in reading order.

    Returns ``(beam, count, code)``: ``(r1, 0, OK)`` when every beam is in; ``(beam, n, NEED_SCRATCH)`` when the
    scratch buffers must hold ``n`` voxels (the beams before ``beam`` are in); ``(beam, n, BUCKET_FULL)`` when
    beam ``beam`` (of ``n`` voxels) would overflow a bucket: none of its updates is in, the buckets end at a beam.
    """
    cap = bucket_keys.shape[1]
    saved = np.empty(shards, np.int64)
    r = r0
    while r < r1:
        n = beam_voxels(model, beams, r, keys, p, region)
        if n < 0:
            return r, -n, NEED_SCRATCH
        for s in range(shards):
            saved[s] = fill[s]
        last_bk = -1  # brick keys are never negative
        o = 0
        for m in range(n):
            q = keys[m]
            if use_bounds and not in_bounds(q, ib):
                continue
            bk = q & BRICK_MASK
            if bk != last_bk:
                o = owner(bk, shards)
                last_bk = bk
            f = fill[o]
            if f == cap:
                for s in range(shards):
                    fill[s] = saved[s]
                return r, n, BUCKET_FULL
            bucket_keys[o, f] = q
            bucket_p[o, f] = p[m]
            fill[o] = f + 1
        r += 1
    return r, 0, OK


@kernel
def _apply_buckets(
    bucket_keys: NDArray[np.int64],
    bucket_p: NDArray[np.float64],
    fill: NDArray[np.int64],
    shard: int,
    t0: int,
    m0: int,
    final: bool,
    store: StoreArrays,
    batch: BatchArrays,
    method: int,
    a: float,
    lo: float,
    hi: float,
    ib: NDArray[np.int64],
) -> tuple[int, int, int, int]:
    """Phase 2 of a split insertion: shard ``shard``'s buckets of every thread, ``bucket_keys[t, shard,
    :fill[t, shard]]`` for t = 0, 1, ... in that order (reading order), into its ``batch`` and ``store`` as
    :func:`_insert_grouped` does; the batch is fused when full and, when ``final``, after the last bucket.

    Resumes at bucket ``t0``'s update ``m0``. Returns ``(bucket, update, count, code)``: code ``OK`` when every
    bucket is in; ``NEED_FLUSH`` when the empty batch must hold ``count`` updates, ``NEED_LINKS`` when its links
    must grow, another ``NEED_*`` when the store must grow (then call again with the first two numbers).
    """
    bs = batch[BATCH_STATE]
    threads = fill.shape[0]
    t = t0
    m = m0
    while True:
        if bs[B_FLUSHING]:
            code = batch_apply(store, batch, method, a, lo, hi)
            if code != OK:
                return t, m, 0, code
            bs[B_FLUSHING] = 0
        if t >= threads:
            if not final or (bs[B_FILL] == 0 and bs[B_RUNS] == 0):
                return t, 0, 0, OK
            bs[B_FLUSHING] = 1
            continue
        n = fill[t, shard]
        # The buckets hold this shard's updates only, inside the bounds: no owner or bounds to test again.
        m, code = batch_add(store, batch, bucket_keys[t, shard], bucket_p[t, shard], m, n, False, ib, 0, 1,
                            method, a, lo, hi)  # fmt: skip
        if code == NEED_FLUSH:
            if bs[B_FILL] == 0 and bs[B_RUNS] == 0:
                return t, m, n, NEED_FLUSH
            bs[B_FLUSHING] = 1
            continue
        if code != OK:
            return t, m, n, code
        t += 1
        m = 0


class _Buckets:
    """The buckets of a split insertion: ``keys``/``p`` (threads, shards, capacity) and ``fill`` (threads,
    shards), thread ``t`` walking into row ``t``. Allocated, not written: only the pages a round fills become
    resident, and they are reused by every call of the calling thread."""

    def __init__(self, threads: int, capacity: int) -> None:
        self.keys = np.empty((threads, threads, capacity), np.int64)
        self.p = np.empty((threads, threads, capacity), np.float64)
        self.fill = np.zeros((threads, threads), np.int64)

    @property
    def capacity(self) -> int:
        """Updates a bucket holds."""
        return int(self.keys.shape[2])


_SPLIT = threading.local()


def _split_state(threads: int, bricks: list[int]) -> tuple[_Buckets, list[BrickBatch]]:
    """The calling thread's buckets and one batch a shard (linked to ``bricks[s]`` bricks), kept between calls as
    :func:`_batch` keeps a thread's batch."""
    buckets: _Buckets | None = getattr(_SPLIT, "buckets", None)
    want = max(BUCKET_UPDATES // threads, 1)
    if buckets is None or buckets.fill.shape[0] != threads or buckets.capacity != want:
        buckets = _SPLIT.buckets = _Buckets(threads, want)
    batches: list[BrickBatch | None] = getattr(_SPLIT, "batches", [])
    batches = batches + [None] * (threads - len(batches))
    out = []
    for s in range(threads):
        b = batches[s]
        if b is None or b.loc.size != BATCH_UPDATES:
            b = BrickBatch(BATCH_UPDATES, bricks[s])
        b.link(bricks[s])
        out.append(b)
    _SPLIT.batches = out
    return buckets, out


def _walk_task(
    model: BeamModel,
    beams: Beams,
    r0: int,
    r1: int,
    ib: NDArray[np.int64] | None,
    buckets: _Buckets,
    t: int,
) -> tuple[int, int, int]:
    """Phase 1 on one thread: beams ``r0..r1-1`` into row ``t`` of the buckets (emptied first), growing this
    thread's scratch buffers as the kernel asks; returns its ``(beam, count, code)`` (OK or BUCKET_FULL)."""
    use_bounds = ib is not None
    box = ib if ib is not None else np.zeros(6, np.int64)
    fill = buckets.fill[t]
    fill[:] = 0
    r = r0
    while True:
        keys, p, region = scratch_buffers()
        r, n, code = _walk_share(
            model, beams, r, r1, use_bounds, box, fill.size, keys, p, region, buckets.keys[t], buckets.p[t], fill
        )  # fmt: skip
        if code != NEED_SCRATCH:
            return r, n, code
        scratch_buffers(n)


def _apply_task(
    store: VoxelStore,
    batch: BrickBatch,
    buckets: _Buckets,
    shard: int,
    fusion: tuple[int, float, float, float],
    final: bool,
    flush_first: bool,
) -> None:
    """Phase 2 on one thread: shard ``shard``'s buckets into its store, growing the store and batch as asked; with
    ``flush_first`` the batch is fused before them."""
    method, a, lo, hi = fusion
    box = np.zeros(6, np.int64)
    if flush_first and not batch.empty:
        batch.state[B_FLUSHING] = 1
    t, m = 0, 0
    while True:
        t, m, n, code = _apply_buckets(
            buckets.keys, buckets.p, buckets.fill, shard, t, m, final, store.arrays(), batch.arrays(), method, a,
            lo, hi, box,
        )  # fmt: skip
        if code == OK:
            return
        if code == NEED_FLUSH:
            batch.hold(n)
        elif code != NEED_LINKS:
            store.grow(code)
        batch.link(store.bkey.size)


def _insert_split(
    stores: ShardedStore,
    model: BeamModel,
    beams: Beams,
    fusion: tuple[int, float, float, float],
    ib: NDArray[np.int64] | None,
) -> NDArray[np.int64]:
    """Every beam into ``stores`` of N shards on N threads, each beam walked once (the module's **Split**).

    Round after round: phase 1, thread ``t`` walks the ``t``-th contiguous share of the round's beams into its
    buckets, one a shard; phase 2, thread ``s`` adds bucket ``s`` of thread 0, 1, ... in that order into shard
    ``s``. Where thread ``k``'s share overflows a bucket, the round ends at the beam that overflowed: the buckets
    of the threads after ``k`` are dropped (their beams walked again next round). Returns the counts.
    """
    threads = stores.shards
    pool = _pool(threads)
    buckets, batches = _split_state(threads, [s.bkey.size for s in stores.parts])
    before = [b.counts for b in batches]
    total = beams.reading.size
    per_beam = 64.0  # updates a beam, a first guess the rounds correct
    r = 0
    while r < total:
        # As many beams a thread as its buckets should hold, and no more than an even share of those left.
        share = max(1, min(int(ROUND_FILL * buckets.capacity * threads / per_beam), -(-(total - r) // threads)))
        bounds = [min(total, r + t * share) for t in range(threads + 1)]
        futures = [
            pool.submit(_walk_task, model, beams, bounds[t], bounds[t + 1], ib, buckets, t) for t in range(1, threads)
        ]
        walked = [_walk_task(model, beams, bounds[0], bounds[1], ib, buckets, 0), *[f.result() for f in futures]]
        end = bounds[threads]
        for t, (reached, n, code) in enumerate(walked):
            if code == BUCKET_FULL:
                if reached == bounds[t] and t == 0:
                    # One beam more than a bucket holds: buckets that hold it, then the round again.
                    buckets = _SPLIT.buckets = _Buckets(threads, max(n, 2 * buckets.capacity))
                    end = r
                    break
                buckets.fill[t + 1 :] = 0
                end = reached
                break
        if end == r:
            continue
        applied = int(buckets.fill.sum())
        per_beam = max(1.0, applied / (end - r))
        final = end >= total
        # A batch fills up as its shard's share of the updates comes in, so all shards' batches come due in about
        # the same round; each one fused when it found itself full left the other threads waiting on it, round
        # after round (a fused batch takes several rounds' adding). All are fused first in the round that one
        # might overflow.
        incoming = buckets.fill.sum(axis=0)
        flush = any(b.due(int(k)) for b, k in zip(batches, incoming, strict=True))
        futures2 = [
            pool.submit(_apply_task, stores.parts[s], batches[s], buckets, s, fusion, final, flush)
            for s in range(1, threads)
        ]
        _apply_task(stores.parts[0], batches[0], buckets, 0, fusion, final, flush)
        for f in futures2:
            f.result()
        r = end
    done = [np.subtract(b.counts, c0) for b, c0 in zip(batches, before, strict=True)]
    for s, b in enumerate(batches):
        if b.peak > BATCH_KEEP:
            _SPLIT.batches[s] = None  # as in _insert_shard_grouped: a batch filled this far is not kept
    if buckets.capacity > max(BUCKET_UPDATES // threads, 1):
        _SPLIT.buckets = None  # an outsized beam's buckets: not kept
    return np.asarray(np.sum(done, axis=0), np.int64)


_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def _pool(threads: int) -> ThreadPoolExecutor:
    """This process's pool of ``threads - 1`` helper threads (the caller's thread is the last one).

    Keyed by the process id too: a child forked from a process with a pool (the experiment's workers) inherits
    the pool object but none of its threads, and work handed to it would wait for ever.
    """
    key = (os.getpid(), threads)
    with _POOLS_LOCK:
        pool = _POOLS.get(key)
        if pool is None:
            pool = _POOLS[key] = ThreadPoolExecutor(threads - 1, thread_name_prefix="rescuemap-insert")
        return pool


def insert_beams(
    stores: ShardedStore,
    model: BeamModel,
    beams: Beams,
    fusion: tuple[int, float, float, float],
    ib: NDArray[np.int64] | None,
) -> tuple[int, int]:
    """Fuse every beam of ``beams`` into ``stores`` in order, a thread per shard; returns (updates, new voxels).

    ``fusion`` is ``(code, prior log-odds, lower, upper)`` (:func:`~rescuemap.mapping.fusion.fuse`), ``ib`` the
    index box (i0, j0, k0, i1, j1, k1) outside which voxels are not stored (None: all are).
    """
    stores.arrays()  # the listing of the map is stale from here on
    n = stores.shards
    if n == 1 and _grouped(model, beams):
        done = [_insert_shard(stores.parts[0], 0, 1, model, beams, fusion, ib)]
    elif beams.reading.size >= PARALLEL_FROM and _grouped(model, beams):
        done = [_insert_split(stores, model, beams, fusion, ib)]
    elif n == 1 or beams.reading.size < PARALLEL_FROM:
        done = [_insert_serial(stores, model, beams, fusion, ib)]
    else:
        pool = _pool(n)
        futures = [
            pool.submit(_insert_shard, s, i, n, model, beams, fusion, ib) for i, s in enumerate(stores.parts) if i
        ]
        done = [_insert_shard(stores.parts[0], 0, n, model, beams, fusion, ib), *[f.result() for f in futures]]
    return sum(int(c[0]) for c in done), sum(int(c[1]) for c in done)
