"""Rotations and rigid poses: the package's one copy of its quaternion, angle and pose helpers.

Conventions: quaternions are (w, x, y, z), MuJoCo's order, and unit length unless said
otherwise; rotation matrices act on column vectors; a pose is a pair (position [m] (3,),
quaternion (4,)) that maps coordinates in a child frame to its parent frame; rotation vectors
are axis times angle [rad]; yaw is about world z.

All functions are pure (they never write to their arguments). ``quat_mul``, ``quat_conj``,
``rotvec_to_quat``, ``quat_to_rotvec`` and ``wrap_angle`` are numpy and batched over leading
axes; the others take one quaternion, matrix or pose, and those that convert between
quaternions and matrices or rotate vectors call MuJoCo's C routines (``mju_*``), so that their
results are bit-identical to MuJoCo's own frames (``xquat``, ``xmat``) and to the tasks'
recorded trajectories.
"""

from __future__ import annotations

import mujoco
import numpy as np

# --- quaternions (batched) ----------------------------------------------------------------


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions (the rotation b, then a)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate of (..., 4) quaternions (the inverse rotation, for unit quaternions)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotvec_to_quat(v: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors [rad] to (..., 4) unit quaternions."""
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 as x -> 0
    scale = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([np.cos(half), v * scale], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions to (..., 3) rotation vectors [rad], angle in [0, pi] (q and -q
    give the same vector)."""
    q = np.where(q[..., :1] < 0, -q, q)
    vec = q[..., 1:]
    s = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)
    return vec * scale


# --- angles -------------------------------------------------------------------------------


def wrap_angle(angle, period: float = 2 * np.pi):
    """``angle`` [rad] mapped to [-period/2, period/2) modulo ``period`` (2 pi: a plain angle
    difference; pi/2: the yaw of a square, equal every quarter turn). A float for a scalar, an
    array for an array."""
    out = (angle + period / 2) % period - period / 2
    return float(out) if np.ndim(out) == 0 else out


def yaw_quat(yaw: float) -> np.ndarray:
    """(4,) quaternion of a rotation by ``yaw`` [rad] about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_yaw(quat: np.ndarray) -> float:
    """Yaw [rad] of the body x axis of ``quat`` projected on the world x-y plane, in [-pi, pi]."""
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def axis_angle_quat(axis, angle: float) -> np.ndarray:
    """(4,) quaternion of a rotation by ``angle`` [rad] about ``axis`` (any length but zero)."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * axis)])


# --- matrices and vectors (one at a time, MuJoCo's routines) --------------------------------


def quat_to_mat(quat) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (``mju_quat2Mat``)."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def mat_to_quat(mat) -> np.ndarray:
    """(4,) unit quaternion of a rotation matrix, (3, 3) or flat (9,) (``mju_mat2Quat``)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=float).reshape(-1))
    return quat


def quat_rotate(quat, v) -> np.ndarray:
    """(3,) vector ``v`` rotated by ``quat`` (``mju_rotVecQuat``)."""
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(quat, dtype=float))
    return out


def quat_tilt(quat) -> float:
    """Angle [rad] between the body z axis of ``quat`` and the world z axis, in [0, pi]."""
    return float(np.arccos(np.clip(quat_to_mat(quat)[2, 2], -1.0, 1.0)))


# --- poses --------------------------------------------------------------------------------


def pose_mul(pa, qa, pb, qb) -> tuple[np.ndarray, np.ndarray]:
    """Composition (pa, qa) * (pb, qb): pose b, given in frame a, expressed in a's parent."""
    return pa + quat_to_mat(qa) @ pb, quat_mul(qa, qb)


def pose_inv(p, q) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of the pose (p, q): pose_mul(*pose_inv(p, q), p, q) is the identity."""
    return -quat_to_mat(q).T @ p, quat_conj(q)
