"""The spread model's ``line_band_share`` s on the kernel's line: Region I is ``|r - A| <= s E`` and the end
point's voxel, Region II still ends at ``A - E``, the voxels between untouched (``mapping.sensor_model``'s line
rule), cross-checked against the desktop."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rescuemap.embedded.assembler import Program
from rescuemap.embedded.crosscheck import check_reading, random_reading
from rescuemap.embedded.kernel import EmbeddedMapper, KernelConfig
from rescuemap.mapping.fusion import Bayes
from rescuemap.mapping.models import Spread

LEVEL = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
# The IR along +x from x = 0.36000061 m (18.00003 voxels of 0.02 m: the Q16.16 PTZ and mount): 2.01 m ends in
# voxel 118 (at 118.50003), E = 0.0201 m = 1.005 voxels, so Region II is the voxels that exit by t = 99.495:
# 18..116; voxel 117 exits at t = 99.99997 and voxel 119 enters at 100.99997.
READING_M = 2.01


@cache
def _config(share: float) -> KernelConfig:
    return KernelConfig.for_model(Spread(line_band_share=share), resolution_m=0.02, capacity=4096)


@cache
def _mapper_program(share: float) -> Program:
    return _config(share).program()


def _mapper(share: float) -> EmbeddedMapper:
    return EmbeddedMapper(_config(share), program=_mapper_program(share))


@pytest.mark.parametrize(("share", "occupied"), [(0.0, [118]), (0.5, [117, 118, 119]), (1.0, [117, 118, 119])])
def test_a_level_line_touches_its_band_share(share: float, occupied: list[int]) -> None:
    """s = 0: exactly the end voxel is Region I and the voxel between the two regions (117) is not touched; s = 0.5
    (A - s E = 99.9975 < 99.99997; A + s E = 101.0025 > 100.99997) and s = 1 hold 117..119. Region I is the voxels
    whose P rose above the prior; the end voxel's P, with r = A on the band's clip, is formula 4 of the bounded
    form's 0.5 + 0.48 ((R - A)/R + 1)/2 within the format's rounding."""
    em = _mapper(share)
    em.reading("ir", READING_M, *LEVEL)
    ijk, p = em.points()
    assert np.all(ijk[:, 1:] == [0, 6])
    region2 = list(range(18, 117))
    assert sorted(ijk[:, 0]) == sorted(region2 + occupied)
    assert sorted(ijk[p > 0.98, 0]) == occupied
    end = p[ijk[:, 0] == 118][0]
    expect = Bayes.update_probability(0.98, 0.5 + 0.48 * ((5.0 - READING_M) / 5.0 + 1.0) / 2.0)
    assert end == pytest.approx(expect, abs=3e-5)
    c = check_reading(_config(share), "ir", READING_M, *LEVEL, mapper=_mapper(share))
    assert c.passed and c.n_common == c.n_desktop == c.n_machine == len(region2) + len(occupied)


def test_a_thin_band_costs_the_line_fewer_voxels_not_more_instructions_per_voxel() -> None:
    """s = 0 skips the gap voxel and the one past the end point: two fewer fused, fewer instructions."""
    thin = _mapper(0.0).reading("ir", READING_M, *LEVEL).cycles
    whole = _mapper(1.0).reading("ir", READING_M, *LEVEL).cycles
    assert 0 < whole - thin < 400


@pytest.mark.parametrize("share", [0.0, 0.5, 1.0])
def test_random_lines_crosscheck_at_each_share(share: float) -> None:
    """The survey's random poses and readings (no-returns included), 12 a share."""
    rng = np.random.default_rng(7)
    for _ in range(12):
        distance, pose = random_reading(rng)
        c = check_reading(_config(share), "ir", distance, *pose, mapper=_mapper(share))
        assert c.passed, (share, distance, pose, c)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    share=st.sampled_from([0.0, 0.125, 0.5, 0.75, 1.0]),
    distance=st.floats(0.05, 4.99),
    pan=st.floats(-1.5, 1.5),
    tilt=st.floats(-1.5, 1.5),
    yaw=st.floats(-3.1, 3.1),
)
def test_any_share_crosschecks(share: float, distance: float, pan: float, tilt: float, yaw: float) -> None:
    c = check_reading(
        _config(share), "ir", distance, (0.3, -0.2, 0.1), (0.05, -0.1, yaw), pan, tilt, mapper=_mapper(share)
    )
    assert c.passed, c
