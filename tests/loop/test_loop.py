"""The closed loop on controllers whose behaviour is known: the IK baseline and a frozen arm."""

import numpy as np
from tiny import joint_targets

from dreach.arms.ik.targets import TargetSet
from dreach.arms.sim.arm import Arm
from dreach.loop import IKController, Phase, ReachLoop, Schedule, StepOut, closed_loop
from dreach.loop.results import StepLog
from dreach.spec import LoopSpec, MetricsSpec, RobotSpec


def _run(controller, arms, dof, targets, phases, metrics, seeds, recorder, *, state=None,
         rest_after_hold_steps=None, reward_scale_deg=None, learns_after=True, **driver):
    """A ReachLoop of these parts, reset (or from ``state``) and driven to its end."""
    rules = LoopSpec(rest_after_hold_steps=rest_after_hold_steps, reward_scale_deg=reward_scale_deg)
    loop = ReachLoop(controller, arms, dof, targets, phases, metrics, seeds, recorder, rules,
                     learns_after=learns_after)
    loop.reset(state=state)
    return closed_loop(loop, **driver)


class Frozen:
    """A controller that never moves."""

    name = "frozen"

    def step(self, active, angle, target, r_up, r_down, plastic, keep_traces=None):
        z = np.zeros_like(angle)
        return StepOut(z, z.astype(np.int64), z.astype(np.int64), z, z, z)


def _arms(n, dof=1):
    return [Arm(RobotSpec(kind="ur5", dof=dof)) for _ in range(n)]


def test_ik_baseline_reaches_at_the_hand_computed_step():
    arms = _arms(2)
    max_step = arms[0].max_step_deg  # 180 deg/s * 0.15 s = 27 deg
    assert max_step == 27.0
    targets = joint_targets([[54.0], [-27.0]])
    log = StepLog()
    res = _run(IKController(max_step), arms, 1, targets, [Phase("p", "none", "towards", 2)],
                      MetricsSpec(), [0, 1], log)
    rows = res.target_rows
    assert len(rows) == 4  # 2 runs x 2 targets
    # 54 deg away: 27, 0 -> at target from step 2, reached on step 2 + 99.
    assert [r["steps_to_reach"] for r in rows if r["seed"] == 0] == [101.0, 102.0]
    assert all(r["reached"] == 1 and r["mean_dist_deg"] == 0.0 for r in rows)
    steps = log.frame()
    first = steps[(steps.seed == 0) & (steps.target_id == 10)]
    assert first["step"].tolist() == list(range(101))
    np.testing.assert_allclose(first["angle_deg"].to_numpy()[:3], [27.0, 54.0, 54.0])


def test_schedule_count_steps_against_a_per_run_count():
    """The loop's one-pass count over the runs: each counted run's step and target counters move
    by one, the others stay, and a phase ends when its targets or steps are used up."""
    rng = np.random.default_rng(4)
    phases = [Phase("a", "towards", "towards", targets=2), Phase("b", "none", "away", steps=7),
              Phase("c", "away", "away", targets=1)]
    sched = Schedule(phases, 5)
    for _ in range(40):
        rows = ~sched.finished & (rng.random(5) < 0.8)
        done = rng.random(5) < 0.3
        before = sched.state_dict()
        over = sched.count_steps(rows, done)
        for b in range(5):  # the reference: one run at a time, from the phase's own fields
            step, hit = int(rows[b]), int(rows[b] and done[b])
            assert sched.step_in_target[b] == before["step_in_target"][b] + step
            assert sched.steps_in_phase[b] == before["steps_in_phase"][b] + step
            assert sched.done_in_phase[b] == before["done_in_phase"][b] + hit
            assert sched.ptr[b] == before["ptr"][b] + hit
            p = sched.phase(b)
            used_up = ((p.targets is not None and sched.done_in_phase[b] >= p.targets)
                       or (p.steps is not None and sched.steps_in_phase[b] >= p.steps))
            assert bool(over[b]) == (bool(rows[b]) and used_up), b
        for b in np.flatnonzero(over):
            sched.next_phase(b)
    assert sched.finished.any() and sched.phase_ix.max() >= 2


def test_runs_side_by_side_score_as_each_run_alone():
    """Runs that end their targets and phases at different cycles (a phase cut by its step
    count, timeouts, the last phase ending early for some) give the rows each gives alone."""
    targets = joint_targets([[54.0], [-27.0], [130.0], [5.0], [-80.0]])
    phases = [Phase("a", "none", "towards", targets=2), Phase("b", "none", "away", steps=150),
              Phase("c", "none", "towards", targets=2)]
    metrics = MetricsSpec(timeout_steps=120)
    speed_deg = [27.0, 3.0, 1.0]  # per seed: each run reaches (or times out) at its own pace

    class Stepper:
        name = "stepper"

        def __init__(self, seeds):
            self.speed = np.array([speed_deg[s] for s in seeds])[:, None]

        def step(self, active, angle, target, r_up, r_down, plastic, keep_traces=None):
            d = np.clip(target - angle, -self.speed, self.speed)
            z = np.zeros_like(angle)
            return StepOut(d, z.astype(np.int64), z.astype(np.int64), z, z, z)

    def loop(rows):
        res = _run(Stepper(rows), _arms(len(rows)), 1, targets, phases, metrics, list(rows),
                          StepLog(enabled=False))
        # (NaN, a cut target's steps, compared as a string)
        return [{k: "nan" if isinstance(v, float) and np.isnan(v) else v for k, v in r.items()}
                for r in res.target_rows]

    together = loop([0, 1, 2])
    alone = [loop([b]) for b in range(3)]
    for b in range(3):
        assert [r for r in together if r["seed"] == b] == alone[b]
    # the three runs took different paths: other steps to reach, other targets cut or timed out
    assert len({str([(r["target_id"], r["steps_to_reach"]) for r in rows]) for rows in alone}) == 3


def test_timeout_and_phase_cut_by_steps():
    arms = _arms(1)
    targets = joint_targets([[90.0], [10.0]])
    metrics = MetricsSpec(timeout_steps=30)
    phases = [Phase("a", "none", "towards", steps=45), Phase("b", "none", "away", targets=1)]
    res = _run(Frozen(), arms, 1, targets, phases, metrics, [0], StepLog(enabled=False))
    rows = res.target_rows
    # target 10 times out at 30 steps; target 11 is cut after 15 more steps when phase a ends;
    # in phase b (goal away, > 120 deg) the same target 11 times out again.
    assert [(r["phase"], r["target_id"], r["reached"]) for r in rows] == [
        ("a", 10, 0), ("a", 11, 0), ("b", 11, 0)]
    assert np.isnan(rows[0]["steps_to_reach"]) and np.isnan(rows[1]["steps_to_reach"])
    assert res.steps == 30 + 15 + 30


def test_away_goal_reached_by_staying_far():
    arms = _arms(1)
    targets = joint_targets([[150.0]])
    res = _run(Frozen(), arms, 1, targets, [Phase("x", "none", "away", 1)], MetricsSpec(),
                      [3], StepLog(enabled=False))
    assert res.target_rows[0]["reached"] == 1 and res.target_rows[0]["steps_to_reach"] == 100
    assert res.target_rows[0]["seed"] == 3


def test_interrupt_keeps_every_finished_target():
    arms = _arms(1)
    targets = joint_targets([[27.0], [54.0], [81.0]])

    def stop_after(n_done, step):
        if step == 150:  # the first target is done (step 100), the second is under way
            raise KeyboardInterrupt

    res = _run(IKController(27.0), arms, 1, targets, [Phase("p", "none", "towards", 3)],
                      MetricsSpec(), [0], StepLog(), on_step=stop_after)
    assert res.interrupted and res.steps == 150
    assert [r["target_id"] for r in res.target_rows] == [10]


def test_pacer_holds_cycles_to_the_wall_clock_and_counts_overruns():
    from dreach.loop import Pacer

    now = [100.0]
    slept = []

    def sleep(dt):
        slept.append(round(dt, 9))
        now[0] += dt

    pacer = Pacer(0.15, clock=lambda: now[0], sleep=sleep)
    for work_s in (0.05, 0.10, 0.20, 0.01):
        now[0] += work_s  # the cycle's work
        pacer.tick()
    # deadlines at 100 + k*0.15 from the first cycle's start (100 - 0.15 + 0.05 = 99.9):
    # cycle 1 ends exactly on time, 2 waits 0.05, 3 overruns by 0.05, 4 waits 0.09
    assert slept == [0.0, 0.05, 0.09]
    stats = pacer.stats()
    assert stats["cycles"] == 4 and stats["overruns"] == 1
    assert abs(stats["max_late_ms"] - 50.0) < 1e-6


class Recording(Frozen):
    """A frozen arm that keeps the plastic flags the loop passed in every cycle."""

    def __init__(self):
        self.plastic = []

    def step(self, active, angle, target, r_up, r_down, plastic, keep_traces=None):
        self.plastic.append(np.array(plastic, copy=True))
        return super().step(active, angle, target, r_up, r_down, plastic)


def _rest_flags(phases, q_targets, rest_after_hold_steps=100, metrics=None):
    """The plastic flags of a 2-joint arm that never moves, its targets given from its start."""
    arms = _arms(1, dof=2)
    start = arms[0].reset()
    targets = joint_targets([[start[0] + a, start[1] + b] for a, b in q_targets])
    ctrl = Recording()
    res = _run(ctrl, arms, 2, targets, phases, metrics or MetricsSpec(), [0],
                      StepLog(enabled=False), rest_after_hold_steps=rest_after_hold_steps)
    return np.array(ctrl.plastic)[:, 0], res


def test_rest_after_hold_steps_freezes_a_joint_once_it_held_its_own_target():
    """Joint 1 sits 4.9 deg from its target (at goal, below reach_deg 5), joint 2 30 deg away (the
    arm's mean 17.45 is off target): joint 1 learns for its 100 held steps, then rests until the
    next target; joint 2 learns throughout. Without the rule nothing rests."""
    metrics = MetricsSpec(timeout_steps=150)
    flags, res = _rest_flags([Phase("p", "towards", "towards", targets=2)], [(4.9, 30.0), (40, 30)],
                             metrics=metrics)
    assert flags.shape == (300, 2) and [r["reached"] for r in res.target_rows] == [0, 0]
    # cycle k is stepped with the trackers of k steps: joint 1's 100th held step is step 100
    assert flags[:100, 0].all() and not flags[100:150, 0].any()
    assert flags[150:, 0].all()  # the next target: 40 deg away, learning again
    assert flags[:, 1].all()
    flags, _ = _rest_flags([Phase("p", "towards", "towards", targets=2)], [(4.9, 30.0), (40, 30)],
                           rest_after_hold_steps=None, metrics=metrics)
    assert flags.shape == (300,) and flags.all()


def test_rest_after_hold_steps_under_away_and_none():
    """Goal away: a joint beyond away_deg (120) holds its goal and rests after 100 steps; exactly
    5.0 deg is not at a towards goal (strict, as the metric); reward none learns nothing."""
    metrics = MetricsSpec(timeout_steps=150)
    flags, _ = _rest_flags([Phase("p", "away", "away", steps=150)], [(150.0, 3.0)], metrics=metrics)
    assert flags[:100, 0].all() and not flags[100:, 0].any() and flags[:, 1].all()
    flags, _ = _rest_flags([Phase("p", "towards", "towards", steps=150)], [(5.0, -30.0)],
                           metrics=metrics)
    assert flags.all()
    flags, _ = _rest_flags([Phase("p", "none", "towards", steps=20)], [(1.0, 1.0)])
    assert not flags.any()


def test_rest_after_fewer_held_steps_than_the_reach_and_through_misses():
    """With 30 steps a joint rests after its 30th held step; the rest holds when it later leaves
    its target (a joint 4.9 deg off for 40 steps, then 30 deg off: the arm never moves)."""
    arms = _arms(1, dof=2)
    start = arms[0].reset()
    targets = joint_targets([[start[0] + 4.9, start[1] + 30.0], [start[0] + 40, start[1] + 4.0]])
    ctrl = Recording()
    _run(ctrl, arms, 2, targets, [Phase("p", "towards", "towards", targets=2)],
                MetricsSpec(timeout_steps=60), [0], StepLog(enabled=False),
                rest_after_hold_steps=30)
    flags = np.array(ctrl.plastic)[:, 0]
    assert flags[:30, 0].all() and not flags[30:60, 0].any()  # first target: joint 1 rests
    assert flags[:60, 1].all()
    assert flags[60:90, 1].all() and not flags[90:, 1].any()  # second target: joint 2 rests
    assert flags[60:, 0].all()


def test_loop_state_round_trip_keeps_the_joint_trackers_and_rest_flags():
    """A checkpoint of the loop carries every joint's tracker and rest flag (resume is exact)."""
    from dreach.loop import LoopState

    arms = _arms(2, dof=2)
    targets = joint_targets([[10.0, 20.0], [30.0, 40.0]])
    phases = [Phase("p", "towards", "towards", targets=2)]
    st = LoopState.start(arms, 2, targets, phases, MetricsSpec())
    st.joint_tracker.update(np.array([1.0, 9.0, 2.0, 3.0]))
    st.rested[1, 0] = True
    back = LoopState.from_state(st.state_dict(), _arms(2, dof=2), 2, targets, phases, MetricsSpec())
    np.testing.assert_array_equal(back.rested, [[False, False], [True, False]])
    for key, value in st.joint_tracker.state_dict().items():
        np.testing.assert_array_equal(getattr(back.joint_tracker, key), value, err_msg=key)
    assert back.joint_tracker.hold.tolist() == [1, 0, 1, 1]


class KeepRecording(Frozen):
    """:class:`Frozen`, keeping the ``keep_traces`` it is given per cycle."""

    def __init__(self):
        self.keep = []

    def step(self, active, angle, target, r_up, r_down, plastic, keep_traces=None):
        self.keep.append(None if keep_traces is None else np.array(keep_traces, copy=True))
        return super().step(active, angle, target, r_up, r_down, plastic)


def test_traces_are_dropped_only_once_no_remaining_phase_learns():
    """Phases towards (5 steps), none (5), away (5), none (5) with ``learns_after`` False: the
    traces are kept through the third phase (a later one learns), dropped in the last; with
    ``learns_after`` True (the default) they are never dropped."""
    phases = [Phase("a", "towards", "towards", steps=5), Phase("b", "none", "towards", steps=5),
              Phase("c", "away", "towards", steps=5), Phase("d", "none", "towards", steps=5)]
    sched = Schedule(phases, 2)
    sched.phase_ix[:] = [1, 3]
    np.testing.assert_array_equal(sched.learns_from_now(), [True, False])
    for learns_after, expect in ((False, [True] * 15 + [False] * 5), (True, [None] * 20)):
        ctrl = KeepRecording()
        _run(ctrl, _arms(1), 1, joint_targets([[10.0]]), phases, MetricsSpec(), [0],
                    StepLog(enabled=False), learns_after=learns_after)
        assert [None if k is None else bool(k[0]) for k in ctrl.keep] == expect


def test_frozen_evaluation_without_traces_scores_the_same_rows():
    """The SNN controller on 3 runs (one engine), trained 30 cycles, then a frozen evaluation of
    3 targets: the same target rows whether the traces are dropped (``learns_after`` False) or
    kept, and only then are they marked stale."""
    from dreach.loop import SNNController
    from dreach.snn.batch import RunNetworks
    from dreach.spec import NetworkSpec

    metrics = MetricsSpec(reach_deg=20.0, hold_steps=3, miss_reset_steps=2, timeout_steps=40)
    rows = {}
    for learns_after in (True, False):
        nets = RunNetworks(NetworkSpec(preset="dreach"), 3, 1, [5, 6, 7])
        arms = _arms(3)
        start = arms[0].reset()[0]
        targets = joint_targets([[start + 30.0], [start - 30.0], [start + 10.0]])
        _run(SNNController(nets), arms, 1, targets, [Phase("t", "towards", "towards", steps=30)],
                    metrics, [5, 6, 7], StepLog(enabled=False))
        res = _run(SNNController(nets), arms, 1, targets,
                          [Phase("e", "none", "towards", targets=3)], metrics, [5, 6, 7],
                          StepLog(enabled=False), learns_after=learns_after)
        rows[learns_after] = [{k: "nan" if isinstance(v, float) and np.isnan(v) else v
                               for k, v in r.items()} for r in res.target_rows]
        assert nets.state_dict()["traces_kept"].all() == learns_after
    assert len(rows[False]) == 9 and rows[False] == rows[True]


def test_position_targets_leave_the_orientation_error_unmeasured():
    """A dataset of position goals (orientation free): the rows' ee_rot_err_deg is NaN, the
    position error is measured as for poses."""
    arms = _arms(1)
    q = np.array([[20.0]])
    pos, quat = arms[0].fk_deg(np.concatenate([q[0], np.zeros(arms[0].n_joints - 1)]))
    rows = {}
    for position_only in (False, True):
        ts = TargetSet(np.array([1]), np.concatenate([q, np.zeros((1, arms[0].n_joints - 1))], axis=1),
                       pos[None], quat[None], position_only=position_only)
        rows[position_only] = _run(IKController(27.0), arms, 1, ts, [Phase("p", "none", "towards", 1)],
                                   MetricsSpec(), [0], StepLog(enabled=False)).target_rows[0]
    assert rows[False]["ee_rot_err_deg"] < 1e-3 and np.isnan(rows[True]["ee_rot_err_deg"])
    assert rows[True]["ee_pos_err_mm"] == rows[False]["ee_pos_err_mm"] < 1e-3
