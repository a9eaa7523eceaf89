"""The Arm on described robots: home start pose, per-joint URDF speed limits, dynamic stepping."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.arms.sim import Arm
from dreach.spec import RobotSpec
from dreach.urdf.describe import BUILTIN, builtin_robot


def test_panda_starts_at_home_and_clips_to_its_limits() -> None:
    """The Panda starts at its 'ready' pose (its all-zero pose is outside joint 4's range) and a
    command past a limit stops on it."""
    with Arm(RobotSpec(kind="urdf", name="panda")) as arm:
        np.testing.assert_array_equal(arm.reset(), [0, -45, 0, -135, 0, 90, 45])
        q = arm.joint_angles_deg()
        for _ in range(20):
            q = arm.command(q + np.array([0, 0, 0, 30.0, 0, 0, 0]))
        assert q[3] == pytest.approx(np.rad2deg(-0.0698), abs=1e-9)


def test_kinova_moves_at_its_urdf_speed() -> None:
    """Kinova's URDF allows 36 deg/s (joints 1-3) and 48 deg/s (4-6): 5.4 and 7.2 deg per
    150 ms cycle, below the spec's 180 deg/s."""
    with Arm(RobotSpec(kind="urdf", name="kinova")) as arm:
        q0 = arm.reset()
        q1 = arm.command(q0 + 100.0)
        np.testing.assert_allclose(q1 - q0, [5.4, 5.4, 5.4, 7.2, 7.2, 7.2], atol=1e-9)
        assert arm.max_step_deg == pytest.approx(27.0)


def test_spec_speed_limit_applies_when_lower() -> None:
    with Arm(RobotSpec(kind="urdf", name="panda", max_speed_deg_s=20.0)) as arm:
        q0 = arm.reset()
        np.testing.assert_allclose(arm.command(q0 + 10.0) - q0, 3.0, atol=1e-9)


@pytest.mark.parametrize("name", ["panda", "xarm7", "so100"])
def test_dynamic_stepping_reaches_nearby_command(name: str) -> None:
    """pybullet position control (gravity on, URDF efforts) reaches +-5 deg from home within
    0.1 deg in 3 cycles (measured worst over the built-in arms: 0.018 deg, Kinova)."""
    with Arm(RobotSpec(kind="urdf", name=name, stepping="dynamic")) as arm:
        q0 = arm.reset()
        steps = np.where(np.arange(arm.n_joints) % 2 == 0, 5.0, -5.0)
        target = np.clip(q0 + steps, arm.lower_deg, arm.upper_deg)
        for _ in range(3):
            q = arm.command(target)
        np.testing.assert_allclose(q, target, atol=0.1)


def test_every_builtin_has_its_tool_link_in_pybullet() -> None:
    """pybullet finds each built-in's tool link (the pose comes from that link, not a default)."""
    for name in BUILTIN:
        with Arm(RobotSpec(kind="urdf", name=name)) as arm:
            pos, _ = arm.tool_pose()
            np.testing.assert_allclose(pos, builtin_robot(name).home_tool_matrix()[:3, 3], atol=1e-6)


def test_numpy_fk_equals_pybullet_fk_and_a_kinematic_arm_never_loads_pybullet() -> None:
    """The loop's poses (numpy_fk_deg, the description's FK) equal pybullet's getLinkState within
    1e-7 m and 1e-6 in each rotation-matrix entry, for every built-in arm at random angles; an arm
    stepped kinematically and asked only for numpy FK opens no pybullet client (it costs ~0.4 s)."""
    from dreach.geometry import quat_xyzw_to_matrix

    rng = np.random.default_rng(7)
    specs = [RobotSpec(kind="ur5", dof=6)] + [RobotSpec(kind="urdf", name=n) for n in BUILTIN]
    for spec in specs:
        with Arm(spec) as arm:
            poses = []
            for _ in range(5):
                arm.command(rng.uniform(arm.lower_deg, arm.upper_deg))
                q = arm.joint_angles_deg()
                poses.append((q, *arm.numpy_fk_deg(q)))
            assert arm._client is None, f"{arm.name}: pybullet loaded by a kinematic step"
            for q, pos, quat in poses:
                pb_pos, pb_quat = arm.fk_deg(q)
                np.testing.assert_allclose(pos, pb_pos, atol=1e-7, err_msg=arm.name)
                np.testing.assert_allclose(quat_xyzw_to_matrix(quat), quat_xyzw_to_matrix(pb_quat),
                                           atol=1e-6, err_msg=arm.name)
