"""The terminal's summary table names each column as the DataFrame and summary.csv do."""

from __future__ import annotations

import pandas as pd

from dreach.loop.results import summarize_targets
from dreach.runs.experiment import summary_table


def test_printed_header_is_the_dataframes_column_names():
    targets = pd.DataFrame({
        "controller": ["snn", "snn", "ik"], "seed": [0, 0, 0], "phase": ["test"] * 3,
        "reward": ["none"] * 3, "goal": ["towards"] * 3, "target_id": [1, 2, 1], "dof": [6] * 3,
        "reached": [1, 0, 1], "steps_to_reach": [120.0, float("nan"), 100.0],
        "mean_dist_deg": [0.1, 7.0, 0.0], "sigma_deg": [0.05, 2.0, 0.0],
        "ee_pos_err_mm": [0.8, 90.0, 0.0], "ee_rot_err_deg": [0.1, 3.0, 0.0],
        "ee_within_50mm_step": [10, -1, 8], "ee_within_10mm_step": [20, -1, 9],
        "ee_within_5mm_step": [30, -1, 9]})
    summary = summarize_targets(targets, rule="d<5deg hold 100")
    lines = summary_table(summary).splitlines()
    assert lines[0] == "reach rule: d<5deg hold 100"
    header = lines[1].split()
    assert header[:5] == ["controller", "phase", "reward", "targets", "reached_pct"]
    assert set(header) <= set(summary.columns), set(header) - set(summary.columns)
    assert {"mean_dist_deg", "ee_pos_median_mm", "within_10mm_pct"} <= set(header)
    snn = lines[2].split()
    assert snn[header.index("reached_pct")] == "50.00"
