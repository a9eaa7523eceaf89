"""``dreach bench-realtime``: interleaved order, row fields and their arithmetic, missing and
over-bound paths (fake engine), and a real smoke run of both backends through the CLI."""

import csv
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from dreach import bench_realtime as br
from dreach.spec import NetworkSpec

ROOT = Path(__file__).resolve().parents[1]


class _Result(NamedTuple):
    s_up: np.ndarray
    s_down: np.ndarray
    delta_deg: np.ndarray
    sign: np.ndarray
    dopamine: np.ndarray


class FakeNetworks:
    """The engine API (constructor, step, population_counts, weight_means) with fixed spike
    counts per joint and cycle: 30 smaller, 60 up, 40 down, 5 reward_up, 1 output+."""

    built: list = []

    def __init__(self, net, n_batch, n_joints, seeds):
        self.net, self.shape = net, (n_batch, n_joints)
        self.calls = 0
        FakeNetworks.built.append(n_joints)

    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic):
        assert np.shape(angle_deg) == self.shape and np.shape(plastic) == (self.shape[0],)
        self.calls += 1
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


def test_interleaved_order_fields_and_missing_backend():
    """Backends alternate within each DoF; the absent one gives 'missing' rows, not none."""
    config = br.BenchConfig(dofs=(1, 2), backends=("numba", "nest"), threads=(1,),
                            loops=("snn", "full"), cycles=3, warmup=1)
    result = br.run_bench(config, loader=_loader_nest_missing)
    rows = result["rows"]
    keys = [(r["dof"], r["loop"], r["backend"]) for r in rows]
    assert keys == [(1, "snn", "numba"), (1, "snn", "nest"), (1, "full", "numba"),
                    (1, "full", "nest"), (2, "snn", "numba"), (2, "snn", "nest"),
                    (2, "full", "numba"), (2, "full", "nest")]
    assert [r["order"] for r in rows] == list(range(8))
    assert all(set(br.ROW_FIELDS) <= set(r) for r in rows)
    assert [r["status"] for r in rows] == ["ok", "missing"] * 4
    assert all("simulated absence" in r["note"] for r in rows if r["backend"] == "nest")
    net = NetworkSpec()
    for r in rows[::2]:
        assert r["n_cycles"] == 3
        assert r["neurons"] == 109 * r["dof"] and r["plastic_synapses"] == 1600 * r["dof"]
        assert r["rtf"] == pytest.approx(0.15 / r["sec_per_cycle"], rel=1e-12)
        assert r["p10_s"] <= r["sec_per_cycle"] <= r["p90_s"]
        assert r["neuron_updates_per_s"] == pytest.approx(
            r["neurons"] * net.substeps_per_step / r["sec_per_cycle"], rel=1e-12)
        # per joint: 30 sensory spikes x 40 plastic synapses out, 100 action spikes x 40 in
        assert r["spikes_per_cycle"] == 136 * r["dof"]
        assert (r["sensory_spikes"], r["action_spikes"], r["reward_spikes"]) == (
            30 * r["dof"], 100 * r["dof"], 5 * r["dof"])
        assert r["synapse_events_per_s"] == pytest.approx(
            (30 * 40 + 100 * 40) * r["dof"] / r["sec_per_cycle"], rel=1e-12)
        assert r["peak_rss_mb"] > 10
        if r["loop"] == "full":  # the whole cycle contains the network call
            assert r["sec_per_cycle"] > r["snn_sec_per_cycle"]
    series = result["summary"]["series"]
    assert series["nest/1t/snn"]["largest_realtime_dof"] is None
    assert series["numba/1t/snn"]["status"] == ["ok"]


@pytest.mark.parametrize(("warmup", "loop", "kind"),
                         [(2, "snn", "warm-up cycle 1"), (0, "full", "the first timed cycle")])
def test_over_bound_stops_after_first_cycle_and_skips_larger_dof(warmup, loop, kind):
    """A tiny bound: the first cycle stops the row, larger DoF of that series are not built."""
    FakeNetworks.built = []
    config = br.BenchConfig(dofs=(1, 2, 4), backends=("numba",), threads=(1,), loops=(loop,),
                            cycles=5, warmup=warmup, max_cycle_s=1e-12)
    rows = br.run_bench(config, loader=lambda b: FakeNetworks)["rows"]
    assert [r["status"] for r in rows] == ["over_bound"] * 3
    # warm-up cycles stop only beyond 10 x the bound; 1e-11 s is far beyond it too
    assert rows[0]["n_cycles"] == 1 and f"stopped at {kind}:" in rows[0]["note"]
    assert rows[0]["rtf"] == pytest.approx(0.15 / rows[0]["sec_per_cycle"])
    assert all(np.isnan(r["sec_per_cycle"]) and "not run" in r["note"] for r in rows[1:])
    assert FakeNetworks.built == [1, 1]  # the 1-DoF warm-up build, then only the 1-DoF row


class SlowCyclesNetworks(FakeNetworks):
    """Sleeps 0.1 s in the cycles listed in ``slow`` (counted per build, from 0)."""

    slow: tuple = ()

    def step(self, *args):
        if self.shape[1] > 1 and self.calls in self.slow:
            time.sleep(0.1)
        return super().step(*args)


@pytest.mark.parametrize(("slow", "status", "where"), [
    ((2,), "ok", ""), ((0, 2), "ok", ""), ((1, 2), "over_bound", "the first timed cycle"),
    ((0, 1), "over_bound", "warm-up cycle 2")])
def test_one_slow_cycle_does_not_stop_a_row(slow, status, where):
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
    last = {"dof": 10, "build_s": 1.0, "sec_per_cycle": 1.0, "rss_added_mb": 1.0}
    assert br._predicted_over(last, 100, config) is None  # 10 s build, 10 s cycle
    assert "predicted build 200 s" in br._predicted_over({**last, "build_s": 20.0}, 100, config)
    assert "predicted cycle 30 s" in br._predicted_over(last, 300, config)
    assert "predicted memory" in br._predicted_over({**last, "rss_added_mb": 1e8}, 20, config)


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
    fit = br._fit(dofs, [0.002 + 3e-4 * d for d in dofs])
    assert fit["s_per_joint_cycle"] == pytest.approx(3e-4, rel=1e-9)
    assert fit["intercept_s"] == pytest.approx(0.002, rel=1e-9)
    assert fit["r2"] == pytest.approx(1.0, abs=1e-12)


def test_real_engines_cli_smoke(tmp_path):
    """numba and NEST, both loops, 1 and 2 DoF, through the CLI: CSV, PNG, JSON last line."""
    pytest.importorskip("nest", reason="NEST is not installed (the dev extra installs it; CI runs these tests)")
    out = tmp_path / "bench"
    proc = subprocess.run(
        [sys.executable, "-m", "dreach.cli", "bench-realtime", "--dof", "1,2", "--backend",
         "numba,nest", "--threads", "1", "--cycles", "2", "--warmup", "1", "--loop", "snn,full",
         "--out", str(out), "--json"],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    rows = result["rows"]
    assert [(r["dof"], r["loop"], r["backend"]) for r in rows] == [
        (d, lp, b) for d in (1, 2) for lp in ("snn", "full") for b in ("numba", "nest")]
    assert [r["status"] for r in rows] == ["ok"] * 8, [r["note"] for r in rows]
    for r in rows:
        assert r["n_cycles"] == 2 and r["threads"] == 1
        assert r["rtf"] == pytest.approx(0.15 / r["sec_per_cycle"], rel=1e-9)
        assert r["build_s"] > 0 and r["peak_rss_mb"] > 50
    summary = result["summary"]
    assert summary["paper_realtime_dof"] == 13
    assert {x["dof"] for x in summary["speed_ratio"]} == {1, 2}
    with open(out / "bench.csv") as handle:
        table = list(csv.DictReader(handle))
    assert list(table[0]) == br.ROW_FIELDS and len(table) == 8
    assert (out / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "bench.md").read_text()
    assert md.startswith("| DoF | numba/1t/snn s/cycle (rtf) | nest/1t/snn s/cycle (rtf) |")
    assert "| DoF | backend |" in md
    assert "13 DoF in real time" in proc.stdout


def test_cli_bad_option_is_one_line():
    proc = subprocess.run(
        [sys.executable, "-m", "dreach.cli", "bench-realtime", "--backend", "numba,brian"],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: bench-realtime: --backend: unknown ['brian']; allowed: numba, nest"]


def _row(dof, backend, threads, loop, sec, status="ok"):
    row = br._empty_row(dof, backend, threads, loop)
    row.update(status=status, sec_per_cycle=sec, rtf=0.15 / sec)
    return row


def test_goals_pass_fail_and_not_measured():
    """Goals from synthetic rows: each threshold on the right side, undecidable ones None."""
    rows = [_row(13, "numba", 1, "snn", 0.001), _row(13, "nest", 1, "snn", 0.05),
            _row(6, "numba", 1, "snn", 0.002), _row(6, "numba", 1, "full", 0.005),
            _row(1024, "numba", 2, "snn", 0.1), _row(2048, "numba", 2, "snn", 0.2)]
    goals = {g["goal"].split(":")[0].split(",")[0]: g for g in br.summarize(rows)["goals"]}
    assert goals["numba snn"]["measured"] == pytest.approx(150.0)
    assert goals["numba snn"]["passed"] is True
    assert goals["largest real-time DoF"]["measured"] == 1024  # 2048 runs at rtf 0.75
    assert goals["largest real-time DoF"]["passed"] is True
    assert goals["NEST/numba seconds per cycle at 13 DoF"]["measured"] == pytest.approx(50.0)
    assert goals["NEST/numba seconds per cycle at 13 DoF"]["passed"] is False
    assert goals["full/snn seconds per cycle at 6 DoF"]["measured"] == pytest.approx(2.5)
    assert goals["full/snn seconds per cycle at 6 DoF"]["passed"] is False
    only_small = br.summarize([_row(6, "numba", 1, "snn", 0.002)])["goals"]
    assert [g["passed"] for g in only_small] == [None] * 5
