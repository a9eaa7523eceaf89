"""6-D pose inverse kinematics: placo's robot model, a numba damped-least-squares Newton kernel.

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
Joint limits are the documented ones (:func:`dreach.arm.env.robot_limits_deg`); a joint whose
range spans a full turn is wrapped by 2 pi back into its range instead of clipped. An
unreachable target returns ``converged=False``; nothing here raises for it.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple

import numpy as np
from numba import njit

from ..arm.env import TOOL_FRAME, chain_urdf_path, robot_limits_deg, ur5_urdf_path
from ..exceptions import RobotError

NUMBA_FLAGS = {"cache": True, "fastmath": False}
STEP_CLAMP_RAD = 0.5
STAGNATION_ITERS = 12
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


# ------------------------------------------------------------------------------------ kernel
@njit(**NUMBA_FLAGS)
def _log3(r: np.ndarray, out: np.ndarray) -> float:
    """Rotation vector of ``r`` into ``out`` (3,); returns its angle (rad)."""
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


@njit(**NUMBA_FLAGS)
def _matmul3(a, b, out) -> None:
    """out = a @ b for 3x3 (numba's @ needs scipy's BLAS, which is not a dependency)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(**NUMBA_FLAGS)
def _fk_jac(q, place_r, place_p, axes, tool_r, tool_p, rot, pos, jac, scratch) -> None:
    """Tool pose (rot (3,3), pos (3,)) and world-aligned Jacobian jac (6, n) at the tool.

    ``scratch`` (n, 6) receives each joint's world origin and axis.
    """
    n = q.shape[0]
    cur_r = np.eye(3)
    tmp = np.empty((3, 3))
    jr = np.empty((3, 3))
    cp = np.zeros(3)
    for i in range(n):
        for r in range(3):
            cp[r] += (
                cur_r[r, 0] * place_p[i, 0]
                + cur_r[r, 1] * place_p[i, 1]
                + cur_r[r, 2] * place_p[i, 2]
            )
        _matmul3(cur_r, place_r[i], tmp)
        a = axes[i]
        for r in range(3):
            scratch[i, r] = cp[r]
            scratch[i, 3 + r] = tmp[r, 0] * a[0] + tmp[r, 1] * a[1] + tmp[r, 2] * a[2]
        c, s = np.cos(q[i]), np.sin(q[i])
        t = 1.0 - c
        jr[0, 0] = c + a[0] * a[0] * t
        jr[0, 1] = a[0] * a[1] * t - a[2] * s
        jr[0, 2] = a[0] * a[2] * t + a[1] * s
        jr[1, 0] = a[1] * a[0] * t + a[2] * s
        jr[1, 1] = c + a[1] * a[1] * t
        jr[1, 2] = a[1] * a[2] * t - a[0] * s
        jr[2, 0] = a[2] * a[0] * t - a[1] * s
        jr[2, 1] = a[2] * a[1] * t + a[0] * s
        jr[2, 2] = c + a[2] * a[2] * t
        _matmul3(tmp, jr, cur_r)
    for r in range(3):
        pos[r] = cp[r] + cur_r[r, 0] * tool_p[0] + cur_r[r, 1] * tool_p[1] + cur_r[r, 2] * tool_p[2]
    _matmul3(cur_r, tool_r, rot)
    for i in range(n):
        d0, d1, d2 = pos[0] - scratch[i, 0], pos[1] - scratch[i, 1], pos[2] - scratch[i, 2]
        z0, z1, z2 = scratch[i, 3], scratch[i, 4], scratch[i, 5]
        jac[0, i] = z1 * d2 - z2 * d1
        jac[1, i] = z2 * d0 - z0 * d2
        jac[2, i] = z0 * d1 - z1 * d0
        jac[3, i], jac[4, i], jac[5, i] = z0, z1, z2


@njit(**NUMBA_FLAGS)
def _solve_spd6(a, b, out) -> None:
    """Solve a (6,6) x = b for a symmetric positive-definite a (Cholesky, in place on a)."""
    for j in range(6):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        a[j, j] = np.sqrt(max(s, 1e-300))
        for i in range(j + 1, 6):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / a[j, j]
    for i in range(6):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * out[k]
        out[i] = s / a[i, i]
    for i in range(5, -1, -1):
        s = out[i]
        for k in range(i + 1, 6):
            s -= a[k, i] * out[k]
        out[i] = s / a[i, i]


@njit(**NUMBA_FLAGS)
def _dls_solve(
    q_starts, place_r, place_p, axes, tool_r, tool_p, target_r, target_p,
    lo, hi, wrap, pos_tol, rot_tol, max_iters, q_out, stats,
):  # fmt: skip
    """Newton/DLS from each row of ``q_starts`` (k, n) until one start meets both tolerances.

    Writes the best angles (rad) to ``q_out`` (n,) and ``stats`` = [converged, iterations,
    starts used, pos_err_m, rot_err_rad]. Error: e = [p_t - p, log3(R_t R^T)] (world frame);
    step dq = J^T (J J^T + lam I)^-1 e with lam = 1e-3 |e|^2 + 1e-12, clamped to 0.5 rad.
    A start is abandoned after 12 iterations without a 10 % improvement.
    """
    n = q_starts.shape[1]
    rot = np.empty((3, 3))
    rel = np.empty((3, 3))
    pos = np.empty(3)
    jac = np.empty((6, n))
    scratch = np.empty((n, 6))
    err = np.empty(6)
    y = np.empty(6)
    a = np.empty((6, 6))
    w = np.empty(3)
    dq = np.empty(n)
    q = np.empty(n)
    best = np.inf
    total = 0
    for k in range(q_starts.shape[0]):
        q[:] = q_starts[k]
        start_best = np.inf
        since = 0
        for _ in range(max_iters):
            _fk_jac(q, place_r, place_p, axes, tool_r, tool_p, rot, pos, jac, scratch)
            total += 1
            for i in range(3):
                err[i] = target_p[i] - pos[i]
            pe = np.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
            for i in range(3):  # rel = R_t R^T
                for j in range(3):
                    rel[i, j] = (
                        target_r[i, 0] * rot[j, 0]
                        + target_r[i, 1] * rot[j, 1]
                        + target_r[i, 2] * rot[j, 2]
                    )
            re = _log3(rel, w)
            err[3], err[4], err[5] = w[0], w[1], w[2]
            score = pe + re
            if pe < pos_tol and re < rot_tol:
                q_out[:] = q
                stats[0], stats[1], stats[2], stats[3], stats[4] = 1.0, total, k + 1, pe, re
                return
            if score < best:
                best = score
                q_out[:] = q
                stats[3], stats[4] = pe, re
            if score < 0.9 * start_best:
                start_best, since = score, 0
            else:
                since += 1
                if since > STAGNATION_ITERS:
                    break
            lam = 1e-3 * (pe * pe + re * re) + 1e-12
            for i in range(6):
                for j in range(i + 1):
                    s = 0.0
                    for c in range(n):
                        s += jac[i, c] * jac[j, c]
                    a[i, j] = s
                    a[j, i] = s
                a[i, i] += lam
            _solve_spd6(a, err, y)
            big = 0.0
            for c in range(n):
                v = 0.0
                for i in range(6):
                    v += jac[i, c] * y[i]
                dq[c] = v
                big = max(big, abs(v))
            scale = STEP_CLAMP_RAD / big if big > STEP_CLAMP_RAD else 1.0
            for c in range(n):
                v = q[c] + scale * dq[c]
                if wrap[c]:
                    while v > hi[c]:
                        v -= 2.0 * np.pi
                    while v < lo[c]:
                        v += 2.0 * np.pi
                q[c] = min(hi[c], max(lo[c], v))
    stats[0], stats[1], stats[2] = 0.0, total, q_starts.shape[0]


# ------------------------------------------------------------------------------------- model
class RobotModel:
    """A robot for IK: placo's RobotWrapper plus the chain arrays the kernel needs.

    Attributes: ``kind``, ``n_joints``, ``joint_names``, ``lower_deg``/``upper_deg``,
    ``urdf_path``, ``placo_robot``.
    """

    def __init__(self, kind: str = "ur5", n_joints: int | None = None) -> None:
        import placo

        if kind == "ur5":
            path = ur5_urdf_path()
        elif kind == "chain":
            if n_joints is None:
                raise RobotError("chain: a dof (number of joints) is required")
            path = chain_urdf_path(n_joints)
        else:
            raise RobotError(f"unknown robot {kind!r}; allowed: ur5, chain")
        self.kind, self.urdf_path = kind, path
        self.placo_robot = placo.RobotWrapper(str(path), placo.Flags.ignore_collisions)
        self._read_chain()
        self.n_joints = len(self.joint_names)
        self.lower_deg, self.upper_deg = robot_limits_deg(kind, self.n_joints)
        for name, lo, hi in zip(self.joint_names, self.lower_deg, self.upper_deg, strict=True):
            self.placo_robot.set_joint_limits(name, np.deg2rad(lo), np.deg2rad(hi))
        self.lo_rad, self.hi_rad = np.deg2rad(self.lower_deg), np.deg2rad(self.upper_deg)
        self.wrap = (self.hi_rad - self.lo_rad) >= 2.0 * np.pi - 1e-9
        self._placo_solver = None

    def _read_chain(self) -> None:
        """Joint placements and axes from the pinocchio model, base to ``tool0``."""
        model = self.placo_robot.model
        frame = model.frames[model.getFrameId(TOOL_FRAME)]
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
            if kind not in unit:
                raise RobotError(
                    f"{self.urdf_path}: joint {model.names[j]} is {kind}; IK needs RX/RY/RZ"
                )
            names.append(model.names[j])
            place_r.append(placement.rotation)
            place_p.append(placement.translation)
            axes.append(unit[kind])
        self.joint_names = names
        self.place_r = np.ascontiguousarray(place_r, dtype=float)
        self.place_p = np.ascontiguousarray(place_p, dtype=float)
        self.axes = np.ascontiguousarray(axes, dtype=float)
        self.tool_r = np.ascontiguousarray(frame.placement.rotation, dtype=float)
        self.tool_p = np.ascontiguousarray(frame.placement.translation, dtype=float)

    def fk(self, q_deg: np.ndarray) -> np.ndarray:
        """Pose (4, 4) of ``tool0`` in the base frame, by placo (pinocchio) FK."""
        robot = self.placo_robot
        for name, v in zip(self.joint_names, np.deg2rad(q_deg), strict=True):
            robot.set_joint(name, float(v))
        robot.update_kinematics()
        return np.array(robot.get_T_world_frame(TOOL_FRAME))

    def placo_steps(self, target: np.ndarray, q_rad: np.ndarray, steps: int) -> np.ndarray:
        """``steps`` QP steps of placo's KinematicsSolver (6-D frame task, joint limits)."""
        import placo

        robot = self.placo_robot
        if self._placo_solver is None:
            solver = placo.KinematicsSolver(robot)
            solver.mask_fbase(True)
            solver.enable_joint_limits(True)
            self._frame_task = solver.add_frame_task(TOOL_FRAME, np.eye(4))
            self._frame_task.configure(TOOL_FRAME, "soft", 1.0, 1.0)
            self._placo_solver = solver
        self._frame_task.T_world_frame = target
        for name, v in zip(self.joint_names, q_rad, strict=True):
            robot.set_joint(name, float(v))
        robot.update_kinematics()
        for _ in range(steps):
            self._placo_solver.solve(True)
            robot.update_kinematics()
        return np.array([robot.get_joint(name) for name in self.joint_names])


@functools.lru_cache(maxsize=4)
def load_robot_model(kind: str = "ur5", n_joints: int | None = None) -> RobotModel:
    """The (cached) IK model of a robot."""
    return RobotModel(kind, n_joints)


def pose_to_matrix(pos_m: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a position and a quaternion (x, y, z, w)."""
    from ..arm.chain import quat_xyzw_to_matrix

    out = np.eye(4)
    out[:3, :3] = quat_xyzw_to_matrix(quat_xyzw)
    out[:3, 3] = pos_m
    return out


def pose_errors(t_a: np.ndarray, t_b: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation angle between two 4x4 poses (rad)."""
    w = np.empty(3)
    rot_err = _log3(np.ascontiguousarray(t_a[:3, :3] @ t_b[:3, :3].T), w)  # numpy @, not numba
    return float(np.linalg.norm(t_a[:3, 3] - t_b[:3, 3])), float(rot_err)


# ------------------------------------------------------------------------------------- solve
def solve_ik(
    robot_model: RobotModel,
    target: np.ndarray | tuple[np.ndarray, np.ndarray],
    q_seed_deg: np.ndarray | None = None,
    pos_tol_m: float = 1e-5,
    rot_tol_rad: float = 1e-5,
    restarts: int = 30,
    max_iters: int = 200,
    rng: np.random.Generator | None = None,
    timeout_ms: float | None = None,
    method: str = "dls",
    placo_steps: int = 5,
) -> IKResult:
    """Joint angles that put ``tool0`` at ``target`` (4x4, or (pos_m, quat_xyzw)).

    Starts from ``q_seed_deg`` (default mid-limits: zeros), then up to ``restarts`` random
    configurations uniform within the limits (drawn from ``rng``; default a fixed seed 0).
    Stops at the first start meeting both tolerances, or when ``timeout_ms`` is spent
    (checked between batches of 4 starts). ``converged`` is judged on placo's FK.
    """
    t0 = time.perf_counter()
    m = robot_model
    if isinstance(target, tuple):
        target = pose_to_matrix(*target)
    target = np.asarray(target, dtype=float)
    t_r, t_p = np.ascontiguousarray(target[:3, :3]), np.ascontiguousarray(target[:3, 3])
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
                starts[i] = m.placo_steps(target, starts[i], placo_steps)
        elif method != "dls":
            raise ValueError(f"method must be 'dls' or 'placo', got {method!r}")
        q_out = np.empty(m.n_joints)
        _dls_solve(
            starts, m.place_r, m.place_p, m.axes, m.tool_r, m.tool_p, t_r, t_p,
            m.lo_rad, m.hi_rad, m.wrap, pos_tol_m, rot_tol_rad, int(max_iters), q_out, stats,
        )  # fmt: skip
        iterations += int(stats[1])
        starts_used += int(stats[2])
        converged = bool(stats[0])
        if converged or stats[3] + stats[4] < best_score:
            best_score, q_best = stats[3] + stats[4], q_out.copy()
        if timeout_ms is not None and (time.perf_counter() - t0) * 1e3 >= timeout_ms:
            break
    q_deg = np.rad2deg(q_best)
    pos_err, rot_err = pose_errors(target, m.fk(q_deg))
    converged = pos_err < pos_tol_m and rot_err < rot_tol_rad
    return IKResult(
        q_deg=q_deg,
        pos_err_m=pos_err,
        rot_err_rad=rot_err,
        converged=converged,
        iterations=iterations,
        restarts_used=max(0, starts_used - 1),
        time_ms=(time.perf_counter() - t0) * 1e3,
    )
