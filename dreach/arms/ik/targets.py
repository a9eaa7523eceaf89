"""A dataset split as the loop uses it: ids, IK joint angles and tool poses, as arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TargetSet:
    """Targets of one dataset split: IK joint angles (deg) and tool poses (m, xyzw quaternion).

    ``position_only``: the targets are positions (dataset ``goal: position``); ``quat_xyzw`` is
    the orientation the IK happened to find, so an orientation error against it means nothing
    (report it as NaN).
    """

    ids: np.ndarray  # (T,)
    q_deg: np.ndarray  # (T, n_joints)
    pos_m: np.ndarray  # (T, 3)
    quat_xyzw: np.ndarray  # (T, 4)
    position_only: bool = False

    @classmethod
    def from_frame(cls, frame, n_joints: int, limit: int | None = None) -> TargetSet:
        """Build from a dataset DataFrame (columns id, x_m, ..., q1_deg ... qN_deg); position_only
        from ``frame.attrs["goal"]`` (set by :func:`~dreach.arms.ik.datafile.load_dataset`)."""
        position_only = frame.attrs.get("goal") == "position"
        frame = frame.iloc[:limit] if limit else frame
        q_cols = [f"q{i + 1}_deg" for i in range(n_joints)]
        return cls(
            ids=frame["id"].to_numpy(dtype=np.int64),
            q_deg=frame[q_cols].to_numpy(dtype=np.float64),
            pos_m=frame[["x_m", "y_m", "z_m"]].to_numpy(dtype=np.float64),
            quat_xyzw=frame[["quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy(dtype=np.float64),
            position_only=position_only,
        )

    def __len__(self) -> int:
        return len(self.ids)
