"""IK on the built-in arms: the Trac-IK protocol solves them, solutions respect the limits and
move toward home, and the wrap to home keeps the pose."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.arms.ik.bench import run_bench_ik
from dreach.arms.ik.solver import load_robot_model, solve_ik, wrap_toward_home
from dreach.geometry import pose_errors
from dreach.urdf.describe import BUILTIN


@pytest.mark.parametrize("name", [n for n in BUILTIN if n != "ur5"])
def test_protocol_solves_every_arm(name: str) -> None:
    """200 random reachable poses per arm, 1e-5 m / rad, a 50 ms budget (correctness, not
    speed: timings are in the README): at least 99 % solved, all within the limits."""
    res = run_bench_ik(n=200, seed=1, timeout_ms=50.0, robot=name)
    assert res["robot"] == name and res["solve_rate"] >= 0.99, res


@pytest.mark.parametrize("name", ["panda", "xarm7"])
def test_nearest_home_keeps_pose_and_gets_closer(name: str) -> None:
    """With nearest_home the solution still meets 1e-5 and is never farther from home."""
    m = load_robot_model(name)
    rng = np.random.default_rng(4)
    for k in range(20):
        target = m.fk(rng.uniform(m.lower_deg, m.upper_deg))
        plain = solve_ik(m, target, m.home_deg, rng=np.random.default_rng(k))
        near = solve_ik(m, target, m.home_deg, rng=np.random.default_rng(k), nearest_home=True)
        assert plain.converged and near.converged
        assert np.all(near.q_deg >= m.lower_deg) and np.all(near.q_deg <= m.upper_deg)
        assert np.linalg.norm(near.q_deg - m.home_deg) <= np.linalg.norm(plain.q_deg - m.home_deg) + 1e-9


def test_wrap_toward_home_keeps_pose() -> None:
    """A UR3 joint at +300 deg is the same pose as at -60 deg, which is nearer home (0)."""
    m = load_robot_model("ur3")
    q = np.array([300.0, -20, 40, 350, -300, 10])
    w = wrap_toward_home(m, q)
    np.testing.assert_allclose(w, [-60.0, -20, 40, -10, 60, 10], atol=1e-12)
    fp, fr = pose_errors(m.fk(q), m.fk(w))
    assert fp < 1e-12 and fr < 1e-7
