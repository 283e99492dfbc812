"""Unit quaternions: the two component orders, rotation matrices and back, spherical interpolation.

ROS (``geometry_msgs/Quaternion``, tf2) and scipy write a quaternion ``(x, y, z, w)``; MuJoCo (MJCF ``quat``,
``qpos`` of a free joint) writes ``(w, x, y, z)``. Every function here takes and returns the ROS order
``xyzw``; :func:`xyzw_to_wxyz` and :func:`wxyz_to_xyzw` convert at the edge where MuJoCo is spoken.

Every function is batched the same way: one quaternion ``(4,)`` or a stack ``(n, 4)`` in, the same leading
shape out (a matrix ``(3, 3)`` or ``(n, 3, 3)``). A single rotation and a batch run the same code, so row ``i``
of a batch is exactly the single result of row ``i``.

Validation follows tf2, whose buffer accepts a quaternion when its *squared* norm is within
:data:`TF2_QUATERNION_TOLERANCE` of 1 and renormalises it; one farther off, of zero norm or not finite is a
:class:`~rescuemap.errors.PoseError` (a quaternion is a rotation, so a bad one is a bad pose). ``check=False``
skips it for callers that validated already (the tf buffer, on its hot lookup path).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rescuemap.checks import check_array
from rescuemap.errors import ArrayError, PoseError

__all__ = [
    "ROTATION_TOLERANCE",
    "TF2_QUATERNION_TOLERANCE",
    "check_quaternions",
    "check_rotations",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "slerp",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
]

#: tf2's bound on ``|q.q - 1|`` (``QUATERNION_NORMALIZATION_TOLERANCE = 10e-3`` in tf2's buffer_core.cpp).
TF2_QUATERNION_TOLERANCE = 10e-3
#: Largest tolerated deviation of R^T R from the identity before a matrix is refused as not a rotation.
ROTATION_TOLERANCE = 1e-6
_F64 = NDArray[np.float64]


def _stack(name: str, value: ArrayLike, tail: tuple[int, ...]) -> tuple[_F64, tuple[int, ...]]:
    """``value`` as a float64 stack (n, *tail) and its leading shape (``()`` for one item, ``(n,)`` for a stack);
    raises PoseError for any other shape, a non-numeric or non-finite value."""
    a = np.asarray(value)
    if a.ndim not in (len(tail), len(tail) + 1) or a.shape[a.ndim - len(tail) :] != tail:
        dims = ", ".join(map(str, tail))
        one = f"({dims},)" if len(tail) == 1 else f"({dims})"
        raise PoseError(f"{name} must have shape {one} or (n, {dims}), got {a.shape}")
    try:
        stack = check_array(name, a.reshape((-1, *tail)), (None, *tail))
    except ArrayError as err:
        raise PoseError(str(err)) from err
    return stack, a.shape[: a.ndim - len(tail)]


def _where(lead: tuple[int, ...], i: int) -> str:
    return f"[{i}]" if lead else ""


def check_quaternions(
    q_xyzw: ArrayLike, *, tolerance: float = TF2_QUATERNION_TOLERANCE, name: str = "quaternion"
) -> _F64:
    """Unit quaternions (4,) or (n, 4), order (x, y, z, w): ``q_xyzw`` renormalised, as tf2 accepts them.

    Raises:
        PoseError: a shape other than (4,) or (n, 4), a value that is not finite, or a squared norm
            ``q.q`` not within ``tolerance`` of 1 (zero included); the message names ``name``, the row and
            the quaternion.
    """
    q, lead = _stack(name, q_xyzw, (4,))
    n2 = np.einsum("ij,ij->i", q, q)
    bad = ~(np.abs(n2 - 1.0) < tolerance)
    if bad.any():
        i = int(np.argmax(bad))
        raise PoseError(f"{name}{_where(lead, i)} squared norm {n2[i]:.6g} is not 1 within {tolerance} "
                        f"(x, y, z, w = {q[i].tolist()})")  # fmt: skip
    return np.asarray(q / np.sqrt(n2)[:, None], dtype=np.float64).reshape((*lead, 4))


def check_rotations(R: ArrayLike, *, name: str = "rotation") -> _F64:
    """``R`` as float64 rotation matrices (3, 3) or (n, 3, 3), each orthonormal with determinant +1.

    Raises:
        PoseError: another shape, a value that is not finite, or a matrix with ``|R^T R - I|`` above
            :data:`ROTATION_TOLERANCE` or a determinant <= 0; the message names ``name`` and the row.
    """
    M, lead = _stack(name, R, (3, 3))
    err = np.max(np.abs(np.matmul(M.transpose(0, 2, 1), M) - np.eye(3)), axis=(1, 2), initial=0.0)
    bad = ~(err <= ROTATION_TOLERANCE) | ~(np.linalg.det(M) > 0)
    if bad.any():
        i = int(np.argmax(bad))
        raise PoseError(f"{name}{_where(lead, i)} is not orthonormal with det +1 (|R^T R - I| = {err[i]:.3g})")
    return M.reshape((*lead, 3, 3))


def xyzw_to_wxyz(q_xyzw: ArrayLike) -> _F64:
    """The same quaternions (..., 4) in MuJoCo's order (w, x, y, z); no other change.

    Raises:
        ArrayError: the last axis does not hold 4 components.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ArrayError(f"quaternions must have 4 components on the last axis, got shape {q.shape}")
    return np.ascontiguousarray(q[..., [3, 0, 1, 2]])


def wxyz_to_xyzw(q_wxyz: ArrayLike) -> _F64:
    """The same quaternions (..., 4) in ROS order (x, y, z, w); no other change.

    Raises:
        ArrayError: the last axis does not hold 4 components.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ArrayError(f"quaternions must have 4 components on the last axis, got shape {q.shape}")
    return np.ascontiguousarray(q[..., [1, 2, 3, 0]])


def quaternion_to_matrix(q_xyzw: ArrayLike, *, tolerance: float = TF2_QUATERNION_TOLERANCE, check: bool = True) -> _F64:
    """Rotation matrices (3, 3) or (n, 3, 3) of quaternions (4,) or (n, 4) in ROS order (x, y, z, w).

    With ``check`` the quaternions are validated and renormalised (:func:`check_quaternions`); without, they
    are taken as unit quaternions as given.

    Raises:
        PoseError: (with ``check``) a quaternion of another shape, not finite, or off unit norm by
            ``tolerance`` or more in the square.
    """
    if check:
        q = check_quaternions(q_xyzw, tolerance=tolerance)
    else:
        q = np.asarray(q_xyzw, dtype=np.float64)
    lead = q.shape[:-1]
    q = q.reshape(-1, 4)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R.reshape((*lead, 3, 3))


def matrix_to_quaternion(R: ArrayLike, *, check: bool = True) -> _F64:
    """Unit quaternions (4,) or (n, 4), ROS order (x, y, z, w) with w >= 0, of rotations (3, 3) or (n, 3, 3).

    Shepperd's method: each quaternion is computed from the largest of its four components (found from the
    trace and the diagonal), so it stays accurate near a half turn.

    Raises:
        PoseError: (with ``check``) a matrix of another shape, not finite, or not a rotation
            (:func:`check_rotations`).
    """
    if check:
        M = check_rotations(R)
    else:
        M = np.asarray(R, dtype=np.float64)
    lead = M.shape[:-2]
    M = M.reshape(-1, 3, 3)
    m00, m11, m22 = M[:, 0, 0], M[:, 1, 1], M[:, 2, 2]
    trace = m00 + m11 + m22
    pick = np.argmax(np.stack([trace, m00, m11, m22], axis=1), axis=1)
    q = np.empty((M.shape[0], 4))
    # One candidate per largest component; the others' rows divide by a clamped s and are thrown away.
    s = np.sqrt(np.maximum(1.0 + trace, 0.0)) * 2.0
    sw = np.where(s > 0, s, 1.0)
    qw = np.stack([(M[:, 2, 1] - M[:, 1, 2]) / sw, (M[:, 0, 2] - M[:, 2, 0]) / sw,
                   (M[:, 1, 0] - M[:, 0, 1]) / sw, 0.25 * s], axis=1)  # fmt: skip
    s = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 0.0)) * 2.0
    sx = np.where(s > 0, s, 1.0)
    qx = np.stack([0.25 * s, (M[:, 0, 1] + M[:, 1, 0]) / sx, (M[:, 0, 2] + M[:, 2, 0]) / sx,
                   (M[:, 2, 1] - M[:, 1, 2]) / sx], axis=1)  # fmt: skip
    s = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 0.0)) * 2.0
    sy = np.where(s > 0, s, 1.0)
    qy = np.stack([(M[:, 0, 1] + M[:, 1, 0]) / sy, 0.25 * s, (M[:, 1, 2] + M[:, 2, 1]) / sy,
                   (M[:, 0, 2] - M[:, 2, 0]) / sy], axis=1)  # fmt: skip
    s = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 0.0)) * 2.0
    sz = np.where(s > 0, s, 1.0)
    qz = np.stack([(M[:, 0, 2] + M[:, 2, 0]) / sz, (M[:, 1, 2] + M[:, 2, 1]) / sz, 0.25 * s,
                   (M[:, 1, 0] - M[:, 0, 1]) / sz], axis=1)  # fmt: skip
    for k, cand in enumerate((qw, qx, qy, qz)):
        sel = pick == k
        q[sel] = cand[sel]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q.reshape((*lead, 4))


def slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike, *, check: bool = True) -> _F64:
    """Spherical interpolation from unit quaternions ``q0`` to ``q1`` ((4,) or (n, 4), xyzw) at fractions
    ``t`` (scalar or (n,), in [0, 1]); returns (4,) or (n, 4), broadcast over the three.

    Takes the shorter arc (``q1`` is flipped when ``q0.q1 < 0``), as tf2's ``slerp`` does; exact at t = 0; for
    nearly equal rotations it falls back to normalised linear interpolation.

    Raises:
        PoseError: (with ``check``) a quaternion that :func:`check_quaternions` refuses.
        ArrayError: (with ``check``) fractions that are not finite or outside [0, 1], or leading shapes that
            do not broadcast.
    """
    if check:
        a0, b0 = check_quaternions(q0, name="q0"), check_quaternions(q1, name="q1")
        f0 = np.asarray(t, dtype=np.float64)
        if f0.ndim > 1 or not np.all((f0 >= 0.0) & (f0 <= 1.0)):
            raise ArrayError(f"slerp fractions t must be a scalar or (n,) within [0, 1], got {f0.tolist()}")
    else:
        a0, b0, f0 = (np.asarray(v, dtype=np.float64) for v in (q0, q1, t))
    try:
        lead = np.broadcast_shapes(a0.shape[:-1], b0.shape[:-1], f0.shape)
    except ValueError as err:
        raise ArrayError(f"slerp: q0 {a0.shape}, q1 {b0.shape} and t {f0.shape} do not broadcast") from err
    a = np.broadcast_to(a0, (*lead, 4)).reshape(-1, 4)
    b = np.broadcast_to(b0, (*lead, 4)).reshape(-1, 4).copy()
    f = np.broadcast_to(f0, lead).reshape(-1, 1)
    dot = np.sum(a * b, axis=1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    near = dot > 1.0 - 1e-12
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.where(near, 1.0, np.sin(theta))
    w0 = np.where(near, 1.0 - f, np.sin((1.0 - f) * theta) / sin_t)
    w1 = np.where(near, f, np.sin(f * theta) / sin_t)
    out = w0 * a + w1 * b
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    out[f[:, 0] == 0.0] = a[f[:, 0] == 0.0]
    return np.asarray(out, dtype=np.float64).reshape((*lead, 4))
