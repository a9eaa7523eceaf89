"""The generated serial chain: its URDF (written at run time) and a pure-numpy forward kinematics.

Geometry (chosen here, used by the Arm, the datasets and the tests): joint ``j{i}`` (i = 0..N-1)
is revolute, about z for even i and about y for odd i, limits +-180 deg, speed limit taken from
the spec. Joint 0 sits at the base origin; every following joint, and finally the fixed
``tool0`` frame, sits 0.1 m further along the previous link's z axis. At all-zero angles the
chain is a straight vertical line of length 0.1*N m. Links carry a small inertia (0.1 kg) so
pybullet can simulate them and no geometry (nothing to mesh): 4096 joints load in about 1.3 s.
pybullet's getLinkState fails for link indices above 126, so the chain's FK is this module's
numpy product of transforms; pybullet's own FK is checked against it for N <= 126.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CHAIN_LINK_M = 0.1
CHAIN_LIMIT_DEG = 180.0
CHAIN_LINK_MASS_KG = 0.1
CHAIN_EFFORT_NM = 50.0


def chain_joint_names(n: int) -> list[str]:
    """Names of the chain's joints, base to tip."""
    return [f"j{i}" for i in range(n)]


def chain_axes(n: int) -> np.ndarray:
    """Joint axes (n, 3): z for even joints, y for odd ones."""
    axes = np.zeros((n, 3))
    axes[0::2, 2] = 1.0
    axes[1::2, 1] = 1.0
    return axes


def chain_urdf_text(n: int) -> str:
    """URDF of an ``n``-joint chain (see the module docstring for its geometry)."""
    inertial = (
        f'<inertial><origin xyz="0 0 {CHAIN_LINK_M / 2}"/><mass value="{CHAIN_LINK_MASS_KG}"/>'
        '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>'
    )
    lim = np.deg2rad(CHAIN_LIMIT_DEG)
    tiny = (  # massless frames still get an inertial block, or pybullet warns on stderr
        '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
        "</inertial>"
    )
    parts = [
        f'<?xml version="1.0"?>\n<robot name="chain{n}">',
        f'<link name="base_link">{tiny}</link>',
    ]
    parent = "base_link"
    for i, axis in enumerate(chain_axes(n)):
        z = 0.0 if i == 0 else CHAIN_LINK_M
        parts.append(f'<link name="l{i}">{inertial}</link>')
        parts.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="0 0 {z}" rpy="0 0 0"/><axis xyz="{axis[0]:g} {axis[1]:g} {axis[2]:g}"/>'
            f'<limit lower="{-lim:.12f}" upper="{lim:.12f}" effort="{CHAIN_EFFORT_NM}" '
            f'velocity="{np.pi}"/></joint>'
        )
        parent = f"l{i}"
    parts.append(f'<link name="tool0">{tiny}</link>')
    parts.append(
        f'<joint name="tool0_fixed_joint" type="fixed"><parent link="{parent}"/>'
        f'<child link="tool0"/><origin xyz="0 0 {CHAIN_LINK_M}" rpy="0 0 0"/></joint>'
    )
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_chain_urdf(n: int, directory: Path) -> Path:
    """Write the chain's URDF into ``directory`` and return its path."""
    path = Path(directory) / f"chain{n}.urdf"
    path.write_text(chain_urdf_text(n))
    return path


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


def matrix_to_quat_xyzw(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, sign chosen so that w >= 0."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array(
            [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array(
            [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        )
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array(
            [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        )
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array(
            [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
        )
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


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


def chain_fk(q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool position (m) and quaternion (x, y, z, w) of the chain for ``q_deg``."""
    t = chain_fk_matrix(q_deg)
    return t[:3, 3].copy(), matrix_to_quat_xyzw(t[:3, :3])
