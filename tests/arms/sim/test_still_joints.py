"""``robot.still_joints``: a joint the controller leaves still follows the angle read (the paper's
command) or is held at its setpoint.

Under dynamic stepping with gravity a position-controlled joint ends each cycle a little below its
command; commanded "the angle read" it follows that sag cycle after cycle, held it does not.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dreach.arms.sim.arm import Arm
from dreach.spec import RobotSpec

ROOT = Path(__file__).resolve().parents[3]
ARMS = [({"kind": "ur5"}, "ur5_test.csv"), ({"kind": "urdf", "name": "panda"}, "panda_test.csv")]


def _first_test_pose(csv: str) -> np.ndarray:
    frame = pd.read_csv(ROOT / "data" / csv)
    return frame[[c for c in frame.columns if c.endswith("_deg")]].to_numpy(dtype=float)[0]


def _drift_deg(robot: dict, csv: str, still_joints: str, cycles: int = 100) -> list[float]:
    """Largest joint drift from the first test pose after each cycle of no move."""
    q0 = _first_test_pose(csv)
    spec = RobotSpec(**robot, stepping="dynamic", position_gain=1.0, still_joints=still_joints)
    with Arm(spec) as arm:
        arm.set_joint_angles_deg(q0)
        zero = np.zeros(arm.n_joints)
        return [float(np.abs(arm.move(zero) - q0).max()) for _ in range(cycles)]


@pytest.mark.parametrize("robot, csv", ARMS, ids=["ur5", "panda"])
def test_a_held_joint_does_not_follow_the_sag(robot, csv):
    """No move for 100 cycles under gravity (position_gain 1.0): held, the joints stay at one
    cycle's offset (measured: UR5 0.00002 deg, Panda 0.0007 deg); following the angle read, the
    sag adds up to 100 x that after 100 cycles (0.0017 deg, 0.070 deg)."""
    held = _drift_deg(robot, csv, "hold")
    followed = _drift_deg(robot, csv, "follow")
    assert held[0] == followed[0] > 0.0  # the first cycle is the same command: where placed
    assert max(held) <= 1.01 * held[0] and max(held) < 1e-3
    assert followed[99] == pytest.approx(100 * followed[0], rel=0.05)


def test_a_moving_joint_is_commanded_the_angle_read_plus_its_move():
    """Held and followed arms given the same moves reach the same angles bit for bit while every
    joint moves and in the first still cycle; from the second still cycle on the held joints stay
    at the angles read when they stopped (within 0.001 deg over 30 cycles), the followed ones sag
    away; a joint moving beside held ones moves as it would alone."""
    spec = RobotSpec(stepping="dynamic", position_gain=1.0)
    arms = {k: Arm(spec.model_copy(update={"still_joints": k})) for k in ("follow", "hold")}
    try:
        start = np.array([10.0, -60.0, 40.0, -20.0, 30.0, 0.0])
        step = np.array([2.0, -1.5, 1.0, 0.5, -0.5, 1.0])
        for arm in arms.values():
            arm.set_joint_angles_deg(start)
        for _ in range(3):
            q = {k: a.move(step) for k, a in arms.items()}
            np.testing.assert_array_equal(q["follow"], q["hold"])
        stopped = q["hold"].copy()
        zero = np.zeros(6)
        q = {k: a.move(zero) for k, a in arms.items()}
        np.testing.assert_array_equal(q["follow"], q["hold"])
        for _ in range(30):
            q = {k: a.move(zero) for k, a in arms.items()}
        assert np.abs(q["hold"] - stopped).max() < 1e-3
        assert np.abs(q["follow"] - stopped).max() > 5 * np.abs(q["hold"] - stopped).max()
        one = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 3.0])  # the wrist moves, the others stay held
        before = arms["hold"].joint_angles_deg()
        after = arms["hold"].move(one)
        assert after[5] - before[5] == pytest.approx(3.0, abs=0.05)
        assert np.abs(after[:5] - stopped[:5]).max() < 1e-3
        assert arms["hold"].holds_still_joints and not arms["follow"].holds_still_joints
    finally:
        for a in arms.values():
            a.close()


def test_a_kinematic_arm_moves_the_same_either_way():
    """Kinematic stepping: a joint sits where it was commanded, so hold and follow (the default)
    give the same angles bit for bit, still or moving, at the speed and joint limits too."""
    assert RobotSpec().still_joints == "follow"
    rng = np.random.default_rng(4)
    arms = [Arm(RobotSpec(still_joints=k)) for k in ("follow", "hold")]
    try:
        assert not arms[1].holds_still_joints
        for _ in range(40):
            move = rng.uniform(-60, 60, 6) * (rng.random(6) < 0.5)
            a, b = (arm.move(move) for arm in arms)
            np.testing.assert_array_equal(a, b)
    finally:
        for a in arms:
            a.close()
