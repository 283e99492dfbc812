import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ArrayError, BagError
from rescuemap.geometry.frames import rotation_x, rotation_y, rotation_z
from rescuemap.geometry.quaternions import matrix_to_quaternion, quaternion_to_matrix, slerp
from rescuemap.io.bags.tf import TF2_QUATERNION_TOLERANCE, TfBuffer

S = 1_000_000_000  # ns per second


def qz(angle: float) -> list[float]:
    return [0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)]


def chain() -> TfBuffer:
    """world -> base_link (dynamic, moving along x and turning about z) -> sensor (static, 0.5 m ahead)."""
    tf = TfBuffer()
    tf.add("world", "base_link", [10 * S, 20 * S], [[0, 0, 0], [2, 0, 0]], [qz(0.0), qz(math.pi / 2)], static=False)
    tf.add("base_link", "sensor", [0], [[0.5, 0, 0]], [[0, 0, 0, 1]], static=True)
    return tf


def test_slerp_halfway_between_0_and_90_degrees_is_45() -> None:
    q = slerp([qz(0.0)], [qz(math.pi / 2)], [0.5])
    np.testing.assert_allclose(q[0], qz(math.pi / 4), atol=1e-15)


def test_slerp_takes_the_short_way_and_is_exact_at_the_ends() -> None:
    a, b = np.array([qz(0.1)]), -np.array([qz(0.3)])  # b is the same rotation as qz(0.3), other sign
    np.testing.assert_array_equal(slerp(a, b, [0.0]), a)
    np.testing.assert_allclose(quaternion_to_matrix(slerp(a, b, [0.5])), [rotation_z(0.2)], atol=1e-15)


def test_lookup_interpolates_translation_linearly_and_rotation_by_slerp() -> None:
    T, ok = chain().lookup("world", "sensor", [15 * S])
    assert ok.all()
    # base at x = 1, turned 45 degrees; the sensor 0.5 m ahead of it along the turned x axis.
    c = math.cos(math.pi / 4)
    np.testing.assert_allclose(T[0, :3, 3], [1 + 0.5 * c, 0.5 * c, 0], atol=1e-12)
    np.testing.assert_allclose(T[0, :3, :3], rotation_z(math.pi / 4), atol=1e-12)


def test_lookup_is_exact_at_a_sample_and_refuses_to_extrapolate() -> None:
    T, ok = chain().lookup("world", "sensor", [10 * S, 20 * S, 10 * S - 1, 20 * S + 1])
    assert ok.tolist() == [True, True, False, False]
    np.testing.assert_allclose(T[1, :3, 3], [2, 0.5, 0], atol=1e-12)


def test_lookup_the_other_way_gives_the_inverse() -> None:
    tf = chain()
    stamps = np.array([12 * S, 17 * S])
    a, _ = tf.lookup("world", "sensor", stamps)
    b, _ = tf.lookup("sensor", "world", stamps)
    np.testing.assert_allclose(a @ b, np.broadcast_to(np.eye(4), (2, 4, 4)), atol=1e-12)


def test_lookup_between_siblings_goes_through_their_common_parent() -> None:
    tf = TfBuffer()
    tf.add("base", "a", [0], [[1, 0, 0]], [[0, 0, 0, 1]], static=True)
    tf.add("base", "b", [0], [[0, 2, 0]], [qz(math.pi / 2)], static=True)
    T, ok = tf.lookup("b", "a", [5 * S])
    # The origin of a, (1, 0, 0) in base, is at (x, y) = (-2, -1) seen from b (turned +90 degrees).
    np.testing.assert_allclose(T[0, :3, 3], [-2, -1, 0], atol=1e-12)
    assert ok.all()


def test_a_dynamic_link_with_one_sample_holds_only_at_its_stamp() -> None:
    tf = TfBuffer()
    tf.add("world", "base_link", [5 * S], [[1, 2, 3]], [[0, 0, 0, 1]], static=False)
    _, ok = tf.lookup("world", "base_link", [5 * S, 5 * S + 1])
    assert ok.tolist() == [True, False]


def test_leading_slashes_are_stripped_as_tf2_does() -> None:
    tf = TfBuffer()
    tf.add("/world", "/base_link", [0], [[1, 0, 0]], [[0, 0, 0, 1]], static=True)
    assert tf.frames == ["base_link", "world"]
    T, _ = tf.lookup("world", "/base_link", [0])
    assert T[0, 0, 3] == 1.0


def test_quaternions_within_tf2_tolerance_are_renormalised_beyond_refused() -> None:
    tf = TfBuffer()
    s = math.sqrt(1 + 0.9 * TF2_QUATERNION_TOLERANCE)  # squared norm off by 0.9 x tolerance: accepted
    big = math.sqrt(1 + 1.1 * TF2_QUATERNION_TOLERANCE)  # 1.1 x: refused
    q = [[0.0, 0.0, 0.0, s], [0.0, 0.0, 0.0, big], [0.0, 0.0, 0.0, 0.0]]
    got = tf.add("world", "base_link", [1, 2, 3], np.zeros((3, 3)), q, static=False)
    assert got == 1
    assert tf.rejected["denormalized_quaternion"] == 2
    assert tf.renormalized == 1
    T, _ = tf.lookup("world", "base_link", [1])
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-15)


def test_nan_and_self_transforms_are_refused_and_counted() -> None:
    tf = TfBuffer()
    xyz = [[np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]]
    assert tf.add("world", "base_link", [1, 2], xyz, [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, np.inf, 1.0]], static=False) == 0
    assert tf.add("a", "a", [1], [[0, 0, 0]], [[0, 0, 0, 1]], static=True) == 0
    assert tf.add("", "a", [1], [[0, 0, 0]], [[0, 0, 0, 1]], static=True) == 0
    assert dict(tf.rejected) == {"nan": 2, "self_transform": 1, "empty_frame_id": 1, "denormalized_quaternion": 0}


def test_repeated_stamps_keep_the_first_sample() -> None:
    tf = TfBuffer()
    tf.add("world", "base_link", [1, 2], [[0, 0, 0], [1, 0, 0]], [[0, 0, 0, 1]] * 2, static=False)
    tf.add("world", "base_link", [2], [[9, 0, 0]], [[0, 0, 0, 1]], static=False)
    T, _ = tf.lookup("world", "base_link", [2])
    assert T[0, 0, 3] == 1.0
    assert tf.repeated == 1


def test_samples_out_of_order_are_sorted() -> None:
    tf = TfBuffer()
    tf.add("world", "base_link", [3 * S, 1 * S], [[2, 0, 0], [0, 0, 0]], [[0, 0, 0, 1]] * 2, static=False)
    T, ok = tf.lookup("world", "base_link", [2 * S])
    assert ok.all() and T[0, 0, 3] == pytest.approx(1.0)


def test_missing_frame_is_named_with_the_frames_present() -> None:
    with pytest.raises(BagError, match=r"frame 'ir' \(the sensor frame\) is not in the tf tree .*base_link, sensor, "
                       r"world"):  # fmt: skip
        chain().lookup("world", "ir", [15 * S])


def test_frames_in_different_trees_are_not_connected() -> None:
    tf = chain()
    tf.add("odom", "other", [0], [[0, 0, 0]], [[0, 0, 0, 1]], static=True)
    with pytest.raises(BagError, match=r"different tf trees \(roots 'odom' and 'world'\)"):
        tf.lookup("world", "other", [15 * S])
    assert tf.roots() == ["odom", "world"]


def test_two_parents_or_static_and_dynamic_are_errors() -> None:
    tf = chain()
    tf.add("odom", "base_link", [0], [[0, 0, 0]], [[0, 0, 0, 1]], static=False)
    with pytest.raises(BagError, match="frame 'base_link' has more than one parent in the tf tree: odom, world"):
        tf.lookup("world", "sensor", [0])
    tf = chain()
    tf.add("base_link", "sensor", [15 * S], [[0.5, 0, 0]], [[0, 0, 0, 1]], static=False)
    with pytest.raises(BagError, match="frame 'sensor' is published both on /tf and /tf_static"):
        tf.lookup("world", "sensor", [0])


def test_a_loop_is_reported() -> None:
    tf = TfBuffer()
    tf.add("a", "b", [0], [[0, 0, 0]], [[0, 0, 0, 1]], static=True)
    tf.add("b", "a", [0], [[0, 0, 0]], [[0, 0, 0, 1]], static=True)
    with pytest.raises(BagError, match="loop"):
        tf.root_of("a")


@settings(max_examples=60, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi))
def test_matrix_quaternion_round_trip(a: float, b: float, c: float) -> None:
    R = rotation_z(a) @ rotation_y(b) @ rotation_x(c)
    q = matrix_to_quaternion(R[None])
    assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[0, 3] >= 0
    np.testing.assert_allclose(quaternion_to_matrix(q)[0], R, atol=1e-12)


def test_quaternion_of_a_half_turn_is_accurate() -> None:
    for R in (rotation_x(math.pi), rotation_y(math.pi), rotation_z(math.pi)):
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(R[None]))[0], R, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 1),
    st.lists(st.floats(-5, 5), min_size=6, max_size=6),
)  # fmt: skip
def test_interpolated_transforms_are_rigid_and_between_their_samples(
    a: float, b: float, f: float, xyz: list[float]
) -> None:
    tf = TfBuffer()
    q0 = matrix_to_quaternion((rotation_z(a) @ rotation_x(b))[None])[0]
    q1 = matrix_to_quaternion((rotation_y(b) @ rotation_z(-a))[None])[0]
    tf.add("w", "c", [0, 10**9], [xyz[:3], xyz[3:]], [q0, q1], static=False)
    T, ok = tf.lookup("w", "c", [round(f * 10**9)])
    assert ok.all()
    R = T[0, :3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    t = round(f * 10**9) / 10**9
    np.testing.assert_allclose(T[0, :3, 3], (1 - t) * np.array(xyz[:3]) + t * np.array(xyz[3:]), atol=1e-12)
    # The rotation angle to the first sample grows with t: slerp moves at constant speed along the arc.
    full = np.arccos(np.clip(abs(np.dot(q0, q1)), -1, 1)) * 2
    got = np.arccos(np.clip((np.trace(quaternion_to_matrix(q0[None])[0].T @ R) - 1) / 2, -1, 1))
    assert got == pytest.approx(t * full, abs=1e-6)


def test_samples_of_other_shapes_or_lengths_are_array_errors() -> None:
    tf = TfBuffer()
    with pytest.raises(ArrayError, match="transform world -> base_link: 2 stamps, 1 translations, 1 rotations"):
        tf.add("world", "base_link", [1, 2], [[0, 0, 0]], [[0, 0, 0, 1]], static=False)
    with pytest.raises(ArrayError, match=r"translations must have shape \(n, 3\), got \(1, 2\)"):
        tf.add("world", "base_link", [1], [0, 0], [0, 0, 0, 1], static=False)
    # One sample may come as vectors.
    assert tf.add("world", "base_link", [1], [1, 2, 3], [0, 0, 0, 1], static=True) == 1
