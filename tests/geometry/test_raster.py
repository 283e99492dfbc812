"""The PTZ raster: both end-point rules, the serpentine, and the numbers the experiment and the scenes rest on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rescuemap.agent.scan import ScanConfig, raster
from rescuemap.arenas.synthetic import raster_angles
from rescuemap.errors import ConfigError
from rescuemap.geometry.frames import PtzGeometry
from rescuemap.geometry.raster import raster_axis, raster_stops
from rescuemap.mapping.sensors import SONAR


def test_fit_includes_both_limits_and_spreads_the_stops_evenly() -> None:
    assert raster_axis(0.0, 1.0, 0.5).tolist() == [0.0, 0.5, 1.0]
    # 1.0 / 0.3 = 3.33 steps: 4 intervals of 0.25, both limits kept, never more than 0.3 apart.
    np.testing.assert_allclose(raster_axis(0.0, 1.0, 0.3), [0.0, 0.25, 0.5, 0.75, 1.0], atol=1e-15)
    assert raster_axis(0.3, 0.3, 0.1).tolist() == [0.3]


def test_step_keeps_the_step_and_stops_short_of_an_upper_limit_it_does_not_divide() -> None:
    np.testing.assert_allclose(raster_axis(0.0, 1.0, 0.3, spacing="step"), [0.0, 0.3, 0.6, 0.9], atol=1e-15)
    # A limit a whole number of steps away, up to rounding, is a stop.
    a = raster_axis(-math.pi / 2, math.pi / 2, math.pi / 12, spacing="step")
    assert a.size == 13 and a[-1] == pytest.approx(math.pi / 2, abs=1e-12)
    assert raster_axis(0.3, 0.3, 0.1, spacing="step").tolist() == [0.3]


def test_the_two_rules_agree_where_the_step_divides_the_span() -> None:
    fit = raster_axis(-1.0, 1.0, 0.25)
    step = raster_axis(-1.0, 1.0, 0.25, spacing="step")
    np.testing.assert_allclose(fit, step, atol=1e-15)


def test_bad_axes_are_refused() -> None:
    with pytest.raises(ConfigError, match="step > 0"):
        raster_axis(0.0, 1.0, 0.0, spacing="step")
    with pytest.raises(ConfigError, match="lo <= hi"):
        raster_axis(1.0, 0.0, 0.1)
    with pytest.raises(ConfigError, match="lo <= hi"):
        raster_axis(math.nan, 1.0, 0.1)
    with pytest.raises(ConfigError, match="raster spacing must be one of fit, step, got 'even'"):
        raster_axis(0.0, 1.0, 0.1, spacing="even")  # type: ignore[arg-type]


def test_stops_are_tilt_rows_with_a_serpentine_pan() -> None:
    pans, tilts = raster_stops((-0.2, 0.2), (0.0, 0.2), 0.1)
    np.testing.assert_allclose(pans[:5], [-0.2, -0.1, 0.0, 0.1, 0.2], atol=1e-15)
    np.testing.assert_allclose(pans[5:10], pans[4::-1])
    np.testing.assert_allclose(tilts, np.repeat([0.0, 0.1, 0.2], 5), atol=1e-15)


def test_the_experiments_raster_is_the_thesis_73_by_73() -> None:
    pans, tilts = raster(ScanConfig())
    assert pans.size == tilts.size == 73 * 73
    assert pans[0] == -math.pi / 2 and pans[72] == math.pi / 2 and tilts[-1] == math.pi / 2
    # The values the agent had before the generators became one: linspace over each axis.
    axis = np.linspace(-math.pi / 2, math.pi / 2, 73)
    np.testing.assert_array_equal(pans[:73], axis)
    np.testing.assert_array_equal(pans[73:146], axis[::-1])
    np.testing.assert_array_equal(tilts, np.repeat(axis, 73))
    assert SONAR.half_angle_rad > math.pi / 72  # the step the default config takes, 72 intervals of pi / 72


def test_the_synthetic_scenes_keep_their_exact_step() -> None:
    # The box-room scenes of the tests and benchmarks: arange from the lower limits, as before.
    g = PtzGeometry()
    a = raster_angles(0.2, g)
    axis = np.arange(-math.pi / 2, math.pi / 2 + 1e-9, 0.2)
    assert axis.size == 16 and axis[-1] < math.pi / 2 - 0.1  # 0.2 does not divide pi: it stops short
    assert a.shape == (16 * 16, 2)
    np.testing.assert_array_equal(a[:16, 0], axis)
    np.testing.assert_array_equal(a[16:32, 0], axis[::-1])
    np.testing.assert_array_equal(a[:, 1], np.repeat(axis, 16))
