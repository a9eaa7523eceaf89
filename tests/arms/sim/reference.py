"""Independent references for the arm tests: the UR5's published DH table and a plain chain loop."""

from __future__ import annotations

import numpy as np

# Universal Robots' published standard-DH table for the UR5 (CB3), anchors section 6.
UR5_DH_D_M = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
UR5_DH_A_M = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
UR5_DH_ALPHA_RAD = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH: Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def ur5_dh_fk(q_deg: np.ndarray) -> np.ndarray:
    """Pose (4, 4) of the URDF's ``tool0`` in ``base_link`` from the DH table.

    The DH base frame is the URDF's ``base`` link, which is ``base_link`` turned by pi about z
    (the URDF's ``base_link-base_fixed_joint``); the DH frame 6 coincides with ``tool0``.
    """
    t = np.diag([-1.0, -1.0, 1.0, 1.0])  # Rz(pi): base_link -> base
    for th, d, a, al in zip(np.deg2rad(q_deg), UR5_DH_D_M, UR5_DH_A_M, UR5_DH_ALPHA_RAD):
        t = t @ dh_transform(th, d, a, al)
    return t


def rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
