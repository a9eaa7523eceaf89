"""Preset ``dreach`` after one learned target: every joint's frozen policy moves it both ways.

With one training target each UR5 joint is only ever asked to move one way from the start pose; the
other direction is learned from the overshoots while the arm holds the target. Under the binary
reward of b = 0.1, 100 pA (the preset before the graded reward) seed 0's joint 4 ended training
with greater->up 583 and greater->down 664 pA and moved down at 0.16 deg per cycle in the frozen
test: too slow for its test targets 139-276 deg away within 1000 cycles (docs/fig8_analysis.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from dreach.bench.probe import probe
from dreach.loop.reward import compute_reward
from dreach.spec import spec_from_dict
from tests.tiny import ROOT

# Measured with preset dreach over seeds 0-39 x 6 joints at k = 1 (and 0-19 at k = 3, 0-9 at
# k = 10): the slowest joint-direction moved 1.53 deg per cycle; 1.0 leaves room for the probe's
# 10-cycle average. The old binary preset had 20 of 120 joint policies below 1.0 (seeds 0-19).
# With the rest after 50 held steps: 1.70 over 3 and 6 DoF x k = 1, 3, 10 x seeds 0-9.
MIN_SPEED_DEG_PER_CYCLE = 1.0


def _spec(seeds, over=None):
    return spec_from_dict({
        "robot": {"kind": "ur5", "dof": 6},
        "dataset": {"train": {"n": 100, "seed": 1, "path": str(ROOT / "data/ur5_train.csv")},
                    "test": {"n": 100, "seed": 2, "path": str(ROOT / "data/ur5_test.csv")}},
        "network": {"preset": "dreach", **(over or {})},
        "schedule": [{"reward": "towards", "targets": 1}],
        "runs": {"seeds": list(seeds)},
        "output": {"steps_csv": False, "plots": False},
    })


def test_dreach_preset_after_one_target_moves_every_joint_both_ways():
    p = probe(_spec((0, 1, 2)))
    assert p.train_reached
    assert p.slowest_deg.min() >= MIN_SPEED_DEG_PER_CYCLE, p.slowest_deg.round(2)


@pytest.mark.parametrize("change_deg, level", [(-0.3, 0.1), (-1.5, 0.5), (-6.0, 1.0), (0.5, 0.0)])
def test_graded_reward_levels_follow_the_distance_gained(change_deg, level):
    scale = _spec([0]).loop.reward_scale_deg
    r = compute_reward("towards", np.array([[10.0]]), np.array([[10.0 + change_deg]]),
                       np.array([[900]]), np.array([[300]]), graded=True, graded_scale_deg=scale)
    assert r.reward_up[0, 0] == pytest.approx(level, abs=1e-12)
    assert r.reward_down[0, 0] == 0.0
