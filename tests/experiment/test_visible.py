"""The visible-surface mask and the held-out voxels, cast in MuJoCo, against a wall of known place."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.agent.scan import Scan, run_scan
from rescuemap.arenas import Arena, Box, NamedPosition
from rescuemap.errors import ConfigError
from rescuemap.experiment.truth import Truth
from rescuemap.experiment.visible import (
    SweepRays,
    cast_sensors,
    cast_sweep,
    echo_band,
    first_echoes,
    heldout_stops,
    heldout_voxels,
    visibility,
    visible_surface,
)
from rescuemap.geometry.grid import centers_of, unpack_keys
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.sim import MujocoBackend

pytest.importorskip("mujoco")

RES = 0.05
WALL_FACE_X = 2.99


WallScan = tuple[MujocoBackend, Scan, Truth, float]


@pytest.fixture(scope="module")
def wall_scan() -> WallScan:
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


def test_the_mask_lies_on_the_wall_and_is_what_the_rays_hit(wall_scan: WallScan) -> None:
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


def test_heldout_voxels_free_before_the_wall_occupied_on_it(wall_scan: WallScan) -> None:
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


def test_heldout_voxels_are_those_the_maps_box_holds(wall_scan: WallScan) -> None:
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


def test_each_sensor_has_its_own_mask_of_its_own_rays(wall_scan: WallScan) -> None:
    backend, scan, truth, _ = wall_scan
    rays = cast_sensors(backend, scan)
    assert len(rays["sonar"]) == len(scan.sonar) * 161 and len(rays["ir"]) == len(scan.ir)
    vis = visibility(backend, scan, truth, heldout_every=5)
    # The masks are what the first echoes of the mapped stops could have come from, the held-out stops left out
    # as the maps leave them; the IR's one ray a stop is its own first echo.
    mapped = ~heldout_stops(len(scan), every=5)
    specs = {"sonar": backend.sonar, "ir": backend.ir}
    own = {name: first_echoes(r.select(mapped[r.stop]), specs[name], RES) for name, r in rays.items()}
    np.testing.assert_array_equal(vis.mask_sonar, visible_surface(own["sonar"], truth))
    np.testing.assert_array_equal(vis.mask_ir, visible_surface(own["ir"], truth))
    np.testing.assert_array_equal(vis.mask_ir, visible_surface(rays["ir"].select(mapped[rays["ir"].stop]), truth))
    # The mask of both is what all those rays together hit.
    sweep = cast_sweep(backend, scan)
    both = first_echoes(sweep.select(mapped[sweep.stop] & (np.arange(len(sweep)) < len(rays["sonar"]))),
                        backend.sonar, RES)  # fmt: skip
    np.testing.assert_array_equal(vis.mask, np.union1d(visible_surface(both, truth), vis.mask_ir))
    # What only the held-out stops' first echoes saw (the lowest tilts' floor, 0.6 to 0.9 m ahead) is in no
    # mask: it is what they judge as occupied, and no map built without them could hold it.
    echoes = {name: first_echoes(r, specs[name], RES) for name, r in rays.items()}
    every = np.union1d(*(visible_surface(r, truth) for r in echoes.values()))
    only_held = every[~np.isin(every, vis.mask)]
    assert only_held.size > 0 and np.all(np.isin(only_held, vis.occupied))
    # One IR ray a stop against the sonar's bundle of 161: the IR sees a few voxels, nearly all in the
    # sonar's bundle too (the IR sits 2 cm from the sonar, along its axis).
    assert 0 < vis.mask_ir.size <= len(scan.ir) and vis.mask_sonar.size > 10 * vis.mask_ir.size
    assert np.mean(np.isin(vis.mask_ir, vis.mask_sonar)) > 0.5


def _rays(distance: list[float], stop: list[int]) -> SweepRays:
    n = len(distance)
    return SweepRays(np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0], (n, 1)), np.array(distance, np.float64),
                     np.array(stop, np.int64), np.full(n, 5.0))  # fmt: skip


def test_the_echo_band_is_region_one_on_the_grid_plus_half_a_voxel_diagonal() -> None:
    # The thesis's sonar at 0.02 m: E(2 m) = 0.02 m, half a voxel for a cone's centres, half a diagonal 0.01732.
    band = echo_band(SONAR, np.array([0.0, 2.0, 5.0]), 0.02)
    np.testing.assert_allclose(
        band, [0.01 + 0.01 * math.sqrt(3), 0.03 + 0.01 * math.sqrt(3), 0.06 + 0.01 * math.sqrt(3)]
    )
    # A line takes the voxels it crosses: E alone, then the half diagonal.
    np.testing.assert_allclose(echo_band(IR, np.array([2.0]), 0.02), [0.02 + 0.01 * math.sqrt(3)])


def test_only_the_hits_near_each_stops_first_echo_are_kept() -> None:
    # Stop 0 reads 1.0 m (band 0.01 + 0.01 + 0.01732 = 0.03732 m): 1.03 is within, 1.04 and the floor at 1.5 m
    # beyond (its Region III). Stop 1 hits nothing; stop 2's nearest hit, 2.0 m, is its reading.
    rays = _rays([1.5, 1.0, 1.03, 1.04, math.inf, math.inf, math.inf, 2.05, 2.0], [0, 0, 0, 0, 0, 1, 1, 2, 2])
    kept = first_echoes(rays, SONAR, 0.02)
    np.testing.assert_array_equal(kept.distance_m, [1.0, 1.03, 2.0])
    np.testing.assert_array_equal(kept.stop, [0, 0, 2])
    # 2.05 lies 0.05 m beyond 2.0, the band there 0.0473 m: out; a reading closer than the minimum range reads
    # -inf (too close), which the map takes nothing from: none of its stop's hits is kept.
    close = first_echoes(rays, replace(SONAR, min_range_m=1.2), 0.02)
    np.testing.assert_array_equal(close.distance_m, [2.0])
    assert len(first_echoes(rays.select(np.zeros(len(rays), bool)), SONAR, 0.02)) == 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.one_of(st.floats(0.05, 4.9), st.just(math.inf))), min_size=1,
                max_size=80))  # fmt: skip
def test_first_echoes_keep_each_stops_nearest_hit_and_nothing_beyond_its_band(rays_of: list[tuple[int, float]]) -> None:
    stop = [s for s, _ in rays_of]
    dist = [d for _, d in rays_of]
    rays = _rays(dist, stop)
    kept = first_echoes(rays, SONAR, 0.02)
    d, s = np.array(dist), np.array(stop)
    for k in set(stop):
        mine = d[s == k]
        got = kept.distance_m[kept.stop == k]
        a = mine.min()
        if not math.isfinite(a):
            assert got.size == 0
            continue
        band = float(echo_band(SONAR, np.array([a]), 0.02)[0])
        # The nearest hit is the reading's own echo: always kept; what is kept is the stop's hits within the band.
        assert a in got
        np.testing.assert_array_equal(np.sort(got), np.sort(mine[np.isfinite(mine) & (mine - a <= band)]))
    # One ray a stop: every hit is its own first echo.
    single = _rays([1.0, math.inf, 3.0], [0, 1, 2])
    np.testing.assert_array_equal(first_echoes(single, IR, 0.02).distance_m, [1.0, 3.0])


def test_the_sonar_reads_its_bundles_nearest_hit_and_its_mask_holds_the_first_echoes(wall_scan: WallScan) -> None:
    backend, scan, truth, _ = wall_scan
    rays = cast_sensors(backend, scan)["sonar"]
    # The simulator's ideal sonar reading is the nearest hit of the same bundle (no hit: the max range).
    nearest = np.full(len(scan), np.inf)
    np.minimum.at(nearest, rays.stop, rays.distance_m)
    np.testing.assert_allclose(np.where(np.isfinite(nearest), nearest, SONAR.max_range_m), scan.sonar_ideal_m,
                               atol=1e-9)  # fmt: skip
    vis = visibility(backend, scan, truth, heldout_every=5)
    mapped = rays.select(~heldout_stops(len(scan), every=5)[rays.stop])
    echo = visible_surface(first_echoes(mapped, backend.sonar, RES), truth)
    np.testing.assert_array_equal(vis.mask_sonar, echo)
    # The tilted-down stops' bundles reach the floor before the wall, and the wall's far rays beyond the band:
    # the first-echo mask is a strict part of what every ray hit.
    every_ray = visible_surface(mapped, truth)
    assert np.all(np.isin(echo, every_ray)) and echo.size < every_ray.size
