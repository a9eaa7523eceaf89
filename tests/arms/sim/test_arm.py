"""The Arm: UR5 FK against the published DH table, stepping limits, determinism, chain FK."""

from __future__ import annotations

import numpy as np
import pytest
from reference import rot_axis, ur5_dh_fk

from dreach.arms.sim import Arm, command_arms
from dreach.arms.sim.chain import (
    CHAIN_LINK_M,
    chain_axes,
    chain_fk,
    quat_xyzw_to_matrix,
)
from dreach.exceptions import RobotError
from dreach.spec import RobotSpec

FK_POS_TOL_M = 1e-4
FK_ROT_TOL = 1e-5  # max abs difference of rotation-matrix entries (pybullet keeps floats)


@pytest.fixture(scope="module")
def ur5() -> Arm:
    with Arm(RobotSpec()) as arm:
        yield arm


def test_ur5_fk_matches_dh_table(ur5: Arm) -> None:
    """pybullet FK of tool0 equals Rz(pi) * DH(q) on 50 random configurations within limits."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(ur5.lower_deg, ur5.upper_deg)
        pos, quat = ur5.fk_deg(q)
        ref = ur5_dh_fk(q)
        np.testing.assert_allclose(pos, ref[:3, 3], atol=FK_POS_TOL_M)
        np.testing.assert_allclose(quat_xyzw_to_matrix(quat), ref[:3, :3], atol=FK_ROT_TOL)


def test_ur5_limits_and_zero_pose(ur5: Arm) -> None:
    """Documented limits (+-360, elbow +-180, 180 deg/s) and the stretched zero pose."""
    np.testing.assert_array_equal(ur5.upper_deg, [360, 360, 180, 360, 360, 360])
    np.testing.assert_array_equal(ur5.lower_deg, -ur5.upper_deg)
    assert ur5.max_step_deg == pytest.approx(27.0)
    ur5.reset()
    pos, _ = ur5.tool_pose()
    # a2 + a3 = 0.81725, d4 + d6 = 0.19145, d1 - d5 = -0.005491 (DH table, base turned by pi)
    np.testing.assert_allclose(pos, [0.81725, 0.19145, -0.005491], atol=1e-6)


def test_fk_deg_restores_state(ur5: Arm) -> None:
    """fk_deg leaves the arm's angles and pose as they were."""
    q0 = np.array([10.0, -20, 30, -40, 50, -60])
    ur5.reset(q0)
    before = ur5.tool_pose()
    ur5.fk_deg(np.zeros(6))
    np.testing.assert_array_equal(ur5.joint_angles_deg(), q0)
    np.testing.assert_allclose(ur5.tool_pose()[0], before[0], atol=1e-12)


def test_kinematic_step_respects_speed_and_limits() -> None:
    """Each joint moves by min(|error|, max_step) towards the command, never past the limits."""
    rng = np.random.default_rng(1)
    with Arm(RobotSpec(max_speed_deg_s=100.0), step_ms=150.0) as arm:
        assert arm.max_step_deg == pytest.approx(15.0)
        q = arm.reset(np.array([0.0, 0, 170, 0, 355, -350]))
        for _ in range(200):
            cmd = q + rng.uniform(-40, 40, 6)
            new = arm.command(cmd)
            bounded = np.clip(cmd, arm.lower_deg, arm.upper_deg)
            expect = q + np.clip(bounded - q, -15.0, 15.0)
            np.testing.assert_allclose(new, expect, atol=1e-12)
            assert np.all(np.abs(new - q) <= 15.0 + 1e-12)
            assert np.all(new <= arm.upper_deg) and np.all(new >= arm.lower_deg)
            q = new
        # driven into the elbow's limit, it stops exactly at 180
        for _ in range(40):  # 40 * 15 deg covers the whole +-180 range
            q = arm.command(q + np.array([0, 0, 30.0, 0, 0, 0]))
        assert q[2] == 180.0


def test_two_arms_same_commands_identical() -> None:
    """Two arms (own pybullet clients) given the same commands reach identical angles and poses."""
    rng = np.random.default_rng(2)
    cmds = rng.uniform(-200, 200, (30, 6))
    with Arm(RobotSpec()) as a, Arm(RobotSpec()) as b:
        for c in cmds:
            np.testing.assert_array_equal(a.command(c), b.command(c))
        np.testing.assert_array_equal(a.tool_pose()[0], b.tool_pose()[0])


def test_command_arms_gives_each_arm_its_own_command_result() -> None:
    """Arms stepped together reach bit for bit what ``command`` gives each alone, also at the
    limits and the speed bound; a dynamic arm among them is stepped on its own."""
    rng = np.random.default_rng(3)
    spec = RobotSpec(max_speed_deg_s=100.0)
    together = [Arm(spec) for _ in range(4)]
    alone = [Arm(spec) for _ in range(4)]
    try:
        for a, b, q0 in zip(together, alone, rng.uniform(-360, 360, (4, 6)), strict=True):
            a.reset(q0)
            b.reset(q0)
        for _ in range(60):
            cmds = np.array([a.joint_angles_deg() for a in alone]) + rng.uniform(-60, 60, (4, 6))
            got = command_arms(together, cmds)
            expect = np.array([b.command(c) for b, c in zip(alone, cmds, strict=True)])
            np.testing.assert_array_equal(got, expect)
            for a, row in zip(together, got, strict=True):
                np.testing.assert_array_equal(a.joint_angles_deg(), row)
        np.testing.assert_array_equal(together[1].tool_pose()[0], alone[1].tool_pose()[0])
        chain = RobotSpec(kind="chain", dof=6)
        dynamic = chain.model_copy(update={"stepping": "dynamic"})
        slow = chain.model_copy(update={"max_speed_deg_s": 20.0})
        cmds = np.full((2, 6), 5.0)
        for specs in ((dynamic, chain), (chain, dynamic), (chain, slow), (slow, chain)):
            arms = [Arm(s) for s in specs]
            refs = [Arm(s) for s in specs]
            try:
                got = command_arms(arms, cmds)
                for row, ref, c in zip(got, refs, cmds, strict=True):
                    np.testing.assert_array_equal(row, ref.command(c))
                assert np.all(got != 0.0)  # each moved, the slow one by its own 3 deg
            finally:
                for a in arms + refs:
                    a.close()
    finally:
        for a in together + alone:
            a.close()


def test_wrong_joint_count_is_robot_error(ur5: Arm) -> None:
    """A command with the wrong length raises RobotError, not a numpy broadcast error."""
    with pytest.raises(RobotError, match="expected 6 joint angles"):
        ur5.command(np.zeros(5))


def _chain_reference(q_deg: np.ndarray) -> np.ndarray:
    """Plain loop over 4x4 transforms: rotate about the axis, then translate one link along z."""
    t = np.eye(4)
    for axis, q in zip(chain_axes(len(q_deg)), np.deg2rad(q_deg)):
        rot = np.eye(4)
        rot[:3, :3] = rot_axis(axis, q)
        step = np.eye(4)
        step[2, 3] = CHAIN_LINK_M
        t = t @ rot @ step
    return t


@pytest.mark.parametrize("n", [1, 7, 64])
def test_chain_fk_pybullet_and_numpy(n: int) -> None:
    """The chain URDF loads; pybullet FK = numpy FK = a plain product of 4x4 transforms."""
    rng = np.random.default_rng(n)
    with Arm(RobotSpec(kind="chain", dof=n)) as arm:
        assert arm.n_joints == n and len(arm.joint_names) == n
        np.testing.assert_array_equal(arm.upper_deg, np.full(n, 180.0))
        for _ in range(5):
            q = rng.uniform(-180, 180, n)
            arm.set_joint_angles_deg(q)
            ref = _chain_reference(q)
            pb_pos, pb_quat = arm.pybullet_tool_pose()
            np_pos, np_quat = arm.tool_pose()
            np.testing.assert_allclose(np_pos, ref[:3, 3], atol=1e-9)
            np.testing.assert_allclose(quat_xyzw_to_matrix(np_quat), ref[:3, :3], atol=1e-9)
            np.testing.assert_allclose(pb_pos, ref[:3, 3], atol=FK_POS_TOL_M)
            np.testing.assert_allclose(quat_xyzw_to_matrix(pb_quat), ref[:3, :3], atol=FK_ROT_TOL)


def test_big_chain_numpy_fk_straight_line() -> None:
    """A 4096-joint chain at zero is a vertical line 409.7 m high (numpy FK, no pybullet)."""
    pos, quat = chain_fk(np.zeros(4096))
    np.testing.assert_allclose(pos, [0, 0, 4096 * CHAIN_LINK_M], atol=1e-9)
    np.testing.assert_allclose(quat, [0, 0, 0, 1], atol=1e-12)


DYN_TOL_DEG = 0.5


def test_dynamic_mode_reaches_nearby_command() -> None:
    """Dynamic stepping (pybullet position control, gravity on) reaches a command 10 deg away
    within 0.5 deg after 3 cycles (0.45 s), and no joint moves faster than the speed limit."""
    target = np.array([10.0, -10.0, 10.0, -10.0, 10.0, -10.0])
    with Arm(RobotSpec(stepping="dynamic")) as arm:
        q = arm.reset()
        for _ in range(3):
            new = arm.command(target)
            assert np.all(np.abs(new - q) <= arm.max_step_deg + 0.5)
            q = new
        np.testing.assert_allclose(q, target, atol=DYN_TOL_DEG)


def test_dynamic_chain_small_and_refused_when_long() -> None:
    """A 7-joint chain in dynamic mode reaches a 10 deg command within 0.5 deg in 3 cycles;
    longer chains are refused with a RobotError (pybullet diverges on them)."""
    with Arm(RobotSpec(kind="chain", dof=7, stepping="dynamic")) as arm:
        for _ in range(3):
            q = arm.command(np.full(7, 10.0))
        np.testing.assert_allclose(q, 10.0, atol=DYN_TOL_DEG)
    with pytest.raises(RobotError, match="dynamic stepping supports dof <= 7"):
        Arm(RobotSpec(kind="chain", dof=8, stepping="dynamic"))
