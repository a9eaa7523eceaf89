"""Robot descriptions: which URDF, which joints are driven, their limits, tool and base frames, home.

One :class:`Robot` describes any serial arm the simulation (:mod:`dreach.arms.sim`) and the IK
(:mod:`dreach.arms.ik`) work on. Instances come from :func:`describe`:

- ``ur5``: the UR5 of example-robot-data with its documented limits (+-360 deg, elbow +-180 deg,
  180 deg/s), home at all zeros, and the paper's dataset box ([-0.6, 0.6] m, orientation around
  the identity);
- ``chain``: the generated N-joint serial chain (its URDF written at run time, see ``chain_urdf_text``);
- the other built-in arms of example-robot-data (:data:`BUILTIN`), limits and speeds read from
  their URDF;
- a user's URDF: ``path``, ``tool_link`` and optionally the ``joints`` expected between base and tool.

The base frame is the URDF's root link. The driven joints are every movable joint on the path from
the root to the tool link, base to tip; joints elsewhere in the tree (fingers, grippers) stay at 0.
``continuous`` joints are loaded as revolute joints with their URDF limits, or +-360 deg. A copy of
the URDF with ``package://`` URIs resolved to absolute paths is what pybullet and placo load.
Every problem is a one-line :class:`~dreach.exceptions.RobotError` naming the file.

The four sources end in the one :class:`~dreach.urdf.robot.Robot` through :func:`describe`: the
built-ins and a user's arm through the same URDF reader (:mod:`.read`), the chain from
:mod:`.chain`, and every generated file (resolved URDF copies, the chain's URDF) through the same
per-user folder and :func:`~dreach.urdf.files.write_generated` (:mod:`.files`).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from ..exceptions import RobotError
from .chain import chain_robot
from .files import robot_data_share
from .read import load_urdf_robot
from .robot import CHAIN_MAX_DOF, Robot


@dataclass(frozen=True)
class Builtin:
    """A built-in arm: where its URDF sits in example-robot-data and the choices made for it."""

    urdf: str
    tool_link: str
    home_deg: tuple[float, ...] | None  # None: 0 where allowed, else the middle of the range
    note: str


BUILTIN: dict[str, Builtin] = {
    "ur5": Builtin("ur_description/urdf/ur5_robot.urdf", "tool0", None,
                   "Universal Robots UR5; documented limits; the paper's robot"),
    "ur3": Builtin("ur_description/urdf/ur3_robot.urdf", "tool0", None, "Universal Robots UR3"),
    "ur10": Builtin("ur_description/urdf/ur10_robot.urdf", "tool0", None, "Universal Robots UR10"),
    "panda": Builtin("panda_description/urdf/panda.urdf", "panda_hand_tcp",
                     (0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0),
                     "Franka Emika Panda; tool = the hand's TCP between the fingers; home = 'ready'"),
    "xarm7": Builtin("xarm_description/urdf/xarm7.urdf", "link_eef", None, "UFactory xArm7"),
    "z1": Builtin("z1_description/urdf/z1.urdf", "gripperStator", None,
                  "Unitree Z1; tool = the gripper's fixed jaw (the gripper joint is not driven)"),
    "kinova": Builtin("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", None,
                      "Kinova Jaco2 j2s6s200; continuous joints 1, 4, 6 limited to +-360 deg"),
    "so100": Builtin("so_arm_description/urdf/so100.urdf", "gripper", None,
                     "SO-100 (5 DoF); tool = the gripper body (the jaw joint is not driven)"),
    "so101": Builtin("so_arm_description/urdf/so101.urdf", "gripper_frame_link", None,
                     "SO-101 (5 DoF); tool = its gripper frame (the jaw joint is not driven)"),
}

UR5_UPPER_DEG = (360.0, 360.0, 180.0, 360.0, 360.0, 360.0)
UR5_SPEED_DEG_S = 180.0


@functools.lru_cache(maxsize=16)
def builtin_robot(name: str) -> Robot:
    """A built-in arm of example-robot-data by name (see :data:`BUILTIN`)."""
    if name not in BUILTIN:
        raise RobotError(f"unknown robot {name!r}; allowed: {', '.join(BUILTIN)}, chain")
    b = BUILTIN[name]
    src = robot_data_share() / "example-robot-data" / "robots" / b.urdf
    robot = load_urdf_robot(src, b.tool_link, name=name, home_deg=b.home_deg,
                            source=f"example-robot-data {b.urdf}", note=b.note)
    if name == "ur5":  # the documented limits and speed (the URDF says the same positions)
        upper = np.array(UR5_UPPER_DEG)
        robot = dataclasses.replace(robot, lower_deg=-upper, upper_deg=upper, paper_box=True,
                                    speed_limit_deg_s=np.full(6, UR5_SPEED_DEG_S), _cache={})
    return robot


def describe(spec) -> Robot:
    """The :class:`Robot` of a :class:`~dreach.spec.RobotSpec` (cached per process)."""
    if spec.kind == "ur5":
        return builtin_robot("ur5")
    if spec.kind == "chain":
        return chain_robot(spec.dof)
    if spec.name is not None:
        return builtin_robot(spec.name)
    return user_robot(spec.path, spec.tool_link, None if spec.joints is None else tuple(spec.joints))


@functools.lru_cache(maxsize=16)
def user_robot(path: str, tool_link: str, joints: tuple[str, ...] | None) -> Robot:
    return load_urdf_robot(path, tool_link, None if joints is None else list(joints))


def robot_by_name(name: str, dof: int | None = None) -> Robot:
    """``ur5``, ``chain`` (with ``dof``) or a built-in name, as given on the command line."""
    if name == "chain":
        if dof is None:
            raise RobotError(f"chain: --dof: required for the chain; allowed: 1-{CHAIN_MAX_DOF}")
        return chain_robot(dof)
    return builtin_robot(name)


def robots() -> list[str]:
    """The built-in arms' names (``robot: {kind: urdf, name: NAME}``, or ``kind: ur5``); a
    generated serial chain is ``kind: chain``."""
    return list(BUILTIN)


def robot(name: str) -> Robot:
    """A built-in arm's description (:class:`Robot`): ``urdf_path`` (a loadable URDF, meshes
    resolved), ``joint_names``, ``lower_deg`` / ``upper_deg``, ``speed_limit_deg_s``,
    ``home_deg``, ``tool_link``; ``chainN`` for an N-joint generated chain."""
    if not isinstance(name, str):
        raise RobotError(f"robot: got {type(name).__name__}; allowed: {', '.join(BUILTIN)} or chainN")
    if name.startswith("chain") and name[5:].isdigit():
        return chain_robot(int(name[5:]))
    return builtin_robot(name)


def robots_table() -> list[dict]:
    """One row per built-in robot (``dreach robots``): joints with limits, speed and home, frames,
    sampled reach and the default dataset box."""
    rows = []
    for name in BUILTIN:
        r = builtin_robot(name)
        reach = r.reach()
        box = reach["box_m"]
        joints = [{"name": j, "lower_deg": float(lo), "upper_deg": float(hi), "speed_deg_s": float(v),
                   "home_deg": float(h)}
                  for j, lo, hi, v, h in zip(r.joint_names, r.lower_deg, r.upper_deg,
                                              r.speed_limit_deg_s, r.home_deg, strict=True)]
        box_text = (f"[{box[0, 0]:g}, {box[0, 1]:g}] m (the paper's)" if r.paper_box else
                    " ".join(f"{a} [{lo:g}, {hi:g}]" for a, (lo, hi) in zip("xyz", box, strict=True)) + " m")
        rows.append({"name": name, "dof": r.n_joints, "base_link": r.base_link, "tool_link": r.tool_link,
                     "source": r.source, "note": r.note, "reach_m": reach["reach_m"],
                     "box_m": box.tolist(), "box_text": box_text, "joints": joints})
    return rows
