"""The spread model's ``line_band_share``: a line's Region I as a share of its band, the rest of the band left
untouched, pinned by worked numbers in the point-wise formula and in the line walk."""

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ConfigError
from rescuemap.mapping.models import Spread, model_from_dict, resolve_model
from rescuemap.mapping.sensor_model import ReadingVoxels, occupancy, reading_voxels
from rescuemap.mapping.sensors import IR, SONAR

# A line reading of 3 m with E = 0.03 m (the IR's 1 % at 3 m), R = 5 m.
LINE: dict[str, Any] = {"reading": 3.0, "tolerance": 0.03, "max_range": 5.0, "half_angle": 0.0}
R = [2.96, 2.975, 2.99, 3.0, 3.01, 3.025, 3.04]


def _bounded_line(r: float) -> float:
    """The bounded model's Region I value on a line: 0.5 + m (0.98 - 0.5), m = ((R - r)/R + 1) / 2."""
    return 0.5 + ((5.0 - r) / 5.0 + 1.0) / 2.0 * 0.48


def test_a_line_keeps_region_one_to_its_share_of_the_band_and_region_two_where_it_was() -> None:
    p, reg = occupancy(R, 0.0, **LINE, model=Spread(line_band_share=0.5))
    # Region II ends at A - E = 2.97 whatever the share; Region I is |r - 3| <= 0.015; between them, untouched.
    assert reg.tolist() == [2, 3, 1, 1, 1, 3, 3]
    assert p[2] == pytest.approx(_bounded_line(2.99)) == pytest.approx(0.83648)
    assert p[3] == pytest.approx(_bounded_line(3.0)) == pytest.approx(0.836)
    assert p[0] == pytest.approx((1.0 - ((5.0 - 2.96) / 5.0 + 1.0) / 2.0) / 2.0) == pytest.approx(0.148)
    # The whole band (the default) is today's model; none keeps the reading alone.
    assert occupancy(R, 0.0, **LINE, model=Spread())[1].tolist() == [2, 1, 1, 1, 1, 1, 3]
    assert occupancy(R, 0.0, **LINE, model=Spread(line_band_share=0.0))[1].tolist() == [2, 3, 3, 1, 3, 3, 3]


def test_a_cone_keeps_its_whole_band() -> None:
    cone = {**LINE, "half_angle": math.radians(2.5)}
    full = occupancy(R, 0.0, **cone, model=Spread())
    thin = occupancy(R, 0.0, **cone, model=Spread(line_band_share=0.0))
    np.testing.assert_array_equal(full[0], thin[0])
    np.testing.assert_array_equal(full[1], thin[1])


def _walk(share: float, reading: float = 3.0, spec: Any = IR) -> ReadingVoxels:
    pose = np.eye(4)
    pose[:3, 3] = [0.011, 0.013, 0.017]  # off the faces, so that the walk meets no tie
    return reading_voxels(spec, pose, reading, 0.02, model=Spread(line_band_share=share))


def test_the_line_walk_gives_region_one_the_share_and_leaves_the_gap_untouched() -> None:
    # Along +x from x = 0.011 a 3 m reading ends in voxel 150 (3.011 / 0.02); E = 0.03 m: the whole band
    # [2.97, 3.03] crosses voxels 149-152 (x 2.981-3.051), half of it [2.985, 3.015] voxels 149-151, none the
    # end point's 150 alone. Region II ends with voxel 148 (t1 = 2.969 <= 2.97) at every share.
    for share, occupied in ((1.0, [149, 150, 151, 152]), (0.5, [149, 150, 151]), (0.0, [150])):
        rv = _walk(share)
        x = rv.ijk[:, 0]
        assert x[rv.region == 1].tolist() == occupied
        assert x[rv.region == 2].tolist() == list(range(149))
        assert len(rv.keys) == 149 + len(occupied)
        np.testing.assert_allclose(rv.p_occupied[rv.region == 1][occupied.index(150)], _bounded_line(3.0), atol=2e-3)


def test_a_sonar_reading_is_the_same_at_every_share() -> None:
    full, none = _walk(1.0, spec=SONAR), _walk(0.0, spec=SONAR)
    np.testing.assert_array_equal(full.keys, none.keys)
    np.testing.assert_array_equal(full.p_occupied, none.p_occupied)


@settings(max_examples=40, deadline=None)
@given(reading=st.floats(0.3, 4.9), share=st.floats(0.0, 1.0), yaw=st.floats(-math.pi, math.pi),
       pitch=st.floats(-1.2, 1.2))  # fmt: skip
def test_a_thinner_band_is_a_part_of_the_whole_one_and_carves_the_same(
    reading: float, share: float, yaw: float, pitch: float
) -> None:
    pose = np.eye(4)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    pose[:3, :3] = [[cy * cp, -sy, cy * sp], [sy * cp, cy, sy * sp], [-sp, 0.0, cp]]
    pose[:3, 3] = [0.0137, -0.0071, 0.0093]
    whole = reading_voxels(IR, pose, reading, 0.02, model=Spread())
    thin = reading_voxels(IR, pose, reading, 0.02, model=Spread(line_band_share=share))
    np.testing.assert_array_equal(thin.keys[thin.region == 2], whole.keys[whole.region == 2])
    assert set(thin.keys[thin.region == 1].tolist()) <= set(whole.keys[whole.region == 1].tolist())
    # The end point's voxel is Region I at every share: the reading itself is never lost.
    assert np.count_nonzero(thin.region == 1) >= 1


def test_the_share_is_checked_and_written_only_when_it_changes_the_model() -> None:
    for bad in (-0.1, 1.5, math.nan, "0.5", True, None):
        with pytest.raises(ConfigError, match=r"sensor model 'spread': line_band_share must be within \[0.0, 1.0\]"):
            Spread(line_band_share=bad)  # type: ignore[arg-type]
    # At 1 the table is the one written before the parameter existed (map files and records unchanged).
    assert "line_band_share" not in Spread().to_dict()
    assert Spread().to_dict() == resolve_model("spread").to_dict()
    assert resolve_model("default").to_dict()["line_band_share"] == 0.0  # the default's thin band is written
    assert model_from_dict(Spread().to_dict()) == Spread()
    half = Spread(line_band_share=0.5)
    assert half.to_dict()["line_band_share"] == 0.5 and model_from_dict(half.to_dict()) == half
    assert half.row()[3] == 0.5 and Spread().row()[3] == 1.0
