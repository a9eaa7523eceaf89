"""``dreach.bench.measure``: interleaved order, the row schema and its arithmetic, the
``--breakdown`` variants, over-bound, slow, missing and failing engines (fake engines on a fake clock)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

import dreach.bench as br
from dreach.bench import machine
from dreach.spec import NetworkSpec

from .fakes import COST_S, MHZ, FakeNetworks


def _loader_nest_missing(backend):
    if backend == "nest":
        raise br.BackendMissing("nest: simulated absence")
    return FakeNetworks


def test_interleaved_order_schema_and_missing_backend(clock):
    """Presets, then backends alternate within each DoF; the absent backend gives 'missing' rows;
    every row has exactly the schema's columns, with the arithmetic of each."""
    config = br.BenchConfig(dofs=(1, 2), backends=("numba", "nest"), threads=(1,),
                            loops=("snn", "full"), cycles=3, warmup=1, presets=("paper", "dreach"))
    result = br.run_bench(config, loader=_loader_nest_missing)
    rows = result["rows"]
    keys = [(r["dof"], r["loop"], r["preset"], r["backend"]) for r in rows]
    assert keys == [(d, lp, p, b) for d in (1, 2) for lp in ("snn", "full")
                    for p in ("paper", "dreach") for b in ("numba", "nest")]
    assert [r["order"] for r in rows] == list(range(16))
    assert all(list(r) == br.ROW_FIELDS for r in rows)
    assert [r["status"] for r in rows] == ["ok", "missing"] * 8
    assert all("simulated absence" in r["note"] for r in rows if r["backend"] == "nest")
    net = NetworkSpec(preset="paper")
    for r in rows[::2]:
        dof = r["dof"]
        assert r["n_cycles"] == 3
        assert r["neurons"] == 109 * dof and r["plastic_synapses"] == 1600 * dof
        assert r["poisson_sources"] == 100 * dof
        assert r["rtf"] == pytest.approx(0.15 / r["sec_per_cycle"], rel=1e-12)
        assert r["p10_s"] <= r["sec_per_cycle"] <= r["p90_s"]
        assert r["neuron_updates_per_s"] == pytest.approx(
            r["neurons"] * net.substeps_per_step / r["sec_per_cycle"], rel=1e-12)
        # per joint: 30 sensory spikes x 40 plastic synapses out, 100 action spikes x 40 in
        assert r["spikes_per_cycle"] == 136 * dof
        assert (r["sensory_spikes"], r["action_spikes"], r["reward_spikes"]) == (
            30 * dof, 100 * dof, 5 * dof)
        assert r["synapse_events_per_s"] == pytest.approx(
            (30 * 40 + 100 * 40) * dof / r["sec_per_cycle"], rel=1e-12)
        assert r["peak_rss_mb"] > 10
        # the network step costs exactly COST_S["full"] per joint on the fake clock
        assert r["snn_sec_per_cycle"] == pytest.approx(COST_S["full"] * dof, rel=1e-9)
        if r["loop"] == "snn":
            assert r["sec_per_cycle"] == pytest.approx(COST_S["full"] * dof, rel=1e-9)
        # the limits: work per joint-cycle and CPU cycles per item at MHZ on 1 thread
        assert r["engine_threads"] == 1 and r["cpu_mhz"] == MHZ
        assert r["sec_per_joint_cycle"] == pytest.approx(r["sec_per_cycle"] / dof, rel=1e-12)
        assert r["neuron_updates_per_joint_cycle"] == 109 * 1500
        assert r["random_draws_per_joint_cycle"] == 100 * 1500
        assert r["synapse_events_per_joint_cycle"] == pytest.approx(5200.0, rel=1e-12)
        cycles = r["sec_per_cycle"] * MHZ * 1e6 / dof
        assert r["core_cycles_per_joint_cycle"] == pytest.approx(cycles, rel=1e-12)
        assert r["cycles_per_neuron_update"] == pytest.approx(cycles / 163500, rel=1e-12)
        assert r["cycles_per_random_draw"] == pytest.approx(cycles / 150000, rel=1e-12)
        assert r["cycles_per_synapse_event"] == pytest.approx(cycles / 5200, rel=1e-12)
        # the fake clock is also the CPU clock: the network step's CPU seconds are its cost
        assert r["cpu_sec_per_cycle"] == pytest.approx(COST_S["full"] * dof, rel=1e-9)
        assert r["cpu_cycles_per_joint_cycle"] == pytest.approx(COST_S["full"] * MHZ * 1e6)
        assert all(math.isnan(r[k]) for k in br.ROW_FIELDS if k.startswith("t_"))  # no --breakdown
    series = result["summary"]["series"]
    assert series["nest/1t/snn"]["largest_realtime_dof"] is None
    assert series["numba/1t/snn"]["status"] == ["ok"]
    assert "numba/1t/full/dreach" in series
    lim = series["numba/1t/snn"]["limits"]  # 2 points: no fit, the largest row per joint
    assert lim["s_per_joint_cycle"] == pytest.approx(COST_S["full"], rel=1e-9)
    assert lim["cycles_per_neuron_update"] == pytest.approx(COST_S["full"] * MHZ * 1e6 / 163500)
    budget = result["summary"]["goal_budget"]
    assert budget["core_cycles_per_joint_cycle"] == pytest.approx(0.07e-3 * MHZ * 1e6)
    assert budget["cycles_per_item"] == pytest.approx(140000 / (163500 + 150000 + 5200))


def test_breakdown_phases_from_switched_off_variants(clock):
    """--breakdown: the variants are built with sources silent / undriven and stepped frozen;
    on the fake clock the shares are exactly the costs' differences, and the phase cycles per
    item follow. NEST rows and --loop full rows say why they have none."""
    FakeNetworks.specs, FakeNetworks.seen = [], set()
    config = br.BenchConfig(dofs=(2,), backends=("numba", "nest"), threads=(1,),
                            loops=("snn", "full"), cycles=4, warmup=1, breakdown=True)
    rows = br.run_bench(config, loader=lambda b: FakeNetworks)["rows"]
    snn = rows[0]
    assert (snn["backend"], snn["loop"], snn["status"], snn["note"]) == ("numba", "snn", "ok", "")
    full = COST_S["full"]
    assert snn["t_neurons_frac"] == pytest.approx(COST_S["silent"] / full, rel=1e-9)
    assert snn["t_sources_frac"] == pytest.approx(0.3, rel=1e-9)
    assert snn["t_delivery_frac"] == pytest.approx(0.3, rel=1e-9)
    assert snn["t_plasticity_frac"] == pytest.approx(0.2, rel=1e-9)
    cycles = full * MHZ * 1e6
    assert snn["neuron_phase_cycles_per_update"] == pytest.approx(0.2 * cycles / 163500, rel=1e-9)
    assert snn["source_phase_cycles_per_draw"] == pytest.approx(0.3 * cycles / 150000, rel=1e-9)
    assert snn["synapse_phase_cycles_per_event"] == pytest.approx(0.5 * cycles / 5200, rel=1e-9)
    drives = [(s.state_drive, s.reward_drive, s.exploration) for s in FakeNetworks.specs]
    assert any(all(d.rate_hz == 0.0 for d in ds) for ds in drives)  # silent
    assert any(all(d.weight_pa == 0.0 and d.rate_hz > 0 for d in ds) for ds in drives)  # undriven
    # every variant but full steps with learning off (warm-up and the row itself: "full", on)
    assert FakeNetworks.seen == {("full", True), ("frozen", False), ("undriven", False),
                                 ("silent", False)}
    assert rows[1]["backend"] == "nest" and rows[1]["note"] == "breakdown: numba only"
    assert rows[2]["loop"] == "full" and rows[2]["note"] == "breakdown: --loop snn rows only"
    assert all(math.isnan(r["t_neurons_frac"]) for r in rows[1:])
    md = br.markdown_table({"rows": rows, "summary": br.summarize(rows, {"mhz": MHZ,
                                                                         "source": "test"})})
    assert "neurons / sources / delivery / plasticity |" in md and "20% / 30% / 30% / 20%" in md
    assert "breakdown: neurons 20%" in br.format_row(snn)


def test_variant_specs_switch_off_one_part_each():
    net = NetworkSpec(preset="dreach")
    assert br.variant_spec(net, "full") is net and br.variant_spec(net, "frozen") is net
    silent, undriven = br.variant_spec(net, "silent"), br.variant_spec(net, "undriven")
    for drive in ("state_drive", "reward_drive", "exploration"):
        assert getattr(silent, drive).rate_hz == 0.0
        assert getattr(silent, drive).weight_pa == getattr(net, drive).weight_pa
        assert getattr(undriven, drive).weight_pa == 0.0
        assert getattr(undriven, drive).rate_hz == getattr(net, drive).rate_hz
    assert silent.synapse == net.synapse and undriven.synapse == net.synapse  # preset kept


def test_unknown_clock_is_said_not_guessed(monkeypatch):
    monkeypatch.setattr(machine, "cpu_clock", lambda: {"mhz": None, "source": "none here"})
    config = br.BenchConfig(dofs=(1,), backends=("numba",), threads=(1,), cycles=2, warmup=0)
    result = br.run_bench(config, loader=lambda b: FakeNetworks)
    row = result["rows"][0]
    assert math.isnan(row["cpu_mhz"]) and math.isnan(row["cycles_per_neuron_update"])
    assert row["cpu_sec_per_cycle"] >= 0 and math.isnan(row["cpu_cycles_per_joint_cycle"])
    assert row["neuron_updates_per_joint_cycle"] == 163500  # the work is still counted
    assert "CPU clock unknown" in br.format_row(row)
    text = br.format_summary(result["summary"])
    assert "CPU clock: unknown (none here): no CPU cycles per item" in text
    assert result["summary"]["goal_budget"] is None


@pytest.mark.parametrize(("warmup", "loop", "kind"),
                         [(2, "snn", "warm-up cycle 1"), (0, "full", "the first timed cycle")])
def test_over_bound_stops_after_first_cycle_and_skips_larger_dof(warmup, loop, kind):
    """A tiny bound: the first cycle stops the row, larger DoF of that series are not built."""
    FakeNetworks.built = []
    config = br.BenchConfig(dofs=(1, 2, 4), backends=("numba",), threads=(1,), loops=(loop,),
                            cycles=5, warmup=warmup, max_cycle_s=1e-12, breakdown=True)
    rows = br.run_bench(config, loader=lambda b: FakeNetworks)["rows"]
    assert [r["status"] for r in rows] == ["over_bound"] * 3
    # warm-up cycles stop only beyond 10 x the bound; 1e-11 s is far beyond it too
    assert rows[0]["n_cycles"] == 1 and f"stopped at {kind}:" in rows[0]["note"]
    assert rows[0]["rtf"] == pytest.approx(0.15 / rows[0]["sec_per_cycle"])
    assert all(np.isnan(r["sec_per_cycle"]) and "not run" in r["note"] for r in rows[1:])
    assert FakeNetworks.built == [1, 1]  # the 1-DoF warm-up build, the 1-DoF row, no breakdown


class SlowCyclesNetworks(FakeNetworks):
    """Advances the fake clock by 0.1 s in the cycles listed in ``slow`` (per build, from 0)."""

    slow: tuple = ()

    def step(self, *args):
        if self.shape[1] > 1 and self.calls in self.slow:
            self.clock.t += 0.1
        return super().step(*args)


@pytest.mark.parametrize(("slow", "status", "where"), [
    ((2,), "ok", ""), ((0, 2), "ok", ""), ((1, 2), "over_bound", "the first timed cycle"),
    ((0, 1), "over_bound", "warm-up cycle 2")])
def test_one_slow_cycle_does_not_stop_a_row(clock, slow, status, where):
    """With 2 warm-up cycles and a 0.03 s bound: single slow cycles are noise; two slow cycles
    in a row (up to the first timed one) stop the row."""
    SlowCyclesNetworks.slow = slow
    config = br.BenchConfig(dofs=(2,), backends=("numba",), threads=(1,), cycles=3, warmup=2,
                            max_cycle_s=0.03)
    row = br.run_bench(config, loader=lambda b: SlowCyclesNetworks)["rows"][0]
    assert row["status"] == status
    assert row["n_cycles"] == (3 if status == "ok" else 1)
    assert f"stopped at {where}:" in row["note"] if where else row["note"] == ""


def test_predictions_skip_a_build():
    """Linear scaling of the series' last row: build time, one cycle, memory."""
    config = br.BenchConfig(max_cycle_s=2.0, max_build_s=100.0)
    last = {"dof": 10, "build_s": 1.0, "sec_per_cycle": 1.0, "rss_added_mb": 1.0,
            "backend": "numba", "loop": "snn"}
    assert br.predicted_over(last, 100, config) is None  # 10 s build, 10 s cycle
    assert "predicted build 200 s" in br.predicted_over({**last, "build_s": 20.0}, 100, config)
    assert "predicted cycle 30 s" in br.predicted_over(last, 300, config)
    assert "predicted memory" in br.predicted_over({**last, "rss_added_mb": 1e8}, 20, config)
    avail = machine.available_mb()
    if avail is not None:  # --breakdown holds five builds at once
        fits = {**last, "rss_added_mb": 0.1 * avail}  # 0.2 x available at 2 x the DoF, x 5: 1.0
        assert br.predicted_over(fits, 20, config) is None
        assert "predicted memory" in br.predicted_over(
            fits, 20, br.BenchConfig(max_cycle_s=2.0, max_build_s=100.0, breakdown=True))


def test_build_bound_predicts_and_skips():
    """A build bound below the measured build time stops the series at the next DoF."""
    config = br.BenchConfig(dofs=(1, 64), backends=("numba",), threads=(1,), cycles=2,
                            warmup=0, max_build_s=1e-12)
    rows = br.run_bench(config, loader=lambda b: FakeNetworks)["rows"]
    assert rows[0]["status"] == "ok" and rows[1]["status"] == "over_bound"
    assert "not run" in rows[1]["note"]


class FailingNetworks(FakeNetworks):
    """Fails from 2 joints on (the 1-joint warm-up build still works)."""

    def step(self, *args):
        if self.shape[1] >= 2:
            raise RuntimeError("simulated engine failure")
        return super().step(*args)


def test_failing_row_is_reported_and_ends_its_series_only():
    """An engine that raises gives an 'error' row with the message; the other backend goes on."""
    config = br.BenchConfig(dofs=(1, 2, 4), backends=("numba", "nest"), threads=(1,), cycles=2,
                            warmup=0)
    rows = br.run_bench(config, loader=lambda b: FailingNetworks if b == "nest" else FakeNetworks)
    status = [(r["dof"], r["backend"], r["status"]) for r in rows["rows"]]
    assert status == [(1, "numba", "ok"), (1, "nest", "ok"), (2, "numba", "ok"),
                      (2, "nest", "error"), (4, "numba", "ok"), (4, "nest", "error")]
    assert "RuntimeError: simulated engine failure" in rows["rows"][3]["note"]
    assert rows["rows"][5]["note"] == "not run: dof 2 failed"


class FailingVariantNetworks(FakeNetworks):
    """The silent variant of the breakdown fails to build (the measured row itself works)."""

    def __init__(self, net, *args):
        if net.state_drive.rate_hz == 0.0:
            raise RuntimeError("no silent build")
        super().__init__(net, *args)


def test_failing_breakdown_keeps_the_row():
    """A breakdown that raises is said in the note; the row's own figures and the series stay."""
    config = br.BenchConfig(dofs=(1, 2), backends=("numba",), threads=(1,), cycles=2, warmup=0,
                            breakdown=True)
    rows = br.run_bench(config, loader=lambda b: FailingVariantNetworks)["rows"]
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert all(r["note"] == "breakdown failed: RuntimeError: no silent build" for r in rows)
    assert all(math.isnan(r["t_neurons_frac"]) and r["sec_per_cycle"] > 0 for r in rows)


class BrokenNetworks(FakeNetworks):
    def step(self, *args):
        raise RuntimeError("broken from the start")


def test_engine_failing_at_warm_up_gives_error_rows():
    config = br.BenchConfig(dofs=(1, 2), backends=("numba", "nest"), threads=(1,), cycles=2)
    rows = br.run_bench(config, loader=lambda b: BrokenNetworks if b == "nest" else FakeNetworks)
    assert [r["status"] for r in rows["rows"]] == ["ok", "error", "ok", "error"]
    assert rows["rows"][1]["note"] == "warm-up failed: RuntimeError: broken from the start"


def test_load_engine_reports_missing_module(monkeypatch):
    """A simulator that cannot be imported raises BackendMissing."""
    monkeypatch.setitem(sys.modules, "nest", None)
    with pytest.raises(br.BackendMissing, match="nest"):
        br.load_engine("nest")
