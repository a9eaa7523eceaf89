"""PNG plots of a run (paper Fig. 9 panels) and of a sweep (Fig. 8). Files are written atomically."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .io import atomic_open  # noqa: E402


def _save(fig, path: Path) -> None:
    try:
        with atomic_open(path, "wb") as handle:
            fig.savefig(handle, dpi=110, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)


def plot_run(out_dir: Path, targets: pd.DataFrame, steps: pd.DataFrame, spec) -> list[Path]:
    """Reached share per phase; for the SNN's first seed and joint, the Fig. 9 panels."""
    written = []
    fig, ax = plt.subplots(figsize=(7, 3.2))
    summary = targets.groupby(["controller", "phase"], sort=False)["reached"].mean() * 100
    labels = [f"{c}\n{p}" for c, p in summary.index]
    ax.bar(range(len(summary)), summary.to_numpy(), color="tab:blue")
    ax.set_xticks(range(len(summary)), labels, fontsize=8)
    ax.set_ylabel("targets reached (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"{spec.name}: reached share per phase")
    path = Path(out_dir) / "reached.png"
    _save(fig, path)
    written.append(path)
    if not steps.empty:
        snn = steps[(steps["controller"] == "snn") & (steps["seed"] == spec.runs.seeds[0])
                    & (steps["joint"] == 0)]
        if not snn.empty:
            path = Path(out_dir) / "fig9_joint0.png"
            plot_fig9(snn, path)
            written.append(path)
    return written


def plot_fig9(rows: pd.DataFrame, path: Path) -> None:
    """Fig. 9 for one joint: (a) angle, target and weights; (b) distance and dopamine, by phase."""
    t = np.arange(len(rows))
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    axes[0].plot(t, rows["angle_deg"], lw=0.8, label="joint angle")
    axes[0].plot(t, rows["target_deg"], lw=0.8, ls="--", label="target")
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(t, rows["w_mean_up"], lw=0.8, label="mean weight onto up")
    axes[1].plot(t, rows["w_mean_down"], lw=0.8, label="mean weight onto down")
    axes[1].set_ylabel("weight (pA)")
    axes[1].legend(loc="upper right", fontsize=8)
    axes[2].plot(t, rows["dist_deg"], lw=0.8, color="k", label="distance to target")
    axes[2].set_ylabel("distance (deg)")
    ax2 = axes[2].twinx()
    ax2.fill_between(t, 0, rows["dopamine"], color="tab:red", alpha=0.4, step="mid",
                     label="dopamine")
    ax2.set_ylabel("dopamine n (1/ms)")
    axes[2].set_xlabel("control step (150 ms)")
    phases = rows["phase"].to_numpy()
    edges = [0] + [i for i in range(1, len(phases)) if phases[i] != phases[i - 1]] + [len(phases)]
    for ax in axes:
        for a in edges[:-1]:
            ax.axvline(a, color="grey", lw=0.6)
    for a, b in zip(edges[:-1], edges[1:]):
        axes[0].text((a + b) / 2, 1.02, f"{phases[a]} ({rows['reward'].iloc[a]})",
                     transform=axes[0].get_xaxis_transform(), ha="center", fontsize=8)
    fig.suptitle("Learning and unlearning by reward function (paper Fig. 9)", y=1.0)
    _save(fig, path)


def plot_fig8(table: pd.DataFrame, out_dir: Path) -> list[Path]:
    """Fig. 8: (a) mean distance with sigma and (b) mean steps to reach, per DoF, by learned targets."""
    written = []
    snn = table[table["controller"] == "snn"]
    for column, err, ylabel, name in (
        ("mean_dist_deg", "sigma_deg", "mean distance to target (deg)", "fig8a_distance.png"),
        ("steps_to_reach", "steps_sd", "mean steps to reach (150 ms)", "fig8b_time.png"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4))
        for dof, rows in snn.groupby("dof"):
            rows = rows.sort_values("train_targets")
            ax.errorbar(rows["train_targets"], rows[column], yerr=rows.get(err), capsize=3,
                        marker="o", ms=3, lw=1, label=f"{dof} DoF")
        ax.set_xlabel("initially learned targets")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8, ncol=2)
        path = Path(out_dir) / name
        _save(fig, path)
        written.append(path)
    return written
