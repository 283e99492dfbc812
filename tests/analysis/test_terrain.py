"""The 2.5D terrain on maps of known voxels: ground, clusters, overhead, filling, steps and slope."""

from __future__ import annotations

import math

import numpy as np
import pytest
from voxel_scenes import Scene

from rescuemap.analysis.terrain import NEIGHBOURS, Terrain, terrain
from rescuemap.analysis.voxelstates import VoxelStates, voxel_states
from rescuemap.errors import ConfigError

R = 0.05
FLOOR = -0.025  # the centre of layer -1, the floor's voxels


def scene() -> Scene:
    s = Scene(R).occupied((0, 0, -1), (20, 13, 0)).free((0, 0, 0), (20, 13, 10))
    s.occupied((4, 4, 0), (6, 6, 3))  # a post: its top voxel is layer 2
    s.occupied((10, 4, 7), (13, 7, 8))  # a slab over free air: layer 7, z 0.35-0.40
    s.clear((15, 4, 0), (16, 5, 2)).occupied((15, 4, 2), (16, 5, 3))  # unseen between floor and a hit at layer 2
    s.clear((15, 8, -1), (16, 9, 10)).free((15, 8, 0), (16, 9, 5)).occupied((15, 8, 5), (16, 9, 6))  # overhead
    s.clear((17, 8, -1), (18, 9, 10)).free((17, 8, 0), (18, 9, 1)).occupied((17, 8, 1), (18, 9, 2))  # a band
    s.clear((0, 8, -1), (4, 13, 10))  # nothing known
    s.clear((6, 9, -1), (10, 13, 0))  # floor unseen, but free just above it: supported
    return s


@pytest.fixture(scope="module")
def layer() -> tuple[Terrain, VoxelStates]:
    st = voxel_states(scene().map(), max_height_m=0.6)
    return terrain(st), st


def at(t: Terrain, i: int, j: int) -> tuple[int, int]:
    """(row, col) of voxel column (i, j) in the terrain's arrays."""
    x0, y0 = t.origin_xy_m
    return round(j - y0 / R), round(i - x0 / R)


def test_ground_clearance_and_clusters(layer: tuple[Terrain, VoxelStates]) -> None:
    t, _ = layer
    g, c = t.ground_m, t.clearance_m
    assert t.floor_m == pytest.approx(0.0)
    assert g[at(t, 1, 1)] == pytest.approx(FLOOR) and c[at(t, 1, 1)] == math.inf
    assert g[at(t, 4, 4)] == pytest.approx(0.125) and t.measured[at(t, 4, 4)]  # the post
    assert g[at(t, 11, 5)] == pytest.approx(FLOOR)
    assert c[at(t, 11, 5)] == pytest.approx(0.375 - FLOOR)  # under the slab: centre to centre
    assert g[at(t, 15, 4)] == pytest.approx(0.125)  # no ray between floor and hit: one object
    # Overhead: free air below the lowest hit; the ground comes from the floor next to it.
    assert not t.measured[at(t, 15, 8)]
    assert g[at(t, 15, 8)] == pytest.approx(FLOOR) and c[at(t, 15, 8)] == pytest.approx(0.275 - FLOOR)
    assert g[at(t, 17, 8)] == pytest.approx(0.075)  # one free voxel under a hit is an error band: ground


def test_filling(layer: tuple[Terrain, VoxelStates]) -> None:
    t, _ = layer
    assert t.known[at(t, 3, 10)] and not t.measured[at(t, 3, 10)]  # a column from measured ground: filled
    assert np.isnan(t.ground_m[at(t, 0, 12)]) and np.isnan(t.clearance_m[at(t, 0, 12)])  # 0.2 m away: unknown
    assert np.isnan(t.ground_m[at(t, 1, 10)])
    # Floor unseen, free just above: floor carried in up to 0.5 m (column (8, 12) is 3 columns from (8, 8)).
    assert t.ground_m[at(t, 8, 12)] == pytest.approx(FLOOR) and not t.measured[at(t, 8, 12)]


def test_a_column_without_an_overhead_takes_one_seen_within_the_band() -> None:
    """At 0.02 m: an underside hit over column (10, 5) (layer 10, free air below it) and floor hits around it, each
    column's air free up to layer 9 and unknown above (one voxel a reading, as the default's maps hold). The columns
    within 0.04 m (2E at 2 m) take its overhead: those up to two columns off a clearance of 11 voxels, centre to
    centre (the floor's layer -1 to layer 10); (13, 5), 0.06 m off, none (+inf); nor does the post (10, 7), whose
    ground lies above that underside."""
    r = 0.02
    s = Scene(r).occupied((0, 0, -1), (20, 12, 0)).free((0, 0, 0), (20, 12, 10))
    s.clear((10, 5, -1), (11, 6, 11)).free((10, 5, 0), (11, 6, 10)).occupied((10, 5, 10), (11, 6, 11))
    s.occupied((10, 7, 0), (11, 8, 12))  # a post up to layer 11, above the underside's layer 10
    t = terrain(voxel_states(s.map(), max_height_m=0.4))
    c, filled = t.clearance_m, t.overhead_filled
    assert filled is not None
    for i in (11, 12, 9, 8):
        assert c[at_r(t, i, 5, r)] == pytest.approx(11 * r) and filled[at_r(t, i, 5, r)]
    assert c[at_r(t, 10, 5, r)] == pytest.approx(11 * r)  # its own overhead, its ground filled from the floor
    assert not filled[at_r(t, 10, 5, r)]
    assert c[at_r(t, 13, 5, r)] == math.inf and not filled[at_r(t, 13, 5, r)]
    assert c[at_r(t, 10, 7, r)] == math.inf  # the post's top is above the underside: nothing over it
    none = terrain(voxel_states(s.map(), max_height_m=0.4), overhead_radius_m=0.0)
    assert none.clearance_m[at_r(none, 11, 5, r)] == math.inf
    with pytest.raises(ConfigError, match="overhead_radius_m must be >= 0"):
        terrain(voxel_states(s.map(), max_height_m=0.4), overhead_radius_m=-0.1)


def at_r(t: Terrain, i: int, j: int, r: float) -> tuple[int, int]:
    """(row, col) of voxel column (i, j) in the arrays of a terrain of ``r`` m columns."""
    x0, y0 = t.origin_xy_m
    return round(j - y0 / r), round(i - x0 / r)


def test_steps_to_the_neighbours(layer: tuple[Terrain, VoxelStates]) -> None:
    t, _ = layer
    east = NEIGHBOURS.index((1, 0))
    west = NEIGHBOURS.index((-1, 0))
    north_east = NEIGHBOURS.index((1, 1))
    assert t.step_m[east][at(t, 3, 4)] == pytest.approx(0.15)  # up onto the post
    assert t.step_m[west][at(t, 4, 4)] == pytest.approx(-0.15)
    assert t.step_m[north_east][at(t, 3, 3)] == pytest.approx(0.15)
    assert t.step_m[east][at(t, 1, 1)] == pytest.approx(0.0)
    assert t.max_step_m()[at(t, 4, 4)] == pytest.approx(0.15)
    assert np.all(np.isnan(t.step_m[:, 0, :][[NEIGHBOURS.index((0, -1))]]))  # off the grid: NaN


def test_slope_of_a_voxelised_ramp() -> None:
    """A 15 degree ramp in 0.02 m voxels (terraces of 1 voxel every 3.7 columns): the slope fitted within 0.1 m
    is 15 degrees within 2 (the terraces alias with the fit's disc; measured: 13.4 to 16.2), 15 within 1 on
    the median, and 0 on the flat floor beside it."""
    r = 0.02
    s = Scene(r).occupied((0, 0, -1), (60, 20, 0)).free((0, 0, 0), (60, 20, 20))
    for i in range(20, 45):
        top = math.floor((i - 20 + 0.5) * math.tan(math.radians(15.0)))
        s.occupied((i, 0, 0), (i + 1, 20, top + 1))
    t = terrain(voxel_states(s.map(), max_height_m=0.5), slope_radius_m=0.1)
    x0, y0 = t.origin_xy_m
    row = round(10 - y0 / r)
    inner = [round(i - x0 / r) for i in range(27, 38)]
    slopes = np.degrees(t.slope_rad[row, inner])
    assert np.all(np.abs(slopes - 15.0) < 2.0), slopes
    assert abs(np.median(slopes) - 15.0) < 1.0
    assert np.degrees(t.slope_rad[row, round(5 - x0 / r)]) == pytest.approx(0.0, abs=1e-9)


def test_bad_parameters(layer: tuple[Terrain, VoxelStates]) -> None:
    _, st = layer
    with pytest.raises(ConfigError, match="slope_radius_m must be > 0"):
        terrain(st, slope_radius_m=0.0)
    with pytest.raises(ConfigError, match="fill_radius_m must be >= 0"):
        terrain(st, fill_radius_m=-1.0)
