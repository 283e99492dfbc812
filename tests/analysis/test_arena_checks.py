"""The analysis of maps scanned in the simulator, checked against the arenas' true geometry (issue 17).

Maps are what the experiment builds: IR readings with the simulator's noise (U(-E, E), E = 0.01 m per metre)
fused by log-odds, from a PTZ raster of the default step (half the sonar's beam) over the part of the scene
the check looks at, at 0.05 m: a voxel then holds the sensor's error band (2E, 0.04 m at 2 m), so that a
one-voxel tolerance measures the analysis rather than the noise. Truth comes from the arenas' solids
(:mod:`.arena_truth`); a column's truth is the range of true values over its square (a step edge may cross it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from arena_truth import seen_into, tents, true_clearances, true_tops, true_voids

from rescuemap.agent.scan import ScanConfig, build_map, raster, run_scan
from rescuemap.analysis.terrain import Terrain, terrain
from rescuemap.analysis.voids import CLOSING_M, find_voids
from rescuemap.analysis.voxelstates import voxel_states
from rescuemap.arenas import Arena, get_arena
from rescuemap.mapping.fusion import LogOdds
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import MujocoBackend, SimConfig

pytestmark = pytest.mark.slow

R = 0.05


def scan_ir(
    arena: Arena, positions: list[str], pan_deg: tuple[float, float], tilt_deg: tuple[float, float]
) -> VoxelMap:
    """Scan from each named position over the given pan and tilt ranges (degrees, tilt down positive) and fuse
    the noisy IR readings into one log-odds map."""
    cfg = ScanConfig(
        pan_min_rad=math.radians(pan_deg[0]), pan_max_rad=math.radians(pan_deg[1]),
        tilt_min_rad=math.radians(tilt_deg[0]), tilt_max_rad=math.radians(tilt_deg[1]),
    )  # fmt: skip
    pans, tilts = raster(cfg)
    backend = MujocoBackend(arena, start=positions[0], config=SimConfig(noise_seed=7))
    out: VoxelMap | None = None
    for p in positions:
        backend.place(p)
        scan = run_scan(backend, pans, tilts, position=p)
        part = build_map(scan, "ir", ideal=False, fusion=LogOdds(), specs={"sonar": SONAR, "ir": IR}, resolution_m=R)
        if out is None:
            out = part
        else:
            b = scan.batch("ir", ideal=False)
            out.insert_readings(IR, b.sensor2world, b.distance_m)
    assert out is not None
    return out


def columns_in(t: Terrain, box: tuple[float, float, float, float], mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = t.cell_centers()
    x0, x1, y0, y1 = box
    return mask & (c[..., 0] > x0) & (c[..., 0] < x1) & (c[..., 1] > y0) & (c[..., 1] < y1), c


def test_step_field_heights_and_steps_within_one_voxel() -> None:
    """Orange, position 1, looking north-west at the random step field (0.15 m posts, 0.05 to 0.30 m): every
    column the map measured in the field has its ground within one voxel of the true heights there, and every
    step between two measured neighbours within one voxel of the true step."""
    arena = get_arena("orange")
    t = terrain(voxel_states(scan_ir(arena, ["1"], (-45.0, 15.0), (-10.0, 25.0))))
    sel, c = columns_in(t, (0.4, 1.6, 3.6, 5.4), t.measured)
    assert sel.sum() >= 30  # seen from 0.155 m above the floor, the posts show mostly their faces
    truth = true_tops(arena, c[sel], R)
    g = t.ground_m[sel]
    err = np.maximum(truth[:, 0] - R - g, g - truth[:, 1] - R)
    assert np.all(err <= 1e-9), (err.max(), c[sel][np.argmax(err)])
    rows, cols = np.nonzero(sel)
    index = {(a, b): n for n, (a, b) in enumerate(zip(rows, cols, strict=True))}
    steps = 0
    for (a, b), n in index.items():
        for da, db in ((0, 1), (1, 0)):
            k = index.get((a + da, b + db))
            if k is None:
                continue
            step = t.ground_m[a + da, b + db] - t.ground_m[a, b]
            lo, hi = truth[k, 0] - truth[n, 1], truth[k, 1] - truth[n, 0]
            assert lo - R - 1e-9 <= step <= hi + R + 1e-9
            steps += 1
    assert steps >= 20
    heights = np.unique(np.round(g[np.abs(g - truth[:, 1]) <= R] / 0.05) * 0.05)
    assert len(heights) >= 3  # several of the field's heights were seen, not the floor only


def test_ramp_slope_within_two_degrees() -> None:
    """Orange, position 2: the 15 degree ramp in front of the robot (crossramp_3, rising north)."""
    arena = get_arena("orange")
    t = terrain(voxel_states(scan_ir(arena, ["2"], (-35.0, 35.0), (-10.0, 25.0))))
    lo, hi = arena.shape("crossramp_3").aabb()
    m = t.slope_radius_m + R
    sel, _ = columns_in(t, (lo[0] + m, hi[0] - m, lo[1] + m, hi[1] - m), np.isfinite(t.slope_rad))
    assert sel.sum() >= 20
    slope = float(np.degrees(np.median(t.slope_rad[sel])))
    assert abs(slope - 15.0) <= 2.0, slope


def test_clearance_under_the_slab_within_one_voxel() -> None:
    """Red, position 1, looking north into the void under the fallen slab: where the map has both the ground
    and the slab's underside over a column, the clearance is within one voxel of the true free height."""
    arena = get_arena("red")
    t = terrain(voxel_states(scan_ir(arena, ["1"], (-60.0, 60.0), (-30.0, 30.0))))
    # Under the slab, a voxel and a half from its open sides (y = 1.8, 3.6 m) and from the stub (x = 3.8 m).
    box = (1.35, 3.8 - 1.5 * R, 1.8 + 1.5 * R, 3.6 - 1.5 * R)
    sel, c = columns_in(t, box, np.isfinite(t.clearance_m) & t.measured)
    assert sel.sum() >= 10
    truth = true_clearances(arena, c[sel], R)
    finite = np.all(np.isfinite(truth), axis=1)
    assert finite.mean() > 0.9
    cl = t.clearance_m[sel][finite]
    tr = truth[finite]
    assert np.all((cl >= tr[:, 0] - R - 1e-9) & (cl <= tr[:, 1] + R + 1e-9)), np.c_[cl, tr]
    assert cl.max() > 0.3  # the robot fits under its high end


def test_red_arena_voids() -> None:
    """The red arena's slab is open on both sides (y = 1.8 and 3.6 m): by its geometry the space under it is no
    enclosed void, and seen into from position 1 nothing under it is reported. The arena's one enclosed void
    of 0.02 m^3 or more (at the closing of 0.1 m) is the space among the chunks of the second rubble pile; the
    scans from positions 3 and 4 look into it through the gaps between the chunks (26 of its 470 voxels seen
    free, measured), so it is not reported. (Its sides against the south and east walls are seen from no named
    position: unseen, it could not have been closed either.)"""
    arena = get_arena("red")
    truth = true_voids(arena, (-0.2, -0.2, -0.6), (8.2, 6.2, 1.4), R, CLOSING_M)
    big = [(ijk, vol, c) for ijk, vol, c in truth if vol >= 0.02]
    assert len(big) == 1
    ijk, vol, centroid = big[0]
    assert vol == pytest.approx(0.0588, abs=0.002) and math.dist(centroid, (6.89, 1.68, 0.09)) < 0.05
    under_slab = [c for _, _, c in truth if 1.35 <= c[0] <= 3.8 and 1.8 <= c[1] <= 3.6]
    assert sum(vol for _, vol, c in truth if 1.35 <= c[0] <= 3.8 and 1.8 <= c[1] <= 3.6) < 0.02, under_slab
    m = scan_ir(arena, ["1"], (-60.0, 60.0), (-30.0, 30.0))
    for v in find_voids(voxel_states(m), min_volume_m3=0.0):
        x, y, _ = v.centroid_m
        assert not (1.35 <= x <= 3.8 and 1.8 <= y <= 3.6), v
    m = scan_ir(arena, ["3", "4"], (-90.0, 90.0), (-30.0, 30.0))
    states = voxel_states(m)
    assert seen_into(states, ijk) > 0
    assert find_voids(states) == ()


def test_enclosed_void_found_and_the_one_seen_into_not() -> None:
    """Two tents in a room, scanned from around: the closed one's void is found, its centroid within 0.2 m of
    the true one's; the other, enclosed too (its slot is narrower than twice the closing) but looked into
    through its slot, is not reported."""
    arena = tents()
    m = scan_ir(arena, ["1", "2", "3", "5"], (-70.0, 70.0), (-30.0, 35.0))
    states = voxel_states(m)
    truth = [t for t in true_voids(arena, (-2.6, -3.3, -0.1), (2.6, 3.3, 1.3), R, CLOSING_M) if t[1] >= 0.02]
    assert len(truth) == 2  # both tents are enclosed voids by their geometry
    found = find_voids(states)
    for ijk, _, centroid in truth:
        near = [f for f in found if math.dist(f.centroid_m, centroid) <= 0.2]
        if centroid[1] > 0:  # the closed tent: never seen into, found
            assert seen_into(states, ijk) == 0 and len(near) == 1, (centroid, found)
        else:  # the slotted one: rays went in through the slot, not reported
            assert seen_into(states, ijk) > 0 and near == [], (centroid, found)
    assert len(found) == 1
