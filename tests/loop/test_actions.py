"""ReachCore's infos: the tool errors from the batch FK equal those of the robot description's
numpy FK (the one targets.csv rows use)."""

from __future__ import annotations

import numpy as np

from dreach.geometry import matrix_to_quat_xyzw
from dreach.loop.actions import ReachCore
from dreach.loop.metrics import ee_errors

POS_TOL_MM = 1e-9  # the same chain multiplied in another order: ~1e-12 mm
ROT_TOL_DEG = 1e-5  # 2 acos |<qa, qb>| near 0 turns 1e-16 of round-off into ~1e-6 deg


def _numpy_errors(core: ReachCore, b: int, tix: int) -> tuple[float, float]:
    arm = core.arms[b]
    m = arm.description.fk_matrix(np.clip(core.loop.state.q[b], arm.lower_deg, arm.upper_deg))
    return ee_errors(m[:3, 3], matrix_to_quat_xyzw(m[:3, :3]), core.targets.pos_m[tix],
                     core.targets.quat_xyzw[tix])


def test_infos_tool_errors_equal_the_numpy_fks() -> None:
    core = ReachCore({"robot": {"kind": "ur5", "dof": 6}}, 4, "test", "towards", None, None, None)
    rng = np.random.default_rng(0)
    try:
        for b in range(4):
            core.start(b, b, keep_pose=False)
        for _ in range(5):
            tix = core.loop.state.target_ix.copy()
            core.advance(rng.uniform(-1, 1, (4, 6)), with_info=False)
            batch = core.infos(tix, [None] * 4)
            for b in range(4):
                want = _numpy_errors(core, b, int(tix[b]))
                one = core.info(b, target_ix=int(tix[b]))
                assert abs(batch["ee_pos_err_mm"][b] - want[0]) < POS_TOL_MM
                assert abs(one["ee_pos_err_mm"] - want[0]) < POS_TOL_MM
                assert abs(batch["ee_rot_err_deg"][b] - want[1]) < ROT_TOL_DEG
                assert abs(one["ee_rot_err_deg"] - want[1]) < ROT_TOL_DEG
                assert want[0] > 1.0  # the arms are away from their targets: errors measured
    finally:
        core.close()


def test_the_batched_rotation_errors_equal_the_one_pose_rule_on_every_branch() -> None:
    """matrices_to_quats_xyzw gives matrix_to_quat_xyzw's quaternion to the bit (one rule, the
    branch on the trace, then the largest diagonal element) for every matrix, a contiguous one
    or a 4x4 transform's corner, and rotation_errors_deg equals ee_errors' angle;
    rotations near 180 deg about x, y, z reach the three branches after the trace's."""
    from dreach.geometry import axis_angle_matrix, matrices_to_quats_xyzw, rotation_errors_deg

    rng = np.random.default_rng(3)
    axes = list(rng.normal(size=(200, 3))) + [np.eye(3)[i] for i in range(3)] * 4
    angles = list(rng.uniform(-np.pi, np.pi, 200)) + [np.pi - 1e-3, -np.pi + 0.2, 2.9, -3.1] * 3
    rot = np.array([axis_angle_matrix(a, t) for a, t in zip(axes, angles, strict=True)])
    target = rng.normal(size=(len(rot), 4))
    target[0] = np.nan  # an orientation-free goal: 0, as ee_errors gives
    quats = matrices_to_quats_xyzw(rot)
    errs = rotation_errors_deg(rot, target)
    branches = set()
    for b, m in enumerate(rot):
        one = matrix_to_quat_xyzw(m)
        assert quats[b].tobytes() == one.tobytes()
        corner = np.eye(4)
        corner[:3, :3] = m
        assert matrix_to_quat_xyzw(corner[:3, :3]).tobytes() == one.tobytes()
        want = ee_errors(np.zeros(3), one, np.zeros(3), target[b])[1]
        assert abs(errs[b] - want) < ROT_TOL_DEG
        tr = np.trace(m)
        branches.add("w" if tr > 0 else "x" if m[0, 0] > max(m[1, 1], m[2, 2])
                     else "y" if m[1, 1] > m[2, 2] else "z")
    assert branches == {"w", "x", "y", "z"}
    assert errs[0] == 0.0 and np.all(errs[1:] > 0.0)
