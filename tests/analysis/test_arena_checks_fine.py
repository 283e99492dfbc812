"""The analysis of maps like the experiment's, at its 0.02 m voxels, checked against the arenas' truth (issue 17).

Maps are built as a user gets them: the default preset (log-odds, the default model, a line reading's Region I
its end voxel, the sonar deconvolved; :mod:`.fine_maps`), the PTZ raster of the default step (half the sonar's
beam) over the part of the scene a check looks at, the simulator's noise (U(-E, E), E = 0.01 m per metre), IR
alone and the fused sonar+IR map; the step field of the orange arena of seeds 0 and 1 (two fields) on noise seeds
7 and 8, and a third field (seed 2) on noise seed 9 that no rule was tuned on. Scans and maps are made once per
session (:mod:`.fine_maps`).

At 0.02 m a reading's error band (2E, 0.04 m at 2 m: two columns) is wider than a voxel: a reading cannot place
an edge better than that, so a column's truth is the range of true heights over its square grown by the band
2E(d) (d its distance from the sensors; :func:`rescuemap.analysis.evidence.error_band_m`), where the 0.05 m
checks (``test_arena_checks.py``) take the square alone. Heights must then be within one voxel (0.02 m) of it.

A line reading marks one voxel: the IR measures the columns its readings ended in (each of them, checked), and a
step is judged between two measured columns whose heights the terrain's filling sets side by side (within twice
its fill radius), not only between measured neighbours (rare: the readings are 4 columns apart at 2 m).

The fused map's terrain meets that when the analysis has the scan (``analyze --scan``: the surfaces rest on the
voxels the IR's readings placed). From the map alone it misses a few columns, mostly ones the IR never measured,
whose occupied voxels only the sonar put there; those shares are pinned.
"""

from __future__ import annotations

import numpy as np
import pytest
from arena_truth import true_tops
from numpy.typing import NDArray

from rescuemap.agent.scan import Scan
from rescuemap.analysis.terrain import Terrain
from rescuemap.arenas import Arena, get_arena

from .fine_maps import R, band_of, fuse, ground_layer, in_box, ir_end_columns, scan, sensor_xyz

pytestmark = pytest.mark.slow

#: (arena seed, noise seed): two fields on two noise seeds, and a held-out third field on a third noise seed.
CASES = ((0, 7), (0, 8), (1, 7), (1, 8), (2, 9))
#: The step field of the orange arena (any seed): 8 x 12 posts of 0.15 m from (0.4, 3.6).
FIELD = (0.4, 1.6, 3.6, 5.4)

_F64 = NDArray[np.float64]


_TOPS: dict[int, tuple[_F64, _F64, _F64]] = {}


def field_tops(arena: Arena) -> tuple[_F64, _F64, _F64]:
    """:func:`_field_tops`, once per arena seed."""
    if arena.seed not in _TOPS:
        _TOPS[arena.seed] = _field_tops(arena)
    return _TOPS[arena.seed]


def _field_tops(arena: Arena) -> tuple[_F64, _F64, _F64]:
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


def step_field_errors(
    arena: Arena, t: Terrain, where: tuple[float, float, float], *, grown: bool = True
) -> tuple[_F64, _F64, int]:
    """For the columns the map measured in the field: each ground's distance beyond the band's true range
    (<= 0: within it; over the column's square alone if not ``grown``), and each step between two measured
    columns within twice the terrain's fill radius (0.20 m: the columns whose heights the filling sets side by
    side, each filling the columns within 0.10 m of it; an east or north neighbour is one) beyond its true range;
    how many distinct heights (to 0.05 m) were seen."""
    sel, c = in_box(t, FIELD, t.measured)
    xs, ys, tops = field_tops(arena)
    xy = c[sel]
    truth = band_truth(xs, ys, tops, xy, R / 2 + (band_of(xy, where) if grown else np.zeros(len(xy))))
    g = t.ground_m[sel]
    err = np.maximum(truth[:, 0] - g, g - truth[:, 1])
    # Every pair once, k after n: the step from n to k and the range of true steps between their bands.
    n, k = np.triu_indices(len(g), 1)
    near = np.hypot(*(xy[k] - xy[n]).T) <= 2 * t.fill_radius_m + 1e-9
    n, k = n[near], k[near]
    step = g[k] - g[n]
    step_err = np.maximum((truth[k, 0] - truth[n, 1]) - step, step - (truth[k, 1] - truth[n, 0]))
    heights = np.unique(np.round(g[err <= R + 1e-9] / 0.05))
    return err, step_err, len(heights)


def step_scan(field: int, seed: int) -> tuple[Arena, Scan]:
    """Orange of seed ``field``, position 1, looking north-west at the step field, noise seed ``seed``."""
    arena = get_arena("orange", field)
    return arena, scan(arena, "1", (-45.0, 15.0), (-10.0, 25.0), seed)


@pytest.mark.parametrize(("field", "seed"), CASES)
@pytest.mark.parametrize("sensor", ["ir", "both"])
def test_step_field_heights_and_steps_within_one_voxel(field: int, seed: int, sensor: str) -> None:
    """IR alone, and the fused map analysed with its scan: every column an IR reading ended in is measured (the
    analysis keeps each reading's column: a reading marks one voxel), every column the map measured in the step
    field has its ground within one voxel of the true heights within its error band, and every step between two
    measured columns within the fill radius within one voxel of the true step."""
    arena, s = step_scan(field, seed)
    where = sensor_xyz(arena, "1")
    m = fuse((s,), sensor)
    t = ground_layer(m, where) if sensor == "ir" else ground_layer(m, where, scans=[s])
    err, step_err, heights = step_field_errors(arena, t, where)
    square, square_steps, _ = step_field_errors(arena, t, where, grown=False)
    ends = ir_end_columns(t, s, FIELD)
    kept = t.measured[ends[:, 0], ends[:, 1]]
    alone = f"over the square alone {np.mean(square <= R + 1e-9):.0%}, steps {np.mean(square_steps <= R + 1e-9):.0%}"
    print(f"step field {field}, seed {seed}, {sensor}: {kept.sum()} of the {ends.shape[0]} columns IR readings ended "
          f"in measured, {err.size} columns, {step_err.size} steps, worst {err.max():+.3f} m; {alone}")  # fmt: skip
    # Seen from 0.155 m above the floor, the posts show mostly their faces: 17 to 35 columns of IR readings.
    assert ends.shape[0] >= 15 and np.all(kept), ends[~kept]
    assert np.all(err <= R + 1e-9), (err.max(), np.mean(err <= R + 1e-9))
    assert step_err.size >= 20 and np.all(step_err <= R + 1e-9), step_err.max()
    assert heights >= 3  # several of the field's heights were seen, not the floor only


@pytest.mark.parametrize(("field", "seed"), CASES)
def test_step_field_fused_map_alone(field: int, seed: int) -> None:
    """The fused map without its scan. Its sonar is deconvolved (the default preset): each echo's virtual rays end
    on its fitted plane, one voxel each, so a sonar-only column places a top to within a voxel or two, where a
    cone's Region I hung its arc up to ``d tan(beta)`` over the posts (session 10's default: 83 to 93 % of the
    measured columns within one voxel of the band's truth, 52 to 57 % without the surface evidence, 30 to 65 % of
    the sonar-only columns). Measured on the default's maps: 85 to 95 % of 84 to 192 measured columns (81 to 89 %
    without the evidence), 82 to 94 % of the sonar-only ones; of the 17 to 35 columns the IR map measured, all
    but at most one, where a virtual ray's end voxel lies two voxels above the post's top with no free voxel
    between (one cluster: the map does not say which sensor put a voxel there). Pinned: the share, that the
    evidence does not lower it, and at most one miss on a column the IR measured."""
    arena, s = step_scan(field, seed)
    where = sensor_xyz(arena, "1")
    t = ground_layer(fuse((s,), "both"), where)
    err, _, _ = step_field_errors(arena, t, where)
    raw, _, _ = step_field_errors(arena, ground_layer(fuse((s,), "both"), where, evidence=False), where)
    # Which of the fused map's measured columns the IR map measured too (the grids differ in their origins).
    ir = ground_layer(fuse((s,), "ir"), where)
    sel, c = in_box(t, FIELD, t.measured)
    ij = np.floor((c[sel] - np.asarray(ir.origin_xy_m)) / R).astype(np.int64)
    inside = np.all((ij >= 0) & (ij < np.asarray(ir.shape)[::-1]), axis=1)
    by_ir = np.zeros(ij.shape[0], dtype=bool)
    by_ir[inside] = ir.measured[ij[inside, 1], ij[inside, 0]]
    ok = err <= R + 1e-9
    share, before = float(np.mean(ok)), float(np.mean(raw <= R + 1e-9))
    print(f"step field {field}, seed {seed}, fused, map alone: {share:.0%} of {err.size} columns ({before:.0%} of "
          f"{raw.size} raw); {np.mean(ok[by_ir]):.0%} of the {by_ir.sum()} the IR measured, {np.mean(ok[~by_ir]):.0%} "
          f"of the {(~by_ir).sum()} sonar-only")  # fmt: skip
    assert err.size >= 30 and by_ir.sum() >= 15
    assert share >= 0.8 and share >= before, (share, before)
    assert np.sum(~ok & by_ir) <= 1


@pytest.fixture(scope="module")
def ramp_scan() -> tuple[Arena, Scan]:
    """Orange, position 2: the 15 degree ramp in front of the robot (crossramp_3, rising north), noise seed 7."""
    arena = get_arena("orange")
    return arena, scan(arena, "2", (-35.0, 35.0), (-10.0, 25.0), 7)


@pytest.mark.parametrize("sensor", ["ir", "both"])
def test_ramp_slope_within_two_degrees(ramp_scan: tuple[Arena, Scan], sensor: str) -> None:
    """The ramp's median slope within 2 degrees, IR alone and fused (the map alone, as it is most used)."""
    arena, s = ramp_scan
    t = ground_layer(fuse((s,), sensor), sensor_xyz(arena, "2"))
    lo, hi = arena.shape("crossramp_3").aabb()
    g = t.slope_radius_m + R
    sel, _ = in_box(t, (lo[0] + g, hi[0] - g, lo[1] + g, hi[1] - g), np.isfinite(t.slope_rad))
    assert sel.sum() >= 20
    slope = float(np.degrees(np.median(t.slope_rad[sel])))
    print(f"ramp, {sensor}: {slope:.1f} degrees over {int(sel.sum())} columns")
    assert abs(slope - 15.0) <= 2.0, slope
