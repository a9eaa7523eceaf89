"""Preset graded_precise under pybullet's dynamics (position control, gravity on, position_gain
1.0): the precision goals of docs/precision.md ("Under physics") on the specs that measured them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dreach.runs import experiment
from dreach.spec import load_spec

ROOT = Path(__file__).resolve().parents[2]


def _test_rows(name: str, out: Path):
    spec = load_spec(ROOT / "experiments" / name)
    assert spec.robot.stepping == "dynamic" and spec.network.preset == "graded_precise"
    assert spec.robot.position_gain == 1.0
    res = experiment.run(spec, out, show_progress=False)
    t = res.targets
    return t[(t["controller"] == "snn") & (t["phase"] == "test")]


@pytest.mark.slow
@pytest.mark.parametrize("spec_file", ["quickstart_graded_precise_dynamic.yaml",  # UR5: 0.93 mm, 25/25
                                       "panda_graded_precise_dynamic.yaml"])      # Panda: 1.05 mm, 24/25
def test_dynamic_arm_ends_within_2mm(spec_file, tmp_path):
    """Under pybullet's dynamics (gravity on), 25 test targets frozen: all reached, EE median
    <= 1.5 mm, >= 23 of 25 within 2 mm (measured figures beside each spec)."""
    t = _test_rows(spec_file, tmp_path / "out")
    assert len(t) == 25 and t["reached"].all()
    err = t["ee_pos_err_mm"].to_numpy()
    assert np.median(err) <= 1.5
    assert (err <= 2.0).sum() >= 23
