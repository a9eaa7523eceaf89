"""The NEST backend's closed-loop cycle against nest.Run alone (bench-realtime --loop full)."""

from __future__ import annotations

import math

import pytest

from dreach import bench as br

pytestmark = pytest.mark.nest

# The whole cycle (generators, Run, spikes, decode, arm, reward, step log) over nest.Run of the
# same cycle: measured 1.06-1.15 on this machine, under load too (both sides slow down alike).
# The goal is 1.3; the test allows some scheduling noise on a shared machine.
MAX_CYCLE_OVER_RUN = 1.5


def test_full_loop_cycle_costs_little_more_than_nest_run():
    config = br.BenchConfig(dofs=(1,), backends=("nest",), threads=(1,), loops=("full",),
                            cycles=60, warmup=2, max_cycle_s=5.0)
    row = br.run_bench(config)["rows"][0]
    assert row["status"] == "ok", row["note"]
    run_s, cycle_s = row["run_sec_per_cycle"], row["sec_per_cycle"]
    assert math.isfinite(run_s) and 0 < run_s <= cycle_s
    assert cycle_s / run_s <= MAX_CYCLE_OVER_RUN, (cycle_s, run_s)
    assert math.isfinite(row["start_sec_per_cycle"]) and math.isfinite(row["end_sec_per_cycle"])
    for key in ("start_over_run", "end_over_run"):
        assert 1.0 <= row[key] <= MAX_CYCLE_OVER_RUN, (key, row[key])
