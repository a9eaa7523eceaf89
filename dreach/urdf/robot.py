"""One :class:`Robot`: a serial arm's URDF, its driven joints with limits and speeds, tool and base
frames, home pose and numpy forward kinematics, whatever its source (:mod:`.describe`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry import axis_angle_matrices

CHAIN_MAX_DOF = 4096
CHAIN_LINK_M = 0.1
CHAIN_LIMIT_DEG = 180.0
CHAIN_LINK_MASS_KG = 0.1
CHAIN_EFFORT_NM = 50.0
CONTINUOUS_LIMIT_DEG = 360.0
MAX_JOINT_LIMIT = 1000.0  # rad (m): ~160 turns; keeps every angle in degrees far from overflow
REACH_SAMPLES = 4000
REACH_SEED = 12345
BOX_QUANTILES = (0.05, 0.95)  # the default dataset box: this central range of sampled positions
BOX_ROUND_M = 0.05
MOVABLE = ("revolute", "continuous")
UR5_BOX_M = (-0.6, 0.6)  # the paper's dataset box for the UR5, each axis


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial arm: URDF, driven joints (base to tip), limits, frames, home, kinematic chain.

    ``origins`` (n, 4, 4) is the fixed transform from the previous joint's frame (or the base) to
    each joint's frame, ``axes`` (n, 3) the joint axes in their own frames, ``tool_origin`` (4, 4)
    the last joint's frame to the tool: a plain-numpy FK (:meth:`fk_matrix`) read from the XML,
    independent of pybullet and pinocchio.
    """

    name: str
    key: str
    urdf_path: Path
    source: str
    base_link: str
    tool_link: str
    joint_names: tuple[str, ...]
    lower_deg: np.ndarray
    upper_deg: np.ndarray
    speed_limit_deg_s: np.ndarray
    home_deg: np.ndarray
    origins: np.ndarray
    axes: np.ndarray
    tool_origin: np.ndarray
    gravity: bool = True
    is_chain: bool = False
    paper_box: bool = False
    note: str = ""
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def fk_matrix(self, q_deg: np.ndarray) -> np.ndarray:
        """Tool pose(s) (..., 4, 4) in the base frame for joint angles (..., n) in degrees."""
        q = np.deg2rad(np.asarray(q_deg, dtype=float))
        batch = q.shape[:-1]
        t = np.broadcast_to(np.eye(4), batch + (4, 4)).copy()
        for i in range(self.n_joints):
            rot = np.broadcast_to(np.eye(4), batch + (4, 4)).copy()
            rot[..., :3, :3] = axis_angle_matrices(self.axes[i], q[..., i])
            t = t @ self.origins[i] @ rot
        return t @ self.tool_origin

    def reach(self) -> dict:
        """Sampled FK workspace: reach (m, from the first joint's origin) and the default dataset box.

        ``box_m`` (3, 2) holds, per axis, the central 90 % of the tool positions of 4000 uniform
        configurations (fixed seed), rounded outward to 5 cm; the UR5 keeps the paper's
        [-0.6, 0.6] m. Same robot, same numbers.
        """
        if "reach" not in self._cache:
            rng = np.random.default_rng(REACH_SEED)
            q = rng.uniform(self.lower_deg, self.upper_deg, size=(REACH_SAMPLES, self.n_joints))
            pos = self.fk_matrix(q)[:, :3, 3]
            shoulder = self.origins[0][:3, 3]
            reach = float(np.linalg.norm(pos - shoulder, axis=1).max())
            if self.paper_box:
                box = np.array([UR5_BOX_M] * 3)
            else:
                lo, hi = np.quantile(pos, BOX_QUANTILES, axis=0)
                box = np.stack([np.floor(lo / BOX_ROUND_M), np.ceil(hi / BOX_ROUND_M)], 1) * BOX_ROUND_M
                box = np.round(box, 6)
            self._cache["reach"] = {"reach_m": reach, "box_m": box,
                                    "lowest_z_m": float(pos[:, 2].min()),
                                    "highest_z_m": float(pos[:, 2].max())}
        return self._cache["reach"]

    def home_tool_matrix(self) -> np.ndarray:
        """Tool pose (4, 4) at the home configuration."""
        return self.fk_matrix(self.home_deg)


