"""An IK goal's frames as the caller gives them (a position, a position and a quaternion, or a 4x4
transform): checked to be finite and rigid, each problem a one-line GoalError naming the value."""

from __future__ import annotations

import numpy as np
from numba import njit

from ...exceptions import GoalError
from ...geometry import pose_to_matrix

NUMBA_FLAGS = {"cache": True, "fastmath": False}  # the goal checks (they call no other compiled code)
ROT_ORTHO_TOL = 1e-6  # a 4x4 goal's rotation must be orthonormal to this
QUAT_MIN_NORM = 1e-9  # a quaternion shorter than this has no direction (normalised otherwise)
_FRAME_FORMS = "a position (3,) in m, (pos_m (3,), quat_xyzw (4,)) or a 4x4 transform"


@njit(**NUMBA_FLAGS)
def _all_finite(flat) -> bool:
    for v in flat:
        if not np.isfinite(v):
            return False
    return True


@njit(**NUMBA_FLAGS)
def _is_rigid(t, tol) -> bool:
    """A 4x4 with last row (0, 0, 0, 1) and a rotation orthonormal to ``tol`` with det > 0 (numba:
    numpy's small-array calls took longer than the solve itself)."""
    if t[3, 0] != 0.0 or t[3, 1] != 0.0 or t[3, 2] != 0.0 or t[3, 3] != 1.0:
        return False
    for i in range(3):
        for j in range(3):
            d = t[i, 0] * t[j, 0] + t[i, 1] * t[j, 1] + t[i, 2] * t[j, 2] - (1.0 if i == j else 0.0)
            if abs(d) > tol:
                return False
    det = (t[0, 0] * (t[1, 1] * t[2, 2] - t[1, 2] * t[2, 1])
           - t[0, 1] * (t[1, 0] * t[2, 2] - t[1, 2] * t[2, 0])
           + t[0, 2] * (t[1, 0] * t[2, 1] - t[1, 1] * t[2, 0]))  # fmt: skip
    return det > 0.0


def finite_array(value, name: str, what: str) -> np.ndarray:
    """``value`` as a float array; GoalError naming ``name`` if it is not numbers or not finite."""
    try:
        a = np.ascontiguousarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GoalError(f"{name}: {what} must be numbers, got {type(value).__name__}") from None
    if not _all_finite(a.reshape(-1)):
        raise GoalError(f"{name}: {what} holds NaN or inf; allowed: finite numbers")
    return a


def _quat_matrix(quat, name: str) -> np.ndarray:
    q = finite_array(quat, name, "quat_xyzw")
    if q.shape != (4,):
        raise GoalError(f"{name}: quat_xyzw has shape {q.shape}; allowed: 4 numbers (x, y, z, w)")
    if not np.linalg.norm(q) > QUAT_MIN_NORM:
        raise GoalError(f"{name}: quat_xyzw is zero; allowed: a nonzero quaternion (normalised here)")
    return pose_to_matrix(np.zeros(3), q)[:3, :3]


def parse_frame(value, name: str) -> tuple[np.ndarray, bool]:
    """(4x4 transform, has_rotation) of ``value``: a position (3,) m (rotation: identity, and
    ``has_rotation`` False), a (pos_m, quat_xyzw) pair or a 4x4 transform.

    GoalError (one line naming ``name``) for a wrong shape, NaN/inf, a zero quaternion or a
    4x4 whose rotation is not orthonormal (1e-6) or whose last row is not (0, 0, 0, 1).
    """
    if isinstance(value, tuple | list) and len(value) == 2 and np.ndim(value[0]) >= 1:
        pos = finite_array(value[0], name, "pos_m")
        if pos.shape != (3,):
            raise GoalError(f"{name}: pos_m has shape {pos.shape}; allowed: 3 numbers (x, y, z) in m")
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = _quat_matrix(value[1], name), pos
        return out, True
    a = finite_array(value, name, "the frame")
    if a.shape == (3,):
        out = np.eye(4)
        out[:3, 3] = a
        return out, False
    if a.shape == (4, 4):
        if not _is_rigid(a, ROT_ORTHO_TOL):
            raise GoalError(f"{name}: the 4x4 is not a rigid transform (rotation orthonormal to "
                            f"{ROT_ORTHO_TOL}, last row 0 0 0 1)")
        return a.copy(), True
    raise GoalError(f"{name}: shape {a.shape}; allowed: {_FRAME_FORMS}")


def rigid_inverse(t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out

