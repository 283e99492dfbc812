"""The sonar's deconvolution on the emulated CPU (``deconvolve.asm``): its first-order local plane and virtual rays
against the desktop's ``local_planes``/``virtual_rays`` (refine 0), the rays' voxels against the desktop's lines,
and its cost."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest

from rescuemap.embedded.assembler import Program
from rescuemap.embedded.crosscheck import check_deconvolution, normal_bound_rad, plane_raster, room_raster
from rescuemap.embedded.fixedpoint import ULP
from rescuemap.embedded.kernel import (
    KERNEL_DECONVOLUTION,
    DeconvolvingMapper,
    EmbeddedMapper,
    KernelConfig,
    kernel_deconvolution,
)
from rescuemap.embedded.report import deconvolution_worst_case
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import pose_to_transform, sensor2world
from rescuemap.mapping.deconvolve import Deconvolution
from rescuemap.mapping.models import Spread

MODEL = Spread(line_band_share=0.0)
#: The refinement's functions in deconvolve.asm.
REFINING = ("dv_refine", "dv_gn", "dv_res", "dv_solve3", "dv_post", "dv_anchor")
CONFIG = KernelConfig.for_model(MODEL, resolution_m=0.02, capacity=120000, deconvolve=kernel_deconvolution())
FIRST_ORDER = KernelConfig.for_model(MODEL, resolution_m=0.02, capacity=120000, deconvolve=Deconvolution(refine=0))


@cache
def _program(config: KernelConfig = CONFIG) -> Program:
    return config.program()


def _mapper(config: KernelConfig = CONFIG) -> DeconvolvingMapper:
    return DeconvolvingMapper(config, program=_program(config))


def test_equal_echoes_give_the_facing_plane_exactly() -> None:
    """The first-order plane: every stop of a 5 x 5 raster reads 2 m (a facing plane's flat patch): the gradient is
    exactly 0, so the plane is the axis's own words and the reading, psi 0; the cone's 91 sub-directions (5 rings:
    ceil(beta 100 voxels)) all lie in the echo band, each at 2 / cos(alpha) within rounding, with the error
    max(E/2, one voxel)."""
    raster = plane_raster(FIRST_ORDER, width=5, distance_m=2.0)
    em = _mapper(FIRST_ORDER)
    pushes = {em.push(2.0, raster.xyz_m, raster.rpy_rad, float(p), float(t)).cycles for p, t in raster.stops}
    assert pushes == {124}  # the transform and the buffer's 8 words; an echo fuses nothing yet
    assert em.size == 0
    stats = em.deconvolve(12)
    plane = em.plane()
    m = em.machine
    assert plane.valid and plane.fitted and (plane.used, plane.neighbours) == (20, 20)
    assert (m.peek("dvG1"), m.peek("dvG2"), m.peek("dv_psi")) == (0, 0, 0)
    assert [m.peek(n) for n in ("dvnx", "dvny", "dvnz")] == [int(m.array(a)[12]) for a in ("dv_ux", "dv_uy", "dv_uz")]
    assert m.peek("dv_d") == m.array("dv_r")[12] == 100 << 16 and plane.distance_m == 2.0
    dirs, ranges, errors = em.rays()
    assert len(ranges) == 91
    alpha = np.arccos(np.clip(dirs @ plane.normal, -1.0, 1.0))
    assert np.abs(ranges - 2.0 / np.cos(alpha)).max() < 4 * ULP * 0.02 * 100
    assert np.abs(errors - np.maximum(0.5 * 0.01 * ranges, 0.02)).max() < 2e-5  # E(D) = 0.01 D
    assert stats.cycles == 978211  # measured: the plane 4 % of it, the 91 lines the rest
    assert stats.exclusive.get("dv_candidate", 0) < 0.05 * stats.cycles


def test_the_refined_plane_of_an_ideal_facing_plane_is_the_plane() -> None:
    """Refined (Deconvolution()'s 5 steps): the ideal raster of a plane facing the centre axis at 2 m gives the plane
    itself within rounding, as the desktop's refinement does, where the first-order fit is off by the origins'
    motion with the PTZ (0.05 rad); the refinement costs the stop under 25,000 instructions."""
    raster = plane_raster(CONFIG, width=5, distance_m=2.0)
    centre = sensor2world(pose_to_transform(0.0, 0.0, 0.0), 0.0, 0.0, CONFIG.sonar.mount_xyz_m, CONFIG.ptz)
    angles, refining = [], []
    for config in (CONFIG, FIRST_ORDER):
        em = _mapper(config)
        for k, (pan, tilt) in enumerate(raster.stops):
            em.push(float(raster.readings_m[k]), raster.xyz_m, raster.rpy_rad, float(pan), float(tilt))
        stats = em.deconvolve(12)
        plane = em.plane()
        angles.append(math.acos(min(1.0, float(plane.normal @ centre[:3, 0] / np.linalg.norm(plane.normal)))))
        refining.append(sum(v for f, v in stats.exclusive.items() if f.startswith(REFINING)))
        if config is CONFIG:
            assert abs(plane.distance_m - 2.0) < 1e-4 and plane.incidence_rad == 0.0
    assert angles[0] < 1e-4 and angles[1] > 0.04
    assert 0 < refining[0] < 25000 and refining[1] == 1  # the first-order run: the test of REFINE


@pytest.mark.parametrize("incidence", [0.0, 30.0, 60.0])
@pytest.mark.parametrize("noise", [0.0, 0.005])
@pytest.mark.parametrize("refined", [True, False])
def test_analytic_planes_crosscheck(incidence: float, noise: float, refined: bool) -> None:
    """A 7 x 7 raster of a plane at 2.01 m (facing, 30 and 60 degrees), ideal and with 0.5 % Gaussian noise: the inner
    3 x 3 stops' planes on both sides within the derived angle (measured: first-order below 1e-4 rad, refined below
    2.5e-3 with noise, 1.2e-4 without), every ray matched but at the echo band's edge, its range within a
    millimetre (measured 0.3 mm), and the voxels of the machine's rays as on the desktop."""
    config = CONFIG if refined else FIRST_ORDER
    # 2.01 m: the plane half a voxel off the faces (at 2 m the refined plane lies on a face of the grid, and every
    # ray's end point with it: its end voxel is then the rounding's choice on either side)
    raster = plane_raster(config, width=7, distance_m=2.01, incidence_deg=incidence, noise=noise, seed=1)
    inner = [i * 7 + j for i in range(2, 5) for j in range(2, 5)]
    c = check_deconvolution(config, raster, inner)
    # with noise, a refined plane may miss its echo within a millimetre of the anchoring's threshold (not compared)
    assert c.stops == c.fitted_agree == 9 and c.used_differ <= (2 if refined and noise else 0)
    assert c.normal_error_rad <= c.normal_bound_rad == normal_bound_rad(config.sonar.half_angle_rad)
    assert c.normal_error_rad < (2.5e-3 if refined and noise else 1.5e-4)
    assert c.rays_explained and c.rays_matched >= 0.98 * c.rays_desktop > 9
    assert c.range_error_m < 1e-3 and c.error_error_m < 1e-4
    assert c.voxels_common >= 0.999 * max(c.voxels_desktop, c.voxels_machine)
    assert c.p_beyond <= 0.002 * c.voxels_common


@pytest.mark.parametrize(("yaw", "tilt"), [(0.0, 0.0), (3.0, -0.3), (-2.0, 0.9)])
def test_the_arena_scan_crosschecks(yaw: float, tilt: float) -> None:
    """9 x 9 stops of the box room (its own noise, seed 0) from the benchmarks' robot, the inner 5 x 5 deconvolved:
    the planes whose neighbours agree within the bound, every ray of theirs matched. Looking down at the floor
    (tilt 0.9) more than 32 axes lie within the radius: the desktop keeps the nearest, the kernel the first in its
    buffer, and those planes differ (counted, not compared)."""
    raster = room_raster(CONFIG, yaw=yaw, tilt=tilt, width=9)
    inner = [i * 9 + j for i in range(2, 7) for j in range(2, 7)]
    c = check_deconvolution(CONFIG, raster, inner)
    assert c.stops == c.fitted_agree == 25
    assert c.used_differ == (4 if tilt > 0.5 else 0)
    assert c.normal_error_rad <= c.normal_bound_rad
    assert c.rays_explained and c.rays_matched >= 0.99 * c.rays_desktop
    assert c.voxels_common >= 0.999 * max(c.voxels_desktop, c.voxels_machine)


def test_a_stop_without_an_echo_is_its_cone_at_once() -> None:
    """A no-return pushed is fused there and then as the kernel's cone (the same store as ``sonar_reading``);
    deconvolving it does nothing."""
    pose = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.3), 0.1, -0.2)
    em = _mapper()
    em.push(5.0, *pose)
    plain = EmbeddedMapper(CONFIG, program=_program())
    plain.reading("sonar", 5.0, *pose)
    (a, pa), (b, pb) = em.points(), plain.points()
    assert len(a) > 1000 and np.array_equal(a, b) and np.array_equal(pa, pb)
    assert em.deconvolve(0).cycles < 20 and len(em.rays()[1]) == 0 and not em.plane().valid


def test_the_deconvolution_worst_case_and_its_share() -> None:
    """At 0.05 m the worst case (a plane facing the diagonal axis at 4.9 m: 91 rays) costs 1,422,078 instructions
    (7.1 MHz at 5 Hz, within 16 MHz), 1,402,106 with the first-order plane; the plane, its refinement and the
    rays' directions are 5 % of it, the lines the rest."""
    (case,) = deconvolution_worst_case(0.05, (5.0,), model=MODEL)
    assert case.sensor == "sonar deconvolved" and case.case.startswith("diagonal xyz")
    assert case.instructions_per_reading == 1422078
    assert case.min_clock_hz == pytest.approx(7.110e6, rel=1e-3)
    (first,) = deconvolution_worst_case(0.05, (5.0,), model=MODEL, settings=Deconvolution(refine=0))
    assert first.instructions_per_reading == 1402106
    assert case.by_phase["deconvolution"] == 77351  # 5.4 %: the lines are the rest


@dataclass(frozen=True)
class _Later(Deconvolution):
    """A setting the desktop might gain after the kernel was written."""

    extra: float = 1.0


def test_the_kernel_runs_the_desktops_settings() -> None:
    assert kernel_deconvolution() == Deconvolution()
    assert kernel_deconvolution(Deconvolution(refine=3, max_rays=100)) == Deconvolution(refine=3, max_rays=100)
    assert KernelConfig(deconvolve=Deconvolution()).defines()["REFINE"] == 5
    assert set(Deconvolution().to_dict()) >= KERNEL_DECONVOLUTION  # the settings it runs are the desktop's
    with pytest.raises(ConfigError, match="does not run the deconvolution setting"):
        kernel_deconvolution(_Later(extra=2.0))
    assert kernel_deconvolution(_Later()) == _Later()  # a later setting at its default: today's method
    with pytest.raises(ConfigError, match="fits no range offset"):
        kernel_deconvolution(Deconvolution(fit_offset=True))
    with pytest.raises(ConfigError, match="ring_size must be a power of two"):
        KernelConfig(deconvolve=kernel_deconvolution(), ring_size=100)
    with pytest.raises(ConfigError, match=r"needs KernelConfig\.deconvolve"):
        DeconvolvingMapper(KernelConfig())
    em = _mapper()
    with pytest.raises(ConfigError, match=r"stop 0 is not in the ring buffer \(0 pushed, 512 entries\)"):
        em.deconvolve(0)
    defines = CONFIG.defines()
    assert (defines["RCAP"], defines["RLOG"], defines["NBMAX"]) == (11, 397, 32)
    assert defines["OTOL"] == 5 << 15 and defines["COSRAD"] == round(math.cos(2.5 * 0.04365) * 65536)
