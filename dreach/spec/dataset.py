"""The ``dataset`` section: the train and test target sets and how they are sampled and solved."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import (
    Field,
    model_serializer,
    model_validator,
)

from ..files.cache import default_dataset_path
from .base import MAX_SEED, SpecModel, TargetCount


class IKSpec(SpecModel):
    """Inverse-kinematics tolerances and effort (defaults: the Trac-IK benchmark protocol's)."""

    pos_tol_m: float = Field(1e-5, gt=0.0, description="position error accepted")
    rot_tol_rad: float = Field(1e-5, gt=0.0, description="orientation error accepted")
    restarts: int = Field(30, ge=1, le=100_000, description="random restarts before giving up")
    max_iters: int = Field(200, ge=1, le=1_000_000, description="solver iterations per restart")


class DatasetSplitSpec(SpecModel):
    """One dataset split: how many targets, its seed and where its CSV lives."""

    n: TargetCount = Field(100, description="number of targets")
    seed: int = Field(0, ge=0, le=MAX_SEED, description="sampling seed")
    path: str = Field(..., description="CSV path (a JSON sidecar sits beside it)")


class DatasetSpec(SpecModel):
    """How target poses are sampled (paper section IV-A) and which files hold them."""

    # a spec without a split gets its robot's default dataset (ExperimentSpec, dreach/files/cache.py)
    train: DatasetSplitSpec = DatasetSplitSpec(n=100, seed=1, path=default_dataset_path("ur5", "train"))
    test: DatasetSplitSpec = DatasetSplitSpec(n=100, seed=2, path=default_dataset_path("ur5", "test"))
    position_box_m: tuple[float, float] | None = Field(
        None, description="x, y and z drawn uniformly in this range; default: the UR5's [-0.6, 0.6] "
        "(the paper's), other arms their sampled workspace box (dreach robots)"
    )
    orientation: Literal["paper", "so3"] = Field(
        "paper", description="paper: roll/pitch/yaw uniform in +-orientation_range_rad; so3: uniform"
    )
    orientation_range_rad: float = Field(0.6, gt=0.0, le=math.pi)
    ik: IKSpec = IKSpec()
    goal: Literal["pose", "position"] = Field(
        "pose", description="pose: each sampled pose solved in full; position: the sampled "
        "position solved with the orientation free (the CSV then holds the orientation found)"
    )

    @model_serializer(mode="wrap")
    def _drop_default_goal(self, handler):
        # goal: pose is left out, so specs and sidecars from before the field dump the same
        data = handler(self)
        if isinstance(data, dict) and data.get("goal") == "pose":
            data.pop("goal")
        return data

    @model_validator(mode="after")
    def _box_ordered(self) -> DatasetSpec:
        if self.position_box_m is not None and not self.position_box_m[0] < self.position_box_m[1]:
            raise ValueError(f"position_box_m must be [low, high] with low < high, got "
                             f"{list(self.position_box_m)}")
        if self.train.path == self.test.path:
            raise ValueError("train.path and test.path must differ (the sets are disjoint)")
        return self


