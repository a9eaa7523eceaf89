"""The generated N-joint serial chain: its joint names, axes and URDF text, and its description."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..exceptions import RobotError
from .files import generated_dir, write_generated
from .robot import CHAIN_EFFORT_NM, CHAIN_LIMIT_DEG, CHAIN_LINK_M, CHAIN_LINK_MASS_KG, CHAIN_MAX_DOF, Robot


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
    """URDF of an ``n``-joint chain.

    Joint ``j{i}`` is revolute, about z for even i and about y for odd i, limits +-180 deg. Joint 0
    sits at the base origin; every following joint, and finally the fixed ``tool0`` frame, sits
    0.1 m further along the previous link's z axis: at all-zero angles a vertical line of 0.1*N m.
    Links carry a small inertia (0.1 kg) so pybullet can simulate them and no geometry.
    """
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
    return write_generated(Path(directory) / f"chain{n}.urdf", chain_urdf_text(n))


@functools.lru_cache(maxsize=8)
def chain_robot(n: int) -> Robot:
    """The generated ``n``-joint chain (no gravity: a kinematic scaling test, not a machine)."""
    if not 1 <= n <= CHAIN_MAX_DOF:
        raise RobotError(f"chain: dof {n} is out of range; allowed: 1-{CHAIN_MAX_DOF}")
    origins = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    origins[1:, 2, 3] = CHAIN_LINK_M
    tool = np.eye(4)
    tool[2, 3] = CHAIN_LINK_M
    return Robot(
        name="chain", key=f"chain{n}", urdf_path=write_chain_urdf(n, generated_dir()),
        source="generated", base_link="base_link", tool_link="tool0",
        joint_names=tuple(chain_joint_names(n)), lower_deg=np.full(n, -CHAIN_LIMIT_DEG),
        upper_deg=np.full(n, CHAIN_LIMIT_DEG), speed_limit_deg_s=np.full(n, 180.0),
        home_deg=np.zeros(n), origins=origins, axes=chain_axes(n), tool_origin=tool,
        gravity=False, is_chain=True, note="generated serial chain (z, y, z, ... axes, 0.1 m links)",
    )


