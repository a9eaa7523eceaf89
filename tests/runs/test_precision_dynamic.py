"""Preset graded_precise under pybullet's dynamics (position control, gravity on, position_gain
1.0, still_joints hold): the precision goals of docs/precision.md ("Under physics") on the specs
that measured them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dreach.runs import experiment
from dreach.spec import load_spec

ROOT = Path(__file__).resolve().parents[2]


def _run(name: str, out: Path):
    """The spec's snn test rows (targets.csv) and its run's output directory."""
    spec = load_spec(ROOT / "experiments" / name)
    assert spec.robot.stepping == "dynamic" and spec.network.preset == "graded_precise"
    assert spec.robot.position_gain == 1.0 and spec.robot.still_joints == "hold"
    res = experiment.run(spec, out, show_progress=False)
    t = res.targets
    return t[(t["controller"] == "snn") & (t["phase"] == "test")], out


@pytest.mark.slow
@pytest.mark.parametrize("spec_file, within_2mm", [
    ("quickstart_graded_precise_dynamic.yaml", 23),  # UR5: measured 0.89 mm, 24 / 25
    ("panda_graded_precise_dynamic.yaml", 19),       # Panda: measured 1.07 mm, 20 / 25
])
def test_dynamic_arm_ends_within_2mm(spec_file, within_2mm, tmp_path):
    """The 25 test targets frozen, each ended 100 cycles after it was first within 5 deg: all
    reached, all within 5 mm, EE median <= 1.5 mm (the goal), and within 2 mm at least the
    measured count less one (UR5: the goal, 23; Panda: 19; its goal of 23 is missed at the
    end, the fine block's parked error on its levers, docs/precision.md)."""
    t, _ = _run(spec_file, tmp_path / "out")
    assert len(t) == 25 and t["reached"].all()
    err = t["ee_pos_err_mm"].to_numpy()
    assert np.median(err) <= 1.5
    assert (err <= 5.0).all()
    assert (err <= 2.0).sum() >= within_2mm


@pytest.mark.slow
@pytest.mark.parametrize("spec_file", [
    "hold_graded_precise_dynamic.yaml",        # UR5: measured 24 / 25 within 2 mm, 0.80 mm
    "hold_panda_graded_precise_dynamic.yaml",  # Panda: 23 / 25, 0.85 mm (seeds 1, 2: 25, 24)
])
def test_dynamic_arm_holds_within_2mm(spec_file, tmp_path):
    """Every test target held for 1000 cycles: >= 23 of 25 stay within 2 mm through their last
    100 (the goal), all within 5 mm, EE median <= 1.5 mm (the goal), and the arm is still in
    those cycles (no target's EE error varies by more than 0.01 mm: nothing sags)."""
    t, out = _run(spec_file, tmp_path / "out")
    assert len(t) == 25 and t["reached"].all()
    hold = pd.read_csv(out / "hold.csv")
    hold = hold[(hold["controller"] == "snn") & (hold["phase"] == "test")]
    assert len(hold) == 25 and (hold["last_steps"] == 100).all()
    worst = hold["ee_mm_max_last"].to_numpy()
    assert (worst <= 2.0).sum() >= 23
    assert (worst <= 5.0).all()
    assert np.median(hold["ee_mm_end"]) <= 1.5
    assert (hold["ee_mm_max_last"] - hold["ee_mm_end"]).max() <= 0.01
