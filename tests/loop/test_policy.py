"""SNNPolicy: a trained network as a policy for any loop."""

from __future__ import annotations

import numpy as np
import pytest
from tiny import tiny_spec

import dreach


@pytest.fixture(scope="module")
def trained():
    spec = dreach.load_spec(tiny_spec(seeds=[5], robot={"kind": "ur5", "dof": 2}))
    return spec, dreach.Weights(dreach.train(spec).weights)


def test_frozen_policy_keeps_its_weights_and_repeats_after_reset(trained):
    _, w = trained
    policy = dreach.SNNPolicy.from_weights(w)
    w0 = policy.weights.copy()
    first = [policy([0.0, 0.0], [30.0, -40.0]) for _ in range(5)]
    np.testing.assert_array_equal(policy.weights, w0)
    assert first[-1][0] > 0 > first[-1][1]  # moves each joint towards its target
    policy.reset()
    again = [policy([0.0, 0.0], [30.0, -40.0]) for _ in range(5)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    other_seed = dreach.SNNPolicy.from_weights(w, seed=123)  # any seed: new noise, same weights
    np.testing.assert_array_equal(other_seed.weights, w0)
    assert not np.array_equal(np.array([other_seed([0.0, 0.0], [30.0, -40.0]) for _ in range(5)]),
                              np.array(first))


def test_learning_policy_changes_its_weights_with_dopamine(trained):
    spec, w = trained
    policy = dreach.SNNPolicy.from_weights(w, learning=True)
    w0 = policy.weights.copy()
    for _ in range(10):
        policy([0.0, 0.0], [30.0, -40.0], reward_up=1.0, reward_down=[0.0, 1.0])
    assert not np.array_equal(policy.weights, w0)
    untrained = dreach.SNNPolicy.from_spec(spec)
    assert untrained.learning and untrained.n_joints == 2
    frozen = dreach.SNNPolicy.from_weights(w)
    frozen([0.0, 0.0], [1.0, 1.0])
    frozen.learning = True  # restarts the networks with their traces
    frozen([0.0, 0.0], [1.0, 1.0], reward_up=0.5)


def test_bad_input_is_one_line_dreach_errors(trained):
    _, w = trained
    policy = dreach.SNNPolicy.from_weights(w)
    with pytest.raises(dreach.DreachError, match=r"angle_deg: shape \(3,\); allowed: \(2,\)"):
        policy([0.0, 0.0, 0.0], [1.0, 1.0])
    with pytest.raises(dreach.DreachError, match="target_deg: holds NaN or inf"):
        policy([0.0, 0.0], [np.inf, 1.0])
    with pytest.raises(dreach.DreachError, match="a frozen policy takes no reward"):
        policy([0.0, 0.0], [1.0, 1.0], reward_up=1.0)
    learner = dreach.SNNPolicy.from_weights(w, learning=True)
    with pytest.raises(dreach.DreachError, match=r"reward_down: allowed: .*\[0, 1\]"):
        learner([0.0, 0.0], [1.0, 1.0], reward_down=2.0)
    with pytest.raises(dreach.DreachError, match="run: 1 is not a run"):
        dreach.SNNPolicy.from_weights(w, run=1)
    with pytest.raises(dreach.WeightsError, match="network spec differs"):
        bigger = dreach.load_spec(tiny_spec(network={"populations": {"sensory": 10}}))
        dreach.SNNPolicy(bigger.network, 2, weights=w.run(0))


def test_a_frozen_call_is_one_engine_cycle_without_dopamine_or_traces(trained):
    """Δθ of a frozen call equals the same-seed networks stepped directly: no reward, weights
    frozen, traces dropped; NaN or inf among the angles is refused."""
    _, w = trained
    a, b = dreach.SNNPolicy.from_weights(w, seed=9), dreach.SNNPolicy.from_weights(w, seed=9)
    for _ in range(3):
        want = b.networks.step(np.array([[1.0, -2.0]]), np.array([[20.0, 10.0]]), np.zeros((1, 2)),
                               np.zeros((1, 2)), np.zeros(1, dtype=bool),
                               keep_traces=np.zeros(1, dtype=bool)).delta_deg[0]
        np.testing.assert_array_equal(a([1.0, -2.0], [20.0, 10.0]), want)
    for bad in ([1e308, np.inf], [np.nan, 1.0]):
        with pytest.raises(dreach.DreachError, match="angle_deg: holds NaN or inf"):
            a(bad, [0.0, 0.0])
