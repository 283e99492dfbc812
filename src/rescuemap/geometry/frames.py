"""Rigid transforms of the robot's frame chain (ROS REP 103/105: x forward, y left, z up).

The chain is ``world -> base_link -> ptz_pan -> ptz_tilt -> sonar | ir``. Transforms are 4x4 homogeneous
matrices of float64, named ``A2B`` when they map coordinates given in frame A into frame B (the habit of
pytransform3d): ``points_world = transform_points(sensor2world, points_sensor)``.

Angles are radians. Pan is a rotation about the ``ptz_pan`` z axis (positive turns the sensors to the left,
towards +y); tilt is a rotation about the ``ptz_tilt`` y axis, so by the right-hand rule a positive tilt points
the sensors *down* (as a positive pitch does in ROS).

The PTZ chain is written once, batched: a pose ``(4, 4)`` with scalar angles, or a stack ``(n, 4, 4)`` with
angles ``(n,)`` (either side may be the single one), runs the same code, so row ``i`` of a batch is exactly the
single-pose result of row ``i``. The agent, the bag writer and the synthetic scenes all build their sensor poses
with :func:`sensor2world`. Quaternions live in :mod:`rescuemap.geometry.quaternions`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap._jitcache import kernel
from rescuemap.checks import check_array, check_finite
from rescuemap.errors import ArrayError, ConfigError, PoseError

from .quaternions import ROTATION_TOLERANCE, quaternion_to_matrix

__all__ = [
    "BAD_LAST_ROW",
    "NOT_A_ROTATION",
    "NOT_FINITE",
    "ROTATION_TOLERANCE",
    "PtzGeometry",
    "check_transform",
    "invert_transform",
    "pose_to_transform",
    "quaternion_to_matrix",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "sensor2world",
    "transform_fault",
    "transform_from",
    "transform_points",
    "translation",
]

_F64 = NDArray[np.float64]
#: The two axes a rotation about x, y or z turns, in the order (c, -s; s, c).
_PLANES = {0: (1, 2), 1: (2, 0), 2: (0, 1)}


def _angles(name: str, value: ArrayLike) -> _F64:
    """``value`` as float64 angles, a scalar or (n,); raises ArrayError for more axes or a non-finite one."""
    a = np.asarray(value)
    if a.ndim > 1:
        raise ArrayError(f"{name} must be a scalar or have shape (n,), got {a.shape}")
    return check_array(name, a.reshape(-1), (None,)).reshape(a.shape)


def _rotation(angle: ArrayLike, axis: int, name: str) -> _F64:
    a = _angles(name, angle)
    c, s = np.cos(a), np.sin(a)
    i, j = _PLANES[axis]
    R = np.zeros((*a.shape, 3, 3))
    R[..., axis, axis] = 1.0
    R[..., i, i], R[..., i, j], R[..., j, i], R[..., j, j] = c, -s, s, c
    return R


def rotation_x(angle: ArrayLike) -> _F64:
    """Rotation matrices about +x by ``angle`` radians: (3, 3) for a scalar, (n, 3, 3) for angles (n,).

    Raises:
        ArrayError: an angle that is not finite, or angles of more than one axis.
    """
    return _rotation(angle, 0, "angle")


def rotation_y(angle: ArrayLike) -> _F64:
    """Rotation matrices about +y by ``angle`` radians (positive sends +x towards -z): (3, 3) or (n, 3, 3).

    Raises:
        ArrayError: an angle that is not finite, or angles of more than one axis.
    """
    return _rotation(angle, 1, "angle")


def rotation_z(angle: ArrayLike) -> _F64:
    """Rotation matrices about +z by ``angle`` radians (positive sends +x towards +y): (3, 3) or (n, 3, 3).

    Raises:
        ArrayError: an angle that is not finite, or angles of more than one axis.
    """
    return _rotation(angle, 2, "angle")


def transform_from(rotation: ArrayLike, position: ArrayLike) -> _F64:
    """Homogeneous transform, shape (4, 4), from a rotation (3, 3) and a position (3,) in metres.

    Raises:
        PoseError: the result is not a finite rigid transform (see :func:`check_transform`).
    """
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, dtype=np.float64)
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return check_transform(T)


def translation(position: ArrayLike) -> _F64:
    """Pure translation, shape (4, 4), by ``position`` (3,) metres.

    Raises:
        PoseError: the position is not finite.
    """
    return transform_from(np.eye(3), position)


def pose_to_transform(x: float, y: float, z: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> _F64:
    """``base_link -> world`` transform (4, 4) of a pose in metres and ROS fixed-axis roll/pitch/yaw radians.

    The rotation is ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (REP 103).

    Raises:
        PoseError: a value that is not a finite number.
    """
    for name, v in (("x", x), ("y", y), ("z", z), ("roll", roll), ("pitch", pitch), ("yaw", yaw)):
        try:
            check_finite(name, v)
        except ConfigError as err:
            raise PoseError(f"pose {err}") from err
    R = rotation_z(yaw) @ rotation_y(pitch) @ rotation_x(roll)
    return transform_from(R, (x, y, z))


def check_transform(T: Any, *, name: str = "transform") -> _F64:
    """``T`` as a float64 rigid transform (4, 4), or a stack (n, 4, 4) of them.

    Raises:
        PoseError: another shape, a value that is not finite, a last row other than (0, 0, 0, 1), or a rotation
            that is not orthonormal with det +1 (:data:`ROTATION_TOLERANCE`); the message names ``name`` and,
            in a stack, the first bad row.
    """
    A = np.asarray(T, dtype=np.float64)
    if A.ndim not in (2, 3) or A.shape[-2:] != (4, 4):
        raise PoseError(f"{name} must be a 4x4 matrix or an (n, 4, 4) stack, got shape {A.shape}")
    S = np.ascontiguousarray(A.reshape(-1, 4, 4))
    i, what, err = transform_fault(S)
    if i < 0:
        return A
    at = f"{name}[{i}]" if A.ndim == 3 else name
    if what == NOT_FINITE:
        raise PoseError(f"{at} is not finite")
    if what == BAD_LAST_ROW:
        raise PoseError(f"{at} last row must be (0, 0, 0, 1), got {S[i, 3].tolist()}")
    raise PoseError(f"{at} rotation is not orthonormal with det +1 (|R^T R - I| = {err:.3g})")


#: What :func:`transform_fault` found wrong with a transform.
NOT_FINITE, BAD_LAST_ROW, NOT_A_ROTATION = 1, 2, 3


@kernel
def transform_fault(S: NDArray[np.float64]) -> tuple[int, int, float]:
    """The first transform of a stack ``S`` (n, 4, 4) that is not a finite rigid transform: ``(index, what,
    |R^T R - I|)``, ``what`` one of ``NOT_FINITE``, ``BAD_LAST_ROW``, ``NOT_A_ROTATION`` (the first that applies);
    ``(-1, 0, 0.0)`` when all are. The one test behind :func:`check_transform` and the map's pose check, compiled:
    a map checks the pose of every reading, one reading at a time as often as a million."""
    for n in range(S.shape[0]):
        T = S[n]
        for a in range(4):
            for b in range(4):
                if not math.isfinite(T[a, b]):
                    return n, NOT_FINITE, 0.0
        # np.isclose's default tolerances (atol 1e-8, rtol 1e-5) against (0, 0, 0, 1).
        if abs(T[3, 0]) > 1e-8 or abs(T[3, 1]) > 1e-8 or abs(T[3, 2]) > 1e-8 or abs(T[3, 3] - 1.0) > 1e-8 + 1e-5:
            return n, BAD_LAST_ROW, 0.0
        err = 0.0
        for a in range(3):
            for b in range(3):
                dot = T[0, a] * T[0, b] + T[1, a] * T[1, b] + T[2, a] * T[2, b]
                err = max(err, abs(dot - (1.0 if a == b else 0.0)))
        det = (
            T[0, 0] * (T[1, 1] * T[2, 2] - T[1, 2] * T[2, 1])
            - T[0, 1] * (T[1, 0] * T[2, 2] - T[1, 2] * T[2, 0])
            + T[0, 2] * (T[1, 0] * T[2, 1] - T[1, 1] * T[2, 0])
        )
        if not (err <= ROTATION_TOLERANCE) or not det > 0.0:
            return n, NOT_A_ROTATION, err
    return -1, 0, 0.0


def invert_transform(T: ArrayLike, *, check: bool = True) -> _F64:
    """Inverses of rigid transforms (4, 4) or (n, 4, 4), computed as ``[R^T, -R^T p]``.

    ``check=False`` skips :func:`check_transform` for transforms the caller has validated.

    Raises:
        PoseError: (with ``check``) ``T`` is not a rigid transform or a stack of them.
    """
    A = check_transform(T) if check else np.asarray(T, dtype=np.float64)
    R = A[..., :3, :3]
    inv = np.zeros_like(A)
    inv[..., :3, :3] = np.swapaxes(R, -1, -2)
    inv[..., :3, 3] = -np.einsum("...ji,...j->...i", R, A[..., :3, 3])
    inv[..., 3, 3] = 1.0
    return inv


def transform_points(T: ArrayLike, points: ArrayLike) -> _F64:
    """Apply transform ``T`` (4, 4) to ``points`` of shape (n, 3) or (3,), metres; returns the same shape."""
    A = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ A[:3, :3].T + A[:3, 3]


def _pan_tilt_rotation(pan: _F64, tilt: _F64) -> _F64:
    """``Rz(pan) @ Ry(tilt)`` (n, 3, 3) for angles (n,), the product written out (no matrix product per stop)."""
    cp, sp, ct, st = np.cos(pan), np.sin(pan), np.cos(tilt), np.sin(tilt)
    R = np.zeros((pan.size, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cp * ct, -sp, cp * st
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sp * ct, cp, sp * st
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -st, 0.0, ct
    return R


def _joint_angles(pan: ArrayLike, tilt: ArrayLike) -> tuple[_F64, _F64, tuple[int, ...]]:
    """Pan and tilt broadcast to one length (n,), and their leading shape (``()`` when both are scalars)."""
    p, t = _angles("pan", pan), _angles("tilt", tilt)
    try:
        lead = np.broadcast_shapes(p.shape, t.shape)
    except ValueError as err:
        raise ArrayError(f"pan {p.shape} and tilt {t.shape} angles differ in length") from err
    return np.broadcast_to(p, lead).reshape(-1), np.broadcast_to(t, lead).reshape(-1), lead


@dataclass(frozen=True)
class PtzGeometry:
    """Where the pan-tilt unit sits on ``base_link`` and how far it may turn (SPEC §1, thesis Table 9 / 3.3.1).

    ``ptz_xyz_m`` is the origin of ``ptz_pan`` in ``base_link`` (thesis: (0.30, 0, 0.145) m). The limits are
    the thesis's desired architecture: +-90 degrees from centre on each axis, enforced by the agent.

    The joint transforms take a scalar angle (a (4, 4) result) or angles (n,) (a stack (n, 4, 4)).

    Raises:
        ConfigError: a coordinate or limit that is not finite, or limits outside -pi <= lo < hi <= pi.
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
        """Check one pan and tilt command (radians) against the limits.

        Raises:
            ConfigError: an angle that is not finite or beyond the limits (by more than 1e-9 rad).
        """
        for name, v, (lo, hi) in (
            ("pan", pan, self.pan_limits_rad),
            ("tilt", tilt, self.tilt_limits_rad),
        ):
            if not (lo - 1e-9 <= v <= hi + 1e-9):
                raise ConfigError(f"{name} {v!r} rad is outside the PTZ limits [{lo:.4f}, {hi:.4f}]")

    def pan2base(self, pan: ArrayLike) -> _F64:
        """``ptz_pan -> base_link`` (4, 4) or (n, 4, 4): the pan joint at ``pan`` radians.

        Raises:
            ArrayError: an angle that is not finite, or angles of more than one axis.
        """
        R = rotation_z(pan)
        T = np.zeros((*R.shape[:-2], 4, 4))
        T[..., :3, :3] = R
        T[..., :3, 3] = self.ptz_xyz_m
        T[..., 3, 3] = 1.0
        return T

    @staticmethod
    def tilt2pan(tilt: ArrayLike) -> _F64:
        """``ptz_tilt -> ptz_pan`` (4, 4) or (n, 4, 4): the tilt joint at ``tilt`` radians (no offset).

        Raises:
            ArrayError: an angle that is not finite, or angles of more than one axis.
        """
        R = rotation_y(tilt)
        T = np.zeros((*R.shape[:-2], 4, 4))
        T[..., :3, :3] = R
        T[..., 3, 3] = 1.0
        return T

    def sensor2base(
        self, pan: ArrayLike, tilt: ArrayLike, mount_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> _F64:
        """``sensor -> base_link`` (4, 4) or (n, 4, 4) for a sensor whose origin is ``mount_xyz_m`` in
        ``ptz_tilt``: ``T(ptz_xyz) Rz(pan) Ry(tilt) T(mount)``. With the default mount it is ``ptz_tilt ->
        base_link``.

        Raises:
            ArrayError: angles that are not finite, of more than one axis, or of two different lengths.
        """
        p, t, lead = _joint_angles(pan, tilt)
        R = _pan_tilt_rotation(p, t)
        T = np.zeros((p.size, 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = np.asarray(self.ptz_xyz_m, dtype=np.float64) + R @ np.asarray(mount_xyz_m, dtype=np.float64)
        T[:, 3, 3] = 1.0
        return T.reshape((*lead, 4, 4))

    def tilt2base(self, pan: ArrayLike, tilt: ArrayLike) -> _F64:
        """``ptz_tilt -> base_link`` (4, 4) or (n, 4, 4) for the given pan and tilt angles (radians).

        Raises:
            ArrayError: angles that are not finite, of more than one axis, or of two different lengths.
        """
        return self.sensor2base(pan, tilt)


def sensor2world(
    base2world: ArrayLike,
    pan: ArrayLike,
    tilt: ArrayLike,
    mount_xyz_m: tuple[float, float, float],
    ptz: PtzGeometry | None = None,
    *,
    check: bool = True,
) -> _F64:
    """``sensor -> world``, the whole chain ``base2world @ T(ptz_xyz) Rz(pan) Ry(tilt) T(mount)`` for a sensor
    mounted on the tilt link (it looks along +x of that link; ``mount_xyz_m`` is its origin in ``ptz_tilt``).

    ``base2world`` is one pose (4, 4) or poses (n, 4, 4); ``pan`` and ``tilt`` are radians, scalars or (n,).
    The result is (4, 4) when all are single, else (n, 4, 4). ``check=False`` skips validating ``base2world``
    (for poses the caller has checked).

    Raises:
        PoseError: (with ``check``) ``base2world`` is not a rigid transform or a stack of them.
        ArrayError: angles that are not finite, of more than one axis, or lengths that differ.
    """
    geometry = ptz if ptz is not None else PtzGeometry()
    B = check_transform(base2world, name="base2world") if check else np.asarray(base2world, dtype=np.float64)
    local = geometry.sensor2base(pan, tilt, mount_xyz_m)
    try:
        lead = np.broadcast_shapes(B.shape[:-2], local.shape[:-2])
    except ValueError as err:
        raise ArrayError(f"{B.shape[0]} base poses but {local.shape[0]} pan/tilt angles") from err
    # Always a stack, so that a single pose takes the same matrix product as a row of a batch.
    out = np.matmul(B.reshape(-1, 4, 4), local.reshape(-1, 4, 4))
    return np.ascontiguousarray(out.reshape((*lead, 4, 4)))
