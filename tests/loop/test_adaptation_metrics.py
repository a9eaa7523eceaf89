"""The metrics of adaptation on hand-made targets.csv rows: windows, recovery rule, per joint."""

import math

import numpy as np
import pandas as pd
import pytest

from dreach.loop.adaptation import adaptation, adaptation_summary, cycles_to_recover


def test_recovery_needs_ten_reached_in_a_row_and_counts_the_cycles_up_to_them():
    # 95 % of 10 is 9.5: one miss in any window of 10 keeps it open
    reached = [0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0] + [1] * 10
    cycles = [1000] + [100] * 9 + [1000] + [150] * 10
    assert cycles_to_recover(reached, cycles) == (1000 + 900 + 1000 + 1500, 21)
    assert cycles_to_recover([1] * 10, [120] * 10) == (1200, 10)
    cyc, tgt = cycles_to_recover([1] * 9, [100] * 9)  # the phase ends first
    assert math.isnan(cyc) and math.isnan(tgt)
    assert cycles_to_recover([1, 1, 0, 1], [5, 5, 5, 5], window=2, share=1.0) == (10, 2)


def _rows(controller, seed, phase, reached, cycles, ee_mm, joint_d, kind="none", joints="",
          value=""):
    return pd.DataFrame({
        "controller": controller, "seed": seed, "phase": phase, "reached": reached,
        "target_cycles": cycles, "ee_pos_err_mm": ee_mm,
        "joint_dist_deg": [" ".join(f"{d:.3f}" for d in row) for row in joint_d],
        "perturb_kind": kind, "perturb_joints": joints, "perturb_value": value})


def _run(controller="snn", seed=0):
    learn = _rows(controller, seed, "learn", [0, 0] + [1] * 10, [1000, 1000] + [100] * 10,
                  [50.0] * 2 + [4.0] * 10, [[20, 1]] * 2 + [[1, 1]] * 10)
    # reversed joint 0: 5 misses, then 10 reached; joint 1 stays at 1 deg throughout
    rev = _rows(controller, seed, "rev", [0] * 5 + [1] * 10, [1000] * 5 + [200] * 10,
                [80.0] * 5 + [6.0] * 10, [[30, 1]] * 5 + [[2, 1]] * 10, "reverse", "0", "")
    test = _rows(controller, seed, "test", [1], [100], [1.0], [[0, 0]])
    return pd.concat([learn, rev, test], ignore_index=True)


def test_adaptation_windows_and_recovery_per_phase_and_joint():
    t = adaptation(_run())
    assert set(t["phase"]) == {"learn", "rev"}  # the evaluation phase is not a change
    arm = t[t.joint == "all"].set_index("phase")
    assert arm.loc["learn", "change"] == "scratch"
    assert arm.loc["rev", "change"] == "reverse @0"
    assert arm.loc["learn", "cycles_to_recover"] == 2000 + 1000
    assert arm.loc["rev", "cycles_to_recover"] == 5000 + 2000
    assert arm.loc["rev", "targets_to_recover"] == 15
    # before: learn's last 10 (all reached at 4 mm); first 10: 5 missed at 80 mm, 5 at 6 mm; end: last 10
    assert arm.loc["rev", "reached_before"] == 1.0 and arm.loc["rev", "ee_mm_before"] == 4.0
    assert arm.loc["rev", "reached_first"] == 0.5
    assert arm.loc["rev", "ee_mm_first"] == pytest.approx((5 * 80 + 5 * 6) / 10)
    assert arm.loc["rev", "reached_end"] == 1.0 and arm.loc["rev", "ee_mm_end"] == 6.0
    assert math.isnan(arm.loc["learn", "reached_before"])  # nothing before the first phase
    j0 = t[(t.joint == "0") & (t.phase == "rev")].iloc[0]
    j1 = t[(t.joint == "1") & (t.phase == "rev")].iloc[0]
    assert j0.reached_first == 0.5 and j0.dist_deg_first == pytest.approx((5 * 30 + 5 * 2) / 10)
    assert j0.cycles_to_recover == 7000 and math.isnan(j0.ee_mm_first)
    # joint 1 is within 5 deg throughout: recovered with the phase's first 10 targets
    assert j1.reached_first == 1.0 and j1.cycles_to_recover == 5 * 1000 + 5 * 200
    assert j1.dist_deg_end == pytest.approx(1.0)


def test_a_phase_that_never_recovers_and_the_summary_over_seeds():
    frozen = _run("snn_frozen", 0)
    frozen.loc[frozen.phase == "rev", "reached"] = 0
    rows = pd.concat([_run("snn", 0), _run("snn", 1), frozen], ignore_index=True)
    rows.loc[(rows.controller == "snn") & (rows.seed == 1) & (rows.phase == "rev"), "target_cycles"] = 300
    t = adaptation(rows, phases=["learn", "rev"])
    f = t[(t.controller == "snn_frozen") & (t.joint == "all") & (t.phase == "rev")].iloc[0]
    assert np.isnan(f.cycles_to_recover) and f.reached_end == 0.0
    s = adaptation_summary(t).set_index(["controller", "phase", "joint"])
    snn = s.loc[("snn", "rev", "all")]
    assert snn.seeds == 2 and snn.recovered == 2
    assert snn.cycles_to_recover == pytest.approx((7000 + 15 * 300) / 2)
    assert snn.cycles_max == 7000
    assert snn.ratio_to_scratch == pytest.approx(snn.cycles_to_recover / 3000)
    fr = s.loc[("snn_frozen", "rev", "all")]
    assert fr.recovered == 0 and np.isnan(fr.ratio_to_scratch)


def test_change_labels_read_back_as_numbers_or_text():
    run = _run()
    as_read = run.copy()
    as_read["perturb_joints"] = [float("nan") if k == "none" else 0.0 for k in run.perturb_kind]
    as_read["perturb_value"] = float("nan")
    as_read["joint_dist_deg"] = as_read["joint_dist_deg"]  # two joints: stays text
    assert adaptation(as_read).equals(adaptation(run))
    both = _rows("snn", 0, "b", [1], [10], [1.0], [[0, 0]], "gain;noise", "3;0 1", "0.5;1")
    t = adaptation(pd.concat([_run(), both]), phases=["learn", "rev", "b"])
    assert t[t.phase == "b"]["change"].iloc[0] == "gain 0.5 @3;noise 1 @0,1"
