import math
from typing import TypedDict

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ArrayError, ConfigError, ReadingError
from rescuemap.geometry.frames import transform_from
from rescuemap.geometry.grid import centers_of, indices_of, pack_keys, unpack_keys
from rescuemap.mapping.sensor_model import occupancy, reading_voxels
from rescuemap.mapping.sensors import IR, SONAR, ReadingStatus, SensorSpec


class Beam(TypedDict):
    """The keyword arguments of :func:`occupancy` that describe a reading and its beam."""

    reading: float
    tolerance: float
    max_range: float
    half_angle: float


MURPHY: Beam = {"reading": 6.0, "tolerance": 0.5, "max_range": 10.0, "half_angle": math.radians(15)}


def test_murphy_worked_examples() -> None:
    # Murphy, Introduction to AI Robotics, 11.3: the book prints 0.83/0.17 and 0.52.
    p, region = occupancy([3.5, 6.0], [0.0, math.radians(5)], **MURPHY)
    assert region.tolist() == [2, 1]
    assert 1.0 - p[0] == pytest.approx(0.825)
    assert p[0] == pytest.approx(0.175)
    assert p[1] == pytest.approx(0.52267, abs=1e-5)


def test_regions_and_unknown() -> None:
    p, region = occupancy([5.49, 5.5, 6.5, 6.51], 0.0, **MURPHY)
    assert region.tolist() == [2, 1, 1, 3]
    assert math.isnan(p[3])
    p, region = occupancy(1.0, math.radians(16), **MURPHY)  # outside the beam
    assert region == 3 and math.isnan(p)


def test_line_angular_term() -> None:
    args: Beam = {"reading": 2.0, "tolerance": 0.1, "max_range": 5.0, "half_angle": 0.0}
    p_axis, _ = occupancy([1.0, 2.0], 0.0, **args)
    p_zero, _ = occupancy([1.0, 2.0], 0.0, angular_term=False, **args)
    # Axis reading: the term is 1 -> free P = 1 - (0.8 + 1)/2 = 0.1; occupied = (0.6 + 1)/2 * 0.98.
    np.testing.assert_allclose(p_axis, [0.1, 0.8 * 0.98])
    # The thesis's literal wording (term zero) puts Region I below 0.5: kept as an option, documented.
    np.testing.assert_allclose(p_zero, [0.6, 0.3 * 0.98])


def test_bad_arguments() -> None:
    with pytest.raises(ReadingError, match="reading"):
        occupancy(1.0, 0.0, reading=float("nan"), tolerance=0.1, max_range=5.0, half_angle=0.1)
    with pytest.raises(ConfigError, match="max_range"):
        occupancy(1.0, 0.0, reading=1.0, tolerance=0.1, max_range=0.0, half_angle=0.1)
    with pytest.raises(ArrayError, match="r must be finite"):
        occupancy(-1.0, 0.0, reading=1.0, tolerance=0.1, max_range=5.0, half_angle=0.1)


def _pose(origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    d = direction / np.linalg.norm(direction)
    a = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(a, d)
    y /= np.linalg.norm(y)
    return transform_from(np.column_stack([d, y, np.cross(d, y)]), origin)


def _brute_cone(origin: np.ndarray, d: np.ndarray, beta: float, rmax: float, res: float) -> set[int]:
    lo = indices_of(origin - rmax, res)[0]
    hi = indices_of(origin + rmax, res)[0]
    grid = np.stack(np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij"), -1)
    ijk = grid.reshape(-1, 3)
    v = centers_of(ijk, res) - origin
    r = np.linalg.norm(v, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ca = np.where(r > 0, v @ d / r, 1.0)
    inside = (r <= rmax) & (ca >= math.cos(beta))
    return set(pack_keys(ijk[inside]).tolist())


def test_cone_centres_on_the_axis_get_a_probability() -> None:
    # Along (1, 1, 1) from the origin the voxel centres (n + 1/2)(1, 1, 1) res lie on the axis, where the
    # cosine of the angle can round above 1 (it once gave NaN).
    v = reading_voxels(SONAR, _pose(np.zeros(3), np.ones(3)), 1.0, 0.05)
    assert v.keys.size > 0 and np.all(np.isfinite(v.p_occupied))


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
    st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(0.2, 1.5),
)  # fmt: skip
def test_cone_is_exactly_the_voxel_centres_inside(
    ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, reading: float
) -> None:
    d = np.array([dx, dy, dz])
    if np.linalg.norm(d) < 0.1:
        d = np.array([1.0, 0.0, 0.0])
    d = d / np.linalg.norm(d)
    origin = np.array([ox, oy, oz])
    spec = SensorSpec("sonar", "cone", half_angle_rad=0.2, max_error_m=0.05)
    res = 0.05
    v = reading_voxels(spec, _pose(origin, d), reading, res)
    rmax = reading + float(spec.error_at(reading)) + res / 2
    expected = _brute_cone(origin, d, 0.2, rmax, res)
    got = set(v.keys.tolist())
    assert len(got) == v.keys.size  # each voxel at most once
    diff = got ^ expected
    # Only voxels whose centre sits on the boundary to rounding may differ.
    for key in diff:
        c = centers_of(unpack_keys([key]), res)[0] - origin
        r = np.linalg.norm(c)
        assert abs(r - rmax) < 1e-9 or abs(c @ d / r - math.cos(0.2)) < 1e-9
    assert np.all(np.diff(v.keys) > 0)
    # P(occupied) equals the point-wise formula at the voxel centres.
    c = centers_of(v.ijk, res) - origin
    r = np.linalg.norm(c, axis=1)
    alpha = np.arccos(np.clip(c @ d / np.maximum(r, 1e-300), -1, 1))
    p, region = occupancy(r, alpha, reading=reading, tolerance=rmax - reading, max_range=5.0, half_angle=0.2)
    np.testing.assert_allclose(v.p_occupied, p, atol=1e-7)
    np.testing.assert_array_equal(v.region, region)


_AXES = [
    (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (1.0, 1.0, 0.0), (-1.0, 1.0, 1.0),
    (0.3, -0.2, 0.93), (1e-9, 0.0, 1.0), (0.7, 0.1, -0.05),
]  # fmt: skip


@pytest.mark.parametrize("beta", [SONAR.half_angle_rad, 0.2, 0.6])
@pytest.mark.parametrize("axis", _AXES)
def test_cone_is_the_voxel_centres_inside_along_the_grid_s_axes(axis: tuple[float, float, float], beta: float) -> None:
    """The kernel tests only the columns within rmax tan(beta) of the axis's projection (and, for a beam as narrow
    as the thesis's, runs the brick loop without acos): along axes and diagonals of the grid, with the apex on a
    voxel corner, where those bounds and a column's interval are tightest, it holds every voxel whose centre is
    inside, and the point-wise formula's P."""
    d = np.array(axis) / np.linalg.norm(axis)
    origin = np.array([0.4, -0.2, 0.1])
    spec = SensorSpec("sonar", "cone", half_angle_rad=beta, max_error_m=0.05)
    res = 0.05
    reading = 1.3 if beta < 0.5 else 0.6
    v = reading_voxels(spec, _pose(origin, d), reading, res, model="bounded")
    rmax = reading + float(spec.error_at(reading)) + res / 2
    got = set(v.keys.tolist())
    assert len(got) == v.keys.size
    for key in got ^ _brute_cone(origin, d, beta, rmax, res):
        c = centers_of(unpack_keys([key]), res)[0] - origin
        r = np.linalg.norm(c)
        assert abs(r - rmax) < 1e-9 or abs(c @ d / r - math.cos(beta)) < 1e-9
    c = centers_of(v.ijk, res) - origin
    r = np.linalg.norm(c, axis=1)
    alpha = np.arccos(np.clip(c @ d / np.maximum(r, 1e-300), -1, 1))
    p, region = occupancy(
        r, alpha, reading=reading, tolerance=rmax - reading, max_range=5.0, half_angle=beta, model="bounded"
    )
    np.testing.assert_allclose(v.p_occupied, p, atol=1e-7)
    np.testing.assert_array_equal(v.region, region)
    dumb = reading_voxels(spec, _pose(origin, d), reading, res, binary=True)
    np.testing.assert_array_equal(dumb.p_occupied, np.where(dumb.region == 1, 1.0, 0.0))


@pytest.mark.parametrize(
    ("kind", "voxels", "digest"),
    [
        ("murphy", 58135, "549cabe349e5fb66"),
        ("bounded", 58135, "754f6b1e6ec86dd3"),
        ("spread", 58135, "99a2355e9030bf8b"),
        ("dumb", 56477, "b3f72e965a75be58"),
    ],
)
def test_the_cone_kernel_s_output_is_pinned_to_the_bit(kind: str, voxels: int, digest: str) -> None:
    """81 readings of the thesis's raster scan of the box room at 0.02 m: the voxels, P and regions are those the
    kernel gave before it was vectorised, bit for bit (the digest of the scalar kernel, session 5; for ``spread``,
    the default model, that of session 8's kernel, before it had a brick loop of its own). Only sqrt, division
    and arithmetic enter these models' values (no acos: the beam is narrow; no exp), which IEEE 754 rounds the
    same on every machine; spread adds one ``sin``, of the half angle, the C library's."""
    import hashlib

    from rescuemap.arenas.synthetic import BoxRoom, raster_poses

    scan = raster_poses(SONAR, (0.8, 1.5, 0.0), 4 * SONAR.half_angle_rad)[::4]
    dist = BoxRoom().read(SONAR, raster_poses(SONAR, (0.8, 1.5, 0.0), 4 * SONAR.half_angle_rad),
                          np.random.default_rng(0))[::4]  # fmt: skip
    kw: dict[str, object] = {"binary": True, "ideal": True} if kind == "dumb" else {"model": kind}
    h = hashlib.sha256()
    n = 0
    for pose, reading in zip(scan, dist, strict=True):
        v = reading_voxels(SONAR, pose, float(reading), 0.02, **kw)  # type: ignore[arg-type]
        h.update(v.keys.tobytes() + v.p_occupied.tobytes() + v.region.tobytes())
        n += v.keys.size
    assert (n, h.hexdigest()[:16]) == (voxels, digest)


def test_cone_volume_matches_geometry() -> None:
    # A reading at 4.9 m: the cone (r <= A + E + res/2, alpha <= beta) holds V / res^3 voxels.
    res = 0.02
    v = reading_voxels(SONAR, _pose(np.array([0.013, 0.007, 0.21]), np.array([1.0, 0.4, 0.2])), 4.9, res)
    rmax = 4.9 + float(SONAR.error_at(4.9)) + res / 2
    beta = SONAR.half_angle_rad
    volume = 2.0 * math.pi / 3.0 * rmax**3 * (1.0 - math.cos(beta))  # spherical sector
    assert v.keys.size == pytest.approx(volume / res**3, rel=0.01)
    band = np.count_nonzero(v.region == 1)
    shell = 2.0 * math.pi / 3.0 * (rmax**3 - (rmax - 2 * (rmax - 4.9)) ** 3) * (1.0 - math.cos(beta))
    assert band == pytest.approx(shell / res**3, rel=0.05)


def test_line_voxels_follow_the_segment() -> None:
    res = 0.05
    rng = np.random.default_rng(3)
    for _ in range(50):
        origin = rng.uniform(-1, 1, 3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        A = rng.uniform(0.3, 4.5)
        v = reading_voxels(IR, _pose(origin, d), A, res, ideal=True)
        ijk = v.ijk
        # Face-adjacent steps, from the origin's voxel to the end point's, |di|+|dj|+|dk|+1 voxels.
        assert np.all(np.abs(np.diff(ijk, axis=0)).sum(axis=1) == 1)
        np.testing.assert_array_equal(ijk[0], indices_of(origin, res)[0])
        np.testing.assert_array_equal(ijk[-1], indices_of(origin + A * d, res)[0])
        assert ijk.shape[0] == np.abs(ijk[-1] - ijk[0]).sum() + 1
        assert v.region[-1] == 1 and np.all(v.region[:-1] == 2)
        # Every voxel is crossed by the segment (slab test on its cube).
        lo = ijk * res - 1e-9
        hi = (ijk + 1) * res + 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - origin) / d
            t2 = (hi - origin) / d
        tn = np.nanmax(np.minimum(t1, t2), axis=1)
        tf = np.nanmin(np.maximum(t1, t2), axis=1)
        assert np.all(tn <= tf) and np.all(tf >= 0) and np.all(tn <= A + 1e-9)


def test_no_return_carves_free_only() -> None:
    for spec in (SONAR, IR):
        v = reading_voxels(spec, _pose(np.zeros(3) + 0.01, np.array([1.0, 0.2, 0.1])), math.inf, 0.05)
        assert v.status == ReadingStatus.NO_RETURN
        assert v.keys.size > 0 and np.all(v.region == 2) and np.all(v.p_occupied <= 0.5)
        at_max = reading_voxels(spec, _pose(np.zeros(3) + 0.01, np.array([1.0, 0.2, 0.1])), 5.0, 0.05)
        np.testing.assert_array_equal(at_max.keys, v.keys)


@pytest.mark.parametrize("value", [float("nan"), -float("inf"), -1.0, 6.0])
def test_unusable_readings_give_no_voxels(value: float) -> None:
    v = reading_voxels(SONAR, np.eye(4), value, 0.05)
    assert v.keys.size == 0 and v.status != ReadingStatus.VALID


def test_dumb_values_are_binary() -> None:
    v = reading_voxels(SONAR, _pose(np.zeros(3), np.array([1.0, 0.0, 0.0])), 2.0, 0.05, binary=True)
    assert set(np.unique(v.p_occupied).tolist()) == {0.0, 1.0}
    np.testing.assert_array_equal(v.p_occupied == 1.0, v.region == 1)
