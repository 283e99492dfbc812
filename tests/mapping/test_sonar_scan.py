"""Sonar cones into the map (issue 19 item 4): the faster insertion builds the maps one-by-one insertion builds.

The kernel lists a cone's voxels brick by brick and the store takes a dense brick's run at once and skips an
update that leaves a log-odds value at its clamp; none of that may change a bit of a map.
"""

import hashlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.arenas.synthetic import BoxRoom, raster_poses
from rescuemap.geometry.frames import transform_from
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.fusion import make_fusion
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import SONAR
from rescuemap.mapping.store import DENSE_FROM, MAX_SEGMENT, VoxelStore
from rescuemap.mapping.voxelmap import VoxelMap


def _pose(origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    d = direction / np.linalg.norm(direction)
    a = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(a, d)
    y /= np.linalg.norm(y)
    return transform_from(np.column_stack([d, y, np.cross(d, y)]), origin)


def _replay(method: str, poses: np.ndarray, dist: np.ndarray, res: float, passes: int) -> dict[int, np.float32]:
    """A dict of float32 values fed reading by reading from reading_voxels and the fusion rule."""
    fusion = make_fusion(method)
    ref: dict[int, np.float32] = {}
    for _ in range(passes):
        for T, d in zip(poses, dist, strict=True):
            v = reading_voxels(SONAR, T, float(d), res, binary=fusion.binary, model="default")
            keys = v.keys.tolist()
            seen = np.array([k in ref for k in keys], bool)
            prev = np.array([ref.get(k, np.float32(0.0)) for k in keys], np.float64)
            new = fusion.update(prev, seen, v.p_occupied).astype(np.float32)
            ref.update(zip(keys, new, strict=True))
    return ref


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    method=st.sampled_from(["bayes", "logodds", "dumb"]),
    spread=st.floats(0.05, 1.5),
    no_return=st.floats(0.0, 0.3),
)
def test_a_scan_s_map_is_one_by_one_insertion_to_the_bit(
    seed: int, method: str, spread: float, no_return: float
) -> None:
    """A scan of 70 sonar readings from nearby apexes (cones that overlap, so that bricks turn dense and log-odds
    values reach their clamps), a fifth of a metre to 2.5 m or no return, inserted three times: the map of one
    call per scan, on one thread and on two, is the map of one reading per call, and both are the dict replay
    of reading_voxels and the fusion rule, value bits included."""
    rng = np.random.default_rng(seed)
    n = 70  # past PARALLEL_FROM: two threads insert the scan in parallel
    axes = np.array([1.0, 0.0, 0.0]) + spread * rng.normal(size=(n, 3))
    poses = np.stack([_pose(rng.uniform(-0.05, 0.05, 3), a) for a in axes])
    dist = rng.uniform(0.2, 2.5, n)
    dist[rng.random(n) < no_return] = np.inf
    res = 0.05
    maps = [VoxelMap(res, method, threads=t) for t in (1, 2)]
    one = VoxelMap(res, method, threads=1)
    for _ in range(3):
        for m in maps:
            m.insert_readings(SONAR, poses, dist)
        for T, d in zip(poses, dist, strict=True):
            one.insert_reading(SONAR, T, d)
    ref = _replay(method, poses, dist, res, 3)
    keys = np.array(sorted(ref), np.int64)
    want = np.array([ref[k] for k in keys.tolist()], np.float32)
    for m in (*maps, one):
        np.testing.assert_array_equal(m.keys, keys)
        assert m.values.tobytes() == want.tobytes()
        assert m.stats.voxel_updates == one.stats.voxel_updates


@pytest.mark.parametrize("method", ["bayes", "logodds"])
@pytest.mark.parametrize("per_brick", [40, DENSE_FROM + 60], ids=["sparse", "dense"])
def test_a_value_at_its_clamp_stays_there_to_the_bit(method: str, per_brick: int) -> None:
    """Updates that push a log-odds value at its bound further that way (P below 0.5 at the lower bound, above at
    the upper, and exactly 0.5 at either) store what the fusion rule stores, in a sparse brick and a dense one;
    a P towards the other side moves the value off the bound."""
    fusion = make_fusion(method)
    params = (fusion.code, *fusion.params)
    _, lo, hi = fusion.params
    local = np.argwhere(np.ones((8, 8, 8), bool))[np.random.default_rng(3).permutation(512)[:per_brick]]
    keys = np.sort(pack_keys(local))  # one brick, in ascending local index (a cone's order)
    store = VoxelStore()
    ref = np.zeros(keys.size, np.float32)
    seen = np.zeros(keys.size, bool)
    lower = np.arange(keys.size) < keys.size // 2

    def step(p: np.ndarray) -> None:
        nonlocal ref
        store.apply(keys, p, params, None)
        ref = fusion.update(ref, seen, p).astype(np.float32)
        seen[:] = True
        got_keys, got = store.sorted_items()
        np.testing.assert_array_equal(got_keys, keys)
        assert got.tobytes() == ref.tobytes()

    # Half the voxels driven to the lower bound, half to the upper.
    for _ in range(5):
        step(np.where(lower, 1e-9, 1.0 - 1e-9))
    assert np.all(ref == np.where(lower, np.float32(lo), np.float32(hi)))
    assert int(store.bsize[0]) == (MAX_SEGMENT if per_brick > DENSE_FROM else 48)
    # Further that way, exactly 0.5, then back: each as the fusion rule has it.
    for q in (0.5, 0.3, 1e-6, 0.5):
        step(np.where(lower, q, 1.0 - q))
        assert np.all(ref == np.where(lower, np.float32(lo), np.float32(hi)))
    for q in (0.7, 0.2, 0.6):
        step(np.full(keys.size, q))
    assert not np.any(ref == np.float32(lo)) or method == "bayes"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("method", "voxels", "digests"),
    [
        ("dumb", 1073390, ["be7b3c7b1182c401", "82dddcaf8e2781b1", "c050d7a2625cff60"]),
        ("bayes", 1104928, ["1b1f1526db0b8e9c", "b5f1e1bd90a616f5", "8531e035ef2bbd4d"]),
        ("logodds", 1104928, ["2c66bd2777b1a3c7", "0e30ee0b35102956", "8b0bc647fe35b53e"]),
    ],
)
def test_the_raster_scan_s_default_map_is_pinned_to_the_bit(method: str, voxels: int, digests: list[str]) -> None:
    """The bench's sonar workload (the thesis's raster scan of the box room at 0.02 m, 5,184 readings) with the
    default model, built and inserted again twice (the log-odds values then sit at their clamps), on one thread
    and on two: keys and value bytes are those session 11's code built, before the store skipped the updates
    that leave a clamped value where it is and the kernel skipped the angles nobody reads."""
    poses = raster_poses(SONAR, (0.8, 1.5, 0.0), SONAR.half_angle_rad)
    dist = BoxRoom().read(SONAR, poses, np.random.default_rng(0))
    for threads in (1, 2):
        m = VoxelMap(0.02, method, threads=threads)
        got = []
        for _ in range(3):
            m.insert_readings(SONAR, poses, dist)
            got.append(hashlib.sha256(m.keys.tobytes() + m.values.tobytes()).hexdigest()[:16])
        assert (len(m), got) == (voxels, digests)
