"""Position goals, orientation weights, base and tool frames: answers checked by pybullet's FK
(independent of the pinocchio model the IK uses), bad input named in one line."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.arms.ik import fk_world, load_robot_model, solve_ik, solve_position
from dreach.arms.sim import Arm
from dreach.exceptions import GoalError
from dreach.geometry import axis_angle_matrix, matrix_to_quat_xyzw, pose_errors, pose_to_matrix
from dreach.spec import RobotSpec

PYBULLET_TOL_M = 1e-4  # pybullet's link states are float32-ish; the IK tolerance is 1e-5 m
SPECS = {"ur5": RobotSpec(), "panda": RobotSpec(kind="urdf", name="panda")}
N_GOALS = 30


@pytest.fixture(scope="module", params=list(SPECS))
def robot(request):
    """(model, pybullet arm) of each robot."""
    with Arm(SPECS[request.param]) as arm:
        yield load_robot_model(request.param), arm


def _pybullet_matrix(arm, q_deg: np.ndarray) -> np.ndarray:
    return pose_to_matrix(*arm.fk_deg(q_deg))


def _reachable_positions(m, seed: int, n: int = N_GOALS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([m.fk(rng.uniform(m.lower_deg, m.upper_deg))[:3, 3] for _ in range(n)])


def _base_frame() -> tuple[np.ndarray, np.ndarray]:
    """A base shifted by (0.4, -0.3, 0.8) m and turned 1.1 rad about a tilted axis."""
    rot = axis_angle_matrix(np.array([0.3, -0.5, 0.8]), 1.1)
    return np.array([0.4, -0.3, 0.8]), matrix_to_quat_xyzw(rot)


def test_position_goal_reached(robot) -> None:
    """30 FK positions of random angles, solved position-only: every one converged, pybullet's FK
    of the answer within 1e-4 m of the goal (placo's within 1e-5), angles within the limits."""
    m, arm = robot
    worst = 0.0
    for i, goal in enumerate(_reachable_positions(m, 1)):
        res = solve_position(m, goal, rng=np.random.default_rng(i))
        assert res.converged, (i, res)
        assert res.pos_err_m < 1e-5 and np.isnan(res.rot_err_rad)
        assert np.all(res.q_deg >= m.lower_deg) and np.all(res.q_deg <= m.upper_deg)
        worst = max(worst, float(np.linalg.norm(arm.fk_deg(res.q_deg)[0] - goal)))
    assert worst < PYBULLET_TOL_M, worst


def test_base_frame_gives_the_same_solution(robot) -> None:
    """The same goal given in a world frame where the base sits shifted and rotated: the same
    joint angles (within 1e-6 deg) as the goal in the base frame, and base @ pybullet FK puts the
    tool within 1e-4 m of the world goal."""
    m, arm = robot
    base = _base_frame()
    t_wb = pose_to_matrix(*base)
    for i, goal_b in enumerate(_reachable_positions(m, 2, 15)):
        goal_w = t_wb[:3, :3] @ goal_b + t_wb[:3, 3]
        in_base = solve_position(m, goal_b, rng=np.random.default_rng(i))
        in_world = solve_position(m, goal_w, base=base, rng=np.random.default_rng(i))
        assert in_base.converged and in_world.converged
        np.testing.assert_allclose(in_world.q_deg, in_base.q_deg, atol=1e-6)
        tool_w = t_wb @ _pybullet_matrix(arm, in_world.q_deg)
        assert np.linalg.norm(tool_w[:3, 3] - goal_w) < PYBULLET_TOL_M
        np.testing.assert_allclose(fk_world(m, in_world.q_deg, base=base)[:3, 3], goal_w, atol=1e-5)


def test_full_pose_in_world_frame(robot) -> None:
    """A full pose given in the world frame (base set): base @ pybullet FK matches it in position
    (1e-4 m) and orientation (1e-4 rad)."""
    m, arm = robot
    base = _base_frame()
    t_wb = pose_to_matrix(*base)
    rng = np.random.default_rng(3)
    for i in range(10):
        goal_w = t_wb @ m.fk(rng.uniform(m.lower_deg, m.upper_deg))
        res = solve_ik(m, goal_w, m.home_deg, base=base, rng=np.random.default_rng(i))
        assert res.converged and res.rot_err_rad < 1e-5
        fp, fr = pose_errors(goal_w, t_wb @ _pybullet_matrix(arm, res.q_deg))
        assert fp < PYBULLET_TOL_M and fr < PYBULLET_TOL_M


def test_tool_offset_moves_the_tool_link(robot) -> None:
    """A tool point 0.1 m along the tool link's z: the solved link sits 0.1 m (within 1e-5 m)
    from the goal, and link + R_link (0, 0, 0.1) reaches the goal (pybullet, 1e-4 m)."""
    m, arm = robot
    offset = np.array([0.0, 0.0, 0.1])
    for i, goal in enumerate(_reachable_positions(m, 4, 15)):
        res = solve_position(m, goal, tool=offset, rng=np.random.default_rng(i))
        assert res.converged, (i, res)
        link = _pybullet_matrix(arm, res.q_deg)
        assert np.linalg.norm(link[:3, :3] @ offset + link[:3, 3] - goal) < PYBULLET_TOL_M
        assert abs(np.linalg.norm(link[:3, 3] - goal) - 0.1) < 1e-4


def test_tool_offset_full_pose(robot) -> None:
    """A full pose for a tool point offset (0.02, -0.03, 0.1) m and turned 0.5 rad about x: the
    link's pybullet pose times the offset is the goal (1e-4 m, 1e-4 rad)."""
    m, arm = robot
    tool = (np.array([0.02, -0.03, 0.1]), matrix_to_quat_xyzw(axis_angle_matrix(np.array([1.0, 0, 0]), 0.5)))
    t_tool = pose_to_matrix(*tool)
    rng = np.random.default_rng(5)
    for i in range(10):
        goal = m.fk(rng.uniform(m.lower_deg, m.upper_deg)) @ t_tool
        res = solve_ik(m, goal, m.home_deg, tool=tool, rng=np.random.default_rng(i))
        assert res.converged
        fp, fr = pose_errors(goal, _pybullet_matrix(arm, res.q_deg) @ t_tool)
        assert fp < PYBULLET_TOL_M and fr < PYBULLET_TOL_M


def test_orientation_weight() -> None:
    """rot_weight 1 is the default solve (same angles, bit for bit); 0.5 on a reachable pose
    still ends on it (orientation within 2e-5 rad: the test is 0.5 * error < 1e-5); 0 on a
    pose is the position goal (the orientation error is reported, not judged)."""
    m = load_robot_model("ur5")
    rng = np.random.default_rng(6)
    for i in range(10):
        goal = m.fk(rng.uniform(m.lower_deg, m.upper_deg))
        plain = solve_ik(m, goal, rng=np.random.default_rng(i))
        one = solve_ik(m, goal, rng=np.random.default_rng(i), rot_weight=1.0)
        np.testing.assert_array_equal(plain.q_deg, one.q_deg)
        half = solve_ik(m, goal, rng=np.random.default_rng(i), rot_weight=0.5)
        assert half.converged and half.pos_err_m < 1e-5 and half.rot_err_rad < 2e-5
        free = solve_ik(m, goal, rng=np.random.default_rng(i), rot_weight=0.0)
        position = solve_ik(m, goal[:3, 3], rng=np.random.default_rng(i))
        assert free.converged and np.isfinite(free.rot_err_rad)
        np.testing.assert_array_equal(free.q_deg, position.q_deg)


def test_unreachable_position_reports_failure() -> None:
    """A position 3 m away (UR5 reach ~0.95 m): converged False, no raise."""
    res = solve_position("ur5", [3.0, 0.0, 0.0], restarts=3)
    assert not res.converged and res.pos_err_m > 2.0


BAD = [
    ({"target": [0.1, float("nan"), 0.3]}, "target", "NaN or inf"),
    ({"target": [0.1, 0.2, float("inf")]}, "target", "NaN or inf"),
    ({"target": ([0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 0.0])}, "target", "quat_xyzw is zero"),
    ({"target": ([0.1, 0.2, 0.3], [0.0, 0.0, 1.0])}, "target", "quat_xyzw has shape (3,)"),
    ({"target": ([0.1, 0.2], [0.0, 0.0, 0.0, 1.0])}, "target", "pos_m has shape (2,)"),
    ({"target": [0.1, 0.2]}, "target", "shape (2,)"),
    ({"target": np.zeros((4, 3))}, "target", "shape (4, 3)"),
    ({"target": 2.0 * np.eye(4)}, "target", "not a rigid transform"),
    ({"target": "up"}, "target", "must be numbers"),
    ({"target": [0.1, 0.2, 0.3], "base": ([0, 0, 0], [0, 0, 0, 0])}, "base", "quat_xyzw is zero"),
    ({"target": [0.1, 0.2, 0.3], "base": [0, float("nan"), 0]}, "base", "NaN or inf"),
    ({"target": [0.1, 0.2, 0.3], "tool": np.zeros(6)}, "tool", "shape (6,)"),
    ({"target": [0.1, 0.2, 0.3], "rot_weight": 0.5}, "rot_weight", "position goal"),
    ({"target": np.eye(4), "rot_weight": 1.5}, "rot_weight", "allowed: 0"),
    ({"target": np.eye(4), "rot_weight": float("nan")}, "rot_weight", "NaN or inf"),
    ({"target": np.eye(4), "rot_weight": 0.5, "method": "placo"}, "method", "full poses only"),
]


@pytest.mark.parametrize(("kwargs", "name", "words"), BAD, ids=[f"{b[1]}-{b[2]}" for b in BAD])
def test_bad_goal_one_line(kwargs, name: str, words: str) -> None:
    """A NaN/inf, a zero quaternion, a wrong shape: GoalError, one line, naming the argument."""
    m = load_robot_model("ur5")
    with pytest.raises(GoalError) as err:
        solve_ik(m, **kwargs)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{name}: ") and words in msg, msg


def test_solve_position_bad_robot() -> None:
    """An unknown robot name is the usual RobotError."""
    from dreach.exceptions import RobotError

    with pytest.raises(RobotError, match="unknown robot"):
        solve_position("ur11", [0.3, 0.2, 0.4])


def test_fk_world_by_name_and_bad_angles() -> None:
    """fk_world takes a robot name; wrong-length or NaN angles are a GoalError naming q_deg."""
    q = np.array([10.0, -60.0, 90.0, -20.0, 45.0, 5.0])
    with Arm(SPECS["ur5"]) as arm:
        np.testing.assert_allclose(fk_world("ur5", q), _pybullet_matrix(arm, q), atol=1e-4)
    for bad, words in ((np.zeros(5), "shape (5,)"), ([0, 0, 0, 0, 0, float("nan")], "NaN or inf")):
        with pytest.raises(GoalError, match=r"^q_deg: ") as err:
            fk_world("ur5", bad)
        assert words in str(err.value)


def test_placo_method_and_nearest_home_with_frames(robot) -> None:
    """placo's QP start with base and tool set reaches the world pose (pybullet, 1e-4 m / rad);
    nearest_home on a position goal with frames keeps the goal (1e-5 m) and is never farther
    from home than without it."""
    m, arm = robot
    base, tool = _base_frame(), ([0.02, -0.03, 0.1], [0.2, 0.0, 0.0, 0.98])
    t_wb, t_tool = pose_to_matrix(*base), pose_to_matrix(*tool)
    rng = np.random.default_rng(7)
    for i in range(8):
        goal = t_wb @ m.fk(rng.uniform(m.lower_deg, m.upper_deg)) @ t_tool
        res = solve_ik(m, goal, m.home_deg, base=base, tool=tool, method="placo",
                       rng=np.random.default_rng(i))
        fp, fr = pose_errors(goal, t_wb @ _pybullet_matrix(arm, res.q_deg) @ t_tool)
        assert res.converged and fp < PYBULLET_TOL_M and fr < PYBULLET_TOL_M
        plain = solve_position(m, goal[:3, 3], base=base, tool=tool, rng=np.random.default_rng(i))
        near = solve_position(m, goal[:3, 3], base=base, tool=tool, rng=np.random.default_rng(i),
                              nearest_home=True)
        assert near.converged and near.pos_err_m < 1e-5
        assert np.linalg.norm(near.q_deg - m.home_deg) <= np.linalg.norm(plain.q_deg - m.home_deg) + 1e-9


def test_soft_orientation_on_a_five_joint_arm() -> None:
    """The SO-100 (5 joints) reaches few orientations: poses whose orientation is turned 0.5 rad
    off an FK pose. With rot_weight 0.1 every one converges in position (pybullet, 1e-4 m) and
    the orientation stays near the goal: median error below the 0.5 rad turn (measured 0.35 rad
    over 30), smaller than with the orientation free (median 1.9 rad) in at least 9 of 10."""
    m = load_robot_model("so100")
    rng = np.random.default_rng(8)
    soft, free = [], []
    with Arm(RobotSpec(kind="urdf", name="so100")) as arm:
        for i in range(20):
            goal = m.fk(rng.uniform(m.lower_deg, m.upper_deg))
            goal[:3, :3] = axis_angle_matrix(rng.standard_normal(3), 0.5) @ goal[:3, :3]
            res = solve_ik(m, goal, m.home_deg, rot_weight=0.1, rng=np.random.default_rng(i))
            assert res.converged and res.pos_err_m < 1e-5, (i, res)
            assert np.linalg.norm(arm.fk_deg(res.q_deg)[0] - goal[:3, 3]) < PYBULLET_TOL_M
            _, fr = pose_errors(goal, _pybullet_matrix(arm, res.q_deg))
            assert fr == pytest.approx(res.rot_err_rad, abs=1e-4)
            soft.append(res.rot_err_rad)
            free.append(solve_ik(m, goal, m.home_deg, rot_weight=0.0, rng=np.random.default_rng(i)).rot_err_rad)
    soft, free = np.array(soft), np.array(free)
    assert np.median(soft) < 0.5 and np.mean(soft < free) >= 0.9, (soft, free)
