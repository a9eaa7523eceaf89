"""Classical baseline: move each joint straight to its IK angle at the arm's speed limit."""

from __future__ import annotations

import numpy as np

from ..spec import ExperimentSpec


class IKBaselineController:
    """Per step, each joint moves toward its IK angle by at most ``max_step_deg`` (batched (B, J)).

    This is what the paper contrasts the SNN with: IK gives the target joint angles and a plain
    rate-limited controller drives there. It lands exactly on the IK angle after
    ``ceil(max_j |target_j - angle_j| / max_step_deg)`` steps and then holds.
    """

    def __init__(self, max_step_deg: float) -> None:
        """Args: max_step_deg: the most a joint may move in one control cycle, in [deg] (> 0)."""
        if not max_step_deg > 0.0:
            raise ValueError(f"max_step_deg must be > 0, got {max_step_deg}")
        self.max_step_deg = float(max_step_deg)

    @classmethod
    def from_spec(cls, spec: ExperimentSpec) -> IKBaselineController:
        """The speed limit of the spec's robot over one cycle: max_speed_deg_s * step_ms / 1000."""
        return cls(spec.robot.max_speed_deg_s * spec.network.step_ms / 1000.0)

    def act(self, angle_deg: np.ndarray, target_deg: np.ndarray) -> np.ndarray:
        """Commanded joint angles in [deg], same shape as ``angle_deg`` ((B, J) or (J,)).

        Args:
            angle_deg: current joint angles in [deg].
            target_deg: IK joint angles of the target in [deg], broadcastable to ``angle_deg``.
        """
        angle = np.asarray(angle_deg, dtype=np.float64)
        target = np.broadcast_to(np.asarray(target_deg, dtype=np.float64), angle.shape)
        step = np.clip(target - angle, -self.max_step_deg, self.max_step_deg)
        # Land exactly on the target (no float residue) once it is within one step.
        return np.where(np.abs(target - angle) <= self.max_step_deg, target, angle + step)

    def steps_needed(self, angle_deg: np.ndarray, target_deg: np.ndarray) -> np.ndarray:
        """Steps until every joint sits on its IK angle: ceil(max_j |delta_j| / max_step_deg)."""
        delta = np.abs(np.asarray(target_deg, dtype=np.float64) - np.asarray(angle_deg, np.float64))
        return np.ceil(delta.max(axis=-1) / self.max_step_deg).astype(np.int64)
