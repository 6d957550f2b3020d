"""The rotation and pose helpers: known rotations, round trips, agreement with MuJoCo's own
routines, and the angle wrap's edge cases."""

import mujoco
import numpy as np
import pytest

from tacbench.sim.transforms import (
    axis_angle_quat,
    mat_to_quat,
    pose_inv,
    pose_mul,
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_tilt,
    quat_to_mat,
    quat_to_rotvec,
    quat_yaw,
    rotvec_to_quat,
    wrap_angle,
    yaw_quat,
)

RNG = np.random.default_rng(0)
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def random_quats(n):
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def same_rotation(a, b, atol=1e-12):
    """Unit quaternions a and b are the same rotation (q and -q are)."""
    return min(np.abs(a - b).max(), np.abs(a + b).max()) < atol


def test_quat_mul_matches_mujoco_and_is_batched():
    a, b = random_quats(200), random_quats(200)
    batched = quat_mul(a, b)
    assert batched.shape == (200, 4)
    for qa, qb, ab in zip(a, b, batched):
        ref = np.zeros(4)
        mujoco.mju_mulQuat(ref, qa, qb)
        np.testing.assert_allclose(ab, ref, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(quat_mul(qa, qb), ab)  # one at a time: the same numbers
    # Leading axes broadcast.
    assert quat_mul(a.reshape(10, 20, 4), b[0]).shape == (10, 20, 4)


def test_quat_mul_known_products_and_conjugate():
    i, j, k = np.eye(4)[1], np.eye(4)[2], np.eye(4)[3]
    np.testing.assert_array_equal(quat_mul(i, j), k)  # Hamilton: ij = k, ji = -k
    np.testing.assert_array_equal(quat_mul(j, i), -k)
    np.testing.assert_array_equal(quat_mul(i, i), -IDENTITY)
    q = random_quats(50)
    np.testing.assert_allclose(quat_mul(q, quat_conj(q)), np.broadcast_to(IDENTITY, q.shape), atol=1e-15)
    np.testing.assert_array_equal(quat_conj(quat_conj(q)), q)
    # (ab)* = b* a*
    a, b = q[:25], q[25:]
    np.testing.assert_allclose(quat_conj(quat_mul(a, b)), quat_mul(quat_conj(b), quat_conj(a)), atol=1e-15)


def test_rotvec_round_trip_and_mujoco_agreement():
    v = RNG.uniform(-1.5, 1.5, size=(300, 3))
    q = rotvec_to_quat(v)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(quat_to_rotvec(q), v, atol=1e-12)
    for vi, qi in zip(v[:50], q[:50]):
        angle = np.linalg.norm(vi)
        ref = np.zeros(4)
        mujoco.mju_axisAngle2Quat(ref, vi / angle, angle)
        np.testing.assert_allclose(qi, ref, atol=1e-15)
        vel = np.zeros(3)
        mujoco.mju_quat2Vel(vel, qi, 1.0)  # the rotation vector per unit time
        np.testing.assert_allclose(quat_to_rotvec(qi), vel, atol=1e-12)
    # Zero rotation, tiny rotations (no division by zero), the double cover and angles near pi.
    np.testing.assert_array_equal(rotvec_to_quat(np.zeros((2, 3))), [IDENTITY, IDENTITY])
    np.testing.assert_array_equal(quat_to_rotvec(IDENTITY), np.zeros(3))
    tiny = np.array([1e-14, -2e-14, 3e-14])
    np.testing.assert_allclose(quat_to_rotvec(rotvec_to_quat(tiny)), tiny, rtol=1e-6, atol=0)
    np.testing.assert_allclose(quat_to_rotvec(-q), quat_to_rotvec(q), atol=1e-12)
    near_pi = np.array([0.0, 0.0, np.pi - 1e-9])
    np.testing.assert_allclose(quat_to_rotvec(rotvec_to_quat(near_pi)), near_pi, atol=1e-9)
    assert np.linalg.norm(quat_to_rotvec(rotvec_to_quat(np.array([0.0, 0.0, 1.5 * np.pi])))) <= np.pi + 1e-12


def test_known_rotations():
    quarter = rotvec_to_quat(np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(quarter, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-16)
    np.testing.assert_allclose(quat_rotate(quarter, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat_to_mat(quarter), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_array_equal(yaw_quat(np.pi / 2), quarter)
    half_x = axis_angle_quat([2.0, 0.0, 0.0], np.pi)  # the axis need not be unit
    np.testing.assert_allclose(quat_rotate(half_x, [0.0, 0.0, 1.0]), [0.0, 0.0, -1.0], atol=1e-15)
    assert quat_tilt(half_x) == pytest.approx(np.pi)


def test_axis_angle_matches_mujoco_bitwise():
    for _ in range(100):
        axis, angle = RNG.normal(size=3), RNG.uniform(-4.0, 4.0)
        ref = np.zeros(4)
        mujoco.mju_axisAngle2Quat(ref, axis / np.linalg.norm(axis), angle)
        np.testing.assert_array_equal(axis_angle_quat(axis, angle), ref)


def test_matrix_conversions_and_rotation_agree():
    for q in random_quats(100):
        mat = quat_to_mat(q)
        np.testing.assert_allclose(mat @ mat.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(mat) == pytest.approx(1.0)
        assert same_rotation(mat_to_quat(mat), q)
        assert same_rotation(mat_to_quat(mat.reshape(-1)), q)
        v = RNG.normal(size=3)
        np.testing.assert_allclose(quat_rotate(q, v), mat @ v, atol=1e-14)
        # Rotating v is q (0, v) q*.
        np.testing.assert_allclose(quat_mul(quat_mul(q, np.r_[0.0, v]), quat_conj(q))[1:], mat @ v, atol=1e-14)


def test_matrix_conversions_match_a_mujoco_model():
    """quat_to_mat and mat_to_quat are the conversions behind MuJoCo's own body frames."""
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body></worldbody></mujoco>")
    data = mujoco.MjData(model)
    for q in random_quats(20):
        data.qpos[3:7] = q
        mujoco.mj_kinematics(model, data)
        np.testing.assert_array_equal(quat_to_mat(data.xquat[1]).reshape(-1), data.xmat[1])
        assert same_rotation(mat_to_quat(data.xmat[1]), data.xquat[1], atol=1e-15)


def test_yaw_round_trip_and_tilt():
    down = np.array([0.0, 1.0, 0.0, 0.0])  # the gripper pointing down: tilted by pi, no yaw
    for yaw in np.linspace(-np.pi + 1e-9, np.pi - 1e-9, 37):
        assert quat_yaw(yaw_quat(yaw)) == pytest.approx(yaw, abs=1e-12)
        assert quat_yaw(quat_mul(yaw_quat(yaw), down)) == pytest.approx(yaw, abs=1e-12)
        assert quat_tilt(yaw_quat(yaw)) == pytest.approx(0.0, abs=1e-7)
    assert isinstance(quat_yaw(yaw_quat(0.3)), float)
    # The tilt is the angle of the body z axis from world z, whatever the yaw.
    tilted = quat_mul(yaw_quat(1.0), rotvec_to_quat(np.array([0.3, 0.0, 0.0])))
    assert quat_tilt(tilted) == pytest.approx(0.3, abs=1e-12)


@pytest.mark.parametrize(("angle", "period", "expected"), [
    (0.0, 2 * np.pi, 0.0),
    (np.pi, 2 * np.pi, -np.pi),  # half-open: the upper end maps to the lower one
    (-np.pi, 2 * np.pi, -np.pi),
    (3 * np.pi, 2 * np.pi, -np.pi),
    (-3 * np.pi + 0.1, 2 * np.pi, -np.pi + 0.1),
    (2 * np.pi + 0.5, 2 * np.pi, 0.5),
    (np.pi / 4, np.pi / 2, -np.pi / 4),  # a square's yaw
    (-np.pi / 4, np.pi / 2, -np.pi / 4),
    (0.9, np.pi / 2, 0.9 - np.pi / 2),
    (-100.0, 0.5, -100.0 + 200 * 0.5),
])
def test_wrap_angle_edges(angle, period, expected):
    out = wrap_angle(angle, period)
    assert isinstance(out, float)
    assert out == pytest.approx(expected, abs=1e-12)
    assert -period / 2 <= out < period / 2


def test_wrap_angle_is_batched_and_congruent():
    angles = RNG.uniform(-50.0, 50.0, size=(20, 5))
    for period in (2 * np.pi, np.pi / 2, 2 * np.pi / 12):
        out = wrap_angle(angles, period)
        assert out.shape == angles.shape
        assert np.all(out >= -period / 2) and np.all(out < period / 2)
        turns = (angles - out) / period
        np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
        # Element by element the same numbers as the scalar call.
        assert wrap_angle(float(angles[3, 2]), period) == out[3, 2]
    assert wrap_angle(1.0) == pytest.approx(1.0) and wrap_angle(7.0) == pytest.approx(7.0 - 2 * np.pi)


def test_pose_composition_and_inverse():
    for q1, q2, q3 in random_quats(60).reshape(20, 3, 4):
        p1, p2, p3 = RNG.normal(size=(3, 3))
        # A point in frame 2, mapped through frame 1.
        x = RNG.normal(size=3)
        pos, _ = pose_mul(p1, q1, p2 + quat_to_mat(q2) @ x, IDENTITY)
        np.testing.assert_allclose(pos, p1 + quat_to_mat(q1) @ (p2 + quat_to_mat(q2) @ x), atol=1e-14)
        ip, iq = pose_inv(p1, q1)
        for a, b in (pose_mul(ip, iq, p1, q1), pose_mul(p1, q1, ip, iq)):
            np.testing.assert_allclose(a, 0.0, atol=1e-14)
            assert same_rotation(b, IDENTITY)
        left = pose_mul(*pose_mul(p1, q1, p2, q2), p3, q3)
        right = pose_mul(p1, q1, *pose_mul(p2, q2, p3, q3))
        np.testing.assert_allclose(left[0], right[0], atol=1e-14)
        np.testing.assert_allclose(left[1], right[1], atol=1e-14)


def test_functions_leave_their_arguments_alone():
    q, v, p = random_quats(1)[0], RNG.normal(size=3), RNG.normal(size=3)
    saved = q.copy(), v.copy(), p.copy()
    quat_mul(q, q), quat_conj(q), quat_to_rotvec(q), rotvec_to_quat(v), quat_to_mat(q), quat_rotate(q, v)
    quat_tilt(q), quat_yaw(q), pose_mul(p, q, p, q), pose_inv(p, q), mat_to_quat(quat_to_mat(q))
    for a, b in zip((q, v, p), saved):
        np.testing.assert_array_equal(a, b)
    neg = -q  # quat_to_rotvec flips the sign of a negative-w quaternion internally
    before = neg.copy()
    quat_to_rotvec(neg)
    np.testing.assert_array_equal(neg, before)
