"""One preparation of readings (mapping.beams) behind both paths: the map fuses exactly what reading_voxels gives."""

import dataclasses
import math

import numpy as np
import pytest

from rescuemap.errors import ArrayError, ConfigError, PoseError
from rescuemap.geometry.frames import transform_from
from rescuemap.geometry.grid import INDEX_LIMIT
from rescuemap.mapping.beams import ANGULAR_AXIS, ANGULAR_CONE, ANGULAR_ZERO, beam_model, prepare_beams
from rescuemap.mapping.fusion import Bayes, Count, Dumb, Fusion
from rescuemap.mapping.sensor_model import occupancy, reading_voxels
from rescuemap.mapping.sensors import IR, SONAR, ReadingStatus, SensorSpec
from rescuemap.mapping.voxelmap import VoxelMap

RES = 0.05
IR_ZERO = dataclasses.replace(IR, name="ir0", angular_term=False)
SHORT_SONAR = dataclasses.replace(SONAR, name="short", max_range_m=3.0)


def _pose(origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    a = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(a, d)
    y /= np.linalg.norm(y)
    return transform_from(np.column_stack([d, y, np.cross(d, y)]), origin)


def _edge(spec: SensorSpec, inside: bool) -> float:
    """A coordinate just inside (or just outside) the origins whose whole range the grid addresses."""
    limit = (INDEX_LIMIT - 1) * RES - spec.max_range_m
    return limit - 0.01 if inside else limit + 0.01


def _readings(spec: SensorSpec) -> list[tuple[np.ndarray, float]]:
    """Poses and distances across the model's cases: near and far, a no-return, at max range, at the grid's edges."""
    rng = np.random.default_rng(17)
    out = [(_pose(rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)), float(d)) for d in rng.uniform(0.2, 4.9, 6)]
    out += [(_pose(np.array([0.01, 0.02, 0.03]), np.array([1.0, 0.3, -0.2])), d) for d in (math.inf, 5.0, 1.0)]
    # At the grid's edges, looking outward along each axis sign.
    out += [(_pose(np.array([_edge(spec, True), 0.3, -0.2]), np.array([1.0, 0.02, 0.01])), 4.8)]
    out += [(_pose(np.array([0.1, 0.2, -_edge(spec, True)]), np.array([0.01, -0.02, -1.0])), math.inf)]
    return out


def _fused(fusion: Fusion, p: np.ndarray) -> np.ndarray:
    """The value a voxel never seen takes from one reading's P(occupied) ``p``, in float32 as the map stores it."""
    return fusion.update(np.zeros(p.size), np.zeros(p.size, bool), p).astype(np.float32)


@pytest.mark.parametrize("spec", [SONAR, IR, IR_ZERO], ids=["sonar", "ir", "ir-thesis-term"])
@pytest.mark.parametrize("own_error", [None, 0.07, math.nan], ids=["curve", "own", "nan-keeps-curve"])
@pytest.mark.parametrize(("fusion", "bounded"), [(Bayes(prior=0.5), False), (Bayes(prior=0.5), True), (Dumb(), False)])
def test_the_map_fuses_exactly_the_voxels_and_probabilities_reading_voxels_gives(
    spec: SensorSpec, own_error: float | None, fusion: Fusion, bounded: bool
) -> None:
    for T, d in _readings(spec):
        rv = reading_voxels(spec, T, d, RES, binary=fusion.binary, bounded=bounded, error_m=own_error)
        m = VoxelMap(RES, fusion, bounded_model=bounded, model=None)
        st = m.insert_readings(spec, T[None], [d], error_m=None if own_error is None else [own_error])
        order = np.argsort(rv.keys)
        assert rv.keys.size > 0 and st.voxel_updates == st.new_voxels == rv.keys.size
        np.testing.assert_array_equal(m.keys, rv.keys[order])
        # The same P(occupied) to the last bit: the map holds exactly what the fusion makes of it.
        np.testing.assert_array_equal(m.values, _fused(fusion, rv.p_occupied[order]))


@pytest.mark.parametrize("spec", [SONAR, IR], ids=["sonar", "ir"])
def test_an_own_error_widens_region_one_as_a_wider_curve_does(spec: SensorSpec) -> None:
    T = _pose(np.array([0.01, 0.02, 0.03]), np.array([1.0, 0.2, 0.1]))
    wide = dataclasses.replace(spec, max_error_m=0.3)  # E(2 m) = 0.12 m
    own = reading_voxels(spec, T, 2.0, RES, error_m=0.12)
    curve = reading_voxels(wide, T, 2.0, RES)
    np.testing.assert_array_equal(own.keys, curve.keys)
    np.testing.assert_array_equal(own.p_occupied, curve.p_occupied)
    assert np.count_nonzero(own.region == 1) > np.count_nonzero(reading_voxels(spec, T, 2.0, RES).region == 1)


@pytest.mark.parametrize("spec", [SONAR, IR], ids=["sonar", "ir"])
def test_both_paths_refuse_the_same_poses_at_the_grid_limit(spec: SensorSpec) -> None:
    for T in (
        _pose(np.array([_edge(spec, False), 0.0, 0.0]), np.array([1.0, 0.0, 0.0])),
        _pose(np.array([0.0, -_edge(spec, False), 0.0]), np.array([0.0, -1.0, 0.0])),
    ):
        with pytest.raises(PoseError, match=r"sensor pose 0: origin .* lies outside the addressable grid at 0.05 m"):
            reading_voxels(spec, T, 1.0, RES)
        m = VoxelMap(RES)
        with pytest.raises(PoseError, match=r"sensor pose 0: origin .* lies outside the addressable grid"):
            m.insert_readings(spec, T[None], [1.0])
        assert len(m) == 0 and m.stats.readings == 0


def test_the_grid_limit_is_each_reading_s_own_sensor_s_range() -> None:
    # An origin that leaves room for 3 m but not for 5 m: fine for the short sonar, refused for the IR.
    x = 0.5 * (_edge(SHORT_SONAR, True) + _edge(IR, True))
    T = _pose(np.array([x, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    m = VoxelMap(RES)
    m.insert_mixed([SHORT_SONAR, IR], [0], T[None], [2.0])
    assert len(m) == reading_voxels(SHORT_SONAR, T, 2.0, RES).keys.size > 0
    with pytest.raises(PoseError, match=r"sensor pose 1: .* \(\|x\|, \|y\|, \|z\| < 52424 m for a 5.0 m range\)"):
        m.insert_mixed([SHORT_SONAR, IR], [0, 1], np.stack([T, T]), [2.0, 2.0])
    # A reading that touches no voxel needs no room: an invalid IR reading there is only counted.
    st = m.insert_mixed([SHORT_SONAR, IR], [0, 1], np.stack([T, T]), [2.0, math.nan])
    assert st.by_status["invalid"] == 1


def test_beams_carry_the_band_of_each_reading() -> None:
    specs = [SONAR, IR]
    model = beam_model(specs, RES)
    poses = np.stack([_pose(np.array([0.1, 0.2, 0.3]), np.array([0.0, 2.0, 0.0]))] * 6)
    poses[:, :3, 0] *= 1.0 + 1e-12  # an axis a rounding off unit length comes out unit
    dist = [2.0, 2.0, math.inf, math.nan, 4.0, 5.0]
    beams, status = prepare_beams(
        specs, model, [0, 1, 0, 1, 1, 1], poses, dist, error_m=[np.nan, 0.1, 0.2, 0, np.nan, 0.3]
    )
    assert status.tolist() == [0, 0, 1, 3, 0, 1]
    assert beams.sensor.tolist() == [0, 1, 0, 1, 1]
    # E(2 m) = 0.02 m plus half a voxel for the cone; the IR's own 0.1 m; a no-return has no Region I.
    np.testing.assert_allclose(beams.band, [0.02 + 0.025, 0.1, 0.0, 0.04, 0.0])
    np.testing.assert_array_equal(beams.reading, [2.0, 2.0, math.inf, 4.0, math.inf])
    np.testing.assert_allclose(beams.axis, np.tile([0.0, 1.0, 0.0], (5, 1)), atol=1e-15)
    np.testing.assert_array_equal(beams.origin, np.tile([0.1, 0.2, 0.3], (5, 1)))
    ideal, _ = prepare_beams(specs, model, [0, 1], poses[:2], [2.0, 2.0], error_m=[0.3, 0.3], ideal=True)
    np.testing.assert_allclose(ideal.band, [0.025, 0.0])
    dumb, _ = prepare_beams(specs, beam_model(specs, RES, binary=True), [0, 1], poses[:2], [2.0, 2.0])
    np.testing.assert_allclose(dumb.band, [0.025, 0.0])
    assert model.angular.tolist() == [ANGULAR_CONE, ANGULAR_AXIS]
    assert beam_model([IR_ZERO], RES).angular.tolist() == [ANGULAR_ZERO]


def test_bad_input_to_the_preparation() -> None:
    model = beam_model([SONAR], RES)
    T = np.stack([np.eye(4)] * 2)
    with pytest.raises(ArrayError, match=r"distances_m must have shape \(n,\), got \(1, 2\)"):
        prepare_beams([SONAR], model, [0, 0], T, [[1.0, 2.0]])
    with pytest.raises(ArrayError, match=r"need one integer sensor index per reading; got int64\(1,\) for 2"):
        prepare_beams([SONAR], model, [0], T, [1.0, 2.0])
    with pytest.raises(ArrayError, match=r"error_m needs one finite error >= 0 \(or NaN\) .* reading 1 is inf"):
        prepare_beams([SONAR], model, [0, 0], T, [1.0, 2.0], error_m=[0.1, math.inf])
    with pytest.raises(ArrayError, match=r"sensor2world must have shape \(4, 4\), got \(3, 3\)"):
        reading_voxels(SONAR, np.eye(3), 1.0, RES)
    with pytest.raises(ConfigError, match="the beam model is of 1 sensors, not of the 2 given"):
        prepare_beams([SONAR, IR], model, [0, 1], T, [1.0, 2.0])
    with pytest.raises(ConfigError, match=r"max_occupied must be within \(0, 1\], got 0"):
        beam_model([SONAR], RES, max_occupied=0)
    with pytest.raises(ConfigError, match=r"max_occupied must be within \(0, 1\], got True"):
        reading_voxels(SONAR, np.eye(4), 1.0, RES, max_occupied=True)
    with pytest.raises(ConfigError, match="resolution_m must be within"):
        beam_model([SONAR], 0.0)
    with pytest.raises(PoseError, match="sensor pose 0 is not finite"):
        reading_voxels(SONAR, np.full((4, 4), np.nan), 1.0, RES)


def test_a_count_map_of_one_reading_holds_its_voxels_once() -> None:
    T = _pose(np.array([0.01, 0.02, 0.03]), np.array([1.0, 0.3, 0.2]))
    for spec in (SONAR, IR):
        c = VoxelMap(RES, Count())
        c.insert_reading(spec, T, 3.0)
        # The map's model's voxels (the default's thin line band leaves a line's band beyond its end voxel out).
        own = reading_voxels(spec, T, 3.0, RES, model=c.sensor_models([spec])[0])
        np.testing.assert_array_equal(c.keys, np.sort(own.keys))
        assert np.all(c.values == 1.0)


def test_the_point_wise_formula_follows_the_kernels_rules() -> None:
    # A no-return is all Region II, capped at 0.5 as in the kernels; the book's 1 - m would reach 0.9 here.
    p, region = occupancy([0.5, 4.5], [0.0, 0.08], reading=math.inf, tolerance=0.0, max_range=5.0, half_angle=0.1)
    assert region.tolist() == [2, 2]
    np.testing.assert_allclose(p, [0.05, 0.5])
    T = _pose(np.array([0.01, 0.02, 0.03]), np.array([1.0, 0.3, 0.2]))
    v = reading_voxels(SONAR, T, math.inf, RES)
    assert v.status == ReadingStatus.NO_RETURN and v.p_occupied.max() == 0.5
    # A cone read without its angular term still ends at its half angle.
    p, region = occupancy([1.0, 1.0], [0.05, 0.2], reading=2.0, tolerance=0.1, max_range=5.0, half_angle=0.1,
                          angular_term=False)  # fmt: skip
    assert region.tolist() == [2, 3] and p[0] == pytest.approx(1.0 - 0.5 * 0.8) and math.isnan(p[1])
