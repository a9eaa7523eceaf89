"""``dreach.bench.floor``: the floor's arithmetic, its loops and when it is measured."""

from __future__ import annotations

import numpy as np
import pytest

import dreach.bench as br
from dreach.bench import report
from dreach.bench.floor import floor_per_joint_cycle

from .fakes import FakeNetworks


def test_floor_arithmetic_and_line():
    """The floor per joint-cycle is the iaf updates and the drawn sources (every population but
    the undriven sensory one) of a cycle at the measured rates; the line says it beside the goal."""
    f = {"lanes": 16, "neurons_per_lane": 100, "sources_per_lane": 100, "drawn_sources_per_lane": 80,
         "s_per_neuron_update": 2e-10, "cycles_per_neuron_update": 0.5,
         "s_per_source_draw": 3e-10, "cycles_per_source_draw": 0.75,
         "s_per_source_hash": 4e-11, "cycles_per_source_hash": 0.1,
         "s_per_source_compare": 2.6e-10, "cycles_per_source_compare": 0.65}
    j = floor_per_joint_cycle(f)
    assert j["neuron_updates"] == 150_000 and j["source_draws"] == 120_000
    assert j["s"] == pytest.approx(150_000 * 2e-10 + 120_000 * 3e-10, rel=1e-12)
    assert j["cycles"] == pytest.approx(150_000 * 0.5 + 120_000 * 0.75, rel=1e-12)
    line = report._floor_line({"floor": f, "floor_per_joint_cycle": j,
                               "goal_budget": {"ms_per_joint_cycle": 0.07}})
    assert "0.5 cycles per update" in line and "0.066 ms" in line and "0.07 ms" in line
    assert report._floor_line({"floor": None}) is None
    assert "not measured (X: y)" in report._floor_line({"floor": {"error": "X: y"}})
    assert floor_per_joint_cycle(None) is None and floor_per_joint_cycle({"error": "X: y"}) is None


def test_floor_loops_do_the_real_work():
    """The timed loops are the kernel's: the draws add Poisson(0.2) counts x 50 pA per source and
    step (mean within 5 standard errors), and the neuron update decays the potentials."""
    from dreach.bench import floor as fl
    from dreach.snn import kernels as K
    n_i, lanes = 10, 16
    n_s = n_i * lanes
    thr = np.repeat(fl.thresholds_u32(fl.LAMBDA_PER_STEP)[:, None], n_s, axis=1)
    ring = np.zeros((fl.RING_SLOTS, 2, n_s))
    key = np.random.default_rng(3).integers(0, 2**63, n_s).astype(np.uint64)  # unrelated streams
    fl._draws(np.zeros(n_s, dtype=np.uint64), key, thr, ring, n_s)
    counts = ring[:, 0].sum() / 50.0  # the ring is never emptied here: every step's counts
    n = n_s * fl.STEPS
    assert abs(counts / n - 0.2) < 5 * np.sqrt(0.2 / n)
    S = np.zeros((4, 64))
    S[K.V] = 5.0
    fl._neurons(S, np.zeros((fl.RING_SLOTS, 2, 64)), np.zeros(72, dtype=np.bool_), 64,
                np.exp(-0.01), 0.0, 0.9)
    assert np.allclose(S[K.V], 5.0 * np.exp(-0.01) ** fl.STEPS, rtol=1e-9)


def test_floor_is_measured_on_the_real_kernels_and_can_be_switched_off(clock):
    """A run with numba measures the floor (the real kernels, whatever engine the rows use);
    --no-floor and a run without numba do not."""
    cfg = br.BenchConfig(dofs=(1,), backends=("numba",), threads=(1,), cycles=1, warmup=0)
    f = br.run_bench(cfg, loader=lambda b: FakeNetworks)["summary"]["floor"]
    assert f["lanes"] == 16 and f["neurons_per_lane"] == 100 and f["cycles_per_neuron_update"] > 0
    off = br.BenchConfig(dofs=(1,), backends=("numba",), threads=(1,), cycles=1, warmup=0,
                         floor=False)
    assert br.run_bench(off, loader=lambda b: FakeNetworks)["summary"]["floor"] is None
    nest = br.BenchConfig(dofs=(1,), backends=("nest",), threads=(1,), cycles=1, warmup=0)
    assert br.run_bench(nest, loader=lambda b: FakeNetworks)["summary"]["floor"] is None


def test_policy_call_is_timed_on_the_public_policy():
    """The policy measurement calls the real SNNPolicy (a frozen policy's first moves) and gives
    positive CPU and wall seconds; its ratio is the call over joints x the floor."""
    from dreach.bench.policy_call import measure_policy_call, policy_over_floor
    p = measure_policy_call(seed=1, calls=3, warmup=1, n_joints=2)
    assert p["joints"] == 2 and p["calls"] == 3 and p["preset"] == "graded_precise"
    assert 0 < p["cpu_s_best"] <= p["cpu_s_median"] and p["wall_s_median"] > 0
    r = policy_over_floor(p, {"s": 1e-4})
    assert r["median"] == pytest.approx(p["cpu_s_median"] / 2e-4)
    assert policy_over_floor({"error": "X"}, {"s": 1e-4}) is None
    assert policy_over_floor(p, None) is None
