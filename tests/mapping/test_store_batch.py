"""Grouped insertion (updates sorted by brick, each brick grown once a batch): the one-by-one map, bit for bit."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ray_poses import poses_along

from rescuemap.mapping import insert
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap


# monkeypatch sets every constant on each example, so that nothing carries over between them.
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 300),
    res=st.sampled_from([0.02, 0.05, 0.1]),
    clamps=st.tuples(st.floats(0.01, 0.45), st.floats(0.55, 0.999)),
    method=st.sampled_from(["dumb", "bayes", "logodds"]),
    batch=st.sampled_from([64, 1000, 1 << 20]),
    threads=st.integers(1, 3),
    bounded=st.booleans(),
)
def test_grouped_insertion_is_one_by_one_insertion(
    monkeypatch: pytest.MonkeyPatch, seed: int, n: int, res: float, clamps: tuple[float, float], method: str,
    batch: int, threads: int, bounded: bool,
) -> None:  # fmt: skip
    """Random rays and cones from a few origins, in one call through the grouped path (batches small enough to
    flush and grow mid-call), against each reading inserted on its own: the same keys and value bytes."""
    rng = np.random.default_rng(seed)
    poses = poses_along(rng.uniform(-0.3, 0.3, (3, 3))[rng.integers(0, 3, n)], rng.normal(size=(n, 3)))
    dist = rng.uniform(0.05, 2.0, n)
    dist[rng.random(n) < 0.1] = np.inf
    sensor = (rng.random(n) < 0.2).astype(np.int64)
    fusion: object = (
        {"name": "logodds", "clamp_min": clamps[0], "clamp_max": clamps[1]} if method == "logodds" else method
    )
    box = ((-1.0, -1.5, -2.0), (2.0, 1.0, 0.5)) if bounded else None
    monkeypatch.setattr(insert, "GROUPED_FROM", 1)
    monkeypatch.setattr(insert, "PARALLEL_FROM", 1)
    monkeypatch.setattr(insert, "BATCH_UPDATES", batch)
    grouped = VoxelMap(res, fusion, bounds_m=box, threads=threads)  # type: ignore[arg-type]
    grouped.insert_mixed([IR, SONAR], sensor, poses, dist)
    monkeypatch.setattr(insert, "GROUPED_FROM", 10**9)
    one = VoxelMap(res, fusion, bounds_m=box, threads=1)  # type: ignore[arg-type]
    for i in range(n):
        one.insert_mixed([IR, SONAR], sensor[i : i + 1], poses[i : i + 1], dist[i : i + 1])
    np.testing.assert_array_equal(grouped.keys, one.keys)
    assert grouped.values.tobytes() == one.values.tobytes()
    assert grouped.stats.voxel_updates == one.stats.voxel_updates
    assert grouped.stats.new_voxels == one.stats.new_voxels == len(one)


def _one_by_one(res: float, fusion: str, poses: np.ndarray, dist: np.ndarray) -> VoxelMap:
    m = VoxelMap(res, fusion, threads=1)
    for i in range(len(dist)):
        m.insert_readings(IR, poses[i : i + 1], dist[i : i + 1])
    return m


def test_three_rays_through_one_voxel_in_one_batch_keep_their_order(monkeypatch: pytest.MonkeyPatch) -> None:
    """Worked example, 0.1 m voxels, the dumb method (P 1 at a line's end, 0 before it; a seen voxel becomes the
    mean of its value and P). Ray A ends in voxel (6, 0, 0); rays B and C cross it half-way along. In one batch,
    in the order A, B, C, the voxel is 1, then 0.5, then 0.25; in the order C, B, A it would be 0, 0, 0.5."""
    from rescuemap.geometry.grid import pack_keys

    calls: list[int] = []
    grouped = insert._insert_shard_grouped

    def spy(*args: object) -> object:
        calls.append(1)
        return grouped(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(insert, "GROUPED_FROM", 1)
    monkeypatch.setattr(insert, "_insert_shard_grouped", spy)
    origins = np.array([[0.05, 0.05, 0.05], [0.65, -0.45, 0.05], [0.65, 0.05, -0.45]])
    poses = poses_along(origins, np.eye(3))
    dist = np.array([0.6, 1.0, 1.0])
    key = int(pack_keys(np.array([[6, 0, 0]]))[0])

    def value(m: VoxelMap) -> float:
        return float(m.values[np.flatnonzero(m.keys == key)[0]])

    abc = VoxelMap(0.1, "dumb", threads=1)
    abc.insert_readings(IR, poses, dist)
    assert calls == [1]
    assert value(abc) == 0.25
    cba = VoxelMap(0.1, "dumb", threads=1)
    cba.insert_readings(IR, poses[::-1], dist[::-1])
    assert value(cba) == 0.5
    one = _one_by_one(0.1, "dumb", poses, dist)
    np.testing.assert_array_equal(abc.keys, one.keys)
    assert abc.values.tobytes() == one.values.tobytes()


@pytest.mark.parametrize("threads", [1, 2])
def test_bricks_turned_dense_between_batches_take_later_updates_at_once(
    monkeypatch: pytest.MonkeyPatch, threads: int
) -> None:
    """400 rays from one point at 0.02 m in one call, batches of 2,000 updates: the bricks near the origin turn
    dense in an early batch and take the later updates at once, beside the batched ones of sparse bricks; the
    map is the one-by-one map bit for bit."""
    monkeypatch.setattr(insert, "GROUPED_FROM", 1)
    monkeypatch.setattr(insert, "PARALLEL_FROM", 1)
    monkeypatch.setattr(insert, "BATCH_UPDATES", 2000)
    rng = np.random.default_rng(5)
    poses = poses_along(np.tile([0.013, 0.021, 0.034], (400, 1)), rng.normal(size=(400, 3)))
    dist = rng.uniform(0.3, 2.0, 400)
    got = VoxelMap(0.02, {"name": "logodds", "clamp_min": 0.3, "clamp_max": 0.8}, threads=threads)
    got.insert_readings(IR, poses, dist)
    one = VoxelMap(0.02, {"name": "logodds", "clamp_min": 0.3, "clamp_max": 0.8}, threads=1)
    for i in range(len(dist)):
        one.insert_readings(IR, poses[i : i + 1], dist[i : i + 1])
    np.testing.assert_array_equal(got.keys, one.keys)
    assert got.values.tobytes() == one.values.tobytes()
    assert any((p.bsize[: p.bricks] == 512).any() for p in got._store.parts)


def test_a_thread_keeps_its_batch_only_while_calls_fill_little_of_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """The batch a call filled past BATCH_KEEP updates is dropped with the call (it would stay resident)."""
    monkeypatch.setattr(insert, "GROUPED_FROM", 1)
    monkeypatch.setattr(insert, "_BATCH", __import__("threading").local())
    rng = np.random.default_rng(2)
    poses = poses_along(np.zeros((100, 3)), rng.normal(size=(100, 3)))
    dist = rng.uniform(0.3, 1.0, 100)
    m = VoxelMap(0.05, "logodds", threads=1)
    m.insert_readings(IR, poses[:2], dist[:2])
    kept = insert._BATCH.batch
    assert kept is not None and 0 < kept.peak <= insert.BATCH_KEEP
    monkeypatch.setattr(insert, "BATCH_KEEP", kept.peak)
    m.insert_readings(IR, poses, dist)
    assert insert._BATCH.batch is None


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**31 - 1),
    method=st.sampled_from(["dumb", "logodds"]),
    threads=st.integers(1, 2),
    bounded=st.booleans(),
)
def test_rays_of_more_runs_than_the_look_ahead_are_one_by_one(
    monkeypatch: pytest.MonkeyPatch, seed: int, method: str, threads: int, bounded: bool
) -> None:
    """Rays of 3-4.5 m at 0.01 m cross 40-100 bricks each, more than ``store.AHEAD`` runs, so every beam is added
    in several look-ahead stretches, and the store grows (hash, bricks, pool) in the middle of them; the map is
    the one-by-one map bit for bit."""
    from rescuemap.mapping import store
    from rescuemap.mapping.sensor_model import reading_voxels

    rng = np.random.default_rng(seed)
    n = 80
    poses = poses_along(rng.uniform(-0.2, 0.2, (2, 3))[rng.integers(0, 2, n)], rng.normal(size=(n, 3)))
    dist = rng.uniform(3.0, 4.5, n)
    box = ((-2.5, -3.0, -1.0), (3.0, 2.0, 3.5)) if bounded else None
    runs = np.count_nonzero(np.diff(reading_voxels(IR, poses[0], dist[0], 0.01).keys & store.BRICK_MASK)) + 1
    assert runs > store.AHEAD
    monkeypatch.setattr(insert, "GROUPED_FROM", 1)
    monkeypatch.setattr(insert, "PARALLEL_FROM", 1)
    got = VoxelMap(0.01, method, bounds_m=box, threads=threads)
    got.insert_readings(IR, poses, dist)
    monkeypatch.setattr(insert, "GROUPED_FROM", 10**9)
    one = VoxelMap(0.01, method, bounds_m=box, threads=1)
    for i in range(n):
        one.insert_readings(IR, poses[i : i + 1], dist[i : i + 1])
    np.testing.assert_array_equal(got.keys, one.keys)
    assert got.values.tobytes() == one.values.tobytes()
    assert got.stats.voxel_updates == one.stats.voxel_updates
