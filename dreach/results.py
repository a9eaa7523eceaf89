"""Result tables of a run: per-target and per-step rows, written as CSV with stable bytes."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .io import atomic_open

if TYPE_CHECKING:
    from .runner import TargetSet

TARGET_COLUMNS = [
    "controller", "seed", "phase", "reward", "goal", "target_id", "dof", "reached",
    "steps_to_reach", "mean_dist_deg", "sigma_deg", "ee_pos_err_mm", "ee_rot_err_deg",
]
STEP_COLUMNS = [
    "controller", "seed", "phase", "reward", "goal", "target_id", "step", "joint", "angle_deg",
    "target_deg", "dist_deg", "dopamine", "s_up", "s_down", "w_mean_up", "w_mean_down",
]
FLOAT_FORMAT = "%.6f"
PATHWAY_COLUMNS = ["w_smaller_up", "w_smaller_down", "w_greater_up", "w_greater_down"]


class StepLog:
    """Per-step, per-joint rows, stored as column chunks (one chunk per step) until written."""

    columns = STEP_COLUMNS  # a subclass that adds per-joint columns lists them here

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._chunks: list[dict[str, np.ndarray]] = []

    def add(self, meta: dict[str, np.ndarray], per_joint: dict[str, np.ndarray]) -> None:
        """Add one step for R runs: ``meta`` columns have shape (R,), ``per_joint`` (R, J)."""
        if not self.enabled:
            return
        n_runs, n_joints = next(iter(per_joint.values())).shape
        if n_runs == 0:
            return
        chunk = {k: np.repeat(np.asarray(v), n_joints) for k, v in meta.items()}
        chunk["joint"] = np.tile(np.arange(n_joints), n_runs)
        for k, v in per_joint.items():
            chunk[k] = np.asarray(v).reshape(-1)
        self._chunks.append(chunk)

    def frame(self) -> pd.DataFrame:
        """All rows as a DataFrame in ``columns`` order."""
        if not self._chunks:
            return pd.DataFrame({c: [] for c in self.columns})
        names = list(self.columns) + ["_seq"]
        cols = {c: np.concatenate([ch[c] for ch in self._chunks]) for c in names}
        return sort_steps(pd.DataFrame(cols)[names])


# ---------------------------------------------------------------- what a replay (dreach render) needs
def pathway_means(weights: np.ndarray) -> np.ndarray:
    """Mean weight of each sensory->action pathway, (B, J, 4) in ``PATHWAY_COLUMNS`` order, from
    ``weights`` (B, J, 2 N_s, 2 N_a) [pre: smaller, greater; post: up, down]."""
    b, j, n_pre, n_post = weights.shape
    w = weights.reshape(b, j, 2, n_pre // 2, 2, n_post // 2)
    return w.mean(axis=(3, 5)).reshape(b, j, 4)


class PathwayStepLog(StepLog):
    """Step rows plus the four pathway mean weights (paper Fig. 9) after each step; zeros for a
    controller without networks (the IK baseline)."""

    columns = STEP_COLUMNS + PATHWAY_COLUMNS

    def __init__(self, enabled: bool, networks, seeds: list[int]) -> None:
        super().__init__(enabled)
        self.networks = networks
        self._run_of_seed: dict[int, int] = {}
        for b, seed in enumerate(seeds):  # equal seeds are equal runs: either row will do
            self._run_of_seed.setdefault(int(seed), b)

    def add(self, meta: dict[str, np.ndarray], per_joint: dict[str, np.ndarray]) -> None:
        """As :meth:`StepLog.add`, reading the pathway means of the logged runs."""
        if not self.enabled:
            return
        shape = next(iter(per_joint.values())).shape
        if self.networks is None:
            means = np.zeros(shape + (4,))
        else:
            rows = [self._run_of_seed[int(s)] for s in meta["seed"]]
            means = pathway_means(np.asarray(self.networks.weights()))[rows]
        super().add(meta, {**per_joint, **{c: means[..., k] for k, c in enumerate(PATHWAY_COLUMNS)}})


def pose_columns(n_joints: int) -> list[str]:
    """Columns of ``target_poses.csv``."""
    return (["phase", "target_id", "x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w"]
            + [f"q{i + 1}_deg" for i in range(n_joints)])


def write_target_poses(path: Path, steps: pd.DataFrame, phase_targets: dict[str, TargetSet],
                       n_joints: int) -> None:
    """One row per (phase, target) the steps visited: the target's pose and the IK angle of every
    joint (the driven joints aim at it, the others are held at it), so a replay needs no dataset."""
    rows = []
    if not steps.empty:
        visited = steps[["phase", "target_id"]].drop_duplicates()
        for phase, ids in visited.groupby("phase", sort=False)["target_id"]:
            targets = phase_targets.get(phase)
            if targets is None:
                continue
            index = {int(t): k for k, t in enumerate(targets.ids)}
            for tid in sorted({int(t) for t in ids}):
                k = index[tid]
                rows.append([phase, tid, *targets.pos_m[k], *targets.quat_xyzw[k],
                             *targets.q_deg[k]])
    write_csv(pd.DataFrame(rows, columns=pose_columns(n_joints)), path)


def sort_steps(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows grouped by controller, seed, target sequence and step (runs interleave in time).

    Expects a ``_seq`` column (the run's running target number), which it drops.
    """
    keys = ["controller", "seed", "_seq", "step", "joint"]
    frame = frame.sort_values(keys, kind="stable").drop(columns="_seq")
    return frame.reset_index(drop=True)


def write_csv(frame: pd.DataFrame, path: Path) -> None:
    """Write ``frame`` atomically with a fixed float format (same data, same bytes)."""
    with atomic_open(path, "w") as handle:
        frame.to_csv(handle, index=False, float_format=FLOAT_FORMAT, lineterminator="\n")


def summarize_targets(frame: pd.DataFrame,
                      by: tuple[str, ...] = ("controller", "phase", "reward", "goal"),
                      sort: bool = False) -> pd.DataFrame:
    """Per group: targets, share reached, mean distance, sigma, steps to reach (mean, sd), EE errors.

    Means of steps_to_reach skip the targets not reached (blank in targets.csv).
    """
    if frame.empty:
        return frame
    out = frame.groupby(list(by), sort=sort).agg(
        targets=("reached", "size"),
        reached_pct=("reached", lambda r: 100.0 * float(np.mean(r))),
        mean_dist_deg=("mean_dist_deg", "mean"),
        sigma_deg=("sigma_deg", "mean"),
        steps_to_reach=("steps_to_reach", "mean"),
        steps_sd=("steps_to_reach", "std"),
        ee_pos_err_mm=("ee_pos_err_mm", "mean"),
        ee_rot_err_deg=("ee_rot_err_deg", "mean"),
    )
    return out.reset_index()
