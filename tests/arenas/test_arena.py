"""Arena true geometry: union surfaces (buried faces dropped), distances, containment, positions."""

from __future__ import annotations

import numpy as np
import pytest

from rescuemap.arenas import Arena, Box, NamedPosition, Sphere
from rescuemap.errors import ConfigError


def _two_boxes() -> Arena:
    shapes = [
        Box("floor", center=(0, 0, -0.05), half_size=(2, 2, 0.05), material="floor", kind="floor"),
        Box("wall", center=(0, 0, 0.5), half_size=(0.05, 1, 0.51), kind="wall"),
        Sphere("ball", center=(1, 1, 0.2), radius=0.2),
    ]
    return Arena("test", 0, "two boxes", shapes, [NamedPosition("1", -1, -1, 0)], extent=(-2, -2, 2, 2))


def test_samples_lie_on_the_union_surface_and_not_in_buried_faces():
    arena = _two_boxes()
    pts, nrm, owner = arena.sample_surface_with_normals(0.02, np.random.default_rng(0))
    np.testing.assert_allclose(arena.surface_distance(pts), 0.0, atol=1e-9)
    # The wall's foot is inside the floor and the floor under the wall is inside the wall: neither is sampled.
    wall = owner == 1
    assert np.all(pts[wall, 2] >= -1e-9)
    floor_top = (owner == 0) & (np.abs(pts[:, 2]) < 1e-9)
    assert not np.any((np.abs(pts[floor_top, 0]) < 0.05 - 1e-9) & (np.abs(pts[floor_top, 1]) < 1 - 1e-9))
    assert np.all(arena.signed_distance(pts + 1e-4 * nrm) > 0)


def test_signed_distance_exact_outside_and_depth_inside():
    arena = _two_boxes()
    q = np.random.default_rng(1).uniform((-2, -2, -0.2), (2, 2, 1.2), (20000, 3))
    d = arena.signed_distance(q)
    brute = np.min([s.signed_distance(q) for s in arena.shapes], axis=0)
    out = brute > 0
    np.testing.assert_allclose(d[out], brute[out], atol=1e-12)
    inside = arena.contains(q)
    assert np.array_equal(inside, brute <= 0)
    assert np.all(d[inside] <= 0)
    assert arena.signed_distance([[0, 0, 0.5]])[0] == pytest.approx(-0.05)


def test_positions_and_errors():
    arena = _two_boxes()
    assert arena.position("1").as_tuple() == (-1, -1, 0)
    with pytest.raises(ConfigError, match="no position '7'; known positions: 1"):
        arena.position("7")
    with pytest.raises(ConfigError, match="must be unique"):
        Arena("x", 0, "", [Sphere("a", radius=1), Sphere("a", radius=2)], [], extent=(0, 0, 1, 1))
    with pytest.raises(ConfigError, match=r"shape \(n, 3\)"):
        arena.contains([[1, 2]])
    with pytest.raises(ConfigError, match="finite"):
        arena.surface_distance([[np.nan, 0, 0]])
    assert arena.clearance(-1, -1, 0.4) > 0.5
    assert arena.clearance(0.3, 0, 0.4) < 0
