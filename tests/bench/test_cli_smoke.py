"""``dreach bench-realtime`` through the CLI on the real engines (numba and NEST)."""

from __future__ import annotations

import csv
import json

import pytest

import dreach.bench as br

from .fakes import run_cli


def test_real_engines_cli_smoke(tmp_path):
    """numba and NEST, both loops, 1 and 2 DoF, through the CLI: CSV, PNG, JSON last line."""
    pytest.importorskip("nest", reason="NEST is not installed (the dev extra installs it; CI runs these tests)")
    out = tmp_path / "bench"
    proc = run_cli("bench-realtime", "--dof", "1,2", "--backend", "numba,nest", "--threads", "1",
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
    proc = run_cli("bench-realtime", "--dof", "1", "--backend", "numba", "--threads", "1",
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
