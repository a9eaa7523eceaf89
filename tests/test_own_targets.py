"""A user's own targets: TargetSet from joint angles or positions, taken wherever a split is."""

from __future__ import annotations

import re

import numpy as np
import pytest
from tiny import ROOT, tiny_spec

import dreach

Q = np.array([[20.0, -60, 80, -30, 40, 10], [-45.0, -90, 60, 0, -30, 0]])


def test_from_joints_poses_by_an_independent_fk():
    """The poses are the robot description's numpy FK; placo's (fk_world) agrees to 1e-9 m."""
    mine = dreach.TargetSet.from_joints("ur5", Q)
    assert mine.ids.tolist() == [0, 1] and not mine.position_only
    for q, pos, quat in zip(mine.q_deg, mine.pos_m, mine.quat_xyzw, strict=True):
        t = dreach.fk_world("ur5", q)
        np.testing.assert_allclose(pos, t[:3, 3], atol=1e-9)
        # the quaternion's rotation is the FK's (sign chosen w >= 0)
        x, y, z, w = quat
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(r, t[:3, :3], atol=1e-9)
    # fewer columns than joints: the others at the robot's home
    short = dreach.TargetSet.from_joints(dreach.robot("panda"), [[10.0, 20.0]])
    panda = dreach.robot("panda")
    assert short.q_deg.shape == (1, 7)
    np.testing.assert_array_equal(short.q_deg[0, 2:], panda.home_deg[2:])


def test_from_joints_and_from_positions_refuse_in_one_line():
    with pytest.raises(dreach.GoalError, match=r"q_deg\[0, 2\]: 200 deg is outside joint 3's limits"):
        dreach.TargetSet.from_joints("ur5", [[0.0, 0.0, 200.0]])
    with pytest.raises(dreach.GoalError, match="q_deg: shape"):
        dreach.TargetSet.from_joints("ur5", np.zeros((1, 7)))
    with pytest.raises(dreach.IKDidNotConverge, match=r"pos_m\[0\]: .* out of ur5's reach"):
        dreach.TargetSet.from_positions("ur5", [[3.0, 0.0, 0.0]])
    with pytest.raises(dreach.GoalError, match="TargetSet.pos_m: shape"):
        dreach.TargetSet(ids=[0], q_deg=[np.zeros(6)], pos_m=[[0.0, 0.0]], quat_xyzw=[[0, 0, 0, 1]])
    env_error = "q_deg has 6 joint columns; allowed: 7"
    with pytest.raises(dreach.GoalError, match=env_error):
        dreach.ReachEnv(robot="panda", targets=dreach.TargetSet.from_joints("ur5", Q))


def test_from_positions_solves_each_position():
    pos = [[0.35, 0.20, 0.40], [-0.30, 0.25, 0.30]]
    mine = dreach.TargetSet.from_positions("ur5", pos)
    assert mine.position_only
    for q, p in zip(mine.q_deg, pos, strict=True):
        np.testing.assert_allclose(dreach.fk_world("ur5", q)[:3, 3], p, atol=2e-5)


def test_targets_go_wherever_a_split_does():
    spec = dreach.load_spec(tiny_spec(seeds=[5]))
    mine = dreach.TargetSet.from_joints("ur5", [[30.0], [-20.0]])
    trained = dreach.train(spec, targets=mine)
    assert set(trained.targets["target_id"]) <= {0, 1}
    tested = dreach.evaluate(spec, trained.weights, targets=mine)
    snn = tested.targets[tested.targets.controller == "snn"]
    assert snn["target_id"].tolist() == [0, 1]  # every one of them, in order
    loop = dreach.ReachLoop.from_spec(spec, weights=trained.weights, targets=mine)
    rows = dreach.closed_loop((loop, loop.reset())[0]).target_rows
    loop.close()
    assert [r["target_id"] for r in rows] == [0, 1]
    # the loop's rows are evaluate's (the same loop underneath; the frame holds 6 decimals)
    assert [r["ee_pos_err_mm"] for r in rows] == pytest.approx(snn["ee_pos_err_mm"].tolist(), abs=1e-6)
    with pytest.raises(dreach.SpecError, match="targets: split 'test' is not read by train"):
        dreach.train(spec, targets={"test": mine})
    with pytest.raises(dreach.DreachError, match="allowed: a dreach.TargetSet"):
        dreach.evaluate(spec, trained.weights, targets=[[30.0]])


def test_the_own_targets_script_of_the_docs():
    """docs/api.md's script: at most 8 lines, public names only; UR5 6 DoF, the default preset,
    3 training targets, 4 joint targets of one's own: median EE error <= 5 mm."""
    text = (ROOT / "docs/api.md").read_text()
    section = text.split("## Your own targets", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    lines = [line for line in code.splitlines() if line.strip()]
    statements = [line for line in lines if not line.startswith(" ")]
    assert len(lines) <= 8, lines
    assert "from dreach" not in code and "import dreach\n" in code
    used = set(re.findall(r"dreach\.(\w+)", code))
    assert used <= set(dreach.__all__), used - set(dreach.__all__)
    namespace: dict = {}
    exec(compile(code, "docs/api.md own targets", "exec"), namespace)  # noqa: S102
    rows = namespace["result"].targets
    snn = rows[rows.controller == "snn"]
    assert len(snn) == 4 and snn["reached"].all() and len(statements) <= 7
    assert namespace["spec"].network.preset == "graded_precise"
    assert float(snn["ee_pos_err_mm"].median()) <= 5.0, snn["ee_pos_err_mm"].tolist()
