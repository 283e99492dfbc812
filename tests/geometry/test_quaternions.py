"""Quaternions: both component orders, to and from matrices, slerp; checked against scipy's Rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from rescuemap.errors import ArrayError, PoseError
from rescuemap.geometry.frames import rotation_x, rotation_y, rotation_z
from rescuemap.geometry.quaternions import (
    TF2_QUATERNION_TOLERANCE,
    check_quaternions,
    check_rotations,
    matrix_to_quaternion,
    quaternion_to_matrix,
    slerp,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)

RNG = np.random.default_rng(7)
#: Random rotations, and the awkward ones: identity, half turns about each axis and about a diagonal.
ROTATIONS = np.concatenate(
    [
        Rotation.random(200, random_state=7).as_matrix(),
        np.stack([np.eye(3), rotation_x(math.pi), rotation_y(math.pi), rotation_z(math.pi)]),
        Rotation.from_rotvec([[math.pi / math.sqrt(3)] * 3, [0.0, -math.pi, 0.0]]).as_matrix(),
    ]
)


def _same_rotation(q: np.ndarray, r: np.ndarray) -> None:
    """Quaternions (n, 4) equal up to the sign every quaternion shares with its negation."""
    sign = np.where(np.sum(q * r, axis=1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(q, sign * r, atol=1e-12)


def test_matrix_to_quaternion_is_scipys_with_w_positive() -> None:
    q = matrix_to_quaternion(ROTATIONS)
    _same_rotation(q, Rotation.from_matrix(ROTATIONS).as_quat())  # scipy's order is (x, y, z, w) too
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)


def test_quaternion_to_matrix_is_scipys_both_ways_round() -> None:
    q = Rotation.random(200, random_state=3).as_quat()
    np.testing.assert_allclose(quaternion_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(ROTATIONS)), ROTATIONS, atol=1e-14)


def test_mujoco_order_round_trip_against_scipys_scalar_first() -> None:
    q = matrix_to_quaternion(ROTATIONS)
    wxyz = xyzw_to_wxyz(q)
    np.testing.assert_array_equal(wxyz[:, 0], q[:, 3])
    _same_rotation(wxyz, Rotation.from_matrix(ROTATIONS).as_quat(scalar_first=True))
    np.testing.assert_array_equal(wxyz_to_xyzw(wxyz), q)
    # A single quaternion as well as a stack.
    assert xyzw_to_wxyz([0.0, 0.0, 0.6, 0.8]).tolist() == [0.8, 0.0, 0.0, 0.6]
    with pytest.raises(ArrayError, match="4 components on the last axis"):
        xyzw_to_wxyz([1.0, 0.0, 0.0])


def test_a_known_quaternion_and_a_half_turn() -> None:
    s = math.sqrt(0.5)
    np.testing.assert_allclose(matrix_to_quaternion(rotation_z(math.pi / 2)), [0, 0, s, s], atol=1e-16)
    np.testing.assert_allclose(quaternion_to_matrix([0, 0, s, s]) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    # Near a half turn w is about 0: Shepperd's method takes x, y or z, so the result is exact.
    for R in (rotation_x(math.pi), rotation_y(math.pi), rotation_z(math.pi)):
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(R)), R, atol=1e-15)


def test_one_and_a_batch_are_the_same_code() -> None:
    q = matrix_to_quaternion(ROTATIONS)
    assert matrix_to_quaternion(ROTATIONS[5]).shape == (4,)
    np.testing.assert_array_equal(np.stack([matrix_to_quaternion(R) for R in ROTATIONS]), q)
    np.testing.assert_array_equal(np.stack([quaternion_to_matrix(r) for r in q]), quaternion_to_matrix(q))
    t = RNG.uniform(0, 1, len(q))
    batch = slerp(q, q[::-1], t)
    np.testing.assert_array_equal(np.stack([slerp(a, b, f) for a, b, f in zip(q, q[::-1], t, strict=True)]), batch)


@settings(max_examples=60, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(0, 1))
def test_slerp_is_scipys(a: float, b: float, c: float, t: float) -> None:
    key = Rotation.from_euler("zyx", [[a, b, c], [c, -a, b]])
    want = Slerp([0.0, 1.0], key)([t]).as_quat()
    _same_rotation(slerp(key.as_quat()[0], key.as_quat()[1], t)[None], want)


def test_slerp_halfway_and_the_short_way_and_exact_ends() -> None:
    def qz(a: float) -> list[float]:
        return [0.0, 0.0, math.sin(a / 2), math.cos(a / 2)]

    np.testing.assert_allclose(slerp(qz(0.0), qz(math.pi / 2), 0.5), qz(math.pi / 4), atol=1e-15)
    a, b = np.array([qz(0.1)]), -np.array([qz(0.3)])  # b is qz(0.3) with the other sign
    np.testing.assert_allclose(quaternion_to_matrix(slerp(a, b, [0.5])), [rotation_z(0.2)], atol=1e-15)
    np.testing.assert_array_equal(slerp(a, b, [0.0]), a)


def test_quaternions_are_checked_as_tf2_does() -> None:
    s = math.sqrt(1 + 0.9 * TF2_QUATERNION_TOLERANCE)
    np.testing.assert_allclose(check_quaternions([0, 0, 0, s]), [0, 0, 0, 1], atol=1e-15)  # renormalised
    big = math.sqrt(1 + 1.1 * TF2_QUATERNION_TOLERANCE)
    with pytest.raises(PoseError, match=r"quaternion\[1\] squared norm 1.011 is not 1 within 0.01"):
        check_quaternions([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, big]])
    with pytest.raises(PoseError, match="squared norm 0 is not 1"):
        quaternion_to_matrix([0, 0, 0, 0])
    with pytest.raises(PoseError, match="quaternion must be finite"):
        quaternion_to_matrix([0, 0, math.inf, 1])
    with pytest.raises(PoseError, match=r"quaternion must have shape \(4,\) or \(n, 4\), got \(3,\)"):
        quaternion_to_matrix([0, 0, 1])


def test_rotations_are_checked() -> None:
    check_rotations(ROTATIONS)
    with pytest.raises(PoseError, match=r"rotation\[1\] is not orthonormal with det \+1"):
        matrix_to_quaternion(np.stack([np.eye(3), 2 * np.eye(3)]))
    with pytest.raises(PoseError, match="not orthonormal with det"):
        matrix_to_quaternion(np.diag([1.0, 1.0, -1.0]))  # a reflection
    with pytest.raises(PoseError, match=r"rotation must have shape \(3, 3\) or \(n, 3, 3\)"):
        matrix_to_quaternion(np.eye(4))


def test_slerp_checks_its_fractions_and_shapes() -> None:
    q = [0.0, 0.0, 0.0, 1.0]
    with pytest.raises(ArrayError, match=r"fractions t must be a scalar or \(n,\) within \[0, 1\]"):
        slerp(q, q, 1.5)
    with pytest.raises(ArrayError, match="do not broadcast"):
        slerp([q, q], [q, q, q], 0.5)
    with pytest.raises(PoseError, match="q1 squared norm 4"):
        slerp(q, [0.0, 0.0, 0.0, 2.0], 0.5)
