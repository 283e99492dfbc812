"""The truth of an arena on the maps' grid: its surface voxels, distances, and the truth of a surface."""

from __future__ import annotations

import numpy as np
import pytest

from rescuemap.errors import ArrayError, ConfigError
from rescuemap.experiment.truth import MAX_CELLS, Truth
from rescuemap.geometry.grid import pack_keys

from .conftest import BOUNDS, RES, box_arena


def test_truth_voxels_of_a_cube_are_its_surface_layer(truth: Truth) -> None:
    # Samples move inward by res/20, so the surface voxels are the cube's outer layer: indices 10..13 on each
    # axis, minus the 2 x 2 x 2 interior: 4**3 - 2**3 = 56.
    assert truth.surface_keys.size == 56
    assert truth.shape == (26, 26, 26) and truth.lo_index.tolist() == [0, 0, 0]
    idx = np.array(np.unravel_index(np.argmin(truth.distance_m), truth.distance_m.shape)) + truth.lo_index
    assert np.all((idx >= 10) & (idx <= 13))
    # A voxel 3 cells from the cube's face along x is 0.3 m from the nearest surface voxel centre.
    assert truth.distance_at(pack_keys(np.array([[16, 11, 11]])))[0] == pytest.approx(0.3)
    # Outside the grid: the nearest cell's distance plus the way there.
    far = truth.distance_at(pack_keys(np.array([[30, 11, 11]])))[0]
    assert far == pytest.approx(truth.distance_at(pack_keys(np.array([[25, 11, 11]])))[0] + 0.5)


def test_the_truth_of_its_surface_is_the_same_truth(truth: Truth) -> None:
    again = Truth.from_surface(truth.arena, truth.seed, RES, truth.lo_index, truth.shape, truth.surface_keys)
    assert np.array_equal(again.distance_m, truth.distance_m)
    assert np.array_equal(again.surface_keys, truth.surface_keys) and again.lo_index.dtype == np.int64
    # With its distances given (a version-1 file holds them), they are taken as they are.
    ones = np.ones(truth.shape, np.float32)
    given = Truth.from_surface("cube", 0, RES, truth.lo_index, truth.shape, truth.surface_keys, distance_m=ones)
    assert np.array_equal(given.distance_m, ones)


def test_a_surface_off_its_grid_or_out_of_order_is_refused(truth: Truth) -> None:
    keys, lo, shape = truth.surface_keys, truth.lo_index, truth.shape
    with pytest.raises(ArrayError, match=r"surface voxels outside the truth's grid \(3, 3, 3\)"):
        Truth.from_surface("cube", 0, RES, lo, (3, 3, 3), keys)
    with pytest.raises(ArrayError, match="surface keys are not strictly ascending"):
        Truth.from_surface("cube", 0, RES, lo, shape, keys[::-1])
    with pytest.raises(ArrayError, match=r"lo_index must have shape \(3,\), got \(2,\)"):
        Truth.from_surface("cube", 0, RES, lo[:2], shape, keys)
    with pytest.raises(ArrayError, match=r"shape must be 3 counts >= 1 of at most \d+ cells, got \[26, 0, 26\]"):
        Truth.from_surface("cube", 0, RES, lo, (26, 0, 26), keys)
    with pytest.raises(ArrayError, match="of at most"):
        Truth.from_surface("cube", 0, RES, lo, (MAX_CELLS, 2, 1), keys)
    with pytest.raises(ArrayError, match=r"distance_m must have shape \(26, 26, 26\), got \(2, 2, 2\)"):
        Truth.from_surface("cube", 0, RES, lo, shape, keys, distance_m=np.zeros((2, 2, 2)))
    with pytest.raises(ArrayError, match="distance_m must hold distances, not NaN"):
        Truth.from_surface("cube", 0, RES, lo, shape, keys, distance_m=np.full(shape, np.nan))
    with pytest.raises(ConfigError, match="resolution_m must be within"):
        Truth.from_surface("cube", 0, 0.0, lo, shape, keys)


def test_bad_bounds_and_keys_are_refused(truth: Truth) -> None:
    with pytest.raises(ArrayError, match=r"bounds_m must have shape \(2, 3\)"):
        Truth.from_arena(box_arena(), RES, ((0.0, 0.0), (1.0, 1.0)))  # type: ignore[arg-type]
    with pytest.raises(ArrayError, match=r"bounds_m must be \(lo, hi\) with lo <= hi"):
        Truth.from_arena(box_arena(), RES, (BOUNDS[1], BOUNDS[0]))
    with pytest.raises(ArrayError, match=r"keys must have shape \(n,\), got \(1, 1\)"):
        truth.distance_at(np.array([[1]]))
