"""The arena library: names, seeds, required positions kept clear, victims, true geometry of each arena."""

from __future__ import annotations

import numpy as np
import pytest

from rescuemap.arenas import (
    REQUIRED_POSITIONS,
    ROBOT_KEEPOUT_RADIUS_M,
    describe_arena,
    get_arena,
    list_arenas,
)
from rescuemap.errors import ConfigError

NAMES = ("yellow", "orange", "red")


def test_list_and_describe() -> None:
    assert list_arenas() == NAMES
    for n in NAMES:
        assert describe_arena(n)


def test_unknown_arena_and_bad_seed() -> None:
    with pytest.raises(ConfigError, match="unknown arena 'purple'; known arenas: yellow, orange, red"):
        get_arena("purple")
    with pytest.raises(ConfigError, match="arena seed"):
        get_arena("yellow", -1)
    with pytest.raises(ConfigError, match="arena seed"):
        get_arena("yellow", 1.5)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", NAMES)
def test_required_positions_and_victims(name: str) -> None:
    arena = get_arena(name)
    for p in REQUIRED_POSITIONS:
        assert p in arena.positions
    assert 1 <= len(arena.victims) <= 3
    for v in arena.victims:
        assert v.shape_names
        assert all(arena.shape(s).kind == "victim" for s in v.shape_names)
    x0, y0, x1, y1 = arena.extent
    assert (x1 - x0) >= 6
    assert (y1 - y0) >= 5  # a few rooms of a NIST arena


@pytest.mark.parametrize("name", NAMES)
def test_seed_moves_debris_but_never_the_positions(name: str) -> None:
    a, b, c = get_arena(name, 0), get_arena(name, 0), get_arena(name, 7)
    assert [s.name for s in a.shapes] == [s.name for s in b.shapes]
    debris_a = np.vstack([s.aabb()[0] for s in a.shapes if s.kind in ("debris", "rubble")])
    debris_c = np.vstack([s.aabb()[0] for s in c.shapes if s.kind in ("debris", "rubble")])
    assert debris_a.shape != debris_c.shape or not np.allclose(debris_a, debris_c)
    assert a.positions == c.positions


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_positions_stay_clear_for_every_seed(name: str, seed: int) -> None:
    arena = get_arena(name, seed)
    for p in arena.positions.values():
        cx, cy = p.keepout_center
        assert arena.clearance(cx, cy, ROBOT_KEEPOUT_RADIUS_M) > 0, (name, seed, p.name)


@pytest.mark.parametrize("name", NAMES)
def test_true_surface_of_each_arena(name: str) -> None:
    arena = get_arena(name)
    rng = np.random.default_rng(0)
    pts, nrm, _ = arena.sample_surface_with_normals(0.1, rng)
    pick = rng.choice(len(pts), 2000, replace=False)
    np.testing.assert_allclose(arena.surface_distance(pts[pick]), 0.0, atol=1e-9)
    # Just outside the surface is outside every solid, but along contact lines (a pipe lying on the floor).
    assert np.mean(arena.contains(pts[pick] + 1e-4 * nrm[pick])) < 0.002
    # Every sample lies within the arena's bounds, most of the floor is visible.
    lo, hi = arena.bounds()
    assert np.all(pts >= lo - 1e-9)
    assert np.all(pts <= hi + 1e-9)
