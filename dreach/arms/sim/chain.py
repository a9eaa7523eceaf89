"""The generated serial chain's fast forward kinematics (its description: :mod:`dreach.urdf.describe`).

Geometry (:func:`dreach.urdf.chain.chain_urdf_text`): joint ``j{i}`` about z for even i and about y for
odd i, 0.1 m links, the fixed ``tool0`` frame 0.1 m past the last joint. pybullet's getLinkState
fails for link indices above 126, so the chain's FK is this module's numpy product of rotations
(cheaper than the general :meth:`dreach.urdf.robot.Robot.fk_matrix` for 4096 joints); pybullet's own FK
is checked against it for N <= 126.
"""

from __future__ import annotations

import numpy as np

from ...geometry import matrix_to_quat_xyzw, quat_xyzw_to_matrix
from ...urdf.chain import chain_axes, chain_joint_names, chain_urdf_text, write_chain_urdf
from ...urdf.robot import CHAIN_EFFORT_NM, CHAIN_LIMIT_DEG, CHAIN_LINK_M, CHAIN_LINK_MASS_KG

__all__ = [
    "CHAIN_EFFORT_NM", "CHAIN_LIMIT_DEG", "CHAIN_LINK_M", "CHAIN_LINK_MASS_KG", "chain_axes",
    "chain_fk", "chain_fk_matrix", "chain_joint_names", "chain_urdf_text", "matrix_to_quat_xyzw",
    "quat_xyzw_to_matrix", "write_chain_urdf",
]


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros(a.shape + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1], r[..., 2, 2] = c, -s, s, c, 1.0
    return r


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros(a.shape + (3, 3))
    r[..., 0, 0], r[..., 0, 2], r[..., 2, 0], r[..., 2, 2], r[..., 1, 1] = c, s, -s, c, 1.0
    return r


def chain_fk_matrix(q_deg: np.ndarray) -> np.ndarray:
    """Pose (4, 4) of ``tool0`` in the base frame for joint angles ``q_deg`` (n,): a product of
    per-joint transforms (rotate about the joint axis, then move 0.1 m along the new z)."""
    q = np.deg2rad(np.asarray(q_deg, dtype=float))
    n = q.shape[0]
    rots = np.empty((n, 3, 3))
    rots[0::2] = _rot_z(q[0::2])
    rots[1::2] = _rot_y(q[1::2])
    r = np.eye(3)
    p = np.zeros(3)
    step = np.array([0.0, 0.0, CHAIN_LINK_M])
    for i in range(n):
        r = r @ rots[i]
        p = p + r @ step
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, p
    return out


def chain_fk(q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool position (m) and quaternion (x, y, z, w) of the chain for ``q_deg``."""
    t = chain_fk_matrix(q_deg)
    return t[:3, 3].copy(), matrix_to_quat_xyzw(t[:3, :3])
