import numpy as np
import pytest

from rescuemap.errors import ArrayError, ConfigError, PoseError
from rescuemap.geometry.frames import (
    PtzGeometry,
    check_transform,
    invert_transform,
    pose_to_transform,
    quaternion_to_matrix,
    rotation_x,
    rotation_y,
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
    with pytest.raises(PoseError, match="quaternion must be finite"):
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


# -- the PTZ chain, batched ------------------------------------------------------------------------------------

RNG = np.random.default_rng(11)
N = 64
PANS = RNG.uniform(-np.pi / 2, np.pi / 2, N)
TILTS = RNG.uniform(-np.pi / 2, np.pi / 2, N)


def _random_base() -> np.ndarray:
    x, y, z = RNG.uniform(-3, 3, 3)
    roll, pitch = RNG.uniform(-0.4, 0.4, 2)
    return pose_to_transform(x, y, z, roll, pitch, RNG.uniform(-3, 3))


BASES = np.stack([_random_base() for _ in range(N)])
MOUNT = (0.06, 0.0, 0.01)


def test_a_batch_of_the_chain_is_the_single_pose_chain_row_by_row() -> None:
    batch = sensor2world(BASES, PANS, TILTS, MOUNT)
    assert batch.shape == (N, 4, 4)
    single = np.stack([sensor2world(B, p, t, MOUNT) for B, p, t in zip(BASES, PANS, TILTS, strict=True)])
    np.testing.assert_array_equal(batch, single)  # the same code: equal, not just close
    # One base pose with many angles, and many poses with one pair of angles, broadcast.
    np.testing.assert_array_equal(
        sensor2world(BASES[0], PANS, TILTS, MOUNT)[5], sensor2world(BASES[0], PANS[5], TILTS[5], MOUNT)
    )
    np.testing.assert_array_equal(sensor2world(BASES, 0.3, -0.2, MOUNT)[7], sensor2world(BASES[7], 0.3, -0.2, MOUNT))


def test_the_chain_is_the_product_of_its_joint_transforms() -> None:
    g = PtzGeometry()
    mount = np.eye(4)
    mount[:3, 3] = MOUNT
    want = BASES @ g.pan2base(PANS) @ g.tilt2pan(TILTS) @ mount
    np.testing.assert_allclose(sensor2world(BASES, PANS, TILTS, MOUNT, g), want, atol=1e-14)
    # The joints one by one, by their definitions: Rz(pan) at the PTZ's origin, then Ry(tilt).
    np.testing.assert_array_equal(g.pan2base(PANS)[3, :3, :3], rotation_z(PANS[3]))
    np.testing.assert_array_equal(g.pan2base(PANS)[3, :3, 3], g.ptz_xyz_m)
    np.testing.assert_array_equal(g.tilt2pan(TILTS)[3, :3, :3], rotation_y(TILTS[3]))
    np.testing.assert_array_equal(g.pan2base(PANS) @ g.tilt2pan(TILTS), g.tilt2base(PANS, TILTS))


def test_rotations_are_batched_too() -> None:
    R = rotation_x(PANS)
    assert R.shape == (N, 3, 3) and rotation_x(0.1).shape == (3, 3)
    np.testing.assert_array_equal(R[9], rotation_x(PANS[9]))
    c, s = np.cos(0.3), np.sin(0.3)
    np.testing.assert_array_equal(rotation_y(0.3), [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_array_equal(rotation_z(0.3), [[c, -s, 0], [s, c, 0], [0, 0, 1]])
    with pytest.raises(ArrayError, match="angle must be finite"):
        rotation_z([0.0, np.nan])


def test_the_chain_refuses_bad_angles_and_poses() -> None:
    with pytest.raises(ArrayError, match="pan must be finite, got nan at flat index 1"):
        sensor2world(BASES[:2], [0.0, np.nan], [0.0, 0.0], MOUNT)
    with pytest.raises(ArrayError, match=r"pan \(3,\) and tilt \(2,\) angles differ in length"):
        sensor2world(BASES[0], [0.0, 0.1, 0.2], [0.0, 0.0], MOUNT)
    with pytest.raises(ArrayError, match="3 base poses but 2 pan/tilt angles"):
        sensor2world(BASES[:3], [0.0, 0.1], [0.0, 0.0], MOUNT)
    with pytest.raises(ArrayError, match=r"tilt must be a scalar or have shape \(n,\)"):
        sensor2world(BASES[0], 0.0, np.zeros((2, 2)), MOUNT)
    bad = BASES[:3].copy()
    bad[2, :3, :3] *= 2.0
    with pytest.raises(PoseError, match=r"base2world\[2\] rotation is not orthonormal"):
        sensor2world(bad, PANS[:3], TILTS[:3], MOUNT)


def test_transforms_are_checked_and_inverted_in_batches() -> None:
    inv = invert_transform(BASES)
    np.testing.assert_allclose(inv @ BASES, np.broadcast_to(np.eye(4), (N, 4, 4)), atol=1e-12)
    np.testing.assert_array_equal(inv[4], invert_transform(BASES[4]))
    bad = BASES[:4].copy()
    bad[1, 0, 3] = np.inf
    with pytest.raises(PoseError, match=r"transform\[1\] is not finite"):
        check_transform(bad)
    bad = BASES[:4].copy()
    bad[3, 3, 0] = 0.5
    with pytest.raises(PoseError, match=r"transform\[3\] last row must be \(0, 0, 0, 1\)"):
        check_transform(bad)
    with pytest.raises(PoseError, match=r"4x4 matrix or an \(n, 4, 4\) stack, got shape \(2, 2, 4, 4\)"):
        check_transform(np.zeros((2, 2, 4, 4)))
