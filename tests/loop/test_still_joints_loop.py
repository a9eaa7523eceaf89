"""The loop moves every controller's arms through :meth:`dreach.arms.sim.arm.Arm.move`'s rule
(``robot.still_joints``): a kinematic loop's rows do not depend on it; under dynamic stepping a
held arm does not follow its sag, and the IK baseline and the agents' moves go through it too."""

from __future__ import annotations

import pandas as pd
import pytest
from tiny import joint_targets

from dreach.arms.sim import Arm
from dreach.loop import ActionController, IKController, Phase, ReachLoop, SNNController, closed_loop
from dreach.loop.results import StepLog
from dreach.snn.batch import RunNetworks
from dreach.spec import MetricsSpec, NetworkSpec, RobotSpec

DYNAMIC = {"stepping": "dynamic", "position_gain": 1.0}


def _run(controller, robot: RobotSpec, targets, metrics: MetricsSpec, compiled: bool = True,
         reward: str = "none"):
    """One run's (target rows, step rows) of a phase over ``targets`` (``reward``: none, frozen)."""
    arms = [Arm(robot)]
    try:
        loop = ReachLoop(controller, arms, robot.dof, targets,
                         [Phase("p", reward, "towards", targets=len(targets))], metrics, [0],
                         StepLog(enabled=True))
        if not compiled:
            loop._compiled = False  # the rule-by-rule path on the same kinematic arms
        loop.reset()
        res = closed_loop(loop)
        return pd.DataFrame(res.target_rows), loop.recorder.frame()
    finally:
        arms[0].close()


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "rule_by_rule"])
def test_a_kinematic_loop_has_the_same_rows_held_or_not(compiled):
    """Kinematic stepping, a graded_precise network learning: the same target and step rows with
    still_joints follow and hold, on both of the loop's paths."""
    targets = joint_targets([[20.0, -5.0], [-8.0, 12.0]])
    metrics = MetricsSpec(reach_deg=2.0, hold_steps=5, miss_reset_steps=2, timeout_steps=60)
    out = []
    for still in ("follow", "hold"):
        nets = RunNetworks(NetworkSpec(preset="graded_precise"), 1, 2, [4])
        out.append(_run(SNNController(nets), RobotSpec(dof=2, still_joints=still), targets,
                        metrics, compiled, reward="towards"))
    pd.testing.assert_frame_equal(out[0][0], out[1][0])
    pd.testing.assert_frame_equal(out[0][1], out[1][1])
    assert len(out[0][1]) > 40


def test_an_agent_left_still_under_gravity_is_held():
    """An agent's zero moves at the UR5's home pose (arm outstretched, gravity on), 40 cycles:
    held, the joints stay at the first cycle's offset; followed, the sag adds up 40 x."""
    metrics = MetricsSpec(reach_deg=1.0, hold_steps=100, timeout_steps=40)
    last, first = {}, {}
    for still in ("follow", "hold"):
        rows, steps = _run(ActionController(1, 6), RobotSpec(**DYNAMIC, still_joints=still),
                           joint_targets([[0.0] * 6]), metrics)
        assert len(rows) == 1 and len(steps) == 40 * 6
        first[still] = steps.loc[steps["step"] == 0, "dist_deg"].max()
        last[still] = steps.loc[steps["step"] == 39, "dist_deg"].max()
    assert first["hold"] == first["follow"] > 0.0
    assert last["hold"] <= 1.01 * first["hold"]
    assert last["follow"] == pytest.approx(40 * first["follow"], rel=0.05)


def test_ik_and_a_network_through_a_held_dynamic_loop_reach_and_repeat():
    """Dynamic stepping with still_joints hold: the IK baseline reaches a 3-joint target by the
    1 deg rule in as many steps as followed (its moves are never exactly 0), a graded_precise
    network learning from scratch reaches its 2-joint targets by 2 deg, and a second run of each
    gives the same rows."""
    metrics = MetricsSpec(reach_deg=1.0, hold_steps=5, timeout_steps=60)
    ik = {}
    for still in ("follow", "hold", "hold"):
        got = _run(IKController(27.0), RobotSpec(**DYNAMIC, dof=3, still_joints=still),
                   joint_targets([[40.0, -30.0, 25.0]]), metrics)
        if still in ik:
            pd.testing.assert_frame_equal(got[1], ik[still][1])
        ik[still] = got
    assert ik["hold"][0]["reached"].all() and ik["follow"][0]["reached"].all()
    pd.testing.assert_series_equal(ik["hold"][0]["steps_to_reach"], ik["follow"][0]["steps_to_reach"])
    snn = []
    for _ in range(2):
        nets = RunNetworks(NetworkSpec(preset="graded_precise"), 1, 2, [4])
        snn.append(_run(SNNController(nets), RobotSpec(**DYNAMIC, dof=2, still_joints="hold"),
                        joint_targets([[20.0, -5.0], [-8.0, 12.0]]),
                        MetricsSpec(reach_deg=2.0, hold_steps=5, timeout_steps=200), reward="towards"))
    pd.testing.assert_frame_equal(snn[0][1], snn[1][1])
    assert snn[0][0]["reached"].all()
