"""The visible-surface mask and the held-out voxels, cast in MuJoCo, against a wall of known place."""

from __future__ import annotations

import numpy as np
import pytest

from rescuemap.agent.scan import run_scan
from rescuemap.arenas import Arena, Box, NamedPosition
from rescuemap.errors import ConfigError
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visible import (
    cast_sensors,
    cast_sweep,
    heldout_stops,
    heldout_voxels,
    visibility,
    visible_surface,
)
from rescuemap.geometry.grid import centers_of, unpack_keys
from rescuemap.sim import MujocoBackend

pytest.importorskip("mujoco")

RES = 0.05
WALL_FACE_X = 2.99


@pytest.fixture(scope="module")
def wall_scan():
    arena = Arena(
        "wall", 0, "a floor and a wall 2.99 m ahead of the robot", [
            Box("floor", center=(0.5, 0, -0.05), half_size=(3.0, 3.0, 0.05), material="floor", kind="floor"),
            Box("wall_0", center=(WALL_FACE_X + 0.01, 0, 0.6), half_size=(0.01, 2.5, 0.6), kind="wall"),
        ], [NamedPosition("1", 0.0, 0.0, 0.0)], extent=(-2.0, -2.5, 3.0, 2.5),
    )  # fmt: skip
    backend = MujocoBackend(arena, start="1")
    pans = np.repeat(np.linspace(-0.3, 0.3, 7), 5)
    tilts = np.tile(np.linspace(-0.2, 0.2, 5), 7)
    scan = run_scan(backend, pans, tilts, position="1")
    truth = Truth.from_arena(arena, RES, ((-2.0, -2.5, -0.1), (3.1, 2.5, 1.3)))
    return backend, scan, truth, WALL_FACE_X


def test_the_mask_lies_on_the_wall_and_is_what_the_rays_hit(wall_scan):
    backend, scan, truth, face_x = wall_scan
    rays = cast_sweep(backend, scan)
    assert len(rays) == len(scan.sonar) * 161 + len(scan.ir)
    hit = np.isfinite(rays.distance_m)
    # Every ray that hits, hits the wall's face (the floor is below the tilt range's rays' reach here or the wall).
    pts = rays.origins[hit] + rays.directions[hit] * rays.distance_m[hit, None]
    on_wall = np.abs(pts[:, 0] - face_x) < 1e-6
    on_floor = np.abs(pts[:, 2]) < 1e-6
    assert np.all(on_wall | on_floor)
    # The ideal IR readings of the scan are the IR rays' distances.
    ir = rays.select(np.arange(len(rays)) >= len(scan.sonar) * 161)
    np.testing.assert_allclose(ir.distance_m, scan.ir_ideal_m, atol=1e-9)
    mask = visible_surface(rays, truth)
    assert mask.size > 50
    assert np.all(np.isin(mask, truth.surface_keys))
    c = centers_of(unpack_keys(mask), RES)
    assert np.all((np.abs(c[:, 0] - (face_x + RES / 2)) < RES) | (np.abs(c[:, 2] + RES / 2) < RES))


def test_heldout_voxels_free_before_the_wall_occupied_on_it(wall_scan):
    backend, scan, truth, face_x = wall_scan
    rays = cast_sweep(backend, scan)
    held = heldout_stops(len(scan.sonar), every=5)
    assert held.sum() == 7 and held[4] and not held[0]
    free, occ = heldout_voxels(rays.select(held[rays.stop]), RES)
    assert free.size > 100 and occ.size > 10
    assert not np.intersect1d(free, occ).size
    fc, oc = centers_of(unpack_keys(free), RES), centers_of(unpack_keys(occ), RES)
    assert fc[:, 0].max() < face_x - RES  # nothing free within a voxel of the wall
    assert np.all(np.isin(occ, truth.surface_keys) | (np.abs(oc[:, 0] - (face_x + RES / 2)) < RES))
    with pytest.raises(ConfigError, match="heldout_every"):
        heldout_stops(10, every=1)


def test_heldout_voxels_are_those_the_maps_box_holds(wall_scan):
    backend, scan, truth, _ = wall_scan
    rays = cast_sweep(backend, scan)
    free, occ = heldout_voxels(rays.select(heldout_stops(len(scan.sonar), every=5)[rays.stop]), RES)
    # The held-out stops are the last of each pan's five tilts, the lowest rays: they hit the floor 0.6 to 0.9 m
    # ahead. With the truth (the maps' box) cut at y = 0, half of what they cross and hit is kept.
    half = Truth.from_arena(backend.arena, RES, ((-2.0, -2.5, -0.1), (3.1, 0.0, 1.3)))
    vis = visibility(backend, scan, half, heldout_every=5)
    assert 0 < vis.free.size < free.size and 0 < vis.occupied.size < occ.size
    # Exactly those of the whole sets inside the grid (y index <= 0); the free voxels beside a hit outside it
    # stay out, as they are without the cut.
    np.testing.assert_array_equal(vis.free, free[unpack_keys(free)[:, 1] <= 0])
    np.testing.assert_array_equal(vis.occupied, occ[unpack_keys(occ)[:, 1] <= 0])
    # The whole truth's grid holds them all.
    whole = visibility(backend, scan, truth, heldout_every=5)
    np.testing.assert_array_equal(whole.free, free)
    np.testing.assert_array_equal(whole.occupied, occ)
    assert np.all(np.isin(vis.mask, whole.mask)) and vis.mask.size < whole.mask.size


def test_each_sensor_has_its_own_mask_of_its_own_rays(wall_scan):
    backend, scan, truth, _ = wall_scan
    rays = cast_sensors(backend, scan)
    assert len(rays["sonar"]) == len(scan.sonar) * 161 and len(rays["ir"]) == len(scan.ir)
    vis = visibility(backend, scan, truth, heldout_every=5)
    # The masks are what the rays of the mapped stops hit, the held-out ones left out as the maps leave them.
    mapped = ~heldout_stops(len(scan), every=5)
    own = {name: r.select(mapped[r.stop]) for name, r in rays.items()}
    np.testing.assert_array_equal(vis.mask_sonar, visible_surface(own["sonar"], truth))
    np.testing.assert_array_equal(vis.mask_ir, visible_surface(own["ir"], truth))
    # The mask of both is what all those rays together hit.
    sweep = cast_sweep(backend, scan)
    np.testing.assert_array_equal(vis.mask, visible_surface(sweep.select(mapped[sweep.stop]), truth))
    # What only the held-out stops saw (the lowest tilts' floor, 0.6 to 0.9 m ahead) is in no mask: it is
    # what they judge as occupied, and no map built without them could hold it.
    every = visible_surface(sweep, truth)
    only_held = every[~np.isin(every, vis.mask)]
    assert only_held.size > 0 and np.all(np.isin(only_held, vis.occupied))
    # One IR ray a stop against the sonar's bundle of 161: the IR sees a few voxels, nearly all in the
    # sonar's bundle too (the IR sits 2 cm from the sonar, along its axis).
    assert 0 < vis.mask_ir.size <= len(scan.ir) and vis.mask_sonar.size > 10 * vis.mask_ir.size
    assert np.mean(np.isin(vis.mask_ir, vis.mask_sonar)) > 0.5
