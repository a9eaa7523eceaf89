"""Kinematic stepping, compiled: one control cycle of a joint moved towards its command at most
its speed limit per cycle, inside its limits (what :meth:`dreach.arms.sim.arm.Arm.command` does
in numpy), for many arms in one call."""

from __future__ import annotations

from ...jit import kernel


@kernel
def kinematic_joint(q_now: float, q_cmd: float, lower: float, upper: float, step: float) -> float:
    """The joint's angle after one cycle [deg]: the command clipped to the limits, the move
    clipped to +-step, the result clipped to the limits."""
    cmd = min(max(q_cmd, lower), upper)
    move = min(max(cmd - q_now, -step), step)
    return min(max(q_now + move, lower), upper)


@kernel
def kinematic_rows(q_now, q_cmd, lower, upper, step, out) -> None:
    """:func:`kinematic_joint` of every joint of every arm: (R, n) angles and commands [deg],
    per-joint limits and steps (n,), into ``out`` (R, n)."""
    for r in range(q_now.shape[0]):
        for j in range(q_now.shape[1]):
            out[r, j] = kinematic_joint(q_now[r, j], q_cmd[r, j], lower[j], upper[j], step[j])


@kernel
def kinematic_moves(q, delta_deg, active, lower, upper, step) -> None:
    """One cycle of every arm in ``active`` (R,) bool commanded to move its first joints by
    ``delta_deg`` (R, dof) [deg] and to hold the others: ``q`` (R, n) [deg] in place."""
    dof = delta_deg.shape[1]
    for r in range(q.shape[0]):
        if not active[r]:
            continue
        for j in range(q.shape[1]):
            cmd = q[r, j] + delta_deg[r, j] if j < dof else q[r, j]
            q[r, j] = kinematic_joint(q[r, j], cmd, lower[j], upper[j], step[j])
