"""The kernel reading into a populated store: the thesis's raster of the box room mapped by the kernel, then the
worst case of a sweep of orientations (pinned), and readings cross-checked against the desktop there."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rescuemap.arenas.synthetic import BoxRoom
from rescuemap.embedded.crosscheck import check_reading
from rescuemap.embedded.kernel import EmbeddedMapper
from rescuemap.embedded.report import POPULATED_BASE, SWEEP, PopulatedStore, populated_store, populated_worst_case
from rescuemap.geometry.frames import pose_to_transform, sensor2world
from rescuemap.geometry.grid import pack_keys
from rescuemap.mapping.models import Spread


@pytest.fixture(scope="module")
def store() -> PopulatedStore:
    return populated_store(0.05, model="default")


def test_the_raster_map_fills_the_store(store: PopulatedStore) -> None:
    em = store.mapper
    assert store.stops == 72 * 72
    assert (em.size, em.columns) == (75_433, 3_582)  # the default model's map (its IR lines' thin band)
    # a column's points sit in one list each: the room's floor plan at 0.05 m is 80 x 60 columns (and a margin)
    assert 80 * 60 * 0.7 < em.columns < 100 * 80
    ijk, p = em.points()
    assert np.all(np.diff(pack_keys(ijk)) > 0)
    assert np.all((p > 0.0) & (p < 1.0))


@pytest.mark.parametrize(("free_falloff", "instructions"), [(True, 270_262), (False, 258_700)])
def test_the_populated_worst_case_is_pinned(free_falloff: bool, instructions: int, store: PopulatedStore) -> None:
    """The costliest of the sweep at 0.05 m: instructions as executed, and the store put back after each. Without
    the free fall-off a Region II voxel costs 6 instructions fewer (the same voxels: the same cone)."""
    (case,) = populated_worst_case(0.05, (5.0,), model=Spread(free_falloff=free_falloff))
    assert (case.instructions_per_reading, case.store_points, case.store_columns) == (instructions, 76_822, 3_599)
    assert case.case.startswith("yaw 90 deg, tilt 0 deg, into the box room's raster map")
    assert sum(case.by_category.values()) == case.instructions_per_reading
    assert "index" not in case.by_category  # nothing is done per stored point
    assert set(case.by_phase) == {"setup", "cone enumeration", "P", "search", "insert", "fusion"}
    assert case.by_phase["P"] + case.by_phase["cone enumeration"] == case.by_category["cone"]
    assert store.mapper.size == 75_433  # restored (the default model's map)
    assert len(SWEEP) == 9 + 8 * 13


@pytest.mark.slow
@pytest.mark.parametrize(("free_falloff", "instructions"), [(True, 2_952_195), (False, 2_772_771)])
def test_the_populated_worst_case_fits_16_mhz_at_2_cm(free_falloff: bool, instructions: int) -> None:
    """The thesis's raster at 0.02 m (1.1 M points) built by the kernel, then the sweep: the worst reading, pinned,
    within 16 MHz at 5 Hz with the spread model (the default), with and without the free fall-off."""
    (case,) = populated_worst_case(0.02, (5.0,), model=Spread(free_falloff=free_falloff))
    assert (case.store_points, case.store_columns) == (1_116_025, 22_055)
    assert case.instructions_per_reading == instructions
    assert case.case.startswith("critical, into the box room's raster map")
    assert case.min_clock_hz == 5.0 * case.instructions_per_reading <= 16e6


@pytest.mark.parametrize("sensor", ["sonar", "ir"])
def test_readings_into_the_populated_store_crosscheck(sensor: str, store: PopulatedStore) -> None:
    """Readings from the raster's sensor position into the map: each voxel's P is formula 4 of the desktop's P
    and the store's P before the reading (the prior for a new point), within the derived tolerance."""
    rng = np.random.default_rng(7)
    x, y, yaw = POPULATED_BASE
    overlaps = []
    for _ in range(6):
        held = pack_keys(store.mapper.points()[0])
        # level to looking up (the floor is a hand's width below the sensor), short of the room's surface, so
        # that the beam stays in the mapped room
        pan, tilt = float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-1.2, 0.2))
        pose = ((x, y, 0.0), (0.0, 0.0, yaw), pan, tilt)
        spec = store.config.spec(sensor)
        T = sensor2world(pose_to_transform(x, y, 0.0, yaw=yaw), pan, tilt, spec.mount_xyz_m, store.config.ptz)
        distance = float(BoxRoom().read(spec, T)[0]) * float(rng.uniform(0.8, 1.0))
        check = check_reading(store.config, sensor, distance, *pose, mapper=store.mapper)  # type: ignore[arg-type]
        assert check.passed, check
        fresh = EmbeddedMapper(store.config, program=store.mapper.program)
        fresh.reading(sensor, distance, *pose)  # type: ignore[arg-type]
        overlaps.append(np.isin(pack_keys(fresh.points()[0]), held).mean())
        store.restore()
    # the readings fell mostly into points the map held (the raster saw the same room from there)
    assert min(overlaps) > 0.5, overlaps
    assert math.isclose(store.mapper.size, 75_433)
