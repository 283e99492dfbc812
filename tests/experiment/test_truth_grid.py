"""The truth grid: the compiled distance transform against scipy's and against analytic distances, and the
whole truth against the way it was built before (np.unique over rows, scipy's distance_transform_edt)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

import rescuemap.arenas.arena as arena_module
from rescuemap.arenas import Arena, Box, Capsule, Cylinder, NamedPosition, Sphere
from rescuemap.experiment.truth import Truth, _distance_grid
from rescuemap.geometry.grid import indices_of, pack_keys

#: The documented tolerance: one float32 rounding of distances up to a few metres.
TOLERANCE_M = 4e-7


def _scipy_distance(surface: np.ndarray, res: float) -> np.ndarray:
    return np.asarray(ndimage.distance_transform_edt(~surface, sampling=res), dtype=np.float32)


@pytest.mark.parametrize(
    ("shape", "fill", "seed"),
    [((40, 31, 17), 0.002, 0), ((17, 40, 31), 0.02, 1), ((1, 50, 3), 0.05, 2), ((64, 1, 1), 0.03, 3)],
)
def test_distance_grid_equals_scipys_edt(shape: tuple[int, int, int], fill: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    surface = rng.random(shape) < fill
    surface.flat[rng.integers(surface.size)] = True
    res = 0.02
    got = _distance_grid(surface, res)
    want = _scipy_distance(surface, res)
    assert got.dtype == np.float32 and got.shape == shape
    assert np.max(np.abs(got.astype(np.float64) - want)) <= TOLERANCE_M
    # The squared distances in voxels are whole numbers: the transform is exact before the metres.
    d2 = (got.astype(np.float64) / res) ** 2
    assert np.max(np.abs(d2 - np.round(d2))) < 1e-3
    assert np.all(got[surface] == 0.0) and np.all(got[~surface] >= res * (1 - 1e-7))


def test_distance_grid_of_one_cell_is_the_analytic_distance() -> None:
    surface = np.zeros((9, 7, 5), dtype=bool)
    surface[2, 3, 1] = True
    d = _distance_grid(surface, 0.5)
    ijk = np.indices(surface.shape).reshape(3, -1).T
    exact = np.linalg.norm(ijk - (2, 3, 1), axis=1) * 0.5
    np.testing.assert_allclose(d.reshape(-1), exact, rtol=1e-7, atol=0)


def test_distance_grid_without_surface_is_infinite() -> None:
    # scipy's transform gives distances to a corner outside the grid here; no surface means no distance.
    assert np.all(np.isinf(_distance_grid(np.zeros((3, 4, 2), dtype=bool), 0.1)))


def test_cube_truth_distances_are_those_of_the_geometry() -> None:
    # The 0.4 m cube of (1, 1, 1)..(1.4, 1.4, 1.4) on a 0.1 m grid: surface voxels are indices 10..13.
    cube = Arena(
        "cube", 0, "test", [Box("cube", center=(1.2, 1.2, 1.2), half_size=(0.2, 0.2, 0.2), kind="wall")],
        [NamedPosition("1", 0.0, 0.0, 0.0)], extent=(0, 0, 3, 3),
    )  # fmt: skip
    truth = Truth.from_arena(cube, 0.1, ((0.0, 0.0, 0.0), (2.5, 2.5, 2.5)))
    cases = {
        (16, 11, 11): 0.3,  # three cells off a face
        (16, 16, 11): math.sqrt(18) * 0.1,  # off an edge: (3, 3, 0) cells
        (16, 16, 16): math.sqrt(27) * 0.1,  # off a corner: (3, 3, 3) cells
        (5, 12, 12): 0.5,  # five cells off the opposite face
        (12, 12, 12): 0.1,  # inside: one cell from the outer layer
    }
    keys = pack_keys(np.array(list(cases)))
    np.testing.assert_allclose(truth.distance_at(keys), list(cases.values()), rtol=1e-7)


def _small_arena() -> Arena:
    shapes = [
        Box("floor", center=(0, 0, -0.05), half_size=(1.2, 1.0, 0.05), material="floor", kind="floor"),
        Box("wall", center=(0.3, 0, 0.4), half_size=(0.05, 0.8, 0.41), rotation=None, kind="wall"),
        Cylinder("pipe", center=(-0.5, 0.4, 0.1), radius=0.1, half_length=0.3),
        Capsule("limb", center=(-0.4, -0.5, 0.06), radius=0.06, half_length=0.2),
        Sphere("ball", center=(0.8, 0.5, 0.15), radius=0.15),
    ]
    return Arena("small", 0, "test", shapes, [NamedPosition("1", -0.8, 0, 0)], extent=(-1.2, -1, 1.2, 1))


def _truth_as_before(arena: Arena, res: float, bounds: tuple[tuple[float, ...], tuple[float, ...]]) -> Truth:
    """The truth built the way it was before: every sample against every solid's box, unique rows, scipy."""
    pts, normals, _ = arena.sample_surface_with_normals(res / 2, np.random.default_rng(0))
    pts = pts - normals * (res / 20)
    lo_i = indices_of(np.asarray(bounds[0]), res)[0]
    hi_i = indices_of(np.asarray(bounds[1]), res)[0]
    shape = tuple(int(v) for v in hi_i - lo_i + 1)
    idx = indices_of(pts, res) - lo_i
    idx = np.unique(idx[np.all((idx >= 0) & (idx < np.array(shape)), axis=1)], axis=0)
    grid = np.ones(shape, dtype=bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = False
    dist = ndimage.distance_transform_edt(grid, sampling=res).astype(np.float32)
    return Truth(arena.name, arena.seed, res, lo_i, np.sort(pack_keys(idx + lo_i)), dist)


def test_truth_equals_the_way_it_was_built_before(monkeypatch: pytest.MonkeyPatch) -> None:
    arena = _small_arena()
    res = 0.02
    bounds = ((-1.3, -1.1, -0.2), (1.3, 1.1, 0.9))
    # Enough samples that the bucketed search is the one building the new truth.
    assert len(arena.sample_surface(res / 2, np.random.default_rng(0))) >= arena_module._BUCKET_MIN_POINTS
    new = Truth.from_arena(arena, res, bounds)
    # The old sampling tested every sample against every solid: force that path for the reference.
    monkeypatch.setattr(arena_module, "_BUCKET_MIN_POINTS", 10**12)
    old = _truth_as_before(arena, res, bounds)
    assert new.surface_keys.size > 10_000
    assert np.array_equal(new.surface_keys, old.surface_keys)
    assert np.array_equal(new.lo_index, old.lo_index) and new.distance_m.shape == old.distance_m.shape
    assert np.max(np.abs(new.distance_m.astype(np.float64) - old.distance_m)) <= TOLERANCE_M
