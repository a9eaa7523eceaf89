"""Rotations and poses: quaternions (x, y, z, w), roll-pitch-yaw, 4x4 transforms, pose errors.

One copy, used by the robot descriptions, the arm and the IK. ``log3`` is a numba function so
the IK kernel can call it; the matrix-to-quaternion rule is compiled once and serves one pose
(targets.csv's errors) and the batched rotation errors of the envs' ``info`` alike; everything
else is plain numpy.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def _quat_of(m: np.ndarray, q: np.ndarray) -> None:
    """Unit quaternion (x, y, z, w) of the rotation ``m`` (3, 3) into ``q`` (4,), w >= 0: the
    branch on the trace, else on the largest diagonal element; the norm's four squares summed
    in order (no BLAS, so no CPU-dependent summation order)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[0], q[1], q[2], q[3] = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q[0], q[1], q[2], q[3] = s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q[0], q[1], q[2], q[3] = (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q[0], q[1], q[2], q[3] = (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[3] / norm < 0.0 else 1.0
    for k in range(4):
        q[k] = sign * (q[k] / norm)


def matrix_to_quat_xyzw(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (3, 3), sign chosen so that w >= 0 (the
    compiled rule the envs' batched errors use, so one pose and a batch agree to the bit)."""
    q = np.empty(4)
    _quat_of(np.ascontiguousarray(r, dtype=np.float64), q)
    return q


@njit(cache=True, fastmath=False)
def matrices_to_quats_xyzw(r: np.ndarray) -> np.ndarray:
    """:func:`matrix_to_quat_xyzw` of every rotation of ``r`` (n, 3, 3): (n, 4), compiled."""
    out = np.empty((r.shape[0], 4))
    for b in range(r.shape[0]):
        _quat_of(r[b], out[b])
    return out


@njit(cache=True, fastmath=False)
def rotation_errors_deg(r: np.ndarray, target_quat_xyzw: np.ndarray) -> np.ndarray:
    """(n,) angle of the rotation between each ``r`` (n, 3, 3) and its target quaternion
    (n, 4) [deg], 2 acos |<q_a, q_b>| as :func:`dreach.loop.metrics.ee_errors` computes it one
    pose at a time, compiled (within ~1e-6 deg of it: the products are summed in another order,
    and near 0 deg acos turns 1e-16 into 1e-6 deg; a NaN target, an orientation-free goal,
    gives 0 as there)."""
    out = np.empty(r.shape[0])
    qa = np.empty(4)
    for b in range(r.shape[0]):
        _quat_of(r[b], qa)
        qb = target_quat_xyzw[b]
        nb = np.sqrt(qb[0] * qb[0] + qb[1] * qb[1] + qb[2] * qb[2] + qb[3] * qb[3])
        dot = abs(qa[0] * (qb[0] / nb) + qa[1] * (qb[1] / nb) + qa[2] * (qb[2] / nb)
                  + qa[3] * (qb[3] / nb))
        out[b] = np.degrees(2.0 * np.arccos(dot if dot < 1.0 else 1.0))
    return out


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (x, y, z, w) (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (fixed-axis roll, pitch, yaw; rad), as URDF ``rpy``."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))  # fmt: skip
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def pose_to_matrix(pos_m: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a position and a quaternion (x, y, z, w)."""
    out = np.eye(4)
    out[:3, :3] = quat_xyzw_to_matrix(quat_xyzw)
    out[:3, 3] = pos_m
    return out


def xyz_rpy_to_matrix(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """4x4 transform of a URDF ``<origin xyz rpy>``."""
    out = np.eye(4)
    out[:3, :3] = rpy_to_matrix(*rpy)
    out[:3, 3] = xyz
    return out


def axis_angle_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle_rad`` about ``axis`` (normalised here; Rodrigues)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def axis_angle_matrices(unit_axis: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) about one unit axis by angles (...) [rad] (Rodrigues, batched; the
    axis is taken as given, as a robot description stores it)."""
    a = np.asarray(unit_axis, dtype=float)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    s, c = np.sin(angles_rad)[..., None, None], np.cos(angles_rad)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


@njit(cache=True, fastmath=False)
def log3(r: np.ndarray, out: np.ndarray) -> float:
    """Rotation vector of ``r`` (3, 3) into ``out`` (3,); returns its angle (rad)."""
    cos_t = 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)
    cos_t = min(1.0, max(-1.0, cos_t))
    theta = np.arccos(cos_t)
    vx, vy, vz = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    if theta < 1e-7:
        out[0], out[1], out[2] = 0.5 * vx, 0.5 * vy, 0.5 * vz
        return np.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    if np.pi - theta > 1e-4:
        k = theta / (2.0 * np.sin(theta))
        out[0], out[1], out[2] = k * vx, k * vy, k * vz
        return theta
    # near pi: axis from the diagonal of (R + I) / 2 = a a^T, sign from the skew part
    for i in range(3):
        out[i] = np.sqrt(max(0.0, 0.5 * (r[i, i] + 1.0)))
    if out[0] >= out[1] and out[0] >= out[2]:
        out[1] = np.copysign(out[1], r[0, 1] + r[1, 0])
        out[2] = np.copysign(out[2], r[0, 2] + r[2, 0])
        s = vx
    elif out[1] >= out[2]:
        out[0] = np.copysign(out[0], r[0, 1] + r[1, 0])
        out[2] = np.copysign(out[2], r[1, 2] + r[2, 1])
        s = vy
    else:
        out[0] = np.copysign(out[0], r[0, 2] + r[2, 0])
        out[1] = np.copysign(out[1], r[1, 2] + r[2, 1])
        s = vz
    norm = np.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    sign = -1.0 if s < 0.0 else 1.0
    for i in range(3):
        out[i] *= sign * theta / norm
    return theta


def pose_errors(t_a: np.ndarray, t_b: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation angle between two 4x4 poses (rad)."""
    w = np.empty(3)
    rot_err = log3(np.ascontiguousarray(t_a[:3, :3] @ t_b[:3, :3].T), w)  # numpy @, not numba
    return float(np.linalg.norm(t_a[:3, 3] - t_b[:3, 3])), float(rot_err)
