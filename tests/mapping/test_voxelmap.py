import dataclasses
import math
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike

from rescuemap.arenas.synthetic import BoxRoom, raster_poses
from rescuemap.errors import ArrayError, ConfigError, PoseError, ReadingError
from rescuemap.geometry.frames import transform_from
from rescuemap.geometry.grid import centers_of, indices_of, pack_keys
from rescuemap.mapping import sensor_model
from rescuemap.mapping.fusion import Count, make_fusion
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap


def _pose(origin: np.ndarray, direction: ArrayLike) -> np.ndarray:
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    a = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(a, d)
    y /= np.linalg.norm(y)
    return transform_from(np.column_stack([d, y, np.cross(d, y)]), origin)


def _random_readings(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    poses = np.stack([_pose(rng.uniform(-0.3, 0.3, 3), rng.normal(size=3)) for _ in range(n)])
    return poses, rng.uniform(0.2, 2.0, n)


@pytest.fixture(scope="module")
def scan() -> tuple[np.ndarray, np.ndarray]:
    room = BoxRoom()
    poses = raster_poses(SONAR, (0.8, 1.5, 0.0), 0.2)
    return poses, room.read(SONAR, poses, np.random.default_rng(0))


@pytest.mark.parametrize("method", ["dumb", "bayes", "logodds"])
@pytest.mark.parametrize("spec", [SONAR, IR], ids=["sonar", "ir"])
def test_map_equals_a_reference_replay(method: str, spec: SensorSpec) -> None:
    """The compiled store gives what a plain dict replay of reading_voxels + the fusion rule gives."""
    poses, dist = _random_readings(60, seed=1)
    res = 0.05
    m = VoxelMap(res, method, model=None)
    # Insert in small batches, so that the store grows (hash, bricks, pool) between and within calls.
    for i in range(0, 60, 7):
        m.insert_readings(spec, poses[i : i + 7], dist[i : i + 7])
    fusion = make_fusion(method)
    ref: dict[int, float] = {}
    for T, d in zip(poses, dist, strict=True):
        v = reading_voxels(spec, T, d, res, binary=fusion.binary)
        for k, p in zip(v.keys.tolist(), v.p_occupied.tolist(), strict=True):
            seen = k in ref
            ref[k] = float(np.float32(fusion.update([ref.get(k, 0.0)], [seen], [p])[0]))
    keys = np.array(sorted(ref), dtype=np.int64)
    np.testing.assert_array_equal(m.keys, keys)
    np.testing.assert_allclose(m.values, np.array([ref[k] for k in keys.tolist()], np.float32), rtol=1e-6)
    assert m.stats.readings == 60 and m.stats.voxel_updates == sum(
        reading_voxels(spec, T, d, res, binary=fusion.binary).keys.size for T, d in zip(poses, dist, strict=True)
    )


def _surface_distance(p: np.ndarray, room: BoxRoom) -> np.ndarray:
    size = np.array(room.size_m)
    d: np.ndarray = np.minimum(p, size - p).min(axis=1)
    for lo, hi in room.obstacles:
        lo_a, hi_a = np.array(lo), np.array(hi)
        outside = np.linalg.norm(np.maximum(np.maximum(lo_a - p, p - hi_a), 0.0), axis=1)
        inside = np.all((p >= lo_a) & (p <= hi_a), axis=1)
        d = np.minimum(d, np.where(inside, np.minimum(p - lo_a, hi_a - p).min(axis=1), outside))
    return d


@pytest.mark.parametrize(
    ("method", "bounded", "near"),
    [("dumb", False, 0.8), ("logodds", True, 0.8), ({"name": "bayes", "prior": 0.5}, True, 0.8)],
)
def test_scan_of_a_box_room(scan: tuple[np.ndarray, np.ndarray], method: object, bounded: bool, near: float) -> None:
    poses, dist = scan
    m = VoxelMap(0.05, method, bounded_model=bounded, model=None)  # type: ignore[arg-type]
    stats = m.insert_readings(SONAR, poses, dist)
    assert stats.by_status["valid"] == len(dist) and stats.skipped == 0
    # Occupied voxels lie on the true surfaces (walls, floor, ceiling, the two boxes) to within two voxels; the
    # rest are the ends of Region I arcs that a 5-degree beam lays past an oblique surface at a coarse raster.
    d = _surface_distance(m.occupied(0.5), BoxRoom())
    assert np.mean(d < 0.1) >= near
    ahead = poses[np.argmax(poses[:, 0, 0])]  # the pose looking most nearly along +x
    # Free space in front of the robot (1.5 m out, where the beam is wider than a voxel: nearer the apex a
    # cone of voxel centres may hold none of the voxels it crosses).
    assert m.probability_at([ahead[:3, 3] + 1.5 * ahead[:3, 0]])[0] < 0.5


def test_book_model_marks_the_far_beam_edge(scan: tuple[np.ndarray, np.ndarray]) -> None:
    # A documented property of Murphy's Region II: 1 - mean(terms) > 0.5 near the range and beam edges, so a
    # sonar map made with the book's formulas holds occupied voxels in free space; the bounded form does not.
    poses, dist = scan
    book = VoxelMap(0.05, "logodds", model="murphy")
    book.insert_readings(SONAR, poses, dist)
    bounded = VoxelMap(0.05, "logodds", bounded_model=True)
    bounded.insert_readings(SONAR, poses, dist)
    room = BoxRoom()
    assert np.mean(_surface_distance(book.occupied(), room) < 0.1) < 0.5
    assert len(bounded.occupied()) < len(book.occupied())


def test_rep117_readings_counted_and_map_unchanged() -> None:
    poses, _ = _random_readings(5, seed=2)
    m = VoxelMap(0.05)
    stats = m.insert_readings(SONAR, poses, [np.nan, -np.inf, -1.0, 7.0, 1.0])
    assert stats.by_status == {
        "valid": 1, "no_return": 0, "too_close": 1, "invalid": 1, "out_of_range": 2, "too_large": 0
    }  # fmt: skip
    assert stats.skipped == 4
    before = (m.keys.copy(), m.values.copy())
    with pytest.raises(ReadingError, match="reading 1 = nan m is invalid"):
        m.insert_readings(SONAR, poses[:2], [1.0, np.nan], strict=True)
    np.testing.assert_array_equal(m.keys, before[0])
    np.testing.assert_array_equal(m.values, before[1])


def test_no_return_clears_free_space() -> None:
    T = _pose(np.array([0.01, 0.01, 0.01]), [1.0, 0.0, 0.0])
    m = VoxelMap(0.05, "logodds")
    m.insert_reading(IR, T, 2.0)
    assert m.probability_at([[2.0, 0.01, 0.01]])[0] > 0.5
    for _ in range(10):
        m.insert_reading(IR, T, math.inf)  # the obstacle is gone: a no-return carves the whole beam
    assert m.probability_at([[2.0, 0.01, 0.01]])[0] < 0.5
    assert np.all(m.probabilities() <= 0.5)


def test_bad_poses_and_shapes() -> None:
    m = VoxelMap(0.05)
    bad = np.eye(4)
    bad[:3, :3] = 0.0
    with pytest.raises(PoseError, match="sensor pose 0 has a rotation"):
        m.insert_reading(SONAR, bad, 1.0)
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(PoseError, match="not finite"):
        m.insert_reading(SONAR, nan, 1.0)
    far = np.eye(4)
    far[0, 3] = 1e9
    with pytest.raises(PoseError, match="addressable grid"):
        m.insert_reading(SONAR, far, 1.0)
    with pytest.raises(ArrayError, match=r"sensor2world must have shape \(2, 4, 4\), got \(4, 4\)"):
        m.insert_readings(SONAR, np.eye(4), [1.0, 2.0])
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(PoseError, match=r"sensor pose 2 has a rotation .* det \+1"):
        m.insert_readings(SONAR, np.stack([np.eye(4), np.eye(4), mirror]), [1.0, 1.0, 1.0])
    projective = np.eye(4)
    projective[3, 0] = 0.5
    with pytest.raises(PoseError, match=r"sensor pose 1 has a last row other than \(0, 0, 0, 1\)"):
        m.insert_readings(SONAR, np.stack([np.eye(4), projective]), [1.0, 1.0])
    assert len(m) == 0


@pytest.mark.parametrize("res", [0.0, -0.02, float("nan"), 2.0, "a"])
def test_bad_resolution(res: object) -> None:
    with pytest.raises(ConfigError, match="resolution_m"):
        VoxelMap(res)  # type: ignore[arg-type]


def test_float32_and_lists_accepted() -> None:
    T = _pose(np.array([0.01, 0.02, 0.03]), [1.0, 0.3, 0.1])
    a = VoxelMap(0.05)
    a.insert_reading(SONAR, T.astype(np.float32), np.float32(1.5))  # type: ignore[arg-type]  # float32 on purpose
    b = VoxelMap(0.05)
    b.insert_readings(SONAR, [T.tolist()], [1.5])
    assert len(a) > 0 and len(b) == len(a)


def test_bounds_keep_the_in_bounds_part() -> None:
    T = _pose(np.array([0.01, 0.01, 0.01]), [1.0, 0.0, 0.0])
    m = VoxelMap(0.05, bounds_m=((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)))
    m.insert_reading(IR, T, 3.0)
    c = m.centers()
    assert c[:, 0].max() < 1.0 and c[:, 0].min() < 0.1 and len(m) == 20
    with pytest.raises(ConfigError, match="bounds_m"):
        VoxelMap(0.05, bounds_m=((0.0, 0.0, 0.0), (0.0, 1.0, 1.0)))


def test_queries(scan: tuple[np.ndarray, np.ndarray]) -> None:
    poses, dist = scan
    m = VoxelMap(0.05, "bayes")
    m.insert_readings(SONAR, poses, dist)
    c, p = m.query_box([1.0, 1.0, 0.0], [2.0, 2.0, 0.5])
    assert c.shape[0] == p.shape[0] > 0
    assert np.all((c >= [1.0, 1.0, 0.0]) & (c <= [2.0, 2.0, 0.5]))
    c2, p2 = m.query_probability(0.2, 0.6)
    assert np.all((p2 > 0.2) & (p2 <= 0.6))
    np.testing.assert_allclose(m.probability_at(c2), p2)
    assert math.isnan(m.probability_at([[50.0, 50.0, 50.0]])[0])
    with pytest.raises(ArrayError, match="box corners must have lo <= hi"):
        m.query_box([1, 1, 1], [0, 0, 0])
    with pytest.raises(ArrayError, match=r"hi_m must have shape \(3,\)"):
        m.query_box([1, 1, 1], [2, 2])


def test_update_voxels_directly() -> None:
    m = VoxelMap(0.05, "dumb")
    keys = pack_keys([[0, 0, 0], [1, 0, 0]])
    m.update_voxels(keys, [1.0, 0.0])
    m.update_voxels(keys[:1], [0.0])
    np.testing.assert_allclose(m.probabilities(), [0.5, 0.0])
    with pytest.raises(ArrayError, match="at most once"):
        m.update_voxels([keys[0], keys[0]], [0.1, 0.2])
    with pytest.raises(ArrayError, match=r"\[0, 1\]"):
        m.update_voxels(keys, [1.5, 0.0])
    with pytest.raises(ArrayError, match=r"p_occupied must have shape \(2,\), got \(1,\)"):
        m.update_voxels(keys, [0.5])


# -- files -------------------------------------------------------------------------------------------------


@pytest.fixture
def small_map() -> VoxelMap:
    poses, dist = _random_readings(20, seed=5)
    m = VoxelMap(0.05, {"name": "bayes", "prior": 0.5}, metadata={"position": 2, "sensor": "sonar"})
    m.insert_readings(SONAR, poses, dist)
    return m


def test_save_load_round_trip(small_map: VoxelMap, tmp_path: Path) -> None:
    keys_before = small_map.keys.copy()
    path = small_map.save(tmp_path / "m.npz")
    np.testing.assert_array_equal(small_map.keys, keys_before)  # saving never changes the map
    loaded = VoxelMap.load(path)
    assert loaded == small_map
    assert loaded.metadata == {"position": 2, "sensor": "sonar"} and loaded.fusion == small_map.fusion
    # A changed voxel makes two maps unequal.
    loaded.update_voxels(loaded.keys[:1], [0.9])
    assert loaded != small_map
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary file left behind


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(st.integers(-50, 50), st.integers(-50, 50), st.integers(-50, 50)), unique=True,
                min_size=0, max_size=200), st.sampled_from(["dumb", "bayes", "logodds"]))  # fmt: skip
def test_load_of_save_is_identity(ijk: list[tuple[int, int, int]], method: str) -> None:
    import tempfile

    m = VoxelMap(0.02, method)
    if ijk:
        m.update_voxels(pack_keys(np.array(ijk)), np.linspace(0.01, 0.99, len(ijk)))
    with tempfile.TemporaryDirectory() as d:
        assert VoxelMap.load(m.save(Path(d) / "x.npz")) == m


def test_memory_accounting(scan: tuple[np.ndarray, np.ndarray]) -> None:
    poses, dist = scan
    m = VoxelMap(0.02, "logodds")
    m.insert_readings(SONAR, poses, dist)
    # 4 bytes of value per voxel, plus the segments' spare room and the bricks' bookkeeping (mapping.store).
    assert 4.0 < m.nbytes / len(m) <= 8.0


# -- parity with OctoMap -----------------------------------------------------------------------------------


def test_ir_lines_match_octomap_ray_traversal() -> None:
    """With the error band at zero, a line marks free and occupied exactly the voxels OctoMap does.

    Tolerance at voxel boundaries: a ray may pass within rounding of a voxel edge or corner, where the two
    traversals may break the tie differently; we allow a mismatch only for rays whose end point lies within
    1e-6 m of a voxel face (none occur with these seeds) and require every other ray to match exactly.
    """
    pyoctomap = pytest.importorskip("pyoctomap")
    res = 0.05
    rng = np.random.default_rng(11)
    spec = IR.ideal()
    exact = 0
    n = 150
    for _ in range(n):
        origin = rng.uniform(-1.0, 1.0, 3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        A = rng.uniform(0.3, 4.5)
        end = origin + A * d
        tree = pyoctomap.OcTree(res)
        tree.insertPointCloud(end[None].astype(np.float64), origin.astype(np.float64), max_range=-1.0)
        occ: set[int] = set()
        free: set[int] = set()
        for leaf in tree.begin_leafs():
            c = np.array(leaf.getCoordinate())
            key = int(pack_keys(indices_of(c, res))[0])
            (occ if tree.isNodeOccupied(tree.search(c)) else free).add(key)
        v = reading_voxels(spec, _pose(origin, d), A, res)
        ours_occ = set(v.keys[v.region == 1].tolist())
        ours_free = set(v.keys[v.region == 2].tolist())
        if ours_occ == occ and ours_free == free:
            exact += 1
        else:
            frac = np.abs(end / res - np.round(end / res))
            assert frac.min() < 2e-5, f"mismatch away from a voxel boundary for a ray from {origin} to {end}"
    assert exact >= n - 2
    # Our voxel centres are OctoMap's leaf centres.
    centre = centers_of(indices_of([[0.07, -0.03, 0.11]], res), res)[0]
    np.testing.assert_allclose(centre, [0.075, -0.025, 0.125])


@pytest.mark.parametrize("method", ["dumb", "bayes"])
def test_mixed_readings_equal_one_call_per_reading(method: str) -> None:
    """insert_mixed gives the map of the same readings inserted one at a time, in the same order."""
    poses, dist = _random_readings(40, seed=4)
    which = np.random.default_rng(4).integers(0, 2, 40)
    dist[5] = np.inf  # a no-return among them
    specs = [SONAR, IR]
    one = VoxelMap(0.05, method)
    for T, d, w in zip(poses, dist, which, strict=True):
        one.insert_reading(specs[w], T, d)
    mixed = VoxelMap(0.05, method)
    st = mixed.insert_mixed(specs, which, poses, dist)
    assert mixed == one
    assert st.readings == 40 and st.voxel_updates == one.stats.voxel_updates
    assert st.by_status["no_return"] == 1


def test_mixed_readings_bad_input() -> None:
    m = VoxelMap(0.05)
    T = np.stack([np.eye(4)] * 2)
    with pytest.raises(ArrayError, match="sensor indices must lie in"):
        m.insert_mixed([SONAR, IR], [0, 2], T, [1.0, 1.0])
    with pytest.raises(ArrayError, match="one integer sensor index per reading"):
        m.insert_mixed([SONAR, IR], [0.0, 1.0], T, [1.0, 1.0])
    with pytest.raises(ReadingError, match="ir reading 1 = nan m is invalid"):
        m.insert_mixed([SONAR, IR], [0, 1], T, [1.0, float("nan")], strict=True)
    assert len(m) == 0


@pytest.mark.parametrize("spec", [SONAR, IR], ids=["sonar", "ir"])
def test_a_reading_s_own_error_replaces_the_error_curve(spec: SensorSpec) -> None:
    """error_m = E given per reading equals a sensor whose curve gives that E; NaN keeps the curve."""
    poses, dist = _random_readings(12, seed=9)
    wider = dataclasses.replace(spec, max_error_m=3 * spec.max_error_m)
    want = VoxelMap(0.05, "logodds")
    want.insert_readings(wider, poses[:6], dist[:6])
    want.insert_readings(spec, poses[6:], dist[6:])
    got = VoxelMap(0.05, "logodds")
    own = np.concatenate([3 * spec.max_error_m * dist[:6] / spec.max_range_m, np.full(6, np.nan)])
    got.insert_readings(spec, poses, dist, error_m=own)
    assert got == want
    plain = VoxelMap(0.05, "logodds")
    plain.insert_readings(spec, poses, dist)
    assert got != plain
    with pytest.raises(ArrayError, match=r"error_m needs one finite error >= 0 .* reading 0 is -"):
        got.insert_readings(spec, poses, dist, error_m=-own)
    with pytest.raises(ArrayError, match=r"error_m must have shape \(12,\), got \(3,\)"):
        got.insert_readings(spec, poses, dist, error_m=own[:3])


@pytest.mark.parametrize(("method", "errorless"), [("bayes", False), ("dumb", True)])
@pytest.mark.parametrize("spec", [SONAR, IR], ids=["sonar", "ir"])
def test_a_count_map_holds_the_readings_of_each_voxel(method: str, errorless: bool, spec: SensorSpec) -> None:
    poses, dist = _random_readings(30, seed=6)
    m = VoxelMap(0.05, method)
    m.insert_readings(spec, poses, dist)
    c = VoxelMap(0.05, Count(errorless=errorless))
    c.insert_readings(spec, poses, dist)
    np.testing.assert_array_equal(c.keys, m.keys)  # the same voxels as the map it counts for
    tally: dict[int, int] = {}
    for T, d in zip(poses, dist, strict=True):
        for k in reading_voxels(spec, T, d, 0.05, binary=errorless).keys.tolist():
            tally[k] = tally.get(k, 0) + 1
    np.testing.assert_array_equal(c.values, [tally[k] for k in c.keys.tolist()])
    with pytest.raises(ConfigError, match="numbers of readings, not probabilities"):
        c.probabilities()


def test_readings_larger_than_the_scratch_buffers(monkeypatch: pytest.MonkeyPatch) -> None:
    """A reading with more voxels than the thread's buffers hold makes them grow; nothing is lost or doubled."""
    monkeypatch.setattr(sensor_model, "SCRATCH_VOXELS", 64)
    poses, dist = _random_readings(6, seed=12)
    got: list[VoxelMap] = []

    def build() -> None:  # in a new thread: its buffers start at SCRATCH_VOXELS
        m = VoxelMap(0.02, "bayes")
        m.insert_readings(SONAR, poses, dist)
        got.append(m)

    t = threading.Thread(target=build)
    t.start()
    t.join()
    want = VoxelMap(0.02, "bayes")
    for T, d in zip(poses, dist, strict=True):
        want.insert_reading(SONAR, T, d)
    assert got[0] == want and len(want) > 64


@pytest.mark.slow
@pytest.mark.parametrize(
    ("method", "voxels", "built", "again"),
    [
        ("dumb", 1073390, "be7b3c7b1182c401", "82dddcaf8e2781b1"),
        ("bayes", 1104928, "02aeb8f8290ca942", "620cd94667d5c0e0"),
        ("logodds", 1104928, "e505356a0229e067", "32a96b24a42a0084"),
    ],
)
def test_the_raster_scan_s_map_is_pinned_to_the_bit(method: str, voxels: int, built: str, again: str) -> None:
    """The thesis's raster scan of the box room at 0.02 m (5,184 sonar readings, the bench's sonar workload), built
    and then inserted again into the built map, on one thread and on two: keys and value bytes are those session
    6's code built (with its default model, ``bounded``), so that a faster insertion path has to build the same map
    to the bit."""
    import hashlib

    poses = raster_poses(SONAR, (0.8, 1.5, 0.0), SONAR.half_angle_rad)
    dist = BoxRoom().read(SONAR, poses, np.random.default_rng(0))
    for threads in (1, 2):
        m = VoxelMap(0.02, method, model="bounded", threads=threads)
        digests = []
        for _ in range(2):
            m.insert_readings(SONAR, poses, dist)
            digests.append(hashlib.sha256(m.keys.tobytes() + m.values.tobytes()).hexdigest()[:16])
        assert (len(m), digests) == (voxels, [built, again])


@pytest.mark.parametrize("threads", [1, 2])
def test_probability_at_names_a_point_outside_the_grid_wherever_it_comes(threads: int) -> None:
    """The store checks each point as it looks it up (no bounds pass before): a point beyond the grid, first or
    last, is an ArrayError naming the grid's extent; the points inside still read as before."""
    m = VoxelMap(0.05, "logodds", threads=threads)
    m.update_voxels(pack_keys(indices_of(np.array([[1.0, 0.0, 0.3]]), 0.05)), [0.9])
    inside = np.array([[1.0, 0.0, 0.3], [2.0, 0.0, 0.3]])
    p = m.probability_at(inside)
    assert p[0] == pytest.approx(0.9) and np.isnan(p[1])
    far = 1.0e6  # beyond +-52 km at 0.05 m
    for bad in ([[far, 0.0, 0.0], *inside.tolist()], [*inside.tolist(), [0.0, 0.0, -far]]):
        with pytest.raises(ArrayError, match="outside the addressable grid"):
            m.probability_at(np.array(bad))
