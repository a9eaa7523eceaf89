"""A dataset split as the loop uses it: ids, IK joint angles and tool poses, as arrays.

A user's own targets are the same object: :meth:`TargetSet.from_joints` (joint angles, poses by
the robot's FK) or :meth:`TargetSet.from_positions` (tool positions, joint angles by IK). Every
loop, env and command that reads a dataset split takes one instead (``targets=``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...exceptions import DreachError, GoalError, IKDidNotConverge
from ...geometry import matrix_to_quat_xyzw
from ...urdf.describe import describe, robot_by_name
from ...urdf.robot import Robot
from .solver import solve_position


@dataclass(frozen=True)
class TargetSet:
    """Targets of one dataset split: IK joint angles (deg) and tool poses (m, xyzw quaternion).

    ``position_only``: the targets are positions (dataset ``goal: position``); ``quat_xyzw`` is
    the orientation the IK happened to find, so an orientation error against it means nothing
    (report it as NaN). Arrays of inconsistent shapes or with NaN are a GoalError.
    """

    ids: np.ndarray  # (T,)
    q_deg: np.ndarray  # (T, n_joints)
    pos_m: np.ndarray  # (T, 3)
    quat_xyzw: np.ndarray  # (T, 4)
    position_only: bool = False

    def __post_init__(self) -> None:
        try:
            arrays = {"ids": np.asarray(self.ids, dtype=np.int64),
                      "q_deg": np.asarray(self.q_deg, dtype=np.float64),
                      "pos_m": np.asarray(self.pos_m, dtype=np.float64),
                      "quat_xyzw": np.asarray(self.quat_xyzw, dtype=np.float64)}
        except (TypeError, ValueError, OverflowError):
            raise GoalError("TargetSet: ids, q_deg, pos_m and quat_xyzw must be numeric arrays "
                            "(T,), (T, n_joints), (T, 3), (T, 4)") from None
        t = arrays["ids"].shape[0] if arrays["ids"].ndim == 1 else -1
        want = {"ids": 1, "q_deg": 2, "pos_m": 2, "quat_xyzw": 2}
        for name, arr in arrays.items():
            if arr.ndim != want[name] or arr.shape[0] != t or t < 1 or \
                    (name == "pos_m" and arr.shape[1] != 3) or (name == "quat_xyzw" and arr.shape[1] != 4):
                raise GoalError(f"TargetSet.{name}: shape {arr.shape}; allowed: ids (T,), q_deg "
                                "(T, n_joints), pos_m (T, 3), quat_xyzw (T, 4) with one T >= 1")
            if name != "ids" and not np.all(np.isfinite(arr)):
                raise GoalError(f"TargetSet.{name}: holds NaN or inf; allowed: finite numbers")
        for name, arr in arrays.items():
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "position_only", bool(self.position_only))

    @classmethod
    def from_frame(cls, frame, n_joints: int, limit: int | None = None) -> TargetSet:
        """Build from a dataset DataFrame (columns id, x_m, ..., q1_deg ... qN_deg); position_only
        from ``frame.attrs["goal"]`` (set by :func:`~dreach.arms.ik.datafile.load_dataset`)."""
        position_only = frame.attrs.get("goal") == "position"
        frame = frame.iloc[:limit] if limit else frame
        q_cols = [f"q{i + 1}_deg" for i in range(n_joints)]
        return cls(
            ids=frame["id"].to_numpy(dtype=np.int64),
            q_deg=frame[q_cols].to_numpy(dtype=np.float64),
            pos_m=frame[["x_m", "y_m", "z_m"]].to_numpy(dtype=np.float64),
            quat_xyzw=frame[["quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy(dtype=np.float64),
            position_only=position_only,
        )

    @classmethod
    def from_joints(cls, robot, q_deg) -> TargetSet:
        """Targets at joint angles ``q_deg`` (T, k) [deg] of ``robot`` (a name such as ``"ur5"``,
        ``dreach.robot(...)``, or a spec's ``robot`` section): the first k joints, any others at
        the robot's home; the tool poses by the robot's FK. ids 0..T-1. Angles outside the
        joint limits are a GoalError."""
        r = _robot(robot)
        q = _angles(q_deg, r)
        full = np.tile(np.asarray(r.home_deg, dtype=np.float64), (len(q), 1))
        full[:, :q.shape[1]] = q
        return cls._at(r, full, position_only=False)

    @classmethod
    def from_positions(cls, robot, pos_m, *, pos_tol_m: float = 1e-5) -> TargetSet:
        """Targets at tool positions ``pos_m`` (T, 3) [m, the robot's base frame], orientation
        free: the joint angles by IK (:func:`dreach.solve_position`, nearest the home pose);
        IKDidNotConverge naming the first position the IK cannot reach."""
        r = _robot(robot)
        try:
            pos = np.asarray(pos_m, dtype=np.float64)
        except (TypeError, ValueError):
            raise GoalError(f"pos_m: got {type(pos_m).__name__}; allowed: (T, 3) positions [m]") from None
        pos = pos[None] if pos.shape == (3,) else pos
        if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) < 1 or not np.all(np.isfinite(pos)):
            raise GoalError(f"pos_m: shape {pos.shape}; allowed: (T, 3) finite positions [m]")
        q = np.empty((len(pos), r.n_joints))
        for i, p in enumerate(pos):
            res = solve_position(r, p, pos_tol_m=pos_tol_m, nearest_home=True,
                                 rng=np.random.default_rng(i))
            if not res.converged:
                raise IKDidNotConverge(f"pos_m[{i}]: {p.tolist()} m is out of {r.name}'s reach "
                                       f"(IK error {1000 * res.pos_err_m:.1f} mm)")
            q[i] = res.q_deg
        return cls._at(r, q, position_only=True)

    @classmethod
    def _at(cls, r, q_full: np.ndarray, position_only: bool) -> TargetSet:
        tool = r.fk_matrix(q_full)
        quat = np.array([matrix_to_quat_xyzw(t[:3, :3]) for t in tool])
        return cls(np.arange(len(q_full), dtype=np.int64), q_full, tool[:, :3, 3].copy(), quat,
                   position_only)

    def check(self, n_joints: int, where: str = "targets") -> TargetSet:
        """This set if its joint angles fit an arm of ``n_joints`` joints, else a GoalError."""
        if self.q_deg.shape[1] != n_joints:
            raise GoalError(f"{where}: q_deg has {self.q_deg.shape[1]} joint columns; allowed: "
                            f"{n_joints}, the arm's joints (TargetSet.from_joints pads them)")
        return self

    def __len__(self) -> int:
        return len(self.ids)


def as_targets(value, n_joints: int, where: str = "targets") -> TargetSet:
    """``value`` checked as a TargetSet of an ``n_joints`` arm (a one-line DreachError if not)."""
    if not isinstance(value, TargetSet):
        raise DreachError(f"{where}: got {type(value).__name__}; allowed: a dreach.TargetSet "
                          "(TargetSet.from_joints or from_positions)")
    return value.check(n_joints, where)


def _robot(robot):
    """A robot description from a name, a description, or a spec's robot section."""
    if isinstance(robot, Robot):
        return robot
    if isinstance(robot, str):
        if robot.startswith("chain") and robot[5:].isdigit():
            return robot_by_name("chain", int(robot[5:]))
        return robot_by_name(robot)
    if hasattr(robot, "robot") and hasattr(robot.robot, "kind"):  # an ExperimentSpec
        robot = robot.robot
    if hasattr(robot, "kind"):  # a RobotSpec
        return describe(robot)
    raise GoalError(f"robot: got {type(robot).__name__}; allowed: a built-in name (dreach "
                    "robots), chainN, dreach.robot(...) or a spec's robot section")


def _angles(q_deg, r) -> np.ndarray:
    try:
        q = np.asarray(q_deg, dtype=np.float64)
    except (TypeError, ValueError):
        raise GoalError(f"q_deg: got {type(q_deg).__name__}; allowed: (T, k) joint angles "
                        "[deg]") from None
    q = q[None] if q.ndim == 1 else q
    if q.ndim != 2 or not 1 <= q.shape[1] <= r.n_joints or len(q) < 1:
        raise GoalError(f"q_deg: shape {q.shape}; allowed: (T, k) angles [deg] with 1 <= k <= "
                        f"{r.n_joints} ({r.name}'s joints)")
    if not np.all(np.isfinite(q)):
        raise GoalError("q_deg: holds NaN or inf; allowed: finite angles [deg]")
    lo, hi = np.asarray(r.lower_deg)[:q.shape[1]], np.asarray(r.upper_deg)[:q.shape[1]]
    bad = np.argwhere((q < lo - 1e-9) | (q > hi + 1e-9))
    if bad.size:
        i, j = bad[0]
        raise GoalError(f"q_deg[{i}, {j}]: {q[i, j]:g} deg is outside joint {j + 1}'s limits "
                        f"[{lo[j]:g}, {hi[j]:g}] deg")
    return q
