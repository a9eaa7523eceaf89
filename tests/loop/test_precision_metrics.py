"""The end-effector precision metrics: threshold tracking, shares within, the summary's columns."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dreach.loop.metrics import (
    EE_THRESHOLD_COLUMNS,
    EEThresholdTracker,
    ee_errors,
    reach_rule_label,
    share_within,
)
from dreach.loop.results import summarize_targets
from dreach.spec import MetricsSpec

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "arms" / "sim"))
from reference import ur5_dh_fk  # noqa: E402

# UR5 zero pose (DH): the tool sits at x = a2 + a3 = -0.81725 m, y = d4 + d6 = 0.19145 m from the
# base axis; turning joint 1 by 1 deg moves it along a chord 2 rho sin(0.5 deg).
RHO_M = math.hypot(0.81725, 0.19145)
CHORD_1DEG_MM = 2000.0 * RHO_M * math.sin(math.radians(0.5))  # 14.6497 mm


def test_tracker_first_step_it_stays_within_each_threshold():
    tr = EEThresholdTracker(2, (50.0, 10.0, 5.0))
    seq = [(80.0, 3.0), (40.0, 20.0), (9.0, 4.0), (12.0, 6.0), (4.0, 5.0), (3.0, 2.0)]
    for a, b in seq:
        tr.update(np.array([a, b]))
    # run 0: within 50 from step 2, within 10 from step 5 (step 4 broke it), within 5 from step 5
    # run 1: within 50 from step 1; 10: from 3 (step 2 was 20); 5 (<=): from step 5
    np.testing.assert_array_equal(tr.settled_step, [[2, 1], [5, 3], [5, 5]])
    assert tr.columns(0) == dict(zip(EE_THRESHOLD_COLUMNS, [2.0, 5.0, 5.0], strict=True))
    tr.update(np.array([60.0, 7.0]))  # run 0 leaves every threshold, run 1 only 5 mm
    assert np.isnan(tr.settled_step[:, 0]).all()
    np.testing.assert_array_equal(tr.settled_step[:, 1], [1, 3, np.nan])
    np.testing.assert_array_equal(tr.last_err_mm, [60.0, 7.0])


def test_tracker_leaves_runs_not_live_and_restarts():
    tr = EEThresholdTracker(2, (10.0,))
    tr.update(np.array([20.0, 1.0]))
    tr.update(np.array([1.0, 50.0]), live=np.array([True, False]))
    np.testing.assert_array_equal(tr.steps, [2, 1])
    np.testing.assert_array_equal(tr.settled_step[0], [2, 1])
    tr.restart(np.array([True, False]))
    assert tr.steps[0] == 0 and np.isnan(tr.settled_step[0, 0]) and tr.settled_step[0, 1] == 1
    tr.update(np.array([np.nan, 2.0]))  # a NaN error is never within
    assert np.isnan(tr.settled_step[0, 0])
    other = EEThresholdTracker(2, (10.0,))
    other.load_state_dict(tr.state_dict())
    np.testing.assert_array_equal(other.settled_step, tr.settled_step)
    with pytest.raises(ValueError):
        EEThresholdTracker(1, (0.0,))
    with pytest.raises(ValueError):
        tr.update(np.zeros(3))


@pytest.fixture(scope="module")
def ur5():
    from dreach.arms.sim.arm import Arm
    from dreach.spec import RobotSpec

    with Arm(RobotSpec()) as arm:
        yield arm


def test_known_joint_offset_gives_the_hand_computed_pose_error(ur5):
    """Joint 1 off by 1 deg at the zero pose: a 14.65 mm chord and 1 deg of rotation; joint 6
    (about the tool axis) off by 1 deg: no position error, 1 deg of rotation. Checked on the
    arm's FK and on the independent DH table."""
    assert CHORD_1DEG_MM == pytest.approx(14.6497, abs=1e-4)
    q0 = np.zeros(6)
    for joint, want_mm in ((0, CHORD_1DEG_MM), (5, 0.0)):
        q1 = q0.copy()
        q1[joint] = 1.0
        pos_mm, rot_deg = ee_errors(*ur5.fk_deg(q1), *ur5.fk_deg(q0))
        # (pybullet's link transforms are float32-accurate: 0.1 um)
        assert pos_mm == pytest.approx(want_mm, abs=1e-4)
        assert rot_deg == pytest.approx(1.0, abs=1e-4)
        dh_mm = 1000.0 * np.linalg.norm(ur5_dh_fk(q1)[:3, 3] - ur5_dh_fk(q0)[:3, 3])
        assert dh_mm == pytest.approx(want_mm, abs=1e-9)
    # and the tracker on that error: within 50 and 10? 14.65 mm is within 50 mm only
    tr = EEThresholdTracker(1)
    tr.update(np.array([CHORD_1DEG_MM]))
    np.testing.assert_array_equal(tr.settled_step[:, 0], [1, np.nan, np.nan])


def test_share_within_and_rule_label():
    err = np.array([1.0, 6.0, 4.0, 5.0, 7.0])
    assert share_within(err, 5.0) == pytest.approx(0.6)
    assert share_within(err, 5.0, last=2) == pytest.approx(0.5)
    assert math.isnan(share_within(np.array([]), 5.0))
    assert reach_rule_label(MetricsSpec()) == "d<5deg hold 100"
    assert reach_rule_label(MetricsSpec(reach_deg=1.0)) == "d<1deg hold 100"


def _rows(errs_mm, rot_deg, extra=None):
    n = len(errs_mm)
    d = {"controller": ["snn"] * n, "phase": ["test"] * n, "reward": ["none"] * n,
         "goal": ["towards"] * n, "reached": [1] * n, "steps_to_reach": [120.0] * n,
         "mean_dist_deg": [0.2] * n, "sigma_deg": [0.1] * n, "ee_pos_err_mm": errs_mm,
         "ee_rot_err_deg": rot_deg}
    d.update(extra or {})
    return pd.DataFrame(d)


def test_summary_reports_median_p90_and_shares_beside_the_papers_columns():
    errs = [1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 9.0, 12.0, 30.0, 60.0]
    out = summarize_targets(_rows(errs, [0.5] * 9 + [3.0]), rule="d<5deg hold 100")
    row = out.iloc[0]
    assert list(out.columns[:2]) == ["rule", "controller"]
    assert row["rule"] == "d<5deg hold 100"
    assert row["ee_pos_err_mm"] == pytest.approx(np.mean(errs))  # the paper-style mean stays
    assert row["ee_pos_median_mm"] == pytest.approx(7.0)
    assert row["ee_pos_p90_mm"] == pytest.approx(np.quantile(errs, 0.9))  # 33.0
    assert row["ee_pos_p90_mm"] == pytest.approx(33.0)
    assert row["ee_rot_median_deg"] == pytest.approx(0.5)
    assert row["within_50mm_pct"] == pytest.approx(90.0)
    assert row["within_10mm_pct"] == pytest.approx(70.0)
    assert row["within_5mm_pct"] == pytest.approx(40.0)
    assert "ee_within_5mm_step_median" not in out.columns  # targets.csv without those columns


def test_summary_takes_the_threshold_step_columns_when_present():
    extra = {c: [10.0, 20.0, np.nan] for c in EE_THRESHOLD_COLUMNS}
    out = summarize_targets(_rows([1.0, 2.0, 70.0], [0.1, 0.2, 0.3], extra))
    assert "rule" not in out.columns
    for c in EE_THRESHOLD_COLUMNS:
        assert out.iloc[0][f"{c}_median"] == pytest.approx(15.0)


def test_targets_csv_carries_the_threshold_steps_of_the_loop(tmp_path):
    """A tiny run (UR5, 2 DoF, with the IK baseline): each row's ee_within_*mm_step agrees with
    the EE error at the target's last step, and the rows and summary name the rule."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tiny import tiny_spec

    from dreach.loop.results import TARGET_COLUMNS
    from dreach.runs import experiment
    from dreach.spec import ExperimentSpec

    assert TARGET_COLUMNS[-3:] == EE_THRESHOLD_COLUMNS
    data = tiny_spec(seeds=(0,), robot={"kind": "ur5", "dof": 2},
                     network={"preset": "graded"},
                     metrics={"reach_deg": 5.0, "hold_steps": 20, "miss_reset_steps": 5,
                              "timeout_steps": 120},
                     evaluation={"targets": 2, "baseline": True})
    res = experiment.run(ExperimentSpec.model_validate(data), tmp_path / "out", show_progress=False)
    t = res.targets
    assert list(t.columns) == TARGET_COLUMNS
    ik = t[t["controller"] == "ik"]
    assert (ik["ee_within_5mm_step"] <= ik["steps_to_reach"]).all()  # IK lands exactly
    for thr, col in zip((50.0, 10.0, 5.0), EE_THRESHOLD_COLUMNS, strict=True):
        inside = t["ee_pos_err_mm"] <= thr
        assert t.loc[inside, col].notna().all() and t.loc[~inside, col].isna().all()
        assert (t.loc[inside, col] <= t.loc[inside, "steps_to_reach"].fillna(120)).all()
    assert set(res.summary["rule"]) == {"d<5deg hold 20"}
    assert {"ee_pos_median_mm", "within_5mm_pct", "ee_within_5mm_step_median"} <= set(res.summary)


def test_hold_csv_shares_from_an_independent_fk(tmp_path):
    """metrics.hold_report_steps: hold.csv's per-target shares of the last N steps within 1 / 2 / 5
    mm, recomputed here from steps.csv and target_poses.csv with the UR5's DH table (an FK
    independent of the loop's); its end error is targets.csv's."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tiny import tiny_spec

    from dreach.loop.metrics import HOLD_COLUMNS
    from dreach.runs import experiment
    from dreach.spec import ExperimentSpec

    data = tiny_spec(seeds=(0,), robot={"kind": "ur5", "dof": 3},
                     network={"preset": "graded_precise"},
                     metrics={"reach_deg": 5.0, "hold_steps": 30, "miss_reset_steps": 5,
                              "timeout_steps": 150, "hold_report_steps": 25},
                     evaluation={"targets": 2, "baseline": True})
    out = tmp_path / "out"
    res = experiment.run(ExperimentSpec.model_validate(data), out, show_progress=False)
    hold = pd.read_csv(out / "hold.csv")
    assert list(hold.columns) == HOLD_COLUMNS
    steps, poses = pd.read_csv(out / "steps.csv"), pd.read_csv(out / "target_poses.csv")
    t = res.targets.set_index(["controller", "seed", "phase", "target_id"])
    assert len(hold) == len(t)
    qcols = [f"q{i}_deg" for i in range(1, 7)]
    for r in hold.itertuples(index=False):
        d = steps[(steps.controller == r.controller) & (steps.phase == r.phase)
                  & (steps.target_id == r.target_id)]
        q = d.pivot(index="step", columns="joint", values="angle_deg").sort_index().to_numpy()
        p = poses[(poses.phase == r.phase) & (poses.target_id == r.target_id)].iloc[0]
        full = np.tile(p[qcols].to_numpy(dtype=float), (len(q), 1))
        full[:, :3] = q
        err = np.array([np.linalg.norm(ur5_dh_fk(x)[:3, 3] - p[["x_m", "y_m", "z_m"]].to_numpy(
            dtype=float)) * 1000.0 for x in full[-25:]])
        assert r.last_steps == min(25, len(q)) and r.steps == len(q)
        for thr in (1, 2, 5):
            assert getattr(r, f"share_{thr}mm") == pytest.approx(np.mean(err <= thr))
        assert r.ee_mm_max_last == pytest.approx(err.max(), abs=1e-6)
        # (target_poses.csv holds positions to 1e-6 m: 2e-3 mm of rounding over three axes)
        assert r.ee_mm_end == pytest.approx(
            t.loc[(r.controller, r.seed, r.phase, r.target_id), "ee_pos_err_mm"], abs=2e-3)
    assert (hold[hold.controller == "ik"].share_1mm == 1.0).all()
