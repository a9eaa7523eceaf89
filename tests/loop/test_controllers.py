"""The SNN controller's step rows' weight means: read from the networks after a cycle that could
learn, kept while no cycle learns (the same numbers without reading every weight again)."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.loop import SNNController
from dreach.snn.batch import RunNetworks
from dreach.spec import NetworkSpec


class CountingNetworks(RunNetworks):
    """RunNetworks that count their weight_means reads."""

    reads = 0

    def weight_means(self):
        self.reads += 1
        return super().weight_means()


@pytest.mark.parametrize("per_joint", [False, True])
def test_weight_means_are_read_again_only_after_a_cycle_that_could_learn(per_joint):
    """Cycles learning, frozen, learning only in a waiting run (which cannot learn), frozen and
    learning again: every row's means equal a fresh read of the networks, and the networks are
    read once per cycle that could change a weight, plus the first."""
    b, j = 3, 2
    nets = CountingNetworks(NetworkSpec(preset="graded_precise"), b, j, [1, 2, 3])
    ctrl = SNNController(nets)
    rng = np.random.default_rng(4)
    on, off = np.ones(b, dtype=bool), np.zeros(b, dtype=bool)
    only_last = np.array([False, False, True])
    # (active, plastic, whether it could learn)
    plan = ([(on, on, True)] * 3 + [(on, off, False)] * 3 + [(~only_last, only_last, False)] * 2
            + [(on, only_last, True)] + [(on, off, False)] * 2)
    reads, values = [], []
    for active, plastic, learns in plan:
        tgt = rng.uniform(-90.0, 90.0, (b, j))
        r = rng.uniform(0.0, 1.0, (b, j))
        pl = np.repeat(plastic[:, None], j, axis=1) if per_joint else plastic
        before = nets.reads
        out = ctrl.step(active, tgt + 20.0, tgt, r, 1.0 - r, pl)
        reads.append(nets.reads - before)
        want_up, want_down = RunNetworks.weight_means(nets)
        np.testing.assert_array_equal(out.w_mean_up, want_up)
        np.testing.assert_array_equal(out.w_mean_down, want_down)
        values.append(out.w_mean_up.copy())
        assert reads[-1] == (1 if learns or len(reads) == 1 else 0)
    assert not np.array_equal(values[0], values[2])  # learning did move the means
    assert not np.array_equal(values[7], values[8])  # and the last run's learning too
