"""The paper's metrics (section IV-B) on hand-made trajectories and against a plain loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dreach.exceptions import SpecError
from dreach.loop.metrics import (
    ReachTracker,
    at_target,
    d_total,
    dist_deg,
    sigma,
    steps_to_reach_field,
    summarise_target,
)
from dreach.spec import MetricsSpec

PAPER = MetricsSpec()
AT, OFF = 1.0, 10.0  # d_total values at / off target for the towards goal (reach_deg = 5.0)


def reference_reach(at_seq: list[bool], m: MetricsSpec) -> tuple[bool, int | None, int]:
    """Obviously correct one-run loop of the rules: (reached, steps_to_reach, steps counted)."""
    hold = misses = 0
    for step, at in enumerate(at_seq, start=1):
        if at:
            hold += 1
            misses = 0
        else:
            misses += 1
            if misses >= m.miss_reset_steps:
                hold = 0
        if hold >= m.hold_steps:
            return True, step, step
        if step >= m.timeout_steps:
            return False, None, step
    return False, None, len(at_seq)


def run_tracker(traj: np.ndarray, m: MetricsSpec = PAPER, goal="towards") -> ReachTracker:
    """Feed a (T,) or (B, T) d_total trajectory to a tracker, one update per step."""
    traj = np.atleast_2d(np.asarray(traj, dtype=float))
    tr = ReachTracker(traj.shape[0], m, goal)
    for t in range(traj.shape[1]):
        tr.update(traj[:, t])
    return tr


def segments(*parts: tuple[float, int]) -> np.ndarray:
    """A trajectory from (value, count) pieces."""
    return np.concatenate([np.full(n, v) for v, n in parts])


# ------------------------------------------------------------------------------ d_total, sigma
def test_d_total_and_sigma_hand_values():
    """Equation 4 and 5 against hand computation: distances [1, 2, 3, 4] -> 2.5 and 1.2909944487."""
    angle = np.array([11.0, -2.0, 3.0, 0.0])
    target = np.array([10.0, 0.0, 6.0, -4.0])
    np.testing.assert_allclose(dist_deg(angle, target), [1, 2, 3, 4])
    assert d_total(angle, target) == pytest.approx(2.5, abs=1e-12)
    assert sigma(angle, target) == pytest.approx(1.2909944487358056, abs=1e-10)
    assert sigma(angle, target) == pytest.approx(math.sqrt(5.0 / 3.0), abs=1e-12)


def test_d_total_sigma_batched_and_one_joint():
    """Batched over runs (last axis = joints); one joint has sigma 0.0 by definition."""
    angle = np.array([[0.0, 0.0], [1.0, 5.0]])
    target = np.array([[2.0, 4.0], [0.0, 0.0]])
    np.testing.assert_allclose(d_total(angle, target), [3.0, 3.0])
    np.testing.assert_allclose(sigma(angle, target), [math.sqrt(2.0), math.sqrt(8.0)], rtol=1e-12)
    np.testing.assert_array_equal(sigma(np.array([[3.0], [7.0]]), np.zeros((2, 1))), [0.0, 0.0])
    assert d_total(np.array([[3.0]]), np.array([[-4.0]]))[0] == 7.0


def test_at_target_strict_thresholds():
    """towards: d < 5.0 (5.0 itself is off); away: d > 120.0 (120.0 itself is off)."""
    d = np.array([4.999, 5.0, 120.0, 120.001, np.nan])
    np.testing.assert_array_equal(at_target(d, False, PAPER), [True, False, False, False, False])
    np.testing.assert_array_equal(at_target(d, True, PAPER), [False, False, False, True, False])


# ------------------------------------------------------------------------------ reach rules
def test_always_at_target_reaches_at_step_100():
    """At target from the first step: reached on step 100 exactly, not on 99."""
    tr = run_tracker(np.full(99, AT))
    assert not tr.done[0] and not tr.reached[0] and tr.hold[0] == 99
    tr.update(np.array([AT]))
    assert tr.done[0] and tr.reached[0] and tr.steps_to_reach[0] == 100.0


def test_miss_49_keeps_count():
    """60 at, 49 off, 40 at: the count survives, reached at 60 + 49 + 40 = 149."""
    tr = run_tracker(segments((AT, 60), (OFF, 49), (AT, 40), (AT, 50)))
    assert tr.reached[0] and tr.steps_to_reach[0] == 149.0


def test_miss_50_resets_count():
    """60 at, 50 off, then at: the count restarts, reached at 60 + 50 + 100 = 210."""
    traj = segments((AT, 60), (OFF, 50), (AT, 200))
    tr = run_tracker(traj[:110])
    assert tr.hold[0] == 0 and tr.misses[0] == 50
    tr = run_tracker(traj)
    assert tr.reached[0] and tr.steps_to_reach[0] == 210.0


def test_misses_before_any_hold_change_nothing():
    """300 off (many times 50) then at: reached at 300 + 100 = 400."""
    tr = run_tracker(segments((OFF, 300), (AT, 100)))
    assert tr.reached[0] and tr.steps_to_reach[0] == 400.0


def test_scattered_misses_do_not_reset():
    """Alternating 1 at / 1 off never reaches 50 misses: 100th at-step is step 199."""
    traj = np.tile([AT, OFF], 150)
    tr = run_tracker(traj)
    assert tr.reached[0] and tr.steps_to_reach[0] == 199.0


def test_timeout_at_1000_steps():
    """Never at target: done on step 1000, not reached, steps_to_reach NaN (blank in the CSV)."""
    tr = run_tracker(np.full(999, OFF))
    assert not tr.done[0]
    tr.update(np.array([OFF]))
    assert tr.done[0] and not tr.reached[0] and np.isnan(tr.steps_to_reach[0])
    assert tr.steps[0] == 1000
    assert steps_to_reach_field(tr.steps_to_reach[0]) == ""
    assert steps_to_reach_field(149.0) == "149"


def test_reach_on_the_timeout_step_counts():
    """900 off then 100 at: the 100th at-step is step 1000, the last allowed: reached."""
    tr = run_tracker(segments((OFF, 900), (AT, 100)))
    assert tr.reached[0] and tr.steps_to_reach[0] == 1000.0
    tr = run_tracker(segments((OFF, 901), (AT, 100)))
    assert not tr.reached[0] and tr.done[0] and tr.steps[0] == 1000 and tr.hold[0] == 99


def test_done_runs_are_frozen():
    """Updates after done change nothing (steps, reached, final distance)."""
    tr = run_tracker(segments((AT, 100), (OFF, 30)))
    assert tr.steps[0] == 100 and tr.reached[0] and tr.final_dist_deg[0] == AT


def test_away_goal():
    """away: at target when d_total > 120; 130 for 100 steps reaches at 100, 119 never counts."""
    tr = run_tracker(segments((119.0, 10), (130.0, 100)), goal="away")
    assert tr.reached[0] and tr.steps_to_reach[0] == 110.0
    tr = run_tracker(np.full(1000, AT), goal="away")
    assert not tr.reached[0] and tr.done[0]


def test_batched_equals_one_by_one_mixed_goals():
    """Four runs with different trajectories and goals at once == each run alone."""
    trajs = np.stack([
        segments((AT, 60), (OFF, 49), (AT, 891)),
        segments((AT, 60), (OFF, 50), (AT, 890)),
        np.full(1000, OFF),
        segments((100.0, 20), (125.0, 980)),
    ])
    goals = ["towards", "towards", "towards", "away"]
    batch = run_tracker(trajs, goal=np.array(goals))
    np.testing.assert_array_equal(batch.steps_to_reach, [149.0, 210.0, np.nan, 120.0])
    for i, g in enumerate(goals):
        one = run_tracker(trajs[i], goal=g)
        assert one.reached[0] == batch.reached[i]
        assert one.steps[0] == batch.steps[i]
        np.testing.assert_array_equal(one.steps_to_reach[0], batch.steps_to_reach[i])


def test_restart_resets_only_masked_runs():
    """restart(mask) gives masked runs a fresh target; the others continue untouched."""
    tr = run_tracker(np.stack([np.full(100, AT), np.full(100, OFF)]))
    tr.restart(np.array([True, False]), goal="away")
    assert tr.steps.tolist() == [0, 100] and not tr.done[0] and tr.away.tolist() == [True, False]
    for _ in range(100):
        tr.update(np.array([130.0, AT]))
    assert tr.reached.tolist() == [True, True]
    assert tr.steps_to_reach.tolist() == [100.0, 200.0]


def test_truncate_marks_open_runs():
    """truncate ends open runs: done, not reached, truncated; done runs keep their result."""
    tr = run_tracker(np.stack([np.full(100, AT), np.full(100, OFF)]))
    cut = tr.truncate()
    assert cut.tolist() == [False, True]
    assert tr.done.all() and tr.reached.tolist() == [True, False]
    assert tr.truncated.tolist() == [False, True]


def test_tracker_summary_values():
    """final_* is the last counted step's value; mean_* the mean over counted steps."""
    tr = ReachTracker(1, MetricsSpec(hold_steps=2))
    for d, s in [(9.0, 3.0), (4.0, 1.0), (2.0, 0.5), (7.0, 7.0)]:
        tr.update(np.array([d]), np.array([s]))
    assert tr.steps_to_reach[0] == 3.0
    assert tr.final_dist_deg[0] == 2.0 and tr.final_sigma_deg[0] == 0.5
    assert tr.mean_dist_deg[0] == pytest.approx(5.0) and tr.mean_sigma_deg[0] == pytest.approx(1.5)


def test_summarise_target_modes():
    """final: last step; mean: mean over the target's steps; batched over leading axes."""
    d = np.array([[10.0, 6.0, 2.0], [8.0, 4.0, 3.0]])
    s = np.array([[1.0, 2.0, 0.0], [3.0, 3.0, 6.0]])
    fin = summarise_target(d, s)
    np.testing.assert_array_equal(fin.mean_dist_deg, [2.0, 3.0])
    np.testing.assert_array_equal(fin.sigma_deg, [0.0, 6.0])
    mean = summarise_target(d[0], s[0], how="mean")
    assert mean.mean_dist_deg == pytest.approx(6.0) and mean.sigma_deg == pytest.approx(1.0)
    with pytest.raises(SpecError, match="allowed: final, mean"):
        summarise_target(d, s, how="median")


def test_bad_goal_and_shapes():
    """Unknown goal: SpecError naming the allowed goals; wrong shapes: ValueError."""
    with pytest.raises(SpecError, match="allowed: towards, away"):
        ReachTracker(2, PAPER, "sideways")
    with pytest.raises(SpecError, match="allowed: towards, away"):
        ReachTracker(2, PAPER, np.array(["towards", "up"]))
    tr = ReachTracker(2, PAPER)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        tr.update(np.zeros(3))


# ------------------------------------------------------------------------------ properties
SMALL = MetricsSpec(hold_steps=5, miss_reset_steps=3, timeout_steps=40)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(st.booleans(), min_size=45, max_size=45), min_size=1, max_size=6))
def test_batched_tracker_equals_reference_loop(runs):
    """Small rules (hold 5, reset 3, timeout 40): batched tracker == plain loop, run by run."""
    at = np.array(runs)
    tr = run_tracker(np.where(at, AT, OFF), SMALL)
    for i, seq in enumerate(runs):
        reached, str_, steps = reference_reach(seq, SMALL)
        assert tr.reached[i] == reached and tr.steps[i] == steps and tr.done[i]
        assert (np.isnan(tr.steps_to_reach[i]) and str_ is None) or tr.steps_to_reach[i] == str_


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.booleans(), st.integers(1, 120)), min_size=1, max_size=40),
)
def test_paper_rules_properties(pieces):
    """Paper rules on runs of at/off blocks: 100 <= steps_to_reach <= 1000; fewer than 100
    at-steps within the first 1000 -> never reached; reached iff the reference says so."""
    seq = [a for a, n in pieces for _ in range(n)]
    tr = run_tracker(np.where(np.array(seq), AT, OFF), PAPER)
    reached, str_, _ = reference_reach(seq, PAPER)
    assert bool(tr.reached[0]) == reached
    if tr.reached[0]:
        assert PAPER.hold_steps <= tr.steps_to_reach[0] <= PAPER.timeout_steps
        assert tr.steps_to_reach[0] == str_
        assert sum(seq[: int(tr.steps_to_reach[0])]) >= PAPER.hold_steps
    if sum(seq[: PAPER.timeout_steps]) < PAPER.hold_steps:
        assert not tr.reached[0]
    assert tr.done[0] == (reached or len(seq) >= PAPER.timeout_steps)
