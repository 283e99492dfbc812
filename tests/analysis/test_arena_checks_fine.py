"""The analysis of maps like the experiment's, at its 0.02 m voxels, checked against the arenas' truth (issue 17).

Maps are built as the experiment's best variant builds them: log-odds, the default (bounded) model, the PTZ
raster of the default step (half the sonar's beam) over the part of the scene a check looks at, the simulator's
noise (U(-E, E), E = 0.01 m per metre), IR alone and the fused sonar+IR map, on two noise seeds; the step field
of the orange arena of seeds 0 and 1 (two fields). Scans are made once per module (fixtures).

At 0.02 m a reading's error band (2E, 0.04 m at 2 m: two columns) is wider than a voxel: a reading cannot place
an edge better than that, so a column's truth is the range of true heights over its square grown by the band
2E(d) (d its distance from the robot; :func:`rescuemap.analysis.evidence.error_band_m`), where the 0.05 m
checks (``test_arena_checks.py``) take the square alone. Heights must then be within one voxel (0.02 m) of it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from arena_truth import seen_into, tents, true_clearances, true_tops, true_voids
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan, ScanConfig, build_map, raster, run_scan
from rescuemap.analysis.evidence import error_band_m, surface_states
from rescuemap.analysis.terrain import Terrain, terrain
from rescuemap.analysis.voids import CLOSING_M, find_voids
from rescuemap.analysis.voxelstates import voxel_states
from rescuemap.arenas import Arena, get_arena
from rescuemap.mapping.fusion import LogOdds
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap
from rescuemap.sim import MujocoBackend, SimConfig

pytestmark = pytest.mark.slow

R = 0.02
SEEDS = (7, 8)
FIELD_SEEDS = (0, 1)
SPECS = {"sonar": SONAR, "ir": IR}
#: The step field of the orange arena (any seed): 8 x 12 posts of 0.15 m from (0.4, 3.6).
FIELD = (0.4, 1.6, 3.6, 5.4)

_F64 = NDArray[np.float64]


def scan(arena: Arena, position: str, pan_deg: tuple[float, float], tilt_deg: tuple[float, float], seed: int) -> Scan:
    """One raster from a named position over the given pan and tilt ranges (degrees, tilt down positive)."""
    cfg = ScanConfig(
        pan_min_rad=math.radians(pan_deg[0]), pan_max_rad=math.radians(pan_deg[1]),
        tilt_min_rad=math.radians(tilt_deg[0]), tilt_max_rad=math.radians(tilt_deg[1]),
    )  # fmt: skip
    pans, tilts = raster(cfg)
    backend = MujocoBackend(arena, start=position, config=SimConfig(noise_seed=seed))
    return run_scan(backend, pans, tilts, position=position)


def fuse(scans: list[Scan], sensor: str) -> VoxelMap:
    """The map of ``sensor`` (``ir`` or ``both``) over the scans, as the experiment builds one."""
    out: VoxelMap | None = None
    for s in scans:
        part = build_map(s, sensor, ideal=False, fusion=LogOdds(), specs=SPECS, resolution_m=R, model="default")
        if out is None:
            out = part
            continue
        for name in ("sonar", "ir") if sensor == "both" else ("ir",):
            b = s.batch(name, ideal=False)
            out.insert_readings(SPECS[name], b.sensor2world, b.distance_m)
    assert out is not None
    return out


def robot_xyz(arena: Arena, position: str) -> tuple[float, float, float]:
    p = arena.position(position)
    return (p.x, p.y, arena.floor_z)


def ground_layer(m: VoxelMap, where: tuple[float, float, float], *, evidence: bool = True) -> Terrain:
    """The terrain of ``m`` as ``analyze_map`` builds it (on the surface evidence, from the robot at ``where``)."""
    states = voxel_states(m)
    if evidence:
        states = surface_states(states, m, sensor_xyz_m=where)[0]
    return terrain(states)


def in_box(
    t: Terrain, box: tuple[float, float, float, float], mask: NDArray[np.bool_]
) -> tuple[NDArray[np.bool_], _F64]:
    c = t.cell_centers()
    x0, x1, y0, y1 = box
    return mask & (c[..., 0] > x0) & (c[..., 0] < x1) & (c[..., 1] > y0) & (c[..., 1] < y1), c


def band_of(xy: _F64, where: tuple[float, float, float]) -> _F64:
    """The error band 2E (n,) at the columns ``xy`` (n, 2), from the robot at ``where``."""
    return error_band_m(np.hypot(xy[:, 0] - where[0], xy[:, 1] - where[1]), (IR,))


def field_tops(arena: Arena) -> tuple[_F64, _F64, _F64]:
    """The step field's true top heights on a 5 mm raster over it and a band around it (the floor's top, 0, off
    the posts): xs (nx,), ys (ny,), tops (nx, ny); read off the posts' boxes, checked against the solids."""
    xs = np.arange(FIELD[0] - 0.15, FIELD[1] + 0.15, 0.005) + 0.0025
    ys = np.arange(FIELD[2] - 0.15, FIELD[3] + 0.15, 0.005) + 0.0025
    tops = np.zeros((xs.size, ys.size))
    posts = [s for s in arena.shapes if s.kind == "step_field"]
    assert len(posts) == 96
    for s in posts:
        lo, hi = s.aabb()
        inside = np.ix_((xs >= lo[0]) & (xs <= hi[0]), (ys >= lo[1]) & (ys <= hi[1]))
        tops[inside] = np.maximum(tops[inside], hi[2])
    probe = np.array([[0.4 + 0.15 * (i + 0.5), 3.6 + 0.15 * (j + 0.5)] for i in (0, 3, 7) for j in (0, 5, 11)])
    ix = np.searchsorted(xs, probe[:, 0]) - 1
    iy = np.searchsorted(ys, probe[:, 1]) - 1
    np.testing.assert_allclose(tops[ix, iy], true_tops(arena, probe, 0.01)[:, 1], atol=0.0021)
    return xs, ys, tops


def band_truth(xs: _F64, ys: _F64, tops: _F64, xy: _F64, half_m: _F64) -> _F64:
    """(n, 2) lowest and highest true top over each column's square of half side ``half_m`` (n,)."""
    out = np.empty((xy.shape[0], 2))
    for n, ((x, y), h) in enumerate(zip(xy, half_m, strict=True)):
        sub = tops[np.ix_(np.abs(xs - x) <= h + 1e-3, np.abs(ys - y) <= h + 1e-3)]
        out[n] = sub.min(), sub.max()
    return out


def step_field_errors(arena: Arena, t: Terrain, where: tuple[float, float, float]) -> tuple[_F64, _F64, int]:
    """For the columns the map measured in the field: each ground's distance beyond the band's true range
    (<= 0: within it), and each step to a measured east or north neighbour's beyond its true range; how many
    distinct heights (to 0.05 m) were seen."""
    sel, c = in_box(t, FIELD, t.measured)
    xs, ys, tops = field_tops(arena)
    xy = c[sel]
    truth = band_truth(xs, ys, tops, xy, R / 2 + band_of(xy, where))
    g = t.ground_m[sel]
    err = np.maximum(truth[:, 0] - g, g - truth[:, 1])
    rows, cols = np.nonzero(sel)
    index = {(a, b): n for n, (a, b) in enumerate(zip(rows, cols, strict=True))}
    step_err = []
    for (a, b), n in index.items():
        for da, db in ((0, 1), (1, 0)):
            k = index.get((a + da, b + db))
            if k is not None:
                step = g[k] - g[n]
                lo, hi = truth[k, 0] - truth[n, 1], truth[k, 1] - truth[n, 0]
                step_err.append(max(lo - step, step - hi))
    heights = np.unique(np.round(g[err <= R + 1e-9] / 0.05))
    return err, np.asarray(step_err), len(heights)


@pytest.fixture(scope="module")
def step_maps() -> dict[tuple[int, int], tuple[Arena, dict[str, VoxelMap]]]:
    """Orange of seeds 0 and 1, position 1, looking north-west at the step field, noise seeds 7 and 8."""
    out = {}
    for field in FIELD_SEEDS:
        arena = get_arena("orange", field)
        for seed in SEEDS:
            s = scan(arena, "1", (-45.0, 15.0), (-10.0, 25.0), seed)
            out[field, seed] = (arena, {sensor: fuse([s], sensor) for sensor in ("ir", "both")})
    return out


@pytest.mark.parametrize("field", FIELD_SEEDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_step_field_ir_heights_and_steps_within_one_voxel(step_maps, field: int, seed: int) -> None:  # type: ignore[no-untyped-def]
    """IR: every column the map measured in the step field has its ground within one voxel of the true heights
    within its error band, and every step between two measured neighbours within one voxel of the true step."""
    arena, maps = step_maps[field, seed]
    where = robot_xyz(arena, "1")
    err, step_err, heights = step_field_errors(arena, ground_layer(maps["ir"], where), where)
    print(f"step field {field}, seed {seed}, IR: {err.size} columns, {step_err.size} steps, worst {err.max():+.3f} m")
    assert err.size >= 30  # seen from 0.155 m above the floor, the posts show mostly their faces
    assert np.all(err <= R + 1e-9), (err.max(), np.mean(err <= R + 1e-9))
    assert step_err.size >= 20 and np.all(step_err <= R + 1e-9), step_err.max()
    assert heights >= 3  # several of the field's heights were seen, not the floor only


@pytest.mark.parametrize("field", FIELD_SEEDS)
@pytest.mark.parametrize("seed", SEEDS)
def test_step_field_fused_map_share_within_one_voxel(step_maps, field: int, seed: int) -> None:  # type: ignore[no-untyped-def]
    """Sonar and IR fused: the sonar's Region I spans its cone's cross-section (0.087 m at 2 m, four voxels) at
    the range of its nearest hit, so it hangs over and beside the posts. Taking only the surface evidence
    (:func:`~rescuemap.analysis.evidence.surface_states`) removes most of it; what remains, measured: 78 to 86 %
    of the measured columns within one voxel of the band's truth (47 to 55 % without the evidence filter), the
    rest mostly one to three voxels high where several cones' arcs over a top reinforce each other (P up to
    0.93). Not every column holds: the share is pinned, and the filter must help."""
    arena, maps = step_maps[field, seed]
    where = robot_xyz(arena, "1")
    err, _, _ = step_field_errors(arena, ground_layer(maps["both"], where), where)
    raw, _, _ = step_field_errors(arena, ground_layer(maps["both"], where, evidence=False), where)
    share = float(np.mean(err <= R + 1e-9))
    before = float(np.mean(raw <= R + 1e-9))
    print(f"step field {field}, seed {seed}, fused: {share:.0%} of {err.size} columns ({before:.0%} of {raw.size} raw)")
    assert err.size >= 30
    assert share >= 0.75, share
    assert share > before + 0.05


@pytest.mark.parametrize("sensor", ["ir", "both"])
def test_ramp_slope_within_two_degrees(sensor: str) -> None:
    """Orange, position 2: the 15 degree ramp in front of the robot (crossramp_3, rising north), noise seed 7."""
    arena = get_arena("orange")
    m = fuse([scan(arena, "2", (-35.0, 35.0), (-10.0, 25.0), 7)], sensor)
    t = ground_layer(m, robot_xyz(arena, "2"))
    lo, hi = arena.shape("crossramp_3").aabb()
    g = t.slope_radius_m + R
    sel, _ = in_box(t, (lo[0] + g, hi[0] - g, lo[1] + g, hi[1] - g), np.isfinite(t.slope_rad))
    assert sel.sum() >= 20
    slope = float(np.degrees(np.median(t.slope_rad[sel])))
    print(f"ramp, {sensor}: {slope:.1f} degrees over {int(sel.sum())} columns")
    assert abs(slope - 15.0) <= 2.0, slope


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
    the column's square alone, measured: 78 to 88 % (a clearance of 0.52 m where the truth is 0.542 to 0.548)."""
    square, band = slab_clearance_errors(slab_maps[seed]["ir"])
    print(f"slab, seed {seed}, IR: {np.mean(square <= R + 1e-9):.0%} of {square.size} columns over the square")
    assert square.size >= 10
    assert np.all(band <= R + 1e-9), band
    assert np.mean(square <= R + 1e-9) >= 0.75


@pytest.mark.parametrize("seed", SEEDS)
def test_clearance_under_the_slab_fused_map_share(slab_maps, seed: int) -> None:  # type: ignore[no-untyped-def]
    """Sonar and IR fused: the sonar's arcs under the slab and over the rubble under it (its cone is 0.1 to 0.2 m
    wide there) leave, after the evidence filter, about half of the measured columns within one voxel of the
    band's truth (measured: 46 to 53 %). Pinned, not a pass: the fused map's clearance at 0.02 m does not hold."""
    _, band = slab_clearance_errors(slab_maps[seed]["both"])
    print(f"slab, seed {seed}, fused: {np.mean(band <= R + 1e-9):.0%} of {band.size} columns within the band")
    assert band.size >= 10
    assert np.mean(band <= R + 1e-9) >= 0.4, np.mean(band <= R + 1e-9)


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
    within 0.2 m of the true one's (measured: 0.04 m); the other, enclosed too, but looked into through its slot,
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
