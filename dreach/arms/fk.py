"""Forward kinematics of many arms in one compiled call: tool positions and rotations of one
described serial arm for (R, n) joint angles.

The chain is :class:`dreach.urdf.robot.Robot`'s, as flat arrays: per joint the fixed transform
from the previous joint's frame (rotation ``place_r`` (n, 3, 3), offset ``place_p`` (n, 3)) and
the unit axis (n, 3), then the tool's fixed transform. Joint i turns by Rodrigues' rotation
``I + sin(q) K + (1 - cos(q)) K^2`` about its axis (K the axis's cross-product matrix), as
:meth:`~dreach.urdf.robot.Robot.fk_matrix` does; the loop's end-effector tracker reads its
positions for every arm of a batch in one call instead of a numpy pass per joint.
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel
from ..urdf.robot import Robot


@kernel
def chain_pose(q_deg, lower_deg, upper_deg, place_r, place_p, axes, tool_r, tool_p, rot, pos,
                tmp) -> None:
    """Tool pose of one arm into ``rot`` (3, 3) and ``pos`` (3,); angles clipped to the limits.
    ``tmp`` (3, 3) is scratch."""
    for r in range(3):
        pos[r] = 0.0
        for c in range(3):
            rot[r, c] = 1.0 if r == c else 0.0
    for i in range(q_deg.shape[0]):
        q = np.deg2rad(min(max(q_deg[i], lower_deg[i]), upper_deg[i]))
        for r in range(3):  # the joint's origin in the base frame
            pos[r] += rot[r, 0] * place_p[i, 0] + rot[r, 1] * place_p[i, 1] + rot[r, 2] * place_p[i, 2]
        for r in range(3):  # rot @ place_r[i]
            for c in range(3):
                tmp[r, c] = rot[r, 0] * place_r[i, 0, c] + rot[r, 1] * place_r[i, 1, c] \
                    + rot[r, 2] * place_r[i, 2, c]
        x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
        s, v = np.sin(q), 1.0 - np.cos(q)
        # Rodrigues: I + s K + v K^2, K^2 = a a^T - |a|^2 I
        j00, j01, j02 = 1.0 - v * (y * y + z * z), v * x * y - s * z, v * x * z + s * y
        j10, j11, j12 = v * x * y + s * z, 1.0 - v * (x * x + z * z), v * y * z - s * x
        j20, j21, j22 = v * x * z - s * y, v * y * z + s * x, 1.0 - v * (x * x + y * y)
        for r in range(3):  # rot = tmp @ joint rotation
            a, b, c = tmp[r, 0], tmp[r, 1], tmp[r, 2]
            rot[r, 0] = a * j00 + b * j10 + c * j20
            rot[r, 1] = a * j01 + b * j11 + c * j21
            rot[r, 2] = a * j02 + b * j12 + c * j22
    for r in range(3):
        pos[r] += rot[r, 0] * tool_p[0] + rot[r, 1] * tool_p[1] + rot[r, 2] * tool_p[2]
    for r in range(3):
        for c in range(3):
            tmp[r, c] = rot[r, 0] * tool_r[0, c] + rot[r, 1] * tool_r[1, c] + rot[r, 2] * tool_r[2, c]
    rot[:, :] = tmp


@kernel
def tool_poses(q_deg, rows, lower_deg, upper_deg, place_r, place_p, axes, tool_r, tool_p,
               rot_out, pos_out) -> None:
    """Tool poses of the arms ``rows`` (int64 indices into q_deg (R, n) [deg]) into
    ``rot_out`` (R, 3, 3) and ``pos_out`` (R, 3) [m]; other rows are left as they are."""
    tmp = np.empty((3, 3))
    for k in range(rows.shape[0]):
        b = rows[k]
        chain_pose(q_deg[b], lower_deg, upper_deg, place_r, place_p, axes, tool_r, tool_p,
                    rot_out[b], pos_out[b], tmp)


@kernel
def position_errors_mm(q_deg, live, target_pos_m, lower_deg, upper_deg, place_r, place_p, axes,
                       tool_r, tool_p, err_mm) -> None:
    """Per arm b with ``live[b]``: the distance [mm] of its tool from ``target_pos_m[b]`` (3,)
    [m] into ``err_mm[b]``; the others get NaN."""
    rot, pos, tmp = np.empty((3, 3)), np.empty(3), np.empty((3, 3))
    for b in range(q_deg.shape[0]):
        if not live[b]:
            err_mm[b] = np.nan
            continue
        chain_pose(q_deg[b], lower_deg, upper_deg, place_r, place_p, axes, tool_r, tool_p,
                    rot, pos, tmp)
        dx, dy, dz = pos[0] - target_pos_m[b, 0], pos[1] - target_pos_m[b, 1], \
            pos[2] - target_pos_m[b, 2]
        err_mm[b] = 1000.0 * np.sqrt(dx * dx + dy * dy + dz * dz)


class BatchFK:
    """A robot description's chain as the flat arrays of the kernels above (contiguous float64);
    :meth:`poses` and :meth:`position_errors_mm` run them for a batch of arms."""

    def __init__(self, robot: Robot) -> None:
        o = np.asarray(robot.origins, dtype=np.float64)
        self.n_joints = robot.n_joints
        self.place_r = np.ascontiguousarray(o[:, :3, :3])
        self.place_p = np.ascontiguousarray(o[:, :3, 3])
        self.axes = np.ascontiguousarray(robot.axes, dtype=np.float64)
        self.tool_r = np.ascontiguousarray(robot.tool_origin[:3, :3], dtype=np.float64)
        self.tool_p = np.ascontiguousarray(robot.tool_origin[:3, 3], dtype=np.float64)
        self.lower_deg = np.ascontiguousarray(robot.lower_deg, dtype=np.float64)
        self.upper_deg = np.ascontiguousarray(robot.upper_deg, dtype=np.float64)

    def chain(self) -> tuple[np.ndarray, ...]:
        """The kernels' chain arguments, in their order (lower, upper, place_r, place_p, axes,
        tool_r, tool_p)."""
        return (self.lower_deg, self.upper_deg, self.place_r, self.place_p, self.axes,
                self.tool_r, self.tool_p)

    def poses(self, q_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool rotations (R, 3, 3) and positions (R, 3) [m] for angles (R, n) [deg], each
        angle clipped to its joint's limits (as the arm holds it)."""
        q = np.ascontiguousarray(q_deg, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ValueError(f"q_deg: shape {q.shape}; allowed: (R, {self.n_joints})")
        rot, pos = np.empty((len(q), 3, 3)), np.empty((len(q), 3))
        tool_poses(q, np.arange(len(q), dtype=np.int64), *self.chain(), rot, pos)
        return rot, pos

    def position_errors_mm(self, q_deg: np.ndarray, live: np.ndarray, target_pos_m: np.ndarray,
                           out: np.ndarray | None = None) -> np.ndarray:
        """(R,) tool distance [mm] from each arm's target position (R, 3) [m] for the arms in
        ``live`` (R,) bool, NaN for the others."""
        out = np.empty(len(q_deg)) if out is None else out
        position_errors_mm(q_deg, live, target_pos_m, *self.chain(), out)
        return out
