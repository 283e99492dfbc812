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

import numpy as np
import pytest
from arena_truth import true_tops
from numpy.typing import NDArray

from rescuemap.analysis.terrain import Terrain
from rescuemap.arenas import Arena, get_arena
from rescuemap.mapping.voxelmap import VoxelMap

from .fine_maps import SEEDS, R, band_of, fuse, ground_layer, in_box, robot_xyz, scan

pytestmark = pytest.mark.slow

FIELD_SEEDS = (0, 1)
#: The step field of the orange arena (any seed): 8 x 12 posts of 0.15 m from (0.4, 3.6).
FIELD = (0.4, 1.6, 3.6, 5.4)

_F64 = NDArray[np.float64]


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
    of the measured columns within one voxel of the band's truth (48 to 57 % without the evidence filter), the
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
