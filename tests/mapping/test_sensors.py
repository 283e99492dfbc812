import numpy as np
import pytest

from rescuemap.errors import ConfigError
from rescuemap.mapping.sensors import IR, SONAR, ReadingStatus, SensorSpec, classify_readings


def test_thesis_values() -> None:
    assert SONAR.max_range_m == 5.0 and IR.max_range_m == 5.0
    assert SONAR.half_angle_rad == pytest.approx(0.0873 / 2)
    assert SONAR.mount_xyz_m == (0.06, 0.0, 0.01) and IR.mount_xyz_m == (0.06, 0.0, -0.01)
    np.testing.assert_allclose(SONAR.error_at([0.0, 2.5, 5.0]), [0.0, 0.025, 0.05])
    assert SONAR.ideal().max_error_m == 0.0


def test_rep117_classification() -> None:
    v = [1.0, np.nan, np.inf, -np.inf, -0.5, 5.0, 7.0, 0.0]
    s = classify_readings(v, SONAR)
    assert s.tolist() == [
        ReadingStatus.VALID, ReadingStatus.INVALID, ReadingStatus.NO_RETURN, ReadingStatus.TOO_CLOSE,
        ReadingStatus.OUT_OF_RANGE, ReadingStatus.NO_RETURN, ReadingStatus.OUT_OF_RANGE, ReadingStatus.VALID,
    ]  # fmt: skip
    near = SensorSpec("sonar", "cone", half_angle_rad=0.1, min_range_m=0.2)
    assert classify_readings([0.1], near)[0] == ReadingStatus.OUT_OF_RANGE


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_range_m": -1.0}, "max_range_m"),
        ({"max_range_m": float("nan")}, "max_range_m"),
        ({"max_error_m": -0.1}, "max_error_m"),
        ({"half_angle_rad": 0.0}, "half_angle_rad"),
        ({"kind": "laser"}, "kind"),
        ({"min_range_m": 6.0}, "min_range_m"),
        ({"mount_xyz_m": (0.0, 0.0)}, "mount_xyz_m"),
    ],
)
def test_bad_specs(kwargs: dict[str, object], match: str) -> None:
    base: dict[str, object] = {"name": "sonar", "kind": "cone", "half_angle_rad": 0.04}
    base.update(kwargs)
    with pytest.raises(ConfigError, match=match):
        SensorSpec(**base)  # type: ignore[arg-type]


def test_line_has_no_angle() -> None:
    with pytest.raises(ConfigError, match="half_angle_rad must be 0"):
        SensorSpec("ir", "line", half_angle_rad=0.1)


def test_a_spec_is_canonical_and_hashable() -> None:
    spec = SensorSpec("ir", "line", mount_xyz_m=[0.06, 0, -0.01])  # type: ignore[arg-type]  # as TOML gives it
    assert spec.mount_xyz_m == (0.06, 0.0, -0.01) and spec == IR
    assert len({spec, IR, SONAR}) == 2
    with pytest.raises(ConfigError, match=r"ir\.mount_xyz_m\[2\] must be finite"):
        SensorSpec("ir", "line", mount_xyz_m=(0.0, 0.0, float("nan")))


def test_region_band_is_the_beams_rule() -> None:
    """E plus half a voxel for a cone, E for a line: what prepare_beams gives the kernels (and the embedded
    cross-check restates in voxel units)."""
    from rescuemap.mapping.beams import beam_model, prepare_beams
    from rescuemap.mapping.sensors import region_band

    assert region_band(0.03, 0.02, True) == pytest.approx(0.04)
    assert region_band(0.03, 0.02, False) == pytest.approx(0.03)
    assert region_band(1.5, 1.0, [True, False]).tolist() == [2.0, 1.5]
    specs = [SONAR, IR]
    bm = beam_model(specs, 0.02)
    poses = np.repeat(np.eye(4)[None], 4, axis=0)
    dist = np.array([1.0, 4.0, 2.5, 0.3])
    beams, _ = prepare_beams(specs, bm, [0, 0, 1, 1], poses, dist)
    cone = np.array([True, True, False, False])
    expected = region_band(np.array([SONAR.error_at(1.0), SONAR.error_at(4.0), IR.error_at(2.5), IR.error_at(0.3)]),
                           0.02, cone)  # fmt: skip
    np.testing.assert_allclose(beams.band, expected, rtol=0, atol=1e-15)
