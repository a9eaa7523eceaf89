"""Every plot dreach draws, as PNG written atomically: a run (paper Fig. 9 panels), a sweep
(Fig. 8), bench-realtime (the real-time factor, cf. Fig. 10) and rl-compare (reached share and
EE error against environment steps). The callers compute the numbers; this module only draws."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..files.io import atomic_open


def _pyplot():
    """matplotlib's pyplot on the Agg backend, loaded by the first plot (about 0.3 s that a run
    without plots, the API and a sweep's workers do not pay)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    plt = _pyplot()
    try:
        with atomic_open(path, "wb") as handle:
            fig.savefig(handle, dpi=110, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)


def plot_run(out_dir: Path, targets: pd.DataFrame, steps: pd.DataFrame, spec) -> list[Path]:
    """Reached share per phase; for the SNN's first seed and joint, the Fig. 9 panels."""
    plt = _pyplot()
    written = []
    fig, ax = plt.subplots(figsize=(7, 3.2))
    grouped = targets.groupby(["controller", "phase"], sort=False)["reached"]
    summary, counts = grouped.mean() * 100, grouped.size()
    labels = [f"{c}\n{p}" for c, p in summary.index]
    controllers = list(dict.fromkeys(c for c, _ in summary.index))
    colours = dict(zip(controllers, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    bars = ax.bar(range(len(summary)), summary.to_numpy(),
                  color=[colours[c] for c, _ in summary.index])
    # each bar says its share and of how many targets (equal bars are no longer a guess)
    ax.bar_label(bars, [f"{v:.0f} % of {n}" for v, n in zip(summary.to_numpy(), counts.to_numpy())],
                 fontsize=8, padding=2)
    ax.set_xticks(range(len(summary)), labels, fontsize=8, parse_math=False)  # user text: literal
    ax.set_xlabel("controller and phase")
    ax.set_ylabel("targets reached (%)")
    ax.set_ylim(0, 115)
    ax.set_title(f"{spec.name}: reached share per phase", parse_math=False)  # a $ stays a $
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


PATHWAYS = (("w_smaller_up", "smaller -> up"), ("w_smaller_down", "smaller -> down"),
            ("w_greater_up", "greater -> up"), ("w_greater_down", "greater -> down"))


def plot_fig9(rows: pd.DataFrame, path: Path) -> list[tuple[float, float, float, float]]:
    """Fig. 9 for one joint: (a) angle and target; (b) the mean weight of each of the four
    sensory -> action pathways; (c) distance and dopamine; phases marked and labelled.

    Returns the phase labels' extents (x0, y0, x1, y1 in pixels), which do not overlap: a label
    that would touch the one before it on its row moves up a row.
    """
    plt = _pyplot()
    t = np.arange(len(rows))
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    axes[0].plot(t, rows["angle_deg"], lw=0.8, label="joint angle")
    axes[0].plot(t, rows["target_deg"], lw=0.8, ls="--", label="target")
    axes[0].set_ylabel("angle (deg)")
    outside = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 8, "borderaxespad": 0.0}
    axes[0].legend(**outside)  # beside the panel, never over the data
    if all(col in rows for col, _ in PATHWAYS):
        for (col, label), colour in zip(PATHWAYS, ("tab:blue", "tab:cyan", "tab:red", "tab:orange")):
            axes[1].plot(t, rows[col], lw=0.9, color=colour, label=label)
        axes[1].set_ylabel("mean weight (pA)")
    else:  # a steps.csv written before the pathway columns existed
        axes[1].plot(t, rows["w_mean_up"], lw=0.8, label="mean weight onto up")
        axes[1].plot(t, rows["w_mean_down"], lw=0.8, label="mean weight onto down")
        axes[1].set_ylabel("weight (pA)")
    axes[1].legend(**outside)
    axes[2].plot(t, rows["dist_deg"], lw=0.8, color="k", label="distance to target")
    axes[2].set_ylabel("distance (deg)")
    ax2 = axes[2].twinx()
    ax2.fill_between(t, 0, rows["dopamine"], color="tab:red", alpha=0.4, step="mid",
                     label="dopamine")
    # the volume transmitter's trace n (NEST's stdp_dopamine_synapse), the cycle's mean summed over
    # the two reward pathways; not the reward level in [0, 1] that drives the reward populations
    ax2.set_ylabel("dopamine trace n (1/ms)")
    lines = axes[2].get_legend_handles_labels()
    twin = ax2.get_legend_handles_labels()
    # past the twin axis's ticks and label
    axes[2].legend(lines[0] + twin[0], lines[1] + twin[1], **{**outside, "bbox_to_anchor": (1.1, 1.0)})
    axes[2].set_xlabel("control step (150 ms)")
    phases = rows["phase"].to_numpy()
    edges = [0] + [i for i in range(1, len(phases)) if phases[i] != phases[i - 1]] + [len(phases)]
    for ax in axes:
        for a in edges[:-1]:
            ax.axvline(a, color="grey", lw=0.6)
    labels = [(a, b, f"{phases[a]} ({rows['reward'].iloc[a]})") for a, b in zip(edges[:-1], edges[1:])]
    extents = _phase_labels(fig, axes[0], labels)
    rows_used = round((max(e[1] for e in extents) - min(e[1] for e in extents)) / fig.dpi / 0.3)
    fig.suptitle("Learning and unlearning by reward function (paper Fig. 9)", y=1.0 + 0.025 * rows_used)
    _save(fig, path)
    return extents


def _phase_labels(fig, ax, labels: list[tuple[int, int, str]]) -> list[tuple[float, float, float, float]]:
    """Write each phase's label centred over its span, on the lowest row where it touches no
    other label; returns their extents in pixels."""
    renderer = fig.canvas.get_renderer()
    placed: list[tuple[int, float, float]] = []  # (row, x0, x1)
    extents = []
    for a, b, text in labels:
        row = 0
        while True:
            label = ax.text((a + b) / 2, 1.02 + 0.11 * row, text, transform=ax.get_xaxis_transform(),
                            ha="center", va="bottom", fontsize=8, parse_math=False)
            box = label.get_window_extent(renderer)
            if all(r != row or box.x0 > x1 + 2 or box.x1 < x0 - 2 for r, x0, x1 in placed):
                break
            label.remove()
            row += 1
        placed.append((row, box.x0, box.x1))
        extents.append((box.x0, box.y0, box.x1, box.y1))
    return extents


def plot_fig8(table: pd.DataFrame, out_dir: Path) -> list[Path]:
    """Fig. 8: (a) mean distance with sigma and (b) mean steps to reach, per DoF, by learned targets."""
    plt = _pyplot()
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


ADAPT_STYLE = {"snn": ("tab:blue", "-", "SNN, learning online"),
               "snn_frozen": ("tab:purple", "--", "SNN, frozen from the first change"),
               "ik": ("tab:green", ":", "IK controller, nominal model")}


AGENT_COLOURS = ("tab:red", "tab:brown", "tab:olive", "tab:cyan", "tab:pink", "tab:gray")


def adapt_style(controller: str, agent_kinds: list[str]) -> tuple[str, str, str]:
    """(colour, line style, label) of a controller in the adaptation plot: the network's and the
    IK controller's fixed, an RL agent's (``{kind}_frozen`` dashed, ``{kind}_online`` solid) a
    colour per kind in ``agent_kinds`` order."""
    if controller in ADAPT_STYLE:
        return ADAPT_STYLE[controller]
    kind, _, mode = controller.rpartition("_")
    if mode in ("frozen", "online") and kind in agent_kinds:
        colour = AGENT_COLOURS[agent_kinds.index(kind) % len(AGENT_COLOURS)]
        return (colour, "--" if mode == "frozen" else "-",
                f"{kind}, {'frozen' if mode == 'frozen' else 'learning online from the first change'}")
    return "grey", "-", controller


EE_FLOOR_MM = 0.5  # the adaptation plot's lowest EE error


def plot_adaptation(targets: pd.DataFrame, path: Path, phases: list[str], window: int = 10) -> None:
    """A perturbed schedule target by target: (a) share reached over a trailing window of
    ``window`` targets, (b) the EE position error (median over seeds, log scale), one line per
    controller; the phases that change the arm shaded and labelled with their change."""
    plt = _pyplot()
    rows = targets[targets["phase"].isin(phases)]
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    kinds = list(dict.fromkeys(c.rpartition("_")[0] for c in rows["controller"].unique()
                               if c not in ADAPT_STYLE and c.endswith(("_frozen", "_online"))))
    for controller, group in rows.groupby("controller", sort=False):
        colour, ls, label = adapt_style(str(controller), kinds)
        shares, errors = [], []
        for _, run in group.groupby("seed"):
            order = np.argsort([phases.index(p) for p in run["phase"]], kind="stable")
            run = run.iloc[order]
            shares.append(run["reached"].rolling(window, min_periods=1).mean().to_numpy())
            errors.append(run["ee_pos_err_mm"].to_numpy())
        n = min(len(s) for s in shares)
        x = np.arange(1, n + 1)
        axes[0].plot(x, 100 * np.mean([s[:n] for s in shares], axis=0), color=colour, ls=ls,
                     lw=1.2, label=label)
        # the IK controller's errors are the dataset's rounding (~1e-4 mm): drawn at the floor
        ee = np.maximum(np.median([e[:n] for e in errors], axis=0), EE_FLOOR_MM)
        axes[1].plot(x, ee, color=colour, ls=ls, lw=0.9)
    first = rows[(rows["controller"] == rows["controller"].iloc[0])
                 & (rows["seed"] == rows["seed"].iloc[0])]
    first = first.iloc[np.argsort([phases.index(p) for p in first["phase"]], kind="stable")]
    start = 0
    for phase in phases:
        part = first[first["phase"] == phase]
        if part.empty:
            continue
        kind = str(part["perturb_kind"].iloc[0])
        end = start + len(part)
        if kind != "none":
            for ax in axes:
                ax.axvspan(start + 0.5, end + 0.5, color="tab:orange", alpha=0.15, lw=0)
            axes[0].text((start + end) / 2 + 0.5, 103, phase, ha="center", va="bottom", fontsize=7,
                         parse_math=False)  # a phase name is user text
        start = end
    axes[0].set_ylabel(f"reached, last {window} targets (%)")
    axes[0].set_ylim(-3, 112)
    if kinds:  # agents beside the network: the legend beside the panel, clear of the curves
        axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    else:
        axes[0].legend(loc="lower center", fontsize=8)
    axes[1].set_yscale("log")
    axes[1].set_ylabel(f"EE position error (mm, floor {EE_FLOOR_MM:g})")
    axes[1].set_xlabel("target of the schedule (shaded: the arm changed)")
    fig.suptitle("The arm changes: reach and end-effector error across each change", y=0.995)
    _save(fig, path)


def plot_realtime_factor(series: dict[str, tuple[list[tuple[int, float, str]], list[str]]],
                         dofs: list[int], paper_dof: int, path: Path) -> None:
    """bench-realtime's plot: the real-time factor against DoF, log-log, one line per series
    (``{name: ((dof, rtf, status) points, statuses when none)}``), rtf = 1 and the paper's DoF
    marked; x: a series stopped over its bound."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for i, (name, (mine, status)) in enumerate(series.items()):
        if not mine:  # nothing measured: say why in the legend
            ax.plot([], [], " ", label=f"{name}: {', '.join(status)} (no figure)")
            continue
        color = f"C{i}"
        style = "-" if name.startswith("numba") else "--"
        ok = [p for p in mine if p[2] == "ok"]
        ax.plot([p[0] for p in mine], [p[1] for p in mine], style, color=color, label=name)
        ax.plot([p[0] for p in ok], [p[1] for p in ok], "o", color=color, ms=4)
        over = [p for p in mine if p[2] == "over_bound"]
        ax.plot([p[0] for p in over], [p[1] for p in over], "x", color=color, ms=7)
    ax.axhline(1.0, color="k", lw=1)
    ax.text(0.99, 1.08, "real time (rtf = 1)", fontsize=8, ha="right",
            transform=ax.get_yaxis_transform())
    ax.axvline(paper_dof, color="r", lw=0.8, ls="-.")
    ax.text(paper_dof * 1.05, 0.02, "paper: 13 DoF", color="r", fontsize=8,
            transform=ax.get_xaxis_transform())
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xticks(dofs, [str(d) for d in dofs], fontsize=7)
    ax.set_xlabel("degrees of freedom (one network per joint)")
    ax.set_ylabel("real-time factor (150 ms / wall s per cycle)")
    ax.set_title("Real-time factor against DoF (cf. paper Fig. 10); x: stopped over the bound")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    try:  # the encoder's error leaves the old file; the new one gets open()'s mode, not 0600
        with atomic_open(path, "wb") as handle:
            fig.savefig(handle, dpi=110, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)


def plot_comparison(table: pd.DataFrame, path: Path) -> None:
    """rl-compare's plot: the reached share and EE error median against environment steps, per controller and DoF."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    # a colour per controller (its legend entry), a marker per DoF; a labelled variant of a
    # controller ("snn graded") is dashed
    dofs = sorted(table["dof"].unique())
    markers = dict(zip(dofs, "os^dvP*X"))
    names = sorted(table.loc[table["controller"] != "ik", "controller"].unique())
    colors = dict(zip(names, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 3))

    def style(name: str, dof: int) -> str:
        return markers.get(dof, "x") + ("--" if " " in name else "-")
    for (name, dof), grp in table[table["controller"] != "ik"].groupby(["controller", "dof"]):
        grp = grp.sort_values("env_steps")
        x = grp["env_steps"].clip(lower=1)
        for ax, col in zip(axes, ("reached_pct", "ee_pos_median_mm")):  # mean ± SD over seeds
            ax.errorbar(x, grp[col], yerr=grp[f"{col}_sd"].fillna(0.0), xerr=grp["env_steps_sd"].fillna(0.0),
                        fmt=style(name, dof), color=colors[name], capsize=2, elinewidth=0.8,
                        label=f"{name} {dof} DoF")
    for _, r in table[table["controller"] == "ik"].iterrows():
        axes[0].axhline(r["reached_pct"], color="grey", ls=":", lw=0.8)
    axes[0].set_ylabel("reached (%), paper's rule")
    axes[1].set_ylabel("end-effector error, median (mm)")
    axes[1].set_yscale("log", nonpositive="clip")
    for ax in axes:
        ax.set_xscale("log", nonpositive="clip")
        ax.set_xlabel("environment steps used to learn (150 ms cycles)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("same test targets, learning frozen; mean ± SD over seeds (dotted: IK controller)")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, dpi=110, format="png")
    plt.close(fig)
