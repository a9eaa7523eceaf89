"""The ``metrics`` section (the reach rules, paper section IV-B) and the ``evaluation`` section (the
scored test)."""

from __future__ import annotations

from typing import Literal

from pydantic import (
    Field,
)

from .base import SpecModel, StepCount, TargetCount


class MetricsSpec(SpecModel):
    """The paper's reach rules (section IV-B)."""

    reach_deg: float = Field(5.0, gt=0.0, description="towards: at target when d_total < this")
    away_deg: float = Field(120.0, gt=0.0, description="away: at target when d_total > this")
    hold_steps: StepCount = Field(100, description="steps at target to count as reached")
    miss_reset_steps: StepCount = Field(50, description="consecutive misses that reset the count")
    timeout_steps: StepCount = Field(1000, description="give up on a target after this many")
    hold_report_steps: StepCount | None = Field(
        None, description="write hold.csv: per target, the share of its last this many steps "
        "with the EE within 1 / 2 / 5 mm (needs output.steps_csv); None: not written")


class EvaluationSpec(SpecModel):
    """How ``dreach evaluate`` (and the evaluation half of ``dreach run``) scores the test targets."""

    learning: Literal["frozen", "online"] = Field(
        "frozen", description="frozen: reward none, weights fixed; online: reward towards"
    )
    targets: TargetCount | None = Field(None, description="first N test targets (default: all; at "
                                        "most the test set's size)")
    baseline: bool = Field(True, description="also score the classical IK controller (controller=ik)")


