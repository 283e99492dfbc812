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
    fusion: object = {"name": "logodds", "clamp_min": clamps[0], "clamp_max": clamps[1]} if method == "logodds" else method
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
