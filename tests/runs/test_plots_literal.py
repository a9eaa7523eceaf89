"""User text in plots is literal (a spec name holding matplotlib mathtext is drawn as typed), and a
plot never fails a run's data."""

from __future__ import annotations

import json

import pandas as pd
from tiny import tiny_spec

import dreach as dr
from dreach.runs import experiment, plots

NAME = r"run $\frac{1$ of $x^2$"  # an unbalanced mathtext: a ParseSyntaxException if parsed


def test_a_spec_name_with_mathtext_is_drawn_literally_and_the_run_completes(tmp_path, monkeypatch):
    titles = []
    orig = plots._save

    def keep(fig, path):
        for ax in fig.axes:
            if ax.get_title():
                titles.append((ax.title.get_text(), ax.title.get_parse_math()))
        orig(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    spec = dr.load_spec(tiny_spec(seeds=[5], name=NAME, output={"plots": True}))
    res = dr.run(spec, tmp_path / "out")
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["status"] == "complete" and "plots" not in manifest
    assert (tmp_path / "out" / "reached.png").stat().st_size > 1000
    assert (f"{NAME}: reached share per phase", False) in titles
    assert len(res.targets) == len(pd.read_csv(tmp_path / "out" / "targets.csv"))


def test_a_plot_that_fails_leaves_the_data_and_says_so_in_the_manifest(tmp_path, monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("the renderer broke\nsecond line")

    monkeypatch.setattr(experiment, "plot_run", broken)  # the name the run calls
    spec = dr.load_spec(tiny_spec(seeds=[5], output={"plots": True}))
    res = dr.run(spec, tmp_path / "out")
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["status"] == "complete"
    assert manifest["plots"] == "not drawn (RuntimeError: 'the renderer broke')"
    assert not res.interrupted and not (tmp_path / "out" / ".resume").exists()
    assert len(pd.read_csv(tmp_path / "out" / "targets.csv")) == len(res.targets) > 0
