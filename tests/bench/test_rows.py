"""``dreach.bench.rows``: the breakdown shares."""

from __future__ import annotations

import math

import pytest

from dreach.bench.rows import fill_breakdown


def test_breakdown_shares_sum_to_one():
    row = {"dof": 2, "cpu_mhz": 1000.0, "synapse_events_per_joint_cycle": 0.0,
           "neuron_updates_per_joint_cycle": 1e6, "random_draws_per_joint_cycle": 1.0}
    fill_breakdown(row, {"full": 3.0, "frozen": 2.9, "undriven": 1.0, "silent": 1.2})
    # 3 CPU seconds for 2 joints at 1000 MHz: 1.5e9 cycles per joint-cycle, 0.4 of it neurons
    assert row["neuron_phase_cycles_per_update"] == pytest.approx(0.4 * 1.5e9 / 1e6, rel=1e-12)
    assert row["breakdown_cpu_s"] == 3.0
    shares = [row[k] for k in ("t_neurons_frac", "t_sources_frac", "t_delivery_frac",
                               "t_plasticity_frac")]
    assert sum(shares) == pytest.approx(1.0, abs=1e-12)
    assert row["t_sources_frac"] < 0  # noise is shown, not clipped
    assert math.isnan(row["synapse_phase_cycles_per_event"])  # no synapse events
