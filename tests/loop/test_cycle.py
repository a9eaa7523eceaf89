"""The loop's compiled cycle: each compiled rule against the numpy it replaces, and a whole run
through :func:`dreach.loop.cycle.after_move` against the same run rule by rule, bit for bit."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from tiny import joint_targets

from dreach.arms.sim import Arm
from dreach.arms.sim.kinematic import kinematic_rows
from dreach.loop import IKController, Phase, ReachLoop, SNNController, closed_loop
from dreach.loop.joint_sums import joint_mean_sigma, pairwise_sum
from dreach.loop.metrics import (
    EEThresholdTracker,
    ReachTracker,
    at_target,
    mean_over_joints,
    sigma_over_joints,
)
from dreach.loop.results import StepLog
from dreach.loop.reward import REWARD_CODE, REWARD_KINDS, compute_reward, reward_rows
from dreach.snn.batch import RunNetworks
from dreach.spec import LoopSpec, MetricsSpec, NetworkSpec, RobotSpec


# ----------------------------------------------------------------- naive references (numpy)
def reference_reach_update(t: dict, m: MetricsSpec, d: np.ndarray, s: np.ndarray | None) -> None:
    """The reach rules as whole-array numpy (what ReachTracker.update was), on a dict of arrays."""
    live = ~t["done"]
    at = at_target(d, t["away"], m) & live
    miss = live & ~at
    t["steps"] += live
    t["hold"] += at
    t["misses"] = np.where(at, 0, t["misses"] + miss)
    t["hold"][miss & (t["misses"] >= m.miss_reset_steps)] = 0
    new = at & (t["hold"] >= m.hold_steps)
    t["reached"] |= new
    t["steps_to_reach"][new] = t["steps"][new]
    t["done"] |= new | (live & (t["steps"] >= m.timeout_steps))
    t["last_at_target"] = np.where(live, at, t["last_at_target"])
    t["final_dist_deg"][live] = d[live]
    t["_sum_dist_deg"][live] += d[live]
    if s is not None:
        t["final_sigma_deg"][live] = s[live]
        t["_sum_sigma_deg"][live] += s[live]


def reference_ee_update(t: dict, th: np.ndarray, err: np.ndarray, live: np.ndarray) -> None:
    t["steps"] += live
    within = err[None, :] <= th[:, None]
    start = np.where(np.isnan(t["settled_step"]), t["steps"][None, :], t["settled_step"])
    t["settled_step"] = np.where(live[None, :], np.where(within, start, np.nan), t["settled_step"])
    t["last_err_mm"] = np.where(live, err, t["last_err_mm"])


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


# ----------------------------------------------------------------- the rules
@pytest.mark.parametrize("n", [*range(1, 40), 64, 127, 128, 129, 255, 300, 1000, 4096])
def test_means_and_sigmas_equal_numpys_bit_for_bit(n: int) -> None:
    """numpy sums pairwise (8 running sums from 8 terms, halves past 128): the compiled sums
    follow the same tree, so every mean and sigma is numpy's to the last bit."""
    rng = np.random.default_rng(n)
    d = rng.uniform(0, 200, size=(16, n)) * rng.uniform(0, 1, size=(16, 1)) ** 4
    scratch = np.empty(n)
    got = np.array([joint_mean_sigma(row, scratch) for row in d])
    assert (got[:, 0] == mean_over_joints(d)).all()
    assert (got[:, 1] == sigma_over_joints(d)).all()
    assert all(pairwise_sum(row, 0, n) == row.sum() for row in d)


@pytest.mark.parametrize("kind", REWARD_KINDS)
@pytest.mark.parametrize("graded", [False, True])
def test_reward_step_equals_compute_reward(kind: str, graded: bool) -> None:
    """Random moves with ties of the action counts and changes at the tolerance's edge; the
    runs not active get none."""
    rng = np.random.default_rng(11)
    shape = (40, 5)
    prev = rng.uniform(0, 30, shape)
    change = rng.choice([-2.0, -1e-9, -2e-9, 0.0, 1e-9, 2e-9, 0.7, -0.3], size=shape)
    dist = np.abs(prev + change * rng.uniform(0.5, 2.0, shape))
    up, down = rng.integers(0, 4, shape), rng.integers(0, 4, shape)
    ref = compute_reward(kind, prev, dist, up, down, graded=graded, graded_scale_deg=0.9)
    r_up, r_down = np.full(shape, -1.0), np.full(shape, -1.0)
    active = np.arange(shape[0]) % 4 != 1
    codes = np.full(shape[0], REWARD_CODE[kind])
    reward_rows(active, codes, prev, dist, up, down, graded, 0.9, r_up, r_down)
    np.testing.assert_array_equal(r_up[active], ref.reward_up[active])
    np.testing.assert_array_equal(r_down[active], ref.reward_down[active])
    assert (r_up[~active] == 0.0).all() and (r_down[~active] == 0.0).all()


def test_reach_tracker_follows_the_numpy_rules_bit_for_bit() -> None:
    """Mixed goals, restarts mid-way, NaN distances: every array as the numpy rules leave it."""
    m = MetricsSpec(reach_deg=2.0, away_deg=20.0, hold_steps=4, miss_reset_steps=3, timeout_steps=30)
    rng = np.random.default_rng(2)
    goals = np.array(["towards", "away"] * 6)
    tr = ReachTracker(12, m, goals)
    ref = tr.state_dict()
    for step in range(200):
        d = rng.choice([0.5, 1.9, 2.0, 3.0, 19.0, 21.0, np.nan], size=12) + rng.uniform(0, 0.01, 12)
        s = rng.uniform(0, 3, 12)
        with_sigma = step % 3 != 0
        reference_reach_update(ref, m, d, s if with_sigma else None)
        done = tr.update(d, s if with_sigma else None)
        np.testing.assert_array_equal(done, ref["done"])
        _same(tr.state_dict(), ref)
        if step % 17 == 5:
            mask = rng.random(12) < 0.5
            tr.restart(mask)
            ref = tr.state_dict()


def test_ee_tracker_follows_the_numpy_rules_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    tr = EEThresholdTracker(9)
    ref = tr.state_dict()
    for step in range(150):
        err = rng.choice([1.0, 5.0, 7.0, 10.0, 30.0, 60.0, np.nan], size=9)
        live = rng.random(9) < 0.8
        reference_ee_update(ref, tr.thresholds_mm, err, live)
        tr.update(err, live)
        _same(tr.state_dict(), ref)
        if step % 23 == 7:
            tr.restart(rng.random(9) < 0.4)
            ref = tr.state_dict()


def test_kinematic_rows_equal_each_arms_command() -> None:
    """Commands far past the speed and the joint limits, and within them."""
    arms = [Arm(RobotSpec(kind="ur5")) for _ in range(4)]
    rng = np.random.default_rng(4)
    a0 = arms[0]
    for _ in range(30):
        q_now = np.array([a.joint_angles_deg() for a in arms])
        cmd = q_now + rng.choice([-500.0, -30.0, -3.0, 0.0, 2.0, 40.0, 400.0], size=q_now.shape)
        out = np.empty_like(q_now)
        kinematic_rows(q_now, cmd, a0.lower_deg, a0.upper_deg, a0.joint_step_deg, out)
        ref = np.array([a.command(c) for a, c in zip(arms, cmd, strict=True)])
        np.testing.assert_array_equal(out, ref)


# ----------------------------------------------------------------- whole runs, both paths
def _frame(log: StepLog) -> pd.DataFrame:
    return log.frame()


def _rows(rows: list[dict]) -> list[dict]:
    return [{k: "nan" if isinstance(v, float) and np.isnan(v) else v for k, v in r.items()}
            for r in rows]


def _run_both(make_controller, dof: int, phases: list[Phase], metrics: MetricsSpec,
              rules: LoopSpec, n_runs: int = 3):
    """The same loop run compiled and rule by rule: (rows, steps, loop state, controller) each."""
    out = []
    for compiled in (True, False):
        arms = [Arm(RobotSpec(kind="ur5", dof=dof)) for _ in range(n_runs)]
        start = arms[0].reset()[:dof]
        targets = joint_targets([list(start + off) for off in
                                 ([25.0, -12.0, 8.0][:dof], [-30.0, 9.0, -4.0][:dof],
                                  [6.0, 14.0, -20.0][:dof])])
        ctrl = make_controller(arms)
        log = StepLog()
        loop = ReachLoop(ctrl, arms, dof, targets, phases, metrics, list(range(5, 5 + n_runs)),
                         log, rules)
        assert loop.compiled
        loop._compiled = compiled  # the rule-by-rule path, what the loop takes for other arms
        loop.reset()
        rewards = []
        while not loop.finished:
            rewards.append(loop.step()[1])
        out.append((_rows(log.targets), _frame(log), loop.state.state_dict(), ctrl,
                    np.array(rewards)))
    return out


def test_snn_run_compiled_equals_rule_by_rule() -> None:
    """Three runs of 2-DoF networks (the other four joints held), graded reward and resting
    joints, a phase cut by its steps, an away phase, a frozen one: the same target and step
    rows, the same loop state and rewards, the same weights."""
    metrics = MetricsSpec(reach_deg=6.0, away_deg=25.0, hold_steps=3, miss_reset_steps=2,
                          timeout_steps=30)
    phases = [Phase("learn", "towards", "towards", steps=45), Phase("far", "away", "away", targets=2),
              Phase("test", "none", "towards", targets=3)]
    rules = LoopSpec(reward_scale_deg=3.0, rest_after_hold_steps=2)
    nets = {}

    def snn(arms):
        n = RunNetworks(NetworkSpec(preset="dreach"), len(arms), 2, list(range(5, 5 + len(arms))))
        nets[len(nets)] = n
        return SNNController(n)

    (rows_c, steps_c, st_c, _, rew_c), (rows_p, steps_p, st_p, _, rew_p) = _run_both(
        snn, 2, phases, metrics, rules)
    assert len(rows_c) >= 9 and rows_c == rows_p
    pd.testing.assert_frame_equal(steps_c, steps_p)
    _same(st_c, st_p)
    np.testing.assert_array_equal(rew_c, rew_p)
    _same(nets[0].state_dict(), nets[1].state_dict())
    assert (steps_c["dopamine"] > 0).any()  # the rewards did reach the networks


def test_ik_run_compiled_equals_rule_by_rule_and_closed_loop_drives_it() -> None:
    """The IK baseline on 3 of 6 joints through binary rewards and timeouts."""
    metrics = MetricsSpec(reach_deg=1.0, hold_steps=5, miss_reset_steps=2, timeout_steps=12)
    phases = [Phase("a", "towards", "towards", targets=4), Phase("b", "none", "towards", steps=20)]
    ik = lambda arms: IKController(arms[0].max_step_deg)  # noqa: E731
    (rows_c, steps_c, st_c, _, rew_c), (rows_p, steps_p, st_p, _, rew_p) = _run_both(
        ik, 3, phases, metrics, LoopSpec(), n_runs=2)
    assert rows_c == rows_p and any(r["reached"] for r in rows_c)
    pd.testing.assert_frame_equal(steps_c, steps_p)
    _same(st_c, st_p)
    np.testing.assert_array_equal(rew_c, rew_p)


def test_a_dynamic_arm_or_a_changed_arm_takes_the_rule_by_rule_path() -> None:
    arms = [Arm(RobotSpec(kind="ur5", dof=1, stepping="dynamic"))]
    try:
        loop = ReachLoop(IKController(27.0), arms, 1, joint_targets([[10.0]]),
                         [Phase("p", "none", "towards", 1)], MetricsSpec(timeout_steps=3), [0])
        assert not loop.compiled
        loop.reset()
        res = closed_loop(loop)
        assert len(res.target_rows) == 1
    finally:
        arms[0].close()


def test_frozen_step_rows_read_the_pathway_means_once_per_set_of_runs() -> None:
    """Weights frozen (no run plastic): the step rows' pathway means are read again only when
    the runs stepped change, with the same rows as reading them every cycle."""
    metrics = MetricsSpec(reach_deg=6.0, hold_steps=3, miss_reset_steps=2, timeout_steps=25)
    phases = [Phase("test", "none", "towards", targets=2)]
    frames, reads = [], []
    for every_cycle in (False, True):
        arms = [Arm(RobotSpec(kind="ur5", dof=2)) for _ in range(3)]
        start = arms[0].reset()[:2]
        targets = joint_targets([list(start + [20.0, -5.0]), list(start + [-8.0, 12.0])])
        nets = RunNetworks(NetworkSpec(preset="dreach"), 3, 2, [5, 6, 7])
        ctrl = SNNController(nets)
        calls = []
        read = ctrl.pathway_means
        ctrl.pathway_means = lambda active, read=read, calls=calls: calls.append(1) or read(active)
        log = StepLog()
        loop = ReachLoop(ctrl, arms, 2, targets, phases, metrics, [5, 6, 7], log)
        if every_cycle:
            record = loop._record
            loop._record = lambda *a, record=record: record(*a[:-1], True)
        loop.reset()
        cycles = 0
        while not loop.finished:
            loop.step()
            cycles += 1
        frames.append(log.frame())
        reads.append((len(calls), cycles))
    pd.testing.assert_frame_equal(frames[0], frames[1])
    assert reads[1][0] == reads[1][1] and 1 <= reads[0][0] <= 4  # first cycle, then as runs finish
