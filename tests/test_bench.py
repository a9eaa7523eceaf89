"""``dreach bench-realtime`` (``dreach.bench``): interleaved order, the one row schema and its
arithmetic (work per joint-cycle, CPU cycles per item), the ``--breakdown`` phases, the goals,
missing / over-bound / failing engines (fake engines on a fake clock), ``--replot``, the CPU clock
reader, and a real smoke run of both backends through the CLI."""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import pytest

import dreach.bench as br
from dreach.bench import machine, measure, report
from dreach.bench.floor import floor_per_joint_cycle
from dreach.bench.rows import fill_breakdown
from dreach.exceptions import DreachError
from dreach.spec import NetworkSpec

ROOT = Path(__file__).resolve().parents[1]
MHZ = 2000.0  # the fake clock of these tests


class _Result(NamedTuple):
    s_up: np.ndarray
    s_down: np.ndarray
    delta_deg: np.ndarray
    sign: np.ndarray
    dopamine: np.ndarray


class FakeClock:
    """Stands in for ``time`` in :mod:`dreach.bench.measure`: only fake engines advance it."""

    def __init__(self) -> None:
        self.t = 0.0

    def perf_counter(self) -> float:
        return self.t


@pytest.fixture
def clock(monkeypatch):
    """A deterministic clock for the measurement and a known CPU clock of MHZ."""
    fake = FakeClock()
    monkeypatch.setattr(measure, "time", SimpleNamespace(perf_counter=fake.perf_counter,
                                                         process_time=fake.perf_counter))
    monkeypatch.setattr(machine, "cpu_clock", lambda: {"mhz": MHZ, "source": "test"})
    FakeNetworks.clock = fake
    yield fake
    FakeNetworks.clock = None


# Cost of one cycle per joint of the fake engine, by what is switched on (seconds).
COST_S = {"full": 0.010, "frozen": 0.008, "undriven": 0.005, "silent": 0.002}


class FakeNetworks:
    """The engine API (constructor, step, population_counts, weight_means) with fixed spike
    counts per joint and cycle: 30 smaller, 60 up, 40 down, 5 reward_up, 1 output+. On the fake
    clock a cycle costs COST_S per joint by the variant the spec and ``plastic`` make."""

    built: list = []
    specs: list = []
    seen: set = set()  # (variant, learning on) of every step
    clock: FakeClock | None = None

    def __init__(self, net, n_batch, n_joints, seeds):
        self.net, self.shape = net, (n_batch, n_joints)
        self.calls = 0
        FakeNetworks.built.append(n_joints)
        FakeNetworks.specs.append(net)

    def variant(self, plastic) -> str:
        if self.net.state_drive.rate_hz == 0.0:
            return "silent"
        if self.net.state_drive.weight_pa == 0.0:
            return "undriven"
        return "full" if np.all(plastic) else "frozen"

    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic):
        # plastic per run, or per joint (rest_after_hold_steps, preset dreach)
        assert np.shape(angle_deg) == self.shape and np.shape(plastic) in ((self.shape[0],), self.shape)
        self.calls += 1
        FakeNetworks.seen.add((self.variant(plastic), bool(np.all(plastic))))
        if self.clock is not None:
            self.clock.t += COST_S[self.variant(plastic)] * self.shape[1]
        up, down = np.full(self.shape, 60), np.full(self.shape, 40)
        return _Result(up, down, self.net.gain_deg_per_spike * (up - down),
                       np.ones(self.shape, np.int8), np.zeros(self.shape + (2,)))

    def population_counts(self):
        """smaller, greater, up, down, reward_up, reward_down, output+, output- per joint."""
        return np.broadcast_to(np.array([30, 0, 60, 40, 5, 0, 1, 0]), self.shape + (8,))

    def weight_means(self):
        return np.full(self.shape, 20.0), np.full(self.shape, 20.0)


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
    net = NetworkSpec()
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


def test_cpu_clock_from_cpuinfo_lscpu_or_unknown(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\ncpu MHz\t\t: 2599.998\nprocessor\t: 1\ncpu MHz\t\t: 3100.5\n")
    got = machine.cpu_clock(str(info))
    assert got["mhz"] == 3100.5 and "cpu MHz" in got["source"]
    info.write_text("processor\t: 0\n")
    got = machine.cpu_clock(str(info), lscpu="no-such-lscpu-here")
    assert got["mhz"] is None and str(info) in got["source"]
    fake = tmp_path / "lscpu"
    fake.write_text("#!/bin/sh\necho 'Model name:  X'\necho 'CPU max MHz: 4200.0000'\n")
    fake.chmod(0o755)
    got = machine.cpu_clock(str(tmp_path / "missing"), lscpu=str(fake))
    assert got == {"mhz": 4200.0, "source": "lscpu 'CPU max MHz'"}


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


@pytest.mark.parametrize("module", ["dreach.snn.nest_backend", "nest"])
def test_load_engine_reports_missing_module(monkeypatch, module):
    """An engine module or simulator that cannot be imported raises BackendMissing."""
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(br.BackendMissing, match="nest"):
        br.load_engine("nest")


def test_linear_fit_recovers_slope():
    """The cost slope: exact line in, slope, intercept and R^2 = 1 out."""
    dofs = [1, 4, 16, 64]
    fit = br.fit_line(dofs, [0.002 + 3e-4 * d for d in dofs])
    assert fit["s_per_joint_cycle"] == pytest.approx(3e-4, rel=1e-9)
    assert fit["intercept_s"] == pytest.approx(0.002, rel=1e-9)
    assert fit["r2"] == pytest.approx(1.0, abs=1e-12)


def _row(dof, backend, threads, loop, sec, status="ok", preset="paper"):
    row = br.empty_row(dof, backend, threads, loop, preset)
    row.update(status=status, sec_per_cycle=sec, rtf=0.15 / sec, rtf_best=0.15 / sec)
    return row


def _goals(rows):
    """The goals by their text up to the first ' (' (the two 13-DoF goals by their whole text)."""
    return {g["goal"].split(" (")[0]: g for g in br.summarize(rows)["goals"]}


def test_goals_pass_fail_and_not_measured():
    """Goals from synthetic rows: each threshold on the right side, undecidable ones None."""
    rows = [_row(13, "numba", 1, "snn", 0.00091), _row(13, "nest", 1, "snn", 0.7),
            _row(13, "numba", 1, "snn", 0.00091, preset="dreach"),  # 1.0x at 13 DoF ...
            _row(64, "numba", 1, "snn", 0.004), _row(64, "numba", 1, "snn", 0.0048, preset="dreach"),
            _row(6, "numba", 1, "snn", 0.002), _row(6, "numba", 1, "full", 0.005),
            _row(1024, "numba", 1, "snn", 0.2), _row(1024, "numba", 2, "snn", 0.1),
            _row(2048, "numba", 2, "snn", 0.14)]
    goals = _goals(rows)
    per_jc = goals["paper preset, 13 DoF, 1 thread: ms per joint-cycle"]
    assert per_jc["measured"] == pytest.approx(0.07) and per_jc["passed"] is True
    rtf = goals["paper preset, 13 DoF, 1 thread: real-time factor"]
    assert rtf["measured"] == pytest.approx(0.15 / 0.00091) and rtf["passed"] is True
    dreach = goals["preset dreach against paper, same DoF"]
    assert dreach["measured"] == pytest.approx(1.2) and dreach["passed"] is False  # ... 1.2x at 64
    assert goals["numba / NEST at 13 DoF, 1 thread each"]["measured"] == pytest.approx(0.7 / 0.00091)
    assert goals["numba / NEST at 13 DoF, 1 thread each"]["passed"] is True
    assert goals["largest real-time DoF, 2 threads"]["measured"] == 2048  # rtf 1.07
    assert goals["largest real-time DoF, 2 threads"]["passed"] is True
    assert goals["2 threads against 1 at 1024 DoF"]["measured"] == pytest.approx(2.0)
    assert goals["2 threads against 1 at 1024 DoF"]["passed"] is True
    assert goals["full/snn seconds per cycle at 6 DoF"]["measured"] == pytest.approx(2.5)
    assert goals["full/snn seconds per cycle at 6 DoF"]["passed"] is False
    assert goals["cost linear in DoF: R^2 of the fit"]["passed"] is not None
    only_small = br.summarize([_row(6, "numba", 1, "snn", 0.002)])["goals"]
    assert [g["passed"] for g in only_small] == [None] * len(only_small) and len(only_small) == 9
    nest_full = _row(1, "nest", 1, "full", 0.06)
    nest_full.update(start_over_run=1.12, end_over_run=1.4)
    loop = _goals([nest_full])["NEST closed-loop cycle over nest.Run alone"]
    assert loop["measured"] == pytest.approx(1.4) and loop["passed"] is False


@pytest.mark.parametrize(("rows", "measured", "passed"), [
    ([(512, 0.1)], None, None),  # real time at 512, nothing larger measured: undecided
    ([(512, 0.1), (1024, 0.2)], 512, False),  # 1024 too slow: decided
    ([(512, 0.1), (2048, 0.2, "over_bound")], 512, False)])
def test_largest_realtime_goal_is_decided_only_by_the_rows_that_decide_it(rows, measured, passed):
    rows = [_row(r[0], "numba", 2, "snn", r[1], *r[2:]) for r in rows]
    goal = _goals(rows)["largest real-time DoF, 2 threads"]
    assert (goal["measured"], goal["passed"]) == (measured, passed)


def test_replot_rewrites_the_outputs_from_an_older_file(tmp_path, clock):
    """--replot: an earlier bench.json (here without the newer columns and without a clock)
    gives the same four files again, the work per joint-cycle derived, no CPU cycles guessed."""
    config = br.BenchConfig(dofs=(1, 2, 4), backends=("numba",), threads=(1,), cycles=2, warmup=0)
    result = br.run_bench(config, loader=lambda b: FakeNetworks)
    old = br.jsonable(result)
    for row in old["rows"]:
        for key in ("preset", "poisson_sources", "cpu_mhz", "engine_threads",
                    "random_draws_per_joint_cycle", "cycles_per_neuron_update"):
            row.pop(key)
    del old["summary"]["cpu_clock"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    again = br.load_result(tmp_path / "old.json")
    assert [r["sec_per_cycle"] for r in again["rows"]] == [r["sec_per_cycle"] for r in result["rows"]]
    assert all(r["preset"] == "paper" and r["random_draws_per_joint_cycle"] == 150000
               and math.isnan(r["cycles_per_neuron_update"]) for r in again["rows"])
    assert again["summary"]["series"]["numba/1t/snn"]["fit"] == pytest.approx(
        result["summary"]["series"]["numba/1t/snn"]["fit"])
    paths = br.write_outputs(again, tmp_path / "out")
    assert [p.name for p in paths] == list(br.OUTPUT_FILES)
    assert "not recorded in the replotted file" in (tmp_path / "out" / "bench.md").read_text()


@pytest.mark.parametrize(("text", "match"), [
    ("{", "not a bench-realtime bench.json"), ('{"rows": [], "summary": {}}', "non-empty list"),
    ('{"rows": [{"dof": 1}], "summary": {}}', "row 0: KeyError")])
def test_replot_bad_file_is_one_line(tmp_path, text, match):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(DreachError, match=match):
        br.load_result(path)


def _cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "dreach.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)


def test_real_engines_cli_smoke(tmp_path):
    """numba and NEST, both loops, 1 and 2 DoF, through the CLI: CSV, PNG, JSON last line."""
    pytest.importorskip("nest", reason="NEST is not installed (the dev extra installs it; CI runs these tests)")
    out = tmp_path / "bench"
    proc = _cli("bench-realtime", "--dof", "1,2", "--backend", "numba,nest", "--threads", "1",
                "--cycles", "2", "--warmup", "1", "--loop", "snn,full", "--out", str(out), "--json",
                timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    rows = result["rows"]
    assert [(r["dof"], r["loop"], r["backend"]) for r in rows] == [
        (d, lp, b) for d in (1, 2) for lp in ("snn", "full") for b in ("numba", "nest")]
    assert [r["status"] for r in rows] == ["ok"] * 8, [r["note"] for r in rows]
    for r in rows:
        assert r["n_cycles"] == 2 and r["threads"] == 1 and r["engine_threads"] == 1
        assert r["rtf"] == pytest.approx(0.15 / r["sec_per_cycle"], rel=1e-9)
        assert r["build_s"] > 0 and r["peak_rss_mb"] > 50
        assert r["neuron_updates_per_joint_cycle"] == 163500
    summary = result["summary"]
    assert summary["paper_realtime_dof"] == 13
    assert {x["dof"] for x in summary["speed_ratio"]} == {1, 2}
    with open(out / "bench.csv") as handle:
        table = list(csv.DictReader(handle))
    assert list(table[0]) == br.ROW_FIELDS and len(table) == 8
    assert (out / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "bench.md").read_text()
    assert md.startswith("| DoF | numba/1t/snn s/cycle (rtf) | nest/1t/snn s/cycle (rtf) |")
    assert "| DoF | backend |" in md and "CPU clock" in md
    assert "13 DoF in real time" in proc.stdout and "CPU clock" in proc.stdout


def test_numba_breakdown_and_presets_cli_smoke(tmp_path):
    """The real numba engine with --breakdown and both presets: shares that add up to 1."""
    out = tmp_path / "bench"
    proc = _cli("bench-realtime", "--dof", "1", "--backend", "numba", "--threads", "1",
                "--cycles", "3", "--warmup", "1", "--preset", "paper,dreach", "--breakdown",
                "--out", str(out), "--json", timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads(proc.stdout.strip().splitlines()[-1])["rows"]
    assert [(r["preset"], r["status"]) for r in rows] == [("paper", "ok"), ("dreach", "ok")]
    for r in rows:
        shares = [r[k] for k in ("t_neurons_frac", "t_sources_frac", "t_delivery_frac",
                                 "t_plasticity_frac")]
        assert sum(shares) == pytest.approx(1.0, abs=1e-9) and 0 < shares[0] < 2
    assert "breakdown: neurons" in proc.stdout
    floor = json.loads(proc.stdout.strip().splitlines()[-1])["summary"]["floor"]
    for k in ("neuron_update", "source_draw", "source_hash", "source_compare"):
        assert 0 < floor[f"s_per_{k}"] < 1e-6  # a few cycles at most, never zero
    assert "floor: the kernel's neuron update alone" in proc.stdout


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


@pytest.mark.parametrize(("args", "line"), [
    (("--backend", "numba,brian"), "bench-realtime: --backend: unknown ['brian']; allowed: numba, nest"),
    (("--preset", "paper,fast"), "bench-realtime: --preset: unknown ['fast']; allowed: paper, dreach"),
    (("--dof", "1,1"), "bench-realtime: --dof: a value appears twice in [1, 1]"),
    (("--dof", "1,x"), "bench-realtime: --dof: expected a comma list of int, got '1,x'"),
    (("--replot", "no/such/bench.json"), "no/such/bench.json: --replot: file not found")])
def test_cli_bad_option_is_one_line(tmp_path, args, line):
    proc = _cli("bench-realtime", *args, "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [f"error: {line}"]


def test_replot_refuses_to_write_over_its_source(tmp_path):
    src = tmp_path / "run" / "bench.json"
    src.parent.mkdir()
    src.write_text("{}")
    proc = _cli("bench-realtime", "--replot", str(src), "--out", str(src.parent))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: bench-realtime: --out {src.parent}: holds the replotted file {src}; give another "
        "directory"]
    assert src.read_text() == "{}"


def test_bench_engine_names_its_replacement():
    proc = _cli("bench-engine", "--dofs", "1,6")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: bench-engine: folded into bench-realtime; use `dreach bench-realtime --backend "
        "numba --breakdown` (options: docs/benchmarks.md)"]


def test_outputs_cite_only_the_run_and_the_paper(clock, tmp_path):
    """The summary, bench.md and the plot's legend name the run's series and the paper, no
    figure from elsewhere."""
    config = br.BenchConfig(dofs=(1, 2, 4), backends=("numba",), threads=(1,), cycles=2, warmup=0)
    result = br.run_bench(config, loader=lambda b: FakeNetworks)
    text = br.format_summary(result["summary"]) + br.markdown_table(result)
    assert "baseline" not in text.lower() and ".md" not in text.replace("docs/benchmarks.md", "")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seen = []
    real_savefig = plt.Figure.savefig

    def spy(fig, *args, **kwargs):
        seen.extend(t.get_text() for t in fig.axes[0].get_legend().get_texts())
        return real_savefig(fig, *args, **kwargs)

    plt.Figure.savefig = spy
    try:
        report.plot_rtf(result["rows"], tmp_path / "p.png")
    finally:
        plt.Figure.savefig = real_savefig
    assert seen == ["numba/1t/snn"]
