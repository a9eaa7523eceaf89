"""Kinematic stepping, compiled: one control cycle of a joint moved towards its command at most
its speed limit per cycle, inside its limits (what :meth:`dreach.arms.sim.arm.Arm.command` does
in numpy), for many arms in one call."""

from __future__ import annotations

from ...jit import kernel


@kernel
def kinematic_joint(q_now_deg: float, q_cmd_deg: float, lower_deg: float, upper_deg: float,
                    step_deg: float) -> float:
    """The joint's angle after one cycle [deg]: the command clipped to the limits, the move
    clipped to +-step_deg (its speed limit per cycle), the result clipped to the limits."""
    cmd = min(max(q_cmd_deg, lower_deg), upper_deg)
    move = min(max(cmd - q_now_deg, -step_deg), step_deg)
    return min(max(q_now_deg + move, lower_deg), upper_deg)


@kernel
def kinematic_rows(q_now_deg, q_cmd_deg, lower_deg, upper_deg, step_deg, out_deg) -> None:
    """:func:`kinematic_joint` of every joint of every arm: (R, n) angles and commands [deg],
    per-joint limits and steps (n,) [deg], into ``out_deg`` (R, n)."""
    for r in range(q_now_deg.shape[0]):
        for j in range(q_now_deg.shape[1]):
            out_deg[r, j] = kinematic_joint(q_now_deg[r, j], q_cmd_deg[r, j], lower_deg[j],
                                            upper_deg[j], step_deg[j])


@kernel
def kinematic_moves(q_deg, delta_deg, active, lower_deg, upper_deg, step_deg) -> None:
    """One cycle of every arm in ``active`` (R,) bool commanded to move its first joints by
    ``delta_deg`` (R, dof) [deg] and to hold the others: ``q_deg`` (R, n) in place."""
    dof = delta_deg.shape[1]
    for r in range(q_deg.shape[0]):
        if not active[r]:
            continue
        for j in range(q_deg.shape[1]):
            cmd = q_deg[r, j] + delta_deg[r, j] if j < dof else q_deg[r, j]
            q_deg[r, j] = kinematic_joint(q_deg[r, j], cmd, lower_deg[j], upper_deg[j],
                                          step_deg[j])
