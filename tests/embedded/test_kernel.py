"""The mapping kernel on the machine: the cross-check against the desktop kernel over random readings and
poses, the point store's invariants, and its documented errors."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.embedded.assembler import Program
from rescuemap.embedded.crosscheck import AXIS_BOUND, ORIGIN_BOUND_M, check_reading, frame_from_axis, random_reading
from rescuemap.embedded.fixedpoint import ULP
from rescuemap.embedded.kernel import (
    BASE_Z_RANGE_M,
    KEY_HEAD,
    KEY_SPACE,
    Box,
    EmbeddedMapper,
    KernelConfig,
    decode_keys,
    kernel_model,
    kernel_source,
)
from rescuemap.errors import ArrayError, ConfigError, MachineError, ReadingError
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.fusion import Bayes
from rescuemap.mapping.models import DEFAULT_MODEL, Bounded, Constant, Murphy, Spread
from rescuemap.mapping.sensor_model import reading_voxels

CONFIG = KernelConfig(resolution_m=0.02, capacity=60000)
BOUNDED = KernelConfig(resolution_m=0.02, capacity=60000, bounded=True)
SPREAD = KernelConfig.for_model(Spread(free_falloff=True), resolution_m=0.02, capacity=60000)
FLAT = KernelConfig.for_model(Spread(free_falloff=False), resolution_m=0.02, capacity=60000)

Sensor = Literal["sonar", "ir"]
SENSORS: tuple[Sensor, ...] = ("sonar", "ir")


@pytest.fixture(scope="module")
def program() -> Program:
    return CONFIG.program()


@pytest.fixture(scope="module")
def bounded_program() -> Program:
    return BOUNDED.program()


def _program_of(config: KernelConfig, program: Program, bounded_program: Program) -> Program:
    if config.footprint_m is not None:
        return config.program()
    return bounded_program if config.bounded else program


@pytest.mark.parametrize("config", [CONFIG, BOUNDED, SPREAD, FLAT], ids=["book", "bounded", "spread", "flat"])
@pytest.mark.parametrize("sensor", ["sonar", "ir"])
def test_crosscheck_many_random_readings(
    sensor: Sensor, config: KernelConfig, program: Program, bounded_program: Program
) -> None:
    rng = np.random.default_rng(2026 if sensor == "sonar" else 117)
    total_voxels = 0
    own = _program_of(config, program, bounded_program)
    for _ in range(40):
        distance, (xyz, rpy, pan, tilt) = random_reading(rng)
        em = EmbeddedMapper(config, program=own)
        r = check_reading(config, sensor, distance, xyz, rpy, pan, tilt, mapper=em)
        assert r.passed, r
        # the differences are rare and all at boundaries
        assert r.only_desktop + r.only_machine <= max(3, r.n_desktop // 500)
        assert r.n_common >= r.n_desktop - r.only_desktop
        total_voxels += r.n_common
    assert total_voxels > (40_000 if sensor == "sonar" else 2_000)


@pytest.mark.parametrize("config", [CONFIG, BOUNDED, SPREAD, FLAT], ids=["book", "bounded", "spread", "flat"])
def test_crosscheck_near_vertical_cones(config: KernelConfig, program: Program, bounded_program: Program) -> None:
    """Looking up or down: the cone's surface is nearly vertical on one side, the column quadratic's leading
    coefficient nearly 0 and its far root ill-conditioned; the columns near the apex use linear bounds."""
    rng = np.random.default_rng(77)
    for _ in range(30):
        xyz = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-0.2, 0.2))
        rpy = (rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-3, 3))
        tilt = float(rng.choice([-1.0, 1.0]) * rng.uniform(1.40, math.pi / 2))
        em = EmbeddedMapper(config, program=_program_of(config, program, bounded_program))
        r = check_reading(config, "sonar", rng.uniform(0.1, 4.6), xyz, rpy, rng.uniform(-1.5, 1.5), tilt,
                          mapper=em)  # fmt: skip
        assert r.passed, r


@pytest.mark.parametrize("yaw", [0.0, 0.7, 2.0, -2.6])
@pytest.mark.parametrize("offset", [-0.003, 0.0, 0.002])
def test_crosscheck_at_the_critical_orientation(yaw: float, offset: float, program: Program) -> None:
    """The axis beta from the vertical: one side of the cone's surface is vertical, the leading coefficient of
    the column quadratic is ~0 and the runs come from the binary search with the exact test. The robot
    stands on the floor: the key box holds a cone looking up."""
    tilt = -(math.pi / 2 - CONFIG.sonar.half_angle_rad + offset)
    r = check_reading(CONFIG, "sonar", 4.9, (0.0, 0.0, 0.0), (0.0, 0.0, yaw), 0.0, tilt,
                      mapper=EmbeddedMapper(CONFIG, program=program))  # fmt: skip
    assert r.passed, r
    assert r.n_machine > 25_000


@pytest.mark.parametrize("config", [BOUNDED, SPREAD, FLAT], ids=["bounded", "spread", "flat"])
@pytest.mark.parametrize("sensor", ["sonar", "ir"])
def test_bounded_crosscheck_at_the_critical_orientation_and_no_return(
    sensor: Sensor, config: KernelConfig, program: Program, bounded_program: Program
) -> None:
    """The bounded form and the spread one (whose no-return weighs 1/4), with and without the free fall-off, at
    the critical orientation."""
    tilt = -(math.pi / 2 - config.sonar.half_angle_rad)
    own = _program_of(config, program, bounded_program)
    for distance in (4.99, 5.0):  # a valid reading just below R, and a no-return (Region II only, capped)
        r = check_reading(config, sensor, distance, (0.0, 0.0, 0.0), (0.0, 0.0, 0.7), 0.0, tilt,
                          mapper=EmbeddedMapper(config, program=own))  # fmt: skip
        assert r.passed, r
        assert r.n_machine > (25_000 if sensor == "sonar" else 240)


@pytest.mark.parametrize("weight", [0.5, 0.25, 0.125])
@pytest.mark.parametrize("sensor", ["sonar", "ir"])
def test_a_weighted_no_return_crosschecks_and_carves_less(sensor: Sensor, weight: float) -> None:
    """A no-return of weight 2^-k: the kernel shifts the model's term k bits more, the desktop computes
    1/2 - w (1/2 - P); the two agree voxel by voxel, valid readings are untouched, and with a prior of 0.5 each
    carved voxel moves w times as far below 0.5 as with weight 1."""
    weighted = KernelConfig(resolution_m=0.02, capacity=60000, bounded=True, no_return_weight=weight)
    tilt = -0.3
    for distance in (3.0, 5.0):  # a valid reading (unchanged by the weight) and a no-return
        r = check_reading(weighted, sensor, distance, (0.0, 0.0, 0.0), (0.0, 0.0, 0.7), 0.0, tilt)
        assert r.passed, r
    lowered = {}
    for w in (1.0, weight):
        config = KernelConfig(resolution_m=0.02, capacity=60000, prior=0.5, bounded=True, no_return_weight=w)
        em = EmbeddedMapper(config)
        em.reading(sensor, 5.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.3), 0.0, tilt)
        ijk, p = em.points()
        lowered[w] = dict(zip(pack_keys(ijk).tolist(), (0.5 - p).tolist(), strict=True))
    assert lowered[1.0].keys() == lowered[weight].keys()
    full = np.array([lowered[1.0][k] for k in lowered[1.0]])
    part = np.array([lowered[weight][k] for k in lowered[1.0]])
    assert np.all(full >= 0.0) and np.count_nonzero(full > 0.01) > 100
    np.testing.assert_allclose(part, weight * full, atol=4 * ULP)


def test_the_kernel_runs_only_the_no_return_weights_it_can_shift() -> None:
    assert kernel_model("bounded") == Bounded()
    assert kernel_model(Bounded(no_return_weight=0.25)).no_return_weight == 0.25
    assert kernel_model(Spread(no_return_weight=0.125)).no_return_weight == 0.125
    with pytest.raises(ConfigError, match=r"2\^-k"):
        kernel_model(Bounded(no_return_weight=0.3))
    with pytest.raises(ConfigError, match=r"2\^-k .*not 0\.2"):
        kernel_model(Spread(no_return_weight=0.2))
    with pytest.raises(ConfigError, match="book's no-returns with weight 1"):
        kernel_model(Murphy(no_return_weight=0.5))
    with pytest.raises(ConfigError, match="needs the bounded form"):
        KernelConfig(no_return_weight=0.5)
    with pytest.raises(ConfigError, match=r"2\^-k"):
        KernelConfig(bounded=True, no_return_weight=0.3)


def test_the_kernel_runs_any_line_band_share_and_carries_it() -> None:
    assert kernel_model(Spread(line_band_share=1.0)) == Spread()
    assert kernel_model("spread", line_band_share=0.25) == Spread(line_band_share=0.25)
    config = KernelConfig.for_model(Spread(line_band_share=0.25))
    assert (config.line_band_share, config.model) == (0.25, Spread(line_band_share=0.25))
    assert config.defines()["LBS"] == 16384
    with pytest.raises(ConfigError, match="line_band_share is a parameter of the spread model, not of 'murphy'"):
        kernel_model("murphy", line_band_share=0.5)
    with pytest.raises(ConfigError, match=r"line_band_share 0\.5 .* is the spread model's: it needs footprint_m"):
        KernelConfig(bounded=True, line_band_share=0.5)
    with pytest.raises(ConfigError, match="line_band_share"):
        KernelConfig.for_model("spread", line_band_share=0.5)


@dataclass(frozen=True)
class _Sharper(Murphy):
    """A model of the user's, derived from Murphy's, whose formula the kernel does not know."""

    sharpness: float = 2.0


def test_the_kernel_runs_exactly_its_three_models_and_names_the_others() -> None:
    assert type(kernel_model("murphy")) is Murphy
    assert type(kernel_model("spread")) is Spread
    assert kernel_model(Spread(footprint_m=0.3, max_occupied=0.9)) == Spread(footprint_m=0.3, max_occupied=0.9)
    known = "the embedded kernel implements the murphy, bounded, spread models, not"
    with pytest.raises(ConfigError, match=f"{known} 'murphy' \\(_Sharper\\)"):
        kernel_model(_Sharper())
    with pytest.raises(ConfigError, match=f"{known} 'constant' \\(Constant\\)"):
        kernel_model(Constant())
    with pytest.raises(ConfigError, match="unknown sensor model 'octomap'"):
        kernel_model("octomap")
    # spread follows Spread()'s own free_falloff unless it is given
    assert kernel_model("spread").free_falloff is Spread().free_falloff  # type: ignore[union-attr]
    assert kernel_model("spread", free_falloff=False) == Spread(free_falloff=False)
    assert kernel_model(Spread(footprint_m=0.3), free_falloff=True) == Spread(footprint_m=0.3, free_falloff=True)
    with pytest.raises(ConfigError, match="free_falloff is a parameter of the spread model, not of 'bounded'"):
        kernel_model("bounded", free_falloff=False)


def test_a_kernel_config_from_a_model_carries_its_parameters() -> None:
    config = KernelConfig.for_model(Spread(no_return_weight=0.5, max_occupied=0.9, footprint_m=0.3), capacity=100)
    assert (config.bounded, config.max_occupied, config.no_return_weight, config.footprint_m) == (True, 0.9, 0.5, 0.3)
    assert config.model == Spread(no_return_weight=0.5, max_occupied=0.9, footprint_m=0.3)
    assert KernelConfig.for_model("murphy").model == Murphy()
    assert KernelConfig.for_model(Bounded(no_return_weight=0.25)).model == Bounded(no_return_weight=0.25)
    assert config.defines()["SPQ"] == round(math.sin(config.sonar.half_angle_rad) / 0.3 * 65536)
    assert KernelConfig.for_model("bounded").defines()["SPQ"] == 0
    flat = KernelConfig.for_model(Spread(free_falloff=False))
    assert flat.free_falloff is False and flat.model == Spread(free_falloff=False)
    assert (flat.defines()["FLAT2"], KernelConfig.for_model(Spread(free_falloff=True)).defines()["FLAT2"]) == (-1, 0)
    with pytest.raises(ConfigError, match="the model 'spread' sets free_falloff: give them in the model"):
        KernelConfig.for_model("spread", free_falloff=False)
    with pytest.raises(ConfigError, match=r"free_falloff=False .* is the spread model's: it needs footprint_m"):
        KernelConfig(bounded=True, free_falloff=False)
    with pytest.raises(ConfigError, match="free_falloff must be True or False, got 0"):
        KernelConfig(bounded=True, footprint_m=0.2, free_falloff=0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="the model 'spread' sets bounded, footprint_m: give them in the model"):
        KernelConfig.for_model("spread", bounded=False, footprint_m=0.1)
    with pytest.raises(ConfigError, match=r"footprint_m \(the spread model\) needs the bounded form"):
        KernelConfig(footprint_m=0.2)
    with pytest.raises(ConfigError, match=r"footprint_m must be > 0, got -0\.2"):
        KernelConfig(bounded=True, footprint_m=-0.2)
    # a 30-degree beam at 5 m spreads over an arc of 1.29 m: a footprint of 1 cm would need n - 1 = 16,700
    wide = replace(CONFIG.sonar, half_angle_rad=math.radians(15.0))
    with pytest.raises(ConfigError, match=r"footprint_m 0\.01 is too small for the kernel: .* = 129\.4 exceeds 128"):
        KernelConfig(sonar=wide, bounded=True, footprint_m=0.01)
    assert KernelConfig(sonar=wide, bounded=True, footprint_m=0.0102).footprint_m == 0.0102


def test_the_spread_model_worked_numbers_on_the_axis() -> None:
    """A voxel centre on the beam's axis at r = A = 4 m (the robot at (0.01, 0.01, 0.155) puts the sonar's
    origin on a voxel centre, 0.37, 0.01, 0.31 m at 0.02 m). With a prior of 0.5 formula 4 stores the model's P:
    the mean of the terms is m = ((5 - 4)/5 + 1)/2 = 0.6, so the book's P is 0.6 x 0.98 = 0.588, the bounded
    one 0.5 + 0.6 x 0.48 = 0.788 (odds 3.71698), and the spread one, n = 1 + (4 sin(0.04365) / 0.2)^2 =
    1.761645, keeps odds 1 + 2.71698 / 1.761645 = 2.542297: P = 0.717697."""
    n = 1.0 + (4.0 * math.sin(0.0873 / 2) / 0.2) ** 2
    assert n == pytest.approx(1.761645, abs=1e-6)
    expected = {"murphy": 0.588, "bounded": 0.788, "spread": 0.717697}
    for name, p_expected in expected.items():
        config = KernelConfig.for_model(name, resolution_m=0.02, capacity=60000, prior=0.5)
        em = EmbeddedMapper(config)
        em.reading("sonar", 4.0, (0.01, 0.01, 0.155), (0.0, 0.0, 0.0), 0.0, 0.0)
        np.testing.assert_allclose(em.sensor_frame()[0], [0.37, 0.01, 0.31], atol=2e-5)
        ijk, p = em.points()
        on_axis = np.flatnonzero((ijk[:, 0] == 218) & (ijk[:, 1] == 0) & (ijk[:, 2] == 15))
        assert on_axis.size == 1  # the centre (4.37, 0.01, 0.31) m
        # the roundings of the pose and the PTZ move the centre off the axis by < 1e-5 m: a few ulp of P
        assert p[on_axis[0]] == pytest.approx(p_expected, abs=8 * ULP)


def test_region2_without_the_free_falloff_worked_numbers_and_its_instructions() -> None:
    """Spread(free_falloff=False) on the machine. The voxel centred at v = (2, 0.06, 0) m from the sonar's origin
    (voxel (118, 3, 15), the origin on a voxel centre as above) has r = 2.000900 m and alpha = 0.029991 rad, so
    (R - r)/R = 0.599820 and (beta - alpha)/beta = 0.312921: with the fall-off P = (1 - 0.456371)/2 = 0.271815,
    without it (angular term 1) P = (1 - 0.799910)/2 = 0.100045. Region I is the same in both. Each Region II
    voxel costs 6 instructions fewer (no call, no atan2, no angular term: cone_region2_flat), and the fall-off
    variant runs the book's instructions."""
    voxel, stored, cycles = (118, 3, 15), {}, {}
    for name, model in (
        ("murphy", Murphy()),
        ("falloff", Spread(free_falloff=True)),
        ("flat", Spread(free_falloff=False)),
    ):
        config = KernelConfig.for_model(model, resolution_m=0.02, capacity=60000, prior=0.5)
        em = EmbeddedMapper(config)
        cycles[name] = em.reading("sonar", 4.0, (0.01, 0.01, 0.155), (0.0, 0.0, 0.0), 0.0, 0.0).cycles
        ijk, p = em.points()
        stored[name] = dict(zip(map(tuple, ijk.tolist()), p.tolist(), strict=True))
    assert stored["falloff"][voxel] == pytest.approx(0.271815, abs=8 * ULP)
    assert stored["flat"][voxel] == pytest.approx(0.100045, abs=8 * ULP)
    assert stored["flat"].keys() == stored["falloff"].keys()
    flat, falloff = stored["flat"], stored["falloff"]
    region2 = [k for k, v in falloff.items() if v < 0.5]  # with the prior 0.5: Region II <= 1/2 <= Region I
    region1 = [k for k in falloff if falloff[k] >= 0.5]
    assert len(region2) > 10_000 and len(region1) > 1_000
    assert all(flat[k] == falloff[k] for k in region1)
    assert all(flat[k] <= falloff[k] for k in region2)  # the angular term 1 >= (beta - alpha)/beta
    assert cycles["falloff"] == cycles["murphy"]
    assert cycles["falloff"] - cycles["flat"] == 6 * len(region2)


def test_bounded_model_stays_on_its_side_of_one_half(bounded_program: Program) -> None:
    """With a prior of 0.5 formula 4 stores the model's P itself: the bounded form keeps Region II at or
    below 0.5 and Region I at or above it, where the book's Region II exceeds 0.5 at the range and beam edges;
    the spread form keeps Region II and moves Region I towards 0.5, by 1/n of the odds in favour. The three
    kernels run the same instructions (only the model's constants differ)."""
    pose = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.3), 0.0, -0.2)
    stored = {}
    for name, model in (("murphy", Murphy()), ("bounded", Bounded()), ("spread", Spread(free_falloff=True))):
        config = KernelConfig.for_model(model, resolution_m=0.02, capacity=60000, prior=0.5)
        em = EmbeddedMapper(config)
        stats = em.reading("sonar", 4.5, *pose)
        ijk, p = em.points()
        s, d = em.sensor_frame()
        rv = reading_voxels(config.sonar, frame_from_axis(s, d), 4.5, 0.02, model=config.model)
        common, di, mi = np.intersect1d(rv.keys, pack_keys(ijk), return_indices=True)
        assert common.size > 0.99 * rv.keys.size
        stored[name] = (common, rv.region[di], p[mi], stats.cycles)
    keys, region, p, cycles_bounded = stored["bounded"]
    assert np.all(p[region == 2] <= 0.5 + 4 * ULP)
    assert np.all(p[region == 1] >= 0.5 - 4 * ULP)
    spread_keys, spread_region, spread_p, cycles_spread = stored["spread"]
    assert np.array_equal(spread_keys, keys) and np.array_equal(spread_region, region)
    np.testing.assert_array_equal(spread_p[region == 2], p[region == 2])
    # n = 1 + (4.5 sin(beta) / 0.2)^2 = 1.964: odds in favour 1 + (odds - 1) / n
    n = 1.0 + (4.5 * math.sin(SPREAD.sonar.half_angle_rad) / 0.2) ** 2
    odds = p[region == 1] / (1.0 - p[region == 1])
    kept = 1.0 + (odds - 1.0) / n
    np.testing.assert_allclose(spread_p[region == 1], kept / (1.0 + kept), atol=4 * ULP)
    assert np.all(spread_p[region == 1] <= p[region == 1] + ULP)
    assert np.all(spread_p[region == 1] >= 0.5 - 4 * ULP)
    _, region, p, cycles_book = stored["murphy"]
    assert np.count_nonzero(p[region == 2] > 0.5) > 100
    assert cycles_bounded == cycles_book == cycles_spread


@settings(max_examples=16, deadline=None)
@given(
    beam_deg=st.floats(2.0, 30.0),
    distance=st.floats(0.1, 3.5),
    footprint=st.sampled_from([0.1, 0.2, 0.5]),
    tilt=st.floats(-1.55, 1.55),
    yaw=st.floats(-math.pi, math.pi),
    free_falloff=st.booleans(),
)
def test_spread_crosschecks_for_beams_from_2_to_30_degrees(
    beam_deg: float, distance: float, footprint: float, tilt: float, yaw: float, free_falloff: bool
) -> None:
    """Property: for any beam width the issue names (2 to 30 degrees: sonar rings use 15 to 30), reading,
    footprint, orientation and ``free_falloff``, the spread kernel's voxels and probabilities match the
    desktop's within the derived tolerance, with the prior of 0.5 that stores the model's P unchanged (0.05 m
    keeps it quick)."""
    sonar = replace(CONFIG.sonar, half_angle_rad=math.radians(beam_deg / 2))
    model = Spread(footprint_m=footprint, free_falloff=free_falloff)
    config = KernelConfig.for_model(model, resolution_m=0.05, capacity=60000, sonar=sonar, prior=0.5)
    r = check_reading(config, "sonar", distance, (0.2, -0.1, 0.0), (0.0, 0.0, yaw), 0.3, tilt)
    assert r.passed, r  # a thin beam close by may hold no voxel centre at all: then both sets are empty


@pytest.mark.parametrize("free_falloff", [True, False])
@pytest.mark.parametrize(("beam_deg", "voxels"), [(2.0, 40), (15.0, 3_500), (30.0, 15_000)])
def test_spread_crosschecks_a_sonar_ring_beam(beam_deg: float, voxels: int, free_falloff: bool) -> None:
    """The beam widths of the issue at 3 m (n = 1.07, 4.83, 16.1 with the 0.2 m footprint): a cone of
    pi (3 tan(beta))^2 3 / 3 m^3 and its cap, at 0.05 m at least 69, 3,920 and 16,240 voxels; with and without
    the free fall-off (a wide beam's Region II is where the two differ most)."""
    sonar = replace(CONFIG.sonar, half_angle_rad=math.radians(beam_deg / 2))
    model = Spread(free_falloff=free_falloff)
    config = KernelConfig.for_model(model, resolution_m=0.05, capacity=60000, sonar=sonar)
    r = check_reading(config, "sonar", 3.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.5), -0.2, 0.1)
    assert r.passed, r
    assert r.n_common > voxels


def test_crosscheck_end_to_end_from_the_pose(program: Program) -> None:
    rng = np.random.default_rng(5)
    for _ in range(12):
        distance, (xyz, rpy, pan, tilt) = random_reading(rng)
        r = check_reading(CONFIG, "sonar", distance, xyz, rpy, pan, tilt, stage="end-to-end",
                          mapper=EmbeddedMapper(CONFIG, program=program))  # fmt: skip
        assert r.passed, r
        assert r.origin_error_m <= ORIGIN_BOUND_M + 0.5 * ULP
        assert r.axis_error <= AXIS_BOUND


@pytest.mark.parametrize("name", ["murphy", "bounded", "spread"])
def test_crosscheck_at_one_centimetre(name: str) -> None:
    config = KernelConfig.for_model(name, resolution_m=0.01, capacity=300000)
    program = config.program()
    rng = np.random.default_rng(9)
    for _ in range(8):
        distance, (xyz, rpy, pan, tilt) = random_reading(rng)
        r = check_reading(config, "sonar", distance, xyz, rpy, pan, tilt,
                          mapper=EmbeddedMapper(config, program=program))  # fmt: skip
        assert r.passed, r


def test_a_horizontal_cone_matches_exactly_in_count(program: Program) -> None:
    em = EmbeddedMapper(CONFIG, program=program)
    r = check_reading(CONFIG, "sonar", 3.0, (0.1, 0.2, 0.0), (0.0, 0.0, 0.3), 0.0, 0.0, mapper=em)
    assert r.passed
    assert r.n_machine > 5000


def test_second_reading_updates_with_formula_4(program: Program) -> None:
    em = EmbeddedMapper(CONFIG, program=program)
    pose = ((0.3, -0.2, 0.1), (0.0, 0.05, 0.4), 0.2, -0.1)
    em.reading("sonar", 2.5, *pose)
    n = em.size
    em.reading("sonar", 2.5, *pose)
    assert em.size == n  # the same voxels: all found, none inserted
    ijk, p = em.points()
    s, d = em.sensor_frame()
    rv = reading_voxels(CONFIG.sonar, frame_from_axis(s, d), round(2.5 * 65536) / 65536, CONFIG.resolution_m)
    common, di, mi = np.intersect1d(rv.keys, pack_keys(ijk), return_indices=True)
    assert common.size >= rv.keys.size - 5
    once = Bayes.update_probability(CONFIG.prior, rv.p_occupied[di])
    twice = Bayes.update_probability(once, rv.p_occupied[di])
    # two roundings of formula 4 and of the model: a few thousandths at most, far less typically
    assert np.median(np.abs(p[mi] - twice)) < 1e-3


def _column_walks(em: EmbeddedMapper) -> dict[int, list[int]]:
    """colkey -> the slots of that column's list from its sentinel, checking the hash table and the links."""
    m, d = em.machine, em.config.defines()
    hkey, hslot = m.array("hkey"), m.array("hslot")
    nxt, prv, keys = m.array("st_next"), m.array("st_prev"), m.array("st_key")
    used = np.flatnonzero(hkey != KEY_HEAD)
    assert used.size == em.columns <= d["COLCAP"]
    walks: dict[int, list[int]] = {}
    for e in used:
        colkey = int(hkey[e])
        # linear probing: every entry from the column's hash to its own is taken
        h = ((((colkey * d["HMUL"]) + (1 << 31)) % (1 << 32) - (1 << 31)) >> d["HSH"]) & d["HMASK"]
        while h != e:
            assert hkey[h] != KEY_HEAD
            h = (h + 1) & d["HMASK"]
        s = int(hslot[e])
        assert keys[s] == KEY_HEAD
        walk = []
        while int(nxt[s]) != 1:
            assert prv[nxt[s]] == s
            s = int(nxt[s])
            walk.append(s)
        assert walk, "a stored column holds a point"
        assert prv[hslot[e]] == walk[-1]  # the sentinel knows its column's last point
        walks[colkey] = walk
    return walks


def test_store_invariants_after_overlapping_readings(program: Program) -> None:
    em = EmbeddedMapper(CONFIG, program=program)
    rng = np.random.default_rng(3)
    for k in range(6):
        sensor: Sensor = "sonar" if k % 2 == 0 else "ir"
        em.reading(sensor, rng.uniform(0.5, 3.0), (0.0, 0.0, 0.2), (0.0, 0.0, rng.uniform(-0.4, 0.4)),
                   rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3))  # fmt: skip
    keys = em.machine.array("st_key")
    walks = _column_walks(em)
    # each column's list: ascending keys, all of its column (key - k = colkey), the sentinel first
    ijk_all = []
    for colkey, walk in walks.items():
        ijk = decode_keys(keys[walk], CONFIG.keys)
        assert np.all(np.diff(keys[walk]) > 0)
        assert np.all(keys[walk] - ijk[:, 2] == colkey)
        ijk_all.append(ijk)
    # every point in exactly one column; the columns in key order are the thesis's one ordered list
    ordered = np.concatenate([walks[c] for c in sorted(walks)])
    assert ordered.size == em.size == len(set(ordered.tolist()))
    assert em.machine.peek("st_n") == 3 + em.size + em.columns
    assert np.array_equal(em.slots(), ordered)
    ijk, p = em.points()
    assert np.array_equal(pack_keys(ijk), np.sort(pack_keys(ijk)))
    assert np.all((p > 0.0) & (p < 1.0))
    assert np.array_equal(decode_keys(keys[ordered], CONFIG.keys), ijk)
    assert np.array_equal(CONFIG.keys.encode(ijk), keys[ordered])


def test_a_line_straight_down_walks_back_in_its_column(program: Program) -> None:
    # the line's keys descend in one column: each voxel one step back from the last, not a walk from the bottom
    em = EmbeddedMapper(CONFIG, program=program)
    pose = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, math.pi / 2)
    first = em.reading("ir", 0.3, *pose)
    again = em.reading("ir", 0.3, *pose)
    walks = _column_walks(em)
    assert len(walks) == em.columns
    assert first.calls.get("srch_column", 0) == again.calls.get("srch_column", 0) == em.columns
    # the repeat finds each voxel with one step back (and the walk past it): about 2 steps a voxel
    assert again.calls.get("srch_stepback", 0) <= em.size + em.columns


def test_store_full_is_reported() -> None:
    config = KernelConfig(resolution_m=0.05, capacity=50, columns=1024)
    em = EmbeddedMapper(config)
    with pytest.raises(
        MachineError, match=r"the point store is full \(50 slots: \d+ points and \d+ column sentinels\)"
    ):
        em.reading("sonar", 3.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)


def test_column_table_full_is_reported() -> None:
    em = EmbeddedMapper(KernelConfig(resolution_m=0.05, capacity=5000, columns=16))
    with pytest.raises(MachineError, match=r"the store's column table is full \(8 columns in 16 entries\)"):
        em.reading("sonar", 3.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    with pytest.raises(ConfigError, match="columns must be a power of two"):
        KernelConfig(columns=100)


def test_beam_outside_the_key_range_is_reported(program: Program) -> None:
    em = EmbeddedMapper(CONFIG, program=program)
    with pytest.raises(MachineError, match=r"leaves the store's key range \(i -1310\.\.1310, j -1310\.\.1310, k -312"):
        em.reading("sonar", 4.0, (24.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    em.reading("ir", 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)  # the machine is still usable
    assert em.size > 0


def test_reading_and_config_errors(program: Program) -> None:
    em = EmbeddedMapper(CONFIG, program=program)
    with pytest.raises(ReadingError, match=r"sonar reading must be within \[0, 5.0\] m, got 5.5"):
        em.reading("sonar", 5.5, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    with pytest.raises(ReadingError, match=r"ir reading must be within \[0, 5.0\] m, got nan"):
        em.reading("ir", math.nan, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    with pytest.raises(ArrayError, match=r"cannot convert NaN to a Q16.16 word \(at flat index 4\)"):
        em.reading("ir", 1.0, (0.0, 0.0, 0.0), (0.0, math.nan, 0.0), 0.0, 0.0)
    with pytest.raises(ConfigError, match="sensor must be sonar or ir, got 'lidar'"):
        em.reading("lidar", 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)  # type: ignore[arg-type]
    assert em.size == 0  # nothing reached the store
    with pytest.raises(ConfigError, match="sensor must be sonar or ir"):
        CONFIG.spec("lidar")
    with pytest.raises(ConfigError, match=r"resolution_m must be >= 0\.005"):
        KernelConfig(resolution_m=0.002)
    with pytest.raises(ConfigError, match="capacity must be within"):
        KernelConfig(capacity=0)


def test_no_return_reading_carves_free_space_only(program: Program) -> None:
    em = EmbeddedMapper(CONFIG, program=program)
    em.reading("ir", 5.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.1), 0.0, 0.0)
    _, p = em.points()
    assert p.size > 240
    assert np.all(p < 0.98)  # every voxel lowered from the prior: Region II only


def test_kernel_source_is_commented_and_assembles() -> None:
    text = kernel_source()
    assert text.count(";") > 200
    for entry in ("store_init:", "sonar_reading:", "ir_reading:", "upd_bayes:", "srch_column:"):
        assert entry in text
    assert CONFIG.program().op.size > 300


def test_overlapping_readings_fuse_as_on_the_desktop(program: Program) -> None:
    """Six readings, sonar and IR, into one store; the desktop fuses the same readings (from the machine's own
    sensor frames) with formula 4 in float64. Boundary voxels can differ reading by reading, so the check is on
    the bulk: nearly every common voxel agrees to the single-reading tolerance scale."""
    em = EmbeddedMapper(CONFIG, program=program)
    rng = np.random.default_rng(11)
    desk: dict[int, float] = {}
    for k in range(6):
        sensor: Sensor = "sonar" if k % 3 else "ir"
        spec = CONFIG.spec(sensor)
        distance = float(rng.uniform(1.0, 3.0))
        pose = ((0.1, -0.1, 0.2), (0.0, 0.0, float(rng.uniform(-0.1, 0.1))), float(rng.uniform(-0.05, 0.05)), 0.0)
        em.reading(sensor, distance, *pose)
        s, d = em.sensor_frame()
        rv = reading_voxels(spec, frame_from_axis(s, d), round(distance * 65536) / 65536, CONFIG.resolution_m)
        prev = np.array([desk.get(int(key), CONFIG.prior) for key in rv.keys])
        post = Bayes.update_probability(prev, rv.p_occupied)
        desk.update(zip(rv.keys.tolist(), post.tolist(), strict=True))
    ijk, p = em.points()
    m_keys = pack_keys(ijk)
    d_keys = np.array(sorted(desk), dtype=np.int64)
    d_p = np.array([desk[int(key)] for key in d_keys])
    common, di, mi = np.intersect1d(d_keys, m_keys, return_indices=True)
    assert common.size >= 0.995 * d_keys.size
    assert m_keys.size <= 1.005 * d_keys.size
    diff = np.abs(d_p[di] - p[mi])
    assert np.quantile(diff, 0.995) < 2e-3
    assert np.median(diff) < 2e-4


@pytest.mark.parametrize("resolution", [0.02, 0.01])
def test_every_ptz_orientation_fits_the_key_box(resolution: float) -> None:
    """The default key box holds the largest cone and the longest line at every pan and tilt the PTZ can take
    (its limits and between), from a level robot on the floor and from the ends of BASE_Z_RANGE_M tilted."""
    config = KernelConfig(resolution_m=resolution, capacity=int(300_000 * (0.01 / resolution) ** 3))
    program = config.program()
    pan_lo, pan_hi = config.ptz.pan_limits_rad
    tilt_lo, tilt_hi = config.ptz.tilt_limits_rad
    poses = [
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), pan, tilt)
        for pan in (pan_lo, 0.0, pan_hi)
        for tilt in (tilt_lo, -0.8, 0.0, 0.8, tilt_hi)
    ]
    lo_z, hi_z = BASE_Z_RANGE_M
    poses += [((0.0, 0.0, hi_z), (0.0, -0.3, 0.0), 0.0, tilt_lo), ((0.0, 0.0, lo_z), (0.3, 0.3, 1.0), 0.0, tilt_hi)]
    for sensor in SENSORS:
        distance = config.spec(sensor).max_range_m - 2.0**-16
        for pose in poses:
            em = EmbeddedMapper(config, program=program)
            em.reading(sensor, distance, *pose)
            assert em.size > 0.9 * distance / resolution


def test_key_layout_orders_and_round_trips() -> None:
    layout = KernelConfig(resolution_m=0.01).keys
    (i0, i1), (j0, j1), (k0, k1) = layout.box
    assert layout.cells <= KEY_SPACE
    # a cone looking straight up or down from the floor at 0.01 m reaches 5.06 m: 506 voxels each way
    assert k0 < -560 and k1 > 560 and i0 < -900 and i1 > 900
    rng = np.random.default_rng(1)
    ijk = np.stack([rng.integers(lo, hi + 1, 500) for lo, hi in layout.box], axis=1)
    ijk = np.concatenate([ijk, [[i0, j0, k0], [i1, j1, k1]]])
    keys = layout.encode(ijk)
    assert np.array_equal(layout.decode(keys), ijk)
    # the same order as the desktop's keys, strictly between the store's sentinels
    assert np.array_equal(np.argsort(keys), np.argsort(pack_keys(ijk)))
    assert keys.min() > -(2**31) + 2**16 and keys.max() < 2**31 - 1 - 2**16
    with pytest.raises(ArrayError, match=r"voxel indices outside the key box"):
        layout.encode(np.array([[i1 + 1, 0, 0]]))
    with pytest.raises(ArrayError, match=r"voxel indices must have shape \(n, 3\), got \(2,\)"):
        layout.encode(np.array([0, 0]))


def test_frame_from_axis_is_rigid_or_refuses() -> None:
    T = frame_from_axis(np.array([1.0, 2.0, 3.0]), np.array([0.0, 3.0, 4.0]))
    np.testing.assert_allclose(T[:3, 0], [0.0, 0.6, 0.8])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_array_equal(T[:3, 3], [1.0, 2.0, 3.0])
    with pytest.raises(ArrayError, match="axis must not be zero"):
        frame_from_axis(np.zeros(3), np.zeros(3))
    with pytest.raises(ArrayError, match=r"origin_m must be finite, got nan at flat index 1"):
        frame_from_axis(np.array([0.0, math.nan, 0.0]), np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ArrayError, match=r"axis must have shape \(3,\), got \(2,\)"):
        frame_from_axis(np.zeros(3), np.array([1.0, 0.0]))


def test_an_explicit_key_box_off_the_origin(program: Program) -> None:
    """A box over an arena (x from -1 to 10 m, y from -1 to 9 m at 0.02 m): keys, range check and decoding
    follow it."""
    config = KernelConfig(resolution_m=0.02, capacity=60000, key_box=((-50, 500), (-50, 450), (-300, 300)))
    em = EmbeddedMapper(config)
    r = check_reading(config, "sonar", 4.9, (4.0, 3.0, 0.0), (0.0, 0.0, 0.4), -0.5, -0.3, mapper=em)
    assert r.passed, r
    assert r.n_machine > 25_000
    with pytest.raises(MachineError, match=r"key range \(i -50\.\.500, j -50\.\.450, k -300\.\.300 voxels"):
        EmbeddedMapper(config).reading("sonar", 4.9, (4.0, 3.0, 0.0), (0.0, 0.0, math.pi), 0.0, 0.0)


@pytest.mark.parametrize(
    ("box", "match"),
    [
        (((-2000, 2000), (-2000, 2000), (-200, 200)), "more than the 4,294,836,222 keys of a 32-bit word"),
        (((-10, 10), (-10, 10), (5, 5)), r"key_box k range must satisfy -16383 <= lowest < highest <= 16383"),
        (((-10, 10), (-20000, 10), (0, 5)), "key_box j range must satisfy"),
        (((-10, 10), (-10, 10)), "key_box must be three"),
    ],
)
def test_key_box_errors(box: Box, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        KernelConfig(key_box=box)


@pytest.mark.parametrize("sensor", ["sonar", "ir"])
def test_the_default_model_crosschecks_on_the_machine(
    sensor: Sensor, program: Program, bounded_program: Program
) -> None:
    """``rescuemap cpu --model default``'s kernel: the default model, cross-checked as the others."""
    config = KernelConfig.for_model("default", resolution_m=0.02, capacity=60000)
    assert type(config.model).name == DEFAULT_MODEL
    rng = np.random.default_rng(15)
    for _ in range(10):
        distance, (xyz, rpy, pan, tilt) = random_reading(rng)
        em = EmbeddedMapper(config, program=_program_of(config, program, bounded_program))
        r = check_reading(config, sensor, distance, xyz, rpy, pan, tilt, mapper=em)
        assert r.passed, r
        assert r.n_common > 0


def test_the_survey_command_prints_the_worst_differences(capsys: pytest.CaptureFixture[str]) -> None:
    """``python -m rescuemap.embedded.crosscheck``, the embedded README's figures, on a few readings."""
    from rescuemap.embedded.crosscheck import main

    for flag, value in (
        ([], f"{str(Spread().free_falloff).lower()}, line_band_share {Spread().line_band_share:g}"),
        (["--no-free-falloff", "--line-band-share", "0"], "false, line_band_share 0"),
    ):
        assert main(["--model", "spread", *flag, "--readings", "3", "--seed", "4"]) == 0
        out = capsys.readouterr().out.splitlines()
        assert out[0] == f"model spread, free_falloff {value}, 3 random readings each, seed 4, 0.02 m"
        assert [line.split(":")[0].split() for line in out[1:]] == [["sonar", "kernel"], ["ir", "kernel"],
                                                                    ["sonar", "end-to-end"]]  # fmt: skip
        for line in out[1:]:
            assert line.endswith(" 0 failed") and "of the tolerance (" in line
    with pytest.raises(ConfigError, match="free_falloff is a parameter of the spread model, not of 'murphy'"):
        main(["--model", "murphy", "--free-falloff", "--readings", "1"])
