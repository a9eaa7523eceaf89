"""Result tables of a run: per-target and per-step rows, written as CSV with stable bytes."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..files.io import atomic_open

if TYPE_CHECKING:
    from ..arms.ik.targets import TargetSet

TARGET_COLUMNS = [
    "controller", "seed", "phase", "reward", "goal", "target_id", "dof", "reached",
    "steps_to_reach", "mean_dist_deg", "sigma_deg", "ee_pos_err_mm", "ee_rot_err_deg",
    # the first step of the target from which the EE stayed within 50 / 10 / 5 mm (blank: it
    # ended outside; dreach.loop.metrics.EEThresholdTracker)
    "ee_within_50mm_step", "ee_within_10mm_step", "ee_within_5mm_step",
]
# What a run whose schedule changes the arm adds (docs/adaptation.md): the changes in force during
# the target's phase (kinds, joints and values; ";" between changes, "none" for the nominal arm),
# the cycles the target took, and each driven joint's true distance at its end [deg], space-separated.
ADAPT_COLUMNS = ["perturb_kind", "perturb_joints", "perturb_value", "target_cycles",
                 "joint_dist_deg"]


def target_columns(perturbed: bool = False) -> list[str]:
    """targets.csv's columns: :data:`TARGET_COLUMNS`, and :data:`ADAPT_COLUMNS` for a run whose
    schedule changes the arm (a run without changes keeps the columns it always had)."""
    return TARGET_COLUMNS + ADAPT_COLUMNS if perturbed else list(TARGET_COLUMNS)


STEP_COLUMNS = [
    "controller", "seed", "phase", "reward", "goal", "target_id", "step", "joint", "angle_deg",
    "target_deg", "dist_deg", "dopamine", "s_up", "s_down", "w_mean_up", "w_mean_down",
]
# The mean weight of each sensory -> action pathway after the step (paper Fig. 9); zeros for a
# controller without networks (the IK baseline).
PATHWAY_COLUMNS = ["w_smaller_up", "w_smaller_down", "w_greater_up", "w_greater_down"]
STEPS_CSV_COLUMNS = STEP_COLUMNS + PATHWAY_COLUMNS  # what steps.csv holds
FLOAT_FORMAT = "%.6f"


class StepLog:
    """The step recorder the closed loop (ReachLoop) fills: per-step, per-joint rows and per-target rows.

    Step rows are stored as each step gave them (per-run and per-joint arrays) until
    :meth:`frame` or :meth:`take` turns them into a table; target rows as dicts.
    """

    def __init__(self, enabled: bool = True, target_columns: list[str] | None = None) -> None:
        self.enabled = enabled
        self.target_columns = list(target_columns or TARGET_COLUMNS)
        self._chunks: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []
        self.targets: list[dict] = []

    def add(self, meta: dict[str, np.ndarray], per_joint: dict[str, np.ndarray]) -> None:
        """Add one step for R runs: ``meta`` columns have shape (R,), ``per_joint`` (R, J);
        the arrays are kept, not copied (pass arrays nothing writes to afterwards)."""
        if not self.enabled:
            return
        n_runs = next(iter(per_joint.values())).shape[0]
        if n_runs == 0:
            return
        # kept as given (the loop hands over arrays of its own); a row per run and joint only
        # when the table is made: the per-step cost of recording is one append
        self._chunks.append((meta, per_joint))

    def add_target(self, row: dict) -> None:
        """Add one finished target (a targets.csv row)."""
        self.targets.append(row)

    def frame(self) -> pd.DataFrame:
        """All step rows as a DataFrame in STEPS_CSV_COLUMNS order."""
        if not self._chunks:
            return pd.DataFrame({c: [] for c in STEPS_CSV_COLUMNS})
        names = STEPS_CSV_COLUMNS + ["_seq"]
        chunks = [_rows(meta, per_joint) for meta, per_joint in self._chunks]
        cols = {c: np.concatenate([ch[c] for ch in chunks]) for c in names}
        return sort_steps(pd.DataFrame(cols)[names])

    def take(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(target rows, step rows) recorded since the last take, and forget them."""
        targets = pd.DataFrame(self.targets, columns=self.target_columns)
        steps = self.frame()
        self._chunks, self.targets = [], []
        return targets, steps


def _rows(meta: dict[str, np.ndarray], per_joint: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One step's columns, a row per run and joint: ``meta`` (R,) repeated per joint,
    ``per_joint`` (R, J) flattened, ``joint`` 0..J-1 per run."""
    n_runs, n_joints = np.shape(next(iter(per_joint.values())))
    chunk = {k: np.repeat(np.asarray(v), n_joints) for k, v in meta.items()}
    chunk["joint"] = np.tile(np.arange(n_joints), n_runs)
    for k, v in per_joint.items():
        chunk[k] = np.asarray(v).reshape(-1)
    return chunk


# ---------------------------------------------------------------- what a replay (dreach render) needs
def pose_columns(n_joints: int) -> list[str]:
    """Columns of ``target_poses.csv``."""
    return (["phase", "target_id", "x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w"]
            + [f"q{i + 1}_deg" for i in range(n_joints)])


def target_pose_rows(steps: pd.DataFrame, targets: TargetSet) -> pd.DataFrame:
    """One ``target_poses.csv`` row per (phase, target) the step rows visit, in order of first
    visit: the target's pose and the IK angle of every joint (the driven joints aim at it, the
    others are held at it), so a replay needs no dataset."""
    n_joints = targets.q_deg.shape[1]
    if steps.empty:
        return pd.DataFrame(columns=pose_columns(n_joints))
    visited = steps[["phase", "target_id"]].drop_duplicates()
    index = {int(t): k for k, t in enumerate(targets.ids)}
    rows = [[phase, int(tid), *targets.pos_m[k], *targets.quat_xyzw[k], *targets.q_deg[k]]
            for phase, tid in zip(visited["phase"], visited["target_id"])
            for k in [index[int(tid)]]]
    return pd.DataFrame(rows, columns=pose_columns(n_joints))


def sort_steps(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows grouped by controller, seed, target sequence and step (runs interleave in time).

    Expects a ``_seq`` column (the run's running target number), which it drops.
    """
    keys = ["controller", "seed", "_seq", "step", "joint"]
    frame = frame.sort_values(keys, kind="stable").drop(columns="_seq")
    return frame.reset_index(drop=True)


def csv_header(columns: list[str]) -> str:
    """The header line pandas writes for ``columns``."""
    return ",".join(columns) + "\n"


def csv_rows(frame: pd.DataFrame) -> str:
    """``frame``'s rows as CSV text without header, formatted exactly as :func:`write_csv` does."""
    if frame.empty:
        return ""
    return frame.to_csv(None, index=False, header=False, float_format=FLOAT_FORMAT,
                        lineterminator="\n")


def write_csv(frame: pd.DataFrame, path: Path) -> None:
    """Write ``frame`` atomically with a fixed float format (same data, same bytes)."""
    with atomic_open(path, "w") as handle:
        frame.to_csv(handle, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")


# End-effector position thresholds (mm) of the summary's "share within" columns.
SUMMARY_WITHIN_MM = (50.0, 10.0, 5.0)


def summarize_targets(frame: pd.DataFrame,
                      by: tuple[str, ...] = ("controller", "phase", "reward", "goal"),
                      sort: bool = False, rule: str | None = None) -> pd.DataFrame:
    """Per group: targets, share reached, mean distance, sigma, steps to reach (mean, sd), EE errors.

    Means of steps_to_reach skip the targets not reached (blank in targets.csv). Beside the
    paper's columns, what a robotics user reads of the end-effector error at each target's last
    step: median and p90 of the position error (mm), median orientation error (deg), and the share
    of targets ending within 50, 10 and 5 mm; where targets.csv has the ``ee_within_*mm_step``
    columns, their median (steps not counting targets that ended outside). ``rule`` (the reach
    rule the rows were scored by, :func:`dreach.loop.metrics.reach_rule_label`) becomes a first column.
    """
    if frame.empty:
        return frame
    aggs = dict(
        targets=("reached", "size"),
        reached_pct=("reached", lambda r: 100.0 * float(np.mean(r))),
        mean_dist_deg=("mean_dist_deg", "mean"),
        sigma_deg=("sigma_deg", "mean"),
        steps_to_reach=("steps_to_reach", "mean"),
        steps_sd=("steps_to_reach", "std"),
        ee_pos_err_mm=("ee_pos_err_mm", "mean"),
        ee_rot_err_deg=("ee_rot_err_deg", "mean"),
    )
    if "ee_pos_err_mm" in frame and "ee_rot_err_deg" in frame:
        aggs.update(
            ee_pos_median_mm=("ee_pos_err_mm", "median"),
            ee_pos_p90_mm=("ee_pos_err_mm", lambda e: float(np.quantile(e, 0.9))),
            ee_rot_median_deg=("ee_rot_err_deg", "median"),
        )
        for t in SUMMARY_WITHIN_MM:
            aggs[f"within_{t:g}mm_pct"] = (
                "ee_pos_err_mm", lambda e, t=t: 100.0 * float(np.mean(e.to_numpy() <= t)))
    for col in frame.columns:
        if col.startswith("ee_within_") and col.endswith("mm_step"):
            aggs[f"{col}_median"] = (col, "median")
    out = frame.groupby(list(by), sort=sort).agg(**aggs).reset_index()
    if rule is not None:
        out.insert(0, "rule", rule)
    return out
