"""Rigid transforms of the robot's frame chain (ROS REP 103/105: x forward, y left, z up).

The chain is ``world -> base_link -> ptz_pan -> ptz_tilt -> sonar | ir``. Transforms are 4x4 homogeneous
matrices of float64, named ``A2B`` when they map coordinates given in frame A into frame B (the habit of
pytransform3d): ``points_world = transform_points(sensor2world, points_sensor)``.

Angles are radians. Pan is a rotation about the ``ptz_pan`` z axis (positive turns the sensors to the left,
towards +y); tilt is a rotation about the ``ptz_tilt`` y axis, so by the right-hand rule a positive tilt points
the sensors *down* (as a positive pitch does in ROS).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_finite
from rescuemap.errors import ConfigError, PoseError

__all__ = [
    "PtzGeometry",
    "check_transform",
    "invert_transform",
    "pose_to_transform",
    "quaternion_to_matrix",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "sensor2world",
    "transform_from",
    "transform_points",
    "translation",
]

#: Largest tolerated deviation of R^T R from the identity before a matrix is refused as not a rotation.
ROTATION_TOLERANCE = 1e-6


def rotation_x(angle: float) -> NDArray[np.float64]:
    """Rotation matrix, shape (3, 3), about +x by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle: float) -> NDArray[np.float64]:
    """Rotation matrix, shape (3, 3), about +y by ``angle`` radians (positive sends +x towards -z)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle: float) -> NDArray[np.float64]:
    """Rotation matrix, shape (3, 3), about +z by ``angle`` radians (positive sends +x towards +y)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform_from(rotation: ArrayLike, position: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous transform, shape (4, 4), from a rotation (3, 3) and a position (3,) in metres."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, dtype=np.float64)
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return check_transform(T)


def translation(position: ArrayLike) -> NDArray[np.float64]:
    """Pure translation, shape (4, 4), by ``position`` (3,) metres."""
    return transform_from(np.eye(3), position)


def quaternion_to_matrix(q_xyzw: ArrayLike, *, tolerance: float = 1e-2) -> NDArray[np.float64]:
    """Rotation matrix (3, 3) of a quaternion given in ROS order (x, y, z, w).

    As tf2 does, a quaternion with ``|q.q - 1| < tolerance`` (tf2's 10e-3) is renormalised; one farther off, of
    zero norm, or not finite raises :class:`PoseError`.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape != (4,):
        raise PoseError(f"quaternion must have 4 components (x, y, z, w), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise PoseError(f"quaternion is not finite: {q.tolist()}")
    n2 = float(q @ q)
    if not (abs(n2 - 1.0) < tolerance):
        raise PoseError(f"quaternion squared norm {n2:.6g} is not 1 within {tolerance} (x, y, z, w = {q.tolist()})")
    n = np.sqrt(n2)
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_to_transform(
    x: float, y: float, z: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0
) -> NDArray[np.float64]:
    """``base_link -> world`` transform (4, 4) of a pose in metres and ROS fixed-axis roll/pitch/yaw radians.

    The rotation is ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (REP 103).
    """
    for name, v in (("x", x), ("y", y), ("z", z), ("roll", roll), ("pitch", pitch), ("yaw", yaw)):
        try:
            check_finite(name, v)
        except ConfigError as err:
            raise PoseError(f"pose {err}") from err
    R = rotation_z(yaw) @ rotation_y(pitch) @ rotation_x(roll)
    return transform_from(R, (x, y, z))


def check_transform(T: Any, *, name: str = "transform") -> NDArray[np.float64]:
    """Return ``T`` as a float64 (4, 4) rigid transform, or raise :class:`PoseError` naming what is wrong."""
    A = np.asarray(T, dtype=np.float64)
    if A.shape != (4, 4):
        raise PoseError(f"{name} must be a 4x4 matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise PoseError(f"{name} is not finite")
    if not np.allclose(A[3], (0.0, 0.0, 0.0, 1.0)):
        raise PoseError(f"{name} last row must be (0, 0, 0, 1), got {A[3].tolist()}")
    R = A[:3, :3]
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if not (err <= ROTATION_TOLERANCE) or not (np.linalg.det(R) > 0):
        raise PoseError(f"{name} rotation is not orthonormal with det +1 (|R^T R - I| = {err:.3g})")
    return A


def invert_transform(T: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a rigid transform (4, 4), computed as ``[R^T, -R^T p]``."""
    A = check_transform(T)
    inv = np.eye(4)
    inv[:3, :3] = A[:3, :3].T
    inv[:3, 3] = -A[:3, :3].T @ A[:3, 3]
    return inv


def transform_points(T: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Apply transform ``T`` (4, 4) to ``points`` of shape (n, 3) or (3,), metres; returns the same shape."""
    A = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ A[:3, :3].T + A[:3, 3]


@dataclass(frozen=True)
class PtzGeometry:
    """Where the pan-tilt unit sits on ``base_link`` and how far it may turn (SPEC §1, thesis Table 9 / 3.3.1).

    ``ptz_xyz_m`` is the origin of ``ptz_pan`` in ``base_link`` (thesis: (0.30, 0, 0.145) m). The limits are
    the thesis's desired architecture: +-90 degrees from centre on each axis, enforced by the agent.
    """

    ptz_xyz_m: tuple[float, float, float] = (0.30, 0.0, 0.145)
    pan_limits_rad: tuple[float, float] = (-np.pi / 2, np.pi / 2)
    tilt_limits_rad: tuple[float, float] = (-np.pi / 2, np.pi / 2)

    def __post_init__(self) -> None:
        for i, v in enumerate(self.ptz_xyz_m):
            check_finite(f"ptz_xyz_m[{i}]", v)
        for name in ("pan_limits_rad", "tilt_limits_rad"):
            lo, hi = getattr(self, name)
            check_finite(f"{name}[0]", lo)
            check_finite(f"{name}[1]", hi)
            if not (-np.pi <= lo < hi <= np.pi):
                raise ConfigError(f"{name} must satisfy -pi <= lo < hi <= pi, got ({lo}, {hi})")

    def check_angles(self, pan: float, tilt: float) -> None:
        """Raise :class:`ConfigError` if a pan or tilt command is not finite or beyond the limits."""
        for name, v, (lo, hi) in (
            ("pan", pan, self.pan_limits_rad),
            ("tilt", tilt, self.tilt_limits_rad),
        ):
            if not (lo - 1e-9 <= v <= hi + 1e-9):
                raise ConfigError(f"{name} {v!r} rad is outside the PTZ limits [{lo:.4f}, {hi:.4f}]")

    def tilt2base(self, pan: float, tilt: float) -> NDArray[np.float64]:
        """``ptz_tilt -> base_link`` transform (4, 4) for the given pan and tilt angles (radians)."""
        pan2base = transform_from(rotation_z(pan), self.ptz_xyz_m)
        tilt2pan = transform_from(rotation_y(tilt), (0.0, 0.0, 0.0))
        return pan2base @ tilt2pan


def sensor2world(
    base2world: ArrayLike,
    pan: float,
    tilt: float,
    mount_xyz_m: tuple[float, float, float],
    ptz: PtzGeometry | None = None,
) -> NDArray[np.float64]:
    """``sensor -> world`` transform (4, 4): the whole chain for a sensor mounted on the tilt link.

    ``mount_xyz_m`` is the sensor's origin in ``ptz_tilt`` (the sensor looks along +x of that link).
    """
    geometry = ptz if ptz is not None else PtzGeometry()
    B = check_transform(base2world, name="base2world")
    return B @ geometry.tilt2base(pan, tilt) @ translation(mount_xyz_m)
