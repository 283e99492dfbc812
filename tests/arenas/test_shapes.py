"""Shapes: exact signed distances, surface samples on the surface with outward normals, containment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from rescuemap.arenas import Box, Capsule, ConvexMesh, Cylinder, Shape, Sphere
from rescuemap.arenas.shapes import rotation_about_z
from rescuemap.errors import ArrayError, ConfigError, PoseError


def _rot(yaw: float, pitch: float) -> np.ndarray:
    c, s = math.cos(pitch), math.sin(pitch)
    rot: np.ndarray = rotation_about_z(yaw) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return rot


SHAPES = [
    Box("box", center=(0.3, -0.2, 0.5), half_size=(0.4, 0.2, 0.1), rotation=_rot(0.4, 0.3)),
    Cylinder("cyl", center=(0, 0.5, 0.2), radius=0.15, half_length=0.6, rotation=_rot(1.0, 1.2)),
    Capsule("cap", center=(-0.4, 0, 0.3), radius=0.1, half_length=0.3, rotation=_rot(-0.5, 0.7)),
    Sphere("ball", center=(0.1, 0.1, 0.1), radius=0.25),
    ConvexMesh("rock", vertices=np.random.default_rng(3).normal(size=(14, 3)) * 0.3 + (0.2, 0.0, 0.3)),
]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_surface_samples_lie_on_the_surface_with_outward_normals(shape: Shape) -> None:
    pts, nrm = shape.sample_surface(0.02, np.random.default_rng(0))
    assert pts.shape == nrm.shape
    assert pts.shape[1] == 3
    np.testing.assert_allclose(shape.signed_distance(pts), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-12)
    eps = 1e-4
    assert np.all(shape.signed_distance(pts + eps * nrm) > 0)
    assert np.mean(shape.signed_distance(pts - eps * nrm) < 0) > 0.99  # edges and corners may differ


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_sample_density_follows_the_area(shape: Shape) -> None:
    s = 0.02
    pts, _ = shape.sample_surface(s, np.random.default_rng(1))
    expected = shape.area() / s**2
    assert 0.8 * expected <= len(pts) <= 1.35 * expected + 40


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_outside_distance_matches_brute_force_over_dense_samples(shape: Shape) -> None:
    rng = np.random.default_rng(2)
    dense, _ = shape.sample_surface(0.004, rng)
    lo, hi = shape.aabb()
    q = rng.uniform(lo - 0.3, hi + 0.3, (300, 3))
    d = shape.signed_distance(q)
    brute, _ = cKDTree(dense).query(q)
    out = d > 0
    assert out.sum() > 50
    # The exact distance can only be below the distance to samples, and by less than the sampling gap.
    assert np.all(d[out] <= brute[out] + 1e-9)
    assert np.all(brute[out] - d[out] < 0.006)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_aabb_contains_the_solid(shape: Shape) -> None:
    pts, _ = shape.sample_surface(0.02, np.random.default_rng(0))
    lo, hi = shape.aabb()
    assert np.all(pts >= lo - 1e-9)
    assert np.all(pts <= hi + 1e-9)


def test_box_as_a_convex_mesh_has_the_same_signed_distance() -> None:
    box = SHAPES[0]
    assert isinstance(box, Box)
    mesh = ConvexMesh("boxmesh", vertices=box.corners())
    q = np.random.default_rng(4).uniform(-1.5, 1.5, (3000, 3))
    np.testing.assert_allclose(mesh.signed_distance(q), box.signed_distance(q), atol=1e-9)
    assert mesh.volume() == pytest.approx(8 * np.prod(box.h))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    st.sampled_from(range(len(SHAPES))),
)
def test_signed_distance_is_1_lipschitz(a: list[float], b: list[float], i: int) -> None:
    shape = SHAPES[i]
    da, db = shape.signed_distance(np.array([a, b]))
    assert abs(da - db) <= np.linalg.norm(np.subtract(a, b)) + 1e-9


def test_analytic_values() -> None:
    box = Box("b", center=(0, 0, 0), half_size=(1, 2, 3))
    np.testing.assert_allclose(box.signed_distance([[2, 0, 0], [0, 0, 0], [2, 3, 0]]), [1, -1, math.sqrt(2)])
    cyl = Cylinder("c", center=(0, 0, 0), radius=1, half_length=2)
    np.testing.assert_allclose(cyl.signed_distance([[3, 0, 0], [0, 0, 5], [0, 0, 0], [4, 0, 6]]), [2, 3, -1, 5])
    cap = Capsule("k", center=(0, 0, 0), radius=0.5, half_length=1)
    np.testing.assert_allclose(cap.signed_distance([[0, 0, 3], [2, 0, 0]]), [1.5, 1.5])
    assert box.contains([[0.9, 1.9, 2.9], [1.1, 0, 0]]).tolist() == [True, False]


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ConfigError, match="half_size must be > 0"):
        Box("b", half_size=(1, 0, 1))
    with pytest.raises(PoseError, match=r"b.rotation is not a rotation \(orthonormal, det \+1\)"):
        Box("b", half_size=(1, 1, 1), rotation=np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(ArrayError, match=r"b.rotation must have shape \(3, 3\), got \(2, 2\)"):
        Box("b", rotation=np.eye(2))
    with pytest.raises(ArrayError, match=r"b.center must have shape \(3,\), got \(2,\)"):
        Box("b", center=(1, 2))
    with pytest.raises(ArrayError, match=r"b\.half_size must be finite, got nan at flat index 1"):
        Box("b", half_size=(1, np.nan, 1))
    with pytest.raises(ArrayError, match=r"m.vertices must be at least 4 points \(n, 3\), got 3"):
        ConvexMesh("m", vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(ArrayError, match=r"m.vertices must have shape \(n, 3\)"):
        ConvexMesh("m", vertices=[[0, 0], [1, 0], [0, 1], [1, 1]])
    with pytest.raises(ConfigError, match="no volume"):
        ConvexMesh("flat", vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    with pytest.raises(ConfigError, match="material"):
        Sphere("s", radius=1.0, material="cheese")
    with pytest.raises(ConfigError, match="spacing_m"):
        SHAPES[0].sample_surface(0.0, np.random.default_rng(0))


def test_rotating_in_pieces_is_bit_identical_to_one_product() -> None:
    from rescuemap.arenas.shapes import _MATMUL_ROWS, _times

    rng = np.random.default_rng(5)
    for n in (0, 1, _MATMUL_ROWS - 1, _MATMUL_ROWS, 3 * _MATMUL_ROWS + 17, 200_003):
        v = rng.uniform(-5.0, 5.0, (n, 3))
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        assert np.array_equal(_times(v, R), v @ R)
        assert np.array_equal(_times(v, R.T), v @ R.T)
