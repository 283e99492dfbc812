"""The plane cone on the emulated CPU (``deconvolve.asm``, ``Deconvolution.form`` ``plane_cone``): a deconvolved
echo fused as one reading over its cone's voxels, classified against the fitted plane; its worked cases, its
cross-check against the desktop's ``plane_cone_voxels`` and its cost."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rescuemap.embedded.assembler import Program
from rescuemap.embedded.crosscheck import check_plane_cone, plane_raster, room_raster
from rescuemap.embedded.fixedpoint import ONE, ULP, from_fixed
from rescuemap.embedded.kernel import DeconvolvingMapper, EmbeddedMapper, KernelConfig, kernel_source
from rescuemap.embedded.report import deconvolution_worst_case
from rescuemap.errors import AssemblyError, ConfigError
from rescuemap.mapping.deconvolve import THIN_BAND, Deconvolution
from rescuemap.mapping.models import Bounded, Murphy, SensorModel, Spread

MODEL = Spread(line_band_share=0.0)
PLANE_CONE = replace(THIN_BAND, form="plane_cone")
CONFIG = KernelConfig.for_model(MODEL, resolution_m=0.02, capacity=120000, deconvolve=PLANE_CONE)


@cache
def _program(config: KernelConfig = CONFIG) -> Program:
    return config.program()


def _deconvolved(raster_kw: dict[str, float], stop: int = 12) -> tuple[DeconvolvingMapper, set[int], int]:
    """The mapper after pushing a 5 x 5 plane raster and deconvolving ``stop``; the keys it updated; its cycles."""
    raster = plane_raster(CONFIG, width=5, **raster_kw)  # type: ignore[arg-type]
    em = DeconvolvingMapper(CONFIG, program=_program())
    for k, (pan, tilt) in enumerate(raster.stops):
        em.push(float(raster.readings_m[k]), raster.xyz_m, raster.rpy_rad, float(pan), float(tilt))
    before = set(em.machine.array("st_key")[: em.machine.peek("st_n")].tolist())
    stats = em.deconvolve(stop)
    after = em.machine.array("st_key")[: em.machine.peek("st_n")].tolist()
    return em, set(after) - before, stats.cycles


def test_the_form_is_the_deconvolutions() -> None:
    """``KernelConfig`` takes the form from its ``Deconvolution`` (PCONE); the walk is kernel.asm's cone
    enumeration under pc_ names; the kernel alone has neither."""
    assert CONFIG.deconvolve_form == "plane_cone" and CONFIG.defines()["PCONE"] == 1
    rays = KernelConfig.for_model(MODEL, deconvolve=THIN_BAND)
    assert rays.deconvolve_form == "rays" and rays.defines()["PCONE"] == 0
    assert KernelConfig().deconvolve_form is None and "PCONE" not in KernelConfig().defines()
    assert CONFIG.defines()["PSH"] == CONFIG.column_shift + 1 == 2
    text = kernel_source(deconvolve=True)
    for name in ("pc_build:", "pc_slice:", "pc_col_step:", "pc_column:", "pc_vstep:", "pc_voxel:"):
        assert text.count(f"\n{name}") == 1
    assert text.count("\ncone_slice_y:") == 1  # shared, not copied
    assert "pc_" not in kernel_source()
    with pytest.raises(ConfigError, match="deconvolution form must be one of rays, plane_cone"):
        Deconvolution(form="cones")


def test_the_walk_needs_the_kernels_layout() -> None:
    from rescuemap.embedded.kernel import plane_cone_walk

    with pytest.raises(AssemblyError, match="needs '; cone_build:' before 'cone_vstep:'"):
        plane_cone_walk("nothing here")


def test_a_facing_plane_is_the_naive_digital_plane() -> None:
    """A plane facing the axis at 2.01 m (off the grid's faces): the Region I voxels are one voxel a column along
    x, the layer the plane passes through (w = 1/2 voxel: |h| < 1/2), and every other updated voxel is in front
    of it (Region II: h >= k = 2 voxels, since s_e E(D) is at most 0.5 voxel here); none beyond."""
    em, keys, _ = _deconvolved({"distance_m": 2.01})
    plane = em.plane()
    assert plane.fitted and plane.normal @ np.array([1.0, 0.0, 0.0]) > 1.0 - 1e-6
    ijk, p = em.points()
    layout = CONFIG.keys
    mine = np.isin(layout.encode(ijk), np.array(sorted(keys), dtype=np.int64))
    ijk, p = ijk[mine], p[mine]
    origin = from_fixed(em.machine.peek("dvkx")) * CONFIG.resolution_m
    layer = math.floor((origin + plane.distance_m) / CONFIG.resolution_m)
    occupied = p > CONFIG.prior
    assert set(ijk[occupied, 0].tolist()) == {layer}
    # one voxel a column (j, k): the naive digital plane
    assert len({(j, k) for j, k in ijk[occupied, 1:].tolist()}) == int(occupied.sum()) == 58  # pi 4.4^2 voxels
    centre = (ijk[~occupied, 0] + 0.5) * CONFIG.resolution_m
    assert np.all(origin + plane.distance_m - centre >= 2.0 * CONFIG.resolution_m - 1e-9)
    # every (j, k) of the plane layer's Region I has its free column in front of it
    assert len({(j, k) for j, k in ijk[~occupied, 1:].tolist()}) >= int(occupied.sum())


def test_a_voxels_region_is_its_height() -> None:
    """At 60 degrees: each updated voxel's region is the one its height above the machine's plane gives
    (-w < h <= w Region I, h >= H Region II), w = max |n_i| / 2 voxels."""
    em, keys, _ = _deconvolved({"distance_m": 2.01, "incidence_deg": 60.0})
    plane = em.plane()
    m = em.machine
    res = CONFIG.resolution_m
    o = np.array([from_fixed(m.peek(n)) for n in ("dvkx", "dvky", "dvkz")])
    n = np.array([m.peek(a) for a in ("dvnx", "dvny", "dvnz")], dtype=np.float64) / ONE
    ijk, p = em.points()
    mine = np.isin(CONFIG.keys.encode(ijk), np.array(sorted(keys), dtype=np.int64))
    c = ijk[mine] + 0.5
    h = plane.distance_m / res - (c - o) @ n
    w = 0.5 * np.max(np.abs(n))
    occupied = p[mine] > CONFIG.prior
    assert occupied.any() and (~occupied).any()
    assert np.all((h[occupied] > -w - 1e-3) & (h[occupied] <= w + 1e-3))
    assert np.all(h[~occupied] > w)  # Region II is in front of Region I (which comes first)
    r = np.linalg.norm(c - o, axis=1)
    cos = ((c - o) @ n) / r
    D = np.maximum(plane.distance_m / res / cos, plane.range_m / res)
    E = CONFIG.sonar.max_error_m / CONFIG.sonar.max_range_m * D
    H = np.maximum(THIN_BAND.error_scale * E, THIN_BAND.grazing_voxels / np.maximum(cos, 0.2)) * cos
    assert np.all(h[~occupied] >= H[~occupied] - 1e-3)


@pytest.mark.parametrize("incidence", [0.0, 30.0, 60.0])
@pytest.mark.parametrize("noise", [0.0, 0.005])
def test_the_plane_cone_cross_checks(incidence: float, noise: float) -> None:
    """The machine's plane cones against ``plane_cone_voxels`` on its own planes: the same voxels but at a
    boundary, P within the tolerance (measured: at most 0.34 of it)."""
    raster = plane_raster(CONFIG, width=7, distance_m=2.01, incidence_deg=incidence, noise=noise, seed=0)
    c = check_plane_cone(CONFIG, raster, [i * 7 + j for i in range(2, 5) for j in range(2, 5)])
    assert c.plane_cones == 9 and c.cones == 0
    assert c.passed and c.unexplained == 0 and c.max_ratio < 0.5
    assert c.voxels_common >= 0.998 * max(c.voxels_desktop, c.voxels_machine) > 1000
    assert c.boundary <= 10


def test_the_check_fails_a_desktop_missing_a_voxel_in_fifty(monkeypatch: pytest.MonkeyPatch) -> None:
    """The margins explain roundings, not differences: the desktop's plane cones with every 50th voxel dropped
    leave voxels on the machine's side only, and the check fails on those away from a boundary (measured: 371 of
    the 449 dropped; a plane cone's voxels lie mostly within a few voxels of Region I's faces)."""
    import rescuemap.mapping.planecone as planecone

    full = planecone.plane_cone_voxels

    def thinned(*args: object, **kwargs: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        keys, p, region = full(*args, **kwargs)  # type: ignore[arg-type]
        keep = np.arange(keys.size) % 50 != 25
        return keys[keep], p[keep], region[keep]

    monkeypatch.setattr(planecone, "plane_cone_voxels", thinned)
    raster = plane_raster(CONFIG, width=5, distance_m=4.5, incidence_deg=0.0, noise=0.005, seed=0)
    c = check_plane_cone(replace(CONFIG, capacity=200000), raster, [12])
    assert c.plane_cones == 1 and not c.passed
    dropped = c.voxels_machine - c.voxels_common
    assert c.unexplained >= 0.7 * dropped > 100


@settings(max_examples=12, deadline=None)
# Found by a fresh clone's run: a neighbour's cone at 4.5 m, where the machine's rounding of D / r moves the hit
# point by more than the fixed margin (the check's _hit_rounding).
@example(yaw=1.5, tilt=1.125, pitch=0.0, distance=4.5, incidence=0.0, noise=0.005)
@given(
    yaw=st.floats(-math.pi, math.pi),
    tilt=st.floats(-1.2, 1.2),
    pitch=st.floats(-0.5, 0.5),
    distance=st.floats(0.3, 4.8),
    incidence=st.floats(-70.0, 70.0),
    noise=st.sampled_from([0.0, 0.005]),
)
def test_any_plane_cross_checks(
    yaw: float, tilt: float, pitch: float, distance: float, incidence: float, noise: float
) -> None:
    """Any orientation of the robot and the PTZ, any plane within 70 degrees of facing, 0.3-4.8 m, ideal or noisy:
    the inner 3 x 3 stops of a 5 x 5 raster cross-check (voxels on one side only at a boundary, P within the
    tolerance)."""
    raster = plane_raster(
        CONFIG, yaw=yaw, tilt=tilt, pitch=pitch, width=5, distance_m=distance, incidence_deg=incidence, noise=noise
    )
    c = check_plane_cone(replace(CONFIG, capacity=200000), raster, [6, 7, 8, 11, 12, 13, 16, 17, 18])
    assert c.passed, c


@pytest.mark.parametrize(
    "model", [Murphy(), Bounded(), Spread(), Spread(free_falloff=True, line_band_share=0.5)], ids=lambda m: m.name
)
def test_every_kernel_model_cross_checks(model: SensorModel) -> None:
    """The plane cone's P is the line model's: the book's form, the bounded form and spread with any band share."""
    config = KernelConfig.for_model(model, resolution_m=0.02, capacity=200000, deconvolve=PLANE_CONE)
    for incidence in (0.0, 45.0):
        raster = plane_raster(config, width=5, distance_m=3.01, incidence_deg=incidence, noise=0.005)
        c = check_plane_cone(config, raster)
        assert c.passed and c.plane_cones == 1 and c.voxels_common == c.voxels_desktop == c.voxels_machine > 1000


def test_the_box_room_cross_checks() -> None:
    config = replace(CONFIG, capacity=400000)
    raster = room_raster(config, yaw=0.0, tilt=0.0, width=9, seed=0)
    c = check_plane_cone(config, raster, [i * 9 + j for i in range(2, 7) for j in range(2, 7)])
    # five echoes have no fitted plane there: their cones (the desktop's split)
    assert (c.stops, c.plane_cones, c.cones) == (25, 20, 5)
    assert c.passed and c.voxels_common > 85000 and c.boundary <= 5


def test_an_echo_without_a_plane_is_its_cone() -> None:
    """A level robot's raster straight up has no spread of offsets: no plane, and the echo is fused as the kernel's
    cone of that stop (the same voxels, P within a few ulp: n is formed from the reading in voxels)."""
    raster = plane_raster(CONFIG, width=5, tilt=-math.pi / 2, distance_m=2.01)
    em = DeconvolvingMapper(CONFIG, program=_program())
    for k, (pan, tilt) in enumerate(raster.stops):
        em.push(float(raster.readings_m[k]), raster.xyz_m, raster.rpy_rad, float(pan), float(tilt))
    assert not any(raster.readings_m >= CONFIG.sonar.max_range_m)  # no cones yet
    em.deconvolve(12)
    assert not em.plane().fitted
    ijk, p = em.points()
    alone = EmbeddedMapper(CONFIG)
    pan, tilt = (float(a) for a in raster.stops[12])
    alone.reading("sonar", float(raster.readings_m[12]), raster.xyz_m, raster.rpy_rad, pan, tilt)
    ijk_c, p_c = alone.points()
    assert np.array_equal(ijk, ijk_c) and ijk.shape[0] > 1000
    assert np.abs(p - p_c).max() <= 4 * ULP


def test_the_plane_cones_cost() -> None:
    """The worst case at 0.05 m (the robot pitched where a level raster cannot fit a plane): pinned; about a
    fifth of the rays' 1,515,004."""
    (case,) = deconvolution_worst_case(0.05, (5.0,), model=MODEL, settings=PLANE_CONE)
    assert case.sensor == "sonar plane cone"
    assert case.case.startswith("diagonal xy, a plane facing it at 4.9 m (its plane cone, 1,792 voxels)")
    assert case.instructions_per_reading == 278291
    assert sum(case.by_phase.values()) == case.instructions_per_reading
    assert set(case.by_phase) >= {"cone enumeration", "P", "insert", "fusion", "deconvolution"}


def test_the_plane_cone_fits_16_mhz_at_002() -> None:
    """At 0.02 m the worst plane cone (critical orientation, the robot pitched) fits 16 MHz at 5 Hz."""
    (case,) = deconvolution_worst_case(0.02, (5.0,), model=MODEL, settings=PLANE_CONE)
    assert case.instructions_per_reading == 2588293 and case.min_clock_hz <= 16e6
    assert case.case.startswith("critical, the robot pitched, the PTZ level")
