"""Plots a user can read: legends beside the panels, never over the data; bars that say their
share and count; one colour per controller in rl-compare's plot."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_hex

from dreach.runs import plots


@pytest.fixture
def kept(monkeypatch):
    """The figures the plots would save, kept open for inspection."""
    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figs.append(fig))
    yield figs
    for fig in figs:
        plots._pyplot().close(fig)


def _steps(n: int = 60) -> pd.DataFrame:
    t = np.arange(n)
    return pd.DataFrame({
        "phase": ["train1"] * (n // 2) + ["test"] * (n - n // 2),
        "reward": ["towards"] * (n // 2) + ["none"] * (n - n // 2),
        "angle_deg": np.sin(t / 5) * 90, "target_deg": np.full(n, 45.0), "dist_deg": np.abs(np.cos(t)),
        "dopamine": np.linspace(0, 0.3, n), "w_smaller_up": t * 10.0, "w_smaller_down": 1000 - t * 10.0,
        "w_greater_up": np.full(n, 500.0), "w_greater_down": np.full(n, 20.0)})


def test_fig9_legends_stand_outside_every_panel(kept):
    plots.plot_fig9(_steps(), "unused.png")
    (fig,) = kept
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    panels = [ax for ax in fig.axes if ax.get_legend() is not None]
    assert len(panels) == 3
    for ax in panels:
        box, legend = ax.get_window_extent(renderer), ax.get_legend().get_window_extent(renderer)
        assert legend.x0 >= box.x1, (ax.get_ylabel(), legend, box)
    twin = [ax for ax in fig.axes if ax.get_ylabel().startswith("dopamine")]
    assert twin and twin[0].get_ylabel() == "dopamine trace n (1/ms)"
    # the bottom legend clears the twin axis's tick labels and label too
    assert panels[2].get_legend().get_window_extent(renderer).x0 >= twin[0].get_tightbbox(renderer).x1


def test_reached_bars_say_share_and_count_and_colour_by_controller(kept, tmp_path):
    class Spec:  # what plot_run reads of a spec
        name = "mine $x$"

        class runs:  # noqa: N801
            seeds = [0]
    targets = pd.DataFrame({"controller": ["snn"] * 4 + ["ik"] * 2, "phase": ["train1", "test", "test", "test",
                                                                         "test", "test"],
                            "reached": [1, 1, 0, 1, 1, 1]})
    plots.plot_run(tmp_path, targets, pd.DataFrame(), Spec)
    (fig,) = kept
    ax = fig.axes[0]
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["100 % of 1", "67 % of 3", "100 % of 2"]
    colours = [to_hex(p.get_facecolor()) for p in ax.patches]
    assert colours[0] == colours[1] != colours[2]


def test_comparison_colours_one_per_controller(tmp_path, monkeypatch):
    plt = plots._pyplot()
    closed = []
    monkeypatch.setattr(plt, "close", closed.append)  # keep the figure to read it
    rows = [dict(controller=c, dof=d, env_steps=e, env_steps_sd=0.0, reached_pct=50.0, reached_pct_sd=1.0,
                 ee_pos_median_mm=10.0, ee_pos_median_mm_sd=1.0)
            for c in ("snn", "sac", "ppo") for d in (1, 3) for e in (100, 1000)]
    plots.plot_comparison(pd.DataFrame(rows), tmp_path / "c.png")
    (fig,) = closed
    handles, labels = fig.axes[0].get_legend_handles_labels()  # errorbar containers
    by_label = {label: to_hex(h.lines[0].get_color()) for h, label in zip(handles, labels)}
    monkeypatch.undo()
    plt.close(fig)
    assert set(by_label) == {f"{c} {d} DoF" for c in ("snn", "sac", "ppo") for d in (1, 3)}
    for c in ("snn", "sac", "ppo"):
        assert by_label[f"{c} 1 DoF"] == by_label[f"{c} 3 DoF"]
    assert len({by_label[f"{c} 1 DoF"] for c in ("snn", "sac", "ppo")}) == 3


def test_adaptation_plot_tells_the_agents_apart():
    """Each agent kind its own colour, frozen dashed and online solid, the network's and the IK
    controller's styles kept (they were all grey once)."""
    from dreach.runs.plots import ADAPT_STYLE, adapt_style

    kinds = ["sac_her", "ppo"]
    styles = {c: adapt_style(c, kinds) for c in ("sac_her_frozen", "sac_her_online", "ppo_frozen",
                                                 "ppo_online")}
    assert styles["sac_her_frozen"][0] == styles["sac_her_online"][0] != styles["ppo_online"][0]
    assert [styles[c][1] for c in styles] == ["--", "-", "--", "-"]
    assert len({s[2] for s in styles.values()}) == 4
    assert "grey" not in {s[0] for s in styles.values()}
    assert adapt_style("snn", kinds) == ADAPT_STYLE["snn"]
