"""VoxelMap.cast_ray against a brute-force walk, and its errors (mapping/raycast.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ray_poses import poses_along as _poses

from rescuemap.errors import ArrayError, ConfigError
from rescuemap.geometry.grid import centers_of, indices_of, pack_keys
from rescuemap.mapping.fusion import Count
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap


def _walk(m: VoxelMap, o: np.ndarray, d: np.ndarray, rng: float, thr: float) -> tuple[bool, np.ndarray, float]:
    """Brute force: every t where the ray crosses a voxel face, sorted; each stretch's midpoint names a voxel it
    crosses, entered at the stretch's start; the first one above ``thr`` within ``rng``."""
    res = m.resolution_m
    cuts = [np.zeros(1)]
    for a in range(3):
        if d[a] != 0.0:
            planes = np.arange(np.floor((o[a] - rng) / res), np.ceil((o[a] + rng) / res) + 1) * res
            t = (planes - o[a]) / d[a]
            cuts.append(t[(t > 0.0) & (t <= rng)])
    t = np.unique(np.concatenate(cuts))
    mid = np.append(0.5 * (t[:-1] + t[1:]), t[-1] + res / 1000)
    ijk = indices_of(o + mid[:, None] * d, res)
    p = m.probability_at(centers_of(ijk, res))
    above = np.flatnonzero(p > thr)  # NaN (unknown) is never above
    if above.size == 0:
        return False, np.full(3, np.nan), math.nan
    i = int(above[0])
    return True, centers_of(ijk[i], res)[0], float(t[i])


@pytest.mark.parametrize(("method", "thr"), [("logodds", 0.5), ("bayes", 0.7), ("dumb", 0.3)])
def test_cast_ray_equals_a_brute_force_walk(method: str, thr: float) -> None:
    rng = np.random.default_rng(11)
    m = VoxelMap(0.05, method, threads=2)
    poses = _poses(rng.uniform(-0.2, 0.2, (400, 3)), rng.normal(size=(400, 3)))
    m.insert_mixed([SONAR, IR], rng.integers(0, 2, 400), poses, rng.uniform(0.5, 2.5, 400))
    o = rng.uniform(-0.5, 0.5, (300, 3))
    d = rng.normal(size=(300, 3))
    got = m.cast_ray(o, d * rng.uniform(0.1, 10.0, (300, 1)), 3.0, thr)  # any length of direction
    unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    for i in range(300):
        hit, c, t = _walk(m, o[i], unit[i], 3.0, thr)
        assert got.hit[i] == hit
        if hit:
            np.testing.assert_allclose(got.centers_m[i], c, atol=1e-9)
            assert got.distance_m[i] == pytest.approx(t, abs=1e-9)
            assert m.probability_at(got.centers_m[i : i + 1])[0] > thr
        else:
            assert np.isnan(got.centers_m[i]).all() and math.isnan(got.distance_m[i])
    assert 30 < got.hit.sum() < 290  # both outcomes are exercised


def _check_walks(m: VoxelMap, o: np.ndarray, d: np.ndarray, rng: float, thr: float) -> int:
    got = m.cast_ray(o, d, rng, thr)
    for i in range(o.shape[0]):
        hit, c, t = _walk(m, o[i], d[i], rng, thr)
        assert got.hit[i] == hit
        if hit:
            np.testing.assert_allclose(got.centers_m[i], c, atol=1e-9)
            assert got.distance_m[i] == pytest.approx(t, abs=1e-9)
    return int(got.hit.sum())


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    density=st.sampled_from([0.02, 0.3, 0.9, 1.0]),
    thr=st.sampled_from([0.3, 0.5, 0.8]),
    threads=st.integers(1, 3),
)
def test_cast_ray_skips_free_bricks_as_the_walk_does(seed: int, density: float, thr: float, threads: int) -> None:
    """Random sparse and dense bricks, mostly free, a few voxels above the threshold: the walk that passes whole
    bricks with nothing above the threshold finds what the voxel-by-voxel walk finds, also after the map
    changes (new occupied voxels, a decay) between casts."""
    rng = np.random.default_rng(seed)
    m = VoxelMap(0.05, "logodds", threads=threads)
    ijk = np.argwhere(rng.random((24, 24, 24)) < density) - 12
    p = np.where(rng.random(len(ijk)) < 0.01, 0.9, 0.2)
    m.update_voxels(pack_keys(ijk), p)
    o = rng.uniform(-0.4, 0.4, (40, 3))
    d = rng.normal(size=(40, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    _check_walks(m, o, d, 1.0, thr)
    wall = ijk[rng.random(len(ijk)) < 0.05]
    m.update_voxels(pack_keys(wall), np.full(len(wall), 0.97))  # occupied voxels appear in cast-through bricks
    _check_walks(m, o, d, 1.0, thr)
    m.decay_toward_prior(0.5)  # and the values move
    _check_walks(m, o, d, 1.0, thr)


def test_cast_ray_worked_example() -> None:
    """One IR reading along +x to 1.0 m: a ray from the origin stops at the wall's voxel; free space is passed."""
    m = VoxelMap(0.05, "logodds")
    m.insert_reading(IR, _poses(np.array([[0.01, 0.01, 0.01]]), np.array([[1.0, 0.0, 0.0]]))[0], 1.0)
    r = m.cast_ray([0.01, 0.01, 0.01], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], 4.0)
    assert r.hit.tolist() == [True, False]
    wall = m.occupied()
    first = wall[np.argmin(wall[:, 0])]  # the reading's Region I: the nearest occupied voxel of the row
    assert 0.95 < first[0] < 1.05
    np.testing.assert_allclose(r.centers_m[0], first)
    assert r.distance_m[0] == pytest.approx(first[0] - 0.025 - 0.01)  # entered at its near face
    short = m.cast_ray([0.01, 0.01, 0.01], [[1.0, 0.0, 0.0]], 0.8)  # the wall lies beyond the range
    assert not short.hit[0]
    inside = m.cast_ray([1.01, 0.01, 0.01], [[1.0, 0.0, 0.0]], 0.5)  # the origin's own voxel: distance 0
    assert inside.hit[0] and inside.distance_m[0] == 0.0


def test_cast_ray_errors() -> None:
    m = VoxelMap(0.05)
    with pytest.raises(ArrayError, match="directions must not be zero; row 1 is"):
        m.cast_ray([0, 0, 0], [[1, 0, 0], [0, 0, 0]], 1.0)
    with pytest.raises(ArrayError, match=r"directions must have shape"):
        m.cast_ray([0, 0, 0], [1, 0, 0], 1.0)
    with pytest.raises(ArrayError, match=r"origins must have shape \(2, 3\)"):
        m.cast_ray([[0, 0, 0]], [[1, 0, 0], [0, 1, 0]], 1.0)
    with pytest.raises(ConfigError, match="max_range_m must be > 0"):
        m.cast_ray([0, 0, 0], [[1, 0, 0]], 0.0)
    with pytest.raises(ConfigError, match="max_range_m must be finite"):
        m.cast_ray([0, 0, 0], [[1, 0, 0]], math.inf)
    with pytest.raises(ConfigError, match=r"threshold must lie in \[0, 1\)"):
        m.cast_ray([0, 0, 0], [[1, 0, 0]], 1.0, threshold=1.0)
    with pytest.raises(ArrayError, match="addressable grid"):
        m.cast_ray([0, 0, 0], [[1, 0, 0]], 1e9)
    with pytest.raises(ConfigError, match="numbers of readings"):
        VoxelMap(0.05, Count()).cast_ray([0, 0, 0], [[1, 0, 0]], 1.0)
    assert m.cast_ray([0, 0, 0], np.zeros((0, 3)), 1.0).hit.shape == (0,)
