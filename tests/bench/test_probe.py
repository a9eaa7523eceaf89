"""The policy probe's training trace: one row per training cycle and joint, ending on the
weights the probe reports."""

from __future__ import annotations

import numpy as np
from tiny import tiny_spec, write_spec

from dreach.bench.probe import main, probe
from dreach.spec import ExperimentSpec


def test_trace_has_every_training_cycle_and_ends_on_the_trained_pathways():
    spec = ExperimentSpec.model_validate(tiny_spec(seeds=(5, 6), robot={"kind": "ur5", "dof": 2}))
    trace: list = []
    p = probe(spec, trace)
    assert len(trace) >= 3 and all(t.shape == (2, 2, 7) for t in trace)
    np.testing.assert_array_equal(trace[-1][..., 3:], p.pathways_pa)
    # the errors are angle - target at the cycle's start: the first is the start pose's error
    assert np.all(np.isfinite(np.stack(trace)[..., 0]))
    rewards = np.stack(trace)[..., 1:3]
    assert rewards.min() >= 0.0 and rewards.max() <= 1.0 and rewards.max() > 0.0


def test_trace_of_a_joint_the_arm_does_not_have_is_one_line_exit_2(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec())
    assert main([str(spec), "--trace", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --trace: joint 3 not in 1..1"]
