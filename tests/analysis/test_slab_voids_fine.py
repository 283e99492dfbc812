"""The clearance under the red arena's slab and the voids, at the experiment's 0.02 m voxels, checked against the
truth (issue 17); the maps and the error band are those of ``test_arena_checks_fine.py`` (:mod:`.fine_maps`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from arena_truth import seen_into, tents, true_clearances, true_voids
from numpy.typing import NDArray

from rescuemap.analysis.voids import CLOSING_M, find_voids
from rescuemap.analysis.voxelstates import voxel_states
from rescuemap.arenas import Arena, get_arena
from rescuemap.mapping.voxelmap import VoxelMap

from .fine_maps import SEEDS, R, band_of, fuse, ground_layer, in_box, robot_xyz, scan

pytestmark = pytest.mark.slow

_F64 = NDArray[np.float64]


def clearance_band_truth(arena: Arena, xy: _F64, half_m: _F64) -> _F64:
    """(n, 2) lowest and highest true clearance over each column's square of half side ``half_m`` (n,): the
    union of the one-voxel squares on a grid of voxel spacing over it."""
    out = np.empty((xy.shape[0], 2))
    for n, ((x, y), h) in enumerate(zip(xy, half_m, strict=True)):
        k = math.ceil((h - R / 2) / R - 1e-9)
        s = np.arange(-k, k + 1) * R
        U, V = np.meshgrid(x + s, y + s)
        c = true_clearances(arena, np.column_stack([U.ravel(), V.ravel()]), R)
        out[n] = c[:, 0].min(), c[:, 1].max()
    return out


@pytest.fixture(scope="module")
def slab_maps() -> dict[int, dict[str, VoxelMap]]:
    """Red, position 1, looking north into the void under the fallen slab, noise seeds 7 and 8."""
    arena = get_arena("red")
    out = {}
    for seed in SEEDS:
        s = scan(arena, "1", (-60.0, 60.0), (-30.0, 30.0), seed)
        out[seed] = {sensor: fuse([s], sensor) for sensor in ("ir", "both")}
    return out


def slab_clearance_errors(m: VoxelMap) -> tuple[_F64, _F64]:
    """For the columns under the slab where the map has the ground and the slab's underside: each clearance's
    distance beyond the true range over its square, and beyond the true range within its error band."""
    arena = get_arena("red")
    where = robot_xyz(arena, "1")
    t = ground_layer(m, where)
    # Under the slab, a voxel and a half from its open sides (y = 1.8, 3.6 m) and from the stub (x = 3.8 m).
    box = (1.35, 3.8 - 1.5 * R, 1.8 + 1.5 * R, 3.6 - 1.5 * R)
    sel, c = in_box(t, box, np.isfinite(t.clearance_m) & t.measured)
    xy = c[sel]
    cl = t.clearance_m[sel]
    square = true_clearances(arena, xy, R)
    assert np.all(np.isfinite(square)) and cl.max() > 0.3  # the robot fits under its high end
    off = np.maximum(square[:, 0] - cl, cl - square[:, 1])
    # The band's square holds the column's: only columns off the truth over their own square are looked at again.
    band = off.copy()
    again = off > R + 1e-9
    if again.any():
        wide = clearance_band_truth(arena, xy[again], R / 2 + band_of(xy[again], where))
        band[again] = np.maximum(wide[:, 0] - cl[again], cl[again] - wide[:, 1])
    return off, band


@pytest.mark.parametrize("seed", SEEDS)
def test_clearance_under_the_slab_ir(slab_maps, seed: int) -> None:  # type: ignore[no-untyped-def]
    """IR: every clearance the map measured under the slab within one voxel of the true free height within its
    error band (the slab's underside slopes by 15.6 degrees: a band of 2E along it is 0.011 m of height). Over
    the column's square alone, measured: 76 to 87 % (a clearance of 0.52 m where the truth is 0.542 to 0.548)."""
    square, band = slab_clearance_errors(slab_maps[seed]["ir"])
    print(f"slab, seed {seed}, IR: {np.mean(square <= R + 1e-9):.0%} of {square.size} columns over the square")
    assert square.size >= 10
    assert np.all(band <= R + 1e-9), band
    assert np.mean(square <= R + 1e-9) >= 0.75


@pytest.mark.parametrize("seed", SEEDS)
def test_clearance_under_the_slab_fused_map_share(slab_maps, seed: int) -> None:  # type: ignore[no-untyped-def]
    """Sonar and IR fused: the sonar's arcs under the slab and over the rubble under it (its cone is 0.1 to 0.2 m
    wide there) leave, after the evidence filter, 69 to 71 % of the measured columns within one voxel of the
    band's truth (measured). Pinned, not a pass: the fused map's clearance at 0.02 m does not hold."""
    _, band = slab_clearance_errors(slab_maps[seed]["both"])
    print(f"slab, seed {seed}, fused: {np.mean(band <= R + 1e-9):.0%} of {band.size} columns within the band")
    assert band.size >= 10
    assert np.mean(band <= R + 1e-9) >= 0.6, np.mean(band <= R + 1e-9)


def test_red_arena_voids(slab_maps) -> None:  # type: ignore[no-untyped-def]
    """At 0.02 m neither the space under the slab nor the second rubble pile (whose chunks enclose 0.059 m^3 at
    0.05 m) holds an enclosed void of 0.02 m^3 or more (at the closing of 0.1 m; voxel centres fall otherwise),
    so none can be missed there; seen into from position 1, nothing under the slab is reported (IR and fused,
    noise seed 7). The boxes hold each place with 0.5 m around it (a box's sides are a way out)."""
    arena = get_arena("red")
    for lo, hi in (((0.8, 1.3, -0.2), (4.3, 4.1, 1.2)), ((5.9, -0.2, -0.2), (8.2, 3.2, 1.0))):
        truth = true_voids(arena, lo, hi, R, CLOSING_M)
        assert [vol for _, vol, _ in truth if vol >= 0.02] == [], (lo, hi)
    for m in slab_maps[SEEDS[0]].values():
        for v in find_voids(voxel_states(m), min_volume_m3=0.0):
            x, y, _ = v.centroid_m
            assert not (1.35 <= x <= 3.8 and 1.8 <= y <= 3.6), v


def test_enclosed_void_found_and_the_one_seen_into_not() -> None:
    """Two tents in a room, scanned from around (IR, noise seed 7): the closed one's void is found, its centroid
    within 0.2 m of the true one's (measured: 0.035 m); the other, enclosed too, but looked into through its slot,
    is not reported."""
    arena = tents()
    m = fuse([scan(arena, p, (-70.0, 70.0), (-30.0, 35.0), 7) for p in ("1", "2", "3", "5")], "ir")
    states = voxel_states(m)
    truth = [t for t in true_voids(arena, (-2.6, -3.3, -0.1), (2.6, 3.3, 1.3), R, CLOSING_M) if t[1] >= 0.02]
    assert len(truth) == 2
    found = find_voids(states)
    for ijk, _, centroid in truth:
        near = [f for f in found if math.dist(f.centroid_m, centroid) <= 0.2]
        print(f"tent at y = {centroid[1]:+.1f}: {[round(math.dist(f.centroid_m, centroid), 3) for f in near]} m off")
        if centroid[1] > 0:
            assert seen_into(states, ijk) == 0 and len(near) == 1, (centroid, found)
        else:
            assert seen_into(states, ijk) > 0 and near == [], (centroid, found)
    assert len(found) == 1
