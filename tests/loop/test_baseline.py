"""The IK baseline: rate-limited motion to the IK angles, scored with the paper's reach rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dreach.loop.baseline import IKBaselineController
from dreach.loop.metrics import ReachTracker, d_total
from dreach.spec import ExperimentSpec


def test_max_step_from_spec_is_27_deg():
    """UR5 default: 180 deg/s over a 150 ms cycle = 27 deg per step."""
    assert IKBaselineController.from_spec(ExperimentSpec()).max_step_deg == pytest.approx(27.0)


def test_one_step_by_hand():
    """Far joints move by exactly max_step in the right direction; near ones land on target."""
    ctl = IKBaselineController(27.0)
    cmd = ctl.act(np.array([[0.0, 0.0, 10.0, 5.0]]), np.array([[100.0, -60.0, 20.0, 5.0]]))
    np.testing.assert_array_equal(cmd, [[27.0, -27.0, 20.0, 5.0]])


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-360, 360, allow_subnormal=False), min_size=1, max_size=6),
    st.floats(0.5, 40.0),
)
def test_arrives_in_ceil_steps_and_holds(target, max_step):
    """From 0 deg, every joint sits exactly on target after ceil(max|target| / max_step) steps
    (not before) and stays there."""
    ctl = IKBaselineController(max_step)
    tgt = np.array([target])
    angle = np.zeros_like(tgt)
    n = int(ctl.steps_needed(angle, tgt)[0])
    assert n == math.ceil(np.abs(tgt).max() / max_step)
    for k in range(1, n + 1):
        angle = ctl.act(angle, tgt)
        if k < n:
            assert not np.array_equal(angle, tgt)
    np.testing.assert_array_equal(angle, tgt)
    for _ in range(5):
        angle = ctl.act(angle, tgt)
    np.testing.assert_array_equal(angle, tgt)


def test_batched_closed_loop_reaches_with_the_paper_rules():
    """Three runs, 6 joints: reached on step k + 99, k = first step with d_total < 5 deg."""
    ctl = IKBaselineController(27.0)
    tgt = np.array([
        [90.0, -45.0, 120.0, 10.0, -170.0, 0.0],  # slowest joint 170 deg: 7 steps
        [3.0, -2.0, 1.0, 0.0, 4.0, 2.0],  # d_total 2.0 already at the start
        [40.0, 40.0, 40.0, 40.0, 40.0, 40.0],  # 2 steps; 13 deg off after one
    ])
    angle = np.zeros_like(tgt)
    np.testing.assert_array_equal(ctl.steps_needed(angle, tgt), [7, 1, 2])
    tr = ReachTracker(3)
    first_at = np.zeros(3, dtype=int)
    for step in range(1, 1001):
        angle = ctl.act(angle, tgt)
        d = d_total(angle, tgt)
        first_at = np.where((first_at == 0) & (d < 5.0), step, first_at)
        if tr.update(d).all():
            break
    assert tr.reached.all()
    # Run 0: after 6 steps joint 4 is 8 deg off, others on target: d_total 8/6 < 5, so k = 6.
    np.testing.assert_array_equal(first_at, [6, 1, 2])
    np.testing.assert_array_equal(tr.steps_to_reach, first_at + 99)
    assert tr.final_dist_deg.tolist() == [0.0, 0.0, 0.0]


def test_bad_max_step():
    """max_step_deg must be positive."""
    with pytest.raises(ValueError, match="max_step_deg"):
        IKBaselineController(0.0)
