"""Insertion on several threads: the same map, bit for bit, as on one (mapping/insert.py)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ray_poses import poses_along as _poses

from rescuemap.errors import ConfigError
from rescuemap.mapping import insert
from rescuemap.mapping.insert import default_threads
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.store import ShardedStore
from rescuemap.mapping.voxelmap import VoxelMap


def _same_bits(a: VoxelMap, b: VoxelMap) -> None:
    np.testing.assert_array_equal(a.keys, b.keys)
    assert a.values.tobytes() == b.values.tobytes()


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 200),
    threads=st.integers(2, 4),
    method=st.sampled_from(["dumb", "bayes", "logodds"]),
    spread=st.floats(0.0, 1.5),
)
def test_threads_give_the_serial_map_bit_for_bit(seed: int, n: int, threads: int, method: str, spread: float) -> None:
    """Random poses and readings of both sensors, in random batches: N threads build the serial map exactly."""
    rng = np.random.default_rng(seed)
    poses = _poses(rng.uniform(-spread, spread, (n, 3)), rng.normal(size=(n, 3)))
    dist = rng.uniform(0.1, 3.0, n)
    dist[rng.random(n) < 0.1] = np.inf  # some no-returns
    sensor = rng.integers(0, 2, n)
    cuts = np.sort(rng.integers(0, n + 1, 3))
    serial = VoxelMap(0.05, method, threads=1)
    parallel = VoxelMap(0.05, method, threads=threads)
    for lo, hi in zip([0, *cuts], [*cuts, n], strict=True):
        for m in (serial, parallel):
            m.insert_mixed([SONAR, IR], sensor[lo:hi], poses[lo:hi], dist[lo:hi])
    _same_bits(serial, parallel)
    assert parallel.stats.to_dict() == serial.stats.to_dict()
    assert len(parallel) == len(serial)
    probe = serial.centers()[:: max(1, len(serial) // 50)]
    np.testing.assert_array_equal(parallel.probability_at(probe), serial.probability_at(probe))


def test_a_large_batch_takes_the_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    """Past PARALLEL_FROM line beams the shards' updates go to threads of their own (the split insertion's
    phase 2, one round here); the map does not change."""
    rng = np.random.default_rng(3)
    poses = _poses(np.zeros((300, 3)), rng.normal(size=(300, 3)))
    dist = rng.uniform(0.3, 4.0, 300)
    want = VoxelMap(0.02, "logodds", threads=1)
    want.insert_readings(IR, poses, dist)
    seen: list[str] = []
    run = insert._apply_task

    def spy(*args: object) -> object:
        import threading

        seen.append(threading.current_thread().name)
        return run(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(insert, "_apply_task", spy)
    got = VoxelMap(0.02, "logodds", threads=3)
    got.insert_readings(IR, poses, dist)
    _same_bits(got, want)
    assert len(seen) == 3 and sum(name.startswith("rescuemap-insert") for name in seen) == 2
    # Every shard holds some of the bricks: the owner function spreads them.
    assert all(len(s) > 0 for s in got._store.parts)


def test_copy_save_and_load_keep_the_map(tmp_path: object) -> None:
    rng = np.random.default_rng(5)
    poses = _poses(np.zeros((100, 3)), rng.normal(size=(100, 3)))
    m = VoxelMap(0.05, "bayes", threads=2)
    m.insert_readings(IR, poses, rng.uniform(0.3, 4.0, 100))
    path = m.save(tmp_path / "m.npz")  # type: ignore[operator]
    for other in (m.copy(), VoxelMap.load(path, threads=1), VoxelMap.load(path, threads=3)):
        _same_bits(other, m)
    one = VoxelMap.load(path, threads=1)
    one.insert_readings(IR, poses[:10], np.full(10, 1.0))
    m.insert_readings(IR, poses[:10], np.full(10, 1.0))
    _same_bits(one, m)


def test_sharded_store_lists_and_looks_up_across_shards() -> None:
    keys = np.sort(np.random.default_rng(0).choice(1 << 40, 5000, replace=False)).astype(np.int64)
    vals = np.arange(keys.size, dtype=np.float32)
    s = ShardedStore.from_sorted(keys, vals, 3)
    assert s.shards == 3 and len(s) == keys.size and all(len(p) > 1000 for p in s.parts)
    k, v = s.sorted_items()
    np.testing.assert_array_equal(k, keys)
    np.testing.assert_array_equal(v, vals)
    np.testing.assert_array_equal(s.lookup(keys[::-1].copy()), vals[::-1])
    assert np.isnan(s.lookup(np.array([keys[0] + 1 if keys[1] != keys[0] + 1 else keys[0] + 2]))[0])


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True])
def test_bad_threads(bad: object) -> None:
    with pytest.raises(ConfigError, match="threads must be a whole number >= 1"):
        VoxelMap(0.05, threads=bad)  # type: ignore[arg-type]


def test_default_threads_are_the_cores_we_may_use() -> None:
    import os

    assert default_threads() == len(os.sched_getaffinity(0))
    assert VoxelMap(0.05).threads == default_threads()


def _build_in_child(n: int) -> int:
    rng = np.random.default_rng(4)
    m = VoxelMap(0.05, "logodds", threads=2)
    m.insert_readings(IR, _poses(np.zeros((n, 3)), rng.normal(size=(n, 3))), rng.uniform(0.3, 2.0, n))
    return len(m)


def test_a_forked_child_inserts_on_threads_of_its_own() -> None:
    """A child forked after the parent's pool started (the experiment's workers) gets a pool of its own: the
    parent's threads are not in it, and work handed to them would never finish."""
    import multiprocessing

    n = 2 * insert.PARALLEL_FROM
    want = _build_in_child(n)  # the parent's pool now exists
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.apply_async(_build_in_child, (n,)).get(timeout=120) == want
