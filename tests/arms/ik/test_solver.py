"""solve_ik: poses reached (pybullet-checked), limits kept, failures reported, kernel FK exact."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dreach.arms.ik.bench import run_bench_ik
from dreach.arms.ik.kernel import _fk_jac, _log3
from dreach.arms.ik.solver import load_robot_model, solve_ik
from dreach.arms.sim import Arm
from dreach.arms.sim.chain import matrix_to_quat_xyzw
from dreach.geometry import pose_errors, pose_to_matrix
from dreach.spec import RobotSpec

PYBULLET_TOL = 1e-4  # pybullet keeps float32-ish link states; pinocchio is double


@pytest.fixture(scope="module")
def model():
    return load_robot_model("ur5")


@pytest.fixture(scope="module")
def arm():
    with Arm(RobotSpec()) as a:
        yield a


def test_kernel_fk_and_jacobian_match_pinocchio(model) -> None:
    """The numba kernel's FK equals placo/pinocchio FK; its Jacobian equals finite differences."""
    rng = np.random.default_rng(0)
    n = model.n_joints
    rot, pos, jac, scratch = np.empty((3, 3)), np.empty(3), np.empty((6, n)), np.empty((n, 6))
    args = (model.place_r, model.place_p, model.axes, model.tool_r, model.tool_p)
    for _ in range(20):
        q = rng.uniform(model.lo_rad, model.hi_rad)
        _fk_jac(q, *args, rot, pos, jac, scratch)
        ref = model.fk(np.rad2deg(q))
        np.testing.assert_allclose(pos, ref[:3, 3], atol=1e-12)
        np.testing.assert_allclose(rot, ref[:3, :3], atol=1e-12)
        h = 1e-6
        for j in range(n):
            dq = np.zeros(n)
            dq[j] = h
            r2, p2 = np.empty((3, 3)), np.empty(3)
            _fk_jac(q + dq, *args, r2, p2, np.empty((6, n)), scratch)
            np.testing.assert_allclose((p2 - pos) / h, jac[:3, j], atol=1e-5)
            w = pin.log3(r2 @ rot.T) / h  # world-frame angular velocity
            np.testing.assert_allclose(w, jac[3:, j], atol=1e-5)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.3, 2.0, np.pi - 1e-3, np.pi - 1e-6, np.pi])
def test_log3_matches_pinocchio(angle: float) -> None:
    """Rotation vectors agree with pinocchio's log3, including angles at and near pi."""
    rng = np.random.default_rng(int(angle * 1000))
    for _ in range(5):
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        r = pin.exp3(axis * angle)
        w = np.empty(3)
        theta = _log3(np.ascontiguousarray(r), w)
        assert theta == pytest.approx(angle, abs=1e-7)
        if angle < np.pi - 1e-5:
            np.testing.assert_allclose(w, pin.log3(r), atol=1e-7)
        else:  # at pi, +axis and -axis are the same rotation
            np.testing.assert_allclose(pin.exp3(w), r, atol=1e-7)


def test_ik_reaches_random_reachable_poses(model, arm) -> None:
    """From the zero seed, IK of FK(random q) converges; pybullet FK of the answer hits the pose."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        target = model.fk(rng.uniform(model.lower_deg, model.upper_deg))
        res = solve_ik(model, target, np.zeros(6), rng=rng)
        assert res.converged, res
        assert res.pos_err_m < 1e-5 and res.rot_err_rad < 1e-5
        assert np.all(res.q_deg >= model.lower_deg) and np.all(res.q_deg <= model.upper_deg)
        pos, quat = arm.fk_deg(res.q_deg)
        fp, fr = pose_errors(target, pose_to_matrix(pos, quat))
        assert fp < PYBULLET_TOL and fr < PYBULLET_TOL


def test_ik_accepts_pos_quat_and_placo_method(model) -> None:
    """A (pos, quat) target and the placo-QP method give a converged solution of the same pose."""
    q = np.array([20.0, -70.0, 100.0, -30.0, 60.0, 10.0])
    t = model.fk(q)
    target = (t[:3, 3], matrix_to_quat_xyzw(t[:3, :3]))
    for method in ("dls", "placo"):
        res = solve_ik(model, target, method=method, rng=np.random.default_rng(0))
        assert res.converged
        fp, fr = pose_errors(t, model.fk(res.q_deg))
        assert fp < 1e-5 and fr < 1e-5


def test_unreachable_target_reports_failure(model) -> None:
    """A pose 3 m away (reach ~0.95 m) gives converged=False with the restarts spent, no raise."""
    target = np.eye(4)
    target[:3, 3] = [3.0, 0.0, 0.0]
    res = solve_ik(model, target, restarts=3, max_iters=50)
    assert not res.converged
    assert res.restarts_used == 3
    assert res.pos_err_m > 2.0


def test_same_rng_same_answer(model) -> None:
    """Restarts draw only from the given rng: equal seeds give equal angles."""
    target = model.fk(np.array([170.0, -150.0, 170.0, 200.0, -300.0, 90.0]))
    a = solve_ik(model, target, rng=np.random.default_rng(7))
    b = solve_ik(model, target, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.q_deg, b.q_deg)


def test_bench_ik_protocol_keys(model) -> None:
    """bench-ik on 40 configurations (a 1 s budget, so the result does not depend on load)."""
    res = run_bench_ik(n=40, seed=0, timeout_ms=1000.0)
    assert {"solve_rate", "mean_ms", "median_ms", "p99_ms", "n"} <= set(res)
    assert res["n"] == 40 and res["solve_rate"] == 1.0
    assert 0.0 < res["median_ms"] <= res["p99_ms"] <= res["max_ms"] <= 1000.0
