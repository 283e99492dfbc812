import numpy as np
import pytest

from rescuemap.errors import ConfigError, PoseError
from rescuemap.geometry.frames import (
    PtzGeometry,
    check_transform,
    invert_transform,
    pose_to_transform,
    quaternion_to_matrix,
    rotation_z,
    sensor2world,
    transform_from,
    transform_points,
)


def test_pan_90_sends_x_to_y() -> None:
    g = PtzGeometry(ptz_xyz_m=(0.0, 0.0, 0.0))
    T = g.tilt2base(np.pi / 2, 0.0)
    np.testing.assert_allclose(T[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_positive_tilt_points_down() -> None:
    T = PtzGeometry(ptz_xyz_m=(0.0, 0.0, 0.0)).tilt2base(0.0, np.pi / 2)
    np.testing.assert_allclose(T[:3, :3] @ [1.0, 0.0, 0.0], [0.0, 0.0, -1.0], atol=1e-12)


def test_sensor_chain_known_pose() -> None:
    # Robot at (1, 2, 0) facing +y (yaw 90 deg); PTZ at (0.30, 0, 0.145); sonar at (0.06, 0, 0.01) on the tilt link.
    base = pose_to_transform(1.0, 2.0, 0.0, yaw=np.pi / 2)
    T = sensor2world(base, 0.0, 0.0, (0.06, 0.0, 0.01))
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0 + 0.36, 0.155], atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], [0.0, 1.0, 0.0], atol=1e-12)
    # Pan left by 90 deg: the sensor now looks along -x of world and sits at (1 - 0.06, 2.30, 0.155).
    T2 = sensor2world(base, np.pi / 2, 0.0, (0.06, 0.0, 0.01))
    np.testing.assert_allclose(T2[:3, 3], [1.0 - 0.06, 2.30, 0.155], atol=1e-12)
    np.testing.assert_allclose(T2[:3, 0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_inverse_and_points() -> None:
    T = transform_from(rotation_z(0.3), (1.0, -2.0, 0.5))
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    back = transform_points(invert_transform(T), transform_points(T, pts))
    np.testing.assert_allclose(back, pts, atol=1e-12)


def test_quaternion_and_renormalisation() -> None:
    s = np.sqrt(0.5)
    np.testing.assert_allclose(quaternion_to_matrix([0, 0, s, s]) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    quaternion_to_matrix([0, 0, s, s * 1.0005])  # within tf2's slack: renormalised
    with pytest.raises(PoseError, match="norm"):
        quaternion_to_matrix([0, 0, 0, 1.1])
    with pytest.raises(PoseError, match="norm"):
        quaternion_to_matrix([0, 0, 0, 0])
    with pytest.raises(PoseError, match="not finite"):
        quaternion_to_matrix([0, 0, np.nan, 1])


def test_bad_transforms() -> None:
    with pytest.raises(PoseError, match="4x4"):
        check_transform(np.eye(3))
    with pytest.raises(PoseError, match="not finite"):
        check_transform(np.full((4, 4), np.inf))
    bad = np.eye(4)
    bad[:3, :3] = 0.0
    with pytest.raises(PoseError, match="orthonormal"):
        check_transform(bad)
    with pytest.raises(PoseError, match="pose"):
        pose_to_transform(np.nan, 0, 0)


def test_ptz_limits() -> None:
    g = PtzGeometry()
    g.check_angles(np.pi / 2, -np.pi / 2)
    with pytest.raises(ConfigError, match="pan"):
        g.check_angles(1.6, 0.0)
    with pytest.raises(ConfigError, match="tilt"):
        g.check_angles(0.0, np.nan)
    with pytest.raises(ConfigError, match="pan_limits_rad"):
        PtzGeometry(pan_limits_rad=(1.0, -1.0))
