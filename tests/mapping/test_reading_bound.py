"""The memory bound of one reading: Region I clipped at the sensor's reach, every reading's voxels estimated from
its geometry before anything is allocated, and readings over the limit skipped and counted (issue 16, item 1)."""

from __future__ import annotations

import dataclasses
import math
import tracemalloc

import numpy as np
import pytest

from rescuemap.errors import ConfigError, PoseError, ReadingError
from rescuemap.mapping.beams import (
    BYTES_PER_READING_VOXEL,
    MAX_READING_VOXELS,
    READING_MEMORY_BYTES,
    beam_voxel_bound,
)
from rescuemap.mapping.sensor_model import reading_voxels
from rescuemap.mapping.sensors import IR, SONAR
from rescuemap.mapping.voxelmap import VoxelMap


def _pose(origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    x = axis / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, np.cross(x, y), origin
    return T


def test_the_default_limit_is_the_stated_memory_bound() -> None:
    assert READING_MEMORY_BYTES == 512 * 2**20 and BYTES_PER_READING_VOXEL == 128
    assert MAX_READING_VOXELS == 4_194_304 == READING_MEMORY_BYTES // BYTES_PER_READING_VOXEL


def test_the_estimate_bounds_every_cone_and_line_from_above() -> None:
    rng = np.random.default_rng(3)
    for trial in range(40):
        beta = float(rng.uniform(0.005, math.pi / 3))
        res = float(rng.choice([0.05, 0.1, 0.2]))
        spec = dataclasses.replace(SONAR, half_angle_rad=beta, max_range_m=float(rng.uniform(0.5, 4.0)))
        line = dataclasses.replace(IR, max_range_m=spec.max_range_m)
        T = _pose(rng.uniform(-1, 1, 3), rng.normal(size=3))
        n_cone = reading_voxels(spec, T, math.inf, res).keys.size
        n_line = reading_voxels(line, T, math.inf, res).keys.size
        est = beam_voxel_bound(np.array([True, False]), np.array([beta, 0.0]), np.full(2, spec.max_range_m), res)
        assert n_cone <= est[0] and n_line <= est[1], trial
    # Worked numbers: the thesis's sonar carving its whole 5 m cone at 0.02 m holds 31,224 voxel centres (the
    # sector's volume is 31,171 voxels); the bound adds the skin of half a voxel's diagonal.
    assert reading_voxels(SONAR, np.eye(4), math.inf, 0.02).keys.size == 31_224
    (est,) = beam_voxel_bound(np.array([True]), np.array([SONAR.half_angle_rad]), np.array([5.0]), 0.02)
    assert est == 41_274


def test_an_own_error_cannot_stretch_a_beam_past_the_sensor_s_reach() -> None:
    # Before: 16.9 M voxels from this one reading (a 102 m cone). Now the cone ends at R + E(R) + res/2.
    T = np.eye(4)
    m = VoxelMap(0.02)
    st = m.insert_readings(SONAR, T[None], [2.0], error_m=[100.0])
    reach = SONAR.max_range_m + SONAR.max_error_m + 0.01
    # A cone of 5.06 m:
    assert st.new_voxels == len(m) == reading_voxels(SONAR, T, 2.0, 0.02, error_m=100.0).keys.size == 32_368
    assert float(np.linalg.norm(m.centers(), axis=1).max()) <= reach
    line = VoxelMap(0.02)
    line.insert_readings(IR, T[None], [2.0], error_m=[100.0])
    assert float(line.centers()[:, 0].max()) < IR.max_range_m + IR.max_error_m + 0.02
    # The sensor's own curve reaches exactly as far as before: a reading just short of R is unchanged.
    for spec in (SONAR, IR):
        near = reading_voxels(spec, T, 4.999, 0.02)
        assert float(np.linalg.norm(near.ijk * 0.02 + 0.01, axis=1).max()) > 5.0


def test_a_reading_over_the_limit_is_skipped_and_counted_never_allocated() -> None:
    wide = dataclasses.replace(SONAR, half_angle_rad=1.0, max_range_m=50.0)  # 57 degrees, 50 m: 1.6e10 at 0.02
    T = np.eye(4)
    m = VoxelMap(0.02)
    m.insert_readings(SONAR, T[None], [1.0])
    before = (len(m), m.values.copy())
    tracemalloc.start()
    st = m.insert_mixed([wide, SONAR], [0, 0, 1], np.stack([T, T, T]), [49.0, math.inf, 1.0])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 2**20  # nothing the size of those cones was allocated
    assert st.by_status["too_large"] == 2 and st.by_status["valid"] == 1 and st.skipped == 2
    assert st.to_dict()["readings_too_large"] == 2
    assert len(m) == before[0] and m.stats.by_status["too_large"] == 2
    # strict refuses instead, before the map is touched, naming the reading and the limit.
    with pytest.raises(ReadingError, match=r"sonar reading 1 = inf m would touch up to 1.51e\+10 voxels at 0.02 m, "
                       r"over the limit of 4194304 per reading \(max_reading_voxels\)"):  # fmt: skip
        m.insert_mixed([SONAR, wide], [0, 1], np.stack([T, T]), [1.0, math.inf], strict=True)
    # One reading has nothing to count it in: reading_voxels refuses it.
    with pytest.raises(ReadingError, match="over the limit of 1000 per reading"):
        reading_voxels(SONAR, T, 2.0, 0.02, max_reading_voxels=1000)
    # The limit is a parameter: the thesis's sonar at 2 m (about 4,300 voxels) over a limit of 1,000.
    small = VoxelMap(0.02)
    assert small.insert_reading(SONAR, T, 2.0, max_reading_voxels=1000).by_status["too_large"] == 1
    assert len(small) == 0
    for bad in (0, -5, 1.5, True):
        with pytest.raises(ConfigError, match="max_reading_voxels"):
            small.insert_reading(SONAR, T, 2.0, max_reading_voxels=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("half_angle", [0.3, 0.7])
def test_a_reading_takes_at_most_its_bound_of_memory(half_angle: float) -> None:
    # Measured: the thread's scratch buffers and the store's growth while one large cone is fused, against
    # BYTES_PER_READING_VOXEL per voxel of the estimate (the scratch buffers' first 4.5 MB aside).
    spec = dataclasses.replace(SONAR, half_angle_rad=half_angle, max_range_m=4.0)
    (est,) = beam_voxel_bound(np.array([True]), np.array([half_angle]), np.array([4.0]), 0.05)
    m = VoxelMap(0.05, "logodds")
    m.insert_reading(SONAR, np.eye(4), 1.0)  # the first call's buffers
    tracemalloc.start()
    st = m.insert_reading(spec, np.eye(4), math.inf)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert 0.8 * est < st.new_voxels <= est
    assert peak <= BYTES_PER_READING_VOXEL * est


def test_the_grid_limit_names_a_sane_bound_in_metres() -> None:
    # Before: "(|x|, |y|, |z| < -999979028 m for a 1000000000.0 m range)".
    far = dataclasses.replace(IR, max_range_m=1e9)
    with pytest.raises(PoseError, match=r"sensor pose 0: a 1000000000.0 m range does not fit the addressable grid "
                       r"at 0.02 m \(it spans \+-20972 m: the range must be below 20972 m\)") as err:  # fmt: skip
        VoxelMap(0.02).insert_reading(far, np.eye(4), 2.0)
    assert "-" not in str(err.value).replace("+-", "")
