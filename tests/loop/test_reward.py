"""The three reward functions (paper section II-C): sign per joint, winner routing, ties, none."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dreach.exceptions import SpecError
from dreach.loop.reward import REWARD_KINDS, check_reward_kind, compute_reward

# Two runs x three joints. Joint 0 gets closer, joint 1 farther, joint 2 does not move.
PREV = np.array([[10.0, 10.0, 10.0], [3.0, 0.5, 7.0]])
DIST = np.array([[8.0, 12.0, 10.0], [2.5, 1.5, 7.0]])
UP = np.array([[30, 5, 4], [2, 9, 3]])
DOWN = np.array([[10, 20, 4], [8, 1, 3]])


def test_towards_rewards_shrinking_distance_to_the_winner():
    """towards: only joint 0 (closer) is rewarded; run 0 up won -> reward_up, run 1 down won."""
    out = compute_reward("towards", PREV, DIST, UP, DOWN)
    np.testing.assert_array_equal(out.rewarded, [[True, False, False], [True, False, False]])
    np.testing.assert_array_equal(out.reward_up, [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(out.reward_down, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(out.plastic, [True, True])
    assert out.reward_up.dtype == np.float64 and out.rewarded.dtype == bool


def test_away_rewards_growing_distance_to_the_winner():
    """away: only joint 1 (farther) is rewarded; run 0 down won, run 1 up won."""
    out = compute_reward("away", PREV, DIST, UP, DOWN)
    np.testing.assert_array_equal(out.rewarded, [[False, True, False], [False, True, False]])
    np.testing.assert_array_equal(out.reward_up, [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(out.reward_down, [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])


def test_spike_tie_gets_no_dopamine():
    """S_up == S_down: no winner, no dopamine, even if the distance changed (e.g. arm dynamics)."""
    out = compute_reward("towards", np.array([[5.0]]), np.array([[4.0]]), np.array([[7]]),
                         np.array([[7]]))
    assert not out.rewarded[0, 0] and out.reward_up[0, 0] == 0.0 and out.reward_down[0, 0] == 0.0


def test_float_noise_is_no_change():
    """A change within tol_deg (1e-9 deg) is no change for either kind; 1e-6 deg is a change."""
    prev = np.array([[5.0, 5.0]])
    dist = prev + np.array([[-1e-12, -1e-6]])
    up, down = np.array([[3, 3]]), np.array([[1, 1]])
    assert compute_reward("towards", prev, dist, up, down).rewarded.tolist() == [[False, True]]
    grown = 2.0 * prev - dist
    assert compute_reward("away", prev, grown, up, down).rewarded.tolist() == [[False, True]]


def test_none_never_rewards_and_freezes():
    """none: all zeros, nothing rewarded, plastic False for every run."""
    out = compute_reward("none", PREV, DIST, UP, DOWN)
    assert not out.rewarded.any() and not out.reward_up.any() and not out.reward_down.any()
    np.testing.assert_array_equal(out.plastic, [False, False])
    assert out.reward_up.shape == (2, 3) and out.plastic.shape == (2,)


def test_graded_level():
    """graded: level * min(1, |change| / scale): changes 0.5 and 3 deg with scale 2 -> 0.25, 1.0."""
    prev = np.array([[4.0, 9.0]])
    dist = np.array([[3.5, 6.0]])
    out = compute_reward("towards", prev, dist, np.array([[5, 0]]), np.array([[0, 5]]),
                         level=0.5, graded=True, graded_scale_deg=2.0)
    np.testing.assert_allclose(out.reward_up, [[0.125, 0.0]])
    np.testing.assert_allclose(out.reward_down, [[0.0, 0.5]])


def test_unknown_kind_and_shapes():
    """Unknown kind: SpecError listing the three; mismatched shapes: ValueError."""
    assert REWARD_KINDS == ("towards", "away", "none")
    assert check_reward_kind("away") == "away"
    with pytest.raises(SpecError, match="allowed: towards, away, none"):
        compute_reward("closer", PREV, DIST, UP, DOWN)
    with pytest.raises(ValueError, match="share one"):
        compute_reward("towards", PREV, DIST[:, :2], UP, DOWN)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(0, 360), st.floats(0, 360), st.integers(0, 50), st.integers(0, 50)),
        min_size=1,
        max_size=12,
    )
)
def test_reward_matches_elementwise_rule(rows):
    """Vectorised output == the rule applied joint by joint; at most one population per joint."""
    a = np.array(rows, dtype=float).reshape(1, -1, 4)
    prev, dist, up, down = (a[..., k] for k in range(4))
    for kind in ("towards", "away"):
        out = compute_reward(kind, prev, dist, up, down)
        for j, (p, d, u, w) in enumerate(rows):
            better = d < p - 1e-9 if kind == "towards" else d > p + 1e-9
            assert out.reward_up[0, j] == (1.0 if better and u > w else 0.0)
            assert out.reward_down[0, j] == (1.0 if better and w > u else 0.0)
            assert out.rewarded[0, j] == (better and u != w)
        assert not ((out.reward_up > 0) & (out.reward_down > 0)).any()
