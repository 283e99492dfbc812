"""The split insertion of a large batch of line beams on several threads (mapping/insert.py, ``_insert_split``):
each beam walked once, the updates handed to their shards' threads, the map the serial one bit for bit."""

from typing import cast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ray_poses import poses_along as _poses

from rescuemap.mapping import insert
from rescuemap.mapping.sensors import IR
from rescuemap.mapping.store import BrickBatch
from rescuemap.mapping.voxelmap import VoxelMap


def _same_bits(a: VoxelMap, b: VoxelMap) -> None:
    np.testing.assert_array_equal(a.keys, b.keys)
    assert a.values.tobytes() == b.values.tobytes()


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    per_call=st.integers(insert.GROUPED_FROM, 200),
    threads=st.integers(2, 3),
    method=st.sampled_from(["dumb", "bayes", "logodds"]),
    spread=st.floats(0.0, 1.5),
    bucket=st.sampled_from([64, 300, 4096, 1 << 18]),
    batch=st.sampled_from([256, 5000, 1 << 20]),
    bounded=st.booleans(),
    calls=st.integers(1, 3),
)
def test_split_gives_the_serial_map_bit_for_bit(
    seed: int,
    per_call: int,
    threads: int,
    method: str,
    spread: float,
    bucket: int,
    batch: int,
    bounded: bool,
    calls: int,
) -> None:
    """Random line beams, with and without bounds, small buckets (a round ends mid-call where one overflows, a
    beam longer than a bucket grows them) and small batches (fused mid-round), over a store that grows from
    empty, in one to three calls: 2 and 3 threads build the one-thread map, values and keys."""
    n = per_call * calls
    rng = np.random.default_rng(seed)
    poses = _poses(rng.uniform(-spread, spread, (n, 3)), rng.normal(size=(n, 3)))
    dist = rng.uniform(0.1, 3.0, n)
    dist[rng.random(n) < 0.1] = np.inf  # some no-returns
    bounds = ((-1.0, -0.8, -0.5), (0.9, 1.2, 0.7)) if bounded else None
    serial = VoxelMap(0.02, method, threads=1, bounds_m=bounds)
    split = VoxelMap(0.02, method, threads=threads, bounds_m=bounds)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(insert, "BUCKET_UPDATES", bucket)
        mp.setattr(insert, "BATCH_UPDATES", batch)
        seen: list[int] = []
        walk = insert._walk_task

        def spy(*args: object) -> object:
            seen.append(1)
            return walk(*args)  # type: ignore[arg-type]

        mp.setattr(insert, "_walk_task", spy)
        for c in range(calls):
            sl = slice(c * per_call, (c + 1) * per_call)
            serial.insert_readings(IR, poses[sl], dist[sl])
            split.insert_readings(IR, poses[sl], dist[sl])
    assert seen  # a batch this size goes through the split path
    _same_bits(serial, split)
    assert split.stats.to_dict() == serial.stats.to_dict()


def _rays_from_one_point(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, VoxelMap]:
    """``n`` rays of 0.3-4 m from the origin in random directions, and their map on one thread."""
    rng = np.random.default_rng(seed)
    poses = _poses(np.zeros((n, 3)), rng.normal(size=(n, 3)))
    dist = rng.uniform(0.3, 4.0, n)
    want = VoxelMap(0.02, "logodds", threads=1)
    want.insert_readings(IR, poses, dist)
    return poses, dist, want


def test_small_buckets_take_many_rounds(monkeypatch: pytest.MonkeyPatch) -> None:
    """Buckets of 500 updates: many rounds, some ending where a thread's bucket overflowed, and the same map."""
    poses, dist, want = _rays_from_one_point(7, 300)
    monkeypatch.setattr(insert, "BUCKET_UPDATES", 1000)
    codes: list[int] = []
    walk = insert._walk_task

    def spy(*args: object) -> tuple[int, int, int]:
        out = walk(*args)  # type: ignore[arg-type]
        codes.append(out[2])
        return out

    monkeypatch.setattr(insert, "_walk_task", spy)
    got = VoxelMap(0.02, "logodds", threads=2)
    got.insert_readings(IR, poses, dist)
    _same_bits(got, want)
    assert len(codes) > 20 and insert.BUCKET_FULL in codes
    assert all(len(s) > 0 for s in got._store.parts)


def test_the_shards_batches_are_fused_in_the_same_round(monkeypatch: pytest.MonkeyPatch) -> None:
    """Batches of 20,000 updates, rounds of at most 2,000 a shard: each round's apply either fuses every shard's
    batch first or none of them, and a round that fuses none leaves every batch room for all that comes to it,
    so that no thread fuses its batch while the other adds (and waits for it at the round's end)."""
    poses, dist, want = _rays_from_one_point(11, 600)
    monkeypatch.setattr(insert, "BUCKET_UPDATES", 2000)
    monkeypatch.setattr(insert, "BATCH_UPDATES", 20_000)
    calls: list[tuple[bool, bool]] = []
    apply = insert._apply_task

    def spy(store: object, batch: object, buckets: object, shard: int, fusion: object, final: bool,
            flush_first: bool) -> None:  # fmt: skip
        b = cast(BrickBatch, batch)
        incoming = int(cast(insert._Buckets, buckets).fill[:, shard].sum())
        calls.append((flush_first, b.due(incoming)))
        apply(store, batch, buckets, shard, fusion, final, flush_first)  # type: ignore[arg-type]

    monkeypatch.setattr(insert, "_apply_task", spy)
    got = VoxelMap(0.02, "logodds", threads=2)
    got.insert_readings(IR, poses, dist)
    _same_bits(got, want)
    # The two threads' calls of a round come one after the other (in either order): the rounds end at barriers.
    rounds = [calls[i : i + 2] for i in range(0, len(calls), 2)]
    assert len(rounds) > 20
    flushed = [r[0][0] for r in rounds]
    assert all(len({f for f, _ in r}) == 1 for r in rounds)  # one decision for every shard
    assert 2 <= sum(flushed) < len(rounds)
    assert not any(due for r in rounds for f, due in r if not f)  # a round that fuses none has room for all
