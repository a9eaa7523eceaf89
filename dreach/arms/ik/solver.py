"""Inverse kinematics of a pose or a position: placo's robot model around the numba
damped-least-squares Newton kernel of :mod:`dreach.arms.ik.kernel`.

A goal is a full pose, a pose with an orientation weight (0 = free, 1 = full), or a position
(orientation free); it may be given in the caller's world frame (``base``: the robot base's pose
there) for a tool point offset from the robot's tool link (``tool``); see :func:`solve_ik` and
:func:`solve_position`.

The robot is loaded with ``placo.RobotWrapper`` (pinocchio underneath). Two methods share the
restart loop and the final check:

- ``"dls"`` (default): the serial chain's joint placements and axes are read from the
  pinocchio model once, and a numba kernel runs damped-least-squares Newton steps
  (Levenberg-Marquardt damping, step clamped to 0.5 rad) on them, restarting from random
  configurations within the limits when a start stagnates.
- ``"placo"``: ``placo.KinematicsSolver`` with a soft 6-D frame task on ``tool0`` and joint
  limits, a few QP steps per start, then the same Newton kernel as polish (placo's QP alone
  converges slowly to 1e-5).

Whatever the method, the reported errors come from placo's own forward kinematics
(``update_kinematics`` / ``get_T_world_frame``) of the returned angles, not from the kernel.
Joint limits are the robot description's (:mod:`dreach.urdf.describe`); a joint whose
range spans a full turn is wrapped by 2 pi back into its range instead of clipped. An
unreachable target returns ``converged=False``; nothing here raises for it.

The two methods and their shared restart loop are one solve path that each public function runs
whole; the goal's frames are parsed and checked by :mod:`.frames`, and the kernel it calls lives
apart (:mod:`.kernel`).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from ... import checks
from ...exceptions import GoalError, RobotError
from ...geometry import pose_errors
from ...urdf.chain import chain_robot
from ...urdf.describe import builtin_robot
from ...urdf.robot import Robot
from .frames import finite_array, parse_frame, rigid_inverse
from .kernel import dls_solve

RESTARTS_PER_BATCH = 4


class IKResult(NamedTuple):
    """One IK solve: angles (deg), pose errors (from placo FK) and effort."""

    q_deg: np.ndarray
    pos_err_m: float
    rot_err_rad: float
    converged: bool
    iterations: int
    restarts_used: int
    time_ms: float


class RobotModel:
    """A robot for IK: placo's RobotWrapper plus the chain arrays the kernel needs.

    Attributes: ``robot`` (the :class:`~dreach.urdf.robot.Robot`), ``kind``, ``n_joints``,
    ``joint_names``, ``lower_deg``/``upper_deg``, ``home_deg``, ``tool_frame``, ``urdf_path``,
    ``placo_robot``.
    """

    def __init__(self, robot: Robot | str = "ur5", n_joints: int | None = None) -> None:
        # deferred: placo (pinocchio) is heavy: it loads when a robot model or solver is made
        import placo

        robot = _as_robot(robot, n_joints)
        self.robot = robot
        self.kind = robot.name
        self.urdf_path, self.tool_frame = robot.urdf_path, robot.tool_link
        try:
            self.placo_robot = placo.RobotWrapper(str(robot.urdf_path), placo.Flags.ignore_collisions)
        except Exception as exc:  # placo / pinocchio raise plain RuntimeErrors
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            said = next((ln for ln in lines if ln.startswith("message:")), lines[0] if lines else "no message")
            said = said.removeprefix("message:").strip()
            raise RobotError(f"{robot.source}: placo cannot load the URDF ({said})") from None
        self._read_chain()
        if tuple(self.joint_names) != robot.joint_names:
            raise RobotError(f"{robot.source}: placo finds joints {self.joint_names} between base and "
                             f"{robot.tool_link}, the description {list(robot.joint_names)}")
        self.n_joints = len(self.joint_names)
        self.lower_deg, self.upper_deg = robot.lower_deg.copy(), robot.upper_deg.copy()
        self.home_deg = robot.home_deg.copy()
        for name, lo, hi in zip(self.joint_names, self.lower_deg, self.upper_deg, strict=True):
            self.placo_robot.set_joint_limits(name, np.deg2rad(lo), np.deg2rad(hi))
        self.lo_rad, self.hi_rad = np.deg2rad(self.lower_deg), np.deg2rad(self.upper_deg)
        self.wrap = (self.hi_rad - self.lo_rad) >= 2.0 * np.pi - 1e-9
        self.limit_aware = True  # see dreach.arms.ik.kernel.dls_solve
        self._placo_solver = None
        self._home_solver = None

    def _read_chain(self) -> None:
        """Joint placements and axes from the pinocchio model, base to the tool frame."""
        model = self.placo_robot.model
        frame = model.frames[model.getFrameId(self.tool_frame)]
        chain = []
        j = frame.parentJoint
        while j > 0:
            chain.append(j)
            j = model.parents[j]
        chain.reverse()
        names, place_r, place_p, axes = [], [], [], []
        unit = {
            "JointModelRX": (1.0, 0, 0),
            "JointModelRY": (0, 1.0, 0),
            "JointModelRZ": (0, 0, 1.0),
        }
        for j in chain:
            kind = model.joints[j].shortname()
            placement = model.jointPlacements[j]
            if kind == "JointModelFreeFlyer":  # placo's floating base, kept at identity
                continue
            if kind == "JointModelRevoluteUnaligned":
                axis = tuple(np.asarray(model.joints[j].extract().axis, dtype=float))
            elif kind in unit:
                axis = unit[kind]
            else:
                raise RobotError(
                    f"{self.urdf_path}: joint {model.names[j]} is {kind}; IK needs revolute joints"
                )
            names.append(model.names[j])
            place_r.append(placement.rotation)
            place_p.append(placement.translation)
            axes.append(axis)
        self.joint_names = names
        self.place_r = np.ascontiguousarray(place_r, dtype=float)
        self.place_p = np.ascontiguousarray(place_p, dtype=float)
        self.axes = np.ascontiguousarray(axes, dtype=float)
        self.tool_r = np.ascontiguousarray(frame.placement.rotation, dtype=float)
        self.tool_p = np.ascontiguousarray(frame.placement.translation, dtype=float)

    def _set_q(self, q_rad: np.ndarray) -> None:
        robot = self.placo_robot
        for name, v in zip(self.joint_names, q_rad, strict=True):
            robot.set_joint(name, float(v))
        robot.update_kinematics()

    def fk(self, q_deg: np.ndarray) -> np.ndarray:
        """Pose (4, 4) of the tool frame in the base frame, by placo (pinocchio) FK."""
        self._set_q(np.deg2rad(q_deg))
        return np.array(self.placo_robot.get_T_world_frame(self.tool_frame))

    def _solver(self, hard: bool):
        """placo's KinematicsSolver with a 6-D frame task (soft, or hard with a soft posture task
        pulling every joint to the home pose) and joint limits."""
        # deferred: placo (pinocchio) is heavy: it loads when a robot model or solver is made
        import placo

        solver = placo.KinematicsSolver(self.placo_robot)
        solver.mask_fbase(True)
        solver.enable_joint_limits(True)
        frame = solver.add_frame_task(self.tool_frame, np.eye(4))
        frame.configure(self.tool_frame, "hard" if hard else "soft", 1.0, 1.0)
        if hard:
            home = dict(zip(self.joint_names, np.deg2rad(self.home_deg).tolist(), strict=True))
            joints = solver.add_joints_task()
            joints.set_joints(home)
            joints.configure("home", "soft", 1.0)
        return solver, frame

    def placo_steps(self, target: np.ndarray, q_rad: np.ndarray, steps: int,
                    toward_home: bool = False) -> np.ndarray:
        """``steps`` QP steps of placo's KinematicsSolver (6-D frame task, joint limits).

        ``toward_home``: the frame task is a hard constraint and a soft posture task pulls the
        joints to the home pose, so the pose holds while the redundancy moves toward home.
        """
        if toward_home:
            if self._home_solver is None:
                self._home_solver = self._solver(hard=True)
            solver, frame = self._home_solver
        else:
            if self._placo_solver is None:
                self._placo_solver = self._solver(hard=False)
            solver, frame = self._placo_solver
        frame.T_world_frame = target
        self._set_q(q_rad)
        for _ in range(steps):
            solver.solve(True)
            self.placo_robot.update_kinematics()
        return np.array([self.placo_robot.get_joint(name) for name in self.joint_names])


def _as_robot(robot: Robot | str, n_joints: int | None) -> Robot:
    if isinstance(robot, Robot):
        return robot
    if not isinstance(robot, str):
        raise RobotError(f"robot: got {type(robot).__name__}; allowed: a built-in name (dreach "
                         "robots), chainN, a dreach.robot(...) description or a RobotModel")
    if robot.startswith("chain") and robot[5:].isdigit():
        robot, n_joints = "chain", int(robot[5:])
    if robot == "chain":
        if n_joints is None:
            raise RobotError("chain: a dof (number of joints) is required")
        return chain_robot(n_joints)
    return builtin_robot(robot)


def _model(robot: RobotModel | Robot | str) -> RobotModel:
    """A loaded IK model from what the public functions take: a model, a description or a name."""
    return robot if isinstance(robot, RobotModel) else load_robot_model(robot)


_MODELS: dict[str, RobotModel] = {}


def load_robot_model(robot: Robot | str = "ur5", n_joints: int | None = None) -> RobotModel:
    """The (cached per robot) IK model of a :class:`~dreach.urdf.robot.Robot`, or of ``"ur5"``, a
    built-in name, or ``"chain"`` with ``n_joints``."""
    robot = _as_robot(robot, n_joints)
    if robot.key not in _MODELS:
        _MODELS[robot.key] = RobotModel(robot)
    return _MODELS[robot.key]



def fk_world(robot: RobotModel | Robot | str, q_deg: np.ndarray, base=None, tool=None) -> np.ndarray:
    """Pose (4, 4) of the tool point in the caller's world frame: ``base`` @ FK(q) @ ``tool``
    (placo FK of the tool link, angles in deg; ``robot`` as in :func:`solve_position`; ``base``,
    ``tool`` as in :func:`solve_ik`, default identity)."""
    m = _model(robot)
    q = finite_array(q_deg, "q_deg", "the joint angles")
    if q.shape != (m.n_joints,):
        raise GoalError(f"q_deg: shape {q.shape}; allowed: ({m.n_joints},) angles in deg for {m.kind}")
    t = m.fk(q)
    if base is not None:
        t = parse_frame(base, "base")[0] @ t
    if tool is not None:
        t = t @ parse_frame(tool, "tool")[0]
    return t


def solve_ik(
    robot_model: RobotModel | Robot | str,
    target,
    q_seed_deg: np.ndarray | None = None,
    pos_tol_m: float = 1e-5,
    rot_tol_rad: float = 1e-5,
    restarts: int = 30,
    max_iters: int = 200,
    rng: np.random.Generator | None = None,
    timeout_ms: float | None = None,
    method: str = "dls",
    placo_steps: int = 5,
    nearest_home: bool = False,
    clock=time.perf_counter,
    rot_weight: float | None = None,
    base=None,
    tool=None,
) -> IKResult:
    """Joint angles that put the tool point at ``target``; ``robot_model`` as in
    :func:`solve_position` (a name, a :class:`~dreach.urdf.robot.Robot` or a loaded model).

    ``target``: a 4x4 pose, (pos_m, quat_xyzw), or a position (3,) in m (a position goal: the
    orientation is free and ``rot_err_rad`` is NaN). ``rot_weight`` in [0, 1] (default 1 for a
    pose, 0 for a position) scales the orientation error and its Jacobian rows: 1 is the full
    pose (converged: position error < ``pos_tol_m`` and orientation error < ``rot_tol_rad``);
    0 leaves the orientation free (converged: the position); in between the orientation is a
    preference: the starts aim at the pose (done if rot_weight * orientation error <
    ``rot_tol_rad``), else the best weighted answer seeds a position solve (orientation free;
    its restarts too), and converged means the position (``rot_err_rad``, unweighted, says how
    far the orientation stayed; e.g. a 5-joint arm, which reaches few orientations).
    ``base``: the robot base's pose in the caller's world frame, in which ``target`` is then
    given; ``tool``: the fixed transform from the robot's tool link to the caller's tool point
    (both: a position (3,) m, (pos_m, quat_xyzw) or 4x4; default identity). Bad input raises
    :class:`~dreach.exceptions.GoalError` naming the argument.

    Starts from ``q_seed_deg`` (default mid-limits), then up to ``restarts`` random
    configurations uniform within the limits (drawn from ``rng``; default a fixed seed 0).
    Stops at the first start meeting the tolerances, or when ``timeout_ms`` is spent
    (checked between batches of 4 starts). ``converged`` is judged on placo's FK.
    ``nearest_home``: once solved, move the solution toward the home pose without leaving the
    target (:func:`toward_home`). ``clock`` measures ``time_ms`` and the budget (default wall
    time; ``time.thread_time`` counts only this thread's CPU time, immune to other processes).
    """
    if not callable(clock):
        raise GoalError(f"clock: got {type(clock).__name__}; allowed: a function returning seconds")
    t0 = clock()
    m = _model(robot_model)
    pos_tol_m = _number(pos_tol_m, "pos_tol_m", "a tolerance in m")
    rot_tol_rad = _number(rot_tol_rad, "rot_tol_rad", "a tolerance in rad")
    restarts = _count(restarts, "restarts", 0, 100_000)
    max_iters = _count(max_iters, "max_iters", 1, 1_000_000)
    placo_steps = _count(placo_steps, "placo_steps", 0, 10_000)
    if timeout_ms is not None:
        timeout_ms = _number(timeout_ms, "timeout_ms", "a budget in ms, or None")
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise GoalError(f"rng: got {type(rng).__name__}; allowed: a numpy Generator "
                        "(np.random.default_rng(seed)) or None")
    if not isinstance(nearest_home, (bool, np.bool_)):
        raise GoalError(f"nearest_home: got {type(nearest_home).__name__}; allowed: True or False")
    if q_seed_deg is not None:
        q_seed_deg = finite_array(q_seed_deg, "q_seed_deg", "the seed angles")
        if q_seed_deg.shape != (m.n_joints,):
            raise GoalError(f"q_seed_deg: shape {q_seed_deg.shape}; allowed: ({m.n_joints},) "
                            f"angles in deg for {m.kind}")
    goal, has_rot = parse_frame(target, "target")
    if rot_weight is None:
        w = 1.0 if has_rot else 0.0
    else:
        try:
            w = float(rot_weight)
        except (TypeError, ValueError):
            raise GoalError(f"rot_weight: {checks.shown(rot_weight)}; allowed: one number from 0 to 1") from None
        if not np.isfinite(w):
            raise GoalError(f"rot_weight: {w} is NaN or inf; allowed: 0 (orientation free) to 1")
        if not 0.0 <= w <= 1.0:
            raise GoalError(f"rot_weight: {rot_weight}; allowed: 0 (orientation free) to 1 (full pose)")
        if w > 0.0 and not has_rot:
            raise GoalError(f"rot_weight: {rot_weight} for a position goal (no orientation); allowed: 0")
    if not isinstance(method, str) or method not in ("dls", "placo"):
        raise GoalError(f"method: {checks.shown(method)}; allowed: 'dls', 'placo'")
    if method == "placo" and w != 1.0:
        raise GoalError("method: 'placo' solves full poses only (rot_weight 1); use 'dls'")
    if base is not None:
        goal = rigid_inverse(parse_frame(base, "base")[0]) @ goal
    tool_t = None if tool is None else parse_frame(tool, "tool")[0]
    if tool_t is None:
        k_tool_r, k_tool_p = m.tool_r, m.tool_p
    else:  # the kernel's tool frame becomes the tool point
        k_tool_r = np.ascontiguousarray(m.tool_r @ tool_t[:3, :3])
        k_tool_p = np.ascontiguousarray(m.tool_p + m.tool_r @ tool_t[:3, 3])
    t_r, t_p = np.ascontiguousarray(goal[:3, :3]), np.ascontiguousarray(goal[:3, 3])
    link_goal = goal if tool_t is None else goal @ rigid_inverse(tool_t)  # placo's QP target
    rng = np.random.default_rng(0) if rng is None else rng
    seed = 0.5 * (m.lo_rad + m.hi_rad) if q_seed_deg is None else np.deg2rad(q_seed_deg)
    n_starts = 1 + int(restarts)
    q_best = np.array(seed, dtype=float)
    stats = np.zeros(5)
    iterations = starts_used = 0
    converged = False
    best_score = np.inf
    while starts_used < n_starts and not converged:
        k = min(RESTARTS_PER_BATCH, n_starts - starts_used)
        starts = rng.uniform(m.lo_rad, m.hi_rad, size=(k, m.n_joints))
        if starts_used == 0:
            starts[0] = seed
        if method == "placo":
            for i in range(k):
                starts[i] = m.placo_steps(link_goal, starts[i], placo_steps)
        q_out = np.empty(m.n_joints)
        dls_solve(
            starts, m.place_r, m.place_p, m.axes, k_tool_r, k_tool_p, t_r, t_p,
            m.lo_rad, m.hi_rad, m.wrap, pos_tol_m, rot_tol_rad, w, int(max_iters), m.limit_aware, q_out, stats,
        )  # fmt: skip
        iterations += int(stats[1])
        starts_used += int(stats[2])
        converged = bool(stats[0])
        score = stats[3] + w * stats[4]
        if converged or score < best_score:
            best_score, q_best = score, q_out.copy()
        if timeout_ms is not None and (clock() - t0) * 1e3 >= timeout_ms:
            break
    if not converged and 0.0 < w < 1.0:  # the position made exact, from the best weighted answer
        exact = solve_ik(m, t_p, np.rad2deg(q_best), pos_tol_m, rot_tol_rad, restarts, max_iters,
                         rng, tool=tool_t, clock=clock)
        iterations += exact.iterations
        if exact.converged:
            q_best = np.deg2rad(exact.q_deg)
    q_deg = np.rad2deg(q_best)
    full_pose = w == 1.0 and tool_t is None  # the solve as it always was (committed datasets)

    def errors(q: np.ndarray) -> tuple[float, float, bool]:
        if full_pose:
            pe, re = pose_errors(goal, m.fk(q))
            return pe, re, pe < pos_tol_m and re < rot_tol_rad
        point = m.fk(q) if tool_t is None else m.fk(q) @ tool_t
        pe, re = pose_errors(goal, point)
        ok = pe < pos_tol_m and (w < 1.0 or re < rot_tol_rad)
        return pe, (re if has_rot else float("nan")), ok

    pos_err, rot_err, converged = errors(q_deg)
    if converged and nearest_home:
        if full_pose:
            q_deg, pos_err, rot_err, extra = toward_home(m, goal, q_deg, pos_tol_m, rot_tol_rad, max_iters)
        else:  # keep the tool link's pose of the solution, then check against the goal again
            q_home, _, _, extra = toward_home(m, m.fk(q_deg), q_deg, pos_tol_m, rot_tol_rad, max_iters)
            pe, re, ok = errors(q_home)
            if ok:
                q_deg, pos_err, rot_err = q_home, pe, re
        iterations += extra
    return IKResult(
        q_deg=q_deg,
        pos_err_m=pos_err,
        rot_err_rad=rot_err,
        converged=converged,
        iterations=iterations,
        restarts_used=max(0, starts_used - 1),
        time_ms=(clock() - t0) * 1e3,
    )


def _number(value, name: str, what: str) -> float:
    """A finite number > 0 (not a bool); GoalError naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value) or value <= 0:
        raise GoalError(f"{name}: {checks.shown(value)}; allowed: {what}, a finite number > 0")
    return float(value)


def _count(value, name: str, lo: int, hi: int) -> int:
    """An integer in [lo, hi] (not a bool); GoalError naming ``name`` otherwise."""
    return checks.integer(value, name, lo, hi, GoalError)


def solve_position(
    robot: RobotModel | Robot | str,
    pos_m,
    base=None,
    tool=None,
    q_seed_deg: np.ndarray | None = None,
    pos_tol_m: float = 1e-5,
    restarts: int = 30,
    rng: np.random.Generator | None = None,
    nearest_home: bool = False,
    **kwargs,
) -> IKResult:
    """Joint angles (deg) that put the tool point at ``pos_m`` (x, y, z in m), orientation free.

    ``robot``: a built-in name (``"ur5"``, ``"panda"``, ... see ``dreach robots``), a
    :class:`~dreach.urdf.robot.Robot` or a loaded :class:`RobotModel`. ``pos_m`` is in the caller's
    world frame; ``base``: the robot base's pose in that frame, ``tool``: the tool point in the
    robot's tool link (each a position (3,) m, (pos_m, quat_xyzw) or 4x4; default identity).
    Seeded from the robot's home pose unless ``q_seed_deg``. Returns :class:`IKResult`
    (``converged``, ``q_deg``, ``pos_err_m``; ``rot_err_rad`` is NaN). Other keywords go to
    :func:`solve_ik`. An unreachable position gives ``converged=False``; bad input raises
    :class:`~dreach.exceptions.GoalError`.
    """
    m = _model(robot)
    seed = m.home_deg if q_seed_deg is None else q_seed_deg
    return solve_ik(m, pos_m, seed, pos_tol_m=pos_tol_m, restarts=restarts, rng=rng,
                    nearest_home=nearest_home, base=base, tool=tool, rot_weight=0.0, **kwargs)


HOME_QP_STEPS = 20
HOME_QP_ROUNDS = 10


def wrap_toward_home(m: RobotModel, q_deg: np.ndarray) -> np.ndarray:
    """Each joint whose range spans a full turn moved by whole turns as close to home as its
    limits allow (the pose does not change)."""
    q = np.array(q_deg, dtype=float)
    for i in np.flatnonzero(m.wrap):
        turns = np.round((m.home_deg[i] - q[i]) / 360.0)
        for t in (turns, turns - np.sign(turns)):
            v = q[i] + 360.0 * t
            if m.lower_deg[i] <= v <= m.upper_deg[i]:
                q[i] = v
                break
    return q


def toward_home(m: RobotModel, target: np.ndarray, q_deg: np.ndarray, pos_tol_m: float,
                rot_tol_rad: float, max_iters: int) -> tuple[np.ndarray, float, float, int]:
    """A solution of ``target`` near the home pose, starting from the solution ``q_deg``.

    Full turns are taken out first (:func:`wrap_toward_home`); a redundant arm (more than 6
    joints) then runs placo's QP with the pose as a hard task and a soft posture task toward home
    (joint limits on), and the DLS kernel polishes the result back within the tolerances. The
    moved solution is kept only if it meets the tolerances and is closer to home.
    Returns (angles, pos_err_m, rot_err_rad, kernel iterations).
    """
    best = wrap_toward_home(m, q_deg)
    iterations = 0
    if m.n_joints > 6:
        t_r, t_p = np.ascontiguousarray(target[:3, :3]), np.ascontiguousarray(target[:3, 3])
        q0 = np.deg2rad(best)
        for _ in range(HOME_QP_ROUNDS):  # until the QP stops moving (a stationary point)
            try:
                q1 = m.placo_steps(target, q0, HOME_QP_STEPS, toward_home=True)
            except RuntimeError:  # placo: the hard pose task and the limits leave no step
                break
            moved = np.abs(q1 - q0).max()
            q0 = q1
            if moved < 1e-9:
                break
        q_out, stats = np.empty(m.n_joints), np.zeros(5)
        dls_solve(
            q0[None, :], m.place_r, m.place_p, m.axes, m.tool_r, m.tool_p, t_r, t_p,
            m.lo_rad, m.hi_rad, m.wrap, pos_tol_m, rot_tol_rad, 1.0, int(max_iters), m.limit_aware, q_out, stats,
        )  # fmt: skip
        iterations = int(stats[1])
        cand = wrap_toward_home(m, np.rad2deg(q_out))
        pe, re = pose_errors(target, m.fk(cand))
        if pe < pos_tol_m and re < rot_tol_rad and (
            np.linalg.norm(cand - m.home_deg) < np.linalg.norm(best - m.home_deg)
        ):
            best = cand
    pos_err, rot_err = pose_errors(target, m.fk(best))
    return best, pos_err, rot_err, iterations
