"""The carve fusion (issue 15, session 9): tallies of hits and carves, and the carving of a raster of cones."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ConfigError
from rescuemap.mapping.fusion import CARVE_CAP, Carve, make_fusion
from rescuemap.mapping.sensors import IR, SONAR, SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.02


def _fused(ps: list[float], fusion: Carve | None = None) -> float:
    f = fusion or Carve()
    v = np.zeros(1)
    for i, p in enumerate(ps):
        v = f.update(v, i > 0, [p])
    return float(v[0])


def test_tallies_worked_numbers() -> None:
    # Two hits (0.7 > 0.5) and three carves (0.4 < 0.5); 0.5 (a no-return of weight 0) tells nothing.
    v = _fused([0.7, 0.4, 0.4, 0.5, 0.9, 0.0])
    assert v == 2 * 4096 + 3
    hits, carves = Carve.counts([v, 0.0, 4096.0, 7.0])
    assert hits.tolist() == [2, 0, 1, 0] and carves.tolist() == [3, 0, 0, 7]
    # P = k / (k + c) with a hit, 0 without: occupied (> 0.5) while c < k.
    p1 = Carve().to_probability([4096.0, 4097.0, 2 * 4096.0 + 3, 5.0])
    assert p1.tolist() == [1.0, 0.5, 0.25, 0.0]
    p3 = Carve(carves=3).to_probability([4096.0 + 2, 4096.0 + 3])
    assert p3.tolist() == pytest.approx([0.6, 0.5])


def test_tallies_saturate_exactly_in_float32() -> None:
    full = CARVE_CAP * 4096.0 + CARVE_CAP
    assert full < 2**24  # exact in the store's float32
    f = Carve()
    assert float(f.update([full], [True], [0.9])[0]) == full
    assert float(f.update([full], [True], [0.1])[0]) == full
    assert float(np.float32(full)) == full


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from([0.0, 0.4, 0.5, 0.6, 1.0]), min_size=1, max_size=40), st.randoms())
def test_order_free(ps: list[float], rnd: object) -> None:
    shuffled = list(ps)
    rnd.shuffle(shuffled)  # type: ignore[attr-defined]
    assert _fused(ps) == _fused(shuffled)
    assert _fused(ps) == sum(p > 0.5 for p in ps) * 4096 + sum(p < 0.5 for p in ps)


def test_config_validated() -> None:
    assert make_fusion({"name": "carve", "carves": 2}) == Carve(carves=2)
    assert Carve(carves=np.int64(3)).carves == 3  # type: ignore[arg-type]
    assert Carve(carves=2).to_dict() == {"name": "carve", "carves": 2, "cone_error_scale": 1.0}
    assert make_fusion(dict(Carve(cone_error_scale=0.5).to_dict())) == Carve(cone_error_scale=0.5)
    assert not Carve(cone_error_scale=0).binary and Carve(cone_error_scale=0).cone_error_scale == 0.0
    for bad_scale in (-0.1, 1.5, math.nan, "half"):
        with pytest.raises(ConfigError, match=r"carve\.cone_error_scale must be"):
            Carve(cone_error_scale=bad_scale)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="tallies of hits and carves"):
        Carve().from_probability([0.5])


def _look(d: np.ndarray) -> np.ndarray:
    """Poses (n, 4, 4) at the origin looking along the unit directions ``d`` (n, 3) (sensor +x)."""
    poses = np.repeat(np.eye(4)[None], d.shape[0], axis=0)
    for i, x in enumerate(d):
        up = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
        y = np.cross(up, x)
        y /= np.linalg.norm(y)
        poses[i, :3, :3] = np.stack([x, y, np.cross(x, y)], axis=1)
    return poses


def _raster(half_width_rad: float, step_rad: float) -> np.ndarray:
    a = np.arange(-half_width_rad, half_width_rad + 1e-12, step_rad)
    pan, tilt = (g.ravel() for g in np.meshgrid(a, a))
    return np.stack([np.cos(tilt) * np.cos(pan), np.cos(tilt) * np.sin(pan), np.sin(tilt)], axis=1)


def _first_echo(d: np.ndarray, normal: np.ndarray, offset: float, beta: float) -> np.ndarray:
    """The ideal first echo of each cone of axis ``d`` on the plane ``normal . x = offset`` seen from the origin:
    the cone's ray nearest the normal, at angle max(theta - beta, 0) from it."""
    theta = np.arccos(np.clip(d @ normal, -1.0, 1.0))
    out: np.ndarray = offset / np.cos(np.maximum(theta - beta, 0.0))
    return out


#: A sonar-ring transducer's 15-degree beam, ideal: its Region I arcs reach well into the air.
WIDE = replace(SONAR, half_angle_rad=math.radians(7.5)).ideal()
FIELD = math.radians(20.0)


def _carving(normal: np.ndarray, offset: float, step: float) -> tuple[VoxelMap, np.ndarray, np.ndarray]:
    """The carving of a raster (step ``step``) of ideal first echoes on a plane; each voxel's signed distance
    from the plane (positive behind it), and whether it lies inside the raster by a half beam (the outermost
    cones' outer arcs have no neighbour to carve them)."""
    d = _raster(FIELD, step)
    m = VoxelMap(RES, Carve(), model="constant", threads=1)
    m.insert_readings(WIDE, _look(d), _first_echo(d, normal, offset, WIDE.half_angle_rad))
    c = m.centers()
    pan = np.arctan2(c[:, 1], c[:, 0])
    tilt = np.arctan2(c[:, 2], np.hypot(c[:, 0], c[:, 1]))
    inner = np.maximum(np.abs(pan), np.abs(tilt)) <= FIELD - WIDE.half_angle_rad
    return m, c @ normal - offset, inner


def test_carving_of_a_wall_facing_the_sensor_is_the_wall() -> None:
    m, depth, inner = _carving(np.array([1.0, 0.0, 0.0]), 1.01, WIDE.half_angle_rad)  # a stop every half beam
    occupied = m.probabilities() > 0.5
    hits, _ = Carve.counts(m.values)
    # The cones' Region I arcs reach 0.12 m into the air; what the carving keeps inside the raster is the wall's
    # voxel layer (centres at 1.01 m) and at most the layer before it.
    assert np.max(np.abs(depth[hits > 0])) == pytest.approx(0.12)
    kept = depth[occupied & inner]
    assert kept.size > 400
    assert kept.min() == pytest.approx(-RES) and kept.max() == pytest.approx(0.0)
    # And the wall is all there: every voxel of its layer inside the raster is occupied.
    layer = (np.abs(depth) < 1e-9) & inner
    assert layer.sum() > 300 and occupied[layer].all()


@pytest.mark.parametrize("stops_per_beam", [2, 1])
def test_carving_of_an_oblique_plane_is_within_a_raster_step(stops_per_beam: int) -> None:
    # A plane at 35 degrees to the view. A cone's first echo comes from its ray nearest the normal; of the cones
    # that hold a voxel at angle phi from the normal, the raster has one whose nearest ray is within a step s
    # of phi, so the carving leaves at most the air between the plane at phi and at phi - s: d tan(phi) s
    # across the plane (d its distance), plus a voxel (the band's half voxel and a centre's offset from the
    # surface it holds).
    tilt = math.radians(35.0)
    step = 2 * WIDE.half_angle_rad / stops_per_beam
    m, depth, inner = _carving(np.array([math.cos(tilt), math.sin(tilt), 0.0]), 1.0, step)
    occupied = m.probabilities() > 0.5
    bound = math.tan(tilt + FIELD - WIDE.half_angle_rad) * step + RES
    kept = np.abs(depth[occupied & inner])
    assert kept.size > 300 and kept.max() <= bound
    hits, _ = Carve.counts(m.values)
    arcs = (hits > 0) & inner
    if stops_per_beam == 2:
        # The experiment's raster (a stop every half beam): most of the arcs are carved, the deepest too.
        assert np.count_nonzero(occupied & inner) < 0.5 * np.count_nonzero(arcs)
        assert kept.max() < 0.6 * np.max(np.abs(depth[arcs]))
    else:
        # A stop every beam: neighbouring cones do not overlap, so nothing carves anything.
        assert np.count_nonzero(occupied & inner) == np.count_nonzero(arcs)


def test_streaming_insertion_is_the_batch_map(tmp_path: Path) -> None:
    # Each reading fused on its own, in any order, gives the map of one batch: the tallies only add.
    normal = np.array([math.cos(0.6), math.sin(0.6), 0.0])
    d = _raster(math.radians(10.0), WIDE.half_angle_rad)
    poses, dist = _look(d), _first_echo(d, normal, 1.0, WIDE.half_angle_rad) + 0.01 * np.cos(np.arange(len(d)))
    noisy = replace(WIDE, max_error_m=0.05)
    for fusion in (Carve(), Carve(cone_error_scale=0.5), Carve(cone_error_scale=0.0)):
        batch = VoxelMap(RES, fusion, model="constant", threads=2)
        batch.insert_readings(noisy, poses, dist)
        one = VoxelMap(RES, fusion, model="constant", threads=1)
        for i in np.random.default_rng(1).permutation(len(d)):
            one.insert_reading(noisy, poses[i], float(dist[i]))
        assert len(batch) > 1000 and one == batch
    # A carve map's file keeps its tallies and its fusion's parameters.
    assert VoxelMap.load(batch.save(tmp_path / "carve.npz")) == batch


def test_cone_error_scale_narrows_a_cones_regions_not_a_lines() -> None:
    def shell(spec: SensorSpec, scale: float) -> tuple[float, float]:
        m = VoxelMap(RES, Carve(cone_error_scale=scale), model="constant", threads=1)
        m.insert_reading(spec, np.eye(4), 2.0)
        hits, carves = Carve.counts(m.values)
        c = m.centers()
        axis = np.hypot(c[:, 1], c[:, 2]) < RES  # a cone's four columns about the axis, a line's one
        return float(c[axis & (hits > 0), 0].min()), float(c[axis & (carves > 0), 0].max())

    # One 2 m reading, E(2 m) = 0.02 m. A cone's voxel centres sit at odd hundredths, r = x + 0.00005 m on the
    # columns about the axis: s = 1 takes r in 1.97..2.03 (E plus half a voxel), s = 0.5 1.98..2.02, s = 0
    # 1.99..2.01; Region II (r < 2 - band) ends before each.
    assert shell(SONAR, 1.0) == pytest.approx((1.97, 1.95))
    assert shell(SONAR, 0.5) == pytest.approx((1.99, 1.97))
    assert shell(SONAR, 0.0) == pytest.approx((1.99, 1.97))
    # A line keeps its whole E at any scale: its crossings of 1.96..2.04 are Region I, 1.94..1.96 the last of II.
    assert shell(IR, 1.0) == shell(IR, 0.0) == pytest.approx((1.97, 1.95))
