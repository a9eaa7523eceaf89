"""The loop's side of one cycle in one compiled call, for every run of a batch: the arms moved,
the distances, the rewards for the next cycle, the reach rules per arm and per joint, the
end-effector tracker (forward kinematics of every arm in the same pass) and the schedule's
counters.

:func:`after_move` runs, in :meth:`dreach.loop.loop.ReachLoop.step`'s order, the same compiled
rules the loop's other path calls one by one (:func:`~dreach.arms.sim.kinematic.kinematic_joint`,
:func:`~dreach.loop.reward.reward_step`, :func:`~dreach.loop.metrics.reach_step`,
:func:`~dreach.loop.metrics.ee_step`, :func:`~dreach.loop.schedule.count_step`), so both give
the same numbers bit for bit. It applies when the arms are stepped together kinematically and no
phase changes the arm (:attr:`ReachLoop.compiled`); the other path covers the rest.
"""

from __future__ import annotations

import numpy as np

from ..arms.fk import chain_pose
from ..arms.sim.kinematic import kinematic_joint
from ..jit import kernel
from .metrics import ee_step, joint_mean_sigma, pairwise_sum, reach_step
from .reward import reward_step
from .schedule import count_step


@kernel
def after_move(active, delta_deg, q, target_full, joint_lower, joint_upper, joint_step,
               codes, graded, scale_deg, s_up, s_down, prev_dist, reward_up, reward_down,
               dist, tracker, joint_tracker, rules, rested, rest_steps, target_ix, target_pos_m,
               chain, thresholds_mm, ee_steps, ee_settled, ee_last_err, counters, done, over,
               reward_mean) -> None:
    """One cycle after the controller's move ``delta_deg`` (B, dof) [deg], for every run
    (the ``active`` ones move and count; every run's distance and reach rules are updated, as
    the loop's numpy path did).

    In order: each active arm steps kinematically towards ``q + delta`` (q (B, n) [deg] in
    place; the joints past ``dof`` are commanded to stay); ``dist`` (B, dof) = |q - target|;
    ``reward_up``, ``reward_down`` (B, dof) for the next cycle by each active run's reward
    function (``codes``, :data:`~dreach.loop.reward.REWARD_CODE`; zeros elsewhere);
    ``prev_dist`` = dist; the arm ``tracker`` on the mean distance and sigma; the EE tracker
    on each active arm's tool distance [mm] from ``target_pos_m[target_ix[b]]``
    (``chain``: :meth:`dreach.arms.fk.BatchFK.chain`); the ``joint_tracker`` on each joint's
    distance (run b joint j at b * dof + j); ``rested`` |= a joint reached or held
    ``rest_steps`` (-1: never); the schedule's ``counters``
    (:meth:`~dreach.loop.schedule.Schedule.counters`); ``done`` (B,) the arm tracker's done,
    ``over`` (B,) the active runs whose phase is used up, ``reward_mean`` (B,) the mean level
    delivered next cycle (0 for a run not active or whose target ended).
    """
    n_runs, dof = dist.shape
    n = q.shape[1]
    scratch = np.empty(max(dof, 1))
    pos = np.empty(3)
    rot = np.empty((3, 3))
    tmp = np.empty((3, 3))
    lower, upper, place_r, place_p, axes, tool_r, tool_p = chain
    for b in range(n_runs):
        if active[b]:
            for j in range(n):
                cmd = q[b, j] + delta_deg[b, j] if j < dof else q[b, j]
                q[b, j] = kinematic_joint(q[b, j], cmd, joint_lower[j], joint_upper[j],
                                          joint_step[j])
        for j in range(dof):
            dist[b, j] = abs(q[b, j] - target_full[b, j])
        if active[b]:
            reward_step(b, codes[b], prev_dist, dist, s_up, s_down, graded, scale_deg,
                        reward_up, reward_down)
        else:
            reward_up[b, :] = 0.0
            reward_down[b, :] = 0.0
        prev_dist[b, :] = dist[b, :]
        mean, sigma = joint_mean_sigma(dist[b], scratch)
        reach_step(b, mean, sigma, True, tracker, rules)
        done[b] = tracker[4][b]
        if active[b]:
            chain_pose(q[b], lower, upper, place_r, place_p, axes, tool_r, tool_p, rot, pos, tmp)
            t = target_ix[b]
            dx = pos[0] - target_pos_m[t, 0]
            dy = pos[1] - target_pos_m[t, 1]
            dz = pos[2] - target_pos_m[t, 2]
            ee_step(b, 1000.0 * np.sqrt(dx * dx + dy * dy + dz * dz), thresholds_mm, ee_steps,
                    ee_settled, ee_last_err)
        for j in range(dof):
            g = b * dof + j
            reach_step(g, dist[b, j], 0.0, False, joint_tracker, rules)
            if rest_steps >= 0 and (joint_tracker[5][g] or joint_tracker[1][g] >= rest_steps):
                rested[b, j] = True
        over[b] = False
        reward_mean[b] = 0.0
        if active[b]:
            step_in_target, steps_in_phase, done_in_phase, ptr, phase_ix, p_targets, p_steps = \
                counters
            over[b] = count_step(b, done[b], step_in_target, steps_in_phase, done_in_phase, ptr,
                                 phase_ix, p_targets, p_steps)
            if not (done[b] or over[b]):  # an ended target's reward is dropped (its next starts at 0)
                for j in range(dof):
                    scratch[j] = reward_up[b, j] + reward_down[b, j]
                reward_mean[b] = pairwise_sum(scratch, 0, dof) / dof
