"""BatchFK, the tool poses of a batch of arms in one compiled call, against independent FKs:
the UR5's published DH table, the chain's own loop, the description's numpy FK and pybullet."""

from __future__ import annotations

import numpy as np
import pytest
from reference import ur5_dh_fk

from dreach.arms.sim import Arm
from dreach.arms.sim.chain import chain_fk_matrix
from dreach.arms.sim.fk import BatchFK
from dreach.geometry import quat_xyzw_to_matrix
from dreach.spec import RobotSpec
from dreach.urdf.chain import chain_robot
from dreach.urdf.describe import BUILTIN, builtin_robot

DH_TOL_M = 1e-9  # the URDF rounds the DH geometry (its rpy digits of pi): measured 5e-12 m, 1.4e-11
SAME_CHAIN_TOL = 1e-12  # the same chain multiplied in another order: round-off (6e-15 m at 300 joints)
PYBULLET_POS_TOL_M = 1e-7  # pybullet's link states (its documented agreement with the numpy FK)
PYBULLET_ROT_TOL = 1e-6


def _angles(robot, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.lower_deg, robot.upper_deg,
                                               size=(n, robot.n_joints))


def test_ur5_equals_the_dh_table() -> None:
    """Every arm of a 200-arm batch: position within 1e-9 m and rotation within 1e-9 of the
    published DH table's."""
    robot = builtin_robot("ur5")
    q = _angles(robot, 200, 1)
    rot, pos = BatchFK(robot).poses(q)
    ref = np.array([ur5_dh_fk(row) for row in q])
    assert np.abs(pos - ref[:, :3, 3]).max() < DH_TOL_M
    assert np.abs(rot - ref[:, :3, :3]).max() < DH_TOL_M


@pytest.mark.parametrize("n", [1, 2, 13, 64, 300])
def test_chain_equals_its_own_loop(n: int) -> None:
    robot = chain_robot(n)
    q = _angles(robot, 20, n)
    rot, pos = BatchFK(robot).poses(q)
    ref = np.array([chain_fk_matrix(row) for row in q])
    np.testing.assert_allclose(pos, ref[:, :3, 3], rtol=0, atol=SAME_CHAIN_TOL)
    np.testing.assert_allclose(rot, ref[:, :3, :3], rtol=0, atol=SAME_CHAIN_TOL)


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_every_builtin_equals_the_descriptions_numpy_fk(name: str) -> None:
    """Angles past the limits are clipped as the arm clips them."""
    robot = builtin_robot(name)
    q = _angles(robot, 100, 2) + np.where(np.arange(robot.n_joints) % 2, 30.0, -30.0)
    rot, pos = BatchFK(robot).poses(q)
    ref = robot.fk_matrix(np.clip(q, robot.lower_deg, robot.upper_deg))
    np.testing.assert_allclose(pos, ref[:, :3, 3], rtol=0, atol=SAME_CHAIN_TOL)
    np.testing.assert_allclose(rot, ref[:, :3, :3], rtol=0, atol=SAME_CHAIN_TOL)


@pytest.mark.parametrize("spec", [RobotSpec(kind="ur5"), RobotSpec(kind="urdf", name="panda")],
                         ids=["ur5", "panda"])
def test_equals_pybullet(spec: RobotSpec) -> None:
    with Arm(spec) as arm:
        q = _angles(arm.description, 10, 3)
        rot, pos = BatchFK(arm.description).poses(q)
        for k, row in enumerate(q):
            pb_pos, pb_quat = arm.fk_deg(row)  # pybullet getLinkState
            np.testing.assert_allclose(pos[k], pb_pos, rtol=0, atol=PYBULLET_POS_TOL_M)
            np.testing.assert_allclose(rot[k], quat_xyzw_to_matrix(pb_quat), rtol=0,
                                       atol=PYBULLET_ROT_TOL)


def test_position_errors_are_the_tool_distances_of_the_live_arms() -> None:
    robot = builtin_robot("ur5")
    fk = BatchFK(robot)
    q = _angles(robot, 7, 4)
    target = np.random.default_rng(5).uniform(-0.5, 0.5, size=(7, 3))
    live = np.array([1, 0, 1, 1, 0, 1, 1], dtype=bool)
    err = fk.position_errors_mm(q, live, target)
    ref = 1000.0 * np.linalg.norm(robot.fk_matrix(q)[:, :3, 3] - target, axis=1)
    np.testing.assert_allclose(err[live], ref[live], rtol=0, atol=1e-9)
    assert np.isnan(err[~live]).all()


def test_wrong_joint_count_is_refused() -> None:
    with pytest.raises(ValueError, match=r"allowed: \(R, 6\)"):
        BatchFK(builtin_robot("ur5")).poses(np.zeros((3, 5)))
