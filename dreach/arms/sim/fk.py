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

from ...jit import kernel
from ...urdf.robot import Robot


@kernel
def chain_poses(q_deg, live, lower_deg, upper_deg, place_r, place_p, axes, tool_r, tool_p, rot,
                pos) -> None:
    """Tool pose of every arm b with ``live[b]`` (angles q_deg (R, n) [deg], clipped to the
    limits) into ``rot[b]`` (3, 3) and ``pos[b]`` (3,) [m]; the other rows are left as they are."""
    tmp = np.empty((3, 3))
    for b in range(q_deg.shape[0]):
        if not live[b]:
            continue
        for r in range(3):
            pos[b, r] = 0.0
            for c in range(3):
                rot[b, r, c] = 1.0 if r == c else 0.0
        for i in range(q_deg.shape[1]):
            q = np.deg2rad(min(max(q_deg[b, i], lower_deg[i]), upper_deg[i]))
            for r in range(3):  # the joint's origin in the base frame
                pos[b, r] += (rot[b, r, 0] * place_p[i, 0] + rot[b, r, 1] * place_p[i, 1]
                              + rot[b, r, 2] * place_p[i, 2])
            for r in range(3):  # rot @ place_r[i]
                for c in range(3):
                    tmp[r, c] = (rot[b, r, 0] * place_r[i, 0, c] + rot[b, r, 1] * place_r[i, 1, c]
                                 + rot[b, r, 2] * place_r[i, 2, c])
            x, y, z = axes[i, 0], axes[i, 1], axes[i, 2]
            s, v = np.sin(q), 1.0 - np.cos(q)
            # Rodrigues: I + s K + v K^2, K^2 = a a^T - |a|^2 I
            j00, j01, j02 = 1.0 - v * (y * y + z * z), v * x * y - s * z, v * x * z + s * y
            j10, j11, j12 = v * x * y + s * z, 1.0 - v * (x * x + z * z), v * y * z - s * x
            j20, j21, j22 = v * x * z - s * y, v * y * z + s * x, 1.0 - v * (x * x + y * y)
            for r in range(3):  # rot = tmp @ the joint's rotation
                e0, e1, e2 = tmp[r, 0], tmp[r, 1], tmp[r, 2]
                rot[b, r, 0] = e0 * j00 + e1 * j10 + e2 * j20
                rot[b, r, 1] = e0 * j01 + e1 * j11 + e2 * j21
                rot[b, r, 2] = e0 * j02 + e1 * j12 + e2 * j22
        for r in range(3):
            pos[b, r] += rot[b, r, 0] * tool_p[0] + rot[b, r, 1] * tool_p[1] + rot[b, r, 2] * tool_p[2]
        for r in range(3):
            for c in range(3):
                tmp[r, c] = (rot[b, r, 0] * tool_r[0, c] + rot[b, r, 1] * tool_r[1, c]
                             + rot[b, r, 2] * tool_r[2, c])
        rot[b] = tmp


@kernel
def position_errors_mm(q_deg, live, target_pos_m, target_ix, lower_deg, upper_deg, place_r,
                       place_p, axes, tool_r, tool_p, err_mm) -> None:
    """Per arm b with ``live[b]``: the distance [mm] of its tool from its target,
    ``target_pos_m[target_ix[b]]`` (3,) [m], into ``err_mm[b]``; the others get NaN."""
    n = q_deg.shape[0]
    rot, pos = np.empty((n, 3, 3)), np.empty((n, 3))
    chain_poses(q_deg, live, lower_deg, upper_deg, place_r, place_p, axes, tool_r, tool_p, rot,
                pos)
    for b in range(n):
        if not live[b]:
            err_mm[b] = np.nan
            continue
        t = target_ix[b]
        dx = pos[b, 0] - target_pos_m[t, 0]
        dy = pos[b, 1] - target_pos_m[t, 1]
        dz = pos[b, 2] - target_pos_m[t, 2]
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
        chain_poses(q, np.ones(len(q), dtype=bool), *self.chain(), rot, pos)
        return rot, pos

    def position_errors_mm(self, q_deg: np.ndarray, live: np.ndarray, target_pos_m: np.ndarray,
                           target_ix: np.ndarray | None = None) -> np.ndarray:
        """(R,) tool distance [mm] of the arms in ``live`` (R,) bool from their targets, NaN for
        the others: ``target_pos_m`` (R, 3) [m], or a table of positions that ``target_ix`` (R,)
        indexes."""
        ix = np.arange(len(q_deg), dtype=np.int64) if target_ix is None else target_ix
        out = np.empty(len(q_deg))
        position_errors_mm(q_deg, np.asarray(live, dtype=bool), target_pos_m, ix, *self.chain(),
                           out)
        return out
