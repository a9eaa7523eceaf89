"""The NEST backend's closed-loop cycle against nest.Run alone (bench-realtime --loop full)."""

from __future__ import annotations

import math

import pytest

from dreach import bench as br

pytestmark = pytest.mark.nest


def test_full_loop_row_times_the_cycle_and_nest_run_alone():
    """The NEST closed-loop row holds the cycle and nest.Run alone, both timed, the call inside
    the cycle. How close the two are is a goal of ``dreach bench-realtime`` (its summary), not of
    this test: timings on a shared machine belong to the benchmark."""
    config = br.BenchConfig(dofs=(1,), backends=("nest",), threads=(1,), loops=("full",),
                            cycles=20, warmup=2, max_cycle_s=5.0)
    result = br.run_bench(config)
    row = result["rows"][0]
    assert row["status"] == "ok", row["note"]
    run_s, cycle_s = row["run_sec_per_cycle"], row["sec_per_cycle"]
    assert math.isfinite(run_s) and 0 < run_s <= cycle_s
    assert math.isfinite(row["start_sec_per_cycle"]) and math.isfinite(row["end_sec_per_cycle"])
    for key in ("start_over_run", "end_over_run"):
        assert math.isfinite(row[key]) and row[key] >= 1.0, (key, row[key])
    goal = next(g for g in result["summary"]["goals"] if g["goal"].startswith("NEST closed-loop"))
    assert goal["measured"] == pytest.approx(max(row["start_over_run"], row["end_over_run"]))
