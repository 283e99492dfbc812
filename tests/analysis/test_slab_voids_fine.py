"""The clearance under the red arena's slab and the voids, at the experiment's 0.02 m voxels, checked against the
truth (issue 17); the maps and the error band are those of ``test_arena_checks_fine.py`` (:mod:`.fine_maps`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from arena_truth import seen_into, tents, true_clearances, true_voids
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan
from rescuemap.analysis.voids import CLOSING_M, find_voids
from rescuemap.analysis.voxelstates import voxel_states
from rescuemap.arenas import Arena, get_arena

from .fine_maps import SEEDS, R, band_of, crop, fuse, ground_layer, in_box, scan, sensor_xyz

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


def slab_scan(seed: int) -> Scan:
    """Red, position 1, looking north into the void under the fallen slab, noise seed ``seed``."""
    return scan(get_arena("red"), "1", (-60.0, 60.0), (-30.0, 30.0), seed)


def slab_clearance_errors(s: Scan, sensor: str, *, with_scan: bool = False) -> tuple[_F64, _F64]:
    """For the columns under the slab where the map of ``sensor`` over ``s`` has measured the ground and has the
    slab's underside over the column or within 0.04 m of it (the terrain's ``overhead_radius_m``: a reading marks
    one voxel, so a column rarely holds both; placed by the scan's IR readings if ``with_scan``): each clearance's
    distance beyond the true range over its square, and beyond the true range within its error band."""
    arena = get_arena("red")
    where = sensor_xyz(arena, "1")
    # Under the slab, a voxel and a half from its open sides (y = 1.8, 3.6 m) and from the stub (x = 3.8 m); the
    # map around it with room for the terrain's filling (0.5 m) and more.
    box = (1.35, 3.8 - 1.5 * R, 1.8 + 1.5 * R, 3.6 - 1.5 * R)
    m = crop(fuse((s,), sensor), (box[0] - 0.7, box[1] + 0.7, box[2] - 0.7, box[3] + 0.7))
    t = ground_layer(m, where, scans=[s] if with_scan else [])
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
@pytest.mark.parametrize("sensor", ["ir", "both"])
def test_clearance_under_the_slab(seed: int, sensor: str) -> None:
    """IR alone, and the fused map analysed with its scan: every clearance the map measured under the slab
    within one voxel of the true free height within its error band (the slab's underside slopes by 15.6
    degrees: a band of 2E along it is 0.011 m of height). Over the column's square alone, measured: 73 to 93 %
    of 11 to 15 columns (session 10's whole band, whose columns held their own underside: 76 to 87 %); most
    of them take the underside seen up to 0.04 m away, placed, as a reading places it, within the band."""
    square, band = slab_clearance_errors(slab_scan(seed), sensor, with_scan=sensor == "both")
    print(f"slab, seed {seed}, {sensor}: {np.mean(square <= R + 1e-9):.0%} of {square.size} columns over the square")
    assert square.size >= 10
    assert np.all(band <= R + 1e-9), band
    assert np.mean(square <= R + 1e-9) >= 0.7


@pytest.mark.parametrize("seed", SEEDS)
def test_clearance_under_the_slab_fused_map_alone_share(seed: int) -> None:
    """The fused map without its scan: the sonar's virtual rays under the slab and over the rubble under it end
    on their fitted planes, off by a voxel or two, so after the evidence filter 85 to 91 % of the measured columns
    are within one voxel of the band's truth (measured; 65 to 66 % with session 10's cones, whose Region I spans
    0.1 to 0.2 m there). Pinned, not a pass: from the map alone the fused clearance at 0.02 m does not hold."""
    _, band = slab_clearance_errors(slab_scan(seed), "both")
    print(f"slab, seed {seed}, fused, map alone: {np.mean(band <= R + 1e-9):.0%} of {band.size} columns in the band")
    assert band.size >= 10
    assert np.mean(band <= R + 1e-9) >= 0.6, np.mean(band <= R + 1e-9)


def test_red_arena_voids() -> None:
    """At 0.02 m neither the space under the slab nor the second rubble pile (whose chunks enclose 0.059 m^3 at
    0.05 m) holds an enclosed void of 0.02 m^3 or more (at the closing of 0.1 m; voxel centres fall otherwise),
    so none can be missed there; seen into from position 1, nothing under the slab is reported (IR and fused,
    noise seed 7). The boxes hold each place with 0.5 m around it (a box's sides are a way out)."""
    arena = get_arena("red")
    for lo, hi in (((0.8, 1.3, -0.2), (4.3, 4.1, 1.2)), ((5.9, -0.2, -0.2), (8.2, 3.2, 1.0))):
        truth = true_voids(arena, lo, hi, R, CLOSING_M)
        assert [vol for _, vol, _ in truth if vol >= 0.02] == [], (lo, hi)
    for sensor in ("ir", "both"):
        for v in find_voids(voxel_states(fuse((slab_scan(SEEDS[0]),), sensor)), min_volume_m3=0.0):
            x, y, _ = v.centroid_m
            assert not (1.35 <= x <= 3.8 and 1.8 <= y <= 3.6), v


def test_enclosed_void_found_and_the_one_seen_into_not() -> None:
    """Two tents in a room, scanned from around (IR, noise seed 7): the closed one's void is found, its centroid
    within 0.2 m of the true one's (measured: 0.035 m); the other, enclosed too, but looked into through its slot,
    is not reported."""
    arena = tents()
    m = fuse(tuple(scan(arena, p, (-70.0, 70.0), (-30.0, 35.0), 7) for p in ("1", "2", "3", "5")), "ir")
    states = voxel_states(m)
    # The truth over the tents with 0.5 m around them (a box's sides are a way out), not the whole room.
    truth = [t for t in true_voids(arena, (-1.1, -2.0, -0.1), (1.1, 2.0, 0.9), R, CLOSING_M) if t[1] >= 0.02]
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
