"""The robot arm on pybullet: the UR5 (example-robot-data) or a generated chain, stepped per cycle.

Frames: poses are of the ``tool0`` frame in the URDF's base frame (``base_link``; pybullet's
root is the URDF's ``world`` link, which coincides with it). Joint limits are the documented
ones, not necessarily the URDF's: UR5 +-360 deg for every joint except the elbow, +-180 deg
(the example-robot-data URDF says the same: +-2 pi, elbow +-pi); chain +-180 deg.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import os
import shutil
import sys
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

from ..exceptions import RobotError
from ..spec import CHAIN_MAX_DOF, RobotSpec
from .chain import (
    CHAIN_LIMIT_DEG,
    chain_fk,
    chain_joint_names,
    write_chain_urdf,
)

UR5_JOINT_NAMES = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]
UR5_UPPER_DEG = np.array([360.0, 360.0, 180.0, 360.0, 360.0, 360.0])
UR5_LOWER_DEG = -UR5_UPPER_DEG
TOOL_FRAME = "tool0"
DYNAMIC_TIMESTEP_S = 1.0 / 240.0
PYBULLET_MAX_LINK_INDEX = 126  # getLinkState fails beyond this link index (measured)
CHAIN_DYNAMIC_MAX_DOF = 7  # pybullet position control of longer chains diverges (measured)


@contextlib.contextmanager
def _quiet_fds():
    """Silence C-level stdout/stderr (pybullet prints its build time, argv and URDF warnings)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


@functools.lru_cache(maxsize=1)
def _tmp_dir() -> Path:
    path = Path(tempfile.mkdtemp(prefix="dreach-urdf-"))
    atexit.register(shutil.rmtree, path, True)
    return path


def robot_data_share() -> Path:
    """The installed example-robot-data ``share`` folder (holds ``example-robot-data/robots``)."""
    try:
        share = Path(
            str(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))
        )
    except metadata.PackageNotFoundError:
        raise RobotError("the example-robot-data package is not installed") from None
    if not (share / "example-robot-data" / "robots").is_dir():
        raise RobotError(f"{share}: example-robot-data has no robots folder")
    return share


@functools.lru_cache(maxsize=1)
def ur5_urdf_path() -> Path:
    """A copy of ``ur5_robot.urdf`` whose ``package://`` mesh URIs point at the installed files."""
    share = robot_data_share()
    src = share / "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    text = src.read_text().replace("package://", f"{share}/")
    out = _tmp_dir() / "ur5_robot.urdf"
    out.write_text(text)
    return out


@functools.lru_cache(maxsize=8)
def chain_urdf_path(n: int) -> Path:
    """The generated chain's URDF (written once per process and size)."""
    if not 1 <= n <= CHAIN_MAX_DOF:
        raise RobotError(f"chain: dof {n} is out of range; allowed: 1-{CHAIN_MAX_DOF}")
    return write_chain_urdf(n, _tmp_dir())


@functools.lru_cache(maxsize=8)
def chain_visual_urdf_path(n: int) -> Path:
    """The chain's URDF with a cylinder per link (for the GUI and ``dreach render``)."""
    from .scene import chain_visual_urdf_text

    chain_urdf_path(n)  # the same range check
    path = _tmp_dir() / f"chain{n}_visual.urdf"
    path.write_text(chain_visual_urdf_text(n))
    return path


def robot_limits_deg(kind: str, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """Documented (lower, upper) joint limits in degrees."""
    if kind == "ur5":
        return UR5_LOWER_DEG.copy(), UR5_UPPER_DEG.copy()
    if kind == "chain":
        return np.full(n_joints, -CHAIN_LIMIT_DEG), np.full(n_joints, CHAIN_LIMIT_DEG)
    raise RobotError(f"unknown robot {kind!r}; allowed: ur5, chain")


class Arm:
    """A robot arm stepped in 150 ms control cycles.

    Description:
        ``kinematic`` stepping (default) clips each joint's move to +-``max_step_deg`` and to the
        joint limits and places the joints; it is pure numpy, and pybullet's state is only
        updated when FK or the GUI needs it. ``dynamic`` stepping runs pybullet POSITION_CONTROL
        (speed limit as maxVelocity, URDF effort limits, gravity -9.81 m/s^2) for ``step_ms`` of
        simulated time at 240 Hz and reads back the angles.
    Arguments:
        robot: which arm (``kind``, ``dof`` for the chain), stepping mode, speed limit, GUI.
        step_ms: one control cycle.
    Starting State:
        all joints at 0 deg (the paper's start pose).

    Dynamic stepping of the chain (no gravity) is offered up to 7 joints only: with 8 joints
    pybullet misses a 10 deg command by 0.4 deg after 3 cycles, with 16 by 20 deg, with 64 it
    diverges (measured; more solver iterations or heavier links did not help).

    For a chain, pybullet loads lazily (dynamic stepping, the GUI or :meth:`pybullet_tool_pose`);
    its FK comes from :func:`dreach.arm.chain.chain_fk` (pybullet's getLinkState cannot reach
    link indices above 126), so a 4096-joint chain stays cheap.
    Each Arm owns its own pybullet client, so several can coexist.
    """

    def __init__(self, robot: RobotSpec, step_ms: float = 150.0) -> None:
        self.robot = robot
        self.kind = robot.kind
        self.step_ms = float(step_ms)
        self.n_joints = robot.n_joints
        if self.kind == "ur5":
            self.joint_names = list(UR5_JOINT_NAMES)
            self.urdf_path = ur5_urdf_path()
        else:
            self.joint_names = chain_joint_names(self.n_joints)
            self.urdf_path = chain_urdf_path(self.n_joints)
        if (
            self.kind == "chain"
            and robot.stepping == "dynamic"
            and self.n_joints > CHAIN_DYNAMIC_MAX_DOF
        ):
            raise RobotError(
                f"chain: dynamic stepping supports dof <= {CHAIN_DYNAMIC_MAX_DOF}, got "
                f"{self.n_joints} (pybullet's position control diverges); use stepping: kinematic"
            )
        self.lower_deg, self.upper_deg = robot_limits_deg(self.kind, self.n_joints)
        self.max_step_deg = robot.max_speed_deg_s * self.step_ms / 1000.0
        self._q_deg = np.zeros(self.n_joints)
        self._client = None
        self._body = -1
        self._synced = False
        self._marker: list[int] | None = None
        if robot.gui or self.kind == "ur5" or robot.stepping == "dynamic":
            self._connect()

    # ------------------------------------------------------------------------------- pybullet
    def _connect(self) -> None:
        """Open this arm's own pybullet client and load the robot (fixed base at the origin)."""
        if self._client is not None:
            return
        if self.robot.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # pybullet would exit the process without a word
            raise RobotError("robot.gui: no display (DISPLAY is not set); run on a desktop, or "
                             "under a virtual one: xvfb-run -a dreach run SPEC --gui")
        with _quiet_fds():
            import pybullet as p
            from pybullet_utils import bullet_client

            mode = p.GUI if self.robot.gui else p.DIRECT
            self._client = bullet_client.BulletClient(connection_mode=mode)
            c = self._client
            # the chain is a kinematic scaling toy: no gravity (its 0.1 kg links would sag)
            c.setGravity(0.0, 0.0, -9.81 if self.kind == "ur5" else 0.0)
            c.setTimeStep(DYNAMIC_TIMESTEP_S)
            shown = self.robot.gui and self.kind == "chain"  # the chain's own URDF has no geometry
            urdf = chain_visual_urdf_path(self.n_joints) if shown else self.urdf_path
            self._body = c.loadURDF(str(urdf), useFixedBase=True)
            if self.robot.gui:  # the 3D view only (no side panels), looking at the whole arm
                reach = 0.95 if self.kind == "ur5" else 0.1 * self.n_joints
                c.configureDebugVisualizer(p.COV_ENABLE_GUI, 0)
                look_at = [0.0, 0.0, 0.1 if self.kind == "ur5" else 0.4 * min(reach, 4.0)]
                c.resetDebugVisualizerCamera(1.7 * min(reach, 4.0), 50.0, -22.0, look_at)
        index = {}
        for j in range(c.getNumJoints(self._body)):
            info = c.getJointInfo(self._body, j)
            index[info[1].decode()] = j
            if info[12].decode() == TOOL_FRAME:
                self._tool_link = j
        self._joint_idx = [index[name] for name in self.joint_names]
        self._effort = [c.getJointInfo(self._body, j)[10] for j in self._joint_idx]
        self._synced = False

    def _sync(self) -> None:
        """Push the current angles into pybullet (the lazy part of kinematic stepping)."""
        self._connect()
        if not self._synced:
            q = np.deg2rad(self._q_deg)
            self._client.resetJointStatesMultiDof(
                self._body, self._joint_idx, [[v] for v in q], [[0.0]] * self.n_joints
            )
            self._synced = True

    def _pybullet_tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        if self.kind == "chain" and self.n_joints > PYBULLET_MAX_LINK_INDEX:
            raise RobotError(
                f"chain: pybullet FK needs dof <= {PYBULLET_MAX_LINK_INDEX}, got {self.n_joints}"
                " (use tool_pose, the numpy FK)"
            )
        self._sync()
        state = self._client.getLinkState(
            self._body, self._tool_link, computeForwardKinematics=True
        )
        return np.array(state[4]), np.array(state[5])

    # ------------------------------------------------------------------------------- contract
    def reset(self, q_deg: np.ndarray | None = None) -> np.ndarray:
        """Place the joints at ``q_deg`` (default all zeros); returns the angles (deg)."""
        self.set_joint_angles_deg(np.zeros(self.n_joints) if q_deg is None else q_deg)
        return self.joint_angles_deg()

    def joint_angles_deg(self) -> np.ndarray:
        """Current joint angles (n_joints,) in degrees (a copy)."""
        return self._q_deg.copy()

    def set_joint_angles_deg(self, q_deg: np.ndarray) -> None:
        """Place the joints (no speed limit; clipped to the joint limits)."""
        q = self._check_shape(q_deg)
        self._q_deg = np.clip(q, self.lower_deg, self.upper_deg)
        self._synced = False
        if self.robot.gui or self.robot.stepping == "dynamic":
            self._sync()

    def command(self, q_cmd_deg: np.ndarray) -> np.ndarray:
        """One control cycle towards ``q_cmd_deg`` (n_joints,); returns the angles reached."""
        q_cmd = np.clip(self._check_shape(q_cmd_deg), self.lower_deg, self.upper_deg)
        if self.robot.stepping == "kinematic":
            move = np.clip(q_cmd - self._q_deg, -self.max_step_deg, self.max_step_deg)
            self._q_deg = np.clip(self._q_deg + move, self.lower_deg, self.upper_deg)
            self._synced = False
            if self.robot.gui:
                self._sync()
            return self._q_deg.copy()
        return self._dynamic_step(q_cmd)

    def _dynamic_step(self, q_cmd_deg: np.ndarray) -> np.ndarray:
        import pybullet as p

        self._sync()
        c, target = self._client, np.deg2rad(q_cmd_deg)
        v_max = np.deg2rad(self.robot.max_speed_deg_s)
        for j, q_t, f in zip(self._joint_idx, target, self._effort):
            c.setJointMotorControl2(
                self._body,
                j,
                p.POSITION_CONTROL,
                targetPosition=float(q_t),
                force=f,
                maxVelocity=v_max,
            )
        for _ in range(int(round(self.step_ms / 1000.0 / DYNAMIC_TIMESTEP_S))):
            c.stepSimulation()
        states = c.getJointStates(self._body, self._joint_idx)
        self._q_deg = np.clip(np.rad2deg([s[0] for s in states]), self.lower_deg, self.upper_deg)
        return self._q_deg.copy()

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) in m and quaternion (x, y, z, w) of ``tool0`` in the base frame."""
        if self.kind == "chain":
            return chain_fk(self._q_deg)
        return self._pybullet_tool_pose()

    def pybullet_tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`tool_pose`, always from pybullet (loads the chain if needed; dof <= 126)."""
        return self._pybullet_tool_pose()

    def fk_deg(self, q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool pose for arbitrary angles (clipped to the limits); the arm's state is restored."""
        saved, saved_synced = self._q_deg.copy(), self._synced
        q = np.clip(self._check_shape(q_deg), self.lower_deg, self.upper_deg)
        if self.kind == "chain":
            return chain_fk(q)
        self._q_deg, self._synced = q, False
        try:
            return self._pybullet_tool_pose()
        finally:
            self._q_deg, self._synced = saved, False
            if saved_synced or self.robot.stepping == "dynamic":
                self._sync()

    def _check_shape(self, q_deg: np.ndarray) -> np.ndarray:
        q = np.asarray(q_deg, dtype=float).reshape(-1)
        if q.shape != (self.n_joints,):
            raise RobotError(
                f"{self.kind}: expected {self.n_joints} joint angles, got {q.shape[0]}"
            )
        return q

    def show_target(self, pos_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        """Draw the target (a sphere with a small frame for its orientation) in the GUI; a no-op
        without the GUI."""
        if not self.robot.gui or self._client is None:
            return
        from .scene import UR5_REACH_M, add_target_marker, place_target_marker, target_radius_m

        if self._marker is None:
            reach = UR5_REACH_M if self.kind == "ur5" else 0.1 * self.n_joints
            self._marker = add_target_marker(self._client, target_radius_m(min(reach, 2.0)))
        place_target_marker(self._client, self._marker, pos_m, quat_xyzw)

    # ------------------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Disconnect this arm's pybullet client."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> Arm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
