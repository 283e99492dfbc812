"""Arena true geometry: union surfaces (buried faces dropped), distances, containment, positions."""

from __future__ import annotations

import numpy as np
import pytest

from rescuemap.arenas import Arena, Box, NamedPosition, Sphere
from rescuemap.errors import ArrayError, ConfigError


def _two_boxes() -> Arena:
    shapes = [
        Box("floor", center=(0, 0, -0.05), half_size=(2, 2, 0.05), material="floor", kind="floor"),
        Box("wall", center=(0, 0, 0.5), half_size=(0.05, 1, 0.51), kind="wall"),
        Sphere("ball", center=(1, 1, 0.2), radius=0.2),
    ]
    return Arena("test", 0, "two boxes", shapes, [NamedPosition("1", -1, -1, 0)], extent=(-2, -2, 2, 2))


def test_samples_lie_on_the_union_surface_and_not_in_buried_faces() -> None:
    arena = _two_boxes()
    pts, nrm, owner = arena.sample_surface_with_normals(0.02, np.random.default_rng(0))
    np.testing.assert_allclose(arena.surface_distance(pts), 0.0, atol=1e-9)
    # The wall's foot is inside the floor and the floor under the wall is inside the wall: neither is sampled.
    wall = owner == 1
    assert np.all(pts[wall, 2] >= -1e-9)
    floor_top = (owner == 0) & (np.abs(pts[:, 2]) < 1e-9)
    assert not np.any((np.abs(pts[floor_top, 0]) < 0.05 - 1e-9) & (np.abs(pts[floor_top, 1]) < 1 - 1e-9))
    assert np.all(arena.signed_distance(pts + 1e-4 * nrm) > 0)


def test_signed_distance_exact_outside_and_depth_inside() -> None:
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


def test_positions_and_errors() -> None:
    arena = _two_boxes()
    assert arena.position("1").as_tuple() == (-1, -1, 0)
    with pytest.raises(ConfigError, match="no position '7'; known positions: 1"):
        arena.position("7")
    with pytest.raises(ConfigError, match="must be unique"):
        Arena("x", 0, "", [Sphere("a", radius=1), Sphere("a", radius=2)], [], extent=(0, 0, 1, 1))
    with pytest.raises(ArrayError, match=r"points must have shape \(n, 3\), got \(1, 2\)"):
        arena.contains([[1, 2]])
    with pytest.raises(ArrayError, match="points must be finite, got nan at flat index 0"):
        arena.surface_distance([[np.nan, 0, 0]])
    with pytest.raises(ArrayError, match="points must be an array of float64"):
        arena.contains([[1, 2, 3], [4, 5]])
    assert arena.clearance(-1, -1, 0.4) > 0.5
    assert arena.clearance(0.3, 0, 0.4) < 0


def _near_by_testing_every_point(
    arena: Arena, p: np.ndarray, reach: np.ndarray | float, owner: np.ndarray | None = None
) -> list[tuple[int, np.ndarray]]:
    """``Arena._near`` without the buckets: every point against every solid's box (what it did before)."""
    r = np.broadcast_to(np.asarray(reach, dtype=np.float64), (len(p),))
    out = []
    for i in range(len(arena.shapes)):
        lo, hi = arena.shapes[i].aabb()
        gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
        idx = np.flatnonzero(np.einsum("ij,ij->i", gap, gap) <= r * r)
        if owner is not None:
            idx = idx[owner[idx] != i]
        if idx.size:
            out.append((i, idx))
    return out


def _same_near(a: list[tuple[int, np.ndarray]], b: list[tuple[int, np.ndarray]]) -> bool:
    return [i for i, _ in a] == [i for i, _ in b] and all(
        np.array_equal(x, y) for (_, x), (_, y) in zip(a, b, strict=True)
    )


def test_bucketed_near_finds_exactly_the_points_of_testing_every_point() -> None:
    from rescuemap.arenas import get_arena
    from rescuemap.arenas.arena import _BUCKET_MIN_POINTS

    arena = get_arena("yellow", 0)
    rng = np.random.default_rng(2)
    pts, _, owner = arena.sample_surface_with_normals(0.05, rng)
    lo, hi = arena.bounds()
    # Points a reach off the middle of each face of each box: the edge cases of the bucket range.
    reach = 0.03
    edges = []
    for s in arena.shapes:
        b_lo, b_hi = s.aabb()
        for axis in range(3):
            for value in (b_lo[axis] - reach, b_hi[axis] + reach):
                q = (b_lo + b_hi) / 2
                q[axis] = value
                edges.append(q)
    p = np.vstack([pts, rng.uniform(lo - 0.5, hi + 0.5, (30000, 3)), edges])
    own = np.concatenate([owner, np.full(len(p) - len(owner), -1)])
    assert len(p) >= _BUCKET_MIN_POINTS  # the bucketed path is the one under test
    per_point = rng.uniform(0.0, 0.4, len(p))
    for r in (1e-6, reach, per_point):
        assert _same_near(arena._near(p, r), _near_by_testing_every_point(arena, p, r))
    assert _same_near(arena._near(p, 1e-6, owner=own), _near_by_testing_every_point(arena, p, 1e-6, own))
    # Few points take the direct path, with the same answer.
    few = p[:: len(p) // 500]
    assert len(few) < _BUCKET_MIN_POINTS
    few_reach = per_point[:: len(p) // 500]
    assert _same_near(arena._near(few, few_reach), _near_by_testing_every_point(arena, few, few_reach))


def _with_routes(routes: dict[tuple[str, str], list[tuple[float, float]]]) -> Arena:
    positions = [NamedPosition("1", -1, -1, 0), NamedPosition("2", 1, -1, 0), NamedPosition("3", 1, 1, 0)]
    shapes = [Box("floor", center=(0, 0, -0.05), half_size=(2, 2, 0.05), material="floor", kind="floor")]
    return Arena("routes", 0, "", shapes, positions, extent=(-2, -2, 2, 2), routes=routes)


def test_routes_between_positions_both_ways() -> None:
    arena = _with_routes({("1", "2"): [(0, -1.5), (0.5, -1.5)], ("2", "3"): []})
    assert arena.route("1", "2") == ((0.0, -1.5), (0.5, -1.5))
    assert arena.route("2", "1") == ((0.5, -1.5), (0.0, -1.5))  # the way back, reversed
    assert arena.route("2", "3") == () and arena.route("3", "2") == ()
    assert arena.route("1", "3") is None


def test_routes_must_join_known_positions_through_finite_waypoints() -> None:
    with pytest.raises(ConfigError, match="the route 1 -> 9 names no position '9'"):
        _with_routes({("1", "9"): []})
    with pytest.raises(ArrayError, match=r"route 1 -> 2 must have shape \(n, 2\), got \(1, 3\)"):
        _with_routes({("1", "2"): [(0, 0, 0)]})  # type: ignore[list-item]
    with pytest.raises(ArrayError, match="route 1 -> 2 must be finite"):
        _with_routes({("1", "2"): [(0, np.inf)]})


def test_the_yellow_arena_routes_its_experiment_through_the_doorways() -> None:
    from rescuemap.arenas import get_arena

    yellow = get_arena("yellow")
    # Through W1's doorway (x = 3.6 m, open for 1.0 <= y <= 1.9 m), then through the gap west of W3 (x < 4.8 m).
    assert yellow.route("1", "2") == ((3.25, 1.45), (3.95, 1.45))
    assert yellow.route("2", "3") == ((4.3, 3.6),)
    assert get_arena("orange").route("1", "2") is None
