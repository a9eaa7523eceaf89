"""The loop's side of one cycle in one compiled call, for every run of a batch: the arms moved,
the distances, the rewards for the next cycle, the reach rules per arm and per joint, the
end-effector tracker (forward kinematics of every arm in the same pass) and the schedule's
counters.

:func:`after_move` runs, in :meth:`dreach.loop.loop.ReachLoop.step`'s order, compiled passes
over the runs: the rules the loop's other path calls one by one too
(:func:`~dreach.arms.sim.kinematic.kinematic_joint`, :func:`~dreach.loop.metrics.reach_update`,
:func:`~dreach.loop.metrics.ee_update`, :func:`~dreach.arms.sim.fk.position_errors_mm`,
:func:`~dreach.loop.schedule.count_steps`), and :func:`~dreach.loop.reward.reward_rows`, which
gives :func:`~dreach.loop.reward.compute_reward`'s numbers; both paths agree bit for bit. It
applies when the arms are stepped together kinematically and no phase changes the arm
(:attr:`ReachLoop.compiled`); the other path covers the rest.
"""

from __future__ import annotations

import numpy as np

from ..arms.sim.fk import position_errors_mm
from ..arms.sim.kinematic import kinematic_moves
from ..jit import kernel
from ..sums import pairwise_sum
from .joint_sums import mean_sigma_rows
from .metrics import ee_update, reach_update
from .reward import reward_rows
from .schedule import count_steps


@kernel
def after_move(active, delta_deg, q_deg, target_full_deg, joint_lower_deg, joint_upper_deg,
               joint_step_deg, codes, graded, scale_deg, s_up, s_down, prev_dist_deg, reward_up,
               reward_down, dist_deg, tracker, joint_tracker, rules, rested, rest_steps,
               target_ix, target_pos_m, chain, thresholds_mm, ee_steps, ee_settled,
               ee_last_err_mm, counters, done, over, reward_mean) -> None:
    """One cycle after the controller's move ``delta_deg`` (B, dof) [deg], for every run
    (the ``active`` ones move and count; every run's distance and reach rules are updated, as
    the loop's rule-by-rule path does).

    In order: each active arm steps kinematically towards ``q_deg + delta_deg`` (``q_deg``
    (B, n) in place, within ``joint_lower_deg``, ``joint_upper_deg`` and at most
    ``joint_step_deg`` a cycle; the joints past ``dof`` are commanded to stay); ``dist_deg``
    (B, dof) = |q_deg - target_full_deg|;
    ``reward_up``, ``reward_down`` (B, dof) for the next cycle by each active run's reward
    function (``codes``, :data:`~dreach.loop.reward.REWARD_CODE`; zeros elsewhere);
    ``prev_dist_deg`` = ``dist_deg``; the arm ``tracker`` on the mean distance and sigma; the
    EE tracker on each active arm's tool distance [mm] from ``target_pos_m[target_ix[b]]``
    (``chain``: :meth:`dreach.arms.sim.fk.BatchFK.chain`); the ``joint_tracker`` on each joint's
    distance (run b joint j at b * dof + j); ``rested`` |= a joint reached or held
    ``rest_steps`` (-1: never); the schedule's ``counters``
    (:meth:`~dreach.loop.schedule.Schedule.counters`); ``done`` (B,) the arm tracker's done,
    ``over`` (B,) the active runs whose phase is used up, ``reward_mean`` (B,) the mean level
    delivered next cycle (0 for a run not active or whose target ended).
    """
    n_runs, dof = dist_deg.shape
    kinematic_moves(q_deg, delta_deg, active, joint_lower_deg, joint_upper_deg, joint_step_deg)
    for b in range(n_runs):
        for j in range(dof):
            dist_deg[b, j] = abs(q_deg[b, j] - target_full_deg[b, j])
    reward_rows(active, codes, prev_dist_deg, dist_deg, s_up, s_down, graded, scale_deg,
                reward_up, reward_down)
    prev_dist_deg[:, :] = dist_deg
    mean_deg, sigma_deg, scratch = np.empty(n_runs), np.empty(n_runs), np.empty(max(dof, 1))
    mean_sigma_rows(dist_deg, mean_deg, sigma_deg, scratch)
    reach_update(mean_deg, sigma_deg, True, tracker, rules)
    err_mm = np.empty(n_runs)
    lower, upper, place_r, place_p, axes, tool_r, tool_p = chain
    position_errors_mm(q_deg, active, target_pos_m, target_ix, lower, upper, place_r, place_p,
                       axes, tool_r, tool_p, err_mm)
    ee_update(err_mm, active, thresholds_mm, ee_steps, ee_settled, ee_last_err_mm)
    flat = dist_deg.reshape(n_runs * dof)
    reach_update(flat, flat, False, joint_tracker, rules)
    if rest_steps >= 0:
        jt_hold, jt_reached = joint_tracker[1], joint_tracker[5]
        for b in range(n_runs):
            for j in range(dof):
                g = b * dof + j
                if jt_reached[g] or jt_hold[g] >= rest_steps:
                    rested[b, j] = True
    done[:] = tracker[4]
    over[:] = False
    step_in_target, steps_in_phase, done_in_phase, ptr, phase_ix, p_targets, p_steps = counters
    count_steps(active, done, over, step_in_target, steps_in_phase, done_in_phase, ptr, phase_ix,
                p_targets, p_steps)
    for b in range(n_runs):
        reward_mean[b] = 0.0
        if active[b] and not (done[b] or over[b]):  # an ended target's reward is dropped
            for j in range(dof):
                scratch[j] = reward_up[b, j] + reward_down[b, j]
            reward_mean[b] = pairwise_sum(scratch, 0, dof) / dof
