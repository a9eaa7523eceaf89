"""``dreach.bench.report``: ``--replot``, bench.md and the plot's legend."""

from __future__ import annotations

import json
import math

import pytest

import dreach.bench as br
from dreach.bench import report
from dreach.exceptions import DreachError

from .fakes import FakeNetworks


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
    ("{", "bad.json: damaged JSON"), ('{"rows": [], "summary": {}}', "non-empty list"),
    ('{"rows": [{"dof": 1}], "summary": {}}', "row 0: KeyError")])
def test_replot_bad_file_is_one_line(tmp_path, text, match):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(DreachError, match=match):
        br.load_result(path)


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


@pytest.mark.parametrize("key", ["floor", "policy_call"])
@pytest.mark.parametrize("value", [{"joints": 7}, [1, 2], "fast", {"s_per_neuron_update": "x"}])
def test_replot_damaged_floor_or_policy_call_is_one_line(tmp_path, clock, key, value):
    """A replotted file whose summary.floor or summary.policy_call is not what bench-realtime
    writes: one DreachError naming the file and the field, no traceback."""
    config = br.BenchConfig(dofs=(1, 2), backends=("numba",), threads=(1,), cycles=2, warmup=0)
    old = br.jsonable(br.run_bench(config, loader=lambda b: FakeNetworks))
    old["summary"][key] = value
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    with pytest.raises(DreachError, match=rf"old.json: --replot: summary.{key}: "):
        br.load_result(path)
