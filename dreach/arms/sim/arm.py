"""A described robot arm (:mod:`dreach.urdf.describe`) on pybullet, stepped per 150 ms control cycle.

Frames: poses are of the robot's tool link in the URDF's root frame (for the UR5, ``tool0`` in
``world``, which coincides with ``base_link``). Joint limits and speed limits are the robot
description's (UR5: the documented +-360 deg, elbow +-180 deg, 180 deg/s; chain +-180 deg; other
arms: their URDF's).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from ...exceptions import RobotError
from ...geometry import matrix_to_quat_xyzw
from ...spec import RobotSpec
from ...urdf.chain import chain_robot
from ...urdf.describe import builtin_robot, describe
from ...urdf.robot import Robot
from .chain import chain_fk
from .kinematic import kinematic_rows
from .quiet import quiet_fds
from .scene import (
    add_target_marker,
    chain_visual_urdf_path,
    gui_camera,
    place_target_marker,
    target_radius_m,
    view_reach_m,
)

TOOL_FRAME = "tool0"  # the UR5's and the chain's tool link
DYNAMIC_TIMESTEP_S = 1.0 / 240.0
PYBULLET_MAX_LINK_INDEX = 126  # getLinkState fails beyond this link index (measured)
CHAIN_DYNAMIC_MAX_DOF = 7  # pybullet position control of longer chains diverges (measured)


def ur5_urdf_path() -> Path:
    """The UR5's loadable URDF (``package://`` mesh URIs resolved to the installed files)."""
    return builtin_robot("ur5").urdf_path


def chain_urdf_path(n: int) -> Path:
    """The generated chain's URDF (written once per process and size)."""
    return chain_robot(n).urdf_path


def robot_limits_deg(kind: str, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint limits in degrees of the UR5 or a chain (others: :mod:`dreach.urdf.describe`)."""
    if kind == "ur5":
        r = builtin_robot("ur5")
    elif kind == "chain":
        r = chain_robot(n_joints)
    else:
        raise RobotError(f"unknown robot {kind!r}; allowed: ur5, chain")
    return r.lower_deg.copy(), r.upper_deg.copy()


def _check_display(display: str) -> None:
    """RobotError unless the X display opens (pybullet's GUI would exit 1 without a word)."""
    name = ctypes.util.find_library("X11")
    try:
        xlib = ctypes.CDLL(name or "libX11.so.6")
    except OSError:
        raise RobotError("robot.gui: libX11 is not installed, so no window can open; install it "
                         "or run without --gui") from None
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    handle = xlib.XOpenDisplay(display.encode())
    if not handle:
        raise RobotError(f"robot.gui: cannot open display {display!r} (DISPLAY); check that the X "
                         "server runs, or run under xvfb-run -a")
    xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    xlib.XCloseDisplay(handle)


# A child process opens pybullet's GUI once: where OpenGL cannot start (no GLX on the display, no
# Mesa driver) pybullet ends the process from C, often with exit code 0 and nothing said.
_GUI_PROBE = ("import pybullet as p\n"
              "c = p.connect(p.GUI)\n"
              "p.disconnect(c)\n"
              "print('dreach: gui ok', flush=True)\n")


@functools.cache
def _check_gui(display: str) -> None:
    """RobotError unless pybullet's OpenGL window opens on ``display`` (tried in a child process,
    once per process and display; ~1.5 s), quoting pybullet's last line where it does not."""
    try:
        probe = subprocess.run([sys.executable, "-c", _GUI_PROBE], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, timeout=120,
                               env={**os.environ, "DISPLAY": display}, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise RobotError(f"robot.gui: pybullet's window did not open on display {display!r} within "
                         "120 s; run without --gui") from None
    if "dreach: gui ok" in probe.stdout:
        return
    said = [line.strip() for line in probe.stdout.splitlines() if line.strip()]
    last = said[-1] if said else f"exit code {probe.returncode}"
    raise RobotError(f"robot.gui: pybullet cannot open its OpenGL window on display {display!r} "
                     f"({last}); the X server needs GLX (check with glxinfo), or run without --gui")


class Arm:
    """A robot arm stepped in 150 ms control cycles.

    Description:
        ``kinematic`` stepping (default) clips each joint's move to +-``joint_step_deg`` (the spec's
        speed limit, or the URDF's where lower, over one cycle) and to the
        joint limits and places the joints; it is pure numpy, and pybullet's state is only
        updated when FK or the GUI needs it. ``dynamic`` stepping runs pybullet POSITION_CONTROL
        (speed limit as maxVelocity, URDF effort limits, gravity -9.81 m/s^2) for ``step_ms`` of
        simulated time at 240 Hz and reads back the angles. A controller's move goes through
        :meth:`move`: added to the angles read, except that with ``robot.still_joints: hold`` a
        joint left still is held at its setpoint rather than follow its sag.
    Arguments:
        robot: which arm (:func:`dreach.urdf.describe.describe`), stepping mode, speed limit, GUI.
        step_ms: one control cycle.
    Starting State:
        the robot's home pose (UR5 and chain: all joints at 0 deg, the paper's start pose).

    Dynamic stepping of the chain (no gravity) is offered up to 7 joints only: with 8 joints
    pybullet misses a 10 deg command by 0.4 deg after 3 cycles, with 16 by 20 deg, with 64 it
    diverges (measured; more solver iterations or heavier links did not help).

    pybullet loads lazily: at once for dynamic stepping or the GUI, else at the first pybullet
    FK (:meth:`tool_pose`, :meth:`fk_deg`, :meth:`pybullet_tool_pose`). A kinematic run never
    loads it: the loop's poses come from :meth:`numpy_fk_deg`, the description's FK (loading the
    UR5's meshes costs ~0.4 s per arm: a third of a small 3-DoF cell's CPU, within the noise of a
    whole 6-DoF Fig. 8 cell's). For a chain the FK is always :func:`dreach.arms.sim.chain.chain_fk`
    (pybullet's getLinkState cannot reach link indices above 126), so a 4096-joint chain stays
    cheap.
    Each Arm owns its own pybullet client, so several can coexist.
    """

    def __init__(self, robot: RobotSpec, step_ms: float = 150.0) -> None:
        self.robot = robot
        self.kind = robot.kind
        self.description: Robot = describe(robot)
        d = self.description
        self.name = d.name
        self.step_ms = float(step_ms)
        self.n_joints = d.n_joints
        self.joint_names = list(d.joint_names)
        self.urdf_path = d.urdf_path
        self.tool_link = d.tool_link
        if d.is_chain and robot.stepping == "dynamic" and self.n_joints > CHAIN_DYNAMIC_MAX_DOF:
            raise RobotError(
                f"chain: dynamic stepping supports dof <= {CHAIN_DYNAMIC_MAX_DOF}, got "
                f"{self.n_joints} (pybullet's position control diverges); use stepping: kinematic"
            )
        self.lower_deg, self.upper_deg = d.lower_deg.copy(), d.upper_deg.copy()
        self.home_deg = d.home_deg.copy()
        self.max_step_deg = robot.max_speed_deg_s * self.step_ms / 1000.0
        # per joint: the spec's speed limit, or the URDF's where that is lower
        self.speed_deg_s = np.minimum(robot.max_speed_deg_s, d.speed_limit_deg_s)
        self.joint_step_deg = self.speed_deg_s * self.step_ms / 1000.0
        # arms whose step is the same kinematic arithmetic are stepped together (command_arms)
        self._batch_key = None if robot.gui or robot.stepping != "kinematic" else (
            self.lower_deg.tobytes(), self.upper_deg.tobytes(), self.joint_step_deg.tobytes())
        self._q_deg = self.home_deg.copy()
        # still_joints: hold (dynamic stepping): each joint's setpoint and whether its last move
        # was 0 (a kinematic joint sits where it was commanded: nothing to hold)
        self._holds = robot.stepping == "dynamic" and robot.still_joints == "hold"
        self._setpoint_deg = self._q_deg.copy()
        self._was_still = np.ones(self.n_joints, dtype=bool)
        self._client = None
        self._body = -1
        self._synced = False
        self._marker: list[int] | None = None
        if robot.gui or robot.stepping == "dynamic":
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
        if self.robot.gui and sys.platform.startswith("linux"):
            _check_display(os.environ["DISPLAY"])
            _check_gui(os.environ["DISPLAY"])
        with quiet_fds():
            # deferred: pybullet prints a banner on stdout when imported: it loads inside quiet_fds, here
            import pybullet as p
            from pybullet_utils import bullet_client

            mode = p.GUI if self.robot.gui else p.DIRECT
            self._client = bullet_client.BulletClient(connection_mode=mode)
            c = self._client
            # the chain is a kinematic scaling toy: no gravity (its 0.1 kg links would sag)
            c.setGravity(0.0, 0.0, -9.81 if self.description.gravity else 0.0)
            c.setTimeStep(DYNAMIC_TIMESTEP_S)
            shown = self.robot.gui and self.description.is_chain  # the chain's URDF has no geometry
            urdf = chain_visual_urdf_path(self.n_joints) if shown else self.urdf_path
            try:
                self._body = c.loadURDF(str(urdf), useFixedBase=True)
            except p.error:
                c.disconnect()
                self._client = None
                raise RobotError(f"{self.description.source}: pybullet cannot load the URDF") from None
            if self.robot.gui:  # the 3D view only (no side panels), looking at the whole arm

                c.configureDebugVisualizer(p.COV_ENABLE_GUI, 0)
                c.resetDebugVisualizerCamera(*gui_camera(self.description))
        index = {}
        for j in range(c.getNumJoints(self._body)):
            info = c.getJointInfo(self._body, j)
            index[info[1].decode()] = j
            if info[12].decode() == self.tool_link:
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
        if self.description.is_chain and self.n_joints > PYBULLET_MAX_LINK_INDEX:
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
        """Place the joints at ``q_deg`` (default the home pose); returns the angles (deg)."""
        self.set_joint_angles_deg(self.home_deg if q_deg is None else q_deg)
        return self.joint_angles_deg()

    def joint_angles_deg(self) -> np.ndarray:
        """Current joint angles (n_joints,) in degrees (a copy)."""
        return self._q_deg.copy()

    def set_joint_angles_deg(self, q_deg: np.ndarray) -> None:
        """Place the joints (no speed limit; clipped to the joint limits)."""
        q = self._check_shape(q_deg)
        self._q_deg = np.clip(q, self.lower_deg, self.upper_deg)
        self._setpoint_deg = self._q_deg.copy()  # placed at rest: held where placed
        self._was_still[:] = True
        self._synced = False
        if self.robot.gui or self.robot.stepping == "dynamic":
            self._sync()

    @property
    def holds_still_joints(self) -> bool:
        """Whether :meth:`move` holds a still joint at its setpoint (``robot.still_joints: hold``
        under dynamic stepping)."""
        return self._holds

    def move(self, move_deg: np.ndarray) -> np.ndarray:
        """One control cycle moving the joints by ``move_deg`` (n_joints,) [deg]; returns the
        angles reached.

        The command is the angles read plus the move (the paper's), except with
        ``still_joints: hold`` under dynamic stepping: a joint whose move is exactly 0 for a second
        cycle or more is commanded its setpoint, the angle read when it stopped (or where it was
        placed), so under gravity it does not follow the sag of each cycle."""
        move = self._check_shape(move_deg)
        q_cmd = self._q_deg + move
        if self._holds:
            still = move == 0.0
            q_cmd = np.clip(np.where(still & self._was_still, self._setpoint_deg, q_cmd),
                            self.lower_deg, self.upper_deg)
            self._setpoint_deg, self._was_still = q_cmd.copy(), still
        return self.command(q_cmd)

    def command(self, q_cmd_deg: np.ndarray) -> np.ndarray:
        """One control cycle towards ``q_cmd_deg`` (n_joints,); returns the angles reached."""
        q_cmd = np.clip(self._check_shape(q_cmd_deg), self.lower_deg, self.upper_deg)
        if self.robot.stepping == "kinematic":
            move = np.clip(q_cmd - self._q_deg, -self.joint_step_deg, self.joint_step_deg)
            self._q_deg = np.clip(self._q_deg + move, self.lower_deg, self.upper_deg)
            self._synced = False
            if self.robot.gui:
                self._sync()
            return self._q_deg.copy()
        return self._dynamic_step(q_cmd)

    def _dynamic_step(self, q_cmd_deg: np.ndarray) -> np.ndarray:
        # deferred: pybullet stays out of the module import (its banner); _connect loaded it quietly
        import pybullet as p

        self._sync()
        c, target = self._client, np.deg2rad(q_cmd_deg)
        gains = {}  # (pybullet's defaults unless the spec sets them)
        if self.robot.position_gain is not None:
            gains["positionGain"] = float(self.robot.position_gain)
        if self.robot.velocity_gain is not None:
            gains["velocityGain"] = float(self.robot.velocity_gain)
        for j, q_t, f, v_max in zip(self._joint_idx, target, self._effort, np.deg2rad(self.speed_deg_s)):
            c.setJointMotorControl2(
                self._body,
                j,
                p.POSITION_CONTROL,
                targetPosition=float(q_t),
                force=f,
                maxVelocity=float(v_max),
                **gains,
            )
        for _ in range(int(round(self.step_ms / 1000.0 / DYNAMIC_TIMESTEP_S))):
            c.stepSimulation()
        states = c.getJointStates(self._body, self._joint_idx)
        self._q_deg = np.clip(np.rad2deg([s[0] for s in states]), self.lower_deg, self.upper_deg)
        return self._q_deg.copy()

    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) in m and quaternion (x, y, z, w) of the tool link in the base frame."""
        if self.description.is_chain:
            return chain_fk(self._q_deg)
        return self._pybullet_tool_pose()

    def pybullet_tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`tool_pose`, always from pybullet (loads the chain if needed; dof <= 126)."""
        return self._pybullet_tool_pose()

    def fk_deg(self, q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool pose for arbitrary angles (clipped to the limits); the arm's state is restored."""
        saved, saved_synced = self._q_deg.copy(), self._synced
        q = np.clip(self._check_shape(q_deg), self.lower_deg, self.upper_deg)
        if self.description.is_chain:
            return chain_fk(q)
        self._q_deg, self._synced = q, False
        try:
            return self._pybullet_tool_pose()
        finally:
            self._q_deg, self._synced = saved, False
            if saved_synced or self.robot.stepping == "dynamic":
                self._sync()

    def numpy_fk_deg(self, q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`fk_deg` from the robot description's numpy FK (:meth:`dreach.urdf.robot.Robot.
        fk_matrix`; the chain's :func:`~dreach.arms.sim.chain.chain_fk`), never from pybullet: the two
        agree within 1e-7 m (tested for every built-in arm). The arm's state is not touched."""
        q = np.clip(self._check_shape(q_deg), self.lower_deg, self.upper_deg)
        if self.description.is_chain:
            return chain_fk(q)
        m = self.description.fk_matrix(q)
        return m[:3, 3].copy(), matrix_to_quat_xyzw(m[:3, :3])

    def _check_shape(self, q_deg: np.ndarray) -> np.ndarray:
        q = np.asarray(q_deg, dtype=float).reshape(-1)
        if q.shape != (self.n_joints,):
            raise RobotError(
                f"{self.name}: expected {self.n_joints} joint angles, got {q.shape[0]}"
            )
        return q

    def show_target(self, pos_m: np.ndarray, quat_xyzw: np.ndarray) -> None:
        """Draw the target (a sphere with a small frame for its orientation) in the GUI; a no-op
        without the GUI."""
        if not self.robot.gui or self._client is None:
            return

        if self._marker is None:
            reach = view_reach_m(self.description)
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


def command_arms(arms: list, q_cmd_deg: np.ndarray) -> np.ndarray:
    """One control cycle of several arms: (R, n_joints) commands -> the (R, n_joints) angles
    reached, the numbers of ``arm.command`` on each. When every arm is headless and kinematic
    with the same limits and speeds they are stepped in one numpy pass, otherwise one by one."""
    q_cmd_deg = np.asarray(q_cmd_deg, dtype=float)
    if not stepped_together(arms) or q_cmd_deg.shape != (len(arms), arms[0].n_joints):
        return np.array([a.command(c) for a, c in zip(arms, q_cmd_deg, strict=True)],
                        dtype=float).reshape(q_cmd_deg.shape)
    a0 = arms[0]
    q_now = np.array([a._q_deg for a in arms])
    q_new = np.empty_like(q_now)
    kinematic_rows(q_now, np.ascontiguousarray(q_cmd_deg), a0.lower_deg, a0.upper_deg,
                   a0.joint_step_deg, q_new)
    hold_angles(arms, q_new, range(len(arms)))
    return q_new


def stepped_together(arms: list) -> bool:
    """Whether one kinematic pass steps all ``arms`` (headless, kinematic, the same limits and
    speeds): then :func:`command_arms` (or a compiled loop calling
    :func:`~dreach.arms.sim.kinematic.kinematic_joint`) gives each the numbers of its own
    ``command``."""
    key = getattr(arms[0], "_batch_key", None) if arms else None
    return key is not None and all(getattr(a, "_batch_key", None) == key for a in arms)


def hold_angles(arms: list, q_deg: np.ndarray, rows) -> None:
    """Arm ``b`` holds ``q_deg[b]`` for each b in ``rows``: the result of a kinematic step
    computed for arms :func:`stepped_together` steps (no clipping: the step kept the limits)."""
    for b in rows:
        arm = arms[b]
        arm._q_deg = q_deg[b].copy()
        arm._synced = False
